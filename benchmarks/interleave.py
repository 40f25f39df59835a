"""Contenders timed round-robin in one process: the CPU comparisons of the benchmarks.

pytest-benchmark times each test on its own, minutes apart; on a shared 2-core machine that drifts more than the
differences measured. :func:`rounds` times every contender once per round, round after round, so all see the same
machine state, and reports medians. Every contender is called once before timing (compile, load, warm caches);
``check`` runs after that warm-up, so a contender whose output is wrong never gets a figure.
"""

from __future__ import annotations

import os
import threading
import time
import zlib
from collections.abc import Callable

import numpy as np

from relvis_warp.bench import blas_threads

PHONE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "shared", "data", "phone-walk",
                     "video.mp4")


def rounds(contenders: dict, n: int = 31, sync: Callable[[], None] | None = None,
           check: Callable[[], None] | None = None) -> dict:
    """Median seconds of each contender (``{key: fn}``), timed once per round for ``n`` rounds, in dict order.

    ``sync`` (e.g. a device sync) ends each timed call; ``check`` runs once after the warm-up."""
    for f in contenders.values():
        f()
    if sync:
        sync()
    if check:
        check()
    samples = {k: [] for k in contenders}
    for _ in range(n):
        for k, f in contenders.items():
            t0 = time.perf_counter()
            f()
            if sync:
                sync()
            samples[k].append(time.perf_counter() - t0)
    return {k: float(np.median(s)) for k, s in samples.items()}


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


def cpu_info() -> str:
    """The machine, for RESULTS.md rows: CPU model and the cores this process may use."""
    model = "unknown CPU"
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cores = os.cpu_count()
    return f"{model}, {cores} cores"


def table(rows: list[dict], keys: tuple[str, ...], base: Callable[[dict], bool]) -> str:
    """A text table of ``rows`` (dicts with ``keys``, ``impl``, ``threads``, ``ms``), each with its ratio to the
    row of the same ``keys`` for which ``base(row)`` holds."""
    head = " ".join(f"{k:>10}" for k in keys)
    lines = [f"{head} {'impl':40} {'thr':>4} {'median ms':>10} {'ratio':>7}"]
    for r in rows:
        same = [b for b in rows if all(b[k] == r[k] for k in keys)]
        ref = next((b for b in same if base(b)), None)
        ratio = f"{r['ms'] / ref['ms']:6.2f}x" if ref else "      -"
        vals = " ".join(f"{r[k]!s:>10}" for k in keys)
        lines.append(f"{vals} {r['impl']:40} {r['threads']!s:>4} {r['ms']:10.3f} {ratio}")
    return "\n".join(lines)


def parallelism(jobs: int = 2) -> float:
    """How many of ``jobs`` zlib compressions (GIL released) this machine runs at once right now: a shared or
    overcommitted host gives less than its core count, and thread scaling should be read against this figure."""
    data = os.urandom(4 << 20)

    def wall(k):
        ts = [threading.Thread(target=zlib.compress, args=(data, 6)) for _ in range(k)]
        t0 = time.perf_counter()
        for t in ts:
            t.start()
        for t in ts:
            t.join()
        return time.perf_counter() - t0

    return jobs * min(wall(1) for _ in range(3)) / min(wall(jobs) for _ in range(3))


def header() -> str:
    """The conditions of a CPU run: cores, measured parallelism, BLAS and OpenCV threads, OpenBLAS's spin."""
    try:
        import cv2

        cv = cv2.getNumThreads()
    except ImportError:
        cv = None
    spin = os.environ.get("OPENBLAS_THREAD_TIMEOUT")
    note = "" if spin else (" (unset: OpenBLAS workers spin after each call and slow the contenders timed next; "
                            "run with OPENBLAS_THREAD_TIMEOUT=4)")
    return (f"cores {os.cpu_count()}, parallelism now {parallelism():.2f}, BLAS threads {blas_threads()}, "
            f"OpenCV threads {cv}, OPENBLAS_THREAD_TIMEOUT={spin}{note}")
