"""The one door every backend's engine has (README, "Backends: CPU and CUDA, ensembles").

``adem.Simulation`` owns the user's State, the observers, save/load, the time-step and
overlap checks and the instability guard; it asks an engine (one per backend, in
``engine/cpu/`` and ``engine/cuda/``) to advance n steps, to rebuild its neighbour list,
to give observables, to hand back the state, and to snapshot, restore and checkpoint its
own memory.  Chunks, halos, pair-memory tables and device buffers stay inside the
engine.  Both backends share the status codes, the accumulator layout and the
checkpoint's fields below, so that a checkpoint written by one continues on the other.
"""
from __future__ import annotations

import abc

import numpy as np

from ..model.layout import ACC, CHANNELS, MEMORY, N_ACC
from ..state import State

# status codes of Engine.advance
OK = 0
NEEDS_REBUILD = 1       # (inside an engine only)
UNSTABLE_OVERLAP = 2
UNSTABLE_NONFINITE = 3

# the accumulator vector ``acc`` of every engine: adem.model.layout.ACC (these names for
# the code that has used them)
DISS_NORMAL, DISS_SLIDING = ACC.dissipated_normal, ACC.dissipated_sliding
DISS_ROLLING, DISS_TWISTING = ACC.dissipated_rolling, ACC.dissipated_twisting
ELASTIC, ADHESIVE = ACC.elastic, ACC.adhesive
WALL_FX, WALL_FY, WALL_FZ = ACC.wall_force_x, ACC.wall_force_y, ACC.wall_force_z
CONTACTS, MAX_OVERLAP, OVERLAP_EXCESS, WORK_BOX = ACC.contacts, ACC.max_overlap, ACC.overlap_excess, ACC.work_box

# the engine's part of a checkpoint (HDF5 group "sim"): per grain in the engine's order
# ``order`` (internal grain k is grain order[k] of the State), the half pair list in those
# indices with its shifts in metres, the pair memory as a (pairs, layout.N_MEMORY) table,
# the impulses of the prescribed grains (N, 3), the box's scale factors since the list
# was built (3,) and the law's per-pair history as a (pairs, its HISTORY rows) float64 table
# (only for a law that has one).  Files written before the last four were added lack them (zero
# shift_z and impulses, factors 1, no history).
CHECKPOINT_ARRAYS = ("acc", "x_ref", "order", "pair_memory", "stability_load", "pair_i", "pair_j", "shift_x",
                     "shift_y", "shift_z", "impulse", "box_scale", "pair_history")


def saved_accumulators(arrays: dict) -> np.ndarray:
    """A checkpoint's accumulator vector in today's layout (older files: fewer slots)."""
    acc = np.zeros(N_ACC)
    saved = np.asarray(arrays["acc"], dtype=np.float64)
    acc[:len(saved)] = saved
    return acc


class BackendUnavailable(RuntimeError):
    """The backend asked for cannot run on this machine (no GPU, or its package missing)."""


class Engine(abc.ABC):
    """Advances grains with velocity Verlet under the contact law of adem.model.contact.

    Made from the user's State (grains in the user's order), the force and torque arrays
    it hands the state back into, the external forces, the law's parameters (a Params of
    adem.model.law, Simulation.params), dt [s], skin [m], the overlap limit (a fraction of the smaller
    radius) and, to continue a saved run, the arrays and attributes of a checkpoint.
    """

    name: str = ""
    rebuilds: int = 0  # neighbour-list builds so far
    packs_bodies: bool = False  # whether ensemble() packs several bodies into one engine

    @classmethod
    def ensemble(cls, members, *, dt: float, skin: float, max_overlap: float,
                 rebuild_every_step: bool = False) -> "Engine":
        """One engine for several independent bodies (an engine with ``packs_bodies``):
        ``members`` are tuples (state, forces, torques, external_force, params, checkpoint
        dict or None); its per-body methods take the body's index (``body=``)."""
        raise NotImplementedError(f"the {cls.name} engine runs one body per engine (adem.Ensemble takes turns)")

    @abc.abstractmethod
    def advance(self, nsteps: int) -> tuple[int, int]:
        """Up to ``nsteps`` steps, with the neighbour rebuilds they need.  Returns
        (completed steps, status): OK, or an UNSTABLE status with the state suspect (the
        caller restores a snapshot)."""

    @abc.abstractmethod
    def rebuild(self) -> None:
        """Wrap into the box, re-order, rebuild the pair list (closing the old one)."""

    @abc.abstractmethod
    def kinetic_energies(self) -> tuple[float, float]:
        """(translational, rotational) kinetic energy [J]."""

    @abc.abstractmethod
    def accumulators(self) -> np.ndarray:
        """The accumulator vector (layout above), a copy."""

    @abc.abstractmethod
    def pull(self, state: State, forces: np.ndarray, torques: np.ndarray) -> None:
        """Write positions, velocities, spins, images, forces and torques into the user's
        arrays (the user's grain order)."""

    @abc.abstractmethod
    def take_up(self, state: State, forces: np.ndarray, torques: np.ndarray, external_force: np.ndarray) -> bool:
        """If the user changed the state or the external forces since the engine last
        saw them, start again from them (and the last forces and torques, user order)
        with a fresh pair list, and return True; the caller then evaluates."""

    @abc.abstractmethod
    def evaluate(self) -> int:
        """Forces and torques at the present state without moving anything (not a time
        step: nothing is dissipated).  Returns the number of grains with a non-finite
        force or torque."""

    @abc.abstractmethod
    def impulses(self) -> np.ndarray:
        """(N, 3) [N s] the impulse ∫ F dt of the forces on every immobile (prescribed) grain
        since step 0, in the user's order (0 for mobile grains): a prescribed grain moving at
        constant v has done the work v · impulse on the rest."""

    @abc.abstractmethod
    def set_strain_rate(self, rates: np.ndarray) -> None:
        """Deform the box from now on at the strain rates (3,) d ln L / dt [1/s] (0 along
        open axes)."""

    @abc.abstractmethod
    def box(self):
        """The box now (adem.Box; its periodic lengths change while it deforms)."""

    @abc.abstractmethod
    def pair_overlaps(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(i, j, δ) of every listed pair: grain indices in the user's order and the
        overlap R_i + R_j − d [m] (minimum image)."""

    @abc.abstractmethod
    def stability_loads(self) -> np.ndarray:
        """Each grain's stability load (adem.model.contact.stability_loads) in the
        user's order."""

    @abc.abstractmethod
    def snapshot(self) -> object:
        """Everything needed to come back to the present step (restore)."""

    @abc.abstractmethod
    def restore(self, snapshot: object) -> None:
        """Back to a snapshot's step."""

    @abc.abstractmethod
    def checkpoint(self) -> tuple[dict, dict]:
        """(arrays, attributes) of the engine's memory, for Simulation.save; the arrays
        are CHECKPOINT_ARRAYS."""


def contact_forces(positions: np.ndarray, radii: np.ndarray, arrays: dict, params) -> tuple:
    """The contacts of an engine's last force evaluation: (i, j, r_ij, F_ij) with grain
    indices in the user's order, the branch r_ij = x_j − x_i (with the pair's periodic
    shift) [m] and the force F_ij on j from i [N] (adhesion included), for every listed pair
    in contact (the seed law: δ > 0; the JKR + Wada law: in JKR contact, stretched ones
    included).

    Made from an engine's checkpoint ``arrays`` (its pair list, pair memory and, for a law
    with one, per-pair history) and the positions, which have not moved since that
    evaluation.  The seed law: the elastic and adhesive normal force from the overlap
    (adem.model.contact), the normal damping f_damp and the sliding force F_t from the pair
    memory (float32: relative rounding 6e-8 of those two parts).  The JKR + Wada law:
    adem.model.jkr_wada.contact_force per pair, compiled (jkr_wada.contact_force_rows; f_damp
    from the float32 memory; the sliding spring from the float64 history).  Both backends,
    the same code."""
    from ..model import contact, jkr_wada, law

    if type(params) not in (contact.Params, jkr_wada.Params):
        raise NotImplementedError(f"contact forces (and the stress) are not computed for the law of {type(params)}")
    order = np.asarray(arrays["order"], dtype=np.int64)
    i, j = order[arrays["pair_i"]], order[arrays["pair_j"]]
    shifts = np.stack([arrays["shift_x"], arrays["shift_y"], arrays.get("shift_z", np.zeros(len(i)))], axis=1)
    r = positions[j] + shifts - positions[i]
    d = np.linalg.norm(r, axis=1)
    delta = radii[i] + radii[j] - d
    memory = np.asarray(arrays["pair_memory"], dtype=np.float64)
    n = r / d[:, None]
    if type(params) is jkr_wada.Params:
        history = np.asarray(arrays["pair_history"], dtype=np.float64)
        rows = law.compiled(jkr_wada)["contact_force_rows"]  # jkr_wada.contact_force per pair, compiled
        parts = rows(np.ascontiguousarray(delta), np.ascontiguousarray(radii[i]), np.ascontiguousarray(radii[j]),
                     np.ascontiguousarray(history), np.ascontiguousarray(memory[:, MEMORY.damping]), params,
                     np.empty((len(i), 4)))
        touching = history[:, jkr_wada.HISTORY.jkr_contact] != 0.0
        force = parts[:, :1] * n - parts[:, 1:]      # −f on j, f the spring force on i
        return i[touching], j[touching], r[touching], force[touching]
    touching = delta > 0.0
    i, j, r, delta, n, memory = (x[touching] for x in (i, j, r, delta, n, memory))
    r_red = contact.reduced_radius(radii[i], radii[j])
    a = np.sqrt(r_red * delta)
    f_el, _ = contact.normal_force(delta, 0.0, a, params.modulus, params.damping_time)
    f_n = f_el + memory[:, MEMORY.damping] - contact.pull_off_force(r_red, params.gamma_eff)
    sliding = memory[:, [MEMORY.sliding_x, MEMORY.sliding_y, MEMORY.sliding_z]]  # −F_t on i: F_t on j
    force = f_n[:, None] * n + sliding
    return i, j, r, force


def observables(acc: np.ndarray, kinetic: tuple[float, float]) -> dict:
    """Energies [J], contact statistics and the force [N] of the mobile grains on all the
    prescribed ones (``prescribed_force``: a wall, or floor and piston together; its former
    name ``wall_force`` is kept) from an engine's accumulators and its kinetic energies
    (translational, rotational) [J]."""
    et, er = kinetic
    dissipated = {f"dissipated_{name}": float(acc[getattr(ACC, f"dissipated_{name}")]) for name in CHANNELS}
    total_dissipated = sum(dissipated.values())
    return {
        "kinetic_translational": et, "kinetic_rotational": er, "kinetic": et + er,
        "elastic": float(acc[ACC.elastic]), "adhesive": float(acc[ACC.adhesive]), **dissipated,
        "dissipated": total_dissipated,
        "total_energy": float(et + er + acc[ACC.elastic] + acc[ACC.adhesive] + total_dissipated),
        "contacts": int(acc[ACC.contacts]), "max_overlap": float(acc[ACC.max_overlap]),
        "prescribed_force": acc[[ACC.wall_force_x, ACC.wall_force_y, ACC.wall_force_z]],
        "work_box": float(acc[ACC.work_box]),
    } | {"wall_force": acc[[ACC.wall_force_x, ACC.wall_force_y, ACC.wall_force_z]]}


def carried_history(old_i: np.ndarray, old_j: np.ndarray, table: np.ndarray, new_i: np.ndarray, new_j: np.ndarray,
                    antisymmetric) -> np.ndarray:
    """The per-pair history of a new pair list from that of an old one, matched by the
    grains' ids (the user's order): (old_i, old_j) the old pairs' grain ids and ``table``
    (old pairs, rows) their history; (new_i, new_j) the new pairs' ids.  A pair of both
    lists keeps its history (the rows ``antisymmetric`` negated if its two grains come in
    the other order); a new pair starts from zeros."""
    out = np.zeros((len(new_i), table.shape[1]), dtype=table.dtype)
    if not len(old_i) or not len(new_i) or not table.shape[1]:
        return out
    n = int(max(old_i.max(), old_j.max(), new_i.max(), new_j.max())) + 1

    def keys(i, j):
        i, j = i.astype(np.int64), j.astype(np.int64)
        return np.minimum(i, j) * n + np.maximum(i, j), i > j

    old_key, old_flip = keys(old_i, old_j)
    new_key, new_flip = keys(new_i, new_j)
    order = np.argsort(old_key, kind="stable")
    at = np.minimum(np.searchsorted(old_key[order], new_key), len(order) - 1)
    found = old_key[order][at] == new_key
    src = order[at[found]]
    out[found] = table[src]
    flip = np.nonzero(found)[0][old_flip[src] != new_flip[found]]
    if len(flip) and len(antisymmetric):
        cols = list(antisymmetric)
        out[np.ix_(flip, cols)] *= -1.0
    return out
