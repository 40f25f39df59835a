"""Removing the camera's rotation between two times, so that the remaining flow is the translation's (Fig. 19)."""

from __future__ import annotations

import numpy as np

from .._arrays import host_result
from ..errors import InputError
from .matching import read_points

__all__ = ["derotate"]


def derotate(points, K, R, *, out=None):
    """Pixels seen by a camera rotated by ``R``, mapped back: ``p' ~ K R K^-1 p`` (homogeneous).

    To remove the rotation between the frames at t1 and t2, map the t2 points into the t1 camera's orientation
    with ``R = R1^T R2`` (``R1``, ``R2`` camera -> world rotations, e.g. ``truth.R[i1].T @ truth.R[i2]`` of a
    :class:`~relvis_warp.io.synthetic.SyntheticScene`, or the gyroscope's integrated rotation). The remaining flow
    is the translation's, radial from the FOE of the t1 camera. Points that map to infinity become NaN. The
    mapping runs on the host in float64 (a few hundred points: one host copy of device input).

    Args:
        points: ``(N, 2)`` (x, y) pixels, any array kind the package takes.
        K: ``(3, 3)`` camera intrinsics (pixels).
        R: ``(3, 3)`` rotation.
        out: optional ``(N, 2)`` float64 array to write into (on ``points``' device).
    Returns:
        ``(N, 2)`` float64 pixels in ``points``' kind (NumPy for NumPy or sequences; ``wp.array``, torch, ...
        on their device), or ``out``.
    Raises:
        InputError: ``points`` not of shape ``(N, 2)``, or ``K``, ``R`` not ``(3, 3)``.
        numpy.linalg.LinAlgError: ``K`` is singular.
        TypeError, ValueError: ``out`` of another dtype, shape or device, or not writable in place.

    Examples:
        >>> import numpy as np
        >>> from relvis_warp.correspondence.derotation import derotate
        >>> K = np.array([[100.0, 0.0, 50.0], [0.0, 100.0, 50.0], [0.0, 0.0, 1.0]])
        >>> print(np.round(derotate(np.array([[50.0, 50.0], [60.0, 50.0]]), K, np.eye(3)), 3))
        [[50. 50.]
         [60. 50.]]
    """
    p = read_points("points", points)
    Km = np.asarray(K, dtype=np.float64)
    Rm = np.asarray(R, dtype=np.float64)
    if Km.shape != (3, 3) or Rm.shape != (3, 3):
        raise InputError(f"K, R: expected (3, 3) matrices, got {Km.shape} and {Rm.shape}")
    H = Km @ Rm @ np.linalg.inv(Km)
    q = np.concatenate([p, np.ones((len(p), 1))], axis=1) @ H.T
    with np.errstate(divide="ignore", invalid="ignore"):
        res = q[:, :2] / q[:, 2:3]
    res[~np.isfinite(res).all(axis=1)] = np.nan
    return host_result(res, points, out=out)
