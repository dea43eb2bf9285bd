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
  ``city-mixed-50`` (buildings, no-fly zones, LoS from the map), with ten times the episodes
  by default (the grids have 10 to 25 times the paper's cells).

- ``deep``: PPO and double DQN (`uavqirl.agents.deep`, both observations) beside QiRL and
  the two Q-learners on ``paper-env1``, ``paper-env2`` and ``city-manhattan-32``, at equal
  env-step budgets per run (`uavqirl.studies.budgets`); it needs the ``deep`` extra.

- ``multi``: teams of two, three and four UAVs (`uavqirl.agents.team`: independent QiRL,
  epsilon-greedy and Boltzmann learners on the team reward) on the paper's Env. 1
  (``team-paper-env1``, ``team3-paper-env1``, ``team4-paper-env1``) and on a small street grid
  (``team-city-16``, ``team3-city-16``, ``team4-city-16``); teams of two measured against the
  exact team optimum, larger ones against the lower bound of the certified interval.

An unknown name is refused with a one-line `SuiteError` naming ``--suite`` and the value.

`resolve_scenario` turns a reproduction's scenario (a preset name, a file or a `Scenario`) into
a `ScenarioSource`: the scenario with where it came from and the text the results record.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from uavqirl.model.scenarios.scenario import Scenario, preset_names, preset_text


class SuiteError(ValueError):
    """An unknown suite: one line naming ``--suite`` and the value."""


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
    """States no budget: the report says what ran (episodes, checkpoints) from the tables."""
    twins: tuple[tuple[str, str], ...] = ()
    """(scenario, its paper-world twin) pairs the report compares side by side."""
    episodes: int | None = None
    """Episodes per run unless ``--episodes`` says otherwise (None: the reproduction's 2000)."""
    quick_episodes: int | None = None
    """Episodes per run under ``--quick`` (None: the reproduction's quick number)."""
    checkpoint_every: int | None = None
    """Episodes between greedy measurements unless ``--checkpoint-every`` says (None: 10)."""
    algorithms: tuple[str, ...] | None = None
    """The learners it runs (None: the reproduction's default, the built-in four)."""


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
        "line of sight decided by the buildings (los = map), thermal noise, ten users (twenty on "
        "the 50 x 50 map) in free "
        "cells. Moves into buildings taller than the UAV and into no-fly zones rebound; the "
        "arrive formulation's slack counts the breadth-first distance through free cells.",
        episodes=20000, quick_episodes=2000, checkpoint_every=100),
    "multi": Suite(
        "multi",
        ("team-paper-env1", "team-city-16", "team3-paper-env1", "team3-city-16",
         "team4-paper-env1", "team4-city-16"),
        "results/reproduce-multi",
        "Suite `multi`: teams of two, three and four UAVs. team-paper-env1 is the paper's Env. 1 "
        "flown by two UAVs (UAV 0 as the paper's one, from (10, 190) to (190, 10); UAV 1 from "
        "(190, 190) to (10, 10)); team3-paper-env1 adds a UAV from (10, 10) to (190, 190) and "
        "team4-paper-env1 another from (10, 110) to (190, 90). team-city-16 is a 16 x 16 street "
        "grid (20 m cells, 80 m buildings above UAVs at 60 m, a no-fly zone in the centre, "
        "Al-Hourani urban with LoS from the map, six users), UAV 0 flying from the south-west "
        "corner to the north-east one and UAV 1 the other way; team3-city-16 adds a UAV from "
        "the south-east corner to the north-west one and team4-city-16 another from the west "
        "edge to the east edge. Each UAV learns its own table (QiRL, or Q-learning with "
        "epsilon-greedy or Boltzmann exploration) over its own state from the team reward; a "
        "move into a cell another UAV takes or holds rebounds; each user is served by the "
        "serving UAV that gives it the highest expected rate. For two UAVs quality is the "
        "greedy team return over the exact team optimum (dynamic programming over the joint "
        "state), under both formulations, 0 where a greedy UAV fails; the claims' learners are "
        "the team's, judged on these settings only. Three or four UAVs have no exact optimum: "
        "their greedy team return is measured over the lower bound (the best-response plan's "
        "team return), with the gap of the certified interval on the optimum beside it, and "
        "they are not judged.",
        episodes=2000, quick_episodes=300, checkpoint_every=10,
        algorithms=("qirl", "qlearning-egreedy", "qlearning-boltzmann")),
    "deep": Suite(
        "deep",
        ("paper-env1", "paper-env2", "city-manhattan-32"),
        "results/reproduce-deep",
        "Suite `deep`: deep RL beside the paper's learners. PPO and double DQN (rejax, JAX; "
        "each on the one-hot tabular state with the time left, and on a map-centred view: "
        "channels for the normalised rate field, blocked cells, the destination and the own "
        "position, with the time left) beside QiRL and the two Q-learning baselines, on the "
        "paper's two layouts and the 32 x 32 street map city-manhattan-32, under both "
        "formulations. Every learner gets the same env steps per run: a deep run's budget "
        "in env steps is set from the tabular runs of its setting (section \"Cost to the "
        "threshold\" states the rule and the figures).",
        episodes=300, quick_episodes=100, checkpoint_every=10,
        algorithms=("qirl", "qlearning-egreedy", "qlearning-boltzmann", "ppo", "ppo-view",
                    "dqn", "dqn-view")),
}
"""Every available suite, by name."""


def get_suite(name: str) -> Suite:
    """The suite ``name`` (`SuiteError` for an unknown one)."""
    if name in SUITES:
        return SUITES[name]
    raise SuiteError(f"--suite {name!r}: unknown suite (available: {', '.join(SUITES)})"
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
