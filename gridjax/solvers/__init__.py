"""Solvers behind one call: ``gj.optimize(mesh, functional, solver=...)``.

Every solver keeps each accepted iterate unfolded (barrier step halving) and
never modifies its input mesh.  ``gj.untangle`` first unfolds a folded grid by
the regularisation of 4.5 (then, if that stalls, by Garanzha-Kaporin's
smooth regularisation) and finishes with the barrier stage.
"""
from __future__ import annotations

from ..errors import FoldedMeshError  # noqa: F401
from . import adjoint  # noqa: F401
from .api import _SOLVERS, _TRACED, names, optimize  # noqa: F401
from .block_jacobi import COLUMNS  # noqa: F401
from .result import OptimizeResult  # noqa: F401
from .untangle import untangle  # noqa: F401

__all__ = ["optimize", "untangle", "names", "OptimizeResult", "COLUMNS",
           "FoldedMeshError"]
