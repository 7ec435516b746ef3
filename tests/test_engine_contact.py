"""The contact law of docs/model.md in the engine, against closed forms and against the
independent slow implementation in tests/reference.py (two-grain collisions, a cluster)."""
from __future__ import annotations

import math

import numpy as np
import pytest

import adem
from helpers import (DT, N_HAT, PAIR_BOX, R, SILICA, bonded_pair, colliding_pair, overlap, reference_of,
                     tree_aggregate)
from reference import equilibrium_overlap_brentq

F_ADH = 4.0 * math.pi * (R / 2) * 2.0 * SILICA.surface_energy  # 8π R_red γ, written out


def assert_same_motion(sim, ref, x_scale, v_scale, w_scale, rtol, where=""):
    """Engine (unwrapped) and reference positions, velocities and spins agree to rtol of
    the given scales."""
    dx = np.abs(sim.state.unwrapped_positions() - ref.x).max() / x_scale
    dv = np.abs(sim.state.velocities - ref.v).max() / v_scale
    dw = np.abs(sim.state.angular_velocities - ref.w).max() / w_scale
    assert max(dx, dv, dw) < rtol, f"{where}: engine and reference differ (x {dx:.2e}, v {dv:.2e}, ω {dw:.2e})"


# ------------------------------------------------------------------ equilibrium overlap
@pytest.mark.parametrize("radii", [(R, R), (R, 0.5 * R)])
def test_equilibrium_overlap_closed_form_solves_force_balance(radii):
    ri, rj = radii
    r_red = ri * rj / (ri + rj)
    numeric = equilibrium_overlap_brentq(SILICA, ri, rj)
    closed = adem.model.material.equilibrium_overlap(SILICA.reduced_modulus, r_red, SILICA.gamma_eff)
    assert closed == pytest.approx(numeric, rel=1e-12)
    if ri == rj:
        assert SILICA.equilibrium_overlap == pytest.approx(numeric, rel=1e-12)
        assert 0.47e-9 < numeric < 0.49e-9  # docs/model.md: about 0.48 nm
        assert SILICA.pull_off_force == pytest.approx(F_ADH, rel=1e-14)


@pytest.mark.parametrize("start", [0.3, 1.5])
@pytest.mark.parametrize("radii", [(R, R), (R, 0.8 * R)])
def test_pair_at_rest_in_contact_settles_to_equilibrium_overlap(start, radii):
    delta_eq = equilibrium_overlap_brentq(SILICA, *radii)
    sim = adem.Simulation(bonded_pair(radii=radii, overlap_=start * delta_eq), dt=DT, threads=1)
    sim.run(20_000)
    assert overlap(sim.state, 0, 1) == pytest.approx(delta_eq, rel=1e-3)
    assert sim.observables()["kinetic"] < 1e-12 * F_ADH * delta_eq


# ------------------------------------------------------------------ collisions vs reference
def _compare_collision(state, steps, lever_arm="radius", material=SILICA, check_every=1):
    sim = adem.Simulation(state, material=material, dt=DT, threads=1, lever_arm=lever_arm, friction="explicit")
    ref = reference_of(sim, material=material, lever_arm=lever_arm)
    v_scale = np.linalg.norm(state.velocities[1] - state.velocities[0])
    w_scale = max(np.abs(state.angular_velocities).max(), v_scale / R)
    assert_same_motion(sim, ref, R, v_scale, w_scale, 1e-14, "start")
    for k in range(0, steps, check_every):
        sim.run(check_every)
        ref.run(check_every)
        # 1e-9, not 1e-10: the two implementations round differently (np.dot vs a written-out
        # sum), and the normal force f_rep − f_adh of a slow bound pair is a difference of two
        # large terms; seen: up to 1.1e-10 of the speed at 0.01 m/s, ~1e-12 otherwise
        assert_same_motion(sim, ref, R, v_scale, w_scale, 1e-9, f"step {k + check_every}")
    return sim, ref


def _compare_observables(sim, ref):
    """Energies and contact count agree.  The dissipated energies are booked differently
    (the reference: the exact work of each channel's forces on the grains over their two
    half kicks; the engine: ½(G_k + G_{k−1}) · rate with the rates of the present contact
    geometry), so they agree to O(Δt²) per step: 1e-3 per channel (seen ≤ 1.1e-4)."""
    obs = sim.observables()
    e = ref.energies()
    dissipated = ref.dissipated_now()
    scale = max(e["kinetic"], sum(dissipated.values()), e["elastic"], abs(e["adhesive"]))
    for name in ("normal", "sliding", "rolling", "twisting"):
        assert obs[f"dissipated_{name}"] == pytest.approx(dissipated[name], rel=1e-3, abs=1e-6 * scale), name
    assert obs["dissipated"] == pytest.approx(sum(dissipated.values()), rel=1e-4, abs=1e-6 * scale)
    assert obs["elastic"] == pytest.approx(e["elastic"], rel=1e-8, abs=1e-10 * scale)
    assert obs["adhesive"] == pytest.approx(e["adhesive"], rel=1e-8, abs=1e-10 * scale)
    assert obs["kinetic"] == pytest.approx(e["kinetic"], rel=1e-8, abs=1e-10 * scale)
    assert obs["contacts"] == len(ref.info)


@pytest.mark.parametrize("speed", [0.01, 0.1, 0.4, 1.0, 5.0])
def test_head_on_collision_matches_reference_step_by_step(speed):
    sim, ref = _compare_collision(colliding_pair(speed), 800)
    _compare_observables(sim, ref)
    if speed <= 0.1:
        assert overlap(sim.state, 0, 1) > 0, "a slow head-on collision must stick"
    if speed >= 1.0:
        assert overlap(sim.state, 0, 1) < 0, "a fast head-on collision must bounce"


OBLIQUE = [
    # speed [m/s], impact parameter, spins [rad/s] (scaled by speed/R), radii, densities, lever
    (0.05, 0.3, 1.0, (R, R), 2000.0, "radius"),
    (0.5, 0.5, 2.0, (R, R), 2000.0, "radius"),
    (3.0, 0.7, 0.5, (R, R), 2000.0, "radius"),
    (5.0, 0.2, 3.0, (R, R), 2000.0, "radius"),
    (1.0, 0.4, 1.0, (R, 0.6 * R), (2000.0, 3000.0), "radius"),
    (1.0, 0.4, 1.0, (R, 0.6 * R), (2000.0, 3000.0), "contact"),
]


@pytest.mark.parametrize("speed, b, spin, radii, densities, lever", OBLIQUE)
def test_oblique_spinning_collision_matches_reference_step_by_step(speed, b, spin, radii, densities, lever):
    rng = np.random.default_rng(7)
    spins = spin * speed / R * rng.normal(size=(2, 3))
    state = colliding_pair(speed, b, spins=spins, radii=radii, densities=densities)
    sim, ref = _compare_collision(state, 600, lever_arm=lever, check_every=3)
    _compare_observables(sim, ref)
    obs = sim.observables()
    assert obs["dissipated_sliding"] > 0 and obs["dissipated_rolling"] > 0 and obs["dissipated_twisting"] > 0


def _sticks_engine(speed, steps=1000):
    sim = adem.Simulation(colliding_pair(speed), dt=DT, threads=1)
    sim.run(steps)
    return overlap(sim.state, 0, 1) > 0


def _sticks_reference(speed, steps=1000):
    state = colliding_pair(speed)
    ref = reference_of(state)
    ref.run(steps)
    r = ref.x[1] - ref.x[0]
    return np.linalg.norm(r) < 2 * R


def _bisect_threshold(sticks, lo, hi, iterations):
    assert sticks(lo) and not sticks(hi)
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if sticks(mid):
            lo = mid
        else:
            hi = mid
    return lo, hi


def test_sticking_threshold_speed_agrees_with_reference():
    """Head-on: below the threshold the pair stays bound, above it bounces apart (and,
    with no force at δ ≤ 0, never comes back), so the outcome after the collision is final."""
    lo_e, hi_e = _bisect_threshold(_sticks_engine, 0.2, 0.8, 9)
    lo_r, hi_r = _bisect_threshold(_sticks_reference, 0.2, 0.8, 9)
    tolerance = hi_e - lo_e
    assert tolerance < 1.2e-3
    assert abs(0.5 * (lo_e + hi_e) - 0.5 * (lo_r + hi_r)) <= tolerance
    assert 0.1 < lo_e < 1.0  # sanity: of order 0.1–1 m/s for micrometre silica


# ------------------------------------------------------------------ pull-off
def _pull(fraction, ramp_steps=20_000, hold_steps=20_000, increments=200):
    """Ramp opposite external forces ±fraction·f_adh along the bond slowly (quasi-static:
    a sudden load would overshoot), then hold them.  ``external_force`` is changed between
    run() calls (the engine takes it up at the start of a run)."""
    sim = adem.Simulation(bonded_pair(), dt=DT, threads=1)
    every = ramp_steps // increments
    for k in range(1, increments + 1):
        load = fraction * F_ADH * k / increments
        sim.external_force[0] = -load * N_HAT
        sim.external_force[1] = +load * N_HAT
        sim.run(every)
    sim.run(hold_steps)
    return sim


def test_bond_pulled_above_pull_off_force_separates():
    sim = _pull(1.1)
    assert overlap(sim.state, 0, 1) < -0.01 * R
    assert np.dot(sim.state.velocities[1] - sim.state.velocities[0], N_HAT) > 0


def test_bond_pulled_below_pull_off_force_holds_at_the_reduced_overlap():
    sim = _pull(0.9)
    # f_rep(δ) = f_adh − 0.9 f_adh:  4/3 M sqrt(R_red δ) δ = 0.1 f_adh
    m = SILICA.youngs_modulus / (2 * (1 - SILICA.poisson_ratio**2))
    expected = (0.1 * F_ADH / (4.0 / 3.0 * m * math.sqrt(R / 2))) ** (2.0 / 3.0)
    assert overlap(sim.state, 0, 1) == pytest.approx(expected, rel=1e-3)
    assert np.all(np.abs(sim.state.velocities) < 1e-6)


# ------------------------------------------------------------------ one force evaluation
def test_forces_of_a_random_cluster_across_the_periodic_corner_match_reference():
    """Compressed and stretched bonds, mixed sliding/rolling/twisting regimes, unequal radii,
    a few immobile grains, all straddling the corner of the periodic box."""
    rng = np.random.default_rng(11)
    box = adem.Box(6 * 2 * R, 7 * 2 * R)
    n = 16
    x = tree_aggregate(n, rng, center=(0.0, 0.0, 0.0))
    delta_eq = SILICA.equilibrium_overlap
    x += rng.uniform(-0.5, 0.5, size=x.shape) * delta_eq
    radii = R + rng.uniform(-0.5, 1.0, n) * delta_eq
    immobile = np.zeros(n, bool)
    immobile[[2, 5, 9]] = True
    v = rng.normal(size=(n, 3)) * rng.choice([0.01, 1.0], size=(n, 1))
    w = rng.normal(size=(n, 3)) * rng.choice([1e3, 1e6], size=(n, 1))
    state = adem.State(x, radii, box, velocities=v, angular_velocities=w, immobile=immobile)
    ref = reference_of(state)  # from the unwrapped, unshifted input
    sim = adem.Simulation(state, dt=DT, threads=2, friction="explicit")
    assert len(ref.info) >= 10
    np.testing.assert_allclose(sim.forces, ref.F, rtol=0, atol=1e-9 * F_ADH)
    np.testing.assert_allclose(sim.torques, ref.T, rtol=0, atol=1e-9 * F_ADH * R)
    obs = sim.observables()
    e = ref.energies()
    assert obs["contacts"] == len(ref.info)
    assert obs["elastic"] == pytest.approx(e["elastic"], rel=1e-10)
    assert obs["adhesive"] == pytest.approx(e["adhesive"], rel=1e-10)
    assert obs["max_overlap"] == pytest.approx(max(c["delta"] for c in ref.info), rel=1e-10)
    # the wall force is the reaction of the mobile grains on the immobile ones
    wall = np.zeros(3)
    for c in ref.info:
        if ref.immobile[c["i"]]:
            wall += c["F_i"]
        elif ref.immobile[c["j"]]:
            wall -= c["F_i"]
    np.testing.assert_allclose(obs["wall_force"], wall, rtol=0, atol=1e-9 * F_ADH)


def test_immobile_grains_at_rest_do_not_move_and_pairs_of_them_do_not_interact():
    """Two immobile grains overlapping far beyond max_initial_overlap are no contact; a
    spin given to an immobile grain is dropped."""
    box = PAIR_BOX
    c = np.array([box.lx / 2, box.ly / 2, 0.0])
    x = np.array([c, c + [1.5 * R, 0, 0], c + [0, 0, 2 * R - 2 * SILICA.equilibrium_overlap]])
    state = adem.State(x, R, box, immobile=[True, True, False], velocities=[[0, 0, 0], [0, 0, 0], [0, 0, -0.1]],
                       angular_velocities=[[1e3, 0, 0], [0, 0, 0], [0, 0, 0]])
    sim = adem.Simulation(state, dt=DT, threads=1)
    assert sim.observables()["contacts"] == 1
    x0 = sim.state.positions[:2].copy()
    sim.run(2000)
    assert np.array_equal(sim.state.positions[:2], x0)
    assert np.all(sim.state.velocities[:2] == 0) and np.all(sim.state.angular_velocities[:2] == 0)
    # Newton's third law through the wall force observable
    np.testing.assert_allclose(sim.observables()["wall_force"], -sim.forces[2], rtol=1e-12, atol=1e-25)


def test_compiled_kernels_use_the_present_source_of_the_contact_law():
    """Numba caches the kernels of engine/cpu/kernels.py (cache=True) under a key of kernels.py's own
    source: an edit of model/contact.py alone is NOT seen by them (the contact functions
    are inlined), and the engine silently keeps the old physics until kernels.py changes or
    its __pycache__ is removed.  This compares the engine's forces with the contact law
    called from Python (its helpers compiled from the present contact.py)."""
    import inspect

    from adem.model import contact
    from adem.model.layout import N_MEMORY

    rng = np.random.default_rng(5)
    names = list(inspect.signature(contact.pair_interaction).parameters)
    assert names == ["dx", "dy", "dz", "ri", "rj", "vix", "viy", "viz", "vjx", "vjy", "vjz",
                     "wix", "wiy", "wiz", "wjx", "wjy", "wjz", "p", "memory", "history", "load_i", "load_j", "dt"]
    for _ in range(3):
        v = rng.normal(size=(2, 3)) * 0.5
        w = rng.normal(size=(2, 3)) * 3e5
        state = bonded_pair(direction=rng.normal(size=3), radii=(R, 0.8 * R), overlap_=rng.uniform(0.2, 3) * 4.8e-10,
                            velocities=v, angular_velocities=w)
        sim = adem.Simulation(state, dt=DT, threads=1, friction="explicit")
        d = state.positions[1] - state.positions[0]
        args = [*d, *state.radii, *v[0], *v[1], *w[0], *w[1], sim.params]
        args += [(0.0,) * N_MEMORY, (), 0.0, 0.0, 0.0]  # fresh memory, no history; explicit friction
        out = contact.pair_interaction(*args)
        force = np.array([out.force_x, out.force_y, out.force_z])
        torque_i = np.array([out.torque_i_x, out.torque_i_y, out.torque_i_z])
        torque_j = np.array([out.torque_j_x, out.torque_j_y, out.torque_j_z])
        scale_t = max(np.abs(torque_i).max(), np.abs(torque_j).max())
        np.testing.assert_allclose(sim.forces[0], force, rtol=0, atol=1e-12 * np.abs(force).max())
        np.testing.assert_allclose(sim.torques[0], torque_i, rtol=0, atol=1e-12 * scale_t)
        np.testing.assert_allclose(sim.torques[1], torque_j, rtol=0, atol=1e-12 * scale_t)


def test_the_cpu_kernels_cache_is_dropped_when_an_inlined_file_changes(tmp_path):
    """The CPU kernels inline the contact laws and the box frame's offsets, which Numba's
    cache key does not see: their cache files go whenever one of those files changes."""
    import os

    from adem.engine import frame
    from adem.engine.cpu import kernels
    from adem.model import contact, law

    sources = kernels.inlined_sources()
    assert {os.path.abspath(frame.__file__), os.path.abspath(contact.__file__),
            os.path.abspath(law.__file__)} <= {os.path.abspath(s) for s in sources}
    inlined = [tmp_path / "a.py", tmp_path / "b.py"]
    for path in inlined:
        path.write_text("X = 1\n")
    cache = tmp_path / "cache"
    stale = cache / "sub" / "kernels.advance-1.py312.nbi"
    other = cache / "neighbors.build-1.py312.nbi"

    def cached():
        stale.parent.mkdir(parents=True, exist_ok=True)
        stale.write_text("")
        other.write_text("")

    kernels.drop_stale_cache(inlined, str(cache))     # first call: no digest yet
    cached()
    kernels.drop_stale_cache(inlined, str(cache))
    assert stale.exists()                             # nothing changed: kept
    inlined[1].write_text("X = 2\n")
    kernels.drop_stale_cache(inlined, str(cache))
    assert not stale.exists() and other.exists()      # b.py changed: the kernels' files dropped
