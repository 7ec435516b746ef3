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
# jkr_contact_root_of_s: the largest s it solves for (larger s is clamped to it; grains of 1 m
# fully overlapping have s ~ 10⁸, 10¹¹ with a surface energy of 10⁻⁶ J/m²), and the power
# of two its first Halley steps start from as the denominator (an exact scaling: it keeps the
# numerator, which grows as q²⁵, finite for s ≤ _S_TOP and normal for s ≥ _S_BREAK)
_S_TOP = 1e16
_HALLEY_SCALE = 2.0 ** -20
# the rational first guess of jkr_size_ratios: the (a, b) of (a + b z)/(1 + (a + b − 1) z) with
# the least largest relative error from z^(1/3) over 10⁻³ ≤ z ≤ 1 (a search on a grid)
_SIZE_GUESS = (0.11, 7.658227848101266)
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


def _halley_cube_root(p, q, z):
    """One Halley step t ← t (z t³ + 2)/(2 z t³ + 1) towards z^(−1/3) on t = p/q kept as
    the pair (p, q): (p (z p³ + 2q³), q (2 z p³ + q³)), no division.  It cubes the relative
    error of p/q; the map is homogeneous in (p, q), so rounding in p and q only moves p/q,
    which the next steps correct."""
    c = p * p * p * z
    d = q * q * q
    return p * (c + 2.0 * d), q * (2.0 * c + d)


def jkr_size_ratios(r_red_ref, r_red):
    """(c, 1/c), c = (R*/R*_ref)^(1/3), of a pair of reduced radius R* ≤ R*_ref [m] against
    one of R*_ref [m]: the pair's a0 = a0_ref c² (a0 ∝ R*^(2/3), :func:`jkr_equilibrium_radius`)
    and δ_c = δ_c,ref c (δ_c ∝ a0²/R* ∝ R*^(1/3), :func:`jkr_critical_overlap`).  The law's
    Params carry a0 of the largest grains' pair.
    Without ``pow`` (which a SIMD loop runs lane by lane) and without square roots: 1/c =
    z^(−1/3), z = R*/R*_ref, from the rational guess (1 + (a + b − 1) z)/(a + b z)
    (_SIZE_GUESS; within 19 % for 10⁻³ ≤ z ≤ 1 and exactly 1 at z = 1), then three Halley
    steps on its numerator and denominator (_halley_cube_root), each cubing the relative
    error, and one division at the end; c = z (1/c)².  z and 1 − z are products (R*_ref is
    the same for every pair, so 1/R*_ref is taken once), z set to 1 where R* = R*_ref, where
    then c = 1/c = 1 exactly.  To rounding (a few units of the last place)
    for 10⁻³ ≤ z ≤ 1, radii that differ up to a thousandfold (tested; Simulation refuses
    more); 3·10⁻⁶ at z = 10⁻⁴.  The numerator and denominator stay within 10^±70 there.
    One division.
    """
    a, b = _SIZE_GUESS
    inv_ref = 1.0 / r_red_ref
    e = (r_red_ref - r_red) * inv_ref
    z = r_red * inv_ref if e != 0.0 else 1.0
    q = a + b * z  # 1 + (a + b − 1) z = (a + b z) + (1 − a)(1 − z): 1/c0 = 1 at z = 1
    p, q = _halley_cube_root(q + (1.0 - a) * e, q, z)
    p, q = _halley_cube_root(p, q, z)
    p, q = _halley_cube_root(p, q, z)
    t = p / q
    return t * t * z, t


def _halley_resolvent(n, d, s):
    """One Halley step q ← q − 2 h h'/(2 h'² − h h'') on h(q) = q³ − 9 s q² − 18, the
    resolvent cubic of :func:`jkr_contact_root_of_s` for q = 1/m, on q = n/d kept as the
    pair (n, d), without a division: with H = d³ h, S = d² h', C = d h'' and E = 2S² − HC,
    (n, d) ← (n E − 2 H S, d E).  Homogeneous in (n, d) as :func:`_halley_cube_root`."""
    h = (n - 9.0 * s * d) * n * n - 18.0 * d * d * d
    slope = (3.0 * n - 18.0 * s * d) * n
    e = 2.0 * slope * slope - h * (6.0 * n - 18.0 * s * d)
    return n * e - 2.0 * h * slope, d * e


def jkr_contact_root_of_s(s):
    """y = sqrt(a/a0) of the contact radius a of the stable JKR branch at s = 2 R* δ / a0²
    = δ / (6^(1/3) δ_c) ≥ −6^(−1/3) (the break, δ = −δ_c; s below it is clamped to it).
    δ(a) (:func:`jkr_overlap`) reads y⁴ − (2/3) y − s/2 = 0, a quartic without y² and y³
    terms.  Ferrari's method: with m the positive root of the resolvent cubic
    m³ + (s/2) m − 1/18 = 0 and w = sqrt(2m), the largest root is
    y = (w + sqrt(4/(3w) − w²)) / 2.  Here q = 1/m, the root of q³ − 9 s q² − 18 = 0
    (simple on the whole range, also at the break, where the quartic's two largest roots
    meet), by three Halley steps (_halley_resolvent) from q0 = (9s + sqrt(81s² − 26s + 28))/2
    (within 2.5 % of q for every s, and q0 → 9s as q does at large s): two on (q0 σ, σ)
    (σ = 2⁻²⁰, which changes no bit: the two steps' numerator grows as (q σ)²⁵), a division,
    one on (q2, 1) giving (n, d), and u = 1/(n d), so that 1/q = d² u and q = n² u; then
    w = sqrt(2/q) and 4/(3w) = (2/3) q w.  s above 10¹⁶, beyond any grains' full overlap,
    is clamped to it.  Exact to rounding (tested up to δ = 10¹⁶ δ_c), but for the
    conditioning at the break: there y − y_break ∝ sqrt(s − s_break), and y is as exact as
    s allows (10⁻¹³ at s − s_break = 10⁻⁶).  Three square roots and two divisions, no
    ``pow`` and no branch.
    """
    s = min(max(s, _S_BREAK), _S_TOP)
    n, d = _halley_resolvent(_HALLEY_SCALE * 0.5 * (9.0 * s + math.sqrt((81.0 * s - 26.0) * s + 28.0)),
                             _HALLEY_SCALE, s)
    n, d = _halley_resolvent(n, d, s)
    n, d = _halley_resolvent(n / d, 1.0, s)
    u = 1.0 / (n * d)
    w = math.sqrt(2.0 * d * d * u)
    return 0.5 * (w + math.sqrt(max((2.0 / 3.0) * n * n * u * w - w * w, 0.0)))


def jkr_contact_root(delta, delta_c):
    """y = sqrt(a/a0) of the contact radius a(δ) of the stable JKR branch, for δ ≥ −δ_c
    (clamped to −δ_c below), a function of δ/δ_c alone: :func:`jkr_contact_root_of_s` at
    s = δ / (6^(1/3) δ_c).  The law's force and energy are polynomials in y
    (:func:`jkr_normal_force_of_root`, :func:`jkr_energy_of_root`)."""
    return jkr_contact_root_of_s(delta / (_CBRT6 * delta_c))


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
