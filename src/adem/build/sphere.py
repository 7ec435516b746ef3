"""A porous sphere grown by least-filled attachment (docs/model.md, "Porous sphere"), SI units.

The growth rule is that of :mod:`adem.build.aggregate` with a ball as the volume: a grain is
inside when it lies wholly inside the sphere (centre within R_s − R of the sphere's centre).
There is no periodicity; the sphere sits at the centre of a cubic box whose edge exceeds its
diameter by the gap 10R, so that its periodic images never touch (an open body, like
:func:`adem.build.fractal_aggregate`).

Random stream (``numpy.random.Generator`` seeded with ``seed``): the first grain takes three
uniforms, its distance from the centre (R_s − R) u₁^(1/3), cos θ = 2u₂ − 1 and φ = 2π u₃
(uniform in the ball); the growth then draws as documented in :mod:`adem.build.aggregate`.
"""
from __future__ import annotations

import math

import numpy as np

from ..model.material import Material
from ..state import Box, State
from .aggregate import (_FRACTAL_GAP, Body, _check_count, _check_filling, _check_positive, _check_reached,
                        _check_seed, _contact_dict, _grain_geometry, _grain_volume, _run_growth)

__all__ = ["porous_sphere"]


def porous_sphere(sphere_radius, filling, seed, *, material: Material = Material.silica(), radius=None,
                  contact=None, units: str = "radii", max_failed_directions: int = 50) -> Body:
    """A porous sphere of prescribed global filling factor.

    sphere_radius : R_s, in grain radii (``units="radii"``, default) or metres (``units="m"``)
    filling       : target ⟨φ⟩ = N V_grain / V_sphere, in (0, 0.74); N = round(φ (R_s/R)³)
    seed          : non-negative int seeding the random stream (same seed → same body)
    material, radius : grain material; radius [m] overrides ``material.radius``
    contact : the adem.Contact the body is for (default the seed's law): bonds sit at its
             rest overlap (δ_eq; JKR: δ_0 = a0²/(3R*)), where they carry no force
    max_failed_directions : failed directions after which a grain is retired

    Returns a :class:`Body` of N mobile grains at rest in growth order, each wholly inside the
    sphere, whose centre is the centre of the cubic box (edge 2R_s + 10R) and is recorded in
    ``parameters["centre"]`` [m]; ``body.filling`` is N V_grain / V_sphere.  Raises
    :class:`BuildError` when every grain is retired before N grains are placed.
    """
    r, bond = _grain_geometry(material, radius, contact)
    if units not in ("radii", "m"):
        raise ValueError(f"units must be 'radii' or 'm', got {units!r}")
    rs = _check_positive("sphere_radius", sphere_radius) * (r if units == "radii" else 1.0)
    if rs < r:
        raise ValueError(f"sphere_radius must be at least one grain radius (R = {r:.4g} m), got {rs:.4g} m")
    filling = _check_filling(filling)
    seed = _check_seed(seed)
    max_failed = _check_count("max_failed_directions", max_failed_directions)
    volume = _grain_volume(rs)
    n_target = round(filling * volume / _grain_volume(r))
    if n_target < 1:
        raise ValueError(f"filling {filling} of a sphere of radius {rs:.4g} m is less than one grain")

    gap = _FRACTAL_GAP * r
    edge = 2.0 * rs + gap
    centre = np.full(3, 0.5 * edge)
    rng = np.random.default_rng(seed)
    u = rng.random(3)
    cos_t, phi = 2.0 * u[1] - 1.0, 2.0 * math.pi * u[2]
    sin_t = math.sqrt(1.0 - cos_t * cos_t)
    positions = np.empty((n_target, 3))
    positions[0] = centre + (rs - r) * u[0] ** (1.0 / 3.0) * np.array([sin_t * math.cos(phi),
                                                                       sin_t * math.sin(phi), cos_t])
    ncell = max(1, int(edge // (2.0 * r)))
    grid = ([edge / ncell] * 3, [ncell] * 3, [False] * 3, [0.0] * 3)
    n = _run_growth(positions, r, bond, max_failed, rng, grid, ball=(centre, rs - r))
    _check_reached("porous_sphere", n, n_target, filling, max_failed, volume, r)
    parameters = dict(builder="porous_sphere", sphere_radius=rs, centre=centre.tolist(), radius=r,
                      bond_length=bond, gap=gap, n_target=n_target, max_failed_directions=max_failed,
                      material=material.to_dict(), contact=_contact_dict(contact))
    state = State(positions, r, Box(edge, edge, edge), densities=material.density)
    return Body(state=state, seed=seed, parameters=parameters, filling_target=filling)
