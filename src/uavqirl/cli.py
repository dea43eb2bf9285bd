"""The ``uavqirl`` command line.

Commands::

    uavqirl scenario show SCENARIO [--json]
    uavqirl scenario validate SCENARIO...
    uavqirl scenario export PRESET
    uavqirl plan SCENARIO --objective {return,esutr} [--formulation {paper,arrive}] [--json]

A SCENARIO is a preset name (``paper-env1``, ...) or a path to a TOML scenario file.

Conventions every command follows (so that scripts can rely on them):

- A command's handler does all its work and returns the text for stdout; nothing is printed
  before the work has succeeded, so on an error stdout stays empty.
- Bad input (a scenario file, key or value, an option): exit status 2 and one line on stderr,
  ``uavqirl: error: <file>: <key> = <value>: <what is allowed>``; no traceback.
  Usage errors found by argparse use the same one-line form.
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
import warnings
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, NoReturn

import numpy as np
from numpy.typing import NDArray

from uavqirl import __version__
from uavqirl.planning import OBJECTIVES
from uavqirl.scenario import FORMULATIONS, Scenario, preset_names, preset_text

if TYPE_CHECKING:
    from uavqirl.planning import Plan

PROG = "uavqirl"
EXIT_OK, EXIT_USAGE, EXIT_INTERRUPTED, EXIT_BROKEN_PIPE = 0, 2, 130, 141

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
    from uavqirl.textmap import render_map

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
    """The readable report of a `uavqirl.planning.Plan` (the header, data table and map)."""
    from uavqirl.mdp import build_model, evaluate_trajectory
    from uavqirl.textmap import render_map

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
    from uavqirl.planning import plan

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


COMMANDS: list[Callable[[Any], None]] = [_add_scenario, _add_plan]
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
    from uavqirl.scenario import ScenarioWarning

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


def run_command(handler: Handler, args: argparse.Namespace) -> int:
    """Run one handler under the CLI's conventions (module docstring); return the exit status."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            text = handler(args)
        except ValueError as err:  # ScenarioError is a ValueError
            print(f"{PROG}: error: {_one_line(str(err))}", file=sys.stderr)
            return EXIT_USAGE
        except KeyboardInterrupt:
            print(f"{PROG}: interrupted", file=sys.stderr)
            return EXIT_INTERRUPTED
    seen: set[str] = set()
    for w in caught:
        line = _warning_line(w)
        if line not in seen:
            seen.add(line)
            print(line, file=sys.stderr)
    return _write_stdout(text)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``uavqirl`` console script; returns the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exit_:  # --help, --version and usage errors
        code = exit_.code
        return code if isinstance(code, int) else (EXIT_OK if code is None else EXIT_USAGE)
    return run_command(args.handler, args)


__all__ = ["COMMANDS", "build_parser", "collected_data", "main", "run_command",
           "scenario_json_dict"]
