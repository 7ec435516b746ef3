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

from ._version import __version__
from .engine import BACKENDS, base, engine_class
from .model import law
from .model.material import Material
from .state import State

__all__ = ["Simulation", "SimulationUnstable"]

# the State's attributes (everything its methods read) that bring sim.state up to date
_STATE_FIELDS = frozenset(("positions", "velocities", "angular_velocities", "radii", "densities", "prescribed",
                           "images", "ids", "box"))

LEVER_ARMS = {"radius": 0.0, "contact": 1.0}
FRICTION_SCHEMES = ("explicit", "limited")
# The "limited" friction keeps the bound S of contact.stability_loads on Δt λ below this
# (the explicit viscous update is stable for Δt λ < 2).
STABILITY_BOUND = 1.9
MAX_DT_OMEGA = 0.5  # largest Δt·ω of the law's stiffest mode accepted (seed law at 50 ps: 0.03; docs/model.md, "Time step")


class SimulationUnstable(RuntimeError):
    """The integration blew up (non-finite force or an overlap beyond the allowed fraction).
    The simulation's state has been restored to the last good one."""


@dataclasses.dataclass
class _Observer:
    callback: object
    every: int


def _bring_up_to_date(state: "_EngineState") -> None:
    """Copy the engine's state into ``state`` if a run has moved it since the last copy."""
    fields = object.__getattribute__(state, "__dict__")
    pull = fields.get("_pull")
    if pull is not None:
        fields["_pull"] = None
        pull()


class _EngineState(State):
    """``Simulation.state``: a State that the engine brings up to date (positions,
    velocities, spins, images, box; with the forces and torques) when any of its attributes
    is first read or set after a run, so that a run copies nothing back that no one reads.
    While it waits (in a run's observers), all the arrays it holds are read-only: an array
    taken out before the run is not brought up to date until ``sim.state`` is read again,
    and a write into it raises rather than being lost; the end of a run brings it up to date.  Pickled (and copied) as a plain State."""

    def __getattribute__(self, name):
        if name in _STATE_FIELDS:
            _bring_up_to_date(self)
        return object.__getattribute__(self, name)

    def __setattr__(self, name, value) -> None:
        if name in _STATE_FIELDS:
            _bring_up_to_date(self)
        object.__setattr__(self, name, value)

    def __reduce__(self):
        return State.from_arrays, (self.arrays(),)

    @classmethod
    def of(cls, state: State) -> "_EngineState":
        """``state`` itself (no copy) as an _EngineState, up to date."""
        out = cls.__new__(cls)
        object.__getattribute__(out, "__dict__").update(vars(state), _pull=None)
        return out

    def waiting(self) -> bool:
        """Whether a run has moved the engine's state since it was last copied here."""
        return object.__getattribute__(self, "__dict__")["_pull"] is not None

    def wait_for(self, pull) -> None:
        """Call ``pull()`` (the engine's state into these arrays) before the next reading."""
        object.__getattribute__(self, "__dict__")["_pull"] = pull

    def unread(self, name: str):
        """Attribute ``name`` as it was last brought up to date (without a copy from the engine)."""
        return object.__getattribute__(self, name)


class Simulation:
    """Adhesive grains integrated with velocity Verlet.

    state : State (mobile and immobile grains).  wall : optional State of immobile grains
        appended to ``state``.  The simulation works on its own copy (``sim.state``): the
        States given are never changed, so one body can start several runs.
    material : Material (default silica).  dt : time step [s] (default: the contact law's DEFAULT_DT,
    25 ps for the seed's law, docs/model.md "Time step"; JKR + Wada: its section there).
    backend : "cpu" (default, Numba kernels) or "cuda" (numba-cuda kernels of the same law on
        one GPU; adem.engine.cuda).  Same state, observables and checkpoints on both.
    skin : Verlet skin [m] (default 0.1 R); the list is rebuilt when a grain has moved
        more than skin/2 since the last build.
    threads : CPU backend: the most Numba threads (default: one per 500 grains, at most all
        cores; below that the per-step synchronisation costs more than a second thread gains);
        fewer while other processes keep cores busy (ADEM_ADAPT_THREADS=0: always these).  The
        results are the same bits on any number of threads (the work chunks are the system's).
    lever_arm : "radius" (the reference model: torques with lever R_i) or "contact" (R_i − δ/2, the
        distance to the contact point, which conserves angular momentum exactly).
    friction : "limited" (default: the damping constants of a contact are scaled down
        where the explicit update could turn unstable, see adem.model.contact.
        stability_loads; stable for any number of contacts) or "explicit" (the reference model as
        written: −η u capped, unstable in grains with three or more sliding contacts).
    max_initial_overlap : a ValueError is raised if two grains start overlapping by more
        than this fraction of the smaller radius.
    max_overlap : the run stops with SimulationUnstable if an overlap exceeds this fraction
        of the smaller radius.
    contact : adem.Contact, the contact law by its parts (default ``Contact()``: the seed's
        law, model.md); ``self.params`` holds its parameters (adem.model.law).
    strain_rate : (3,) the box's strain rates d ln L / dt [1/s] along x, y, z (default none):
        a periodic box that deforms, L(t) = L(0) exp(ε̇ t) per axis (negative: shrinking; only
        along periodic axes).  Positions map affinely with the box each step, the stored
        velocities are peculiar (relative to the streaming flow ε̇ ⊙ x) and the contact law
        sees u_j − u_i + ε̇ ⊙ r_ij (the homogeneous-deformation scheme: the grains' inertia
        against the flow's change, of order ε̇ u, is left out, as SLLOD does for shear).
        ``observables()["work_box"]`` is the work the deformation has done; ``state.box``
        holds the lengths now.  Both backends.
    rebuild_every_step : rebuild the neighbour list at every step (for checks).
    check_time_step : refuse a dt that cannot resolve the law's stiffest mode (Δt ω > 0.5).

    Immobile grains move at the velocity they have (prescribed motion: a wall at rest, a
    piston), never moved by forces; ``group_force`` and ``group_work`` give the force on a
    group of them and the work it has done, ``observables()["work_prescribed"]`` all of it.
    The energy balance of a run: Δ total_energy = Δ (work_box + work_prescribed).

    The stepping itself is the engine's (``self.engine``, adem.engine.base.Engine): this
    class owns the state, the observers, save/load, the checks and the instability guard.
    ``state``, ``forces`` and ``torques`` are copied from the engine only when read after a
    run (an observer that reads only ``observables()`` copies no per-grain array): read
    them through ``sim`` (``sim.state.positions``) in an observer: an array taken out before
    the run is brought up to date only at the next reading of ``sim.state`` (until then it
    is read-only, so that a write into it raises instead of being lost).  When run()
    returns, every array of the state is current, held ones included.
    """

    def __init__(self, state: State, material: Material | None = None, dt: float | None = None, *,
                 wall: State | None = None, backend: str = "cpu", skin: float | None = None,
                 threads: int | None = None, lever_arm: str = "radius", friction: str = "limited",
                 max_initial_overlap: float = 0.01, max_overlap: float = 0.5,
                 rebuild_every_step: bool = False, check_time_step: bool = True, strain_rate=None,
                 contact: law.Contact | None = None, _checkpoint: dict | None = None):
        if not isinstance(state, State):
            raise TypeError(f"state must be an adem.State, got {type(state).__name__}")
        if dt is not None and not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a finite time step > 0 s (or None: the contact law's default), got {dt!r}")
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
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
        # its own State: the ones given (state, wall) are never changed
        self._state = _EngineState.of(State.concatenate([state, wall], renumber=False) if wall is not None
                                      else state.copy())
        if len(self._state) == 0:
            raise ValueError("state has no grains")
        self.contact = law.Contact() if contact is None else contact
        if not isinstance(self.contact, law.Contact):
            raise TypeError(f"contact must be an adem.Contact, got {type(self.contact).__name__}")
        self.dt = float(self.contact.module().DEFAULT_DT if dt is None else dt)
        self.backend = backend
        self.skin = 0.1 * self.material.radius if skin is None else float(skin)
        if not (math.isfinite(self.skin) and self.skin > 0):
            raise ValueError(f"skin must be a length > 0 m, got {skin!r}")
        self.lever_arm = lever_arm
        self.friction = friction
        self.max_overlap = float(max_overlap)
        self.rebuild_every_step = bool(rebuild_every_step)
        self.check_time_step = bool(check_time_step)
        self.params = self.contact.parameters(self.material, LEVER_ARMS[lever_arm],
                                              1.0 / STABILITY_BOUND if friction == "limited" else 0.0,
                                              float(self.state.radii.max()), float(self.state.radii.min()))
        if check_time_step:
            self._check_time_step()
        n = len(self.state)
        self._observers: list[_Observer] = []
        if _checkpoint is None:
            self._forces = np.zeros((n, 3))
            self._torques = np.zeros((n, 3))
            self.external_force = np.zeros((n, 3))
            self.step = 0
        else:
            self._forces = np.ascontiguousarray(_checkpoint["forces"])
            self._torques = np.ascontiguousarray(_checkpoint["torques"])
            self.external_force = np.ascontiguousarray(_checkpoint["external_force"])
            self.step = int(_checkpoint["step"])
        self._strain_rate = self._checked_strain_rate(strain_rate)
        if backend != "cpu" and threads is not None:
            raise ValueError(f"threads applies to the cpu backend only, not to backend = {backend!r}")
        self._threads = threads
        self.engine: base.Engine = self.new_engine(_checkpoint)
        self._external_seen = self.external_force.copy()  # as the engine has it (sync)
        if _checkpoint is None:
            self._check_initial_overlaps(max_initial_overlap)
            self._evaluate_forces()

    # ------------------------------------------------------------------ set-up
    @property
    def state(self) -> State:
        """The grains now (this simulation's own State; see the class docs on when it is copied
        from the engine)."""
        return self._state

    @property
    def forces(self) -> np.ndarray:
        """(N, 3) [N] the force on every grain at the last force evaluation."""
        _bring_up_to_date(self._state)
        return self._forces

    @property
    def torques(self) -> np.ndarray:
        """(N, 3) [N m] the torque on every grain at the last force evaluation."""
        _bring_up_to_date(self._state)
        return self._torques

    def new_engine(self, checkpoint: dict | None = None) -> base.Engine:
        """A new engine of this simulation's backend on its present state, forces and
        external forces, continuing ``checkpoint`` (an engine's checkpoint() arrays and
        attributes in one dict, as Simulation.load reads them) if given, else starting afresh."""
        options = dict(dt=self.dt, skin=self.skin, max_overlap=self.max_overlap,
                       rebuild_every_step=self.rebuild_every_step, checkpoint=checkpoint,
                       strain_rate=self._strain_rate if np.any(self._strain_rate != 0.0) else None)
        if self.backend == "cpu":
            options["threads"] = self._threads
        return engine_class(self.backend)(self.state, self.forces, self.torques, self.external_force, self.params,
                                          **options)

    def use_engine(self, engine: base.Engine) -> None:
        """Run on ``engine`` from now on: one that continues this simulation exactly where
        it is (its body in an ensemble's shared engine, adem.Ensemble, or new_engine() from
        the present engine's checkpoint)."""
        _bring_up_to_date(self._state)
        self.engine = engine

    @property
    def time(self) -> float:
        """Simulated time [s]."""
        return self.step * self.dt

    @property
    def threads(self) -> int | None:
        """The CPU engine's thread count (None on other backends)."""
        return getattr(self.engine, "threads", None)

    @property
    def rebuilds(self) -> int:
        """Neighbour-list builds so far."""
        return self.engine.rebuilds

    @property
    def strain_rate(self) -> np.ndarray:
        """(3,) the box's strain rates d ln L / dt [1/s] (a copy)."""
        return self._strain_rate.copy()

    def set_strain_rate(self, rates) -> None:
        """Deform the box at ``rates`` (3,) [1/s] from the next step on (zeros: stop)."""
        self._strain_rate = self._checked_strain_rate(rates)
        self.engine.set_strain_rate(self._strain_rate)

    def _checked_strain_rate(self, rates) -> np.ndarray:
        if rates is None:
            return np.zeros(3)
        rates = np.asarray(rates, dtype=np.float64)
        if rates.shape != (3,) or not np.all(np.isfinite(rates)):
            raise ValueError(f"strain_rate must be finite (ε̇x, ε̇y, ε̇z) in 1/s, got {rates!r}")
        for axis, (rate, periodic) in enumerate(zip(rates, self.state.box.periodic)):
            if rate != 0.0 and not periodic:
                raise ValueError(f"strain_rate: the box is open along {'xyz'[axis]}, which cannot deform "
                                 f"(got {rate!r} 1/s there)")
        return rates

    def launch(self, velocity) -> None:
        """Give every mobile grain the velocity (3,) [m/s] and no rotation."""
        velocity = np.asarray(velocity, dtype=np.float64)
        if velocity.shape != (3,) or not np.all(np.isfinite(velocity)):
            raise ValueError(f"velocity must be a finite (vx, vy, vz) in m/s, got {velocity!r}")
        mobile = ~self.state.immobile
        self.state.velocities[mobile] = velocity
        self.state.angular_velocities[mobile] = 0.0
        self.sync()

    def attach(self, callback, every: int = 1000) -> None:
        """Call ``callback(sim)`` every ``every`` steps (and never between them).  Callbacks
        read ``sim.state`` and ``sim.observables()``; they must not modify the state."""
        if not (isinstance(every, int) and every > 0):
            raise ValueError(f"every must be a positive number of steps, got {every!r}")
        self._observers.append(_Observer(callback, every))

    def _check_time_step(self) -> None:
        """Refuse a Δt at which velocity Verlet cannot follow the contact law's stiffest mode
        (its module's ``stiffest_mode``: for the seed's law a bond at δ_eq, for JKR + Wada
        the JKR normal oscillation or a spring) between the two lightest mobile grains:
        Δt ω must stay below MAX_DT_OMEGA (Verlet itself turns unstable at Δt ω = 2)."""
        s = self.state
        mobile = ~s.immobile
        if not np.any(mobile):
            return
        k = int(np.argmin(np.where(mobile, s.masses, np.inf)))
        mode, omega = self.contact.module().stiffest_mode(self.params, 0.5 * s.radii[k], s.masses[k])
        if self.dt * omega > MAX_DT_OMEGA:
            raise ValueError(f"dt = {self.dt:.3g} s is too large for the contact law {self.contact.normal} + "
                             f"{self.contact.friction}: its stiffest mode, the {mode} of two of the lightest grains, "
                             f"has ω = {omega:.3g} rad/s (period {2 * math.pi / omega:.3g} s); dt must be below "
                             f"{MAX_DT_OMEGA / omega:.3g} s (Δt ω < {MAX_DT_OMEGA})")

    def _check_initial_overlaps(self, fraction: float) -> None:
        pi, pj, overlap = self.engine.pair_overlaps()
        radii = self.state.radii
        ratio = overlap / np.minimum(radii[pi], radii[pj])
        if len(ratio) and ratio.max() > fraction:
            k = int(np.argmax(ratio))
            ids = self.state.ids[[pi[k], pj[k]]]
            raise ValueError(
                f"positions: grains with ids {ids[0]} and {ids[1]} overlap by {overlap[k]:.3e} m "
                f"= {ratio[k]:.3g} of the smaller radius (max_initial_overlap = {fraction})")

    def _evaluate_forces(self) -> None:
        bad = self.engine.evaluate()
        self._moved()
        if bad:
            raise SimulationUnstable(f"{bad} grains have a non-finite force at step {self.step}")

    def _moved(self) -> None:
        """The engine's state has changed: copy it into ``state``, ``forces`` and
        ``torques`` when they are next read, which stay read-only until then."""
        if not self._state.waiting():
            for a in self._copied_arrays():
                a.flags.writeable = False
            self._state.wait_for(self._pull)

    def _copied_arrays(self) -> list:
        """The arrays that are read-only while ``state`` waits for the engine's copy."""
        return [self._state.unread(name) for name in _STATE_FIELDS if name != "box"] + [self._forces, self._torques]

    def _pull(self) -> None:
        for a in self._copied_arrays():
            a.flags.writeable = True
        self.engine.pull(self._state, self._forces, self._torques)

    def sync(self) -> None:
        """Take up the changes made to ``state`` or ``external_force`` since the engine last
        saw them (the engine starts again from them: a fresh pair list, the forces evaluated
        anew); run() does this first."""
        if self._state.waiting() and np.array_equal(self.external_force, self._external_seen):
            return  # no one has read (or changed) the state since the engine moved it
        if self.engine.take_up(self.state, self.forces, self.torques, self.external_force):
            self._evaluate_forces()
        self._external_seen = self.external_force.copy()

    # ------------------------------------------------------------------ running
    def run(self, steps: int | None = None, *, until=None, max_steps: int | None = None,
            max_time: float | None = None, check_every: int = 1000, progress: bool = False) -> int:
        """Advance ``steps`` steps, or until ``until(sim)`` is true (checked every
        ``check_every`` steps), capped by ``max_steps`` and ``max_time`` [s of simulated
        time, counted from now].  Returns the number of steps done.

        An instability raises SimulationUnstable; the state is then the last good one
        (at most ``check_every`` steps before the failure).
        """
        total = total_steps(steps, max_steps, max_time, check_every, self.dt)
        return drive([self], lambda nsteps: advance_guarded([(self.engine, [self])], nsteps), total, check_every,
                     progress, stop=None if until is None else lambda at_check: until(self))

    # ------------------------------------------------------------------ observables
    def observables(self) -> dict:
        """Energies [J], contact statistics and the wall force [N] at the present step."""
        return {"step": self.step, "time": self.time,
                **base.observables(self.engine.accumulators(), self.engine.kinetic_energies()),
                "work_prescribed": self.group_work(self._state.unread("prescribed"))}

    def group_force(self, select) -> np.ndarray:
        """(3,) [N] the force on the selected grains (a boolean mask or indices) at the last
        force evaluation: the contact forces of the other grains plus the external forces
        (on a piston of immobile grains: the force the body exerts on it)."""
        return self.forces[select].sum(axis=0)

    def group_work(self, select) -> float:
        """The work [J] the selected prescribed (immobile) grains have done on the rest since
        step 0: −Σ v_i · ∫ F_i dt, F_i the force on grain i and v_i its constant velocity
        (mobile grains count 0)."""
        chosen = np.arange(len(self._forces))[select]
        impulses = self.engine.impulses()[select] if len(chosen) else np.zeros((0, 3))
        return -float(np.sum(self._prescribed_velocities(chosen) * impulses))

    def _prescribed_velocities(self, chosen: np.ndarray) -> np.ndarray:
        """state.velocities[chosen], copied from the engine only if a mobile grain is chosen:
        the engine never changes a prescribed grain's velocity (v + 0 · f) but for the sign
        of a zero (−0.0 + 0.0 = +0.0), which group_work's sum does not see (NumPy's sum of
        zeros is +0.0, whatever their signs; tests/test_lazy_state.py checks it)."""
        if self._state.waiting() and not np.all(self._state.unread("prescribed")[chosen]):
            return self.state.velocities[chosen]
        return self._state.unread("velocities")[chosen]

    def contact_forces(self) -> tuple:
        """(i, j, r_ij [m], F_ij [N]) of every contact of the last force evaluation: grain
        indices of ``state``, the branch x_j − x_i and the force on j from i
        (adem.engine.base.contact_forces)."""
        arrays, _ = self.engine.checkpoint()
        return base.contact_forces(self.state.positions, self.state.radii, arrays, self.params)

    def stress(self, volume: float | None = None, select=None):
        """The stress tensor of the grains (adem.analysis.compression.Stress, tension
        positive, P = −tr σ / 3): the virial of the contact forces plus the kinetic part
        Σ m v ⊗ v, over ``volume`` [m³] (default: the box's, if periodic in x, y and z).
        ``select``: a boolean mask of the grains whose kinetic part counts (default the
        mobile ones)."""
        from .analysis.compression import stress_tensor

        box = self.state.box
        if volume is None:
            if not all(box.periodic):
                raise ValueError("stress: give the volume [m³] of a box that is not periodic in x, y and z")
            volume = box.lx * box.ly * box.lz
        _, _, r, force = self.contact_forces()
        keep = ~self.state.immobile if select is None else np.asarray(select, dtype=bool)
        return stress_tensor(r, force, float(volume), self.state.masses[keep], self.state.velocities[keep])

    # ------------------------------------------------------------------ checkpoints
    def save(self, path) -> None:
        """Write the complete state (enough to continue bitwise identically on the same
        backend, and to round-off on the other) to an HDF5 file, atomically: a temporary
        file is renamed over ``path`` once complete."""
        import h5py

        path = os.fspath(path)
        arrays, engine_attrs = self.engine.checkpoint()
        tmp = f"{path}.tmp{os.getpid()}"
        with h5py.File(tmp, "w") as h:
            for name, arr in self.state.arrays().items():
                h.create_dataset(f"state/{name}", data=arr)
            for name, arr in (("forces", self.forces), ("torques", self.torques),
                              ("external_force", self.external_force), *arrays.items()):
                h.create_dataset(f"sim/{name}", data=arr)
            h.attrs["material"] = repr(self.material.to_dict())
            h.attrs["contact"] = repr(self.contact.to_dict())
            for name in ("dt", "skin", "backend", "lever_arm", "friction", "max_overlap", "step"):
                h.attrs[name] = getattr(self, name)
            h.attrs["strain_rate"] = self._strain_rate
            for name, value in engine_attrs.items():
                h.attrs[name] = value
            if self.threads is not None:
                h.attrs["threads"] = self.threads
            h.attrs["rebuild_every_step"] = self.rebuild_every_step
            h.attrs["check_time_step"] = self.check_time_step
            h.attrs["adem_version"] = __version__
            h.attrs["complete"] = True
        os.replace(tmp, path)

    @classmethod
    def load(cls, path, threads: int | None = None, backend: str | None = None) -> "Simulation":
        """Read a file written by :meth:`save`, to continue on ``backend`` (default: the
        one that wrote it).  On the CPU the work-chunk count is the saved one, so a
        continued run is bitwise identical to an uninterrupted one on any thread count."""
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
        contact = law.Contact.from_dict(ast.literal_eval(attrs["contact"])) if "contact" in attrs else law.Contact()
        for name in ("n_chunks", "step", "rebuilds"):
            if name in attrs:
                ck[name] = int(attrs[name])
        backend = str(attrs.get("backend", "cpu")) if backend is None else backend
        if backend == "cpu" and threads is None and "threads" in attrs:
            threads = min(int(attrs["threads"]), numba.config.NUMBA_NUM_THREADS)
        return cls(state, material, float(attrs["dt"]), backend=backend, skin=float(attrs["skin"]),
                   threads=threads if backend == "cpu" else None,
                   lever_arm=str(attrs["lever_arm"]), friction=str(attrs["friction"]),
                   max_overlap=float(attrs["max_overlap"]),
                   rebuild_every_step=bool(attrs["rebuild_every_step"]),
                   check_time_step=bool(attrs.get("check_time_step", True)),
                   strain_rate=np.asarray(attrs.get("strain_rate", np.zeros(3)), dtype=np.float64), contact=contact,
                   _checkpoint=ck)


def unstable_message(status: int, failed_at: int, restored_to: int, dt: float, max_overlap: float) -> str:
    what = ("a non-finite force or torque" if status == base.UNSTABLE_NONFINITE else
            f"an overlap beyond {max_overlap} of a grain radius")
    return (f"the run went unstable at step {failed_at} (t = {failed_at * dt:.6e} s) with {what}; "
            f"the state was restored to step {restored_to}. Reduce dt or check the input.")


def total_steps(steps, max_steps, max_time, check_every, dt: float) -> int:
    """The number of steps a run() asks for (arguments as Simulation.run)."""
    if steps is not None and not (isinstance(steps, (int, np.integer)) and steps >= 0):
        raise ValueError(f"steps must be a number of steps >= 0, got {steps!r}")
    if not (isinstance(check_every, int) and check_every > 0):
        raise ValueError(f"check_every must be a positive number of steps, got {check_every!r}")
    caps = [int(steps)] if steps is not None else []
    if max_steps is not None:
        caps.append(int(max_steps))
    if max_time is not None:
        caps.append(int(math.ceil(float(max_time) / dt - 1e-9)))
    if not caps:
        raise ValueError("run() needs steps, max_steps or max_time (until alone could run forever)")
    return max(0, min(caps))


def advance_guarded(groups: list, nsteps: int, who=None) -> None:
    """Advance each engine of ``groups``, a list of (engine, the Simulations it steps: one,
    or an ensemble's members sharing it), ``nsteps`` steps, in turn; their states are
    copied back when read (Simulation.state).  On an instability of any, every group is
    back where it started (its engine's snapshot) and SimulationUnstable says when, prefixed
    with ``who(members)`` of the group that failed if given."""
    good = [(engine.snapshot(), [m.step for m in members]) for engine, members in groups]
    for engine, members in groups:
        completed, status = engine.advance(nsteps)
        for m in members:
            m.step += completed
            m._moved()
        if status != base.OK:
            failed_at = members[0].step + 1
            for (snap, steps), (back, restored) in zip(good, groups):
                back.restore(snap)
                for m, step in zip(restored, steps):
                    m.step = step
                    m._moved()
            first = groups[0][1][0]
            message = unstable_message(status, failed_at, good[0][1][0], first.dt, first.max_overlap)
            raise SimulationUnstable(message if who is None else f"{who(members)}: {message}")


def drive(members: list, advance, total: int, check_every: int, progress: bool, stop=None) -> int:
    """The run loop of one simulation or an ensemble's members: ``advance(n)`` moves every
    member n steps (and hands their states back), in pieces that end at every member's
    observer steps and check steps; ``stop(at_check)`` (at_check: the members now at a
    check step) ends the run early.  Returns the steps done."""
    for m in members:
        m.sync()
    bar = _progress_bar(total, members[0].dt) if progress else None
    done = 0
    try:
        while done < total:
            chunk = min(total - done, *(check_every - m.step % check_every for m in members),
                        *(o.every - m.step % o.every for m in members for o in m._observers))
            advance(chunk)
            done += chunk
            if bar is not None:
                bar.set_postfix_str(f"t = {members[0].time:.4e} s", refresh=False)
                bar.update(chunk)
            for m in members:
                for o in m._observers:
                    if m.step % o.every == 0:
                        o.callback(m)
            at_check = [m for m in members if m.step % check_every == 0]
            if stop is not None and at_check and stop(at_check):
                break
    finally:
        if bar is not None:
            bar.close()
        for m in members:  # every array of the state, held ones included, current when the run returns
            _bring_up_to_date(m._state)
    return done


def _progress_bar(total: int, dt: float):
    from tqdm import tqdm

    return tqdm(total=total, unit="step", unit_scale=True, dynamic_ncols=True, desc=f"dt = {dt:.3g} s")
