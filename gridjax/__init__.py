"""gridjax: variational barrier grid generation and optimisation with JAX.

Importing gridjax switches JAX to float64 (``jax_enable_x64``): grids are
ill-conditioned near the barrier and single precision is not enough.

The package loads lazily: ``import gridjax`` itself imports neither JAX nor
the submodules (so ``gridjax --help`` answers at once); the first attribute
used (``gj.QuadMesh``, ``gj.optimize``, ...) loads everything.  float64 holds
from the import on: if JAX is not imported yet, ``JAX_ENABLE_X64`` is set for
it (JAX reads it when it is imported); if it is, its config is switched now.
"""
import os as _os
import sys as _sys
import types as _types

if "jax" in _sys.modules:
    _sys.modules["jax"].config.update("jax_enable_x64", True)
else:
    _os.environ["JAX_ENABLE_X64"] = "1"

__version__ = "0.1.0"

__all__ = [
    "GridError", "ConvergenceWarning", "Mesh", "LineMesh", "QuadMesh", "TriMesh", "TetMesh", "HexMesh", "MixedMesh", "SurfaceMesh", "node_number", "cell_number",
    "simplices", "corner_triangles", "hexahedra", "corner_jacobians", "min_jacobian", "is_unfolded",
    "count_folded", "folded_cells", "optimize", "untangle", "OptimizeResult", "optimal_points",
    "implicit", "quality", "oned", "adapt", "AdaptResult", "fem", "boundary",
    "assemble", "cells", "domains", "errors", "fd", "functionals", "io", "plot", "solvers",
    "conformal", "orthogonalize", "surfaces",
]

_loaded = False
#: public names that are functions although a submodule has the same name
_FUNCTION_NAMES = {"adapt"}


def _is_submodule(name):
    import importlib.util
    try:
        return importlib.util.find_spec(f"{__name__}.{name}") is not None
    except (ImportError, ValueError):
        return False


def _load():
    """Import the library (once): JAX in float64, every submodule, the names above."""
    global _loaded
    if _loaded:
        return
    _loaded = True     # first: ``from .. import x`` inside a submodule comes back here
    try:
        _import_all()
    except BaseException:
        _loaded = False
        raise


def _import_all():
    import jax

    jax.config.update("jax_enable_x64", True)
    g = globals()
    from . import (assemble, boundary, cells, conformal, domains, errors, fd, fem,  # noqa: F401
                   functionals, hexahedra, implicit, io, oned, orthogonalize, plot, quality, solvers,
                   surfaces)
    from .adapt import AdaptResult, adapt
    from .cells import (corner_jacobians, corner_triangles, count_folded, folded_cells,
                        is_unfolded, min_jacobian, simplices)
    from .errors import ConvergenceWarning, GridError
    from .implicit import optimal_points
    from .mesh import (HexMesh, LineMesh, Mesh, MixedMesh, QuadMesh, TetMesh, TriMesh, cell_number,
                       node_number)
    from .solvers import OptimizeResult, optimize, untangle
    from .surfaces import SurfaceMesh
    g.update({k: v for k, v in locals().items() if k in __all__})
    # (functionals.orthogonalize and boundary.nearly_conformal, recipes that run
    # the solvers, resolve through those packages' own __getattr__)


def __getattr__(name):
    if name.startswith("__"):
        raise AttributeError(name)
    if name not in _FUNCTION_NAMES and _is_submodule(name):
        # ``from .. import assemble`` inside a submodule being imported: import
        # just that module (loading everything here would re-enter half-imported
        # packages)
        import importlib
        return importlib.import_module(f"{__name__}.{name}")
    _load()
    if name in globals():
        return globals()[name]
    raise AttributeError(f"module 'gridjax' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))


class _Package(_types.ModuleType):
    """``import gridjax.adapt`` binds the submodule as the package attribute
    ``adapt``; the public ``gridjax.adapt`` is the function, so such a binding
    is dropped (the function then loads through __getattr__)."""

    def __setattr__(self, name, value):
        if name in _FUNCTION_NAMES and isinstance(value, _types.ModuleType):
            return
        super().__setattr__(name, value)


_sys.modules[__name__].__class__ = _Package
