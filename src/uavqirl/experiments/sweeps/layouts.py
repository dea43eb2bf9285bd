"""Random ground-user layouts for sweep files (``{random = N, users = K, seed = S}``).

`random_layouts` makes them from a base scenario (docs/sweep.md, "Scenarios").
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from uavqirl.model.scenarios.scenario import Scenario

__all__ = ["random_layouts"]


def random_layouts(base: Scenario, count: int, users: int, seed: int) -> list[Scenario]:
    """``count`` layouts of ``users`` ground users placed uniformly at random in the base area.

    Everything but the users comes from ``base``; each user takes the power and noise of the
    base's first user and the bandwidth min(w_0, B / users), so that constraint (3e),
    sum w_k <= B, holds. The noise keeps its form: a first user given ``noise_w`` passes that
    sigma^2 on; one given ``noise_psd_dbm_hz`` (and ``noise_figure_db``) passes those on, so
    that each user's sigma^2 follows its own bandwidth. Positions are rounded to the
    millimetre. On a city map every user stands in a free cell (`Scenario.free_cells`): a
    position in a blocked cell is drawn again, the blocked ones of a round in index order,
    until none is left. Layout i draws from its own stream, ``SeedSequence([seed, i])``: it does
    not depend on ``count``. Layout i is named ``{base.name}-random-s{seed}-u{users}-{i:03d}``.
    """
    if count < 0 or users < 1 or seed < 0:
        raise ValueError(f"random_layouts: count = {count}, users = {users}, seed = {seed}: "
                         "need count >= 0, users >= 1 and seed >= 0")
    proto = base.users[0]
    width = min(proto.bandwidth_hz, base.bandwidth_hz / users)
    noise: dict[str, float] = {"noise_w": proto.noise_w}
    if proto.noise_psd_dbm_hz is not None:
        noise = {"noise_psd_dbm_hz": proto.noise_psd_dbm_hz}
        if proto.noise_figure_db is not None:
            noise["noise_figure_db"] = proto.noise_figure_db
    data = base.to_dict()
    out = []
    for i in range(count):
        rng = np.random.default_rng(np.random.SeedSequence([seed, i]))
        xs = rng.uniform(base.x_m[0], base.x_m[1], size=users)
        ys = rng.uniform(base.y_m[0], base.y_m[1], size=users)
        if base.city_map is not None:  # on a city map: only in free cells
            _redraw_blocked(base, rng, xs, ys)
        data["name"] = f"{base.name}-random-s{seed}-u{users}-{i:03d}"
        data["users"] = [{"position_m": [round(float(x), 3), round(float(y), 3)],
                          "power_w": proto.power_w, **noise, "bandwidth_hz": width}
                         for x, y in zip(xs, ys, strict=True)]
        out.append(Scenario.from_dict(data, source=f"random layout {i} of seed {seed}"))
    return out


def _redraw_blocked(base: Scenario, rng: np.random.Generator, xs: NDArray[np.float64],
                    ys: NDArray[np.float64]) -> None:
    """Draw again, in place, the positions (rounded to the mm) that lie in a blocked cell."""
    free = base.free_cells()
    if not free.any():  # pragma: no cover - a scenario's start is a free cell
        raise ValueError(f"{base.source}: the map has no free cell to place users in")
    while True:
        bad = [i for i, (x, y) in enumerate(zip(xs, ys, strict=True))
               if not free[base.cell_of((round(float(x), 3), round(float(y), 3)))]]
        if not bad:
            return
        xs[bad] = rng.uniform(base.x_m[0], base.x_m[1], size=len(bad))
        ys[bad] = rng.uniform(base.y_m[0], base.y_m[1], size=len(bad))
