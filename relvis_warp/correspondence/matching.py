"""Correspondences between two times (Fig. 19): Lucas-Kanade tracks or ORB matches, and the ways to pass them.

A set of correspondences is ``p1, p2`` (each ``(N, 2)``), one ``(N, 2, 2)`` array (``pairs[:, 0]`` at t1,
``pairs[:, 1]`` at t2; passed as ``p1`` with ``p2=None``) or a :class:`Matches` (its ``good`` pairs):
:func:`read_pairs` reads all three for every function of :mod:`relvis_warp.correspondence`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._arrays import to_numpy
from ..errors import InputError
from ..features import to_gray

__all__ = [
    "FLAG_CONSISTENT",
    "FLAG_FOUND",
    "FLAG_GEOMETRY",
    "FLAG_INSIDE",
    "GEOMETRIES",
    "LK_DEFAULTS",
    "METHODS",
    "ORB_DEFAULTS",
    "Matches",
    "match_features",
    "read_pairs",
    "read_points",
    "track",
]

METHODS = ("lk", "orb")
"""Correspondence methods of :func:`match_features`: pyramidal Lucas-Kanade (default) and ORB descriptors."""

FLAG_FOUND = 1
"""LK: tracked forwards and backwards (status 1 both ways); ORB: a best match exists."""
FLAG_CONSISTENT = 2
"""LK: forward-backward error <= ``fb_tol``; ORB: Lowe's ratio test passed."""
FLAG_GEOMETRY = 4
"""An inlier of the RANSAC fundamental matrix / homography (set only when the check ran)."""
FLAG_INSIDE = 8
"""The t2 position lies inside the image."""

LK_DEFAULTS = {"max_corners": 3000, "quality_level": 0.001, "min_distance": 5, "block_size": 7, "win_size": 21,
               "max_level": 3, "iterations": 30, "epsilon": 0.01, "fb_tol": 0.5, "geometry": None,
               "ransac_px": 1.0, "confidence": 0.999}
"""Lucas-Kanade defaults: Shi-Tomasi corners (``cv2.goodFeaturesToTrack``), a 21 x 21 window on 4 pyramid levels,
and a forward-backward check at 0.5 px."""
ORB_DEFAULTS = {"nfeatures": 5000, "ratio": 0.75, "geometry": "fundamental", "ransac_px": 1.0, "confidence": 0.999}
"""ORB defaults: 5000 features, Lowe's ratio 0.75 on Hamming distances, RANSAC fundamental matrix at 1 px."""
GEOMETRIES = (None, "fundamental", "homography")
"""The geometric checks of :func:`match_features` (``geometry=``): none, a fundamental matrix or a homography."""


@dataclass
class Matches:
    """Correspondences between the frames at t1 and t2 (:func:`match_features`).

    Args:
        pairs: ``(N, 2, 2)`` float64, ``pairs[i, 0]`` = (x, y) at t1, ``pairs[i, 1]`` at t2 (pixels).
        flags: ``(N,)`` uint8, the bits :data:`FLAG_FOUND`, :data:`FLAG_CONSISTENT`, :data:`FLAG_GEOMETRY`,
            :data:`FLAG_INSIDE`.
        good: ``(N,)`` bool: every check that ran passed (found, consistent, inside, and the geometry when
            ``geometry_checked``).
        error: ``(N,)`` float64: LK the forward-backward error (px; inf where not tracked), ORB the Hamming
            distance of the best match.
        method: ``"lk"`` or ``"orb"``.
        params: every parameter used.
        geometry_checked: whether RANSAC ran (it needs 8 pairs for a fundamental matrix, 4 for a homography).

    Each argument is kept as the attribute of the same name.

    Raises:
        Nothing beyond Python's ``TypeError`` for a missing argument (the fields are not validated).

    Examples:
        >>> import numpy as np
        >>> from relvis_warp.correspondence.matching import match_features
        >>> img = np.zeros((48, 48), np.uint8)
        >>> img[20:28, 20:28] = 255
        >>> m = match_features(img, np.roll(img, 2, axis=1), "lk")
        >>> m.method, m.p1.shape[1]
        ('lk', 2)
        >>> bool(np.allclose(m.p2[m.good] - m.p1[m.good], [2.0, 0.0], atol=0.1))
        True
    """

    pairs: np.ndarray
    flags: np.ndarray
    good: np.ndarray
    error: np.ndarray
    method: str
    params: dict = field(default_factory=dict)
    geometry_checked: bool = False

    @property
    def p1(self) -> np.ndarray:
        """``(G, 2)`` float64 t1 positions of the good pairs (pixels)."""
        return self.pairs[self.good, 0]

    @property
    def p2(self) -> np.ndarray:
        """``(G, 2)`` float64 t2 positions of the good pairs (pixels)."""
        return self.pairs[self.good, 1]

    def __len__(self) -> int:
        return int(self.pairs.shape[0])


def read_points(name: str, value) -> np.ndarray:
    """Pixel positions as a host float64 array.

    Args:
        name: the argument's name, for the error message.
        value: ``(N, 2)`` (x, y) pixels: NumPy, any device array the package takes, or nested sequences; an empty
            value is ``(0, 2)``.
    Returns:
        ``(N, 2)`` float64 NumPy (a device array is copied to the host once).
    Raises:
        InputError: not numbers, or not of shape ``(N, 2)``.
    """
    a = value if isinstance(value, np.ndarray) else to_numpy(value) if hasattr(value, "__array__") or \
        hasattr(value, "__cuda_array_interface__") or hasattr(value, "__dlpack__") else np.asarray(value)
    try:
        a = np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected an array of pixel coordinates, got {type(value).__name__}") from None
    if a.size == 0:
        return a.reshape(0, 2)
    if a.ndim != 2 or a.shape[1] != 2:
        raise InputError(f"{name}: expected shape (N, 2), got {a.shape}")
    return a


def read_pairs(p1, p2) -> tuple[np.ndarray, np.ndarray]:
    """A set of correspondences in any of its three forms (module doc) as two host arrays.

    Args:
        p1: ``(N, 2)`` t1 positions (pixels), or with ``p2=None`` an ``(N, 2, 2)`` array (t1, t2; x, y) or a
            :class:`Matches` (its good pairs).
        p2: ``(N, 2)`` t2 positions (pixels), or None.
    Returns:
        ``(P1, P2)``, float64 NumPy ``(N, 2)`` each (new arrays for the ``(N, 2, 2)`` and :class:`Matches` forms).
    Raises:
        InputError: a shape other than these, or ``p1`` and ``p2`` of different lengths.

    Examples:
        >>> import numpy as np
        >>> from relvis_warp.correspondence.matching import read_pairs
        >>> p1, p2 = read_pairs(np.zeros((3, 2, 2)), None)
        >>> p1.shape, p2.dtype
        ((3, 2), dtype('float64'))
    """
    if isinstance(p1, Matches) and p2 is None:
        g = p1.pairs[p1.good]
        return g[:, 0].copy(), g[:, 1].copy()
    if p2 is None:
        a = np.asarray(p1 if isinstance(p1, np.ndarray) else to_numpy(p1) if not isinstance(p1, (list, tuple))
                       else np.asarray(p1, dtype=np.float64), dtype=np.float64)
        if a.size == 0:
            return np.zeros((0, 2)), np.zeros((0, 2))
        if a.ndim != 3 or a.shape[1:] != (2, 2):
            raise InputError(f"pairs: expected shape (N, 2, 2) (t1, t2; x, y), got {a.shape}")
        return a[:, 0].copy(), a[:, 1].copy()
    a, b = read_points("p1", p1), read_points("p2", p2)
    if a.shape != b.shape:
        raise InputError(f"p1 {a.shape} and p2 {b.shape}: expected the same number of points")
    return a, b


def _gray(name: str, image) -> np.ndarray:
    try:
        return to_gray(image)
    except InputError as e:
        raise InputError(f"{name}: {e.problem}") from None


def _empty_matches(method: str, params: dict) -> Matches:
    return Matches(np.zeros((0, 2, 2)), np.zeros(0, np.uint8), np.zeros(0, bool), np.zeros(0), method, params)


def _geometry_check(cv2, a: np.ndarray, b: np.ndarray, geometry, px: float, conf: float):
    """RANSAC inlier mask ``(N,)`` bool, or None when the check cannot run (too few pairs, no model)."""
    if geometry is None:
        return None
    need = 8 if geometry == "fundamental" else 4
    if len(a) < need:
        return None
    a32, b32 = a.astype(np.float32), b.astype(np.float32)
    if geometry == "fundamental":
        method = getattr(cv2, "USAC_MAGSAC", cv2.FM_RANSAC)  # MAGSAC++ with degeneracy checks where present
        _, m = cv2.findFundamentalMat(a32, b32, method, px, conf, 5000)
    else:
        method = getattr(cv2, "USAC_MAGSAC", cv2.RANSAC)
        _, m = cv2.findHomography(a32, b32, method, px, maxIters=5000, confidence=conf)
    if m is None:
        return None
    return m.ravel().astype(bool)


def match_features(img1, img2, method: str = "lk", *, points=None, **params) -> Matches:
    """Temporal correspondence between the frames at t1 (``img1``) and t2 (``img2``).

    ``method="lk"`` (default): Shi-Tomasi corners of ``img1`` (or the given ``points``) tracked into ``img2`` by
    pyramidal Lucas-Kanade (``cv2.calcOpticalFlowPyrLK``) and back; a pair is consistent when the backward track
    returns within ``fb_tol`` px of where it started. ``method="orb"``: ORB keypoints and descriptors in both
    frames, the two nearest neighbours by Hamming distance, Lowe's ratio test, then RANSAC on a fundamental matrix
    (default) or a homography.

    Why LK is the default: the paper's correspondences are between frames a few frames apart (small motion), where
    LK gives sub-pixel positions for every trackable corner (the vanishing point, the temporal intersections and
    the depth from dr/dt all difference positions), also in weak texture, and the forward-backward check is a
    strong, cheap outlier test. ORB re-detects keypoints independently (positions quantised by its pyramid,
    repeatability well below 100 %) but survives large motion and rotation: use it for distant t1, t2.
    The fundamental matrix is ORB's default check because the scene is not planar (a homography would reject
    static points off the dominant plane); with a camera translating forward the FOE is the epipole and points of
    objects moving along the same direction (the overtaking car) stay inliers.

    Args:
        img1: the frame at t1, ``(H, W)`` or ``(H, W, C)`` uint8 (BGR); host or device (one host copy).
        img2: the frame at t2, of ``img1``'s size, likewise.
        method: ``"lk"`` or ``"orb"`` (:data:`METHODS`).
        points: LK only: ``(M, 2)`` positions at t1 (pixels) to track instead of detected corners.
        **params: overrides of :data:`LK_DEFAULTS` / :data:`ORB_DEFAULTS` (``geometry`` in :data:`GEOMETRIES`).
    Returns:
        :class:`Matches` (every candidate with its flags; ``good`` the ones to use). No features: an empty set.
    Raises:
        InputError: an unknown method, parameter or geometry; an image that is not uint8 ``(H, W[, C])`` or is
            empty; frames of different sizes; ``points`` not of shape ``(M, 2)``.
    """
    import cv2

    if method not in METHODS:
        raise InputError(f"method: expected one of {METHODS}, got {method!r}")
    defaults = LK_DEFAULTS if method == "lk" else ORB_DEFAULTS
    unknown = sorted(set(params) - set(defaults))
    if unknown:
        raise InputError(f"match_features({method!r}): unknown parameter(s) {unknown}; known: {sorted(defaults)}")
    p = dict(defaults)
    p.update(params)
    if p["geometry"] not in GEOMETRIES:
        raise InputError(f"geometry: expected one of {GEOMETRIES}, got {p['geometry']!r}")
    g1, g2 = _gray("img1", img1), _gray("img2", img2)
    if g1.shape != g2.shape:
        raise InputError(f"img1 {g1.shape} and img2 {g2.shape}: expected frames of the same size")
    h, w = g1.shape
    if method == "lk":
        if points is not None:
            pts = read_points("points", points)
            pts = pts[np.all(np.isfinite(pts), axis=1)]
            p["points"] = int(len(pts))
        else:
            c = cv2.goodFeaturesToTrack(g1, int(p["max_corners"]), float(p["quality_level"]),
                                        float(p["min_distance"]), blockSize=int(p["block_size"]))
            pts = np.zeros((0, 2)) if c is None else c.reshape(-1, 2).astype(np.float64)
        if len(pts) == 0:
            return _empty_matches(method, p)
        crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, int(p["iterations"]), float(p["epsilon"]))
        lk = {"winSize": (int(p["win_size"]), int(p["win_size"])), "maxLevel": int(p["max_level"]), "criteria": crit}
        a = pts.astype(np.float32).reshape(-1, 1, 2)
        b, st1, _ = cv2.calcOpticalFlowPyrLK(g1, g2, a, None, **lk)
        back, st2, _ = cv2.calcOpticalFlowPyrLK(g2, g1, b, None, **lk)
        a, b, back = a.reshape(-1, 2).astype(np.float64), b.reshape(-1, 2).astype(np.float64), \
            back.reshape(-1, 2).astype(np.float64)
        found = (st1.ravel() == 1) & (st2.ravel() == 1) & np.all(np.isfinite(b), axis=1)
        err = np.where(found, np.linalg.norm(back - a, axis=1), np.inf)
        consistent = found & (err <= float(p["fb_tol"]))
    else:
        orb = cv2.ORB_create(nfeatures=int(p["nfeatures"]))
        k1, d1 = orb.detectAndCompute(g1, None)
        k2, d2 = orb.detectAndCompute(g2, None)
        if d1 is None or d2 is None or len(k1) == 0 or len(k2) < 2:
            return _empty_matches(method, p)
        knn = cv2.BFMatcher(cv2.NORM_HAMMING).knnMatch(d1, d2, k=2)
        knn = [m for m in knn if len(m) == 2]
        if not knn:
            return _empty_matches(method, p)
        a = np.array([k1[m[0].queryIdx].pt for m in knn], dtype=np.float64)
        b = np.array([k2[m[0].trainIdx].pt for m in knn], dtype=np.float64)
        d_best = np.array([m[0].distance for m in knn], dtype=np.float64)
        d_next = np.array([m[1].distance for m in knn], dtype=np.float64)
        found = np.ones(len(a), bool)
        consistent = d_best < float(p["ratio"]) * d_next
        err = d_best
    inside = (b[:, 0] > -0.5) & (b[:, 0] < w - 0.5) & (b[:, 1] > -0.5) & (b[:, 1] < h - 0.5)
    flags = (found * FLAG_FOUND | consistent * FLAG_CONSISTENT | inside * FLAG_INSIDE).astype(np.uint8)
    cand = found & consistent & inside
    geo = _geometry_check(cv2, a[cand], b[cand], p["geometry"], float(p["ransac_px"]), float(p["confidence"]))
    good = cand.copy()
    if geo is not None:
        idx = np.flatnonzero(cand)
        flags[idx[geo]] |= FLAG_GEOMETRY
        good[idx[~geo]] = False
    return Matches(np.stack([a, b], axis=1), flags, good, err, method, p, geometry_checked=geo is not None)


def track(frames, points=None, **params) -> Matches:
    """Correspondences between the first and the last of a run of frames, by Lucas-Kanade from frame to frame.

    Between distant times t1, t2 one LK step fails where the motion is large and the patch deforms (near ground,
    near posts); chained through the frames in between, every step is small. Each step uses
    :func:`match_features` ``(method="lk")`` with ``params`` (its forward-backward check included); a point
    stays good only while every step is good. The position error grows like the square root of the steps while
    the displacement grows like their number, so distant times give better depth
    (:func:`relvis_warp.correspondence.near_far`).

    Args:
        frames: a sequence of ``(H, W[, C])`` uint8 frames (t1 first, t2 last), at least two.
        points: ``(M, 2)`` positions in the first frame (pixels; default: its Shi-Tomasi corners).
        **params: overrides of :data:`LK_DEFAULTS`, for every step.
    Returns:
        :class:`Matches` from the first to the last frame; ``error`` is the largest step forward-backward error
        (px) and ``params["steps"]`` the number of steps.
    Raises:
        InputError: fewer than two frames, or any of :func:`match_features`'s reasons.
    """
    frames = list(frames)
    if len(frames) < 2:
        raise InputError(f"frames: expected at least 2 frames to track through, got {len(frames)}")
    first = match_features(frames[0], frames[1], "lk", points=points, **params)
    a = first.pairs[:, 0].copy()
    cur = first.pairs[:, 1].copy()
    good = first.good.copy()
    flags = first.flags.copy()
    err = first.error.copy()
    for f0, f1 in zip(frames[1:-1], frames[2:], strict=True):
        if not good.any():
            break
        idx = np.flatnonzero(good)
        m = match_features(f0, f1, "lk", points=cur[idx], **params)
        # points are tracked in order; a non-finite start is dropped by match_features, which cannot happen here
        cur[idx] = m.pairs[:, 1]
        good[idx] &= m.good
        flags[idx] &= m.flags
        err[idx] = np.maximum(err[idx], m.error)
    p = dict(first.params)
    p["steps"] = len(frames) - 1
    return Matches(np.stack([a, cur], axis=1), flags, good, err, "lk", p, geometry_checked=first.geometry_checked)
