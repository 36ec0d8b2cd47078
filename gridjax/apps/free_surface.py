"""Free-surface flow of an inviscid incompressible fluid on a moving barrier grid:
chapter 14 of Ivanenko's lectures (14.2-14.8), for a tank with walls and a free
top surface.

Unknowns as in 14.4: velocities (u, v) constant in every cell, pressure p at
the nodes (bilinear isoparametric elements).  One time step tau:

1. **free surface (14.5)** -- the normal velocity of every surface edge is the
   velocity of its cell projected on the edge's outward normal; a surface node
   moves with the half-sum of the normal velocity vectors of its two edges (the
   end nodes with their one edge, kept on the walls); the nodes are then
   redistributed along the new surface to the initial spacing (proportionally
   to the arc length, which suppresses the spurious oscillation the book
   mentions), and an edge steeper than the limit angle (cos = 0.01) has its
   right end shifted back to that angle (wave breakdown);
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
   natural condition of that weak form (impermeability of u^{n+1});
5. **stage 3 (14.6), (14.8)** -- u^{n+1} = u~ - (tau/rho) grad p at the cell centre
   (xi = eta = 1/2).

What is not here: inflow/outflow boundaries (14.2b), (14.2c) and the separation
condition (14.2f) of the dam problem, and the Riemann solver of [57] (the
upwind transport above is its first-order linear counterpart).
"""
from __future__ import annotations

import dataclasses
import time

import numpy as np
import scipy.sparse.linalg as spla

from ..errors import GridError, ShapeError, count_arg, real_arg, real_array
from ..fem.assembly import assemble_system
from ..fem.pointwise import cell_areas, centres, edge_cells, gradient_at
from ..mesh import QuadMesh

__all__ = ["Tank", "TankState", "sloshing_tank", "step", "run", "linear_sloshing_period"]

RHO, G = 1000.0, 9.81
#: the wave-breakdown limit of 14.5: cos of the largest angle of a surface edge
COS_LIMIT = 0.01


def linear_sloshing_period(length, depth, mode=1, g=G):
    """Linear theory: omega^2 = g k tanh(k H), k = mode pi / L; the period 2 pi/omega."""
    for name, v in (("length", length), ("depth", depth), ("g", g), ("mode", mode)):
        a = real_array(f"the tank's {name}", v)        # arrays: element-wise
        if isinstance(v, (bool, np.bool_)) or not (np.isfinite(a) & (a > 0)).all():
            raise GridError(f"the tank's {name} must be > 0 and finite, got {v!r}")
    if not np.array_equal(np.asarray(mode), np.round(mode)):
        raise GridError(f"mode must be an integer >= 1, got {mode!r}")
    k = mode * np.pi / length
    return 2 * np.pi / np.sqrt(g * k * np.tanh(k * depth))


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
    ``wall``: the initial relative heights of the wall nodes."""
    shape: tuple
    x0: float
    x1: float
    spacing: np.ndarray
    wall: np.ndarray
    rho: float = RHO
    g: float = G


def sloshing_tank(length=1.0, depth=0.5, amplitude=0.005, shape=(41, 21), mode=1):
    """The tank [0, L] x [-H, eta] with the surface eta = a cos(mode pi x / L) at
    rest, on a barrier grid; returns (Tank, TankState)."""
    if not isinstance(shape, (tuple, list)) or len(shape) != 2:
        raise ShapeError(f"shape must be (i*, j*), got {shape!r}")
    ni, nj = (count_arg(f"shape[{k}]", v, least=3, error=ShapeError)
              for k, v in enumerate(shape))
    for name, v in (("length", length), ("depth", depth)):
        real_arg(f"the tank's {name}", v, positive=True, error=GridError)
    count_arg("mode", mode, least=1, error=GridError)
    real_arg("amplitude", amplitude, error=GridError)
    if not (0 < abs(amplitude) < depth):
        raise GridError(f"need 0 < |amplitude| < depth, got {amplitude}, {depth}")
    x = np.linspace(0.0, length, ni)
    eta = amplitude * np.cos(mode * np.pi * x / length)
    s = np.linspace(0.0, 1.0, nj)
    grid = np.stack([np.broadcast_to(x[:, None], (ni, nj)),
                     -depth + (depth + eta)[:, None] * s[None, :]], -1)
    mesh = QuadMesh.structured(grid)
    from .. import optimize
    mesh = optimize(mesh, solver="newton", tol=1e-10, max_iter=100).mesh
    tank = Tank((ni, nj), 0.0, float(length), _arc(mesh.grid()[:, -1]),
                np.linspace(0.0, 1.0, nj))
    state = TankState(mesh, np.zeros((mesh.n_cells, 2)), np.zeros(mesh.n_nodes))
    return tank, state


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
    n = np.stack([-d[:, 1], d[:, 0]], 1) / np.hypot(*d.T)[:, None]   # up: outward
    vn = (state.velocity[cells] * n).sum(1)[:, None] * n             # normal velocity vectors
    V = np.zeros_like(P)
    V[:-1] += 0.5 * vn
    V[1:] += 0.5 * vn
    V[0], V[-1] = 2 * V[0], 2 * V[-1]            # the end nodes: their one edge
    Q = P + tau * V
    Q[0, 0], Q[-1, 0] = tank.x0, tank.x1         # the ends stay on the walls
    Q = _limit_angles(_resample(Q, tank.spacing))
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


def _check_tank(tank, state):
    if not isinstance(tank, Tank) or not isinstance(state, TankState):
        raise GridError(f"need the (Tank, TankState) of sloshing_tank(), got "
                        f"({type(tank).__name__}, {type(state).__name__})")


def step(tank: Tank, state: TankState, tau: float, **grid_options) -> TankState:
    """One time step (module docstring); returns the new state."""
    from ..moving import move_boundary
    _check_tank(tank, state)
    real_arg("the time step tau", tau, positive=True, error=GridError)
    surface = _new_surface(tank, state, tau)
    target = _boundary(tank, state.mesh, surface)
    moved = move_boundary(state.mesh, target, solver="newton", tol=1e-9, **grid_options)
    mesh = moved.mesh
    ut = _transport(state.mesh, mesh, state.velocity, tau)
    ut[:, 1] -= tau * tank.g
    # stage 2: (tau/rho) K p = int u~ . grad psi, p = 0 on the surface
    K = assemble_system(mesh, r=tau / tank.rho).scipy("A").tolil()
    Gi = _grad_psi_integrals(mesh)
    b = np.bincount(mesh.cells.ravel(), (Gi * ut[:, None, :]).sum(-1).ravel(),
                    minlength=mesh.n_nodes)
    top, _ = _top_edges(mesh)
    K[top, :] = 0.0
    K[top, top] = 1.0
    b[top] = 0.0
    p = spla.spsolve(K.tocsc(), b)
    gp = gradient_at(mesh, p, where=centres(mesh))
    vel = ut - tau / tank.rho * gp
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


__all__ += ["measured_period", "COS_LIMIT"]
