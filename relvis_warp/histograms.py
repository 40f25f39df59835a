"""Exact per-channel histograms of frames and integer accumulators, and their peaks (Fig. 15, 25).

:func:`histogram` counts, per frame and channel, how many values fall into each bin, as int64: the
counts equal ``np.bincount`` to the last count on the CPU and on CUDA (integer arithmetic only).
:func:`histogram_peaks` gives each channel's most frequent bin and its count.

Both follow the project's array rules (``relvis_warp._arrays``): NumPy in, NumPy out; ``wp.array``
in, ``wp.array`` out on the same device; torch in, torch out; ``out=`` is written in place and returned;
``device=None`` uses the device of device-resident arguments, else :func:`relvis_warp.default_device`.
"""

from __future__ import annotations

import math
from functools import cache, partial

import numpy as np
import warp as wp

from . import parallel
from ._arrays import Call, read_arg, wp_scalar
from .kernels import histograms as _k

#: image dtypes histogram() accepts: uint8 frames, and integer accumulators (superimposition sums)
DTYPES = (np.dtype(np.uint8), np.dtype(np.uint16), np.dtype(np.uint32), np.dtype(np.int32))
CHANNELS = (1, 3, 4)
MAX_BINS = 65536
#: ranges wider than this are refused: (v - lo) * bins must stay exact in int64
MAX_SPAN = 1 << 46
#: uint32 words (or single values) per GPU thread that the grid is sized for
_WORK_PER_THREAD = 16
#: at most this many resident blocks per SM are asked for (grid = frames x blocks per frame)
_BLOCKS_PER_SM = 8


def _read_image(image):
    """Classify ``image`` and check its dtype before anything is placed on a device."""
    try:
        arg = read_arg("image", image, allow_int=True)
    except TypeError as e:
        dt = getattr(image, "dtype", None)
        raise TypeError(f"image: expected a uint8 image or a uint16/uint32/int32 accumulator, got "
                        f"{type(image).__name__}" + (f" of dtype {dt}" if dt is not None else "") + f" ({e})") from None
    dt = arg.dtype
    if dt.kind == "f":
        raise TypeError(f"image: float images ({dt}) have no exact histogram; convert to uint8 first "
                        f"(e.g. np.clip(np.rint(x * 255), 0, 255).astype(np.uint8)), or to an integer "
                        f"accumulator (uint16, uint32, int32) and pass range=(lo, hi)")
    if dt not in DTYPES:
        raise TypeError(f"image: dtype {dt} is not supported; expected uint8, or uint16/uint32/int32 with "
                        f"range=(lo, hi) (convert with .astype)")
    return arg


def _frame_shape(shape: tuple[int, ...]) -> tuple[tuple[int, ...], int, int, int]:
    """``(batch, H, W, C)`` of an image shape: (H, W) is one channel, (H, W, C) a frame, (T, H, W, C) a batch."""
    if len(shape) == 2:
        (H, W), C, batch = shape, 1, ()
    elif len(shape) == 3:
        (H, W, C), batch = shape, ()
    elif len(shape) == 4:
        (_, H, W, C), batch = shape, (shape[0],)
    else:
        raise ValueError(f"image: expected shape (H, W), (H, W, C) or (T, H, W, C), got {shape}")
    if C not in CHANNELS:
        raise ValueError(f"image: expected C in {CHANNELS} channels (last dimension), got shape {shape}")
    if 0 in shape:
        raise ValueError(f"image: empty image of shape {shape}")
    return batch, H, W, C


def _check_bins(bins) -> int:
    if isinstance(bins, bool) or not isinstance(bins, (int, np.integer)):
        raise TypeError(f"bins: expected an integer, got {type(bins).__name__}")
    bins = int(bins)
    if not 1 <= bins <= MAX_BINS:
        raise ValueError(f"bins: expected 1 <= bins <= {MAX_BINS}, got {bins}")
    return bins


def _check_range(value_range, dt: np.dtype) -> tuple[int, int]:
    if value_range is None:
        if dt == np.uint8:
            return 0, 256
        raise ValueError(f"range: required for {dt} images (an accumulator's values have no natural range); "
                         f"pass range=(lo, hi), e.g. range=(0, 65536)")
    try:
        lo, hi = value_range
    except (TypeError, ValueError):
        raise TypeError(f"range: expected a pair of integers (lo, hi), got {value_range!r}") from None
    for v in (lo, hi):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
            raise TypeError(f"range: expected integers (lo, hi), got {value_range!r}")
    lo, hi = int(lo), int(hi)
    if not lo < hi:
        raise ValueError(f"range: expected lo < hi, got ({lo}, {hi})")
    if hi - lo > MAX_SPAN or abs(lo) > 1 << 62 or abs(hi) > 1 << 62:
        raise ValueError(f"range: hi - lo must be at most 2**46 with |lo|, |hi| <= 2**62, got ({lo}, {hi})")
    return lo, hi


def _mode(dt: np.dtype, lo: int, hi: int, bins: int) -> tuple[int, int]:
    """The kernels' binning mode and shift (see ``kernels.histograms.bin_index``)."""
    span = hi - lo
    if span == bins:
        info = np.iinfo(dt)
        if lo == 0 and info.min >= 0 and info.max < span:
            return _k.MODE_DIRECT, 0
        return _k.MODE_OFFSET, 0
    if span % bins == 0:
        q = span // bins
        if q & (q - 1) == 0:
            return _k.MODE_SHIFT, q.bit_length() - 1
    return _k.MODE_DIV, 0


def _mask_as_uint8(mask):
    """A bool mask as a uint8 view of the same bytes (no copy); other masks unchanged."""
    if isinstance(mask, wp.array):
        if mask.dtype == wp.bool:
            v = wp.array(ptr=mask.ptr, dtype=wp.uint8, shape=mask.shape, strides=mask.strides, device=mask.device,
                         copy=False)
            v._ref = mask
            return v
        return mask
    if type(mask).__module__.split(".")[0] == "torch":
        import torch

        return mask.view(torch.uint8) if mask.dtype == torch.bool else mask
    if isinstance(mask, np.ndarray) or not (hasattr(mask, "__cuda_array_interface__") or hasattr(mask, "__dlpack__")):
        m = np.asarray(mask)
        return m.view(np.uint8) if m.dtype == np.bool_ else m
    return mask


def _view2d(a: wp.array, dtype, rows: int, cols: int, row_stride: int, elem_stride: int) -> wp.array:
    v = wp.array(ptr=a.ptr, dtype=dtype, shape=(rows, cols), strides=(row_stride, elem_stride), device=a.device,
                 copy=False)
    v._ref = a
    return v


@cache
def _cpu_lut(C: int, bins: int, lo: int, hi: int) -> wp.array:
    """Output index (c * bins + bin, or -1: not counted) of each (channel, uint8 value), for the CPU kernel."""
    v = np.arange(256, dtype=np.int64) - lo
    inside = (v >= 0) & (v < hi - lo)
    b = np.where(inside, v * bins // (hi - lo), -1)
    lut = np.concatenate([np.where(b >= 0, c * bins + b, -1) for c in range(C)]).astype(np.int32)
    return wp.array(lut, dtype=wp.int32, device="cpu")


#: fewest bytes of image a CPU band counts: a band launch costs tens of microseconds
CPU_BAND_BYTES = 1 << 17


def _rows(a: wp.array, f0: int, f1: int) -> wp.array:
    """Rows ``[f0, f1)`` of a 2-D view (a row stride of 0, a shared mask or a never-read placeholder, stays 0)."""
    v = wp.array(ptr=a.ptr + f0 * a.strides[0], dtype=a.dtype, shape=(f1 - f0, a.shape[1]), strides=a.strides,
                 device=a.device, copy=False)
    v._ref = a
    return v


def _histogram_cpu(img2, words, mask2, has_mask, res, T, C, n, nf, bins, lo, hi, mode, shift, packed, dev):
    """The CPU counts of ``nf`` frames of ``n`` values into ``res``, in bands side by side.

    With at least as many frames as threads (and evenly enough: 4 frames a band, or a multiple of the thread
    count), each band takes whole frames. Otherwise each band takes a range of every frame's uint32 word groups
    (``packed``: uint8 without a mask) or pixels. Every band counts into its own zeroed int64 scratch (uint8 frames:
    ``CPU_REPLICAS`` replicas of each frame's counts), and the scratch is summed into ``res`` afterwards. Counts are
    integers, so the result is the same for every thread count.
    """
    nb = C * bins
    npix = n // C
    if T == wp.uint8:
        reps = _k.CPU_REPLICAS
        gbytes = 12 if C == 3 else 4  # whole pixels in whole uint32 words
        ngroups = n // gbytes if packed and not has_mask else 0
        tail0 = ngroups * gbytes // C  # the pixels after the last whole group, counted singly
        lut = _cpu_lut(C, bins, lo, hi)
        direct = int(mode == _k.MODE_DIRECT and bins == 256)

        def inputs(f0, f1, u0, u1, last, o):
            g = (u0, u1) if ngroups else (0, 0)
            p = ((tail0, npix) if last else (0, 0)) if ngroups else (u0, u1)
            return [_rows(img2, f0, f1), _rows(words, f0, f1), *g, *p, _rows(mask2, f0, f1), has_mask, lut, direct,
                    nb, o]
    else:
        reps = 1
        ngroups = 0

        def inputs(f0, f1, u0, u1, last, o):
            return [_rows(img2, f0, f1), u0, u1, _rows(mask2, f0, f1), has_mask, lo, hi - lo, bins, mode, shift, o]

    units = ngroups if ngroups else npix
    kernel = _k.KERNELS[(T, C)].cpu
    parts = min(parallel.cpu_threads(), max(1, nf * n * np.dtype(wp.dtype_to_numpy(T)).itemsize // CPU_BAND_BYTES))
    if parts > 1 and nf >= parts and (nf % parts == 0 or nf >= 4 * parts):
        cuts = parallel.bands(nf, parts)
        scratch = np.zeros((1, nf, reps * nb), np.int64)
        w = wp.array(scratch[0], dtype=wp.int64, device=dev, copy=False)
        launches = [(f1 - f0, inputs(f0, f1, 0, units, True, _rows(w, f0, f1))) for f0, f1 in cuts]
    else:
        cuts = parallel.bands(units, parts)
        scratch = np.zeros((len(cuts), nf, reps * nb), np.int64)
        launches = [(nf, inputs(0, nf, u0, u1, j == len(cuts) - 1,
                                wp.array(scratch[j], dtype=wp.int64, device=dev, copy=False)))
                    for j, (u0, u1) in enumerate(cuts)]
    if len(launches) > 1:
        parallel.ensure_loaded(kernel, dev)
    parallel.run([partial(wp.launch, kernel, dim=d, inputs=a, device=dev) for d, a in launches])
    # bands and replicas summed in int64: any order gives the same counts
    np.sum(scratch.reshape(-1, nf, reps, nb), axis=(0, 2), out=res.dev.numpy().reshape(nf, nb))


def histogram(image, bins=256, mask=None, *, range=None, out=None, device=None):
    """Exact per-channel histograms of uint8 frames or integer accumulators, as int64 counts.

    Args:
        image: ``(H, W, C)`` with C in {1, 3, 4}, ``(T, H, W, C)`` for T frames, or ``(H, W)``, which
            counts as one channel (C = 1). uint8 frames, or integer accumulators (uint16, uint32,
            int32, e.g. superimposition sums of Eq. 48) with ``range``. Float images raise ``TypeError``
            (convert to uint8, or to an accumulator with a range). Non-contiguous or negatively strided
            arrays are copied to a contiguous one first (host data is copied to the device anyway).
        bins: number of bins, 1 to 65536. For uint8 without ``range`` and ``bins=256`` each value is its
            own bin; other ``bins`` divide [0, 256) evenly: ``bin = v * bins // 256``.
        mask: optional ``(H, W)`` uint8 or bool (``(T, H, W)``, or ``(H, W)`` shared by all frames, for
            a batch): only pixels with ``mask != 0`` are counted, in every channel.
        range: ``(lo, hi)`` integers; required for accumulators, optional for uint8 (default (0, 256)).
            A value v counts in bin ``(v - lo) * bins // (hi - lo)`` when ``lo <= v < hi``; values
            outside [lo, hi) are not counted (np.histogram's bins, but integer-exact, and with hi
            excluded). ``bins > hi - lo`` is allowed: then some bins can never be hit.
        out: optional int64 output of the result's shape (a ``wp.array`` on the launch device, or a
            C-contiguous NumPy array); its contents are overwritten.
        device: see the module docstring.

    Returns:
        int64 counts ``(C, bins)``, or ``(T, C, bins)`` for a batch, in the kind of ``image`` (``out`` itself when
        given).

    Raises:
        TypeError: a float or unsupported image dtype, ``bins`` or ``range`` not integers, a mask that is not
            uint8/bool, ``out`` of another dtype.
        ValueError: a bad image or mask shape, ``bins`` outside 1..65536, a missing or empty ``range``, ``out`` of
            another shape or device.

    With device arrays in and out (``out=`` a ``wp.array``, or ``image`` a ``wp.array``/torch tensor),
    a call is a memset of the output and one kernel launch: no host sync and, with ``out=`` given, no
    allocation, so it can run in a streaming loop or be captured in a CUDA graph (after one warm-up
    call has compiled the kernel).

    Examples:
        >>> import numpy as np
        >>> from relvis_warp import histogram, histogram_peaks
        >>> img = np.zeros((4, 4, 3), np.uint8)
        >>> img[:2, :, 1] = 7
        >>> h = histogram(img, device="cpu")
        >>> h.shape, h.dtype
        ((3, 256), dtype('int64'))
        >>> h[1, [0, 7]].tolist()
        [8, 8]
        >>> bins, counts = histogram_peaks(h, device="cpu")
        >>> bins.tolist(), counts.tolist()
        ([0, 0, 0], [16, 8, 16])
    """
    arg = _read_image(image)
    dt = arg.dtype
    batch, H, W, C = _frame_shape(arg.shape)
    bins = _check_bins(bins)
    lo, hi = _check_range(range, dt)
    args = {"image": (image, (None,) * len(arg.shape))}
    if mask is not None:
        mask = _mask_as_uint8(mask)
        args["mask"] = (mask, (None,) * len(getattr(mask, "shape", np.shape(mask))))
    call = Call(device, args, allow_int=("image", "mask"), primary="image")
    nf = batch[0] if batch else 1
    n = H * W * C
    img = call.args["image"].dev  # contiguous (Call copies non-contiguous data)
    T = wp_scalar(dt)
    isz = dt.itemsize
    img2 = _view2d(img, T, nf, n, n * isz, isz)

    if mask is not None:
        m = call.args["mask"]
        if m.dtype != np.uint8:
            raise TypeError(f"mask: expected uint8 or bool, got {m.dtype}")
        ok = m.shape == (H, W) or (batch and m.shape == (nf, H, W))
        if not ok:
            want = f"({H}, {W})" + (f" or ({nf}, {H}, {W})" if batch else "")
            raise ValueError(f"mask: shape {m.shape} does not match image shape {arg.shape} (expected {want})")
        mask2 = _view2d(m.dev, wp.uint8, nf, H * W, H * W if len(m.shape) == 3 else 0, 1)
        has_mask = 1
    else:
        mask2 = _view2d(img, wp.uint8, 1, 1, 0, 0)  # never read
        has_mask = 0

    res = call.output((C, bins), dtype=np.int64, out=out, batch=batch)
    nb = C * bins
    res.dev.zero_()  # a memset: graph-safe, no host sync
    mode, shift = _mode(dt, lo, hi, bins)
    dev = call.device
    # uint32 words of each frame: a frame's bytes must start 4-aligned
    words_ok = dt == np.uint8 and img.ptr % 4 == 0 and (n % 4 == 0 or nf == 1)
    nw = n // 4 if words_ok else 0
    words = _view2d(img, wp.uint32, nf, nw, n, 4) if nw else _view2d(img, wp.uint32, 1, 1, 0, 0)

    if dev.is_cpu:
        _histogram_cpu(img2, words, mask2, has_mask, res, T, C, n, nf, bins, lo, hi, mode, shift,
                       dt == np.uint8 and nw > 0, dev)
        return res.result()

    out1 = wp.array(ptr=res.dev.ptr, dtype=wp.int64, shape=(nf * nb,), device=dev, copy=False)
    units = nw if nw else n
    bd = _k.BLOCK_DIM
    cap = max(1, dev.sm_count * _BLOCKS_PER_SM // nf)
    nblk = max(1, min(cap, math.ceil(units / (bd * _WORK_PER_THREAD))))
    kernel = _k.KERNELS[(T, C, bins)].tiled
    wp.launch_tiled(kernel, dim=(nf, nblk), block_dim=bd, device=dev,
                    inputs=[img2, words, nw, mask2, has_mask, lo, hi - lo, mode, shift, nblk, out1])
    return res.result()


def histogram_peaks(hist, *, out=None, device=None):
    """The peak of each histogram: the most frequent bin (ties: the lowest bin) and its count (Fig. 15, 25).

    Args:
        hist: counts ``(..., C, bins)`` (e.g. :func:`histogram`'s output), integer dtype.
        out: optional pair ``(positions, heights)`` of int64 ``(..., C)`` outputs, written and returned. NumPy
            outputs with NumPy ``hist`` and ``device=None`` take the NumPy path; otherwise they must be on the launch
            device (contiguous).
        device: NumPy (or list) input with ``device=None`` is computed with NumPy; device arrays
            (``wp.array``, torch) are computed on their device by a small kernel, no host sync.

    Returns:
        ``(positions, heights)``, both int64 of shape ``(..., C)``, in the kind of ``hist`` (``out`` when given).

    Raises:
        TypeError: non-integer counts (int32/int64 only on the device), ``out`` not a pair, or of another dtype.
        ValueError: fewer than two dimensions, an empty histogram, ``out`` of another shape or device.
    """
    if out is not None:
        if not isinstance(out, (tuple, list)) or len(out) != 2:
            raise TypeError(f"out: expected a pair (positions, heights), got {type(out).__name__}")
    host = isinstance(hist, np.ndarray) or not (isinstance(hist, wp.array) or hasattr(hist, "__cuda_array_interface__")
                                                or hasattr(hist, "__dlpack__"))
    if host:
        hist = np.asarray(hist)
    shape = tuple(hist.shape)
    if len(shape) < 2:
        raise ValueError(f"hist: expected shape (..., C, bins), got {shape}")
    if 0 in shape:
        raise ValueError(f"hist: empty histogram of shape {shape}")
    if host:
        if hist.dtype.kind not in "iu":
            raise TypeError(f"hist: expected integer counts, got dtype {hist.dtype}")
        if device is None and (out is None or all(isinstance(o, np.ndarray) for o in out)):
            pos = np.argmax(hist, axis=-1)  # the first maximum: the lowest bin of a tie
            res = pos.astype(np.int64), np.take_along_axis(hist, pos[..., None], -1)[..., 0].astype(np.int64)
            if out is None:
                return res
            for name, o, r in zip(("positions", "heights"), out, res, strict=True):
                if o.shape != r.shape or o.dtype != np.int64:
                    raise ValueError(f"out: {name} must be int64 of shape {r.shape}, got {o.dtype} {o.shape}")
                o[...] = r
            return tuple(out)
        if hist.dtype not in (np.int32, np.int64):
            hist = hist.astype(np.int64)
    call = Call(device, {"hist": (hist, (None,) * len(shape))}, allow_int=("hist",), primary="hist")
    a = call.args["hist"]
    if a.dtype not in (np.int32, np.int64):
        raise TypeError(f"hist: expected int32 or int64 counts on the device, got {a.dtype}")
    rows, bins = math.prod(shape[:-1]), shape[-1]
    isz = a.dtype.itemsize
    h2 = _view2d(a.dev, wp_scalar(a.dtype), rows, bins, bins * isz, isz)
    pos, height = (call.output((), dtype=np.int64, name=name, batch=shape[:-1], out=o)
                   for name, o in zip(("positions", "heights"), out or (None, None), strict=True))
    flat = [wp.array(ptr=o.dev.ptr, dtype=wp.int64, shape=(rows,), device=call.device, copy=False)
            for o in (pos, height)]
    wp.launch(_k.KERNELS[wp_scalar(a.dtype)].peaks, dim=rows, inputs=[h2, *flat], device=call.device)
    return pos.result(), height.result()


__all__ = ["histogram", "histogram_peaks"]
