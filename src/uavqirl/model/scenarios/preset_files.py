"""The built-in presets: their names, their files as shipped, and reading a preset or a path.

The presets are the TOML files of ``uavqirl/model/scenarios/presets`` (package data); a SCENARIO
argument
is a preset name or a file path (`read_source`).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from uavqirl.model.scenarios.scenario_format import ScenarioError

__all__ = ["preset_names", "preset_text", "read_source"]


def preset_names() -> list[str]:
    """Names of the built-in presets."""
    folder = resources.files("uavqirl.model.scenarios") / "presets"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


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
