"""Fig. 3(a), the accumulated reward (return) per training episode, and its statistics.

`fig3a_returns` draws, per panel (scenario x formulation) and algorithm, the mean over seeds of
each seed's trailing moving average (`moving_average`) and its t-interval band across seeds
(`mean_ci_by_episode`), with the exact optimum return. Artists carry a ``gid``:
``mean:ALGORITHM``, ``band:ALGORITHM``, ``optimum``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator
from numpy.typing import ArrayLike, NDArray

from uavqirl.reporting.frames import as_frame
from uavqirl.reporting.statistics import t_quantile
from uavqirl.reporting.style import (
    ALGORITHM_LINESTYLES,
    COLUMN_WIDTH_IN,
    OPTIMUM_COLOUR,
    TICK_PT,
    algorithm_colour,
    algorithm_label,
    new_figure,
    ordered_algorithms,
    style_axes,
)

__all__ = ["fig3a_returns", "mean_ci_by_episode", "moving_average"]


# ---------------------------------------------------------------------------------------------
# Statistics over seeds
# ---------------------------------------------------------------------------------------------
def moving_average(values: ArrayLike, window: int) -> NDArray[np.float64]:
    """Trailing moving average: ``out[i]`` is the mean of ``values[max(0, i-window+1) : i+1]``.

    The first ``window - 1`` entries average what is there (an expanding window). ``window = 1``
    returns the values. NaN entries (a seed with fewer episodes) stay NaN and are not averaged in.
    """
    if window < 1:
        raise ValueError(f"window = {window}: must be an integer >= 1")
    x = np.asarray(values, dtype=np.float64)
    ok = np.isfinite(x)
    csum = np.concatenate([[0.0], np.cumsum(np.where(ok, x, 0.0))])
    ccount = np.concatenate([[0], np.cumsum(ok)])
    hi = np.arange(1, x.size + 1)
    lo = np.maximum(hi - window, 0)
    count = ccount[hi] - ccount[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        out = (csum[hi] - csum[lo]) / count
    out[~ok] = np.nan
    return np.asarray(out, dtype=np.float64)


def mean_ci_by_episode(episodes: pd.DataFrame, smoothing: int = 20, confidence: float = 0.95
                       ) -> pd.DataFrame:
    """Per episode, across seeds: mean of the smoothed returns and its t-interval half-width.

    ``episodes`` holds one algorithm's rows of one scenario and formulation (columns seed,
    episode, return). Each seed's returns are smoothed with `moving_average` (``smoothing``
    episodes), then at each episode: mean m, sample standard deviation s (ddof 1) and number of
    seeds n; the interval is m +- t_{(1+confidence)/2, n-1} s / sqrt(n) (NaN where n < 2).
    Returns a frame indexed by episode with columns mean, half_width, n.
    """
    wide = episodes.pivot_table(index="episode", columns="seed", values="return",
                                aggfunc="first").sort_index()
    smooth = np.column_stack([moving_average(wide[c].to_numpy(), smoothing)
                              for c in wide.columns])
    n = np.isfinite(smooth).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.nansum(smooth, axis=1) / n
        dev = np.where(np.isfinite(smooth), smooth - mean[:, None], 0.0)
        sd = np.sqrt((dev**2).sum(axis=1) / (n - 1))
        tq = t_quantile(0.5 + confidence / 2.0, np.maximum(n - 1, 1))
        half = np.where(n >= 2, tq * sd / np.sqrt(n), np.nan)
    return pd.DataFrame({"mean": mean, "half_width": half, "n": n},
                        index=pd.Index(wide.index.to_numpy(), name="episode"))


# ---------------------------------------------------------------------------------------------
# Fig. 3(a): accumulated reward per episode
# ---------------------------------------------------------------------------------------------
def fig3a_returns(episodes: Any, optima: Any, *, smoothing: int = 20, confidence: float = 0.95,
                  width_in: float = COLUMN_WIDTH_IN, height_in: float | None = None) -> Figure:
    """Fig. 3(a): the return of each training episode, one panel per scenario x formulation.

    Rows are scenarios, columns formulations. Per algorithm: the mean over seeds of each seed's
    trailing moving average of ``smoothing`` episodes (default 20; 1 = no smoothing), and a band
    of its ``confidence`` (default 95 %) t-interval across seeds, mean +- t_{n-1} s / sqrt(n)
    (`mean_ci_by_episode`; no band where fewer than 2 seeds have the episode). The dashed black
    line is the exact optimum return of the panel's formulation (``optima.optimum_return``).
    Returns are behaviour-policy returns (exploration included), in physical units: the sum over
    the episode's steps of the rewards in bit/s, arrival bonus included.
    """
    ep = as_frame(episodes, ("algorithm", "scenario", "formulation", "seed", "episode", "return"),
                  "episodes")
    opt = as_frame(optima, ("scenario", "formulation", "optimum_return"), "optima")
    scenarios = sorted(ep["scenario"].unique())
    present = set(ep["formulation"].unique())  # unique() first: fast on Arrow-backed strings
    formulations = [f for f in ("paper", "arrive") if f in present]
    formulations += sorted(present - set(formulations))
    nrows, ncols = len(scenarios), len(formulations)
    if nrows == 0:
        raise ValueError("episodes: no rows to plot")
    height = height_in if height_in is not None else 0.55 + 1.45 * nrows
    fig = new_figure(width_in, height)
    axes = fig.subplots(nrows, ncols, squeeze=False, sharex=True)
    algorithms = ordered_algorithms(ep["algorithm"].unique())
    # One pass over the rows (a boolean mask per panel and algorithm scans them all each time).
    groups = dict(iter(ep[["algorithm", "scenario", "formulation", "seed", "episode", "return"]]
                       .groupby(["scenario", "formulation", "algorithm"], sort=False)))
    for r, scenario in enumerate(scenarios):
        for c, formulation in enumerate(formulations):
            ax = axes[r][c]
            for algorithm in algorithms:
                rows = groups.get((scenario, formulation, algorithm))
                if rows is None or rows.empty:
                    continue
                stats = mean_ci_by_episode(rows, smoothing, confidence)
                x = stats.index.to_numpy(dtype=np.float64)
                colour = algorithm_colour(algorithm)
                style = ALGORITHM_LINESTYLES.get(algorithm, "-")
                (line,) = ax.plot(x, stats["mean"].to_numpy(), color=colour, ls=style,
                                  lw=0.9, label=algorithm_label(algorithm),
                                  zorder=3.5 if style != "-" else 3)
                line.set_gid(f"mean:{algorithm}")
                ok = np.isfinite(stats["half_width"].to_numpy())
                if ok.any():
                    m = stats["mean"].to_numpy()
                    h = stats["half_width"].to_numpy()
                    band = ax.fill_between(x, m - h, m + h, where=ok, color=colour, alpha=0.22,
                                           lw=0, zorder=2)
                    band.set_gid(f"band:{algorithm}")
            ref = opt[(opt["scenario"] == scenario) & (opt["formulation"] == formulation)]
            if not ref.empty:
                line = ax.axhline(float(ref["optimum_return"].iloc[0]), color=OPTIMUM_COLOUR,
                                  ls=(0, (4, 2)), lw=0.9, label="exact optimum", zorder=4)
                line.set_gid("optimum")
            ax.set_title(f"{scenario}, {formulation}", pad=2)
            ax.yaxis.set_major_locator(MaxNLocator(5))
            ax.xaxis.set_major_locator(MaxNLocator(4, integer=True))
            ax.grid(True, lw=0.3, alpha=0.5)
            if r == nrows - 1:
                ax.set_xlabel("episode")
            if c == 0:
                ax.set_ylabel("return (bit/s × steps)")
            style_axes(ax)
    handles, labels = _unique_legend(axes)
    smooth_note = f"mean of {smoothing}-episode moving averages" if smoothing > 1 else "mean"
    fig.legend(handles, labels, loc="outside upper center", ncols=2, fontsize=TICK_PT,
               frameon=False, handlelength=1.6, columnspacing=1.0,
               title=f"{smooth_note} over seeds, {confidence:.0%} t-interval band",
               title_fontsize=TICK_PT)
    return fig


def _unique_legend(axes: Any) -> tuple[list[Any], list[str]]:
    # one entry per label over every panel, the optimum's last
    seen: dict[str, Any] = {}
    for ax in np.ravel(axes):
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            seen.setdefault(label, handle)
    optimum = seen.pop("exact optimum", None)
    labels = list(seen)
    handles = [seen[k] for k in labels]
    if optimum is not None:
        handles.append(optimum)
        labels.append("exact optimum")
    return handles, labels
