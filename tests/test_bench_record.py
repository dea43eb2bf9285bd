"""The speed figures the README shows are the benchmark record's (benchmarks/record.json,
written by `make bench`), and the record says where and when they were measured."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import record  # noqa: E402  (benchmarks/record.py)

RECORD = ROOT / "benchmarks" / "record.json"
README = ROOT / "README.md"


def _record() -> dict[str, object]:
    return dict(json.loads(RECORD.read_text(encoding="utf-8")))


def test_the_record_says_what_was_measured_where_and_when() -> None:
    data = _record()
    assert set(data) >= {"figures", "machine", "date", "commit"}
    assert re.fullmatch(r"\d{4}-\d{2}-\d{2}", str(data["date"]))
    assert re.fullmatch(r"[0-9a-f]{40}(\+changes)?", str(data["commit"]))
    for _, bench, key, _ in record.README_TABLE:
        figure = data["figures"][bench][key]  # type: ignore[index]
        assert figure["value"] > 0
        assert figure["unit"]


def test_the_readmes_speed_table_is_the_records() -> None:
    text = README.read_text(encoding="utf-8")
    start = text.index(record.TABLE_START)
    end = text.index(record.TABLE_END) + len(record.TABLE_END)
    assert text[start:end] == "\n".join(record.table_lines(_record()))


def test_no_other_speed_figure_in_the_readme() -> None:
    """Speeds and run times are in the table only, where the record keeps them right."""
    text = README.read_text(encoding="utf-8")
    outside = text[:text.index(record.TABLE_START)] + text[text.index(record.TABLE_END):]
    assert not re.search(r"\d\s*M(/s| agent-steps| steps/s)", outside)
    assert not re.search(r"about \d+(\.\d+)? s on", outside)


@pytest.mark.parametrize(("value", "style", "text"), [
    (72.4e6, "M", "72 M"), (8.61e6, "M", "8.6 M"), (0.341e6, "M", "0.34 M"),
    (0.2063, "s", "0.206 s"), (55.47, "s", "55.5 s"), (101.2, "s", "101 s"),
    (84_012.0, "k", "84 k"), (7_412.0, "k", "7.4 k"), (424.4, "x", "424 x"), (3.71, "x", "3.7 x")])
def test_figures_are_written_as_the_readme_says(value: float, style: str, text: str) -> None:
    assert record.formatted(value, style) == text
