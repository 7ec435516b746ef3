"""Cell list + half Verlet list with skin for a box periodic in x, y and open in z.

Each pair (i < j) within R_i + R_j + skin is listed once, with the periodic shift
(s_x L_x, s_y L_y), s ∈ {−1, 0, 1} (int8), that takes x_j to the image nearest x_i, so that
the force loop needs no minimum-image arithmetic.  Grain indices are int32, so that a pair
takes 10 bytes.  Pairs of two immobile grains are left out.  The list stays
valid while no grain has moved more than half the skin since the build.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..geometry import nearest_image

_nearest_image = njit(cache=True, inline="always")(nearest_image)


@njit(cache=True, parallel=True)
def wrap_positions(x, images, lx, ly):
    """Fold x, y into [0, L) and count the crossings in ``images``."""
    for i in prange(x.shape[0]):
        kx = math.floor(x[i, 0] / lx)
        ky = math.floor(x[i, 1] / ly)
        if kx != 0:
            x[i, 0] -= kx * lx
            images[i, 0] += kx
            if x[i, 0] >= lx:  # round-off of a value just below 0
                x[i, 0] -= lx
                images[i, 0] += 1
        if ky != 0:
            x[i, 1] -= ky * ly
            images[i, 1] += ky
            if x[i, 1] >= ly:
                x[i, 1] -= ly
                images[i, 1] += 1


@njit(cache=True)
def _axis_offsets(n):
    """Neighbour-cell offsets along a periodic axis of n cells, each cell visited once."""
    if n >= 3:
        return np.array([-1, 0, 1])
    if n == 2:
        return np.array([0, 1])
    return np.array([0])


@njit(cache=True)
def _grid(x, radius, lx, ly, skin):
    """Cells of at least 2 R_max + skin: counts (nx, ny, nz), lowest z and z cell size."""
    n = x.shape[0]
    cs = 2.0 * radius.max() + skin
    nx = max(1, int(lx / cs))
    ny = max(1, int(ly / cs))
    z0 = x[:, 2].min()
    zr = x[:, 2].max() - z0
    nz = max(1, int(zr / cs))
    nz = min(nz, max(1, 2 * n // (nx * ny) + 1))  # a flying-apart body: taller cells, bounded memory
    cz = max(cs, zr / nz * (1.0 + 1e-12))
    return nx, ny, nz, z0, cz


@njit(cache=True)
def _cells(x, lx, ly, nx, ny, nz, z0, cz):
    """Cell index of every grain, z-major: (iz ny + iy) nx + ix."""
    n = x.shape[0]
    cell = np.empty(n, np.int64)
    for i in range(n):
        ix = min(int(x[i, 0] / lx * nx), nx - 1)
        iy = min(int(x[i, 1] / ly * ny), ny - 1)
        iz = min(int((x[i, 2] - z0) / cz), nz - 1)
        cell[i] = (iz * ny + iy) * nx + ix
    return cell


@njit(cache=True)
def _bin(x, lx, ly, nx, ny, nz, z0, cz):
    n = x.shape[0]
    cell = _cells(x, lx, ly, nx, ny, nz, z0, cz)
    start = np.zeros(nx * ny * nz + 1, np.int64)
    for i in range(n):
        start[cell[i] + 1] += 1
    for c in range(nx * ny * nz):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    items = np.empty(n, np.int64)
    for i in range(n):  # ascending i within each cell: deterministic
        items[fill[cell[i]]] = i
        fill[cell[i]] += 1
    return cell, start, items


@njit(cache=True)
def spatial_order(x, radius, lx, ly, skin):
    """A stable permutation that lists the grains cell by cell (z-major), so that grains
    close in space are close in memory.  Positions must be wrapped."""
    nx, ny, nz, z0, cz = _grid(x, radius, lx, ly, skin)
    return np.argsort(_cells(x, lx, ly, nx, ny, nz, z0, cz), kind="mergesort")


@njit(cache=True)
def _scan(i, x, radius, immobile, lx, ly, skin, nx, ny, nz, cell, start, items, offx, offy,
          out_j, out_sx, out_sy, pos):
    """Count (pos < 0) or write (pos ≥ 0) the partners j > i of grain i; returns the count."""
    c = cell[i]
    ix = c % nx
    iy = (c // nx) % ny
    iz = c // (nx * ny)
    count = 0
    for dz in range(-1, 2):
        jz = iz + dz
        if jz < 0 or jz >= nz:
            continue
        for ox in offx:
            jx = (ix + ox) % nx
            for oy in offy:
                jy = (iy + oy) % ny
                cc = (jz * ny + jy) * nx + jx
                for k in range(start[cc], start[cc + 1]):
                    j = items[k]
                    if j <= i or (immobile[i] and immobile[j]):
                        continue
                    sx, dx = _nearest_image(x[j, 0] - x[i, 0], lx)
                    sy, dy = _nearest_image(x[j, 1] - x[i, 1], ly)
                    ddz = x[j, 2] - x[i, 2]
                    cut = radius[i] + radius[j] + skin
                    if dx * dx + dy * dy + ddz * ddz < cut * cut:
                        if pos >= 0:
                            out_j[pos + count] = j
                            out_sx[pos + count] = sx
                            out_sy[pos + count] = sy
                        count += 1
    return count


@njit(cache=True, parallel=True)
def build_pairs(x, radius, immobile, lx, ly, skin):
    """Half pair list of grains closer than R_i + R_j + skin.

    Returns (pair_i, pair_j, shift_x, shift_y) sorted by i, then by cell traversal: int32
    grain indices and int8 shifts in units of lx, ly.  Positions must already be wrapped
    into [0, lx) × [0, ly).
    """
    n = x.shape[0]
    if n >= 2 ** 31:
        raise ValueError("the pair list holds int32 grain indices: at most 2^31 − 1 grains")
    nx, ny, nz, z0, cz = _grid(x, radius, lx, ly, skin)
    cell, start, items = _bin(x, lx, ly, nx, ny, nz, z0, cz)
    offx = _axis_offsets(nx)
    offy = _axis_offsets(ny)
    dummy_i = np.empty(0, np.int32)
    dummy_s = np.empty(0, np.int8)
    counts = np.empty(n + 1, np.int64)
    counts[0] = 0
    for i in prange(n):
        counts[i + 1] = _scan(i, x, radius, immobile, lx, ly, skin, nx, ny, nz, cell, start, items,
                              offx, offy, dummy_i, dummy_s, dummy_s, -1)
    for i in range(n):
        counts[i + 1] += counts[i]
    npairs = counts[n]
    pj = np.empty(npairs, np.int32)
    sx = np.empty(npairs, np.int8)
    sy = np.empty(npairs, np.int8)
    pi = np.empty(npairs, np.int32)
    for i in prange(n):
        _scan(i, x, radius, immobile, lx, ly, skin, nx, ny, nz, cell, start, items,
              offx, offy, pj, sx, sy, counts[i])
        for k in range(counts[i], counts[i + 1]):
            pi[k] = i
    return pi, pj, sx, sy


def check_box(lx: float, ly: float, radius_max: float, skin: float) -> None:
    """The minimum image must be unique: both periodic lengths > 2 (2 R_max + skin)."""
    cut = 2.0 * radius_max + skin
    for name, length in (("lx", lx), ("ly", ly)):
        if length <= 2.0 * cut:
            raise ValueError(f"box.{name} = {length:.6g} m is too small for periodic neighbours: it must exceed "
                             f"2 (2 R_max + skin) = {2 * cut:.6g} m")
