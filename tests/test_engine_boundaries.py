"""Boundaries per axis (adem.Box(..., periodic=(px, py, pz))): open boxes whose cell grid
follows the grains, free bodies that conserve momentum in them, and a box periodic in z
(cuda backend; the cpu backend refuses it by name)."""
from __future__ import annotations

import numpy as np
import pytest

import adem
from helpers import DT, PAIR_BOX, R, angular_momentum, colliding_pair, tree_aggregate

OPEN = adem.Box(None, None, periodic=(False, False, False))


def _spins(speed, seed=2):
    return speed / R * np.random.default_rng(seed).normal(size=(2, 3))


def _in(box, state):
    return adem.State(state.positions, state.radii, box, velocities=state.velocities,
                      angular_velocities=state.angular_velocities, densities=state.densities)


def test_box_flags_lengths_and_bad_input():
    assert adem.Box(1e-5, 2e-5).periodic == (True, True, False)
    np.testing.assert_array_equal(adem.Box(1e-5, 2e-5, 3e-5, periodic=(True, False, True)).lengths, [1e-5, 0, 3e-5])
    with pytest.raises(ValueError, match="Box.lx must be given for a periodic axis"):
        adem.Box(None, 1e-5)
    with pytest.raises(ValueError, match="three flags"):
        adem.Box(1e-5, 1e-5, periodic=(True, True))
    with pytest.raises(ValueError, match="area needs both"):
        OPEN.area  # noqa: B018
    s = adem.State(np.zeros((1, 3)), R, OPEN)
    assert adem.State.from_arrays(s.arrays()).box == OPEN


@pytest.mark.parametrize("backend", ["cpu", "cuda"])
def test_oblique_collision_in_an_open_box_is_the_one_in_a_periodic_box(backend):
    """Away from the boundaries the box does not matter: the same pair collides bit for
    bit the same in an open box as in the periodic one (one pair either way)."""
    if backend == "cuda":
        pytest.importorskip("numba_cuda")
    state = colliding_pair(0.8, 0.5, spins=_spins(0.8))
    kw = {"threads": 1} if backend == "cpu" else {}
    periodic = adem.Simulation(state.copy(), dt=DT, backend=backend, **kw)
    open_ = adem.Simulation(_in(OPEN, state), dt=DT, backend=backend, **kw)
    periodic.run(300)
    open_.run(300)
    for name in ("positions", "velocities", "angular_velocities"):
        np.testing.assert_array_equal(getattr(open_.state, name), getattr(periodic.state, name))
    assert open_.observables()["dissipated"] == periodic.observables()["dissipated"] > 0


def test_grains_flying_apart_in_an_open_box_keep_fine_cells_and_cost_only_their_own():
    """Grains metres apart along all axes: the cells keep their size (2 R_max + skin), only
    the occupied ones are kept (at most one per grain), and a body's pairs are the same
    with far grains around it as without them."""
    from adem.engine.cpu.neighbors import _bin, _grid, build_pairs

    rng = np.random.default_rng(1)
    x = rng.uniform(-1.0, 1.0, size=(500, 3))   # metres apart: far more than a cell each
    open_axes = np.zeros(3, np.uint8), np.zeros(3)
    counts, origin, size = _grid(x, np.full(500, R), open_axes[1], open_axes[0], 0.1 * R)
    assert np.all(size < 2.1 * R * 1.001) and np.all(size >= 2.1 * R)
    _, keys, start, _ = _bin(x, open_axes[1], open_axes[0], counts, origin, size)
    assert 0 < len(keys) <= 500 and len(start) == len(keys) + 1
    sim = adem.Simulation(adem.State(x, R, OPEN), dt=DT, threads=1)
    sim.run(10)
    assert sim.observables()["contacts"] == 0
    body = tree_aggregate(30, rng)
    alone = build_pairs(body, np.full(30, R), np.zeros(30, bool), open_axes[1], open_axes[0], 0.1 * R)
    with_far = build_pairs(np.concatenate([body, x]), np.full(530, R), np.zeros(530, bool), open_axes[1],
                           open_axes[0], 0.1 * R)
    assert {(i, j) for i, j in zip(*alone[:2])} == {(i, j) for i, j in zip(*with_far[:2])}


@pytest.mark.parametrize("backend", ["cpu", "cuda"])
def test_free_colliding_clusters_in_an_open_box_conserve_linear_and_angular_momentum(backend):
    if backend == "cuda":
        pytest.importorskip("numba_cuda")
    rng = np.random.default_rng(4)
    n = 6 if backend == "cuda" else 10
    a = tree_aggregate(n, rng, center=(-3 * R, 0.0, 0.0))
    b = tree_aggregate(n, rng, center=(9 * R, 0.5 * R, 0.3 * R))
    while np.linalg.norm(a[:, None] - b[None], axis=-1).min() > 2.002 * R:  # close the gap
        b[:, 0] -= 0.001 * R
    x = np.vstack([a, b])
    v = np.vstack([np.tile([0.8, 0.1, 0.0], (n, 1)), np.tile([-0.8, 0.0, 0.1], (n, 1))])
    w = 1e5 * rng.normal(size=(2 * n, 3))
    state = adem.State(x, R, OPEN, velocities=v, angular_velocities=w)
    kw = {"threads": 1} if backend == "cpu" else {}
    sim = adem.Simulation(state, dt=DT, backend=backend, lever_arm="contact", **kw)
    m = sim.state.masses[:, None]
    p0 = np.sum(m * sim.state.velocities, axis=0)
    l0 = angular_momentum(sim.state, 0.0)
    p_scale = np.sum(m * np.abs(sim.state.velocities))
    l_scale = (np.sum(np.linalg.norm(np.cross(x, m * v), axis=1))
               + np.sum(sim.state.moments_of_inertia * np.linalg.norm(w, axis=1)))
    contacts0 = most = sim.observables()["contacts"]
    for _ in range(3 if backend == "cuda" else 10):
        sim.run(100)
        assert np.abs(np.sum(m * sim.state.velocities, axis=0) - p0).max() < 1e-13 * p_scale
        assert np.abs(angular_momentum(sim.state, 0.0) - l0).max() < 1e-13 * l_scale
        most = max(most, sim.observables()["contacts"])
    assert most > contacts0, "the clusters should have collided"
    assert np.all(sim.state.images == 0)


@pytest.mark.parametrize("backend", ["cpu", "cuda"])
def test_pair_across_a_periodic_z_boundary_collides_as_inside_the_box(backend):
    """Box periodic in x, y and z: the same collision centred in the box (open z, cpu: the
    reference) and centred on the z boundary agree after the shift, with the images
    counting the z crossings."""
    if backend == "cuda":
        pytest.importorskip("numba_cuda")
    speed = 0.8
    box = adem.Box(PAIR_BOX.lx, PAIR_BOX.ly, PAIR_BOX.lx, periodic=(True, True, True))
    inside = colliding_pair(speed, 0.4, spins=_spins(speed), center=(box.lx / 2, box.ly / 2, box.lz / 2))
    reference = adem.Simulation(inside.copy(), dt=DT, threads=1)
    reference.run(250)
    shift = np.array([0.0, 0.0, box.lz / 2])
    moved = inside.copy()
    moved.positions[:] -= shift
    gpu = adem.Simulation(_in(box, moved), dt=DT, backend=backend)
    gpu.run(250)
    assert np.any(gpu.state.images[:, 2] != 0) or np.any(gpu.state.positions[:, 2] > box.lz / 2)
    np.testing.assert_allclose(gpu.state.unwrapped_positions() + shift, reference.state.unwrapped_positions(),
                               rtol=0, atol=1e-12 * box.lz)
    np.testing.assert_allclose(gpu.state.velocities, reference.state.velocities, rtol=0,
                               atol=1e-9 * speed)
    assert gpu.observables()["dissipated"] == pytest.approx(reference.observables()["dissipated"], rel=1e-9)
