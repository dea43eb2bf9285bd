"""examples/: the scripts compile and show their help everywhere; the Stable-Baselines3 example
trains and scores itself where SB3 is installed (it is not a dependency: docs/deep.md)."""

from __future__ import annotations

import os
import py_compile
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SB3_EXAMPLE = ROOT / "examples" / "sb3_ppo.py"
QUALITY = re.compile(r"^quality: (\S+)$", re.MULTILINE)


# --help, then which of the heavy modules the script had imported by the time argparse exited.
HELP_IMPORTS = f"""
import runpy, sys
sys.argv = [{str(SB3_EXAMPLE)!r}, "--help"]
try:
    runpy.run_path(sys.argv[0], run_name="__main__")
finally:
    print("imported:", sorted(m for m in ("stable_baselines3", "torch") if m in sys.modules))
"""


def _run(*args: str, timeout: float) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src"), env.get("PYTHONPATH", "")])
    return subprocess.run([sys.executable, *args], capture_output=True, text=True,
                          timeout=timeout, env=env, check=False)


def test_the_sb3_example_compiles(tmp_path: Path) -> None:
    py_compile.compile(str(SB3_EXAMPLE), cfile=str(tmp_path / "sb3_ppo.pyc"), doraise=True)


def test_the_sb3_example_shows_its_help_without_importing_sb3() -> None:
    done = _run("-c", HELP_IMPORTS, timeout=120)
    assert done.returncode == 0, done.stderr
    for option in ("--scenario", "--formulation", "--timesteps", "--seed"):
        assert option in done.stdout
    assert "imported: []" in done.stdout  # SB3 and torch only once main() trains


@pytest.mark.slow
def test_the_sb3_example_trains_and_never_beats_the_optimum() -> None:
    pytest.importorskip(
        "stable_baselines3",
        reason="Stable-Baselines3 is not installed (not a uavqirl dependency): pip install "
               "torch==2.13.0 stable-baselines3 (CPU torch first; docs/deep.md)")
    done = _run(str(SB3_EXAMPLE), "--timesteps", "2048", "--seed", "0", timeout=600)
    assert done.returncode == 0, done.stderr
    found = QUALITY.findall(done.stdout)
    assert len(found) == 1, done.stdout
    quality = float(found[0])  # a greedy return can never exceed the exact optimum
    assert -float("inf") <= quality <= 1 + 1e-9, done.stdout
