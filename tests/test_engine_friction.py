"""Sliding, rolling and twisting friction (model.md §2): an imposed relative motion of a
bond at δ_eq gives the closed-form force/torque, η·rate in the viscous regime and the cap
f_slide = G π a²/2, D_r = 2 f_adh ξ, D_t = G a³/(3π) when saturated, with the sign that
decelerates the motion.  Forces are read at construction (full-step velocities)."""
from __future__ import annotations

import math

import numpy as np
import pytest

import adem
from helpers import DT, N_HAT, R, SILICA, T_HAT, bonded_pair
from reference import equilibrium_overlap_brentq

n = N_HAT
e = T_HAT  # ⊥ n
e2 = np.cross(n, e)  # ⊥ n, ⊥ e
ETA_T, ETA_R, ETA_W = (0.1 * SILICA.mass / DT, 0.1 * SILICA.moment_of_inertia / DT, 0.1 * SILICA.moment_of_inertia / DT)
G = SILICA.youngs_modulus / (2 * (1 + SILICA.poisson_ratio))
F_ADH = 8 * math.pi * (R / 2) * SILICA.surface_energy


def _limits(ri, rj):
    r_red = ri * rj / (ri + rj)
    delta = equilibrium_overlap_brentq(SILICA, ri, rj)
    a = math.sqrt(r_red * delta)
    f_adh = 8 * math.pi * r_red * SILICA.surface_energy
    return delta, 0.5 * G * math.pi * a * a, 2 * f_adh * SILICA.rolling_length, G * a**3 / (3 * math.pi)


def _pair_sim(v=None, w=None, radii=(R, R), lever="radius"):
    state = bonded_pair(radii=radii, velocities=v, angular_velocities=w)
    return adem.Simulation(state, dt=DT, threads=1, lever_arm=lever)


def _rel_sliding(sim, lever="radius"):
    s = sim.state
    delta = s.radii.sum() - np.linalg.norm(s.positions[1] - s.positions[0])
    nn = (s.positions[1] - s.positions[0]) / np.linalg.norm(s.positions[1] - s.positions[0])
    li, lj = s.radii - (0.5 * delta if lever == "contact" else 0.0)
    v = s.velocities[0] - s.velocities[1] + np.cross(li * s.angular_velocities[0] + lj * s.angular_velocities[1], nn)
    return v - np.dot(v, nn) * nn


def _close(actual, expected, scale, rtol=1e-10):
    np.testing.assert_allclose(actual, expected, rtol=0, atol=rtol * scale)


# ------------------------------------------------------------------ sliding
@pytest.mark.parametrize("radii, lever", [((R, R), "radius"), ((R, 0.7 * R), "radius"), ((R, 0.7 * R), "contact")])
@pytest.mark.parametrize("speed", [0.01, 0.5, 3.0, 20.0])
def test_sliding_force_is_viscous_then_capped_at_f_slide(speed, radii, lever):
    """Relative sliding v_t = speed ê from translation: F_t,i = −ê min(η_t |v_t|, G π a²/2),
    F_t,j = −F_t,i, τ_i = l_i n × F_t,i, τ_j = l_j n × F_t,i."""
    ri, rj = radii
    delta, f_slide, _, _ = _limits(ri, rj)
    sim = _pair_sim(v=[0.5 * speed * e, -0.5 * speed * e], radii=radii, lever=lever)
    magnitude = min(ETA_T * speed, f_slide)
    ft = -magnitude * e
    li, lj = (ri - delta / 2, rj - delta / 2) if lever == "contact" else (ri, rj)
    _close(sim.forces[0], ft, magnitude)
    _close(sim.forces[1], -ft, magnitude)
    _close(sim.torques[0], li * np.cross(n, ft), magnitude * R)
    _close(sim.torques[1], lj * np.cross(n, ft), magnitude * R)
    assert (ETA_T * speed > f_slide) == (speed >= 3.0)  # both regimes are exercised
    assert np.dot(sim.forces[0], _rel_sliding(sim, lever)) < 0


@pytest.mark.parametrize("spin", [1e3, 1e5, 1e7])
def test_sliding_from_equal_spins_of_both_grains(spin):
    """ω_i = ω_j = Ω ⊥ n: no rolling, the contact points slide at v_t = 2R Ω × n."""
    _, f_slide, _, _ = _limits(R, R)
    omega = spin * e2
    sim = _pair_sim(w=[omega, omega])
    vt = 2 * R * np.cross(omega, n)
    speed = np.linalg.norm(vt)
    magnitude = min(ETA_T * speed, f_slide)
    ft = -magnitude * vt / speed
    _close(sim.forces[0], ft, magnitude)
    _close(sim.torques[0], R * np.cross(n, ft), magnitude * R)
    _close(sim.torques[1], R * np.cross(n, ft), magnitude * R)
    # the sliding torques oppose the spins
    assert np.dot(sim.torques[0], omega) < 0 and np.dot(sim.torques[1], omega) < 0


def test_viscous_sliding_relaxes_monotonically():
    """At η_t = 0.1 m/Δt the relative sliding velocity of a pair decays by the factor
    1 − 7 η_t Δt/m = 0.3 per step (translation and rotation of both grains respond),
    without overshoot."""
    sim = _pair_sim(v=[0.05 * e, -0.05 * e])
    speeds = [np.linalg.norm(_rel_sliding(sim))]
    directions = []
    for _ in range(8):
        sim.run(1)
        vt = _rel_sliding(sim)
        speeds.append(np.linalg.norm(vt))
        directions.append(np.dot(vt, e))
    assert all(d > 0 for d in directions)
    ratios = np.array(speeds[2:]) / np.array(speeds[1:-1])
    np.testing.assert_allclose(ratios, 1 - 7 * ETA_T * DT / SILICA.mass, rtol=1e-3)


def test_saturated_sliding_decelerates_at_the_capped_rate():
    """At the cap the relative sliding speed falls by 7 f_slide Δt / m (0.63 m/s) per step."""
    _, f_slide, _, _ = _limits(R, R)
    sim = _pair_sim(v=[5.0 * e, -5.0 * e])  # 10 m/s: still saturated after 5 steps
    v0 = np.linalg.norm(_rel_sliding(sim))
    steps = 5
    sim.run(steps)
    drop = v0 - np.linalg.norm(_rel_sliding(sim))
    # 1e-2: the grains slide 2 nm apart, so d grows and δ (and f_slide ∝ δ) drop by ~0.3 %
    assert drop == pytest.approx(steps * 7 * f_slide * DT / SILICA.mass, rel=1e-2)
    assert ETA_T * (v0 - drop) > f_slide


# ------------------------------------------------------------------ rolling
@pytest.mark.parametrize("rate", [10.0, 500.0, 1e4, 1e6])
def test_rolling_torque_is_viscous_then_capped_at_2_fadh_xi(rate):
    """ω_i = −ω_j = Ω/2 ⊥ n (equal radii: no sliding): τ_i = −Ω̂ min(η_r Ω, 2 f_adh ξ) = −τ_j,
    and no force."""
    _, _, d_r, _ = _limits(R, R)
    omega = rate * (0.6 * e + 0.8 * e2)
    sim = _pair_sim(w=[0.5 * omega, -0.5 * omega])
    magnitude = min(ETA_R * rate, d_r)
    tau = -magnitude * omega / rate
    _close(sim.torques[0], tau, magnitude)
    _close(sim.torques[1], -tau, magnitude)
    assert np.abs(sim.forces).max() < 1e-12 * F_ADH
    assert (ETA_R * rate > d_r) == (rate >= 1e4)
    sim.run(3)
    w_rel = sim.state.angular_velocities[0] - sim.state.angular_velocities[1]
    assert 0 < np.dot(w_rel, omega) < rate**2  # slowed down, not reversed


# ------------------------------------------------------------------ twisting
@pytest.mark.parametrize("rate", [-1e6, -100.0, 100.0, 2e3, 1e5, 1e6])
def test_twisting_torque_is_viscous_then_capped_at_G_a3_over_3pi(rate):
    """ω_i = −ω_j = (Ω/2) n: τ_i = −n sgn(Ω) min(η_w |Ω|, G a³/(3π)) = −τ_j, no force."""
    _, _, _, d_t = _limits(R, R)
    sim = _pair_sim(w=[0.5 * rate * n, -0.5 * rate * n])
    magnitude = min(ETA_W * abs(rate), d_t)
    tau = -np.sign(rate) * magnitude * n
    _close(sim.torques[0], tau, magnitude)
    _close(sim.torques[1], -tau, magnitude)
    assert np.abs(sim.forces).max() < 1e-12 * F_ADH
    assert (ETA_W * abs(rate) > d_t) == (abs(rate) >= 1e5)
    sim.run(3)
    w_w = np.dot(sim.state.angular_velocities[0] - sim.state.angular_velocities[1], n)
    assert 0 < w_w / rate < 1  # slowed down, not reversed


def test_each_friction_channel_switches_off_with_zero_damping():
    material = SILICA.replace(sliding_damping=0.0, rolling_damping=0.0, twisting_damping=0.0)
    w = [0.5e5 * (e + n), -0.5e5 * (e + n) + 1e5 * e2]
    sim = adem.Simulation(bonded_pair(velocities=[e, -e], angular_velocities=w), material=material, dt=DT, threads=1)
    assert np.abs(sim.torques).max() == 0.0
    assert np.abs(sim.forces).max() < 1e-12 * F_ADH
    sim.run(100)
    obs = sim.observables()
    assert obs["dissipated_sliding"] == obs["dissipated_rolling"] == obs["dissipated_twisting"] == 0.0


def test_explicit_damping_constants_override_the_time_step_defaults():
    material = SILICA.replace(sliding_damping=1e-6, rolling_damping=2e-19, twisting_damping=3e-19)
    sim = adem.Simulation(bonded_pair(velocities=[0.005 * e, -0.005 * e]), material=material, dt=DT / 2, threads=1)
    _close(sim.forces[0], -1e-6 * 0.01 * e, 1e-8)
    sim = adem.Simulation(bonded_pair(angular_velocities=[5 * e, -5 * e]), material=material, dt=DT / 2, threads=1)
    _close(sim.torques[0], -2e-19 * 10 * e, 2e-18)
    sim = adem.Simulation(bonded_pair(angular_velocities=[5 * n, -5 * n]), material=material, dt=DT / 2, threads=1)
    _close(sim.torques[0], -3e-19 * 10 * n, 3e-18)


# ------------------------------------------------------------------ implicit friction update
def _implicit_sim(state, dt=DT):
    return adem.Simulation(state, dt=dt, threads=1, friction="implicit")


def test_implicit_sliding_uses_the_closed_form_effective_damping():
    """One bond, Z = 1 pair per grain: η_eff = η_t / (1 + η_t Δt (2/m + 2R²/I))."""
    speed = 1e-3
    sim = _implicit_sim(bonded_pair(velocities=[0.5 * speed * e, -0.5 * speed * e]))
    m, inertia = SILICA.mass, SILICA.moment_of_inertia
    eta_eff = ETA_T / (1 + ETA_T * DT * (2 / m + 2 * R**2 / inertia))
    _close(sim.forces[0], -eta_eff * speed * e, eta_eff * speed)


def test_implicit_rolling_and_twisting_use_the_closed_form_effective_damping():
    rate = 10.0
    sim = _implicit_sim(bonded_pair(angular_velocities=[0.5 * rate * (e + n), -0.5 * rate * (e + n)]))
    inertia = SILICA.moment_of_inertia
    eta_r = ETA_R / (1 + ETA_R * DT * 2 / inertia)
    eta_w = ETA_W / (1 + ETA_W * DT * 2 / inertia)
    _close(sim.torques[0], -eta_r * rate * e - eta_w * rate * n, eta_r * rate)


def test_implicit_friction_converges_to_the_explicit_one_as_dt_shrinks():
    """At fixed physical η the two updates differ by the factor 1 + η Δt κ → 1."""
    speed = 1e-3
    ratios = []
    for dt in (5e-11, 5e-12, 5e-13):
        state = bonded_pair(velocities=[0.5 * speed * e, -0.5 * speed * e])
        explicit = adem.Simulation(state.copy(), dt=dt, threads=1).forces[0]
        implicit = _implicit_sim(state.copy(), dt).forces[0]
        ratios.append(np.linalg.norm(implicit) / np.linalg.norm(explicit))
    kappa = 2 / SILICA.mass + 2 * R**2 / SILICA.moment_of_inertia
    expected = [1.0 / (1.0 + ETA_T * dt * kappa) for dt in (5e-11, 5e-12, 5e-13)]
    assert ratios == pytest.approx(expected, rel=1e-9)
    assert 1.0 - ratios[2] < 0.01  # within 1 % of the explicit force at Δt = 0.5 ps


def test_implicit_friction_keeps_a_pair_with_a_small_partner_at_rest():
    """The configuration on which the explicit update is unstable (eigenvalue 2.78 > 2)."""
    sim = _implicit_sim(bonded_pair(radii=(R, 0.6 * R)))
    sim.run(2000)
    assert sim.observables()["kinetic"] < 1e-30
