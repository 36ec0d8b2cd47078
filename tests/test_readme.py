"""Every Python block of README.md runs as written (house rule), each in a fresh
namespace, and the claims its comments make hold."""
import re
import warnings
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def python_blocks():
    text = README.read_text()
    return [(text[:m.start()].count("\n") + 2, m.group(1))
            for m in re.finditer(r"^```python\n(.*?)^```", text, re.S | re.M)]


def test_readme_has_python_blocks():
    assert len(python_blocks()) >= 2


@pytest.mark.parametrize("line,code", python_blocks(), ids=lambda v: f"line{v}"
                         if isinstance(v, int) else "")
def test_readme_block_runs(line, code, capsys):
    ns = {"__name__": "__readme__"}
    with warnings.catch_warnings():
        # a README example that stops at max_iter is a wrong example
        import gridjax as gj
        warnings.simplefilter("error", gj.ConvergenceWarning)
        exec(compile(code, f"README.md:{line}", "exec"), ns)
    res = ns.get("res")
    if res is not None:
        assert res.status == "converged", (line, res.status, res.message)
    if "smooth" in ns:
        # the Use block: its start folds, and untangle unfolds it
        assert gj.count_folded(ns["mesh"]) > 0
        assert gj.is_unfolded(ns["smooth"])
