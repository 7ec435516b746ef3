"""The wall-impact scenario (``[scenario] kind = "impact"``, the default; docs/model.md, "The wall-impact experiment").

A porous slab (built, or read from ``aggregate.file``) is placed with its lowest grain
``impact.gap`` radii above a monolayer of immobile wall grains whose tops are at z = 0,
launched at −v ẑ, and run until the compaction wave has passed the whole body and the body
has come to rest (or ``run.max_time``).  The run folder (config, provenance, log, time
series, frames, checkpoints, final.h5, status, results.json, plots) is that of
:mod:`adem.experiments.runs`; this module says what is built, observed and measured:

    timeseries.csv     energies by channel [J], wall force [N], contacts, maximum overlap [m],
                       wave-front position [m], top of the body [m], whether the wave has passed
    results.json       the measurements of :func:`measure`, then ``settled`` (the stop
                       condition held at the end), ``simulated_time``, ``steps``,
                       ``grain_steps_per_second``
"""
from __future__ import annotations

import dataclasses
import math
import os

import numpy as np

from .. import analysis
from ..build import grain_wall, load_body, porous_cuboid
from ..io.schema import (LATTICE, Key, ScenarioConfig, contact_from_config, material_from_config, non_negative,
                         positive)
from ..simulation import Simulation
from ..state import State
from . import rundir
from .base import ENERGY_COLUMNS, StudyHooks, simulation_from_config
from .formatting import before_after, number, pm, quantity, yes
from .study_rows import fit_groups, line_fit_columns, number as table_number

__all__ = ["measure", "build_simulation", "observe", "Stopper", "plot"]

KIND = "impact"
BUILDS = "body and the wall"
DONE_KEY = "settled"

COLUMNS = ["step", "time", *ENERGY_COLUMNS, "contacts", "max_overlap", "wall_force_z", "wave_front",
           "top", "wave_passed"]


# ----------------------------------------------------------------------------- configuration
def _odd_window(v):
    return None if v >= 3 and v % 2 == 1 else "an odd number of front arrivals >= 3"


CONFIG = ScenarioConfig(shared=("aggregate",), sections={
    "impact": {
        "velocity": Key((int, float), None, required=True, check=positive, doc="m/s, towards the wall"),
        "wall_lattice": Key(str, "square", check=LATTICE, doc="'square' or 'hex' monolayer"),
        "gap": Key((int, float), 0.01, check=non_negative, doc="initial gap above the wall, in grain radii"),
    },
    "analysis": {
        "slice_thickness": Key((int, float), 5.3, check=positive, doc="filling-profile slices, in grain radii"),
        "wave_threshold": Key((int, float), 0.01, check=positive, doc="front: relative deviation from v_impact"),
        "wave_window": Key(int, 5, check=_odd_window,
                           doc="smoothed V(z): consecutive front arrivals (about slices) per local fit of "
                               "arrival time against z; odd, >= 3"),
    },
})
"""The sections of a wall impact: [impact] and [analysis], with the common [aggregate]."""


# ----------------------------------------------------------------------------- set-up
def build_body(config: dict, periodic_z: bool = False) -> State:
    """The projectile: built by the porous builder (``periodic_z``: filling a box periodic
    along z too), or read from ``aggregate.file``."""
    agg = config["aggregate"]
    material = material_from_config(config)
    if agg["file"] is not None:
        return load_body(agg["file"]).state
    return porous_cuboid(agg["length"], agg["width"], agg["filling"], agg["seed"], material=material,
                         contact=contact_from_config(config), max_failed_directions=agg["max_failed_directions"], periodic_z=periodic_z).state


def build_simulation(config: dict, body: State | None = None) -> Simulation:
    """Body on the wall, launched towards it: the state at t = 0 of the experiment."""
    material = material_from_config(config)
    body = build_body(config) if body is None else body
    radius = float(body.radii.max())
    positions = body.positions.copy()
    positions[:, 2] += config["impact"]["gap"] * radius + radius - float(np.min(body.positions[:, 2]))
    body = State(positions, body.radii, body.box, densities=body.densities, ids=body.ids)
    wall = grain_wall(body.box, config["impact"]["wall_lattice"], material=material)
    sim = simulation_from_config(body, config, wall=wall)
    sim.launch((0.0, 0.0, -config["impact"]["velocity"]))
    return sim


def impact_energy(state: State, velocity: float) -> float:
    """Kinetic energy of the projectile before impact, 1/2 M v² [J]."""
    return 0.5 * float(np.sum(state.masses[~state.immobile])) * velocity**2


# ----------------------------------------------------------------------------- observation
def observe(sim: Simulation, config: dict) -> dict:
    """One time-series row: energies, wall force, contacts and the wave front."""
    obs = sim.observables()
    s = sim.state
    mobile = ~s.immobile
    v_imp = -config["impact"]["velocity"]
    thickness = config["analysis"]["slice_thickness"] * float(s.radii.max())
    edges, vz = analysis.velocity_profile(s.positions[mobile], s.velocities[mobile], thickness)
    centres = 0.5 * (edges[:-1] + edges[1:])
    front = analysis.wave_front(centres, vz, v_imp, config["analysis"]["wave_threshold"])
    occupied = np.flatnonzero(np.isfinite(vz))
    passed = bool(np.isfinite(front) and occupied.size and front >= centres[occupied[-1]])
    row = {k: obs[k] for k in ENERGY_COLUMNS}
    row.update(step=sim.step, time=sim.time, contacts=obs["contacts"], max_overlap=obs["max_overlap"],
               wall_force_z=obs["prescribed_force"][2], wave_front=front,
               top=float(np.max(s.positions[mobile, 2])), wave_passed=float(passed))
    return row


def is_settled(row: dict, e_impact: float, config: dict) -> bool:
    """The wave has run through the whole body and its kinetic energy has fallen below
    ``run.settle_energy_fraction`` of the impact energy."""
    kinetic = row["kinetic_translational"] + row["kinetic_rotational"]
    return bool(row["wave_passed"]) and kinetic < config["run"]["settle_energy_fraction"] * e_impact


class Stopper:
    """The stop condition of the impact: :func:`is_settled` on the newest row."""

    def __init__(self, initial: State, config: dict, series: dict):
        self.config = config
        self.e_impact = impact_energy(initial, config["impact"]["velocity"])

    def record(self, row: dict) -> None:
        pass

    def done(self, row: dict) -> bool:
        return is_settled(row, self.e_impact, self.config)


def estimated_grains(config: dict) -> float:
    """About how many grains the body will have (for packing ensembles): φ L W² / (4/3 π)
    for a built slab, 1 for a body read from a file."""
    agg = config["aggregate"]
    if agg["file"] is not None or not agg["length"]:
        return 1.0
    return agg["filling"] * agg["length"] * agg["width"] ** 2 / (4.0 / 3.0 * math.pi)


def seed(config: dict) -> int:
    """The builder seed (provenance)."""
    return config["aggregate"]["seed"]


def describe(sim: Simulation) -> str:
    return f"{int(np.sum(~sim.state.immobile))} mobile + {int(np.sum(sim.state.immobile))} wall grains"


# ----------------------------------------------------------------------------- summary and studies
def _wave(r: dict) -> str:
    wave = r.get("wave") or {}
    if wave.get("mean_speed") is None:
        return "— (the front was not followed long enough to fit)"
    return f"{pm(wave['mean_speed'], wave.get('mean_speed_error'))} m/s"


def _profile(r: dict) -> str:
    fit = r["profile_fit"]
    if fit.get("phi_wall") is None:
        return f"— ({fit.get('error', 'no fit')})"
    return (f"φ(z) = φ_wall − a z/R: φ_wall = {pm(fit['phi_wall'], fit['phi_wall_error'])}, "
            f"a = {pm(fit['slope_a'], fit['slope_a_error'])} ({fit['slices']} slices)")


def _fragments(r: dict) -> str:
    held = "held together" if r["held_together"] else "broke up"
    return f"{r['n_fragments']} ({held}; {number(r['fragment_fraction'])} of the mass outside the largest)"


SUMMARY = [
    ("grains", lambda r: str(r["n_grains"])),
    ("filling factor φ", lambda r: f"{before_after(r, 'filling')} (global, over the body's length)"),
    ("body length L/L0", lambda r: f"{number(r['length_ratio'], 4)} (L0 = {quantity(r['length_initial'], 'm')}, "
                                   f"L = {quantity(r['length_final'], 'm')})"),
    ("profile fit", _profile),
    ("wave speed", _wave),
    ("fragments", _fragments),
    ("energy budget error", lambda r: f"{number(r['energy']['budget_error'])} of the impact energy"),
    ("kinetic energy left", lambda r: f"{number(r['energy']['final_kinetic_fraction'])} of the impact energy"),
    ("settled", lambda r: yes(r["settled"])),
]
"""The run summary (adem.experiments.summary): label, value as text from the results."""

FIT_QUANTITIES = ("filling_final", "profile_fit.phi_wall", "profile_fit.slope_a", "length_ratio")
"""The results a wall-impact study fits against the impact speed."""


def velocity_fits(study, rows: list[dict]) -> tuple[list[dict], list[str]]:
    """Straight-line fits against the impact speed per series and filling factor (and any other
    axis but the seed): ⟨φ⟩ = ⟨φ̄⟩₀ + α v, φ(0), a and Z/Z₀ against v.  Returns (fits, notes)."""
    fits, notes = [], []
    if "velocity" not in study.columns:
        return fits, ["the study has no velocity axis: no velocity laws fitted"]
    for (series, group), members in fit_groups(study, rows).items():
        v = np.array([table_number(r.get("velocity")) for r in members])
        if np.unique(v[np.isfinite(v)]).size < 2:
            continue
        label = ", ".join(f"{c} = {val}" for c, val in group) or "all"
        for quantity_ in FIT_QUANTITIES:
            y = np.array([table_number(r.get(quantity_)) for r in members])
            ok = np.isfinite(v) & np.isfinite(y)
            if np.count_nonzero(ok) < 3 or np.unique(v[ok]).size < 2:
                notes.append(f"{series} ({label}): {quantity_} against velocity not fitted: "
                             f"{np.count_nonzero(ok)} runs with a value, a fit with errors needs 3 at 2 speeds")
                continue
            fit = {"series": series, **dict(group), "quantity": quantity_, "x": "velocity",
                   "n": int(np.count_nonzero(ok)), "x_min": float(v[ok].min()), "x_max": float(v[ok].max())}
            if quantity_ == "filling_final":
                law = analysis.fit_velocity_law(v[ok], y[ok])
                line = law.line
                fit.update(phi0_bar=law.phi0_bar, phi0_bar_error=law.phi0_bar_error, alpha=law.alpha,
                           alpha_error=law.alpha_error)
            else:
                line = analysis.linear_fit(v[ok], y[ok])
            fit.update(intercept=line.intercept, intercept_error=line.intercept_error, slope=line.slope,
                       slope_error=line.slope_error)
            fits.append(fit)
    return fits, notes


def _study_figures(study, rows, fits, out_dir):
    from .. import study_plots

    return study_plots.impact_figures(study, rows, fits, out_dir)


def _study_report(study, rows, fits) -> list[str]:
    from .. import study_plots

    return study_plots.velocity_table(fits)


def _brief(out: dict) -> str:
    return (f"⟨φ⟩ {out['filling_initial']:.4f} → {out['filling_final']:.4f}, Z/Z₀ = {out['length_ratio']:.4f}, "
            f"held together: {out['held_together']}")


STUDY = StudyHooks(
    axes={"velocity": "impact.velocity", "filling": "aggregate.filling", "surface_energy": "material.surface_energy",
          "seed": "aggregate.seed"},
    names={"impact.velocity": "v", "aggregate.filling": "phi", "material.surface_energy": "gamma",
           "aggregate.seed": "seed"},
    keys=("n_grains", "filling_initial", "filling_final", "length_ratio", "held_together"), brief=_brief,
    fits=velocity_fits, fit_columns=line_fit_columns, figures=_study_figures, report=_study_report)
"""A wall-impact study: the velocity laws per filling factor, figures against v and γ."""


# ----------------------------------------------------------------------------- analysis
def measure_wave(series: dict, thickness: float, window: int) -> dict:
    """The compaction wave from the time series' ``time``, ``wave_front`` and ``wave_passed``
    (slices of ``thickness`` [m]; ``window`` arrivals for the smoothed V(z)).

    Headline: ``mean_speed`` [m/s], the front's mean speed while it travels, from its first
    detection to its arrival at the far end (analysis.front_travel: first arrivals only,
    monotone in time; the front standing still or falling back after arrival is left out),
    ± ``mean_speed_error``, the larger half of ``mean_speed_range`` [low, high]: the speeds
    the slice thickness and the sampling interval allow (a bound, not a standard error;
    null above when the travel took at most one sampling interval); all null when the
    front never arrived.  ``travel``: where and when the travel started and ended (its last
    new position), ``arrived``, ``speed`` (distance over time up to that last new position,
    also when it never arrived: a front that stalls below the top is not travelling at it),
    ``series_end`` [s], the slice thickness, sampling interval and positions reached.
    V(z) on the way (up to the arrival): raw between successive arrivals (``arrival_z`` [m],
    ``arrival_speed`` [m/s]) and ``smoothed_speed`` (``z`` [m], ``speed``, ``speed_error``
    [m/s]; analysis.smoothed_arrival_speed: centred windows, shrinking near the ends).  The observed
    front itself, every row where it exists, is ``time`` [s] and ``front`` [m] (after the
    arrival too), with ``speed`` its raw finite differences [m/s] (analysis.wave_speed:
    not the wave's speed once it has arrived)."""
    times, fronts = series.get("time", np.array([])), series.get("wave_front", np.array([]))
    finite = np.isfinite(fronts)
    wave = {"time": times[finite], "front": fronts[finite]}
    if np.count_nonzero(finite) >= 2:
        wave["speed"] = analysis.wave_speed(times[finite], fronts[finite])[1]
    travel = analysis.front_travel(times, fronts, thickness, series.get("wave_passed")) if times.size else None
    until = None
    wave["mean_speed"], wave["mean_speed_error"], wave["mean_speed_range"] = None, None, [None, None]
    if travel is not None:
        bounded = math.isfinite(travel.speed_high)      # inf: the travel took at most one sampling interval
        if travel.arrived:
            wave["mean_speed"], wave["mean_speed_error"] = travel.speed, travel.speed_error if bounded else None
            wave["mean_speed_range"] = [travel.speed_low, travel.speed_high if bounded else None]
        wave["travel"] = {k: v for k, v in dataclasses.asdict(travel).items() if k not in ("speed_low", "speed_high")}
        wave["travel"]["series_end"] = float(times[-1])
        until = travel.end_time
    wave["arrival_z"], wave["arrival_speed"] = analysis.arrival_speed(times, fronts, until)
    z, v, error = analysis.smoothed_arrival_speed(times, fronts, window, until)
    wave["smoothed_speed"] = {"z": z, "speed": v, "speed_error": error, "window_arrivals": window}
    return wave


def measure(initial: State, final: State, series: dict, config: dict) -> dict:
    """Every measurement of the wall impact (docs/model.md) from the states before and after impact and the time
    series: lengths [m], filling factors, the linear profile fit, the wave, fragmentation.

    ``wave``: :func:`measure_wave`;  ``rest``, ``kinetic_plateau``: :func:`rest_check`
    (docs/impact.md defines every number and its window)."""
    radius = float(final.radii.max())
    thickness = config["analysis"]["slice_thickness"] * radius
    area = final.box.area
    out = {}
    profiles = {}
    for name, state in (("initial", initial), ("final", final)):
        mobile = ~state.immobile
        edges, phi = analysis.filling_profile(state.positions[mobile], state.radii[mobile], area, thickness)
        length = analysis.body_length(edges, phi)
        grain_volume = float(np.sum(4.0 / 3.0 * np.pi * state.radii[mobile] ** 3))
        out[f"length_{name}"] = length
        out[f"filling_{name}"] = analysis.global_filling(grain_volume, area, length)
        profiles[name] = (edges, phi)
        out[f"profile_{name}"] = {"z_edges": edges, "phi": phi}
    out["length_ratio"] = out["length_final"] / out["length_initial"]
    edges, phi = profiles["final"]
    centres = 0.5 * (edges[:-1] + edges[1:])
    try:
        fit = analysis.fit_linear_profile(centres, phi, radius, z_range=(0.0, out["length_final"] - 0.5 * thickness))
        mean, mean_err = fit.mean_filling(out["length_final"])
        out["profile_fit"] = {"phi_wall": fit.phi0, "phi_wall_error": fit.phi0_error, "slope_a": fit.a,
                              "slope_a_error": fit.a_error, "mean_filling": mean, "mean_filling_error": mean_err,
                              "slices": fit.line.n}
    except ValueError as exc:  # too few slices in a very short body
        out["profile_fit"] = {"error": str(exc)}
    out["wave"] = measure_wave(series, thickness, config["analysis"]["wave_window"])
    frag = analysis.fragments(final.positions, final.radii, final.box, final.immobile)
    out["fragment_fraction"] = frag.fraction_outside_largest
    out["n_fragments"] = frag.n_fragments
    out["held_together"] = frag.held_together
    out["n_grains"] = int(np.sum(~final.immobile))
    if series.get("total_energy") is not None and series["total_energy"].size:
        e_impact = impact_energy(initial, config["impact"]["velocity"])
        drift = series["total_energy"] - series["total_energy"][0]
        kinetic = series["kinetic_translational"] + series["kinetic_rotational"]
        out["energy"] = {"impact_energy": e_impact, "budget_error": float(np.max(np.abs(drift)) / e_impact),
                         "final_kinetic_fraction": float(kinetic[-1] / e_impact)}
        out["rest"] = rest_check(series, e_impact, config["run"]["friction"], config["impact"]["velocity"])
        out["kinetic_plateau"] = out["rest"]["plateau"]
        out["kinetic_decay_last_window_decades"] = out["rest"]["decades"]
    return out


STILL_MOVING = 0.01
"""The body still moves as a whole while its top moves at more than this fraction of the
impact speed (over the rest check's window)."""


def rest_check(series: dict, e_impact: float, friction: str, velocity: float) -> dict:
    """Whether the body came to rest once the wave had passed it, with the evidence the
    warnings need (``velocity``: the impact speed [m/s]).

    Over the last quarter of the rows from the first with ``wave_passed``
    (analysis.kinetic_plateau): ``decades`` of decay of the kinetic energy K, ``decaying``
    (at least 0.3 decades, or K below 1e-14 of the impact energy), ``top_speed`` [m/s] the
    mean speed of the body's top (``top``) over that window, towards the wall positive, and
    ``plateau``: K not decaying while the top stands still (|top_speed| ≤ STILL_MOVING × v),
    the signature of a numerical defect (docs/model.md, "Friction update: limited and
    explicit") rather than of a body still being decelerated.  ``checked`` is false, with the ``reason``, when the wave never passed or
    fewer than 8 rows followed (then nothing is known about rest); ``since`` [s] the first
    row with ``wave_passed``, ``kinetic_fraction`` K / impact energy at the end,
    ``friction`` the run's update."""
    kinetic = series["kinetic_translational"] + series["kinetic_rotational"]
    passed = np.flatnonzero(series["wave_passed"] > 0)
    out = {"checked": False, "reason": None, "since": None, "decades": None, "decaying": None, "top_speed": None,
           "plateau": None, "kinetic_fraction": float(kinetic[-1] / e_impact), "friction": friction}
    if not passed.size:
        return {**out, "reason": "the compaction wave had not passed the whole body"}
    out["since"] = float(series["time"][passed[0]])
    rest = analysis.kinetic_plateau(series["time"], kinetic, e_impact, since=out["since"])
    if rest is None:
        return {**out, "reason": "fewer than 8 rows after the wave passed the whole body"}
    window = (series["time"] >= rest.window_start) & (series["time"] <= rest.window_end)
    t, top = series["time"][window], series["top"][window]
    top_speed = float((top[0] - top[-1]) / (t[-1] - t[0])) if t.size > 1 else 0.0
    moving = abs(top_speed) > STILL_MOVING * velocity
    return {**out, "checked": True, "decades": rest.decades, "decaying": not rest.plateau, "top_speed": top_speed,
            "plateau": rest.plateau and not moving}


def warnings(results: dict) -> list[str]:
    """What the results show is unfinished or suspect, each with what to do: the wave that
    had not passed the body when the run stopped, a body still coming to rest at the end,
    and a kinetic energy that stopped decaying (docs/model.md, "Friction update: limited and
    explicit"), said differently for fragments flying apart and for each friction update."""
    wave, rest = results.get("wave", {}), results.get("rest")
    if rest is None:
        return []
    travel = wave.get("travel")
    if not rest["checked"]:
        if results.get("settled"):
            return []
        if travel is None or not travel["arrived"]:
            where = ("no compaction wave was seen" if travel is None else
                     f"the front had reached {travel['end_front'] * 1e6:.1f} µm at {travel['end_time'] * 1e6:.2f} µs "
                     f"and was no further at the end, {travel['series_end'] * 1e6:.2f} µs")
            return [f"the run ended before the compaction wave passed the whole body ({where}): the body is still "
                    "being compacted, so its length, filling factors and profile fit are not final, and there is "
                    "no wave speed across it (wave.mean_speed null); raise run.max_time"]
        return ["too few rows after the wave passed the whole body to tell whether it comes to rest: raise "
                "run.max_time (or observe more often: run.observe_every)"]
    fraction = f"{rest['kinetic_fraction']:.3e} of the impact energy"
    if rest["decaying"]:
        return [] if results.get("settled") else [
            f"the body was still coming to rest when the run ended (kinetic energy {fraction}, down "
            f"{rest['decades']:.2g} decades over the last quarter of the rows since the wave passed): raise "
            "run.max_time to let it settle"]
    if not results.get("held_together", True):
        return [f"the kinetic energy stopped decaying at {fraction} while the body is in "
                f"{results['n_fragments']} fragments ({results['fragment_fraction']:.1%} of the grains outside the "
                "largest): fragments flying apart keep their kinetic energy, so this is expected, and whether the "
                "largest fragment comes to rest is not checked"]
    if not rest["plateau"]:
        return [f"the body still moves as a whole (its top at {rest['top_speed']:.3g} m/s towards the wall, kinetic "
                f"energy {fraction}, down only {rest['decades']:.2g} decades over the last quarter of the rows since "
                "the wave front reached the top): it is still being decelerated, so its length, filling factors "
                "and profile fit are not final; raise run.max_time"]
    if rest["friction"] == "explicit":
        return [f"the kinetic energy stopped decaying at {fraction} while the body stands still: it does not come "
                "to rest, the signature of the explicit viscous friction update turning unstable in compacted grains "
                "(docs/model.md, \"Friction update: limited and explicit\"): use run.friction = 'limited' (the "
                "default) or a smaller run.dt"]
    return [f"the kinetic energy stopped decaying at {fraction} while the body stands still, although run.friction "
            "= 'limited': it does not come to rest; try a smaller run.dt (README, 'Viscous friction update and "
            "time step') and check energy.budget_error"]


def plot(run_dir: str, config: dict, results: dict) -> list[str]:
    """The impact's figures in ``run_dir/plots``: filling and velocity profiles, the wave,
    side-view snapshots, the energy budget."""
    from .. import plots

    paths = rundir.frame_paths(os.path.join(run_dir, "frames"))
    out_dir = os.path.join(run_dir, "plots")
    radius = config["material"]["radius"]
    v_impact = -config["impact"]["velocity"]
    written = plots.save(plots.filling_profiles(results, radius), out_dir, "filling_profile")
    frames = [rundir.read_frame(p) for p in plots.pick(paths, 8)]
    written += plots.save(plots.velocity_profiles(frames, config["analysis"]["slice_thickness"] * radius, v_impact),
                          out_dir, "velocity_profiles")
    written += plots.save(plots.wave(results), out_dir, "wave")
    written += plots.save(plots.snapshots([rundir.read_frame(p) for p in plots.pick(paths, 4)], v_impact), out_dir,
                          "snapshots")
    ts = os.path.join(run_dir, "timeseries.csv")
    if os.path.exists(ts):
        written += plots.save(plots.energy_budget(rundir.read_timeseries(ts)), out_dir, "energy")
    return written
