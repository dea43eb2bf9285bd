"""What the paper's MDP rewards: the numbers behind the report's section of that name.

Under ``paper`` (γ = 1, a positive rate in every cell) the return grows with every step flown,
so the return-maximising flight loiters and arrives at the last step, which a policy of the
learners' form (a function of the cell) cannot do. `paper_mdp_facts` puts numbers on it for a
scenario: the return of flying straight home, the most any flight that visits each cell at
most once can earn, and the return of a cell-only policy that shuttles between two good cells
(`loiter_return`, with `shuttle_policy`).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.model.uav.mdp import ACTION_DELTAS, build_model, greedy_rollout

__all__ = ["loiter_return", "paper_mdp_facts", "shuttle_policy"]


def loiter_return(scenario: Scenario) -> tuple[float, bool, tuple[tuple[int, int], ...]]:
    """The best return, under ``paper``, of a cell-only policy that shuttles between two cells.

    Each such policy flies to a pair of adjacent cells (never through the destination) and
    shuttles between them; the candidate pairs are the five of largest summed rate. Returns
    (return, arrives, pair).
    """
    model = build_model(scenario, "paper")
    n1, n2 = scenario.cells
    field_ = scenario.reward_field()
    dest = scenario.destination_cell
    pairs = []
    for ix in range(n1):
        for iy in range(n2):
            for jx, jy in ((ix + 1, iy), (ix, iy + 1)):
                if jx < n1 and jy < n2 and dest not in ((ix, iy), (jx, jy)):
                    pairs.append((float(field_[ix, iy] + field_[jx, jy]), (ix, iy), (jx, jy)))
    pairs.sort(key=lambda p: -p[0])
    best: tuple[float, bool, tuple[tuple[int, int], ...]] = (-math.inf, False, ())
    for _, a, b in pairs[:5]:
        table = shuttle_policy(scenario, a, b)
        if table is None:
            continue
        ev = greedy_rollout(model, table)
        if ev.total_return > best[0]:
            best = (ev.total_return, ev.reached_destination, (a, b))
    return best


def shuttle_policy(scenario: Scenario, a: tuple[int, int], b: tuple[int, int]
                   ) -> NDArray[np.float64] | None:
    """A cell-only policy table (``paper``) that flies to ``a``, then shuttles to ``b`` and back.

    The policy is deterministic and never enters the destination; None where ``a`` cannot be
    reached without it.
    """
    n1, n2 = scenario.cells
    dest = scenario.destination_cell
    dist = np.full((n1, n2), -1, dtype=np.int64)
    dist[a] = 0
    frontier = [a]
    while frontier:  # breadth-first distances to a, the destination blocked
        nxt = []
        for cx, cy in frontier:
            for dx, dy in ACTION_DELTAS:
                c = (cx + dx, cy + dy)
                if 0 <= c[0] < n1 and 0 <= c[1] < n2 and c != dest and dist[c] < 0:
                    dist[c] = dist[cx, cy] + 1
                    nxt.append(c)
        frontier = nxt
    if dist[scenario.start_cell] < 0:
        return None
    table = np.zeros((n1 * n2, 4))
    for ix in range(n1):
        for iy in range(n2):
            if (ix, iy) == dest:
                continue
            target = b if (ix, iy) == a else a if (ix, iy) == b else None
            scores = []
            for dx, dy in ACTION_DELTAS:
                c = (ix + dx, iy + dy)
                inside = 0 <= c[0] < n1 and 0 <= c[1] < n2 and c != dest
                if target is not None:
                    scores.append(0.0 if c == target else math.inf)
                else:
                    scores.append(float(dist[c]) if inside and dist[c] >= 0 else math.inf)
            table[ix * n2 + iy, int(np.argmin(scores))] = 1.0
    return table


def paper_mdp_facts(scenario: Scenario, optimum_return: float, shortest_path_esutr: float
                    ) -> dict[str, float]:
    """The numbers behind "what the paper's MDP rewards", for one scenario under ``paper``.

    - ``home_return``: the best return of a shortest flight home, d ESUTR_sp - R(dest) + bonus
      (d = fewest steps; ESUTR_sp the optima table's shortest_path_esutr, which counts R(dest)).
    - ``once_bound``: the most any flight that visits each cell at most once can earn (every
      cell's rate once, the start's and the destination's excluded, plus the bonus): every
      cell-only deterministic policy that arrives is such a flight.
    - ``loiter_return``: the return of a cell-only policy that shuttles between a pair of
      adjacent cells of high rate (it never arrives; `loiter_return`).
    Each also as a fraction of ``optimum_return`` (``*_fraction``).
    """
    field_ = scenario.reward_field()
    start, dest = scenario.start_cell, scenario.destination_cell
    bonus = scenario.destination_factor * float(field_.max())
    d = abs(start[0] - dest[0]) + abs(start[1] - dest[1])
    home = d * shortest_path_esutr - float(field_[dest]) + bonus
    once = float(field_.sum()) - float(field_[start]) - float(field_[dest]) + bonus
    loiter, arrives, _ = loiter_return(scenario)
    facts = {"home_return": home, "once_bound": once, "loiter_return": loiter,
             "loiter_arrives": float(arrives), "shortest_steps": float(d),
             "max_steps": float(scenario.max_steps)}
    for key in ("home_return", "once_bound", "loiter_return"):
        facts[key.replace("_return", "").replace("_bound", "") + "_fraction"] = (
            facts[key] / optimum_return if optimum_return else math.nan)
    return facts
