"""The CUDA engine's neighbour rebuild on Numba's CUDA simulator: what crosses between the
host and the device (counted independently of the engine's own stats), the bucket table
of open axes bounded by the grains (two bodies far apart), and the device's check of
non-finite positions."""
from __future__ import annotations

import threading

import numpy as np
import pytest
from numba import cuda

import adem
from helpers import DT, R, tree_aggregate

pytest.importorskip("numba_cuda")
from numba.cuda.simulator.cudadrv import devicearray  # noqa: E402

from adem.engine.base import UNSTABLE_NONFINITE  # noqa: E402
from adem.engine.geometry import DENSE_CELLS_PER_GRAIN  # noqa: E402
from adem.engine.cuda import kernels  # noqa: E402
from adem.engine.cuda.engine import CudaEngine  # noqa: E402

if not kernels.SIMULATOR:
    pytest.skip("counts the simulator's copies (its device arrays and kernel threads)", allow_module_level=True)

OPEN = adem.Box(None, None, periodic=(False, False, False))


def _record_copies(monkeypatch) -> list:
    """Every host <-> device copy from now on as (way, bytes): to_device, copy_to_host,
    copy_to_device from a host array, and element reads and writes from the host (the
    simulator's kernels run in threads of their own)."""
    copies = []
    fake = devicearray.FakeCUDAArray
    to_device, to_host, to_dev = devicearray.to_device, fake.copy_to_host, fake.copy_to_device
    get, put = fake.__getitem__, fake.__setitem__
    host = threading.main_thread()

    def recorded_to_device(ary, *args, **kwargs):
        copies.append(("to device", np.asarray(ary).nbytes))
        return to_device(ary, *args, **kwargs)

    def recorded_to_host(self, *args, **kwargs):
        copies.append(("to host", self.alloc_size))
        return to_host(self, *args, **kwargs)

    def recorded_to_dev(self, ary, *args, **kwargs):
        if not isinstance(ary, fake):
            copies.append(("to device", np.asarray(ary).nbytes))
        return to_dev(self, ary, *args, **kwargs)

    def recorded_get(self, idx):
        out = get(self, idx)
        if threading.current_thread() is host and not isinstance(out, fake):
            copies.append(("to host", np.asarray(out).nbytes))
        return out

    def recorded_put(self, idx, value):
        if threading.current_thread() is host:
            copies.append(("to device", np.asarray(value).nbytes))
        return put(self, idx, value)

    monkeypatch.setattr(cuda, "to_device", recorded_to_device)
    monkeypatch.setattr(fake, "copy_to_host", recorded_to_host)
    monkeypatch.setattr(fake, "copy_to_device", recorded_to_dev)
    monkeypatch.setattr(fake, "__getitem__", recorded_get)
    monkeypatch.setattr(fake, "__setitem__", recorded_put)
    return copies


def _two_bodies(apart: float, speed: float = 0.0, seed: int = 4) -> adem.State:
    """Two small aggregates ``apart`` [m] from each other along x in an open box, each
    grain at ±speed [m/s] along x (towards the other body) and 0.3 m/s at random."""
    rng = np.random.default_rng(seed)
    a, b = tree_aggregate(10, rng), tree_aggregate(10, rng)
    b[:, 0] += apart
    x = np.concatenate([a, b])
    v = 0.3 * rng.normal(size=x.shape)
    v[:, 0] += np.repeat([speed, -speed], 10)
    return adem.State(x, R, OPEN, velocities=v)


def test_a_rebuild_copies_one_int64_to_the_host_and_nothing_to_the_device(monkeypatch):
    sim = adem.Simulation(_two_bodies(40 * R), dt=DT, backend="cuda", rebuild_every_step=True)
    engine = sim.engine
    launched = []
    go = CudaEngine._go

    def recorded_go(self, kernel, shape, *args):
        launched.append((kernel.__name__, args))
        go(self, kernel, shape, *args)

    monkeypatch.setattr(CudaEngine, "_go", recorded_go)
    copies = _record_copies(monkeypatch)
    before = dict(engine.stats)
    engine.rebuild()
    assert copies == [("to host", 8)]
    delta = {key: engine.stats[key] - before.get(key, 0) for key in engine.stats}
    assert delta["rebuild copies to host"] == 1 and delta["rebuild bytes to host"] == 8
    assert delta.get("rebuild copies to device", 0) == 0 and delta.get("rebuild bytes to device", 0) == 0
    for name, args in launched:  # no host array handed to a kernel (a real GPU would copy it both ways)
        assert all(np.isscalar(a) or isinstance(a, devicearray.FakeCUDAArray) for a in args), name
    # inside a run: every step rebuilds (rebuild_every_step), each rebuild one int64 up
    before = dict(engine.stats)
    engine.advance(5)
    delta = {key: engine.stats[key] - before.get(key, 0) for key in engine.stats}
    assert delta["rebuilds"] == 5
    assert delta["rebuild copies to host"] == 5 and delta["rebuild bytes to host"] == 40
    assert delta.get("rebuild bytes to device", 0) == 0


def test_two_bodies_far_apart_along_an_open_axis_share_a_table_bounded_by_the_grains():
    """1e4 radii apart: a dense grid would have ≈ 4e3 cells along x (4e3 × the bodies'
    cross-section), the bucket table stays at DENSE_CELLS_PER_GRAIN a grain; the run
    matches the CPU engine (whose occupied-cell grid is a different scheme) to 1e-12."""
    state = _two_bodies(1e4 * R, speed=100.0)  # a rebuild every few steps
    gpu = adem.Simulation(state.copy(), dt=DT, backend="cuda")
    cpu = adem.Simulation(state.copy(), dt=DT, backend="cpu", threads=1)
    n = len(state)
    grid = gpu.engine._buffers["grid"].copy_to_host()[0]
    cells = np.prod(grid[kernels.GRID_NX:kernels.GRID_NX + 3])
    assert grid[kernels.GRID_NX] > 1000 and cells > 10 * DENSE_CELLS_PER_GRAIN * n  # full resolution
    assert grid[kernels.GRID_BUCKETS] == DENSE_CELLS_PER_GRAIN * n                 # hashed: O(N)
    assert gpu.engine._buffers["per_cell"].size == DENSE_CELLS_PER_GRAIN * n
    gpu.run(40)
    cpu.run(40)
    assert gpu.rebuilds == cpu.rebuilds >= 3
    for name in ("positions", "velocities", "angular_velocities"):
        a, b = getattr(gpu.state, name), getattr(cpu.state, name)
        assert np.abs(a - b).max() <= 1e-12 * np.abs(b).max(), name
    pg, pc = gpu.engine.pair_overlaps(), cpu.engine.pair_overlaps()
    assert len(pc[0]) > 0
    assert {tuple(sorted(p)) for p in zip(pg[0], pg[1])} == {tuple(sorted(p)) for p in zip(pc[0], pc[1])}
    og, oc = gpu.observables(), cpu.observables()
    for key in ("kinetic", "elastic", "adhesive", "dissipated"):
        assert abs(og[key] - oc[key]) <= 1e-12 * max(abs(oc["kinetic"]), abs(oc[key])), key


def test_a_compact_body_keeps_one_bucket_a_cell():
    sim = adem.Simulation(_two_bodies(8 * R), dt=DT, backend="cuda")
    grid = sim.engine._buffers["grid"].copy_to_host()[0]
    nx, ny, nz = grid[kernels.GRID_NX:kernels.GRID_NX + 3]
    assert grid[kernels.GRID_BUCKETS] == nx * ny * nz <= DENSE_CELLS_PER_GRAIN * len(sim.state)
    assert (grid[kernels.GRID_MULT_Y], grid[kernels.GRID_MULT_Z]) == (nx, nx * ny)  # z-major: bucket = cell


def test_neighbour_cells_sharing_a_bucket_list_each_partner_once():
    """Two grains 2.01 R apart along x in a periodic 16R × 16R box: 7 × 7 cells of 2.29 R
    hashed into 8 buckets, the second grain's cell (2, 3) sharing its bucket with (0, 2),
    another neighbour cell of the first grain's (1, 3); each still lists its partner once
    (a bucket's grains of other cells are left out by their cell index)."""
    x = np.array([[4.4 * R, 8.0 * R, 4.0 * R], [6.41 * R, 8.0 * R, 4.0 * R]])
    sim = adem.Simulation(adem.State(x, R, adem.Box(16 * R, 16 * R)), dt=DT, backend="cuda")
    grid = sim.engine._buffers["grid"].copy_to_host()[0]
    buckets, my = grid[kernels.GRID_BUCKETS], grid[kernels.GRID_MULT_Y]
    assert list(grid[kernels.GRID_NX:kernels.GRID_NX + 3]) == [7, 7, 1] and buckets == 2 * DENSE_CELLS_PER_GRAIN
    assert (2 + my * 3) % buckets == (0 + my * 2) % buckets  # the shared bucket
    count = sim.engine._ints[kernels.NCOUNT].copy_to_host()
    nbr = sim.engine._nbr.copy_to_host()
    assert list(count) == [1, 1] and (nbr[0, 0], nbr[0, 1]) == (1, 0)


@pytest.mark.filterwarnings("ignore:invalid value:RuntimeWarning")  # the simulator's inf − inf
def test_a_non_finite_position_stops_the_batch_on_the_device_before_a_rebuild():
    sim = adem.Simulation(_two_bodies(40 * R), dt=DT, backend="cuda")
    engine = sim.engine
    engine._g[kernels.V, 3] = np.inf  # finite forces until the drift makes x infinite
    rebuilds = engine.stats["rebuilds"]
    assert engine.advance(10) == (0, UNSTABLE_NONFINITE)
    assert engine.stats["rebuilds"] == rebuilds  # no grid made of an infinite coordinate
