"""Temporal correspondences, the vanishing point, the Fig. 20 mask check, temporal intersections, near and far
(Fig. 19-21).

The paper superimposes two frames of one moving camera (t1, t2), connects corresponding features and observes
that (Fig. 19-20) the lines through each feature's two positions meet at the vanishing point (here: the focus
of expansion, FOE), that they follow the parabolic mask of Eq. 47 centred there, and that the distance between
corresponding features tells near from far; and (Fig. 21) that the line through two features of one time, drawn
at t1 and at t2, is parallel for objects at rest and crosses ("temporal intersection") when one of them moves.

Conventions: pixels ``(x, y)`` = (column, row), centres at integers (OpenCV). A set of correspondences is either
``p1, p2`` (each ``(N, 2)``) or one ``(N, 2, 2)`` array ``pairs`` (``pairs[:, 0]`` at t1, ``pairs[:, 1]`` at t2;
pass it as ``p1`` with ``p2=None``), or a :class:`Matches` (its ``good`` pairs). Times in seconds, speeds in
m/s, depths in metres.

The geometry assumes the image motion of static points is a pure translation flow (radial from the FOE). Camera
rotation between t1 and t2 adds a rotational flow that moves the lines off the FOE: remove it first with
:func:`derotate` (from the IMU's gyroscope or, in tests, the synthetic scene's truth).

Functions never fail on degenerate data (no features, one feature, all lines parallel or collinear, zero motion):
they say so (``found=False`` and a ``reason``, or ``"undefined"``), with ``None`` rather than NaN in the fields a
record or table takes (:meth:`VanishingPoint.as_record`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._arrays import to_numpy
from ..errors import InputError

__all__ = [
    "FLAG_CONSISTENT",
    "FLAG_FOUND",
    "FLAG_GEOMETRY",
    "FLAG_INSIDE",
    "INTERSECTION_KINDS",
    "METHODS",
    "MaskAgreement",
    "Matches",
    "NearFar",
    "TemporalIntersections",
    "VanishingPoint",
    "cluster_features",
    "derotate",
    "mask_agreement",
    "match_features",
    "near_far",
    "spearman",
    "temporal_intersections",
    "track",
    "vanishing_point",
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


# ------------------------------------------------------------------------------------------------------------------
# input helpers


def _points(name: str, value) -> np.ndarray:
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


def _pairs(p1, p2) -> tuple[np.ndarray, np.ndarray]:
    """``(P1, P2)`` float64 ``(N, 2)`` each from ``p1, p2``, a ``(N, 2, 2)`` array or a :class:`Matches`."""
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
    a, b = _points("p1", p1), _points("p2", p2)
    if a.shape != b.shape:
        raise InputError(f"p1 {a.shape} and p2 {b.shape}: expected the same number of points")
    return a, b


def _gray(name: str, image) -> np.ndarray:
    from ..features import to_gray

    try:
        return to_gray(image)
    except InputError as e:
        raise InputError(f"{name}: {e.problem}") from None


def _vp_point(vp) -> np.ndarray | None:
    """A finite ``(2,)`` point from a :class:`VanishingPoint` (None when not found) or an array."""
    if vp is None:
        return None
    if isinstance(vp, VanishingPoint):
        return None if not vp.found else np.asarray(vp.point, dtype=np.float64)
    v = np.asarray(to_numpy(vp) if not isinstance(vp, (list, tuple, np.ndarray)) else vp, dtype=np.float64)
    if v.shape != (2,):
        raise InputError(f"vp: expected a VanishingPoint or a point (x, y), got shape {v.shape}")
    return v if np.all(np.isfinite(v)) else None


def _positive(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a number, got {value!r}") from None
    if not (np.isfinite(v) and v > 0):
        raise InputError(f"{name}: expected a positive finite number, got {value!r}")
    return v


# ------------------------------------------------------------------------------------------------------------------
# correspondences between two times


@dataclass
class Matches:
    """Correspondences between the frames at t1 and t2 (:func:`match_features`).

    Attributes:
        pairs: ``(N, 2, 2)`` float64, ``pairs[i, 0]`` = (x, y) at t1, ``pairs[i, 1]`` at t2 (pixels).
        flags: ``(N,)`` uint8, the bits :data:`FLAG_FOUND`, :data:`FLAG_CONSISTENT`, :data:`FLAG_GEOMETRY`,
            :data:`FLAG_INSIDE`.
        good: ``(N,)`` bool: every check that ran passed (found, consistent, inside, and the geometry when
            ``geometry_checked``).
        error: ``(N,)`` float64: LK the forward-backward error (px; inf where not tracked), ORB the Hamming
            distance of the best match.
        method: ``"lk"`` or ``"orb"``; params: every parameter used; geometry_checked: whether RANSAC ran (it
            needs 8 pairs for a fundamental matrix, 4 for a homography).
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
        """``(G, 2)`` t1 positions of the good pairs."""
        return self.pairs[self.good, 0]

    @property
    def p2(self) -> np.ndarray:
        """``(G, 2)`` t2 positions of the good pairs."""
        return self.pairs[self.good, 1]

    def __len__(self) -> int:
        return int(self.pairs.shape[0])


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
        img1, img2: ``(H, W)`` or ``(H, W, C)`` uint8 (BGR), the same shape; host or device (one host copy each).
        method: ``"lk"`` or ``"orb"``.
        points: LK only: ``(M, 2)`` positions at t1 to track instead of detected corners.
        params: overrides of :data:`LK_DEFAULTS` / :data:`ORB_DEFAULTS` (``geometry`` in
            ``(None, "fundamental", "homography")``).
    Returns:
        :class:`Matches` (every candidate with its flags; ``good`` the ones to use). No features: an empty set.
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
            pts = _points("points", points)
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
    the displacement grows like their number, so distant times give better depth (:func:`near_far`).

    Args:
        frames: a sequence of ``(H, W[, C])`` uint8 frames (t1 first, t2 last), at least two.
        points: ``(M, 2)`` positions in the first frame (default: its Shi-Tomasi corners).
    Returns:
        :class:`Matches` from the first to the last frame; ``error`` is the largest step forward-backward error.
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


def derotate(points, K, R) -> np.ndarray:
    """Pixels seen by a camera rotated by ``R``, mapped back: ``p' ~ K R K^-1 p`` (homogeneous).

    To remove the rotation between the frames at t1 and t2, map the t2 points into the t1 camera's orientation
    with ``R = R1^T R2`` (``R1``, ``R2`` camera -> world rotations, e.g. ``truth.R[i1].T @ truth.R[i2]`` of a
    :class:`~relvis_warp.io.synthetic.SyntheticScene`, or the gyroscope's integrated rotation). The remaining flow
    is the translation's, radial from the FOE of the t1 camera. Points that map to infinity become NaN.

    Args:
        points: ``(N, 2)`` pixels; K: ``(3, 3)`` intrinsics; R: ``(3, 3)`` rotation.
    Returns:
        ``(N, 2)`` float64.
    """
    p = _points("points", points)
    Km = np.asarray(K, dtype=np.float64)
    Rm = np.asarray(R, dtype=np.float64)
    if Km.shape != (3, 3) or Rm.shape != (3, 3):
        raise InputError(f"K, R: expected (3, 3) matrices, got {Km.shape} and {Rm.shape}")
    H = Km @ Rm @ np.linalg.inv(Km)
    q = np.concatenate([p, np.ones((len(p), 1))], axis=1) @ H.T
    with np.errstate(divide="ignore", invalid="ignore"):
        out = q[:, :2] / q[:, 2:3]
    out[~np.isfinite(out).all(axis=1)] = np.nan
    return out


# ------------------------------------------------------------------------------------------------------------------
# the vanishing point (focus of expansion)


@dataclass
class VanishingPoint:
    """:func:`vanishing_point`'s result.

    Attributes:
        found: whether a finite vanishing point was determined.
        point: ``(2,)`` float64 (x, y) in pixels, or None.
        residual: RMS perpendicular distance (px) of the inlier lines from ``point``, or None.
        inliers: ``(N,)`` bool over the input correspondences (all False when not found).
        n_lines: the usable lines (finite, displacement >= ``min_disp``); n_inliers: lines used for ``point``.
        reason: why not found ("" when found).
        params: the parameters used.
    """

    found: bool
    point: np.ndarray | None
    residual: float | None
    inliers: np.ndarray
    n_lines: int
    n_inliers: int
    reason: str = ""
    params: dict = field(default_factory=dict)

    def as_record(self, prefix: str = "vp_") -> dict:
        """A flat, NaN-free dict for a table row: found, x, y, residual_px (None when not found), lines, inliers,
        reason."""
        x, y = (float(self.point[0]), float(self.point[1])) if self.found else (None, None)
        return {f"{prefix}found": bool(self.found), f"{prefix}x": x, f"{prefix}y": y,
                f"{prefix}residual_px": None if self.residual is None else float(self.residual),
                f"{prefix}lines": int(self.n_lines), f"{prefix}inliers": int(self.n_inliers),
                f"{prefix}reason": self.reason}


def _lines(P1, P2, min_disp):
    d = P2 - P1
    L = np.hypot(d[:, 0], d[:, 1])
    usable = np.all(np.isfinite(P1), axis=1) & np.all(np.isfinite(P2), axis=1) & np.isfinite(L) & (L >= min_disp)
    with np.errstate(divide="ignore", invalid="ignore"):
        n = np.stack([-d[:, 1], d[:, 0]], axis=1) / L[:, None]
    c = np.einsum("ij,ij->i", n, P1)
    return n, c, L, usable


def _solve(n, c, w):
    """Weighted least squares intersection of lines n . x = c: ``(x, conditioning)``; x None when singular."""
    A = np.einsum("i,ij,ik->jk", w, n, n)
    b = np.einsum("i,ij,i->j", w, n, c)
    ev = np.linalg.eigvalsh(A)
    cond = ev[0] / ev[1] if ev[1] > 0 else 0.0
    if not cond > 1e-10:
        return None, cond
    return np.linalg.solve(A, b), cond


def _line_sigma(x, mid, L, tol_px, sigma_px):
    """The standard deviation (px) of the perpendicular distance of each line from the point x."""
    r = np.hypot(mid[:, 0] - x[..., 0, None], mid[:, 1] - x[..., 1, None])
    return np.sqrt(tol_px ** 2 + 2.0 * (sigma_px * r / L) ** 2)


def vanishing_point(p1, p2=None, *, min_disp: float = 0.5, tol_px: float = 1.0, sigma_px: float = 0.25,
                    threshold: float = 3.0, weights: str = "length", iterations: int = 256, seed: int = 0,
                    max_distance: float = 1e5, min_inliers: int = 2) -> VanishingPoint:
    """The focus of expansion: a robust least-squares intersection of the lines through each correspondence.

    Each correspondence (p1_i -> p2_i) of displacement length L_i >= ``min_disp`` px gives the line
    ``n_i . x = c_i`` (n_i its unit normal, c_i = n_i . p1_i). The perpendicular distance of a line from a point x,
    d_i = |n_i . x - c_i|, has the standard deviation ``s_i = sqrt(tol_px^2 + 2 (sigma_px r_i / L_i)^2)``: the
    point's own tolerance plus the direction error of a line through two points with ``sigma_px`` position noise
    each, extrapolated over the distance r_i from the line's midpoint to x. So a line's weight grows with its
    length: a long displacement has a well-defined direction. Method:

    1. RANSAC: intersections of line pairs (drawn with probability proportional to L_i; every pair when there are
       few), scored by the summed length L_i of the lines with d_i <= ``threshold`` s_i (a score that does not
       favour candidates close to many lines, as a 1 / s_i^2 score would).
    2. Iteratively reweighted least squares on those lines: minimise sum w_i b_i d_i^2 with w_i = 1 / s_i^2
       (``weights="length"``, the default) or w_i = 1 (``"uniform"``) and Tukey's biweight
       b_i = (1 - (d_i / (``threshold`` s_i))^2)^2 (so lines near the threshold count less), re-selecting the
       lines with d_i <= ``threshold`` s_i and recomputing s_i and b_i at the new point until it is stable (at
       most 50 rounds).

    Degenerate data gives ``found=False`` with a reason, never an exception or NaN: fewer than 2 usable lines
    (no features, one feature, zero displacement), all lines parallel (the vanishing point is at infinity) or all
    on one line (collinear: any point of it fits), fewer than ``min_inliers`` consistent lines, or a point
    farther than ``max_distance`` px from the lines.

    Args:
        p1, p2: correspondences (module doc): ``(N, 2)`` each, or ``(N, 2, 2)`` / :class:`Matches` with p2=None.
        min_disp: the shortest displacement (px) that gives a line.
        tol_px, sigma_px, threshold: the consistency test above (px, px, standard deviations).
        seed: RANSAC's random generator (the result is deterministic).
    Returns:
        :class:`VanishingPoint` (point, residual, inlier mask over the N input pairs). The residual is the RMS
        perpendicular distance (px) of the inlier lines from the point, weighted by w_i (so it is the figure of the
        well-determined lines; a short line far away is an inlier with a large distance and a small weight).
    """
    P1, P2 = _pairs(p1, p2)
    N = len(P1)
    prm = {"min_disp": min_disp, "tol_px": tol_px, "sigma_px": sigma_px, "threshold": threshold,
           "weights": weights, "iterations": iterations, "seed": seed, "max_distance": max_distance,
           "min_inliers": min_inliers}
    if weights not in ("length", "uniform"):
        raise InputError(f"weights: expected 'length' or 'uniform', got {weights!r}")
    tol, sig, thr = float(tol_px), float(sigma_px), float(threshold)
    if not (tol > 0 and sig >= 0 and thr > 0):
        raise InputError(f"tol_px > 0, sigma_px >= 0, threshold > 0 expected, got {tol_px}, {sigma_px}, {threshold}")
    none = np.zeros(N, bool)

    def fail(reason, n_lines):
        return VanishingPoint(False, None, None, none.copy(), int(n_lines), 0, reason, prm)

    n, c, L, usable = _lines(P1, P2, float(min_disp))
    idx = np.flatnonzero(usable)
    if len(idx) < 2:
        return fail(f"fewer than 2 lines with a displacement >= {min_disp:g} px ({len(idx)} of {N} pairs)", len(idx))
    n, c, L = n[idx], c[idx], L[idx]
    mid = 0.5 * (P1[idx] + P2[idx])
    x0, _ = _solve(n, c, L)
    if x0 is None:
        # every normal is (anti)parallel: parallel lines, or one line
        spread = np.ptp(c * np.sign(n @ n[0]))
        what = "collinear (all on one line)" if spread <= tol else "parallel (the vanishing point is at infinity)"
        return fail(f"the lines are {what}", len(idx))

    def weight(x):
        s = _line_sigma(x, mid, L, tol, sig)
        return s, (1.0 / s ** 2 if weights == "length" else np.ones_like(s))

    k = len(idx)
    rng = np.random.default_rng(seed)
    if k * (k - 1) // 2 <= iterations:
        ia, ib = np.triu_indices(k, 1)
    else:
        prob = L / L.sum()
        ia = rng.choice(k, size=iterations, p=prob)
        ib = rng.choice(k, size=iterations, p=prob)
    det = n[ia, 0] * n[ib, 1] - n[ia, 1] * n[ib, 0]
    ok = np.abs(det) > 1e-9
    ia, ib, det = ia[ok], ib[ok], det[ok]
    if len(ia):
        xs = np.stack([(c[ia] * n[ib, 1] - c[ib] * n[ia, 1]) / det, (n[ia, 0] * c[ib] - n[ib, 0] * c[ia]) / det], 1)
        s = _line_sigma(xs, mid, L, tol, sig)
        d = np.abs(xs @ n.T - c[None, :])
        score = ((d <= thr * s) * L[None, :]).sum(axis=1)
        x = xs[int(np.argmax(score))]
    else:
        x = x0

    def consistent(x):
        s, w = weight(x)
        d = np.abs(n @ x - c)
        e = d / (thr * s)
        # Tukey's biweight on the normalised distance: lines near the threshold count less
        return e <= 1.0, d, w, w * np.clip(1.0 - e * e, 0.0, None) ** 2

    inl, d, w, wr = consistent(x)
    for _ in range(50):
        if inl.sum() < 2:
            break
        xn, _ = _solve(n[inl], c[inl], wr[inl])
        if xn is None:
            break
        moved = float(np.hypot(*(xn - x)))
        x = xn
        new, d, w, wr = consistent(x)
        if np.array_equal(new, inl) and moved < 1e-6:
            break
        inl = new
    inl, d, w, wr = consistent(x)
    if inl.sum() < max(2, int(min_inliers)):
        return fail(f"fewer than {max(2, int(min_inliers))} lines agree on one point ({int(inl.sum())} of {k})", k)
    if _solve(n[inl], c[inl], w[inl])[0] is None:
        return fail("the consistent lines are parallel or collinear", k)
    if not np.all(np.isfinite(x)) or np.min(np.hypot(*(mid - x).T)) > float(max_distance):
        return fail(f"the intersection lies farther than {max_distance:g} px (at infinity)", k)
    resid = float(np.sqrt(np.sum(w[inl] * d[inl] ** 2) / np.sum(w[inl])))
    mask = none.copy()
    mask[idx[inl]] = True
    return VanishingPoint(True, x, resid, mask, k, int(inl.sum()), "", prm)


# ------------------------------------------------------------------------------------------------------------------
# the parabolic mask (Fig. 20)


@dataclass
class MaskAgreement:
    """:func:`mask_agreement`'s result.

    Attributes:
        found: whether a vanishing point was given (else everything is empty and ``share`` None).
        share: ``n_agree / n_used`` (None when nothing is usable).
        n_used: correspondences with a displacement >= ``min_disp``; n_agree: those along the mask's rays.
        agree: ``(N,)`` bool; distance: ``(N,)`` perpendicular distance (px) from the vanishing point to each
            line (inf where unusable); outward: ``(N,)`` bool, r2 > r1 (moving out along the ray: approaching).
        mask_t1, mask_t2: ``(N,)`` float32 values of the Eq. 47 mask at each endpoint (nearest pixel, clipped
            to the image; 0 where not finite).
        mask: the ``(H, W)`` float32 mask (with ``return_mask=True``), else None.
        reason, params.
    """

    found: bool
    share: float | None
    n_used: int
    n_agree: int
    agree: np.ndarray
    distance: np.ndarray
    outward: np.ndarray
    mask_t1: np.ndarray
    mask_t2: np.ndarray
    mask: np.ndarray | None = None
    reason: str = ""
    params: dict = field(default_factory=dict)


def mask_agreement(p1, p2, vp, shape, *, tol_px: float = 1.0, sigma_px: float = 0.25, threshold: float = 3.0,
                   min_disp: float = 0.5, scale=None, return_mask: bool = False, device=None) -> MaskAgreement:
    """The share of correspondences that follow the structure of the Fig. 20 mask centred at the vanishing point.

    The mask is :func:`relvis_warp.mask.parabolic_mask` (Eq. 47, parabolic form, determinant) centred at ``vp``.
    Its value at offset (rho, phi) from the centre is m = t / (1 + t) with t = rho |sin(4 phi) / 8|^(1/4) / s
    (s the scale): it is zero on the four lines through the vanishing point (phi = 0, 45, 90, 135 deg) and grows
    *linearly in rho along every ray* through it, so the rays through the vanishing point are the mask's
    geometric lines, and a correspondence follows the mask when both its endpoints lie on one ray.

    Definition: a correspondence with displacement L >= ``min_disp`` px *agrees* when the perpendicular distance
    d from the vanishing point to its line is at most ``threshold`` s, s = sqrt(tol_px^2 + 2 (sigma_px r / L)^2)
    (the test :func:`vanishing_point` uses for its inliers: r the distance from the line's midpoint to the
    vanishing point), and both endpoints lie on the same side of it ((p1 - vp) . (p2 - vp) > 0: one ray, not
    across the centre). ``share`` = agreeing / usable. ``sigma_px=0`` makes the tolerance a fixed
    ``threshold * tol_px``.

    Args:
        p1, p2: correspondences (module doc); vp: a :class:`VanishingPoint` or (x, y); shape: the image ``(H, W)``.
        scale: the mask's pixels per unit (default ``min(H, W) / 4``, as ``parabolic_mask``).
        return_mask: also return the ``(H, W)`` mask (for overlays with :func:`relvis_warp.mask.apply_mask`).
    Returns:
        :class:`MaskAgreement`; with no vanishing point ``found=False``, ``share=None``.
    """
    from ..mask import parabolic_mask

    P1, P2 = _pairs(p1, p2)
    N = len(P1)
    try:
        h, w = (int(v) for v in tuple(shape)[:2])
    except (TypeError, ValueError):
        raise InputError(f"shape: expected (H, W), got {shape!r}") from None
    prm = {"tol_px": tol_px, "sigma_px": sigma_px, "threshold": threshold, "min_disp": min_disp, "scale": scale}
    zf = np.zeros(N, np.float32)
    v = _vp_point(vp)
    if v is None:
        return MaskAgreement(False, None, 0, 0, np.zeros(N, bool), np.full(N, np.inf), np.zeros(N, bool), zf, zf.copy(),
                             None, "no vanishing point", prm)
    n, c, L, usable = _lines(P1, P2, float(min_disp))
    with np.errstate(invalid="ignore"):
        dist = np.where(usable, np.abs(n @ v - c), np.inf)
        sd = _line_sigma(v, 0.5 * (P1 + P2), np.where(usable, L, 1.0), float(tol_px), float(sigma_px))
        same_side = np.einsum("ij,ij->i", P1 - v, P2 - v) > 0
        agree = usable & (dist <= float(threshold) * sd) & same_side
        outward = usable & (np.hypot(*(P2 - v).T) > np.hypot(*(P1 - v).T))
    m = parabolic_mask((h, w), (float(v[0]), float(v[1])), scale=scale, device=device)
    m = np.asarray(to_numpy(m))

    def sample(P):
        out = np.zeros(N, np.float32)
        ok = np.all(np.isfinite(P), axis=1)
        if h * w and ok.any():
            cc = np.clip(np.floor(P[ok, 0] + 0.5), 0, w - 1).astype(np.int64)
            rr = np.clip(np.floor(P[ok, 1] + 0.5), 0, h - 1).astype(np.int64)
            out[ok] = m[rr, cc]
        return out

    used = int(usable.sum())
    n_agree = int(agree.sum())
    return MaskAgreement(True, (n_agree / used) if used else None, used, n_agree, agree, dist, outward, sample(P1),
                         sample(P2), m if return_mask else None, "" if used else "no usable correspondence", prm)


# ------------------------------------------------------------------------------------------------------------------
# temporal intersections (Fig. 21)

INTERSECTION_KINDS = ("undefined", "parallel", "intersecting", "diverging")
"""Per pair of features: ``kind`` codes 0..3 of :func:`temporal_intersections`."""


@dataclass
class TemporalIntersections:
    """:func:`temporal_intersections`'s result.

    Attributes:
        pairs: ``(P, 2)`` int64 feature indices (i, j).
        kind: ``(P,)`` int8 codes into :data:`INTERSECTION_KINDS`; see :attr:`kind_names`.
        gaps: ``(P, 2)`` float64 (g_i, g_j): the perpendicular offsets (px) of each feature's t2 position from the
            t1 line through both (the signed distance of the t2 line from the t1 line at each feature).
        point: ``(P, 2)`` float64 intersection of the t1 and t2 lines (px); NaN where none (parallel, undefined).
        mu: ``(P,)`` the intersection's position on the t2 segment (0 at feature i, 1 at j; NaN where none).
        counts: ``{kind: number of pairs}``.
        objects: per cluster label (when ``labels`` were given) a dict: ``label``, ``n_features``, ``partners``
            (other clusters with a defined relation), ``parallel`` / ``intersecting`` / ``diverging`` (partner
            clusters of each majority kind), ``share`` (intersecting / partners, None without partners),
            ``verdict`` (``"static"``, ``"moving"`` or ``"undetermined"``).
        params.
    """

    pairs: np.ndarray
    kind: np.ndarray
    gaps: np.ndarray
    point: np.ndarray
    mu: np.ndarray
    counts: dict
    objects: list = field(default_factory=list)
    params: dict = field(default_factory=dict)

    @property
    def kind_names(self) -> np.ndarray:
        """``(P,)`` the kinds as strings."""
        return np.asarray(INTERSECTION_KINDS, dtype=object)[self.kind]

    def verdicts(self) -> dict:
        """``{label: verdict}`` of :attr:`objects`."""
        return {o["label"]: o["verdict"] for o in self.objects}


def _classify_pairs(P1, P2, ii, jj, tol, min_length, margin):
    a1, b1 = P1[ii], P1[jj]
    a2, b2 = P2[ii], P2[jj]
    d1, d2 = b1 - a1, b2 - a2
    L1, L2 = np.hypot(*d1.T), np.hypot(*d2.T)
    ok = np.isfinite(L1) & np.isfinite(L2) & (L1 >= min_length) & (L2 >= min_length)
    with np.errstate(divide="ignore", invalid="ignore"):
        nrm = np.stack([-d1[:, 1], d1[:, 0]], 1) / L1[:, None]
        gi = np.einsum("ij,ij->i", nrm, a2 - a1)
        gj = np.einsum("ij,ij->i", nrm, b2 - a1)
    kind = np.zeros(len(ii), np.int8)
    still = np.minimum(np.abs(gi), np.abs(gj)) <= tol  # a feature that does not move across the pair's line
    coincide = (np.abs(gi) <= tol) & (np.abs(gj) <= tol)
    par = ok & ~coincide & (np.abs(gj - gi) <= tol)
    rest = ok & ~coincide & ~par & ~still
    with np.errstate(divide="ignore", invalid="ignore"):
        mu = np.where(rest, gi / (gi - gj), np.nan)
        clear = rest & (np.minimum(np.abs(mu), np.abs(mu - 1.0)) >= margin)  # not at (or next to) a feature
    kind[par] = 1
    kind[clear & (mu > 0) & (mu < 1)] = 2
    kind[clear & ((mu < 0) | (mu > 1))] = 3
    mu = np.where(kind >= 2, mu, np.nan)
    point = a2 + mu[:, None] * d2
    gaps = np.stack([gi, gj], 1)
    gaps[~ok] = np.nan
    return kind, gaps, point, mu


def _two_colour(ids, edges):
    """Signs (0 / 1) for the nodes of a signed graph: ``edges[(a, b)] = (opposite, weight)``. A maximum-weight
    spanning forest fixes the signs, then nodes flip while that raises the weight of satisfied edges."""
    parent = {u: u for u in ids}

    def find(u):
        while parent[u] != u:
            parent[u] = parent[parent[u]]
            u = parent[u]
        return u

    tree = {u: [] for u in ids}
    for (a, b), (opp, _w) in sorted(edges.items(), key=lambda e: -e[1][1]):
        ra, rb = find(a), find(b)
        if ra != rb:
            parent[ra] = rb
            tree[a].append((b, opp))
            tree[b].append((a, opp))
    colour, comp = {}, {}
    for root in ids:
        if root in colour:
            continue
        colour[root], comp[root] = 0, root
        stack = [root]
        while stack:
            u = stack.pop()
            for v, opp in tree[u]:
                if v not in colour:
                    colour[v], comp[v] = colour[u] ^ int(opp), root
                    stack.append(v)
    adj = {u: [] for u in ids}
    for (a, b), (opp, w) in edges.items():
        adj[a].append((b, opp, w))
        adj[b].append((a, opp, w))
    for _ in range(10):
        changed = False
        for u in ids:
            keep = sum(w for v, opp, w in adj[u] if (colour[u] ^ colour[v]) == int(opp))
            flip = sum(w for v, opp, w in adj[u] if ((1 - colour[u]) ^ colour[v]) == int(opp))
            if flip > keep:
                colour[u] ^= 1
                changed = True
        if not changed:
            break
    return colour, comp


def _object_verdicts(P1, P2, lab, tol, min_length, margin, per_objects, min_share, rng, vp):
    ids = [int(u) for u in np.unique(lab) if u >= 0]
    members = {u: np.flatnonzero(lab == u) for u in ids}
    votes, chunks = {}, []
    for a_i, a in enumerate(ids):
        for b in ids[a_i + 1:]:
            ma, mb = members[a], members[b]
            if len(ma) * len(mb) <= per_objects:
                gi_, gj_ = np.meshgrid(ma, mb, indexing="ij")
                pr = np.stack([gi_.ravel(), gj_.ravel()], 1)
            else:
                pr = np.stack([rng.choice(ma, per_objects), rng.choice(mb, per_objects)], 1)
            k, _, _, _ = _classify_pairs(P1, P2, pr[:, 0], pr[:, 1], tol, min_length, margin)
            votes[(a, b)] = np.bincount(k, minlength=4)
            chunks.append(pr)
    obj_pairs = np.concatenate(chunks) if chunks else np.zeros((0, 2), np.int64)
    # the relation of two objects: intersecting (opposite signs of s - 1) against parallel + diverging (same sign)
    edges, rel = {}, {}
    for key, v in votes.items():
        opp, same, total = int(v[2]), int(v[1] + v[3]), int(v.sum())
        if opp == same or opp + same < min_share * total:
            rel[key] = 0
            continue
        rel[key] = 2 if opp > same else (1 if v[1] >= v[3] else 3)
        edges[key] = (opp > same, abs(opp - same))
    colour, comp = _two_colour(ids, edges)
    linked = {u for key in edges for u in key}
    # per connected part, which colour is the scene at rest: the one that expands from the vanishing point
    # (a camera driving forward) when vp is given, else the one with more objects
    groups = {}
    if vp is not None:
        grow = np.sign(np.hypot(*(P2 - vp).T) - np.hypot(*(P1 - vp).T))
        for u in linked:
            groups.setdefault(comp[u], [0.0, 0.0])[colour[u]] += float(np.nansum(grow[members[u]]))
    else:
        for u in linked:
            groups.setdefault(comp[u], [0, 0])[colour[u]] += 1
    objects = []
    for a in ids:
        kinds = [rel[(min(a, b), max(a, b))] for b in ids if b != a]
        kinds = [k for k in kinds if k > 0]
        partners = len(kinds)
        inter = sum(k == 2 for k in kinds)
        if a not in linked:
            verdict = "undetermined"
        else:
            n0, n1 = groups[comp[a]]
            if n0 == n1:
                verdict = "undetermined"
            else:
                verdict = "static" if colour[a] == (0 if n0 > n1 else 1) else "moving"
        objects.append({"label": a, "n_features": int(len(members[a])), "partners": partners,
                        "parallel": sum(k == 1 for k in kinds), "intersecting": inter,
                        "diverging": sum(k == 3 for k in kinds), "share": inter / partners if partners else None,
                        "verdict": verdict})
    return objects, obj_pairs


def temporal_intersections(p1, p2=None, pairs=None, labels=None, *, tol_px: float = 0.5, min_length: float = 5.0,
                           margin: float = 0.1, max_pairs: int = 100_000, pairs_per_objects: int = 64,
                           min_share: float = 0.25, vp=None, seed: int = 0) -> TemporalIntersections:
    """Temporal intersections (Fig. 21): for two features i, j, the line through them at t1 and the line through
    them at t2, classified as parallel, intersecting or diverging, and a static / moving verdict per object.

    Geometry. Let g_i, g_j be the signed perpendicular offsets of the t2 positions from the t1 line (the distance
    of the t2 line from the t1 line, measured at each feature). Along the t2 line that distance is linear, so

    * ``parallel``: ``|g_j - g_i| <= tol_px`` (the t2 line turns by less than ``tol_px`` over the pair's extent);
    * otherwise the lines meet at ``point`` = p2_i + mu (p2_j - p2_i), mu = g_i / (g_i - g_j) (0 at feature i,
      1 at j): ``intersecting`` when they cross *between* the features, ``margin`` < mu < 1 - ``margin`` (g_i, g_j
      of opposite signs), ``diverging`` when they meet outside, mu < -``margin`` or mu > 1 + ``margin`` (same
      sign, different size: the gap between the lines grows from one feature to the other);
    * ``undefined``: the pair spans less than ``min_length`` px at t1 or t2, a position is not finite, both
      offsets are within ``tol_px`` (the pair's line passes through the FOE: the two lines coincide), one is
      (a feature that does not move across the line, e.g. a point at infinity), or the lines meet within
      ``margin`` of a feature: the boundary between intersecting and diverging, which position noise decides.

    What it means (derived in docs/equations.md, "Features"). Under a translating camera every point moves
    radially from the FOE f, p2 - f = s (p1 - f), with s = Z1 / Z2: s > 1 approaching (every static point when
    driving forward), s < 1 receding, s = 1 at infinity or moving with the camera. Then g = (s - 1) h with h the
    same for both features (the t1 line's distance from f), so the t1 and t2 lines are parallel iff s_i = s_j
    (equal time to contact: two delineators at the same distance, Fig. 19), they cross between the features iff
    one approaches and the other recedes (a static delineator and a car overtaking us, Fig. 21: the paper's
    "if one of the objects is moving forwards, the lines intersect"), and they diverge when both approach at
    different rates (static points at different depths, or an oncoming object: "moves backwards ... diverge";
    a single camera cannot tell these two apart without depth). The intersection point is where the inverse
    time to contact, interpolated along the pair, is zero: the one point of the line that does not move.
    Remove camera rotation first (:func:`derotate`): a rotational flow breaks the radial model.

    Per object (``labels``: a cluster id per feature, -1 = unassigned, e.g. from :func:`cluster_features`): for
    each two clusters up to ``pairs_per_objects`` random feature pairs (one feature from each) are classified.
    Intersecting means opposite signs of s - 1, parallel and diverging the same sign, so the clusters' relation
    is "opposite" when intersecting pairs outnumber parallel + diverging ones and "same" when fewer, weighted by
    the margin (the difference of the two counts: more evidence, more weight); ties, and relations where fewer
    than ``min_share`` of the pairs are defined (e.g. a cluster at infinity: its features do not move), do not
    count. The objects then split into
    two groups (a signed graph, two-coloured by a maximum-weight spanning forest of the relations, refined by
    flipping objects while that satisfies more weight). Pairs only tell *relative* signs; which group is the
    scene at rest (``"static"``) is decided per connected part: with ``vp`` given, the group whose features
    expand from it (a camera driving forward: static points approach), else the group with more objects. The
    other group is ``"moving"`` (receding: moving forwards faster than the camera, like Fig. 21's overtaking
    car); an object without a defined relation, or a tie, is ``"undetermined"``. A near object can split into
    many clusters and outnumber the scene, which is why ``vp`` is the better rule where it is known. Objects
    that approach faster than the scene (oncoming) or slower (moving forwards, slower than the camera) keep the
    scene's sign and read ``"static"``: temporal intersections do not reveal them.

    Args:
        p1, p2: correspondences (module doc), ideally derotated.
        pairs: ``(P, 2)`` feature index pairs to classify; default: with ``labels`` the cross-cluster pairs used
            for the verdicts, else every pair i < j (at most ``max_pairs``, drawn at random beyond).
        labels: ``(N,)`` integer cluster ids (optional).
        tol_px: the parallel / coincidence tolerance (px): about three times the position noise of the features.
        margin: how far from a feature (as a share of the pair's length) the intersection must lie to count.
        min_share: the least share of defined pairs for a relation between two clusters.
        vp: optional vanishing point (:class:`VanishingPoint` or (x, y)) that decides which group is at rest.
        min_length: the shortest pair (px) whose line direction counts.
        seed: the random draws (deterministic).
    Returns:
        :class:`TemporalIntersections`.
    """
    P1, P2 = _pairs(p1, p2)
    N = len(P1)
    tol = float(tol_px)
    margin = float(margin)
    prm = {"tol_px": tol, "min_length": min_length, "margin": margin, "max_pairs": max_pairs,
           "pairs_per_objects": pairs_per_objects, "min_share": min_share, "seed": seed,
           "static_rule": "expands from vp" if _vp_point(vp) is not None else "more objects"}
    rng = np.random.default_rng(seed)
    lab = None
    if labels is not None:
        lab = np.asarray(to_numpy(labels) if not isinstance(labels, (np.ndarray, list, tuple)) else labels)
        if lab.shape != (N,) or (lab.size and lab.dtype.kind not in "iu"):
            raise InputError(f"labels: expected ({N},) integer cluster ids, got {lab.shape} {lab.dtype}")
        lab = lab.astype(np.int64)

    objects = []
    obj_pairs = np.zeros((0, 2), np.int64)
    if lab is not None:
        objects, obj_pairs = _object_verdicts(P1, P2, lab, tol, float(min_length), margin, int(pairs_per_objects),
                                              float(min_share), rng, _vp_point(vp))

    if pairs is not None:
        pr = np.asarray(to_numpy(pairs) if not isinstance(pairs, (np.ndarray, list, tuple)) else pairs)
        if pr.size == 0:
            pr = np.zeros((0, 2), np.int64)
        if pr.ndim != 2 or pr.shape[1] != 2 or pr.dtype.kind not in "iu":
            raise InputError(f"pairs: expected (P, 2) integer feature indices, got {pr.shape} {pr.dtype}")
        pr = pr.astype(np.int64)
        if pr.size and (pr.min() < 0 or pr.max() >= N):
            raise InputError(f"pairs: indices must lie in [0, {N}), got {pr.min()}..{pr.max()}")
    elif lab is not None:
        pr = obj_pairs
    elif N * (N - 1) // 2 <= max_pairs:
        ii, jj = np.triu_indices(N, 1)
        pr = np.stack([ii, jj], 1).astype(np.int64)
    else:
        ii = rng.integers(0, N, int(max_pairs))
        jj = (ii + rng.integers(1, N, int(max_pairs))) % N
        pr = np.stack([ii, jj], 1).astype(np.int64)
    if len(pr):
        kind, gaps, point, mu = _classify_pairs(P1, P2, pr[:, 0], pr[:, 1], tol, float(min_length), margin)
    else:
        kind, gaps, point, mu = np.zeros(0, np.int8), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0)
    counts = {name: int((kind == i).sum()) for i, name in enumerate(INTERSECTION_KINDS)}
    return TemporalIntersections(pr, kind, gaps, point, mu, counts, objects, prm)


def cluster_features(p1, p2=None, *, eps: float = 12.0, min_samples: int = 3, flow_weight: float = 4.0) -> np.ndarray:
    """Group features into objects by position and flow: DBSCAN (NumPy) on ``(x1, y1, w dx, w dy)``.

    Two features are neighbours when their distance in that space is at most ``eps`` (px; the flow
    ``(dx, dy) = p2 - p1`` scaled by ``flow_weight``, so features of one object, close together and moving alike,
    join, and an object passing in front of a differently moving background separates from it). Core features have
    at least ``min_samples`` neighbours (themselves included); clusters are the connected core features plus the
    non-core features next to them. Returns ``(N,)`` int64 labels 0, 1, ... in order of first appearance, -1 for
    noise and non-finite positions. O(N^2) memory in chunks of 1024 rows.
    """
    P1, P2 = _pairs(p1, p2)
    N = len(P1)
    labels = np.full(N, -1, np.int64)
    if N == 0:
        return labels
    z = np.concatenate([P1, float(flow_weight) * (P2 - P1)], axis=1)
    fin = np.all(np.isfinite(z), axis=1)
    zi = np.flatnonzero(fin)
    Z = z[zi]
    e2 = float(eps) ** 2
    nbrs = []
    for s in range(0, len(Z), 1024):
        d2 = ((Z[s:s + 1024, None, :] - Z[None, :, :]) ** 2).sum(-1)
        nbrs.extend(np.flatnonzero(row) for row in d2 <= e2)
    core = np.array([len(nb) >= int(min_samples) for nb in nbrs], bool)
    lab = np.full(len(Z), -1, np.int64)
    cid = 0
    for i in range(len(Z)):
        if lab[i] != -1 or not core[i]:
            continue
        lab[i] = cid
        stack = [i]
        while stack:
            j = stack.pop()
            nb = nbrs[j]
            new = nb[lab[nb] == -1]
            lab[new] = cid
            stack.extend(int(q) for q in new[core[new]])
        cid += 1
    labels[zi] = lab
    return labels


# ------------------------------------------------------------------------------------------------------------------
# near and far (Fig. 20: the distance of corresponding features)


@dataclass
class NearFar:
    """:func:`near_far`'s result, per correspondence (``(N,)`` arrays).

    Attributes:
        displacement: |p2 - p1| (px): the paper's feature distance (larger = nearer, at equal r).
        r1, r2: distances from the vanishing point at t1 and t2 (px); rate: dr/dt = (r2 - r1) / dt (px/s).
        tau: time to contact (s) from t2, r1 / ((r2 - r1) / dt); inf where not valid.
        depth: Z at t2 (m) = speed tau; inf where not valid. depth_t1 = depth + speed dt.
        valid: finite, r1 >= ``min_radius`` and r2 - r1 >= ``min_growth`` (expanding: approaching).
        order: indices of the valid correspondences, nearest first.
        found: whether a vanishing point was given; reason; params.
    """

    displacement: np.ndarray
    r1: np.ndarray
    r2: np.ndarray
    rate: np.ndarray
    tau: np.ndarray
    depth: np.ndarray
    depth_t1: np.ndarray
    valid: np.ndarray
    order: np.ndarray
    found: bool
    reason: str = ""
    params: dict = field(default_factory=dict)


def near_far(p1, p2, vp, dt, speed, *, min_radius: float = 2.0, min_growth: float = 0.05) -> NearFar:
    """Near and far from the feature distance: time to contact and depth of each correspondence.

    With a translating camera a static point at depth Z (along the optical axis) is seen at r = C / Z from the
    vanishing point (C fixed by the point and the FOE), and Z shrinks by V dt between t1 and t2 (V = ``speed``,
    the camera's velocity along its optical axis). Hence, exactly for constant velocity:

    * ``rate`` dr/dt = (r2 - r1) / dt (px/s),
    * ``tau`` = r1 / (dr/dt) = r1 dt / (r2 - r1) = Z2 / V (s): the time to contact counted from t2,
    * ``depth`` Z2 = speed tau (m): the depth at t2 (``depth_t1`` = Z1 = Z2 + V dt = speed r2 dt / (r2 - r1)).

    The displacement |p2 - p1| = (r2 - r1) for a radial flow = r1 V dt / Z2: at a given distance from the
    vanishing point a larger feature distance means a nearer object (the paper's near / far). Receding points
    (r2 <= r1: moving away faster than the camera, or at infinity) have no contact and no depth from this model:
    ``valid`` False, tau and depth inf. The model assumes static points and a derotated flow (:func:`derotate`).

    Args:
        p1, p2: correspondences (module doc); vp: a :class:`VanishingPoint` or (x, y) (pixels).
        dt: t2 - t1 (s, > 0); speed: the camera's speed along its optical axis (m/s, > 0).
        min_radius: points closer than this to the vanishing point (px) are not valid (r and dr are noise there).
        min_growth: the least r2 - r1 (px) that counts as expanding.
    Returns:
        :class:`NearFar`; without a vanishing point ``found=False`` and nothing valid.
    """
    P1, P2 = _pairs(p1, p2)
    N = len(P1)
    dt = _positive("dt", dt)
    speed = _positive("speed", speed)
    prm = {"dt": dt, "speed": speed, "min_radius": min_radius, "min_growth": min_growth}
    with np.errstate(invalid="ignore"):
        disp = np.hypot(*(P2 - P1).T) if N else np.zeros(0)
    disp = np.where(np.isfinite(disp), disp, np.inf)
    v = _vp_point(vp)
    inf = np.full(N, np.inf)
    if v is None:
        return NearFar(disp, inf.copy(), inf.copy(), np.zeros(N), inf.copy(), inf.copy(), inf.copy(),
                       np.zeros(N, bool), np.zeros(0, np.int64), False, "no vanishing point", prm)
    r1 = np.hypot(*(P1 - v).T) if N else np.zeros(0)
    r2 = np.hypot(*(P2 - v).T) if N else np.zeros(0)
    dr = r2 - r1
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(dr) & (r1 >= float(min_radius)) & (dr >= float(min_growth))
    safe = np.where(valid, dr, 1.0)
    tau = np.where(valid, r1 * dt / safe, np.inf)
    depth = np.where(valid, speed * tau, np.inf)
    rate = np.where(np.isfinite(dr), dr / dt, 0.0)
    order = np.flatnonzero(valid)[np.argsort(depth[valid], kind="stable")]
    r1 = np.where(np.isfinite(r1), r1, np.inf)
    r2 = np.where(np.isfinite(r2), r2, np.inf)
    return NearFar(disp, r1, r2, rate, tau, depth, depth + speed * dt, valid, order, True, "", prm)


def spearman(a, b) -> float | None:
    """Spearman's rank correlation of two ``(N,)`` samples (average ranks for ties; NumPy only).

    Returns None when it is undefined (fewer than 2 finite pairs, or a constant sample), never NaN.
    """
    x = np.asarray(a, dtype=np.float64).ravel()
    y = np.asarray(b, dtype=np.float64).ravel()
    if x.shape != y.shape:
        raise InputError(f"a {x.shape} and b {y.shape}: expected the same length")
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    if len(x) < 2:
        return None

    def rank(v):
        order = np.argsort(v, kind="mergesort")
        r = np.empty(len(v))
        r[order] = np.arange(len(v), dtype=np.float64)
        # average ranks over ties
        _, inv, cnt = np.unique(v, return_inverse=True, return_counts=True)
        sums = np.bincount(inv, weights=r)
        return sums[inv] / cnt[inv]

    rx, ry = rank(x), rank(y)
    rx -= rx.mean()
    ry -= ry.mean()
    den = np.sqrt((rx * rx).sum() * (ry * ry).sum())
    if den == 0:
        return None
    return float((rx * ry).sum() / den)
