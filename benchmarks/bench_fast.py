"""FAST-9 corners of a 1080p gray frame: relvis (Warp, CPU and CUDA) against cv2.FastFeatureDetector on the CPU.

Both detect the same keypoints (checked before timing): threshold 20, TYPE_9_16, suppression on and off.
Content: "texture" (Gaussian-smoothed noise: dense corners, ~2 % of pixels kept with suppression), "blocks"
(random rectangles with mild noise: sparse corners, like a man-made scene) and "real" (a frame of the phone
recording in ../shared/data, resized, gray; skipped without it).
Bytes moved (the minimal traffic): the frame is read once, H * W bytes; the keypoints are noise. The "copy" row is
the device-to-device copy of the same frame (bytes read and written).
The relvis rows time ``FastDetector.detect`` of a ``wp.array`` frame (on CUDA captured in a graph: four launches, no
host sync; the keypoints stay on the device), on the CPU with 1 and 2 threads (the kernel name ends in ``1thr`` /
``2thr``; the OpenCV row of the same name is its baseline); "relvis fast() numpy" times the public ``fast()`` with
NumPy in and out on the CPU (allocation and read-back included). OpenCV runs with ``cv2.setNumThreads(os.cpu_count())``
(its FAST is single-threaded). Every timed call ends with a device sync.
Interleaving: pytest-benchmark times one test after another, minutes apart, on a shared machine; here every timed
relvis call follows an untimed OpenCV call on the same frame and every timed OpenCV call an untimed relvis call
(``benchmark.pedantic`` with the other contender as ``setup``), so both see the same machine state.
``python benchmarks/bench_fast.py`` prints the round-robin table (``relvis_warp.bench.harness.rounds``: relvis 1 and
2 threads and OpenCV, once each per round, medians).
``RELVIS_BENCH_FRAMES`` picks frame sizes (comma-separated names from FRAMES; default 1080p).
Run: ``pytest benchmarks/bench_fast.py --benchmark-json=bench.json`` then ``python benchmarks/report.py bench.json``.
"""

import os

import numpy as np
import pytest
import warp as wp
from conftest import graph_or_plain, real_frames, sync

from relvis_warp import FastDetector, fast, parallel
from relvis_warp.bench.harness import rounds as run_rounds
from relvis_warp.bench.machine import cpu_summary
from relvis_warp.bench.report import rounds_table
from relvis_warp.bench.specs import FAST_THRESHOLD, bytes_fast, cv2_fast

cv2 = pytest.importorskip("cv2")

FRAMES = {"720p": (720, 1280), "1080p": (1080, 1920), "4K": (2160, 3840)}
SIZES = [s for s in os.environ.get("RELVIS_BENCH_FRAMES", "1080p").split(",") if s]
CONTENTS = ["texture", "blocks", "real"]
THREADS = [1, 2]
THRESHOLD = FAST_THRESHOLD
ROUNDS = 31


@pytest.fixture(params=SIZES)
def size(request):
    return request.param


@pytest.fixture(params=CONTENTS)
def content(request):
    return request.param


@pytest.fixture(params=[True, False], ids=["nms", "no_nms"])
def nonmax(request):
    return request.param


@pytest.fixture(params=THREADS, ids=[f"{t}thr" for t in THREADS])
def threads(request):
    """CPU threads of the relvis contender (``FastDetector(threads=...)``; ``fast()`` reads the package setting)."""
    old = parallel.cpu_threads()
    parallel.set_cpu_threads(request.param)
    yield request.param
    parallel.set_cpu_threads(old)


def _frame(size, content):
    h, w = FRAMES[size]
    rng = np.random.default_rng(0)
    if content == "texture":
        return cv2.GaussianBlur(rng.integers(0, 256, (h, w), dtype=np.uint8), (7, 7), 1.5)
    if content == "real":
        fr = real_frames((h, w), 1)
        if fr is None:
            pytest.skip("no phone recording in ../shared/data")
        return np.ascontiguousarray(cv2.cvtColor(fr[0], cv2.COLOR_BGR2GRAY))
    img = np.full((h, w), 110, np.int16)
    for _ in range(h * w // 4000):
        y0, x0 = rng.integers(0, h), rng.integers(0, w)
        img[y0:y0 + rng.integers(4, h // 8), x0:x0 + rng.integers(4, w // 8)] = rng.integers(0, 256)
    return np.clip(img + rng.integers(-3, 4, (h, w)), 0, 255).astype(np.uint8)


def _cv2_detector(nonmax):
    cv2.setNumThreads(os.cpu_count() or 1)
    return cv2_fast(cv2, THRESHOLD, nonmax)


def _opencv(img, nonmax):
    kps = _cv2_detector(nonmax).detect(img)
    a = np.array([(k.pt[0], k.pt[1], k.response) for k in kps], np.float32).reshape(-1, 3)
    return a[np.lexsort((a[:, 0], a[:, 1]))]


def _info(benchmark, size, device, impl, content="", nonmax=None, kernel="fast", factor=1, threads=None):
    # report.py groups rows by (kernel, dtype, n): the content, the suppression and the CPU threads go into the
    # kernel's name, so each relvis row has its OpenCV row in its group
    h, w = FRAMES[size]
    if kernel == "fast":
        kernel = f"fast {content} " + ("nms" if nonmax else "no_nms") + (f" {threads}thr" if threads else "")
    benchmark.group = f"{kernel} {device} uint8 {size}"
    benchmark.extra_info.update(kernel=kernel, impl=impl, n=h * w, dtype="uint8", device=device, size=size,
                                bytes=factor * bytes_fast(h, w), content=content, threshold=THRESHOLD, nonmax=nonmax,
                                threads=threads)


def _timed(benchmark, fn, partner, device="cpu"):
    """``fn`` timed ``ROUNDS`` times, each after one untimed call of ``partner`` (the other contender)."""

    def setup():
        partner()  # (pedantic would take a value returned here for fn's arguments)

    benchmark.pedantic(lambda: (fn(), sync(device)), setup=setup, rounds=ROUNDS, warmup_rounds=2, iterations=1)


def test_copy_ceiling(benchmark, bench_device, size):
    img = wp.array(_frame(size, "blocks"), dtype=wp.uint8, device=bench_device)
    dst = wp.empty_like(img)
    fn = graph_or_plain(bench_device, lambda: wp.copy(dst, img))
    fn()
    sync(bench_device)
    _info(benchmark, size, bench_device, "warp.copy", kernel="copy", factor=2)
    benchmark(lambda: (fn(), sync(bench_device)))


# (before test_relvis: report.py takes a group's last relvis row as the one the others are compared with)
def test_relvis_numpy(benchmark, size, content, nonmax, threads):
    img = _frame(size, content)
    kps, _ = fast(img, THRESHOLD, nonmax, device="cpu")
    np.testing.assert_array_equal(kps, _opencv(img, nonmax))
    det = _cv2_detector(nonmax)
    _info(benchmark, size, "cpu", "relvis fast() numpy in/out", content, nonmax, threads=threads)
    _timed(benchmark, lambda: fast(img, THRESHOLD, nonmax, device="cpu"), lambda: det.detect(img))


def test_relvis(benchmark, bench_device, size, content, nonmax, threads):
    if bench_device != "cpu" and threads != THREADS[0]:
        pytest.skip("CPU threads: a CPU setting")
    host = _frame(size, content)
    img = wp.array(host, dtype=wp.uint8, device=bench_device)
    det = FastDetector(host.shape, THRESHOLD, nonmax, device=bench_device, threads=threads)
    fn = graph_or_plain(bench_device, lambda: det.detect(img))
    fn()
    sync(bench_device)
    kps, found = det.to_numpy()
    np.testing.assert_array_equal(kps, _opencv(host, nonmax))
    cpu = bench_device == "cpu"
    _info(benchmark, size, bench_device, "relvis FastDetector" + ("" if cpu else " (graph)"), content, nonmax,
          threads=threads if cpu else None)
    benchmark.extra_info.update(keypoints=found)
    ref = _cv2_detector(nonmax)
    _timed(benchmark, fn, lambda: ref.detect(host), bench_device)


def test_opencv(benchmark, size, content, nonmax, threads):
    img = _frame(size, content)
    det = _cv2_detector(nonmax)
    mine = FastDetector(img.shape, THRESHOLD, nonmax, device="cpu", threads=threads)
    frame = wp.array(img, dtype=wp.uint8, device="cpu")
    mine.detect(frame)
    _info(benchmark, size, "cpu", f"cv2.FastFeatureDetector ({cv2.getNumThreads()} threads)", content, nonmax,
          threads=threads)
    benchmark.extra_info.update(keypoints=len(det.detect(img)))
    _timed(benchmark, lambda: det.detect(img), lambda: mine.detect(frame))


# -- CPU: round-robin in one process -------------------------------------------------------------------------------

def interleaved(sizes=tuple(SIZES), contents=tuple(CONTENTS), threads=tuple(THREADS), nonmax=(True,), rounds=ROUNDS):
    """Median ms of ``FastDetector.detect`` (each CPU thread count) and OpenCV per frame, timed round-robin
    (:func:`relvis_warp.bench.harness.rounds`). Returns rows ``{size, content, nms, keypoints, impl, threads,
    ms}``."""
    rows = []
    for size in sizes:
        for content in contents:
            try:
                host = _frame(size, content)
            except pytest.skip.Exception:
                continue
            frame = wp.array(host, dtype=wp.uint8, device="cpu")
            for nms in nonmax:
                ref = _cv2_detector(nms)
                want = _opencv(host, nms)
                dets = {t: FastDetector(host.shape, THRESHOLD, nms, device="cpu", threads=t) for t in threads}
                contenders = {("relvis FastDetector", t): (lambda d=d, f=frame: d.detect(f)) for t, d in dets.items()}
                contenders[("cv2.FastFeatureDetector", 1)] = lambda ref=ref, h=host: ref.detect(h)

                def check(dets=dets, want=want):
                    for d in dets.values():
                        np.testing.assert_array_equal(d.to_numpy()[0], want)

                med = run_rounds(contenders, rounds, check=check)
                for (impl, t), s in med.items():
                    rows.append(dict(size=size, content=content, nms="nms" if nms else "no_nms", keypoints=len(want),
                                     impl=impl, threads=t, ms=s * 1e3))
    return rows


def test_interleaved_cpu():
    """The round-robin CPU comparison, short (5 rounds, suppression on); the figures go to the captured output."""
    print("\n" + rounds_table(interleaved(rounds=5), ("size", "content"), lambda r: "cv2" in r["impl"]))


if __name__ == "__main__":
    import argparse
    import json

    p = argparse.ArgumentParser(description="FAST-9: relvis (1 and 2 CPU threads) against OpenCV, round-robin")
    p.add_argument("--frames", default=",".join(SIZES))
    p.add_argument("--contents", default=",".join(CONTENTS))
    p.add_argument("--threads", default=",".join(map(str, THREADS)))
    p.add_argument("--no-nms", action="store_true", help="also without suppression")
    p.add_argument("--rounds", type=int, default=ROUNDS)
    p.add_argument("--json", default=None)
    a = p.parse_args()
    res = interleaved(tuple(a.frames.split(",")), tuple(a.contents.split(",")),
                      tuple(int(t) for t in a.threads.split(",")), (True, False) if a.no_nms else (True,), a.rounds)
    print(cpu_summary())
    print(rounds_table(res, ("size", "content", "nms"), lambda r: "cv2" in r["impl"]))
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(res, fh, indent=1)
