"""Many independent simulations advanced together (SI units).

    sims = [adem.Simulation(body, dt=2.5e-11, wall=wall, backend="cuda") for body in bodies]
    ens = adem.Ensemble(sims)
    ens.run(100_000)            # every member 100 000 steps; on the GPU, one launch per kernel for all
    sims[0].observables(), sims[1].save("b.h5")

Each member keeps its own State, observers, checkpoints and results.  On the cuda
backend the members' grains are packed into one engine (each body with its own periodic
box, wall, law parameters and accumulators), so a kernel runs once for all of them; on
the cpu backend the members take turns, each in its own engine, bitwise as if run alone.
"""
from __future__ import annotations

import numpy as np

from .engine import base, engine_class
from .simulation import Simulation, advance_guarded, drive, total_steps

__all__ = ["Ensemble"]


class Ensemble:
    """Simulations of one backend and one time step, run together.

    members : the Simulations (each made as usual; on the cuda backend each is moved into
    the shared engine from its present state, pair list and memory).  Members must not be
    run on their own while in an ensemble; ``release()`` gives each its own engine back.
    """

    def __init__(self, members):
        self.members = list(members)
        if not self.members or not all(isinstance(m, Simulation) for m in self.members):
            raise TypeError("Ensemble takes a non-empty list of adem.Simulation")
        first = self.members[0]
        for name in ("backend", "dt", "skin", "max_overlap", "rebuild_every_step"):
            values = {getattr(m, name) for m in self.members}
            if len(values) > 1:
                raise ValueError(f"an ensemble's members must share {name}; got {sorted(map(str, values))}")
        if len({id(m) for m in self.members}) != len(self.members):
            raise ValueError("a Simulation appears twice in the ensemble")
        self.backend = first.backend
        self.dt = first.dt
        self._shared = None
        self._active = list(self.members)
        self._running = list(self.members)
        self._packs = engine_class(self.backend).packs_bodies
        if self._packs:
            self._pack()

    def _pack(self, members=None) -> None:
        """One shared engine (the backend's Engine.ensemble) for ``members`` (default all),
        continuing each from its engine's checkpoint."""
        self._active = list(self.members if members is None else members)
        if not self._active:
            self._shared = None
            return
        rows = []
        for m in self._active:
            m.sync()
            arrays, attrs = m.engine.checkpoint()
            rows.append((m.state, m.forces, m.torques, m.external_force, m.params, {**arrays, **attrs}))
        first = self._active[0]
        self._shared = engine_class(self.backend).ensemble(rows, dt=first.dt, skin=first.skin,
                                                           max_overlap=first.max_overlap,
                                                           rebuild_every_step=first.rebuild_every_step)
        for b, m in enumerate(self._active):
            m.use_engine(_Member(self._shared, b))

    def release(self) -> None:
        """Give every member an engine of its own again (continuing exactly where it is)."""
        if self._shared is None:
            return
        for m in self._active:
            arrays, attrs = m.engine.checkpoint()
            m.use_engine(m.new_engine({**arrays, **attrs}))
        self._shared = None

    def run(self, steps: int | None = None, *, until=None, max_steps=None, max_time: float | None = None,
            check_every: int = 1000, progress: bool = False) -> int:
        """Advance every member as its own Simulation.run would: ``steps``, ``max_steps`` (a
        number, or one per member) and ``max_time`` cap each member, and ``until(sim)``, asked
        of each member at its check steps, ends that member's run.  A member that is done
        leaves the ensemble (the others go on, repacked), so each member's run is the one it
        would have alone.  An instability of any member restores the members still running
        to their last good step and raises SimulationUnstable (on the GPU it cannot say which
        member).  Returns the most steps any member made."""
        caps = list(max_steps) if isinstance(max_steps, (list, tuple)) else [max_steps] * len(self.members)
        if len(caps) != len(self.members):
            raise ValueError(f"max_steps: one per member ({len(self.members)}), got {len(caps)}")
        remaining = {id(m): total_steps(steps, cap, max_time, check_every, self.dt)
                     for m, cap in zip(self.members, caps)}
        active = [m for m in self.members if remaining[id(m)] > 0]
        if self._packs and [id(m) for m in active] != [id(m) for m in self._active]:
            self.release()
            self._pack(active)
        most = 0
        while active:
            finished: list = []

            def stop(at_check) -> bool:
                finished.extend(m for m in at_check if until(m))
                return bool(finished)

            self._running = active
            done = drive(active, self._advance, min(remaining[id(m)] for m in active), check_every, progress,
                         None if until is None else stop)
            most += done
            for m in active:
                remaining[id(m)] -= done
            still = [m for m in active if remaining[id(m)] > 0 and all(m is not f for f in finished)]
            if len(still) == len(active) or not still:  # all go on, or all are done (and stay packed)
                break
            if self._packs:
                self.release()
                self._pack(still)
            active = still
        return most

    def _advance(self, nsteps: int) -> None:
        if self._shared is not None:
            advance_guarded([(self._shared, self._running)], nsteps, lambda members: "a member of the ensemble")
        else:
            advance_guarded([(m.engine, [m]) for m in self._running], nsteps,
                            lambda members: f"ensemble member {self.members.index(members[0])}")


class _Member(base.Engine):
    """One body of a shared engine (Engine.ensemble), as the engine of its Simulation."""

    name = "cuda"

    def __init__(self, shared, body: int):
        self._shared = shared
        self._body = body

    @property
    def rebuilds(self) -> int:
        return self._shared.rebuilds

    _ALONE = "this Simulation is in an Ensemble: run the ensemble (or release() it first)"

    def advance(self, nsteps: int):
        raise RuntimeError(self._ALONE)

    def rebuild(self) -> None:
        self._shared.rebuild()

    def evaluate(self) -> int:
        raise RuntimeError("this Simulation is in an Ensemble: change its state before the ensemble is made")

    def kinetic_energies(self):
        return self._shared.kinetic_energies(self._body)

    def accumulators(self) -> np.ndarray:
        return self._shared.accumulators(self._body)

    def pull(self, state, forces, torques) -> None:
        self._shared.pull(state, forces, torques, body=self._body)

    def take_up(self, state, forces, torques, external_force) -> bool:
        return self._shared.take_up(state, forces, torques, external_force, body=self._body)

    def pair_overlaps(self):
        return self._shared.pair_overlaps(self._body)

    def stability_loads(self) -> np.ndarray:
        return self._shared.stability_loads(self._body)

    def impulses(self) -> np.ndarray:
        return self._shared.impulses(self._body)

    def set_strain_rate(self, rates) -> None:
        self._shared.set_strain_rate(rates, self._body)

    def box(self):
        return self._shared.box(self._body)

    def snapshot(self):
        raise RuntimeError(self._ALONE)

    def restore(self, snapshot) -> None:
        raise RuntimeError(self._ALONE)

    def checkpoint(self):
        return self._shared.checkpoint(self._body)
