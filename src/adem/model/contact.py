"""The contact law of model.md §2, written once as small plain functions on scalars.

Each function is ordinary Python on floats so that it can be read, tested on its own and
compiled unchanged by Numba for the CPU kernels (``adem.engine.cpu``) or, later, as CUDA
device functions.  SI units throughout.

Parameter vector ``p`` (float64 array) used by :func:`pair_interaction`:

    p[0] M      reduced modulus Y/(2(1−ν²))          [Pa]
    p[1] G      shear modulus Y/(2(1+ν))             [Pa]
    p[2] A      viscoelastic dissipation time        [s]
    p[3] γ_eff  effective surface energy 2γ          [J/m²]
    p[4] ξ      rolling yield distance               [m]
    p[5] η_t    sliding damping                      [kg/s]
    p[6] η_r    rolling damping                      [kg m²/s]
    p[7] η_w    twisting damping                     [kg m²/s]
    p[8] lever  0: torque lever arm R_i (model.md);  1: distance to the contact point R_i − δ/2
"""
from __future__ import annotations

import math

N_PARAMS = 9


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
    """−û · min(η |u|, cap) and its dissipated power min(η|u|, cap)·|u|.

    The viscously regularised constant friction shared by sliding (u = v_t, force) and
    rolling (u = ω_r, torque).  The viscous branch needs no square root.
    """
    u2 = ux * ux + uy * uy + uz * uz
    if eta * eta * u2 <= cap * cap:
        return -eta * ux, -eta * uy, -eta * uz, eta * u2
    speed = math.sqrt(u2)
    s = -cap / speed
    return s * ux, s * uy, s * uz, cap * speed


def sliding_limit(a, shear_modulus):
    """f_slide = 1/2 G π a² [N]."""
    return 0.5 * shear_modulus * math.pi * a * a


def rolling_limit(f_adh, rolling_length):
    """D_r = 2 f_adh ξ [N m]."""
    return 2.0 * f_adh * rolling_length


def twisting_limit(a, shear_modulus):
    """D_t = 1/3 G a³ / π [N m]."""
    return shear_modulus * a * a * a / (3.0 * math.pi)


def twisting_torque(omega_w, eta, cap):
    """Scalar twisting torque on i along n, −sgn(ω_w) min(η|ω_w|, cap), and its power."""
    mag = min(eta * abs(omega_w), cap)
    if omega_w > 0.0:
        return -mag, mag * omega_w
    if omega_w < 0.0:
        return mag, -mag * omega_w
    return 0.0, 0.0


def pair_interaction(dx, dy, dz, ri, rj,
                     vix, viy, viz, vjx, vjy, vjz,
                     wix, wiy, wiz, wjx, wjy, wjz, p):
    """Everything one contact does, for centres separated by (dx, dy, dz) = x_j − x_i.

    Returns a tuple of 16 floats:
    force on i (3) [N], torque on i (3) [N m], torque on j (3) [N m] (the force on j is
    minus the force on i), elastic energy, adhesive energy [J], dissipated power of the
    normal damping, sliding, rolling and twisting channels [W], and the overlap δ [m].
    All zero when δ ≤ 0.
    """
    d = math.sqrt(dx * dx + dy * dy + dz * dz)
    delta = ri + rj - d
    if delta <= 0.0:
        return (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    inv_d = 1.0 / d
    nx = dx * inv_d
    ny = dy * inv_d
    nz = dz * inv_d
    r_red = reduced_radius(ri, rj)
    a = math.sqrt(r_red * delta)
    modulus = p[0]
    shear = p[1]

    # normal: −F_n n on i
    v_n = (vix - vjx) * nx + (viy - vjy) * ny + (viz - vjz) * nz
    f_el, f_damp = normal_force(delta, v_n, a, modulus, p[2])
    f_adh = pull_off_force(r_red, p[3])
    fn = f_el + f_damp - f_adh
    fx = -fn * nx
    fy = -fn * ny
    fz = -fn * nz

    # sliding at the contact point
    li = ri - 0.5 * delta * p[8]
    lj = rj - 0.5 * delta * p[8]
    sx = li * wix + lj * wjx
    sy = li * wiy + lj * wjy
    sz = li * wiz + lj * wjz
    vrx = vix - vjx + sy * nz - sz * ny
    vry = viy - vjy + sz * nx - sx * nz
    vrz = viz - vjz + sx * ny - sy * nx
    vrn = vrx * nx + vry * ny + vrz * nz
    ftx, fty, ftz, p_slide = regularised_friction(
        vrx - vrn * nx, vry - vrn * ny, vrz - vrn * nz, p[5], sliding_limit(a, shear))
    fx += ftx
    fy += fty
    fz += ftz
    cx = ny * ftz - nz * fty  # n × F_t
    cy = nz * ftx - nx * ftz
    cz = nx * fty - ny * ftx

    # rolling and twisting from the relative rotation
    wx = wix - wjx
    wy = wiy - wjy
    wz = wiz - wjz
    ww = wx * nx + wy * ny + wz * nz
    trx, try_, trz, p_roll = regularised_friction(
        wx - ww * nx, wy - ww * ny, wz - ww * nz, p[6], rolling_limit(f_adh, p[4]))
    tw, p_twist = twisting_torque(ww, p[7], twisting_limit(a, shear))

    tix = li * cx + trx + tw * nx
    tiy = li * cy + try_ + tw * ny
    tiz = li * cz + trz + tw * nz
    tjx = lj * cx - trx - tw * nx
    tjy = lj * cy - try_ - tw * ny
    tjz = lj * cz - trz - tw * nz
    return (fx, fy, fz, tix, tiy, tiz, tjx, tjy, tjz,
            elastic_energy(delta, a, modulus), -f_adh * delta,
            f_damp * v_n, p_slide, p_roll, p_twist, delta)
