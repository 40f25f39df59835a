"""boost and rotate4d on 1M and 16M four-vectors against NumPy, PyTorch and the device's copy ceiling.

Bytes moved (the minimal traffic): a float32 four-vector is read once and written once, 32 bytes
(64 for float64); the single velocity or angle set is broadcast and stays in cache. The "copy" rows
are the ceiling: a device-to-device copy of the same four-vectors (same bytes read and written).
Run: ``pytest benchmarks/bench_lorentz.py --benchmark-json=bench.json`` then
``python benchmarks/report.py bench.json``. The CPU comparison with the contenders interleaved in one run (relvis
at each thread count, NumPy ``x @ L.T``): ``OPENBLAS_THREAD_TIMEOUT=4 python benchmarks/bench_lorentz.py``
(see :func:`interleaved`).
"""

import numpy as np
import pytest
import warp as wp
from conftest import graph_or_plain, sync, torch_or_skip

import relvis_warp as rv
from relvis_warp.bench.harness import rounds as run_rounds
from relvis_warp.bench.machine import blas_threads, conditions
from relvis_warp.bench.report import rounds_table
from relvis_warp.bench.specs import ANGLES, BETA, bytes_boost, reference_matrix, torch_boost


@pytest.fixture(params=[np.float32, np.float64], ids=["f32", "f64"])
def dt(request):
    return request.param


def _data(n, dt, device):
    x = np.random.default_rng(0).normal(size=(n, 4)).astype(dt)
    return x, wp.array(x, dtype=wp.float32 if dt == np.float32 else wp.float64, device=device)


def _info(benchmark, kernel, n, dt, device, impl):
    benchmark.group = f"{kernel} {device} {np.dtype(dt).name} n={n}"
    benchmark.extra_info.update(kernel=kernel, impl=impl, n=n, dtype=np.dtype(dt).name, device=device,
                                bytes=bytes_boost(n, dt))


def test_copy_ceiling(benchmark, bench_device, n, dt):
    x, wx = _data(n, dt, bench_device)
    out = wp.empty_like(wx)
    fn = graph_or_plain(bench_device, lambda: wp.copy(out, wx))
    fn()
    sync(bench_device)
    _info(benchmark, "copy", n, dt, bench_device, "warp.copy")
    benchmark(lambda: (fn(), sync(bench_device)))


@pytest.mark.parametrize("kernel", ["boost", "rotate4d"])
def test_relvis(benchmark, bench_device, n, dt, kernel):
    x, wx = _data(n, dt, bench_device)
    out = wp.empty_like(wx)
    if kernel == "boost":
        beta = wp.array(BETA.astype(dt), device=bench_device)

        def call():
            rv.boost(wx, beta, out=out, check=False)
    else:
        # angles as device scalars: a Python float would be uploaded on every call, which a CUDA graph cannot hold
        ang = [wp.array(np.array([a], dt), device=bench_device) for a in ANGLES]

        def call():
            rv.rotate4d(wx, *ang, out=out)

    fn = graph_or_plain(bench_device, call)
    fn()
    sync(bench_device)
    ref = x[:1000].astype(np.float64) @ reference_matrix(kernel).T
    np.testing.assert_allclose(out.numpy()[:1000], ref, rtol=1e-4, atol=1e-4)
    _info(benchmark, kernel, n, dt, bench_device, "relvis" + (" (graph)" if bench_device != "cpu" else ""))
    benchmark(lambda: (fn(), sync(bench_device)))


@pytest.mark.parametrize("kernel", ["boost", "rotate4d"])
def test_numpy(benchmark, n, dt, kernel):
    x, _ = _data(n, dt, "cpu")
    M = reference_matrix(kernel).astype(dt)
    out = np.empty_like(x)
    _info(benchmark, kernel, n, dt, "cpu", "numpy x @ M.T")
    benchmark(lambda: np.matmul(x, M.T, out=out))


@pytest.mark.parametrize("kernel", ["boost"])
def test_vector_package(benchmark, n, dt, kernel):
    vector = pytest.importorskip("vector")
    x, _ = _data(n, dt, "cpu")
    v = vector.array({"t": x[:, 0], "x": x[:, 1], "y": x[:, 2], "z": x[:, 3]})
    b = vector.obj(x=-BETA[0], y=-BETA[1], z=-BETA[2])  # vector boosts actively: passive(beta) = active(-beta)
    _info(benchmark, kernel, n, dt, "cpu", "scikit-hep vector boost_beta3")
    benchmark(lambda: v.boost_beta3(b))


@pytest.mark.parametrize("kernel", ["boost", "rotate4d"])
def test_torch(benchmark, bench_device, n, dt, kernel):
    torch = torch_or_skip(bench_device)
    tdev = "cuda" if bench_device.startswith("cuda") else "cpu"
    tdt = torch.float32 if dt == np.float32 else torch.float64
    x = torch.randn(n, 4, dtype=tdt, device=tdev)
    out = torch.empty_like(x)
    if kernel == "boost":
        beta = torch.tensor(BETA, dtype=tdt, device=tdev)

        def fn():
            torch_boost(torch, x, beta, out)
    else:
        R = torch.tensor(reference_matrix("rotate4d"), dtype=tdt, device=tdev)

        def fn():
            torch.matmul(x, R.T, out=out)

    def run():
        fn()
        if tdev == "cuda":
            torch.cuda.synchronize()

    run()
    _info(benchmark, kernel, n, dt, bench_device, "torch elementwise" if kernel == "boost" else "torch x @ R.T")
    benchmark(run)


# -- CPU contenders interleaved in one run -------------------------------------------------------------------------
#
# pytest-benchmark times each test on its own, minutes apart; on a shared 2-core machine that drifts more than the
# differences measured here. ``interleaved`` times every contender once per round, round after round
# (:func:`relvis_warp.bench.harness.rounds`), so they all see the same machine state; the medians are then
# comparable. Run ``python benchmarks/bench_lorentz.py`` (add ``--threads 1,2 --n 1048576 --rounds 31``), or the
# quick pytest form ``test_interleaved_cpu``.


def interleaved(n=1 << 20, threads=(1, 2), rounds=31, dtypes=(np.float32, np.float64), kernels=("boost",)):
    """Median ms of relvis (each thread count) and NumPy on ``n`` CPU four-vectors, timed round-robin.

    Returns rows ``{kernel, dtype, impl, threads, ms}``; relvis times a ``wp.array`` in and ``out=`` (no
    allocation), NumPy ``np.matmul(x, L.T, out=)`` and the allocating ``x @ L.T`` (BLAS at its default threads).
    """
    from relvis_warp import parallel

    blas = blas_threads()
    saved = parallel.cpu_threads()
    rows = []
    try:
        for kernel in kernels:
            for dt in dtypes:
                x, wx = _data(n, dt, "cpu")
                out = wp.empty_like(wx)
                M = reference_matrix(kernel).astype(dt)
                Mt = np.ascontiguousarray(M.T)
                hout = np.empty_like(x)
                if kernel == "boost":
                    beta = wp.array(BETA.astype(dt), device="cpu")

                    def relvis(beta=beta, wx=wx, out=out):
                        rv.boost(wx, beta, out=out, check=False)
                else:
                    ang = [wp.array(np.array([a], dt), device="cpu") for a in ANGLES]

                    def relvis(ang=ang, wx=wx, out=out):
                        rv.rotate4d(wx, *ang, out=out)

                contenders = {}
                for t in threads:
                    def run(t=t, relvis=relvis):
                        parallel.set_cpu_threads(t)
                        relvis()

                    contenders[("relvis", t)] = run
                contenders[(f"numpy matmul out= (BLAS {blas} thr)", blas)] = lambda x=x, M=M, hout=hout: np.matmul(
                    x, M.T, out=hout)
                contenders[(f"numpy x @ L.T (BLAS {blas} thr)", blas)] = lambda x=x, Mt=Mt: x @ Mt

                def check(x=x, M=M, out=out):  # after the warm-up (compile, load, fault the pages in)
                    ref = x[:1000].astype(np.float64) @ np.asarray(M, np.float64).T
                    np.testing.assert_allclose(out.numpy()[:1000], ref, rtol=1e-4, atol=1e-4)

                for (impl, t), sec in run_rounds(contenders, rounds, check=check).items():
                    rows.append(dict(kernel=kernel, dtype=np.dtype(dt).name, n=n, impl=impl, threads=t,
                                     ms=sec * 1e3))
    finally:
        parallel.set_cpu_threads(saved)
    return rows


def format_rows(rows):
    """The rows as :func:`relvis_warp.bench.report.rounds_table`, each with its ratio to the same group's first
    baseline row."""
    return rounds_table(rows, ("kernel", "dtype"), lambda r: r["impl"].startswith("numpy"))


def test_interleaved_cpu(n):
    """The interleaved CPU comparison, short (7 rounds, 1M vectors at most); the figures go to the captured output."""
    if n > 1 << 20:
        pytest.skip("the quick form runs 1M four-vectors; run the script for larger sizes")
    print("\n" + conditions() + "\n" + format_rows(interleaved(n=n, rounds=7, kernels=("boost", "rotate4d"))))


if __name__ == "__main__":
    import argparse
    import json

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=1 << 20)
    p.add_argument("--threads", default="1,2")
    p.add_argument("--rounds", type=int, default=31)
    p.add_argument("--kernels", default="boost,rotate4d")
    p.add_argument("--json", default=None)
    a = p.parse_args()
    print(conditions())
    res = interleaved(n=a.n, threads=tuple(int(t) for t in a.threads.split(",")), rounds=a.rounds,
                      kernels=tuple(a.kernels.split(",")))
    print(format_rows(res))
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(res, fh, indent=1)
