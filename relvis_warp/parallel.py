"""CPU row bands on a thread pool: how every CPU kernel of the package uses every core.

A Warp CPU launch runs its threads one after another on the calling thread, and releases the GIL while it runs
(the kernel is a ctypes call). So the package splits a CPU launch into row bands, one launch per band, and runs the
bands side by side: band 0 on the calling thread, the others on one shared pool. Bands write disjoint outputs (a
reduction gets one partial result per band, summed afterwards in a fixed order), so a result does not depend on
the thread count, bit for bit.

The thread count is :func:`cpu_threads`: ``RELVIS_CPU_THREADS`` from the environment when set, else the cores this
process may run on; :func:`set_cpu_threads` changes it for the process (objects that preallocate per-band buffers,
such as :class:`relvis_warp.FramePass`, read it when they are made).
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor

import warp as wp

__all__ = ["ENV", "MIN_ROWS", "BandLaunches", "bands", "check_count", "cpu_threads", "ensure_loaded", "run",
           "set_cpu_threads"]

ENV = "RELVIS_CPU_THREADS"
#: no band is made smaller than this many rows: a launch costs some microseconds
MIN_ROWS = 1

_lock = threading.Lock()
_threads: int | None = None
_pool: ThreadPoolExecutor | None = None
_pool_size = 0
_local = threading.local()


def _parse(value, name: str) -> int:
    if isinstance(value, str):
        v = value.strip()
        if not v.isdigit() or int(v) < 1:
            raise ValueError(f"{name}: expected a positive integer, got {value!r}")
        return int(v)
    return check_count(value, name)


def check_count(value, name: str) -> int:
    """``value`` as a thread count.

    Args:
        value: an integer (anything with ``__index__``, not a bool).
        name: the argument's name, for the message.

    Returns:
        ``int(value)``, at least 1.

    Raises:
        TypeError: ``value`` is not an integer.
        ValueError: ``value`` < 1.
    """
    if isinstance(value, bool) or not hasattr(value, "__index__"):
        raise TypeError(f"{name}: expected a positive integer, got {value!r}")
    n = int(value)
    if n < 1:
        raise ValueError(f"{name}: expected a positive integer, got {value!r}")
    return n


def _default() -> int:
    env = os.environ.get(ENV)
    if env is not None and env.strip():
        return _parse(env.strip(), ENV)
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not Linux
        return max(1, os.cpu_count() or 1)


def cpu_threads() -> int:
    """Threads a CPU launch is split over.

    Returns:
        :func:`set_cpu_threads`'s value, else ``RELVIS_CPU_THREADS``, else the cores available to this process
        (at least 1).

    Raises:
        ValueError: ``RELVIS_CPU_THREADS`` is set but is not a positive integer.
    """
    global _threads
    if _threads is None:
        with _lock:
            if _threads is None:
                _threads = _default()
    return _threads


def set_cpu_threads(n: int | None) -> int:
    """Set the CPU thread count for this process.

    Args:
        n: threads (>= 1), or ``None`` for the default (``RELVIS_CPU_THREADS``, else the available cores).

    Returns:
        The count now in force.

    Raises:
        TypeError: ``n`` is not an integer.
        ValueError: ``n`` < 1, or ``RELVIS_CPU_THREADS`` is not a positive integer when ``n`` is ``None``.

    Examples:
        >>> from relvis_warp import cpu_threads, set_cpu_threads
        >>> from relvis_warp.parallel import bands
        >>> bands(10, 3)
        [(0, 4), (4, 7), (7, 10)]
        >>> old = cpu_threads()
        >>> set_cpu_threads(2)
        2
        >>> cpu_threads()
        2
        >>> set_cpu_threads(old) == old
        True
    """
    global _threads
    value = _default() if n is None else _parse(n, "n")
    with _lock:
        _threads = value
    return value


def bands(n: int, parts: int | None = None, min_size: int = MIN_ROWS) -> list[tuple[int, int]]:
    """Split ``range(n)`` into near-equal bands.

    Args:
        n: items to split (rows, pixels, words).
        parts: the most bands (default :func:`cpu_threads`).
        min_size: the fewest items a band may have.

    Returns:
        ``[(start, stop), ...]`` in order, covering ``range(n)``; ``[]`` for ``n <= 0``.

    Raises:
        Nothing beyond :func:`cpu_threads`'s errors when ``parts`` is ``None``.
    """
    if n <= 0:
        return []
    parts = cpu_threads() if parts is None else max(1, int(parts))
    parts = max(1, min(parts, n // max(1, min_size) or 1))
    q, r = divmod(n, parts)
    out, s = [], 0
    for j in range(parts):
        e = s + q + (1 if j < r else 0)
        out.append((s, e))
        s = e
    return out


def _get_pool(workers: int) -> ThreadPoolExecutor:
    global _pool, _pool_size
    with _lock:
        if _pool is None or _pool_size < workers:
            old = _pool
            _pool = ThreadPoolExecutor(workers, thread_name_prefix="relvis-cpu")
            _pool_size = workers
            if old is not None:
                old.shutdown(wait=False)
        return _pool


def _in_worker(fn: Callable[[], None]) -> None:
    _local.worker = True
    try:
        fn()
    finally:
        _local.worker = False


def run(jobs: Sequence[Callable[[], None]]) -> None:
    """Run ``jobs`` side by side: the first on the calling thread, the rest on the pool, and wait for all.

    Called from inside a job it runs them in order on that thread (no pool re-entry: it cannot deadlock).

    Args:
        jobs: callables taking no arguments.

    Raises:
        The first failed job's exception (in job order), after every job has finished.
    """
    if not jobs:
        return
    if len(jobs) == 1 or getattr(_local, "worker", False):
        for j in jobs:
            j()
        return
    pool = _get_pool(len(jobs) - 1)
    futures = [pool.submit(_in_worker, j) for j in jobs[1:]]
    err = None
    try:
        jobs[0]()
    except BaseException as e:  # noqa: BLE001 - re-raised below, after every band has finished
        err = e
    for f in futures:
        try:
            f.result()
        except BaseException as e:  # noqa: BLE001
            err = err or e
    if err is not None:
        raise err


_loaded: set[tuple[int, str]] = set()


def ensure_loaded(kernel, device) -> None:
    """Load ``kernel``'s module on ``device`` once, on this thread (never from several band threads at once).

    Args:
        kernel: a ``wp.Kernel``.
        device: the Warp device.

    Raises:
        Warp's compile errors for the module.
    """
    key = (id(kernel.module), str(device))
    if key not in _loaded:
        wp.load_module(kernel.module, device=device)
        _loaded.add(key)


class BandLaunches:
    """Prerecorded launches, one per band, of CPU kernels (``wp.launch(..., record_cmd=True)``): :meth:`launch`
    runs them side by side. Made in an ``__init__``; per frame only parameters change (:meth:`set_param_at_index`).

    Args:
        launches: per band, the recorded launches it runs in order.

    Raises:
        Nothing: the launches were validated when they were recorded.

    Examples:
        >>> import relvis_warp as rv
        >>> import warp as wp
        >>> from relvis_warp.kernels.superimpose import KERNELS, STATE_SIZE
        >>> from relvis_warp.parallel import BandLaunches
        >>> _ = rv.default_device()  # Warp started quietly
        >>> states = [wp.full(STATE_SIZE, 7, dtype=wp.int32, device="cpu") for _ in range(2)]
        >>> reset = KERNELS[()].window_reset
        >>> bands = BandLaunches([[wp.launch(reset, dim=1, inputs=[s], device="cpu", record_cmd=True)]
        ...                       for s in states])  # one band a state
        >>> bands.launch()
        >>> [s.numpy().tolist() for s in states]
        [[0, 0, 0], [0, 0, 0]]
    """

    def __init__(self, launches: Sequence[Sequence]):
        #: per band, the launches it runs in order (a band may run several kernels one after another)
        self.launches = [list(ls) for ls in launches]
        self._jobs = [self._job(ls) for ls in self.launches]

    @staticmethod
    def _job(ls):
        def job():
            for cmd in ls:
                cmd.launch()

        return job

    def set_param_at_index(self, index: int, value) -> None:
        """Set argument ``index`` of every band's first launch (the same kernel in every band).

        Args:
            index: the kernel argument's position.
            value: its new value (a scalar or an array of the recorded type).

        Raises:
            Warp's errors for a value of the wrong type.
        """
        for ls in self.launches:
            ls[0].set_param_at_index(index, value)

    def launch(self) -> None:
        """Run every band's launches, bands side by side (:func:`run`).

        Raises:
            The first failed band's exception.
        """
        run(self._jobs)
