"""The :class:`Functional` (a pytree: numbers are leaves, code static) and its
constructors :func:`harmonic` (4.12), :func:`adaptive` (5.19),
:func:`energy_density` (9.3)-(9.5) and :func:`custom` (any density of the
protocol of :mod:`.densities`); target shapes as reference edge matrices."""
from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any, Callable

import jax
import numpy as np

from ..cells import REFERENCE, Simplices  # noqa: F401
from ..errors import ShapeError, choice_arg, count_arg, real_array
from .densities import energy_density as _energy_density_fn
from .densities import energy_minus as _energy_minus_fn
from .densities import energy_rho as _energy_rho_fn
from .densities import harmonic as _harmonic_fn
from .densities import shape_size as _shape_size_fn


METRIC_MODES = ("frozen", "consistent")



def _control_shape(fn, xshape):
    """Shape of f(points) for points of shape ``xshape``, checked: (n,) or (n, q),
    real; a ShapeError naming what is wrong (the control is traced to compile
    the solver, so NumPy calls inside it fail)."""
    import jax.numpy as jnp
    from ..errors import GridError
    try:
        out = jax.eval_shape(fn, jax.ShapeDtypeStruct(xshape, np.float64))
    except jax.errors.TracerArrayConversionError:
        raise ShapeError("the control function must be written with jax.numpy: it is "
                         "traced to compile the solver, and it called NumPy on the points "
                         "(np.sin(x) -> jnp.sin(x))") from None
    except GridError:
        raise
    except Exception as e:  # noqa: BLE001 - a user's function fails in many ways
        raise ShapeError(f"the control function failed on the points of shape {xshape} "
                         f"({type(e).__name__}: {e})") from None
    n = xshape[0]
    shape = getattr(out, "shape", None)
    if shape is None or shape[:1] != (n,) or len(shape) > 2:
        raise ShapeError(f"the control returned shape {shape}; expected ({n},) or ({n}, q): "
                         "one value (or one per component) for every node")
    if jnp.issubdtype(out.dtype, jnp.complexfloating):
        raise ShapeError(f"the control returned complex values ({out.dtype}); it must be real")
    return shape


def _check_metric(metric):
    choice_arg("metric", metric, METRIC_MODES, error=ShapeError)


def _metric_mode(metric, control):
    """``metric`` checked (an unknown name was ignored without a control), then
    "frozen" when there is no control: the metric is the identity either way."""
    _check_metric(metric)
    return metric if control is not None else "frozen"


def check_c_a(c_a, q=None):
    """c_a: a number >= 0, or one per control component (9.5); ``q`` components
    (None: the length is checked later, when the control is known).  A string
    ("0.3"), a bool or a complex number is refused, not converted."""
    if isinstance(c_a, (bool, np.bool_, str, bytes)):
        raise ShapeError(f"c_a must be a number or one number per control component, "
                         f"got {c_a!r}")
    c = real_array("c_a", c_a)           # ragged nesting, objects, complex: refused here
    if np.asarray(c_a).dtype == np.bool_:
        raise ShapeError(f"c_a must be numbers, got booleans {c_a!r}")
    if c.ndim > 1 or (q is not None and c.ndim == 1 and c.shape[0] not in (1, max(q, 1))):
        raise ShapeError(f"c_a must be a scalar or one entry per component of the control "
                         f"({q}), got shape {c.shape}")
    if not np.isfinite(c).all() or (c < 0).any():
        raise ShapeError(f"c_a must be finite and >= 0, got {c_a!r}")


@dataclass(frozen=True, eq=False)
class Functional:
    """A discrete functional I^h = sum_s w_s density(A_s C_s^{-1}, gbar_s).

    name:     label used in results
    density:  ``density(J, gbar, detJ[, params]) -> scalar`` for one simplex
              (pure JAX; the protocol of :mod:`.densities`)
    control:  None, a JAX callable ``f(points) -> (n,)`` or ``(n, q)`` (or
              ``f(points, p)`` with ``control_params=p``), or nodal values
              ``(n,)`` / ``(n, q)`` (e.g. from a host solver)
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
    control_params: parameters p of a control written ``f(points, p)`` (pytree)
    params:   parameters of the density, passed as its fourth argument (pytree)
    """

    name: str
    density: Callable
    control: Any = None
    c_a: Any = 1.0
    scale: bool = True
    target: Any = None
    options: dict = field(default_factory=dict)
    metric: str = "frozen"
    control_params: Any = None
    params: Any = None

    def __post_init__(self):
        if not callable(self.density):
            raise ShapeError(f"density must be a callable density(J, gbar, detJ), got "
                             f"{type(self.density).__name__}")
        _check_metric(self.metric)
        if not isinstance(self.scale, (bool, np.bool_)):
            raise ShapeError(f"scale must be True or False (the 9.5 scaling of f), got "
                             f"{self.scale!r}")
        object.__setattr__(self, "scale", bool(self.scale))
        from ..mesh import is_traced
        if not is_traced(self.c_a):
            check_c_a(self.c_a)                 # its length: when the control is known
        if self.control is not None and not callable(self.control) \
                and not is_traced(self.control):
            real_array("control values", self.control)   # early: before any solve
        from ..mesh import Mesh
        if self.target is not None and not isinstance(self.target, Mesh) \
                and not is_traced(self.target):
            real_array("target", self.target)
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
        n_nodes = count_arg("n_nodes", n_nodes, least=1)
        from ..mesh import is_traced
        if is_traced(self.control):      # a traced host solution: shape checks only
            import jax.numpy as jnp
            f = self.control[:, None] if self.control.ndim == 1 else self.control
            if f.ndim != 2 or f.shape[0] != n_nodes:
                raise ShapeError(f"control values must have shape ({n_nodes},) or "
                                 f"({n_nodes}, q), got {self.control.shape}")
            return jnp.asarray(f, jnp.float64)
        f = real_array("control values", self.control)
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
            out = _control_shape(self.control_fn, np.shape(x))
            return 1 if len(out) == 1 else out[1]
        return self.control_values(n_nodes).shape[1]

    def control_fn(self, x):
        """The callable control at points x, with its parameters if it takes them."""
        if self.control_params is None:
            return self.control(x)
        return self.control(x, self.control_params)

    def replace(self, **changes) -> "Functional":
        """A copy with some fields changed (e.g. ``c_a``, ``params``)."""
        return replace(self, **changes)

    def __repr__(self):
        return f"Functional({self.name!r})"


# -- the pytree: numbers are leaves, code is static -----------------------------
_LEAVES = ("c_a", "target", "control_params", "params")


def _static_key(v):
    try:
        hash(v)
        return v
    except TypeError:
        return ("id", id(v))


def _flatten_functional(fn):
    ctrl_is_data = fn.control is not None and not callable(fn.control)
    leaves = [getattr(fn, k) for k in _LEAVES] + [fn.control if ctrl_is_data else None]
    opts = tuple(sorted(fn.options.items())) if fn.options else ()
    aux = (fn.name, fn.density, None if ctrl_is_data else fn.control, fn.scale,
           fn.metric, _static_key(opts), ctrl_is_data)
    return leaves, aux


def _unflatten_functional(aux, leaves):
    name, density, control, scale, metric, opts, ctrl_is_data = aux
    fn = object.__new__(Functional)   # no validation: leaves may be tracers or sentinels
    vals = dict(zip(_LEAVES, leaves[:len(_LEAVES)]))
    for f in fields(Functional):
        object.__setattr__(fn, f.name, vals.get(f.name))
    object.__setattr__(fn, "name", name)
    object.__setattr__(fn, "density", density)
    object.__setattr__(fn, "control", leaves[-1] if ctrl_is_data else control)
    object.__setattr__(fn, "scale", scale)
    object.__setattr__(fn, "metric", metric)
    object.__setattr__(fn, "options", dict(opts) if isinstance(opts, tuple) and
                       all(isinstance(o, tuple) and len(o) == 2 for o in opts) else {})
    return fn


jax.tree_util.register_pytree_node(Functional, _flatten_functional, _unflatten_functional)


def harmonic() -> Functional:
    """The barrier harmonic functional (4.10), approximated by (4.12).

    On quads: I^h = sum_N sum_k 1/4 F_k, F_k = (|x_{k+1}-x_k|^2 +
    |x_{k-1}-x_k|^2) / J_k; on triangles the same integrand on the map from the
    equilateral reference.  Infinite barrier on the set of unfolded grids
    (Theorem 4.1).
    """
    return Functional("harmonic", _harmonic_fn)


def adaptive(control, c_a: float = 0.3, *, scale: bool = True,
             metric: str = "frozen", control_params=None) -> Functional:
    """Adaptive-harmonic functional (5.18), approximated by (5.19).

    The metric gbar = I + c_a^2 grad f grad f^T of the graph surface z = c_a f
    is evaluated at the corner node k of each corner triangle, from the nodal
    derivatives of 5.3.4, and frozen during a step (5.3.3).  ``control`` may be
    a callable of the points or nodal values; a (n, q) control gives the vector
    version of 9.5 with one c_i per component.  ``metric="consistent"`` uses
    the exact gradient of a callable control at the moving corner node instead
    (see :class:`Functional`).  ``control_params=p``: the control is called
    ``f(points, p)`` and p is data (differentiable, no recompilation).
    """
    if control is None:
        raise ShapeError("adaptive() needs a control function or nodal values")
    return Functional("adaptive", _harmonic_fn, control=control, c_a=c_a, scale=scale,
                      metric=metric, control_params=control_params)


#: the energy densities of 9.3, 9.7 and 10.9 by ``energy_density(kind=...)``
ENERGY_KINDS = {"plus": _energy_density_fn, "minus": _energy_minus_fn, "rho": _energy_rho_fn}


def energy_density(target=None, *, control=None, c_a: float = 0.3,
                   scale: bool = True, metric: str = "frozen",
                   control_params=None, kind: str = "plus") -> Functional:
    """Energy density of grid deformation from target shapes (9.3), (9.5), (9.7), (10.9).

    With square targets for quads (the default) it is one half of the harmonic
    functional (4.12) (end of 9.3); with a control function it is the two-metric
    functional of 9.5 (target metric G in the parameter plane, surface metric
    gbar in the physical plane).  ``kind`` picks the density in 3D (in 2D all
    three are e of 9.3): ``"plus"`` e^+ of the map target -> cell (9.7),
    ``"minus"`` e^- of the inverse map (9.7), ``"rho"`` the two-metric density
    rho = (e^+)^{3/2} of 10.9 (:mod:`.densities`).  On hexahedra every kind is
    summed over the 24 tetrahedra of (7.5) with weight 1/24 -- the barrier of
    (7.9), the one positivity condition the solvers check -- and a hexahedral
    ``target`` gives each tetrahedron the matching tetrahedron of its target cell.
    """
    choice_arg("kind", kind, sorted(ENERGY_KINDS), error=ShapeError)
    name = "energy_density" if kind == "plus" else f"energy_density_{kind}"
    return Functional(name, ENERGY_KINDS[kind], control=control,
                      c_a=c_a, scale=scale, target=target,
                      metric=_metric_mode(metric, control),
                      control_params=control_params)


def shape_size(control, volume, *, w: float = 10.0, c_a: float = 1.0, scale: bool = False,
               metric: str = "frozen", control_params=None, target=None) -> Functional:
    """Adaptation that refines in every direction: the energy density e^+ (9.7)
    on the graph surface of ``control`` plus ``w`` times a size term that wants
    every simplex's volume on that surface, v = det J sqrt(det gbar), equal to
    ``volume`` (:func:`gridjax.functionals.densities.shape_size`).

    ``volume`` is in the units of det J: with the default references (the unit
    square's / cube's corner simplices) and a structured grid of spacing h it
    is the wanted cell volume on the surface; about the mean of the start's
    surface volumes keeps the grid's node count where it was, e.g. 1.5 h^3 for
    the spherical front of tests/test_hex_solvers.py (the graph of f is larger
    than the cube).  ``w``, ``volume`` and ``c_a`` are data: new values do not
    recompile.  ``scale=False`` by default (9.5's scaling of f would rescale
    the surface volumes that ``volume`` refers to).
    """
    if control is None:
        raise ShapeError("shape_size() needs a control function or nodal values")
    for name, v in (("volume", volume), ("w", w)):
        a = np.asarray(v)
        if a.shape != () or a.dtype.kind not in "iuf" or not np.isfinite(a) \
                or (name == "volume" and not a > 0) or (name == "w" and a < 0):
            raise ShapeError(f"shape_size(): {name} must be a finite "
                             f"{'positive' if name == 'volume' else 'non-negative'} number, "
                             f"got {v!r}")
    return Functional("shape_size", _shape_size_fn, control=control, c_a=c_a, scale=scale,
                      metric=metric, control_params=control_params, target=target,
                      params={"w": np.float64(w), "T": np.float64(volume)})


def custom(density, *, name: str | None = None, params=None, control=None,
           c_a: float = 0.3, scale: bool = True, target=None, metric: str = "frozen",
           control_params=None) -> Functional:
    """A functional from a user's density for ONE simplex (protocol of :mod:`.densities`).

    ``density(J, gbar, detJ)`` -- or ``density(J, gbar, detJ, params)`` when
    ``params`` is given -- returns a scalar; ``J`` is the (d, d) Jacobian from
    the reference (or ``target``) simplex, ``gbar`` the (d, d) control metric or
    None, ``detJ`` the barrier denominator (> 0; the library returns +inf where
    the simplex is folded).  It then runs through every solver, ``untangle``,
    ``adapt`` (``control=``) and the CLI (``--functional module:function``).
    Example -- a TMOP-style shape + size combination::

        def shape_size(J, gbar, detJ, p):
            shape = jnp.sum(J * J) / (2 * detJ)            # >= 1, 1 iff a square
            size = 0.5 * (detJ + 1 / detJ)                 # >= 1, 1 iff unit size
            return shape + p["w"] * size

        fn = gj.functionals.custom(shape_size, params={"w": 0.5})
    """
    from .densities import takes_params
    if name is not None and not isinstance(name, str):
        raise ShapeError(f"custom(name=...) must be a string, got {type(name).__name__}")
    if not callable(density):
        raise ShapeError(f"custom() needs a callable density(J, gbar, detJ), got "
                         f"{type(density).__name__}")
    if takes_params(density) and params is None:
        raise ShapeError(f"density {getattr(density, '__name__', density)!r} takes params: "
                         "pass custom(density, params=...)")
    return Functional(name or getattr(density, "__name__", "custom"), density,
                      control=control, c_a=c_a, scale=scale, target=target,
                      metric=_metric_mode(metric, control),
                      control_params=control_params, params=params)


def target_references(mesh, simp: Simplices, target):
    """Reference edge matrices from a target description (see Functional).

    numpy for concrete targets (validated: a degenerate or inverted target cell
    is named); jnp when the target is traced (differentiated), checks skipped.
    """
    import jax.numpy as jnp
    from ..mesh import Mesh, is_traced
    if not isinstance(mesh, Mesh):
        raise ShapeError(f"target_references needs a gridjax Mesh, got {type(mesh).__name__}")
    if not isinstance(simp, Simplices):
        raise ShapeError(f"target_references needs the mesh's Simplices (gridjax.simplices"
                         f"(mesh)), got {type(simp).__name__}")
    d = simp.dim
    traced = is_traced(target.points if isinstance(target, Mesh) else target)
    xp = jnp if traced else np
    if isinstance(target, Mesh):
        if target.cells.shape != mesh.cells.shape or (target.cells != mesh.cells).any():
            raise ShapeError("target mesh must have the same cells as the mesh")
        verts = xp.asarray(target.points)[target.cells]          # (m, k, d)
    else:
        t = xp.asarray(target, dtype=np.float64) if traced else real_array("target", target)
        if t.shape == (len(simp), d, d):
            return t
        if t.shape == (d, d):
            return xp.broadcast_to(t, (len(simp), d, d))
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
    elif mesh.cell_type == "hexahedron":
        from ..hexahedra import TETRAHEDRA
        local = np.tile(TETRAHEDRA, (mesh.n_cells, 1))
    else:
        local = np.tile(np.arange(mesh.cells.shape[1]), (mesh.n_cells, 1))
    v = verts[simp.cell[:, None], local]                          # (S, d+1, d)
    C = xp.swapaxes(v[:, 1:] - v[:, :1], 1, 2)
    if traced:
        return C
    det = np.linalg.det(C)
    if (det <= 0).any():
        s = int(np.flatnonzero(det <= 0)[0])
        raise ShapeError(f"target shape of cell {int(simp.cell[s])} is degenerate or "
                         f"inverted (det = {det[s]:.3g})")
    return C
