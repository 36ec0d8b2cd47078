#!/usr/bin/env python
"""gridjax against Gmsh's mesh optimisers on the same input meshes (CPU).

Peer: ``gmsh.model.mesh.optimize`` from Gmsh's Python API (PyPI package
``gmsh``, optional: without it the script says so and exits 0) with the
methods "Laplace2D", "Relocate2D" and "UntangleMeshGeometry".
gridjax: ``gj.optimize(solver="newton" | "block_jacobi", tol=1e-8)`` on
unfolded inputs, ``gj.untangle`` (and ``gj.untangle(optimize=False)``) on
tangled ones.

Inputs, all with the same nodes and fixed boundary (``--domain``, default the
folding ``swan3`` domain, n x n nodes, 41 x 41; ``--quick`` 21 x 21):

* base: ``gj.untangle`` (TFI folds) or ``gj.optimize`` of
  ``gj.domains.structured(domain, (n, n))``;
* ``quad``: the base with every interior node moved by ``--jitter`` (0.3)
  local cell sizes in a random direction (the local size of a node is the
  square root of the mean area of its quads); a move that folds a cell is
  halved until nothing is folded;
* ``tri``: the same nodes, each quad split along its 0-2 diagonal
  (``gj.TriMesh.from_quads``);
* ``quad_tangled`` / ``tri_tangled``: 5 % of the interior nodes of ``quad``
  moved further by 1.5 local cell sizes (folded).

Quality, computed here with NumPy in the same way for every result: for a
triangle the shape measure 1/e of the book's (9.5), e = tr(J^T J) / (2 det J)
with J = A C^-1, A = [x1 - x0, x2 - x0] and C = [[1, 1/2], [0, sqrt(3)/2]]
(equilateral reference; 1/e = 1 for an equilateral triangle); for a quad the
mean of 1/e over its four corner triangles (k, k+1, k-1) with C = I (e^q of
9.2).  An element with a corner J <= 0 is inverted and counts as quality 0.

How Gmsh gets the mesh: a built-in ("geo") model whose boundary is a polygon
through the boundary nodes (one geometric point per boundary node, straight
lines between them, one plane surface); the boundary nodes are added as the
mesh nodes of those points, the interior nodes as surface nodes with their
parametric coordinates (``gmsh.model.getParametrization``), then the triangles
(type 2) or quads (type 3).  ``Mesh.Renumber`` is switched off, so that node
tags keep meaning gridjax node ids + 1 after ``optimize`` (by default Gmsh
renumbers the nodes there).  Chained Gmsh methods (UntangleMeshGeometry, then
Laplace2D or Relocate2D) get a model rebuilt from the previous result, because
UntangleMeshGeometry moves x, y but leaves the parametric coordinates, which
the other two work on, where they were.

A discrete-entity model (``addDiscreteEntity``) does not work: its surface has
no parametrisation, on which Laplace2D and Relocate2D work, and
UntangleMeshGeometry only treats surfaces of type Plane.  The methods return
without a warning, having moved nothing -- except Laplace2D on triangles,
which moves a few nodes far away.  The script measures this again on every
run (cases ``gmsh_discrete_model/...``), and the stale parametric coordinates
after UntangleMeshGeometry (``gmsh_plane_model/...``).

Gmsh's Laplace2D and Relocate2D run ``--niter`` sweeps (10 and 100);
UntangleMeshGeometry takes no iteration count (``niter`` is ignored).

Timing: Gmsh's ``optimize`` call(s) alone (model built beforehand), best of
``--repeat``.  gridjax: a first call (JIT compilation included) and then the
best of ``--repeat`` warm calls; compile = first - warm.  The JIT caches are
cleared after the base mesh is made; after that they are shared within the
run (e.g. ``gj.untangle``'s barrier stage reuses the block-Jacobi code
compiled for ``gj.optimize`` on the same mesh), so a compile time is what that
call added, in the order of the table.

Besides the measure above, each Gmsh result also records how many elements
Gmsh's own ``minSICN`` finds invalid (<= 0): Gmsh orients a planar element by
its own normal, so an element flipped as a whole keeps a positive minSICN.

Usage::

    python benchmarks/bench_gmsh.py            # 41 x 41, about 2 min on 2 cores
    python benchmarks/bench_gmsh.py --quick    # 21 x 21, under a minute
    python benchmarks/bench_gmsh.py --json out.json --domain horseshoe --niter 10 100

Writes JSON {benchmark, mode, machine, records: [{case, size, metric, value,
unit}], ratios, checks} (default ``benchmarks/results/gmsh.json``).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

import gridjax as gj  # noqa: E402  (enables float64)
import jax  # noqa: E402
from gridjax.mesh import boundary_edges  # noqa: E402

DEFAULT_JSON = ROOT / "benchmarks" / "results" / "gmsh.json"

MODES = {
    "full": dict(size=41, niter=(10, 100), repeat=3),
    "quick": dict(size=21, niter=(10, 100), repeat=2),
}

GMSH_METHODS = ("Laplace2D", "Relocate2D", "UntangleMeshGeometry")
SQRT3 = math.sqrt(3.0)
#: the equilateral reference triangle's edge matrix C = [[1, 1/2], [0, sqrt(3)/2]], inverted
C_INV_TRI = np.linalg.inv(np.array([[1.0, 0.5], [0.0, SQRT3 / 2.0]]))


def say(*a):
    print(*a, flush=True)


# ---------------------------------------------------------------------------
# quality: the same measure on every result
# ---------------------------------------------------------------------------
def _inv_energy(A):
    """(det J, 1/e = 2 det J / tr(J^T J)) for a stack of 2x2 matrices J (..., 2, 2)."""
    det = A[..., 0, 0] * A[..., 1, 1] - A[..., 0, 1] * A[..., 1, 0]
    frob = (A * A).sum(axis=(-2, -1))
    return det, 2.0 * det / np.maximum(frob, 1e-300)


def element_quality(points, cells):
    """(quality per element in [0, 1], inverted mask).

    Triangles: 1/e^t of (9.5) with the equilateral reference.  Quads: mean of
    1/e over the corner triangles (k, k+1, k-1) with the square reference
    (e^q of 9.2).  Inverted (any corner J <= 0) elements get quality 0.
    """
    x = np.asarray(points, float)[np.asarray(cells)]          # (m, k, 2)
    k = x.shape[1]
    if k == 3:
        A = np.stack([x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]], axis=-1)   # columns = edges
        det, q = _inv_energy(A @ C_INV_TRI)
        det, q = det[:, None], q[:, None]
    elif k == 4:
        nxt, prv = np.roll(x, -1, axis=1), np.roll(x, 1, axis=1)
        A = np.stack([nxt - x, prv - x], axis=-1)                # (m, 4, 2, 2)
        det, q = _inv_energy(A)
    else:
        raise ValueError(f"cells must have 3 or 4 nodes, got {k}")
    inverted = (det <= 0).any(axis=1)
    qual = np.where(inverted, 0.0, q.mean(axis=1))
    return qual, inverted


def summarise(mesh, points, reference_points):
    """Inverted count, min/mean quality, largest move of a fixed node."""
    qual, inv = element_quality(points, mesh.cells)
    fixed = mesh.fixed
    moved = float(np.abs(np.asarray(points) - reference_points)[fixed].max()) if fixed.any() else 0.0
    return {"inverted": int(inv.sum()), "min_quality": float(qual.min()),
            "mean_quality": float(qual.mean()), "boundary_moved": moved,
            "gj_folded_cells": int(gj.folded_cells(mesh.with_points(points)).size)}


# ---------------------------------------------------------------------------
# inputs
# ---------------------------------------------------------------------------
def node_sizes(mesh: gj.QuadMesh) -> np.ndarray:
    """sqrt of the mean area of the cells around each node."""
    x = mesh.points[mesh.cells]
    area = 0.5 * np.abs((x[..., 0] * np.roll(x[..., 1], -1, 1)
                         - np.roll(x[..., 0], -1, 1) * x[..., 1]).sum(1))
    n = mesh.n_nodes
    s = np.bincount(mesh.cells.ravel(), np.repeat(area, mesh.cells.shape[1]), minlength=n)
    c = np.bincount(mesh.cells.ravel(), minlength=n)
    return np.sqrt(s / np.maximum(c, 1))


def random_moves(rng, h, scale, count):
    ang = rng.uniform(0.0, 2.0 * np.pi, count)
    return (scale * h)[:, None] * np.c_[np.cos(ang), np.sin(ang)]


def jitter(base: gj.QuadMesh, scale: float, rng) -> tuple[gj.QuadMesh, int]:
    """Move interior nodes by ``scale`` local cell sizes; halve moves that fold."""
    mov = np.flatnonzero(base.movable)
    h = node_sizes(base)[mov]
    d = random_moves(rng, h, scale, mov.size)
    halvings = 0
    for _ in range(60):
        pts = base.points.copy()
        pts[mov] += d
        mesh = base.with_points(pts)
        bad = gj.folded_cells(mesh)
        if bad.size == 0:
            return mesh, halvings
        bad_nodes = np.zeros(base.n_nodes, bool)
        bad_nodes[mesh.cells[bad].ravel()] = True
        d[bad_nodes[mov]] *= 0.5
        halvings += 1
    raise RuntimeError("could not jitter the mesh without folding it")


def tangle(mesh: gj.QuadMesh, fraction: float, scale: float, rng) -> gj.QuadMesh:
    mov = np.flatnonzero(mesh.movable)
    k = max(1, int(round(fraction * mov.size)))
    for _ in range(20):
        pick = rng.choice(mov, size=k, replace=False)
        pts = mesh.points.copy()
        pts[pick] += random_moves(rng, node_sizes(mesh)[pick], scale, k)
        out = mesh.with_points(pts)
        if gj.count_folded(out) > 0:
            return out
    raise RuntimeError("tangling did not fold any cell")


def build_inputs(domain: str, n: int, jitter_scale: float, tangle_fraction: float,
                 tangle_scale: float, seed: int, rec):
    rng = np.random.default_rng(seed)
    grid = gj.domains.structured(domain, (n, n))
    folded0 = gj.count_folded(grid)
    t0 = time.perf_counter()
    res = gj.untangle(grid) if folded0 else gj.optimize(grid, solver="newton", tol=1e-8)
    t_base = time.perf_counter() - t0
    base = res.mesh
    if gj.count_folded(base):
        raise RuntimeError(f"base mesh of {domain} is still folded: {res.message}")
    quad, halvings = jitter(base, jitter_scale, rng)
    quad_t = tangle(quad, tangle_fraction, tangle_scale, rng)
    size = f"{n}x{n}"
    rec.add("base", size, "tfi_folded_simplices", folded0, "count")
    rec.add("base", size, "seconds_incl_compile", t_base, "s")
    rec.add("base", size, "converged", bool(res.converged), "bool")
    rec.add("quad", size, "jitter_halvings", halvings, "count")
    say(f"base: {domain} {size}, TFI folded simplices {folded0}, "
        f"{'untangle' if folded0 else 'optimize'} {t_base:.1f} s (incl. compile), "
        f"converged={res.converged}; jitter {jitter_scale} h ({halvings} halvings), "
        f"tangled: {tangle_fraction:.0%} of interior nodes by {tangle_scale} h")
    return {
        "tri": gj.TriMesh.from_quads(quad),
        "quad": quad,
        "tri_tangled": gj.TriMesh.from_quads(quad_t),
        "quad_tangled": quad_t,
    }


# ---------------------------------------------------------------------------
# Gmsh
# ---------------------------------------------------------------------------
def import_gmsh():
    """(module, None) or (None, reason)."""
    try:
        import gmsh  # noqa: F401
    except ImportError as e:          # not installed, or a missing system library
        return None, f"{type(e).__name__}: {e}"
    except OSError as e:              # pragma: no cover - libgmsh.so failed to load
        return None, f"{type(e).__name__}: {e}"
    return gmsh, None


def boundary_loops(mesh) -> list[np.ndarray]:
    """The boundary node ids as closed loops in the mesh's edge direction (the
    outer loop counter-clockwise, holes clockwise), the longest first."""
    e = boundary_edges(mesh.cells, mesh.facets)
    nxt = {int(a): int(b) for a, b in e}
    if len(nxt) != len(e):
        raise ValueError("boundary is not a union of simple loops")
    left, loops = set(nxt), []
    while left:
        loop = [min(left)]
        while nxt[loop[-1]] != loop[0]:
            loop.append(nxt[loop[-1]])
            if len(loop) > len(e):
                raise ValueError("boundary is not a union of simple loops")
        left -= set(loop)
        loops.append(np.array(loop))
    return sorted(loops, key=len, reverse=True)


def boundary_loop(mesh) -> np.ndarray:
    """Boundary node ids in counter-clockwise order (one loop only)."""
    loops = boundary_loops(mesh)
    if len(loops) != 1:
        raise ValueError("boundary has more than one loop (holes are not supported)")
    return loops[0]


class GmshModel:
    """One Gmsh model holding a gridjax mesh; node tag = gridjax id + 1."""

    def __init__(self, gmsh, mesh, kind="plane"):
        self.gmsh, self.mesh, self.n = gmsh, mesh, mesh.n_nodes
        g = gmsh
        g.model.add(f"bench{id(self)}")
        pts = np.asarray(mesh.points, float)
        loops = boundary_loops(mesh)
        loop = np.concatenate(loops)
        if not np.all(mesh.fixed[loop]) or mesh.fixed.sum() != loop.size:
            raise ValueError("the benchmark expects exactly the boundary nodes to be fixed")
        inner = np.flatnonzero(mesh.movable)
        etype = {3: 2, 4: 3}[mesh.cells.shape[1]]
        if kind == "plane":
            # one geometric point per boundary node, a line per boundary edge,
            # a curve loop per boundary loop (the outer one first, then holes)
            start = 0
            for li, lp in enumerate(loops):
                nb = lp.size
                for k, i in enumerate(lp):
                    g.model.geo.addPoint(pts[i, 0], pts[i, 1], 0.0, tag=start + k + 1)
                for k in range(nb):
                    g.model.geo.addLine(start + k + 1, start + (k + 1) % nb + 1,
                                        tag=start + k + 1)
                g.model.geo.addCurveLoop(list(range(start + 1, start + nb + 1)), li + 1)
                start += nb
            g.model.geo.addPlaneSurface(list(range(1, len(loops) + 1)), 1)
            g.model.geo.synchronize()
            for k, i in enumerate(loop):
                g.model.mesh.addNodes(0, k + 1, [int(i) + 1], [pts[i, 0], pts[i, 1], 0.0])
            xyz = np.c_[pts[inner], np.zeros(inner.size)].ravel()
            uv = np.asarray(g.model.getParametrization(2, 1, xyz.tolist()))
            back = np.asarray(g.model.getValue(2, 1, uv.tolist())).reshape(-1, 3)
            if np.abs(back[:, :2] - pts[inner]).max() > 1e-9 * max(1.0, np.abs(pts).max()):
                raise RuntimeError("Gmsh plane parametrisation does not reproduce the nodes")
            g.model.mesh.addNodes(2, 1, (inner + 1).tolist(), xyz.tolist(), uv.tolist())
        elif kind == "discrete":
            g.model.addDiscreteEntity(1, 1)
            g.model.addDiscreteEntity(2, 1, [1])
            xyz = np.c_[pts, np.zeros(self.n)]
            g.model.mesh.addNodes(1, 1, (loop + 1).tolist(), xyz[loop].ravel().tolist())
            g.model.mesh.addNodes(2, 1, (inner + 1).tolist(), xyz[inner].ravel().tolist())
        else:
            raise ValueError(kind)
        g.model.mesh.addElementsByType(1, etype, [], (mesh.cells + 1).ravel().tolist())

    def points(self) -> np.ndarray:
        tags, coord, _ = self.gmsh.model.mesh.getNodes()
        tags = np.asarray(tags, np.int64) - 1
        if tags.size != self.n or set(tags.tolist()) != set(range(self.n)):
            raise RuntimeError("Gmsh changed the node tags")
        out = np.empty((self.n, 3))
        out[tags] = np.asarray(coord).reshape(-1, 3)
        return out[:, :2]

    def count_nonpositive_sicn(self) -> int:
        """Elements with Gmsh's own minSICN <= 0 (Gmsh's idea of invalid)."""
        _, etags, _ = self.gmsh.model.mesh.getElements(2, 1)
        q = np.asarray(self.gmsh.model.mesh.getElementQualities(etags[0], "minSICN"))
        return int((q <= 0).sum())

    def parametric_mismatch(self) -> float:
        """max |x - S(u, v)| over the surface nodes (0 when (u, v) are current)."""
        tags, coord, uv = self.gmsh.model.mesh.getNodes(2, 1, includeBoundary=False,
                                                          returnParametricCoord=True)
        back = np.asarray(self.gmsh.model.getValue(2, 1, list(uv))).reshape(-1, 3)
        return float(np.abs(back - np.asarray(coord).reshape(-1, 3)).max())

    def optimize(self, method, niter):
        t0 = time.perf_counter()
        self.gmsh.model.mesh.optimize(method, force=True, niter=niter)
        return time.perf_counter() - t0

    def remove(self):
        self.gmsh.model.remove()


def run_gmsh(gmsh, mesh, steps, repeat):
    """steps: [(method, niter), ...] applied in order; best total time of ``repeat``.

    Each step gets a model built afresh from the previous step's nodes: after
    UntangleMeshGeometry the surface nodes' parametric coordinates are stale
    (it moves x, y only), and Laplace2D / Relocate2D work on the parametric
    coordinates.  Returns (seconds, points, Gmsh warnings/errors, number of
    elements whose minSICN Gmsh itself finds <= 0 after the last step).
    """
    best, pts, log, sicn_bad = math.inf, None, [], None
    for _ in range(repeat):
        gmsh.logger.start()
        t, cur, bad = 0.0, mesh, None
        try:
            for method, niter in steps:
                model = GmshModel(gmsh, cur)
                try:
                    t += model.optimize(method, niter)
                    cur = cur.with_points(model.points())
                    bad = model.count_nonpositive_sicn()
                finally:
                    model.remove()
        finally:
            lines = [line for line in gmsh.logger.get() if line.startswith(("Warning", "Error"))]
            gmsh.logger.stop()
        if t < best:
            best, pts, log, sicn_bad = t, np.asarray(cur.points), lines, bad
    return best, pts, log, sicn_bad


def gmsh_behaviour(gmsh, meshes, size, rec):
    """Facts about Gmsh found while setting the benchmark up, measured again.

    * a discrete-entity model (``addDiscreteEntity``): nodes moved and elements
      inverted by each method (the surface has no parametrisation);
    * after UntangleMeshGeometry on the plane model: the largest distance
      between a surface node and the surface point of its parametric
      coordinates (> 0: the parametric coordinates were not updated).
    """
    out = {}
    for inp in ("tri", "quad"):
        mesh = meshes[inp]
        for method in GMSH_METHODS:
            model = GmshModel(gmsh, mesh, kind="discrete")
            try:
                model.optimize(method, 10)
                pts = model.points()
            finally:
                model.remove()
            d = np.abs(pts - mesh.points).max(axis=1)
            _, inv = element_quality(pts, mesh.cells)
            case = f"gmsh_discrete_model/{inp}/{method}"
            rec.add(case, size, "nodes_moved", int((d > 0).sum()), "count")
            rec.add(case, size, "max_node_move", float(d.max()), "length")
            rec.add(case, size, "inverted", int(inv.sum()), "count")
            out[("discrete", inp, method)] = (int((d > 0).sum()), int(inv.sum()))
    mesh = meshes["tri_tangled"]
    model = GmshModel(gmsh, mesh)
    try:
        model.optimize("UntangleMeshGeometry", 1)
        stale = model.parametric_mismatch()
    finally:
        model.remove()
    rec.add("gmsh_plane_model/tri_tangled/UntangleMeshGeometry", size,
            "max_distance_node_to_S(uv)", stale, "length")
    out["stale_uv"] = stale
    return out


# ---------------------------------------------------------------------------
# gridjax
# ---------------------------------------------------------------------------
def run_gridjax(fn, repeat):
    t0 = time.perf_counter()
    res = fn()
    first = time.perf_counter() - t0
    warm = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = fn()
        warm = min(warm, time.perf_counter() - t0)
    return first, warm, res


# ---------------------------------------------------------------------------
# recording
# ---------------------------------------------------------------------------
def machine_info(gmsh) -> dict:
    """benchmarks.common.machine_info plus the Gmsh version and thread count."""
    from benchmarks.common import machine_info as common_info
    info = common_info()
    if gmsh is not None:
        info["gmsh"] = getattr(gmsh, "__version__", "?")
        info["gmsh_num_threads"] = gmsh.option.getNumber("General.NumThreads")
    return info


class Recorder:
    def __init__(self):
        self.records, self.ratios, self.checks, self.rows = [], [], [], []

    def add(self, case, size, metric, value, unit):
        self.records.append({"case": case, "size": size, "metric": metric,
                             "value": value, "unit": unit})

    def ratio(self, case, size, metric, value, better):
        """``better``: the direction that is better for gridjax ("higher" or
        "lower"); ``name`` is unique, for ``benchmarks/common.py``'s compare."""
        self.ratios.append({"name": f"{size} {case}: {metric}", "case": case, "size": size,
                            "metric": metric, "value": float(value), "unit": "x",
                            "better": better})

    def check(self, name, size, value, ok):
        self.checks.append({"check": name, "size": size, "value": value, "tol": None,
                            "ok": bool(ok)})


def record_result(rec, size, inp, method, stats, seconds=None, extra=None):
    case = f"{inp}/{method}"
    row = {"input": inp, "method": method, "seconds": seconds, **stats, **(extra or {})}
    rec.rows.append(row)
    if seconds is not None:
        rec.add(case, size, "seconds", seconds, "s")
    for k in ("inverted", "gj_folded_cells"):
        rec.add(case, size, k, stats[k], "count")
    for k in ("min_quality", "mean_quality"):
        rec.add(case, size, k, stats[k], "1")
    rec.add(case, size, "boundary_moved", stats["boundary_moved"], "length")
    for k, v in (extra or {}).items():
        unit = "s" if k.endswith("seconds") else \
            "count" if k in ("iterations", "gmsh_minSICN_nonpositive") else \
            "bool" if isinstance(v, bool) else "1"
        if not isinstance(v, (list, str)):
            rec.add(case, size, k, v, unit)
    return row


def fmt(v, spec):
    width = int("".join(c for c in spec.split(".")[0] if c.isdigit()) or 0)
    return format("-", f">{width}") if v is None else format(v, spec)


def print_table(rows):
    head = (f"{'input':<13} {'method':<41} {'seconds':>8} {'compile':>7} {'inverted':>8} "
            f"{'min q':>7} {'mean q':>7} {'bnd moved':>9} {'to gj':>7}  notes")
    say(head)
    say("-" * len(head))
    last = None
    for r in rows:
        if last is not None and r["input"] != last:
            say("")
        last = r["input"]
        notes = []
        if "converged" in r:
            notes.append(f"conv={r['converged']} it={r['iterations']}")
        if r.get("gmsh_minSICN_nonpositive") is not None:
            notes.append(f"gmsh SICN<=0: {r['gmsh_minSICN_nonpositive']}")
        if r.get("gmsh_log"):
            notes.append("; ".join(r["gmsh_log"])[:60])
        say(f"{r['input']:<13} {r['method']:<41} {fmt(r['seconds'], '8.4f')} "
            f"{fmt(r.get('compile_seconds'), '7.2f')} {r['inverted']:>8d} "
            f"{r['min_quality']:7.4f} {r['mean_quality']:7.4f} {r['boundary_moved']:9.2e} "
            f"{fmt(r.get('dist_to_gj_h'), '7.3f')}  " + " ".join(notes))


# ---------------------------------------------------------------------------
# main
# ---------------------------------------------------------------------------
def gridjax_methods(inp):
    if inp.endswith("tangled"):
        return [("gj.untangle(optimize=False)", lambda m: gj.untangle(m, optimize=False)),
                ("gj.untangle", lambda m: gj.untangle(m))]
    # (the default harmonic functional: on quads twice the energy density of
    # 9.2, on triangles, with gridjax's equilateral reference, twice that of
    # 9.5 -- so it has the optimum of the density the quality measure inverts)
    return [("gj.optimize(newton)", lambda m: gj.optimize(m, solver="newton", tol=1e-8)),
            ("gj.optimize(block_jacobi)",
             lambda m: gj.optimize(m, solver="block_jacobi", tol=1e-8))]


def gmsh_steps(inp, niters):
    steps = []
    for method in ("Laplace2D", "Relocate2D"):
        for k in niters:
            steps.append((f"gmsh {method}(niter={k})", [(method, k)]))
    steps.append(("gmsh UntangleMeshGeometry", [("UntangleMeshGeometry", 1)]))
    if inp.endswith("tangled"):
        k = max(niters)
        for method in ("Laplace2D", "Relocate2D"):
            steps.append((f"gmsh UntangleMeshGeometry+{method}({k})",
                          [("UntangleMeshGeometry", 1), (method, k)]))
    return steps


def main(argv=None) -> dict:
    """Run the benchmark; returns the JSON dict (see :func:`run` for the exit code)."""
    return run(argv)[0]


def run(argv=None) -> tuple[dict, int]:
    """(JSON dict, exit code: 0; 1 a --compare regression; 2 a failed check)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="21 x 21 nodes instead of 41 x 41")
    ap.add_argument("--json", default=str(DEFAULT_JSON), help="output JSON path")
    ap.add_argument("--size", type=int, default=None, help="nodes per side (overrides the mode)")
    ap.add_argument("--domain", default="swan3", help="gj.domains.structured name (default swan3)")
    ap.add_argument("--niter", type=int, nargs="+", default=None,
                    help="Gmsh iterations for Laplace2D / Relocate2D (default 10 100)")
    ap.add_argument("--repeat", type=int, default=None, help="timed repetitions (best is kept)")
    ap.add_argument("--jitter", type=float, default=0.3, help="interior moves, in cell sizes")
    ap.add_argument("--tangle-fraction", type=float, default=0.05)
    ap.add_argument("--tangle-scale", type=float, default=1.5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--inputs", nargs="+", default=["tri", "quad", "tri_tangled", "quad_tangled"],
                    choices=["tri", "quad", "tri_tangled", "quad_tangled"])
    ap.add_argument("--compare", metavar="BASELINE.json", default=None,
                    help="compare the ratios with a baseline JSON by benchmarks/common.py "
                    "(if present); exit 1 on a regression")
    ap.add_argument("--threshold", type=float, default=0.2,
                    help="relative regression threshold for --compare (default 0.2)")
    args = ap.parse_args(argv)
    mode = "quick" if args.quick else "full"
    cfg = MODES[mode]
    n = args.size or cfg["size"]
    niters = tuple(args.niter or cfg["niter"])
    repeat = args.repeat or cfg["repeat"]
    size = f"{n}x{n}"
    command = " ".join([Path(sys.argv[0]).name] + list(sys.argv[1:] if argv is None else argv))

    gmsh, why = import_gmsh()
    if gmsh is None:
        say(f"bench_gmsh: Gmsh's Python API is not available ({why}); "
            "install it with `pip install gmsh` (it needs the system libraries libGLU, "
            "libXcursor, libXft, libXinerama). Nothing was measured.")
        out = {"benchmark": "gmsh", "mode": mode, "command": command, "skipped": why}
        if args.json:
            path = Path(args.json)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(out, indent=1))
        return out, 0

    t_start = time.perf_counter()
    initialized_here = not gmsh.isInitialized()
    if initialized_here:
        gmsh.initialize(readConfigFiles=False)
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.option.setNumber("Mesh.Renumber", 0)   # keep node tags = gridjax ids + 1
    try:
        info = machine_info(gmsh)
        say(f"gridjax vs Gmsh {info['gmsh']} mesh optimisers, mode={mode}, {args.domain} "
            f"{size}, repeat={repeat}, Gmsh niter={list(niters)}")
        say(f"jax {info['jax']}, numpy {info['numpy']}, python {info['python']}, "
            f"cpu: {info.get('cpu_model', '?')}, cpu_count={info['cpu_count']}, "
            f"gmsh threads={info['gmsh_num_threads']:g}")
        rec = Recorder()
        meshes = build_inputs(args.domain, n, args.jitter, args.tangle_fraction,
                              args.tangle_scale, args.seed, rec)
        # forget the code compiled for the base mesh, so that each method's
        # first call below compiles what it needs (shared caches aside)
        jax.clear_caches()
        facts = gmsh_behaviour(gmsh, meshes, size, rec)

        h = node_sizes(meshes["quad"])     # the same nodes in every input
        results = {}
        for inp in args.inputs:
            mesh = meshes[inp]
            x0 = np.asarray(mesh.points)
            res_inp, pts = {}, {"input (before)": x0}
            res_inp["input (before)"] = record_result(rec, size, inp, "input (before)",
                                                      summarise(mesh, x0, x0))
            for name, fn in gridjax_methods(inp):
                first, warm, res = run_gridjax(lambda: fn(mesh), repeat)
                pts[name] = np.asarray(res.mesh.points)
                stats = summarise(mesh, pts[name], x0)
                res_inp[name] = record_result(
                    rec, size, inp, name, stats, warm,
                    {"first_call_seconds": first, "compile_seconds": max(first - warm, 0.0),
                     "converged": bool(res.converged), "iterations": int(res.iterations)})
                rec.check(f"{inp}/{name}: no inverted element", size, stats["inverted"],
                          stats["inverted"] == 0)
                rec.check(f"{inp}/{name}: boundary fixed", size, stats["boundary_moved"],
                          stats["boundary_moved"] == 0.0)
                rec.check(f"{inp}/{name}: converged", size, bool(res.converged),
                          bool(res.converged))
            for name, steps in gmsh_steps(inp, niters):
                t, pts[name], log, sicn_bad = run_gmsh(gmsh, mesh, steps, repeat)
                stats = summarise(mesh, pts[name], x0)
                extra = {"gmsh_minSICN_nonpositive": sicn_bad}
                if log:
                    extra["gmsh_log"] = log
                res_inp[name] = record_result(rec, size, inp, name, stats, t, extra)

            # how far each result is from gridjax's (harmonic) optimum
            ref = "gj.untangle" if inp.endswith("tangled") else "gj.optimize(newton)"
            for name, row in res_inp.items():
                d = float((np.linalg.norm(pts[name] - pts[ref], axis=1) / h).max())
                row["dist_to_gj_h"] = d
                rec.add(f"{inp}/{name}", size, f"max_node_distance_to_{ref}", d,
                        "local cell sizes")

            # ratios measured in this run: Gmsh / gridjax
            refs = ["gj.untangle"] if inp.endswith("tangled") else \
                ["gj.optimize(newton)", "gj.optimize(block_jacobi)"]
            for g in (k for k in res_inp if k.startswith("gmsh")):
                for r in refs:
                    G, R = res_inp[g], res_inp[r]
                    case = f"{inp}/{g} vs {r}"
                    if R["seconds"] > 0:
                        rec.ratio(case, size, "time gmsh/gridjax",
                                  G["seconds"] / R["seconds"], better="higher")
                    for k in ("min_quality", "mean_quality"):
                        if R[k] > 0:
                            rec.ratio(case, size, f"{k} gmsh/gridjax", G[k] / R[k],
                                      better="lower")
            results[inp] = res_inp

        total = time.perf_counter() - t_start
        say("")
        print_table(rec.rows)
        say(f"\nseconds: Gmsh optimize call(s) / gridjax warm call, best of {repeat}; "
            "compile: gridjax first call - warm call; quality: 1/e (9.5 / 9.2), 0 = inverted; "
            "bnd moved: largest move of a fixed (boundary) node; to gj: largest distance "
            "of a node from gridjax's result (gj.optimize(newton), tangled: gj.untangle) "
            "in local cell sizes; gmsh SICN<=0: elements Gmsh's own minSICN calls invalid")
        say("\nratios gmsh/gridjax (vs gj.optimize(newton) / gj.untangle):")
        for r in rec.ratios:
            if "block_jacobi" not in r["case"]:
                say(f"  {r['case']:<75} {r['metric']:<26} {r['value']:8.3f}")
        say("\nGmsh on a discrete-entity model (nodes moved, elements inverted): "
            + ", ".join(f"{i}/{m} ({v[0]}, {v[1]})" for k, v in facts.items()
                        if k != "stale_uv" for i, m in [k[1:]]))
        say(f"Gmsh plane model after UntangleMeshGeometry: max |x - S(u,v)| = "
            f"{facts['stale_uv']:.3g} (parametric coordinates not updated)")
        try:
            info["loadavg_end"] = [round(v, 2) for v in os.getloadavg()]
        except OSError:  # pragma: no cover
            pass
        bad = [c for c in rec.checks if not c["ok"]]
        say(f"checks: {len(rec.checks) - len(bad)}/{len(rec.checks)} passed"
            + ("".join(f"\n  FAILED: {c['check']} ({c['value']})" for c in bad))
            + f"; total {total:.1f} s")
        out = {"benchmark": "gmsh", "mode": mode, "command": command, "seconds": total,
               "domain": args.domain, "size": size, "niter": list(niters), "repeat": repeat,
               "jitter": args.jitter, "tangle_fraction": args.tangle_fraction,
               "tangle_scale": args.tangle_scale, "seed": args.seed,
               "machine": info, "records": rec.records, "ratios": rec.ratios,
               "checks": rec.checks, "table": rec.rows}
        if args.json:
            path = Path(args.json)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(out, indent=1, default=float))
            say(f"wrote {path}")
        code = 2 if bad else 0
        if args.compare:
            try:
                from benchmarks.common import compare
            except ImportError as e:
                say(f"--compare needs benchmarks/common.py ({e})")
                return out, 2
            code = code or (1 if compare(json.loads(json.dumps(out, default=float)),
                                         args.compare, args.threshold) else 0)
        return out, code
    finally:
        if initialized_here:
            gmsh.finalize()


if __name__ == "__main__":
    sys.exit(run()[1])
