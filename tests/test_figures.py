"""Tests of the figures a referee reads, each against numbers computed here by another route.

Greedy quality per checkpoint: means and t half-widths from plain loops and Student t quantiles
typed in from tables. Fig. 3(a) over the optimum: the same, divided by the optimum typed in.
Visit maps: counts by a brute-force loop over trajectories and cells. Users' numbers: the
scenario's order, each beside its own star. Labels: their rendered boxes against the markers'
rendered positions. Policy maps: masked states against a trained QiRL's own visit counts and
against rows still at exactly 1/4.
"""

from __future__ import annotations

import json
import math
from typing import Any

import matplotlib.colors as mcolors
import numpy as np
import pandas as pd
import pytest
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.image import AxesImage

from tests.shared import ALGORITHMS
from uavqirl import Scenario, train
from uavqirl.reporting.documents.results import overview_figures, setting_figures
from uavqirl.reporting.figures import plots
from uavqirl.reporting.figures.curves import LOOP_LABEL
from uavqirl.reporting.numbers.data import ReportData, report_tables
from uavqirl.reporting.numbers.facts import loiter_return
from uavqirl.reporting.numbers.frames import of_tuning, tunings

CELL = 20.0
# Student t quantiles t_{0.975, df} (tables)
T975 = {1: 12.706204736174707, 2: 4.302652729749464, 3: 3.182446305284263,
        4: 2.7764451051977987}
LABEL_GIDS = ("visits", "loop-visits", "user-numbers")


def by_gid(ax: Axes, gid: str) -> list[Any]:
    return [a for a in ax.get_children() if a.get_gid() == gid]


def panel(fig: Figure, title: str) -> Axes:
    found = [ax for ax in fig.axes if ax.get_title() == title]
    assert len(found) == 1, [ax.get_title() for ax in fig.axes]
    return found[0]


def synthetic_checkpoints(tuning: str | None = None, n_seeds: int = 4, shift: float = 0.0
                          ) -> pd.DataFrame:
    rng = np.random.default_rng(5)
    rows = []
    for scenario in ("env-a", "env-b"):
        for formulation in ("paper", "arrive"):
            for k, algorithm in enumerate(ALGORITHMS):
                for s in range(n_seeds):
                    for e in range(10, 101, 10):
                        q = min(1.0, max(0.0, e / 100 - 0.1 * k + shift + rng.normal(0, 0.1)))
                        rows.append((algorithm, scenario, formulation, s, e, q))
    frame = pd.DataFrame(rows, columns=["algorithm", "scenario", "formulation", "seed",
                                        "episode", "quality"])
    return frame if tuning is None else frame.assign(tuning=tuning)


# ---------------------------------------------------------------------------------------------
# Greedy quality per checkpoint
# ---------------------------------------------------------------------------------------------
def loop_mean_half(values: list[float]) -> tuple[float, float]:
    n = len(values)
    mean = sum(values) / n
    sd = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1))
    return mean, T975[n - 1] * sd / math.sqrt(n)


def test_quality_by_checkpoint_against_plain_loops() -> None:
    cp = synthetic_checkpoints()
    rows = cp[(cp["scenario"] == "env-a") & (cp["formulation"] == "arrive")
              & (cp["algorithm"] == "qirl")]
    rows = rows[~((rows["seed"] == 3) & (rows["episode"] == 50))]  # a seed lacks a checkpoint
    stats = plots.quality_by_checkpoint(rows)
    assert list(stats.index) == list(range(10, 101, 10))
    for e in range(10, 101, 10):
        values = [float(q) for q in rows.loc[rows["episode"] == e, "quality"]]
        mean, half = loop_mean_half(values)
        assert stats.loc[e, "mean"] == pytest.approx(mean)
        assert stats.loc[e, "half_width"] == pytest.approx(half)
        assert stats.loc[e, "n"] == (3 if e == 50 else 4)
    one = plots.quality_by_checkpoint(rows[rows["seed"] == 0])
    assert one["half_width"].isna().all()  # one seed: no interval


def test_greedy_quality_figure_draws_those_numbers_and_the_threshold() -> None:
    cp = synthetic_checkpoints()
    fig = plots.fig_greedy_quality(cp, threshold=0.85)
    assert len([ax for ax in fig.axes if ax.get_title()]) == 4
    for scenario in ("env-a", "env-b"):
        for formulation in ("paper", "arrive"):
            ax = panel(fig, f"{scenario}, {formulation}")
            (threshold,) = by_gid(ax, "threshold")
            assert np.allclose(threshold.get_ydata(), 0.85)
            for algorithm in ALGORITHMS:
                rows = cp[(cp["scenario"] == scenario) & (cp["formulation"] == formulation)
                          & (cp["algorithm"] == algorithm)]
                (line,) = by_gid(ax, f"mean:{algorithm}")
                assert np.allclose(line.get_xdata(), np.arange(10, 101, 10))
                expected = [loop_mean_half(list(rows.loc[rows["episode"] == e, "quality"]))
                            for e in range(10, 101, 10)]
                assert np.allclose(line.get_ydata(), [m for m, _ in expected])
                (band,) = by_gid(ax, f"band:{algorithm}")
                vertices = np.concatenate([p.vertices for p in band.get_paths()])
                for e, (m, h) in zip(range(10, 101, 10), expected, strict=True):
                    ys = vertices[np.isclose(vertices[:, 0], e), 1]
                    # drawn within [0, 1], where q lies
                    assert np.isclose(ys, min(m + h, 1.0)).any()
                    assert np.isclose(ys, max(m - h, 0.0)).any()
    assert any("greedy quality" in ax.get_ylabel() for ax in fig.axes)


def test_greedy_quality_bands_are_drawn_within_0_and_1() -> None:
    """Qualities near 1 (and near 0) over few seeds: the 95 % intervals reach past [0, 1];
    the drawn bands stop at 0 and 1, the intervals themselves are kept."""
    rows = [("qirl", "s", "paper", seed, e, q)
            for seed, qs in enumerate([[1.0, 0.0], [1.0, 0.1], [0.6, 0.0]])
            for e, q in zip((10, 20), qs, strict=True)]
    cp = pd.DataFrame(rows, columns=["algorithm", "scenario", "formulation", "seed",
                                     "episode", "quality"])
    # episode 10: 1, 1, 0.6 -> mean 0.8667 + 4.303 * 0.2309 / sqrt(3) = 1.44 above 1;
    # episode 20: 0, 0.1, 0 -> mean 0.0333 - 4.303 * 0.0577 / sqrt(3) = -0.11 below 0
    high = loop_mean_half([1.0, 1.0, 0.6])
    low = loop_mean_half([0.0, 0.1, 0.0])
    assert high[0] + high[1] > 1.4
    assert low[0] - low[1] < -0.1
    stats = plots.quality_by_checkpoint(cp)
    assert stats.loc[10, "half_width"] == pytest.approx(high[1])  # not clipped
    fig = plots.fig_greedy_quality(cp)
    (band,) = by_gid(panel(fig, "s, paper"), "band:qirl")
    ys = np.concatenate([p.vertices for p in band.get_paths()])[:, 1]
    assert ys.min() == 0.0
    assert ys.max() == 1.0
    assert ((ys >= 0.0) & (ys <= 1.0)).all()


def test_figures_never_mix_tunings() -> None:
    both = pd.concat([synthetic_checkpoints("tuned"), synthetic_checkpoints("paper", shift=0.3)])
    assert tunings(both) == ["tuned", "paper"]
    assert tunings(synthetic_checkpoints()) == ["tuned"]  # no column: all tuned
    assert of_tuning(synthetic_checkpoints(), "paper").empty
    for tuning, shift in (("tuned", 0.0), ("paper", 0.3), (None, 0.0)):
        fig = plots.fig_greedy_quality(both, tuning=tuning)
        ax = panel(fig, "env-b, paper")
        (line,) = by_gid(ax, "mean:qirl-grover")
        alone = plots.fig_greedy_quality(synthetic_checkpoints(shift=shift))
        (reference,) = by_gid(panel(alone, "env-b, paper"), "mean:qirl-grover")
        assert np.allclose(line.get_ydata(), reference.get_ydata())
    with pytest.raises(ValueError, match="tuning = 'other'"):
        plots.fig_greedy_quality(both, tuning="other")


# ---------------------------------------------------------------------------------------------
# Fig. 3(a) over the optimum, the two-cell loop under paper
# ---------------------------------------------------------------------------------------------
def tiny_episodes(tiny: Scenario) -> tuple[pd.DataFrame, pd.DataFrame]:
    rng = np.random.default_rng(9)
    rows = [("qirl", "tiny", f, s, e, float(rng.uniform(1, 5)), 10, False)
            for f in ("paper", "arrive") for s in range(3) for e in range(1, 21)]
    episodes = pd.DataFrame(rows, columns=["algorithm", "scenario", "formulation", "seed",
                                           "episode", "return", "length", "reached"])
    optima = pd.DataFrame({"scenario": ["tiny", "tiny"], "formulation": ["paper", "arrive"],
                           "optimum_return": [8.0, 6.0]})
    return episodes, optima


def test_fig3a_is_over_the_optimum_with_the_loop_under_paper(tiny: Scenario) -> None:
    episodes, optima = tiny_episodes(tiny)
    fig = plots.fig3a_returns(episodes, optima, smoothing=1, scenarios={"tiny": tiny})
    for formulation, optimum in (("paper", 8.0), ("arrive", 6.0)):
        ax = panel(fig, f"tiny, {formulation}")
        rows = episodes[episodes["formulation"] == formulation]
        (line,) = by_gid(ax, "mean:qirl")
        means = [rows.loc[rows["episode"] == e, "return"].mean() / optimum
                 for e in range(1, 21)]
        assert np.allclose(line.get_ydata(), means)
        loops = by_gid(ax, "loop")
        if formulation == "paper":
            (loop,) = loops
            assert np.allclose(loop.get_ydata(), loiter_return(tiny)[0] / 8.0)
            assert loop.get_label() == LOOP_LABEL
        else:
            assert not loops  # a loop never arrives: no line under arrive
    legend_texts = [t.get_text().replace("\n", " ") for t in fig.legends[0].get_texts()]
    assert LOOP_LABEL in legend_texts
    assert "not a proven best" in LOOP_LABEL
    assert all(ax.get_ylabel() in ("", "return / optimum") for ax in fig.axes)


def test_fig3a_draws_no_curve_without_an_optimum_to_divide_by(tiny: Scenario) -> None:
    episodes, optima = tiny_episodes(tiny)
    for table, empty in ((optima.assign(optimum_return=0.0), ("paper", "arrive")),
                         (optima[optima["formulation"] == "paper"], ("arrive",))):
        fig = plots.fig3a_returns(episodes, table)
        for formulation in ("paper", "arrive"):
            ax = panel(fig, f"tiny, {formulation}")
            drawn = bool(by_gid(ax, "mean:qirl"))
            assert drawn == (formulation not in empty)
            assert bool(by_gid(ax, "no-optimum")) == (formulation in empty)


# ---------------------------------------------------------------------------------------------
# Visit maps over all seeds
# ---------------------------------------------------------------------------------------------
TRAJECTORIES = [
    [(0, 2), (1, 2), (2, 2), (2, 1), (2, 0)],
    [(0, 2), (1, 2), (1, 1), (1, 2), (1, 1), (1, 2)],
    [(0, 2), (0, 1), (0, 0), (1, 0), (2, 0)],
    [(0, 2), (0, 2), (1, 2), (1, 1), (2, 1), (2, 0)],
]


def visit_runs() -> pd.DataFrame:
    rows = []
    for algorithm in ("qirl", "qlearning-egreedy"):
        for seed, t in enumerate(TRAJECTORIES if algorithm == "qirl" else TRAJECTORIES[:2]):
            rows.append({"algorithm": algorithm, "seed": seed, "quality": 0.1 * seed,
                         "reached": t[-1] == (2, 0), "trajectory": json.dumps(t)})
    return pd.DataFrame(rows)


def brute_force_visits(trajectories: list[list[tuple[int, int]]]) -> np.ndarray:
    counts = np.zeros((3, 3), dtype=int)
    for ix in range(3):
        for iy in range(3):
            counts[ix, iy] = sum(any(c == (ix, iy) for c in t) for t in trajectories)
    return counts


def test_seed_visits_against_brute_force(tiny: Scenario) -> None:
    runs = visit_runs()
    qirl = runs[runs["algorithm"] == "qirl"]
    counts = plots.seed_visits(qirl, tiny.cells)
    assert np.array_equal(counts, brute_force_visits(TRAJECTORIES))
    assert counts[0, 2] == 4  # the start: every seed, once each however often it stays
    fig = plots.fig3_trajectories(tiny, runs, TRAJECTORIES[2])
    for algorithm, trajectories in (("qirl", TRAJECTORIES), ("qlearning-egreedy",
                                                              TRAJECTORIES[:2])):
        (ax,) = [ax for ax in fig.axes if by_gid(ax, f"seed-visits:{algorithm}")]
        (image,) = by_gid(ax, f"seed-visits:{algorithm}")
        assert isinstance(image, AxesImage)
        assert image.origin == "lower"
        share = brute_force_visits(trajectories) / len(trajectories)
        assert np.allclose(np.asarray(image.get_array()), share.T)  # rows are y
        assert f"all {len(trajectories)} seeds" in ax.get_title()
    with pytest.raises(ValueError, match=r"cell \[5, 0\]"):
        plots.seed_visits(pd.DataFrame({"trajectory": ["[[5, 0]]"]}), tiny.cells)


# ---------------------------------------------------------------------------------------------
# Users numbered; labels that cover no marker
# ---------------------------------------------------------------------------------------------
def marker_points(ax: Axes) -> list[tuple[float, float]]:
    points = []
    for gid in ("users", "start", "destination"):
        (line,) = by_gid(ax, gid)
        points += [tuple(ax.transData.transform((x, y)))
                   for x, y in zip(line.get_xdata(), line.get_ydata(), strict=True)]
    return points


def check_labels_cover_no_marker(fig: Figure, scenario: Scenario) -> int:
    renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    fig.canvas.draw()
    checked = 0
    for ax in fig.axes:
        if not by_gid(ax, "users"):
            continue
        numbers = by_gid(ax, "user-numbers")
        # users from 0, as in the scenario files' keys, scenario show and plan
        assert [t.get_text() for t in numbers] == [str(k) for k in range(len(scenario.users))]
        stars = by_gid(ax, "users")[0]
        xy = np.column_stack([stars.get_xdata(), stars.get_ydata()])
        assert np.allclose(xy, [u.position_m[:2] for u in scenario.users])  # scenario order
        for k, text in enumerate(numbers):
            # each number is nearer its own star than any other star
            d = np.hypot(*(xy - np.asarray(text.get_position())).T)
            assert int(np.argmin(d)) == k
        points = marker_points(ax)
        for gid in LABEL_GIDS:
            for text in by_gid(ax, gid):
                box = text.get_window_extent(renderer)
                for x, y in points:
                    assert not box.contains(x, y), (gid, text.get_text(), ax.get_title())
                checked += 1
    return checked


LOOPS_OVER_USERS = {
    # shuttles on or next to user cells (hundreds of visits: boxed), and short visits in them
    "paper-env1": [[(0, 9), (1, 9), (1, 8), (2, 8), (3, 8), (3, 7)] + [(3, 6), (3, 7)] * 440,
                   [(0, 9), (1, 9), (2, 9), (3, 9), (3, 8), (3, 7), (4, 7), (5, 7), (5, 6),
                    (5, 5), (5, 4), (5, 5), (5, 4), (5, 5)],
                   [(0, 9), (0, 8), (0, 7)] + [(1, 7), (1, 6)] * 400 + [(1, 5), (1, 4)] * 40],
    "paper-env2": [[(0, 9), (1, 9), (2, 9), (3, 9), (4, 9), (5, 9), (5, 8)]
                   + [(6, 8), (7, 8)] * 440,
                   [(0, 9), (1, 9), (2, 9), (3, 9), (4, 9), (5, 9), (6, 9), (7, 9), (7, 8),
                    (7, 7), (6, 7), (7, 7), (6, 7), (7, 7)],
                   [(0, 9)] + [(1, 9), (2, 9)] * 300 + [(3, 9), (4, 9), (5, 9), (6, 9)]
                   + [(6, 8), (6, 7)] * 100],
}


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["paper-env1", "paper-env2"])
def test_users_numbered_and_no_label_covers_a_marker(preset: str) -> None:
    scenario = Scenario.load(preset)
    trajectories = LOOPS_OVER_USERS[preset]
    runs = pd.DataFrame([{"algorithm": a, "seed": s, "quality": 0.5, "reached": False,
                          "trajectory": json.dumps(t)}
                         for a in ("qirl", "qlearning-boltzmann")
                         for s, t in enumerate(trajectories)])
    checked = 0
    for seed in range(len(trajectories)):
        fig = plots.fig3_trajectories(scenario, runs, trajectories[0], seed=seed)
        assert by_gid(fig.axes[0], "users")
        checked += check_labels_cover_no_marker(fig, scenario)
    # the policy map's numbers too
    fig = plots.qirl_policy_map(scenario, np.full((scenario.n_cells, 4), 0.25), "paper")
    checked += check_labels_cover_no_marker(fig, scenario)
    assert checked > 40  # numbers on every map and visit labels: the test saw labels


# ---------------------------------------------------------------------------------------------
# Policy maps: states never visited are masked
# ---------------------------------------------------------------------------------------------
def masked_cells(ax: Axes) -> set[tuple[int, int]]:
    cells = set()
    for collection in by_gid(ax, "not-visited"):
        for path in collection.get_paths():
            x0, y0 = path.vertices.min(axis=0)
            cells.add((round(x0 / CELL), round(y0 / CELL)))
    return cells


def arrow_cells(ax: Axes) -> set[tuple[int, int]]:
    (quiver,) = by_gid(ax, "policy")
    return {(math.floor(x / CELL), math.floor(y / CELL)) for x, y in quiver.get_offsets()}


def test_unvisited_states_rule() -> None:
    p = np.random.default_rng(1).dirichlet(np.ones(4), size=5)
    p[[1, 3]] = 0.25
    assert plots.unvisited_states(p).tolist() == [False, True, False, True, False]
    visits = np.array([4, 0, 0, 7, 1])  # counts decide where given: state 3 was visited
    assert plots.unvisited_states(p, visits).tolist() == [False, True, True, False, False]
    with pytest.raises(ValueError, match="visits: shape"):
        plots.unvisited_states(p, visits[:3])


@pytest.mark.parametrize("formulation", ["paper", "arrive"])
def test_policy_map_masks_the_states_a_trained_qirl_never_left(tiny: Scenario,
                                                               formulation: str) -> None:
    result = train(tiny, "qirl", 3, seed=4, formulation=formulation)
    tables = result.agent.tables
    p, visits = np.asarray(tables["probabilities"]), np.asarray(tables["visits"])
    never = visits == 0
    assert never.any()  # three short episodes leave states unvisited (the destination too)
    assert np.array_equal(never, np.all(p == 0.25, axis=1))  # both definitions agree here
    fig = plots.qirl_policy_map(tiny, p, formulation, visits=visits)
    n = tiny.n_cells
    parts = [ax for ax in fig.axes if by_gid(ax, "policy")]
    assert len(parts) == (1 if formulation == "paper" else 2)
    destination = tiny.destination_cell
    for part, ax in enumerate(parts):
        rows = range(part * n, (part + 1) * n)
        expected_masked = {divmod(s - part * n, 3) for s in rows
                           if never[s] and divmod(s - part * n, 3) != destination}
        assert masked_cells(ax) == expected_masked
        visited = {divmod(s - part * n, 3) for s in rows
                   if not never[s] and divmod(s - part * n, 3) != destination}
        assert arrow_cells(ax) == visited
        for collection in by_gid(ax, "not-visited"):
            assert mcolors.same_color(collection.get_facecolor()[0], plots_grey())
    texts = [t.get_text() for t in fig.legends[0].get_texts()]
    assert any("not visited" in t for t in texts)


def plots_grey() -> str:
    from uavqirl.reporting.style import NOT_VISITED_COLOUR

    return NOT_VISITED_COLOUR


# ---------------------------------------------------------------------------------------------
# The report's Results figures, per tuning
# ---------------------------------------------------------------------------------------------
def two_tuning_data(tiny: Scenario) -> ReportData:
    episodes, optima = tiny_episodes(tiny)
    optima = optima.assign(optimum_return_trajectory=json.dumps(TRAJECTORIES[0]),
                           esutr_optimum=1.0, esutr_trajectory=json.dumps(TRAJECTORIES[0]),
                           shortest_path_esutr=0.9)
    runs, checkpoints = [], []
    for tuning in ("tuned", "paper"):
        for formulation in ("paper", "arrive"):
            for seed, t in enumerate(TRAJECTORIES[:3]):
                runs.append({"algorithm": "qirl", "scenario": "tiny",
                             "formulation": formulation, "tuning": tuning, "seed": seed,
                             "episodes": 20, "final_return": 3.0, "quality": 0.3 * seed,
                             "greedy_esutr": None, "reached": t[-1] == (2, 0),
                             "trajectory": json.dumps(t if tuning == "tuned" else t[:3]),
                             "wall_s": 0.1, "data_bits": 1.0,
                             "user_mean_rate_bps": "[0.1, 0.2]"})
                checkpoints += [{"algorithm": "qirl", "scenario": "tiny",
                                 "formulation": formulation, "tuning": tuning, "seed": seed,
                                 "episode": e, "quality": 0.5} for e in (10, 20)]
    episodes = pd.concat([episodes.assign(tuning="tuned"), episodes.assign(tuning="paper")])
    return ReportData(episodes=episodes, checkpoints=pd.DataFrame(checkpoints),
                      runs=pd.DataFrame(runs), optima=optima, scenarios={"tiny": tiny})


def test_results_figures_one_tuning_each(tiny: Scenario) -> None:
    data = two_tuning_data(tiny)
    tables = report_tables(data)
    blocks = overview_figures(data, tables, threshold=0.9, confidence=0.95, smoothing=5)
    assert [b.name for b in blocks] == ["greedy_quality", "fig3a_returns",
                                        "greedy_quality_paper", "fig3a_returns_paper"]
    assert all("(tuned)" in b.heading for b in blocks[:2])
    assert all("`paper` runs only" in b.caption for b in blocks[2:])
    for tuning in ("tuned", "paper"):
        (block,) = setting_figures(data, tables, "tiny", "paper", tuning)
        (ax,) = [ax for ax in block.figure.axes if by_gid(ax, "seed-visits:qirl")]
        (image,) = by_gid(ax, "seed-visits:qirl")
        trajectories = [t if tuning == "tuned" else t[:3] for t in TRAJECTORIES[:3]]
        assert np.allclose(np.asarray(image.get_array()),
                           (brute_force_visits(trajectories) / 3).T)


@pytest.mark.slow
def test_report_draws_each_tuning_apart(tiny: Scenario, tmp_path: Any) -> None:
    from uavqirl.reporting.documents.report import build_report

    paths = build_report(two_tuning_data(tiny), tmp_path)
    names = sorted(p.name for p in paths.figures if p.suffix == ".png")
    assert names == sorted(["greedy_quality.png", "fig3a_returns.png",
                            "greedy_quality_paper.png", "fig3a_returns_paper.png",
                            "fig3_trajectories_tiny_paper.png",
                            "fig3_trajectories_tiny_arrive.png",
                            "fig3_trajectories_tiny_paper_paper.png",
                            "fig3_trajectories_tiny_arrive_paper.png"])
    text = paths.markdown.read_text(encoding="utf-8")
    for heading in ("tiny · paper · tuned", "tiny · paper · paper", "tiny · arrive · tuned",
                    "tiny · arrive · paper"):
        assert f"### {heading}\n" in text
