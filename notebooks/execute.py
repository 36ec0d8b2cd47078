#!/usr/bin/env python
"""Run notebooks in-process and store their outputs (text, the value of a cell's
last expression, matplotlib figures as PNG) in the .ipynb file, so that they can
be read on GitHub without running them.  Jupyter is not needed (nbclient and a
kernel are not dependencies of gridjax).

    python notebooks/execute.py notebooks/surfaces.ipynb [more.ipynb ...]

Cells run in order in one namespace, as in a kernel; a failing cell stops the
run with its traceback (the file is then not written).
"""
from __future__ import annotations

import ast
import base64
import contextlib
import io
import json
import sys
from pathlib import Path


def _figures():
    import matplotlib.pyplot as plt
    out = []
    for num in plt.get_fignums():
        buf = io.BytesIO()
        plt.figure(num).savefig(buf, format="png", dpi=80, bbox_inches="tight")
        out.append({"output_type": "display_data", "metadata": {},
                    "data": {"image/png": base64.b64encode(buf.getvalue()).decode(),
                             "text/plain": ["<Figure>"]}})
    plt.close("all")
    return out


def run_cell(src, ns, count):
    """Execute one cell; its outputs in nbformat 4 form."""
    tree = ast.parse(src)
    last = tree.body.pop() if tree.body and isinstance(tree.body[-1], ast.Expr) else None
    buf = io.StringIO()
    value = None
    with contextlib.redirect_stdout(buf):
        exec(compile(tree, f"<cell {count}>", "exec"), ns)
        if last is not None:
            value = eval(compile(ast.Expression(last.value), f"<cell {count}>", "eval"), ns)
    outs = []
    if buf.getvalue():
        outs.append({"output_type": "stream", "name": "stdout",
                     "text": buf.getvalue().splitlines(keepends=True)})
    outs += _figures()
    if value is not None and not type(value).__module__.startswith("matplotlib"):
        outs.append({"output_type": "execute_result", "execution_count": count,
                     "metadata": {}, "data": {"text/plain": repr(value).splitlines(True)}})
    return outs


def execute(path):
    import matplotlib
    matplotlib.use("Agg")
    path = Path(path)
    nb = json.loads(path.read_text())
    ns = {"__name__": "__main__"}
    count = 0
    for cell in nb["cells"]:
        if cell["cell_type"] != "code":
            continue
        count += 1
        cell["outputs"] = run_cell("".join(cell["source"]), ns, count)
        cell["execution_count"] = count
    path.write_text(json.dumps(nb, indent=1) + "\n")
    return count


if __name__ == "__main__":
    for p in sys.argv[1:]:
        print(p, execute(p), "code cells")
