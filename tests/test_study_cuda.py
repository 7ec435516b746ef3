"""``adem study --backend cuda``: the points run packed in ensembles (on Numba's CUDA
simulator here) and give the table the cpu backend gives, to round-off."""
import os

import numpy as np
import pytest

pytest.importorskip("dask.distributed")
pytest.importorskip("numba_cuda")
pq = pytest.importorskip("pyarrow.parquet")

from adem.experiments import rundir, study  # noqa: E402

pytestmark = pytest.mark.usefixtures("no_figures")   # (conftest.py)

# bodies of about 14 grains on a 3 x 3 grain wall: the simulator runs a Python thread per grain
BASE = """
[aggregate]
length = 8
width = 6
filling = 0.2
seed = 3
[impact]
velocity = 1.0
[run]
dt = 5e-11
max_time = 1e-8
stop_when_settled = false
frame_every = 100
checkpoint_every = 200
observe_every = 100
"""

STUDY = """
[study]
base = "base.toml"
velocity = [0.5, 1.0]
"""


@pytest.fixture(scope="module")
def both(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("study_cuda")
    (tmp / "base.toml").write_text(BASE)
    (tmp / "study.toml").write_text(STUDY)
    cpu = study.run_study(str(tmp / "study.toml"), str(tmp / "cpu"), workers=1, progress=False)
    gpu = study.run_study(str(tmp / "study.toml"), str(tmp / "gpu"), backend="cuda", progress=False)
    return tmp, cpu, gpu


def test_cuda_study_packs_points_into_ensembles_and_matches_the_cpu_table(both):
    tmp, cpu, gpu = both
    assert not cpu["failed"] and not gpu["failed"] and len(gpu["finished"]) == 2
    log = (tmp / "gpu" / "study.log").read_text()
    assert log.count("(ensemble of 2)") == 2
    a = pq.read_table(os.path.join(tmp / "cpu", "results.parquet")).to_pydict()
    b = pq.read_table(os.path.join(tmp / "gpu", "results.parquet")).to_pydict()
    assert list(a) == list(b)
    for column in a:
        if column == "grain_steps_per_second":
            continue
        for x, y in zip(a[column], b[column]):
            if isinstance(x, float) and np.isfinite(x):
                assert y == pytest.approx(x, rel=1e-9, abs=1e-12 * max(1.0, abs(x))), column
            elif not (isinstance(x, float) and np.isnan(x)):
                assert x == y, column
    for name in gpu["finished"]:
        provenance = rundir.read_json(os.path.join(tmp / "gpu", "runs", name, "provenance.json"))
        assert provenance["backend"] == "cuda"


def test_a_cuda_study_run_again_skips_its_finished_points(both):
    tmp, _, _ = both
    again = study.run_study(str(tmp / "study.toml"), str(tmp / "gpu"), backend="cuda", progress=False)
    assert again["ran"] == [] and len(again["skipped"]) == 2


def test_an_ensemble_killed_mid_run_resumes_from_its_checkpoints(tmp_path):
    """Two runs as one ensemble, stopped at step 30 as a kill would leave them (status
    "running", checkpoints at 0 and 20), then run again: the results equal an
    uninterrupted ensemble's (40 steps: the simulator runs a Python thread per grain)."""
    from adem.experiments import runs

    configs = []
    for v in (0.5, 1.0):
        path = tmp_path / f"v{v}.toml"
        text = BASE.replace("velocity = 1.0", f"velocity = {v}").replace("max_time = 1e-8", "max_time = 2e-9")
        text = text.replace("checkpoint_every = 200", "checkpoint_every = 20").replace("observe_every = 100",
                                                                                        "observe_every = 10")
        path.write_text(text + "backend = 'cuda'\n")
        configs.append(str(path))
    straight = runs.run_ensemble([(c, str(tmp_path / f"straight{k}")) for k, c in enumerate(configs)])

    class Killed(BaseException):
        pass

    original = runs._Run.record

    def record(self, sim):
        original(self, sim)
        if sim.step == 30:
            raise Killed

    cut = [(c, str(tmp_path / f"cut{k}")) for k, c in enumerate(configs)]
    runs._Run.record = record
    try:
        with pytest.raises(Killed):
            runs.run_ensemble(cut)
    finally:
        runs._Run.record = original
    for _, run_dir in cut:  # what a SIGKILL leaves behind
        rundir.write_json(os.path.join(run_dir, "status.json"), {"state": "running", "step": 30})
    resumed = runs.run_ensemble(cut)
    for (_, a), (_, b) in zip(sorted(straight.items()), sorted(resumed.items())):
        assert b["steps"] == a["steps"] == 40
        assert b["filling_final"] == pytest.approx(a["filling_final"], rel=1e-12)
        assert b["energy"]["budget_error"] == pytest.approx(a["energy"]["budget_error"], rel=1e-6, abs=1e-12)
