"""Shadowing: a fixed, seeded, spatially correlated Gaussian field in dB per ground user.

Model (Gudmundson)
------------------
Each user k gets its own zero-mean Gaussian field S_k over the cell centres
``((ix + 0.5) * cell_x, (iy + 0.5) * cell_y)``, with standard deviation ``sigma_db`` and the
correlation ``exp(-dist / correlation_m)`` between two cells, ``dist`` the Euclidean distance
between their centres (isotropic: a product of per-axis correlations is a different model, with
a weaker correlation along the diagonals). The fields of different users are independent. A
correlation distance of 0 makes the cells independent; ``sigma_db = 0`` gives zeros.

Generation (circulant embedding)
--------------------------------
The covariance of a stationary field on a regular grid is block Toeplitz; it is embedded in a
block circulant matrix over a periodic grid of ``M1 x M2`` cells, with first row
``c[i, j] = exp(-hypot(min(i, M1 - i) cell_x, min(j, M2 - j) cell_y) / correlation_m)``, whose
eigenvalues are the two-dimensional DFT of ``c`` (`embedding_eigenvalues`). The embedding starts
at the smallest size that holds every lag of the grid, ``M = 2 (N - 1)`` per axis (1 where N is
1), rounded up to a fast FFT length; while an eigenvalue is negative beyond round-off
(below ``-EIGENVALUE_ROUNDOFF`` times the largest), the periodic grid is enlarged (each axis of
more than one cell grows to cover 1.25 times the previous extent in metres, again rounded up
to a fast length) and the check repeated: an embedding is never clipped. Eigenvalues within the
round-off bound are taken as 0. Past `MAX_EMBEDDING_CELLS` the correlation distance is refused
(too long for the grid). Nothing of size ``(N1 N2)^2`` is ever built: the largest arrays hold
``M1 M2`` complex values per pair of users (about four times the grid).

The draw, exactly: ``rng = numpy.random.default_rng(numpy.random.SeedSequence(seed))``. With
``correlation_m = 0``: ``S = sigma_db * rng.standard_normal((users, N1, N2))``. Otherwise the
users go in pairs, in index order (users 2j and 2j + 1): per pair one draw
``A = rng.standard_normal((2, M1, M2))``, then
``Y = fft2(sqrt(lam / (M1 M2)) * (A[0] + 1j A[1]))`` (lam the embedding's eigenvalues, negative
round-off set to 0), and ``S_2j = sigma_db * Y.real[:N1, :N2]``,
``S_2j+1 = sigma_db * Y.imag[:N1, :N2]`` (an odd last user takes the real part alone). Real and
imaginary parts are independent fields with the embedded covariance (Dietrich and Newsam), and
adding users leaves the earlier users' fields unchanged.

References: M. Gudmundson, "Correlation model for shadow fading in mobile radio systems",
Electronics Letters 27(23), 1991; C. R. Dietrich and G. N. Newsam, "Fast and exact simulation of
stationary Gaussian processes through circulant embedding of the covariance matrix", SIAM J.
Sci. Comput. 18(4), 1997.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import scipy.fft

from uavqirl.model.arrays import FloatArray

EIGENVALUE_ROUNDOFF = 1e-11
"""An embedding eigenvalue above ``-EIGENVALUE_ROUNDOFF * max`` counts as round-off (taken as 0)."""
MAX_EMBEDDING_CELLS = 2**22
"""The largest periodic grid (M1 M2 cells) the embedding may grow to."""
GROWTH = 1.25
"""Each enlargement covers this many times the previous extent (metres) per axis."""
_PAIRS_PER_BLOCK_BYTES = 8 * 2**20  # the complex working set of one block of user pairs


class ShadowingError(ValueError):
    """A shadowing argument is invalid. ``str(err)`` is one line: ``KEY = VALUE: rule``.

    Attributes: ``key`` (the scenario key, e.g. ``channel.shadowing_db``, or the argument's
    name where no key applies), ``value`` (the value given) and ``rule`` (what it must be).
    """

    def __init__(self, key: str, value: Any, rule: str) -> None:
        self.key = key
        self.value = value
        self.rule = rule
        super().__init__(f"{key} = {value!r}: {rule}".replace("\n", "\\n"))


def _number(key: str, value: Any) -> float:
    """``value`` as a finite float >= 0, else a `ShadowingError` naming ``key``."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ShadowingError(key, value, "must be a number")
    try:
        number = float(value)
    except OverflowError:
        raise ShadowingError(key, value, "must be a finite number") from None
    if not math.isfinite(number):
        raise ShadowingError(key, value, "must be a finite number")
    if number < 0:
        raise ShadowingError(key, value, "must be >= 0")
    return number


def _integer(key: str, value: Any, low: int) -> int:
    """``value`` as an int >= ``low``, else a `ShadowingError` naming ``key``."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ShadowingError(key, value, "must be an integer")
    if value < low:
        raise ShadowingError(key, value, f"must be >= {low}")
    return int(value)


def _grid(cells: Any, cell_m: Any) -> tuple[tuple[int, int], tuple[float, float]]:
    """The checked grid: cells per axis (>= 1) and cell sizes (finite, > 0, metres)."""
    if not isinstance(cells, tuple | list) or len(cells) != 2:
        raise ShadowingError("cells", cells, "must be a pair of integers")
    if not isinstance(cell_m, tuple | list) or len(cell_m) != 2:
        raise ShadowingError("cell_m", cell_m, "must be a pair of numbers (m)")
    n1, n2 = (_integer("cells", n, 1) for n in cells)
    sizes = tuple(_number("cell_m", s) for s in cell_m)
    if min(sizes) <= 0:
        raise ShadowingError("cell_m", cell_m, "must be > 0 (m)")
    return (n1, n2), (sizes[0], sizes[1])


def _check_correlation(correlation_m: Any) -> float:
    return _number("channel.shadowing_correlation_m", correlation_m)


def embedding_eigenvalues(cells: tuple[int, int], cell_m: tuple[float, float],
                          correlation_m: float) -> FloatArray:
    """The eigenvalues of the smallest positive semi-definite circulant embedding, shape (M1, M2).

    Parameters
    ----------
    cells : tuple of int
        Cells per axis (N1, N2), each >= 1.
    cell_m : tuple of float
        Cell sizes (x, y) in metres, each > 0.
    correlation_m : float
        Correlation distance d of ``exp(-dist / d)``, metres, > 0.

    Returns
    -------
    numpy.ndarray
        The real DFT of the embedding's first row, indexed like ``numpy.fft.fft2``; its shape is
        the periodic grid (M1, M2). Every entry is >= ``-EIGENVALUE_ROUNDOFF * max``.

    Raises
    ------
    ShadowingError
        An invalid argument, or a correlation distance for which no embedding up to
        `MAX_EMBEDDING_CELLS` cells is positive semi-definite.
    """
    (n1, n2), (cx, cy) = _grid(cells, cell_m)
    d = _check_correlation(correlation_m)
    if d == 0:
        raise ShadowingError("channel.shadowing_correlation_m", correlation_m,
                             "must be > 0 for a correlated field")
    minimal = [1 if n == 1 else 2 * (n - 1) for n in (n1, n2)]
    shape = [scipy.fft.next_fast_len(m) for m in minimal]
    extent = max(m * c for m, c in zip(shape, (cx, cy), strict=True))
    while True:
        m1, m2 = shape
        if m1 * m2 > MAX_EMBEDDING_CELLS:
            raise ShadowingError(
                "channel.shadowing_correlation_m", correlation_m,
                f"too long for a {n1} x {n2} grid of {cx:g} x {cy:g} m cells: no circulant "
                f"embedding up to {MAX_EMBEDDING_CELLS} cells is positive semi-definite")
        hx = np.minimum(np.arange(m1), m1 - np.arange(m1)) * cx
        hy = np.minimum(np.arange(m2), m2 - np.arange(m2)) * cy
        row = np.exp(-np.hypot(hx[:, None], hy[None, :]) / d)
        lam: FloatArray = scipy.fft.fft2(row).real
        if lam.min() >= -EIGENVALUE_ROUNDOFF * lam.max():
            return lam
        extent *= GROWTH
        shape = [m if n == 1 else max(m + 1, scipy.fft.next_fast_len(math.ceil(extent / c)))
                 for m, n, c in zip(shape, (n1, n2), (cx, cy), strict=True)]


def shadowing_fields(cells: tuple[int, int], cell_m: tuple[float, float], sigma_db: float,
                     correlation_m: float, seed: int, users: int) -> FloatArray:
    """Each user's shadowing field in dB, shape (users, N1, N2), indexed ``[k, ix, iy]``.

    Parameters
    ----------
    cells : tuple of int
        Cells per axis (N1, N2), each >= 1.
    cell_m : tuple of float
        Cell sizes (x, y) in metres, each > 0; the cell centres are at
        ``((ix + 0.5) * cell_x, (iy + 0.5) * cell_y)``.
    sigma_db : float
        Standard deviation of every cell's shadowing, dB, >= 0 (``channel.shadowing_db``).
    correlation_m : float
        Correlation distance d of ``exp(-dist / d)`` between cell centres, metres, >= 0; 0 makes
        the cells independent (``channel.shadowing_correlation_m``).
    seed : int
        The seed, >= 0 (``channel.shadowing_seed``); the draw is described in the module's
        docstring, users in index order.
    users : int
        The number of users K, >= 0.

    Returns
    -------
    numpy.ndarray
        float64 array (users, N1, N2): zeros where ``sigma_db`` is 0 (nothing is drawn).

    Raises
    ------
    ShadowingError
        A ValueError naming the key and the value of an invalid argument.
    """
    (n1, n2), sizes = _grid(cells, cell_m)
    sigma = _number("channel.shadowing_db", sigma_db)
    d = _check_correlation(correlation_m)
    seed = _integer("channel.shadowing_seed", seed, 0)
    k = _integer("users", users, 0)
    if sigma == 0 or k == 0:
        return np.zeros((k, n1, n2))
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    if d == 0:
        out: FloatArray = sigma * rng.standard_normal((k, n1, n2))
        return out
    lam = embedding_eigenvalues((n1, n2), sizes, d)
    m1, m2 = lam.shape
    scale = np.sqrt(np.maximum(lam, 0.0) / (m1 * m2))  # only round-off is below 0
    fields = np.empty((k, n1, n2))
    pairs = (k + 1) // 2
    block = max(1, _PAIRS_PER_BLOCK_BYTES // (16 * m1 * m2))
    for first in range(0, pairs, block):
        count = min(block, pairs - first)
        draws = rng.standard_normal((count, 2, m1, m2))
        z = np.empty((count, m1, m2), dtype=np.complex128)
        z.real = draws[:, 0]
        z.imag = draws[:, 1]
        del draws
        z *= scale
        y = scipy.fft.fft2(z, axes=(1, 2), overwrite_x=True)[:, :n1, :n2]
        for j in range(count):
            user = 2 * (first + j)
            fields[user] = y[j].real
            if user + 1 < k:
                fields[user + 1] = y[j].imag
    fields *= sigma
    return fields
