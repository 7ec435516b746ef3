"""A periodic box that deforms at prescribed strain rates (Simulation(strain_rate=...)):
affine remap, the flow's relative velocity in the contact law, the rebuilds the shrinking
needs, the work of the box in the energy balance (issue 20)."""
from __future__ import annotations

import numpy as np
import pytest

import adem
from helpers import DT, R, SILICA, reference_of, tree_aggregate
from reference import equilibrium_overlap_brentq
from test_engine_contact import assert_same_motion

CUBE = adem.Box(16 * R, 16 * R, 16 * R, periodic=(True, True, True))


def _in(box, x, **kw):
    return adem.State(x, R, box, densities=SILICA.density, **kw)


def test_free_grains_and_the_box_map_affinely():
    rng = np.random.default_rng(1)
    x = (np.arange(8)[:, None] * 2.1 * R + rng.uniform(0, 0.5 * R, (8, 3))) % CUBE.lx  # apart: no contacts
    rates = np.array([-2e5, 1e5, -5e4])
    sim = adem.Simulation(_in(CUBE, x), dt=DT, threads=1, strain_rate=rates)
    sim.run(3000)
    scale = np.exp(rates * sim.time)
    np.testing.assert_allclose(sim.state.positions, x * scale, rtol=1e-11)
    np.testing.assert_allclose(sim.state.box.lengths, CUBE.lengths * scale, rtol=1e-12)
    assert np.all(sim.state.images == 0) and np.all(sim.state.velocities == 0.0)
    assert sim.observables()["contacts"] == 0 and sim.observables()["work_box"] == 0.0


def test_zero_strain_rate_is_bitwise_the_fixed_box():
    rng = np.random.default_rng(2)
    x = tree_aggregate(12, rng, center=(CUBE.lx / 2,) * 3)
    v = rng.normal(0, 0.05, x.shape)
    runs = [adem.Simulation(_in(CUBE, x, velocities=v), dt=DT, threads=1, **kw)
            for kw in ({}, {"strain_rate": (0.0, 0.0, 0.0)})]
    for sim in runs:
        sim.run(2000)
    assert np.array_equal(runs[0].state.positions, runs[1].state.positions)
    assert np.array_equal(runs[0].state.velocities, runs[1].state.velocities)
    assert runs[0].observables()["total_energy"] == runs[1].observables()["total_energy"]


@pytest.mark.parametrize("where", ["inside", "corner"])
def test_a_shrinking_cluster_matches_the_reference_inside_and_across_the_boundary(where):
    """A tree squeezed by the box (its bonds shortened by the flow), with spins, against
    tests/reference.py: in the middle of the box and straddling its corner (pairs across
    the boundary behave as inside)."""
    rng = np.random.default_rng(3)
    centre = CUBE.lengths / 2 if where == "inside" else np.zeros(3)
    x = tree_aggregate(8, rng, center=centre)
    w = rng.normal(0, 1e5, x.shape)
    rates = np.array([-3e4, -1e4, -2e4])
    state = _in(CUBE, x % CUBE.lx, angular_velocities=w)
    sim = adem.Simulation(state, dt=DT, threads=1, friction="explicit", strain_rate=rates)
    ref = reference_of(sim)
    for k in range(4):
        sim.run(250)
        ref.run(250)
        assert_same_motion(sim, ref, R, 0.01, 1e5, 1e-9, f"{where}, step {250 * (k + 1)}")
    assert np.abs(sim.state.velocities).max() > 1e-4, "the flow must have set the grains moving"


def test_the_shrinking_brings_unlisted_pairs_into_contact_in_time():
    """Two grains at rest 0.3 R apart (beyond the skin, so not in the pair list) meet only
    through the box's shrinking: the same motion as with a rebuild at every step."""
    gap = 0.3 * R
    x = np.array([[5 * R, 8 * R, 8 * R], [7 * R + gap, 8 * R, 8 * R]])
    rates = (-8e5, 0.0, 0.0)  # the gap closes after ≈ 2600 steps
    runs = [adem.Simulation(_in(CUBE, x), dt=DT, threads=1, strain_rate=rates, rebuild_every_step=every)
            for every in (False, True)]
    for sim in runs:
        sim.run(5000)
    assert runs[0].rebuilds > 1 and runs[0].observables()["dissipated"] > 0, "the grains must have met"
    np.testing.assert_allclose(runs[0].state.positions, runs[1].state.positions, rtol=0, atol=1e-9 * R)
    np.testing.assert_allclose(runs[0].state.velocities, runs[1].state.velocities, rtol=1e-9, atol=1e-12)


def _lattice(n_side=3, jitter=0.05, seed=4):
    """A simple cubic lattice of n_side³ grains bonded at δ_eq through the periodic box,
    with small random velocities and spins (so that every channel dissipates)."""
    bond = 2 * R - equilibrium_overlap_brentq(SILICA)
    box = adem.Box(*(3 * [n_side * bond]), periodic=(True, True, True))
    g = (np.arange(n_side) + 0.5) * bond
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    rng = np.random.default_rng(seed)
    return adem.State(x, R, box, densities=SILICA.density, velocities=rng.normal(0, jitter, x.shape),
                      angular_velocities=rng.normal(0, jitter / R, x.shape))


def test_the_work_of_the_box_closes_the_energy_balance():
    """work of the box = Δ(kinetic + elastic + adhesive) + dissipated, to 1e-3 of it, over an
    isotropic compression of a floppy tree (which rolls and slides to make room) through
    several list rebuilds of the shrinking; stress and work agree in sign."""
    rng = np.random.default_rng(5)
    x = tree_aggregate(40, rng, center=CUBE.lengths / 2)
    state = _in(CUBE, x, velocities=rng.normal(0, 0.02, x.shape))
    sim = adem.Simulation(state, dt=DT, threads=2, strain_rate=(-5e4, -5e4, -5e4))
    e0 = sim.observables()["total_energy"]
    sim.run(20_000)
    obs = sim.observables()
    assert sim.rebuilds > 5
    assert obs["work_box"] > 0 and obs["dissipated"] > 0.3 * obs["work_box"]
    assert abs(obs["total_energy"] - e0 - obs["work_box"]) < 1e-3 * obs["work_box"]


def test_a_compressed_lattice_pushes_back():
    """A simple cubic lattice through the periodic box, compressed: positive pressure, the
    work of the box positive."""
    sim = adem.Simulation(_lattice(jitter=0.0), dt=DT, threads=1, strain_rate=(-2e5, -2e5, -2e5))
    sim.run(2000)
    assert sim.stress().pressure > 0 and sim.observables()["work_box"] > 0


def test_a_checkpoint_of_a_deforming_run_continues_bitwise(tmp_path):
    rates = (-2e5, -1e5, -2e5)
    straight = adem.Simulation(_lattice(), dt=DT, threads=1, strain_rate=rates)
    straight.run(8000)
    first = adem.Simulation(_lattice(), dt=DT, threads=1, strain_rate=rates)
    first.run(3100)
    first.save(tmp_path / "ck.h5")
    resumed = adem.Simulation.load(tmp_path / "ck.h5")
    assert np.array_equal(resumed.strain_rate, rates) and resumed.state.box == first.state.box
    resumed.run(4900)
    assert np.array_equal(resumed.state.positions, straight.state.positions)
    assert np.array_equal(resumed.state.velocities, straight.state.velocities)
    assert resumed.observables()["work_box"] == straight.observables()["work_box"]
    assert resumed.state.box == straight.state.box


def test_set_strain_rate_stops_and_restarts_the_deformation():
    sim = adem.Simulation(_lattice(), dt=DT, threads=1, strain_rate=(-1e5, 0.0, 0.0))
    sim.run(1000)
    sim.set_strain_rate((0.0, 0.0, 0.0))
    box = sim.state.box
    sim.run(1000)
    assert sim.state.box == box
    sim.set_strain_rate((0.0, 0.0, 1e5))
    sim.run(1000)
    assert sim.state.box.lz == pytest.approx(box.lz * np.exp(1e5 * 1000 * DT), rel=1e-12)


@pytest.mark.parametrize("rates, match", [((0.0, 0.0, -1e4), "open along z"), ((1.0, 2.0), "strain_rate"),
                                          ((np.nan, 0.0, 0.0), "strain_rate")])
def test_bad_strain_rates_are_refused_by_name(rates, match):
    box = adem.Box(16 * R, 16 * R)  # open in z
    with pytest.raises(ValueError, match=match):
        adem.Simulation(_in(box, [[4 * R, 4 * R, 4 * R]]), dt=DT, strain_rate=rates)
