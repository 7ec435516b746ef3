#!/usr/bin/env python
"""adem and LIGGGHTS on the reference slab alone and beside busy processes (issue 18).

    python benchmarks/bench_load.py                  # 1 busy process, 3 rounds, 2000 steps
    python benchmarks/bench_load.py --busy 2 --repeat 5 --steps 1000

A busy process is a Python ``while True`` loop, standing for the editor, browser, second
run or Dask worker that shares a researcher's cores.  Every round times each engine once
alone and once beside ``--busy`` such processes (started half a second before the timing
and killed after it), engines and states taking turns in an order that flips every round.
adem runs as in bench_throughput.py (``Simulation(..., threads=T)``, a 100-step warm-up,
``sim.run(steps)``; its thread count may drop while the cores are shared, and the steps it
ran on each count are reported); LIGGGHTS runs the shipped input (its bonds held)
(bench_throughput.peer_inputs, ``mpirun -np RANKS``), timed by its own Loop time.

It prints, per engine, the best and median grain-steps/s alone and loaded and the ratio
loaded / alone (of the best runs, and the median of the rounds' ratios), and adem's lead
over LIGGGHTS alone and loaded.  Results go to benchmarks/out/load.json.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import bench_throughput as bt  # noqa: E402  (imports adem first: NUMBA_THREADING_LAYER=omp)

import adem  # noqa: E402

PEER = "LIGGGHTS"


def start_busy(n: int) -> list:
    """``n`` busy processes (Python ``while True`` loops), given half a second to be scheduled."""
    procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
    if procs:
        time.sleep(0.5)
    return procs


def stop_busy(procs: list) -> None:
    for p in procs:
        p.kill()
    for p in procs:
        p.wait()


def _cpu_seconds() -> tuple:
    """(wall, busy CPU seconds of all CPUs from /proc/stat, CPU seconds of this process and
    of its finished children)."""
    with open("/proc/stat") as fh:
        v = fh.readline().split()
    busy = sum(int(v[k]) for k in (1, 2, 3, 6, 7, 8)) / os.sysconf("SC_CLK_TCK")
    mine, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.monotonic(), busy, mine.ru_utime + mine.ru_stime + kids.ru_utime + kids.ru_stime


def timed(engine: str, busy: int, args, state, material, peer) -> dict:
    """One timing of ``engine`` beside ``busy`` busy processes, with the cores that other
    tenants of the machine kept busy meanwhile (all busy CPU time less this process's, the
    engine's and the busy processes')."""
    if args.wait_quiet > 0:
        bt.wait_quiet(args.wait_quiet)
    t0 = _cpu_seconds()
    procs = start_busy(busy)
    try:
        if engine == "adem":
            r = bt.time_ours(state, material, args.threads, args.steps, args.warmup)
        else:
            name, exe, infile, data = peer
            r = bt.time_peer(name, exe, infile, data, args.steps, args.ranks, len(state), Path(args.out).resolve(),
                             args.peer_timeout)
    finally:
        stop_busy(procs)
    t1 = _cpu_seconds()
    r["busy_processes"] = busy
    r["other_tenants_cores"] = max(0.0, (t1[1] - t0[1] - (t1[2] - t0[2])) / (t1[0] - t0[0]))
    return r


QUIET = 0.15  # a timing is "quiet" if the machine's other tenants kept fewer cores than this busy


def _rate(r: dict, quiet: bool = False) -> float | None:
    if not r.get("ok", True) or (quiet and r.get("other_tenants_cores", 0.0) >= QUIET):
        return None
    return r.get("grain_steps_per_s")


def _paired(xs: list, ys: list, quiet: bool) -> dict | None:
    """x/y for the rounds where both timings count: of the best runs, and the rounds' median."""
    pairs = [(_rate(a, quiet), _rate(b, quiet)) for a, b in zip(xs, ys)]
    pairs = [(a, b) for a, b in pairs if a and b]
    if not pairs:
        return None
    return {"of_best": max(a for a, _ in pairs) / max(b for _, b in pairs),
            "median_of_rounds": statistics.median(a / b for a, b in pairs), "rounds": [a / b for a, b in pairs]}


def summarise(runs: dict, busy: int) -> dict:
    """Best and median rates per (engine, state), the loaded/alone ratios and adem's lead,
    from every round and from the quiet ones only (no other tenant busy during either timing)."""
    out: dict = {"rates": {}}
    for (engine, n), rs in runs.items():
        rates = [x for x in map(_rate, rs) if x]
        if rates:
            out["rates"][f"{engine}, {n} busy"] = {"best": max(rates), "median": statistics.median(rates),
                                                   "all": rates,
                                                   "other_tenants_cores": [r.get("other_tenants_cores") for r in rs]}
    for quiet in (False, True):
        key = "quiet_rounds" if quiet else "all_rounds"
        out[key] = {"ratio_loaded_over_alone": {}, "lead_over_liggghts": {}}
        for engine in ("adem", PEER):
            v = _paired(runs.get((engine, busy), []), runs.get((engine, 0), []), quiet)
            if v:
                out[key]["ratio_loaded_over_alone"][engine] = v
        for n in (0, busy):
            v = _paired(runs.get(("adem", n), []), runs.get((PEER, n), []), quiet)
            if v:
                out[key]["lead_over_liggghts"][f"{n} busy"] = v
    return out


def _print_ratios(block: dict) -> None:
    def fmt(v):
        return (f"{v['of_best']:.2f} (best runs), {v['median_of_rounds']:.2f} (median of rounds: "
                + " ".join(f"{x:.2f}" for x in v["rounds"]) + ")")
    for engine, v in block["ratio_loaded_over_alone"].items():
        print(f"    {engine}: loaded / alone {fmt(v)}")
    for label, v in block["lead_over_liggghts"].items():
        print(f"    adem / LIGGGHTS, {label}: {fmt(v)}")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--busy", type=int, default=1, help="busy processes beside the loaded runs (default 1)")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=3, help="rounds (default 3)")
    ap.add_argument("--threads", type=int, default=bt.n_cores(), help="adem threads (default: the cores)")
    ap.add_argument("--ranks", type=int, default=None, help="LIGGGHTS MPI ranks (default: --threads)")
    ap.add_argument("--warmup", type=int, default=100)
    ap.add_argument("--wait-quiet", type=float, default=30.0,
                    help="before each timing, wait up to this many seconds for the other load to go (default 30)")
    ap.add_argument("--skip-peers", action="store_true", help="time adem only")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--peers-dir", default=None)
    ap.add_argument("--peer-timeout", type=float, default=3600.0)
    ap.add_argument("--out", default=str(HERE / "out"))
    args = ap.parse_args(argv)
    args.ranks = args.ranks or args.threads
    material = adem.Material.silica()
    outdir = Path(args.out)
    outdir.mkdir(parents=True, exist_ok=True)

    bt.log("building the reference slab ...")
    state, info = bt.build_slab(seed=args.seed, material=material)
    engines = ["adem"]
    peer = None
    if not args.skip_peers:
        bt.ensure_peer_codes()
        write, _ = bt.lammps_writer()
        data = outdir / "slab_granular.data"
        write(bt.sort_spatially(state, 2.0 * material.radius), data, style="granular")
        peers_dir = bt.find_peers_dir(args.peers_dir)
        name, exe, infile, _ = next(p for p in bt.peer_inputs(peers_dir, outdir, material) if p[0] == PEER)
        peer = (name, exe, infile, data.resolve())
        engines.append(PEER)

    runs: dict = {}
    order = [(e, n) for n in (0, args.busy) for e in engines]
    for rnd in range(args.repeat):
        for engine, n in (order if rnd % 2 == 0 else order[::-1]):
            bt.log(f"round {rnd + 1}/{args.repeat}: {engine}, {n} busy process(es)")
            r = timed(engine, n, args, state, material, peer)
            runs.setdefault((engine, n), []).append(r)
            rate = _rate(r)
            extra = f", threads used {r['thread_steps']}" if r.get("thread_steps") else ""
            extra += f"; other tenants kept {r['other_tenants_cores']:.2f} cores busy"
            bt.log(f"  {rate:.3e} grain-steps/s{extra}" if rate else "  FAILED")

    s = summarise(runs, args.busy)
    print()
    print(f"Reference slab, {len(state)} atoms, {args.steps} steps; adem {args.threads} threads (at most), "
          f"LIGGGHTS {args.ranks} ranks; {args.repeat} rounds; loaded = beside {args.busy} busy process(es)")
    print(f"{'engine, state':<34}{'best':>12}{'median':>12}   all rounds (other tenants' busy cores)")
    for label, v in s["rates"].items():
        print(f"{label:<34}{v['best']:>12.3e}{v['median']:>12.3e}   "
              + " ".join(f"{x:.2e} ({o:.2f})" for x, o in zip(v["all"], v["other_tenants_cores"])))
    print("  every round:")
    _print_ratios(s["all_rounds"])
    print(f"  quiet rounds only (other tenants below {QUIET} cores during both timings):")
    _print_ratios(s["quiet_rounds"])
    threads = [r.get("thread_steps") for r in runs.get(("adem", args.busy), [])]
    print(f"  adem's steps per thread count, loaded: {threads}")
    out = {"mode": "load", "date": time.strftime("%Y-%m-%d %H:%M:%S"), "machine": bt.machine_info(args.threads),
           "configuration": info, "steps": args.steps, "busy": args.busy, "repeat": args.repeat,
           "ranks": args.ranks, "summary": s, "command": " ".join([sys.executable] + sys.argv),
           "runs": {f"{e}, {n} busy": rs for (e, n), rs in runs.items()}}
    path = outdir / "load.json"
    path.write_text(json.dumps(out, indent=2, default=str))
    bt.log(f"wrote {path}")


if __name__ == "__main__":
    main()
