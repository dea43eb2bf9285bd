"""The lock file (constraints.txt) pins what the package and its tools need, inside the ranges
pyproject.toml gives users, and every install of the Makefile reads it."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).resolve().parent.parent


def _locked() -> dict[str, Version]:
    pins: dict[str, Version] = {}
    for line in (ROOT / "constraints.txt").read_text(encoding="utf-8").splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, _, version = line.partition("==")
            assert version, f"constraints.txt: {line!r} is not an exact pin"
            pins[canonicalize_name(name)] = Version(version)
    return pins


def _requirements() -> dict[str, list[Requirement]]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    groups = {"": project["dependencies"], **project["optional-dependencies"]}
    return {g: [Requirement(r) for r in reqs] for g, reqs in groups.items()}


def test_every_requirement_is_locked_within_its_range() -> None:
    locked = _locked()
    for group, requirements in _requirements().items():
        for req in requirements:
            name = canonicalize_name(req.name)
            assert name in locked, f"{req} ({group or 'dependencies'}) is not in constraints.txt"
            assert req.specifier.contains(locked[name]), (str(req), str(locked[name]))


def test_the_tools_ci_runs_are_pinned_exactly_to_the_locked_versions() -> None:
    locked = _locked()
    dev = {canonicalize_name(r.name): r for r in _requirements()["dev"]}
    for tool in ("pytest", "pytest-xdist", "ruff", "mypy"):
        (spec,) = dev[tool].specifier
        assert spec.operator == "==", f"{tool} must be pinned exactly in the dev extra"
        assert Version(spec.version) == locked[tool], tool


def test_the_lock_covers_what_later_work_pins() -> None:
    locked = _locked()
    for name in ("optuna", "jax", "jaxlib", "flax", "optax", "rejax", "gymnax"):
        assert name in locked, name
    assert locked["rejax"] == Version("0.1.3")
    assert locked["gymnax"] == Version("0.0.9")
    assert Version("4") <= locked["optuna"] < Version("6")


def test_every_install_of_the_makefile_reads_the_lock() -> None:
    makefile = (ROOT / "Makefile").read_text(encoding="utf-8")
    installs = [line for line in makefile.splitlines()
                if re.search(r"pip install", line) and "--upgrade pip" not in line
                and ".lock-venv" not in line]
    assert installs, "no install in the Makefile"
    assert all("--constraint constraints.txt" in line for line in installs), installs
    assert re.search(r"^\t\$\(INSTALL\) -e", makefile, re.M)
