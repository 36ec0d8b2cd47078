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
    if "loss" in ns and "c_a" in code:
        # the gradient block: jax.grad through gj.adapt prints d loss / d c_a
        # (central differences; jax.jit(jax.grad) of the same is
        # tests/test_differentiable_core.py's)
        printed = [float(v) for v in capsys.readouterr().out.split()[-1:]]
        fd = (float(ns["loss"](0.3 + 1e-4)) - float(ns["loss"](0.3 - 1e-4))) / 2e-4
        assert abs(printed[0] - fd) <= 1e-5 * abs(fd), (printed, fd)
        assert abs(printed[0]) > 1e-3          # c_a moves the grid: not a vacuous zero
    if "smooth" in ns:
        # the Use block: its start folds, and untangle unfolds it
        assert gj.count_folded(ns["mesh"]) > 0
        assert gj.is_unfolded(ns["smooth"])
