"""The contact laws the engines know, and the one door through which the kernels call them.

A law is one module (the seed's: adem.model.contact) that composes its normal, sliding,
rolling and twisting parts in an orchestrator and provides

    Params                a namedtuple class of its parameters, read by name (p.modulus);
    parameters(material, lever, inv_bound, contact, r_max, r_min)   a Params for a
                          Material [SI] (lever: 0 for the torque lever R_i, 1 for R_i − δ/2;
                          inv_bound: 1/c of the ``limited`` friction, 0 for the explicit one;
                          the adem.Contact; the largest and smallest grain radii [m], a
                          ValueError for a spread the law does not hold for);
    pair_interaction(dx, dy, dz, ri, rj, v_i (3), v_j (3), ω_i (3), ω_j (3), p, memory,
                     history, load_i, load_j, dt) -> a flat namedtuple of OUT's, MEMORY's and
                          its HISTORY's fields (adem.model.layout; dt: the time since the last
                          evaluation [s], 0 for one that is not a step);
    HISTORY, ANTISYMMETRIC  its per-pair history's layout (float64; may be empty) and the
                          fields that change sign seen from the pair's other grain;
    history_of(p, rows, b, m), set_history(p, rows, b, m, result)  its history's rows;
    set_memory(p, rows, b, m, result)   writes the MEMORY fields it uses into the CPU
                          engine's memory rows (the others keep their zeros);
    reach(p)              how far apart [m] (−δ) two grains may still be in contact;
    closing_power(same geometry, p, memory) -> dissipated power per channel (4) [W];
    damping_constants(p) -> (η_t, η_r, η_w) of the limited friction's stability loads;
    COMPILED              the names of the functions the kernels compile (law.compiled);
    MODULES               the source files the compiled kernels inline (for their cache).

and registers itself below under its (normal, friction) names.  The kernels call
:func:`pair_interaction` and :func:`closing_power` here; Numba picks the law by the type of
``p`` (each law's Params is a class of its own), so every law gets kernels of its own,
compiled and cached once, and plain Python calls them the same way.  A third law is one
module and one line in LAWS.
"""
from __future__ import annotations

import dataclasses
import importlib
import types

from numba import njit
from numba.extending import overload

# the names a user may give (adem.Contact, the TOML [contact] section)
NORMALS = ("dmt", "jkr")
FRICTIONS = ("viscous", "wada")
# (normal, friction) -> the module of that law: the ones the engines have
LAWS = {("dmt", "viscous"): "adem.model.contact", ("jkr", "wada"): "adem.model.jkr_wada"}


@dataclasses.dataclass(frozen=True)
class Contact:
    """The contact law of a Simulation, by its parts.

    normal : "dmt" (default: Hertz repulsion with viscoelastic damping and a constant
        DMT-like adhesion, docs/model.md) or "jkr" (JKR adhesion with hysteresis).
    friction : "viscous" (default: capped viscous sliding, rolling and twisting, docs/model.md)
        or "wada" (Dominik–Tielens/Wada springs that yield at critical displacements).
    wada : with friction = "wada", its adem.model.material.WadaParameters (default: those
        of Wada et al. 2007) or a dict of them.

    ``Contact()`` is the seed's law.  A combination the engines do not have is a
    ValueError naming both keys.
    """

    normal: str = "dmt"
    friction: str = "viscous"
    wada: object = None

    def __post_init__(self):
        from .material import WadaParameters

        for key, value, known in (("normal", self.normal, NORMALS), ("friction", self.friction, FRICTIONS)):
            if value not in known:
                raise ValueError(f"contact.{key} must be one of {known}, got {value!r}")
        if self.wada is not None:
            if self.friction != "wada":
                raise ValueError(f"contact.wada (WadaParameters) applies to friction = 'wada', not to "
                                 f"friction = {self.friction!r}")
            if isinstance(self.wada, dict):
                object.__setattr__(self, "wada", WadaParameters(**self.wada))
            if not isinstance(self.wada, WadaParameters):
                raise TypeError(f"contact.wada must be an adem.model.material.WadaParameters, got "
                                f"{type(self.wada).__name__}")
        if (self.normal, self.friction) not in LAWS:
            have = ", ".join(f"normal = {n!r} with friction = {f!r}" for n, f in LAWS)
            raise ValueError(f"contact.normal = {self.normal!r} with contact.friction = {self.friction!r} is not "
                             f"available in this version of the engines (they have: {have})")

    def module(self):
        """The module of this law (module docs)."""
        return law_module(self.normal, self.friction)

    def to_dict(self) -> dict:
        out = {"normal": self.normal, "friction": self.friction}
        if self.wada is not None:
            out["wada"] = self.wada.to_dict()
        return out

    @classmethod
    def from_dict(cls, d: dict) -> "Contact":
        """From {"normal": …, "friction": …, "wada": {…}} (the keys missing take their defaults)."""
        unknown = set(d) - {"normal", "friction", "wada"}
        if unknown:
            raise ValueError(f"contact: unknown key(s) {sorted(unknown)}; known: normal, friction, wada")
        return cls(**d)

    def parameters(self, material, lever: float, inv_bound: float, r_max: float, r_min: float | None = None):
        """The law's Params (its module's ``parameters``) for a Material, the torque lever
        (0 or 1), the friction bound 1/c (0: explicit) and the largest and smallest grain
        radii [m] (a ValueError if the law does not hold for that spread)."""
        return self.module().parameters(material, lever, inv_bound, self, r_max, r_min)


def law_module(normal: str, friction: str):
    """The module of the law (normal, friction); KeyError names the pair if there is none."""
    try:
        return importlib.import_module(LAWS[(normal, friction)])
    except KeyError:
        raise KeyError(f"no contact law with normal = {normal!r} and friction = {friction!r}; "
                       f"known: {sorted(LAWS)}") from None


def _module_of(params_class):
    for name in LAWS.values():
        module = importlib.import_module(name)
        if module.Params is params_class:
            return module
    raise TypeError(f"{params_class.__name__} is not the Params of a registered contact law")


def module_of(params):
    """The law module whose Params ``params`` is (a Params instance)."""
    return _module_of(type(params))


def kernel_sources() -> list[str]:
    """The files whose code the compiled kernels inline: every law's, and this one's."""
    files = {__file__}
    for name in LAWS.values():
        files.update(importlib.import_module(name).MODULES)
    return sorted(files)


_COMPILED: dict = {}


def compiled(module, target: str = "cpu") -> dict:
    """A law module's COMPILED functions (by their names in it: its own and those it
    imports from other modules, every one its code calls) compiled for ``target`` ("cpu":
    inlined Numba functions with error_model="numpy"; "cuda": CUDA device functions).
    Each is rebuilt from its own code with its own module's globals, in which the other
    COMPILED names are their compiled versions: the same code compiled once per target,
    and every module keeps its plain Python functions."""
    key = (module.__name__, target)
    if key not in _COMPILED:
        if target == "cpu":
            jit = njit(inline="always", error_model="numpy")
        else:
            from numba import cuda
            jit = cuda.jit(device=True)
        scopes: dict = {}  # per source module: a copy of its globals
        done = {}
        for name in module.COMPILED:
            fn = getattr(module, name)
            scope = scopes.setdefault(fn.__module__, dict(fn.__globals__))
            done[name] = jit(types.FunctionType(fn.__code__, scope, name, fn.__defaults__))
        for scope in scopes.values():
            scope.update(done)  # read when Numba first compiles a call
        _COMPILED[key] = done
    return _COMPILED[key]


def pair_interaction(dx, dy, dz, ri, rj, vix, viy, viz, vjx, vjy, vjz, wix, wiy, wiz, wjx, wjy, wjz, p, memory,
                     history, load_i, load_j, dt):
    """Everything one contact does: the law of ``p`` (module docs)."""
    return module_of(p).pair_interaction(dx, dy, dz, ri, rj, vix, viy, viz, vjx, vjy, vjz, wix, wiy, wiz, wjx, wjy,
                                         wjz, p, memory, history, load_i, load_j, dt)


def history_of(p, rows, b, m):
    """A pair's history at block b, place m of one set of history rows (the law of ``p``)."""
    return module_of(p).history_of(p, rows, b, m)


def set_history(p, rows, b, m, r):
    """Write the history fields of a law's result ``r`` into history rows (the law of ``p``)."""
    return module_of(p).set_history(p, rows, b, m, r)


def set_memory(p, rows, b, m, r):
    """Write the memory fields a law's result ``r`` uses into memory rows (the law of ``p``)."""
    return module_of(p).set_memory(p, rows, b, m, r)


def closing_power(dx, dy, dz, ri, rj, vix, viy, viz, vjx, vjy, vjz, wix, wiy, wiz, wjx, wjy, wjz, p, memory):
    """The last half of a leaving pair's dissipated work, per channel [W]: the law of ``p``."""
    return module_of(p).closing_power(dx, dy, dz, ri, rj, vix, viy, viz, vjx, vjy, vjz, wix, wiy, wiz, wjx, wjy, wjz,
                                      p, memory)


def _law_of_type(name, p_index):
    """Numba's implementation of ``name`` for the law whose Params is the type of argument
    ``p_index`` (the law's function compiled as adem.model.law.compiled does)."""
    def typer(*args):
        params_class = getattr(args[p_index], "instance_class", None)
        for module_name in LAWS.values():
            module = importlib.import_module(module_name)
            if module.Params is params_class:
                return compiled(module)[name].py_func
        return None
    return typer


overload(pair_interaction, inline="always", strict=False)(_law_of_type("pair_interaction", 17))
overload(closing_power, inline="always", strict=False)(_law_of_type("closing_power", 17))
overload(history_of, inline="always", strict=False)(_law_of_type("history_of", 0))
overload(set_history, inline="always", strict=False)(_law_of_type("set_history", 0))
overload(set_memory, inline="always", strict=False)(_law_of_type("set_memory", 0))


def row_reader(params_class):
    """A plain function row -> params_class(row[0], row[1], …): a law's Params from a row of
    floats in its field order (the CUDA kernels keep every body's parameters in one array;
    compile it with cuda.jit(device=True))."""
    fields = params_class._fields
    source = "def read(row):\n    return cls(" + ", ".join(f"row[{k}]" for k in range(len(fields))) + ")\n"
    scope = {"cls": params_class}
    exec(source, scope)  # noqa: S102 (a constructor call written out for the field count)
    return scope["read"]
