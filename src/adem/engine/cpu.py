"""CPU time stepping: velocity Verlet for translation and rotation (model.md §3), compiled.

Parallel loops split their work into fixed chunks (one per Numba thread).  Each pair
chunk adds its forces into a buffer of its own, and a per-grain pass sums the buffers in
chunk order, so there is one writer per array element and the result is bitwise the same
for a given input and chunk count, however the threads are scheduled.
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
              "sliding_limit", "rolling_limit", "twisting_limit", "twisting_torque", "relative_motion"):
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
_N_CHUNK_ACC = 13  # per chunk: 4 powers, elastic, adhesive, 3 wall force, contacts, δ_max, ratio, spare


@njit(cache=True, parallel=True)
def kick_drift(dt, x, v, w, f, t, inv_m, inv_i, x_ref, chunk_max):
    """First half kick and drift of every mobile grain; returns the largest squared
    displacement since the neighbour list was built [m²]."""
    n = x.shape[0]
    nch = chunk_max.shape[0]
    hdt = 0.5 * dt
    for c in prange(nch):
        worst = 0.0
        for i in range(c * n // nch, (c + 1) * n // nch):
            im = inv_m[i] * hdt
            if im == 0.0:
                continue
            ii = inv_i[i] * hdt
            d2 = 0.0
            for k in range(3):
                v[i, k] += f[i, k] * im
                w[i, k] += t[i, k] * ii
                x[i, k] += v[i, k] * dt
                dk = x[i, k] - x_ref[i, k]
                d2 += dk * dk
            worst = max(worst, d2)
        chunk_max[c] = worst
    return chunk_max.max()


@njit(cache=True, parallel=True)
def pair_forces(x, v, w, radius, immobile, pi, pj, sx, sy, bounds, p, g, fbuf, tbuf, chunk_acc, overlap_limit):
    """Contact forces and torques of every listed pair into the per-chunk buffers, and the
    per-chunk energies, powers, wall force and overlap statistics into ``chunk_acc``
    (slot 11: the largest δ − overlap_limit · min(R_i, R_j), positive when exceeded)."""
    nch = bounds.shape[0] - 1
    for c in prange(nch):
        fb = fbuf[c]
        tb = tbuf[c]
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
                w[i, 0], w[i, 1], w[i, 2], w[j, 0], w[j, 1], w[j, 2], p, g, k)
            p_n += pw_n
            p_s += pw_s
            p_r += pw_r
            p_w += pw_w
            if delta == 0.0:
                continue
            fb[i, 0] += fx
            fb[i, 1] += fy
            fb[i, 2] += fz
            fb[j, 0] -= fx
            fb[j, 1] -= fy
            fb[j, 2] -= fz
            tb[i, 0] += tix
            tb[i, 1] += tiy
            tb[i, 2] += tiz
            tb[j, 0] += tjx
            tb[j, 1] += tjy
            tb[j, 2] += tjz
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
def _gather(i, f, t, f_ext, fbuf, tbuf):
    """f[i], t[i] = external force + the chunk buffers summed in chunk order; buffers
    cleared.  Returns whether both are finite."""
    finite = True
    for k in range(3):
        fk = f_ext[i, k]
        tk = 0.0
        for c in range(fbuf.shape[0]):
            fk += fbuf[c, i, k]
            tk += tbuf[c, i, k]
            fbuf[c, i, k] = 0.0
            tbuf[c, i, k] = 0.0
        f[i, k] = fk
        t[i, k] = tk
        finite = finite and math.isfinite(fk) and math.isfinite(tk)
    return finite


@njit(cache=True, parallel=True)
def gather_kick(dt, v, w, f, t, f_ext, inv_m, inv_i, fbuf, tbuf):
    """Gather the forces and give the second half kick.  Returns the number of grains
    with a non-finite force or torque."""
    hdt = 0.5 * dt
    bad = 0
    for i in prange(v.shape[0]):
        if not _gather(i, f, t, f_ext, fbuf, tbuf):
            bad += 1
        im = inv_m[i] * hdt
        ii = inv_i[i] * hdt
        for k in range(3):
            v[i, k] += f[i, k] * im
            w[i, k] += t[i, k] * ii
    return bad


@njit(cache=True, parallel=True)
def gather_kick_drift(dt, x, v, w, f, t, f_ext, inv_m, inv_i, x_ref, fbuf, tbuf, chunk_max):
    """One pass that ends a step and starts the next: gather, second half kick, first half
    kick, drift.  The arithmetic is that of gather_kick followed by kick_drift.  Returns
    (non-finite grains, largest squared displacement since the list was built [m²])."""
    n = x.shape[0]
    nch = chunk_max.shape[0]
    hdt = 0.5 * dt
    bad = 0
    for c in prange(nch):
        worst = 0.0
        for i in range(c * n // nch, (c + 1) * n // nch):
            if not _gather(i, f, t, f_ext, fbuf, tbuf):
                bad += 1
            im = inv_m[i] * hdt
            if im == 0.0:
                continue
            ii = inv_i[i] * hdt
            d2 = 0.0
            for k in range(3):
                v[i, k] += f[i, k] * im
                w[i, k] += t[i, k] * ii
                v[i, k] += f[i, k] * im
                w[i, k] += t[i, k] * ii
                x[i, k] += v[i, k] * dt
                dk = x[i, k] - x_ref[i, k]
                d2 += dk * dk
            worst = max(worst, d2)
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
def evaluate_forces(x, v, w, f, t, f_ext, radius, immobile, pi, pj, sx, sy, bounds, p, g,
                    fbuf, tbuf, chunk_acc, acc, overlap_limit):
    """Forces and torques at the present state without moving anything; returns the
    number of grains with a non-finite force."""
    pair_forces(x, v, w, radius, immobile, pi, pj, sx, sy, bounds, p, g, fbuf, tbuf, chunk_acc, overlap_limit)
    _collect(chunk_acc, acc, 0.0)
    zero = np.zeros(v.shape[0])
    return gather_kick(0.0, v, w, f, t, f_ext, zero, zero, fbuf, tbuf)


@njit(cache=True)
def advance(nsteps, resume, force_rebuild, dt, x, v, w, f, t, f_ext, inv_m, inv_i, radius, immobile,
            x_ref, half_skin, pi, pj, sx, sy, bounds, p, g, fbuf, tbuf, chunk_acc, chunk_max, acc,
            overlap_limit):
    """Up to ``nsteps`` velocity-Verlet steps.

    Returns (completed, status).  With status NEEDS_REBUILD, step ``completed`` has been
    drifted but not finished: rebuild the neighbour list and call again with resume=True,
    which starts with that step's force evaluation.  With an UNSTABLE status (overlap
    beyond overlap_limit · min(R_i, R_j), or a non-finite force) the state is suspect and
    the caller restores its last good copy.
    """
    limit2 = half_skin * half_skin
    if nsteps == 0:
        return 0, OK
    if not resume:
        if kick_drift(dt, x, v, w, f, t, inv_m, inv_i, x_ref, chunk_max) > limit2 or force_rebuild:
            return 0, NEEDS_REBUILD
    for s in range(nsteps):
        pair_forces(x, v, w, radius, immobile, pi, pj, sx, sy, bounds, p, g, fbuf, tbuf, chunk_acc, overlap_limit)
        _collect(chunk_acc, acc, dt)
        if acc[OVERLAP_EXCESS] > 0.0:
            return s, UNSTABLE_OVERLAP
        if s == nsteps - 1:
            if gather_kick(dt, v, w, f, t, f_ext, inv_m, inv_i, fbuf, tbuf) > 0:
                return s, UNSTABLE_NONFINITE
        else:
            bad, disp2 = gather_kick_drift(dt, x, v, w, f, t, f_ext, inv_m, inv_i, x_ref, fbuf, tbuf, chunk_max)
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


def chunk_bounds(n_items: int, n_chunks: int) -> np.ndarray:
    """Equal contiguous ranges: bounds[c]..bounds[c+1] for chunk c."""
    return (np.arange(n_chunks + 1, dtype=np.int64) * n_items) // n_chunks
