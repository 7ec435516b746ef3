"""Cost per grain-step of the two contact laws on the same body, timed alternately in one
process (issue 27 item 8).

    python benchmarks/bench_contact_laws.py                       # reference slab, 2 threads
    python benchmarks/bench_contact_laws.py --width 30 --length 60 --steps 200 --rounds 3

The body is bench_throughput's reference slab (a porous slab above a grain wall, moving at
0.2 m/s towards it), built once.  Each round runs the seed's law (dmt + viscous) and the
JKR + Wada law (jkr + wada) for ``--steps`` steps each after ``--warmup`` steps, in that
order, on ``--threads`` threads (ADEM_ADAPT_THREADS=0 is set: exactly those threads), at
the same dt (so that both pay the same neighbour rebuilds per step); the kernels of both
laws are compiled (or loaded from the cache) before the first round.  Both laws run with the
same work chunks (``--chunks seed``, the default: the count the CPU engine picks for the seed
law's slab, CpuEngine.set_chunks): the engine picks the count from a threshold on the pair
list's halos, which the two slabs straddle (16 chunks for the seed's, 8 for JKR's), and
that engine choice, not the law, would then be part of the ratio.  ``--chunks own`` lets
each law's engine pick its own.  Reported: the median
over the rounds of the wall-clock time per grain-step [ns] of each law, and the median of
the per-round ratio jkr/dmt (the target is ≤ TARGET = 1.5), with its quartiles and the
share of the rounds at or below the target (on a shared host single rounds scatter by
tens of per cent, hence the default 15 rounds), and the ratio of the two laws' fastest
rounds (``ratio_of_minima``: other processes only ever add time, so each law's fastest
round is the least disturbed); beside it the same ratio of the CPU time
the process used (time.process_time, all its threads: less disturbed than the wall clock
when other processes share the cores, but it counts the threads' spinning at barriers).  Each
law runs its own slab, grown from the same seed with the bonds at that law's rest overlap
(δ_eq for dmt + viscous, δ_0 = a0²/(3R*) for jkr + wada), so that both hold the same
bonds (the contact counts are reported).

Each round then runs both laws once more at their own default Δt (the law module's
DEFAULT_DT: 25 ps for dmt + viscous, 50 ps for jkr + wada, each chosen by convergence) and
reports their simulated time per wall-clock second [ns/s] = steps × Δt / seconds (median
over the rounds), the number that says how far a run of either law gets in an hour.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("ADEM_ADAPT_THREADS", "0")
sys.path.insert(0, str(Path(__file__).resolve().parent))

import adem  # noqa: E402
import bench_throughput  # noqa: E402

LAWS = {"dmt+viscous": adem.Contact(), "jkr+wada": adem.Contact("jkr", "wada")}
TARGET = 1.5  # the most jkr + wada may cost per grain-step against dmt + viscous (issue 27)


def time_law(state, material, contact, threads, steps, warmup, dt, chunks=None) -> dict:
    """One timed run of ``steps`` steps after ``warmup`` ones; ``chunks``: the work chunks'
    count (None: the engine's own)."""
    sim = adem.Simulation(state.copy(), material=material, dt=dt, threads=threads, contact=contact)
    sim.run(warmup)
    if chunks is not None:
        sim.engine.set_chunks(chunks)
    t0, c0 = time.perf_counter(), time.process_time()
    sim.run(steps)
    seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"ns_per_grain_step": 1e9 * seconds / (steps * len(sim.state)),
            "cpu_ns_per_grain_step": 1e9 * cpu / (steps * len(sim.state)), "contacts": sim.observables()["contacts"],
            "rebuilds": sim.rebuilds, "dt": dt, "simulated_ns_per_wall_s": 1e9 * steps * dt / seconds,
            "chunks": sim.engine.n_chunks}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--width", type=float, default=bench_throughput.WIDTH)
    ap.add_argument("--length", type=float, default=bench_throughput.LENGTH)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--warmup", type=int, default=50)
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--dt", type=float, default=bench_throughput.DT)
    ap.add_argument("--chunks", choices=("seed", "own"), default="seed",
                    help="seed: both laws with the seed law's work chunks; own: each law's engine picks")
    args = ap.parse_args(argv)
    states = {name: bench_throughput.build_slab(width=args.width, length=args.length, contact=contact)[0]
              for name, contact in LAWS.items()}
    state = states["dmt+viscous"]
    material = adem.Material.silica()
    own = {name: time_law(states[name], material, contact, args.threads, 2, 0, args.dt)["chunks"]
           for name, contact in LAWS.items()}  # compile (or load) both laws' kernels first
    chunks = own["dmt+viscous"] if args.chunks == "seed" else None
    rounds = []
    for _ in range(args.rounds):
        rounds.append({name: time_law(states[name], material, contact, args.threads, args.steps, args.warmup,
                                      args.dt, chunks) for name, contact in LAWS.items()})
        rounds[-1].update({f"{name}@default_dt": time_law(states[name], material, contact, args.threads,
                                                          args.steps, args.warmup, contact.module().DEFAULT_DT, chunks)
                           for name, contact in LAWS.items()})
        print(json.dumps(rounds[-1]), flush=True)
    out = {"grains": len(state), "threads": args.threads, "steps": args.steps, "dt": args.dt, "rounds": rounds,
           "load_average": os.getloadavg()[0], "chunks": args.chunks, "own_chunks": own}
    for name, contact in LAWS.items():
        out[f"{name}_ns_per_grain_step"] = statistics.median(r[name]["ns_per_grain_step"] for r in rounds)
        out[f"{name}_default_dt"] = contact.module().DEFAULT_DT
        out[f"{name}_simulated_ns_per_wall_s"] = statistics.median(r[f"{name}@default_dt"]["simulated_ns_per_wall_s"]
                                                                   for r in rounds)
    ratios = [r["jkr+wada"]["ns_per_grain_step"] / r["dmt+viscous"]["ns_per_grain_step"] for r in rounds]
    out["ratio_jkr_over_dmt"] = statistics.median(ratios)
    out["ratio_quartiles"] = statistics.quantiles(ratios, n=4) if len(ratios) > 1 else ratios * 3
    out["share_of_rounds_within_target"] = sum(r <= TARGET for r in ratios) / len(ratios)
    out["ratio_of_minima"] = (min(r["jkr+wada"]["ns_per_grain_step"] for r in rounds)
                              / min(r["dmt+viscous"]["ns_per_grain_step"] for r in rounds))
    out["cpu_ratio_jkr_over_dmt"] = statistics.median(r["jkr+wada"]["cpu_ns_per_grain_step"] / r["dmt+viscous"]
                                                      ["cpu_ns_per_grain_step"] for r in rounds)
    print(json.dumps({k: v for k, v in out.items() if k != "rounds"}, indent=1))
    return out


if __name__ == "__main__":
    main()
