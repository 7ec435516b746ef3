"""The stress tensor of the grains (Simulation.stress, Simulation.contact_forces) against
closed forms, on both backends."""
from __future__ import annotations

import math

import numpy as np
import pytest

import adem
from helpers import DT, PAIR_BOX, R, SILICA, bonded_pair, tree_aggregate

BACKENDS = ["cpu", "cuda"]


def _sim(state, backend, **kw):
    if backend == "cuda":
        pytest.importorskip("numba_cuda")
    return adem.Simulation(state, dt=DT, backend=backend, **({"threads": 1} if backend == "cpu" else {}), **kw)


@pytest.mark.parametrize("backend", BACKENDS)
def test_two_grains_at_a_known_overlap_along_x_give_the_closed_form_virial(backend):
    """At rest, overlap δ along x: F = 4/3 M sqrt(R_red δ) δ − 4π R_red γ_eff on j along +x,
    r = 2R − δ: σ_xx = −r F / V, every other component 0."""
    delta = 2e-9
    state = bonded_pair(direction=(1.0, 0.0, 0.0), overlap_=delta)
    sim = _sim(state, backend)
    volume = PAIR_BOX.lx * PAIR_BOX.ly * 8 * R
    stress = sim.stress(volume=volume)
    m = SILICA.reduced_modulus
    r_red = R / 2
    force = 4.0 / 3.0 * m * math.sqrt(r_red * delta) * delta - 4.0 * math.pi * r_red * SILICA.gamma_eff
    expected = np.zeros((3, 3))
    expected[0, 0] = -(2 * R - delta) * force / volume
    np.testing.assert_allclose(stress.tensor, expected, rtol=1e-12, atol=1e-12 * abs(expected[0, 0]))
    assert np.all(stress.kinetic == 0)
    i, j, r, f = sim.contact_forces()
    assert len(i) == 1 and f[0] @ r[0] / np.linalg.norm(r[0]) == pytest.approx(force, rel=1e-12)


@pytest.mark.parametrize("backend", BACKENDS)
def test_body_at_rest_with_every_bond_at_equilibrium_has_zero_mean_stress(backend):
    box = adem.Box(16 * 2 * R, 16 * 2 * R)
    x = tree_aggregate(8 if backend == "cuda" else 20, np.random.default_rng(3),
                       center=(box.lx / 2, box.ly / 2, 0.0))
    sim = _sim(adem.State(x, R, box), backend)
    stress = sim.stress(volume=box.lx * box.ly * 10 * R)
    f_adh = 4 * math.pi * R / 2 * SILICA.gamma_eff
    scale = 2 * R * f_adh / (box.lx * box.ly * 10 * R)      # one bond's virial at the pull-off force
    assert np.abs(stress.tensor).max() < 1e-8 * scale
    assert sim.observables()["contacts"] == len(sim.contact_forces()[0]) > 0


def test_kinetic_part_of_free_grains_is_sum_of_m_v_v_over_volume():
    rng = np.random.default_rng(2)
    box = adem.Box(20 * R, 20 * R, 20 * R, periodic=(True, True, False))
    x = rng.uniform(2 * R, 18 * R, size=(3, 3)) * [1, 1, 1]
    x[:, 0] = [3 * R, 9 * R, 15 * R]                       # far apart: no contacts
    v = rng.normal(size=(3, 3))
    sim = adem.Simulation(adem.State(x, R, box, velocities=v), dt=DT, threads=1)
    stress = sim.stress(volume=8e-15)
    m = SILICA.mass
    np.testing.assert_allclose(stress.kinetic, -m * np.einsum("ni,nj->ij", v, v) / 8e-15, rtol=1e-12)
    assert np.all(stress.contact == 0)
    with pytest.raises(ValueError, match="give the volume"):
        sim.stress()
