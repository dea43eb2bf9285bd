"""The report of ``uavqirl tune ... --report DIR``: ``report.md`` and three figures per learner.

`write_report` writes, into one folder, per learner ``history-LEARNER.png`` (the objective of
every trial by trial number, the best so far, the defaults' value), ``importances-LEARNER.png``
(Optuna's hyperparameter importances, PED-ANOVA) and ``slice-LEARNER.png`` (the objective of
each complete trial against each searched hyperparameter), and ``report.md``, which says what
was tuned on what, with what budget, sampler, pruner and objective, gives each learner's trials,
best value and held-back comparison, the tuned hyperparameters beside the defaults, and embeds
the figures (drawn by `uavqirl.studies.tuning.report_figures`). Every file is written
atomically (`uavqirl.experiments.storage.atomic`); everything shown comes from the studies and
the summary given.

The contract: what `write_report` reads
---------------------------------------
``studies`` maps each learner's id (``qirl``, ...) to its `optuna.Study`, maximised. Its trials
are COMPLETE, PRUNED, FAIL or RUNNING (RUNNING and FAIL trials are drawn nowhere):

- ``trial.value``: the objective (COMPLETE trials only);
- ``trial.intermediate_values``: ``{episode: value}`` reported to the pruner (a PRUNED trial is
  drawn at the value of its last episode);
- ``trial.user_attrs["searched"]``: ``{name: value}``, the decoded value of each searched
  hyperparameter (``trial.params`` hold Optuna's own coordinates, log10-odds maybe, and are
  never shown);
- ``trial.user_attrs["result"]``: what the trial recorded (`uavqirl.studies.tuning.engine.
  trial_result`: speed, wall time, training time, episodes played); the report reads the
  summary's figures instead.

``summary`` is plain data::

    {"command": str, "package_version": str, "scenarios": [str], "holdout_scenarios": [str],
     "formulations": [str], "sampler": str, "pruner": str, "objective": str,
     "budget": {"trials": int, "scenarios": int, "formulations": int, "seeds": int,
                "episodes": int, "runs_per_trial": int},
     "space": {learner: {name: {"scale": "log" | "logit" | "linear" | "categorical",
                                "low": float | None, "high": float | None, "values": list}}},
     "learners": {learner: {
         "study": str, "trials": {"complete": int, "pruned": int, "failed": int},
         "wall_s": float,   # the search's wall time (all sessions)
         "trials_s": float, # the trials' own time, summed over the workers
         "best": None | {"trial": int, "value": float, "speed": float | None,
                         "hyperparameters": {name: value}},
         "defaults": {name: value}, "defaults_value": float | None,
         "heldout": None | {"seeds": [int], "scenarios": [str], "tuned": float,
                            "defaults": float, "difference": float,
                            "interval": [float, float], "verdict": str, "rule": str}}}}

``budget`` is the same for every learner; ``space[learner]`` lists the searched
hyperparameters in their order (``low``/``high`` bound a numeric one, ``values`` are a
categorical one's choices in order); ``defaults_value`` is the objective of the defaults on the
tuning scenarios (None: not measured); ``heldout`` compares the tuned hyperparameters with the
defaults on the held-back scenarios and seeds, ``verdict`` and ``rule`` in words.

Where a figure cannot say anything (no complete trial; for the importances fewer than two
complete trials or a single searched hyperparameter), ``report.md`` says so instead and the
figure is not written (an older one of that name is removed). Optuna's warnings about the
importances (equal importances from too few distinct trials) are stated in the report too.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import optuna
from matplotlib.figure import Figure
from optuna.trial import TrialState

from uavqirl.experiments.storage.atomic import atomic_write_text
from uavqirl.model.numbers import counted, format_number
from uavqirl.reporting.style import algorithm_label, ordered_algorithms
from uavqirl.studies.tuning.report_figures import (
    IMPORTANCE_METHOD,
    history_figure,
    importances,
    importances_figure,
    quality_text,
    save_png,
    slice_figure,
    trials_in,
    value_text,
)

__all__ = ["REPORT_NAME", "figure_names", "write_report"]

REPORT_NAME = "report.md"
"""The report's file name in the folder."""


def figure_names(learner: str) -> dict[str, str]:
    """The file names of a learner's figures: ``{"history": "history-LEARNER.png", ...}``.

    Raises
    ------
    ValueError
        If ``learner`` cannot be part of a file name (empty, a path, ``.`` or ``..``).
    """
    if not learner or learner in (".", "..") or Path(learner).name != learner or "\\" in learner:
        raise ValueError(f"learner {learner!r} cannot name a file")
    return {kind: f"{kind}-{learner}.png" for kind in ("history", "importances", "slice")}


# Numbers and Markdown ------------------------------------------------------------------------

def _signed(v: float) -> str:
    return quality_text(v) if math.isnan(v) or v < 0 else "+" + quality_text(v)


def _speed(v: float | None) -> str:
    return "never" if v is None or (isinstance(v, float) and math.isinf(v)) else value_text(v)


def _seconds(v: float) -> str:
    return format_number(round(float(v), 1)) + " s"


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    out = ["| " + " | ".join(_cell(h) for h in header) + " |",
           "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in rows]
    return out


def _names(items: Sequence[str]) -> str:
    return ", ".join(f"`{x}`" for x in items) if items else "none"


def _searched_range(spec: Mapping[str, Any]) -> str:
    scale = spec.get("scale", "linear")
    if scale == "categorical":
        return "one of " + ", ".join(value_text(v) for v in spec.get("values", []))
    low, high = spec.get("low"), spec.get("high")
    if low is None or high is None:
        return str(scale)
    return f"{scale} [{value_text(low)}, {value_text(high)}]"


# Trials ----------------------------------------------------------------------------------------

# The report ------------------------------------------------------------------------------------

def _header(summary: Mapping[str, Any], learners: Sequence[str]) -> list[str]:
    budget = summary["budget"]
    return [
        "# Tuning report", "",
        f"Written by `{summary['command']}` (uavqirl {summary['package_version']}).", "",
        "## What was tuned", "",
        "- Learners: " + ", ".join(f"{algorithm_label(a)} (`{a}`)" for a in learners),
        f"- Tuning scenarios: {_names(summary['scenarios'])}",
        f"- Held-back scenarios: {_names(summary['holdout_scenarios'])}",
        f"- Formulations: {_names(summary['formulations'])}",
        f"- Budget, the same for every learner: {counted(budget['trials'], 'trial')} each; "
        f"each trial {counted(budget['runs_per_trial'], 'run')} "
        f"({counted(budget['scenarios'], 'scenario')} × "
        f"{counted(budget['formulations'], 'formulation')} × "
        f"{counted(budget['seeds'], 'seed')}) of {counted(budget['episodes'], 'episode')}",
        f"- Sampler: {summary['sampler']}; pruner: {summary['pruner']}" + other_pruners(summary),
        f"- Objective (maximised): {summary['objective']}", "",
    ]


def other_pruners(summary: Mapping[str, Any]) -> str:
    """The learners whose study ran another pruner than the tune's (the deep learners: none)."""
    other = [f"{algorithm_label(a)}: {e['pruner']}" for a, e in summary["learners"].items()
             if e.get("pruner", summary["pruner"]) != summary["pruner"]]
    if not other:
        return ""
    return (" (" + "; ".join(other) + ": a deep learner's trial trains each setting in one "
            "compiled call)")


def _results(summary: Mapping[str, Any], learners: Sequence[str]) -> list[str]:
    rows = []
    for a in learners:
        s = summary["learners"][a]
        best = s["best"]
        rows.append([
            algorithm_label(a), f"`{s['study']}`", format_number(s["trials"]["complete"]),
            format_number(s["trials"]["pruned"]), format_number(s["trials"]["failed"]),
            _seconds(s["wall_s"]), _seconds(s.get("trials_s", s["wall_s"])),
            "-" if best is None else f"{quality_text(best['value'])} (trial "
                                     f"{format_number(best['trial'])})",
            "-" if best is None else _speed(best["speed"]), quality_text(s["defaults_value"])])
    out = ["## Results", "",
           "Trials, the search's wall time and the trials' own time (summed over the "
           "workers), and the best trial's objective and speed (median greedy episodes to the "
           "threshold) beside the defaults' objective on the tuning scenarios:", ""]
    out += _table(["learner", "study", "complete", "pruned", "failed", "wall time",
                   "trials' time", "best value", "its speed", "defaults' value"], rows)
    out += ["", "### Held back", "",
            "The tuned hyperparameters against the defaults on the held-back scenarios and "
            "seeds (difference: tuned − defaults):", ""]
    rows, rules = [], []
    for a in learners:
        h = summary["learners"][a]["heldout"]
        if h is None:
            rows.append([algorithm_label(a), "-", "-", "-", "-", "-", "-", "not compared"])
            continue
        low, high = h["interval"]
        rows.append([algorithm_label(a), _names(h["scenarios"]), format_number(len(h["seeds"])),
                     quality_text(h["tuned"]), quality_text(h["defaults"]),
                     _signed(h["difference"]),
                     f"[{quality_text(low)}, {quality_text(high)}]", h["verdict"]])
        rules.append(h["rule"])
    out += _table(["learner", "scenarios", "seeds", "tuned", "defaults", "difference",
                   "interval", "verdict"], rows)
    for rule in dict.fromkeys(rules):
        out += ["", f"Verdict rule: {rule}"]
    return [*out, ""]


def _hyperparameters(summary: Mapping[str, Any], learners: Sequence[str]) -> list[str]:
    rows = []
    for a in learners:
        s = summary["learners"][a]
        space = summary.get("space", {}).get(a, {})
        tuned = {} if s["best"] is None else s["best"]["hyperparameters"]
        for name in dict.fromkeys([*space, *tuned, *s["defaults"]]):
            rows.append([
                algorithm_label(a), f"`{name}`",
                _searched_range(space[name]) if name in space else "not searched",
                value_text(s["defaults"][name]) if name in s["defaults"] else "-",
                value_text(tuned[name]) if name in tuned else "-"])
    return ["## Hyperparameters", "",
            "The best trial's hyperparameters beside the defaults (searched: the scale and "
            "range):", "",
            *_table(["learner", "hyperparameter", "searched", "defaults", "tuned"], rows), ""]


def _figure_lines(learner: str, written: Mapping[str, bool], notes: Mapping[str, str],
                  defaults_value: float | None) -> list[str]:
    names = figure_names(learner)
    label = algorithm_label(learner)
    texts = {
        "history": "The objective of each trial by trial number (dots: complete; crosses: "
                   "pruned, at their last intermediate value; failed trials left out) and the "
                   "best so far (step line)"
                   + (", the defaults' value dashed." if defaults_value is not None else "."),
        "importances": f"How much each hyperparameter mattered to reaching the best objectives "
                       f"({IMPORTANCE_METHOD} importances of Optuna, shares of 1).",
        "slice": "The objective of each complete trial against each searched hyperparameter "
                 "(its decoded value, on its scale); the best trial starred, the defaults "
                 "dotted.",
    }
    out = [f"### {label}", ""]
    for kind, text in texts.items():
        if written[kind]:
            out += [f"![{label}: {kind}]({names[kind]})", "", text
                    + (f" {notes[kind]}" if kind in notes else ""), ""]
        else:
            out += [f"No {kind} figure: {notes[kind]}", ""]
    return out


def write_report(folder: str | Path, studies: Mapping[str, optuna.Study],
                 summary: Mapping[str, Any]) -> list[Path]:
    """Write the tuning report: ``report.md`` and each learner's figures, into ``folder``.

    Parameters
    ----------
    folder : str or Path
        Where the files go (created if missing). Files of the same names are replaced; a
        learner's figure that cannot be drawn this time is removed if an older one is there.
    studies : Mapping[str, optuna.Study]
        Each learner's study (maximised), by learner id; the module's docstring says what its
        trials carry.
    summary : Mapping[str, Any]
        The tuning's plain-data summary (the module's docstring gives its keys); it has an
        entry in ``summary["learners"]`` for every learner of ``studies``.

    Returns
    -------
    list of Path
        The files written: each learner's figures (registry order: history, importances,
        slice, those drawn), then ``report.md``.

    Raises
    ------
    ValueError
        If ``studies`` is empty, a learner lacks its summary entry, or its id cannot name a
        file.
    """
    if not studies:
        raise ValueError("no study to report")
    learners = ordered_algorithms(studies)
    missing = [a for a in learners if a not in summary["learners"]]
    if missing:
        raise ValueError(f"the summary has no entry for learner(s) {', '.join(missing)}")
    files = {a: figure_names(a) for a in learners}  # every id checked before a file is written
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    figures: list[str] = ["## Figures", ""]
    for a in learners:
        study, entry = studies[a], summary["learners"][a]
        space = summary.get("space", {}).get(a, {})
        names = files[a]
        complete = len(trials_in(study, TrialState.COMPLETE))
        best = entry["best"]
        notes: dict[str, str] = {}
        drawn: dict[str, Figure | None] = {
            "history": history_figure(a, study, entry["defaults_value"]),
            "slice": slice_figure(a, study, space, entry["defaults"],
                                  None if best is None else best["trial"]),
        }
        if drawn["history"] is None:
            notes["history"] = "no trial has a value (none complete, none pruned after a report)."
        if drawn["slice"] is None:
            notes["slice"] = "no complete trial has searched hyperparameters."
        if complete < 2:
            notes["importances"] = (f"{format_number(complete)} complete trial(s); importances "
                                    "need at least 2.")
            drawn["importances"] = None
        elif len(space) == 1:
            notes["importances"] = (f"a single hyperparameter (`{next(iter(space))}`) was "
                                    "searched; it has all the importance.")
            drawn["importances"] = None
        else:
            found, warned = importances(study)
            drawn["importances"] = importances_figure(a, found) if found else None
            if not found:
                notes["importances"] = "Optuna found no parameter to assess."
            elif warned:
                notes["importances"] = "Optuna warned: " + " ".join(warned)
        for kind in ("history", "importances", "slice"):
            fig, path = drawn[kind], out / names[kind]
            if fig is None:
                path.unlink(missing_ok=True)  # no stale figure beside a report saying none
            else:
                written.append(save_png(fig, path))
        figures += _figure_lines(a, {k: v is not None for k, v in drawn.items()}, notes,
                                 entry["defaults_value"])
    text = "\n".join([*_header(summary, learners), *_results(summary, learners),
                      *_hyperparameters(summary, learners), *figures]).rstrip() + "\n"
    report = out / REPORT_NAME
    atomic_write_text(report, text)
    return [*written, report]
