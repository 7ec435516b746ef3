"""The JKR normal force of adem.model.jkr against the closed forms of JKR (1971) and
Wada et al. (2007), numerical derivatives and quadrature, and a two-grain collision."""
import math

import numpy as np
import pytest
from scipy import integrate, optimize

from adem.model import jkr

# 0.6 µm silicate of Seizinger, Speith & Kley (2012): two equal grains
RADIUS = 0.6e-6
R_RED = 0.5 * RADIUS
GAMMA = 0.020
MODULUS = 54e9 / (2.0 * (1.0 - 0.17**2))
A0 = jkr.jkr_equilibrium_radius(GAMMA, R_RED, MODULUS)
F_C = jkr.jkr_critical_force(GAMMA, R_RED)
D_C = jkr.jkr_critical_overlap(A0, R_RED)


def force_at(delta):
    return jkr.jkr_normal_force(jkr.jkr_contact_radius(delta, A0, R_RED), A0, F_C)


def energy_at(delta):
    return jkr.jkr_energy(jkr.jkr_contact_radius(delta, A0, R_RED), A0, F_C, D_C)


def test_jkr_constants_match_their_definitions():
    assert A0 == pytest.approx((9 * math.pi * GAMMA * R_RED**2 / MODULUS) ** (1 / 3), rel=1e-15)
    assert F_C == pytest.approx(3 * math.pi * GAMMA * R_RED, rel=1e-15)
    assert D_C == pytest.approx(A0**2 / (2 * 6 ** (1 / 3) * R_RED), rel=1e-15)
    # the overlap at zero force is δ_0 = a0²/(3R*) (x = 1)
    assert jkr.jkr_overlap(A0, A0, R_RED) == pytest.approx(A0**2 / (3 * R_RED), rel=1e-14)
    assert jkr.jkr_overlap(A0, A0, R_RED) / D_C == pytest.approx(2 / 3 * 6 ** (1 / 3), rel=1e-14)


def test_jkr_contact_radius_solves_the_jkr_relation_over_the_whole_range():
    t = np.concatenate([[-1.0, 100.0, 0.0], np.linspace(-1.0, 1.0, 4001), np.geomspace(1.0, 100.0, 1001),
                        np.geomspace(100.0, 1e16, 601), -1.0 + np.geomspace(1e-12, 1e-3, 50)])
    worst = 0.0
    for ti in t:
        delta = ti * D_C
        a = jkr.jkr_contact_radius(delta, A0, R_RED)
        assert a >= A0 * 6 ** (-2 / 3) * (1 - 1e-7)  # the stable branch: dδ/da ≥ 0
        worst = max(worst, abs(jkr.jkr_overlap(a, A0, R_RED) - delta) / max(abs(delta), D_C))
    assert worst < 5e-15
    # beyond any grains' full overlap s is clamped (finite, never an overflow)
    top = jkr.jkr_contact_root_of_s(jkr._S_TOP)
    assert math.isfinite(top) and jkr.jkr_contact_root_of_s(1e300) == jkr.jkr_contact_root_of_s(math.inf) == top


def test_jkr_contact_radius_is_the_largest_root_of_the_quartic():
    # independent: numpy's companion-matrix roots of 2y⁴ − (4/3)y − s = 0, y = sqrt(a/a0)
    for ti in (-1.0 + 1e-9, -0.7, -0.2, 0.0, 0.5, 3.0, 40.0, 100.0):
        s = ti / 6 ** (1 / 3)  # δ/δ_c = 6^(1/3) (2y⁴ − (4/3) y)
        roots = np.roots([2.0, 0.0, 0.0, -4.0 / 3.0, -s])
        y = max(r.real for r in roots if abs(r.imag) < 1e-6)
        a = jkr.jkr_contact_radius(ti * D_C, A0, R_RED)
        assert a / A0 == pytest.approx(y * y, rel=1e-6 if ti < -0.99 else 1e-12)


def test_jkr_force_at_snap_in_is_minus_eight_ninths_of_the_pull_off_force():
    assert force_at(0.0) == pytest.approx(-8 / 9 * F_C, rel=1e-14)
    assert jkr.jkr_contact_radius(0.0, A0, R_RED) == pytest.approx((2 / 3) ** (2 / 3) * A0, rel=1e-14)


def test_jkr_force_at_the_break_is_minus_five_ninths_of_the_pull_off_force():
    assert force_at(-D_C) == pytest.approx(-5 / 9 * F_C, rel=1e-14)
    assert jkr.jkr_contact_radius(-D_C, A0, R_RED) == pytest.approx(6 ** (-2 / 3) * A0, rel=1e-7)
    # beyond the break the radius is clamped (the engine breaks the contact there)
    assert force_at(-2 * D_C) == force_at(-D_C)


def test_jkr_maximal_tension_is_the_pull_off_force():
    res = optimize.minimize_scalar(lambda t: force_at(t * D_C), bounds=(-1.0, 1.0), method="bounded",
                                   options={"xatol": 1e-10})
    assert res.fun == pytest.approx(-F_C, rel=1e-12)
    # at a = (1/4)^(1/3) a0, i.e. δ = −3^(−2/3) δ_c
    assert res.x == pytest.approx(-(3 ** (-2 / 3)), abs=1e-5)
    assert jkr.jkr_normal_force(0.25 ** (1 / 3) * A0, A0, F_C) == pytest.approx(-F_C, rel=1e-15)


def test_jkr_force_tends_to_hertz_at_large_overlap():
    # with x_H = a_Hertz/a0: x = x_H + x_H^(-1/2)/3 + ..., so F/4F_c = x_H³ − 1/6 + O(x_H^(-3/2))
    # and F/F_Hertz − 1 → −(2/√3) (δ_c/δ)^(3/2)
    def scaled_dev(t):
        delta = t * D_C
        hertz = 4 / 3 * MODULUS * math.sqrt(R_RED) * delta**1.5
        return (force_at(delta) / hertz - 1.0) * t**1.5
    assert scaled_dev(1e6) == pytest.approx(-2 / math.sqrt(3), rel=1e-4)
    assert scaled_dev(1e4) == pytest.approx(-2 / math.sqrt(3), rel=1e-3)
    assert scaled_dev(1e2) == pytest.approx(-2 / math.sqrt(3), rel=2e-2)


def test_jkr_force_is_the_derivative_of_the_jkr_energy():
    for t in np.concatenate([np.linspace(-0.99, 0.99, 41), [2.0, 10.0, 50.0, 100.0]]):
        delta = t * D_C
        h = 1e-5 * D_C * max(1.0, abs(t))
        du = (energy_at(delta + h) - energy_at(delta - h)) / (2 * h)
        assert du == pytest.approx(force_at(delta), abs=1e-7 * F_C * max(1.0, abs(t)) ** 1.5)


def test_jkr_equilibrium_stiffness_is_the_slope_of_the_force_at_zero_force():
    d0 = A0**2 / (3 * R_RED)
    assert force_at(d0) == pytest.approx(0.0, abs=1e-14 * F_C)
    h = 1e-6 * D_C
    slope = (force_at(d0 + h) - force_at(d0 - h)) / (2 * h)
    assert jkr.jkr_equilibrium_stiffness(MODULUS, A0) == pytest.approx(slope, rel=1e-7)


def test_jkr_energy_closed_form_values():
    assert energy_at(0.0) == pytest.approx(-4 * 2 ** (5 / 3) / 15 * F_C * D_C, rel=1e-13)
    assert energy_at(-D_C) == pytest.approx(4 / 45 * F_C * D_C, rel=1e-6)
    # from the zero-force contact to the break: the 1.54 F_c δ_c of Wada et al. (2007)
    assert (energy_at(-D_C) - jkr.jkr_energy(A0, A0, F_C, D_C)) / (F_C * D_C) == pytest.approx(1.5425, abs=1e-4)


def test_jkr_separation_work_matches_quadrature_of_the_force():
    w_quad, err = integrate.quad(lambda d: -force_at(d), -D_C, 0.0, epsabs=0.0, epsrel=1e-12, limit=200)
    assert jkr.jkr_separation_work(F_C, D_C) == pytest.approx(w_quad, rel=1e-9)
    assert jkr.jkr_separation_work(F_C, D_C) == pytest.approx(energy_at(-D_C) - energy_at(0.0), rel=1e-6)


def test_jkr_contact_forms_at_touch_and_breaks_beyond_the_critical_overlap():
    assert jkr.jkr_in_contact(0.0, D_C, False)
    assert not jkr.jkr_in_contact(-1e-3 * D_C, D_C, False)
    assert jkr.jkr_in_contact(-0.999 * D_C, D_C, True)
    assert jkr.jkr_in_contact(-D_C, D_C, True)
    assert not jkr.jkr_in_contact(-1.001 * D_C, D_C, True)
    assert jkr.jkr_in_contact(-0.5 * D_C, D_C, 1.0) and not jkr.jkr_in_contact(-0.5 * D_C, D_C, 0.0)


def test_jkr_damping_opposes_the_normal_motion():
    a = jkr.jkr_contact_radius(0.3 * D_C, A0, R_RED)
    c = jkr.viscoelastic_coefficient(1.25e-11, 0.17)
    assert c == pytest.approx(2 * 1.25e-11 / 0.17**2)
    for v_n in (-0.3, 0.2):
        f = jkr.jkr_damping_force(a, v_n, MODULUS, c)
        assert f == pytest.approx(c * MODULUS * a * v_n) and f * v_n > 0.0
    assert jkr.jkr_damping_force(a, 0.5, MODULUS, 0.0) == 0.0


def collide(v, dt, m1, m2, t_max):
    """Head-on collision of two grains by velocity Verlet (no damping) with the JKR hysteresis.

    Returns (relative speed after the contact broke or None if it did not break within
    t_max, time in contact).  Grain 1 at x1 < x2 approaches grain 2; δ = 2R − (x2 − x1).
    """
    x1, x2 = 0.0, 2 * RADIUS + 0.2 * D_C
    v1, v2 = v * m2 / (m1 + m2), -v * m1 / (m1 + m2)

    def force(x1, x2, contact):
        delta = 2 * RADIUS - (x2 - x1)
        contact = jkr.jkr_in_contact(delta, D_C, contact)
        return (force_at(delta) if contact else 0.0), contact

    f, contact = force(x1, x2, False)
    steps_in_contact = 0
    for _ in range(int(t_max / dt)):
        v1 -= 0.5 * dt * f / m1
        v2 += 0.5 * dt * f / m2
        x1 += dt * v1
        x2 += dt * v2
        f, contact = force(x1, x2, contact)
        v1 -= 0.5 * dt * f / m1
        v2 += 0.5 * dt * f / m2
        steps_in_contact += contact
        if steps_in_contact and not contact:
            return v2 - v1, steps_in_contact * dt
    return None, steps_in_contact * dt


def test_head_on_sticking_threshold_and_rebound_speed_of_two_jkr_grains():
    m1 = 4 / 3 * math.pi * RADIUS**3 * 2650.0
    m2 = 0.5 * m1  # unequal masses: the threshold depends on the reduced mass only
    mu = m1 * m2 / (m1 + m2)
    w = jkr.jkr_separation_work(F_C, D_C)
    v_c = math.sqrt(2 * w / mu)
    t_c = math.sqrt(mu * D_C / F_C)
    dt = t_c / 500
    v_out, t_contact = collide(0.97 * v_c, dt, m1, m2, 100 * t_c)
    assert v_out is None and t_contact > 99 * t_c  # stuck: oscillates without breaking
    for ratio in (1.03, 1.5, 4.0):
        v = ratio * v_c
        v_out, t_contact = collide(v, dt, m1, m2, 100 * t_c)
        assert v_out is not None and t_contact < 50 * t_c
        # the force jumps by 8/9 F_c at the snap-in and 5/9 F_c at the break; a step
        # misplaces each jump by at most v dt, the rest of the Verlet error is O(dt²)
        lost = 0.5 * mu * (v * v - v_out * v_out)
        assert abs(lost - w) <= 13 / 9 * F_C * v * dt
        assert v_out == pytest.approx(math.sqrt(v * v - v_c * v_c), rel=0.02)


def test_size_ratios_are_the_cube_root_and_its_inverse_to_rounding_over_their_stated_range():
    z = np.concatenate([np.geomspace(1e-3, 1.0, 4001), [1.0, 0.125, 1.0 / 27.0]])
    got = np.array([jkr.jkr_size_ratios(R_RED, v * R_RED) for v in z])
    assert np.max(np.abs(got[:, 0] / np.cbrt(z) - 1.0)) < 1e-15
    assert np.max(np.abs(got[:, 1] * np.cbrt(z) - 1.0)) < 1e-15
    assert jkr.jkr_size_ratios(R_RED, R_RED)[1] == 1.0  # the guess is 1 there, and Halley keeps it
    # beyond the range as the docstring says
    assert abs(jkr.jkr_size_ratios(1.0, 1e-4)[0] / np.cbrt(1e-4) - 1.0) < 4e-6


def test_a0_and_critical_overlap_scaled_from_another_pair_are_that_pairs_own():
    for ratio in (1.0, 0.9, 0.5, 0.1, 1e-3):
        c = jkr.jkr_size_ratios(R_RED, ratio * R_RED)[0]
        own = jkr.jkr_equilibrium_radius(GAMMA, ratio * R_RED, MODULUS)
        assert A0 * c * c == pytest.approx(own, rel=2e-15)
        assert D_C * c == pytest.approx(jkr.jkr_critical_overlap(own, ratio * R_RED), rel=2e-15)
    assert jkr.jkr_size_ratios(R_RED, R_RED)[0] == pytest.approx(1.0, abs=3e-16)
