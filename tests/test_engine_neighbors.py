"""Periodic boundaries, image counters and the Verlet list: none of them may change the
physics (docs/model.md, "Neighbour list and skin")."""
from __future__ import annotations

import h5py
import numba
import numpy as np
import pytest

import adem
import adem.build
from helpers import DT, PAIR_BOX, R, bonded_pair, colliding_pair, impact_setup


def _spins(speed, seed=2):
    return speed / R * np.random.default_rng(seed).normal(size=(2, 3))


@pytest.mark.parametrize("corner", [(0.5, 0.0), (0.0, 0.5), (0.0, 0.0)])
def test_pair_straddling_the_periodic_boundary_collides_as_inside_the_box(corner):
    """The same oblique, spinning collision centred in the box and centred on a periodic
    boundary (x, y, or the corner): the unwrapped trajectories agree after the shift."""
    box = PAIR_BOX
    speed = 0.8
    inside = colliding_pair(speed, 0.4, spins=_spins(speed))
    shift = np.array([corner[0] * box.lx - box.lx / 2, corner[1] * box.ly - box.ly / 2, 0.0])
    outside = colliding_pair(speed, 0.4, spins=_spins(speed), center=inside.positions.mean(axis=0) + shift)
    a = adem.Simulation(inside, dt=DT, threads=1)
    b = adem.Simulation(outside, dt=DT, threads=1)
    assert np.any(b.state.images != 0), "one grain must start across the boundary"
    for _ in range(6):
        a.run(100)
        b.run(100)
        dx = np.abs(b.state.unwrapped_positions() - shift - a.state.unwrapped_positions()).max()
        # the coordinates differ in magnitude, so their rounding differs: 1e-9, not bitwise
        assert dx < 1e-9 * R
        np.testing.assert_allclose(b.state.velocities, a.state.velocities, rtol=0, atol=1e-9 * speed)
        np.testing.assert_allclose(b.state.angular_velocities, a.state.angular_velocities, rtol=0,
                                   atol=1e-9 * speed / R)
    assert a.observables()["dissipated"] > 0
    assert b.observables()["dissipated"] == pytest.approx(a.observables()["dissipated"], rel=1e-8)


def test_periodic_pair_saves_its_shift_in_metres_and_resumes_bitwise(tmp_path):
    """The pair list keeps a pair's periodic shift as an int8 multiple of the box; the
    checkpoint stores it in metres (its format before) and a resumed run continues bit for
    bit."""
    box = PAIR_BOX
    speed = 0.8
    inside = colliding_pair(speed, 0.4, spins=_spins(speed))
    corner = inside.positions.mean(axis=0) - np.array([box.lx / 2, box.ly / 2, 0.0])
    straight = adem.Simulation(colliding_pair(speed, 0.4, spins=_spins(speed), center=corner), dt=DT, threads=1)
    resumed_from = adem.Simulation(colliding_pair(speed, 0.4, spins=_spins(speed), center=corner), dt=DT, threads=1)
    straight.run(300)
    resumed_from.run(120)
    pi, pj, sx, sy, _ = resumed_from.engine._pairs
    assert pi.dtype == pj.dtype == np.int32 and sx.dtype == sy.dtype == np.int8
    assert sx[0] != 0 and sy[0] != 0, "the pair must straddle the corner of the box"
    path = tmp_path / "periodic.h5"
    resumed_from.save(path)
    with h5py.File(path) as h:
        assert h["sim/shift_x"][0] == sx[0] * box.lx and h["sim/shift_y"][0] == sy[0] * box.ly
    resumed = adem.Simulation.load(path)
    for got, want in zip(resumed.engine._pairs, resumed_from.engine._pairs):
        np.testing.assert_array_equal(got, want)
        assert got.dtype == want.dtype
    resumed.run(180)
    assert np.array_equal(resumed.state.positions, straight.state.positions)
    assert np.array_equal(resumed.state.velocities, straight.state.velocities)
    assert np.array_equal(resumed.state.angular_velocities, straight.state.angular_velocities)


def test_unwrapped_positions_of_a_drifting_bond_are_continuous_across_boundaries():
    """A bond at δ_eq drifting diagonally through a small box crosses the boundaries many
    times: positions stay near [0, L) (wrapped at every list rebuild), the image counters
    count the crossings, and positions + images·L is the straight line x0 + v t."""
    box = adem.Box(5 * R, 5 * R)  # just wider than 2 (2R + skin)
    velocity = np.array([6.0, -4.0, 0.5])
    state = bonded_pair(box=box, center=(box.lx / 2, box.ly / 2, 0.0), velocities=[velocity, velocity])
    sim = adem.Simulation(state, dt=DT, threads=1)
    x0 = sim.state.unwrapped_positions()
    previous = x0.copy()
    every = 100
    for k in range(1, 301):
        sim.run(every)
        x = sim.state.unwrapped_positions()
        step = x - previous
        np.testing.assert_allclose(step, np.tile(velocity * every * DT, (2, 1)), rtol=0, atol=1e-9 * R)
        previous = x
        lo, hi = -0.5 * sim.skin, np.array([box.lx, box.ly]) + 0.5 * sim.skin
        assert np.all(sim.state.positions[:, :2] >= lo) and np.all(sim.state.positions[:, :2] < hi)
    t = sim.time
    np.testing.assert_allclose(sim.state.unwrapped_positions(), x0 + velocity * t, rtol=0, atol=1e-8 * R)
    expected_images = np.floor((x0[:, :2] + velocity[:2] * t) / [box.lx, box.ly])
    assert np.all(np.abs(sim.state.images[:, :2] - expected_images) <= 1) and np.all(sim.state.images[:, 2] == 0)
    assert np.all(np.abs(sim.state.images[:, 0]) >= 2) and np.all(np.abs(sim.state.images[:, 1]) >= 1)
    assert sim.observables()["contacts"] == 1


def _impact(seed=5, steps=2000, **kw):
    sim = adem.Simulation(impact_setup(20, np.random.default_rng(seed), 1.0), dt=DT, threads=1, **kw)
    sim.run(steps)
    assert np.linalg.norm(sim.observables()["wall_force"]) > 0 or sim.observables()["dissipated_normal"] > 0
    return sim


def test_trajectory_does_not_depend_on_the_skin_or_the_rebuild_frequency():
    """Skin 0.05 R, 0.1 R (default), 0.5 R and a rebuild at every step give the same impact
    of a 20-grain tree on a grain wall, to 1e-12.  (A skin that changes the cell grid, here
    0.5 R, changes the order in which a grain's contact forces are summed; that round-off
    difference grows through the impact, to ~5e-13 of the speed after 2000 steps and 1e-12
    after 3000, so the comparison stops at 2000 steps.)"""
    base = _impact()
    assert base.rebuilds > 1
    for kw in (dict(skin=0.05 * R), dict(skin=0.5 * R), dict(rebuild_every_step=True)):
        other = _impact(**kw)
        dx = np.abs(other.state.unwrapped_positions() - base.state.unwrapped_positions()).max()
        dv = np.abs(other.state.velocities - base.state.velocities).max()
        dw = np.abs(other.state.angular_velocities - base.state.angular_velocities).max()
        assert dx < 1e-12 * R and dv < 1e-12 * 1.0 and dw < 1e-12 * 1.0 / R, kw
        assert other.observables()["contacts"] == base.observables()["contacts"]
        assert other.observables()["dissipated"] == pytest.approx(base.observables()["dissipated"], rel=1e-12)
    assert _impact(rebuild_every_step=True, steps=100).rebuilds > 100


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="needs two Numba threads")
def test_two_work_chunks_with_halo_buffers_give_the_one_chunk_trajectory():
    """Chunk 1 writes forces on grains past its range into a halo buffer that the per-grain
    pass adds: the trajectory must be the single-chunk one up to summation order."""
    body = adem.build.porous_cuboid(40, 12, 0.2, seed=11).state
    body.positions[:, 2] += 1.01 * R
    state = adem.State.concatenate([body, adem.build.grain_wall(body.box)])
    state.velocities[~state.immobile] = (0.0, 0.0, -0.5)
    one = adem.Simulation(state.copy(), dt=DT, threads=1)
    two = adem.Simulation(state.copy(), dt=DT, threads=2)
    two.engine.set_chunks(2)  # the body is small enough for one chunk of its own (kernels.chunk_count)
    assert two.engine._halo_f.shape[1] > 0  # the halo path is exercised
    one.run(3000)
    two.run(3000)
    scale = np.abs(one.state.positions).max()
    assert np.abs(one.state.positions - two.state.positions).max() < 1e-12 * scale
    vscale = np.abs(one.state.velocities).max()
    assert np.abs(one.state.velocities - two.state.velocities).max() < 1e-9 * vscale
    assert two.observables()["contacts"] == one.observables()["contacts"] > 100


def test_grid_into_bounds_the_open_cells_and_still_covers_the_grains_range():
    """engine/geometry.grid_into (both engines' grid): at full resolution the cells are
    2 R_max + skin; with a bound of cells a grain their counts are halved until the
    product fits, the cells still at least that size and covering [lo, hi]; a range of
    1e30 cells does not overflow."""
    from adem.engine.geometry import grid_into

    lo, hi = np.zeros(3), np.array([1e3, 1e3, 10.0])
    counts, origin, size = np.zeros(3, np.int64), np.zeros(3), np.zeros(3)
    closed = np.zeros(3, np.uint8)
    grid_into(np.zeros(3), closed, lo, hi, 10, 1.0, 2 ** 62 // 10, counts, origin, size)
    assert list(counts) == [1000, 1000, 10]
    grid_into(np.zeros(3), closed, lo, hi, 10, 1.0, 2, counts, origin, size)  # at most 2 · 10 + 1 cells
    assert np.prod(counts) <= 21 and np.all(size >= 1.0) and np.all(counts * size >= hi - lo)
    assert list(origin) == [0.0, 0.0, 0.0]
    grid_into(np.zeros(3), closed, lo, np.array([1e30, 1e30, 1e30]), 10, 1.0, 2 ** 62 // 10, counts, origin, size)
    assert np.all(counts >= 1) and np.prod(counts.astype(float)) <= 2 ** 62
