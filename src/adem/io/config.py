"""Run configuration: one TOML file, validated against a schema, resolved with defaults.

The sections common to every scenario are here (:data:`SCHEMA`: [scenario], [material],
[aggregate] for the scenarios that take it, [run]); each scenario module declares its own
(its ``CONFIG``, an :class:`adem.io.schema.ScenarioConfig`), found through the scenario
registry (:mod:`adem.experiments.registry`) by ``[scenario] kind``.  Every key is
documented with its unit; ``resolve_config`` rejects unknown keys, wrong types, missing
required values and impossible values with an error naming the key.
"""
from __future__ import annotations

import dataclasses
import os

from ..experiments import registry
from ..model.law import FRICTIONS, NORMALS
from ..model.material import Material
from .schema import (WADA_DEFAULTS, ConfigError, Key, contact_from_config, fraction as _fraction, material_from_config,
                     non_negative as _non_negative, one_of as _one_of, positive as _positive, read_toml,
                     resolve_section, toml_value)

__all__ = ["ConfigError", "SCHEMA", "load_config", "read_toml", "resolve_config", "dump_toml", "schema",
           "file_keys", "owner_kinds", "material_from_config", "contact_from_config"]


def _poisson(v):
    return None if -1 < v < 0.5 else "a Poisson ratio in (-1, 0.5)"


_friction = _one_of("limited", "explicit")
_backend = _one_of("cpu", "cuda")
_lever = _one_of("radius", "contact")


def _material_keys() -> dict:
    silica = Material.silica()
    docs = {"radius": "m", "density": "kg/m³", "youngs_modulus": "Pa", "poisson_ratio": "-",
            "surface_energy": "J/m², γ of one surface", "damping_time": "s, viscoelastic A",
            "rolling_length": "m, ξ", "sliding_damping": "kg/s, η_t (default 0.1 m/Δt_d)",
            "rolling_damping": "kg m²/s, η_r (default 0.1 I/Δt_d)", "twisting_damping": "kg m²/s, η_w (default 0.1 I/Δt_d)",
            "damping_time_step": "s, Δt_d the default damping constants are resolved from (not the run's dt)"}
    keys = {}
    for field in dataclasses.fields(Material):
        default = getattr(silica, field.name)
        check = _poisson if field.name == "poisson_ratio" else (
            _positive if field.name in ("radius", "density", "youngs_modulus", "damping_time_step") else _non_negative)
        keys[field.name] = Key((int, float), default, check=check, doc=docs[field.name])
    return keys


def _kind(v):
    kinds = registry.kinds()
    return None if v in kinds else " or ".join(repr(k) for k in kinds)


SCHEMA: dict[str, dict[str, Key]] = {
    "scenario": {
        "kind": Key(str, "impact", check=_kind,
                    doc="the experiment: 'impact' (a slab on a grain wall, the default), 'collision' (two bodies) "
                        "or 'compression' (a porous body under a piston or in a shrinking periodic box)"),
    },
    "material": _material_keys(),
    "contact": {
        "normal": Key(str, "dmt", check=_one_of(*NORMALS),
                      doc="normal contact: 'dmt' (Hertz + viscoelastic damping + constant adhesion, model.md) "
                          "or 'jkr' (JKR adhesion with hysteresis)"),
        "friction": Key(str, "viscous", check=_one_of(*FRICTIONS),
                        doc="sliding, rolling and twisting: 'viscous' (capped viscous, model.md) or 'wada' "
                            "(springs that yield at critical displacements)"),
        **{name: Key((int, float), None, check=_positive if name != "viscoelastic_time" else _non_negative,
                     doc=f"friction = 'wada' only: WadaParameters.{name} (default {default}; "
                         "docs/model.md, 'The JKR + Wada law')")
           for name, default in WADA_DEFAULTS.items()},
    },
    "aggregate": {
        "length": Key((int, float), None, check=_positive, doc="along z, in grain radii"),
        "width": Key((int, float), None, check=_positive, doc="periodic x and y, in grain radii"),
        "filling": Key((int, float), None, check=_fraction, doc="target global filling factor"),
        "seed": Key(int, 1, check=_non_negative, doc="builder seed"),
        "file": Key(str, None, doc="read a body saved by adem build instead of building one", path=True),
        "max_failed_directions": Key(int, 50, check=_positive, doc="builder retry limit"),
    },
    "run": {
        "dt": Key((int, float), None, check=_positive,
                  doc="s; default: the [contact] law's DEFAULT_DT, chosen by convergence (dmt + viscous: 25 ps, "
                      "docs/model.md 'Time step'; jkr + wada: 50 ps, docs/model.md 'The JKR + Wada law')"),
        "max_time": Key((int, float), 1e-3, check=_positive, doc="s, a cap on simulated time"),
        "stop_when_settled": Key(bool, True, doc="stop once the run's outcome is final (impact: the wave has passed "
                                                  "and the body is at rest; collision: the fragments are final)"),
        "settle_energy_fraction": Key((int, float), 1e-3, check=_positive,
                                      doc="impact, at rest: kinetic energy below this fraction of the impact energy"),
        "frame_every": Key(int, 20000, check=_positive, doc="steps between saved frames"),
        "checkpoint_every": Key(int, 500000, check=_positive, doc="steps between checkpoints"),
        "observe_every": Key(int, 1000, check=_positive, doc="steps between time-series rows"),
        "backend": Key(str, "cpu", check=_backend,
                       doc="engine: 'cpu' (Numba kernels) or 'cuda' (one GPU, numba-cuda; an error where none is)"),
        "threads": Key(int, 0, check=_non_negative, doc="Numba threads of the cpu backend, 0 = all cores"),
        "skin": Key((int, float), 0.1, check=_positive, doc="Verlet skin, in grain radii"),
        "friction": Key(str, "limited", check=_friction,
                        doc="viscous friction update: 'limited' (stable) or 'explicit' (reference model)"),
        "lever_arm": Key(str, "radius", check=_lever, doc="torque lever arm: 'radius' (reference model) or 'contact'"),
    },
}
"""The sections common to every scenario kind, in the order they are written; a scenario's
own sections go before [run].  The ones in :data:`SHARED` only for the kinds that take them."""


def _check_aggregate(out: dict, source: str) -> None:
    agg = out["aggregate"]
    if agg["file"] is None:
        for name in ("length", "width", "filling"):
            if agg[name] is None:
                raise ConfigError(f"{source}: aggregate.{name} is required unless aggregate.file is given "
                                  f"({SCHEMA['aggregate'][name].doc})")
    elif not os.path.exists(agg["file"]):
        raise ConfigError(f"{source}: aggregate.file {agg['file']!r} does not exist")


SHARED = {"aggregate": _check_aggregate}
"""The common sections a scenario takes only if its ``CONFIG.shared`` names them → their
check of the resolved configuration."""


def _declared(kind: str):
    """The ScenarioConfig of a registered kind."""
    return registry.module(kind).CONFIG


def schema(kind: str) -> dict[str, dict[str, Key]]:
    """Every section of a configuration of ``[scenario] kind`` → its keys, in the order
    they are written: the common ones, the scenario's own before [run]."""
    declared = _declared(kind)
    out = {}
    for section, keys in SCHEMA.items():
        if section == "run":
            out.update(declared.sections)
        if section not in SHARED or section in declared.shared:
            out[section] = keys
    return out


def owner_kinds(section: str) -> tuple:
    """The scenario kinds a section belongs to; () for the sections of every kind."""
    if section in SCHEMA and section not in SHARED:
        return ()
    return tuple(kind for kind in registry.kinds() if section in schema(kind))


def file_keys(kind: str) -> list[tuple[str, str]]:
    """The (section, key) pairs of a kind's configuration that name files (relative paths:
    relative to the configuration file)."""
    return [(s, k) for s, keys in schema(kind).items() for k, key in keys.items() if key.path]


def resolve_config(raw: dict, source: str = "config") -> dict:
    """Validate ``raw`` (a parsed TOML document) and fill in every default."""
    if not isinstance(raw, dict):
        raise ConfigError(f"{source}: expected a table of sections")
    kind = resolve_section(raw, "scenario", SCHEMA["scenario"], source)["kind"]
    sections = schema(kind)
    for section in raw:
        if section in sections:
            continue
        owners = owner_kinds(section)
        if not owners:
            known = dict.fromkeys(s for k in registry.kinds() for s in schema(k))
            raise ConfigError(f"{source}: unknown section [{section}]; known: {', '.join(known)}")
        raise ConfigError(f"{source}: section [{section}] belongs to scenario.kind = "
                          f"{' or '.join(map(repr, owners))}, not to {kind!r} "
                          f"(the sections of {kind!r}: {', '.join(s for s in sections if owner_kinds(s))})")
    out = {section: resolve_section(raw, section, keys, source) for section, keys in sections.items()}
    try:
        law = contact_from_config(out)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{source}: {exc}") from None
    if "run" in out and out["run"]["dt"] is None:  # the law's own default
        out["run"]["dt"] = law.module().DEFAULT_DT
    for section, check in SHARED.items():
        if section in out:
            check(out, source)
    declared = _declared(kind)
    if declared.check is not None:
        declared.check(out, source)
    return out


def _raw_kind(raw: dict) -> str | None:
    """The registered ``[scenario] kind`` of a parsed TOML document, None if it names none."""
    table = raw.get("scenario", {})
    kind = table.get("kind", SCHEMA["scenario"]["kind"].default) if isinstance(table, dict) else None
    return kind if isinstance(kind, str) and kind in registry.kinds() else None


def load_config(path) -> dict:
    """Read and resolve a run configuration TOML file."""
    path = os.fspath(path)
    raw = read_toml(path)
    root = os.path.dirname(os.path.abspath(path))
    kind = _raw_kind(raw)
    for section, key in file_keys(kind) if kind is not None else ():
        table = raw.get(section)
        if isinstance(table, dict) and isinstance(table.get(key), str) and not os.path.isabs(table[key]):
            raw[section][key] = os.path.join(root, table[key])
    return resolve_config(raw, source=path)


def dump_toml(config: dict) -> str:
    """A resolved configuration as TOML text (unset optional keys are written as comments)."""
    kind = _raw_kind(config)
    docs = schema(kind) if kind is not None else SCHEMA
    lines = []
    for section, values in config.items():
        lines.append(f"[{section}]")
        for name, value in values.items():
            doc = docs.get(section, {}).get(name)
            comment = f"  # {doc.doc}" if doc is not None and doc.doc else ""
            lines.append(f"# {name} = (unset){comment}" if value is None else f"{name} = {toml_value(value)}{comment}")
        lines.append("")
    return "\n".join(lines)
