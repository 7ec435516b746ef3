"""Parameter studies on Dask (adem.experiments.study): the study file, the collected table and
fits, the plots, resuming a killed study, failing points, and an external scheduler."""
import csv
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("dask.distributed")
pq = pytest.importorskip("pyarrow.parquet")

from adem.experiments import impact, rundir, study  # noqa: E402
from helpers import TINY_RUN_TOML  # noqa: E402

TINY = TINY_RUN_TOML.format(max_time=2e-6, frame_every=10000, checkpoint_every=20000)

STUDY = """
[study]
base = "base.toml"
velocity = [0.1, 0.2, 0.3]
filling = [0.2]

[study.series.gamma]
surface_energy = [0.01]
velocity = 0.2
filling = 0.2
"""

NAMES = ["main-v0.10-phi0.20", "main-v0.20-phi0.20", "main-v0.30-phi0.20", "gamma-gamma0.01-v0.20-phi0.20"]
PLOTS = ["filling_vs_velocity", "length_ratio_vs_velocity", "profile_fit_vs_velocity", "wave_speed",
         "compaction_vs_surface_energy", "held_together_vs_surface_energy"]
TIMING = {"grain_steps_per_second"}    # the only column that depends on the wall clock
BIN = os.path.dirname(sys.executable)


def _write(directory, text, name="study.toml"):
    (directory / "base.toml").write_text(TINY)
    path = directory / name
    path.write_text(text)
    return str(path)


def _cli(*args, **kwargs):
    return subprocess.run([sys.executable, "-m", "adem.cli", "study", *args], capture_output=True, text=True,
                          timeout=300, **kwargs)


def _table(out_dir):
    return pq.read_table(os.path.join(out_dir, "results.parquet")).to_pydict()


def _assert_same_table(a, b):
    assert list(a) == list(b)
    for column in a:
        if column not in TIMING:
            assert a[column] == b[column], column


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The study run once, uninterrupted, on the default local cluster (2 workers × 1 thread)."""
    tmp = tmp_path_factory.mktemp("study")
    path = _write(tmp, STUDY)
    out = str(tmp / "out")
    summary = study.run_study(path, out, workers=2, threads_per_worker=1, progress=False)
    return path, out, summary


# ----------------------------------------------------------------------------- the study file
def test_study_file_points_and_names(tmp_path):
    s = study.load_study(_write(tmp_path, STUDY))
    assert [p.name for p in s.points] == NAMES
    assert s.axes == ["impact.velocity", "aggregate.filling", "material.surface_energy"]
    assert s.columns == ["velocity", "filling", "surface_energy"]                 # impact.STUDY.axes
    assert study.ALIASES == study.KIND_ALIASES["impact"] == impact.STUDY.axes      # the former names
    config = s.point_config(s.points[3], threads=1)
    assert config["material"]["surface_energy"] == 0.01 and config["impact"]["velocity"] == 0.2
    assert config["run"]["threads"] == 1 and config["aggregate"]["length"] == 30
    dotted = study.load_study(_write(tmp_path, '[study]\nbase = "base.toml"\n"impact.velocity" = [0.1, 0.5]\n'
                                     '[study.base_overrides]\n"run.max_time" = 1e-6\n', "dotted.toml"))
    assert [p.name for p in dotted.points] == ["main-v0.10", "main-v0.50"]
    assert dotted.point_config(dotted.points[1])["run"]["max_time"] == 1e-6


@pytest.mark.parametrize("text, words", [
    ('[study]\nbase = "base.toml"\nspeed = [0.1, 0.2]\n', ["'speed'", "velocity"]),
    ('[study]\nbase = "base.toml"\n"impact.speed" = [0.1]\n', ["'impact.speed'", "wall_lattice"]),
    ('[study]\nbase = "base.toml"\nvelocity = 0.1\n', ["velocity", "must be a list"]),
    ('[study]\nbase = "base.toml"\nvelocity = []\n', ["velocity", "empty"]),
    ('[study]\nbase = "base.toml"\n[study.series.a]\ncolour = 1\n', ["'colour'", "series.a"]),
    ('[study]\nbase = "missing.toml"\nvelocity = [0.1]\n', ["missing.toml"]),
    ('[study]\nbase = "base.toml"\n', ["no axes"]),
])
def test_study_file_errors_name_the_key(tmp_path, text, words):
    with pytest.raises(study.StudyError) as err:
        study.load_study(_write(tmp_path, text))
    for word in words:
        assert word in str(err.value)


def test_run_point_reports_a_failure_instead_of_raising(tmp_path):
    out = study.run_point(str(tmp_path / "nothing.toml"), str(tmp_path / "run"))
    assert out["state"] == "failed" and "no such configuration file" in out["error"]


# ----------------------------------------------------------------------------- 1. table, fits, plots
def test_study_collects_table_fits_and_plots(reference):
    _, out, summary = reference
    assert summary["finished"] == NAMES and summary["failed"] == {} and sorted(summary["ran"]) == sorted(NAMES)
    table = _table(out)
    assert table["name"] == NAMES and table["series"] == ["main"] * 3 + ["gamma"]
    assert table["velocity"] == [0.1, 0.2, 0.3, 0.2] and table["surface_energy"] == [0.025] * 3 + [0.01]
    assert "wave.front" not in table and "profile_initial.phi" not in table     # arrays are skipped
    for k, name in enumerate(NAMES):
        results = rundir.read_json(os.path.join(out, "runs", name, "results.json"))
        assert table["filling_final"][k] == results["filling_final"]
        assert table["profile_fit.slope_a"][k] == results["profile_fit"]["slope_a"]
        assert table["energy.budget_error"][k] == results["energy"]["budget_error"]
        assert table["wave.mean_speed"][k] == results["wave"]["mean_speed"]
        assert "threads = 1" in open(os.path.join(out, "runs", name, "config.toml")).read()
    with open(os.path.join(out, "results.csv")) as fh:
        rows = list(csv.DictReader(fh))
    assert [r["name"] for r in rows] == NAMES
    assert [float(r["filling_final"]) for r in rows] == table["filling_final"]      # repr: exact round trip

    fits = rundir.read_json(os.path.join(out, "fits.json"))["fits"]
    assert {f["quantity"] for f in fits} == set(impact.FIT_QUANTITIES) and len(fits) == 4
    v = np.array(table["velocity"][:3])
    for f in fits:
        assert f["series"] == "main" and f["filling"] == 0.2 and f["n"] == 3
        y = np.array(table[f["quantity"]][:3])
        (slope, intercept), cov = np.polyfit(v, y, 1, cov=True)
        assert f["slope"] == pytest.approx(slope, rel=1e-9, abs=1e-15)
        assert f["intercept"] == pytest.approx(intercept, rel=1e-9)
        assert f["slope_error"] == pytest.approx(np.sqrt(cov[0, 0]), rel=1e-9)
        assert f["intercept_error"] == pytest.approx(np.sqrt(cov[1, 1]), rel=1e-9)
    law = next(f for f in fits if f["quantity"] == "filling_final")
    assert law["alpha"] == law["slope"] and law["phi0_bar"] == law["intercept"] and law["alpha"] > 0
    with open(os.path.join(out, "fits.csv")) as fh:
        assert len(list(csv.DictReader(fh))) == 4

    for plot in PLOTS:
        for ext in ("png", "pdf"):
            assert os.path.getsize(os.path.join(out, "plots", f"{plot}.{ext}")) > 1000, plot
    report = open(os.path.join(out, "report.md")).read()
    assert "⟨φ̄⟩₀" in report and "plots/filling_vs_velocity.png" in report and "4 finished, 0 failed" in report


def test_a_study_without_gamma_axis_skips_those_plots(reference, tmp_path):
    path, out, _ = reference
    s = study.load_study(path)
    s.series.pop("gamma")
    s.points = s.points[:3]
    target = tmp_path / "collected"
    target.mkdir()
    os.symlink(os.path.join(out, "runs"), target / "runs")
    collected = study.collect_study(s, str(target))
    assert collected["rows"] == 3
    assert any("surface_energy axis" in n for n in collected["notes"])
    assert not os.path.exists(target / "plots" / "compaction_vs_surface_energy.png")
    assert os.path.exists(target / "plots" / "filling_vs_velocity.png")


# ----------------------------------------------------------------------------- 2. killed and resumed
def test_killed_study_resumes_only_the_unfinished_points(reference, tmp_path):
    path, ref_out, _ = reference
    out = str(tmp_path / "out")
    args = [sys.executable, "-m", "adem.cli", "study", path, "--out", out, "--workers", "2",
            "--threads-per-worker", "1", "--quiet"]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)

    def states():
        return {n: rundir.read_status(os.path.join(out, "runs", n)).get("state") for n in NAMES}

    deadline = time.monotonic() + 180
    while "finished" not in states().values():
        assert proc.poll() is None and time.monotonic() < deadline, "no point finished"
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    for _ in range(200):     # the local cluster's workers go down with the study; make sure of it
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.1)
    else:
        os.killpg(proc.pid, signal.SIGKILL)
    at_kill = states()
    finished = [n for n, s in at_kill.items() if s == "finished"]  # "finished": results.json is written
    running = [n for n, s in at_kill.items() if s == "running"]
    assert finished and len(finished) < len(NAMES)
    mtimes = {n: os.stat(os.path.join(out, "runs", n, "results.json")).st_mtime_ns for n in finished}
    log_size = os.path.getsize(os.path.join(out, "study.log"))

    done = _cli(path, "--out", out, "--workers", "2", "--threads-per-worker", "1", "--quiet")
    assert done.returncode == 0, done.stderr
    assert {n: os.stat(os.path.join(out, "runs", n, "results.json")).st_mtime_ns for n in finished} == mtimes
    with open(os.path.join(out, "study.log")) as fh:
        fh.seek(log_size)
        second = fh.read()
    for name in NAMES:
        if name in finished:
            assert f"skip {name} (finished)" in second and f"finished {name}" not in second
        else:
            assert f"finished {name}" in second
    for name in running:
        assert f"resume {name}" in second
        assert "resuming from step" in open(os.path.join(out, "runs", name, "log.txt")).read()
    _assert_same_table(_table(out), _table(ref_out))


# ----------------------------------------------------------------------------- 3. a failing point
def test_an_invalid_point_fails_alone_and_is_retried_on_request(tmp_path):
    path = _write(tmp_path, '[study]\nbase = "base.toml"\nvelocity = [0.2]\nfilling = [0.2, 0.9]\n')
    out = str(tmp_path / "out")
    good, bad = "main-v0.20-phi0.20", "main-v0.20-phi0.90"
    summary = study.run_study(path, out, workers=2, threads_per_worker=1, progress=False)
    assert summary["finished"] == [good] and list(summary["failed"]) == [bad]
    error = summary["failed"][bad]["error"]
    assert "aggregate.filling" in error and "0.9" in error and bad in error
    assert rundir.read_json(os.path.join(out, "failures.json"))[bad]["error"] == error
    assert _table(out)["name"] == [good]
    assert bad in open(os.path.join(out, "report.md")).read()
    mtime = os.stat(os.path.join(out, "runs", good, "results.json")).st_mtime_ns

    again = study.run_study(path, out, progress=False)                   # skipped, not rerun
    assert again["ran"] == [] and sorted(again["skipped"]) == [good, bad] and list(again["failed"]) == [bad]
    assert f"skip {bad} (failed earlier" in open(os.path.join(out, "study.log")).read()

    retry = _cli(path, "--out", out, "--retry-failed", "--quiet")        # rerun, still failing
    assert retry.returncode == 1 and "aggregate.filling" in retry.stdout
    log = open(os.path.join(out, "study.log")).read()
    assert f"retry {bad}" in log and log.count(f"failed {bad}: ConfigError") == 2
    assert os.stat(os.path.join(out, "runs", good, "results.json")).st_mtime_ns == mtime


# ----------------------------------------------------------------------------- 4. external scheduler
def test_an_external_scheduler_and_worker_give_the_same_row(reference, tmp_path):
    """One point of the reference study, run on an external scheduler and worker: its row is the
    reference's row of that point (the reference's surface_energy axis aside)."""
    _, ref_out, _ = reference
    path = _write(tmp_path, '[study]\nbase = "base.toml"\nvelocity = [0.2]\nfilling = [0.2]\n', "one.toml")
    scheduler_file = str(tmp_path / "scheduler.json")
    logs = open(tmp_path / "dask.log", "w")
    procs = [subprocess.Popen([os.path.join(BIN, "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0",
                               "--no-dashboard", "--scheduler-file", scheduler_file], stdout=logs, stderr=logs)]
    try:
        deadline = time.monotonic() + 60
        while not os.path.exists(scheduler_file):
            assert procs[0].poll() is None and time.monotonic() < deadline, "the scheduler did not start"
            time.sleep(0.1)
        time.sleep(0.2)
        address = json.load(open(scheduler_file))["address"]
        procs.append(subprocess.Popen([os.path.join(BIN, "dask"), "worker", address, "--nworkers", "1",
                                       "--nthreads", "1", "--resources", f"{study.RESOURCE}=1", "--no-dashboard"],
                                      stdout=logs, stderr=logs))
        out = str(tmp_path / "out")
        done = _cli(path, "--out", out, "--scheduler", address, "--threads-per-worker", "1", "--quiet")
        assert done.returncode == 0, done.stderr
        assert f"scheduler {address}" in open(os.path.join(out, "study.log")).read()
        ref = _table(ref_out)
        k = ref["name"].index(NAMES[1])
        row = _table(out)
        assert row["name"] == [NAMES[1]]
        assert set(row) == set(ref) - {"surface_energy"}
        for column in row:
            if column not in TIMING:
                assert row[column] == [ref[column][k]], column
    finally:
        for proc in reversed(procs):
            proc.terminate()
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        logs.close()
