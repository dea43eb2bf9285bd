"""Tables as DataFrames, and the JSON cells of the runner's tables.

The report and the figures take the runner's tables as DataFrames, pyarrow Tables or mappings
of columns (`as_frame`); trajectories and per-user rates are JSON strings in the Parquet files
(`parse_json`, `as_trajectory`).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

__all__ = ["as_frame", "as_trajectory", "parse_json"]


def as_frame(table: Any, columns: Sequence[str] = (), name: str = "table") -> pd.DataFrame:
    """A pandas DataFrame from a DataFrame, a pyarrow Table, a mapping of columns or records.

    Raises ValueError naming the missing columns if ``columns`` are not all present.
    """
    if isinstance(table, pd.DataFrame):
        frame = table
    elif hasattr(table, "to_pandas"):
        frame = table.to_pandas()
    else:
        frame = pd.DataFrame(table)
    missing = [c for c in columns if c not in frame.columns]
    if missing:
        raise ValueError(f"{name}: missing column(s) {', '.join(missing)} "
                         f"(has: {', '.join(map(str, frame.columns))})")
    return frame


def parse_json(value: Any) -> Any:
    """A JSON-string cell parsed (a cell already holding a list or array is returned as a list)."""
    if isinstance(value, str | bytes):
        return json.loads(value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


def as_trajectory(value: Any) -> list[tuple[int, int]]:
    """A trajectory cell (JSON string or sequence of [ix, iy]) as a list of (ix, iy)."""
    cells = parse_json(value)
    return [(int(c[0]), int(c[1])) for c in cells]
