"""Host equations on curvilinear quadrilateral grids: the finite element methods of
chapter 11 and the error measures of chapter 12 of Ivanenko's lectures.

Problem (11.1)::

    -d/dy(p du/dx) + d/dx(p du/dy) - div(r grad u) = f   in Omega,   u = g on Gamma

solved by the standard (11.4) or the upstream (11.11) finite element scheme on
bilinear isoparametric elements.  The package holds one idea a module:

* :mod:`gridjax.fem.assembly` -- chapter 11: the checks of the mesh, points and
  coefficients, the sparsity pattern of a quad mesh, A (11.5), B (11.6),
  C (11.8)-(11.12) and the load (11.7), the Dirichlet reduction,
  :class:`FEMSystem`, :func:`assemble_system` (old name ``assemble``) and
  :func:`solve`;
* :mod:`gridjax.fem.sparse` -- :func:`sparse_solve`, the differentiable sparse
  solve (:func:`jax.lax.custom_linear_solve` over SciPy's ``splu``);
* :mod:`gridjax.fem.measures` -- chapter 12: :func:`chapter12_errors` (E0-E3),
  :func:`integral_errors` and the test problem (12.1)/(12.2), :func:`problem_12`;
* :mod:`gridjax.fem.reference` -- the reference cell of 11.1: bilinear shape
  functions, :data:`QUADRATURES`, :data:`B_LOCAL`, Jacobian and physical gradients;
* :mod:`gridjax.fem.pointwise` -- point location on a quad grid (the bilinear map
  inverted), :func:`evaluate` and :func:`gradient_at` of a nodal field anywhere:
  comparing solutions on different grids.

Every name is available as ``gridjax.fem.<name>``.
"""
from ..errors import (FEMParameterError, FoldedMeshError, GridError,  # noqa: F401
                      NonConvexCellError, NonFiniteError, ShapeError)
from .assembly import (SCHEMES, FEMSystem, _assembly_inputs, _prepare,  # noqa: F401
                       assemble, assemble_system, solve)
from .pointwise import Location, evaluate, gradient_at, locate
from .measures import Problem12, chapter12_errors, integral_errors, problem_12
from .reference import B_LOCAL, QUADRATURES, _shape  # noqa: F401
from .sparse import sparse_solve

__all__ = ["assemble_system", "assemble", "solve", "sparse_solve", "FEMSystem",
           "chapter12_errors", "integral_errors", "problem_12", "Problem12",
           "NonConvexCellError", "FEMParameterError", "SCHEMES", "QUADRATURES", "B_LOCAL",
           "locate", "evaluate", "gradient_at", "Location"]
