"""Shared fixtures: the device parametrization (cpu always, cuda:0 when present) and seeded RNGs.

Warp without its CPU compiler (a CUDA-only install: ``warp/bin/warp-clang.so`` absent, so ``wp.is_cpu_available()``
is False) can still hold host arrays but cannot build a CPU kernel. There, detected once at import:

* ``DEVICES`` (the devices tests can run on; other test files read it) leaves out "cpu", and the ``device``
  fixture's "cpu" parameter is skipped with :data:`NO_CPU_COMPILER` as the reason (also when RELVIS_TEST_DEVICES
  names "cpu"); so is every test with another parameter equal to "cpu" and every test marked ``requires_cpu``.
* A test that still launches on the CPU (a hard-coded ``device="cpu"``, host torch/DLPack data, a library step that
  runs on the host) fails inside Warp with the missing-compiler error; that failure, in setup or call (raised, or
  printed to the captured output by code that reports errors, such as the CLI), is reported as a skip naming the
  launch site, and the terminal summary lists those that were parametrized on a CUDA device (they are CUDA tests
  that need the CPU compiler too). Any other failure stays a failure.

With the CPU compiler present none of this changes anything.
"""

import os
import re
import traceback
import zlib

import numpy as np
import pytest
import warp as wp

wp.config.log_level = wp.LOG_WARNING  # no per-module load lines in test output
wp.init()

#: whether Warp's CPU backend can compile kernels (its LLVM/Clang library loaded)
HAS_CPU_COMPILER = bool(wp.is_cpu_available())
NO_CPU_COMPILER = ("Warp's CPU backend cannot compile kernels here "
                   "(warp-clang library missing: wp.is_cpu_available() is False)")

_REQUESTED = ["cpu"] + (["cuda:0"] if wp.is_cuda_available() else [])
if os.environ.get("RELVIS_TEST_DEVICES"):
    _REQUESTED = os.environ["RELVIS_TEST_DEVICES"].split(",")
#: the devices tests run on
DEVICES = [d for d in _REQUESTED if HAS_CPU_COMPILER or d != "cpu"]

DATA = os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data")

_WARP_DIR = os.path.dirname(os.path.abspath(wp.__file__))
_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# runtime.llvm is None without warp-clang, so a CPU build or load dies on its first call into it
_NO_LLVM = re.compile(r"'NoneType' object has no attribute 'wp_\w+'|warp-clang|LLVM backend is unavailable")
_cpu_skips = []  # (nodeid, device parameter or None, launch site) of failures turned into skips


def pytest_configure(config):
    config.addinivalue_line("markers", "requires_cpu: needs Warp's CPU compiler (skipped where it is missing)")


@pytest.fixture(params=[d if d in DEVICES else pytest.param(d, marks=pytest.mark.skip(reason=NO_CPU_COMPILER))
                        for d in _REQUESTED])
def device(request):
    """Every device test runs on the CPU and, where present, on cuda:0 (RELVIS_TEST_DEVICES overrides); the CPU
    parameter is skipped where Warp has no CPU compiler."""
    return request.param


def pytest_collection_modifyitems(config, items):
    if HAS_CPU_COMPILER:
        return
    skip = pytest.mark.skip(reason=NO_CPU_COMPILER)
    for item in items:
        params = getattr(item, "callspec", None)
        on_cpu = params is not None and any(isinstance(v, str) and v == "cpu" for v in params.params.values())
        if on_cpu or item.get_closest_marker("requires_cpu"):
            item.add_marker(skip)


def _missing_cpu_compiler(exc) -> bool:
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if _NO_LLVM.search(str(exc)):
            return True
        exc = exc.__cause__ or exc.__context__
    return False


def _launch_site(tb) -> str:
    """Where the CPU launch came from: the innermost frame before Warp (past the launch helper) and, when that is
    library code, the innermost test frame, as path:line relative to the repository."""
    site = test = None
    for frame, line in traceback.walk_tb(tb):
        path = os.path.abspath(frame.f_code.co_filename)
        if path.startswith(_WARP_DIR):
            break
        if not path.endswith(os.path.join("relvis_warp", "_arrays.py")):
            site = f"{os.path.relpath(path, _ROOT)}:{line}"
            if path.startswith(os.path.dirname(os.path.abspath(__file__))):
                test = site
    return site if test in (None, site) else f"{site} (from {test})"


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    rep = (yield).get_result()
    if HAS_CPU_COMPILER or not rep.failed or call.when not in ("setup", "call") or call.excinfo is None:
        return
    if _missing_cpu_compiler(call.excinfo.value):
        site = _launch_site(call.excinfo.tb)
    else:
        # code that reports errors instead of raising them (a CLI's exit code 1 and its stderr line)
        shown = [title for title, text in rep.sections if _NO_LLVM.search(text)]
        if not shown:
            return
        site = f"? (the error is in the test's {shown[0].lower()})"
    params = getattr(item, "callspec", None)
    dev = params.params.get("device") if params is not None else None
    _cpu_skips.append((item.nodeid, dev, site))
    rep.outcome = "skipped"
    rep.longrepr = (str(item.path), item.location[1] or 0, f"Skipped: {NO_CPU_COMPILER}; CPU launch at {site}")


def pytest_terminal_summary(terminalreporter):
    if not _cpu_skips:
        return
    tr = terminalreporter
    tr.section("tests skipped at their first CPU launch (no CPU compiler)")
    tr.line(f"{len(_cpu_skips)} tests launched a kernel on the CPU and were skipped")
    cuda = [(n, s) for n, d, s in _cpu_skips if d is not None and not str(d).startswith("cpu")]
    if cuda:
        tr.line(f"{len(cuda)} of them were parametrized on a CUDA device and still needed the CPU compiler:")
        for nodeid, site in cuda:
            tr.line(f"  {nodeid}  (CPU launch at {site})")


@pytest.fixture(params=[np.float32, np.float64], ids=["f32", "f64"])
def dtype(request):
    return request.param


@pytest.fixture
def rng(request):
    """A fresh generator per test, seeded from the test's name so a failure reproduces."""
    seed = zlib.crc32(request.node.nodeid.encode())
    return np.random.default_rng(seed)


def poison(shape, dtype):
    """An output buffer filled with a value no kernel writes (NaN for floats, 0xAB.. for integers)."""
    dt = np.dtype(dtype)
    if dt.kind == "f":
        return np.full(shape, np.nan, dtype=dt)
    return np.full(shape, np.iinfo(dt).max - 0x15, dtype=dt)


def tol(dtype):
    """Per-dtype tolerances (rtol, atol) for float kernels against float64 references."""
    return {np.float32: (2e-5, 2e-5), np.float64: (1e-12, 1e-12)}[np.dtype(dtype).type]


@pytest.fixture(params=[1, 2, 7], ids=lambda n: f"threads{n}")
def cpu_threads(request):
    """Run a test with 1, 2 and 7 CPU threads (7 divides no test's row count): results must not change."""
    from relvis_warp import parallel

    old = parallel.cpu_threads()
    parallel.set_cpu_threads(request.param)
    yield request.param
    parallel.set_cpu_threads(old)


def one_thread(fn):
    """``fn()`` with one CPU thread: the single-launch result every band split must reproduce."""
    from relvis_warp import parallel

    old = parallel.cpu_threads()
    parallel.set_cpu_threads(1)
    try:
        return fn()
    finally:
        parallel.set_cpu_threads(old)
