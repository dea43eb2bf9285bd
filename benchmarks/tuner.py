"""Benchmark of the tuner's overhead: Optuna's own time per trial against the trial's training.

One learner's study (``uavqirl tune paper-env1 --algorithm qirl``: both formulations x 20 seeds
(the reproduction's) x 2000 episodes, checkpoints every 10, the default 5 groups read by the
median pruner), ``--trials`` trials in one process on a SQLite storage in a temporary folder;
then the same at the tune's default 5 seeds, whose trials are four times shorter (the overhead
per trial is about the same, so its share four times larger). Optuna's
time per trial is everything the search loop spends outside the trial's own work (sampling,
storage, heartbeats, pruning and reporting calls, counting the budget), measured from the
trials' timestamps (`measure`); the ratio is against the mean training time of a trial
(``train_s``: the learners' compiled calls). Both come from one run, so a loaded machine
shifts both.

    .venv/bin/python benchmarks/tuner.py [--trials N]
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import tempfile
from pathlib import Path

import figures  # benchmarks/figures.py
from uavqirl.agents.training import warm_up
from uavqirl.studies.tuning.engine import TuneConfig, search, trial_result
from uavqirl.studies.tuning.studies import quiet_optuna


def measure(trials: int, seeds: int) -> tuple[float, float, float, float, int, int]:
    """(Optuna's time per trial, between and inside the trials, training per trial, trials,
    pruned) of one study.

    From the trials' own timestamps, so that the study's one-time set-up (opening the storage,
    the first compile) is not counted: between trials, from one trial's end to the next one's
    start (asking the sampler, the heartbeat's start and stop, the callbacks); inside, a
    trial's time outside its runs (the budget check's read, the suggestions, the user
    attributes, telling the result) plus the Optuna calls timed among its runs (the reports
    and the pruner).
    """
    with tempfile.TemporaryDirectory() as tmp:
        config = TuneConfig(scenarios=("paper-env1",), algorithms=("qirl",), trials=trials,
                            seeds=seeds, out=str(Path(tmp) / "bench.toml"), holdout_seeds=0,
                            progress=False)
        study = search(config, "qirl", config.runs(), lambda _line: None, None)
        with quiet_optuna():
            done = sorted((t for t in study.get_trials(deepcopy=False) if trial_result(t)),
                          key=lambda t: t.datetime_start)
    results = [trial_result(t) for t in done]
    # the trial's time outside its runs, plus the Optuna calls made among them (the reports and
    # the pruner: inside the runs' wall time)
    inside = [(t.datetime_complete - t.datetime_start).total_seconds() - r["wall_s"]
              + r["optuna_in_runs_s"] for t, r in zip(done, results, strict=True)]
    between = [(b.datetime_start - a.datetime_complete).total_seconds()
               for a, b in itertools.pairwise(done)]
    n = len(done)
    train = statistics.fmean(r["train_s"] for r in results)
    pruned = sum(t.state.name == "PRUNED" for t in done)
    return (statistics.fmean(inside) + statistics.fmean(between), statistics.fmean(between),
            statistics.fmean(inside), train, n, pruned)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--trials", type=int, default=30)
    args = parser.parse_args()
    warm_up()
    for seeds in (20, 5):
        optuna_s, outside, inside, train, n, pruned = measure(args.trials, seeds)
        print(f"{seeds} seeds: {n} trials ({pruned} pruned) of {2 * seeds} runs x 2000 "
              f"episodes; training per trial {train:.3f} s; Optuna per trial "
              f"{optuna_s * 1000:.1f} ms (between trials {outside * 1000:.1f} ms, inside "
              f"{inside * 1000:.1f} ms): {100 * optuna_s / train:.2f} % of the training")
        suffix = "" if seeds == 20 else f"_{seeds}_seeds"
        figures.note("tuner", f"optuna_per_trial_s{suffix}", optuna_s, "s")
        figures.note("tuner", f"train_per_trial_s{suffix}", train, "s")
        figures.note("tuner", f"optuna_share_of_training{suffix}", optuna_s / train, "ratio")
    figures.save()


if __name__ == "__main__":
    main()
