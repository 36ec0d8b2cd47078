"""Bad input to the surfaces API (gridjax.surfaces) is a named GridError where it
enters -- the constructor or the function's start -- never a raw Python error,
a silent truncation or NaN nodes; valid input, traced parameters included, works."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gridjax as gj
from gridjax import surfaces as S
from gridjax.errors import NonFiniteError, OptionError, ParameterError, ShapeError

nan, inf = float("nan"), float("inf")


def one(t):
    return np.ones_like(t)


def unit_square():
    return gj.QuadMesh.structured(np.stack(np.meshgrid(np.linspace(0, 1, 3),
                                                       np.linspace(0, 1, 3),
                                                       indexing="ij"), -1))


BAD = {
    # 1. curvature_nodes: a float count, a NaN factor, a NaN curve parameter
    "curvature_nodes n=2.5": (lambda: S.curvature_nodes(S.ellipse(), 2.5),
                              ParameterError, r"n \(number of nodes\) must be an integer, got 2.5"),
    "curvature_nodes n=1": (lambda: S.curvature_nodes(S.ellipse(), 1),
                            ParameterError, r"n \(number of nodes\) must be >= 2, got 1"),
    "curvature_nodes n=True": (lambda: S.curvature_nodes(S.ellipse(), True),
                               ParameterError, "must be an integer, got True"),
    "curvature_nodes curvature=nan": (lambda: S.curvature_nodes(S.ellipse(), 5, curvature=nan),
                                      NonFiniteError, "curvature must be finite, got nan"),
    "curvature_nodes curvature=-1": (lambda: S.curvature_nodes(S.ellipse(), 5, curvature=-1.0),
                                     ParameterError, "curvature must be >= 0, got -1.0"),
    "curvature_nodes t reversed": (lambda: S.curvature_nodes(S.ellipse(), 5, t=(1.0, 0.0)),
                                   ParameterError, r"t must be an interval .* t0 < t1"),
    "ellipse a=nan": (lambda: S.ellipse(nan, 0.1),
                      NonFiniteError, "ellipse a must be finite, got nan"),
    "ellipse b=0": (lambda: S.ellipse(1.0, 0.0), ParameterError, "ellipse b must be > 0, got 0.0"),
    "ellipse t='ab'": (lambda: S.ellipse(t="ab"), ParameterError, r"t\[0\] must be a real number"),
    "graph_curve f=1": (lambda: S.graph_curve(1.0), ShapeError, "needs a callable f"),
    # 2. arc_length_nodes
    "arc_length_nodes n=0": (lambda: S.arc_length_nodes(one, 0, 1, 0),
                             ParameterError, r"n \(number of nodes\) must be >= 2, got 0"),
    "arc_length_nodes n=3.0": (lambda: S.arc_length_nodes(one, 0, 1, 3.0),
                               ParameterError, "must be an integer, got 3.0"),
    "arc_length_nodes samples=0": (lambda: S.arc_length_nodes(one, 0, 1, 5, samples=0),
                                   ParameterError, "samples must be >= 1, got 0"),
    "arc_length_nodes speed<0": (lambda: S.arc_length_nodes(lambda t: -one(t), 0, 1, 5),
                                 ParameterError, r"speed\(t\) = \|r'\(t\)\| must be >= 0, got -1"),
    "arc_length_nodes speed=nan": (lambda: S.arc_length_nodes(lambda t: nan * t, 0, 1, 5),
                                   NonFiniteError, r"speed\(t\) is nan at t = "),
    "arc_length_nodes speed=0": (lambda: S.arc_length_nodes(lambda t: 0 * t, 0, 1, 5),
                                 ParameterError, "arc length from t0 = 0.0 to t1 = 1.0 is 0"),
    "arc_length_nodes speed shape": (lambda: S.arc_length_nodes(lambda t: 1.0, 0, 1, 5),
                                     ShapeError, r"speed\(t\) must return one real number per t"),
    "arc_length_nodes t0>t1": (lambda: S.arc_length_nodes(one, 1, 0, 5),
                               ParameterError, "needs t0 < t1, got t0 = 1.0, t1 = 0.0"),
    "arc_length_nodes t1=inf": (lambda: S.arc_length_nodes(one, 0, inf, 5),
                                NonFiniteError, "t1 must be finite, got inf"),
    # 3. the ready-made surfaces' parameters
    "cylinder radius=-1": (lambda: S.cylinder(radius=-1.0),
                           ParameterError, r"cylinder radius must be > 0, got -1.0"),
    "cylinder angle=0": (lambda: S.cylinder(angle=0.0),
                         ParameterError, "cylinder angle must be > 0"),
    "cylinder height=inf": (lambda: S.cylinder(height=inf),
                            NonFiniteError, "cylinder height must be finite, got inf"),
    "cylinder radius='1'": (lambda: S.cylinder(radius="1"),
                            ParameterError, "cylinder radius must be a real number, got '1'"),
    "sphere_octant radius=0": (lambda: S.sphere_octant(0.0),
                               ParameterError, "sphere_octant radius must be > 0, got 0.0"),
    "torus major=nan": (lambda: S.torus(major=nan), NonFiniteError, "torus major must be finite"),
    "torus minor=-1": (lambda: S.torus(minor=-1.0),
                       ParameterError, "torus minor must be > 0, got -1.0"),
    "bump width=0": (lambda: S.bump(width=0.0), ParameterError, "bump width must be > 0, got 0.0"),
    "bump width=True": (lambda: S.bump(width=True),
                        ParameterError, "must be a real number, got True"),
    "saddle uv reversed": (lambda: S.saddle(uv=((1.0, -1.0), (-1.0, 1.0))),
                           ShapeError, r"uv must be .* lower < upper ends, got \(\(1.0, -1.0\)"),
    "saddle uv nan": (lambda: S.saddle(uv=((-1.0, nan), (-1.0, 1.0))),
                      ShapeError, "finite numbers"),
    "saddle uv='x'": (lambda: S.saddle(uv="x"),
                      ShapeError, r"uv must be \(\(u0, u1\), \(v0, v1\)\), got 'x'"),
    "plane e1=nan": (lambda: S.plane(e1=(nan, 0.0, 0.0)), NonFiniteError, "e1 must be finite"),
    "plane e1 || e2": (lambda: S.plane(e1=(1.0, 0.0, 0.0), e2=(2.0, 0.0, 0.0)),
                       ParameterError, "e1 and e2 must be linearly independent"),
    "plane e2 short": (lambda: S.plane(e2=(0.0, 1.0)),
                       ShapeError, "origin, e1, e2 must have one length"),
    # 4. a NaN parameter is refused when the surface is made, by name
    "bump height=nan": (lambda: S.bump(height=nan),
                        NonFiniteError, "bump height must be finite, got nan"),
    "Surface params nan": (lambda: S.bump().replace(params={"A": jnp.float64(nan),
                                                            "sigma": jnp.float64(0.3)}),
                           NonFiniteError, r"params\['A'\] = .* is not finite"),
    # 5. replace: a bad value, an unknown field
    "replace curvature='x'": (lambda: S.saddle().replace(curvature="x"),
                              ParameterError, "curvature must be a real number, got 'x'"),
    "replace curvature=[1, 2]": (lambda: S.saddle().replace(curvature=[1.0, 2.0]),
                                 ParameterError,
                                 r"curvature must be a real number, got \[1.0, 2.0\]"),
    "replace foo=1": (lambda: S.saddle().replace(foo=1),
                      OptionError, "unknown field 'foo'; the fields are r, params, curvature, "
                                   "metric, name, uv"),
    # 6. on() without a mesh
    "on mesh=None": (lambda: S.on(S.saddle(), None), ShapeError, "got mesh = None"),
    # the counts of the start grids are integers too
    "structured curve 2.5": (lambda: S.structured(S.ellipse(), 2.5),
                             ShapeError, "number of nodes .* must be an integer, got 2.5"),
    "octant_grid n=4.5": (lambda: S.octant_grid(n=4.5),
                          ShapeError, "octant_grid n must be an integer"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_is_a_named_grid_error(case):
    call, error, match = BAD[case]
    with pytest.raises(error, match=match) as info:
        call()
    assert isinstance(info.value, gj.GridError)


def test_valid_input_still_works():
    t = S.curvature_nodes(S.ellipse(), 7)
    assert t.shape == (7,) and np.isfinite(t).all() and (np.diff(t) > 0).all()
    assert t[0] == 0.0 and t[-1] == np.pi
    t = S.curvature_nodes(S.ellipse(), np.int64(5), curvature=0, t=(0.0, 1.0))
    assert t.shape == (5,) and t[-1] == 1.0
    # equal arc-length steps of 1 + t^2 on [0, 1]
    t = S.arc_length_nodes(lambda t: 1 + t ** 2, 0, 1, 5)
    np.testing.assert_allclose(np.diff(t + t ** 3 / 3), 4 / 3 / 4, rtol=1e-12)
    # a speed that vanishes at a node: no NaN, the node stays in [t0, t1]
    t = S.arc_length_nodes(lambda t: np.abs(t - 0.5), 0, 1, 3)
    np.testing.assert_allclose(t, [0.0, 0.5, 1.0], atol=1e-12)
    t = S.arc_length_nodes(lambda t: (t - 0.5) ** 2, 0, 1, 3)
    assert np.isfinite(t).all() and abs(t[1] - 0.5) < 1e-3
    # documented values: a dent (height < 0), curvature 0, zero origin, a mirrored plane
    assert S.bump(height=-0.5).params["A"] == -0.5
    assert S.saddle().replace(curvature=0).curvature == 0
    assert S.saddle().replace(curvature=np.float64(0.5)).curvature == 0.5
    S.plane(origin=(1.0, -2.0, 0.5), e1=(0.0, 2.0, 0.0), e2=(-1.0, 0.0, 0.0))
    for s in (S.cylinder(1.7, 1.2, 0.9), S.sphere_octant(2), S.torus(3, 1), S.ellipse(2, 1)):
        assert isinstance(s, S.Surface)
    m = S.on(S.saddle(), unit_square())
    assert isinstance(m, S.SurfaceMesh) and m.xyz.shape == (9, 3)
    assert S.structured(S.ellipse(), (5,)).points.shape == (5, 1)


def test_traced_parameters_are_not_checked():
    """Under jax.grad the parameters are tracers: their values are unknown, so
    the checks let them through (the bump's height is differentiable)."""
    p = jnp.array([[0.1, 0.2]])

    def z(A):
        return S.bump(height=A, width=0.4)(p)[0, 2]

    def z_replaced(A):
        return S.bump().replace(params={"A": A, "sigma": jnp.float64(0.4)},
                                curvature=A)(p)[0, 2]
    want = np.exp(-0.05 / 0.16)
    assert float(jax.grad(z)(0.5)) == pytest.approx(want, rel=1e-12)
    assert float(jax.grad(z_replaced)(0.5)) == pytest.approx(want, rel=1e-12)
    assert float(jax.jit(lambda r: S.cylinder(radius=r)(p)[0, 0])(2.0)) == pytest.approx(
        2 * np.cos(0.1), rel=1e-12)
