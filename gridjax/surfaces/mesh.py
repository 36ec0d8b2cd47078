"""Grids on surfaces: a planar mesh of the parameters (u, v) and the surface r.

A :class:`SurfaceMesh` is a :class:`~gridjax.QuadMesh` or
:class:`~gridjax.TriMesh` whose points are the parameters (u, v) of its nodes
(6.2.1: "the coordinates of the irregular mesh in the plane (u, v)"), plus the
:class:`~gridjax.surfaces.Surface` they parametrise.  Discrete positivity,
untangling, boundary conditions and the solvers act in the parameter plane
(the corner triangles of (u, v), 6.2.2); the energy uses the surface metric
(:mod:`gridjax.surfaces.metric`).  ``.xyz`` gives the nodes in space.

A SurfaceMesh is a JAX pytree whose leaves are the points and the surface's
parameters: ``jax.grad`` of a grid quantity with respect to, e.g., the height
of a bump goes through ``gj.optimize``.
"""
from __future__ import annotations

import jax
import numpy as np

from ..errors import ShapeError
from ..mesh import (LineMesh, QuadMesh, TriMesh, _cell_array, _flatten_mesh,
                    _unflatten_mesh, is_traced)
from .surface import Curve, Surface


class SurfaceMesh:
    """A grid on a parametric surface: ``SurfaceMesh(surface, points, cells, fixed=None)``.

    points (n, 2): the (u, v) parameters of the nodes; cells (m, 4) quads or
    (m, 3) triangles, counter-clockwise in the (u, v) plane, as for
    :class:`~gridjax.QuadMesh` / :class:`~gridjax.TriMesh` (this class picks
    the right one).  A :class:`~gridjax.surfaces.Curve` with (n, 1) points and
    (m, 2) segments gives a grid on a curve.
    """

    _pytree = True

    def __new__(cls, surface=None, points=None, cells=None, *args, **kw):
        if cls is SurfaceMesh:
            c = _cell_array(cells) if cells is not None else np.zeros((0, 4), int)
            k = c.shape[-1] if c.ndim == 2 else -1         # not (m, k): the checks name it
            if k == -1:
                raise ShapeError(f"SurfaceMesh cells must be an (m, k) integer array, got "
                                 f"shape {c.shape}")
            cls = {4: SurfaceQuadMesh, 3: SurfaceTriMesh, 2: CurveMesh}.get(k)
            if cls is None:
                raise ShapeError(f"a SurfaceMesh has quads (m, 4), triangles (m, 3) or, on "
                                 f"a curve, segments (m, 2); got cells with {k} vertices")
        return object.__new__(cls)

    def __init__(self, surface, points, cells, fixed=None, shape=None, reorient=True):
        want = Curve if isinstance(self, LineMesh) else Surface
        if not isinstance(surface, Surface) or isinstance(surface, Curve) != (want is Curve):
            raise ShapeError(f"{type(self).__name__} needs a gridjax.surfaces.{want.__name__}, "
                             f"got {type(surface).__name__}")
        object.__setattr__(self, "surface", surface)
        self._base.__init__(self, points, cells, fixed=fixed, shape=shape, reorient=reorient)

    @property
    def xyz(self):
        """The nodes on the surface: r at the parameters, first three components
        (a plane curve's two), numpy (a JAX array under a trace)."""
        out = self.surface.xyz(self.points)
        return out if is_traced(self.points, self.surface) else np.asarray(out)

    def with_points(self, points):
        return type(self)(self.surface, points, self.cells, fixed=self.fixed,
                          shape=self.shape, reorient=False)

    def with_fixed(self, fixed):
        return type(self)(self.surface, self.points, self.cells, fixed=np.asarray(fixed),
                          shape=self.shape, reorient=False)

    def with_surface(self, surface):
        """The same grid on another surface (e.g. new parameters)."""
        return type(self)(surface, self.points, self.cells, fixed=self.fixed,
                          shape=self.shape, reorient=False)

    def planar(self):
        """The parameter-plane mesh alone (a QuadMesh, TriMesh or LineMesh)."""
        return self._base(self.points, self.cells, fixed=self.fixed, shape=self.shape,
                          reorient=False)

    def __repr__(self):
        return super().__repr__().replace("(", f"({self.surface.name!r}, ", 1)


class SurfaceQuadMesh(SurfaceMesh, QuadMesh):
    """Quadrilateral grid on a surface (see :class:`SurfaceMesh`)."""

    _pytree = True
    _base = QuadMesh

    @classmethod
    def structured(cls, surface, grid, fixed=None):
        """From an (i*, j*, 2) array of parameters indexed [i-1, j-1]."""
        m = QuadMesh.structured(grid, fixed=fixed)
        return cls(surface, m.points, m.cells, fixed=m.fixed, shape=m.shape, reorient=False)


class SurfaceTriMesh(SurfaceMesh, TriMesh):
    """Triangle grid on a surface (see :class:`SurfaceMesh`)."""

    _pytree = True
    _base = TriMesh


class CurveMesh(SurfaceMesh, LineMesh):
    """A 1D grid on a curve: points (n, 1) the curve parameter t of the nodes."""

    _pytree = True
    _base = LineMesh


def _flatten(m):
    children, aux = _flatten_mesh(m)
    return (children[0], m.surface), aux


def _unflatten(cls):
    def un(aux, children):
        m = _unflatten_mesh(cls, aux, children[:1])
        object.__setattr__(m, "surface", children[1])
        return m
    return un


for _cls in (SurfaceQuadMesh, SurfaceTriMesh, CurveMesh):
    jax.tree_util.register_pytree_node(_cls, _flatten, _unflatten(_cls))
