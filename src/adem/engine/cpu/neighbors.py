"""Cell list + half Verlet list with skin, each axis periodic or open.

Each pair (i < j) within R_i + R_j + skin is listed once, with the periodic shifts
(s_x L_x, s_y L_y, s_z L_z), s ∈ {−1, 0, 1} (int8; 0 along an open axis), that take x_j to
the image nearest x_i, so that the force loop needs no minimum-image arithmetic.  Grain
indices are int32, so that a pair takes 10 bytes (11 with z periodic).  Pairs of two
immobile grains are left out.  The list stays valid while no grain has moved more than
half the skin since the build.

``lengths`` (3,) holds the periodic lengths [m] and ``periodic`` (3,) uint8 the flags
(adem.Box.lengths, .periodic).  Along a periodic axis the cells tile [0, L); along an open
one they cover the grains' range at their full resolution however far grains have flown.
Only the occupied cells are kept (sorted by their z-major index, found by bisection) once
the grid has more than DENSE_CELLS_PER_GRAIN cells per grain; below that a dense table of
every cell is indexed directly.  So a grain that flies off costs its own cell, and never
coarser cells for everyone (a grid of bounded size did that: five grains 500 R from a
2400-grain sphere made its build 5 times slower).
"""
from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..geometry import DENSE_CELLS_PER_GRAIN, grid_into, nearest_image, wrap_coordinate

_nearest_image = njit(cache=True, inline="always")(nearest_image)
_grid_into = njit(cache=True)(grid_into)
_wrap_coordinate = njit(cache=True, inline="always")(wrap_coordinate)


@njit(cache=True, parallel=True)
def wrap_positions(x, images, lengths, periodic):
    """Fold the periodic coordinates into [0, L) and count the crossings in ``images``."""
    for i in prange(x.shape[0]):
        for a in range(3):
            if not periodic[a]:
                continue
            x[i, a], k = _wrap_coordinate(x[i, a], lengths[a])
            images[i, a] += k


@njit(cache=True)
def _axis_offsets(n, periodic):
    """Neighbour-cell offsets along an axis of n cells: each cell visited once along a
    periodic axis, −1, 0, 1 (bounds checked by the caller) along an open one."""
    if n >= 3 or not periodic:
        return np.array([-1, 0, 1])
    if n == 2:
        return np.array([0, 1])
    return np.array([0])


@njit(cache=True)
def _grid(x, radius, lengths, periodic, skin):
    """Cells of at least 2 R_max + skin: per axis (x, y, z) their count, origin and size
    (engine/geometry.grid_into) over the grains' range."""
    lo = np.zeros(3)
    hi = np.zeros(3)
    for a in range(3):
        if not periodic[a]:
            lo[a] = x[:, a].min()
            hi[a] = x[:, a].max()
    n = max(1, x.shape[0])
    counts = np.ones(3, np.int64)
    origin = np.zeros(3)
    size = np.zeros(3)
    _grid_into(lengths, periodic, lo, hi, n, 2.0 * radius.max() + skin, max(2, 2 ** 62 // n), counts, origin, size)
    return counts, origin, size



@njit(cache=True, inline="always")
def _cell_of(c, a, lengths, periodic, counts, origin, size):
    """The cell index along axis a of coordinate c."""
    if periodic[a]:
        return min(int(c / lengths[a] * counts[a]), counts[a] - 1)
    return min(int((c - origin[a]) / size[a]), counts[a] - 1)


@njit(cache=True)
def _cells(x, lengths, periodic, counts, origin, size):
    """Cell index of every grain, z-major: (iz ny + iy) nx + ix."""
    n = x.shape[0]
    cell = np.empty(n, np.int64)
    for i in range(n):
        ix = _cell_of(x[i, 0], 0, lengths, periodic, counts, origin, size)
        iy = _cell_of(x[i, 1], 1, lengths, periodic, counts, origin, size)
        iz = _cell_of(x[i, 2], 2, lengths, periodic, counts, origin, size)
        cell[i] = (iz * counts[1] + iy) * counts[0] + ix
    return cell


@njit(cache=True)
def _bin(x, lengths, periodic, counts, origin, size):
    """(cell of every grain, the occupied cells' indices ``keys`` (ascending), their first
    entries ``start`` in ``items`` (one more at the end), ``items`` the grains cell by cell,
    ascending within each: deterministic).  A dense grid (at most DENSE_CELLS_PER_GRAIN
    cells per grain) keeps every cell: keys is then empty and cell c starts at start[c]."""
    n = x.shape[0]
    cell = _cells(x, lengths, periodic, counts, origin, size)
    total = counts[0] * counts[1] * counts[2]
    if total <= DENSE_CELLS_PER_GRAIN * max(n, 1):
        start = np.zeros(total + 1, np.int64)
        for i in range(n):
            start[cell[i] + 1] += 1
        for c in range(total):
            start[c + 1] += start[c]
        fill = start[:-1].copy()
        items = np.empty(n, np.int64)
        for i in range(n):
            items[fill[cell[i]]] = i
            fill[cell[i]] += 1
        return cell, np.empty(0, np.int64), start, items
    items = np.argsort(cell, kind="mergesort")
    occupied = 0
    for k in range(n):
        if k == 0 or cell[items[k]] != cell[items[k - 1]]:
            occupied += 1
    keys = np.empty(occupied, np.int64)
    start = np.empty(occupied + 1, np.int64)
    u = -1
    for k in range(n):
        if k == 0 or cell[items[k]] != cell[items[k - 1]]:
            u += 1
            keys[u] = cell[items[k]]
            start[u] = k
    start[occupied] = n
    return cell, keys, start, items


@njit(cache=True, inline="always")
def _cell_entry(keys, cc):
    """Where cell cc's grains start in _bin's ``start``: cc itself in a dense grid (empty
    ``keys``), else its place among the occupied cells, or −1 if it holds none."""
    if keys.shape[0] == 0:
        return cc
    u = np.searchsorted(keys, cc)
    if u < keys.shape[0] and keys[u] == cc:
        return u
    return -1


@njit(cache=True)
def spatial_order(x, radius, lengths, periodic, skin):
    """A stable permutation that lists the grains cell by cell (z-major), so that grains
    close in space are close in memory.  Positions must be wrapped."""
    counts, origin, size = _grid(x, radius, lengths, periodic, skin)
    return np.argsort(_cells(x, lengths, periodic, counts, origin, size), kind="mergesort")


@njit(cache=True, inline="always")
def _neighbour_cell(i, o, a, periodic, counts):
    """Cell i + o along axis a (wrapped if periodic), or −1 past an open axis's end."""
    j = i + o
    if periodic[a]:
        return j % counts[a]
    return j if 0 <= j < counts[a] else -1


@njit(cache=True)
def _scan(i, x, radius, immobile, lengths, periodic, skin, counts, cell, keys, start, items, offx, offy, offz,
          out_j, out_sx, out_sy, out_sz, pos):
    """Count (pos < 0) or write (pos ≥ 0) the partners j > i of grain i; returns the count."""
    c = cell[i]
    nx = counts[0]
    ny = counts[1]
    ix = c % nx
    iy = (c // nx) % ny
    iz = c // (nx * ny)
    count = 0
    for oz in offz:
        jz = _neighbour_cell(iz, oz, 2, periodic, counts)
        if jz < 0:
            continue
        for ox in offx:
            jx = _neighbour_cell(ix, ox, 0, periodic, counts)
            if jx < 0:
                continue
            for oy in offy:
                jy = _neighbour_cell(iy, oy, 1, periodic, counts)
                if jy < 0:
                    continue
                u = _cell_entry(keys, (jz * ny + jy) * nx + jx)
                if u < 0:
                    continue
                for k in range(start[u], start[u + 1]):
                    j = items[k]
                    if j <= i or (immobile[i] and immobile[j]):
                        continue
                    dx = x[j, 0] - x[i, 0]
                    dy = x[j, 1] - x[i, 1]
                    ddz = x[j, 2] - x[i, 2]
                    sx = 0
                    sy = 0
                    sz = 0
                    if periodic[0]:
                        sx, dx = _nearest_image(dx, lengths[0])
                    if periodic[1]:
                        sy, dy = _nearest_image(dy, lengths[1])
                    if periodic[2]:
                        sz, ddz = _nearest_image(ddz, lengths[2])
                    cut = radius[i] + radius[j] + skin
                    if dx * dx + dy * dy + ddz * ddz < cut * cut:
                        if pos >= 0:
                            out_j[pos + count] = j
                            out_sx[pos + count] = sx
                            out_sy[pos + count] = sy
                            out_sz[pos + count] = sz
                        count += 1
    return count


@njit(cache=True, parallel=True)
def build_pairs(x, radius, immobile, lengths, periodic, skin):
    """Half pair list of grains closer than R_i + R_j + skin.

    Returns (pair_i, pair_j, shift_x, shift_y, shift_z) sorted by i, then by cell traversal:
    int32 grain indices and int8 shifts in units of the periodic lengths.  Periodic
    coordinates must already be wrapped into [0, L).
    """
    n = x.shape[0]
    if n >= 2 ** 31:
        raise ValueError("the pair list holds int32 grain indices: at most 2^31 − 1 grains")
    counts, origin, size = _grid(x, radius, lengths, periodic, skin)
    cell, keys, start, items = _bin(x, lengths, periodic, counts, origin, size)
    offx = _axis_offsets(counts[0], periodic[0])
    offy = _axis_offsets(counts[1], periodic[1])
    offz = _axis_offsets(counts[2], periodic[2])
    dummy_i = np.empty(0, np.int32)
    dummy_s = np.empty(0, np.int8)
    found = np.empty(n + 1, np.int64)
    found[0] = 0
    for i in prange(n):
        found[i + 1] = _scan(i, x, radius, immobile, lengths, periodic, skin, counts, cell, keys, start, items, offx,
                             offy, offz, dummy_i, dummy_s, dummy_s, dummy_s, -1)
    for i in range(n):
        found[i + 1] += found[i]
    npairs = found[n]
    pj = np.empty(npairs, np.int32)
    sx = np.empty(npairs, np.int8)
    sy = np.empty(npairs, np.int8)
    sz = np.empty(npairs, np.int8)
    pi = np.empty(npairs, np.int32)
    for i in prange(n):
        _scan(i, x, radius, immobile, lengths, periodic, skin, counts, cell, keys, start, items, offx, offy, offz,
              pj, sx, sy, sz, found[i])
        for k in range(found[i], found[i + 1]):
            pi[k] = i
    return pi, pj, sx, sy, sz
