"""One trial of a tune: every run of a setting, trained side by side, checkpoint group by group.

A trial is all its runs: every scenario x formulation x seed, each run exactly the run
``uavqirl train`` gives for the same scenario, learner, seed, hyperparameters and formulation
(`uavqirl.agents.training.new_agent`, then `Agent.learn_checkpointed` in chunks, which is
bitwise one call). The runs are **interleaved by checkpoint group**: the episodes are cut into
``rungs`` equal groups (each a whole number of checkpoint intervals); every run plays the first
group, then the objective of the quality at the group's last checkpoint
(`uavqirl.studies.tuning.objective.objective`) is reported to the pruner, then every run plays
the second group, and so on. A pruned trial stops at the end of a group, having played the same
number of episodes in every run.

A **deep learner**'s trial (`uavqirl.agents.deep`) trains each setting's seeds vmapped in one
compiled call (`uavqirl.agents.training.train_many`, exactly what ``uavqirl train`` and the
sweeps give), setting after setting; its groups' values are computed from the runs'
checkpoints once the trial has trained, and it is never pruned (its cost is spent by then).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from uavqirl.agents import Agent, get_algorithm, is_deep
from uavqirl.agents.training import checkpoint_dicts, new_agent, train_many, warm_up
from uavqirl.model.arrays import FloatArray
from uavqirl.model.limits import agent_bytes, check_memory
from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.studies.tuning.objective import RunScore, objective, run_score, speed

__all__ = ["Runs", "TrialOutcome", "run_setting", "rung_ends"]


@dataclass(frozen=True)
class Runs:
    """What every trial of a study runs: scenarios x formulations x seeds, episodes each."""

    scenarios: tuple[Scenario, ...]
    formulations: tuple[str, ...]
    seeds: tuple[int, ...]
    episodes: int
    checkpoint_every: int
    rungs: int

    @property
    def count(self) -> int:
        """Runs per trial."""
        return len(self.scenarios) * len(self.formulations) * len(self.seeds)

    def with_seeds(self, seeds: Sequence[int]) -> Runs:
        """The same runs on other seeds (the held-back check)."""
        return Runs(self.scenarios, self.formulations, tuple(seeds), self.episodes,
                    self.checkpoint_every, self.rungs)

    def with_scenarios(self, scenarios: Sequence[Scenario]) -> Runs:
        """The same runs on other scenarios (``--holdout``)."""
        return Runs(tuple(scenarios), self.formulations, self.seeds, self.episodes,
                    self.checkpoint_every, self.rungs)


@dataclass
class TrialOutcome:
    """A trial's result: its objective and speed, its runs' scores, what it played and when."""

    objective: float
    speed: float
    runs: list[RunScore]
    episodes_played: int
    train_s: float
    pruned: bool = False
    intermediate: list[tuple[int, float]] = field(default_factory=list)
    details: list[Any] = field(default_factory=list)
    """What ``describe`` said of each run (in the runs' order), when given."""


def rung_ends(episodes: int, every: int, rungs: int) -> list[int]:
    """The episode counts at which the trial's groups end: whole checkpoint intervals, last E."""
    intervals = max(1, episodes // every)
    out = sorted({min(episodes, every * max(1, round(intervals * (i + 1) / rungs)))
                  for i in range(rungs)} | {episodes})
    return out


Report = Callable[[int, float], bool]
"""Called after each group with (episodes done, objective so far); True: prune the trial."""
Describe = Callable[[Scenario, str, int, list[dict[str, Any]], FloatArray], Any]
"""Called per run at the end with (scenario, formulation, seed, checkpoints, episode returns)."""


def run_setting(algorithm: str, params: Mapping[str, Any], runs: Runs,
                report: Report | None = None, describe: Describe | None = None
                ) -> TrialOutcome:
    """Train every run of ``runs`` with ``params`` (full hyperparameters) and score them.

    ``report`` (the pruner) is called after each group but the last; when it answers True the
    runs stop there and the outcome is marked ``pruned`` (scored at that group's checkpoint).
    ``describe`` (for callers that keep more of each run than its score, such as
    ``benchmarks/tuning.py``) gets each run's checkpoints and episode returns at the end.
    """
    if is_deep(algorithm):
        return _run_deep(algorithm, params, runs, describe)
    cls = get_algorithm(algorithm)
    keys = [(sc, f, s) for sc in runs.scenarios for f in runs.formulations for s in runs.seeds]
    agents: list[Agent] = []
    for sc, f, s in keys:
        agent = new_agent(sc, algorithm, s, params, f, episodes=runs.episodes,
                          checkpoint_every=runs.checkpoint_every)
        if not agents:  # the tables of all runs live together: check them together
            check_memory(len(keys) * agent_bytes(sc.n_cells, agent.model.n_states),
                         f"{sc.name}: {len(keys)} runs per trial",
                         "a trial's learners, trained side by side")
        agents.append(agent)
    for agent in {(type(a), a.model): a for a in agents}.values():
        warm_up(cls, agent.model)
    checkpoints: list[list[dict[str, Any]]] = [[] for _ in keys]
    returns: list[list[FloatArray]] = [[] for _ in keys]
    done, train_s, pruned = 0, 0.0, False
    intermediate: list[tuple[int, float]] = []
    ends = rung_ends(runs.episodes, runs.checkpoint_every, runs.rungs)
    for end in ends:
        start = time.perf_counter()
        for i, agent in enumerate(agents):
            step = agent.learn_checkpointed(end - done, runs.checkpoint_every)
            checkpoints[i] += checkpoint_dicts(agent.model, step.checkpoints)
            if describe is not None:
                returns[i].append(step.stats.returns)
        train_s += time.perf_counter() - start
        done = end
        scores = [run_score(sc.name, f, s, cps) for (sc, f, s), cps in zip(keys, checkpoints,
                                                                           strict=True)]
        value = objective(scores)
        intermediate.append((done, value))
        if end != ends[-1] and report is not None and report(done, value):
            pruned = True
            break
    details = [] if describe is None else [
        describe(sc, f, s, cps, np.concatenate(r)) for (sc, f, s), cps, r
        in zip(keys, checkpoints, returns, strict=True)]
    return TrialOutcome(objective=value, speed=speed(scores), runs=scores,
                        episodes_played=done * len(keys), train_s=train_s, pruned=pruned,
                        intermediate=intermediate, details=details)


def _run_deep(algorithm: str, params: Mapping[str, Any], runs: Runs,
              describe: Describe | None) -> TrialOutcome:
    """A deep learner's trial: each setting's seeds in one compiled call, never pruned.

    ``train_s`` is the calls' time with their compiles (a deep learner compiles per set of
    hyperparameters, so each trial pays its own); the groups' values (``intermediate``) come
    from the checkpoints at each group's end.
    """
    keys: list[tuple[Scenario, str, int]] = []
    checkpoints: list[list[dict[str, Any]]] = []
    returns: list[FloatArray] = []
    train_s = 0.0
    for sc in runs.scenarios:
        for f in runs.formulations:
            results = train_many(sc, algorithm, runs.episodes, list(runs.seeds), params, f,
                                 runs.checkpoint_every, greedy_trajectory=False)
            train_s += sum(r.wall_s for r, _ in results) + results[0][0].compile_s
            for s, (r, _cells) in zip(runs.seeds, results, strict=True):
                keys.append((sc, f, s))
                checkpoints.append(r.checkpoints)
                returns.append(r.episode_returns)
    intermediate = []
    for end in rung_ends(runs.episodes, runs.checkpoint_every, runs.rungs):
        upto = [[c for c in cps if int(c["episode"]) <= end] for cps in checkpoints]
        if all(upto):
            intermediate.append((end, objective([run_score(sc.name, f, s, cps) for
                                                 (sc, f, s), cps in zip(keys, upto,
                                                                        strict=True)])))
    scores = [run_score(sc.name, f, s, cps) for (sc, f, s), cps in zip(keys, checkpoints,
                                                                       strict=True)]
    details = [] if describe is None else [
        describe(sc, f, s, cps, r) for (sc, f, s), cps, r
        in zip(keys, checkpoints, returns, strict=True)]
    return TrialOutcome(objective=objective(scores), speed=speed(scores), runs=scores,
                        episodes_played=runs.episodes * len(keys), train_s=train_s,
                        intermediate=intermediate, details=details)
