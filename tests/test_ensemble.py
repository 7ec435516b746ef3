"""adem.Ensemble: independent bodies advanced together equal the same bodies run one by
one (bitwise on the CPU; to 1e-12 on the simulated GPU, one launch per kernel for all)."""
from __future__ import annotations

import numpy as np
import pytest

import adem
from helpers import DT, PAIR_BOX, R, SILICA, colliding_pair, impact_setup

STICKY = adem.Material(**{**SILICA.to_dict(), "surface_energy": 0.1})


def _spins(speed, seed=2):
    return speed / R * np.random.default_rng(seed).normal(size=(2, 3))


def _members(backend):
    """Three different bodies: an oblique spinning pair, a stickier pair across the periodic
    corner of its box, and a small body hitting a grain wall in a smaller box."""
    corner = colliding_pair(0.6, 0.4).positions.mean(axis=0) - np.array([PAIR_BOX.lx / 2, PAIR_BOX.ly / 2, 0.0])
    kw = {"threads": 1} if backend == "cpu" else {}
    return [adem.Simulation(colliding_pair(0.8, 0.5, spins=_spins(0.8)), dt=DT, backend=backend, **kw),
            adem.Simulation(colliding_pair(0.6, 0.4, spins=_spins(0.6, 3), center=corner), STICKY, dt=DT,
                            backend=backend, **kw),
            adem.Simulation(impact_setup(6, np.random.default_rng(4), 1.0, cells=3), dt=DT, backend=backend, **kw)]


def _assert_close(a, b, tol):
    for name in ("positions", "velocities", "angular_velocities"):
        x, y = getattr(a.state, name), getattr(b.state, name)
        if tol == 0:
            assert np.array_equal(x, y), name
        else:
            assert np.abs(x - y).max() <= tol * np.abs(y).max(), name
    oa, ob = a.observables(), b.observables()
    scale = max(abs(ob[k]) for k in ob if k.startswith(("kinetic", "elastic", "adhesive", "dissipated")))
    for key in oa:
        if key.startswith(("kinetic", "elastic", "adhesive", "dissipated", "total")):
            assert abs(oa[key] - ob[key]) <= tol * scale, key
    assert oa["contacts"] == ob["contacts"] and oa["step"] == ob["step"]


def test_cpu_ensemble_equals_the_bodies_run_one_by_one_bitwise():
    alone = _members("cpu")
    for sim in alone:
        sim.run(300)
    together = _members("cpu")
    adem.Ensemble(together).run(300)
    for a, b in zip(together, alone):
        _assert_close(a, b, 0)


def test_cuda_ensemble_equals_the_bodies_run_one_by_one():
    pytest.importorskip("numba_cuda")
    alone = _members("cpu")
    for sim in alone:
        sim.run(300)
    together = _members("cuda")
    ensemble = adem.Ensemble(together)
    calls = []
    together[1].attach(lambda s: calls.append(s.step), every=100)
    ensemble.run(300)
    assert calls == [100, 200, 300]
    for a, b in zip(together, alone):
        _assert_close(a, b, 1e-12)
    assert alone[2].observables()["dissipated"] > 0 and alone[1].observables()["dissipated"] > 0
    with pytest.raises(RuntimeError, match="in an Ensemble"):
        together[0].run(10)
    ensemble.release()          # each member continues on an engine of its own
    together[0].run(50)
    alone[0].run(50)
    _assert_close(together[0], alone[0], 1e-12)


def test_ensemble_until_ends_each_member_at_its_own_step():
    members = _members("cpu")
    steps = adem.Ensemble(members).run(max_steps=2000, until=lambda s: s.step >= 400 + 100 * members.index(s),
                                       check_every=100)
    assert steps == 600 and [m.step for m in members] == [400, 500, 600]


def test_ensemble_members_must_share_backend_and_time_step():
    a = adem.Simulation(colliding_pair(0.5), dt=DT, threads=1)
    b = adem.Simulation(colliding_pair(0.5), dt=DT / 2, threads=1)
    with pytest.raises(ValueError, match="must share dt"):
        adem.Ensemble([a, b])
    with pytest.raises(ValueError, match="twice"):
        adem.Ensemble([a, a])


@pytest.mark.parametrize("backend", ["cpu", "cuda"])
def test_members_that_are_done_leave_and_the_rest_run_as_alone(backend):
    """Per-member caps and stop conditions: each member ends where it would alone, and
    the others go on (on the GPU repacked without it)."""
    if backend == "cuda":
        pytest.importorskip("numba_cuda")
    alone = _members("cpu")
    for sim, n in zip(alone, (150, 300, 200)):
        sim.run(n)
    together = _members(backend)
    until = lambda s: s is together[2] and s.step >= 200  # noqa: E731
    most = adem.Ensemble(together).run(max_steps=[150, 300, 1000], until=until, check_every=50)
    assert most == 300 and [m.step for m in together] == [150, 300, 200]
    for a, b in zip(together, alone):
        _assert_close(a, b, 0 if backend == "cpu" else 1e-12)


def test_a_packed_member_changes_its_own_box_rates_only():
    pytest.importorskip("numba_cuda")
    box = adem.Box(PAIR_BOX.lx, PAIR_BOX.ly, PAIR_BOX.lx, periodic=(True, True, True))
    sims = [adem.Simulation(adem.State(colliding_pair(0.5).positions + [0.0, 0.0, 2 * R], R, box,
                                       densities=SILICA.density), dt=DT, backend="cuda") for _ in range(2)]
    adem.Ensemble(sims)
    sims[1].set_strain_rate((-1e4, 0.0, 2e4))
    assert np.array_equal(sims[1].strain_rate, (-1e4, 0.0, 2e4))
    shared = sims[0].engine._shared
    assert np.all(shared._frame[0, 3:6] == 0.0) and np.array_equal(shared._frame[1, 3:6], (-1e4, 0.0, 2e4))


@pytest.mark.parametrize("backend", ["cpu", "cuda"])
def test_an_unstable_member_stops_the_ensemble_with_every_member_back_at_its_last_good_step(backend):
    """A pair shot together at 3000 m/s overlaps beyond 0.5 R within a few steps: the
    ensemble's run raises, naming the member (on the GPU: a member), and every member is
    back where the failed piece started, as a lone Simulation would be."""
    if backend == "cuda":
        pytest.importorskip("numba_cuda")
    kw = {"threads": 1} if backend == "cpu" else {}
    calm = adem.Simulation(colliding_pair(0.8, 0.5), dt=DT, backend=backend, **kw)
    shot = adem.Simulation(colliding_pair(3000.0, approach_steps=3.5), dt=DT, backend=backend, **kw)
    ensemble = adem.Ensemble([calm, shot])
    ensemble.run(2)
    before = [{name: getattr(m.state, name).copy() for name in ("positions", "velocities")} for m in (calm, shot)]
    with pytest.raises(adem.SimulationUnstable) as info:
        ensemble.run(100, check_every=50)
    who = "ensemble member 1: " if backend == "cpu" else "a member of the ensemble: "
    assert str(info.value).startswith(who) and "restored to step 2" in str(info.value)
    assert calm.step == shot.step == 2
    for m, saved in zip((calm, shot), before):
        for name, value in saved.items():
            assert np.array_equal(getattr(m.state, name), value), name
