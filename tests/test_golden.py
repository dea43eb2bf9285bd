"""The package reproduces its golden records: bit for bit under NumPy's baseline dispatch with
the NumPy that wrote them, and elsewhere floats within a relative tolerance and everything
discrete exactly (tests/golden/records.py says what they hold, how they are compared and when
they may be regenerated)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from tests.golden import records

EXACT_REQUIRED = os.environ.get("UAVQIRL_GOLDEN_EXACT") == "1"
"""Set by ``records.py --test`` (CI): the records must be exact here, not merely close."""


def _expected() -> dict[str, object]:
    return dict(json.loads(records.RECORDS.read_text(encoding="utf-8")))


def test_the_run_that_must_be_exact_is_held_to_numpys_baseline() -> None:
    if not EXACT_REQUIRED:
        pytest.skip("only under `records.py --test` (UAVQIRL_GOLDEN_EXACT=1), as CI runs it")
    assert records.dispatch_at_baseline(), "NumPy dispatches SIMD code: see np.show_runtime()"
    assert np.__version__ == records.written_with()["numpy"], (
        f"the records were written with NumPy {records.written_with()['numpy']}, "
        f"this is {np.__version__}: install from constraints.txt")


def test_every_record_belongs_to_a_part() -> None:
    assert {records.part_of(k) for k in _expected()} == set(records.PARTS)


@pytest.mark.slow
@pytest.mark.parametrize("part", records.PARTS)
def test_the_package_reproduces_its_golden_records(part: str, tmp_path: Path) -> None:
    exact = records.exact_here()
    assert exact or not EXACT_REQUIRED
    expected = {k: v for k, v in _expected().items() if records.part_of(k) == part}
    actual, checks = records.compute(tmp_path, part)
    actual = json.loads(json.dumps(actual))
    assert sorted(actual) == sorted(expected)
    differences = [d for key in expected
                   for d in records.differences(expected[key], actual[key], exact, key)]
    # What the earlier code wrote (policy files, a results directory) still reads the same.
    for name, (fresh, committed) in checks.items():
        differences += records.differences(json.loads(json.dumps(fresh)),
                                           json.loads(json.dumps(committed)), exact, name)
    assert not differences, f"exact={exact}\n" + "\n".join(differences[:20])


def test_the_comparison_holds_floats_to_the_tolerance_and_the_rest_exactly() -> None:
    near = 1.0 + 10 * records.RTOL
    assert records.differences({"a": 1.0}, {"a": 1.0 + 1e-15}, exact=False) == []
    assert records.differences({"a": 1.0}, {"a": 1.0 + 1e-15}, exact=True) != []
    assert records.differences({"a": 1.0}, {"a": near}, exact=False) != []
    assert records.differences({"a": [0, 1]}, {"a": [0, 2]}, exact=False) != []
    assert records.differences({"a": 1}, {"a": 1.0}, exact=False) != []  # an int stays an int
    assert records.differences({"exact_sha256": "x"}, {"exact_sha256": "y"}, exact=False) == []
    assert records.differences({"exact_sha256": "x"}, {"exact_sha256": "y"}, exact=True) != []
    assert records.differences({"sha256": "x"}, {"sha256": "y"}, exact=False) != []


def test_a_long_series_is_summarised_by_what_a_tolerance_can_hold() -> None:
    values = [float(i) / 7 for i in range(100)]
    summary = records.series(values)
    assert summary["len"] == 100
    assert summary["sum"] == pytest.approx(sum(values), rel=1e-15)
    assert summary["at"][0] == values[0]
    assert summary["at"][-1] == values[-1]
    assert len(summary["at"]) == records.SAMPLES
    nudged = records.series([v * (1 + 1e-15) for v in values])
    assert records.differences(summary, nudged, exact=False) == []
    assert records.differences(summary, nudged, exact=True) != []
    assert records.untimed(list(range(100)))["sha256"]  # discrete: hashed, compared always
