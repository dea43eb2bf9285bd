"""Sweep files (docs/sweep.md): parsing, defaults, expansion into runs, errors, run ids.

Nothing here trains: a sweep file is checked up to the `RunSpec`s it expands into.
"""

from __future__ import annotations

import copy
import itertools
import math
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import tomli_w

from uavqirl.agents import ALGORITHMS, get_algorithm
from uavqirl.experiments.runs import RunSpec, resolve_params
from uavqirl.experiments.storage.store import ResultsDir, StoreError, write_run_shard
from uavqirl.experiments.sweeps.sweep import (
    ALGORITHM_KEYS,
    DISTRIBUTION_KEYS,
    RANDOM_LAYOUT_KEYS,
    RANDOM_SAMPLE_KEYS,
    RESULT_KEYS,
    SWEEP_KEYS,
    Sweep,
    SweepError,
    load_sweep,
    parse_sweep,
    random_layouts,
    results,
    run_specs,
    sweep_spec_info,
)
from uavqirl.model.scenarios.scenario import Scenario, preset_text

MINIMAL = """\
[sweep]
episodes = 200
seeds = 3
scenarios = ["paper-env1", "paper-env2"]

[[sweep.algorithm]]
name = "qirl"

[[sweep.algorithm]]
name = "qlearning-egreedy"
"""

BASE: dict[str, Any] = {"sweep": {"episodes": 10, "seeds": 2, "scenarios": ["paper-env1"],
                                  "algorithm": [{"name": "qirl"}]}}


def write(folder: Path, text: str, name: str = "sweep.toml") -> Path:
    path = folder / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path


def assert_refused_in_one_line(path: Path, expected: list[str]) -> None:
    """Loading ``path`` fails with one line that names the file and holds every fragment."""
    with pytest.raises(SweepError) as info:
        load_sweep(path)
    message = str(info.value)
    assert message.startswith(f"{path}: ")
    assert "\n" not in message
    for fragment in expected:
        assert fragment in message, message


def sweep_of(folder: Path, sweep: dict[str, Any], name: str = "sweep.toml") -> Sweep:
    return load_sweep(write(folder, tomli_w.dumps({"sweep": sweep}), name))


def with_sweep(**changes: Any) -> dict[str, Any]:
    """BASE's [sweep] with keys replaced (a value of None removes the key)."""
    out = copy.deepcopy(BASE["sweep"])
    for k, v in changes.items():
        if v is None:
            out.pop(k, None)
        else:
            out[k] = v
    return out


def scenario_file(folder: Path, name: str, stem: str | None = None,
                  formulation: str = "paper") -> Path:
    """A copy of paper-env1 named ``name``, with the given [mdp] formulation."""
    text = preset_text("paper-env1").replace('name = "paper-env1"', f'name = "{name}"')
    text = text.replace('formulation = "paper"', f'formulation = "{formulation}"')
    return write(folder, text, f"{stem or name}.toml")


def defaults(algorithm: str) -> dict[str, Any]:
    return {h.name: h.default for h in get_algorithm(algorithm).hyperparameters}


# ---------------------------------------------------------------------------------------------
# A minimal file, defaults, seeds
# ---------------------------------------------------------------------------------------------
def test_minimal_file_and_its_defaults(tmp_path: Path) -> None:
    sweep = load_sweep(write(tmp_path, MINIMAL))
    assert sweep.episodes == 200
    assert sweep.seeds == (0, 1, 2)
    assert sweep.formulations is None
    assert sweep.checkpoint_every == 50
    assert sweep.threshold == 0.9
    assert [e.scenario.name for e in sweep.scenarios] == ["paper-env1", "paper-env2"]
    assert all(e.path is None for e in sweep.scenarios)  # presets have no file
    assert [a.name for a in sweep.algorithms] == ["qirl", "qlearning-egreedy"]
    for alg in sweep.algorithms:  # one setting: every default
        assert alg.settings == (tuple(sorted(defaults(alg.name).items())),)
    runs = sweep.runs()
    assert len(runs) == 2 * 2 * 3
    assert {(r.scenario.name, r.algorithm, r.seed) for r in runs} == set(
        itertools.product(["paper-env1", "paper-env2"], ["qirl", "qlearning-egreedy"], range(3)))
    for r in runs:
        assert r.episodes == 200
        assert r.checkpoint_every == 50
        assert r.threshold == 0.9
        assert r.formulation == "paper"
        assert r.hyperparameters == defaults(r.algorithm)


def test_formulations_default_to_each_scenarios_own(tmp_path: Path) -> None:
    scenario_file(tmp_path, "arrives", formulation="arrive")
    sweep = sweep_of(tmp_path, with_sweep(scenarios=["paper-env1", "arrives.toml"]))
    own = {r.scenario.name: r.formulation for r in sweep.runs()}
    assert own == {"paper-env1": "paper", "arrives": "arrive"}
    # A formulations list overrides the scenarios' own, for every scenario.
    sweep = sweep_of(tmp_path, with_sweep(scenarios=["paper-env1", "arrives.toml"],
                                          formulations=["arrive", "paper"]))
    assert sweep.formulations == ("arrive", "paper")
    pairs = sorted((r.scenario.name, r.formulation) for r in sweep.runs() if r.seed == 0)
    assert pairs == [("arrives", "arrive"), ("arrives", "paper"),
                     ("paper-env1", "arrive"), ("paper-env1", "paper")]


@pytest.mark.parametrize(("seeds", "expected"), [(1, (0,)), (4, (0, 1, 2, 3)),
                                                 ([7], (7,)), ([5, 0, 12], (5, 0, 12))])
def test_seeds_as_a_count_or_a_list(tmp_path: Path, seeds: Any,
                                    expected: tuple[int, ...]) -> None:
    sweep = sweep_of(tmp_path, with_sweep(seeds=seeds))
    assert sweep.seeds == expected
    assert [r.seed for r in sweep.runs()] == list(expected)


def test_optional_keys_are_read(tmp_path: Path) -> None:
    sweep = sweep_of(tmp_path, with_sweep(checkpoint_every=25, threshold=0.75))
    assert (sweep.checkpoint_every, sweep.threshold) == (25, 0.75)
    assert all(r.checkpoint_every == 25 and r.threshold == 0.75 for r in sweep.runs())
    assert sweep_of(tmp_path, with_sweep(threshold=1)).threshold == 1.0


# ---------------------------------------------------------------------------------------------
# Grids
# ---------------------------------------------------------------------------------------------
def test_grid_is_the_cartesian_product_with_defaults_filled(tmp_path: Path) -> None:
    grid: dict[str, list[Any]] = {"alpha": [0.1, 0.5], "schedule": ["linear", "exponential"],
            "anneal_episodes": [100, 200, 300]}
    sweep = sweep_of(tmp_path, with_sweep(
        algorithm=[{"name": "qlearning-egreedy", "grid": grid}]))
    base = defaults("qlearning-egreedy")
    expected = {tuple(sorted({**base, **dict(zip(grid, values, strict=True))}.items()))
                for values in itertools.product(*grid.values())}
    (alg,) = sweep.algorithms
    assert len(alg.settings) == 12
    assert set(alg.settings) == expected
    runs = sweep.runs()
    assert len(runs) == 12 * 2
    assert {tuple(sorted(r.hyperparameters.items())) for r in runs} == expected


def test_grid_scalar_values_and_repeats(tmp_path: Path) -> None:
    # A scalar is a one-value axis; repeated values (also 2000 and 2000.0) give one setting.
    sweep = sweep_of(tmp_path, with_sweep(algorithm=[
        {"name": "qlearning-boltzmann",
         "grid": {"alpha": 0.3, "anneal_episodes": [2000, 2000.0, 50]}}]))
    (alg,) = sweep.algorithms
    got = sorted(dict(s)["anneal_episodes"] for s in alg.settings)
    assert got == [50, 2000]
    assert all(isinstance(v, int) for v in got)
    assert all(dict(s)["alpha"] == 0.3 for s in alg.settings)


def test_same_setting_in_two_algorithm_tables_runs_once(tmp_path: Path) -> None:
    sweep = sweep_of(tmp_path, with_sweep(algorithm=[
        {"name": "qirl", "grid": {"alpha": [0.000158, 0.2]}}, {"name": "qirl"}]))
    runs = sweep.runs()
    assert len(runs) == 2 * 2  # alpha 0.000158 is the default: the second table adds nothing
    assert len({r.run_id for r in runs}) == len(runs)


# ---------------------------------------------------------------------------------------------
# A hyperparameter set as the settings' base (sweep.hyperparameters)
# ---------------------------------------------------------------------------------------------
SET_FILE = """\
format = "uavqirl-hyperparameter-set"
version = 1
name = "base"
[hyperparameters.qirl]
alpha = 0.002
gamma = 0.9
k = 0.05
[hyperparameters.qlearning-egreedy]
alpha = 0.4
anneal_episodes = 7
"""


def test_a_set_file_is_the_base_of_the_grid_relative_to_the_sweep_file(tmp_path: Path) -> None:
    write(tmp_path / "sets", SET_FILE, "base.toml")
    sweep = sweep_of(tmp_path / "sweeps", with_sweep(
        hyperparameters="../sets/base.toml",
        algorithm=[{"name": "qirl", "grid": {"k": [0.3, 0.5]}},
                   {"name": "qirl-grover"},
                   {"name": "qlearning-egreedy", "grid": {"alpha": 0.6}}]))
    qirl = {"alpha": 0.002, "alpha_schedule": "constant", "omega": 0.8, "gamma": 0.9}
    by_algorithm: dict[str, set[tuple[tuple[str, Any], ...]]] = {}
    for run in sweep.runs():
        by_algorithm.setdefault(run.algorithm, set()).add(tuple(sorted(run.params)))
    assert by_algorithm["qirl"] == {tuple(sorted({**qirl, "k": 0.3}.items())),
                                    tuple(sorted({**qirl, "k": 0.5}.items()))}
    # qirl-grover shares qirl's table: it takes the set's qirl values
    assert by_algorithm["qirl-grover"] == {tuple(sorted({**qirl, "k": 0.05}.items()))}
    # the set's anneal_episodes (7) survives; the grid's alpha overrides the set's
    (egreedy,) = by_algorithm["qlearning-egreedy"]
    assert dict(egreedy) == {**defaults("qlearning-egreedy"), "alpha": 0.6,
                             "anneal_episodes": 7}
    assert sweep.hyperparameter_set is not None
    assert sweep.hyperparameter_set.name == "file:base"
    info = sweep_spec_info(sweep)
    assert info["hyperparameter_set"]["path"] == str((tmp_path / "sets" / "base.toml").resolve())
    assert info["hyperparameter_set"]["values"]["qirl"] == {"alpha": 0.002, "gamma": 0.9,
                                                           "k": 0.05}


def test_the_tuned_set_anneals_over_the_sweeps_episodes(tmp_path: Path) -> None:
    sweep = sweep_of(tmp_path, with_sweep(hyperparameters="tuned", algorithm=[
        {"name": "qlearning-boltzmann"}, {"name": "qirl"}]))
    settings = {a.name: dict(s) for a in sweep.algorithms for s in a.settings}
    assert settings["qlearning-boltzmann"] == {**defaults("qlearning-boltzmann"),
                                               "anneal_episodes": 10}
    assert settings["qirl"] == defaults("qirl")
    # without the key: the defaults, and no record of a set
    plain = sweep_of(tmp_path, with_sweep(algorithm=[{"name": "qlearning-boltzmann"}]))
    assert dict(plain.algorithms[0].settings[0]) == defaults("qlearning-boltzmann")
    assert "hyperparameter_set" not in sweep_spec_info(plain)


@pytest.mark.parametrize(("value", "expected"), [
    ("fast", ['sweep.hyperparameters = "fast"', "no such set", "tuned, paper"]),
    ("missing.toml", ['sweep.hyperparameters = "missing.toml"', "missing.toml: no such "
                      "hyperparameter-set file"]),
    (3, ["sweep.hyperparameters = 3: must be a hyperparameter set name"]),
])
def test_a_bad_set_is_refused_in_one_line(tmp_path: Path, value: Any,
                                          expected: list[str]) -> None:
    path = write(tmp_path, tomli_w.dumps({"sweep": with_sweep(hyperparameters=value)}))
    assert_refused_in_one_line(path, expected)


def test_a_set_without_the_learner_is_refused_naming_the_algorithm(tmp_path: Path) -> None:
    write(tmp_path, SET_FILE, "base.toml")
    path = write(tmp_path, tomli_w.dumps({"sweep": with_sweep(
        hyperparameters="base.toml", algorithm=[{"name": "qlearning-boltzmann"}])}))
    with pytest.raises(SweepError) as info:
        load_sweep(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f'{path}: sweep.algorithm[0].name = "qlearning-boltzmann"')
    assert "no hyperparameters for qlearning-boltzmann (the set has: qirl, " \
           "qlearning-egreedy)" in message


# ---------------------------------------------------------------------------------------------
# Random samples
# ---------------------------------------------------------------------------------------------
def sample_of(tmp_path: Path, table: dict[str, Any], algorithm: str = "qlearning-egreedy",
              name: str = "sweep.toml") -> list[dict[str, Any]]:
    sweep = sweep_of(tmp_path, with_sweep(algorithm=[{"name": algorithm, "random": table}]),
                     name)
    return [dict(s) for s in sweep.algorithms[0].settings]


def test_random_sample_is_deterministic_and_within_ranges(tmp_path: Path) -> None:
    table = {"samples": 40, "seed": 3, "alpha": {"low": 0.05, "high": 0.5},
             "anneal_episodes": {"low": 10, "high": 12},
             "schedule": {"choices": ["linear", "exponential"]}}
    first = sample_of(tmp_path, table)
    assert first == sample_of(tmp_path, table)  # same file, same settings
    assert len(first) == 40
    for s in first:
        assert 0.05 <= s["alpha"] <= 0.5
        assert s["anneal_episodes"] in (10, 11, 12)
        assert isinstance(s["anneal_episodes"], int)
        assert s["schedule"] in ("linear", "exponential")
        for k, v in defaults("qlearning-egreedy").items():  # the rest: defaults
            if k not in table:
                assert s[k] == v
    assert {s["anneal_episodes"] for s in first} == {10, 11, 12}  # both ends reachable
    assert {s["schedule"] for s in first} == {"linear", "exponential"}
    other = sample_of(tmp_path, {**table, "seed": 4})
    assert [s["alpha"] for s in other] != [s["alpha"] for s in first]


def test_random_sample_does_not_depend_on_key_order(tmp_path: Path) -> None:
    table = {"samples": 5, "seed": 1, "alpha": {"low": 0.05, "high": 0.5},
             "gamma": {"low": 0.5, "high": 1.0}}
    reordered = {"gamma": {"high": 1.0, "low": 0.5}, "alpha": {"high": 0.5, "low": 0.05},
                 "seed": 1, "samples": 5}
    assert sample_of(tmp_path, table) == sample_of(tmp_path, reordered)
    # Each hyperparameter has its own stream: equal ranges still give different draws.
    same = sample_of(tmp_path, {"samples": 5, "alpha": {"low": 0.5, "high": 1.0},
                                "gamma": {"low": 0.5, "high": 1.0}})
    assert all(s["alpha"] != s["gamma"] for s in same)


def test_log_sampling_is_uniform_in_the_logarithm(tmp_path: Path) -> None:
    low, high, n = 1e-4, 1.0, 400
    log = [s["alpha"] for s in sample_of(
        tmp_path, {"samples": n, "alpha": {"low": low, "high": high, "log": True}})]
    lin = [s["alpha"] for s in sample_of(
        tmp_path, {"samples": n, "alpha": {"low": low, "high": high}})]
    assert all(low <= v <= high for v in log + lin)
    # Log-uniform on [1e-4, 1]: each decade holds a quarter; uniform: [1e-4, 1e-2) holds ~1 %.
    decades = [sum(10.0 ** (-4 + d) <= v < 10.0 ** (-3 + d) for v in log) for d in range(4)]
    assert all(abs(c / n - 0.25) < 0.08 for c in decades), decades
    assert sum(v < 1e-2 for v in lin) / n < 0.05
    # Integers on a log scale stay integers inside the range.
    ints = [s["anneal_episodes"] for s in sample_of(
        tmp_path, {"samples": 50, "anneal_episodes": {"low": 1, "high": 1000, "log": True}})]
    assert all(isinstance(v, int) and 1 <= v <= 1000 for v in ints)
    assert sum(v < 32 for v in ints) > 10  # a uniform draw would put ~3 % below 32


# ---------------------------------------------------------------------------------------------
# Random layouts
# ---------------------------------------------------------------------------------------------
def test_random_layouts() -> None:
    base = Scenario.load("paper-env1")
    five = random_layouts(base, 5, 6, seed=11)
    assert five == random_layouts(base, 5, 6, seed=11)  # deterministic
    three = random_layouts(base, 3, 6, seed=11)
    assert three == five[:3]  # layout i does not depend on the count
    assert random_layouts(base, 3, 6, seed=12)[0].users != five[0].users
    assert len({s.name for s in five}) == 5
    assert len({s.users for s in five}) == 5
    for s in five:
        assert len(s.users) == 6
        assert sum(u.bandwidth_hz for u in s.users) <= s.bandwidth_hz * (1 + 1e-12)
        for u in s.users:
            assert base.x_m[0] <= u.position_m[0] <= base.x_m[1]
            assert base.y_m[0] <= u.position_m[1] <= base.y_m[1]
            assert (u.power_w, u.noise_w) == (base.users[0].power_w, base.users[0].noise_w)
        # Everything but the users is the base's.
        assert s.to_dict() | {"name": 0, "users": 0} == base.to_dict() | {"name": 0, "users": 0}
    # Few users keep the base's bandwidth; many share B.
    assert {u.bandwidth_hz for u in random_layouts(base, 1, 2, 0)[0].users} == {2e6}
    assert {u.bandwidth_hz for u in random_layouts(base, 1, 8, 0)[0].users} == {10e6 / 8}
    with pytest.raises(ValueError, match="users = 0"):
        random_layouts(base, 1, 0, 0)


def test_random_layouts_in_a_sweep_file(tmp_path: Path) -> None:
    scenario_file(tmp_path / "scen", "wide")
    sweep = sweep_of(tmp_path, with_sweep(scenarios=[
        "paper-env2", {"random": 3, "users": 4, "seed": 7},
        {"random": 2, "users": 4, "seed": 7, "base": "scen/wide.toml"}]))
    names = [e.scenario.name for e in sweep.scenarios]
    assert len(names) == 6
    assert len(set(names)) == 6
    expected = random_layouts(Scenario.load("paper-env1"), 3, 4, 7)
    assert [e.scenario for e in sweep.scenarios[1:4]] == expected
    assert all(e.path is None for e in sweep.scenarios[1:])
    assert [e.scenario.users for e in sweep.scenarios[4:]] == [s.users for s in expected[:2]]
    assert len(sweep.runs()) == 6 * 2


# ---------------------------------------------------------------------------------------------
# Relative paths
# ---------------------------------------------------------------------------------------------
def test_relative_scenario_paths_resolve_against_the_sweep_file(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    project = tmp_path / "project"
    scenario_file(project / "scenarios", "mine")
    scenario_file(tmp_path, "beside", stem="beside")
    path = write(project / "sweeps", tomli_w.dumps({"sweep": with_sweep(scenarios=[
        "../scenarios/mine.toml", "../../beside.toml",
        {"random": 1, "users": 2, "seed": 0, "base": "../scenarios/mine.toml"}])}))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    sweep = load_sweep(path)
    mine, beside, layout = sweep.scenarios
    assert mine.scenario.name == "mine"
    assert beside.scenario.name == "beside"
    assert mine.path == str((project / "scenarios" / "mine.toml").resolve())
    assert beside.path == str((tmp_path / "beside.toml").resolve())
    assert layout.scenario.name.startswith("mine-random-")
    assert {r.scenario_path for r in sweep.runs()} == {mine.path, beside.path, None}
    # The same relative paths, read from the current folder, do not exist.
    with pytest.raises(SweepError, match=r"sweep\.scenarios\[0\]"):
        parse_sweep({"sweep": with_sweep(scenarios=["../scenarios/mine.toml"])}, "x.toml",
                    base_dir=elsewhere)


# ---------------------------------------------------------------------------------------------
# Errors: one line naming the file, the key, the value, what is allowed
# ---------------------------------------------------------------------------------------------
def _alg(**table: Any) -> dict[str, Any]:
    return with_sweep(algorithm=[{"name": "qirl", **table}])


ERRORS: list[tuple[str, Callable[[Path], dict[str, Any]], list[str]]] = [
    ("missing episodes", lambda d: with_sweep(episodes=None),
     ["missing required key sweep.episodes"]),
    ("missing seeds", lambda d: with_sweep(seeds=None), ["missing required key sweep.seeds"]),
    ("missing scenarios", lambda d: with_sweep(scenarios=None),
     ["missing required key sweep.scenarios"]),
    ("missing algorithm", lambda d: with_sweep(algorithm=None),
     ["missing required [[sweep.algorithm]] table"]),
    ("unknown key", lambda d: {**with_sweep(), "seed": 3},
     ["unknown key sweep.seed = 3", "did you mean seeds?", "valid: episodes, seeds"]),
    ("episodes zero", lambda d: with_sweep(episodes=0),
     ["sweep.episodes = 0: must be an integer >= 1"]),
    ("episodes float", lambda d: with_sweep(episodes=1.5),
     ["sweep.episodes = 1.5: must be an integer >= 1"]),
    ("episodes string", lambda d: with_sweep(episodes="10"),
     ['sweep.episodes = "10": must be an integer >= 1']),
    ("episodes bool", lambda d: with_sweep(episodes=True),
     ["sweep.episodes = true: must be an integer >= 1"]),
    ("seeds zero", lambda d: with_sweep(seeds=0),
     ["sweep.seeds = 0: must be a count N >= 1 (seeds 0..N-1) or a list"]),
    ("seeds string", lambda d: with_sweep(seeds="3"), ['sweep.seeds = "3": must be a count']),
    ("seeds empty", lambda d: with_sweep(seeds=[]),
     ["sweep.seeds = []: must name at least one seed"]),
    ("seed negative", lambda d: with_sweep(seeds=[1, -1]),
     ["sweep.seeds[1] = -1: must be an integer >= 0"]),
    ("seed repeated", lambda d: with_sweep(seeds=[1, 2, 1]),
     ["sweep.seeds[2] = 1: repeats an earlier seed"]),
    ("checkpoint_every", lambda d: with_sweep(checkpoint_every=0),
     ["sweep.checkpoint_every = 0: must be an integer >= 1"]),
    ("threshold zero", lambda d: with_sweep(threshold=0),
     ["sweep.threshold = 0: must be a number in (0, 1]"]),
    ("threshold big", lambda d: with_sweep(threshold=1.5),
     ["sweep.threshold = 1.5: must be a number in (0, 1]"]),
    ("threshold nan", lambda d: with_sweep(threshold=math.nan),
     ["sweep.threshold = nan: must be a number in (0, 1]"]),
    ("formulation unknown", lambda d: with_sweep(formulations=["paper", "papr"]),
     ['sweep.formulations[1] = "papr": must be one of "paper", "arrive"']),
    ("formulations not a list", lambda d: with_sweep(formulations="paper"),
     ['sweep.formulations = "paper": must be a non-empty list of "paper", "arrive"']),
    ("formulations empty", lambda d: with_sweep(formulations=[]),
     ["sweep.formulations = []: must be a non-empty list"]),
    ("formulation twice", lambda d: with_sweep(formulations=["arrive", "arrive"]),
     ['sweep.formulations[1] = "arrive": is listed twice']),
    ("scenarios not a list", lambda d: with_sweep(scenarios="paper-env1"),
     ['sweep.scenarios = "paper-env1": must be a non-empty list of preset names']),
    ("scenarios empty", lambda d: with_sweep(scenarios=[]),
     ["sweep.scenarios = []: must be a non-empty list"]),
    ("scenario number", lambda d: with_sweep(scenarios=["paper-env1", 3]),
     ["sweep.scenarios[1] = 3: must be a preset name, a scenario file path or a {random"]),
    ("missing scenario file", lambda d: with_sweep(scenarios=["nope.toml"]),
     ['sweep.scenarios[0] = "nope.toml": no such preset or scenario file', "nope.toml;",
      "relative paths are read from the sweep file's folder",
      "presets: city-manhattan-32, city-mixed-50, paper-env1"]),
    ("unknown preset", lambda d: with_sweep(scenarios=["paper-env9"]),
     ['sweep.scenarios[0] = "paper-env9": no such preset or scenario file']),
    ("invalid scenario file",
     lambda d: (write(d, preset_text("paper-env1").replace("altitude_m = 100",
                                                           "altitude_m = -1"), "bad.toml"),
                with_sweep(scenarios=["bad.toml"]))[1],
     ['sweep.scenarios[0] = "bad.toml": ', "bad.toml: uav.altitude_m = -1: must be > 0"]),
    ("duplicate scenario names", lambda d: with_sweep(scenarios=["paper-env1", "paper-env1"]),
     ['sweep.scenarios[1] = "paper-env1": gives a scenario named "paper-env1", as '
      "sweep.scenarios[0] does; scenario names must differ"]),
    ("duplicate names from files",
     lambda d: (scenario_file(d / "a", "env"), scenario_file(d / "b", "env"),
                with_sweep(scenarios=["a/env.toml", "b/env.toml"]))[2],
     ['sweep.scenarios[1] = "b/env.toml": gives a scenario named "env"']),
    ("layouts missing users", lambda d: with_sweep(scenarios=[{"random": 2, "seed": 1}]),
     ["missing required key sweep.scenarios[0].users"]),
    ("layouts zero users", lambda d: with_sweep(scenarios=[{"random": 2, "users": 0, "seed": 1}]),
     ["sweep.scenarios[0].users = 0: must be an integer >= 1"]),
    ("layouts unknown key",
     lambda d: with_sweep(scenarios=[{"random": 2, "user": 3, "seed": 1}]),
     ["unknown key sweep.scenarios[0].user = 3", "did you mean users?"]),
    ("layouts bad base",
     lambda d: with_sweep(scenarios=[{"random": 1, "users": 3, "seed": 1, "base": "x.toml"}]),
     ['sweep.scenarios[0].base = "x.toml": no such preset or scenario file']),
    ("algorithm not tables", lambda d: with_sweep(algorithm="qirl"),
     ['sweep.algorithm = "qirl": must be one or more [[sweep.algorithm]] tables']),
    ("algorithm without name", lambda d: with_sweep(algorithm=[{"name": "qirl"}, {}]),
     ["missing required key sweep.algorithm[1].name", "qirl, qirl-grover"]),
    ("unknown algorithm", lambda d: with_sweep(algorithm=[{"name": "qirll"}]),
     ['sweep.algorithm[0].name = "qirll": unknown algorithm (did you mean "qirl"? valid: '
      '"qirl", "qirl-grover"']),
    ("algorithm name not a string", lambda d: with_sweep(algorithm=[{"name": 3}]),
     ["sweep.algorithm[0].name = 3: unknown algorithm"]),
    ("unknown algorithm key", lambda d: _alg(grids={"alpha": [0.1]}),
     ["unknown key sweep.algorithm[0].grids = {alpha = [0.1]}", "did you mean grid?"]),
    ("unknown hyperparameter", lambda d: _alg(grid={"alpah": [0.1]}),
     ["unknown qirl hyperparameter sweep.algorithm[0].grid.alpah = [0.1] (did you mean alpha? "
      "valid: alpha, alpha_schedule, omega, gamma, k)"]),
    ("hyperparameter out of range", lambda d: _alg(grid={"alpha": [0.1, 2.0]}),
     ["sweep.algorithm[0].grid.alpha[1] = 2.0: must be a number in (0, 1] (qirl "
      "hyperparameter alpha)"]),
    ("scalar out of range", lambda d: _alg(grid={"k": -1}),
     ["sweep.algorithm[0].grid.k = -1: must be a number in (0, inf)"]),
    ("hyperparameter as a string", lambda d: _alg(grid={"alpha": ["0.1"]}),
     ['sweep.algorithm[0].grid.alpha[0] = "0.1": must be a number in (0, 1]']),
    ("bad choice", lambda d: _alg(grid={"alpha_schedule": ["constant", "rm"]}),
     ['sweep.algorithm[0].grid.alpha_schedule[1] = "rm": must be one of "constant", '
      '"robbins-monro"']),
    ("empty axis", lambda d: _alg(grid={"alpha": []}),
     ["sweep.algorithm[0].grid.alpha = []: give at least one value"]),
    ("grid not a table", lambda d: _alg(grid=[0.1]),
     ["sweep.algorithm[0].grid = [0.1]: must be a table (NAME = [values]"]),
    ("bad combination",
     lambda d: with_sweep(algorithm=[{"name": "qlearning-egreedy",
                                      "grid": {"epsilon_final": [0.0, 0.1]}}]),
     ["sweep.algorithm[0].grid: the setting {epsilon_final = 0.0}: ", "must be > 0 with "
      'schedule = "exponential"']),
    ("grid and random", lambda d: _alg(grid={"alpha": [0.1]}, random={"samples": 2}),
     ["sweep.algorithm[0] has both grid and random; give one of them"]),
    ("random without samples", lambda d: _alg(random={"alpha": {"low": 0.1, "high": 0.2}}),
     ["missing required key sweep.algorithm[0].random.samples"]),
    ("random samples zero", lambda d: _alg(random={"samples": 0}),
     ["sweep.algorithm[0].random.samples = 0: must be an integer >= 1"]),
    ("random unknown hyperparameter", lambda d: _alg(random={"samples": 2, "kk": {}}),
     ["unknown key sweep.algorithm[0].random.kk = {}", "did you mean k?",
      "valid: samples, seed, alpha"]),
    ("random not a distribution", lambda d: _alg(random={"samples": 2, "alpha": 0.1}),
     ["sweep.algorithm[0].random.alpha = 0.1: must be a table ({low = A, high = B}"]),
    ("random unknown distribution key",
     lambda d: _alg(random={"samples": 2, "alpha": {"low": 0.1, "hi": 0.2}}),
     ["unknown key sweep.algorithm[0].random.alpha.hi = 0.2", "did you mean high?"]),
    ("random missing high", lambda d: _alg(random={"samples": 2, "alpha": {"low": 0.1}}),
     ["missing required key sweep.algorithm[0].random.alpha.high"]),
    ("random low out of range",
     lambda d: _alg(random={"samples": 2, "alpha": {"low": 0.0, "high": 0.5}}),
     ["sweep.algorithm[0].random.alpha.low = 0.0: must be a number in (0, 1]"]),
    ("random high not above low",
     lambda d: _alg(random={"samples": 2, "alpha": {"low": 0.5, "high": 0.5}}),
     ["sweep.algorithm[0].random.alpha.high = 0.5: must be > low = 0.5"]),
    ("random log from zero",
     lambda d: _alg(random={"samples": 2, "gamma": {"low": 0, "high": 1, "log": True}}),
     ["sweep.algorithm[0].random.gamma.low = 0: must be > 0 with log = true"]),
    ("random log not a bool",
     lambda d: _alg(random={"samples": 2, "gamma": {"low": 0, "high": 1, "log": 1}}),
     ["sweep.algorithm[0].random.gamma.log = 1: must be true or false"]),
    ("random range of a choice",
     lambda d: _alg(random={"samples": 2, "alpha_schedule": {"low": 0, "high": 1}}),
     ["sweep.algorithm[0].random.alpha_schedule = {low = 0, high = 1}: alpha_schedule takes "
      'one of "constant", "robbins-monro": sample it with {choices = [...]}']),
    ("random choices and range",
     lambda d: _alg(random={"samples": 2, "k": {"choices": [1], "low": 1, "high": 2}}),
     ["sweep.algorithm[0].random.k = {choices = [1], low = 1, high = 2}: give choices, or low "
      "and high, not both"]),
    ("random empty choices", lambda d: _alg(random={"samples": 2, "k": {"choices": []}}),
     ["sweep.algorithm[0].random.k.choices = []: must be a non-empty list"]),
    ("random bad choice", lambda d: _alg(random={"samples": 2, "k": {"choices": [1, -2]}}),
     ["sweep.algorithm[0].random.k.choices[1] = -2: must be a number in (0, inf)"]),
]


@pytest.mark.parametrize(("edit", "expected"), [c[1:] for c in ERRORS],
                         ids=[c[0] for c in ERRORS])
def test_errors_are_one_line_naming_file_key_and_value(
        tmp_path: Path, edit: Callable[[Path], dict[str, Any]], expected: list[str]) -> None:
    path = write(tmp_path, tomli_w.dumps({"sweep": edit(tmp_path)}))
    assert_refused_in_one_line(path, expected)


@pytest.mark.parametrize(("text", "expected"), [
    ("", ["missing required table [sweep]"]),
    ("[sweeps]\nepisodes = 1\n",
     ["unknown table sweeps = {episodes = 1} (did you mean sweep? valid: sweep)"]),
    ("sweep = 3\n", ["sweep = 3: must be a table ([sweep])"]),
    ("[sweep]\nepisodes = 10\nseeds = @\nscenarios = []\n",
     ["line 3: TOML syntax error: Invalid value (column 9)"]),
    ('[sweep]\nepisodes = 10\nseeds = 2\nscenarios = ["paper-env1"]\n[[sweep.algorithm]]\n'
     'name = "qirl"\nname = "qirl"\n', ["line 7: TOML syntax error: "]),
])
def test_file_level_errors(tmp_path: Path, text: str, expected: list[str]) -> None:
    path = write(tmp_path, text)
    assert_refused_in_one_line(path, expected)


def test_syntax_error_records_its_line(tmp_path: Path) -> None:
    with pytest.raises(SweepError) as info:
        load_sweep(write(tmp_path, "[sweep]\nepisodes = \n"))
    assert info.value.line == 2


def test_missing_sweep_file(tmp_path: Path) -> None:
    with pytest.raises(SweepError, match=r"nope\.toml: no such sweep file$"):
        load_sweep(tmp_path / "nope.toml")
    with pytest.raises(SweepError, match=r": not a file$"):
        load_sweep(tmp_path)


def test_errors_carry_their_key(tmp_path: Path) -> None:
    with pytest.raises(SweepError) as info:
        sweep_of(tmp_path, _alg(grid={"alpha": [0.1, 2.0]}))
    assert info.value.key == "sweep.algorithm[0].grid.alpha[1]"


def test_every_algorithm_is_accepted_by_name(tmp_path: Path) -> None:
    sweep = sweep_of(tmp_path, with_sweep(algorithm=[{"name": n} for n in ALGORITHMS]))
    assert [a.name for a in sweep.algorithms] == list(ALGORITHMS)


# ---------------------------------------------------------------------------------------------
# Run ids and the fingerprint
# ---------------------------------------------------------------------------------------------
def test_run_ids_are_deterministic_and_distinct(tmp_path: Path) -> None:
    sweep = sweep_of(tmp_path, with_sweep(
        seeds=2, scenarios=["paper-env1", "paper-env2"], formulations=["paper", "arrive"],
        algorithm=[{"name": "qirl", "grid": {"alpha": [0.1, 0.2]}}]))
    runs = sweep.runs()
    assert len(runs) == 2 * 2 * 2 * 2
    ids = [r.run_id for r in runs]
    assert len(set(ids)) == len(ids)
    assert ids == [r.run_id for r in sweep_of(tmp_path, with_sweep(
        seeds=2, scenarios=["paper-env1", "paper-env2"], formulations=["paper", "arrive"],
        algorithm=[{"name": "qirl", "grid": {"alpha": [0.1, 0.2]}}]), "again.toml").runs()]
    # The id is the run's, not the file's: a RunSpec built by hand gets the same one.
    first = runs[0]
    alone = RunSpec(algorithm="qirl", scenario=Scenario.load(first.scenario.name),
                    formulation=first.formulation, seed=first.seed, episodes=10,
                    params=resolve_params("qirl", first.hyperparameters))
    assert alone.run_id == first.run_id


def test_fingerprint_ignores_formatting_but_not_runs(tmp_path: Path) -> None:
    text = """\
[sweep]
episodes = 10
seeds = [0, 1]
scenarios = ["paper-env1"]
formulations = ["paper"]
[[sweep.algorithm]]
name = "qirl"
grid = {alpha = [0.1, 0.2], k = [0.5]}
"""
    same = """\
# The same sweep, written differently.
[sweep]
formulations = [ "paper" ]
scenarios    = [ 'paper-env1' ]
seeds        = 2          # 0 and 1
episodes     = 10
checkpoint_every = 50     # the default
threshold = 0.9

[[sweep.algorithm]]
name = "qirl"

  [sweep.algorithm.grid]
  k = 0.5
  alpha = [0.2, 0.1, 0.2]
"""
    a = load_sweep(write(tmp_path, text, "a.toml"))
    b = load_sweep(write(tmp_path / "moved", same, "b.toml"))
    assert a.fingerprint() == b.fingerprint()
    assert sweep_spec_info(a)["fingerprint"] == a.fingerprint()
    changed = [text.replace("episodes = 10", "episodes = 11"),
               text.replace("[0, 1]", "[0, 2]"),
               text.replace("[0, 1]", "[0, 1, 2]"),
               text.replace("0.2]", "0.3]"),
               text.replace('["paper"]', '["arrive"]'),
               text.replace('"paper-env1"', '"paper-env2"'),
               text.replace("[sweep]\n", "[sweep]\nthreshold = 0.8\n"),
               text.replace("[sweep]\n", "[sweep]\ncheckpoint_every = 10\n"),
               text.replace('name = "qirl"', 'name = "qirl-grover"')]
    prints = {load_sweep(write(tmp_path, t, f"c{i}.toml")).fingerprint()
              for i, t in enumerate(changed)}
    assert len(prints) == len(changed)
    assert a.fingerprint() not in prints


# ---------------------------------------------------------------------------------------------
# Running (no training needed) and results
# ---------------------------------------------------------------------------------------------
def fake_record(spec: RunSpec, final_return: float = 1.0) -> dict[str, Any]:
    return {"run_id": spec.run_id, "algorithm": spec.algorithm,
            "scenario": spec.scenario.name, "scenario_path": spec.scenario_path,
            "formulation": spec.formulation, "seed": spec.seed,
            "hyperparameters": spec.hyperparameters, "final_return": final_return,
            "optimum_return": 2.0, "quality": final_return / 2.0,
            "episodes_to_threshold": None, "greedy_esutr": None,
            "reached_destination": False, "curves": {"return": [0.5, 1.0]}}


def test_run_specs_skips_finished_runs_and_results_summarises_them(tmp_path: Path) -> None:
    sweep = load_sweep(write(tmp_path, MINIMAL))
    runs, info, out = sweep.runs(), sweep_spec_info(sweep), tmp_path / "out"
    with ResultsDir(out, info) as store:  # a sweep whose every run finished
        for spec in reversed(runs):
            store.write_runs([fake_record(spec)])
    summary = run_specs(runs, out, info, resume=True, workers=2, progress=False)
    assert (summary.total, summary.skipped, summary.ran) == (len(runs), len(runs), 0)
    with pytest.raises(StoreError, match=r"holds a finished sweep .*--resume"):
        run_specs(runs, out, info, workers=2, progress=False)
    rows = results(out)
    assert [list(r) for r in rows] == [list(RESULT_KEYS)] * len(runs)
    assert [(r["scenario"], r["algorithm"], r["seed"]) for r in rows] == sorted(
        (s.scenario.name, s.algorithm, s.seed) for s in runs)
    assert rows[0]["hyperparameters"] == defaults(rows[0]["algorithm"])


def test_run_specs_refuses_bad_options_and_reports_unfinished_runs(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import uavqirl.experiments.sweeps.backends as backends
    from uavqirl.experiments.storage.store import read_json

    sweep = load_sweep(write(tmp_path, MINIMAL))
    runs, info = sweep.runs(), sweep_spec_info(sweep)
    with pytest.raises(ValueError, match="--backend dask: must be one of local, ray"):
        run_specs(runs, tmp_path / "o", info, backend="dask", progress=False)
    with pytest.raises(ValueError, match="--workers 0: must be an integer >= 1"):
        run_specs(runs, tmp_path / "o", info, workers=0, progress=False)
    assert not (tmp_path / "o").exists()
    monkeypatch.setattr(backends, "run_local", lambda *a, **k: backends.BatchStats())
    with pytest.raises(RuntimeError, match=f"{len(runs)} runs did not finish; run again with "
                                           "--resume"):
        run_specs(runs, tmp_path / "o", info, workers=1, progress=False)
    assert read_json(tmp_path / "o" / "state.json")["finished"] is False


def test_results_refuses_a_folder_that_is_not_a_results_directory(tmp_path: Path) -> None:
    with pytest.raises(StoreError, match="not a uavqirl results directory"):
        results(tmp_path)
    sweep = load_sweep(write(tmp_path, MINIMAL))
    out = tmp_path / "out"
    with ResultsDir(out, sweep_spec_info(sweep)) as store:
        record = fake_record(sweep.runs()[0])
        del record["quality"]
        write_run_shard(out, store.generation, [record])
    with pytest.raises(StoreError, match="lacks quality"):
        results(out)


# ---------------------------------------------------------------------------------------------
# docs/sweep.md
# ---------------------------------------------------------------------------------------------
DOC = Path(__file__).resolve().parents[1] / "docs" / "sweep.md"


def test_docs_list_every_key() -> None:
    text = DOC.read_text(encoding="utf-8")
    documented = (
        [f"| `sweep.{k}` |" for k in SWEEP_KEYS]
        + [f"| `sweep.algorithm[i].{k}` |" for k in ALGORITHM_KEYS]
        + [f"| `sweep.scenarios[i].{k}` |" for k in RANDOM_LAYOUT_KEYS]
        + [f"| `random.{k}` |" for k in RANDOM_SAMPLE_KEYS]
        + [f"`random.NAME.{k}`" for k in DISTRIBUTION_KEYS]
        + [f"| `{k}` |" for k in RESULT_KEYS])
    assert [d for d in documented if d not in text] == []


def test_docs_examples_are_valid_sweep_files(tmp_path: Path) -> None:
    blocks = re.findall(r"```toml\n(.*?)```", DOC.read_text(encoding="utf-8"), re.S)
    files = [b for b in blocks if b.startswith("[sweep]") or "\n[sweep]\n" in b]
    fragments = [b for b in blocks if b not in files]
    assert len(files) >= 2
    assert len(fragments) >= 2
    scenario_file(tmp_path / "scenarios", "dense")
    write(tmp_path / "sets", SET_FILE, "city.toml")
    head = '[sweep]\nepisodes = 10\nseeds = 1\nscenarios = ["paper-env1"]\n'
    for i, block in enumerate(files + [head + f for f in fragments]):
        sweep = load_sweep(write(tmp_path, block, f"example{i}.toml"))
        assert sweep.runs()


# ---------------------------------------------------------------------------------------------
# Seeds beyond 64 bits, rewards whose returns overflow: refused up front
# ---------------------------------------------------------------------------------------------
SEED_SWEEP = """\
[sweep]
episodes = 10
seeds = {seeds}
scenarios = ["paper-env1"]
[[sweep.algorithm]]
name = "qirl"
"""


@pytest.mark.parametrize(("seeds", "key"), [("[1180591620717411303424]", "sweep.seeds[0]"),
                                            ("[0, 9223372036854775808]", "sweep.seeds[1]"),
                                            ("1180591620717411303424", "sweep.seeds")])
def test_seeds_beyond_63_bits_are_refused_up_front(tmp_path: Path, seeds: str, key: str
                                                   ) -> None:
    path = write(tmp_path, SEED_SWEEP.format(seeds=seeds))
    with pytest.raises(SweepError) as info:
        load_sweep(path)
    message = str(info.value)
    assert message.startswith(f"{path}: {key} = ")
    assert "\n" not in message
    assert info.value.key == key


def test_the_largest_seed_is_accepted_and_run_specs_refuse_a_larger_one(tmp_path: Path
                                                                        ) -> None:
    from uavqirl.model.limits import MAX_SEED

    assert MAX_SEED == 2**63 - 1
    sweep = load_sweep(write(tmp_path, SEED_SWEEP.format(seeds=f"[{MAX_SEED}]")))
    assert [r.seed for r in sweep.runs()] == [MAX_SEED]
    sc = Scenario.load("paper-env1")
    for bad in (MAX_SEED + 1, -1, True):
        with pytest.raises(ValueError, match="must be an integer >= 0 and <= 2"):
            RunSpec("qirl", sc, "paper", bad, 10, resolve_params("qirl", {}))


@pytest.mark.parametrize(("key", "line", "value"), [
    ("rewards.boundary", "boundary = 0.0", "boundary = -1e308"),
    ("rewards.boundary", "boundary = 0.0", "boundary = 1e299"),
    ("rewards.destination_factor", "destination_factor = 10.0", "destination_factor = 1e306"),
])
def test_a_scenario_whose_returns_overflow_is_refused_up_front(
        tmp_path: Path, key: str, line: str, value: str) -> None:
    text = preset_text("paper-env1").replace('name = "paper-env1"', 'name = "huge"')
    assert line in text
    scenario = write(tmp_path, text.replace(line, value), "huge.toml")
    for entry in ('"huge.toml"', '{random = 2, users = 3, seed = 0, base = "huge.toml"}'):
        path = write(tmp_path, SEED_SWEEP.format(seeds=2).replace(
            'scenarios = ["paper-env1"]', f'scenarios = ["paper-env1", {entry}]'))
        with pytest.raises(SweepError) as info:
            load_sweep(path)
        message = str(info.value)
        assert "\n" not in message
        assert message.startswith(f"{path}: sweep.scenarios[1]")
        assert f"{scenario}: {key} = " in message
        assert "must be finite and at most" in message
    # a large but harmless penalty is kept
    fine = write(tmp_path, text.replace(line, line.split("=")[0] + "= 1e6"), "fine.toml")
    path = write(tmp_path, SEED_SWEEP.format(seeds=1).replace(
        'scenarios = ["paper-env1"]', f'scenarios = ["{fine.name}"]'))
    assert len(load_sweep(path).runs()) == 1
