"""The files of a results directory (docs/sweep.md), by name.

Layout::

    DIR/spec.json        what the directory is for (kind, fingerprint and source of the sweep)
    DIR/state.json       {"generation": g, "finished": bool, "owner": {pid, host, started}}
    DIR/lock             held with flock(2) by the live sweep; holds its owner as JSON
    DIR/writers.lock     held shared by each run writer, exclusively by a takeover (briefly)
    DIR/runs/shard-TOKEN-N.npz   N finished runs, written atomically, tagged with a generation
    DIR/policies/ID.npz  saved policies, where the runs save them
    DIR/damaged/         damaged shards, moved there by a finished ``--resume`` that redid them

`uavqirl.experiments.storage.locks` holds the two locks and the generation,
`uavqirl.experiments.storage.shards` the run files, `uavqirl.experiments.storage.store` the
directory itself.
"""

from __future__ import annotations

SPEC_FILE = "spec.json"
STATE_FILE = "state.json"
LOCK_FILE = "lock"
WRITERS_LOCK_FILE = "writers.lock"
RUNS_DIR = "runs"
POLICIES_DIR = "policies"
DAMAGED_DIR = "damaged"

__all__ = ["DAMAGED_DIR", "LOCK_FILE", "POLICIES_DIR", "RUNS_DIR", "SPEC_FILE", "STATE_FILE",
           "WRITERS_LOCK_FILE"]
