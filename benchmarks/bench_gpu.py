#!/usr/bin/env python
"""Throughput of the CUDA backend on one GPU, and of the CPU backend on the same machine.

    python benchmarks/bench_gpu.py --out results/gpu --seconds 60   # one GPU: 60 s timed, + builds, compiling
    NUMBA_ENABLE_CUDASIM=1 python benchmarks/bench_gpu.py --smoke --seconds 2 --out /tmp/gpu   # the script, no GPU

Prints a table and writes ``gpu.json``:
- grain-steps/s of single bodies of ≈ 3e4, 3e5 and 3e6 grains: the reference slab of
  bench_throughput.py (250R × 50R × 50R, φ 0.2, a square grain wall, 0.2 m/s), scaled in
  width by tiling it 1 × 1, 3 × 3 and 10 × 10 times in x and y (3.3e4, 3.0e5, 3.3e6 grains;
  the slab is periodic, so the copies join seamlessly), and of an ensemble of 33 × 3e4
  (33 slabs of different seeds in one adem.Ensemble: 1.005e6 grains); each single body
  both with a batch of steps in one launch and with three launches a step; and of one slab
  of ≈ 1e6 grains grown as one body, √33 × 50R wide (not tiled: its grains start in
  growth order, which the engine's reordering by cell has to undo; ``--no-built`` skips it);
- steps/s of the single 3e4-grain body (what sets the time of one full-size run);
- the same 3e4 body on the CPU backend with 1, 2, 4, 8 and 16 threads;
- a correctness line: 1000 steps of a 2000-grain body on the GPU against the CPU backend
  (largest relative difference of positions, velocities, spins and energies; 1e-10 passes).
Each timing runs a warm-up (compilation, first rebuilds), then steps sized to its share of
``--seconds`` (the whole script's time budget, building and compiling aside); the GPU is
synchronised by the engine's status read at the end of every batch and by handing the
state back.  Each CUDA row also prints what the engine counted over its timed run
(CudaEngine.stats): kernel launches and kernel arguments per step, the bytes copied
to the host and to the device per run call (one call: the chunk between two observer or
check calls), per neighbour-list build its launches and bytes each way, and (single
bodies) the wall time of one rebuild on its own (5 after a warm one, synchronised).  Output is flushed line by line, so a run cut short still shows its rows.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

# the thread counts asked for, even if other processes use the cores (engine/cpu/engine.CoreShare)
os.environ.setdefault("ADEM_ADAPT_THREADS", "0")

import adem  # noqa: E402
from bench_throughput import DT, build_slab, log  # noqa: E402

THREADS = (1, 2, 4, 8, 16)


def tiled(state: adem.State, copies: int) -> adem.State:
    """``state`` repeated copies × copies times across its periodic box (x, y)."""
    box = state.box
    parts = []
    for i in range(copies):
        for j in range(copies):
            s = state.copy()
            s.positions[:, 0] += i * box.lx
            s.positions[:, 1] += j * box.ly
            parts.append(s)
    big = adem.Box(copies * box.lx, copies * box.ly)
    return adem.State(np.concatenate([p.positions for p in parts]), np.concatenate([p.radii for p in parts]), big,
                      velocities=np.concatenate([p.velocities for p in parts]),
                      densities=np.concatenate([p.densities for p in parts]),
                      immobile=np.concatenate([p.immobile for p in parts]))


def _timed(run, n_grains: int, seconds: float, warmup: int, min_steps: int, engine=None) -> dict:
    """run(steps) after a warm-up, with steps sized from the warm-up's rate; with a CUDA
    ``engine``, its launches and arguments per step and bytes copied in the timed call."""
    t0 = time.perf_counter()
    run(warmup)
    t_warm = time.perf_counter() - t0
    t0 = time.perf_counter()
    run(warmup)
    rate = warmup / max(time.perf_counter() - t0, 1e-9)
    steps = max(min_steps, int(rate * seconds))
    before = dict(engine.stats) if engine is not None else {}
    t0 = time.perf_counter()
    run(steps)
    wall = time.perf_counter() - t0
    out = {"grains": n_grains, "steps": steps, "seconds": wall, "warmup_seconds": t_warm,
           "steps_per_s": steps / wall, "grain_steps_per_s": n_grains * steps / wall}
    if engine is not None:
        delta = {key: value - before.get(key, 0) for key, value in engine.stats.items()}
        rebuilds = delta.get("rebuilds", 0)
        out.update(launches_per_step=delta.get("launches", 0) / steps,
                   arguments_per_step=delta.get("arguments", 0) / steps,
                   bytes_to_host_per_call=delta.get("bytes to host", 0),
                   bytes_to_device_per_call=delta.get("bytes to device", 0),
                   rebuilds_in_timed_call=rebuilds,
                   bytes_to_host_per_rebuild=delta.get("rebuild bytes to host", 0) / max(rebuilds, 1),
                   bytes_to_device_per_rebuild=delta.get("rebuild bytes to device", 0) / max(rebuilds, 1),
                   launches_per_rebuild=delta.get("rebuild launches", 0) / max(rebuilds, 1))
    return out


def traffic(r: dict) -> str:
    """The engine's counts of a timed row, in words."""
    if "launches_per_step" not in r:
        return ""
    line = (f"  {r['launches_per_step']:.3g} launches and {r['arguments_per_step']:.3g} kernel arguments a step; "
            f"{r['bytes_to_host_per_call']} B to the host, {r['bytes_to_device_per_call']} B to the device in the "
            f"timed call of {r['steps']} steps ({r['rebuilds_in_timed_call']} neighbour-list builds")
    if r["rebuilds_in_timed_call"]:
        line += (f", each {r['launches_per_rebuild']:.3g} launches, {r['bytes_to_host_per_rebuild']:.3g} B to the "
                 f"host and {r['bytes_to_device_per_rebuild']:.3g} B to the device")
    line += ")"
    if "rebuild_seconds" in r:
        line += (f"; a rebuild alone {r['rebuild_seconds'] * 1e3:.3g} ms, {r['rebuild_launches']:.3g} launches, "
                 f"{r['rebuild_bytes_to_host']:.3g} B to the host, {r['rebuild_bytes_to_device']:.3g} B to the device")
    return line


def time_single(state: adem.State, backend: str, seconds: float, warmup: int, threads: int | None = None,
                persistent: bool = True) -> dict:
    """One body's rate; cuda with ``persistent`` a batch of steps in one launch
    (kernels.steps), else three launches a step."""
    kw = {"threads": threads} if backend == "cpu" else {}
    t0 = time.perf_counter()
    sim = adem.Simulation(state.copy(), dt=DT, backend=backend, **kw)
    setup = time.perf_counter() - t0
    engine = sim.engine if backend == "cuda" else None
    if engine is not None:
        engine.persistent = persistent
    out = _timed(lambda n: sim.run(n, check_every=10_000_000), len(sim.state), seconds, warmup, 2 * warmup, engine)
    out.update(backend=backend, threads=threads, setup_seconds=setup, rebuilds=sim.rebuilds)
    if engine is not None:
        out["persistent"] = bool(engine.persistent and engine._steps_shape() is not None)
        out.update(time_rebuilds(engine))
    return out


def time_rebuilds(engine, repeats: int = 5) -> dict:
    """One neighbour-list rebuild alone (CudaEngine.rebuild: close, wrap, grid, bin, sort,
    reorder, list, zero), the mean of ``repeats`` after a warm one, the device synchronised
    after them: its wall time [s], launches and bytes to the host and to the device."""
    from numba import cuda

    engine.rebuild()  # warm
    cuda.synchronize()
    before = dict(engine.stats)
    t0 = time.perf_counter()
    for _ in range(repeats):
        engine.rebuild()
    cuda.synchronize()
    seconds = (time.perf_counter() - t0) / repeats
    per = {key: (engine.stats[key] - before.get(key, 0)) / repeats for key in
           ("rebuild launches", "rebuild bytes to host", "rebuild bytes to device")}
    return {"rebuild_seconds": seconds, "rebuild_launches": per["rebuild launches"],
            "rebuild_bytes_to_host": per["rebuild bytes to host"],
            "rebuild_bytes_to_device": per["rebuild bytes to device"]}


def time_ensemble(states, seconds: float, warmup: int) -> dict:
    t0 = time.perf_counter()
    sims = [adem.Simulation(s.copy(), dt=DT, backend="cuda") for s in states]
    ensemble = adem.Ensemble(sims)
    setup = time.perf_counter() - t0
    n = sum(len(s.state) for s in sims)
    out = _timed(lambda k: ensemble.run(k, check_every=10_000_000), n, seconds, warmup, 2 * warmup,
                 sims[0].engine._shared)  # the members' one CudaEngine
    out.update(backend="cuda", members=len(sims), setup_seconds=setup)
    return out


def correctness(state: adem.State, steps: int) -> dict:
    """The largest relative differences between the backends after ``steps`` steps."""
    gpu = adem.Simulation(state.copy(), dt=DT, backend="cuda")
    cpu = adem.Simulation(state.copy(), dt=DT, backend="cpu")
    gpu.run(steps)
    cpu.run(steps)
    worst = {}
    for name in ("positions", "velocities", "angular_velocities"):
        a, b = getattr(gpu.state, name), getattr(cpu.state, name)
        worst[name] = float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))
    og, oc = gpu.observables(), cpu.observables()
    scale = max(abs(oc[k]) for k in ("kinetic", "elastic", "adhesive", "dissipated"))
    for key in ("kinetic", "elastic", "adhesive", "dissipated_normal", "dissipated_sliding", "dissipated_rolling",
                "dissipated_twisting"):
        worst[key] = abs(og[key] - oc[key]) / scale
    return {"grains": len(cpu.state), "steps": steps, "worst_relative": worst, "largest": max(worst.values()),
            "passed": max(worst.values()) < 1e-10, "contacts_cpu": oc["contacts"], "contacts_gpu": og["contacts"],
            "rebuilds": cpu.rebuilds}


def device_info() -> dict:
    from numba import cuda

    info = {"simulator": bool(os.environ.get("NUMBA_ENABLE_CUDASIM") == "1")}
    try:
        dev = cuda.get_current_device()
        info.update(name=str(dev.name.decode() if isinstance(dev.name, bytes) else dev.name),
                    compute_capability=list(dev.compute_capability))
    except Exception as exc:  # noqa: BLE001 - reported, not fatal
        info["error"] = f"{type(exc).__name__}: {exc}"
    return info


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default="results/gpu", help="folder for gpu.json")
    p.add_argument("--seconds", type=float, default=60.0,
                   help="time budget of all timed runs together [s] (about; building and compiling aside)")
    p.add_argument("--no-built", action="store_true",
                   help="leave out the built (not tiled) ≈ 1e6-grain slab (its build takes minutes on one core)")
    p.add_argument("--smoke", action="store_true",
                   help="tiny bodies and few steps: checks the script (e.g. on the CUDA simulator)")
    args = p.parse_args(argv)
    adem.engine.engine_class("cuda")  # a clear error now if the backend cannot run here
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    if args.smoke:
        width, length, copies, members, warmup, corr_steps = 8.0, 10.0, (1, 2), 2, 4, 20
        threads = (1, 2)
    else:
        width, length, copies, members, warmup, corr_steps = 50.0, 250.0, (1, 3, 10), 33, 200, 1000
        threads = tuple(t for t in THREADS if t <= os.cpu_count())
    built_width = width * math.sqrt(members)  # a slab of about members × the base's grains, grown as one
    share = args.seconds / (2 * len(copies) + 1 + (not args.no_built) + len(threads))  # per timed row
    log(f"building the reference slab {width:g}R × {width:g}R × {length:g}R and {members} seeds ...")
    base, info = build_slab(width=width, length=length, seed=1)
    rows = {"single": [], "cpu": []}
    for c in copies:
        state = tiled(base, c)
        for persistent in (True, False):
            how = "one launch a batch" if persistent else "three launches a step"
            log(f"cuda, single body of {len(state)} grains ({c} × {c} tiles), {how}")
            rows["single"].append(time_single(state, "cuda", share, warmup, persistent=persistent))
            log(f"  {rows['single'][-1]['grain_steps_per_s']:.3e} grain-steps/s, "
                f"{rows['single'][-1]['steps_per_s']:.3e} steps/s")
            log(traffic(rows["single"][-1]))
    if not args.no_built:
        t0 = time.perf_counter()
        big, big_info = build_slab(width=built_width, length=length, seed=1)
        log(f"cuda, built slab of {len(big)} grains ({built_width:.0f}R wide, grown as one body, not tiled; "
            f"built in {time.perf_counter() - t0:.0f} s)")
        rows["built"] = time_single(big, "cuda", share, warmup)
        rows["built"]["slab"] = big_info
        log(f"  {rows['built']['grain_steps_per_s']:.3e} grain-steps/s, {rows['built']['steps_per_s']:.3e} steps/s")
        log(traffic(rows["built"]))
        del big
    log(f"cuda, ensemble of {members} bodies")
    bodies = [build_slab(width=width, length=length, seed=s)[0] for s in range(1, members + 1)]
    rows["ensemble"] = time_ensemble(bodies, share, warmup)
    log(f"  {rows['ensemble']['grain_steps_per_s']:.3e} grain-steps/s ({rows['ensemble']['grains']} grains)")
    log(traffic(rows["ensemble"]))
    for t in threads:
        log(f"cpu, {len(base)} grains, {t} threads")
        rows["cpu"].append(time_single(base, "cpu", share, warmup, threads=t))
        log(f"  {rows['cpu'][-1]['grain_steps_per_s']:.3e} grain-steps/s")
    small, _ = build_slab(width=width / 2 if not args.smoke else width, length=length / 4 if not args.smoke
                          else length, seed=7)
    log(f"correctness: {corr_steps} steps of {len(small)} grains, cuda against cpu")
    rows["correctness"] = correctness(small, corr_steps)
    total = time.perf_counter() - t_start
    result = {"device": device_info(), "host": platform.node(), "cpu_count": os.cpu_count(), "dt": DT,
              "slab": info, "rows": rows, "seconds_total": total, "command": " ".join([sys.executable] + sys.argv)}
    (out_dir / "gpu.json").write_text(json.dumps(result, indent=2, default=str))

    print(f"\n{'what':<34}{'grains':>10}{'steps/s':>12}{'grain-steps/s':>16}")
    for r in rows["single"]:
        label = "cuda, single body" + (", persistent" if r["persistent"] else ", per kernel")
        print(f"{label:<34}{r['grains']:>10}{r['steps_per_s']:>12.4g}{r['grain_steps_per_s']:>16.4g}")
    if "built" in rows:
        r = rows["built"]
        print(f"{'cuda, built slab (not tiled)':<34}{r['grains']:>10}{r['steps_per_s']:>12.4g}"
              f"{r['grain_steps_per_s']:>16.4g}")
    e = rows["ensemble"]
    label = f"cuda, ensemble of {e['members']}"
    print(f"{label:<34}{e['grains']:>10}{e['steps_per_s']:>12.4g}{e['grain_steps_per_s']:>16.4g}")
    for r in rows["cpu"]:
        label = f"cpu, {r['threads']} threads"
        print(f"{label:<34}{r['grains']:>10}{r['steps_per_s']:>12.4g}{r['grain_steps_per_s']:>16.4g}")
    c = rows["correctness"]
    print(f"correctness: {c['steps']} steps of {c['grains']} grains, largest relative difference "
          f"{c['largest']:.2e} -> {'PASS' if c['passed'] else 'FAIL'} (1e-10)")
    first = max(rows["single"][:2], key=lambda r: r["steps_per_s"])  # the 3e4 body, the faster way
    print(f"one full-size run (4e7 steps) at {first['steps_per_s']:.4g} steps/s: "
          f"{4e7 / first['steps_per_s'] / 60:.1f} min; total {total:.0f} s; wrote {out_dir / 'gpu.json'}")
    return 0 if c["passed"] else 1


if __name__ == "__main__":
    sys.exit(main())
