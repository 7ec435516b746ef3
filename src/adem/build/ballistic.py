"""Ballistic aggregates of the dust-growth literature (BPCA and BCCA), SI units.

BPCA (ballistic particle–cluster aggregation): single grains come in along random straight
lines and stick where they first touch the growing cluster.  BCCA (ballistic
cluster–cluster aggregation): N = 2^K grains are merged hierarchically, two equal clusters
of 2^k grains at a time, each pair colliding along a random straight line.  BPCA bodies are
compact (fractal dimension D_f → 3), BCCA bodies are fluffy (D_f ≈ 1.9–2; Meakin;
Kozasa, Blum & Mukai 1992).

Contact: a grain (or cluster) moves until the centre distance to a grain of the target is the
bond length 2R − δ_eq (δ_eq: the equilibrium overlap of docs/model.md, "Normal force", so every new
bond starts at rest) and stops there.  Every other centre distance along the way stays
≥ 2R − δ_eq (the first contact along a straight line is found exactly), so no pair overlaps by
more than δ_eq.  A line that misses is drawn again.

Lines: the target's centres lie within r_t of its reference point (BPCA: the first grain; BCCA:
the target's centroid).  A line takes a uniformly random direction d and crosses the plane
through the reference point normal to d uniformly on the disc of radius r_t + r_p + (2R − δ_eq)
(r_p: the projectile's own radius about its centroid, 0 for one grain), which covers every
line that can hit; conditional on a hit, the lines are thus uniform over the target's
projection.  BCCA clusters are turned by independent uniform random rotations about their
centroids before every collision.

Bookkeeping.  BPCA: the cluster's grains sit in a hashed cell list (cells ≥ the search
radius); a line is marched in steps of 2R − δ_eq, looking only at the cells near it, and stops
once no later grain can touch earlier, so a line costs its length in cells up to the first
contact.  BCCA: for each line the target is projected onto the plane normal to d into a 2-d
hashed cell list, and each projectile grain looks up the target grains whose projections lie
within 2R − δ_eq of its own; the first contact is the smallest shift over those pairs (O(n) per
line, O(N log N) in all).  Measured on one core: 4096 grains in about 0.05 s (BPCA) and 0.03 s
(BCCA), 65 536 in about 1.1 s and 0.6 s.

Random stream (``numpy.random.Generator`` seeded with ``seed``): a line takes four uniforms,
cos θ = 2u₁ − 1, φ = 2π u₂ (direction) and the disc point at distance r √u₃, angle 2π u₄; a
BCCA rotation takes three (Shoemake's uniform unit quaternion), target first, then projectile,
then the lines of that collision.  Same seed → same body.

Grain order: BPCA in growth order (what :func:`adem.build.fractal_dimension` expects); BCCA
such that every aligned block of 2^k grains is one cluster of stage k (a rigid copy of it), the
target's grains before the projectile's.
"""
from __future__ import annotations

import math

import numba
import numpy as np

from ..model.material import Material
from .aggregate import (Body, _check_count, _check_seed, _contact_dict, _grain_geometry, _hash_cells, _insert,
                        _open_state, _scan)

__all__ = ["bpca_aggregate", "bcca_aggregate"]

_CELL = 1.25
"""Cell edge of the hashed grid, in bond lengths (≥ the search radius √1.25 ≈ 1.118 bond lengths)."""

_SEARCH_BUFFER = int(((math.sqrt(1.25) + 0.5) / 0.5) ** 3) + 2
"""Most centres (pairwise ≥ one bond length apart) within √1.25 bond lengths of a point, plus slack."""


# --- compiled kernels ---------------------------------------------------------------

@numba.njit(cache=True)
def _new_grid(n, size, ncell):
    """Empty hashed (index-periodic) cell list for n grains, cells of edge ``size`` [m], ``ncell``
    (3 ints) per direction: (head, next, size, cells, wrap, period) as :func:`adem.build.aggregate._scan` reads it."""
    return (np.full(ncell[0] * ncell[1] * ncell[2], -1, np.int64), np.full(n, -1, np.int64), np.full(3, size),
            ncell, np.ones(3, np.bool_), np.zeros(3))


@numba.njit(cache=True)
def _first_hit(positions, grid, p, d, r_target, bond, buf):
    """First contact of a grain moving from ``p`` [m] along the unit vector ``d``.

    The grains of ``grid`` (centres ``positions`` [m], all within ``r_target`` of the origin)
    are the target.  Returns (t, j): the smallest t with |p + t d − x_j| = ``bond`` and the
    grain j touched, or (∞, −1) when the line misses.  ``p`` must lie outside the ball of
    radius r_target + bond.
    """
    s0 = -(p[0] * d[0] + p[1] * d[1] + p[2] * d[2])
    b2 = p[0] * p[0] + p[1] * p[1] + p[2] * p[2] - s0 * s0
    reach2 = (r_target + bond) ** 2
    t_best, best = np.inf, -1
    if b2 >= reach2:
        return t_best, best
    half = np.sqrt(reach2 - b2)
    t_k, t_end = s0 - half, s0 + half  # every contact lies on this chord
    rho2 = 1.25 * bond * bond          # a centre within bond of the line is within √1.25 bond of a sample
    rho = np.sqrt(rho2)
    bond2 = bond * bond
    x = np.empty(3)
    # a grain found at sample t_k touches at t > t_k − rho − bond: stop when that cannot beat t_best
    while t_k - 0.5 * bond <= t_end and t_k - rho - bond < t_best:
        for e in range(3):
            x[e] = p[e] + t_k * d[e]
        found = _scan(positions, x, rho2, -1, False, buf, grid)
        for f in range(found):
            j = buf[f]
            s = 0.0
            for e in range(3):
                s += (positions[j, e] - p[e]) * d[e]
            miss2 = 0.0  # squared distance of x_j from the line, as |x_j − p − s d|² (no cancellation)
            for e in range(3):
                miss2 += (positions[j, e] - p[e] - s * d[e]) ** 2
            if miss2 < bond2:
                t = s - np.sqrt(bond2 - miss2)
                if t < t_best:
                    t_best, best = t, j
        t_k += bond
    return t_best, best


@numba.njit(cache=True)
def _random_line(rng, r_disc, frame):
    """Draw a line: rows of ``frame`` ← its direction d and two unit vectors spanning the plane
    normal to d; returns the coordinates (a, b) of its point on the disc of radius ``r_disc``."""
    cos_t = 2.0 * rng.random() - 1.0
    phi = 2.0 * np.pi * rng.random()
    sin_t = np.sqrt(1.0 - cos_t * cos_t)
    r = r_disc * np.sqrt(rng.random())
    psi = 2.0 * np.pi * rng.random()
    c, s = np.cos(phi), np.sin(phi)
    frame[0, 0], frame[0, 1], frame[0, 2] = sin_t * c, sin_t * s, cos_t
    frame[1, 0], frame[1, 1], frame[1, 2] = cos_t * c, cos_t * s, -sin_t
    frame[2, 0], frame[2, 1], frame[2, 2] = -s, c, 0.0
    return r * np.cos(psi), r * np.sin(psi)


@numba.njit(cache=True)
def _bpca(positions, bond, rng, cell, ncell, buf_len):
    """Grow ``len(positions)`` grains by BPCA from a first grain at the origin; returns lines drawn."""
    n = positions.shape[0]
    grid = _new_grid(n, cell, np.full(3, ncell, np.int64))
    buf = np.empty(buf_len, np.int64)
    frame, start = np.empty((3, 3)), np.empty(3)
    positions[0] = 0.0
    _insert(0, positions, grid)
    r_target = 0.0
    lines = 0
    for k in range(1, n):
        j = -1
        t = np.inf
        while j < 0:
            lines += 1
            a, b = _random_line(rng, r_target + bond, frame)
            for e in range(3):
                start[e] = a * frame[1, e] + b * frame[2, e] - (r_target + 2.0 * bond) * frame[0, e]
            t, j = _first_hit(positions, grid, start, frame[0], r_target, bond, buf)
        for e in range(3):
            positions[k, e] = start[e] + t * frame[0, e]
        _insert(k, positions, grid)
        r_target = max(r_target, np.sqrt(np.sum(positions[k] ** 2)))
    return lines


@numba.njit(cache=True)
def _turn(x, rng):
    """Move the cluster ``x`` [m] to its centroid and turn it by a uniform random rotation; returns its radius."""
    u1, u2, u3 = rng.random(), rng.random(), rng.random()
    qx = np.sqrt(1.0 - u1) * np.sin(2.0 * np.pi * u2)
    qy = np.sqrt(1.0 - u1) * np.cos(2.0 * np.pi * u2)
    qz = np.sqrt(u1) * np.sin(2.0 * np.pi * u3)
    qw = np.sqrt(u1) * np.cos(2.0 * np.pi * u3)
    rot = np.array([[1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
                    [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
                    [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)]])
    centroid = np.zeros(3)
    for i in range(x.shape[0]):
        centroid += x[i]
    centroid /= x.shape[0]
    r2 = 0.0
    for i in range(x.shape[0]):
        y = x[i] - centroid
        for e in range(3):
            x[i, e] = rot[e, 0] * y[0] + rot[e, 1] * y[1] + rot[e, 2] * y[2]
        r2 = max(r2, x[i, 0] ** 2 + x[i, 1] ** 2 + x[i, 2] ** 2)
    return np.sqrt(r2)


@numba.njit(cache=True)
def _collide(target, projectile, bond, rng, cell, ncell):
    """Turn both clusters, shoot the projectile at the target until it hits and stick it there; returns lines drawn.

    For a line with direction d, the projectile comes from −∞ d and pair (a, b) first touches
    after the shift t_ab = (x_a − x_b)·d − √(bond² − m²), m: the distance of the pair's
    projections on the plane normal to d; the shift is the smallest t_ab.  The target's
    projections sit in a 2-d hashed cell list (one cell along d).
    """
    r_t = _turn(target, rng)
    r_p = _turn(projectile, rng)
    n_t = target.shape[0]
    flat = np.zeros((n_t, 3))  # the target projected: (x·e₁, x·e₂, 0)
    along = np.empty(n_t)      # and x·d
    grid = _new_grid(n_t, cell, np.array([ncell, ncell, 1], np.int64))
    head, nxt = grid[0], grid[1]
    buf = np.empty(n_t, np.int64)
    frame, q = np.empty((3, 3)), np.zeros(3)
    bond2 = bond * bond
    lines = 0
    t_best = np.inf
    while t_best == np.inf:
        lines += 1
        a, b = _random_line(rng, r_t + r_p + bond, frame)
        head[:] = -1
        for i in range(n_t):
            along[i] = target[i, 0] * frame[0, 0] + target[i, 1] * frame[0, 1] + target[i, 2] * frame[0, 2]
            for e in (1, 2):
                flat[i, e - 1] = target[i, 0] * frame[e, 0] + target[i, 1] * frame[e, 1] + target[i, 2] * frame[e, 2]
            _insert(i, flat, grid)
        for k in range(projectile.shape[0]):
            w = projectile[k, 0] * frame[0, 0] + projectile[k, 1] * frame[0, 1] + projectile[k, 2] * frame[0, 2]
            for e in (1, 2):
                q[e - 1] = (projectile[k, 0] * frame[e, 0] + projectile[k, 1] * frame[e, 1]
                            + projectile[k, 2] * frame[e, 2]) + (a if e == 1 else b)
            found = _scan(flat, q, bond2, -1, False, buf, grid)
            for f in range(found):
                i = buf[f]
                miss2 = (flat[i, 0] - q[0]) ** 2 + (flat[i, 1] - q[1]) ** 2
                t = along[i] - w - np.sqrt(bond2 - miss2)
                if t < t_best:
                    t_best = t
    for k in range(projectile.shape[0]):
        for e in range(3):
            projectile[k, e] += a * frame[1, e] + b * frame[2, e] + t_best * frame[0, e]
    return lines


@numba.njit(cache=True)
def _bcca(positions, bond, rng, cell, ncells):
    """Merge ``len(positions)`` = 2^K single grains hierarchically; ``ncells[k]``: cells per
    direction of the projection grid for a target of 2^k grains.  Returns lines drawn."""
    n = positions.shape[0]
    positions[:] = 0.0
    lines = 0
    m = 1
    level = 0
    while m < n:
        for a in range(0, n, 2 * m):
            lines += _collide(positions[a:a + m], positions[a + m:a + 2 * m], bond, rng, cell, ncells[level])
        m *= 2
        level += 1
    return lines


# --- public builders ----------------------------------------------------------------

def _ballistic_body(builder, n, seed, positions, r, bond, material, contact) -> Body:
    state, gap = _open_state(positions, r, material)
    parameters = dict(builder=builder, n=n, radius=r, bond_length=bond, gap=gap, material=material.to_dict(),
                      contact=_contact_dict(contact))
    return Body(state=state, seed=seed, parameters=parameters, filling_target=None)


def bpca_aggregate(n, seed, *, material: Material = Material.silica(), radius=None, contact=None) -> Body:
    """A BPCA aggregate of ``n`` grains (ballistic particle–cluster aggregation, D_f ≈ 3).

    n      : number of grains (int ≥ 1)
    seed   : non-negative int seeding the random stream (same seed → same body)
    material, radius : grain material; radius [m] overrides ``material.radius``
    contact : the adem.Contact the body is for (default the seed's law): bonds sit at its
             rest overlap (δ_eq; JKR: δ_0 = a0²/(3R*)), where they carry no force

    Returns an open :class:`Body` (no volume, ``filling_target`` None): n mobile grains at rest
    in growth order, every grain after the first bonded at 2R − δ_eq to the grain it hit,
    shifted into a box [m] that exceeds the aggregate by 10R in every direction.
    """
    r, bond = _grain_geometry(material, radius, contact)
    n = _check_count("n", n)
    seed = _check_seed(seed)
    positions = np.empty((n, 3))
    _bpca(positions, bond, np.random.default_rng(seed), _CELL * bond, _hash_cells(n), _SEARCH_BUFFER)
    return _ballistic_body("bpca_aggregate", n, seed, positions, r, bond, material, contact)


def bcca_aggregate(n, seed, *, material: Material = Material.silica(), radius=None, contact=None) -> Body:
    """A BCCA aggregate of ``n`` = 2^K grains (ballistic cluster–cluster aggregation, D_f ≈ 1.95).

    n      : number of grains, a power of two (every collision joins two equal clusters)
    seed   : non-negative int seeding the random stream (same seed → same body)
    material, radius : grain material; radius [m] overrides ``material.radius``
    contact : the adem.Contact the body is for (default the seed's law): bonds sit at its
             rest overlap (δ_eq; JKR: δ_0 = a0²/(3R*)), where they carry no force

    Returns an open :class:`Body` like :func:`bpca_aggregate`'s; grain order: every aligned
    block of 2^k grains (indices j·2^k … (j+1)·2^k − 1) is one cluster of stage k.
    """
    r, bond = _grain_geometry(material, radius, contact)
    n = _check_count("n", n)
    if n & (n - 1):
        raise ValueError(f"n (the number of grains) must be a power of two (BCCA joins two equal clusters of 2^k grains at every "
                         f"stage), got {n}; the nearest are {1 << (n.bit_length() - 1)} and {1 << n.bit_length()}")
    seed = _check_seed(seed)
    positions = np.empty((n, 3))
    ncells = np.array([max(8, math.ceil(math.sqrt(2 << k))) for k in range(n.bit_length())], np.int64)
    _bcca(positions, bond, np.random.default_rng(seed), _CELL * bond, ncells)
    return _ballistic_body("bcca_aggregate", n, seed, positions, r, bond, material, contact)
