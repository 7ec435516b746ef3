"""SIGINT and SIGTERM during ``adem run`` and ``adem resume`` (issue 26): a checkpoint at
the step the run stopped at (the next check step), status "interrupted", one line saying
how to resume, exit code 130 / 143 and no traceback; the resumed run equals an
uninterrupted one bit for bit."""
import os
import signal
import subprocess
import sys
import time

import pytest

from adem.experiments import rundir, runs
from helpers import TINY_RUN_TOML, assert_same_finished_runs, timeseries_rows

pytestmark = pytest.mark.usefixtures("no_figures")   # (conftest.py)

OBSERVE_EVERY = 1000    # TINY_RUN_TOML's run.observe_every: the check step
STEPS = 100_000


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    """The configuration (checkpoints only at step 0 and at an interrupt) and its
    uninterrupted run folder."""
    tmp = tmp_path_factory.mktemp("interrupt")
    config = tmp / "tiny.toml"
    config.write_text(TINY_RUN_TOML.format(max_time=STEPS * 5e-11, frame_every=50_000, checkpoint_every=10**9))
    run_dir = str(tmp / "straight")
    runs.start_run(str(config), run_dir, progress=False)
    return str(config), run_dir


def _interrupt(command: str, argv: list, run_dir: str, signum: int, rows: int) -> int:
    """Start ``adem COMMAND ARGV --quiet``, send ``signum`` once the time series has ``rows``
    rows (the engine is stepping), check what it says and leaves; returns the step it
    stopped at."""
    proc = subprocess.Popen([sys.executable, "-m", "adem.cli", command, *argv, "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while timeseries_rows(run_dir) < rows and proc.poll() is None and time.time() < deadline:
        time.sleep(0.02)
    proc.send_signal(signum)
    out, err = proc.communicate(timeout=120)
    name = signal.Signals(signum).name
    assert proc.returncode == 128 + signum, (proc.returncode, err)
    assert "Traceback" not in err and out == ""
    last = err.strip().splitlines()[-1]
    assert last.startswith(f"adem {command}: interrupted by {name} at step ")
    assert last.endswith(f"continue with: adem resume {run_dir}")

    status = rundir.read_json(os.path.join(run_dir, "status.json"))
    step = status["step"]
    assert status["state"] == "interrupted" and 0 < step < STEPS and step % OBSERVE_EVERY == 0
    checkpoints = sorted(os.listdir(os.path.join(run_dir, "checkpoints")))
    assert checkpoints[-1] == f"step_{step:012d}.h5", "a checkpoint at the interrupt (not only at step 0)"
    assert rundir.read_timeseries(os.path.join(run_dir, "timeseries.csv"))["step"][-1] == step
    assert f"interrupted by {name} at step {step}" in open(os.path.join(run_dir, "log.txt")).read()
    return step


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_an_interrupted_run_checkpoints_where_it_stopped_and_resumes_bitwise(straight, tmp_path, signum):
    """Interrupted in ``adem run``, then again in ``adem resume``, then resumed to the end."""
    config, straight_dir = straight
    run_dir = str(tmp_path / "run")
    first = _interrupt("run", [config, "--out", run_dir], run_dir, signum, rows=10)       # step ≥ 9000
    step = _interrupt("resume", [run_dir], run_dir, signum, rows=first // OBSERVE_EVERY + 10)
    assert step > first and f"resuming from step {first}" in open(os.path.join(run_dir, "log.txt")).read()

    resumed = runs.resume_run(run_dir, progress=False)
    assert f"resuming from step {step}" in open(os.path.join(run_dir, "log.txt")).read()
    expected = assert_same_finished_runs(straight_dir, run_dir, STEPS)
    assert rundir.strict({**resumed, "grain_steps_per_second": None}) == {**expected, "grain_steps_per_second": None}
