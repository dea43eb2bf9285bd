"""Tables as DataFrames, and the JSON cells of the runner's tables.

The report and the figures take the runner's tables as DataFrames, pyarrow Tables or mappings
of columns (`as_frame`); trajectories and per-user rates are JSON strings in the Parquet files
(`parse_json`, `as_trajectory`). A run's hyperparameter set is its ``tuning``, the set's name
(`uavqirl.agents.HyperparameterSet.name`: "tuned", "paper", a shipped set's name such as
"city", or "file:NAME" for a set file; a table without the column is all "tuned"): `tunings`
lists a table's, `of_tuning` keeps one, so that no figure mixes two.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

__all__ = ["DEFAULT_TUNING", "TUNING_ORDER", "as_frame", "as_trajectory", "of_tuning", "parse_json",
           "tunings", "with_tuning"]

DEFAULT_TUNING = "tuned"
"""The tuning of every row of a table that has no ``tuning`` column."""
TUNING_ORDER = ("tuned", "paper")
"""The report's order of the hyperparameter sets (others, shipped sets and files, after them,
sorted by name)."""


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


def tunings(table: pd.DataFrame) -> list[str]:
    """The tunings of a table's rows: "tuned", then "paper", then any other, sorted.

    A table without a ``tuning`` column (or with no rows) is all `DEFAULT_TUNING`.
    """
    if "tuning" not in table.columns or table.empty:
        return [DEFAULT_TUNING]
    present = {str(v) for v in table["tuning"].unique()}
    return [t for t in TUNING_ORDER if t in present] + sorted(present - set(TUNING_ORDER))


def of_tuning(table: pd.DataFrame, tuning: str | None = None) -> pd.DataFrame:
    """The rows of one tuning (None: the first of `tunings`, so "tuned" where present).

    A table without a ``tuning`` column is all `DEFAULT_TUNING`: asking it for another tuning
    gives no rows.
    """
    chosen = tunings(table)[0] if tuning is None else tuning
    if "tuning" not in table.columns:
        return table if chosen == DEFAULT_TUNING else table.iloc[0:0]
    return table[table["tuning"].astype(str) == chosen]


def with_tuning(frame: pd.DataFrame) -> pd.DataFrame:
    """``frame`` with a string ``tuning`` column: its own, else `DEFAULT_TUNING` in every row."""
    if "tuning" in frame.columns:
        return frame.assign(tuning=frame["tuning"].astype(str))
    return frame.assign(tuning=DEFAULT_TUNING)
