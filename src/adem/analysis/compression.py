"""Compression of a granular sample (issue 20): stress tensor, piston pressure, fits of P(φ).

Sign convention: σ is the mechanics stress tensor, tension positive,

    σ = −(1/V) [ Σ_pairs r_ij ⊗ F_ij + Σ_i m_i v_i ⊗ v_i ],

with r_ij = x_j − x_i (minimum image) and F_ij the force on j from i (repulsion along +r_ij).
The pressure P = −tr σ / 3 = (1/3V) [ Σ r_ij · F_ij + Σ m_i |v_i|² ] is positive for a
compressed packing (repulsive contacts) and for a gas of free grains.  SI units: m, N, kg,
m/s, m³, Pa.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy.optimize import curve_fit

from ..state import Box
from .fits import LinearFit, linear_fit
from .fragments import minimum_image

__all__ = ["Stress", "stress_tensor", "branch_vectors", "piston_pressure", "PowerLawFit",
           "fit_power_law", "CompressionLawFit", "fit_compression_law", "CurveComparison",
           "compare_curves", "wall_branches", "bin_means"]


# --------------------------------------------------------------------------- stress
@dataclasses.dataclass(frozen=True)
class Stress:
    """Stress tensor [Pa] (tension positive) and its parts; ``tensor = contact + kinetic``."""

    contact: np.ndarray
    kinetic: np.ndarray
    volume: float

    @property
    def tensor(self) -> np.ndarray:
        return self.contact + self.kinetic

    @property
    def pressure(self) -> float:
        """P = −tr σ / 3 [Pa], positive under compression."""
        return -float(np.trace(self.tensor)) / 3.0

    @property
    def contact_pressure(self) -> float:
        """The contact (virial) part of P [Pa]."""
        return -float(np.trace(self.contact)) / 3.0


def branch_vectors(positions, i, j, box: Box | None = None) -> np.ndarray:
    """r_ij = x_j − x_i [m] of the pairs (i, j), minimum image in the periodic x, y of
    ``box`` (None: open box)."""
    positions = np.asarray(positions, dtype=np.float64)
    return minimum_image(positions[np.asarray(j)] - positions[np.asarray(i)], box)


def stress_tensor(branches, forces, volume: float, masses=None, velocities=None) -> Stress:
    """σ = −(1/V) [Σ r_ij ⊗ F_ij + Σ m_i v_i ⊗ v_i] (see the module docstring).

    branches (P, 3) : r_ij = x_j − x_i [m] (minimum image, e.g. :func:`branch_vectors`);
    forces (P, 3) : the force on j from i in each pair [N] (adhesion included, with its
    sign);  volume : V [m³];  masses (N,) or scalar [kg] and velocities (N, 3) [m/s] : the
    kinetic part, left out when None.  Pass velocities relative to the mean flow if the
    sample moves as a whole.
    """
    if not (math.isfinite(volume) and volume > 0):
        raise ValueError(f"volume must be > 0 m³, got {volume!r}")
    branches, forces = np.asarray(branches, dtype=np.float64), np.asarray(forces, dtype=np.float64)
    if branches.shape != forces.shape or branches.ndim != 2 or branches.shape[1] != 3:
        raise ValueError(f"branches and forces must both be (P, 3), got {branches.shape} and {forces.shape}")
    contact = -np.einsum("pa,pb->ab", branches, forces) / volume
    kinetic = np.zeros((3, 3))
    if (masses is None) != (velocities is None):
        raise ValueError("give both masses and velocities for the kinetic part, or neither")
    if velocities is not None:
        velocities = np.asarray(velocities, dtype=np.float64)
        if velocities.ndim != 2 or velocities.shape[1] != 3:
            raise ValueError(f"velocities must be (N, 3), got {velocities.shape}")
        m = np.broadcast_to(np.asarray(masses, dtype=np.float64), velocities.shape[:1])
        kinetic = -np.einsum("i,ia,ib->ab", m, velocities, velocities) / volume
    return Stress(contact, kinetic, float(volume))


def piston_pressure(forces, area: float, normal=(0.0, 0.0, 1.0)) -> float:
    """Force per area on a piston [Pa]: Σ F · n / A.

    forces (..., 3) : the forces the grains exert on the piston [N] (one per grain or
    contact, or their sum);  area : A [m²];  normal : n, the unit normal pointing from the
    sample into the piston (+z for a lid above the sample), so that a pushed piston
    reads positive.
    """
    if not (math.isfinite(area) and area > 0):
        raise ValueError(f"area must be > 0 m², got {area!r}")
    n = np.asarray(normal, dtype=np.float64).reshape(3)
    n = n / np.linalg.norm(n)
    total = np.asarray(forces, dtype=np.float64).reshape(-1, 3).sum(axis=0)
    return float(total @ n) / area


# --------------------------------------------------------------------------- fits of P(φ)
def _curve(phi, pressure, name: str, minimum: int = 3) -> tuple[np.ndarray, np.ndarray]:
    phi = np.asarray(phi, dtype=np.float64).ravel()
    pressure = np.asarray(pressure, dtype=np.float64).ravel()
    if phi.shape != pressure.shape:
        raise ValueError(f"{name}: phi and pressure need the same length, got {phi.size} and {pressure.size}")
    if phi.size < minimum:
        raise ValueError(f"{name}: needs at least {minimum} points, got {phi.size}")
    if not (np.all(np.isfinite(phi)) and np.all(np.isfinite(pressure))):
        raise ValueError(f"{name}: phi and pressure must be finite (drop NaN points first)")
    if np.any(phi <= 0) or np.any(phi > 1):
        raise ValueError(f"{name}: filling factors must lie in (0, 1]")
    return phi, pressure


def _positive(pressure: np.ndarray, name: str) -> None:
    if np.any(pressure <= 0):
        raise ValueError(f"{name}: the fit is in log P and needs P > 0 at every point "
                         "(drop the unloaded points first)")


@dataclasses.dataclass(frozen=True)
class PowerLawFit:
    """P = P0 φ^n, fitted as the line log P = log P0 + n log φ (``line``).  p0 [Pa]; its
    error is P0 times the error of log P0 (first order)."""

    line: LinearFit

    @property
    def p0(self) -> float:
        return math.exp(self.line.intercept)

    @property
    def p0_error(self) -> float:
        return self.p0 * self.line.intercept_error

    @property
    def exponent(self) -> float:
        return self.line.slope

    @property
    def exponent_error(self) -> float:
        return self.line.slope_error

    def __call__(self, phi):
        return self.p0 * np.asarray(phi, dtype=np.float64) ** self.exponent


def fit_power_law(phi, pressure) -> PowerLawFit:
    """Fit P = P0 φ^n in log space (least squares in log P, i.e. relative errors) to at
    least 3 points with 0 < φ ≤ 1, distinct φ, P > 0 [Pa]."""
    phi, pressure = _curve(phi, pressure, "fit_power_law")
    _positive(pressure, "fit_power_law")
    return PowerLawFit(linear_fit(np.log(phi), np.log(pressure)))


@dataclasses.dataclass(frozen=True)
class CompressionLawFit:
    """P = C (1/φ − 1/φ_max)^(−3) (the form of Kataoka et al. 2013, C = E_roll / r₀³ there).

    c [Pa], phi_max and their standard errors; ``covariance`` of (log C, 1/φ_max), the
    fitted parameters; ``n`` points.
    """

    c: float
    c_error: float
    phi_max: float
    phi_max_error: float
    covariance: np.ndarray
    n: int

    def __call__(self, phi):
        return self.c * (1.0 / np.asarray(phi, dtype=np.float64) - 1.0 / self.phi_max) ** -3.0


def _log_law(phi, log_c, u):
    return log_c - 3.0 * np.log(1.0 / phi - u)


def fit_compression_law(phi, pressure) -> CompressionLawFit:
    """Fit P = C (1/φ − 1/φ_max)^(−3) to at least 3 points (0 < φ ≤ 1, P > 0 [Pa]).

    Least squares in log P (relative errors, like :func:`fit_power_law`) over log C and
    u = 1/φ_max ∈ [0, 1/max φ): a scan of u (log C is then a mean) gives the start, and
    scipy.optimize.curve_fit the optimum and the covariance, scaled by the residual
    variance.  φ_max may exceed 1 (the data then do not show the divergence); raises
    ValueError when the optimum sits at a bound (φ_max → ∞ or φ_max = max φ) or the errors
    are undetermined.
    """
    phi, pressure = _curve(phi, pressure, "fit_compression_law")
    _positive(pressure, "fit_compression_law")
    if np.unique(phi).size < 3:
        raise ValueError("fit_compression_law: needs at least 3 distinct filling factors")
    y, u_top = np.log(pressure), 1.0 / float(phi.max())
    scan = u_top * (1.0 - np.geomspace(1.0, 1e-6, 400))           # dense towards the divergence
    resid = [np.var(y + 3.0 * np.log(1.0 / phi - u)) for u in scan]
    u0 = float(scan[int(np.argmin(resid))])
    log_c0 = float(np.mean(y + 3.0 * np.log(1.0 / phi - u0)))
    upper = u_top * (1.0 - 1e-12)
    try:
        (log_c, u), cov = curve_fit(_log_law, phi, y, p0=(log_c0, min(u0, upper * (1 - 1e-9))),
                                    bounds=([-np.inf, 0.0], [np.inf, upper]))
    except (RuntimeError, ValueError) as err:
        raise ValueError(f"fit_compression_law: the fit did not converge ({err})") from err
    if not np.all(np.isfinite(cov)):
        raise ValueError("fit_compression_law: the parameters are undetermined (infinite covariance)")
    if u <= 1e-9 * u_top or u >= upper * (1.0 - 1e-9):
        raise ValueError("fit_compression_law: the optimum lies at a bound of 1/φ_max "
                         f"(φ_max = {1.0 / u if u > 0 else math.inf:.6g}); the data do not determine φ_max")
    c = math.exp(log_c)
    return CompressionLawFit(c, c * math.sqrt(cov[0, 0]), 1.0 / u, math.sqrt(cov[1, 1]) / u**2,
                             cov, phi.size)


# --------------------------------------------------------------------------- quasi-static check
@dataclasses.dataclass(frozen=True)
class CurveComparison:
    """Result of :func:`compare_curves`: the largest |P_a − P_b| / |P_b| over the common φ
    range [phi_lo, phi_hi], where it occurs (phi_at_max) and over how many φ points."""

    max_relative_difference: float
    phi_at_max: float
    phi_lo: float
    phi_hi: float
    n_points: int


def _sorted_curve(phi, pressure) -> tuple[np.ndarray, np.ndarray]:
    """The curve sorted by φ, repeated φ values merged into the mean P."""
    phi, pressure = _curve(phi, pressure, "compare_curves", minimum=2)
    unique, inverse = np.unique(phi, return_inverse=True)
    mean = np.bincount(inverse, weights=pressure) / np.bincount(inverse)
    if unique.size < 2:
        raise ValueError("compare_curves: a curve needs at least 2 distinct filling factors")
    return unique, mean


def compare_curves(phi_a, pressure_a, phi_b, pressure_b, phi_range=None) -> CurveComparison:
    """Largest relative difference of two P(φ) curves on their common φ range.

    Curve b is the reference (e.g. the run at half the compression rate): both are
    interpolated linearly in φ onto every φ sample of either curve inside the common range
    (intersected with ``phi_range`` = (lo, hi) if given) and its two ends, and the largest |P_a − P_b| / |P_b|
    is returned.  Raises ValueError when the ranges do not overlap or P_b = 0 there.
    """
    (pa_phi, pa), (pb_phi, pb) = _sorted_curve(phi_a, pressure_a), _sorted_curve(phi_b, pressure_b)
    lo, hi = max(pa_phi[0], pb_phi[0]), min(pa_phi[-1], pb_phi[-1])
    if phi_range is not None:
        lo, hi = max(lo, float(phi_range[0])), min(hi, float(phi_range[1]))
    if not lo < hi:
        raise ValueError(f"compare_curves: the curves have no common φ range (from {lo:.6g} to {hi:.6g})")
    grid = np.union1d(np.union1d(pa_phi, pb_phi), [lo, hi])
    grid = grid[(grid >= lo) & (grid <= hi)]
    a, b = np.interp(grid, pa_phi, pa), np.interp(grid, pb_phi, pb)
    if np.any(b == 0):
        raise ValueError("compare_curves: the reference pressure is 0 inside the common range "
                         "(narrow phi_range to the loaded part)")
    rel = np.abs(a - b) / np.abs(b)
    k = int(np.argmax(rel))
    return CurveComparison(float(rel[k]), float(grid[k]), float(lo), float(hi), int(grid.size))


# --------------------------------------------------------------------------- the grains' stress by a wall
def wall_branches(i, j, branches, radii, immobile) -> np.ndarray:
    """Branch vectors [m] for the stress of the mobile grains alone (Love–Weber): a pair of
    mobile grains keeps its whole r_ij; a contact of a mobile grain m with an immobile one
    (a wall grain) keeps the part from m's centre to the contact point, R_m / (R_i + R_j)
    of r_ij (the wall's force then acts at the boundary of the grains' volume); a pair of
    immobile grains (which do not interact) gets 0.

    i, j (P,) : the pairs' grain indices;  branches (P, 3) : r_ij = x_j − x_i [m];  radii (N,)
    [m] and immobile (N,) bool of every grain.  Pass the result to :func:`stress_tensor`
    with the forces of the same pairs."""
    i, j = np.asarray(i), np.asarray(j)
    radii, immobile = np.asarray(radii, dtype=np.float64), np.asarray(immobile, dtype=bool)
    wall_i, wall_j = immobile[i], immobile[j]
    part = np.where(wall_i, radii[j], radii[i]) / (radii[i] + radii[j])
    weight = np.where(wall_i & wall_j, 0.0, np.where(wall_i | wall_j, part, 1.0))
    return np.asarray(branches, dtype=np.float64) * weight[:, None]


def bin_means(phi, columns: dict, bins: int) -> dict:
    """A noisy curve against φ averaged in ``bins`` bins evenly spaced in ln φ from its
    lowest to its highest φ: per non-empty bin the mean φ (``filling``), the mean of every
    array in ``columns`` (name → (N,) values at the same rows as ``phi``) and the number of
    rows (``rows``).  Non-finite φ are left out."""
    phi = np.asarray(phi, dtype=np.float64)
    if isinstance(bins, bool) or not isinstance(bins, (int, np.integer)) or bins < 1:
        raise ValueError(f"bins must be an int >= 1, got {bins!r}")
    ok = np.isfinite(phi) & (phi > 0)
    if not ok.any():
        return {"filling": np.array([]), **{k: np.array([]) for k in columns}, "rows": np.array([], np.int64)}
    edges = np.geomspace(phi[ok].min(), phi[ok].max(), bins + 1) if np.ptp(phi[ok]) > 0 else phi[ok][:1].repeat(2)
    index = np.clip(np.searchsorted(edges, phi[ok], side="right") - 1, 0, max(edges.size - 2, 0))
    rows = np.bincount(index, minlength=edges.size - 1)
    full = rows > 0

    def mean(values):
        return (np.bincount(index, weights=np.asarray(values, dtype=np.float64)[ok], minlength=rows.size)[full]
                / rows[full])

    return {"filling": mean(phi), **{k: mean(v) for k, v in columns.items()}, "rows": rows[full]}
