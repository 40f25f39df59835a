"""histogram of 720p, 1080p and 4K uint8 RGB frames against OpenCV and NumPy (CPU) and PyTorch (CPU, CUDA).

Bytes moved (the minimal traffic): the frame is read once, H * W * 3 bytes; the (3, 256) int64 counts are
noise (``relvis_warp.bench.specs.bytes_histogram``). The "copy" rows are the device-to-device copy of the same frame
(bytes read and written).
The relvis rows time a ``wp.array`` frame with ``out=`` a ``wp.array`` (on CUDA captured in a graph: a
memset and one launch); "relvis numpy" times the public call with NumPy in and out on the CPU.
Baselines: ``cv2.calcHist`` once per channel and ``torch.bincount`` of the bytes offset by 256 * channel (one pass
for all channels), as ``relvis bench`` times them (``specs.cv2_histogram``, ``specs.torch_histogram``), and
``np.bincount`` the same two ways. Every timed call ends with a device sync.
``RELVIS_BENCH_FRAMES`` picks frame sizes (comma-separated names from FRAMES).
Run: ``pytest benchmarks/bench_histogram.py --benchmark-json=bench.json`` then
``python benchmarks/report.py bench.json``. The CPU comparison with the contenders interleaved in one run (relvis at
each thread count, ``cv2.calcHist`` and ``np.bincount`` per channel, random and real frames):
``python benchmarks/bench_histogram.py`` (see :func:`interleaved`).
"""

import os

import numpy as np
import pytest
import warp as wp
from conftest import graph_or_plain, real_frames, sync, torch_or_skip

from relvis_warp import histogram
from relvis_warp.bench.harness import rounds as run_rounds
from relvis_warp.bench.machine import conditions
from relvis_warp.bench.report import rounds_table
from relvis_warp.bench.specs import CHANNELS, bytes_histogram, cv2_histogram, torch_histogram

FRAMES = {"720p": (720, 1280), "1080p": (1080, 1920), "4K": (2160, 3840)}
SIZES = [s for s in os.environ.get("RELVIS_BENCH_FRAMES", ",".join(FRAMES)).split(",") if s]
C = CHANNELS
OFFSETS = np.array([0, 256, 512], np.uint16)


@pytest.fixture(params=SIZES)
def size(request):
    return request.param


def _frame(size):
    h, w = FRAMES[size]
    return np.random.default_rng(0).integers(0, 256, size=(h, w, C), dtype=np.uint8)


def _ref(img):
    return np.stack([np.bincount(img[..., c].ravel(), minlength=256) for c in range(C)])


def _info(benchmark, size, device, impl, kernel="histogram", factor=1):
    h, w = FRAMES[size]
    benchmark.group = f"{kernel} {device} uint8 {size}"
    benchmark.extra_info.update(kernel=kernel, impl=impl, n=h * w, dtype="uint8", device=device, size=size,
                                bytes=factor * bytes_histogram(h, w, C))


def test_copy_ceiling(benchmark, bench_device, size):
    img = wp.array(_frame(size), dtype=wp.uint8, device=bench_device)
    dst = wp.empty_like(img)
    fn = graph_or_plain(bench_device, lambda: wp.copy(dst, img))
    fn()
    sync(bench_device)
    _info(benchmark, size, bench_device, "warp.copy", kernel="copy", factor=2)
    benchmark(lambda: (fn(), sync(bench_device)))


def test_relvis(benchmark, bench_device, size):
    host = _frame(size)
    img = wp.array(host, dtype=wp.uint8, device=bench_device)
    out = wp.empty((C, 256), dtype=wp.int64, device=bench_device)
    fn = graph_or_plain(bench_device, lambda: histogram(img, out=out))
    fn()
    sync(bench_device)
    np.testing.assert_array_equal(out.numpy(), _ref(host))
    _info(benchmark, size, bench_device, "relvis" + (" (graph)" if bench_device != "cpu" else ""))
    benchmark(lambda: (fn(), sync(bench_device)))


def test_relvis_numpy(benchmark, size):
    img = _frame(size)
    out = np.empty((C, 256), np.int64)
    histogram(img, out=out, device="cpu")
    np.testing.assert_array_equal(out, _ref(img))
    _info(benchmark, size, "cpu", "relvis numpy in/out")
    benchmark(lambda: histogram(img, out=out, device="cpu"))


def test_opencv(benchmark, size):
    cv2 = pytest.importorskip("cv2")
    img = _frame(size)

    def run():
        return cv2_histogram(cv2, img)

    np.testing.assert_array_equal(np.stack([h.ravel() for h in run()]), _ref(img))  # (256,) or (256, 1)
    _info(benchmark, size, "cpu", f"cv2.calcHist x3 ({cv2.getNumThreads()} threads)")
    benchmark(run)


def test_numpy_bincount(benchmark, size):
    img = _frame(size)

    def run():
        return np.bincount((img.reshape(-1, C) + OFFSETS).ravel(), minlength=C * 256)

    np.testing.assert_array_equal(run().reshape(C, 256), _ref(img))
    _info(benchmark, size, "cpu", "np.bincount (channel offsets)")
    benchmark(run)


def test_torch_bincount(benchmark, bench_device, size):
    torch = torch_or_skip(bench_device)
    tdev = "cuda" if bench_device.startswith("cuda") else "cpu"
    host = _frame(size)
    img = torch.from_numpy(host).to(tdev)
    hist = torch_histogram(torch, C, tdev)

    def fn():
        return hist(img)

    def run():
        r = fn()
        if tdev == "cuda":
            torch.cuda.synchronize()
        return r

    np.testing.assert_array_equal(run().cpu().numpy().reshape(C, 256), _ref(host))
    _info(benchmark, size, bench_device, "torch.bincount (channel offsets)")
    benchmark(run)


# -- CPU contenders interleaved in one run -------------------------------------------------------------------------
#
# pytest-benchmark times each test on its own, minutes apart; on a shared 2-core machine that drifts more than the
# differences measured here. ``interleaved`` times every contender once per round, round after round
# (:func:`relvis_warp.bench.harness.rounds`), so all see the same machine state. Frames: random (every bin equally
# likely: the easy case for counting) and real content (the phone recording in ../shared/data, resized: long runs of
# equal values, the hard case for read-modify-write counting). Run ``python benchmarks/bench_histogram.py``
# (``--threads 1,2 --rounds 31 --frames 720p,1080p,4K``).


def _real_frame(size):
    """Frame 30 of the phone recording (past the first second: a typical frame, not the first) resized to ``size``,
    or None without OpenCV or the recording."""
    fr = real_frames(FRAMES[size], 1, skip=29)
    return None if fr is None else fr[0]


def interleaved(sizes=("720p", "1080p", "4K"), threads=(1, 2), rounds=31, content=("random", "real")):
    """Median ms of relvis (each thread count) and the CPU baselines on one uint8 RGB frame, timed round-robin.

    Returns rows ``{size, content, impl, threads, ms}``. relvis: a ``wp.array`` frame with ``out=`` (no allocation),
    and NumPy in/out; baselines: ``cv2.calcHist`` per channel, ``np.bincount`` per channel, and one ``np.bincount``
    of the bytes offset by 256 * channel.
    """
    from relvis_warp import parallel

    try:
        import cv2
    except ImportError:
        cv2 = None
    saved = parallel.cpu_threads()
    rows = []
    try:
        for size in sizes:
            for kind in content:
                host = _frame(size) if kind == "random" else _real_frame(size)
                if host is None:
                    continue
                ref = _ref(host)
                img = wp.array(host, dtype=wp.uint8, device="cpu")
                out = wp.empty((C, 256), dtype=wp.int64, device="cpu")
                hout = np.empty((C, 256), np.int64)
                contenders = {}
                for t in threads:
                    def relvis(t=t, img=img, out=out):
                        parallel.set_cpu_threads(t)
                        histogram(img, out=out)

                    def relvis_np(t=t, host=host, hout=hout):
                        parallel.set_cpu_threads(t)
                        histogram(host, out=hout, device="cpu")

                    contenders[("relvis wp.array", t)] = relvis
                    contenders[("relvis numpy in/out", t)] = relvis_np
                if cv2 is not None:
                    nt = cv2.getNumThreads()
                    contenders[("cv2.calcHist x3", nt)] = lambda host=host: cv2_histogram(cv2, host)
                contenders[("np.bincount x3 (per channel)", 1)] = lambda host=host: [
                    np.bincount(host[..., c].ravel(), minlength=256) for c in range(C)]
                contenders[("np.bincount (channel offsets)", 1)] = lambda host=host: np.bincount(
                    (host.reshape(-1, C) + OFFSETS).ravel(), minlength=C * 256)

                def check(contenders=contenders, out=out, hout=hout, ref=ref):  # every thread count: the exact counts
                    for t in threads:
                        contenders[("relvis wp.array", t)]()
                        np.testing.assert_array_equal(out.numpy(), ref)
                        contenders[("relvis numpy in/out", t)]()
                        np.testing.assert_array_equal(hout, ref)

                for (impl, t), sec in run_rounds(contenders, rounds, check=check).items():
                    rows.append(dict(size=size, content=kind, impl=impl, threads=t, ms=sec * 1e3))
    finally:
        parallel.set_cpu_threads(saved)
    return rows


def format_rows(rows):
    """The rows as :func:`relvis_warp.bench.report.rounds_table`, each with its ratio to the same group's first
    baseline row."""
    return rounds_table(rows, ("size", "content"), lambda r: r["impl"].startswith("cv2"))


def test_interleaved_cpu(size):
    """The interleaved CPU comparison, short (7 rounds); the figures go to the captured output."""
    print("\n" + conditions() + "\n" + format_rows(interleaved(sizes=(size,), rounds=7)))


if __name__ == "__main__":
    import argparse
    import json

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", default=",".join(SIZES))
    p.add_argument("--threads", default="1,2")
    p.add_argument("--rounds", type=int, default=31)
    p.add_argument("--json", default=None)
    a = p.parse_args()
    print(conditions())
    res = interleaved(sizes=tuple(a.frames.split(",")), threads=tuple(int(t) for t in a.threads.split(",")),
                      rounds=a.rounds)
    print(format_rows(res))
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(res, fh, indent=1)
