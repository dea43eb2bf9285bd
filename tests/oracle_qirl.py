"""A plain-Python QiRL, Algorithm 1 of the paper, as its pseudocode reads: the reference the
compiled kernel is checked against (tests/test_agents.py) and timed against
(benchmarks/throughput.py).

AmpMem is a dict of lists (``defaultdict(lambda: [1/4] * 4)``) and V a dict; one Python loop
plays the episodes through `uavqirl.model.uav.mdp.Model.step`. It takes the same random numbers as
the
kernel (one ``rng.random()`` per step, collapse by inverse CDF), uses our sign rule (the factor
is ``exp(sign * k * |R + gamma V(s')|)``, with the TD target R + gamma V(s'), sign -1 after a
rebound or a decrease of V(s), +1 otherwise) and applies the factor as the pseudocode says: a
plain product followed by a renormalisation by the sum. Only where the product would overflow
(x > 700) or where it underflows every weight to zero does it switch to the log domain.
Independent of the kernel's stable formulas on purpose.
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

from uavqirl.model.uav.mdp import Model

LOG_DOMAIN_ABOVE = 700.0  # exp(709.78) overflows a float64


@dataclass
class OracleRun:
    """The oracle's tables and the actions it took (one list per episode)."""

    amp_mem: defaultdict[int, list[float]]
    value: defaultdict[int, float]
    visits: defaultdict[int, int]
    actions: list[list[int]] = field(default_factory=list)
    returns: list[float] = field(default_factory=list)
    steps: int = 0

    def tables(self, n_states: int) -> tuple[np.ndarray, np.ndarray]:
        """(probabilities (n_states, 4), V (n_states,)) with the initial values where unvisited."""
        probs = np.array([self.amp_mem.get(s, [0.25] * 4) for s in range(n_states)])
        value = np.array([self.value.get(s, 0.0) for s in range(n_states)])
        return probs, value


def _apply_factor(probs: list[float], a: int, x: float) -> list[float]:
    """AmpMem[s][a] *= e^x, then renormalise AmpMem[s] (log domain only where needed)."""
    if x <= LOG_DOMAIN_ABOVE:
        new = list(probs)
        new[a] = new[a] * math.exp(x)
        total = sum(new)
        if total > 0.0:
            return [p / total for p in new]
    # log domain: log-weights, shifted by their maximum
    logs = [math.log(p) if p > 0.0 else -math.inf for p in probs]
    logs[a] += x
    top = max(logs)
    weights = [math.exp(v - top) if v > -math.inf else 0.0 for v in logs]
    total = sum(weights)
    return [w / total for w in weights]


def run_qirl(model: Model, episodes: int, rng: np.random.Generator, alpha: float = 0.1,
             k: float = 0.01, gamma: float = 1.0, alpha_schedule: str = "constant",
             omega: float = 0.8, record_actions: bool = True) -> OracleRun:
    """Play ``episodes`` episodes of Algorithm 1 on ``model`` with draws from ``rng``."""
    amp_mem: defaultdict[int, list[float]] = defaultdict(lambda: [0.25, 0.25, 0.25, 0.25])
    value: defaultdict[int, float] = defaultdict(float)
    visits: defaultdict[int, int] = defaultdict(int)
    run = OracleRun(amp_mem, value, visits)
    scale = model.reward_scale
    for _ in range(episodes):
        cell, steps_left, s = model.start, model.max_steps, model.initial_state()
        taken: list[int] = []
        total = 0.0
        while True:
            # Choose a for s by measuring AmpMem[s] (collapse): inverse CDF, one draw
            probs = amp_mem[s]
            u = rng.random()
            a = -1
            cumulative = 0.0
            for j in range(4):
                cumulative += probs[j]
                if u < cumulative:
                    a = j
                    break
            if a < 0:  # rounding left u above the sum: the last action of positive weight
                a = max(j for j in range(4) if probs[j] > 0.0)
            # Apply a, observe R and s'
            step = model.step(cell, steps_left, a)
            r = step.reward / scale
            total += r
            # V(s) <- V(s) + alpha [R + gamma V(s') - V(s)], V(terminal) = 0
            n = visits[s]
            visits[s] = n + 1
            rate = alpha if alpha_schedule == "constant" else alpha / (1.0 + n) ** omega
            v_old = value[s]
            v_next = 0.0 if step.terminated else value[step.state]
            value[s] = v_old + rate * (r + gamma * v_next - v_old)
            # factor e^{k [R + gamma V(s')]} (the TD target; Algorithm 1's R + V(s') at
            # gamma = 1): k < 0 after a rebound or a decrease of V(s)
            signal = r + (0.0 if step.terminated else gamma * value[step.state])
            bad = step.bumped or value[s] < v_old
            x = -k * abs(signal) if bad else k * abs(signal)
            amp_mem[s] = _apply_factor(probs, a, x)
            taken.append(a)
            run.steps += 1
            if step.terminated or step.truncated:
                break
            cell, steps_left, s = step.cell, steps_left - 1, step.state
        if record_actions:
            run.actions.append(taken)
        run.returns.append(total * scale)
    return run
