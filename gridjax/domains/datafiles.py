"""The contour files shipped with gridjax (package data, ``gridjax/data/regions``).

``roache/``: the Roache--Steinberg / Knupp--Steinberg test regions, from the
UNAMalla contour files (MIT licence), read by :mod:`gridjax.domains.catalogue`;
``water_bodies/``: real water-body outlines (the kind of domain of the book's
chapter 13), listed by :func:`water_bodies` and loaded with :func:`water_body`.
Every file is a UNAMalla ``.xyz`` contour, read with importlib.resources.
"""
from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np

from ..errors import ShapeError, UnknownNameError

__all__ = ["water_bodies", "water_body"]

#: the package that holds data/regions: gridjax, the parent of this package
_PACKAGE = __package__.rpartition(".")[0] if __package__ else "gridjax"


def _data_dir():
    try:
        return resources.files(_PACKAGE).joinpath("data", "regions")
    except (ImportError, TypeError, ModuleNotFoundError):  # pragma: no cover
        return Path(__file__).resolve().parent.parent / "data" / "regions"


def _read_xyz(folder: str, stem: str) -> np.ndarray:
    """Read a UNAMalla .xyz contour: header 'X Y Z', a count, then 'x y "label"' lines."""
    res = _data_dir().joinpath(folder, stem + ".xyz")
    if not res.is_file():
        raise UnknownNameError(f"no contour {folder}/{stem}.xyz in gridjax/data/regions")
    lines = res.read_text().split("\n")
    n = int(lines[1].split()[0])
    rows = [ln.split()[:2] for ln in lines[2:2 + n]]
    pts = np.array(rows, dtype=np.float64)
    if pts.shape != (n, 2):
        raise ShapeError(f"{folder}/{stem}.xyz: header says {n} points, read {pts.shape[0]}")
    return pts


def _list_xyz(folder: str) -> list[str]:
    d = _data_dir().joinpath(folder)
    return sorted(p.name[:-4] for p in d.iterdir() if p.name.endswith(".xyz"))


def water_bodies() -> list[str]:
    """Names of the shipped water-body outlines (data/regions/water_bodies)."""
    return _list_xyz("water_bodies")


def water_body(name: str) -> np.ndarray:
    """The closed contour (n, 2) of a water body (first point repeated last)."""
    if not isinstance(name, str) or name not in water_bodies():
        raise UnknownNameError(f"unknown water body {name!r}; known: {', '.join(water_bodies())}")
    return _read_xyz("water_bodies", name)
