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
    "city-manhattan-32": "a Manhattan-like city on 32 x 32 cells of 20 m: blocks, streets, "
                         "parks, a central no-fly zone",
    "city-mixed-50": "a mixed urban city on 50 x 50 cells of 20 m: districts, lots, a park, a "
                     "round no-fly zone",
    "paper-env1": "the paper's Env. 1: five users spread over the area, unit noise, free space",
    "paper-env1-thermal": "paper-env1 with thermal noise (-174 dBm/Hz) in place of the unit "
                          "noise",
    "paper-env2": "the paper's Env. 2: five users clustered north-east of the centre",
    "paper-env2-thermal": "paper-env2 with thermal noise (-174 dBm/Hz) in place of the unit "
                          "noise",
    "team-city-16": "two UAVs over a small Manhattan-like city on 16 x 16 cells of 20 m",
    "team-paper-env1": "paper-env1 flown by two UAVs, one along each diagonal",
    "uma-av-env1": "paper-env1's layout under the 3GPP UMa-AV channel, Rician fading (K = 10 "
                   "dB), thermal noise",
    "uma-av-env1-sampled": "uma-av-env1 with sampled-fading rewards",
    "urban-env1": "paper-env1's layout under the Al-Hourani urban channel, thermal noise, "
                  "P = 0.1 W",
    "urban-env1-rayleigh": "urban-env1 with Rayleigh fading, LoS states averaged after the rate",
    "urban-env1-rayleigh-sampled": "urban-env1-rayleigh with sampled-fading rewards",
}
"""One line per preset, for ``uavqirl scenario list`` (the files' header comments say more)."""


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
