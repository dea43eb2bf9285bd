"""Sweep files: a TOML file (docs/sweep.md) read, validated and expanded into runs.

A sweep names episodes, seeds, formulations, scenarios (presets, files, generated random
layouts), optionally a hyperparameter set the settings start from and, per algorithm, a grid or
a random sample of hyperparameters. Every run is the run
``uavqirl train`` gives for the same scenario, algorithm, seed, hyperparameters and formulation.

`load_sweep` reads and validates a file into a `Sweep` (every problem raises `SweepError`, one
line naming the file, the dotted key, the value and what is allowed); `Sweep.runs` expands it;
`sweep_spec_info` is what its results directory records about it.
"""

from __future__ import annotations

import difflib
import hashlib
import itertools
import json
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from uavqirl.experiments.runs import (
    DEFAULT_CHECKPOINT_EVERY,
    DEFAULT_THRESHOLD,
    RunSpec,
    resolve_params,
)
from uavqirl.experiments.storage.store import scenario_digest
from uavqirl.experiments.sweeps.layouts import random_layouts
from uavqirl.experiments.team_runs import team_mismatch
from uavqirl.model.limits import MAX_RUNS_ENV, MAX_SEED, count_runs, max_runs, seed_problem
from uavqirl.model.scenarios.scenario import (
    FORMULATIONS,
    Scenario,
    ScenarioError,
    format_value,
    preset_names,
    syntax_error_line,
)

if TYPE_CHECKING:
    from uavqirl.agents import Hyperparameter, HyperparameterSet

DEFAULT_LAYOUT_BASE = "paper-env1"
"""The scenario random layouts take everything but their users from, unless ``base`` is given."""


class SweepError(ValueError):
    """A sweep file is invalid. ``str(err)`` is one line: the file, the key, the value, the rule.

    Attributes: ``key`` (the dotted key, e.g. ``sweep.algorithm[1].grid.alpha``; None where no
    key applies) and ``line`` (the line of a TOML syntax error, else None).
    """

    def __init__(self, message: str, key: str | None = None, line: int | None = None) -> None:
        self.key = key
        self.line = line
        super().__init__(message.replace("\r", "\\r").replace("\n", "\\n"))


@dataclass(frozen=True)
class ScenarioEntry:
    """A scenario of a sweep and where it came from.

    ``path`` is the absolute path of its file, None for a preset or a random layout.
    """

    scenario: Scenario
    path: str | None


@dataclass(frozen=True)
class AlgorithmEntry:
    """An algorithm and the hyperparameter settings to run.

    Each setting is complete (defaults resolved) and sorted by name; the settings are distinct.
    """

    name: str
    settings: tuple[tuple[tuple[str, Any], ...], ...]


@dataclass(frozen=True)
class Sweep:
    """A validated sweep (build it with `load_sweep` or `parse_sweep`)."""

    source: str
    episodes: int
    seeds: tuple[int, ...]
    formulations: tuple[str, ...] | None  # None: each scenario's own [mdp] formulation
    scenarios: tuple[ScenarioEntry, ...]
    algorithms: tuple[AlgorithmEntry, ...]
    checkpoint_every: int = DEFAULT_CHECKPOINT_EVERY
    threshold: float = DEFAULT_THRESHOLD
    raw: Mapping[str, Any] = field(default_factory=dict, compare=False)
    hyperparameter_set: HyperparameterSet | None = field(default=None, compare=False)
    """The set of ``sweep.hyperparameters`` (the settings' base), None without the key."""

    def runs(self) -> list[RunSpec]:
        """Every run of the sweep, once each, in a stable order.

        The order is scenario, formulation, algorithm, setting, seed (the order of the file).
        """
        out: dict[str, RunSpec] = {}
        for entry in self.scenarios:
            forms = self.formulations or (entry.scenario.formulation,)
            for formulation in forms:
                for alg in self.algorithms:
                    for params in alg.settings:
                        for seed in self.seeds:
                            spec = RunSpec(
                                algorithm=alg.name, scenario=entry.scenario,
                                formulation=formulation, seed=seed, episodes=self.episodes,
                                params=params, scenario_path=entry.path,
                                checkpoint_every=self.checkpoint_every,
                                threshold=self.threshold)
                            # Two algorithm tables may name the same setting: run it once.
                            out.setdefault(spec.run_id, spec)
        return list(out.values())

    def fingerprint(self) -> str:
        """Identifies what the sweep computes (its set of runs).

        The same whatever the file's formatting, key order or location; any change to a run
        changes it.
        """
        return _fingerprint(self.runs())


def _fingerprint(runs: Sequence[RunSpec]) -> str:
    ids = sorted(spec.run_id for spec in runs)
    return hashlib.sha256("\n".join(ids).encode()).hexdigest()[:24]


# ---------------------------------------------------------------------------------------------
# Reading and validating
# ---------------------------------------------------------------------------------------------
SWEEP_KEYS = ("episodes", "seeds", "scenarios", "formulations", "checkpoint_every", "threshold",
              "hyperparameters", "algorithm")
REQUIRED_SWEEP_KEYS = ("episodes", "seeds", "scenarios", "algorithm")
ALGORITHM_KEYS = ("name", "grid", "random")
RANDOM_LAYOUT_KEYS = ("random", "users", "seed", "base")
RANDOM_SAMPLE_KEYS = ("samples", "seed")  # besides the hyperparameters' distributions
DISTRIBUTION_KEYS = ("low", "high", "log", "choices")
DISTRIBUTION_FORMS = "{low = A, high = B} or {low = A, high = B, log = true} or {choices = [...]}"


def load_sweep(path: str | Path) -> Sweep:
    """Read and validate a sweep file (raises `SweepError`).

    Relative scenario and hyperparameter-set paths in it are read from the sweep file's folder.
    """
    path = Path(path)
    source = str(path)
    if not path.is_file():
        raise SweepError(f"{source}: " + ("no such sweep file" if not path.exists()
                                          else "not a file"))
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise SweepError(f"{source}: cannot read: {err}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        line, detail = syntax_error_line(err, text)
        raise SweepError(f"{source}: line {line}: TOML syntax error: {detail}",
                         line=line) from None
    return parse_sweep(data, source, base_dir=path.parent)


def parse_sweep(data: Mapping[str, Any], source: str = "<sweep>",
                base_dir: str | Path | None = None) -> Sweep:
    """Validate a parsed sweep mapping (the TOML structure) into a `Sweep`.

    ``source`` names it in messages; relative scenario and hyperparameter-set paths resolve
    against ``base_dir`` (default: the current folder).
    """
    reader = _Reader(source, Path(base_dir if base_dir is not None else ".").resolve())
    return reader.sweep(data)


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _names(values: Sequence[str]) -> str:
    return ", ".join(values) or "none"


def _param_rng(seed: int, name: str) -> np.random.Generator:
    """The stream a random sample draws one hyperparameter from.

    Its values depend on the seed and the name only, not on the other hyperparameters or their
    order in the file.
    """
    tag = int.from_bytes(hashlib.sha256(name.encode("utf-8")).digest()[:8], "little")
    return np.random.default_rng(np.random.SeedSequence([seed, tag]))


class _Reader:
    """Validation of one sweep file; every method raises `SweepError` on bad input."""

    def __init__(self, source: str, base_dir: Path) -> None:
        self.source = source
        self.base_dir = base_dir

    # -- messages ---------------------------------------------------------------------------
    def error(self, key: str, value: Any, rule: str) -> SweepError:
        """``FILE: KEY = VALUE: RULE``."""
        return SweepError(f"{self.source}: {key} = {format_value(value)}: {rule}", key=key)

    def missing(self, key: str, what: str) -> SweepError:
        """A required key or table is absent."""
        return SweepError(f"{self.source}: missing required {what}", key=key)

    def check_keys(self, table: Mapping[str, Any], prefix: str, valid: Sequence[str],
                   kind: str = "key") -> None:
        """Refuse the first key of ``table`` not in ``valid``, suggesting the nearest."""
        for key in table:
            if key in valid:
                continue
            dotted = f"{prefix}{key}"
            close = difflib.get_close_matches(str(key), list(valid), n=1, cutoff=0.5)
            hint = f"did you mean {close[0]}? " if close else ""
            raise SweepError(f"{self.source}: unknown {kind} {dotted} = "
                             f"{format_value(table[key], 40)} ({hint}valid: {_names(valid)})",
                             key=dotted)

    def table(self, key: str, value: Any, shape: str) -> Mapping[str, Any]:
        """``value`` if it is a table."""
        if not isinstance(value, dict):
            raise self.error(key, value, f"must be a table ({shape})")
        return value

    def integer(self, key: str, value: Any, low: int) -> int:
        """An integer >= ``low``."""
        if not _is_int(value) or value < low:
            raise self.error(key, value, f"must be an integer >= {low}")
        return int(value)

    # -- [sweep] ----------------------------------------------------------------------------
    def sweep(self, data: Mapping[str, Any]) -> Sweep:
        if not isinstance(data, Mapping):
            raise SweepError(f"{self.source}: {format_value(data)}: a sweep file must be a table")
        self.check_keys(data, "", ["sweep"], kind="table")
        if "sweep" not in data:
            raise self.missing("sweep", "table [sweep] (with episodes, seeds, scenarios and "
                               "[[sweep.algorithm]] tables)")
        sw = self.table("sweep", data["sweep"], "[sweep]")
        self.check_keys(sw, "sweep.", SWEEP_KEYS)
        for key in REQUIRED_SWEEP_KEYS:
            if key not in sw:
                raise self.missing(f"sweep.{key}", "[[sweep.algorithm]] table (one per "
                                   "algorithm, with its name)" if key == "algorithm"
                                   else f"key sweep.{key}")
        # In the order of docs/sweep.md, so that the first problem of a file is reported first.
        episodes = self.integer("sweep.episodes", sw["episodes"], 1)
        seed_values = self.seeds(sw["seeds"])  # a count stays a range until the runs are counted
        self.check_run_count(sw)
        seeds = tuple(seed_values)
        checkpoint_every = self.integer(
            "sweep.checkpoint_every", sw.get("checkpoint_every", DEFAULT_CHECKPOINT_EVERY), 1)
        threshold = sw.get("threshold", DEFAULT_THRESHOLD)
        if not _is_number(threshold) or not 0 < threshold <= 1:  # NaN fails too
            raise self.error("sweep.threshold", threshold, "must be a number in (0, 1]")
        formulations = self.formulations(sw["formulations"]) if "formulations" in sw else None
        scenarios = self.scenarios(sw["scenarios"])
        base = self.base_set(sw["hyperparameters"]) if "hyperparameters" in sw else None
        algorithms = self.algorithms(sw["algorithm"], base, episodes)
        wrong = team_mismatch([e.scenario for e in scenarios], [a.name for a in algorithms])
        if wrong is not None:
            i, rule = wrong
            raise self.error(f"sweep.algorithm[{i}].name", algorithms[i].name, rule)
        return Sweep(source=self.source, episodes=episodes, seeds=seeds,
                     formulations=formulations, scenarios=tuple(scenarios),
                     algorithms=tuple(algorithms), checkpoint_every=checkpoint_every,
                     threshold=float(threshold), raw=data, hyperparameter_set=base)

    def check_run_count(self, sw: Mapping[str, Any]) -> None:
        """Refuse, before expanding anything, a sweep of more than `max_runs` runs."""
        count, factors = count_runs(sw)
        limit = max_runs()
        if count > limit:
            raise SweepError(
                f"{self.source}: sweep: {count} runs ({factors}): at most {limit} runs (set "
                f"{MAX_RUNS_ENV} to raise it, or split the sweep)", key="sweep")

    def seeds(self, raw: Any) -> Sequence[int]:
        if isinstance(raw, list):
            if not raw:
                raise self.error("sweep.seeds", raw, "must name at least one seed")
            seeds = tuple(self.integer(f"sweep.seeds[{i}]", s, 0) for i, s in enumerate(raw))
            for i, s in enumerate(seeds):
                problem = seed_problem(s)
                if problem:
                    raise self.error(f"sweep.seeds[{i}]", s, problem)
            for i, s in enumerate(seeds):
                if s in seeds[:i]:
                    raise self.error(f"sweep.seeds[{i}]", s, "repeats an earlier seed; seeds "
                                     "must differ")
            return seeds
        if not _is_int(raw) or not 1 <= raw <= MAX_SEED + 1:
            raise self.error("sweep.seeds", raw, "must be a count N >= 1 (seeds 0..N-1) or a "
                             "list of distinct integers >= 0")
        return range(raw)

    def formulations(self, raw: Any) -> tuple[str, ...]:
        allowed = ", ".join(format_value(f) for f in FORMULATIONS)
        if not isinstance(raw, list) or not raw:
            raise self.error("sweep.formulations", raw, f"must be a non-empty list of {allowed}")
        for i, f in enumerate(raw):
            if not isinstance(f, str) or f not in FORMULATIONS:
                raise self.error(f"sweep.formulations[{i}]", f, f"must be one of {allowed}")
            if f in raw[:i]:
                raise self.error(f"sweep.formulations[{i}]", f, "is listed twice")
        return tuple(raw)

    # -- scenarios --------------------------------------------------------------------------
    def scenarios(self, raw: Any) -> list[ScenarioEntry]:
        shapes = "preset names, scenario file paths and {random = N, users = K, seed = S} tables"
        if not isinstance(raw, list) or not raw:
            raise self.error("sweep.scenarios", raw, f"must be a non-empty list of {shapes}")
        out: list[ScenarioEntry] = []
        first: dict[str, str] = {}  # scenario name -> key of the entry that gave it first
        for i, item in enumerate(raw):
            key = f"sweep.scenarios[{i}]"
            if isinstance(item, str):
                entries = [self.scenario_ref(key, item)]
            elif isinstance(item, dict):
                entries = self.layouts(key, item)
            else:
                raise self.error(key, item, "must be a preset name, a scenario file path or a "
                                 "{random = N, users = K, seed = S} table")
            for entry in entries:
                name = entry.scenario.name
                if name in first:
                    raise self.error(key, item, f"gives a scenario named {format_value(name)}, as "
                                     f"{first[name]} does; scenario names must differ")
                first[name] = key
            out.extend(entries)
        return out

    def scenario_ref(self, key: str, item: str) -> ScenarioEntry:
        """A preset name, or a scenario file (relative paths: from the sweep file's folder)."""
        if Path(item).suffix != ".toml" and item in preset_names():
            return ScenarioEntry(Scenario.load(item), None)
        path = (self.base_dir / Path(item).expanduser()).resolve() if item else self.base_dir
        if not path.is_file():
            raise self.error(key, item, f"no such preset or scenario file (looked for {path}; "
                             "relative paths are read from the sweep file's folder; presets: "
                             f"{_names(preset_names())})")
        try:
            scenario = Scenario.load(path)
        except ScenarioError as err:
            raise SweepError(f"{self.source}: {key} = {format_value(item)}: {err}",
                             key=key) from None
        return ScenarioEntry(scenario, str(path))

    def layouts(self, key: str, item: Mapping[str, Any]) -> list[ScenarioEntry]:
        """A ``{random = N, users = K, seed = S[, base = SCENARIO]}`` table."""
        self.check_keys(item, f"{key}.", RANDOM_LAYOUT_KEYS)
        for k in ("random", "users", "seed"):
            if k not in item:
                raise self.missing(f"{key}.{k}", f"key {key}.{k} (a random-layouts table has "
                                   "random = N layouts, users = K per layout, seed = S)")
        count = self.integer(f"{key}.random", item["random"], 1)
        users = self.integer(f"{key}.users", item["users"], 1)
        seed = self.integer(f"{key}.seed", item["seed"], 0)
        base_ref = item.get("base", DEFAULT_LAYOUT_BASE)
        if not isinstance(base_ref, str):
            raise self.error(f"{key}.base", base_ref, "must be a preset name or a scenario "
                             "file path (a string)")
        base = self.scenario_ref(f"{key}.base", base_ref).scenario
        return [ScenarioEntry(s, None) for s in random_layouts(base, count, users, seed)]

    # -- algorithms -------------------------------------------------------------------------
    def base_set(self, raw: Any) -> HyperparameterSet:
        """``sweep.hyperparameters``: a set name or a set file (relative: the sweep's folder)."""
        from uavqirl.agents import HyperparameterSetError, is_set_file, load_set

        if not isinstance(raw, str) or not raw:
            raise self.error("sweep.hyperparameters", raw, "must be a hyperparameter set name "
                             "or a set file path (a string)")
        try:
            return load_set(raw, relative_to=self.base_dir if is_set_file(raw) else None)
        except HyperparameterSetError as err:
            raise self.error("sweep.hyperparameters", raw, str(err)) from None

    def algorithms(self, raw: Any, base: HyperparameterSet | None = None, episodes: int = 1
                   ) -> list[AlgorithmEntry]:
        from uavqirl.agents import ALGORITHMS, HyperparameterSetError

        if not isinstance(raw, list) or not raw or not all(isinstance(a, dict) for a in raw):
            raise self.error("sweep.algorithm", raw, "must be one or more [[sweep.algorithm]] "
                             "tables")
        out = []
        for i, alg in enumerate(raw):
            prefix = f"sweep.algorithm[{i}]"
            self.check_keys(alg, f"{prefix}.", ALGORITHM_KEYS)
            if "name" not in alg:
                raise self.missing(f"{prefix}.name", f"key {prefix}.name (algorithms: "
                                   f"{_names(list(ALGORITHMS))})")
            name = alg["name"]
            valid = list(ALGORITHMS)
            if not isinstance(name, str) or name not in ALGORITHMS:
                close = difflib.get_close_matches(str(name), valid, n=1, cutoff=0.5)
                hint = f"did you mean {format_value(close[0])}? " if close else ""
                raise self.error(f"{prefix}.name", name, f"unknown algorithm ({hint}valid: "
                                 + ", ".join(format_value(v) for v in valid) + ")")
            if "grid" in alg and "random" in alg:
                raise SweepError(f"{self.source}: {prefix} has both grid and random; give one "
                                 "of them (or two [[sweep.algorithm]] tables)", key=prefix)
            if "grid" in alg:
                where, combos = f"{prefix}.grid", self.grid(f"{prefix}.grid", name, alg["grid"])
            elif "random" in alg:
                where = f"{prefix}.random"
                combos = self.sample(where, name, alg["random"])
            else:
                where, combos = prefix, [{}]
            if base is not None:  # the set's values, then the grid's or the sample's
                try:
                    start = base.overrides(name, episodes)
                except HyperparameterSetError as err:
                    raise self.error(f"{prefix}.name", name, f"sweep.hyperparameters: {err}"
                                     ) from None
                combos = [{**start, **combo} for combo in combos]
            out.append(AlgorithmEntry(name, self.settings(where, name, combos)))
        return out

    def settings(self, where: str, algorithm: str, combos: list[dict[str, Any]]
                 ) -> tuple[tuple[tuple[str, Any], ...], ...]:
        """The distinct complete settings of ``combos`` (checks that involve several values)."""
        from uavqirl.agents import HyperparameterError

        out: dict[tuple[tuple[str, Any], ...], None] = {}
        for combo in combos:
            try:
                out[resolve_params(algorithm, combo)] = None
            except HyperparameterError as err:
                raise SweepError(f"{self.source}: {where}: the setting {format_value(combo)}: "
                                 f"{err}", key=where) from None
        return tuple(out)

    def hyperparameter(self, key: str, algorithm: str, spec: Hyperparameter, value: Any) -> Any:
        """One value of a hyperparameter, checked against its spec.

        TOML types are strict (`Hyperparameter.validate_typed`): a number for ``float`` and
        ``int``, a string for ``choice``.
        """
        from uavqirl.agents import HyperparameterError

        try:
            return spec.validate_typed(value, algorithm)
        except HyperparameterError:
            pass
        raise self.error(key, value, f"must be {spec.allowed()} ({algorithm} hyperparameter "
                         f"{spec.name})")

    def specs(self, algorithm: str) -> dict[str, Hyperparameter]:
        from uavqirl.agents import get_algorithm

        return {h.name: h for h in get_algorithm(algorithm).hyperparameters}

    def grid(self, key: str, algorithm: str, raw: Any) -> list[dict[str, Any]]:
        """``{NAME = [values] or value, ...}``: the cartesian product, in the file's order."""
        specs = self.specs(algorithm)
        grid = self.table(key, raw, "NAME = [values], with NAME a hyperparameter of "
                          f"{algorithm}: {_names(list(specs))}")
        self.check_keys(grid, f"{key}.", list(specs), kind=f"{algorithm} hyperparameter")
        axes = []
        for name, values in grid.items():
            hkey = f"{key}.{name}"
            if isinstance(values, list):
                if not values:
                    raise self.error(hkey, values, "give at least one value")
                axis = [self.hyperparameter(f"{hkey}[{j}]", algorithm, specs[name], v)
                        for j, v in enumerate(values)]
            else:
                axis = [self.hyperparameter(hkey, algorithm, specs[name], values)]
            axes.append([(name, v) for v in axis])
        return [dict(c) for c in itertools.product(*axes)]

    def sample(self, key: str, algorithm: str, raw: Any) -> list[dict[str, Any]]:
        """``{samples = N, seed = S, NAME = DISTRIBUTION, ...}``: N independent draws."""
        specs = self.specs(algorithm)
        table = self.table(key, raw, f"samples = N, seed = S and NAME = {DISTRIBUTION_FORMS}")
        self.check_keys(table, f"{key}.", [*RANDOM_SAMPLE_KEYS, *specs])
        if "samples" not in table:
            raise self.missing(f"{key}.samples", f"key {key}.samples (how many settings to "
                               "draw)")
        samples = self.integer(f"{key}.samples", table["samples"], 1)
        seed = self.integer(f"{key}.seed", table.get("seed", 0), 0)
        columns = {name: self.draw(f"{key}.{name}", algorithm, specs[name], dist, samples, seed)
                   for name, dist in table.items() if name not in RANDOM_SAMPLE_KEYS}
        return [{name: col[j] for name, col in columns.items()} for j in range(samples)]

    def draw(self, key: str, algorithm: str, spec: Hyperparameter, raw: Any, samples: int, seed: int
             ) -> list[Any]:
        """``samples`` values of one hyperparameter from its distribution table."""
        dist = self.table(key, raw, DISTRIBUTION_FORMS)
        self.check_keys(dist, f"{key}.", DISTRIBUTION_KEYS)
        rng = _param_rng(seed, spec.name)
        if "choices" in dist:
            if len(dist) > 1:
                raise self.error(key, dist, "give choices, or low and high, not both")
            choices = dist["choices"]
            if not isinstance(choices, list) or not choices:
                raise self.error(f"{key}.choices", choices, "must be a non-empty list of values")
            values = [self.hyperparameter(f"{key}.choices[{j}]", algorithm, spec, c)
                      for j, c in enumerate(choices)]
            return [values[int(i)] for i in rng.integers(len(values), size=samples)]
        if spec.kind == "choice":
            raise self.error(key, dist, f"{spec.name} takes {spec.allowed()}: sample it with "
                             "{choices = [...]}")
        for end in ("low", "high"):
            if end not in dist:
                raise self.missing(f"{key}.{end}", f"key {key}.{end} (a range is {{low = A, "
                                   "high = B}, optionally with log = true)")
        low = self.hyperparameter(f"{key}.low", algorithm, spec, dist["low"])
        high = self.hyperparameter(f"{key}.high", algorithm, spec, dist["high"])
        if not high > low:
            raise self.error(f"{key}.high", dist["high"], f"must be > low = {format_value(low)}")
        log = dist.get("log", False)
        if not isinstance(log, bool):
            raise self.error(f"{key}.log", log, "must be true or false")
        if log and low <= 0:
            raise self.error(f"{key}.low", dist["low"], "must be > 0 with log = true")
        if log:  # log-uniform: uniform in log(value)
            drawn = np.exp(rng.uniform(math.log(low), math.log(high), size=samples))
        elif spec.kind == "int":  # every integer of [low, high] equally likely
            drawn = rng.integers(low, high, size=samples, endpoint=True)
        else:
            drawn = rng.uniform(low, high, size=samples)
        drawn = np.clip(drawn, low, high)  # exp(log(x)) may round just outside [low, high]
        if spec.kind == "int":
            return [int(v) for v in np.rint(drawn)]
        return [float(v) for v in drawn]


def sweep_spec_info(sweep: Sweep) -> dict[str, Any]:
    """What a sweep's results directory records about the sweep that made it (``spec.json``).

    Its kind, source (the file), fingerprint, runs (how many), the file's content and, where
    it names one, its hyperparameter set (`uavqirl.agents.HyperparameterSet.to_json_dict`).
    """
    runs = sweep.runs()
    hp_set = sweep.hyperparameter_set
    return {"kind": "sweep", "source": sweep.source, "fingerprint": _fingerprint(runs),
            "runs": len(runs), "sweep": json.loads(json.dumps(sweep.raw, default=str)),
            "scenarios": [scenario_digest(e.scenario) for e in sweep.scenarios
                          if not e.scenario.source.startswith("random layout")],
            **({} if hp_set is None else {"hyperparameter_set": hp_set.to_json_dict()})}

