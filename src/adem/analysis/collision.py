"""Collisions of two aggregates (issue 19): fragments, growth efficiency, outcome, structure.

Pure functions of positions [m], radii [m], masses [kg], velocities [m/s] and a per-grain
``origin`` (0 = grain of the target, 1 = grain of the projectile).  The box is open by
default (``box=None``, no periodicity); positions are then used as they are, so pass
unwrapped ones.  Centres of mass and fragment velocities are mass-weighted means.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from ..state import Box
from .fragments import contact_pairs, fragments

__all__ = ["CollisionFragments", "collision_fragments", "growth_efficiency", "OutcomeThresholds",
           "CollisionOutcome", "classify_collision", "body_motion", "restitution",
           "filling_factor_gyration", "filling_factor_hull", "coordination_number",
           "TARGET", "PROJECTILE", "OUTCOMES"]

TARGET, PROJECTILE = 0, 1
OUTCOMES = ("sticking", "bouncing", "fragmentation", "mass_transfer", "undetermined")


def _per_grain(name: str, value, n: int) -> np.ndarray:
    arr = np.broadcast_to(np.asarray(value, dtype=np.float64), (n,))
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ValueError(f"{name} must be finite and > 0 for every grain")
    return arr


def _vectors(name: str, value, n: int | None = None) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3 or (n is not None and arr.shape[0] != n):
        want = f"({n}, 3)" if n is not None else "(N, 3)"
        raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    return arr


# --------------------------------------------------------------------------- fragments
@dataclasses.dataclass(frozen=True)
class CollisionFragments:
    """Connected components of the contact network (δ > 0), ordered by mass.

    labels : (N,) per grain, its fragment, 0 = heaviest (ties: more grains first, then the
    order of :func:`adem.analysis.fragments`);  masses : (n,) fragment masses [kg], heaviest
    first (the mass distribution);  sizes : (n,) grains per fragment, in the same order.
    """

    labels: np.ndarray
    masses: np.ndarray
    sizes: np.ndarray

    @property
    def n_fragments(self) -> int:
        return int(self.masses.size)

    @property
    def total_mass(self) -> float:
        return float(np.sum(self.masses))

    @property
    def largest_mass(self) -> float:
        """Mass of the heaviest fragment [kg]."""
        return float(self.masses[0])

    @property
    def second_mass(self) -> float:
        """Mass of the second heaviest fragment [kg]; 0 when there is only one."""
        return float(self.masses[1]) if self.masses.size > 1 else 0.0


def collision_fragments(positions, radii, masses, box: Box | None = None) -> CollisionFragments:
    """Fragments by contact of the grains: connected components of the network δ > 0.

    positions (N, 3) [m];  radii, masses : (N,) or scalar [m, kg];  box : None (default)
    for an open box, or a :class:`Box` for periodic x, y.
    """
    positions = _vectors("positions", positions)
    n = positions.shape[0]
    if n == 0:
        raise ValueError("collision_fragments needs at least one grain")
    masses = _per_grain("masses", masses, n)
    by_size = fragments(positions, radii, box)
    mass = np.bincount(by_size.labels, weights=masses, minlength=by_size.n_fragments)
    order = np.argsort(-mass, kind="stable")         # ties keep the by-size order
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    return CollisionFragments(rank[by_size.labels], mass[order], by_size.sizes[order])


def growth_efficiency(largest_mass: float, target_mass: float, projectile_mass: float) -> float:
    """f_gro = (M_largest − M_target) / M_projectile (Wada et al. 2009): 1 for perfect
    sticking, 0 when the largest fragment is as heavy as the target was, < 0 for net
    erosion or disruption.  Masses [kg]."""
    if not (math.isfinite(projectile_mass) and projectile_mass > 0):
        raise ValueError(f"projectile_mass must be a mass > 0 kg, got {projectile_mass!r}")
    return (float(largest_mass) - float(target_mass)) / float(projectile_mass)


def _mass_mean(values: np.ndarray, masses, select) -> np.ndarray:
    """Mass-weighted mean of ``values`` (N, 3) over the grains ``select`` (mask, indices or None)."""
    masses = _per_grain("masses", masses, values.shape[0])
    index = np.arange(values.shape[0]) if select is None else np.arange(values.shape[0])[select]
    if index.size == 0:
        raise ValueError("a centre of mass needs at least one selected grain")
    return masses[index] @ values[index] / np.sum(masses[index])


def body_motion(positions, velocities, masses, select=None) -> tuple[np.ndarray, np.ndarray]:
    """Centre of mass [m] and its velocity [m/s] of the grains ``select`` (bool mask or
    indices; None: all).  positions, velocities (N, 3);  masses (N,) or scalar [kg]."""
    positions = _vectors("positions", positions)
    velocities = _vectors("velocities", velocities, positions.shape[0])
    return _mass_mean(positions, masses, select), _mass_mean(velocities, masses, select)


# --------------------------------------------------------------------------- outcome
@dataclasses.dataclass(frozen=True)
class OutcomeThresholds:
    """Thresholds of :func:`classify_collision`.

    intact : a body counts as intact in a fragment that holds at least this fraction of
    its mass (default 0.9);  growth : f_gro above which a collision that is neither
    sticking nor bouncing counts as mass transfer rather than fragmentation (default 0,
    i.e. the largest fragment, the target's remnant, ends heavier than the target was).
    """

    intact: float = 0.9
    growth: float = 0.0

    def __post_init__(self) -> None:
        if not (0.5 < self.intact <= 1.0):
            raise ValueError(f"intact must lie in (0.5, 1], got {self.intact!r}")
        if not (math.isfinite(self.growth) and -1.0 <= self.growth < 1.0):
            raise ValueError(f"growth must lie in [-1, 1), got {self.growth!r}")


@dataclasses.dataclass(frozen=True)
class CollisionOutcome:
    """Result of :func:`classify_collision`.

    label : one of :data:`OUTCOMES`;  fragments : the fragments by contact;
    target_mass, projectile_mass : M_T, M_P [kg] (from ``origin``);  growth_efficiency :
    f_gro;  target_fragment, projectile_fragment : labels of the fragments holding the most
    target / projectile mass (A and B);  target_retained, projectile_retained : the fraction
    of M_T in A and of M_P in B;  separation_speed : (V_B − V_A)·(r_B − r_A)/|r_B − r_A|
    [m/s] of their centres of mass (> 0: moving apart; NaN when A = B or the centres coincide);
    restitution : see :func:`restitution`, NaN unless the label is "bouncing" and an
    impact velocity was given.
    """

    label: str
    fragments: CollisionFragments
    target_mass: float
    projectile_mass: float
    growth_efficiency: float
    target_fragment: int
    projectile_fragment: int
    target_retained: float
    projectile_retained: float
    separation_speed: float
    restitution: float


def classify_collision(positions, radii, masses, velocities, origin, box: Box | None = None,
                       thresholds: OutcomeThresholds = OutcomeThresholds(),
                       impact_velocity=None, normal=None) -> CollisionOutcome:
    """Outcome of a collision of a target (``origin`` 0) and a projectile (``origin`` 1),
    from the grains after it.

    Fragments by contact (δ > 0) are those of :func:`collision_fragments`.  With M_T, M_P
    the masses of the two bodies, A the fragment holding the most target mass and B the
    one holding the most projectile mass (ties: the heavier fragment), t = (target mass in
    A) / M_T, p = (projectile mass in B) / M_P, f_gro = (M_largest − M_T) / M_P and
    ``intact``, ``growth`` from ``thresholds``, the first rule that holds gives the label:

    1. "sticking": A = B and t ≥ intact and p ≥ intact — one fragment holds (nearly) all
       of both bodies.
    2. A ≠ B and t ≥ intact and p ≥ intact — two (nearly) intact bodies, not touching:
       "bouncing" when their centres of mass move apart (separation speed > 0), else
       "undetermined" (they have not met yet, or are not separating: look later).
    3. "mass_transfer": A is the heaviest fragment and f_gro > growth — the target
       survives as the largest fragment and ends heavier than it was, while the
       projectile did not stick as a whole (it broke, part of it stayed on the target).
    4. "fragmentation": otherwise — no net growth of the target: erosion, a shattered
       projectile that leaves nothing behind, or the disruption of both bodies.

    positions, velocities (N, 3) [m, m/s] (unwrapped);  radii, masses (N,) or scalar;
    origin (N,) of 0 and 1;  impact_velocity : the relative velocity V_P − V_T of the
    bodies before the collision [m/s] (e.g. from :func:`body_motion` of the initial
    state), for the restitution coefficient;  normal : see :func:`restitution`.
    """
    positions = _vectors("positions", positions)
    n = positions.shape[0]
    velocities = _vectors("velocities", velocities, n)
    masses = _per_grain("masses", masses, n)
    origin = np.asarray(origin)
    if origin.shape != (n,) or not np.all((origin == TARGET) | (origin == PROJECTILE)):
        raise ValueError(f"origin must be ({n},) of 0 (target) and 1 (projectile)")
    is_projectile = origin == PROJECTILE
    if is_projectile.all() or not is_projectile.any():
        raise ValueError("origin must name at least one target and one projectile grain")
    frags = collision_fragments(positions, radii, masses, box)
    m_t, m_p = float(masses[~is_projectile].sum()), float(masses[is_projectile].sum())
    per_body = [np.bincount(frags.labels[sel], weights=masses[sel], minlength=frags.n_fragments)
                for sel in (~is_projectile, is_projectile)]
    a, b = (int(np.argmax(m)) for m in per_body)     # argmax takes the lowest label: the heavier
    t, p = per_body[0][a] / m_t, per_body[1][b] / m_p
    f_gro = growth_efficiency(frags.largest_mass, m_t, m_p)
    separation, e = math.nan, math.nan
    if a != b:
        (r_a, v_a), (r_b, v_b) = (body_motion(positions, velocities, masses, frags.labels == k) for k in (a, b))
        gap = float(np.linalg.norm(r_b - r_a))
        if gap > 0:                                   # coinciding centres leave it NaN: undetermined
            separation = float((v_b - v_a) @ (r_b - r_a)) / gap
    intact = thresholds.intact
    if a == b and t >= intact and p >= intact:
        label = "sticking"
    elif t >= intact and p >= intact:
        label = "bouncing" if separation > 0 else "undetermined"
        if label == "bouncing" and impact_velocity is not None:
            e = restitution(velocities, masses, frags.labels, a, b, impact_velocity, normal)
    elif a == 0 and f_gro > thresholds.growth:
        label = "mass_transfer"
    else:
        label = "fragmentation"
    return CollisionOutcome(label, frags, m_t, m_p, f_gro, a, b, float(t), float(p), separation, e)


def restitution(velocities, masses, labels, a: int, b: int, impact_velocity, normal=None) -> float:
    """Restitution coefficient of the centres of mass of fragments ``a`` and ``b``.

    e = |ΔV_after| / |ΔV_before| with ΔV_after = V_b − V_a (mass-weighted fragment
    velocities) and ΔV_before = ``impact_velocity`` (V_P − V_T before the collision)
    [m/s];  with a unit ``normal`` n (e.g. the collision axis), the normal coefficient
    e = |ΔV_after · n| / |ΔV_before · n| instead.  labels (N,) as in
    :class:`CollisionFragments`.  Meaningful for a bounce; :func:`classify_collision`
    gives it only then (NaN otherwise).
    """
    velocities = _vectors("velocities", velocities)
    labels = np.asarray(labels)
    v_a, v_b = (_mass_mean(velocities, masses, labels == k) for k in (a, b))
    before, after = np.asarray(impact_velocity, dtype=np.float64).reshape(3), v_b - v_a
    if normal is not None:
        n = np.asarray(normal, dtype=np.float64).reshape(3)
        n = n / np.linalg.norm(n)
        before, after = before @ n, after @ n
    scale = float(np.linalg.norm(before))
    if not scale > 0:
        raise ValueError("the impact velocity (along the normal) must not be zero")
    return float(np.linalg.norm(after)) / scale


# --------------------------------------------------------------------------- structure
def filling_factor_gyration(positions, radii) -> float:
    """Filling factor from the radius of gyration: φ = Σ R_i³ / R_c³ with the
    characteristic radius R_c = sqrt(5/3) R_g (= N (R/R_c)³ for equal grains; Mukai et
    al. 1992, Suyama et al. 2008).  R_g² = Σ w_i |x_i − x_c|² with grain-volume weights
    w_i ∝ R_i³ (mass weights for one density; plain mean for equal grains).  A homogeneous
    ball of radius R_s and filling φ gives R_c = R_s and back φ.  Needs ≥ 2 grains."""
    positions = _vectors("positions", positions)
    if positions.shape[0] < 2:
        raise ValueError("the gyration filling factor needs at least 2 grains (R_g = 0 for one)")
    volume = _per_grain("radii", radii, positions.shape[0]) ** 3
    w = volume / volume.sum()
    rg2 = float(w @ np.sum((positions - w @ positions) ** 2, axis=1))
    if not rg2 > 0:
        raise ValueError("all grain centres coincide: R_g = 0")
    return float(volume.sum() / (5.0 / 3.0 * rg2) ** 1.5)


def filling_factor_hull(positions, radii, grown: bool = True) -> float:
    """Filling factor φ = Σ V_grain / V from the convex hull of the grain centres.

    grown=True (default): V is the volume of the hull grown by the mean grain radius r,
    exact by Steiner's formula V = V_h + S_h r + M_h r² + 4/3 π r³ (S_h the hull's area,
    M_h = ½ Σ_edges length × angle between the outward normals of the two faces), so the
    hull wraps the grains themselves and a simple cubic block tends to π/6 from below.
    grown=False: V = V_h, the hull of the centres alone (over-estimates φ, above 1 for
    small bodies).  Needs ≥ 4 centres not in one plane (scipy.spatial.ConvexHull).
    """
    positions = _vectors("positions", positions)
    radii = _per_grain("radii", radii, positions.shape[0])
    if positions.shape[0] < 4:
        raise ValueError("a hull volume needs at least 4 grain centres")
    try:
        hull = ConvexHull(positions)
    except QhullError as err:
        raise ValueError("the grain centres lie in a plane or on a line: no hull volume") from err
    grains = 4.0 / 3.0 * math.pi * float(np.sum(radii**3))
    if not grown:
        return grains / hull.volume
    r = float(np.mean(radii))
    normals, facets = hull.equations[:, :3], hull.simplices
    mean_curvature = 0.0
    for corner in range(3):                           # edge opposite each corner of each facet
        other = hull.neighbors[:, corner]
        edge = positions[facets[:, (corner + 1) % 3]] - positions[facets[:, (corner + 2) % 3]]
        cos = np.clip(np.einsum("ij,ij->i", normals, normals[other]), -1.0, 1.0)
        mean_curvature += 0.25 * float(np.sum(np.linalg.norm(edge, axis=1) * np.arccos(cos)))
    volume = hull.volume + hull.area * r + mean_curvature * r**2 + 4.0 / 3.0 * math.pi * r**3
    return grains / volume


def coordination_number(positions, radii, box: Box | None = None, select=None) -> float:
    """Mean number of contacts (δ > 0) per grain of the set ``select`` (bool mask or
    indices; None: all grains); contacts with grains outside the set count too (for a
    fragment there are none).  box : None for an open box, or a periodic :class:`Box`."""
    positions = _vectors("positions", positions)
    n = positions.shape[0]
    i, j = contact_pairs(positions, radii, box)
    per_grain = np.bincount(i, minlength=n) + np.bincount(j, minlength=n)
    chosen = per_grain if select is None else per_grain[select]
    if chosen.size == 0:
        raise ValueError("coordination_number needs at least one selected grain")
    return float(np.mean(chosen))
