"""The CPU thread setting and the row-band pool (relvis_warp.parallel)."""

import os
import subprocess
import sys
import threading

import pytest

import relvis_warp as rv
from relvis_warp import parallel as T


@pytest.mark.parametrize("n", [0, 1, 2, 7, 13, 1080])
@pytest.mark.parametrize("parts", [1, 2, 3, 7, 16])
def test_bands_cover_in_order(n, parts):
    b = T.bands(n, parts)
    assert len(b) == (0 if n == 0 else min(parts, n))
    if n:
        assert b[0][0] == 0 and b[-1][1] == n
        assert all(e0 == s1 for (_, e0), (s1, _) in zip(b, b[1:], strict=False))
        sizes = [e - s for s, e in b]
        assert max(sizes) - min(sizes) <= 1 and min(sizes) >= 1


def test_bands_min_size():
    assert T.bands(10, 4, min_size=4) == [(0, 5), (5, 10)]
    assert T.bands(3, 4, min_size=4) == [(0, 3)]


def test_setting_and_bad_values():
    old = rv.cpu_threads()
    try:
        assert rv.set_cpu_threads(3) == 3 and rv.cpu_threads() == 3
        assert T.bands(100) == T.bands(100, 3)
        for bad in (0, -2, "x", "1.5"):
            with pytest.raises(ValueError, match="positive integer"):
                rv.set_cpu_threads(bad)
        for bad in (1.5, True, [2]):
            with pytest.raises(TypeError, match="positive integer"):
                rv.set_cpu_threads(bad)
        assert rv.cpu_threads() == 3  # a refused value changes nothing
        assert rv.set_cpu_threads(None) >= 1
    finally:
        rv.set_cpu_threads(old)


def test_environment_variable():
    code = "import relvis_warp as rv; print(rv.cpu_threads())"
    env = dict(os.environ, RELVIS_CPU_THREADS="5")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.stdout.strip().splitlines()[-1] == "5", out.stderr
    env["RELVIS_CPU_THREADS"] = "many"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode != 0 and "RELVIS_CPU_THREADS: expected a positive integer, got 'many'" in out.stderr


def test_run_side_by_side_errors_and_nesting():
    seen, lock = [], threading.Lock()

    def job(i):
        def f():
            with lock:
                seen.append((i, threading.current_thread().name))
        return f

    T.run([job(i) for i in range(4)])
    assert sorted(i for i, _ in seen) == [0, 1, 2, 3]
    assert dict(seen)[0] == threading.current_thread().name  # the first band runs on the caller's thread

    done = []

    def boom():
        raise RuntimeError("band 1")

    def slow():
        done.append(1)

    with pytest.raises(RuntimeError, match="band 1"):
        T.run([slow, boom, slow])
    assert done == [1, 1]  # every band finished before the error is raised

    inner = []

    def nested():
        T.run([lambda: inner.append(1), lambda: inner.append(2)])  # inside a band: in order, no pool re-entry

    T.run([nested, nested, nested])
    assert sorted(inner) == [1, 1, 1, 2, 2, 2]
