"""The package reproduces its golden records bit for bit (tests/golden/records.py says what
they hold and when they may be regenerated)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.golden import records


def _differences(expected: object, actual: object, where: str = "") -> list[str]:
    """Where two JSON values differ, as dotted paths (the first few)."""
    if isinstance(expected, dict) and isinstance(actual, dict):
        out = [f"{where}.{k}: missing" for k in expected if k not in actual]
        out += [f"{where}.{k}: unexpected" for k in actual if k not in expected]
        for k in expected:
            if k in actual:
                out += _differences(expected[k], actual[k], f"{where}.{k}")
        return out
    if isinstance(expected, list) and isinstance(actual, list) and len(expected) == len(actual):
        return [d for i, (e, a) in enumerate(zip(expected, actual, strict=True))
                for d in _differences(e, a, f"{where}[{i}]")]
    return [] if expected == actual else [f"{where}: {expected!r} != {actual!r}"]


@pytest.mark.slow
def test_the_package_reproduces_its_golden_records(tmp_path: Path) -> None:
    expected = json.loads(records.RECORDS.read_text(encoding="utf-8"))
    actual = json.loads(json.dumps(records.compute(tmp_path)))
    assert sorted(actual) == sorted(expected)
    differences = [d for key in expected for d in _differences(expected[key], actual[key], key)]
    assert not differences, "\n".join(differences[:20])
    # What the earlier code wrote (policy files, a results directory) still reads the same.
    assert all(actual[k]["committed_file_agrees"] for k in actual if k.startswith("evaluate/"))
    assert actual["sweep/committed_dir_agrees"]
