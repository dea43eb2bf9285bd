"""Tests of the exact planner (uavqirl.model.planners.planning) against independent references.

References: brute force over every action sequence with the model's own step function
(`Model.step`), brute force over every rebound-free walk built from the scenario's geometry and
rate field (not from the model's arrays), and plain-Python memoised recursions on larger grids.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
from typing import Any

import numpy as np
import pytest

from tests.shared import FORMULATIONS, PRESETS
from uavqirl.model.planners.planning import (
    OBJECTIVES,
    Plan,
    best_shortest_path_esutr,
    esutr_by_steps,
    plan,
    plan_model,
    return_dp,
)
from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.model.uav.mdp import ACTION_DELTAS, Model, build_model, evaluate_trajectory

SIDE_M = 20.0  # cell side = V * T = 10 m/s * 2 s: no ScenarioWarning


# ---------------------------------------------------------------------------------------------
# Scenario builders
# ---------------------------------------------------------------------------------------------
def _centre(cell: tuple[int, int]) -> list[float]:
    return [(cell[0] + 0.5) * SIDE_M, (cell[1] + 0.5) * SIDE_M]


def grid_scenario(
    n1: int, n2: int, max_steps: int, start: tuple[int, int], dest: tuple[int, int],
    users: list[dict[str, Any]], boundary: float = 0.0, factor: float = 10.0,
    formulation: str = "paper",
) -> Scenario:
    return Scenario.from_dict({
        "name": f"grid-{n1}x{n2}",
        "area": {"x_m": [0.0, SIDE_M * n1], "y_m": [0.0, SIDE_M * n2], "cells": [n1, n2]},
        "uav": {"altitude_m": 100.0, "speed_mps": 10.0, "slot_s": 2.0,
                "max_flight_s": 2.0 * max_steps, "start_m": _centre(start),
                "destination_m": _centre(dest)},
        "channel": {"carrier_hz": 2e9, "bandwidth_hz": 10e6},
        "rewards": {"boundary": boundary, "destination_factor": factor},
        "mdp": {"formulation": formulation},
        "users": users,
    })


def random_scenario(n1: int, n2: int, max_steps: int, seed: int, formulation: str,
                    boundary_factor: float | None = None, dest_factor: float | None = None
                    ) -> Scenario:
    """Random users, powers, bandwidths, start and destination; the boundary reward is a
    multiple (negative, zero or positive) of the largest rate so that it matters."""
    rng = np.random.default_rng(seed)
    k = int(rng.integers(1, 4))
    users = [
        {"position_m": [float(rng.uniform(-20, SIDE_M * n1 + 20)),
                        float(rng.uniform(-20, SIDE_M * n2 + 20))],
         "power_w": float(10 ** rng.uniform(-1, 1)),
         "noise_w": float(10 ** rng.uniform(-0.5, 0.5)),
         "bandwidth_hz": float(rng.uniform(0.5e6, 3e6))}
        for _ in range(k)
    ]
    cells = [(ix, iy) for ix in range(n1) for iy in range(n2)]
    while True:
        i, j = rng.choice(len(cells), size=2, replace=False)
        start, dest = cells[int(i)], cells[int(j)]
        if abs(start[0] - dest[0]) + abs(start[1] - dest[1]) <= max_steps:
            break
    if boundary_factor is None:
        boundary_factor = float(rng.choice([-3.0, -0.5, 0.0, 0.5, 3.0]))
    if dest_factor is None:  # `arrive` needs a bonus (a failed mission repays it)
        dest_factor = float(rng.choice([0.0, 0.5, 2.0, 10.0] if formulation == "paper"
                                       else [0.5, 2.0, 10.0]))
    base = grid_scenario(n1, n2, max_steps, start, dest, users)
    top = float(base.reward_field().max())
    return grid_scenario(n1, n2, max_steps, start, dest, users,
                         boundary=boundary_factor * top, factor=dest_factor,
                         formulation=formulation)


def preset_with_steps(name: str, max_steps: int) -> Scenario:
    data = Scenario.load(name).to_dict()
    data["uav"]["max_flight_s"] = data["uav"]["slot_s"] * max_steps
    return Scenario.from_dict(data)


# ---------------------------------------------------------------------------------------------
# Independent references
# ---------------------------------------------------------------------------------------------
def brute_force_return(model: Model) -> float:
    """Max return over ALL 4^max_steps action sequences, flown with `Model.step`.

    Sequences that end early (termination) share their prefix; the count of sequences covered is
    checked to be 4^max_steps.
    """
    best = -math.inf
    covered = 0

    def fly(cell: int, left: int, total: float) -> None:
        nonlocal best, covered
        for a in range(4):
            res = model.step(cell, left, a)
            t = total + res.reward
            if res.terminated or res.truncated:
                assert res.terminated != res.truncated
                best = max(best, t)
                covered += 4 ** (left - 1)  # every continuation of this prefix
            else:
                fly(res.cell, left - 1, t)

    fly(model.start, model.max_steps, 0.0)
    assert covered == 4 ** model.max_steps
    return best


def rebound_free_walks(scenario: Scenario) -> list[list[tuple[int, int]]]:
    """Every walk from the start that moves one cell inside the area each step, reaches the
    destination within max_steps and ends at its first arrival (from the geometry alone)."""
    n1, n2 = scenario.cells
    start, dest = scenario.start_cell, scenario.destination_cell
    out: list[list[tuple[int, int]]] = []

    def walk(path: list[tuple[int, int]]) -> None:
        if path[-1] == dest:
            out.append(list(path))
            return
        if len(path) - 1 == scenario.max_steps:
            return
        x, y = path[-1]
        for dx, dy in ACTION_DELTAS:
            if 0 <= x + dx < n1 and 0 <= y + dy < n2:
                path.append((x + dx, y + dy))
                walk(path)
                path.pop()

    walk([start])
    return out


def walk_esutr(scenario: Scenario, path: list[tuple[int, int]]) -> float:
    field = scenario.reward_field()
    return sum(float(field[c]) for c in path[1:]) / (len(path) - 1)


def memo_return(model: Model) -> float:
    """Max return by plain recursion over (cell, steps left) with `Model.step`."""

    @functools.cache
    def value(cell: int, left: int) -> float:
        best = -math.inf
        for a in range(4):
            res = model.step(cell, left, a)
            tail = 0.0 if (res.terminated or res.truncated) else value(res.cell, left - 1)
            best = max(best, res.reward + tail)
        return best

    return value(model.start, model.max_steps)


def python_esutr_profile(scenario: Scenario) -> dict[int, float]:
    """Best sum of rates over rebound-free walks first arriving at step f, by dicts."""
    n1, n2 = scenario.cells
    field = scenario.reward_field()
    dest = scenario.destination_cell
    layer: dict[tuple[int, int], float] = {scenario.start_cell: 0.0}
    out: dict[int, float] = {}
    for f in range(1, scenario.max_steps + 1):
        nxt: dict[tuple[int, int], float] = {}
        for (x, y), s in layer.items():
            if (x, y) == dest:
                continue
            for dx, dy in ACTION_DELTAS:
                c = (x + dx, y + dy)
                if 0 <= c[0] < n1 and 0 <= c[1] < n2:
                    v = s + float(field[c])
                    if v > nxt.get(c, -math.inf):
                        nxt[c] = v
        if dest in nxt:
            out[f] = nxt[dest] / f
        layer = nxt
    return out


def close(a: float, b: float, scale: float = 1.0) -> bool:
    return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12 * scale)


def check_reevaluates(model: Model, p: Plan) -> None:
    """The plan's trajectory, re-evaluated by the model, gives its value, steps and flags."""
    ev = evaluate_trajectory(model, p.trajectory)
    assert ev.steps == p.steps == len(p.trajectory) - 1
    assert ev.reached_destination == p.reached_destination
    dest = model.scenario.destination_cell
    assert dest not in p.trajectory[:-1]  # ends at its first arrival
    assert (p.trajectory[-1] == dest) == p.reached_destination
    if p.objective == "return":
        assert math.isclose(ev.total_return, p.value, rel_tol=1e-9, abs_tol=0.0)
        if not p.reached_destination:
            # truncated after max_steps or, under `arrive`, failed
            assert p.steps == model.max_steps or model.formulation == "arrive"
    else:
        assert ev.esutr is not None
        assert ev.rebounds == 0
        assert math.isclose(ev.esutr, p.value, rel_tol=1e-9, abs_tol=0.0)
        assert p.reached_destination


# ---------------------------------------------------------------------------------------------
# Brute force on tiny grids
# ---------------------------------------------------------------------------------------------
TINY = [
    # (n1, n2, max_steps, seed)
    (2, 3, 4, 1), (2, 3, 6, 2), (2, 3, 7, 3), (3, 3, 4, 4), (3, 3, 6, 5), (3, 3, 8, 6),
    (3, 2, 5, 7), (3, 2, 7, 8), (1, 4, 4, 9), (1, 4, 7, 10), (4, 1, 6, 11), (2, 2, 8, 12),
    (1, 2, 1, 13), (2, 1, 3, 14), (1, 3, 5, 15), (3, 3, 5, 16), (2, 3, 5, 17), (3, 2, 6, 18),
]
BOUNDARY_FACTORS = (-3.0, -0.5, 0.0, 3.0)


@pytest.mark.parametrize("formulation", FORMULATIONS)
@pytest.mark.parametrize(("n1", "n2", "max_steps", "seed"), TINY)
def test_return_matches_brute_force(n1: int, n2: int, max_steps: int, seed: int,
                                    formulation: str) -> None:
    sc = random_scenario(n1, n2, max_steps, seed, formulation)
    model = build_model(sc)
    assert model.formulation == formulation
    p = plan(sc, "return")
    ref = brute_force_return(model)
    scale = float(np.abs(model.reward).max())
    assert close(p.value, ref, scale), (p.value, ref)
    check_reevaluates(model, p)


@pytest.mark.parametrize("boundary_factor", BOUNDARY_FACTORS)
@pytest.mark.parametrize("formulation", FORMULATIONS)
@pytest.mark.parametrize(("n1", "n2", "max_steps", "seed"),
                         [(2, 3, 6, 21), (3, 3, 6, 22), (1, 4, 6, 23), (3, 2, 5, 24)])
def test_return_brute_force_boundary_rewards(n1: int, n2: int, max_steps: int, seed: int,
                                             formulation: str, boundary_factor: float) -> None:
    for dest_factor in ((0.0, 10.0) if formulation == "paper" else (0.5, 10.0)):
        sc = random_scenario(n1, n2, max_steps, seed, formulation, boundary_factor, dest_factor)
        model = build_model(sc)
        p = plan_model(model, "return")
        ref = brute_force_return(model)
        assert close(p.value, ref, float(np.abs(model.reward).max())), (p.value, ref)
        check_reevaluates(model, p)


def test_large_positive_boundary_reward_makes_rebounding_optimal() -> None:
    # a rebound worth 3x the best rate beats any move: the optimum rebounds at every step
    sc = random_scenario(3, 3, 6, 31, "paper", boundary_factor=3.0, dest_factor=0.0)
    model = build_model(sc)
    p = plan(sc, "return")
    ev = evaluate_trajectory(model, p.trajectory)
    assert not p.reached_destination
    assert p.steps == model.max_steps
    assert ev.rebounds >= model.max_steps - 1  # at most one move, off the centre cell
    assert close(p.value, brute_force_return(model), float(model.reward.max()))


@pytest.mark.parametrize("formulation", FORMULATIONS)
@pytest.mark.parametrize(("n1", "n2", "max_steps", "seed"), TINY)
def test_esutr_matches_brute_force(n1: int, n2: int, max_steps: int, seed: int,
                                   formulation: str) -> None:
    sc = random_scenario(n1, n2, max_steps, seed, formulation)
    model = build_model(sc)
    walks = rebound_free_walks(sc)
    assert walks
    scores = [walk_esutr(sc, w) for w in walks]
    p = plan(sc, "esutr")
    assert close(p.value, max(scores), max(scores)), (p.value, max(scores))
    check_reevaluates(model, p)
    # the fewest-steps optimum
    d_min = min(len(w) - 1 for w in walks)
    sp = best_shortest_path_esutr(sc)
    assert sp.steps == d_min
    ref_sp = max(s for s, w in zip(scores, walks, strict=True) if len(w) - 1 == d_min)
    assert close(sp.value, ref_sp, ref_sp)
    check_reevaluates(model, sp)
    # the per-F profile
    prof = esutr_by_steps(sc)
    assert prof.shape == (sc.max_steps + 1,)
    for f in range(sc.max_steps + 1):
        at_f = [s for s, w in zip(scores, walks, strict=True) if len(w) - 1 == f]
        if at_f:
            assert close(float(prof[f]), max(at_f), max(at_f))
        else:
            assert np.isnan(prof[f])


@pytest.mark.parametrize(("n1", "n2", "max_steps", "seed"),
                         [(5, 4, 25, 41), (4, 6, 30, 42), (1, 7, 20, 43), (6, 1, 17, 44)])
@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_larger_grids_match_memoised_recursion(n1: int, n2: int, max_steps: int, seed: int,
                                               formulation: str) -> None:
    for boundary_factor in BOUNDARY_FACTORS:
        sc = random_scenario(n1, n2, max_steps, seed, formulation, boundary_factor)
        model = build_model(sc)
        p = plan(sc, "return")
        assert close(p.value, memo_return(model), float(np.abs(model.reward).max()))
        check_reevaluates(model, p)
    ref = python_esutr_profile(sc)
    p = plan(sc, "esutr")
    assert close(p.value, max(ref.values()), 1.0)
    assert p.steps == max(ref, key=lambda f: (ref[f], -f))
    check_reevaluates(model, p)
    prof = esutr_by_steps(model)
    assert sorted(ref) == [f for f in range(prof.size) if not np.isnan(prof[f])]


@pytest.mark.parametrize("seed", range(61, 73))
def test_arrive_optimum_always_arrives(seed: int) -> None:
    # Under `arrive` an episode ends by arrival or by failure, and a failure earns -bonus: from
    # the state before it, flying straight home (rates > 0, then +bonus) is better whatever the
    # boundary reward, so the optimum arrives.
    rng = np.random.default_rng(seed)
    n1, n2 = int(rng.integers(1, 6)), int(rng.integers(2, 6))
    steps = int(rng.integers(n1 + n2, 3 * (n1 + n2)))
    sc = random_scenario(n1, n2, steps, seed, "arrive")
    model = build_model(sc)
    p = plan(sc, "return")
    assert p.reached_destination
    assert close(p.value, memo_return(model), float(np.abs(model.reward).max()))
    check_reevaluates(model, p)


@pytest.mark.parametrize(("n1", "n2", "max_steps", "seed"),
                         [(2, 3, 6, 81), (3, 3, 7, 82), (1, 4, 6, 83), (5, 4, 12, 84)])
@pytest.mark.parametrize("failure_factor", [-1.0, 0.5, 5.0])
def test_return_dp_reads_the_failure_reward_from_the_model(
        n1: int, n2: int, max_steps: int, seed: int, failure_factor: float) -> None:
    # The DP takes `arrive`'s failure reward from the model: with a rewarding failure (a model
    # edited by hand) the optimum may fail, and the plan must still match the step function.
    sc = random_scenario(n1, n2, max_steps, seed, "arrive")
    base = build_model(sc)
    model = dataclasses.replace(
        base, failure_reward=failure_factor * float(base.reward_field.max()) * max_steps)
    p = plan_model(model, "return")
    scale = float(np.abs(model.reward).max()) + abs(model.failure_reward)
    ref = brute_force_return(model) if n1 * n2 <= 9 else memo_return(model)
    assert close(p.value, ref, scale), (p.value, ref)
    check_reevaluates(model, p)
    if failure_factor == 5.0:  # failing beats any flight: the optimum fails
        assert not p.reached_destination


def test_far_destination_paper_optimum_need_not_arrive() -> None:
    # docs/design.md's "the paper optimum arrives at the last step" is a fact of the presets, not of
    # the model: with the only user near the start and the destination 22 steps away, loitering
    # by the user for all 150 steps beats the bonus; `arrive` forces the trip home.
    users = [{"position_m": [30.0, 200.0], "power_w": 1.0, "noise_w": 1.0,
              "bandwidth_hz": 2e6}]
    sc = grid_scenario(12, 12, 150, (0, 11), (11, 0), users)
    found = {}
    for formulation in FORMULATIONS:
        model = build_model(sc, formulation)
        p = plan(sc, "return", formulation)
        assert close(p.value, memo_return(model), float(model.reward.max()))
        check_reevaluates(model, p)
        found[formulation] = p
    assert not found["paper"].reached_destination
    assert found["paper"].steps == 150
    assert found["arrive"].reached_destination
    assert found["arrive"].steps == 150
    assert found["paper"].value > found["arrive"].value


def test_argmax_table_is_int8_per_steps_left_and_cell() -> None:
    sc = random_scenario(3, 4, 9, 51, "paper")
    model = build_model(sc)
    value, choice = return_dp(model)
    assert choice.dtype == np.int8
    assert choice.shape == (model.max_steps + 1, model.n_cells)
    assert close(float(value[model.start]), memo_return(model), float(model.reward.max()))


# ---------------------------------------------------------------------------------------------
# Paper presets
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", PRESETS)
@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_preset_return_optimum_arrives_at_the_last_step(name: str, formulation: str) -> None:
    sc = Scenario.load(name)
    model = build_model(sc, formulation)
    p = plan(sc, "return", formulation)
    assert p.formulation == formulation
    check_reevaluates(model, p)
    # docs/design.md: the exact optimum loiters and arrives at the very last step
    assert p.reached_destination
    assert p.steps == sc.max_steps == 900
    # it beats flying straight home by far, and is bounded by (steps - 1) max rate + bonus
    top = float(model.reward_field.max())
    assert p.value <= (sc.max_steps - 1) * top + model.bonus
    assert p.value > 0.9 * ((sc.max_steps - 1) * top + model.bonus)


@pytest.mark.parametrize("name", PRESETS)
def test_preset_esutr(name: str) -> None:
    sc = Scenario.load(name)
    model = build_model(sc)
    p = plan(sc, "esutr")
    sp = best_shortest_path_esutr(sc)
    check_reevaluates(model, p)
    check_reevaluates(model, sp)
    manhattan = (abs(sc.start_cell[0] - sc.destination_cell[0])
                 + abs(sc.start_cell[1] - sc.destination_cell[1]))
    assert sp.steps == manhattan == 18
    assert p.value >= sp.value
    assert p.value <= float(model.reward_field.max())
    prof = esutr_by_steps(sc)
    assert np.nanmax(prof) == p.value
    assert prof[sp.steps] == sp.value
    assert np.isnan(prof[: manhattan]).all()
    assert np.isnan(prof[manhattan + 1 :: 2]).all()
    # esutr is problem (3) whatever the formulation
    q = plan(sc, "esutr", "arrive")
    assert (q.value, q.steps, q.trajectory) == (p.value, p.steps, p.trajectory)


@pytest.mark.parametrize("name", PRESETS)
@pytest.mark.parametrize("formulation", FORMULATIONS)
@pytest.mark.parametrize("objective", OBJECTIVES)
def test_binding_flight_time_gives_a_shortest_path(name: str, formulation: str,
                                                   objective: str) -> None:
    base = Scenario.load(name)
    manhattan = (abs(base.start_cell[0] - base.destination_cell[0])
                 + abs(base.start_cell[1] - base.destination_cell[1]))
    sc = preset_with_steps(name, manhattan)
    assert sc.max_steps == manhattan
    model = build_model(sc, formulation)
    p = plan(sc, objective, formulation)
    check_reevaluates(model, p)
    assert p.reached_destination
    assert p.steps == manhattan
    dx, dy = sc.destination_cell
    dist = [abs(x - dx) + abs(y - dy) for x, y in p.trajectory]
    assert dist == list(range(manhattan, -1, -1))  # every step one cell closer
    sp = best_shortest_path_esutr(sc)
    if objective == "esutr":
        assert p.value == sp.value
        assert p.trajectory == sp.trajectory


# ---------------------------------------------------------------------------------------------
# API
# ---------------------------------------------------------------------------------------------
def test_plan_accepts_preset_name_scenario_and_path(tmp_path: Any) -> None:
    sc = Scenario.load("paper-env1")
    path = tmp_path / "env1.toml"
    path.write_text(sc.to_toml(), encoding="utf-8")
    for objective in OBJECTIVES:
        by_name = plan("paper-env1", objective)
        assert plan(sc, objective) == by_name
        assert plan(str(path), objective) == by_name
        assert plan(path, objective=objective) == by_name


def test_bad_objective_names_it_and_the_valid_ones() -> None:
    with pytest.raises(ValueError, match="bogus") as err:
        plan("paper-env1", "bogus")
    for name in OBJECTIVES:
        assert repr(name) in str(err.value)
    with pytest.raises(ValueError, match="'return', 'esutr'"):
        plan_model(build_model(Scenario.load("paper-env1")), "ESUTR")


def test_bad_formulation_is_an_error() -> None:
    with pytest.raises(ValueError, match="nope"):
        plan("paper-env1", "return", "nope")


def test_formulation_precedence() -> None:
    data = Scenario.load("paper-env2").to_dict()
    data["mdp"]["formulation"] = "arrive"
    sc = Scenario.from_dict(data)
    assert plan(sc).formulation == "arrive"
    assert plan(sc, formulation="paper").formulation == "paper"
    assert plan("paper-env2").formulation == "paper"


def test_to_json_dict() -> None:
    p = plan("paper-env1", "esutr")
    d = p.to_json_dict()
    assert set(d) == {"objective", "formulation", "value", "steps", "reached_destination",
                      "trajectory"}
    assert d["objective"] == "esutr"
    assert d["formulation"] == "paper"
    assert d["value"] == p.value
    assert d["steps"] == p.steps == len(d["trajectory"]) - 1
    assert d["reached_destination"] is True
    assert d["trajectory"][0] == list(Scenario.load("paper-env1").start_cell)
    assert all(isinstance(c, list) and len(c) == 2 for c in d["trajectory"])
    assert json.loads(json.dumps(d)) == d


def test_plan_is_frozen() -> None:
    p = plan("paper-env1", "return")
    with pytest.raises(AttributeError):
        p.value = 0.0  # type: ignore[misc]
