"""Sliding, rolling and twisting springs that yield at critical displacements
(Dominik & Tielens 1997; Wada et al. 2007; scale factors of Seizinger, Speith & Kley 2012).

Plain functions on floats, SI units, one return statement each and no loops (the rules of
:mod:`adem.model.contact`).  docs/model.md, section "The JKR + Wada law", has the
equations with their sources.

Each spring keeps a displacement per contact and is advanced by the increment of the
relative motion in the step (the engine computes it from :func:`adem.model.contact.
relative_motion` as u Δt):

    sliding  ζ [m]    dζ = v_t Δt: the tangential velocity of i's contact point against j's
    rolling  ξ [m]    dξ = R* (ω_r × n) Δt, ω_r = (ω_i − ω_j) in the tangent plane:
                      the displacement of i's contact pointer against j's
                      (ξ = R*(n_i + n_j) of Wada et al. 2007 with n_i, n_j the pointers)
    twisting φ [rad]  dφ = ω_w Δt, ω_w = (ω_i − ω_j)·n

with n the unit normal from i to j.  The potential of each spring is ½ k |ζ|² (and the
like); past the critical length the displacement is cut back to it (the anchor slides
with the contact) and the work of the yielded spring's force over the slip is dissipated
in that channel.
The spring "force" f = −k ζ acts on grain i: the sliding force on i is f (−f on j), the
rolling torque on i is R* n × f (−that on j, :func:`rolling_torque`), the twisting torque
on i is τ n (−τ n on j).
"""
from __future__ import annotations

import math

CRITICAL_TWIST_ANGLE = 1.0 / (16.0 * math.pi)
"""φ_crit = 1/(16π) [rad] (Dominik & Tielens 1997; Wada et al. 2007)."""


def reduced_shear_modulus(youngs_modulus, poisson_ratio):
    """G* = G / (2(2−ν)) with G = Y/(2(1+ν)) [Pa], two grains of one material.

    Mindlin's tangential modulus 1/G* = (2−ν_i)/G_i + (2−ν_j)/G_j, as in Wada et al. (2007)
    and the code of Seizinger et al. (2012).
    """
    return youngs_modulus / (4.0 * (1.0 + poisson_ratio) * (2.0 - poisson_ratio))


def sliding_stiffness(shear_red, a0, scale):
    """k_s = scale · 8 G* a0 [N/m] (Wada et al. 2007; scale: Seizinger et al. 2012)."""
    return scale * 8.0 * shear_red * a0


def rolling_stiffness(f_c, r_red, scale):
    """k_r = scale · 4 F_c / R* [N/m] (Dominik & Tielens 1997; Wada et al. 2007)."""
    return scale * 4.0 * f_c / r_red


def twisting_stiffness(shear_red, a0, scale):
    """k_t = scale · (16/3) G* a0³ [N m/rad] (Wada et al. 2007)."""
    return scale * 16.0 / 3.0 * shear_red * a0 * a0 * a0


def critical_sliding_displacement(a0, poisson_ratio, scale):
    """ξ_s = scale · (2−ν)/(16π) a0 [m] (Dominik & Tielens 1997; Wada et al. 2007)."""
    return scale * (2.0 - poisson_ratio) / (16.0 * math.pi) * a0


def rolling_energy(k_r, r_red, xi_crit):
    """E_roll = k_r ξ_crit π R*/2 [J]: the work of rolling a grain by a quarter turn.

    Rolling pure by a relative rotation of π/2 moves the pointers apart by π R*/2 against
    the yielded spring force k_r ξ_crit; with k_r = 4 F_c/R* this is the 6π² γ R* ξ_crit
    of Dominik & Tielens (1997) and Wada et al. (2007) (ξ_crit ≪ R*: the first ξ_crit
    of the path loads the spring instead).
    """
    return 0.5 * math.pi * k_r * r_red * xi_crit


def yield_spring(x, y, z, dx, dy, dz, stiffness, critical):
    """One update of a 3-component spring with plastic yield (sliding or rolling).

    The trial displacement ζ' = ζ + dζ is cut back to its critical length if longer:
    ζ_new = ζ' min(1, ξ_c/|ζ'|).  Returns (ζ_new (3) [m], f = −k ζ_new (3) [N], the stored
    energy ½ k |ζ_new|² [J], the work k ξ_c (|ζ'| − ξ_c) [J] of the yielded spring's force
    over the slip |ζ'| − ξ_c, dissipated; 0 below ξ_c, where the spring is elastic).

    That work, not the energy ½ k (|ζ'|² − ξ_c²) the cut removes, is what the force the
    integrator applies (that of the cut spring) dissipates: the cut energy exceeds it by
    ½ k (|ζ'| − ξ_c)², a share v Δt / (2 ξ_c) in steady sliding at v, which the energy
    budget would show.  |ζ'| − ξ_c loses digits as the slip → 0, an error of rounding
    times k ξ_c², that of the stored energy.  One square root and one division (the SIMD
    loops pay for each).
    """
    tx = x + dx
    ty = y + dy
    tz = z + dz
    t2 = tx * tx + ty * ty + tz * tz
    length = math.sqrt(t2)
    yielding = length > critical
    s = critical / length if yielding else 1.0
    nx = s * tx
    ny = s * ty
    nz = s * tz
    return (nx, ny, nz, -stiffness * nx, -stiffness * ny, -stiffness * nz,
            0.5 * stiffness * t2 * (s * s),
            stiffness * critical * (length - critical) if yielding else 0.0)


def yield_twist(phi, dphi, stiffness, critical):
    """One update of the twisting spring with plastic yield.

    Returns (φ_new [rad], τ = −k_t φ_new [N m] on i along n, stored ½ k_t φ_new² [J], the
    work k_t φ_c (|φ'| − φ_c) [J] of the yielded torque over the slip, dissipated) with
    φ' = φ + dφ and φ_new = φ' cut to ±φ_crit (as :func:`yield_spring`).
    """
    trial = phi + dphi
    new = min(max(trial, -critical), critical)
    slip = abs(trial) - critical
    return new, -stiffness * new, 0.5 * stiffness * new * new, stiffness * critical * slip if slip > 0.0 else 0.0


def rolling_torque(nx, ny, nz, fx, fy, fz, r_red):
    """Rolling torque R* n × f [N m] on grain i (−that on j), f = −k_r ξ from
    :func:`yield_spring`; it is −∂U/∂φ_i of U = ½ k_r |ξ|² with dξ = R* dφ_i × n."""
    return r_red * (ny * fz - nz * fy), r_red * (nz * fx - nx * fz), r_red * (nx * fy - ny * fx)


def to_tangent_plane(x, y, z, nx, ny, nz):
    """A stored tangential displacement turned into the plane normal to the current unit
    normal n, its length kept: ζ − (ζ·n) n rescaled to |ζ| [m] (zero, and a ζ along n,
    give zero).

    The contact normal turns as the grains move; this keeps ζ tangential (to first order
    in the turn it is the rotation of ζ with the normal), as LAMMPS' granular history
    does.  It does not follow a spin of the pair about n: :func:`turn_about_normal`.
    """
    dot = x * nx + y * ny + z * nz
    px = x - dot * nx
    py = y - dot * ny
    pz = z - dot * nz
    p2 = px * px + py * py + pz * pz
    s = math.sqrt((x * x + y * y + z * z) / p2) if p2 > 0.0 else 0.0
    return s * px, s * py, s * pz


def turn_about_normal(x, y, z, nx, ny, nz, angle):
    """A tangential displacement (⟂ n) turned by ``angle`` [rad] about the unit normal n:
    cos α ζ + sin α (n × ζ) [m].  With α = ½ (ω_i + ω_j)·n Δt it follows the pair's common
    spin about the normal, which the increments dζ, dξ do not see.

    cos α and sin α are their Taylor series to α¹² and α¹³ (Horner), not ``sincos``, which
    a SIMD loop calls lane by lane: the truncation is below α¹⁴/14! (< 2·10⁻¹⁶ for
    |α| ≤ 0.45 rad, far above any resolved step's spin), so the rotation is exact to
    rounding there; at |α| = 1 rad it is 10⁻¹¹."""
    a2 = angle * angle
    c = 1.0 - a2 * (1.0 / 2.0) * (1.0 - a2 * (1.0 / 12.0) * (1.0 - a2 * (1.0 / 30.0) * (
        1.0 - a2 * (1.0 / 56.0) * (1.0 - a2 * (1.0 / 90.0) * (1.0 - a2 * (1.0 / 132.0))))))
    s = angle * (1.0 - a2 * (1.0 / 6.0) * (1.0 - a2 * (1.0 / 20.0) * (1.0 - a2 * (1.0 / 42.0) * (
        1.0 - a2 * (1.0 / 72.0) * (1.0 - a2 * (1.0 / 110.0) * (1.0 - a2 * (1.0 / 156.0)))))))
    return (c * x + s * (ny * z - nz * y), c * y + s * (nz * x - nx * z), c * z + s * (nx * y - ny * x))
