"""Compression measurements (issue 20) against closed forms and synthetic P(φ) curves."""
import math

import numpy as np
import pytest

from adem import Box
from adem.analysis import (bin_means, branch_vectors, compare_curves, fit_compression_law, fit_power_law,
                           piston_pressure, stress_tensor, wall_branches)

R = 0.76e-6
M_RED = 54e9 / (2 * (1 - 0.17**2))                      # reduced modulus of silica [Pa]


def hertz(delta, r_red=R / 2):
    return 4 / 3 * M_RED * math.sqrt(r_red * delta) * delta


# --------------------------------------------------------------------------- stress tensor
def test_two_grains_overlapping_along_x_give_the_closed_form_virial():
    delta, volume = 2e-9, (10 * R) ** 3
    d, f = 2 * R - delta, hertz(2e-9)
    box = Box(8 * R, 8 * R)
    positions = np.array([[0.5 * R, 3 * R, 0.0], [box.lx + 0.5 * R - d, 3 * R, 0.0]])   # j across x = 0
    r = branch_vectors(positions, [1], [0], box)                       # from grain 1 to grain 0
    assert r == pytest.approx(np.array([[d, 0, 0]]), rel=1e-9)
    stress = stress_tensor(r, [[f, 0, 0]], volume)                     # repulsion pushes grain 0 along +x
    want = np.zeros((3, 3))
    want[0, 0] = -d * f / volume
    assert stress.tensor == pytest.approx(want, abs=1e-12 * d * f / volume)
    assert stress.pressure == pytest.approx(d * f / (3 * volume), rel=1e-12) and stress.pressure > 0
    assert stress.contact_pressure == stress.pressure and not stress.kinetic.any()
    adhesive = stress_tensor(r, [[-f, 0, 0]], volume)                   # a pulling contact: tension
    assert adhesive.pressure == pytest.approx(-stress.pressure)


def test_the_pair_virial_is_the_sum_of_position_times_total_force():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(30, 3)) * R
    i, j = np.triu_indices(30, 1)
    forces = rng.normal(size=(i.size, 3)) * 1e-7                      # force on j; −force on i
    per_grain = np.zeros((30, 3))
    np.add.at(per_grain, j, forces)
    np.add.at(per_grain, i, -forces)
    stress = stress_tensor(branch_vectors(x, i, j), forces, 1e-15)
    assert stress.tensor == pytest.approx(-np.einsum("ia,ib->ab", x, per_grain) / 1e-15, rel=1e-9, abs=1e-3)
    rotated = stress_tensor(branch_vectors(x, j, i), -forces, 1e-15)   # the same pairs named the other way
    assert rotated.tensor == pytest.approx(stress.tensor, rel=1e-12)


def test_the_kinetic_part_of_free_grains():
    rng = np.random.default_rng(4)
    masses, v = rng.uniform(1, 3, 50) * 3.7e-15, rng.normal(size=(50, 3)) * 0.1
    volume = 1e-15
    stress = stress_tensor(np.zeros((0, 3)), np.zeros((0, 3)), volume, masses, v)
    assert stress.tensor == pytest.approx(-(masses[:, None, None] * v[:, :, None] * v[:, None, :]).sum(0) / volume)
    assert stress.pressure == pytest.approx(2 / 3 * 0.5 * np.sum(masses * np.sum(v**2, 1)) / volume)
    assert stress.tensor == pytest.approx(stress.tensor.T) and not stress.contact.any()
    with pytest.raises(ValueError, match="both"):
        stress_tensor(np.zeros((0, 3)), np.zeros((0, 3)), volume, masses=masses)
    with pytest.raises(ValueError, match="volume"):
        stress_tensor(np.zeros((0, 3)), np.zeros((0, 3)), 0.0)


def test_piston_pressure_is_the_normal_force_per_area():
    forces = np.array([[1e-7, 0, 2e-7], [-1e-7, 5e-8, 3e-7]])
    assert piston_pressure(forces, 1e-10) == pytest.approx(5e-7 / 1e-10)
    assert piston_pressure(forces.sum(0), 1e-10, normal=(0, 0, -3)) == pytest.approx(-5e-7 / 1e-10)
    with pytest.raises(ValueError, match="area"):
        piston_pressure(forces, -1.0)


def test_a_column_between_two_walls_has_sigma_zz_minus_the_piston_pressure():
    """Floor grain, three mobile grains, piston grain stacked along z, every contact pressed
    with F: with the wall contacts' branches cut at the contact point, Σ r_z F_z = F H, so
    σ_zz = −F / A over V = A H (H = 6R between the floor's top and the piston's bottom)."""
    f, area = 3e-7, (4 * R) ** 2
    z = np.array([-1.0, 1.0, 3.0, 5.0, 7.0]) * R
    immobile = np.array([True, False, False, False, True])
    i, j = np.arange(4), np.arange(1, 5)
    r = np.column_stack([np.zeros(4), np.zeros(4), z[j] - z[i]])
    cut = wall_branches(i, j, r, np.full(5, R), immobile)
    assert cut[:, 2] == pytest.approx([R, 2 * R, 2 * R, R], rel=1e-12)
    stress = stress_tensor(cut, np.tile([0.0, 0.0, f], (4, 1)), area * 6 * R)
    assert stress.tensor[2, 2] == pytest.approx(-piston_pressure([0.0, 0.0, f], area), rel=1e-12)
    big = wall_branches([0, 1], [1, 2], r[:2], np.array([R, 2 * R, R]), np.array([True, False, True]))
    assert big[:, 2] == pytest.approx([2 / 3 * r[0, 2], 2 / 3 * r[1, 2]], rel=1e-12)    # R_m / (R_i + R_j)
    assert not wall_branches([0], [4], r[:1], np.full(5, R), immobile).any()           # two wall grains: none


def test_bin_means_average_a_curve_in_bins_of_ln_phi():
    phi = np.geomspace(0.1, 0.4, 400)                                 # 100 rows per bin of 4
    binned = bin_means(phi, {"p": phi**3, "one": np.ones_like(phi)}, 4)
    assert binned["rows"].tolist() == [100, 100, 100, 100]
    assert binned["filling"] == pytest.approx([phi[k:k + 100].mean() for k in range(0, 400, 100)], rel=1e-12)
    assert binned["p"] == pytest.approx([np.mean(phi[k:k + 100] ** 3) for k in range(0, 400, 100)], rel=1e-12)
    assert np.all(binned["one"] == 1.0)
    gap = bin_means(np.r_[0.1, 0.11, 0.4], {"p": np.array([1.0, 3.0, 5.0])}, 6)   # empty bins left out
    assert gap["rows"].tolist() == [2, 1] and gap["p"].tolist() == [2.0, 5.0]
    with pytest.raises(ValueError, match="bins"):
        bin_means(phi, {}, 0)


# --------------------------------------------------------------------------- fits of P(φ)
PHI = np.linspace(0.15, 0.5, 25)


def test_power_law_fit_recovers_noiseless_and_noisy_parameters():
    exact = fit_power_law(PHI, 3e5 * PHI**4.2)
    assert exact.p0 == pytest.approx(3e5, rel=1e-10) and exact.exponent == pytest.approx(4.2, rel=1e-12)
    assert exact(0.3) == pytest.approx(3e5 * 0.3**4.2)
    rng = np.random.default_rng(5)
    inside = []
    for _ in range(200):
        fit = fit_power_law(PHI, 3e5 * PHI**4.2 * np.exp(rng.normal(0, 0.05, PHI.size)))
        inside.append([abs(fit.p0 - 3e5) < fit.p0_error, abs(fit.exponent - 4.2) < fit.exponent_error])
    coverage = np.mean(inside, axis=0)                                # one-sigma intervals: about 68 %
    assert np.all((coverage > 0.58) & (coverage < 0.78)), coverage


def test_compression_law_fit_recovers_noiseless_and_noisy_parameters():
    law = lambda phi: 2e4 * (1 / phi - 1 / 0.6) ** -3.0              # noqa: E731
    exact = fit_compression_law(PHI, law(PHI))
    assert exact.c == pytest.approx(2e4, rel=1e-6) and exact.phi_max == pytest.approx(0.6, rel=1e-7)
    assert exact(0.4) == pytest.approx(law(0.4), rel=1e-6) and exact.n == PHI.size
    rng = np.random.default_rng(7)
    inside = []
    for _ in range(100):
        fit = fit_compression_law(PHI, law(PHI) * np.exp(rng.normal(0, 0.05, PHI.size)))
        inside.append([abs(fit.c - 2e4) < 2 * fit.c_error, abs(fit.phi_max - 0.6) < 2 * fit.phi_max_error])
        assert fit.phi_max_error < 0.1
    coverage = np.mean(inside, axis=0)                                # two-sigma intervals: about 95 %
    assert np.all(coverage > 0.88), coverage


def test_fits_reject_bad_data():
    with pytest.raises(ValueError, match="P > 0"):
        fit_power_law(PHI, PHI - 0.2)
    with pytest.raises(ValueError, match="at least 3"):
        fit_compression_law(PHI[:2], PHI[:2])
    with pytest.raises(ValueError, match=r"\(0, 1\]"):
        fit_power_law(PHI * 3, PHI)
    with pytest.raises(ValueError, match="finite"):
        fit_compression_law(np.r_[PHI, np.nan], np.r_[PHI, 1.0])
    with pytest.raises(ValueError, match="same length"):
        fit_power_law(PHI, PHI[:-1])
    with pytest.raises(ValueError, match="distinct"):
        fit_compression_law([0.2, 0.2, 0.3, 0.3], [1.0, 1.0, 2.0, 2.0])
    with pytest.raises(ValueError, match="bound"):                   # slope 1 < 3 in log: φ_max → ∞
        fit_compression_law(PHI, 1e3 * PHI)


# --------------------------------------------------------------------------- quasi-static check
def test_compare_curves_on_the_common_range():
    phi_b = np.linspace(0.2, 0.5, 31)
    phi_a = np.linspace(0.25, 0.6, 17)                                # other sampling, partial overlap
    reference = lambda phi: 1.0 + phi                                 # noqa: E731   linear: exact interpolation
    faster = lambda phi: 1.0 + phi + 0.1 * (phi - 0.25)               # noqa: E731
    result = compare_curves(phi_a, faster(phi_a), phi_b, reference(phi_b))
    assert (result.phi_lo, result.phi_hi) == pytest.approx((0.25, 0.5))
    assert result.max_relative_difference == pytest.approx(0.025 / 1.5, rel=1e-12)
    assert result.phi_at_max == pytest.approx(0.5)
    inner = compare_curves(phi_a, faster(phi_a), phi_b, reference(phi_b), phi_range=(0.0, 0.4))
    assert inner.max_relative_difference == pytest.approx(0.015 / 1.4, rel=1e-12) and inner.phi_hi == 0.4
    same = compare_curves(np.r_[phi_b, phi_b], np.r_[reference(phi_b), reference(phi_b)], phi_b, reference(phi_b))
    assert same.max_relative_difference == 0.0                        # repeated φ are merged
    with pytest.raises(ValueError, match="common"):
        compare_curves(phi_b, reference(phi_b), phi_b + 0.31, reference(phi_b))
    with pytest.raises(ValueError, match="reference pressure is 0"):
        compare_curves(phi_a, faster(phi_a), phi_b, 0 * phi_b)
