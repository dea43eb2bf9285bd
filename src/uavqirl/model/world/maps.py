"""City maps: buildings, no-fly zones and landing zones over a scenario's grid.

A `CityMap` holds three boolean layers over the cells, indexed ``[ix][iy]`` like every array of
the package, and the buildings' height. This module states, once each:

- the PNG convention (`read_png`, `png_bytes`): an image N1 pixels wide and N2 pixels high,
  north-up, pixel (row r, column c) is cell (ix = c, iy = N2 - 1 - r); a nonzero red channel
  marks a no-fly zone, green a building, blue a start/landing zone;
- which cells are blocked at an altitude H (`CityMap.blocked`): the no-fly cells and the
  building cells whose height is at least H (a building without a height is taller than any
  UAV); every other cell is free;
- the fewest steps from every cell to a target through free cells (`bfs_distance`), the
  breadth-first distance the MDP, the planner and the scenario's validation all use;
- the geometric line of sight between the UAV over each cell centre and each ground user
  (`line_of_sight`).
"""

from __future__ import annotations

import io
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np

from uavqirl.model.arrays import BoolArray, FloatArray, IntArray
from uavqirl.model.limits import check_memory
from uavqirl.model.world import png

__all__ = [
    "UNREACHABLE",
    "CityMap",
    "bfs_distance",
    "line_of_sight",
    "png_bytes",
    "png_header",
    "png_map_bytes",
    "png_pixels",
    "read_png",
]

UNREACHABLE = int(np.iinfo(np.int32).max)
"""The distance `bfs_distance` gives a cell from which the target cannot be reached (2**31 - 1).

Larger than any step budget a model can hold (the planner's tables and the learners' arrays
are bounded far below it by the memory limit), so that a rule such as ``steps_left <
distance`` reads "out of reach" for it; small enough that differences of int64 never
overflow."""

_LAYERS = ("buildings", "no_fly", "landing")
_CHANNEL = {"no_fly": 0, "buildings": 1, "landing": 2}  # the PNG channel of each layer


def _layer(values: object, name: str) -> BoolArray:
    array = np.array(values, dtype=np.bool_)
    if array.ndim != 2:
        raise ValueError(f"CityMap.{name} must be a 2-D array (N1, N2), not shape {array.shape}")
    array.flags.writeable = False
    return array


@dataclass(frozen=True, eq=False)
class CityMap:
    """A city map over an N1 x N2 grid: three read-only bool layers ``[ix][iy]`` and a height.

    ``buildings``: the cells a building occupies (its whole square, from the ground up);
    ``no_fly``: the cells the UAV may never enter; ``landing``: the start/landing zones (drawn
    and kept, no effect on flight); ``building_height_m``: the height h of every building in
    m, or None for buildings taller than any UAV. Two maps are equal when their layers and
    height are.
    """

    buildings: BoolArray
    no_fly: BoolArray
    landing: BoolArray
    building_height_m: float | None = None
    image: str | None = None
    """The PNG file the map was read from (``map.image``, resolved), for messages; None for
    cell lists. Not part of the map: equality and hash ignore it."""

    def __post_init__(self) -> None:
        """Copy the layers as read-only bool arrays and check their shapes and the height."""
        for name in _LAYERS:
            object.__setattr__(self, name, _layer(getattr(self, name), name))
        if not self.buildings.shape == self.no_fly.shape == self.landing.shape:
            raise ValueError("CityMap layers must have one shape: buildings "
                             f"{self.buildings.shape}, no_fly {self.no_fly.shape}, landing "
                             f"{self.landing.shape}")
        h = self.building_height_m
        if h is not None and not (math.isfinite(h) and h > 0):
            raise ValueError(f"CityMap.building_height_m = {h!r}: must be > 0 and finite, or "
                             "None (taller than any UAV)")

    @classmethod
    def from_cells(cls, cells: tuple[int, int], buildings: Iterable[Sequence[int]] = (),
                   no_fly: Iterable[Sequence[int]] = (), landing: Iterable[Sequence[int]] = (),
                   building_height_m: float | None = None) -> CityMap:
        """A map from lists of cells [ix, iy]; raises ValueError for a cell outside the grid."""
        layers = {}
        for name, given in zip(_LAYERS, (buildings, no_fly, landing), strict=True):
            layer = np.zeros(cells, dtype=np.bool_)
            for i, cell in enumerate(given):
                ix, iy = (int(v) for v in cell)
                if not (0 <= ix < cells[0] and 0 <= iy < cells[1]):
                    raise ValueError(f"{name}[{i}] = [{ix}, {iy}]: outside the grid (ix in 0.."
                                     f"{cells[0] - 1}, iy in 0..{cells[1] - 1})")
                layer[ix, iy] = True
            layers[name] = layer
        return cls(layers["buildings"], layers["no_fly"], layers["landing"],
                   building_height_m=building_height_m)

    @property
    def cells(self) -> tuple[int, int]:
        """The grid (N1, N2) the map covers."""
        n1, n2 = self.buildings.shape
        return int(n1), int(n2)

    def blocked(self, altitude_m: float) -> BoolArray:
        """The cells the UAV cannot enter at altitude H: no-fly cells, buildings with h >= H."""
        h = self.building_height_m
        tall = self.buildings if h is None or h >= altitude_m else np.zeros_like(self.buildings)
        out = self.no_fly | tall
        out.flags.writeable = False
        return out

    def heights_m(self) -> FloatArray:
        """Each cell's building height in m: 0 without a building, inf for an unbounded one."""
        h = math.inf if self.building_height_m is None else self.building_height_m
        return np.where(self.buildings, h, 0.0)

    def cell_lists(self) -> dict[str, list[list[int]]]:
        """Each layer as its sorted list of cells [ix, iy] (the scenario file's inline form)."""
        return {name: [[int(ix), int(iy)] for ix, iy in np.argwhere(getattr(self, name))]
                for name in _LAYERS}

    def __setstate__(self, state: dict[str, object]) -> None:
        """Unpickle: the fields, checked and read-only again (as `__post_init__` leaves them)."""
        self.__dict__.update(state)
        self.__post_init__()

    def __eq__(self, other: object) -> bool:
        """Equal layers and height."""
        if not isinstance(other, CityMap):
            return NotImplemented
        return (self.building_height_m == other.building_height_m
                and all(np.array_equal(getattr(self, n), getattr(other, n)) for n in _LAYERS))

    def __hash__(self) -> int:
        """The hash of the layers' bytes, their shape and the height."""
        return hash((self.cells, self.building_height_m,
                     *(getattr(self, n).tobytes() for n in _LAYERS)))


# ---------------------------------------------------------------------------------------------
# The PNG convention
# ---------------------------------------------------------------------------------------------
def png_header(path: str | Path, cells: tuple[int, int]) -> png.PngHeader:
    """The header of a map's PNG, checked before anything is decoded (`uavqirl.model.world.png`).

    Raises ValueError for a path that is not a regular file (a FIFO, a device, a folder: not
    opened for reading), a file that is not a PNG (whatever its name), a malformed header, and
    an image that is not N1 pixels wide and N2 high (``cells`` = (N1, N2), both sizes named).
    """
    header = png.read_header(path)
    if (header.width, header.height) != (cells[0], cells[1]):
        raise ValueError(f"the image is {header.width} x {header.height} pixels (width x "
                         f"height) but the grid is {cells[0]} x {cells[1]} cells (N1 x N2); "
                         "they must be equal")
    return header


def read_png(path: str | Path, cells: tuple[int, int]) -> CityMap:
    """The map of a PNG image (red: no-fly, green: building, blue: landing; north-up).

    The image must be N1 pixels wide and N2 pixels high (``cells`` = (N1, N2)); pixel (row r,
    column c) is cell (ix = c, iy = N2 - 1 - r). A layer is set where its channel's sample is
    nonzero at the image's bit depth; a grey sample is its own red, green and blue, a palette
    index its entry's, and alpha is ignored (`uavqirl.model.world.png`). Raises ValueError for a
    file
    that is not a regular file or not a PNG, a corrupt one, a wrong size (naming both sizes)
    and, before decoding, `uavqirl.model.limits.MemoryLimitError` for an image whose decoding
    exceeds the memory limit; the map's buildings have no height (set it with
    ``dataclasses.replace``).
    """
    header = png_header(path, cells)
    check_memory(png_map_bytes(header), str(path),
                 f"decoding the {header.width} x {header.height} image")
    rgb = png.channels_set(path, header)
    # rgb[r, c] is cell (c, N2 - 1 - r): the layer [ix][iy] is the channel flipped and transposed.
    def layer(name: str) -> BoolArray:
        return rgb[::-1, :, _CHANNEL[name]].T

    return CityMap(layer("buildings"), layer("no_fly"), layer("landing"))


def png_map_bytes(header: png.PngHeader) -> int:
    """What `read_png` allocates at its peak, from the header alone.

    The decoding (`uavqirl.model.world.png.decode_bytes`); the map's layers and their copies (six
    bytes a cell) come after the inflated data is gone, and take less.
    """
    return png.decode_bytes(header)


def png_pixels(city_map: CityMap) -> np.ndarray:
    """The map's RGB image (N2 rows, N1 columns, uint8): 255 where a layer is set, else 0."""
    n1, n2 = city_map.cells
    rgb = np.zeros((n2, n1, 3), dtype=np.uint8)
    for name, ch in _CHANNEL.items():
        rgb[:, :, ch] = np.where(getattr(city_map, name).T[::-1], 255, 0)
    return rgb


def png_bytes(city_map: CityMap) -> bytes:
    """The map as PNG file contents in `read_png`'s convention (write them atomically).

    The height is not part of the image (it belongs to the scenario: ``map.building_height_m``).
    """
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(png_pixels(city_map), mode="RGB").save(buffer, format="PNG")
    return buffer.getvalue()


# ---------------------------------------------------------------------------------------------
# Breadth-first distance through free cells
# ---------------------------------------------------------------------------------------------
def bfs_distance(free: BoolArray, target: tuple[int, int]) -> IntArray:
    """The fewest steps from every cell to ``target`` through free cells, shape (N1, N2).

    A step moves to one of the four neighbours inside the grid; every cell of the path,
    ``target`` included, must be free (``free[ix, iy]``). A blocked cell, and a free cell from
    which ``target`` cannot be reached, get `UNREACHABLE`; so does every cell when ``target``
    itself is blocked. On a grid where every cell is free this is the Manhattan distance, which
    is then computed in closed form. Allocates at most 17 bytes a cell (the distances, the
    queue, a copy of ``free``: `uavqirl.model.limits.DISTANCE_BYTES_PER_CELL`).
    """
    free = np.asarray(free, dtype=np.bool_)
    n1, n2 = free.shape
    tx, ty = target
    if free.all():
        return (np.abs(np.arange(n1, dtype=np.int64) - tx)[:, None]
                + np.abs(np.arange(n2, dtype=np.int64) - ty)[None, :])
    dist = np.full(n1 * n2, UNREACHABLE, dtype=np.int64)
    if free[tx, ty]:
        _bfs(np.ascontiguousarray(free).ravel(), n1, n2, tx * n2 + ty, dist,
             np.empty(n1 * n2, dtype=np.int64))
    return dist.reshape(n1, n2)


@numba.njit(cache=True)
def _bfs(open_: np.ndarray, n1: int, n2: int, start: int, dist: np.ndarray, queue: np.ndarray
         ) -> None:  # pragma: no cover - compiled
    """Breadth-first from ``start`` over the flat cells ``open_``, into ``dist``.

    ``queue`` holds each cell once (a cell is queued when its distance is set).
    """
    dist[start] = 0
    queue[0] = start
    head, tail = 0, 1
    while head < tail:
        c = queue[head]
        head += 1
        ix, iy = c // n2, c % n2
        d = dist[c] + 1
        for k in range(4):
            if k == 0:
                nb, ok = c + n2, ix + 1 < n1
            elif k == 1:
                nb, ok = c - n2, ix > 0
            elif k == 2:
                nb, ok = c + 1, iy + 1 < n2
            else:
                nb, ok = c - 1, iy > 0
            if ok and open_[nb] and dist[nb] == UNREACHABLE:
                dist[nb] = d
                queue[tail] = nb
                tail += 1


# ---------------------------------------------------------------------------------------------
# Geometric line of sight
# ---------------------------------------------------------------------------------------------
@numba.njit(cache=True)
def _blocks(px: float, py: float, qx: float, qy: float, x0: float, y0: float,
            altitude: float, height: float) -> bool:  # pragma: no cover - compiled
    """Whether the block over the open unit square [x0, x0+1] x [y0, y0+1] cuts the segment.

    Cell units; the segment runs from the UAV (px, py, H) to the user (qx, qy, 0). It is cut
    iff some t in [0, 1] with p(t) inside the open square has H (1 - t) < h. The entry and exit
    parameters of the square along each axis are fractions num / den with den > 0, compared by
    cross-multiplication (a corner touch compares equal and does not cut).
    """
    dx, dy = qx - px, qy - py
    if dx > 0:
        lxn, hxn, xd = x0 - px, x0 + 1.0 - px, dx
    elif dx < 0:
        lxn, hxn, xd = px - x0 - 1.0, px - x0, -dx
    elif x0 < px < x0 + 1.0:
        lxn, hxn, xd = -1.0, 2.0, 1.0  # inside for every t: (-1, 2) covers [0, 1]
    else:
        return False
    if dy > 0:
        lyn, hyn, yd = y0 - py, y0 + 1.0 - py, dy
    elif dy < 0:
        lyn, hyn, yd = py - y0 - 1.0, py - y0, -dy
    elif y0 < py < y0 + 1.0:
        lyn, hyn, yd = -1.0, 2.0, 1.0
    else:
        return False
    # entry a = max(lo_x, lo_y), exit b = min(hi_x, hi_y): blocked iff a < b, a < 1, b > 0
    # and H (1 - b) < h (the height just before the exit is the lowest inside).
    if not (lxn < xd and lyn < yd and hxn > 0.0 and hyn > 0.0):
        return False
    if not (lxn * yd < hyn * xd and lyn * xd < hxn * yd):
        return False
    return altitude * (xd - hxn) < height * xd and altitude * (yd - hyn) < height * yd


@numba.njit(cache=True)
def _los_kernel(heights: np.ndarray, altitude: float, users: np.ndarray, out: np.ndarray
                ) -> None:  # pragma: no cover - compiled
    n1, n2 = heights.shape
    for i in range(n1):
        px = i + 0.5
        for j in range(n2):
            py = j + 0.5
            for k in range(users.shape[0]):
                qx, qy = users[k, 0], users[k, 1]
                xlo, xhi = min(px, qx), max(px, qx)
                c_lo = max(0, math.floor(xlo))
                c_hi = min(n1 - 1, math.floor(xhi))
                clear = True
                for c in range(c_lo, c_hi + 1):
                    a, b = max(xlo, float(c)), min(xhi, float(c + 1))
                    if qx == px:
                        ya, yb = py, qy
                    else:
                        slope = (qy - py) / (qx - px)
                        ya, yb = py + (a - px) * slope, py + (b - px) * slope
                    r_lo = max(0, math.floor(min(ya, yb)) - 1)
                    r_hi = min(n2 - 1, math.floor(max(ya, yb)) + 1)
                    for r in range(r_lo, r_hi + 1):
                        h = heights[c, r]
                        if h > 0.0 and _blocks(px, py, qx, qy, float(c), float(r), altitude, h):
                            clear = False
                            break
                    if not clear:
                        break
                out[i, j, k] = clear


def line_of_sight(city_map: CityMap, altitude_m: float, origin_m: tuple[float, float],
                  cell_size_m: tuple[float, float], users_m: FloatArray) -> BoolArray:
    """Whether each link is in line of sight: bool (N1, N2, K), True where LoS.

    The UAV flies over each cell centre at altitude H = ``altitude_m``; user k stands on the
    ground at ``users_m[k]`` (x, y in m; outside the area allowed). A building fills its cell's
    square from the ground to its height h (unbounded without ``building_height_m``); the
    blocks' union is the city. A link is NLoS iff the open segment from the UAV to the user
    meets the interior of a block: with p(t), t in [0, 1], the segment's horizontal projection
    and H (1 - t) its height, some t with p(t) inside the open square of a building has
    H (1 - t) < h. A segment that only touches the blocks' outer surface (a corner, an edge, a
    roof) keeps LoS; a user inside a building's square is NLoS from everywhere. (The UAV is
    never over a grid line, so a segment cannot run along the shared face of two blocks: the
    union's interior is met exactly where some open square is.) Compiled with Numba; each link
    tests only the cells its projection crosses.
    """
    users = np.asarray(users_m, dtype=np.float64).reshape(-1, 2)
    w, h = cell_size_m
    cell_units = np.column_stack([(users[:, 0] - origin_m[0]) / w,
                                  (users[:, 1] - origin_m[1]) / h])
    out = np.empty((*city_map.cells, users.shape[0]), dtype=np.bool_)
    _los_kernel(np.ascontiguousarray(city_map.heights_m()), float(altitude_m),
                np.ascontiguousarray(cell_units), out)
    return out
