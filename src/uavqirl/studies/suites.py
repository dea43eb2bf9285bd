"""The suites of `uavqirl reproduce`: which worlds a reproduction runs the learners in.

- ``paper``: the paper's world, ``paper-env1`` and ``paper-env2`` (unit noise, free space);
  the default, and exactly the reproduction of the paper's Fig. 3.
- ``realistic``: the paper's world beside the same learners and formulations on the paper's
  layouts with thermal noise only (``paper-env1-thermal``, ``paper-env2-thermal``: -174 dBm/Hz,
  no noise figure, P = 1 W, free space) and on the realistic radio presets ``urban-env1``
  (Al-Hourani urban),
  ``urban-env1-rayleigh`` (the same with Rayleigh fading, LoS states averaged after the rate)
  and ``uma-av-env1`` (3GPP UMa-AV, Rician), each with expected-fading rewards, and the last
  two again with rewards drawn from the fading each step (``urban-env1-rayleigh-sampled``,
  ``uma-av-env1-sampled``: the same expected field, so the same optima).

- ``city``: the learners over the generated city maps ``city-manhattan-32`` and
  ``city-mixed-50`` (buildings, no-fly zones, LoS from the map), with ten times the episodes.

``multi`` is named as a suite to come and refused, like any other unknown name, with a one-line
`SuiteError` naming ``--suite`` and the value.

`resolve_scenario` turns a reproduction's scenario (a preset name, a file or a `Scenario`) into
a `ScenarioSource`: the scenario with where it came from and the text the results record.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from uavqirl.model.scenario import Scenario, preset_names, preset_text


class SuiteError(ValueError):
    """An unknown (or not yet available) suite: one line naming ``--suite`` and the value."""


@dataclass(frozen=True)
class Suite:
    """A suite: its name, its scenarios (preset names, in order), default folder and note.

    ``note``: what the report's introduction says about the suite ("" for the paper's);
    ``twins``: which paper-world scenario each scenario is compared with in the report
    (section "Beside the paper's world"; both are among ``scenarios``).
    """

    name: str
    scenarios: tuple[str, ...]
    out: str
    note: str
    twins: tuple[tuple[str, str], ...] = ()
    """(scenario, its paper-world twin) pairs the report compares side by side."""
    episodes: int | None = None
    """Episodes per run unless ``--episodes`` says otherwise (None: the reproduction's 2000)."""
    quick_episodes: int | None = None
    """Episodes per run under ``--quick`` (None: the reproduction's quick number)."""
    checkpoint_every: int | None = None
    """Episodes between greedy measurements unless ``--checkpoint-every`` says (None: 10)."""


DEFAULT_SUITE = "paper"
SUITES: dict[str, Suite] = {
    "paper": Suite("paper", ("paper-env1", "paper-env2"), "results/reproduce", ""),
    "realistic": Suite(
        "realistic",
        ("paper-env1", "paper-env2", "paper-env1-thermal", "paper-env2-thermal", "urban-env1",
         "urban-env1-rayleigh", "urban-env1-rayleigh-sampled", "uma-av-env1",
         "uma-av-env1-sampled"),
        "results/reproduce-realistic",
        "Suite `realistic`: the paper's world (paper-env1, paper-env2) beside its layouts with "
        "thermal noise only (paper-env1-thermal, "
        "paper-env2-thermal: -174 dBm/Hz, P = 1 W, free space) and the realistic radio presets "
        "urban-env1 (Al-Hourani urban), urban-env1-rayleigh (the same with Rayleigh fading) "
        "and uma-av-env1 (3GPP UMa-AV, Rician fading K = 10 dB), whose rewards are the "
        "expected rates; urban-env1-rayleigh-sampled and uma-av-env1-sampled are the last two "
        "with rewards drawn from the fading each step (the same expected field and optima; "
        "quality and checkpoints use the expected field).",
        twins=(("paper-env1-thermal", "paper-env1"), ("paper-env2-thermal", "paper-env2"),
               ("urban-env1", "paper-env1"), ("urban-env1-rayleigh", "paper-env1"),
               ("urban-env1-rayleigh-sampled", "paper-env1"), ("uma-av-env1", "paper-env1"),
               ("uma-av-env1-sampled", "paper-env1"))),
    "city": Suite(
        "city",
        ("city-manhattan-32", "city-mixed-50"),
        "results/reproduce-city",
        "Suite `city`: the learners over our two generated city maps, city-manhattan-32 (32 x "
        "32 cells, the UAV at 60 m below 80 m buildings: it flies the streets) and "
        "city-mixed-50 (50 x 50 cells, 40 m buildings it flies over), Al-Hourani urban with the "
        "line of sight decided by the buildings (los = map), thermal noise, ten users in free "
        "cells. Moves into buildings taller than the UAV and into no-fly zones rebound; the "
        "arrive formulation's slack counts the breadth-first distance through free cells. Runs "
        "are 20000 episodes (ten times the paper's: the grids have 10 to 25 times its cells), "
        "the greedy policy measured every 100.",
        episodes=20000, quick_episodes=2000, checkpoint_every=100),
}
"""Every available suite, by name."""
NOT_YET: tuple[str, ...] = ("multi",)
"""Suites named but not available yet."""


def get_suite(name: str) -> Suite:
    """The suite ``name`` (`SuiteError` for an unknown or not yet available one)."""
    if name in SUITES:
        return SUITES[name]
    later = f"; {', '.join(NOT_YET)} are not available yet" if NOT_YET else ""
    if name in NOT_YET:
        raise SuiteError(f"--suite {name}: not available yet (available: "
                         f"{', '.join(SUITES)})")
    raise SuiteError(f"--suite {name!r}: unknown suite (available: {', '.join(SUITES)}{later})"
                     .replace("\n", "\\n"))


ScenarioRef = str | Path | Scenario
"""A scenario of a reproduction: a preset name, a TOML file path or a `Scenario`."""


@dataclass(frozen=True)
class ScenarioSource:
    """A scenario of a reproduction and where it came from.

    ``source`` is ``preset:NAME``, the file's absolute path, or ``<memory>`` for a `Scenario`
    object; ``path`` the file's absolute path (None for a preset or an object); ``text`` the
    TOML the reproduction records (the preset's or the file's own text, comments included, when
    it loads back to the same scenario; else `Scenario.to_toml`).
    """

    scenario: Scenario
    source: str
    path: str | None
    text: str


def resolve_scenario(ref: ScenarioRef) -> ScenarioSource:
    """The scenario of a preset name, a file path or a `Scenario`, with its source and text."""
    if isinstance(ref, Scenario):
        return ScenarioSource(ref, "<memory>", None, ref.to_toml())
    name = str(ref)
    scenario = Scenario.load(name)
    if Path(name).suffix != ".toml" and name in preset_names():
        source, path, text = f"preset:{name}", None, preset_text(name)
    else:
        resolved = Path(name).resolve()
        source = path = str(resolved)
        text = resolved.read_text(encoding="utf-8")
    try:
        same = Scenario.from_toml(text, default_name=scenario.name) == scenario
    except ValueError:
        same = False
    return ScenarioSource(scenario, source, path, text if same else scenario.to_toml())
