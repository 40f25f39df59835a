"""The runnable examples: every docstring example of the package (doctest) and every script in ``examples/``.

The doctests run here, with the suite (no separate ``--doctest-modules`` run is needed): one test per public module,
with the same finder and flags as ``python -m pytest --doctest-modules relvis_warp``. Every script in ``examples/``
runs in a subprocess on the CPU with small sizes; its exit code and key output are checked.
"""

from __future__ import annotations

import doctest
import importlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from test_house import MODULES, PUBLIC

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def _doctests(name: str) -> list[doctest.DocTest]:
    mod = importlib.import_module(name)
    return [t for t in doctest.DocTestFinder().find(mod, name) if t.examples]


# modules holding at least one example (read from the source so that collection imports nothing); a private module
# counts too: its public names are re-exported (relvis_warp.to_numpy lives in relvis_warp._arrays)
WITH_EXAMPLES = sorted(n for n, p in MODULES.items() if not n.startswith("relvis_warp.kernels")
                       and not n.endswith(".__main__") and ">>>" in p.read_text())


def test_every_public_class_has_an_example():
    missing = []
    for name in PUBLIC:
        mod = importlib.import_module(name)
        for attr in mod.__all__:
            obj = getattr(mod, attr)
            if isinstance(obj, type) and obj.__module__ == name and ">>>" not in (obj.__doc__ or ""):
                missing.append(f"{name}.{attr}")
    assert sorted(missing) == []


@pytest.mark.parametrize("name", WITH_EXAMPLES)
def test_docstring_examples(name):
    tests = _doctests(name)
    assert tests, f"{name}: no doctest found"
    report = []
    for t in tests:
        runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS)
        if runner.run(t, out=report.append).failed:
            report.append(f"^ in {t.name}\n")
    assert not report, "".join(report)


def _script(name: str, *args: str, tmp_path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
               CUDA_VISIBLE_DEVICES="")
    return subprocess.run([sys.executable, str(EXAMPLES / name), *args], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=300)


SCRIPTS = sorted(p.name for p in EXAMPLES.glob("*.py"))


@pytest.mark.parametrize("name", SCRIPTS)
def test_script_has_help(name, tmp_path):
    r = _script(name, "--help", tmp_path=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "--out" in r.stdout


def test_video_imu_run(tmp_path):
    out = tmp_path / "run"
    r = _script("video_imu_run.py", "--source", "synthetic", "--frames", "6", "--size", "48x32",
                "--out", str(out), tmp_path=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "run: 6 frames, stopped: end of stream" in r.stdout
    assert "frames.parquet: 6 rows" in r.stdout
    assert "lam_gyro_x" in r.stdout and "imu_in_range" in r.stdout
    assert (out / "run" / "frames.parquet").is_file()


def test_torch_interop(tmp_path):
    r = _script("torch_interop.py", "--device", "cpu", "--steps", "2", "--n", "64", "--size", "16x8",
                tmp_path=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    try:
        import torch  # noqa: F401
    except ImportError:
        assert "torch is not installed: skipping" in r.stdout
    else:
        assert "boost output is the preallocated tensor: True" in r.stdout
        assert "(= 128 pixels)" in r.stdout


def test_user_kernel(tmp_path):
    out = tmp_path / "uk"
    r = _script("user_kernel.py", "--device", "cpu", "--n", "500", "--out", str(out), tmp_path=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "boost equals relvis_warp.boost (to rounding): True; pixels equal project_points: True" in r.stdout
    assert (out / "particles.npz").is_file()


@pytest.mark.parametrize("backend", ["warp", "auto"])
def test_fit_velocity(backend, tmp_path):
    out = tmp_path / "fit"
    r = _script("fit_velocity.py", "--device", "cpu", "--backend", backend, "--n", "256", "--steps", "100",
                "--out", str(out), tmp_path=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    fit = json.loads((out / "fit.json").read_text())
    assert fit["max_error"] < 1e-3 and fit["device"] == "cpu"
    try:
        import torch  # noqa: F401
    except ImportError:
        assert fit["backend"] == "warp"
    else:
        assert fit["backend"] == ("warp" if backend == "warp" else "torch")


def test_simulation_loop(tmp_path):
    out = tmp_path / "sim"
    r = _script("simulation_loop.py", "--device", "cpu", "--steps", "3", "--n", "64", "--size", "16x8",
                "--out", str(out), tmp_path=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "CPU, no CUDA graphs" in r.stdout
    assert "steps: 3;" in r.stdout
    assert (out / "results.npz").is_file()


def test_schlingel_diagram(tmp_path):
    out = tmp_path / "schlingel.png"
    r = _script("schlingel_diagram.py", "--out", str(out), tmp_path=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    assert out.is_file()
