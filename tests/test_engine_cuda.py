"""The CUDA backend against the CPU backend, on Numba's CUDA simulator (tests/conftest.py
turns it on unless a real GPU is asked for): the same trajectories and energies to 1e-12,
checkpoints that cross backends, and the contact law compiled from adem.model.contact."""
from __future__ import annotations

import numpy as np
import pytest

import adem
from helpers import DT, PAIR_BOX, R, SILICA, colliding_pair, impact_setup, tree_aggregate

pytest.importorskip("numba_cuda")
from adem.engine import cuda as cuda_backend  # noqa: E402

TOL = 1e-12


def _spins(speed, seed=2):
    return speed / R * np.random.default_rng(seed).normal(size=(2, 3))


def _relative(a, b):
    scale = np.abs(b).max()
    return np.abs(a - b).max() / scale if scale > 0 else np.abs(a - b).max()


def assert_same_run(gpu, cpu, tol=TOL):
    """Positions, velocities, spins, forces, the prescribed grains' impulses, every energy
    channel and the work of the box and of the prescribed grains agree to ``tol`` (relative
    to the largest value of each; energies and works relative to the largest energy of the
    run); the boxes are the same."""
    for name in ("positions", "velocities", "angular_velocities"):
        assert _relative(getattr(gpu.state, name), getattr(cpu.state, name)) < tol, name
    assert np.array_equal(gpu.state.images, cpu.state.images)
    assert _relative(gpu.forces, cpu.forces) < tol
    assert _relative(gpu.engine.impulses(), cpu.engine.impulses()) < tol
    np.testing.assert_allclose(gpu.state.box.lengths, cpu.state.box.lengths, rtol=1e-15)
    og, oc = gpu.observables(), cpu.observables()
    energies = [k for k in oc if k.startswith(("kinetic", "elastic", "adhesive", "dissipated", "total", "work"))]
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
    """No second copy of the law: the kernels call the seed law's functions as
    adem.model.law.compiled builds them for CUDA, each device function from the code object
    of the function of adem.model.contact of the same name."""
    from adem.engine.cuda import kernels
    from adem.model import contact, jkr_wada, law

    device = law.compiled(contact, "cuda")
    assert sorted(device) == sorted(contact.COMPILED)
    for name, fn in device.items():
        assert fn.py_func.__code__ is getattr(contact, name).__code__, name
    for module in (contact, jkr_wada):  # each law's kernels call that law's functions
        device, own = law.compiled(module, "cuda"), kernels.for_law(module)
        assert own.pair is device["pair_interaction"] and own.closing is device["closing_power"]
        assert own.history_of is device["history_of"] and own.set_history is device["set_history"]
        assert own.pairs.__name__ == "pairs" and own is kernels.for_law(module)   # built once a law
    assert kernels.for_law(contact).pairs is not kernels.for_law(jkr_wada).pairs


def test_an_ensemble_of_bodies_under_different_contact_laws_is_refused():
    a = adem.Simulation(colliding_pair(0.5), dt=DT, backend="cuda")
    b = adem.Simulation(colliding_pair(0.5), dt=DT, backend="cuda", contact=adem.Contact("jkr", "wada"))
    with pytest.raises(ValueError, match="share one contact law"):
        adem.Ensemble([a, b])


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


# ---------------------------------------------------------------------- prescribed motion, a deforming box
def squeezed_cluster(rng, speed=1.0, gap=0.005):
    """A 4-grain tree aggregate bonded (at δ_eq) by its lowest grain to a floor of three
    immobile grains at rest, under a piston of three immobile grains moving down at
    ``speed`` [m/s], its middle grain ``gap`` R above the body's top grain, in an open box.
    Returns (state, floor mask, piston mask)."""
    body = tree_aggregate(4, rng)
    low, top = np.argmin(body[:, 2]), np.argmax(body[:, 2])
    row = np.array([[0.0, 0.0, 0.0], [2 * R, 0.0, 0.0], [-2 * R, 0.0, 0.0]])  # a wall of three grains
    floor = body[low] - [0.0, 0.0, 2 * R - SILICA.equilibrium_overlap] + row
    piston = body[top] + [0.0, 0.0, (2 + gap) * R] + row
    x = np.concatenate([body, floor, piston])
    v = np.zeros_like(x)
    v[7:] = (0.0, 0.0, -speed)
    kind = np.repeat([0, 1, 2], [4, 3, 3])
    state = adem.State(x, R, adem.Box(None, None, periodic=(False, False, False)), velocities=v,
                       immobile=kind > 0, densities=SILICA.density)
    return state, kind == 1, kind == 2


def test_a_cluster_squeezed_by_a_piston_of_prescribed_grains_matches_the_cpu_backend():
    state, floor, piston = squeezed_cluster(np.random.default_rng(11))
    gpu, cpu = _pair("cuda", state), _pair("cpu", state)
    gpu.run(300)
    cpu.run(300)
    assert_same_run(gpu, cpu)
    for group in (floor, piston):
        np.testing.assert_allclose(gpu.group_force(group), cpu.group_force(group), rtol=0,
                                   atol=TOL * np.abs(cpu.group_force(piston)).max())
    assert gpu.group_work(piston) > 0 and gpu.group_work(floor) == 0.0
    assert np.abs(cpu.engine.impulses()[floor]).max() > 0  # the floor holds the body: an impulse, no work
    # the piston moves as prescribed, unmoved by the body
    np.testing.assert_allclose(gpu.state.positions[piston], state.positions[piston] + state.velocities[piston]
                               * gpu.time, rtol=0, atol=1e-12 * R)
    assert np.array_equal(gpu.state.velocities[piston], state.velocities[piston])
    assert np.all(gpu.state.angular_velocities[piston] == 0.0)
    assert np.array_equal(gpu.state.positions[floor], state.positions[floor])
    for sim in (gpu, cpu):  # a change the engines take up with a fresh list: the impulses stay
        sim.state.velocities[sim.state.mobile] *= 0.5
        sim.run(20)
    assert_same_run(gpu, cpu)


RATE = -5e5  # 1/s: the box shrinks by 2.5e-5 a step
SHRINK_SKIN = 0.01 * R  # the list is rebuilt each time the box has shrunk by about 0.25 %


def loose_cluster(rng, n=5, gap=0.009, cells=3):
    """``n`` grains at rest (slow drift, fast spins), each a gap of gap R to 2 gap R from a
    random earlier one and farther from the others, centred on the corner of a box periodic
    in x, y and z of ``cells`` × 2R: the shrinking box brings them into contact after about
    200 steps at RATE, and their pairs cross the periodic boundaries along every axis."""
    length = cells * 2 * R
    x = np.zeros((n, 3))
    count = 1
    while count < n:
        parent = rng.integers(count)
        u = rng.normal(size=3)
        trial = x[parent] + (2 + gap * (1 + rng.random())) * R * u / np.linalg.norm(u)
        d = x[:count] - trial
        d -= length * np.round(d / length)  # the minimum image
        if np.all(np.linalg.norm(d, axis=1) > (2 + gap) * R):
            x[count] = trial
            count += 1
    box = adem.Box(length, length, length, periodic=(True, True, True))
    return adem.State(np.mod(x - x.mean(axis=0), length), R, box, velocities=0.01 * rng.normal(size=(n, 3)),
                      angular_velocities=0.5 / R * rng.normal(size=(n, 3)), densities=SILICA.density)


def test_a_cluster_in_a_shrinking_periodic_box_matches_the_cpu_backend_through_rebuilds():
    state = loose_cluster(np.random.default_rng(1))
    gpu, cpu = (_pair(backend, state, skin=SHRINK_SKIN, strain_rate=[RATE] * 3) for backend in ("cuda", "cpu"))
    for sim in (gpu, cpu):
        sim.run(210)
    # no grain has touched another nor moved a skin/4 from its mapped place: the box's
    # shrinking alone (its scale factors) has asked for the rebuilds
    assert np.linalg.norm(state.velocities, axis=1).max() * 210 * DT < 0.5 * SHRINK_SKIN / 4
    assert gpu.observables()["contacts"] == 0 and gpu.rebuilds == cpu.rebuilds == 3
    for sim in (gpu, cpu):
        sim.run(90)
    assert cpu.observables()["contacts"] > 0 and cpu.observables()["work_box"] > 0
    assert gpu.rebuilds == cpu.rebuilds
    assert_same_run(gpu, cpu)
    assert gpu.state.box.lx == pytest.approx(state.box.lx * np.exp(300 * RATE * DT), rel=1e-12)
    for sim in (gpu, cpu):  # and expanding, from a rate set between runs
        sim.set_strain_rate([-RATE, 0.0, 0.5 * RATE])
        sim.run(50)
    assert_same_run(gpu, cpu)


def test_a_pair_across_the_boundary_of_a_shrinking_box_keeps_newtons_third_law_bitwise():
    """Both grains' sides evaluate the pair with the streaming velocity e ⊙ r_ij: exact
    mirrors, so the forces are opposite to the last bit (and as on the CPU)."""
    length = 6 * R
    x = np.array([[length - 1.002 * R, 2 * R, 3 * R], [1.002 * R, 2.1 * R, 2.9 * R]])
    state = adem.State(x, R, adem.Box(length, length, length, periodic=(True, True, True)),
                       velocities=[[0.4, 0.1, 0.0], [-0.4, 0.0, 0.1]], densities=SILICA.density)
    gpu, cpu = (_pair(backend, state, skin=SHRINK_SKIN, strain_rate=[RATE, 0.5 * RATE, 0.7 * RATE])
                for backend in ("cuda", "cpu"))
    gpu.run(90)
    cpu.run(150)
    assert gpu.observables()["contacts"] == 1
    opposite = []
    for _ in range(30):  # a round-off apart, they would differ at about one step in four
        gpu.run(2)
        opposite.append(np.array_equal(gpu.forces[0], -gpu.forces[1]))
    assert all(opposite) and np.abs(gpu.forces).max() > 0 and cpu.observables()["contacts"] == 1
    assert_same_run(gpu, cpu)


def test_an_ensemble_of_boxes_deforming_at_different_rates_matches_the_cpu_backend():
    """Each member keeps its own box and rates, through the repacking when the first one
    is done (its rates travel with the engine's checkpoint)."""
    rates = ([1.2 * RATE, 0.4 * RATE, 0.8 * RATE], [RATE] * 3)
    states = [loose_cluster(np.random.default_rng(seed)) for seed in (2, 1)]
    steps = (250, 300)
    gpus = [_pair("cuda", s, skin=SHRINK_SKIN, strain_rate=r) for s, r in zip(states, rates)]
    adem.Ensemble(gpus).run(max_steps=list(steps))
    for gpu, state, r, n in zip(gpus, states, rates, steps):
        cpu = _pair("cpu", state, skin=SHRINK_SKIN, strain_rate=r)
        cpu.run(n)
        assert gpu.step == n and cpu.observables()["contacts"] > 0
        assert_same_run(gpu, cpu)
    assert np.array_equal(gpus[1].engine.checkpoint()[1]["strain_rate"], rates[1])


def test_checkpoint_of_a_deforming_box_cpu_to_cuda_to_cpu_continues_the_trajectory(tmp_path):
    state = loose_cluster(np.random.default_rng(1))
    options = dict(skin=SHRINK_SKIN, strain_rate=[RATE] * 3)
    straight = _pair("cpu", state, **options)
    straight.run(400)
    first = _pair("cpu", state, **options)
    first.run(150)
    first.save(tmp_path / "cpu.h5")
    second = adem.Simulation.load(tmp_path / "cpu.h5", backend="cuda")
    assert second.backend == "cuda" and np.array_equal(second.strain_rate, [RATE] * 3)
    second.run(150)  # through a rebuild and into contact
    assert second.observables()["contacts"] > 0
    second.save(tmp_path / "gpu.h5")
    third = adem.Simulation.load(tmp_path / "gpu.h5", backend="cpu", threads=1)
    third.run(100)
    assert third.rebuilds == straight.rebuilds
    assert_same_run(third, straight)
