"""The reference cell of the bilinear isoparametric elements of chapter 11 (11.1).

The unit square in (xi, eta) with local vertices counter-clockwise 0:(0,0),
1:(1,0), 2:(1,1), 3:(0,1) (the book's clockwise 1, 2, 3, 4 are our 0, 3, 2, 1):
the bilinear shape functions and their derivatives (:func:`_shape` on numpy,
:func:`_shape_j` on JAX arrays), the quadrature rules :data:`QUADRATURES` (the
book's vertex rule I_A^h of 11.1 and 2x2 Gauss points), the exact local block
:data:`B_LOCAL` of I_B (11.6), the Jacobian and the physical shape-function
gradients of a mapped cell (11.1), and bilinear interpolation at quadrature
points.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def _shape(xi, eta):
    """Bilinear shape functions and their (xi, eta) derivatives, each (..., 4)."""
    xi, eta = np.asarray(xi, float), np.asarray(eta, float)
    N = np.stack([(1 - xi) * (1 - eta), xi * (1 - eta), xi * eta, (1 - xi) * eta], -1)
    Nx = np.stack([-(1 - eta), 1 - eta, eta, -eta], -1)
    Ne = np.stack([-(1 - xi), -xi, xi, 1 - xi], -1)
    return N, Nx, Ne


_G = 0.5 / np.sqrt(3.0)
#: quadrature rules on the unit square: (xi, eta, weights)
QUADRATURES = {
    "vertex": (np.array([0.0, 1.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0, 1.0]),
               np.full(4, 0.25)),                         # I_A^h of 11.1
    "gauss": (0.5 + _G * np.array([-1.0, 1.0, 1.0, -1.0]),
              0.5 + _G * np.array([-1.0, -1.0, 1.0, 1.0]), np.full(4, 0.25)),
}

#: local I_B block (rows: test v, columns: trial u), counter-clockwise vertices:
#: B0[b, a] = 1/2 for every anticlockwise edge a -> b (exact, 11.1)
B_LOCAL = np.zeros((4, 4))
for _a in range(4):
    B_LOCAL[(_a + 1) % 4, _a] = 0.5
    B_LOCAL[_a, (_a + 1) % 4] = -0.5
B_LOCAL.setflags(write=False)


def _shape_j(xi, eta):
    """:func:`_shape` on JAX arrays (traced quadrature points)."""
    N = jnp.stack([(1 - xi) * (1 - eta), xi * (1 - eta), xi * eta, (1 - xi) * eta], -1)
    Nx = jnp.stack([-(1 - eta), 1 - eta, eta, -eta], -1)
    Ne = jnp.stack([-(1 - xi), -xi, xi, 1 - xi], -1)
    return N, Nx, Ne


def _cell_geometry(X, Y, xi, eta):
    """Jacobian and physical shape-function gradients at the points (xi, eta).

    X, Y: (m, 4); returns J (m, G) and gx, gy (m, G, 4), using the book's
    u_x = (u_xi y_eta - u_eta y_xi)/J, u_y = (-u_xi x_eta + u_eta x_xi)/J (11.1).
    """
    _, Nx, Ne = _shape_j(jnp.asarray(xi), jnp.asarray(eta))   # (G, 4)
    xx, xe, yx, ye = X @ Nx.T, X @ Ne.T, Y @ Nx.T, Y @ Ne.T   # (m, G)
    J = xx * ye - xe * yx
    gx = (Nx[None] * ye[..., None] - Ne[None] * yx[..., None]) / J[..., None]
    gy = (-Nx[None] * xe[..., None] + Ne[None] * xx[..., None]) / J[..., None]
    return J, gx, gy


@jax.jit
def _interp(v, cells, Nt):
    """Bilinear interpolation of nodal v at points given by shape values Nt (4, G)."""
    return v[cells] @ Nt
