"""Tests of uavqirl.reporting.figures.plots: the figures' artists checked against values computed
here.

References are independent of the module: means, sample deviations and Student t quantiles
typed in from tables, cell centres from the scenario's numbers, action directions from the
paper's action list (0 forward +y, 1 backward -y, 2 left -x, 3 right +x).
"""

from __future__ import annotations

import itertools
import json
import math
import os
import struct
from collections import Counter
from pathlib import Path
from typing import Any

import matplotlib.colors as mcolors
import numpy as np
import pandas as pd
import pytest
from matplotlib.axes import Axes
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure
from matplotlib.image import AxesImage
from matplotlib.lines import Line2D
from matplotlib.quiver import Quiver
from matplotlib.text import Text

# A 3 x 3 grid of 20 m cells: start (0, 2) top left, destination (2, 0) bottom right, 10 steps.
from tests.shared import ALGORITHMS
from uavqirl import Scenario
from uavqirl.agents import ALGORITHMS as REGISTRY
from uavqirl.agents import QiRL
from uavqirl.reporting import style
from uavqirl.reporting.figures import plots

CELL = 20.0
# Student t quantiles t_{0.975, df} (tables): df = 1..5
T975 = {1: 12.706204736174707, 2: 4.302652729749464, 3: 3.182446305284263,
        4: 2.7764451051977987, 5: 2.5705818366147395}
# The paper's actions, typed in again: (dx, dy) in cells
DIRECTIONS = {0: (0, 1), 1: (0, -1), 2: (-1, 0), 3: (1, 0)}


def centre(cell: tuple[int, int]) -> tuple[float, float]:
    return (cell[0] + 0.5) * CELL, (cell[1] + 0.5) * CELL


def synthetic_episodes(n_seeds: int = 4, n_episodes: int = 30, seed: int = 1) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    rows = []
    for scenario in ("env-a", "env-b"):
        for formulation in ("paper", "arrive"):
            for k, algorithm in enumerate(ALGORITHMS):
                for s in range(n_seeds):
                    for e in range(1, n_episodes + 1):
                        rows.append((algorithm, scenario, formulation, s, e,
                                     float(10 * k + e + rng.normal(0, 3)), 10, False))
    return pd.DataFrame(rows, columns=["algorithm", "scenario", "formulation", "seed",
                                       "episode", "return", "length", "reached"])


def synthetic_optima() -> pd.DataFrame:
    return pd.DataFrame({"scenario": ["env-a", "env-a", "env-b", "env-b"],
                         "formulation": ["paper", "arrive"] * 2,
                         "optimum_return": [100.0, 90.0, 80.0, 70.0]})


def panel(fig: Figure, title: str) -> Axes:
    found = [ax for ax in fig.axes if ax.get_title() == title]
    assert len(found) == 1, [ax.get_title() for ax in fig.axes]
    return found[0]


def by_gid(ax: Axes, gid: str) -> list[Any]:
    return [a for a in ax.get_children() if a.get_gid() == gid]


def check_fonts(fig: Figure) -> None:
    fig.canvas.draw()
    sizes = [t.get_fontsize() for t in fig.findobj(Text)
             if t.get_visible() and t.get_text().strip()]
    assert sizes, "the figure has text"
    assert min(sizes) >= plots.MIN_FONT_PT


# ---------------------------------------------------------------------------------------------
# Fig. 3(a)
# ---------------------------------------------------------------------------------------------
def reference_band(episodes: pd.DataFrame, window: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean and t half-width over seeds of each seed's trailing moving average (explicit loops)."""
    seeds = sorted(episodes["seed"].unique())
    series = []
    for s in seeds:
        r = episodes[episodes["seed"] == s].sort_values("episode")["return"].to_numpy()
        series.append([np.mean(r[max(0, i - window + 1): i + 1]) for i in range(r.size)])
    values = np.array(series)  # seeds x episodes
    n = len(seeds)
    mean = values.mean(axis=0)
    sd = np.sqrt(((values - mean) ** 2).sum(axis=0) / (n - 1))
    return mean, T975[n - 1] * sd / math.sqrt(n)


@pytest.mark.parametrize("window", [1, 5])
def test_fig3a_lines_bands_and_optimum(window: int) -> None:
    episodes = synthetic_episodes()
    optima = synthetic_optima()
    fig = plots.fig3a_returns(episodes, optima, smoothing=window)
    assert len(fig.axes) == 4
    for _, o in optima.iterrows():
        ax = panel(fig, f"{o['scenario']}, {o['formulation']}")
        lines = [a for a in ax.get_lines() if (a.get_gid() or "").startswith("mean:")]
        assert sorted(a.get_gid() for a in lines) == sorted(f"mean:{a}" for a in ALGORITHMS)
        (optimum,) = by_gid(ax, "optimum")
        assert np.allclose(optimum.get_ydata(), 1.0)  # returns are over the optimum
        assert optimum.get_linestyle() == "--"
        (threshold,) = by_gid(ax, "threshold")
        assert np.allclose(threshold.get_ydata(), 0.9)
        assert not by_gid(ax, "loop")  # no scenarios given: no loop line
        for algorithm in ALGORITHMS:
            rows = episodes[(episodes["scenario"] == o["scenario"])
                            & (episodes["formulation"] == o["formulation"])
                            & (episodes["algorithm"] == algorithm)]
            mean, half = reference_band(rows, window)
            mean, half = mean / o["optimum_return"], half / o["optimum_return"]
            (line,) = by_gid(ax, f"mean:{algorithm}")
            assert np.allclose(line.get_xdata(), np.arange(1, 31))
            assert np.allclose(line.get_ydata(), mean)
            (band,) = by_gid(ax, f"band:{algorithm}")
            assert isinstance(band, PolyCollection)
            vertices = np.concatenate([p.vertices for p in band.get_paths()])
            for e in range(1, 31):
                ys = vertices[np.isclose(vertices[:, 0], e), 1]
                assert np.isclose(ys, mean[e - 1] + half[e - 1]).any()
                assert np.isclose(ys, mean[e - 1] - half[e - 1]).any()
            assert vertices[:, 1].max() == pytest.approx((mean + half).max())
            assert vertices[:, 1].min() == pytest.approx((mean - half).min())


def test_fig3a_one_seed_has_no_band_and_fixed_colours() -> None:
    episodes = synthetic_episodes(n_seeds=1)
    fig = plots.fig3a_returns(episodes, synthetic_optima())
    for ax in fig.axes:
        assert not [a for a in ax.get_children() if (a.get_gid() or "").startswith("band:")]
        for algorithm in ALGORITHMS:
            (line,) = by_gid(ax, f"mean:{algorithm}")
            assert mcolors.same_color(line.get_color(), REGISTRY[algorithm].colour)
    colours = [plots.algorithm_colour(a) for a in ALGORITHMS]
    assert len(set(colours)) == len(colours)


def test_names_colours_and_order_come_from_the_registry() -> None:
    assert plots.ordered_algorithms(["zeta", *reversed(ALGORITHMS), "alpha"]) == [
        *ALGORITHMS, "alpha", "zeta"]  # registration order, unknown names after, sorted
    assert [plots.algorithm_label(a) for a in ALGORITHMS] == [REGISTRY[a].label
                                                               for a in ALGORITHMS]
    assert plots.algorithm_label("qlearning-egreedy") == "Q-learning, ε-greedy"

    class Plain(QiRL):  # a learner that sets no label and no colour
        name = "plain-learner"
        label = ""
        colour = ""

    REGISTRY[Plain.name] = Plain
    try:
        assert plots.ordered_algorithms(["alpha", Plain.name, "qirl"]) == [
            "qirl", Plain.name, "alpha"]
        assert plots.algorithm_label(Plain.name) == Plain.name
        assert plots.algorithm_colour(Plain.name) in style.EXTRA_COLOURS
        assert plots.algorithm_colour(Plain.name) == plots.algorithm_colour(Plain.name)
    finally:
        del REGISTRY[Plain.name]
    assert plots.algorithm_colour("unregistered") in style.EXTRA_COLOURS


def test_fig3a_legible_at_column_width() -> None:
    fig = plots.fig3a_returns(synthetic_episodes(), synthetic_optima())
    assert fig.get_figwidth() == pytest.approx(3.5)
    check_fonts(fig)
    ylabels = [ax.get_ylabel() for ax in fig.axes if ax.get_ylabel()]
    assert ylabels
    assert all(y == "return / optimum" for y in ylabels)


def test_moving_average_is_trailing_and_expanding() -> None:
    x = np.array([1.0, 2.0, 3.0, 10.0, np.nan])
    assert np.allclose(plots.moving_average(x, 2)[:4], [1.0, 1.5, 2.5, 6.5])
    assert np.isnan(plots.moving_average(x, 2)[4])
    assert np.allclose(plots.moving_average(x[:4], 1), x[:4])
    with pytest.raises(ValueError, match="window"):
        plots.moving_average(x, 0)


# ---------------------------------------------------------------------------------------------
# Trajectories
# ---------------------------------------------------------------------------------------------
LOOP = [(0, 2), (1, 2), (0, 2), (1, 2), (0, 2), (1, 2), (1, 1), (1, 1), (2, 1), (1, 1), (1, 2)]
HOME = [(0, 2), (1, 2), (2, 2), (2, 1), (2, 0)]
OPTIMUM = [(0, 2), (0, 1), (0, 0), (0, 1), (0, 0), (1, 0), (2, 0)]


def trajectory_runs() -> pd.DataFrame:
    rows = []
    for seed, q in enumerate([0.2, 0.5, 0.9]):
        # qirl's median-quality seed (1) loops; its other seeds fly home
        rows.append(("qirl", seed, q, seed != 1, HOME if seed != 1 else LOOP))
        rows.append(("qlearning-egreedy", seed, 0.7 + 0.1 * seed, True, HOME))
    return pd.DataFrame([{"algorithm": a, "seed": s, "quality": q, "reached": r,
                          "trajectory": json.dumps(t)}
                         for a, s, q, r, t in rows])


def test_trajectories_heat_map_markers_and_lines(tiny: Scenario) -> None:
    fig = plots.fig3_trajectories(tiny, trajectory_runs(), OPTIMUM)
    maps = [ax for ax in fig.axes if by_gid(ax, "reward-field")]
    assert len(maps) == 3  # two algorithms and the optimum
    field = tiny.reward_field()
    assert not np.allclose(field, field.T)  # so that a transposed image would be caught
    for ax in maps:
        (image,) = by_gid(ax, "reward-field")
        assert isinstance(image, AxesImage)
        assert image.origin == "lower"
        assert tuple(image.get_extent()) == (0.0, 60.0, 0.0, 60.0)
        assert np.allclose(image.get_array(), field.T)  # rows are y
        (users,) = by_gid(ax, "users")
        assert users.get_marker() == "*"
        assert mcolors.same_color(users.get_color(), "red")
        assert np.allclose(users.get_xdata(), [10, 50])
        assert np.allclose(users.get_ydata(), [10, 30])
        (start,) = by_gid(ax, "start")
        assert (start.get_xdata()[0], start.get_ydata()[0]) == centre((0, 2))
        assert mcolors.to_rgb(start.get_color())[1] > 0.5  # green
        (dest,) = by_gid(ax, "destination")
        assert (dest.get_xdata()[0], dest.get_ydata()[0]) == centre((2, 0))
    expected = {"trajectory:qirl": LOOP, "trajectory:qlearning-egreedy": HOME,
                "trajectory:optimum": OPTIMUM}
    for gid, trajectory in expected.items():
        lines = [line for ax in maps for line in by_gid(ax, gid)]
        assert len(lines) == 1, gid
        xy = np.array([centre(c) for c in trajectory])
        assert np.allclose(lines[0].get_xdata(), xy[:, 0])
        assert np.allclose(lines[0].get_ydata(), xy[:, 1])
    (qirl_line,) = [line for ax in maps for line in by_gid(ax, "trajectory:qirl")]
    assert mcolors.same_color(qirl_line.get_color(), REGISTRY["qirl"].colour)


def test_trajectories_show_visit_counts_and_directions(tiny: Scenario) -> None:
    fig = plots.fig3_trajectories(tiny, trajectory_runs(), OPTIMUM)
    for gid, trajectory in (("trajectory:qirl", LOOP), ("trajectory:optimum", OPTIMUM),
                            ("trajectory:qlearning-egreedy", HOME)):
        (ax,) = [ax for ax in fig.axes if by_gid(ax, gid)]
        shown = {}
        for text in by_gid(ax, "visits"):
            x, y = text.get_position()
            cell = (math.floor(x / CELL), math.floor(y / CELL))
            assert x == pytest.approx(centre(cell)[0])  # inside that cell
            shown[cell] = int(text.get_text())
        repeated = {c: n for c, n in Counter(trajectory).items() if n > 1}
        # a repeated cell shows its count in the cell, or lies in a loop box whose one label
        # gives the range of its cells' counts (where in-cell labels would cover a marker)
        boxes = by_gid(ax, "loop")
        labels = [t.get_text() for t in by_gid(ax, "loop-visits")]
        assert len(labels) == len(boxes)
        for cell, n in repeated.items():
            if cell in shown:
                assert shown[cell] == n
                continue
            x, y = centre(cell)
            (box,) = [b for b in boxes if b.contains_point(ax.transData.transform((x, y)))]
            inside = [m for c, m in repeated.items()
                      if box.contains_point(ax.transData.transform(centre(c)))]
            lo, hi = min(inside), max(inside)
            assert (f"{lo}×" if lo == hi else f"{lo}–{hi}×") in labels
        assert set(shown) <= set(repeated)
        moves = {(b[0] - a[0], b[1] - a[1]) for a, b in itertools.pairwise(trajectory)
                 if a != b}
        (arrows,) = by_gid(ax, "moves")
        assert isinstance(arrows, Quiver)
        shown_moves = {(int(np.sign(u)), int(np.sign(v)))
                       for u, v in zip(arrows.U, arrows.V, strict=True)}
        assert shown_moves == moves
    # the loop's panel reports seed 1 (median quality); its visit map the arrival count
    (ax,) = [ax for ax in fig.axes if by_gid(ax, "trajectory:qirl")]
    assert "seed 1" in ax.get_title()
    assert "arrives: no" in ax.get_title()
    (ax,) = [ax for ax in fig.axes if by_gid(ax, "seed-visits:qirl")]
    assert "2/3 arrive" in ax.get_title()
    fig = plots.fig3_trajectories(tiny, trajectory_runs(), OPTIMUM, visits=False)
    (ax,) = [ax for ax in fig.axes if by_gid(ax, "trajectory:qirl")]
    assert "2/3 seeds" in ax.get_title()
    assert not [ax for ax in fig.axes if by_gid(ax, "seed-visits:qirl")]


def test_trajectories_seed_choice_and_legibility(tiny: Scenario) -> None:
    fig = plots.fig3_trajectories(tiny, trajectory_runs(), OPTIMUM, seed=0)
    (ax,) = [ax for ax in fig.axes if by_gid(ax, "trajectory:qirl")]
    assert "seed 0" in ax.get_title()
    assert not by_gid(ax, "visits")  # seed 0 flies home, each cell once
    assert fig.get_figwidth() == pytest.approx(7.16)  # beside the visit maps: a page wide
    check_fonts(fig)
    fig = plots.fig3_trajectories(tiny, trajectory_runs(), OPTIMUM, visits=False)
    assert fig.get_figwidth() == pytest.approx(3.5)
    check_fonts(fig)
    with pytest.raises(ValueError, match="seed 7"):
        plots.fig3_trajectories(tiny, trajectory_runs(), OPTIMUM, seed=7)


def test_representative_run_is_lower_median() -> None:
    runs = pd.DataFrame({"seed": [5, 3, 9, 1], "quality": [0.9, 0.1, 0.5, 0.5]})
    assert int(plots.representative_run(runs)["seed"]) == 1  # 0.1, 0.5 (1), 0.5 (9), 0.9


# ---------------------------------------------------------------------------------------------
# QiRL policy map
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("formulation", ["paper", "arrive"])
def test_policy_map_arrows_are_argmax_actions(tiny: Scenario, formulation: str) -> None:
    rng = np.random.default_rng(3)
    n_states = 9 if formulation == "paper" else 18
    probabilities = rng.dirichlet(np.ones(4), size=n_states)
    fig = plots.qirl_policy_map(tiny, probabilities, formulation)
    quivers = [a for ax in fig.axes for a in by_gid(ax, "policy")]
    assert len(quivers) == (1 if formulation == "paper" else 2)
    for part, quiver in enumerate(quivers):
        table = probabilities[9 * part: 9 * (part + 1)]
        positions = quiver.get_offsets()
        assert len(positions) == 8  # no arrow on the destination
        colours = quiver.get_array()
        for (x, y), u, v, c in zip(positions, quiver.U, quiver.V, colours, strict=True):
            ix, iy = math.floor(x / CELL), math.floor(y / CELL)
            assert (x, y) == pytest.approx(centre((ix, iy)))
            assert (ix, iy) != (2, 0)
            row = table[ix * 3 + iy]
            best = max(range(4), key=lambda a: (row[a], -a))  # ties to the lowest action
            dx, dy = DIRECTIONS[best]
            assert (np.sign(u), np.sign(v)) == (dx, dy)
            assert c == pytest.approx(row[best])
        image = [a for a in quiver.axes.get_children() if isinstance(a, AxesImage)]
        assert len(image) == 1
    check_fonts(fig)


def test_policy_map_ties_and_shape_errors(tiny: Scenario) -> None:
    # every state visited (counts > 0), every row tied: the arrows show action 0
    fig = plots.qirl_policy_map(tiny, np.full((9, 4), 0.25), "paper", visits=np.ones(9, int))
    (quiver,) = [a for ax in fig.axes for a in by_gid(ax, "policy")]
    assert len(quiver.U) == 8
    assert np.all(np.asarray(quiver.U) == 0)  # action 0
    assert np.all(np.asarray(quiver.V) > 0)
    with pytest.raises(ValueError, match=r"\(18, 4\)"):
        plots.qirl_policy_map(tiny, np.full((9, 4), 0.25), "arrive")
    with pytest.raises(ValueError, match="formulation"):
        plots.qirl_policy_map(tiny, np.full((9, 4), 0.25), "other")


# ---------------------------------------------------------------------------------------------
# Saving
# ---------------------------------------------------------------------------------------------
def png_size_and_dpi(data: bytes) -> tuple[int, int, float]:
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = struct.unpack(">II", data[16:24])
    at = data.index(b"pHYs")
    ppm = struct.unpack(">I", data[at + 4: at + 8])[0]
    return width, height, ppm * 0.0254


def test_save_figure_writes_png_and_svg(tmp_path: Path) -> None:
    fig = plots.fig3a_returns(synthetic_episodes(n_seeds=2, n_episodes=10), synthetic_optima())
    png, svg = plots.save_figure(fig, tmp_path / "out" / "fig3a.v1")
    assert png.name == "fig3a.v1.png"
    assert svg.name == "fig3a.v1.svg"
    width, _, dpi = png_size_and_dpi(png.read_bytes())
    assert dpi == pytest.approx(300, abs=0.5)
    assert width == round(3.5 * 300)
    assert svg.read_text(encoding="utf-8").lstrip().startswith("<?xml")
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["fig3a.v1.png",
                                                                     "fig3a.v1.svg"]


def test_save_figure_failure_leaves_no_partial_file(tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    fig = Figure()
    (tmp_path / "f.png").write_bytes(b"old")

    def broken(fh: Any, **kwargs: Any) -> None:
        fh.write(b"partial")
        raise RuntimeError("disk full")

    monkeypatch.setattr(fig, "savefig", broken)
    with pytest.raises(RuntimeError, match="disk full"):
        plots.save_figure(fig, tmp_path / "f")
    assert (tmp_path / "f.png").read_bytes() == b"old"  # untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.png"]  # no temp file, no svg


def test_save_figure_failure_while_writing_keeps_the_old_file(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    fig = plots.fig3a_returns(synthetic_episodes(n_seeds=2, n_episodes=5), synthetic_optima())
    (tmp_path / "f.png").write_bytes(b"old")
    real_fsync = os.fsync

    def broken_fsync(fd: int) -> None:  # the bytes are in the temporary file by now
        assert os.fstat(fd).st_size > 1000
        raise OSError("I/O error")

    monkeypatch.setattr(os, "fsync", broken_fsync)
    with pytest.raises(OSError, match="I/O error"):
        plots.save_figure(fig, tmp_path / "f")
    monkeypatch.setattr(os, "fsync", real_fsync)
    assert (tmp_path / "f.png").read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.png"]


def test_figures_are_independent_objects() -> None:
    import matplotlib.pyplot as plt

    before = plt.get_fignums()
    fig = plots.fig3a_returns(synthetic_episodes(n_seeds=2, n_episodes=5), synthetic_optima())
    assert plt.get_fignums() == before  # no pyplot figure was opened
    assert isinstance(fig, Figure)
    assert all(isinstance(a, Line2D) for a in fig.axes[0].get_lines())
