"""A body at rest stays at rest, runs are reproducible bit for bit (also through a
checkpoint), bad input is refused by name, and an unstable run stops cleanly."""
from __future__ import annotations

import math

import numpy as np
import pytest

import adem
from adem.engine.cpu import kernels
from helpers import DT, PAIR_BOX, R, SILICA, bonded_pair, colliding_pair, impact_setup, tree_aggregate


# ------------------------------------------------------------------ rest
@pytest.mark.parametrize("seed", [0, 3])
def test_force_free_tree_aggregate_does_not_self_heat(seed):
    """Every bond at δ_eq, no loops, no velocity: 1e5 steps later the kinetic energy is
    still at the round-off floor (seed 3 has a grain with 5 bonds)."""
    box = adem.Box(16 * 2 * R, 16 * 2 * R)
    x = tree_aggregate(20, np.random.default_rng(seed), center=(box.lx / 2, box.ly / 2, 0.0))
    sim = adem.Simulation(adem.State(x, R, box), dt=DT, threads=1)
    x0 = sim.state.positions.copy()
    assert sim.observables()["contacts"] == 19
    for _ in range(5):
        sim.run(20_000)
        assert sim.observables()["kinetic"] < 1e-30
    assert np.abs(sim.state.positions - x0).max() < 1e-6 * SILICA.equilibrium_overlap
    assert sim.observables()["contacts"] == 19


# ------------------------------------------------------------------ reproducibility
def _impact_sim(threads=2):
    sim = adem.Simulation(impact_setup(25, np.random.default_rng(8), 0.7), dt=DT, threads=threads)
    return sim


def _assert_bitwise(a, b):
    for name in ("positions", "velocities", "angular_velocities", "images"):
        assert np.array_equal(getattr(a.state, name), getattr(b.state, name)), name
    assert np.array_equal(a.forces, b.forces) and np.array_equal(a.torques, b.torques)
    oa, ob = a.observables(), b.observables()
    for key in oa:
        assert np.array_equal(oa[key], ob[key]), key


def test_same_input_and_thread_count_give_bitwise_identical_runs():
    a = _impact_sim()
    b = _impact_sim()
    a.run(600)
    b.run(600)
    assert a.observables()["dissipated"] > 0.01 * 25 * 0.5 * SILICA.mass * 0.7**2  # it hit the wall
    _assert_bitwise(a, b)


def test_checkpoint_restart_continues_bitwise_identically(tmp_path):
    straight = _impact_sim()
    straight.run(600)
    interrupted = _impact_sim()
    interrupted.run(250)
    path = tmp_path / "mid.h5"
    interrupted.save(path)
    resumed = adem.Simulation.load(path)
    assert resumed.step == 250 and resumed.engine.n_chunks == interrupted.engine.n_chunks
    resumed.run(350)
    _assert_bitwise(straight, resumed)
    # and the interrupted run itself goes on unchanged after saving
    interrupted.run(350)
    _assert_bitwise(straight, interrupted)
    # on fewer threads the saved work-chunk count is kept (it never depended on the threads), and the bits
    single = adem.Simulation.load(path, threads=1)
    assert single.engine.n_chunks == interrupted.engine.n_chunks
    single.run(350)
    _assert_bitwise(straight, single)


def test_run_in_pieces_equals_one_run():
    a = _impact_sim(threads=1)
    b = _impact_sim(threads=1)
    a.run(2000)
    for piece in (1, 7, 500, 992, 500):
        b.run(piece)
    _assert_bitwise(a, b)


# ------------------------------------------------------------------ bad input
@pytest.mark.parametrize("field, value", [
    ("radius", -1e-6), ("radius", 0.0), ("radius", math.nan), ("density", -1.0), ("youngs_modulus", 0.0),
    ("poisson_ratio", 0.5), ("poisson_ratio", -1.0), ("poisson_ratio", 0.7), ("poisson_ratio", math.nan),
    ("surface_energy", -0.01), ("damping_time", -1e-9), ("rolling_length", math.inf),
    ("sliding_damping", -1.0),
])
def test_bad_material_parameter_is_refused_by_name(field, value):
    with pytest.raises(ValueError, match=field):
        adem.Material.silica(**{field: value})


@pytest.mark.parametrize("dt", [0.0, -5e-11, math.nan, math.inf])
def test_bad_time_step_is_refused_by_name(dt):
    with pytest.raises(ValueError, match="dt"):
        adem.Simulation(bonded_pair(), dt=dt)


def test_negative_grain_radius_is_refused_by_name():
    with pytest.raises(ValueError, match="radii"):
        adem.State(np.zeros((2, 3)) + [[0, 0, 0], [3 * R, 0, 0]], [R, -R], PAIR_BOX)


@pytest.mark.parametrize("name", ["positions", "velocities", "angular_velocities"])
def test_nan_coordinates_are_refused_by_name(name):
    arrays = dict(positions=np.array([[1, 1, 0], [4, 1, 0.0]]) * R, velocities=np.zeros((2, 3)),
                  angular_velocities=np.zeros((2, 3)))
    arrays[name][1, 2] = math.nan
    with pytest.raises(ValueError, match=f"{name}.*grain index 1"):
        adem.State(arrays["positions"], R, PAIR_BOX, velocities=arrays["velocities"],
                   angular_velocities=arrays["angular_velocities"])


def test_grains_overlapping_beyond_max_initial_overlap_are_refused():
    fine = bonded_pair(overlap_=0.009 * R)
    adem.Simulation(fine, dt=DT)
    with pytest.raises(ValueError, match="overlap.*max_initial_overlap"):
        adem.Simulation(bonded_pair(overlap_=0.011 * R), dt=DT)
    adem.Simulation(bonded_pair(overlap_=0.011 * R), dt=DT, max_initial_overlap=0.02)


def test_box_too_small_for_the_neighbour_list_is_refused_by_name():
    box = adem.Box(4 * R, 10 * R)
    with pytest.raises(ValueError, match="lx"):
        adem.Simulation(adem.State([[R, R, 0], [R, 4 * R, 0]], R, box), dt=DT)


# ------------------------------------------------------------------ instability
def _assert_clean_stop(sim, before, message):
    assert "unstable" in message and "dt" in message
    for name in ("positions", "velocities", "angular_velocities"):
        arr = getattr(sim.state, name)
        assert np.all(np.isfinite(arr)), name
        assert np.array_equal(arr, before[name]), f"{name} is not the last good state"
    assert np.all(np.isfinite(sim.forces))


def _state_copy(sim):
    return {name: getattr(sim.state, name).copy() for name in ("positions", "velocities", "angular_velocities")}


def test_huge_time_step_raises_simulation_unstable_and_keeps_the_last_good_state():
    """dt = 100 ns (2000x the default): grains approaching at 10 m/s jump 1.3 R per step,
    straight into a 0.66 R overlap."""
    dt = 1e-7
    sim = adem.Simulation(colliding_pair(10.0, approach_steps=10.5, dt=dt), dt=dt, threads=1,
                          check_time_step=False)  # past the set-up check: the run-time guard is under test
    sim.run(5)
    before = _state_copy(sim)
    with pytest.raises(adem.SimulationUnstable) as info:
        sim.run(1000, check_every=1000)
    _assert_clean_stop(sim, before, str(info.value))
    assert sim.step == 5
    assert "step 11 " in str(info.value) and "restored to step 5" in str(info.value)


def test_a_run_restored_after_an_instability_goes_on_as_if_it_had_never_failed():
    """The impact squeezes a contact past 0.002 R between steps 450 and 500: that run stops,
    and from the restored step 450 the simulation (state, pair memory, energy books) goes
    on bit for bit like one that never went past it."""
    failing = adem.Simulation(impact_setup(25, np.random.default_rng(8), 0.7), dt=DT, threads=2, max_overlap=0.002)
    clean = adem.Simulation(impact_setup(25, np.random.default_rng(8), 0.7), dt=DT, threads=2, max_overlap=0.002)
    failing.run(450)
    clean.run(450)
    with pytest.raises(adem.SimulationUnstable) as info:
        failing.run(100)
    assert failing.step == 450
    failed_at = int(str(info.value).split("at step ")[1].split()[0])
    assert 460 < failed_at <= 500
    failing.run(failed_at - 451)
    clean.run(failed_at - 451)
    assert failing.observables()["dissipated"] > 1e-20  # the contacts' memory was in use
    _assert_bitwise(failing, clean)


@pytest.mark.parametrize("speed, max_overlap", [(1000.0, 0.2), (3000.0, 0.5)])
def test_grains_shot_at_each_other_raise_simulation_unstable(speed, max_overlap):
    """At 1000 m/s Hertz + damping stop the pair at δ ≈ 0.45 R (< the default limit 0.5 R,
    so that run goes through); with a 0.2 R limit, or at 3000 m/s, the run stops."""
    sim = adem.Simulation(colliding_pair(speed, approach_steps=3.5), dt=DT, threads=1, max_overlap=max_overlap)
    sim.run(2)
    before = _state_copy(sim)
    with pytest.raises(adem.SimulationUnstable) as info:
        sim.run(100, check_every=50)
    _assert_clean_stop(sim, before, str(info.value))
    assert sim.step == 2


def test_energy_gaining_integration_at_too_large_a_time_step_is_refused():
    """dt = 5 ns, beyond the Verlet limit 2/ω of a bond at δ_eq (~3 ns), would let a 0.1 m/s
    collision leave with 5000x its kinetic energy: refused when the simulation is set up."""
    dt = 5e-9
    with pytest.raises(ValueError, match="dt = 5e-09 s is too large"):
        sim = adem.Simulation(colliding_pair(0.1, dt=dt), dt=dt, threads=1)
        k0 = sim.observables()["kinetic"]
        sim.run(5000)
        assert sim.observables()["kinetic"] < 2 * k0  # reached only if nothing was raised


def _rechunked(sim, n_chunks):
    """The simulation with its pairs split into ``n_chunks`` work chunks (an engine
    internal: normally one per thread), so that chunks are shorter than a pair's span."""
    engine = sim.engine
    engine.n_chunks = n_chunks
    engine._chunk_acc = np.zeros((n_chunks, kernels._N_CHUNK_ACC))
    engine._scratch = kernels.scratch_buffer(n_chunks)
    engine._counts = np.zeros((n_chunks, 2), dtype=np.int64)
    engine._chunk_pairs()
    return sim


@pytest.mark.parametrize("n_chunks", [2, 5, 13])
def test_many_short_work_chunks_give_the_one_chunk_trajectory(n_chunks):
    """With 13 chunks of ~4 grains a pair reaches over several chunks (its force goes to a
    halo, its partner is drifted by a chunk further on): the run through the wall impact,
    with its rebuilds, still follows the one-chunk run to round-off."""
    one = adem.Simulation(impact_setup(25, np.random.default_rng(8), 0.7), dt=DT, threads=1)
    many = _rechunked(adem.Simulation(impact_setup(25, np.random.default_rng(8), 0.7), dt=DT, threads=1), n_chunks)
    assert np.any(many.engine._reached > many.engine._owner_end) or n_chunks == 2  # a chunk's pairs reach past the next chunk
    one.run(1500)
    many.run(1500)
    assert many.rebuilds == one.rebuilds > 1
    scale = np.abs(one.state.positions).max()
    assert np.abs(many.state.positions - one.state.positions).max() < 1e-12 * scale
    v_scale = np.abs(one.state.velocities).max()
    assert np.abs(many.state.velocities - one.state.velocities).max() < 1e-9 * v_scale
    assert math.isclose(many.observables()["dissipated"], one.observables()["dissipated"], rel_tol=1e-9)
