"""A seeded generator of city layouts: `generate_map` (``uavqirl map generate``).

Two kinds, both drawn from one generator ``default_rng(SeedSequence(seed))`` so that a seed gives
the same map on every machine:

``manhattan``
    A grid of rectangular blocks, 3 or 4 cells a side (drawn per block row and column),
    separated by one-cell streets; the outer rows and columns are streets. A block is a park
    (left empty) with probability 0.15, else built over entirely. The block nearest the
    centre, with the streets around it, is a no-fly zone (a restricted site).

``mixed``
    Avenues (one cell wide) every 8 to 12 cells, the outer rows and columns included, split
    the grid into districts. Each district is cut into lots 2 to 5 cells a side with one-cell
    alleys between them, and a lot is built over with a probability that falls from 0.95 at
    the centre (downtown) to 0.35 at the corners; one district away from the centre is a park
    (no buildings). A no-fly zone is a disc of radius max(2, N / 12) cells around a point of
    the quadrant at (3/4, 1/4) of the area (an airfield, a hospital's helipad zone).

In both, the start/landing zones are the 2 x 2 corners (0, 0) and (N1 - 1, N2 - 1) (blue in the
PNG), kept free of buildings and no-fly cells, and the streets connect them (on a grid too
small for the no-fly zone to leave a way round it, the zone is left out). The buildings have
no height of their own: a scenario gives it (``map.building_height_m``).
"""

from __future__ import annotations

import math

import numpy as np

from uavqirl.model.arrays import BoolArray
from uavqirl.model.world.maps import UNREACHABLE, CityMap, bfs_distance

__all__ = ["MAP_KINDS", "MIN_CELLS", "generate_map"]

MAP_KINDS: tuple[str, ...] = ("manhattan", "mixed")
"""The kinds of layout `generate_map` draws."""

MIN_CELLS = 8
"""The smallest grid side the generator accepts (a block and its streets need room)."""


def _runs(rng: np.random.Generator, n: int, low: int, high: int) -> list[tuple[int, int]]:
    """Intervals [a, b) of lengths in [low, high] separated by one-cell gaps, inside 1..n-2.

    Cell 0 and cell n - 1 are gaps (streets); a last interval too short to hold ``low`` cells
    is dropped (its cells stay gaps).
    """
    out, a = [], 1
    while a + low <= n - 1:
        length = min(int(rng.integers(low, high + 1)), n - 1 - a)
        out.append((a, a + length))
        a += length + 1
    return out


def _manhattan(rng: np.random.Generator, n1: int, n2: int) -> tuple[BoolArray, BoolArray]:
    buildings = np.zeros((n1, n2), dtype=np.bool_)
    no_fly = np.zeros((n1, n2), dtype=np.bool_)
    cols, rows = _runs(rng, n1, 3, 4), _runs(rng, n2, 3, 4)
    blocks = [(cx, cy) for cx in cols for cy in rows]
    for (x0, x1), (y0, y1) in blocks:
        if rng.random() >= 0.15:
            buildings[x0:x1, y0:y1] = True
    centre = ((n1 - 1) / 2, (n2 - 1) / 2)

    def off_centre(b: tuple[tuple[int, int], tuple[int, int]]) -> float:
        return (((b[0][0] + b[0][1] - 1) / 2 - centre[0]) ** 2
                + ((b[1][0] + b[1][1] - 1) / 2 - centre[1]) ** 2)

    (x0, x1), (y0, y1) = min(blocks, key=off_centre)
    no_fly[x0 - 1:x1 + 1, y0 - 1:y1 + 1] = True
    return buildings, no_fly


def _mixed(rng: np.random.Generator, n1: int, n2: int) -> tuple[BoolArray, BoolArray]:
    buildings = np.zeros((n1, n2), dtype=np.bool_)
    districts = [(cx, cy) for cx in _runs(rng, n1, 7, 11) for cy in _runs(rng, n2, 7, 11)]
    centre = np.array([(n1 - 1) / 2, (n2 - 1) / 2])
    reach = float(np.hypot(*centre)) or 1.0

    def mid(d: tuple[tuple[int, int], tuple[int, int]]) -> np.ndarray:
        return np.array([(d[0][0] + d[0][1] - 1) / 2, (d[1][0] + d[1][1] - 1) / 2])

    far = [d for d in districts if np.hypot(*(mid(d) - centre)) > reach / 3]
    park = far[int(rng.integers(len(far)))] if far else None
    for d in districts:
        if d == park:
            continue
        (x0, x1), (y0, y1) = d
        for lx in _runs(rng, x1 - x0 + 2, 2, 5):
            for ly in _runs(rng, y1 - y0 + 2, 2, 5):
                ax, bx = x0 - 1 + lx[0], x0 - 1 + lx[1]
                ay, by = y0 - 1 + ly[0], y0 - 1 + ly[1]
                u = np.hypot((ax + bx - 1) / 2 - centre[0], (ay + by - 1) / 2 - centre[1]) / reach
                if rng.random() < 0.95 - 0.6 * min(u, 1.0):
                    buildings[ax:bx, ay:by] = True
    radius = max(2.0, min(n1, n2) / 12)
    cx = 0.75 * (n1 - 1) + float(rng.uniform(-1, 1))
    cy = 0.25 * (n2 - 1) + float(rng.uniform(-1, 1))
    ix, iy = np.meshgrid(np.arange(n1), np.arange(n2), indexing="ij")
    no_fly = (ix - cx) ** 2 + (iy - cy) ** 2 <= radius ** 2
    return buildings, no_fly


def generate_map(kind: str, cells: tuple[int, int], seed: int) -> CityMap:
    """A city layout of ``kind`` (`MAP_KINDS`) over ``cells`` = (N1, N2), drawn from ``seed``.

    The start/landing zones are the 2 x 2 corners at (0, 0) and (N1 - 1, N2 - 1); they are
    free and connected through free cells (buildings taller than any UAV count as blocked).
    Raises ValueError for an unknown kind, a side below `MIN_CELLS` or a negative seed.
    """
    if kind not in MAP_KINDS:
        raise ValueError(f"kind = {kind!r}: must be one of " + ", ".join(map(repr, MAP_KINDS)))
    n1, n2 = (int(c) for c in cells)
    if n1 < MIN_CELLS or n2 < MIN_CELLS:
        raise ValueError(f"cells = [{n1}, {n2}]: both sides must be >= {MIN_CELLS}")
    if seed < 0:
        raise ValueError(f"seed = {seed}: must be >= 0")
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    buildings, no_fly = (_manhattan if kind == "manhattan" else _mixed)(rng, n1, n2)
    landing = np.zeros((n1, n2), dtype=np.bool_)
    landing[:2, :2] = True
    landing[-2:, -2:] = True
    buildings &= ~landing
    no_fly &= ~landing
    city = CityMap(buildings, no_fly, landing)
    if _connected(city):
        return city
    city = CityMap(buildings, np.zeros_like(no_fly), landing)  # a grid too small for the zone
    if not _connected(city):  # pragma: no cover - the streets connect the corners
        raise AssertionError(f"{kind} map of seed {seed}: the landing zones are not connected")
    return city


def _connected(city: CityMap) -> bool:
    """Whether the two landing corners connect through cells free at any altitude."""
    n1, n2 = city.cells
    return bool(bfs_distance(~city.blocked(math.inf), (n1 - 1, n2 - 1))[0, 0] != UNREACHABLE)
