"""Near and far from the distance of corresponding features (Fig. 20): time to contact and depth."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from .matching import read_pairs
from .vanishing import read_vp

__all__ = ["NearFar", "near_far"]


@dataclass
class NearFar:
    """:func:`near_far`'s result, per correspondence (``(N,)`` host arrays).

    Args:
        displacement: ``(N,)`` float64 |p2 - p1| (px): the paper's feature distance (larger = nearer, at equal r).
        r1: ``(N,)`` float64 distances from the vanishing point at t1 (px).
        r2: ``(N,)`` float64 distances from the vanishing point at t2 (px).
        rate: ``(N,)`` float64 dr/dt = (r2 - r1) / dt (px/s).
        tau: ``(N,)`` float64 time to contact (s) from t2, r1 / ((r2 - r1) / dt); inf where not valid.
        depth: ``(N,)`` float64 Z at t2 (m) = speed tau; inf where not valid.
        depth_t1: ``(N,)`` float64 Z at t1 (m) = depth + speed dt.
        valid: ``(N,)`` bool: finite, r1 >= ``min_radius`` and r2 - r1 >= ``min_growth`` (expanding: approaching).
        order: ``(V,)`` int64 indices of the valid correspondences, nearest first.
        found: whether a vanishing point was given.
        reason: why nothing is valid (``""`` otherwise).
        params: the parameters used.

    Each argument is kept as the attribute of the same name.

    Raises:
        Nothing beyond Python's ``TypeError`` for a missing argument (the fields are not validated).

    Examples:
        >>> import numpy as np
        >>> p1 = np.array([[60.0, 40.0], [40.0, 60.0], [80.0, 60.0], [60.0, 80.0], [70.0, 70.0]])
        >>> p2 = 50.0 + (p1 - 50.0) * 1.2
        >>> from relvis_warp.correspondence.depth import near_far
        >>> nf = near_far(p1, p2, (50.0, 50.0), dt=0.1, speed=10.0)
        >>> nf.found, np.round(nf.tau, 3).tolist()
        (True, [0.5, 0.5, 0.5, 0.5, 0.5])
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


def _positive(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a number, got {value!r}") from None
    if not (np.isfinite(v) and v > 0):
        raise InputError(f"{name}: expected a positive finite number, got {value!r}")
    return v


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
    ``valid`` False, tau and depth inf. The model assumes static points and a derotated flow
    (:func:`~relvis_warp.correspondence.derotate`).

    Args:
        p1: ``(N, 2)`` t1 positions (pixels), or with ``p2=None`` an ``(N, 2, 2)`` array or a
            :class:`~relvis_warp.correspondence.Matches` (:func:`~relvis_warp.correspondence.matching.read_pairs`).
        p2: ``(N, 2)`` t2 positions (pixels), or None.
        vp: a :class:`~relvis_warp.correspondence.VanishingPoint` or (x, y) pixels.
        dt: t2 - t1 (s, > 0).
        speed: the camera's speed along its optical axis (m/s, > 0).
        min_radius: points closer than this to the vanishing point (px) are not valid (r and dr are noise there).
        min_growth: the least r2 - r1 (px) that counts as expanding.
    Returns:
        :class:`NearFar` (host arrays); without a vanishing point ``found=False`` and nothing valid.
    Raises:
        InputError: ``dt`` or ``speed`` not a positive finite number; ``vp`` not a point; correspondences of
            another shape.
    """
    P1, P2 = read_pairs(p1, p2)
    N = len(P1)
    dt = _positive("dt", dt)
    speed = _positive("speed", speed)
    prm = {"dt": dt, "speed": speed, "min_radius": min_radius, "min_growth": min_growth}
    with np.errstate(invalid="ignore"):
        disp = np.hypot(*(P2 - P1).T) if N else np.zeros(0)
    disp = np.where(np.isfinite(disp), disp, np.inf)
    v = read_vp(vp)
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
