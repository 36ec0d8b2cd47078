"""Parametric surfaces and curves: the map r of chapter 6 and its metric.

A :class:`Surface` is a map r: (u, v) -> R^k (k = 3 for a surface in space,
6.2; the book's k = 3 + p appends control components, 6.2.1) given as a JAX
callable ``r(uv)`` or ``r(uv, params)`` acting on the last axis: (..., 2) ->
(..., k).  A :class:`Curve` is the same with one parameter: (..., 1) -> (..., k).

The metric of the parametrisation, g^{ru}_{ab} = r_a . r_b (6.2), comes from
autodiff of r (``jax.jacfwd``) instead of the book's nodal difference formulas
(6.2.4), and the curvature term of 6.3 -- the surface lifted to R^6 as
(x, y, z, c n_x, c n_y, c n_z) with the unit normal n, or a plane curve to R^4
as (x, y, c n_x, c n_y) -- adds c^2 n_a . n_b with n differentiated by
autodiff as well (``curvature=c``; the book's factor is c = 1, any c >= 0
weighs it).

A Surface is a JAX pytree: ``params`` and ``curvature`` are leaves (data: new
values do not recompile, and ``jax.grad`` differentiates through them, e.g. a
grid quantity with respect to the height of a bump); ``r`` and the name are
static (hashed by identity).
"""
from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import NonFiniteError, OptionError, ShapeError, choice_arg, real_arg, real_array
from ..mesh import is_traced

#: how the metric of r enters the functional (see :class:`Surface`)
SURFACE_METRICS = ("exact", "nodal")


@dataclass(frozen=True, eq=False)
class Surface:
    """A parametric surface r(u, v) in R^k (6.2, 6.3).

    r:          JAX callable ``r(uv)`` (or ``r(uv, params)``): (..., 2) -> (..., k),
                k >= 3 (the first three components are the point in space)
    params:     parameters of r (a pytree of arrays, finite; differentiable)
    curvature:  the factor c of the curvature term c^2 n_a . n_b of 6.3, a finite
                number >= 0, or None (off; a number -- even 0 -- is data: changing
                it does not recompile)
    metric:     "exact" -- g^{ru} from autodiff of r at the moving corner node
                (the functional is one fixed function of the grid: Newton and
                the adjoint see the metric's derivatives); "nodal" -- the book's
                6.2.3 algorithm: r evaluated at the nodes, its derivatives by the
                corner-triangle formula of 6.2.4, the metric frozen during a step
    name:       a label
    uv:         the parameter rectangle ((u0, u1), (v0, v1)) the surface is
                meant on, finite with u0 < u1, v0 < v1 (used by
                :func:`gridjax.surfaces.structured` by default), or None; a
                Curve's interval ((t0, t1),)
    """

    r: Callable
    params: Any = None
    curvature: Any = None
    metric: str = "exact"
    name: str = "surface"
    uv: Any = None

    #: number of parameters (2 for a surface, 1 for a curve)
    param_dim = 2

    def __post_init__(self):
        if not callable(self.r):
            raise ShapeError(f"a Surface needs a callable r(uv), got {type(self.r).__name__}")
        choice_arg("metric", self.metric, SURFACE_METRICS, error=ShapeError)
        if self.curvature is not None:
            real_arg("curvature", self.curvature, nonneg=True)
        if self.uv is not None:
            _check_uv(self.uv, self.param_dim)
        _check_params(self.params)

    # -- evaluation --------------------------------------------------------
    def __call__(self, uv):
        """Points r(uv): (..., d) -> (..., k)."""
        if not is_traced(uv):
            real_array("parameters", uv)            # strings, complex: refused
        uv = jnp.asarray(uv, jnp.float64)
        if uv.shape[-1:] != (self.param_dim,):
            raise ShapeError(f"parameters must have shape (..., {self.param_dim}), got "
                             f"{uv.shape}")
        out = self.r(uv) if self.params is None else self.r(uv, self.params)
        return jnp.asarray(out, jnp.float64)

    def point(self, p):
        """r at one parameter point p (d,) -> (k,)."""
        return self(p)

    @property
    def k(self) -> int:
        """Dimension of the space the surface lies in."""
        out = jax.eval_shape(self.point, jax.ShapeDtypeStruct((self.param_dim,), np.float64))
        return int(out.shape[-1])

    def xyz(self, uv):
        """The points in space (the first three components; a plane curve's two): (..., 3)."""
        return self(uv)[..., :3]

    def tangents(self, uv):
        """r_u, r_v as the columns of (..., k, d): autodiff of r."""
        return _pointwise(jax.jacfwd(self.point), uv, self.param_dim)

    def normal(self, uv):
        """Unit normal (..., 3) of a surface, n = r_u x r_v / |r_u x r_v| (6.3)."""
        return _pointwise(self._normal, uv, self.param_dim)

    def _normal(self, p):
        t = jax.jacfwd(self.point)(p)[:3]
        n = jnp.cross(t[:, 0], t[:, 1])
        return n / jnp.sqrt(jnp.sum(n * n))

    def _metric_point(self, p):
        """g^{ru} at one point (d, d): r_a . r_b (+ c^2 n_a . n_b, 6.3)."""
        t = jax.jacfwd(self.point)(p)
        g = t.T @ t
        if _curvature_on(self.curvature):
            tn = jax.jacfwd(self._normal)(p)
            g = g + self.curvature ** 2 * (tn.T @ tn)
        return g

    def metric_tensor(self, uv):
        """g^{ru} (..., d, d) at parameter points (..., d): the metric of (6.2)/(6.3)."""
        return _pointwise(self._metric_point, uv, self.param_dim)

    def replace(self, **changes) -> "Surface":
        """A copy with some fields changed (``params``, ``curvature``, ``metric``, or
        any other field: ``r``, ``name``, ``uv``), checked as by the constructor;
        an unknown field is an :class:`~gridjax.errors.OptionError`."""
        known = [f.name for f in fields(self)]
        unknown = [k for k in changes if k not in known]
        if unknown:
            raise OptionError(f"{type(self).__name__}.replace got the unknown field "
                              f"{unknown[0]!r}; the fields are {', '.join(known)}")
        return replace(self, **changes)

    def __repr__(self):
        return f"{type(self).__name__}({self.name!r})"


@dataclass(frozen=True, eq=False)
class Curve(Surface):
    """A parametric curve r(t) in R^k, k >= 2: ``r(t)`` maps (..., 1) -> (..., k).

    Its metric is |r_t|^2 (+ c^2 |T_t|^2 with the unit tangent T = r_t / |r_t|:
    for a plane curve T_t = n_t, the normal (-y_s, x_s) of 6.3 turned by 90
    degrees, so |r_t|^2 (1 + c^2 K^2) with K the curvature -- and the same
    formula serves space curves).
    """

    name: str = "curve"
    param_dim = 1

    def _normal(self, p):
        t = jax.jacfwd(self.point)(p)[:, 0]
        return t / jnp.sqrt(jnp.sum(t * t))

    def xyz(self, t):
        return self(t)

    def curvature_of(self, t):
        """Curvature K = |T_s| = |T_t| / |r_t| at parameters t (...,) or (..., 1)."""
        t = jnp.asarray(t, jnp.float64)
        t = t[..., None] if t.ndim == 0 or t.shape[-1] != 1 else t

        def k(p):
            rt = jax.jacfwd(self.point)(p)[:, 0]
            Tt = jax.jacfwd(self._normal)(p)[:, 0]
            return jnp.sqrt(jnp.sum(Tt * Tt) / jnp.sum(rt * rt))
        return _pointwise(k, t, 1)


def _check_uv(uv, d):
    """ShapeError unless ``uv`` is d finite intervals (lo, hi) with lo < hi."""
    form = "((t0, t1),)" if d == 1 else "((u0, u1), (v0, v1))"
    try:
        a = real_array("uv", uv)
    except (TypeError, ValueError):
        a = None
    if a is None or a.shape != (d, 2):
        raise ShapeError(f"uv must be {form}, got {uv!r}")
    if not np.isfinite(a).all() or not (a[:, 0] < a[:, 1]).all():
        raise ShapeError(f"uv must be {form} of finite numbers with lower < upper ends, "
                         f"got {uv!r}")


def _check_params(params):
    """NonFiniteError naming the first concrete numeric leaf of ``params`` with a
    NaN or inf (a NaN parameter gives NaN points); tracers pass unchecked."""
    leaves, _ = jax.tree_util.tree_flatten_with_path(params)
    for path, leaf in leaves:
        if is_traced(leaf) or not isinstance(leaf, (int, float, complex, np.generic,
                                                   np.ndarray, jax.Array)):
            continue
        a = np.asarray(leaf)
        if a.dtype.kind in "iufc" and not np.isfinite(a).all():
            raise NonFiniteError(f"params{jax.tree_util.keystr(path)} = {leaf!r} "
                                 f"is not finite")


def _curvature_on(c) -> bool:
    """Whether the curvature term is present: a static choice (None: off), so
    a new factor is new data, never a new program."""
    return c is not None


def _pointwise(fn, uv, d):
    """``fn`` of one point (d,) applied over the leading axes of uv (..., d)."""
    if not is_traced(uv):
        real_array("uv", uv)                    # strings, complex: refused
    uv = jnp.asarray(uv, jnp.float64)
    if uv.shape[-1:] != (d,):
        raise ShapeError(f"parameters must have shape (..., {d}), got {uv.shape}")
    lead = uv.shape[:-1]
    out = jax.vmap(fn)(uv.reshape(-1, d))
    return out.reshape(lead + out.shape[1:])


# -- the pytree: params and curvature are leaves, r is static ------------------
def _flatten(s):
    return (s.params, s.curvature), (type(s), s.r, s.metric, s.name, _uv_key(s.uv))


def _uv_key(uv):
    return None if uv is None else tuple(tuple(float(a) for a in side) for side in uv)


def _unflatten(aux, leaves):
    cls, r, metric, name, uv = aux
    s = object.__new__(cls)
    for k, v in (("r", r), ("params", leaves[0]), ("curvature", leaves[1]),
                 ("metric", metric), ("name", name), ("uv", uv)):
        object.__setattr__(s, k, v)
    return s


jax.tree_util.register_pytree_node(Surface, _flatten, _unflatten)
jax.tree_util.register_pytree_node(Curve, _flatten, _unflatten)
