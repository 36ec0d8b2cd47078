"""The import graph of gridjax is layered and has no cycles.

Pure ``ast`` (nothing is imported, jax included): every ``import`` and
``from ... import`` anywhere in a file -- module level, inside functions,
under ``if`` -- is resolved to the absolute name of the gridjax module it
loads, and

(a) a module imports only modules of its own layer or below (``LAYERS``);
(b) there are no import cycles: none between the top-level modules/packages
    of gridjax (``gridjax.solvers.drive`` counts as ``gridjax.solvers``: importing
    a submodule runs its package's ``__init__`` first), and none among the modules
    of one package either -- a package ``__init__`` importing its submodules, a
    submodule importing a name from its own package (even inside a function) and
    siblings importing each other are all ordinary edges.

Resolution: ``from . import x`` means module ``pkg.x`` where ``x`` is a
submodule, else module ``pkg`` (a name defined in the package's ``__init__``);
``from .pkg.mod import name`` means ``pkg.mod``; ``import gridjax.a.b`` means
``gridjax.a.b``.  ``from __future__`` and non-gridjax imports are ignored.

A new module must be added to ``LAYERS``; the layers are described in
DEVELOPERS.md.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "gridjax"

#: layer of every gridjax module, lowest first; a module may import only
#: modules of its own layer or below
LAYER_NAMES = {
    0: "errors and small-matrix helpers",
    1: "meshes",
    2: "cell decompositions, test domains",
    3: "functionals, FD baselines, quality measures",
    4: "assembly, sharding",
    5: "boundary curves and redistribution",
    6: "solvers",
    7: "recipes and drivers",
    8: "io, plotting, CLI, the top package",
    9: "applications of the book (physics on the public API; nothing imports them)",
}
LAYERS = {
    "gridjax.errors": 0,
    "gridjax.small": 0,
    "gridjax._xla": 0,
    "gridjax.atomic": 0,
    "gridjax.hexahedra": 0,
    "gridjax.mesh": 1,
    "gridjax.cells": 2,
    "gridjax.domains": 2,
    "gridjax.domains.sides": 2,
    "gridjax.domains.transfinite": 2,
    "gridjax.domains.datafiles": 2,
    "gridjax.domains.contours": 2,
    "gridjax.domains.catalogue": 2,
    "gridjax.domains.transfinite3d": 2,
    "gridjax.domains.blocks": 2,
    "gridjax.functionals": 3,
    "gridjax.functionals.functional": 3,
    "gridjax.functionals.densities": 3,
    "gridjax.functionals.metric": 3,
    "gridjax.functionals.small": 3,
    "gridjax.functionals.orthogonal": 3,
    "gridjax.fd": 3,
    "gridjax.quality": 3,
    "gridjax.quality3d": 3,
    "gridjax.surfaces": 3,
    "gridjax.surfaces.surface": 1,
    "gridjax.surfaces.interpolate": 1,
    "gridjax.surfaces.mesh": 1,
    "gridjax.surfaces.catalogue": 2,
    "gridjax.surfaces.curves": 2,
    "gridjax.surfaces.metric": 3,
    "gridjax.surfaces.fd": 3,
    "gridjax.assemble": 4,
    "gridjax.sharding": 4,
    "gridjax.boundary": 5,
    "gridjax.boundary.curves": 5,
    "gridjax.boundary.projection": 5,
    "gridjax.boundary.segments": 5,
    "gridjax.boundary.measures": 5,
    "gridjax.boundary.methods": 5,
    "gridjax.boundary.surfaces3d": 5,
    "gridjax.solvers": 6,
    "gridjax.solvers.adjoint": 6,
    "gridjax.solvers.api": 6,
    "gridjax.solvers.block_jacobi": 6,
    "gridjax.solvers.checkpoint": 6,
    "gridjax.solvers.krylov": 6,
    "gridjax.solvers.drive": 6,
    "gridjax.solvers.driver": 6,
    "gridjax.solvers.line_search": 6,
    "gridjax.solvers.gradient_based": 6,
    "gridjax.solvers.sparse_newton": 6,
    "gridjax.solvers.result": 6,
    "gridjax.solvers.untangle": 6,
    "gridjax.adapt": 7,
    "gridjax.implicit": 7,
    "gridjax.oned": 7,
    "gridjax.fem": 7,
    "gridjax.fem.assembly": 7,
    "gridjax.fem.sparse": 7,
    "gridjax.fem.measures": 7,
    "gridjax.fem.reference": 7,
    "gridjax.fem.pointwise": 7,
    "gridjax.orthogonalize": 7,
    "gridjax.conformal": 7,
    "gridjax.moving": 7,
    "gridjax.io": 8,
    "gridjax.io_groups": 8,
    "gridjax.interop": 8,
    "gridjax.plot": 8,
    "gridjax.cli": 8,
    "gridjax.cli.commands": 8,
    "gridjax.cli.expressions": 8,
    "gridjax.cli.progress": 8,
    "gridjax.cli.__main__": 8,
    "gridjax.__main__": 8,
    "gridjax": 8,
    "gridjax.apps": 9,
    "gridjax.apps.bathymetry": 9,
    "gridjax.apps.lake": 9,
    "gridjax.apps.free_surface": 9,
}


# ---------------------------------------------------------------------------
# the scanner (also run on a synthetic package below)
# ---------------------------------------------------------------------------

def module_files(root: Path) -> dict[str, Path]:
    """{absolute module name: file} for every .py file under the package ``root``."""
    out = {}
    for path in sorted(root.rglob("*.py")):
        parts = [root.name, *path.relative_to(root).with_suffix("").parts]
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def _targets(node, name: str, is_pkg: bool, known) -> list[str]:
    """Absolute gridjax module names one import node loads (maybe none)."""
    top = next(iter(known)).split(".")[0]
    if isinstance(node, ast.Import):
        mods = [a.name for a in node.names]
    else:
        if node.module == "__future__":
            return []
        if node.level:
            pkg = name.split(".") if is_pkg else name.split(".")[:-1]
            if node.level - 1 > len(pkg) - 1:
                raise AssertionError(f"{name}: relative import beyond the package, line "
                                     f"{node.lineno}")
            base = pkg[:len(pkg) - (node.level - 1)]
            if node.module:
                base += node.module.split(".")
            base = ".".join(base)
        else:
            base = node.module or ""
        mods = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base
                for a in node.names]
    out = []
    for m in mods:
        if m.split(".")[0] != top:
            continue
        # ``import gridjax.a.b`` of an unknown b, or ``from .nope import x``
        assert m in known, f"{name} line {node.lineno}: imports unknown module {m}"
        if m not in out:
            out.append(m)
    return out


def scan(root: Path):
    """(files, edges): edges is a list of (importer, imported, line), every
    import node of every file (function level included), self-imports dropped."""
    files = module_files(root)
    edges = []
    for name, path in files.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        is_pkg = path.name == "__init__.py"
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                for target in _targets(node, name, is_pkg, files):
                    if target != name:
                        edges.append((name, target, node.lineno))
    return files, edges


def upward_imports(root: Path, files, edges, layers) -> list[str]:
    out = []
    for src, dst, line in edges:
        if layers[dst] > layers[src]:
            out.append(f"{files[src].relative_to(root.parent).as_posix()}:{line}: {src} "
                       f"(layer {layers[src]}) imports {dst} (layer {layers[dst]})")
    return out


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One cycle [a, b, ..., a] per strongly connected component of size > 1."""
    index, low, stack, on, sccs = {}, {}, [], set(), []

    def connect(v):                       # Tarjan; the graphs here are tiny
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                sccs.append(set(comp))

    for v in sorted(graph):
        if v not in index:
            connect(v)
    out = []
    for comp in sccs:                     # shortest cycle through the smallest name
        start = min(comp)
        prev, todo = {start: None}, [start]
        while todo:
            v = todo.pop(0)
            for w in sorted(graph[v] & comp):
                if w == start:
                    path = [v]
                    while prev[path[-1]] is not None:
                        path.append(prev[path[-1]])
                    out.append([start, *reversed(path[:-1]), start] if v != start
                               else [start, start])
                    todo = []
                    break
                if w not in prev:
                    prev[w] = v
                    todo.append(w)
    return out


def _unit(name: str) -> str:
    """gridjax.solvers.drive -> gridjax.solvers; gridjax -> gridjax."""
    return ".".join(name.split(".")[:2])


def import_cycles(edges) -> list[list[str]]:
    units, fine = {}, {}
    for src, dst, _ in edges:
        units.setdefault(_unit(src), set())
        units.setdefault(_unit(dst), set())
        if _unit(src) != _unit(dst):
            units[_unit(src)].add(_unit(dst))
        fine.setdefault(src, set())
        fine.setdefault(dst, set())
        fine[src].add(dst)      # a submodule importing its own package is a cycle too
    # a cycle of modules of several units is already one of the units
    return _cycles(units) + [c for c in _cycles(fine) if len({_unit(m) for m in c}) == 1]


# ---------------------------------------------------------------------------
# the tests
# ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def graph():
    return scan(PACKAGE)


def test_every_module_has_a_layer(graph):
    files, _ = graph
    missing = sorted(set(files) - set(LAYERS))
    assert not missing, (f"modules without a layer: {missing}; add them to LAYERS in "
                         "tests/test_layers.py (and to the layer list in DEVELOPERS.md)")
    stale = sorted(set(LAYERS) - set(files))
    assert not stale, f"LAYERS names modules that do not exist: {stale}"


def test_no_upward_imports(graph):
    files, edges = graph
    bad = upward_imports(PACKAGE, files,
                         [e for e in edges if e[0] in LAYERS and e[1] in LAYERS], LAYERS)
    assert not bad, "imports of a higher layer:\n" + "\n".join(bad)


def test_no_import_cycles(graph):
    _, edges = graph
    cycles = import_cycles(edges)
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)


def test_error_classes_live_in_errors(graph):
    """Every public exception/warning class is defined in gridjax/errors.py (other
    modules re-export it under its old name)."""
    files, _ = graph
    # cli.py is edited elsewhere at the moment; its two errors are still to move
    pending = set()
    bad = []
    for name, path in files.items():
        if name == "gridjax.errors":
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if not isinstance(node, ast.ClassDef) or node.name.startswith("_"):
                continue                  # private control-flow exceptions may stay
            bases = [b.attr if isinstance(b, ast.Attribute) else getattr(b, "id", "")
                     for b in node.bases]
            if any(n.endswith(("Error", "Warning", "Exception")) for n in [node.name, *bases]) \
                    and (name, node.name) not in pending:
                bad.append(f"{path.name}:{node.lineno}: {node.name}")
    assert not bad, "error classes outside gridjax/errors.py:\n" + "\n".join(bad)


def test_checker_catches_violations(tmp_path):
    """The scanner on a synthetic package: an upward import inside a function, a
    cycle through a package, and a submodule -> own-package import (a cycle)."""
    pkg = tmp_path / "gridjax"
    (pkg / "sub").mkdir(parents=True)
    src = {
        "__init__.py": "from . import low, high, sub\n",
        "low.py": "from __future__ import annotations\nimport os\n"
                  "def f():\n    from .high import g\n",
        "high.py": "from .low import f\nfrom .sub import name_in_init\n",
        "sub/__init__.py": "from .a import x\nname_in_init = 1\n",
        "sub/a.py": "def x():\n    from . import name_in_init\n    from .b import y\n",
        "sub/b.py": "import gridjax.sub.a\n",
        "loop1.py": "from . import loop2\n",
        "loop2.py": "from .loop1 import z\n",
    }
    for rel, text in src.items():
        (pkg / rel).write_text(text)
    files, edges = scan(pkg)
    pairs = {(s, d) for s, d, _ in edges}
    assert ("gridjax.low", "gridjax.high") in pairs
    assert ("gridjax.high", "gridjax.sub") in pairs            # a name, not a submodule
    assert ("gridjax.sub.a", "gridjax.sub") in pairs
    assert ("gridjax.sub.b", "gridjax.sub.a") in pairs
    layers = {m: 0 for m in files} | {"gridjax.high": 1, "gridjax": 2}
    bad = upward_imports(pkg, files, edges, layers)
    assert len(bad) == 1 and bad[0].startswith("gridjax/low.py:4: gridjax.low (layer 0) imports "
                                               "gridjax.high (layer 1)"), bad
    cycles = import_cycles(edges)
    assert ["gridjax.high", "gridjax.low", "gridjax.high"] in cycles
    assert ["gridjax.loop1", "gridjax.loop2", "gridjax.loop1"] in cycles
    # sub/a.py takes a name from sub/__init__, which imports a: a cycle (reported
    # as the shortest one through the smallest name of the strongly connected set)
    assert ["gridjax.sub", "gridjax.sub.a", "gridjax.sub"] in cycles
    assert len(cycles) == 3, cycles


def test_import_is_lazy_quiet_and_float64():
    """``import gridjax`` imports no JAX (the CLI's --help stays fast) and warns
    nothing; the first attribute loads the library without jaxopt (an optional,
    archived backend imported only by solver='lbfgs'); float64 holds for JAX
    imported after gridjax."""
    import subprocess
    import sys
    code = "\n".join([
        "import sys, gridjax",
        "assert 'jax' not in sys.modules",
        "import jax.numpy as jnp",
        "assert jnp.ones(2).dtype == jnp.float64",
        "m = gridjax.QuadMesh.structured([[[0., 0.], [0., 1.]], [[1., 0.], [1., 1.]]])",
        "assert 'jaxopt' not in sys.modules, 'jaxopt imported'",
        "assert 'lbfgs' in gridjax.solvers.names()",
        "from gridjax import optimize, GridError, adapt",
        "assert callable(optimize) and callable(adapt) and 'adapt' in dir(gridjax)",
    ])
    p = subprocess.run([sys.executable, "-W", "error", "-c", code], capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert p.stderr == ""


@pytest.mark.parametrize("code", [
    "import gridjax.solvers.block_jacobi",              # a deep module first
    "from gridjax.cells import simplices; import gridjax as gj; gj.QuadMesh",
    "import gridjax.functionals as F; F.orthogonalize; F.orthogonal.orthogonalize",
    "import gridjax.boundary as b; b.nearly_conformal",
    "import gridjax.adapt; import gridjax as gj; assert callable(gj.adapt)",
    # a failing load raises (and is tried again), never a silent half-loaded package
    "import gridjax as gj\ngj._import_all = lambda: 1 / 0\ntry:\n    gj.QuadMesh\n"
    "except ZeroDivisionError:\n    pass\nelse:\n    raise SystemExit('swallowed')\n"
    "assert not gj._loaded",
])
def test_any_submodule_imports_first(code):
    import subprocess
    import sys
    p = subprocess.run([sys.executable, "-W", "error", "-c", code], capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == 0, p.stderr
