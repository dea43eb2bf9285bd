"""The report of ``uavqirl tune ... --report DIR``: ``report.md`` and three figures per learner.

`write_report` writes, into one folder, per learner ``history-LEARNER.png`` (the objective of
every trial by trial number, the best so far, the defaults' value), ``importances-LEARNER.png``
(Optuna's hyperparameter importances, PED-ANOVA) and ``slice-LEARNER.png`` (the objective of
each complete trial against each searched hyperparameter), and ``report.md``, which says what
was tuned on what, with what budget, sampler, pruner and objective, gives each learner's trials,
best value and held-back comparison, the tuned hyperparameters beside the defaults, and embeds
the figures. Every file is written atomically (`uavqirl.experiments.storage.atomic`); everything
shown comes from the studies and the summary given.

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
- ``trial.user_attrs["speed"]``: the median greedy episodes to the threshold over the trial's
  runs, None for never; ``trial.user_attrs["wall_s"]``: its wall time (seconds).

``summary`` is plain data::

    {"command": str, "package_version": str, "scenarios": [str], "holdout_scenarios": [str],
     "formulations": [str], "sampler": str, "pruner": str, "objective": str,
     "budget": {"trials": int, "scenarios": int, "formulations": int, "seeds": int,
                "episodes": int, "runs_per_trial": int},
     "space": {learner: {name: {"scale": "log" | "logit" | "linear" | "categorical",
                                "low": float | None, "high": float | None, "values": list}}},
     "learners": {learner: {
         "study": str, "trials": {"complete": int, "pruned": int, "failed": int},
         "wall_s": float,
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

import io
import math
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import optuna
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator
from optuna.trial import FrozenTrial, TrialState

from uavqirl.experiments.storage.atomic import atomic_write_bytes, atomic_write_text
from uavqirl.model.numbers import format_number
from uavqirl.reporting.style import (
    COLUMN_WIDTH_IN,
    DOUBLE_COLUMN_WIDTH_IN,
    TICK_PT,
    TITLE_PT,
    algorithm_colour,
    algorithm_label,
    new_figure,
    ordered_algorithms,
    style_axes,
)

__all__ = [
    "DEFAULTS_COLOUR",
    "IMPORTANCE_METHOD",
    "PRUNED_COLOUR",
    "REPORT_NAME",
    "figure_names",
    "write_report",
]

REPORT_NAME = "report.md"
"""The report's file name in the folder."""
IMPORTANCE_METHOD = "PED-ANOVA"
"""How the importances are computed (`optuna.importance.PedAnovaImportanceEvaluator`)."""
PRUNED_COLOUR = "#999999"
"""Pruned trials' crosses."""
DEFAULTS_COLOUR = "#555555"
"""The defaults: their value's dashed line (history), their setting's dotted line (slices)."""
DPI = 200
"""The figures' resolution (dots per inch)."""
SLICE_COLUMNS = 3
"""Slice panels per row."""
_DIGITS = 3  # qualities: objective values, held-back comparison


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

def _quality(v: float | None) -> str:
    if v is None or math.isnan(v):
        return "-"
    if math.isinf(v):
        return "∞" if v > 0 else "-∞"
    return f"{v:.{_DIGITS}f}"


def _signed(v: float) -> str:
    return _quality(v) if math.isnan(v) or v < 0 else "+" + _quality(v)


def _value(v: Any) -> str:
    """A hyperparameter's value: numbers by `format_number`, anything else as text."""
    if isinstance(v, bool) or v is None:
        return str(v)
    if isinstance(v, int | float | np.integer | np.floating):
        return format_number(v.item() if isinstance(v, np.generic) else v)
    return str(v)


def _speed(v: float | None) -> str:
    return "never" if v is None or (isinstance(v, float) and math.isinf(v)) else _value(v)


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
        return "one of " + ", ".join(_value(v) for v in spec.get("values", []))
    low, high = spec.get("low"), spec.get("high")
    bounds = f"[{_value(low)}, {_value(high)}]" if low is not None and high is not None else ""
    return f"{scale} {bounds}".strip()


# Trials ----------------------------------------------------------------------------------------

def _trials(study: optuna.Study, state: TrialState) -> list[FrozenTrial]:
    return sorted(study.get_trials(deepcopy=False, states=(state,)), key=lambda t: t.number)


def _last_intermediate(trial: FrozenTrial) -> float | None:
    if not trial.intermediate_values:
        return None
    return float(trial.intermediate_values[max(trial.intermediate_values)])


def _searched(trial: FrozenTrial) -> Mapping[str, Any]:
    searched = trial.user_attrs.get("searched")
    return searched if isinstance(searched, Mapping) else {}


# Figures ---------------------------------------------------------------------------------------

def _save_png(fig: Figure, path: Path) -> Path:
    buffer = io.BytesIO()  # rendered whole first: a failed render touches no file
    fig.savefig(buffer, format="png", dpi=DPI, metadata={"Software": None})
    atomic_write_bytes(path, buffer.getvalue())
    return path


def _history_figure(learner: str, study: optuna.Study, defaults_value: float | None
                    ) -> Figure | None:
    complete = [t for t in _trials(study, TrialState.COMPLETE) if t.value is not None]
    pruned = [(t.number, v) for t in _trials(study, TrialState.PRUNED)
              if (v := _last_intermediate(t)) is not None]
    if not complete and not pruned:
        return None
    colour = algorithm_colour(learner)
    fig = new_figure(COLUMN_WIDTH_IN, 2.7)
    ax = fig.subplots()
    if pruned:
        ax.scatter([n for n, _ in pruned], [v for _, v in pruned], marker="x", s=16,
                   linewidths=0.9, color=PRUNED_COLOUR, label="pruned (last intermediate value)",
                   zorder=2)
    if complete:
        numbers = [t.number for t in complete]
        values = [float(t.value) for t in complete if t.value is not None]
        ax.scatter(numbers, values, s=12, color=colour, label="complete", zorder=3)
        best = list(np.maximum.accumulate(values))
        last = max([numbers[-1], *(n for n, _ in pruned)])
        ax.step([*numbers, last], [*best, best[-1]], where="post", color=colour, linewidth=1.2,
                label="best so far", zorder=4)
    if defaults_value is not None:
        ax.axhline(defaults_value, color=DEFAULTS_COLOUR, linestyle="--", linewidth=1.0,
                   label=f"defaults ({_quality(defaults_value)})", zorder=1)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("trial")
    ax.set_ylabel("objective")
    ax.set_title(f"{algorithm_label(learner)}: objective by trial")
    ax.grid(alpha=0.3, linewidth=0.5)
    style_axes(ax)
    fig.legend(loc="outside lower center", ncols=2, fontsize=TICK_PT, frameon=False)
    return fig


def _importances(study: optuna.Study) -> tuple[dict[str, float], list[str]]:
    """Optuna's importances (PED-ANOVA) and the messages of Optuna's warnings about them."""
    notes: list[str] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        # Optuna warns (UserWarning) where the importances come out equal: stated in the report.
        warnings.filterwarnings("always", message=".*importances will be equal",
                                category=UserWarning)
        importances = optuna.importance.get_param_importances(
            study, evaluator=optuna.importance.PedAnovaImportanceEvaluator())
    for w in caught:
        if issubclass(w.category, UserWarning) and "importances will be equal" in str(w.message):
            notes.append(str(w.message))
        else:  # anything else goes on as it came
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno, source=w.source)
    return dict(importances), list(dict.fromkeys(notes))


def _importances_figure(learner: str, importances: Mapping[str, float]) -> Figure:
    names = list(importances)[::-1]  # the largest at the top
    fig = new_figure(COLUMN_WIDTH_IN, 0.9 + 0.28 * len(names))
    ax = fig.subplots()
    bars = ax.barh(names, [importances[n] for n in names], color=algorithm_colour(learner),
                   height=0.6)
    ax.bar_label(bars, labels=[f"{importances[n]:.2f}" for n in names], padding=2,
                 fontsize=TICK_PT)
    ax.set_xlim(0, max(1.0, *importances.values()) * 1.12)
    ax.set_xlabel(f"importance ({IMPORTANCE_METHOD}, share of the total)")
    ax.set_title(f"{algorithm_label(learner)}: hyperparameter importances")
    ax.grid(axis="x", alpha=0.3, linewidth=0.5)
    style_axes(ax)
    return fig


def _logit(p: float) -> float:
    return math.log10(p / (1 - p))


def _expit(y: float) -> float:
    return 1 / (1 + 10**-y)


def _same(x: float) -> float:
    return x


def _exp10(y: float) -> float:
    return float(10**y)


_FORWARD: dict[str, Callable[[float], float]] = {"log": math.log10, "logit": _logit,
                                                 "linear": _same}
_BACKWARD: dict[str, Callable[[float], float]] = {"log": _exp10, "logit": _expit,
                                                  "linear": _same}


def _padded_limits(scale: str, low: Any, high: Any) -> tuple[float, float] | None:
    """The range [low, high] with 4 % margins in the axis' own scale (None: unbounded)."""
    if scale not in _FORWARD or not isinstance(low, int | float) \
            or not isinstance(high, int | float) or high <= low:
        return None
    if (scale == "log" and low <= 0) or (scale == "logit" and (low <= 0 or high >= 1)):
        return None
    a, b = _FORWARD[scale](float(low)), _FORWARD[scale](float(high))
    pad = 0.04 * (b - a)
    return _BACKWARD[scale](a - pad), _BACKWARD[scale](b + pad)


def _category(value: Any, choices: list[Any]) -> int:
    for i, c in enumerate(choices):
        if _value(c) == _value(value):  # by text: 1, 1.0 and True are three choices
            return i
    choices.append(value)  # a value the space does not list: after the others
    return len(choices) - 1


def _slice_panel(ax: Axes, name: str, spec: Mapping[str, Any], points: list[tuple[Any, float]],
                 best: tuple[Any, float] | None, default: Any, colour: str) -> None:
    """One hyperparameter's panel: ``points`` (value, objective), ``best`` starred."""
    scale = spec.get("scale", "linear")
    best_x: Any = None if best is None else best[0]
    default_x: Any = default
    if scale == "categorical":
        choices = list(spec.get("values", []))
        xs: list[float] = [_category(x, choices) for x, _ in points]
        best_x = None if best is None else _category(best[0], choices)
        default_x = None if default is None else _category(default, choices)
        ax.set_xticks(range(len(choices)), [_value(c) for c in choices])
        ax.set_xlim(-0.5, len(choices) - 0.5)
    else:
        xs = [float(x) for x, _ in points]
        if scale in ("log", "logit"):
            ax.set_xscale(scale)
        limits = _padded_limits(scale, spec.get("low"), spec.get("high"))
        if limits is not None:
            ax.set_xlim(*limits)
    ax.scatter(xs, [y for _, y in points], s=10, color=colour, alpha=0.75, zorder=3,
               label="complete trial")
    if best is not None:
        ax.scatter([best_x], [best[1]], s=50, marker="*", color="black", zorder=4, label="best")
    if isinstance(default_x, int | float) and not isinstance(default_x, bool):
        ax.axvline(default_x, color=DEFAULTS_COLOUR, linestyle=":", linewidth=1.0, zorder=1,
                   label="defaults")
    ax.set_xlabel(f"{name} ({scale})")
    ax.grid(alpha=0.3, linewidth=0.5)
    style_axes(ax)


def _slice_figure(learner: str, study: optuna.Study, space: Mapping[str, Mapping[str, Any]],
                  defaults: Mapping[str, Any], best_trial: int | None) -> Figure | None:
    complete = [t for t in _trials(study, TrialState.COMPLETE) if t.value is not None]
    names = [n for n in space if any(n in _searched(t) for t in complete)]
    if not names:
        return None
    columns = min(SLICE_COLUMNS, len(names))
    rows = math.ceil(len(names) / columns)
    width = COLUMN_WIDTH_IN if columns == 1 else DOUBLE_COLUMN_WIDTH_IN * columns / SLICE_COLUMNS
    fig = new_figure(max(width, COLUMN_WIDTH_IN), 0.6 + 1.9 * rows)
    axes = fig.subplots(rows, columns, squeeze=False, sharey=True)
    best = next((t for t in complete if t.number == best_trial), None)
    for i, name in enumerate(names):
        ax = axes[i // columns, i % columns]
        points = [(_searched(t)[name], float(t.value)) for t in complete
                  if name in _searched(t) and t.value is not None]
        best_point = (None if best is None or best.value is None or name not in _searched(best)
                      else (_searched(best)[name], float(best.value)))
        _slice_panel(ax, name, space[name], points, best_point, defaults.get(name),
                     algorithm_colour(learner))
        if i % columns == 0:
            ax.set_ylabel("objective")
    for j in range(len(names), rows * columns):
        axes[j // columns, j % columns].set_axis_off()
    fig.suptitle(f"{algorithm_label(learner)}: objective by hyperparameter (complete trials)",
                 fontsize=TITLE_PT)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    for ax in axes.flat[1:]:  # a panel may show what the first lacks (the defaults' line)
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.legend(handles, labels, loc="outside lower center", ncols=len(labels),
               fontsize=TICK_PT, frameon=False)
    return fig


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
        f"- Budget, the same for every learner: {format_number(budget['trials'])} trials; "
        f"each trial {format_number(budget['runs_per_trial'])} runs "
        f"({format_number(budget['scenarios'])} scenarios × "
        f"{format_number(budget['formulations'])} formulations × "
        f"{format_number(budget['seeds'])} seeds) of {format_number(budget['episodes'])} "
        "episodes",
        f"- Sampler: {summary['sampler']}; pruner: {summary['pruner']}",
        f"- Objective (maximised): {summary['objective']}", "",
    ]


def _results(summary: Mapping[str, Any], learners: Sequence[str]) -> list[str]:
    rows = []
    for a in learners:
        s = summary["learners"][a]
        best = s["best"]
        rows.append([
            algorithm_label(a), f"`{s['study']}`", format_number(s["trials"]["complete"]),
            format_number(s["trials"]["pruned"]), format_number(s["trials"]["failed"]),
            _seconds(s["wall_s"]),
            "-" if best is None else f"{_quality(best['value'])} (trial "
                                     f"{format_number(best['trial'])})",
            "-" if best is None else _speed(best["speed"]), _quality(s["defaults_value"])])
    out = ["## Results", "",
           "Trials, and the best trial's objective and speed (median greedy episodes to the "
           "threshold) beside the defaults' objective on the tuning scenarios:", ""]
    out += _table(["learner", "study", "complete", "pruned", "failed", "wall time",
                   "best value", "its speed", "defaults' value"], rows)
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
                     _quality(h["tuned"]), _quality(h["defaults"]), _signed(h["difference"]),
                     f"[{_quality(low)}, {_quality(high)}]", h["verdict"]])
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
                _value(s["defaults"][name]) if name in s["defaults"] else "-",
                _value(tuned[name]) if name in tuned else "-"])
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
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    figures: list[str] = ["## Figures", ""]
    for a in learners:
        study, entry = studies[a], summary["learners"][a]
        space = summary.get("space", {}).get(a, {})
        names = figure_names(a)
        complete = len(_trials(study, TrialState.COMPLETE))
        best = entry["best"]
        notes: dict[str, str] = {}
        drawn: dict[str, Figure | None] = {
            "history": _history_figure(a, study, entry["defaults_value"]),
            "slice": _slice_figure(a, study, space, entry["defaults"],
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
            importances, warned = _importances(study)
            drawn["importances"] = _importances_figure(a, importances) if importances else None
            if not importances:
                notes["importances"] = "Optuna found no parameter to assess."
            elif warned:
                notes["importances"] = "Optuna warned: " + " ".join(warned)
        for kind in ("history", "importances", "slice"):
            fig, path = drawn[kind], out / names[kind]
            if fig is None:
                path.unlink(missing_ok=True)  # no stale figure beside a report saying none
            else:
                written.append(_save_png(fig, path))
        figures += _figure_lines(a, {k: v is not None for k, v in drawn.items()}, notes,
                                 entry["defaults_value"])
    text = "\n".join([*_header(summary, learners), *_results(summary, learners),
                      *_hyperparameters(summary, learners), *figures]).rstrip() + "\n"
    report = out / REPORT_NAME
    atomic_write_text(report, text)
    return [*written, report]
