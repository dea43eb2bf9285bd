"""Hyperparameter sets: named values of every learner's hyperparameters, built in or in files.

A set is what ``uavqirl train --hyperparameters``, ``uavqirl reproduce --hyperparameters`` and
a sweep file's ``hyperparameters`` key start the learners from (docs/learners.md,
"Hyperparameter sets"). There are three kinds:

``tuned``        the learners' defaults (kind ``"defaults"``)
``paper``        each learner's `uavqirl.agents.Agent.paper_hyperparameters` over its defaults
                 (kind ``"paper"``)
a file           a TOML file of values per learner (kind ``"file"``): a shipped one, loaded by
                 its name (`set_names`), or any file, loaded by its path

`load_set` reads any of them into a `HyperparameterSet`; `HyperparameterSet.overrides` is what
a run of one learner changes from its defaults; `set_to_toml` writes a set's file (the caller
writes it to disk). A file looks like::

    format = "uavqirl-hyperparameter-set"
    version = 1
    name = "city"                   # optional: the label, else the file's stem
    [hyperparameters.qirl]
    alpha = 0.001
    k = 0.3
    [hyperparameters.qlearning-egreedy]
    alpha = 0.5
    [provenance]                    # optional, free-form: where the values came from
    budget_episodes = 2000

How a reference is told apart: it names a file if it ends in ``.toml`` or holds a path
separator (`is_set_file`), and a set of `set_names` otherwise.
"""

from __future__ import annotations

import datetime
import difflib
import math
import os
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path
from types import MappingProxyType
from typing import Any, Literal

import numpy as np
import tomli_w

from uavqirl.agents.base import ALGORITHMS, Agent, get_algorithm
from uavqirl.agents.hyperparameters import Hyperparameter, HyperparameterError
from uavqirl.model.scenarios.scenario import format_value, syntax_error_line

__all__ = ["BUILT_IN_SETS", "SET_FORMAT", "SET_KEYS", "SET_VERSION", "SHARES",
           "HyperparameterSet", "HyperparameterSetError", "is_set_file", "load_set",
           "set_names", "set_to_toml"]

SET_FORMAT = "uavqirl-hyperparameter-set"
"""The ``format`` key of every set file."""
SET_VERSION = 1
"""The ``version`` of the set files this package writes and reads."""
BUILT_IN_SETS: tuple[str, ...] = ("tuned", "paper")
"""The sets that are no file: the learners' defaults and the paper-faithful overrides."""
SET_KEYS: tuple[str, ...] = ("format", "version", "name", "hyperparameters", "provenance")
"""The top-level keys of a set file."""
SHARES: Mapping[str, str] = MappingProxyType({"qirl-grover": "qirl"})
"""Learners that share another's hyperparameter table, declared: learner -> the one it shares.

``qirl-grover`` is the exact Grover form of ``qirl``: both take
`uavqirl.agents.qirl.QIRL_HYPERPARAMETERS`, so a file set without values for ``qirl-grover``
gives it ``qirl``'s. The mapping is declared here, not derived from equal ``hyperparameters``
tuples (two learners may take the same table and still want different values)."""

_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")
_NAME_RULE = ("must be a name of 1 to 64 letters, digits, '.', '_' or '-', starting with a "
              "letter or digit")
_FILE_PREFIX = "file:"


class HyperparameterSetError(ValueError):
    """A set that cannot be used. One line: the file (or set name), the key and the value."""


def _one_line(text: str) -> str:
    return text.replace("\r", "\\r").replace("\n", "\\n")


def _error(source: str, key: str, value: Any, rule: str) -> HyperparameterSetError:
    """``SOURCE: KEY = VALUE: RULE``."""
    return HyperparameterSetError(_one_line(f"{source}: {key} = {format_value(value, 60)}: "
                                            f"{rule}"))


@dataclass(frozen=True)
class HyperparameterSet:
    """A hyperparameter set, as `load_set` reads it.

    Attributes
    ----------
    name:
        Its label, what the results' ``tuning`` column shows: ``tuned`` and ``paper`` for the
        built-in sets, a shipped set's name, ``file:NAME`` for a file loaded by its path (NAME:
        the file's ``name`` key, else its stem).
    values:
        Learner name -> its hyperparameter values (validated). A file set holds what the file
        gives; ``tuned`` an empty mapping per registered learner; ``paper`` their
        `uavqirl.agents.Agent.paper_hyperparameters`.
    provenance:
        The file's ``[provenance]`` table, plain data ({} for the built-in sets).
    path:
        The file (absolute), None for a built-in or shipped set.
    kind:
        ``"defaults"`` (``tuned``), ``"paper"`` or ``"file"`` (a shipped set or any file).
    """

    name: str
    values: Mapping[str, Mapping[str, Any]]
    provenance: Mapping[str, Any] = field(default_factory=dict)
    path: str | None = None
    kind: Literal["defaults", "paper", "file"] = "file"

    @property
    def source(self) -> str:
        """What messages name the set by: its file, else its name."""
        return self.path or self.name

    def origin(self) -> str:
        """Where the set came from, in words (for reports)."""
        if self.kind == "defaults":
            return "the learners' defaults"
        if self.kind == "paper":
            return "the paper-faithful overrides of the defaults (`paper_hyperparameters`)"
        return f"the file {self.path}" if self.path else f"the shipped set {self.name}"

    def values_for(self, algorithm: str) -> dict[str, Any]:
        """The values the set gives ``algorithm`` (raises `HyperparameterSetError`).

        A file set without ``algorithm`` gives it the values of the learner it shares its
        table with (`SHARES`: ``qirl-grover`` takes ``qirl``'s); without those either it
        raises ``"FILE: no hyperparameters for ALGORITHM (the set has: a, b)"``.
        """
        cls = get_algorithm(algorithm)
        if self.kind == "defaults":
            return {}
        if self.kind == "paper":
            return dict(cls.paper_hyperparameters)
        if algorithm in self.values:
            return dict(self.values[algorithm])
        shared = SHARES.get(algorithm)
        if shared is not None and shared in self.values:
            return dict(self.values[shared])
        raise HyperparameterSetError(_one_line(
            f"{self.source}: no hyperparameters for {algorithm} (the set has: "
            + (", ".join(self.values) or "none") + ")"))

    def overrides(self, algorithm: str, episodes: int) -> dict[str, Any]:
        """What a run of ``algorithm`` of ``episodes`` episodes changes from its defaults.

        ``tuned``: nothing, ``paper``: the learner's ``paper_hyperparameters``; under both, a
        learner with an ``anneal_episodes`` hyperparameter anneals over the run
        (``anneal_episodes`` = ``episodes``). A file set: the file's values for that learner
        (`values_for`) exactly as given, so a tuned ``anneal_episodes`` survives (it was tuned
        at the episode budget the set's provenance records); where the file gives none and
        the learner has one, it anneals over the run as under the built-in sets. With
        ``episodes`` = 0 nothing anneals, and ``anneal_episodes`` is left as it is.
        """
        if isinstance(episodes, bool) or not isinstance(episodes, int | np.integer) \
                or episodes < 0:
            raise ValueError(f"episodes = {episodes!r}: must be an integer >= 0")
        out = self.values_for(algorithm)
        names = {h.name for h in get_algorithm(algorithm).hyperparameters}
        if episodes and "anneal_episodes" in names \
                and (self.kind != "file" or "anneal_episodes" not in out):
            out["anneal_episodes"] = int(episodes)
        return out

    def to_json_dict(self) -> dict[str, Any]:
        """The set as JSON-ready data: name, kind, path, origin, values, provenance.

        Dates and times are written as ISO text, NaN and infinities as text (``"nan"``).
        """
        return {"name": self.name, "kind": self.kind, "path": self.path,
                "origin": self.origin(),
                "values": {a: _json_plain(dict(v)) for a, v in self.values.items()},
                "provenance": _json_plain(dict(self.provenance))}


def _json_plain(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {str(k): _json_plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_plain(v) for v in value]
    if isinstance(value, datetime.date | datetime.time):
        return value.isoformat()
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    return value


# ---------------------------------------------------------------------------------------------
# Names and files
# ---------------------------------------------------------------------------------------------
def _shipped_folder() -> Traversable:
    return resources.files("uavqirl.agents") / "sets"


def _shipped() -> dict[str, Traversable]:
    """The shipped set files by name (stem); a stem of a built-in set is never one."""
    folder = _shipped_folder()
    if not folder.is_dir():
        return {}
    files = {p.name[:-5]: p for p in folder.iterdir()
             if p.name.endswith(".toml") and p.is_file()}
    return {name: files[name] for name in sorted(files) if name not in BUILT_IN_SETS}


def set_names() -> tuple[str, ...]:
    """The sets known by name: ``tuned``, ``paper``, then the shipped ones, sorted.

    A shipped set is a TOML file of the package's ``uavqirl/agents/sets/`` folder, named by its
    stem (``city.toml``: ``city``); a file named like a built-in set (``tuned.toml``) is
    ignored.
    """
    return (*BUILT_IN_SETS, *_shipped())


def is_set_file(text: str) -> bool:
    """Whether a reference names a file: it ends in ``.toml`` or holds a path separator.

    Anything else is a set name (`set_names`): ``city`` is the shipped set, ``./city.toml``,
    ``city.toml`` and ``sets/city`` are files.
    """
    separators = {"/", os.sep, *([os.altsep] if os.altsep else [])}
    return text.endswith(".toml") or any(s in text for s in separators)


def load_set(ref: str, *, relative_to: str | Path | None = None) -> HyperparameterSet:
    """The set ``ref`` names: a name of `set_names` or a file (`is_set_file` tells which).

    Parameters
    ----------
    ref:
        ``tuned``, ``paper``, a shipped set's name or the path of a set file.
    relative_to:
        The folder a relative file path is read from (default: the current folder); a sweep
        file passes its own folder.

    Returns
    -------
    HyperparameterSet
        The set, its values validated. Its ``name``, what the results' ``tuning`` column
        shows: ``tuned``, ``paper``, a shipped set's name (loaded by that name), and for a file
        loaded by its path ``file:`` and the file's ``name`` key, else its stem
        (``file:mymap``).

    Raises
    ------
    HyperparameterSetError
        One line, for an unknown name, and for a file that is missing or unreadable, not TOML,
        of another ``format`` or ``version``, or naming an unknown learner, an unknown
        hyperparameter or a value out of its range (the file, the key and the value).
    """
    if not isinstance(ref, str) or not ref.strip():
        raise HyperparameterSetError(
            f"hyperparameter set {format_value(ref)}: must be a set name or a file path "
            f"(sets: {', '.join(set_names())})")
    if ref == "tuned":
        return HyperparameterSet("tuned", {a: {} for a in ALGORITHMS}, {}, None, "defaults")
    if ref == "paper":
        return HyperparameterSet("paper", {a: dict(c.paper_hyperparameters)
                                           for a, c in ALGORITHMS.items()}, {}, None, "paper")
    if not is_set_file(ref):
        shipped = _shipped()
        if ref not in shipped:
            close = difflib.get_close_matches(ref, list(set_names()), n=1, cutoff=0.6)
            hint = f"did you mean {close[0]}? " if close else ""
            raise HyperparameterSetError(_one_line(
                f"hyperparameter set {format_value(ref)}: no such set ({hint}sets: "
                f"{', '.join(set_names())}; a file's name ends in .toml or holds a path, "
                f"e.g. ./{ref}.toml)"))
        text = shipped[ref].read_text(encoding="utf-8")
        return _parse(text, f"shipped set {ref}", ref, None, label=ref)
    path = Path(ref).expanduser()
    if relative_to is not None:
        path = Path(relative_to) / path
    source = str(path)
    if not path.is_file():
        raise HyperparameterSetError(_one_line(
            f"{source}: " + ("no such hyperparameter-set file" if not path.exists()
                             else "not a file")))
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise HyperparameterSetError(_one_line(f"{source}: cannot read: {err}")) from None
    return _parse(text, source, path.stem, str(path.resolve()))


def _parse(text: str, source: str, stem: str, path: str | None, *,
           label: str | None = None) -> HyperparameterSet:
    """A set file's text validated into a set (``label``: a shipped set's name)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        line, detail = syntax_error_line(err, text)
        raise HyperparameterSetError(_one_line(f"{source}: line {line}: TOML syntax error: "
                                               f"{detail}")) from None
    for key in data:
        if key not in SET_KEYS:
            close = difflib.get_close_matches(key, list(SET_KEYS), n=1, cutoff=0.5)
            hint = f"did you mean {close[0]}? " if close else ""
            raise _error(source, key, data[key],
                         f"unknown key ({hint}valid: {', '.join(SET_KEYS)})")
    for key, expected in (("format", SET_FORMAT), ("version", SET_VERSION)):
        if key not in data:
            raise HyperparameterSetError(f"{source}: missing key {key} (must be "
                                         f"{format_value(expected)})")
        value = data[key]
        if type(value) is not type(expected) or value != expected:
            rule = (f"must be {format_value(expected)}" if key == "format" else
                    f"must be {SET_VERSION} (the version this uavqirl reads)")
            raise _error(source, key, value, rule)
    name = data.get("name")
    if name is not None:
        _check_name(source, name)
    values = _values(source, data.get("hyperparameters"))
    provenance = data.get("provenance", {})
    if not isinstance(provenance, dict):
        raise _error(source, "provenance", provenance, "must be a table")
    if label is None:
        label = _FILE_PREFIX + (name if name is not None else stem)
    return HyperparameterSet(label, values, provenance, path, "file")


def _check_name(source: str, name: Any) -> str:
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise _error(source, "name", name, _NAME_RULE)
    return name


def _value(source: str, key: str, algorithm: str, spec: Hyperparameter, value: Any) -> Any:
    """One value checked against its spec (`Hyperparameter.validate_typed`)."""
    try:
        return spec.validate_typed(value, algorithm)
    except HyperparameterError:
        pass
    raise _error(source, key, value, f"must be {spec.allowed()} ({algorithm} hyperparameter "
                                     f"{spec.name})")


def _values(source: str, raw: Any) -> dict[str, dict[str, Any]]:
    """The ``hyperparameters`` table validated: learner -> name -> value."""
    if raw is None:
        raise HyperparameterSetError(f"{source}: missing table hyperparameters (one "
                                     "[hyperparameters.LEARNER] table per learner)")
    if not isinstance(raw, Mapping) or not raw:
        raise _error(source, "hyperparameters", raw, "must be a table of one or more "
                     "[hyperparameters.LEARNER] tables")
    out: dict[str, dict[str, Any]] = {}
    for algorithm, table in raw.items():
        key = f"hyperparameters.{algorithm}"
        if algorithm not in ALGORITHMS:
            close = difflib.get_close_matches(str(algorithm), list(ALGORITHMS), n=1, cutoff=0.5)
            hint = f"did you mean {close[0]}? " if close else ""
            raise _error(source, key, table, f"unknown learner ({hint}learners: "
                         + ", ".join(ALGORITHMS) + ")")
        cls: type[Agent] = ALGORITHMS[algorithm]
        if not isinstance(table, Mapping):
            raise _error(source, key, table, "must be a table of NAME = VALUE")
        specs = {h.name: h for h in cls.hyperparameters}
        values: dict[str, Any] = {}
        for name, value in table.items():
            if name not in specs:
                close = difflib.get_close_matches(str(name), list(specs), n=1, cutoff=0.5)
                hint = f"did you mean {close[0]}? " if close else ""
                raise _error(source, f"{key}.{name}", value,
                             f"unknown {algorithm} hyperparameter ({hint}valid: "
                             + (", ".join(specs) or "none") + ")")
            values[str(name)] = _value(source, f"{key}.{name}", algorithm, specs[name], value)
        try:
            cls.resolve_hyperparameters(values)
        except HyperparameterError as err:
            raise HyperparameterSetError(_one_line(f"{source}: {key}: {err}")) from None
        out[str(algorithm)] = values
    return out


# ---------------------------------------------------------------------------------------------
# Writing
# ---------------------------------------------------------------------------------------------
_HEADER = (
    "# A uavqirl hyperparameter set: each learner's hyperparameter values, and where they came\n"
    "# from ([provenance]). `uavqirl train --hyperparameters FILE`, `uavqirl reproduce\n"
    "# --hyperparameters FILE` and a sweep file's `hyperparameters = \"FILE\"` accept it\n"
    "# (docs/learners.md, \"Hyperparameter sets\").\n"
)


def _toml_plain(source: str, key: str, value: Any) -> Any:
    """``value`` as tomli_w writes it (NumPy numbers and arrays, tuples and paths converted).

    None in a table is left out; None in a list, or a value of another type, is refused.
    """
    if isinstance(value, np.ndarray):
        value = value.tolist()
    elif isinstance(value, np.generic):
        value = value.item()
    elif isinstance(value, os.PathLike):
        value = os.fspath(value)
    if isinstance(value, bool | int | float | str | datetime.date | datetime.time):
        return value
    if isinstance(value, Mapping):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise _error(source, f"{key}.{k}", v, "keys must be text")
            if v is not None:
                out[k] = _toml_plain(source, f"{key}.{k}", v)
        return out
    if isinstance(value, list | tuple):
        if any(v is None for v in value):
            raise _error(source, key, list(value), "None cannot be written to TOML inside a "
                         "list")
        return [_toml_plain(source, f"{key}[{i}]", v) for i, v in enumerate(value)]
    raise _error(source, key, str(value), f"a {type(value).__name__} cannot be written to "
                 "TOML (give numbers, text, booleans, dates, lists and tables)")


def set_to_toml(name: str, values: Mapping[str, Mapping[str, Any]],
                provenance: Mapping[str, Any]) -> str:
    """The text of a set file: ``name``, the learners' ``values`` and their ``provenance``.

    The values are validated as `load_set` validates a file's (`HyperparameterSetError`);
    NumPy numbers become Python ones. The provenance is any plain data: numbers, text,
    booleans, dates, lists and tables (NumPy numbers and arrays, tuples and paths converted);
    a None in a table is left out (TOML has no null), a None in a list is refused. So
    `load_set` of the written file gives back ``values`` and ``provenance`` (less its None
    entries). The text starts with a comment saying what the file is; the caller writes it
    (atomically: `uavqirl.experiments.storage.atomic.atomic_write_text`).
    """
    source = f"hyperparameter set {format_value(name)}"
    _check_name(source, name)
    checked = _values(source, values)
    if not isinstance(provenance, Mapping):
        raise _error(source, "provenance", str(provenance), "must be a mapping")
    data = {"format": SET_FORMAT, "version": SET_VERSION, "name": name,
            "hyperparameters": checked,
            "provenance": _toml_plain(source, "provenance", provenance)}
    return _HEADER + tomli_w.dumps(data)
