"""The wall-impact experiment of model.md §5–6, driven by a run folder.

A porous slab (built, or read from ``aggregate.file``) is placed with its lowest grain
``impact.gap`` radii above a monolayer of immobile wall grains whose tops are at z = 0,
launched at −v ẑ, and run until the compaction wave has passed the whole body and the body
has come to rest (or ``run.max_time``).  Everything goes to the run folder:

    config.toml        the resolved configuration (every parameter, defaults included)
    provenance.json    versions, git commit, threads, seed, host, start time
    log.txt            what happened, with times
    timeseries.csv     every ``observe_every`` steps: energies by channel [J], wall force [N],
                       contacts, maximum overlap [m], wave-front position [m]
    frames/            every ``frame_every`` steps: positions, velocities, angular velocities
    checkpoints/       every ``checkpoint_every`` steps: the complete simulation state
    final.h5           the final simulation state (adem.Simulation.load reads it)
    status.json        running / finished, steps, wall-clock time, throughput
    results.json       the measurements (see :func:`measure`)
    plots/             PNG and PDF figures (adem.plots)
"""
from __future__ import annotations

import datetime
import glob
import math
import os
import platform
import shutil
import subprocess
import sys
import time

import numpy as np

from .. import __version__, analysis
from ..build import grain_wall, load_body, porous_cuboid
from ..io.config import dump_toml, load_config, material_from_config
from ..simulation import Simulation
from ..state import State
from . import rundir

__all__ = ["RunExistsError", "start_run", "resume_run", "run_ensemble", "analyze_run", "measure", "build_simulation"]

ENERGY_COLUMNS = ["kinetic_translational", "kinetic_rotational", "elastic", "adhesive", "dissipated_normal",
                  "dissipated_sliding", "dissipated_rolling", "dissipated_twisting", "total_energy"]
COLUMNS = ["step", "time", *ENERGY_COLUMNS, "contacts", "max_overlap", "wall_force_z", "wave_front",
           "top", "wave_passed"]


class RunExistsError(FileExistsError):
    """The run folder exists and holds files; pass force=True (--force) to replace it."""


# ----------------------------------------------------------------------------- set-up
def build_body(config: dict) -> State:
    """The projectile: built by the porous builder, or read from ``aggregate.file``."""
    agg = config["aggregate"]
    material = material_from_config(config)
    if agg["file"] is not None:
        return load_body(agg["file"]).state
    return porous_cuboid(agg["length"], agg["width"], agg["filling"], agg["seed"], material=material,
                         max_failed_directions=agg["max_failed_directions"]).state


def build_simulation(config: dict, body: State | None = None) -> Simulation:
    """Body on the wall, launched towards it: the state at t = 0 of the experiment."""
    material = material_from_config(config)
    body = build_body(config) if body is None else body
    radius = float(body.radii.max())
    positions = body.positions.copy()
    positions[:, 2] += config["impact"]["gap"] * radius + radius - float(np.min(body.positions[:, 2]))
    body = State(positions, body.radii, body.box, densities=body.densities, ids=body.ids)
    wall = grain_wall(body.box, config["impact"]["wall_lattice"], material=material)
    run = config["run"]
    threads = (run["threads"] or None) if run["backend"] == "cpu" else None
    sim = Simulation(body, material, run["dt"], wall=wall, backend=run["backend"], skin=run["skin"] * material.radius,
                     threads=threads, friction=run["friction"], lever_arm=run["lever_arm"])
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
               wall_force_z=obs["wall_force"][2], wave_front=front,
               top=float(np.max(s.positions[mobile, 2])), wave_passed=float(passed))
    return row


def is_settled(row: dict, e_impact: float, config: dict) -> bool:
    """The wave has run through the whole body and its kinetic energy has fallen below
    ``run.settle_energy_fraction`` of the impact energy."""
    kinetic = row["kinetic_translational"] + row["kinetic_rotational"]
    return bool(row["wave_passed"]) and kinetic < config["run"]["settle_energy_fraction"] * e_impact


# ----------------------------------------------------------------------------- run folder
def _log(run_dir: str, message: str) -> None:
    stamp = datetime.datetime.now().isoformat(timespec="seconds")
    with open(os.path.join(run_dir, "log.txt"), "a") as fh:
        fh.write(f"{stamp} {message}\n")


def _git_commit() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=os.path.dirname(os.path.abspath(__file__)),
                             capture_output=True, text=True, timeout=5)
        return out.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def _provenance(config: dict, sim: Simulation) -> dict:
    import numba

    return {"adem_version": __version__, "git_commit": _git_commit(), "numba_version": numba.__version__,
            "numpy_version": np.__version__, "python": sys.version.split()[0], "platform": platform.platform(),
            "host": platform.node(), "backend": sim.backend, "threads": sim.threads,
            "threading_layer": os.environ.get("NUMBA_THREADING_LAYER"),
            "seed": config["aggregate"]["seed"], "n_grains": len(sim.state),
            "started": datetime.datetime.now().isoformat(timespec="seconds")}


def _checkpoint_dir(run_dir: str) -> str:
    return os.path.join(run_dir, "checkpoints")


def _save_checkpoint(run_dir: str, sim: Simulation, keep: int = 2) -> None:
    directory = _checkpoint_dir(run_dir)
    os.makedirs(directory, exist_ok=True)
    sim.save(os.path.join(directory, f"step_{sim.step:012d}.h5"))
    for old in sorted(glob.glob(os.path.join(directory, "step_*.h5")))[:-keep]:
        os.remove(old)


def _latest_checkpoint(run_dir: str) -> Simulation:
    """The newest checkpoint that loads; a truncated or corrupt one is skipped (and logged)."""
    for path in sorted(glob.glob(os.path.join(_checkpoint_dir(run_dir), "step_*.h5")), reverse=True):
        try:
            return Simulation.load(path)
        except (ValueError, OSError, KeyError) as exc:
            _log(run_dir, f"checkpoint {os.path.basename(path)} unusable ({exc}); trying the previous one")
    raise FileNotFoundError(f"{run_dir}: no usable checkpoint to resume from")


def _new_run(config_path: str, run_dir: str, force: bool) -> tuple[Simulation, dict]:
    """A new run folder from a configuration file: its simulation at t = 0 and config."""
    config = load_config(config_path)
    if os.path.isdir(run_dir) and os.listdir(run_dir):
        if not force:
            raise RunExistsError(f"{run_dir} exists and is not empty; use --force to replace it")
        shutil.rmtree(run_dir)
    os.makedirs(run_dir, exist_ok=True)
    rundir.atomic_write_text(os.path.join(run_dir, "config.toml"), dump_toml(config))
    _log(run_dir, f"building the body and the wall ({config_path})")
    sim = build_simulation(config)
    rundir.write_json(os.path.join(run_dir, "provenance.json"), _provenance(config, sim))
    _log(run_dir, f"{int(np.sum(~sim.state.immobile))} mobile + {int(np.sum(sim.state.immobile))} wall grains")
    return sim, config


def start_run(config_path: str, run_dir: str, force: bool = False, progress: bool = True) -> dict:
    """Set up a new run folder from a configuration file and run it to the end."""
    sim, config = _new_run(config_path, run_dir, force)
    return _execute(run_dir, sim, config, progress, fresh=True)


def _interrupted_run(run_dir: str) -> tuple[Simulation, dict] | None:
    """The simulation of an interrupted run at its newest usable checkpoint, with the run
    folder cut back to that step; None if the run had already finished."""
    config = load_config(os.path.join(run_dir, "config.toml"))
    status_path = os.path.join(run_dir, "status.json")
    if os.path.exists(status_path) and rundir.read_json(status_path).get("state") in ("analysing", "finished"):
        return None
    sim = _latest_checkpoint(run_dir)
    _log(run_dir, f"resuming from step {sim.step}")
    rundir.truncate_timeseries(os.path.join(run_dir, "timeseries.csv"), sim.step)
    rundir.drop_frames_after(os.path.join(run_dir, "frames"), sim.step)
    return sim, config


def resume_run(run_dir: str, progress: bool = True) -> dict:
    """Continue a run from its newest usable checkpoint (bitwise as if never stopped)."""
    resumed = _interrupted_run(run_dir)
    if resumed is None:
        _log(run_dir, "resume: the run had already finished; re-analysing")
        return _analyse_and_finish(run_dir)
    return _execute(run_dir, *resumed, progress, fresh=False)


class _Run:
    """One run folder's simulation with its observers attached: the time series, frames
    and checkpoints, the stop condition and its step cap."""

    def __init__(self, run_dir: str, sim: Simulation, config: dict, fresh: bool):
        self.run_dir, self.sim, self.config = run_dir, sim, config
        run = config["run"]
        self.frames = os.path.join(run_dir, "frames")
        self.e_impact = impact_energy(sim.state, config["impact"]["velocity"])
        self.series = rundir.TimeSeries(os.path.join(run_dir, "timeseries.csv"), COLUMNS)
        self.last: dict = {}
        sim.attach(self.record, every=run["observe_every"])
        sim.attach(lambda s: rundir.write_frame(self.frames, s.step, s.time, s.state), every=run["frame_every"])
        sim.attach(lambda s: _save_checkpoint(run_dir, s), every=run["checkpoint_every"])
        if fresh:
            self.record(sim)
            rundir.write_frame(self.frames, 0, 0.0, sim.state)
            _save_checkpoint(run_dir, sim)
        else:
            self.last.update(observe(sim, config))
        self.steps_left = max(0, int(math.ceil(run["max_time"] / sim.dt - 1e-9)) - sim.step)
        self.until = (lambda s: is_settled(self.last, self.e_impact, config)) if run["stop_when_settled"] else None
        self.status_path = os.path.join(run_dir, "status.json")
        rundir.write_json(self.status_path, {"state": "running", "step": sim.step})
        self.start_step = sim.step

    def record(self, sim: Simulation) -> None:
        self.last.update(observe(sim, self.config))
        self.series.append(self.last)

    def failed(self, exc: BaseException) -> None:
        self.series.close()
        _log(self.run_dir, f"stopped at step {self.sim.step}: {type(exc).__name__}: {exc}")
        rundir.write_json(self.status_path, {"state": "failed", "step": self.sim.step, "error": str(exc)})

    def conclude(self, wall_clock: float) -> dict:
        """The final frame and state, the status, the analysis: the run's results."""
        sim = self.sim
        self.series.close()
        steps_here = sim.step - self.start_step
        rundir.write_frame(self.frames, sim.step, sim.time, sim.state)
        sim.save(os.path.join(self.run_dir, "final.h5"))
        settled = is_settled(observe(sim, self.config), self.e_impact, self.config)
        status = {"state": "analysing", "step": sim.step, "time": sim.time, "settled": settled,
                  "wall_clock_seconds": wall_clock,
                  "grain_steps_per_second": len(sim.state) * steps_here / wall_clock if wall_clock > 0 else None}
        rundir.write_json(self.status_path, status)
        _log(self.run_dir, f"finished at step {sim.step} (t = {sim.time:.4e} s, settled: {settled})")
        results = _analyse_and_finish(self.run_dir)
        if results.get("kinetic_plateau"):
            _log(self.run_dir, "WARNING: the kinetic energy stopped decaying at "
                               f"{results['energy']['final_kinetic_fraction']:.3e} of the impact energy: the body "
                               "does not come to rest (see model.md §3 on the explicit viscous friction, which "
                               "run.friction = 'limited' avoids)")
        return results


def _execute(run_dir: str, sim: Simulation, config: dict, progress: bool, fresh: bool) -> dict:
    run = _Run(run_dir, sim, config, fresh)
    t0 = time.perf_counter()
    try:
        sim.run(max_steps=run.steps_left, until=run.until, check_every=config["run"]["observe_every"],
                progress=progress)
    except BaseException as exc:
        run.failed(exc)
        raise
    return run.conclude(time.perf_counter() - t0)


def run_ensemble(points, progress: bool = False) -> dict:
    """Run several run folders as one adem.Ensemble (on the GPU: one launch per kernel for
    all): ``points`` are (config path, run folder) pairs; a folder holding an interrupted
    run continues from its newest checkpoint, a finished one is re-analysed, any other
    starts afresh.  Every run keeps its own folder, observers, checkpoints, stop condition
    and results, as if run alone.  The points must share dt, skin, backend and
    run.observe_every.  Returns {run folder: results}; an instability fails every run of
    the ensemble (SimulationUnstable, raised)."""
    from ..ensemble import Ensemble

    runs, results = [], {}
    for config_path, run_dir in points:
        status_path = os.path.join(run_dir, "status.json")
        state = rundir.read_json(status_path).get("state") if os.path.exists(status_path) else None
        resumed = _interrupted_run(run_dir) if state in ("running", "analysing", "finished") and (
            state != "running" or glob.glob(os.path.join(_checkpoint_dir(run_dir), "step_*.h5"))) else False
        if resumed is None:
            results[run_dir] = _analyse_and_finish(run_dir)
            continue
        sim, config = resumed if resumed else _new_run(config_path, run_dir, force=True)
        runs.append(_Run(run_dir, sim, config, fresh=not resumed))
    if not runs:
        return results
    every = {r.config["run"]["observe_every"] for r in runs}
    if len(every) > 1:
        raise ValueError(f"run.observe_every must be the same for an ensemble's runs, got {sorted(every)}")
    by_sim = {id(r.sim): r for r in runs}
    ensemble = Ensemble([r.sim for r in runs])
    t0 = time.perf_counter()
    try:
        ensemble.run(max_steps=[r.steps_left for r in runs], check_every=every.pop(), progress=progress,
                     until=lambda s: by_sim[id(s)].until is not None and by_sim[id(s)].until(s))
    except BaseException as exc:
        for r in runs:
            r.failed(exc)
        raise
    ensemble.release()
    wall_clock = time.perf_counter() - t0
    for r in runs:
        results[r.run_dir] = r.conclude(wall_clock)
    return results


# ----------------------------------------------------------------------------- analysis
def measure(initial: State, final: State, series: dict, config: dict) -> dict:
    """Every measurement of model.md §6 from the states before and after impact and the time
    series: lengths [m], filling factors, the linear profile fit, the wave, fragmentation.

    ``wave``: the front's ``time`` [s] and position ``front`` [m] where it exists, its
    finite-difference ``speed`` [m/s] and straight-line ``mean_speed`` (± ``mean_speed_error``);
    the raw V(z) between successive front arrivals (``arrival_z`` [m], ``arrival_speed``
    [m/s]); and ``smoothed_speed``, V(z) from local fits of the arrival time against z over
    ``analysis.wave_window`` arrivals (``z`` [m], ``speed`` and ``speed_error`` [m/s], NaN
    where the window is not full; analysis.smoothed_arrival_speed)."""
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
    times, fronts = series.get("time", np.array([])), series.get("wave_front", np.array([]))
    finite = np.isfinite(fronts)
    wave = {"time": times[finite], "front": fronts[finite]}
    if np.count_nonzero(finite) >= 2:
        f, speed = analysis.wave_speed(times[finite], fronts[finite])
        wave["speed"] = speed
        if np.count_nonzero(finite) >= 3 and np.ptp(times[finite]) > 0:
            line = analysis.linear_fit(times[finite], fronts[finite])
            wave["mean_speed"], wave["mean_speed_error"] = line.slope, line.slope_error
    z_mid, v_arrival = analysis.arrival_speed(times, fronts)
    wave["arrival_z"], wave["arrival_speed"] = z_mid, v_arrival
    window = config["analysis"]["wave_window"]
    z_arrival, v_smooth, v_error = analysis.smoothed_arrival_speed(times, fronts, window)
    wave["smoothed_speed"] = {"z": z_arrival, "speed": v_smooth, "speed_error": v_error, "window_arrivals": window}
    out["wave"] = wave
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
        passed = np.flatnonzero(series["wave_passed"] > 0)
        rest = analysis.kinetic_plateau(series["time"], kinetic, e_impact,
                                        since=series["time"][passed[0]] if passed.size else None)
        out["kinetic_plateau"] = None if rest is None else rest.plateau
        out["kinetic_decay_last_window_decades"] = None if rest is None else rest.decades
    return out


def _analyse_and_finish(run_dir: str) -> dict:
    """Analyse a run whose simulation has ended, then mark it "finished": a run counts as
    finished only once its results.json is written."""
    results = analyze_run(run_dir)
    status_path = os.path.join(run_dir, "status.json")
    rundir.write_json(status_path, {**rundir.read_json(status_path), "state": "finished"})
    return results


def analyze_run(run_dir: str, plots: bool = True) -> dict:
    """Recompute every measurement from the saved frames and time series; write
    results.json (and the plots)."""
    config = load_config(os.path.join(run_dir, "config.toml"))
    paths = rundir.frame_paths(os.path.join(run_dir, "frames"))
    if not paths:
        raise FileNotFoundError(f"{run_dir}: no frames to analyse")
    _, _, initial = rundir.read_frame(paths[0])
    final_step, final_time, final = rundir.read_frame(paths[-1])
    ts_path = os.path.join(run_dir, "timeseries.csv")
    series = rundir.read_timeseries(ts_path) if os.path.exists(ts_path) else {}
    results = measure(initial, final, series, config)
    status_path = os.path.join(run_dir, "status.json")
    status = rundir.read_json(status_path) if os.path.exists(status_path) else {}
    results.update(settled=bool(status.get("settled", False)), simulated_time=final_time, steps=final_step,
                   grain_steps_per_second=status.get("grain_steps_per_second"))
    rundir.write_json(os.path.join(run_dir, "results.json"), results)
    if plots:
        from .. import plots as _plots

        _plots.plot_run(run_dir)
    return results
