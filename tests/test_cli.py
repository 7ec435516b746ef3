"""The command line as a new user meets it (issue 26): help and descriptions, --version,
one-line errors (exit code 2, no traceback) for files that do not exist or are not what
they should be, a run that fails before its first step and its retry, ``adem show``, the
summary with units, strict results.json and the time series' units."""
import json
import math
import os
import re
import subprocess
import sys
from importlib import metadata

import numpy as np
import pytest

import adem
from adem import cli
from adem.experiments import collision, compression, impact, rundir, runs
from adem.experiments.summary import number, quantity, summary_lines
from helpers import TINY_RUN_TOML

pytestmark = pytest.mark.usefixtures("no_figures")   # (conftest.py)


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("cli")
    config = tmp / "tiny.toml"
    config.write_text(TINY_RUN_TOML.format(max_time=2e-6, frame_every=20_000, checkpoint_every=20_000))
    run_dir = str(tmp / "run")
    runs.start_run(str(config), run_dir, progress=False)
    return str(config), run_dir


def _main(capsys, *argv):
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


# ----------------------------------------------------------------------------- help and version
def test_help_names_every_scenario_and_every_command_and_argument_is_described(capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(["--help"])
    assert exit_.value.code == 0
    top = capsys.readouterr().out
    for kind in runs.SCENARIOS:
        assert re.search(rf"^\s+{kind}\s+\S", top, re.M), f"the top-level help does not describe {kind}"
    commands = next(a for a in cli.parser()._actions if a.dest == "command").choices
    assert {"build", "run", "resume", "analyze", "show", "plot", "export", "study"} <= set(commands)
    for name, sub in commands.items():
        assert sub.description and len(sub.description) > 40, f"adem {name} has no description"
        for action in sub._actions:
            assert action.help, f"adem {name} {action.dest} has no help text"


def test_version_comes_from_the_package_metadata(capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(["--version"])
    assert exit_.value.code == 0
    try:
        expected = metadata.version("adhesive-dem")
    except metadata.PackageNotFoundError:
        expected = adem.__version__
    assert capsys.readouterr().out.strip() == f"adem {expected}"


# ----------------------------------------------------------------------------- bad files
def _bad_inputs(tmp_path):
    text = tmp_path / "notes.txt"
    text.write_text("not a body, not TOML = = \n")
    file_body = tmp_path / "file-body.toml"
    file_body.write_text(TINY_RUN_TOML.format(max_time=1e-6, frame_every=1000, checkpoint_every=1000)
                         .replace("[aggregate]\n", f"[aggregate]\nfile = {json.dumps(str(text))}\n"))
    missing, folder = str(tmp_path / "missing"), str(tmp_path / "out")
    return [
        (("run", missing + ".toml", "--out", folder, "--quiet"), "no such configuration file"),
        (("run", str(text), "--out", folder, "--quiet"), "not valid TOML"),
        (("run", str(file_body), "--out", folder, "--quiet"), "not an adem body file"),
        (("study", missing + ".toml", "--out", folder), "no such study file"),
        (("export", missing + ".h5", "--format", "lammps-data", "--output", folder), "no such body file"),
        (("export", str(text), "--format", "lammps-data", "--output", folder), "not HDF5"),
        *[((command, missing), "no such run folder") for command in ("resume", "analyze", "show", "plot")],
        *[((command, str(text)), "not a folder") for command in ("resume", "analyze", "show", "plot")],
        *[((command, str(tmp_path)), "not a run folder") for command in ("resume", "analyze", "show", "plot")],
    ]


def test_a_missing_or_wrong_file_gives_one_line_and_exit_code_2(tmp_path, capsys):
    for argv, message in _bad_inputs(tmp_path):
        code, out, err = _main(capsys, *argv)
        assert code == 2, (argv, code, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"adem {argv[0]}: error: ") and message in lines[0], (argv, err)


def test_one_line_and_no_traceback_in_a_real_process(tmp_path):
    out = subprocess.run([sys.executable, "-m", "adem.cli", "export", str(tmp_path / "none.h5"), "--format",
                          "lammps-data", "--output", str(tmp_path / "x.data")], capture_output=True, text=True)
    assert out.returncode == 2 and out.stderr.count("\n") == 1 and "Traceback" not in out.stderr


# ----------------------------------------------------------------------------- failing before the first step
def test_a_run_that_fails_before_its_first_step_logs_it_and_its_folder_is_taken_over(tmp_path, capsys):
    good = TINY_RUN_TOML.format(max_time=1e-7, frame_every=1000, checkpoint_every=1000)
    (tmp_path / "bad.toml").write_text(good.replace("dt = 5e-11", "dt = 5e-9"))      # far too large a step
    (tmp_path / "good.toml").write_text(good)
    run_dir = str(tmp_path / "run")
    code, _, err = _main(capsys, "run", str(tmp_path / "bad.toml"), "--out", run_dir, "--quiet")
    assert code == 2 and "dt = 5e-09 s is too large" in err and len(err.strip().splitlines()) == 1
    status = rundir.read_json(os.path.join(run_dir, "status.json"))
    assert status["state"] == "failed" and status["step"] is None and "dt = 5e-09 s is too large" in status["error"]
    assert "stopped before the first step: ValueError: dt = 5e-09 s is too large" in open(
        os.path.join(run_dir, "log.txt")).read()
    code, _, err = _main(capsys, "resume", run_dir)
    assert code == 2 and "stopped before its first step" in err and "adem run" in err
    code, out, err = _main(capsys, "run", str(tmp_path / "good.toml"), "--out", run_dir, "--quiet")   # no --force
    assert code == 0, err
    assert rundir.read_json(os.path.join(run_dir, "status.json"))["state"] == "finished"
    assert "too large" not in open(os.path.join(run_dir, "log.txt")).read(), "the failed run's folder was replaced"
    code, _, err = _main(capsys, "run", str(tmp_path / "good.toml"), "--out", run_dir, "--quiet")
    assert code == 2 and "--force" in err, "a run that did start is never replaced without --force"


# ----------------------------------------------------------------------------- what a finished run says
def test_show_prints_the_summary_from_results_json_without_recomputing(finished, capsys, monkeypatch):
    _, run_dir = finished

    def refuse(*args, **kwargs):
        raise AssertionError("adem show recomputed something")

    for module in (impact, collision, compression):
        monkeypatch.setattr(module, "measure", refuse)
    monkeypatch.setattr(runs, "analyze_run", refuse)
    code, out, err = _main(capsys, "show", run_dir)
    assert code == 0, err
    results = rundir.read_json(os.path.join(run_dir, "results.json"))
    assert f"impact run {run_dir}" in out
    assert f"{results['filling_initial']:.4f} → {results['filling_final']:.4f}" in out
    assert re.search(r"body length L/L0: [0-9.]+ \(L0 = [0-9.]+ µm, L = [0-9.]+ µm\)", out)
    assert re.search(r"wave speed: [0-9.]+ ± [0-9.]+ m/s", out) or "wave speed: —" in out
    assert re.search(r"speed: \d(\.\d+)?e\d+ grain-steps/s", out), out
    assert "not in the results" not in out and "e+0" not in out


def test_summary_numbers_are_readable():
    assert number(15300452.835622445) == "1.53e7" and number(0.000123) == "1.23e-4" and number(None) == "—"
    assert number(0.5846) == "0.585" and number(float("nan")) == "—" and number(5e4) == "5e4"
    assert number(123.4) == "123" and number(-2.5e-9) == "-2.5e-9"
    assert quantity(2.275e-5, "s") == "22.8 µs" and quantity(3.2e4, "Pa") == "32 kPa" and quantity(0, "J") == "0 J"
    lines = summary_lines("impact", {"n_grains": 5})
    assert any(line.endswith("grains: 5") for line in lines) and any("not in the results" in line for line in lines)


def test_results_json_is_strict_json(finished, tmp_path):
    _, run_dir = finished
    text = open(os.path.join(run_dir, "results.json")).read()

    def no_constants(name):
        raise ValueError(f"results.json holds {name}, which is not JSON")

    json.loads(text, parse_constant=no_constants)
    path = str(tmp_path / "x.json")
    rundir.write_json(path, {"a": math.nan, "b": [1.0, math.inf, -math.inf], "c": np.array([np.nan, 2.0]),
                             "d": np.float64("nan"), "e": (np.int64(3), True, None, "s")})
    assert rundir.read_json(path) == {"a": None, "b": [1.0, None, None], "c": [None, 2.0], "d": None,
                                      "e": [3, True, None, "s"]}
    json.dumps(rundir.strict(runs.analyze_run(run_dir, plots=False)), allow_nan=False)


def test_the_time_series_says_its_units(finished):
    _, run_dir = finished
    units = rundir.read_json(os.path.join(run_dir, "timeseries.units.json"))
    series = rundir.read_timeseries(os.path.join(run_dir, "timeseries.csv"))
    assert list(units) == list(series) == impact.COLUMNS and series["step"].size > 1
    assert units["time"] == "s" and units["kinetic_translational"] == "J" and units["wall_force_z"] == "N"
    for module in (impact, collision, compression):
        assert set(module.COLUMNS) <= set(runs.UNITS), f"{module.KIND}: a time-series column without a unit"


def test_a_run_says_when_it_compiles_and_what_it_does_unless_quiet(tmp_path, capsys, monkeypatch):
    """The first run compiles for minutes: it says so (when Numba's cache lacks the kernels)."""
    run = next(argv for argv, _ in _bad_inputs(tmp_path) if "file-body.toml" in argv[1])[:4]  # fails in the build
    for cached, quiet in ((False, False), (True, False), (False, True)):
        monkeypatch.setattr(runs, "_kernels_cached", lambda: cached)
        code, _, err = _main(capsys, *run, *(["--quiet"] if quiet else []))
        assert code == 2
        assert ("compiling the engine's kernels" in err) == (not cached and not quiet), err
        assert ("building the body and the wall" in err) == (not quiet)
    assert runs._kernels_cached() in (True, False, None)
