"""Porous aggregates built by least-filled attachment (docs/model.md, "Porous cuboid"), SI units.

The growth rule
---------------
Every grain carries a *local count*: the number of grain centres within 5R of its centre,
itself included (local filling factor = count · V_grain / (4/3 π (5R)³)).  Starting from
one grain, the builder repeatedly

1. takes an *active* grain of smallest count, ties broken uniformly at random;
2. draws up to ``max_failed_directions`` uniformly random directions and puts a new grain
   touching it at the centre distance 2R − δ_eq (δ_eq: the equilibrium overlap, docs/model.md, so
   every bond starts at rest); a direction is rejected when the new grain lies outside the
   volume or overlaps any third grain by more than δ_eq (centre distance < 2R − δ_eq,
   minimum image in the periodic directions);
3. on success adds the grain and increments the counts of every grain within 5R of it;
   when every direction failed, *retires* the grain for good and goes back to 1.

Retiring is permanent: grains are only ever added, so the free solid angle around a
grain can only shrink, and a grain that failed this many times would hardly ever succeed
later.  Each pick either adds a grain or retires one, so a build takes at most 2N picks and
never hangs; when no active grain is left before N grains are placed, :class:`BuildError`
reports the highest filling factor reached.

Bookkeeping (what makes it near-linear in N): the counts are kept incrementally, grains
live in a cell list (cells ≥ 2R), and the active grains sit in *buckets* by count.  A
bucket is an array with append-on-insert and swap-remove (the last member fills the hole);
a count increment removes a grain from bucket c and appends it to bucket c + 1.  The
neighbours of a new grain are incremented in ascending grain index, then the new grain is
appended to its bucket.

Random stream (a ``numpy.random.Generator`` seeded with ``seed``): the first grain of a
slab takes three uniforms (x, y, z in that order); each pick takes one uniform u and
chooses member ⌊u m⌋ of the lowest non-empty bucket (m members); each direction takes two,
cos θ = 2u₁ − 1 and φ = 2π u₂.  With these rules the result is a function of the seed
alone, and an independent slow implementation can reproduce it choice by choice.
"""
from __future__ import annotations

import dataclasses
import math
import numbers

import numba
import numpy as np
from numba.typed import List

from .._version import __version__
from ..model.law import Contact
from ..model.material import Material
from ..state import Box, State

__all__ = ["Body", "BuildError", "porous_cuboid", "fractal_aggregate", "fractal_dimension"]

MAX_FILLING = 0.74
"""Upper bound on a target filling factor (close packing is π/√18 ≈ 0.7405)."""

COUNT_RADIUS = 5.0
"""Radius of the local-count sphere, in grain radii."""

_FRACTAL_GAP = 10.0
"""Empty space between an unconfined aggregate and its periodic images, in grain radii."""


class BuildError(ValueError):
    """The target cannot be reached: every grain was retired before N grains were placed.

    ``n_reached`` grains were placed, giving the filling factor ``filling_reached``.
    """

    def __init__(self, message: str, n_reached: int, filling_reached: float):
        super().__init__(message)
        self.n_reached = n_reached
        self.filling_reached = filling_reached


@dataclasses.dataclass(frozen=True, eq=False)
class Body:
    """A built body: its grains (at rest) and how it was made.

    state          : :class:`adem.State` of mobile grains at rest, in growth order (index 0 is
                     the first grain); positions [m] inside the box, z ∈ [0, box.lz]
    seed           : the seed of the random stream
    parameters     : resolved builder parameters (SI units; lengths in m), ``material`` as a dict
    filling_target : the requested global filling factor (None for an unconfined aggregate)
    version        : adem version that built it
    """

    state: State
    seed: int
    parameters: dict
    filling_target: float | None
    version: str = __version__

    @property
    def box(self) -> Box:
        return self.state.box

    @property
    def n(self) -> int:
        return self.state.n

    @property
    def filling(self) -> float:
        """Global filling factor N V_grain / V [-]: V is the sphere of a porous sphere
        (``parameters["sphere_radius"]``), otherwise the box volume L_x L_y L_z."""
        box = self.box
        sphere = self.parameters.get("sphere_radius")
        volume = box.area * box.lz if sphere is None else _grain_volume(sphere)
        return float(np.sum(4.0 / 3.0 * np.pi * self.state.radii**3) / volume)


# --- compiled growth kernel ---------------------------------------------------------

@numba.njit(cache=True)
def _cell_coord(x, size, n, wrap):
    """Cell index along one direction of coordinate ``x`` [m]."""
    c = int(np.floor(x / size))
    if wrap:
        return c % n
    return min(max(c, 0), n - 1)


@numba.njit(cache=True)
def _cell_span(c, reach, n, wrap):
    """(first cell, number of cells) within ``reach`` cells of ``c``, each cell once."""
    if wrap:
        if 2 * reach + 1 >= n:
            return 0, n
        return c - reach, 2 * reach + 1
    lo = max(c - reach, 0)
    return lo, min(c + reach, n - 1) - lo + 1


@numba.njit(cache=True)
def _cell_id(x, grid):
    """Flat cell index of position ``x`` [m]."""
    _, _, size, ncell, wrap, _ = grid
    c0 = _cell_coord(x[0], size[0], ncell[0], wrap[0])
    c1 = _cell_coord(x[1], size[1], ncell[1], wrap[1])
    c2 = _cell_coord(x[2], size[2], ncell[2], wrap[2])
    return (c0 * ncell[1] + c1) * ncell[2] + c2


@numba.njit(cache=True)
def _distance2(positions, j, x, period):
    """Squared distance [m²] from grain j to ``x``, minimum image where period > 0."""
    d2 = 0.0
    for d in range(3):
        dx = x[d] - positions[j, d]
        if period[d] > 0.0:
            dx -= period[d] * np.rint(dx / period[d])
        d2 += dx * dx
    return d2


@numba.njit(cache=True)
def _scan(positions, x, r2, skip, first_only, buf, grid):
    """Grains (other than ``skip``) closer than sqrt(r2) [m] to ``x``, written to ``buf``.

    Returns how many were found; with ``first_only`` it stops at the first one.
    """
    head, nxt, size, ncell, wrap, period = grid
    r = np.sqrt(r2)
    lo = np.empty(3, np.int64)
    m = np.empty(3, np.int64)
    for d in range(3):
        c = _cell_coord(x[d], size[d], ncell[d], wrap[d])
        lo[d], m[d] = _cell_span(c, int(r / size[d]) + 1, ncell[d], wrap[d])
    found = 0
    for a in range(m[0]):
        ca = (lo[0] + a) % ncell[0]
        for b in range(m[1]):
            cb = (lo[1] + b) % ncell[1]
            for e in range(m[2]):
                j = head[(ca * ncell[1] + cb) * ncell[2] + (lo[2] + e) % ncell[2]]
                while j >= 0:
                    if j != skip and _distance2(positions, j, x, period) < r2:
                        buf[found] = j
                        found += 1
                        if first_only:
                            return found
                    j = nxt[j]
    return found


@numba.njit(cache=True)
def _bag_add(bags, size, slot, i, b):
    """Append grain i to bucket b (doubling its storage when full)."""
    arr = bags[b]
    if size[b] == arr.shape[0]:
        grown = np.empty(2 * arr.shape[0], np.int64)
        grown[:size[b]] = arr[:size[b]]
        bags[b] = grown
        arr = grown
    arr[size[b]] = i
    slot[i] = size[b]
    size[b] += 1


@numba.njit(cache=True)
def _bag_remove(bags, size, slot, i, b):
    """Remove grain i from bucket b; the bucket's last member takes its place."""
    arr = bags[b]
    last = arr[size[b] - 1]
    arr[slot[i]] = last
    slot[last] = slot[i]
    size[b] -= 1
    slot[i] = -1


@numba.njit(cache=True)
def _wrap(x, period):
    """Fold periodic coordinates of ``x`` into [0, period) (one step suffices here)."""
    for d in range(3):
        if period[d] > 0.0:
            if x[d] < 0.0:
                x[d] += period[d]
            if x[d] >= period[d]:
                x[d] -= period[d]


@numba.njit(cache=True)
def _inside(x, region):
    """Whether centre ``x`` [m] is allowed: region = (z_lo, z_hi, c_x, c_y, c_z, r_max²), i.e.
    z_lo ≤ x_z ≤ z_hi and |x − c|² ≤ r_max² (r_max = ∞: no ball)."""
    if not region[0] <= x[2] <= region[1]:
        return False
    d2 = 0.0
    for d in range(3):
        d2 += (x[d] - region[2 + d]) ** 2
    return d2 <= region[5]


@numba.njit(cache=True)
def _try_attach(i, n, positions, rng, bond, max_failed, region, buf, grid):
    """Try up to ``max_failed`` random directions to place grain n touching grain i.

    On success the new centre is in ``positions[n]`` and True is returned.
    """
    period = grid[5]
    x = positions[n]
    for _ in range(max_failed):
        cos_t = 2.0 * rng.random() - 1.0
        phi = 2.0 * np.pi * rng.random()
        sin_t = np.sqrt(1.0 - cos_t * cos_t)
        x[0] = positions[i, 0] + bond * sin_t * np.cos(phi)
        x[1] = positions[i, 1] + bond * sin_t * np.sin(phi)
        x[2] = positions[i, 2] + bond * cos_t
        _wrap(x, period)
        if _inside(x, region) and _scan(positions, x, bond * bond, i, True, buf, grid) == 0:
            return True
    return False


@numba.njit(cache=True)
def _insert(n, positions, grid):
    """Enter grain n into the cell list of ``grid``."""
    head, nxt = grid[0], grid[1]
    cell = _cell_id(positions[n], grid)
    nxt[n] = head[cell]
    head[cell] = n


@numba.njit(cache=True)
def _add_grain(n, positions, counts, bags, size, slot, buf, count_r2, grid):
    """Enter grain n into the counts, buckets and cell list; returns its count."""
    found = _scan(positions, positions[n], count_r2, n, False, buf, grid)
    for j in np.sort(buf[:found]):
        counts[j] += 1
        if slot[j] >= 0:
            _bag_remove(bags, size, slot, j, counts[j] - 1)
            _bag_add(bags, size, slot, j, counts[j])
    counts[n] = found + 1
    _insert(n, positions, grid)
    _bag_add(bags, size, slot, n, counts[n])
    return counts[n]


@numba.njit(cache=True)
def _grow(positions, radius, bond, max_failed, rng, size, ncell, wrap, period, region):
    """Grow ``len(positions)`` grains from ``positions[0]``; returns how many were placed.

    radius, bond (= 2R − δ_eq) [m]; cell grid: cell ``size`` [m], ``ncell`` cells per direction,
    ``wrap`` (cell index periodic), ``period`` [m] (minimum image where > 0); the new grain's
    centre must lie in ``region`` (see :func:`_inside`).
    """
    n_target = positions.shape[0]
    # centres are ≥ bond apart, so at most ((5R + bond/2) / (bond/2))³ lie within 5R
    n_buckets = int(((COUNT_RADIUS * radius + 0.5 * bond) / (0.5 * bond)) ** 3) + 2
    grid = (np.full(ncell[0] * ncell[1] * ncell[2], -1, np.int64), np.full(n_target, -1, np.int64),
            size, ncell, wrap, period)
    bags = List()
    for _ in range(n_buckets):
        bags.append(np.empty(16, np.int64))
    bag_size = np.zeros(n_buckets, np.int64)
    slot = np.full(n_target, -1, np.int64)
    counts = np.zeros(n_target, np.int64)
    buf = np.empty(n_buckets, np.int64)
    count_r2 = (COUNT_RADIUS * radius) ** 2
    lowest = _add_grain(0, positions, counts, bags, bag_size, slot, buf, count_r2, grid)
    n = 1
    while n < n_target:
        while lowest < n_buckets and bag_size[lowest] == 0:
            lowest += 1
        if lowest == n_buckets:
            break
        i = bags[lowest][int(rng.random() * bag_size[lowest])]
        if _try_attach(i, n, positions, rng, bond, max_failed, region, buf, grid):
            lowest = min(lowest, _add_grain(n, positions, counts, bags, bag_size, slot, buf, count_r2, grid))
            n += 1
        else:
            _bag_remove(bags, bag_size, slot, i, counts[i])
    return n


# --- input checks -------------------------------------------------------------------

def _check_seed(seed) -> int:
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise ValueError(f"seed must be a non-negative int, got {seed!r}")
    return int(seed)


def _check_positive(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


def _check_count(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise ValueError(f"{name} must be an int >= 1, got {value!r}")
    return int(value)


def _grain_geometry(material: Material, radius, contact=None) -> tuple[float, float]:
    """(R [m], bond length 2R − δ [m]) of grains of ``material`` with radius ``radius``, δ the
    rest overlap of the contact law ``contact`` (an adem.Contact; None: the seed's, δ_eq)."""
    if not isinstance(material, Material):
        raise ValueError(f"material must be an adem.Material, got {type(material).__name__}")
    if contact is not None and not isinstance(contact, Contact):
        raise ValueError(f"contact must be an adem.Contact, got {type(contact).__name__}")
    r = material.radius if radius is None else _check_positive("radius", radius)
    return r, 2.0 * r - (contact or Contact()).module().rest_overlap(material, 0.5 * r)


def _contact_dict(contact) -> dict:
    """The contact law a body was built for, as its parameters record it (Contact.to_dict)."""
    return (contact or Contact()).to_dict()


def _grain_volume(radius: float) -> float:
    return 4.0 / 3.0 * math.pi * radius**3


def _hash_cells(n: int) -> int:
    """Cells per direction of the hashed (index-periodic) grid of an unconfined aggregate of n grains."""
    return max(8, math.ceil((2.0 * n) ** (1.0 / 3.0)))


def _run_growth(positions, radius, bond, max_failed, rng, grid, z_range=(-math.inf, math.inf),
                ball=None) -> int:
    """Call the kernel with ``grid = (cell size, cells, wrap, period)`` arrays; returns N placed.

    New centres must lie in ``z_range`` = (z_lo, z_hi) [m] and, if ``ball`` = (centre [m],
    r_max [m]) is given, within r_max of the centre.
    """
    size, ncell, wrap, period = grid
    centre, r_max = ((0.0, 0.0, 0.0), math.inf) if ball is None else ball
    region = np.array([*z_range, *centre, r_max * r_max], np.float64)
    return _grow(positions, radius, bond, max_failed, rng,
                 np.asarray(size, np.float64), np.asarray(ncell, np.int64),
                 np.asarray(wrap, np.bool_), np.asarray(period, np.float64), region)


def _check_filling(filling) -> float:
    filling = _check_positive("filling", filling)
    if filling >= MAX_FILLING:
        raise ValueError(f"filling must lie in (0, {MAX_FILLING}), got {filling!r}")
    return filling


def _check_reached(builder, n, n_target, filling, max_failed, volume, radius) -> None:
    """Raise :class:`BuildError` when growth stopped at n < n_target grains in ``volume`` [m³]."""
    if n < n_target:
        reached = n * _grain_volume(radius) / volume
        raise BuildError(f"{builder}: target filling factor {filling} is unreachable: every grain was "
                         f"retired ({max_failed} failed directions each) after {n} of {n_target} grains; "
                         f"the highest filling factor reached is {reached:.4f}", n, reached)


def _open_state(positions, radius, material):
    """State of an open body: ``positions`` [m] shifted into a box that exceeds the grains' extent
    by the gap 10R in every direction (so periodic images never touch); returns (state, gap [m])."""
    gap = _FRACTAL_GAP * radius
    low = positions.min(axis=0) - radius - 0.5 * gap
    extent = positions.max(axis=0) + radius + 0.5 * gap - low
    return State(positions - low, radius, Box(*extent), densities=material.density), gap


# --- public builders ----------------------------------------------------------------

def porous_cuboid(length, width, filling, seed, *, depth=None, material: Material = Material.silica(),
                  radius=None, contact=None, units: str = "radii", max_failed_directions: int = 50,
                  periodic_z: bool = False) -> Body:
    """A porous slab of prescribed global filling factor, periodic in x and y (and in z
    with ``periodic_z``).

    length : extent L_z along z (the confined direction, the body lies in z ∈ [0, L_z];
             with ``periodic_z`` the period along z)
    width  : extent L_x along x (periodic)
    depth  : extent L_y along y (periodic); default ``width``
    units  : "radii" (default) — lengths in grain radii R; "m" — lengths in metres
    filling: target ⟨φ⟩ = N V_grain / (L_x L_y L_z), in (0, 0.74); N = round(φ V / V_grain)
    seed   : non-negative int seeding the random stream (same seed → same body)
    material, radius : grain material; radius [m] overrides ``material.radius``
    contact : the adem.Contact the body is for (default the seed's law): bonds sit at its
             rest overlap (δ_eq; JKR: δ_0 = a0²/(3R*)), where they carry no force
    max_failed_directions : failed directions after which a grain is retired (module docs)
    periodic_z : a body that fills a box periodic in x, y and z (the isotropic compression):
             no confining faces; centres in z ∈ [0, L_z), the minimum image along z too for
             overlaps and local counts, L_z ≥ 4R; the first grain's z is u₃ L_z

    Returns a :class:`Body` whose state holds N mobile grains at rest in
    ``Box(L_x, L_y, L_z)``, each wholly inside z ∈ [0, L_z] (``Box(L_x, L_y, L_z,
    periodic=(True, True, True))`` with ``periodic_z``).  Raises :class:`BuildError`
    when every grain is retired before N grains are placed.
    """
    r, bond = _grain_geometry(material, radius, contact)
    if units not in ("radii", "m"):
        raise ValueError(f"units must be 'radii' or 'm', got {units!r}")
    scale = r if units == "radii" else 1.0
    lz = _check_positive("length", length) * scale
    lx = _check_positive("width", width) * scale
    ly = _check_positive("depth", width if depth is None else depth) * scale
    if lz < 2.0 * r:
        raise ValueError(f"length must be at least one grain diameter (2R = {2 * r:.4g} m), got {lz:.4g} m")
    periodic_z = bool(periodic_z)
    for name, value in (("width", lx), ("depth", ly)) + ((("length", lz),) if periodic_z else ()):
        if value < 4.0 * r:
            raise ValueError(f"{name} must be at least two grain diameters (4R = {4 * r:.4g} m) so that the "
                             f"minimum image sees every overlap, got {value:.4g} m")
    filling = _check_filling(filling)
    seed = _check_seed(seed)
    max_failed = _check_count("max_failed_directions", max_failed_directions)
    volume = lx * ly * lz
    n_target = round(filling * volume / _grain_volume(r))
    if n_target < 1:
        raise ValueError(f"filling {filling} of a {volume:.4g} m³ box is less than one grain")

    rng = np.random.default_rng(seed)
    positions = np.empty((n_target, 3))
    u = rng.random(3)
    positions[0] = (u[0] * lx, u[1] * ly, u[2] * lz if periodic_z else r + u[2] * (lz - 2.0 * r))
    ncell = [max(1, int(edge // (2.0 * r))) for edge in (lx, ly, lz)]
    grid = ([lx / ncell[0], ly / ncell[1], lz / ncell[2]], ncell, [True, True, periodic_z],
            [lx, ly, lz if periodic_z else 0.0])
    n = _run_growth(positions, r, bond, max_failed, rng, grid, (-math.inf, math.inf) if periodic_z else (r, lz - r))
    _check_reached("porous_cuboid", n, n_target, filling, max_failed, volume, r)
    parameters = dict(builder="porous_cuboid", length=lz, width=lx, depth=ly, radius=r, bond_length=bond,
                      n_target=n_target, max_failed_directions=max_failed, material=material.to_dict(),
                      periodic_z=periodic_z, contact=_contact_dict(contact))
    state = State(positions, r, Box(lx, ly, lz, periodic=(True, True, periodic_z)), densities=material.density)
    return Body(state=state, seed=seed, parameters=parameters, filling_target=filling)


def fractal_aggregate(n, seed, *, material: Material = Material.silica(), radius=None, contact=None,
                      max_failed_directions: int = 50) -> Body:
    """An unconfined aggregate of ``n`` grains grown by the same least-filled attachment.

    No volume, no periodicity during growth: the first grain sits at the origin and the
    aggregate grows freely.  The returned state is shifted into a box [m] that exceeds the
    aggregate's extent by 10R in every direction, so its periodic images never touch.
    Grains are in growth order (what :func:`fractal_dimension` expects).
    """
    r, bond = _grain_geometry(material, radius, contact)
    n = _check_count("n", n)
    seed = _check_seed(seed)
    max_failed = _check_count("max_failed_directions", max_failed_directions)
    rng = np.random.default_rng(seed)
    positions = np.zeros((n, 3))
    grid = ([2.0 * r] * 3, [_hash_cells(n)] * 3, [True] * 3, [0.0] * 3)
    placed = _run_growth(positions, r, bond, max_failed, rng, grid)
    if placed < n:
        raise BuildError(f"fractal_aggregate: every grain was retired after {placed} of {n} grains",
                         placed, math.nan)
    state, gap = _open_state(positions, r, material)
    parameters = dict(builder="fractal_aggregate", n=n, radius=r, bond_length=bond, gap=gap,
                      max_failed_directions=max_failed, material=material.to_dict(), contact=_contact_dict(contact))
    return Body(state=state, seed=seed, parameters=parameters, filling_target=None)


def fractal_dimension(positions, radius, *, min_grains: int = 16) -> float:
    """Fractal dimension D_f of an aggregate from the scaling N ∝ R_g^D_f over its growth.

    positions : (N, 3) grain centres [m] in growth order, unwrapped (as :func:`fractal_aggregate`
                returns them); radius : grain radius R [m].
    Method: for the first k grains (the aggregate at growth stage k), R_g(k)² is the mean
    squared distance of the centres from their centroid plus 3/5 R² (each grain a solid
    sphere).  D_f is the least-squares slope of log k against log R_g(k) over 30 stages
    spaced evenly in log k between ``min_grains`` and N.
    """
    x = np.asarray(positions, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"positions must be an (N, 3) array, got shape {x.shape}")
    radius = _check_positive("radius", radius)
    min_grains = _check_count("min_grains", min_grains)
    if x.shape[0] < 2 * min_grains:
        raise ValueError(f"fractal_dimension needs at least 2·min_grains = {2 * min_grains} grains, "
                         f"got {x.shape[0]}")
    k = np.unique(np.geomspace(min_grains, x.shape[0], 30).round().astype(np.int64))
    centred = x - x[0]
    sum_x = np.cumsum(centred, axis=0)[k - 1]
    sum_x2 = np.cumsum(np.einsum("ij,ij->i", centred, centred))[k - 1]
    rg2 = sum_x2 / k - np.einsum("ij,ij->i", sum_x, sum_x) / k**2 + 0.6 * radius**2
    return float(np.polyfit(0.5 * np.log(rg2), np.log(k), 1)[0])
