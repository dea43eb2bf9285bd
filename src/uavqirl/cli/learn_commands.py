"""The learner commands: ``uavqirl algorithms``, ``uavqirl train`` and ``uavqirl evaluate``."""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from uavqirl.cli.output import (
    check_writable,
    json_text,
    rate_text,
    text_table,
    throughput_text,
    value_text,
    wrap_lines,
    wrapped_field_lines,
)
from uavqirl.model.numbers import format_input
from uavqirl.model.scenarios.scenario import FORMULATIONS, Scenario
from uavqirl.model.teams.team import OBSERVATIONS

if TYPE_CHECKING:
    from uavqirl.agents.hyperparameter_sets import HyperparameterSet


def cmd_algorithms(args: argparse.Namespace) -> str:
    """``uavqirl algorithms``: every registered learner, its hyperparameters and their ranges.

    Built-in learners and those added with `uavqirl.agents.register_algorithm` alike, each
    hyperparameter with its default and allowed values.
    """
    from uavqirl.agents import ALGORITHMS

    if args.json:
        return json_text({"algorithms": [
            {"name": name, "summary": cls.summary,
             "hyperparameters": [h.to_json_dict() for h in cls.hyperparameters]}
            for name, cls in ALGORITHMS.items()]})
    lines = []
    for name, cls in ALGORITHMS.items():
        lines += wrap_lines(f"{name}: {cls.summary}", "", "    ")
        if not cls.hyperparameters:
            lines += ["  (no hyperparameters)", ""]
            continue
        header = ["hyperparameter", "default", "allowed"]
        rows = [[h.name, value_text(h.default), h.allowed()] for h in cls.hyperparameters]
        table = text_table(header, rows, [False, True, False])
        lines.append(table[0])
        for h, row in zip(cls.hyperparameters, table[1:], strict=True):
            lines.append(row)
            if h.doc:
                lines += wrap_lines(h.doc, "      ", "      ")
            if h.search is not None:
                lines.append(f"      tune searches {h.search_text()}")
        lines.append("")
    lines.append("set one with --param NAME=VALUE (train) or in a sweep file's grid; start")
    lines.append("from a hyperparameter set with --hyperparameters SET|FILE (docs/learners.md);")
    lines.append("search them for your scenarios with uavqirl tune (docs/tuning.md)")
    return "\n".join(lines) + "\n"


def _params(items: Sequence[str] | None) -> dict[str, str]:
    """``--param NAME=VALUE`` options as a dict.

    The values stay text: the algorithm's `uavqirl.agents.Hyperparameter` specs parse and check
    them.
    """
    out: dict[str, str] = {}
    for item in items or []:
        name, eq, value = item.partition("=")
        name, value = name.strip(), value.strip()
        if not eq or not name or not value:
            raise ValueError(f"--param {item!r}: must be NAME=VALUE, e.g. --param alpha=0.1 "
                             "(names: 'uavqirl algorithms')")
        if name in out:
            raise ValueError(f"--param {name}: given twice ({out[name]!r} and {value!r}); "
                             "give each hyperparameter once")
        out[name] = value
    return out


def _count(minimum: int) -> Callable[[str], int]:
    """An argparse type: an integer >= ``minimum``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"invalid value {format_input(text)}: must be an integer >= {minimum}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(
                f"invalid value {format_input(text)}: must be an integer >= {minimum}")
        return value

    return parse


def _seed(text: str) -> int:
    """An argparse type: a seed, an integer in [0, 2**63 - 1] (`uavqirl.model.limits.MAX_SEED`).

    Refused up front where a sweep would refuse it too: a seed is a 64-bit integer wherever
    it is stored.
    """
    from uavqirl.model.limits import seed_problem

    try:
        value = int(text)
    except ValueError:
        value = None
    problem = seed_problem(value)
    if problem:
        raise argparse.ArgumentTypeError(f"invalid value {format_input(text)}: {problem}")
    assert value is not None
    return value


def _greedyfield_lines(greedy: dict[str, Any]) -> list[tuple[str, str]]:
    esutr = greedy["esutr"]
    return [
        ("greedy return", f"{rate_text(greedy['return'])} (sum of the rewards in bit/s over the "
                          "steps, arrival bonus included)"),
        ("greedy ESUTR", "undefined (no rebound-free arrival)" if esutr is None
         else f"{rate_text(esutr)} bit/s"),
        ("greedy arrives", "yes" if greedy["reached_destination"] else "no"),
        ("greedy steps", str(len(greedy["trajectory"]) - 1)),
    ]


def _greedy_map(scenario: Scenario, greedy: dict[str, Any]) -> list[str]:
    from uavqirl.reporting.figures.textmap import render_map

    return ["", "greedy trajectory over the reward field R (bit/s)",
            *render_map(scenario, [tuple(c) for c in greedy["trajectory"]])]


def _hyperparameter_set(args: argparse.Namespace) -> HyperparameterSet | None:
    """``train --hyperparameters SET|FILE`` read (None without it); refused with --resume."""
    if args.hyperparameters is None:
        return None
    if args.resume is not None:
        raise ValueError(f"--hyperparameters {args.hyperparameters} with --resume "
                         f"{args.resume}: the policy file's hyperparameters continue; leave "
                         "--hyperparameters out")
    from uavqirl.agents.hyperparameter_sets import load_set

    return load_set(args.hyperparameters)


def cmd_train(args: argparse.Namespace) -> str:
    """``uavqirl train``: `uavqirl.agents.training.train` with the same arguments."""
    from uavqirl.agents.training import load_policy, save_policy, train

    if args.resume is None and (args.scenario is None or args.algorithm is None):
        raise ValueError("train needs SCENARIO and --algorithm ALGORITHM (or --resume FILE); "
                         "algorithms: 'uavqirl algorithms'")
    params: dict[str, Any] = _params(args.param)
    hp_set = _hyperparameter_set(args)
    if hp_set is not None:  # the set's values are the base; each --param overrides one
        params = {**hp_set.overrides(args.algorithm, args.episodes), **params}
    seed = 0 if args.seed is None else args.seed
    if args.resume is None:
        scenario = Scenario.load(args.scenario)
        if scenario.n_uavs > 1:
            from uavqirl.cli.team_train import team_train

            return team_train(args, scenario, params, seed,
                              set_name=None if hp_set is None else hp_set.name)
        if args.observation != "own":
            raise ValueError(f"--observation {args.observation}: {scenario.name} has one UAV "
                             "(its observation is its own state)")
    if args.save:
        check_writable("--save", args.save)
    if args.resume is not None and args.seed is not None:
        # The file's generator continues; a --seed can only restate the run's own seed.
        saved = load_policy(args.resume).seed
        if saved != args.seed:
            raise ValueError(f"--seed {args.seed}: {args.resume} continues the run of seed "
                             f"{saved}; leave --seed out with --resume")
    result = train(args.scenario, args.algorithm, args.episodes, seed=seed,
                   params=params or None, formulation=args.formulation, resume=args.resume)
    if args.save:
        try:
            save_policy(result.agent, args.save)
        except OSError as err:
            raise ValueError(f"--save {args.save}: cannot write ({err.strerror or err})"
                             ) from None
    if args.json:
        data = result.to_json_dict()
        if hp_set is not None:
            data["hyperparameter_set"] = hp_set.name
        return json_text(data)
    scenario = result.agent.model.scenario
    last = result.checkpoints[-1] if result.checkpoints else None
    arrivals = int(np.sum(result.episode_reached))
    lines = wrapped_field_lines([
        ("scenario", f"{scenario.name} ({scenario.source})"),
        ("algorithm", result.algorithm),
        ("formulation", result.formulation),
        ("seed", str(result.seed)),
        ("episodes", f"{result.episodes} this call, {result.episodes_done} in all"
                     + (f" (resumed from {args.resume})" if args.resume else "")),
        *([] if hp_set is None else [("hyperparameter set",
                                      f"{hp_set.name} ({hp_set.origin()})")]),
        ("hyperparameters", ", ".join(f"{k}={value_text(v)}"
                                      for k, v in result.hyperparameters.items())),
        ("agent-steps", f"{result.steps_total} in {result.wall_s:.3f} s of learning "
                        f"({throughput_text(result.steps_total, result.wall_s)}; compiling "
                        f"took {result.compile_s:.2f} "
                        "s apart)"),
        ("arrivals", f"{arrivals} of {result.episodes} episodes"),
        ("quality", "-" if last is None else f"{last['quality']:.4f} ("
         + ("greedy return / exact optimum return)" if result.formulation == "paper"
            else "greedy ESUTR / ESUTR optimum)")),
        *_greedyfield_lines(result.greedy),
    ])
    lines += _greedy_map(scenario, result.greedy)
    if args.save:
        lines.append(f"policy saved to {args.save}")
    return "\n".join(lines) + "\n"


def cmd_evaluate(args: argparse.Namespace) -> str:
    """``uavqirl evaluate``: `uavqirl.agents.training.evaluate` of a saved policy."""
    from uavqirl.agents.training import evaluate, load_policy

    agent = load_policy(args.policy)
    scenario = agent.model.scenario if args.scenario is None else Scenario.load(args.scenario)
    result = evaluate(agent, scenario=scenario, episodes=args.episodes, seed=args.seed)
    if args.json:
        return json_text(result.to_json_dict())
    st = result.stochastic
    if st["episodes"]:
        esutr = ("undefined (no rebound-free arrival)" if st["esutr_mean"] is None
                 else f"{rate_text(st['esutr_mean'])} bit/s (over the rebound-free arrivals)")
        behaviour = [
            ("stochastic", f"{st['episodes']} episodes of the final behaviour policy (seed "
                           f"{args.seed}), no learning"),
            ("stochastic return", f"{rate_text(st['return_mean'])} mean, "
                                  f"{rate_text(st['return_std'])} std"),
            ("stochastic arrives", f"{100 * st['arrived_share']:.1f} % of the episodes"),
            ("stochastic ESUTR", esutr),
        ]
    else:
        behaviour = [("stochastic", "not run (--episodes 0)")]
    lines = wrapped_field_lines([
        ("policy", f"{args.policy} ({agent.name}, {agent.model.formulation}, "
                   f"{agent.episodes_done} episodes learned)"),
        ("scenario", f"{scenario.name} ({scenario.source})"),
        *behaviour,
        *_greedyfield_lines(result.greedy),
    ])
    lines += _greedy_map(scenario, result.greedy)
    return "\n".join(lines) + "\n"


def add_algorithms(sub: Any) -> None:
    """Add ``uavqirl algorithms`` to the subparsers."""
    p = sub.add_parser("algorithms", help="list the learners and their hyperparameters",
                       description="List every registered learner with its hyperparameters "
                                   "(the names --param and sweep grids use), defaults and "
                                   "allowed ranges.")
    p.add_argument("--json", action="store_true", help="print them as a JSON object")
    p.set_defaults(handler=cmd_algorithms)


def add_train(sub: Any) -> None:
    """Add ``uavqirl train`` to the subparsers."""
    p = sub.add_parser(
        "train", help="train a learner and measure it against the exact optimum",
        description="Train a learner in its compiled kernel, then report its greedy rollout "
                    "and quality. Same seed, bitwise the same result. A scenario of several "
                    "UAVs trains a team: every UAV its own table of the learner (qirl, "
                    "qlearning-egreedy, qlearning-boltzmann), measured against the exact team "
                    "optimum.")
    p.add_argument("scenario", nargs="?", metavar="SCENARIO",
                   help="a preset name or a TOML scenario file (optional with --resume)")
    p.add_argument("--algorithm", metavar="ALGORITHM",
                   help="a registered learner: 'uavqirl algorithms' lists them (with --resume: "
                        "optional, must be the file's)")
    p.add_argument("--episodes", type=_count(0), required=True,
                   help="episodes to learn in this call (with --resume: more episodes)")
    p.add_argument("--seed", type=_seed, default=None,
                   help="the run's seed (default 0; with --resume the file's generator "
                        "continues, and --seed may only repeat the file's seed)")
    p.add_argument("--hyperparameters", metavar="SET|FILE", default=None,
                   help="start from a hyperparameter set: tuned (the defaults, annealing over "
                        "the run), paper, a shipped set or a set file (.toml or a path); "
                        "docs/learners.md, 'Hyperparameter sets'")
    p.add_argument("--param", action="append", metavar="NAME=VALUE",
                   help="a hyperparameter, once each (repeatable; overrides the set's value; "
                        "the rest take their defaults; see 'uavqirl algorithms')")
    p.add_argument("--formulation", choices=FORMULATIONS, default=None,
                   help="MDP formulation (default: the scenario's [mdp], else 'paper')")
    p.add_argument("--observation", choices=OBSERVATIONS, default="own",
                   help="a team's observation per UAV: 'own' (its own state, default) or "
                        "'others' (and the other UAV's cell; two UAVs); one UAV: own")
    p.add_argument("--save", metavar="FILE",
                   help="save the policy (.npz) to FILE, atomically (checked before training)")
    p.add_argument("--resume", metavar="FILE",
                   help="continue the training saved in FILE (its generator, schedules and "
                        "tables)")
    p.add_argument("--json", action="store_true",
                   help="print a JSON object: episode_returns, episode_lengths, "
                        "episode_reached, steps_total, wall_s, hyperparameters, greedy, ...")
    p.set_defaults(handler=cmd_train)


def add_evaluate(sub: Any) -> None:
    """Add ``uavqirl evaluate`` to the subparsers."""
    p = sub.add_parser("evaluate", help="evaluate a saved policy",
                       description="Evaluate a saved policy: its greedy rollout and its final "
                                   "behaviour policy over several episodes (no learning).")
    p.add_argument("policy", metavar="POLICY_FILE", help="a file written by 'train --save'")
    p.add_argument("--scenario", default=None,
                   help="evaluate on another scenario of the same grid (default: its own)")
    p.add_argument("--episodes", type=_count(0), default=100,
                   help="episodes of the behaviour policy (default 100)")
    p.add_argument("--seed", type=_seed, default=0,
                   help="seed of those episodes (default 0)")
    p.add_argument("--json", action="store_true",
                   help="print a JSON object: greedy {return, esutr, reached_destination, "
                        "trajectory}, stochastic {episodes, return_mean, return_std, "
                        "arrived_share, esutr_mean}")
    p.set_defaults(handler=cmd_evaluate)
