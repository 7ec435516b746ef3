"""The JKR + Wada contact law through the CPU engine (issue 27 items 3-6): the head-on
sticking threshold and rebound speed of two grains against the closed form, the JKR
hysteresis held across neighbour-list rebuilds, the springs below and above their critical
displacements, the energy budget with the stored spring energies, and a bitwise resume."""
import sys
from pathlib import Path

import numpy as np
import pytest

import adem
from helpers import N_HAT, SILICA, T_HAT, colliding_pair

from adem.model import wada

sys.path.insert(0, str(Path(__file__).resolve().parent / "data"))
import make_seed_law_trajectory as seed  # noqa: E402

JKR = adem.Contact("jkr", "wada")
DT_JKR = 5e-11          # 1/240 of the JKR normal oscillation period of two silica grains (11.9 ns)
V_C = SILICA.jkr_sticking_velocity   # sqrt(2W/μ) of two silica grains, no damping


def jkr_simulation(state, backend="cpu", **options):
    """A Simulation of ``state`` under the JKR + Wada law at DT_JKR on ``backend`` (cpu: one thread)."""
    threads = {"threads": 1} if backend == "cpu" else {}
    return adem.Simulation(state, dt=DT_JKR, contact=options.pop("contact", JKR), backend=backend, **threads,
                           **options)


def _head_on(speed, steps=3000, backend="cpu", approach_steps=20.5, **options):
    """Two silica grains meeting head-on at relative speed ``speed``, touching after about
    ``approach_steps`` steps; returns their relative speed along the line of centres after
    ``steps`` steps and the simulation."""
    state = colliding_pair(speed, densities=SILICA.density, dt=DT_JKR, approach_steps=approach_steps)
    sim = jkr_simulation(state, backend, **options)
    sim.run(steps)
    v = sim.state.velocities
    return float(np.dot(v[1] - v[0], N_HAT)), sim


@pytest.mark.parametrize("ratio", [0.7, 0.95])
def test_head_on_below_the_jkr_sticking_speed_sticks(ratio):
    v_rel, sim = _head_on(ratio * V_C)
    _, _, delta = sim.engine.pair_overlaps()
    obs = sim.observables()
    assert obs["contacts"] == 1 and delta[0] > -SILICA.jkr_critical_overlap   # bound, oscillating
    # what was dissipated is the snap-in's jump, −U(δ ≈ 0) = (4·2^(5/3)/15) F_c δ_c (no damping)
    jump = 4 * 2 ** (5 / 3) / 15 * SILICA.jkr_critical_force * SILICA.jkr_critical_overlap
    assert obs["dissipated_normal"] == pytest.approx(jump, rel=0.02)


@pytest.mark.parametrize("ratio", [1.1, 2.0])
def test_head_on_above_the_jkr_sticking_speed_rebounds_at_the_closed_form_speed(ratio):
    v_rel, sim = _head_on(ratio * V_C)
    assert sim.observables()["contacts"] == 0
    expected = V_C * np.sqrt(ratio ** 2 - 1.0)
    assert v_rel == pytest.approx(expected, rel=0.02)
    # all the kinetic energy lost is the separation work W, booked in the normal channel
    obs = sim.observables()
    mu = 0.5 * SILICA.mass
    work = 0.5 * mu * V_C ** 2
    assert obs["dissipated_normal"] == pytest.approx(work, rel=0.02)
    # (head-on: the springs see only the round-off of the tangential motion)
    assert max(obs["dissipated_sliding"], obs["dissipated_rolling"], obs["dissipated_twisting"]) < 1e-12 * work


def test_jkr_contact_holds_while_stretched_through_rebuilds_at_every_step():
    # the stretched contact (−δ_c < δ < 0) is a pair of the list and keeps its state
    v_slow, sim = _head_on(0.9 * V_C, steps=1500, rebuild_every_step=True)
    assert sim.observables()["contacts"] == 1 and sim.rebuilds > 1000


def sheared_pair(tangential_speed, spin=0.0):
    """Two bonded silica grains (at the JKR zero-force overlap) whose tangential velocities
    differ by ``tangential_speed`` [m/s], spinning at ±``spin`` [rad/s] about the axis
    N_HAT × T_HAT (so that the rolling spring loads too): a State."""
    d = 2 * SILICA.radius - (SILICA.jkr_equilibrium_radius ** 2 / SILICA.reduced_radius) / 3.0
    c = np.array([seed.R * 8, seed.R * 8, seed.R * 4])
    x = np.array([c - 0.5 * d * N_HAT, c + 0.5 * d * N_HAT])
    v = np.array([0.5 * tangential_speed * T_HAT, -0.5 * tangential_speed * T_HAT])
    w = np.array([1.0, -1.0])[:, None] * spin * np.cross(N_HAT, T_HAT)
    return adem.State(x, SILICA.radius, adem.Box(16 * seed.R, 16 * seed.R), velocities=v, angular_velocities=w,
                      densities=SILICA.density)


def _sheared_pair(tangential_speed, steps, backend="cpu"):
    """sheared_pair run ``steps`` steps: (the Simulation, its total energy at the start)."""
    sim = jkr_simulation(sheared_pair(tangential_speed), backend)
    e0 = sim.observables()["total_energy"]
    sim.run(steps)
    return sim, e0


def test_sliding_spring_below_its_critical_displacement_is_elastic():
    sim, e0 = _sheared_pair(1e-3, 400)   # ζ ≲ 1e-3 m/s · 10 ns ≪ ξ_s ≈ 0.5 nm
    obs = sim.observables()
    assert obs["dissipated_sliding"] == 0.0 and obs["contacts"] == 1
    assert abs(obs["total_energy"] - e0) < 1e-3 * 0.5 * SILICA.mass * (1e-3) ** 2


def test_sliding_spring_beyond_its_critical_displacement_yields_and_dissipates():
    sim, e0 = _sheared_pair(1.0, 400)
    obs = sim.observables()
    assert obs["dissipated_sliding"] > 0.0
    kinetic0 = 0.5 * SILICA.mass * 0.5 ** 2 * 2
    assert abs(obs["total_energy"] - e0) < 1e-3 * kinetic0


def spun_pair(spin, axis):
    """Two bonded silica grains (at rest at the JKR zero-force overlap) spinning at
    ±``spin`` [rad/s] about ``axis``: a State."""
    state = sheared_pair(0.0)
    w = np.array([1.0, -1.0])[:, None] * spin * np.asarray(axis)
    return adem.State(state.positions, SILICA.radius, state.box, angular_velocities=w, densities=SILICA.density)


def _relative_spin(sim, axis):
    """(ω_0 − ω_1)·axis [rad/s] of a two-grain Simulation."""
    w = sim.state.angular_velocities
    return float(np.dot(w[0] - w[1], axis))


ROLL_AXIS = np.cross(N_HAT, T_HAT)
INERTIA = 0.4 * SILICA.mass * SILICA.radius ** 2
K_ROLL = 4 * SILICA.jkr_critical_force / SILICA.reduced_radius      # k_r = 4 F_c / R*
K_TWIST = 16 / 3 * wada.reduced_shear_modulus(SILICA.youngs_modulus, SILICA.poisson_ratio) \
    * SILICA.jkr_equilibrium_radius ** 3                             # k_t = (16/3) G* a0³


def test_rolling_a_grain_a_quarter_turn_through_the_engine_dissipates_the_rolling_energy():
    # pure rolling (the contact points move together: no sliding) until the grains have
    # turned by π/2 against each other: the pointers move apart by L = π R*/2 against the
    # yielded spring's force k_r ξ_crit, after its first ξ_crit loaded it (½ k_r ξ_crit²
    # stays stored): dissipated k_r ξ_crit (L − ξ_crit), E_roll = 6π² γ R* ξ_crit of
    # Dominik & Tielens (1997) less its first ξ_crit/L = 0.5 %.  The yielded torque slows
    # the spins at a constant rate (E_roll is 0.5 % of their energy here), so their mean
    # gives the turn.
    spin = 2e7
    steps = int(round(0.5 * np.pi / (2 * spin * DT_JKR)))
    sim = jkr_simulation(spun_pair(spin, ROLL_AXIS))
    rel0, e0 = _relative_spin(sim, ROLL_AXIS), sim.observables()["total_energy"]
    sim.run(steps)
    obs = sim.observables()
    r_red, xi = SILICA.reduced_radius, SILICA.rolling_length
    path = r_red * 0.5 * (rel0 + _relative_spin(sim, ROLL_AXIS)) * steps * DT_JKR
    assert path == pytest.approx(0.5 * np.pi * r_red, rel=1e-2)
    assert obs["contacts"] == 1 and obs["dissipated_sliding"] < 1e-9 * obs["dissipated_rolling"]
    assert obs["dissipated_rolling"] == pytest.approx(K_ROLL * xi * (path - xi), rel=1e-4)
    e_roll = 6 * np.pi ** 2 * SILICA.surface_energy * r_red * xi
    assert obs["dissipated_rolling"] == pytest.approx(e_roll, rel=xi / path + 1e-3)
    assert abs(obs["total_energy"] - e0) < 1e-3 * obs["dissipated_rolling"]


def test_twisting_spring_beyond_its_critical_angle_yields_and_dissipates_through_the_engine():
    # ±5e6 rad/s about the normal for 200 steps: a relative twist of 5 φ_crit; the yielded
    # torque k_t φ_crit over the twist past the first φ_crit is dissipated
    sim = jkr_simulation(spun_pair(5e6, N_HAT))
    rel0, e0 = _relative_spin(sim, N_HAT), sim.observables()["total_energy"]
    sim.run(200)
    obs = sim.observables()
    turn = 0.5 * (rel0 + _relative_spin(sim, N_HAT)) * 200 * DT_JKR
    phi_c = wada.CRITICAL_TWIST_ANGLE
    assert turn == pytest.approx(5 * phi_c, rel=0.05)
    assert obs["dissipated_twisting"] == pytest.approx(K_TWIST * phi_c * (turn - phi_c), rel=1e-3)
    assert obs["dissipated_rolling"] + obs["dissipated_sliding"] < 1e-9 * obs["dissipated_twisting"]
    assert abs(obs["total_energy"] - e0) < 1e-3 * obs["dissipated_twisting"]


@pytest.mark.parametrize("spring", ["rolling", "twisting"])
def test_rolling_and_twisting_springs_below_their_critical_displacement_swing_back_elastically(spring):
    # spins slow enough that the spring stops them before it yields (ξ ≤ 0.3 ξ_crit,
    # φ ≤ 0.3 φ_crit): after half the spring's period, sqrt(I / (2 k_r R*²)) π resp.
    # sqrt(I / (2 k_t)) π, the grains spin the other way as fast, and nothing is dissipated
    axis, spin, stiffness = ((ROLL_AXIS, 2e4, K_ROLL * SILICA.reduced_radius ** 2) if spring == "rolling"
                             else (N_HAT, 5e4, K_TWIST))
    steps = int(round(np.pi * np.sqrt(INERTIA / (2 * stiffness)) / DT_JKR))
    sim = jkr_simulation(spun_pair(spin, axis))
    rel0, obs0 = _relative_spin(sim, axis), sim.observables()
    sim.run(steps)
    obs = sim.observables()
    assert obs["contacts"] == 1 and obs["dissipated"] == 0.0
    assert _relative_spin(sim, axis) == pytest.approx(-rel0, rel=1e-5)
    assert abs(obs["total_energy"] - obs0["total_energy"]) < 1e-3 * obs0["kinetic"]


def test_energy_budget_of_a_porous_impact_closes():
    sim = adem.Simulation(seed.porous_block(1.0), dt=DT_JKR, threads=1, contact=JKR)
    e0 = sim.observables()["total_energy"]
    kinetic0 = sim.observables()["kinetic"]
    sim.run(3000)
    obs = sim.observables()
    assert obs["contacts"] > 100 and obs["dissipated"] > 0.05 * kinetic0
    assert abs(obs["total_energy"] - e0) < 1e-3 * kinetic0


def test_checkpoint_resume_is_bitwise_with_the_per_pair_history(tmp_path):
    def run(save=None, load=None):
        if load is None:
            sim = adem.Simulation(seed.porous_block(1.0), dt=DT_JKR, threads=1, contact=JKR)
            sim.run(800)
            if save:
                sim.save(save)
        else:
            sim = adem.Simulation.load(load)
            assert sim.contact == JKR
        sim.run(800)
        return sim

    path = tmp_path / "jkr.h5"
    straight = run(save=path)
    resumed = run(load=path)
    for a, b in ((straight.state.positions, resumed.state.positions),
                 (straight.state.velocities, resumed.state.velocities),
                 (straight.state.angular_velocities, resumed.state.angular_velocities)):
        assert np.array_equal(a, b)
    assert straight.observables()["total_energy"] == resumed.observables()["total_energy"]


def test_contact_forces_add_up_to_the_engine_forces_on_every_grain():
    # Simulation.contact_forces (the stress, the compression's P) against the kernels: the
    # forces of the listed JKR contacts, normal damping and sliding springs included, sum
    # to each grain's force of the last evaluation (damping from the float32 pair memory)
    law = adem.Contact("jkr", "wada", wada=adem.model.material.WadaParameters(viscoelastic_time=1e-11))
    sim = adem.Simulation(seed.porous_block(1.0), dt=DT_JKR, threads=1, contact=law)
    sim.run(600)
    i, j, r, force = sim.contact_forces()   # force on j from i
    _, _, delta = sim.engine.pair_overlaps()
    assert len(i) == sim.observables()["contacts"] > 100 and np.any(delta < 0)   # stretched contacts listed
    on = np.zeros((len(sim.state), 3))
    np.add.at(on, j, force)
    np.add.at(on, i, -force)
    scale = np.abs(force).max()
    np.testing.assert_allclose(on, sim.forces, rtol=0, atol=1e-6 * scale)


def test_contact_forces_compiled_are_those_of_the_law_s_plain_function_per_pair():
    from adem.model import jkr_wada
    from adem.model.layout import MEMORY

    sim = adem.Simulation(seed.porous_block(1.0), dt=DT_JKR, threads=1, contact=JKR)
    sim.run(300)
    i, j, r, force = sim.contact_forces()
    arrays, _ = sim.engine.checkpoint()
    order = np.asarray(arrays["order"])
    pi, pj = order[arrays["pair_i"]], order[arrays["pair_j"]]
    shifts = np.stack([arrays["shift_x"], arrays["shift_y"], arrays.get("shift_z", np.zeros(len(pi)))], axis=1)
    x, radii = sim.state.positions, sim.state.radii
    history, memory = np.asarray(arrays["pair_history"]), np.asarray(arrays["pair_memory"], dtype=np.float64)
    want = []
    for k in range(len(pi)):   # the slow reference: the plain Python function, pair by pair
        rk = x[pj[k]] + shifts[k] - x[pi[k]]
        d = np.linalg.norm(rk)
        f_n, fx, fy, fz = jkr_wada.contact_force(radii[pi[k]] + radii[pj[k]] - d, radii[pi[k]], radii[pj[k]],
                                                 history[k], memory[k, MEMORY.damping], sim.params)
        if history[k, jkr_wada.HISTORY.jkr_contact] != 0.0:
            want.append(f_n * rk / d - np.array([fx, fy, fz]))
    assert len(i) == len(want) > 100
    # (the normal force is a difference of terms of order F_c: rounding of order 1e-12 F_c)
    np.testing.assert_allclose(force, np.array(want), rtol=1e-12, atol=1e-11 * SILICA.jkr_critical_force)


def test_a_body_whose_radii_differ_more_than_the_law_scales_is_refused():
    """A pair's a0 and δ_c are scaled from the largest pair's (jkr.jkr_size_ratios), exact
    for radii within a factor 1/MIN_RADIUS_RATIO = 1000: beyond it the Simulation refuses
    the law, naming it and the radii; the seed's law takes any spread."""
    from adem.model import jkr_wada

    def pair(ratio):
        r = SILICA.radius
        return colliding_pair(0.1, radii=(r, ratio * jkr_wada.MIN_RADIUS_RATIO * r), densities=SILICA.density,
                              dt=DT_JKR)

    with pytest.raises(ValueError, match=r"jkr \+ wada: the grain radii span"):
        jkr_simulation(pair(0.9), check_time_step=False)
    adem.Simulation(pair(0.9), dt=DT_JKR, threads=1, check_time_step=False)
    jkr_simulation(pair(1.1), check_time_step=False)
