"""Golden records: seeded results of the package, computed through its command line.

`compute(workdir)` runs the command-line tool (``python -m uavqirl``) on fixed, seeded inputs
and returns what it printed or wrote, with the wall-clock times taken out: the exact optima of
both presets, trainings of every learner under both formulations (the per-episode returns,
lengths and arrivals, the greedy rollout), a policy file evaluated, a small sweep (grids, a
random sample, random layouts) read back with ``results --json --series``, and a small
reproduction's tables. Going through the command line keeps the records independent of the
package's module layout, so that a reorganisation of the code is checked against them.

``python tests/golden/records.py`` rewrites ``records.json`` beside this file. Regenerate only
in a commit that says which behaviour changed on purpose and why; ``tests/test_golden.py``
compares a fresh computation with the committed records, bit for bit.
"""

from __future__ import annotations

import hashlib
import json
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
"""Lists longer than this are recorded by digest."""
TIME_KEYS = frozenset({"wall_s", "compile_s", "date", "elapsed_s", "seconds"})


def _cli(*args: str, cwd: Path) -> str:
    env = dict(os.environ, PYTHONHASHSEED="0")
    done = subprocess.run([sys.executable, "-m", "uavqirl", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"uavqirl {' '.join(args)} exited {done.returncode}: {done.stderr}")
    return done.stdout


def _untimed(value: Any) -> Any:
    """The value with every wall-clock field removed (they differ from run to run), and each
    long list (a per-episode series) as its length, sum and hash (its exact JSON text's)."""
    if isinstance(value, dict):
        return {k: _untimed(v) for k, v in value.items() if k not in TIME_KEYS}
    if isinstance(value, list):
        if len(value) > LONG:
            text = json.dumps(value, sort_keys=True)
            numbers = [v for v in value if isinstance(v, int | float)]
            return {"len": len(value), "sum": sum(numbers) if numbers else None,
                    "sha256": hashlib.sha256(text.encode()).hexdigest()}
        return [_untimed(v) for v in value]
    return value


def _plain(value: Any) -> Any:
    """A NumPy scalar or array as the JSON value of the same numbers."""
    return value.tolist()


def _table(path: Path) -> dict[str, Any]:
    """A Parquet table's rows in a canonical order, without wall-clock columns, and their hash."""
    import pandas as pd

    frame = pd.read_parquet(path)
    frame = frame[[c for c in frame.columns if c not in TIME_KEYS]]
    frame = frame.sort_values(list(frame.columns[:5])).reset_index(drop=True)
    rows = frame.astype(object).where(frame.notna(), None).to_dict("records")
    text = json.dumps(rows, sort_keys=True, default=_plain)
    return {"rows": len(rows), "columns": list(frame.columns),
            "sha256": hashlib.sha256(text.encode()).hexdigest()}


def _sweep_rows(results_dir: Path, cwd: Path) -> list[Any]:
    rows = json.loads(_cli("results", str(results_dir), "--json", "--series", cwd=cwd))
    return sorted((_untimed(r) for r in rows), key=lambda r: json.dumps(r, sort_keys=True))


def compute(workdir: Path, keep: bool = False) -> dict[str, Any]:
    """Every record, computed afresh in ``workdir`` (an empty folder).

    With ``keep``, the policy files and the sweep's results directory are also copied beside
    this file, so that later code is checked to read what this code wrote.
    """
    POLICIES.mkdir(exist_ok=True)
    out: dict[str, Any] = {}
    for preset in ("paper-env1", "paper-env2"):
        for objective, formulation in (("return", "paper"), ("return", "arrive"),
                                       ("esutr", "paper")):
            key = f"plan/{preset}/{objective}/{formulation}"
            out[key] = json.loads(_cli("plan", preset, "--objective", objective,
                                       "--formulation", formulation, "--json", cwd=workdir))
    for algorithm in ALGORITHMS:
        for formulation in FORMULATIONS:
            key = f"train/paper-env1/{algorithm}/{formulation}"
            out[key] = _untimed(json.loads(_cli(
                "train", "paper-env1", "--algorithm", algorithm, "--formulation", formulation,
                "--episodes", str(TRAIN_EPISODES), "--seed", str(TRAIN_SEED), "--json",
                cwd=workdir)))
        params = [a for p in TRAIN_PARAMS[algorithm] for a in ("--param", p)]
        policy = f"{algorithm}.npz"
        key = f"train/paper-env2/{algorithm}/arrive/params"
        out[key] = _untimed(json.loads(_cli(
            "train", "paper-env2", "--algorithm", algorithm, "--formulation", "arrive",
            "--episodes", "200", "--seed", "12", *params, "--save", policy, "--json",
            cwd=workdir)))
        out[f"evaluate/paper-env2/{algorithm}"] = _untimed(json.loads(_cli(
            "evaluate", policy, "--episodes", "25", "--seed", "2", "--json", cwd=workdir)))
        if keep:
            shutil.copy(workdir / policy, POLICIES / policy)
        # A policy file written by the code that made the records still reads the same.
        out[f"evaluate/paper-env2/{algorithm}"]["committed_file_agrees"] = _untimed(json.loads(
            _cli("evaluate", str(POLICIES / policy), "--episodes", "25", "--seed", "2",
                 "--json", cwd=workdir))) == out[f"evaluate/paper-env2/{algorithm}"]
    _cli("train", "paper-env1", "--algorithm", "qirl", "--formulation", "arrive",
         "--episodes", "120", "--seed", "9", "--save", "resumed.npz", cwd=workdir)
    out["train/paper-env1/qirl/arrive/resumed"] = _untimed(json.loads(_cli(
        "train", "paper-env1", "--resume", "resumed.npz", "--episodes", "80", "--json",
        cwd=workdir)))
    (workdir / "sweep.toml").write_text(SWEEP, encoding="utf-8")
    _cli("sweep", "sweep.toml", "--out", "sweep", "--workers", "2", "--no-progress", cwd=workdir)
    out["sweep"] = _sweep_rows(workdir / "sweep", workdir)
    if keep:
        shutil.rmtree(SWEEP_DIR, ignore_errors=True)
        shutil.copytree(workdir / "sweep", SWEEP_DIR)
    # A results directory written by the code that made the records reads the same and resumes.
    shutil.copytree(SWEEP_DIR, workdir / "old-sweep")
    _cli("sweep", "sweep.toml", "--out", "old-sweep", "--resume", "--workers", "2",
         "--no-progress", cwd=workdir)
    out["sweep/committed_dir_agrees"] = _sweep_rows(workdir / "old-sweep", workdir) == out["sweep"]
    _cli("reproduce", "--seeds", "2", "--episodes", "150", "--out", "reproduce",
         "--workers", "2", "--no-progress", cwd=workdir)
    for table in ("episodes", "checkpoints", "runs", "optima"):
        out[f"reproduce/{table}"] = _table(workdir / "reproduce" / f"{table}.parquet")
    return out


def main() -> None:
    """Rewrite records.json from the package as it is now."""
    with tempfile.TemporaryDirectory() as tmp:
        records = compute(Path(tmp), keep=True)
    RECORDS.write_text(json.dumps(records, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    print(f"wrote {RECORDS} ({len(records)} records)")


if __name__ == "__main__":
    main()
