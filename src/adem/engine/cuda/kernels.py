"""CUDA kernels (numba-cuda) of one velocity-Verlet step for many bodies at once.

A full neighbour list: each listed slot of grain i is evaluated from i's side by a thread
of its own (_pair_slot), with the very functions of the contact law compiled as device
functions (adem.model.law.compiled; no second copy of the law: the kernels that call it
are templates compiled once a law, for_law at the end), its
result read by name (adem.model.layout), into the slot's own rows of pair_out (PAIR);
then grain i's thread sums its slots in slot order (_sums) and writes only its own rows,
so the result needs no atomics and is bitwise reproducible on a given GPU.  The
pair's other grain evaluates the same pair from its side; with the separation taken from
the lower index (``_separation``) the two evaluations are exact mirrors (IEEE rounding is
symmetric in sign, and compiling.py turns FMA contraction off; a law with history must
be its own mirror with its ANTISYMMETRIC history rows negated), so Newton's third law
holds bitwise.  Quantities of a pair (energies, dissipated power, the deforming box's
power, contact count) are counted on the side of its lower index.

Arrays are structure-of-arrays packed into few 2-D arrays (few kernel arguments, few base
pointers in registers; the row names below): ``g[row, i]`` every float of grain i (X, V, W,
F, T, F_EXT, X_REF, IMPULSE: 3 rows each; RADIUS … INERTIA: 1), ``ints[row, i]`` its
integers (BODY, IMMOBILE, NCOUNT, ORDER), neighbour tables nbr[slot, i], shifts[k, slot,
i] and memory[m, slot, i].  Grains of all bodies are concatenated, each body's grains in
space order (sorted by cell at every rebuild: ``reorder``; ints[ORDER, i] is grain i's
index in the users' states concatenated); ints[BODY, i] names grain i's body, whose box is
frame[b] and whose law parameters are consts[b, :-1] in the field order of the law's
Params (read as a Params by the law's row reader; its last column LIMIT2: the displacement
limit, integrate).  A law with per-pair history (adem.model.law) keeps it per slot in
history[slot, row, i] (float64, the law's HISTORY rows): each slot's thread reads and
writes its own row in place, and the law reads it through its own history_of and
set_history (block = slot, place = grain).
A body's ``frame`` row is the box frame both backends share (adem.engine.frame):
the periodic lengths L [m] (x, y, z; 0 along an open axis), the strain rates
e = d ln L / dt [1/s], the factors exp(e dt) of one step, the factors S = L / L_build
since the neighbour list was built and the least S before the list may miss a pair.  The
host steps the box (engine.py: L and S times exp(e dt) a step, as the CPU's ``_deform``)
and hands each kernel the frame of its step.  A deforming box maps positions affinely: the
drift is x ← x exp(e dt) + v dt (v the peculiar velocity), and the contact law sees the
relative velocity u_j − u_i + e ⊙ r_ij.  Both sides add that streaming term to the
velocity of the pair's higher index (``_streaming``), so the two evaluations stay exact
mirrors; with e = 0 every factor is 1.0 and nothing is added: the arithmetic is that of a
fixed box.

Grains with inv_m = 0 (immobile) keep their velocity: prescribed motion, a wall at rest or
a piston.  Before each drift such a grain adds its force times dt to its ``impulse``.

Every kernel of a batch of steps is gated: kernel q runs only if no kernel before it
raised a status (flags[FLAG, q'] ≠ 0, q' < q; flags[GATE] carries that on), so the host
can launch many steps and read one small array back at the end (engine.py).  The raising
kernel's own grains all finish it.  ``steps`` runs a whole batch in one launch, the same
phases (_pair_slot, _sums, _integrate) with a grid-wide sync between them instead of the
gates.

Per-grain accumulators ``part``: its first rows are adem.model.layout.ACC's, written by
name (the dissipated energy by channel so far [J], the elastic and adhesive energy [J],
the contact force on the grain if it is a wall grain [N], contacts, the largest overlap [m]
of the last evaluation, the work of the deforming box so far [J]; ACC.overlap_excess is
unused: an overlap beyond the limit raises a flag instead); rows KINETIC, KINETIC + 1 the
kinetic energies of the mobile grains when asked for (reduce).
"""
from __future__ import annotations

import math
import types

from numba import config, cuda

from ...model import contact, law
from ...model.layout import ACC, MEMORY, N_ACC, Memory, slots
from ..base import NEEDS_REBUILD, UNSTABLE_NONFINITE, UNSTABLE_OVERLAP
from ..frame import FACTORS, LENGTHS, RATES, REBUILD_SCALE, SCALES
from ..geometry import DENSE_CELLS_PER_GRAIN, grid_into, nearest_image, wrap_coordinate
from .compiling import KERNEL, STEPS_KERNEL, THREADS, WIDE_STEPS_KERNEL, no_contraction, signature

# Numba's CUDA simulator runs every thread of a block as a Python thread: small blocks there
SIMULATOR = bool(config.ENABLE_CUDASIM)
if not SIMULATOR:
    no_contraction()  # before anything compiles (compiling.py)
_OPTIONS = {} if SIMULATOR else KERNEL        # (the simulator's jit takes none of them)
_STEPS_OPTIONS = {} if SIMULATOR else STEPS_KERNEL
_WIDE_STEPS_OPTIONS = {} if SIMULATOR else WIDE_STEPS_KERNEL
_REDUCE_OPTIONS = {} if SIMULATOR else {"lto": False}
REDUCE_THREADS = 16 if SIMULATOR else 256    # threads per block of reduce (a power of two)
KINETIC = N_ACC         # the rows of ``part`` after layout.ACC's: the kinetic energies (translation, rotation)
N_PART = KINETIC + 2    # rows of ``part``
# rows of g (float64, per grain): vectors (3 rows from there) and scalars; masses and inertia 0
# for the immobile grains (the kinetic energies count the mobile ones), inv_m, inv_i 0 too
X, V, W, F, T, F_EXT, X_REF, IMPULSE = 0, 3, 6, 9, 12, 15, 18, 21
RADIUS, INV_M, INV_I, NORM, LOAD, LOAD_NEW, MASS, INERTIA = 24, 25, 26, 27, 28, 29, 30, 31
G_ROWS = 32
BODY, IMMOBILE, NCOUNT, ORDER = 0, 1, 2, 3  # rows of ints (int32, per grain); ORDER: the user's index
INT_ROWS = 4
LIMIT2 = -1   # the column of consts after the law's parameters: the last
FLAG, GATE = 0, 1                 # rows of flags (int32, per kernel of a batch)

_nearest_image = cuda.jit(device=True)(nearest_image)
_wrap_coordinate = cuda.jit(device=True)(wrap_coordinate)


@cuda.jit(device=True)
def _memory_at(memory, k, i):
    """The memory (layout.Memory) of grain i's pair slot k."""
    return Memory(damping=memory[MEMORY.damping, k, i], sliding_x=memory[MEMORY.sliding_x, k, i],
                  sliding_y=memory[MEMORY.sliding_y, k, i], sliding_z=memory[MEMORY.sliding_z, k, i],
                  rolling_x=memory[MEMORY.rolling_x, k, i], rolling_y=memory[MEMORY.rolling_y, k, i],
                  rolling_z=memory[MEMORY.rolling_z, k, i], twisting=memory[MEMORY.twisting, k, i],
                  in_contact=memory[MEMORY.in_contact, k, i])


@cuda.jit(device=True)
def _store_memory(memory, k, i, mem):
    """Write the memory of grain i's pair slot k (the MEMORY fields of ``mem``, a layout.Result)."""
    memory[MEMORY.damping, k, i] = mem.damping
    memory[MEMORY.sliding_x, k, i] = mem.sliding_x
    memory[MEMORY.sliding_y, k, i] = mem.sliding_y
    memory[MEMORY.sliding_z, k, i] = mem.sliding_z
    memory[MEMORY.rolling_x, k, i] = mem.rolling_x
    memory[MEMORY.rolling_y, k, i] = mem.rolling_y
    memory[MEMORY.rolling_z, k, i] = mem.rolling_z
    memory[MEMORY.twisting, k, i] = mem.twisting
    memory[MEMORY.in_contact, k, i] = mem.in_contact


def launch_shape(n: int) -> tuple[int, int]:
    """(blocks, threads per block) of a kernel with one thread per item of n."""
    threads = max(1, min(THREADS, n)) if SIMULATOR else THREADS
    return max(1, (n + threads - 1) // threads), threads


@cuda.jit(device=True)
def _gate(q, flags, i, n):
    """Whether kernel q of a batch may run for grain i (< n): no earlier kernel raised."""
    g = flags[GATE, q - 1] | flags[FLAG, q - 1]
    if i == 0:
        flags[GATE, q] = g
    return g == 0 and i < n


@cuda.jit(device=True)
def _separation(g, i, j, k, shifts, frame, b):
    """x_j − x_i of slot k of grain i with j's periodic shifts [box lengths], computed from
    the lower index as the CPU engine does ((x_j + s L) − x_i), negated for the higher one."""
    sx = shifts[0, k, i] * frame[b, LENGTHS]
    sy = shifts[1, k, i] * frame[b, LENGTHS + 1]
    sz = shifts[2, k, i] * frame[b, LENGTHS + 2]
    if i < j:
        return (g[X, j] + sx - g[X, i], g[X + 1, j] + sy - g[X + 1, i], g[X + 2, j] + sz - g[X + 2, i])
    return (-(g[X, i] - sx - g[X, j]), -(g[X + 1, i] - sy - g[X + 1, j]), -(g[X + 2, i] - sz - g[X + 2, j]))


@cuda.jit(device=True)
def _deforming(frame, b):
    """Whether body b's box deforms (a strain rate ≠ 0)."""
    return frame[b, RATES] != 0.0 or frame[b, RATES + 1] != 0.0 or frame[b, RATES + 2] != 0.0


@cuda.jit(device=True)
def _streaming(g, i, j, d, frame, b):
    """The velocities (u_i, u_j) [m/s] (3 each) that grain i's side hands the contact law for
    the pair with j at x_j − x_i = d: with the box deforming, the streaming velocity e ⊙ r
    (r from the lower index to the higher) added to the higher index's, so that
    u_j − u_i = v_j − v_i + e ⊙ d bitwise mirrored between the two sides."""
    ui = (g[V, i], g[V + 1, i], g[V + 2, i])
    uj = (g[V, j], g[V + 1, j], g[V + 2, j])
    if not _deforming(frame, b):
        return ui, uj
    ex = frame[b, RATES]
    ey = frame[b, RATES + 1]
    ez = frame[b, RATES + 2]
    if i < j:
        return ui, (uj[0] + ex * d[0], uj[1] + ey * d[1], uj[2] + ez * d[2])
    return (ui[0] - ex * d[0], ui[1] - ey * d[1], ui[2] - ez * d[2]), uj


# the rows of ``pair_out`` (float64, [row, slot, grain]): what pairs hands forces per slot,
# read by name (the force and torque on the slot's grain, the law's energies, powers and
# overlap: layout.OUT; power_box: the deforming box's power)
PAIR = slots("Pair", ("force_x", "force_y", "force_z", "torque_x", "torque_y", "torque_z", "elastic", "adhesive",
                      "power_normal", "power_sliding", "power_rolling", "power_twisting", "power_box", "overlap"))
PAIR_ROWS = len(PAIR)


def _pair_slot(t, n, dt, g, ints, frame, consts, nbr, shifts, memory, history, pair_out):
    """The contact law of listed slot t (slot t // n of grain t % n; nothing if the grain
    fills fewer slots), from its grain's side, dt [s] after the last evaluation (0: not a
    step): the pair's memory and history updated in place (each slot is its grain's own)
    and into pair_out[:, slot, grain] (rows PAIR) the force and
    torque on the grain, elastic and adhesive energy, the dissipated powers of the four
    channels, the deforming box's power −F_j · (e ⊙ r_ij) and the overlap.  Kept apart from
    the sums (forces) so that the law's registers are not added to those of the sums (at
    most 128 a thread, compiling.py).  A template: for_law compiles it per law."""
    k = t // n
    i = t - k * n
    if k >= ints[NCOUNT, i]:
        return
    b = ints[BODY, i]
    j = nbr[k, i]
    d = _separation(g, i, j, k, shifts, frame, b)
    ui, uj = _streaming(g, i, j, d, frame, b)
    p = _params(consts[b])
    r = _pair(d[0], d[1], d[2], g[RADIUS, i], g[RADIUS, j], ui[0], ui[1], ui[2], uj[0], uj[1], uj[2],
              g[W, i], g[W + 1, i], g[W + 2, i], g[W, j], g[W + 1, j], g[W + 2, j], p,
              _memory_at(memory, k, i), _history_of(p, history, k, i), g[LOAD, i], g[LOAD, j], dt)
    _store_memory(memory, k, i, r)
    _set_history(p, history, k, i, r)
    pair_out[PAIR.force_x, k, i] = r.force_x
    pair_out[PAIR.force_y, k, i] = r.force_y
    pair_out[PAIR.force_z, k, i] = r.force_z
    pair_out[PAIR.torque_x, k, i] = r.torque_i_x
    pair_out[PAIR.torque_y, k, i] = r.torque_i_y
    pair_out[PAIR.torque_z, k, i] = r.torque_i_z
    pair_out[PAIR.elastic, k, i] = r.elastic
    pair_out[PAIR.adhesive, k, i] = r.adhesive
    pair_out[PAIR.power_normal, k, i] = r.power_normal
    pair_out[PAIR.power_sliding, k, i] = r.power_sliding
    pair_out[PAIR.power_rolling, k, i] = r.power_rolling
    pair_out[PAIR.power_twisting, k, i] = r.power_twisting
    p_box = 0.0
    if _deforming(frame, b):  # the force on i: −F_j
        p_box = (r.force_x * frame[b, RATES] * d[0] + r.force_y * frame[b, RATES + 1] * d[1]
                 + r.force_z * frame[b, RATES + 2] * d[2])
    pair_out[PAIR.power_box, k, i] = p_box
    pair_out[PAIR.overlap, k, i] = r.overlap


@cuda.jit(device=True)
def _sums(q, flags, i, dt_diss, g, ints, nbr, pair_out, part, overlap_limit):
    """The sums over grain i's slots (in slot order) of what _pair_slot left in pair_out:
    forces and torques into rows F, T (from F_EXT), the next stability loads into LOAD_NEW,
    the per-grain accumulators (part rows named by layout.ACC: the pairs' energies,
    dissipation, the box's work and the contacts on the lower index's side);
    UNSTABLE_OVERLAP raised (flags[FLAG, q]) if an overlap exceeds overlap_limit ·
    min(R_i, R_j).  dt_diss = 0: nothing dissipated (not a step)."""
    ri = g[RADIUS, i]
    fx = 0.0
    fy = 0.0
    fz = 0.0
    tx = 0.0
    ty = 0.0
    tz = 0.0
    e_el = 0.0
    e_ad = 0.0
    p_n = 0.0
    p_s = 0.0
    p_r = 0.0
    p_w = 0.0
    contacts = 0.0
    ov_max = 0.0
    p_box = 0.0
    weights = 0.0
    excess = False
    for k in range(ints[NCOUNT, i]):
        j = nbr[k, i]
        lower = i < j
        if lower:
            p_n += pair_out[PAIR.power_normal, k, i]
            p_s += pair_out[PAIR.power_sliding, k, i]
            p_r += pair_out[PAIR.power_rolling, k, i]
            p_w += pair_out[PAIR.power_twisting, k, i]
        delta = pair_out[PAIR.overlap, k, i]
        if delta != 0.0:
            fx += pair_out[PAIR.force_x, k, i]
            fy += pair_out[PAIR.force_y, k, i]
            fz += pair_out[PAIR.force_z, k, i]
            tx += pair_out[PAIR.torque_x, k, i]
            ty += pair_out[PAIR.torque_y, k, i]
            tz += pair_out[PAIR.torque_z, k, i]
            weights += g[NORM, i] + g[NORM, j]
            if lower:
                e_el += pair_out[PAIR.elastic, k, i]
                e_ad += pair_out[PAIR.adhesive, k, i]
                contacts += 1.0
                p_box += pair_out[PAIR.power_box, k, i]
            ov_max = max(ov_max, delta)
            if delta - overlap_limit * min(ri, g[RADIUS, j]) > 0.0:
                excess = True
    g[F, i] = g[F_EXT, i] + fx
    g[F + 1, i] = g[F_EXT + 1, i] + fy
    g[F + 2, i] = g[F_EXT + 2, i] + fz
    g[T, i] = tx
    g[T + 1, i] = ty
    g[T + 2, i] = tz
    g[LOAD_NEW, i] = g[NORM, i] * weights
    part[ACC.dissipated_normal, i] += p_n * dt_diss
    part[ACC.dissipated_sliding, i] += p_s * dt_diss
    part[ACC.dissipated_rolling, i] += p_r * dt_diss
    part[ACC.dissipated_twisting, i] += p_w * dt_diss
    part[ACC.work_box, i] += p_box * dt_diss
    part[ACC.elastic, i] = e_el
    part[ACC.adhesive, i] = e_ad
    wall = ints[IMMOBILE, i] != 0
    part[ACC.wall_force_x, i] = fx if wall else 0.0
    part[ACC.wall_force_y, i] = fy if wall else 0.0
    part[ACC.wall_force_z, i] = fz if wall else 0.0
    part[ACC.contacts, i] = contacts
    part[ACC.max_overlap, i] = ov_max
    if excess:
        cuda.atomic.max(flags, (FLAG, q), UNSTABLE_OVERLAP)


@cuda.jit(device=True)
def _integrate(q, flags, i, dt, halves, g, ints, frame, consts):
    """The end of a step and the start of the next, for grain i: the loads of the last
    evaluation taken over, its force checked (UNSTABLE_NONFINITE), with ``halves`` & 1 the
    second half kick, with ``halves`` & 2 the next first half kick (an immobile grain adds
    f dt to its IMPULSE [N s] instead) and the drift in the box ``frame`` of the new step
    (NEEDS_REBUILD raised if the grain is now more than √consts[body, LIMIT2] [m] from its
    place X_REF · S at the list's build, a limit2 < 0 raises it always, or if its body's
    box has shrunk to S below the frame's rebuild scale; UNSTABLE_NONFINITE instead if the
    drift left a non-finite coordinate; flags[FLAG, q])."""
    g[LOAD, i] = g[LOAD_NEW, i]
    zero = 0.0  # x − x is 0 exactly for finite x, NaN for ±inf and NaN
    for k in range(3):
        zero += (g[F + k, i] - g[F + k, i]) + (g[T + k, i] - g[T + k, i])
    if zero != 0.0:
        cuda.atomic.max(flags, (FLAG, q), UNSTABLE_NONFINITE)
    hdt = 0.5 * dt
    im = g[INV_M, i] * hdt
    ii = g[INV_I, i] * hdt
    if halves & 1:
        for k in range(3):
            g[V + k, i] += g[F + k, i] * im
            g[W + k, i] += g[T + k, i] * ii
    if halves & 2:
        b = ints[BODY, i]
        fixed = g[INV_M, i] == 0.0
        d2 = 0.0
        low = frame[b, SCALES]
        for k in range(3):
            if fixed:
                g[IMPULSE + k, i] += g[F + k, i] * dt
            g[V + k, i] += g[F + k, i] * im
            g[W + k, i] += g[T + k, i] * ii
            x = g[X + k, i] * frame[b, FACTORS + k] + g[V + k, i] * dt
            g[X + k, i] = x
            zero += x - x
            d = x - g[X_REF + k, i] * frame[b, SCALES + k]
            d2 += d * d
            low = min(low, frame[b, SCALES + k])
        if zero != 0.0:  # a non-finite position (before a rebuild could bin it)
            cuda.atomic.max(flags, (FLAG, q), UNSTABLE_NONFINITE)
        elif d2 > consts[b, consts.shape[1] - 1] or low < frame[b, REBUILD_SCALE]:
            cuda.atomic.max(flags, (FLAG, q), NEEDS_REBUILD)


# ---------------------------------------------------------------------- a step's kernels
def pairs(q, flags, n, dt, g, ints, frame, consts, nbr, shifts, memory, history, pair_out):
    """_pair_slot, one thread a slot (launched for the slots below the most any grain
    fills; dt: the step, 0 for an evaluation that is not one).  Apart from the sums
    (forces) so that the law's registers are not added to those of the sums (at most 128
    a thread, compiling.py).  A template: for_law compiles it per law."""
    t = cuda.grid(1)
    if _gate(q, flags, t, n * nbr.shape[0]):
        _pair_slot(t, n, dt, g, ints, frame, consts, nbr, shifts, memory, history, pair_out)


@cuda.jit(**_OPTIONS)
def forces(q, flags, n, dt_diss, g, ints, nbr, pair_out, part, overlap_limit):
    """_sums, one thread a grain."""
    i = cuda.grid(1)
    if _gate(q, flags, i, n):
        _sums(q, flags, i, dt_diss, g, ints, nbr, pair_out, part, overlap_limit)


@cuda.jit(**_OPTIONS)
def integrate(q, flags, n, dt, halves, g, ints, frame, consts):
    """_integrate, one thread a grain."""
    i = cuda.grid(1)
    if _gate(q, flags, i, n):
        _integrate(q, flags, i, dt, halves, g, ints, frame, consts)


# the phases of a plan (steps): plan[q - 1] = (phase, the step of its box frame); an
# integrate phase is PLAN_INTEGRATE + its halves; PLAN_EVALUATE_PAIRS: pairs with dt = 0
PLAN_PAIRS, PLAN_FORCES, PLAN_EVALUATE_FORCES, PLAN_EVALUATE_PAIRS, PLAN_INTEGRATE = 0, 1, 2, 3, 4


def steps(plan, flags, n, filled, dt, overlap_limit, g, ints, frames, consts, nbr, shifts, memory, history, pair_out,
          part):
    """A whole batch in one launch: the phases of ``plan`` one after another (each as the
    kernels pairs, forces and integrate do it, over all slots or grains in grid-stride
    loops), a grid-wide sync between two, stopping after the first phase q that raised a
    status (flags[FLAG, q]).  A cooperative launch: the grid at most as large as the device
    holds at once (one block on the simulator).  frames[s]: the box frames of step s;
    filled: the most slots a grain fills.  A template: for_law compiles it per law."""
    grid = cuda.cg.this_grid()
    first = cuda.grid(1)
    stride = cuda.gridsize(1)
    for q in range(1, plan.shape[0] + 1):
        phase = plan[q - 1, 0]
        frame = frames[plan[q - 1, 1]]
        if phase == PLAN_PAIRS or phase == PLAN_EVALUATE_PAIRS:
            dt_pair = dt if phase == PLAN_PAIRS else 0.0
            for t in range(first, n * filled, stride):
                _pair_slot(t, n, dt_pair, g, ints, frame, consts, nbr, shifts, memory, history, pair_out)
        elif phase == PLAN_FORCES or phase == PLAN_EVALUATE_FORCES:
            dt_diss = dt if phase == PLAN_FORCES else 0.0
            for i in range(first, n, stride):
                _sums(q, flags, i, dt_diss, g, ints, nbr, pair_out, part, overlap_limit)
        else:
            for i in range(first, n, stride):
                _integrate(q, flags, i, dt, phase - PLAN_INTEGRATE, g, ints, frame, consts)
        grid.sync()
        if flags[FLAG, q] != 0:
            return


def close_pairs(n, dt, g, ints, frame, consts, nbr, shifts, memory, part):
    """Book the second half of the last dissipated work of every listed pair (on its lower
    index's side) before the list is replaced (the law's closing_power), with the
    relative velocity of the deforming box as the forces see it.  A template: for_law
    compiles it per law."""
    i = cuda.grid(1)
    if i >= n:
        return
    b = ints[BODY, i]
    p = _params(consts[b])
    for k in range(ints[NCOUNT, i]):
        j = nbr[k, i]
        if i < j:
            d = _separation(g, i, j, k, shifts, frame, b)
            ui, uj = _streaming(g, i, j, d, frame, b)
            pw = _closing(d[0], d[1], d[2], g[RADIUS, i], g[RADIUS, j], ui[0], ui[1], ui[2], uj[0], uj[1], uj[2],
                          g[W, i], g[W + 1, i], g[W + 2, i], g[W, j], g[W + 1, j], g[W + 2, j], p,
                          _memory_at(memory, k, i))
            part[ACC.dissipated_normal, i] += pw.normal * dt
            part[ACC.dissipated_sliding, i] += pw.sliding * dt
            part[ACC.dissipated_rolling, i] += pw.rolling * dt
            part[ACC.dissipated_twisting, i] += pw.twisting * dt


@cuda.jit(**_OPTIONS)
def kinetic(n, g, part):
    """½ m v² and ½ I ω² of every grain into part rows KINETIC, KINETIC + 1 (MASS and
    INERTIA are 0 for the immobile grains: their motion is given, not the body's)."""
    i = cuda.grid(1)
    if i < n:
        part[KINETIC, i] = 0.5 * g[MASS, i] * (g[V, i] ** 2 + g[V + 1, i] ** 2 + g[V + 2, i] ** 2)
        part[KINETIC + 1, i] = 0.5 * g[INERTIA, i] * (g[W, i] ** 2 + g[W + 1, i] ** 2 + g[W + 2, i] ** 2)


@cuda.jit(**_REDUCE_OPTIONS)
def reduce(offsets, values, out):
    """out[b, r] = the sum over body b's grains of values[r] (row ACC.max_overlap, the largest
    overlap: the maximum), one block per body, in a fixed tree order: the same bits at every
    call."""
    b = cuda.blockIdx.x
    tid = cuda.threadIdx.x
    shared = cuda.shared.array(REDUCE_THREADS, dtype="float64")
    for r in range(values.shape[0]):
        is_max = r == ACC.max_overlap
        s = 0.0
        for i in range(offsets[b] + tid, offsets[b + 1], REDUCE_THREADS):
            s = max(s, values[r, i]) if is_max else s + values[r, i]
        shared[tid] = s
        cuda.syncthreads()
        half = REDUCE_THREADS // 2
        while half > 0:
            if tid < half:
                shared[tid] = max(shared[tid], shared[tid + half]) if is_max else shared[tid] + shared[tid + half]
            cuda.syncthreads()
            half //= 2
        if tid == 0:
            out[b, r] = shared[0]
        cuda.syncthreads()


# ---------------------------------------------------------------------- neighbour list
@cuda.jit(**_OPTIONS)
def user_places(n, ints, place):
    """place[u] = the device index of the grain of user index u (ints[ORDER]'s inverse)."""
    i = cuda.grid(1)
    if i < n:
        place[ints[ORDER, i]] = i


@cuda.jit(**_OPTIONS)
def carry_history(n, old_place, old_nbr, old_count, old_history, nbr, ints, history):
    """Per-pair history across a rebuild: each slot k of grain i (< n) of the new list takes
    the history of the slot of the same partner among its grain's slots in the old list
    (old_nbr, old_count, old_history in the old device order; old_place[u]: the old index
    of the grain of user index u, user_places), zeros for a pair new to the list.  Each
    side keeps its own row (seen from its grain), so nothing changes sign."""
    i = cuda.grid(1)
    if i >= n:
        return
    oi = old_place[ints[ORDER, i]]
    for k in range(ints[NCOUNT, i]):
        oj = old_place[ints[ORDER, nbr[k, i]]]
        found = -1
        for m in range(old_count[oi]):
            if old_nbr[m, oi] == oj:
                found = m
                break
        for h in range(history.shape[1]):
            history[k, h, i] = old_history[found, h, oi] if found >= 0 else 0.0


@cuda.jit(**_OPTIONS)
def zero_memory(n, memory):
    """memory[:, :, i] = 0 for every grain i < n (a new list's pairs have no history)."""
    i = cuda.grid(1)
    if i < n:
        for m in range(memory.shape[0]):
            for k in range(memory.shape[1]):
                memory[m, k, i] = 0.0


@cuda.jit(**_OPTIONS)
def zero_counts(n, a):
    """a[c] = 0 for c < n."""
    c = cuda.grid(1)
    if c < n:
        a[c] = 0


@cuda.jit(**_OPTIONS)
def wrap(n, g, images, ints, frame, periodic):
    """Fold the periodic coordinates into [0, L) of the grain's body and count the
    crossings in images."""
    i = cuda.grid(1)
    if i >= n:
        return
    b = ints[BODY, i]
    for k in range(3):
        if periodic[b, k] == 0:
            continue
        g[X + k, i], c = _wrap_coordinate(g[X + k, i], frame[b, LENGTHS + k])
        images[k, i] += c


# the columns of ``grid`` (int64, per body; kernels.grid writes them): the cells along x,
# y, z, the body's first bucket, its number of buckets and the multipliers of a cell's y
# and z index in its bucket (_bucket); ``fgrid`` (float64): the cells' origin (3) and size (3) [m]
GRID_NX, GRID_FIRST, GRID_BUCKETS, GRID_MULT_Y, GRID_MULT_Z = 0, 3, 4, 5, 6
GRID_COLUMNS = 7
# a hashed body's bucket multipliers over its bucket count: the R2 sequence's (a rank-1
# lattice that spreads neighbouring rows of cells over the table)
_R2_Y, _R2_Z = 0.7548776662466927, 0.5698402909980532
_grid_into = cuda.jit(device=True)(grid_into)
_MOST_CELLS = 2 ** 62          # cells a grain at most (as the CPU engine's neighbors._grid)
_MOST_BUCKETS = 2 ** 31 - 1    # buckets a body at most (_bucket's products then fit in int64)


@cuda.jit(**_REDUCE_OPTIONS)
def grid(offsets, g, frame, periodic, cell, counts, fgrid):
    """Each body's cell grid, one block a body: the lowest and highest coordinate of its
    grains (a tree reduction, the same at every call), then (thread 0) its cells of at least
    cell[b] [m] (geometry.grid_into, at full resolution along open axes as the CPU engine's
    neighbors._grid) and its bucket table (columns GRID_*): every cell its own bucket, in
    z-major order, if the grid has at most DENSE_CELLS_PER_GRAIN cells a grain, else that
    many buckets a grain, which the cells share by _bucket (spatial hashing: the table, and
    so the memory, bounded by the grains, not the box).  Body b's buckets start at
    DENSE_CELLS_PER_GRAIN · offsets[b].  The scale factors of the box since the list's
    build (frame's SCALES) are set to 1."""
    b = cuda.blockIdx.x
    tid = cuda.threadIdx.x
    lo_s = cuda.shared.array((3, REDUCE_THREADS), dtype="float64")
    hi_s = cuda.shared.array((3, REDUCE_THREADS), dtype="float64")
    for a in range(3):
        lo = math.inf
        hi = -math.inf
        for i in range(offsets[b] + tid, offsets[b + 1], REDUCE_THREADS):
            lo = min(lo, g[X + a, i])
            hi = max(hi, g[X + a, i])
        lo_s[a, tid] = lo
        hi_s[a, tid] = hi
    cuda.syncthreads()
    half = REDUCE_THREADS // 2
    while half > 0:
        if tid < half:
            for a in range(3):
                lo_s[a, tid] = min(lo_s[a, tid], lo_s[a, tid + half])
                hi_s[a, tid] = max(hi_s[a, tid], hi_s[a, tid + half])
        cuda.syncthreads()
        half //= 2
    if tid != 0:
        return
    n = offsets[b + 1] - offsets[b]
    lo = cuda.local.array(3, dtype="float64")
    hi = cuda.local.array(3, dtype="float64")
    for a in range(3):
        lo[a] = lo_s[a, 0]
        hi[a] = hi_s[a, 0]
        frame[b, SCALES + a] = 1.0
    nn = max(1, n)
    _grid_into(frame[b, LENGTHS:LENGTHS + 3], periodic[b], lo, hi, nn, cell[b], max(2, _MOST_CELLS // nn),
               counts[b, GRID_NX:GRID_NX + 3], fgrid[b, 0:3], fgrid[b, 3:6])
    nx = counts[b, GRID_NX]
    ny = counts[b, GRID_NX + 1]
    buckets = DENSE_CELLS_PER_GRAIN * nn
    counts[b, GRID_FIRST] = DENSE_CELLS_PER_GRAIN * offsets[b]
    if float(nx) * float(ny) * float(counts[b, GRID_NX + 2]) <= buckets:  # dense: bucket = cell
        counts[b, GRID_BUCKETS] = nx * ny * counts[b, GRID_NX + 2]
        counts[b, GRID_MULT_Y] = nx
        counts[b, GRID_MULT_Z] = nx * ny
    else:
        buckets = min(buckets, _MOST_BUCKETS)
        counts[b, GRID_BUCKETS] = buckets
        counts[b, GRID_MULT_Y] = int(_R2_Y * buckets)
        counts[b, GRID_MULT_Z] = int(_R2_Z * buckets)


@cuda.jit(device=True)
def _cell_of(c, k, b, frame, periodic, counts, fgrid):
    """The cell along axis k of coordinate c in body b's grid (counts, fgrid: kernels.grid's)."""
    if periodic[b, k] != 0:
        return max(0, min(int(c / frame[b, LENGTHS + k] * counts[b, GRID_NX + k]), counts[b, GRID_NX + k] - 1))
    return max(0, min(int((c - fgrid[b, k]) / fgrid[b, 3 + k]), counts[b, GRID_NX + k] - 1))


@cuda.jit(device=True)
def _cell(g, i, b, frame, periodic, counts, fgrid):
    return (_cell_of(g[X, i], 0, b, frame, periodic, counts, fgrid),
            _cell_of(g[X + 1, i], 1, b, frame, periodic, counts, fgrid),
            _cell_of(g[X + 2, i], 2, b, frame, periodic, counts, fgrid))


@cuda.jit(device=True)
def _key(ix, iy, iz, b, counts):
    """Cell (ix, iy, iz)'s z-major index in body b's grid (< 2^62: grid_into's bound)."""
    return (iz * counts[b, GRID_NX + 1] + iy) * counts[b, GRID_NX] + ix


@cuda.jit(device=True)
def _bucket(ix, iy, iz, b, counts):
    """Cell (ix, iy, iz)'s bucket: the body's first + (ix + m_y iy + m_z iz) mod its
    buckets (in a dense grid the cell's z-major index itself); exact in int64, the
    buckets being fewer than 2^31."""
    m = counts[b, GRID_BUCKETS]
    h = (ix % m + (counts[b, GRID_MULT_Y] * (iy % m)) % m + (counts[b, GRID_MULT_Z] * (iz % m)) % m) % m
    return counts[b, GRID_FIRST] + h


@cuda.jit(**_OPTIONS)
def bin_count(n, g, ints, frame, periodic, counts, fgrid, cell, key, per_cell):
    """Each grain's bucket (cell) and cell index (key), and the number of grains per bucket."""
    i = cuda.grid(1)
    if i >= n:
        return
    b = ints[BODY, i]
    ix, iy, iz = _cell(g, i, b, frame, periodic, counts, fgrid)
    c = _bucket(ix, iy, iz, b, counts)
    cell[i] = c
    key[i] = _key(ix, iy, iz, b, counts)
    cuda.atomic.add(per_cell, c, 1)


@cuda.jit(**_OPTIONS)
def reorder(n, items, g, g_to, ints, ints_to, images, images_to, part, part_to):
    """The grains in the order of ``items`` (grain items[p] becomes grain p: sorted by
    cell) from g, ints, images and part into their ``_to`` twins; items then the identity."""
    p = cuda.grid(1)
    if p >= n:
        return
    i = items[p]
    for r in range(g.shape[0]):
        g_to[r, p] = g[r, i]
    for r in range(ints.shape[0]):
        ints_to[r, p] = ints[r, i]
    for r in range(3):
        images_to[r, p] = images[r, i]
    for r in range(part.shape[0]):
        part_to[r, p] = part[r, i]
    items[p] = p


@cuda.jit(**_OPTIONS)
def scan_tiles(m, counts, start, totals):
    """Inclusive prefix sums of counts within tiles of one block each: start[c + 1] the
    sum of counts over c's tile up to c, totals[tile] the tile's sum, start[0] = 0
    (add_offsets then adds the earlier tiles' sums: _device_scan in engine.py)."""
    tile = cuda.shared.array(THREADS, dtype="int64")
    tid = cuda.threadIdx.x
    c = cuda.blockIdx.x * cuda.blockDim.x + tid
    tile[tid] = counts[c] if c < m else 0
    cuda.syncthreads()
    step = 1
    while step < cuda.blockDim.x:
        v = tile[tid - step] if tid >= step else 0
        cuda.syncthreads()
        tile[tid] += v
        cuda.syncthreads()
        step *= 2
    if c < m:
        start[c + 1] = tile[tid]
    if tid == cuda.blockDim.x - 1:
        totals[cuda.blockIdx.x] = tile[tid]
    if c == 0:
        start[0] = 0


@cuda.jit(**_OPTIONS)
def add_offsets(m, tile, start, offsets):
    """start[c + 1] += offsets[c // tile] (the sum of the tiles before c's) for c < m."""
    c = cuda.grid(1)
    if c < m:
        start[c + 1] += offsets[c // tile]


@cuda.jit(**_OPTIONS)
def bin_fill(n, cell, key, start, fill, items, keys):
    """Grains into their buckets' slots (in any order; bin_sort orders each bucket), with
    their cells' indices into ``keys`` alongside."""
    i = cuda.grid(1)
    if i < n:
        c = cell[i]
        a = start[c] + cuda.atomic.add(fill, c, 1)
        items[a] = i
        keys[a] = key[i]


@cuda.jit(**_OPTIONS)
def bin_sort(n_cells, start, items, keys):
    """Each bucket's grains in ascending index (insertion sort: buckets hold a few grains),
    keys alongside, so that the neighbour list does not depend on the order of bin_fill's
    atomics."""
    c = cuda.grid(1)
    if c >= n_cells:
        return
    for a in range(start[c] + 1, start[c + 1]):
        item = items[a]
        cell_key = keys[a]
        k = a - 1
        while k >= start[c] and items[k] > item:
            items[k + 1] = items[k]
            keys[k + 1] = keys[k]
            k -= 1
        items[k + 1] = item
        keys[k + 1] = cell_key


@cuda.jit(device=True)
def _offsets(n, periodic):
    """The first and last neighbour-cell offset along an axis of n cells (each cell once
    along a periodic axis; −1 … 1 along an open one, bounds checked by the caller)."""
    if n >= 3 or not periodic:
        return -1, 1
    return 0, (1 if n == 2 else 0)


@cuda.jit(device=True)
def _neighbour_cell(i, o, n, periodic):
    j = i + o
    if periodic:
        return j % n
    return j if 0 <= j < n else -1


@cuda.jit(**_OPTIONS)
def neighbours(n, g, ints, frame, periodic, counts, fgrid, start, items, keys, skin, nbr, shifts, most):
    """Every grain's partners within R_i + R_j + skin (both grains immobile: left out), in
    the CPU engine's cell order (z, x, y offsets) and ascending index within a cell (the
    grains of a neighbour cell's bucket whose ``keys`` is that cell's), with j's periodic
    shifts in box lengths; most[0] raised to the most partners a grain has (more than the
    slots: the list is incomplete, the host grows the slots and calls again)."""
    i = cuda.grid(1)
    if i >= n:
        return
    b = ints[BODY, i]
    nx = counts[b, GRID_NX]
    ny = counts[b, GRID_NX + 1]
    nz = counts[b, GRID_NX + 2]
    px = periodic[b, 0] != 0
    py = periodic[b, 1] != 0
    pz = periodic[b, 2] != 0
    ix, iy, iz = _cell(g, i, b, frame, periodic, counts, fgrid)
    ox0, ox1 = _offsets(nx, px)
    oy0, oy1 = _offsets(ny, py)
    oz0, oz1 = _offsets(nz, pz)
    slots = nbr.shape[0]
    fixed = ints[IMMOBILE, i] != 0
    count = 0
    for oz in range(oz0, oz1 + 1):
        jz = _neighbour_cell(iz, oz, nz, pz)
        if jz < 0:
            continue
        for ox in range(ox0, ox1 + 1):
            jx = _neighbour_cell(ix, ox, nx, px)
            if jx < 0:
                continue
            for oy in range(oy0, oy1 + 1):
                jy = _neighbour_cell(iy, oy, ny, py)
                if jy < 0:
                    continue
                cc = _bucket(jx, jy, jz, b, counts)
                wanted = _key(jx, jy, jz, b, counts)
                for a in range(start[cc], start[cc + 1]):
                    j = items[a]
                    if keys[a] != wanted or j == i or (fixed and ints[IMMOBILE, j] != 0):
                        continue
                    dx = g[X, j] - g[X, i]
                    dy = g[X + 1, j] - g[X + 1, i]
                    ddz = g[X + 2, j] - g[X + 2, i]
                    sx = 0
                    sy = 0
                    sz = 0
                    if px:
                        sx, dx = _nearest_image(dx, frame[b, LENGTHS + 0])
                    if py:
                        sy, dy = _nearest_image(dy, frame[b, LENGTHS + 1])
                    if pz:
                        sz, ddz = _nearest_image(ddz, frame[b, LENGTHS + 2])
                    cut = g[RADIUS, i] + g[RADIUS, j] + skin
                    if dx * dx + dy * dy + ddz * ddz < cut * cut:
                        if count < slots:
                            nbr[count, i] = j
                            shifts[0, count, i] = sx
                            shifts[1, count, i] = sy
                            shifts[2, count, i] = sz
                        count += 1
    ints[NCOUNT, i] = min(count, slots)
    cuda.atomic.max(most, 0, count)


# ---------------------------------------------------------------------- argument types
# Every kernel's arguments as the engine launches them (compiling.signature): what
# benchmarks/cuda_compile.py compiles without a GPU; tests/test_cuda_compile.py checks that
# the engine's launches match them.
SIGNATURES = {
    "steps": signature("i4[,] i4[,] i8 i8 f8 f8 f8[,] i4[,] f8[,,] f8[,] i4[,] i1[,,] f4[,,] f8[,,] f8[,,] f8[,]"),
    "pairs": signature("i8 i4[,] i8 f8 f8[,] i4[,] f8[,] f8[,] i4[,] i1[,,] f4[,,] f8[,,] f8[,,]"),
    "forces": signature("i8 i4[,] i8 f8 f8[,] i4[,] i4[,] f8[,,] f8[,] f8"),
    "integrate": signature("i8 i4[,] i8 f8 i8 f8[,] i4[,] f8[,] f8[,]"),
    "close_pairs": signature("i8 f8 f8[,] i4[,] f8[,] f8[,] i4[,] i1[,,] f4[,,] f8[,]"),
    "kinetic": signature("i8 f8[,] f8[,]"),
    "reduce": signature("i8[] f8[,] f8[,]"),
    "wrap": signature("i8 f8[,] i8[,] i4[,] f8[,] u1[,]"),
    "grid": signature("i8[] f8[,] f8[,] u1[,] f8[] i8[,] f8[,]"),
    "bin_count": signature("i8 f8[,] i4[,] f8[,] u1[,] i8[,] f8[,] i8[] i8[] i8[]"),
    "zero_memory": signature("i8 f4[,,]"),
    "user_places": signature("i8 i4[,] i4[]"),
    "carry_history": signature("i8 i4[] i4[,] i4[] f8[,,] i4[,] i4[,] f8[,,]"),
    "zero_counts": signature("i8 i8[]"),
    "reorder": signature("i8 i8[] f8[,] f8[,] i4[,] i4[,] i8[,] i8[,] f8[,] f8[,]"),
    "scan_tiles": signature("i8 i8[] i8[] i8[]"),
    "add_offsets": signature("i8 i8 i8[] i8[]"),
    "bin_fill": signature("i8 i8[] i8[] i8[] i8[] i8[] i8[]"),
    "bin_sort": signature("i8 i8[] i8[] i8[]"),
    "neighbours": signature("i8 f8[,] i4[,] f8[,] u1[,] i8[,] f8[,] i8[] i8[] i8[] f8 i4[,] i1[,,] i8[]"),
}


# ---------------------------------------------------------------------- the kernels of a law
LAW_KERNELS = {"pairs": _OPTIONS, "steps": _STEPS_OPTIONS, "close_pairs": _OPTIONS}  # the templates above
# the laws whose pair kernel needs more than 128 registers (benchmarks/cuda_compile.py: the
# JKR + Wada law's spills 148 B there) get these instead: pairs sized like the seed law's
# steps (3 blocks an SM, at most 170 registers), steps for 2 blocks an SM (at most 255: at
# 170 the JKR + Wada law's spills 156 B)
WIDE_LAWS = ("adem.model.jkr_wada",)
WIDE_LAW_KERNELS = {"pairs": _STEPS_OPTIONS, "steps": _WIDE_STEPS_OPTIONS, "close_pairs": _OPTIONS}
HISTORY_KERNELS = ("user_places", "carry_history")  # launched only for a law with per-pair history
_BY_LAW: dict = {}


def for_law(module):
    """The kernels that call a contact law (LAW_KERNELS: pairs, steps, close_pairs) for the
    law module ``module`` (adem.model.law), built once per law: a namespace of them and of
    the law's device functions (pair, closing, history_of, set_history, params).  Each is
    its template above rebuilt with this module's globals, in which _params (the law's
    adem.model.law.row_reader), _pair, _closing, _history_of and _set_history are the law's
    functions compiled for CUDA (adem.model.law.compiled): the law is written once for both
    backends, and every law gets kernels of its own."""
    if module.__name__ not in _BY_LAW:
        device = law.compiled(module, "cuda")
        scope = dict(globals())
        scope.update(_params=cuda.jit(device=True)(law.row_reader(module.Params)), _pair=device["pair_interaction"],
                     _closing=device["closing_power"], _history_of=device["history_of"],
                     _set_history=device["set_history"])

        def rebuilt(fn):
            return types.FunctionType(fn.__code__, scope, fn.__name__, fn.__defaults__)

        scope["_pair_slot"] = cuda.jit(device=True)(rebuilt(_pair_slot))
        _BY_LAW[module.__name__] = types.SimpleNamespace(
            module=module, pair=scope["_pair"], closing=scope["_closing"], history_of=scope["_history_of"],
            set_history=scope["_set_history"], params=scope["_params"],
            **{name: cuda.jit(**options)(rebuilt(globals()[name]))
               for name, options in (WIDE_LAW_KERNELS if module.__name__ in WIDE_LAWS else LAW_KERNELS).items()})
    return _BY_LAW[module.__name__]


def kernel(name: str, module=contact):
    """The compiled kernel ``name`` of SIGNATURES; one that calls the law (LAW_KERNELS):
    that of the law module ``module`` (default the seed's)."""
    return getattr(for_law(module), name) if name in LAW_KERNELS else globals()[name]
