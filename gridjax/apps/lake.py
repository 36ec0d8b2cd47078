"""Wind-induced circulation in a shallow lake: chapter 13 of Ivanenko's lectures.

The model of 13.3.1: depth-averaged velocities (u, v), depth h(x, y), free
surface level s, Coriolis parameter l_C = 2 omega sin(theta), bottom friction
r = C_f |u|, wind stress tau = C_W W |W|::

    u_t - l_C v = -g s_x - (r/h) u + tau_x/h
    v_t + l_C u = -g s_y - (r/h) v + tau_y/h
    (h u)_x + (h v)_y = 0,           u . n = 0 on the shore.

With the integral stream function h u = Psi_y, h v = -Psi_x (continuity holds
identically) the curl of the momentum equations eliminates s and gives (13.9)::

    d/dt div(grad Psi / h) + (l_C/h Psi_x)_y - (l_C/h Psi_y)_x + div(r/h^2 grad Psi)
        = (tau_x/h)_y - (tau_y/h)_x,        Psi = 0 on the shore (13.10).

Two corrections to the printed text, both checked by re-deriving (13.9) from the
momentum equations above (tests/test_lake.py does it symbolically by finite
differences):

* the friction coefficient is r/h^2, not the printed r/h: the friction term
  (r/h) u with u = Psi_y/h is r Psi_y/h^2; the units agree only so
  ([1/(h dt)] = [r/h^2] = 1/(m s), while [r/h] = 1/s);
* the wind stress is tau = C_W W |W|, not the printed C_W W sqrt(W_x + W_y)
  (not even defined for a west wind); |W| = sqrt(W_x^2 + W_y^2) as in (13.7d).

Implicit (backward Euler) in time; on the upper time level the elliptic
problem, multiplied by -1, is (11.1) with

    r_FEM = 1/(h dt) + r^n/h^2,   p_FEM = l_C/h,
    (f, v) = int grad Psi^n . grad v / (h dt) + int (tau_x/h) v_y - (tau_y/h) v_x,

solved by the upstream FEM (11.11) of chapter 11 (``gridjax.fem``): the
convection q = (-p_y, p_x) is the Coriolis term over varying depth.  The
friction r^n is lagged (taken from the previous level).  At a steady state the
1/dt terms cancel, so the steady circulation does not depend on dt.

Grids (13.3.2): "block-structured grids ... by the variational barrier method
... with condensation and orthogonalization near the boundary based on the
functional of the energy density": :func:`lake_grid` builds the harmonic grid
of the contour (uniform in the parameter) and, with ``adapt=True``, the
boundary-orthogonal grid of 9.4 under the two-metric functional of 9.5 with
the depth as control (cells condense where h varies fast, i.e. along the shore
shelf, where Psi varies fastest too).
"""
from __future__ import annotations

import dataclasses
import time
import warnings

import jax.numpy as jnp
import numpy as np
import scipy.sparse.linalg as spla

from ..errors import LakeError, NonFiniteError, ShapeError, count_arg, flag_arg, real_arg, real_array
from ..fem.assembly import assemble_system
from ..fem.pointwise import cell_areas, centres, edge_cells, gradient_at, locate
from ..fem.reference import QUADRATURES, _cell_geometry, _shape
from ..mesh import QuadMesh
from .bathymetry import Bathymetry, synthetic_bathymetry

__all__ = ["C_F", "C_W", "G", "OMEGA", "Circulation", "circulation", "lake_grid",
           "scaled_contour", "cell_velocities", "kinetic_energy", "boundary_flux",
           "compare"]

#: the book's parameter values (13.3.1): bottom friction, wind stress, gravity
C_F, C_W, G = 2.6e-3, 3.1e-6, 9.8
#: the Earth's angular velocity (rad/s)
OMEGA = 7.2921e-5


@dataclasses.dataclass(frozen=True)
class Circulation:
    """The result of :func:`circulation`.

    ``psi`` (n,) the integral stream function (m^3/s) at the nodes; ``velocity``
    (m, 2) the depth-averaged (u, v) (m/s) at the cell centres (``centres``);
    ``depth`` (n,) h at the nodes; ``energy`` (steps + 1,) the total kinetic
    energy int h |u|^2 / 2 dA (m^5/s^2, per unit density) at every time level;
    ``change`` (steps,) max |Psi^{n+1} - Psi^n| / max |Psi^{n+1}|; ``converged``:
    the change fell below ``tol`` (a steady state).
    """
    mesh: QuadMesh
    psi: np.ndarray
    velocity: np.ndarray
    centres: np.ndarray
    depth: np.ndarray
    energy: np.ndarray
    change: np.ndarray
    steps: int
    converged: bool
    dt: float
    seconds: float


def scaled_contour(points, size: float = 20e3) -> np.ndarray:
    """The contour moved to the origin and scaled so that its bounding box has
    diameter ``size`` (metres): the shipped outlines are in arbitrary units."""
    p = real_array("contour", points)
    if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 3:
        raise ShapeError(f"contour must be (k, 2) with k >= 3 points, got shape {p.shape}")
    if not np.isfinite(p).all():
        raise NonFiniteError(f"contour point {int(np.flatnonzero(~np.isfinite(p).all(1))[0])} "
                             "is not finite")
    real_arg("size (a length in metres)", size, positive=True, error=LakeError)
    lo, hi = p.min(0), p.max(0)
    if not np.hypot(*(hi - lo)) > 0:
        raise ShapeError("contour has no extent: all its points coincide")
    return (p - lo) * (size / float(np.hypot(*(hi - lo))))


def lake_grid(contour, shape=(33, 33), *, adapt: bool = False, control=None,
              c_a: float = 0.1, d0: float = 0.5, layers: int = 2, rounds: int = 10,
              polish: int = 20, name: str = "lake"):
    """A barrier grid of the water body inside ``contour`` (13.3.2).

    ``adapt=False``: the harmonic grid (4.10), uniform in the parameter, from the
    transfinite-interpolation start (untangled first where it folds).
    ``adapt=True``: then the boundary-orthogonal grid of 9.4 (first layers of
    height ``d0`` times the mean cell size, ``rounds`` minimisations) and, with a
    ``control`` (a JAX callable of the points such as a :class:`Raster` of a
    solution from :func:`~gridjax.apps.bathymetry.resample`, or the
    :class:`Bathymetry`), a minimisation of the two-metric functional of 9.5
    with that control and ``c_a``, then ``polish`` more 9.4 rounds without the
    control, whose interior targets are the adapted grid's own cells: they keep
    its condensation and restore the orthogonality that the 9.5 round loses
    where the resampled control's gradient is not normal to the shore.
    Measured on the 15 shipped outlines at 25 x 25 (median angle off orthogonal
    at the shore): the 9.4 rounds are a proximal-point iteration that reaches
    its targets slowly (Jyvasjarvi: 3.3 deg after 3 rounds, 1.1 after 10); the
    9.5 round took grijalva_channel from 2.1 to 8.8 deg, 10 polishing rounds
    back to 2.1 and the default 20 to 1.9; on Jyvasjarvi at 17 x 17 the polish
    changed the error of Psi against a 49 x 49 reference from 0.271 to 0.272
    (L2).  Returns the mesh.
    """
    from .. import domains, functionals, is_unfolded, optimize, untangle
    from ..solvers.sparse_newton import backends

    flag_arg("adapt", adapt)
    if control is not None and not callable(control):
        raise LakeError(f"control must be None or a JAX callable of the points (e.g. a "
                        f"Raster), got {type(control).__name__}")
    real_arg("c_a", c_a, nonneg=True, error=LakeError)
    real_arg("d0", d0, positive=True, error=LakeError)
    count_arg("layers", layers, least=1, error=LakeError)
    count_arg("rounds", rounds, least=1, error=LakeError)
    count_arg("polish", polish, least=0, error=LakeError)
    dom = domains.from_contour(contour, name=name)
    mesh = dom.tfi(shape)
    if not is_unfolded(mesh):
        mesh = untangle(mesh).mesh
    mesh = optimize(mesh, functionals.harmonic(), solver="newton", tol=1e-9,
                    max_iter=200).mesh
    if not adapt:
        return mesh
    h = float(np.sqrt(abs(dom.signed_area()) / ((shape[0] - 1) * (shape[1] - 1))))
    height = d0 * h
    for _ in range(6):
        # a direct sparse factorisation: the adapted cells of a thin channel make
        # the Hessian so ill-conditioned that the default Newton-CG (at most 200
        # CG steps) converges linearly (grijalva_channel: 1426 Newton iterations,
        # 28 s, not converged; CHOLMOD: 19 iterations, 0.1 s)
        direct = next(b for b in backends() if b != "amg")
        run = dict(solver="newton", tol=1e-9, max_iter=500, linear_solver=direct)
        try:
            out = functionals.orthogonalize(mesh, height, layers, rounds=rounds,
                                            control=control, c_a=c_a, **run).mesh
            if control is not None and polish:
                out = functionals.orthogonalize(out, height, layers, rounds=polish,
                                                **run).mesh
            return out
        except ShapeError as err:
            # the offset targets of 9.4 invert where the shore turns sharply inwards
            # within d0: a thinner first layer fits
            if "target shape" not in str(err):
                raise
            height *= 0.5
            warnings.warn(f"lake_grid: {err}; first-layer height halved to "
                          f"{height / h:.3g} mean cell sizes", stacklevel=2)
    raise ShapeError(f"lake_grid: no first-layer height down to {height / h:.3g} mean "
                     "cell sizes gives valid 9.4 targets on this contour")


def shore_angles(mesh) -> np.ndarray:
    """|angle - 90 deg| between the first grid line and the shore at every boundary
    node but the four block corners and their neighbours (where a four-sided grid
    of a smooth contour cannot be orthogonal), from
    :func:`gridjax.functionals.orthogonal.boundary_layer`."""
    from ..functionals.orthogonal import boundary_layer

    return np.concatenate([np.abs(v["angle"][2:-2] - 90.0)
                           for v in boundary_layer(mesh).values()])


def _wind_at(wind, x, y):
    if callable(wind):
        W = wind(x, y)
        Wx, Wy = (jnp.broadcast_to(jnp.asarray(w, jnp.float64), jnp.shape(x)) for w in W)
    else:
        try:
            w = real_array("wind", wind)
        except ShapeError:                            # strings, complex: the message below
            w = np.full(0, np.nan)
        if w.shape != (2,) or not np.isfinite(w).all():
            raise LakeError(f"wind must be (W_x, W_y) in m/s or a callable of (x, y), "
                            f"got {wind!r}")
        Wx, Wy = (jnp.full(jnp.shape(x), v) for v in w)
    return Wx, Wy


def _cells_xy(mesh):
    c = np.asarray(mesh.cells)
    return c, mesh.points[c, 0], mesh.points[c, 1]


def wind_load(mesh, depth, wind, C_w=C_W):
    """(n,) load of the wind curl: int (tau_x/h) v_y - (tau_y/h) v_x for every
    nodal shape function v (the weak form of (tau_x/h)_y - (tau_y/h)_x with v = 0
    on the shore), by 2 x 2 Gauss points, h and W at those points."""
    C_w = float(real_arg("C_w (wind stress coefficient)", C_w, nonneg=True, error=LakeError))
    _check_mesh_depth(mesh, depth)
    cells, X, Y = _cells_xy(mesh)
    xi, eta, w = QUADRATURES["gauss"]
    N = _shape(xi, eta)[0]                                              # (G, 4)
    J, gx, gy = _cell_geometry(jnp.asarray(X), jnp.asarray(Y), xi, eta)     # (m, G[, 4])
    xg, yg = jnp.asarray(X) @ N.T, jnp.asarray(Y) @ N.T                      # (m, G)
    Wx, Wy = _wind_at(wind, xg, yg)
    speed = jnp.sqrt(Wx ** 2 + Wy ** 2)
    h = depth(xg, yg)
    tx, ty = C_w * Wx * speed / h, C_w * Wy * speed / h
    local = jnp.einsum("mg,mga->ma", w * J * tx, gy) - jnp.einsum("mg,mga->ma", w * J * ty, gx)
    return np.bincount(cells.ravel(), np.asarray(local).ravel(), minlength=mesh.n_nodes)


def _check_mesh_depth(mesh, depth):
    """LakeError unless ``mesh`` is a QuadMesh and ``depth`` a callable."""
    if not isinstance(mesh, QuadMesh):
        raise LakeError(f"needs the lake's gridjax QuadMesh, got {type(mesh).__name__}")
    _check_depth(depth)


def _check_depth(depth):
    if not callable(depth):
        raise LakeError(f"depth must be a callable depth(x, y) (e.g. a Bathymetry), got "
                        f"{type(depth).__name__}")


def _centre_depth(mesh, depth):
    """The cell centres x(1/2, 1/2) (m, 2) (the vertex mean of a bilinear cell) and
    the depth there."""
    _check_mesh_depth(mesh, depth)
    _, X, Y = _cells_xy(mesh)
    xc = np.stack([X.mean(1), Y.mean(1)], 1)
    return xc, np.asarray(depth(xc[:, 0], xc[:, 1]))


def _velocities(mesh, psi, hc):
    g = gradient_at(mesh, psi, where=centres(mesh))
    return np.stack([g[:, 1] / hc, -g[:, 0] / hc], 1)


def _energy(vel, hc, area):
    return float(0.5 * (hc * (vel ** 2).sum(1) * area).sum())


def cell_velocities(mesh, psi, depth):
    """Depth-averaged (u, v) (m, 2) at the cell centres and the centres (m, 2):
    h u = Psi_y, h v = -Psi_x from the bilinear Psi of each cell (11.1)."""
    xc, hc = _centre_depth(mesh, depth)
    return _velocities(mesh, psi, hc), xc


def kinetic_energy(mesh, psi, depth) -> float:
    """int h |u|^2 / 2 dA = int |grad Psi|^2 / (2 h) dA (cell-centre rule)."""
    _, hc = _centre_depth(mesh, depth)
    return _energy(_velocities(mesh, psi, hc), hc, cell_areas(mesh))


def _nodal_speed(mesh, vel, a):
    """|u| at the nodes: mean of the cells around each node weighted by their areas a."""
    cells = np.asarray(mesh.cells)
    s = np.sqrt((vel ** 2).sum(1))
    num = np.bincount(cells.ravel(), np.repeat(a * s, 4), minlength=mesh.n_nodes)
    den = np.bincount(cells.ravel(), np.repeat(a, 4), minlength=mesh.n_nodes)
    return num / np.where(den == 0, 1.0, den)


def _check_params(dt, max_steps, tol, latitude, C_f, C_w, omega):
    for name, v in (("dt", dt), ("tol", tol), ("C_f", C_f), ("C_w", C_w)):
        real_arg(name, v, positive=True, error=LakeError)
    count_arg("max_steps", max_steps, least=1, error=LakeError)
    if not -90 <= real_arg("latitude", latitude, error=LakeError) <= 90:
        raise LakeError(f"latitude must be in [-90, 90] degrees, got {latitude!r}")
    real_arg("omega", omega, error=LakeError)


def circulation(mesh: QuadMesh, depth, *, wind=(10.0, 0.0), latitude: float = 46.0,
                dt: float = 3600.0, max_steps: int = 2000, tol: float = 1e-7,
                psi0=None, scheme: str = "upstream", C_f: float = C_F, C_w: float = C_W,
                omega: float = OMEGA) -> Circulation:
    """Integrate (13.9), (13.10) implicitly in time from ``psi0`` (default: rest)
    until the relative change of Psi per step is below ``tol`` (a steady state)
    or ``max_steps``.

    ``depth``: :class:`Bathymetry` (or any JAX callable ``h(x, y)`` > 0), read at
    the grid's points (13.3.1); ``wind``: (W_x, W_y) m/s or a callable
    ``(x, y) -> (W_x, W_y)``; ``latitude`` in degrees; ``dt`` seconds; ``scheme``:
    "upstream" (11.11, the book's) or "standard" (11.4).  The grid must be
    unfolded and convex (any barrier grid is).
    """
    if not isinstance(mesh, QuadMesh):
        raise LakeError(f"circulation needs a QuadMesh, got {type(mesh).__name__}")
    if not callable(depth):
        raise LakeError("depth must be a Bathymetry or a callable h(x, y)")
    _check_params(dt, max_steps, tol, latitude, C_f, C_w, omega)
    # Python ints (2**70) would overflow as jit arguments; floats do not
    dt, tol, latitude, C_f, C_w, omega = map(float, (dt, tol, latitude, C_f, C_w, omega))
    t0 = time.perf_counter()
    x = np.asarray(mesh.points)
    h = np.asarray(depth(jnp.asarray(x[:, 0]), jnp.asarray(x[:, 1])), np.float64)
    bad = np.flatnonzero(~(np.isfinite(h) & (h > 0)))
    if bad.size:
        k = int(bad[0])
        raise LakeError(f"depth at node {k} ({x[k, 0]:.6g}, {x[k, 1]:.6g}) is {h[k]}: "
                        "every depth must be finite and > 0")
    l_c = 2.0 * omega * np.sin(np.radians(latitude))
    inv_hdt = 1.0 / (h * dt)
    # the mass matrix-like part: A with coefficient 1/(h dt), applied to Psi^n
    first = assemble_system(mesh, r=inv_hdt, scheme="standard")
    A_m = first.scipy("A")
    dirichlet = np.asarray(first.dirichlet)
    b_wind = wind_load(mesh, depth, wind, C_w)
    psi = (np.zeros(mesh.n_nodes) if psi0 is None
           else real_array("psi0", psi0).reshape(-1).copy())
    if psi.shape != (mesh.n_nodes,) or not np.isfinite(psi).all():
        raise LakeError(f"psi0 must be {mesh.n_nodes} finite nodal values")
    psi = np.where(dirichlet, 0.0, psi)
    # the grid and the depth do not change: centres, their depth and the areas once
    xc, hc = _centre_depth(mesh, depth)
    area = cell_areas(mesh)
    vel = _velocities(mesh, psi, hc)
    energy = [_energy(vel, hc, area)]
    change = []
    converged = False
    for _ in range(int(max_steps)):
        r = C_f * _nodal_speed(mesh, vel, area)
        system = assemble_system(mesh, r=inv_hdt + r / h ** 2, p=l_c / h, scheme=scheme)
        rhs = np.asarray(system.rhs) + np.where(dirichlet, 0.0, A_m @ psi + b_wind)
        new = spla.spsolve(system.scipy("system").tocsc(), rhs)
        scale = np.abs(new).max()
        change.append(float(np.abs(new - psi).max() / (scale if scale > 0 else 1.0)))
        psi = new
        vel = _velocities(mesh, psi, hc)
        energy.append(_energy(vel, hc, area))
        if change[-1] < tol:
            converged = True
            break
    return Circulation(mesh, psi, vel, xc, h, np.asarray(energy), np.asarray(change),
                       len(change), converged, float(dt), time.perf_counter() - t0)


def _check_result(r, name):
    if not isinstance(r, Circulation):
        raise LakeError(f"{name} must be a Circulation (what circulation() returns), got "
                        f"{type(r).__name__}")


def boundary_flux(result: Circulation):
    """(net, gross): the net outflow oint h u . n ds through the shore of the
    recovered cell-centre velocities (each boundary edge with the velocity and
    depth of its cell), and the transport scale max Psi - min Psi (m^3/s).
    Exact mass conservation is net = 0; the recovered velocities meet it to
    discretisation error."""
    _check_result(result, "result")
    mesh = result.mesh
    cells = np.asarray(mesh.cells)
    edges, left, right = edge_cells(mesh)
    on_b = right < 0
    a, b = edges[on_b, 0], edges[on_b, 1]
    dx = mesh.points[b] - mesh.points[a]
    normal_ds = np.stack([dx[:, 1], -dx[:, 0]], 1)          # outward for a ccw cell
    c = left[on_b]
    h = np.asarray(result.depth)[cells[c]].mean(1)
    net = float((h * (result.velocity[c] * normal_ds).sum(1)).sum())
    return net, float(result.psi.max() - result.psi.min())


def compare(result: Circulation, reference: Circulation, depth):
    """Errors of ``result`` against ``reference`` (a run on a finer grid of the
    same lake): {"psi_max", "psi_l2", "velocity_max", "velocity_l2"}, each
    relative to the reference's max |Psi| or max |u|.  Psi at the nodes of
    ``result`` (L2 weighted by the nodal area), the velocity at its cell
    centres; the reference is evaluated by point location on its grid."""
    from ..fem.pointwise import evaluate

    _check_result(result, "result")
    _check_result(reference, "reference")
    _check_depth(depth)
    ref_mesh = reference.mesh
    x = result.mesh.points
    ref_psi = evaluate(ref_mesh, reference.psi, x)
    cells = np.asarray(result.mesh.cells)
    w = np.bincount(cells.ravel(), np.repeat(cell_areas(result.mesh) / 4, 4),
                    minlength=result.mesh.n_nodes)
    e = result.psi - ref_psi
    s = np.abs(reference.psi).max()
    loc = locate(ref_mesh, result.centres)
    g = gradient_at(ref_mesh, reference.psi, where=loc)
    h = np.asarray(depth(result.centres[:, 0], result.centres[:, 1]))
    ref_vel = np.stack([g[:, 1] / h, -g[:, 0] / h], 1)
    ev = np.sqrt(((result.velocity - ref_vel) ** 2).sum(1))
    sv = np.sqrt((reference.velocity ** 2).sum(1)).max()
    a = cell_areas(result.mesh)
    return {"psi_max": float(np.abs(e).max() / s),
            "psi_l2": float(np.sqrt((w * e ** 2).sum() / (w * ref_psi ** 2).sum())),
            "velocity_max": float(ev.max() / sv),
            "velocity_l2": float(np.sqrt((a * ev ** 2).sum()
                                         / (a * (ref_vel ** 2).sum(1)).sum()))}


def water_body(name: str, size: float = 20e3, **bathymetry):
    """(contour in metres, synthetic :class:`Bathymetry`) of a shipped water body
    (``gridjax.domains.water_bodies()``), its bounding box ``size`` metres across."""
    from ..domains import water_body as _wb

    contour = scaled_contour(_wb(name), size)
    return contour, synthetic_bathymetry(contour, **bathymetry)


__all__ += ["water_body", "wind_load", "LakeError", "Bathymetry"]


def adapt_to_circulation(contour, shape, depth, *, c_a: float = 0.1, d0: float = 0.5,
                         layers: int = 2, rounds: int = 10, polish: int = 20,
                         raster: int = 129,
                         **circulation_options):
    """The loop of 13.3.2 once: the uniform-parameter grid and its steady
    circulation, then the boundary-orthogonal grid (9.4) condensed where that
    circulation's Psi varies fast (9.5, the solution resampled to a raster as a
    JAX control, ``c_a``).  Returns (uniform mesh, its Circulation, adapted mesh);
    run :func:`circulation` on the adapted mesh for the final result."""
    from .bathymetry import resample

    uniform = lake_grid(contour, shape)
    first = circulation(uniform, depth, **circulation_options)
    control = resample(uniform, first.psi, n=raster)
    adapted = lake_grid(contour, shape, adapt=True, control=control, c_a=c_a, d0=d0,
                        layers=layers, rounds=rounds, polish=polish)
    return uniform, first, adapted


__all__ += ["adapt_to_circulation", "shore_angles"]
