"""FAST-9 corners on the device, equal to OpenCV's ``cv2.FastFeatureDetector`` (TYPE_9_16) keypoint for keypoint.

:func:`fast` detects the corners of one image; :class:`FastDetector` allocates once for a stream of frames of
one shape and detects with launches only (no host sync), keeping the keypoints on the device.

Semantics (OpenCV's ``FAST_t<16>``; the details and the kernels are in ``relvis_warp.kernels.corners``):

* the segment test on the 16-pixel circle of radius 3: 9 contiguous circle pixels all ``> p + t`` or all
  ``< p - t`` (strict), tested for ``3 <= x < W - 3``, ``3 <= y < H - 3`` only;
* the score is OpenCV's ``cornerScore<16>``: the largest threshold for which the pixel is still a corner;
* non-maximum suppression keeps a corner whose score is strictly greater than all 8 neighbours' (a
  non-corner counts as 0; equal neighbours suppress each other);
* colour images are converted as ``cv2.cvtColor(COLOR_BGR2GRAY)`` (what ``detect`` does with a BGR image).

Keypoints are float32 rows ``(x, y, score)``, ``x`` the column and ``y`` the row (OpenCV's ``kp.pt``), in
row-major order (by ``y``, then ``x``: the order OpenCV's CPU detector returns them in). The score column is
OpenCV's ``kp.response``: the corner score with suppression, 0 without (OpenCV computes no score then; pass
``opencv_scores=False`` to get the corner score in both cases).
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from . import parallel
from ._arrays import Image, get_device, row_launch
from .errors import warn
from .kernels import corners as _k

CHANNELS = (1, 3, 4)
#: row chunks per CPU thread (the bands claim them as they go)
_CHUNKS_PER_THREAD = 4


def _check_threshold(threshold) -> int:
    if isinstance(threshold, (bool, np.bool_)) or not isinstance(threshold, (int, np.integer)):
        raise TypeError(f"threshold: expected an integer in [0, 255], got {threshold!r}")
    t = int(threshold)
    if not 0 <= t <= 255:
        raise ValueError(f"threshold: expected an integer in [0, 255] (a uint8 intensity difference), got {t}")
    return t


def _check_flag(value, name: str) -> bool:
    if not isinstance(value, (bool, np.bool_, int, np.integer)) or int(value) not in (0, 1):
        raise TypeError(f"{name}: expected True or False, got {value!r}")
    return bool(value)


def _check_shape(shape) -> tuple[int, int, int]:
    try:
        dims = tuple(shape)
    except TypeError:
        raise TypeError(f"shape: expected (H, W) or (H, W, C), got {shape!r}") from None
    if not all(isinstance(s, (int, np.integer)) and not isinstance(s, (bool, np.bool_)) for s in dims):
        raise TypeError(f"shape: expected integers (H, W) or (H, W, C), got {shape!r}")
    dims = tuple(int(s) for s in dims)
    if len(dims) == 2:
        dims = dims + (1,)
    if len(dims) != 3 or dims[2] not in CHANNELS or min(dims[:2]) < 1:
        raise ValueError(f"shape: expected (H, W) or (H, W, C) with C in {CHANNELS} and H, W >= 1, got {tuple(shape)}")
    return dims


def default_capacity(shape, nonmax: bool) -> int:
    """The most keypoints an ``(H, W)`` image can give, so that the default capacity never overflows.

    Only the ``(H - 6) x (W - 6)`` interior is tested. With suppression no two kept corners are neighbours (each
    would have to beat the other), so at most one per 2 x 2 block: ``ceil((H - 6) / 2) * ceil((W - 6) / 2)``.

    Args:
        shape: the image shape ``(H, W)`` or ``(H, W, C)`` (only H and W are read).
        nonmax: whether non-maximum suppression is on.

    Returns:
        The capacity, a Python int >= 1.

    Raises:
        Nothing beyond Python's own errors for a shape without two integer dimensions.
    """
    h, w = max(int(shape[0]) - 2 * _k.BORDER, 0), max(int(shape[1]) - 2 * _k.BORDER, 0)
    n = math.ceil(h / 2) * math.ceil(w / 2) if nonmax else h * w
    return max(n, 1)


def _check_threads(threads) -> int:
    return parallel.cpu_threads() if threads is None else parallel.check_count(threads, "threads")


def _check_capacity(max_keypoints, shape, nonmax: bool) -> int:
    if max_keypoints is None:
        return default_capacity(shape, nonmax)
    if isinstance(max_keypoints, (bool, np.bool_)) or not isinstance(max_keypoints, (int, np.integer)):
        raise TypeError(f"max_keypoints: expected a positive integer or None, got {max_keypoints!r}")
    if max_keypoints < 1 or max_keypoints > np.iinfo(np.int32).max:
        raise ValueError(f"max_keypoints: expected 1 <= max_keypoints < 2**31, got {max_keypoints}")
    return int(max_keypoints)


class FastDetector:
    """FAST-9 on a stream of frames of one shape: allocates in ``__init__``, only launches in :meth:`detect`.

    Args:
        shape: frame shape ``(H, W)`` or ``(H, W, C)``; C = 1 is gray, C = 3 BGR, C = 4 BGRA (converted as
            ``cv2.cvtColor(COLOR_BGR2GRAY)``).
        threshold: OpenCV's threshold, an integer in [0, 255].
        nonmax: non-maximum suppression (OpenCV's ``nonmaxSuppression``).
        max_keypoints: capacity of :attr:`keypoints` (default :func:`default_capacity`, which cannot overflow).
            On overflow the first ``max_keypoints`` keypoints in row-major order are kept and :attr:`found`
            still counts them all.
        device: where the state lives (default :func:`relvis_warp.default_device`).
        opencv_scores: True (default): the score column is OpenCV's response (0 without suppression); False:
            always the corner score.
        threads: CPU threads a detection is split over (default ``relvis_warp.parallel.cpu_threads()``, read
            here, when the detector is made; ignored on CUDA). The result does not depend on it.

    Raises:
        TypeError: a non-integer ``shape``, ``threshold`` or ``max_keypoints``, a flag that is not a bool.
        ValueError: a bad ``shape``, ``threshold`` outside [0, 255], ``max_keypoints`` < 1, bad ``threads``, an
            unknown ``device``.

    After :meth:`detect`, on the device: :attr:`keypoints` ``(capacity, 3)`` float32 ``(x, y, score)`` rows,
    valid up to :attr:`count` ``[0]``; :attr:`count` ``(1,)`` int32, the rows written (``<= capacity``);
    :attr:`found` ``(1,)`` int32, the corners found (``> count[0]`` only on overflow); :attr:`corners`
    ``(H, W)`` uint8, ``score + 1`` at every corner before suppression and 0 elsewhere. :meth:`to_numpy` reads
    them back. A CPU detect runs one prerecorded launch per thread side by side on the package's thread pool (a
    second such step first for colour: the gray conversion); a CUDA detect is four launches (five for colour). Both
    have fixed arguments, no allocation and no host sync when the frame is a contiguous ``wp.array`` on the
    device; on CUDA it can be captured in a CUDA graph (after one call has compiled the kernels).

    Examples:
        >>> import numpy as np
        >>> from relvis_warp import FastDetector
        >>> det = FastDetector((32, 32), threshold=20, device="cpu")
        >>> img = np.zeros((32, 32), np.uint8)
        >>> img[16, 16] = 255
        >>> keypoints, count = det.detect(img)
        >>> kp, found = det.to_numpy()
        >>> kp.shape, found
        ((1, 3), 1)
    """

    def __init__(self, shape, threshold: int = 20, nonmax: bool = True, *, max_keypoints: int | None = None,
                 device=None, opencv_scores: bool = True, threads: int | None = None, _path: str | None = None):
        self.shape = _check_shape(shape)
        self.threshold = _check_threshold(threshold)
        self.nonmax = _check_flag(nonmax, "nonmax")
        self.opencv_scores = _check_flag(opencv_scores, "opencv_scores")
        self.capacity = _check_capacity(max_keypoints, self.shape, self.nonmax)
        threads = _check_threads(threads)
        self.device = get_device(device)
        # "bands" (the CPU plan) or "tiled" (the CUDA plan); the tests run the CUDA plan on the CPU too
        self._path = _path or ("bands" if self.device.is_cpu else "tiled")
        if self._path not in ("bands", "tiled"):
            raise ValueError(f"_path: expected 'bands' or 'tiled', got {_path!r}")
        if self._path == "bands" and not self.device.is_cpu:
            raise ValueError("_path: the 'bands' plan runs on the CPU only")
        H, W, C = self.shape
        d = self.device
        self._n = H * W
        self._gray = wp.empty(self._n, dtype=wp.uint8, device=d) if C != 1 else None
        self._code = wp.zeros(self._n, dtype=wp.uint8, device=d)
        self.corners = self._code.reshape((H, W))
        self.keypoints = wp.empty((self.capacity, 3), dtype=wp.float32, device=d)
        self._counts = wp.zeros(2, dtype=wp.int32, device=d)  # [written, found]
        self.count = self._counts[0:1]
        self.found = self._counts[1:2]
        #: CPU threads the detection is split over (1 on CUDA)
        self.threads = threads if self._path == "bands" else 1
        self._src_ptr = None  # the frame the recorded CPU launches point at
        if self._path == "tiled":
            self._row_count = wp.empty(H, dtype=wp.int32, device=d)
            self._row_off = wp.empty(H, dtype=wp.int32, device=d)
        else:
            self._record_bands()

    def _record_bands(self) -> None:
        """Allocate the CPU plan's buffers and record its launches (see ``relvis_warp.kernels.corners``)."""
        H, W, C = self.shape
        d = self.device
        T = self.threads
        # chunks of the interior rows [3, H - 3), claimed by the bands as they go (a few per band, so that a band
        # that starts late costs little); rows outside are never written (zero from here on)
        if H >= 7 and W >= 7:
            rows = [3 + a for a, _ in parallel.bands(H - 6, 1 if T == 1 else _CHUNKS_PER_THREAD * T)] + [H - 3]
        else:
            rows = [0, H]  # nothing to test (one chunk, no row scored)
        self._rows = wp.array(np.array(rows, np.int32), dtype=wp.int32, device=d)
        self._wpr = (W + 63) // 64  # words of a row's bit mask
        self._bits = wp.zeros(H * self._wpr, dtype=wp.uint64, device=d)
        self._dwpr = ((W + 7) // 8 + 63) // 64  # words of a row's mask of 8-byte groups set in the corner map
        self._dirty = wp.zeros(H * self._dwpr, dtype=wp.uint64, device=d)
        nw = max((W - 6 + 7) // 8, 1)
        nwt = nw + (nw + 63) // 64 + 16  # a row's quarter-test words, their summary, 128 bytes apart
        self._halo = wp.zeros(T * 2 * W, dtype=wp.uint8, device=d)  # per band: the rows just above and below a chunk
        self._scratch = wp.zeros(T * nwt, dtype=wp.uint64, device=d)  # per band: a row's quarter-test words
        self._sync = wp.zeros(2, dtype=wp.int64, device=d)  # [chunks claimed, chunks finished], over all frames
        img = self._gray if C != 1 else self._code  # a placeholder for a gray frame: set per frame
        kernels = _k.KERNELS[()]
        for k in (kernels.band_cpu, kernels.gray_cpu):
            parallel.ensure_loaded(k, d)  # on this thread, before any band launches
        with_score = int(self.nonmax or not self.opencv_scores)
        band = [wp.launch(kernels.band_cpu, dim=1, device=d, record_cmd=True,
                          inputs=[img, H, W, self.threshold, int(self.nonmax), self._rows, self._code, self._bits,
                                  self._wpr, self._dirty, self._dwpr, self._halo[2 * W * i: 2 * W * (i + 1)],
                                  self._scratch[nwt * i: nwt * (i + 1)], self._sync, T, with_score, self.capacity,
                                  self.keypoints, self._counts])
                for i in range(T)]
        gray = [wp.launch(kernels.gray_cpu, dim=1, device=d, record_cmd=True,
                          inputs=[self._gray, C, self._gray, y0 * W, y1 * W])
                for y0, y1 in (parallel.bands(H, T) if C != 1 else [])]
        # the launches whose argument 0 is the frame (the gray conversion, or the bands of a gray frame)
        self._frame_cmds = gray or band
        self._steps = [parallel.BandLaunches([[c] for c in cmds]) for cmds in (gray, band) if cmds]
        self._pending = False  # True while a detect runs: one that stopped part-way leaves the state mid-frame

    def _frame(self, frame) -> wp.array:
        """The frame as a flat uint8 array on the device (no copy for a contiguous device array or CPU NumPy)."""
        n = self._n * self.shape[2]
        shapes = (self.shape, self.shape[:2]) if self.shape[2] == 1 else (self.shape,)
        if isinstance(frame, wp.array) and frame.device == self.device and frame.dtype == wp.uint8 \
                and frame.is_contiguous and tuple(frame.shape) in shapes:
            return frame.reshape((n,))
        img = Image("frame", frame, device=self.device, ndims=(3,), channels=CHANNELS, allow_2d=True)
        if img.shape != self.shape:
            raise ValueError(f"frame: shape {img.shape} does not match the detector's {self.shape}")
        return img.flat

    def detect(self, frame) -> tuple[wp.array, wp.array]:
        """Detect the corners of a frame, with launches only (no host sync for a contiguous device frame).

        Args:
            frame: the detector's shape ``(H, W)`` / ``(H, W, C)``, uint8 (NumPy, ``wp.array`` or torch/DLPack).

        Returns:
            ``(keypoints, count)``: :attr:`keypoints` ``(capacity, 3)`` float32 and :attr:`count` ``(1,)`` int32,
            the detector's own device arrays (valid up to ``count[0]`` rows, rewritten by the next detect).

        Raises:
            TypeError: a frame that is not uint8.
            ValueError: a frame of another shape.
        """
        self._run(self._frame(frame))
        return self.keypoints, self.count

    def _run(self, flat: wp.array) -> None:
        H, W, C = self.shape
        d = self.device
        if self._path == "bands":
            if flat.ptr != self._src_ptr:  # a new frame buffer: point the recorded launches at it
                for cmd in self._frame_cmds:
                    cmd.set_param_at_index(0, flat)
                self._src_ptr = flat.ptr
            if self._pending:  # a detect that stopped part-way: start from a clean state
                for a in (self._sync, self._code, self._bits, self._dirty):
                    a.zero_()
            self._pending = True
            for step in self._steps:  # each step ends when all its bands have
                step.launch()
            self._pending = False
            return
        kernels = _k.KERNELS[()]
        img = flat
        if C != 1:
            row_launch(kernels.gray_rows, self._n, W, [flat, C, self._gray], d)
            img = self._gray
        nonmax, with_score = int(self.nonmax), int(self.nonmax or not self.opencv_scores)
        wp.launch(kernels.score_pixels, dim=(H, W), inputs=[img, H, W, self.threshold, self._code], device=d)
        wp.launch_tiled(kernels.nms_count_tiled, dim=[H], block_dim=_k.BLOCK, device=d,
                        inputs=[self._code, H, W, nonmax, self._row_count])
        wp.launch_tiled(kernels.scan_rows_tiled, dim=[1], block_dim=_k.BLOCK, device=d,
                        inputs=[self._row_count, H, self.capacity, self._row_off, self._counts])
        wp.launch_tiled(kernels.write_tiled, dim=[H], block_dim=_k.BLOCK, device=d,
                        inputs=[self._code, H, W, nonmax, with_score, self._row_count, self._row_off, self.capacity,
                                self.keypoints])

    def counts(self) -> tuple[int, int]:
        """The counts of the last :meth:`detect`, read back (a host sync).

        Returns:
            ``(written, found)`` Python ints: the keypoint rows written (<= capacity) and the corners found.

        Raises:
            Nothing beyond Warp's copy errors.
        """
        written, found = (int(v) for v in self._counts.numpy())
        return written, found

    def to_numpy(self) -> tuple[np.ndarray, int]:
        """The last :meth:`detect`'s keypoints and the number of corners found, read back (a host sync).

        ``found > n`` only when the capacity overflowed; that also warns (a ``RelvisWarning``).

        Returns:
            ``(keypoints, found)``: ``(n, 3)`` float32 NumPy rows ``(x, y, score)`` (a copy) and a Python int.

        Raises:
            Nothing beyond Warp's copy errors (the overflow is a warning).
        """
        n, found = self.counts()
        _warn_overflow(found, n)
        return _host_rows(self.keypoints, n), found


def _host_rows(kps: wp.array, n: int) -> np.ndarray:
    """The first ``n`` rows of a ``(capacity, 3)`` device array as a NumPy copy (only those rows are copied)."""
    if n == 0:
        return np.empty((0, 3), np.float32)
    return np.array(kps[:n].numpy(), copy=True)


def _warn_overflow(found: int, n: int) -> None:
    if found > n:
        warn(f"fast: {found} keypoints found but only max_keypoints={n} kept (the first in row-major order); "
             f"pass a larger max_keypoints, or None for the size that cannot overflow")


def fast(image, threshold: int = 20, nonmax: bool = True, *, max_keypoints: int | None = None, device=None,
         opencv_scores: bool = True):
    """FAST-9 corners of one image, equal to ``cv2.FastFeatureDetector_create(threshold, nonmax).detect(image)``.

    Args:
        image: ``(H, W)`` or ``(H, W, 1)`` uint8 gray, or ``(H, W, 3)`` BGR / ``(H, W, 4)`` BGRA uint8 (converted
            to gray exactly as ``cv2.cvtColor(COLOR_BGR2GRAY)``, as OpenCV's ``detect`` does). NumPy, ``wp.array``
            or torch/DLPack. Float images raise ``TypeError``.
        threshold: integer in [0, 255]; a circle pixel counts when it is brighter than ``p + threshold`` or
            darker than ``p - threshold`` (strictly). Values outside raise ``ValueError`` (OpenCV clamps).
        nonmax: non-maximum suppression over the 3 x 3 neighbourhood (strictly greater score).
        max_keypoints: capacity (default: the most the image can have, so no overflow). When more corners are
            found, the first ``max_keypoints`` in row-major order are returned, ``count`` is the number found,
            and a ``RelvisWarning`` says so.
        device: see ``relvis_warp._arrays`` (default: the image's device, else the default device).
        opencv_scores: see the module docstring (False: the corner score also without suppression).
    Returns:
        ``(keypoints, count)``: ``(n, 3)`` float32 rows ``(x, y, score)`` in row-major order, in the kind of
        ``image`` (on its device), and the number of corners found (an int; ``== n`` unless the capacity
        overflowed). The count is read back, so this call syncs; :class:`FastDetector` does not. A variable-length
        keypoint list, so no ``out=`` (:class:`FastDetector` keeps preallocated device buffers).

    Raises:
        TypeError: an image that is not uint8, a non-integer ``threshold`` or ``max_keypoints``, a flag that is not
            a bool.
        ValueError: a bad image shape, ``threshold`` outside [0, 255], ``max_keypoints`` < 1, arguments on different
            devices.

    Examples:
        >>> import numpy as np
        >>> from relvis_warp import default_capacity, fast
        >>> img = np.zeros((32, 32), np.uint8)
        >>> img[16, 16] = 255
        >>> kp, n = fast(img, device="cpu")
        >>> n, kp.dtype
        (1, dtype('float32'))
        >>> print(kp)
        [[ 16.  16. 254.]]
        >>> default_capacity((32, 32), True) > 0
        True
    """
    img = Image("image", image, device=device, ndims=(3,), channels=CHANNELS, allow_2d=True)
    det = FastDetector(img.shape, threshold, nonmax, max_keypoints=max_keypoints, device=img.device,
                       opencv_scores=opencv_scores)
    det._run(img.flat)
    n, found = det.counts()
    _warn_overflow(found, n)
    if img.kind == "numpy":
        return _host_rows(det.keypoints, n), found
    return img.wrap(det.keypoints[:n], (n, 3)), found


__all__ = ["FastDetector", "default_capacity", "fast"]
