"""The collision of two bodies (``[scenario] kind = "collision"``; issue 19), SI units.

Set-up.  The target ([target]) and the projectile ([projectile]) are each a porous sphere
(``shape = "sphere"``: adem.build.porous_sphere, ``radius`` in grain radii, ``filling``), a
BPCA or BCCA aggregate (``"bpca"``, ``"bcca"``: ``grains``) or the mobile grains of a body
file (``"file"``), built with ``seed`` (default: ``collision.seed`` for the target,
``collision.seed + 1`` for the projectile).  Each is centred on its centre of mass and
turned (``collision.orientation``): ``"random"`` (default) by a uniform random rotation
(scipy's Rotation.random, the target's drawn first, from a generator seeded with
``collision.seed``), ``"mirror"`` the target by a random rotation and the projectile as its
mirror image through the plane z = const (the symmetric head-on collision of identical
bodies; [projectile] must be the same body), ``"fixed"`` as built.

The body radius r of each body: the sphere's radius R_s for a sphere, the grain radius R
for a single grain, and otherwise the characteristic radius r = sqrt(5/3) R_g (R_g the
radius of gyration of the grain centres, grain-volume weights; adem.analysis.
filling_factor_gyration, whose φ = Σ R_i³ / r³).  The target's centre of mass is at rest
at the origin; the projectile's is offset by the impact parameter
b = B (r_t + r_p) along +x (B = ``collision.impact_parameter`` in [0, 1)) and placed above
it on +z, moving at −v ẑ (v = ``collision.velocity``, the relative speed; lab frame: the
target at rest, so the centre of mass of the whole moves at M_p v / (M_t + M_p)).  The
distance along z is the one at which the closest grains along the straight paths are
``collision.gap`` R apart (default 0.5 R: contact after 0.5 R / v), or
``collision.distance`` R between the centres of mass where that is given (a distance at
which the bodies overlap is a ConfigError naming the key).  When no pair of grains can
meet along the paths (a miss), the gap is the vertical one between the bodies.

Box: open along every axis (``Box(None, None, None, periodic=(False, False, False))``: the
cell grid follows the grains, fragments that fly off cost nothing but their own grains);
the target's centre of mass starts at the origin.

Stop (``run.stop_when_settled``, default true): the fragments (connected components of
the contact network δ > 0, adem.analysis.collision_fragments) are final — their number
and membership (``fragment_signature``: a 48-bit hash of the partition of the grains) have
not changed over ``collision.stop_window`` crossing times (r_t + r_p) / v (default 1) of
recorded rows, and either there is one fragment (merged) or the two heaviest move apart
(``separation_speed`` > 0) — or ``run.max_time``.

Time series (timeseries.csv, every ``run.observe_every`` steps): the energies by channel of
adem.Simulation.observables [J] (lab frame), contacts, max_overlap [m], n_fragments,
largest_mass [kg], fragment_signature, separation_speed [m/s] of the two heaviest
fragments ((V₂ − V₁)·(r₂ − r₁)/|r₂ − r₁|, NaN for one fragment), com_x, com_y, com_z [m]
(the centre of mass of all grains).

Results (results.json; adem.analysis.collision on the unwrapped states at t = 0 and at the
end, ``origin``: the projectile's grains are those moving at −v ẑ in the first frame):

    outcome             classify_collision's label with OutcomeThresholds(intact =
                        collision.intact_fraction, growth = collision.growth_threshold):
                        "sticking", "bouncing", "fragmentation", "mass_transfer",
                        "undetermined" (two intact bodies not separating: run longer), or
                        "missed" when no grain of one body lies on a straight path that
                        meets a grain of the other (the bodies never touch)
    fragment_masses     [kg] every fragment at the end, heaviest first (the mass
                        distribution); fragment_sizes: their grains
    n_fragments, largest_mass, second_mass [kg], largest_fraction, second_fraction
                        (of the total mass)
    growth_efficiency   f_gro = (M_largest − M_target) / M_projectile (Wada et al. 2009)
    target_retained, projectile_retained   fraction of each body's mass in the fragment
                        holding most of it;  separation_speed [m/s] of those two
                        fragments (null when they are one)
    filling_largest     filling factor of the largest fragment from its radius of gyration,
                        Σ R_i³ / (sqrt(5/3) R_g)³;  filling_largest_hull: from the volume of
                        the convex hull of its centres grown by R (null below 4 grains);
                        filling_target, filling_projectile: the gyration one at t = 0
    coordination_initial, coordination_final   mean contacts (δ > 0) per grain, all
                        grains, at t = 0 and at the end;  coordination_largest: of the
                        largest fragment's grains at the end
    restitution         |V_b − V_a| / |V_p − V_t| of the centres of mass of the two bodies'
                        fragments after and of the bodies before (null unless "bouncing")
    energy              initial_kinetic E_k(0) [J] (lab frame, ½ M_p v²); collision_energy
                        ½ μ v² [J] (μ = M_t M_p / (M_t + M_p): what can be dissipated);
                        budget_error max_t |E_total(t) − E_total(0)| / E_k(0) over the time
                        series; dissipated [J] by channel (normal, sliding, rolling,
                        twisting) and total at the end; dissipated_fraction total /
                        collision_energy; final_kinetic_internal [J] the kinetic energy
                        in the centre-of-mass frame at the end
    momentum_error      |P_end − P_0| / |P_0| of the total linear momentum
    target_grains, projectile_grains, target_mass, projectile_mass [kg],
    target_radius, projectile_radius [m] (r above), velocity v [m/s], impact_parameter B,
    impact_offset b [m], n_grains

and, from the run folder: ``outcome_final`` (the stop condition held at the end),
``simulated_time`` [s], ``steps``, ``grain_steps_per_second``.
"""
from __future__ import annotations

import hashlib
import math
import os

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from ..analysis.collision import (OutcomeThresholds, body_motion, classify_collision, collision_fragments,
                                  coordination_number, filling_factor_gyration, filling_factor_hull)
from ..build import bcca_aggregate, bpca_aggregate, load_body, porous_sphere
from ..io.schema import (ConfigError, Key, ScenarioConfig, contact_from_config, fraction, material_from_config,
                         non_negative, one_of, positive)
from ..simulation import Simulation
from ..state import Box, State
from . import rundir
from .base import ENERGY_COLUMNS, StudyHooks, simulation_from_config
from .formatting import number, quantity, yes
from .study_rows import line_fit_columns

__all__ = ["build_simulation", "observe", "Stopper", "measure", "plot", "body_radius", "origin_of", "signature"]

KIND = "collision"
BUILDS = "target and the projectile"
DONE_KEY = "outcome_final"
COLUMNS = ["step", "time", *ENERGY_COLUMNS, "contacts", "max_overlap", "n_fragments", "largest_mass",
           "fragment_signature", "separation_speed", "com_x", "com_y", "com_z"]
OPEN = Box(None, None, None, periodic=(False, False, False))
"""The box of a collision: open along every axis (the cell grid follows the grains)."""


# ----------------------------------------------------------------------------- configuration
SHAPES = ("sphere", "bpca", "bcca", "file")
"""The body shapes of a collision's [target] and [projectile]."""
SHAPE_KEYS = {"sphere": ("radius", "filling"), "bpca": ("grains",), "bcca": ("grains",), "file": ("file",)}
"""The keys each shape needs (and the only size keys it takes)."""


def _impact_parameter(v):
    return None if 0 <= v < 1 and math.isfinite(v) else "B = b / (r_t + r_p) in [0, 1)"


def _intact(v):
    return None if 0.5 < v <= 1 else "a mass fraction in (0.5, 1]"


def _growth(v):
    return None if -1 <= v < 1 else "a growth efficiency in [-1, 1)"


def _body_keys(which: str) -> dict:
    """The keys of a collision body, [target] or [projectile]."""
    seed = ("collision.seed" if which == "target" else "collision.seed + 1")
    return {
        "shape": Key(str, None, required=True, check=one_of(*SHAPES),
                     doc="'sphere' (porous, docs/model.md), 'bpca' or 'bcca' (ballistic aggregates) or 'file'"),
        "radius": Key((int, float), None, check=positive, doc="sphere: its radius, in grain radii"),
        "filling": Key((int, float), None, check=fraction, doc="sphere: target global filling factor"),
        "grains": Key(int, None, check=positive, doc="bpca, bcca: number of grains (bcca: a power of two)"),
        "seed": Key(int, None, check=non_negative, doc=f"builder seed (default {seed})"),
        "file": Key(str, None, doc="file: a body saved by adem build (its mobile grains)", path=True),
        "max_failed_directions": Key(int, 50, check=positive, doc="sphere: builder retry limit"),
    }


SECTIONS = {
    "target": _body_keys("target"),
    "projectile": _body_keys("projectile"),
    "collision": {
        "velocity": Key((int, float), None, required=True, check=positive,
                        doc="m/s, the projectile's speed towards the target at rest (the relative speed)"),
        "impact_parameter": Key((int, float), 0.0, check=_impact_parameter,
                                doc="B = b / (r_t + r_p), b the offset of the paths [m], r the body radii"),
        "gap": Key((int, float), 0.5, check=non_negative,
                   doc="start: gap between the closest grains along the path, in grain radii"),
        "distance": Key((int, float), None, check=positive,
                        doc="start: distance of the centres of mass along the path, in grain radii (instead of gap)"),
        "orientation": Key(str, "random", check=one_of("random", "mirror", "fixed"),
                           doc="'random': uniform random rotations; 'mirror': the projectile is the target's mirror "
                               "image (same body); 'fixed': as built"),
        "seed": Key(int, 1, check=non_negative, doc="seed of the orientations (and of the bodies' default seeds)"),
        "stop_window": Key((int, float), 1.0, check=positive,
                           doc="stop once the fragments are unchanged for this many crossing times (r_t + r_p) / v"),
        "intact_fraction": Key((int, float), 0.9, check=_intact,
                               doc="outcome: a body is intact in a fragment that holds this fraction of its mass"),
        "growth_threshold": Key((int, float), 0.0, check=_growth,
                                doc="outcome: f_gro above which a break-up counts as mass transfer"),
    },
}


def _check_body(out: dict, which: str, source: str) -> None:
    """A collision body's keys fit its shape: the size keys it needs are given, no others."""
    body = out[which]
    needed = SHAPE_KEYS[body["shape"]]
    for name in needed:
        if body[name] is None:
            raise ConfigError(f"{source}: {which}.{name} is required for {which}.shape = {body['shape']!r} "
                              f"({SECTIONS[which][name].doc})")
    for name in {k for keys in SHAPE_KEYS.values() for k in keys} - set(needed):
        if body[name] is not None:
            raise ConfigError(f"{source}: {which}.{name} does not apply to {which}.shape = {body['shape']!r} (it takes "
                              f"{', '.join(f'{which}.{k}' for k in needed)})")
    if body["shape"] == "bcca" and body["grains"] & (body["grains"] - 1):
        n = body["grains"]
        raise ConfigError(f"{source}: {which}.grains must be a power of two for shape 'bcca', got {n} (the nearest: "
                          f"{1 << (n.bit_length() - 1)} and {1 << n.bit_length()})")
    if body["shape"] == "file" and not os.path.exists(body["file"]):
        raise ConfigError(f"{source}: {which}.file {body['file']!r} does not exist")


def check_config(out: dict, source: str) -> None:
    """Each body's keys fit its shape; a mirror collision's bodies are the same."""
    for which in ("target", "projectile"):
        _check_body(out, which, source)
    if out["collision"]["orientation"] == "mirror":
        same = [k for k in SECTIONS["target"] if k != "seed" and out["target"][k] != out["projectile"][k]]
        if same:
            raise ConfigError(f"{source}: collision.orientation = 'mirror' makes the projectile the target's mirror "
                              f"image: [projectile] must be the same body as [target] (they differ in "
                              f"{', '.join(same)})")


CONFIG = ScenarioConfig(SECTIONS, check=check_config)
"""The sections of a collision: [target], [projectile] and [collision]."""


# ----------------------------------------------------------------------------- set-up
def _body_seed(config: dict, which: str) -> int:
    seed = config[which]["seed"]
    return config["collision"]["seed"] + (which == "projectile") if seed is None else seed


def build_body(config: dict, which: str) -> State:
    """The grains of ``which`` ("target" or "projectile") as built, in an open box."""
    spec, material, law = config[which], material_from_config(config), contact_from_config(config)
    seed = _body_seed(config, which)
    if spec["shape"] == "sphere":  # bonds at the rest overlap of the run's contact law
        body = porous_sphere(spec["radius"], spec["filling"], seed, material=material, contact=law,
                             max_failed_directions=spec["max_failed_directions"])
    elif spec["shape"] in ("bpca", "bcca"):
        body = (bpca_aggregate if spec["shape"] == "bpca" else bcca_aggregate)(spec["grains"], seed, material=material,
                                                                              contact=law)
    else:
        state = load_body(spec["file"]).state
        mobile = ~state.immobile
        if not mobile.any():
            raise ConfigError(f"{which}.file {spec['file']!r} holds no mobile grains")
        return State(state.unwrapped_positions()[mobile], state.radii[mobile], state.box,
                     densities=state.densities[mobile])
    return body.state


def body_radius(positions, radii, spec: dict, grain_radius: float) -> float:
    """The body radius r [m]: R_s of a sphere (``spec["radius"]`` grain radii), R of a
    single grain, else sqrt(5/3) R_g = (Σ R_i³ / φ_gyration)^(1/3)."""
    if spec["shape"] == "sphere":
        return spec["radius"] * grain_radius
    if len(radii) == 1:
        return float(radii[0])
    return float((np.sum(np.asarray(radii) ** 3) / filling_factor_gyration(positions, radii)) ** (1.0 / 3.0))


def _centred(state: State) -> np.ndarray:
    x = state.unwrapped_positions()
    return x - state.masses @ x / np.sum(state.masses)


def _path_pairs(target, projectile, r_t, r_p, reach: float):
    """Grain pairs (i of the target, j of the projectile) whose centres lie within
    R_i + R_j + ``reach`` of each other across the approach axis z: (i, j, squared
    lateral distance)."""
    cut = 2.0 * max(r_t.max(), r_p.max()) + reach
    pairs = cKDTree(target[:, :2]).sparse_distance_matrix(cKDTree(projectile[:, :2]), cut, output_type="ndarray")
    i, j, d = pairs["i"], pairs["j"], pairs["v"]
    near = d < r_t[i] + r_p[j] + reach
    return i[near], j[near], d[near] ** 2


def contact_distance(target, projectile, r_t, r_p, gap: float) -> float:
    """The distance D along z of the projectile's positions above the target's at which
    the closest grains that meet along the approach are ``gap`` [m] apart (positions
    relative to each body's reference point; the lateral offset already applied); for a
    miss, the vertical gap between the bodies is ``gap``."""
    i, j, d2 = _path_pairs(target, projectile, r_t, r_p, gap)
    if i.size == 0:
        return float(np.max(target[:, 2] + r_t) - np.min(projectile[:, 2] - r_p) + gap)
    return float(np.max(target[i, 2] - projectile[j, 2] + np.sqrt((r_t[i] + r_p[j] + gap) ** 2 - d2)))


def _orientations(config: dict, target: np.ndarray, projectile: np.ndarray):
    how = config["collision"]["orientation"]
    if how == "fixed":
        return target, projectile
    rng = np.random.default_rng(config["collision"]["seed"])
    target = target @ Rotation.random(None, rng).as_matrix().T
    if how == "mirror":
        return target, target * np.array([1.0, 1.0, -1.0])
    return target, projectile @ Rotation.random(None, rng).as_matrix().T


def build_simulation(config: dict) -> Simulation:
    """The two bodies placed and launched: the state at t = 0 of the collision."""
    material = material_from_config(config)
    grain = material.radius
    col = config["collision"]
    mirror = col["orientation"] == "mirror"
    bodies = [build_body(config, "target")]
    bodies.append(bodies[0] if mirror else build_body(config, "projectile"))
    target, projectile = _orientations(config, *(_centred(b) for b in bodies))
    r_t, r_p = (b.radii for b in bodies)
    radius_t = body_radius(target, r_t, config["target"], grain)
    radius_p = body_radius(projectile, r_p, config["projectile"], grain)
    projectile = projectile + np.array([col["impact_parameter"] * (radius_t + radius_p), 0.0, 0.0])
    if col["distance"] is None:
        distance = contact_distance(target, projectile, r_t, r_p, col["gap"] * grain)
    else:
        distance = col["distance"] * grain
        touching = contact_distance(target, projectile, r_t, r_p, 0.0)
        if distance < touching and _path_pairs(target, projectile, r_t, r_p, 0.0)[0].size:
            raise ConfigError(f"collision.distance = {col['distance']!r}: the bodies overlap at the start (their "
                              f"grains touch below a distance of {touching / grain:.4g} grain radii)")
    projectile = projectile + np.array([0.0, 0.0, distance])
    positions = np.concatenate([target, projectile])
    radii = np.concatenate([r_t, r_p])
    velocities = np.zeros_like(positions)
    velocities[len(target):, 2] = -col["velocity"]
    state = State(positions, radii, OPEN, velocities=velocities,
                  densities=np.concatenate([b.densities for b in bodies]))
    return simulation_from_config(state, config)


def origin_of(initial: State, config: dict) -> np.ndarray:
    """Per grain, 0 for the target's and 1 for the projectile's (those moving at −v ẑ at t = 0)."""
    return (initial.velocities[:, 2] < -0.5 * config["collision"]["velocity"]).astype(np.int64)


def body_radii(initial: State, config: dict) -> tuple[float, float]:
    """The body radii (r_t, r_p) [m] from the state at t = 0."""
    origin = origin_of(initial, config)
    x = initial.unwrapped_positions()
    return tuple(body_radius(x[origin == k], initial.radii[origin == k], config[which],
                             config["material"]["radius"]) for k, which in enumerate(("target", "projectile")))


# ----------------------------------------------------------------------------- observation
def signature(labels: np.ndarray) -> float:
    """A 48-bit hash of the partition of the grains into fragments (independent of how the
    fragments are numbered), as a float that a CSV cell holds exactly."""
    first = np.full(int(labels.max()) + 1, labels.size)
    np.minimum.at(first, labels, np.arange(labels.size))
    canonical = np.argsort(np.argsort(first))[labels]
    return float(int.from_bytes(hashlib.blake2b(canonical.astype(np.int32).tobytes(), digest_size=6).digest(), "big"))


def separation_speed(positions, velocities, masses, labels, a: int, b: int) -> float:
    """(V_b − V_a)·(r_b − r_a)/|r_b − r_a| of the centres of mass of fragments a and b [m/s]."""
    (r_a, v_a), (r_b, v_b) = (body_motion(positions, velocities, masses, labels == k) for k in (a, b))
    gap = float(np.linalg.norm(r_b - r_a))
    return float((v_b - v_a) @ (r_b - r_a)) / gap if gap > 0 else math.nan


def observe(sim: Simulation, config: dict) -> dict:
    """One time-series row: energies, contacts, the fragments and the centre of mass."""
    obs = sim.observables()
    s = sim.state
    x, masses = s.unwrapped_positions(), s.masses
    frags = collision_fragments(x, s.radii, masses)
    sep = math.nan if frags.n_fragments < 2 else separation_speed(x, s.velocities, masses, frags.labels, 0, 1)
    com = masses @ x / np.sum(masses)
    row = {k: obs[k] for k in ENERGY_COLUMNS}
    row.update(step=sim.step, time=sim.time, contacts=obs["contacts"], max_overlap=obs["max_overlap"],
               n_fragments=frags.n_fragments, largest_mass=frags.largest_mass, fragment_signature=signature(frags.labels),
               separation_speed=sep, com_x=com[0], com_y=com[1], com_z=com[2])
    return row


class Stopper:
    """The fragments are final: unchanged (number and membership) for ``collision.
    stop_window`` crossing times (r_t + r_p) / v of recorded rows, and merged into one or
    the two heaviest moving apart."""

    def __init__(self, initial: State, config: dict, series: dict):
        self.window = config["collision"]["stop_window"] * sum(body_radii(initial, config)) / config["collision"][
            "velocity"]
        self.key, self.since, self.latest = None, 0.0, None
        for k in range(len(series.get("time", ()))):
            self.record({c: series[c][k] for c in ("time", "n_fragments", "fragment_signature", "separation_speed")})

    def record(self, row: dict) -> None:
        key = (int(row["n_fragments"]), float(row["fragment_signature"]))
        if key != self.key:
            self.key, self.since = key, float(row["time"])
        self.latest = row

    def done(self, row: dict) -> bool:
        last = self.latest
        if last is None or not (int(last["n_fragments"]) == 1 or last["separation_speed"] > 0):
            return False
        return float(last["time"]) - self.since >= self.window * (1.0 - 1e-12)


def seed(config: dict) -> int:
    """The orientation seed (provenance)."""
    return config["collision"]["seed"]


def describe(sim: Simulation) -> str:
    moving = int(np.count_nonzero(np.any(sim.state.velocities != 0.0, axis=1)))
    return f"target {len(sim.state) - moving} grains at rest, projectile {moving} grains launched"


# ----------------------------------------------------------------------------- summary and studies
SUMMARY = [
    ("grains", lambda r: f"{r['n_grains']} (target {r['target_grains']}, projectile {r['projectile_grains']})"),
    ("impact", lambda r: f"v = {number(r['velocity'])} m/s, B = {number(r['impact_parameter'])}"),
    ("outcome", lambda r: str(r["outcome"])),
    ("fragments", lambda r: f"{r['n_fragments']} (largest {number(r['largest_fraction'])}, second "
                            f"{number(r['second_fraction'])} of the mass)"),
    ("growth efficiency f_gro", lambda r: number(r["growth_efficiency"])),
    ("restitution", lambda r: number(r["restitution"]) if r["restitution"] is not None else "— (not bouncing)"),
    ("filling of the largest", lambda r: f"{number(r['filling_largest'])} (gyration radius)"),
    ("dissipated", lambda r: f"{number(r['energy']['dissipated_fraction'])} of the collision energy "
                             f"{quantity(r['energy']['collision_energy'], 'J')}"),
    ("energy budget error", lambda r: f"{number(r['energy']['budget_error'])} of the initial kinetic energy"),
    ("outcome final", lambda r: yes(r["outcome_final"])),
]
"""The run summary (adem.experiments.summary): label, value as text from the results."""


def _no_fits(study, rows):
    return [], [f"a {study.kind} study: no velocity laws fitted (the outcomes and f_gro against v are in the "
                f"figures and the table)"]


def _study_figures(study, rows, fits, out_dir):
    from .. import study_plots

    return study_plots.collision_figures(study, rows, os.path.join(out_dir, "plots"))


def _study_report(study, rows, fits) -> list[str]:
    from .. import study_plots

    return (study_plots.outcome_table(study, rows) if rows else []) + study_plots.velocity_table(fits)


def _brief(out: dict) -> str:
    return f"{out['outcome']}, f_gro = {out['growth_efficiency']:.4f}, {out['n_fragments']} fragment(s)"


STUDY = StudyHooks(
    axes={"velocity": "collision.velocity", "impact_parameter": "collision.impact_parameter",
          "surface_energy": "material.surface_energy", "seed": "collision.seed"},
    names={"collision.velocity": "v", "collision.impact_parameter": "B", "material.surface_energy": "gamma",
           "collision.seed": "seed"},
    keys=("outcome", "growth_efficiency", "n_fragments"), brief=_brief, fits=_no_fits, fit_columns=line_fit_columns,
    figures=_study_figures, report=_study_report)
"""A collision study: the seeds are replicas; the outcome map in the (v, B) plane and f_gro
against v (mean ± standard error), no fits."""


def estimated_grains(config: dict) -> float:
    """About how many grains the two bodies have (for packing ensembles)."""
    total = 0.0
    for which in ("target", "projectile"):
        spec = config[which]
        total += (spec["filling"] * spec["radius"] ** 3 if spec["shape"] == "sphere" else
                  spec["grains"] if spec["shape"] in ("bpca", "bcca") else 1.0)
    return total


# ----------------------------------------------------------------------------- analysis
def _finite(value):
    return None if value is None or not math.isfinite(value) else float(value)


def _or_none(function, *args):
    try:
        return function(*args)
    except ValueError:     # too few grains, or all in a plane
        return None


def meet(initial: State, config: dict) -> bool:
    """Whether some grain of the target lies on the straight path of a grain of the
    projectile (lateral centre distance < R_i + R_j across z at t = 0)."""
    origin, x = origin_of(initial, config), initial.unwrapped_positions()
    t, p = origin == 0, origin == 1
    return bool(_path_pairs(x[t], x[p], initial.radii[t], initial.radii[p], 0.0)[0].size)


def _energy(series: dict, collision_energy: float, final: State, total_mass: float) -> dict:
    if series.get("total_energy") is None or not series["total_energy"].size:
        return {}
    kinetic = series["kinetic_translational"] + series["kinetic_rotational"]
    drift = series["total_energy"] - series["total_energy"][0]
    channels = ("normal", "sliding", "rolling", "twisting")
    dissipated = {ch: float(series[f"dissipated_{ch}"][-1]) for ch in channels}
    dissipated["total"] = sum(dissipated.values())
    v_cm = final.masses @ final.velocities / total_mass
    internal = 0.5 * float(np.sum(final.masses[:, None] * final.velocities ** 2)) - 0.5 * total_mass * float(v_cm @ v_cm)
    internal += 0.5 * float(np.sum(final.moments_of_inertia[:, None] * final.angular_velocities ** 2))
    return {"initial_kinetic": float(kinetic[0]), "collision_energy": collision_energy,
            "budget_error": float(np.max(np.abs(drift)) / kinetic[0]), "dissipated": dissipated,
            "dissipated_fraction": dissipated["total"] / collision_energy, "final_kinetic_internal": internal}


def measure(initial: State, final: State, series: dict, config: dict) -> dict:
    """The measurements of the module docstring from the states at t = 0 and at the end
    and the time series."""
    col = config["collision"]
    origin = origin_of(initial, config)
    x0, x1 = initial.unwrapped_positions(), final.unwrapped_positions()
    radii, masses = final.radii, final.masses
    target, projectile = origin == 0, origin == 1
    (_, v_t), (_, v_p) = (body_motion(x0, initial.velocities, masses, sel) for sel in (target, projectile))
    thresholds = OutcomeThresholds(intact=col["intact_fraction"], growth=col["growth_threshold"])
    out = classify_collision(x1, radii, masses, final.velocities, origin, None, thresholds, impact_velocity=v_p - v_t)
    frags = out.fragments
    largest = frags.labels == 0
    r_t, r_p = body_radii(initial, config)
    total = frags.total_mass
    reduced = out.target_mass * out.projectile_mass / total
    momentum = [masses @ s.velocities for s in (initial, final)]
    results = {
        "outcome": out.label if meet(initial, config) else "missed",
        "fragment_masses": frags.masses.tolist(), "fragment_sizes": frags.sizes.tolist(),
        "n_fragments": frags.n_fragments, "largest_mass": frags.largest_mass, "second_mass": frags.second_mass,
        "largest_fraction": frags.largest_mass / total, "second_fraction": frags.second_mass / total,
        "growth_efficiency": out.growth_efficiency,
        "target_retained": out.target_retained, "projectile_retained": out.projectile_retained,
        "separation_speed": _finite(out.separation_speed),
        "filling_largest": _or_none(filling_factor_gyration, x1[largest], radii[largest]),
        "filling_largest_hull": _or_none(filling_factor_hull, x1[largest], radii[largest]),
        "filling_target": _or_none(filling_factor_gyration, x0[target], radii[target]),
        "filling_projectile": _or_none(filling_factor_gyration, x0[projectile], radii[projectile]),
        "coordination_initial": coordination_number(x0, radii),
        "coordination_final": coordination_number(x1, radii),
        "coordination_largest": coordination_number(x1, radii, select=largest),
        "restitution": _finite(out.restitution) if out.label == "bouncing" else None,
        "energy": _energy(series, 0.5 * reduced * col["velocity"] ** 2, final, total),
        "momentum_error": float(np.linalg.norm(momentum[1] - momentum[0]) / np.linalg.norm(momentum[0])),
        "target_grains": int(target.sum()), "projectile_grains": int(projectile.sum()),
        "target_mass": out.target_mass, "projectile_mass": out.projectile_mass,
        "target_radius": r_t, "projectile_radius": r_p, "velocity": col["velocity"],
        "impact_parameter": col["impact_parameter"], "impact_offset": col["impact_parameter"] * (r_t + r_p),
        "n_grains": len(final),
    }
    return results


def warnings(results: dict) -> list[str]:
    if results["outcome"] == "undetermined":
        return ["the outcome is undetermined: two intact bodies that do not move apart (raise run.max_time)"]
    return []


# ----------------------------------------------------------------------------- plots
def snapshot_frames(times, series: dict) -> list[int]:
    """The frames (indices into ``times`` [s], increasing) of the snapshots: t = 0, the first
    frame at or after the first contact (the first row whose fragment_signature differs from
    the first row's), the frame nearest halfway from there to the end, and the end; four
    distinct frames wherever there are four (a later or earlier neighbour stands in for a
    frame that another already took)."""
    last = len(times) - 1
    if last < 1:
        return list(range(last + 1))
    signature = series.get("fragment_signature")
    changed = np.flatnonzero(signature != signature[0]) if signature is not None and signature.size else []
    contact = series["time"][changed[0]] if len(changed) else times[0]
    first = min(max(1, int(np.searchsorted(times, contact))), last)
    half = int(np.argmin(np.abs(times - 0.5 * (times[first] + times[last]))))
    wanted = [0, first, half, last]
    if last >= 3:                       # four distinct frames: push a repeat up, or the end's neighbour down
        for k in range(1, 3):
            wanted[k] = min(max(wanted[k], wanted[k - 1] + 1), last - (3 - k))
    return sorted(set(wanted))


def plot(run_dir: str, config: dict, results: dict) -> list[str]:
    """The collision's figures in ``run_dir/plots``: snapshots coloured by fragment
    (:func:`snapshot_frames`: t = 0, first contact, halfway, the end) on one scale; the
    energies by channel; the fragments against time."""
    from .. import plots

    paths = rundir.frame_paths(os.path.join(run_dir, "frames"))
    out_dir = os.path.join(run_dir, "plots")
    ts = os.path.join(run_dir, "timeseries.csv")
    series = rundir.read_timeseries(ts) if os.path.exists(ts) else {}
    times = np.array([int(os.path.basename(p)[6:18]) for p in paths]) * config["run"]["dt"]
    chosen = snapshot_frames(times, series)
    written = plots.save(plots.fragment_snapshots([rundir.read_frame(paths[k]) for k in chosen]), out_dir, "snapshots")
    if series:
        m = results["target_mass"] + results["projectile_mass"]
        moving = 0.5 * results["projectile_mass"] ** 2 / m * config["collision"]["velocity"] ** 2
        written += plots.save(plots.energy_budget(series, kinetic_offset=moving, split_kinetic=True), out_dir, "energy")
        title = (f"outcome: {results['outcome']}, {results['n_fragments']} fragment(s) at the end, the largest "
                 f"{results['largest_fraction']:.0%} of the mass")
        written += plots.save(plots.fragments_against_time(series, m, title), out_dir, "fragments")
    return written
