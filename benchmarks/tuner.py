"""Benchmark of the tuner's overhead: Optuna's own time per trial against the trial's training.

One learner's study (``uavqirl tune paper-env1 --algorithm qirl``, the default trial: both
formulations x 5 seeds x 2000 episodes, checkpoints every 10, 10 groups read by the median
pruner), ``--trials`` trials in one process on a SQLite storage in a temporary folder. Optuna's
time per trial is everything the search loop spends outside the trial's own work (sampling,
storage, heartbeats, pruning and reporting calls, counting the budget), measured as the loop's
wall time minus the trials' run time, plus the Optuna calls timed inside the trials
(``optuna_s``, the rungs' report and prune calls included: the result's own storage write is
counted outside); the ratio is against the mean training time of a trial (``train_s``: the
learners' compiled calls). Both come from one run, so a loaded machine shifts both.

    .venv/bin/python benchmarks/tuner.py [--trials N]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import figures  # benchmarks/figures.py
from uavqirl.agents.training import warm_up
from uavqirl.studies.tuning.engine import TuneConfig, search, trial_result
from uavqirl.studies.tuning.studies import quiet_optuna


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--trials", type=int, default=20)
    args = parser.parse_args()
    warm_up()
    with tempfile.TemporaryDirectory() as tmp:
        config = TuneConfig(scenarios=("paper-env1",), algorithms=("qirl",),
                            trials=args.trials, out=str(Path(tmp) / "bench.toml"),
                            holdout_seeds=0, progress=False)
        runs = config.runs()
        start = time.perf_counter()
        study = search(config, "qirl", runs, lambda _line: None, None)
        loop = time.perf_counter() - start
        with quiet_optuna():
            trials = [t for t in study.get_trials(deepcopy=False) if trial_result(t)]
    results = [trial_result(t) for t in trials]
    n = len(trials)
    train = sum(r["train_s"] for r in results) / n
    inside = sum(r["optuna_s"] for r in results) / n
    outside = (loop - sum(r["wall_s"] + r["optuna_s"] for r in results)) / n
    optuna_s = max(0.0, outside) + inside
    pruned = sum(t.state.name == "PRUNED" for t in trials)
    print(f"{n} trials ({pruned} pruned) of {runs.count} runs x {config.episodes} episodes in "
          f"{loop:.1f} s")
    print(f"  training per trial {train:.3f} s; Optuna per trial {optuna_s * 1000:.1f} ms "
          f"(outside the trial {outside * 1000:.1f} ms, inside {inside * 1000:.1f} ms): "
          f"{100 * optuna_s / train:.2f} % of the training")
    figures.note("tuner", "optuna_per_trial_s", optuna_s, "s")
    figures.note("tuner", "train_per_trial_s", train, "s")
    figures.note("tuner", "optuna_share_of_training", optuna_s / train, "ratio")
    figures.save()


if __name__ == "__main__":
    main()
