"""CPU time stepping: velocity Verlet for translation and rotation (model.md §3), compiled.

Parallel loops split their work into fixed chunks (one per Numba thread).  The pair list
is sorted by its first grain i (< j), and the grains are sorted in space, so pair chunk c
only touches grains from its first i upwards.  Chunk c owns the grains
[owner_end[c−1], owner_end[c]) and adds forces straight into f and t there; a force on a
grain j ≥ owner_end[c] (a few layers of grains past its end) goes into the chunk's own
halo buffer instead, and the per-grain pass adds the halos in chunk order.  So every array
element has one writer and the result is bitwise the same for a given input and chunk
count, however the threads are scheduled.
"""
from __future__ import annotations

import glob
import hashlib
import math
import os

import numpy as np
from numba import njit, prange

from ..model import contact


def _drop_stale_cache() -> None:
    """Numba keys a cached kernel by the file that defines it only.  The kernels here
    inline the contact law, so their cache is dropped whenever contact.py changes."""
    here = os.path.dirname(os.path.abspath(__file__))
    cache = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(here, "__pycache__")
    with open(contact.__file__, "rb") as fh:
        digest = hashlib.sha256(fh.read()).hexdigest()
    marker = os.path.join(cache, "cpu.contact-law.sha256")
    try:
        with open(marker) as fh:
            if fh.read() == digest:
                return
    except OSError:
        pass
    for stale in glob.glob(os.path.join(cache, "**", "cpu.*.nb[ic]"), recursive=True):
        try:
            os.remove(stale)
        except OSError:
            pass
    try:
        os.makedirs(cache, exist_ok=True)
        with open(marker, "w") as fh:
            fh.write(digest)
    except OSError:
        pass


_drop_stale_cache()

# The contact law's plain functions, compiled in place so that they call each other compiled.
for _name in ("reduced_radius", "pull_off_force", "normal_force", "elastic_energy", "regularised_friction",
              "sliding_limit", "rolling_limit", "twisting_limit", "twisting_torque", "relative_motion",
              "damping_scale"):
    setattr(contact, _name, njit(cache=True, inline="always")(getattr(contact, _name)))
_pair = njit(cache=True, inline="always")(contact.pair_interaction)
_closing = njit(cache=True, inline="always")(contact.closing_power)

# status codes returned by advance()
OK = 0
NEEDS_REBUILD = 1
UNSTABLE_OVERLAP = 2
UNSTABLE_NONFINITE = 3

# layout of the accumulator vector ``acc``
DISS_NORMAL, DISS_SLIDING, DISS_ROLLING, DISS_TWISTING = 0, 1, 2, 3  # energies dissipated so far [J]
ELASTIC, ADHESIVE = 4, 5                                            # at the last force evaluation [J]
WALL_FX, WALL_FY, WALL_FZ = 6, 7, 8                                 # force of mobile grains on the wall [N]
CONTACTS, MAX_OVERLAP, OVERLAP_EXCESS = 9, 10, 11                   # count, δ_max [m], max δ − limit·min(R_i, R_j)
N_ACC = 12
_N_CHUNK_ACC = 13  # per chunk: 4 powers, elastic, adhesive, 3 wall force, contacts, δ_max, excess, spare


@njit(cache=True, inline="always")
def _kick_drift_grain(i, dt, x, v, w, f, t, f_ext, inv_m, inv_i, x_ref):
    """First half kick and drift of grain i, then f, t reset for the next force
    accumulation; returns the squared displacement since the list was built [m²]."""
    hdt = 0.5 * dt
    im = inv_m[i] * hdt
    ii = inv_i[i] * hdt
    d2 = 0.0
    for k in range(3):
        v[i, k] += f[i, k] * im
        w[i, k] += t[i, k] * ii
        x[i, k] += v[i, k] * dt
        dk = x[i, k] - x_ref[i, k]
        d2 += dk * dk
        f[i, k] = f_ext[i, k]
        t[i, k] = 0.0
    return d2


@njit(cache=True, parallel=True)
def kick_drift(dt, x, v, w, f, t, f_ext, inv_m, inv_i, x_ref, chunk_max):
    """First half kick and drift of every grain (immobile ones have inv_m = 0); returns
    the largest squared displacement since the neighbour list was built [m²]."""
    n = x.shape[0]
    nch = chunk_max.shape[0]
    for c in prange(nch):
        worst = 0.0
        for i in range(c * n // nch, (c + 1) * n // nch):
            worst = max(worst, _kick_drift_grain(i, dt, x, v, w, f, t, f_ext, inv_m, inv_i, x_ref))
        chunk_max[c] = worst
    return chunk_max.max()


@njit(cache=True, parallel=True)
def pair_forces(x, v, w, radius, immobile, pi, pj, sx, sy, bounds, p, g, norm, load, load_next, f, t,
                owner_end, halo_f, halo_t, chunk_acc, overlap_limit):
    """Contact forces and torques of every listed pair added into f, t (which hold the
    external forces and zero torques on entry) and the chunk halos; the per-chunk
    energies, powers, wall force and overlap statistics into ``chunk_acc`` (slot 11: the
    largest δ − overlap_limit · min(R_i, R_j), positive when exceeded).  Each contact also
    adds norm_i + norm_j to both grains' ``load_next`` (halo slot 3), from which the
    per-grain pass makes the stability loads of the next evaluation."""
    nch = bounds.shape[0] - 1
    for c in prange(nch):
        end = owner_end[c]
        hf = halo_f[c]
        ht = halo_t[c]
        e_el = 0.0
        e_ad = 0.0
        p_n = 0.0
        p_s = 0.0
        p_r = 0.0
        p_w = 0.0
        wfx = 0.0
        wfy = 0.0
        wfz = 0.0
        n_contact = 0
        ov_max = 0.0
        excess_max = -np.inf
        for k in range(bounds[c], bounds[c + 1]):
            i = pi[k]
            j = pj[k]
            dx = x[j, 0] + sx[k] - x[i, 0]
            dy = x[j, 1] + sy[k] - x[i, 1]
            dz = x[j, 2] - x[i, 2]
            ri = radius[i]
            rj = radius[j]
            rs = ri + rj
            if g[k, 8] == 0.0 and dx * dx + dy * dy + dz * dz >= rs * rs:
                continue
            (fx, fy, fz, tix, tiy, tiz, tjx, tjy, tjz,
             el, ad, pw_n, pw_s, pw_r, pw_w, delta) = _pair(
                dx, dy, dz, ri, rj, v[i, 0], v[i, 1], v[i, 2], v[j, 0], v[j, 1], v[j, 2],
                w[i, 0], w[i, 1], w[i, 2], w[j, 0], w[j, 1], w[j, 2], p, g, k, load[i], load[j])
            p_n += pw_n
            p_s += pw_s
            p_r += pw_r
            p_w += pw_w
            if delta == 0.0:
                continue
            f[i, 0] += fx
            f[i, 1] += fy
            f[i, 2] += fz
            t[i, 0] += tix
            t[i, 1] += tiy
            t[i, 2] += tiz
            weight = norm[i] + norm[j]
            load_next[i] += weight
            if j < end:  # j is this chunk's: write it directly, else into the halo
                fj, tj, o = f, t, j
                load_next[j] += weight
            else:
                fj, tj, o = hf, ht, j - end
                hf[o, 3] += weight
            fj[o, 0] -= fx
            fj[o, 1] -= fy
            fj[o, 2] -= fz
            tj[o, 0] += tjx
            tj[o, 1] += tjy
            tj[o, 2] += tjz
            if immobile[i]:
                wfx += fx
                wfy += fy
                wfz += fz
            elif immobile[j]:
                wfx -= fx
                wfy -= fy
                wfz -= fz
            e_el += el
            e_ad += ad
            n_contact += 1
            ov_max = max(ov_max, delta)
            excess_max = max(excess_max, delta - overlap_limit * min(ri, rj))
        a = chunk_acc[c]
        a[0] = p_n
        a[1] = p_s
        a[2] = p_r
        a[3] = p_w
        a[4] = e_el
        a[5] = e_ad
        a[6] = wfx
        a[7] = wfy
        a[8] = wfz
        a[9] = n_contact
        a[10] = ov_max
        a[11] = excess_max


@njit(cache=True, inline="always")
def _add_halos(i, f, t, norm, load, load_next, owner_end, halo_f, halo_t):
    """Add the halo contributions to grain i in chunk order and clear them, and make its
    stability load norm_i · Σ_contacts (norm_i + norm_j) (contact.stability_loads) from
    this evaluation's contacts; returns whether its force and torque are finite."""
    s = load_next[i]
    for c in range(owner_end.shape[0]):
        o = i - owner_end[c]
        if 0 <= o < halo_f.shape[1]:
            for k in range(3):
                f[i, k] += halo_f[c, o, k]
                t[i, k] += halo_t[c, o, k]
                halo_f[c, o, k] = 0.0
                halo_t[c, o, k] = 0.0
            s += halo_f[c, o, 3]
            halo_f[c, o, 3] = 0.0
    load[i] = norm[i] * s
    load_next[i] = 0.0
    return (math.isfinite(f[i, 0]) and math.isfinite(f[i, 1]) and math.isfinite(f[i, 2])
            and math.isfinite(t[i, 0]) and math.isfinite(t[i, 1]) and math.isfinite(t[i, 2]))


@njit(cache=True, inline="always")
def _kick(i, hdt, v, w, f, t, inv_m, inv_i):
    im = inv_m[i] * hdt
    ii = inv_i[i] * hdt
    for k in range(3):
        v[i, k] += f[i, k] * im
        w[i, k] += t[i, k] * ii


@njit(cache=True, parallel=True)
def finish_kick(dt, v, w, f, t, inv_m, inv_i, norm, load, load_next, owner_end, halo_f, halo_t):
    """Complete the forces with the halos and give the second half kick.  Returns the
    number of grains with a non-finite force or torque."""
    bad = 0
    for i in prange(v.shape[0]):
        if not _add_halos(i, f, t, norm, load, load_next, owner_end, halo_f, halo_t):
            bad += 1
        _kick(i, 0.5 * dt, v, w, f, t, inv_m, inv_i)
    return bad


@njit(cache=True, parallel=True)
def finish_kick_drift(dt, x, v, w, f, t, f_ext, inv_m, inv_i, x_ref, norm, load, load_next, owner_end, halo_f,
                      halo_t, chunk_max):
    """One pass that ends a step and starts the next: halos, second half kick, first half
    kick, drift (the arithmetic of finish_kick followed by kick_drift).  Returns
    (non-finite grains, largest squared displacement since the list was built [m²])."""
    n = x.shape[0]
    nch = chunk_max.shape[0]
    bad = 0
    for c in prange(nch):
        worst = 0.0
        for i in range(c * n // nch, (c + 1) * n // nch):
            if not _add_halos(i, f, t, norm, load, load_next, owner_end, halo_f, halo_t):
                bad += 1
            _kick(i, 0.5 * dt, v, w, f, t, inv_m, inv_i)
            worst = max(worst, _kick_drift_grain(i, dt, x, v, w, f, t, f_ext, inv_m, inv_i, x_ref))
        chunk_max[c] = worst
    return bad, chunk_max.max()


@njit(cache=True)
def _collect(chunk_acc, acc, dt):
    """Fold the chunk results of one force evaluation into ``acc``; dt = 0 leaves the
    dissipated energies untouched (a force evaluation that is not a time step)."""
    for k in range(4):
        s = 0.0
        for c in range(chunk_acc.shape[0]):
            s += chunk_acc[c, k]
        acc[k] += s * dt
    for k in range(4, 10):
        s = 0.0
        for c in range(chunk_acc.shape[0]):
            s += chunk_acc[c, k]
        acc[k] = s
    acc[MAX_OVERLAP] = chunk_acc[:, 10].max()
    acc[OVERLAP_EXCESS] = chunk_acc[:, 11].max()


@njit(cache=True)
def evaluate_forces(x, v, w, f, t, f_ext, radius, immobile, pi, pj, sx, sy, bounds, p, g, norm, load, load_next,
                    owner_end, halo_f, halo_t, chunk_acc, acc, overlap_limit):
    """Forces and torques at the present state without moving anything; returns the
    number of grains with a non-finite force."""
    f[:] = f_ext
    t[:] = 0.0
    pair_forces(x, v, w, radius, immobile, pi, pj, sx, sy, bounds, p, g, norm, load, load_next, f, t, owner_end,
                halo_f, halo_t, chunk_acc, overlap_limit)
    _collect(chunk_acc, acc, 0.0)
    zero = np.zeros(v.shape[0])
    return finish_kick(0.0, v, w, f, t, zero, zero, norm, load, load_next, owner_end, halo_f, halo_t)


@njit(cache=True)
def advance(nsteps, resume, force_rebuild, dt, x, v, w, f, t, f_ext, inv_m, inv_i, radius, immobile,
            x_ref, half_skin, pi, pj, sx, sy, bounds, p, g, norm, load, load_next, owner_end, halo_f, halo_t, chunk_acc,
            chunk_max, acc, overlap_limit):
    """Up to ``nsteps`` velocity-Verlet steps.

    On entry f, t hold the forces of the last evaluation, or (resume=True) the step has
    been drifted and f, t hold only the external forces.  Returns (completed, status).
    With status NEEDS_REBUILD, step ``completed`` has been drifted but not finished:
    rebuild the neighbour list and call again with resume=True, which starts with that
    step's force evaluation.  With an UNSTABLE status (overlap beyond overlap_limit ·
    min(R_i, R_j), or a non-finite force) the state is suspect and the caller restores its
    last good copy.
    """
    limit2 = half_skin * half_skin
    if nsteps == 0:
        return 0, OK
    if not resume:
        if kick_drift(dt, x, v, w, f, t, f_ext, inv_m, inv_i, x_ref, chunk_max) > limit2 or force_rebuild:
            return 0, NEEDS_REBUILD
    for s in range(nsteps):
        pair_forces(x, v, w, radius, immobile, pi, pj, sx, sy, bounds, p, g, norm, load, load_next, f, t,
                    owner_end, halo_f, halo_t, chunk_acc, overlap_limit)
        _collect(chunk_acc, acc, dt)
        if acc[OVERLAP_EXCESS] > 0.0:
            return s, UNSTABLE_OVERLAP
        if s == nsteps - 1:
            if finish_kick(dt, v, w, f, t, inv_m, inv_i, norm, load, load_next, owner_end, halo_f, halo_t) > 0:
                return s, UNSTABLE_NONFINITE
        else:
            bad, disp2 = finish_kick_drift(dt, x, v, w, f, t, f_ext, inv_m, inv_i, x_ref, norm, load, load_next,
                                           owner_end, halo_f, halo_t, chunk_max)
            if bad > 0:
                return s, UNSTABLE_NONFINITE
            if force_rebuild or disp2 > limit2:
                return s + 1, NEEDS_REBUILD
    return nsteps, OK


@njit(cache=True)
def close_pairs(x, v, w, radius, pi, pj, sx, sy, p, g, acc, dt):
    """Book the second half of the last dissipated work of every pair of a list about to be
    replaced (at the present positions and half-step velocities), into ``acc``."""
    for k in range(pi.shape[0]):
        i = pi[k]
        j = pj[k]
        pw = _closing(x[j, 0] + sx[k] - x[i, 0], x[j, 1] + sy[k] - x[i, 1], x[j, 2] - x[i, 2], radius[i], radius[j],
                      v[i, 0], v[i, 1], v[i, 2], v[j, 0], v[j, 1], v[j, 2],
                      w[i, 0], w[i, 1], w[i, 2], w[j, 0], w[j, 1], w[j, 2], p, g, k)
        acc[DISS_NORMAL] += pw[0] * dt
        acc[DISS_SLIDING] += pw[1] * dt
        acc[DISS_ROLLING] += pw[2] * dt
        acc[DISS_TWISTING] += pw[3] * dt


@njit(cache=True, parallel=True)
def kinetic_energies(v, w, masses, inertia):
    """(translational, rotational) kinetic energy [J]."""
    et = 0.0
    er = 0.0
    for i in prange(v.shape[0]):
        et += 0.5 * masses[i] * (v[i, 0] ** 2 + v[i, 1] ** 2 + v[i, 2] ** 2)
        er += 0.5 * inertia[i] * (w[i, 0] ** 2 + w[i, 1] ** 2 + w[i, 2] ** 2)
    return et, er


def pair_chunks(pair_i: np.ndarray, pair_j: np.ndarray, n_grains: int, n_chunks: int):
    """Split a pair list sorted by its first grain into ``n_chunks`` pieces of about equal
    size that start at a new first grain.  Returns (bounds, owner_end, halo length): chunk c
    holds pairs bounds[c]..bounds[c+1], writes grains below owner_end[c] directly and the
    grains owner_end[c] … owner_end[c] + halo − 1 into its halo buffer."""
    n_pairs = len(pair_i)
    bounds = (np.arange(n_chunks + 1, dtype=np.int64) * n_pairs) // n_chunks
    if n_pairs:
        inner = np.minimum(bounds[1:-1], n_pairs - 1)
        bounds[1:-1] = np.where(bounds[1:-1] < n_pairs, np.searchsorted(pair_i, pair_i[inner], side="left"), n_pairs)
    owner_end = np.full(n_chunks, n_grains, dtype=np.int64)
    halo = 0
    for c in range(n_chunks):
        if c < n_chunks - 1 and bounds[c + 1] < n_pairs:
            owner_end[c] = pair_i[bounds[c + 1]]
        if bounds[c + 1] > bounds[c]:
            halo = max(halo, int(pair_j[bounds[c]:bounds[c + 1]].max()) - int(owner_end[c]) + 1)
    return bounds, owner_end, max(halo, 0)
