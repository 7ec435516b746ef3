#!/usr/bin/env python
"""Throughput of the adem engine against LIGGGHTS and LAMMPS on the same configuration.

    python benchmarks/bench_throughput.py                    # reference slab, ours + both peers
    python benchmarks/bench_throughput.py --steps 5000 --threads 2
    python benchmarks/bench_throughput.py --skip-peers       # ours only
    python benchmarks/bench_throughput.py --scaling          # ours only, N = 1e4 .. 1e6

The reference configuration (shared/peers/README.md): a porous slab 50R × 50R × 250R at
⟨φ⟩₀ = 0.2 (≈ 29 800 grains, every bond at the equilibrium overlap δ_eq), a square
monolayer of immobile wall grains below it (tops at z = 0), the body's lowest grain just
above the wall, the body moving at −0.2 m/s.  It is written as LAMMPS data files
(``Atoms # sphere`` for LAMMPS, ``Atoms # granular`` for LIGGGHTS; type 1 mobile, type 2
wall; with Velocities) and the same number of steps is timed in one run by

* adem: ``sim.run(steps)`` after a warm-up ``sim.run(100)`` (Numba compilation and cache
  loading excluded), with ``--threads`` threads (default: the cores of this machine);
* LIGGGHTS and LAMMPS: ``mpirun -np RANKS`` with the inputs in shared/peers, timed by their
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
import numba  # noqa: E402

import _slab  # noqa: E402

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


def build_slab(width=WIDTH, length=LENGTH, filling=FILLING, seed=1, material=None, builder="auto"):
    """The reference configuration (body + wall) as one adem.State, and a dict saying how
    it was built.  ``builder``: "auto" (adem.build if importable, else the fallback),
    "adem" or "fallback"."""
    material = material or adem.Material.silica()
    R = material.radius
    info: dict = {"width_R": width, "length_R": length, "filling_target": filling, "seed": seed}
    body = wall = None
    if builder in ("auto", "adem"):
        try:
            from adem import build as adem_build

            t0 = time.perf_counter()
            body = adem_build.porous_cuboid(length=length, width=width, filling=filling, seed=seed).state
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


def time_ours(state, material, threads, steps, warmup) -> dict:
    sim = adem.Simulation(state.copy(), material=material, dt=DT, threads=threads)
    obs0 = sim.observables()
    t0 = time.perf_counter()
    sim.run(warmup)
    t_warm = time.perf_counter() - t0
    r0 = sim.rebuilds
    t0 = time.perf_counter()
    sim.run(steps)
    seconds = time.perf_counter() - t0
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
    }


_LOOP = re.compile(r"Loop time of\s+(\S+)\s+on\s+(\d+)\s+procs\s+for\s+(\d+)\s+steps\s+with\s+(\d+)\s+atoms")


def find_peers_dir(given):
    for cand in ([Path(given)] if given else []) + [REPO / "shared" / "peers", REPO.parent / "shared" / "peers",
                                                    Path("/work/shared/peers")]:
        if (cand / "lammps.in").is_file() and (cand / "liggghts.in").is_file():
            return cand.resolve()
    sys.exit("[bench] cannot find shared/peers/{lammps,liggghts}.in; give --peers-dir")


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


def time_peer(name, exe, infile, datafile, steps, ranks, n_atoms, outdir, timeout) -> dict:
    cmd = ["mpirun", "--allow-run-as-root", "-np", str(ranks), exe, "-in", str(infile),
           "-var", "data", str(datafile), "-var", "nsteps", str(steps), "-log", "none"]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    log(f"{name}: {' '.join(cmd)}")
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
           "process_wall_seconds": wall, "log": str(outdir / f"{name.lower()}.log")}
    head = next((ln.strip() for ln in text.splitlines() if ln.startswith(("LAMMPS (", "LIGGGHTS ("))), None)
    res["version"] = head
    res["warnings"] = sorted({ln.strip() for ln in text.splitlines() if "WARNING" in ln})
    res["errors"] = sorted({ln.strip() for ln in text.splitlines() if "ERROR" in ln})
    read = re.findall(r"^\s*(\d+) atoms\s*$", text, re.M)
    res["atoms_read"] = int(read[-1]) if read else None
    m = _LOOP.search(text)
    if m is None or rc != 0:
        res["ok"] = False
        log(f"{name} FAILED (rc={rc}); see {res['log']}:\n" + "\n".join(text.splitlines()[-15:]))
        return res
    seconds, procs, nsteps, atoms = float(m.group(1)), int(m.group(2)), int(m.group(3)), int(m.group(4))
    res.update(ok=True, seconds=seconds, procs=procs, loop_steps=nsteps, atoms=atoms,
               atoms_lost=n_atoms - atoms, grain_steps_per_s=atoms * nsteps / seconds)
    if atoms != n_atoms or nsteps != steps:
        log(f"{name}: WARNING ran {nsteps} steps with {atoms} atoms, expected {steps} steps with {n_atoms}")
    return res


# ----------------------------------------------------------------------------- modes
def machine_info(threads) -> dict:
    cpu = next((ln.split(":", 1)[1].strip() for ln in open("/proc/cpuinfo") if ln.startswith("model name")), "?")
    return {"cpu": cpu, "cores": n_cores(), "python": platform.python_version(), "numba": numba.__version__,
            "numpy": np.__version__, "adem": adem.__version__, "numba_num_threads": numba.config.NUMBA_NUM_THREADS,
            "NUMBA_THREADING_LAYER": os.environ.get("NUMBA_THREADING_LAYER"), "threads": threads}


def reference(args) -> None:
    material = adem.Material.silica()
    outdir = Path(args.out)
    outdir.mkdir(parents=True, exist_ok=True)
    log(f"building the reference slab {WIDTH:g}R × {WIDTH:g}R × {LENGTH:g}R, φ = {FILLING} (seed {args.seed}) ...")
    state, info = build_slab(seed=args.seed, material=material, builder=args.builder)
    if info["fallback"]:
        log("NOTE: adem.build.porous_cuboid/grain_wall not available -> FALLBACK configuration from "
            f"benchmarks/_slab.py ({info.get('fallback_reason')})")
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
    files = {}
    for style in ("sphere", "granular"):
        files[style] = outdir / f"slab_{style}.data"
        write(state, files[style], style=style)
    log(f"data files written with {writer}: {files['sphere']}, {files['granular']}")

    results = []
    log(f"adem: {args.threads} thread(s), warm-up {args.warmup} steps, then {args.steps} timed steps ...")
    ours = time_ours(state, material, args.threads, args.steps, args.warmup)
    ours["order"] = "as built"
    results.append(ours)
    if args.order in ("both", "sorted"):
        log("adem on the same grains sorted spatially (cells of 2R, z-y-x order) ...")
        srt = time_ours(sort_spatially(state, 2.0 * material.radius), material, args.threads, args.steps,
                        args.warmup)
        srt["order"] = "sorted spatially (diagnostic)"
        results.append(srt)
    if args.order == "sorted":
        results.pop(0)
    if ours["contacts_initial"] != check["contacts"]:
        log(f"NOTE: engine counts {ours['contacts_initial']} contacts at t = 0, k-d tree {check['contacts']}")

    peers_dir = None
    if not args.skip_peers:
        ensure_peer_codes()
        peers_dir = find_peers_dir(args.peers_dir)
        for name, exe, inp, style in (("LIGGGHTS", "liggghts", "liggghts.in", "granular"),
                                      ("LAMMPS", "lmp", "lammps.in", "sphere")):
            results.append(time_peer(name, exe, peers_dir / inp, files[style].resolve(), args.steps, args.ranks,
                                     len(state), outdir.resolve(), args.peer_timeout))

    ratios = {}
    for r in results:
        if r["engine"] != "adem":
            continue
        for p in results:
            if p["engine"] != "adem" and p.get("ok"):
                ratios[f"adem ({r['order']}) / {p['engine']}"] = r["grain_steps_per_s"] / p["grain_steps_per_s"]

    print()
    print(f"Throughput, {args.steps} steps, {len(state)} atoms ({info['n_mobile']} mobile + {info['n_wall']} wall; "
          "wall grains counted for every engine), dt = 50 ps")
    print(f"{'engine':<44}{'procs':>6}{'seconds':>10}{'grain-steps/s':>16}")
    for r in results:
        label = (f"adem ({r['order']})" if r["engine"] == "adem" else
                 f"{r['engine']} ({(r.get('version') or '').strip()})")
        procs = r.get("threads") or r.get("ranks")
        if r["engine"] != "adem" and not r.get("ok"):
            print(f"{label:<44}{procs:>6}{'FAILED':>10}")
            continue
        print(f"{label:<44}{procs:>6}{r['seconds']:>10.3f}{r['grain_steps_per_s']:>16.3e}")
    for k, v in ratios.items():
        print(f"  ratio {k}: {v:.3f}")
    print(f"  adem: {ours['contacts_initial']} contacts at t=0 (mean coordination {ours['mean_coordination_initial']:.3f}), "
          f"{ours['contacts_final']} at the end, {ours['neighbour_rebuilds_in_timed_run']} neighbour rebuild(s) "
          f"in the timed run, threading layer {ours['threading_layer']}")
    for r in results:
        if r["engine"] != "adem" and r.get("ok"):
            lost = f", {r['atoms_lost']} ATOMS LOST" if r["atoms_lost"] else ""
            print(f"  {r['engine']}: {r['atoms']} atoms at the end{lost}; {len(r['warnings'])} distinct warning(s)")
            for w in r["warnings"]:
                print(f"      {w}")
    if info["fallback"]:
        print("  configuration: FALLBACK slab from benchmarks/_slab.py (adem.build not available)")
    out = {"mode": "reference", "date": time.strftime("%Y-%m-%d %H:%M:%S"), "machine": machine_info(args.threads),
           "configuration": info, "contact_check": check, "data_writer": writer,
           "data_files": {k: str(v) for k, v in files.items()}, "peers_dir": str(peers_dir) if peers_dir else None,
           "atoms_counted": "all atoms (mobile + wall) for every engine", "results": results, "ratios": ratios,
           "command": " ".join([sys.executable] + sys.argv)}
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


def scaling_child(args) -> None:
    """One size of the scaling study; prints one JSON line."""
    material = adem.Material.silica()
    # load the compiled kernels on a small system first, so that the RSS baseline holds them
    small, _ = build_slab(width=20, length=20, filling=FILLING, seed=args.seed, material=material,
                          builder=args.builder)
    adem.Simulation(small, material=material, dt=DT, threads=args.threads).run(20)
    t0 = time.perf_counter()
    state, info = build_slab(width=args.scaling_child, seed=args.seed, material=material, builder=args.builder)
    build_s = time.perf_counter() - t0
    n = len(state)
    steps = max(args.min_scaling_steps, min(args.steps, int(args.scaling_budget / n)))
    out = {"width_R": args.scaling_child, "atoms": n, "n_mobile": info["n_mobile"], "n_wall": info["n_wall"],
           "build_seconds": build_s, "builder": info["builder"], "fallback": info["fallback"], "steps": steps,
           "threads": args.threads}
    variants = [("as built", state)]
    if args.order in ("both", "sorted"):
        variants.append(("sorted", sort_spatially(state, 2.0 * material.radius)))
    if args.order == "sorted":
        variants.pop(0)
    del state
    for label, st in variants:
        gc.collect()
        rss0 = _status_kb("VmRSS")
        reset_ok = _reset_peak_rss()
        r = time_ours(st, material, args.threads, steps, warmup=20)
        peak = _status_kb("VmHWM")
        out[label] = {"seconds": r["seconds"], "grain_steps_per_s": r["grain_steps_per_s"],
                      "ns_per_grain_step": 1e9 * r["seconds"] / (n * steps),
                      "contacts_initial": r["contacts_initial"], "rebuilds": r["neighbour_rebuilds_in_timed_run"],
                      "array_bytes_per_grain": r["array_bytes"] / n,
                      "peak_rss_delta_bytes_per_grain": (peak - rss0) * 1024.0 / n if reset_ok else None}
        gc.collect()
    print("SCALING_RESULT " + json.dumps(out), flush=True)


def scaling(args) -> None:
    outdir = Path(args.out)
    outdir.mkdir(parents=True, exist_ok=True)
    widths = [float(w) for w in args.widths.split(",")]
    rows = []
    for w in widths:
        cmd = [sys.executable, str(Path(__file__).resolve()), "--scaling-child", str(w), "--threads",
               str(args.threads), "--steps", str(args.steps), "--seed", str(args.seed), "--order", args.order,
               "--builder", args.builder, "--scaling-budget", str(args.scaling_budget),
               "--min-scaling-steps", str(args.min_scaling_steps)]
        log(f"width {w:g} R: {' '.join(cmd[1:])}")
        proc = subprocess.run(cmd, capture_output=True, text=True)
        line = next((ln for ln in proc.stdout.splitlines() if ln.startswith("SCALING_RESULT ")), None)
        if line is None:
            log(f"width {w:g} R FAILED (rc {proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
            continue
        row = json.loads(line.split(" ", 1)[1])
        rows.append(row)
        for label in ("as built", "sorted"):
            if label in row:
                r = row[label]
                mem = r["peak_rss_delta_bytes_per_grain"]
                log(f"  N = {row['atoms']:>8d} ({label:>8}): {r['ns_per_grain_step']:7.1f} ns/grain-step, "
                    f"{r['grain_steps_per_s']:.3e} grain-steps/s, {row['steps']} steps, "
                    f"arrays {r['array_bytes_per_grain']:.0f} B/grain, peak RSS Δ "
                    f"{'n/a' if mem is None else f'{mem:.0f}'} B/grain (build {row['build_seconds']:.1f} s)")
    print()
    print(f"Scaling (adem only, {args.threads} thread(s); atoms = mobile + wall; memory per atom)")
    print(f"{'width':>7}{'atoms':>10}{'steps':>7} | {'order':>9}{'ns/grain-step':>15}{'grain-steps/s':>15}"
          f"{'arrays B/grain':>16}{'peak RSS Δ B/grain':>20}")
    for row in rows:
        for label in ("as built", "sorted"):
            if label in row:
                r = row[label]
                mem = r["peak_rss_delta_bytes_per_grain"]
                print(f"{row['width_R']:>6g}R{row['atoms']:>10d}{row['steps']:>7d} | {label:>9}"
                      f"{r['ns_per_grain_step']:>15.1f}{r['grain_steps_per_s']:>15.3e}"
                      f"{r['array_bytes_per_grain']:>16.0f}{'n/a' if mem is None else f'{mem:.0f}':>20}")
    if any(row["fallback"] for row in rows):
        print("  configurations: FALLBACK slabs from benchmarks/_slab.py (adem.build not available)")
    out = {"mode": "scaling", "date": time.strftime("%Y-%m-%d %H:%M:%S"), "machine": machine_info(args.threads),
           "length_R": LENGTH, "filling": FILLING, "rows": rows, "command": " ".join([sys.executable] + sys.argv)}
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
    ap.add_argument("--scaling-budget", type=float, default=1e8,
                    help="grain-steps per size in --scaling (steps = budget/N, clipped; default %(default)g)")
    ap.add_argument("--min-scaling-steps", type=int, default=50)
    ap.add_argument("--order", choices=("as-built", "sorted", "both"), default="both",
                    help="adem grain order: as the builder made it, spatially sorted, or both (default)")
    ap.add_argument("--warmup", type=int, default=100, help="adem warm-up steps before timing (default 100)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--builder", choices=("auto", "adem", "fallback"), default="auto",
                    help="configuration builder: adem.build if importable (auto), insist on it, or the fallback")
    ap.add_argument("--peers-dir", default=None, help="folder with lammps.in, liggghts.in (default: shared/peers)")
    ap.add_argument("--peer-timeout", type=float, default=3600.0)
    ap.add_argument("--out", default=str(HERE / "out"), help="output folder (default benchmarks/out)")
    ap.add_argument("--scaling-child", type=float, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if not 1 <= args.threads <= numba.config.NUMBA_NUM_THREADS:
        ap.error(f"--threads must be in 1..{numba.config.NUMBA_NUM_THREADS} (NUMBA_NUM_THREADS)")
    args.ranks = args.ranks or args.threads
    if args.scaling_child is not None:
        scaling_child(args)
    elif args.scaling:
        scaling(args)
    else:
        reference(args)


if __name__ == "__main__":
    main()
