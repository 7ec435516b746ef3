"""What the CUDA engine launches, on Numba's CUDA simulator: every launch's argument types
are those benchmarks/cuda_compile.py compiles (kernels.SIGNATURES), every kernel there is
launched, a batch of steps is one launch (kernels.steps, persistent) or three a step, and
the two ways give the same bits; the rebuilds' device prefix sum; the device's cell order
handed back in the user's."""
from __future__ import annotations

import numba
import numpy as np
from numba import cuda
import pytest

import adem
from helpers import DT, colliding_pair

pytest.importorskip("numba_cuda")
from adem.engine.base import OK  # noqa: E402
from adem.engine.cuda import kernels  # noqa: E402
from adem.engine.cuda.engine import BATCH, CudaEngine  # noqa: E402


def _run(persistent, monkeypatch, seen):
    go = CudaEngine._go

    def recorded(self, kernel, shape, *args):
        seen.append((kernel.__name__, tuple(numba.typeof(a) for a in args)))
        go(self, kernel, shape, *args)

    monkeypatch.setattr(CudaEngine, "_go", recorded)
    sim = adem.Simulation(colliding_pair(0.8), dt=DT, backend="cuda")
    sim.engine.persistent = persistent
    sim.run(5)
    sim.engine.rebuild()                         # close_pairs, then the list anew
    sim.observables()                            # kinetic, reduce
    engine = sim.engine
    before = dict(engine.stats)
    assert engine.advance(BATCH) == (BATCH, OK)
    delta = {key: engine.stats[key] - before.get(key, 0) for key in engine.stats}
    assert delta.get("launches neighbours", 0) == 0   # no rebuild in the batch
    sim.engine.pull(sim.state, sim.forces, sim.torques)
    return sim, delta


def test_launches_match_the_compiled_signatures_and_a_batch_is_one_launch(monkeypatch):
    seen = []
    one, d_one = _run(True, monkeypatch, seen)
    each, d_each = _run(False, monkeypatch, seen)
    # the rebuilds' prefix sum (a pair has one tile of cells: here 8 tiles of 128, two levels)
    counts = np.random.default_rng(3).integers(0, 9, size=1000)
    start = one.engine._device_scan(cuda.to_device(counts), len(counts)).copy_to_host()
    assert np.array_equal(start, np.r_[0, np.cumsum(counts)])
    for name, types in seen:
        assert types == kernels.SIGNATURES[name], name
    assert {name for name, _ in seen} == set(kernels.SIGNATURES) - set(kernels.HISTORY_KERNELS)  # the seed's law
    assert d_one["launches"] == 1 and d_one["arguments"] == len(kernels.SIGNATURES["steps"])
    assert d_each["launches"] == 3 * BATCH + 1   # pairs, forces, integrate a step; the first drift
    assert d_each["arguments"] <= 11 * d_each["launches"]
    for name in ("positions", "velocities", "angular_velocities"):
        assert np.array_equal(getattr(one.state, name), getattr(each.state, name)), name
    assert np.array_equal(one.forces, each.forces)
    a, b = one.observables(), each.observables()
    assert a.keys() == b.keys()
    for key in a:
        assert np.array_equal(a[key], b[key]), key


def test_grains_sorted_by_cell_on_the_device_are_handed_back_in_the_users_order():
    from helpers import R, tree_aggregate

    rng = np.random.default_rng(5)
    x = tree_aggregate(24, rng)
    x = x[rng.permutation(len(x))]  # grown order shuffled: far from space order
    state = adem.State(x, R, adem.Box(None, None, periodic=(False, False, False)),
                       velocities=0.05 * rng.normal(size=x.shape))
    gpu = adem.Simulation(state.copy(), dt=DT, backend="cuda")
    cpu = adem.Simulation(state.copy(), dt=DT, backend="cpu", threads=1)
    order = gpu.engine._order()
    assert sorted(order) == list(range(len(x))) and not np.array_equal(order, np.arange(len(x)))
    gpu.run(40)
    cpu.run(40)
    for name in ("positions", "velocities", "angular_velocities"):
        a, b = getattr(gpu.state, name), getattr(cpu.state, name)
        assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max(), name
    pg, pc = gpu.engine.pair_overlaps(), cpu.engine.pair_overlaps()
    assert {tuple(sorted(p)) for p in zip(pg[0], pg[1])} == {tuple(sorted(p)) for p in zip(pc[0], pc[1])}
    np.testing.assert_allclose(np.sort(pg[2]), np.sort(pc[2]), rtol=1e-9, atol=1e-12 * R)
    np.testing.assert_allclose(gpu.engine.stability_loads(), cpu.engine.stability_loads(), rtol=1e-12)



def test_a_law_with_history_launches_its_own_kernels_with_the_compiled_signatures(monkeypatch):
    # the JKR + Wada law: its kernels (kernels.for_law), the history's two at a rebuild
    seen = []
    go = CudaEngine._go

    def recorded(self, kernel, shape, *args):
        seen.append((kernel, tuple(numba.typeof(a) for a in args)))
        go(self, kernel, shape, *args)

    monkeypatch.setattr(CudaEngine, "_go", recorded)
    sim = adem.Simulation(colliding_pair(0.1), dt=DT, backend="cuda", contact=adem.Contact("jkr", "wada"))
    sim.engine.persistent = False
    sim.run(2)
    sim.engine.rebuild()
    own = kernels.for_law(adem.Contact("jkr", "wada").module())
    for kernel, types in seen:
        assert types == kernels.SIGNATURES[kernel.__name__], kernel.__name__
        if kernel.__name__ in kernels.LAW_KERNELS:
            assert kernel is getattr(own, kernel.__name__)
    assert set(kernels.HISTORY_KERNELS) <= {kernel.__name__ for kernel, _ in seen}
