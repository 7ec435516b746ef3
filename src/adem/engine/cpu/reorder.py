"""Moving per-grain rows between the user's order and the engine's, compiled.

The engine keeps its grains sorted in space (``Simulation._g``); internal row k is row
``order[k]`` of the user's arrays.  After every run the rows go back to the user's arrays,
and before every run the engine checks that the user left them as they were: with
NumPy's fancy indexing each costs a temporary and ≈ 50 ms per N×3 array at 10⁶ grains,
about 0.7 s per ``Simulation.run`` call in all.  These loops do it in place and in parallel.
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange


@njit(cache=True, parallel=True)
def _scatter(dst, order, src):
    for k in prange(src.shape[0]):
        o = order[k]
        for c in range(src.shape[1]):
            dst[o, c] = src[k, c]


@njit(cache=True, parallel=True)
def _mismatches(user, order, mine):
    bad = 0
    for k in prange(mine.shape[0]):
        o = order[k]
        for c in range(mine.shape[1]):
            if user[o, c] != mine[k, c]:  # NaN never matches, as in np.array_equal
                bad += 1
    return bad


def _rows(a: np.ndarray) -> np.ndarray:
    """An (N,) or (N, C) array as (N, C) (a view); bool as uint8 (a view too)."""
    if a.dtype == np.bool_:
        a = a.view(np.uint8)
    return a.reshape(len(a), -1)


def scatter_rows(dst: np.ndarray, order: np.ndarray, src: np.ndarray) -> None:
    """dst[order[k]] = src[k] for every row k, in place."""
    _scatter(_rows(dst), order, _rows(src))


def rows_match(user, order: np.ndarray, mine: np.ndarray) -> bool:
    """Whether user[order[k]] == mine[k] for every row k (the same shape and dtype, and no
    NaN), i.e. np.array_equal(user[order], mine) without the temporary."""
    if not isinstance(user, np.ndarray) or user.shape != mine.shape or user.dtype != mine.dtype:
        return False
    return _mismatches(_rows(user), order, _rows(mine)) == 0
