#!/usr/bin/env python
"""Throughput of the adem engine against LIGGGHTS and LAMMPS on the same configuration.

    python benchmarks/bench_throughput.py                    # reference slab, ours + both peers
    python benchmarks/bench_throughput.py --steps 5000 --threads 2
    python benchmarks/bench_throughput.py --skip-peers       # ours only
    python benchmarks/bench_throughput.py --scaling          # ours only, N = 1e4 .. 1e6
    python benchmarks/bench_throughput.py --scaling --scaling-peers   # and LIGGGHTS, LAMMPS on the same bodies

The reference configuration (benchmarks/peers/README.md): a porous slab 50R × 50R × 250R at
⟨φ⟩₀ = 0.2 (≈ 29 800 grains, every bond at the equilibrium overlap δ_eq), a square
monolayer of immobile wall grains below it (tops at z = 0), the body's lowest grain just
above the wall, the body moving at −0.2 m/s.  It is written as LAMMPS data files
(``Atoms # sphere`` for LAMMPS, ``Atoms # granular`` for LIGGGHTS; type 1 mobile, type 2
wall; with Velocities) and the same number of steps is timed in one run by

* adem: ``sim.run(steps)`` after a warm-up ``sim.run(100)`` (Numba compilation and cache
  loading excluded), with ``--threads`` threads (default: the cores of this machine);
* LIGGGHTS and LAMMPS: ``mpirun -np RANKS`` with the inputs in benchmarks/peers, timed by their
  own "Loop time of X on P procs for N steps with M atoms" line (set-up excluded).

Throughput is grain-steps per second = (all atoms, wall grains included, for every
engine) × steps / seconds.  Results go to benchmarks/out/throughput.json (scaling mode:
benchmarks/out/scaling.json).  See benchmarks/README.md.
"""
from __future__ import annotations

import argparse
import gc
import json
import math
import os
import platform
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))

import adem  # noqa: E402  (sets NUMBA_THREADING_LAYER=omp before numba loads)
from adem.engine import base as engine_base  # noqa: E402
import numba  # noqa: E402

import _slab  # noqa: E402
import bench_memory  # noqa: E402

DT = 5e-11
SPEED = 0.2          # m/s, towards the wall
GAP = 0.01           # smallest surface gap body–wall at t = 0, in units of R
LENGTH, WIDTH, FILLING = 250.0, 50.0, 0.2
DEFAULT_WIDTHS = (30, 50, 100, 150, 212, 300)


def log(msg: str) -> None:
    print(f"[bench] {msg}", flush=True)


def n_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover
        return os.cpu_count() or 1


# ----------------------------------------------------------------------------- configuration
def _place_above_wall(pos, radii, wall_pos, wall_radii, lx, ly, gap):
    """Shift the body (pos) down/up in z so that its smallest surface gap to any wall grain
    is ``gap`` [m].  Returns the shifted positions and the final gap."""
    from scipy.spatial import cKDTree

    pos = pos.copy()
    top = float(np.max(wall_pos[:, 2] + wall_radii))
    pos[:, 2] += top + gap - float(np.min(pos[:, 2] - radii))
    images = [wall_pos + np.array([i * lx, j * ly, 0.0]) for i in (-1, 0, 1) for j in (-1, 0, 1)]
    wall_img = np.vstack(images)
    wall_r_img = np.tile(wall_radii, 9)
    tree = cKDTree(wall_img)
    rmax = float(max(radii.max(), wall_radii.max()))
    k = min(8, len(wall_img))
    g = gap
    for _ in range(100):
        low = np.flatnonzero(pos[:, 2] - radii < top + 4.0 * rmax)
        d, j = tree.query(pos[low], k=k)
        surf = d - radii[low, None] - wall_r_img[j]
        g = float(surf.min())
        if g - gap <= 1e-4 * rmax:
            break
        pos[:, 2] -= g - gap
    return pos, g


def build_slab(width=WIDTH, length=LENGTH, filling=FILLING, seed=1, material=None, builder="auto", contact=None):
    """The reference configuration (body + wall) as one adem.State, and a dict saying how
    it was built.  ``builder``: "auto" (adem.build if importable, else the fallback),
    "adem" or "fallback"; ``contact``: the adem.Contact whose rest overlap the bonds sit at
    (adem.build; default the seed law's)."""
    material = material or adem.Material.silica()
    R = material.radius
    info: dict = {"width_R": width, "length_R": length, "filling_target": filling, "seed": seed}
    body = wall = None
    if builder in ("auto", "adem"):
        try:
            from adem import build as adem_build

            t0 = time.perf_counter()
            body = adem_build.porous_cuboid(length=length, width=width, filling=filling, seed=seed,
                                            contact=contact).state
            wall = adem_build.grain_wall(body.box, lattice="square")
            info["builder"] = "adem.build.porous_cuboid + adem.build.grain_wall(lattice='square')"
            info["build_seconds"] = time.perf_counter() - t0
            info["fallback"] = False
        except (ImportError, AttributeError, TypeError, NotImplementedError) as exc:
            if builder == "adem":
                raise
            info["fallback_reason"] = f"{type(exc).__name__}: {exc}"
            body = wall = None
    if body is None:
        t0 = time.perf_counter()
        pos, ginfo = _slab.random_attachment_slab(length, width, filling, R, material.equilibrium_overlap,
                                                  seed=seed)
        box = adem.Box(width * R, width * R)
        body = adem.State(pos, R, box, densities=material.density)
        wp = _slab.square_wall(box.lx, box.ly, R)
        wall = adem.State(wp, R, box, densities=material.density, immobile=np.ones(len(wp), bool))
        info["builder"] = "FALLBACK benchmarks/_slab.py (" + ginfo["method"] + ")"
        info["build_seconds"] = time.perf_counter() - t0
        info["fallback"] = True
        info["growth"] = {k: v for k, v in ginfo.items() if k not in ("method", "box")}
    box = body.box
    pos, gap = _place_above_wall(body.positions, body.radii, wall.positions, wall.radii, box.lx, box.ly,
                                 GAP * R)
    vel = np.zeros_like(pos)
    vel[:, 2] = -SPEED
    body = adem.State(pos, body.radii, box, velocities=vel, densities=body.densities)
    wall = adem.State(wall.positions, wall.radii, box, densities=wall.densities,
                      immobile=np.ones(len(wall), bool))
    state = adem.State.concatenate([body, wall])
    v_grains = float(np.sum(4.0 / 3.0 * np.pi * body.radii**3))
    info.update(n_mobile=len(body), n_wall=len(wall), n_total=len(state),
                filling_of_box=v_grains / (box.lx * box.ly * length * R),
                body_wall_gap_R=gap / R, speed_m_per_s=-SPEED)
    return state, info


def sort_spatially(state: adem.State, cell: float) -> adem.State:
    """The same grains reordered by cell (z, y, x) of size ``cell`` [m], as LAMMPS sorts atoms."""
    p = state.positions
    ix = np.floor(p[:, 0] / cell).astype(np.int64)
    iy = np.floor(p[:, 1] / cell).astype(np.int64)
    iz = np.floor((p[:, 2] - p[:, 2].min()) / cell).astype(np.int64)
    order = np.lexsort((ix, iy, iz))
    return state.subset(order)


def verify_contacts(state: adem.State, delta_eq: float) -> dict:
    """Contacts (δ > 0) of the configuration, counted independently with a k-d tree."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    box = state.box
    p = state.positions.copy()
    p[:, 0] = np.mod(p[:, 0], box.lx)
    p[:, 1] = np.mod(p[:, 1], box.ly)
    p[:, 0][p[:, 0] >= box.lx] = 0.0
    p[:, 1][p[:, 1] >= box.ly] = 0.0
    rmax = float(state.radii.max())
    p[:, 2] -= p[:, 2].min()
    lz = float(p[:, 2].max()) + 10.0 * rmax
    pairs = cKDTree(p, boxsize=[box.lx, box.ly, lz]).query_pairs(2.0 * rmax, output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    d = p[j] - p[i]
    d[:, 0] -= box.lx * np.round(d[:, 0] / box.lx)
    d[:, 1] -= box.ly * np.round(d[:, 1] / box.ly)
    overlap = state.radii[i] + state.radii[j] - np.linalg.norm(d, axis=1)
    imm = state.immobile
    keep = (overlap > 0) & ~(imm[i] & imm[j])
    i, j, overlap = i[keep], j[keep], overlap[keep]
    body = ~imm[i] & ~imm[j]
    mobile = ~imm
    n_mob = int(mobile.sum())
    coord = np.bincount(i, minlength=len(state)) + np.bincount(j, minlength=len(state))
    ib, jb = i[body], j[body]
    idx = np.flatnonzero(mobile)
    remap = -np.ones(len(state), np.int64)
    remap[idx] = np.arange(n_mob)
    g = coo_matrix((np.ones(len(ib)), (remap[ib], remap[jb])), shape=(n_mob, n_mob))
    n_comp, _ = connected_components(g, directed=False)
    ob = overlap[body] / delta_eq
    return {
        "contacts": int(len(overlap)),
        "body_bonds": int(body.sum()),
        "wall_contacts": int((~body).sum()),
        "mean_coordination_mobile": float(coord[mobile].mean()),
        "mobile_grains_without_contact": int(np.sum(coord[mobile] == 0)),
        "body_connected_components": int(n_comp),
        "bond_overlap_over_delta_eq_min": float(ob.min()) if len(ob) else None,
        "bond_overlap_over_delta_eq_mean": float(ob.mean()) if len(ob) else None,
        "bond_overlap_over_delta_eq_max": float(ob.max()) if len(ob) else None,
        "bonds_at_delta_eq_fraction": float(np.mean(np.abs(ob - 1.0) < 1e-6)) if len(ob) else None,
        "delta_eq_m": delta_eq,
    }


# ----------------------------------------------------------------------------- data files
def _write_lammps_data_minimal(state: adem.State, path, style: str) -> None:
    """Stand-in writer (used only if adem.io has none): types 1 mobile / 2 wall, SI units."""
    z = state.positions[:, 2]
    rmax = float(state.radii.max())
    zlo, zhi = float(z.min()) - 3 * rmax, float(z.max()) + 3 * rmax + 0.1 * float(np.ptp(z))
    types = np.where(state.immobile, 2, 1)
    with open(path, "w") as f:
        f.write(f"LAMMPS data file (benchmarks/bench_throughput.py stand-in writer, atom_style {style})\n\n"
                f"{len(state)} atoms\n2 atom types\n\n0.0 {state.box.lx!r} xlo xhi\n0.0 {state.box.ly!r} ylo yhi\n"
                f"{zlo!r} {zhi!r} zlo zhi\n\nAtoms # {style}\n\n")
        for k in range(len(state)):
            x = state.positions[k]
            f.write(f"{state.ids[k]} {types[k]} {2 * state.radii[k]!r} {state.densities[k]!r} "
                    f"{x[0]!r} {x[1]!r} {x[2]!r}\n")
        f.write("\nVelocities\n\n")
        for k in range(len(state)):
            v, w = state.velocities[k], state.angular_velocities[k]
            f.write(f"{state.ids[k]} {v[0]!r} {v[1]!r} {v[2]!r} {w[0]!r} {w[1]!r} {w[2]!r}\n")


def lammps_writer():
    """(write function, where it came from)."""
    try:
        import adem.io as aio

        if hasattr(aio, "write_lammps_data"):
            return aio.write_lammps_data, "adem.io.write_lammps_data"
        from adem.io.lammps import write_lammps_data

        return write_lammps_data, "adem.io.lammps.write_lammps_data (not yet exported by adem.io)"
    except ImportError:
        return _write_lammps_data_minimal, "STAND-IN writer in bench_throughput.py (adem.io has none)"


# ----------------------------------------------------------------------------- timing
def array_bytes(sim) -> int:
    """Bytes of the NumPy arrays a Simulation holds (its state included)."""
    seen, total = set(), 0

    def add(a):
        nonlocal total
        if isinstance(a, np.ndarray) and id(a) not in seen:
            seen.add(id(a))
            total += a.nbytes
        elif isinstance(a, (tuple, list)):
            for b in a:
                add(b)

    for v in list(vars(sim).values()) + list(vars(sim.state).values()):
        add(v)
    return total


def _cpu_busy(interval=0.5) -> float:
    """Fraction of all CPUs busy (any process) over ``interval`` seconds, from /proc/stat."""
    def read():
        with open("/proc/stat") as f:
            v = [float(x) for x in f.readline().split()[1:]]
        return sum(v), v[3] + v[4]          # total, idle + iowait
    t0, i0 = read()
    time.sleep(interval)
    t1, i1 = read()
    return 1.0 - (i1 - i0) / max(t1 - t0, 1e-9)


def wait_quiet(max_wait: float, threshold: float = 0.15) -> float:
    """Wait (up to ``max_wait`` s) until other processes leave the CPUs idle; returns the
    busy fraction last seen (timings taken while it is high are slowed by others)."""
    t_end = time.monotonic() + max_wait
    busy = _cpu_busy()
    warned = False
    while busy > threshold and time.monotonic() < t_end:
        if not warned:
            log(f"  CPUs {100 * busy:.0f} % busy with other work; waiting up to {max_wait:g} s for quiet ...")
            warned = True
        time.sleep(2.0)
        busy = _cpu_busy()
    if busy > threshold:
        log(f"  timing anyway with the CPUs {100 * busy:.0f} % busy: this number is slowed by other load")
    return busy


def time_ours(state, material, threads, steps, warmup, max_wait=0.0) -> dict:
    sim = adem.Simulation(state.copy(), material=material, dt=DT, threads=threads)
    obs0 = sim.observables()
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    sim.run(warmup)
    t_warm = time.perf_counter() - t0
    r0 = sim.rebuilds
    busy = wait_quiet(max_wait) if max_wait > 0 else None
    used = dict(getattr(sim.engine, "thread_steps", {}))
    c0 = time.process_time()
    t0 = time.perf_counter()
    sim.run(steps)
    seconds = time.perf_counter() - t0
    cpu = time.process_time() - c0
    # the steps of the timed run on each thread count (the engine runs fewer threads while others use the cores)
    used = {k: v - used.get(k, 0) for k, v in getattr(sim.engine, "thread_steps", {}).items() if v > used.get(k, 0)}
    obs = sim.observables()
    n = len(sim.state)
    n_mob = int((~sim.state.immobile).sum())
    return {
        "engine": "adem", "threads": threads, "threading_layer": numba.threading_layer(),
        "steps": steps, "warmup_steps": warmup, "warmup_seconds": t_warm, "seconds": seconds,
        "atoms": n, "grain_steps_per_s": n * steps / seconds,
        "contacts_initial": obs0["contacts"], "contacts_final": obs["contacts"],
        "mean_coordination_initial": 2.0 * obs0["contacts"] / n_mob,
        "max_overlap_over_R_final": obs["max_overlap"] / material.radius,
        "wall_force_z_final_N": float(obs["wall_force"][2]),
        "neighbour_rebuilds_in_timed_run": sim.rebuilds - r0,
        "array_bytes": array_bytes(sim),
        "kinetic_first": obs0["kinetic"], "kinetic_last": obs["kinetic"],
        "kinetic_ratio_last_over_first": obs["kinetic"] / obs0["kinetic"] if obs0["kinetic"] else None,
        "loadavg_1min_before": load, "cpu_busy_before": busy,
        "cpu_use_percent": 100.0 * cpu / (seconds * threads), "thread_steps": used,
    }


_LOOP = re.compile(r"Loop time of\s+(\S+)\s+on\s+(\d+)\s+procs\s+for\s+(\d+)\s+steps\s+with\s+(\d+)\s+atoms")


def check_liggghts_cohesion(peers_dir, material) -> float:
    """The SJKR cohesion energy density k [J/m³] of peers/liggghts.in, checked to hold the bonds.

    The first version of peers/liggghts.in used cohesionEnergyDensity 1e5 J/m³: at δ_eq its cohesion
    (k A with A = π/4 (d−2R)(d)(d)(d+2R)/d² ≈ π R δ) is ~1e-10 N against ~2.4e-7 N of Hertz
    repulsion, so the body springs apart in ~200 steps and the timed run computes almost
    no contacts.  The input must set k = f_adh / (π R δ_eq), so that the cohesion balances at
    δ_eq like our DMT adhesion and the bonds stay in contact: the same work per step as ours.
    A RuntimeError if it sets another value (more than 0.1 % off)."""
    want = material.pull_off_force / (math.pi * material.radius * material.equilibrium_overlap)
    m = re.search(r"cohesionEnergyDensity peratomtypepair 2((?: [0-9.eE+-]+){4})", (peers_dir / "liggghts.in").read_text())
    if m is None:
        raise RuntimeError("liggghts.in: no cohesionEnergyDensity line")
    values = [float(x) for x in m.group(1).split()]
    if any(abs(v / want - 1.0) > 1e-3 for v in values):
        raise RuntimeError(f"liggghts.in: cohesionEnergyDensity {values} J/m³ does not hold the bonds at δ_eq; "
                           f"it must be f_adh / (π R δ_eq) = {want:.6g} J/m³ for this material")
    return values[0]


def peer_inputs(peers_dir, outdir, material) -> list:
    """Every peer as (name, executable, input file, data-file style): LIGGGHTS (its cohesion
    checked to hold the bonds, check_liggghts_cohesion) and LAMMPS with the shipped inputs."""
    check_liggghts_cohesion(peers_dir, material)
    return [("LIGGGHTS", "liggghts", peers_dir / "liggghts.in", "granular"),
            ("LAMMPS", "lmp", peers_dir / "lammps.in", "sphere")]


def find_peers_dir(given):
    for cand in ([Path(given)] if given else []) + [REPO / "benchmarks" / "peers"]:
        if (cand / "lammps.in").is_file() and (cand / "liggghts.in").is_file():
            return cand.resolve()
    sys.exit("[bench] cannot find benchmarks/peers/{lammps,liggghts}.in; give --peers-dir")


def ensure_peer_codes() -> None:
    missing = [exe for exe in ("lmp", "liggghts", "mpirun") if shutil.which(exe) is None]
    if not missing:
        return
    log(f"{', '.join(missing)} not found: installing the peer codes with `apt-get install -y lammps liggghts` "
        "(Debian packages; brings Open MPI's mpirun) ...")
    prefix = [] if os.geteuid() == 0 else (["sudo"] if shutil.which("sudo") else [])
    cmd = prefix + ["apt-get", "install", "-y", "lammps", "liggghts"]
    if subprocess.run(cmd).returncode != 0:
        log("apt-get install failed; running `apt-get update` and trying once more")
        subprocess.run(prefix + ["apt-get", "update"])
        subprocess.run(cmd)
    missing = [exe for exe in ("lmp", "liggghts", "mpirun") if shutil.which(exe) is None]
    if missing:
        sys.exit(f"[bench] still missing after apt-get: {', '.join(missing)}. Install LAMMPS and LIGGGHTS "
                 "(`apt-get install -y lammps liggghts`) or run with --skip-peers.")


def _warnings(text: str) -> list:
    """Distinct WARNING messages (LIGGGHTS puts the text on the lines after 'WARNING:')."""
    lines = text.splitlines()
    out = []
    for k, ln in enumerate(lines):
        if "WARNING" in ln:
            msg = ln.strip()
            if msg.rstrip(":").endswith("WARNING") and k + 1 < len(lines):
                msg += " " + lines[k + 1].strip()
            if msg not in out:
                out.append(msg)
    return out


def _thermo_kinetic(text: str) -> dict:
    """Kinetic energy (KinEng, else Temp, which LAMMPS derives from it) at the first and last
    thermo line of the run, and their ratio: a body at rest in its frame keeps it ≈ 1."""
    lines = text.splitlines()
    for k, ln in enumerate(lines):
        cols = ln.split()
        if cols[:1] == ["Step"]:
            name = "KinEng" if "KinEng" in cols else ("Temp" if "Temp" in cols else None)
            if name is None:
                return {}
            c = cols.index(name)
            rows = []
            for row in lines[k + 1:]:
                w = row.split()
                try:
                    rows.append([float(x) for x in w])
                except ValueError:
                    break
            if len(rows) >= 2 and len(rows[0]) > c:
                first, last = rows[0][c], rows[-1][c]
                return {"thermo_kinetic_column": name, "kinetic_first": first, "kinetic_last": last,
                        "kinetic_ratio_last_over_first": last / first if first else None}
    return {}


def time_peer(name, exe, infile, datafile, steps, ranks, n_atoms, outdir, timeout, max_wait=0.0) -> dict:
    cmd = ["mpirun", "--allow-run-as-root", "-np", str(ranks), exe, "-in", str(infile),
           "-var", "data", str(datafile), "-var", "nsteps", str(steps), "-log", "none"]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    log(f"{name}: {' '.join(cmd)}")
    load = os.getloadavg()[0]
    busy = wait_quiet(max_wait) if max_wait > 0 else None
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env, cwd=outdir)
        text, rc = proc.stdout + proc.stderr, proc.returncode
    except subprocess.TimeoutExpired as exc:
        out = [o.decode(errors="replace") if isinstance(o, bytes) else (o or "") for o in (exc.stdout, exc.stderr)]
        text, rc = "".join(out) + f"\n[bench] killed after {timeout} s\n", "timeout"
    wall = time.perf_counter() - t0
    (outdir / f"{name.lower()}.log").write_text(text)
    res = {"engine": name, "command": " ".join(cmd), "ranks": ranks, "steps": steps, "returncode": rc,
           "loadavg_1min_before": load, "cpu_busy_before": busy,
           "process_wall_seconds": wall, "log": str(outdir / f"{name.lower()}.log")}
    head = next((ln.strip() for ln in text.splitlines() if ln.startswith(("LAMMPS (", "LIGGGHTS ("))), None)
    res["version"] = head
    res["warnings"] = _warnings(text)
    res["errors"] = sorted({ln.strip() for ln in text.splitlines() if "ERROR" in ln})
    read = re.findall(r"^\s*(\d+) atoms\s*$", text, re.M)
    res["atoms_read"] = int(read[-1]) if read else None
    m = _LOOP.search(text)
    if m is None or rc != 0:
        res["ok"] = False
        log(f"{name} FAILED (rc={rc}); see {res['log']}:\n" + "\n".join(text.splitlines()[-15:]))
        return res
    seconds, procs, nsteps, atoms = float(m.group(1)), int(m.group(2)), int(m.group(3)), int(m.group(4))
    cpu = re.search(r"([\d.]+)% CPU use with", text)
    res["cpu_use_percent"] = float(cpu.group(1)) if cpu else None   # LAMMPS only; < 100 % means contention
    res.update(_thermo_kinetic(text))
    res.update(ok=True, seconds=seconds, procs=procs, loop_steps=nsteps, atoms=atoms,
               atoms_lost=n_atoms - atoms, grain_steps_per_s=atoms * nsteps / seconds)
    if atoms != n_atoms or nsteps != steps:
        log(f"{name}: WARNING ran {nsteps} steps with {atoms} atoms, expected {steps} steps with {n_atoms}")
    return res


def peer_contacts(name, exe, infile, datafile, steps, ranks, outdir, timeout) -> dict:
    """An extra, untimed run of the peer's own input with a contact count added to its
    thermo output (``compute contact/atom``, summed and halved: pairs with δ > 0, wall
    contacts included), so that one sees whether its bonds stay in contact."""
    src = Path(infile).read_text().splitlines()
    every = max(1, steps // 10)
    extra = ["compute adem_cn all contact/atom", "compute adem_nc all reduce sum c_adem_cn",
             "thermo_style custom step atoms ke c_adem_nc", f"thermo {every}"]
    k = max(i for i, ln in enumerate(src) if ln.split()[:1] == ["run"])
    diag = outdir / f"{name.lower()}_contacts.in"
    diag.write_text("\n".join(src[:k] + extra + src[k:]) + "\n")
    cmd = ["mpirun", "--allow-run-as-root", "-np", str(ranks), exe, "-in", str(diag),
           "-var", "data", str(datafile), "-var", "nsteps", str(steps), "-log", "none"]
    log(f"{name} contact count (untimed): {' '.join(cmd)}")
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout,
                              env=dict(os.environ, OMP_NUM_THREADS="1"), cwd=outdir)
        text = proc.stdout + proc.stderr
    except subprocess.TimeoutExpired:
        return {"ok": False, "error": "timeout"}
    (outdir / f"{name.lower()}_contacts.log").write_text(text)
    lines = text.splitlines()
    series = []
    for i, ln in enumerate(lines):
        if ln.split()[:1] == ["Step"]:
            for row in lines[i + 1:]:
                w = row.split()
                try:
                    series.append((int(float(w[0])), int(float(w[1])), float(w[2]), float(w[3]) / 2.0))
                except (ValueError, IndexError):
                    break
            break
    if not series:
        return {"ok": False, "error": "no thermo output; see " + str(outdir / f"{name.lower()}_contacts.log")}
    return {"ok": True, "input": str(diag), "contacts_first": series[0][3], "contacts_last": series[-1][3],
            "series_step_atoms_ke_contacts": series}


# ----------------------------------------------------------------------------- modes
def _git_revision() -> str | None:
    try:
        head = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(REPO), "status", "--porcelain", "--", "src"], capture_output=True,
                               text=True, timeout=10).stdout.strip()
        return (head + (" + uncommitted changes in src/" if dirty else "")) or None
    except (OSError, subprocess.SubprocessError):
        return None


def machine_info(threads) -> dict:
    cpu = next((ln.split(":", 1)[1].strip() for ln in open("/proc/cpuinfo") if ln.startswith("model name")), "?")
    return {"cpu": cpu, "cores": n_cores(), "python": platform.python_version(), "numba": numba.__version__,
            "numpy": np.__version__, "adem": adem.__version__, "git": _git_revision(), "numba_num_threads": numba.config.NUMBA_NUM_THREADS,
            "NUMBA_THREADING_LAYER": os.environ.get("NUMBA_THREADING_LAYER"), "threads": threads}


def reference(args) -> None:
    material = adem.Material.silica()
    outdir = Path(args.out)
    outdir.mkdir(parents=True, exist_ok=True)
    log(f"building the reference slab {WIDTH:g}R × {WIDTH:g}R × {LENGTH:g}R, φ = {FILLING} (seed {args.seed}) ...")
    state, info = build_slab(seed=args.seed, material=material, builder=args.builder)
    if info["fallback"]:
        why = info.get("fallback_reason") or "--builder fallback"
        log(f"NOTE: FALLBACK configuration from benchmarks/_slab.py, not adem.build ({why})")
    log(f"{info['n_mobile']} mobile + {info['n_wall']} wall grains in {info['build_seconds']:.1f} s; "
        f"body–wall gap {info['body_wall_gap_R']:.3g} R")
    check = verify_contacts(state, material.equilibrium_overlap)
    log(f"contacts (k-d tree): {check['contacts']} ({check['body_bonds']} body bonds, {check['wall_contacts']} "
        f"with the wall), mean coordination {check['mean_coordination_mobile']:.3f}, bond δ/δ_eq in "
        f"[{check['bond_overlap_over_delta_eq_min']:.3g}, {check['bond_overlap_over_delta_eq_max']:.6g}], "
        f"{100 * check['bonds_at_delta_eq_fraction']:.2f} % at δ_eq, {check['body_connected_components']} "
        f"connected component(s), {check['mobile_grains_without_contact']} grains without contact")
    if check["contacts"] == 0 or check["bond_overlap_over_delta_eq_min"] <= 0:
        sys.exit("[bench] the configuration is not in contact (δ > 0 required)")

    write, writer = lammps_writer()
    sorted_state = sort_spatially(state, 2.0 * material.radius)
    files = {}
    for style in ("sphere", "granular"):
        files[style] = outdir / f"slab_{style}.data"
        write(sorted_state if args.data_order == "sorted" else state, files[style], style=style)
    log(f"data files ({args.data_order} grain order) written with {writer}: {files['sphere']}, {files['granular']}")

    if args.order == "as-built":
        sorted_state = None
    peers_dir = None
    peers = []
    if not args.skip_peers:
        ensure_peer_codes()
        peers_dir = find_peers_dir(args.peers_dir)
        peers = [(name, exe, infile, files[style].resolve())
                 for name, exe, infile, style in peer_inputs(peers_dir, outdir, material)]
    load = os.getloadavg()[0]
    if load > 0.5:
        log(f"WARNING: 1-min load average is {load:.2f} before timing: other processes share the cores and "
            "will slow every engine (MPI ranks most); compare with --repeat and on a quiet machine")

    runs: dict[str, list] = {}
    for rep in range(args.repeat):
        tag = f" (repeat {rep + 1}/{args.repeat})" if args.repeat > 1 else ""
        if args.order in ("both", "as-built"):
            log(f"adem, grains as built: {args.threads} thread(s), warm-up {args.warmup} steps, "
                f"{args.steps} timed steps{tag}")
            r = time_ours(state, material, args.threads, args.steps, args.warmup, args.wait_quiet)
            r["order"] = "as built"
            runs.setdefault("adem (as built)", []).append(r)
            log(f"  {r['grain_steps_per_s']:.3e} grain-steps/s, CPU use {r['cpu_use_percent']:.0f} %")
        if sorted_state is not None:
            log(f"adem, same grains sorted spatially (cells of 2R, z-y-x order){tag}")
            r = time_ours(sorted_state, material, args.threads, args.steps, args.warmup, args.wait_quiet)
            r["order"] = "sorted spatially"
            runs.setdefault("adem (grains sorted)", []).append(r)
            log(f"  {r['grain_steps_per_s']:.3e} grain-steps/s, CPU use {r['cpu_use_percent']:.0f} %")
        for name, exe, inp, data in peers:
            r = time_peer(name, exe, inp, data, args.steps, args.ranks, len(state), outdir.resolve(),
                          args.peer_timeout, args.wait_quiet)
            runs.setdefault(name, []).append(r)
            if r.get("ok"):
                log(f"  {r['grain_steps_per_s']:.3e} grain-steps/s"
                    + (f", CPU use {r['cpu_use_percent']:g} %" if r.get("cpu_use_percent") is not None else ""))

    contact_runs = {}
    if peers and not args.no_peer_contacts:
        for name, exe, inp, data in peers:
            contact_runs[name] = peer_contacts(name, exe, inp, data, args.steps, args.ranks, outdir.resolve(),
                                               args.peer_timeout)

    # the best of the repeats (least disturbed by other load) is the number reported
    best = {}
    for label, rs in runs.items():
        ok = [r for r in rs if r.get("grain_steps_per_s")]
        best[label] = max(ok, key=lambda r: r["grain_steps_per_s"]) if ok else rs[-1]
    ours_labels = [k for k in best if k.startswith("adem")]
    peer_labels = [k for k in best if not k.startswith("adem")]
    ratios = {f"{o} / {p}": best[o]["grain_steps_per_s"] / best[p]["grain_steps_per_s"]
              for o in ours_labels for p in peer_labels if best[p].get("ok")}
    first = best[ours_labels[0]]
    if first["contacts_initial"] != check["contacts"]:
        log(f"NOTE: engine counts {first['contacts_initial']} contacts at t = 0, k-d tree {check['contacts']}")

    print()
    print(f"Throughput, {args.steps} steps, {len(state)} atoms ({info['n_mobile']} mobile + {info['n_wall']} wall; "
          f"wall grains counted for every engine), dt = 50 ps, best of {args.repeat}")
    print(f"{'engine':<24}{'procs':>6}{'seconds':>10}{'grain-steps/s':>16}{'CPU use':>9}{'others':>8}"
          f"  {'KE end/start':>12}  all repeats")
    for label, r in best.items():
        procs = r.get("threads") or r.get("ranks")
        if not r.get("grain_steps_per_s"):
            print(f"{label:<24}{procs:>6}{'FAILED':>10}")
            continue
        every = " ".join(f"{x['grain_steps_per_s']:.2e}" for x in runs[label] if x.get("grain_steps_per_s"))
        ke = r.get("kinetic_ratio_last_over_first")
        cpu = r.get("cpu_use_percent")
        busy = r.get("cpu_busy_before")
        print(f"{label:<24}{procs:>6}{r['seconds']:>10.3f}{r['grain_steps_per_s']:>16.3e}"
              f"{'n/a' if cpu is None else f'{cpu:.0f} %':>9}{'n/a' if busy is None else f'{100 * busy:.0f} %':>8}"
              f"  {'n/a' if ke is None else f'{ke:.4f}':>12}  {every}")
    print("  CPU use: process CPU time / (wall × procs) of the timed loop (LAMMPS's own figure; none from "
          "LIGGGHTS); others: CPUs busy with other processes just before the timing")
    contended = [label for label, r in best.items()
                 if (r.get("cpu_use_percent") or 100.0) < 90.0 or (r.get("cpu_busy_before") or 0.0) > 0.15]
    if contended:
        print(f"  WARNING: other processes shared the CPUs during the best run of {', '.join(contended)}: "
              "those numbers are too low; rerun on a quiet machine or with more --repeat")
    for k, v in ratios.items():
        print(f"  ratio {k}: {v:.3f}")
    print(f"  adem: {first['contacts_initial']} contacts at t=0 (mean coordination "
          f"{first['mean_coordination_initial']:.3f}), {first['contacts_final']} at the end, "
          f"{first['neighbour_rebuilds_in_timed_run']} neighbour rebuild(s) in the timed run, "
          f"threading layer {first['threading_layer']}")
    for label in peer_labels:
        r = best[label]
        print(f"  {label}: {r.get('version')}")
        if r.get("ok"):
            lost = f", {r['atoms_lost']} ATOMS LOST" if r["atoms_lost"] else ""
            cpu = f", LAMMPS reports {r['cpu_use_percent']:g} % CPU use" if r.get("cpu_use_percent") is not None else ""
            print(f"      {r['atoms']} atoms at the end{lost}{cpu}")
        c = contact_runs.get(label)
        if c and c.get("ok"):
            kept = c["contacts_last"] / c["contacts_first"] if c["contacts_first"] else float("nan")
            flag = "" if kept > 0.9 else "  <-- its bonds come apart: it is timing grains that no longer touch"
            print(f"      contacts (untimed run with compute contact/atom): {c['contacts_first']:.0f} at step 0, "
                  f"{c['contacts_last']:.0f} at step {c['series_step_atoms_ke_contacts'][-1][0]}{flag}")
        elif c:
            print(f"      contact count failed: {c.get('error')}")
        for w in r.get("warnings", []):
            print(f"      {w}")
        for e in r.get("errors", []):
            print(f"      {e}")
    if info["fallback"]:
        print("  configuration: FALLBACK slab from benchmarks/_slab.py, not adem.build")
    out = {"mode": "reference", "date": time.strftime("%Y-%m-%d %H:%M:%S"), "machine": machine_info(args.threads),
           "configuration": info, "contact_check": check, "data_writer": writer,
           "data_files": {k: str(v) for k, v in files.items()}, "data_file_grain_order": args.data_order, "peers_dir": str(peers_dir) if peers_dir else None,
           "steps": args.steps, "repeat": args.repeat,
           "atoms_counted": "all atoms (mobile + wall) for every engine",
           "best": best, "ratios": ratios, "peer_contacts": contact_runs, "runs": runs, "command": " ".join([sys.executable] + sys.argv)}
    path = outdir / "throughput.json"
    path.write_text(json.dumps(out, indent=2, default=str))
    log(f"wrote {path}")


def _status_kb(field: str) -> int:
    for ln in open("/proc/self/status"):
        if ln.startswith(field + ":"):
            return int(ln.split()[1])
    return -1


def _reset_peak_rss() -> bool:
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def _kernel_steps(sim, steps: int) -> None:
    """``steps`` steps of the stepping kernel with its neighbour rebuilds
    (``sim.engine.advance``), without what ``Simulation.run`` does around it per call (state
    checks, snapshot, copy-back, observers).  For timing only."""
    completed, status = sim.engine.advance(steps)
    sim.step += completed
    if status != engine_base.OK:
        raise RuntimeError(f"the kernel stopped with status {status}")


def scaling_child(args) -> None:
    """One size and one grain order of the scaling study, in a process of its own (so that
    its peak RSS is its own).  It builds and warms up, prints SCALING_READY, then times one
    run for every "run" line on stdin (SCALING_RUN and a JSON line) and at "done" prints
    SCALING_RESULT and its JSON line: the parent takes turns with all sizes, so that they
    see the same load of this shared machine."""
    material = adem.Material.silica()
    # load the compiled kernels on a small system first, so that the RSS baseline holds them
    small, _ = build_slab(width=20, length=20, filling=FILLING, seed=args.seed, material=material,
                          builder=args.builder)
    adem.Simulation(small, material=material, dt=DT, threads=args.threads).run(20)
    del small
    t0 = time.perf_counter()
    state, info = build_slab(width=args.scaling_child, length=args.scaling_length, seed=args.seed, material=material,
                             builder=args.builder)
    build_s = time.perf_counter() - t0
    if args.order == "sorted":
        state = sort_spatially(state, 2.0 * material.radius)
    n = len(state)
    steps = max(args.min_scaling_steps, min(args.steps, int(args.scaling_budget / n)))
    gc.collect()
    rss0 = _status_kb("VmRSS")
    reset_ok = _reset_peak_rss()
    sim = adem.Simulation(state, material=material, dt=DT, threads=args.threads)
    contacts = sim.observables()["contacts"]
    sim.run(20)
    r0 = sim.rebuilds
    runs = []
    ready = {}
    if args.scaling_data:  # the peers' data files of this body (--scaling-peers), sorted like reference()
        write, _ = lammps_writer()
        data = sort_spatially(state, 2.0 * material.radius) if args.order != "sorted" else state
        ready = {"atoms": n, "steps": steps, "data": {}}
        for style in ("sphere", "granular"):
            path = Path(args.scaling_data) / f"slab_{args.scaling_child:g}R_{args.scaling_length:g}R_{style}.data"
            write(data, path, style=style)
            ready["data"][style] = str(path.resolve())
        del data
    print("SCALING_READY" + (" " + json.dumps(ready) if ready else ""), flush=True)
    for line in sys.stdin:
        if line.strip() != "run":
            break
        busy = wait_quiet(args.wait_quiet) if args.wait_quiet > 0 else None
        c0, t0 = time.process_time(), time.perf_counter()
        if args.kernel_only:
            _kernel_steps(sim, steps)
        else:
            sim.run(steps)
        seconds = time.perf_counter() - t0
        cpu_use = 100.0 * (time.process_time() - c0) / (seconds * args.threads)
        runs.append({"seconds": seconds, "cpu_use_percent": cpu_use, "cpu_busy_before": busy,
                     "ns_per_grain_step": 1e9 * seconds / (n * steps)})
        print("SCALING_RUN " + json.dumps(runs[-1]), flush=True)
    peak = _status_kb("VmHWM")
    rss1 = _status_kb("VmRSS")
    best = min(runs, key=lambda r: r["seconds"])
    out = {"width_R": args.scaling_child, "length_R": args.scaling_length, "atoms": n, "n_mobile": info["n_mobile"],
           "n_wall": info["n_wall"],
           "build_seconds": build_s, "builder": info["builder"], "fallback": info["fallback"], "steps": steps,
           "threads": args.threads, "order": "sorted" if args.order == "sorted" else "as built",
           "seconds": best["seconds"], "grain_steps_per_s": n * steps / best["seconds"],
           "ns_per_grain_step": 1e9 * best["seconds"] / (n * steps), "cpu_use_percent": best["cpu_use_percent"],
           "median_ns_per_grain_step": float(np.median([r["ns_per_grain_step"] for r in runs])),
           "cpu_busy_before": best["cpu_busy_before"], "runs": runs, "contacts_initial": contacts,
           "rebuilds": sim.rebuilds - r0, "array_bytes_per_grain": array_bytes(sim) / n,
           "peak_rss_delta_bytes_per_grain": (peak - rss0) * 1024.0 / n if reset_ok else None,
           "rss_delta_after_run_bytes_per_grain": (rss1 - rss0) * 1024.0 / n}
    print("SCALING_RESULT " + json.dumps(out), flush=True)


def _scaling_reply(proc, tag: str):
    """The next line of a scaling child that starts with ``tag`` (its JSON, or True if it has
    none); None if the child ends first."""
    for line in proc.stdout:
        if line.startswith(tag):
            rest = line[len(tag):].strip()
            return json.loads(rest) if rest else True
    return None


def scaling_peers(args, outdir) -> list:
    """The peers of --scaling-peers, as (name, executable, input, data-file style): LIGGGHTS
    and LAMMPS, whose bonds both stay in contact, so that their work per step does not depend
    on how many steps are timed."""
    ensure_peer_codes()
    return peer_inputs(find_peers_dir(args.peers_dir), outdir, adem.Material.silica())


def _print_peer_scaling(rows, peer_runs, args) -> list:
    """Print the peers' cost per grain-step at every size next to adem's (best runs), and
    return one row per engine and size."""
    out = []
    for (name, w), runs in _group(peer_runs, lambda r: (r["engine"], r["width_R"])).items():
        ok = [r for r in runs if r.get("ok")]
        if not ok:
            log(f"{name} at width {w:g} R FAILED in every run")
            continue
        best = min(ok, key=lambda r: r["ns_per_grain_step"])
        out.append({"engine": name, "width_R": w, "length_R": best["length_R"], "atoms": best["atoms"],
                    "atoms_lost": best["atoms_lost"], "steps": best["loop_steps"], "ranks": best["ranks"],
                    "ns_per_grain_step": best["ns_per_grain_step"],
                    "median_ns_per_grain_step": float(np.median([r["ns_per_grain_step"] for r in ok])),
                    "runs": len(ok)})
    ours = sorted((r for r in rows if r["order"] == "sorted"), key=lambda r: r["atoms"]) or \
        sorted(rows, key=lambda r: r["atoms"])
    print()
    print(f"Scaling of the peers ({args.ranks} MPI ranks, the same bodies (grains sorted) and steps as adem's, "
          f"best and median of {args.peer_repeat} runs taken in adem's rounds)")
    print(f"{'engine':<22}{'width':>7}{'atoms':>10}{'steps':>7}{'ns/grain-step':>15}{'median':>8}{'atoms lost':>12}")
    for r in ours:
        print(f"{'adem (' + r['order'] + ')':<22}{r['width_R']:>6g}R{r['atoms']:>10d}{r['steps']:>7d}"
              f"{r['ns_per_grain_step']:>15.1f}{r['median_ns_per_grain_step']:>8.1f}")
    for r in out:
        print(f"{r['engine']:<22}{r['width_R']:>6g}R{r['atoms']:>10d}{r['steps']:>7d}{r['ns_per_grain_step']:>15.1f}"
              f"{r['median_ns_per_grain_step']:>8.1f}{r['atoms_lost']:>12d}")
    series = [("adem", ours)] + [(name, sorted(g, key=lambda r: r["atoms"]))
                                 for name, g in _group(out, lambda r: r["engine"]).items()]
    for name, g in series:
        if len(g) > 1:
            lo, hi = g[0]["ns_per_grain_step"], g[-1]["ns_per_grain_step"]
            print(f"  {name}, best runs: {lo:.1f} → {hi:.1f} ns per grain-step from {g[0]['atoms']} to "
                  f"{g[-1]['atoms']} atoms: {hi / lo:.2f}× ({hi - lo:+.1f} ns)")
    if any(r["atoms_lost"] for r in out):
        print("  WARNING: a peer lost atoms: its work per step changed during the run")
    return out


def _group(items, key) -> dict:
    groups: dict = {}
    for item in items:
        groups.setdefault(key(item), []).append(item)
    return groups


def scaling(args) -> None:
    outdir = Path(args.out)
    outdir.mkdir(parents=True, exist_ok=True)
    if args.lengths:  # grow the slab along z at the reference cross-section
        sizes = [(WIDTH, float(length)) for length in args.lengths.split(",")]
    else:
        sizes = [(float(w), LENGTH) for w in args.widths.split(",")]
    orders = {"both": ["as-built", "sorted"], "as-built": ["as-built"], "sorted": ["sorted"]}[args.order]
    peers = scaling_peers(args, outdir) if args.scaling_peers else []
    children = []
    bodies = []  # per size, for the peers: (width, length, atoms, steps, data files)
    for w, length in sizes:  # each size and order waits in a process of its own, ready to time
        for order in orders:
            cmd = [sys.executable, str(Path(__file__).resolve()), "--scaling-child", str(w), "--scaling-length",
                   str(length), "--threads",
                   str(args.threads), "--steps", str(args.steps), "--seed", str(args.seed), "--order", order,
                   "--builder", args.builder, "--scaling-budget", str(args.scaling_budget),
                   "--min-scaling-steps", str(args.min_scaling_steps), "--wait-quiet", str(args.wait_quiet)]
            cmd += ["--kernel-only"] if args.kernel_only else []
            writes = bool(peers) and order == orders[-1]
            cmd += ["--scaling-data", str(outdir.resolve())] if writes else []
            log(f"width {w:g} R, length {length:g} R, {order}: {' '.join(cmd[1:])}")
            proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
            ready = _scaling_reply(proc, "SCALING_READY")
            if ready is None:
                log(f"width {w:g} R FAILED (rc {proc.wait()})")
                continue
            children.append((w, proc))
            if writes:
                bodies.append((w, length, ready["atoms"], ready["steps"], ready["data"]))
    peer_runs = []
    stream = bench_memory.make_arrays(int(args.stream_rows)) if args.stream_rows > 0 else None
    bandwidth = []  # per round: bench_memory's stream, the best of a few passes
    for k in range(args.repeat):  # take turns, the other way round every second time
        for w, proc in (children if k % 2 == 0 else children[::-1]):
            proc.stdin.write("run\n")
            proc.stdin.flush()
            if _scaling_reply(proc, "SCALING_RUN") is None:
                log(f"width {w:g} R: a timed run FAILED")
        if stream is not None:
            bandwidth.append(bench_memory.best_pass(stream, args.threads, 5)["gigabytes_per_s"])
        if k < args.peer_repeat:  # the peers take their turns in the same rounds
            for w, length, atoms, steps, data in (bodies if k % 2 == 0 else bodies[::-1]):
                for name, exe, infile, style in peers:
                    r = time_peer(name, exe, infile, data[style], steps, args.ranks, atoms, outdir.resolve(),
                                  args.peer_timeout, args.wait_quiet)
                    r.update(width_R=w, length_R=length)
                    if r.get("ok"):
                        r["ns_per_grain_step"] = 1e9 * r["seconds"] / (r["atoms"] * r["loop_steps"])
                    peer_runs.append(r)
        log(f"round {k + 1} of {args.repeat} done")
    rows = []
    for w, proc in children:
        proc.stdin.write("done\n")
        proc.stdin.close()
        r = _scaling_reply(proc, "SCALING_RESULT")
        proc.wait()
        if r is None:
            log(f"width {w:g} R FAILED at the end (rc {proc.returncode})")
            continue
        rows.append(r)
        mem = r["peak_rss_delta_bytes_per_grain"]
        log(f"  N = {r['atoms']:>8d} ({r['order']:>8}): {r['ns_per_grain_step']:7.1f} ns/grain-step (median "
            f"{r['median_ns_per_grain_step']:.1f}), {r['grain_steps_per_s']:.3e} grain-steps/s, {r['steps']} steps, "
            f"CPU use {r['cpu_use_percent']:.0f} %, arrays {r['array_bytes_per_grain']:.0f} B/grain, peak RSS Δ "
            f"{'n/a' if mem is None else f'{mem:.0f}'} B/grain (build {r['build_seconds']:.1f} s)")
    print()
    what = "stepping kernel alone" if args.kernel_only else "Simulation.run"
    print(f"Scaling (adem only, {what}, {args.threads} thread(s), best and median of {args.repeat} runs, the sizes taking "
          f"turns; atoms = mobile + wall; memory per atom)")
    print(f"{'width':>7}{'length':>8}{'atoms':>10}{'steps':>7} | {'order':>9}{'ns/grain-step':>15}{'median':>8}"
          f"{'grain-steps/s':>15}{'CPU use':>9}{'arrays B/grain':>16}{'RSS Δ B/grain':>15}{'peak RSS Δ B/grain':>20}")
    for r in rows:
        mem = r["peak_rss_delta_bytes_per_grain"]
        print(f"{r['width_R']:>6g}R{r['length_R']:>7g}R{r['atoms']:>10d}{r['steps']:>7d} | {r['order']:>9}"
              f"{r['ns_per_grain_step']:>15.1f}{r['median_ns_per_grain_step']:>8.1f}"
              f"{r['grain_steps_per_s']:>15.3e}{r['cpu_use_percent']:>8.0f}%"
              f"{r['array_bytes_per_grain']:>16.0f}{r['rss_delta_after_run_bytes_per_grain']:>15.0f}"
              f"{'n/a' if mem is None else f'{mem:.0f}':>20}")
    print("  arrays: NumPy arrays held by the Simulation; RSS Δ: resident memory after the run minus before "
          "the Simulation was made; peak RSS Δ: the same for the peak (neighbour-list rebuild temporaries)")
    for order in dict.fromkeys(r["order"] for r in rows):
        mine = sorted((r for r in rows if r["order"] == order), key=lambda r: r["atoms"])
        for what in ("ns_per_grain_step", "median_ns_per_grain_step") if len(mine) > 1 else ():
            costs = [r[what] for r in mine]
            print(f"  {order}, {'best' if what == 'ns_per_grain_step' else 'median'} runs: the largest body costs "
                  f"{costs[-1] / costs[0]:.2f}× the smallest per grain-step, the dearest "
                  f"{max(costs) / min(costs):.2f}× the cheapest (issue 2 asks for within 1.30×)")
    if any(r["cpu_use_percent"] < 90.0 for r in rows):
        print("  WARNING: rows with CPU use < 90 % were slowed by other processes")
    if bandwidth:
        lo, med, hi = min(bandwidth), float(np.median(bandwidth)), max(bandwidth)
        b = bench_memory.BYTES_PER_ROW
        print(f"  memory bandwidth in the same rounds (benchmarks/bench_memory.py's stream over "
              f"{args.stream_rows:.0e} rows, {b} B a row, {args.threads} thread(s)): {lo:.1f} / {med:.1f} / {hi:.1f} "
              f"GB/s (least / median / most); at those rates the {args.bytes_per_grain_step:g} B a grain-step moves "
              f"take {args.bytes_per_grain_step / hi:.1f} / {args.bytes_per_grain_step / med:.1f} / "
              f"{args.bytes_per_grain_step / lo:.1f} ns")
    peer_rows = _print_peer_scaling(rows, peer_runs, args) if peers else []
    if any(r["fallback"] for r in rows):
        print("  configurations: FALLBACK slabs from benchmarks/_slab.py, not adem.build")
    out = {"mode": "scaling", "date": time.strftime("%Y-%m-%d %H:%M:%S"), "machine": machine_info(args.threads),
           "filling": FILLING, "rows": rows, "peer_rows": peer_rows, "peer_runs": peer_runs,
           "stream_gigabytes_per_s_per_round": bandwidth, "bytes_per_grain_step_estimate": args.bytes_per_grain_step,
           "command": " ".join([sys.executable] + sys.argv)}
    path = outdir / "scaling.json"
    path.write_text(json.dumps(out, indent=2, default=str))
    log(f"wrote {path}")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=2000, help="timed steps for every engine (default 2000); "
                    "in --scaling mode the most steps per size")
    ap.add_argument("--threads", type=int, default=n_cores(), help="adem threads (default: cores = %(default)s)")
    ap.add_argument("--ranks", type=int, default=None, help="MPI ranks for the peers (default: --threads)")
    ap.add_argument("--skip-peers", action="store_true", help="time adem only")
    ap.add_argument("--scaling", action="store_true", help="adem per-grain-step cost and memory for N = 1e4..1e6")
    ap.add_argument("--widths", default=",".join(map(str, DEFAULT_WIDTHS)),
                    help="slab widths in R for --scaling (default %(default)s; length 250R, φ 0.2)")
    ap.add_argument("--lengths", default=None,
                    help="slab lengths in R for --scaling at the reference width 50R, instead of --widths "
                         "(e.g. 80,250,1000,3000,8000)")
    ap.add_argument("--scaling-budget", type=float, default=1e8,
                    help="grain-steps per size in --scaling (steps = budget/N, clipped; default %(default)g)")
    ap.add_argument("--min-scaling-steps", type=int, default=50)
    ap.add_argument("--kernel-only", action="store_true",
                    help="--scaling: time the stepping kernel alone, without the per-call work of Simulation.run")
    ap.add_argument("--order", choices=("as-built", "sorted", "both"), default="both",
                    help="adem grain order: as the builder made it, spatially sorted, or both (default)")
    ap.add_argument("--repeat", type=int, default=3,
                    help="time every engine this many times, interleaved, and report the best (default 3)")
    ap.add_argument("--wait-quiet", type=float, default=60.0,
                    help="before each timing wait up to this many seconds for other processes to leave the "
                         "CPUs idle (0: don't check; default %(default)g)")
    ap.add_argument("--data-order", choices=("sorted", "as-built"), default="sorted",
                    help="grain order in the peers' data files (default: sorted by 2R cells, as LAMMPS would "
                         "sort them; the builder's growth order slows LIGGGHTS and LAMMPS down)")
    ap.add_argument("--warmup", type=int, default=100, help="adem warm-up steps before timing (default 100)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--builder", choices=("auto", "adem", "fallback"), default="auto",
                    help="configuration builder: adem.build if importable (auto), insist on it, or the fallback")
    ap.add_argument("--peers-dir", default=None, help="folder with lammps.in, liggghts.in (default: benchmarks/peers)")
    ap.add_argument("--peer-timeout", type=float, default=3600.0)
    ap.add_argument("--no-peer-contacts", action="store_true",
                    help="skip the untimed peer runs that count their contacts over the run")
    ap.add_argument("--out", default=str(HERE / "out"), help="output folder (default benchmarks/out)")
    ap.add_argument("--scaling-peers", action="store_true",
                    help="--scaling: time LIGGGHTS (bonds held) and LAMMPS on the same bodies and steps too")
    ap.add_argument("--peer-repeat", type=int, default=3,
                    help="--scaling-peers: time each peer at every size in the first N of the --repeat rounds "
                         "(default %(default)s)")
    ap.add_argument("--stream-rows", type=float, default=3e6,
                    help="--scaling: time benchmarks/bench_memory.py's stream over this many rows in every round "
                         "too, for the memory bandwidth the rounds saw (0: don't; default %(default)g)")
    ap.add_argument("--bytes-per-grain-step", type=float, default=bench_memory.BYTES_PER_GRAIN_STEP,
                    help="--scaling: the engine's traffic per grain-step (estimate, benchmarks/README.md) to "
                         "convert that bandwidth into time (default %(default)g)")
    ap.add_argument("--scaling-data", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--scaling-child", type=float, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--scaling-length", type=float, default=LENGTH, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if not 1 <= args.threads <= numba.config.NUMBA_NUM_THREADS:
        ap.error(f"--threads must be in 1..{numba.config.NUMBA_NUM_THREADS} (NUMBA_NUM_THREADS)")
    args.ranks = args.ranks or args.threads
    if args.scaling_peers and not args.scaling:
        ap.error("--scaling-peers needs --scaling (the reference run times the peers anyway)")
    if args.scaling_peers and not 1 <= args.peer_repeat <= args.repeat:
        ap.error("--peer-repeat must be in 1..--repeat (the peers run in the first rounds of --repeat)")
    if args.scaling_child is not None:
        scaling_child(args)
    elif args.scaling:
        scaling(args)
    else:
        reference(args)


if __name__ == "__main__":
    main()
