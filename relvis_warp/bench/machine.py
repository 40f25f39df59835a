"""Facts about the machine a benchmark runs on: card, drivers, CPU, caches, threads, library versions, commit.

Each fact comes from a maintained library where one is installed (the ``bench`` extra) and falls back to what the
operating system offers without it:

- CPU name and flags: ``py-cpuinfo`` (``cpuinfo.get_cpu_info``); else ``/proc/cpuinfo``, then :mod:`platform`;
- NVIDIA driver: ``nvidia-ml-py`` (NVML, ``nvmlSystemGetDriverVersion``); else ``/proc/driver/nvidia/version``;
- BLAS threads: ``threadpoolctl`` (``threadpool_info``); else the OpenBLAS bundled with NumPy's wheel;
- CUDA L2 cache: PyTorch with CUDA (``L2_cache_size``) when the run imported it; else the CUDA driver's attribute.

The CPU's last-level cache comes from sysfs (py-cpuinfo reports a per-core share of it on some machines) and the
commit from ``git`` when it is on the path (None without it). Every fact is None where nothing tells it; no
function here raises for a missing library, file or tool.
"""

from __future__ import annotations

import datetime
import functools
import glob
import os
import platform
import re
import subprocess
import threading
import time
import zlib

import numpy as np
import warp as wp

__all__ = [
    "blas_threads", "commit", "conditions", "cpu_cache_bytes", "cpu_count", "cpu_flags", "cpu_model", "cpu_summary",
    "cuda_driver", "cuda_l2_bytes", "facts", "nvidia_driver", "opencv_threads", "parallelism",
]

#: the repository root, for the commit (this file is relvis_warp/bench/machine.py)
_ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
_L2_CACHE_SIZE = 38  #: CU_DEVICE_ATTRIBUTE_L2_CACHE_SIZE


def _read(path: str) -> str:
    with open(path) as f:
        return f.read()


@functools.cache
def _cpu_info() -> dict | None:
    """py-cpuinfo's description of the CPU (once per process: it takes a fraction of a second), or None."""
    try:
        import cpuinfo
    except ImportError:
        return None
    try:
        return cpuinfo.get_cpu_info()
    except Exception:  # a CPU or platform the library cannot read: the fallbacks apply
        return None


def _proc_cpuinfo(key: str) -> str | None:
    """The value of the first ``key`` line of /proc/cpuinfo, or None."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                name, _, value = line.partition(":")
                if name.strip().lower() == key:
                    return value.strip()
    except OSError:
        pass
    return None


def cpu_model() -> str | None:
    """The CPU's name, e.g. ``"AMD EPYC 7763 64-Core Processor"``.

    Returns:
        py-cpuinfo's ``brand_raw`` when installed, else the ``model name`` of /proc/cpuinfo, else
        :func:`platform.processor` or :func:`platform.machine`; None when none of them tells.

    Raises:
        Nothing beyond what the interpreter raises (a missing library or file is a fallback, not an error).
    """
    info = _cpu_info()
    if info and info.get("brand_raw"):
        return str(info["brand_raw"])
    return _proc_cpuinfo("model name") or platform.processor() or platform.machine() or None


def cpu_flags() -> tuple[str, ...] | None:
    """The CPU's feature flags (``"avx2"``, ``"avx512f"``, ...), sorted.

    Returns:
        py-cpuinfo's ``flags`` when installed, else the ``flags`` line of /proc/cpuinfo; None when neither tells.

    Raises:
        Nothing beyond what the interpreter raises.
    """
    info = _cpu_info()
    if info and info.get("flags"):
        return tuple(sorted(str(f) for f in info["flags"]))
    line = _proc_cpuinfo("flags")
    return tuple(sorted(line.split())) if line else None


def cpu_count() -> int:
    """The CPUs this process may run on (its affinity mask; :func:`os.cpu_count` where there is none).

    Returns:
        The count, at least 1.

    Raises:
        Nothing beyond what the interpreter raises.

    Examples:
        >>> from relvis_warp.bench.machine import cpu_count
        >>> cpu_count() >= 1
        True
    """
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover (not Linux)
        return os.cpu_count() or 1


def _parse_cache_size(s: str) -> int | None:
    m = re.fullmatch(r"\s*(\d+)\s*([KMG]?)\s*", s, re.IGNORECASE)
    if not m:
        return None
    return int(m.group(1)) << {"": 0, "K": 10, "M": 20, "G": 30}[m.group(2).upper()]


def cpu_cache_bytes() -> int | None:
    """The last-level data (or unified) cache of CPU 0, from sysfs.

    Returns:
        Its size in bytes, or None where sysfs does not tell (not Linux, a container without it).

    Raises:
        Nothing beyond what the interpreter raises.
    """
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


def cuda_l2_bytes(ordinal: int, torch=None) -> int | None:
    """The L2 cache of a CUDA device.

    Args:
        ordinal: the CUDA device ordinal (``wp.get_device("cuda:0").ordinal`` is 0).
        torch: the ``torch`` module when it is imported and has CUDA: its device properties are asked first.

    Returns:
        The size in bytes, from ``torch.cuda.get_device_properties(ordinal).L2_cache_size`` when ``torch`` is
        given, else from the CUDA driver (``cuDeviceGetAttribute``, the driver Warp loaded); None where neither
        tells.

    Raises:
        Nothing beyond what the interpreter raises.
    """
    if torch is not None:
        try:
            size = int(torch.cuda.get_device_properties(int(ordinal)).L2_cache_size)
            if size > 0:
                return size
        except Exception:  # an old torch without the field, or no such device: ask the driver
            pass
    try:
        import ctypes

        lib = ctypes.CDLL("libcuda.so.1")
        dev, val = ctypes.c_int(), ctypes.c_int()
        if lib.cuDeviceGet(ctypes.byref(dev), int(ordinal)) != 0:
            return None
        if lib.cuDeviceGetAttribute(ctypes.byref(val), _L2_CACHE_SIZE, dev) != 0:
            return None
        return int(val.value) or None
    except Exception:
        return None


def nvidia_driver() -> str | None:
    """The NVIDIA kernel driver's version, e.g. ``"570.124.06"``.

    Returns:
        NVML's ``nvmlSystemGetDriverVersion`` when ``nvidia-ml-py`` is installed and NVML loads, else the version in
        /proc/driver/nvidia/version; None on a machine without the driver.

    Raises:
        Nothing beyond what the interpreter raises.
    """
    try:
        import pynvml
    except ImportError:
        pynvml = None
    if pynvml is not None:
        try:
            pynvml.nvmlInit()
        except Exception:  # no NVML library (no driver) or no permission: the file may still tell
            pass
        else:
            try:
                v = pynvml.nvmlSystemGetDriverVersion()
                v = v.decode() if isinstance(v, bytes) else str(v)
                if v:
                    return v
            except Exception:
                pass
            finally:
                try:
                    pynvml.nvmlShutdown()
                except Exception:
                    pass
    try:
        m = re.search(r"Kernel Module\s+(?:for\s+\S+\s+)?([\d.]+)", _read("/proc/driver/nvidia/version"))
        return m.group(1) if m else None
    except OSError:
        return None


def cuda_driver() -> str | None:
    """The CUDA driver API version Warp found, e.g. ``"12.8"``.

    Returns:
        ``"major.minor"`` from ``wp.get_cuda_driver_version()``; None without a CUDA driver.

    Raises:
        Nothing beyond what the interpreter raises (Warp must be initialised; ``relvis bench`` does that first).
    """
    drv = wp.get_cuda_driver_version() if wp.is_cuda_available() else None
    if isinstance(drv, int) and drv > 0:  # 12080 -> (12, 8)
        drv = (drv // 1000, drv % 1000 // 10)
    if not drv:
        return None
    return f"{drv[0]}.{drv[1]}"


def blas_threads() -> int | None:
    """The threads NumPy's BLAS may use (what ``x @ M.T`` runs on).

    Returns:
        The count from ``threadpoolctl`` when installed, else from the OpenBLAS that NumPy's wheel bundles
        (its ``openblas_get_num_threads``); None if neither tells.

    Raises:
        Nothing beyond what the interpreter raises.
    """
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


def opencv_threads(cv2=None) -> int | None:
    """The threads OpenCV's parallel loops use now.

    Args:
        cv2: the imported ``cv2`` module; None imports it here.

    Returns:
        ``cv2.getNumThreads()``, or None without OpenCV.

    Raises:
        Nothing beyond what the interpreter raises.
    """
    if cv2 is None:
        try:
            import cv2
        except ImportError:
            return None
    return int(cv2.getNumThreads())


def commit() -> tuple[str | None, bool | None]:
    """The commit of the checkout this package lives in, and whether the tree differs from it.

    Returns:
        ``(HEAD, dirty)``: the 40-hex commit and True when tracked files are modified or untracked files that git
        does not ignore exist (new code runs too); ``(None, None)`` without git or outside a checkout; ``dirty`` is
        None where ``git status`` fails.

    Raises:
        Nothing beyond what the interpreter raises (git missing or timing out is a None).
    """
    try:
        head = subprocess.run(["git", "-C", _ROOT, "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10)
        if head.returncode:
            return None, None
        st = subprocess.run(["git", "-C", _ROOT, "status", "--porcelain"], capture_output=True, text=True, timeout=10)
        return head.stdout.strip() or None, (bool(st.stdout.strip()) if st.returncode == 0 else None)
    except (OSError, subprocess.SubprocessError):
        return None, None


def parallelism(jobs: int = 2) -> float:
    """How many of ``jobs`` zlib compressions (which release the GIL) this machine runs at once right now.

    A shared or overcommitted host gives less than its core count; read thread scaling against this figure.

    Args:
        jobs: threads started at once (at least 1).

    Returns:
        ``jobs * t(1) / t(jobs)`` from the best of 3 walls each: ``jobs`` for perfect scaling, 1 for none.

    Raises:
        ValueError: ``jobs`` is less than 1.
    """
    if jobs < 1:
        raise ValueError(f"jobs: expected at least 1, got {jobs}")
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


def _simd() -> str | None:
    flags = set(cpu_flags() or ())
    for flag, name in (("avx512f", "AVX-512"), ("avx2", "AVX2"), ("avx", "AVX"), ("asimd", "NEON"), ("neon", "NEON")):
        if flag in flags:
            return name
    return None


def cpu_summary() -> str:
    """The machine in one phrase, for tables of CPU results: CPU model, widest SIMD, the cores this process may use.

    Returns:
        E.g. ``"AMD EPYC 7763 64-Core Processor, AVX2, 2 cores"`` (``"unknown CPU"`` without a model; the SIMD part
        only where the flags tell).

    Raises:
        Nothing beyond what the interpreter raises.
    """
    simd = _simd()
    return f"{cpu_model() or 'unknown CPU'}{', ' + simd if simd else ''}, {cpu_count()} cores"


def conditions() -> str:
    """The conditions of a CPU run in one line: cores, measured :func:`parallelism`, BLAS and OpenCV threads,
    OpenBLAS's spin setting (``OPENBLAS_THREAD_TIMEOUT``, with a hint when unset).

    Returns:
        The line (it takes a fraction of a second: :func:`parallelism` runs).

    Raises:
        Nothing beyond what the interpreter raises.
    """
    spin = os.environ.get("OPENBLAS_THREAD_TIMEOUT")
    note = "" if spin else (" (unset: OpenBLAS workers spin after each call and slow the contenders timed next; "
                            "run with OPENBLAS_THREAD_TIMEOUT=4)")
    return (f"cores {os.cpu_count()}, parallelism now {parallelism():.2f}, BLAS threads {blas_threads()}, "
            f"OpenCV threads {opencv_threads()}, OPENBLAS_THREAD_TIMEOUT={spin}{note}")


def facts(device, torch=None, cv2=None) -> dict:
    """The machine columns of every ``relvis bench`` row.

    Args:
        device: the ``wp.Device`` measured.
        torch: the ``torch`` module used for the baselines (its version is recorded; None: not used).
        cv2: the ``cv2`` module used for the baselines (its version is recorded; None: not used).

    Returns:
        A dict with ``card`` (the GPU's name on CUDA, else the CPU's), ``driver`` (CUDA driver API, CUDA only),
        ``nvidia_driver`` (CUDA only), ``cache_bytes`` (the GPU's L2 or the CPU's last-level cache, bytes),
        ``cpu_count``, ``warp``, ``numpy``, ``opencv``, ``torch``, ``python``, ``commit``, ``commit_dirty`` and
        ``date`` (UTC, ISO 8601, seconds); a fact nothing tells is None.

    Raises:
        Nothing beyond what the interpreter raises.
    """
    head, dirty = commit()
    cuda = bool(device.is_cuda)
    return {"card": device.name if cuda else cpu_model(), "driver": cuda_driver() if cuda else None,
            "nvidia_driver": nvidia_driver() if cuda else None,
            "cache_bytes": cuda_l2_bytes(device.ordinal, torch) if cuda else cpu_cache_bytes(),
            "cpu_count": cpu_count(), "warp": wp.config.version, "numpy": np.__version__,
            "opencv": getattr(cv2, "__version__", None), "torch": getattr(torch, "__version__", None),
            "python": platform.python_version(), "commit": head, "commit_dirty": dirty,
            "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")}
