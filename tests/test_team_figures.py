"""The team figure: a recorded greedy rollout, each UAV in its colour, users by their server."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest

from tests.shared import two_uavs
from uavqirl.agents.team import train_team
from uavqirl.reporting.figures.team_figures import (
    NEVER_SERVED_COLOUR,
    UAV_COLOURS,
    team_trajectories_figure,
)


def test_the_figure_draws_the_recorded_rollout() -> None:
    sc = two_uavs(max_flight_s=80.0)
    result = train_team(sc, "qlearning-egreedy", seed=0, episodes=50, formulation="paper",
                        every=0, plan=False)
    fig = team_trajectories_figure(sc, result.trajectories, result.serving)
    ax = fig.axes[0]
    for j in range(2):
        (line,) = [ln for ln in ax.get_lines() if ln.get_gid() == f"uav-path-{j}"]
        assert matplotlib.colors.to_hex(line.get_color()) == UAV_COLOURS[j].lower()
        path = result.trajectories[j]
        assert len(line.get_xdata()) == len(path)
        x0, y0 = sc.cell_centre_m(sc.unflat(int(path[0])))
        assert (line.get_xdata()[0], line.get_ydata()[0]) == (x0, y0)
    (users,) = [c for c in ax.collections if c.get_gid() == "users-by-uav"]
    assert len(users.get_offsets()) == len(sc.users)
    # each user in the colour of the UAV that served it in the most steps (ties: lower index)
    for k, face in enumerate(users.get_facecolors()):
        counts = [0, 0]
        for row in result.serving:
            if row[k] >= 0:
                counts[int(row[k])] += 1
        best = (0 if counts[0] >= counts[1] else 1) if sum(counts) else -1
        expected = NEVER_SERVED_COLOUR if best < 0 else UAV_COLOURS[best]
        assert matplotlib.colors.to_hex(face) == expected.lower(), k


def test_a_user_never_served_is_grey_and_bad_serving_is_refused() -> None:
    sc = two_uavs(max_flight_s=80.0)
    paths = [np.array([9, 19]), np.array([99, 89])]
    serving = np.array([[0, -1, 1, 1, 0]])
    fig = team_trajectories_figure(sc, paths, serving)
    (users,) = [c for c in fig.axes[0].collections if c.get_gid() == "users-by-uav"]
    faces = [matplotlib.colors.to_hex(f) for f in users.get_facecolors()]
    assert faces[1] == NEVER_SERVED_COLOUR.lower()
    assert faces[0] == UAV_COLOURS[0].lower()
    assert faces[2] == UAV_COLOURS[1].lower()
    with pytest.raises(ValueError, match="serving"):
        team_trajectories_figure(sc, paths, serving[:, :3])


def test_users_are_numbered_from_0_as_in_the_scenario() -> None:
    # the labels Matplotlib drew, read back: user k is the k-th [[users]] table (0-based, as
    # in the keys users[k], scenario show and plan), each label at its own user
    sc = two_uavs(max_flight_s=80.0)
    paths = [np.array([9, 19]), np.array([99, 89])]
    serving = np.array([[0, -1, 1, 1, 0]])
    fig = team_trajectories_figure(sc, paths, serving)
    texts = {tuple(t.xy): t.get_text() for t in fig.axes[0].texts if hasattr(t, "xy")}
    for k, user in enumerate(sc.users):
        label = texts[tuple(user.position_m[:2])]
        assert label.split(":")[0] == str(k), (k, label)
    assert texts[tuple(sc.users[0].position_m[:2])] == "0: UAV 0, 1"
    assert texts[tuple(sc.users[1].position_m[:2])] == "1"
