"""Collision measurements (issue 19) against hand-made configurations with known answers."""
import itertools
import math

import numpy as np
import pytest

from adem import Box
from adem.analysis import (OutcomeThresholds, body_motion, classify_collision, collision_fragments,
                           contact_pairs, coordination_number, filling_factor_gyration,
                           filling_factor_hull, fragments, growth_efficiency, restitution)

R = 0.76e-6
M = 4 / 3 * math.pi * R**3 * 2000.0
D = 2 * R - 0.5e-9                                     # bonded neighbours: δ = 0.5 nm


def chain(n, start, direction=(1.0, 0.0, 0.0)):
    return np.asarray(start, float) + D * np.arange(n)[:, None] * np.asarray(direction, float)


def block(nx, ny, nz, start=(0.0, 0.0, 0.0), spacing=D):
    grid = np.array(list(itertools.product(range(nx), range(ny), range(nz))), float)
    return np.asarray(start, float) + spacing * grid


# --------------------------------------------------------------------------- open-box contacts
def test_open_box_contacts_match_a_brute_force_search_without_images():
    rng = np.random.default_rng(3)
    positions = rng.uniform(-10 * R, 10 * R, (300, 3))
    radii = R * rng.uniform(0.7, 1.3, 300)
    i, j = contact_pairs(positions, radii, None)
    d = np.linalg.norm(positions[:, None] - positions[None], axis=2)
    want = {(int(a), int(b)) for a, b in zip(*np.nonzero(d < radii[:, None] + radii[None])) if a < b}
    assert np.all(i < j) and set(zip(i.tolist(), j.tolist())) == want and len(want) > 50


def test_open_box_does_not_wrap_but_the_periodic_box_does():
    box = Box(20 * R, 20 * R)
    positions = np.array([[0.4 * R, 5 * R, 0.0], [box.lx - D + 0.4 * R, 5 * R, 0.0]])   # bonded across x = 0
    assert len(contact_pairs(positions, R, box)[0]) == 1
    assert len(contact_pairs(positions, R, None)[0]) == 0
    assert fragments(positions, R, None).sizes.tolist() == [1, 1]


# --------------------------------------------------------------------------- fragments by contact
def test_fragments_by_contact_are_ordered_by_mass_not_by_count():
    light = chain(5, (0, 0, 0))                                  # 5 grains of mass m
    heavy = chain(3, (0, 2 * R + 1e-9, 0))                       # 3 grains of 3m, 1 nm gap to the first chain
    lone = np.array([[30 * R, 30 * R, 30 * R]])
    positions = np.vstack([light, heavy, lone])
    masses = np.array([M] * 5 + [3 * M] * 3 + [0.5 * M])
    result = collision_fragments(positions, R, masses)
    assert result.n_fragments == 3
    assert result.masses == pytest.approx([9 * M, 5 * M, 0.5 * M], rel=1e-14)
    assert result.sizes.tolist() == [3, 5, 1]
    assert result.labels.tolist() == [1] * 5 + [0] * 3 + [2]
    assert result.largest_mass == pytest.approx(9 * M) and result.second_mass == pytest.approx(5 * M)
    assert result.total_mass == pytest.approx(14.5 * M)
    single = collision_fragments(lone, R, M)
    assert single.n_fragments == 1 and single.second_mass == 0.0


def test_growth_efficiency_of_wada():
    assert growth_efficiency(10.0, 6.0, 4.0) == pytest.approx(1.0)       # all stuck
    assert growth_efficiency(7.0, 6.0, 4.0) == pytest.approx(0.25)
    assert growth_efficiency(3.0, 6.0, 4.0) == pytest.approx(-0.75)      # eroded target
    with pytest.raises(ValueError, match="projectile_mass"):
        growth_efficiency(1.0, 1.0, 0.0)


# --------------------------------------------------------------------------- outcomes
def two_bodies(target, projectile, v_target, v_projectile):
    positions = np.vstack([target, projectile])
    origin = np.r_[np.zeros(len(target), int), np.ones(len(projectile), int)]
    velocities = np.where(origin[:, None] == 0, v_target, v_projectile).astype(float)
    return positions, velocities, origin


def test_sticking_when_one_fragment_holds_both_bodies():
    target, projectile = block(2, 2, 2), block(2, 2, 1, start=(2 * D, 0, 0))    # touching faces
    positions, velocities, origin = two_bodies(target, projectile, (0.1, 0, 0), (0.1, 0, 0))
    out = classify_collision(positions, R, M, velocities, origin, impact_velocity=(-1.0, 0, 0))
    assert out.label == "sticking" and out.fragments.n_fragments == 1
    assert out.growth_efficiency == pytest.approx(1.0) and math.isnan(out.restitution)
    assert out.target_fragment == out.projectile_fragment == 0 and math.isnan(out.separation_speed)


def test_bouncing_with_restitution_of_the_centres_of_mass():
    target, projectile = block(2, 2, 2), block(2, 2, 1, start=(5 * D, 0, D / 2))   # centres apart along +x
    positions, velocities, origin = two_bodies(target, projectile, (-0.1, 0.0, 0.0), (0.3, 0.2, 0.0))
    out = classify_collision(positions, R, M, velocities, origin, impact_velocity=(-1.0, 0, 0))
    assert out.label == "bouncing" and out.growth_efficiency == 0.0                # M_largest = M_T
    assert out.target_retained == out.projectile_retained == 1.0
    assert out.separation_speed == pytest.approx(0.4)
    assert out.restitution == pytest.approx(math.hypot(0.4, 0.2))
    normal = classify_collision(positions, R, M, velocities, origin, impact_velocity=(-1.0, 0, 0),
                                normal=(2.0, 0, 0))
    assert normal.restitution == pytest.approx(0.4)
    closing = classify_collision(positions, R, M, -velocities, origin, impact_velocity=(-1.0, 0, 0))
    assert closing.label == "undetermined" and math.isnan(closing.restitution)


def test_restitution_weights_grains_by_mass():
    velocities = np.array([[0, 0, 0], [0, 0, 3.0], [0, 0, -1.0], [0, 0, -1.0]])
    masses = np.array([1.0, 1.0, 1.0, 3.0])
    labels = np.array([0, 0, 1, 1])
    assert restitution(velocities, masses, labels, 0, 1, (0, 0, 5.0)) == pytest.approx(2.5 / 5)
    assert restitution(velocities, masses, labels, 0, 1, (3.0, 0, 4.0), normal=(0, 0, -1)) == pytest.approx(2.5 / 4)
    with pytest.raises(ValueError, match="impact velocity"):
        restitution(velocities, masses, labels, 0, 1, (0, 5.0, 0), normal=(0, 0, 1))
    r, v = body_motion(np.eye(4, 3), velocities, masses, labels == 1)
    assert v == pytest.approx([0, 0, -1.0]) and r == pytest.approx([0, 0, 0.25])


def test_mass_transfer_when_the_target_grows_and_the_projectile_breaks():
    target = block(2, 2, 2)
    stuck = chain(2, (2 * D, 0, 0))                              # two projectile grains bonded to the target
    remnant = chain(3, (10 * D, 0, 0))                           # the rest flies off
    positions, velocities, origin = two_bodies(target, np.vstack([stuck, remnant]), (0, 0, 0), (0, 0, 0))
    velocities[-3:, 0] = 0.5
    out = classify_collision(positions, R, M, velocities, origin)
    assert out.label == "mass_transfer"
    assert out.growth_efficiency == pytest.approx(2 / 5) and out.projectile_retained == pytest.approx(3 / 5)
    assert out.target_fragment == 0 and out.projectile_fragment == 1
    stricter = classify_collision(positions, R, M, velocities, origin, thresholds=OutcomeThresholds(growth=0.5))
    assert stricter.label == "fragmentation"


def test_fragmentation_when_both_bodies_shatter_or_the_target_is_eroded():
    target, projectile = block(2, 2, 2, spacing=3 * R), block(2, 2, 1, start=(9 * R, 0, 0), spacing=3 * R)
    positions, velocities, origin = two_bodies(target, projectile, (0, 0, 0), (0, 0, 0))
    out = classify_collision(positions, R, M, velocities, origin)          # every grain alone
    assert out.label == "fragmentation" and out.fragments.n_fragments == 12
    assert out.growth_efficiency == pytest.approx((1 - 8) / 4)
    # the projectile bounces off intact but takes no grain, while 2 of the 8 target grains are knocked off
    target = np.vstack([block(2, 2, 2)[:6], [[-10 * D, 0, 0], [-10 * D, 5 * D, 0]]])
    projectile = block(2, 2, 1, start=(5 * D, 0, 0))
    positions, velocities, origin = two_bodies(target, projectile, (0, 0, 0), (0.3, 0, 0))
    eroded = classify_collision(positions, R, M, velocities, origin)
    assert eroded.label == "fragmentation" and eroded.target_retained == pytest.approx(0.75)
    assert eroded.growth_efficiency == pytest.approx(-2 / 4)
    lenient = classify_collision(positions, R, M, velocities, origin, thresholds=OutcomeThresholds(intact=0.7))
    assert lenient.label == "bouncing"


def test_outcome_arguments_are_checked():
    positions = block(2, 1, 1)
    with pytest.raises(ValueError, match="origin"):
        classify_collision(positions, R, M, np.zeros((2, 3)), [0, 0])
    with pytest.raises(ValueError, match="origin"):
        classify_collision(positions, R, M, np.zeros((2, 3)), [0, 2])
    with pytest.raises(ValueError, match="intact"):
        OutcomeThresholds(intact=0.4)
    with pytest.raises(ValueError, match="masses"):
        collision_fragments(positions, R, [M, -M])


# --------------------------------------------------------------------------- structure
def test_gyration_filling_factor_of_a_cube_of_eight_grains_and_of_an_unequal_pair():
    corners = R * np.array(list(itertools.product((-1.0, 1.0), repeat=3))) + 7 * R
    # R_g² = 3 R², R_c = sqrt(5) R, φ = 8 R³ / R_c³
    assert filling_factor_gyration(corners, R) == pytest.approx(8 / 5**1.5, rel=1e-12)
    d = 3 * R
    pair = np.array([[0, 0, 0], [d, 0, 0]])
    rg2 = 8 / 81 * d**2                                              # volume weights 1/9, 8/9
    assert filling_factor_gyration(pair, [R, 2 * R]) == pytest.approx(9 * R**3 / (5 / 3 * rg2) ** 1.5, rel=1e-12)
    with pytest.raises(ValueError, match="2 grains"):
        filling_factor_gyration(corners[:1], R)


def test_gyration_filling_factor_of_a_homogeneous_ball():
    rng = np.random.default_rng(1)
    n, ball = 20000, 40 * R                                          # centres uniform in a ball
    points = rng.normal(size=(n, 3))
    points *= ball * rng.uniform(size=(n, 1)) ** (1 / 3) / np.linalg.norm(points, axis=1, keepdims=True)
    assert filling_factor_gyration(points, R) == pytest.approx(n * (R / ball) ** 3, rel=0.02)


def test_hull_filling_factor_of_cubic_lattice_blocks():
    v_grain = 4 / 3 * math.pi * R**3
    for shape in [(3, 3, 3), (2, 4, 5)]:
        n = np.prod(shape)
        a, b, c = (2 * R * (k - 1) for k in shape)
        cubic = block(*shape, start=(R, -4 * R, 2 * R), spacing=2 * R)
        assert filling_factor_hull(cubic, R, grown=False) == pytest.approx(n * v_grain / (a * b * c), rel=1e-12)
        grown = a * b * c + 2 * (a * b + b * c + c * a) * R + math.pi * (a + b + c) * R**2 + v_grain
        assert filling_factor_hull(cubic, R) == pytest.approx(n * v_grain / grown, rel=1e-12)
    big = filling_factor_hull(block(12, 12, 12, spacing=2 * R), R)
    assert math.pi / 6 < big < 0.53                                  # simple cubic packing, from above


def test_grown_hull_of_a_regular_tetrahedron_by_steiner():
    edge = 2 * R
    tet = edge / math.sqrt(8) * np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]])
    volume, area = edge**3 / (6 * math.sqrt(2)), math.sqrt(3) * edge**2
    mean_curvature = 0.5 * 6 * edge * (math.pi - math.acos(1 / 3))  # exterior dihedral angle per edge
    grown = volume + area * R + mean_curvature * R**2 + 4 / 3 * math.pi * R**3
    assert filling_factor_hull(tet, R) == pytest.approx(4 * 4 / 3 * math.pi * R**3 / grown, rel=1e-12)
    with pytest.raises(ValueError, match="plane"):
        filling_factor_hull(block(3, 3, 1), R)


def test_coordination_number_of_a_bonded_block_and_a_chain():
    cube = block(3, 3, 3)                                            # 54 bonds among 27 grains
    assert coordination_number(cube, R) == pytest.approx(108 / 27)
    assert coordination_number(cube, R, select=[13]) == 6.0          # the centre grain
    corner = np.zeros(27, bool)
    corner[0] = True
    assert coordination_number(cube, R, select=corner) == 3.0
    assert coordination_number(chain(5, (0, 0, 0)), R) == pytest.approx(8 / 5)
