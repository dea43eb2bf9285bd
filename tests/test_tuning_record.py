"""The committed tuning record (benchmarks/tuning_record.json): a fair tuning, stated.

Checked from the record's own entries, counted and recomputed here: every learner had the same
budget (configurations x layouts x seeds x episodes x formulations), searched gamma over the
same values and the same kinds of parameters on grids of equal spread, on the same random
layouts (none a preset) with the same seeds; the winner follows from the per-layout figures by
the stated objective; and the defaults the record settles on are the learners' defaults now.
"""

from __future__ import annotations

import itertools
import json
import math
import statistics
from pathlib import Path
from typing import Any

import pytest

from uavqirl.agents import get_algorithm
from uavqirl.experiments.sweeps.sweep import random_layouts
from uavqirl.model.scenarios.scenario import Scenario, preset_names

RECORD = Path(__file__).resolve().parents[1] / "benchmarks" / "tuning_record.json"
EXPLORATION = {"qirl": "k", "qlearning-egreedy": "epsilon_final",
               "qlearning-boltzmann": "tau_initial"}


@pytest.fixture(scope="module")
def record() -> dict[str, Any]:
    data: dict[str, Any] = json.loads(RECORD.read_text(encoding="utf-8"))
    return data


def learners(record: dict[str, Any]) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = record["learners"]
    return out


def test_every_builtin_learner_is_tuned_or_shares_a_tuned_spec(record: dict[str, Any]) -> None:
    tuned = set(learners(record))
    assert tuned == set(EXPLORATION)
    for name, source in record["shares"].items():
        assert source in tuned
        assert get_algorithm(name).hyperparameters == get_algorithm(source).hyperparameters


def test_budgets_are_equal_counted_from_the_entries(record: dict[str, Any]) -> None:
    budgets = set()
    for name, entry in learners(record).items():
        configs = entry["configurations"]
        n_layouts, n_seeds = len(entry["layouts"]), len(entry["seeds"])
        n_forms = len(record["formulations"])
        for c in configs:  # every configuration ran every layout, seed and formulation
            assert c["runs"] == n_layouts * n_seeds * n_forms, name
            assert c["layouts"] == n_layouts
            for f in record["formulations"]:
                assert len(c[f]["per_layout_quality"]) == n_layouts
        counted = (len(configs), n_layouts, n_seeds, record["episodes"], n_forms)
        stated = entry["budget"]
        assert counted == (stated["configurations"], stated["layouts"], stated["seeds"],
                           stated["episodes"], stated["formulations"])
        budgets.add(counted)
    assert len(budgets) == 1
    assert math.prod(budgets.pop()[:3]) >= 27 * 8  # not a trivially small search


def test_same_layouts_and_seeds_for_every_learner(record: dict[str, Any]) -> None:
    entries = list(learners(record).values())
    assert all(e["layouts"] == entries[0]["layouts"] for e in entries)
    assert all(e["seeds"] == entries[0]["seeds"] == record["seeds"] for e in entries)
    assert entries[0]["layouts"] == [lay["name"] for lay in record["layout_sets"]["train"]]


def _odds(x: float) -> float:
    return x / (1.0 - x)


def test_same_kinds_of_parameters_gamma_for_all_and_equal_spread(record: dict[str, Any]) -> None:
    for name, entry in learners(record).items():
        space = entry["search_space"]
        assert list(space) == ["gamma", "alpha", EXPLORATION[name]]
        assert space["gamma"] == [0.95, 0.99, 1.0]
        specs = {h.name: h for h in get_algorithm(name).hyperparameters}
        for param in ("alpha", EXPLORATION[name]):
            values = space[param]
            assert len(values) == 3
            # on (0, 1) the spread is in the odds, on (0, inf) in the value itself
            unit = specs[param].high == 1.0
            t = [_odds(v) if unit else v for v in values]
            for lo, hi in itertools.pairwise(t):
                assert math.log10(hi / lo) == pytest.approx(0.5, abs=0.01), (name, param)
            # centred on the previous defaults
            assert values[1] == entry["previous_defaults"][param]
        # the configurations are the full product, every other hyperparameter fixed
        keys = list(space)
        got = sorted(tuple(c["hyperparameters"][k] for k in keys)
                     for c in entry["configurations"])
        assert got == sorted(itertools.product(*(space[k] for k in keys)))
        for c in entry["configurations"]:
            rest = {k: v for k, v in c["hyperparameters"].items() if k not in keys}
            assert rest == {k: v for k, v in entry["previous_defaults"].items()
                            if k not in keys}


def test_no_layout_is_a_preset(record: dict[str, Any]) -> None:
    presets = {n: Scenario.load(n) for n in preset_names()}
    preset_positions = {tuple(map(tuple, (u.position_m for u in sc.users)))
                        for sc in presets.values()}
    for set_name, layouts in record["layout_sets"].items():
        for lay in layouts:
            assert lay["name"] not in presets
            assert tuple(map(tuple, lay["positions_m"])) not in preset_positions
            assert len(lay["positions_m"]) == lay["users"]
            if lay["base"] in presets:  # made by random_layouts from the preset's area
                made = random_layouts(presets[lay["base"]], lay["index"] + 1, lay["users"],
                                      lay["seed"])[lay["index"]]
                assert made.name == lay["name"]
                assert [list(u.position_m) for u in made.users] == lay["positions_m"]
        names = [lay["name"] for lay in layouts]
        assert len(set(names)) == len(names), set_name
    train = {lay["name"] for lay in record["layout_sets"]["train"]}
    assert not train & {lay["name"] for lay in record["layout_sets"]["heldout"]}


def _speed(x: float | None) -> float:
    return math.inf if x is None else x


def _winner(scores: list[dict[str, Any]], tie: float) -> int:
    """The stated rule, written out: best objective; within ``tie``: fastest, then best."""
    top = max(s["objective"] for s in scores)
    best_i = -1
    for i, s in enumerate(scores):
        if s["objective"] < top - tie:
            continue
        if best_i < 0:
            best_i = i
            continue
        b = scores[best_i]
        if (_speed(s["speed"]) < _speed(b["speed"])
                or (_speed(s["speed"]) == _speed(b["speed"])
                    and s["objective"] > b["objective"])):
            best_i = i
    return best_i


def test_the_objective_recomputes_and_names_the_chosen(record: dict[str, Any]) -> None:
    for name, entry in learners(record).items():
        for c in entry["configurations"]:
            medians = [q for f in record["formulations"] for q in c[f]["per_layout_quality"]]
            assert c["objective"] == pytest.approx(statistics.fmean(medians), abs=1e-12)
            for f in record["formulations"]:
                assert c[f]["quality"] == pytest.approx(
                    statistics.fmean(c[f]["per_layout_quality"]), abs=1e-12)
        assert entry["chosen"] == _winner(entry["configurations"], record["tie"]), name


def test_the_heldout_check_decides_and_the_defaults_are_the_record(record: dict[str, Any]
                                                                   ) -> None:
    for name, entry in learners(record).items():
        check = entry["heldout"]
        chosen = entry["configurations"][entry["chosen"]]["hyperparameters"]
        pair = [check["chosen"], check["previous"]]
        assert check["adopted"] == ("chosen" if _winner(pair, record["tie"]) == 0
                                    else "previous")
        expected = chosen if check["adopted"] == "chosen" else entry["previous_defaults"]
        assert entry["defaults"] == expected
        # the record's defaults are the learner's defaults now (and of whoever shares them)
        sharing = [name] + [n for n, s in record["shares"].items() if s == name]
        for learner in sharing:
            cls = get_algorithm(learner)
            defaults = cls.resolve_hyperparameters(None)
            if "anneal_episodes" in defaults:  # the tuning anneals over its episodes
                assert record["episodes"] == defaults["anneal_episodes"]
            assert entry["defaults"] == defaults, learner
