"""The ``uavqirl`` command line.

Commands::

    uavqirl scenario show SCENARIO [--json]
    uavqirl scenario validate SCENARIO...
    uavqirl scenario export PRESET
    uavqirl plan SCENARIO --objective {return,esutr} [--formulation {paper,arrive}] [--json]
    uavqirl algorithms [--json]
    uavqirl train [SCENARIO] --algorithm A --episodes N [--seed S] [--param NAME=VALUE ...]
                  [--formulation F] [--save FILE] [--resume FILE] [--json]
    uavqirl evaluate POLICY_FILE [--scenario S] [--episodes N] [--seed S] [--json]
    uavqirl reproduce [--out DIR] [--seeds N] [--episodes N] [--quick] [--force | --resume]
    uavqirl sweep [SWEEP.toml | --study NAME] --out DIR [--backend B] [--resume]
    uavqirl results DIR [--json [--series]]

A SCENARIO is a preset name (``paper-env1``, ...) or a path to a TOML scenario file. An
ALGORITHM is any name in `uavqirl.agents.ALGORITHMS` (built in, or added with
`uavqirl.agents.register_algorithm`): the commands look it up in the registry, never in a fixed
list, so a user's learner works wherever a built-in one does.

Conventions every command follows (so that scripts can rely on them):

- A command's handler does all its work and returns the text for stdout; nothing is printed
  before the work has succeeded, so on an error stdout stays empty.
- Bad input (a scenario file, key or value, an option): exit status 2 and one line on stderr,
  ``uavqirl: error: <file>: <key> = <value>: <what is allowed>``; no traceback.
  Usage errors found by argparse use the same one-line form. Output files (``train --save``)
  are checked before any work and written atomically.
- A failure that is not the input's (a sweep whose runs did not all finish, a file the system
  refuses to read or write): exit status 1 and one line on stderr, no traceback.
- Readable output (summaries, tables, maps) fits in `TEXT_WIDTH` (100) columns.
- Warnings (e.g. `uavqirl.ScenarioWarning`) are printed as ``warning: <message>``, one line each,
  on stderr, after a successful command; they never change the exit status.
- Ctrl-C: exit status 130 and one line on stderr.

Adding a command: write ``cmd_NAME(args) -> str`` and ``_add_NAME(subparsers)`` (which builds
its parser and sets ``handler=cmd_NAME``), and append ``_add_NAME`` to `COMMANDS`.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import textwrap
import warnings
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, NoReturn

import numpy as np
from numpy.typing import NDArray

from uavqirl import __version__
from uavqirl.model.planning import OBJECTIVES
from uavqirl.model.scenario import FORMULATIONS, Scenario, preset_names, preset_text

if TYPE_CHECKING:
    from uavqirl.model.planning import Plan

PROG = "uavqirl"
EXIT_OK, EXIT_FAILURE, EXIT_USAGE, EXIT_INTERRUPTED, EXIT_BROKEN_PIPE = 0, 1, 2, 130, 141
TEXT_WIDTH = 100
"""Readable output (summaries, tables, maps) stays within this many columns."""

Handler = Callable[[argparse.Namespace], str]


# ---------------------------------------------------------------------------------------------
# Output helpers
# ---------------------------------------------------------------------------------------------
def _one_line(text: str) -> str:
    """Collapse a message onto one line (stderr messages are always one line)."""
    return " ".join(str(text).split())


def _g(value: float) -> str:
    """A number, short: 200, 0.5, 2e+09."""
    return f"{value:g}"


def _pair(p: Sequence[float]) -> str:
    return f"({_g(p[0])}, {_g(p[1])})"


def _cell(c: Sequence[int]) -> str:
    return f"[{int(c[0])}, {int(c[1])}]"


def _rate(v: float) -> str:
    return f"{v:.4g}"


def json_text(obj: dict[str, Any]) -> str:
    """A JSON object with one top-level key per line and compact values (no NaN, no Infinity)."""
    items = [f"  {json.dumps(k)}: {json.dumps(v, allow_nan=False)}" for k, v in obj.items()]
    return "{\n" + ",\n".join(items) + "\n}\n"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]], right: Sequence[bool]
           ) -> list[str]:
    """Rows of text cells, each column padded to its widest entry (right- or left-aligned)."""
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]

    def fmt(row: Sequence[str]) -> str:
        cells = [c.rjust(w) if r else c.ljust(w)
                 for c, w, r in zip(row, widths, right, strict=True)]
        return ("  " + "  ".join(cells)).rstrip()

    return [fmt(header), *(fmt(r) for r in rows)]


def _fields(pairs: Sequence[tuple[str, str]]) -> list[str]:
    width = max(len(k) for k, _ in pairs)
    return [f"{k.ljust(width)}  {v}" for k, v in pairs]


# ---------------------------------------------------------------------------------------------
# scenario show / validate / export
# ---------------------------------------------------------------------------------------------
def scenario_json_dict(scenario: Scenario) -> dict[str, Any]:
    """The object of ``uavqirl scenario show --json`` (DESIGN.md, "Interfaces")."""
    return {
        "name": scenario.name,
        "cells": list(scenario.cells),
        "start_cell": list(scenario.start_cell),
        "destination_cell": list(scenario.destination_cell),
        "max_steps": scenario.max_steps,
        "users": [
            {"position_m": list(u.position_m), "power_w": u.power_w, "noise_w": u.noise_w,
             "bandwidth_hz": u.bandwidth_hz}
            for u in scenario.users
        ],
        "reward_field": scenario.reward_field().tolist(),
    }


def _users_table(scenario: Scenario) -> list[str]:
    x, y = scenario.x_m, scenario.y_m
    rows = []
    for k, u in enumerate(scenario.users):
        px, py = u.position_m
        inside = x[0] <= px <= x[1] and y[0] <= py <= y[1]
        rows.append([str(k), _pair(u.position_m),
                     _cell(scenario.cell_of(u.position_m)) if inside else "outside",
                     _g(u.power_w), _g(u.noise_w), _g(u.bandwidth_hz)])
    header = ["user", "position (m)", "cell", "power (W)", "noise (W)", "bandwidth (Hz)"]
    return _table(header, rows, [True, False, False, True, True, True])


def scenario_summary_lines(scenario: Scenario) -> list[str]:
    """The readable description of a scenario (without the map)."""
    from uavqirl.reporting.textmap import render_map

    s = scenario
    w, h = s.cell_size_m
    max_rate = float(np.max(s.reward_field()))
    lines = _fields([
        ("scenario", s.name),
        ("source", s.source),
        ("area", f"x {_g(s.x_m[0])} .. {_g(s.x_m[1])} m, y {_g(s.y_m[0])} .. {_g(s.y_m[1])} m"),
        ("grid", f"{s.cells[0]} x {s.cells[1]} cells (N1 along x, N2 along y), "
                 f"cell {_g(w)} x {_g(h)} m"),
        ("uav", f"altitude {_g(s.altitude_m)} m, speed {_g(s.speed_mps)} m/s, "
                f"slot {_g(s.slot_s)} s, max flight {_g(s.max_flight_s)} s"),
        ("max_steps", f"{s.max_steps} (floor(E/T))"),
        ("start", f"{_pair(s.start_m)} m, cell {_cell(s.start_cell)}"),
        ("destination", f"{_pair(s.destination_m)} m, cell {_cell(s.destination_cell)}"),
        ("channel", f"{s.channel_model}, carrier {_g(s.carrier_hz)} Hz, "
                    f"bandwidth {_g(s.bandwidth_hz)} Hz"),
        ("rewards", f"boundary {_g(s.boundary)} bit/s, destination factor "
                    f"{_g(s.destination_factor)} (bonus {_rate(s.destination_factor * max_rate)}"
                    " bit/s)"),
        ("formulation", s.formulation),
    ])
    lines += ["", f"users ({len(s.users)})", *_users_table(s)]
    lines += ["", "reward field R (sum rate, bit/s) over the grid", *render_map(s)]
    return lines


def cmd_scenario_show(args: argparse.Namespace) -> str:
    """``uavqirl scenario show``."""
    scenario = Scenario.load(args.scenario)
    if args.json:
        return json_text(scenario_json_dict(scenario))
    return "\n".join(scenario_summary_lines(scenario)) + "\n"


def cmd_scenario_validate(args: argparse.Namespace) -> str:
    """``uavqirl scenario validate``: stops at the first invalid file (which raises)."""
    lines = []
    for source in args.scenarios:
        scenario = Scenario.load(source)
        lines.append(f"OK: {source} ({scenario.name})")
    return "\n".join(lines) + "\n"


def cmd_scenario_export(args: argparse.Namespace) -> str:
    """``uavqirl scenario export``: the preset's TOML file, byte for byte."""
    return preset_text(args.preset)


# ---------------------------------------------------------------------------------------------
# plan
# ---------------------------------------------------------------------------------------------
def collected_data(scenario: Scenario, trajectory: Sequence[Sequence[int]]
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Each user's mean rate (bit/s) over the steps of a trajectory and its data (bit).

    The rate of step f is the rate over the cell the UAV is in after the step (the start cell,
    entry 0, is excluded; a rebound counts the cell it stays in); data = rate x slot_s summed
    over the steps.
    """
    rates = scenario.user_rate_field()
    visited = np.asarray([(int(c[0]), int(c[1])) for c in trajectory[1:]], dtype=np.int64)
    k = rates.shape[2]
    if visited.size == 0:
        return np.zeros(k), np.zeros(k)
    per_step = rates[visited[:, 0], visited[:, 1], :]  # (steps, K)
    return per_step.mean(axis=0), per_step.sum(axis=0) * scenario.slot_s


def _data_table(scenario: Scenario, trajectory: Sequence[Sequence[int]]) -> list[str]:
    mean, data = collected_data(scenario, trajectory)
    total = float(data.sum())
    rows = []
    for k, u in enumerate(scenario.users):
        share = f"{100 * data[k] / total:.1f} %" if total > 0 else "-"
        rows.append([str(k), _pair(u.position_m), _rate(mean[k]), _rate(data[k]), share])
    rows.append(["total", "", _rate(float(mean.sum())), _rate(total),
                 "100.0 %" if total > 0 else "-"])
    header = ["user", "position (m)", "mean rate (bit/s)", "data (bit)", "share"]
    return _table(header, rows, [True, False, True, True, True])


def plan_summary_lines(scenario: Scenario, result: Plan) -> list[str]:
    """The readable report of a `uavqirl.model.planning.Plan` (the header, data table and map)."""
    from uavqirl.model.mdp import build_model, evaluate_trajectory
    from uavqirl.reporting.textmap import render_map

    ev = evaluate_trajectory(build_model(scenario, result.formulation), result.trajectory)
    if result.objective == "esutr":
        objective = "esutr (problem (3): mean sum rate of an arriving, rebound-free flight)"
        formulation = f"{result.formulation} (not used by the esutr objective)"
        value = f"{_rate(result.value)} bit/s"
    else:
        objective = "return (the MDP's rewards summed over the steps)"
        formulation = result.formulation
        value = f"{_rate(result.value)} bit/s summed over the steps (arrival bonus included)"
    if ev.esutr is None:
        esutr = "undefined (the plan " + ("rebounds" if ev.rebounds else "does not arrive") + ")"
    else:
        esutr = f"{_rate(ev.esutr)} bit/s"
    lines = _fields([
        ("scenario", f"{scenario.name} ({scenario.source})"),
        ("objective", objective),
        ("formulation", formulation),
        ("value", value),
        ("steps", f"{result.steps} of at most {scenario.max_steps} "
                  f"({_g(result.steps * scenario.slot_s)} s of flight)"),
        ("arrived", "yes" if result.reached_destination else "no"),
        ("rebounds", str(ev.rebounds)),
        ("ESUTR", esutr),
    ])
    lines += ["", f"data collected along the plan ({result.steps} steps of "
                  f"{_g(scenario.slot_s)} s, start cell excluded)",
              *_data_table(scenario, result.trajectory)]
    lines += ["", "planned trajectory over the reward field R (bit/s)",
              *render_map(scenario, result.trajectory)]
    return lines


def cmd_plan(args: argparse.Namespace) -> str:
    """``uavqirl plan``."""
    from uavqirl.model.planning import plan

    scenario = Scenario.load(args.scenario)
    result = plan(scenario, args.objective, args.formulation)
    if args.json:
        return json_text(result.to_json_dict())
    return "\n".join(plan_summary_lines(scenario, result)) + "\n"


# ---------------------------------------------------------------------------------------------
# The parser
# ---------------------------------------------------------------------------------------------
class _Parser(argparse.ArgumentParser):
    """argparse with one-line usage errors (exit status 2, like every bad input)."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{PROG}: error: {_one_line(message)} "
                              f"(see '{self.prog} --help')\n")


def _scenario_arg(parser: argparse.ArgumentParser, nargs: str | None = None) -> None:
    parser.add_argument(
        "scenarios" if nargs else "scenario", nargs=nargs, metavar="SCENARIO",
        help="a preset name (" + ", ".join(preset_names()) + ") or a path to a TOML scenario "
             "file (docs/scenario.md)")


def _add_scenario(sub: Any) -> None:
    p = sub.add_parser("scenario", help="show, validate or export scenarios",
                       description="Inspect scenario files and presets.")
    cmds = p.add_subparsers(dest="scenario_command", metavar="COMMAND", required=True)

    show = cmds.add_parser(
        "show", help="describe a scenario and map its reward field",
        description="Describe a scenario: geometry, UAV, channel, users, and an ASCII map of "
                    "the reward field (sum rate per cell, bit/s; north up).")
    _scenario_arg(show)
    show.add_argument("--json", action="store_true",
                      help="print a JSON object: name, cells, start_cell, destination_cell, "
                           "max_steps, users, reward_field (bit/s, [ix][iy])")
    show.set_defaults(handler=cmd_scenario_show)

    validate = cmds.add_parser(
        "validate", help="check scenario files",
        description="Check scenario files; print 'OK: FILE (NAME)' for each valid one. Stops at "
                    "the first invalid file with one error line and exit status 2 (nothing on "
                    "stdout then). Warnings go to stderr and keep exit status 0.")
    _scenario_arg(validate, nargs="+")
    validate.set_defaults(handler=cmd_scenario_validate)

    export = cmds.add_parser(
        "export", help="print a preset's TOML file",
        description="Print a preset's TOML file to stdout, e.g. "
                    "'uavqirl scenario export paper-env1 > my.toml', to edit it.")
    export.add_argument("preset", metavar="PRESET", choices=preset_names(),
                        help="one of: " + ", ".join(preset_names()))
    export.set_defaults(handler=cmd_scenario_export)


def _add_plan(sub: Any) -> None:
    p = sub.add_parser(
        "plan", help="exact optimal trajectory (ground truth)",
        description="Compute the exact optimum of an objective by dynamic programming and one "
                    "trajectory that attains it. 'return': the MDP's total reward under a "
                    "formulation; 'esutr': problem (3) of the paper, the mean sum rate of a "
                    "rebound-free flight that reaches the destination (whatever the "
                    "formulation).")
    _scenario_arg(p)
    p.add_argument("--objective", required=True, choices=OBJECTIVES,
                   help="what to maximise")
    p.add_argument("--formulation", choices=FORMULATIONS, default=None,
                   help="MDP formulation of the 'return' objective (default: the scenario's "
                        "[mdp] formulation, else 'paper')")
    p.add_argument("--json", action="store_true",
                   help="print a JSON object: objective, formulation, value, steps, "
                        "reached_destination, trajectory (list of [ix, iy], start included)")
    p.set_defaults(handler=cmd_plan)


# ---------------------------------------------------------------------------------------------
# Learners: algorithms, train, evaluate
# ---------------------------------------------------------------------------------------------
def cmd_algorithms(args: argparse.Namespace) -> str:
    """``uavqirl algorithms``: every registered learner (built-in or added with
    `uavqirl.agents.register_algorithm`), its hyperparameters, defaults and allowed values."""
    from uavqirl.agents import ALGORITHMS

    if args.json:
        return json_text({"algorithms": [
            {"name": name, "summary": cls.summary,
             "hyperparameters": [h.to_json_dict() for h in cls.hyperparameters]}
            for name, cls in ALGORITHMS.items()]})
    lines = []
    for name, cls in ALGORITHMS.items():
        lines += _wrap(f"{name}: {cls.summary}", "", "    ")
        if not cls.hyperparameters:
            lines += ["  (no hyperparameters)", ""]
            continue
        header = ["hyperparameter", "default", "allowed"]
        rows = [[h.name, _value(h.default), h.allowed()] for h in cls.hyperparameters]
        table = _table(header, rows, [False, True, False])
        lines.append(table[0])
        for h, row in zip(cls.hyperparameters, table[1:], strict=True):
            lines.append(row)
            if h.doc:
                lines += _wrap(h.doc, "      ", "      ")
        lines.append("")
    lines.append("set one with --param NAME=VALUE (train) or in a sweep file's grid")
    return "\n".join(lines) + "\n"


def _wrap(text: str, first: str, rest: str, width: int = TEXT_WIDTH) -> list[str]:
    """``text`` wrapped to ``width`` columns, the first line prefixed ``first``, the others
    ``rest`` (words longer than a line, e.g. a path, are kept whole)."""
    return textwrap.wrap(text, width, initial_indent=first, subsequent_indent=rest,
                         break_long_words=False, break_on_hyphens=False) or [first.rstrip()]


def _wrapped_fields(pairs: Sequence[tuple[str, str]]) -> list[str]:
    """`_fields` with long values wrapped under the value column."""
    width = max(len(k) for k, _ in pairs)
    lines = []
    for k, v in pairs:
        lines += _wrap(v, f"{k.ljust(width)}  ", " " * (width + 2))
    return lines


def _value(v: Any) -> str:
    return f'"{v}"' if isinstance(v, str) else _g(v) if isinstance(v, float) else str(v)


def _params(items: Sequence[str] | None) -> dict[str, str]:
    """``--param NAME=VALUE`` options as a dict (the values stay text: the algorithm's
    `uavqirl.agents.Hyperparameter` specs parse and check them)."""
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
                f"invalid value {text!r}: must be an integer >= {minimum}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(
                f"invalid value {text!r}: must be an integer >= {minimum}")
        return value

    return parse


def _check_writable(option: str, path: str) -> None:
    """Refuse, before any work, an output path that cannot be written: a directory, a missing
    or unwritable folder (probed by creating and removing a temporary file there)."""
    target = os.path.abspath(path)
    if os.path.isdir(target):
        raise ValueError(f"{option} {path}: is a directory; give a file path")
    folder = os.path.dirname(target)
    if not os.path.isdir(folder):
        why = "is not a folder" if os.path.exists(folder) else "does not exist"
        raise ValueError(f"{option} {path}: {folder} {why}")
    try:
        fd, probe = tempfile.mkstemp(prefix=".uavqirl-probe.", dir=folder)
    except OSError as err:
        raise ValueError(f"{option} {path}: cannot write to the folder {folder} "
                         f"({err.strerror or err})") from None
    os.close(fd)
    os.unlink(probe)


def _greedy_fields(greedy: dict[str, Any]) -> list[tuple[str, str]]:
    esutr = greedy["esutr"]
    return [
        ("greedy return", f"{_rate(greedy['return'])} (sum of the rewards in bit/s over the "
                          "steps, arrival bonus included)"),
        ("greedy ESUTR", "undefined (no rebound-free arrival)" if esutr is None
         else f"{_rate(esutr)} bit/s"),
        ("greedy arrives", "yes" if greedy["reached_destination"] else "no"),
        ("greedy steps", str(len(greedy["trajectory"]) - 1)),
    ]


def _greedy_map(scenario: Scenario, greedy: dict[str, Any]) -> list[str]:
    from uavqirl.reporting.textmap import render_map

    return ["", "greedy trajectory over the reward field R (bit/s)",
            *render_map(scenario, [tuple(c) for c in greedy["trajectory"]])]


def cmd_train(args: argparse.Namespace) -> str:
    """``uavqirl train``: `uavqirl.agents.training.train` with the same arguments."""
    from uavqirl.agents.training import load_policy, save_policy, train

    if args.resume is None and (args.scenario is None or args.algorithm is None):
        raise ValueError("train needs SCENARIO and --algorithm ALGORITHM (or --resume FILE); "
                         "algorithms: 'uavqirl algorithms'")
    params = _params(args.param)
    if args.save:
        _check_writable("--save", args.save)
    seed = 0 if args.seed is None else args.seed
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
        return json_text(result.to_json_dict())
    scenario = result.agent.model.scenario
    last = result.checkpoints[-1] if result.checkpoints else None
    steps_per_s = result.steps_total / result.wall_s if result.wall_s > 0 else 0.0
    arrivals = int(np.sum(result.episode_reached))
    lines = _wrapped_fields([
        ("scenario", f"{scenario.name} ({scenario.source})"),
        ("algorithm", result.algorithm),
        ("formulation", result.formulation),
        ("seed", str(result.seed)),
        ("episodes", f"{result.episodes} this call, {result.episodes_done} in all"
                     + (f" (resumed from {args.resume})" if args.resume else "")),
        ("hyperparameters", ", ".join(f"{k}={_value(v)}"
                                      for k, v in result.hyperparameters.items())),
        ("agent-steps", f"{result.steps_total} in {result.wall_s:.3f} s of learning "
                        f"({steps_per_s / 1e6:.1f} M/s; compiling took {result.compile_s:.2f} "
                        "s apart)"),
        ("arrivals", f"{arrivals} of {result.episodes} episodes"),
        ("quality", "-" if last is None else f"{last['quality']:.4f} ("
         + ("greedy return / exact optimum return)" if result.formulation == "paper"
            else "greedy ESUTR / ESUTR optimum)")),
        *_greedy_fields(result.greedy),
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
                 else f"{_rate(st['esutr_mean'])} bit/s (over the rebound-free arrivals)")
        behaviour = [
            ("stochastic", f"{st['episodes']} episodes of the final behaviour policy (seed "
                           f"{args.seed}), no learning"),
            ("stochastic return", f"{_rate(st['return_mean'])} mean, "
                                  f"{_rate(st['return_std'])} std"),
            ("stochastic arrives", f"{100 * st['arrived_share']:.1f} % of the episodes"),
            ("stochastic ESUTR", esutr),
        ]
    else:
        behaviour = [("stochastic", "not run (--episodes 0)")]
    lines = _wrapped_fields([
        ("policy", f"{args.policy} ({agent.name}, {agent.model.formulation}, "
                   f"{agent.episodes_done} episodes learned)"),
        ("scenario", f"{scenario.name} ({scenario.source})"),
        *behaviour,
        *_greedy_fields(result.greedy),
    ])
    lines += _greedy_map(scenario, result.greedy)
    return "\n".join(lines) + "\n"


def _add_algorithms(sub: Any) -> None:
    p = sub.add_parser("algorithms", help="list the learners and their hyperparameters",
                       description="List every registered learner with its hyperparameters "
                                   "(the names --param and sweep grids use), defaults and "
                                   "allowed ranges.")
    p.add_argument("--json", action="store_true", help="print them as a JSON object")
    p.set_defaults(handler=cmd_algorithms)


def _add_train(sub: Any) -> None:
    p = sub.add_parser(
        "train", help="train a learner and measure it against the exact optimum",
        description="Train a learner in its compiled kernel, then report its greedy rollout "
                    "and quality. Same seed, bitwise the same result.")
    p.add_argument("scenario", nargs="?", metavar="SCENARIO",
                   help="a preset name or a TOML scenario file (optional with --resume)")
    p.add_argument("--algorithm", metavar="ALGORITHM",
                   help="a registered learner: 'uavqirl algorithms' lists them (with --resume: "
                        "optional, must be the file's)")
    p.add_argument("--episodes", type=_count(0), required=True,
                   help="episodes to learn in this call (with --resume: more episodes)")
    p.add_argument("--seed", type=_count(0), default=None,
                   help="the run's seed (default 0; with --resume the file's generator "
                        "continues, and --seed may only repeat the file's seed)")
    p.add_argument("--param", action="append", metavar="NAME=VALUE",
                   help="a hyperparameter, once each (repeatable; the rest take their "
                        "defaults; see 'uavqirl algorithms')")
    p.add_argument("--formulation", choices=FORMULATIONS, default=None,
                   help="MDP formulation (default: the scenario's [mdp], else 'paper')")
    p.add_argument("--save", metavar="FILE",
                   help="save the policy (.npz) to FILE, atomically (checked before training)")
    p.add_argument("--resume", metavar="FILE",
                   help="continue the training saved in FILE (its generator, schedules and "
                        "tables)")
    p.add_argument("--json", action="store_true",
                   help="print a JSON object: episode_returns, episode_lengths, "
                        "episode_reached, steps_total, wall_s, hyperparameters, greedy, ...")
    p.set_defaults(handler=cmd_train)


def _add_evaluate(sub: Any) -> None:
    p = sub.add_parser("evaluate", help="evaluate a saved policy",
                       description="Evaluate a saved policy: its greedy rollout and its final "
                                   "behaviour policy over several episodes (no learning).")
    p.add_argument("policy", metavar="POLICY_FILE", help="a file written by 'train --save'")
    p.add_argument("--scenario", default=None,
                   help="evaluate on another scenario of the same grid (default: its own)")
    p.add_argument("--episodes", type=_count(0), default=100,
                   help="episodes of the behaviour policy (default 100)")
    p.add_argument("--seed", type=_count(0), default=0,
                   help="seed of those episodes (default 0)")
    p.add_argument("--json", action="store_true",
                   help="print a JSON object: greedy {return, esutr, reached_destination, "
                        "trajectory}, stochastic {episodes, return_mean, return_std, "
                        "arrived_share, esutr_mean}")
    p.set_defaults(handler=cmd_evaluate)


# ---------------------------------------------------------------------------------------------
# Experiments: reproduce, sweep, results
# ---------------------------------------------------------------------------------------------
def _announce(args: argparse.Namespace, text: str) -> None:
    """A line on stderr saying what a long command is about to do, for a person watching: only
    where stderr is a terminal and progress is on, so that a script that reads stderr sees the
    one error line alone when the input turns out bad (the results folder, say)."""
    if not args.no_progress and sys.stderr.isatty():
        print(text, file=sys.stderr)


def cmd_reproduce(args: argparse.Namespace) -> str:
    """``uavqirl reproduce``."""
    from uavqirl.studies.reproduce import ReproduceConfig, reproduce

    config = ReproduceConfig.make(args.seeds, args.episodes, args.quick)
    if args.force and args.resume:
        raise ValueError("--force and --resume: give one of them")
    _announce(args, f"{PROG} reproduce: {len(config.algorithms)} algorithms x "
                    f"{len(config.scenarios)} scenarios x {len(config.formulations)} formulations "
                    f"x {config.seeds} seeds, {config.episodes} episodes each, into {args.out}")
    summary = reproduce(args.out, config, force=args.force, resume=args.resume,
                        workers=args.workers, progress=not args.no_progress)
    return _reproduce_summary(summary)


def _reproduce_summary(summary: dict[str, Any]) -> str:
    import pandas as pd

    out = summary["directory"]
    runs = pd.read_parquet(os.path.join(out, "runs.parquet"))
    rows = []
    for (scen, form, alg), g in runs.groupby(["scenario", "formulation", "algorithm"],
                                             sort=True):
        e2t = g["episodes_to_threshold"].dropna()
        rows.append([scen, form, alg, f"{g['quality'].median():.3f}",
                     f"{g['reached'].mean() * 100:.0f} %",
                     "never" if e2t.empty else f"{int(e2t.median())} ({len(e2t)}/{len(g)})",
                     f"{g['wall_s'].mean():.2f}"])
    lines = _table(["scenario", "formulation", "algorithm", "quality (median)", "arrive",
                    "episodes to q>=0.9", "learn s/run"], rows,
                   [False, False, False, True, True, True, True])
    lines += ["", f"{summary['runs']} runs ({summary['ran']} run now, {summary['skipped']} "
                  f"already done) in {summary['total_wall_s']:.1f} s",
              f"report: {summary['report_md']}", f"        {summary['report_html']}"]
    return "\n".join(lines) + "\n"


def cmd_sweep(args: argparse.Namespace) -> str:
    """``uavqirl sweep``."""
    from uavqirl.experiments.sweep import load_sweep, run_specs, sweep_spec_info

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
    from uavqirl.experiments.sweep import results

    if args.series and not args.json:
        raise ValueError("--series: only with --json (the curves do not fit a table)")
    rows = results(args.directory, series=args.series)
    if args.json:
        return json.dumps(rows, indent=None if args.series else 1, allow_nan=False) + "\n"
    table = []
    for r in rows:
        hp = ",".join(f"{k}={_value(v)}" for k, v in sorted(r["hyperparameters"].items()))
        e2t = r["episodes_to_threshold"]
        table.append([r["scenario"], r["formulation"], r["algorithm"], str(r["seed"]),
                      f"{r['quality']:.3f}", "-" if e2t is None else str(e2t),
                      "yes" if r["reached_destination"] else "no", hp[:40]])
    lines = _table(["scenario", "formulation", "algorithm", "seed", "quality", "ep.to q",
                    "arrives", "hyperparameters"], table,
                   [False, False, False, True, True, True, False, False])
    lines.append(f"{len(rows)} finished runs")
    return "\n".join(lines) + "\n"


def _workers_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=int, default=None,
                   help="worker processes (default: all cores)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _add_reproduce(sub: Any) -> None:
    from uavqirl.studies.reproduce import DEFAULT_EPISODES, DEFAULT_OUT, DEFAULT_SEEDS

    p = sub.add_parser(
        "reproduce", help="reproduce the paper's Fig. 3 (runs, figures, report)",
        description="Run QiRL, QiRL-Grover and both Q-learning baselines on paper-env1 and "
                    "paper-env2 under the 'paper' and 'arrive' formulations over many seeds, in "
                    "parallel; write the data (Parquet), the figures and report.md/.html.")
    p.add_argument("--out", default=DEFAULT_OUT, help=f"results folder (default {DEFAULT_OUT})")
    p.add_argument("--seeds", type=int, default=None,
                   help=f"seeds per setting (default {DEFAULT_SEEDS}; --quick: fewer)")
    p.add_argument("--episodes", type=int, default=None,
                   help=f"episodes per run (default {DEFAULT_EPISODES}; --quick: fewer)")
    p.add_argument("--quick", action="store_true", help="fewer seeds and episodes")
    p.add_argument("--force", action="store_true", help="replace an existing results folder")
    p.add_argument("--resume", action="store_true",
                   help="finish an interrupted run (or rebuild a finished one's report)")
    _workers_arg(p)
    p.set_defaults(handler=cmd_reproduce)


def _add_sweep(sub: Any) -> None:
    from uavqirl.experiments.backends import BACKENDS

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


def _add_results(sub: Any) -> None:
    p = sub.add_parser("results", help="list the finished runs of a results folder",
                       description="Every finished run of a sweep or reproduction folder.")
    p.add_argument("directory", metavar="DIR")
    p.add_argument("--json", action="store_true",
                   help="a JSON list: run_id, algorithm, scenario, scenario_path, formulation, "
                        "seed, hyperparameters, final_return, optimum_return, quality, "
                        "episodes_to_threshold, greedy_esutr, reached_destination")
    p.add_argument("--series", action="store_true",
                   help="with --json: each row also has its checkpoints, its per-episode "
                        "curves (return, length, reached) and its greedy trajectory")
    p.set_defaults(handler=cmd_results)


COMMANDS: list[Callable[[Any], None]] = [
    _add_scenario, _add_plan, _add_algorithms, _add_train, _add_evaluate, _add_reproduce,
    _add_sweep, _add_results,
]
"""Each adds one top-level command (its parser and handler) to the subparsers."""


def build_parser() -> argparse.ArgumentParser:
    """The full ``uavqirl`` parser."""
    parser = _Parser(
        prog=PROG,
        description="Trajectory planning for a UAV aerial base station collecting uplink data: "
                    "scenarios, exact optima, quantum-inspired RL and Q-learning.",
        epilog="examples:\n"
               "  uavqirl scenario show paper-env1\n"
               "  uavqirl scenario export paper-env1 > my.toml\n"
               "  uavqirl plan my.toml --objective esutr --json\n",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for add in COMMANDS:
        add(sub)
    return parser


# ---------------------------------------------------------------------------------------------
# Running a command: errors, warnings, output
# ---------------------------------------------------------------------------------------------
def _warning_line(w: warnings.WarningMessage) -> str:
    from uavqirl.model.scenario import ScenarioWarning

    text = _one_line(str(w.message))
    if issubclass(w.category, ScenarioWarning):
        return f"warning: {text}"
    return f"warning: {w.category.__name__}: {text}"


def _write_stdout(text: str) -> int:
    try:
        sys.stdout.write(text)
        sys.stdout.flush()
    except BrokenPipeError:
        # The reader went away (`uavqirl ... | head`): stop quietly, without the interpreter's
        # own complaint when it flushes stdout at exit.
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return EXIT_BROKEN_PIPE
    return EXIT_OK


def _os_error_text(err: OSError) -> str:
    what = err.strerror or str(err) or type(err).__name__
    return _one_line(what if err.filename is None else f"{err.filename}: {what}")


def run_command(handler: Handler, args: argparse.Namespace) -> int:
    """Run one handler under the CLI's conventions (module docstring); return the exit status."""
    try:
        return _run_command(handler, args)
    except KeyboardInterrupt:  # in the work, or while its warnings and output are written
        return _interrupted()


def _interrupted() -> int:
    print(f"{PROG}: interrupted", file=sys.stderr)
    return EXIT_INTERRUPTED


def _run_command(handler: Handler, args: argparse.Namespace) -> int:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            text = handler(args)
        except ValueError as err:  # ScenarioError, HyperparameterError, StoreError, ...
            print(f"{PROG}: error: {_one_line(str(err))}", file=sys.stderr)
            return EXIT_USAGE
        except (NotImplementedError, RecursionError):
            raise  # RuntimeErrors that mean a bug: keep the traceback
        except RuntimeError as err:  # e.g. a sweep whose runs did not all finish
            print(f"{PROG}: error: {_one_line(str(err))}", file=sys.stderr)
            return EXIT_FAILURE
        except OSError as err:  # the system refused a read or a write
            print(f"{PROG}: error: {_os_error_text(err)}", file=sys.stderr)
            return EXIT_FAILURE
    seen: set[str] = set()
    for w in caught:
        line = _warning_line(w)
        if line not in seen:
            seen.add(line)
            print(line, file=sys.stderr)
    return _write_stdout(text)


def main(argv: list[str] | None = None) -> int:
    """Run the command line on ``argv`` (default: ``sys.argv[1:]``); return the exit status."""
    try:
        parser = build_parser()
        try:
            args = parser.parse_args(argv)
        except SystemExit as exit_:  # --help, --version and usage errors
            code = exit_.code
            return code if isinstance(code, int) else (EXIT_OK if code is None else EXIT_USAGE)
    except KeyboardInterrupt:
        return _interrupted()
    return run_command(args.handler, args)


__all__ = ["COMMANDS", "build_parser", "collected_data", "main", "run_command",
           "scenario_json_dict"]
