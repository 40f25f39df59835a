"""What each kernel family's benchmark times: its inputs, its call, its minimal traffic, its check and baselines.

``relvis bench`` (through :func:`relvis_warp.bench.run`) and the suites in ``benchmarks/`` use these definitions:

- the inputs: :data:`BETA` and :data:`ANGLES` for the four-vectors; for frames uint8 RGB (:data:`CHANNELS`), a
  window of :data:`K` frames and :data:`MAPS` sensor maps; FAST at :data:`FAST_THRESHOLD` with suppression;
- the minimal bytes one call moves: ``bytes_boost``, ``bytes_rotate4d``, ``bytes_superimpose``, ``bytes_histogram``,
  ``bytes_sensor_maps``, ``bytes_fused``, ``bytes_fast`` (and :func:`~relvis_warp.bench.harness.bytes_copy` /
  :func:`~relvis_warp.bench.harness.bytes_upload` for the ceilings);
- the references and baselines, written as a user would without relvis: :func:`reference_matrix`,
  :func:`numpy_boost_matrix` and :func:`torch_boost` (four-vectors), :func:`cv2_window` / :func:`torch_window`
  (the sliding window), :func:`cv2_histogram` / :func:`torch_histogram`, :func:`cv2_composition` /
  :func:`torch_composition` (every output of the fused pass), :func:`cv2_fast`;
- the specs (:class:`~relvis_warp.bench.harness.Spec`) ``relvis bench`` times: :func:`vector_spec`,
  :func:`superimpose_spec`, :func:`histogram_spec`, :func:`sensor_spec`, :func:`fused_spec`, :func:`fast_spec`, and
  the per-frame host overhead rows, :func:`measure_overhead`.

Inputs rotate through a ring (:meth:`~relvis_warp.bench.harness.Context.ring_len`) so that the working set exceeds
the last-level cache; baselines run on the same inputs (NumPy / OpenCV on the host, PyTorch on the run's CUDA device
when the run has torch with CUDA).
"""

from __future__ import annotations

import math
import time

import numpy as np
import warp as wp

from .. import FastDetector, FramePass, Superimposer, boost, histogram, rotate4d, rotation4d, sensor_lut, sensor_map
from ..frames import accumulator_dtype
from ..stream import FrameStream
from .harness import Baseline, Context, Spec, host_time, row, stats
from .machine import blas_threads
from .report import vector_label

__all__ = [
    "ANGLES", "BETA", "CHANNELS", "FAST_THRESHOLD", "K", "MAPS", "OVERHEAD_TINY",
    "bytes_boost", "bytes_fast", "bytes_fused", "bytes_histogram", "bytes_rotate4d", "bytes_sensor_maps",
    "bytes_superimpose",
    "cv2_composition", "cv2_fast", "cv2_histogram", "cv2_window", "numpy_boost_matrix", "reference_matrix",
    "torch_boost", "torch_composition", "torch_histogram", "torch_window",
    "fast_spec", "fused_spec", "histogram_spec", "measure_overhead", "sensor_spec", "superimpose_spec", "vector_spec",
]

K = 4  #: superimposition window of the frame benchmarks (k - 1 = 3 differences kept)
MAPS = 3  #: map axes of the fused pass (all written)
CHANNELS = 3  #: uint8 RGB frames
BETA = np.array([0.3, -0.2, 0.5])  #: the boost velocity (units of c)
ANGLES = (0.1, 0.2, 0.3, 0.05, 0.1, 0.15)  #: the rotate4d angles (radians)
FAST_THRESHOLD = 20  #: FAST-9's intensity threshold (suppression on)
OVERHEAD_TINY = (16, 16)  #: a frame small enough that the per-frame fixed cost dominates (H, W)


# ----------------------------------------------------------------------------------------------------------------
# minimal traffic per call


def bytes_boost(n: int, dtype=np.float32) -> int:
    """The minimal traffic of ``boost`` of n four-vectors by one velocity: each vector read once and written once
    (32 B per float32 vector, 64 B per float64); the broadcast velocity stays in cache.

    Args:
        n: four-vectors.
        dtype: their scalar dtype (anything :class:`numpy.dtype` takes).

    Returns:
        ``2 * 4 * n * itemsize`` bytes.

    Raises:
        TypeError: ``dtype`` is not a dtype.
    """
    return 2 * 4 * int(n) * np.dtype(dtype).itemsize


def bytes_rotate4d(n: int, dtype=np.float32) -> int:
    """The minimal traffic of ``rotate4d`` of n four-vectors by one angle set: as :func:`bytes_boost`.

    Args:
        n: four-vectors.
        dtype: their scalar dtype.

    Returns:
        ``2 * 4 * n * itemsize`` bytes.

    Raises:
        TypeError: ``dtype`` is not a dtype.
    """
    return bytes_boost(n, dtype)


def bytes_superimpose(h: int, w: int, c: int = CHANNELS, k: int = K) -> int:
    """The minimal traffic of one sliding-window step (:meth:`relvis_warp.Superimposer.update`).

    With n = h * w * c bytes per frame and an a-byte accumulator N (uint16 for k <= 258, uint32 above): read the
    frame, the previous frame, the oldest difference and N; write N, the new difference and the previous frame.

    Args:
        h: frame height (pixels).
        w: frame width (pixels).
        c: channels.
        k: the window (frames superimposed).

    Returns:
        ``(5 + 2 a) n`` bytes: 9 n for k = 4.

    Raises:
        ValueError: ``k`` is less than 2 (the step moves data for k >= 2).
    """
    if k < 2:
        raise ValueError(f"k: the window step moves data for k >= 2, got {k}")
    n = int(h) * int(w) * int(c)
    return (5 + 2 * accumulator_dtype(k).itemsize) * n


def bytes_histogram(h: int, w: int, c: int = CHANNELS) -> int:
    """The minimal traffic of a histogram: the frame read once (the (c, 256) counts are noise).

    Args:
        h: frame height (pixels).
        w: frame width (pixels).
        c: channels.

    Returns:
        ``h * w * c`` bytes.

    Raises:
        Nothing beyond what the interpreter raises.
    """
    return int(h) * int(w) * int(c)


def bytes_sensor_maps(h: int, w: int, c: int = CHANNELS, m: int = MAPS) -> int:
    """The minimal traffic of m sensor maps: read the frame once, write m maps.

    Args:
        h: frame height (pixels).
        w: frame width (pixels).
        c: channels.
        m: maps.

    Returns:
        ``(1 + m) n`` bytes with n = h * w * c.

    Raises:
        Nothing beyond what the interpreter raises.
    """
    return (1 + int(m)) * int(h) * int(w) * int(c)


def bytes_fused(h: int, w: int, c: int = CHANNELS, k: int = K, maps_written: int = MAPS) -> int:
    """The minimal traffic of the fused pass (:meth:`relvis_warp.FramePass.update`): the window step plus the maps
    written (histograms, map histograms and green counts add nothing that leaves the chip).

    Args:
        h: frame height (pixels).
        w: frame width (pixels).
        c: channels.
        k: the window.
        maps_written: maps written to memory.

    Returns:
        :func:`bytes_superimpose` + ``maps_written * n`` bytes: 9 n + 3 n for k = 4 and 3 maps.

    Raises:
        ValueError: ``k`` is less than 2.
    """
    return bytes_superimpose(h, w, c, k) + int(maps_written) * int(h) * int(w) * int(c)


def bytes_fast(h: int, w: int) -> int:
    """The minimal traffic of FAST on a grey frame: the frame read once (the corners written are noise).

    Args:
        h: frame height (pixels).
        w: frame width (pixels).

    Returns:
        ``h * w`` bytes.

    Raises:
        Nothing beyond what the interpreter raises.
    """
    return int(h) * int(w)


# ----------------------------------------------------------------------------------------------------------------
# references and baselines


def numpy_boost_matrix(beta) -> np.ndarray:
    """The passive boost matrix for a velocity, in NumPy: the reference ``boost`` is checked against.

    Args:
        beta: the velocity, shape (3,), units of c, ``|beta| < 1``.

    Returns:
        The (4, 4) float64 matrix L with ``x' = L x`` for four-vectors ``(ct, x, y, z)``.

    Raises:
        ValueError: ``beta`` does not have 3 components.

    Examples:
        >>> import numpy as np
        >>> from relvis_warp.bench.specs import bytes_boost, numpy_boost_matrix
        >>> print(np.round(numpy_boost_matrix(np.array([0.6, 0.0, 0.0])), 4) + 0.0)
        [[ 1.25 -0.75  0.    0.  ]
         [-0.75  1.25  0.    0.  ]
         [ 0.    0.    1.    0.  ]
         [ 0.    0.    0.    1.  ]]
        >>> bytes_boost(4)
        128
    """
    beta = np.asarray(beta, np.float64)
    if beta.shape != (3,):
        raise ValueError(f"beta: expected 3 components, got shape {beta.shape}")
    g = 1 / np.sqrt(1 - beta @ beta)
    m = np.eye(4)
    m[0, 0] = g
    m[0, 1:] = m[1:, 0] = -g * beta
    m[1:, 1:] += g * g / (1 + g) * np.outer(beta, beta)
    return m


def reference_matrix(kernel: str) -> np.ndarray:
    """The matrix M of a four-vector benchmark (``x' = x @ M.T``): the boost by :data:`BETA`, or the rotation by
    :data:`ANGLES` from the library on the host (its own tests check it against the paper's equations).

    Args:
        kernel: ``"boost"`` or ``"rotate4d"``.

    Returns:
        The (4, 4) float64 matrix.

    Raises:
        ValueError: another ``kernel``.
    """
    if kernel == "boost":
        return numpy_boost_matrix(BETA)
    if kernel == "rotate4d":
        return np.asarray(rotation4d(*ANGLES, device="cpu"), np.float64)
    raise ValueError(f"kernel: expected 'boost' or 'rotate4d', got {kernel!r}")


def torch_boost(torch, x, beta, out) -> None:
    """The boost written elementwise in PyTorch (what a user would write): the PyTorch baseline of ``boost``.

    Args:
        torch: the ``torch`` module.
        x: four-vectors, a (n, 4) float tensor.
        beta: the velocity, a (3,) tensor of the same dtype and device.
        out: the result, a (n, 4) tensor like ``x``.

    Returns:
        None (``out`` holds the boosted vectors).

    Raises:
        RuntimeError: torch's, for tensors of other shapes, dtypes or devices.
    """
    b2 = (beta * beta).sum()
    g = 1 / torch.sqrt((1 - b2.sqrt()) * (1 + b2.sqrt()))
    zeta, s = x[:, :1], x[:, 1:]
    bx = s @ beta[:, None]
    k = g * g / (1 + g) * bx - g * zeta
    torch.cat([g * (zeta - bx), s + k * beta], dim=1, out=out)


def cv2_window(cv2, shape, k: int = K):
    """The sliding window as an OpenCV user composes it: ``absdiff``, widen to uint16, subtract the oldest difference,
    add the new (same-type ``cv2.subtract`` / ``cv2.add``: OpenCV's fast paths, faster than mixed-type calls).

    Args:
        cv2: the ``cv2`` module.
        shape: the frames' shape (H, W, C).
        k: the window (frames superimposed; k - 1 differences kept).

    Returns:
        ``step(frame) -> N``: N, the (H, W, C) uint16 sum of the last k - 1 absolute differences (the array is
        reused by the next call). The first frame's difference is with itself (zero).

    Raises:
        ValueError: ``k`` is less than 2.
    """
    if k < 2:
        raise ValueError(f"k: the window keeps differences for k >= 2, got {k}")
    shape = tuple(shape)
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


def torch_window(torch, shape, k: int, device):
    """The sliding window in PyTorch: int16 differences, an int32 N updated in place.

    Args:
        torch: the ``torch`` module.
        shape: the frames' shape (H, W, C).
        k: the window (k >= 2).
        device: the torch device of the frames.

    Returns:
        ``step(frame) -> N``: N, an (H, W, C) int32 tensor (reused by the next call).

    Raises:
        ValueError: ``k`` is less than 2.
    """
    if k < 2:
        raise ValueError(f"k: the window keeps differences for k >= 2, got {k}")
    ring = torch.zeros((k - 1, *shape), dtype=torch.int16, device=device)
    acc = torch.zeros(tuple(shape), dtype=torch.int32, device=device)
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


def cv2_histogram(cv2, img: np.ndarray) -> list:
    """Per-channel histograms with OpenCV: ``cv2.calcHist`` once per channel.

    Args:
        cv2: the ``cv2`` module.
        img: an (H, W, C) uint8 frame.

    Returns:
        C arrays of 256 float32 counts (shape (256, 1)).

    Raises:
        cv2.error: ``img`` is not a uint8 image.
    """
    return [cv2.calcHist([img], [c], None, [256], [0, 256]) for c in range(img.shape[2])]


def torch_histogram(torch, channels: int, device):
    """Per-channel histograms in PyTorch: one ``torch.bincount`` of the bytes offset by 256 * channel.

    Args:
        torch: the ``torch`` module.
        channels: C, the frames' channels.
        device: the torch device of the frames.

    Returns:
        ``hist(frame) -> counts``: the (C * 256,) int64 counts of an (H, W, C) uint8 tensor, channel by channel.

    Raises:
        Nothing beyond what the interpreter raises (torch's errors come from ``hist``).
    """
    offs = torch.arange(channels, dtype=torch.int32, device=device) * 256

    def hist(img):
        return torch.bincount((img.view(-1, channels).to(torch.int32) + offs).view(-1), minlength=channels * 256)

    return hist


def cv2_composition(cv2, shape, k: int, luts: np.ndarray):
    """Every output of the fused pass as an OpenCV user composes it: the window (:func:`cv2_window`), N's saturating
    uint8 view (``cv2.convertScaleAbs``), the histograms of the frame and of the view (``cv2.calcHist`` per
    channel), and per map the map image (``cv2.LUT`` into a preallocated array) and its strict-green count
    (``cv2.split``, ``cv2.compare``, ``cv2.bitwise_and``, ``cv2.countNonZero``).

    Args:
        cv2: the ``cv2`` module.
        shape: the frames' shape (H, W, 3), BGR.
        k: the window (k >= 2).
        luts: the maps' tables, (m, 256) uint8 (``sensor_lut(...)`` of a NumPy array).

    Returns:
        ``step(frame) -> (histograms, green counts)``.

    Raises:
        ValueError: ``k`` is less than 2, or the frames do not have 3 channels.
    """
    if len(shape) != 3 or shape[2] != 3:
        raise ValueError(f"shape: the green test needs (H, W, 3) BGR frames, got {tuple(shape)}")
    shape = tuple(shape)
    win = cv2_window(cv2, shape, k)
    view = np.empty(shape, np.uint8)
    maps = np.empty((len(luts), *shape), np.uint8)
    c = shape[2]

    def step(cur):
        cv2.convertScaleAbs(win(cur), dst=view)
        hists = [cv2.calcHist([cur], [ch], None, [256], [0, 256]) for ch in range(c)]
        hists += [cv2.calcHist([view], [ch], None, [256], [0, 256]) for ch in range(c)]
        green = []
        for j, lut in enumerate(luts):
            cv2.LUT(cur, lut, dst=maps[j])
            b, g, r = cv2.split(maps[j])
            green.append(cv2.countNonZero(cv2.bitwise_and(cv2.compare(g, b, cv2.CMP_GT),
                                                          cv2.compare(g, r, cv2.CMP_GT))))
        return hists, green

    return step


def torch_composition(torch, shape, k: int, luts: np.ndarray, device):
    """The fused pass's window, view, histograms and maps in PyTorch (no green counts).

    Args:
        torch: the ``torch`` module.
        shape: the frames' shape (H, W, C).
        k: the window (k >= 2).
        luts: the maps' tables, (m, 256) uint8.
        device: the torch device of the frames.

    Returns:
        ``step(frame) -> (histogram, view histogram, maps)`` for an (H, W, C) uint8 tensor.

    Raises:
        ValueError: ``k`` is less than 2.
    """
    win = torch_window(torch, shape, k, device)
    c = shape[2]
    offs = torch.arange(c, device=device) * 256
    tl = torch.from_numpy(np.ascontiguousarray(luts)).to(device)

    def step(cur):
        acc = win(cur)
        view = acc.clamp(max=255)
        hist = torch.bincount((cur.to(torch.int64) + offs).reshape(-1), minlength=256 * c)
        hist_n = torch.bincount((view.to(torch.int64) + offs).reshape(-1), minlength=256 * c)
        maps = tl[:, cur.to(torch.int64)]
        return hist, hist_n, maps

    return step


def cv2_fast(cv2, threshold: int = FAST_THRESHOLD, nonmax: bool = True):
    """OpenCV's FAST-9 detector with relvis's settings (the 9-of-16 test).

    Args:
        cv2: the ``cv2`` module.
        threshold: the intensity threshold.
        nonmax: non-maximum suppression.

    Returns:
        A ``cv2.FastFeatureDetector``.

    Raises:
        cv2.error: a threshold OpenCV rejects.
    """
    return cv2.FastFeatureDetector_create(int(threshold), bool(nonmax), cv2.FAST_FEATURE_DETECTOR_TYPE_9_16)


# ----------------------------------------------------------------------------------------------------------------
# four-vector kernels


def vector_spec(ctx: Context, kernel: str, n: int, dt) -> Spec:
    """The spec of ``boost`` (by :data:`BETA`) or ``rotate4d`` (by :data:`ANGLES`, as device scalars) of n random
    four-vectors, ``out=`` preallocated; checked against ``x @ M.T`` (:func:`reference_matrix`); baseline PyTorch
    (:func:`torch_boost`, ``x @ R.T``) on CUDA with torch, else NumPy ``np.matmul(x, M.T, out=)``.

    Args:
        ctx: the run.
        kernel: ``"boost"`` or ``"rotate4d"``.
        n: four-vectors per call.
        dt: ``np.float32`` or ``np.float64``.

    Returns:
        The spec.

    Raises:
        ValueError: another ``kernel``.
    """
    dt = np.dtype(dt)
    M = reference_matrix(kernel)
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

        def step(i):
            boost(xs[i % ring], beta, out=out, check=False)
    else:
        # device scalars: a Python float would be uploaded per call, which a CUDA graph cannot hold
        ang = [wp.array(np.array([a], dt), dtype=wdt, device=dev) for a in ANGLES]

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
                    torch_boost(torch, tx[i % ring], tb, tout)

                bname = "torch elementwise"
            else:
                tR = torch.tensor(M, dtype=tx[0].dtype, device=tx[0].device)

                def bstep(i):
                    torch.matmul(tx[i % ring], tR.T, out=tout)

                bname = "torch x @ R.T"
            baseline = Baseline(bname, bstep, "torch", "CUDA")
        else:
            hx = [a.numpy() if not ctx.cuda else x0.copy() for a in xs]  # CPU: views of the same buffers
            hout = np.empty_like(x0)
            Mt = M.astype(dt).T
            bt = blas_threads()

            def bstep(i):
                np.matmul(hx[i % ring], Mt, out=hout)

            baseline = Baseline("numpy x @ M.T", bstep, "host",
                                f"OpenBLAS, up to {bt} threads" if bt else "BLAS (threads not known)")
    return Spec(kernel, vector_label(n), n, (n, 4), dt.name, bytes_boost(n, dt), step, ring,
                ring * per + per, baseline=baseline, verify=verify)


# ----------------------------------------------------------------------------------------------------------------
# frame kernels


def _host_frames(ctx: Context, h: int, w: int, count: int) -> list[np.ndarray]:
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


def _device_frames(ctx: Context, h: int, w: int) -> tuple[list, list[np.ndarray], int]:
    """A ring of device frames (at least 2: the window kernels need differing frames) and their host copies."""
    ring = max(2, ctx.ring_len(h * w * CHANNELS))
    host = _host_frames(ctx, h, w, ring)
    return [wp.array(f, dtype=wp.uint8, device=ctx.device) for f in host], host, ring


def _host_views(ctx: Context, dev_frames, host_frames):
    """NumPy views of the device frames on the CPU (the same buffers), or the host frames on CUDA."""
    return [f.numpy() for f in dev_frames] if not ctx.cuda else host_frames


def _cv2_threads(cv2) -> str:
    return f"OpenCV, {cv2.getNumThreads()} threads"


def superimpose_spec(ctx: Context, label: str, h: int, w: int) -> Spec:
    """The spec of one sliding-window step (:meth:`relvis_warp.Superimposer.update`, k = :data:`K`) on (h, w, 3)
    uint8 frames; baseline :func:`torch_window` on CUDA with torch, else :func:`cv2_window`.

    Args:
        ctx: the run.
        label: the row's size label.
        h: frame height (pixels).
        w: frame width (pixels).

    Returns:
        The spec.

    Raises:
        ValueError: a non-positive frame size (from :class:`relvis_warp.Superimposer`).
    """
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
            win = torch_window(ctx.torch, shape, K, tf[0].device)
            baseline = Baseline("torch abs diff + sub_/add_", lambda i: win(tf[i % ring]), "torch", "CUDA")
        else:
            hv = _host_views(ctx, frames, host)
            win = cv2_window(ctx.cv2, shape, K)
            baseline = Baseline("cv2.absdiff + subtract + add", lambda i: win(hv[i % ring]), "host",
                                _cv2_threads(ctx.cv2))
    return Spec("superimpose step", label, n, shape, "uint8", bytes_superimpose(h, w, CHANNELS, K), step, ring,
                ring * n + state, baseline=baseline, note=f"Superimposer.update, k = {K}")


def histogram_spec(ctx: Context, label: str, h: int, w: int) -> Spec:
    """The spec of :func:`relvis_warp.histogram` of an (h, w, 3) uint8 frame into a preallocated (3, 256) int64
    ``out``; checked against ``np.bincount``; baseline :func:`torch_histogram` on CUDA with torch, else
    :func:`cv2_histogram`.

    Args:
        ctx: the run.
        label: the row's size label.
        h: frame height (pixels).
        w: frame width (pixels).

    Returns:
        The spec.

    Raises:
        ValueError: a non-positive frame size.
    """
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
            tf = [wp.to_torch(f) for f in frames]
            hist = torch_histogram(ctx.torch, CHANNELS, tf[0].device)
            baseline = Baseline("torch.bincount (channel offsets)", lambda i: hist(tf[i % ring]), "torch", "CUDA")
        else:
            cv2 = ctx.cv2
            hv = _host_views(ctx, frames, host)
            baseline = Baseline(f"cv2.calcHist x{CHANNELS}", lambda i: cv2_histogram(cv2, hv[i % ring]), "host",
                                _cv2_threads(cv2))
    return Spec("histogram", label, n, shape, "uint8", bytes_histogram(h, w, CHANNELS), step, ring, ring * n,
                baseline=baseline, verify=verify)


def sensor_spec(ctx: Context, label: str, h: int, w: int, m: int) -> Spec:
    """The spec of m sensor maps (:func:`relvis_warp.sensor_map`, lambdas 0.5 to 200) of an (h, w, 3) uint8 frame
    into a preallocated ``out``; plain calls (the call builds its table, which a CUDA graph cannot hold); checked
    against the table lookup; baseline a torch table gather on CUDA with torch, else ``cv2.LUT`` per map.

    Args:
        ctx: the run.
        label: the row's size label.
        h: frame height (pixels).
        w: frame width (pixels).
        m: maps.

    Returns:
        The spec.

    Raises:
        ValueError: a non-positive frame size or map count.
    """
    shape = (h, w, CHANNELS)
    n = h * w * CHANNELS
    frames, host, ring = _device_frames(ctx, h, w)
    out = wp.empty((m, *shape), dtype=wp.uint8, device=ctx.device)
    lam = np.linspace(0.5, 200.0, m)
    luts = sensor_lut(lam, device="cpu").copy()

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

            baseline = Baseline(f"torch table gather x{m}", bstep, "torch", "CUDA")
        else:
            cv2 = ctx.cv2
            hv = _host_views(ctx, frames, host)
            hout = np.empty((m, *shape), np.uint8)

            def bstep(i):
                img = hv[i % ring]
                for j in range(m):
                    cv2.LUT(img, luts[j], dst=hout[j])

            baseline = Baseline(f"cv2.LUT x{m}", bstep, "host", _cv2_threads(cv2))
    return Spec(f"sensor maps x{m}", label, n, shape, "uint8", bytes_sensor_maps(h, w, CHANNELS, m), step, ring,
                ring * n + m * n, graph_ok=False, baseline=baseline, verify=verify,
                note="sensor_map() builds its table per call (not graph-capturable): plain calls")


def _fused_setup(ctx: Context, h: int, w: int, ring: int | None = None):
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


def fused_spec(ctx: Context, label: str, h: int, w: int) -> Spec:
    """The spec of the fused pass (:meth:`relvis_warp.FramePass.update`, k = :data:`K`, :data:`MAPS` maps written,
    histograms, green counts) on (h, w, 3) uint8 frames; baseline :func:`torch_composition` on CUDA with torch,
    else :func:`cv2_composition`.

    Args:
        ctx: the run.
        label: the row's size label.
        h: frame height (pixels).
        w: frame width (pixels).

    Returns:
        The spec.

    Raises:
        ValueError: a non-positive frame size.
    """
    fp, frames, host, ring, state, step = _fused_setup(ctx, h, w)
    shape = fp.shape
    n = fp.n
    luts = sensor_lut(np.array([1.0, 2.0, 3.0]), device="cpu").copy()
    baseline, how = None, "none"
    if ctx.baselines:
        if ctx.cuda and ctx.torch is not None:
            tf = [wp.to_torch(f) for f in frames]
            fused = torch_composition(ctx.torch, shape, K, luts, tf[0].device)
            baseline = Baseline("torch composition", lambda i: fused(tf[i % ring]), "torch", "CUDA")
            how = f"window, 2 x bincount, {MAPS} table gathers (no green counts)"
        else:
            hv = _host_views(ctx, frames, host)
            fused = cv2_composition(ctx.cv2, shape, K, luts)
            baseline = Baseline("cv2 composition", lambda i: fused(hv[i % ring]), "host", _cv2_threads(ctx.cv2))
            how = f"window, 2 x calcHist x{CHANNELS}, {MAPS} LUT maps and their green counts"
    return Spec("fused pass", label, n, shape, "uint8", bytes_fused(h, w, CHANNELS, K, MAPS), step, ring,
                ring * n + state, baseline=baseline,
                note=f"FramePass.update, k = {K}, {MAPS} maps written, histograms, green counts; the baseline: {how}")


def fast_spec(ctx: Context, label: str, h: int, w: int) -> Spec:
    """The spec of FAST-9 (:data:`FAST_THRESHOLD`, suppression on) of a grey (h, w) frame:
    :meth:`relvis_warp.FastDetector.detect` (launches only, graph-safe); checked against (and timed with)
    ``cv2.FastFeatureDetector`` on the host (:func:`cv2_fast`).

    Args:
        ctx: the run.
        label: the row's size label.
        h: frame height (pixels).
        w: frame width (pixels).

    Returns:
        The spec.

    Raises:
        ValueError: a non-positive frame size.
    """
    cv2 = ctx.cv2
    ring = max(1, ctx.ring_len(h * w))
    # smoothed noise ("texture" of benchmarks/bench_fast.py): dense corners, a few % of pixels kept
    grey = [cv2.GaussianBlur(np.ascontiguousarray(f[..., 1]), (7, 7), 1.5) for f in _host_frames(ctx, h, w, ring)]
    dg = [wp.array(g, dtype=wp.uint8, device=ctx.device) for g in grey]
    det = FastDetector((h, w), FAST_THRESHOLD, True, device=ctx.device)

    def step(i):
        det.detect(dg[i % ring])

    ref = cv2_fast(cv2, FAST_THRESHOLD, True)

    def verify():
        det.detect(dg[0])
        got, want = det.counts()[1], len(ref.detect(grey[0]))
        if got != want:
            raise RuntimeError(f"fast: {got} corners, cv2.FastFeatureDetector finds {want}")

    baseline = None
    if ctx.baselines:
        baseline = Baseline("cv2.FastFeatureDetector", lambda i: ref.detect(grey[i % ring]), "host",
                            "OpenCV (its FAST runs on one thread)")
    return Spec("fast", label, h * w, (h, w), "uint8", bytes_fast(h, w), step, ring, ring * h * w * 2,
                baseline=baseline, verify=verify,
                note=f"FastDetector.detect, threshold {FAST_THRESHOLD}, suppression on, grey (H, W)")


# ----------------------------------------------------------------------------------------------------------------
# per-frame host overhead


def _stream_overhead(ctx: Context, frames, b: int, common: dict) -> None:
    """Host time per frame of ``FrameStream.step`` (the pipeline's device stage: fused pass, N_k view, history;
    one CUDA-graph replay per frame on CUDA unless --no-graph), device frames in, a flush every 32 frames."""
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
    ctx.emit(row(ctx, **{**common, "kernel": "stream step host overhead"}, impl=how,
                 **stats(host_time(ctx, step, b)), timing=f"perf_counter / {b} steps",
                 note="host time per frame to issue FrameStream.step (fused pass + history row; no sync inside "
                      "the loop)" if ctx.cuda else "CPU launches run synchronously: includes the kernels' work"))


def measure_overhead(ctx: Context, label: str, h: int, w: int) -> None:
    """Measure the per-frame host overhead on (h, w, 3) frames and emit its rows: plain launches of
    :meth:`relvis_warp.FramePass.update`, ``FrameStream.step``, and the replay of one captured update (CUDA with
    graphs; an N/A row otherwise). ``kernel`` is ``"fused pass host overhead"`` (``"stream step host overhead"``).

    Args:
        ctx: the run.
        label: the rows' size label.
        h: frame height (pixels).
        w: frame width (pixels).

    Returns:
        None (the rows go to ``ctx.emit``).

    Raises:
        ValueError: a non-positive frame size.
        RuntimeError: Warp reports a CUDA error.
    """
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
    note = ("host time per frame to issue FramePass.update (no sync inside the loop)" if ctx.cuda else
            "CPU launches run synchronously: host time per frame includes the kernels' work")
    per = f"perf_counter / {b} call" + ("s" if b > 1 else "")
    ctx.emit(row(ctx, impl="plain launches", **stats(host_time(ctx, step, b)), timing=per, note=note, **common))
    _stream_overhead(ctx, frames, b, common)
    if not ctx.cuda:
        ctx.emit(row(ctx, impl="graph replay", timing="N/A", note="N/A: CUDA graphs need a CUDA device", **common))
        return
    if not ctx.graphs:
        ctx.emit(row(ctx, impl="graph replay", timing="N/A", note="N/A: --no-graph", **common))
        return
    with wp.ScopedCapture(device=ctx.device, force_module_load=False) as cap:
        step(0)
    graph = cap.graph
    wp.capture_launch(graph)
    ctx.sync()
    ctx.emit(row(ctx, impl="graph replay", **stats(host_time(ctx, lambda i: wp.capture_launch(graph), b)),
                 timing=f"perf_counter / {b} replays", note="host time per frame of wp.capture_launch of one "
                                                            "captured FramePass.update", **common))
