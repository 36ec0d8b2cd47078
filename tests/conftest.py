import numpy as np
import pytest

import gridjax as gj


def unit_grid(istar, jstar):
    return np.stack(np.meshgrid(np.linspace(0, 1, istar), np.linspace(0, 1, jstar),
                                indexing="ij"), -1)


def tangle(mesh, seed, frac=0.05, amp=1.5):
    """Displace ``frac`` of the movable nodes by ``amp`` mean cell sizes."""
    rng = np.random.default_rng(seed)
    mov = np.flatnonzero(mesh.movable)
    pick = rng.choice(mov, max(1, int(frac * mov.size)), replace=False)
    p = mesh.points.copy()
    h = np.sqrt(np.abs(gj.corner_jacobians(mesh)).mean())
    ang = rng.uniform(0, 2 * np.pi, pick.size)
    p[pick] += amp * h * np.stack([np.cos(ang), np.sin(ang)], 1)
    return mesh.with_points(p)


@pytest.fixture
def square11():
    return gj.QuadMesh.structured(unit_grid(11, 11))
