"""The seed's contact law (docs/model.md, sections "Contact geometry" to "Energies of a
contact"), written once as small plain functions on scalars.

Each function is ordinary Python on floats so that it can be read, tested on its own and
compiled unchanged by Numba for the CPU kernels (``adem.engine.cpu``) or, later, as CUDA
device functions.  SI units throughout.

The engine runs :func:`pair_interaction` over blocks of pairs as SIMD code; that holds
only while every function here that it calls has one return statement and no loop
(``adem.engine.cpu`` has the other rules, and tests/test_engine_simd.py checks them).

The law's parameters are a :class:`Params` (named fields, SI; :func:`parameters` makes
them from a Material), registered with adem.model.law under normal = "dmt", friction =
"viscous"; its outputs and memory follow adem.model.layout (OUT, MEMORY).

Dissipated energy.  With velocity Verlet the force F_k evaluated at step k (from the
half-step velocities u_{k−1/2}) acts through two half kicks whose exact work is
F_k · v_k Δt, and v_k = (u_{k−1/2} + u_{k+1/2}) / 2.  So each pair keeps the dissipative
"forces" G_k of its last evaluation (its ``memory``, layout.MEMORY) and every evaluation
adds ½ (G_k + G_{k−1}) · u_{k−1/2} Δt per channel: the work each viscous or frictional
term really did on the grains, even when the damping relaxes a motion in a few steps.
"""
from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

from .layout import MEMORY, Powers, Result, slots

_ONE_THIRD_PI = 1.0 / (3.0 * math.pi)
MODULES = (__file__, __file__.replace("contact.py", "layout.py"))  # what the kernels inline (adem.model.law)
# the functions the kernels compile, calling each other compiled (adem.model.law.compiled)
COMPILED = ("reduced_radius", "pull_off_force", "normal_force", "elastic_energy", "regularised_friction",
            "damping_scale", "sliding_limit", "rolling_limit", "twisting_limit", "twisting_torque", "relative_motion",
            "contact_torques", "trapezoid_powers", "closing_power", "dmt_normal", "viscous_friction",
            "history_of", "set_history", "set_memory", "pair_interaction")
# this law keeps no per-pair history (adem.model.law)
HISTORY = slots("NoHistory", ())
NoHistory = type(HISTORY)
N_HISTORY = 0
ANTISYMMETRIC = ()

DmtViscousParams = namedtuple("DmtViscousParams", (
    "modulus",         # M, reduced modulus Y/(2(1−ν²)) [Pa]
    "shear_modulus",   # G = Y/(2(1+ν)) [Pa]
    "damping_time",    # A, viscoelastic dissipation time [s]
    "gamma_eff",       # γ_eff = 2γ, effective surface energy [J/m²]
    "rolling_length",  # ξ, rolling yield distance [m]
    "eta_sliding",     # η_t, sliding damping [kg/s]
    "eta_rolling",     # η_r, rolling damping [kg m²/s]
    "eta_twisting",    # η_w, twisting damping [kg m²/s]
    "lever",           # 0: torque lever arm R_i (the reference model); 1: distance to the contact point R_i − δ/2
    "inv_bound",       # 0: explicit viscous friction (the reference model); 1/c > 0: ``limited``, damping
                       # scaled by damping_scale to keep the explicit update stable (bound c < 2)
))
Params = DmtViscousParams


def parameters(material, lever: float, inv_bound: float, contact=None, r_max: float | None = None,
               r_min: float | None = None) -> Params:
    """The law's Params for an adem.Material (module docs of adem.model.law; this law reads
    nothing of the adem.Contact ``contact`` nor the grain radii r_max, r_min: it holds for
    any)."""
    eta_t, eta_r, eta_w = material.damping()
    return Params(float(material.reduced_modulus), float(material.shear_modulus), float(material.damping_time),
                  float(material.gamma_eff), float(material.rolling_length), float(eta_t), float(eta_r),
                  float(eta_w), float(lever), float(inv_bound))


def damping_constants(p: Params) -> tuple[float, float, float]:
    """(η_t, η_r, η_w) of the viscous friction, for its stability loads."""
    return p.eta_sliding, p.eta_rolling, p.eta_twisting


def reach(p: Params) -> float:
    """The law acts on touching grains only (δ > 0): no reach beyond contact [m]."""
    return 0.0


DEFAULT_DT = 2.5e-11
"""The law's default time step [s]: 25 ps, chosen by convergence (docs/model.md, "Time step")."""


def rest_overlap(material, r_red: float) -> float:
    """δ_eq [m]: the overlap at which a bond of two grains of reduced radius R* [m] of
    ``material`` carries no force (Hertz balances the DMT adhesion); the builders bond at it."""
    from .material import equilibrium_overlap

    return equilibrium_overlap(material.reduced_modulus, r_red, material.gamma_eff)


def stiffest_mode(p: Params, r_red: float, mass: float) -> tuple[str, float]:
    """(name, ω [rad/s]) of the fastest oscillation of a bond between two grains of reduced
    radius R* [m] and mass ``mass`` [kg] each: the normal one at δ_eq, stiffness
    df_el/dδ = 2 M a, reduced mass m/2 (the viscous friction is no spring)."""
    from .material import equilibrium_overlap

    delta = equilibrium_overlap(p.modulus, r_red, p.gamma_eff)
    return "normal oscillation of a bond at δ_eq", math.sqrt(2.0 * p.modulus * math.sqrt(r_red * delta) / (0.5 * mass))


def history_of(p, rows, b, m):
    """No history: ()."""
    return ()


def set_history(p, rows, b, m, r):
    """No history to write."""
    return None


def set_memory(p, rows, b, m, r):
    """Write the MEMORY fields of a Result (all of them: this law uses every one) at block
    b, place m of one set of the CPU engine's memory rows (adem.engine.cpu.kernels.memory_rows)."""
    rows[b, MEMORY.damping, m] = r.damping
    rows[b, MEMORY.sliding_x, m] = r.sliding_x
    rows[b, MEMORY.sliding_y, m] = r.sliding_y
    rows[b, MEMORY.sliding_z, m] = r.sliding_z
    rows[b, MEMORY.rolling_x, m] = r.rolling_x
    rows[b, MEMORY.rolling_y, m] = r.rolling_y
    rows[b, MEMORY.rolling_z, m] = r.rolling_z
    rows[b, MEMORY.twisting, m] = r.twisting
    rows[b, MEMORY.in_contact, m] = r.in_contact


def reduced_radius(ri, rj):
    """R_red = R_i R_j / (R_i + R_j) [m]."""
    return ri * rj / (ri + rj)


def pull_off_force(r_red, gamma_eff):
    """Constant DMT adhesion f_adh = 4π R_red γ_eff [N]."""
    return 4.0 * math.pi * r_red * gamma_eff


def normal_force(delta, v_n, a, modulus, damping_time):
    """Hertz repulsion with viscoelastic damping, split as (elastic, damping) [N].

    f_rep = 4/3 M a (δ + A v_n) with a = sqrt(R_red δ) the contact radius and
    v_n = dδ/dt; the damping part dissipates power f_damp · v_n.
    """
    c = 4.0 / 3.0 * modulus * a
    return c * delta, c * damping_time * v_n


def elastic_energy(delta, a, modulus):
    """8/15 M sqrt(R_red) δ^{5/2} = 8/15 M a δ² [J]."""
    return 8.0 / 15.0 * modulus * a * delta * delta


def regularised_friction(ux, uy, uz, eta, cap):
    """−û · min(η |u|, cap): the viscously regularised constant friction shared by sliding
    (u = v_t, a force) and rolling (u = ω_r, a torque).  The viscous branch needs no
    square root."""
    u2 = ux * ux + uy * uy + uz * uz
    s = -eta if eta * eta * u2 <= cap * cap else -cap / math.sqrt(u2)
    return s * ux, s * uy, s * uz


def damping_scale(load_i, load_j, inv_bound):
    """Factor ≤ 1 on the three damping constants of a contact in the ``limited`` friction
    update: 1 / max(1, max(S_i, S_j) / c), with S the grains' stability loads (see
    :func:`stability_loads`) and inv_bound = 1/c."""
    s = max(load_i, load_j) * inv_bound
    return 1.0 / s if s > 1.0 else 1.0


def grain_damping_norm(inv_m, inv_i, radius, eta_t, eta_r, eta_w):
    """‖H^½ B_g M_g^−½‖ [1/√s] of one grain's side of a contact (NumPy arrays or floats).

    B_g maps the grain's velocity and spin to the contact's sliding velocity (3 rows,
    lever arm ≤ R), rolling (3) and twisting (1) rates; H holds η_t, η_r, η_w; M_g is
    diag(m, m, m, I, I, I).  In the tangent plane sliding and rolling couple through
    β = √(η_t η_r) R / I, so the squared norm is the larger of
    (α + δ)/2 + √(((α − δ)/2)² + β²), α = η_t (1/m + R²/I), δ = η_r / I, and η_w / I.
    """
    alpha = eta_t * (inv_m + radius * radius * inv_i)
    delta = eta_r * inv_i
    beta2 = eta_t * eta_r * radius * radius * inv_i * inv_i
    top = 0.5 * (alpha + delta) + ((0.5 * (alpha - delta)) ** 2 + beta2) ** 0.5
    return np.sqrt(np.maximum(top, eta_w * inv_i))


def stability_loads(norm, pair_i, pair_j):
    """Per-grain bound S_g [1] on the explicit viscous friction's rate Δt λ (NumPy), from
    the contacts (pair_i, pair_j) and each grain's norm = √Δt ‖C_g‖ (:func:`grain_damping_norm`).

    The viscous parts of all contacts act on the velocities through Δt M⁻¹ D, D = Σ_c
    B_cᵀ H B_c; the explicit update is stable while its largest eigenvalue Δt λ < 2.  By
    the block Gershgorin theorem on M^−½ D M^−½ (one 6×6 block per grain), Δt λ ≤ max_g
    S_g with S_g = Σ_{c∋g} norm_g (norm_g + norm_h).  Scaling each contact's damping by
    :func:`damping_scale` keeps every grain's sum, and so Δt λ, ≤ c.  The engine
    accumulates the same sums over the contacts of each force evaluation and uses them
    at the next one (``adem.engine.cpu``); this function gives the first ones.
    """
    w = norm[pair_i] + norm[pair_j]
    n = len(norm)
    return norm * (np.bincount(pair_i, weights=w, minlength=n) + np.bincount(pair_j, weights=w, minlength=n))


def sliding_limit(a, shear_modulus):
    """f_slide = 1/2 G π a² [N]."""
    return 0.5 * shear_modulus * math.pi * a * a


def rolling_limit(f_adh, rolling_length):
    """D_r = 2 f_adh ξ [N m]."""
    return 2.0 * f_adh * rolling_length


def twisting_limit(a, shear_modulus):
    """D_t = 1/3 G a³ / π [N m]."""
    return shear_modulus * a * a * a * _ONE_THIRD_PI


def twisting_torque(omega_w, eta, cap):
    """Scalar twisting torque on i along n: −sgn(ω_w) min(η|ω_w|, cap) [N m]."""
    mag = min(eta * abs(omega_w), cap)
    return -mag if omega_w > 0.0 else (mag if omega_w < 0.0 else 0.0)


def relative_motion(dx, dy, dz, ri, rj, vix, viy, viz, vjx, vjy, vjz, wix, wiy, wiz, wjx, wjy, wjz, lever):
    """Contact geometry and relative motion of a pair, x_j − x_i = (dx, dy, dz).

    Returns (δ, n (3), v_n, v_t (3), ω_r (3), ω_w, l_i, l_j): overlap [m], unit normal
    from i to j, normal rate dδ/dt [m/s], tangential velocity of the contact point of i
    against j [m/s], relative rolling rotation and twisting rate [rad/s], and the torque
    lever arms [m] (R_i, or R_i − δ/2 with lever = 1).
    """
    d = math.sqrt(dx * dx + dy * dy + dz * dz)
    delta = ri + rj - d
    inv_d = 1.0 / d
    nx = dx * inv_d
    ny = dy * inv_d
    nz = dz * inv_d
    v_n = (vix - vjx) * nx + (viy - vjy) * ny + (viz - vjz) * nz
    half_overlap = 0.5 * max(delta, 0.0) * lever
    li = ri - half_overlap
    lj = rj - half_overlap
    sx = li * wix + lj * wjx
    sy = li * wiy + lj * wjy
    sz = li * wiz + lj * wjz
    vrx = vix - vjx + sy * nz - sz * ny
    vry = viy - vjy + sz * nx - sx * nz
    vrz = viz - vjz + sx * ny - sy * nx
    vrn = vrx * nx + vry * ny + vrz * nz
    wx = wix - wjx
    wy = wiy - wjy
    wz = wiz - wjz
    ww = wx * nx + wy * ny + wz * nz
    return (delta, nx, ny, nz, v_n, vrx - vrn * nx, vry - vrn * ny, vrz - vrn * nz,
            wx - ww * nx, wy - ww * ny, wz - ww * nz, ww, li, lj)


def contact_torques(nx, ny, nz, ftx, fty, ftz, trx, try_, trz, tw, li, lj):
    """Torques on i and on j [N m] of the sliding force F_t on i (lever arms l_i, l_j), the
    rolling torque τ_r and the twisting torque τ_w n on i (minus them on j)."""
    cx = ny * ftz - nz * fty  # n × F_t
    cy = nz * ftx - nx * ftz
    cz = nx * fty - ny * ftx
    rwx = trx + tw * nx  # rolling + twisting torque on i (−it on j)
    rwy = try_ + tw * ny
    rwz = trz + tw * nz
    return (li * cx + rwx, li * cy + rwy, li * cz + rwz, lj * cx - rwx, lj * cy - rwy, lj * cz - rwz)


def trapezoid_powers(f_damp, ftx, fty, ftz, trx, try_, trz, tw, v_n, vtx, vty, vtz, wrx, wry, wrz, ww, memory):
    """Dissipated power ½ (G_now + G_prev) · u_now per channel (normal, sliding, rolling,
    twisting) [W], with G_prev from the pair's ``memory`` (layout.MEMORY) and G_now the
    normal damping force f_damp and the friction force and torques on i."""
    p_n = 0.5 * (f_damp + memory[MEMORY.damping]) * v_n
    p_s = -0.5 * ((ftx - memory[MEMORY.sliding_x]) * vtx + (fty - memory[MEMORY.sliding_y]) * vty
                  + (ftz - memory[MEMORY.sliding_z]) * vtz)
    p_r = -0.5 * ((trx - memory[MEMORY.rolling_x]) * wrx + (try_ - memory[MEMORY.rolling_y]) * wry
                  + (trz - memory[MEMORY.rolling_z]) * wrz)
    p_w = -0.5 * (tw - memory[MEMORY.twisting]) * ww
    return p_n, p_s, p_r, p_w


def closing_power(dx, dy, dz, ri, rj, vix, viy, viz, vjx, vjy, vjz, wix, wiy, wiz, wjx, wjy, wjz, p, memory):
    """The second half ½ G_prev · u_now [W] of a pair's last dissipated work, per channel
    (normal, sliding, rolling, twisting), for a pair leaving the list at a rebuild;
    ``memory`` is the pair's memory (layout.MEMORY) of its last evaluation."""
    if memory[MEMORY.in_contact] == 0.0:
        return Powers(0.0, 0.0, 0.0, 0.0)
    (delta, nx, ny, nz, v_n, vtx, vty, vtz, wrx, wry, wrz, ww, li, lj) = relative_motion(
        dx, dy, dz, ri, rj, vix, viy, viz, vjx, vjy, vjz, wix, wiy, wiz, wjx, wjy, wjz, p.lever)
    return Powers(
        normal=0.5 * memory[MEMORY.damping] * v_n,
        sliding=0.5 * (memory[MEMORY.sliding_x] * vtx + memory[MEMORY.sliding_y] * vty + memory[MEMORY.sliding_z] * vtz),
        rolling=0.5 * (memory[MEMORY.rolling_x] * wrx + memory[MEMORY.rolling_y] * wry + memory[MEMORY.rolling_z] * wrz),
        twisting=0.5 * memory[MEMORY.twisting] * ww)


def dmt_normal(delta, v_n, r_red, p):
    """The normal part of a contact with δ > 0: Hertz with viscoelastic damping and constant
    DMT adhesion.  Returns (f_n, f_damp, a, f_adh, elastic, adhesive energy): the repulsive-
    positive normal force on the pair and its damping part [N], the contact radius a [m],
    the adhesion force [N] and the energies [J]."""
    a = math.sqrt(r_red * delta)
    f_el, f_damp = normal_force(delta, v_n, a, p.modulus, p.damping_time)
    f_adh = pull_off_force(r_red, p.gamma_eff)
    return (f_el + f_damp - f_adh, f_damp, a, f_adh, elastic_energy(delta, a, p.modulus), -f_adh * delta)


def viscous_friction(vtx, vty, vtz, wrx, wry, wrz, ww, a, f_adh, p, load_i, load_j):
    """The sliding force F_t (3) [N], rolling torque τ_r (3) and twisting torque τ_w [N m]
    on i: viscous, capped at f_slide, D_r and D_t, the damping constants scaled for the
    ``limited`` update (p.inv_bound > 0)."""
    eta_t = p.eta_sliding
    eta_r = p.eta_rolling
    eta_w = p.eta_twisting
    if p.inv_bound > 0.0:
        scale = damping_scale(load_i, load_j, p.inv_bound)
        eta_t *= scale
        eta_r *= scale
        eta_w *= scale
    ftx, fty, ftz = regularised_friction(vtx, vty, vtz, eta_t, sliding_limit(a, p.shear_modulus))
    trx, try_, trz = regularised_friction(wrx, wry, wrz, eta_r, rolling_limit(f_adh, p.rolling_length))
    tw = twisting_torque(ww, eta_w, twisting_limit(a, p.shear_modulus))
    return ftx, fty, ftz, trx, try_, trz, tw


def pair_interaction(dx, dy, dz, ri, rj,
                     vix, viy, viz, vjx, vjy, vjz,
                     wix, wiy, wiz, wjx, wjy, wjz, p, memory, history, load_i, load_j, dt):
    """Everything one contact does, for centres separated by (dx, dy, dz) = x_j − x_i.

    load_i, load_j : the grains' stability loads (:func:`stability_loads`), used by the
    ``limited`` friction update only (p.inv_bound > 0).

    ``history`` (none for this law: ()) and dt (the time since the last evaluation [s])
    are the arguments every law takes (adem.model.law); this one uses neither.

    ``memory`` is the pair's memory (layout.MEMORY) of its last evaluation.  Returns a
    layout.Result: the force on i, the torques, energies, dissipated powers and overlap of
    the pair (layout.OUT), and its new memory (layout.MEMORY).  Forces and energies are zero for δ ≤ 0;
    a contact that has just opened still books the second half of its last work.

    This and the functions it calls have one return statement each and no loops, so that
    a compiled loop over pairs runs as SIMD code (``adem.engine.cpu.pair_forces``).  A pair
    out of contact now and at its last evaluation gets zeros (its memory is zero).
    """
    (delta, nx, ny, nz, v_n, vtx, vty, vtz, wrx, wry, wrz, ww, li, lj) = relative_motion(
        dx, dy, dz, ri, rj, vix, viy, viz, vjx, vjy, vjz, wix, wiy, wiz, wjx, wjy, wjz, p.lever)
    fx = fy = fz = 0.0
    tix = tiy = tiz = tjx = tjy = tjz = 0.0
    e_el = e_ad = 0.0
    f_damp = ftx = fty = ftz = trx = try_ = trz = tw = 0.0
    touching = delta > 0.0
    if touching:
        fn, f_damp, a, f_adh, e_el, e_ad = dmt_normal(delta, v_n, reduced_radius(ri, rj), p)
        ftx, fty, ftz, trx, try_, trz, tw = viscous_friction(vtx, vty, vtz, wrx, wry, wrz, ww, a, f_adh, p,
                                                             load_i, load_j)
        fx = -fn * nx + ftx
        fy = -fn * ny + fty
        fz = -fn * nz + ftz
        tix, tiy, tiz, tjx, tjy, tjz = contact_torques(nx, ny, nz, ftx, fty, ftz, trx, try_, trz, tw, li, lj)
    p_n, p_s, p_r, p_w = trapezoid_powers(f_damp, ftx, fty, ftz, trx, try_, trz, tw, v_n, vtx, vty, vtz,
                                          wrx, wry, wrz, ww, memory)
    flag = 1.0 if touching else 0.0  # (a conditional among many keywords would not compile)
    overlap = max(delta, 0.0)
    return Result(force_x=fx, force_y=fy, force_z=fz, torque_i_x=tix, torque_i_y=tiy, torque_i_z=tiz,
                  torque_j_x=tjx, torque_j_y=tjy, torque_j_z=tjz, elastic=e_el, adhesive=e_ad, power_normal=p_n,
                  power_sliding=p_s, power_rolling=p_r, power_twisting=p_w, overlap=overlap,
                  damping=f_damp, sliding_x=-ftx, sliding_y=-fty, sliding_z=-ftz, rolling_x=-trx, rolling_y=-try_,
                  rolling_z=-trz, twisting=-tw, in_contact=flag)
