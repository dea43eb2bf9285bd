"""Scenario files of several UAVs: lists of starts and destinations, their rules and refusals."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from uavqirl.model.scenarios.scenario import Scenario, ScenarioError, preset_text
from uavqirl.model.scenarios.uav_keys import MultiUAVError
from uavqirl.model.uav.mdp import build_model


def team_dict(starts: Any = ((10, 190), (190, 190)),
              destinations: Any = ((190, 10), (10, 10)), **uav: Any) -> dict[str, Any]:
    """paper-env1 with the given starts and destinations (lists of [x, y])."""
    data = Scenario.load("paper-env1").to_dict()
    data["uav"]["start_m"] = [list(p) for p in starts]
    data["uav"]["destination_m"] = [list(p) for p in destinations]
    data["uav"].update(uav)
    return data


def test_a_pair_is_one_uav_as_before() -> None:
    s = Scenario.load("paper-env1")
    assert s.n_uavs == 1
    assert s.start_m == (10.0, 190.0)
    assert s.uav_starts_m() == ((10.0, 190.0),)
    assert s.uav_start_cells() == (s.start_cell,)
    assert s.uav_destination_cells() == (s.destination_cell,)
    assert s.uav_scenario(0) is s
    assert s.to_dict()["uav"]["start_m"] == [10.0, 190.0]


def test_a_list_of_one_pair_is_that_pair() -> None:
    s = Scenario.load("paper-env1")
    one = Scenario.from_dict(team_dict([s.start_m], [s.destination_m]))
    assert one == s
    assert one.to_dict() == s.to_dict()


def test_two_uavs_load_write_and_read_back() -> None:
    s = Scenario.from_dict(team_dict())
    assert s.n_uavs == 2
    assert s.uav_start_cells() == ((0, 9), (9, 9))
    assert s.uav_destination_cells() == ((9, 0), (0, 0))
    assert s.to_dict()["uav"]["start_m"] == [[10.0, 190.0], [190.0, 190.0]]
    assert Scenario.from_toml(s.to_toml()) == s
    one = s.uav_scenario(1)
    assert (one.n_uavs, one.start_cell, one.destination_cell) == (1, (9, 9), (0, 0))
    assert one.reward_field() is s.reward_field()  # the rates are shared, not recomputed
    with pytest.raises(ValueError, match="UAV 2"):
        s.uav_scenario(2)


def test_one_uavs_start_may_be_anothers_destination() -> None:
    s = Scenario.from_dict(team_dict(((10, 190), (190, 10)), ((190, 10), (10, 190))))
    assert s.n_uavs == 2


@pytest.mark.parametrize(("starts", "destinations", "extra", "key", "text"), [
    (((10, 190), (190, 190)), ((190, 10),), {}, "uav.destination_m",
     "1 destination(s) for 2 start(s)"),
    (((10, 190), (15, 185)), ((190, 10), (10, 10)), {}, "uav.start_m[1]",
     "as uav.start_m[0] does; the UAVs' starts must be distinct cells"),
    (((10, 190), (190, 190)), ((190, 10), (185, 15)), {}, "uav.destination_m[1]",
     "lies in cell [9, 0], as uav.destination_m[0] does"),
    (((10, 190), (190, 190)), ((190, 10), (190, 190)), {}, "uav.destination_m[1]",
     "lies in the start's cell [9, 9]"),
    (((10, 190), (190, 290)), ((190, 10), (10, 10)), {}, "uav.start_m[1]",
     "must lie inside the area"),
    (((10, 190), (190, 170)), ((30, 190), (10, 10)), {"max_flight_s": 20.0}, "uav.max_flight_s",
     "UAV 1's destination is 17 steps"),
])
def test_bad_lists_get_one_line_naming_the_key(starts: Any, destinations: Any,
                                               extra: dict[str, Any], key: str,
                                               text: str) -> None:
    with pytest.raises(ScenarioError) as err:
        Scenario.from_dict(team_dict(starts, destinations, **extra))
    assert err.value.key == key
    assert text in str(err.value)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("value", [[[10, 190], [190]], [[10, 190], "x"], [[10, "a"], [1, 2]],
                                   [], [[10, float("nan")], [1, 2]]])
def test_malformed_lists_are_refused(value: Any) -> None:
    data = team_dict()
    data["uav"]["start_m"] = value
    with pytest.raises(ScenarioError, match=r"^<dict>: uav\.start_m = ") as err:
        Scenario.from_dict(data)
    assert err.value.key == "uav.start_m"


def test_single_uav_parts_refuse_a_team_naming_the_team_interfaces() -> None:
    s = Scenario.from_dict(team_dict())
    for part in (lambda: s.start_cell, lambda: s.destination_cell, lambda: build_model(s)):
        with pytest.raises(MultiUAVError, match=r"2 UAVs.*uavqirl\.multi\.parallel_env") as err:
            part()
        assert "\n" not in str(err.value)


def test_the_single_env_refuses_a_team() -> None:
    from uavqirl.model.uav.env import UAVUplinkEnv

    with pytest.raises(MultiUAVError, match=r"uavqirl\.multi\.parallel_env"):
        UAVUplinkEnv(Scenario.from_dict(team_dict()))


@pytest.mark.slow
def test_the_cli_trains_a_team_and_refuses_what_cannot_make_one(tmp_path: Path) -> None:
    text = preset_text("paper-env1")
    text = text.replace("start_m = [10, 190]", "start_m = [[10, 190], [190, 190]]")
    text = text.replace("destination_m = [190, 10]", "destination_m = [[190, 10], [10, 10]]")
    assert "[[10, 190]" in text
    path = tmp_path / "team.toml"
    path.write_text(text)
    show = subprocess.run([sys.executable, "-m", "uavqirl", "scenario", "show", str(path)],
                          capture_output=True, text=True, check=False)
    assert show.returncode == 0, show.stderr
    assert "start (UAV 1)" in show.stdout
    # train trains a team of a learner that makes one, and refuses the others in one line
    run = subprocess.run([sys.executable, "-m", "uavqirl", "train", str(path), "--algorithm",
                          "qirl", "--episodes", "1"], capture_output=True, text=True,
                         check=False)
    assert run.returncode == 0, run.stderr
    assert "2 UAVs" in run.stdout
    run = subprocess.run([sys.executable, "-m", "uavqirl", "train", str(path), "--algorithm",
                          "qirl-grover", "--episodes", "1"], capture_output=True, text=True,
                         check=False)
    assert run.returncode == 2
    assert run.stderr.count("\n") == 1
    assert "2 UAVs" in run.stderr


def test_a_team_on_a_city_map_checks_each_uav_and_rebounds_at_buildings() -> None:
    import numpy as np

    from uavqirl.model.teams.team import build_team_model, new_buffers

    data = team_dict()
    data["map"] = {"buildings": [[1, 9], [5, 5]], "no_fly": [[8, 8]]}
    s = Scenario.from_dict(data)
    team = build_team_model(s, "paper")
    out = new_buffers(2, len(s.users))
    # UAV 0 at [0, 9] moves right into the building [1, 9]: a rebound; UAV 1 moves freely
    team.step(team.starts, np.zeros(2, np.int8), 900, np.array([3, 2]), out)
    assert list(out.rebounded) == [True, False]
    assert list(out.cell) == [9, 89]
    # UAV 1's distance home goes round the map (breadth-first), as for one UAV
    assert list(team.arrays.distance[1]) == list(build_model(s.uav_scenario(1)).distance)
    data["map"] = {"no_fly": [[9, 9]]}
    with pytest.raises(ScenarioError, match=r"uav\.start_m\[1\] = \[190\.0, 190\.0\]: lies in "
                       r"cell \[9, 9\], which is blocked") as err:
        Scenario.from_dict(data)
    assert err.value.key == "uav.start_m[1]"
    data["map"] = {"no_fly": [[8, 0], [9, 1]]}
    with pytest.raises(ScenarioError, match=r"uav\.destination_m\[0\] = .*cannot be reached"):
        Scenario.from_dict(data)
