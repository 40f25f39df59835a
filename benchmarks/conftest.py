"""Benchmark fixtures: devices, sizes, the sync that every timed region ends with, CUDA-graph capture of a timed
call, and frames of the phone recording.

Sizes come from RELVIS_BENCH_SIZES (comma-separated element counts; default 1M and 16M four-vectors).
Compilation and warm-up happen before ``benchmark(...)``; each timed call ends with a device sync. What each kernel's
benchmark times (inputs, bytes, baselines) and the round-robin timing of the scripts' CPU comparisons live in the
package, ``relvis_warp.bench.specs`` and ``relvis_warp.bench.harness``; here only what pytest-benchmark needs.
"""

import os

import numpy as np
import pytest
import warp as wp

wp.config.log_level = wp.LOG_WARNING
wp.init()

DEVICES = os.environ.get("RELVIS_BENCH_DEVICES", "cpu" + (",cuda:0" if wp.is_cuda_available() else "")).split(",")
SIZES = [int(s) for s in os.environ.get("RELVIS_BENCH_SIZES", f"{1 << 20},{1 << 24}").split(",")]


def pytest_generate_tests(metafunc):
    if "bench_device" in metafunc.fixturenames:
        metafunc.parametrize("bench_device", DEVICES)
    if "n" in metafunc.fixturenames:
        metafunc.parametrize("n", SIZES, ids=[f"{s / (1 << 20):g}M" for s in SIZES])


def torch_or_skip(device):
    torch = pytest.importorskip("torch")
    if device.startswith("cuda") and not torch.cuda.is_available():
        pytest.skip("torch has no CUDA")
    return torch


def sync(device):
    wp.synchronize_device(device)


def graph_or_plain(device, fn):
    """A CUDA graph of ``fn`` on CUDA (launch overhead off the clock, as in a simulation loop), else ``fn``."""
    if not str(device).startswith("cuda"):
        return fn
    fn()  # compile and load modules outside the capture
    with wp.ScopedCapture(device=device) as cap:
        fn()
    graph = cap.graph

    def replay():
        # the closure holds fn, and so every array the graph's launches point at: a graph that outlives them
        # replays into freed memory (the illegal memory access once seen at 720p and above, where the freed
        # buffers were large enough to leave Warp's memory pool)
        wp.capture_launch(graph)
        return fn

    return replay


PHONE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "shared", "data", "phone-walk",
                     "video.mp4")


def real_frames(shape, count: int, skip: int = 30):
    """``count`` consecutive frames of the phone recording (../shared/data) resized to ``shape`` (H, W), uint8 BGR,
    or None without OpenCV or the recording."""
    try:
        import cv2
    except ImportError:
        return None
    if not os.path.exists(PHONE):
        return None
    cap = cv2.VideoCapture(PHONE)
    out = []
    try:
        for i in range(skip + count):
            ok, f = cap.read()
            if not ok:
                return None
            if i >= skip:
                out.append(np.ascontiguousarray(cv2.resize(f, (shape[1], shape[0]), interpolation=cv2.INTER_AREA)))
    finally:
        cap.release()
    return np.stack(out)
