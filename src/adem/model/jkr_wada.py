"""The JKR + Wada contact law (normal = "jkr", friction = "wada"), composed of the scalar
functions of adem.model.jkr and adem.model.wada (docs/model.md, section "The JKR + Wada law", has the equations and
their sources) and of the seed's geometry (adem.model.contact.relative_motion).

Per-pair history (float64, layout HISTORY below, kept by the engine through neighbour
rebuilds, reordering and checkpoints): the JKR contact state (1: in contact) and the
sliding ζ (3) [m], rolling ξ (3) [m] and twisting φ [rad] spring displacements, in the
lab frame.  At each evaluation the stored ζ and ξ are turned into the present tangent
plane and about the normal with the pair's mean spin, then advanced by the relative
motion times dt and cut back to their critical lengths (the yield): the work of the cut
spring's force over the slip is dissipated in that channel (wada.yield_spring).

Energies: ``elastic`` holds the JKR energy of the normal contact (elastic and surface
energy together, jkr.jkr_energy) plus the energy stored in the three springs;
``adhesive`` is 0.  The energy jumps of the JKR hysteresis (a contact that forms at
δ ≥ 0 jumps to U(δ) < 0, one that breaks at δ < −δ_c leaves U(−δ_c) > 0 behind) are
dissipated in the normal channel, so that over a sticking/breaking cycle it holds the
work W = U(−δ_c) − U(0) of jkr.jkr_separation_work; a breaking contact's springs let go
of their stored energy, dissipated in their own channels.  (The jumps are booked at the
evaluation that sees them, from U there: an O(F_c v Δt) mismatch per event.)  A force evaluation that is not a
time step (dt = 0) moves no spring and dissipates nothing.
"""
from __future__ import annotations

import math
from collections import namedtuple

from .contact import contact_torques, reduced_radius, relative_motion
from .jkr import (_CBRT6, _halley_cube_root, _halley_resolvent, jkr_contact_root_of_s, jkr_critical_force,
                  jkr_critical_overlap, jkr_damping_force, jkr_energy_of_root, jkr_equilibrium_radius,
                  jkr_equilibrium_stiffness, jkr_in_contact, jkr_normal_force_of_root, jkr_size_ratios,
                  viscoelastic_coefficient)
from .layout import MEMORY, OUT, Powers, slots
from .wada import (CRITICAL_TWIST_ANGLE, critical_sliding_displacement, reduced_shear_modulus, rolling_stiffness,
                   rolling_torque, sliding_stiffness, to_tangent_plane, turn_about_normal, twisting_stiffness,
                   yield_spring, yield_twist)

MODULES = tuple(__file__.replace("jkr_wada.py", name) for name in ("jkr_wada.py", "jkr.py", "wada.py",
                                                                   "contact.py", "layout.py"))

HISTORY = slots("History", ("jkr_contact", "slide_x", "slide_y", "slide_z", "roll_x", "roll_y", "roll_z", "twist"))
History = type(HISTORY)
N_HISTORY = len(HISTORY)
# the history fields that change sign when the pair is seen from its other grain: the
# sliding ζ (dζ = v_t Δt, v_t of i against j).  Not the rolling ξ = R*(n_i + n_j), symmetric
# in i and j (dξ = R* (ω_r × n) Δt: ω_r and n both change sign), nor the twist φ (ω_w = (ω_i
# − ω_j)·n).  With these, the law seen from j is the exact mirror of it seen from i
# (tests/test_cuda_jkr_wada.py), as the CUDA engine's two evaluations of a pair need.
ANTISYMMETRIC = (HISTORY.slide_x, HISTORY.slide_y, HISTORY.slide_z)
Result = namedtuple("JkrWadaResult", OUT._fields + MEMORY._fields + HISTORY._fields)
JkrWadaResult = Result

JkrWadaParams = namedtuple("JkrWadaParams", (
    "modulus",           # E*, reduced modulus Y/(2(1−ν²)) [Pa]
    "surface_energy",    # γ of one surface [J/m²]
    "poisson_ratio",     # ν (the critical sliding displacement)
    "shear_red",         # G*, reduced shear modulus [Pa]
    "rolling_length",    # ξ_crit, critical rolling displacement [m]
    "twist_crit",        # φ_crit [rad]
    "rolling_scale",     # f_r in k_r = f_r 4 F_c / R*
    "sliding_scale",     # f_s in k_s = f_s 8 G* a0
    "twisting_scale",    # f_t in k_t = f_t (16/3) G* a0³
    "sliding_yield_scale",  # f_ξ in ξ_s = f_ξ (2 − ν)/(16π) a0
    "damping",           # c = 2 T_vis / ν² [s] of the normal damping c E* a dδ/dt (0: none)
    "lever",             # 0: torque lever arm R_i; 1: R_i − δ/2
    "r_max",             # the largest grain radius [m] (the reach of the law, for the neighbour list)
    "a0_max",            # a0 of two grains of radius r_max [m] (a pair's a0 is scaled from it)
))
Params = JkrWadaParams

COMPILED = ("relative_motion", "reduced_radius", "contact_torques", "_halley_cube_root", "_halley_resolvent",
            "jkr_size_ratios", "jkr_contact_root_of_s", "jkr_critical_force", "jkr_critical_overlap",
            "jkr_damping_force", "jkr_energy_of_root", "jkr_equilibrium_radius", "jkr_in_contact",
            "jkr_normal_force_of_root", "critical_sliding_displacement", "rolling_stiffness",
            "rolling_torque", "sliding_stiffness", "to_tangent_plane", "turn_about_normal", "twisting_stiffness",
            "yield_spring", "yield_twist", "history_of", "set_history", "set_memory", "closing_power", "pair_scales",
            "pair_interaction", "contact_force", "contact_force_rows")


# the smallest r_min/r_max the law holds for: a pair's a0 and δ_c are scaled from the largest
# pair's with jkr.jkr_size_ratios, exact to rounding for R*/R*_max ≥ 10⁻³
MIN_RADIUS_RATIO = 1e-3


def parameters(material, lever: float, inv_bound: float, contact=None, r_max: float | None = None,
               r_min: float | None = None) -> Params:
    """The law's Params for an adem.Material, the WadaParameters of the adem.Contact
    ``contact`` (default: Wada et al. 2007) and the largest grain radius r_max [m] (default
    the material's); ``inv_bound`` (the seed law's friction scheme) does not apply.  A
    ValueError if the smallest radius r_min [m] is below MIN_RADIUS_RATIO r_max."""
    from .material import WadaParameters

    w = WadaParameters() if contact is None or contact.wada is None else contact.wada
    r_top = float(material.radius if r_max is None else r_max)
    if r_min is not None and not r_min >= MIN_RADIUS_RATIO * r_top:
        raise ValueError(f"contact law jkr + wada: the grain radii span {r_min:.3g} … {r_top:.3g} m; the law scales "
                         f"a pair's a0 and δ_c from the largest pair's (adem.model.jkr.jkr_size_ratios), exact for "
                         f"radii within a factor {1 / MIN_RADIUS_RATIO:.0f} of each other only")
    return Params(float(material.reduced_modulus), float(material.surface_energy), float(material.poisson_ratio),
                  float(reduced_shear_modulus(material.youngs_modulus, material.poisson_ratio)),
                  float(material.rolling_length), float(CRITICAL_TWIST_ANGLE), float(w.rolling_stiffness_scale),
                  float(w.sliding_stiffness_scale), float(w.twisting_stiffness_scale), float(w.sliding_yield_scale),
                  float(viscoelastic_coefficient(w.viscoelastic_time, material.poisson_ratio)), float(lever),
                  r_top, float(jkr_equilibrium_radius(material.surface_energy, 0.5 * r_top, material.reduced_modulus)))


def damping_constants(p: Params) -> tuple[float, float, float]:
    """No viscous friction: no stability loads."""
    return 0.0, 0.0, 0.0


def reach(p: Params) -> float:
    """The largest separation −δ [m] at which a pair of grains of radius ≤ p.r_max can still
    be in contact: δ_c of the largest pair (δ_c grows as R*^(1/3))."""
    r_red = 0.5 * p.r_max
    return jkr_critical_overlap(jkr_equilibrium_radius(p.surface_energy, r_red, p.modulus), r_red)


DEFAULT_DT = 5e-11
"""The law's default time step [s], chosen by convergence (benchmarks/bench_jkr_time_step.py;
docs/model.md, "The JKR + Wada law", "Time step")."""


def rest_overlap(material, r_red: float) -> float:
    """δ_0 = a0²/(3R*) [m]: the overlap at which a JKR contact of two grains of reduced
    radius R* [m] of ``material`` carries no force (a = a0); the builders bond at it."""
    a0 = jkr_equilibrium_radius(material.surface_energy, r_red, material.reduced_modulus)
    return a0 * a0 / (3.0 * r_red)


def stiffest_mode(p: Params, r_red: float, mass: float) -> tuple[str, float]:
    """(name, ω [rad/s]) of the fastest of the small oscillations of a contact at rest (at
    δ_0, springs unloaded) between two equal grains of reduced radius R* = R/2 [m] and mass
    ``mass`` [kg] each (moment of inertia I = (2/5) m R²):

        normal     ω² = k_n/μ,  k_n = dF/dδ = (6/5) E* a0 (jkr.jkr_equilibrium_stiffness), μ = m/2
        sliding    ω² = k_s (2/m + 2R²/I) = 7 k_s/m   (the contact point moves with v and R ω)
        rolling    ω² = 2 k_r R*²/I                  (dξ = R* dφ × n, torque R* n × f on each)
        twisting   ω² = 2 k_t/I
    """
    radius = 2.0 * r_red
    inertia = 0.4 * mass * radius * radius
    a0 = jkr_equilibrium_radius(p.surface_energy, r_red, p.modulus)
    f_c = jkr_critical_force(p.surface_energy, r_red)
    modes = (("JKR normal oscillation at δ_0", jkr_equilibrium_stiffness(p.modulus, a0) / (0.5 * mass)),
             ("sliding spring", sliding_stiffness(p.shear_red, a0, p.sliding_scale) * (2.0 / mass + 2.0 * radius
                                                                                      * radius / inertia)),
             ("rolling spring", 2.0 * rolling_stiffness(f_c, r_red, p.rolling_scale) * r_red * r_red / inertia),
             ("twisting spring", 2.0 * twisting_stiffness(p.shear_red, a0, p.twisting_scale) / inertia))
    name, omega2 = max(modes, key=lambda mode: mode[1])
    return name, math.sqrt(omega2)


def history_of(p, rows, b, m):
    """A pair's history (History) at block b, place m of one set of history rows."""
    return History(rows[b, HISTORY.jkr_contact, m], rows[b, HISTORY.slide_x, m], rows[b, HISTORY.slide_y, m],
                   rows[b, HISTORY.slide_z, m], rows[b, HISTORY.roll_x, m], rows[b, HISTORY.roll_y, m],
                   rows[b, HISTORY.roll_z, m], rows[b, HISTORY.twist, m])


def set_history(p, rows, b, m, r):
    """Write the HISTORY fields of a Result at block b, place m of one set of history rows."""
    rows[b, HISTORY.jkr_contact, m] = r.jkr_contact
    rows[b, HISTORY.slide_x, m] = r.slide_x
    rows[b, HISTORY.slide_y, m] = r.slide_y
    rows[b, HISTORY.slide_z, m] = r.slide_z
    rows[b, HISTORY.roll_x, m] = r.roll_x
    rows[b, HISTORY.roll_y, m] = r.roll_y
    rows[b, HISTORY.roll_z, m] = r.roll_z
    rows[b, HISTORY.twist, m] = r.twist


def set_memory(p, rows, b, m, r):
    """Write the MEMORY fields this law uses, the normal damping force and the contact flag,
    at block b, place m of one set of the CPU engine's memory rows: its Result's friction
    fields are always zero, so their rows keep the zeros they were made with (a pass then
    writes 8 bytes of memory a pair instead of 36)."""
    rows[b, MEMORY.damping, m] = r.damping
    rows[b, MEMORY.in_contact, m] = r.in_contact


def pair_scales(p, r_red):
    """(a0 [m], δ_c [m], 1/(6^(1/3) δ_c) [1/m]) of a pair of reduced radius R* [m], scaled
    from those of the largest grains' pair (Params.a0_max, r_max) by c = (R*/R*_max)^(1/3)
    (jkr.jkr_size_ratios): a0 = a0_max c², δ_c = δ_c,max c.  The last turns δ into the s
    of jkr.jkr_contact_root_of_s with a product (the constants of the largest pair are the
    same for every pair, and the compiled loop takes their divisions once)."""
    r_red_max = 0.5 * p.r_max
    delta_c_max = jkr_critical_overlap(p.a0_max, r_red_max)
    c, inv_c = jkr_size_ratios(r_red_max, r_red)
    return p.a0_max * c * c, delta_c_max * c, inv_c * (1.0 / (_CBRT6 * delta_c_max))


def contact_force(delta, ri, rj, history, f_damp, p):
    """The force [N] along and across the normal of a pair at its last evaluation, from its
    overlap δ [m], radii [m], its HISTORY row after that evaluation and its normal damping
    force f_damp [N] (MEMORY.damping): (f_n, f_x, f_y, f_z), f_n the repulsive-positive
    normal force (JKR + damping) and f the sliding spring's force −k_s ζ on i, or zeros for
    a pair not in JKR contact (stretched contacts, −δ_c ≤ δ < 0, included).  Plain Python
    on scalars, for adem.engine.base.contact_forces (the stress), not for the kernels."""
    if history[HISTORY.jkr_contact] == 0.0:
        return 0.0, 0.0, 0.0, 0.0
    r_red = reduced_radius(ri, rj)
    a0, delta_c, s_scale = pair_scales(p, r_red)
    f_c = jkr_critical_force(p.surface_energy, r_red)
    k_s = sliding_stiffness(p.shear_red, a0, p.sliding_scale)
    return (jkr_normal_force_of_root(jkr_contact_root_of_s(delta * s_scale), f_c) + f_damp,
            -k_s * history[HISTORY.slide_x], -k_s * history[HISTORY.slide_y], -k_s * history[HISTORY.slide_z])


def contact_force_rows(delta, ri, rj, history, f_damp, p, out):
    """:func:`contact_force` of every pair k into out[k] (4), from arrays of the overlaps δ
    [m], radii [m], HISTORY rows (pairs × N_HISTORY) and damping forces f_damp [N]: a loop
    compiled for the CPU by adem.model.law.compiled, for adem.engine.base.contact_forces
    (the kernels do not call it)."""
    for k in range(delta.shape[0]):
        f = contact_force(delta[k], ri[k], rj[k], history[k], f_damp[k], p)
        out[k, 0] = f[0]
        out[k, 1] = f[1]
        out[k, 2] = f[2]
        out[k, 3] = f[3]
    return out


def closing_power(dx, dy, dz, ri, rj, vix, viy, viz, vjx, vjy, vjz, wix, wiy, wiz, wjx, wjy, wjz, p, memory):
    """The second half ½ f_damp,prev v_n [W] of a leaving pair's normal damping work (the
    springs dissipate only when they yield, booked at once)."""
    (delta, nx, ny, nz, v_n, vtx, vty, vtz, wrx, wry, wrz, ww, li, lj) = relative_motion(
        dx, dy, dz, ri, rj, vix, viy, viz, vjx, vjy, vjz, wix, wiy, wiz, wjx, wjy, wjz, p.lever)
    return Powers(normal=0.5 * memory[MEMORY.damping] * v_n, sliding=0.0, rolling=0.0, twisting=0.0)


def pair_interaction(dx, dy, dz, ri, rj, vix, viy, viz, vjx, vjy, vjz, wix, wiy, wiz, wjx, wjy, wjz, p, memory,
                     history, load_i, load_j, dt):
    """Everything one JKR + Wada contact does in an evaluation dt [s] after the last one
    (0: not a time step), from its ``memory`` (layout.MEMORY) and ``history`` (HISTORY);
    returns a Result (OUT, then MEMORY, then HISTORY fields; the HISTORY contact flag is
    named jkr_contact).  OUT.overlap is δ for a pair in contact (negative while a JKR
    contact is stretched; 5e-324 m for one at δ = 0 exactly, so that the engine counts
    it), 0 otherwise."""
    (delta, nx, ny, nz, v_n, vtx, vty, vtz, wrx, wry, wrz, ww, li, lj) = relative_motion(
        dx, dy, dz, ri, rj, vix, viy, viz, vjx, vjy, vjz, wix, wiy, wiz, wjx, wjy, wjz, p.lever)
    r_red = reduced_radius(ri, rj)
    a0, delta_c, s_scale = pair_scales(p, r_red)
    f_c = jkr_critical_force(p.surface_energy, r_red)
    was = history[HISTORY.jkr_contact]
    on = jkr_in_contact(delta, delta_c, was)
    y = jkr_contact_root_of_s(delta * s_scale)
    a = a0 * y * y
    u = jkr_energy_of_root(y, f_c, delta_c)
    inv_dt = 1.0 / dt if dt > 0.0 else 0.0
    fx = fy = fz = 0.0
    tix = tiy = tiz = tjx = tjy = tjz = 0.0
    e_el = f_damp = 0.0
    e_s = e_r = e_w = 0.0
    sx = sy = sz = rx = ry = rz = phi = 0.0
    d_s = d_r = d_w = 0.0
    k_s = sliding_stiffness(p.shear_red, a0, p.sliding_scale)
    # F_c/R* = 3πγ for every pair: k_r = 4 f_r F_c/R* is the same for all (no division a pair)
    k_r = rolling_stiffness(jkr_critical_force(p.surface_energy, 1.0), 1.0, p.rolling_scale)
    k_t = twisting_stiffness(p.shear_red, a0, p.twisting_scale)
    if on:
        fn = jkr_normal_force_of_root(y, f_c)
        f_damp = jkr_damping_force(a, v_n, p.modulus, p.damping)
        fn += f_damp
        spin = 0.5 * ((wix + wjx) * nx + (wiy + wjy) * ny + (wiz + wjz) * nz) * dt
        # sliding: ζ turned with the contact, advanced by v_t dt, yielding beyond ξ_s
        xi_s = critical_sliding_displacement(a0, p.poisson_ratio, p.sliding_yield_scale)
        ox, oy, oz = to_tangent_plane(history[HISTORY.slide_x], history[HISTORY.slide_y], history[HISTORY.slide_z],
                                      nx, ny, nz)
        ox, oy, oz = turn_about_normal(ox, oy, oz, nx, ny, nz, spin)
        sx, sy, sz, ftx, fty, ftz, e_s, d_s = yield_spring(ox, oy, oz, vtx * dt, vty * dt, vtz * dt, k_s, xi_s)
        # rolling: ξ advanced by R* (ω_r × n) dt, yielding beyond ξ_crit; torque R* n × f on i
        ox, oy, oz = to_tangent_plane(history[HISTORY.roll_x], history[HISTORY.roll_y], history[HISTORY.roll_z],
                                      nx, ny, nz)
        ox, oy, oz = turn_about_normal(ox, oy, oz, nx, ny, nz, spin)
        step = r_red * dt
        rx, ry, rz, frx, fry, frz, e_r, d_r = yield_spring(
            ox, oy, oz, step * (wry * nz - wrz * ny), step * (wrz * nx - wrx * nz), step * (wrx * ny - wry * nx),
            k_r, p.rolling_length)
        trx, try_, trz = rolling_torque(nx, ny, nz, frx, fry, frz, r_red)
        # twisting
        phi, tw, e_w, d_w = yield_twist(history[HISTORY.twist], ww * dt, k_t, p.twist_crit)
        fx = -fn * nx + ftx
        fy = -fn * ny + fty
        fz = -fn * nz + ftz
        tix, tiy, tiz, tjx, tjy, tjz = contact_torques(nx, ny, nz, ftx, fty, ftz, trx, try_, trz, tw, li, lj)
        e_el = u + e_s + e_r + e_w
    # the hysteresis' energy jumps (formed: 0 → U(δ); broken: U(−δ_c) → 0), dissipated
    formed = 1.0 if on and was == 0.0 else 0.0
    broken = 1.0 if was != 0.0 and not on else 0.0
    # the normal damping's work, trapezoidal as in the seed's law (contact.trapezoid_powers)
    p_n = 0.5 * (f_damp + memory[MEMORY.damping]) * v_n + (broken - formed) * u * inv_dt
    # a broken contact's springs let go of their stored energy, dissipated in their channels
    hs = broken * 0.5 * k_s
    hr = broken * 0.5 * k_r
    lost_s = hs * (history[HISTORY.slide_x] ** 2 + history[HISTORY.slide_y] ** 2 + history[HISTORY.slide_z] ** 2)
    lost_r = hr * (history[HISTORY.roll_x] ** 2 + history[HISTORY.roll_y] ** 2 + history[HISTORY.roll_z] ** 2)
    lost_w = broken * 0.5 * k_t * history[HISTORY.twist] ** 2
    flag = 1.0 if on else 0.0
    overlap = (delta if delta != 0.0 else 5e-324) if on else 0.0
    return Result(force_x=fx, force_y=fy, force_z=fz, torque_i_x=tix, torque_i_y=tiy, torque_i_z=tiz,
                  torque_j_x=tjx, torque_j_y=tjy, torque_j_z=tjz, elastic=e_el, adhesive=0.0,
                  power_normal=p_n, power_sliding=(d_s + lost_s) * inv_dt,
                  power_rolling=(d_r + lost_r) * inv_dt, power_twisting=(d_w + lost_w) * inv_dt,
                  overlap=overlap,
                  damping=f_damp, sliding_x=0.0, sliding_y=0.0, sliding_z=0.0, rolling_x=0.0, rolling_y=0.0,
                  rolling_z=0.0, twisting=0.0, in_contact=flag,
                  jkr_contact=flag, slide_x=sx, slide_y=sy, slide_z=sz, roll_x=rx, roll_y=ry, roll_z=rz,
                  twist=phi)
