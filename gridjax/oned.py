"""One-dimensional grids (chapters 1, 2 and 10.1 of the book).

* :func:`equidistribute` -- the equidistribution principle of 1.2 / 10.1:
  nodes x_0 = a < ... < x_{n-1} = b with equal integrals of a user weight
  w(x) >= 0 between neighbours, i.e. x_xi w = const;
* :func:`de_boor` -- C. de Boor's iterative algorithm of 2.3: the weight
  (|u_xx^h| + eps)^(1/2) from second differences of u on the current grid,
  equidistribute, repeat (one ``lax.while_loop``);
* :func:`harmonic_grid` -- the 1D harmonic functional (2.9),
  I = int_0^1 dxi / (x_xi sqrt(1 + c_a^2 f_x^2)), the harmonic map of the unit
  interval onto the graph of c_a f, discretised and minimised with the same
  assembly as in 2D (``gj.functionals.adaptive`` on a :class:`~gridjax.LineMesh`,
  d = 1); a vector control (f_1, ..., f_q) with one factor c_i each gives the
  graph of the vector function at the end of 2.4 (:func:`with_derivative` builds
  the book's (f, f_x) with factors c_1, c_2).

The discrete functional on the grid x_0 < ... < x_N (h_i = x_{i+1} - x_i) is

    I^h = sum_i 1 / (h_i sqrt(gbar_{i+1/2})),   gbar_{i+1/2} = (gbar_i + gbar_{i+1}) / 2,
    gbar_n = 1 + sum_q c_q^2 (f_q)_x,n^2,

with the nodal derivative of 5.3.4, which in 1D is the central difference
(f_{n+1} - f_{n-1}) / (x_{n+1} - x_{n-1}) (one-sided at the ends).  It is
N^2 times the midpoint-in-xi discretisation of (2.9) (x_xi = N h_i, dxi = 1/N).

**Two different grids come from it** (``method=``):

* ``"consistent"`` -- the true minimiser of I^h(x), the metric evaluated at the
  moving nodes and differentiated through by autodiff.  Its Euler equation is
  that of (2.9), x_xi sqrt(1 + c_a^2 f_x^2) = const (2.4): equal arc length on
  the graph of c_a f.  This is the grid of Example 2.2 and of the limit
  x_xi |f_x| -> const for c_a -> oo.
* ``"frozen"`` -- the book's iteration of 5.3.3 through ``gj.optimize``: freeze
  gbar at the current grid, take a (quasi-)Newton step, recompute.  Its fixed
  point minimises sum 1/(h_i w_i) with w_i frozen, i.e. h_i ~ w_i^(-1/2):
  x_xi (1 + c_a^2 f_x^2)^(1/4) = const -- *not* the Euler equation of (2.9).

Every function takes ``f(x)`` acting pointwise on a 1D array x (m,) and
returning (m,) or (m, q), or nodal values on the uniform grid of n nodes (or a
pair (xs, fs) of samples), which are interpolated piecewise linearly.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from . import assemble as asm
from . import functionals as F
from .functionals.metric import graph_metric
from .errors import (FoldedMeshError, GridError, NonFiniteError, ParameterError, ShapeError,
                     WeightError, count_arg, flag_arg, real_arg, real_array)
from .mesh import LineMesh, is_traced
from .solvers.result import OptimizeResult


# ---------------------------------------------------------------------------
# validation
# ---------------------------------------------------------------------------
def _check_n(n, least=2, name="n (number of nodes)"):
    # at most int32 ids (a mesh) and arrays that fit in memory
    return count_arg(name, n, least, most=2 ** 31 - 1)


def _check_interval(a, b):
    a, b = (float(real_arg(f"interval end {k}", v)) for k, v in (("a", a), ("b", b)))
    if not a < b:
        raise ParameterError(f"interval needs a < b, got a = {a}, b = {b}")
    return a, b


def _check_scalar(name, v, *, positive=False, nonneg=False, scalar=False):
    if isinstance(v, (bool, np.bool_, str, bytes)) or np.asarray(v).dtype == np.bool_:
        raise ParameterError(f"parameter {name} must be a number, got {v!r}")
    arr = real_array(f"parameter {name}", v)
    if scalar and arr.ndim:
        raise ParameterError(f"parameter {name} must be one number, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise NonFiniteError(f"parameter {name} = {v!r} is not finite")
    if nonneg and (arr < 0).any():
        raise ParameterError(f"parameter {name} must be >= 0, got {v!r}")
    if positive and (arr <= 0).any():
        raise ParameterError(f"parameter {name} must be > 0, got {v!r}")
    return arr


def _check_start(start, n, a, b):
    x = _check_nodes("start", np.reshape(real_array("start", start), -1))
    if x.shape != (n,):
        raise ShapeError(f"start must have {n} nodes, got shape {np.shape(start)}")
    if not (np.isclose(x[0], a, rtol=0, atol=1e-14 * (b - a))
            and np.isclose(x[-1], b, rtol=0, atol=1e-14 * (b - a))):
        raise ShapeError(f"start must run from a = {a} to b = {b}, got {x[0]} .. {x[-1]}")
    x[0], x[-1] = a, b
    return x


def _check_nodes(name, x, least=2):
    """Grid nodes ``x`` given by a user: a 1-D array of >= ``least`` finite, strictly
    increasing reals (float64), else a GridError naming the node or cell."""
    x = real_array(name, x)
    if x.ndim != 1 or x.size < least:
        raise ShapeError(f"{name} must be a 1-D array of at least {least} nodes, got shape "
                         f"{x.shape}")
    bad = ~np.isfinite(x)
    if bad.any():
        raise NonFiniteError(f"{name} node {np.flatnonzero(bad)[0]} is not finite")
    dx = np.diff(x)
    if (dx <= 0).any():
        i = int(np.flatnonzero(dx <= 0)[0])
        raise FoldedMeshError(f"{name} is folded: cell {i} has length {dx[i]:.3g} <= 0 "
                              f"(nodes {i}, {i + 1})")
    return x


def _check_samples(x, u):
    """Nodes x and values u of :func:`second_differences` / :func:`de_boor_weight`:
    1-D, the same length >= 3 (shapes are checked inside jit too; values only
    outside it, where they are known)."""
    if not is_traced(x, u):
        x, u = real_array("x", x), real_array("u", u)
    if np.ndim(x) != 1 or np.ndim(u) != 1 or np.shape(u) != np.shape(x) or np.shape(x)[0] < 3:
        raise ShapeError(f"x and u must be 1-D of the same length >= 3, got shapes "
                         f"{np.shape(x)} and {np.shape(u)}")
    if not is_traced(x, u):
        x = _check_nodes("x", x, least=3)
        _check_values("u", u, x)
    return jnp.asarray(x, jnp.float64), jnp.asarray(u, jnp.float64)


def _check_values(name, vals, where):
    """Raise NonFiniteError naming the first non-finite sample of ``vals``."""
    v = np.asarray(vals)
    bad = ~np.isfinite(v.reshape(v.shape[0], -1)).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise NonFiniteError(f"{name} is not finite at x = {float(where[i]):.6g} "
                             f"(sample {i}, {int(bad.sum())} such samples)")


# ---------------------------------------------------------------------------
# controls and weights: callables of x (m,), or sampled data
# ---------------------------------------------------------------------------
def _interp_columns(x, xs, fs):
    """Piecewise-linear interpolation of the columns of fs (m, q) at x."""
    cols = [jnp.interp(x, xs, fs[:, j]) for j in range(fs.shape[1])]
    return cols[0] if len(cols) == 1 else jnp.stack(cols, axis=1)


def _as_function(f, n, a, b, name="f", params=None):
    """A callable of x (m,) from a callable f(x) (or f(x, params) when params
    is given), nodal values (n,) / (n, q) on the uniform grid of [a, b], or
    samples (xs, fs); returns (fn, args) with fn(x, *args) pure JAX and args a
    tuple of arrays (or None), so jit compiles once per shape and fn."""
    if callable(f):
        if params is None:
            return _call_plain(f), None
        _check_params(name, f, params)
        return _call_with(f), (params,)
    if params is not None:
        raise ShapeError(f"params= needs {name} to be a callable f(x, params)")
    if isinstance(f, tuple) and len(f) == 2:
        xs, fs = real_array(f"{name} sample abscissae", f[0]), real_array(name, f[1])
    else:
        fs = real_array(f"{name} (a callable, nodal values or samples)", f)
        xs = np.linspace(a, b, fs.shape[0]) if fs.ndim >= 1 else None
        if fs.ndim == 0 or fs.shape[0] != n:
            raise ShapeError(f"{name} as nodal values must have shape ({n},) or ({n}, q), "
                             f"got {fs.shape}; or pass samples ({name}_x, {name}_values)")
    fs2 = fs[:, None] if fs.ndim == 1 else fs
    if xs.ndim != 1 or fs2.ndim != 2 or fs2.shape[0] != xs.shape[0] or xs.shape[0] < 2:
        raise ShapeError(f"{name} samples must be xs (m,) and values (m,) or (m, q) with "
                         f"m >= 2, got {xs.shape} and {fs.shape}")
    _check_values(f"{name} sample abscissa", xs, np.arange(xs.size))
    _check_values(name, fs2, xs)
    if (np.diff(xs) <= 0).any():
        i = int(np.flatnonzero(np.diff(xs) <= 0)[0])
        raise ShapeError(f"{name} sample abscissae must increase: xs[{i}] = {xs[i]} >= "
                         f"xs[{i + 1}] = {xs[i + 1]}")
    if xs[0] > a + 1e-14 * (b - a) or xs[-1] < b - 1e-14 * (b - a):
        raise ShapeError(f"{name} samples cover [{xs[0]}, {xs[-1]}], not [a, b] = [{a}, {b}]")
    return (_interp_scalar if fs.ndim == 1 else _interp_columns), (jnp.asarray(xs),
                                                                    jnp.asarray(fs2))


def _check_params(name, f, params):
    """ShapeError unless ``f`` takes (x, params) and the concrete leaves of
    ``params`` are real numbers (they are arguments of jitted kernels)."""
    import inspect
    try:
        inspect.signature(f).bind(None, params)
    except TypeError:
        raise ShapeError(f"params= needs {name} to be a callable f(x, params); "
                         f"{getattr(f, '__name__', type(f).__name__)} does not take two "
                         f"arguments") from None
    except ValueError:                       # no signature (a builtin): called as is
        pass
    for path, leaf in jax.tree_util.tree_flatten_with_path(params)[0]:
        if not is_traced(leaf):
            real_array(f"params{jax.tree_util.keystr(path)}", leaf)


def _interp_scalar(x, xs, fs):
    return jnp.interp(x, xs, fs[:, 0])


class _call_plain:
    """Adapter fn(x, params) -> f(x) for a user callable (hashable by f)."""

    def __init__(self, f):
        self.f = f

    def __call__(self, x, *params):
        return self.f(x)

    def __hash__(self):
        return hash(self.f)

    def __eq__(self, other):
        return isinstance(other, _call_plain) and other.f is self.f


class _call_with(_call_plain):
    """Adapter fn(x, p) -> f(x, p) for a parametrised user callable."""

    def __call__(self, x, p):
        return self.f(x, p)

    def __eq__(self, other):
        return isinstance(other, _call_with) and other.f is self.f

    def __hash__(self):
        return hash((_call_with, self.f))


def _evaluate(fn, params, x):
    return fn(x) if params is None else fn(x, *params)


def with_derivative(f):
    """x -> (f(x), f_x(x)) as (m, 2): the vector function at the end of 2.4.

    ``f`` must act pointwise on x (m,); f_x comes from forward-mode autodiff.
    With factors ``c_a=(c_1, c_2)`` in :func:`harmonic_grid` the metric is
    1 + c_1^2 f_x^2 + c_2^2 f_xx^2 and the Euler equation
    x_xi sqrt(1 + c_1^2 f_x^2 + c_2^2 f_xx^2) = const (end of 2.4).
    """
    if not callable(f):
        raise ShapeError(f"with_derivative needs a callable f(x), got {type(f).__name__}")

    def vec(x):
        v, dv = jax.jvp(f, (x,), (jnp.ones_like(x),))
        return jnp.stack([v, dv], axis=1)
    return vec


# ---------------------------------------------------------------------------
# equidistribution (1.2, 10.1)
# ---------------------------------------------------------------------------
def _gl(order):
    t, w = np.polynomial.legendre.leggauss(order)
    return jnp.asarray(t), jnp.asarray(w)


def _panel_integrals(fn, params, edges, t, gw):
    """Gauss-Legendre integrals of w over each panel, and the samples used."""
    mid = 0.5 * (edges[1:] + edges[:-1])
    half = 0.5 * (edges[1:] - edges[:-1])
    pts = mid[:, None] + half[:, None] * t[None, :]
    vals = _evaluate(fn, params, pts.reshape(-1)).reshape(pts.shape)
    return half * (vals @ gw), pts, vals


def _invert(fn, params, edges, W, targets, t, gw, steps):
    """x with W(x) = target for every target: safeguarded Newton (bisection
    fallback) inside the panel that holds it, all targets at once."""
    m = edges.shape[0] - 1
    p = jnp.clip(jnp.searchsorted(W, targets, side="right") - 1, 0, m - 1)
    lo, hi, W0 = edges[p], edges[p + 1], W[p]
    span = W[p + 1] - W0
    x = lo + (hi - lo) * jnp.clip((targets - W0) / jnp.where(span > 0, span, 1.0), 0, 1)
    left = edges[p]

    def partial_integral(x):
        mid, half = 0.5 * (x + left), 0.5 * (x - left)
        vals = _evaluate(fn, params, (mid[:, None] + half[:, None] * t[None, :]).reshape(-1))
        return W0 + half * (vals.reshape(-1, t.shape[0]) @ gw)

    def body(_, c):
        x, lo, hi = c
        r = partial_integral(x) - targets
        lo = jnp.where(r <= 0, x, lo)
        hi = jnp.where(r >= 0, x, hi)
        wx = _evaluate(fn, params, x)
        newton = x - r / jnp.where(wx > 0, wx, 1.0)
        ok = (wx > 0) & (newton > lo) & (newton < hi)
        x = jnp.where(r == 0, x, jnp.where(ok, newton, 0.5 * (lo + hi)))
        return x, lo, hi

    x, _, _ = jax.lax.fori_loop(0, steps, body, (x, lo, hi))
    return x


@partial(jax.jit, static_argnames=("fn", "n", "order", "adapt", "steps"))
def _equidistribute_jit(fn, params, edges, n, order, adapt, steps):
    t, gw = _gl(order)
    a, b = edges[0], edges[-1]
    I, pts, vals = _panel_integrals(fn, params, edges, t, gw)
    W = jnp.concatenate([jnp.zeros(1, edges.dtype), jnp.cumsum(I)])
    samples = [(pts.reshape(-1), vals.reshape(-1))]
    if adapt:
        # second pass: panels equidistributing w + mean(w) by the first pass, so
        # that each panel holds about the same integral (fine where w is large)
        m = edges.shape[0] - 1
        mean = W[-1] / (b - a)
        Wt = W + mean * (edges - a)
        fn_t = _Shifted(fn)
        tgt = jnp.linspace(0.0, 1.0, m + 1) * Wt[-1]
        new = _invert(fn_t, (mean, params), edges, Wt, tgt, t, gw, steps)
        edges = new.at[0].set(a).at[-1].set(b)
        I, pts, vals = _panel_integrals(fn, params, edges, t, gw)
        W = jnp.concatenate([jnp.zeros(1, edges.dtype), jnp.cumsum(I)])
        samples.append((pts.reshape(-1), vals.reshape(-1)))
    targets = jnp.linspace(0.0, 1.0, n) * W[-1]
    x = _invert(fn, params, edges, W, targets[1:-1], t, gw, steps)
    x = jnp.concatenate([a[None], x, b[None]])
    sx = jnp.concatenate([s[0] for s in samples])
    sv = jnp.concatenate([s[1] for s in samples])
    return x, W[-1], sx, sv


class _Shifted:
    """w + shift as fn(x, (shift, params))."""

    def __init__(self, fn):
        self.fn = fn

    def __call__(self, x, shift, params):
        return _evaluate(self.fn, params, x) + shift

    def __hash__(self):
        return hash((_Shifted, self.fn))

    def __eq__(self, other):
        return isinstance(other, _Shifted) and other.fn == self.fn


def equidistribute(weight, n: int, a: float = 0.0, b: float = 1.0, *, panels: int = 256,
                   order: int = 8, params=None, return_integral: bool = False):
    """Nodes with equal integrals of ``weight`` between neighbours (1.2, 10.1).

    Returns x (n,) with x_0 = a, x_{n-1} = b and int_{x_i}^{x_{i+1}} w dx =
    W / (n - 1), W = int_a^b w dx: the discrete form of x_xi w = const (1.2).
    ``weight`` is a JAX callable w(x) of x (m,) acting pointwise, nodal values
    on the uniform grid of n nodes, or samples (xs, ws) (both interpolated
    piecewise linearly: then the integrals are exact); with ``params`` the
    callable is w(x, params) and new params reuse the compiled kernel.

    Quadrature: ``order``-point Gauss-Legendre on ``panels`` uniform panels, then
    again on panels that equidistribute w + mean(w) by the first pass; each
    node solves W(x) = k W/(n-1) by safeguarded Newton (bisection fallback)
    within its panel, with the same quadrature on [panel start, x].  Everything
    is vectorised and jitted (once per n, panels, order and weight).

    Raises ParameterError (n < 2, a >= b), NonFiniteError (a non-finite weight,
    naming the x where it happened), WeightError (a negative weight, or a zero
    integral).  ``return_integral=True`` also returns W.
    """
    n = _check_n(n)
    a, b = _check_interval(a, b)
    panels = count_arg("panels", panels, 1, most=10 ** 7)
    order = count_arg("order", order, 1, most=64)
    flag_arg("return_integral", return_integral)
    fn, params = _as_function(weight, n, a, b, name="weight", params=params)
    if params is not None and not callable(weight):
        xs, ws = params
        _check_weight_values(np.asarray(ws), np.asarray(xs))
        inside = np.asarray(xs)[(np.asarray(xs) > a) & (np.asarray(xs) < b)]
        edges = np.concatenate([[a], inside, [b]])   # piecewise linear: exact
        adapt = False
    else:
        edges = np.linspace(a, b, panels + 1)
        adapt = True
    x, W, sx, sv = _equidistribute_jit(fn, params, jnp.asarray(edges), n, order, adapt, 60)
    _check_weight_values(np.asarray(sv), np.asarray(sx))
    W = float(W)
    if not W > 0:
        raise WeightError(f"the weight has no positive integral over [{a}, {b}] (W = {W})")
    x = np.asarray(x)
    return (x, W) if return_integral else x


def _check_weight_values(v, where):
    _check_values("weight", v, where)
    neg = v.reshape(-1) < 0
    if neg.any():
        i = int(np.flatnonzero(neg)[0])
        raise WeightError(f"weight is negative at x = {float(where.reshape(-1)[i]):.6g}: "
                          f"w = {float(v.reshape(-1)[i]):.3g} (equidistribution needs w >= 0)")


def equidistribution_error(x, weight, *, order: int = 8, subdivide: int = 32,
                           params=None) -> float:
    """max_i |(n-1) int_{x_i}^{x_{i+1}} w dx / W - 1| on the nodes x (an
    ``order``-point Gauss-Legendre rule on ``subdivide`` equal parts of every
    cell): 0 for an equidistributed grid."""
    x = real_array("x", x)
    x = _check_nodes("x", x.reshape(-1) if x.ndim == 2 and x.shape[1] == 1 else x)  # (n, 1): LineMesh.points
    order = count_arg("order", order, least=1, most=1000)          # Gauss-Legendre points
    subdivide = count_arg("subdivide", subdivide, least=1, most=10 ** 6)
    fn, params = _as_function(weight, x.size, x[0], x[-1], name="weight", params=params)
    t, gw = _gl(order)
    s = np.linspace(0.0, 1.0, subdivide + 1)
    edges = np.concatenate([(x[:-1, None] + np.diff(x)[:, None] * s[None, :-1]).ravel(),
                            x[-1:]])
    I, _, _ = _panel_integrals(fn, params, jnp.asarray(edges), t, gw)
    I = np.asarray(I).reshape(-1, subdivide).sum(axis=1)
    return float(np.max(np.abs(I * I.size / I.sum() - 1.0)))


# ---------------------------------------------------------------------------
# C. de Boor's algorithm (2.3)
# ---------------------------------------------------------------------------
def second_differences(x, u):
    """D^2 u_i = 2 / (x_{i+1} - x_{i-1}) [(u_{i+1}-u_i)/h_{i+1/2} - (u_i-u_{i-1})/h_{i-1/2}]
    at the interior nodes, (n-2,).

    The book (2.3) prints the bracket without the factor 2 / (x_{i+1} - x_{i-1}):
    that is a difference of slopes, not an approximation of u_xx (for u = x^2
    it gives x_{i+1} - x_{i-1} instead of 2); the factor is the one of the
    finite-difference scheme of 1.4 and makes D^2 exact for quadratics.
    """
    x, u = _check_samples(x, u)
    h = x[1:] - x[:-1]
    s = (u[1:] - u[:-1]) / h
    return 2.0 * (s[1:] - s[:-1]) / (x[2:] - x[:-2])


def de_boor_weight(x, u, eps, exponent=0.5):
    """The piecewise-constant weight of 2.3 on the cells of x: (|u_xx^h| + eps)^exponent,
    u_xx^h = D^2 u_1 on the first cell, (D^2 u_i + D^2 u_{i+1}) / 2 inside, D^2 u_{N-1}
    on the last (n-1,)."""
    if not is_traced(eps, exponent):
        eps = _check_scalar("eps", eps, nonneg=True, scalar=True)
        exponent = _check_scalar("exponent", exponent, positive=True, scalar=True)
    D = second_differences(x, u)
    uxx = jnp.concatenate([D[:1], 0.5 * (D[1:] + D[:-1]), D[-1:]])
    return (jnp.abs(uxx) + eps) ** exponent


def _de_boor_map(x, u, eps, exponent):
    """One step of 2.3: xi_i = c int_0^{x_i} rho dx (exact: rho is piecewise
    constant), then x~_k solves xi^h(x~_k) = k/N by the piecewise-linear inverse."""
    rho = de_boor_weight(x, u, eps, exponent)
    m = rho * (x[1:] - x[:-1])
    xi = jnp.concatenate([jnp.zeros(1, x.dtype), jnp.cumsum(m)]) / jnp.sum(m)
    n = x.shape[0]
    xn = jnp.interp(jnp.linspace(0.0, 1.0, n), xi, x)
    xn = xn.at[0].set(x[0]).at[-1].set(x[-1])
    err = jnp.max(jnp.abs(m * (n - 1) / jnp.sum(m) - 1.0))
    return xn, err


@partial(jax.jit, static_argnames=("fn", "max_iter"))
def _de_boor_jit(fn, params, x, eps, exponent, relax, tol, max_iter):
    hist0 = jnp.full((max_iter, 2), jnp.nan)
    L = x[-1] - x[0]

    def u_at(x):
        return _evaluate(fn, params, x)

    def cond(c):
        k, x, hist, done = c
        return (k < max_iter) & ~done

    def body(c):
        k, x, hist, _ = c
        xn, err = _de_boor_map(x, u_at(x), eps, exponent)
        xn = x + relax * (xn - x)
        move = jnp.max(jnp.abs(xn - x)) / L
        hist = hist.at[k].set(jnp.stack([move, err]))
        return k + 1, xn, hist, move < tol

    k, x, hist, done = jax.lax.while_loop(cond, body, (jnp.array(0), x, hist0,
                                                       jnp.array(False)))
    _, err = _de_boor_map(x, u_at(x), eps, exponent)
    return x, k, hist, done, err, u_at(x)


@dataclass
class DeBoorResult:
    """x (n,) the grid; converged; iterations; history: ``displacement`` (max
    |x~ - x| / (b - a) per iteration) and ``equidistribution`` (max |N rho_i h_i /
    sum rho h - 1| of the grid the iteration started from); ``equidistribution_error``
    of the returned grid with its own weight; ``weight`` (n-1,) rho on its cells."""

    x: np.ndarray
    converged: bool
    iterations: int
    history: dict = field(default_factory=dict)
    equidistribution_error: float = np.nan
    weight: np.ndarray | None = None

    @property
    def mesh(self) -> LineMesh:
        return line_mesh(self.x)


def de_boor(u, n: int, a: float = 0.0, b: float = 1.0, *, eps: float = 1e-3,
            exponent: float = 0.5, relax: float = 1.0, tol: float = 1e-13,
            max_iter: int = 200, start=None, params=None) -> DeBoorResult:
    """C. de Boor's algorithm (2.3) for the grid optimal in the uniform norm.

    Repeat: D^2 u_i from the values of ``u`` on the current grid (corrected
    second differences, see :func:`second_differences`), the piecewise-constant
    weight rho = (|u_xx^h| + eps)^(1/2) (:func:`de_boor_weight`), xi_i =
    c int_0^{x_i} rho dx, new nodes from xi^h(x~_k) = k/N (the book prints
    (k-1)/N with k = 1..N-1, which would put x~_1 at 0: an index misprint) --
    until max |x~ - x| < tol (b - a).  At the fixed point rho_i h_i = const
    exactly: x_xi (|u_xx| + eps)^(1/2) = const, the C-norm condition of 2.2
    (``exponent`` p/(2p+1) gives the L_p one, 1 the C^1 one).

    ``u``: a JAX callable of x (m,) acting pointwise, or samples (xs, us)
    (interpolated linearly -- then D^2 u only sees the sample kinks); with
    ``params`` u(x, params), and new params reuse the compiled loop.
    ``relax`` < 1 damps the update x <- x + relax (x~ - x).  Jitted: one
    ``lax.while_loop`` (compiled once per n, max_iter and u).
    """
    n = _check_n(n, 3)
    a, b = _check_interval(a, b)
    eps = float(_check_scalar("eps", eps, positive=True, scalar=True))
    exponent = float(_check_scalar("exponent", exponent, positive=True, scalar=True))
    relax = float(_check_scalar("relax", relax, positive=True, scalar=True))
    if relax > 1:
        raise ParameterError(f"parameter relax must be in (0, 1], got {relax}")
    max_iter = count_arg("max_iter", max_iter, 1, most=2 ** 31 - 1)   # an int32 loop count
    tol = float(_check_scalar("tol", tol, nonneg=True, scalar=True))   # 0: run to max_iter
    fn, params = _as_function(u, n, a, b, name="u", params=params)
    x0 = np.linspace(a, b, n) if start is None else _check_start(start, n, a, b)
    _check_values("u", np.asarray(_evaluate(fn, params, jnp.asarray(x0))), x0)
    x, k, hist, done, err, uf = _de_boor_jit(fn, params, jnp.asarray(x0), eps, exponent,
                                             relax, float(tol), max_iter)
    x = np.asarray(x)
    _check_values("u", np.asarray(uf), x)
    k = int(k)
    hist = np.asarray(hist)[:k]
    w = np.asarray(de_boor_weight(jnp.asarray(x), uf, eps, exponent))
    return DeBoorResult(x, bool(done), k, {"displacement": hist[:, 0],
                                           "equidistribution": hist[:, 1]},
                        float(err), w)


# ---------------------------------------------------------------------------
# the harmonic functional (2.9) on LineMesh
# ---------------------------------------------------------------------------
def line_mesh(x, b=None, n=None) -> LineMesh:
    """A LineMesh from sorted nodes x (n,), or ``line_mesh(a, b, n)`` uniform;
    end nodes fixed, node i at x_i, cell i = (i, i+1)."""
    if b is not None or n is not None:
        a, b = _check_interval(x, b)
        x = np.linspace(a, b, _check_n(n))
    x = real_array("x", x)
    if not (x.ndim == 1 or (x.ndim == 2 and x.shape[1] == 1)):
        raise ShapeError(f"x must be nodes (n,) or (n, 1), got shape {x.shape}")
    x = x.reshape(-1)
    m = x.size
    return LineMesh(x[:, None], np.stack([np.arange(m - 1), np.arange(1, m)], 1))


def points(res) -> np.ndarray:
    """The nodes (n,) of a 1D result or LineMesh."""
    m = getattr(res, "mesh", res)
    if not isinstance(m, LineMesh):
        raise ShapeError(f"points needs a 1D result or a LineMesh, got {type(res).__name__}")
    return np.asarray(m.points[:, 0])


class _Control:
    """The control for the assembly: points (m, 1) -> f(points[:, 0]).

    ``shared=True``: equal (and hashing) by the function alone; the parameters
    then come from ``Problem.cparams`` inside the jitted kernels (``call(P, cp)``)
    and the defaults are used only outside them (shapes).  ``shared=False``:
    closes over its parameters, equal only to itself (a new compile per object).
    """

    def __init__(self, fn, params, shared):
        self.fn, self.params, self.shared = fn, params, shared

    def __call__(self, P, cparams=None):
        return _evaluate(self.fn, self.params if cparams is None else cparams, P[:, 0])

    def __eq__(self, other):
        if not self.shared:
            return other is self
        return isinstance(other, _Control) and other.shared and other.fn == self.fn

    def __hash__(self):
        return hash((_Control, self.fn)) if self.shared else id(self)


_PLAIN = {}


def _plain_control(f):
    """One adapter per plain user callable f(x), so gj.optimize's jit cache hits."""
    hit = _PLAIN.get(id(f))
    if hit is not None and hit[0] is f:
        return hit[1]
    ctl = _Control(_call_plain(f), None, shared=True)
    _PLAIN[id(f)] = (f, ctl)
    return ctl


def functional(f=None, n=None, a=0.0, b=1.0, *, c_a=1.0, scale: bool = False, params=None):
    """The discrete (2.9) as a ``gj.functionals`` object for a LineMesh of n
    nodes on [a, b]: ``harmonic()`` without f, else ``adaptive(f, c_a,
    scale=scale)`` with f as in :func:`harmonic_grid` -- what ``method="frozen"``
    hands to ``gj.optimize``."""
    if n is not None:
        _check_n(n)
    _check_interval(a, b)
    if f is None:
        return F.harmonic()
    fn, args = _as_function(f, n, a, b, name="f", params=params)
    c = _check_scalar("c_a", c_a, nonneg=True)
    ctl = _plain_control(f) if args is None and callable(f) else _Control(fn, args, False)
    return F.adaptive(ctl, c_a=c if c.ndim else float(c), scale=scale)


def consistent_energy(x, prob, spec):
    """I^h(x) with the metric evaluated at x: the discrete (2.9) as one function
    of the nodes (``gj.assemble.energy`` with ``nodal_metric`` at the same x)."""
    return asm.energy(x, prob, spec, asm.nodal_metric(x, prob, spec))


def _frozen_tridiagonal(x, prob, spec):
    """Hessian of the frozen-metric energy (exactly tridiagonal in 1D: a cell
    energy depends on its two nodes): k_i = d^2/dh_i^2 of w_i density(h_i, gbar_i)
    by forward-over-forward autodiff of the density; fixed rows -> identity."""
    from . import small
    metric = asm.nodal_metric(x, prob, spec)
    gbar = None if metric is None else small.as_lists(metric)
    denom = asm.make_denom("barrier", 0.0)
    h = x[prob.nodes[:, 1], 0] - x[prob.nodes[:, 0], 0]         # cells in order
    one = jnp.ones_like(h)
    e = lambda h: prob.weight * asm.density_values(spec, prob, [[h]], gbar, denom)  # noqa: E731
    k = jax.jvp(lambda h: jax.jvp(e, (h,), (one,))[1], (h,), (one,))[1]
    mov = prob.movable
    kk = jnp.concatenate([jnp.zeros(1, x.dtype), k, jnp.zeros(1, x.dtype)])
    diag = jnp.where(mov, kk[:-1] + kk[1:], 1.0)
    off = jnp.where(mov[:-1] & mov[1:], -k, 0.0)                  # H[j, j+1]
    z = jnp.zeros(1, x.dtype)
    return jnp.concatenate([z, off]), diag, jnp.concatenate([off, z])


BAND = 3  # the consistent Hessian couples nodes up to 3 apart (see _bands)


def _bands(x, prob, spec):
    """The 2*BAND+1 diagonals of the consistent Hessian, by 7 coloured autodiff
    Hessian-vector products.  Cell i depends on nodes i-1..i+2 (its metric is
    the mean of the nodal metrics at i, i+1, each from the central difference
    over its neighbours), so H_jk = 0 for |j - k| > 3 and probing with the
    indicator of the nodes k = c (mod 7) recovers every entry."""
    n = x.shape[0]
    mov = prob.movable
    idx = jnp.arange(n)
    w = 2 * BAND + 1

    def grad(y):
        return jnp.where(mov[:, None], jax.grad(consistent_energy)(y, prob, spec), 0.0)

    probes = ((idx[None, :] % w) == jnp.arange(w)[:, None]).astype(x.dtype)[:, :, None]
    P = jax.vmap(lambda v: jax.jvp(grad, (x,), (v,))[1][:, 0])(probes)   # (w, n)
    bands = []
    for o in range(-BAND, BAND + 1):
        k = idx + o
        ok = (k >= 0) & (k < n) & mov & mov[jnp.clip(k, 0, n - 1)]
        bands.append(jnp.where(ok, P[k % w, idx], 0.0))
    bands[BAND] = jnp.where(mov, bands[BAND], 1.0)
    return jnp.stack(bands)                                          # (w, n): H[j, j+o]


def _band_matvec(bands, v):
    n = v.shape[0]
    vp = jnp.concatenate([jnp.zeros(BAND, v.dtype), v, jnp.zeros(BAND, v.dtype)])
    return sum(bands[o + BAND] * jax.lax.dynamic_slice(vp, (o + BAND,), (n,))
               for o in range(-BAND, BAND + 1))


@partial(jax.jit, static_argnames=("spec", "max_iter", "cg_steps"))
def _consistent_newton(x, prob, spec, tol, max_iter, cg_steps, cg_rtol):
    """Newton's method on I^h(x) with the metric moving with x: the exact banded
    autodiff Hessian (:func:`_bands`), its system solved by truncated PCG
    preconditioned with the frozen tridiagonal Hessian; barrier step halving and
    an Armijo test, so every iterate is unfolded."""
    from .solvers.gradient_based import truncated_pcg
    from .solvers.line_search import barrier_armijo
    mov = prob.movable
    hbar = (x[-1, 0] - x[0, 0]) / (x.shape[0] - 1)

    def one(x):
        E, g = jax.value_and_grad(consistent_energy)(x, prob, spec)
        g = jnp.where(mov, g[:, 0], 0.0)
        low, diag, up = _frozen_tridiagonal(x, prob, spec)
        Pinv = lambda r: jnp.where(mov, jax.lax.linalg.tridiagonal_solve(  # noqa: E731
            low, diag, up, r[:, None])[:, 0], 0.0)
        pg = Pinv(g)
        rel = jnp.max(jnp.abs(pg)) / hbar
        bands = _bands(x, prob, spec)
        p, k = truncated_pcg(lambda v: _band_matvec(bands, v), Pinv, -g,
                             rtol=cg_rtol, max_steps=cg_steps)
        p = jnp.where(mov, p, 0.0)
        bad = ~(jnp.sum(g * p) < 0) | ~jnp.all(jnp.isfinite(p))
        p = jnp.where(bad, -pg, p)
        # +inf <=> some cell has h <= 0 (barrier); then Armijo
        t, ok = barrier_armijo(lambda t: consistent_energy(x + t * p[:, None], prob, spec),
                               E, jnp.sum(g * p))
        return E, rel, t, ok, p, k

    def cond(c):
        it, x, hist, conv, stall = c
        return (it < max_iter) & ~conv & ~stall

    def body(c):
        it, x, hist, _, _ = c
        E, rel, t, ok, p, k = one(x)
        conv = rel < tol
        t = jnp.where(ok & ~conv, t, 0.0)
        # no accepted step, or only after 30 halvings: a non-smooth point of I^h
        # (Newton's model is wrong there whatever the step)
        stall = ~conv & (~ok | (t < 2.0 ** -30))
        hist = hist.at[it].set(jnp.stack([E, rel, t, k.astype(x.dtype)]))
        return it + 1, x + t * p[:, None], hist, conv, stall

    hist0 = jnp.full((max_iter, 4), jnp.nan)
    it, x, hist, conv, stall = jax.lax.while_loop(
        cond, body, (jnp.array(0), x, hist0, jnp.array(False), jnp.array(False)))
    return x, it, hist, conv, stall


class _ArcWeight:
    """sqrt(1 + sum_q c2_q f_q'(x)^2), f' by forward-mode autodiff: the density
    of arc length on the graph of the (scaled) vector function."""

    def __init__(self, fn):
        self.fn = fn

    def __call__(self, x, c2, args):
        fx = jax.jvp(lambda y: jnp.asarray(_evaluate(self.fn, args, y)), (x,),
                     (jnp.ones_like(x),))[1]
        fx = fx[:, None] if fx.ndim == 1 else fx
        c2 = jnp.broadcast_to(c2, (fx.shape[1],))
        return jnp.sqrt(graph_metric([[fx[:, i]] for i in range(fx.shape[1])], c2)[0][0])

    def __hash__(self):
        return hash((_ArcWeight, self.fn))

    def __eq__(self, other):
        return isinstance(other, _ArcWeight) and other.fn == self.fn


def _scale_1d(fv, a, b, scale):
    """The 9.5 factors (b - a) / (f_max - f_min) per component (1 without scaling)."""
    from .functionals.metric import scale_factors
    return np.asarray(scale_factors(jnp.asarray([[a], [b]], jnp.float64),
                                    jnp.asarray(fv, jnp.float64), scale))


def harmonic_grid(f=None, n: int = 41, a: float = 0.0, b: float = 1.0, *, c_a=1.0,
                  scale: bool = False, method: str = "consistent", params=None,
                  solver: str = "newton", tol: float = 1e-10, max_iter: int = 200,
                  start=None) -> OptimizeResult:
    """The grid of the 1D harmonic functional (2.9) on the graph of c_a f (2.4).

    ``f``: a JAX callable f(x) (or f(x, params)) of x (m,) acting pointwise,
    returning (m,) or (m, q) -- q components with one factor each in ``c_a``:
    the vector version at the end of 2.4, see :func:`with_derivative`; nodal
    values (n,) / (n, q) on the uniform grid, or samples (xs, fs), both
    interpolated linearly; None gives the uniform grid (``harmonic()``).
    ``scale``: rescale f so f_max - f_min = b - a (the 9.5 rule) before c_a;
    False (default) is 2.4's f~ = c_a f.

    ``method``:

    * ``"consistent"`` (default) -- the minimiser of the discrete functional
      I^h(x) (module docstring) with the metric evaluated at the moving nodes,
      by Newton's method on ``gj.assemble``'s energy (:func:`consistent_energy`;
      the 9.5 scaling, if any, is fixed on the uniform grid).  Its Euler
      equation is (2.4)'s x_xi sqrt(1 + c_a^2 f_x^2) = const.  Start
      (``start=None``): equal arc length on the graph of c_a f, the solution of
      that Euler equation (:func:`equidistribute` of sqrt(1 + c_a^2 f_x^2),
      f_x by autodiff) -- a descent from the uniform grid can stop at a
      non-smooth local minimum of I^h when f has a kink (Example 2.2: a node
      sitting on x = eps); ``start`` may also be the nodes (n,) of a start grid.
      For a kinked f the result is "stalled" at such a point next to the start.
    * ``"frozen"`` -- ``gj.optimize(line_mesh, gj.functionals.adaptive(...),
      solver=solver)``, the book's 5.3.3 iteration (metric frozen during a
      step); its fixed point has x_xi (1 + c_a^2 f_x^2)^(1/4) = const instead.
      Start: ``start`` or the uniform grid.

    Returns an :class:`~gridjax.OptimizeResult` whose ``mesh`` is a LineMesh
    (:func:`points` gives the nodes).  A folded ``start`` raises
    FoldedMeshError; every iterate is unfolded (barrier step halving).
    """
    n = _check_n(n)
    a, b = _check_interval(a, b)
    if not isinstance(method, str) or method not in ("consistent", "frozen"):
        raise ParameterError(f"method must be 'consistent' or 'frozen', got {method!r}")
    from .solvers.api import resolve_solver
    resolve_solver(solver)      # checked even where the consistent Newton below runs
    from .solvers.drive import check_run_options
    check_run_options(tol, max_iter)
    x0 = np.linspace(a, b, n) if start is None else _check_start(start, n, a, b)
    fun = functional(f, n, a, b, c_a=c_a, scale=scale, params=params)
    if fun.control is not None:
        fv = np.asarray(fun.control(jnp.asarray(x0)[:, None]))
        _check_values("f", fv, x0)
        fv = fv[:, None] if fv.ndim == 1 else fv
        c = np.asarray(fun.c_a, dtype=np.float64)
        if c.ndim and c.shape != (fv.shape[1],):
            raise ShapeError(f"c_a must be a scalar or have {fv.shape[1]} entries (one per "
                             f"component of f), got shape {c.shape}")
    if n == 2:                       # no interior node: the grid is the interval
        return OptimizeResult(line_mesh(x0), True, 0, {}, "converged (no interior node)",
                              solver, 0.0, "converged")
    if method == "frozen" or fun.control is None:
        from .solvers import optimize
        return optimize(line_mesh(x0), fun, solver=solver, tol=tol, max_iter=max_iter)
    t0 = time.perf_counter()
    fn, args = _as_function(f, n, a, b, name="f", params=params)
    # the 9.5 scaling fixed on the uniform grid, folded into the factors
    xu = np.linspace(a, b, n)
    fu = np.asarray(_evaluate(fn, args, jnp.asarray(xu)))
    fu = fu[:, None] if fu.ndim == 1 else fu
    c_eff = np.broadcast_to(np.asarray(c_a, np.float64), (fu.shape[1],)) * _scale_1d(
        fu, a, b, scale)
    if start is None:
        xs, _, sx, sv = _equidistribute_jit(_ArcWeight(fn), (jnp.asarray(c_eff ** 2), args),
                                            jnp.asarray(np.linspace(a, b, 257)), n, 8,
                                            False, 60)   # a start: one pass suffices
        _check_values("f_x", np.asarray(sv), np.asarray(sx))
        x0 = np.asarray(xs)
    mesh = line_mesh(x0)
    ctl = _Control(fn, args, shared=True)
    fc = F.adaptive(ctl, c_a=c_eff, scale=False)
    prob, spec = asm.build(mesh, fc)
    prob = prob._replace(cparams=args)
    x, it, hist, conv, stall = _consistent_newton(
        jnp.asarray(mesh.points), prob, spec, float(tol),
        count_arg("max_iter", max_iter, 1, most=2 ** 31 - 1), 200, 1e-4)
    it, conv, stall = int(it), bool(conv), bool(stall)
    hist = np.asarray(hist)[:it]
    x = np.asarray(x)
    if not np.isfinite(x).all():
        raise NonFiniteError("the consistent solve produced non-finite nodes "
                             "(is f or its derivative NaN somewhere?)")
    msg = "converged" if conv else ("stalled: no step decreases I^h (a non-smooth point, "
                                    "e.g. a node on a kink of f)" if stall
                                    else "max_iter reached")
    history = {"energy": hist[:, 0], "residual": hist[:, 1], "tau": hist[:, 2],
               "cg_steps": hist[:, 3]}
    status = "converged" if conv else "stalled" if stall else "max_iter"
    return OptimizeResult(mesh.with_points(x), conv, it, history, msg,
                          "consistent_newton", time.perf_counter() - t0, status)


__all__ = ["equidistribute", "equidistribution_error", "de_boor", "DeBoorResult",
           "de_boor_weight", "second_differences", "harmonic_grid", "functional",
           "with_derivative", "line_mesh", "consistent_energy", "points",
           "ParameterError", "WeightError"]
