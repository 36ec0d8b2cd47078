"""The notebooks run (at a small size in the default run)."""
import json
import pathlib

import matplotlib
import pytest

matplotlib.use("Agg")
NB = pathlib.Path(__file__).resolve().parent.parent / "notebooks"
# default grid sizes in the notebooks -> the small size the default run uses
SMALL = {"S.saddle(), shape=(33, 33)": "S.saddle(), shape=(9, 9)",
         "S.structured(terrain, shape=(33, 33))": "S.structured(terrain, shape=(9, 9))",
         "shape=(41, 41)": "shape=(13, 13)", "shape=(33, 33)": "shape=(13, 13)",
         "octant_grid(n=17)": "octant_grid(n=3)",
         # surfaces.ipynb: the exact curvature term is compiled by the README's
         # example already; here it would double the notebook's time
         "replace(curvature=1.0)": "replace(curvature=None)",
         "replace(curvature=0.5)": "replace(curvature=None)"}


@pytest.mark.parametrize("path", sorted(NB.glob("*.ipynb")), ids=lambda p: p.name)
@pytest.mark.filterwarnings("error::gridjax.ConvergenceWarning")   # every run converges
def test_notebook_runs(path):
    nb = json.loads(path.read_text())
    env = {}
    for cell in nb["cells"]:
        if cell["cell_type"] == "code":
            src = "".join(cell["source"])
            for big, small in SMALL.items():
                src = src.replace(big, small)
            exec(compile(src, f"{path.name}", "exec"), env)
