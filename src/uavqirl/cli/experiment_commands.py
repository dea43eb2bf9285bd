"""The experiment commands: ``uavqirl reproduce``, ``uavqirl sweep`` and ``uavqirl results``."""

from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Any

from uavqirl.cli.output import PROG, text_table, value_text


def _announce(args: argparse.Namespace, text: str) -> None:
    """A line on stderr saying what a long command is about to do, for a person watching.

    Only where stderr is a terminal and progress is on, so that a script that reads stderr sees
    the one error line alone when the input turns out bad (the results folder, say).
    """
    if not args.no_progress and sys.stderr.isatty():
        print(text, file=sys.stderr)


class WorkersWarning(UserWarning):
    """``--workers`` above the cores this process may use (the runs then share them)."""


def _check_workers(args: argparse.Namespace) -> None:
    """Warn (one line) where ``--workers`` exceeds the cores; the runner caps it at the runs."""
    from uavqirl.experiments.sweeps.backends import default_workers

    cores = default_workers()
    if args.workers is not None and args.workers > cores:
        import warnings

        warnings.warn(f"--workers {args.workers} is above the {cores} cores this process may "
                      "use: the workers share them (and are never more than the runs to do)",
                      WorkersWarning, stacklevel=2)


def cmd_reproduce(args: argparse.Namespace) -> str:
    """``uavqirl reproduce``."""
    from uavqirl.studies.reproduce import ReproduceConfig, reproduce
    from uavqirl.studies.suites import get_suite

    config = ReproduceConfig.make(args.seeds, args.episodes, args.quick,
                                  checkpoint_every=args.checkpoint_every,
                                  tunings=args.hyperparameters, suite=args.suite)
    if args.out is None:
        args.out = get_suite(args.suite).out
    _check_workers(args)
    if args.force and args.resume:
        raise ValueError("--force and --resume: give one of them")
    _announce(args, f"{PROG} reproduce: {len(config.algorithms)} algorithms x "
                    f"{len(config.scenarios)} scenarios x {len(config.formulations)} formulations "
                    f"x {config.seeds} seeds x {len(config.tunings)} hyperparameter sets, "
                    f"{config.episodes} episodes each, into {args.out}")
    summary = reproduce(args.out, config, force=args.force, resume=args.resume,
                        workers=args.workers, progress=not args.no_progress)
    return reproduce_summary(summary)


def reproduce_summary(summary: dict[str, Any]) -> str:
    """The terminal summary of a reproduction: its runs table per setting, then its files.

    ``summary`` as `uavqirl.studies.reproduce.reproduce` returns it. The medians of episodes
    to threshold are `uavqirl.reporting.numbers.statistics.episodes_median`, as in the report.
    """
    import pandas as pd

    from uavqirl.reporting.numbers.statistics import episodes_median, never_as_inf

    out = summary["directory"]
    runs = pd.read_parquet(os.path.join(out, "runs.parquet"))
    keys = ["scenario", "formulation", "algorithm"]
    if "tuning" in runs.columns and runs["tuning"].nunique() > 1:
        keys.insert(2, "tuning")

    def median_text(values: Any) -> str:  # "—" where no run has the figure
        median = float(pd.to_numeric(values, errors="coerce").astype(float).median())
        return "—" if median != median else f"{median:.3f}"

    def median_of(g: Any, column: str) -> str:
        # null in the runs table is "never": +inf in the median, as in the report
        return episodes_median(never_as_inf(g[column])).text

    # teams of three or more have no quality (no exact optimum): their return / lower bound
    bounded = "return_over_lower_bound" in runs.columns \
        and bool(runs["quality"].isna().any() and runs["return_over_lower_bound"].notna().any())
    rows = []
    for key, g in runs.groupby(keys, sort=True):
        extra = [median_text(g["return_over_lower_bound"])] if bounded else []
        rows.append([*key, median_text(g["quality"]), *extra,
                     f"{g['reached'].mean() * 100:.0f} %",
                     *(["—", "—"] if g["quality"].isna().all() else  # no quality: no θ
                       [median_of(g, "greedy_episodes"), median_of(g, "behaviour_episodes")]),
                     f"{g['wall_s'].mean():.2f}"])
    lines = text_table([*keys, "quality (median)",
                        *(["return/lower bound (median)"] if bounded else []), "arrive",
                        "greedy q>=0.9 (episodes)", "behaviour >=0.9 R* (episodes)",
                        "learn s/run"], rows,
                       [False] * len(keys) + [True] * (5 + bounded))
    lines += ["", f"{summary['runs']} runs ({summary['ran']} run now, {summary['skipped']} "
                  f"already done) in {summary['total_wall_s']:.1f} s",
              f"report: {summary['report_md']}", f"        {summary['report_html']}",
              f"verdicts: {os.path.join(out, 'verdicts.json')}"]
    return "\n".join(lines) + "\n"


def cmd_sweep(args: argparse.Namespace) -> str:
    """``uavqirl sweep``."""
    from uavqirl.experiments.sweeps.sweep import load_sweep, run_specs, sweep_spec_info

    _check_workers(args)
    if args.study:
        from uavqirl.studies.robustness import run_study

        if args.file:
            raise ValueError("give a SWEEP file or --study, not both")
        return run_study(args.study, args.out, quick=args.quick, backend=args.backend,
                         address=args.address, workers=args.workers, resume=args.resume,
                         progress=not args.no_progress)
    if not args.file:
        raise ValueError("sweep needs a SWEEP.toml file or --study NAME")
    if args.quick:
        raise ValueError("--quick applies to --study only")
    sw = load_sweep(args.file)
    specs = sw.runs()
    _announce(args, f"{PROG} sweep: {len(specs)} runs ({len(sw.scenarios)} scenarios, "
                    f"{sum(len(a.settings) for a in sw.algorithms)} settings, "
                    f"{len(sw.seeds)} seeds) into {args.out}")
    s = run_specs(specs, args.out, sweep_spec_info(sw), backend=args.backend,
                  address=args.address, workers=args.workers, resume=args.resume,
                  progress=not args.no_progress)
    timing = (f"; {s.wall_s:.1f} s on {s.workers} {s.backend} workers "
              f"({s.kernel_share * 100:.0f} % of worker time in the learning kernels)"
              if s.ran else " (nothing left to run)")
    return (f"{s.total} runs: {s.ran} run now, {s.skipped} already done{timing}\n"
            f"results: uavqirl results {args.out}\n")


def cmd_results(args: argparse.Namespace) -> str:
    """``uavqirl results``."""
    from uavqirl.experiments.runs import failed_runs
    from uavqirl.experiments.sweeps.sweep import results

    if args.series and not args.json:
        raise ValueError("--series: only with --json (the curves do not fit a table)")
    if args.failed and args.series:
        raise ValueError("--failed: not with --series (a failed run has no curves)")
    rows = results(args.directory, series=args.series)
    failed = list(failed_runs(args.directory).values())
    if args.failed:
        if args.json:
            return json.dumps(failed, indent=1, allow_nan=False) + "\n"
        lines = text_table(["scenario", "formulation", "algorithm", "seed", "run_id", "error"],
                           [[f["scenario"], f["formulation"], f["algorithm"], str(f["seed"]),
                             f["run_id"], f["error"]] for f in failed],
                           [False, False, False, True, False, False])
        lines.append(f"{len(failed)} failed runs")
        return "\n".join(lines) + "\n"
    if args.json:
        # one JSON style, with or without the series: indented
        return json.dumps(rows, indent=1, allow_nan=False) + "\n"
    # teams: the greedy return over the lower bound (the best-response plan) and the
    # interval's gap beside the quality (the only figures of a team of three or more)
    teams = any("n_uavs" in r for r in rows)
    table = []
    for r in rows:
        hp = ",".join(f"{k}={value_text(v)}" for k, v in sorted(r["hyperparameters"].items()))
        e2t = r["episodes_to_threshold"]
        bounds = ([_fixed(r.get("return_over_lower_bound"), "{:.3f}"),
                   _fixed(r.get("gap"), "{:.2%}")] if teams else [])
        table.append([r["scenario"], r["formulation"], r["algorithm"], str(r["seed"]),
                      _fixed(r["quality"], "{:.3f}"), *bounds,
                      "-" if e2t is None else str(e2t),
                      "yes" if r["reached_destination"] else "no", hp[:40]])
    bound_heads = ["ret/lower", "gap"] if teams else []
    lines = text_table(["scenario", "formulation", "algorithm", "seed", "quality", *bound_heads,
                        "ep.to q", "arrives", "hyperparameters"], table,
                       [False, False, False, True, True, *([True] * len(bound_heads)), True,
                        False, False])
    lines.append(f"{len(rows)} finished runs")
    if teams:
        lines.append("teams: ret/lower = greedy team return / lower bound (the best-response "
                     "plan's return),")
        lines.append("gap = (upper - lower) / upper of the certified interval; quality needs "
                     "the exact optimum (two UAVs)")
    if failed:
        lines.append(f"{len(failed)} failed runs, not listed above (why: {PROG} results "
                     f"{args.directory} --failed; --resume runs them again)")
    return "\n".join(lines) + "\n"


def _fixed(value: float | None, form: str) -> str:
    """A number of the results listing, "-" for null."""
    return "-" if value is None else form.format(value)


def _workers_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=int, default=None,
                   help="worker processes (default: all cores)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def add_reproduce(sub: Any) -> None:
    """Add ``uavqirl reproduce`` to the subparsers."""
    from uavqirl.studies.reproduce import (
        DEFAULT_CHECKPOINT_EVERY,
        DEFAULT_EPISODES,
        DEFAULT_OUT,
        DEFAULT_SEEDS,
        DEFAULT_TUNINGS,
    )
    from uavqirl.studies.suites import DEFAULT_SUITE, SUITES

    p = sub.add_parser(
        "reproduce", help="reproduce the paper's Fig. 3 (runs, figures, report)",
        description="Run QiRL, QiRL-Grover and both Q-learning baselines on paper-env1 and "
                    "paper-env2 (--suite realistic, city: on the scenarios they name; --suite "
                    "multi: teams of 2 to 4 UAVs of QiRL and both Q-learners; --suite deep: "
                    "PPO and DQN beside QiRL and both Q-learners) under the "
                    "'paper' and 'arrive' formulations over many seeds, in "
                    "parallel; write the data (Parquet), the figures and report.md/.html.")
    p.add_argument("--suite", default=DEFAULT_SUITE, metavar="|".join(SUITES),
                   help="the worlds: 'paper' (default: paper-env1, paper-env2) or 'realistic' "
                        "(thermal noise on the paper's layouts, Al-Hourani urban and 3GPP "
                        "UMa-AV radios, expected and sampled fading rewards: "
                        + ", ".join(SUITES["realistic"].scenarios) + ") or 'city' (city maps: "
                        + ", ".join(SUITES["city"].scenarios) + ") or 'multi' (teams of 2 to 4: "
                        + ", ".join(SUITES["multi"].scenarios) + ") or 'deep' (PPO and "
                        "DQN beside QiRL and the Q-learners, equal env steps per run: "
                        + ", ".join(SUITES["deep"].scenarios) + "; the deep extra)")
    p.add_argument("--out", default=None,
                   help=f"results folder (default {DEFAULT_OUT}; --suite realistic: "
                        f"{SUITES['realistic'].out}, --suite city: {SUITES['city'].out}, "
                        f"--suite multi: {SUITES['multi'].out}, --suite deep: "
                        f"{SUITES['deep'].out})")
    p.add_argument("--seeds", type=int, default=None,
                   help=f"seeds per setting (default {DEFAULT_SEEDS}; --quick: fewer)")
    p.add_argument("--episodes", type=int, default=None,
                   help=f"episodes per run (default {DEFAULT_EPISODES}, --suite city: "
                        f"{SUITES['city'].episodes}; --quick: fewer)")
    p.add_argument("--quick", action="store_true", help="fewer seeds and episodes")
    p.add_argument("--checkpoint-every", type=int, default=None,
                   metavar="N", help="measure the greedy policy every N episodes (default "
                                     f"{DEFAULT_CHECKPOINT_EVERY}, --suite city: "
                                     f"{SUITES['city'].checkpoint_every})")
    p.add_argument("--hyperparameters", default=",".join(DEFAULT_TUNINGS),
                   metavar="SET[,SET...]",
                   help="the hyperparameter sets, comma-separated, each once, side by side: "
                        "tuned (the learners' defaults, the default), paper (the "
                        "paper-faithful settings), a shipped set or a set file (.toml or a "
                        "path); docs/learners.md, 'Hyperparameter sets'")
    p.add_argument("--force", action="store_true", help="replace an existing results folder")
    p.add_argument("--resume", action="store_true",
                   help="finish an interrupted run (or rebuild a finished one's report)")
    _workers_arg(p)
    p.set_defaults(handler=cmd_reproduce)


def add_sweep(sub: Any) -> None:
    """Add ``uavqirl sweep`` to the subparsers."""
    from uavqirl.experiments.sweeps.backends import BACKENDS

    p = sub.add_parser(
        "sweep", help="run a sweep (hyperparameters x scenarios x seeds), durably",
        description="Run every run of a sweep file (docs/sweep.md) into --out. Each finished "
                    "run is written atomically; --resume skips the runs already done; Ctrl-C "
                    "stops cleanly. --study robustness runs the built-in robustness study.")
    p.add_argument("file", nargs="?", metavar="SWEEP.toml", help="the sweep file")
    p.add_argument("--study", choices=("robustness",), default=None,
                   help="a built-in study instead of a file")
    p.add_argument("--quick", action="store_true", help="a smaller study (with --study)")
    p.add_argument("--out", required=True, help="results folder")
    p.add_argument("--backend", choices=BACKENDS, default="local",
                   help="local process pool (default) or Ray")
    p.add_argument("--address", default=None,
                   help="Ray cluster address (default: start a local one)")
    p.add_argument("--resume", action="store_true",
                   help="continue an interrupted sweep (takes over a dead owner's lock)")
    _workers_arg(p)
    p.set_defaults(handler=cmd_sweep)


def add_results(sub: Any) -> None:
    """Add ``uavqirl results`` to the subparsers."""
    p = sub.add_parser("results", help="list the finished runs of a results folder",
                       description="Every finished run of a sweep or reproduction folder.")
    p.add_argument("directory", metavar="DIR")
    p.add_argument("--json", action="store_true",
                   help="a JSON list: run_id, algorithm, scenario, scenario_path, formulation, "
                        "seed, hyperparameters, final_return, optimum_return, quality, "
                        "episodes_to_threshold, greedy_episodes, greedy_sustained_episodes, "
                        "behaviour_episodes, behaviour_sustained_episodes (the convergence "
                        "figures: null if never reached), greedy_esutr, reached_destination")
    p.add_argument("--series", action="store_true",
                   help="with --json: each row also has its checkpoints, its per-episode "
                        "curves (return, length, reached) and its greedy trajectory")
    p.add_argument("--failed", action="store_true",
                   help="list the failed runs instead (with --json: run_id, algorithm, "
                        "scenario, scenario_path, formulation, seed, episodes, "
                        "hyperparameters, error, generation)")
    p.set_defaults(handler=cmd_results)
