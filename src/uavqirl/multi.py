"""Several UAVs: the PettingZoo environment, the team's joint step and its exact optimum.

``uavqirl.multi.parallel_env(scenario=..., formulation=...)`` makes a PettingZoo
``ParallelEnv`` (`uavqirl.model.teams.team_env.TeamUplinkEnv`) of the scenario's UAVs (a scenario
whose ``uav.start_m`` and ``uav.destination_m`` are lists of pairs, docs/scenario.md); the
code lives beside the single-UAV environment in `uavqirl.model` and this module re-exports it.
docs/multi.md states the rules.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from uavqirl.model.planners.team_planning import TeamPlan, plan_team
from uavqirl.model.teams.team import TeamModel, build_team_model, team_step
from uavqirl.model.teams.team_env import OBSERVATIONS, TeamUplinkEnv

if TYPE_CHECKING:
    from uavqirl.agents.team import TeamTraining
    from uavqirl.model.scenarios.scenario import Scenario

__all__ = ["OBSERVATIONS", "TeamModel", "TeamPlan", "TeamUplinkEnv", "build_team_model",
           "parallel_env", "plan_team", "team_step", "train"]


def parallel_env(scenario: str | Path | Scenario = "paper-env1", formulation: str | None = None,
                 render_mode: str | None = None, observation: str = "own") -> TeamUplinkEnv:
    """A PettingZoo ``ParallelEnv`` of the scenario's UAVs (`TeamUplinkEnv`).

    ``scenario``: a preset name, a TOML path or a `uavqirl.Scenario` (one UAV or several);
    ``formulation``: ``"paper"`` or ``"arrive"`` (None: the scenario's ``[mdp]``);
    ``render_mode``: None, ``"ansi"`` or ``"rgb_array"``; ``observation``: ``"own"`` or
    ``"others"`` (see `TeamUplinkEnv`).
    """
    return TeamUplinkEnv(scenario, formulation, render_mode, observation)



def train(scenario: str | Path | Scenario, algorithm: str = "qirl", seed: int = 0,
          episodes: int = 2000, formulation: str | None = None, observation: str = "own",
          every: int = 50, **options: Any) -> TeamTraining:
    """Train a team of independent learners (`uavqirl.agents.team.train_team`) for one seed.

    Returns a `uavqirl.agents.team.TeamTraining`: the episodes' team returns and joint steps,
    the checkpoints and their team qualities against the exact team optimum (two UAVs).
    """
    from uavqirl.agents.team import train_team

    return train_team(scenario, algorithm, seed, episodes, formulation, observation, every,
                      **options)
