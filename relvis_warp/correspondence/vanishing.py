"""The vanishing point kappa_t where the correspondence lines meet: the focus of expansion (Fig. 19-20).

Also the line geometry it rests on (:func:`flow_lines`, :func:`line_sigma`), which
:func:`relvis_warp.correspondence.mask_agreement` uses for the same consistency test, and :func:`read_vp`, how every
function of :mod:`relvis_warp.correspondence` reads a vanishing point argument.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._arrays import to_numpy
from ..errors import InputError
from .matching import read_pairs

__all__ = ["REASONS", "VanishingPoint", "flow_lines", "line_sigma", "read_vp", "vanishing_point"]

REASONS = ("too few moving points", "static camera", "no consistent focus")
"""Why :func:`vanishing_point` found no point: each :attr:`VanishingPoint.reason` starts with one of these (then
``": "`` and the figures)."""

WEDGES = 16  # vanishing_point's sector: wedges of 22.5 degrees around the point


@dataclass
class VanishingPoint:
    """:func:`vanishing_point`'s result.

    Args:
        found: whether a finite vanishing point was determined.
        point: ``(2,)`` float64 (x, y) in pixels, or None.
        residual: RMS perpendicular distance (px) of the inlier lines from ``point``, or None.
        inliers: ``(N,)`` bool over the input correspondences (all False when not found).
        n_lines: the usable lines (finite, displacement >= ``min_disp``).
        n_inliers: the lines used for ``point``.
        reason: why not found (``""`` when found): one of :data:`REASONS`, then ``": "`` and the figures.
        params: the parameters used.
        covariance: ``(2, 2)`` float64 covariance of ``point`` (px^2), or None when not found.
        sigma: the 1-sigma radius of ``point``, ``sqrt(trace(covariance))`` (px: the RMS of its radial error), or
            None when not found.
        confidence: the share of the moving pairs that agree on the point (0 to 1), or None where no point was
            fitted.
        sector: the angle (degrees, 0 to 360) around the point that the agreeing moving pairs cover (the wedges of
            ``360 / WEDGES`` degrees that hold at least 3 and 5 % of them), or None where no point was fitted.
        n_moving: the pairs that moved more than the match noise floor.

    Each argument is kept as the attribute of the same name.

    Raises:
        Nothing beyond Python's ``TypeError`` for a missing argument (the fields are not validated).

    Examples:
        >>> import numpy as np
        >>> a = np.linspace(0.0, 2.0 * np.pi, 12, endpoint=False)
        >>> p1 = 50.0 + 20.0 * np.c_[np.cos(a), np.sin(a)]  # 12 points around (50, 50), moving away from it
        >>> p2 = 50.0 + (p1 - 50.0) * 1.2
        >>> from relvis_warp.correspondence.vanishing import vanishing_point
        >>> vp = vanishing_point(p1, p2)
        >>> vp.found, np.round(vp.point, 3).tolist(), vp.n_inliers, vp.confidence
        (True, [50.0, 50.0], 12, 1.0)
        >>> still = vanishing_point(p1, p1)  # nothing moves
        >>> still.found, still.code
        (False, 'static camera')
    """

    found: bool
    point: np.ndarray | None
    residual: float | None
    inliers: np.ndarray
    n_lines: int
    n_inliers: int
    reason: str = ""
    params: dict = field(default_factory=dict)
    covariance: np.ndarray | None = None
    sigma: float | None = None
    confidence: float | None = None
    sector: float | None = None
    n_moving: int = 0

    @property
    def code(self) -> str:
        """The reason's code, one of :data:`REASONS` (``""`` when found)."""
        return self.reason.split(":", 1)[0]

    def as_record(self, prefix: str = "vp_") -> dict:
        """A flat, NaN-free dict for a table row.

        Args:
            prefix: put before every key.
        Returns:
            ``{prefix + key: value}`` for ``found`` (bool), ``x``, ``y``, ``residual_px``, ``sigma_px`` (float
            pixels), ``confidence`` (float 0 to 1; these five None when not found), ``lines``, ``inliers``,
            ``moving`` (int) and ``reason`` (str).
        Raises:
            Nothing beyond what converting the fields to Python numbers raises.
        """
        x, y = (float(self.point[0]), float(self.point[1])) if self.found else (None, None)
        return {f"{prefix}found": bool(self.found), f"{prefix}x": x, f"{prefix}y": y,
                f"{prefix}residual_px": None if self.residual is None else float(self.residual),
                f"{prefix}sigma_px": float(self.sigma) if self.found else None,
                f"{prefix}confidence": float(self.confidence) if self.found else None,
                f"{prefix}lines": int(self.n_lines), f"{prefix}inliers": int(self.n_inliers),
                f"{prefix}moving": int(self.n_moving), f"{prefix}reason": self.reason}


def read_vp(vp) -> np.ndarray | None:
    """A vanishing point argument as a finite host point.

    Args:
        vp: a :class:`VanishingPoint`, a point (x, y) in pixels (any array kind the package takes), or None.
    Returns:
        ``(2,)`` float64 NumPy, or None: ``vp`` is None, a :class:`VanishingPoint` that was not found, or a point
        that is not finite.
    Raises:
        InputError: a point not of shape ``(2,)``.
    """
    if vp is None:
        return None
    if isinstance(vp, VanishingPoint):
        return None if not vp.found else np.asarray(vp.point, dtype=np.float64)
    v = np.asarray(to_numpy(vp) if not isinstance(vp, (list, tuple, np.ndarray)) else vp, dtype=np.float64)
    if v.shape != (2,):
        raise InputError(f"vp: expected a VanishingPoint or a point (x, y), got shape {v.shape}")
    return v if np.all(np.isfinite(v)) else None


def flow_lines(P1: np.ndarray, P2: np.ndarray, min_disp: float):
    """The line through each correspondence, ``n_i . x = c_i``.

    Args:
        P1: ``(N, 2)`` float64 t1 positions (pixels).
        P2: ``(N, 2)`` float64 t2 positions (pixels).
        min_disp: the shortest displacement (px) that makes a usable line.
    Returns:
        ``(n, c, L, usable)``: ``(N, 2)`` unit normals (NaN for zero displacement), ``(N,)`` offsets c_i = n_i . p1_i
        (px), ``(N,)`` displacement lengths L_i (px) and ``(N,)`` bool, finite with L_i >= ``min_disp``; float64.
    Raises:
        Nothing beyond NumPy's errors for arrays of other shapes (NaN and inf are carried, not raised).
    """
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



def line_sigma(x, mid, L, tol_px, sigma_px):
    """The standard deviation of the perpendicular distance of each line from a point.

    ``s_i = sqrt(tol_px^2 + 2 (sigma_px r_i / L_i)^2)``, r_i the distance from the line's midpoint to the point:
    the point's own tolerance plus the direction error of a line through two points with ``sigma_px`` position
    noise each, extrapolated over r_i (:func:`vanishing_point`).

    Args:
        x: the point(s), ``(2,)`` or ``(M, 2)`` float64 pixels.
        mid: ``(N, 2)`` float64 line midpoints (pixels).
        L: ``(N,)`` float64 displacement lengths (px).
        tol_px: the point's tolerance (px).
        sigma_px: the position noise of each endpoint (px).
    Returns:
        ``(N,)`` (or ``(M, N)`` for ``M`` points) float64 pixels.
    Raises:
        Nothing beyond NumPy's errors for arrays of other shapes.
    """
    r = np.hypot(mid[:, 0] - x[..., 0, None], mid[:, 1] - x[..., 1, None])
    return np.sqrt(tol_px ** 2 + 2.0 * (sigma_px * r / L) ** 2)


def _sector(pts, x) -> float:
    """The angle (degrees) around ``x`` that ``pts`` cover: the ``WEDGES`` equal wedges holding at least 3 of them and
    5 % of them (so that a few stray matches at a mover's edge do not widen a compact group)."""
    ang = np.arctan2(pts[:, 1] - x[1], pts[:, 0] - x[0])
    counts = np.bincount(((ang + np.pi) / (2.0 * np.pi) * WEDGES).astype(np.int64) % WEDGES, minlength=WEDGES)
    return float(np.sum(counts >= max(3.0, 0.05 * len(pts))) * 360.0 / WEDGES)


def vanishing_point(p1, p2=None, *, min_disp: float = 0.5, tol_px: float = 1.0, sigma_px: float = 0.25,
                    threshold: float = 3.0, weights: str = "length", iterations: int = 256, seed: int = 0,
                    max_distance: float = 1e5, min_inliers: int = 2, motion_px: float | None = None,
                    min_moving: int = 10, min_confidence: float = 0.5, min_sector: float = 112.5,
                    static_share: float = 0.5) -> VanishingPoint:
    """The focus of expansion: a robust least-squares intersection of the lines through each correspondence, found
    only where the flow supports one.

    **The lines.** Each correspondence (p1_i -> p2_i) of displacement length L_i >= ``min_disp`` px gives the line
    ``n_i . x = c_i`` (n_i its unit normal, c_i = n_i . p1_i). The perpendicular distance of a line from a point x,
    d_i = |n_i . x - c_i|, has the standard deviation ``s_i = sqrt(tol_px^2 + 2 (sigma_px r_i / L_i)^2)``: the
    point's own tolerance plus the direction error of a line through two points with ``sigma_px`` position noise
    each, extrapolated over the distance r_i from the line's midpoint to x. So a line's weight grows with its
    length: a long displacement has a well-defined direction.

    **The fit.**

    1. RANSAC: intersections of line pairs (drawn with probability proportional to L_i; every pair when there are
       few), scored by the summed length L_i of the lines with d_i <= ``threshold`` s_i (a score that does not
       favour candidates close to many lines, as a 1 / s_i^2 score would).
    2. Iteratively reweighted least squares on those lines: minimise sum w_i b_i d_i^2 with w_i = 1 / s_i^2
       (``weights="length"``, the default) or w_i = 1 (``"uniform"``) and Tukey's biweight
       b_i = (1 - (d_i / (``threshold`` s_i))^2)^2 (so lines near the threshold count less), re-selecting the
       lines with d_i <= ``threshold`` s_i and recomputing s_i and b_i at the new point until it is stable (at
       most 50 rounds).

    **The uncertainty.** The covariance of the point is ``max(1, chi2 / (k - 2)) A^-1`` with
    ``A = sum w_i n_i n_i^T`` and ``chi2 = sum w_i d_i^2`` over the k inlier lines: the least-squares covariance
    under the noise model above, scaled up where the residuals are larger than that model says (never down).
    :attr:`VanishingPoint.sigma` is its 1-sigma radius ``sqrt(trace)``, the RMS of the radial error in pixels.
    It describes independent errors of the lines; errors shared by many lines (a tracker's bias over large
    displacements) are not in it, so it is best between nearby frames.

    **The model choice.** A point is reported only where the flow supports a focus of expansion; otherwise
    ``found`` is False and :attr:`VanishingPoint.reason` starts with one of :data:`REASONS`:

    * A pair *moves* when its displacement exceeds the match noise floor ``motion_px`` (default
      ``max(min_disp, 3 sqrt(2) sigma_px)``, three standard deviations of the difference of two noisy positions).
      Pairs that do not move fit the zero-motion model and also every focus (a point at infinity or at the focus
      does not move), so only the moving pairs are evidence for a focus. The background is *still* when at least
      ``static_share`` of the (at least ``min_moving``) matched pairs do not move.
    * ``"too few moving points"``: fewer than ``min_moving`` pairs move and the background is not still (few
      matches).
    * ``"static camera"``: the background is still and the moving pairs are independent movers, not ego-motion:
      fewer than ``min_moving`` of them, no point on which ``min_confidence`` of them agree, or a point that the
      agreeing moving pairs see from one side only: they cover less than ``min_sector`` degrees around it (a car
      or a walker is one compact group; a translating camera's flow radiates from its focus of expansion to all
      sides). The covered angle counts the 22.5 degree wedges around the point (``WEDGES``) that hold at least 3
      and 5 % of the agreeing moving pairs. A camera that only rotates is this case too once its rotation is removed
      (:func:`~relvis_warp.correspondence.derotate`): without translation there is no focus of expansion.
    * ``"no consistent focus"``: enough pairs move but no point explains them: the lines are parallel or
      collinear, fewer than ``min_inliers`` or less than ``min_confidence`` of the moving pairs agree, the point
      lies farther than ``max_distance`` px, or its 1-sigma radius exceeds its distance from the inlier lines
      (nearly parallel lines: the direction of the point is known, not its distance).

    The flow is taken as given. The focus of expansion of the camera's translation needs the rotation removed
    first (:func:`~relvis_warp.correspondence.derotate`, with the gyroscope's or the truth's rotation). A panning
    camera's raw flow is not a focus of expansion: near the optical axis it looks like a sideways translation, so
    the result is either ``"no consistent focus"`` or a point far outside the image in the pan direction with a
    large :attr:`~VanishingPoint.sigma`; derotated, it is ``"static camera"``.

    Degenerate data gives ``found=False`` with a reason, never an exception or NaN.

    Args:
        p1: ``(N, 2)`` t1 positions (pixels), or with ``p2=None`` an ``(N, 2, 2)`` array or a
            :class:`~relvis_warp.correspondence.Matches` (:func:`~relvis_warp.correspondence.matching.read_pairs`).
        p2: ``(N, 2)`` t2 positions (pixels), or None.
        min_disp: the shortest displacement (px) that gives a line.
        tol_px: the point's tolerance (px, > 0) in s_i.
        sigma_px: the position noise of each endpoint (px, >= 0) in s_i.
        threshold: the consistency test d_i <= ``threshold`` s_i (standard deviations, > 0).
        weights: ``"length"`` (w_i = 1 / s_i^2) or ``"uniform"`` (w_i = 1).
        iterations: RANSAC's line pairs (every pair when there are at most this many).
        seed: RANSAC's random generator (the result is deterministic).
        max_distance: the farthest (px) the point may lie from the nearest line midpoint.
        min_inliers: the fewest consistent lines (at least 2).
        motion_px: the match noise floor (px, >= 0): a pair moves when its displacement exceeds it; None for
            ``max(min_disp, 3 sqrt(2) sigma_px)``.
        min_moving: the fewest moving pairs that can show a focus (>= 2).
        min_confidence: the smallest share of the moving pairs that must agree on the point (0 to 1).
        min_sector: with a still background, the smallest angle (degrees, 0 to 360) around the point that the
            agreeing moving pairs must span.
        static_share: the share of static pairs (0 to 1) from which the background counts as still.
    Returns:
        :class:`VanishingPoint` (point, covariance, residual, inlier mask over the N input pairs, confidence). The
        residual is the RMS perpendicular distance (px) of the inlier lines from the point, weighted by w_i (so it
        is the figure of the well-determined lines; a short line far away is an inlier with a large distance and a
        small weight).
    Raises:
        InputError: ``weights`` not ``"length"`` or ``"uniform"``; ``tol_px``, ``sigma_px``, ``threshold``,
            ``motion_px``, ``min_moving``, a share or ``min_sector`` out of range; correspondences of another
            shape (:func:`~relvis_warp.correspondence.matching.read_pairs`).
    """
    P1, P2 = read_pairs(p1, p2)
    N = len(P1)
    prm = {"min_disp": min_disp, "tol_px": tol_px, "sigma_px": sigma_px, "threshold": threshold,
           "weights": weights, "iterations": iterations, "seed": seed, "max_distance": max_distance,
           "min_inliers": min_inliers, "motion_px": motion_px, "min_moving": min_moving,
           "min_confidence": min_confidence, "min_sector": min_sector, "static_share": static_share}
    if weights not in ("length", "uniform"):
        raise InputError(f"weights: expected 'length' or 'uniform', got {weights!r}")
    tol, sig, thr = float(tol_px), float(sigma_px), float(threshold)
    if not (tol > 0 and sig >= 0 and thr > 0):
        raise InputError(f"tol_px > 0, sigma_px >= 0, threshold > 0 expected, got {tol_px}, {sigma_px}, {threshold}")
    floor = max(float(min_disp), 3.0 * np.sqrt(2.0) * sig) if motion_px is None else float(motion_px)
    if not floor >= 0:
        raise InputError(f"motion_px: expected >= 0 pixels, got {motion_px}")
    if int(min_moving) < 2:
        raise InputError(f"min_moving: expected at least 2, got {min_moving}")
    for name, v in (("min_confidence", min_confidence), ("static_share", static_share)):
        if not 0.0 <= float(v) <= 1.0:
            raise InputError(f"{name}: expected a share in [0, 1], got {v}")
    if not 0.0 <= float(min_sector) <= 360.0:
        raise InputError(f"min_sector: expected degrees in [0, 360], got {min_sector}")
    none = np.zeros(N, bool)
    finite = np.all(np.isfinite(P1), axis=1) & np.all(np.isfinite(P2), axis=1)
    n_f = int(finite.sum())
    disp = np.hypot(*(P2 - P1).T)
    moving = finite & (disp > floor)
    n_mov = int(moving.sum())
    n_static = n_f - n_mov
    still = n_f >= int(min_moving) and n_static >= float(static_share) * n_f
    what_moved = f"{n_mov} of {n_f} matched pairs moved more than {floor:.2f} px"

    def fail(code, detail, n_lines, extra=None):
        return VanishingPoint(False, None, None, none.copy(), int(n_lines), 0, f"{code}: {detail}", prm,
                              n_moving=n_mov, **(extra or {}))

    def no_evidence(detail, n_lines, extra=None):
        """The moving pairs show no focus: a still background says static camera, else no consistent focus."""
        if still:
            return fail("static camera", f"{what_moved}; {detail}", n_lines, extra)
        return fail("no consistent focus", detail, n_lines, extra)

    if n_mov < int(min_moving):
        code = "static camera" if still else "too few moving points"
        return fail(code, f"{what_moved} (at least {int(min_moving)} needed)", 0)

    n, c, L, usable = flow_lines(P1, P2, float(min_disp))
    idx = np.flatnonzero(usable)
    n, c, L = n[idx], c[idx], L[idx]
    mid = 0.5 * (P1[idx] + P2[idx])
    x0, _ = _solve(n, c, L)
    if x0 is None:
        # every normal is (anti)parallel: parallel lines, or one line
        spread = np.ptp(c * np.sign(n @ n[0]))
        what = "collinear (all on one line)" if spread <= tol else "parallel (the vanishing point is at infinity)"
        return fail("no consistent focus", f"the lines are {what}", len(idx))

    def weight(x):
        s = line_sigma(x, mid, L, tol, sig)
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
        s = line_sigma(xs, mid, L, tol, sig)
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
    m_in = int(inl.sum())
    if m_in < max(2, int(min_inliers)):
        return no_evidence(f"fewer than {max(2, int(min_inliers))} lines agree on one point ({m_in} of {k})", k)
    A = np.einsum("i,ij,ik->jk", w[inl], n[inl], n[inl])
    if _solve(n[inl], c[inl], w[inl])[0] is None:
        return no_evidence("the consistent lines are parallel or collinear", k)
    if not np.all(np.isfinite(x)) or np.min(np.hypot(*(mid - x).T)) > float(max_distance):
        return fail("no consistent focus", f"the intersection lies farther than {max_distance:g} px (at infinity)", k)
    mask = none.copy()
    mask[idx[inl]] = True
    conf = float((mask & moving).sum() / n_mov)
    chi2 = float(np.sum(w[inl] * d[inl] ** 2))
    # never more precise than the stated noise: the chi-square only scales the covariance up
    cov = np.linalg.inv(A) * max(1.0, chi2 / (m_in - 2) if m_in > 2 else 1.0)
    radius = float(np.sqrt(max(np.trace(cov), 0.0)))
    sector = _sector(P1[mask & moving], x)
    diag = {"confidence": conf, "sector": sector}
    if conf < float(min_confidence):
        return no_evidence(f"{conf:.0%} of the moving pairs agree on one point ({float(min_confidence):.0%} needed)",
                           k, diag)
    if still and sector < float(min_sector):
        return fail("static camera", f"{what_moved}; the moving pairs that agree span {sector:.0f} deg around "
                    f"the point ({float(min_sector):g} needed): independent movers", k, diag)
    cloud = mid[inl]
    centre = cloud.mean(axis=0)
    reach = float(np.hypot(*(x - centre))) + float(np.sqrt(np.mean(np.sum((cloud - centre) ** 2, axis=1))))
    if radius > reach:
        return fail("no consistent focus", f"the lines are nearly parallel: the point's 1-sigma radius "
                    f"({radius:.3g} px) exceeds its distance from the lines ({reach:.3g} px)", k, diag)
    resid = float(np.sqrt(np.sum(w[inl] * d[inl] ** 2) / np.sum(w[inl])))
    return VanishingPoint(True, x, resid, mask, k, m_in, "", prm, covariance=cov, sigma=radius, n_moving=n_mov, **diag)
