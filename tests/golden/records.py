"""Golden records: seeded results of the package, computed through its command line.

`compute(workdir, part)` runs the command-line tool (``python -m uavqirl``) on fixed, seeded
inputs and returns what it printed or wrote, with the wall-clock times taken out: the exact
optima of both presets, trainings of every learner under both formulations (the per-episode
returns, lengths and arrivals, the greedy rollout), a policy file evaluated, a small sweep
(grids, a random sample, random layouts) read back with ``results --json --series``, and a
small reproduction's tables. Going through the command line keeps the records independent of
the package's module layout, so that a reorganisation of the code is checked against them.

What is exact where (docs/design.md, "Determinism"): the records are written under NumPy's
baseline dispatch (`BASELINE_ENV`) and reproduce bit for bit under it with the NumPy version
that wrote them, on any x86-64 CPU. With NumPy's dispatch free (another CPU's SIMD code for
its transcendental functions) or another NumPy, floats agree within `RTOL` and everything
discrete (actions, cells, arrivals, steps, counts, the hashes of discrete series) exactly; so
long series of floats are recorded as numbers a tolerance can hold (`series`) beside the hash
of their exact text, which only the exact comparison reads.

``python tests/golden/records.py`` rewrites ``records.json`` and ``written_with.json`` beside
this file (under the baseline: it runs itself again with `BASELINE_ENV` if needed). Regenerate
only in a commit that says which behaviour changed on purpose and why. ``python
tests/golden/records.py --test`` runs ``tests/test_golden.py`` under the baseline, where it
must be exact (CI does, after the tests at the machine's own dispatch)."""

from __future__ import annotations

import hashlib
import importlib
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
RECORDS = HERE / "records.json"
POLICIES = HERE / "policies"
SWEEP_DIR = HERE / "sweep-dir"
WRITTEN_WITH = HERE / "written_with.json"

BASELINE_ENV = {"NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4 AVX512_ICL AVX512_SPR"}
"""NumPy's CPU-dispatched SIMD groups (NumPy 2.4's names) switched off: its baseline code only,
the same on every x86-64 CPU. The records are written, and checked bit for bit, under it."""
RTOL = 1e-9
"""Relative tolerance of floats where the records are not exact (another CPU's dispatch, or
another NumPy): a last-bit change of the reward field moved results by at most 6e-15
relative in our measurements; any change of behaviour moves them by far more."""
ATOL = 1e-12
"""Absolute tolerance of floats near zero (returns and rates are >= 1e-3 where not zero)."""

Checks = dict[str, tuple[Any, Any]]

ALGORITHMS = ("qirl", "qirl-grover", "qlearning-egreedy", "qlearning-boltzmann")
FORMULATIONS = ("paper", "arrive")
TRAIN_EPISODES = 300
TRAIN_SEED = 3
# One non-default setting per learner, on the other preset; the rest pinned to the defaults
# the committed policy files were trained with, so that they stay comparable (evaluate) when
# the defaults change.
TRAIN_PARAMS = {
    "qirl": ["k=0.3", "gamma=0.99", "alpha=0.0005"],
    "qirl-grover": ["alpha=0.2", "gamma=1.0"],
    "qlearning-egreedy": ["epsilon_final=0.05", "gamma=0.99", "alpha=0.5"],
    "qlearning-boltzmann": ["tau_initial=2.0", "alpha=0.5", "gamma=0.99"],
}

# The hyperparameters the learners' defaults had when the committed sweep-dir was written are
# pinned, so that it stays the same sweep (and resumes) whatever the defaults are now.
SWEEP = """\
[sweep]
episodes = 150
seeds = [0, 5]
formulations = ["paper", "arrive"]
scenarios = ["paper-env2", {random = 2, users = 4, seed = 11}]
checkpoint_every = 25
threshold = 0.85

[[sweep.algorithm]]
name = "qirl"
grid = {k = [0.05, 0.2], alpha = 0.0005, gamma = 1.0}

[[sweep.algorithm]]
name = "qlearning-egreedy"
[sweep.algorithm.random]
samples = 2
seed = 4
alpha = {low = 0.05, high = 0.5, log = true}
gamma = {choices = [0.99]}
epsilon_final = {choices = [0.3]}

[[sweep.algorithm]]
name = "qlearning-boltzmann"
grid = {alpha = 0.5, gamma = 0.99, tau_initial = 10.0}

[[sweep.algorithm]]
name = "qirl-grover"
grid = {alpha = 0.0005, gamma = 1.0}
"""

LONG = 40
"""Lists longer than this are recorded by summary (see `untimed`)."""
SAMPLES = 9
"""How many evenly spaced values a long series of floats keeps beside its summary."""
TIME_KEYS = frozenset({"wall_s", "compile_s", "date", "elapsed_s", "seconds"})
PARTS = ("plan", "train", "sweep", "reproduce")
"""The records in groups that compute independently (one test each, so they run in parallel)."""


def _cli(*args: str, cwd: Path) -> str:
    env = dict(os.environ, PYTHONHASHSEED="0")
    done = subprocess.run([sys.executable, "-m", "uavqirl", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"uavqirl {' '.join(args)} exited {done.returncode}: {done.stderr}")
    return done.stdout


def _has_float(value: Any) -> bool:
    """Whether a JSON value holds a float anywhere (a computed, CPU-dependent number)."""
    if isinstance(value, float):
        return True
    if isinstance(value, dict):
        return any(_has_float(v) for v in value.values())
    if isinstance(value, list):
        return any(_has_float(v) for v in value)
    return False


def _digest(value: Any) -> str:
    return hashlib.sha256(json.dumps(value, sort_keys=True, default=_plain).encode()).hexdigest()


def series(values: list[float | None]) -> dict[str, Any]:
    """A long series of floats as numbers the comparison can hold to a tolerance (its length,
    sum, extremes and a few evenly spaced values) and the hash of its exact text (compared only
    where the records are exact)."""
    numbers = [v for v in values if v is not None]
    at = sorted({round(i * (len(values) - 1) / (SAMPLES - 1)) for i in range(SAMPLES)})
    return {"len": len(values), "nulls": len(values) - len(numbers),
            "sum": math.fsum(numbers), "min": min(numbers, default=None),
            "max": max(numbers, default=None), "at": [values[i] for i in at],
            "exact_sha256": _digest(values)}


def untimed(value: Any) -> Any:
    """The value with every wall-clock field removed (they differ from run to run), and each
    long list (a per-episode series) by summary: a discrete one (integers, flags, cells) as its
    length and the hash of its JSON text, one of floats as `series`."""
    if isinstance(value, dict):
        return {k: untimed(v) for k, v in value.items() if k not in TIME_KEYS}
    if isinstance(value, list):
        if len(value) > LONG:
            if all(isinstance(v, float | None) for v in value) and _has_float(value):
                return series(value)
            if _has_float(value):
                raise ValueError("a long list mixing floats with other values has no summary")
            return {"len": len(value), "sha256": _digest(value)}
        return [untimed(v) for v in value]
    return value


def _plain(value: Any) -> Any:
    """A NumPy scalar or array as the JSON value of the same numbers."""
    return value.tolist()


def _table(path: Path) -> dict[str, Any]:
    """A Parquet table without wall-clock columns, its rows in a canonical order (sorted by
    every column that holds no computed float): each float column as `series`, every other
    column as the hash of its values."""
    import pandas as pd

    frame = pd.read_parquet(path)
    frame = frame[[c for c in frame.columns if c not in TIME_KEYS]]
    floats = [c for c in frame.columns if pd.api.types.is_float_dtype(frame[c])]
    keys = [c for c in frame.columns if c not in floats
            and all(isinstance(v, str | int | bool) for v in frame[c].tolist())]
    frame = frame.sort_values(keys, kind="mergesort").reset_index(drop=True)
    columns: dict[str, Any] = {}
    for c in frame.columns:
        values = frame[c].astype(object).where(frame[c].notna(), None).tolist()
        values = [_plain(v) if hasattr(v, "tolist") else v for v in values]
        columns[c] = series(values) if c in floats else {"sha256": _digest(values)}
    return {"rows": len(frame), "columns": columns}


def _sweep_rows(results_dir: Path, cwd: Path) -> list[Any]:
    rows = json.loads(_cli("results", str(results_dir), "--json", "--series", cwd=cwd))
    return sorted((untimed(r) for r in rows), key=lambda r: str(r["run_id"]))


def compute(workdir: Path, part: str, keep: bool = False) -> tuple[dict[str, Any], Checks]:
    """The records of one part (see `PARTS`), computed afresh in ``workdir`` (an empty folder),
    and the checks that what earlier code wrote still reads the same: pairs (the fresh record,
    the same computed from the committed policy files or results directory), to compare with
    `differences` as the records are.

    With ``keep``, the policy files and the sweep's results directory are also copied beside
    this file, so that later code is checked to read what this code wrote.
    """
    out: dict[str, Any] = {}
    checks: Checks = {}
    if part == "plan":
        for preset in ("paper-env1", "paper-env2"):
            for objective, formulation in (("return", "paper"), ("return", "arrive"),
                                           ("esutr", "paper")):
                key = f"plan/{preset}/{objective}/{formulation}"
                out[key] = untimed(json.loads(_cli(
                    "plan", preset, "--objective", objective, "--formulation", formulation,
                    "--json", cwd=workdir)))
    elif part == "train":
        _train(workdir, keep, out, checks)
    elif part == "sweep":
        (workdir / "sweep.toml").write_text(SWEEP, encoding="utf-8")
        _cli("sweep", "sweep.toml", "--out", "sweep", "--workers", "2", "--no-progress",
             cwd=workdir)
        out["sweep"] = _sweep_rows(workdir / "sweep", workdir)
        if keep:
            shutil.rmtree(SWEEP_DIR, ignore_errors=True)
            shutil.copytree(workdir / "sweep", SWEEP_DIR)
        # A results directory written by the code that made the records reads the same and
        # resumes.
        shutil.copytree(SWEEP_DIR, workdir / "old-sweep")
        _cli("sweep", "sweep.toml", "--out", "old-sweep", "--resume", "--workers", "2",
             "--no-progress", cwd=workdir)
        checks["sweep/committed_dir"] = (out["sweep"],
                                         _sweep_rows(workdir / "old-sweep", workdir))
    elif part == "reproduce":
        _cli("reproduce", "--seeds", "2", "--episodes", "150", "--out", "reproduce",
             "--workers", "2", "--no-progress", cwd=workdir)
        for table in ("episodes", "checkpoints", "runs", "optima"):
            out[f"reproduce/{table}"] = _table(workdir / "reproduce" / f"{table}.parquet")
    else:
        raise ValueError(f"no part {part!r}: one of {PARTS}")
    return out, checks


def _train(workdir: Path, keep: bool, out: dict[str, Any], checks: Checks) -> None:
    POLICIES.mkdir(exist_ok=True)
    for algorithm in ALGORITHMS:
        for formulation in FORMULATIONS:
            key = f"train/paper-env1/{algorithm}/{formulation}"
            out[key] = untimed(json.loads(_cli(
                "train", "paper-env1", "--algorithm", algorithm, "--formulation", formulation,
                "--episodes", str(TRAIN_EPISODES), "--seed", str(TRAIN_SEED), "--json",
                cwd=workdir)))
        params = [a for p in TRAIN_PARAMS[algorithm] for a in ("--param", p)]
        policy = f"{algorithm}.npz"
        key = f"train/paper-env2/{algorithm}/arrive/params"
        out[key] = untimed(json.loads(_cli(
            "train", "paper-env2", "--algorithm", algorithm, "--formulation", "arrive",
            "--episodes", "200", "--seed", "12", *params, "--save", policy, "--json",
            cwd=workdir)))
        key = f"evaluate/paper-env2/{algorithm}"
        out[key] = untimed(json.loads(_cli(
            "evaluate", policy, "--episodes", "25", "--seed", "2", "--json", cwd=workdir)))
        if keep:
            shutil.copy(workdir / policy, POLICIES / policy)
        # A policy file written by the code that made the records still reads the same.
        checks[f"{key}/committed_file"] = (out[key], untimed(json.loads(_cli(
            "evaluate", str(POLICIES / policy), "--episodes", "25", "--seed", "2", "--json",
            cwd=workdir))))
    _cli("train", "paper-env1", "--algorithm", "qirl", "--formulation", "arrive",
         "--episodes", "120", "--seed", "9", "--save", "resumed.npz", cwd=workdir)
    out["train/paper-env1/qirl/arrive/resumed"] = untimed(json.loads(_cli(
        "train", "paper-env1", "--resume", "resumed.npz", "--episodes", "80", "--json",
        cwd=workdir)))


def part_of(key: str) -> str:
    """The part (see `PARTS`) whose computation gives the record ``key``."""
    head = key.split("/", 1)[0]
    return "train" if head == "evaluate" else head


# How a fresh computation is compared with the records -------------------------------------

def dispatch_at_baseline() -> bool:
    """Whether NumPy runs its baseline code only: none of its CPU-dispatched SIMD groups is
    active (what ``numpy.show_runtime()`` lists as found), as under `BASELINE_ENV`."""
    umath = importlib.import_module("numpy._core._multiarray_umath")
    features: dict[str, bool] = umath.__cpu_features__
    return not any(features.get(f, False) for f in umath.__cpu_dispatch__)


def written_with() -> dict[str, str]:
    """What the committed records were computed with (`WRITTEN_WITH`)."""
    return dict(json.loads(WRITTEN_WITH.read_text(encoding="utf-8")))


def exact_here() -> bool:
    """Whether a fresh computation must reproduce the records bit for bit here: NumPy at its
    baseline dispatch and of the version that wrote them. Elsewhere floats agree within
    `RTOL` (and `ATOL`) and everything discrete exactly."""
    import numpy as np

    return dispatch_at_baseline() and np.__version__ == written_with()["numpy"]


def differences(expected: Any, actual: Any, exact: bool, where: str = "") -> list[str]:
    """Where two records differ, as dotted paths: every value not a float exactly (integers,
    flags, strings, cells, hashes of discrete series), floats exactly when ``exact`` and else
    within a relative `RTOL` (absolute `ATOL` near zero); the hashes of float series' exact
    text (``exact_sha256``) only when ``exact``."""
    if isinstance(expected, dict) and isinstance(actual, dict):
        out = [f"{where}.{k}: missing" for k in expected if k not in actual]
        out += [f"{where}.{k}: unexpected" for k in actual if k not in expected]
        for k in expected:
            if k in actual and (exact or k != "exact_sha256"):
                out += differences(expected[k], actual[k], exact, f"{where}.{k}")
        return out
    if isinstance(expected, list) and isinstance(actual, list) and len(expected) == len(actual):
        return [d for i, (e, a) in enumerate(zip(expected, actual, strict=True))
                for d in differences(e, a, exact, f"{where}[{i}]")]
    if isinstance(expected, float) and isinstance(actual, float) and not exact:
        close = math.isclose(expected, actual, rel_tol=RTOL, abs_tol=ATOL)
        return [] if close else [f"{where}: {expected!r} != {actual!r} (beyond {RTOL:g})"]
    same = type(expected) is type(actual) and expected == actual
    return [] if same else [f"{where}: {expected!r} != {actual!r}"]


def main() -> None:
    """Rewrite records.json (and written_with.json) from the package as it is now, under NumPy's
    baseline dispatch (the script runs itself again with `BASELINE_ENV` if it is not)."""
    if "--test" in sys.argv[1:]:
        # The golden tests held to the records' exactness: NumPy at its baseline dispatch.
        env = dict(os.environ, **BASELINE_ENV, UAVQIRL_GOLDEN_EXACT="1")
        test = str(HERE.parent / "test_golden.py")
        args = [a for a in sys.argv[1:] if a != "--test"]
        sys.exit(subprocess.run([sys.executable, "-m", "pytest", test, *args], env=env,
                                check=False).returncode)
    if not dispatch_at_baseline():
        os.execve(sys.executable, [sys.executable, __file__, *sys.argv[1:]],
                  dict(os.environ, **BASELINE_ENV))
    import numpy as np

    records: dict[str, Any] = {}
    for part in PARTS:
        with tempfile.TemporaryDirectory() as tmp:
            records.update(compute(Path(tmp), part, keep=True)[0])
    RECORDS.write_text(json.dumps(records, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    meta = {"numpy": np.__version__, "dispatch": BASELINE_ENV["NPY_DISABLE_CPU_FEATURES"]}
    WRITTEN_WITH.write_text(json.dumps(meta, indent=1) + "\n", encoding="utf-8")
    print(f"wrote {RECORDS} ({len(records)} records, NumPy {np.__version__} at its baseline)")


if __name__ == "__main__":
    main()
