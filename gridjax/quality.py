"""Quality measures of 2D cells (quadrilaterals and triangles), one value per cell.

Every function takes a :class:`~gridjax.QuadMesh` or :class:`~gridjax.TriMesh`
and returns an (m,) float64 array (vectorised over the cells, no Python loops).
Section numbers are those of Ivanenko's lectures:

=================  =======================================  ===========  ========
measure            what                                     ideal        section
=================  =======================================  ===========  ========
``min_angle``      smallest corner angle (degrees)          90 / 60      --
``max_angle``      largest corner angle (degrees)           90 / 60      --
``shape``          1/e^q (quads), 1/e^t (triangles)         1            9.2
``aspect_ratio``   sqrt(g11/g22) at the centre (quads),     1            8.4.1
                   sigma_max/sigma_min (triangles)
``skewness``       g12^2/(g11 g22) at the centre (quads),   0            8.4.2
                   equiangle skewness (triangles)
``orthogonality``  max_k |cos theta_k| (quads only)         0            8.4.3
``conformality``   (lam1+lam2)/(2 sqrt(lam1 lam2)), max_k   1            8.4.4
``warping``        |b12| / |r_u x r_v|^{1/2} (quads only)   0            8.4.5
``size_ratio``     max area ratio to edge neighbours        1            1.1
=================  =======================================  ===========  ========

Conventions.  Cells are counter-clockwise (the :class:`~gridjax.Mesh`
convention).  The corner angle at vertex k is the angle swept counter-clockwise
from the edge x_{k+1} - x_k to the edge x_{k-1} - x_k, in [0, 360): the
interior angle of a convex cell, above 180 at a reflex corner and at every
corner of an inverted triangle.  The metric coefficients g_ij = g_i . g_j of
8.3/8.4 are those of the map from the reference cell: for a quad the bilinear
map of the unit square, with covariant vectors g_1 = x_u, g_2 = x_v, evaluated
at the cell centre (u = v = 1/2) or at a corner (where g_1, g_2 are the two
edges from that corner); for a triangle the affine map from the equilateral
triangle (the reference of :mod:`gridjax.cells`).

Folded cells (a corner Jacobian J_k <= 0, 3.10) get ``shape`` 0 and
``conformality`` +inf; the purely geometric measures (angles, aspect ratio,
skewness, orthogonality, warping, size ratio) are still computed for them
(a cell of zero area has warping +inf).
:func:`report` summarises the finite values of each measure and counts the
folded cells with :func:`gridjax.count_folded` / :func:`gridjax.folded_cells`.

Grids on surfaces.  For a :class:`~gridjax.surfaces.SurfaceMesh` every measure
is taken on the surface, in space: the same formulas applied to the cell with
vertices r(u_k, v_k) in R^3 (``mesh.xyz``), i.e. to the 3D edge vectors
E = [r(x_{k+1}) - r(x_k), r(x_{k-1}) - r(x_k)] of each corner, whose metric
g = E^T E is the discrete form of J^T g^{ru} J (6.2; J the corner Jacobian in
the parameter plane, g^{ru} the surface metric without the curvature term).
In the tangent plane of the corner the angle is atan2(|E_1 x E_2|, E_1 . E_2),
the shape measure uses e = tr(g) / (2 sqrt(det g)) with sqrt(det g) = |E_1 x
E_2|, the centre metric of ``aspect_ratio`` / ``skewness`` is that of the
bilinear interpolant of the four nodes in space, and ``size_ratio`` compares
the areas in space (:func:`cell_areas`).  What counts as folded is what the
solvers see: the corner Jacobian in the (u, v) plane (3.10, 6.2.2), whose sign
J_k takes here (a folded corner gets an angle above 180, shape 0,
conformality +inf); :func:`report` counts folds and min J there and adds the
surface's name, its total area and the cell areas.  On the plane r = (u, v, 0)
(or any plane r = o + u e1 + v e2 with orthonormal e1, e2) every measure
equals that of the planar mesh of the parameters.

3D meshes.  For a :class:`~gridjax.TetMesh` (``cell_type == "tetra"``) and a
hexahedral mesh (``cell_type == "hexahedron"``, cells (m, 8) in VTK order)
:func:`measures`, :func:`names` and :func:`report` use the chapter 8 / 9.7
measures of :mod:`gridjax.quality3d` (names :data:`gridjax.quality3d.TET_NAMES`
and :data:`~gridjax.quality3d.HEX_NAMES`, ideal values in
:data:`gridjax.quality3d.IDEAL`): radius ratio, mean ratio, solid angle,
dihedral angles (degrees), edge ratio, aspect ratio, energies and condition
number, and for hexahedra the curvilinear measures of 8.4 (skewness,
orthogonality, conformality, warping).  The 2D functions above
(:func:`angles`, :func:`shape`, ...) stay 2D only.
"""
from __future__ import annotations

import numpy as np

from .cells import count_folded, folded_cells, min_jacobian
from .errors import ShapeError, UnsupportedMeshError, real_array
from .mesh import Mesh

__all__ = ["angles", "min_angle", "max_angle", "shape", "aspect_ratio", "skewness",
           "orthogonality", "conformality", "warping", "size_ratio", "measures", "report",
           "format_report", "NAMES", "IDEAL"]

#: every measure name, in report order (triangles have no ``orthogonality`` or
#: ``warping``)
NAMES = ("min_angle", "max_angle", "shape", "aspect_ratio", "skewness", "orthogonality",
         "conformality", "warping", "size_ratio")

#: the measures defined for quads only
_QUAD_ONLY = ("orthogonality", "warping")

#: the value of each measure on the ideal cell: (quad, triangle)
IDEAL = {"min_angle": (90.0, 60.0), "max_angle": (90.0, 60.0), "shape": (1.0, 1.0),
         "aspect_ratio": (1.0, 1.0), "skewness": (0.0, 0.0), "orthogonality": (0.0, None),
         "conformality": (1.0, 1.0), "warping": (0.0, None), "size_ratio": (1.0, 1.0)}

_SQRT3 = np.sqrt(3.0)


# -- helpers -----------------------------------------------------------------
def _check(mesh) -> None:
    if not isinstance(mesh, Mesh):
        raise ShapeError(f"quality measures need a gridjax Mesh, got {type(mesh).__name__}")
    if mesh.cell_type not in ("quad", "triangle", "mixed"):
        raise UnsupportedMeshError(
            f"quality measures are defined for 2D quad and triangle meshes; got a "
            f"{type(mesh).__name__} ({mesh.cell_type} cells in {mesh.dim}D)")


_CELL_3D = ("tetra", "hexahedron")


def _is_3d(mesh) -> bool:
    """Whether ``mesh`` has tetrahedra or hexahedra (measured by quality3d)."""
    return getattr(mesh, "cell_type", None) in _CELL_3D


def _check_any(mesh) -> None:
    """:func:`_check`, letting 3D tetrahedral and hexahedral meshes through."""
    if isinstance(mesh, Mesh) and _is_3d(mesh):
        return
    _check(mesh)


def _measures_3d(mesh, which):
    """The quality3d measures of a tet or hex mesh, {name: (m,) float64}."""
    from . import quality3d
    tet = mesh.cell_type == "tetra"
    avail = quality3d.TET_NAMES if tet else quality3d.HEX_NAMES
    for n in which:
        if n not in avail:
            raise ShapeError(f"unknown quality measure {n!r} for {mesh.cell_type} cells; "
                             f"known: {', '.join(avail)}")
    V = np.asarray(mesh.points, dtype=np.float64)[mesh.cells]
    fn = quality3d.tet_measures if tet else quality3d.hex_measures
    return {n: np.asarray(v, dtype=np.float64) for n, v in fn(V, list(which)).items()}


def _is_surface(mesh) -> bool:
    """Whether ``mesh`` is a :class:`~gridjax.surfaces.SurfaceMesh` (measured in space)."""
    from .surfaces.mesh import SurfaceMesh
    return isinstance(mesh, SurfaceMesh)


def _vertices(mesh):
    """The cells' vertices, (m, k, d): the points of a planar mesh (d = 2), the
    nodes in space r(u, v) of a SurfaceMesh (d = 3, ``mesh.xyz``)."""
    pts = np.asarray(mesh.xyz, dtype=np.float64) if _is_surface(mesh) else mesh.points
    return pts[mesh.cells]


def _edge_products(fwd, bwd, orientation=None):
    """Cross and dot products of corner edges (..., d): for d = 2 the signed cross
    product fwd x bwd; for d = 3 (a cell on a surface) its length |fwd x bwd|
    (the doubled area of the corner triangle in space, sqrt(det g) of g = E^T E
    with E = [fwd, bwd]) with the sign of ``orientation`` (the corner Jacobian
    in the parameter plane; 0 where it is 0)."""
    dot = (fwd * bwd).sum(-1)
    if fwd.shape[-1] == 2:
        return fwd[..., 0] * bwd[..., 1] - fwd[..., 1] * bwd[..., 0], dot
    mag = np.sqrt((np.cross(fwd, bwd) ** 2).sum(-1))
    return np.where(orientation > 0, mag, np.where(orientation < 0, -mag, 0.0)), dot


def _corner_edges(v):
    """Edges from each corner to the next and the previous vertex, (m, k, d) each."""
    return np.roll(v, -1, axis=1) - v, np.roll(v, 1, axis=1) - v     # x_{k+1}-x_k, x_{k-1}-x_k


def _corners(mesh):
    """Per cell and corner: the edges to the next and previous vertex, (m, k, d)
    each (d = 3 on a surface: the edges in space), their cross product J_k
    (doubled corner area; on a surface its length, signed by the corner
    Jacobian in the (u, v) plane) and dot product."""
    fwd, bwd = _corner_edges(_vertices(mesh))
    orientation = None
    if fwd.shape[-1] != 2:
        orientation, _ = _edge_products(*_corner_edges(mesh.points[mesh.cells]))
    cross, dot = _edge_products(fwd, bwd, orientation)
    return fwd, bwd, cross, dot


def _centre_metric(mesh):
    """g11, g22, g12 of the bilinear map of a quad at its centre u = v = 1/2 (8.3)
    (on a surface: of the bilinear interpolant of its four nodes in space)."""
    v = _vertices(mesh)
    xu = 0.5 * ((v[:, 1] - v[:, 0]) + (v[:, 2] - v[:, 3]))
    xv = 0.5 * ((v[:, 3] - v[:, 0]) + (v[:, 2] - v[:, 1]))
    return (xu * xu).sum(-1), (xv * xv).sum(-1), (xu * xv).sum(-1)


def _tri_energy(mesh):
    """e^t of (9.5) with the equilateral reference (L1 = L2 = 1, Phi = 60 deg) and
    the doubled signed area D: e^t = (l1^2 + l2^2 + l3^2) / (2 sqrt(3) D)."""
    fwd, bwd, cross, _ = _corners(mesh)
    sum_l2 = (fwd * fwd).sum(-1).sum(1)               # each edge once as a fwd edge
    d = cross[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        e = sum_l2 / (2.0 * _SQRT3 * d)
    return e, d


def _quad_energies(mesh):
    """e_k of (9.5) for the four corner triangles with the square reference
    (L1 = L2 = 1, Phi = 90 deg): e_k = (l1^2 + l2^2) / (2 J_k); and J_k."""
    fwd, bwd, cross, _ = _corners(mesh)
    with np.errstate(divide="ignore", invalid="ignore"):
        e = 0.5 * ((fwd * fwd).sum(-1) + (bwd * bwd).sum(-1)) / cross
    return e, cross


def _blockwise(fn):
    """Per-cell measures of a MixedMesh: ``fn`` on its quad block and on its
    triangle block (the same points), rows put back in cell order (a 2D result
    is padded with NaN to 4 columns)."""
    import functools

    @functools.wraps(fn)
    def wrapper(mesh, *args, **kw):
        if getattr(mesh, "cell_type", None) != "mixed":
            return fn(mesh, *args, **kw)
        from .mesh import QuadMesh, TriMesh
        parts = [fn(cls(mesh.points, c, fixed=mesh.fixed, reorient=False), *args, **kw)
                 for cls, c in ((QuadMesh, mesh.quads), (TriMesh, mesh.triangles))
                 if len(c)]
        if parts[0].ndim == 2:
            parts = [np.pad(p.astype(np.float64), ((0, 0), (0, 4 - p.shape[1])),
                            constant_values=np.nan) for p in parts]
        return np.concatenate(parts)
    return wrapper


# -- measures ----------------------------------------------------------------
@_blockwise
def angles(mesh: Mesh) -> np.ndarray:
    """Corner angles in degrees, (m, 4) for quads, (m, 3) for triangles.

    theta_k = atan2(J_k, (x_{k+1} - x_k).(x_{k-1} - x_k)) taken in [0, 360), with
    J_k = (x_{k+1} - x_k) x (x_{k-1} - x_k) the corner Jacobian of (3.9): the
    interior angle of a convex counter-clockwise cell; a reflex corner (J_k < 0)
    gives an angle above 180.  Ideal: 90 (quads), 60 (triangles).
    """
    _check(mesh)
    _, _, cross, dot = _corners(mesh)
    return np.mod(np.degrees(np.arctan2(cross, dot)), 360.0)


@_blockwise
def min_angle(mesh: Mesh) -> np.ndarray:
    """Smallest corner angle of each cell in degrees (see :func:`angles`).

    Range [0, 90] for quads and [0, 60] for triangles on unfolded cells; ideal 90
    (square, rectangle) and 60 (equilateral); 0 for a degenerate corner.
    """
    return angles(mesh).min(axis=1)


@_blockwise
def max_angle(mesh: Mesh) -> np.ndarray:
    """Largest corner angle of each cell in degrees (see :func:`angles`).

    Range [90, 360) for quads, [60, 360) for triangles; ideal 90 / 60; values of
    180 and more mean a degenerate or reflex corner (a folded cell).
    """
    return angles(mesh).max(axis=1)


@_blockwise
def shape(mesh: Mesh) -> np.ndarray:
    """Shape measure 1/e of each cell (9.2), in [0, 1].

    Triangles: 1/e^t, e^t the energy density (9.5) of the linear map from the
    equilateral triangle (L1 = L2 = 1, Phi = 60 deg),

        e^t = (l1^2 L2^2 + l2^2 L1^2 - 2 l1 l2 L1 L2 cos(phi) cos(Phi))
              / (2 l1 l2 sin(phi) L1 L2 sin(Phi))
            = (l1^2 + l2^2 + l3^2) / (4 sqrt(3) area),

    i.e. 1/e^t is the mean ratio 4 sqrt(3) area / sum of squared edges.
    Quads: 1/e^q with e^q = (e_0 + e_1 + e_2 + e_3)/4 the mean of (9.5) over the
    four corner triangles with the square reference (L1 = L2 = 1, Phi = 90 deg),
    e_k = (l1^2 + l2^2) / (2 J_k) (one half of the harmonic F_k of (4.12)).
    1 exactly for the equilateral triangle / the square (of any size and
    orientation), -> 0 as the cell degenerates; an inverted cell (some J_k <= 0)
    is reported as 0.
    """
    _check(mesh)
    if mesh.cell_type == "triangle":
        e, d = _tri_energy(mesh)
        bad = d <= 0
    else:
        ek, jk = _quad_energies(mesh)
        e = ek.mean(axis=1)
        bad = (jk <= 0).any(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        q = 1.0 / e
    return np.where(bad | ~np.isfinite(q), 0.0, q)


@_blockwise
def aspect_ratio(mesh: Mesh) -> np.ndarray:
    """Aspect ratio of each cell (8.4.1), in [1, inf); 1 ideal.

    Quads: sqrt(max(g11, g22) / min(g11, g22)) with g11 = |x_u|^2, g22 = |x_v|^2
    the metric of the bilinear map at the cell centre: the ratio of the lengths of
    the two mid-lines (the mean edge vectors of the two families of grid lines).
    It is 1 for any rhombus (8.4.1 measures the departure from a rhombus) and
    a/b for an a x b rectangle.  The book's normalised form is
    ~Q = 2 / (g11/g22 + g22/g11) = 2 r^2 / (1 + r^4) for this ratio r.
    Triangles: sigma_max / sigma_min, the ratio of the singular values of the map
    from the equilateral triangle, e + sqrt(e^2 - 1) with e = |e^t| of (9.5);
    1 only for the equilateral triangle.
    """
    _check(mesh)
    with np.errstate(divide="ignore", invalid="ignore"):
        if mesh.cell_type == "triangle":
            e, _ = _tri_energy(mesh)
            e = np.maximum(np.abs(e), 1.0)            # rounding: e >= 1 exactly
            r = e + np.sqrt(e * e - 1.0)
        else:
            g11, g22, _ = _centre_metric(mesh)
            r = np.sqrt(np.maximum(g11, g22) / np.minimum(g11, g22))
    return np.where(np.isnan(r), np.inf, r)


@_blockwise
def skewness(mesh: Mesh) -> np.ndarray:
    """Skewness of each cell (8.4.2), in [0, 1]; 0 ideal.

    Quads: the book's Q_sk,1 in 2D, g12^2 / (g11 g22) = cos^2(theta), theta the
    angle between the grid lines x_u, x_v at the cell centre; a parallelogram
    sheared by phi from a rectangle (corner angles 90 -+ phi) has skewness
    sin^2(phi).  The book's normalised ~Q_sk,1 is 1 - skewness; its Q_sk,2 is
    skewness / (1 - skewness) = cot^2(theta).
    Triangles (no coordinate lines): the equiangle skewness
    max((theta_max - 60)/120, (60 - theta_min)/60), clipped to 1 for inverted
    triangles.
    """
    _check(mesh)
    if mesh.cell_type == "triangle":
        a = angles(mesh)
        s = np.maximum((a.max(1) - 60.0) / 120.0, (60.0 - a.min(1)) / 60.0)
        return np.clip(s, 0.0, 1.0)
    g11, g22, g12 = _centre_metric(mesh)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = g12 * g12 / (g11 * g22)
    return np.where(np.isfinite(s), np.minimum(s, 1.0), 1.0)


def orthogonality(mesh: Mesh) -> np.ndarray:
    """Departure from orthogonality of each quad (8.4.3), in [0, 1]; 0 ideal.

    max_k |cos theta_k| over the four corners, theta_k the corner angle; at
    corner k the metric of the bilinear map has g12^2 / (g11 g22) = cos^2 theta_k,
    and the book's normalised ~Q_o,1 = g / (g11 g22) = sin^2 theta_k = 1 - cos^2.
    0 for rectangles, sin(phi) for a parallelogram sheared by phi, 1 for a
    degenerate corner.  Quads only (a triangle has no right angles to keep):
    a TriMesh raises :class:`~gridjax.errors.UnsupportedMeshError`.
    """
    _check(mesh)
    if mesh.cell_type != "quad":
        raise UnsupportedMeshError("orthogonality (8.4.3) is defined for quad cells only")
    fwd, bwd, _, dot = _corners(mesh)
    den = np.sqrt((fwd * fwd).sum(-1) * (bwd * bwd).sum(-1))
    with np.errstate(divide="ignore", invalid="ignore"):
        c = np.abs(dot) / den
    return np.where(np.isfinite(c), c, 1.0).max(axis=1)


@_blockwise
def conformality(mesh: Mesh) -> np.ndarray:
    """Departure from a conformal map of each cell (8.4.4), in [1, inf]; 1 ideal.

    (lambda_1 + lambda_2) / (2 sqrt(lambda_1 lambda_2)) = (g11 + g22) / (2 sqrt g),
    lambda_i the eigenvalues of the metric g_ij: the 2D form of the book's
    Q_cf,2 = g^(-1/n)(g11 + ... ) divided by n = 2 (Q_cf,1 is the same in 2D);
    the normalised ~Q_cf = 1 / conformality.
    Quads: the maximum over the four corners, where g_1, g_2 are the corner's
    edges and sqrt g = J_k; this is max_k e_k of :func:`shape`.  Triangles: the
    map from the equilateral triangle, whose value is e^t of (9.5).
    +inf for folded cells (some J_k <= 0).
    """
    _check(mesh)
    if mesh.cell_type == "triangle":
        e, d = _tri_energy(mesh)
        bad = d <= 0
    else:
        ek, jk = _quad_energies(mesh)
        bad = (jk <= 0).any(axis=1)
        e = np.where(jk > 0, ek, np.inf).max(axis=1)
    return np.where(bad | ~np.isfinite(e), np.inf, e)


def warping(mesh: Mesh) -> np.ndarray:
    """Warping of each quad (8.4.5), in [0, inf); 0 ideal.

    :func:`gridjax.quality3d.quad_warping` of the cell's four vertices in
    space: |b12| / |r_u x r_v|^{1/2} of the bilinear surface through them at
    its centre, b12 = r_uv . n (sqrt(|K| dA), K the Gaussian curvature of that
    surface).  It says how far a cell of a grid on a surface
    (:class:`~gridjax.surfaces.SurfaceMesh`, measured at its nodes r(u, v)) is
    from plane: a rectangle [u0, u0 + a] x [v0, v0 + b] of the hyperbolic
    paraboloid z = k u v gives k sqrt(a b) / (1 + k^2 (u_c^2 + v_c^2))^{3/4} at
    its centre (u_c, v_c).  0 for every cell whose four vertices are coplanar:
    all quads of a planar mesh, and e.g. the cells of a uniform cylinder grid.
    Quads only, like :func:`orthogonality`.
    """
    _check(mesh)
    if mesh.cell_type != "quad":
        raise UnsupportedMeshError("warping (8.4.5) is defined for quad cells only")
    from .quality3d import quad_warping
    with np.errstate(divide="ignore", invalid="ignore"):
        w = quad_warping(_vertices(mesh))
    return np.where(np.isnan(w), np.inf, w)       # |r_u x r_v| = 0: no tangent plane


def cell_areas(mesh: Mesh) -> np.ndarray:
    """Signed cell areas (negative for a cell turned over).

    Planar meshes: the shoelace formula.  A SurfaceMesh: the area in space of
    the polygon of its nodes r(u_k, v_k), as the mean of the corner triangles,
    sum_k J_k / 4 for a quad (for a plane quad this is its shoelace area, as
    J_0 + J_2 = J_1 + J_3 = twice the area) and J_0 / 2 for a triangle, with
    J_k = |(r_{k+1} - r_k) x (r_{k-1} - r_k)| signed by the corner Jacobian in
    the (u, v) plane.  A quad of a curved surface is not plane: this is the
    area of its piecewise-linear interpolant averaged over the two diagonal
    splittings (second order in the cell size; exact for plane cells, e.g. the
    rectangles 2 R sin(du/2) dv of a cylinder grid).
    """
    _check(mesh)
    if not _is_surface(mesh):
        return mesh._signed_measure(mesh.points, mesh.cells)
    _, _, cross, _ = _corners(mesh)
    return 0.5 * cross[:, 0] if mesh.cell_type == "triangle" else 0.25 * cross.sum(axis=1)


def size_ratio(mesh: Mesh) -> np.ndarray:
    """Largest area ratio of each cell to its edge-adjacent neighbours, in [1, inf).

    max over the neighbours n of cell c of max(|S_c|/|S_n|, |S_n|/|S_c|), S the
    (shoelace) cell area; 1 for a cell without neighbours.  The discrete
    smoothness condition of 1.1: the ratio of the sizes of neighbouring cells,
    (x_2 - x_1)/(x_1 - x_0) = 1 + (x_xixi / x_xi) h + O(h^2), must tend to 1 as
    h -> 0, which holds when the map is smooth and fails (e.g. ratio 3 for
    x = xi^2 at xi = 0) where its Jacobian vanishes.
    """
    _check(mesh)
    area = np.abs(cell_areas(mesh))
    m = mesh.n_cells
    if mesh.cell_type == "mixed":
        e, owner = mesh.edges()
        e = np.sort(e, axis=1)
    else:
        e = np.sort(mesh.cells[:, mesh.facets], axis=2).reshape(-1, 2)   # (m k, 2)
        owner = np.repeat(np.arange(m), mesh.facets.shape[0])
    key = e[:, 0] * np.int64(mesh.n_nodes) + e[:, 1]
    order = np.argsort(key, kind="stable")
    key, owner = key[order], owner[order]
    pair = np.flatnonzero(key[1:] == key[:-1])                       # interior edges
    a, b = owner[pair], owner[pair + 1]
    hi, lo = np.maximum(area[a], area[b]), np.minimum(area[a], area[b])
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(hi == 0, 1.0, hi / lo)
    out = np.ones(m)
    np.maximum.at(out, a, r)
    np.maximum.at(out, b, r)
    return out


_FUNCS = {"min_angle": min_angle, "max_angle": max_angle, "shape": shape,
          "aspect_ratio": aspect_ratio, "skewness": skewness, "orthogonality": orthogonality,
          "conformality": conformality, "warping": warping, "size_ratio": size_ratio}


def names(mesh: Mesh | None = None) -> list[str]:
    """The measure names (those defined for ``mesh``'s cell type when given)."""
    if mesh is None:
        return list(NAMES)
    _check_any(mesh)
    if _is_3d(mesh):
        from . import quality3d
        return list(quality3d.TET_NAMES if mesh.cell_type == "tetra"
                    else quality3d.HEX_NAMES)
    return [n for n in NAMES if not (n in _QUAD_ONLY and mesh.cell_type != "quad")]


def measures(mesh: Mesh, which=None) -> dict:
    """All quality measures of ``mesh``: name -> (m,) float64 array, one value per cell.

    ``which`` (optional) selects names from :data:`NAMES`; by default every
    measure defined for the cell type (triangles have no ``orthogonality`` or
    ``warping``;
    tetrahedra and hexahedra have the names of :mod:`gridjax.quality3d`).
    """
    _check_any(mesh)
    avail = names(mesh)
    if which is None:
        which = avail
    elif isinstance(which, str):
        which = [which]
    elif not isinstance(which, (list, tuple)) or not all(isinstance(n, str) for n in which):
        raise ShapeError(f"which must be a measure name or a list of names of {NAMES}, "
                         f"got {which!r:.60}")
    if _is_3d(mesh):
        return _measures_3d(mesh, which)
    out = {}
    for n in which:
        if n not in _FUNCS:
            raise ShapeError(f"unknown quality measure {n!r}; known: {', '.join(NAMES)}")
        if n not in avail:
            raise UnsupportedMeshError(f"quality measure {n!r} is not defined for "
                                       f"{mesh.cell_type} cells")
        out[n] = np.asarray(_FUNCS[n](mesh), dtype=np.float64)
    return out


def summarize(values) -> dict:
    """{"min", "mean", "max", "q05", "q50", "q95", "n"} of the finite values (Python
    floats; None when no value is finite); ``n_nonfinite`` counts the rest."""
    v = real_array("summarize: the values", values).reshape(-1)
    ok = np.isfinite(v)
    f = v[ok]
    if f.size == 0:
        s = dict.fromkeys(("min", "mean", "max", "q05", "q50", "q95"))
    else:
        q = np.quantile(f, [0.05, 0.5, 0.95])
        s = {"min": float(f.min()), "mean": float(f.mean()), "max": float(f.max()),
             "q05": float(q[0]), "q50": float(q[1]), "q95": float(q[2])}
    s["n_nonfinite"] = int((~ok).sum())
    return s


def report(mesh: Mesh) -> dict:
    """A JSON-serialisable summary of every quality measure of ``mesh``.

    Returns ``{"cell_type", "cells", "nodes", "folded_cells", "folded_simplices",
    "min_jacobian", "measures": {name: {"min", "mean", "max", "q05", "q50", "q95",
    "n_nonfinite"}}}``: counts are ints, statistics Python floats over the finite
    values of each measure (the +inf conformality of folded cells is counted in
    ``n_nonfinite``, never serialised).  ``folded_cells`` is the number of cells
    with a corner Jacobian J_k <= 0 (:func:`gridjax.folded_cells`),
    ``folded_simplices`` the number of such corner triangles
    (:func:`gridjax.count_folded`).  For a SurfaceMesh the measures are taken
    on the surface (module docstring), folds and ``min_jacobian`` in the (u, v)
    plane, and the report adds ``"surface"`` (its name), ``"area"`` (the total
    area in space) and ``"cell_area"`` (statistics of :func:`cell_areas`).
    A tetrahedral or hexahedral mesh reports the measures of
    :mod:`gridjax.quality3d` (the infinite energies / condition numbers of
    inverted cells counted in ``n_nonfinite``), its folds and min J over the
    simplex decomposition of :func:`gridjax.cells.simplices`.
    """
    _check_any(mesh)
    ms = measures(mesh)
    rep = {"cell_type": mesh.cell_type, "cells": int(mesh.n_cells),
           "nodes": int(mesh.n_nodes),
           "folded_cells": int(folded_cells(mesh).size),
           "folded_simplices": int(count_folded(mesh)),
           "min_jacobian": float(min_jacobian(mesh)),
           "measures": {k: summarize(v) for k, v in ms.items()}}
    if _is_surface(mesh):
        area = cell_areas(mesh)
        rep["surface"] = str(mesh.surface.name)
        rep["area"] = float(area.sum())
        rep["cell_area"] = summarize(area)
    return rep


def format_report(rep: dict) -> str:
    """The report as a plain-text table (what ``gridjax quality`` prints)."""
    need = ("cell_type", "cells", "nodes", "folded_cells", "folded_simplices",
            "min_jacobian", "measures")
    if not isinstance(rep, dict) or any(k not in rep for k in need):
        missing = [k for k in need if not isinstance(rep, dict) or k not in rep]
        raise ShapeError(f"format_report needs a report of gj.quality.report (missing "
                         f"{', '.join(missing)}), got {type(rep).__name__}")
    head = (f"{rep['cells']} {rep['cell_type']} cells, {rep['nodes']} nodes; "
            f"folded cells {rep['folded_cells']} ({rep['folded_simplices']} simplices "
            f"with J <= 0); min J {rep['min_jacobian']:.4g}")
    if "surface" in rep:
        a = rep["cell_area"]
        head += (f"\non the surface {rep['surface']!r} (measured in space; folds and J "
                 f"in the (u, v) plane): area {rep['area']:.6g}, cell areas "
                 f"{a['min']:.4g} .. {a['max']:.4g}")
    cols = ("min", "q05", "q50", "mean", "q95", "max")
    ideals = IDEAL
    if rep["cell_type"] in _CELL_3D:
        from .quality3d import IDEAL as ideals
    k = 0 if rep["cell_type"] in ("quad", "hexahedron") else 1
    w = max(len(n) for n in rep["measures"]) + 2
    lines = [head, f"{'measure':<{w}}{'ideal':>8}" + "".join(f"{c:>11}" for c in cols)]
    for name, s in rep["measures"].items():
        ideal = ideals.get(name, (None, None))[k]
        row = f"{name:<{w}}{'' if ideal is None else f'{ideal:g}':>8}"
        row += "".join(f"{'-' if s[c] is None else f'{s[c]:.4g}':>11}" for c in cols)
        if s.get("n_nonfinite"):
            row += f"   ({s['n_nonfinite']} infinite)"
        lines.append(row)
    return "\n".join(lines)
