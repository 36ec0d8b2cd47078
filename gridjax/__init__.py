"""gridjax: variational barrier grid generation and optimisation with JAX.

Importing gridjax switches JAX to float64 (``jax_enable_x64``): grids are
ill-conditioned near the barrier and single precision is not enough.
"""
import jax as _jax

_jax.config.update("jax_enable_x64", True)

from . import assemble, cells, domains, errors, fd, functionals, io, plot  # noqa: E402
from .cells import (corner_jacobians, corner_triangles, count_folded,  # noqa: E402
                    folded_cells, is_unfolded, min_jacobian, simplices)
from .errors import GridError  # noqa: E402
from .mesh import LineMesh, Mesh, MixedMesh, QuadMesh, TetMesh, TriMesh, cell_number, node_number  # noqa: E402,E501
from .solvers import OptimizeResult, optimize, untangle  # noqa: E402
from . import solvers  # noqa: E402
from . import implicit  # noqa: E402
from . import quality  # noqa: E402
from . import fem  # noqa: E402
from . import boundary  # noqa: E402
from .implicit import optimal_points  # noqa: E402
from . import oned  # noqa: E402
from .adapt import AdaptResult, adapt  # noqa: E402
from . import conformal, orthogonalize  # noqa: E402

# Recipes that run the solvers but are documented with the lower layers they
# serve: attached here, since functionals/ and boundary/ must not import the
# solvers (tests/test_layers.py).
functionals.orthogonalize = functionals.orthogonal.orthogonalize = orthogonalize.orthogonalize
boundary.nearly_conformal = conformal.nearly_conformal

__version__ = "0.1.0"

__all__ = [
    "GridError", "Mesh", "LineMesh", "QuadMesh", "TriMesh", "TetMesh", "MixedMesh", "node_number", "cell_number",
    "simplices", "corner_triangles", "corner_jacobians", "min_jacobian", "is_unfolded",
    "count_folded", "folded_cells", "optimize", "untangle", "OptimizeResult", "optimal_points",
    "implicit", "quality", "oned", "adapt", "AdaptResult", "fem", "boundary",
    "assemble", "cells", "domains", "errors", "fd", "functionals", "io", "plot", "solvers",
    "conformal", "orthogonalize",
]
