"""Does the compaction converge in Δt at fixed physical damping, with each friction update?

Runs the wall impact of a small slab (default 80R × 12R × 12R, 550 grains, φ = 0.2,
0.3 m/s, 100 µs) with the explicit friction update at Δt = 25 and 12.5 ps (the converged
reference) and the limited one at 50, 40, 33, 30, 25 and 12.5 ps, plus two more seeds at the
default 25 ps for the seed-to-seed scatter, and prints Z/Z0, ⟨φ⟩, φ(0), a (and their
deviation from the reference), the final kinetic energy and the wave-front arrival
times.  The damping constants are fixed physical inputs (Material.damping_time_step =
50 ps), so only the numerics change with Δt.  About 50 min on one core.

    .venv/bin/python benchmarks/bench_friction_convergence.py [--time 1e-4] [--length 80] [--width 12]
    .venv/bin/python benchmarks/bench_friction_convergence.py --cases explicit:12.5:1,limited:25:1
"""
from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from adem.experiments import impact
from adem.io.config import resolve_config


def one_run(length, width, seed, velocity, dt, friction, sim_time, observe_every_s=1e-6):
    config = resolve_config({"aggregate": {"length": length, "width": width, "filling": 0.2, "seed": seed},
                             "impact": {"velocity": velocity},
                             "run": {"dt": dt, "friction": friction, "threads": 1}})
    sim = impact.build_simulation(config)
    initial = sim.state.copy()
    rows = []
    every = int(round(observe_every_s / dt))
    sim.attach(lambda s: rows.append(impact.observe(s, config)), every=every)
    rows.append(impact.observe(sim, config))
    t0 = time.perf_counter()
    sim.run(int(round(sim_time / dt)))
    wall = time.perf_counter() - t0
    series = {k: np.array([r[k] for r in rows]) for k in rows[0]}
    res = impact.measure(initial, sim.state, series, config)
    fit = res["profile_fit"]
    return {"friction": friction, "dt": dt, "seed": seed, "length_ratio": res["length_ratio"],
            "filling_final": res["filling_final"], "phi_wall": fit.get("phi_wall"), "slope_a": fit.get("slope_a"),
            "kinetic_fraction": res["energy"]["final_kinetic_fraction"], "kinetic_plateau": res["kinetic_plateau"],
            "front_times": series["time"].tolist(), "fronts": series["wave_front"].tolist(),
            "kinetic": (series["kinetic_translational"] + series["kinetic_rotational"]).tolist(),
            "impact_energy": res["energy"]["impact_energy"],
            "wall_seconds": wall, "grains": len(sim.state)}


def arrival_difference(run, ref):
    """Largest and mean relative difference of the times at which the wave front first
    reached each slice, against ``ref`` (to the sampling interval, --observe)."""
    def arrivals(r):
        t, f = np.array(r["front_times"]), np.array(r["fronts"])
        return {z: t[np.argmax(f >= z)] for z in np.unique(f[np.isfinite(f)])}

    mine, theirs = arrivals(run), arrivals(ref)
    d = [abs(mine[z] - theirs[z]) / theirs[z] for z in theirs if z in mine and theirs[z] > 0]
    return f"max {max(d):.3f}, mean {np.mean(d):.3f} over {len(d)} slices" if d else "none"


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--time", type=float, default=1e-4, help="simulated time per run [s]")
    p.add_argument("--length", type=float, default=80)
    p.add_argument("--width", type=float, default=12)
    p.add_argument("--velocity", type=float, default=0.3)
    p.add_argument("--observe", type=float, default=2e-7, help="time between wave-front samples [s]")
    p.add_argument("--cases", default=None,
                   help="only these runs, e.g. 'explicit:12.5:1,limited:25:1' (update:Δt in ps:seed); "
                        "the first is the reference")
    p.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "out", "friction_convergence.json"))
    a = p.parse_args(argv)
    runs = []
    cases = [("explicit", dt, 1) for dt in (1.25e-11, 2.5e-11)]
    cases += [("limited", dt, 1) for dt in (5e-11, 4e-11, 3.333e-11, 3e-11, 2.5e-11, 1.25e-11)]
    cases += [("limited", 2.5e-11, s) for s in (2, 3)]
    if a.cases:
        cases = [(f, float(ps) * 1e-12, int(seed)) for f, ps, seed in (c.split(":") for c in a.cases.split(","))]
    keys = ("length_ratio", "filling_final", "phi_wall", "slope_a")
    for friction, dt, seed in cases:
        r = one_run(a.length, a.width, seed, a.velocity, dt, friction, a.time, a.observe)
        runs.append(r)
        ref = runs[0]
        dev = "  ".join(f"{k}{100 * (r[k] / ref[k] - 1):+.2f}%" for k in keys)
        print(f"{friction:8s} dt={dt * 1e12:5.1f} ps seed={seed}  Z/Z0={r['length_ratio']:.5f}  "
              f"<phi>={r['filling_final']:.5f}  phi(0)={r['phi_wall']:.4f}  a={r['slope_a']:.3e}  "
              f"K/E0={r['kinetic_fraction']:.2e}  plateau={r['kinetic_plateau']}  ({r['wall_seconds']:.0f} s)\n"
              f"    vs {ref['friction']} {ref['dt'] * 1e12:.1f} ps seed {ref['seed']}: {dev}  "
              f"front arrival times: {arrival_difference(r, ref)}",
              flush=True)
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    with open(a.out, "w") as fh:
        json.dump(runs, fh, indent=1)
    print(f"written {a.out}")


if __name__ == "__main__":
    main()
