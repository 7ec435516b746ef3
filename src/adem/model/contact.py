"""The contact law of model.md §2, written once as small plain functions on scalars.

Each function is ordinary Python on floats so that it can be read, tested on its own and
compiled unchanged by Numba for the CPU kernels (``adem.engine.cpu``) or, later, as CUDA
device functions.  SI units throughout.

The engine runs :func:`pair_interaction` over blocks of pairs as SIMD code; that holds
only while every function here that it calls has one return statement and no loop
(``adem.engine.cpu`` has the other rules, and tests/test_engine_simd.py checks them).

Parameters ``p`` (a tuple or float64 array) used by :func:`pair_interaction`:

    p[0] M      reduced modulus Y/(2(1−ν²))          [Pa]
    p[1] G      shear modulus Y/(2(1+ν))             [Pa]
    p[2] A      viscoelastic dissipation time        [s]
    p[3] γ_eff  effective surface energy 2γ          [J/m²]
    p[4] ξ      rolling yield distance               [m]
    p[5] η_t    sliding damping                      [kg/s]
    p[6] η_r    rolling damping                      [kg m²/s]
    p[7] η_w    twisting damping                     [kg m²/s]
    p[8] lever  0: torque lever arm R_i (model.md);  1: distance to the contact point R_i − δ/2
    p[9] 1/c    0: explicit viscous friction (model.md);  > 0: ``limited``, damping scaled
                by damping_scale to keep the explicit update stable (bound c < 2)

Dissipated energy.  With velocity Verlet the force F_k evaluated at step k (from the
half-step velocities u_{k−1/2}) acts through two half kicks whose exact work is
F_k · v_k Δt, and v_k = (u_{k−1/2} + u_{k+1/2}) / 2.  So each pair keeps the dissipative
"forces" G_k of its last evaluation (its ``memory``, see :data:`N_MEMORY`) and every evaluation
adds ½ (G_k + G_{k−1}) · u_{k−1/2} Δt per channel: the work each viscous or frictional
term really did on the grains, even when the damping relaxes a motion in a few steps.
"""
from __future__ import annotations

import math

import numpy as np

N_PARAMS = 10
# per-pair memory, a tuple of: f_damp, −F_t (3), −τ_roll (3), −τ_twist, in-contact flag
# (the engine stores it as N_MEMORY rows, one per component, in blocks of pairs: cpu.memory_rows)
N_MEMORY = 9
# The memory only feeds the dissipated-energy bookkeeping, never the dynamics: float32
# (relative rounding 6e-8 of one step's dissipated work) halves its memory traffic.
MEMORY_DTYPE = "float32"
_ONE_THIRD_PI = 1.0 / (3.0 * math.pi)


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


def closing_power(dx, dy, dz, ri, rj, vix, viy, viz, vjx, vjy, vjz, wix, wiy, wiz, wjx, wjy, wjz, p, memory):
    """The second half ½ G_prev · u_now [W] of a pair's last dissipated work, per channel
    (normal, sliding, rolling, twisting), for a pair leaving the list at a rebuild;
    ``memory`` is the pair's memory tuple of its last evaluation."""
    if memory[8] == 0.0:
        return 0.0, 0.0, 0.0, 0.0
    (delta, nx, ny, nz, v_n, vtx, vty, vtz, wrx, wry, wrz, ww, li, lj) = relative_motion(
        dx, dy, dz, ri, rj, vix, viy, viz, vjx, vjy, vjz, wix, wiy, wiz, wjx, wjy, wjz, p[8])
    return (0.5 * memory[0] * v_n, 0.5 * (memory[1] * vtx + memory[2] * vty + memory[3] * vtz),
            0.5 * (memory[4] * wrx + memory[5] * wry + memory[6] * wrz), 0.5 * memory[7] * ww)


def pair_interaction(dx, dy, dz, ri, rj,
                     vix, viy, viz, vjx, vjy, vjz,
                     wix, wiy, wiz, wjx, wjy, wjz, p, memory, load_i, load_j):
    """Everything one contact does, for centres separated by (dx, dy, dz) = x_j − x_i.

    load_i, load_j : the grains' stability loads (:func:`stability_loads`), used by the
    ``limited`` friction update only (p[9] > 0).

    ``memory`` is the pair's memory tuple of its last evaluation (module docs).  Returns
    25 floats: force on i (3) [N], torque on i (3) [N m], torque on j (3) [N m] (the force
    on j is minus the force on i), elastic energy, adhesive energy [J], dissipated power of
    the normal damping, sliding, rolling and twisting channels [W], the overlap max(δ, 0)
    [m], and (the last N_MEMORY) the pair's new memory.  Forces and energies are zero
    for δ ≤ 0; a contact that has just opened still books the second half of its last work.

    This and the functions it calls have one return statement each and no loops, so that
    a compiled loop over pairs runs as SIMD code (``adem.engine.cpu.pair_forces``).  A pair
    out of contact now and at its last evaluation gets zeros (its memory is zero).
    """
    (delta, nx, ny, nz, v_n, vtx, vty, vtz, wrx, wry, wrz, ww, li, lj) = relative_motion(
        dx, dy, dz, ri, rj, vix, viy, viz, vjx, vjy, vjz, wix, wiy, wiz, wjx, wjy, wjz, p[8])
    fx = fy = fz = 0.0
    tix = tiy = tiz = tjx = tjy = tjz = 0.0
    e_el = e_ad = 0.0
    f_damp = ftx = fty = ftz = trx = try_ = trz = tw = 0.0
    touching = delta > 0.0
    if touching:
        modulus = p[0]
        shear = p[1]
        r_red = reduced_radius(ri, rj)
        a = math.sqrt(r_red * delta)
        f_el, f_damp = normal_force(delta, v_n, a, modulus, p[2])
        f_adh = pull_off_force(r_red, p[3])
        fn = f_el + f_damp - f_adh
        eta_t = p[5]
        eta_r = p[6]
        eta_w = p[7]
        if p[9] > 0.0:
            scale = damping_scale(load_i, load_j, p[9])
            eta_t *= scale
            eta_r *= scale
            eta_w *= scale
        ftx, fty, ftz = regularised_friction(vtx, vty, vtz, eta_t, sliding_limit(a, shear))
        fx = -fn * nx + ftx
        fy = -fn * ny + fty
        fz = -fn * nz + ftz
        cx = ny * ftz - nz * fty  # n × F_t
        cy = nz * ftx - nx * ftz
        cz = nx * fty - ny * ftx
        trx, try_, trz = regularised_friction(wrx, wry, wrz, eta_r, rolling_limit(f_adh, p[4]))
        tw = twisting_torque(ww, eta_w, twisting_limit(a, shear))
        rwx = trx + tw * nx  # rolling + twisting torque on i (−it on j)
        rwy = try_ + tw * ny
        rwz = trz + tw * nz
        tix = li * cx + rwx
        tiy = li * cy + rwy
        tiz = li * cz + rwz
        tjx = lj * cx - rwx
        tjy = lj * cy - rwy
        tjz = lj * cz - rwz
        e_el = elastic_energy(delta, a, modulus)
        e_ad = -f_adh * delta

    # dissipated power: ½ (G_now + G_prev) · u_now per channel, then remember G_now
    p_n = 0.5 * (f_damp + memory[0]) * v_n
    p_s = -0.5 * ((ftx - memory[1]) * vtx + (fty - memory[2]) * vty + (ftz - memory[3]) * vtz)
    p_r = -0.5 * ((trx - memory[4]) * wrx + (try_ - memory[5]) * wry + (trz - memory[6]) * wrz)
    p_w = -0.5 * (tw - memory[7]) * ww
    return (fx, fy, fz, tix, tiy, tiz, tjx, tjy, tjz, e_el, e_ad, p_n, p_s, p_r, p_w, max(delta, 0.0),
            f_damp, -ftx, -fty, -ftz, -trx, -try_, -trz, -tw, 1.0 if touching else 0.0)
