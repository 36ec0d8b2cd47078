"""The library against the book's hand-derived computational formulas.

Ivanenko, *Selected chapters on grid generation*:

* 3.3  discrete Jacobians J_k of a quad cell, (3.8)-(3.9);
* 4.4  the barrier harmonic functional I^h (4.12), Theorem 4.1, Fig. 4.2;
* 5.3.2-5.3.4  the adaptive-harmonic functional (5.19), its per-vertex
  derivative formulas (5.21)-(5.22) for the triangle vertices 1, 2, 3 and the
  area-weighted nodal derivatives [f_x]_n, [f_y]_n;
* 9.5-9.6  the energy-density functional with a target metric G and its
  per-vertex formulas for the triangle vertices 1, 0, 2.

The formulas below are typed from the book in plain numpy, loop by loop, and
accumulated with the book's "+=" rules; the library (autodiff) must agree with
them to ~1e-10.  Where the printed text and autodiff disagreed, the question was
settled by central finite differences; each misprint is marked ``MISPRINT`` in
the code and has a test showing that the printed version fails the finite
difference check and the corrected one passes it.

Conventions.  The book (3.3, 5.3) numbers the vertices 1, 2, 3, 4 of cell
N(i, j) clockwise in the parameter plane: n(i,j), n(i,j+1), n(i+1,j+1),
n(i+1,j); our cells are counter-clockwise n(i,j), n(i+1,j), n(i+1,j+1),
n(i,j+1), so the book's clockwise list of a cell c is c[[0, 3, 2, 1]].  In 9.5
the book's J_k = (x_{k+1}-x_k)(y_{k-1}-y_k) - (x_{k-1}-x_k)(y_{k+1}-y_k) is
positive for counter-clockwise cells, so there its local numbers k = 0..3 are
ours directly.
"""
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import gridjax as gj
from gridjax import assemble as asm
from gridjax.functionals import metric as gmetric

H_FD = 1e-6           # central finite-difference step
RTOL_BOOK = 1e-10     # library vs hand formulas
RTOL_FD = 1e-6        # library vs finite differences


# ---------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------
def rel_err(a, b):
    """max |a - b| relative to max |b| (arrays with entries near 0 are fine)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def random_convex_quad(rng, centre=(0.0, 0.0), size=1.0):
    """A random strictly convex quad, counter-clockwise, all J_k well positive."""
    while True:
        ang = np.sort(rng.uniform(0, 2 * np.pi, 4))
        gaps = np.diff(np.r_[ang, ang[0] + 2 * np.pi])
        if gaps.min() < 0.5 or gaps.max() > np.pi - 0.3:
            continue
        r = rng.uniform(0.6, 1.4, 4)
        q = np.stack([r * np.cos(ang), r * np.sin(ang)], axis=1) * size + centre
        if book_corner_jacobians_ccw(q).min() > 0.05 * size ** 2:
            return q


def book_corner_jacobians_ccw(q):
    """J_k of (3.9) for a CCW quad q (4, 2), in our local numbering."""
    J = np.empty(4)
    for k in range(4):
        a, b, c = q[(k + 1) % 4], q[k], q[k - 1]
        J[k] = (a[0] - b[0]) * (c[1] - b[1]) - (a[1] - b[1]) * (c[0] - b[0])
    return J


def single_cell(q):
    return gj.QuadMesh(np.asarray(q, float), np.array([[0, 1, 2, 3]]),
                       fixed=np.zeros(4, bool))


def perturbed_grid(seed, n=4, amp=0.22, warp=True):
    """An n x n structured grid of the unit square, warped and randomly
    perturbed in the interior, unfolded; boundary fixed (default mask)."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, 1.0, n)
    g = np.stack(np.meshgrid(s, s, indexing="ij"), axis=-1)
    if warp:
        g = g.copy()
        g[..., 0] = g[..., 0] + 0.08 * np.sin(np.pi * g[..., 1])
        g[..., 1] = g[..., 1] + 0.06 * g[..., 0] ** 2
    g[1:-1, 1:-1] += amp / (n - 1) * rng.uniform(-1, 1, (n - 2, n - 2, 2))
    mesh = gj.QuadMesh.structured(g)
    assert gj.is_unfolded(mesh)
    return mesh


def control_values(points, seed=0):
    """A smooth nonlinear control function sampled at the nodes."""
    rng = np.random.default_rng(100 + seed)
    a, b, c, d = rng.uniform(0.5, 2.0, 4)
    x, y = points[:, 0], points[:, 1]
    return np.sin(a * x + b * y) + c * x * y + 0.5 * d * np.tanh(3 * (x - y))


def book_cells(mesh):
    """The book's clockwise numbering 1, 2, 3, 4 of each of our CCW cells."""
    return np.asarray(mesh.cells)[:, [0, 3, 2, 1]]


# ---------------------------------------------------------------------------
# the book's formulas, typed in
# ---------------------------------------------------------------------------
def book_nodal_derivatives_53(x, cells_cw, f):
    """[f_x]_n, [f_y]_n of 5.3.4 (clockwise cells; triangle 1, 2, 3 = corners
    k-1, k, k+1; contributions to n = n(N, k))."""
    n = x.shape[0]
    FX, FY, JJ = np.zeros(n), np.zeros(n), np.zeros(n)
    for cell in cells_cw:
        for k in range(4):
            n1, n2, n3 = cell[k - 1], cell[k], cell[(k + 1) % 4]
            (x1, y1), (x2, y2), (x3, y3) = x[n1], x[n2], x[n3]
            f1, f2, f3 = f[n1], f[n2], f[n3]
            fx = (f1 - f2) * (y3 - y2) - (f3 - f2) * (y1 - y2)
            fy = (x1 - x2) * (f3 - f2) - (x3 - x2) * (f1 - f2)
            J2 = (x1 - x2) * (y3 - y2) - (x3 - x2) * (y1 - y2)
            FX[n2] += fx
            FY[n2] += fy
            JJ[n2] += J2
    return FX / JJ, FY / JJ


def book_nodal_derivatives_96(x, cells_ccw, f):
    """The same in the numbering of 9.6 (triangle 0, 1, 2 = corners k, k+1, k-1)."""
    n = x.shape[0]
    FX, FY, JJ = np.zeros(n), np.zeros(n), np.zeros(n)
    for cell in cells_ccw:
        for k in range(4):
            n0, n1, n2 = cell[k], cell[(k + 1) % 4], cell[k - 1]
            (x0, y0), (x1, y1), (x2, y2) = x[n0], x[n1], x[n2]
            f0, f1, f2 = f[n0], f[n1], f[n2]
            fx = (f1 - f0) * (y2 - y0) - (f2 - f0) * (y1 - y0)
            fy = (x1 - x0) * (f2 - f0) - (x2 - x0) * (f1 - f0)
            J0 = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
            FX[n0] += fx
            FY[n0] += fy
            JJ[n0] += J0
    return FX / JJ, FY / JJ


def _ratio_derivatives(U, V, Ux, Uy, Uxx, Uxy, Uyy, Vx, Vy, Vxx=0.0, Vxy=0.0, Vyy=0.0):
    """(5.22): derivatives of F = U / V."""
    F = U / V
    Fx = (Ux - F * Vx) / V
    Fy = (Uy - F * Vy) / V
    Fxx = (Uxx - 2 * Fx * Vx - F * Vxx) / V
    Fyy = (Uyy - 2 * Fy * Vy - F * Vyy) / V
    Fxy = (Uxy - Fx * Vy - Fy * Vx - F * Vxy) / V
    return F, Fx, Fy, Fxx, Fxy, Fyy


def book_adaptive_53(mesh, f=None, c_a=1.0, printed=(), x=None):
    """I^h, R (n, 2), B (n, 2, 2) of (5.19) by the formulas of 5.3.4.

    ``f``: nodal values of the control (None: f = 0, the harmonic (4.12));
    the book's f is replaced by c_a f (5.2.2, 9.5).  ``printed`` names the
    misprints to reproduce literally instead of correcting them.  ``x``: the
    node positions to evaluate at, with (f_x)_k, (f_y)_k frozen at the mesh's
    points (5.3.3); default the mesh's points.

    The book's accumulation reads "I^h += F, [R_x]_n += F_x, ...", without the
    factor 1/4 of (5.19); a constant factor of the whole functional (it does
    not change the grid), we follow (5.19) and add F / 4 (the library does).
    Terms whose three vertices are all fixed are dropped from I^h (they are
    constants; the library omits them, end of 4.5); they add nothing to the
    rows of movable nodes anyway.
    """
    x0 = np.asarray(mesh.points)
    x = x0 if x is None else np.asarray(x)
    n = x.shape[0]
    cells = book_cells(mesh)
    if f is None:
        fxn, fyn = np.zeros(n), np.zeros(n)
    else:
        fxn, fyn = book_nodal_derivatives_53(x0, cells, c_a * np.asarray(f))
    mov = ~np.asarray(mesh.fixed)
    I = 0.0
    R = np.zeros((n, 2))
    B = np.zeros((n, 2, 2))
    w = 0.25
    for cell in cells:
        for k in range(4):
            n1, n2, n3 = cell[k - 1], cell[k], cell[(k + 1) % 4]
            (x1, y1), (x2, y2), (x3, y3) = x[n1], x[n2], x[n3]
            fx, fy = fxn[n2], fyn[n2]          # derivatives at the corner k
            a, b, c = 1 + fx ** 2, 1 + fy ** 2, fx * fy
            S = np.sqrt(1 + fx ** 2 + fy ** 2)
            D1 = (x1 - x2) ** 2 + (x3 - x2) ** 2
            D2 = (y1 - y2) ** 2 + (y3 - y2) ** 2
            D3 = (x1 - x2) * (y1 - y2) + (x3 - x2) * (y3 - y2)
            J2 = (x1 - x2) * (y3 - y2) - (x3 - x2) * (y1 - y2)
            U = (D1 * a + D2 * b + 2 * D3 * c) / S          # (5.21)
            V = J2
            if mov[[n1, n2, n3]].any():
                I += w * U / V
            # vertex 1
            v1 = _ratio_derivatives(
                U, V,
                Ux=2 * (a * (x1 - x2) + c * (y1 - y2)) / S,
                Uy=2 * (b * (y1 - y2) + c * (x1 - x2)) / S,
                Uxx=2 * a / S, Uxy=2 * c / S, Uyy=2 * b / S,
                Vx=y3 - y2, Vy=x2 - x3)
            # vertex 2
            v2 = _ratio_derivatives(
                U, V,
                Ux=2 * (a * (2 * x2 - x1 - x3) + c * (2 * y2 - y1 - y3)) / S,
                Uy=2 * (b * (2 * y2 - y1 - y3) + c * (2 * x2 - x1 - x3)) / S,
                Uxx=4 * a / S, Uxy=4 * c / S, Uyy=4 * b / S,
                Vx=y1 - y3, Vy=x3 - x1)
            # vertex 3.  MISPRINT (5.3.4, vertex 3): U_xy is printed as
            # 2 (f_y)_k / [1 + (f_x)_k^2 + (f_y)_k^2]^{1/2}; differentiating
            # 2 D_3 (f_x)_k (f_y)_k / S twice gives 2 (f_x)_k (f_y)_k / S, as
            # for vertex 1 (settled by finite differences, see
            # test_misprint_53_vertex3_uxy).
            uxy3 = 2 * fy / S if "53_v3_uxy" in printed else 2 * c / S
            v3 = _ratio_derivatives(
                U, V,
                Ux=2 * (a * (x3 - x2) + c * (y3 - y2)) / S,
                Uy=2 * (b * (y3 - y2) + c * (x3 - x2)) / S,
                Uxx=2 * a / S, Uxy=uxy3, Uyy=2 * b / S,
                Vx=y2 - y1, Vy=x1 - x2)
            # "+=" to n(N, k-1), n(N, k), n(N, k+1)
            for node, (F, Fx, Fy, Fxx, Fxy, Fyy) in ((n1, v1), (n2, v2), (n3, v3)):
                R[node] += w * np.array([Fx, Fy])
                B[node] += w * np.array([[Fxx, Fxy], [Fxy, Fyy]])
    R[~mov] = 0.0
    B[~mov] = np.eye(2)
    return I, R, B


def book_energy_density_96(mesh, target, f=None, c_a=1.0, printed=(), x=None):
    """I^h, R, B of the energy-density functional of 9.5 by the formulas of 9.6.

    ``target`` (m, 4, 2): target vertices X_k, Y_k of each cell in our (= the
    book's 9.5) counter-clockwise numbering.  Triangle of corner k: node 0 = k,
    node 1 = k+1, node 2 = k-1.  9.6's F carries the 1/2 of 9.5
    (denominator 2 J_0 D_0); the factor 1/4 of I^h = 1/2 sum 1/4 F_k is again
    missing from the printed "I^h += F" and is added here.  ``x`` as in
    :func:`book_adaptive_53`.
    """
    x0 = np.asarray(mesh.points)
    x = x0 if x is None else np.asarray(x)
    n = x.shape[0]
    cells = np.asarray(mesh.cells)
    if f is None:
        fxn, fyn = np.zeros(n), np.zeros(n)
    else:
        fxn, fyn = book_nodal_derivatives_96(x0, cells, c_a * np.asarray(f))
    mov = ~np.asarray(mesh.fixed)
    I = 0.0
    R = np.zeros((n, 2))
    B = np.zeros((n, 2, 2))
    w = 0.25
    for N, cell in enumerate(cells):
        T = np.asarray(target[N], float)
        for k in range(4):
            n0, n1, n2 = cell[k], cell[(k + 1) % 4], cell[k - 1]
            (x0, y0), (x1, y1), (x2, y2) = x[n0], x[n1], x[n2]
            (X0, Y0), (X1, Y1), (X2, Y2) = T[k], T[(k + 1) % 4], T[k - 1]
            fx, fy = fxn[n0], fyn[n0]
            a, b, c = 1 + fx ** 2, 1 + fy ** 2, fx * fy
            S = np.sqrt(1 + fx ** 2 + fy ** 2)
            G11 = (X1 - X0) ** 2 + (Y1 - Y0) ** 2
            G12 = (X1 - X0) * (X2 - X0) + (Y1 - Y0) * (Y2 - Y0)
            G22 = (X2 - X0) ** 2 + (Y2 - Y0) ** 2
            D0 = (X1 - X0) * (Y2 - Y0) - (X2 - X0) * (Y1 - Y0)
            assert np.isclose(D0, np.sqrt(G11 * G22 - G12 ** 2))    # 9.5
            alpha = ((x1 - x0) ** 2 * G22 - 2 * (x1 - x0) * (x2 - x0) * G12
                     + (x2 - x0) ** 2 * G11)
            beta = ((x1 - x0) * (y1 - y0) * G22
                    - ((x1 - x0) * (y2 - y0) + (x2 - x0) * (y1 - y0)) * G12
                    + (x2 - x0) * (y2 - y0) * G11)
            gamma = ((y1 - y0) ** 2 * G22 - 2 * (y1 - y0) * (y2 - y0) * G12
                     + (y2 - y0) ** 2 * G11)
            J0 = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
            DS = D0 * S
            U = (alpha * a + 2 * beta * c + gamma * b) / (2 * DS)
            V = J0
            if mov[[n0, n1, n2]].any():
                I += w * U / V
            # vertex 1 (n = n(N, k+1))
            p1x = (x1 - x0) * G22 - (x2 - x0) * G12
            p1y = (y1 - y0) * G22 - (y2 - y0) * G12
            v1 = _ratio_derivatives(
                U, V,
                Ux=(a * p1x + c * p1y) / DS, Uy=(b * p1y + c * p1x) / DS,
                Uxx=a * G22 / DS, Uxy=c * G22 / DS, Uyy=b * G22 / DS,
                Vx=y2 - y0, Vy=x0 - x2)
            # vertex 0 (n = n(N, k)).  MISPRINT (9.6, vertex 0): the first
            # fraction of U_x has D_2 in its denominator; U = .../(2 D_0 S)
            # gives D_0 (as printed in the second fraction and in U_y).  With
            # the printed D_2 read as the target doubled area at node 2
            # (corner k-1, 9.5's D_{k-1}) the residual fails finite
            # differences (test_misprint_96_vertex0_ux).
            p0x = (x0 - x1) * G22 - (2 * x0 - x1 - x2) * G12 + (x0 - x2) * G11
            p0y = (y0 - y1) * G22 - (2 * y0 - y1 - y2) * G12 + (y0 - y2) * G11
            if "96_v0_ux" in printed:
                # 9.5's D_{k-1}: target doubled area at corner k-1 = node 2
                (Xm, Ym) = T[k - 2]
                D2 = (X0 - X2) * (Ym - Y2) - (Xm - X2) * (Y0 - Y2)
                ux0 = a * p0x / (D2 * S) + c * p0y / DS
            else:
                ux0 = (a * p0x + c * p0y) / DS
            q0 = G11 - 2 * G12 + G22
            v0 = _ratio_derivatives(
                U, V,
                Ux=ux0, Uy=(b * p0y + c * p0x) / DS,
                Uxx=a * q0 / DS, Uxy=c * q0 / DS, Uyy=b * q0 / DS,
                Vx=y1 - y2, Vy=x2 - x1)
            # vertex 2 (n = n(N, k-1)).  MISPRINT (9.6, vertex 2): U_xx is
            # printed "[1 + (f_x)_k^2]_{11} / (D_0 S)": the G of
            # "[1 + (f_x)_k^2] G_11" is lost; the printed value misses the
            # factor G_11 (test_misprint_96_vertex2_uxx).  Also garbled: the
            # grouping of U_x and U_y (an unmatched "(" and "(1+(f_y)_k^2]");
            # the whole numerator is divided by D_0 S, as for vertex 1.
            p2x = (x2 - x0) * G11 - (x1 - x0) * G12
            p2y = (y2 - y0) * G11 - (y1 - y0) * G12
            uxx2 = a / DS if "96_v2_uxx" in printed else a * G11 / DS
            v2 = _ratio_derivatives(
                U, V,
                Ux=(a * p2x + c * p2y) / DS, Uy=(b * p2y + c * p2x) / DS,
                Uxx=uxx2, Uxy=c * G11 / DS, Uyy=b * G11 / DS,
                Vx=y0 - y1, Vy=x1 - x0)
            for node, (F, Fx, Fy, Fxx, Fxy, Fyy) in ((n1, v1), (n0, v0), (n2, v2)):
                R[node] += w * np.array([Fx, Fy])
                B[node] += w * np.array([[Fxx, Fxy], [Fxy, Fyy]])
    R[~mov] = 0.0
    B[~mov] = np.eye(2)
    return I, R, B


def book_fd(book, mesh, h=H_FD, **kw):
    """Central differences of the book's own I^h (R) and R (B), with the nodal
    derivatives frozen at the mesh's points: independent of the library."""
    x0 = np.asarray(mesh.points, float)
    mov = mesh.movable
    R = np.zeros_like(x0)
    for n in np.flatnonzero(mov):
        for i in range(2):
            xp, xm = x0.copy(), x0.copy()
            xp[n, i] += h
            xm[n, i] -= h
            R[n, i] = (book(mesh, x=xp, **kw)[0] - book(mesh, x=xm, **kw)[0]) / (2 * h)
    B = fd_blocks(x0, mov, lambda x: book(mesh, x=x, **kw)[1], h)
    return R, B


def random_targets(mesh, seed):
    """A random convex target quad per cell, in the cell's CCW numbering."""
    rng = np.random.default_rng(500 + seed)
    return np.stack([random_convex_quad(rng, centre=rng.uniform(-3, 3, 2),
                                        size=rng.uniform(0.3, 2.0))
                     for _ in range(mesh.n_cells)])


# ---------------------------------------------------------------------------
# finite differences of the library energy (metric frozen at the base point)
# ---------------------------------------------------------------------------
_energy_jit = jax.jit(asm.energy, static_argnames=("spec", "mode"))
# share assemble()'s compiled kernel when it is there (same shapes, same spec)
_erb_jit = (getattr(asm, "_erb_jit", None)
            or jax.jit(asm.energy_residual_blocks, static_argnames=("spec", "mode")))


def _energy_total(x, prob, spec):
    """The library energy with (f_x)_k, (f_y)_k recomputed at x (not frozen)."""
    return asm.energy(x, prob, spec, asm.nodal_metric(x, prob, spec))


_energy_total_jit = jax.jit(_energy_total, static_argnames=("spec",))
_nodal_metric_jit = jax.jit(asm.nodal_metric, static_argnames=("spec",))


class Frozen:
    """Library energy and residual at x with the control metric frozen at the
    mesh's points, as in one step of 5.3.3."""

    def __init__(self, mesh, functional):
        self.prob, self.spec = asm.build(mesh, functional)
        self.x0 = np.asarray(mesh.points, float)
        self.metric = _nodal_metric_jit(jnp.asarray(self.x0), self.prob, self.spec)

    def E(self, x):
        return _energy_jit(jnp.asarray(x), self.prob, self.spec, self.metric)

    def R(self, x):
        return _erb_jit(jnp.asarray(x), self.prob, self.spec, self.metric)[1]

    def E_total(self, x):
        return _energy_total_jit(jnp.asarray(x), self.prob, self.spec)

    def fd_residual(self, movable, E=None, h=H_FD):
        E = self.E if E is None else E
        x0 = self.x0
        R = np.zeros_like(x0)
        for n in np.flatnonzero(movable):
            for i in range(x0.shape[1]):
                xp, xm = x0.copy(), x0.copy()
                xp[n, i] += h
                xm[n, i] -= h
                R[n, i] = (float(E(xp)) - float(E(xm))) / (2 * h)
        return R

    def fd_blocks(self, movable, h=H_FD):
        return fd_blocks(self.x0, movable, lambda x: np.asarray(self.R(x)), h)


def fd_blocks(x0, movable, residual, h=H_FD):
    """Central differences dR_n/dx_n of a residual function x -> (n, d)."""
    n_, d = x0.shape
    B = np.broadcast_to(np.eye(d), (n_, d, d)).copy()
    for n in np.flatnonzero(movable):
        for j in range(d):
            xp, xm = x0.copy(), x0.copy()
            xp[n, j] += h
            xm[n, j] -= h
            B[n, :, j] = (residual(xp)[n] - residual(xm)[n]) / (2 * h)
    return B


# ---------------------------------------------------------------------------
# 3.3: J_k
# ---------------------------------------------------------------------------
def test_misprint_33_J1_node_index_expression():
    """(3.3) J_1 = (x_{i+1,j}-x_ij)(y_{i,j+1}-y_ij) - (y_{i+1,j}-y_ij)(x_{i,j+1}-x_ij).

    MISPRINT: the second (node-index) expression prints (y_{i+1,j} - x_{ij});
    it must be y_{ij} to equal the first (vertex-index) expression.
    """
    rng = np.random.default_rng(3)
    s = np.linspace(0, 1, 3)
    g = np.stack(np.meshgrid(s, s, indexing="ij"), -1) + np.array([0.7, -0.4])
    g += 0.08 * rng.uniform(-1, 1, g.shape)      # x_{i,j+1} != x_{ij}
    mesh = gj.QuadMesh.structured(g)
    assert gj.is_unfolded(mesh)
    J = gj.corner_jacobians(mesh)
    for i in range(2):
        for j in range(2):
            N = int(gj.cell_number(i + 1, j + 1, (3, 3))) - 1
            x = lambda a, b: g[a, b, 0]  # noqa: E731  (0-based i, j)
            y = lambda a, b: g[a, b, 1]  # noqa: E731
            vertex = ((x(i + 1, j) - x(i, j)) * (y(i, j + 1) - y(i, j))
                      - (y(i + 1, j) - y(i, j)) * (x(i, j + 1) - x(i, j)))
            printed = ((x(i + 1, j) - x(i, j)) * (y(i, j + 1) - y(i, j))
                       - (y(i + 1, j) - x(i, j)) * (x(i, j + 1) - x(i, j)))
            # book vertex 1 = node (i, j) = our local corner 0
            assert abs(J[N, 0] - vertex) <= 1e-14 * abs(vertex)
            assert abs(J[N, 0] - printed) > 1e-2 * abs(vertex)


def test_jacobian_at_corners_of_bilinear_map_is_J_k():
    """(3.8): J^h at the four corners of the parameter square is J_1..J_4."""
    rng = np.random.default_rng(4)
    q = random_convex_quad(rng)
    book = q[[0, 3, 2, 1]]                      # vertices 1, 2, 3, 4
    x1, x2, x3, x4 = book
    A = x3 - x4 - x2 + x1

    def Jh(s, t):                                # s = xi - i, t = eta - j
        xs = x4 - x1 + A * t
        xt = x2 - x1 + A * s
        return xs[0] * xt[1] - xt[0] * xs[1]

    J = gj.corner_jacobians(single_cell(q))[0]   # our corners 0..3
    # book vertex 1 (0,0) = our 0, vertex 2 (0,1) = our 3, 3 (1,1) = our 2, 4 (1,0) = our 1
    for (s, t), ours in (((0, 0), 0), ((0, 1), 3), ((1, 1), 2), ((1, 0), 1)):
        assert np.isclose(Jh(s, t), J[ours], rtol=1e-13)
    # J^h is linear (no s t term): J^h(1/2, 1/2) is the mean of the corners
    assert np.isclose(Jh(0.5, 0.5), J.mean(), rtol=1e-13)


# ---------------------------------------------------------------------------
# 4.4 / 5.3: harmonic and adaptive-harmonic against (5.21)-(5.22)
# ---------------------------------------------------------------------------
@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2 ** 31 - 1), with_f=st.booleans())
def test_single_cell_matches_book_53(seed, with_f):
    rng = np.random.default_rng(seed)
    q = random_convex_quad(rng, centre=rng.uniform(-2, 2, 2), size=rng.uniform(0.2, 3.0))
    mesh = single_cell(q)
    if with_f:
        f = rng.uniform(-1.5, 1.5, 4)
        # keep |grad f| moderate relative to the cell size
        f = f * rng.uniform(0.2, 1.0) * np.ptp(q, axis=0).max()
        functional = gj.functionals.adaptive(f, c_a=1.0, scale=False)
    else:
        f = None
        functional = gj.functionals.harmonic()
    E, R, B = asm.assemble(mesh, functional)
    Eb, Rb, Bb = book_adaptive_53(mesh, f)
    assert abs(E - Eb) <= RTOL_BOOK * abs(Eb)
    assert rel_err(R, Rb) <= RTOL_BOOK
    assert rel_err(B, Bb) <= RTOL_BOOK
    # a single cell is not at a minimum: the comparison is not of zeros
    assert np.abs(Rb).max() > 1e-3 * Eb / np.ptp(q, axis=0).max()


def test_single_cell_hand_values():
    """Unit square cell by hand: F_k = (1 + 1) / 1 = 2 at each corner, so
    I^h = 4 * 1/4 * 2 = 2; the square is a critical point (F is homogeneous of
    degree 0), R = 0; by (5.22) with f = 0 each node gets F_xx = F_yy = 4 from
    its own corner (vertex 2: U_xx = 4) and 2 + 2 from the two neighbouring
    corners (vertices 1 and 3), all with F_x = F_y = F_xy = 0:
    B_n = 1/4 (4 + 2 + 2) I = 2 I."""
    q = np.array([[0.0, 0], [1, 0], [1, 1], [0, 1]])
    mesh = single_cell(q)
    E, R, B = asm.assemble(mesh, gj.functionals.harmonic())
    Eb, Rb, Bb = book_adaptive_53(mesh)
    for e, r, b in ((E, R, B), (Eb, Rb, Bb)):
        assert e == pytest.approx(2.0, rel=1e-14)
        assert np.abs(r).max() < 1e-14
        assert np.abs(b - 2.0 * np.eye(2)).max() < 1e-14
    # moving node 0 to (-1, 0) (a trapezoid) gives a nonzero pull
    q2 = q.copy()
    q2[0] = (-1.0, 0.0)
    E2, R2, B2 = asm.assemble(single_cell(q2), gj.functionals.harmonic())
    Eb2, Rb2, Bb2 = book_adaptive_53(single_cell(q2))
    assert E2 > 2.0 and abs(E2 - Eb2) <= 1e-14 * Eb2
    assert np.abs(R2).max() > 0.1 and rel_err(R2, Rb2) <= 1e-14


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("kind", ["harmonic", "adaptive"])
def test_grid_matches_book_53(seed, kind):
    mesh = perturbed_grid(seed)
    f = control_values(mesh.points, seed) if kind == "adaptive" else None
    c_a = 0.7
    functional = (gj.functionals.harmonic() if f is None else
                  gj.functionals.adaptive(f, c_a=c_a, scale=False))
    E, R, B = asm.assemble(mesh, functional)
    Eb, Rb, Bb = book_adaptive_53(mesh, f, c_a=c_a)
    assert abs(E - Eb) <= RTOL_BOOK * abs(Eb)
    assert rel_err(R, Rb) <= RTOL_BOOK
    assert rel_err(B, Bb) <= RTOL_BOOK
    assert np.all(R[mesh.fixed] == 0)
    assert np.all(B[mesh.fixed] == np.eye(2))
    assert np.abs(R[mesh.movable]).max() > 1e-3


@pytest.mark.parametrize("seed", [0, 1])
def test_grid_all_movable_matches_book_53(seed):
    """All nodes movable: every corner term counts, every row is compared."""
    g = perturbed_grid(seed)
    mesh = g.with_fixed(np.zeros(g.n_nodes, bool))
    f = control_values(mesh.points, seed + 7)
    E, R, B = asm.assemble(mesh, gj.functionals.adaptive(f, c_a=1.0, scale=False))
    Eb, Rb, Bb = book_adaptive_53(mesh, f)
    assert abs(E - Eb) <= RTOL_BOOK * abs(Eb)
    assert rel_err(R, Rb) <= RTOL_BOOK
    assert rel_err(B, Bb) <= RTOL_BOOK


def test_scaled_control_equals_prescaled_values():
    """9.5: with scale=True f is scaled so that f_max - f_min is the diagonal
    of the bounding box of the grid, then multiplied by c_a."""
    mesh = perturbed_grid(5)
    f = control_values(mesh.points, 5)
    span = np.ptp(mesh.points, axis=0)
    fs = f * np.sqrt((span ** 2).sum()) / np.ptp(f)
    E1, R1, B1 = asm.assemble(mesh, gj.functionals.adaptive(f, c_a=0.4, scale=True))
    E2, R2, B2 = asm.assemble(mesh, gj.functionals.adaptive(fs, c_a=0.4, scale=False))
    Eb, Rb, Bb = book_adaptive_53(mesh, fs, c_a=0.4)
    assert abs(E1 - Eb) <= RTOL_BOOK * Eb and abs(E2 - Eb) <= RTOL_BOOK * Eb
    assert rel_err(R1, Rb) <= RTOL_BOOK and rel_err(B1, Bb) <= RTOL_BOOK


def test_misprint_53_vertex3_uxy():
    """The printed vertex-3 U_xy = 2 (f_y)_k / S gives wrong blocks dR/dx_n;
    the corrected 2 (f_x)_k (f_y)_k / S matches finite differences."""
    mesh = perturbed_grid(11).with_fixed(np.zeros(16, bool))
    f = control_values(mesh.points, 11)
    R_fd, B_fd = book_fd(book_adaptive_53, mesh, f=f)
    _, R_ok, B_ok = book_adaptive_53(mesh, f)
    _, _, B_pr = book_adaptive_53(mesh, f, printed=("53_v3_uxy",))
    assert rel_err(R_ok, R_fd) <= RTOL_FD and rel_err(B_ok, B_fd) <= RTOL_FD
    assert rel_err(B_pr, B_fd) > 1e-3
    # only the off-diagonal entries are affected
    assert rel_err(B_pr[:, 0, 0], B_fd[:, 0, 0]) <= RTOL_FD
    assert rel_err(B_pr[:, 1, 1], B_fd[:, 1, 1]) <= RTOL_FD


# ---------------------------------------------------------------------------
# 9.5 / 9.6: energy density with target shapes
# ---------------------------------------------------------------------------
@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2 ** 31 - 1), with_f=st.booleans())
def test_single_cell_energy_density_matches_book_96(seed, with_f):
    rng = np.random.default_rng(seed)
    q = random_convex_quad(rng, centre=rng.uniform(-2, 2, 2), size=rng.uniform(0.2, 3.0))
    mesh = single_cell(q)
    T = random_targets(mesh, seed % 1000)
    f = rng.uniform(-1, 1, 4) * np.ptp(q, axis=0).max() if with_f else None
    functional = gj.functionals.energy_density(target=T, control=f, c_a=1.0, scale=False)
    E, R, B = asm.assemble(mesh, functional)
    Eb, Rb, Bb = book_energy_density_96(mesh, T, f)
    assert abs(E - Eb) <= RTOL_BOOK * abs(Eb)
    assert rel_err(R, Rb) <= RTOL_BOOK
    assert rel_err(B, Bb) <= RTOL_BOOK


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("with_f", [False, True])
def test_grid_energy_density_matches_book_96(seed, with_f):
    mesh = perturbed_grid(seed + 20)
    T = random_targets(mesh, seed)
    f = control_values(mesh.points, seed) if with_f else None
    c_a = 0.8
    functional = gj.functionals.energy_density(target=T, control=f, c_a=c_a, scale=False)
    E, R, B = asm.assemble(mesh, functional)
    Eb, Rb, Bb = book_energy_density_96(mesh, T, f, c_a=c_a)
    assert abs(E - Eb) <= RTOL_BOOK * abs(Eb)
    assert rel_err(R, Rb) <= RTOL_BOOK
    assert rel_err(B, Bb) <= RTOL_BOOK
    assert np.abs(R[mesh.movable]).max() > 1e-3


def test_energy_density_square_targets_is_half_harmonic_and_book():
    """End of 9.3 / 9.5: with unit-square targets G = I, D = 1, alpha = D_1,
    beta = D_3, gamma = D_2: the 9.6 F is half the 5.3.4 F."""
    mesh = perturbed_grid(7)
    f = control_values(mesh.points, 7)
    sq = np.broadcast_to(np.array([[0.0, 0], [1, 0], [1, 1], [0, 1]]), (mesh.n_cells, 4, 2))
    Ed, Rd, Bd = asm.assemble(mesh, gj.functionals.energy_density())
    Ea, Ra, Ba = asm.assemble(mesh, gj.functionals.harmonic())
    assert abs(Ed - Ea / 2) <= 1e-13 * Ea
    assert rel_err(Rd, Ra / 2) <= 1e-12
    Eb, Rb, Bb = book_energy_density_96(mesh, sq, f)
    Eh, Rh, Bh = book_adaptive_53(mesh, f)
    assert abs(Eb - Eh / 2) <= 1e-13 * Eh
    assert rel_err(Rb, Rh / 2) <= 1e-12 and rel_err(Bb[mesh.movable], Bh[mesh.movable] / 2) <= 1e-12
    # scaled and translated square targets change nothing (9.5: F is invariant
    # under G -> lambda^2 G)
    E2, R2, B2 = asm.assemble(mesh, gj.functionals.energy_density(
        target=3.7 * sq + np.array([5.0, -2.0]), control=f, c_a=1.0, scale=False))
    assert abs(E2 - Eh / 2) <= RTOL_BOOK * Eh and rel_err(R2, Rh / 2) <= RTOL_BOOK


def test_energy_density_is_one_on_target_shape():
    """9.1 property 3: each corner density tr(g) / (2 det J) is >= 1, = 1 iff
    the corner triangle is its target up to rotation and scale; with the four
    weights 1/4, I^h = (number of cells) on a cell similar to its target."""
    rng = np.random.default_rng(9)
    q = random_convex_quad(rng)
    th = 0.7
    Rot = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    T = (q @ Rot.T) * 2.5 + np.array([1.0, 2.0])
    mesh = single_cell(q)
    E, R, B = asm.assemble(mesh, gj.functionals.energy_density(target=T[None]))
    Eb, _, _ = book_energy_density_96(mesh, T[None])
    assert E == pytest.approx(1.0, rel=1e-13) and Eb == pytest.approx(1.0, rel=1e-13)
    assert np.abs(R).max() < 1e-12
    E2, _, _ = asm.assemble(mesh, gj.functionals.energy_density(
        target=random_targets(mesh, 3)))
    assert E2 > 1.0 + 1e-3


def test_misprint_96_vertex0_ux():
    """Vertex 0 of 9.6: the printed D_2 in the first fraction of U_x gives a
    wrong x-residual; D_0 matches finite differences."""
    rng = np.random.default_rng(12)
    mesh = single_cell(random_convex_quad(rng))
    T = random_targets(mesh, 12)
    f = rng.uniform(-1, 1, 4)
    R_fd, _ = book_fd(book_energy_density_96, mesh, target=T, f=f)
    _, R_ok, _ = book_energy_density_96(mesh, T, f)
    _, R_pr, _ = book_energy_density_96(mesh, T, f, printed=("96_v0_ux",))
    assert rel_err(R_ok, R_fd) <= RTOL_FD
    assert rel_err(R_pr[:, 0], R_fd[:, 0]) > 1e-3
    assert rel_err(R_pr[:, 1], R_fd[:, 1]) <= RTOL_FD      # U_y is printed right


def test_misprint_96_vertex2_uxx():
    """Vertex 2 of 9.6: the printed U_xx = [1 + (f_x)_k^2]_{11} / (D_0 S) (no
    G_11) gives wrong blocks; [1 + (f_x)_k^2] G_11 / (D_0 S) matches FD."""
    rng = np.random.default_rng(13)
    mesh = single_cell(random_convex_quad(rng))
    T = random_targets(mesh, 13) * 1.7    # |X_1 - X_0|^2 far from 1
    f = rng.uniform(-1, 1, 4)
    _, B_fd = book_fd(book_energy_density_96, mesh, target=T, f=f)
    _, _, B_ok = book_energy_density_96(mesh, T, f)
    _, _, B_pr = book_energy_density_96(mesh, T, f, printed=("96_v2_uxx",))
    assert rel_err(B_ok, B_fd) <= RTOL_FD
    assert rel_err(B_pr[:, 0, 0], B_fd[:, 0, 0]) > 1e-3
    assert rel_err(B_pr[:, 1, 1], B_fd[:, 1, 1]) <= RTOL_FD


# ---------------------------------------------------------------------------
# finite differences of the library energy
# ---------------------------------------------------------------------------
def _functional(kind, mesh, seed, all_movable):
    f = control_values(mesh.points, seed)
    if kind == "harmonic":
        return gj.functionals.harmonic()
    if kind == "adaptive":
        # on the fixed-boundary grid with the 9.5 scaling of f
        return gj.functionals.adaptive(f, c_a=0.5, scale=not all_movable)
    T = random_targets(mesh, seed)
    if kind == "energy_density":
        return gj.functionals.energy_density(target=T)
    return gj.functionals.energy_density(target=T, control=f, c_a=0.5, scale=False)


@pytest.mark.parametrize("kind, all_movable", [
    ("harmonic", False), ("adaptive", False), ("adaptive", True),
    ("energy_density", False), ("energy_density_f", False)])
def test_residual_and_blocks_vs_finite_differences(kind, all_movable):
    mesh = perturbed_grid(31)
    if all_movable:
        mesh = mesh.with_fixed(np.zeros(mesh.n_nodes, bool))
    functional = _functional(kind, mesh, 31, all_movable)
    E, R, B = asm.assemble(mesh, functional)
    fr = Frozen(mesh, functional)
    assert abs(float(fr.E(fr.x0)) - E) <= 1e-14 * abs(E)
    R_fd = fr.fd_residual(mesh.movable)
    B_fd = fr.fd_blocks(mesh.movable)
    assert rel_err(R, R_fd) <= RTOL_FD
    assert rel_err(B, B_fd) <= RTOL_FD
    if kind == "adaptive" and not all_movable:
        # (f_x)_k, (f_y)_k are frozen (5.3.3): R is not the total derivative
        R_tot = fr.fd_residual(mesh.movable, E=fr.E_total)
        assert rel_err(R, R_tot) > 1e-3


# ---------------------------------------------------------------------------
# nodal derivatives [f_x]_n, [f_y]_n (end of 5.3.4 and 9.6)
# ---------------------------------------------------------------------------
_nodal_gradient_jit = jax.jit(gmetric.nodal_gradient, static_argnums=4)


def _library_nodal_gradient(mesh, f):
    simp = gj.cells.simplices(mesh)
    f = np.asarray(f, float)
    if f.ndim == 1:
        f = f[:, None]
    return np.asarray(_nodal_gradient_jit(
        jnp.asarray(mesh.points), jnp.asarray(f), jnp.asarray(simp.nodes),
        jnp.asarray(simp.nodes[:, :1]), mesh.n_nodes))


@pytest.mark.parametrize("seed", range(4))
def test_nodal_derivatives_exact_for_linear_f(seed):
    rng = np.random.default_rng(seed)
    g = perturbed_grid(seed + 40, n=6, amp=0.3)
    # a random affine image of the grid: still unfolded
    M = np.array([[1.3, 0.4], [-0.2, 0.8]]) + 0.2 * rng.uniform(-1, 1, (2, 2))
    assert np.linalg.det(M) > 0
    mesh = g.with_points(g.points @ M.T + rng.uniform(-5, 5, 2))
    assert gj.is_unfolded(mesh)
    coef = rng.uniform(-3, 3, (2, 2))
    f = mesh.points @ coef.T + rng.uniform(-1, 1, 2)          # two linear functions
    grad = _library_nodal_gradient(mesh, f)                  # (n, 2, 2)
    assert np.abs(grad - coef[None]).max() <= 1e-12 * np.abs(coef).max()
    for q in range(2):
        fx, fy = book_nodal_derivatives_53(mesh.points, book_cells(mesh), f[:, q])
        assert np.abs(fx - coef[q, 0]).max() <= 1e-12 * np.abs(coef).max()
        assert np.abs(fy - coef[q, 1]).max() <= 1e-12 * np.abs(coef).max()


def test_nodal_derivatives_match_book_for_nonlinear_f():
    mesh = perturbed_grid(50, n=6, amp=0.3)   # same shape as above: one compile
    f = control_values(mesh.points, 50)
    grad = _library_nodal_gradient(mesh, f)[:, 0]
    fx53, fy53 = book_nodal_derivatives_53(mesh.points, book_cells(mesh), f)
    fx96, fy96 = book_nodal_derivatives_96(mesh.points, mesh.cells, f)
    assert rel_err(grad[:, 0], fx53) <= 1e-13 and rel_err(grad[:, 1], fy53) <= 1e-13
    assert rel_err(fx96, fx53) <= 1e-13 and rel_err(fy96, fy53) <= 1e-13
    # a nonlinear f: the nodal values are not one constant gradient
    assert np.ptp(fx53) > 0.1


# ---------------------------------------------------------------------------
# Fig. 4.2: the 3 x 3 grid and the barrier of Theorem 4.1
# ---------------------------------------------------------------------------
def fig42_grid(centre=(0.5, 0.5)):
    """3 x 3 grid whose set of convex grids D (for the middle node) is the unit
    square with vertices at the mid-side nodes (2,1), (3,2), (2,3), (1,2).

    The uniform 3 x 3 grid of a square gives D = the square spanned by its
    mid-side nodes (the constraints from the boundary corners are the boundary
    lines themselves, which do not cut it).  Rotated by 45 degrees and scaled
    by sqrt(2), its mid-side nodes are (1,0), (1,1), (0,1), (0,0): D is the
    unit square, as in Fig. 4.2a.
    """
    s = np.linspace(-0.5, 0.5, 3)
    g = np.stack(np.meshgrid(s, s, indexing="ij"), -1) * np.sqrt(2.0)
    c, sn = np.cos(np.pi / 4), np.sin(np.pi / 4)
    g = g @ np.array([[c, -sn], [sn, c]]).T + 0.5
    g[1, 1] = centre
    return g


def test_fig42_set_D_is_unit_square():
    g = fig42_grid()
    # mid-side nodes (2,1), (3,2), (2,3), (1,2) are the square's corners
    for (i, j), p in (((2, 1), (1, 0)), ((3, 2), (1, 1)), ((2, 3), (0, 1)), ((1, 2), (0, 0))):
        assert np.allclose(g[i - 1, j - 1], p, atol=1e-15)
    mesh = gj.QuadMesh.structured(g)
    assert mesh.movable.sum() == 1 and mesh.movable[4]
    t = np.linspace(0.02, 0.98, 11)
    for a in t:
        for b in t:
            assert gj.is_unfolded(mesh.with_points(_with_centre(mesh, (a, b))),
                                  active_only=True)
    for p in [(-0.01, 0.5), (0.5, 1.01), (1.2, 0.3), (0.3, -0.05), (1.05, 1.05)]:
        assert not gj.is_unfolded(mesh.with_points(_with_centre(mesh, p)),
                                  active_only=True)


def _with_centre(mesh, p):
    x = np.array(mesh.points)
    x[4] = p
    return x


def test_fig42_infinite_barrier():
    mesh = gj.QuadMesh.structured(fig42_grid())
    prob, spec = asm.build(mesh, gj.functionals.harmonic())
    E = jax.jit(lambda x: asm.energy(x, prob, spec))
    c = np.array([0.5, 0.5])
    E0 = float(E(mesh.points))
    assert np.isfinite(E0)
    # targets on the boundary of D: vertices, edge midpoints, generic points
    targets = [(0, 0), (1, 0), (1, 1), (0, 1), (0.5, 0), (1, 0.5), (0.5, 1), (0, 0.5),
               (0.83, 0), (1, 0.21), (0.07, 1), (0, 0.64)]
    ts = 1.0 - np.array([1.0, 0.5, 0.2, 1e-1, 1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7,
                         1e-8, 1e-9])
    for p in targets:
        p = np.asarray(p, float)
        vals = np.array([float(E(_with_centre(mesh, c + t * (p - c)))) for t in ts])
        assert vals[0] == pytest.approx(E0, rel=1e-15)
        assert np.all(np.isfinite(vals))
        assert np.all(np.diff(vals) > 0), (p, vals)
        assert vals[-1] > 1e6
        # beyond the boundary of D: the barrier is +inf
        for t in (1.0 + 1e-6, 1.01, 1.3):
            v = float(E(_with_centre(mesh, c + t * (p - c))))
            assert v == np.inf
    # the library's assemble agrees (float, +inf outside D)
    E_out, _, _ = asm.assemble(mesh.with_points(_with_centre(mesh, (1.1, 0.5))),
                               gj.functionals.harmonic())
    assert E_out == np.inf


def test_fig42_minimum_at_centre():
    for start in [(0.3, 0.6), (0.9, 0.1), (0.05, 0.95)]:
        mesh = gj.QuadMesh.structured(fig42_grid(centre=start))
        res = gj.optimize(mesh, tol=1e-12)
        assert res.converged
        assert np.abs(res.mesh.points[4] - 0.5).max() < 1e-10
        # the boundary did not move
        assert np.array_equal(res.mesh.points[mesh.fixed], mesh.points[mesh.fixed])
        _, R, _ = asm.assemble(res.mesh, gj.functionals.harmonic())
        assert np.abs(R).max() < 1e-9


# ---------------------------------------------------------------------------
# 3D (d = 3): tetrahedra around one interior node
# ---------------------------------------------------------------------------
def octahedron(centre=(0.0, 0.0, 0.0), rng=None, amp=0.0):
    """The octahedron |x|_1 <= 1 split into 8 tetrahedra at the centre node 0."""
    pts = np.zeros((7, 3))
    pts[0] = centre
    for a in range(3):
        pts[1 + 2 * a, a] = 1.0        # +e_a
        pts[2 + 2 * a, a] = -1.0       # -e_a
    if rng is not None:
        pts[1:] += amp * rng.uniform(-1, 1, (6, 3))
    cells = []
    for sx in (1, -1):
        for sy in (1, -1):
            for sz in (1, -1):
                t = [0, 1 if sx > 0 else 2, 3 if sy > 0 else 4, 5 if sz > 0 else 6]
                if sx * sy * sz < 0:
                    t[2], t[3] = t[3], t[2]
                cells.append(t)
    return pts, np.array(cells)


def regular_tet_reference():
    """Edge matrix of a regular tetrahedron with unit edges (columns = edges)."""
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0.5, np.sqrt(3) / 2, 0],
                  [0.5, np.sqrt(3) / 6, np.sqrt(2.0 / 3.0)]])
    for i in range(4):
        for j in range(i):
            assert np.isclose(np.linalg.norm(v[i] - v[j]), 1.0)
    return (v[1:] - v[0]).T


def numpy_energy_3d(x, cells, kind):
    C = regular_tet_reference()
    Ci = np.linalg.inv(C)
    total = 0.0
    for t in cells:
        A = (x[t[1:]] - x[t[0]]).T
        J = A @ Ci
        dJ = np.linalg.det(J)
        if dJ <= 0:
            return np.inf
        if kind == "harmonic":                  # ||cof J||^2 / det J   (7.8)
            cof = dJ * np.linalg.inv(J).T
            total += np.sum(cof ** 2) / dJ
        else:                                   # tr(J^T J) / (3 det J^(2/3))  (9.7)
            total += np.trace(J.T @ J) / (3.0 * dJ ** (2.0 / 3.0))
    return total


@pytest.mark.parametrize("kind", ["harmonic", "energy_density"])
def test_3d_energy_residual_blocks_vs_finite_differences(kind):
    rng = np.random.default_rng(77)
    pts, cells = octahedron(centre=(0.12, -0.07, 0.05), rng=rng, amp=0.15)
    mesh = gj.TetMesh(pts, cells, fixed=np.zeros(7, bool))
    assert np.array_equal(mesh.cells, cells)          # already positively oriented
    functional = getattr(gj.functionals, kind)()
    E, R, B = asm.assemble(mesh, functional)
    assert R.shape == (7, 3) and B.shape == (7, 3, 3)
    assert abs(E - numpy_energy_3d(pts, cells, kind)) <= 1e-12 * E
    # R against central differences of the (independent) numpy energy
    R_fd = np.zeros_like(pts)
    for n in range(7):
        for i in range(3):
            xp, xm = pts.copy(), pts.copy()
            xp[n, i] += H_FD
            xm[n, i] -= H_FD
            R_fd[n, i] = (numpy_energy_3d(xp, cells, kind)
                          - numpy_energy_3d(xm, cells, kind)) / (2 * H_FD)
    assert rel_err(R, R_fd) <= RTOL_FD
    assert np.abs(R[0]).max() > 1e-2                   # centre off its optimum
    # B (3 x 3 nodal blocks) against central differences of the library R
    # (same shapes: assemble's compiled kernel is reused)
    B_fd = Frozen(mesh, functional).fd_blocks(mesh.movable)
    assert rel_err(B, B_fd) <= RTOL_FD
    assert np.allclose(B, np.swapaxes(B, 1, 2), rtol=0, atol=1e-12 * np.abs(B).max())


def _octahedron_mesh(centre):
    pts, cells = octahedron(centre=centre)
    mesh = gj.TetMesh(pts, cells)                      # default: outer nodes fixed
    assert mesh.movable.sum() == 1 and mesh.movable[0]
    return mesh


@pytest.mark.parametrize("kind", ["harmonic", "energy_density"])
def test_3d_fixed_boundary_rows_and_block_newton(kind):
    """Only the centre is movable: the other rows are 0 / I; the nodal
    quasi-Newton step x_n -= B_n^{-1} R_n (4.13, 7.10) built from the library's
    R and B converges (quadratically) to the symmetric position."""
    mesh = _octahedron_mesh((0.21, -0.13, 0.08))
    functional = getattr(gj.functionals, kind)()
    E, R, B = asm.assemble(mesh, functional)
    assert np.all(R[1:] == 0) and np.all(B[1:] == np.eye(3))
    assert np.abs(R[0]).max() > 1e-2
    x = np.array(mesh.points)
    steps = []
    for _ in range(12):
        _, R, B = asm.assemble(mesh.with_points(x), functional)
        dx = np.linalg.solve(B[0], R[0])
        x[0] -= dx
        steps.append(np.abs(dx).max())
        if steps[-1] < 1e-14:
            break
    assert np.abs(x[0]).max() < 1e-10
    E1, R1, B1 = asm.assemble(mesh.with_points(x), functional)
    assert np.abs(R1[0]).max() < 1e-9 and E1 < E
    assert np.linalg.eigvalsh(B1[0]).min() > 0


@pytest.mark.slow   # compiling the 3D solver loop takes ~20 s on CPU
@pytest.mark.parametrize("kind", ["harmonic", "energy_density"])
def test_3d_optimize_returns_to_symmetric_position(kind):
    mesh = _octahedron_mesh((0.21, -0.13, 0.08))
    functional = getattr(gj.functionals, kind)()
    E0 = asm.assemble(mesh, functional)[0]
    res = gj.optimize(mesh, functional, tol=1e-12)
    assert res.converged
    assert np.abs(res.mesh.points[0]).max() < 1e-10
    assert np.array_equal(res.mesh.points[1:], mesh.points[1:])
    assert asm.assemble(res.mesh, functional)[0] < E0


def test_sqrt_det_of_steep_metric_has_no_cancellation():
    """gbar = I + c^2 grad f grad f^T with |c grad f| = 2e8: det gbar = 1 + 4e16
    exactly, while g11 g22 - g12^2 loses it to cancellation (the NaN energies
    seen at A.2's degenerate boundary cells)."""
    import jax.numpy as jnp
    from gridjax.functionals import densities
    v = jnp.array([1.4e8, -1.43e8])
    g = jnp.eye(2) + jnp.outer(v, v)
    exact = np.sqrt(1.0 + float(v @ v))
    naive = float(g[0, 0] * g[1, 1] - g[0, 1] * g[1, 0])
    assert abs(np.sqrt(max(naive, 0.0)) - exact) > 1e-3 * exact   # the naive value is off
    got = float(densities._sqrt_det(densities.small.as_lists(g)))
    assert got == pytest.approx(exact, rel=1e-14)
    # and a full-rank metric (two components) is unchanged
    u, w = jnp.array([0.5, 0.5]), jnp.array([0.3, 0.8])
    g2 = jnp.eye(2) + jnp.outer(u, u) + jnp.outer(w, w)
    assert float(densities._sqrt_det(densities.small.as_lists(g2))) == pytest.approx(
        float(np.sqrt(np.linalg.det(np.asarray(g2)))), rel=1e-14)
