#!/usr/bin/env python
"""A 2 × 1e4-grain collision at 10 m/s until its outcome is final, and the engine's
grain-steps/s in it against a wall impact's (periodic x, y) on the same cores.

    python benchmarks/bench_collision.py --threads 2 --out results/collision

Two porous spheres of radius 32.2 R at ⟨φ⟩ 0.30 (about 1e4 grains each), B = 0.5, run in
memory through the collision scenario (``adem.experiments.runs.simulate``) until its stop
condition (fragments unchanged for one crossing time; examples/collision-quick.toml has
the keys) or ``--max-time``.  Before and after it, the reference slab of bench_throughput.py
(3e4 grains, periodic x, y) runs ``--impact-steps`` steps on the same threads: the two
impact rates bracket the machine's load during the collision.  Then the two bodies at
t = 0 run alternately in their open box and in a periodic one (boundary_rates): the cost of
the open boundaries alone (``--only-boundaries``: that alone).  Prints a table and writes
``collision.json``.  Timings are for this machine as it was; compare ratios from one run.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

# the thread counts asked for, even if other processes use the cores (engine/cpu/engine.CoreShare)
os.environ.setdefault("ADEM_ADAPT_THREADS", "0")

import adem  # noqa: E402
from adem.experiments import runs  # noqa: E402
from adem.io.config import resolve_config  # noqa: E402
from bench_throughput import DT, build_slab, log  # noqa: E402


def collision_config(radius: float, velocity: float, impact_parameter: float, threads: int, max_time: float) -> dict:
    body = {"shape": "sphere", "radius": radius, "filling": 0.30}
    return resolve_config({"scenario": {"kind": "collision"}, "target": dict(body), "projectile": dict(body),
                           "collision": {"velocity": velocity, "impact_parameter": impact_parameter, "seed": 1},
                           "run": {"dt": 2.5e-11, "max_time": max_time, "observe_every": 2000,
                                   "threads": threads}}, source="bench_collision")


def impact_rate(state, threads: int, steps: int) -> dict:
    sim = adem.Simulation(state.copy(), dt=DT, threads=threads)
    sim.run(200)
    t0 = time.perf_counter()
    sim.run(steps, check_every=10 * steps)
    wall = time.perf_counter() - t0
    return {"grains": len(sim.state), "steps": steps, "seconds": wall, "grain_steps_per_s": len(sim.state) * steps / wall}


def boundary_rates(config: dict, threads: int, steps: int, rounds: int = 3) -> dict:
    """The cost of open boundaries alone: the collision's two bodies at t = 0 (before they
    touch) in their fully open box and, the same grains, in a box periodic in x, y and z
    that clears them by 8 R, run ``steps`` steps each, the two alternated ``rounds`` times
    (best of each).  Same grains, same pairs: only the boundary handling differs."""
    from adem.experiments import collision

    open_state = collision.build_simulation(config).state
    x = open_state.positions
    margin = 8.0 * float(open_state.radii.max())
    low = x.min(axis=0) - margin
    lengths = x.max(axis=0) + margin - low
    periodic = adem.State(x - low, open_state.radii, adem.Box(*lengths, periodic=(True, True, True)),
                          velocities=open_state.velocities, densities=open_state.densities)
    sims = {name: adem.Simulation(state.copy(), dt=config["run"]["dt"], threads=threads)
            for name, state in (("open", open_state), ("periodic", periodic))}
    best = {name: float("inf") for name in sims}
    for sim in sims.values():
        sim.run(100)
    for _ in range(rounds):
        for name, sim in sims.items():
            t0 = time.perf_counter()
            sim.run(steps, check_every=10 * steps)
            best[name] = min(best[name], time.perf_counter() - t0)
    rates = {name: len(sims[name].state) * steps / best[name] for name in sims}
    return {"grains": len(open_state), "steps": steps, "rounds": rounds, "seconds": best,
            "grain_steps_per_s": rates, "open_over_periodic": rates["open"] / rates["periodic"]}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--radius", type=float, default=32.2, help="sphere radius in grain radii (32.2: ≈ 1e4 grains)")
    p.add_argument("--velocity", type=float, default=10.0, help="m/s")
    p.add_argument("--impact-parameter", type=float, default=0.5)
    p.add_argument("--max-time", type=float, default=1e-4, help="s, a cap")
    p.add_argument("--impact-steps", type=int, default=2000)
    p.add_argument("--boundary-steps", type=int, default=1000,
                   help="steps of each run of the open-against-periodic comparison (0: skip it)")
    p.add_argument("--out", default="results/collision")
    p.add_argument("--only-boundaries", action="store_true", help="the open-against-periodic comparison alone")
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    config = collision_config(args.radius, args.velocity, args.impact_parameter, args.threads, args.max_time)
    if args.only_boundaries:
        rows = {"boundaries": boundary_rates(config, args.threads, args.boundary_steps), "threads": args.threads,
                "command": " ".join([sys.executable] + sys.argv)}
        (out / "boundaries.json").write_text(json.dumps(rows, indent=2))
        b = rows["boundaries"]
        print(f"{b['grains']} grains, open / periodic box: {b['open_over_periodic']:.3f} "
              f"({b['grain_steps_per_s']['open']:.3e} / {b['grain_steps_per_s']['periodic']:.3e} grain-steps/s)")
        return 0
    slab, _ = build_slab()
    log(f"wall impact, {len(slab)} grains, {args.threads} threads (before)")
    before = impact_rate(slab, args.threads, args.impact_steps)
    log(f"collision of two spheres of {args.radius:g} R at {args.velocity:g} m/s, B = {args.impact_parameter:g}")
    t0 = time.perf_counter()
    sim, series, results = runs.simulate(config)
    wall = time.perf_counter() - t0
    collision = {"grains": len(sim.state), "steps": sim.step, "simulated_time": sim.time, "seconds": wall,
                 "grain_steps_per_s": len(sim.state) * sim.step / wall, "outcome": results.get("outcome"),
                 "stopped_on_its_condition": sim.time < args.max_time * (1 - 1e-9), "n_fragments": results.get("n_fragments"),
                 "largest_fraction": results.get("largest_fraction"),
                 "budget_error": results.get("energy", {}).get("budget_error")}
    log(f"wall impact, {len(slab)} grains, {args.threads} threads (after)")
    after = impact_rate(slab, args.threads, args.impact_steps)
    boundaries = None
    if args.boundary_steps > 0:
        log("the two bodies at t = 0: open box against periodic box, alternated")
        boundaries = boundary_rates(config, args.threads, args.boundary_steps)
    rows = {"impact_before": before, "collision": collision, "impact_after": after, "boundaries": boundaries,
            "collision_over_impact": collision["grain_steps_per_s"] / (0.5 * (before["grain_steps_per_s"]
                                                                             + after["grain_steps_per_s"])),
            "threads": args.threads, "command": " ".join([sys.executable] + sys.argv)}
    (out / "collision.json").write_text(json.dumps(rows, indent=2, default=str))
    print(f"\n{'run':<28}{'grains':>8}{'steps':>10}{'seconds':>10}{'grain-steps/s':>16}")
    for name in ("impact_before", "collision", "impact_after"):
        r = rows[name]
        print(f"{name:<28}{r['grains']:>8}{r['steps']:>10}{r['seconds']:>10.1f}{r['grain_steps_per_s']:>16.3e}")
    if boundaries is not None:
        print(f"same bodies, open / periodic box: {boundaries['open_over_periodic']:.3f} "
              f"({boundaries['grain_steps_per_s']['open']:.3e} / {boundaries['grain_steps_per_s']['periodic']:.3e} "
              f"grain-steps/s)")
    print(f"collision: {collision['outcome']} (stopped on its condition: "
          f"{collision['stopped_on_its_condition']}) after "
          f"{collision['simulated_time'] * 1e6:.2f} µs, {collision['n_fragments']} fragments; "
          f"grain-steps/s against the impact's mean: {rows['collision_over_impact']:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
