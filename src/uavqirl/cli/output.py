"""Text for the command line: the program name, the width of readable output, tables, numbers.

Every command module formats with these, so that all output looks alike (`TEXT_WIDTH` columns at
most, numbers written the same way) and JSON is written one way (`json_text`).
"""

from __future__ import annotations

import json
import os
import tempfile
import textwrap
import unicodedata
from collections.abc import Sequence
from typing import Any

PROG = "uavqirl"
TEXT_WIDTH = 100
"""Readable output (summaries, tables, maps) stays within this many columns."""


def one_line(text: str) -> str:
    r"""Collapse a message onto one line (stderr messages are always one line), printable.

    Whitespace runs become one space; other control characters (terminal escape codes in a
    file name, say) are written as ``\xNN`` / ``\uNNNN``, never sent to the terminal raw.
    """
    return printable(" ".join(str(text).split()))


def printable(text: str) -> str:
    """``text`` with its control characters (C0, DEL, C1) escaped as Python writes them."""
    return "".join(repr(c)[1:-1] if unicodedata.category(c) == "Cc" else c for c in text)


def num(value: float) -> str:
    """A number, short: 200, 0.5, 2e+09."""
    return f"{value:g}"


def pair_text(p: Sequence[float]) -> str:
    """A pair of numbers: (10, 190)."""
    return f"({num(p[0])}, {num(p[1])})"


def cell_text(c: Sequence[int]) -> str:
    """A cell: [0, 9]."""
    return f"[{int(c[0])}, {int(c[1])}]"


def rate_text(v: float) -> str:
    """A rate or an amount of data, to four significant digits."""
    return f"{v:.4g}"


def throughput_text(count: float, seconds: float, unit: str = "steps") -> str:
    """A throughput to three significant digits, its prefix chosen by size.

    ``12.3 M steps/s``, ``456 k steps/s``, ``78.9 steps/s``: the figure is never rounded to
    zero. ``not measured`` where no time was measured.
    """
    if seconds <= 0:
        return "not measured"
    rate = count / seconds
    for prefix, scale in (("G ", 1e9), ("M ", 1e6), ("k ", 1e3)):
        if float(f"{rate:.3g}") >= scale:
            return f"{rate / scale:.3g} {prefix}{unit}/s"
    return f"{rate:.3g} {unit}/s"


def json_text(obj: dict[str, Any]) -> str:
    """A JSON object with one top-level key per line and compact values (no NaN, no Infinity)."""
    items = [f"  {json.dumps(k)}: {json.dumps(v, allow_nan=False)}" for k, v in obj.items()]
    return "{\n" + ",\n".join(items) + "\n}\n"


def text_table(header: Sequence[str], rows: Sequence[Sequence[str]], right: Sequence[bool]
           ) -> list[str]:
    """Rows of text cells, each column padded to its widest entry (right- or left-aligned)."""
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]

    def fmt(row: Sequence[str]) -> str:
        cells = [c.rjust(w) if r else c.ljust(w)
                 for c, w, r in zip(row, widths, right, strict=True)]
        return ("  " + "  ".join(cells)).rstrip()

    return [fmt(header), *(fmt(r) for r in rows)]


def field_lines(pairs: Sequence[tuple[str, str]]) -> list[str]:
    """``name  value`` lines, the values in one column."""
    width = max(len(k) for k, _ in pairs)
    return [f"{k.ljust(width)}  {v}" for k, v in pairs]


def wrap_lines(text: str, first: str, rest: str, width: int = TEXT_WIDTH) -> list[str]:
    """``text`` wrapped to ``width`` columns.

    The first line is prefixed ``first``, the others ``rest``; words longer than a line (a
    path, say) are kept whole.
    """
    return textwrap.wrap(text, width, initial_indent=first, subsequent_indent=rest,
                         break_long_words=False, break_on_hyphens=False) or [first.rstrip()]


def wrapped_field_lines(pairs: Sequence[tuple[str, str]]) -> list[str]:
    """`_fields` with long values wrapped under the value column."""
    width = max(len(k) for k, _ in pairs)
    lines = []
    for k, v in pairs:
        lines += wrap_lines(v, f"{k.ljust(width)}  ", " " * (width + 2))
    return lines


def value_text(v: Any) -> str:
    """A hyperparameter value: a string quoted, a float short."""
    return f'"{v}"' if isinstance(v, str) else num(v) if isinstance(v, float) else str(v)


def check_writable(option: str, path: str) -> None:
    """Refuse, before any work, an output path that cannot be written.

    That is a directory, or a missing or unwritable folder (probed by creating and removing a
    temporary file there, as the atomic writer will: a folder that lets no file be created,
    such as ``/proc``, is refused here, naming ``path``, not later naming the temporary file).
    """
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
