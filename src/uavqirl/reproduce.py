"""`uavqirl reproduce`: the paper's Fig. 3, honestly and better.

Runs QiRL, QiRL-Grover and the two Q-learning baselines on `paper-env1` and `paper-env2`, under
the `paper` formulation (as written) and the `arrive` one, over N seeds, in parallel, into a
durable results directory; then writes the data tables (Parquet), `meta.json`, the figures and
the report (docs/outputs.md).
"""

from __future__ import annotations

import hashlib
import io
import json
import platform
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from uavqirl.experiments import RunSpec, resolve_params
from uavqirl.scenario import Scenario

ALGORITHMS: tuple[str, ...] = ("qirl", "qirl-grover", "qlearning-egreedy", "qlearning-boltzmann")
SCENARIOS: tuple[str, ...] = ("paper-env1", "paper-env2")
FORMULATIONS: tuple[str, ...] = ("paper", "arrive")
DEFAULT_SEEDS = 20
DEFAULT_EPISODES = 2000
QUICK_SEEDS = 4
QUICK_EPISODES = 500
DEFAULT_OUT = "results/reproduce"


@dataclass(frozen=True)
class ReproduceConfig:
    """What a reproduction runs."""

    seeds: int = DEFAULT_SEEDS
    episodes: int = DEFAULT_EPISODES
    algorithms: tuple[str, ...] = ALGORITHMS
    scenarios: tuple[str, ...] = SCENARIOS
    formulations: tuple[str, ...] = FORMULATIONS

    @classmethod
    def make(cls, seeds: int | None = None, episodes: int | None = None, quick: bool = False
             ) -> ReproduceConfig:
        """The default configuration, or the quick one, with explicit overrides."""
        s = seeds if seeds is not None else (QUICK_SEEDS if quick else DEFAULT_SEEDS)
        e = episodes if episodes is not None else (QUICK_EPISODES if quick else DEFAULT_EPISODES)
        if s < 1:
            raise ValueError(f"--seeds {s}: must be >= 1")
        if e < 1:
            raise ValueError(f"--episodes {e}: must be >= 1")
        return cls(seeds=s, episodes=e)

    def overrides(self, algorithm: str) -> dict[str, Any]:
        """Hyperparameters that follow the run length: Q-learning anneals over the run."""
        from uavqirl.agents import get_algorithm

        names = {h.name for h in get_algorithm(algorithm).hyperparameters}
        return {"anneal_episodes": self.episodes} if "anneal_episodes" in names else {}

    def runs(self) -> list[RunSpec]:
        """Every run, QiRL's first seed saving its policy (for the policy map)."""
        out = []
        for name in self.scenarios:
            scenario = Scenario.load(name)
            for formulation in self.formulations:
                for algorithm in self.algorithms:
                    params = resolve_params(algorithm, self.overrides(algorithm))
                    for seed in range(self.seeds):
                        out.append(RunSpec(
                            algorithm=algorithm, scenario=scenario, formulation=formulation,
                            seed=seed, episodes=self.episodes, params=params,
                            save_policy=(algorithm == "qirl" and seed == 0)))
        return out


def spec_info(config: ReproduceConfig, runs: Sequence[RunSpec]) -> dict[str, Any]:
    """What the results directory records about the reproduction that made it."""
    ids = sorted(r.run_id for r in runs)
    return {
        "kind": "reproduce",
        "source": f"uavqirl reproduce --seeds {config.seeds} --episodes {config.episodes}",
        "fingerprint": hashlib.sha256("\n".join(ids).encode()).hexdigest()[:24],
    }


def reproduce(out: str | Path = DEFAULT_OUT, config: ReproduceConfig | None = None, *,
              force: bool = False, resume: bool = False, workers: int | None = None,
              progress: bool = True) -> dict[str, Any]:
    """Run the reproduction into ``out`` and write its tables, figures and report.

    Returns a summary: the directory, the run counts and timings, and the report's paths.
    """
    from uavqirl.sweep import run_specs

    config = config or ReproduceConfig()
    runs = config.runs()
    start = time.perf_counter()
    summary = run_specs(runs, out, spec_info(config, runs), workers=workers, resume=resume,
                        force=force, progress=progress)
    learn_s = time.perf_counter() - start
    paths = write_outputs(Path(out), config, runs)
    return {"directory": str(out), "runs": summary.total, "ran": summary.ran,
            "skipped": summary.skipped, "learning_wall_s": learn_s,
            "total_wall_s": time.perf_counter() - start,
            "report_md": str(paths["report_md"]), "report_html": str(paths["report_html"])}


def write_outputs(out: Path, config: ReproduceConfig, runs: Sequence[RunSpec]
                  ) -> dict[str, Path]:
    """The tables, meta.json, scenarios/ and the report, from the finished run files."""
    import uavqirl
    from uavqirl.experiments import optima
    from uavqirl.planning import plan
    from uavqirl.report import ReportData, build_report
    from uavqirl.store import atomic_write_text, finished_runs, write_json

    records = finished_runs(out)
    wanted = [records[r.run_id] for r in runs]
    tables = run_tables(wanted)
    rows = []
    for spec in {(r.scenario.name, r.formulation): r for r in runs}.values():
        ret = plan(spec.scenario, "return", spec.formulation)
        esutr = plan(spec.scenario, "esutr", spec.formulation)
        refs = optima(spec.scenario, spec.formulation)
        rows.append({
            "scenario": spec.scenario.name, "formulation": spec.formulation,
            "optimum_return": ret.value,
            "optimum_return_trajectory": json.dumps([list(c) for c in ret.trajectory]),
            "esutr_optimum": esutr.value,
            "esutr_trajectory": json.dumps([list(c) for c in esutr.trajectory]),
            "shortest_path_esutr": refs["shortest_path_esutr"],
        })
    import pandas as pd

    tables["optima"] = pd.DataFrame(rows)
    for name, frame in tables.items():
        write_parquet(out / f"{name}.parquet", frame)
    for name in config.scenarios:
        scenario = Scenario.load(name)
        atomic_write_text(out / "scenarios" / f"{name}.toml", scenario.to_toml())
    hyper = {alg: dict(resolve_params(alg, config.overrides(alg))) for alg in config.algorithms}
    write_json(out / "meta.json", {
        "package_version": uavqirl.__version__,
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        "machine": f"{platform.node()} ({platform.machine()}, {platform.system()} "
                   f"{platform.release()}, Python {platform.python_version()})",
        "seeds": list(range(config.seeds)),
        "episodes": config.episodes,
        "hyperparameters": hyper,
        "algorithms": list(config.algorithms),
        "scenarios": list(config.scenarios),
        "formulations": list(config.formulations),
        "command": f"uavqirl reproduce --seeds {config.seeds} --episodes {config.episodes}",
    })
    paths = build_report(ReportData.from_dir(out), out)
    return {"report_md": paths.markdown, "report_html": paths.html}


def run_tables(records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The episodes, checkpoints and runs tables (docs/outputs.md) of finished run records."""
    import pandas as pd

    key = ("algorithm", "scenario", "formulation", "seed")
    ep_parts, cp_rows, run_rows = [], [], []
    for rec in records:
        curves = rec["curves"]
        n = len(curves["return"])
        ep_parts.append(pd.DataFrame({
            **{k: [rec[k]] * n for k in key},
            "episode": range(1, n + 1), "return": curves["return"],
            "length": curves["length"], "reached": curves["reached"],
        }))
        for cp in rec["checkpoints"]:
            cp_rows.append({**{k: rec[k] for k in key}, "episode": cp["episode"],
                            "quality": cp["quality"], "greedy_return": cp["greedy_return"],
                            "greedy_esutr": cp["greedy_esutr"], "reached": cp["reached"]})
        run_rows.append({
            **{k: rec[k] for k in key}, "episodes": rec["episodes"],
            "hyperparameters": json.dumps(rec["hyperparameters"], sort_keys=True),
            "final_return": rec["final_return"], "optimum_return": rec["optimum_return"],
            "quality": rec["quality"], "greedy_esutr": rec["greedy_esutr"],
            "esutr_optimum": rec["esutr_optimum"], "reached": rec["reached_destination"],
            "trajectory": json.dumps(rec["trajectory"]), "wall_s": rec["kernel_s"],
            "episodes_to_threshold": rec["episodes_to_threshold"],
            "data_bits": rec["data_bits"],
            "user_mean_rate_bps": json.dumps(rec["user_mean_rate_bps"]),
            "run_id": rec["run_id"],
        })
    episodes = pd.concat(ep_parts, ignore_index=True) if ep_parts else pd.DataFrame()
    runs = pd.DataFrame(run_rows)
    if not runs.empty:
        runs["episodes_to_threshold"] = runs["episodes_to_threshold"].astype("Int64")
        runs["greedy_esutr"] = runs["greedy_esutr"].astype("Float64")
    checkpoints = pd.DataFrame(cp_rows)
    if not checkpoints.empty:
        checkpoints["greedy_esutr"] = checkpoints["greedy_esutr"].astype("Float64")
    return {"episodes": episodes, "checkpoints": checkpoints, "runs": runs}


def write_parquet(path: Path, frame: Any) -> None:
    """Write a DataFrame as Parquet, atomically."""
    from uavqirl.store import atomic_write_bytes

    buf = io.BytesIO()
    frame.to_parquet(buf, index=False)
    atomic_write_bytes(path, buf.getvalue())
