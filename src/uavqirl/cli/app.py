"""The ``uavqirl`` command line.

Commands::

    uavqirl scenario show SCENARIO [--json] [--figure FILE]
    uavqirl scenario validate SCENARIO...
    uavqirl scenario export PRESET
    uavqirl plan SCENARIO --objective {return,esutr} [--formulation {paper,arrive}] [--json]
    uavqirl algorithms [--json]
    uavqirl train [SCENARIO] --algorithm A --episodes N [--seed S] [--hyperparameters SET|FILE]
                  [--param NAME=VALUE ...] [--formulation F] [--save FILE] [--resume FILE]
                  [--json]
    uavqirl evaluate POLICY_FILE [--scenario S] [--episodes N] [--seed S] [--json]
    uavqirl reproduce [--out DIR] [--seeds N] [--episodes N] [--quick] [--force | --resume]
                      [--hyperparameters SET,SET|FILE,...]
    uavqirl sweep [SWEEP.toml | --study NAME] --out DIR [--backend B] [--resume]
    uavqirl results DIR [--json [--series]]
    uavqirl map generate --kind {manhattan,mixed} --cells N1 N2 [--seed S] --out FILE.png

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
  are checked before any work and written atomically; an option naming a file or a folder
  (``--save``, ``--resume``, ``--out``, a SCENARIO, a POLICY_FILE) may not be empty.
- A failure that is not the input's (a sweep whose runs did not all finish, a file the system
  refuses to read or write): exit status 1 and one line on stderr, no traceback.
- Readable output (summaries, tables, maps) fits in `TEXT_WIDTH` (100) columns.
- Warnings (e.g. `uavqirl.ScenarioWarning`) are printed as ``warning: <message>``, one line each,
  on stderr, after a successful command; they never change the exit status.
- Ctrl-C: exit status 130 and one line on stderr.

The commands live in four modules, by what they work on: `uavqirl.cli.scenario_commands`
(scenario, plan), `uavqirl.cli.learn_commands` (algorithms, train, evaluate),
`uavqirl.cli.experiment_commands` (reproduce, sweep, results) and `uavqirl.cli.map_commands`
(map generate); `uavqirl.cli.output` formats their
text. This module holds the parser and runs a command under the conventions above.

Adding a command: write ``cmd_NAME(args) -> str`` and ``add_NAME(subparsers)`` (which builds
its parser and sets ``handler=cmd_NAME``) in one of those modules, and append ``add_NAME`` to
`COMMANDS`.
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings
from collections.abc import Callable
from typing import Any, NoReturn

from uavqirl import __version__
from uavqirl.agents.deep.requirements import DeepUnavailableError
from uavqirl.cli.experiment_commands import add_reproduce, add_results, add_sweep
from uavqirl.cli.learn_commands import add_algorithms, add_evaluate, add_train
from uavqirl.cli.map_commands import add_map
from uavqirl.cli.output import PROG, TEXT_WIDTH, json_text, one_line
from uavqirl.cli.scenario_commands import (
    add_plan,
    add_scenario,
    collected_data,
    scenario_json_dict,
)
from uavqirl.cli.tune_command import add_tune

EXIT_OK, EXIT_FAILURE, EXIT_USAGE, EXIT_INTERRUPTED, EXIT_BROKEN_PIPE = 0, 1, 2, 130, 141

Handler = Callable[[argparse.Namespace], str]


# ---------------------------------------------------------------------------------------------
# The parser
# ---------------------------------------------------------------------------------------------
class _Parser(argparse.ArgumentParser):
    """argparse with one-line usage errors (exit status 2, like every bad input)."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{PROG}: error: {one_line(message)} "
                              f"(see '{self.prog} --help')\n")


COMMANDS: list[Callable[[Any], None]] = [
    add_scenario, add_plan, add_algorithms, add_train, add_evaluate, add_reproduce,
    add_sweep, add_results, add_tune, add_map,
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
    from uavqirl.model.scenarios.scenario import ScenarioWarning

    text = one_line(str(w.message))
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
    return one_line(what if err.filename is None else f"{err.filename}: {what}")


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
            print(f"{PROG}: error: {one_line(str(err))}", file=sys.stderr)
            return EXIT_USAGE
        except DeepUnavailableError as err:  # a deep learner without the ``deep`` extra
            print(f"{PROG}: error: {one_line(str(err))}", file=sys.stderr)
            return EXIT_USAGE
        except (NotImplementedError, RecursionError):
            raise  # RuntimeErrors that mean a bug: keep the traceback
        except RuntimeError as err:  # e.g. a sweep whose runs did not all finish
            print(f"{PROG}: error: {one_line(str(err))}", file=sys.stderr)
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
    empty = _empty_path_option(args)
    if empty:
        print(f"{PROG}: error: {empty} \"\": must name a file or folder, not be empty",
              file=sys.stderr)
        return EXIT_USAGE
    return run_command(args.handler, args)


PATH_OPTIONS = ("save", "resume", "out", "scenario", "policy")
"""The options (``args`` attributes) that name a file or a folder: an empty one is an error,
never "no file" (``train --save ""`` would save nothing) nor the current folder."""


def _empty_path_option(args: argparse.Namespace) -> str | None:
    """The first option of `PATH_OPTIONS` given as an empty string (``--save``), or None."""
    for attr in PATH_OPTIONS:
        if isinstance(getattr(args, attr, None), str) and getattr(args, attr) == "":
            return attr if attr in ("scenario", "policy") else f"--{attr}"
    return None


__all__ = ["COMMANDS", "PROG", "TEXT_WIDTH", "Handler", "build_parser", "collected_data",
           "json_text", "main", "run_command", "scenario_json_dict"]
