"""Sweeps: a TOML file (docs/sweep.md) expanded into runs, executed durably on a backend.

The names of the three parts, in one place (what docs/sweep.md shows):

- the sweep file, `uavqirl.experiments.sweeps.sweepfile`: `load_sweep` reads and validates a file
  into a `Sweep` (every problem raises `SweepError`), `parse_sweep` a parsed mapping;
  `Sweep.runs` expands it; `sweep_spec_info` is what its results directory records;
  `random_layouts` (`uavqirl.experiments.sweeps.layouts`) makes the random ground-user layouts
  it may name;
- the runner, `uavqirl.experiments.sweeps.runner`: `run_specs` executes runs into a results
directory
  (`uavqirl.experiments.storage.store`) and returns a `SweepSummary`;
- the results, `uavqirl.experiments.storage.results`: `results` summarises a results directory, one
  row of `RESULT_KEYS` (and `SERIES_KEYS`) per run.
"""

from __future__ import annotations

from uavqirl.experiments.storage.results import RESULT_KEYS, SERIES_KEYS, results
from uavqirl.experiments.sweeps.layouts import random_layouts
from uavqirl.experiments.sweeps.runner import SweepSummary, run_specs
from uavqirl.experiments.sweeps.sweepfile import (
    ALGORITHM_KEYS,
    DEFAULT_LAYOUT_BASE,
    DISTRIBUTION_FORMS,
    DISTRIBUTION_KEYS,
    RANDOM_LAYOUT_KEYS,
    RANDOM_SAMPLE_KEYS,
    REQUIRED_SWEEP_KEYS,
    SWEEP_KEYS,
    AlgorithmEntry,
    ScenarioEntry,
    Sweep,
    SweepError,
    load_sweep,
    parse_sweep,
    sweep_spec_info,
)

__all__ = [
    "ALGORITHM_KEYS",
    "DEFAULT_LAYOUT_BASE",
    "DISTRIBUTION_FORMS",
    "DISTRIBUTION_KEYS",
    "RANDOM_LAYOUT_KEYS",
    "RANDOM_SAMPLE_KEYS",
    "REQUIRED_SWEEP_KEYS",
    "RESULT_KEYS",
    "SERIES_KEYS",
    "SWEEP_KEYS",
    "AlgorithmEntry",
    "ScenarioEntry",
    "Sweep",
    "SweepError",
    "SweepSummary",
    "load_sweep",
    "parse_sweep",
    "random_layouts",
    "results",
    "run_specs",
    "sweep_spec_info",
]
