"""The scenario and plan commands: ``uavqirl scenario show|validate|export``, ``uavqirl plan``."""

from __future__ import annotations

import argparse
import io
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from uavqirl.cli.output import (
    cell_text,
    check_writable,
    field_lines,
    json_text,
    num,
    pair_text,
    printable,
    rate_text,
    text_table,
)
from uavqirl.model.planners.planning import OBJECTIVES, Plan
from uavqirl.model.scenarios.preset_files import preset_description
from uavqirl.model.scenarios.scenario import FORMULATIONS, Scenario, User, preset_names, preset_text


# ---------------------------------------------------------------------------------------------
# scenario show / validate / export
# ---------------------------------------------------------------------------------------------
def scenario_json_dict(scenario: Scenario) -> dict[str, Any]:
    """The object of ``uavqirl scenario show --json`` (docs/design.md, "Interfaces")."""
    return {
        "name": scenario.name,
        "cells": list(scenario.cells),
        **({"start_cell": list(scenario.start_cell),
            "destination_cell": list(scenario.destination_cell)} if scenario.n_uavs == 1 else
           {"start_cells": [list(c) for c in scenario.uav_start_cells()],
            "destination_cells": [list(c) for c in scenario.uav_destination_cells()]}),
        "max_steps": scenario.max_steps,
        "users": [{"position_m": list(u.position_m), "power_w": u.power_w, **_noise_given(u),
                   "bandwidth_hz": u.bandwidth_hz} for u in scenario.users],
        "radio": radio_json_dict(scenario),
        "reward_field": scenario.reward_field().tolist(),
        **({"energy": energy_json_dict(scenario)}
           if scenario.energy_model == "rotary-wing" else {}),
    }


def _noise_given(u: User) -> dict[str, float]:
    """A user's noise keys as the file gives them: ``noise_w``, or the PSD (and figure)."""
    if u.noise_psd_dbm_hz is None:
        return {"noise_w": u.noise_w}
    return {"noise_psd_dbm_hz": u.noise_psd_dbm_hz,
            **({} if u.noise_figure_db is None else {"noise_figure_db": u.noise_figure_db})}


def radio_json_dict(scenario: Scenario) -> dict[str, Any]:
    """The ``radio`` object of ``scenario show --json``.

    ``model``, ``los`` (the mode in force, the model's default where the file names none),
    ``fading`` and ``fading_rewards`` always; ``environment`` and ``parameters`` (a, b,
    eta_los_db, eta_nlos_db) under al-hourani; ``rician_k_db`` under Rician fading;
    ``shadowing`` (sigma_db, correlation_m, seed) where sigma > 0; ``noise_w``: each user's
    sigma_k^2 in W, as given or computed from its noise PSD, figure and bandwidth.
    """
    s = scenario
    out: dict[str, Any] = {"model": s.channel_model}
    if s.channel_environment is not None:
        out["environment"] = s.channel_environment
    if s.channel_parameters:
        out["parameters"] = dict(s.channel_parameters)
    out["los"] = s.los_mode
    out["fading"] = s.fading
    if s.rician_k_db is not None:
        out["rician_k_db"] = s.rician_k_db
    out["fading_rewards"] = s.fading_rewards
    if s.shadowing_db > 0:
        out["shadowing"] = {"sigma_db": s.shadowing_db,
                            "correlation_m": s.shadowing_correlation_m,
                            "seed": s.shadowing_seed}
    out["noise_w"] = [u.noise_w for u in s.users]
    return out


def _radio_lines(s: Scenario) -> list[tuple[str, str]]:
    """The radio rows of ``scenario show``: LoS mode, model parameters, fading, shadowing."""
    r = radio_json_dict(s)
    default = " (the default over a city map)" if r["los"] == "map" else " (the model's default)"
    rows = [("los", f"{r['los']}" + (default if s.channel_los is None else ""))]
    if "environment" in r:
        p = r["parameters"]
        rows.append(("environment", f"{r['environment']}: a {num(p['a'])}, b {num(p['b'])} "
                                    f"1/deg, eta_LoS {num(p['eta_los_db'])} dB, eta_NLoS "
                                    f"{num(p['eta_nlos_db'])} dB"))
    fading = r["fading"]
    if "rician_k_db" in r:
        fading += f", K {num(r['rician_k_db'])} dB"
    rows.append(("fading", f"{fading} (rewards: {r['fading_rewards']})"))
    if "shadowing" in r:
        sh = r["shadowing"]
        rows.append(("shadowing", f"sigma {num(sh['sigma_db'])} dB, correlation "
                                  f"{num(sh['correlation_m'])} m, seed {sh['seed']}"))
    return rows


def _noise_table(scenario: Scenario) -> list[str]:
    """Each user's noise as given (PSD + figure, or W) and sigma_k^2 in W."""
    rows = []
    for k, u in enumerate(scenario.users):
        if u.noise_psd_dbm_hz is None:
            given = f"{num(u.noise_w)} W"
        else:
            given = (f"{num(u.noise_psd_dbm_hz)} dBm/Hz + NF "
                     f"{num(u.noise_figure_db or 0.0)} dB over {num(u.bandwidth_hz)} Hz")
        rows.append([str(k), given, num(u.noise_w)])
    return text_table(["user", "noise as given", "sigma^2 (W)"], rows, [True, False, True])


def energy_json_dict(scenario: Scenario) -> dict[str, Any]:
    """The ``energy`` object of ``scenario show --json`` for a rotary-wing scenario."""
    rw = scenario.rotary_wing
    return {"model": scenario.energy_model, "energy_j": scenario.energy_j,
            "power_w": rw.power_w(scenario.speed_mps), "hover_power_w": rw.hover_power_w,
            "step_energy_j": scenario.step_budget[2]}


def _budget_lines(s: Scenario) -> list[tuple[str, str]]:
    """The uav and max_steps rows of ``scenario show``: flight time, or propulsion energy."""
    uav = f"altitude {num(s.altitude_m)} m, speed {num(s.speed_mps)} m/s, slot {num(s.slot_s)} s"
    if s.max_flight_s is not None:  # flight-time
        return [("uav", f"{uav}, max flight {num(s.max_flight_s)} s"),
                ("max_steps", f"{s.max_steps} (floor(E/T))")]
    e = energy_json_dict(s)
    return [("uav", f"{uav}, energy {num(e['energy_j'])} J ({s.energy_model})"),
            ("power", f"P(V) = {num(e['power_w'])} W at V = {num(s.speed_mps)} m/s, hover "
                      f"P(0) = {num(e['hover_power_w'])} W, one slot P(V) T = "
                      f"{num(e['step_energy_j'])} J"),
            ("max_steps", f"{s.max_steps} (floor(E / (P(V) T)))")]


def _userstext_table(scenario: Scenario) -> list[str]:
    x, y = scenario.x_m, scenario.y_m
    rows = []
    for k, u in enumerate(scenario.users):
        px, py = u.position_m
        inside = x[0] <= px <= x[1] and y[0] <= py <= y[1]
        rows.append([str(k), pair_text(u.position_m),
                     cell_text(scenario.cell_of(u.position_m)) if inside else "outside",
                     num(u.power_w), num(u.noise_w), num(u.bandwidth_hz)])
    header = ["user", "position (m)", "cell", "power (W)", "noise (W)", "bandwidth (Hz)"]
    return text_table(header, rows, [True, False, False, True, True, True])


def scenario_summary_lines(scenario: Scenario) -> list[str]:
    """The readable description of a scenario (without the map)."""
    from uavqirl.reporting.figures.textmap import render_map

    s = scenario
    w, h = s.cell_size_m
    max_rate = float(np.max(s.reward_field()))
    lines = field_lines([
        ("scenario", s.name),
        ("source", printable(s.source)),
        ("area", f"x {num(s.x_m[0])} .. {num(s.x_m[1])} m, y {num(s.y_m[0])} .. {num(s.y_m[1])} m"),
        ("grid", f"{s.cells[0]} x {s.cells[1]} cells (N1 along x, N2 along y), "
                 f"cell {num(w)} x {num(h)} m"),
        *_budget_lines(s),
        *_uav_lines(s),
        ("channel", f"{s.channel_model}, carrier {num(s.carrier_hz)} Hz, "
                    f"bandwidth {num(s.bandwidth_hz)} Hz"),
        *_radio_lines(s),
        ("rewards", f"boundary {num(s.boundary)} bit/s, destination factor "
                    f"{num(s.destination_factor)} (bonus "
                    f"{rate_text(s.destination_factor * max_rate)} bit/s)"),
        ("formulation", s.formulation),
        *([_map_line(s)] if s.city_map is not None else []),
    ])
    lines += ["", f"users ({len(s.users)})", *_userstext_table(s)]
    lines += ["", "noise per user", *_noise_table(s)]
    if s.n_uavs == 1:
        lines += ["", "reward field R (sum rate, bit/s) over the grid", *render_map(s)]
    if s.city_map is not None and s.n_uavs == 1:
        lines += ["", "city map (north up)", *city_map_lines(s)]
    return lines


def _map_line(s: Scenario) -> tuple[str, str]:
    """The ``map`` row of ``scenario show``: what the map holds and what blocks flight."""
    city = s.city_map
    assert city is not None
    h = city.building_height_m
    height = ("taller than any UAV" if h is None else
              f"{num(h)} m, {'blocking' if h >= s.altitude_m else 'below'} H = "
              f"{num(s.altitude_m)} m")
    free = int(s.free_cells().sum())
    return ("map", f"{int(city.buildings.sum())} building cells ({height}), "
                   f"{int(city.no_fly.sum())} no-fly, {int(city.landing.sum())} landing; "
                   f"{free} of {s.n_cells} cells free")


def city_map_lines(s: Scenario) -> list[str]:
    """The city map as text lines, north up.

    ``#`` a blocked building, ``b`` a building the UAV flies over, ``X`` a no-fly cell, ``L`` a
    landing zone, ``.`` a free cell; ``S``, ``D`` and ``U`` (over any of those) mark the start,
    the destination and the cells holding users.
    """
    city = s.city_map
    assert city is not None
    n1, n2 = s.cells
    label_w = len(str(n2 - 1))
    width = 2 if label_w + 3 + 2 * n1 + 1 <= 100 else 1
    free = s.free_cells()
    users = {s.cell_of(u.position_m) for u in s.users
             if s.x_m[0] <= u.position_m[0] <= s.x_m[1] and s.y_m[0] <= u.position_m[1] <= s.y_m[1]}
    rows = []
    for iy in range(n2 - 1, -1, -1):
        row = ""
        for ix in range(n1):
            cell = (ix, iy)
            mark = ("X" if city.no_fly[cell] else "#" if not free[cell]
                    else "b" if city.buildings[cell] else "L" if city.landing[cell] else ".")
            if cell == s.start_cell:
                mark = "S"
            elif cell == s.destination_cell:
                mark = "D"
            elif cell in users:
                mark = "U"
            row += mark * width
        rows.append(f"{iy:>{label_w}} |{row}|")
    legend = ("# building (blocked), b building below the UAV, X no-fly, L landing zone, "
              ". free, S start, D destination, U users")
    return [*rows, f"{'':>{label_w}}  ix 0 .. {n1 - 1} left to right", legend]


def _uav_lines(s: Scenario) -> list[tuple[str, str]]:
    """The start and destination lines: one pair, or one pair of lines per UAV."""
    rows = []
    many = s.n_uavs > 1
    for j, (start, dest) in enumerate(zip(s.uav_starts_m(), s.uav_destinations_m(),
                                          strict=True)):
        tag = f" (UAV {j})" if many else ""
        rows += [(f"start{tag}", f"{pair_text(start)} m, cell {cell_text(s.cell_of(start))}"),
                 (f"destination{tag}", f"{pair_text(dest)} m, cell "
                                      f"{cell_text(s.cell_of(dest))}")]
    return rows


FIGURE_FORMATS = ("png", "svg", "pdf")
"""The file types ``scenario show --figure`` writes (by the file's suffix)."""


def _check_figure_path(path: str) -> str:
    """The format of a ``--figure`` path; refuses, before any work, a path it cannot write."""
    suffix = os.path.splitext(path)[1].lower().lstrip(".")
    if suffix not in FIGURE_FORMATS:
        raise ValueError(f"--figure {path}: must name a ." + ", .".join(FIGURE_FORMATS)
                         + " file")
    check_writable("--figure", path)
    return suffix


def write_field_figure(scenario: Scenario, path: str, dpi: int = 200) -> None:
    """The rate field and city map to ``path``.

    The figure is `uavqirl.reporting.figures.citymaps.rate_field_figure`.
    PNG (``dpi``), SVG or PDF by the suffix, rendered whole and then written atomically.
    """
    from uavqirl.experiments.storage.store import atomic_write_bytes
    from uavqirl.reporting.figures.citymaps import rate_field_figure

    fmt = _check_figure_path(path)
    buffer = io.BytesIO()
    meta = {"png": {"Software": None}, "svg": {"Date": None}, "pdf": {"CreationDate": None}}
    rate_field_figure(scenario).savefig(buffer, format=fmt, dpi=dpi, metadata=meta[fmt])
    atomic_write_bytes(Path(path), buffer.getvalue())


def cmd_scenario_show(args: argparse.Namespace) -> str:
    """``uavqirl scenario show``; with ``--figure FILE`` also the rate field's figure."""
    if args.figure is not None:
        _check_figure_path(args.figure)
    scenario = Scenario.load(args.scenario)
    if args.figure is not None:
        write_field_figure(scenario, args.figure)
    if args.json:
        return json_text(scenario_json_dict(scenario))
    text = "\n".join(scenario_summary_lines(scenario)) + "\n"
    if args.figure is not None:
        text += f"\nwrote {args.figure}: the rate field with the map, users, start and " \
                "destination\n"
    return text


def cmd_scenario_validate(args: argparse.Namespace) -> str:
    """``uavqirl scenario validate``: stops at the first invalid file (which raises)."""
    lines = []
    for source in args.scenarios:
        scenario = Scenario.load(source)
        lines.append(f"OK: {source} ({scenario.name})")
    return "\n".join(lines) + "\n"


def preset_rows() -> list[dict[str, Any]]:
    """The presets for ``scenario list``: name, cells, users, UAVs and description each."""
    rows = []
    for name in preset_names():
        scenario = Scenario.load(name)
        rows.append({"name": name, "cells": list(scenario.cells), "users": len(scenario.users),
                     "uavs": scenario.n_uavs, "description": preset_description(name)})
    return rows


def cmd_scenario_list(args: argparse.Namespace) -> str:
    """``uavqirl scenario list``: one line per preset (``--json``: ``{"presets": [...]}``)."""
    rows = preset_rows()
    if args.json:
        return json_text({"presets": rows})
    width = max(len(r["name"]) for r in rows)
    lines = [f"{'preset':<{width}}  {'cells':>7}  users  UAVs  description"]
    lines += [f"{r['name']:<{width}}  {'{} x {}'.format(*r['cells']):>7}  {r['users']:>5}  "
              f"{r['uavs']:>4}  {r['description']}" for r in rows]
    return "\n".join(lines) + "\n"


def cmd_scenario_export(args: argparse.Namespace) -> str:
    """``uavqirl scenario export``: the preset's TOML file, byte for byte."""
    return preset_text(args.preset)


# ---------------------------------------------------------------------------------------------
# plan
# ---------------------------------------------------------------------------------------------
def collected_data(scenario: Scenario, trajectory: Sequence[Sequence[int]]
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Each user's mean rate (bit/s) over the steps of a trajectory and its data (bit).

    The rate of step f is the rate over the cell the UAV is in after the step (the start cell,
    entry 0, is excluded; a rebound counts the cell it stays in); data = rate x slot_s summed
    over the steps.
    """
    rates = scenario.user_rate_field()
    visited = np.asarray([(int(c[0]), int(c[1])) for c in trajectory[1:]], dtype=np.int64)
    k = rates.shape[2]
    if visited.size == 0:
        return np.zeros(k), np.zeros(k)
    per_step = rates[visited[:, 0], visited[:, 1], :]  # (steps, K)
    return per_step.mean(axis=0), per_step.sum(axis=0) * scenario.slot_s


def _datatext_table(scenario: Scenario, trajectory: Sequence[Sequence[int]]) -> list[str]:
    mean, data = collected_data(scenario, trajectory)
    total = float(data.sum())
    rows = []
    for k, u in enumerate(scenario.users):
        share = f"{100 * data[k] / total:.1f} %" if total > 0 else "-"
        rows.append([str(k), pair_text(u.position_m), rate_text(mean[k]), rate_text(data[k]),
                     share])
    rows.append(["total", "", rate_text(float(mean.sum())), rate_text(total),
                 "100.0 %" if total > 0 else "-"])
    header = ["user", "position (m)", "mean rate (bit/s)", "data (bit)", "share"]
    return text_table(header, rows, [True, False, True, True, True])


def plan_summary_lines(scenario: Scenario, result: Plan) -> list[str]:
    """The readable report of a plan (the header, data table and map).

    ``result`` is a `uavqirl.model.planners.planning.Plan`.
    """
    from uavqirl.model.uav.mdp import build_model, evaluate_trajectory
    from uavqirl.reporting.figures.textmap import render_map

    ev = evaluate_trajectory(build_model(scenario, result.formulation), result.trajectory)
    if result.objective == "esutr":
        objective = "esutr (problem (3): mean sum rate of an arriving, rebound-free flight)"
        formulation = f"{result.formulation} (not used by the esutr objective)"
        value = f"{rate_text(result.value)} bit/s"
    else:
        objective = "return (the MDP's rewards summed over the steps)"
        formulation = result.formulation
        value = f"{rate_text(result.value)} bit/s summed over the steps (arrival bonus included)"
    if ev.esutr is None:
        esutr = "undefined (the plan " + ("rebounds" if ev.rebounds else "does not arrive") + ")"
    else:
        esutr = f"{rate_text(ev.esutr)} bit/s"
    lines = field_lines([
        ("scenario", f"{scenario.name} ({scenario.source})"),
        ("objective", objective),
        ("formulation", formulation),
        ("value", value),
        ("steps", f"{result.steps} of at most {scenario.max_steps} "
                  f"({num(result.steps * scenario.slot_s)} s of flight)"),
        ("arrived", "yes" if result.reached_destination else "no"),
        ("rebounds", str(ev.rebounds)),
        ("ESUTR", esutr),
    ])
    lines += ["", f"data collected along the plan ({result.steps} steps of "
                  f"{num(scenario.slot_s)} s, start cell excluded)",
              *_datatext_table(scenario, result.trajectory)]
    lines += ["", "planned trajectory over the reward field R (bit/s)",
              *render_map(scenario, result.trajectory)]
    return lines


def cmd_plan(args: argparse.Namespace) -> str:
    """``uavqirl plan``: one UAV's exact optimum, or a team's plan and interval.

    A team's output is `uavqirl.cli.team_plan`'s.
    """
    from uavqirl.cli.team_plan import plan_team_text
    from uavqirl.model.planners.planning import plan

    scenario = Scenario.load(args.scenario)
    if scenario.n_uavs > 1:
        return plan_team_text(scenario, args.objective, args.formulation, as_json=args.json,
                              progress=not args.no_progress)
    result = plan(scenario, args.objective, args.formulation)
    assert isinstance(result, Plan)
    if args.json:
        return json_text(result.to_json_dict())
    return "\n".join(plan_summary_lines(scenario, result)) + "\n"


# ---------------------------------------------------------------------------------------------
# The parsers
# ---------------------------------------------------------------------------------------------
def _scenario_arg(parser: argparse.ArgumentParser, nargs: str | None = None) -> None:
    parser.add_argument(
        "scenarios" if nargs else "scenario", nargs=nargs, metavar="SCENARIO",
        help="a preset name (" + ", ".join(preset_names()) + ") or a path to a TOML scenario "
             "file (docs/scenario.md)")


def add_scenario(sub: Any) -> None:
    """Add ``uavqirl scenario`` (list, show, validate, export) to the subparsers."""
    p = sub.add_parser("scenario", help="list, show, validate or export scenarios",
                       description="Inspect scenario files and presets.")
    cmds = p.add_subparsers(dest="scenario_command", metavar="COMMAND", required=True)

    listing = cmds.add_parser(
        "list", help="list the presets",
        description="List the presets a SCENARIO argument may name: name, cells (N1 x N2), "
                    "users, UAVs and a one-line description.")
    listing.add_argument("--json", action="store_true",
                         help='print a JSON object {"presets": [{name, cells: [N1, N2], '
                              'users, uavs, description}]}')
    listing.set_defaults(handler=cmd_scenario_list)

    show = cmds.add_parser(
        "show", help="describe a scenario and map its reward field",
        description="Describe a scenario: geometry, UAV, channel, users, and an ASCII map of "
                    "the reward field (sum rate per cell, bit/s; north up).")
    _scenario_arg(show)
    show.add_argument("--json", action="store_true",
                      help="print a JSON object: name, cells, start_cell, destination_cell, "
                           "max_steps, users (noise as given), radio (model, environment and "
                           "parameters, los, fading, rician_k_db, fading_rewards, shadowing, "
                           "each user's noise_w sigma^2 in W), reward_field (bit/s, [ix][iy]); "
                           "energy under rotary-wing")
    show.add_argument("--figure", default=None, metavar="FILE",
                      help="also draw the rate field with the city map (buildings, no-fly and "
                           "landing zones), the users, start and destination to FILE (.png, "
                           ".svg or .pdf, written atomically)")
    show.set_defaults(handler=cmd_scenario_show)

    validate = cmds.add_parser(
        "validate", help="check scenario files",
        description="Check scenario files; print 'OK: FILE (NAME)' for each valid one. Stops at "
                    "the first invalid file with one error line and exit status 2 (nothing on "
                    "stdout then). Warnings go to stderr and keep exit status 0.")
    _scenario_arg(validate, nargs="+")
    validate.set_defaults(handler=cmd_scenario_validate)

    export = cmds.add_parser(
        "export", help="print a preset's TOML file",
        description="Print a preset's TOML file to stdout, e.g. "
                    "'uavqirl scenario export paper-env1 > my.toml', to edit it.")
    export.add_argument("preset", metavar="PRESET", choices=preset_names(),
                        help="one of: " + ", ".join(preset_names()))
    export.set_defaults(handler=cmd_scenario_export)


def add_plan(sub: Any) -> None:
    """Add ``uavqirl plan`` to the subparsers."""
    p = sub.add_parser(
        "plan", help="exact optimal trajectory (ground truth)",
        description="Compute the exact optimum of an objective by dynamic programming and one "
                    "trajectory that attains it. 'return': the MDP's total reward under a "
                    "formulation; 'esutr': problem (3) of the paper, the mean sum rate of a "
                    "rebound-free flight that reaches the destination (whatever the "
                    "formulation). A team ('return' only): two UAVs get the exact team optimum "
                    "and, beside it, the best-response plan's value and the upper bound; "
                    "three to 8 UAVs the best-response plan with the certified interval "
                    "[lower bound, upper bound] on the optimum and its relative gap "
                    "(docs/multi.md).")
    _scenario_arg(p)
    p.add_argument("--objective", required=True, choices=OBJECTIVES,
                   help="what to maximise")
    p.add_argument("--formulation", choices=FORMULATIONS, default=None,
                   help="MDP formulation of the 'return' objective (default: the scenario's "
                        "[mdp] formulation, else 'paper')")
    p.add_argument("--json", action="store_true",
                   help="print a JSON object: objective, formulation, value, steps, "
                        "reached_destination, trajectory (list of [ix, iy], start included); "
                        "a team: trajectories (one list per UAV) instead of trajectory, and "
                        "lower_bound, upper_bound, gap, exact, bounds")
    p.add_argument("--no-progress", action="store_true",
                   help="no progress bar on stderr while a team is planned")
    p.set_defaults(handler=cmd_plan)
