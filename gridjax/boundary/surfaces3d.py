"""Sliding boundary nodes in 3D: nodes on planes and implicit surfaces G(x) = 0.

The three-dimensional analogue of the Appendix's "unconstrained minimization"
(the ``"project"`` method: "the boundary nodes are treated as interior and the
vectors of shift are projected onto the boundary", end of 4.5): every
boundary node of a :class:`Face` makes the interior quasi-Newton step (7.10)
delta = -B^-1 R of the block-Jacobi solver, restricted to the tangent plane of
its surface (delta minus its component along grad G), and is put back on
G = 0 by Newton steps along grad G (autodiff).  A node on two faces (an edge
of the block) moves along the intersection curve: its step is projected on
t = grad G1 x grad G2, and it returns to both surfaces (the minimal-norm Newton
step for the two constraints); a node on three or more faces (a corner), on a
fixed face or on none stays where it is.  The block-Jacobi line search halves
the common step factor until no tetrahedron of (7.5) folds (and, with
``accept="energy"``, the energy does not rise), so the barrier is kept as in
2D.  The Appendix's other methods ("oned", "constrained", "parametric") are
2D only: :class:`~gridjax.errors.UnsupportedBoundaryError`.

Surfaces: :class:`Plane` (point, normal) and :class:`ImplicitSurface`
(a JAX callable G of points (k, 3) -> (k,)).  The spec: :class:`Surfaces`
(a list of :class:`Face`\\ s, or a dict side name -> surface for a structured
HexMesh, or None: derived from the mesh, :func:`from_mesh3`); ``gj.optimize(
mesh, boundary="project")`` on a 3D mesh derives the planar faces of its
boundary.

Here also the compiled form (:class:`BSpec3`: one group of nodes per tuple of
surface kernels, planes sharing one kernel with per-node arrays, so every
block bounded by planes runs the same program) and the per-iteration step
(:func:`plan3`) that :mod:`gridjax.boundary.methods` dispatches to.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from .. import small
from ..errors import BoundaryError, GridError, ShapeError, UnknownMethodError, \
    UnsupportedBoundaryError, flag_arg, real_array
from .projection import _NEWTON
from .segments import METHODS

__all__ = ["Plane", "ImplicitSurface", "Face", "Surfaces", "METHODS3", "SIDES3",
           "from_mesh3", "resolve3"]

#: the methods that run on 3D meshes (the others of METHODS are 2D only)
METHODS3 = ("fixed", "project")
#: the six sides of a structured (i*, j*, k*) grid, as in gj.domains' blocks:
#: i = 1, i = i*, j = 1, j = j*, k = 1, k = k*
SIDES3 = ("left", "right", "front", "back", "bottom", "top")
#: relative tolerance of the coplanarity test of derived faces (to the diameter)
PLANAR_RTOL = 1e-10


# ---------------------------------------------------------------------------
# surfaces and their kernels
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class _PlaneK:
    """n . q - c with unit n and c per node (every plane shares this kernel)."""
    kind = "plane"

    def g(self, arr, q):
        return jnp.sum(q * arr["n"], 1) - arr["c"]


_PLANE = _PlaneK()


@dataclass(frozen=True)
class _ImplicitSK:
    """A user's G (one compile per callable; its params are per-node arrays)."""
    G: Callable
    with_params: bool = False
    kind = "implicit"

    def g(self, arr, q):
        v = self.G(q, arr["params"]) if self.with_params else self.G(q)
        return jnp.reshape(v, (q.shape[0],))


class Surface:
    """Base class of the 3D boundary surfaces."""

    def kernel(self):
        raise NotImplementedError

    def arrays(self) -> dict:
        return {}


@dataclass(frozen=True, eq=False)
class Plane(Surface):
    """The plane through ``point`` with normal ``normal`` (any length > 0)."""
    point: Any
    normal: Any

    def __post_init__(self):
        p = real_array("Plane point", self.point).reshape(-1)
        n = real_array("Plane normal", self.normal).reshape(-1)
        if p.shape != (3,) or n.shape != (3,):
            raise ShapeError(f"Plane point and normal must have 3 entries, got {p.shape}, "
                             f"{n.shape}")
        ln = np.linalg.norm(n)
        if not (np.isfinite(ln) and ln > 0 and np.isfinite(p).all()):
            raise GridError(f"Plane needs a finite point and a non-zero normal, got {p}, {n}")
        object.__setattr__(self, "point", p)
        object.__setattr__(self, "normal", n / ln)

    def kernel(self):
        return _PLANE

    def arrays(self):
        return {"n": self.normal, "c": np.float64(self.normal @ self.point)}


@dataclass(frozen=True, eq=False)
class ImplicitSurface(Surface):
    """The surface G(x) = 0, G a JAX-traceable callable of points (k, 3) -> (k,)
    (rows independent; grad G by autodiff, non-zero on the surface).

    ``params``: a pytree of arrays; then G is called as G(points, params) with
    every leaf given a leading node axis (k, ...).  Surfaces sharing one G with
    different params (spheres of different radii, ...) share one compiled
    solver program, as every :class:`Plane` does."""
    G: Callable
    params: Any = None

    def __post_init__(self):
        if not callable(self.G):
            raise GridError(f"ImplicitSurface needs a callable G(points) -> values, got "
                            f"{type(self.G).__name__}")
        if self.params is not None:
            object.__setattr__(self, "params", jax.tree_util.tree_map(
                lambda a: real_array("ImplicitSurface params", a), self.params))

    def kernel(self):
        return _ImplicitSK(self.G, self.params is not None)

    def arrays(self):
        return {} if self.params is None else {"params": self.params}


def _as_surface(s):
    if s is None or (isinstance(s, str) and s == "fixed"):
        return None
    if isinstance(s, Surface):
        return s
    if callable(s):
        return ImplicitSurface(s)
    raise GridError(f"a face's surface must be a Plane, an ImplicitSurface, a callable "
                    f"G(points), or None/'fixed', got {type(s).__name__}")


# ---------------------------------------------------------------------------
# per-node operations (vectorised over a group, inside the jitted chunk)
# ---------------------------------------------------------------------------

def _value_grad(K, arr, q):
    """(G (m,), grad G (m, 3)) by three forward-mode jvps."""
    f = lambda y: K.g(arr, y)  # noqa: E731
    cols, g = [], None
    for i in range(3):
        e = jnp.zeros_like(q).at[:, i].set(1.0)
        g, d = jax.jvp(f, (q,), (e,))
        cols.append(d)
    return g, jnp.stack(cols, 1)


def _onto(kernels, arrs, q, steps=_NEWTON):
    """Newton onto every surface of the slots at once: q <- q - A^T (A A^T)^-1 G,
    A the rows grad G_s (the minimal-norm step; along grad G for one surface)."""
    def body(_, q):
        gs, As = zip(*(_value_grad(K, a, q) for K, a in zip(kernels, arrs)))
        if len(kernels) == 1:
            a = As[0]
            n2 = jnp.sum(a * a, 1)
            return q - (gs[0] / jnp.where(n2 > 0, n2, 1.0))[:, None] * a
        A = jnp.stack(As, 1)                                   # (m, s, 3)
        M = jnp.einsum("msi,mti->mst", A, A)
        lam = small.solve(M, jnp.stack(gs, 1))                 # not LAPACK: small.solve
        return q - jnp.einsum("ms,msi->mi", lam, A)
    return jax.lax.fori_loop(0, steps, body, q)


def _tangent_projector(kernels, arrs, p):
    """(P, N): the orthogonal projector on the tangent space at p (m, 3, 3) --
    I - n n^T on one surface, t t^T on two (t = grad G1 x grad G2 / |.|) -- and
    its complement N = I - P."""
    eye = jnp.eye(3, dtype=p.dtype)
    if len(kernels) == 1:
        a = _value_grad(kernels[0], arrs[0], p)[1]
        v = a / jnp.maximum(jnp.linalg.norm(a, axis=1), 1e-300)[:, None]
        N = v[:, :, None] * v[:, None, :]
        return eye - N, N
    t = jnp.cross(_value_grad(kernels[0], arrs[0], p)[1],
                  _value_grad(kernels[1], arrs[1], p)[1])
    t = t / jnp.maximum(jnp.linalg.norm(t, axis=1), 1e-300)[:, None]
    P = t[:, :, None] * t[:, None, :]
    return P, eye - P


def _tangent_step(kernels, arrs, p, R, B):
    """The quasi-Newton step (7.10) restricted to the tangent space at p: s = P s
    with P^T (B s + R) = 0, solved as (P B P + N) s = -P R.  It is delta = -B^-1 R
    minus its normal component when the normal is an eigenvector of B (the
    book's projected shift), and unlike that projection always descends where
    P B P is positive definite on the tangent space; elsewhere -P R / (tr B / 3)."""
    P, N = _tangent_projector(kernels, arrs, p)
    PR = jnp.einsum("mij,mj->mi", P, R)
    K = jnp.einsum("mij,mjk,mkl->mil", P, B, P) + N
    s = -small.solve(K, PR)                                    # not LAPACK: small.solve
    s = jnp.einsum("mij,mj->mi", P, s)
    ok = jnp.all(jnp.isfinite(s), 1) & (jnp.sum(s * PR, 1) < 0)
    scale = jnp.trace(jnp.abs(B), axis1=1, axis2=2) / 3
    return jnp.where(ok[:, None], s, -PR / jnp.where(scale > 0, scale, 1.0)[:, None])


# ---------------------------------------------------------------------------
# the spec
# ---------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Face:
    """Node ids lying on ``surface`` (a :class:`Plane`, :class:`ImplicitSurface`,
    a callable G(points), or None / ``"fixed"``: these nodes stay fixed)."""
    nodes: Any
    surface: Any = None

    def __post_init__(self):
        n = np.asarray(self.nodes)
        if n.ndim != 1 or not np.issubdtype(n.dtype, np.integer) or n.size == 0:
            raise ShapeError(f"Face nodes must be a non-empty 1-D integer array, got "
                             f"{n.shape} {n.dtype}")
        if (n < 0).any():            # would count back from the end of the node list
            raise ShapeError(f"Face node ids must be >= 0, got {int(n[n < 0][0])}")
        object.__setattr__(self, "nodes", np.unique(n.astype(np.int64)))
        object.__setattr__(self, "surface", _as_surface(self.surface))


def check_method3(method):
    """UnknownMethodError / UnsupportedBoundaryError (naming it) unless ``method``
    runs in 3D."""
    if isinstance(method, str) and method in METHODS3:
        return
    if isinstance(method, str) and method in METHODS:
        raise UnsupportedBoundaryError(
            f"boundary method {method!r} is not supported on 3D meshes (it is 2D only); "
            f"3D supports: {', '.join(METHODS3)}")
    raise UnknownMethodError(f"unknown boundary method {method!r:.80}; known in 3D: "
                             f"{', '.join(METHODS3)}")


@dataclass(frozen=True, eq=False)
class Surfaces:
    """The sliding boundary of a 3D mesh (see the module docstring).

    faces:   None: derived from the mesh (:func:`from_mesh3`: its planar faces);
             a dict side name (:data:`SIDES3`) -> surface (or None/"fixed") for
             a structured HexMesh, the sides not named derived; or a list of
             :class:`Face` (or (nodes, surface) pairs): boundary nodes in no face
             stay fixed;
    method:  ``"project"`` (or ``"fixed"``); the other Appendix methods are 2D
             only (:class:`~gridjax.errors.UnsupportedBoundaryError`);
    barrier: False lets the boundary nodes take their full step even when it
             folds a tetrahedron (as ``Boundary(barrier=False)``).

    A node on one face slides on its surface, on two along their intersection,
    on three or more (or on a fixed face) it is fixed.
    """
    faces: Any = None
    method: str = "project"
    barrier: bool = True

    def __post_init__(self):
        check_method3(self.method)
        flag_arg("Surfaces barrier", self.barrier)
        f = self.faces
        if isinstance(f, dict):
            bad = sorted(set(f) - set(SIDES3))
            if bad:
                raise GridError(f"unknown side {bad[0]!r}; the sides: {', '.join(SIDES3)}")
            object.__setattr__(self, "faces", {k: _as_surface(v) for k, v in f.items()})
        elif f is not None:
            if isinstance(f, (str, bytes)) or not hasattr(f, "__iter__"):
                raise GridError(f"Surfaces faces must be None, a dict side -> surface or a "
                                f"list of Face, got {type(f).__name__} {f!r:.60}")
            faces = []
            for k, x in enumerate(f):
                if not isinstance(x, (Face, tuple, list)) or (
                        not isinstance(x, Face) and not 1 <= len(x) <= 2):
                    raise GridError(f"Surfaces face {k} must be a Face or a (nodes, surface) "
                                    f"pair, got {type(x).__name__}")
                faces.append(x if isinstance(x, Face) else Face(*x))
            object.__setattr__(self, "faces", tuple(faces))


def _plane_fit(p, rtol=PLANAR_RTOL):
    """Plane through the points p (k, 3) if they are coplanar, else None."""
    c = p.mean(0)
    d = p - c
    diam = np.ptp(p, axis=0).max()
    if not diam > 0:
        return None
    n = np.linalg.svd(d, full_matrices=False)[2][-1]
    return Plane(c, n) if np.abs(d @ n).max() <= rtol * diam else None


def _structured_sides3(mesh):
    if mesh.shape is None or len(mesh.shape) != 3 or mesh.cell_type != "hexahedron":
        return None
    I, J, K = mesh.shape
    ids = np.arange(I * J * K).reshape(K, J, I).transpose(2, 1, 0)     # ids[i-1, j-1, k-1]
    return {"left": ids[0], "right": ids[-1], "front": ids[:, 0], "back": ids[:, -1],
            "bottom": ids[:, :, 0], "top": ids[:, :, -1]}


def _planar_patches(mesh):
    """Faces of an unstructured 3D mesh: boundary facets grouped by their plane;
    a group slides only when one of its nodes has all its boundary facets in it
    (a planar patch, not a faceted curved surface), else its nodes are fixed."""
    fac = mesh.boundary_facets()
    pts = mesh.points
    L = np.ptp(pts, axis=0).max()
    planes, label = [], np.full(len(fac), -1)
    for k, f in enumerate(fac):
        pl = _plane_fit(pts[f])
        if pl is None:
            continue
        c = pl.normal @ pl.point
        for j, (n2, c2) in enumerate(planes):
            s = np.sign(n2 @ pl.normal)
            if abs(abs(n2 @ pl.normal) - 1) <= 1e-10 and abs(s * c - c2) <= PLANAR_RTOL * L:
                label[k] = j
                break
        else:
            planes.append((pl.normal, c))
            label[k] = len(planes) - 1
    faces = []
    for j, (n, c) in enumerate(planes):
        nodes = np.unique(fac[label == j])
        others = np.unique(fac[label != j])
        inner = np.setdiff1d(nodes, others)
        faces.append(Face(nodes, Plane(n * c, n) if inner.size else None))
    curved = np.unique(fac[label < 0])
    if curved.size:
        faces.append(Face(curved, None))
    return faces


def from_mesh3(mesh, given=None) -> list:
    """Faces of a 3D mesh: the six sides of a structured HexMesh (``given``: a
    dict side -> surface overriding them), each a :class:`Plane` when its nodes
    are coplanar (relative deviation <= PLANAR_RTOL), else fixed; other meshes:
    the boundary facets grouped by plane (:func:`_planar_patches`)."""
    from ..mesh import Mesh
    if not isinstance(mesh, Mesh) or mesh.dim != 3:
        raise ShapeError(f"faces of a 3D mesh need a gridjax TetMesh or HexMesh, got "
                         f"{type(mesh).__name__}"
                         + (f" in {mesh.dim}D" if isinstance(mesh, Mesh) else ""))
    if given is not None and not isinstance(given, dict):
        raise GridError(f"from_mesh3 given must be None or a dict side name -> surface, got "
                        f"{type(given).__name__}")
    sides = _structured_sides3(mesh)
    if sides is None:
        if given:
            raise GridError("Surfaces with a dict of sides needs a structured HexMesh; "
                            "give a list of Face(nodes, surface)")
        return _planar_patches(mesh)
    given = given or {}
    faces = []
    for name in SIDES3:
        nodes = sides[name].ravel()
        surf = given[name] if name in given else _plane_fit(mesh.points[nodes])
        faces.append(Face(nodes, surf))
    return faces


def resolve3(boundary, mesh) -> Surfaces:
    """:class:`Surfaces` with a list of faces from a method name, a
    :class:`~gridjax.boundary.Boundary` without segments, or Surfaces."""
    from .segments import Boundary
    if isinstance(boundary, str):
        check_method3(boundary)
        boundary = Surfaces(None, boundary)
    elif isinstance(boundary, Boundary):
        if boundary.segments is not None:
            raise GridError("a gridjax.boundary.Boundary holds the segments of 2D curves; "
                            "a 3D mesh's boundary is gridjax.boundary.Surfaces([...])")
        check_method3(boundary.method)
        boundary = Surfaces(None, boundary.method, boundary.barrier)
    if not isinstance(boundary, Surfaces):
        raise GridError(f"boundary of a 3D mesh must be a method name or "
                        f"gridjax.boundary.Surfaces, got {type(boundary).__name__}")
    if boundary.method == "fixed" or isinstance(boundary.faces, tuple):
        return boundary
    given = boundary.faces if isinstance(boundary.faces, dict) else None
    return Surfaces(from_mesh3(mesh, given), boundary.method, boundary.barrier)


def node_surfaces(bnd: Surfaces, n: int):
    """Per node the surfaces it slides on (a tuple of 1 or 2), fixed nodes left
    out: {node: (surface, ...)}."""
    on, fixed = {}, np.zeros(n, bool)
    for k, f in enumerate(bnd.faces):
        if f.nodes.max() >= n:
            raise ShapeError(f"face {k} references node {int(f.nodes.max())}, but the mesh "
                             f"has nodes 0..{n - 1}")
        if f.surface is None:
            fixed[f.nodes] = True
            continue
        for i in f.nodes:
            s = on.setdefault(int(i), [])
            if not any(f.surface is t for t in s):
                s.append(f.surface)
    return {i: tuple(s) for i, s in on.items() if not fixed[i] and len(s) <= 2}


def sliding_mask3(bnd: Surfaces, n: int) -> np.ndarray:
    m = np.zeros(n, bool)
    m[list(node_surfaces(bnd, n))] = True
    return m


# ---------------------------------------------------------------------------
# compiled form and the step inside the block-Jacobi chunk
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class BSpec3:
    """Hashable part of prepared Surfaces: per group of nodes, its slot kernels."""
    groups: tuple
    method: str
    barrier: bool


def _slot_key(s, order):
    return (0, 0) if isinstance(s, Plane) else (1, order[id(s)])


def _groups(bnd: Surfaces, n: int) -> dict:
    """{slot kernels: [(node, its surfaces in slot order), ...]}, in the order
    of the compiled groups (:func:`compile_surfaces`, :func:`derived_planes3`)."""
    ns = node_surfaces(bnd, n)
    order = {}
    for f in bnd.faces:
        if f.surface is not None:
            order.setdefault(id(f.surface), len(order))
    groups = {}
    for i, surfs in sorted(ns.items()):
        surfs = tuple(sorted(surfs, key=lambda s: _slot_key(s, order)))
        key = tuple(s.kernel() for s in surfs)
        groups.setdefault(key, []).append((i, surfs))
    return groups


def compile_surfaces(bnd: Surfaces, mesh):
    """(BSpec3, data): nodes grouped by the kernels of their surfaces, per-node
    surface arrays."""
    groups = _groups(bnd, mesh.n_nodes)
    keys, segs = [], []
    for key, rows in groups.items():
        slots = []
        for j in range(len(key)):
            arrs = [r[1][j].arrays() for r in rows]
            slots.append({k: jax.tree_util.tree_map(
                lambda *v: jnp.asarray(np.stack(v)), *[a[k] for a in arrs]) for k in arrs[0]})
        keys.append(key)
        segs.append({"ids": jnp.asarray([r[0] for r in rows], jnp.int32),
                     "slots": tuple(slots)})
    return BSpec3(tuple(keys), bnd.method, bool(bnd.barrier)), {"segs": segs, "opts": {}}


def onto_surfaces(bspec: BSpec3, bdata, x):
    """The sliding nodes of x put onto their surfaces (traceable)."""
    for key, d in zip(bspec.groups, bdata["segs"]):
        x = x.at[d["ids"]].set(_onto(key, d["slots"], x[d["ids"]]))
    return x


@partial(jax.jit, static_argnums=0)
def _onto_jit(kernels, arrs, q):
    return _onto(kernels, arrs, q)


def snap3(bspec: BSpec3, bdata, points) -> np.ndarray:
    """The sliding nodes put onto their surfaces (NumPy; one jitted program per
    group of surfaces, not ~40 eager ones per new shape)."""
    x = np.array(points, dtype=np.float64)
    for key, d in zip(bspec.groups, bdata["segs"]):
        ids = np.asarray(d["ids"])
        x[ids] = np.asarray(_onto_jit(key, d["slots"], x[ids]))
    return x


@partial(jax.jit, static_argnums=0)
def _edge_normals(key, slots, p):
    """grad G of both surfaces of an edge group at its nodes p."""
    return _value_grad(key[0], slots[0], p)[1], _value_grad(key[1], slots[1], p)[1]


# ---------------------------------------------------------------------------
# planes derived from the start, as functions of its points (jax.grad)
# ---------------------------------------------------------------------------

def derived_planes3(boundary, bnd: Surfaces, n: int):
    """What ``jax.grad`` through ``gj.optimize`` rebuilds from the start grid:
    the planes that :func:`resolve3` derived from the mesh (the user's own
    surfaces are constants).  Hashable: (faces, rows) with faces a tuple of
    (node ids, start normal) and rows, per compiled group and slot, the index
    of the derived face each node's plane came from (-1: a given surface)."""
    given = set()
    if isinstance(boundary, Surfaces) and isinstance(boundary.faces, dict):
        given = {id(v) for v in boundary.faces.values() if v is not None}
    elif isinstance(boundary, Surfaces) and boundary.faces is not None:
        given = {id(f.surface) for f in boundary.faces}
    faces, index = [], {}
    for f in bnd.faces:
        if isinstance(f.surface, Plane) and id(f.surface) not in given:
            index[id(f.surface)] = len(faces)
            faces.append((tuple(int(i) for i in f.nodes),
                          tuple(float(v) for v in f.surface.normal)))
    rows = tuple(tuple(tuple(index.get(id(r[1][j]), -1) for r in rs)
                       for j in range(len(key)))
                 for key, rs in _groups(bnd, n).items())
    return tuple(faces), rows


def _plane_through(p, n0):
    """(unit normal, offset) of the least-squares plane through the points p
    (k, 3), its normal written as n0 + T a with T an orthonormal basis of n0's
    complement: exact for coplanar points, differentiable without an
    eigenproblem (a square face's two equal in-plane singular values would make
    the SVD's derivative singular)."""
    n0 = np.asarray(n0, np.float64)
    T = np.linalg.svd(n0[None, :])[2][1:].T                   # (3, 2)
    m = jnp.mean(p, axis=0)
    d = p - m
    C = d.T @ d
    a = -jnp.linalg.solve(T.T @ C @ T, T.T @ (C @ n0))
    nrm = n0 + T @ a
    nrm = nrm / jnp.linalg.norm(nrm)
    return nrm, jnp.dot(nrm, m)


def surfaces_through3(bspec: BSpec3, bdata, derived, points):
    """bdata with every derived plane (``derived`` from :func:`derived_planes3`)
    the plane through the face's nodes of ``points`` (traced): the same plane
    at the start, now following a deformation that keeps the face planar."""
    faces, rows = derived
    if not faces:
        return bdata
    fits = [_plane_through(points[np.asarray(nodes)], n0) for nodes, n0 in faces]
    N = jnp.stack([f[0] for f in fits])
    c = jnp.stack([f[1] for f in fits])
    segs = []
    for key, d, grp in zip(bspec.groups, bdata["segs"], rows):
        slots = []
        for K, arr, r in zip(key, d["slots"], grp):
            r = np.asarray(r, np.int64)
            if K.kind != "plane" or not (r >= 0).any():
                slots.append(arr)
                continue
            use, idx = r >= 0, np.maximum(r, 0)
            slots.append({**arr, "n": jnp.where(use[:, None], N[idx], arr["n"]),
                          "c": jnp.where(use, c[idx], arr["c"])})
        segs.append({**d, "slots": tuple(slots)})
    return {**bdata, "segs": segs}


def check_edges(bspec: BSpec3, bdata, points):
    """BoundaryError naming the first node on two surfaces that meet tangentially."""
    x = np.asarray(points, dtype=np.float64)
    for key, d in zip(bspec.groups, bdata["segs"]):
        if len(key) != 2:
            continue
        a1, a2 = (np.asarray(a) for a in _edge_normals(key, d["slots"], x[np.asarray(d["ids"])]))
        t = np.linalg.norm(np.cross(a1, a2), axis=1)
        bad = ~(t > 1e-8 * np.linalg.norm(a1, axis=1) * np.linalg.norm(a2, axis=1))
        if bad.any():
            raise BoundaryError(f"node {int(d['ids'][np.flatnonzero(bad)[0]])} lies on two "
                                "surfaces that do not cross there (parallel normals)")
        for a in (a1, a2):
            if not (np.linalg.norm(a, axis=1) > 0).all():
                raise BoundaryError("grad G vanishes at a sliding node")


def init_state3(bspec, bdata, x):
    return ()


def plan3(bspec: BSpec3, bdata, state, x, R, B, t0):
    """(move, unit) of :func:`gridjax.boundary.methods.plan` for Surfaces."""
    fns = []
    unit = jnp.zeros_like(x)
    for key, d in zip(bspec.groups, bdata["segs"]):
        ids, slots = d["ids"], d["slots"]
        p = x[ids]
        s = _tangent_step(key, slots, p, R[ids], B[ids])

        def fn(fac, key=key, slots=slots, p=p, s=s):
            return _onto(key, slots, p + fac * s)
        unit = unit.at[ids].set(fn(jnp.asarray(1.0, x.dtype)) - p)
        fns.append(fn)

    def move(xt, fac):
        fac = fac if bspec.barrier else t0
        for fn, d in zip(fns, bdata["segs"]):
            xt = xt.at[d["ids"]].set(fn(fac))
        return xt, state
    return move, unit
