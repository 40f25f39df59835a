"""The timing harness: how every benchmark figure is taken, once.

- :class:`Context`: the run's device, repeats, cache size and the ceiling measured first; it sizes input rings.
- :class:`Spec` and :class:`Baseline`: what to time (a step over a ring of inputs, its minimal bytes, a check,
  an optional baseline); :mod:`relvis_warp.bench.specs` builds them per kernel family.
- :func:`measure`: warm-up, then the timed samples of a spec and its baseline, into one row (:func:`row`).
- :func:`ceilings`: the device-copy ceiling (and on CUDA the pinned / pageable uploads, on the CPU the host memory
  probe) that every row's ``pct_of_ceiling`` refers to.
- :func:`host_time`: host time per call of a loop of calls (the per-frame overhead rows).
- :func:`rounds`: contenders timed round-robin in one process, for the CPU comparisons in ``benchmarks/``.
- the timers everything above is built on, public for the GPU scripts in ``benchmarks/gpu/``: :func:`wall_time`
  (``perf_counter``), :func:`device_time` (CUDA events on the device's Warp stream; ``perf_counter`` and a sync on
  the CPU), :func:`torch_time` (torch CUDA events), :func:`graph_of` (a CUDA-graph replay of a function),
  :func:`copy_step` (device-to-device copies, the ceiling's work) and :func:`round_robin` (samplers in turn).

How it times: compilation and warm-up (one call per ring input, at least) happen before any timed region. On the
CPU ``time.perf_counter`` around each call (Warp CPU launches run synchronously). On CUDA, CUDA events on the
device's Warp stream around one replay of a CUDA graph of B calls (B chosen so that a replay takes about 2 ms,
0.5 ms with ``quick``), divided by B; steps that cannot be captured, and every step with ``graphs=False``, are timed
with events around B plain calls. PyTorch baselines: torch CUDA events around B eager calls. Host baselines
(NumPy / OpenCV): ``perf_counter`` around each call.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import warp as wp

from ..parallel import cpu_threads
from .machine import cpu_count
from .report import COLUMNS, mib

__all__ = ["Baseline", "Context", "Spec", "bytes_copy", "bytes_upload", "ceilings", "copy_step", "device_time",
           "graph_of", "host_time", "measure", "round_robin", "rounds", "row", "stats", "torch_time", "wall_time"]


def bytes_copy(nbytes: int) -> int:
    """The minimal traffic of a device-to-device copy: it reads and writes the buffer.

    Args:
        nbytes: the buffer's size in bytes.

    Returns:
        ``2 * nbytes``.

    Raises:
        Nothing beyond what the interpreter raises.
    """
    return 2 * int(nbytes)


def bytes_upload(nbytes: int) -> int:
    """The minimal traffic of a host-to-device upload: the buffer crosses the bus once.

    Args:
        nbytes: the buffer's size in bytes.

    Returns:
        ``nbytes``.

    Raises:
        Nothing beyond what the interpreter raises.
    """
    return int(nbytes)


def stats(samples) -> dict:
    """The summary a row records of timed samples.

    Args:
        samples: seconds per call, one per timed sample (a non-empty sequence).

    Returns:
        ``{"seconds": median, "spread": IQR, "seconds_min", "seconds_max", "repeats": count}``, seconds as floats.

    Raises:
        ValueError: ``samples`` is empty.

    Examples:
        >>> from relvis_warp.bench.harness import bytes_copy, stats
        >>> bytes_copy(1024)
        2048
        >>> sorted(stats([1.0, 2.0, 3.0]))[:3]
        ['repeats', 'seconds', 'seconds_max']
    """
    a = np.asarray(samples, dtype=np.float64)
    if a.size == 0:
        raise ValueError("stats: no samples")
    q25, q50, q75 = np.percentile(a, [25, 50, 75])
    return {"seconds": float(q50), "spread": float(q75 - q25), "seconds_min": float(a.min()),
            "seconds_max": float(a.max()), "repeats": int(a.size)}


@dataclass
class Context:
    """One run's settings and state, shared by the specs and the harness.

    Args:
        device: the ``wp.Device`` measured.
        quick: smaller batches and rings (a smoke run).
        repeats: timed samples per measurement (at least 1).
        warmup: untimed calls before timing, at least (every ring input is called once anyway).
        graphs: on CUDA, time CUDA-graph replays where a step can be captured (False: plain launches).
        baselines: build and time the baselines.
        cache: the device's last-level cache in bytes (rings exceed it), or None where unknown.
        facts: the machine columns every row carries (:func:`relvis_warp.bench.machine.facts`).
        emit: ``emit(row)`` receives each row as it is measured.
        torch: the ``torch`` module for CUDA baselines (None: host baselines).
        cv2: the ``cv2`` module for host baselines and references.
        ceiling_gbps: the ceiling's GB/s, set by :func:`ceilings`.
        ceiling: the ceiling's name, set by :func:`ceilings`.
        frame_cache: host frames per size, filled by the frame specs.

    Raises:
        Nothing beyond what the interpreter raises (the fields are not validated).

    Examples:
        >>> import warp as wp
        >>> import relvis_warp as rv
        >>> from relvis_warp.bench.harness import Context
        >>> _ = rv.default_device()
        >>> rows = []
        >>> ctx = Context(device=wp.get_device("cpu"), quick=True, repeats=3, warmup=1, graphs=False,
        ...               baselines=True, cache=None, facts={}, emit=rows.append)
        >>> ctx.cuda
        False
    """

    device: object  # wp.Device
    quick: bool
    repeats: int
    warmup: int
    graphs: bool
    baselines: bool
    cache: int | None
    facts: dict
    emit: Callable[[dict], None]
    torch: object = None
    cv2: object = None
    ceiling_gbps: float | None = None
    ceiling: str | None = None
    frame_cache: dict = field(default_factory=dict)

    @property
    def cuda(self) -> bool:
        """Whether the device is a CUDA device.

        Returns:
            ``device.is_cuda``.

        Raises:
            Nothing beyond what the interpreter raises.
        """
        return bool(self.device.is_cuda)

    @property
    def name(self) -> str:
        """The device's name as rows record it.

        Returns:
            ``"cpu"``, ``"cuda:0"``, ...

        Raises:
            Nothing beyond what the interpreter raises.
        """
        return str(self.device)

    @property
    def max_batch(self) -> int:
        """The most calls in one timed CUDA sample (or host-overhead sample).

        Returns:
            10 with ``quick``, else 50.

        Raises:
            Nothing beyond what the interpreter raises.
        """
        return 10 if self.quick else 50

    def sync(self) -> None:
        """Wait for the device's work to finish (``wp.synchronize_device``).

        Returns:
            None.

        Raises:
            RuntimeError: Warp reports a CUDA error of earlier work.
        """
        wp.synchronize_device(self.device)

    def ring_len(self, per_input: int) -> int:
        """How many inputs to rotate through so that they alone exceed the cache 4 times over.

        Args:
            per_input: bytes of one input.

        Returns:
            ``ceil(4 * cache / per_input)`` clipped to [1, 16] ([1, 4] with ``quick``); an unknown cache counts as
            64 MiB on CUDA and 32 MiB on the CPU.

        Raises:
            Nothing beyond what the interpreter raises.
        """
        target = 4 * (self.cache or (64 << 20 if self.cuda else 32 << 20))
        return int(min(4 if self.quick else 16, max(1, math.ceil(target / max(per_input, 1)))))


@dataclass
class Baseline:
    """What a relvis row is compared with: the same work done the way a user would without relvis.

    Args:
        name: the row's ``baseline`` label, e.g. ``"numpy x @ M.T"``.
        step: ``step(i)``: one call on ring input ``i % ring``.
        kind: ``"host"`` (NumPy / OpenCV, timed with ``perf_counter``) or ``"torch"`` (PyTorch on the run's CUDA
            device, timed with torch CUDA events).
        threads: the row's ``baseline_threads``, e.g. ``"OpenCV, 2 threads"``.

    Raises:
        Nothing beyond what the interpreter raises (:func:`measure` reads ``kind``).

    Examples:
        >>> import numpy as np
        >>> from relvis_warp.bench.harness import Baseline
        >>> x, M = np.ones((8, 4)), np.eye(4)
        >>> b = Baseline("numpy x @ M.T", lambda i: x @ M.T, "host", "NumPy")
        >>> b.kind, b.step(0).shape
        ('host', (8, 4))
    """

    name: str
    step: Callable[[int], object]
    kind: str
    threads: str


@dataclass
class Spec:
    """One measurement: a step over a ring of inputs with its minimal traffic, a check and a baseline.

    Args:
        kernel: the row's ``kernel``, e.g. ``"boost"``, ``"sensor maps x3"``.
        size: the row's ``size`` label, e.g. ``"1M"``, ``"1080p"``.
        n: elements per call (four-vectors, or bytes of a uint8 frame).
        shape: the input's shape.
        dtype: the input's dtype name, e.g. ``"float32"``, ``"uint8"``.
        nbytes: the minimal bytes one call moves (the ``bytes_*`` functions).
        step: ``step(i)``: one relvis call on ring input ``i % ring``.
        ring: inputs rotated through.
        working_set: bytes the ring and the state touch.
        graph_ok: whether a CUDA graph can capture ``step`` (False: plain launches).
        baseline: the baseline, or None.
        verify: ``verify()`` after timing: raises when the result is wrong.
        note: the row's ``note``.

    Raises:
        Nothing beyond what the interpreter raises.

    Examples:
        >>> import numpy as np
        >>> import warp as wp
        >>> import relvis_warp as rv
        >>> from relvis_warp.bench.harness import Baseline, Context, Spec, measure
        >>> x, beta = np.ones((1000, 4)), np.array([0.6, 0.0, 0.0])
        >>> out, L = np.empty_like(x), rv.boost_matrix(beta)
        >>> ctx = Context(device=wp.get_device("cpu"), quick=True, repeats=3, warmup=1, graphs=False,
        ...               baselines=True, cache=None, facts={}, emit=print)
        >>> spec = Spec(kernel="boost", size="1K", n=1000, shape=x.shape, dtype="float64", nbytes=2 * x.nbytes,
        ...             step=lambda i: rv.boost(x, beta, out=out, device="cpu"), ring=1,
        ...             working_set=2 * x.nbytes,
        ...             baseline=Baseline("numpy x @ L.T", lambda i: x @ L.T, "host", "NumPy"))
        >>> row = measure(ctx, spec)
        >>> row["kernel"], row["impl"], row["baseline"], row["timing"]
        ('boost', 'relvis', 'numpy x @ L.T', 'perf_counter')
    """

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
    baseline: Baseline | None = None
    verify: Callable[[], None] | None = None
    note: str | None = None


# -- the timers ---------------------------------------------------------------------------------------------------


def wall_time(fn: Callable[[], object], reps: int = 1, sync: Callable[[], None] | None = None) -> float:
    """Host wall time per call of ``reps`` calls of ``fn`` in a row (``time.perf_counter``).

    Args:
        fn: ``fn()``, one call.
        reps: calls in the timed region (at least 1).
        sync: called once before the timed region (untimed) and once after the calls, inside it (e.g. a device
            sync, so that queued work counts); None: nothing.

    Returns:
        Seconds per call.

    Raises:
        ValueError: ``reps`` is less than 1.
        Exception: whatever ``fn`` or ``sync`` raises.
    """
    if reps < 1:
        raise ValueError(f"reps: expected at least 1 call, got {reps}")
    if sync is not None:
        sync()
    t = time.perf_counter()
    for _ in range(reps):
        fn()
    if sync is not None:
        sync()
    return (time.perf_counter() - t) / reps


def device_time(device, fn: Callable[[], object], reps: int = 1, sync: bool = True) -> float:
    """Device time per call of ``reps`` calls of ``fn`` in a row.

    On CUDA, two CUDA events recorded on the device's Warp stream (``wp.get_stream(device)``) around the calls, read
    with ``wp.get_event_elapsed_time`` (which waits for the end event); on the CPU, :func:`wall_time` with
    ``wp.synchronize_device`` as its sync (Warp CPU launches run synchronously).

    Args:
        device: the ``wp.Device`` (or its name) whose work ``fn`` queues.
        fn: ``fn()``, one call (plain launches, or one :func:`graph_of` replay).
        reps: calls between the events (at least 1).
        sync: on CUDA, wait for the device's earlier work before recording the start event (the calls then start on
            an idle device and the host's launch rate can show); False records it behind the queued work, so
            back-to-back samples measure the device's execution only. The CPU always synchronises.

    Returns:
        Seconds per call.

    Raises:
        ValueError: ``reps`` is less than 1.
        RuntimeError: Warp reports a CUDA error.
        Exception: whatever ``fn`` raises.
    """
    if reps < 1:
        raise ValueError(f"reps: expected at least 1 call, got {reps}")
    device = wp.get_device(device)
    if not device.is_cuda:
        return wall_time(fn, reps, lambda: wp.synchronize_device(device))
    if sync:
        wp.synchronize_device(device)
    stream = wp.get_stream(device)
    start, end = wp.Event(device, enable_timing=True), wp.Event(device, enable_timing=True)
    stream.record_event(start)
    for _ in range(reps):
        fn()
    stream.record_event(end)
    return wp.get_event_elapsed_time(start, end) * 1e-3 / reps


def torch_time(torch, fn: Callable[[], object], reps: int = 1, sync: bool = True) -> float:
    """PyTorch CUDA time per call of ``reps`` eager calls of ``fn``: torch CUDA events on torch's current stream.

    Args:
        torch: the ``torch`` module (with CUDA); the caller selects the device (``torch.cuda.device``).
        fn: ``fn()``, one call.
        reps: calls between the events (at least 1).
        sync: ``torch.cuda.synchronize()`` before recording the start event (see :func:`device_time`).

    Returns:
        Seconds per call.

    Raises:
        ValueError: ``reps`` is less than 1.
        Exception: whatever ``fn`` or torch raises.
    """
    if reps < 1:
        raise ValueError(f"reps: expected at least 1 call, got {reps}")
    if sync:
        torch.cuda.synchronize()
    start, end = torch.cuda.Event(enable_timing=True), torch.cuda.Event(enable_timing=True)
    start.record()
    for _ in range(reps):
        fn()
    end.record()
    end.synchronize()
    return start.elapsed_time(end) * 1e-3 / reps


def graph_of(device, fn: Callable[[], object]) -> Callable[[], None]:
    """A CUDA graph of one call of ``fn``, and the function that replays it.

    ``fn`` must have run once before (its modules loaded, its buffers allocated): the capture loads no module
    (``wp.ScopedCapture(force_module_load=False)``). Everything the graph reads or writes must stay alive while the
    replay function does; the replay function holds the graph.

    Args:
        device: the ``wp.Device`` (or its name) ``fn`` launches on.
        fn: ``fn()``: the launches to capture (no host synchronisation, no allocation).

    Returns:
        On CUDA ``replay()``, which launches the graph (``wp.capture_launch``) without waiting for it; on the CPU
        ``fn`` itself (there are no graphs: a dry run times the plain calls).

    Raises:
        RuntimeError: Warp cannot capture ``fn`` (e.g. it synchronises or loads a module).
        Exception: whatever ``fn`` raises during the capture.
    """
    device = wp.get_device(device)
    if not device.is_cuda:
        return fn
    with wp.ScopedCapture(device=device, force_module_load=False) as cap:
        fn()
    graph = cap.graph

    def replay() -> None:
        wp.capture_launch(graph)

    return replay


def copy_step(device, nbytes: int, pairs: int = 1) -> Callable[[], None]:
    """Device-to-device copies: ``pairs`` pairs of zeroed uint8 buffers of ``nbytes``, each copied (``wp.copy``) in
    turn per call; distinct pairs keep a small copy from sitting in the cache between calls.

    Args:
        device: the ``wp.Device`` (or its name).
        nbytes: bytes of each buffer (at least 1 is allocated).
        pairs: buffer pairs (at least 1).

    Returns:
        ``step()``: one call copies every pair once (it holds the buffers; drop it to free them).

    Raises:
        ValueError: ``pairs`` is less than 1.
        RuntimeError: Warp cannot allocate the buffers.
    """
    if pairs < 1:
        raise ValueError(f"pairs: expected at least 1 pair of buffers, got {pairs}")
    src = [wp.zeros(max(int(nbytes), 1), dtype=wp.uint8, device=device) for _ in range(pairs)]
    dst = [wp.zeros_like(a) for a in src]

    def step() -> None:
        for a, b in zip(src, dst, strict=True):
            wp.copy(b, a)

    return step


def round_robin(samplers: dict, n: int) -> dict:
    """Samplers taken round-robin: each once per round, round after round, in dict order; the median of each.

    Args:
        samplers: ``{key: sample}``, ``sample()`` one timed sample in seconds (e.g. a :func:`device_time` call).
        n: rounds (at least 1).

    Returns:
        ``{key: median seconds}`` over the rounds.

    Raises:
        ValueError: ``n`` is less than 1.
        Exception: whatever a sampler raises.
    """
    if n < 1:
        raise ValueError(f"n: expected at least 1 round, got {n}")
    out = {k: [] for k in samplers}
    for _ in range(n):
        for k, sample in samplers.items():
            out[k].append(sample())
    return {k: float(np.median(v)) for k, v in out.items()}


# -- the measurements ---------------------------------------------------------------------------------------------

def _events(ctx: Context, fn: Callable[[], None], per: int) -> list[float]:
    """:func:`device_time` of one call of ``fn`` (``per`` calls), back to back, ``ctx.repeats`` times: s per call."""
    return [device_time(ctx.device, fn, 1, sync=False) / per for _ in range(ctx.repeats)]


def _batch(ctx: Context, t1: float, ring: int) -> int:
    """Calls per timed sample on CUDA: about 2 ms of work (0.5 ms with --quick), at least one ring cycle."""
    target = 5e-4 if ctx.quick else 2e-3
    b = int(min(ctx.max_batch, max(1, math.ceil(target / max(t1, 1e-7)))))
    return max(b, ring)


def _time_steps(ctx: Context, step: Callable[[int], None], ring: int,
                graph_ok: bool) -> tuple[list[float], int, str]:
    """Warm up (every ring input at least once), then time ``step(i)`` (input i % ring). Returns (seconds per
    call per sample, calls per sample, a short label of the method)."""
    for i in range(max(ring, ctx.warmup)):
        step(i)
    ctx.sync()
    j = [0]

    def one():
        step(j[0])
        j[0] += 1

    if not ctx.cuda:
        return [device_time(ctx.device, one) for _ in range(ctx.repeats)], 1, "perf_counter"
    # one synchronised plain call sizes the batch
    b = _batch(ctx, wall_time(lambda: step(0), 1, ctx.sync), ring)
    if graph_ok and ctx.graphs:

        def calls():
            for i in range(b):
                step(i)

        replay = graph_of(ctx.device, calls)
        replay()
        ctx.sync()
        out = _events(ctx, replay, b)
        del replay
        return out, b, f"events, graph x{b}"
    return [device_time(ctx.device, one, b, sync=False) for _ in range(ctx.repeats)], b, f"events, {b} plain"


def _time_host(ctx: Context, step: Callable[[int], object], ring: int) -> list[float]:
    """A host (NumPy / OpenCV) call: warm-up over the ring, then perf_counter around each call."""
    for i in range(max(ring, ctx.warmup)):
        step(i)
    return [wall_time(lambda r=r: step(r)) for r in range(ctx.repeats)]


def _time_torch(ctx: Context, step: Callable[[int], object], ring: int) -> tuple[list[float], int]:
    """A PyTorch CUDA baseline: eager calls on torch's current stream, torch CUDA events around B calls."""
    torch = ctx.torch
    with torch.cuda.device(ctx.device.ordinal):
        for i in range(max(ring, ctx.warmup)):
            step(i)
        b = _batch(ctx, wall_time(lambda: step(0), 1, torch.cuda.synchronize), ring)
        j = [0]

        def one():
            step(j[0])
            j[0] += 1

        out = [torch_time(torch, one, b, sync=False) for _ in range(ctx.repeats)]
    return out, b


def host_time(ctx: Context, call: Callable[[int], object], per: int) -> list[float]:
    """Host time per call of ``per`` calls in a row (no sync inside the loop), ``ctx.repeats`` samples.

    Args:
        ctx: the run.
        call: ``call(i)`` for i in ``range(per)``.
        per: calls per sample (at least 1).

    Returns:
        Seconds per call, one per sample; the device is synchronised before and after each sample, outside the
        timed region.

    Raises:
        ValueError: ``per`` is less than 1.
    """
    if per < 1:
        raise ValueError(f"per: expected at least 1 call per sample, got {per}")

    def calls():
        for i in range(per):
            call(i)

    out = []
    for _ in range(ctx.repeats):
        ctx.sync()
        out.append(wall_time(calls) / per)
        ctx.sync()
    return out


def row(ctx: Context, **kw) -> dict:
    """A row: every key of :data:`~relvis_warp.bench.report.COLUMNS`, the derived figures filled in.

    Args:
        ctx: the run (its device, threads, facts and ceiling).
        **kw: the measured columns (``kernel``, ``impl``, ``seconds``, ``bytes``, ``baseline_seconds``, ...); a
            ``threads`` or ``ceiling_gbps`` given here wins over the run's.

    Returns:
        The row: ``gbps`` = bytes / seconds / 1e9, ``pct_of_ceiling`` against the run's ceiling, ``baseline_gbps``
        and ``ratio`` = baseline_seconds / seconds, where their inputs are present; the machine facts last.

    Raises:
        Nothing beyond what the interpreter raises.
    """
    r = dict.fromkeys(COLUMNS)
    r.update(device=ctx.name, threads="CUDA" if ctx.cuda else f"{cpu_threads()} CPU threads (row bands)")
    r.update(kw)
    r.update(ctx.facts)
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


def measure(ctx: Context, spec: Spec) -> dict:
    """Time a spec (and its baseline), check its result, and make its row.

    Args:
        ctx: the run.
        spec: what to time.

    Returns:
        The row (:func:`row`) with ``impl="relvis"``, the stats of the timed samples, the batch and the timing
        method, the ring and working set, whether the working set exceeds the cache, and the baseline's figures.

    Raises:
        RuntimeError: ``spec.verify`` found a wrong result (or Warp reports a CUDA error).
        Exception: whatever ``spec.step`` or the baseline's step raises.
    """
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
        st = stats(bs)
        base = {"baseline": b.name, "baseline_device": bdev, "baseline_threads": b.threads, "baseline_timing": btime,
                "baseline_seconds": st["seconds"], "baseline_spread": st["spread"]}
    exceeds = None if ctx.cache is None else bool(spec.working_set > ctx.cache)
    return row(ctx, kernel=spec.kernel, impl="relvis", size=spec.size, n=spec.n, shape=list(spec.shape),
               dtype=spec.dtype, **stats(samples), batch=batch, timing=timing, ring=spec.ring,
               working_set_bytes=spec.working_set, exceeds_cache=exceeds, bytes=spec.nbytes, verified=verified,
               note=spec.note, **base)


def ceilings(ctx: Context) -> None:
    """Measure the ceilings and emit their rows; set ``ctx.ceiling`` / ``ctx.ceiling_gbps`` to the device copy's.

    A device-to-device ``wp.copy`` of a buffer larger than the last-level cache (256 MiB on CUDA, 64 MiB on the CPU;
    ``quick``: 64 / 32 MiB); on CUDA the host-to-device upload of 64 MiB (16 with ``quick``) from pinned and from
    pageable memory; on the CPU ``np.copyto`` of the same buffer on one thread and split over
    :func:`~relvis_warp.bench.machine.cpu_count` threads.

    Args:
        ctx: the run.

    Returns:
        None (the rows go to ``ctx.emit``).

    Raises:
        RuntimeError: Warp cannot allocate the buffers or reports a CUDA error.
    """
    dev = ctx.device
    d2d = (64 << 20 if ctx.quick else 256 << 20) if ctx.cuda else (32 << 20 if ctx.quick else 64 << 20)
    copy = copy_step(dev, d2d)
    name = f"d2d copy {mib(d2d)} (wp.copy)"
    copies = 5 if ctx.quick else 10
    for _ in range(ctx.warmup):
        copy()
    ctx.sync()
    if ctx.cuda:
        samples = [device_time(dev, copy, copies, sync=False) for _ in range(ctx.repeats)]
        batch, timing, threads = copies, f"events, {copies} plain", "CUDA"
    else:
        samples, batch, timing = _time_host(ctx, lambda i: copy(), 1), 1, "perf_counter"
        threads = "single-threaded (memcpy)"
    st = stats(samples)
    ctx.ceiling, ctx.ceiling_gbps = name, bytes_copy(d2d) / st["seconds"] / 1e9
    ctx.emit(row(ctx, kernel="ceiling: d2d copy", impl="wp.copy", size=mib(d2d), n=d2d, shape=[d2d], dtype="uint8",
                 **st, batch=batch, timing=timing, ring=1, working_set_bytes=2 * d2d,
                 exceeds_cache=None if ctx.cache is None else 2 * d2d > ctx.cache, bytes=bytes_copy(d2d),
                 threads=threads, note="the ceiling that pct_of_ceiling compares with"))
    copy = None  # free the buffers before the uploads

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

            st = stats(_time_host(ctx, up, 1))
            kind = "pinned" if pinned else "pageable"
            ctx.emit(row(ctx, kernel=f"ceiling: h2d {kind}", impl="wp.copy", size=mib(h2d), n=h2d, shape=[h2d],
                         dtype="uint8", **st, batch=1, timing="perf_counter + sync", ring=1, working_set_bytes=h2d,
                         bytes=bytes_upload(h2d), threads="CUDA copy engine",
                         note=f"host-to-device upload from {kind} memory, synchronised"))
            del host
        del devbuf
        return

    # the CPU's memory bandwidth as NumPy sees it: one thread, and split over every CPU this process may use
    a = np.zeros(d2d, np.uint8)
    b = np.ones(d2d, np.uint8)
    nt = cpu_count()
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
        st = stats(_time_host(ctx, cp, 1))
        if ex is not None:
            ex.shutdown()
        ctx.emit(row(ctx, kernel="ceiling: host memory", impl=f"np.copyto x{threads}", size=mib(d2d), n=d2d,
                     shape=[d2d], dtype="uint8", **st, batch=1, timing="perf_counter", ring=1,
                     working_set_bytes=2 * d2d, exceeds_cache=None if ctx.cache is None else 2 * d2d > ctx.cache,
                     bytes=bytes_copy(d2d), threads=label,
                     note="a memory-bandwidth probe"))


def rounds(contenders: dict, n: int = 31, sync: Callable[[], None] | None = None,
           check: Callable[[], None] | None = None) -> dict:
    """Contenders timed round-robin in one process: each once per round, round after round, in dict order.

    Timing separate tests minutes apart, a shared machine drifts more than the differences measured; here every
    contender sees the same machine state. Every contender is called once before timing (compile, load, warm
    caches) and ``check`` runs after that warm-up, so a contender whose output is wrong never gets a figure.

    Args:
        contenders: ``{key: fn}``, ``fn()`` one call.
        n: rounds (at least 1).
        sync: called after each timed call, inside the timed region (e.g. a device sync), and before it, outside;
            None: nothing.
        check: called once after the warm-up; it raises when an output is wrong.

    Returns:
        ``{key: median seconds}``.

    Raises:
        ValueError: ``n`` is less than 1.
        Exception: whatever a contender or ``check`` raises.
    """
    if n < 1:
        raise ValueError(f"n: expected at least 1 round, got {n}")
    for f in contenders.values():
        f()
    if sync:
        sync()
    if check:
        check()
    return round_robin({k: (lambda f=f: wall_time(f, 1, sync)) for k, f in contenders.items()}, n)
