"""The applications of Ivanenko's lectures, built on gridjax's public API.

* :mod:`gridjax.apps.lake` -- chapter 13: wind-induced circulation in a shallow
  lake (the integral stream function (13.9) by the upstream FEM of chapter 11 on
  an adapted, boundary-orthogonal grid);
* :mod:`gridjax.apps.bathymetry` -- depth on a square grid, bilinearly
  interpolated to any grid (13.3.1), and synthetic depths for the shipped lakes.

The core of the library never imports this package: physics stays out of it.
"""
