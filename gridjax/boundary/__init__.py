"""Boundary node redistribution (the book's Appendix, after B. Azarenok).

A :class:`Boundary` is a list of :class:`Segment`\\ s -- ordered node ids along
one boundary curve, the end nodes (corners where segments meet) fixed -- and a
method, one of :data:`METHODS`, selected per call (``gj.optimize(...,
boundary=...)`` with the block-Jacobi solver): ``"fixed"``, ``"project"``
(the step (4.14), then back onto the curve, end of 4.5), ``"oned"`` (the 1D
functional (2.9) along each curve), ``"constrained"`` ((A.1)-(A.4)) and
``"parametric"`` ((A.5)); :mod:`gridjax.boundary.methods` describes them.
Every step keeps the barrier unless ``Boundary(..., barrier=False)``.

3D meshes (:mod:`~gridjax.boundary.surfaces3d`): :class:`Surfaces`, a list of
:class:`Face`\\ s (node ids on a :class:`Plane` or an :class:`ImplicitSurface`
G(x) = 0), with the method ``"project"``: the step (7.10) restricted to the
tangent plane, then back onto the surface; nodes on two faces slide along
their intersection, corners stay fixed.  ``boundary="project"`` on a HexMesh
derives its planar faces.  The other methods are 2D only
(:class:`~gridjax.errors.UnsupportedBoundaryError`).

Curves: :class:`Line`, :class:`Implicit` (G(x, y) = 0), :class:`Explicit`
(y = g(x) and/or x = g~(y)), :class:`Parametric` ((x(t), y(t))),
:class:`Spline` (tabulated points, a clamped, natural or periodic cubic spline
in chord length, evaluated in JAX), :class:`Circle`.

The modules of the package, lowest first:

* :mod:`~gridjax.boundary.curves`: the curves and their kernels;
* :mod:`~gridjax.boundary.projection`: per-node operations on a curve
  (projection, parameter search, local charts);
* :mod:`~gridjax.boundary.segments`: :class:`Segment`, :class:`Boundary`,
  :data:`METHODS`, segments from meshes and domains;
* :mod:`~gridjax.boundary.surfaces3d`: the 3D surfaces, :class:`Face`,
  :class:`Surfaces` and their step;
* :mod:`~gridjax.boundary.measures`: :func:`snap`, :func:`distance`,
  :func:`modulus`;
* :mod:`~gridjax.boundary.methods`: the methods inside the block-Jacobi chunk
  (:func:`init_state`, :func:`plan`) and :func:`prepare_boundary`.

Every name is also available here, as ``gridjax.boundary.<name>``.
"""
from __future__ import annotations

from ..errors import BoundaryError, GridError, ShapeError, UnknownMethodError  # noqa: F401
from .curves import (Circle, Curve, Explicit, Implicit, Line, Parametric, Spline,  # noqa: F401
                     _CircleK, _ExplicitK, _ImplicitK, _LineK, _ParamK, _SplineK)
from .measures import _snap_points, distance, modulus, snap  # noqa: F401
from .methods import (BSpec, Plan, _control_metric_c, _segment_plan,  # noqa: F401
                      compile_boundary, init_state, plan, prepare, prepare_boundary,
                      sliding_mask)
from .projection import (_NEWTON, _SAMPLES, _Chart, _chart, _closest_t, _d1,  # noqa: F401
                         _d2, _explicit_mode, _explicit_put, _grad_G, _implicit_proj,
                         _locate, _project, _wrap)
from .segments import (METHODS, Boundary, Segment, _curve_through,  # noqa: F401
                       _loop_segments, _restrict, _structured_sides, from_domain,
                       from_mesh, quarter_annulus, resolve, square)
from .surfaces3d import (METHODS3, SIDES3, Face, ImplicitSurface, Plane, Surfaces,  # noqa: F401
                         from_mesh3, resolve3)
from ..errors import UnsupportedBoundaryError  # noqa: F401

__all__ = ["Line", "Circle", "Implicit", "Explicit", "Parametric", "Spline", "Segment",
           "Boundary", "METHODS", "from_domain", "from_mesh", "square", "quarter_annulus",
           "nearly_conformal", "resolve", "distance", "Plane", "ImplicitSurface", "Face",
           "Surfaces", "METHODS3", "SIDES3", "from_mesh3"]
# ``nearly_conformal`` runs the solvers, which sit above this package: it is defined
# in gridjax/conformal.py and resolved by name on first use (``__getattr__`` at the
# end; tests/test_layers.py).


def __getattr__(name):
    # ``nearly_conformal`` is a recipe above this layer (it runs the solvers): resolved on
    # first use by name, so this package imports nothing above it
    if name == "nearly_conformal":
        import importlib
        return getattr(importlib.import_module("gridjax.conformal"), "nearly_conformal")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
