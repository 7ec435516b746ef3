"""Fallback configurations for the benchmarks (used when ``adem.build`` can't be imported,
or with ``--builder fallback``).

``random_attachment_slab``: a porous body grown grain by grain.  Each new grain is put
at centre distance 2R − δ_eq from a randomly chosen grain of the body (random direction),
so every grain has at least one bond at the equilibrium overlap δ_eq; a candidate is
rejected if it overlaps any other grain by more than δ_eq, if it sticks out of the box
(periodic in x and y, 0 ≤ z ± R ≤ L_z), or if the coarse cell (≈ 10 R) it falls in is
already filled beyond ``cap`` × the target filling factor.  The cap makes the body fill
the box evenly (without it, attachment to random grains grows a denser blob around the
seed instead of a slab that spans the box).  Grains that fail ``tries`` times in a row stop being
chosen as parents (as in Bridson's Poisson-disc sampling), so the growth ends.

``square_wall``: a square monolayer of immobile grains with their tops at z = 0
(spacing ≥ 2R, so wall grains do not touch).

The growth is compiled with Numba: 30 000 grains take ≈ 0.2 s once compiled (≈ 3 s with the
first compilation), 10⁶ grains ≈ 17 s.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _grow(lx, ly, lz, radius, bond, max_overlap, n_target, seed, coarse, capacity, tries, x0):
    np.random.seed(seed)
    ncx = max(1, int(lx / (2.0 * radius)))
    ncy = max(1, int(ly / (2.0 * radius)))
    ncz = max(1, int(lz / (2.0 * radius)))
    cwx, cwy, cwz = lx / ncx, ly / ncy, lz / ncz
    head = -np.ones(ncx * ncy * ncz, np.int64)
    nxt = -np.ones(n_target, np.int64)
    kx = max(1, int(round(lx / coarse)))
    ky = max(1, int(round(ly / coarse)))
    kz = max(1, int(round(lz / coarse)))
    count = np.zeros(kx * ky * kz, np.int64)
    x = np.empty((n_target, 3))
    active = np.empty(n_target, np.int64)
    fails = np.zeros(n_target, np.int64)
    min_d2 = (2.0 * radius - max_overlap) ** 2
    n = 0
    n_active = 0
    attempts = 0
    # the seed grain
    x[0, 0], x[0, 1], x[0, 2] = x0[0], x0[1], x0[2]
    n = 1
    active[0] = 0
    n_active = 1
    c = (min(int(x0[2] / cwz), ncz - 1) * ncy + min(int(x0[1] / cwy), ncy - 1)) * ncx + min(int(x0[0] / cwx), ncx - 1)
    head[c] = 0
    count[(min(int(x0[2] / lz * kz), kz - 1) * ky + min(int(x0[1] / ly * ky), ky - 1)) * kx
          + min(int(x0[0] / lx * kx), kx - 1)] += 1
    while n < n_target and n_active > 0:
        attempts += 1
        a = np.random.randint(0, n_active)
        p = active[a]
        uz = 2.0 * np.random.random() - 1.0
        phi = 2.0 * math.pi * np.random.random()
        s = math.sqrt(max(0.0, 1.0 - uz * uz))
        cx = x[p, 0] + bond * s * math.cos(phi)
        cy = x[p, 1] + bond * s * math.sin(phi)
        cz = x[p, 2] + bond * uz
        cx -= math.floor(cx / lx) * lx
        cy -= math.floor(cy / ly) * ly
        if cx >= lx:
            cx -= lx
        if cy >= ly:
            cy -= ly
        kc = 0
        ix = iy = iz = 0
        ok = radius <= cz <= lz - radius
        if ok:
            kc = (min(int(cz / lz * kz), kz - 1) * ky + min(int(cy / ly * ky), ky - 1)) * kx + min(int(cx / lx * kx), kx - 1)
            ok = count[kc] < capacity
        if ok:
            ix = min(int(cx / cwx), ncx - 1)
            iy = min(int(cy / cwy), ncy - 1)
            iz = min(int(cz / cwz), ncz - 1)
            for dz in range(-1, 2):
                jz = iz + dz
                if jz < 0 or jz >= ncz or not ok:
                    continue
                for dy in range(-1, 2):
                    if not ok:
                        break
                    jy = (iy + dy) % ncy
                    for dx in range(-1, 2):
                        jx = (ix + dx) % ncx
                        q = head[(jz * ncy + jy) * ncx + jx]
                        while q >= 0:
                            if q != p:
                                ddx = x[q, 0] - cx
                                ddy = x[q, 1] - cy
                                ddx -= lx * round(ddx / lx)
                                ddy -= ly * round(ddy / ly)
                                ddz = x[q, 2] - cz
                                if ddx * ddx + ddy * ddy + ddz * ddz < min_d2:
                                    ok = False
                                    break
                            q = nxt[q]
                        if not ok:
                            break
        if ok:
            x[n, 0], x[n, 1], x[n, 2] = cx, cy, cz
            c = (iz * ncy + iy) * ncx + ix
            nxt[n] = head[c]
            head[c] = n
            count[kc] += 1
            active[n_active] = n
            n_active += 1
            fails[p] = 0
            n += 1
        else:
            fails[p] += 1
            if fails[p] >= tries:
                n_active -= 1
                active[a] = active[n_active]
    return x[:n].copy(), attempts


def random_attachment_slab(length, width, filling, radius, equilibrium_overlap, seed=1, depth=None,
                           cap=1.1, coarse=10.0, tries=60):
    """Positions (N, 3) [m] of a porous body in the box ``width × depth × length`` (units
    of R; depth defaults to width), z ∈ [0, length R], N = filling × box volume / grain
    volume (rounded).  Every grain has a bond at exactly 2R − δ_eq to its parent; no
    overlap anywhere exceeds δ_eq.  Returns (positions, info dict)."""
    depth = width if depth is None else depth
    lx, ly, lz = width * radius, depth * radius, length * radius
    v_grain = 4.0 / 3.0 * math.pi * radius**3
    n_target = int(round(filling * lx * ly * lz / v_grain))
    kx, ky, kz = (max(1, int(round(L / (coarse * radius)))) for L in (lx, ly, lz))
    capacity = int(math.ceil(cap * filling * (lx * ly * lz / (kx * ky * kz)) / v_grain))
    x0 = np.array([0.5 * lx, 0.5 * ly, 0.5 * lz])
    pos, attempts = _grow(lx, ly, lz, radius, 2.0 * radius - equilibrium_overlap,
                          equilibrium_overlap * (1.0 + 1e-9), n_target, seed,
                          coarse * radius, capacity, tries, x0)
    info = dict(method="random attachment at δ_eq with local filling cap (benchmarks/_slab.py)",
                n_target=n_target, n=len(pos), attempts=int(attempts), cap=cap, coarse_cell_R=coarse,
                box=(lx, ly, lz), filling=len(pos) * v_grain / (lx * ly * lz))
    return pos, info


def square_wall(lx, ly, radius):
    """Centres (M, 3) of a square monolayer, tops at z = 0, spacing lx/nx ≥ 2R."""
    nx, ny = max(1, int(lx / (2.0 * radius))), max(1, int(ly / (2.0 * radius)))
    gx, gy = np.meshgrid((np.arange(nx) + 0.5) * lx / nx, (np.arange(ny) + 0.5) * ly / ny, indexing="ij")
    return np.column_stack([gx.ravel(), gy.ravel(), np.full(nx * ny, -radius)])
