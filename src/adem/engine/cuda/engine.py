"""The CUDA engine: the kernels of ``kernels`` on one GPU, for one body or an ensemble.

The grains stay on the device between observer calls, each body's in space order (sorted
by cell at every rebuild, kernels.reorder; ints[ORDER] maps them to the users' order, in
which every method takes and hands back grains); only observables, the state handed back
by ``pull``, snapshots' bookkeeping and checkpoints cross to the host.  A run is launched
in batches of BATCH steps, each one launch of kernels.steps (PERSISTENT, a cooperative
kernel with a grid-wide sync between phases) or three kernels a step (pairs, the contact
law one thread a slot; forces, the sums per grain; then the end of that step and the start
of the next), with the same bits; the host reads one small status array per batch, so a
neighbour rebuild or an instability stops the batch's remaining phases on the device.  ``stats`` counts the
launches, their arguments and the copies and bytes each way, and those of the rebuilds apart
("rebuild …": a rebuild stays on the device but for one int64, _rebuild) (bench_gpu.py prints them).

An ensemble is several independent bodies, each with its own periodic box (and strain
rates), wall, law parameters and accumulators, concatenated so that every kernel runs once
for all of them.

A deforming box is stepped on the host, as the CPU engine steps it (L and S times exp(e dt)
a step, kernels.py): each batch uploads the frames of its steps ahead (_frames_ahead), and
each kernel reads the frame of its own step.
"""
from __future__ import annotations

import math
import warnings
from collections import Counter

import numpy as np
from numba import cuda

from ...model import contact, law
from ...model.layout import MEMORY, N_MEMORY
from ...state import State
from ..base import N_ACC, NEEDS_REBUILD, OK, OVERLAP_EXCESS, WORK_BOX, Engine, saved_accumulators
from ..frame import FACTORS, LENGTHS, RATES, SCALES, new_frame, set_rates
from ..geometry import DENSE_CELLS_PER_GRAIN, box_with_lengths, check_box, shifts_in_lengths
from . import kernels as k

BATCH = 64          # steps launched before the host reads the status flags
PERSISTENT = True   # a batch as one launch of kernels.steps (cooperative), not three launches a step


def _slots_for(count: int) -> int:
    """Neighbour slots per grain for a grain with ``count`` partners: a quarter more,
    rounded up to a multiple of 8."""
    return 8 * ((count * 5 // 4 + 7) // 8)


_DEFORMED = np.r_[LENGTHS:LENGTHS + 3, SCALES:SCALES + 3]  # the frame entries a step of the box multiplies


def _frames_ahead(frame: np.ndarray, steps: int) -> np.ndarray:
    """(steps + 1, bodies, FRAME) the box frames (bodies, FRAME) now and after each of the
    next ``steps`` steps: L and S times the factors exp(e dt) once a step, in the CPU
    engine's arithmetic (kernels._deform there), so that both backends' boxes agree bitwise."""
    out = np.repeat(frame[None], steps + 1, axis=0)
    factors = frame[:, np.r_[FACTORS:FACTORS + 3, FACTORS:FACTORS + 3]]
    for s in range(1, steps + 1):
        out[s][:, _DEFORMED] = out[s - 1][:, _DEFORMED] * factors
    return out


_ANTISYMMETRIC = [MEMORY.sliding_x, MEMORY.sliding_y, MEMORY.sliding_z, MEMORY.rolling_x, MEMORY.rolling_y,
                  MEMORY.rolling_z]


def _mirror(table: np.ndarray, antisymmetric=_ANTISYMMETRIC) -> np.ndarray:
    """A pair's table row (last axis) seen from its other grain: the columns
    ``antisymmetric`` change sign (the memory's, layout.MEMORY: the sliding force and
    rolling torque, not the normal damping, twist and flag; a law's history: its
    ANTISYMMETRIC fields)."""
    out = np.array(table, copy=True)
    out[..., list(antisymmetric)] *= -1.0
    return out


class _Body:
    """One body's place in the device arrays and its host-side constants."""

    def __init__(self, state: State, params, start: int):
        self.box = state.box
        self.law = law.module_of(params)
        self.law_params = params
        self.params = np.asarray(params, dtype=np.float64)
        self.start = start
        self.stop = start + len(state)
        self.r_max = float(state.radii.max())


class CudaEngine(Engine):
    """numba-cuda kernels on one GPU (kernels.py has how a step runs), with what the cpu
    engine has: prescribed motion (immobile grains keep their velocity; their impulses) and
    a deforming periodic box per body (strain rates [1/s], the box's work in the
    accumulators).  ``strain_rate`` (3,) [1/s]: the single body's rates from the start (a
    continued checkpoint's own otherwise, else none)."""

    name = "cuda"
    packs_bodies = True

    def __init__(self, state: State, forces, torques, external_force, params, *, dt: float, skin: float,
                 max_overlap: float, rebuild_every_step: bool = False, checkpoint: dict | None = None,
                 strain_rate=None):
        self._setup([(state, forces, torques, external_force, params, checkpoint)], dt=dt, skin=skin,
                    max_overlap=max_overlap, rebuild_every_step=rebuild_every_step)
        if strain_rate is not None:
            self.set_strain_rate(strain_rate)

    @classmethod
    def ensemble(cls, members, *, dt: float, skin: float, max_overlap: float,
                 rebuild_every_step: bool = False) -> "CudaEngine":
        """One engine for several bodies: ``members`` are tuples (state, forces, torques,
        external_force, params, checkpoint or None); all share dt, skin and the overlap limit.
        Each body's box deforms at its checkpoint's strain rates (attribute "strain_rate", as
        this engine's checkpoints have it) or not at all, until set_strain_rate."""
        self = cls.__new__(cls)
        self._setup(list(members), dt=dt, skin=skin, max_overlap=max_overlap, rebuild_every_step=rebuild_every_step)
        return self

    def _setup(self, members, *, dt, skin, max_overlap, rebuild_every_step) -> None:
        self.dt = float(dt)
        self.skin = float(skin)
        self.max_overlap = float(max_overlap)
        self.rebuild_every_step = rebuild_every_step
        self.bodies = []
        start = 0
        for state, _, _, _, params, _ in members:
            check_box(state.box, float(state.radii.max()), skin)
            self.bodies.append(_Body(state, params, start))
            start += len(state)
        self.law = self.bodies[0].law
        if any(b.law is not self.law for b in self.bodies):
            raise ValueError("an ensemble's members must share one contact law (Simulation contact=...), got "
                             + ", ".join(sorted({b.law.__name__ for b in self.bodies})))
        self._kernels = k.for_law(self.law)  # the kernels that call the law (kernels.for_law)
        self.n = start
        self.offsets = np.array([b.start for b in self.bodies] + [self.n], dtype=np.int64)
        self._body_of = np.repeat(np.arange(len(self.bodies), dtype=np.int32), np.diff(self.offsets))  # per grain
        self._d_offsets = cuda.to_device(self.offsets)
        # the boxes as the kernels see them (kernels.py; self._lengths: the lengths' view),
        # and each body's √limit2 (kernels.integrate): skin/2, skin/4 while it deforms
        self._frame = np.array([new_frame(b.box.lengths) for b in self.bodies])
        self._lengths = self._frame[:, LENGTHS:LENGTHS + 3]
        # per body the law's parameters and (column k.LIMIT2) the displacement limit squared
        self._consts = np.array([np.r_[b.params, -1.0 if rebuild_every_step else
                                       self._moved_limit(0.5 * self.skin, b) ** 2] for b in self.bodies])
        self._limit2 = self._consts[:, k.LIMIT2]
        self.stats = Counter()  # launches, kernel arguments, copies and bytes to the host and back (_count)
        self._in_rebuild = False
        self.persistent = PERSISTENT  # a batch in one launch (kernels.steps) or three launches a step
        self._plans = {}              # the device plans of kernels.steps by their batch
        self._buffers = {}            # device arrays the rebuilds reuse (_buffer)
        self._steps_grid = None       # the most blocks of kernels.steps at once (0: cannot launch it)
        self._put_frame()
        self._d_periodic = self._to_device(np.array([b.box.periodic for b in self.bodies], dtype=np.uint8))
        self._zero_flags = np.zeros((2, 3 * BATCH + 3), np.int32)  # rows k.FLAG, k.GATE; a column a kernel
        self._flags = self._to_device(self._zero_flags)
        self.slots = 16  # neighbour slots per grain (grown when a grain has more)
        self.rebuilds = 0
        self._version = 0
        self._reduced = None
        self._hosted = None
        self._order_now = None  # _order(), until the device order changes (rebuild, upload, restore)
        # the per-grain accumulators (kernels.py) and the impulses of the prescribed grains
        # [N s], kept when take_up uploads a changed state
        self._part = self._to_device(np.zeros((k.N_PART, self.n)))
        self._upload([m[:4] for m in members])
        if all(m[5] is None for m in members):
            self._rebuild(close=False)
            self._start_loads()
        elif all(m[5] is not None for m in members):
            self._restore_checkpoints([m[5] for m in members])
        else:
            raise ValueError("an ensemble's members either all continue checkpoints or all start afresh")

    # ------------------------------------------------------------------ the box
    def _put_frame(self) -> None:
        """The boxes now, the law's parameters and the displacement limits onto the device."""
        self._d_frames = self._to_device(np.array([self._frame]))  # (1, bodies, FRAME): kernels.steps' frames
        self._d_frame = self._d_frames[0]
        self._d_consts = self._to_device(self._consts)

    # ------------------------------------------------------------------ counted traffic
    def _go(self, kernel, shape, *args) -> None:
        """Launch ``kernel[shape](*args)``, counted in stats (launches, arguments, per kernel)."""
        self.stats["launches"] += 1
        self.stats["arguments"] += len(args)
        self.stats[f"launches {kernel.__name__}"] += 1
        if self._in_rebuild:
            self.stats["rebuild launches"] += 1
        kernel[shape](*args)

    def _count(self, way: str, nbytes: int) -> None:
        """A copy ``way`` ("to host", "to device") of nbytes in stats, and under "rebuild …"
        too while a rebuild runs."""
        for prefix in ("", "rebuild ") if self._in_rebuild else ("",):
            self.stats[f"{prefix}copies {way}"] += 1
            self.stats[f"{prefix}bytes {way}"] += nbytes

    def _to_device(self, a: np.ndarray):
        a = np.ascontiguousarray(a)
        self._count("to device", a.nbytes)
        return cuda.to_device(a)

    def _to_host(self, d) -> np.ndarray:
        self._count("to host", d.alloc_size)  # a strided view copies the extent it spans
        return d.copy_to_host()

    def set_strain_rate(self, rates, body: int = 0) -> None:
        """Deform body ``body``'s box from now on at the strain rates (3,) [1/s] (as the cpu
        engine, adem.engine.frame.set_rates)."""
        half_skin = set_rates(self._frame[body], rates, self.dt, self.skin, self.bodies[body].r_max)
        if not self.rebuild_every_step:
            self._limit2[body] = self._moved_limit(half_skin, self.bodies[body]) ** 2
        self._put_frame()

    def _moved_limit(self, half_skin: float, body: _Body) -> float:
        """How far [m] a grain may move before the list is rebuilt: the skin's share
        ``half_skin`` less half the law's reach (a law that holds pairs in contact out to a
        gap of reach(p) lists them from that much closer), as the CPU engine does."""
        limit = half_skin - 0.5 * body.law.reach(body.law_params)
        if not limit > 0.0:
            raise ValueError(f"skin = {self.skin!r} m is too thin for the contact law, which holds pairs in "
                             f"contact out to a gap of {body.law.reach(body.law_params)!r} m: raise skin")
        return limit

    def _deforming(self) -> bool:
        return bool(np.any(self._frame[:, RATES:RATES + 3] != 0.0))

    def box(self, body: int = 0):
        return box_with_lengths(self.bodies[body].box, self._lengths[body])

    def impulses(self, body: int = 0) -> np.ndarray:
        a, z = self._member(body)
        return self._users(self._to_host(self._g[k.IMPULSE:k.IMPULSE + 3, a:z]).T, body)

    def _users(self, rows: np.ndarray, body: int) -> np.ndarray:
        """Body ``body``'s rows (device order) in its user's order."""
        a, z = self._member(body)
        out = np.empty_like(rows)
        out[self._order()[a:z] - a] = rows
        return out

    # ------------------------------------------------------------------ host <-> device
    def _upload(self, members) -> None:
        """The members' states, forces, torques and external forces onto the device."""
        cat = lambda arrays: np.ascontiguousarray(np.concatenate(arrays))  # noqa: E731
        states = [m[0] for m in members]
        self._seen = {name: cat([getattr(s, name) for s in states]) for name in
                      ("positions", "velocities", "angular_velocities", "images", "radii", "densities", "immobile")}
        self._seen["external_force"] = cat([np.asarray(m[3], dtype=np.float64) for m in members])
        seen = self._seen
        immobile = seen["immobile"]
        masses = np.concatenate([s.masses for s in states])
        inertia = np.concatenate([s.moments_of_inertia for s in states])
        self.inv_m = np.where(immobile, 0.0, 1.0 / masses)
        self.inv_i = np.where(immobile, 0.0, 1.0 / inertia)
        keep = getattr(self, "_g", None)
        g = np.zeros((k.G_ROWS, self.n))
        g[k.X:k.X + 3] = seen["positions"].T
        g[k.V:k.V + 3] = seen["velocities"].T
        # immobile grains keep their (prescribed) velocity, and do not spin
        g[k.W:k.W + 3] = np.where(immobile[:, None], 0.0, seen["angular_velocities"]).T
        g[k.F:k.F + 3] = cat([m[1] for m in members]).T
        g[k.T:k.T + 3] = cat([m[2] for m in members]).T
        g[k.F_EXT:k.F_EXT + 3] = seen["external_force"].T
        if keep is not None:  # the impulses so far (take_up), into the users' order
            g[k.IMPULSE:k.IMPULSE + 3][:, self._order()] = self._to_host(keep[k.IMPULSE:k.IMPULSE + 3])
        g[k.RADIUS] = seen["radii"]
        g[k.INV_M], g[k.INV_I] = self.inv_m, self.inv_i
        # the kinetic energies count the mobile grains only (a prescribed grain's is given)
        g[k.MASS], g[k.INERTIA] = np.where(immobile, 0.0, masses), np.where(immobile, 0.0, inertia)
        self._g = self._to_device(g)
        ints = np.zeros((k.INT_ROWS, self.n), np.int32)
        ints[k.BODY], ints[k.IMMOBILE], ints[k.ORDER] = self._body_of, immobile, np.arange(self.n)
        self._ints = self._to_device(ints)
        self._images = self._to_device(seen["images"].T)
        self._order_now = None
        for body in self.bodies:  # (take_up may change the radii) each body's least cell [m]: 2 R_max + skin
            body.r_max = float(seen["radii"][body.start:body.stop].max())
        self._d_cell = self._to_device(np.array([2.0 * b.r_max + self.skin for b in self.bodies]))
        self._changed()

    def _changed(self) -> None:
        self._version += 1

    def _member(self, b: int):
        return self.bodies[b].start, self.bodies[b].stop

    def _host(self) -> dict:
        """Positions, velocities, spins, images, forces and torques on the host, (3, N), in
        the device's order, and that order (cached until the state changes: an ensemble's
        members share one copy)."""
        if self._hosted is None or self._hosted[0] != self._version:
            g = self._to_host(self._g[:k.T + 3])
            self._hosted = (self._version, {"x": g[k.X:k.X + 3], "v": g[k.V:k.V + 3], "w": g[k.W:k.W + 3],
                                            "f": g[k.F:k.F + 3], "t": g[k.T:k.T + 3],
                                            "images": self._to_host(self._images), "order": self._order()})
        return self._hosted[1]

    def pull(self, state: State, forces, torques, body: int = 0) -> None:
        a, z = self._member(body)
        h = self._host()
        o = h["order"][a:z]
        for user, mine, name in ((state.positions, h["x"], "positions"), (state.velocities, h["v"], "velocities"),
                                 (state.angular_velocities, h["w"], "angular_velocities"),
                                 (state.images, h["images"], "images"), (forces, h["f"], None),
                                 (torques, h["t"], None)):
            user[o - a] = mine[:, a:z].T
            if name is not None:
                self._seen[name][o] = mine[:, a:z].T
        state.box = self.box(body)

    def take_up(self, state: State, forces, torques, external_force, body: int = 0) -> bool:
        a, z = self._member(body)
        seen = self._seen
        same = all(np.array_equal(getattr(state, name), seen[name][a:z]) for name in
                   ("positions", "velocities", "angular_velocities", "images", "radii", "densities", "immobile"))
        if same and np.array_equal(np.asarray(external_force, dtype=np.float64), seen["external_force"][a:z]):
            return False
        if len(self.bodies) > 1:
            raise ValueError("an ensemble member's state was changed between runs; change it before the "
                             "ensemble is made")
        kept = self._old_history()  # the same grains: their pairs keep their history
        self._upload([(state, forces, torques, external_force)])
        self._rebuild(close=False, kept=kept)
        self._start_loads()
        return True

    # ------------------------------------------------------------------ the neighbour list
    def _rebuild(self, close: bool = True, kept=None) -> None:
        """Close the old list (close_pairs: its pairs book the rest of their dissipated work,
        and a law's per-pair history is carried over; else ``kept`` (_old_history) carries
        it, or none), wrap, bin into each body's cell grid (kernels.grid: bounds and grid
        computed on the device), sort the grains by bucket, list the pairs.  Everything
        stays on the device but one int64 (the most partners a grain has: more than the
        slots, and the slots grow and the list is made again); stats counts the rebuild's
        copies under "rebuild ..." (a test asserts them)."""
        self._in_rebuild = True
        self.stats["rebuilds"] += 1
        try:
            self._make_list(close, kept)
        finally:
            self._in_rebuild = False

    def _make_list(self, close: bool, kept) -> None:
        """The steps of _rebuild (its docs), counted as the rebuild's."""
        n = self.n
        shape = k.launch_shape(n)
        if close:
            self._go(self._kernels.close_pairs, shape, n, self.dt, self._g, self._ints, self._d_frame,
                     self._d_consts, self._nbr, self._shifts, self._memory, self._part)
        kept = self._old_history() if close else kept
        for b, body in enumerate(self.bodies):
            check_box(self.box(b), body.r_max, self.skin)  # a shrinking box may have become too small
        self._frame[:, SCALES:SCALES + 3] = 1.0  # (kernels.grid sets the device's)
        self._go(k.wrap, shape, n, self._g, self._images, self._ints, self._d_frame, self._d_periodic)
        nb = len(self.bodies)
        grid = self._buffer("grid", (nb, k.GRID_COLUMNS), np.int64)
        fgrid = self._buffer("fgrid", (nb, 6), np.float64)
        self._go(k.grid, (nb, k.REDUCE_THREADS), self._d_offsets, self._g, self._d_frame, self._d_periodic,
                 self._d_cell, grid, fgrid)
        m = DENSE_CELLS_PER_GRAIN * n  # the buckets of all bodies (kernels.grid)
        cell, key = self._buffer("cell", (n,), np.int64), self._buffer("key", (n,), np.int64)
        per_cell = self._zeroed_counts("per_cell", m)
        self._go(k.bin_count, shape, n, self._g, self._ints, self._d_frame, self._d_periodic, grid, fgrid, cell, key,
                 per_cell)
        d_start = self._device_scan(per_cell, m)
        items, keys = self._buffer("items", (n,), np.int64), self._buffer("keys", (n,), np.int64)
        self._go(k.bin_fill, shape, n, cell, key, d_start, self._zeroed_counts("fill", m), items, keys)
        self._go(k.bin_sort, k.launch_shape(m), m, d_start, items, keys)
        self._reorder(items)
        while True:
            self._nbr = self._buffer("nbr", (self.slots, n), np.int32)
            self._shifts = self._buffer("shifts", (3, self.slots, n), np.int8)
            most = self._zeroed_counts("most", 1)
            self._go(k.neighbours, shape, n, self._g, self._ints, self._d_frame, self._d_periodic, grid, fgrid,
                     d_start, items, keys, self.skin, self._nbr, self._shifts, most)
            self._filled = int(self._to_host(most)[0])  # the one copy of a rebuild
            if self._filled <= self.slots:
                break
            self.slots = _slots_for(self._filled)
        self._memory = self._buffer("memory", (N_MEMORY, self.slots, n), np.float32)
        self._go(k.zero_memory, shape, n, self._memory)
        self._new_history(kept)
        self._pair_out = self._buffer("pair_out", (k.PAIR_ROWS, self.slots, n), np.float64)
        self._g[k.X_REF:k.X_REF + 3].copy_to_device(self._g[k.X:k.X + 3])
        self.rebuilds += 1
        self._changed()

    def rebuild(self) -> None:
        self._rebuild()

    # ------------------------------------------------------------------ the per-pair history
    def _copy(self, d):
        """A device copy of a device array."""
        out = cuda.device_array_like(d)
        out.copy_to_device(d)
        return out

    def _old_history(self):
        """Before a rebuild, for a law with per-pair history: the old list as
        kernels.carry_history takes it (each user grain's old place, nbr, slot counts,
        history; copies the rebuild does not overwrite); None for a law without."""
        if not self.law.N_HISTORY:
            return None
        place = cuda.device_array(self.n, np.int32)
        self._go(k.user_places, k.launch_shape(self.n), self.n, self._ints, place)
        return place, self._copy(self._nbr), self._copy(self._ints[k.NCOUNT]), self._history

    def _history_shape(self) -> tuple:
        """The device history's shape (slots, the law's HISTORY rows, grains): kernels.py;
        a law without history gets a (1, 1, 1) array its kernels never read."""
        return (self.slots, self.law.N_HISTORY, self.n) if self.law.N_HISTORY else (1, 1, 1)

    def _new_history(self, kept) -> None:
        """The history of the new list: carried from the old one (``kept``: _old_history)
        or zeros."""
        if not self.law.N_HISTORY:  # the placeholder, never read
            self._history = self._buffer("history", (1, 1, 1), np.float64)
        elif kept is None:  # a list made afresh (set-up, checkpoints): no rebuild of a run
            self._history = self._to_device(np.zeros(self._history_shape()))
        else:
            self._history = cuda.device_array(self._history_shape(), np.float64)
            self._go(k.carry_history, k.launch_shape(self.n), self.n, *kept, self._nbr, self._ints, self._history)

    def _reorder(self, items) -> None:
        """The grains in bucket order (items: the grains bucket by bucket, kernels.grid; the
        identity after)."""
        spare = {name: self._buffer(f"{name} spare", getattr(self, name).shape, getattr(self, name).dtype)
                 for name in ("_g", "_ints", "_images", "_part")}
        self._go(k.reorder, k.launch_shape(self.n), self.n, items, self._g, spare["_g"], self._ints, spare["_ints"],
                 self._images, spare["_images"], self._part, spare["_part"])
        for name, new in spare.items():
            self._buffers[f"{name} spare"] = getattr(self, name)
            setattr(self, name, new)
        self._order_now = None

    def _order(self) -> np.ndarray:
        """(N,) the users' index (states concatenated) of every device grain (copied once
        after each change of the device order, not with every state)."""
        if self._order_now is None:
            self._order_now = self._to_host(self._ints[k.ORDER]).astype(np.int64)
        return self._order_now

    def _buffer(self, name: str, shape: tuple, dtype):
        """A device array of the rebuilds, kept for the next one while its shape holds
        (contents undefined)."""
        a = self._buffers.get(name)
        if a is None or a.shape != tuple(shape) or a.dtype != np.dtype(dtype):
            a = self._buffers[name] = cuda.device_array(shape, dtype)
        return a

    def _device_scan(self, counts, m: int, level: int = 0):
        """(m + 1,) on the device: 0 and the running sums of counts (m,) (int64, exact):
        prefix sums within tiles of one block, then the tiles' own sums scanned the same
        way (one level more per factor of THREADS) and added."""
        shape = k.launch_shape(m)
        start = self._buffer(f"scan {level}", (m + 1,), np.int64)
        totals = self._buffer(f"scan totals {level}", (shape[0],), np.int64)
        self._go(k.scan_tiles, shape, m, counts, start, totals)
        if shape[0] > 1:
            offsets = self._device_scan(totals, shape[0], level + 1)
            self._go(k.add_offsets, shape, m, shape[1], start, offsets)
        return start

    def _zeroed_counts(self, name: str, size: int):
        a = self._buffer(name, (size,), np.int64)
        self._go(k.zero_counts, k.launch_shape(size), size, a)
        return a

    def _half_list(self) -> tuple:
        """The listed pairs once, i < j (device indices), sorted by i: (i, j, j's shifts in
        box lengths (pairs, 3), the slot k of each)."""
        nbr, count = self._to_host(self._nbr), self._to_host(self._ints[k.NCOUNT])
        slot = np.arange(nbr.shape[0])[:, None]
        valid = slot < count[None, :]
        ks, iis = np.nonzero(valid & (nbr > np.arange(self.n)[None, :]))
        order = np.lexsort((ks, iis))
        ks, iis = ks[order], iis[order]
        shifts = self._to_host(self._shifts)[:, ks, iis].T
        return iis.astype(np.int32), nbr[ks, iis], shifts, ks

    def _friction_norms(self) -> np.ndarray:
        """Each grain's √Δt ‖C_g‖ (contact.grain_damping_norm, with its body's damping
        constants), in the device's order."""
        eta = np.array([b.law.damping_constants(b.law_params) for b in self.bodies])[self._body_of]
        o = self._order()
        return math.sqrt(self.dt) * contact.grain_damping_norm(self.inv_m[o], self.inv_i[o], self._seen["radii"][o],
                                                              *eta.T)

    def _set_loads(self, norm: np.ndarray, load: np.ndarray) -> None:
        for row, a in ((k.NORM, norm), (k.LOAD, load), (k.LOAD_NEW, load)):
            self._g[row].copy_to_device(np.ascontiguousarray(a, dtype=np.float64))
            self.stats["bytes to device"] += self.n * 8

    def _start_loads(self) -> None:
        """Friction norms and the first stability loads (as the CPU engine: contact.py)."""
        norm = self._friction_norms()
        pi, pj, shifts, _ = self._half_list()
        touching = self._overlaps(pi, pj, shifts) > 0.0
        self._set_loads(norm, contact.stability_loads(norm, pi[touching], pj[touching]))

    def _overlaps(self, pi, pj, shifts) -> np.ndarray:
        """δ = R_i + R_j − |x_j + s L − x_i| of the pairs (pi, pj) with j's shifts s (pairs, 3)
        [box lengths] (NumPy)."""
        x = self._to_host(self._g[k.X:k.X + 3]).T
        d = x[pj] - x[pi] + shifts * self._lengths[np.searchsorted(self.offsets, pi, "right") - 1]
        radii = self._seen["radii"][self._order()]
        return radii[pi] + radii[pj] - np.linalg.norm(d, axis=1)

    def pair_overlaps(self, body: int = 0) -> tuple:
        pi, pj, shifts, _ = self._half_list()
        overlap = self._overlaps(pi, pj, shifts)
        a, z = self._member(body)
        keep = (pi >= a) & (pi < z)
        o = self._order()
        return o[pi[keep]] - a, o[pj[keep]] - a, overlap[keep]

    def stability_loads(self, body: int = 0) -> np.ndarray:
        return self._users(self._device_loads(body), body)

    def _device_loads(self, body: int) -> np.ndarray:
        a, z = self._member(body)
        return self._to_host(self._g[k.LOAD, a:z])

    # ------------------------------------------------------------------ stepping
    _DRIFTS = ("start", "finish")  # the kernels that drift the grains: a step of the box each
    _HALVES = {"start": 2, "finish": 3, "final": 1, "evaluate": 0}  # integrate's halves (kernels.py)

    def _launch(self, kinds) -> tuple[int, int]:
        """Launch the kernels ``kinds`` (start / pairs / forces / finish / final /
        evaluate_pairs / evaluate_forces / evaluate) gated in one batch, each with the box frame of its step
        (persistent: all in one launch of kernels.steps); returns (the first raising
        kernel's place or 0, its status).  The host's frame then is that of the last drift
        that ran (a raising drift has run)."""
        self._flags.copy_to_device(self._zero_flags)
        self.stats["bytes to device"] += self._zero_flags.nbytes
        drifts = np.cumsum([kind in self._DRIFTS for kind in kinds])  # the step of each kernel's frame
        if self._deforming() and drifts[-1] > 0:
            ahead = _frames_ahead(self._frame, int(drifts[-1]))
            d_frames = self._to_device(ahead)
        else:
            ahead, d_frames = None, self._d_frames
        steps = drifts if ahead is not None else np.zeros_like(drifts)
        if self.persistent and self._steps_shape() is not None:
            self._go(self._kernels.steps, self._steps_shape(), self._plan(kinds, steps), self._flags, self.n,
                     self._filled, self.dt, self.max_overlap, self._g, self._ints, d_frames, self._d_consts, self._nbr,
                     self._shifts, self._memory, self._history, self._pair_out, self._part)
        else:
            self._launch_each(kinds, [d_frames[s] for s in steps])
        flags = self._to_host(self._flags[k.FLAG, 1:len(kinds) + 1])
        raised = np.flatnonzero(flags)
        self._changed()
        where = 0 if raised.size == 0 else int(raised[0]) + 1
        if ahead is not None:
            self._frame[:] = ahead[drifts[-1 if where == 0 else where - 1]]
            self._put_frame()
        if where == 0:
            return 0, OK
        return where, int(flags[where - 1])

    def _launch_each(self, kinds, frames) -> None:
        """The kernels of a batch one launch each (kernels.pairs, forces, integrate), kernel q
        with the box frames frames[q - 1]."""
        n = self.n
        shape = k.launch_shape(n)
        pair_shape = k.launch_shape(n * self._filled)  # the slots some grain fills
        for q, (kind, frame) in enumerate(zip(kinds, frames), start=1):
            if kind == "pairs" or kind == "evaluate_pairs":
                self._go(self._kernels.pairs, pair_shape, q, self._flags, n, self.dt if kind == "pairs" else 0.0,
                         self._g, self._ints, frame, self._d_consts, self._nbr, self._shifts, self._memory,
                         self._history, self._pair_out)
            elif kind == "forces" or kind == "evaluate_forces":
                self._go(k.forces, shape, q, self._flags, n, self.dt if kind == "forces" else 0.0, self._g,
                         self._ints, self._nbr, self._pair_out, self._part, self.max_overlap)
            else:
                self._go(k.integrate, shape, q, self._flags, n, self.dt, self._HALVES[kind], self._g, self._ints,
                         frame, self._d_consts)

    _PHASES = {"pairs": k.PLAN_PAIRS, "evaluate_pairs": k.PLAN_EVALUATE_PAIRS, "forces": k.PLAN_FORCES,
               "evaluate_forces": k.PLAN_EVALUATE_FORCES}

    def _plan(self, kinds, steps):
        """kernels.steps' plan of a batch on the device (cached: batches repeat)."""
        key = (tuple(kinds), tuple(steps))
        if key not in self._plans:
            plan = [(self._PHASES.get(kind, k.PLAN_INTEGRATE + self._HALVES.get(kind, 0)), s)
                    for kind, s in zip(kinds, steps)]
            self._plans[key] = self._to_device(np.array(plan, np.int32))
        return self._plans[key]

    def _steps_shape(self):
        """(blocks, threads) of kernels.steps: a cooperative grid the device holds at once
        (one block on the simulator, whose grid sync is a block's), or None (and a warning)
        where numba-cuda cannot launch it: the batches then launch kernel by kernel."""
        if k.SIMULATOR:
            return 1, max(1, min(k.THREADS, self.n))
        if self._steps_grid is None:  # the most blocks the device holds at once
            try:
                self._steps_grid = self._kernels.steps.compile(k.SIGNATURES["steps"]).max_cooperative_grid_blocks(
                    k.THREADS)
            except Exception as exc:  # noqa: BLE001 - reported; the kernel-by-kernel launches are exact too
                warnings.warn(f"CudaEngine: no cooperative launch of kernels.steps ({type(exc).__name__}: "
                              f"{exc}); launching each kernel of a step instead", RuntimeWarning)
                self._steps_grid = 0
        if not self._steps_grid:
            return None
        return max(1, min(self._steps_grid, k.launch_shape(self.n * max(self._filled, 1))[0])), k.THREADS

    def evaluate(self) -> int:
        _, status = self._launch(("evaluate_pairs", "evaluate_forces", "evaluate"))
        if status == OK:  # the device's check (kernels._integrate): every force and torque finite
            return 0      # (a raised overlap stops the batch before that check: count here)
        ft = self._to_host(self._g[k.F:k.T + 3])
        return int(np.sum(~np.isfinite(ft).all(axis=0)))

    def advance(self, nsteps: int) -> tuple[int, int]:
        done = 0
        resume = False
        while nsteps > 0:
            m = min(nsteps, BATCH)
            kinds = [] if resume else ["start"]
            for s in range(m):
                kinds += ["pairs", "forces", "final" if s == m - 1 and m == nsteps else "finish"]
            where, status = self._launch(kinds)
            ended = kinds if where == 0 else kinds[:where - 1]
            completed = sum(kind in ("finish", "final") for kind in ended)
            if status == NEEDS_REBUILD:
                completed += kinds[where - 1] == "finish"   # that step ended, the next one is drifted
                self._rebuild()
                resume = True
            elif status != OK:
                return done + completed, status
            else:
                resume = kinds[-1] == "finish"
            done += completed
            nsteps -= completed
        return done, OK

    # ------------------------------------------------------------------ observables
    def _reduce(self) -> np.ndarray:
        """Per body the sums (largest overlap: maximum) of the per-grain accumulators,
        kinetic energies included: (bodies, N_PART), cached until the state changes."""
        if self._reduced is None or self._reduced[0] != self._version:
            self._go(k.kinetic, k.launch_shape(self.n), self.n, self._g, self._part)
            out = cuda.device_array((len(self.bodies), k.N_PART))
            self._go(k.reduce, (len(self.bodies), k.REDUCE_THREADS), self._d_offsets, self._part, out)
            self._reduced = (self._version, self._to_host(out))
        return self._reduced[1]

    def kinetic_energies(self, body: int = 0) -> tuple[float, float]:
        r = self._reduce()[body]
        return float(r[k.KINETIC]), float(r[k.KINETIC + 1])

    def accumulators(self, body: int = 0) -> np.ndarray:
        acc = np.zeros(N_ACC)
        r = self._reduce()[body]
        acc[:OVERLAP_EXCESS] = r[:OVERLAP_EXCESS]
        acc[WORK_BOX] = r[WORK_BOX]
        return acc

    # ------------------------------------------------------------------ snapshots and checkpoints
    _DEVICE_STATE = ("_g", "_ints", "_images", "_part", "_nbr", "_shifts", "_memory", "_history")

    def snapshot(self) -> dict:
        snap = {"rebuilds": self.rebuilds, "slots": self.slots, "filled": self._filled, "frame": self._frame.copy()}
        for name in self._DEVICE_STATE:
            snap[name] = self._copy(getattr(self, name))
        return snap

    def restore(self, snap: dict) -> None:
        for name in self._DEVICE_STATE:
            setattr(self, name, snap[name])
        self._order_now = None
        self.rebuilds, self.slots, self._filled = snap["rebuilds"], snap["slots"], snap["filled"]
        self._pair_out = self._buffer("pair_out", (k.PAIR_ROWS, self.slots, self.n), np.float64)
        self._frame[:] = snap["frame"]
        self._put_frame()
        self._changed()

    def checkpoint(self, body: int = 0) -> tuple[dict, dict]:
        a, z = self._member(body)
        pi, pj, shifts, ks = self._half_list()
        keep = (pi >= a) & (pi < z)
        memory = self._to_host(self._memory)[:, ks[keep], pi[keep]].T
        history = self._to_host(self._history)[ks[keep], :, pi[keep]] if self.law.N_HISTORY else None
        metres = shifts[keep] * self._lengths[body]
        arrays = {"acc": self.accumulators(body), "x_ref": self._to_host(self._g[k.X_REF:k.X_REF + 3, a:z]).T.copy(),
                  "order": self._order()[a:z] - a, "pair_memory": memory.astype(np.float32),
                  "stability_load": self._device_loads(body), "pair_i": pi[keep] - a, "pair_j": pj[keep] - a,
                  "shift_x": metres[:, 0], "shift_y": metres[:, 1],
                  "impulse": self._to_host(self._g[k.IMPULSE:k.IMPULSE + 3, a:z]).T.copy(),
                  "box_scale": self._frame[body, SCALES:SCALES + 3].copy()}
        if self.bodies[body].box.periodic[2]:
            arrays["shift_z"] = metres[:, 2]
        if history is not None:  # (pairs, HISTORY rows) as the CPU engine saves it: seen from pair_i
            arrays["pair_history"] = history
        # the strain rates too, so that an ensemble made of checkpoints (adem.Ensemble) keeps them
        return arrays, {"rebuilds": self.rebuilds, "strain_rate": self._frame[body, RATES:RATES + 3].copy()}

    def _restore_checkpoints(self, checkpoints) -> None:
        """Continue saved runs (of either backend) on their saved pair lists: each half
        list becomes the full table, each pair's memory mirrored for its second grain; the
        boxes' scale factors and strain rates (if saved) and the impulses as saved."""
        rows, cols, shifts, mem, hist = [], [], [], [], []
        x_ref = np.empty((self.n, 3))
        load = np.empty(self.n)
        impulse = np.zeros((self.n, 3))
        part = np.zeros((k.N_PART, self.n))
        for b, (body, ck) in enumerate(zip(self.bodies, checkpoints)):
            order = np.asarray(ck["order"], dtype=np.int64) + body.start
            i, j = order[ck["pair_i"]], order[ck["pair_j"]]
            lengths = body.box.lengths
            s = np.stack([shifts_in_lengths(ck.get(name, np.zeros(len(i))), length)
                          for name, length in zip(("shift_x", "shift_y", "shift_z"), lengths)], axis=1)
            table = np.asarray(ck["pair_memory"], dtype=np.float32)
            rows += [i, j]
            cols += [j, i]
            shifts += [s, -s]
            mem += [table, _mirror(table)]
            saved = self._saved_history(ck)
            hist += [saved, _mirror(saved, self.law.ANTISYMMETRIC)]
            x_ref[order] = ck["x_ref"]
            load[order] = ck["stability_load"]
            if "impulse" in ck:
                impulse[order] = ck["impulse"]
            acc = saved_accumulators(ck)
            part[:OVERLAP_EXCESS, body.start] = acc[:OVERLAP_EXCESS]  # the saved totals, carried by one grain
            part[WORK_BOX, body.start] = acc[WORK_BOX]
            self.rebuilds = max(self.rebuilds, int(ck.get("rebuilds", 0)))
            if "strain_rate" in ck:
                self.set_strain_rate(ck["strain_rate"], b)
            self._frame[b, SCALES:SCALES + 3] = ck.get("box_scale", 1.0)
        rows, cols = np.concatenate(rows), np.concatenate(cols)
        by_row = np.argsort(rows, kind="stable")
        counts = np.bincount(rows, minlength=self.n)
        self.slots = max(self.slots, _slots_for(int(counts.max(initial=0))))
        slot = np.arange(len(rows)) - np.repeat(np.cumsum(counts) - counts, counts)
        nbr = np.zeros((self.slots, self.n), np.int32)
        table_shifts = np.zeros((3, self.slots, self.n), np.int8)
        memory = np.zeros((N_MEMORY, self.slots, self.n), np.float32)
        r = rows[by_row]
        nbr[slot, r] = cols[by_row]
        table_shifts[:, slot, r] = np.concatenate(shifts)[by_row].T
        memory[:, slot, r] = np.concatenate(mem)[by_row].T
        history = np.zeros(self._history_shape())
        if self.law.N_HISTORY:
            history[slot, :, r] = np.concatenate(hist)[by_row]
        self._nbr, self._shifts, self._memory, self._history = (self._to_device(a) for a in
                                                                (nbr, table_shifts, memory, history))
        self._pair_out = self._buffer("pair_out", (k.PAIR_ROWS, self.slots, self.n), np.float64)
        self._ints[k.NCOUNT].copy_to_device(counts.astype(np.int32))
        self._filled = int(counts.max(initial=0))
        for row, a in ((k.X_REF, x_ref), (k.IMPULSE, impulse)):
            self._g[row:row + 3].copy_to_device(np.ascontiguousarray(a.T))
        self._part = self._to_device(part)
        self._put_frame()
        self._set_loads(self._friction_norms(), load)

    def _saved_history(self, ck: dict) -> np.ndarray:
        """A checkpoint's per-pair history (pairs, the law's HISTORY rows) as either engine
        saves it; ValueError if the law has one and the file lacks it."""
        n_history = self.law.N_HISTORY
        if not n_history:
            return np.zeros((len(ck["pair_i"]), 0))
        if "pair_history" not in ck or np.shape(ck["pair_history"])[1:] != (n_history,):
            raise ValueError("the checkpoint has no per-pair history of this contact law (written by another "
                             "law or backend)")
        return np.asarray(ck["pair_history"], dtype=np.float64)
