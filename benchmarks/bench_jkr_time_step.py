"""The default time step of the JKR + Wada law, by convergence (issue 27 item 8).

    python benchmarks/bench_jkr_time_step.py                      # both cases, Δt = 400 … 12.5 ps
    python benchmarks/bench_jkr_time_step.py --case pair --dts 400e-12,200e-12,100e-12,50e-12

Material.silicate_seizinger() with WadaParameters.seizinger2012() (the 0.6 µm silicate of
Seizinger, Speith & Kley 2012; stiffest mode: the sliding spring, ω = 2.1e9 rad/s, so
Simulation refuses Δt above 0.24 ns), each case run at every Δt of ``--dts`` and compared
with the smallest Δt (the reference):

* ``pair``: two grains, no damping (T_vis = 0), meeting at 0.5 m/s (4.5 v_c) with impact
  parameter b = 0.5 (R_i + R_j) and spins of ±2e5 rad/s, so that the contact loads its
  sliding, rolling and twisting springs past yield; 200 ns (the contact lasts ≈ 30 ns).
  Observables: the relative speed of the centres after the collision (|v_j − v_i|, m/s),
  the kinetic energy of rotation left, the energy dissipated in the normal and the sliding
  channels, each as a fraction of the initial kinetic energy, and the energy budget error
  |E_total − E_0| / E_kin,0.
* ``aggregates``: two BPCA aggregates of ``--grains`` grains each (seeds 1 and 2, bonded
  at the JKR rest overlap δ_0), head-on at 1 m/s relative speed, T_vis = 1.25e-11 s (the
  examples' damping); 3 µs.  Observables: the mean coordination number Z = 2 contacts /
  grains at the end, the dissipated energy by channel and the budget error, as fractions
  of the initial kinetic energy.

The criterion (docs/model.md, "The JKR + Wada law", "Time step"): the largest Δt whose
observables differ from the reference by less than 1 % (speeds and Z relative, energies as
fractions of E_kin,0: 0.01) in both cases.  The budget error is reported beside them: it is
first order in Δt (the hysteresis' energy jumps are booked at the step that sees them,
jkr_wada's module docs), largest for the pair, where all of E_kin,0 passes through one
contact.  Prints one JSON line per run and a table of the deviations.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("ADEM_ADAPT_THREADS", "0")
sys.path.insert(0, str(Path(__file__).resolve().parent))
import adem  # noqa: E402
from adem.build import bpca_aggregate  # noqa: E402
from adem.model.material import WadaParameters  # noqa: E402

MATERIAL = adem.Material.silicate_seizinger()
DTS = (400e-12, 200e-12, 100e-12, 50e-12, 25e-12, 12.5e-12)


def contact(viscoelastic_time: float) -> adem.Contact:
    return adem.Contact("jkr", "wada", wada=WadaParameters.seizinger2012(viscoelastic_time=viscoelastic_time))


def pair_state() -> adem.State:
    r = MATERIAL.radius
    n, t = np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])
    b = 0.5
    c = np.full(3, 20 * r)
    along = 2 * r * np.sqrt(1 - b * b) + 1e-9   # 1 nm short of touching along the line of motion
    x = np.array([c - along / 2 * n - b * r * t, c + along / 2 * n + b * r * t])
    v = np.array([0.25 * n, -0.25 * n])
    w = np.array([[0.0, 2e5, 0.0], [0.0, -2e5, 1e5]])
    return adem.State(x, r, adem.Box(40 * r, 40 * r), velocities=v, angular_velocities=w, densities=MATERIAL.density)


def aggregates_state(grains: int, law: adem.Contact) -> adem.State:
    a = bpca_aggregate(grains, 1, material=MATERIAL, contact=law).state
    b = bpca_aggregate(grains, 2, material=MATERIAL, contact=law).state
    r = MATERIAL.radius
    xa = a.positions - a.positions.mean(axis=0)
    xb = b.positions - b.positions.mean(axis=0)
    # b above a along z, the closest grains 0.5 R apart (surface to surface)
    from scipy.spatial.distance import cdist
    shift = (xa[:, 2].max() - xb[:, 2].min()) + 2 * r
    while cdist(xa, xb + [0, 0, shift]).min() > 2.5 * r:
        shift -= 0.05 * r
    xb = xb + [0, 0, shift]
    x = np.vstack([xa, xb])
    x -= x.min(axis=0) - 10 * r
    box = adem.Box(None, None, periodic=(False, False, False))
    v = np.zeros_like(x)
    v[: len(xa), 2] = 0.5
    v[len(xa):, 2] = -0.5
    return adem.State(x, r, box, velocities=v, densities=MATERIAL.density)


def observe(sim, e0, k0) -> dict:
    obs = sim.observables()
    out = {f"dissipated_{c}": obs[f"dissipated_{c}"] / k0 for c in ("normal", "sliding", "rolling", "twisting")}
    out["budget_error"] = abs(obs["total_energy"] - e0) / k0
    return out


def run_case(case: str, dt: float, grains: int, threads: int) -> dict:
    law = contact(0.0 if case == "pair" else 1.25e-11)
    state = pair_state() if case == "pair" else aggregates_state(grains, law)
    sim = adem.Simulation(state, MATERIAL, dt, threads=threads, contact=law)
    obs0 = sim.observables()
    e0, k0 = obs0["total_energy"], obs0["kinetic"]
    duration = 200e-9 if case == "pair" else 3e-6
    t0 = time.perf_counter()
    sim.run(int(round(duration / dt)))
    out = {"case": case, "dt": dt, "seconds": time.perf_counter() - t0}
    out.update(observe(sim, e0, k0))
    v, w = sim.state.velocities, sim.state.angular_velocities
    if case == "pair":
        out["relative_speed"] = float(np.linalg.norm(v[1] - v[0]))
        out["rotation_energy"] = float(0.5 * np.sum(sim.state.moments_of_inertia * np.sum(w * w, axis=1))) / k0
    else:
        out["coordination"] = 2.0 * sim.observables()["contacts"] / len(sim.state)
    return out


def main(argv=None) -> list:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--case", choices=("pair", "aggregates", "both"), default="both")
    ap.add_argument("--dts", default=",".join(map(str, DTS)), help="time steps [s], comma separated")
    ap.add_argument("--grains", type=int, default=64, help="grains per aggregate")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    dts = sorted((float(x) for x in args.dts.split(",")), reverse=True)
    results = []
    for case in (("pair", "aggregates") if args.case == "both" else (args.case,)):
        rows = []
        for dt in dts:
            try:
                rows.append(run_case(case, dt, args.grains, args.threads))
            except ValueError as exc:  # refused by Simulation._check_time_step
                rows.append({"case": case, "dt": dt, "refused": str(exc)})
            print(json.dumps(rows[-1]), flush=True)
        ref = rows[-1]
        keys = [k for k in ref if k not in ("case", "dt", "seconds", "budget_error")]
        print(f"\n{case}: deviation from Δt = {ref['dt']:.3g} s (speeds, Z: relative; energies: of E_kin,0)")
        print("dt [ps]  " + "  ".join(f"{k:>18s}" for k in keys) + "   budget_error")
        for row in rows:
            if "refused" in row:
                print(f"{row['dt'] * 1e12:7.1f}  refused")
                continue
            dev = [(row[k] - ref[k]) / (ref[k] if k in ("relative_speed", "coordination") else 1.0) for k in keys]
            print(f"{row['dt'] * 1e12:7.1f}  " + "  ".join(f"{d:18.2e}" for d in dev) + f"   {row['budget_error']:.2e}")
        results.extend(rows)
    return results


if __name__ == "__main__":
    main()
