"""Feature detection on frames and on their superimpositions: the feature density of Fig. 16-18.

The paper compares FAST, BRISK, ORB and SIFT ("SHIFT" in the text) on original frames and on superimposed
views N_k (Eq. 48) and reports that the feature density grows with the number of overlays. This module makes
the four OpenCV detectors with recorded parameters, runs them, and counts features per detector and per k.

Detectors (:data:`DEFAULT_PARAMS`; every parameter is recorded in the results):

* ``"fast"``: ``cv2.FastFeatureDetector`` with OpenCV's defaults (threshold 10, non-maximum suppression, the
  9-of-16 segment test).
* ``"brisk"``: OpenCV's defaults (thresh 30, 3 octaves, pattern scale 1). **Where BRISK lives depends on the
  OpenCV version**: 4.x has ``cv2.BRISK_create`` / ``cv2.BRISK.create`` in the main module; OpenCV 5 moved
  BRISK (with KAZE, AKAZE, AGAST) to opencv_contrib's ``xfeatures2d`` (opencv/opencv#25292), so with 5.x it is
  ``cv2.xfeatures2d.BRISK_create`` and only in the contrib wheels (``opencv-contrib-python[-headless]``).
  :func:`make_detector` tries all three; :func:`available_detectors` says what this OpenCV has, and
  :func:`feature_density` skips (and records) the detectors it lacks unless they are asked for by name.
* ``"orb"``: OpenCV's defaults except ``nfeatures`` = 100000 instead of 500: the default cap would clip every
  count at 500 and hide any change of density.
* ``"sift"``: OpenCV's defaults (all features, 3 layers per octave, contrast 0.04, edge 10, sigma 1.6).

Images are ``(H, W)`` or ``(H, W, C)`` uint8 (C = 1, 3 BGR, 4 BGRA), NumPy or any device array the package
takes (``wp.array``, torch, DLPack). The OpenCV detectors run on the host: a device image is copied to the host
**once** (:func:`relvis_warp.to_numpy`), converted to grey once, and every detector runs on that grey image.
:func:`feature_density` keeps the stack and the superimposed views on the device it computes them on and reads
each view back with one copy; on the CPU device NumPy views are used directly (no copy at all).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from ._arrays import host_result, to_numpy
from .errors import InputError, RelvisError

__all__ = [
    "DEFAULT_PARAMS",
    "DETECTORS",
    "KEYPOINT_COLUMNS",
    "Detector",
    "DetectorUnavailable",
    "FeatureDensity",
    "available_detectors",
    "density_map",
    "detect",
    "feature_density",
    "make_detector",
    "to_gray",
]

DETECTORS = ("fast", "brisk", "orb", "sift")
"""The detectors the paper compares (Fig. 17-18), in its order of mention: FAST, BRISK, ORB, SIFT."""

KEYPOINT_COLUMNS = ("x", "y", "response", "size", "angle")
"""The columns of :func:`detect`'s array: x (column) and y (row) in pixels, pixel centres at integers (OpenCV's
keypoint convention), the detector's response, the keypoint diameter in pixels and its angle in degrees
(-1 where the detector has none, e.g. FAST)."""

DEFAULT_PARAMS: dict[str, dict] = {
    "fast": {"threshold": 10, "nonmaxSuppression": True, "type": "TYPE_9_16"},
    "brisk": {"thresh": 30, "octaves": 3, "patternScale": 1.0},
    "orb": {"nfeatures": 100_000, "scaleFactor": 1.2, "nlevels": 8, "edgeThreshold": 31, "firstLevel": 0,
            "WTA_K": 2, "scoreType": "HARRIS_SCORE", "patchSize": 31, "fastThreshold": 20},
    "sift": {"nfeatures": 0, "nOctaveLayers": 3, "contrastThreshold": 0.04, "edgeThreshold": 10.0, "sigma": 1.6},
}
"""The parameters :func:`make_detector` uses unless overridden (OpenCV's defaults, but ORB's ``nfeatures``)."""

_FAST_TYPES = ("TYPE_5_8", "TYPE_7_12", "TYPE_9_16")
_ORB_SCORES = ("HARRIS_SCORE", "FAST_SCORE")


class DetectorUnavailable(RelvisError, RuntimeError):
    """The installed OpenCV has no such detector (BRISK with OpenCV 5 without the contrib modules).

    Args:
        *args: the message (one line, naming the detector and the OpenCV version), as for any exception.

    Raises:
        Nothing beyond what ``Exception`` raises.

    Examples:
        >>> from relvis_warp.features import DetectorUnavailable, available_detectors
        >>> "fast" in available_detectors()
        True
        >>> issubclass(DetectorUnavailable, Exception)
        True
    """


def _cv2():
    import cv2

    return cv2


def _const(cv2, names: Sequence[str]):
    for n in names:
        obj = cv2
        for part in n.split("."):
            obj = getattr(obj, part, None)
            if obj is None:
                break
        if obj is not None:
            return obj
    raise DetectorUnavailable(f"this OpenCV ({cv2.__version__}) has none of {list(names)}")


def _brisk_factory(cv2):
    """``(factory, where)`` for BRISK: OpenCV 4.x main module, or OpenCV 5's contrib ``xfeatures2d``."""
    if hasattr(cv2, "BRISK_create"):
        return cv2.BRISK_create, "cv2.BRISK_create"
    if hasattr(cv2, "BRISK") and hasattr(cv2.BRISK, "create"):
        return cv2.BRISK.create, "cv2.BRISK.create"
    x = getattr(cv2, "xfeatures2d", None)
    if x is not None and hasattr(x, "BRISK_create"):
        return x.BRISK_create, "cv2.xfeatures2d.BRISK_create"
    raise DetectorUnavailable(
        f"BRISK is not in this OpenCV ({cv2.__version__}): OpenCV 5 moved it to opencv_contrib's xfeatures2d; "
        f"install opencv-contrib-python-headless, or OpenCV 4.x, for BRISK")


def _factory(cv2, name: str):
    if name == "fast":
        return cv2.FastFeatureDetector_create, "cv2.FastFeatureDetector_create"
    if name == "brisk":
        return _brisk_factory(cv2)
    if name == "orb":
        return cv2.ORB_create, "cv2.ORB_create"
    if name == "sift":
        if hasattr(cv2, "SIFT_create"):
            return cv2.SIFT_create, "cv2.SIFT_create"
        x = getattr(cv2, "xfeatures2d", None)
        if x is not None and hasattr(x, "SIFT_create"):
            return x.SIFT_create, "cv2.xfeatures2d.SIFT_create"
        raise DetectorUnavailable(f"SIFT is not in this OpenCV ({cv2.__version__}; it is in the main module "
                                  f"from 4.4)")
    raise InputError(f"detector: expected one of {DETECTORS}, got {name!r}")


def available_detectors() -> tuple[str, ...]:
    """The detectors the installed OpenCV can make.

    Returns:
        The names of :data:`DETECTORS` it has, in that order (all four with OpenCV 4.x; no ``"brisk"`` with
        OpenCV 5 without the contrib modules).
    Raises:
        ImportError: OpenCV (``cv2``) is not installed.
    """
    cv2 = _cv2()
    out = []
    for n in DETECTORS:
        try:
            _factory(cv2, n)
        except DetectorUnavailable:
            continue
        out.append(n)
    return tuple(out)


@dataclass
class Detector:
    """A configured OpenCV detector with its recorded parameters (:func:`make_detector` makes them).

    Args:
        name: one of :data:`DETECTORS` (or the class name of a caller's own detector).
        params: every parameter it was made with (defaults filled in; JSON-friendly values).
        impl: the ``cv2.Feature2D`` object (anything with OpenCV's ``detect(image, mask)``).
        where: the OpenCV factory it came from (e.g. ``"cv2.xfeatures2d.BRISK_create"``).

    Each argument is kept as the attribute of the same name.

    Raises:
        Nothing beyond Python's ``TypeError`` for a missing argument (the fields are not validated).

    Examples:
        >>> import numpy as np
        >>> from relvis_warp.features import make_detector
        >>> det = make_detector("fast", threshold=20)
        >>> det.name, det.params["threshold"]
        ('fast', 20)
        >>> img = np.zeros((32, 32), np.uint8)
        >>> img[16, 16] = 255
        >>> det.detect(img).shape
        (1, 5)
    """

    name: str
    params: dict
    impl: object = field(repr=False)
    where: str = ""

    def detect(self, image) -> np.ndarray:
        """Keypoints of one image with this detector: :func:`detect` ``(image, self)``.

        Args:
            image: ``(H, W)`` or ``(H, W, C)`` uint8 (BGR/BGRA), host or device.
        Returns:
            ``(N, 5)`` float32 NumPy with the columns :data:`KEYPOINT_COLUMNS` (pixels, degrees).
        Raises:
            InputError: the image is not uint8 ``(H, W[, C])`` with C in (1, 3, 4), or is empty.
            cv2.error: OpenCV fails on an image of at least 64 px a side.
        """
        return detect(image, self)


def make_detector(name: str, **params) -> Detector:
    """A detector by name with :data:`DEFAULT_PARAMS` overridden by ``params``.

    Args:
        name: ``"fast"``, ``"brisk"``, ``"orb"`` or ``"sift"`` (case-insensitive).
        **params: the OpenCV factory's keyword arguments (e.g. ``threshold=20`` for FAST). FAST's ``type`` is a name
            from ``("TYPE_5_8", "TYPE_7_12", "TYPE_9_16")``, ORB's ``scoreType`` ``"HARRIS_SCORE"`` or
            ``"FAST_SCORE"`` (so that the recorded parameters stay JSON-friendly).
    Returns:
        :class:`Detector` with every parameter recorded and the OpenCV factory it came from.
    Raises:
        InputError: an unknown name or parameter (the message names it).
        DetectorUnavailable: the installed OpenCV lacks it (BRISK on OpenCV 5 without contrib).
    """
    if not isinstance(name, str):
        raise InputError(f"detector: expected a name from {DETECTORS}, got {name!r}")
    key = name.lower()
    if key not in DETECTORS:
        raise InputError(f"detector: expected one of {DETECTORS}, got {name!r}")
    unknown = sorted(set(params) - set(DEFAULT_PARAMS[key]))
    if unknown:
        raise InputError(f"detector {key!r}: unknown parameter(s) {unknown}; known: {sorted(DEFAULT_PARAMS[key])}")
    cv2 = _cv2()
    factory, where = _factory(cv2, key)
    p = dict(DEFAULT_PARAMS[key])
    p.update(params)
    kw = dict(p)
    if key == "fast":
        if p["type"] not in _FAST_TYPES:
            raise InputError(f"detector 'fast': type must be one of {_FAST_TYPES}, got {p['type']!r}")
        kw["type"] = _const(cv2, [f"FAST_FEATURE_DETECTOR_{p['type']}", f"FastFeatureDetector_{p['type']}"])
        kw["nonmaxSuppression"] = bool(p["nonmaxSuppression"])
    elif key == "orb":
        if p["scoreType"] not in _ORB_SCORES:
            raise InputError(f"detector 'orb': scoreType must be one of {_ORB_SCORES}, got {p['scoreType']!r}")
        kw["scoreType"] = _const(cv2, [f"ORB_{p['scoreType']}", f"ORB.{p['scoreType']}"])
    try:
        impl = factory(**kw)
    except (cv2.error, TypeError) as e:
        raise InputError(f"detector {key!r}: OpenCV rejected the parameters {p}: {str(e).strip()}") from None
    return Detector(key, p, impl, where)


def to_gray(image) -> np.ndarray:
    """The grey host image OpenCV's detectors read.

    Device data is copied to the host once; NumPy input is not copied when it is already grey and contiguous.

    Args:
        image: ``(H, W)`` or ``(H, W, C)`` uint8 (C = 1, 3 BGR, 4 BGRA), host or device.
    Returns:
        ``(H, W)`` uint8 C-contiguous NumPy (always host memory: its job is the input of OpenCV).
    Raises:
        InputError: not uint8, a shape other than these, or an empty image.
    """
    a = image if isinstance(image, np.ndarray) else to_numpy(image)
    a = np.asarray(a)
    if a.dtype != np.uint8:
        raise InputError(f"image: expected uint8, got {a.dtype} (display an N_k accumulator with frames.display)")
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    if a.ndim == 2:
        g = a
    elif a.ndim == 3 and a.shape[2] in (3, 4):
        cv2 = _cv2()
        g = cv2.cvtColor(np.ascontiguousarray(a), cv2.COLOR_BGR2GRAY if a.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
    else:
        raise InputError(f"image: expected shape (H, W) or (H, W, C) with C in (1, 3, 4), got {a.shape}")
    if 0 in g.shape:
        raise InputError(f"image: empty image of shape {a.shape}")
    return np.ascontiguousarray(g)


def _as_detector(detector) -> Detector:
    if isinstance(detector, Detector):
        return detector
    if isinstance(detector, str):
        return make_detector(detector)
    if hasattr(detector, "detect"):
        return Detector(type(detector).__name__, {}, detector, "caller")
    raise InputError(f"detector: expected a name from {DETECTORS}, a Detector or a cv2.Feature2D, got {detector!r}")


def _keypoint_array(kps) -> np.ndarray:
    out = np.empty((len(kps), len(KEYPOINT_COLUMNS)), dtype=np.float32)
    for i, k in enumerate(kps):
        out[i] = (k.pt[0], k.pt[1], k.response, k.size, k.angle)
    return out


_SMALL = 64  # pixels: below this side length a detector's assertion means "too small for its pyramid"


def detect(image, detector="fast") -> np.ndarray:
    """Keypoints of one image: ``(N, 5)`` float32 with the columns :data:`KEYPOINT_COLUMNS` (x, y, response,
    size, angle; x = column, y = row, pixels).

    Args:
        image: ``(H, W)`` or ``(H, W, C)`` uint8 (BGR/BGRA), host or device (one host copy; see the module doc).
            A grey host image is used as is, so several detectors on one frame can share :func:`to_gray` 's result.
        detector: a name from :data:`DETECTORS` (made with :data:`DEFAULT_PARAMS`), a :class:`Detector`, or any
            object with OpenCV's ``detect(image, mask)``.
    Returns:
        ``(N, 5)`` float32 NumPy, one row per keypoint (a host keypoint list; an image too small for the
        detector's pyramid, below 64 px a side, has none).
    Raises:
        InputError: a bad image (:func:`to_gray`), or a detector that is none of these.
        DetectorUnavailable: a detector named that this OpenCV lacks.
        cv2.error: OpenCV fails on an image of at least 64 px a side.

    Examples:
        >>> import numpy as np
        >>> from relvis_warp.features import KEYPOINT_COLUMNS, detect, to_gray
        >>> img = np.zeros((32, 32, 3), np.uint8)
        >>> img[16, 16] = 255
        >>> to_gray(img).shape
        (32, 32)
        >>> kp = detect(img, "fast")
        >>> kp.shape, KEYPOINT_COLUMNS[:3]
        ((1, 5), ('x', 'y', 'response'))
    """
    det = _as_detector(detector)
    gray = to_gray(image)
    try:
        kps = det.impl.detect(gray, None)
    except _cv2().error:
        # BRISK's and ORB's scale pyramids assert on images smaller than their first octave (a 1 x 1 or 5 x 5
        # frame): such an image has no keypoints; larger images never take this path
        if min(gray.shape[:2]) >= _SMALL:
            raise
        kps = ()
    return _keypoint_array(kps)


def density_map(keypoints, shape, cell: int = 32, *, out=None):
    """Features per grid cell (Fig. 16: where the features are).

    Points outside the image or not finite are not counted. The map sums to the number of points inside. The
    counting runs on the host (keypoints come from OpenCV; device keypoints are copied once).

    Args:
        keypoints: ``(N, >= 2)`` with x (column) and y (row) first (e.g. :func:`detect`'s array), pixels with
            centres at integers; a pixel (r, c) covers [c - 1/2, c + 1/2) x [r - 1/2, r + 1/2).
        shape: the image's ``(H, W)`` (or ``(H, W, C)``).
        cell: the cell size in pixels (>= 1); the last row / column of cells may be partial.
        out: optional ``(ceil(H / cell), ceil(W / cell))`` int64 array to write into (on ``keypoints``' device).
    Returns:
        ``(ceil(H / cell), ceil(W / cell))`` int64 counts in ``keypoints``' kind (NumPy for NumPy and sequences),
        or ``out``.
    Raises:
        InputError: ``cell`` not a positive integer, ``shape`` not ``(H, W)`` with H, W >= 1, or ``keypoints`` not
            of shape ``(N, >= 2)``.
        TypeError, ValueError: ``out`` of another dtype, shape or device, or not writable in place.

    Examples:
        >>> import numpy as np
        >>> from relvis_warp.features import density_map
        >>> kp = np.array([[1.0, 1.0, 0, 0, 0], [40.0, 1.0, 0, 0, 0]], np.float32)
        >>> density_map(kp, (32, 64), cell=32).tolist()
        [[1, 1]]
    """
    if isinstance(cell, bool) or not isinstance(cell, (int, np.integer)) or cell < 1:
        raise InputError(f"cell: expected a positive integer number of pixels, got {cell!r}")
    try:
        h, w = (int(v) for v in tuple(shape)[:2])
    except (TypeError, ValueError):
        raise InputError(f"shape: expected (H, W), got {shape!r}") from None
    if h < 1 or w < 1:
        raise InputError(f"shape: expected H, W >= 1, got {shape!r}")
    kp = np.asarray(to_numpy(keypoints) if not isinstance(keypoints, np.ndarray) else keypoints, dtype=np.float64)
    if kp.size == 0:
        kp = kp.reshape(0, 2)
    if kp.ndim != 2 or kp.shape[1] < 2:
        raise InputError(f"keypoints: expected shape (N, >= 2) with x, y first, got {kp.shape}")
    gh, gw = -(-h // cell), -(-w // cell)
    x, y = kp[:, 0], kp[:, 1]
    with np.errstate(invalid="ignore"):
        c = np.floor(x + 0.5)
        r = np.floor(y + 0.5)
        ok = np.isfinite(c) & np.isfinite(r) & (c >= 0) & (c < w) & (r >= 0) & (r < h)
    idx = (r[ok].astype(np.int64) // cell) * gw + c[ok].astype(np.int64) // cell
    return host_result(np.bincount(idx, minlength=gh * gw).reshape(gh, gw).astype(np.int64), keypoints, out=out)


@dataclass
class FeatureDensity:
    """:func:`feature_density`'s result.

    Args:
        detectors: the detector names, in ``counts`` order.
        ks: the superimposition depths (k = 1: the original frame; k >= 2: the ``display_mode`` view of N_k).
        views: the index of the newest frame of each view (the same frames for every k).
        counts: ``(D, K, V)`` int64 NumPy keypoint counts.
        params: per detector, every parameter it ran with.
        where: per detector, the OpenCV factory it came from.
        display_mode: how N_k became 8 bits (:func:`relvis_warp.frames.display`).
        shape: the frames' ``(H, W, C)``.
        opencv: ``cv2.__version__``.
        device: where N_k was computed.
        unavailable: detectors asked for by default but missing in this OpenCV (e.g. BRISK on 5.x), with why.

    Each argument is kept as the attribute of the same name.

    Raises:
        Nothing beyond Python's ``TypeError`` for a missing argument (the fields are not validated).

    Examples:
        >>> import numpy as np
        >>> from relvis_warp.features import feature_density
        >>> frames = np.zeros((3, 32, 32, 3), np.uint8)
        >>> frames[:, 16, 16] = 255
        >>> fd = feature_density(frames, ks=(1, 2), detectors=("fast",), device="cpu")
        >>> fd.counts.shape
        (1, 2, 2)
        >>> [(r["detector"], r["k"]) for r in fd.table()]
        [('fast', 1), ('fast', 2)]
    """

    detectors: tuple[str, ...]
    ks: tuple[int, ...]
    views: tuple[int, ...]
    counts: np.ndarray
    params: dict
    where: dict
    display_mode: str
    shape: tuple[int, ...]
    opencv: str
    device: str
    unavailable: dict

    def mean(self) -> np.ndarray:
        """The mean count per view.

        Returns:
            ``(D, K)`` float64 NumPy (zeros when there are no views).
        Raises:
            Nothing beyond NumPy's errors for a ``counts`` of another shape.
        """
        return self.counts.mean(axis=2) if self.counts.shape[2] else np.zeros(self.counts.shape[:2])

    def table(self) -> list[dict]:
        """The counts as table rows.

        Returns:
            One dict per detector and k: ``detector``, ``k``, ``mean`` (float), ``min``, ``max`` (int, over the
            views) and ``ratio_to_k1`` (the mean over k = 1's mean; None without k = 1 or with a zero mean there).
        Raises:
            Nothing beyond NumPy's errors for a ``counts`` of another shape.
        """
        rows = []
        m = self.mean()
        for d, name in enumerate(self.detectors):
            base = m[d, self.ks.index(1)] if 1 in self.ks else None
            for j, k in enumerate(self.ks):
                c = self.counts[d, j]
                rows.append({"detector": name, "k": k, "mean": float(m[d, j]),
                             "min": int(c.min()) if c.size else 0, "max": int(c.max()) if c.size else 0,
                             "ratio_to_k1": float(m[d, j] / base) if base else None})
        return rows

    def to_dict(self) -> dict:
        """Everything, JSON-friendly.

        Returns:
            A dict of every field (tuples as lists, ``counts`` as nested lists of int) plus ``table``
            (:meth:`table`).
        Raises:
            Nothing beyond NumPy's errors for a ``counts`` of another shape.
        """
        return {"detectors": list(self.detectors), "ks": list(self.ks), "views": list(self.views),
                "counts": self.counts.tolist(), "params": self.params, "where": self.where,
                "display_mode": self.display_mode, "shape": list(self.shape), "opencv": self.opencv,
                "device": self.device, "unavailable": self.unavailable, "table": self.table()}


def _check_ks(ks) -> tuple[int, ...]:
    try:
        vals = list(ks) if isinstance(ks, Iterable) else [ks]
    except TypeError:
        vals = [ks]
    out = []
    for k in vals:
        if isinstance(k, (bool, np.bool_)) or not isinstance(k, (int, np.integer)) or k < 1:
            raise InputError(f"ks: expected positive integers (frames superimposed), got {k!r}")
        out.append(int(k))
    if not out:
        raise InputError("ks: expected at least one k")
    return tuple(out)


def feature_density(frames, ks=(1, 2, 3, 4), detectors=None, *, display_mode: str = "saturate", params=None,
                    views=None, device=None) -> FeatureDensity:
    """Features per detector on the original frames (k = 1) and on superimposed views N_k (k >= 2): Fig. 16-18.

    View (k, e) is the frame ``e`` for k = 1 and ``display(superimpose(frames[e - k + 1 : e + 1], k), k,
    display_mode)`` for k >= 2: N_k of the k frames ending at ``e`` (Eq. 48), as 8 bits. Every k uses the same end
    frames ``e`` (default all from ``max(ks) - 1`` to the last), so the counts of different k compare frame by frame.

    ``display_mode="saturate"`` (default) is min(N_k, 255): the paper's N_k itself as an 8-bit image (N_k is a sum
    of absolute differences that grows with k, and the paper's point is that contours get *more intense* with
    more overlays, Fig. 15-18). ``"mean"`` (N_k / (k - 1)) keeps the contrast of one difference and so removes
    exactly the effect being measured; it is offered for comparison. The detectors' thresholds are absolute grey
    levels (FAST 10, ORB's FAST 20, BRISK 30), which is why the sum's growing contrast raises the counts.

    Args:
        frames: ``(T, H, W, C)`` uint8 (C in 1, 3, 4; BGR), or a sequence of ``(H, W, C)`` frames; host or device.
        ks: the depths k to evaluate (1 = the original frames), each <= T.
        detectors: names (default: the :data:`DETECTORS` this OpenCV has; the others are listed in
            ``unavailable``), naming a missing one raises :class:`DetectorUnavailable`.
        display_mode: how N_k becomes 8 bits, ``"saturate"`` or ``"mean"`` (:data:`relvis_warp.frames.DISPLAY_MODES`).
        params: optional ``{name: {param: value}}`` overrides of :data:`DEFAULT_PARAMS`.
        views: the end frames e (each in [max(ks) - 1, T - 1]); default all of them.
        device: where N_k is computed (default: the frames' device, else :func:`relvis_warp.default_device`).
    Returns:
        :class:`FeatureDensity` (counts ``(D, K, V)`` plus every parameter).
    Raises:
        InputError: an unknown ``display_mode``; ``ks`` not positive integers or larger than T; ``frames`` not
            uint8 ``(T, H, W, C)`` with C in (1, 3, 4), or empty; ``views`` out of range; ``params`` for a
            detector that is not run, or an unknown parameter.
        DetectorUnavailable: a detector named that this OpenCV lacks.

    Host copies: a host stack on a CUDA device is uploaded once; each view is read back with one copy, converted
    to grey once and shared by every detector. On the CPU everything stays in NumPy memory (no copy).
    """
    import warp as wp

    from . import frames as F
    from ._arrays import get_device

    if display_mode not in F.DISPLAY_MODES:
        raise InputError(f"display_mode: expected one of {F.DISPLAY_MODES}, got {display_mode!r}")
    ks = _check_ks(ks)
    if isinstance(frames, (list, tuple)):
        if not frames:
            raise InputError("frames: expected at least one frame, got an empty sequence")
        stack = np.stack([np.asarray(to_numpy(f)) for f in frames])
    else:
        stack = frames
    if isinstance(stack, np.ndarray):
        if stack.dtype != np.uint8:
            raise InputError(f"frames: expected uint8, got {stack.dtype}")
        if stack.ndim == 3:
            stack = stack[..., None]
        if stack.ndim != 4 or stack.shape[-1] not in (1, 3, 4) or 0 in stack.shape:
            raise InputError(f"frames: expected shape (T, H, W, C) with C in (1, 3, 4), got {stack.shape}")
    T = int(stack.shape[0])
    K = max(ks)
    if K > T:
        raise InputError(f"ks: k = {K} needs {K} frames, the stack has {T}")
    if views is None:
        ends = tuple(range(K - 1, T))
    else:
        ends = tuple(int(e) for e in views)
        bad = [e for e in ends if not K - 1 <= e < T]
        if bad:
            raise InputError(f"views: end frames must lie in [{K - 1}, {T - 1}] for k up to {K}, got {bad}")

    names = available_detectors() if detectors is None else tuple(str(d).lower() for d in detectors)
    unavailable = {}
    if detectors is None:
        cv2 = _cv2()
        for n in DETECTORS:
            if n not in names:
                try:
                    _factory(cv2, n)
                except DetectorUnavailable as e:
                    unavailable[n] = str(e)
    params = params or {}
    bad = sorted(set(params) - set(names))
    if bad:
        raise InputError(f"params: given for detector(s) {bad} that are not run ({list(names)})")
    dets = [make_detector(n, **params.get(n, {})) for n in names]

    if isinstance(stack, np.ndarray):
        dev = get_device(device)
        # one upload of the whole stack to a CUDA device; on the CPU the NumPy memory is used in place
        dstack = stack if dev.is_cpu else wp.array(np.ascontiguousarray(stack), dtype=wp.uint8, device=dev)
    else:
        dstack = stack
        dev = get_device(device) if device is not None else None
    counts = np.zeros((len(dets), len(ks), len(ends)), dtype=np.int64)
    for v, e in enumerate(ends):
        for j, k in enumerate(ks):
            if k == 1:
                view = dstack[e]
            else:
                N = F.superimpose(dstack[e - k + 1:e + 1], k, device=dev)
                view = F.display(N, k, display_mode, device=dev)
            gray = to_gray(view)  # the one device-to-host copy of this view (none for NumPy)
            for d, det in enumerate(dets):
                counts[d, j, v] = len(det.impl.detect(gray, None))
    dev_name = str(dev) if dev is not None else str(getattr(dstack, "device", "cpu"))
    shape = tuple(int(s) for s in stack.shape[1:])
    return FeatureDensity(detectors=tuple(d.name for d in dets), ks=ks, views=ends, counts=counts,
                          params={d.name: dict(d.params) for d in dets}, where={d.name: d.where for d in dets},
                          display_mode=display_mode, shape=shape, opencv=_cv2().__version__, device=dev_name,
                          unavailable=unavailable)
