"""The collision scenario (``[scenario] kind = "collision"``, adem.experiments.collision):
the two-grain sticking threshold against the independent reference, a symmetric head-on
collision, momentum conservation, bad input, and a run folder end to end."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

import adem
from adem.experiments import collision, rundir, runs
from adem.io.config import ConfigError, resolve_config
from helpers import DT, R, SILICA, angular_momentum, cut_off, momentum
from reference import ReferenceSystem, constants

KEYS = ("outcome", "fragment_masses", "largest_fraction", "growth_efficiency", "n_fragments", "filling_largest",
        "filling_largest_hull", "coordination_initial", "coordination_final", "restitution", "energy",
        "simulated_time", "steps", "grain_steps_per_second", "outcome_final")


def config(target=None, projectile=None, run=None, **collision_keys):
    """A resolved collision configuration: 20-grain BPCA bodies by default."""
    raw = {"scenario": {"kind": "collision"},
           "target": target or {"shape": "bpca", "grains": 20},
           "projectile": projectile or {"shape": "bpca", "grains": 20},
           "collision": {"velocity": 5.0, **collision_keys},
           "run": {"observe_every": 200, "max_time": 1e-4, "threads": 1, **(run or {})}}
    return resolve_config(raw, source="test.toml")


# ----------------------------------------------------------------------------- two grains
GRAIN = {"shape": "bpca", "grains": 1}


def _grains(speed):
    return config(GRAIN, GRAIN, {"dt": DT, "observe_every": 100}, velocity=speed, gap=0.01, stop_window=0.5)


def _sticks_in_scenario(speed) -> bool:
    _, _, results = runs.simulate(_grains(speed))
    assert results["outcome"] in ("sticking", "bouncing"), results["outcome"]
    return results["outcome"] == "sticking"


def _sticks_in_reference(speed, hold=2000) -> bool:
    """The reference integrator (tests/reference.py) from the scenario's state at t = 0:
    stuck if the grains are still in contact ``hold`` steps after they first touched."""
    state = collision.build_simulation(_grains(speed)).state
    far = adem.Box(1.0, 1.0)            # the reference wraps x and y: a 1 m period never acts here
    ref = ReferenceSystem(state.unwrapped_positions(), state.radii, far, constants(SILICA, DT), DT,
                          velocities=state.velocities, densities=state.densities)
    touched = None
    for k in range(100_000):
        ref.step()
        apart = np.linalg.norm(ref.x[1] - ref.x[0]) > 2 * R
        if touched is None and not apart:
            touched = k
        elif touched is not None and apart:
            return False
        elif touched is not None and k - touched >= hold:
            return True
    raise AssertionError("the reference grains never met")


def _threshold(sticks, lo, hi, tol):
    assert sticks(lo) and not sticks(hi)
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if sticks(mid) else (lo, mid)
    return 0.5 * (lo + hi)


def test_two_grain_sticking_threshold_matches_the_reference_integrator():
    sim = collision.build_simulation(_grains(0.3))
    x, v = sim.state.positions, sim.state.velocities
    assert np.linalg.norm(x[1] - x[0]) - 2 * R == pytest.approx(0.01 * R, rel=1e-9)    # collision.gap
    assert np.array_equal(v[0], np.zeros(3)) and np.array_equal(v[1], [0.0, 0.0, -0.3])  # target at rest
    tol = 2e-3
    engine = _threshold(_sticks_in_scenario, 0.1, 1.0, tol)
    reference = _threshold(_sticks_in_reference, 0.1, 1.0, tol)
    assert abs(engine - reference) <= tol, (engine, reference)
    assert 0.2 < engine < 0.8


# ----------------------------------------------------------------------------- symmetric head-on
def test_head_on_collision_of_mirror_images_moves_the_centre_of_mass_uniformly_and_breaks_up_symmetrically():
    n, v = 20, 5.0
    body = {"shape": "bpca", "grains": n, "seed": 3}
    sim, series, results = runs.simulate(config(body, body, velocity=v, orientation="mirror"))
    assert results["outcome"] == "fragmentation" and results["n_fragments"] > 4
    t = series["time"]
    assert t[-1] > 5 * results["target_radius"] / v and series["n_fragments"][0] == 2       # before, during, after
    drift = np.abs(series["com_z"] - (series["com_z"][0] - 0.5 * v * t)).max()
    sideways = max(np.ptp(series["com_x"]), np.ptp(series["com_y"]))
    assert max(drift, sideways) < 1e-9 * R, (drift, sideways)
    s = sim.state
    assert s.masses @ s.velocities / s.masses.sum() == pytest.approx([0.0, 0.0, -0.5 * v], abs=1e-12 * v)
    # mirror symmetry: grain i of the target and grain n + i of the projectile are images
    # through the plane z = z_cm, and so are the fragments
    x = s.unwrapped_positions()
    d = x - s.masses @ x / s.masses.sum()
    assert np.abs(d[:n] * [1.0, 1.0, -1.0] - d[n:]).max() < 1e-3 * R
    labels = adem.analysis.collision_fragments(x, s.radii, s.masses).labels
    image = np.concatenate([labels[n:], labels[:n]])
    for k in range(labels.max() + 1):
        partners = np.unique(image[labels == k])
        assert partners.size == 1 and np.count_nonzero(labels == partners[0]) == np.count_nonzero(labels == k)


# ----------------------------------------------------------------------------- conservation
def test_linear_and_angular_momentum_are_conserved_through_an_oblique_collision():
    cfg = config({"shape": "bpca", "grains": 20, "seed": 1}, {"shape": "bpca", "grains": 12, "seed": 2},
                 {"lever_arm": "contact"}, velocity=3.0, impact_parameter=0.5, seed=4)
    start = collision.build_simulation(cfg).state
    assert start.box.periodic == (False, False, False)                                     # an open box
    sim, series, results = runs.simulate(cfg)
    end = sim.state
    assert results["outcome"] != "missed" and np.ptp(series["contacts"]) > 0
    assert series["kinetic_rotational"].max() > 1e-3 * series["kinetic_translational"][0]   # torques acted
    p0 = momentum(start)
    assert np.linalg.norm(momentum(end) - p0) < 1e-12 * np.linalg.norm(p0)
    origin = np.zeros(3)
    scale = results["projectile_mass"] * 3.0 * (results["target_radius"] + results["projectile_radius"])
    assert np.linalg.norm(angular_momentum(end, origin) - angular_momentum(start, origin)) < 1e-10 * scale
    assert np.linalg.norm(angular_momentum(start, origin)) > 0.1 * scale                  # an oblique impact
    assert results["momentum_error"] < 1e-12


# ----------------------------------------------------------------------------- bad input
BAD = [
    ({"collision": {"velocity": 1.0, "impact_parameter": 1.0}}, r"collision.impact_parameter: expected B = b"),
    ({"collision": {"velocity": 1.0, "impact_parameter": -0.1}}, r"collision.impact_parameter: expected B = b"),
    ({"collision": {"velocity": -1.0}}, "collision.velocity: expected a finite number > 0"),
    ({"collision": {"velocity": 0}}, "collision.velocity: expected a finite number > 0"),
    ({"collision": {}}, "collision.velocity is required"),
    ({"target": {"shape": "cube"}}, "target.shape: expected 'sphere', 'bpca', 'bcca' or 'file', got 'cube'"),
    ({"projectile": {"shape": "sphere", "filling": 0.3}}, "projectile.radius is required for projectile.shape = 'sphere'"),
    ({"target": {"shape": "sphere", "radius": 10}}, "target.filling is required for target.shape = 'sphere'"),
    ({"target": {"shape": "bpca"}}, "target.grains is required for target.shape = 'bpca'"),
    ({"projectile": {"shape": "bcca"}}, "projectile.grains is required for projectile.shape = 'bcca'"),
    ({"target": {"shape": "bcca", "grains": 100}}, "target.grains must be a power of two"),
    ({"target": {"shape": "bpca", "grains": 10, "radius": 5}}, "target.radius does not apply to target.shape = 'bpca'"),
    ({"target": {"shape": "file", "file": "/nonexistent/body.h5"}}, "target.file .* does not exist"),
    ({"impact": {"velocity": 1.0}}, r"section \[impact\] belongs to scenario.kind = 'impact'"),
    ({"scenario": {"kind": "wall"}}, "scenario.kind: expected 'impact' or 'collision' or 'compression', got 'wall'"),
    ({"collision": {"velocity": 1.0, "orientation": "mirror"}, "projectile": {"shape": "bpca", "grains": 12}},
     "mirror.*differ in grains"),
]


@pytest.mark.parametrize("change, message", BAD)
def test_bad_collision_input_names_the_key(change, message):
    raw = {"scenario": {"kind": "collision"}, "target": {"shape": "bpca", "grains": 20},
           "projectile": {"shape": "bpca", "grains": 20}, "collision": {"velocity": 1.0}}
    raw.update(change)
    with pytest.raises(ConfigError, match=message):
        resolve_config(raw, source="test.toml")


def test_bodies_that_overlap_at_the_start_are_refused_naming_the_key():
    with pytest.raises(ConfigError, match=r"collision.distance = 2.0: the bodies overlap at the start"):
        collision.build_simulation(config(distance=2))
    far = collision.build_simulation(config(distance=40)).state       # 40 R between the centres: clear
    assert np.ptp(far.positions[20:, 2]) > 0 and far.positions[20:, 2].mean() - far.positions[:20, 2].mean() > 39 * R


def test_a_bad_collision_configuration_exits_2_naming_the_key(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('[scenario]\nkind = "collision"\n[target]\nshape = "bpca"\ngrains = 4\n'
                    '[projectile]\nshape = "bpca"\ngrains = 4\n[collision]\nvelocity = 1.0\nimpact_parameter = 1.5\n')
    out = subprocess.run([sys.executable, "-m", "adem.cli", "run", str(path), "--out", str(tmp_path / "run")],
                         capture_output=True, text=True)
    assert out.returncode == 2 and "collision.impact_parameter" in out.stderr


# ----------------------------------------------------------------------------- a run folder
TINY = """
[scenario]
kind = "collision"
[target]
shape = "bpca"
grains = 20
[projectile]
shape = "sphere"
radius = 4
filling = 0.25
seed = 2
[collision]
velocity = 5.0
impact_parameter = 0.2
[run]
max_time = 2e-5
observe_every = 200
frame_every = 20000
checkpoint_every = 60000
threads = 1
"""


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("collision")
    path = tmp / "tiny.toml"
    path.write_text(TINY)
    run_dir = str(tmp / "run")
    return str(path), run_dir, runs.start_run(str(path), run_dir, progress=False)


def test_collision_run_folder_holds_every_result(finished):
    _, run_dir, results = finished
    on_disk = rundir.read_json(os.path.join(run_dir, "results.json"))
    assert set(KEYS) <= set(on_disk) and set(on_disk) == set(results)
    assert on_disk["outcome"] in ("sticking", "bouncing", "fragmentation", "mass_transfer")
    assert on_disk["outcome_final"] is True and on_disk["steps"] < 2e-5 / 2.5e-11     # stopped by the outcome
    masses = np.array(on_disk["fragment_masses"])
    assert np.all(np.diff(masses) <= 0) and on_disk["n_fragments"] == masses.size
    assert on_disk["largest_fraction"] == pytest.approx(masses[0] / masses.sum(), rel=1e-12)
    assert masses.sum() == pytest.approx(on_disk["target_mass"] + on_disk["projectile_mass"], rel=1e-12)
    f_gro = (masses[0] - on_disk["target_mass"]) / on_disk["projectile_mass"]
    assert on_disk["growth_efficiency"] == pytest.approx(f_gro, rel=1e-12)
    assert (on_disk["restitution"] is None) == (on_disk["outcome"] != "bouncing")
    assert on_disk["energy"]["budget_error"] < 1e-3 and on_disk["energy"]["dissipated"]["total"] > 0
    assert on_disk["coordination_initial"] > 1.5 and 0 < on_disk["filling_largest"] < 1
    assert on_disk["target_grains"] == 20 and on_disk["projectile_grains"] == round(0.25 * 4**3)
    for name in ("config.toml", "provenance.json", "log.txt", "timeseries.csv", "final.h5", "status.json"):
        assert os.path.exists(os.path.join(run_dir, name)), name
    for plot in ("snapshots", "energy", "fragments"):
        assert os.path.getsize(os.path.join(run_dir, "plots", f"{plot}.png")) > 1000
    assert rundir.read_json(os.path.join(run_dir, "provenance.json"))["scenario"] == "collision"
    final = adem.Simulation.load(os.path.join(run_dir, "final.h5"))
    assert final.step == on_disk["steps"]


def test_collision_summary_reads_every_headline_from_results_json(finished):
    from adem.experiments.summary import summary_lines

    _, run_dir, _ = finished
    on_disk = rundir.read_json(os.path.join(run_dir, "results.json"))
    text = "\n".join(summary_lines("collision", on_disk))
    assert "not in the results" not in text and f"outcome: {on_disk['outcome']}" in text
    assert "growth efficiency f_gro:" in text and "m/s, B = 0.2" in text


def test_collision_run_analyses_again_and_resumes_after_a_kill(finished, tmp_path):
    _, run_dir, results = finished
    timing = ("grain_steps_per_second",)
    same = lambda a, b: {k: v for k, v in a.items() if k not in timing} == {k: v for k, v in b.items() if k not in timing}  # noqa: E731
    again = runs.analyze_run(run_dir, plots=False)
    assert json.loads(json.dumps(rundir.strict(again))) == rundir.read_json(os.path.join(run_dir, "results.json"))
    assert same(runs.resume_run(run_dir, progress=False), results)             # finished: re-analysed
    killed = str(tmp_path / "killed")
    step = cut_off(run_dir, killed)                                            # as a kill leaves it
    checkpoints = sorted(os.listdir(os.path.join(killed, "checkpoints")))
    assert int(checkpoints[-1][5:17]) < step                                  # it goes back and runs again
    resumed = runs.resume_run(killed, progress=False)
    assert same(resumed, results)
    a, b = (adem.Simulation.load(os.path.join(d, "final.h5")).state for d in (run_dir, killed))
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.velocities, b.velocities)


def test_collision_frames_export_for_ovito_and_paraview(finished, tmp_path):
    _, run_dir, _ = finished
    n_frames = len(rundir.frame_paths(os.path.join(run_dir, "frames")))
    dump = str(tmp_path / "frames.dump")
    cli = [sys.executable, "-m", "adem.cli", "export", run_dir]
    out = subprocess.run(cli + ["--format", "lammps-dump", "--output", dump], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert open(dump).read().count("ITEM: TIMESTEP") == n_frames
    out = subprocess.run(cli + ["--format", "vtk", "--output", str(tmp_path / "vtk")], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert len(os.listdir(tmp_path / "vtk")) == n_frames


# ----------------------------------------------------------------------------- a study
FOUR_GRAINS = """
[scenario]
kind = "collision"
[target]
shape = "bpca"
grains = 4
[projectile]
shape = "bpca"
grains = 4
"""

STUDY_BASE = FOUR_GRAINS + """\
[collision]
velocity = 1.0
stop_window = 0.5
[run]
max_time = 1.5e-5
observe_every = 200
frame_every = 100000
checkpoint_every = 400000
"""

STUDY = """
[study]
base = "base.toml"
velocity = [0.5, 5.0]
impact_parameter = [0.0, 0.5]
seed = [1, 2]
"""


def test_a_collision_study_maps_outcomes_in_v_and_b_with_seeds_as_replicas(tmp_path):
    pytest.importorskip("dask.distributed")
    from adem import study_plots
    from adem.experiments import study

    (tmp_path / "base.toml").write_text(STUDY_BASE)
    (tmp_path / "study.toml").write_text(STUDY)
    s = study.load_study(str(tmp_path / "study.toml"))
    assert s.kind == "collision" and s.axes == ["collision.velocity", "collision.impact_parameter", "collision.seed"]
    assert s.points[0].name == "main-v0.50-B0.00-seed1"
    out = str(tmp_path / "out")
    summary = study.run_study(str(tmp_path / "study.toml"), out, workers=2, progress=False)
    assert not summary["failed"] and len(summary["finished"]) == 8
    rows = study.study_table(s, out)
    assert {"velocity", "impact_parameter", "seed", "outcome", "growth_efficiency"} <= set(rows[0])
    report = open(os.path.join(out, "report.md")).read()
    assert "## Outcomes" in report and "plots/outcome_map.png" in report
    assert "plots/growth_efficiency_vs_velocity.png" in report
    for name in ("outcome_map", "growth_efficiency_vs_velocity"):
        assert os.path.getsize(os.path.join(out, "plots", f"{name}.png")) > 1000
    pair = [r["growth_efficiency"] for r in rows if r["velocity"] == 5.0 and r["impact_parameter"] == 0.0]
    mean, error, n = study_plots.replica_mean(pair)
    assert n == 2 and mean == pytest.approx(np.mean(pair)) and error == pytest.approx(abs(pair[0] - pair[1]) / 2)
    assert f"{mean:.4g} ± {error:.2g}" in report
    slow = [r["outcome"] for r in rows if r["velocity"] == 0.5 and r["impact_parameter"] == 0.0]
    assert slow == ["sticking", "sticking"]


@pytest.mark.parametrize("axis, message", [("filling = [0.2]", "unknown axis key 'filling'"),
                                           ('"impact.velocity" = [1.0]', "belongs to scenario.kind = 'impact'")])
def test_a_collision_study_refuses_the_impact_axes(tmp_path, axis, message):
    from adem.experiments import study

    (tmp_path / "base.toml").write_text(STUDY_BASE)
    (tmp_path / "study.toml").write_text(f'[study]\nbase = "base.toml"\n{axis}\n')
    with pytest.raises(study.StudyError, match=message):
        study.load_study(str(tmp_path / "study.toml"))


# ----------------------------------------------------------------------------- the cuda backend
CUDA_BASE = FOUR_GRAINS + """\
[collision]
velocity = {v}
gap = 0.02
impact_parameter = 0.3
[run]
dt = 5e-11
max_time = 1e-8
stop_when_settled = false
observe_every = 50
frame_every = 100
checkpoint_every = 200
backend = "{backend}"
"""


def _numbers(tree, prefix=""):
    """Every number of a results tree by its dotted name (lists by index)."""
    items = tree.items() if isinstance(tree, dict) else enumerate(tree)
    out = {}
    for k, v in items:
        if isinstance(v, (dict, list)):
            out.update(_numbers(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def test_collisions_run_as_one_cuda_ensemble_like_on_the_cpu(tmp_path):
    """Two collisions (4-grain BPCA, 200 steps) as one ensemble on the cuda backend (Numba's
    CUDA simulator here) give the cpu backend's results to round-off."""
    pytest.importorskip("numba_cuda")
    paths = {}
    for backend in ("cpu", "cuda"):
        for v in (0.3, 2.0):
            paths[backend, v] = tmp_path / f"{backend}-{v}.toml"
            paths[backend, v].write_text(CUDA_BASE.format(v=v, backend=backend))
    cpu = {v: runs.start_run(str(paths["cpu", v]), str(tmp_path / f"cpu-{v}"), progress=False) for v in (0.3, 2.0)}
    gpu = runs.run_ensemble([(str(paths["cuda", v]), str(tmp_path / f"cuda-{v}")) for v in (0.3, 2.0)])
    for v in (0.3, 2.0):
        a, b = _numbers(cpu[v]), _numbers(gpu[str(tmp_path / f"cuda-{v}")])
        assert a.keys() == b.keys() and a["steps"] == b["steps"] == 200
        for name, x in a.items():
            if isinstance(x, float) and name != "grain_steps_per_second":
                assert b[name] == pytest.approx(x, rel=1e-9, abs=1e-12 * max(1.0, abs(x))), name
            elif name != "grain_steps_per_second":
                assert b[name] == x, name
