"""Free-surface flow of an inviscid incompressible fluid on a moving barrier grid:
chapter 14 of Ivanenko's lectures (14.2-14.8), for a tank with walls
(:func:`sloshing_tank`) or a channel with an inflow and an outflow end over a
weir or a roller gate (:func:`overflow_channel`, :func:`broad_crested_weir`,
:func:`roller_gate`), and a free top surface.

Unknowns as in 14.4: velocities (u, v) constant in every cell, pressure p at
the nodes (bilinear isoparametric elements).  One time step tau:

1. **free surface (14.5)** -- the normal velocity of every surface edge is the
   velocity of its cell projected on the edge's outward normal; a surface node
   moves with the half-sum of the normal velocity vectors of its two edges (the
   end nodes with their one edge, kept on the walls); the nodes are then
   redistributed along the new surface to the initial spacing (proportionally
   to the arc length, which suppresses the spurious oscillation the book
   mentions), and an edge steeper than the limit angle (cos = 0.01) has its
   right end shifted back to that angle (wave breakdown).  That rule leaks
   mass: the continuity of cell-constant velocities holds only weakly, at the
   nodes, and a surface node's share of the fluid can fill or drain while its
   edges' normal velocities vanish (a steady weir surface lets 14 % of the
   discharge through, measured).  ``kinematics="weak"`` (the default) moves
   each surface node along its normal at the rate that absorbs the weak
   divergence at the node instead -- the discrete (14.2d) --, which conserves
   the fluid (sloshing: the period 0.13 % off linear theory at 21 x 11 nodes
   where the book's rule is 4.1 % long); ``"book"`` is the rule above.  An inflow
   end keeps its surface node at the prescribed level y_l (14.2b);
2. **grid** -- the wall nodes are spread between the bottom and the new surface
   corners as initially, and :func:`gridjax.moving.move_boundary` re-optimises
   the interior by the barrier method from the previous grid (never folded);
3. **stage 1 (14.4)** -- transport with the velocity relative to the moving
   grid, u - w (w the cell-edge velocity), by the first-order upwind
   (Godunov-type) scheme in the non-conservative form that keeps a uniform
   field exactly, plus gravity: u~ = u^n - tau (u - w) . grad u - tau g e_y;
4. **stage 2 (14.5), (14.7)** -- (tau/rho) div grad p = div u~ in the weak form
   (tau/rho) int grad p . grad psi = int u~ . grad psi, by the vertex-quadrature
   FEM of chapter 11 (:func:`gridjax.fem.assemble_system`), p = 0 (the
   atmosphere) on the free surface; the walls' dp/dn = (rho/tau) u~ . n is the
   natural condition of that weak form (impermeability of u^{n+1}); on the
   inflow and outflow ends the flux of u~ leaves the right-hand side, so
   that dp/dn = 0 there (14.2b, c);
5. **stage 3 (14.6), (14.8)** -- u^{n+1} = u~ - (tau/rho) grad p at the cell centre
   (xi = eta = 1/2).

What is not here: the separation condition (14.2f) and the free-falling jet
beyond the roller (the channel ends where the flow is supercritical, before
the book's separation point), the underflow below a hoisted roller (Table
14.2), and the Riemann solver of [57] (the upwind transport above is its
first-order linear counterpart).
"""
from __future__ import annotations

import dataclasses
import time

import numpy as np
import scipy.sparse.linalg as spla

from ..errors import GridError, ShapeError, choice_arg, count_arg, real_arg, real_array
from ..fem.assembly import assemble_system
from ..fem.pointwise import cell_areas, centres, edge_cells, gradient_at
from ..mesh import QuadMesh

__all__ = ["Tank", "TankState", "sloshing_tank", "step", "run", "linear_sloshing_period"]

RHO, G = 1000.0, 9.81
#: the wave-breakdown limit of 14.5: cos of the largest angle of a surface edge
COS_LIMIT = 0.01


def linear_sloshing_period(length, depth, mode=1, g=G):
    """Linear theory: omega^2 = g k tanh(k H), k = mode pi / L; the period 2 pi/omega."""
    args = {}
    for name, v in (("length", length), ("depth", depth), ("g", g), ("mode", mode)):
        a = real_array(f"the tank's {name}", v)        # arrays: element-wise
        if isinstance(v, (bool, np.bool_)) or a.size == 0 or \
                not (np.isfinite(a) & (a > 0)).all():
            raise GridError(f"the tank's {name} must be > 0 and finite, got {v!r:.80}")
        args[name] = a
    if not np.array_equal(args["mode"], np.round(args["mode"])):
        raise GridError(f"mode must be an integer >= 1, got {mode!r:.80}")
    k = args["mode"] * np.pi / args["length"]
    T = 2 * np.pi / np.sqrt(args["g"] * k * np.tanh(k * args["depth"]))
    return float(T) if T.ndim == 0 else T


@dataclasses.dataclass
class TankState:
    """``mesh`` (structured, j = j* the free surface), ``velocity`` (m, 2) cell
    velocities, ``pressure`` (n,), ``time``; ``iterations`` per step of the grid
    solver (a list)."""
    mesh: QuadMesh
    velocity: np.ndarray
    pressure: np.ndarray
    time: float = 0.0
    iterations: list = dataclasses.field(default_factory=list)


@dataclasses.dataclass(frozen=True)
class Tank:
    """A tank between the walls x = x0 and x = x1 over the bottom row j = 1 of a
    structured grid; its top row j = j* is the free surface.  ``spacing``: the
    initial relative arc-length positions of the surface nodes (0 ... 1), and
    ``wall``: the initial relative heights of the wall nodes.  With
    ``inlet_level`` and ``outlet`` the ends are an inflow and an outflow
    boundary instead of walls (a channel, :func:`overflow_channel`)."""
    shape: tuple
    x0: float
    x1: float
    spacing: np.ndarray
    wall: np.ndarray
    rho: float = RHO
    g: float = G
    #: the free-surface level y_l prescribed at the left end x = x0, which is
    #: then an inflow boundary with dp/dn = 0 (14.2b); None: a wall
    inlet_level: float | None = None
    #: the right end x = x1 is an outflow boundary with dp/dn = 0 (14.2c)
    outlet: bool = False
    #: the surface nodes' velocity: "book" (14.5: the half-sum of the normal
    #: velocities of the two edges, each its cell's velocity projected), or
    #: "weak": along the node's normal, at the rate that absorbs the weak
    #: divergence of its share of the fluid, so that the discrete continuity
    #: holds at the surface nodes too and a steady surface leaks no mass
    kinematics: str = "weak"
    #: the surface nodes' x (a channel: above the bed's nodes), or None: the
    #: relative arc lengths ``spacing``
    columns: np.ndarray | None = None


def _shape_arg(shape):
    """(i*, j*): columns and rows of a structured grid, each at least 3."""
    if not isinstance(shape, (tuple, list)) or len(shape) != 2:
        raise ShapeError(f"shape must be (i*, j*), got {shape!r:.80}")
    return tuple(count_arg(f"shape[{k}]", v, least=3, error=ShapeError)
                 for k, v in enumerate(shape))


def _kinematics(kinematics):
    return choice_arg("kinematics", kinematics, ("book", "weak"), error=GridError)


def sloshing_tank(length=1.0, depth=0.5, amplitude=0.005, shape=(41, 21), mode=1, *,
                  kinematics="weak"):
    """The tank [0, L] x [-H, eta] with the surface eta = a cos(mode pi x / L) at
    rest, on a barrier grid; returns (Tank, TankState)."""
    ni, nj = _shape_arg(shape)
    for name, v in (("length", length), ("depth", depth)):
        real_arg(f"the tank's {name}", v, positive=True, error=GridError)
    count_arg("mode", mode, least=1, error=GridError)
    real_arg("amplitude", amplitude, error=GridError)
    if not (0 < abs(amplitude) < depth):
        raise GridError(f"need 0 < |amplitude| < depth, got {amplitude}, {depth}")
    length, depth, amplitude = float(length), float(depth), float(amplitude)
    x = np.linspace(0.0, length, ni)
    eta = amplitude * np.cos(mode * np.pi * x / length)
    s = np.linspace(0.0, 1.0, nj)
    grid = np.stack([np.broadcast_to(x[:, None], (ni, nj)),
                     -depth + (depth + eta)[:, None] * s[None, :]], -1)
    mesh = QuadMesh.structured(grid)
    from .. import optimize
    mesh = optimize(mesh, solver="newton", tol=1e-10, max_iter=100).mesh
    tank = Tank((ni, nj), 0.0, float(length), _arc(mesh.grid()[:, -1]),
                np.linspace(0.0, 1.0, nj), kinematics=_kinematics(kinematics))
    state = TankState(mesh, np.zeros((mesh.n_cells, 2)), np.zeros(mesh.n_nodes))
    return tank, state


def critical_depth_discharge(head, g=G):
    """Critical-depth theory of a broad-crested weir: the discharge per unit
    width q = sqrt(g) (2 H / 3)^{3/2} for the head H above the crest (the
    depth on the crest is critical, y_c = 2 H / 3, where the specific energy
    H = y + q^2 / (2 g y^2) is least)."""
    head, g = (float(real_arg(name, v, positive=True, error=GridError))
               for name, v in (("head", head), ("g", g)))
    return float(np.sqrt(g) * (2.0 * head / 3.0) ** 1.5)


def _hydraulic_depth(q, energy, subcritical, g):
    """The depth y with y + q^2 / (2 g y^2) = energy on the sub- or
    supercritical branch (bisection; the critical depth where energy is below
    the branches' meeting point)."""
    yc = (q * q / g) ** (1.0 / 3.0)
    e = lambda y: y + q * q / (2 * g * y * y) - energy
    lo, hi = (np.full_like(energy, yc), np.maximum(energy, yc)) if subcritical else \
        (np.full_like(energy, 1e-3 * yc), np.full_like(energy, yc))
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        go_up = (e(mid) < 0) == subcritical        # sub: e rises with y; super: falls
        lo, hi = np.where(go_up, mid, lo), np.where(go_up, hi, mid)
    return np.where(energy > 1.5 * yc, 0.5 * (lo + hi), yc)


def overflow_channel(x, bed, level, *, rows=9, start=1.0, tau=0.005, kinematics="weak"):
    """Flow over a bed ``bed`` (the bed heights at the grid's columns ``x``,
    increasing) with the free-surface level ``level`` held at the inlet x[0]
    (14.2b) and a free outflow at x[-1] (14.2c); ``rows`` grid rows between
    the bed and the surface.

    The start (not at rest, as 14.6 advises): the surface of one-dimensional
    hydraulics for the critical discharge over the bed's highest point (with
    the approach velocity's head; subcritical up to that point, supercritical
    after), the velocity q/y in every column times ``start`` (so 0.8 starts 20 %
    slow), tilted with the bed and surface slopes and made divergence-free by
    one projection (stages 2-3 with the time step ``tau``); the interior grid
    optimised (harmonic, barrier Newton).  Returns (Tank, TankState)."""
    x, z = real_array("x", x, finite=True), real_array("bed", bed, finite=True)
    if x.ndim != 1 or x.shape != z.shape or len(x) < 3:
        raise ShapeError(f"x and bed must be 1-D of one length >= 3, got {x.shape}, {z.shape}")
    if not (np.diff(x) > 0).all():
        raise GridError(f"x must increase: x[{int(np.flatnonzero(np.diff(x) <= 0)[0]) + 1}] "
                        "does not")
    nj = count_arg("rows", rows, least=3, most=100_000, error=ShapeError)
    level = real_arg("level", level, error=GridError)
    for name, v in (("start", start), ("tau", tau)):
        real_arg(name, v, positive=True, error=GridError)
    kinematics = _kinematics(kinematics)
    top = np.isclose(z, z.max(), rtol=0, atol=1e-12 * (1 + abs(z).max()))
    crest = 0.5 * (x[top].min() + x[top].max())
    if not (z[0] < level and z.max() < level):
        raise GridError(f"level {level} must be above the bed at the inlet and the crest "
                        f"(bed {z[0]:.6g} and {z.max():.6g})")
    q, energy = 0.0, level
    for _ in range(50):                          # the approach velocity's head
        q = critical_depth_discharge(energy - z.max())
        energy = level + (q / (level - z[0])) ** 2 / (2 * G)
    y = np.where(x <= crest, _hydraulic_depth(q, energy - z, True, G),
                 _hydraulic_depth(q, energy - z, False, G))
    y[0] = level - z[0]
    ni = len(x)
    s = np.linspace(0.0, 1.0, nj)
    grid = np.stack([np.broadcast_to(x[:, None], (ni, nj)),
                     z[:, None] + y[:, None] * s[None, :]], -1)
    grid[0, -1, 1] = level                       # exactly, as each step keeps it
    mesh = QuadMesh.structured(grid)
    from .. import optimize
    mesh = optimize(mesh, solver="newton", tol=1e-10, max_iter=100).mesh
    tank = Tank((ni, nj), float(x[0]), float(x[-1]), _arc(mesh.grid()[:, -1]),
                np.linspace(0.0, 1.0, nj), inlet_level=float(level), outlet=True,
                kinematics=kinematics, columns=x.copy())
    g = mesh.grid()
    c = 0.25 * (g[:-1, :-1] + g[1:, :-1] + g[:-1, 1:] + g[1:, 1:])   # (ni-1, nj-1, 2)
    ym = 0.5 * (y[:-1] + y[1:])
    u = start * q / ym
    slope_b, slope_t = np.diff(z) / np.diff(x), np.diff(z + y) / np.diff(x)
    frac = (c[..., 1] - 0.5 * (z[:-1] + z[1:])[:, None]) / ym[:, None]
    v = u[:, None] * (slope_b[:, None] * (1 - frac) + slope_t[:, None] * frac)
    ut = np.stack([np.broadcast_to(u[:, None], v.shape), v], -1)
    ut = ut.transpose(1, 0, 2).reshape(-1, 2)    # cells i + j (ni - 1)
    vel, _ = _project(tank, mesh, ut, tau)
    return tank, TankState(mesh, vel, np.zeros(mesh.n_nodes))


def broad_crested_weir(head=0.1, crest_height=0.3, crest_length=0.8, *, drop=0.1,
                       shape=(61, 9), **options):
    """:func:`overflow_channel` over a broad-crested weir with the level
    ``crest_height + head`` at the inlet: the bed rises from 0 by a cosine ramp
    of length 2 ``crest_height`` to the flat crest of length ``crest_length``,
    falls by ``drop`` over 2 ``drop`` and runs flat for 3 ``crest_height`` to the
    outlet; the inlet is 4 (``crest_height`` + ``head``) upstream of the ramp;
    ``shape`` = (columns, rows), the columns evenly spaced."""
    ni, nj = _shape_arg(shape)
    for name, v in (("head", head), ("crest_height", crest_height),
                    ("crest_length", crest_length)):
        real_arg(name, v, positive=True, error=GridError)
    real_arg("drop", drop, error=GridError)
    if not 0.0 <= drop < crest_height:
        raise GridError(f"need 0 <= drop < crest_height, got {drop}, {crest_height}")
    P, H = float(crest_height), float(head)
    ends = np.cumsum([4 * (P + H), 2 * P, float(crest_length), max(2 * drop, 1e-9 * P),
                      3 * P])
    x = np.linspace(0.0, ends[-1], ni)
    ramp = lambda t: 0.5 - 0.5 * np.cos(np.pi * np.clip(t, 0.0, 1.0))
    z = P * ramp((x - ends[0]) / (ends[1] - ends[0])) \
        - drop * ramp((x - ends[2]) / (ends[3] - ends[2]))
    return overflow_channel(x, z, P + H, rows=nj, **options)


#: Table 14.1: the roller gate's runoff rating, head above the crest (m) ->
#: discharge (m^3/s), of the dam's two 30 m spans
TABLE_14_1 = ((0.15, 7.0), (0.20, 11.0), (0.25, 15.0), (0.30, 20.0), (0.35, 26.0),
              (0.40, 32.0), (0.45, 38.0), (0.50, 44.6))
#: the Rublevskii Dam's overflow width: two spans of 30 m (14.1)
DAM_WIDTH = 60.0


def _stretched(x0, x1, n, first):
    """n + 1 points from x1 down to x0, the first gap ``first`` and the gaps
    growing geometrically (a bisection for the growth rate)."""
    L = x1 - x0
    if first * n >= L:
        return np.linspace(x1, x0, n + 1)
    lo, hi = 1e-9, 50.0
    for _ in range(200):
        b = 0.5 * (lo + hi)
        gap = L * np.expm1(b / n) / np.expm1(b)
        lo, hi = (b, hi) if gap > first else (lo, b)
    t = np.arange(n + 1) / n
    return x1 - L * np.expm1(b * t) / np.expm1(b)


def roller_gate(head, *, diameter=3.1, upstream=10.0, leaf_angle=45.0, release_angle=40.0,
                drop=1.0, shape=(101, 9), crest_columns=0.6, **options):
    """:func:`overflow_channel` for the runoff over the crest of a roller gate
    (14.1, Fig. 14.4): a cylinder of ``diameter`` 3.1 m resting on the sill,
    the headwater ``head`` above its crest held ``upstream`` = 10 m from its axis
    (as in 14.1).  The bed: the sill (one diameter below the crest), the
    headwater leaf as the tangent to the roller ``leaf_angle`` degrees before the
    crest, the roller's arc, and past ``release_angle`` degrees the tangent down
    by ``drop``, where the outflow leaves (the free-falling jet of Fig. 14.4
    beyond the separation point is not modelled: the flow is supercritical
    there and does not act back on the discharge).  ``shape`` = (columns,
    rows): ``crest_columns`` of the columns evenly spaced from one radius
    before the axis to the outlet, the rest stretched geometrically upstream.
    Returns (Tank, TankState)."""
    for name, v in (("head", head), ("diameter", diameter), ("upstream", upstream),
                    ("drop", drop), ("crest_columns", crest_columns)):
        real_arg(name, v, positive=True, error=GridError)
    for name, v in (("leaf_angle", leaf_angle), ("release_angle", release_angle)):
        real_arg(name, v, error=GridError)
        if not 5.0 <= v <= 85.0:
            raise GridError(f"{name} must be 5 ... 85 degrees, got {v}")
    ni, nj = _shape_arg(shape)
    R = 0.5 * float(diameter)
    if not (crest_columns < 1 and upstream > 2 * R):
        raise GridError(f"need crest_columns < 1 and upstream > the diameter, got "
                        f"{crest_columns}, {upstream}")
    phi, rel = np.radians(leaf_angle), np.radians(release_angle)
    x_end = R * np.sin(rel) + drop / np.tan(rel)
    nc = min(max(int(round(crest_columns * (ni - 1))), 2), ni - 2)   # >= 1 upstream gap
    xc = np.linspace(-R, x_end, nc + 1)
    xu = _stretched(-float(upstream), -R, ni - 1 - nc, xc[1] - xc[0])[::-1]
    x = np.r_[xu[:-1], xc]
    return overflow_channel(x, _roller_bed(x, R, phi, rel), R + float(head), rows=nj,
                            **options)


def _roller_bed(x, R, phi, rel):
    """The bed of :func:`roller_gate` (the roller's axis at the origin): the
    sill y = -R, the leaf tangent to the roller at ``phi`` before the crest,
    the arc, and the tangent at ``rel`` past the crest."""
    x_leaf = -R * np.sin(phi) - R * (1 + np.cos(phi)) / np.tan(phi)   # the leaf meets the sill
    x_rel = R * np.sin(rel)
    arc = np.sqrt(np.maximum(R * R - x * x, 0.0))
    return np.select([x <= x_leaf, x < -R * np.sin(phi), x <= x_rel],
                     [np.full_like(x, -R), R * np.cos(phi) + np.tan(phi) * (x + R * np.sin(phi)),
                      arc], R * np.cos(rel) - np.tan(rel) * (x - x_rel))


def _arc(poly):
    d = np.r_[0.0, np.cumsum(np.hypot(*np.diff(poly, axis=0).T))]
    return d / d[-1]


def _resample(poly, rel):
    """Points at relative arc lengths ``rel`` along the polyline."""
    s = _arc(poly)
    return np.stack([np.interp(rel, s, poly[:, 0]), np.interp(rel, s, poly[:, 1])], 1)


def _limit_angles(poly):
    """Shift right ends of edges steeper than the limit angle (14.5)."""
    out = poly.copy()
    for k in range(len(out) - 1):              # sequential: each edge after the last
        d = out[k + 1] - out[k]
        L = np.hypot(*d)
        if L > 0 and d[0] / L < COS_LIMIT:
            out[k + 1] = out[k] + L * np.array([COS_LIMIT, np.sign(d[1] or 1.0)
                                                * np.sqrt(1 - COS_LIMIT ** 2)])
    return out


def _top_edges(mesh):
    """For the surface: node ids along it and the cell below each edge."""
    ni, nj = mesh.shape
    nodes = np.arange(ni) + (nj - 1) * ni
    cells = np.arange(ni - 1) + (nj - 2) * (ni - 1)
    return nodes, cells


def _new_surface(tank, state, tau):
    mesh = state.mesh
    nodes, cells = _top_edges(mesh)
    P = mesh.points[nodes]
    d = np.diff(P, axis=0)
    nds = np.stack([-d[:, 1], d[:, 0]], 1)                           # up: outward, times |e|
    n = nds / np.hypot(*d.T)[:, None]
    vn = (state.velocity[cells] * n).sum(1)[:, None] * n             # normal velocity vectors
    if tank.kinematics == "book":
        V = np.zeros_like(P)
        V[:-1] += 0.5 * vn
        V[1:] += 0.5 * vn
        V[0], V[-1] = 2 * V[0], 2 * V[-1]        # the end nodes: their one edge
    else:                                        # V . N_a = the flux into the node's share
        N = np.zeros_like(P)
        N[:-1] += 0.5 * nds
        N[1:] += 0.5 * nds
        N[[0, -1], 0] = 0.0                      # the ends move along x = x0, x1
        r = _weak_divergence(tank, mesh, state.velocity)[nodes]
        V = (r / (N * N).sum(1))[:, None] * N
        if tank.outlet:                          # the outflow's flux is not the surface's:
            V[-1] = vn[-1]                       # the book's end node (14.5)
    Q = P + tau * V
    Q[0, 0], Q[-1, 0] = tank.x0, tank.x1         # the ends stay on the walls
    if tank.inlet_level is not None:             # (14.2b): the level prescribed
        Q[0, 1] = tank.inlet_level
    if tank.columns is not None and (np.diff(Q[:, 0]) > 0).all():
        # over a thin jet an arc-length shift of the surface nodes shears the
        # cells beneath them: keep each surface node above its bed node
        Q = np.stack([tank.columns, np.interp(tank.columns, Q[:, 0], Q[:, 1])], 1)
    else:
        Q = _resample(Q, tank.spacing)
    Q = _limit_angles(Q)
    Q[0, 0], Q[-1, 0] = tank.x0, tank.x1
    return Q


def _boundary(tank, mesh, surface):
    """All points with the new surface and the wall nodes redistributed."""
    ni, nj = tank.shape
    g = mesh.grid().copy()
    g[:, -1] = surface
    for i in (0, ni - 1):
        b, t = g[i, 0], g[i, -1]
        g[i, :] = b + tank.wall[:, None] * (t - b)
    return g.reshape(-1, 2, order="F")


def _transport(old, new, vel, tau):
    """Stage 1 without gravity: upwind transport with u - w on the moving grid."""
    edges, left, right = edge_cells(new)
    inner = right >= 0                                      # walls and surface: no flux
    edges, left, right = edges[inner], left[inner], right[inner]
    xa, xb = new.points[edges[:, 0]], new.points[edges[:, 1]]
    d = xb - xa
    nds = np.stack([d[:, 1], -d[:, 0]], 1)                  # outward of `left`, times |e|
    w = 0.5 * ((new.points[edges[:, 0]] - old.points[edges[:, 0]])
               + (new.points[edges[:, 1]] - old.points[edges[:, 1]])) / tau
    a = 0.5 * (vel[left] + vel[right]) - w
    F = (a * nds).sum(1)                                    # left -> right
    area = cell_areas(new)
    inflow_r = np.maximum(F, 0.0)                           # into right from left
    inflow_l = np.maximum(-F, 0.0)
    du = np.zeros_like(vel)
    np.add.at(du, right, inflow_r[:, None] * (vel[left] - vel[right]))
    np.add.at(du, left, inflow_l[:, None] * (vel[right] - vel[left]))
    return vel + tau * du / area[:, None]


def _grad_psi_integrals(mesh):
    """(m, 4, 2): int over each cell of grad psi_a, exactly: the half-sums of the
    outward normals (times lengths) of the two cell edges at vertex a."""
    c = mesh.cells
    P = mesh.points[c]                                      # (m, 4, 2)
    d = np.roll(P, -1, axis=1) - P                          # edge a -> a+1
    nds = np.stack([d[..., 1], -d[..., 0]], -1)
    return 0.5 * (nds + np.roll(nds, 1, axis=1))


def _open_ends(tank, mesh):
    """The edges of the inflow/outflow ends: (node a, node b, cell, outward
    normal times length), a -> b upwards along x = x0 (inlet) and x = x1 (outlet)."""
    ni, nj = tank.shape
    j = np.arange(nj - 1)
    parts = []
    if tank.inlet_level is not None:
        parts.append((j * ni, (j + 1) * ni, j * (ni - 1), -1.0))
    if tank.outlet:
        parts.append((j * ni + ni - 1, (j + 1) * ni + ni - 1, j * (ni - 1) + ni - 2, 1.0))
    if not parts:
        return None
    a, b, c, side = (np.concatenate([np.broadcast_to(q[k], j.shape) for q in parts])
                     for k in range(4))
    d = mesh.points[b] - mesh.points[a]
    return a, b, c, side[:, None] * np.stack([d[:, 1], -d[:, 0]], 1)


def _weak_divergence(tank, mesh, u):
    """(n,): int u . grad psi_a - int_{inlet, outlet} psi_a u . n for cell-constant
    ``u``: minus the weak divergence of u at every node, so zero at a node whose
    share of the fluid u neither fills nor drains (the walls impermeable)."""
    Gi = _grad_psi_integrals(mesh)
    b = np.bincount(mesh.cells.ravel(), (Gi * u[:, None, :]).sum(-1).ravel(),
                    minlength=mesh.n_nodes)
    ends = _open_ends(tank, mesh)
    if ends is not None:                       # the flux through each end edge, half per node
        a, e, c, nds = ends
        f = 0.5 * (u[c] * nds).sum(1)
        b -= np.bincount(a, f, minlength=mesh.n_nodes) + np.bincount(e, f, minlength=mesh.n_nodes)
    return b


def _project(tank, mesh, ut, tau):
    """Stages 2 and 3: the pressure p with p = 0 on the free surface and
    u^{n+1} = u~ - (tau/rho) grad p at the cell centres; returns (u^{n+1}, p).

    Weak form: (tau/rho) int grad p . grad psi = int u~ . grad psi
    - int_{inlet, outlet} psi u~ . n, so that dp/dn = 0 on the open ends (14.2b,
    c) while on the walls dp/dn = (rho/tau) u~ . n, the impermeability of
    u^{n+1} (14.2a), stays the natural condition."""
    K = assemble_system(mesh, r=tau / tank.rho).scipy("A").tolil()
    b = _weak_divergence(tank, mesh, ut)
    top, _ = _top_edges(mesh)
    K[top, :] = 0.0
    K[top, top] = 1.0
    b[top] = 0.0
    p = spla.spsolve(K.tocsc(), b)
    gp = gradient_at(mesh, p, where=centres(mesh))
    return ut - tau / tank.rho * gp, p


def discharge(tank: Tank, state: TankState, column: int) -> float:
    """The discharge through the grid line of nodes i = ``column`` (m^2/s per
    unit width, positive downstream): the sum over its edges of the cell
    velocity (the mean of the two cells beside an inner line) times the edge's
    rightward normal and length."""
    _check_tank(tank, state)
    ni, nj = tank.shape
    column = count_arg("column", column, least=0, error=GridError)
    if column >= ni:
        raise GridError(f"column must be a grid line 0 .. {ni - 1}, got {column}")
    j = np.arange(nj - 1)
    a, b = j * ni + column, (j + 1) * ni + column
    d = state.mesh.points[b] - state.mesh.points[a]
    nds = np.stack([d[:, 1], -d[:, 0]], 1)
    cells = [j * (ni - 1) + i for i in (column - 1, column) if 0 <= i < ni - 1]
    u = sum(state.velocity[c] for c in cells) / len(cells)
    return float((u * nds).sum())


def _check_tank(tank, state):
    if not isinstance(tank, Tank) or not isinstance(state, TankState):
        raise GridError(f"need the (Tank, TankState) of sloshing_tank(), got "
                        f"({type(tank).__name__}, {type(state).__name__})")


def step(tank: Tank, state: TankState, tau: float, **grid_options) -> TankState:
    """One time step (module docstring); returns the new state.  ``grid_options``
    go to :func:`gridjax.moving.move_boundary` (default: Newton to tol 1e-9)."""
    from ..moving import move_boundary
    _check_tank(tank, state)
    real_arg("the time step tau", tau, positive=True, error=GridError)
    surface = _new_surface(tank, state, tau)
    target = _boundary(tank, state.mesh, surface)
    moved = move_boundary(state.mesh, target, **{"solver": "newton", "tol": 1e-9,
                                                 **grid_options})
    mesh = moved.mesh
    ut = _transport(state.mesh, mesh, state.velocity, tau)
    ut[:, 1] -= tau * tank.g
    vel, p = _project(tank, mesh, ut, tau)
    return TankState(mesh, vel, p, state.time + tau, state.iterations + [moved.iterations])


def run(tank: Tank, state: TankState, tau: float, steps: int, *, probe=0):
    """``steps`` steps; returns (final state, times, surface elevation at the
    surface node ``probe`` (0: on the left wall), seconds)."""
    _check_tank(tank, state)
    real_arg("the time step tau", tau, positive=True, error=GridError)
    count_arg("steps", steps, least=0, error=GridError)
    top, _ = _top_edges(state.mesh)
    count_arg("probe", probe, least=0, error=GridError)
    if probe >= len(top):
        raise GridError(f"probe must be a surface node 0 .. {len(top) - 1}, got {probe}")
    t0 = time.perf_counter()
    ts, eta = [state.time], [state.mesh.points[top[probe], 1]]
    for _ in range(int(steps)):
        state = step(tank, state, tau)
        ts.append(state.time)
        eta.append(state.mesh.points[top[probe], 1])
    return state, np.asarray(ts), np.asarray(eta), time.perf_counter() - t0


def measured_period(t, eta):
    """The mean period of ``eta`` from its upward zero crossings (linear
    interpolation between samples)."""
    t, eta = real_array("t", t), real_array("eta", eta)
    if t.ndim != 1 or t.shape != eta.shape:
        raise ShapeError(f"t and eta must be 1-D of one length, got {t.shape}, {eta.shape}")
    s = eta - 0.0
    k = np.flatnonzero((s[:-1] < 0) & (s[1:] >= 0))
    if len(k) < 2:
        raise GridError("fewer than two upward zero crossings: run longer")
    tc = t[k] - s[k] * (t[k + 1] - t[k]) / (s[k + 1] - s[k])
    return float(np.mean(np.diff(tc)))


__all__ += ["measured_period", "COS_LIMIT", "broad_crested_weir", "critical_depth_discharge",
            "overflow_channel", "roller_gate", "TABLE_14_1", "DAM_WIDTH",
            "discharge"]
