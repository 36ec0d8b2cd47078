"""Per-simplex energies: pure JAX functions of ONE simplex's small Jacobian.

The density protocol (public; :func:`gridjax.functionals.custom` takes any
function written this way):

    density(J, gbar, detJ)            or    density(J, gbar, detJ, params)

* ``J`` (d, d) -- the Jacobian of the affine map from the reference (target)
  simplex to the physical one, J = A C^{-1} (A: physical edges from the corner,
  C: reference edges, both as columns; 9.1: G = C^T C, g = A^T A);
* ``gbar`` (d, d) -- the metric of the control surface at the simplex's corner
  node, gbar = I + sum_i c_i^2 grad f_i grad f_i^T (5.13, 9.5), or None
  without adaptation;
* ``detJ`` -- the barrier denominator: det J itself for the barrier methods,
  a regularised positive value while untangling (end of 4.5); always > 0
  here, because :func:`batched` supplies the +inf barrier where it is <= 0
  (Theorem 4.1) and never calls the density there;
* ``params`` -- the functional's density parameters (a pytree of arrays: data,
  not code, so new values do not recompile).

It returns a scalar.  :func:`batched` vmaps it over every simplex (a density
marked :func:`entrywise` runs on the entries directly: the built-ins); the
assembly differentiates it with ``jax.grad``/``jax.jvp``.  Nothing here is
differentiated by hand.
"""
from __future__ import annotations

import inspect

import jax
import jax.numpy as jnp
import numpy as np

from .. import small


def metric_tensor(J, gbar):
    """g = J^T gbar J (gbar None: the identity), nested lists."""
    Jt = small.transpose(J)
    return small.mm(Jt, J) if gbar is None else small.mm(small.mm(Jt, gbar), J)


def _sqrt_det(gbar):
    """sqrt(det gbar) for gbar = I + M, M = sum c_i^2 grad f_i grad f_i^T >= 0.

    det(I + M) >= 1 + tr M = tr gbar - (d - 1), with equality for one control
    component (M of rank one).  Near a steep front M reaches 1e16 and the
    entrywise determinant g11 g22 - g12^2 loses everything to cancellation (it
    can even come out negative: NaN energies); the bound is exact there and
    free of cancellation, so take the larger of the two.
    """
    if gbar is None:
        return 1.0
    d = len(gbar)
    # a surface metric carries its own bound (gridjax.surfaces.metric.compose)
    lower = getattr(gbar, "lower", None)
    if lower is None:
        lower = small.trace(gbar) - (d - 1)
    return jnp.sqrt(jnp.maximum(small.det(gbar), lower))


def entrywise(density):
    """Mark a density written only with :mod:`gridjax.small` operations (and
    elementwise jnp), which accept nested lists as well as (d, d) arrays: it
    then runs directly on lists of (S,) entries, without the stack + vmap of
    :func:`batched`.  This keeps autodiff's symbolic-zero tangents of the single
    coordinates the nodal blocks are taken along, the fast path of the
    built-ins (measured by ``benchmarks/bench_core.py``)."""
    density.entrywise = True
    return density


def _lists(J, gbar):
    if gbar is None or hasattr(gbar, "lower"):    # keep a surface metric's det bound
        return small.as_lists(J), gbar
    return small.as_lists(J), small.as_lists(gbar)


@entrywise
def harmonic(J, gbar, detJ):
    """Harmonic (Winslow) barrier density, adaptive when gbar is given.

    2D: F = tr(J^T gbar J) / (det J sqrt(det gbar)), the integrand of (4.10) and
    (5.18); on a quad corner with C = I it is the book's F_k of (4.12)/(5.19).
    1D: 1 / (x_xi sqrt(gbar)), the functional (2.9).  3D: ||cof||^2 / det (7.8).
    In general: tr(adj g) / (det J sqrt(det gbar)), g = J^T gbar J.
    """
    J, gbar = _lists(J, gbar)
    return small.tr_adj(metric_tensor(J, gbar)) / (detJ * _sqrt_det(gbar))


@entrywise
def energy_density(J, gbar, detJ):
    """Energy density of the linear map target -> physical surface cell.

    2D (9.3), (9.5): e = tr(G^{-1} g) / (2 sqrt(det G^{-1} g)), which with
    J = A C^{-1} and g = J^T gbar J is tr(g) / (2 det J sqrt(det gbar)); it is
    >= 1, equal to 1 iff the cell has the target shape (property 3 of 9.1).
    3D (9.7): tr(g) / (3 det(g)^{1/3}); in general tr(g) / (d det(g)^{1/d}).
    """
    J, gbar = _lists(J, gbar)
    d = len(J)
    num = small.trace(metric_tensor(J, gbar))
    sg = _sqrt_det(gbar)
    if d == 2:
        return num / (2.0 * detJ * sg)
    return num / (d * (detJ * sg) ** (2.0 / d))


@entrywise
def energy_minus(J, gbar, detJ):
    """Energy density of the inverse map, physical -> target (9.7).

    e^- = tr(g^{-1} G) / (3 det(g^{-1} G)^{1/3}) = (l1 l2 + l1 l3 + l2 l3) /
    (3 (l1 l2 l3)^{2/3}) with l_i the eigenvalues of G^{-1} g; with J = A C^{-1}
    and g = J^T gbar J it is tr(adj g) / (3 (det J sqrt(det gbar))^{4/3}).  In
    general tr(adj g) / (d det(g)^{(d-1)/d}): in 2D it equals e^+ (9.3).  >= 1,
    equal to 1 iff the simplex has the target shape; 1/e^- is a tetrahedron
    shape measure, and the condition number of J obeys k^2 = 9 e^+ e^- (9.7).
    """
    J, gbar = _lists(J, gbar)
    d = len(J)
    num = small.tr_adj(metric_tensor(J, gbar))
    vol = detJ * _sqrt_det(gbar)
    if d == 2:
        return num / (2.0 * vol)
    return num / (d * vol ** (2.0 * (d - 1) / d))


@entrywise
def energy_rho(J, gbar, detJ):
    """The energy density rho of section 10.9, the integrand of F_rho:

        rho = (tr(G^{-1} g) / 3)^{3/2} / sqrt(det(G^{-1} g)),

    g = J^T gbar J the metric of the map from the target cell (metric G = C^T C,
    normalised or not: rho is homogeneous of degree 0 in G) to the control
    surface S^{r3} (metric gbar of the graph of f).  In general (tr g / d)^{d/2}
    / sqrt(det g) = (e^+)^{d/2}: the d/2 power makes it invariant under a
    conformal change of the target metric, the property 10.5 asks for (in 2D it
    is e of 9.3).  >= 1, equal to 1 iff the simplex has the target shape, and
    +inf at det J = 0 (a barrier, like e^+).

    What the book leaves open, and how it is closed here.  10.9 sets up F_rho
    (the metrics gbar of the graph of f, g, the normalised target metric G with
    det G = 1) and writes rho = alpha^{3/2} / (3 sqrt 3 J sqrt(det gbar)),
    alpha = gbar_ij x^i_k x^j_l G^{kl}; then it breaks off while expanding alpha
    term by term (81 terms), before any discrete form, derivative or solver.
    Completed: alpha is tr(J^T gbar J) with J = A C^{-1} the Jacobian of the
    affine map from the target simplex C (so G = C^T C enters through J, with no
    expansion), evaluated on each of the 24 tetrahedra of a hexahedron (7.5)
    with weight 1/24 -- the discretisation (7.9) of the 3D harmonic functional
    -- or on the simplices of a tetrahedral mesh; gbar at the corner node
    (frozen, 7.2.5) or at the moving vertices (consistent); residuals and 3 x 3
    blocks by autodiff, the derivation the book could not finish.  Checked:
    the discrete value converges to the continuous F_rho (Gauss quadrature of
    the same map) at second order, measured 1.91, 1.98, 1.99 from 5^3 to 33^3
    (tests/test_hex_solvers.py).
    """
    J, gbar = _lists(J, gbar)
    d = len(J)
    tr = small.trace(metric_tensor(J, gbar)) / d
    vol = detJ * _sqrt_det(gbar)
    if d == 2:
        return tr / vol
    return tr ** (d / 2.0) / vol


@entrywise
def shape_size(J, gbar, detJ, params):
    """Shape plus size on the control surface: e^+ + w (v / T + T / v) / 2.

    e^+ = tr(g) / (d v^{2/d}) is the energy density of 9.3/9.7 (1 iff the simplex
    has its target shape, g = J^T gbar J) and v = det J sqrt(det gbar) the
    simplex's volume on the graph surface of the control relative to its
    reference; the size term is >= 1, equal to 1 iff v = T (params ``{"w": w,
    "T": T}``).  Equidistributing the volume on the control surface makes the
    physical volume T / sqrt(det gbar): small where |grad f| is large *in every
    direction*.  The book's adaptive harmonic functional (7.2) clusters nodes
    only along the normal of a front and, at a curved front in 3D, stretches
    the cells along it (tangential weight sqrt(1 + |grad f|^2)); this term is
    our completion, not the book's (issue 15: a spherical front reaches x2 the
    uniform node density only with it).  A barrier like e^+: +inf as v -> 0.
    """
    J, gbar = _lists(J, gbar)
    vol = detJ * _sqrt_det(gbar)
    return (energy_density(J, gbar, detJ)
            + params["w"] * 0.5 * (vol / params["T"] + params["T"] / vol))


def takes_params(density) -> bool:
    """Whether ``density`` has the fourth argument ``params``."""
    try:
        sig = inspect.signature(density)
    except (TypeError, ValueError):
        return False
    ps = [p for p in sig.parameters.values()
          if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    return len(ps) >= 4 or any(p.kind is p.VAR_POSITIONAL for p in sig.parameters.values())


def check_density(density, d: int, has_gbar: bool, params=None) -> None:
    """A ShapeError, naming the density, unless ``params`` are numbers (a pytree of
    real arrays) and ``density`` maps one simplex's (d, d) J (and gbar), a
    scalar detJ (and the params) to one real number -- checked abstractly
    (``jax.eval_shape``), before the solver is compiled."""
    from ..errors import GridError, ShapeError
    name = getattr(density, "__name__", repr(density))
    if params is not None:
        for path, leaf in jax.tree_util.tree_flatten_with_path(params)[0]:
            try:
                kind = np.asarray(leaf).dtype.kind        # concrete here (build checks)
            except Exception:  # noqa: BLE001 - any object that is not an array
                kind = "O"
            if kind not in "biuf":
                raise ShapeError(f"parameter {jax.tree_util.keystr(path) or 'params'} of "
                                 f"density {name!r} must be real numbers, got "
                                 f"{type(leaf).__name__} {leaf!r}")
    if getattr(density, "entrywise", False):     # the library's own densities
        return
    sd = jax.ShapeDtypeStruct
    extra = () if params is None else (params,)
    try:
        out = jax.eval_shape(lambda J, G, D, *p: density(J, G, D, *p), sd((d, d), np.float64),
                             sd((d, d), np.float64) if has_gbar else None,
                             sd((), np.float64), *extra)
    except GridError:
        raise
    except Exception as e:  # noqa: BLE001 - a user's function fails in many ways
        raise ShapeError(f"density {name!r} failed on one {d}x{d} Jacobian "
                         f"({type(e).__name__}: {e})") from None
    shape, dtype = getattr(out, "shape", None), getattr(out, "dtype", None)
    if shape != () or dtype is None or not jnp.issubdtype(dtype, jnp.floating):
        raise ShapeError(f"density {name!r} must return one real number per simplex, "
                         f"got {dtype} of shape {shape} for a {d}x{d} Jacobian")


#: det J must exceed this many units of its own rounding error (relative to
#: :func:`gridjax.small.det_magnitude`) for the barrier to count a simplex as
#: unfolded
ROUNDING_MARGIN = 16 * np.finfo(np.float64).eps


def barrier(D):
    """The barrier denominator: det J itself (3.10).  :func:`batched` counts a
    simplex as unfolded only when det J exceeds its rounding error
    (:data:`ROUNDING_MARGIN`): a sliver whose sign depends on how the products
    of det are ordered or fused (XLA's vs NumPy's) is folded for the solvers as
    for ``gj.is_unfolded`` (seen with a density unbounded below: an accepted step
    had det J = 4.5e-19, the NumPy check 0)."""
    return D


def batched(density, J, gbar, denom, params=None):
    """``density`` on every simplex, with the +inf barrier: (S,).

    ``J``, ``gbar``: nested lists whose entries are (S,) arrays (or scalars), as
    the assembly builds them; ``denom(det J)`` the barrier denominator
    (:func:`barrier`, or a regularised one while untangling).  The
    density is vmapped over the simplex axis, so a density written for one
    (d, d) matrix runs as the unrolled entrywise code of :mod:`gridjax.small`.
    """
    detj = small.det(J)
    D = denom(detj)
    if denom is barrier:
        ok = D > ROUNDING_MARGIN * small.det_magnitude(J)
    else:
        ok = D > 0
    Ds = jnp.where(ok, D, 1.0)
    if getattr(density, "entrywise", False):
        val = density(J, gbar, Ds) if params is None else density(J, gbar, Ds, params)
        return jnp.where(ok, val, jnp.inf)
    S = jnp.shape(Ds)
    Ja = jnp.stack([jnp.stack(jnp.broadcast_arrays(*row, Ds)[:-1]) for row in J])
    if gbar is None:
        ga, gax = None, None
    else:
        ga = jnp.stack([jnp.stack(jnp.broadcast_arrays(*row, Ds)[:-1]) for row in gbar])
        gax = len(S) and 2
    if not S:        # one simplex: no vmap
        val = density(Ja, ga, Ds, params) if params is not None else density(Ja, ga, Ds)
    elif params is not None:
        val = jax.vmap(density, in_axes=(2, gax, 0, None))(Ja, ga, Ds, params)
    else:
        val = jax.vmap(density, in_axes=(2, gax, 0))(Ja, ga, Ds)
    return jnp.where(ok, val, jnp.inf)


def det_small(a):
    """det of a (d, d, ...) array or nested lists."""
    return small.det(small.as_lists(a))
