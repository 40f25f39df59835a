"""Per-pixel frame kernels: superimposition (Eq. 48), sensor intensities and maps (Eq. 55-56), green ratio.

Images are ``(H, W, C)`` uint8 with C in {1, 3, 4} (stacks ``(T, H, W, C)``), channel order as given
(OpenCV's BGR stays BGR). Inputs are NumPy, ``wp.array`` or torch/DLPack arrays; results come back in the
kind of the first array argument, on its device (see ``relvis_warp._arrays``), and every function that returns an
array takes ``out=``. Non-contiguous inputs work through one copy. :func:`green_ratio` is a host summary (a float,
or NumPy for a stack). :class:`Superimposer` and :class:`FramePass` keep their state on the device and hand out
views of it.
"""

from __future__ import annotations

from functools import partial

import numpy as np
import warp as wp

from . import parallel
from ._arrays import Call, Image, get_device, read_arg, row_launch, to_numpy
from .kernels import frame_pass as _fp
from .kernels import sensor_map as _sm
from .kernels import superimpose as _si

DISPLAY_MODES = ("saturate", "mean")
ZERO_POLICIES = {"previous": _sm.ZERO_PREVIOUS, "scale": _sm.ZERO_SCALE, "nan": _sm.ZERO_NAN}
RANGE_POLICIES = {"black": _sm.RANGE_BLACK, "zero": _sm.RANGE_ZERO, "clip": _sm.RANGE_CLIP, "wrap": _sm.RANGE_WRAP}


def accumulator_dtype(k: int) -> np.dtype:
    """The dtype of N_k: uint16 holds k - 1 differences of 255 exactly up to k = 258, uint32 beyond
    (docs/conventions.md).

    Args:
        k: frames superimposed (an int; not validated here).

    Returns:
        ``np.dtype(np.uint16)`` for k <= 258, else ``np.dtype(np.uint32)``.

    Raises:
        Nothing beyond Python's own errors for a ``k`` that does not compare with an int.

    Examples:
        >>> from relvis_warp.frames import accumulator_dtype
        >>> accumulator_dtype(4), accumulator_dtype(300)
        (dtype('uint16'), dtype('uint32'))
    """
    return np.dtype(np.uint16) if k <= 258 else np.dtype(np.uint32)


def _check_k(k, name="k") -> int:
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)):
        raise TypeError(f"{name}: expected an integer number of frames, got {k!r}")
    if k < 1:
        raise ValueError(f"{name}: must be >= 1 (frames superimposed), got {k}")
    return int(k)


def superimpose(frames, k: int | None = None, *, cumulative: bool = False, out=None, device=None):
    """N_k of Eq. 48 over the first ``k`` frames of a stack: the sum of the k - 1 absolute differences.

    Args:
        frames: ``(T, H, W, C)`` uint8, C in {1, 3, 4}.
        k: frames to superimpose, 1 <= k <= T (default T); N_1 = 0.
        cumulative: return every N_1 .. N_T as ``(T, H, W, C)`` instead.
        out: optional output of the result's shape and dtype (on the launch device, contiguous).
        device: the launch device (default: the frames' device, else :func:`relvis_warp.default_device`).

    Returns:
        ``(H, W, C)`` (or ``(T, H, W, C)``) integers: uint16 for k <= 258 (``cumulative``: T <= 258), uint32 beyond;
        exact. In the kind of ``frames`` (``out`` itself when given).

    Raises:
        TypeError: ``frames`` not uint8, ``k`` not an integer, ``out`` of another dtype.
        ValueError: a shape other than ``(T, H, W, C)``, ``k < 1`` or ``k > T``, ``out`` of another shape or device.

    Examples:
        >>> import numpy as np
        >>> from relvis_warp.frames import display, superimpose
        >>> frames = np.stack([np.full((2, 2, 1), v, np.uint8) for v in (10, 30, 25)])
        >>> N = superimpose(frames, device="cpu")
        >>> N.reshape(-1).tolist(), N.dtype
        ([25, 25, 25, 25], dtype('uint16'))
        >>> display(N, 3, "mean", device="cpu").reshape(-1).tolist()
        [13, 13, 13, 13]
    """
    img = Image("frames", frames, device=device, ndims=(4,))
    T = img.shape[0]
    k = T if k is None else _check_k(k)
    if k > T:
        raise ValueError(f"k: {k} frames asked for, the stack has {T}")
    n = img.size // T
    row = img.shape[2] * img.shape[3]
    stack = img.flat.reshape((T, n))
    if cumulative:
        acc = accumulator_dtype(T)
        out, ret = img.empty((T,) + img.shape[1:], acc, out)
        row_launch(_si.KERNELS[wp.dtype_from_numpy(acc)].stack_cumsum, n, row, [stack, out.reshape((T, n))],
                   img.device)
        return ret()
    acc = accumulator_dtype(k)
    out, ret = img.empty(img.shape[1:], acc, out)
    row_launch(_si.KERNELS[wp.dtype_from_numpy(acc)].stack_sum, n, row, [stack, k, out], img.device)
    return ret()


class Superimposer:
    """Sliding-window superimposition of a stream: N_k of the k newest frames, exact, updated per frame.

    ``__init__`` validates and allocates everything; :meth:`update` only launches (one pixel pass and one
    one-thread bookkeeping kernel), never syncs or allocates, and is safe to capture in a CUDA graph when
    given a device frame of the right shape. Until k frames have arrived, N is over the frames so far.

    Args:
        shape: frame shape ``(H, W, C)``, C in {1, 3, 4}.
        k: window length in frames (k - 1 differences), >= 1.
        device: where the state lives (default :func:`relvis_warp.default_device`).
        dtype: accumulator dtype (default :func:`accumulator_dtype` (k)); must hold 255 (k - 1).

    Raises:
        TypeError: ``k`` not an integer, ``dtype`` not uint16 or uint32.
        ValueError: a bad ``shape``, ``k < 1``, a ``dtype`` too narrow for the window, an unknown ``device``.

    Examples:
        >>> import numpy as np
        >>> from relvis_warp import Superimposer
        >>> s = Superimposer((2, 2, 1), k=3, device="cpu")
        >>> for v in (10, 30, 25):
        ...     N = s.update(np.full((2, 2, 1), v, np.uint8))
        ...
        >>> N.numpy().tolist()
        [25, 25, 25, 25]
        >>> s.frames_seen
        3
    """

    def __init__(self, shape, k: int, device=None, dtype=None):
        shape = tuple(int(s) for s in shape)
        if len(shape) != 3 or shape[2] not in (1, 3, 4) or min(shape) < 1:
            raise ValueError(f"shape: expected (H, W, C) with C in (1, 3, 4) and H, W >= 1, got {shape}")
        self.k = _check_k(k)
        self.shape = shape
        self.device = get_device(device)
        self.dtype = np.dtype(dtype) if dtype is not None else accumulator_dtype(self.k)
        if self.dtype not in (np.dtype(np.uint16), np.dtype(np.uint32)):
            raise TypeError(f"dtype: expected uint16 or uint32, got {self.dtype}")
        if 255 * (self.k - 1) > np.iinfo(self.dtype).max:
            raise ValueError(f"dtype: {self.dtype} cannot hold 255 * (k - 1) = {255 * (self.k - 1)}; use uint32")
        self.n = int(np.prod(shape))
        self._row = shape[1] * shape[2]
        self._wdt = wp.dtype_from_numpy(self.dtype)
        self._kern = _si.KERNELS[self._wdt]
        self._bookkeeping = _si.KERNELS[()]
        d = self.device
        self.state = wp.zeros(_si.STATE_SIZE, dtype=wp.int32, device=d)
        self.prev = wp.zeros(self.n, dtype=wp.uint8, device=d)
        self.ring = wp.zeros((self.k - 1, self.n), dtype=wp.uint8, device=d)
        self.acc = wp.zeros(self.n, dtype=self._wdt, device=d)
        self._frame = wp.empty(self.n, dtype=wp.uint8, device=d)  # staging for host frames
        self._view = wp.empty(self.n, dtype=wp.uint8, device=d)

    def reset(self) -> None:
        """Forget every frame (graph-safe: one launch).

        Returns:
            None.

        Raises:
            Nothing beyond Warp's launch errors.
        """
        wp.launch(self._bookkeeping.window_reset, dim=1, inputs=[self.state], device=self.device)

    def _frame_array(self, frame) -> wp.array:
        return _stream_frame(frame, self.shape, self.n, self.device, self._frame)

    def update(self, frame) -> wp.array:
        """Add one frame to the window.

        Args:
            frame: ``(H, W, C)`` uint8 of the stream's shape: a contiguous device array is read in place, a NumPy
                frame is wrapped (CPU) or copied into a preallocated staging buffer; anything else is validated and
                copied.

        Returns:
            The accumulator N, a flat ``(H * W * C,)`` uint16/uint32 device array (the state itself; see :attr:`N`).

        Raises:
            TypeError: a frame of another dtype.
            ValueError: a frame of another shape.
        """
        f = self._frame_array(frame)
        row_launch(self._kern.window_step, self.n, self._row, [f, self.state, self.prev, self.ring, self.acc],
                   self.device)
        wp.launch(self._bookkeeping.window_advance, dim=1, inputs=[self.state, self.k - 1], device=self.device)
        return self.acc

    @property
    def N(self) -> wp.array:
        """The current N_k as a ``(H, W, C)`` device array (a view of the state, valid until the next update)."""
        return self.acc.reshape(self.shape)

    @property
    def frames_seen(self) -> int:
        """Frames since the start or the last reset (reads one integer back: a sync)."""
        return int(self.state.numpy()[0])

    def display(self, mode: str = "saturate") -> wp.array:
        """A uint8 view of N.

        Args:
            mode: ``"saturate"`` clips at 255, ``"mean"`` divides by the window's k - 1 differences (rounded half
                up), i.e. the mean absolute difference.

        Returns:
            ``(H, W, C)`` uint8 device array (a buffer of the object, rewritten by the next call).

        Raises:
            ValueError: an unknown ``mode``.
        """
        if mode not in DISPLAY_MODES:
            raise ValueError(f"mode: expected one of {DISPLAY_MODES}, got {mode!r}")
        row_launch(self._kern.display, self.n, self._row,
                   [self.acc, DISPLAY_MODES.index(mode), *_display_args(self.k, self._wdt), self._view], self.device)
        return self._view.reshape(self.shape)


def _stream_frame(frame, shape, n, device, staging: wp.array) -> wp.array:
    """One frame of a stream as a flat uint8 device array, without allocating: a device array is viewed, a NumPy
    frame is wrapped (CPU) or copied into the preallocated ``staging`` buffer (CUDA); anything else is validated
    by :class:`Image` (with its typed errors) and copied into ``staging``."""
    if isinstance(frame, wp.array) and frame.device == device and frame.dtype == wp.uint8 and frame.is_contiguous \
            and frame.size == n and (frame.ndim == 1 or tuple(frame.shape) == shape):
        return frame.reshape((n,))
    if isinstance(frame, np.ndarray) and frame.dtype == np.uint8 and frame.shape == shape:
        if device.is_cpu and frame.flags.c_contiguous:
            return wp.array(frame.reshape(n), dtype=wp.uint8, device=device, copy=False)
        staging.assign(np.ascontiguousarray(frame).reshape(n))
        return staging
    img = Image("frame", frame, device=device)
    if img.shape != shape:
        raise ValueError(f"frame: shape {img.shape} does not match the stream's {shape}")
    if img.kind != "numpy" and img.flat.device == device:
        return img.flat
    wp.copy(staging, img.flat)
    return staging


def _display_args(k: int, wdt) -> tuple:
    """The display kernels' (denom, half, magic) for a window of k frames."""
    den = max(k - 1, 1)
    return wdt(den), wp.uint32(den // 2), wp.uint64(_si.magic16(den))


def display(N, k: int, mode: str = "saturate", *, out=None, device=None):
    """A uint8 view of an accumulator N_k: ``"saturate"`` (min(N, 255)) or ``"mean"`` (N / (k - 1), rounded half up).

    Args:
        N: ``(H, W, C)`` or ``(T, H, W, C)`` uint16/uint32 (e.g. :func:`superimpose`'s result).
        k: the frames N was summed over (k - 1 differences), >= 1.
        mode: ``"saturate"`` or ``"mean"``.
        out: optional uint8 output of N's shape (on the launch device, contiguous).
        device: the launch device (default: N's device, else :func:`relvis_warp.default_device`).

    Returns:
        uint8 of N's shape, in the kind of ``N`` (``out`` itself when given).

    Raises:
        TypeError: N not uint16/uint32, ``k`` not an integer, ``out`` of another dtype.
        ValueError: an unknown ``mode``, ``k < 1``, a bad shape, ``out`` of another shape or device.
    """
    if mode not in DISPLAY_MODES:
        raise ValueError(f"mode: expected one of {DISPLAY_MODES}, got {mode!r}")
    k = _check_k(k)
    img = Image("N", N, device=device, ndims=(3, 4), channels=(), dtypes=(np.uint16, np.uint32))
    out, ret = img.empty(img.shape, np.uint8, out)
    wdt = wp.dtype_from_numpy(img.dtype)
    row_launch(_si.KERNELS[wdt].display, img.size, img.shape[-2] * img.shape[-1],
               [img.flat, DISPLAY_MODES.index(mode), *_display_args(k, wdt), out], img.device)
    return ret()


# -- sensor intensities and maps ------------------------------------------------------------------

def _policy(value, table, name):
    if value not in table:
        raise ValueError(f"{name}: expected one of {tuple(table)}, got {value!r}")
    return table[value]


def _scale(delta) -> float:
    delta = float(delta)
    if not np.isfinite(delta) or delta <= 0:
        raise ValueError(f"delta: must be a positive finite number, got {delta}")
    return 128.0 / delta


def _samples(name, value) -> np.ndarray:
    a = read_arg(name, value, ())
    host = to_numpy(a.value if a.kind != "python" else a.host).astype(np.float64)
    bad = ~np.isfinite(host)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(f"{name}: {int(bad.sum())} sample(s) are NaN or infinite; first at index {idx}: "
                         f"{host[idx]}")
    return host


def sensor_intensity(prev, cur, delta: float = 128.0, *, zero: str = "previous", out_of_range: str = "black",
                     previous=None, eps: float = 1e-12, out=None, device=None):
    """Eq. 55: lambda per sensor axis from the samples at frames n-1 and n.

    ``lambda = scale * (1 - (s[n-1] - s[n]) / (s[n-1] + s[n]))`` with ``scale = 128 / delta``.

    Args:
        prev: the samples at frame n-1, ``(..., A)`` (any SI unit; the ratio is unitless), finite.
        cur: the samples at frame n, broadcasting with ``prev``, finite.
        delta: the paper's working-range parameter (default 128: scale 1), positive.
        zero: when ``|s[n-1] + s[n]| < eps``: ``"previous"`` (``previous`` if given and finite, else scale),
            ``"scale"`` or ``"nan"``.
        out_of_range: lambda outside [0, 255]: ``"black"`` (default, the paper's "the sensor map remains black":
            lambda is returned as computed and its table, :func:`sensor_lut`, is all 0), ``"zero"`` (lambda = 0,
            whose map is I/2, not black), ``"clip"`` or ``"wrap"`` (mod 256, so into [0, 256); the table of Eq. 56
            clamps its output to 255).
        previous: the previous frame's lambda ``(..., A)`` for the ``"previous"`` policy.
        eps: the zero-denominator threshold.
        out: optional float64 output of the broadcast shape (on the launch device, contiguous).
        device: the launch device (default: ``prev``'s device, else :func:`relvis_warp.default_device`).

    Returns:
        lambda, float64 of the broadcast shape of ``prev`` and ``cur``, in the kind of ``prev`` (NumPy for NumPy or
        Python input; ``out`` itself when given). The samples are read on the host (a sync for device samples).

    Raises:
        TypeError: samples that are not numbers, ``out`` of another dtype.
        ValueError: non-finite samples, shapes that do not broadcast, a bad ``delta``, an unknown policy, ``out``
            of another shape or device.

    Examples:
        >>> import numpy as np
        >>> from relvis_warp import sensor_intensities, sensor_intensity
        >>> print(np.round(sensor_intensity(np.array([1.0, 2.0]), np.array([1.5, 2.0]), device="cpu"), 3))
        [1.2 1. ]
        >>> sensor_intensities(np.array([[1.0], [1.5], [2.0]]), device="cpu").shape
        (2, 1)
    """
    scale = _scale(delta)
    zp = _policy(zero, ZERO_POLICIES, "zero")
    rp = _policy(out_of_range, RANGE_POLICIES, "out_of_range")
    sp, sc = _samples("prev", prev), _samples("cur", cur)
    try:
        shape = np.broadcast_shapes(sp.shape, sc.shape)
    except ValueError:
        raise ValueError(f"prev {sp.shape} and cur {sc.shape} do not broadcast") from None
    pv = np.full(shape, np.nan) if previous is None else np.broadcast_to(to_numpy(previous).astype(np.float64), shape)
    call = Call(device, {"prev": (prev, ())}, allow_int=("prev",))  # the result's kind and device are prev's
    res = call.output((), dtype=np.float64, out=out, batch=shape)
    dev, n = call.device, int(np.prod(shape))
    if n:
        arrs = [wp.array(np.ascontiguousarray(np.broadcast_to(a, shape)).ravel(), dtype=wp.float64, device=dev)
                for a in (sp, sc, pv)]
        wp.launch(_sm.KERNELS[()].intensity_pairs, dim=n, inputs=[*arrs, scale, eps, zp, rp, res.dev.reshape((n,))],
                  device=dev)
    return res.result()


def sensor_intensities(samples, delta: float = 128.0, *, zero: str = "previous", out_of_range: str = "black",
                       eps: float = 1e-12, out=None, device=None):
    """Eq. 55 along a sequence: lambda for each consecutive pair of ``samples``.

    The ``"previous"`` policy carries the last finite lambda of each axis along the sequence (scale at the start).

    Args:
        samples: ``(N, A)`` samples (N frames, A axes), finite.
        delta, zero, out_of_range, eps: as :func:`sensor_intensity`.
        out: optional float64 ``(N - 1, A)`` output (on the launch device, contiguous).
        device: the launch device (default: the samples' device, else :func:`relvis_warp.default_device`).

    Returns:
        lambda ``(N - 1, A)`` float64 (``(0, A)`` for N < 2), in the kind of ``samples`` (``out`` when given).

    Raises:
        TypeError: samples that are not numbers, ``out`` of another dtype.
        ValueError: a shape other than ``(N, A)``, non-finite samples, a bad ``delta``, an unknown policy, ``out``
            of another shape or device.
    """
    s = _samples("samples", samples)
    if s.ndim != 2:
        raise ValueError(f"samples: expected shape (N, A), got {s.shape}")
    scale = _scale(delta)
    zp = _policy(zero, ZERO_POLICIES, "zero")
    rp = _policy(out_of_range, RANGE_POLICIES, "out_of_range")
    n, a = s.shape
    call = Call(device, {"samples": (samples, ())}, allow_int=("samples",))
    res = call.output((), dtype=np.float64, out=out, batch=(max(n - 1, 0), a))
    dev = call.device
    if n >= 2 and a:
        wp.launch(_sm.KERNELS[()].intensity_sequence, dim=a,
                  inputs=[wp.array(np.ascontiguousarray(s), dtype=wp.float64, device=dev), scale, eps, zp, rp,
                          wp.full(a, np.nan, dtype=wp.float64, device=dev), res.dev.reshape((n - 1, a))], device=dev)
    return res.result()


def _lambdas(lam) -> np.ndarray:
    """lambda per map as a host ``(M,)`` float64 array (a scalar is one map)."""
    host = np.atleast_1d(to_numpy(lam).astype(np.float64))
    if host.ndim != 1:
        raise ValueError(f"lam: expected shape (M,), got {host.shape}")
    return host


def _range_code(out_of_range) -> int:
    """The kernel code of a table's out-of-range policy (None: the lambda as given)."""
    return _sm.RANGE_AS_GIVEN if out_of_range is None else _policy(out_of_range, RANGE_POLICIES, "out_of_range")


def _fill_lut(lam: np.ndarray, lut: wp.array, device, rp: int) -> None:
    """The Eq. 56 tables of the host lambdas ``lam`` ``(M,)`` under range policy code ``rp`` into the ``(M, 256)``
    uint8 device array ``lut``."""
    if lam.size:
        wp.launch(_sm.KERNELS[()].lut, dim=(lam.size, 256),
                  inputs=[wp.array(lam, dtype=wp.float64, device=device), rp, lut], device=device)


def sensor_lut(lam, *, out_of_range: str | None = "black", out=None, device=None):
    """The Eq. 56 table of each lambda: row m maps a byte value to its map value.

    Args:
        lam: lambda per map ``(M,)`` (a scalar is one map); NaN gives a table of zeros.
        out_of_range: the policy of :func:`sensor_intensity` for a lambda outside [0, 255]: ``"black"`` (default:
            a table of zeros, the paper's black map), ``"zero"``, ``"clip"``, ``"wrap"``; None: the table of the
            lambda as given (Eq. 56 clamps its output to [0, 255]).
        out: optional ``(M, 256)`` uint8 output (on the launch device, contiguous).
        device: the launch device (default: ``lam``'s device, else :func:`relvis_warp.default_device`).

    Returns:
        ``(M, 256)`` uint8, in the kind of ``lam`` (NumPy for NumPy or Python input; ``out`` itself when given).

    Raises:
        TypeError: ``lam`` not numbers, ``out`` of another dtype.
        ValueError: ``lam`` of more than one dimension, ``out`` of another shape or device, an unknown policy.
    """
    rp = _range_code(out_of_range)
    host = _lambdas(lam)
    call = Call(device, {"lam": (lam, ())}, allow_int=("lam",))
    res = call.output((), dtype=np.uint8, out=out, batch=(host.size, 256))
    _fill_lut(host, res.dev.reshape((host.size, 256)), call.device, rp)
    return res.result()


def sensor_map(image, lam, *, out_of_range: str | None = "black", out=None, device=None):
    """Eq. 56: one uint8 sensor map per lambda, each over all channels of ``image``.

    Args:
        image: ``(H, W, C)`` uint8, C in {1, 3, 4}.
        lam: lambda per map ``(M,)`` (e.g. the three axes of one sensor from :func:`sensor_intensity`, or the
            accelerometer, gyroscope, magnetometer and time axes together: one pass writes them all); read on the
            host.
        out_of_range: as :func:`sensor_lut` (default ``"black"``: the map of a lambda outside [0, 255] is 0).
        out: optional ``(M, H, W, C)`` uint8 output (on the launch device, contiguous).
        device: the launch device (default: the image's device, else :func:`relvis_warp.default_device`).

    Returns:
        ``(M, H, W, C)`` uint8 in the image's kind (``out`` itself when given).

    Raises:
        TypeError: an image that is not uint8, ``lam`` not numbers, ``out`` of another dtype.
        ValueError: a bad image shape, ``lam`` of more than one dimension, ``out`` of another shape or device, an
            unknown policy.
    """
    rp = _range_code(out_of_range)
    img = Image("image", image, device=device)
    host = _lambdas(lam)
    lut = wp.empty((host.size, 256), dtype=wp.uint8, device=img.device)
    _fill_lut(host, lut, img.device, rp)
    return _apply(img, lut, out)


def apply_lut(image, lut, *, out=None, device=None):
    """Sensor maps from their tables (:func:`sensor_lut`): ``out[m] = lut[m][image]``, every channel alike.

    :func:`sensor_map` is this with the tables of its lambdas. With device arrays in and ``out``, a call only
    launches (no allocation, no host sync): it can be captured in a CUDA graph.

    Args:
        image: ``(H, W, C)`` uint8, C in {1, 3, 4}.
        lut: ``(M, 256)`` uint8 tables (host data is copied to the launch device).
        out: optional ``(M, H, W, C)`` uint8 output (on the launch device, contiguous).
        device: the launch device (default: the image's device, else the tables', else
            :func:`relvis_warp.default_device`).

    Returns:
        ``(M, H, W, C)`` uint8 in the image's kind (``out`` itself when given).

    Raises:
        TypeError: an image or tables that are not uint8, ``out`` of another dtype.
        ValueError: a bad image or table shape, arguments on different devices, ``out`` of another shape or device.

    Examples:
        >>> import numpy as np
        >>> from relvis_warp import apply_lut, map_histograms, histogram, sensor_lut
        >>> lut = sensor_lut(np.array([64.0, 128.0]), device="cpu")
        >>> lut.shape, lut.dtype
        ((2, 256), dtype('uint8'))
        >>> img = np.full((2, 2, 3), 100, np.uint8)
        >>> maps = apply_lut(img, lut, device="cpu")
        >>> maps.shape
        (2, 2, 2, 3)
        >>> map_histograms(histogram(img, device="cpu"), lut, device="cpu").shape
        (2, 3, 256)
    """
    t = read_arg("lut", lut, (256,), allow_int=True)
    if t.dtype != np.uint8 or len(t.shape) != 2:
        raise TypeError(f"lut: expected (M, 256) uint8, got {t.shape} {t.dtype}")
    img = Image("image", image, device=device if device is not None else t.device)
    if t.dev is not None:
        if t.device != str(img.device):
            raise ValueError(f"lut: is on {t.device}, the image on {img.device}")
        table = t.dev if t.dev.is_contiguous else t.dev.contiguous()
    else:
        table = wp.array(np.ascontiguousarray(t.host), dtype=wp.uint8, device=img.device)
    return _apply(img, table, out)


def _apply(img: Image, lut: wp.array, out):
    """The maps of ``img`` through the ``(M, 256)`` device tables ``lut``, in the image's kind."""
    m = lut.shape[0]
    dst, ret = img.empty((m,) + img.shape, np.uint8, out)
    _gather(img.flat, lut, dst.reshape((m, img.size)), img.shape[1] * img.shape[2], img.device)
    return ret()


def _gather(flat: wp.array, lut: wp.array, out2: wp.array, row: int, device) -> None:
    """out2[j] = lut[j][flat] for every map j: the word kernel on CUDA (4-aligned data), else the byte kernel."""
    dev = get_device(device)
    n, m = flat.size, lut.shape[0]
    if n == 0 or m == 0:
        return
    if dev.is_cpu or n % 4 or flat.ptr % 4 or out2.ptr % 4:
        row_launch(_sm.KERNELS[()].gather_maps, n, row, [flat, lut, out2], dev)
        return
    nw = n // 4
    bd = _sm.GATHER_BLOCK
    # one wave of persistent blocks (a grid-stride loop), fewer for small images
    nblk = max(1, min(dev.sm_count * _sm.GATHER_BLOCKS_PER_SM, (nw + bd - 1) // bd))
    for m0 in range(0, m, _sm.GATHER_MAPS):
        wp.launch_tiled(_sm.KERNELS[()].gather_words, dim=[nblk], block_dim=bd, device=dev,
                        inputs=[flat, n, nw, lut, m0, min(_sm.GATHER_MAPS, m - m0), out2, nblk])


def map_histograms(hist, lut, *, out=None, device=None):
    """Histograms of sensor maps from the image's histogram, with no pixel pass (a map value depends on one byte).

    Args:
        hist: the image's histogram ``(C, 256)`` int64 (e.g. :func:`relvis_warp.histogram`'s).
        lut: the maps' tables ``(M, 256)`` uint8 (:func:`sensor_lut`).
        out: optional ``(M, C, 256)`` int64 output (on the launch device, contiguous).
        device: the launch device (default: the arguments' device, else :func:`relvis_warp.default_device`).

    Returns:
        ``(M, C, 256)`` int64 counts, in the kind of ``hist`` (``out`` itself when given).

    Raises:
        TypeError: ``hist`` not ``(C, 256)`` int64 or ``lut`` not ``(M, 256)`` uint8, ``out`` of another dtype.
        ValueError: trailing dimensions other than 256, arguments on different devices, ``out`` of another shape or
            device.
    """
    h = read_arg("hist", hist, (None, 256), allow_int=True)
    t = read_arg("lut", lut, (256,), allow_int=True)
    if h.dtype != np.int64 or len(h.shape) != 2:
        raise TypeError(f"hist: expected (C, 256) int64, got {h.shape} {h.dtype}")
    if t.dtype != np.uint8 or len(t.shape) != 2:
        raise TypeError(f"lut: expected (M, 256) uint8, got {t.shape} {t.dtype}")
    call = Call(device, {"hist": (hist, (None, 256)), "lut": (lut, (256,))}, allow_int=("hist", "lut"),
                primary="hist")
    m, c = t.shape[0], h.shape[0]
    res = call.output((c, 256), dtype=np.int64, out=out, batch=(m,))
    wp.launch(_sm.KERNELS[()].map_histograms, dim=(m, c), device=call.device,
              inputs=[call.args["hist"].dev, call.args["lut"].dev, res.dev.reshape((m, c, 256))])
    return res.result()


def green_ratio(maps, order: str = "bgr", *, device=None):
    """The share of pixels whose green channel is the strict maximum of the colour channels (Fig. 28).

    A host summary: the counts are read back (a sync), and the result is a Python float or a NumPy array whatever
    the input's kind.

    Args:
        maps: ``(H, W, C)`` or ``(M, H, W, C)`` uint8 with C in {3, 4}.
        order: the channels' names (``"bgr"``, ``"rgb"``, ``"bgra"``, ``"rgba"``; alpha never competes).
        device: the launch device (default: the maps' device, else :func:`relvis_warp.default_device`).

    Returns:
        float64 ratio in [0, 1]: a float for one image, a NumPy ``(M,)`` for a stack. A pixel whose green ties
        another channel does not count.

    Raises:
        TypeError: maps that are not uint8.
        ValueError: an unknown ``order`` or one that does not name the channels, a bad shape or channel count.

    Examples:
        >>> import numpy as np
        >>> from relvis_warp import green_ratio
        >>> maps = np.zeros((1, 2, 2, 3), np.uint8)
        >>> maps[0, 0, :, 1] = 200
        >>> print(np.round(green_ratio(maps, device="cpu"), 3))
        [0.5]
    """
    if order not in ("bgr", "rgb", "bgra", "rgba"):
        raise ValueError(f"order: expected 'bgr', 'rgb', 'bgra' or 'rgba', got {order!r}")
    img = Image("maps", maps, device=device, ndims=(3, 4), channels=(3, 4))
    if len(order) != img.shape[-1]:
        raise ValueError(f"order: {order!r} names {len(order)} channels, the image has {img.shape[-1]}")
    stack = len(img.shape) == 4
    m = img.shape[0] if stack else 1
    h, w, c = img.shape[-3:]
    npix = h * w
    g, d = order.index("g"), img.device
    if d.is_cpu:
        # row bands side by side, each counting into its own row of ``counts`` (summed in band order)
        parts = parallel.bands(h)
        counts = wp.zeros((len(parts), m), dtype=wp.int64, device=d)
        kernel = _sm.KERNELS[()].green_count
        parallel.ensure_loaded(kernel, d)
        parallel.run([partial(wp.launch, kernel, dim=(m, r1 - r0), device=d,
                              inputs=[img.flat, npix, c, g, counts[j], r0 * w, w]) for j, (r0, r1) in enumerate(parts)])
        ratio = counts.numpy().sum(0) / npix
    else:
        counts = wp.zeros(m, dtype=wp.int64, device=d)
        chunk = 64
        wp.launch(_sm.KERNELS[()].green_count, dim=(m, (npix + chunk - 1) // chunk),
                  inputs=[img.flat, npix, c, g, counts, 0, chunk], device=d)
        ratio = counts.numpy() / npix
    return ratio if stack else float(ratio[0])


class FramePass:
    """One fused pass per frame: sliding-window N_k, sensor maps, histograms and green counts.

    ``__init__`` validates and allocates every buffer; :meth:`update` only launches (no host sync, no allocation;
    CUDA-graph capturable with device ``frame`` and ``samples``: two kernels on CUDA, three on the CPU). Results
    stay on the device until :meth:`results` reads them back.

    Per frame, with M map axes (e.g. accelerometer x, y, z, gyroscope x, y, z, ..., time):

    - ``N``: N_k of the k newest frames ``(H, W, C)`` (exact, :func:`accumulator_dtype`), as :class:`Superimposer`;
    - ``lam``: lambda per axis ``(M,)`` from the previous and current samples (Eq. 55, policies as
      :func:`sensor_intensity`; the first frame of a stream, which has no previous sample, gets ``scale``, whose table
      under ``"black"`` is all 0 when it is outside [0, 255]); ``lut`` holds each axis's table (:func:`sensor_lut`
      with the same ``out_of_range``);
    - ``maps``: ``(M, H, W, C)`` uint8 map images (Eq. 56), written only when ``write_maps`` is true;
    - ``view``: N_k's uint8 view ``(H, W, C)`` (exactly :func:`display` ``(N, k, display)``), only when
      ``write_view`` is true;
    - ``hist``: the frame's ``(C, 256)`` int64 histogram; ``hist_N``: the histogram of N_k's uint8 view
      (``display`` mode); ``map_hist``: ``(M, C, 256)`` map histograms (through the tables, no pixel pass);
    - ``green``: ``(M,)`` int64 pixel counts whose green value is the strict maximum in each map (C >= 3).

    Public read-only attributes: ``shape``, ``k``, ``n_maps``, ``write_maps``, ``write_view``, ``display_mode``,
    ``device``, ``dtype`` (of N), ``n`` (bytes a frame), ``npix``, and the result arrays above (``lut``: the
    ``(M, 256)`` tables of the frame). Every result array is allocated once: views of them stay valid.

    Args:
        shape: ``(H, W, C)``, C in {1, 3, 4}.
        k: superimposition window in frames (>= 1).
        n_maps: number of map axes M (0..16).
        write_maps: also write the map images (the histograms and green counts never need them).
        write_view: also write N_k's uint8 view (the byte ``hist_N`` counts; no extra read).
        delta, zero, out_of_range, eps: Eq. 55 settings as in :func:`sensor_intensity`.
        display: ``"saturate"`` or ``"mean"``: the uint8 view of N_k that ``hist_N`` counts and ``view`` holds.
        order: channel names for the green test (``"bgr"``, ``"rgb"``, ``"bgra"``, ``"rgba"``; ignored for C = 1).
        threads: CPU only: the row bands run side by side (default :func:`relvis_warp.cpu_threads`, read now).
        device: where the state lives (default :func:`relvis_warp.default_device`).

    Raises:
        TypeError: ``k`` not an integer.
        ValueError: a bad ``shape``, ``k < 1``, ``n_maps`` outside 0..16, an unknown ``display``, ``order``,
            policy or ``device``, a bad ``delta`` or ``threads``.

    Examples:
        >>> import numpy as np
        >>> import relvis_warp as rv
        >>> fp = rv.FramePass((4, 6, 3), k=2, n_maps=1, device="cpu")
        >>> frame = np.zeros((4, 6, 3), np.uint8)
        >>> frame[..., 1] = 200  # a green frame
        >>> for s in (1.0, 1.0, 1.2):  # one sensor axis, one sample a frame
        ...     fp.update(frame, np.array([s]))
        >>> r = fp.results()
        >>> r["hist"].shape, int(r["hist"][1, 200]), r["map_hist"].shape, r["green"].tolist()
        ((3, 256), 24, (1, 3, 256), [24])
        >>> np.round(r["lam"], 3).tolist()
        [1.091]
    """

    def __init__(self, shape, k: int = 2, *, n_maps: int = 0, write_maps: bool = False, write_view: bool = False,
                 delta: float = 128.0, zero: str = "previous", out_of_range: str = "black", eps: float = 1e-12,
                 display: str = "saturate", order: str = "bgr", threads: int | None = None, device=None,
                 _tiled_on_cpu: bool = False,
                 _block_dim: int | None = None, _blocks_per_sm: int | None = None, _replicas: int | None = None):
        shape = tuple(int(s) for s in shape)
        if len(shape) != 3 or shape[2] not in (1, 3, 4) or min(shape) < 1:
            raise ValueError(f"shape: expected (H, W, C) with C in (1, 3, 4) and H, W >= 1, got {shape}")
        if isinstance(n_maps, bool) or not isinstance(n_maps, (int, np.integer)) or not 0 <= n_maps <= _fp.MAX_MAPS:
            raise ValueError(f"n_maps: expected an integer in [0, {_fp.MAX_MAPS}], got {n_maps!r}")
        if display not in DISPLAY_MODES:
            raise ValueError(f"display: expected one of {DISPLAY_MODES}, got {display!r}")
        if order not in ("bgr", "rgb", "bgra", "rgba"):
            raise ValueError(f"order: expected 'bgr', 'rgb', 'bgra' or 'rgba', got {order!r}")
        self._shape, self._k, self._n_maps = shape, _check_k(k), int(n_maps)
        self._write_maps, self._write_view = bool(write_maps), bool(write_view)
        self._scale = _scale(delta)
        self._zp = _policy(zero, ZERO_POLICIES, "zero")
        self._rp = _policy(out_of_range, RANGE_POLICIES, "out_of_range")
        self._eps = float(eps)
        self._mode = DISPLAY_MODES.index(display)
        h, w, c = shape
        self._g = order.index("g") if c >= 3 else -1
        self._device = get_device(device)
        self._dtype = accumulator_dtype(self._k)
        self._wdt = wp.dtype_from_numpy(self._dtype)
        self._denom = self._wdt(max(self._k - 1, 1))
        self._n = h * w * c
        self._npix = h * w
        n, d, m, mm = self._n, self._device, self._n_maps, max(self._n_maps, 1)
        # rows of the ring and the map images start 4-aligned (the CUDA pass reads and writes them as words)
        self._stride = (n + 3) // 4 * 4
        self.state = wp.zeros(_fp.PASS_STATE, dtype=wp.int32, device=d)
        self.prev = wp.zeros(n, dtype=wp.uint8, device=d)
        self._ring = wp.zeros((self._k - 1, self._stride), dtype=wp.uint8, device=d)
        self.acc = wp.zeros(n, dtype=self._wdt, device=d)
        self._frame = wp.empty(n, dtype=wp.uint8, device=d)
        self._cur_s = wp.zeros(mm, dtype=wp.float64, device=d)
        self._prev_s = wp.zeros(mm, dtype=wp.float64, device=d)
        self._prev_lam = wp.full(mm, np.nan, dtype=wp.float64, device=d)
        self.lam = wp.zeros(mm, dtype=wp.float64, device=d)
        self.lut = wp.zeros((m, 256), dtype=wp.uint8, device=d)
        self._maps = wp.zeros((m if self._write_maps else 0, self._stride), dtype=wp.uint8, device=d)
        self._view = wp.zeros(n if self._write_view else 0, dtype=wp.uint8, device=d)
        self.hist = wp.zeros((c, 256), dtype=wp.int64, device=d)
        self.hist_N = wp.zeros((c, 256), dtype=wp.int64, device=d)
        self.map_hist = wp.zeros((m, c, 256), dtype=wp.int64, device=d)
        self.green = wp.zeros(mm, dtype=wp.int64, device=d)
        self._threads = parallel.cpu_threads() if threads is None else parallel.check_count(threads, "threads")
        self._tiled = not d.is_cpu or _tiled_on_cpu
        if self._tiled:
            self._setup_tiled(_block_dim, _blocks_per_sm, _replicas)
        else:
            self._setup_bands()

    def _setup_bands(self):
        """CPU: the frame's rows in bands (one per CPU thread, :func:`relvis_warp.parallel.bands`), each band a
        recorded launch with its own partial counters, then ``_joint`` and ``_end`` sum them in band order (so
        every result is independent of the thread count)."""
        d, (h, w, c), m = self._device, self._shape, self._n_maps
        mm = max(m, 1)
        parts = parallel.bands(h, self._threads)
        nb = len(parts)
        self._green_on = int(c >= 3 and m > 0)
        nj = _fp.JOINT_REPLICAS * _fp.JOINT_BINS if self._green_on else 1
        nh = _fp.HIST_REPLICAS * c * 256
        self._hist32 = wp.zeros((nb, nh), dtype=wp.int32, device=d)
        self._histn32 = wp.zeros((nb, nh), dtype=wp.int32, device=d)
        self._j1 = wp.zeros((nb, nj), dtype=wp.int32, device=d)
        self._j2 = wp.zeros((nb, nj), dtype=wp.int32, device=d)
        self._bflags = wp.zeros((nb, _fp.BAND_FLAGS), dtype=wp.int32, device=d)
        self._e1 = wp.zeros((256, 257) if self._green_on else (1, 1), dtype=wp.int32, device=d)
        self._f2 = wp.zeros((256, 256) if self._green_on else (1, 1), dtype=wp.int32, device=d)
        kern, frame = _fp.KERNELS[(self._wdt, c)].band, _fp.KERNELS[()]
        for k in (kern, frame.begin):
            parallel.ensure_loaded(k, d)
        row = w * c
        _, half, magic = _display_args(self._k, self._wdt)
        self._bands = parallel.BandLaunches([[wp.launch(kern, dim=1, device=d, record_cmd=True, inputs=[
            self._frame, r0 * row, r1 * row, self._green_on, self.state, self.prev, self._ring, self.acc, self.lut, m,
            int(self.write_maps), self._maps, self._mode, self._denom, half, magic, int(self.write_view), self._view,
            self._hist32[j], self._histn32[j], self._j1[j], self._j2[j], self._bflags[j]])] for j, (r0, r1) in
            enumerate(parts)])
        self._begin_cmd = wp.launch(frame.begin, dim=(mm, 256), device=d, record_cmd=True, inputs=[
            self._prev_s, self._cur_s, self._prev_lam, self.state, self._scale, self._eps, self._zp, self._rp,
            self.lam, self.lut]) if m else None
        self._joint_cmd = wp.launch(frame.joint, dim=256, device=d, record_cmd=True, inputs=[
            self._j1, self._j2, self._bflags, self._e1, self._f2]) if self._green_on else None
        self._end_cmd = wp.launch(frame.end, dim=(mm, c), device=d, record_cmd=True, inputs=[
            self._hist32, self._histn32, self._bflags, self._e1, self._f2, self.lut, self.lam, self._cur_s, m,
            self._green_on,
            self._k - 1, self.state, self.hist, self.hist_N, self.map_hist, self.green, self._prev_s,
            self._prev_lam])
        self._bound = (self._frame.ptr, self._cur_s.ptr)

    def _setup_tiled(self, block_dim, blocks_per_sm, R):
        d, c = self._device, self._shape[2]
        nb = c * 256
        # the packed tables (4 maps a word) and the kinds, written bytewise by _begin_tiled, read as words
        self._tab = wp.zeros(_fp.TAB_WORDS, dtype=wp.uint32, device=d)
        self._thr = wp.zeros(_fp.TAB_WORDS, dtype=wp.uint32, device=d)
        self._flags = wp.zeros(_fp.FLAG_WORDS, dtype=wp.uint32, device=d)
        self._tab8, self._thr8, self._flags8 = (wp.array(ptr=a.ptr, dtype=wp.uint8, shape=(4 * a.size,), device=d)
                                                for a in (self._tab, self._thr, self._flags))
        # counters the pass's last block reads back and zeroes (so zeros between frames)
        self._hist64 = wp.zeros(nb, dtype=wp.int64, device=d)
        self._histn64 = wp.zeros(nb, dtype=wp.int64, device=d)
        self._green64 = wp.zeros(_fp.MAX_MAPS, dtype=wp.int64, device=d)
        self._ticket = wp.zeros(1, dtype=wp.int32, device=d)
        self._nomask = wp.zeros((1, 1), dtype=wp.uint8, device=d)
        # the "mean" view as a multiply: ceil(2^32 / d) (uint16 N only; see kernels.frame_pass.mean16)
        den = max(self._k - 1, 1)
        self._magic = wp.uint64(_si.magic16(den))
        cpu = d.is_cpu
        bd = int(block_dim) if block_dim else (1 if cpu else _fp.BLOCK_DIM)
        bps = int(blocks_per_sm) if blocks_per_sm else _fp.BLOCKS_PER_SM
        R = int(R) if R else _fp.replicas(c, 227 * 1024 if cpu else d.max_shared_memory_per_block, bd)
        self._bd = bd
        # the CPU ignores launch bounds: it runs the default CUDA kernel with whatever block_dim a test asks for
        bounds = (_fp.BLOCK_DIM, _fp.BLOCKS_PER_SM) if cpu else (bd, bps)
        self._pass = _fp.KERNELS[(self._wdt, c, R, *bounds)].pass_words
        self._begin_tiled = _fp.KERNELS[()].begin_tiled
        self._begin_bd = 1 if cpu and bd == 1 else _fp.BEGIN_BLOCK
        nw = self._n // 4
        units = (max(nw, 1) + bd - 1) // bd
        cap = (getattr(d, "sm_count", 0) or 1) * bps if not cpu else 8
        # at most MAX_ITERS words a thread (16-bit green counters): more blocks if the frame needs them
        need = (nw + bd * _fp.MAX_ITERS - 1) // (bd * _fp.MAX_ITERS)
        self._nblk = max(1, need, min(cap, units))
        self._hist_flat = self.hist.flatten()
        self._histn_flat = self.hist_N.flatten()
        self._maphist_flat = self.map_hist.flatten()

    # -- read-only descriptions of the pass -------------------------------------------------------------------

    shape = property(lambda self: self._shape, doc="frame shape (H, W, C)")
    k = property(lambda self: self._k, doc="window length in frames")
    n_maps = property(lambda self: self._n_maps, doc="map axes M")
    write_maps = property(lambda self: self._write_maps, doc="whether the map images are written")
    write_view = property(lambda self: self._write_view, doc="whether N_k's uint8 view is written")
    device = property(lambda self: self._device, doc="the Warp device of every buffer")
    dtype = property(lambda self: self._dtype, doc="NumPy dtype of N (uint16 for k <= 258, uint32 beyond)")
    n = property(lambda self: self._n, doc="bytes a frame (H * W * C)")
    npix = property(lambda self: self._npix, doc="pixels a frame (H * W)")
    display_mode = property(lambda self: DISPLAY_MODES[self._mode], doc='the view of N_k: "saturate" or "mean"')

    @property
    def ring(self) -> wp.array:
        """The k - 1 newest differences ``(k - 1, n)`` uint8 (a view: rows are padded to 4 bytes)."""
        return self._ring[:, : self._n]

    def reset(self) -> None:
        """Start a new stream: forget the frames and samples seen (graph-safe).

        Returns:
            None.

        Raises:
            Nothing beyond Warp's launch errors.
        """
        self.state.zero_()
        self._prev_lam.fill_(np.nan)

    def _frame_array(self, frame) -> wp.array:
        f = _stream_frame(frame, self.shape, self.n, self.device, self._frame)
        if self._tiled and f.ptr % 4:
            # the CUDA pass reads words: a frame that starts off a 4-byte boundary goes through the staging buffer
            wp.copy(self._frame, f)
            return self._frame
        return f

    def _samples(self, samples) -> wp.array:
        m = self.n_maps
        if samples is None:
            raise ValueError(f"samples: {m} map axes need {m} samples per frame, got None")
        if isinstance(samples, wp.array) and samples.device == self.device and samples.dtype == wp.float64:
            if samples.size != m:
                raise ValueError(f"samples: expected {m} values, got {samples.size}")
            if samples.ndim == 1:
                return samples  # read in place by the kernels: no copy launch
            wp.copy(self._cur_s, samples.flatten() if samples.is_contiguous else samples.contiguous().flatten())
            return self._cur_s
        s = np.asarray(to_numpy(samples), dtype=np.float64).reshape(-1)
        if s.size != m:
            raise ValueError(f"samples: expected {m} values, got {s.size}")
        self._cur_s.assign(s)
        return self._cur_s

    def update(self, frame, samples=None) -> None:
        """Process one frame; the results land in the object's device arrays (see the class doc).

        Args:
            frame: ``(H, W, C)`` uint8 of the pass's shape (a contiguous device array is read in place).
            samples: this frame's samples ``(M,)`` float, one value per map axis (a float64 device array is read in
                place); ignored when ``n_maps`` is 0.

        Returns:
            None.

        Raises:
            TypeError: a frame of another dtype.
            ValueError: a frame of another shape, ``samples`` missing or of another size.
        """
        f = self._frame_array(frame)
        m = self.n_maps
        cur = self._samples(samples) if m else self._cur_s
        d = self.device
        begin = [self._prev_s, cur, self._prev_lam, self.state, self._scale, self._eps, self._zp, self._rp, self.lam,
                 self.lut]
        if self._tiled:
            if m:
                wp.launch_tiled(self._begin_tiled, dim=[m], inputs=[*begin, self._tab8, self._thr8, self._flags8],
                                block_dim=self._begin_bd, device=d)
            wp.launch_tiled(self._pass, dim=[self._nblk], block_dim=self._bd, device=d,
                            inputs=self._pass_inputs(f, cur))
            return
        # the CPU: rebind the recorded launches only when the frame or the samples live elsewhere than last time
        if (f.ptr, cur.ptr) != self._bound:
            self._bands.set_param_at_index(0, f)
            if m:
                self._begin_cmd.set_param_at_index(1, cur)
            self._end_cmd.set_param_at_index(7, cur)
            self._bound = (f.ptr, cur.ptr)
        if m:
            self._begin_cmd.launch()
        self._bands.launch()
        if self._green_on:
            self._joint_cmd.launch()
        self._end_cmd.launch()

    def _pass_inputs(self, f: wp.array, cur: wp.array) -> list:
        """Arguments of the CUDA pass (``kernels.frame_pass.KERNELS[...].pass_words``) for frame ``f`` and samples
        ``cur``."""
        return [f, self.n, self.n // 4, self.npix, self._g, self.state, self.prev, self._ring, self.acc, self._tab,
                self._thr, self._flags, self.n_maps, int(self.write_maps), self._maps, int(self.write_view),
                self._view, self._mode, self._denom, self._magic, self._hist64, self._histn64, self._green64,
                self._ticket, self._nblk, self._hist_flat, self._histn_flat, self._maphist_flat, self.green, self.lam,
                cur, self._prev_s, self._prev_lam, self.k - 1, self._nomask]

    @property
    def N(self) -> wp.array:
        """N_k ``(H, W, C)`` on the device (a view of the state)."""
        return self.acc.reshape(self.shape)

    def _rows(self, buf: wp.array, rows: int) -> wp.array:
        if self._stride == self.n:
            return buf.reshape((rows,) + self.shape)
        h, w, c = self.shape
        return wp.array(ptr=buf.ptr, dtype=wp.uint8, shape=(rows, h, w, c), strides=(self._stride, w * c, c, 1),
                        device=self.device)

    @property
    def maps(self) -> wp.array:
        """The map images ``(M, H, W, C)`` uint8 on the device (``write_maps=True`` only)."""
        if not self.write_maps:
            raise RuntimeError("maps: this FramePass was made with write_maps=False")
        return self._rows(self._maps, self.n_maps)

    @property
    def view(self) -> wp.array:
        """N_k's uint8 view ``(H, W, C)`` on the device, :attr:`display_mode` (``write_view=True`` only)."""
        if not self.write_view:
            raise RuntimeError("view: this FramePass was made with write_view=False")
        return self._view.reshape(self.shape)

    def results(self) -> dict:
        """This frame's results as NumPy arrays (a device-to-host read: a sync; streaming code batches these).

        Returns:
            A dict of NumPy copies: ``N`` ``(H, W, C)``, ``hist`` and ``hist_N`` ``(C, 256)`` int64, ``lam``
            ``(M,)`` float64, ``map_hist`` ``(M, C, 256)`` int64, ``green`` ``(M,)`` int64 and ``green_ratio``
            ``(M,)`` float64; ``maps`` ``(M, H, W, C)`` with ``write_maps``, ``view`` ``(H, W, C)`` with
            ``write_view``.

        Raises:
            Nothing beyond Warp's copy errors.
        """
        m = self.n_maps

        def host(a):
            # copies: on the CPU device .numpy() aliases the buffer the next update overwrites
            return np.array(a.numpy(), copy=True)

        green = host(self.green)[:m]
        out = {"N": host(self.N), "hist": host(self.hist), "hist_N": host(self.hist_N), "lam": host(self.lam)[:m],
               "map_hist": host(self.map_hist), "green": green, "green_ratio": green / self.npix}
        if self.write_maps:
            out["maps"] = host(self.maps)
        if self.write_view:
            out["view"] = host(self.view)
        return out


__all__ = [
    "superimpose", "Superimposer", "display", "accumulator_dtype", "sensor_intensity", "sensor_intensities",
    "sensor_lut", "sensor_map", "apply_lut", "map_histograms", "green_ratio", "FramePass", "DISPLAY_MODES",
    "RANGE_POLICIES", "ZERO_POLICIES",
]
