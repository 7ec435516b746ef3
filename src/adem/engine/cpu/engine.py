"""The CPU engine: the compiled kernels of ``kernels`` on the grains in space order, with
their pair list, work chunks, halos and pair memory (everything Simulation must not see)."""
from __future__ import annotations

import math
import os
import time

import numba
import numpy as np

from ...model import contact, law
from ...state import State
from ..base import N_ACC, NEEDS_REBUILD, OK, Engine, carried_history, saved_accumulators
from ..frame import LENGTHS, SCALES, new_frame, set_rates
from ..geometry import box_with_lengths, check_box, shifts_in_lengths
from . import kernels, neighbors, reorder

# A second thread pays from about 1000 grains on: at 1042 grains 40 against 53 ns per
# grain-step, at 380 grains 66 against 62 (2 cores, the quick impact, best of 3).
GRAINS_PER_THREAD = 500


def default_threads(n_grains: int) -> int:
    """One thread per GRAINS_PER_THREAD grains, at least one, at most all cores."""
    return max(1, min(numba.config.NUMBA_NUM_THREADS, n_grains // GRAINS_PER_THREAD))


# While other processes keep cores busy, every parallel loop of a step waits at its end
# for the thread the OS has descheduled (a step of a 30k-grain body is shorter than a
# time slice), whatever the chunking: on 2 cores beside one busy process 2 threads ran at
# 0.30 of their speed alone, 1 thread at 0.50 (benchmarks/README.md, bench_load.py).  So
# the engine runs fewer threads while the other processes use more than half a core of
# the ones it needs; the thread count changes no bit of the results.
LOOK_SECONDS = 0.2           # the least time between two looks at the load
BATCH_GRAIN_STEPS = 5e6      # grain-steps per kernel call while it may adapt (≈ 0.1–0.5 s)
MIN_BATCH_STEPS = 50


class CoreShare:
    """How many of ``threads`` threads to run: as many as there are cores that other
    processes leave free (rounded), at least one.  The other processes' use is the CPU
    time /proc/stat counts as busy (steal included) less this process's own, over the time
    since the last look.  Without /proc/stat, or with ADEM_ADAPT_THREADS=0, always
    ``threads``."""

    def __init__(self, threads: int):
        self.threads = threads
        self.active = threads
        self.cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        self.cpus = os.cpu_count() or self.cores
        self.enabled = threads > 1 and os.environ.get("ADEM_ADAPT_THREADS", "1") != "0" and self._busy() is not None
        self._hz = os.sysconf("SC_CLK_TCK") if self.enabled else 100
        self._mark = self._sample() if self.enabled else None

    @staticmethod
    def _busy():
        """Busy CPU time of all CPUs so far [clock ticks] (user, nice, system, irq, softirq, steal)."""
        try:
            with open("/proc/stat") as fh:
                v = fh.readline().split()
            return sum(int(v[k]) for k in (1, 2, 3, 6, 7, 8))
        except (OSError, ValueError, IndexError):
            return None

    def _sample(self):
        return time.monotonic(), time.process_time(), self._busy()

    def others(self) -> float | None:
        """Cores the other processes kept busy since the last look (None if too soon);
        starts the next interval."""
        if not self.enabled:
            return None
        now = self._sample()
        wall = now[0] - self._mark[0]
        if wall < LOOK_SECONDS or now[2] is None:
            return None
        used = (now[2] - self._mark[2]) / self._hz - (now[1] - self._mark[1])
        self._mark = now
        return max(0.0, used / wall)

    def update(self) -> int:
        """The thread count to run next."""
        others = self.others()
        if others is not None:
            free = min(self.cores, self.cpus - others)
            self.active = max(1, min(self.threads, math.floor(free + 0.5)))
        return self.active


class CpuEngine(Engine):
    """Numba kernels on the CPU (kernels.py has how a step runs).

    threads : the most Numba threads to use (default: one per 500 grains, at most all
        cores); fewer while other processes keep cores busy (CoreShare; ADEM_ADAPT_THREADS=0
        turns that off).  The work chunks are fixed by the system (kernels.chunk_count), not
        by the thread count, so the results are the same bits on any number of threads; a
        checkpoint keeps its chunk count (files from before that: their thread count then).
    """

    name = "cpu"

    def __init__(self, state: State, forces, torques, external_force, params, *, dt: float, skin: float,
                 max_overlap: float, threads: int | None = None, rebuild_every_step: bool = False,
                 checkpoint: dict | None = None, strain_rate=None):
        n = len(state)
        self.threads = int(threads) if threads is not None else default_threads(n)
        if not 1 <= self.threads <= numba.config.NUMBA_NUM_THREADS:
            raise ValueError(f"threads must be in 1..{numba.config.NUMBA_NUM_THREADS}, got {threads!r}")
        check_box(state.box, float(state.radii.max()), skin)
        self._box = state.box
        self._periodic = np.array(state.box.periodic, dtype=np.uint8)
        # the box as the kernels see it (adem.engine.frame); self._lengths is its lengths' view
        self._frame = new_frame(state.box.lengths)
        self._lengths = self._frame[LENGTHS:LENGTHS + 3]
        self._rmax = float(state.radii.max())
        self.params = params
        self._law = law.module_of(params)
        self.dt = dt
        self.skin = skin
        self.set_strain_rate(np.zeros(3) if strain_rate is None else strain_rate)
        self.max_overlap = max_overlap
        self.rebuild_every_step = rebuild_every_step
        # the work chunks: fixed by the first pair list (kernels.chunk_count), or the
        # checkpoint's (those of files written before it was fixed so: the thread count then)
        self.n_chunks = None if checkpoint is None or "n_chunks" not in checkpoint else int(checkpoint["n_chunks"])
        self._cur = np.zeros(1, dtype=np.int64)  # which set of self._memory holds the last evaluation
        self.cores = CoreShare(self.threads)
        self.thread_steps: dict[int, int] = {}  # steps advanced on each thread count
        if checkpoint is None:
            self._acc = np.zeros(N_ACC)
            self.rebuilds = 0
            self._g = _Grains(state, forces, torques, external_force, np.arange(n))
            self._rebuild(close=False)
            self._start_loads()
        else:
            self._restore(state, forces, torques, external_force, checkpoint)
        self._step_kernel(0, False)  # compiled (or loaded from the cache) now, not in the first run's time

    # ------------------------------------------------------------------ the pair list
    def _rebuild(self, close: bool = True) -> None:
        """Wrap into the box, re-order the grains in space, rebuild the pair list.  With
        ``close``, the pairs of the old list first book the rest of their dissipated work."""
        g = self._g
        if close:
            kernels.close_pairs(g.x, g.v, g.w, g.radii, *self._pair_list(), self.params,
                                self._memory[self._cur[0]], self._acc, self.dt)
            check_box(self.box(), self._rmax, self.skin)  # a shrinking box may have become too small
        kept = self._history_table() if self._law.N_HISTORY and getattr(self, "_pairs", None) is not None else None
        self._frame[SCALES:SCALES + 3] = 1.0
        lengths, periodic = self._lengths, self._periodic
        neighbors.wrap_positions(g.x, g.images, lengths, periodic)
        g.permute(neighbors.spatial_order(g.x, g.radii, lengths, periodic, self.skin))
        self._pairs = neighbors.build_pairs(g.x, g.radii, g.immobile, lengths, periodic, self.skin)
        self._x_ref = g.x.copy()
        self._chunk_pairs()
        self._memory = kernels.memory_rows(len(self._pairs[0]))
        self._history = kernels.history_rows(len(self._pairs[0]), self._law.N_HISTORY)
        if kept is not None:
            self._set_history_table(*kept)
        self.rebuilds += 1

    def _history_table(self) -> tuple:
        """(grain ids i, j of the listed pairs, their history of the last evaluation as a table)."""
        order = self._g.order
        return (order[self._pairs[0]], order[self._pairs[1]],
                kernels.memory_table(self._history[self._cur[0]], len(self._pairs[0])))

    def _set_history_table(self, old_i, old_j, table) -> None:
        """The history of the present pair list from an old list's (_history_table), matched by grain ids."""
        order = self._g.order
        kernels.set_memory_table(self._history[self._cur[0]], carried_history(
            old_i, old_j, table, order[self._pairs[0]], order[self._pairs[1]], self._law.ANTISYMMETRIC))

    def rebuild(self) -> None:
        self._rebuild()

    def _pair_list(self) -> tuple:
        """The pair list as the kernels take it: i, j (int32), the periodic shifts of j in
        units of the box (int8, x, y, z), the box frame (adem.engine.frame)."""
        return (*self._pairs, self._frame)

    def _pair_shifts(self) -> np.ndarray:
        """(pairs, 3) the periodic shifts of every listed pair's j [m]."""
        return np.stack(self._pairs[2:5], axis=1) * self._lengths

    # ------------------------------------------------------------------ the box
    def box(self):
        return box_with_lengths(self._box, self._lengths)

    def set_strain_rate(self, rates) -> None:
        # a law that holds pairs in contact out to a gap of reach(p) lists them from that much closer
        self._half_skin = (set_rates(self._frame, rates, self.dt, self.skin, self._rmax)
                           - 0.5 * self._law.reach(self.params))

    def impulses(self) -> np.ndarray:
        out = np.empty_like(self._g.impulse)
        out[self._g.order] = self._g.impulse
        return out

    def _start_loads(self) -> None:
        """Each grain's friction norm and the stability loads of its present contacts (the
        engine updates them at every force evaluation), for the limited friction."""
        g = self._g
        g.norm = math.sqrt(self.dt) * contact.grain_damping_norm(g.inv_m, g.inv_i, g.radii,
                                                               *law.module_of(self.params).damping_constants(self.params))
        pi, pj = self._pairs[:2]
        touching = self._overlaps() > 0.0
        g.load = contact.stability_loads(g.norm, pi[touching], pj[touching])
        g.load_next = np.zeros(len(g.x))

    def _chunk_pairs(self) -> None:
        """Split the pair list into the work chunks, with their halo buffers (the chunk
        count is set by the first list and then kept)."""
        if self.n_chunks is None:
            self.n_chunks = kernels.chunk_count(self._pairs[0], self._pairs[1], len(self._g.x))
        if getattr(self, "_counts", None) is None or len(self._counts) != self.n_chunks:
            self._chunk_acc = np.zeros((self.n_chunks, kernels._N_CHUNK_ACC))
            self._scratch = kernels.scratch_buffer(self.n_chunks)
            self._counts = np.zeros((self.n_chunks, 2), dtype=np.int64)  # per chunk: non-finite, moved grains
        self._bounds, self._owner_end, halo, self._reached = kernels.pair_chunks(self._pairs[0], self._pairs[1],
                                                                               len(self._g.x), self.n_chunks)
        self._halo_f = np.zeros((self.n_chunks, halo, 4))  # force (3) and stability load
        self._halo_t = np.zeros((self.n_chunks, halo, 3))

    def set_chunks(self, n_chunks: int) -> None:
        """Split the work into ``n_chunks`` chunks from now on instead of the system's
        count (kernels.chunk_count): for tests of the chunk and halo scheme.  Another count
        changes the last bits of the results."""
        self.n_chunks = int(n_chunks)
        self._chunk_pairs()

    def _overlaps(self) -> np.ndarray:
        """δ = R_i + R_j − |x_j − x_i| (minimum image) of every listed pair [m] (NumPy)."""
        g = self._g
        pi, pj = self._pairs[:2]
        d = g.x[pj] - g.x[pi] + self._pair_shifts()
        return g.radii[pi] + g.radii[pj] - np.linalg.norm(d, axis=1)

    def pair_overlaps(self) -> tuple:
        order = self._g.order
        return order[self._pairs[0]], order[self._pairs[1]], self._overlaps()

    def stability_loads(self) -> np.ndarray:
        out = np.empty_like(self._g.load)
        out[self._g.order] = self._g.load
        return out

    # ------------------------------------------------------------------ stepping
    def evaluate(self) -> int:
        g = self._g
        numba.set_num_threads(self.cores.update())
        return kernels.evaluate_forces(g.x, g.v, g.w, g.f, g.t, g.f_ext, g.has_ext, g.radii, g.immobile,
                                       *self._pair_list(), self._bounds, self.params, self._memory, self._history,
                                       self._cur, g.norm,
                                       g.load, g.load_next, self._owner_end, self._halo_f, self._halo_t,
                                       self._scratch, self._chunk_acc, self._counts, self._acc, self.max_overlap)

    def _step_kernel(self, nsteps: int, resume: bool) -> tuple:
        """kernels.advance on this engine's arrays: (completed steps, status)."""
        g = self._g
        return kernels.advance(
            nsteps, resume, self.rebuild_every_step, self.dt, g.x, g.v, g.w, g.f, g.t, g.f_ext, g.has_ext,
            g.inv_m, g.inv_i, g.radii, g.immobile, self._x_ref, self._half_skin, *self._pair_list(), self._bounds,
            self._reached, self.params, self._memory, self._history, self._cur, g.norm, g.load, g.load_next,
            self._owner_end,
            self._halo_f, self._halo_t, self._scratch, self._chunk_acc, self._counts, self._acc, self.max_overlap,
            g.impulse)

    def advance(self, nsteps: int) -> tuple[int, int]:
        # in batches while the thread count may change: a batch's end costs one more
        # sweep of the grains (the fused end and start of a step split in two)
        batch = max(MIN_BATCH_STEPS, int(BATCH_GRAIN_STEPS / len(self._g.x))) if self.cores.enabled else nsteps
        resume = False
        done = 0
        while nsteps > 0:
            threads = self.cores.update()
            numba.set_num_threads(threads)
            completed, status = self._step_kernel(min(nsteps, batch), resume)
            self.thread_steps[threads] = self.thread_steps.get(threads, 0) + completed
            done += completed
            nsteps -= completed
            if status == NEEDS_REBUILD:
                self._rebuild()
                resume = True
            elif status != OK:
                return done, status
            else:
                resume = False
        return done, OK

    # ------------------------------------------------------------------ state and observables
    def kinetic_energies(self) -> tuple[float, float]:
        g = self._g
        return kernels.kinetic_energies(g.v, g.w, g.masses, g.inertia)

    def accumulators(self) -> np.ndarray:
        return self._acc.copy()

    def pull(self, state: State, forces, torques) -> None:
        self._g.pull(state, forces, torques)
        state.box = self.box()

    def take_up(self, state: State, forces, torques, external_force) -> bool:
        if not self._g.differs(state, external_force):
            return False
        impulses = self.impulses()
        self._g = _Grains(state, forces, torques, external_force, self._g.order)  # same order: same pair ids
        self._g.impulse = impulses[self._g.order]
        self._rebuild(close=False)
        self._start_loads()
        return True

    # ------------------------------------------------------------------ snapshots and checkpoints
    def snapshot(self) -> dict:
        return dict(grains=self._g.copy(), acc=self._acc.copy(), frame=self._frame.copy(), pairs=self._pairs,
                    x_ref=self._x_ref,
                    chunks=(self._bounds, self._owner_end, self._halo_f, self._halo_t, self._reached),
                    memory=self._memory[self._cur[0]].copy(), history=self._history[self._cur[0]].copy(),
                    cur=self._cur.copy(), rebuilds=self.rebuilds)

    def restore(self, snap: dict) -> None:
        self._g = snap["grains"]
        self._acc[:] = snap["acc"]
        self._frame[:] = snap["frame"]
        self._pairs, self._x_ref = snap["pairs"], snap["x_ref"]
        self._bounds, self._owner_end, self._halo_f, self._halo_t, self._reached = snap["chunks"]
        self._cur[:] = snap["cur"]
        self._memory = kernels.memory_rows(len(self._pairs[0]))  # the other set is written before it is read
        self._memory[self._cur[0]] = snap["memory"]
        self._history = kernels.history_rows(len(self._pairs[0]), self._law.N_HISTORY)
        self._history[self._cur[0]] = snap["history"]
        self.rebuilds = snap["rebuilds"]
        self._halo_f[:] = 0.0
        self._halo_t[:] = 0.0

    def checkpoint(self) -> tuple[dict, dict]:
        arrays = {"acc": self._acc, "x_ref": self._x_ref, "order": self._g.order,
                  "pair_memory": kernels.memory_table(self._memory[self._cur[0]], len(self._pairs[0])),
                  "stability_load": self._g.load, "pair_i": self._pairs[0], "pair_j": self._pairs[1],
                  "impulse": self._g.impulse, "box_scale": self._frame[SCALES:SCALES + 3].copy()}
        if self._law.N_HISTORY:
            arrays["pair_history"] = kernels.memory_table(self._history[self._cur[0]], len(self._pairs[0]))
        # the shifts saved in m, as files before int8 shifts had them
        arrays["shift_x"], arrays["shift_y"], arrays["shift_z"] = self._pair_shifts().T
        return arrays, {"n_chunks": self.n_chunks, "rebuilds": self.rebuilds}

    def _restore(self, state: State, forces, torques, external_force, ck: dict) -> None:
        self._g = _Grains(state, forces, torques, external_force, ck["order"])
        self._acc = saved_accumulators(ck)
        self._x_ref = np.ascontiguousarray(ck["x_ref"])
        if "impulse" in ck:
            self._g.impulse = np.ascontiguousarray(ck["impulse"], dtype=np.float64)
        if "box_scale" in ck:
            self._frame[SCALES:SCALES + 3] = ck["box_scale"]
        zero = np.zeros(len(ck["pair_i"]))
        self._pairs = (ck["pair_i"].astype(np.int32), ck["pair_j"].astype(np.int32),
                       *(shifts_in_lengths(ck.get(name, zero), length)
                         for name, length in zip(("shift_x", "shift_y", "shift_z"), self._lengths)))
        self._chunk_pairs()
        self._start_loads()
        if "stability_load" in ck:  # files written before the limited friction recompute them
            self._g.load = np.ascontiguousarray(ck["stability_load"])
        self._memory = kernels.memory_rows(len(self._pairs[0]))
        kernels.set_memory_table(self._memory[0], ck["pair_memory"])  # saved as (pairs, N_MEMORY)
        self._history = kernels.history_rows(len(self._pairs[0]), self._law.N_HISTORY)
        if self._law.N_HISTORY:
            if "pair_history" not in ck or np.shape(ck["pair_history"])[1:] != (self._law.N_HISTORY,):
                raise ValueError("the checkpoint has no per-pair history of this contact law (written by another "
                                 "law or backend)")
            kernels.set_memory_table(self._history[0], np.asarray(ck["pair_history"], dtype=np.float64))
        self._cur[0] = 0
        self.rebuilds = int(ck["rebuilds"])


class _Grains:
    """Per-grain arrays in the engine's order (grains sorted in space at every neighbour
    rebuild); internal grain k is grain ``order[k]`` of the user's State."""

    _ARRAYS = ("x", "v", "w", "images", "radii", "densities", "immobile", "f", "t", "f_ext", "masses", "inertia",
               "inv_m", "inv_i", "order", "norm", "load", "load_next", "impulse")

    def __init__(self, state: State, forces, torques, f_ext, order):
        o = np.ascontiguousarray(order, dtype=np.int64)
        self.order = o.copy()
        self.x, self.v, self.w = state.positions[o], state.velocities[o], state.angular_velocities[o]
        self.images, self.radii, self.densities = state.images[o], state.radii[o], state.densities[o]
        self.immobile = state.immobile[o]
        self.w[self.immobile] = 0.0  # immobile grains keep their (prescribed) velocity, and do not spin
        self.f, self.t, self.f_ext = forces[o], torques[o], np.ascontiguousarray(f_ext, dtype=np.float64)[o]
        self.has_ext = bool(np.any(self.f_ext != 0.0))  # else the kernels need not read f_ext
        masses, inertia = state.masses[o], state.moments_of_inertia[o]
        # 0 for immobile grains: the kinetic energies count the mobile ones only (a
        # prescribed grain's is given), and forces do not move them
        self.masses, self.inertia = np.where(self.immobile, 0.0, masses), np.where(self.immobile, 0.0, inertia)
        self.inv_m = np.where(self.immobile, 0.0, 1.0 / masses)
        self.inv_i = np.where(self.immobile, 0.0, 1.0 / inertia)
        self.impulse = np.zeros((len(o), 3))  # of the prescribed grains [N s] (kernels._kick_drift_grain)
        # friction norms and stability loads (CpuEngine._start_loads), the next loads' sums
        self.norm, self.load, self.load_next = np.zeros(len(o)), np.zeros(len(o)), np.zeros(len(o))

    def permute(self, perm) -> None:
        for name in self._ARRAYS:
            setattr(self, name, getattr(self, name)[perm])

    # What the kernels and a neighbour rebuild change in place; the other arrays are only
    # ever replaced (permute, CpuEngine._start_loads), never written into.
    _CHANGED_IN_PLACE = ("x", "v", "w", "images", "f", "t", "load", "load_next", "impulse")

    def copy(self) -> "_Grains":
        """A copy that owns the arrays the engine changes in place and shares the others."""
        new = _Grains.__new__(_Grains)
        for name in self._ARRAYS:
            a = getattr(self, name)
            setattr(new, name, a.copy() if name in self._CHANGED_IN_PLACE else a)
        new.has_ext = self.has_ext
        return new

    def pull(self, state: State, forces, torques) -> None:
        """Write the engine's arrays back into the user's order."""
        for user, mine in ((state.positions, self.x), (state.velocities, self.v), (state.angular_velocities, self.w),
                           (state.images, self.images), (forces, self.f), (torques, self.t)):
            reorder.scatter_rows(user, self.order, mine)

    def differs(self, state: State, f_ext) -> bool:
        """Whether the user's arrays no longer match the engine's."""
        pairs = ((state.positions, self.x), (state.velocities, self.v), (state.angular_velocities, self.w),
                 (state.images, self.images), (state.radii, self.radii), (state.densities, self.densities),
                 (state.immobile, self.immobile), (f_ext, self.f_ext))
        return not all(reorder.rows_match(user, self.order, mine) for user, mine in pairs)
