"""The JKR normal contact (Johnson, Kendall & Roberts 1971) in the form of Wada et al. (2007).

Plain functions on floats, SI units, one return statement each and no loops, so that the
CPU SIMD kernels and the CUDA device functions can compile them unchanged (the rules of
:mod:`adem.model.contact`).  docs/model.md, section "The JKR + Wada law", has the
equations with their sources.

Conventions as in :mod:`adem.model.contact`: δ = R_i + R_j − |x_j − x_i| is the overlap
(positive in compression), the normal force F is repulsive-positive, and
v_n = dδ/dt.  Symbols:

    R*  reduced radius R_i R_j / (R_i + R_j)                       [m]
    E*  reduced modulus, 1/E* = (1−ν_i²)/Y_i + (1−ν_j²)/Y_j        [Pa]
        (= Y / (2(1−ν²)) for equal materials: contact.py's M)
    γ   surface energy of ONE surface (work of adhesion w = 2γ)   [J/m²]
    a0  = (9π γ R*² / E*)^(1/3)   contact radius at zero force     [m]
    F_c = 3π γ R*                 pull-off force (maximal tension) [N]
    δ_c = a0² / (2·6^(1/3) R*)    overlap at which a contact breaks is −δ_c [m]

The contact radius a follows from δ through δ/δ_c = 6^(1/3) [2 x² − (4/3) x^(1/2)],
x = a/a0, and F = 4 F_c (x³ − x^(3/2)) (Wada et al. 2007).
"""
from __future__ import annotations

import math

_CBRT6 = 6.0 ** (1.0 / 3.0)
_S_BREAK = -(6.0 ** (-1.0 / 3.0))  # 2 R* δ / a0² at δ = −δ_c
_SEPARATION_WORK = 4.0 / 45.0 * (1.0 + 3.0 * 2.0 ** (5.0 / 3.0))  # W / (F_c δ_c)


def jkr_equilibrium_radius(surface_energy, r_red, modulus):
    """a0 = (9π γ R*² / E*)^(1/3) [m]: the contact radius at zero force."""
    return (9.0 * math.pi * surface_energy * r_red * r_red / modulus) ** (1.0 / 3.0)


def jkr_critical_force(surface_energy, r_red):
    """F_c = 3π γ R* [N]: the JKR pull-off force (the maximal tension)."""
    return 3.0 * math.pi * surface_energy * r_red


def jkr_critical_overlap(a0, r_red):
    """δ_c = a0² / (2·6^(1/3) R*) [m]: a contact breaks at δ < −δ_c."""
    return a0 * a0 / (2.0 * _CBRT6 * r_red)


def jkr_equilibrium_stiffness(modulus, a0):
    """dF/dδ = (6/5) E* a0 [N/m] at the zero-force contact (a = a0, δ = a0²/(3R*)).

    The stiffness of small normal oscillations about equilibrium: their period is
    2π sqrt(μ / ((6/5) E* a0)) for a pair of reduced mass μ (Dominik & Tielens 2004
    write it with 5/6 m/(E* a0)).
    """
    return 1.2 * modulus * a0


def jkr_overlap(a, a0, r_red):
    """δ(a) = a²/R* − (2/3) sqrt(a0³ a)/R* [m]: the overlap of a JKR contact of radius a.

    The same as δ_c 6^(1/3) [2 (a/a0)² − (4/3) (a/a0)^(1/2)] (Wada et al. 2007).
    """
    return (a * a - 2.0 / 3.0 * math.sqrt(a0 * a0 * a0 * a)) / r_red


def cube_root(z):
    """z^(1/3) for z > 0 without ``pow`` (which a SIMD loop runs lane by lane): the guess
    z^(5/16) = z^(1/4) z^(1/16) from four square roots, then three Halley steps
    y ← y (y³ + 2z)/(2y³ + z), each cubing the relative error.  Correct to 1e-15 relative
    (rounding) for 1e-7 ≤ z ≤ 1e7 (tested); the error grows outside that range.
    """
    g = math.sqrt(math.sqrt(z))
    y0 = g * math.sqrt(math.sqrt(g))
    c0 = y0 * y0 * y0
    y1 = y0 * (c0 + 2.0 * z) / (2.0 * c0 + z)
    c1 = y1 * y1 * y1
    y2 = y1 * (c1 + 2.0 * z) / (2.0 * c1 + z)
    c2 = y2 * y2 * y2
    return y2 * (c2 + 2.0 * z) / (2.0 * c2 + z)


def jkr_size_ratio(r_red_ref, r_red):
    """c = (R*/R*_ref)^(1/3) of a pair of reduced radius R* [m] against one of R*_ref [m],
    with :func:`cube_root` (no ``pow``; to rounding for 1e-7 ≤ R*/R*_ref ≤ 1e7): the pair's
    a0 = a0_ref c² (a0 ∝ R*^(2/3), :func:`jkr_equilibrium_radius`) and δ_c = δ_c,ref c
    (δ_c ∝ a0²/R* ∝ R*^(1/3), :func:`jkr_critical_overlap`).  The law's Params carry a0 of
    the largest grains' pair; a monodisperse body gives c = 1 exactly.
    """
    return cube_root(r_red / r_red_ref)


def jkr_contact_root(delta, delta_c):
    """y = sqrt(a/a0) of the contact radius a(δ) of the stable JKR branch, for δ ≥ −δ_c,
    in closed form: a function of δ/δ_c alone (the law's force and energy are polynomials
    in y: :func:`jkr_normal_force_of_root`, :func:`jkr_energy_of_root`).

    With y = sqrt(a/a0) and s = 2 R* δ / a0² = δ / (6^(1/3) δ_c), δ(a) (:func:`jkr_overlap`)
    reads y⁴ − (2/3) y − s/2 = 0, a quartic without y² and y³ terms.  Ferrari's method: with
    m the real root of the resolvent cubic m³ + (s/2) m − 1/18 = 0 and w = sqrt(2m), the
    largest root is y = (w + sqrt(4/(3w) − w²)) / 2.  The cubic's discriminant
    1/1296 + s³/216 is ≥ 0 on the whole range (0 at δ = −δ_c), so Cardano's formula
    needs no complex arithmetic: u = cbrt(1/36 + sqrt(D)), v = −s/(6u), and
    m = u + v = (1/18) / (u² − uv + v²) = 2u² / (36u⁴ + 6su² + s²), the last forms free of
    cancellation at large δ.  δ < −δ_c (no JKR contact) is clamped to −δ_c.  The cube root
    is :func:`cube_root` (exact to rounding up to δ ≈ 10⁵ δ_c).  Three square roots, a
    cube root and three divisions.
    """
    s = max(delta / (_CBRT6 * delta_c), _S_BREAK)
    u = cube_root(1.0 / 36.0 + math.sqrt(max(1.0 / 1296.0 + s * s * s * (1.0 / 216.0), 0.0)))
    u2 = u * u
    m = 2.0 * u2 / ((36.0 * u2 + 6.0 * s) * u2 + s * s)
    w = math.sqrt(2.0 * m)
    return 0.5 * (w + math.sqrt(max(4.0 / (3.0 * w) - w * w, 0.0)))


def jkr_contact_radius(delta, a0, r_red):
    """Contact radius a(δ) = a0 y² [m] of the stable JKR branch, for δ ≥ −δ_c
    (y: :func:`jkr_contact_root`)."""
    y = jkr_contact_root(delta, jkr_critical_overlap(a0, r_red))
    return a0 * y * y


def jkr_normal_force_of_root(y, f_c):
    """F = 4 F_c [(a/a0)³ − (a/a0)^(3/2)] [N], repulsive-positive (Wada et al. 2007), from
    y = sqrt(a/a0) (:func:`jkr_contact_root`: no division, no square root).

    That is 4E*a³/(3R*) − sqrt(8π w E* a³), w = 2γ: Hertz minus the adhesion of JKR (1971).
    """
    x = y * y
    return 4.0 * f_c * x * (x * x - y)


def jkr_normal_force(a, a0, f_c):
    """:func:`jkr_normal_force_of_root` at the contact radius a [m]."""
    return jkr_normal_force_of_root(math.sqrt(a / a0), f_c)


def jkr_energy_of_root(y, f_c, delta_c):
    """U = 4·6^(1/3) F_c δ_c [(4/5) x⁵ − (4/3) x^(7/2) + (1/3) x²] [J], x = a/a0 = y²
    (y from :func:`jkr_contact_root`).

    Elastic plus surface energy of a JKR contact of radius a, zero for separated grains
    (a → 0); F = +dU/dδ along the JKR curve (δ the overlap, so the repulsive force is the
    derivative with respect to the compression).  U(δ = 0) = −(4·2^(5/3)/15) F_c δ_c on
    the loading branch, U(−δ_c) = +(4/45) F_c δ_c just before the break.
    """
    x = y * y
    x2 = x * x
    return 4.0 * _CBRT6 * f_c * delta_c * x2 * (0.8 * x2 * x - 4.0 / 3.0 * x * y + 1.0 / 3.0)


def jkr_energy(a, a0, f_c, delta_c):
    """:func:`jkr_energy_of_root` at the contact radius a [m]."""
    return jkr_energy_of_root(math.sqrt(a / a0), f_c, delta_c)


def jkr_separation_work(f_c, delta_c):
    """W = U(−δ_c) − U(0) = (4/45)(1 + 3·2^(5/3)) F_c δ_c ≈ 0.9356 F_c δ_c [J].

    The work needed to pull a contact formed at δ = 0 apart to its break at δ = −δ_c,
    the energy a head-on collision without damping loses: two grains of reduced mass μ
    stick below v_c = sqrt(2W/μ) and leave with sqrt(v² − v_c²) above it.
    """
    return _SEPARATION_WORK * f_c * delta_c


def jkr_in_contact(delta, delta_c, was_in_contact):
    """Whether a pair is in JKR contact, given its state at the last evaluation.

    The JKR hysteresis: a contact forms when the grains touch (δ ≥ 0) and breaks only
    when it is pulled beyond δ < −δ_c; between the two it stays as it was.
    ``was_in_contact`` is a bool or 0./1.; returns a bool (written without branches).
    """
    return (delta >= 0.0) | ((was_in_contact != 0.0) & (delta >= -delta_c))


def viscoelastic_coefficient(viscoelastic_time, poisson_ratio):
    """c = 2 T_vis / ν² [s]: the coefficient of :func:`jkr_damping_force`.

    The form of the dustsimulation code of Seizinger (``viscoelastic_damping_constant
    = 2 T_vis E*/ν²``, attributed there to Krijt et al. 2013); T_vis = 0 means none.
    """
    return 2.0 * viscoelastic_time / (poisson_ratio * poisson_ratio)


def jkr_damping_force(a, v_n, modulus, coefficient):
    """Viscoelastic normal damping F_d = c E* a v_n [N], repulsive-positive.

    v_n = dδ/dt (positive while compressing), so F_d opposes the normal motion and
    dissipates power F_d v_n ≥ 0; c from :func:`viscoelastic_coefficient` (0: none).
    """
    return coefficient * modulus * a * v_n
