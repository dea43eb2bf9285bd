"""The built-in presets: their names, their files as shipped, and reading a preset or a path.

The presets are the TOML files of ``uavqirl/model/scenarios/presets`` (package data); a SCENARIO
argument
is a preset name or a file path (`read_source`).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from uavqirl.model.scenarios.scenario_format import ScenarioError

__all__ = ["PRESET_DESCRIPTIONS", "preset_description", "preset_names", "preset_text",
           "read_source"]

PRESET_DESCRIPTIONS: dict[str, str] = {
    "city-manhattan-32": "Manhattan-like city, 32 x 32 cells, no-fly zone",
    "city-mixed-50": "mixed city, 50 x 50 cells, round no-fly zone",
    "paper-env1": "the paper's Env. 1: five users spread out",
    "paper-env1-thermal": "paper-env1 under thermal noise (-174 dBm/Hz)",
    "paper-env2": "the paper's Env. 2: five users clustered NE",
    "paper-env2-thermal": "paper-env2 under thermal noise (-174 dBm/Hz)",
    "team-city-16": "two UAVs over a 16 x 16 Manhattan-like city",
    "team-paper-env1": "paper-env1 flown by two UAVs, one per diagonal",
    "team3-city-16": "team-city-16 with three UAVs: diagonals",
    "team3-paper-env1": "paper-env1 with three UAVs: both diagonals",
    "team4-city-16": "team-city-16 with four UAVs: diagonals, W to E",
    "team4-paper-env1": "paper-env1 with four UAVs: diagonals, mid-edges",
    "team8-city": "eight UAVs crossing a 24 x 24 street grid",
    "uma-av-env1": "paper-env1 under 3GPP UMa-AV, Rician K = 10 dB",
    "uma-av-env1-sampled": "uma-av-env1 with sampled-fading rewards",
    "urban-env1": "paper-env1 under Al-Hourani urban, P = 0.1 W",
    "urban-env1-rayleigh": "urban-env1 with Rayleigh fading",
    "urban-env1-rayleigh-sampled": "urban-env1-rayleigh, sampled-fading rewards",
}
"""One short line per preset, for ``uavqirl scenario list`` (its lines stay within 100
columns; the files' header comments say more)."""


def preset_names() -> list[str]:
    """Names of the built-in presets."""
    folder = resources.files("uavqirl.model.scenarios") / "presets"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def preset_description(name: str) -> str:
    """A preset's one-line description (`PRESET_DESCRIPTIONS`; "" where it has none)."""
    return PRESET_DESCRIPTIONS.get(name, "")


def preset_text(name: str) -> str:
    """A preset's TOML file, as shipped."""
    if name not in preset_names():
        raise ScenarioError(name, "no such preset (presets: " + ", ".join(preset_names()) + ")")
    path = resources.files("uavqirl.model.scenarios") / "presets" / f"{name}.toml"
    return path.read_text(encoding="utf-8")


def read_source(name_or_path: str) -> tuple[str, str, str]:
    """(text, source label, default name) of a preset name or a file path."""
    path = Path(name_or_path)
    if path.suffix != ".toml" and name_or_path in preset_names():
        return preset_text(name_or_path), f"preset:{name_or_path}", name_or_path
    if not path.is_file():
        hint = "no such file" if not path.exists() else "not a file"
        raise ScenarioError(
            name_or_path,
            f"{hint}, and not a preset (presets: {', '.join(preset_names())})",
        )
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise ScenarioError(name_or_path, f"cannot read: {err}") from None
    return text, str(path), path.stem
