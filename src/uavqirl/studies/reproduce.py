"""`uavqirl reproduce`: the paper's Fig. 3, honestly and better.

Runs QiRL, QiRL-Grover and the two Q-learning baselines on a suite's scenarios (the ``paper``
suite: `paper-env1` and `paper-env2`; the ``realistic`` one: `uavqirl.studies.suites`), under
the `paper` formulation (as written) and the `arrive` one, over N seeds, in parallel, into a
durable results directory (`uavqirl.experiments.storage.store`: finished runs in shards, written
atomically, so that ``--resume`` finishes an interrupted reproduction); then writes the data tables
(Parquet), ``meta.json``, ``scenarios/*.toml``, the figures and the report (docs/outputs.md),
each file atomically, with the directory's lock held.

- `ReproduceConfig`: what runs (seeds, episodes, algorithms, scenarios, formulations);
  `default_algorithms`: the learners it runs by default (the built-in ones).
- `reproduce`: runs it into a folder and writes everything; returns a summary with timings.
- `write_outputs`: the tables, meta.json and the report from a folder's finished runs.
- the tables themselves (episodes, checkpoints, runs, optima): `uavqirl.studies.tables`.
"""

from __future__ import annotations

import contextlib
import hashlib
import platform
import sys
import time
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from uavqirl.experiments.runs import (
    RunSpec,
    resolve_params,
)
from uavqirl.experiments.team_runs import team_mismatch
from uavqirl.model.limits import MAX_SEED
from uavqirl.model.numbers import format_number
from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.reporting.documents.worlds import TWINS_KEY
from uavqirl.reporting.numbers.frames import DEFAULT_TUNING, TUNING_ORDER
from uavqirl.studies.budgets import (
    SettingKey,
    apply_step_budgets,
    needs_step_budgets,
    step_budgets,
)
from uavqirl.studies.suites import (
    DEFAULT_SUITE,
    SUITES,
    ScenarioRef,
    ScenarioSource,
    get_suite,
    resolve_scenario,
)
from uavqirl.studies.tables import optima_rows, run_tables, write_parquet

if TYPE_CHECKING:
    from uavqirl.agents import HyperparameterSet

SCENARIOS: tuple[str, ...] = SUITES[DEFAULT_SUITE].scenarios
FORMULATIONS: tuple[str, ...] = ("paper", "arrive")
DEFAULT_SEEDS = 20
DEFAULT_EPISODES = 2000
QUICK_SEEDS = 4
QUICK_EPISODES = 500
DEFAULT_CHECKPOINT_EVERY = 10
"""A reproduction measures the greedy policy every 10 episodes (a sweep's default is 50)."""
TUNINGS: tuple[str, ...] = TUNING_ORDER
"""The built-in hyperparameter sets: the learners' defaults (``tuned``, from
benchmarks/tuning.py) and the paper-faithful ones (``paper``: `Agent.paper_hyperparameters`).
Beside them a reproduction runs any set `uavqirl.agents.load_set` reads: a shipped set by name,
or a set file (docs/learners.md, "Hyperparameter sets")."""
DEFAULT_TUNINGS: tuple[str, ...] = (DEFAULT_TUNING,)
DEFAULT_OUT = "results/reproduce"
OUTPUT_FOLDERS = ("figures", "scenarios")
"""Folders of a reproduction's outputs (besides the results directory's own)."""

def default_algorithms() -> tuple[str, ...]:
    """The learners a reproduction runs by default: the paper's, the built-in four.

    In registration order (`uavqirl.agents.BUILT_IN`); a learner registered later runs only
    when named (``ReproduceConfig(algorithms=...)``).
    """
    from uavqirl.agents import BUILT_IN

    return BUILT_IN


@dataclass(frozen=True)
class ReproduceConfig:
    """What a reproduction runs: every algorithm on every scenario under every formulation.

    With seeds 0 .. ``seeds`` - 1, for ``episodes`` episodes each (default hyperparameters;
    Q-learning anneals over the run). ``scenarios`` are preset names, TOML file paths or
    `Scenario` objects (their names must differ); ``suite`` (`uavqirl.studies.suites`) names
    the world they come from (`make` takes the suite's scenarios). ``tunings`` are the
    hyperparameter sets, as given: references `uavqirl.agents.load_set` reads (``tuned``,
    ``paper``, a shipped set's name, a set file); the tables label each by its set's ``name``
    (`label`).
    """

    seeds: int = DEFAULT_SEEDS
    episodes: int = DEFAULT_EPISODES
    algorithms: tuple[str, ...] = field(default_factory=default_algorithms)
    scenarios: tuple[ScenarioRef, ...] = SCENARIOS
    formulations: tuple[str, ...] = FORMULATIONS
    checkpoint_every: int = DEFAULT_CHECKPOINT_EVERY
    tunings: tuple[str, ...] = DEFAULT_TUNINGS
    suite: str = DEFAULT_SUITE

    def __post_init__(self) -> None:
        """Refuse an unknown suite or tuning, a repeated tuning, a checkpoint interval below 1.

        Every set is read here (a file once: `hyperparameter_set` keeps it); a bad one, a file
        without values for one of the algorithms, or two sets of the same label are refused
        in one line.
        """
        from uavqirl.agents import ALGORITHMS, load_set

        get_suite(self.suite)
        given = ",".join(self.tunings)
        if not self.tunings or len(set(self.tunings)) != len(self.tunings):
            raise ValueError(f"--hyperparameters {given}: {', '.join(TUNINGS)}, shipped sets "
                             "or set files, comma-separated, each once")
        sets = {}
        try:
            for ref in self.tunings:
                sets[ref] = hp_set = load_set(ref)
                if hp_set.kind == "file":
                    for algorithm in self.algorithms:
                        if algorithm in ALGORITHMS:
                            hp_set.values_for(algorithm)
        except ValueError as err:
            raise ValueError(f"--hyperparameters {given}: {err}") from None
        labels = [s.name for s in sets.values()]
        for i, label in enumerate(labels):
            if label in labels[:i]:
                raise ValueError(f"--hyperparameters {given}: two sets are labelled {label} "
                                 "(the label is a file's name key, else its stem: give one "
                                 "file another name)")
        object.__setattr__(self, "_sets", sets)
        if isinstance(self.checkpoint_every, bool) or not isinstance(self.checkpoint_every, int) \
                or self.checkpoint_every < 1:
            raise ValueError(f"--checkpoint-every {self.checkpoint_every}: must be an integer "
                             ">= 1 (episodes between greedy measurements)")

    @classmethod
    def make(cls, seeds: int | None = None, episodes: int | None = None, quick: bool = False,
             *, checkpoint_every: int | None = None,
             tunings: Sequence[str] | str = DEFAULT_TUNINGS,
             suite: str = DEFAULT_SUITE) -> ReproduceConfig:
        """The default configuration, or the quick one, with explicit overrides.

        ``tunings``: a sequence of set references (`TUNINGS`, shipped sets, set files) or
        their comma-separated text (``"paper,tuned"``, ``"tuned,my-sets/city.toml"``);
        ``suite``: the scenarios are the suite's (`uavqirl.studies.suites.SUITES`), and so are
        the episodes and the checkpoint interval where the suite sets them and the call does
        not (a city grid needs more episodes than the paper's).
        """
        chosen = get_suite(suite)
        scenarios = chosen.scenarios
        s = seeds if seeds is not None else (QUICK_SEEDS if quick else DEFAULT_SEEDS)
        if episodes is not None:
            e = episodes
        elif quick:
            e = chosen.quick_episodes or QUICK_EPISODES
        else:
            e = chosen.episodes or DEFAULT_EPISODES
        if checkpoint_every is None:
            checkpoint_every = chosen.checkpoint_every or DEFAULT_CHECKPOINT_EVERY
        if s < 1 or s > MAX_SEED + 1:
            raise ValueError(f"--seeds {format_number(s)}: must be >= 1 (and seeds 0..N-1 at "
                             "most 2**63 - 1)")
        if e < 1:
            raise ValueError(f"--episodes {format_number(e)}: must be >= 1")
        if isinstance(tunings, str):
            tunings = tuple(t.strip() for t in tunings.split(","))
        config = cls(seeds=s, episodes=e, checkpoint_every=checkpoint_every,
                     tunings=tuple(tunings), scenarios=scenarios, suite=suite,
                     algorithms=chosen.algorithms or default_algorithms())
        config.check_sizes()
        return config

    def check_sizes(self) -> None:
        """Refuse, before any work, too many runs or a run over the memory limit.

        At most `uavqirl.model.limits.max_runs` runs; each run's per-episode arrays
        within `uavqirl.model.limits.memory_limit`. Raises ValueError subclasses.
        """
        from uavqirl.model.limits import MAX_RUNS_ENV, check_memory, max_runs, train_episode_bytes

        count = (self.seeds * len(self.algorithms) * len(self.scenarios)
                 * len(self.formulations) * len(self.tunings))
        if count > max_runs():
            raise ValueError(f"--seeds {self.seeds}: {count} runs, at most {max_runs()} (set "
                             f"{MAX_RUNS_ENV} to raise it)")
        check_memory(train_episode_bytes(self.episodes, self.checkpoint_every, 0),
                     f"--episodes {self.episodes}",
                     f"each run's per-episode arrays ({self.episodes} episodes)")

    def hyperparameter_set(self, tuning: str = DEFAULT_TUNING) -> HyperparameterSet:
        """The set ``tuning`` names (`uavqirl.agents.load_set`; one of ``tunings``: read once)."""
        from uavqirl.agents import load_set

        known: dict[str, HyperparameterSet] = self.__dict__.get("_sets", {})
        return known[tuning] if tuning in known else load_set(tuning)

    def label(self, tuning: str) -> str:
        """What the tables' ``tuning`` column shows for ``tuning``: its set's name.

        ``tuned`` and ``paper`` as they are, a shipped set by its name, a file by ``file:`` and
        its ``name`` key (else its stem).
        """
        return self.hyperparameter_set(tuning).name

    def overrides(self, algorithm: str, tuning: str = DEFAULT_TUNING) -> dict[str, Any]:
        """What a run of ``algorithm`` changes from its defaults under ``tuning``.

        `uavqirl.agents.HyperparameterSet.overrides` at this reproduction's episodes:
        ``paper``: the learner's `paper_hyperparameters`; under both built-in sets a learner
        that anneals anneals over the whole run (``anneal_episodes`` = the episodes); a file:
        its values for the learner as given (a tuned ``anneal_episodes`` is kept).
        """
        return self.hyperparameter_set(tuning).overrides(algorithm, self.episodes)

    def set_records(self) -> dict[str, dict[str, Any]]:
        """What each set was, by label: its reference, name, kind, file, values, provenance."""
        return {self.label(t): {"reference": t, **self.hyperparameter_set(t).to_json_dict()}
                for t in self.tunings}

    def hyperparameters(self, tuning: str | None = None) -> dict[str, dict[str, Any]]:
        """Every hyperparameter of every algorithm under ``tuning`` (default: the first)."""
        tuning = tuning or self.tunings[0]
        return {a: dict(resolve_params(a, self.overrides(a, tuning))) for a in self.algorithms}

    def sources(self) -> list[ScenarioSource]:
        """The scenarios, resolved, in order.

        ValueError for two of the same name, for teams beside one-UAV scenarios (a report is
        of one kind) and for a team with a learner that cannot make one
        (`uavqirl.agents.team.TEAM_ALGORITHMS`).
        """
        out = [resolve_scenario(ref) for ref in self.scenarios]
        names = [s.scenario.name for s in out]
        for i, name in enumerate(names):
            if name in names[:i]:
                raise ValueError(f"scenarios: two scenarios are named {name!r}; names must "
                                 "differ (they name the results' rows and files)")
        teams = [s.scenario.name for s in out if s.scenario.n_uavs > 1]
        if teams and len(teams) < len(out):
            single = next(s.scenario.name for s in out if s.scenario.n_uavs == 1)
            raise ValueError(f"scenarios: {teams[0]} has several UAVs and {single} one; a "
                             "reproduction's scenarios are all teams or all one-UAV")
        wrong = team_mismatch([s.scenario for s in out], self.algorithms)
        if wrong is not None:
            raise ValueError(f"algorithms: {self.algorithms[wrong[0]]} {wrong[1]}")
        return out

    def tuned_runs(self) -> list[tuple[str, RunSpec]]:
        """Every (tuning's label, run) of the reproduction, in the tables' order.

        The label is the set's name (`label`), what the tables' ``tuning`` column shows.
        QiRL's first seed saves its policy (for the policy map) under the first tuning. Where
        a learner's paper-faithful set equals its defaults, both tunings name the same run (one
        run id), which runs once and appears under each tuning in the tables.
        """
        out = []
        sources = self.sources()
        for tuning in self.tunings:
            params = {a: resolve_params(a, self.overrides(a, tuning)) for a in self.algorithms}
            label = self.label(tuning)
            for src in sources:
                for formulation in self.formulations:
                    for algorithm in self.algorithms:
                        for seed in range(self.seeds):
                            out.append((label, RunSpec(
                                algorithm=algorithm, scenario=src.scenario,
                                formulation=formulation, seed=seed, episodes=self.episodes,
                                params=params[algorithm], scenario_path=src.path,
                                checkpoint_every=self.checkpoint_every,
                                save_policy=(algorithm == "qirl" and seed == 0
                                             and tuning == self.tunings[0]
                                             and src.scenario.n_uavs == 1))))
        return out

    def runs(self) -> list[RunSpec]:
        """Every distinct run (`tuned_runs` without repeats), in order."""
        out: dict[str, RunSpec] = {}
        for _, spec in self.tuned_runs():
            out.setdefault(spec.run_id, spec)
        return list(out.values())

    def command(self) -> str:
        """The command line that runs this configuration (Python-only settings noted)."""
        text = f"uavqirl reproduce --seeds {self.seeds} --episodes {self.episodes}"
        if self.suite != DEFAULT_SUITE:
            text += f" --suite {self.suite}"
        if self.checkpoint_every != DEFAULT_CHECKPOINT_EVERY:
            text += f" --checkpoint-every {self.checkpoint_every}"
        if self.tunings != DEFAULT_TUNINGS:
            text += f" --hyperparameters {','.join(self.tunings)}"
        extra = []
        if tuple(self.algorithms) != (get_suite(self.suite).algorithms or default_algorithms()):
            extra.append("algorithms " + ",".join(self.algorithms))
        if tuple(str(s) for s in self.scenarios) != get_suite(self.suite).scenarios:
            extra.append("scenarios " + ",".join(s.name if isinstance(s, Scenario) else str(s)
                                                 for s in self.scenarios))
        if tuple(self.formulations) != FORMULATIONS:
            extra.append("formulations " + ",".join(self.formulations))
        return text + (f" ({'; '.join(extra)})" if extra else "")


def spec_info(config: ReproduceConfig, runs: Sequence[RunSpec]) -> dict[str, Any]:
    """What the results directory records about the reproduction that made it (spec.json).

    With a set other than ``tuned`` and ``paper``, also what each set was
    (`ReproduceConfig.set_records`, key ``hyperparameter_sets``).
    """
    ids = sorted(r.run_id for r in runs)
    files = any(config.hyperparameter_set(t).kind == "file" for t in config.tunings)
    return {
        "kind": "reproduce",
        "source": config.command(),
        "fingerprint": hashlib.sha256("\n".join(ids).encode()).hexdigest()[:24],
        **({"hyperparameter_sets": config.set_records()} if files else {}),
    }


def _status(progress: bool, text: str) -> None:
    if progress:
        print(text, file=sys.stderr, flush=True)


def _check_replaceable(out: Path) -> None:
    """Refuse ``--force`` on anything but a reproduction's folder (StoreError, one line).

    ``--force`` deletes the runs of the folder it replaces; a sweep never deletes runs
    (docs/sweep.md), so a sweep's results directory, or one whose maker cannot be read, is
    never replaced. A folder that is absent, empty or not a results directory at all is left
    to the store (which creates, uses or refuses it).
    """
    from uavqirl.experiments.storage.atomic import read_json
    from uavqirl.experiments.storage.layout import SPEC_FILE
    from uavqirl.experiments.storage.store import StoreError

    spec = out / SPEC_FILE
    if not spec.is_file():
        return
    try:
        kind = read_json(spec).get("kind")
    except (OSError, ValueError, AttributeError):
        kind = None
    if kind != "reproduce":
        what = f"the results of a {kind}" if isinstance(kind, str) else "results of unknown origin"
        raise StoreError(f"{out}: holds {what}, not a reproduction; --force replaces only a "
                         "reproduction's folder (a sweep's runs are never deleted): choose "
                         "another --out")


def reproduce(out: str | Path = DEFAULT_OUT, config: ReproduceConfig | None = None, *,
              force: bool = False, resume: bool = False, workers: int | None = None,
              progress: bool = True) -> dict[str, Any]:
    """Run the reproduction into ``out`` and write its tables, figures and report.

    An existing results folder is refused unless ``resume`` (finish it: only the runs not yet
    done are run; a finished one gets its outputs rebuilt) or ``force`` (start afresh), with
    `uavqirl.experiments.storage.store.StoreError`. ``workers``: processes (default: every core this
    process may use); ``progress``: a progress bar (runs done, elapsed, ETA) and a status line
    on stderr.

    Returns a summary: ``directory``, ``runs``, ``ran``, ``skipped``, ``workers``, the timings
    ``learning_wall_s`` (the runs), ``outputs_wall_s`` (tables, figures, report) and
    ``total_wall_s``, and ``report_md`` and ``report_html``.
    """
    from uavqirl.experiments.sweeps.sweep import run_specs

    start = time.perf_counter()
    config = config or ReproduceConfig()
    if force:
        _check_replaceable(Path(out))
    info = spec_info(config, config.runs())
    tuned = config.tuned_runs()
    if needs_step_budgets(tuned):  # the deep runs' budgets come from the tabular runs
        from uavqirl.agents import is_deep
        from uavqirl.experiments.storage.store import finished_runs

        first = run_specs(_distinct(s for _, s in tuned if not is_deep(s.algorithm)), out,
                          info, workers=workers, resume=resume, force=force,
                          progress=progress)
        budgets = step_budgets(tuned, finished_runs(Path(out)))
        _status(progress, "deep learners' env steps per budget episode (the tabular runs' "
                          "mean episode length): " + ", ".join(
                              f"{s}/{f}: {n}" for (s, f, _), n in budgets.items()))
        # every run again (the tabular ones are done: skipped), so the bar counts them all
        second = run_specs(_distinct(s for _, s in apply_step_budgets(tuned, budgets)), out,
                           info, workers=workers, resume=True, progress=progress)
        counts = [second.total, first.ran + second.ran, second.skipped - first.ran,
                  max(first.workers, second.workers)]
    else:
        summary = run_specs(config.runs(), out, info, workers=workers, resume=resume,
                            force=force, progress=progress)
        counts = [summary.total, summary.ran, summary.skipped, summary.workers]
    learned = time.perf_counter()
    _status(progress, f"writing the tables, figures and report into {out} ...")
    with _holding(Path(out), info):
        paths = write_outputs(Path(out), config)
    done = time.perf_counter()
    _status(progress, f"done in {done - learned:.1f} s")
    return {"directory": str(out), "runs": counts[0], "ran": counts[1],
            "skipped": counts[2], "workers": counts[3],
            "learning_wall_s": learned - start, "outputs_wall_s": done - learned,
            "total_wall_s": done - start,
            "report_md": str(paths["report_md"]), "report_html": str(paths["report_html"])}


@contextlib.contextmanager
def _holding(out: Path, info: dict[str, Any]) -> Iterator[None]:
    """Hold the results directory (its lock, a new generation) while its outputs are written.

    No other reproduction writes them at the same time, and the directory is recorded as
    finished only once they are all written (an interrupted write leaves it 'interrupted', for
    ``--resume``). Temporary files an interrupted write left behind are removed first.
    """
    from uavqirl.experiments.storage.store import ResultsDir

    with ResultsDir(out, info, resume=True):
        for name in OUTPUT_FOLDERS:
            folder = out / name
            if folder.is_dir():
                for p in folder.iterdir():
                    if p.name.startswith(".") and p.name.endswith(".tmp"):  # atomic_write's
                        p.unlink(missing_ok=True)
        yield


def _distinct(specs: Iterable[RunSpec]) -> list[RunSpec]:
    """The runs without repeats (one run id once), in order."""
    return list({s.run_id: s for s in specs}.values())


def write_outputs(out: Path, config: ReproduceConfig) -> dict[str, Path]:
    """The tables, meta.json, scenarios/ and the report, from ``out``'s finished runs.

    The finished runs of ``config`` in ``out`` (its deep runs with their step budgets,
    `uavqirl.studies.budgets`); every file is written atomically. Returns the report's paths.
    """
    import pandas as pd

    import uavqirl
    from uavqirl.experiments.storage.store import atomic_write_text, finished_runs, write_json
    from uavqirl.reporting.documents.report import ReportData, build_report

    out = Path(out)
    records = finished_runs(out)
    tuned = config.tuned_runs()
    budgets: dict[SettingKey, int] = {}
    if needs_step_budgets(tuned):
        try:
            budgets = step_budgets(tuned, records)
        except RuntimeError:
            budgets = {}  # a tabular run is missing: the check below names the count
        tuned = apply_step_budgets(tuned, budgets)
    missing = [r.run_id for r in _distinct(s for _, s in tuned) if r.run_id not in records]
    if missing:
        raise RuntimeError(f"{out}: {len(missing)} runs are not finished; run again with "
                           "--resume")
    tables = run_tables([records[r.run_id] for _, r in tuned], [t for t, _ in tuned])
    sources = config.sources()
    tables["optima"] = pd.DataFrame(optima_rows(sources, config.formulations))
    for name, frame in tables.items():
        write_parquet(out / f"{name}.parquet", frame)
    files = {}
    for src in sources:
        rel = f"scenarios/{src.scenario.name}.toml"
        atomic_write_text(out / rel, src.text)
        files[src.scenario.name] = {
            "source": src.source, "file": rel,
            "sha256": hashlib.sha256(src.text.encode("utf-8")).hexdigest(), "toml": src.text}
    write_json(out / "meta.json", {
        "package_version": uavqirl.__version__,
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        "machine": f"{platform.node()} ({platform.machine()}, {platform.system()} "
                   f"{platform.release()}, Python {platform.python_version()}, "
                   f"{_cores()} cores)",
        "seeds": list(range(config.seeds)),
        "episodes": config.episodes,
        "hyperparameters": config.hyperparameters(),
        "tunings": [config.label(t) for t in config.tunings],
        "hyperparameters_by_tuning": {config.label(t): config.hyperparameters(t)
                                      for t in config.tunings},
        "hyperparameter_sets": config.set_records(),
        "checkpoint_every": config.checkpoint_every,
        "algorithms": list(config.algorithms),
        "scenarios": [s.scenario.name for s in sources],
        "scenario_files": files,
        "formulations": list(config.formulations),
        "command": config.command(),
        **({"step_budgets": [
            {"scenario": sc, "formulation": f, "tuning": t, "steps_per_episode": n,
             "env_steps_per_run": n * config.episodes}
            for (sc, f, t), n in budgets.items()]} if budgets else {}),
        **({"suite": config.suite, "suite_note": get_suite(config.suite).note,
            TWINS_KEY: dict(get_suite(config.suite).twins)}
           if config.suite != DEFAULT_SUITE else {}),
    })
    if any(src.scenario.n_uavs > 1 for src in sources):  # all teams (`sources` refuses a mix)
        from uavqirl.reporting.documents.team_report import build_team_report

        paths = build_team_report(ReportData.from_dir(out), out)
    else:
        paths = build_report(ReportData.from_dir(out), out)
    # Figures and scenario files of an earlier reproduction in this folder (replaced with
    # --force by one of other settings) would be mistaken for this one's: remove them.
    keep = {*paths.figures, *(out / f["file"] for f in files.values())}
    for name in OUTPUT_FOLDERS:
        for p in sorted((out / name).glob("*")):
            if p.is_file() and p not in keep and not p.name.startswith("."):
                p.unlink(missing_ok=True)
    return {"report_md": paths.markdown, "report_html": paths.html}


def _cores() -> int:
    from uavqirl.experiments.sweeps.backends import default_workers

    return default_workers()
