"""Camera intrinsics and projections (Eq. 49-54), batched over leading dimensions.

Conventions (docs/conventions.md, "Camera"; docs/equations.md):

* ``K = [[fx, gamma, u0], [0, fy, v0], [0, 0, 1]]`` with ``fx = F / px``, ``fy = F / py`` (Eq. 49-50): F the
  focal length in metres, px, py the pixel pitch in metres, u0, v0 the optical centre in pixels, gamma the skew.
  Pixel coordinates are OpenCV's: column u, row v, pixel centres at integers.
* ``M = K [R | T]`` (Eq. 51) maps homogeneous world points ``[x, y, z, 1]`` to homogeneous pixels.
* The paper writes ``K . chi`` with a four-vector chi (Eq. 51-54). The project reads it with the 4D
  extension ``K4 = diag(1, K)`` acting on ``[zeta, x, y, z]``: the intrinsics act on the spatial part and the
  temporal component passes through unchanged (the image has no time axis, so K has nothing to scale it by).
  :func:`sensor_projection` is Eq. 52-54 with that reading, :func:`projection4d` the 4D form of Eq. 51.

Every function takes ``device`` ("cpu", "cuda:0", a ``wp.Device`` or ``torch.device``, or None: the arguments'
device, else :func:`relvis_warp.default_device`) and ``out``, and returns the kind and float dtype of its first
array argument, or of the argument its docstring names (``relvis_warp._arrays``). Functions with ``check`` raise
``ValueError`` naming the argument, the number of invalid entries and the first one when ``check=True``;
``check=False`` is the graph-safe path (no host sync) and writes NaN instead.

Argument errors, common to every function (the Raises sections refer to them): ``ValueError`` for a wrong trailing
shape, batch shapes that do not broadcast, arguments on different devices (or not on ``device``), an unknown device, or
an ``out`` of the wrong shape or not writable in place; ``TypeError`` for values that are not float32 or float64 numbers
(integer host arrays are converted when exact), a device array of another float dtype than the result's, or an ``out``
of another dtype; :class:`~relvis_warp.errors.NotDifferentiableError` (a ``TypeError``) for a torch tensor that requires
grad while autograd records, from every function but the differentiable ones.

**Gradients.** :func:`projection` is differentiable with respect to its float arguments: give ``wp.array`` arguments
with ``requires_grad`` under a ``wp.Tape`` (``tape.backward`` fills their ``.grad``), or torch tensors with
``requires_grad`` (``torch.autograd``; Warp's adjoint kernels run on the tensors' device and stream). The result is then
a new array or tensor (no ``out=``, no ``return_valid``); batch shapes broadcast, and a broadcast argument's gradient
sums over the results that used it. The values equal the forward path's.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ._arrays import Call, broadcast_batch, contiguous_view, vec_type, wp_scalar
from ._autodiff import grad_apply, grad_mode
from ._validate import raise_if_invalid
from .kernels import camera as _k
from .rotation import dof_four_vector


def _kern(call: Call):
    return _k.KERNELS[wp_scalar(call.dtype)]


def _check_scalars(call: Call, positive: tuple[str, ...], finite: tuple[str, ...]) -> None:
    kern = _kern(call)
    for name in positive:
        raise_if_invalid(call, name, kern.check_positive, "must be > 0 and finite")
    for name in finite:
        raise_if_invalid(call, name, kern.check_finite, "must be finite")


def intrinsics(F, px, py, u0, v0, skew=0.0, *, check: bool = True, dtype=None, out=None, device=None):
    """The camera intrinsic matrix K of Eq. 49 from the focal length and pixel pitch (Eq. 50).

    ``K = [[F/px, skew, u0], [0, F/py, v0], [0, 0, 1]]``.

    Args:
        F: focal length in metres, ``(...)``, > 0.
        px, py: pixel pitch (width, height of a pixel) in metres, ``(...)``, > 0.
        u0, v0: optical centre in pixels (column, row), ``(...)``.
        skew: the skew coefficient gamma, ``(...)``; 0 for rectangular pixels.
        check: raise ``ValueError`` (naming the argument and its first bad value) unless F, px, py are > 0 and
            finite and u0, v0, skew finite; ``check=False`` writes NaN matrices for such entries instead.
        dtype: float32 or float64 when no argument is an array (default: the first array's dtype, else float64).
        out: optional ``(..., 3, 3)`` buffer of the dtype.
        device: the launch device (see the module docstring).

    Returns:
        ``(..., 3, 3)`` in pixels (the last row ``[0, 0, 1]``), the batch shapes of all arguments broadcast, the kind
        of the first array argument (NumPy when none is an array) (Eq. 49-50; see docs/equations.md).

    Raises:
        ValueError: with ``check=True``, an invalid entry (naming the argument, the count and the first index); the
            argument errors of the module docstring.
        TypeError: a ``dtype`` other than float32 or float64; the argument errors of the module docstring.

    Examples:
        >>> import numpy as np
        >>> from relvis_warp import intrinsics, project_points, projection
        >>> K = intrinsics(0.004, 2e-6, 2e-6, 320.0, 240.0, device="cpu")
        >>> print(np.round(K, 1))
        [[2.0e+03 0.0e+00 3.2e+02]
         [0.0e+00 2.0e+03 2.4e+02]
         [0.0e+00 0.0e+00 1.0e+00]]
        >>> M = projection(K, np.eye(3), np.zeros(3), device="cpu")
        >>> print(np.round(project_points(M, np.array([[0.0, 0.0, 2.0], [1.0, 0.5, 2.0]]), device="cpu"), 1))
        [[ 320.  240.]
         [1320.  740.]]
    """
    call = Call(device, {"F": (F, ()), "px": (px, ()), "py": (py, ()), "u0": (u0, ()), "v0": (v0, ()),
                         "skew": (skew, ())}, dtype=dtype)
    if check:
        _check_scalars(call, ("F", "px", "py"), ("u0", "v0", "skew"))
    res = call.output((3, 3), out=out)
    call.launch(_kern(call).intrinsics, [call.view(n) for n in ("F", "px", "py", "u0", "v0", "skew")] + [res.view],
                bands=True)
    return res.result()


def intrinsics_from_pixels(fx, fy, cx, cy, skew=0.0, *, check: bool = True, dtype=None, out=None, device=None):
    """K of Eq. 49 from focal lengths already in pixels (as calibration files give them, e.g. camera.json).

    ``K = [[fx, skew, cx], [0, fy, cy], [0, 0, 1]]``; equals :func:`intrinsics` (F, F / fx, F / fy, cx, cy, skew)
    for any F > 0.

    Args:
        fx, fy: focal lengths in pixels, ``(...)``, > 0; cx, cy: optical centre (u0, v0) in pixels; skew: gamma.
        check, dtype: as :func:`intrinsics` (fx and fy must be > 0 and finite, cx, cy and skew finite).
        out: optional ``(..., 3, 3)`` buffer of the dtype.
        device: the launch device (see the module docstring).

    Returns:
        ``(..., 3, 3)`` in pixels, the kind of the first array argument (NumPy when none is an array) (Eq. 49; see
        docs/equations.md).

    Raises:
        ValueError: with ``check=True``, an invalid entry; the argument errors of the module docstring.
        TypeError: a ``dtype`` other than float32 or float64; the argument errors of the module docstring.
    """
    call = Call(device, {"fx": (fx, ()), "fy": (fy, ()), "cx": (cx, ()), "cy": (cy, ()), "skew": (skew, ())},
                dtype=dtype)
    if check:
        _check_scalars(call, ("fx", "fy"), ("cx", "cy", "skew"))
    res = call.output((3, 3), out=out)
    call.launch(_kern(call).intrinsics_pixels, [call.view(n) for n in ("fx", "fy", "cx", "cy", "skew")] + [res.view],
                bands=True)
    return res.result()


def projection(K, R, T, *, out=None, device=None):
    """The projection matrix M = K [R | T] of Eq. 51.

    Args:
        K: intrinsics ``(..., 3, 3)``; R: rotations world -> camera ``(..., 3, 3)`` (not checked for
            orthogonality); T: translations ``(..., 3)`` (the world origin in camera coordinates); batches
            broadcast.
        out: optional ``(..., 3, 4)`` buffer of K's dtype.
        device: the launch device (see the module docstring).

    Returns:
        ``(..., 3, 4)`` = ``[K R | K T]`` (Eq. 51; see docs/equations.md), the kind and dtype of ``K``. Non-finite
        inputs propagate.

    Raises:
        ValueError, TypeError: the argument errors of the module docstring.
    """
    how = grad_mode(K, R, T)
    if how:
        return grad_apply("projection", how, {"K": K, "R": R, "T": T}, out=out, device=device)
    call = Call(device, {"K": (K, (3, 3)), "R": (R, (3, 3)), "T": (T, (3,))})
    res = call.output((3, 4), out=out)
    call.launch(_kern(call).projection, [call.view("K"), call.view("R"), call.view("T"), res.view], bands=True)
    return res.result()


def project_points(M, X, *, check: bool = False, return_valid: bool = False, out=None, device=None):
    """Project points with batched projection matrices and divide by depth: pixel coordinates ``(u, v)``.

    ``h = M [X, 1]`` (or ``h = M X`` for homogeneous X), ``(u, v) = (h[0] / h[2], h[1] / h[2])``.

    * ``M`` ``(..., 3, 4)`` (Eq. 51, :func:`projection`) takes 3-D points ``(..., 3)`` or homogeneous points
      ``(..., 4)``; ``M`` ``(..., 3, 5)`` (:func:`projection4d`) takes four-vectors ``[zeta, x, y, z]``
      ``(..., 4)`` or homogeneous four-vectors ``(..., 5)``.
    * Depth is ``h[2]``, the camera-frame z for an M built by :func:`projection` (K's last row is [0, 0, 1]).
      A homogeneous point with a negative weight ``w`` is the same point as ``-X``, so its depth is ``-h[2]``;
      ``w = 0`` is a direction, which projects to its vanishing point when it points forward (``h[2] > 0``).
    * Points at depth <= 0 (behind the camera or on its focal plane), and points whose pixel is not finite,
      get NaN coordinates: this is the graph-safe result and never raises.

    Args:
        M: ``(..., 3, 4)`` or ``(..., 3, 5)``; X: points as above; batches broadcast. X (the data) decides the
            kind and dtype of the result.
        check: raise ``ValueError`` naming the number of such points and the first index (reads back to the host).
        return_valid: also return a uint8 mask, 1 where the point projects to a finite pixel in front.
        out: optional ``(..., 2)`` buffer of X's dtype.
        device: the launch device (see the module docstring).

    Returns:
        ``(..., 2)`` pixel coordinates ``(u, v)``, the kind and dtype of ``X`` (and, with ``return_valid``, the
        uint8 ``(...)`` mask: ``(uv, valid)``).

    Raises:
        ValueError: ``M`` not ``(..., 3, 4)`` or ``(..., 3, 5)``, ``X`` of a size that does not fit ``M``; with
            ``check=True``, a point that does not project in front; the argument errors of the module docstring.
        TypeError: the argument errors of the module docstring.
    """
    call = Call(device, {"M": (M, (3, None)), "X": (X, (None,))}, primary="X")
    nc = call.args["M"].inner[1]
    nx = call.args["X"].inner[0]
    if nc not in (4, 5):
        raise ValueError(f"M: expected shape (..., 3, 4) or (..., 3, 5), got {call.args['M'].shape}")
    if nx not in (nc - 1, nc):
        raise ValueError(f"X: expected shape (..., {nc - 1}) or (..., {nc}) for M of shape (..., 3, {nc}), "
                         f"got {call.args['X'].shape}")
    res = call.output((2,), out=out)
    valid = call.output((), dtype=np.uint8, name="valid")
    call.launch_rows(_kern(call).project[(nc, nx)], [call.view("M"), call.view("X"), res.view, valid.view])
    if check and call.size:
        v = np.asarray(valid.dev.numpy()).reshape(call.batch)
        bad = np.flatnonzero(v == 0)
        if bad.size:
            idx = tuple(int(i) for i in np.unravel_index(bad[0], call.batch))
            raise ValueError(f"X: {bad.size} of {call.size} points do not project to a finite pixel in front of the "
                             f"camera (depth <= 0); first at index {idx}")
    if return_valid:
        return res.result(), valid.result()
    return res.result()


def sensor_projection(K, s, R=None, *, out=None, device=None):
    """The sensor-extended projections of Eq. 52-54: ``K . chi_s`` for a sensor four-vector (omega, a or B).

    Reading (docs/equations.md, "Camera"): ``chi_s = [s_zeta, s_x, s_y, s_z]`` is the sensor vector lifted to
    R^4 (Eq. 52-54: ``omega^nu -> omega_*``), in the ``[zeta, x, y, z]`` layout; K acts through
    ``K4 = diag(1, K)``:

        ``K . chi_s = [s_zeta, K R (s_x, s_y, s_z)]``

    The temporal component passes through unchanged; the spatial part, rotated into the camera frame by ``R``
    (sensor -> camera, identity by default), becomes a homogeneous image point: ``(h[1] / h[3], h[2] / h[3])``
    is the vanishing point of the sensor's direction (where the rotation axis, the acceleration or the magnetic
    field points in the image), defined when ``h[3] != 0``. For a position four-vector ``[zeta, x, y, z]`` in
    camera coordinates the same product is Eq. 51's ``K . chi^mu``: the homogeneous pixel of the point, with its
    time carried along. Units: the temporal entry keeps the sensor's unit, the spatial entries are the sensor's
    unit times pixels.

    Args:
        K: intrinsics ``(..., 3, 3)``; s: sensor four-vectors ``(..., 4)`` (build a 3-axis sample as
            ``[s_zeta, s_x, s_y, s_z]``, e.g. with ``s_zeta = 0`` when the sample has no temporal part);
            R: optional sensor-to-camera rotations ``(..., 3, 3)``; batches broadcast. ``s`` decides the kind
            and dtype of the result.
        out: optional ``(..., 4)`` buffer of s's dtype.
        device: the launch device (see the module docstring).

    Returns:
        ``(..., 4)``, the kind and dtype of ``s`` (Eq. 52-54; see docs/equations.md). Non-finite inputs propagate.

    Raises:
        ValueError, TypeError: the argument errors of the module docstring.
    """
    if R is None:
        R = np.eye(3)
    call = Call(device, {"K": (K, (3, 3)), "s": (s, (4,)), "R": (R, (3, 3))}, primary="s")
    res = call.output((4,), out=out)
    call.launch_rows(_kern(call).sensor_projection, [call.view("K"), call.view("R"), call.view("s"), res.view])
    return res.result()


_DOF = ("psi", "theta", "phi", "T", "beta")


def projection4d(K, psi, theta, phi, T, beta, *, time_row: bool = False, check: bool = True, out=None,
                 device=None):
    """The 4D form of Eq. 51: ``M = K . (R_1,3^2 R_zeta | T_1,3 (1 + tau^2))``, with the DoF four-vector of Eq. 33.

    ``D = dof_four_vector(psi, theta, phi, T, beta)`` is the homogeneous ``5x5`` transform ``[[R4, t4], [0, 1]]``
    on ``[zeta, x, y, z, 1]`` (Eq. 29 and Eq. 33 as :func:`relvis_warp.dof_four_vector` implements them: rotation
    ``R_1,3^2 R_zeta``, translation ``[tau_Gamma |T|, T]``). K acts through ``K4 = diag(1, K)`` (the temporal row
    passes through), on the top four rows of D:

        ``M4 = diag(1, K) @ D[0:4, :]``   ``(..., 4, 5)``

    By default the result is the image part, rows 1-3 of ``M4`` = ``K @ D[1:4, :]`` ``(..., 3, 5)``: it maps a
    four-vector ``[zeta, x, y, z]`` (``zeta`` = c t in metres) to a homogeneous pixel, so
    :func:`project_points` (M, chi) gives its pixel. ``time_row=True`` returns all of ``M4``, whose row 0 is the
    transformed time coordinate. At beta = 0, R_zeta = I and T_zeta = 0, so the zeta column is zero and the rest
    is Eq. 51's ``K [R_1,3^2 | T]`` (:func:`projection` with R = R_1,3^2, the square Eq. 29 and Eq. 33 print).

    Args:
        K: ``(..., 3, 3)``; psi, theta, phi: angles in radians ``(...)``; T: spatial translations ``(..., 3)`` in
            metres; beta: velocities ``(..., 3)``; batches broadcast.
        time_row: return all of ``M4`` ``(..., 4, 5)``, the transformed time row included.
        check: as :func:`relvis_warp.dof_four_vector` (|beta| >= 1 or non-finite beta raises; ``False``: NaN).
        out: optional buffer of the result's shape and K's dtype.
        device: the launch device (see the module docstring).

    Returns:
        ``(..., 3, 5)``, or ``(..., 4, 5)`` with ``time_row=True`` (Eq. 51, 33; see docs/equations.md), the kind and
        dtype of ``K``.

    Raises:
        ValueError: with ``check=True``, an invalid velocity (naming ``beta``); the argument errors of the module
            docstring.
        TypeError: the argument errors of the module docstring.

    Examples:
        >>> import numpy as np
        >>> from relvis_warp import intrinsics_from_pixels, projection4d, sensor_projection
        >>> K = intrinsics_from_pixels(500.0, 500.0, 320.0, 240.0, device="cpu")
        >>> projection4d(K, 0.0, 0.0, 0.0, np.zeros(3), np.array([0.6, 0.0, 0.0]), device="cpu").shape
        (3, 5)
        >>> sensor_projection(K, np.array([0.0, 0.0, 0.0, 9.81]), device="cpu").shape
        (4,)
    """
    call = Call(device, {"K": (K, (3, 3)), "psi": (psi, ()), "theta": (theta, ()), "phi": (phi, ()),
                         "T": (T, (3,)), "beta": (beta, (3,))})
    # the placed arguments (already on the device and in the call's dtype); a 0-d value travels as a host scalar
    placed = {}
    for n in _DOF:
        a = call.args[n]
        placed[n] = a.dev if tuple(a.dev.shape) == tuple(a.shape) else np.asarray(a.host, dtype=call.dtype)
    dof_batch = broadcast_batch([call.args[n] for n in _DOF])
    D = wp.empty(dof_batch + (5, 5), dtype=wp_scalar(call.dtype), device=call.device)
    dof_four_vector(*(placed[n] for n in _DOF), check=check, out=D, device=call.device)
    # K and D broadcast to the call's batch; the result keeps the kind of the caller's primary argument
    kd = Call(call.device, {"K": (call.args["K"].dev, (3, 3)), "D": (D, (5, 5))}, dtype=call.dtype)
    rows = 4 if time_row else 3
    res = call.output((rows, 5), out=out)
    view = contiguous_view(res.dev, kd.dim, vec_type((rows, 5), wp_scalar(call.dtype)), call.device)
    kern = _kern(call).projection4d_time if time_row else _kern(call).projection4d
    kd.launch(kern, [kd.view("K"), kd.view("D"), view], bands=True)
    return res.result()


__all__ = [
    "intrinsics", "intrinsics_from_pixels", "projection", "project_points", "sensor_projection", "projection4d",
]
