"""Each contact law says its stiffest mode, its rest overlap and its default Δt
(stiffest_mode, rest_overlap, DEFAULT_DT of its module); Simulation refuses a Δt that
cannot follow the stiffest mode and takes the law's Δt when none is given; the builders
bond at the law's rest overlap (issue 27 items 8 and the builders' loose end)."""
import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

import adem
from adem.build import bpca_aggregate, porous_cuboid
from adem.io.config import resolve_config
from adem.model import contact, jkr, jkr_wada
from adem.model.material import Material, WadaParameters

SILICA = Material.silica()
JKR = adem.Contact("jkr", "wada")


def _pair(material=SILICA, gap=1e-8):
    r = material.radius
    x = np.array([[10 * r, 10 * r, 4 * r], [10 * r, 10 * r, 6 * r + gap]])
    return adem.State(x, r, adem.Box(20 * r, 20 * r), densities=material.density)


def test_seed_law_stiffest_mode_is_the_bond_oscillation_at_the_equilibrium_overlap():
    p = contact.parameters(SILICA, 0.0, 0.0)
    mode, omega = contact.stiffest_mode(p, SILICA.reduced_radius, SILICA.mass)
    # k = 2 M a = 2 M sqrt(R* δ_eq), μ = m/2: ω = 6.4e8 rad/s for silica (docs/model.md, "Time step")
    k = 2 * SILICA.reduced_modulus * math.sqrt(SILICA.reduced_radius * SILICA.equilibrium_overlap)
    assert omega == pytest.approx(math.sqrt(k / (0.5 * SILICA.mass)), rel=1e-14) and "δ_eq" in mode
    assert omega == pytest.approx(6.4e8, rel=0.01)


def test_jkr_stiffest_mode_is_the_largest_of_the_normal_mode_and_the_springs():
    for material, wada in ((SILICA, WadaParameters()), (Material.silicate_seizinger(), WadaParameters.seizinger2012()),
                           (Material.ice_wada(), WadaParameters.wada2007())):
        p = jkr_wada.parameters(material, 0.0, 0.0, adem.Contact("jkr", "wada", wada=wada))
        m, r, r_red = material.mass, material.radius, material.reduced_radius
        inertia = 0.4 * m * r * r
        a0, f_c = material.jkr_equilibrium_radius, material.jkr_critical_force
        k_n = 1.2 * material.reduced_modulus * a0  # dF/dδ at δ_0: F(δ) by finite differences below
        d0 = a0 * a0 / (3 * r_red)
        h = 1e-4 * d0
        force = [jkr.jkr_normal_force(jkr.jkr_contact_radius(d, a0, r_red), a0, f_c) for d in (d0 - h, d0 + h)]
        assert (force[1] - force[0]) / (2 * h) == pytest.approx(k_n, rel=1e-6)
        assert 2 * math.pi / math.sqrt(k_n / (0.5 * m)) == pytest.approx(material.jkr_oscillation_period, rel=1e-12)
        k_s = wada.sliding_stiffness_scale * 8 * p.shear_red * a0
        k_r = wada.rolling_stiffness_scale * 4 * f_c / r_red
        k_t = wada.twisting_stiffness_scale * 16 / 3 * p.shear_red * a0**3
        omegas = {"JKR normal": k_n / (0.5 * m), "sliding": k_s * (2 / m + 2 * r * r / inertia),
                  "rolling": 2 * k_r * r_red**2 / inertia, "twisting": 2 * k_t / inertia}
        mode, omega = jkr_wada.stiffest_mode(p, r_red, m)
        name = max(omegas, key=omegas.get)
        assert mode.startswith(name) and omega == pytest.approx(math.sqrt(omegas[name]), rel=1e-14)
    # silica: the sliding spring (ω = 1.22e9 rad/s) is faster than the JKR normal mode (5.3e8)
    assert jkr_wada.stiffest_mode(jkr_wada.parameters(SILICA, 0.0, 0.0), SILICA.reduced_radius,
                                  SILICA.mass)[0] == "sliding spring"


@pytest.mark.parametrize("law", [adem.Contact(), JKR], ids=["dmt+viscous", "jkr+wada"])
def test_a_step_beyond_the_stiffest_mode_is_refused_naming_dt_the_mode_and_the_largest_dt(law):
    p = law.parameters(SILICA, 0.0, 0.0, SILICA.radius)
    mode, omega = law.module().stiffest_mode(p, SILICA.reduced_radius, SILICA.mass)
    largest = 0.5 / omega
    adem.Simulation(_pair(), dt=0.99 * largest, threads=1, contact=law)   # accepted
    with pytest.raises(ValueError) as info:
        adem.Simulation(_pair(), dt=1.01 * largest, threads=1, contact=law)
    msg = str(info.value)
    assert f"dt = {1.01 * largest:.3g} s is too large" in msg and mode in msg and f"below {largest:.3g} s" in msg


def test_without_a_dt_a_simulation_and_a_config_take_the_law_s_default():
    assert adem.Simulation(_pair(), threads=1).dt == contact.DEFAULT_DT == 2.5e-11
    assert adem.Simulation(_pair(), threads=1, contact=JKR).dt == jkr_wada.DEFAULT_DT
    base = {"scenario": {"kind": "impact"}, "aggregate": {"length": 20, "width": 10, "filling": 0.2},
            "impact": {"velocity": 1.0}}
    assert resolve_config(base)["run"]["dt"] == contact.DEFAULT_DT
    assert resolve_config({**base, "contact": {"normal": "jkr", "friction": "wada"}})["run"]["dt"] == jkr_wada.DEFAULT_DT
    assert resolve_config({**base, "contact": {"normal": "jkr", "friction": "wada"}, "run": {"dt": 5e-11}})[
        "run"]["dt"] == 5e-11


def _bond_overlaps(state):
    r = state.radii[0]
    pairs = cKDTree(state.positions).query_pairs(2 * r * (1 + 1e-6), output_type="ndarray")
    d = np.linalg.norm(state.positions[pairs[:, 0]] - state.positions[pairs[:, 1]], axis=1)
    return 2 * r - d


@pytest.mark.parametrize("build", [lambda law: bpca_aggregate(40, 3, contact=law),
                                   lambda law: porous_cuboid(12, 8, 0.15, 2, contact=law)], ids=["bpca", "cuboid"])
def test_builders_bond_at_the_rest_overlap_of_the_law(build):
    d0 = SILICA.jkr_equilibrium_radius ** 2 / (3 * SILICA.reduced_radius)
    assert jkr_wada.rest_overlap(SILICA, SILICA.reduced_radius) == pytest.approx(d0, rel=1e-14)
    for law, rest in ((None, SILICA.equilibrium_overlap), (JKR, d0)):
        overlaps = _bond_overlaps(build(law).state)
        assert np.max(overlaps) == pytest.approx(rest, rel=1e-6)   # the bonds, no deeper overlap
        assert np.sum(np.abs(overlaps - rest) < 1e-6 * rest) >= 0.5 * len(build(law).state)


def test_a_jkr_body_built_for_jkr_starts_at_rest_at_equilibrium():
    body = bpca_aggregate(30, 5, contact=JKR).state
    sim = adem.Simulation(body, threads=1, contact=JKR)
    f = sim.forces
    # every bond at δ_0 carries no normal force: the net forces are round-off of F_c
    assert np.max(np.linalg.norm(f, axis=1)) < 1e-9 * SILICA.jkr_critical_force
    sim_seed_bonds = adem.Simulation(bpca_aggregate(30, 5).state, threads=1, contact=JKR)
    assert np.max(np.linalg.norm(sim_seed_bonds.forces, axis=1)) > 0.1 * SILICA.jkr_critical_force
