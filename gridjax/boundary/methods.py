"""Boundary node redistribution methods: what runs inside the block-Jacobi
chunk (the book's Appendix, after B. Azarenok).

The methods, selected per call (``gj.optimize(..., boundary=...)`` with the
block-Jacobi solver):

* ``"fixed"``: boundary nodes do not move (the book's "fixed position");
* ``"project"``: a boundary node makes the interior quasi-Newton step (4.14)
  and is projected back onto its curve (end of 4.5, the Appendix's
  "unconstrained minimization");
* ``"oned"``: the 1D functional (2.9) along each curve ("1-D minimization"),
  with its own c_a and tau.  On a curve the discrete (2.9) with the metric of
  the graph surface frozen at the nodes is sum_e 1 / sqrt(e^T gbar e) over the
  boundary edges e (1/(x_xi sqrt(1 + c_a^2 f_s^2)) with x_xi -> |e|);
* ``"constrained"``: minimise (A.1) I^h + sum_l lambda_l G_l by the
  quasi-Newton system (A.3), solved per boundary node as (A.4) (in the
  equivalent tangent/normal form, which needs no division by dG/dy), then the
  node is put back on the curve (G = 0).  G is the implicit curve itself,
  y - g(x) or x - g~(y) for explicit curves (switched by the local direction of
  the boundary, as the Appendix prescribes), and for parametric/tabulated curves
  y - y(t(x)) (or x - x(t(y))) with t(.) the parabola interpolating t at the
  nodes i-1, i, i+1 (the step described after (A.4));
* ``"parametric"``: the quasi-Newton step (A.5) in the curve parameter t,
  R_t = R . x_t, R_tt = x_t^T (dR/dx) x_t + R . x_tt.

Every derivative (of G, of the curve, of the 1D energy) comes from autodiff
(forward-mode jvps, vectorised over the nodes of a segment).  Every step keeps
the barrier: the block-Jacobi line search halves the common step until no cell
folds (boundary cells included).  ``Boundary(..., barrier=False)`` lets the
boundary nodes take their full step whatever happens -- the book's versions,
used to measure how a method folds.

Here: the compiled form of a :class:`~gridjax.boundary.Boundary` (static
:class:`BSpec` + per-segment arrays), the per-iteration state
(:func:`init_state`) and step (:func:`plan`) of the block-Jacobi solver, and
:func:`prepare_boundary` (also ``prepare``), which sets up the mesh and the
problem for the solver.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, NamedTuple

import jax.numpy as jnp
import numpy as np

from ..errors import BoundaryError, GridError, ShapeError, UnknownMethodError
from .measures import snap
from .projection import (_chart, _d1, _d2, _explicit_mode, _explicit_put, _grad_G,
                         _implicit_proj, _locate, _project, _wrap)
from .segments import Boundary, resolve
from .surfaces3d import (BSpec3, Surfaces, check_edges, compile_surfaces, init_state3, plan3,
                         resolve3, sliding_mask3, snap3)

__all__ = ["BSpec", "compile_boundary", "sliding_mask", "init_state", "Plan", "plan",
           "prepare_boundary", "prepare", "boundary_problem", "keep_simplices",
           "fixed_point_step", "through_nodes", "curves_through"]


# ---------------------------------------------------------------------------
# compiled form: static spec + arrays, used inside the jitted chunk
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class BSpec:
    """Hashable part of a prepared Boundary (one compile per kind of curve)."""
    kernels: tuple
    method: str
    barrier: bool
    own_tau: bool
    own_c: bool
    parabola: str = "osculating"


def compile_boundary(bnd: Boundary, mesh):
    """(BSpec, data) for the chunk kernel; data holds per-segment arrays."""
    kernels, data = [], []
    for s in bnd.segments:
        n = s.nodes
        if s.closed:
            prev, nxt = np.roll(n, 1), np.roll(n, -1)
            pos = np.arange(n.size)
        else:
            prev, nxt, pos = n[:-2], n[2:], np.arange(1, n.size - 1)
        kernels.append(s.curve.kernel())
        data.append({"all": jnp.asarray(n, jnp.int32), "ids": jnp.asarray(s.sliding, jnp.int32),
                     "prev": jnp.asarray(prev, jnp.int32), "next": jnp.asarray(nxt, jnp.int32),
                     "pos": jnp.asarray(pos, jnp.int32),
                     "closed": s.closed, "curve": s.curve.arrays()})
    # "closed" must be static: move it into the kernel tuple
    kernels = tuple((k, d.pop("closed")) for k, d in zip(kernels, data))
    opts = {"tau": jnp.asarray(1.0 if bnd.tau is None else float(bnd.tau)),
            "c": jnp.asarray(0.0 if bnd.c_a is None else float(bnd.c_a))}
    return BSpec(kernels, bnd.method, bool(bnd.barrier), bnd.tau is not None,
                 bnd.c_a is not None, bnd.parabola), {"segs": data, "opts": opts}


def sliding_mask(bnd: Boundary, n: int) -> np.ndarray:
    if isinstance(bnd, Surfaces):
        return sliding_mask3(bnd, n)
    m = np.zeros(n, bool)
    for s in bnd.segments:
        m[s.sliding] = True
    return m


def init_state(bspec: BSpec, bdata, x):
    """Per segment: curve parameters of all its nodes (parametric curves) and
    Lagrange multipliers of its sliding nodes (NaN: estimate at first use);
    nothing for 3D :class:`~gridjax.boundary.Surfaces`."""
    if isinstance(bspec, BSpec3):
        return init_state3(bspec, bdata, x)
    st = []
    for (K, closed), d in zip(bspec.kernels, bdata["segs"]):
        p = x[d["all"]]
        t = _locate(K, d["curve"], p) if K.kind == "param" else jnp.zeros(p.shape[0], x.dtype)
        st.append({"t": t, "lam": jnp.full(d["ids"].shape[0], jnp.nan, x.dtype)})
    return st


def _control_metric_c(x, prob, spec, c):
    """Nodal metric I + c^2 grad f grad f^T of the 2D functional's control (n, 2, 2)."""
    from ..functionals.metric import control_metric
    n, dd = x.shape
    if not spec.has_control:
        return jnp.broadcast_to(jnp.eye(dd, dtype=x.dtype), (n, dd, dd))
    from ..assemble import control_at_nodes
    f = control_at_nodes(x, prob, spec)
    c = jnp.broadcast_to(c, (f.shape[1],))
    return control_metric(x, f, c, prob.deriv_nodes, prob.deriv_owners, n, scale=spec.scale)


class Plan(NamedTuple):
    move: Callable      # (x_trial, factor) -> (x with boundary rows set, new state)
    unit: Any           # (n, d) boundary step at factor 1 (zero elsewhere), for convergence


def plan(bspec: BSpec, bdata, state, x, R, B, delta, prob, spec, t0):
    """The boundary step of one iteration: what each sliding node does for a
    step factor (the block-Jacobi tau after halvings)."""
    if isinstance(bspec, BSpec3):
        return Plan(*plan3(bspec, bdata, state, x, R, B, t0))
    method = bspec.method
    opts = bdata["opts"]
    gbar1 = None
    if method == "oned":
        c = opts["c"] if bspec.own_c else prob.c
        gbar1 = _control_metric_c(x, prob, spec, c)
    segfns = []
    unit = jnp.zeros_like(x)
    for (K, closed), d, st in zip(bspec.kernels, bdata["segs"], state):
        arr, ids = d["curve"], d["ids"]
        p = x[ids]
        tall = st["t"]
        t = tall[d["pos"]]
        fn = _segment_plan(method, K, closed, arr, d, tall, t, st["lam"], p, x, R[ids],
                           B[ids], delta[ids], gbar1, opts, bspec, t0)
        p1 = fn(t0 if (method == "oned" and bspec.own_tau) else jnp.asarray(1.0, x.dtype))[0]
        unit = unit.at[ids].set(p1 - p)
        segfns.append(fn)

    def move(xt, fac):
        # barrier=False: the boundary takes its full step whatever the halving
        fac = fac if bspec.barrier else t0
        new_state = []
        for fn, d, st in zip(segfns, bdata["segs"], state):
            pts, t_new, lam_new = fn(fac)
            xt = xt.at[d["ids"]].set(pts)
            new_state.append({"t": st["t"].at[d["pos"]].set(t_new), "lam": lam_new})
        return xt, new_state
    return Plan(move, unit)


def _segment_plan(method, K, closed, arr, d, tall, t, lam, p, x, R, B, dlt, gbar1, opts,
                  bspec, t0):
    """fac -> (new points, new parameters, new multipliers) for one segment."""
    m = p.shape[0]
    if method == "project":
        def fn(fac):
            q, tn = _project(K, arr, p + fac * dlt, t)
            return q, tn, lam
        return fn

    if method in ("parametric", "oned"):
        chart = _chart(K, arr, p, t)
        zero = jnp.zeros(m, x.dtype)
        if method == "parametric":
            # (A.5): R_t = R . x_t, R_tt = x_t^T (dR/dx) x_t + R . x_tt
            _, cp, cpp = _d2(chart, zero)
            Rt = jnp.sum(R * cp, 1)
            Bc = jnp.einsum("mij,mj->mi", B, cp)
            ctbc = jnp.sum(cp * Bc, 1)
            Rtt = ctbc + jnp.sum(R * cpp, 1)
            Rtt = jnp.where(Rtt > 0, Rtt, jnp.where(ctbc > 0, ctbc, 1.0))
            step = -Rt / Rtt
            scale = None
        else:
            # (2.9) on the curve: sum over boundary edges of 1/sqrt(e^T gbar e),
            # gbar frozen at the nodes (mean of the two ends)
            pa, pb = x[d["prev"]], x[d["next"]]
            Ma = 0.5 * (gbar1[d["prev"]] + gbar1[d["ids"]])
            Mb = 0.5 * (gbar1[d["ids"]] + gbar1[d["next"]])

            def e1d(s):
                q = chart(s)
                ea, eb = q - pa, pb - q
                la = jnp.einsum("mi,mij,mj->m", ea, Ma, ea)
                lb = jnp.einsum("mi,mij,mj->m", eb, Mb, eb)
                return 1.0 / jnp.sqrt(la) + 1.0 / jnp.sqrt(lb)
            _, g1, g2 = _d2(e1d, zero)
            cp = _d1(chart, zero)[1]
            h2 = jnp.sum((pb - pa) ** 2, 1)
            fallback = 4.0 / jnp.maximum(h2, 1e-300) ** 1.5 * jnp.sum(cp * cp, 1)
            step = -g1 / jnp.where(g2 > 0, g2, fallback)
            scale = opts["tau"] if bspec.own_tau else None

        def fn(fac):
            # own tau (oned): the boundary step is tau_1d times the halving ratio
            f = fac if scale is None else scale * fac / t0
            q = chart(f * step)
            tn = _wrap(K, arr, t + f * step) if K.kind == "param" else t
            return q, tn, lam
        return fn

    if method == "constrained":
        # the constraint G near each node
        if K.kind == "implicit":
            Gfn = None
            put = lambda q: (_implicit_proj(K, arr, q), t)  # noqa: E731
            Kc = K
        elif K.kind == "explicit":
            mode = _explicit_mode(K, p)

            def Gfn(q):
                if K.g is None:
                    return q[:, 0] - K.gt(q[:, 1])
                if K.gt is None:
                    return q[:, 1] - K.g(q[:, 0])
                return jnp.where(mode, q[:, 1] - K.g(q[:, 0]), q[:, 0] - K.gt(q[:, 1]))
            put = lambda q: (_explicit_put(K, q, mode), t)  # noqa: E731
            Kc = K
        else:
            # the parabola t(u) through (u, t) at nodes i-1, i, i+1, u = x or y
            # by the local direction; G = v - v(t(u)); put back: x(t(u~))
            pos = d["pos"]
            n_all = tall.shape[0]
            if closed:
                ip, inx = jnp.mod(pos - 1, n_all), jnp.mod(pos + 1, n_all)
            else:
                ip, inx = pos - 1, pos + 1
            tp, tn_ = tall[ip], tall[inx]
            if K.periodic:
                per = arr["t_hi"] - arr["t_lo"]
                tp = tp - per * jnp.round((tp - t) / per)
                tn_ = tn_ - per * jnp.round((tn_ - t) / per)
            pa, pb = x[d["prev"]], x[d["next"]]
            if bspec.parabola == "nodes":
                # the book: the parabola through (u, t) at the nodes i-1, i, i+1
                use_x = jnp.abs(pb[:, 0] - pa[:, 0]) >= jnp.abs(pb[:, 1] - pa[:, 1])
            else:
                _, cp1, cpp1 = _d2(lambda u: K.point(arr, u), t)
                use_x = jnp.abs(cp1[:, 0]) >= jnp.abs(cp1[:, 1])
            ua = jnp.where(use_x, pa[:, 0], pa[:, 1])
            ub = jnp.where(use_x, pb[:, 0], pb[:, 1])
            u0 = jnp.where(use_x, p[:, 0], p[:, 1])

            def tpar(u):
                if bspec.parabola != "nodes":
                    # osculating parabola of the inverse t(u) at the node (exact
                    # t' = 1/u_t, t'' = -u_tt/u_t^3 by autodiff of the curve)
                    ut = jnp.where(use_x, cp1[:, 0], cp1[:, 1])
                    utt = jnp.where(use_x, cpp1[:, 0], cpp1[:, 1])
                    du = u - u0
                    return t + du / ut - utt * du * du / (2 * ut ** 3)
                la = (u - u0) * (u - ub) / ((ua - u0) * (ua - ub))
                l0 = (u - ua) * (u - ub) / ((u0 - ua) * (u0 - ub))
                lb = (u - ua) * (u - u0) / ((ub - ua) * (ub - u0))
                return tp * la + t * l0 + tn_ * lb

            def Gfn(q):
                u = jnp.where(use_x, q[:, 0], q[:, 1])
                v = jnp.where(use_x, q[:, 1], q[:, 0])
                c = K.point(arr, _wrap(K, arr, tpar(u)))
                return v - jnp.where(use_x, c[:, 1], c[:, 0])

            def put(q):
                u = jnp.where(use_x, q[:, 0], q[:, 1])
                tt = _wrap(K, arr, tpar(u))
                return K.point(arr, tt), tt
            Kc = K
        g, a, Hg = _grad_G(Kc, arr, p, Gfn)
        a2 = jnp.sum(a * a, 1)
        a2 = jnp.where(a2 > 0, a2, 1.0)
        lam0 = jnp.where(jnp.isnan(lam), -jnp.sum(a * R, 1) / a2, lam)
        Hl = B + lam0[:, None, None] * Hg                      # dR/dx of (A.2)
        # (A.3) with tau = 1, in tangent/normal form: a . D = -G,
        # T^T (H D + R') = 0, a^T (H D) + |a|^2 dlam = -a^T R'
        T = jnp.stack([-a[:, 1], a[:, 0]], 1) / jnp.sqrt(a2)[:, None]
        Dn = -(g / a2)[:, None] * a
        HT = jnp.einsum("mij,mj->mi", Hl, T)
        tht = jnp.sum(T * HT, 1)
        tbt = jnp.sum(T * jnp.einsum("mij,mj->mi", B, T), 1)
        tht = jnp.where(tht > 0, tht, jnp.where(tbt > 0, tbt, 1.0))
        Rl = R + lam0[:, None] * a
        s = -(jnp.sum(T * Rl, 1) + jnp.sum(T * jnp.einsum("mij,mj->mi", Hl, Dn), 1)) / tht
        D = Dn + s[:, None] * T
        dlam = -(jnp.sum(a * Rl, 1) + jnp.sum(a * jnp.einsum("mij,mj->mi", Hl, D), 1)) / a2

        def fn(fac):
            q, tn = put(p + fac * D)
            return q, tn, lam0 + fac * dlam
        return fn
    raise UnknownMethodError(f"unknown boundary method {method!r}")


# ---------------------------------------------------------------------------
# preparation for the solver
# ---------------------------------------------------------------------------

def prepare_boundary(boundary, mesh, functional):
    """For the block-Jacobi driver: (mesh to build, problem, spec, (bspec, bdata)),
    the last None for ``None``/``"fixed"``.  Boundary nodes are snapped onto their curves; the
    sliding nodes become movable; corner triangles made of boundary nodes only
    that are not convex at the start (a corner angle >= pi) are dropped, as the
    book drops the terms that depend on no movable node (end of 4.5)."""
    return boundary_problem(boundary, mesh, functional)[:4]


def boundary_problem(boundary, mesh, functional):
    """:func:`prepare_boundary` plus what the implicit adjoint rebuilds from traced
    values: (work mesh, problem, spec, (bspec, bdata) or None, the resolved
    Boundary, the indices of the kept simplices or None)."""
    from .. import assemble as asm
    if boundary is None or (isinstance(boundary, str) and boundary == "fixed"):
        return (mesh, *asm.build(mesh, functional), None, None, None)
    if mesh.dim == 3:
        return _surfaces_problem(boundary, mesh, functional)
    if isinstance(boundary, Surfaces):
        raise GridError(f"gridjax.boundary.Surfaces is for 3D meshes; this "
                        f"{type(mesh).__name__} is {mesh.dim}D: use gridjax.boundary.Boundary")
    bnd = resolve(boundary, mesh)
    if bnd.method == "fixed":
        return (mesh, *asm.build(mesh, functional), None, None, None)
    if mesh.dim != 2:
        raise GridError("boundary redistribution is implemented for 2D and 3D meshes")
    seen = np.zeros(mesh.n_nodes, int)
    for k, s in enumerate(bnd.segments):
        if s.nodes.max() >= mesh.n_nodes:
            raise ShapeError(f"segment {k} references node {int(s.nodes.max())}, but the "
                             f"mesh has nodes 0..{mesh.n_nodes - 1}")
        seen[s.sliding] += 1
    if (seen > 1).any():
        raise BoundaryError(f"node {int(np.flatnonzero(seen > 1)[0])} slides on two segments")
    slide = sliding_mask(bnd, mesh.n_nodes)
    onb = _boundary_mask(mesh, slide, "segment")
    _check_chains(bnd, mesh)
    pts = snap(bnd, mesh.points)
    _warn_off_curve(bnd, mesh.points, pts)
    work, prob, spec, keep = _sliding_work(mesh, functional, pts, slide, onb)
    bspec, bdata = compile_boundary(bnd, work)
    return work, prob, spec, (bspec, bdata), bnd, keep


def _segment_edges(s):
    """(k, 2) consecutive node pairs of a segment (the closing pair of a closed one)."""
    n = s.nodes
    if s.closed and n[0] != n[-1]:
        n = np.append(n, n[0])
    return np.stack([n[:-1], n[1:]], axis=1)


def _check_chains(bnd, mesh):
    """A segment is a chain of boundary nodes in order along the boundary (the
    methods take a node's curve neighbours from it): every consecutive pair must
    be a boundary edge of the mesh, and no boundary edge may lie on two segments.
    A BoundaryError names the segment and the nodes."""
    owner = {tuple(e): -1 for e in np.sort(mesh.boundary_facets(), axis=1).tolist()}
    for k, s in enumerate(bnd.segments):
        for a, b in _segment_edges(s).tolist():
            key = (min(a, b), max(a, b))
            if key not in owner:
                raise BoundaryError(
                    f"segment {k}: nodes {a} and {b} follow each other in the segment but "
                    "are not the two ends of a boundary edge of the mesh; a segment lists "
                    "boundary nodes in order along the boundary, each next to the one before")
            if owner[key] >= 0:
                raise BoundaryError(f"segments {owner[key]} and {k} both contain the "
                                    f"boundary edge {a}-{b}: segments must not overlap")
            owner[key] = k


def _warn_off_curve(bnd, before, after, rtol=1e-3):
    """A MeshWarning when snapping moved a node by more than ``rtol`` of its
    segment's shortest edge: the curve given is not the one the nodes lie on."""
    import warnings

    from ..errors import MeshWarning, user_stacklevel
    x, after = np.asarray(before, np.float64), np.asarray(after)
    worst = (0.0, None, None)
    for k, s in enumerate(bnd.segments):
        e = _segment_edges(s)
        h = np.hypot(*(x[e[:, 1]] - x[e[:, 0]]).T)
        hmin = h[h > 0].min() if (h > 0).any() else np.inf   # all edges of zero length: no scale
        d = np.hypot(*(after[s.nodes] - x[s.nodes]).T) / hmin
        if d.max() > worst[0]:
            worst = (float(d.max()), int(s.nodes[np.argmax(d)]), k)
    if worst[0] > rtol:
        r, node, k = worst
        warnings.warn(MeshWarning(
            f"node {node} lies {r:.3g} edge lengths off the curve of segment {k}; it and "
            "the other segment nodes were moved onto their curves. Give the curve the "
            "boundary nodes lie on, or move them onto it first"), stacklevel=user_stacklevel())


def _boundary_mask(mesh, slide, what):
    """(n,) mask of the mesh's boundary nodes; a BoundaryError naming the first
    sliding node (of a curve ``segment`` or a ``face``) that is not one of them."""
    onb = np.zeros(mesh.n_nodes, bool)
    onb[mesh.boundary_nodes()] = True
    if (slide & ~onb).any():
        raise BoundaryError(f"{what} node {int(np.flatnonzero(slide & ~onb)[0])} is not a "
                            "boundary node of the mesh")
    return onb


def _sliding_work(mesh, functional, pts, slide, onb):
    """(work mesh, problem, spec, kept simplices or None): the sliding nodes made
    movable at ``pts``; simplices of boundary nodes only that are not positive
    at the start dropped (they depend on no interior node, end of 4.5)."""
    from .. import assemble as asm
    from ..cells import host_jacobians
    work = mesh.with_points(pts).with_fixed(mesh.fixed & ~slide)
    prob, spec = asm.build(work, functional)
    J = host_jacobians(pts, prob.nodes)
    allb = onb[np.asarray(prob.nodes)].all(axis=1)
    keep = None
    if (allb & (J <= 0)).any():
        keep = np.flatnonzero(~(allb & (J <= 0)))
        prob = keep_simplices(prob, keep)
    return work, prob, spec, keep


def _surfaces_problem(boundary, mesh, functional):
    """:func:`boundary_problem` of a 3D mesh: :class:`~gridjax.boundary.Surfaces`
    (the faces' nodes put onto their surfaces, the step of
    :func:`gridjax.boundary.surfaces3d.plan3`)."""
    from .. import assemble as asm
    bnd = resolve3(boundary, mesh)
    if bnd.method == "fixed":
        return (mesh, *asm.build(mesh, functional), None, None, None)
    slide = sliding_mask3(bnd, mesh.n_nodes)
    onb = _boundary_mask(mesh, slide, "face")
    bspec, bdata = compile_surfaces(bnd, mesh)
    pts = snap3(bspec, bdata, mesh.points)
    check_edges(bspec, bdata, pts)
    work, prob, spec, keep = _sliding_work(mesh, functional, pts, slide, onb)
    return work, prob, spec, (bspec, bdata), bnd, keep


def keep_simplices(prob, keep):
    """The problem restricted to the simplices ``keep`` (indices)."""
    return prob._replace(
        nodes=prob.nodes[keep], weight=prob.weight[keep],
        cinv=None if prob.cinv is None else prob.cinv[keep],
        metric_nodes=prob.metric_nodes[keep], active_idx=prob.active_idx[keep])


def fixed_point_step(bspec: BSpec, bdata, x, R, B, delta, prob, spec):
    """The sliding nodes' step of one iteration at factor 1, from the state of x
    itself (curve parameters located, multipliers estimated): zero exactly at a
    fixed point of the method -- the constrained minimiser for "constrained" and
    "parametric" (R tangential to the curve vanishes), the projected
    quasi-Newton fixed point for "project", the 1D functional's minimiser along
    the curve for "oned".  (n, d), zero off the sliding rows; what the implicit
    adjoint differentiates on those rows.  ``delta``: the interior step -B^-1 R."""
    state = init_state(bspec, bdata, x)
    one = jnp.asarray(1.0, x.dtype)
    return plan(bspec, bdata, state, x, R, B, delta, prob, spec, one).unit


def through_nodes(bnd: Boundary):
    """Per segment, what ``jax.grad`` rebuilds from the start grid: (curve
    nodes, spline bc) for a curve through the mesh's nodes, else None."""
    from .curves import Spline
    out = []
    for s in bnd.segments:
        if s.curve_nodes is None:
            out.append(None)
        else:
            bc = s.curve.bc if isinstance(s.curve, Spline) else "clamped"
            out.append((tuple(int(i) for i in s.curve_nodes), bc))
    return tuple(out)


def curves_through(bspec: BSpec, bdata, derived, points):
    """(bspec, bdata) with every curve through mesh nodes (``derived`` from
    :func:`through_nodes`) rebuilt as the spline through ``points`` (traced):
    the same curve at the start (a line through collinear nodes is that
    spline), now a function of the points.  The segment's kernel becomes the
    spline's, so the method's fixed point is unchanged."""
    from .curves import _SplineK, spline_arrays
    kernels, segs = [], []
    for (K, closed), d, der in zip(bspec.kernels, bdata["segs"], derived):
        if der is None:
            kernels.append((K, closed))
            segs.append(d)
            continue
        nodes, bc = der
        p = points[np.asarray(nodes)]
        if bc == "periodic":
            p = jnp.concatenate([p, p[:1]])
        kernels.append((_SplineK(periodic=bc == "periodic"), closed))
        segs.append({**d, "curve": spline_arrays(p, bc)})
    return (BSpec(tuple(kernels), bspec.method, bspec.barrier, bspec.own_tau, bspec.own_c,
                  bspec.parabola), {"segs": segs, "opts": bdata["opts"]})


#: the old name (``gridjax.solvers.drive`` imports it); other modules of gridjax
#: have their own ``prepare``, hence the longer name
prepare = prepare_boundary
