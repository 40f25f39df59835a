"""``relvis bench``: the machine's ceilings and every kernel family in one run, against baselines.

One run measures, in order:

1. The ceilings: a device-to-device ``wp.copy`` of a buffer larger than the last-level cache (256 MiB on CUDA,
   64 MiB on the CPU; ``--quick``: 64 / 32 MiB); on CUDA the host-to-device upload from pinned and from pageable
   memory; on the CPU a host memory probe (``np.copyto`` single-threaded, and split over the CPU's threads).
2. Each kernel family at the chosen sizes: ``boost``, ``rotate4d`` (four-vectors), and on uint8 RGB frames the
   superimpose step (:meth:`Superimposer.update`, k = 4), ``histogram``, sensor maps (3 and 12 maps), the fused
   pass (:meth:`FramePass.update`, k = 4, 3 maps written) and FAST when ``relvis_warp.corners`` exists.
   Each row: median time and spread (IQR, min, max) over the repeats, the minimal bytes moved (``bytes_*`` below),
   GB/s, % of the same run's device-copy ceiling, and a baseline (NumPy / OpenCV on the CPU, PyTorch on CUDA
   when torch has CUDA, else NumPy / OpenCV on the host) with ratio = baseline time / relvis time (> 1: faster).
3. The per-frame host overhead of :meth:`FramePass.update` (kernel ``"fused pass host overhead"``): host time
   per frame of plain launches and of CUDA-graph replay (CUDA only; N/A rows on the CPU).

How it is timed: compilation and warm-up (one call per ring input, at least) happen before any timed region.
Inputs rotate through a ring of buffers sized so that the working set exceeds the last-level cache (4x the
cache, at most 16 inputs; each row records ``ring``, ``working_set_bytes`` and ``exceeds_cache``). On the CPU,
``time.perf_counter`` around each call (Warp CPU launches run synchronously, split in row bands over
:func:`relvis_warp.cpu_threads` threads). On CUDA, CUDA events
around one replay of a CUDA graph of B calls (B chosen so that a replay takes about 2 ms), divided by B; calls
that cannot be captured (``sensor_map`` builds its table per call; FAST's one-shot ``fast()``, used only when
``FastDetector`` is missing, reads its count back) and PyTorch baselines are timed with events around B plain calls
(host launch cost included when it exceeds the GPU's). ``--no-graph`` times plain calls everywhere.

API: :func:`run` (returns the rows), :func:`main` (the command: ``python -m relvis_warp.bench --quick``),
:func:`add_parser` (registers ``bench`` on the ``relvis`` CLI's sub-parsers), and the byte counts
:func:`bytes_copy`, :func:`bytes_upload`, :func:`bytes_boost`, :func:`bytes_rotate4d`, :func:`bytes_superimpose`,
:func:`bytes_histogram`, :func:`bytes_sensor_maps`, :func:`bytes_fused`, :func:`bytes_fast`.
"""

from __future__ import annotations

import argparse
import datetime
import glob
import json
import math
import os
import platform
import re
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import warp as wp

from ._arrays import init
from .parallel import cpu_threads

EXIT_OK, EXIT_BUG, EXIT_INPUT, EXIT_INTERRUPT = 0, 1, 2, 130

#: kernel families, in the order they run (``--kernels`` takes these names; "ceilings" always run first)
KERNELS = ("boost", "rotate4d", "superimpose", "histogram", "sensor_maps", "fused", "fast", "overhead")
_ALIASES = {"superimpose_step": "superimpose", "sensor_map": "sensor_maps", "maps": "sensor_maps",
            "fused_pass": "fused", "host_overhead": "overhead", "ceiling": "ceilings"}
VECTOR_KERNELS = ("boost", "rotate4d")
FRAMES = {"180p": (180, 320), "360p": (360, 640), "720p": (720, 1280), "1080p": (1080, 1920), "4k": (2160, 3840),
          "2160p": (2160, 3840)}
DEFAULT_VECTORS, QUICK_VECTORS = (1 << 20, 1 << 24), (1 << 16,)
DEFAULT_FRAMES, QUICK_FRAMES = ("720p", "1080p", "4K"), ("180p",)
K = 4  #: superimposition window of the frame benchmarks (k - 1 = 3 differences kept)
MAPS = 3  #: map axes of the fused pass (all written)
CHANNELS = 3
BETA = np.array([0.3, -0.2, 0.5])
ANGLES = (0.1, 0.2, 0.3, 0.05, 0.1, 0.15)
OVERHEAD_TINY = (16, 16)  #: a frame small enough that the per-frame fixed cost dominates

COLUMNS = (
    "kernel", "impl", "size", "n", "shape", "dtype", "device", "seconds", "spread", "seconds_min", "seconds_max",
    "repeats", "batch", "timing", "ring", "working_set_bytes", "exceeds_cache", "bytes", "gbps", "ceiling",
    "ceiling_gbps", "pct_of_ceiling", "baseline", "baseline_device", "baseline_threads", "baseline_timing",
    "baseline_seconds",
    "baseline_spread", "baseline_gbps", "ratio", "threads", "verified", "note",
    "card", "driver", "nvidia_driver", "cache_bytes", "cpu_count", "warp", "numpy", "opencv", "torch", "python",
    "commit", "commit_dirty", "date",
)


class BenchError(ValueError):
    """A bad option (unknown kernel or size, bad device): the command exits with 2 and one line on stderr."""


# ----------------------------------------------------------------------------------------------------------------
# minimal traffic per call (the docstrings of benchmarks/bench_lorentz.py and benchmarks/bench_frames.py)


def _itemsize(dtype) -> int:
    return np.dtype(dtype).itemsize


def bytes_copy(nbytes: int) -> int:
    """A device-to-device copy reads and writes the buffer: 2 * nbytes."""
    return 2 * int(nbytes)


def bytes_upload(nbytes: int) -> int:
    """A host-to-device upload moves the buffer once over the bus: nbytes."""
    return int(nbytes)


def bytes_boost(n: int, dtype=np.float32) -> int:
    """``boost`` of n four-vectors by one velocity: each vector read once and written once (32 B per float32
    vector, 64 B per float64); the broadcast velocity stays in cache."""
    return 2 * 4 * int(n) * _itemsize(dtype)


def bytes_rotate4d(n: int, dtype=np.float32) -> int:
    """``rotate4d`` of n four-vectors by one angle set: as :func:`bytes_boost`."""
    return bytes_boost(n, dtype)


def _acc_itemsize(k: int) -> int:
    from .frames import accumulator_dtype

    return accumulator_dtype(k).itemsize


def bytes_superimpose(h: int, w: int, c: int = CHANNELS, k: int = K) -> int:
    """One sliding-window step, n = h * w * c bytes per frame and an a-byte accumulator N (uint16 for k <= 258):
    read the frame, the previous frame, the oldest difference and N; write N, the new difference and the previous
    frame: (5 + 2 a) n, 9 n for k = 4."""
    if k < 2:
        raise ValueError(f"k: the window step moves data for k >= 2, got {k}")
    n = int(h) * int(w) * int(c)
    return (5 + 2 * _acc_itemsize(k)) * n


def bytes_histogram(h: int, w: int, c: int = CHANNELS) -> int:
    """A histogram reads the frame once, h * w * c bytes (the (c, 256) counts are noise)."""
    return int(h) * int(w) * int(c)


def bytes_sensor_maps(h: int, w: int, c: int = CHANNELS, m: int = MAPS) -> int:
    """m sensor maps: read the frame once, write m maps: (1 + m) n."""
    return (1 + int(m)) * int(h) * int(w) * int(c)


def bytes_fused(h: int, w: int, c: int = CHANNELS, k: int = K, maps_written: int = MAPS) -> int:
    """The fused pass: the window step plus the maps written (histograms, map histograms and green counts add
    nothing that leaves the chip): :func:`bytes_superimpose` + maps_written * n, 9 n + 3 n for k = 4, 3 maps."""
    return bytes_superimpose(h, w, c, k) + int(maps_written) * int(h) * int(w) * int(c)


def bytes_fast(h: int, w: int) -> int:
    """FAST on a grey frame: read it once, h * w bytes (the corners written are noise)."""
    return int(h) * int(w)


# ----------------------------------------------------------------------------------------------------------------
# the machine


def _read(path: str) -> str:
    with open(path) as f:
        return f.read()


def _cpu_model() -> str | None:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or None


def _cpu_count() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover (not Linux)
        return os.cpu_count() or 1


def _parse_cache_size(s: str) -> int | None:
    m = re.fullmatch(r"\s*(\d+)\s*([KMG]?)\s*", s, re.IGNORECASE)
    if not m:
        return None
    return int(m.group(1)) << {"": 0, "K": 10, "M": 20, "G": 30}[m.group(2).upper()]


def _cpu_cache_bytes() -> int | None:
    """The last-level data cache of cpu0 (sysfs), or None."""
    best = (0, None)
    for d in glob.glob("/sys/devices/system/cpu/cpu0/cache/index*"):
        try:
            level = int(_read(os.path.join(d, "level")))
            if _read(os.path.join(d, "type")).strip() == "Instruction":
                continue
            size = _parse_cache_size(_read(os.path.join(d, "size")))
        except (OSError, ValueError):
            continue
        if size and level > best[0]:
            best = (level, size)
    return best[1]


def _cuda_l2_bytes(ordinal: int) -> int | None:
    """CU_DEVICE_ATTRIBUTE_L2_CACHE_SIZE (38) from the driver Warp has initialised, or None."""
    try:
        import ctypes

        lib = ctypes.CDLL("libcuda.so.1")
        dev, val = ctypes.c_int(), ctypes.c_int()
        if lib.cuDeviceGet(ctypes.byref(dev), int(ordinal)) != 0:
            return None
        if lib.cuDeviceGetAttribute(ctypes.byref(val), 38, dev) != 0:
            return None
        return int(val.value) or None
    except Exception:
        return None


def _nvidia_driver() -> str | None:
    try:
        m = re.search(r"Kernel Module\s+(?:for\s+\S+\s+)?([\d.]+)", _read("/proc/driver/nvidia/version"))
        return m.group(1) if m else None
    except OSError:
        return None


def _commit() -> tuple[str | None, bool | None]:
    """HEAD of the checkout this package lives in, and whether the tree differs from it: modified tracked files or
    untracked files that git does not ignore (new code runs too). (None, None) without git."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    try:
        head = subprocess.run(["git", "-C", root, "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10)
        if head.returncode:
            return None, None
        st = subprocess.run(["git", "-C", root, "status", "--porcelain"], capture_output=True, text=True, timeout=10)
        return head.stdout.strip() or None, (bool(st.stdout.strip()) if st.returncode == 0 else None)
    except (OSError, subprocess.SubprocessError):
        return None, None


def blas_threads() -> int | None:
    """Threads NumPy's BLAS may use (what ``x @ M.T`` runs on): from threadpoolctl when installed, else from the
    OpenBLAS that NumPy's wheel bundles; None if neither tells."""
    try:
        from threadpoolctl import threadpool_info
    except ImportError:
        pass
    else:
        blas = [p["num_threads"] for p in threadpool_info() if p.get("user_api") == "blas"]
        return blas[0] if blas else None
    try:
        import ctypes

        libdir = os.path.join(os.path.dirname(np.__file__), os.pardir, "numpy.libs")
        for path in glob.glob(os.path.join(libdir, "*openblas*")):
            lib = ctypes.CDLL(path)
            for sym in ("scipy_openblas_get_num_threads64_", "scipy_openblas_get_num_threads",
                        "openblas_get_num_threads64_", "openblas_get_num_threads"):
                f = getattr(lib, sym, None)
                if f is not None:
                    f.restype = ctypes.c_int
                    return int(f())
    except Exception:
        return None
    return None


# ----------------------------------------------------------------------------------------------------------------
# options


def _parse_sizes(text: str | None, quick: bool) -> tuple[tuple[int, ...], tuple[tuple[str, int, int], ...]]:
    """``--sizes`` -> (vector counts, frames as (label, h, w)). A kind with no size given gets its defaults."""
    vectors: list[int] = []
    frames: list[tuple[str, int, int]] = []
    for tok in (t.strip() for t in (text or "").split(",")):
        if not tok:
            continue
        low = tok.lower()
        if low in FRAMES:
            h, w = FRAMES[low]
            frames.append(("4K" if low == "4k" else low, h, w))
            continue
        m = re.fullmatch(r"(\d+)x(\d+)", low)
        if m:
            w, h = int(m.group(1)), int(m.group(2))
            if w < 1 or h < 1:
                raise BenchError(f"--sizes: frame size {tok!r} must be at least 1x1")
            frames.append((f"{w}x{h}", h, w))
            continue
        m = re.fullmatch(r"(\d+)([kmg]?)", low)
        if m:
            n = int(m.group(1)) << {"": 0, "k": 10, "m": 20, "g": 30}[m.group(2)]
            if n < 1:
                raise BenchError(f"--sizes: vector count {tok!r} must be at least 1")
            vectors.append(n)
            continue
        raise BenchError(f"--sizes: cannot read {tok!r}; expected frame sizes ({', '.join(sorted(set(FRAMES)))}, or "
                         f"WIDTHxHEIGHT such as 640x360) or four-vector counts (1M, 16M, 65536)")
    if not vectors:
        vectors = list(QUICK_VECTORS if quick else DEFAULT_VECTORS)
    if not frames:
        frames = [(s if s == "4K" else s, *FRAMES[s.lower()]) for s in (QUICK_FRAMES if quick else DEFAULT_FRAMES)]
    return tuple(dict.fromkeys(vectors)), tuple(dict.fromkeys(frames))


def _parse_kernels(text: str | None) -> tuple[str, ...]:
    if not text:
        return KERNELS
    picked = []
    for tok in (t.strip().lower() for t in text.split(",")):
        if not tok:
            continue
        name = _ALIASES.get(tok, tok)
        if name == "ceilings":
            continue  # always measured
        if name not in KERNELS:
            raise BenchError(f"--kernels: unknown kernel {tok!r}; choose from ceilings, {', '.join(KERNELS)}")
        picked.append(name)
    return tuple(k for k in KERNELS if k in picked)


def _parse_dtypes(text: str | None) -> tuple[np.dtype, ...]:
    out = []
    for tok in (t.strip().lower() for t in (text or "float32").split(",")):
        if not tok:
            continue
        if tok not in ("float32", "float64", "f32", "f64"):
            raise BenchError(f"--dtype: expected float32 and/or float64, got {tok!r}")
        out.append(np.dtype(np.float32 if tok in ("float32", "f32") else np.float64))
    if not out:
        raise BenchError("--dtype: give float32, float64 or both")
    return tuple(dict.fromkeys(out))


def _options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--device", default=None, help='"cpu" or "cuda:0" (default: CUDA when present)')
    p.add_argument("--quick", action="store_true",
                   help="small sizes and 3 repeats: a smoke run that takes seconds (CI)")
    p.add_argument("--sizes", default=None,
                   help="comma-separated: frame sizes (720p, 1080p, 4K, 180p, 360p, WIDTHxHEIGHT) for the frame "
                        "kernels and four-vector counts (1M, 16M, 65536) for boost and rotate4d; a kind not named "
                        "keeps its defaults (720p,1080p,4K and 1M,16M; --quick: 180p and 64K)")
    p.add_argument("--repeats", type=int, default=None,
                   help="timed samples per measurement (default 10 on the CPU, 30 on CUDA; --quick: 3)")
    p.add_argument("--kernels", default=None, help=f"comma-separated subset of {','.join(KERNELS)} (default: all; "
                                                   "the ceilings always run)")
    p.add_argument("--dtype", default="float32", help="four-vector dtypes: float32, float64 or both (default float32)")
    p.add_argument("--json", default=None, metavar="PATH", help="also write JSON lines, one row per measurement")
    p.add_argument("--no-graph", action="store_true",
                   help="CUDA: time plain launches (events around B calls) instead of CUDA-graph replay")
    p.add_argument("--no-baseline", action="store_true", help="skip the NumPy / OpenCV / PyTorch baselines")


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register the ``bench`` sub-command (with its options) on the ``relvis`` CLI's sub-parsers; run it with
    :func:`main` (args)."""
    p = subparsers.add_parser("bench", help="measure the ceilings and every kernel family, with baselines",
                              description=__doc__.split("\n\n")[0])
    _options(p)
    return p


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="relvis bench", description=__doc__.split("\n\n")[0])
    _options(p)
    return p


# ----------------------------------------------------------------------------------------------------------------
# timing


def _stats(samples: list[float]) -> dict:
    a = np.asarray(samples, dtype=np.float64)
    q25, q50, q75 = np.percentile(a, [25, 50, 75])
    return {"seconds": float(q50), "spread": float(q75 - q25), "seconds_min": float(a.min()),
            "seconds_max": float(a.max()), "repeats": int(a.size)}


@dataclass
class _Ctx:
    device: object  # wp.context.Device
    quick: bool
    repeats: int
    warmup: int
    graphs: bool
    baselines: bool
    cache: int | None
    meta: dict
    emit: Callable[[dict], None]
    torch: object = None
    cv2: object = None
    ceiling_gbps: float | None = None
    ceiling: str | None = None
    frame_cache: dict = field(default_factory=dict)

    @property
    def cuda(self) -> bool:
        return bool(self.device.is_cuda)

    @property
    def name(self) -> str:
        return str(self.device)

    @property
    def max_batch(self) -> int:
        return 10 if self.quick else 50

    def sync(self):
        wp.synchronize_device(self.device)

    def ring_len(self, per_input: int) -> int:
        """Inputs to rotate through so that they alone exceed the cache 4 times over (at most 16; 4 with --quick)."""
        target = 4 * (self.cache or (64 << 20 if self.cuda else 32 << 20))
        return int(min(4 if self.quick else 16, max(1, math.ceil(target / max(per_input, 1)))))


def _events(ctx: _Ctx, fn: Callable[[], None], per: int) -> list[float]:
    """CUDA events on the device's Warp stream around ``fn`` (``per`` calls), ``ctx.repeats`` times: s per call."""
    stream = wp.get_stream(ctx.device)
    start, end = wp.Event(ctx.device, enable_timing=True), wp.Event(ctx.device, enable_timing=True)
    out = []
    for _ in range(ctx.repeats):
        stream.record_event(start)
        fn()
        stream.record_event(end)
        out.append(wp.get_event_elapsed_time(start, end) * 1e-3 / per)
    return out


def _batch(ctx: _Ctx, t1: float, ring: int) -> int:
    """Calls per timed sample on CUDA: about 2 ms of work (0.5 ms with --quick), at least one ring cycle."""
    target = 5e-4 if ctx.quick else 2e-3
    b = int(min(ctx.max_batch, max(1, math.ceil(target / max(t1, 1e-7)))))
    return max(b, ring)


def _time_steps(ctx: _Ctx, step: Callable[[int], None], ring: int, graph_ok: bool) -> tuple[list[float], int, str]:
    """Warm up (every ring input at least once), then time ``step(i)`` (input i % ring). Returns (seconds per
    call per sample, calls per sample, a short label of the method)."""
    for i in range(max(ring, ctx.warmup)):
        step(i)
    ctx.sync()
    j = [0]
    if not ctx.cuda:
        out = []
        for _ in range(ctx.repeats):
            i = j[0]
            t = time.perf_counter()
            step(i)
            wp.synchronize_device(ctx.device)
            out.append(time.perf_counter() - t)
            j[0] = i + 1
        return out, 1, "perf_counter"
    # one synchronised plain call sizes the batch
    t = time.perf_counter()
    step(0)
    ctx.sync()
    b = _batch(ctx, time.perf_counter() - t, ring)
    if graph_ok and ctx.graphs:
        with wp.ScopedCapture(device=ctx.device, force_module_load=False) as cap:
            for i in range(b):
                step(i)
        graph = cap.graph
        wp.capture_launch(graph)
        ctx.sync()
        out = _events(ctx, lambda: wp.capture_launch(graph), b)
        del graph
        return out, b, f"events, graph x{b}"

    def plain():
        for _ in range(b):
            step(j[0])
            j[0] += 1

    return _events(ctx, plain, b), b, f"events, {b} plain"


def _time_host(ctx: _Ctx, step: Callable[[int], object], ring: int) -> list[float]:
    """A host (NumPy / OpenCV) baseline: warm-up over the ring, then perf_counter around each call."""
    for i in range(max(ring, ctx.warmup)):
        step(i)
    out = []
    for r in range(ctx.repeats):
        t = time.perf_counter()
        step(r)
        out.append(time.perf_counter() - t)
    return out


def _time_torch(ctx: _Ctx, step: Callable[[int], object], ring: int) -> tuple[list[float], int]:
    """A PyTorch CUDA baseline: eager calls on torch's current stream, torch CUDA events around B calls."""
    torch = ctx.torch
    with torch.cuda.device(ctx.device.ordinal):
        for i in range(max(ring, ctx.warmup)):
            step(i)
        torch.cuda.synchronize()
        t = time.perf_counter()
        step(0)
        torch.cuda.synchronize()
        b = _batch(ctx, time.perf_counter() - t, ring)
        start, end = torch.cuda.Event(enable_timing=True), torch.cuda.Event(enable_timing=True)
        out, j = [], 0
        for _ in range(ctx.repeats):
            start.record()
            for _ in range(b):
                step(j)
                j += 1
            end.record()
            end.synchronize()
            out.append(start.elapsed_time(end) * 1e-3 / b)
    return out, b


# ----------------------------------------------------------------------------------------------------------------
# rows


def _row(ctx: _Ctx, **kw) -> dict:
    r = dict.fromkeys(COLUMNS)
    r.update(device=ctx.name, threads="CUDA" if ctx.cuda else f"{cpu_threads()} CPU threads (row bands)")
    r.update(kw)
    r.update(ctx.meta)
    if r["bytes"] and r["seconds"]:
        r["gbps"] = r["bytes"] / r["seconds"] / 1e9
        if r["ceiling_gbps"] is None and ctx.ceiling_gbps:
            r["ceiling"], r["ceiling_gbps"] = ctx.ceiling, ctx.ceiling_gbps
        if r["ceiling_gbps"]:
            r["pct_of_ceiling"] = 100.0 * r["gbps"] / r["ceiling_gbps"]
    if r["bytes"] and r["baseline_seconds"]:
        r["baseline_gbps"] = r["bytes"] / r["baseline_seconds"] / 1e9
    if r["baseline_seconds"] and r["seconds"]:
        r["ratio"] = r["baseline_seconds"] / r["seconds"]
    return r


@dataclass
class _Baseline:
    name: str
    step: Callable[[int], object]  # step(i): one call on ring input i % ring
    kind: str  # "host" or "torch"
    threads: str


@dataclass
class _Spec:
    kernel: str
    size: str
    n: int
    shape: tuple
    dtype: str
    nbytes: int
    step: Callable[[int], None]
    ring: int
    working_set: int
    graph_ok: bool = True
    baseline: _Baseline | None = None
    verify: Callable[[], None] | None = None
    note: str | None = None


def _measure(ctx: _Ctx, spec: _Spec) -> dict:
    samples, batch, timing = _time_steps(ctx, spec.step, spec.ring, spec.graph_ok)
    verified = None
    if spec.verify is not None:
        ctx.sync()
        spec.verify()  # raises on a mismatch
        verified = True
    base = {}
    if spec.baseline is not None:
        b = spec.baseline
        if b.kind == "torch":
            bs, bb = _time_torch(ctx, b.step, spec.ring)
            bdev, btime = ctx.name, f"torch events, {bb} eager calls"
        else:
            bs, bdev, btime = _time_host(ctx, b.step, spec.ring), "cpu", "perf_counter"
        st = _stats(bs)
        base = {"baseline": b.name, "baseline_device": bdev, "baseline_threads": b.threads, "baseline_timing": btime,
                "baseline_seconds": st["seconds"], "baseline_spread": st["spread"]}
    exceeds = None if ctx.cache is None else bool(spec.working_set > ctx.cache)
    return _row(ctx, kernel=spec.kernel, impl="relvis", size=spec.size, n=spec.n, shape=list(spec.shape),
                dtype=spec.dtype, **_stats(samples), batch=batch, timing=timing, ring=spec.ring,
                working_set_bytes=spec.working_set, exceeds_cache=exceeds, bytes=spec.nbytes, verified=verified,
                note=spec.note, **base)


def _mib(n: int) -> str:
    return f"{n / (1 << 20):g} MiB"


def _vec_label(n: int) -> str:
    for shift, suffix in ((30, "G"), (20, "M"), (10, "K")):
        if n >= 1 << shift and n % (1 << shift) == 0:
            return f"{n >> shift}{suffix}"
    return str(n)


# ----------------------------------------------------------------------------------------------------------------
# ceilings


def _ceilings(ctx: _Ctx) -> None:
    dev = ctx.device
    d2d = (64 << 20 if ctx.quick else 256 << 20) if ctx.cuda else (32 << 20 if ctx.quick else 64 << 20)
    src = wp.zeros(d2d, dtype=wp.uint8, device=dev)
    dst = wp.zeros(d2d, dtype=wp.uint8, device=dev)
    name = f"d2d copy {_mib(d2d)} (wp.copy)"
    copies = 5 if ctx.quick else 10
    for _ in range(ctx.warmup):
        wp.copy(dst, src)
    ctx.sync()
    if ctx.cuda:

        def run():
            for _ in range(copies):
                wp.copy(dst, src)

        samples, batch, timing = _events(ctx, run, copies), copies, f"events, {copies} plain"
        threads = "CUDA"
    else:
        samples, batch, timing = _time_host(ctx, lambda i: wp.copy(dst, src), 1), 1, "perf_counter"
        threads = "single-threaded (memcpy)"
    st = _stats(samples)
    ctx.ceiling, ctx.ceiling_gbps = name, bytes_copy(d2d) / st["seconds"] / 1e9
    ctx.emit(_row(ctx, kernel="ceiling: d2d copy", impl="wp.copy", size=_mib(d2d), n=d2d, shape=[d2d], dtype="uint8",
                  **st, batch=batch, timing=timing, ring=1, working_set_bytes=2 * d2d,
                  exceeds_cache=None if ctx.cache is None else 2 * d2d > ctx.cache, bytes=bytes_copy(d2d),
                  threads=threads, note="the ceiling that pct_of_ceiling compares with"))
    src = dst = None  # free the buffers before the uploads

    if ctx.cuda:
        h2d = 16 << 20 if ctx.quick else 64 << 20
        devbuf = wp.empty(h2d, dtype=wp.uint8, device=dev)
        for pinned in (True, False):
            host = wp.zeros(h2d, dtype=wp.uint8, device="cpu", pinned=pinned)  # zeros: the pages are touched
            wp.copy(devbuf, host)
            ctx.sync()

            def up(i, host=host):
                wp.copy(devbuf, host)
                wp.synchronize_device(dev)

            st = _stats(_time_host(ctx, up, 1))
            kind = "pinned" if pinned else "pageable"
            ctx.emit(_row(ctx, kernel=f"ceiling: h2d {kind}", impl="wp.copy", size=_mib(h2d), n=h2d, shape=[h2d],
                          dtype="uint8", **st, batch=1, timing="perf_counter + sync", ring=1, working_set_bytes=h2d,
                          bytes=bytes_upload(h2d), threads="CUDA copy engine",
                          note=f"host-to-device upload from {kind} memory, synchronised"))
            del host
        del devbuf
        return

    # the CPU's memory bandwidth as NumPy sees it: one thread, and split over every CPU this process may use
    a = np.zeros(d2d, np.uint8)
    b = np.ones(d2d, np.uint8)
    nt = _cpu_count()
    for threads in sorted({1, nt}):
        if threads == 1:
            def cp(i):
                np.copyto(b, a)

            label = "single-threaded"
            ex = None
        else:
            from concurrent.futures import ThreadPoolExecutor

            ex = ThreadPoolExecutor(threads)
            edges = [d2d * t // threads for t in range(threads + 1)]
            parts = [slice(lo, hi) for lo, hi in zip(edges[:-1], edges[1:], strict=True)]

            def cp(i, ex=ex, parts=parts):
                list(ex.map(lambda s: np.copyto(b[s], a[s]), parts))

            label = f"multi-threaded ({threads} threads, np.copyto releases the GIL)"
        st = _stats(_time_host(ctx, cp, 1))
        if ex is not None:
            ex.shutdown()
        ctx.emit(_row(ctx, kernel="ceiling: host memory", impl=f"np.copyto x{threads}", size=_mib(d2d), n=d2d,
                      shape=[d2d], dtype="uint8", **st, batch=1, timing="perf_counter", ring=1,
                      working_set_bytes=2 * d2d, exceeds_cache=None if ctx.cache is None else 2 * d2d > ctx.cache,
                      bytes=bytes_copy(d2d), threads=label,
                      note="a memory-bandwidth probe"))


# ----------------------------------------------------------------------------------------------------------------
# four-vector kernels


def _np_boost_matrix(beta):
    b2 = beta @ beta
    g = 1 / np.sqrt(1 - b2)
    m = np.eye(4)
    m[0, 0] = g
    m[0, 1:] = m[1:, 0] = -g * beta
    m[1:, 1:] += g * g / (1 + g) * np.outer(beta, beta)
    return m


def _torch_boost(torch, x, beta, out):
    """The kernel's formula written elementwise in PyTorch (what a user would write)."""
    b2 = (beta * beta).sum()
    g = 1 / torch.sqrt((1 - b2.sqrt()) * (1 + b2.sqrt()))
    zeta, s = x[:, :1], x[:, 1:]
    bx = s @ beta[:, None]
    k = g * g / (1 + g) * bx - g * zeta
    torch.cat([g * (zeta - bx), s + k * beta], dim=1, out=out)


def _vector_spec(ctx: _Ctx, kernel: str, n: int, dt: np.dtype) -> _Spec:
    from .lorentz import boost
    from .rotation import rotate4d, rotation4d

    dev = ctx.device
    wdt = wp.float32 if dt == np.float32 else wp.float64
    per = 4 * n * dt.itemsize
    ring = ctx.ring_len(per)
    x0 = np.random.default_rng(0).standard_normal((n, 4), dtype=np.float32).astype(dt, copy=False)
    xs = [wp.array(x0, dtype=wdt, device=dev)]
    for _ in range(ring - 1):
        xs.append(wp.clone(xs[0]))
    out = wp.empty_like(xs[0])
    if kernel == "boost":
        beta = wp.array(BETA.astype(dt), dtype=wdt, device=dev)
        M = _np_boost_matrix(BETA)

        def step(i):
            boost(xs[i % ring], beta, out=out, check=False)
    else:
        # device scalars: a Python float would be uploaded per call, which a CUDA graph cannot hold
        ang = [wp.array(np.array([a], dt), dtype=wdt, device=dev) for a in ANGLES]
        M = np.asarray(rotation4d(*ANGLES, device="cpu"))

        def step(i):
            rotate4d(xs[i % ring], *ang, out=out)

    def verify():
        k = min(n, 1000)
        ref = x0[:k].astype(np.float64) @ M.T
        got = out.numpy()[:k]
        if not np.allclose(got, ref, rtol=1e-4, atol=1e-4):
            raise RuntimeError(f"{kernel}: result differs from NumPy x @ M.T (max |diff| "
                               f"{np.abs(got - ref).max():.3g})")

    baseline = None
    if ctx.baselines:
        if ctx.cuda and ctx.torch is not None:
            torch = ctx.torch
            tx = [wp.to_torch(a) for a in xs]
            tout = wp.to_torch(out).clone()
            if kernel == "boost":
                tb = torch.tensor(BETA, dtype=tx[0].dtype, device=tx[0].device)

                def bstep(i):
                    _torch_boost(torch, tx[i % ring], tb, tout)

                bname = "torch elementwise"
            else:
                tR = torch.tensor(M, dtype=tx[0].dtype, device=tx[0].device)

                def bstep(i):
                    torch.matmul(tx[i % ring], tR.T, out=tout)

                bname = "torch x @ R.T"
            baseline = _Baseline(bname, bstep, "torch", "CUDA")
        else:
            hx = [a.numpy() if not ctx.cuda else x0.copy() for a in xs]  # CPU: views of the same buffers
            hout = np.empty_like(x0)
            Mt = M.astype(dt).T
            bt = blas_threads()

            def bstep(i):
                np.matmul(hx[i % ring], Mt, out=hout)

            baseline = _Baseline("numpy x @ M.T", bstep, "host",
                                 f"OpenBLAS, up to {bt} threads" if bt else "BLAS (threads not known)")
    return _Spec(kernel, _vec_label(n), n, (n, 4), dt.name, bytes_boost(n, dt), step, ring,
                 ring * per + per, baseline=baseline, verify=verify)


# ----------------------------------------------------------------------------------------------------------------
# frame kernels


def _host_frames(ctx: _Ctx, h: int, w: int, count: int) -> list[np.ndarray]:
    """A moving textured scene: shifted copies of a random frame plus shifted noise (cached per size)."""
    key = (h, w)
    have = ctx.frame_cache.get(key, [])
    if len(have) < count:
        rng = np.random.default_rng(0)
        base = rng.integers(0, 256, size=(h, w, CHANNELS), dtype=np.uint8)
        noise = rng.integers(0, 64, size=(h, w, CHANNELS), dtype=np.uint8)
        have = [np.roll(base, 3 * i, axis=1) // 2 + np.roll(noise, 7 * i, axis=0) for i in range(count)]
        ctx.frame_cache[key] = have
    return have[:count]


def _device_frames(ctx: _Ctx, h: int, w: int) -> tuple[list, list[np.ndarray], int]:
    """A ring of device frames (at least 2: the window kernels need differing frames) and their host copies."""
    ring = max(2, ctx.ring_len(h * w * CHANNELS))
    host = _host_frames(ctx, h, w, ring)
    return [wp.array(f, dtype=wp.uint8, device=ctx.device) for f in host], host, ring


def _host_views(ctx: _Ctx, dev_frames, host_frames):
    """NumPy views of the device frames on the CPU (the same buffers), or the host frames on CUDA."""
    return [f.numpy() for f in dev_frames] if not ctx.cuda else host_frames


def _cv2_window(cv2, shape, k):
    """The sliding window as a user composes it with OpenCV: absdiff, widen, subtract the oldest, add."""
    ring = [np.zeros(shape, np.uint16) for _ in range(k - 1)]
    acc = np.zeros(shape, np.uint16)
    d8 = np.empty(shape, np.uint8)
    state = {"i": 0, "prev": None, "d16": np.zeros(shape, np.uint16)}

    def step(cur):
        prev = state["prev"] if state["prev"] is not None else cur
        cv2.absdiff(cur, prev, dst=d8)
        d16 = state["d16"]
        np.copyto(d16, d8)
        slot = state["i"] % (k - 1)
        cv2.subtract(acc, ring[slot], dst=acc)
        cv2.add(acc, d16, dst=acc)
        ring[slot], state["d16"] = d16, ring[slot]
        state["prev"] = cur
        state["i"] += 1
        return acc

    return step


def _torch_window(torch, shape, k, device):
    ring = torch.zeros((k - 1, *shape), dtype=torch.int16, device=device)
    acc = torch.zeros(shape, dtype=torch.int32, device=device)
    state = {"i": 0, "prev": None}

    def step(cur):
        prev = state["prev"] if state["prev"] is not None else cur
        d = (cur.to(torch.int16) - prev.to(torch.int16)).abs()
        slot = state["i"] % (k - 1)
        acc.sub_(ring[slot]).add_(d)
        ring[slot] = d
        state["prev"] = cur
        state["i"] += 1
        return acc

    return step


def _cv2_threads(cv2) -> str:
    return f"OpenCV, {cv2.getNumThreads()} threads"


def _superimpose_spec(ctx: _Ctx, label: str, h: int, w: int) -> _Spec:
    from .frames import Superimposer

    shape = (h, w, CHANNELS)
    n = h * w * CHANNELS
    s = Superimposer(shape, K, device=ctx.device)
    state = n * (K - 1) + n + n * s.dtype.itemsize
    frames, host, ring = _device_frames(ctx, h, w)

    def step(i):
        s.update(frames[i % ring])

    baseline = None
    if ctx.baselines:
        if ctx.cuda and ctx.torch is not None:
            tf = [wp.to_torch(f) for f in frames]
            win = _torch_window(ctx.torch, shape, K, tf[0].device)
            baseline = _Baseline("torch abs diff + sub_/add_", lambda i: win(tf[i % ring]), "torch", "CUDA")
        else:
            hv = _host_views(ctx, frames, host)
            win = _cv2_window(ctx.cv2, shape, K)
            baseline = _Baseline("cv2.absdiff + subtract + add", lambda i: win(hv[i % ring]), "host",
                                 _cv2_threads(ctx.cv2))
    return _Spec("superimpose step", label, n, shape, "uint8", bytes_superimpose(h, w, CHANNELS, K), step, ring,
                 ring * n + state, baseline=baseline, note=f"Superimposer.update, k = {K}")


def _histogram_spec(ctx: _Ctx, label: str, h: int, w: int) -> _Spec:
    from .histograms import histogram

    shape = (h, w, CHANNELS)
    n = h * w * CHANNELS
    frames, host, ring = _device_frames(ctx, h, w)
    out = wp.zeros((CHANNELS, 256), dtype=wp.int64, device=ctx.device)

    def step(i):
        histogram(frames[i % ring], out=out)

    def verify():  # a fresh call: a replayed graph's last input is not this one's business
        step(0)
        ctx.sync()
        ref = np.stack([np.bincount(host[0][..., c].ravel(), minlength=256) for c in range(CHANNELS)])
        if not np.array_equal(out.numpy(), ref):
            raise RuntimeError("histogram: counts differ from np.bincount")

    baseline = None
    if ctx.baselines:
        if ctx.cuda and ctx.torch is not None:
            torch = ctx.torch
            tf = [wp.to_torch(f) for f in frames]
            offs = torch.arange(CHANNELS, dtype=torch.int32, device=tf[0].device) * 256

            def bstep(i):
                img = tf[i % ring]
                return torch.bincount((img.view(-1, CHANNELS).to(torch.int32) + offs).view(-1),
                                      minlength=CHANNELS * 256)

            baseline = _Baseline("torch.bincount (channel offsets)", bstep, "torch", "CUDA")
        else:
            cv2 = ctx.cv2
            hv = _host_views(ctx, frames, host)

            def bstep(i):
                img = hv[i % ring]
                return [cv2.calcHist([img], [c], None, [256], [0, 256]) for c in range(CHANNELS)]

            baseline = _Baseline(f"cv2.calcHist x{CHANNELS}", bstep, "host", _cv2_threads(cv2))
    return _Spec("histogram", label, n, shape, "uint8", bytes_histogram(h, w, CHANNELS), step, ring, ring * n,
                 baseline=baseline, verify=verify)


def _sensor_spec(ctx: _Ctx, label: str, h: int, w: int, m: int) -> _Spec:
    from .frames import sensor_lut, sensor_map

    shape = (h, w, CHANNELS)
    n = h * w * CHANNELS
    frames, host, ring = _device_frames(ctx, h, w)
    out = wp.empty((m, *shape), dtype=wp.uint8, device=ctx.device)
    lam = np.linspace(0.5, 200.0, m)
    luts = sensor_lut(lam, device="cpu").numpy().copy()

    def step(i):
        sensor_map(frames[i % ring], lam, out=out)

    def verify():
        sensor_map(frames[0], lam, out=out)
        ctx.sync()
        got = out.numpy()
        for j in (0, m - 1):
            if not np.array_equal(got[j], luts[j][host[0]]):
                raise RuntimeError(f"sensor maps: map {j} differs from the table lookup")

    baseline = None
    if ctx.baselines:
        if ctx.cuda and ctx.torch is not None:
            torch = ctx.torch
            tf = [wp.to_torch(f) for f in frames]
            tl = torch.from_numpy(luts).to(tf[0].device)

            def bstep(i):
                return tl[:, tf[i % ring].to(torch.int64)]

            baseline = _Baseline(f"torch table gather x{m}", bstep, "torch", "CUDA")
        else:
            cv2 = ctx.cv2
            hv = _host_views(ctx, frames, host)
            hout = np.empty((m, *shape), np.uint8)

            def bstep(i):
                img = hv[i % ring]
                for j in range(m):
                    cv2.LUT(img, luts[j], dst=hout[j])

            baseline = _Baseline(f"cv2.LUT x{m}", bstep, "host", _cv2_threads(cv2))
    return _Spec(f"sensor maps x{m}", label, n, shape, "uint8", bytes_sensor_maps(h, w, CHANNELS, m), step, ring,
                 ring * n + m * n, graph_ok=False, baseline=baseline, verify=verify,
                 note="sensor_map() builds its table per call (not graph-capturable): plain calls")


def _fused_setup(ctx: _Ctx, h: int, w: int, ring: int | None = None):
    from .frames import FramePass

    shape = (h, w, CHANNELS)
    fp = FramePass(shape, K, n_maps=MAPS, write_maps=True, device=ctx.device)
    n = h * w * CHANNELS
    state = n * (K - 1) + n + n * fp.dtype.itemsize + MAPS * n
    if ring is None:
        frames, host, ring = _device_frames(ctx, h, w)
    else:
        host = _host_frames(ctx, h, w, ring)
        frames = [wp.array(f, dtype=wp.uint8, device=ctx.device) for f in host]
    smp = [wp.array(np.array([1.0 + i, 2.0 - 0.1 * i, 3.0]), dtype=wp.float64, device=ctx.device)
           for i in range(ring)]

    def step(i):
        fp.update(frames[i % ring], smp[i % ring])

    return fp, frames, host, ring, state, step


def _cv2_fused(cv2, shape, luts):
    win = _cv2_window(cv2, shape, K)
    view = np.empty(shape, np.uint8)
    clip = np.empty(shape, np.uint16)
    maps = np.empty((len(luts), *shape), np.uint8)
    c = shape[2]

    def step(cur):
        acc = win(cur)
        np.minimum(acc, 255, out=clip)
        np.copyto(view, clip, casting="unsafe")
        hists = [cv2.calcHist([cur], [ch], None, [256], [0, 256]) for ch in range(c)]
        hists += [cv2.calcHist([view], [ch], None, [256], [0, 256]) for ch in range(c)]
        for j, lut in enumerate(luts):
            cv2.LUT(cur, lut, dst=maps[j])
        return hists

    return step


def _torch_fused(torch, shape, luts, device):
    win = _torch_window(torch, shape, K, device)
    c = shape[2]
    offs = torch.arange(c, device=device) * 256
    tl = torch.from_numpy(luts).to(device)

    def step(cur):
        acc = win(cur)
        view = acc.clamp(max=255)
        hist = torch.bincount((cur.to(torch.int64) + offs).reshape(-1), minlength=256 * c)
        hist_n = torch.bincount((view.to(torch.int64) + offs).reshape(-1), minlength=256 * c)
        maps = tl[:, cur.to(torch.int64)]
        return hist, hist_n, maps

    return step


def _fused_spec(ctx: _Ctx, label: str, h: int, w: int) -> _Spec:
    from .frames import sensor_lut

    fp, frames, host, ring, state, step = _fused_setup(ctx, h, w)
    shape = fp.shape
    n = fp.n
    luts = sensor_lut(np.array([1.0, 2.0, 3.0]), device="cpu").numpy().copy()
    baseline = None
    if ctx.baselines:
        if ctx.cuda and ctx.torch is not None:
            tf = [wp.to_torch(f) for f in frames]
            fused = _torch_fused(ctx.torch, shape, luts, tf[0].device)
            baseline = _Baseline("torch composition", lambda i: fused(tf[i % ring]), "torch", "CUDA")
        else:
            hv = _host_views(ctx, frames, host)
            fused = _cv2_fused(ctx.cv2, shape, luts)
            baseline = _Baseline("cv2 composition (no green counts)", lambda i: fused(hv[i % ring]), "host",
                                 _cv2_threads(ctx.cv2))
    return _Spec("fused pass", label, n, shape, "uint8", bytes_fused(h, w, CHANNELS, K, MAPS), step, ring,
                 ring * n + state, baseline=baseline,
                 note=f"FramePass.update, k = {K}, {MAPS} maps written, histograms, green counts; the baseline: "
                      "window, 2 x calcHist x3, 3 LUT maps")


FAST_THRESHOLD = 20


def _fast_usable(mod) -> bool:
    return mod is not None and (callable(getattr(mod, "FastDetector", None)) or callable(getattr(mod, "fast", None)))


def _fast_spec(ctx: _Ctx, mod, label: str, h: int, w: int) -> _Spec:
    """FAST-9 (threshold 20, suppression on) of a grey frame: ``FastDetector.detect`` (launches only, graph-safe)
    when the module has it, else the one-shot ``fast()`` (allocates and reads the count back: plain calls)."""
    cv2 = ctx.cv2
    ring = max(1, ctx.ring_len(h * w))
    # smoothed noise ("texture" of benchmarks/bench_fast.py): dense corners, a few % of pixels kept
    grey = [cv2.GaussianBlur(np.ascontiguousarray(f[..., 1]), (7, 7), 1.5) for f in _host_frames(ctx, h, w, ring)]
    dg = [wp.array(g, dtype=wp.uint8, device=ctx.device) for g in grey]
    det_cls = getattr(mod, "FastDetector", None)
    if callable(det_cls):
        det = det_cls((h, w), FAST_THRESHOLD, True, device=ctx.device)

        def step(i):
            det.detect(dg[i % ring])

        def found():
            det.detect(dg[0])
            return det.counts()[1]

        graph_ok, how = True, "FastDetector.detect"
    else:
        last = {}

        def step(i):
            last["found"] = mod.fast(dg[i % ring], FAST_THRESHOLD, True)[1]

        def found():
            step(0)
            return last["found"]

        graph_ok, how = False, "fast() (syncs per call)"
    ref = cv2.FastFeatureDetector_create(FAST_THRESHOLD, True, cv2.FAST_FEATURE_DETECTOR_TYPE_9_16)

    def verify():
        got, want = int(found()), len(ref.detect(grey[0]))
        if got != want:
            raise RuntimeError(f"fast: {got} corners, cv2.FastFeatureDetector finds {want}")

    baseline = None
    if ctx.baselines:
        baseline = _Baseline("cv2.FastFeatureDetector", lambda i: ref.detect(grey[i % ring]), "host",
                             "OpenCV (its FAST runs on one thread)")
    return _Spec("fast", label, h * w, (h, w), "uint8", bytes_fast(h, w), step, ring, ring * h * w * 2,
                 graph_ok=graph_ok, baseline=baseline, verify=verify,
                 note=f"relvis_warp.fast {how}, threshold {FAST_THRESHOLD}, suppression on, grey (H, W)")


# ----------------------------------------------------------------------------------------------------------------
# per-frame host overhead


def _stream_overhead(ctx: _Ctx, label: str, frames, b: int, host_time, common: dict) -> None:
    """Host time per frame of ``FrameStream.step`` (the pipeline's device stage: fused pass, N_k view, history;
    one CUDA-graph replay per frame on CUDA unless --no-graph), device frames in, a flush every 32 frames."""
    from .stream import FrameStream

    st = FrameStream(tuple(frames[0].shape), K, n_maps=MAPS, batch=32, graph=ctx.graphs, device=ctx.device)
    smp = np.array([1.0, 2.0, 3.0])

    def step(i):
        if st.pending == st.batch:
            st.flush()
        st.step(frames[i % len(frames)], smp)

    for i in range(2 * len(frames) + 2):
        step(i)
    ctx.sync()
    how = "graph replay" if ctx.cuda and ctx.graphs else "plain launches"
    ctx.emit(_row(ctx, **{**common, "kernel": "stream step host overhead"}, impl=how,
                  **_stats(host_time(step)), timing=f"perf_counter / {b} steps",
                  note="host time per frame to issue FrameStream.step (fused pass + history row; no sync inside "
                       "the loop)" if ctx.cuda else "CPU launches run synchronously: includes the kernels' work"))


def _overhead(ctx: _Ctx, label: str, h: int, w: int) -> None:
    fp, frames, host, ring, state, step = _fused_setup(ctx, h, w, ring=2)
    for i in range(max(2 * ring, ctx.warmup)):
        step(i)
    ctx.sync()
    b = ctx.max_batch
    if not ctx.cuda:  # a CPU call is the whole pass: about 20 ms of calls per sample
        t = time.perf_counter()
        step(0)
        b = int(min(b, max(1, math.ceil(0.02 / max(time.perf_counter() - t, 1e-7)))))
    common = dict(kernel="fused pass host overhead", size=label, n=fp.n, shape=list(fp.shape), dtype="uint8",
                  batch=b, ring=ring, working_set_bytes=ring * fp.n + state, threads="host (Python)")

    def host_time(call):
        out = []
        for _ in range(ctx.repeats):
            ctx.sync()
            t = time.perf_counter()
            for i in range(b):
                call(i)
            out.append((time.perf_counter() - t) / b)
            ctx.sync()
        return out

    note = ("host time per frame to issue FramePass.update (no sync inside the loop)" if ctx.cuda else
            "CPU launches run synchronously: host time per frame includes the kernels' work")
    per = f"perf_counter / {b} call" + ("s" if b > 1 else "")
    ctx.emit(_row(ctx, impl="plain launches", **_stats(host_time(step)), timing=per, note=note, **common))
    _stream_overhead(ctx, label, frames, b, host_time, common)
    if not ctx.cuda:
        ctx.emit(_row(ctx, impl="graph replay", timing="N/A", note="N/A: CUDA graphs need a CUDA device", **common))
        return
    if not ctx.graphs:
        ctx.emit(_row(ctx, impl="graph replay", timing="N/A", note="N/A: --no-graph", **common))
        return
    with wp.ScopedCapture(device=ctx.device, force_module_load=False) as cap:
        step(0)
    graph = cap.graph
    wp.capture_launch(graph)
    ctx.sync()
    ctx.emit(_row(ctx, impl="graph replay", **_stats(host_time(lambda i: wp.capture_launch(graph))),
                  timing=f"perf_counter / {b} replays", note="host time per frame of wp.capture_launch of one "
                                                             "captured FramePass.update", **common))


# ----------------------------------------------------------------------------------------------------------------
# output


_TABLE = (("kernel", 26, "<"), ("impl", 15, "<"), ("size", 10, "<"), ("dtype", 7, "<"), ("median ms", 10, ">"),
          ("IQR ms", 9, ">"), ("GB/s", 8, ">"), ("% ceil", 6, ">"), ("baseline", 34, "<"), ("base ms", 10, ">"),
          ("ratio", 8, ">"), ("timing", 0, "<"))


def _cell(v, width, align):
    s = str(v)
    if width and len(s) > width:
        s = s[: width - 1] + "~"
    return f"{s:{align}{width}}" if width else s


def _ms(v):
    return "N/A" if v is None else f"{v * 1e3:.4g}"


def _fmt(r: dict) -> str:
    vals = (r["kernel"], r["impl"], r["size"], r["dtype"], _ms(r["seconds"]),
            "" if r["spread"] is None else _ms(r["spread"]),
            "" if r["gbps"] is None else f"{r['gbps']:.1f}",
            "" if r["pct_of_ceiling"] is None else f"{r['pct_of_ceiling']:.0f}",
            r["baseline"] or "", "" if r["baseline_seconds"] is None else _ms(r["baseline_seconds"]),
            "" if r["ratio"] is None else f"{r['ratio']:.2f}x", r["timing"] or "")
    return "  ".join(_cell(v, w, a) for v, (_, w, a) in zip(vals, _TABLE, strict=True)).rstrip()


def table_header() -> str:
    """The column names of the table rows :func:`format_row` prints, fixed width."""
    return "  ".join(_cell(h, w, a) for h, w, a in _TABLE).rstrip()


def format_row(row: dict) -> str:
    """One row of the stdout table (fixed-width columns; the last, timing, runs on)."""
    return _fmt(row)


def _meta(device, used_torch, cv2) -> dict:
    commit, dirty = _commit()
    cuda = device.is_cuda
    drv = wp.get_cuda_driver_version() if cuda else None
    if isinstance(drv, int):  # 12080 -> (12, 8)
        drv = (drv // 1000, drv % 1000 // 10)
    return {"card": device.name if cuda else _cpu_model(), "driver": f"{drv[0]}.{drv[1]}" if drv else None,
            "nvidia_driver": _nvidia_driver() if cuda else None,
            "cache_bytes": _cuda_l2_bytes(device.ordinal) if cuda else _cpu_cache_bytes(), "cpu_count": _cpu_count(),
            "warp": wp.config.version, "numpy": np.__version__, "opencv": getattr(cv2, "__version__", None),
            "torch": getattr(used_torch, "__version__", None), "python": platform.python_version(), "commit": commit,
            "commit_dirty": dirty,
            "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")}


# ----------------------------------------------------------------------------------------------------------------
# the run


class Rows(list):
    """The rows of a run (dicts with every name in :data:`COLUMNS`), in the order measured; ``failures`` lists
    ``(what, exception)`` for each measurement that raised (the run goes on without it)."""

    def __init__(self):
        super().__init__()
        self.failures: list[tuple[str, BaseException]] = []


def run(device=None, *, quick: bool = False, sizes: str | None = None, repeats: int | None = None,
        kernels: str | None = None, dtype: str = "float32", json_path: str | None = None, graphs: bool = True,
        baselines: bool = True, out=None, err=None, quiet: bool = False) -> Rows:
    """Measure the ceilings, then the chosen kernel families; print the table on ``out`` (default stdout; nothing
    with ``quiet``) as rows come and, with ``json_path``, write one JSON line per row as it is measured.

    Args mirror the command's options: ``sizes``, ``kernels`` and ``dtype`` are comma-separated strings as on
    the command line; ``graphs=False`` is ``--no-graph``, ``baselines=False`` ``--no-baseline``.
    Returns:
        :class:`Rows`. A measurement that raises is reported on ``err`` (default stderr), recorded in
        ``Rows.failures`` and skipped. Raises :class:`BenchError` for a bad option, before measuring anything.
    """
    out = sys.stdout if out is None else out
    err = sys.stderr if err is None else err
    init()  # the package's one quiet start of Warp
    picked = _parse_kernels(kernels)
    vectors, frames = _parse_sizes(sizes, quick)
    dtypes = _parse_dtypes(dtype)
    if repeats is not None and (isinstance(repeats, bool) or not isinstance(repeats, (int, np.integer))
                                or repeats < 1):
        raise BenchError(f"--repeats: expected a positive integer, got {repeats!r}")
    try:
        dev = wp.get_device(device if device is not None else ("cuda:0" if wp.is_cuda_available() else "cpu"))
    except (RuntimeError, ValueError, TypeError):
        raise BenchError(f"--device: unknown or unavailable device {device!r} (have "
                         f"{', '.join(str(d) for d in wp.get_devices())})") from None
    reps = int(repeats) if repeats is not None else (3 if quick else (30 if dev.is_cuda else 10))
    sink = None
    if json_path:
        try:
            sink = open(json_path, "w")
        except OSError as e:
            raise BenchError(f"--json: cannot write {json_path}: {e.strerror or e}") from None
    import cv2

    torch = None
    if dev.is_cuda and baselines:
        try:
            import torch as _torch

            torch = _torch if _torch.cuda.is_available() else None
        except ImportError:
            torch = None
    rows = Rows()

    def say(line):
        if not quiet:
            print(line, file=out, flush=True)

    def emit(r):
        rows.append(r)
        say(_fmt(r))
        if sink is not None:
            sink.write(json.dumps(r) + "\n")
            sink.flush()

    meta = _meta(dev, torch, cv2)
    cache = meta["cache_bytes"]
    ctx = _Ctx(device=dev, quick=quick, repeats=reps, warmup=1 if quick else 2, graphs=graphs, baselines=baselines,
               cache=cache, meta=meta, emit=emit, torch=torch, cv2=cv2)
    threads = "CUDA" if dev.is_cuda else f"Warp CPU launches in row bands on {cpu_threads()} threads"
    say(f"relvis bench: {dev} ({meta['card']}; {threads}; cache {_mib(cache) if cache else 'unknown'}), "
        f"Warp {meta['warp']}, NumPy {meta['numpy']}, OpenCV {meta['opencv']}"
        + (f", torch {meta['torch']}" if meta["torch"] else "")
        + (f", CUDA driver {meta['driver']}" if meta["driver"] else "")
        + f", commit {(meta['commit'] or 'unknown')[:10]}{' (modified)' if meta['commit_dirty'] else ''}, "
        f"{meta['date']}, {reps} repeats")
    say(table_header())

    def attempt(what, fn):
        try:
            fn()
        except Exception as e:  # a kernel that fails does not stop the others
            rows.failures.append((what, e))
            print(f"relvis: error: {what}: {type(e).__name__}: {e}", file=err, flush=True)

    def fast_one(mod, label, h, w):
        spec = _fast_spec(ctx, mod, label, h, w)
        try:
            r = _measure(ctx, spec)
        except TypeError as e:  # an API this adapter does not know: say so, do not fail the run
            print(f"relvis: warning: FAST skipped: relvis_warp.fast.fast(image) raised TypeError: {e}", file=err)
            return
        emit(r)

    family = {
        "superimpose": lambda *a: emit(_measure(ctx, _superimpose_spec(ctx, *a))),
        "histogram": lambda *a: emit(_measure(ctx, _histogram_spec(ctx, *a))),
        "fused": lambda *a: emit(_measure(ctx, _fused_spec(ctx, *a))),
        "overhead": lambda *a: _overhead(ctx, *a),
    }
    try:
        with wp.ScopedDevice(dev):
            attempt("ceilings", lambda: _ceilings(ctx))
            for kern in picked:
                if kern in VECTOR_KERNELS:
                    for dt in dtypes:
                        for n in vectors:
                            attempt(f"{kern} {_vec_label(n)} {dt.name}",
                                    lambda k=kern, n=n, dt=dt: emit(_measure(ctx, _vector_spec(ctx, k, n, dt))))
                    continue
                mod = None
                if kern == "fast":
                    box = []
                    attempt("fast (import relvis_warp.fast)", lambda box=box: box.append(_fast_module()))
                    if not box:
                        continue
                    mod = box[0]
                    if not _fast_usable(mod):
                        why = ("relvis_warp.fast does not exist" if mod is None else
                               "relvis_warp.fast has neither FastDetector nor fast()")
                        say(f"{_cell('fast', 26, '<')}  skipped: {why}")
                        continue
                todo = list(frames)
                if kern == "overhead":
                    todo = [(f"{OVERHEAD_TINY[1]}x{OVERHEAD_TINY[0]}", *OVERHEAD_TINY)] + todo
                for label, h, w in todo:
                    what = f"{kern} {label}"
                    if kern == "sensor_maps":
                        for m in (3, 12):
                            attempt(f"{what} x{m}",
                                    lambda a=(label, h, w, m): emit(_measure(ctx, _sensor_spec(ctx, *a))))
                    elif kern == "fast":
                        attempt(what, lambda a=(mod, label, h, w): fast_one(*a))
                    else:
                        attempt(what, lambda f=family[kern], a=(label, h, w): f(*a))
    finally:
        ctx.frame_cache.clear()
        if sink is not None:
            sink.close()
    if ctx.ceiling_gbps:
        say(f"ceiling: {ctx.ceiling} = {ctx.ceiling_gbps:.1f} GB/s; GB/s counts each kernel's minimal traffic; "
            "ratio = baseline time / relvis time (> 1: relvis faster)"
            + ("" if dev.is_cuda else f"; CPU kernels on {cpu_threads()} threads (RELVIS_CPU_THREADS)"))
    return rows


def _fast_module():
    import importlib

    try:
        return importlib.import_module("relvis_warp.fast")
    except ModuleNotFoundError as e:
        if e.name == "relvis_warp.fast":
            return None
        raise


def main(args=None) -> int:
    """Run the command. ``args``: the ``argparse.Namespace`` of :func:`add_parser`'s sub-command, or a list of
    command-line strings (None: ``sys.argv[1:]``). Returns the exit code: 0 done; 2 a bad option (one line on
    stderr); 1 a measurement failed (the others are printed and written); 130 interrupted."""
    if args is None or isinstance(args, (list, tuple)):
        args = _parser().parse_args(args)
    try:
        rows = run(args.device, quick=args.quick, sizes=args.sizes, repeats=args.repeats, kernels=args.kernels,
                   dtype=args.dtype, json_path=args.json, graphs=not args.no_graph, baselines=not args.no_baseline)
    except BenchError as e:
        print(f"relvis: error: {e}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print("relvis: interrupted", file=sys.stderr)
        return EXIT_INTERRUPT
    return EXIT_BUG if rows.failures else EXIT_OK


__all__ = [
    "run", "main", "add_parser", "table_header", "format_row", "BenchError", "Rows", "COLUMNS", "KERNELS",
    "bytes_copy", "bytes_upload", "bytes_boost", "bytes_rotate4d", "bytes_superimpose", "bytes_histogram",
    "bytes_sensor_maps", "bytes_fused", "bytes_fast",
]


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
