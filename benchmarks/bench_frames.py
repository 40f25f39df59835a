"""Frame kernels at 720p, 1080p and 4K (uint8, 3 channels): superimpose step, sensor maps, the fused pass.

Each row records its minimal bytes (``extra_info["bytes"]``) so ``report.py`` gives GB/s and the share of
the same run's copy ceiling (a device copy of one frame). With n = H * W * C bytes per frame:

- superimpose step (sliding window, k = 4): read frame, previous frame, oldest difference, N (uint16); write
  N, the new difference and the previous frame: 9 n (``relvis_warp.bench.specs.bytes_superimpose``).
- sensor maps (M maps): read the frame, write M maps: (1 + M) n (``bytes_sensor_maps``).
- fused pass (k = 4, M = 3 maps written, image histogram, N-view histogram, green counts): 9 n + 3 n
  (``bytes_fused``).

Baselines are what a user would write instead, the ones ``relvis bench`` times (``relvis_warp.bench.specs``): on the
CPU the OpenCV composition of every output of the pass (``cv2_composition``), on CUDA the same in PyTorch
(``torch_composition``, without the green counts).
Sizes: RELVIS_BENCH_FRAMES (e.g. "720p,1080p"; default all three).
"""

import os

import numpy as np
import pytest
import warp as wp
from conftest import graph_or_plain, real_frames, sync, torch_or_skip

from relvis_warp import frames as F
from relvis_warp.bench.harness import rounds as run_rounds
from relvis_warp.bench.machine import cpu_summary
from relvis_warp.bench.report import rounds_table
from relvis_warp.bench.specs import (
    MAPS,
    K,
    bytes_fused,
    bytes_sensor_maps,
    bytes_superimpose,
    cv2_composition,
    torch_composition,
)

RES = {"720p": (720, 1280), "1080p": (1080, 1920), "4K": (2160, 3840)}
PICK = os.environ.get("RELVIS_BENCH_FRAMES", ",".join(RES)).split(",")


def pytest_generate_tests(metafunc):
    if "res" in metafunc.fixturenames:
        metafunc.parametrize("res", PICK)


@pytest.fixture
def frames(res):
    h, w = RES[res]
    rng = np.random.default_rng(0)
    base = rng.integers(0, 256, size=(h, w, 3), dtype=np.uint8)
    # a moving textured scene: shifted copies plus noise, so differences are neither zero nor uniform
    out = [np.roll(base, 3 * i, axis=1) // 2 + rng.integers(0, 64, size=(h, w, 3), dtype=np.uint8) for i in range(6)]
    return np.stack(out)


def _info(benchmark, kernel, res, device, impl, nbytes, n):
    benchmark.group = f"{kernel} {device} {res}"
    benchmark.extra_info.update(kernel=kernel, impl=impl, n=n, dtype="uint8", device=device, bytes=int(nbytes),
                                res=res)


def test_copy_ceiling(benchmark, bench_device, res, frames):
    src = wp.array(frames[0], dtype=wp.uint8, device=bench_device)
    dst = wp.empty_like(src)
    fn = graph_or_plain(bench_device, lambda: wp.copy(dst, src))
    fn()
    sync(bench_device)
    _info(benchmark, "copy", res, bench_device, "warp.copy", 2 * src.size, src.size)
    benchmark(lambda: (fn(), sync(bench_device)))


def test_superimpose_step(benchmark, bench_device, res, frames):
    s = F.Superimposer(frames.shape[1:], K, device=bench_device)
    dev = [wp.array(f, dtype=wp.uint8, device=bench_device) for f in frames]
    for f in dev:
        s.update(f)
    it = iter(range(1 << 62))
    fn = graph_or_plain(bench_device, lambda: s.update(dev[next(it) % len(dev)]))
    fn()
    sync(bench_device)
    n = frames[0].size
    _info(benchmark, "superimpose step", res, bench_device, "relvis", bytes_superimpose(*frames.shape[1:], K), n)
    benchmark(lambda: (fn(), sync(bench_device)))


@pytest.mark.parametrize("m", [3, 12])
def test_sensor_maps(benchmark, bench_device, res, frames, m):
    img = wp.array(frames[0], dtype=wp.uint8, device=bench_device)
    out = wp.empty((m,) + frames.shape[1:], dtype=wp.uint8, device=bench_device)
    lam = np.linspace(0.5, 200.0, m)
    F.sensor_map(img, lam, out=out)
    sync(bench_device)
    n = frames[0].size
    _info(benchmark, f"sensor maps x{m}", res, bench_device, "relvis", bytes_sensor_maps(*frames.shape[1:], m), n)
    benchmark(lambda: (F.sensor_map(img, lam, out=out), sync(bench_device)))


def _fused(bench_device, frames, write_maps=True):
    fp = F.FramePass(frames.shape[1:], K, n_maps=MAPS, write_maps=write_maps, device=bench_device)
    dev = [wp.array(f, dtype=wp.uint8, device=bench_device) for f in frames]
    smp = [wp.array(np.array([1.0 + i, 2.0 - 0.1 * i, 3.0]), dtype=wp.float64, device=bench_device) for i in range(6)]
    for f, s in zip(dev, smp, strict=True):
        fp.update(f, s)
    it = iter(range(1 << 62))

    def step():
        i = next(it) % len(dev)
        fp.update(dev[i], smp[i])

    return graph_or_plain(bench_device, step) if bench_device != "cpu" else step


def test_fused_pass(benchmark, bench_device, res, frames):
    fn = _fused(bench_device, frames)
    fn()
    sync(bench_device)
    n = frames[0].size
    _info(benchmark, "fused pass", res, bench_device, "relvis" + (" (graph)" if bench_device != "cpu" else ""),
          bytes_fused(*frames.shape[1:], K, MAPS), n)
    benchmark(lambda: (fn(), sync(bench_device)))


def test_fused_composition_cpu(benchmark, res, frames):
    """The same per-frame work as a user would compose it on the CPU (OpenCV + NumPy: :func:`_composition`)."""
    pytest.importorskip("cv2")
    step = _composition(frames, K, F.sensor_lut(np.array([1.0, 2.0, 3.0]), device="cpu"))
    step()
    n = frames[0].size
    _info(benchmark, "fused pass", res, "cpu", "cv2 + numpy composition", bytes_fused(*frames.shape[1:], K, MAPS), n)
    benchmark(step)


def test_fused_composition_torch(benchmark, bench_device, res, frames):
    """The same per-frame work in PyTorch on the GPU (what a user would write instead)."""
    if bench_device == "cpu":
        pytest.skip("the CPU baseline is the OpenCV composition")
    torch = torch_or_skip(bench_device)
    dev = [torch.from_numpy(f).cuda() for f in frames]
    luts = F.sensor_lut(np.array([1.0, 2.0, 3.0]), device=bench_device)
    comp = torch_composition(torch, frames.shape[1:], K, luts, dev[0].device)
    comp(dev[0])  # the first frame's difference is with itself
    it = iter(range(1, 1 << 62))

    def step():
        out = comp(dev[next(it) % len(dev)])
        torch.cuda.synchronize()
        return out

    step()
    n = frames[0].size
    _info(benchmark, "fused pass", res, bench_device, "torch composition", bytes_fused(*frames.shape[1:], K, MAPS), n)
    benchmark(step)


# -- CPU: the fused pass against the OpenCV + NumPy composition, interleaved ---------------------------------------
#
# The composition computes every output of the pass the way an OpenCV user would: a uint8 ring of differences
# (cv2.absdiff), N in uint16 (cv2.add / cv2.subtract), the saturating view (cv2.convertScaleAbs), the map images
# (cv2.LUT), the histograms of the frame and the view (cv2.calcHist per channel) and each map's strict-green count
# (cv2.split, cv2.compare, cv2.bitwise_and, cv2.countNonZero). Run ``python benchmarks/bench_frames.py``.

CONFIGS = {
    # name: (shape, k, maps, write the map images)
    "720p k4 m3": ((720, 1280, 3), 4, 3, True),
    "1080p k4 m3": ((1080, 1920, 3), 4, 3, True),
    "4K k4 m3": ((2160, 3840, 3), 4, 3, True),
    "run 960x1280 k2 m7": ((960, 1280, 3), 2, 7, False),
}


def _composition(frames, k, luts):
    """:func:`relvis_warp.bench.specs.cv2_composition` stepping through ``frames`` (frame 0 first, untimed)."""
    import cv2

    comp = cv2_composition(cv2, frames.shape[1:], k, luts)
    comp(frames[0])
    it = iter(range(1, 1 << 62))
    return lambda: comp(frames[next(it) % len(frames)])


def interleaved(configs=tuple(CONFIGS), threads=(1, 2), rounds=15, content="real"):
    """Median ms of :class:`relvis_warp.FramePass` (each CPU thread count) and the OpenCV composition per config,
    timed round-robin. Frames: the phone recording resized (``content="real"``, when present) or a synthetic moving
    texture. Returns rows ``{config, content, impl, threads, ms}``."""
    import cv2

    from relvis_warp import parallel

    saved = parallel.cpu_threads()
    rows = []
    try:
        for name in configs:
            shape, k, m, wm = CONFIGS[name]
            fr = real_frames(shape[:2], 6) if content == "real" else None
            kind = "real" if fr is not None else "synthetic"
            if fr is None:
                rng = np.random.default_rng(0)
                base = rng.integers(0, 256, size=shape, dtype=np.uint8)
                fr = np.stack([np.roll(base, 3 * i, axis=1) // 2 + rng.integers(0, 64, size=shape, dtype=np.uint8)
                               for i in range(6)])
            lam = np.linspace(0.5, 200.0, m)
            luts = F.sensor_lut(lam, device="cpu")
            dev = [wp.array(f, dtype=wp.uint8, device="cpu") for f in fr]
            smp = [wp.array(lam * (1.0 + 0.01 * i), dtype=wp.float64, device="cpu") for i in range(6)]
            contenders = {}
            for t in threads:
                parallel.set_cpu_threads(t)
                fp = F.FramePass(shape, k, n_maps=m, write_maps=wm, write_view=True, device="cpu")
                it = iter(range(1 << 62))

                def relvis(fp=fp, it=it, dev=dev, smp=smp):
                    i = next(it) % 6
                    fp.update(dev[i], smp[i])

                contenders[("relvis FramePass", t)] = relvis
            contenders[("cv2 + numpy composition", cv2.getNumThreads())] = _composition(fr, k, luts)
            med = run_rounds(contenders, rounds)
            for (impl, t), s in med.items():
                rows.append(dict(config=name, content=kind, impl=impl, threads=t, ms=s * 1e3))
    finally:
        parallel.set_cpu_threads(saved)
    return rows


def test_interleaved_cpu():
    """The interleaved CPU comparison, short (3 rounds, 720p only); the figures go to the captured output."""
    rows = interleaved(configs=("720p k4 m3",), rounds=3)
    print("\n" + rounds_table(rows, ("config",), lambda r: "cv2" in r["impl"]))


if __name__ == "__main__":
    import argparse
    import json

    p = argparse.ArgumentParser(description="the fused pass against the OpenCV composition, interleaved, CPU")
    p.add_argument("--configs", default=",".join(CONFIGS))
    p.add_argument("--threads", default="1,2")
    p.add_argument("--rounds", type=int, default=15)
    p.add_argument("--content", default="real", choices=["real", "synthetic"])
    p.add_argument("--json", default=None)
    a = p.parse_args()
    res = interleaved(tuple(a.configs.split(",")), tuple(int(t) for t in a.threads.split(",")), a.rounds, a.content)
    print(cpu_summary())
    print(rounds_table(res, ("config",), lambda r: "cv2" in r["impl"]))
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(res, fh, indent=1)
