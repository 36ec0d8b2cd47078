"""The API reference (mkdocs + mkdocstrings, issue 13 item 7): every module has
its place on its layer's page, and the site builds with warnings as errors."""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from test_layers import LAYER_NAMES, LAYERS

ROOT = Path(__file__).resolve().parents[1]


def test_every_module_is_on_its_layer_page():
    nav = (ROOT / "mkdocs.yml").read_text()
    for k, name in LAYER_NAMES.items():
        page = ROOT / "docs" / "api" / f"layer{k}.md"
        assert f"api/layer{k}.md" in nav, f"layer {k} is not in mkdocs.yml's nav"
        listed = set(re.findall(r"^::: (\S+)$", page.read_text(), re.M))
        want = {m for m, lay in LAYERS.items() if lay == k and not m.endswith("__main__")}
        assert listed == want, (f"{page.name}: missing {sorted(want - listed)}, "
                                f"not in layer {k}: {sorted(listed - want)}")


def test_site_builds_without_warnings(tmp_path):
    pytest.importorskip("mkdocs")
    pytest.importorskip("mkdocstrings_handlers.python")
    r = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-q",
                        "-d", str(tmp_path / "site")], cwd=ROOT, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    html = (tmp_path / "site" / "api" / "layer7" / "index.html").read_text()
    assert "gridjax.moving.move_boundary" in html and "(14.3)" in html
