"""The CUDA backend against the CPU backend, on Numba's CUDA simulator (tests/conftest.py
turns it on unless a real GPU is asked for): the same trajectories and energies to 1e-12,
checkpoints that cross backends, and the contact law compiled from adem.model.contact."""
from __future__ import annotations

import numpy as np
import pytest

import adem
from helpers import DT, PAIR_BOX, R, SILICA, colliding_pair, impact_setup

pytest.importorskip("numba_cuda")
from adem.engine import cuda as cuda_backend  # noqa: E402

TOL = 1e-12


def _spins(speed, seed=2):
    return speed / R * np.random.default_rng(seed).normal(size=(2, 3))


def _relative(a, b):
    scale = np.abs(b).max()
    return np.abs(a - b).max() / scale if scale > 0 else np.abs(a - b).max()


def assert_same_run(gpu, cpu, tol=TOL):
    """Positions, velocities, spins and every energy channel agree to ``tol`` (relative to
    the largest value of each; energies relative to the largest energy of the run)."""
    for name in ("positions", "velocities", "angular_velocities"):
        assert _relative(getattr(gpu.state, name), getattr(cpu.state, name)) < tol, name
    assert np.array_equal(gpu.state.images, cpu.state.images)
    og, oc = gpu.observables(), cpu.observables()
    energies = [k for k in oc if k.startswith(("kinetic", "elastic", "adhesive", "dissipated", "total"))]
    scale = max(abs(oc[k]) for k in energies)
    for key in energies:
        assert abs(og[key] - oc[key]) <= tol * scale, (key, og[key], oc[key])
    assert og["contacts"] == oc["contacts"]
    np.testing.assert_allclose(og["wall_force"], oc["wall_force"], rtol=1e-9, atol=tol * np.abs(oc["wall_force"]).max())
    assert og["max_overlap"] == pytest.approx(oc["max_overlap"], rel=1e-9, abs=1e-30)


def _pair(gpu_or_cpu, state, **kw):
    return adem.Simulation(state.copy(), dt=DT, backend=gpu_or_cpu, **({"threads": 1} if gpu_or_cpu == "cpu" else {}),
                           **kw)


def test_head_on_two_grain_collision_matches_the_cpu_backend():
    state = colliding_pair(0.8)
    gpu, cpu = _pair("cuda", state), _pair("cpu", state)
    for _ in range(3):
        gpu.run(100)
        cpu.run(100)
        assert_same_run(gpu, cpu)
    assert cpu.observables()["dissipated_normal"] > 0


def test_oblique_spinning_collision_with_saturated_friction_matches_the_cpu_backend():
    speed = 0.8
    state = colliding_pair(speed, 0.5, spins=_spins(speed))
    gpu, cpu = _pair("cuda", state, friction="explicit"), _pair("cpu", state, friction="explicit")
    gpu.run(300)
    cpu.run(300)
    assert_same_run(gpu, cpu)
    obs = cpu.observables()
    assert obs["dissipated_sliding"] > 0 and obs["dissipated_rolling"] > 0 and obs["dissipated_twisting"] > 0


def test_pair_across_the_periodic_corner_matches_the_cpu_backend():
    speed = 0.8
    inside = colliding_pair(speed, 0.4, spins=_spins(speed))
    corner = inside.positions.mean(axis=0) - np.array([PAIR_BOX.lx / 2, PAIR_BOX.ly / 2, 0.0])
    state = colliding_pair(speed, 0.4, spins=_spins(speed), center=corner)
    gpu, cpu = _pair("cuda", state), _pair("cpu", state)
    gpu.run(250)
    cpu.run(250)
    assert_same_run(gpu, cpu)
    assert cpu.observables()["dissipated"] > 0


SKIN = 0.02 * R  # small, for several rebuilds in a short run


def _slab():
    """8 grains on a 3 × 3 grain wall (the simulator runs a Python thread per grain)."""
    return impact_setup(8, np.random.default_rng(8), 1.0, cells=3)


@pytest.fixture(scope="module")
def slab_runs():
    """A small body hitting a grain wall at 1 m/s on both backends, 600 steps (several
    neighbour rebuilds)."""
    cpu = adem.Simulation(_slab(), dt=DT, threads=1, skin=SKIN)
    gpu = adem.Simulation(_slab(), dt=DT, backend="cuda", skin=SKIN)
    cpu.run(600)
    gpu.run(600)
    return cpu, gpu


def test_small_slab_hitting_the_wall_matches_the_cpu_backend_through_rebuilds(slab_runs):
    cpu, gpu = slab_runs
    assert cpu.rebuilds > 2 and gpu.rebuilds > 2
    assert cpu.observables()["dissipated"] > 0.01 * 8 * 0.5 * SILICA.mass  # it hit the wall
    assert_same_run(gpu, cpu)


def test_checkpoint_cpu_to_cuda_to_cpu_continues_the_trajectory(slab_runs, tmp_path):
    cpu_straight, _ = slab_runs
    first = adem.Simulation(_slab(), dt=DT, threads=1, skin=SKIN)
    first.run(200)
    first.save(tmp_path / "cpu.h5")
    second = adem.Simulation.load(tmp_path / "cpu.h5", backend="cuda")
    assert second.backend == "cuda" and second.step == 200
    second.run(200)
    second.save(tmp_path / "gpu.h5")
    third = adem.Simulation.load(tmp_path / "gpu.h5", backend="cpu", threads=1)
    assert third.step == 400
    third.run(200)
    assert_same_run(third, cpu_straight)


def test_the_cuda_kernels_compile_the_functions_of_the_contact_law():
    """No second copy of the law: every device function is built from the code object of
    the function of adem.model.contact of the same name."""
    from adem.engine.cuda import kernels
    from adem.model import contact

    for name, device in kernels.law.items():
        original = getattr(contact, name)
        original = getattr(original, "py_func", original)
        assert device.py_func.__code__ is original.__code__, name
    assert kernels._pair is kernels.law["pair_interaction"]


def test_cuda_without_a_gpu_or_numba_cuda_is_a_clear_error_naming_the_key(monkeypatch):
    from numba import cuda

    monkeypatch.setattr(cuda, "is_available", lambda: False)
    with pytest.raises(adem.engine.BackendUnavailable, match=r"backend = 'cuda'.*\[run\] backend"):
        adem.Simulation(colliding_pair(0.5), dt=DT, backend="cuda")
    monkeypatch.setitem(__import__("sys").modules, "numba_cuda", None)
    with pytest.raises(adem.engine.BackendUnavailable, match="numba-cuda"):
        cuda_backend.check_available()


def test_threads_are_refused_on_the_cuda_backend():
    with pytest.raises(ValueError, match="threads applies to the cpu backend only"):
        adem.Simulation(colliding_pair(0.5), dt=DT, backend="cuda", threads=2)


def test_instability_on_the_cuda_backend_restores_the_last_good_state():
    """An overlap beyond max_overlap stops the run, as on the CPU, at the same step."""
    speed = 40.0
    state = colliding_pair(speed, approach_steps=3.5)
    runs = []
    for backend in ("cpu", "cuda"):
        sim = _pair(backend, state, max_overlap=0.02)
        with pytest.raises(adem.SimulationUnstable, match="overlap beyond 0.02") as info:
            sim.run(400, check_every=50)
        runs.append((str(info.value), sim.step, sim.state.positions.copy()))
    assert runs[0][0] == runs[1][0]
    assert runs[0][1] == runs[1][1] == 0
    np.testing.assert_array_equal(runs[0][2], runs[1][2])
    assert SILICA.radius == R



def test_run_configuration_with_backend_cuda_and_no_gpu_fails_naming_the_key(tmp_path, monkeypatch, capsys):
    from numba import cuda

    from adem import cli
    from helpers import TINY_RUN_TOML

    config = tmp_path / "run.toml"
    config.write_text(TINY_RUN_TOML.format(max_time=1e-9, frame_every=10, checkpoint_every=10) + 'backend = "cuda"\n')
    monkeypatch.setattr(cuda, "is_available", lambda: False)
    assert cli.main(["run", str(config), "--out", str(tmp_path / "run"), "--quiet"]) == 2
    assert "[run] backend" in capsys.readouterr().err
    config.write_text(TINY_RUN_TOML.format(max_time=1e-9, frame_every=10, checkpoint_every=10) + 'backend = "gpu"\n')
    assert cli.main(["run", str(config), "--out", str(tmp_path / "run2"), "--quiet"]) == 2
    assert "run.backend" in capsys.readouterr().err
