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

from .engine import base
from .simulation import Simulation, SimulationUnstable, drive, total_steps, unstable_message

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
        if self.backend == "cuda":
            self._pack()

    def _pack(self) -> None:
        """One CudaEngine for all members, continuing each from its engine's checkpoint."""
        from .engine.cuda.engine import CudaEngine

        rows = []
        for m in self.members:
            m._sync_in()
            arrays, attrs = m.engine.checkpoint()
            rows.append((m.state, m.forces, m.torques, m.external_force, m.params, {**arrays, **attrs}))
        first = self.members[0]
        self._shared = CudaEngine.ensemble(rows, dt=first.dt, skin=first.skin, max_overlap=first.max_overlap,
                                           rebuild_every_step=first.rebuild_every_step)
        for b, m in enumerate(self.members):
            m.engine = _Member(self._shared, b)

    def release(self) -> None:
        """Give every member an engine of its own again (continuing exactly where it is)."""
        if self._shared is None:
            return
        from .engine.cuda.engine import CudaEngine

        for b, m in enumerate(self.members):
            arrays, attrs = self._shared.checkpoint(b)
            m.engine = CudaEngine(m.state, m.forces, m.torques, m.external_force, m.params, dt=m.dt, skin=m.skin,
                                  max_overlap=m.max_overlap, rebuild_every_step=m.rebuild_every_step,
                                  checkpoint={**arrays, **attrs})
        self._shared = None

    def run(self, steps: int | None = None, *, until=None, max_steps: int | None = None,
            max_time: float | None = None, check_every: int = 1000, progress: bool = False) -> int:
        """Advance every member as Simulation.run would; ``until(sim)`` is asked of each
        member at its check steps, and the run ends once it holds for all (a member that
        is done runs on with the others).  An instability of any member restores all of
        them to the last good step and raises SimulationUnstable naming the member (on the
        GPU: the ensemble)."""
        total = total_steps(steps, max_steps, max_time, check_every, self.dt)
        finished: set[int] = set()

        def stop(at_check) -> bool:
            finished.update(id(m) for m in at_check if until(m))
            return len(finished) == len(self.members)

        return drive(self.members, self._advance, total, check_every, progress, None if until is None else stop)

    def _advance(self, nsteps: int) -> None:
        good = [(m.engine.snapshot() if self._shared is None else None, m.step) for m in self.members]
        if self._shared is not None:
            shared_good = self._shared.snapshot()
            completed, status = self._shared.advance(nsteps)
            if status == base.OK:
                for m in self.members:
                    m.step += completed
                    m.engine.pull(m.state, m.forces, m.torques)
                return
            self._shared.restore(shared_good)
            failed, who = good[0][1] + completed + 1, "a member of the ensemble"
        else:
            for index, m in enumerate(self.members):
                completed, status = m.engine.advance(nsteps)
                m.step += completed
                if status != base.OK:
                    failed, who = m.step + 1, f"ensemble member {index}"
                    break
                m.engine.pull(m.state, m.forces, m.torques)
            else:
                return
        for (snap, step), m in zip(good, self.members):
            if snap is not None:
                m.engine.restore(snap)
            m.step = step
            m.engine.pull(m.state, m.forces, m.torques)
        raise SimulationUnstable(f"{who}: " + unstable_message(status, failed, good[0][1], self.dt,
                                                               self.members[0].max_overlap))


class _Member(base.Engine):
    """One body of a shared CudaEngine, as the engine of its Simulation."""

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

    def snapshot(self):
        raise RuntimeError(self._ALONE)

    def restore(self, snapshot) -> None:
        raise RuntimeError(self._ALONE)

    def checkpoint(self):
        return self._shared.checkpoint(self._body)
