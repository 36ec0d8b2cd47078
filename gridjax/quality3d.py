"""Quality measures of 3D cells (chapter 8 and section 9.7), vectorised NumPy.

Every function takes an array of cell vertices and returns one value per
cell (float64, no Python loop over the cells):

* tetrahedra ``V`` of shape (m, 4, 3) in VTK order, positive when
  det[x1 - x0, x2 - x0, x3 - x0] > 0;
* hexahedra ``V`` of shape (m, 8, 3) in VTK order (0-3 the bottom face
  counter-clockwise seen from above, 4-7 the top face, 4 above 0), i.e. the
  book's r^{ijk} (8.1) is ``V[:, HEX_IJK[i, j, k]]``; the unit cube is
  0=(0,0,0) 1=(1,0,0) 2=(1,1,0) 3=(0,1,0) 4=(0,0,1) 5=(1,0,1) 6=(1,1,1)
  7=(0,1,1) (:data:`CUBE`).

Tetrahedron shape measures (8.1).  Definition 1 of 8.1: invariant under
translation, rotation, reflection and uniform scaling, 1 for the regular
tetrahedron, 0 for a degenerate one.  With V the volume, s_i the area of the
face opposite vertex i, l_ij the edge lengths:

=======================  =========================================  =====  =======
function                 formula                                    ideal  section
=======================  =========================================  =====  =======
``radius_ratio``         3 rho_in / rho_out                         1      8.1.1
``mean_ratio``           12 (9 V^2)^{1/3} / sum l_ij^2 = 1/e^+      1      8.1.2
``mean_ratio_inverse``   3 (3 V)^{4/3} / sum s_i^2 = 1/e^-          1      8.1.2
``solid_angle``          alpha min_i sin(theta_i / 2)               1      8.1.3
``dihedral_angle``       phi_min / arccos(1/3)  (the book's DA)     1      8.1.4
``dihedral_angle_min``   smallest dihedral angle, degrees           70.53  8.1.4
``dihedral_angle_max``   largest dihedral angle, degrees            70.53  8.1.4
``edge_ratio``           min l_ij / max l_ij                        1      8.1.5
``aspect_ratio``         (12/sqrt 6) rho_in / max l_ij              1      8.1.6
``energy_plus``          e^+ against a target (regular by default)  1      9.7
``energy_minus``         e^-                                        1      9.7
``condition_number``     k = ||A|| ||A^{-1}|| (Frobenius), A the    3      9.7, 8.5
                         map target -> cell; k^2 = 9 e^+ e^-
=======================  =========================================  =====  =======

Angles are in degrees everywhere (as the 2D :mod:`gridjax.quality`); the
book's scaled, dimensionless DA is :func:`dihedral_angle`.  Not shape
measures in the sense of Definition 1 (8.1.4, 8.1.5): the edge ratio (it
stays finite for a flattened tetrahedron) and the extreme dihedral angles
(a needle keeps them away from 0 and 180 degrees); both are given anyway.

Inverted and degenerate tetrahedra.  The book calls a tetrahedron of negative
volume "more than degenerate".  Accordingly the measures with range [0, 1]
(radius ratio, mean ratios, solid angle, scaled dihedral angle, aspect ratio)
carry the sign of the volume: 0 for a degenerate, negative for an inverted
tetrahedron (minus the value of its mirror image), so that they are
continuous through the degenerate state.  The energies e^+, e^- and the
condition number, whose ideal is their minimum and which are barriers
(-> inf as V -> 0+, 9.3, 9.7), are +inf for V <= 0.  The dihedral angles and
the edge ratio are properties of the point set and do not see the
orientation (the mirror image has the same values); a degenerate
tetrahedron has a dihedral angle of 0.  A tetrahedron with a zero-length
edge or zero-area face gives NaN where a formula divides by it.

Hexahedra (8.2-8.5).  :func:`trilinear_map` and :func:`trilinear_jacobian`
evaluate (8.1) and its Jacobian matrix [g_1 g_2 g_3] at any (u, v, w);
:func:`hex_corner_jacobians` are its values J at the 8 corners, which are the
(6x) volumes of the corner tetrahedra (vertex k and its three edge
neighbours, :data:`HEX_CORNERS`, ordered so the unit cube gives +1);
:func:`hex_sufficient_condition` is the 64 triple products of 8.2;
:func:`hex_metric` the g_ij of 8.3; the curvilinear measures of 8.4 are
functions of a metric tensor (``metric_*``) applied by the ``hex_*`` wrappers
at the corners and the centre; :func:`hex_mean_ratio` and
:func:`hex_condition_number` those of 8.5 (right-angled reference
tetrahedron, i.e. the corner tetrahedra of the unit cube).
:func:`hex_measures` gives the per-cell values reported by
:func:`gridjax.quality.report` for a hexahedral mesh.

Misprints found in the text (each checked numerically in
tests/test_quality3d.py; "V" the volume unless said otherwise):

1. 9.7, equilateral objective tetrahedron: printed
   e^+ = (sum of the 6 squared edges) / (12 V^{2/3}) with V the triple volume
   r_3.(r_1 x r_2) (= 6 x volume).  It gives 2^{-2/3} = 0.630 on the regular
   tetrahedron.  Correct: e^+ = sum l_ij^2 / (6 2^{1/3} V^{2/3}), which is
   1 there and equals 1/MR of 8.1.2 on every tetrahedron (with V = 6 vol:
   12 (9 vol^2)^{1/3} = 12 (9/36)^{1/3} V^{2/3} = 6 2^{1/3} V^{2/3}).
2. 8.1.2, MR_-: printed 4 (3V)^{4/3} / sum s_i^2, which is 4/3 on the regular
   tetrahedron.  Correct: 3 (3V)^{4/3} / sum s_i^2 (= 3^{7/3} V^{4/3} /
   sum s_i^2), equal to the eigenvalue definition
   3 det(M^{-T} M^{-1})^{1/3} / tr(M^{-T} M^{-1}) on random tetrahedra.
3. 8.5, MR, MR_- and 1/CN^2 against the right-angled reference: printed with
   (3V), e.g. MR = 3 (3V)^{2/3} / sum_i l_{0i}^2, which gives 0.630 (MR),
   0.397 (MR_-) and 0.25 (1/CN^2) on the corner tetrahedron of the unit cube.
   Correct: (6V) in all three, MR = 3 (6V)^{2/3} / sum l_{0i}^2,
   MR_- = 3 (6V)^{4/3} / (4 sum s_i^2) (s_i the three faces at vertex 0),
   1/CN^2 = 9 (6V)^2 / (4 sum l_{0i}^2 sum s_i^2): 6V = det M there
   (checked: 1 on the cube corner and equal to the eigenvalue forms).
4. 8.2, the weights alpha_{ijklmn} of J: the last factor is printed
   (1 - xi_2)^{1-n} xi_3^n; it is (1 - xi_2)^{1-n} xi_2^n (g_3^{mn} is
   interpolated in xi_1, xi_2).  Also "{i, j, k} is the cyclic permutation"
   in g_i(xi_j, xi_k): for i = 2 the superscripts of g_2^{mn} are the xi_1
   and xi_3 indices in this order, so j < k are the other two indices in
   increasing order, not cyclic.  Checked: sum alpha g_1.(g_2 x g_3) = J at
   random points of random hexahedra.
5. 8.4.5, second derivatives: printed r_uv = -v(1-w)(r^100 - r^000) + ...
   - vw(r^101 - r^001); the factors v are spurious: r_uv = -(1-w)(r^100 -
   r^000) + (1-w)(r^110 - r^010) + w(r^111 - r^011) - w(r^101 - r^001).
   Printed r_uw = -(1-v)(r^100 - r^000) - w(r^110 - r^010) + ...; the -w is
   -v.  (r_vw is right.)  Checked against central differences of r_u.
6. 8.4.4, Q_cf,2 = g^{-2/3}(g_11 + g_22 + g_33) is not scale invariant (it
   scales as s^{-2}); correct g^{-1/3}(g_11 + g_22 + g_33) (g = J^2), which is
   3 e^+ of 9.7 with the cube as target, as Q_cf,1 = g^{1/3}(g^11 + g^22 +
   g^33) is 3 e^-.  Both are 3 for a conformal map, so the book's normalised
   1/Q_cf lies in (0, 1/3]; we use 3/Q_cf (ideal 1).
7. 8.4.5, Q_w,1 = Q_1^uv + Q_1^uw + Q_1^vv: the last term is Q_1^vw; and the
   normalised 1/Q_w,1, 1/Q_w,2 are infinite for flat faces (Q_w = 0, the
   ideal): we use 1/(1 + Q_w) as the book does for Q_w,3, Q_w,4.  (The
   curvature measures Q_w,1, Q_w,2 are not scale invariant: lengths^-2,
   ^-4.)  The torsion and eccentricity terms are 0 for (8.1) identically.
8. Garbled notation only (no effect on the value): in 8.1 "vertices r_0, r_2,
   r_3, r_4" (r_0 ... r_3); "N is dimension of the spase" (N = 3);
   alpha^{-1} of 8.1.4 printed alpha_{-1} (alpha^{-1} = arccos(1/3) =
   1.230959, the regular tetrahedron's dihedral angle; pi - arccos(-1/3) is
   the same number); 8.4.1 names the aspect ratio Q_sk like the skewness;
   the face identities of 8.2 (g_1^00 + g_2^10 = g_2^00 + g_1^10, ...) are
   run together, the fourth reads g_2^01 + g_1^11 = g_1^01 + g_2^11.

Verified as printed: rho_in, rho_out (Crelle's formula) and RR of 8.1.1; MR of
8.1.2; sin(theta_i / 2) and alpha = 9/sqrt(6) of 8.1.3 (against the solid
angle of Van Oosterom and Strackee); AR of 8.1.6; the contravariant metric
and g = J^2 of 8.3; k^2 = 9 e^+ e^- and 9 (e^-)^{3/2} <= k^2 <= 9 (e^+)^3 of
9.7 and MR^3 <= 1/CN^2 <= MR_-^{3/2} of 8.5; the orthogonal-target e^+, e^-
of 9.7 with V the triple volume.
"""
from __future__ import annotations

import numpy as np

from .errors import ShapeError, count_arg, flag_arg, real_array

from . import hexahedra as _hexahedra

__all__ = [
    "tet_volume", "radius_ratio", "mean_ratio", "mean_ratio_inverse", "solid_angle",
    "dihedral_angles", "dihedral_angle", "dihedral_angle_min", "dihedral_angle_max",
    "edge_ratio", "aspect_ratio", "energy_plus", "energy_minus", "condition_number",
    "tet_measures", "mean_ratio_misprinted_energy",
    "CUBE", "HEX_IJK", "HEX_CORNERS", "HEX_FACES", "HEX_EDGES",
    "trilinear_map", "trilinear_jacobian", "hex_jacobian", "hex_corner_jacobians",
    "hex_corner_matrices", "hex_sufficient_condition", "hex_metric",
    "contravariant_metric", "metric_aspect_ratio", "metric_skewness",
    "metric_orthogonality", "metric_conformality", "hex_second_derivatives",
    "hex_curvature_warping", "quad_warping", "hex_face_warping", "hex_aspect_ratio",
    "hex_skewness", "hex_orthogonality", "hex_conformality", "hex_mean_ratio",
    "hex_mean_ratio_inverse", "hex_condition_number", "hex_energy", "hex_measures",
    "TET_NAMES", "HEX_NAMES", "IDEAL",
]

#: regular-tetrahedron values
_DIHEDRAL_REGULAR = np.arccos(1.0 / 3.0)          # 1.230959 rad = 70.5288 deg
_SIN_HALF_SOLID_REGULAR = np.sqrt(6.0) / 9.0      # 0.2721655
_CBRT2 = 2.0 ** (1.0 / 3.0)

#: the regular tetrahedron with unit edges (the default target), VTK-positive
REGULAR = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, np.sqrt(3.0) / 2.0, 0.0],
                    [0.5, np.sqrt(3.0) / 6.0, np.sqrt(2.0 / 3.0)]])

#: the right-angled reference of 8.5 (corner tetrahedron of the unit cube)
RIGHT = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])

_PAIRS = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]])
#: the edge opposite each edge of _PAIRS (same order)
_OPPOSITE = np.array([5, 4, 3, 2, 1, 0])
#: face k is opposite vertex k: vertices (a, b, c) with outward normal
#: (x_b - x_a) x (x_c - x_a) for a positive tetrahedron
_FACES = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]])


# -- tetrahedron helpers -------------------------------------------------------
def _as_cells(V, k: int) -> np.ndarray:
    V = real_array("vertices", V)
    if V.ndim == 2:
        V = V[None]
    if V.ndim != 3 or V.shape[1:] != (k, 3):
        raise ShapeError(f"expected vertices of shape (m, {k}, 3), got {V.shape}")
    return V


def _norm(a):
    return np.sqrt((a * a).sum(-1))


def _det_cols(a, b, c):
    """det[a, b, c] = a . (b x c), (...)."""
    return (a * np.cross(b, c)).sum(-1)


def _edge_matrix(V):
    """A = [x1 - x0, x2 - x0, x3 - x0] (m, 3, 3), edges as columns."""
    return np.swapaxes(V[:, 1:] - V[:, :1], 1, 2)


def tet_volume(V) -> np.ndarray:
    """Signed volume det[x1 - x0, x2 - x0, x3 - x0] / 6 (positive in VTK order)."""
    V = _as_cells(V, 4)
    return _det_cols(V[:, 1] - V[:, 0], V[:, 2] - V[:, 0], V[:, 3] - V[:, 0]) / 6.0


def _lengths(V):
    """The six edge lengths l_ij in the order of _PAIRS, (m, 6)."""
    return _norm(V[:, _PAIRS[:, 1]] - V[:, _PAIRS[:, 0]])


def _face_normals(V):
    """Outward area vectors n_k (|n_k| = 2 s_k) of the faces opposite vertex k,
    (m, 4, 3) for a positive tetrahedron (inward for an inverted one)."""
    f = V[:, _FACES]
    return np.cross(f[:, :, 1] - f[:, :, 0], f[:, :, 2] - f[:, :, 0])


def _face_areas(V):
    """s_k, the areas of the faces opposite vertex k, (m, 4)."""
    return 0.5 * _norm(_face_normals(V))


def _signed_power(x, p):
    return np.sign(x) * np.abs(x) ** p


def _quiet(fn):
    import functools

    @functools.wraps(fn)
    def wrapper(*a, **k):
        with np.errstate(divide="ignore", invalid="ignore"):
            return fn(*a, **k)
    return wrapper


# -- 8.1 tetrahedron shape measures ------------------------------------------
@_quiet
def radius_ratio(V) -> np.ndarray:
    """Radius ratio RR = 3 rho_in / rho_out (8.1.1); ideal 1, in [0, 1].

    rho_in = 3V / sum s_i, rho_out = sqrt((a+b+c)(a+b-c)(a+c-b)(b+c-a)) / (24 V)
    (a, b, c the products of the lengths of opposite edges), so
    RR = 216 V^2 / (sqrt(...) sum s_i); signed by V (negative when inverted).
    """
    V = _as_cells(V, 4)
    vol = tet_volume(V)
    l = _lengths(V)
    a, b, c = l[:, 0] * l[:, 5], l[:, 1] * l[:, 4], l[:, 2] * l[:, 3]
    crelle = (a + b + c) * (a + b - c) * (a + c - b) * (b + c - a)
    rr = 216.0 * vol * np.abs(vol) / (np.sqrt(np.maximum(crelle, 0.0))
                                      * _face_areas(V).sum(1))
    return np.where(vol == 0, 0.0, rr)


@_quiet
def mean_ratio(V) -> np.ndarray:
    """Mean ratio MR = 3 det(M^T M)^{1/3} / tr(M^T M) = 12 (9 V^2)^{1/3} / sum l_ij^2
    (8.1.2), M the affine map from the regular tetrahedron; ideal 1, in [0, 1].

    Equal to 1 / e^+ of 9.7 with the regular target (:func:`energy_plus`).
    Signed by V: 12 sign(V) (9 V^2)^{1/3} / sum l^2.
    """
    V = _as_cells(V, 4)
    vol = tet_volume(V)
    l2 = (_lengths(V) ** 2).sum(1)
    return 12.0 * _signed_power(9.0 * vol * np.abs(vol), 1.0 / 3.0) / l2


@_quiet
def mean_ratio_inverse(V) -> np.ndarray:
    """Mean ratio of the inverse map MR_- = 3 (prod 1/lambda)^{1/3} / sum 1/lambda_i
    = 3 (3V)^{4/3} / sum s_i^2 (8.1.2 corrected: the book prints 4 (3V)^{4/3},
    which is 4/3 for the regular tetrahedron); ideal 1, in [0, 1].

    Equal to 1 / e^- of 9.7 with the regular target.  Signed by V.
    """
    V = _as_cells(V, 4)
    vol = tet_volume(V)
    s2 = (_face_areas(V) ** 2).sum(1)
    return 3.0 * _signed_power(3.0 * vol, 4.0 / 3.0) / s2


@_quiet
def solid_angle(V) -> np.ndarray:
    """Solid-angle measure SA = sigma_min = alpha min_i sin(theta_i / 2) (8.1.3);
    ideal 1, in [0, 1] (alpha = 9 / sqrt 6: sin(theta/2) = sqrt(6)/9 at the
    four corners of the regular tetrahedron).

    sin(theta_i / 2) = 12 V (prod_{j<k; j,k != i} ((l_ij + l_ik)^2 - l_jk^2))^{-1/2},
    signed by V (negative when inverted).
    """
    V = _as_cells(V, 4)
    vol = tet_volume(V)
    L = np.zeros(V.shape[:1] + (4, 4))
    L[:, _PAIRS[:, 0], _PAIRS[:, 1]] = L[:, _PAIRS[:, 1], _PAIRS[:, 0]] = _lengths(V)
    s = []
    for i in range(4):                    # 4 vertices, vectorised over the cells
        j, k, n = [v for v in range(4) if v != i]
        prod = (((L[:, i, j] + L[:, i, k]) ** 2 - L[:, j, k] ** 2)
                * ((L[:, i, j] + L[:, i, n]) ** 2 - L[:, j, n] ** 2)
                * ((L[:, i, k] + L[:, i, n]) ** 2 - L[:, k, n] ** 2))
        # a flat tetrahedron has solid angle 0 at every vertex, also where two of
        # its vertices coincide (then prod = 0 too: 0 / 0)
        s.append(np.where(vol == 0.0, 0.0, 12.0 * np.abs(vol) / np.sqrt(prod)))
    return np.sign(vol) * np.min(s, axis=0) / _SIN_HALF_SOLID_REGULAR


@_quiet
def dihedral_angles(V) -> np.ndarray:
    """The six dihedral angles in radians (8.1.4), (m, 6), in the edge order
    (01, 02, 03, 12, 13, 23): pi - arccos(n_1 . n_2), n_1, n_2 the unit outward
    normals of the two faces at the edge.  Orientation-blind (the normals of an
    inverted tetrahedron all point inward, which leaves n_1 . n_2 unchanged).
    0 at the edges of a face of zero area."""
    V = _as_cells(V, 4)
    n = _face_normals(V)
    size = _norm(n)
    with np.errstate(divide="ignore", invalid="ignore"):
        n = n / size[..., None]
    # the faces at edge (i, j) are those opposite the two other vertices
    a, b = _PAIRS[_OPPOSITE, 0], _PAIRS[_OPPOSITE, 1]
    c = np.clip((n[:, a] * n[:, b]).sum(-1), -1.0, 1.0)
    # a face of exactly zero area (e.g. two vertices on one point) has no
    # normal: the angle at its edges is taken as 0, the degenerate limit
    c = np.where((size[:, a] == 0.0) | (size[:, b] == 0.0), -1.0, c)
    return np.pi - np.arccos(c)


def dihedral_angle(V) -> np.ndarray:
    """The book's DA = alpha min dihedral angle (8.1.4), alpha^{-1} = arccos(1/3)
    = 1.230959 (the regular tetrahedron's angle); ideal 1, in [0, 180/70.53];
    signed by V.  Not a shape measure in the sense of Definition 1 (8.1.4)."""
    V = _as_cells(V, 4)
    return np.sign(tet_volume(V)) * dihedral_angles(V).min(1) / _DIHEDRAL_REGULAR


def dihedral_angle_min(V) -> np.ndarray:
    """Smallest dihedral angle in degrees (8.1.4); ideal arccos(1/3) = 70.5288;
    0 for a degenerate tetrahedron; orientation-blind (see module docstring)."""
    return np.degrees(dihedral_angles(V).min(1))


def dihedral_angle_max(V) -> np.ndarray:
    """Largest dihedral angle in degrees (8.1.4); ideal 70.5288; 180 for a flat
    tetrahedron with a vertex inside the opposite face or a sliver."""
    return np.degrees(dihedral_angles(V).max(1))


@_quiet
def edge_ratio(V) -> np.ndarray:
    """Edge ratio ER = min l_ij / max l_ij (8.1.5); ideal 1, in [0, 1].  Not a
    shape measure (Definition 1): a flattened tetrahedron keeps ER > 0."""
    l = _lengths(_as_cells(V, 4))
    return l.min(1) / l.max(1)


@_quiet
def aspect_ratio(V) -> np.ndarray:
    """INRIA aspect ratio AR = (12 / sqrt 6) rho_in / max l_ij (8.1.6), rho_in =
    3V / sum s_i; ideal 1, in [0, 1]; signed by V.  (The inverse, sqrt(6)/12
    h_max / rho_in in [1, inf), is the form often quoted.)"""
    V = _as_cells(V, 4)
    rho = 3.0 * tet_volume(V) / _face_areas(V).sum(1)
    return 12.0 / np.sqrt(6.0) * rho / _lengths(V).max(1)


# -- 9.7 energy densities and condition number -------------------------------
def _target_map(V, target):
    """M = A C^{-1} (m, 3, 3): the linear map from the target tetrahedron
    (edge matrix C) onto the cell (edge matrix A); target None = regular."""
    V = _as_cells(V, 4)
    A = _edge_matrix(V)
    T = REGULAR if target is None else real_array("target", target)
    if T.shape not in ((4, 3), (V.shape[0], 4, 3)):
        raise ShapeError(f"target must have shape (4, 3) or ({V.shape[0]}, 4, 3), "
                         f"got {T.shape}")
    C = _edge_matrix(_as_cells(T, 4))
    return A @ np.linalg.inv(C)


def _invariants(M):
    """tr(M^T M) = sum lambda, tr cof(M^T M) = sum lambda_i lambda_j, det M."""
    c = [M[..., :, i] for i in range(3)]
    s1 = (M * M).sum((-1, -2))
    s2 = sum((np.cross(c[i], c[j]) ** 2).sum(-1) for i, j in ((0, 1), (1, 2), (2, 0)))
    return s1, s2, _det_cols(c[0], c[1], c[2])


@_quiet
def energy_plus(V, target=None) -> np.ndarray:
    """Energy density of the direct map e^+ = tr(G^{-1} g) / (3 det(G^{-1} g)^{1/3})
    = (lambda_1 + lambda_2 + lambda_3) / (3 (lambda_1 lambda_2 lambda_3)^{1/3}) (9.7),
    g = c^T c, G = C^T C the metrics of the cell and of the target; ideal 1
    (the cell similar to the target), in [1, inf]; +inf when inverted or
    degenerate.  ``target``: (4, 3) or (m, 4, 3) vertices, default the regular
    tetrahedron (then e^+ = 1 / :func:`mean_ratio`).  With the right-angled
    target of 8.5 it is (1/3) (r_1^2 + r_2^2 + r_3^2) / V^{2/3}, V = det[r_1 r_2 r_3].
    """
    s1, _, j = _invariants(_target_map(V, target))
    return np.where(j > 0, s1 / (3.0 * np.abs(j) ** (2.0 / 3.0)), np.inf)


@_quiet
def energy_minus(V, target=None) -> np.ndarray:
    """Energy density of the inverse map e^- = tr(g^{-1} G) / (3 det(g^{-1} G)^{1/3})
    = (l1 l2 + l1 l3 + l2 l3) / (3 (l1 l2 l3)^{2/3}) (9.7); ideal 1, +inf when
    inverted or degenerate; default target regular (then e^- = 1 /
    :func:`mean_ratio_inverse`).  Right-angled target: (1/3) sum |r_i x r_j|^2 /
    V^{4/3}, V the triple product."""
    _, s2, j = _invariants(_target_map(V, target))
    return np.where(j > 0, s2 / (3.0 * np.abs(j) ** (4.0 / 3.0)), np.inf)


@_quiet
def condition_number(V, target=None) -> np.ndarray:
    """Condition number k = ||c C^{-1}|| ||C c^{-1}|| in the Frobenius norm (9.7,
    Knupp [88]): k^2 = tr(G^{-1} g) tr(g^{-1} G) = sum lambda sum 1/lambda
    = 9 e^+ e^-; ideal 3 (the cell similar to the target), in [3, inf]; +inf
    when inverted or degenerate.  The normalised CN of 8.5 (1/CN^2 = MR MR_-,
    ideal 1) is k / 3.  9 (e^-)^{3/2} <= k^2 <= 9 (e^+)^3."""
    s1, s2, j = _invariants(_target_map(V, target))
    return np.where(j > 0, np.sqrt(s1 * s2) / np.abs(j), np.inf)


@_quiet
def mean_ratio_misprinted_energy(V) -> np.ndarray:
    """The book's printed e^+ for the equilateral target (9.7), kept to document
    the misprint: sum of the 6 squared edges / (12 V^{2/3}), V = 6 x volume.
    0.630 = 2^{-2/3} on the regular tetrahedron; the correct denominator is
    6 2^{1/3} V^{2/3} (:func:`energy_plus`)."""
    V = _as_cells(V, 4)
    return (_lengths(V) ** 2).sum(1) / (12.0 * (6.0 * tet_volume(V)) ** (2.0 / 3.0))


#: names reported by :func:`gridjax.quality.report` for tetrahedra / hexahedra
TET_NAMES = ("radius_ratio", "mean_ratio", "solid_angle", "dihedral_angle_min",
             "dihedral_angle_max", "edge_ratio", "aspect_ratio", "energy_plus",
             "energy_minus", "condition_number")
HEX_NAMES = ("radius_ratio", "mean_ratio", "solid_angle", "dihedral_angle_min",
             "dihedral_angle_max", "edge_ratio", "aspect_ratio", "skewness",
             "orthogonality", "conformality", "warping", "energy_plus",
             "condition_number")

#: ideal value of each reported measure: (hexahedron, tetrahedron)
IDEAL = {"radius_ratio": (1.0, 1.0), "mean_ratio": (1.0, 1.0), "solid_angle": (1.0, 1.0),
         "dihedral_angle_min": (90.0, float(np.degrees(_DIHEDRAL_REGULAR))),
         "dihedral_angle_max": (90.0, float(np.degrees(_DIHEDRAL_REGULAR))),
         "edge_ratio": (1.0, 1.0), "aspect_ratio": (1.0, 1.0), "skewness": (0.0, None),
         "orthogonality": (0.0, None), "conformality": (1.0, None), "warping": (0.0, None),
         "energy_plus": (1.0, 1.0), "energy_minus": (None, 1.0),
         "condition_number": (3.0, 3.0)}

_TET_FUNCS = {"radius_ratio": radius_ratio, "mean_ratio": mean_ratio,
              "solid_angle": solid_angle, "dihedral_angle_min": dihedral_angle_min,
              "dihedral_angle_max": dihedral_angle_max, "edge_ratio": edge_ratio,
              "aspect_ratio": aspect_ratio, "energy_plus": energy_plus,
              "energy_minus": energy_minus, "condition_number": condition_number}


def tet_measures(V, which=TET_NAMES) -> dict:
    """{name: (m,) values} of the tetrahedron measures in ``which`` (:data:`TET_NAMES`)."""
    V = _as_cells(V, 4)
    return {n: _TET_FUNCS[n](V) for n in _names(which, TET_NAMES)}


def _names(which, known):
    """``which`` as a list of names of ``known`` (one name may be given alone)."""
    which = [which] if isinstance(which, str) else which
    try:
        which = list(which)
    except TypeError:
        raise ShapeError(f"which must be a measure name or a list of names of {known}, "
                         f"got {which!r}") from None
    for n in which:
        if not isinstance(n, str) or n not in known:
            raise ShapeError(f"unknown measure {n!r}; known: {', '.join(known)}")
    return which


# -- 8.2 the trilinear map ----------------------------------------------------
#: reference-cube coordinates of the VTK vertices, corner tetrahedra (vertex k
#: first, positive on the cube) and outward faces: :mod:`gridjax.hexahedra`'s
CUBE = _hexahedra.CUBE.astype(np.float64)
#: HEX_IJK[i, j, k] = VTK index of the book's vertex r^{ijk}
HEX_IJK = np.zeros((2, 2, 2), dtype=np.int64)
HEX_IJK[tuple(CUBE.astype(int).T)] = np.arange(8)
HEX_CORNERS = _hexahedra.CORNERS
HEX_FACES = _hexahedra.FACES
#: the 12 edges
HEX_EDGES = np.array([[0, 1], [1, 2], [2, 3], [3, 0], [4, 5], [5, 6], [6, 7], [7, 4],
                      [0, 4], [1, 5], [2, 6], [3, 7]])


def _uvw(uvw):
    p = real_array("(u, v, w) points", uvw)
    if p.ndim == 0 or p.shape[-1] != 3:
        raise ShapeError(f"(u, v, w) points need a last axis of 3, got {p.shape}")
    return p


def _factors(uvw):
    """Per vertex and axis the 1D factor of the trilinear weight at points p
    (..., 3) (xi or 1 - xi: (..., 8, 3)) and its derivative (+-1: (8, 3))."""
    p = _uvw(uvw)
    return np.where(CUBE == 1, p[..., None, :], 1.0 - p[..., None, :]), \
        np.where(CUBE == 1, 1.0, -1.0)


def _combine(w, V):
    """sum_a w[..., a] V[m, a] (the vertices weighted): (m, ..., 3)."""
    return np.einsum("...a,mad->m...d", w, V)


def trilinear_map(V, uvw) -> np.ndarray:
    """r(u, v, w) of (8.1) at points ``uvw`` (..., 3): (m, ..., 3)."""
    return _combine(_factors(uvw)[0].prod(-1), _as_cells(V, 8))


def trilinear_jacobian(V, uvw) -> np.ndarray:
    """Jacobian matrix [g_1 g_2 g_3] = [r_u r_v r_w] of (8.1) (covariant vectors as
    columns, 8.2/8.3) at points ``uvw`` (..., 3): (m, ..., 3, 3)."""
    V = _as_cells(V, 8)
    f, df = _factors(uvw)
    return np.stack([_combine(df[:, i] * np.delete(f, i, axis=-1).prod(-1), V)
                     for i in range(3)], axis=-1)


def hex_jacobian(V, uvw) -> np.ndarray:
    """J = g_1 . (g_2 x g_3) of (8.1) at points ``uvw`` (..., 3): (m, ...); 1 on the
    unit cube."""
    g = trilinear_jacobian(V, uvw)
    return _det_cols(g[..., 0], g[..., 1], g[..., 2])


def hex_corner_matrices(V) -> np.ndarray:
    """Edge matrices of the 8 corner tetrahedra, (m, 8, 3, 3), columns
    x_a - x_k, x_b - x_k, x_c - x_k of :data:`HEX_CORNERS`: the Jacobian
    matrix of (8.1) at corner k up to the signs and order of its columns
    (the identity, permuted, on the unit cube); their determinants are J there."""
    V = _as_cells(V, 8)
    v = V[:, HEX_CORNERS]                                          # (m, 8, 4, 3)
    return np.swapaxes(v[:, :, 1:] - v[:, :, :1], -1, -2)


def hex_corner_jacobians(V) -> np.ndarray:
    """J of (8.1) at the 8 corners, (m, 8) in VTK vertex order: det of the corner
    tetrahedra's edge matrices (6 x their volumes, 8.5); 1 on the unit cube."""
    A = hex_corner_matrices(V)
    return _det_cols(A[..., 0], A[..., 1], A[..., 2])


def _g_mn(V):
    """g_i^{mn} of 8.2, (m, 3, 2, 2, 3): g_1^{mn} = r^{1mn} - r^{0mn},
    g_2^{mn} = r^{m1n} - r^{m0n}, g_3^{mn} = r^{mn1} - r^{mn0}."""
    r = V[:, HEX_IJK]                                              # (m, 2, 2, 2, 3)
    return np.stack([r[:, 1] - r[:, 0], r[:, :, 1] - r[:, :, 0],
                     r[:, :, :, 1] - r[:, :, :, 0]], axis=1)


def hex_sufficient_condition(V, return_products: bool = False):
    """The sufficient condition of 8.2 for J > 0 on the closed cell: all 64 triple
    products g_1^{ij} . (g_2^{kl} x g_3^{mn}) > 0.  J(u, v, w) is their
    combination with the weights alpha_{ijklmn} >= 0 (summing to 1; 8.2,
    last factor corrected to (1 - xi_2)^{1-n} xi_2^n).  Returns (m,) bools,
    and the products (m, 2, 2, 2, 2, 2, 2) indexed [i, j, k, l, m, n] with
    ``return_products``.  Sufficient, not necessary: the 8 corner Jacobians
    are 8 of the 64."""
    flag_arg("return_products", return_products)
    g = _g_mn(_as_cells(V, 8))
    g1, g2, g3 = g[:, 0], g[:, 1], g[:, 2]
    cr = np.cross(g2[:, :, :, None, None, :], g3[:, None, None, :, :, :])  # (m,k,l,m,n,3)
    prod = np.einsum("mijd,mklpqd->mijklpq", g1, cr)
    ok = (prod.reshape(len(g), -1) > 0).all(1)
    return (ok, prod) if return_products else ok


# -- 8.3 metric coefficients ---------------------------------------------------
def hex_metric(V, uvw) -> np.ndarray:
    """Covariant metric g_ij = g_i . g_j of (8.1) at ``uvw`` (8.3): (m, ..., 3, 3);
    det g = J^2."""
    g = trilinear_jacobian(V, uvw)
    return np.swapaxes(g, -1, -2) @ g


@_quiet
def _as_metric(g):
    """Metric tensors (..., 3, 3) as float64, or a ShapeError."""
    g = real_array("metric tensors", g)
    if g.ndim < 2 or g.shape[-2:] != (3, 3):
        raise ShapeError(f"metric tensors must have shape (..., 3, 3), got {g.shape}")
    return g


def contravariant_metric(g) -> np.ndarray:
    """g^{ij} = (g_ij)^{-1} by the cofactors of 8.3 (..., 3, 3) (NaN/inf where g = 0)."""
    g = _as_metric(g)
    c = np.stack([np.cross(g[..., :, 1], g[..., :, 2]), np.cross(g[..., :, 2], g[..., :, 0]),
                  np.cross(g[..., :, 0], g[..., :, 1])], axis=-2)   # rows: cofactors
    det = (g[..., :, 0] * c[..., 0, :]).sum(-1)
    return c / det[..., None, None]


def _diag(g):
    return g[..., 0, 0], g[..., 1, 1], g[..., 2, 2]


def _off(g):
    return g[..., 0, 1], g[..., 0, 2], g[..., 1, 2]


# -- 8.4 curvilinear measures of a metric tensor -------------------------------
@_quiet
def metric_aspect_ratio(g, normalized: bool = True) -> np.ndarray:
    """Aspect ratio of 8.4.1: Q = g11/g22 + g22/g11 + g11/g33 + g33/g11 + g22/g33
    + g33/g22 (ideal 6); ``normalized`` (default) the book's ~Q = 6 / Q in (0, 1],
    ideal 1 (all three coordinate lines equally long)."""
    flag_arg("normalized", normalized)
    a, b, c = _diag(_as_metric(g))
    q = a / b + b / a + a / c + c / a + b / c + c / b
    return 6.0 / q if normalized else q


@_quiet
def metric_skewness(g, kind: int = 1) -> np.ndarray:
    """Skewness Q_sk,kind of 8.4.2 (ideal 0):
    1: sum g_ij^2 / (g_ii g_jj) (in [0, 3]; the book's ~Q_sk,1 = 1 - Q/3);
    2: sum g_ij^2 / (g_ii g_jj - g_ij^2) (~Q = 1 / (Q + 1));
    3, 4: the same with the contravariant g^{ij}."""
    kind = count_arg("skewness kind", kind, least=1, most=4, error=ShapeError)
    g = _as_metric(g)
    if kind in (3, 4):
        g = contravariant_metric(g)
    a, b, c = _diag(g)
    p, q, r = _off(g)
    if kind in (1, 3):
        return p * p / (a * b) + q * q / (a * c) + r * r / (b * c)
    if kind in (2, 4):
        return p * p / (a * b - p * p) + q * q / (a * c - q * q) + r * r / (b * c - r * r)
    raise ShapeError(f"skewness kind must be 1..4, got {kind}")


@_quiet
def metric_orthogonality(g, kind: int = 1) -> np.ndarray:
    """Departure from orthogonality of 8.4.3 (raw, as printed):
    1: Q_o,1 = g11 g22 g33 / g (>= 1 by Hadamard, ideal 1);
    2: Q_o,2 = g^11 g^22 g^33 g (>= 1, ideal 1);
    3: Q_o,3 = g12^2 + g13^2 + g23^2 (ideal 0, not scale invariant);
    4: Q_o,4 = (g^12)^2 + (g^13)^2 + (g^23)^2 (ideal 0)."""
    kind = count_arg("orthogonality kind", kind, least=1, most=4, error=ShapeError)
    g = _as_metric(g)
    det = np.linalg.det(g)
    if kind == 1:
        return np.prod(_diag(g), axis=0) / det
    gi = contravariant_metric(g)
    if kind == 2:
        return np.prod(_diag(gi), axis=0) * det
    if kind in (3, 4):
        return sum(x * x for x in _off(g if kind == 3 else gi))
    raise ShapeError(f"orthogonality kind must be 1..4, got {kind}")


@_quiet
def metric_conformality(g, kind: int = 2) -> np.ndarray:
    """Departure from a conformal map of 8.4.4, divided by 3 (ideal 1, in [1, inf)):
    kind 2: g^{-1/3} (g11 + g22 + g33) / 3 (the book prints g^{-2/3}: not scale
    invariant) = e^+ of 9.7 with the cube as target; kind 1: g^{1/3} (g^11 +
    g^22 + g^33) / 3 = e^-.  The 2D analogue (g11 + g22) / (2 sqrt g) is
    :func:`gridjax.quality.conformality`."""
    kind = count_arg("conformality kind", kind, least=1, most=2, error=ShapeError)
    g = _as_metric(g)
    det = np.linalg.det(g)
    if kind == 2:
        return np.trace(g, axis1=-2, axis2=-1) / (3.0 * np.cbrt(det))
    if kind == 1:
        return np.cbrt(det) * np.trace(contravariant_metric(g), axis1=-2, axis2=-1) / 3.0
    raise ShapeError(f"conformality kind must be 1 or 2, got {kind}")


# -- 8.4.5 warping --------------------------------------------------------------
def hex_second_derivatives(V, uvw) -> np.ndarray:
    """r_uv, r_uw, r_vw of (8.1) at ``uvw`` (8.4.5, r_uv and r_uw corrected):
    (m, ..., 3, 3), the last axis (uv, uw, vw); r_uu = r_vv = r_ww = 0."""
    V = _as_cells(V, 8)
    f, df = _factors(uvw)
    return np.stack([_combine(df[:, i] * df[:, j] * f[..., 3 - i - j], V)
                     for i, j in ((0, 1), (0, 2), (1, 2))], axis=-1)


@_quiet
def _surface_terms(ra, rb, rab):
    """For the coordinate surface spanned by r_a, r_b: b12 = r_ab . n, the
    determinant g^{ab} = |r_a x r_b|^2, and g_12 = r_a . r_b."""
    s = np.cross(ra, rb)
    area2 = (s * s).sum(-1)
    b12 = (rab * s).sum(-1) / np.sqrt(area2)
    return b12, area2, (ra * rb).sum(-1)


@_quiet
def hex_curvature_warping(V, uvw, kind: int = 1) -> np.ndarray:
    """The book's warping Q_w,kind of 8.4.5 at ``uvw`` (raw; ideal 0):
    1: sum over the surfaces uv, uw, vw of the squared mean curvature
       ((g22 b11 - 2 g12 b12 + g11 b22) / (2 g))^2 = (g12 b12 / g)^2;
    2: sum of the squared Gaussian curvature ((b11 b22 - b12^2) / g)^2 = b12^4 / g^2
    (b11 = b22 = 0 for (8.1)).  Q_w,3 and Q_w,4 (torsion, eccentricity) are
    0 identically.  Lengths^-2 and ^-4: not scale invariant."""
    count_arg("curvature warping kind", kind, least=1, most=2, error=ShapeError)
    g = trilinear_jacobian(V, uvw)
    d2 = hex_second_derivatives(V, uvw)
    q = 0.0
    for n, (a, b) in enumerate(((0, 1), (0, 2), (1, 2))):
        b12, det, g12 = _surface_terms(g[..., a], g[..., b], d2[..., n])
        q = q + ((g12 * b12 / det) ** 2 if kind == 1 else b12 ** 4 / det ** 2)
    return q


@_quiet
def quad_warping(Q) -> np.ndarray:
    """Warping of quadrilaterals (m, 4, d), d = 2 or 3 (a hexahedron face, 8.4.5):
    |b12| / |r_u x r_v|^{1/2} of the bilinear surface through the 4 vertices at
    its centre, b12 = r_uv . n its only second fundamental coefficient, i.e.
    sqrt(|K| dA) with the Gaussian curvature K = -b12^2 / g of 8.4.5 and the
    area element dA = sqrt(g) du dv.  Dimensionless, ideal 0 (the four
    vertices coplanar: every plane quad, so 0 for all 2D quads; the book
    defines warping for surfaces of (8.1) only); the unit square with one
    vertex lifted by h out of its plane gives h / (1 + h^2/2)^{3/4} ~ h.
    """
    Q = real_array("Q", Q)
    if Q.ndim == 2:
        Q = Q[None]
    if Q.ndim != 3 or Q.shape[1:] not in ((4, 2), (4, 3)):
        raise ShapeError(f"Q must be quadrilaterals of shape (m, 4, 2) or (m, 4, 3), got "
                         f"{Q.shape}")
    if Q.shape[-1] == 2:
        return np.zeros(Q.shape[0])
    ru = 0.5 * ((Q[:, 1] - Q[:, 0]) + (Q[:, 2] - Q[:, 3]))
    rv = 0.5 * ((Q[:, 3] - Q[:, 0]) + (Q[:, 2] - Q[:, 1]))
    ruv = Q[:, 0] - Q[:, 1] + Q[:, 2] - Q[:, 3]
    b12, det, _ = _surface_terms(ru, rv, ruv)
    return np.abs(b12) / det ** 0.25


def hex_face_warping(V) -> np.ndarray:
    """:func:`quad_warping` of the 6 faces, (m, 6) in :data:`HEX_FACES` order."""
    V = _as_cells(V, 8)
    return quad_warping(V[:, HEX_FACES].reshape(-1, 4, 3)).reshape(-1, 6)


# -- curvilinear measures of hexahedra --------------------------------------------
#: sample points of the hexahedron measures: the 8 corners and the centre
_SAMPLES = np.vstack([CUBE, [[0.5, 0.5, 0.5]]])


def _hex_g(V, at):
    return hex_metric(V, _SAMPLES if at is None else at)


def hex_aspect_ratio(V, at=None) -> np.ndarray:
    """Aspect ratio ~Q = 6 / Q of 8.4.1 (in (0, 1], ideal 1), the minimum over the
    points ``at`` (default: the 8 corners and the centre)."""
    return metric_aspect_ratio(_hex_g(V, at)).min(1)


def hex_skewness(V, at=None) -> np.ndarray:
    """Skewness Q_sk,1 / 3 of 8.4.2 (in [0, 1], ideal 0: the mean of cos^2 of the
    three angles between the coordinate lines; 1 - the book's ~Q_sk,1), the
    maximum over ``at`` (default: corners and centre)."""
    return metric_skewness(_hex_g(V, at), 1).max(1) / 3.0


def hex_orthogonality(V, at=None) -> np.ndarray:
    """Departure from orthogonality sqrt(1 - 1/Q_o,1) of 8.4.3 (in [0, 1], ideal 0;
    1 - 1/Q_o,1 = 1 - ~Q_o,1), the maximum over ``at`` (default: corners and
    centre).  In 2D, 1 - 1/Q_o,1 = cos^2 of the corner angle, so this is the
    max |cos theta_k| of :func:`gridjax.quality.orthogonality`; 1 at a
    degenerate corner."""
    q = metric_orthogonality(_hex_g(V, at), 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        o = np.sqrt(np.clip(1.0 - 1.0 / q, 0.0, 1.0))
    return np.where(np.isfinite(q) & (q > 0), o, 1.0).max(1)


def hex_conformality(V, at=None) -> np.ndarray:
    """Departure from conformality g^{-1/3} (g11 + g22 + g33) / 3 of 8.4.4 (kind 2,
    corrected; in [1, inf], ideal 1), the maximum over ``at`` (default: corners
    and centre); +inf where J <= 0 at one of the points."""
    at = _SAMPLES if at is None else at
    c = metric_conformality(hex_metric(V, at), 2)
    bad = (hex_jacobian(V, at) <= 0).any(1)
    return np.where(bad, np.inf, c.max(1))


def _corners(V, fn, *args):
    """``fn`` of the 8 corner tetrahedra of each hexahedron: (m, 8)."""
    V = _as_cells(V, 8)
    return fn(V[:, HEX_CORNERS].reshape(-1, 4, 3), *args).reshape(len(V), 8)


def hex_mean_ratio(V) -> np.ndarray:
    """Mean ratio of 8.5: min over the 8 corner tetrahedra of 3 (6V)^{2/3} /
    sum l_{0i}^2 (book: (3V), corrected), the right-angled reference; ideal 1
    (the unit cube and its similar images), signed by the corner J.  This is
    :func:`mean_ratio` of the corner mapped from the right-angled onto the
    regular tetrahedron."""
    return _corners(V, lambda T: mean_ratio(_right_to_regular(T))).min(1)


def hex_mean_ratio_inverse(V) -> np.ndarray:
    """MR_- of 8.5: min over the corners of 3 (6V)^{4/3} / (4 sum s_i^2) (book:
    (3V), corrected), s_i the 3 faces at the corner; ideal 1; signed by J."""
    return _corners(V, lambda T: mean_ratio_inverse(_right_to_regular(T))).min(1)


def hex_condition_number(V) -> np.ndarray:
    """Condition number k of 9.7 / 8.5 (the Jacobian matrix at the corners, in the
    Frobenius norm), max over the 8 corners; ideal 3 (the normalised CN of 8.5
    is k / 3: 1/CN^2 = MR MR_- = 9 (6V)^2 / (4 sum l_{0i}^2 sum s_i^2), book's
    (3V) corrected); +inf when some corner J <= 0."""
    return _corners(V, condition_number, RIGHT).max(1)


def hex_energy(V) -> np.ndarray:
    """Hexahedron energy density of 9.7: the mean of e^+ of the 8 corner
    tetrahedra with the right-angled target (the book: their sum; the mean is
    1 for the unit cube); +inf when some corner J <= 0."""
    return _corners(V, energy_plus, RIGHT).mean(1)


def _right_to_regular(T):
    """Tetrahedra (n, 4, 3) mapped so that the right-angled reference becomes
    the regular one: vertices 0 and the columns of A C_reg, A the edge matrix
    (for a hexahedron corner the Jacobian matrix up to column signs and
    order; C_right = I).  A tetrahedron shape measure of the result is 1 iff
    A is a similarity, i.e. T is a cube corner up to rotation and scale."""
    A = _edge_matrix(T) @ _edge_matrix(REGULAR[None])[0]
    out = np.zeros_like(T)
    out[:, 1:] = np.swapaxes(A, -1, -2)
    return out


def _hex_dihedral(V):
    """The hexahedron's dihedral angles at its 12 edges, seen from the corners:
    the dihedral angle of each corner tetrahedron at its three corner edges
    (degrees, (m, 24))."""
    V = _as_cells(V, 8)
    tets = V[:, HEX_CORNERS].reshape(-1, 4, 3)
    return np.degrees(dihedral_angles(tets)[:, :3]).reshape(len(V), 24)


@_quiet
def hex_measures(V, which=HEX_NAMES) -> dict:
    """Per-cell hexahedron measures {name: (m,)} for :data:`HEX_NAMES`:

    * ``radius_ratio``, ``solid_angle`` (tetrahedron shape measures, 8.1):
      the minimum over the 8 corner tetrahedra after mapping the right-angled
      reference onto the regular tetrahedron (so the unit cube gives 1 and
      the values lie in [0, 1], negative for an inverted corner);
    * ``mean_ratio``: :func:`hex_mean_ratio` (8.5; the same construction);
    * ``dihedral_angle_min`` / ``_max``: the angles between the faces at the
      12 edges, at each end of the edge (degrees, ideal 90);
    * ``edge_ratio``: shortest / longest of the 12 edges (ideal 1);
    * ``aspect_ratio``, ``skewness``, ``orthogonality``, ``conformality``:
      the curvilinear measures of 8.4 at the corners and the centre
      (:func:`hex_aspect_ratio` ...);
    * ``warping``: max :func:`hex_face_warping` over the 6 faces (ideal 0);
    * ``energy_plus``: :func:`hex_energy` (9.7); ``condition_number``:
      :func:`hex_condition_number` (ideal 3).
    """
    V = _as_cells(V, 8)
    out = {}
    for n in _names(which, HEX_NAMES):
        if n in ("radius_ratio", "solid_angle"):
            out[n] = _corners(V, lambda T, f=_TET_FUNCS[n]: f(_right_to_regular(T))).min(1)
        elif n == "dihedral_angle_min":
            out[n] = _hex_dihedral(V).min(1)
        elif n == "dihedral_angle_max":
            out[n] = _hex_dihedral(V).max(1)
        elif n == "edge_ratio":
            e = _norm(V[:, HEX_EDGES[:, 1]] - V[:, HEX_EDGES[:, 0]])
            out[n] = e.min(1) / e.max(1)
        elif n == "warping":
            out[n] = hex_face_warping(V).max(1)
        else:
            out[n] = {"mean_ratio": hex_mean_ratio, "aspect_ratio": hex_aspect_ratio,
                      "skewness": hex_skewness, "orthogonality": hex_orthogonality,
                      "conformality": hex_conformality, "energy_plus": hex_energy,
                      "condition_number": hex_condition_number}[n](V)
    return out
