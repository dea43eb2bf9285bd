"""The figures of the tuning report: each learner's trials, importances and slices.

`history_figure` draws the objective of every trial of a study by trial number and the best
so far, `importances_figure` Optuna's hyperparameter importances (`importances`: PED-ANOVA),
`slice_figure` the objective of each complete trial against each searched hyperparameter, on
the hyperparameter's scale. `uavqirl.studies.tuning.report` says what the studies' trials carry
and writes the figures (`save_png`) beside ``report.md``. Learners are named and coloured by
the registry (`uavqirl.reporting.style`).
"""

from __future__ import annotations

import io
import math
import warnings
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import optuna
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator, NullFormatter
from optuna.trial import FrozenTrial, TrialState

from uavqirl.experiments.storage.atomic import atomic_write_bytes
from uavqirl.model.numbers import format_number
from uavqirl.reporting.style import (
    COLUMN_WIDTH_IN,
    DOUBLE_COLUMN_WIDTH_IN,
    TICK_PT,
    TITLE_PT,
    algorithm_colour,
    algorithm_label,
    new_figure,
    style_axes,
)
from uavqirl.studies.tuning.engine import trial_searched

__all__ = [
    "DEFAULTS_COLOUR",
    "DPI",
    "IMPORTANCE_METHOD",
    "PRUNED_COLOUR",
    "QUALITY_DIGITS",
    "SLICE_COLUMNS",
    "history_figure",
    "importances",
    "importances_figure",
    "quality_text",
    "save_png",
    "searched_values",
    "slice_figure",
    "trials_in",
    "value_text",
]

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
QUALITY_DIGITS = 3
"""Decimals of a quality (objective values, the held-back comparison)."""


# Numbers and trials ----------------------------------------------------------------------------

def quality_text(v: float | None) -> str:
    """A quality (an objective value) to `QUALITY_DIGITS` decimals; ``-`` for None or NaN."""
    if v is None or math.isnan(v):
        return "-"
    if math.isinf(v):
        return "∞" if v > 0 else "-∞"
    return f"{v:.{QUALITY_DIGITS}f}"


def value_text(v: Any) -> str:
    """A hyperparameter's value: numbers by `format_number`, anything else as text."""
    if isinstance(v, bool) or v is None:
        return str(v)
    if isinstance(v, int | float | np.integer | np.floating):
        return format_number(v.item() if isinstance(v, np.generic) else v)
    return str(v)


def trials_in(study: optuna.Study, state: TrialState) -> list[FrozenTrial]:
    """The trials of ``study`` in ``state``, by trial number."""
    return sorted(study.get_trials(deepcopy=False, states=(state,)), key=lambda t: t.number)


def _last_intermediate(trial: FrozenTrial) -> float | None:
    if not trial.intermediate_values:
        return None
    return float(trial.intermediate_values[max(trial.intermediate_values)])


def searched_values(trial: FrozenTrial) -> Mapping[str, Any]:
    """A trial's decoded searched hyperparameters (``{}``: none).

    `uavqirl.studies.tuning.engine.trial_searched`: kept with the trial's result.
    """
    return trial_searched(trial)


# Figures ---------------------------------------------------------------------------------------

def save_png(fig: Figure, path: Path) -> Path:
    """Write ``fig`` as a PNG (`DPI`) to ``path``, atomically, rendered whole first."""
    buffer = io.BytesIO()  # rendered whole first: a failed render touches no file
    fig.savefig(buffer, format="png", dpi=DPI, metadata={"Software": None},
                bbox_inches="tight", pad_inches=0.05)  # long labels are not cut off
    atomic_write_bytes(path, buffer.getvalue())
    return path


def history_figure(learner: str, study: optuna.Study, defaults_value: float | None
                   ) -> Figure | None:
    """The objective of each trial by trial number, the best so far, the defaults' value.

    Parameters
    ----------
    learner : str
        The learner's id (its label titles the figure, its colour draws it).
    study : optuna.Study
        Its study: COMPLETE trials are dots at their value, PRUNED ones grey crosses at their
        last intermediate value; FAIL and RUNNING trials are left out.
    defaults_value : float or None
        The defaults' objective, a dashed horizontal line (None: no line).

    Returns
    -------
    Figure or None
        The figure, or None where no trial has a value to draw.
    """
    complete = [t for t in trials_in(study, TrialState.COMPLETE) if t.value is not None]
    pruned = [(t.number, v) for t in trials_in(study, TrialState.PRUNED)
              if (v := _last_intermediate(t)) is not None]
    if not complete and not pruned:
        return None
    colour = algorithm_colour(learner)
    fig = new_figure(COLUMN_WIDTH_IN, 2.7)
    ax = fig.subplots()
    if complete:
        ax.scatter([t.number for t in complete], [float(t.value) for t in complete
                                                  if t.value is not None],
                   s=12, color=colour, label="complete", zorder=3)
    if pruned:
        ax.scatter([n for n, _ in pruned], [v for _, v in pruned], marker="x", s=16,
                   linewidths=0.9, color=PRUNED_COLOUR, label="pruned (last intermediate value)",
                   zorder=2)
    if complete:
        numbers = [t.number for t in complete]
        best = list(np.maximum.accumulate([float(t.value) for t in complete
                                           if t.value is not None]))
        last = max([numbers[-1], *(n for n, _ in pruned)])
        ax.step([*numbers, last], [*best, best[-1]], where="post", color=colour, linewidth=1.2,
                label="best so far", zorder=4)
    if defaults_value is not None:
        ax.axhline(defaults_value, color=DEFAULTS_COLOUR, linestyle="--", linewidth=1.0,
                   label=f"defaults ({quality_text(defaults_value)})", zorder=1)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("trial")
    ax.set_ylabel("objective")
    ax.set_title(f"{algorithm_label(learner)}: objective by trial")
    ax.grid(alpha=0.3, linewidth=0.5)
    style_axes(ax)
    fig.legend(loc="outside lower center", ncols=2, fontsize=TICK_PT, frameon=False)
    return fig


def importances(study: optuna.Study) -> tuple[dict[str, float], list[str]]:
    """Optuna's hyperparameter importances of a study, and Optuna's warnings about them.

    Parameters
    ----------
    study : optuna.Study
        A study with at least one complete trial.

    Returns
    -------
    dict of str to float
        `optuna.importance.get_param_importances` with the PED-ANOVA evaluator: each of
        Optuna's parameters' share of the importance (they sum to 1), largest first.
    list of str
        The messages of Optuna's warnings that the importances came out equal (too few
        trials, or too few distinct values); other warnings are passed on as they came.
    """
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


def importances_figure(learner: str, importances: Mapping[str, float]) -> Figure:
    """Horizontal bars of a learner's importances (as `importances` gives them), largest on top.

    Parameters
    ----------
    learner : str
        The learner's id (its label titles the figure, its colour fills the bars).
    importances : Mapping[str, float]
        Each hyperparameter's share, largest first; not empty.

    Returns
    -------
    Figure
        The figure, each bar labelled with its share.
    """
    names = list(importances)[::-1]  # the largest at the top
    fig = new_figure(COLUMN_WIDTH_IN, 0.9 + 0.28 * len(names))
    ax = fig.subplots()
    bars = ax.barh(names, [importances[n] for n in names], color=algorithm_colour(learner),
                   height=0.6)
    ax.bar_label(bars, labels=[f"{importances[n]:.2f}" for n in names], padding=2,
                 fontsize=TICK_PT)
    ax.set_xlim(0, max(1.0, *importances.values()) * 1.12)
    ax.set_xlabel(f"share of the importance ({IMPORTANCE_METHOD})")
    ax.set_title(f"{algorithm_label(learner)}: importances")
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


def _logit_ticks(ax: Axes) -> None:
    """Plain decimal ticks on a logit axis: 0.001, 0.01, 0.1, 0.5, 0.9, 0.99, 0.999, ..."""
    low, high = ax.get_xlim()
    decades = [10.0**-k for k in range(12, 0, -1)]
    ticks = [p for p in (*decades, 0.5, *(1 - d for d in decades[::-1])) if low <= p <= high]
    if len(ticks) > 7:  # every other decade, 0.5 kept
        ticks = [p for i, p in enumerate(ticks) if p == 0.5 or (i - ticks.index(0.5)) % 2 == 0]
    ax.set_xticks(ticks, [f"{p:.12g}" for p in ticks], rotation=45 if len(ticks) > 4 else 0)
    ax.xaxis.set_minor_formatter(NullFormatter())


def _category(value: Any, choices: list[Any]) -> int:
    for i, c in enumerate(choices):
        if value_text(c) == value_text(value):  # by text: 1, 1.0 and True are three choices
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
        ax.set_xticks(range(len(choices)), [value_text(c) for c in choices])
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
    if scale == "logit":
        _logit_ticks(ax)
    if best is not None:
        ax.scatter([best_x], [best[1]], s=50, marker="*", color="black", zorder=4, label="best")
    if isinstance(default_x, int | float) and not isinstance(default_x, bool):
        ax.axvline(default_x, color=DEFAULTS_COLOUR, linestyle=":", linewidth=1.0, zorder=1,
                   label="defaults")
    ax.set_xlabel(f"{name} ({scale})")
    ax.grid(alpha=0.3, linewidth=0.5)
    style_axes(ax)


def slice_figure(learner: str, study: optuna.Study, space: Mapping[str, Mapping[str, Any]],
                 defaults: Mapping[str, Any], best_trial: int | None) -> Figure | None:
    """One panel per searched hyperparameter: each complete trial's objective by its value.

    Parameters
    ----------
    learner : str
        The learner's id (its label titles the figure, its colour draws the trials).
    study : optuna.Study
        Its study; a trial's value of a hyperparameter is ``user_attrs["searched"][name]``.
    space : Mapping[str, Mapping[str, Any]]
        The searched hyperparameters in order (``summary["space"][learner]``): each panel's
        x axis follows its ``scale`` (``log``, ``logit``, ``linear``; ``categorical``: its
        ``values`` as categories, in order) over its range [``low``, ``high``].
    defaults : Mapping[str, Any]
        The defaults: a numeric one is a dotted vertical line.
    best_trial : int or None
        The number of the best trial, starred (None: none).

    Returns
    -------
    Figure or None
        The figure, or None where no complete trial has a searched value.
    """
    complete = [t for t in trials_in(study, TrialState.COMPLETE) if t.value is not None]
    names = [n for n in space if any(n in searched_values(t) for t in complete)]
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
        points = [(searched_values(t)[name], float(t.value)) for t in complete
                  if name in searched_values(t) and t.value is not None]
        best_values = {} if best is None else searched_values(best)
        best_point = (None if best is None or best.value is None or name not in best_values
                      else (best_values[name], float(best.value)))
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
