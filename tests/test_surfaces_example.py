"""examples/surfaces.py --quick (issue 14 item 7): the pictures, the quality
table and its numbers (9^2 saddle and terrain, 5^2 octant blocks).

Measured (--quick): the saddle's min angle on the surface 39.8 deg (start) ->
50.8 (harmonic), 51.9 (curvature c = 0.5), 50.1 (FD, converged, no folds);
curvature-adapted vs harmonic (u, v) differ by 1.5e-2, FD vs barrier by 4e-3;
the octant's two grids agree to 2e-16 (the curvature term of a sphere is a
conformal factor); the shoreline-adapted terrain grid moves 4.6e-2 from its start.
The run is compile-bound (one XLA program per surface and functional): 40-75 s
on 2 shared cores cold, ~32 s with the persistent compilation cache warm.
"""
import importlib.util
import json
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.fixture(scope="module")
def example():
    # loaded from its file: not a top-level module "surfaces" left in sys.modules
    spec = importlib.util.spec_from_file_location("gridjax_example_surfaces",
                                                  EXAMPLES / "surfaces.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


# compile-bound (40-75 s cold on 2 cores): slow; its recipes run in the default
# run through tests/test_surfaces*.py and the surfaces notebook's small size
@pytest.mark.slow
def test_surfaces_example_quick(example, tmp_path, capsys):
    rows = example.main(["--quick", "--out", str(tmp_path)])
    printed = capsys.readouterr().out
    for name in ("saddle.png", "octant.png", "terrain.png"):
        assert (tmp_path / name).stat().st_size > 10_000, name
    assert json.loads((tmp_path / "quality.json").read_text()) == json.loads(json.dumps(rows))
    by = {(r["surface"], r["grid"]): r for r in rows}
    assert set(by) == {("saddle", "start (TFI)"), ("saddle", "harmonic"),
                       ("saddle", "curvature c=0.5"), ("saddle", "FD (6.4)"),
                       ("sphere octant", "start"), ("sphere octant", "harmonic"),
                       ("sphere octant", "curvature c=1"), ("terrain", "start"),
                       ("terrain", "shoreline c_a=0.3")}
    for key, r in by.items():
        assert f"{r['min_angle']:.2f}" in printed, key
        assert 0 < r["min_angle"] < 90 < r["max_angle"] < 180, key
        assert 0 < r["shape_min"] <= r["shape_mean"] <= 1 and r["aspect_max"] >= 1, key
        if "status" in r:
            assert r["status"] == "converged", key
        if key != ("saddle", "FD (6.4)"):
            assert r["unfolded"] and r["folded"] == 0, key
    fd = by["saddle", "FD (6.4)"]
    # the FD generator (6.4) reports its folds: none on this mild saddle (as the
    # notebook says), and it ends close to the barrier grid
    assert fd["folded"] == 0 and fd["folded_corners"] == 0 and fd["unfolded"]
    assert fd["moved"] < 2e-2
    assert "FD (6.4)" in printed
    # after is better than before: the harmonic grid on the surface opens the
    # start's smallest angle; curvature adaptation moves the saddle's nodes
    assert by["saddle", "harmonic"]["min_angle"] > by["saddle", "start (TFI)"]["min_angle"] + 5
    assert by["saddle", "curvature c=0.5"]["moved"] > 1e-3
    # on the sphere the curvature term is a conformal factor: the same grid
    assert by["sphere octant", "curvature c=1"]["moved"] < 1e-8
    assert by["terrain", "shoreline c_a=0.3"]["moved"] > 1e-2
