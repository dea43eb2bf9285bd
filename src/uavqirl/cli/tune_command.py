"""``uavqirl tune``: search the learners' hyperparameters on Optuna with equal budgets."""

from __future__ import annotations

import argparse
import shlex
import sys
from typing import Any

__all__ = ["add_tune", "cmd_tune"]


def cmd_tune(args: argparse.Namespace) -> str:
    """``uavqirl tune``: run the studies, write the set file (and the report); say the result."""
    from uavqirl.studies.tuning.engine import TuneConfig
    from uavqirl.studies.tuning.tune import tune

    config = TuneConfig(
        scenarios=tuple(args.scenarios), algorithms=tuple(args.algorithm or ()),
        trials=args.trials, episodes=args.episodes, seeds=args.seeds,
        formulations=tuple(args.formulation or ("paper", "arrive")),
        checkpoint_every=args.checkpoint_every, rungs=args.groups, pruner=args.pruner,
        sampler_seed=args.sampler_seed, out=args.out, storage=args.storage, study=args.study,
        resume=args.resume, workers=args.workers, timeout=args.timeout,
        holdout=tuple(args.holdout or ()), holdout_seeds=args.holdout_seeds,
        report=args.report, progress=not args.no_progress,
        heartbeat_s=args.heartbeat, grace_s=3 * args.heartbeat,
        command="uavqirl tune " + " ".join(shlex.quote(a) for a in sys.argv[2:])
        if len(sys.argv) > 1 and sys.argv[1] == "tune" else "",
        set_name=args.name)

    def say(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    tune(config, say)
    return f"{config.out}\n"


def add_tune(sub: Any) -> None:
    """Add ``uavqirl tune`` to the subparsers."""
    from uavqirl.studies.tuning.engine import (
        DEFAULT_EPISODES,
        DEFAULT_RUNGS,
        DEFAULT_SEEDS,
        DEFAULT_TRIALS,
        HOLDOUT_SEEDS,
    )
    from uavqirl.studies.tuning.studies import HEARTBEAT_S, PRUNERS

    p = sub.add_parser(
        "tune", help="tune the learners' hyperparameters for your scenarios (Optuna)",
        description="Search each learner's hyperparameters (where `uavqirl algorithms` says "
                    "'tune searches') with the same budget for every learner: a seeded TPE "
                    "sampler, a pruner on the greedy-quality checkpoints, one Optuna study per "
                    "learner in a storage that --resume continues; then the winner and the "
                    "defaults on held-back seeds (and --holdout scenarios); writes a "
                    "hyperparameter-set file that train, sweep files and reproduce accept "
                    "(--hyperparameters FILE). docs/tuning.md.")
    p.add_argument("scenarios", nargs="+", metavar="SCENARIO",
                   help="preset names or scenario TOML files to tune on")
    p.add_argument("--algorithm", action="append", metavar="NAME",
                   help="a learner to tune (repeatable; required; a deep learner's trials "
                        "run whole, not pruned)")
    p.add_argument("--trials", type=int, default=DEFAULT_TRIALS,
                   help=f"finished trials per learner (default {DEFAULT_TRIALS})")
    p.add_argument("--episodes", type=int, default=DEFAULT_EPISODES,
                   help=f"episodes per run (default {DEFAULT_EPISODES})")
    p.add_argument("--seeds", type=int, default=DEFAULT_SEEDS,
                   help=f"seeds per scenario and formulation (default {DEFAULT_SEEDS}: 0..N-1)")
    p.add_argument("--formulation", action="append", choices=("paper", "arrive"),
                   help="repeatable (default both)")
    p.add_argument("--checkpoint-every", type=int, default=None, metavar="N",
                   help="measure the greedy policy every N episodes (default 10, or "
                        "episodes / 200 above 5000 episodes)")
    p.add_argument("--groups", type=int, default=DEFAULT_RUNGS, metavar="G",
                   help="checkpoint groups a trial's runs are interleaved in, each read by the "
                        f"pruner (default {DEFAULT_RUNGS})")
    p.add_argument("--pruner", default="median", choices=PRUNERS,
                   help="median (default), halving (successive halving) or none")
    p.add_argument("--sampler-seed", type=int, default=0, help="the TPE sampler's seed")
    p.add_argument("--out", default="tune/hyperparameters.toml", metavar="FILE.toml",
                   help="the hyperparameter-set file (default tune/hyperparameters.toml)")
    p.add_argument("--name", default=None, help="the set's name in its file (default: the "
                                                "file's stem)")
    p.add_argument("--storage", default=None, metavar="URL",
                   help="an Optuna storage URL (default sqlite:/// the --out file with .db); "
                        "e.g. postgresql://user:password@host/db for workers on several "
                        "machines")
    p.add_argument("--study", default=None, metavar="NAME",
                   help="the studies' name prefix (default: the --out file's stem); each "
                        "learner's study is NAME/LEARNER")
    p.add_argument("--resume", action="store_true",
                   help="continue the studies (refused if their definition differs)")
    p.add_argument("--workers", type=int, default=1,
                   help="worker processes sharing each study (default 1)")
    p.add_argument("--heartbeat", type=int, default=HEARTBEAT_S, metavar="SECONDS",
                   help=f"seconds between a running trial's heartbeats (default {HEARTBEAT_S}); "
                        "a trial silent for three of them is taken for dead and run again")
    p.add_argument("--timeout", type=float, default=None, metavar="SECONDS",
                   help="start no trial after this many seconds, except a learner's first "
                        "(budgets may then differ; --resume continues)")
    p.add_argument("--holdout", action="append", metavar="SCENARIO",
                   help="a held-back scenario for the final comparison (repeatable)")
    p.add_argument("--holdout-seeds", type=int, default=HOLDOUT_SEEDS,
                   help=f"held-back seeds (default {HOLDOUT_SEEDS}; 0: no held-back check)")
    p.add_argument("--report", default=None, metavar="DIR",
                   help="write the figures and report.md into DIR")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(handler=cmd_tune)
