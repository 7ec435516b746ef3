"""The run loop: a State, the contact law's constants, the neighbour list, observers and
checkpoints.  SI units throughout.

    sim = Simulation(state, material=Material.silica(), dt=2.5e-11)
    sim.attach(lambda s: print(s.time, s.observables()["kinetic"]), every=1000)
    sim.run(10_000)
"""
from __future__ import annotations

import dataclasses
import math
import os

import numba
import numpy as np

from . import __version__
from .engine import cpu, neighbors, reorder
from .model import contact
from .model.material import Material, equilibrium_overlap
from .state import State

__all__ = ["Simulation", "SimulationUnstable"]

LEVER_ARMS = {"radius": 0.0, "contact": 1.0}
FRICTION_SCHEMES = ("explicit", "limited")
# The "limited" friction keeps the bound S of contact.stability_loads on Δt λ below this
# (the explicit viscous update is stable for Δt λ < 2).
STABILITY_BOUND = 1.9


# A second thread pays from about 1000 grains on: at 1042 grains 40 against 53 ns per
# grain-step, at 380 grains 66 against 62 (2 cores, the quick impact, best of 3).
GRAINS_PER_THREAD = 500
MAX_DT_OMEGA = 0.5  # largest Δt·ω of a bond at δ_eq accepted (model.md's 50 ps gives 0.03)


def default_threads(n_grains: int) -> int:
    """One thread per GRAINS_PER_THREAD grains, at least one, at most all cores."""
    return max(1, min(numba.config.NUMBA_NUM_THREADS, n_grains // GRAINS_PER_THREAD))


class SimulationUnstable(RuntimeError):
    """The integration blew up (non-finite force or an overlap beyond the allowed fraction).
    The simulation's state has been restored to the last good one."""


@dataclasses.dataclass
class _Observer:
    callback: object
    every: int


class Simulation:
    """Adhesive grains integrated with velocity Verlet.

    state : State (mobile and immobile grains).  wall : optional State of immobile grains
        appended to ``state``.
    material : Material (default silica).  dt : time step [s] (default 25 ps, README "Viscous friction").
    skin : Verlet skin [m] (default 0.1 R); the list is rebuilt when a grain has moved
        more than skin/2 since the last build.
    threads : Numba threads (default: one per 500 grains, at most all cores; below that
        the per-step synchronisation costs more than a second thread gains); also fixes
        the number of work chunks, and results are bitwise reproducible for a given count.
    lever_arm : "radius" (model.md: torques with lever R_i) or "contact" (R_i − δ/2, the
        distance to the contact point, which conserves angular momentum exactly).
    friction : "limited" (default: the damping constants of a contact are scaled down
        where the explicit update could turn unstable, see adem.model.contact.
        stability_loads; stable for any number of contacts) or "explicit" (model.md as
        written: −η u capped, unstable in grains with three or more sliding contacts).
    max_initial_overlap : a ValueError is raised if two grains start overlapping by more
        than this fraction of the smaller radius.
    max_overlap : the run stops with SimulationUnstable if an overlap exceeds this fraction
        of the smaller radius.
    rebuild_every_step : rebuild the neighbour list at every step (for checks).
    check_time_step : refuse a dt that cannot resolve a bond's oscillation (Δt ω > 0.5).
    """

    def __init__(self, state: State, material: Material | None = None, dt: float = 2.5e-11, *,
                 wall: State | None = None, skin: float | None = None, threads: int | None = None,
                 lever_arm: str = "radius", friction: str = "limited", max_initial_overlap: float = 0.01,
                 max_overlap: float = 0.5,
                 rebuild_every_step: bool = False, check_time_step: bool = True, _checkpoint: dict | None = None):
        if not isinstance(state, State):
            raise TypeError(f"state must be an adem.State, got {type(state).__name__}")
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a finite time step > 0 s, got {dt!r}")
        if friction not in FRICTION_SCHEMES:
            raise ValueError(f"friction must be one of {FRICTION_SCHEMES}, got {friction!r}")
        if lever_arm not in LEVER_ARMS:
            raise ValueError(f"lever_arm must be one of {sorted(LEVER_ARMS)}, got {lever_arm!r}")
        for name, value in (("max_initial_overlap", max_initial_overlap), ("max_overlap", max_overlap)):
            if not (isinstance(value, (int, float)) and 0 < value <= 1):
                raise ValueError(f"{name} must be a fraction of the radius in (0, 1], got {value!r}")
        self.material = material if material is not None else Material.silica()
        if not isinstance(self.material, Material):
            raise TypeError(f"material must be an adem.Material, got {type(self.material).__name__}")
        self.state = State.concatenate([state, wall], renumber=False) if wall is not None else state
        if len(self.state) == 0:
            raise ValueError("state has no grains")
        self.dt = float(dt)
        self.skin = 0.1 * self.material.radius if skin is None else float(skin)
        if not (math.isfinite(self.skin) and self.skin > 0):
            raise ValueError(f"skin must be a length > 0 m, got {skin!r}")
        self.threads = int(threads) if threads is not None else default_threads(len(self.state))
        if not 1 <= self.threads <= numba.config.NUMBA_NUM_THREADS:
            raise ValueError(f"threads must be in 1..{numba.config.NUMBA_NUM_THREADS}, got {threads!r}")
        self.lever_arm = lever_arm
        self.friction = friction
        self.max_overlap = float(max_overlap)
        self.rebuild_every_step = bool(rebuild_every_step)
        self.check_time_step = bool(check_time_step)
        neighbors.check_box(self.state.box.lx, self.state.box.ly, float(self.state.radii.max()), self.skin)
        if check_time_step:
            self._check_time_step()

        m = self.material
        eta_t, eta_r, eta_w = m.damping()
        self.params = np.array([m.reduced_modulus, m.shear_modulus, m.damping_time, m.gamma_eff,
                                m.rolling_length, eta_t, eta_r, eta_w, LEVER_ARMS[lever_arm],
                                1.0 / STABILITY_BOUND if friction == "limited" else 0.0])
        n = len(self.state)
        self.n_chunks = self.threads if _checkpoint is None else _checkpoint["n_chunks"]
        self._chunk_acc = np.zeros((self.n_chunks, cpu._N_CHUNK_ACC))
        self._scratch = cpu.scratch_buffer(self.n_chunks)
        self._cur = np.zeros(1, dtype=np.int64)  # which set of self._memory holds the last evaluation
        self._counts = np.zeros((self.n_chunks, 2), dtype=np.int64)  # per chunk: non-finite, moved grains
        self._observers: list[_Observer] = []
        if _checkpoint is None:
            self.forces = np.zeros((n, 3))
            self.torques = np.zeros((n, 3))
            self.external_force = np.zeros((n, 3))
            self._acc = np.zeros(cpu.N_ACC)
            self.step = 0
            self.rebuilds = 0
            self._g = _Grains(self.state, self.forces, self.torques, self.external_force, np.arange(n))
            self._rebuild(close=False)
            self._start_loads()
            self._check_initial_overlaps(max_initial_overlap)
            self._evaluate_forces()
        else:
            self._restore(_checkpoint)
        self._step_kernel(0, False)  # compiled (or loaded from the cache) now, not in the first run's time

    # ------------------------------------------------------------------ set-up
    @property
    def time(self) -> float:
        """Simulated time [s]."""
        return self.step * self.dt

    def launch(self, velocity) -> None:
        """Give every mobile grain the velocity (3,) [m/s] and no rotation."""
        velocity = np.asarray(velocity, dtype=np.float64)
        if velocity.shape != (3,) or not np.all(np.isfinite(velocity)):
            raise ValueError(f"velocity must be a finite (vx, vy, vz) in m/s, got {velocity!r}")
        mobile = ~self.state.immobile
        self.state.velocities[mobile] = velocity
        self.state.angular_velocities[mobile] = 0.0
        self._sync_in()

    def attach(self, callback, every: int = 1000) -> None:
        """Call ``callback(sim)`` every ``every`` steps (and never between them).  Callbacks
        read ``sim.state`` and ``sim.observables()``; they must not modify the state."""
        if not (isinstance(every, int) and every > 0):
            raise ValueError(f"every must be a positive number of steps, got {every!r}")
        self._observers.append(_Observer(callback, every))

    def _rebuild(self, close: bool = True) -> None:
        """Wrap into the box, re-order the grains in space, rebuild the pair list.  With
        ``close``, the pairs of the old list first book the rest of their dissipated work."""
        g = self._g
        box = self.state.box
        if close:
            cpu.close_pairs(g.x, g.v, g.w, g.radii, *self._pair_list(), self.params, self._memory[self._cur[0]],
                            self._acc, self.dt)
        neighbors.wrap_positions(g.x, g.images, box.lx, box.ly)
        g.permute(neighbors.spatial_order(g.x, g.radii, box.lx, box.ly, self.skin))
        self._pairs = neighbors.build_pairs(g.x, g.radii, g.immobile, box.lx, box.ly, self.skin)
        self._x_ref = g.x.copy()
        self._chunk_pairs()
        self._memory = cpu.memory_rows(len(self._pairs[0]))
        self.rebuilds += 1

    def _pair_list(self) -> tuple:
        """The pair list as the kernels take it: i, j (int32), the periodic shifts of j in
        units of the box (int8), the box lengths lx, ly [m]."""
        return (*self._pairs, self.state.box.lx, self.state.box.ly)

    def _pair_shifts(self) -> tuple:
        """The periodic shifts (x, y) of every listed pair's j [m]."""
        return self._pairs[2] * self.state.box.lx, self._pairs[3] * self.state.box.ly

    def _start_loads(self) -> None:
        """Each grain's friction norm and the stability loads of its present contacts (the
        engine updates them at every force evaluation), for the limited friction."""
        g = self._g
        g.norm = math.sqrt(self.dt) * contact.grain_damping_norm(g.inv_m, g.inv_i, g.radii, *self.params[5:8])
        pi, pj = self._pairs[:2]
        touching = self._pair_overlaps() > 0.0
        g.load = contact.stability_loads(g.norm, pi[touching], pj[touching])
        g.load_next = np.zeros(len(g.x))

    def _chunk_pairs(self) -> None:
        """Split the pair list into the work chunks, with their halo buffers."""
        self._bounds, self._owner_end, halo, self._reached = cpu.pair_chunks(self._pairs[0], self._pairs[1],
                                                                           len(self.state), self.n_chunks)
        self._halo_f = np.zeros((self.n_chunks, halo, 4))  # force (3) and stability load
        self._halo_t = np.zeros((self.n_chunks, halo, 3))

    def _check_time_step(self) -> None:
        """Refuse a Δt at which velocity Verlet cannot follow a bond's oscillation: the
        stiffness 2 M a of a bond at δ_eq between the two lightest grains must satisfy
        Δt ω < MAX_DT_OMEGA (Verlet itself turns unstable at Δt ω = 2)."""
        s = self.state
        mobile = ~s.immobile
        if not np.any(mobile):
            return
        k = int(np.argmin(np.where(mobile, s.masses, np.inf)))
        r_red = 0.5 * s.radii[k]
        delta = equilibrium_overlap(self.material.reduced_modulus, r_red, self.material.gamma_eff)
        stiffness = 2.0 * self.material.reduced_modulus * math.sqrt(r_red * delta)
        omega = math.sqrt(stiffness / (0.5 * s.masses[k]))
        if self.dt * omega > MAX_DT_OMEGA:
            raise ValueError(f"dt = {self.dt:.3g} s is too large: a bond at δ_eq oscillates at ω = {omega:.3g} rad/s "
                             f"(period {2 * math.pi / omega:.3g} s); dt must be below {MAX_DT_OMEGA / omega:.3g} s")

    def _pair_overlaps(self) -> np.ndarray:
        """δ = R_i + R_j − |x_j − x_i| (minimum image) of every listed pair [m] (NumPy)."""
        g = self._g
        pi, pj = self._pairs[:2]
        d = g.x[pj] - g.x[pi]
        sx, sy = self._pair_shifts()
        d[:, 0] += sx
        d[:, 1] += sy
        return g.radii[pi] + g.radii[pj] - np.linalg.norm(d, axis=1)

    def _check_initial_overlaps(self, fraction: float) -> None:
        g = self._g
        pi, pj = self._pairs[:2]
        overlap = self._pair_overlaps()
        ratio = overlap / np.minimum(g.radii[pi], g.radii[pj])
        if len(ratio) and ratio.max() > fraction:
            k = int(np.argmax(ratio))
            ids = self.state.ids[g.order[[pi[k], pj[k]]]]
            raise ValueError(
                f"positions: grains with ids {ids[0]} and {ids[1]} overlap by {overlap[k]:.3e} m "
                f"= {ratio[k]:.3g} of the smaller radius (max_initial_overlap = {fraction})")

    def _evaluate_forces(self) -> None:
        g = self._g
        self._set_threads()
        bad = cpu.evaluate_forces(g.x, g.v, g.w, g.f, g.t, g.f_ext, g.has_ext, g.radii, g.immobile, *self._pair_list(),
                                  self._bounds, self.params, self._memory, self._cur, g.norm, g.load, g.load_next,
                                  self._owner_end, self._halo_f, self._halo_t, self._scratch, self._chunk_acc,
                                  self._counts, self._acc, self.max_overlap)
        g.pull(self.state, self.forces, self.torques)
        if bad:
            raise SimulationUnstable(f"{bad} grains have a non-finite force at step {self.step}")

    def _sync_in(self) -> None:
        """Take up changes the user made to ``state`` or ``external_force`` between runs."""
        if self._g.differs(self.state, self.external_force):
            self._g = _Grains(self.state, self.forces, self.torques, self.external_force, self._g.order)
            self._rebuild(close=False)
            self._start_loads()
            self._evaluate_forces()

    def _set_threads(self) -> None:
        numba.set_num_threads(self.threads)

    # ------------------------------------------------------------------ running
    def run(self, steps: int | None = None, *, until=None, max_steps: int | None = None,
            max_time: float | None = None, check_every: int = 1000, progress: bool = False) -> int:
        """Advance ``steps`` steps, or until ``until(sim)`` is true (checked every
        ``check_every`` steps), capped by ``max_steps`` and ``max_time`` [s of simulated
        time, counted from now].  Returns the number of steps done.

        An instability raises SimulationUnstable; the state is then the last good one
        (at most ``check_every`` steps before the failure).
        """
        if steps is not None and not (isinstance(steps, (int, np.integer)) and steps >= 0):
            raise ValueError(f"steps must be a number of steps >= 0, got {steps!r}")
        if not (isinstance(check_every, int) and check_every > 0):
            raise ValueError(f"check_every must be a positive number of steps, got {check_every!r}")
        caps = [int(steps)] if steps is not None else []
        if max_steps is not None:
            caps.append(int(max_steps))
        if max_time is not None:
            caps.append(int(math.ceil(float(max_time) / self.dt - 1e-9)))
        if not caps:
            raise ValueError("run() needs steps, max_steps or max_time (until alone could run forever)")
        total = max(0, min(caps))
        self._sync_in()
        bar = _progress_bar(total, self.dt) if progress else None
        done = 0
        try:
            while done < total:
                chunk = min(total - done, check_every - self.step % check_every,
                            *(o.every - self.step % o.every for o in self._observers))
                self._advance(chunk)
                self._g.pull(self.state, self.forces, self.torques)
                done += chunk
                if bar is not None:
                    bar.set_postfix_str(f"t = {self.time:.4e} s", refresh=False)
                    bar.update(chunk)
                for o in self._observers:
                    if self.step % o.every == 0:
                        o.callback(self)
                if until is not None and self.step % check_every == 0 and until(self):
                    break
        finally:
            if bar is not None:
                bar.close()
        return done

    def _step_kernel(self, nsteps: int, resume: bool) -> tuple:
        """cpu.advance on this simulation's arrays: (completed steps, status)."""
        g = self._g
        return cpu.advance(
            nsteps, resume, self.rebuild_every_step, self.dt, g.x, g.v, g.w, g.f, g.t, g.f_ext, g.has_ext,
            g.inv_m, g.inv_i, g.radii, g.immobile, self._x_ref, 0.5 * self.skin, *self._pair_list(), self._bounds,
            self._reached, self.params, self._memory, self._cur, g.norm, g.load, g.load_next, self._owner_end,
            self._halo_f, self._halo_t, self._scratch, self._chunk_acc, self._counts, self._acc, self.max_overlap)

    def _steps(self, nsteps: int) -> int:
        """``nsteps`` steps of the kernel with the neighbour rebuilds they need, and no
        snapshot.  Returns cpu.OK, or the UNSTABLE status with ``self.step`` at the last
        completed step (the state is then suspect)."""
        resume = False
        while nsteps > 0:
            completed, status = self._step_kernel(nsteps, resume)
            self.step += completed
            nsteps -= completed
            if status == cpu.NEEDS_REBUILD:
                self._rebuild()
                resume = True
            elif status != cpu.OK:
                return status
            else:
                resume = False
        return cpu.OK

    def _advance(self, nsteps: int) -> None:
        good = self._snapshot()
        self._set_threads()
        status = self._steps(nsteps)
        if status != cpu.OK:
            failed_at = self.step + 1
            self._restore_snapshot(good)
            what = ("a non-finite force or torque" if status == cpu.UNSTABLE_NONFINITE else
                    f"an overlap beyond {self.max_overlap} of a grain radius")
            raise SimulationUnstable(
                f"the run went unstable at step {failed_at} (t = {failed_at * self.dt:.6e} s) with {what}; "
                f"the state was restored to step {self.step}. Reduce dt or check the input.")

    def _snapshot(self) -> dict:
        return dict(grains=self._g.copy(), acc=self._acc.copy(), pairs=self._pairs, x_ref=self._x_ref,
                    chunks=(self._bounds, self._owner_end, self._halo_f, self._halo_t, self._reached),
                    memory=self._memory[self._cur[0]].copy(), cur=self._cur.copy(), step=self.step)

    def _restore_snapshot(self, snap: dict) -> None:
        self._g = snap["grains"]
        self._acc[:] = snap["acc"]
        self._pairs, self._x_ref = snap["pairs"], snap["x_ref"]
        self._bounds, self._owner_end, self._halo_f, self._halo_t, self._reached = snap["chunks"]
        self._cur[:] = snap["cur"]
        self._memory = cpu.memory_rows(len(self._pairs[0]))  # the other set is written before it is read
        self._memory[self._cur[0]] = snap["memory"]
        self.step = snap["step"]
        self._g.pull(self.state, self.forces, self.torques)
        self._halo_f[:] = 0.0
        self._halo_t[:] = 0.0

    # ------------------------------------------------------------------ observables
    def observables(self) -> dict:
        """Energies [J], contact statistics and the wall force [N] at the present step."""
        g = self._g
        et, er = cpu.kinetic_energies(g.v, g.w, g.masses, g.inertia)
        a = self._acc
        dissipated = {f"dissipated_{name}": float(a[k]) for name, k in (
            ("normal", cpu.DISS_NORMAL), ("sliding", cpu.DISS_SLIDING), ("rolling", cpu.DISS_ROLLING),
            ("twisting", cpu.DISS_TWISTING))}
        total_dissipated = sum(dissipated.values())
        return {
            "step": self.step, "time": self.time,
            "kinetic_translational": et, "kinetic_rotational": er, "kinetic": et + er,
            "elastic": float(a[cpu.ELASTIC]), "adhesive": float(a[cpu.ADHESIVE]), **dissipated,
            "dissipated": total_dissipated,
            "total_energy": float(et + er + a[cpu.ELASTIC] + a[cpu.ADHESIVE] + total_dissipated),
            "contacts": int(a[cpu.CONTACTS]), "max_overlap": float(a[cpu.MAX_OVERLAP]),
            "wall_force": a[cpu.WALL_FX:cpu.WALL_FZ + 1].copy(),
        }

    # ------------------------------------------------------------------ checkpoints
    def save(self, path) -> None:
        """Write the complete state (enough to continue bitwise identically) to an HDF5
        file, atomically: a temporary file is renamed over ``path`` once complete."""
        import h5py

        path = os.fspath(path)
        tmp = f"{path}.tmp{os.getpid()}"
        with h5py.File(tmp, "w") as h:
            for name, arr in self.state.arrays().items():
                h.create_dataset(f"state/{name}", data=arr)
            for name, arr in (("forces", self.forces), ("torques", self.torques),
                              ("external_force", self.external_force), ("acc", self._acc),
                              ("x_ref", self._x_ref), ("order", self._g.order),
                              ("pair_memory", cpu.memory_table(self._memory[self._cur[0]], len(self._pairs[0]))),
                              ("stability_load", self._g.load)):
                h.create_dataset(f"sim/{name}", data=arr)
            # the shifts saved in m, as files before int8 shifts had them
            for name, arr in zip(("pair_i", "pair_j", "shift_x", "shift_y"), (*self._pairs[:2], *self._pair_shifts())):
                h.create_dataset(f"sim/{name}", data=arr)
            h.attrs["material"] = repr(self.material.to_dict())
            for name in ("dt", "skin", "threads", "n_chunks", "lever_arm", "friction", "max_overlap", "step",
                         "rebuilds"):
                h.attrs[name] = getattr(self, name)
            h.attrs["rebuild_every_step"] = self.rebuild_every_step
            h.attrs["check_time_step"] = self.check_time_step
            h.attrs["adem_version"] = __version__
            h.attrs["complete"] = True
        os.replace(tmp, path)

    @classmethod
    def load(cls, path, threads: int | None = None) -> "Simulation":
        """Read a file written by :meth:`save`.  The work-chunk count is the saved one, so a
        continued run is bitwise identical to an uninterrupted one."""
        import ast

        import h5py

        try:
            h = h5py.File(os.fspath(path), "r")
        except OSError as exc:
            raise ValueError(f"{path}: not a readable checkpoint ({exc})") from None
        with h:
            if not h.attrs.get("complete", False):
                raise ValueError(f"{path}: incomplete checkpoint")
            state = State.from_arrays({k: h[f"state/{k}"][()] for k in h["state"]})
            ck = {k: h[f"sim/{k}"][()] for k in h["sim"]}
            attrs = dict(h.attrs)
        material = Material(**ast.literal_eval(attrs["material"]))
        ck["n_chunks"] = int(attrs["n_chunks"])
        ck["step"] = int(attrs["step"])
        ck["rebuilds"] = int(attrs["rebuilds"])
        return cls(state, material, float(attrs["dt"]), skin=float(attrs["skin"]),
                   threads=threads if threads is not None else min(int(attrs["threads"]),
                                                                   numba.config.NUMBA_NUM_THREADS),
                   lever_arm=str(attrs["lever_arm"]), friction=str(attrs["friction"]),
                   max_overlap=float(attrs["max_overlap"]),
                   rebuild_every_step=bool(attrs["rebuild_every_step"]),
                   check_time_step=bool(attrs.get("check_time_step", True)), _checkpoint=ck)

    def _restore(self, ck: dict) -> None:
        self.forces = np.ascontiguousarray(ck["forces"])
        self.torques = np.ascontiguousarray(ck["torques"])
        self.external_force = np.ascontiguousarray(ck["external_force"])
        self._g = _Grains(self.state, self.forces, self.torques, self.external_force, ck["order"])
        self._acc = np.ascontiguousarray(ck["acc"])
        self._x_ref = np.ascontiguousarray(ck["x_ref"])
        box = self.state.box
        self._pairs = (ck["pair_i"].astype(np.int32), ck["pair_j"].astype(np.int32),
                       np.rint(ck["shift_x"] / box.lx).astype(np.int8), np.rint(ck["shift_y"] / box.ly).astype(np.int8))
        self._chunk_pairs()
        self._start_loads()
        if "stability_load" in ck:  # files written before the limited friction recompute them
            self._g.load = np.ascontiguousarray(ck["stability_load"])
        self._memory = cpu.memory_rows(len(self._pairs[0]))
        cpu.set_memory_table(self._memory[0], ck["pair_memory"])  # saved as (pairs, N_MEMORY)
        self._cur[0] = 0
        self.step = ck["step"]
        self.rebuilds = ck["rebuilds"]


class _Grains:
    """Per-grain arrays in the engine's order (grains sorted in space at every neighbour
    rebuild); internal grain k is grain ``order[k]`` of the user's State."""

    _ARRAYS = ("x", "v", "w", "images", "radii", "densities", "immobile", "f", "t", "f_ext",
               "masses", "inertia", "inv_m", "inv_i", "order", "norm", "load", "load_next")

    def __init__(self, state: State, forces, torques, f_ext, order):
        o = np.ascontiguousarray(order, dtype=np.int64)
        self.order = o.copy()
        self.x, self.v, self.w = state.positions[o], state.velocities[o], state.angular_velocities[o]
        self.images, self.radii, self.densities = state.images[o], state.radii[o], state.densities[o]
        self.immobile = state.immobile[o]
        self.v[self.immobile] = 0.0
        self.w[self.immobile] = 0.0
        self.f, self.t, self.f_ext = forces[o], torques[o], np.ascontiguousarray(f_ext, dtype=np.float64)[o]
        self.has_ext = bool(np.any(self.f_ext != 0.0))  # else the kernels need not read f_ext
        self.masses, self.inertia = state.masses[o], state.moments_of_inertia[o]
        self.inv_m = np.where(self.immobile, 0.0, 1.0 / self.masses)
        self.inv_i = np.where(self.immobile, 0.0, 1.0 / self.inertia)
        # friction norms and stability loads (Simulation._start_loads), the next loads' sums
        self.norm, self.load, self.load_next = np.zeros(len(o)), np.zeros(len(o)), np.zeros(len(o))

    def permute(self, perm) -> None:
        for name in self._ARRAYS:
            setattr(self, name, getattr(self, name)[perm])

    # What the kernels and a neighbour rebuild change in place; the other arrays are only
    # ever replaced (permute, Simulation._start_loads), never written into.
    _CHANGED_IN_PLACE = ("x", "v", "w", "images", "f", "t", "load", "load_next")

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


def _progress_bar(total: int, dt: float):
    from tqdm import tqdm

    return tqdm(total=total, unit="step", unit_scale=True, dynamic_ncols=True, desc=f"dt = {dt:.3g} s")
