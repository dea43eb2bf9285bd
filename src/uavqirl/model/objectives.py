"""The paper's objectives and the toolkit's quality figure, each defined once.

- `esutr`: problem (3)'s objective, ESUTR = (1/F) sum_{f=1..F} R(L_f), of a flight that
  arrives with no rebound (F its steps; the sum counts each entered cell's rate, the
  destination's own rate included, not the arrival bonus); None (undefined) otherwise.
- `quality`: one number in [0, 1] per greedy rollout: under ``paper`` its return / the exact
  optimum return, under ``arrive`` its ESUTR / the ESUTR optimum (0 where it does not arrive or
  rebounds). Negative ratios (a negative boundary reward) and references <= 0 count as 0.
- `episodes_to_threshold`: the first checkpoint at which quality reaches a threshold.
- The four convergence figures of a run at a threshold theta (docs/outputs.md):
  `greedy_episodes` (= `episodes_to_threshold`), `greedy_sustained_episodes`,
  `behaviour_episodes` and `behaviour_sustained_episodes` (the moving mean of the behaviour
  returns over `BEHAVIOUR_WINDOW` episodes against theta x the exact optimum return).

Every layer that reports one of these (the learners' checkpoints, the runs of a sweep, the
report's tables) calls these functions.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from uavqirl.model.arrays import BoolArray, FloatArray

BEHAVIOUR_WINDOW = 20
"""How many consecutive episodes the behaviour figures average (`behaviour_means`)."""


def esutr(rate_sum: float, steps: int, reached: bool, rebounds: int) -> float | None:
    """Problem (3)'s ESUTR of a flight: ``rate_sum / steps``.

    None unless the flight arrives, never rebounds and has at least one step.

    ``rate_sum`` is the sum of the rates of the cells entered, in flight order (so that every
    caller adds the same floats in the same order and gets the same bits).
    """
    if not reached or rebounds or steps < 1:
        return None
    return float(rate_sum) / steps


def quality(formulation: str, greedy_return: float, greedy_esutr: float | None,
            optimum_return: float, esutr_optimum: float) -> float:
    """The quality of a greedy rollout under ``formulation`` (``paper`` or ``arrive``)."""
    if formulation == "paper":
        reference, value = optimum_return, greedy_return
    else:
        reference, value = esutr_optimum, (0.0 if greedy_esutr is None else greedy_esutr)
    if not reference > 0:
        return 0.0
    return max(0.0, float(value) / reference)


def team_quality(greedy_return: float, any_failed: bool, optimum_return: float) -> float:
    """A team's greedy quality: its team return / the exact team optimum, in both formulations.

    0 where a UAV of the greedy rollout fails; negative ratios and references <= 0 count as 0.
    """
    if any_failed or not optimum_return > 0:
        return 0.0
    return max(0.0, float(greedy_return) / optimum_return)


def episodes_to_threshold(checkpoints: Iterable[tuple[int, float]], threshold: float
                          ) -> int | None:
    """The first checkpoint episode whose quality is >= ``threshold``; None if none is.

    ``checkpoints`` are ``(episode, quality)`` pairs in episode order: `greedy_episodes` of
    them (one rule, two shapes of input).
    """
    pairs = list(checkpoints)
    return greedy_episodes([e for e, _ in pairs], [q for _, q in pairs], threshold)


def greedy_episodes(episodes: Sequence[int], qualities: Sequence[float], threshold: float
                    ) -> int | None:
    """The first checkpoint episode whose greedy quality is >= ``threshold``; None if none is.

    ``episodes`` and ``qualities`` are the checkpoints' episodes and qualities, in episode
    order (a NaN quality never reaches ``threshold``).
    """
    q = np.asarray(qualities, dtype=np.float64)
    hits = np.flatnonzero(q >= threshold)
    return int(episodes[int(hits[0])]) if hits.size else None


def greedy_sustained_episodes(episodes: Sequence[int], qualities: Sequence[float],
                              threshold: float) -> int | None:
    """The first checkpoint episode from which greedy quality stays >= ``threshold``.

    That is the episode of the first checkpoint i such that every checkpoint i, i+1, ..., the
    last one included, has quality >= ``threshold``; None if the last checkpoint's quality is
    below it (or there are no checkpoints). Checkpoints in episode order, as in
    `greedy_episodes`.
    """
    q = np.asarray(qualities, dtype=np.float64)
    if q.size == 0:
        return None
    misses = np.flatnonzero(~(q >= threshold))
    first = 0 if misses.size == 0 else int(misses[-1]) + 1
    return int(episodes[first]) if first < q.size else None


def behaviour_means(returns: Sequence[float] | FloatArray) -> FloatArray:
    """The moving means of the behaviour returns over `BEHAVIOUR_WINDOW` episodes.

    Entry j is the mean over episodes j+1 .. j+W (episodes numbered from 1, W the window):
    their returns summed in episode order, then divided by W, so every caller gets the same
    bits. Empty where there are fewer than W episodes.
    """
    r = np.asarray(returns, dtype=np.float64)
    w = BEHAVIOUR_WINDOW
    n = r.size - w + 1
    if n <= 0:
        return np.zeros(0, dtype=np.float64)
    total = r[0:n].copy()
    for k in range(1, w):
        total += r[k:k + n]
    return total / w


def _behaviour_hits(returns: Sequence[float] | FloatArray, optimum_return: float,
                    threshold: float) -> BoolArray | None:
    """Per episode e >= W (entry e - W): whether the moving mean ending at e is >= theta R*.

    None where the optimum return is not > 0 (no behaviour figure is defined then).
    """
    if not float(optimum_return) > 0:
        return None
    return behaviour_means(returns) >= threshold * float(optimum_return)


def behaviour_episodes(returns: Sequence[float] | FloatArray, optimum_return: float,
                       threshold: float) -> int | None:
    """The first episode e >= W whose moving mean return is >= ``threshold`` x R*.

    W is `BEHAVIOUR_WINDOW` (20); the moving mean at e is `behaviour_means`' mean of the
    behaviour returns of episodes e-W+1 .. e (episodes numbered from 1, ``returns[0]`` is
    episode 1); R* is ``optimum_return``, the exact optimum return of the run's scenario and
    formulation. None if no such e exists: fewer than W episodes, never reached, or R* <= 0
    (or NaN: the ratio is then undefined, as `quality` counts it 0).
    """
    hits = _behaviour_hits(returns, optimum_return, threshold)
    if hits is None:
        return None
    found = np.flatnonzero(hits)
    return int(found[0]) + BEHAVIOUR_WINDOW if found.size else None


def behaviour_sustained_episodes(returns: Sequence[float] | FloatArray, optimum_return: float,
                                 threshold: float) -> int | None:
    """The first episode e >= W from which the moving mean stays >= ``threshold`` x R*.

    That is the first e >= W such that the moving mean (as in `behaviour_episodes`) ending at
    every episode e, e+1, ..., the last one included, is >= ``threshold`` x R*; None if the
    last episode's mean is below it, there are fewer than W episodes, or R* <= 0 (or NaN).
    """
    hits = _behaviour_hits(returns, optimum_return, threshold)
    if hits is None or hits.size == 0:
        return None
    misses = np.flatnonzero(~hits)
    first = 0 if misses.size == 0 else int(misses[-1]) + 1
    return first + BEHAVIOUR_WINDOW if first < hits.size else None
