"""Scalar geometry shared by the backends' neighbour lists (compiled by each: Numba CPU
and numba-cuda device functions, or run on the host)."""
import dataclasses
import math

import numpy as np


def nearest_image(d, length):
    """(s, d + s·length): the periodic shift s ∈ {−1, 0, 1} [box lengths] that brings a
    separation d (of two coordinates in [0, length)) to its nearest image, and the
    shifted separation [m]."""
    s = 0
    if d > 0.5 * length:
        s = -1
    elif d < -0.5 * length:
        s = 1
    return s, d + s * length


def wrap_coordinate(c, length):
    """(c folded into [0, length), the number of lengths taken off): a periodic coordinate
    and its image crossings [m, 1]."""
    k = math.floor(c / length)
    if k != 0:
        c -= k * length
        if c >= length:  # round-off of a value just below 0
            c -= length
            k += 1
    return c, k


MOST_CELLS = 2.0 ** 62  # cells along an axis at most (and, with grid_into's bound, in a grid)


# Open axes: a dense cell table while the grid has at most this many cells a grain, else
# the occupied cells only (CPU: engine/cpu/neighbors.py) or hashed buckets (CUDA)
DENSE_CELLS_PER_GRAIN = 4


def grid_into(lengths, periodic, lo, hi, n, cell, cells_per_grain, counts, origin, size):
    """Cells of at least ``cell`` [m] for n grains, written per axis (x, y, z) into counts
    (int64), origin and size [m] (arrays of 3; no allocation, so that the CPU engine and the
    CUDA kernels compile this one function).  Along a periodic axis the cells tile [0, L)
    (size L / n_a; a coordinate c lies in cell int(c / L · n_a)); along an open one they
    cover [lo, hi] (cell int((c − origin) / size)), their number bounded to about
    ``cells_per_grain`` cells per grain (beyond it their counts are halved until it holds);
    their product is taken in floating point, so that a bound near 2^62 cannot overflow."""
    periodic_cells = 1
    for a in range(3):
        origin[a] = 0.0
        if periodic[a]:
            counts[a] = max(1, int(lengths[a] / cell))
            size[a] = lengths[a] / counts[a]
            periodic_cells *= counts[a]
        else:
            origin[a] = lo[a]
            counts[a] = max(1, int(min((hi[a] - lo[a]) / cell, MOST_CELLS)))
    limit = max(1, cells_per_grain * n // periodic_cells + 1)
    open_cells = 1.0
    for a in range(3):
        if not periodic[a]:
            open_cells *= counts[a]
    while open_cells > limit:  # (no pow: libdevice's fuses multiply-adds, compiling.py)
        open_cells = 1.0
        for a in range(3):
            if not periodic[a]:
                counts[a] = max(1, (counts[a] + 1) // 2)
                open_cells *= counts[a]
    for a in range(3):
        if not periodic[a]:
            size[a] = max(cell, (hi[a] - lo[a]) / counts[a] * (1.0 + 1e-12))


def check_box(box, radius_max: float, skin: float) -> None:
    """The minimum image must be unique: every periodic length > 2 (2 R_max + skin)."""
    cut = 2.0 * radius_max + skin
    for name, length, periodic in zip(("lx", "ly", "lz"), (box.lx, box.ly, box.lz), box.periodic):
        if periodic and length <= 2.0 * cut:
            raise ValueError(f"box.{name} = {length:.6g} m is too small for periodic neighbours: it must exceed "
                             f"2 (2 R_max + skin) = {2 * cut:.6g} m")


def shifts_in_lengths(shifts, length: float) -> np.ndarray:
    """A checkpoint's pair shifts [m] in units of a periodic length (int8; 0 along an open axis)."""
    shifts = np.asarray(shifts, dtype=np.float64)
    return (np.rint(shifts / length) if length > 0 else np.zeros_like(shifts)).astype(np.int8)


def box_with_lengths(box, lengths):
    """``box`` (adem.Box) with the periodic lengths (3,) [m] of a deformed box."""
    return dataclasses.replace(box, **{name: float(length) for name, length, periodic
                                       in zip(("lx", "ly", "lz"), lengths, box.periodic) if periodic})
