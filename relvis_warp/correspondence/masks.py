"""Mask agreement (Fig. 20): how well the correspondences follow the parabolic mask centred at the vanishing point."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._arrays import to_numpy
from ..errors import InputError
from .matching import read_pairs
from .vanishing import flow_lines, line_sigma, read_vp

__all__ = ["MaskAgreement", "mask_agreement"]


@dataclass
class MaskAgreement:
    """:func:`mask_agreement`'s result.

    Args:
        found: whether a vanishing point was given (else everything is empty and ``share`` None).
        share: ``n_agree / n_used`` (None when nothing is usable).
        n_used: correspondences with a displacement >= ``min_disp``.
        n_agree: those of them along the mask's rays.
        agree: ``(N,)`` bool, the agreeing correspondences.
        distance: ``(N,)`` float64 perpendicular distance (px) from the vanishing point to each line (inf where
            unusable).
        outward: ``(N,)`` bool, r2 > r1 (moving out along the ray: approaching).
        mask_t1: ``(N,)`` float32 values of the Eq. 47 mask at each t1 endpoint (nearest pixel, clipped to the
            image; 0 where not finite).
        mask_t2: ``(N,)`` float32, the same at each t2 endpoint.
        mask: the ``(H, W)`` float32 NumPy mask (with ``return_mask=True``), else None.
        reason: why nothing was measured (``""`` otherwise).
        params: the parameters used.

    Each argument is kept as the attribute of the same name.

    Raises:
        Nothing beyond Python's ``TypeError`` for a missing argument (the fields are not validated).

    Examples:
        >>> import numpy as np
        >>> p1 = np.array([[60.0, 40.0], [40.0, 60.0], [80.0, 60.0], [60.0, 80.0], [70.0, 70.0]])
        >>> p2 = 50.0 + (p1 - 50.0) * 1.2
        >>> from relvis_warp.correspondence.masks import mask_agreement
        >>> ma = mask_agreement(p1, p2, (50.0, 50.0), (100, 100), device="cpu")
        >>> ma.found, ma.n_used
        (True, 5)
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
    (the test :func:`~relvis_warp.correspondence.vanishing_point` uses for its inliers, :func:`line_sigma`: r the
    distance from the line's midpoint to the vanishing point), and both endpoints lie on the same side of it
    ((p1 - vp) . (p2 - vp) > 0: one ray, not across the centre). ``share`` = agreeing / usable. ``sigma_px=0``
    makes the tolerance a fixed ``threshold * tol_px``.

    Args:
        p1: ``(N, 2)`` t1 positions (pixels), or with ``p2=None`` an ``(N, 2, 2)`` array or a
            :class:`~relvis_warp.correspondence.Matches` (:func:`~relvis_warp.correspondence.matching.read_pairs`).
        p2: ``(N, 2)`` t2 positions (pixels), or None.
        vp: a :class:`~relvis_warp.correspondence.VanishingPoint` or (x, y) pixels (:func:`read_vp`).
        shape: the image's ``(H, W)`` (or ``(H, W, C)``).
        tol_px: the point's tolerance (px) in s.
        sigma_px: the position noise of each endpoint (px) in s.
        threshold: the agreement test d <= ``threshold`` s (standard deviations).
        min_disp: the shortest displacement (px) that counts.
        scale: the mask's pixels per unit (default ``min(H, W) / 4``, as ``parabolic_mask``).
        return_mask: also return the ``(H, W)`` mask (for overlays with :func:`relvis_warp.mask.apply_mask`).
        device: where the mask is computed (default as :func:`relvis_warp.mask.parabolic_mask`); it is read back
            to the host once.
    Returns:
        :class:`MaskAgreement` (host arrays); with no vanishing point ``found=False``, ``share=None``.
    Raises:
        InputError: ``shape`` not ``(H, W)``; ``vp`` not a point; correspondences of another shape.
        ValueError, TypeError: :func:`relvis_warp.mask.parabolic_mask` rejects ``scale`` or ``device``.
    """
    from ..mask import parabolic_mask

    P1, P2 = read_pairs(p1, p2)
    N = len(P1)
    try:
        h, w = (int(v) for v in tuple(shape)[:2])
    except (TypeError, ValueError):
        raise InputError(f"shape: expected (H, W), got {shape!r}") from None
    prm = {"tol_px": tol_px, "sigma_px": sigma_px, "threshold": threshold, "min_disp": min_disp, "scale": scale}
    zf = np.zeros(N, np.float32)
    v = read_vp(vp)
    if v is None:
        return MaskAgreement(False, None, 0, 0, np.zeros(N, bool), np.full(N, np.inf), np.zeros(N, bool), zf, zf.copy(),
                             None, "no vanishing point", prm)
    n, c, L, usable = flow_lines(P1, P2, float(min_disp))
    with np.errstate(invalid="ignore"):
        dist = np.where(usable, np.abs(n @ v - c), np.inf)
        sd = line_sigma(v, 0.5 * (P1 + P2), np.where(usable, L, 1.0), float(tol_px), float(sigma_px))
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
