"""The report's comparison of worlds: each scenario beside its twin in the paper's world.

A suite that changes the world (``reproduce --suite realistic``) records in ``meta.json`` the
paper-world scenario each of its scenarios is compared with (``suite_twins``: scenario -> twin;
the same layout under the paper's unit-noise free-space radio). `worlds_section` then writes,
from the run tables, the verdict records and the scenarios alone:

- the rate fields' shape: range, min/max ratio, the peak and the lowest cell, and the quality
  floor of a flight without a rebound (`quality_floors`), beside the twin's;
- each learner's median final quality per setting, beside the twin's;
- the headline verdicts (at the report's threshold: the speed claims under the paper's metric
  and ours, C3 and C4 on final quality) of each setting, with the twin's where they differ, and
  a count of the verdicts that change.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from uavqirl.model.scenarios.scenario import Scenario
from uavqirl.reporting.document import Document
from uavqirl.reporting.judgement.claims import CLAIMS, FINAL_QUALITY, SPEED_CLAIMS
from uavqirl.reporting.judgement.verdicts import OUR_METRIC, PAPER_METRIC, find_record
from uavqirl.reporting.numbers.data import ReportData, ReportTables, scenario_of
from uavqirl.reporting.numbers.frames import DEFAULT_TUNING, of_tuning, tunings
from uavqirl.reporting.style import algorithm_label, ordered_algorithms

__all__ = ["TWINS_KEY", "field_shape", "quality_floors", "radio_text", "worlds_section"]

TWINS_KEY = "suite_twins"
"""The ``meta.json`` key of a suite's twins: scenario name -> its paper-world scenario."""


def field_shape(scenario: Scenario) -> dict[str, Any]:
    """The shape of a scenario's rate field R (bit/s, the expected field).

    Keys: ``low`` and ``high`` (bit/s), ``ratio`` (low / high), ``peak`` and ``lowest`` (the
    cells [ix, iy] of the largest and the smallest rate; ties to the first in flat order).
    """
    field = scenario.reward_field()
    peak = np.unravel_index(int(np.argmax(field)), field.shape)
    lowest = np.unravel_index(int(np.argmin(field)), field.shape)
    low, high = float(field.min()), float(field.max())
    return {"low": low, "high": high, "ratio": low / high if high > 0 else float("nan"),
            "peak": [int(peak[0]), int(peak[1])], "lowest": [int(lowest[0]), int(lowest[1])]}


def radio_text(scenario: Scenario) -> str:
    """The radio of a scenario in a few words: model, LoS mode, fading and its rewards."""
    parts = [scenario.channel_model]
    if scenario.channel_environment:
        parts[0] += f" ({scenario.channel_environment})"
    parts.append(scenario.los_mode)
    if scenario.fading != "none":
        fading = scenario.fading
        if scenario.rician_k_db is not None:
            fading += f" K {scenario.rician_k_db:g} dB"
        parts.append(f"{fading}, {scenario.fading_rewards} rewards")
    noise = {f"{u.noise_w:.3g} W" for u in scenario.users}
    parts.append("noise " + "/".join(sorted(noise)))
    return ", ".join(parts)


def quality_floors(t: ReportTables, scenario: Scenario, low: float) -> dict[str, float]:
    """The least greedy quality of a flight without a rebound, per formulation in the optima.

    ``paper``: ``max_steps * low / optimum return`` (a flight of every step, none of them a
    rebound, earns at least the lowest rate each step); ``arrive``: ``low / ESUTR optimum`` (an
    arriving flight without a rebound). ``low`` is the field's lowest rate.
    """
    out = {}
    opt = t.optima[t.optima["scenario"] == scenario.name]
    for _, o in opt.iterrows():
        if o["formulation"] == "paper" and float(o["optimum_return"]) > 0:
            out["paper"] = min(1.0, scenario.max_steps * low / float(o["optimum_return"]))
        elif o["formulation"] == "arrive" and float(o["esutr_optimum"]) > 0:
            out["arrive"] = min(1.0, low / float(o["esutr_optimum"]))
    return out


def _median_quality(t: ReportTables, algorithm: str, scenario: str, formulation: str
                    ) -> float | None:
    runs = of_tuning(t.runs)  # the first hyperparameter set ("tuned" where present)
    q = runs[(runs["algorithm"] == algorithm) & (runs["scenario"] == scenario)
             & (runs["formulation"] == formulation)]["quality"]
    return float(np.median(q)) if len(q) else None


def _q(value: float | None) -> str:
    return "—" if value is None else f"{value:.3f}"


def _headline(records: Sequence[Mapping[str, Any]], scenario: str, formulation: str,
              threshold: float, tuning: str = DEFAULT_TUNING) -> dict[tuple[str, str], str]:
    """The headline verdicts of one setting under one tuning: (claim, metric) -> verdict."""
    out = {}
    setting = (scenario, formulation, tuning)
    for claim in CLAIMS:
        metrics = (PAPER_METRIC, OUR_METRIC) if claim in SPEED_CLAIMS else (FINAL_QUALITY,)
        for metric in metrics:
            r = find_record(records, claim, setting, metric,
                            None if metric == FINAL_QUALITY else threshold)
            if r is not None:
                out[(claim, metric)] = str(r["verdict"])
    return out


def worlds_section(doc: Document, data: ReportData, t: ReportTables,
                   records: Sequence[Mapping[str, Any]], threshold: float) -> None:
    """The section "Beside the paper's world" (nothing where ``meta.json`` names no twins)."""
    twins: Mapping[str, str] = data.meta.get(TWINS_KEY) or {}
    present = set(t.runs["scenario"])
    pairs = [(s, w) for s, w in twins.items() if s in present and w in present and s != w]
    if not pairs:
        return
    doc.h(2, "Beside the paper's world")
    doc.p("Each scenario of this suite beside its twin in the paper's world (the same layout, "
          "grid, UAV and rewards under the paper's radio: free space, unit noise): the shape "
          "of the rate field R (the expected field: what the planner, quality and the "
          "checkpoints use), each learner's median final quality (greedy rollout over the "
          "exact optimum, over the seeds) and the headline verdicts. The verdicts are decided "
          "by the same rules as above; a twin's verdict is shown where it differs.")
    names = list(dict.fromkeys([w for _, w in pairs] + [s for s, _ in pairs]))
    shapes = {name: field_shape(scenario_of(data, name)) for name in names}
    rows = []
    for name in names:
        sc = scenario_of(data, name)
        shape = shapes[name]
        floors = quality_floors(t, sc, shape["low"])
        rows.append([name, radio_text(sc), f"{shape['low']:.4g} .. {shape['high']:.4g}",
                     f"{shape['ratio']:.3f}", str(shape["peak"]), str(shape["lowest"]),
                     " / ".join(_q(floors.get(f)) for f in ("paper", "arrive"))])
    doc.table(["scenario", "radio", "R (bit/s)", "min/max", "peak cell", "lowest cell",
               "quality floor (paper / arrive)"], rows)
    doc.p("Quality floor: the least quality a greedy flight can have without a rebound (under "
          "`paper`: floor(E/T) steps at the lowest rate over the exact optimum return; under "
          "`arrive`: an arriving flight's ESUTR is at least the lowest rate, over the ESUTR "
          f"optimum). Where a floor is at or above θ = {threshold:g}, every such flight "
          "reaches θ, and the speed claims under the greedy metric are decided at the first "
          "checkpoint by construction, not by learning: read them with the floor in mind.")
    moved = [s for s, w in pairs if shapes[s]["peak"] != shapes[w]["peak"]]
    flatter = [s for s, w in pairs if shapes[s]["ratio"] > shapes[w]["ratio"]]
    doc.p(f"{len(flatter)} of {len(pairs)} scenarios have a flatter field than their twin "
          "(a higher min/max ratio: the log in the rate compresses the differences between "
          "cells once the SNR is far above 1); the peak moves in "
          + (", ".join(moved) if moved else "none of them") + ".")

    algorithms = ordered_algorithms(t.runs["algorithm"].unique())
    formulations = list(dict.fromkeys(t.runs["formulation"]))
    several = len(tunings(t.runs)) > 1
    first = tunings(t.runs)[0]  # the set the section shows ("tuned" where present)
    rows = []
    for s, w in pairs:
        for f in formulations:
            cells = []
            for a in algorithms:
                mine, theirs = _median_quality(t, a, s, f), _median_quality(t, a, w, f)
                cells.append(f"{_q(mine)} ({_q(theirs)})")
            rows.append([f"{s} · {f}", *cells])
    doc.table(["setting", *[algorithm_label(a) for a in algorithms]], rows)
    doc.p("Median final quality over the seeds, the twin's in parentheses"
          + (f"; here and below, of the hyperparameter set `{first}`." if several else "."))

    keys = [(c, m) for c in CLAIMS
            for m in ((PAPER_METRIC, OUR_METRIC) if c in SPEED_CLAIMS else (FINAL_QUALITY,))]
    rows = []
    changed = total = 0
    for s, w in pairs:
        for f in formulations:
            own = _headline(records, s, f, threshold, first)
            twin = _headline(records, w, f, threshold, first)
            cells = []
            for key in keys:
                verdict, other = own.get(key), twin.get(key)
                if verdict is None:
                    cells.append("—")
                    continue
                total += 1
                if other is not None and other != verdict:
                    changed += 1
                    cells.append(f"{verdict} (paper: {other})")
                else:
                    cells.append(verdict)
            rows.append([f"{s} · {f}", *cells])
    doc.table(["setting", *[f"{c} {m}" for c, m in keys]], rows)
    doc.p(f"Headline verdicts at θ = {threshold:g}: {changed} of {total} differ from the twin's "
          "in the paper's world.")
