"""The documentation site builds with no warnings, and its pages' doctests pass (the ``docs`` extra).

Each build runs ``sphinx-build`` in a subprocess (its own interpreter: Sphinx's and the extensions' deprecation
warnings are the build's business, and ``-W`` turns every Sphinx warning into a failure), into a temporary folder.
"""

import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("sphinx")
pytest.importorskip("myst_parser")

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]


def _build(builder: str, out: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", builder,
                           str(ROOT / "docs"), str(out)], capture_output=True, text=True, cwd=ROOT, timeout=900)


def test_html_builds_without_warnings(tmp_path):
    r = _build("html", tmp_path / "html")
    assert r.returncode == 0, r.stderr[-4000:]
    assert r.stderr.strip() == ""
    for page in ["index", "quickstart", "cli", "conventions", "equations", "outputs", "benchmarks", "api/model",
                 "api/frames", "api/features", "api/streaming", "api/bench", "coming-from/vector",
                 "coming-from/scipy", "coming-from/opencv", "coming-from/kornia"]:
        assert (tmp_path / "html" / f"{page}.html").is_file(), page
    # the API pages hold the autodoc of every family, and the CLI page each command's own --help
    model = (tmp_path / "html" / "api" / "model.html").read_text()
    assert 'id="relvis_warp.lorentz.boost"' in model and 'id="relvis_warp.func.boost"' in model
    assert "--frames-csv" in (tmp_path / "html" / "cli.html").read_text()


def test_doctests_of_the_pages_pass(tmp_path):
    r = _build("doctest", tmp_path / "doctest")
    assert r.returncode == 0, (r.stdout + r.stderr)[-4000:]
    assert "0 failures in tests" in (tmp_path / "doctest" / "output.txt").read_text()
