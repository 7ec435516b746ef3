"""CPU time stepping: velocity Verlet for translation and rotation (docs/model.md, "Integrator"), compiled.

Parallel loops split their work into fixed chunks: their number is set by the system
(chunk_count: from the grain count and the pair list, a power of two), never by the
thread count, and the threads share them out (prange, statically).  The pair list is
sorted by its first grain i (< j), and the grains are sorted in space, so pair chunk c
only touches grains from its first i upwards.  Chunk c owns the grains
[owner_end[c−1], owner_end[c]) and adds forces straight into f and t there; a force on a
grain j ≥ owner_end[c] (a few layers of grains past its end) goes into the chunk's own
halo buffer instead, and before the grains' second half kick each chunk adds into its own
grains the halos of the chunks before it, in chunk order (_take_halos).  So every array
element has one writer, every sum has a fixed order, and the result is bitwise the same
for a given input and chunk count on any number of threads, however they are scheduled
(the kinetic energy too: fixed blocks, added in order).  After a run's first step, the
pair pass also ends each grain's previous step just before its pairs need it
(pair_forces with ``finish``), so a step sweeps the grains once.

Handing the chunks to the threads as they come free (an atomic counter) was tried and not
kept: beside a busy process it was no faster (a descheduled thread still holds up the end
of every parallel loop), and alone it measured slower (benchmarks/README.md, bench_load.py);
the engine runs fewer threads instead while the cores are shared (engine.CoreShare).

The pair pass (pair_forces) runs the contact law over blocks of BLOCK pairs as SIMD code
(4 pairs per AVX2 instruction), into a scratch, and then adds the block's results into the
grains in pair order.  LLVM vectorises that loop only while (1) Numba marks its arrays as
not aliased, which it does for a parallel loop in whose body no array is sliced or
assigned and no element of a bool array is read: so every memory and scratch row is
sliced beforehand and handed in as an array of its own, the law's parameters are a tuple,
and the wall flags are read as uint8; (2) no array is read and written in the same loop,
hence the double-buffered pair memory; (3) the law (adem.model.contact) has one return
statement per function and no loops, and divisions raise nothing (error_model="numpy").
And it runs fast only while (4) every index in the pair loops is unsigned (np.uint64):
Numba checks each signed index for wrap-around (a negative one counts from the end), and
that check turns a block's contiguous loads and stores into gathers and scatters (a third
of the pair pass's time).  Mind that NumPy's rules make uint64 ± int64 a float64, so the
constants there are uint64 too.  tests/test_engine_simd.py checks the machine code.
"""
from __future__ import annotations

import glob
import hashlib
import math
import os

import numpy as np
from numba import njit, prange

from ...model import law
from ...model.layout import ACC, MEMORY, MEMORY_DTYPE, N_MEMORY, N_OUT, OUT, Memory, slots
from .. import frame as _frame_layout
from ..base import NEEDS_REBUILD, OK, UNSTABLE_NONFINITE, UNSTABLE_OVERLAP
from ..frame import FACTORS, LENGTHS, RATES, REBUILD_SCALE, SCALES
from .prefetch import prefetch


def inlined_sources() -> list[str]:
    """The files whose code the kernels here inline: the contact laws'
    (adem.model.law.kernel_sources) and the box frame's offsets (adem.engine.frame)."""
    return [*law.kernel_sources(), _frame_layout.__file__]


def drop_stale_cache(sources, cache: str) -> None:
    """Numba keys a cached kernel by the file that defines it only, not by the ``sources``
    it inlines: the kernels' cache files under ``cache`` are removed whenever one of those
    files has changed since the last call (a digest of them is kept there)."""
    digest = hashlib.sha256()
    for source in sources:
        with open(source, "rb") as fh:
            digest.update(fh.read())
    digest = digest.hexdigest()
    marker = os.path.join(cache, "kernels.contact-law.sha256")
    try:
        with open(marker) as fh:
            if fh.read() == digest:
                return
    except OSError:
        pass
    for stale in glob.glob(os.path.join(cache, "**", "kernels.*.nb[ic]"), recursive=True):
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


drop_stale_cache(inlined_sources(), os.environ.get("NUMBA_CACHE_DIR")
                 or os.path.join(os.path.dirname(os.path.abspath(__file__)), "__pycache__"))

# The contact law of the parameters handed in (adem.model.law picks it by their type):
# Numba compiles, and caches, the kernels once for each law.
_pair = law.pair_interaction
_closing = law.closing_power

# per chunk of pair_forces: the dissipated powers, elastic and adhesive energy, the wall
# force, contacts, δ_max, the largest overlap excess and the deforming box's power
CHUNK = slots("Chunk", ("power_normal", "power_sliding", "power_rolling", "power_twisting", "elastic", "adhesive",
                        "wall_force_x", "wall_force_y", "wall_force_z", "contacts", "max_overlap", "overlap_excess",
                        "power_box"))
Chunk = type(CHUNK)
_N_CHUNK_ACC = len(CHUNK)


# The per-grain work uses the N×3 arrays as flat views (element 3i + k), which compiles
# to much tighter code than 2-D indexing.

# The box frame (``frame``): adem.engine.frame, the layout both backends share.


@njit(cache=True)
def _deform(frame):
    """One step of the box: L and S times exp(e dt).  Returns True once the smallest S is
    below frame[REBUILD_SCALE]: the affine shrinking may have brought an unlisted pair into
    contact, and the list must be rebuilt."""
    low = np.inf
    for k in range(3):
        frame[LENGTHS + k] *= frame[FACTORS + k]
        frame[SCALES + k] *= frame[FACTORS + k]
        low = min(low, frame[SCALES + k])
    return low < frame[REBUILD_SCALE]


@njit(cache=True, inline="always")
def _scales(frame):
    """The drift's factors of a box ``frame`` as a tuple: exp(e dt) and S for x, y, z."""
    return (frame[FACTORS], frame[FACTORS + 1], frame[FACTORS + 2], frame[SCALES], frame[SCALES + 1],
            frame[SCALES + 2])


@njit(cache=True, inline="always")
def _kick_drift_grain(i, dt, x, v, w, f, t, f_ext, has_ext, inv_m, inv_i, x_ref, limit2, scales, impulse):
    """First half kick and drift of grain i (np.uint64), then f, t reset for the next force
    accumulation (to f_ext, or to zero without ``has_ext``, which spares reading f_ext);
    returns 1 if it has moved more than √limit2 since the list was built (relative to its
    place there mapped with the box, x_ref · S; ``scales``: _scales of the box), else 0.
    An immobile grain (inv_m = 0) keeps its velocity, and adds the force of the last
    evaluation times dt to its ``impulse`` (the work of a prescribed grain is −v · impulse)."""
    hdt = 0.5 * dt
    im = inv_m[i] * hdt
    ii = inv_i[i] * hdt
    d2 = 0.0
    three = np.uint64(3)
    if inv_m[i] == 0.0:
        for k in range(three):
            impulse[three * i + k] += f[three * i + k] * dt
    for k in range(three):
        a = three * i + k
        v[a] += f[a] * im
        w[a] += t[a] * ii
        x[a] = x[a] * scales[k] + v[a] * dt
        d = x[a] - x_ref[a] * scales[k + three]
        d2 += d * d
        f[a] = f_ext[a] if has_ext else 0.0
        t[a] = 0.0
    return 1 if d2 > limit2 else 0


@njit(cache=True, parallel=True)
def kick_drift(dt, x, v, w, f, t, f_ext, has_ext, inv_m, inv_i, x_ref, limit2, frame, impulse, counts):
    """First half kick and drift of every grain (immobile ones have inv_m = 0); returns
    how many grains have moved more than √limit2 [m] since the neighbour list was built."""
    n = x.shape[0]
    nch = counts.shape[0]
    xf, vf, wf, ff, tf = x.reshape(-1), v.reshape(-1), w.reshape(-1), f.reshape(-1), t.reshape(-1)
    ef, rf, jf = f_ext.reshape(-1), x_ref.reshape(-1), impulse.reshape(-1)
    scales = _scales(frame)
    for c in prange(nch):
        moved = 0
        for i in range(np.uint64(c * n // nch), np.uint64((c + 1) * n // nch)):
            moved += _kick_drift_grain(i, dt, xf, vf, wf, ff, tf, ef, has_ext, inv_m, inv_i, rf, limit2, scales, jf)
        counts[c, 1] = moved
    return counts[:, 1].sum()


# Pairs per block of pair_forces: the contact law runs over a block at a time into the
# per-chunk scratch (SIMD code), whose results are then added into the grains.
BLOCK = 64
# _finish_grains asks for each grain's rows AHEAD grains before it ends that grain: the
# pair pass ends its grains in bursts of about a block of pairs' worth, too fast for the
# hardware prefetcher to keep up with the dozen arrays it reads from main memory in a
# large body (1.1e6 grains, 2 threads: ≈ 7 % less time; ≈ 2 % more in a small one).
AHEAD = 192
N_SCRATCH = N_OUT  # the outputs of pair_interaction besides the memory (layout.OUT)


def scratch_buffer(n_chunks: int) -> np.ndarray:
    """The scratch of pair_forces: for each chunk, N_SCRATCH rows of BLOCK floats, one
    after the other (so that a chunk's rows lie together, away from the other chunks')."""
    return np.zeros((n_chunks + 1) * N_SCRATCH * BLOCK)


@njit(cache=True, inline="always")
def _scratch_row(scratch, r, n_chunks):
    """Row r of the scratch as one array over all chunks: chunk c's block is at
    c · N_SCRATCH · BLOCK onwards."""
    return scratch[r * BLOCK:r * BLOCK + n_chunks * N_SCRATCH * BLOCK]


def memory_rows(n_pairs: int, n_rows: int = N_MEMORY, dtype=MEMORY_DTYPE) -> np.ndarray:
    """Fresh pair memory for ``n_pairs`` pairs: two sets (the last evaluation's and the one
    being written; see pair_forces), each in blocks of BLOCK pairs that hold their
    N_MEMORY rows (layout.MEMORY) one after the other: pair k's row r is [k // BLOCK, r, k % BLOCK].
    A pass over the pairs then reads one stream of memory and writes one, instead of
    N_MEMORY each (many concurrent streams defeat the hardware prefetcher).  The law's
    per-pair history is kept the same way: history_rows."""
    return np.zeros((2, -(-n_pairs // BLOCK), n_rows, BLOCK), dtype=dtype)


def history_rows(n_pairs: int, n_history: int) -> np.ndarray:
    """Fresh per-pair history (float64, the law's HISTORY rows; none for the seed's law),
    laid out as memory_rows."""
    return memory_rows(n_pairs, n_history, np.float64)


def memory_table(rows: np.ndarray, n_pairs: int) -> np.ndarray:
    """One set of memory_rows (or history_rows) as a (n_pairs, rows) table (a copy)."""
    return rows.transpose(0, 2, 1).reshape(rows.shape[0] * BLOCK, rows.shape[1])[:n_pairs].copy()


def set_memory_table(rows: np.ndarray, table: np.ndarray) -> None:
    """Write a (pairs, rows) table into one set of memory_rows (or history_rows)."""
    padded = np.zeros((rows.shape[0] * BLOCK, rows.shape[1]), dtype=rows.dtype)
    padded[:len(table)] = table
    rows[:] = padded.reshape(rows.shape[0], BLOCK, rows.shape[1]).transpose(0, 2, 1)


@njit(cache=True, inline="always")
def _memory_of(rows, b, m):
    """Pair memory (layout.Memory) at block b, place m of one set of memory_rows."""
    return Memory(damping=rows[b, MEMORY.damping, m], sliding_x=rows[b, MEMORY.sliding_x, m],
                  sliding_y=rows[b, MEMORY.sliding_y, m], sliding_z=rows[b, MEMORY.sliding_z, m],
                  rolling_x=rows[b, MEMORY.rolling_x, m], rolling_y=rows[b, MEMORY.rolling_y, m],
                  rolling_z=rows[b, MEMORY.rolling_z, m], twisting=rows[b, MEMORY.twisting, m],
                  in_contact=rows[b, MEMORY.in_contact, m])


@njit(cache=True, inline="always")
def _finish_grains(g0, g1, dt, x, v, w, f, t, f_ext, has_ext, inv_m, inv_i, x_ref, norm, load, load_next, limit2,
                   scales, impulse):
    """_finish_grain then _kick_drift_grain for grains g0 … g1 − 1 (flat N×3 arrays):
    the end of one step and the start of the next.  Returns (non-finite, moved) counts."""
    bad = 0
    moved = 0
    last = np.uint64(inv_m.shape[0] - 1)
    for i in range(np.uint64(g0), np.uint64(g1)):
        ahead = min(i + np.uint64(AHEAD), last)
        a = np.uint64(3) * ahead
        prefetch(x, a)
        prefetch(v, a)
        prefetch(w, a)
        prefetch(f, a)
        prefetch(t, a)
        prefetch(x_ref, a)
        if i % np.uint64(8) == 0:
            prefetch(inv_m, ahead)
            prefetch(inv_i, ahead)
            prefetch(norm, ahead)
            prefetch(load, ahead)
            prefetch(load_next, ahead)
        bad += _finish_grain(i, 0.5 * dt, v, w, f, t, inv_m, inv_i, norm, load, load_next)
        moved += _kick_drift_grain(i, dt, x, v, w, f, t, f_ext, has_ext, inv_m, inv_i, x_ref, limit2, scales, impulse)
    return bad, moved


@njit(cache=True, parallel=True, error_model="numpy")
def pair_forces(x, v, w, radius, immobile, pi, pj, sx, sy, sz, frame, bounds, p, memory, history, cur, norm, load,
                load_next,
                f, t, owner_end, halo_f, halo_t, scratch, chunk_acc, overlap_limit,
                finish, dt, f_ext, has_ext, inv_m, inv_i, x_ref, limit2, impulse, reached, counts):
    """Contact forces and torques of every listed pair added into f, t (which hold the
    external forces and zero torques on entry) and the chunk halos; the per-chunk
    energies, powers, wall force and overlap statistics into ``chunk_acc`` (slot 11: the
    largest δ − overlap_limit · min(R_i, R_j), positive when exceeded; slot 12: the power
    the deforming box puts in, −Σ F_j · (e ⊙ r_ij), see ``frame``).  A pair's j lies at
    x_j + (sx L_x, sy L_y, sz L_z) (the periodic shifts in box lengths, ``frame``).  Each contact also
    adds norm_i + norm_j to both grains' ``load_next`` (halo slot 3), from which the end of
    the step (_finish_grain) makes the stability loads of the next evaluation.

    The pair memory and history of the last evaluation are read from memory[cur],
    history[cur] and the new ones written to [1 − cur] (the caller flips ``cur``); dt is
    the time since the last evaluation [s] (0: not a step).  Every row is handed to the loop as an
    array of its own, and no array is sliced inside it: Numba then compiles the loop with
    its arrays marked as not aliased, and the contact law over a block runs as SIMD code.
    ``scratch`` (scratch_buffer) holds a block's results until they are added into the
    grains, in pair order (so the sums are bitwise those of a scalar loop).

    With ``finish``, f and t hold instead the last evaluation's forces, without the halos,
    and the pass also ends that step and starts this one for every grain (halos, second
    half kick, first half kick, drift: _finish_grains), each just before the first block
    of pairs that reads it (up to the block's largest j).  A partner is then still in the
    cache from its drift when its pairs come, instead of being fetched from main memory
    once more (in a wide body the partners lie about a z-layer ahead).  The pairs of the
    chunks before c read chunk c's grains below ``reached[c]`` (pair_chunks): each chunk
    ends those in a first parallel loop.
    Returns (grains with a non-finite force, grains moved more than √limit2 [m] since the
    list was built); the second needs a rebuild, and the forces evaluated on the old
    list must be dropped (discard_forces).  Without ``finish``: (0, 0).  The callers hand
    ``finish`` in as np.bool_, a bool type and not a literal True or False: so one
    compilation serves both (a literal compiled the pass twice per law).
    """
    nch = bounds.shape[0] - 1
    # flat views (element 3i + k) of the N×3 arrays: no other view of them enters the loops,
    # which Numba compiles as if no two arrays alias
    xf, vf, wf, ff, tf = x.reshape(-1), v.reshape(-1), w.reshape(-1), f.reshape(-1), t.reshape(-1)
    ef, rf, jf = f_ext.reshape(-1), x_ref.reshape(-1), impulse.reshape(-1)
    scales = _scales(frame)
    if finish:
        for c in prange(nch):
            g0 = 0 if c == 0 else owner_end[c - 1]
            _take_halos(c, g0, owner_end[c], ff, tf, load_next, owner_end, halo_f, halo_t)
            first_bad, first_moved = _finish_grains(g0, min(reached[c], owner_end[c]), dt, xf, vf, wf, ff, tf, ef,
                                                    has_ext, inv_m, inv_i, rf, norm, load, load_next, limit2, scales,
                                                    jf)
            counts[c, 0] = first_bad
            counts[c, 1] = first_moved
    # p: the law's parameters, a namedtuple of floats (an array handed to it would count as an alias)
    lx, ly, lz = frame[LENGTHS], frame[LENGTHS + 1], frame[LENGTHS + 2]
    ex, ey, ez = frame[RATES], frame[RATES + 1], frame[RATES + 2]
    deforming = ex != 0.0 or ey != 0.0 or ez != 0.0
    wall = immobile.view(np.uint8)  # (an element of a bool array would count as an alias too)
    old = memory[cur]  # pair k's row r is old[k // BLOCK, r, k % BLOCK] (memory_rows)
    new = memory[1 - cur]
    h_old = history[cur]  # the law's per-pair history, the same way (history_rows)
    h_new = history[1 - cur]
    # unsigned indices for the SIMD loop (see the module docs)
    u0, u1, u2, u3 = np.uint64(0), np.uint64(1), np.uint64(2), np.uint64(3)
    # the scratch rows of the law's outputs (layout.OUT)
    s_fx, s_fy, s_fz = (_scratch_row(scratch, OUT.force_x, nch), _scratch_row(scratch, OUT.force_y, nch),
                        _scratch_row(scratch, OUT.force_z, nch))
    s_tix, s_tiy, s_tiz = (_scratch_row(scratch, OUT.torque_i_x, nch), _scratch_row(scratch, OUT.torque_i_y, nch),
                           _scratch_row(scratch, OUT.torque_i_z, nch))
    s_tjx, s_tjy, s_tjz = (_scratch_row(scratch, OUT.torque_j_x, nch), _scratch_row(scratch, OUT.torque_j_y, nch),
                           _scratch_row(scratch, OUT.torque_j_z, nch))
    s_el, s_ad = _scratch_row(scratch, OUT.elastic, nch), _scratch_row(scratch, OUT.adhesive, nch)
    s_pn, s_ps = _scratch_row(scratch, OUT.power_normal, nch), _scratch_row(scratch, OUT.power_sliding, nch)
    s_pr, s_pw = _scratch_row(scratch, OUT.power_rolling, nch), _scratch_row(scratch, OUT.power_twisting, nch)
    s_ov = _scratch_row(scratch, OUT.overlap, nch)
    for c in prange(nch):
        end = owner_end[c]
        uend = np.uint64(end)
        uc = np.uint64(c)
        done = max(0 if c == 0 else owner_end[c - 1], min(reached[c], end))  # grains finished so far
        bad = 0
        moved = 0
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
        p_box = 0.0
        for blk in range(bounds[c] // BLOCK, (bounds[c + 1] + BLOCK - 1) // BLOCK):  # the memory's blocks
            k0 = max(blk * BLOCK, bounds[c])
            k1 = min((blk + 1) * BLOCK, bounds[c + 1])
            kb = blk * BLOCK
            if finish:
                need = done
                for k in range(np.uint64(k0), np.uint64(k1)):
                    need = max(need, pj[k] + 1)
                need = min(need, end)
                if need > done:
                    nb, nm = _finish_grains(done, need, dt, xf, vf, wf, ff, tf, ef, has_ext, inv_m, inv_i, rf, norm,
                                            load, load_next, limit2, scales, jf)
                    bad += nb
                    moved += nm
                    done = need
            ublk = np.uint64(blk)
            uo = np.uint64(c * N_SCRATCH * BLOCK)  # the chunk's scratch block
            um = np.uint64(k0 - kb)  # the first pair's place in its memory block
            uk = np.uint64(k0)
            for n in range(u0, np.uint64(k1 - k0)):  # the contact law, SIMD
                k = uk + n
                i = np.uint64(pi[k])
                j = np.uint64(pj[k])
                a = u3 * i
                b = u3 * j
                m = um + n
                dx = xf[b] + sx[k] * lx - xf[a]
                dy = xf[b + u1] + sy[k] * ly - xf[a + u1]
                dz = xf[b + u2] + sz[k] * lz - xf[a + u2]
                r = _pair(dx, dy, dz, radius[i], radius[j], vf[a], vf[a + u1], vf[a + u2],
                               vf[b] + ex * dx, vf[b + u1] + ey * dy, vf[b + u2] + ez * dz,
                          wf[a], wf[a + u1], wf[a + u2], wf[b], wf[b + u1], wf[b + u2], p,
                          _memory_of(old, ublk, m), law.history_of(p, h_old, ublk, m), load[i], load[j], dt)
                o = uo + n
                s_fx[o] = r.force_x
                s_fy[o] = r.force_y
                s_fz[o] = r.force_z
                s_tix[o] = r.torque_i_x
                s_tiy[o] = r.torque_i_y
                s_tiz[o] = r.torque_i_z
                s_tjx[o] = r.torque_j_x
                s_tjy[o] = r.torque_j_y
                s_tjz[o] = r.torque_j_z
                s_el[o] = r.elastic
                s_ad[o] = r.adhesive
                s_pn[o] = r.power_normal
                s_ps[o] = r.power_sliding
                s_pr[o] = r.power_rolling
                s_pw[o] = r.power_twisting
                s_ov[o] = r.overlap
                law.set_memory(p, new, ublk, m, r)
                law.set_history(p, h_new, ublk, m, r)
            for n in range(u0, np.uint64(k1 - k0)):  # into the grains, in pair order
                k = uk + n
                o = uo + n
                p_n += s_pn[o]
                p_s += s_ps[o]
                p_r += s_pr[o]
                p_w += s_pw[o]
                delta = s_ov[o]
                if delta == 0.0:
                    continue
                i = np.uint64(pi[k])
                j = np.uint64(pj[k])
                fx = s_fx[o]
                fy = s_fy[o]
                fz = s_fz[o]
                a = u3 * i
                ff[a] += fx
                ff[a + u1] += fy
                ff[a + u2] += fz
                tf[a] += s_tix[o]
                tf[a + u1] += s_tiy[o]
                tf[a + u2] += s_tiz[o]
                weight = norm[i] + norm[j]
                load_next[i] += weight
                # j is this chunk's: write it directly, else into the halo.  (Written out twice:
                # picking the target array into a variable would count as an alias, above.)
                if j < uend:
                    b = u3 * j
                    ff[b] -= fx
                    ff[b + u1] -= fy
                    ff[b + u2] -= fz
                    tf[b] += s_tjx[o]
                    tf[b + u1] += s_tjy[o]
                    tf[b + u2] += s_tjz[o]
                    load_next[j] += weight
                else:
                    h = j - uend
                    halo_f[uc, h, 0] -= fx
                    halo_f[uc, h, 1] -= fy
                    halo_f[uc, h, 2] -= fz
                    halo_t[uc, h, 0] += s_tjx[o]
                    halo_t[uc, h, 1] += s_tjy[o]
                    halo_t[uc, h, 2] += s_tjz[o]
                    halo_f[uc, h, 3] += weight
                if wall[i]:
                    wfx += fx
                    wfy += fy
                    wfz += fz
                elif wall[j]:
                    wfx -= fx
                    wfy -= fy
                    wfz -= fz
                if deforming:  # fx, fy, fz is the force on i: −F_j
                    c3 = u3 * j
                    p_box += (fx * ex * (xf[c3] + sx[k] * lx - xf[a])
                              + fy * ey * (xf[c3 + u1] + sy[k] * ly - xf[a + u1])
                              + fz * ez * (xf[c3 + u2] + sz[k] * lz - xf[a + u2]))
                e_el += s_el[o]
                e_ad += s_ad[o]
                n_contact += 1
                ov_max = max(ov_max, delta)
                excess_max = max(excess_max, delta - overlap_limit * min(radius[i], radius[j]))
        chunk_acc[c, CHUNK.power_normal] = p_n
        chunk_acc[c, CHUNK.power_sliding] = p_s
        chunk_acc[c, CHUNK.power_rolling] = p_r
        chunk_acc[c, CHUNK.power_twisting] = p_w
        chunk_acc[c, CHUNK.elastic] = e_el
        chunk_acc[c, CHUNK.adhesive] = e_ad
        chunk_acc[c, CHUNK.wall_force_x] = wfx
        chunk_acc[c, CHUNK.wall_force_y] = wfy
        chunk_acc[c, CHUNK.wall_force_z] = wfz
        chunk_acc[c, CHUNK.contacts] = n_contact
        chunk_acc[c, CHUNK.max_overlap] = ov_max
        chunk_acc[c, CHUNK.overlap_excess] = excess_max
        chunk_acc[c, CHUNK.power_box] = p_box
        if finish:
            nb, nm = _finish_grains(done, end, dt, xf, vf, wf, ff, tf, ef, has_ext, inv_m, inv_i, rf, norm, load,
                                    load_next, limit2, scales, jf)
            counts[c, 0] += bad + nb
            counts[c, 1] += moved + nm
    if finish:
        return counts[:, 0].sum(), counts[:, 1].sum()
    return 0, 0


@njit(cache=True, inline="always")
def _take_halos(c, g0, g1, f, t, load_next, owner_end, halo_f, halo_t):
    """Add into chunk c's grains g0 … g1 − 1 (flat N×3 f, t) what the chunks before it left
    in their halos, chunk by chunk in chunk order, and clear those halo entries.  Every
    halo entry belongs to one grain and so to one chunk: the chunks can do this in
    parallel, and each grain gets the same sums in the same order as from a serial loop."""
    width = halo_f.shape[1]
    for s in range(c):
        start = owner_end[s]
        lo = max(g0, start)
        hi = min(g1, start + width)
        for i in range(lo, hi):
            o = i - start
            for k in range(3):
                f[3 * i + k] += halo_f[s, o, k]
                t[3 * i + k] += halo_t[s, o, k]
                halo_f[s, o, k] = 0.0
                halo_t[s, o, k] = 0.0
            load_next[i] += halo_f[s, o, 3]
            halo_f[s, o, 3] = 0.0


@njit(cache=True, inline="always")
def _finish_grain(i, hdt, v, w, f, t, inv_m, inv_i, norm, load, load_next):
    """Second half kick of grain i (np.uint64; flat N×3 arrays), and its stability load
    norm_i · Σ_contacts (norm_i + norm_j) (contact.stability_loads) from this evaluation's
    contacts; returns 1 if its force or torque is not finite, else 0."""
    load[i] = norm[i] * load_next[i]
    load_next[i] = 0.0
    im = inv_m[i] * hdt
    ii = inv_i[i] * hdt
    zero = 0.0  # x − x is 0 exactly for finite x, NaN for ±inf and NaN
    three = np.uint64(3)
    for k in range(three):
        a = three * i + k
        zero += (f[a] - f[a]) + (t[a] - t[a])
        v[a] += f[a] * im
        w[a] += t[a] * ii
    return 0 if zero == 0.0 else 1


@njit(cache=True, parallel=True)
def finish_kick(dt, v, w, f, t, inv_m, inv_i, norm, load, load_next, owner_end, halo_f, halo_t, counts):
    """Complete the forces with the halos and give the second half kick, chunk by chunk.
    Returns the number of grains with a non-finite force or torque."""
    nch = owner_end.shape[0]
    vf, wf, ff, tf = v.reshape(-1), w.reshape(-1), f.reshape(-1), t.reshape(-1)
    for c in prange(nch):
        g0 = 0 if c == 0 else owner_end[c - 1]
        _take_halos(c, g0, owner_end[c], ff, tf, load_next, owner_end, halo_f, halo_t)
        bad = 0
        for i in range(np.uint64(g0), np.uint64(owner_end[c])):
            bad += _finish_grain(i, 0.5 * dt, vf, wf, ff, tf, inv_m, inv_i, norm, load, load_next)
        counts[c, 0] = bad
    return counts[:, 0].sum()


@njit(cache=True)
def discard_forces(f, t, f_ext, load_next, halo_f, halo_t):
    """Drop a force evaluation: f, t back to the external forces and zero torques, no
    stability-load sums, empty halos."""
    f[:] = f_ext
    t[:] = 0.0
    load_next[:] = 0.0
    halo_f[:] = 0.0
    halo_t[:] = 0.0


# (chunk slot, accumulator slot) of the powers integrated over time, and of the sums of
# the last evaluation (energies, wall force, contacts)
_DISSIPATED = ((CHUNK.power_normal, ACC.dissipated_normal), (CHUNK.power_sliding, ACC.dissipated_sliding),
               (CHUNK.power_rolling, ACC.dissipated_rolling), (CHUNK.power_twisting, ACC.dissipated_twisting),
               (CHUNK.power_box, ACC.work_box))
_SUMMED = ((CHUNK.elastic, ACC.elastic), (CHUNK.adhesive, ACC.adhesive), (CHUNK.wall_force_x, ACC.wall_force_x),
           (CHUNK.wall_force_y, ACC.wall_force_y), (CHUNK.wall_force_z, ACC.wall_force_z),
           (CHUNK.contacts, ACC.contacts))


@njit(cache=True, inline="always")
def _chunk_sum(chunk_acc, slot):
    """Σ over the chunks, in chunk order, of one slot of chunk_acc."""
    s = 0.0
    for c in range(chunk_acc.shape[0]):
        s += chunk_acc[c, slot]
    return s


@njit(cache=True)
def _collect(chunk_acc, acc, dt):
    """Fold the chunk results of one force evaluation into ``acc``; dt = 0 leaves the
    dissipated energies untouched (a force evaluation that is not a time step)."""
    for slot, target in _DISSIPATED:
        acc[target] += _chunk_sum(chunk_acc, slot) * dt
    for slot, target in _SUMMED:
        acc[target] = _chunk_sum(chunk_acc, slot)
    acc[ACC.max_overlap] = chunk_acc[:, CHUNK.max_overlap].max()
    acc[ACC.overlap_excess] = chunk_acc[:, CHUNK.overlap_excess].max()


@njit(cache=True)
def evaluate_forces(x, v, w, f, t, f_ext, has_ext, radius, immobile, pi, pj, sx, sy, sz, frame, bounds, p, memory,
                    history, cur, norm, load, load_next, owner_end, halo_f, halo_t, scratch, chunk_acc, counts, acc,
                    overlap_limit):
    """Forces and torques at the present state without moving anything; returns the
    number of grains with a non-finite force.  ``cur`` (1,) is the memory set of the last
    evaluation (pair_forces), flipped here."""
    f[:] = f_ext
    t[:] = 0.0
    zero = np.zeros(v.shape[0])
    pair_forces(x, v, w, radius, immobile, pi, pj, sx, sy, sz, frame, bounds, p, memory, history, cur[0], norm, load,
                load_next, f, t, owner_end, halo_f, halo_t, scratch, chunk_acc, overlap_limit, np.bool_(False), 0.0,
                f_ext, has_ext, zero, zero, x, 0.0, f, owner_end, counts)
    cur[0] = 1 - cur[0]
    _collect(chunk_acc, acc, 0.0)
    return finish_kick(0.0, v, w, f, t, zero, zero, norm, load, load_next, owner_end, halo_f, halo_t, counts)


@njit(cache=True)
def advance(nsteps, resume, force_rebuild, dt, x, v, w, f, t, f_ext, has_ext, inv_m, inv_i, radius, immobile,
            x_ref, half_skin, pi, pj, sx, sy, sz, frame, bounds, reached, p, memory, history, cur, norm, load, load_next,
            owner_end, halo_f, halo_t, scratch, chunk_acc, counts, acc, overlap_limit, impulse):
    """Up to ``nsteps`` velocity-Verlet steps.

    On entry f, t hold the forces of the last evaluation, or (resume=True) the step has
    been drifted and f, t hold only the external forces.  Returns (completed, status).
    With status NEEDS_REBUILD, step ``completed`` has been drifted but not finished:
    rebuild the neighbour list and call again with resume=True, which starts with that
    step's force evaluation.  With an UNSTABLE status (overlap beyond overlap_limit ·
    min(R_i, R_j), or a non-finite force) the state is suspect and the caller restores its
    last good copy.  ``cur`` (1,): the pair memory set of the last evaluation (pair_forces).
    ``reached``: per chunk, the end of the grains the chunks before it read (pair_chunks).

    After the first, each step's force evaluation also ends the step before it
    (pair_forces with ``finish``).  Each step's drift first deforms the box ``frame``
    (_deform), which asks for a rebuild as a grain's moving too far does.
    """
    limit2 = half_skin * half_skin
    if nsteps == 0:
        return 0, OK
    if not resume:
        far = _deform(frame)
        if kick_drift(dt, x, v, w, f, t, f_ext, has_ext, inv_m, inv_i, x_ref, limit2, frame, impulse,
                      counts) > 0 or far or force_rebuild:
            return 0, NEEDS_REBUILD
    pair_forces(x, v, w, radius, immobile, pi, pj, sx, sy, sz, frame, bounds, p, memory, history, cur[0], norm, load,
                load_next, f, t, owner_end, halo_f, halo_t, scratch, chunk_acc, overlap_limit, np.bool_(False), dt,
                f_ext, has_ext, inv_m, inv_i, x_ref, limit2, impulse, reached, counts)
    for s in range(nsteps):
        cur[0] = 1 - cur[0]
        _collect(chunk_acc, acc, dt)
        if acc[ACC.overlap_excess] > 0.0:
            return s, UNSTABLE_OVERLAP
        if s == nsteps - 1:
            if finish_kick(dt, v, w, f, t, inv_m, inv_i, norm, load, load_next, owner_end, halo_f, halo_t,
                           counts) > 0:
                return s, UNSTABLE_NONFINITE
            return nsteps, OK
        far = _deform(frame)
        bad, moved = pair_forces(x, v, w, radius, immobile, pi, pj, sx, sy, sz, frame, bounds, p, memory, history,
                                 cur[0], norm, load, load_next, f, t, owner_end, halo_f, halo_t, scratch, chunk_acc, overlap_limit,
                                 np.bool_(True), dt, f_ext, has_ext, inv_m, inv_i, x_ref, limit2, impulse, reached, counts)
        if bad > 0:
            return s, UNSTABLE_NONFINITE
        if force_rebuild or moved > 0 or far:  # the list may miss a pair: evaluate step s + 1 again after the rebuild
            discard_forces(f, t, f_ext, load_next, halo_f, halo_t)
            return s + 1, NEEDS_REBUILD
    return nsteps, OK


@njit(cache=True)
def close_pairs(x, v, w, radius, pi, pj, sx, sy, sz, frame, p, g, acc, dt):
    """Book the second half of the last dissipated work of every pair of a list about to be
    replaced (at the present positions and half-step velocities), into ``acc``; g
    (memory_rows' set) is the memory of the last evaluation."""
    lx, ly, lz = frame[LENGTHS], frame[LENGTHS + 1], frame[LENGTHS + 2]
    ex, ey, ez = frame[RATES], frame[RATES + 1], frame[RATES + 2]
    for k in range(pi.shape[0]):
        i = pi[k]
        j = pj[k]
        b = k // BLOCK
        o = k % BLOCK
        dx = x[j, 0] + sx[k] * lx - x[i, 0]
        dy = x[j, 1] + sy[k] * ly - x[i, 1]
        dz = x[j, 2] + sz[k] * lz - x[i, 2]
        pw = _closing(dx, dy, dz, radius[i], radius[j], v[i, 0], v[i, 1], v[i, 2],
                      v[j, 0] + ex * dx, v[j, 1] + ey * dy, v[j, 2] + ez * dz,
                      w[i, 0], w[i, 1], w[i, 2], w[j, 0], w[j, 1], w[j, 2], p, _memory_of(g, b, o))
        acc[ACC.dissipated_normal] += pw.normal * dt
        acc[ACC.dissipated_sliding] += pw.sliding * dt
        acc[ACC.dissipated_rolling] += pw.rolling * dt
        acc[ACC.dissipated_twisting] += pw.twisting * dt


KE_BLOCK = 4096  # grains per partial sum of kinetic_energies


@njit(cache=True, parallel=True)
def kinetic_energies(v, w, masses, inertia):
    """(translational, rotational) kinetic energy [J]: partial sums over fixed blocks of
    KE_BLOCK grains, added in block order (a prange reduction's partial sums would
    depend on the thread count)."""
    n = v.shape[0]
    nb = (n + KE_BLOCK - 1) // KE_BLOCK
    part = np.zeros((nb, 2))
    for b in prange(nb):
        et = 0.0
        er = 0.0
        for i in range(b * KE_BLOCK, min(n, (b + 1) * KE_BLOCK)):
            et += 0.5 * masses[i] * (v[i, 0] ** 2 + v[i, 1] ** 2 + v[i, 2] ** 2)
            er += 0.5 * inertia[i] * (w[i, 0] ** 2 + w[i, 1] ** 2 + w[i, 2] ** 2)
        part[b, 0] = et
        part[b, 1] = er
    et = 0.0
    er = 0.0
    for b in range(nb):
        et += part[b, 0]
        er += part[b, 1]
    return et, er


# The work chunks: a power of two (so that 2, 4, 8 … threads share them evenly), at most
# MAX_CHUNKS and at most one per MIN_CHUNK_GRAINS grains, and fewer while their halos
# together would hold more than HALO_SHARE of the grains (a chunk much shorter than a
# layer of the grain order would send most of its forces through its halo).
MIN_CHUNK_GRAINS = 256
MAX_CHUNKS = 64
HALO_SHARE = 0.25


def chunk_count(pair_i: np.ndarray, pair_j: np.ndarray, n_grains: int) -> int:
    """The number of work chunks for a pair list: a function of the list alone, never of
    the thread count, so that the results are the same bits on any number of threads."""
    n = 1
    while 2 * n <= min(MAX_CHUNKS, n_grains // MIN_CHUNK_GRAINS):
        n *= 2
    while n > 1 and n * pair_chunks(pair_i, pair_j, n_grains, n)[2] > HALO_SHARE * n_grains:
        n //= 2
    return n


def pair_chunks(pair_i: np.ndarray, pair_j: np.ndarray, n_grains: int, n_chunks: int):
    """Split a pair list sorted by its first grain into ``n_chunks`` pieces of about equal
    size that start at a new first grain.  Returns (bounds, owner_end, halo length, reached):
    chunk c holds pairs bounds[c]..bounds[c+1], writes grains below owner_end[c] directly
    and the grains owner_end[c] … owner_end[c] + halo − 1 into its halo buffer; the pairs
    of the chunks before c read grains below reached[c] only (0 for c = 0)."""
    n_pairs = len(pair_i)
    bounds = (np.arange(n_chunks + 1, dtype=np.int64) * n_pairs) // n_chunks
    if n_pairs:
        inner = np.minimum(bounds[1:-1], n_pairs - 1)
        bounds[1:-1] = np.where(bounds[1:-1] < n_pairs, np.searchsorted(pair_i, pair_i[inner], side="left"), n_pairs)
    owner_end = np.full(n_chunks, n_grains, dtype=np.int64)
    ends = np.zeros(n_chunks, dtype=np.int64)  # per chunk: its largest j + 1 (0 without pairs)
    for c in range(n_chunks):
        if c < n_chunks - 1 and bounds[c + 1] < n_pairs:
            owner_end[c] = pair_i[bounds[c + 1]]
        if bounds[c + 1] > bounds[c]:
            ends[c] = int(pair_j[bounds[c]:bounds[c + 1]].max()) + 1
    halo = max(0, int((ends - owner_end)[ends > 0].max())) if n_pairs else 0
    reached = np.zeros(n_chunks, dtype=np.int64)
    reached[1:] = np.maximum.accumulate(ends[:-1])
    return bounds, owner_end, halo, reached
