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


def grid_shape(lengths, periodic, lo, hi, n, cell, cells_per_grain=2):
    """Cells of at least ``cell`` [m] for n grains: per axis (x, y, z) their count, origin
    and size [m] (NumPy arrays).  Along a periodic axis the cells tile [0, L) (size L / n_a;
    a coordinate c lies in cell int(c / L · n_a)); along an open one they cover [lo, hi]
    (cell int((c − origin) / size)), their number bounded to about ``cells_per_grain``
    cells per grain (a dense table of cells then costs at most that much memory and time
    when a body flies apart; beyond it the cells grow)."""
    counts = np.ones(3, np.int64)
    origin = np.zeros(3)
    size = np.zeros(3)
    extent = np.zeros(3)
    periodic_cells = 1
    for a in range(3):
        if periodic[a]:
            counts[a] = max(1, int(lengths[a] / cell))
            size[a] = lengths[a] / counts[a]
            periodic_cells *= counts[a]
        else:
            origin[a] = lo[a]
            extent[a] = hi[a] - lo[a]
            counts[a] = max(1, int(extent[a] / cell))
    limit = max(1, cells_per_grain * n // periodic_cells + 1)
    open_axes = 0
    open_cells = 1
    for a in range(3):
        if not periodic[a]:
            open_axes += 1
            open_cells *= counts[a]
    if open_cells > limit:
        scale = (limit / open_cells) ** (1.0 / open_axes)
        for a in range(3):
            if not periodic[a]:
                counts[a] = limit if open_axes == 1 else max(1, int(counts[a] * scale))
    for a in range(3):
        if not periodic[a]:
            size[a] = max(cell, extent[a] / counts[a] * (1.0 + 1e-12))
    return counts, origin, size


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
