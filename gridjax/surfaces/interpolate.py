"""Surfaces given by tabulated data: a bicubic spline in JAX (chapter 6).

Chapter 6 of Ivanenko's book treats a surface through its parametrisation: in
6.2.1 "the functions x(u,v), y(u,v), z(u,v) ... are assumed known".  In
practice they are often only tabulated -- terrain or lake-bed heights on a
survey grid, or the nodes r_ij of a structured patch from a CAD export.  This
module turns such tables into a :class:`~gridjax.surfaces.surface.Surface`
whose r is smooth enough for the metric g = r_u^T r_u of 6.2 (and the normal
of 6.3) to come from autodiff:

* :func:`bicubic_spline` -- the tensor-product cubic spline interpolant of data
  on a rectangular grid, non-uniform axes allowed.  A *spline* (C^2), not a
  C^1 Hermite patchwork, because the curvature term of 6.3 differentiates the
  normal, i.e. second derivatives of r: they must not jump across cells.
  End conditions: **not-a-knot** by default (the third derivative is also
  continuous at the second and last-but-one knots; reproduces cubics exactly,
  error O(h^4) up to the boundary, the same interpolant as
  ``scipy.interpolate.RectBivariateSpline(kx=3, ky=3, s=0)``), or
  ``end="natural"`` (zero second derivative at the ends; only O(h^2) near them).
* :func:`height_field` -- r(u, v) = (u, v, h(u, v)).
* :func:`tabulated` -- r(u, v) interpolated componentwise from points r_ij.

The setup is numpy: per axis a banded solve (``scipy.linalg.solve_banded``
when scipy is importable, a dense ``numpy.linalg.solve`` otherwise) gives the
(n, n) matrix S mapping values to the knots' second derivatives M = S y.  The
coefficients are then S and local differences applied to the data -- linear in
the data, and done in ``jax.numpy`` when the data are traced, so ``jax.grad``
with respect to tabulated heights works (e.g. ``height_field(x, y, z)`` inside
the differentiated function, or ``surface.replace(params=bicubic_spline(x, y,
z))``).  Evaluation is pure ``jax.numpy``, vectorised over the query points:
cell lookup by ``jnp.searchsorted``, clipped so that points slightly outside
the table extrapolate with the edge cell's polynomial, then Horner in the
local coordinates.  Memory: S is dense, n^2 per axis; the coefficient table is
16 (nx - 1)(ny - 1) q numbers.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import NonFiniteError, ShapeError, choice_arg, real_array
from .surface import Surface

#: the end conditions of :func:`bicubic_spline`
END_CONDITIONS = ("not-a-knot", "natural")
#: the fewest knots per axis each end condition needs
MIN_POINTS = {"not-a-knot": 4, "natural": 2}


# -- the 1D operator ------------------------------------------------------------
def _second_derivative_operator(h, end):
    """The (n, n) matrix S with M = S y: the knots' second derivatives of the cubic
    spline through values y on knots with spacings h (n - 1,)."""
    n = h.size + 1
    A = np.zeros((n, n))
    B = np.zeros((n, n))
    i = np.arange(1, n - 1)
    # continuity of the first derivative at the interior knots (the moment equations)
    A[i, i - 1], A[i, i], A[i, i + 1] = h[i - 1], 2.0 * (h[i - 1] + h[i]), h[i]
    B[i, i - 1], B[i, i], B[i, i + 1] = 6.0 / h[i - 1], -6.0 / h[i - 1] - 6.0 / h[i], 6.0 / h[i]
    if end == "natural":
        A[0, 0] = A[n - 1, n - 1] = 1.0
    else:   # not-a-knot: the third derivative (M_{i+1} - M_i) / h_i continuous at x_1, x_{n-2}
        A[0, :3] = h[1], -(h[0] + h[1]), h[0]
        A[n - 1, n - 3:] = h[n - 2], -(h[n - 3] + h[n - 2]), h[n - 3]
    try:   # optional (imported here: scipy costs import time nobody else pays)
        from scipy.linalg import solve_banded
    except ImportError:   # pragma: no cover - depends on the environment
        return np.linalg.solve(A, B)
    ab = np.zeros((5, n))   # the (2, 2) band of A in LAPACK's layout
    for k in range(-2, 3):
        d = np.diagonal(A, k)
        ab[2 - k, max(k, 0):max(k, 0) + d.size] = d
    return solve_banded((2, 2), ab, B)


def _coefficients_along(S, h, y, xp):
    """Local power-basis coefficients along the first axis of y (n, ...):
    (n - 1, 4, ...) with y(x) = sum_a c_a (x - x_i)^a on cell i."""
    M = xp.tensordot(S, y, axes=1)
    hh = h.reshape((-1,) + (1,) * (y.ndim - 1))
    c1 = (y[1:] - y[:-1]) / hh - hh * (2.0 * M[:-1] + M[1:]) / 6.0
    c3 = (M[1:] - M[:-1]) / (6.0 * hh)
    return xp.stack([y[:-1], c1, 0.5 * M[:-1], c3], axis=1)


# -- the spline -------------------------------------------------------------------
@jax.tree_util.register_pytree_node_class
class BicubicSpline:
    """A tensor-product cubic spline on a rectangular grid (build it with
    :func:`bicubic_spline`).  A JAX pytree with leaves ``x`` (nx,), ``y`` (ny,) (numpy
    arrays as built) and ``coef`` (nx - 1, ny - 1, 4, 4, q): the power-basis
    coefficients of each cell in the local coordinates (u - x_i, v - y_j).
    ``coef`` is the differentiable part; the axes are leaves only so that a new
    table of the same shape does not recompile -- their cotangent is zero
    (``stop_gradient``), since moving a knot with the coefficients fixed is not
    moving the knot of an interpolant.
    """

    def __init__(self, x, y, coef, scalar=False):
        self.x, self.y, self.coef, self.scalar = x, y, coef, bool(scalar)

    def tree_flatten(self):
        return (self.x, self.y, self.coef), self.scalar

    @classmethod
    def tree_unflatten(cls, scalar, leaves):
        return cls(*leaves, scalar=scalar)

    @property
    def shape(self):
        """(nx, ny) of the table."""
        return (self.x.shape[0], self.y.shape[0])

    @property
    def rectangle(self):
        """((x0, x1), (y0, y1)) of the table (needs concrete axes)."""
        x, y = np.asarray(self.x), np.asarray(self.y)
        return _rectangle(x, y)

    def __call__(self, pts):
        """Values at points (..., 2): (...,) for a scalar table, else (..., q)."""
        pts = jnp.asarray(pts, jnp.float64)
        if pts.shape[-1:] != (2,):
            raise ShapeError(f"query points must have shape (..., 2), got {pts.shape}")
        x = jax.lax.stop_gradient(jnp.asarray(self.x, jnp.float64))
        y = jax.lax.stop_gradient(jnp.asarray(self.y, jnp.float64))
        u, v = pts[..., 0], pts[..., 1]
        i = jnp.clip(jnp.searchsorted(x, u, side="right") - 1, 0, x.shape[0] - 2)
        j = jnp.clip(jnp.searchsorted(y, v, side="right") - 1, 0, y.shape[0] - 2)
        s, t = (u - x[i])[..., None], (v - y[j])[..., None]
        c = self.coef[i, j]   # (..., 4, 4, q)
        p = [c[..., a, 0, :] + t * (c[..., a, 1, :] + t * (c[..., a, 2, :] + t * c[..., a, 3, :]))
             for a in range(4)]
        out = p[0] + s * (p[1] + s * (p[2] + s * p[3]))
        return out[..., 0] if self.scalar else out

    def __repr__(self):
        return f"BicubicSpline(shape={self.shape}, q={self.coef.shape[-1]})"


def _rectangle(x, y):
    return ((float(x[0]), float(x[-1])), (float(y[0]), float(y[-1])))


def _is_traced(a):
    return isinstance(a, jax.core.Tracer)


def _check_axis(a, name, end):
    """A concrete, finite, strictly increasing axis with enough knots: (n,) float64."""
    if _is_traced(a):
        raise ShapeError(f"axis {name} must be concrete (the knots are not "
                         f"differentiable; trace the values instead)")
    a = real_array(f"axis {name}", a)
    if a.ndim != 1:
        raise ShapeError(f"axis {name} must be one-dimensional, got shape {a.shape}")
    need = MIN_POINTS[end]
    if a.size < need:
        raise ShapeError(f"axis {name} has {a.size} points; a {end} cubic spline "
                         f"needs at least {need} per axis")
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        raise NonFiniteError(f"axis {name}[{bad[0]}] is {float(a[bad[0]])} (NaN or inf)")
    down = np.flatnonzero(np.diff(a) <= 0)
    if down.size:
        k = down[0]
        raise ShapeError(f"axis {name} must be strictly increasing: {name}[{k + 1}] = "
                         f"{float(a[k + 1])!r} <= {name}[{k}] = {float(a[k])!r}")
    return a


def _check_values(values, n, name):
    """Values (nx, ny) or (nx, ny, q); finite when concrete."""
    if not _is_traced(values):
        values = real_array("values", values)
    if values.ndim not in (2, 3) or tuple(values.shape[:2]) != n or (
            values.ndim == 3 and values.shape[2] == 0):
        raise ShapeError(f"{name} must have shape ({n[0]}, {n[1]}) or ({n[0]}, {n[1]}, q) "
                         f"to match the axes, got {tuple(values.shape)}")
    if not _is_traced(values):
        bad = np.argwhere(~np.isfinite(values))
        if bad.size:
            idx = tuple(int(k) for k in bad[0])
            raise NonFiniteError(f"{name}{list(idx)} is {float(values[idx])} (NaN or inf)")
    return values


def bicubic_spline(x, y, values, *, end="not-a-knot") -> BicubicSpline:
    """The bicubic (tensor-product cubic) spline interpolant of a table.

    x (nx,), y (ny,):  strictly increasing axes, possibly non-uniform (concrete
                       arrays); at least 4 points each for not-a-knot, 2 for natural
    values:            (nx, ny), or (nx, ny, q) for q components; may be traced
                       (the coefficients are linear in them, so jax.grad flows)
    end:               "not-a-knot" (default; = RectBivariateSpline(kx=3, ky=3, s=0))
                       or "natural"

    Returns a :class:`BicubicSpline`; call it on points (..., 2).  C^2 across cell
    boundaries; points outside the table use the edge cell's polynomial.
    """
    return _fit(x, y, values, end, ("x", "y", "values"))


def _fit(x, y, values, end, names):
    """:func:`bicubic_spline`, with the names its error messages use."""
    choice_arg("end", end, END_CONDITIONS, error=ShapeError)
    x, y = _check_axis(x, names[0], end), _check_axis(y, names[1], end)
    values = _check_values(values, (x.size, y.size), names[2])
    scalar = values.ndim == 2
    xp = jnp if _is_traced(values) else np
    z = values[..., None] if scalar else values
    hx, hy = np.diff(x), np.diff(y)
    cx = _coefficients_along(_second_derivative_operator(hx, end), hx, z, xp)
    # (nx-1, 4, ny, q) -> (ny, nx-1, 4, q) -> (ny-1, 4, nx-1, 4, q) -> (nx-1, ny-1, 4, 4, q)
    cxy = _coefficients_along(_second_derivative_operator(hy, end), hy,
                              xp.transpose(cx, (2, 0, 1, 3)), xp)
    coef = jnp.asarray(xp.transpose(cxy, (2, 0, 3, 1, 4)), jnp.float64)
    # the knots stay numpy (concrete even when the values are traced: the rectangle
    # of a Surface built under jit needs them)
    return BicubicSpline(x, y, coef, scalar=scalar)


# -- surfaces ---------------------------------------------------------------------
# module-level r's: a Surface hashes r by identity, so every table of one shape
# (and one rectangle) shares the compiled programs
def _height_r(uv, spline):
    return jnp.concatenate([uv, spline(uv)[..., None]], axis=-1)


def _patch_r(uv, spline):
    return spline(uv)


def height_field(x, y, z, *, end="not-a-knot", name="height field") -> Surface:
    """The graph r(u, v) = (u, v, h(u, v)) of tabulated heights (terrain, lake beds).

    x (nx,), y (ny,): the table's axes (strictly increasing, non-uniform allowed);
    z (nx, ny): heights z[i, j] = h(x[i], y[j]); may be traced (jax.grad through
    the heights).  h is :func:`bicubic_spline` of z.  The Surface's ``params`` is
    that spline (a pytree) and its ``uv`` the table's rectangle.
    """
    if not _is_traced(z):
        z = real_array("z", z)
    if z.ndim != 2:
        raise ShapeError(f"heights z must have shape (nx, ny), got {tuple(z.shape)}")
    spline = _fit(x, y, z, end, ("x", "y", "z"))
    return Surface(_height_r, params=spline, name=name, uv=_rectangle(spline.x, spline.y))


def tabulated(points, *, u=None, v=None, end="not-a-knot",
              name="tabulated patch") -> Surface:
    """A structured patch r(u, v) through tabulated points r_ij = r(u_i, v_j).

    points (ni, nj, k), k >= 3 (the first three are the point in space, as for any
    :class:`Surface`); may be traced.  u (ni,), v (nj,): the parameter axes
    (default linspace(0, 1, ni) and linspace(0, 1, nj)).  Each component is
    interpolated by the same :func:`bicubic_spline`; ``uv`` is the parameter
    rectangle.
    """
    if not _is_traced(points):
        points = real_array("points", points)
    if points.ndim != 3 or points.shape[2] < 3:
        raise ShapeError(f"points must have shape (ni, nj, k) with k >= 3, "
                         f"got {tuple(points.shape)}")
    ni, nj = points.shape[:2]
    u = np.linspace(0.0, 1.0, ni) if u is None else u
    v = np.linspace(0.0, 1.0, nj) if v is None else v
    spline = _fit(u, v, points, end, ("u", "v", "points"))
    return Surface(_patch_r, params=spline, name=name, uv=_rectangle(spline.x, spline.y))
