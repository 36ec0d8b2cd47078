"""Grids on parametric surfaces and curves (chapter 6).

* :mod:`~gridjax.surfaces.surface`: :class:`Surface`, :class:`Curve` -- the map
  r and its metric g^{ru} (6.2, 6.3) by autodiff;
* :mod:`~gridjax.surfaces.metric`: g^{ru} as a metric provider of the planar
  functionals (exact or the book's nodal formulas of 6.2.4);
* :mod:`~gridjax.surfaces.mesh`: :class:`SurfaceMesh` -- a grid in the
  parameter plane plus its surface;
* :mod:`~gridjax.surfaces.catalogue`: ready-made surfaces and curves, start grids;
* :mod:`~gridjax.surfaces.interpolate`: surfaces from tabulated data (a height
  field z(x, y), a structured patch of points) by bicubic splines;
* :mod:`~gridjax.surfaces.curves`: the chord functionals and the example of 6.4;
* :mod:`~gridjax.surfaces.fd`: the finite-difference surface generator of 6.1
  (the baseline, which can fold).

``gj.functionals.harmonic()`` on a SurfaceMesh is the surface functional
(6.8); ``gj.optimize``, ``gj.untangle``, ``gj.adapt`` and the checks of
discrete positivity work on it in the parameter plane.
"""
from __future__ import annotations

from .mesh import CurveMesh, SurfaceMesh, SurfaceQuadMesh, SurfaceTriMesh  # noqa: F401
from .surface import Curve, Surface  # noqa: F401
from .catalogue import (arc_length_nodes, bump, curvature_nodes, cylinder, ellipse, graph_curve,  # noqa: F401
                        octant_grid, on, plane, saddle, semicircle, sphere_octant,
                        structured, torus)
from .interpolate import bicubic_spline, height_field, tabulated  # noqa: F401,E402
from . import curves, fd  # noqa: F401,E402
