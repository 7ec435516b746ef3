"""sim.state, sim.forces and sim.torques are copied from the engine only when read after a
run (Simulation, "copied only when read"): what users see is the same as with a copy after
every run, changes made between runs are still taken up, and on the CUDA engine an observer
that reads only observables() copies O(1) bytes a chunk, not O(N)."""
from __future__ import annotations

import pickle

import numpy as np
import pytest

import adem
from helpers import DT, R, colliding_pair

MOTION = ("positions", "velocities", "angular_velocities", "images")


def _pair(**kw):
    return adem.Simulation(colliding_pair(0.8, 0.3), dt=DT, threads=1, **kw)


def _assert_same(a, b):
    for name in MOTION:
        assert np.array_equal(getattr(a.state, name), getattr(b.state, name)), name
    assert np.array_equal(a.forces, b.forces) and np.array_equal(a.torques, b.torques)
    oa, ob = a.observables(), b.observables()
    assert oa.keys() == ob.keys()
    for key in oa:
        assert np.array_equal(oa[key], ob[key]), key


def test_a_run_read_at_every_chunk_and_one_never_read_end_the_same():
    read, unread = _pair(), _pair()
    seen = []
    read.attach(lambda s: seen.append(s.state.positions.copy()), every=10)
    unread.attach(lambda s: s.observables(), every=10)
    read.run(60)
    unread.run(60)
    assert len(seen) == 6 and not np.array_equal(seen[0], seen[-1])
    _assert_same(read, unread)


def test_a_state_held_across_runs_is_current_and_changes_to_it_are_taken_up():
    sim, fresh = _pair(), _pair()
    held = sim.state
    before = held.positions.copy()
    sim.run(30)
    fresh.run(30)
    assert held is sim.state and not np.array_equal(held.positions, before)
    assert np.array_equal(held.positions, fresh.state.positions)
    # a change between runs through the held State is taken up, as through sim.state
    held.velocities[0] *= 0.5
    fresh.state.velocities[0] *= 0.5
    sim.run(30)
    fresh.run(30)
    _assert_same(sim, fresh)
    untouched = _pair()
    untouched.run(60)
    assert not np.array_equal(untouched.state.positions, sim.state.positions)


def test_an_array_taken_out_before_a_run_is_current_when_the_run_returns():
    sim, fresh = _pair(), _pair()
    x, f = sim.state.positions, sim.forces
    sim.run(10)
    fresh.run(10)
    assert np.array_equal(x, fresh.state.positions) and np.array_equal(f, fresh.forces)
    assert x.flags.writeable and f.flags.writeable


def test_an_array_taken_out_before_a_run_cannot_be_written_in_an_observer_until_the_state_is_read():
    sim = _pair()
    x = sim.state.positions
    f = sim.forces
    seen = []

    def observe(s):
        with pytest.raises(ValueError, match="read-only"):
            x[0, 0] = 0.0
        with pytest.raises(ValueError, match="read-only"):
            f[0, 0] = 0.0
        assert s.state.positions is x   # reading sim.state brings the same arrays up to date
        x[0, 0] += 0.0                  # and makes them writable again
        seen.append(s.step)

    sim.attach(observe, every=5)
    sim.run(10)
    assert seen == [5, 10]


def test_external_forces_changed_while_the_state_was_not_read_are_taken_up():
    sim, read = _pair(), _pair()
    sim.run(20)
    read.run(20)
    read.state.positions  # noqa: B018 - read before the change: the eager path
    for s in (sim, read):
        s.external_force[1] = [0.0, 0.0, -1e-9]
        s.run(20)
    _assert_same(sim, read)
    assert not np.array_equal(sim.forces, _pair().forces)


def test_the_prescribed_work_is_the_same_whether_the_state_was_read_or_not():
    """observables()["work_prescribed"] reads the prescribed grains' velocities without a
    copy from the engine (it never changes them): the same bits as after a copy, a
    piston's velocity with a −0.0 component (which the engine turns into +0.0) included."""
    def piston(velocity):
        state = colliding_pair(0.0)
        state.positions[1] = state.positions[0] + [1e-9, 0.0, 2 * R - 2e-9]
        state.velocities[:] = 0.0
        state.velocities[1] = velocity
        state.prescribed[1] = True
        return adem.Simulation(state, dt=DT, threads=1)

    for velocity in ([0.0, 0.0, 0.02], [-0.0, 0.0, 0.02], [-0.0, -0.0, -0.0]):
        read, unread = piston(velocity), piston(velocity)
        works = []
        read.attach(lambda s: (s.state.velocities, works.append(s.observables()["work_prescribed"])), every=10)
        unread.attach(lambda s: works.append(s.observables()["work_prescribed"]), every=10)
        read.run(40)
        unread.run(40)
        assert np.array_equal(np.array(works[:4]), np.array(works[4:])), velocity
        assert np.signbit(works[:4]).tolist() == np.signbit(works[4:]).tolist(), velocity
        assert velocity[2] == 0.0 or works[3] != 0.0
        _assert_same(read, unread)


def test_sim_state_pickles_and_copies_as_a_plain_state():
    sim, fresh = _pair(), _pair()
    sim.run(25)
    fresh.run(25)
    for copied in (pickle.loads(pickle.dumps(sim.state)), sim.state.copy()):
        assert type(copied) is adem.State
        for name in MOTION:
            assert np.array_equal(getattr(copied, name), getattr(fresh.state, name)), name


def _lattice(cells: int) -> adem.State:
    """cells³ grains on a cubic lattice of spacing 3R in a periodic box, apart, drifting slowly."""
    spacing = 3 * R
    g = (np.arange(cells) + 0.5) * spacing
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    v = 1e-3 * np.random.default_rng(cells).normal(size=x.shape)
    box = adem.Box(cells * spacing, cells * spacing, cells * spacing, periodic=(True, True, True))
    return adem.State(x, R, box, velocities=v)


def _bytes_per_chunk(cells: int, read_state: bool) -> list:
    sim = adem.Simulation(_lattice(cells), dt=DT, backend="cuda")
    counted = []

    def observe(s):
        if read_state:
            s.state.positions  # noqa: B018
        s.observables()
        counted.append(s.engine.stats["bytes to host"])

    def observe_rebuilds(s):
        rebuilds.append(s.rebuilds)

    rebuilds = []
    sim.attach(observe, every=4)
    sim.attach(observe_rebuilds, every=4)
    sim.run(16)          # the first chunk ends the run's set-up; the chunks after it are compared
    assert len(set(rebuilds)) == 1
    return np.diff(counted).tolist()


def test_an_observer_of_observables_only_copies_o1_bytes_a_chunk_on_the_cuda_engine():
    pytest.importorskip("numba_cuda")
    small, large = _bytes_per_chunk(2, False), _bytes_per_chunk(3, False)
    assert len(small) == 3 and small == large          # the same bytes for 8 and 27 grains
    assert 0 < small[0] < 1000
    # the counter sees the state when it is read: ≥ 144 B a grain (x, v, ω, images, F, T)
    read = _bytes_per_chunk(3, True)
    assert all(r - s >= 144 * 27 for r, s in zip(read, large))
