"""The benchmarks' figures, noted as they are measured and kept in one record.

A benchmark calls `note(benchmark, key, value, unit)` for each figure it prints. Where the
environment variable ``UAVQIRL_BENCH_RECORD`` names a file (``benchmarks/record.py`` sets it),
`save` merges the figures noted into that JSON file, atomically; otherwise nothing is written.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from uavqirl.experiments.storage.atomic import atomic_write_text

RECORD_ENV = "UAVQIRL_BENCH_RECORD"
_NOTED: dict[str, dict[str, dict[str, Any]]] = {}


def note(benchmark: str, key: str, value: float, unit: str) -> None:
    """Keep one figure of ``benchmark`` (saved by `save`)."""
    _NOTED.setdefault(benchmark, {})[key] = {"value": float(value), "unit": unit}


def write_json(path: Path, data: Any) -> None:
    """``data`` as indented JSON, keys sorted, to ``path`` with the package's atomic writer."""
    atomic_write_text(path, json.dumps(data, indent=1, sort_keys=True) + "\n")


def save() -> None:
    """Merge the noted figures into the record file ``UAVQIRL_BENCH_RECORD`` names, if any."""
    target = os.environ.get(RECORD_ENV)
    if not target or not _NOTED:
        return
    path = Path(target)
    record = json.loads(path.read_text(encoding="utf-8")) if path.exists() else {}
    figures = record.setdefault("figures", {})
    for benchmark, values in _NOTED.items():
        figures.setdefault(benchmark, {}).update(values)
    write_json(path, record)
