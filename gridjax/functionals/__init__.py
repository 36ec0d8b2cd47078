"""Discrete functionals: a per-simplex density plus what fills its context.

A :class:`Functional` names a density from :mod:`.densities`, the control
function(s) whose graph-surface metric is frozen at corner nodes (5.3.3), and
the target shapes (9.3)-(9.5).  It knows nothing of solvers; the assembly
(:mod:`gridjax.assemble`) turns it into energy, residual and nodal blocks.

* :func:`harmonic` -- the barrier harmonic functional (4.10)/(4.12);
* :func:`adaptive` -- adaptive-harmonic (5.18)/(5.19), f scaled by c_a;
* :func:`energy_density` -- energy density of the deformation from target
  shapes (9.3), (9.5), (10.5), optionally on the graph surface of f (9.5).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ..cells import REFERENCE, Simplices
from ..errors import ShapeError
from . import densities, metric  # noqa: F401
from .densities import energy_density as _energy_density_fn
from .densities import harmonic as _harmonic_fn


METRIC_MODES = ("frozen", "consistent")


@dataclass(frozen=True, eq=False)
class Functional:
    """A discrete functional I^h = sum_s w_s density(A_s C_s^{-1}, gbar_s).

    name:     label used in results
    density:  ``density(J, gbar, denom) -> scalar`` (pure JAX)
    control:  None, a JAX callable ``f(points) -> (n,)`` or ``(n, q)``, or nodal
              values ``(n,)`` / ``(n, q)`` (e.g. from a host solver)
    c_a:      adaptation factor(s) c_i, scalar or one per component (5.2.2, 9.5)
    scale:    scale f so f_max - f_min = bbox diagonal before c_a (9.5)
    target:   None (square corners / equilateral triangles), or target shapes:
              a Mesh of the same topology, per-cell vertex coordinates
              (m, k, d), or per-simplex reference edge matrices (S, d, d)
    metric:   "frozen" -- the book's: gbar from the nodal derivatives of 5.3.4,
              frozen during a step and recomputed after it (5.3.3); or
              "consistent" -- gbar from the exact gradient of an analytic
              (pointwise, callable) control at the moving node, so the
              functional is one fixed function of the grid and autodiff
              differentiates through the metric (true minimisation)
    """

    name: str
    density: Callable
    control: Any = None
    c_a: Any = 1.0
    scale: bool = True
    target: Any = None
    options: dict = field(default_factory=dict)
    metric: str = "frozen"

    def __post_init__(self):
        if self.metric not in METRIC_MODES:
            raise ShapeError(f"metric must be one of {METRIC_MODES}, got {self.metric!r}")
        if self.metric == "consistent" and not callable(self.control):
            raise ShapeError("metric='consistent' needs an analytic control: a JAX "
                             "callable of the points, not nodal values")

    # -- what the assembly needs -------------------------------------------
    def reference(self, mesh, simp: Simplices) -> np.ndarray:
        """Reference edge matrices C (S, d, d) of every simplex."""
        if self.target is None:
            return np.asarray(simp.reference)
        return target_references(mesh, simp, self.target)

    def control_values(self, n_nodes: int):
        """Nodal control values (n, q) when given as an array, else None."""
        if self.control is None or callable(self.control):
            return None
        f = np.asarray(self.control, dtype=np.float64)
        if f.ndim == 1:
            f = f[:, None]
        if f.ndim != 2 or f.shape[0] != n_nodes:
            raise ShapeError(f"control values must have shape ({n_nodes},) or "
                             f"({n_nodes}, q), got {np.shape(self.control)}")
        bad = ~np.isfinite(f).all(axis=1)
        if bad.any():
            raise ShapeError(f"control value at node {np.flatnonzero(bad)[0]} is not finite")
        return f

    def n_components(self, n_nodes: int, x=None) -> int:
        if self.control is None:
            return 0
        if callable(self.control):
            import jax.numpy as jnp
            out = np.shape(self.control(jnp.asarray(x)))
            return 1 if len(out) == 1 else out[1]
        return self.control_values(n_nodes).shape[1]

    def __repr__(self):
        return f"Functional({self.name!r})"


def harmonic() -> Functional:
    """The barrier harmonic functional (4.10), approximated by (4.12).

    On quads: I^h = sum_N sum_k 1/4 F_k, F_k = (|x_{k+1}-x_k|^2 +
    |x_{k-1}-x_k|^2) / J_k; on triangles the same integrand on the map from the
    equilateral reference.  Infinite barrier on the set of unfolded grids
    (Theorem 4.1).
    """
    return Functional("harmonic", _harmonic_fn)


def adaptive(control, c_a: float = 0.3, *, scale: bool = True,
             metric: str = "frozen") -> Functional:
    """Adaptive-harmonic functional (5.18), approximated by (5.19).

    The metric gbar = I + c_a^2 grad f grad f^T of the graph surface z = c_a f
    is evaluated at the corner node k of each corner triangle, from the nodal
    derivatives of 5.3.4, and frozen during a step (5.3.3).  ``control`` may be
    a callable of the points or nodal values; a (n, q) control gives the vector
    version of 9.5 with one c_i per component.  ``metric="consistent"`` uses
    the exact gradient of a callable control at the moving corner node instead
    (see :class:`Functional`).
    """
    if control is None:
        raise ShapeError("adaptive() needs a control function or nodal values")
    return Functional("adaptive", _harmonic_fn, control=control, c_a=c_a, scale=scale,
                      metric=metric)


def energy_density(target=None, *, control=None, c_a: float = 0.3,
                   scale: bool = True, metric: str = "frozen") -> Functional:
    """Energy density of grid deformation from target shapes (9.3), (9.5), (9.7).

    With square targets for quads (the default) it is one half of the harmonic
    functional (4.12) (end of 9.3); with a control function it is the two-metric
    functional of 9.5 (target metric G in the parameter plane, surface metric
    gbar in the physical plane).
    """
    return Functional("energy_density", _energy_density_fn, control=control,
                      c_a=c_a, scale=scale, target=target,
                      metric=metric if control is not None else "frozen")


def target_references(mesh, simp: Simplices, target) -> np.ndarray:
    """Reference edge matrices from a target description (see Functional)."""
    from ..mesh import Mesh
    d = simp.dim
    if isinstance(target, Mesh):
        if target.cells.shape != mesh.cells.shape or (target.cells != mesh.cells).any():
            raise ShapeError("target mesh must have the same cells as the mesh")
        verts = np.asarray(target.points)[target.cells]          # (m, k, d)
    else:
        t = np.asarray(target, dtype=np.float64)
        if t.shape == (len(simp), d, d):
            return t
        if t.shape == (d, d):
            return np.broadcast_to(t, (len(simp), d, d))
        if t.ndim == 3 and t.shape[0] == mesh.n_cells and t.shape[2] == d \
                and t.shape[1] == mesh.cells.shape[1]:
            verts = t
        else:
            raise ShapeError(
                f"target must be a Mesh, (m, k, {d}) cell vertices with m={mesh.n_cells}, "
                f"k={mesh.cells.shape[1]}, or ({len(simp)}, {d}, {d}) edge matrices; "
                f"got shape {t.shape}")
    # the simplices of cell c use local vertices in the same pattern as simp.nodes
    if mesh.cell_type == "quad":
        from ..cells import QUAD_CORNERS
        local = np.tile(QUAD_CORNERS, (mesh.n_cells, 1))
    else:
        local = np.tile(np.arange(mesh.cells.shape[1]), (mesh.n_cells, 1))
    v = verts[simp.cell[:, None], local]                          # (S, d+1, d)
    C = np.swapaxes(v[:, 1:] - v[:, :1], 1, 2)
    det = np.linalg.det(C)
    if (det <= 0).any():
        s = int(np.flatnonzero(det <= 0)[0])
        raise ShapeError(f"target shape of cell {int(simp.cell[s])} is degenerate or "
                         f"inverted (det = {det[s]:.3g})")
    return C


from . import orthogonal  # noqa: E402  (9.4: targets for orthogonality near the boundary)
from .orthogonal import boundary_orthogonal, orthogonal_targets, orthogonalize  # noqa: E402

__all__ = ["Functional", "harmonic", "adaptive", "energy_density", "densities",
           "metric", "target_references", "REFERENCE", "orthogonal",
           "boundary_orthogonal", "orthogonal_targets", "orthogonalize"]
