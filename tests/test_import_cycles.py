"""No import cycles in the package: the import graph of src/adem, built statically (ast),
counting module-level and function-level imports and modules named by string (registries
imported with importlib), has no cycle."""
from __future__ import annotations

import ast
import os

import pytest

SRC = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "src")


def _modules(src: str, package: str) -> dict[str, str]:
    """Dotted module name → file, for every .py file of ``package`` under ``src``."""
    out = {}
    for folder, _, files in os.walk(os.path.join(src, package)):
        for name in files:
            if name.endswith(".py"):
                path = os.path.join(folder, name)
                dotted = os.path.relpath(path, src)[:-3].replace(os.sep, ".")
                out[dotted.removesuffix(".__init__")] = path
    return out


def _deepest(name: str, modules: dict) -> str | None:
    """The module of the package that an imported name refers to (a.b.C → a.b), if any."""
    while name not in modules and "." in name:
        name = name.rsplit(".", 1)[0]
    return name if name in modules else None


def import_graph(src: str = SRC, package: str = "adem") -> dict[str, set[str]]:
    """Module → the package's modules it imports: ``import x``, ``from x import y`` (y a
    submodule or a name of x) and ``from . import y`` anywhere in the file (module level,
    functions, branches), and every string constant that is a module's dotted name (a
    registry of modules imported with importlib)."""
    modules = _modules(src, package)
    graph = {}
    for module, path in modules.items():
        with open(path, encoding="utf-8") as fh:
            tree = ast.parse(fh.read(), path)
        here = module.split(".") if path.endswith("__init__.py") else module.split(".")[:-1]
        targets = []
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                targets += [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    base = ".".join(here[:len(here) - node.level + 1] + ([node.module] if node.module else []))
                targets += [f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base
                            for alias in node.names]
            elif isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value in modules:
                targets.append(node.value)
        found = {t for t in (_deepest(t, modules) for t in targets) if t is not None}
        # importing a.b.c runs the packages a and a.b first: those count too, but for the
        # importer's own packages (already being imported when it runs)
        own = {".".join(module.split(".")[:k]) for k in range(1, module.count(".") + 2)}
        parents = {".".join(t.split(".")[:k]) for t in found for k in range(1, t.count(".") + 1)}
        graph[module] = (found | (parents - own)) - {module}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), each sorted."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def _describe(graph, component) -> str:
    inside = set(component)
    return "\n".join(f"  {m} -> {sorted(graph[m] & inside)}" for m in component)


def test_the_package_has_no_import_cycle():
    graph = import_graph()
    # the graph sees the package's real imports (not an empty or misread tree)
    assert "adem.engine" in graph["adem.simulation"]
    # the scenario modules are imported by name only (the registry): those edges count too
    assert {"adem.experiments.collision", "adem.experiments.compression"} <= set().union(*graph.values())
    assert sum(len(v) for v in graph.values()) > 100
    found = cycles(graph)
    assert not found, "import cycles:\n" + "\n".join(_describe(graph, c) for c in found)


def _write(root, files: dict) -> str:
    for name, text in files.items():
        path = os.path.join(root, "pkg", *name.split("/"))
        os.makedirs(os.path.dirname(path), exist_ok=True)
        with open(path, "w") as fh:
            fh.write(text)
    return str(root)


@pytest.mark.parametrize("files, cycle", [
    # function-level import back
    ({"__init__.py": "", "a.py": "from . import b\n", "b.py": "def f():\n    from .a import g\n"},
     ["pkg.a", "pkg.b"]),
    # a registry of module names imported with importlib, and a module that imports the registry's owner
    ({"__init__.py": "", "runs.py": "REG = {'x': 'pkg.sub.scen'}\n",
      "sub/__init__.py": "", "sub/scen.py": "from ..runs import REG\n"},
     ["pkg.runs", "pkg.sub.scen"]),
    # a name of the package itself (its __init__) imported by a module the package imports
    ({"__init__.py": "__version__ = '1'\nfrom .m import f\n", "m.py": "from . import __version__\n"},
     ["pkg", "pkg.m"]),
    # a subpackage whose __init__ imports a module that imports a module of that subpackage
    ({"__init__.py": "", "sub/__init__.py": "from ..top import f\n", "sub/low.py": "",
      "top.py": "def f():\n    from .sub.low import g\n"},
     ["pkg.sub", "pkg.top"]),
])
def test_the_cycle_finder_sees_function_level_registry_and_package_imports(tmp_path, files, cycle):
    graph = import_graph(_write(tmp_path, files), "pkg")
    assert cycles(graph) == [cycle]


def test_the_cycle_finder_passes_a_layered_package(tmp_path):
    files = {"__init__.py": "from ._version import v\n", "_version.py": "v = '1'\n",
             "low.py": "from ._version import v\n", "high.py": "from . import low\ndef f():\n    import pkg.low\n"}
    assert cycles(import_graph(_write(tmp_path, files), "pkg")) == []


def test_neither_backend_imports_the_other():
    """engine/cpu and engine/cuda share only what lies in engine/ (the box frame, the
    accumulators, the checkpoint's fields): neither imports a module of the other."""
    graph = import_graph()
    for one, other in (("adem.engine.cpu", "adem.engine.cuda"), ("adem.engine.cuda", "adem.engine.cpu")):
        mine = [m for m in graph if m == one or m.startswith(one + ".")]
        assert mine, one
        crossing = {m: sorted(t for t in graph[m] if t == other or t.startswith(other + ".")) for m in mine}
        assert not any(crossing.values()), f"{one} imports {other}: {crossing}"
    assert "adem.engine.frame" in graph["adem.engine.cuda.kernels"] & graph["adem.engine.cpu.kernels"]


def test_importing_a_backend_leaves_the_contact_laws_functions_plain():
    """Importing a backend's kernels (which compile the laws' functions for Numba or CUDA)
    does not replace a function of adem.model.contact or adem.model.jkr_wada by a compiled
    one: run in a fresh interpreter, so that nothing was imported before."""
    import subprocess
    import sys

    code = """if True:
        import types
        from adem.model import contact, jkr_wada
        laws = (contact, jkr_wada)
        before = {(m.__name__, name): getattr(m, name) for m in laws for name in m.COMPILED}
        import adem.engine.cpu.kernels
        try:
            import adem.engine.cuda.kernels  # (on Numba's CUDA simulator here: conftest)
        except ImportError:  # no numba-cuda
            pass
        changed = [key for key, fn in before.items() if getattr(__import__(key[0], fromlist=['x']), key[1]) is not fn]
        compiled = [key for key, fn in before.items() if type(fn) is not types.FunctionType]
        assert len(before) > 5 and not changed and not compiled, (changed, compiled)
        print("plain", len(before))
    """
    env = {**os.environ, "PYTHONPATH": SRC}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("plain")
