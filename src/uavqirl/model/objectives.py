"""The paper's objectives and the toolkit's quality figure, each defined once.

- `esutr`: problem (3)'s objective, ESUTR = (1/F) sum_{f=1..F} R(L_f), of a flight that
  arrives with no rebound (F its steps; the sum counts each entered cell's rate, the
  destination's own rate included, not the arrival bonus); None (undefined) otherwise.
- `quality`: one number in [0, 1] per greedy rollout: under ``paper`` its return / the exact
  optimum return, under ``arrive`` its ESUTR / the ESUTR optimum (0 where it does not arrive or
  rebounds). Negative ratios (a negative boundary reward) and references <= 0 count as 0.
- `episodes_to_threshold`: the first checkpoint at which quality reaches a threshold.

Every layer that reports one of these (the learners' checkpoints, the runs of a sweep, the
report's tables) calls these functions.
"""

from __future__ import annotations

from collections.abc import Iterable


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


def episodes_to_threshold(checkpoints: Iterable[tuple[int, float]], threshold: float
                          ) -> int | None:
    """The first checkpoint episode whose quality is >= ``threshold``; None if none is.

    ``checkpoints`` are ``(episode, quality)`` pairs in episode order.
    """
    for episode, value in checkpoints:
        if value >= threshold:
            return int(episode)
    return None
