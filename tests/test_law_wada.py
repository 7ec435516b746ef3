"""The sliding, rolling and twisting springs of adem.model.wada: elastic below their critical
displacements, yielding and dissipating beyond, the rolling energy of a quarter turn, and
the turning of a stored displacement with the contact."""
import ast
import inspect
import math

import numpy as np
import pytest

from adem.model import contact, jkr, jkr_wada, law, wada

RADIUS = 0.6e-6
R_RED = 0.5 * RADIUS
GAMMA = 0.020
YOUNG = 54e9
NU = 0.17
XI_CRIT = 2e-9
MODULUS = YOUNG / (2 * (1 - NU**2))
A0 = jkr.jkr_equilibrium_radius(GAMMA, R_RED, MODULUS)
F_C = jkr.jkr_critical_force(GAMMA, R_RED)
G_RED = wada.reduced_shear_modulus(YOUNG, NU)
K_S = wada.sliding_stiffness(G_RED, A0, 1.0)
XI_S = wada.critical_sliding_displacement(A0, NU, 1.0)


def walk(path, k, crit, start=(0.0, 0.0, 0.0)):
    """Drive a yield spring through the increments ``path`` (N, 3); returns the final
    displacement, the forces (N, 3), the stored energies and the total dissipated."""
    x = start
    forces, stored, dissipated = [], [], 0.0
    for d in path:
        x0, x1, x2, f0, f1, f2, e, w = wada.yield_spring(*x, *d, k, crit)
        x = (x0, x1, x2)
        forces.append((f0, f1, f2))
        stored.append(e)
        dissipated += w
    return np.array(x), np.array(forces), np.array(stored), dissipated


def test_wada_constants_match_their_definitions():
    shear = YOUNG / (2 * (1 + NU))
    assert G_RED == pytest.approx(shear / (2 * (2 - NU)), rel=1e-15)
    assert K_S == pytest.approx(8 * G_RED * A0, rel=1e-15)
    assert wada.rolling_stiffness(F_C, R_RED, 8.0) == pytest.approx(8 * 4 * F_C / R_RED, rel=1e-15)
    assert wada.twisting_stiffness(G_RED, A0, 1.0) == pytest.approx(16 / 3 * G_RED * A0**3, rel=1e-15)
    assert XI_S == pytest.approx((2 - NU) / (16 * math.pi) * A0, rel=1e-15)
    assert wada.CRITICAL_TWIST_ANGLE == 1 / (16 * math.pi)
    # the rolling energy of Dominik & Tielens (1997): 6π² γ R* ξ_crit
    k_r = wada.rolling_stiffness(F_C, R_RED, 1.0)
    assert wada.rolling_energy(k_r, R_RED, XI_CRIT) == pytest.approx(6 * math.pi**2 * GAMMA * R_RED * XI_CRIT,
                                                                     rel=1e-14)


def test_sliding_spring_below_its_critical_displacement_is_elastic_and_returns_its_energy():
    rng = np.random.default_rng(1)
    # a wandering path that stays inside 0.9 ξ_s, then straight back to the origin
    points = [np.zeros(3)]
    for _ in range(400):
        p = points[-1] + rng.normal(size=3) * 0.02 * XI_S
        points.append(p if np.linalg.norm(p) < 0.9 * XI_S else points[-1])
    back = np.linspace(points[-1], 0.0, 50)[1:]
    targets = np.array(points[1:] + list(back))
    path = np.diff(np.vstack([np.zeros(3), targets]), axis=0)
    x, forces, stored, dissipated = walk(path, K_S, XI_S)
    assert dissipated == 0.0
    np.testing.assert_allclose(forces, -K_S * targets, rtol=1e-12, atol=1e-12 * K_S * XI_S)
    np.testing.assert_allclose(stored, 0.5 * K_S * (targets**2).sum(axis=1), rtol=1e-12, atol=1e-30)
    assert stored[-1] < 1e-20 * K_S * XI_S**2 and np.abs(x).max() < 1e-12 * XI_S


def test_sliding_spring_beyond_its_critical_displacement_yields_and_dissipates():
    direction = np.array([0.6, -0.8, 0.0])
    n_steps, length = 2000, 10 * XI_S
    h = length / n_steps
    x, forces, stored, dissipated = walk(np.tile(h * direction, (n_steps, 1)), K_S, XI_S)
    # the force is capped at k ξ_s along the motion, the displacement at ξ_s
    np.testing.assert_allclose(forces[-1], -K_S * XI_S * direction, rtol=1e-12)
    assert np.linalg.norm(x) == pytest.approx(XI_S, rel=1e-14)
    assert np.abs(np.linalg.norm(forces, axis=1)).max() <= K_S * XI_S * (1 + 1e-14)
    # dissipated = yield force × slip (length − ξ_s), and nothing is lost: stored +
    # dissipated is the work ½ k ξ_s² + k ξ_s (length − ξ_s) of the capped force on the path
    slip_work = K_S * XI_S * (length - XI_S)
    assert dissipated == pytest.approx(slip_work, rel=1e-9)
    assert stored[-1] + dissipated == pytest.approx(slip_work + 0.5 * K_S * XI_S**2, rel=1e-9)


def test_sliding_spring_unloads_elastically_from_its_moved_anchor():
    d = np.array([1.0, 0.0, 0.0])
    h = XI_S / 100
    out = np.tile(h * d, (500, 1))        # to 5 ξ_s: yields over the last 4 ξ_s
    back = np.tile(-h * d, (150, 1))      # back by 1.5 ξ_s: elastic for 2 ξ_s' worth
    x, forces, stored, dissipated = walk(np.vstack([out, back[:100]]), K_S, XI_S)
    before = dissipated
    assert np.linalg.norm(x) < 1e-12 * XI_S and stored[-1] < 1e-20 * K_S * XI_S**2  # back at the anchor
    x, forces, stored, dissipated = walk(back[100:], K_S, XI_S, start=tuple(x))
    assert dissipated == 0.0 and x[0] == pytest.approx(-0.5 * XI_S, rel=1e-10)
    assert before == pytest.approx(K_S * XI_S * 4 * XI_S, rel=1e-9)


def test_twisting_spring_is_elastic_below_and_yields_beyond_its_critical_angle():
    k_t = wada.twisting_stiffness(G_RED, A0, 1.0)
    phi_c = wada.CRITICAL_TWIST_ANGLE
    phi, work = 0.0, 0.0
    for dphi in [0.01 * phi_c] * 90 + [-0.01 * phi_c] * 90:
        phi, tau, e, w = wada.yield_twist(phi, dphi, k_t, phi_c)
        assert tau == pytest.approx(-k_t * phi, rel=1e-15) and e == pytest.approx(0.5 * k_t * phi**2, rel=1e-15)
        work += w
    assert work == 0.0 and abs(phi) < 1e-14 * phi_c
    h = 0.001 * phi_c
    for _ in range(3000):  # to −3 φ_c
        phi, tau, e, w = wada.yield_twist(phi, -h, k_t, phi_c)
        work += w
    assert phi == -phi_c and tau == pytest.approx(k_t * phi_c, rel=1e-15)
    assert work == pytest.approx(k_t * phi_c * 2 * phi_c, rel=1e-9)


def test_rolling_torque_is_minus_the_derivative_of_the_rolling_energy():
    k_r = wada.rolling_stiffness(F_C, R_RED, 1.0)
    n = np.array([0.0, 0.6, 0.8])
    xi = np.array([0.3, -0.8, 0.6]) * 0.4 * XI_CRIT
    xi -= xi.dot(n) * n
    f = -k_r * xi
    tau = np.array(wada.rolling_torque(*n, *f, R_RED))
    for axis in np.eye(3):
        eps = 1e-6
        dxi = R_RED * np.cross(eps * axis, n)  # turning grain i by eps about axis
        du = 0.5 * k_r * (np.sum((xi + dxi) ** 2) - np.sum((xi - dxi) ** 2)) / (2 * eps)
        assert -du == pytest.approx(tau.dot(axis), rel=1e-8, abs=1e-12 * abs(tau).max())


def test_rolling_a_grain_a_quarter_turn_dissipates_the_rolling_energy():
    """Grain i rolls without sliding on a fixed equal grain j until the two have turned by
    π/2 against each other (i's centre goes 45° round j): the pointers move apart by
    π R*/2 and the yielded spring dissipates E_roll = 6π² γ R* ξ_crit."""
    k_r = wada.rolling_stiffness(F_C, R_RED, 1.0)
    n_steps = 20000
    omega_orbit = 1e5  # rad/s
    dt = (math.pi / 4) / omega_orbit / n_steps
    xi = (0.0, 0.0, 0.0)
    zeta = (0.0, 0.0, 0.0)
    diss_roll = diss_slide = stored = 0.0
    for k in range(n_steps):
        theta = (k + 0.5) * omega_orbit * dt  # mid-step geometry
        c, s = math.cos(theta), math.sin(theta)
        dx, dy = -2 * RADIUS * c, -2 * RADIUS * s  # x_j − x_i with j at the origin
        vix, viy = -2 * RADIUS * omega_orbit * s, 2 * RADIUS * omega_orbit * c
        (delta, nx, ny, nz, v_n, vtx, vty, vtz, wrx, wry, wrz, ww, li, lj) = contact.relative_motion(
            dx, dy, 0.0, RADIUS, RADIUS, vix, viy, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 2 * omega_orbit, 0.0, 0.0, 0.0, 0.0)
        assert math.hypot(vtx, vty) < 1e-9 * RADIUS * omega_orbit  # no sliding
        xi = wada.to_tangent_plane(*xi, nx, ny, nz)
        dxi = [R_RED * dt * q for q in (wry * nz - wrz * ny, wrz * nx - wrx * nz, wrx * ny - wry * nx)]
        *xi, fx, fy, fz, stored, w = wada.yield_spring(*xi, *dxi, k_r, XI_CRIT)
        diss_roll += w
        zeta = wada.to_tangent_plane(*zeta, nx, ny, nz)
        *zeta, _, _, _, _, w = wada.yield_spring(*zeta, vtx * dt, vty * dt, vtz * dt, K_S, XI_S)
        diss_slide += w
    e_roll = 6 * math.pi**2 * GAMMA * R_RED * XI_CRIT
    path = math.pi * R_RED / 2
    h = path / n_steps
    assert diss_slide == 0.0
    assert abs(xi[0] * nx + xi[1] * ny) < 1e-12 * XI_CRIT  # ξ stayed tangential
    # the first ξ_crit loads the spring (½ k ξ_c² stored at the end); the yielded force
    # k ξ_c then works over the rest of the path: k ξ_c (path − ξ_c) = E_roll − k ξ_c²
    assert stored == pytest.approx(0.5 * k_r * XI_CRIT**2, rel=1e-9)
    expected = e_roll - k_r * XI_CRIT**2
    assert diss_roll == pytest.approx(expected, rel=2 * h / path + 1e-9)
    assert diss_roll == pytest.approx(e_roll, rel=XI_CRIT / R_RED + h / XI_CRIT)


def test_stored_displacement_turns_into_the_new_tangent_plane_keeping_its_length():
    n = np.array([0.0, 0.0, 1.0])
    zeta = np.array([3e-10, -4e-10, 0.0])
    assert wada.to_tangent_plane(*zeta, *n) == tuple(zeta)
    for eps in (1e-3, 1e-2):
        rot = np.array([[1, 0, 0], [0, math.cos(eps), -math.sin(eps)], [0, math.sin(eps), math.cos(eps)]])
        out = np.array(wada.to_tangent_plane(*zeta, *(rot @ n)))
        assert abs(out.dot(rot @ n)) < 1e-16 and np.linalg.norm(out) == pytest.approx(np.linalg.norm(zeta), rel=1e-14)
        assert np.linalg.norm(out - rot @ zeta) < eps**2 * np.linalg.norm(zeta)  # the rotation, to first order
    assert wada.to_tangent_plane(0.0, 0.0, 0.0, *n) == (0.0, 0.0, 0.0)
    assert wada.to_tangent_plane(0.0, 0.0, 2e-10, *n) == (0.0, 0.0, 0.0)


def test_stored_displacement_follows_a_spin_of_the_pair_about_the_normal():
    n = np.array([0.6, 0.0, 0.8])
    zeta = np.array([0.8, 0.5, -0.6]) * 1e-10
    out = np.array(wada.turn_about_normal(*zeta, *n, 0.3))
    c, s = math.cos(0.3), math.sin(0.3)
    k = np.array([[0, -n[2], n[1]], [n[2], 0, -n[0]], [-n[1], n[0], 0]])  # Rodrigues
    np.testing.assert_allclose(out, (np.eye(3) + s * k + (1 - c) * k @ k) @ zeta, rtol=1e-14, atol=1e-26)


MODULES = (jkr, wada)


@pytest.mark.parametrize("module", MODULES, ids=lambda m: m.__name__)
def test_law_functions_keep_to_the_kernel_rules(module):
    """One return statement and no loop per function (adem.model.contact: SIMD and CUDA)."""
    tree = ast.parse(inspect.getsource(module))
    functions = [f for f in tree.body if isinstance(f, ast.FunctionDef)]
    assert functions
    for f in functions:
        nodes = list(ast.walk(f))
        assert sum(isinstance(n, ast.Return) for n in nodes) == 1, f.name
        assert not any(isinstance(n, (ast.For, ast.While, ast.comprehension)) for n in nodes), f.name


def test_law_functions_compile_with_numba_to_the_same_numbers():
    cases = [
        (jkr.jkr_contact_root_of_s, (-0.7 / 6 ** (1 / 3),)), (jkr.jkr_contact_root_of_s, (3e-9 / 1.4e-10,)),
        (jkr.jkr_normal_force_of_root, (0.95, F_C)), (jkr.jkr_energy_of_root, (1.05, F_C, 1.4e-10)),
        (jkr.jkr_in_contact, (-1e-10, 1.4e-10, 1.0)), (jkr.jkr_in_contact, (-1e-10, 1.4e-10, 0.0)),
        (jkr.jkr_in_contact, (-1e-10, 1.4e-10, True)), (jkr.jkr_in_contact, (-2e-10, 1.4e-10, True)),
        (jkr.jkr_damping_force, (A0, 0.1, MODULUS, 1e-9)),
        (wada.yield_spring, (1e-10, 2e-10, 0.0, 5e-10, 0.0, 1e-10, K_S, XI_S)),
        (wada.yield_spring, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, K_S, XI_S)),
        (wada.yield_twist, (0.01, 0.02, 1e-20, wada.CRITICAL_TWIST_ANGLE)),
        (wada.rolling_torque, (0.0, 0.6, 0.8, 1e-9, 2e-9, -1e-9, R_RED)),
        (wada.to_tangent_plane, (1e-10, 2e-10, 3e-10, 0.0, 0.6, 0.8)),
        (wada.turn_about_normal, (1e-10, 2e-10, 3e-10, 0.0, 0.6, 0.8, 0.1)),
        (jkr.jkr_contact_root_of_s, (-1.0,)), (jkr.jkr_contact_root_of_s, (2.0 / 3.0,)),
        (jkr.jkr_contact_root_of_s, (1e12,)), (jkr.jkr_size_ratios, (R_RED, 0.3 * R_RED)),
    ]
    kernels = law.compiled(jkr_wada)  # the law's functions as the kernels compile them (calls between them too)
    for func, args in cases:
        assert kernels[func.__name__](*args) == pytest.approx(func(*args), rel=1e-14, abs=1e-300), func.__name__


def test_silica_is_unchanged_and_the_presets_carry_their_published_numbers():
    from adem.model.material import Material, WadaParameters
    assert Material.silica().to_dict() == dict(
        radius=0.76e-6, density=2000.0, youngs_modulus=54e9, poisson_ratio=0.17, surface_energy=0.025,
        damping_time=0.5e-9, rolling_length=3.2e-9, sliding_damping=None, rolling_damping=None,
        twisting_damping=None, damping_time_step=50e-12)
    sil = Material.silicate_seizinger()
    assert (sil.radius, sil.density, sil.youngs_modulus, sil.poisson_ratio, sil.surface_energy,
            sil.rolling_length) == (0.6e-6, 2650.0, 54e9, 0.17, 0.020, 2e-9)
    ice = Material.ice_wada(radius=0.2e-6)
    assert (ice.radius, ice.density, ice.youngs_modulus, ice.poisson_ratio, ice.surface_energy,
            ice.rolling_length) == (0.2e-6, 1000.0, 7e9, 0.25, 0.100, 0.8e-9)
    law = WadaParameters.seizinger2012()
    assert (law.rolling_stiffness_scale, law.sliding_stiffness_scale, law.twisting_stiffness_scale,
            law.sliding_yield_scale, law.viscoelastic_time) == (8.0, 2.5, 1.0, 1.0, 0.0)
    assert WadaParameters.wada2007() == WadaParameters()
    c = law.constants(sil)
    assert c["a0"] == A0 and c["f_c"] == F_C and c["xi_s"] == XI_S and c["xi_r"] == XI_CRIT
    assert c["k_s"] == pytest.approx(2.5 * K_S, rel=1e-15)
    assert c["k_r"] == pytest.approx(8 * 4 * F_C / R_RED, rel=1e-15)
    assert c["e_roll"] == pytest.approx(8 * 6 * math.pi**2 * GAMMA * R_RED * XI_CRIT, rel=1e-14)
    assert c["damping"] == 0.0
    # the JKR numbers of the material: the two-grain threshold and oscillation period
    mu = 0.5 * sil.mass
    assert sil.jkr_sticking_velocity == pytest.approx(
        math.sqrt(2 * jkr.jkr_separation_work(F_C, c["delta_c"]) / mu), rel=1e-14)
    assert sil.jkr_oscillation_period == pytest.approx(2 * math.pi * math.sqrt(mu / (1.2 * MODULUS * A0)), rel=1e-14)


@pytest.mark.parametrize("key", ["rolling_stiffness_scale", "sliding_stiffness_scale", "twisting_stiffness_scale",
                                 "sliding_yield_scale", "viscoelastic_time"])
def test_wada_parameters_reject_bad_values_naming_the_key(key):
    from adem.model.material import WadaParameters
    with pytest.raises(ValueError, match=f"WadaParameters.{key}"):
        WadaParameters(**{key: -1.0})
    with pytest.raises(TypeError, match=f"WadaParameters.{key}"):
        WadaParameters(**{key: "big"})


def test_turn_about_normal_is_the_exact_rotation_to_rounding_for_any_resolved_spin():
    n = np.array([0.0, 0.6, 0.8])
    zeta = np.array([1.0, 0.3, -0.225]) * 1e-10  # ⟂ n
    for angle in (0.0, 1e-7, -3e-4, 0.02, 0.3, -0.45):
        got = np.array(wada.turn_about_normal(*zeta, *n, angle))
        want = math.cos(angle) * zeta + math.sin(angle) * np.cross(n, zeta)
        assert np.max(np.abs(got - want)) < 3e-16 * np.linalg.norm(zeta), angle
