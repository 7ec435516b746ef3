"""A collision run from TOML with the JKR + Wada law (issue 27, "Done when"): ``adem run``
killed with SIGKILL after a periodic checkpoint, continued with ``adem resume``, ends bit
for bit as an uninterrupted run (final state, time series, results.json but for timing);
results.json records the law and the run log names it."""
import os
import signal
import subprocess
import sys
import time

import pytest

from adem.experiments import rundir, runs
from helpers import assert_same_finished_runs

pytestmark = pytest.mark.usefixtures("no_figures")   # (conftest.py)

STEPS = 30_000
CHECKPOINT_EVERY = 5000
TOML = f"""
[scenario]
kind = "collision"
[contact]
normal = "jkr"
friction = "wada"
rolling_stiffness_scale = 8.0
[target]
shape = "bpca"
grains = 16
[projectile]
shape = "bpca"
grains = 16
[collision]
velocity = 2.0
gap = 0.2
[run]
dt = 2e-10          # 1/60 of the JKR normal oscillation period of two silica grains (11.9 ns)
max_time = {STEPS * 2e-10}
stop_when_settled = false
observe_every = 500
frame_every = 10000
checkpoint_every = {CHECKPOINT_EVERY}
threads = 2
"""


def _adem(*argv):
    return [sys.executable, "-m", "adem.cli", *argv, "--quiet"]


def _checkpoint_steps(run_dir) -> list:
    directory = os.path.join(run_dir, "checkpoints")
    names = os.listdir(directory) if os.path.isdir(directory) else []
    return sorted(int(name[5:17]) for name in names if name.startswith("step_") and name.endswith(".h5"))


def test_jkr_wada_collision_resumes_bitwise_after_sigkill(tmp_path):
    config = tmp_path / "jkr.toml"
    config.write_text(TOML)
    straight = str(tmp_path / "straight")
    runs.start_run(str(config), straight, progress=False)

    killed = str(tmp_path / "killed")
    proc = subprocess.Popen(_adem("run", str(config), "--out", killed), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    while not any(step >= CHECKPOINT_EVERY for step in _checkpoint_steps(killed)) and proc.poll() is None \
            and time.time() < deadline:
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the run finished before it could be killed"
    status = rundir.read_json(os.path.join(killed, "status.json"))
    assert status["state"] == "running" and not os.path.exists(os.path.join(killed, "results.json"))
    periodic = max(_checkpoint_steps(killed))
    assert CHECKPOINT_EVERY <= periodic < STEPS

    resume = subprocess.run(_adem("resume", killed), capture_output=True, text=True, timeout=300)
    assert resume.returncode == 0, resume.stderr
    log = open(os.path.join(killed, "log.txt")).read()
    assert "contact law: normal = 'jkr', friction = 'wada'" in log
    assert f"resuming from step {periodic} (contact law: normal = 'jkr', friction = 'wada')" in log

    results = assert_same_finished_runs(straight, killed, STEPS)
    assert results["contact"]["normal"] == "jkr" and results["contact"]["friction"] == "wada"
    assert results["contact"]["wada"]["rolling_stiffness_scale"] == 8.0
