"""4D rotations (Eq. 27-32), 4D translation (Eq. 19-22) and the DoF-extended four-vector (Eq. 33).

Conventions (docs/conventions.md, docs/equations.md): index order ``[zeta, x, y, z]``; angles in radians;
Eq. 27's matrices (printed in ``(x, y, z, zeta)`` order) are permuted to the library's order.
The zeta-plane rotations are circular, as printed: they keep the Euclidean norm of R^4, not the
Minkowski interval. The scalar tau_Gamma is Gamma |beta| = sinh(rapidity), so the temporal angles
are psi_tau = psi (1 + tau) (likewise theta, phi) and T_1,4 = Gamma T_1,3.

Every function takes ``device`` ("cpu", "cuda:0", a ``wp.Device`` or ``torch.device``, or None: the arguments'
device, else :func:`relvis_warp.default_device`) and ``out``, and returns the kind and float dtype of its first array
argument (``relvis_warp._arrays``). Functions with ``check`` raise ``ValueError`` for an invalid velocity
(|beta| >= 1 or not finite, naming the count and the first index) when ``check=True``; ``check=False`` is the
graph-safe path (no host sync) and writes NaN instead.

Argument errors, common to every function (the Raises sections refer to them): ``ValueError`` for a wrong trailing
shape, batch shapes that do not broadcast, arguments on different devices (or not on ``device``), an unknown device, or
an ``out`` of the wrong shape or not writable in place; ``TypeError`` for values that are not float32 or float64 numbers
(integer host arrays are converted when exact), a device array of another float dtype than the first array's, or an
``out`` of another dtype; :class:`~relvis_warp.errors.NotDifferentiableError` (a ``TypeError``) for a torch tensor that
requires grad while autograd records, from every function but the differentiable ones.

**Gradients.** :func:`rotation4d`, :func:`rotate4d` are differentiable with respect to their float arguments: give
``wp.array`` arguments with ``requires_grad`` under a ``wp.Tape`` (``tape.backward`` fills their ``.grad``), or torch
tensors with ``requires_grad`` (``torch.autograd``; Warp's adjoint kernels run on the tensors' device and stream). The
result is then a new array or tensor (no ``out=``, no ``return_valid``); batch shapes broadcast, and a broadcast
argument's gradient sums over the results that used it. The values equal the forward path's.
"""

from __future__ import annotations

import numpy as np

from . import launch_plan
from ._arrays import Call, to_numpy, wp_scalar
from ._autodiff import grad_apply, grad_mode
from ._validate import raise_if_invalid
from .kernels import lorentz as _lk
from .kernels import rotation as _k
from .lorentz import transform

#: the six rotation planes of Eq. 27, in its order; ``zeta_*`` are the temporal (zeta) planes
PLANES = tuple(_k.PLANES)
_ALIASES = {
    "Rz": "xy", "Ry": "xz", "Rx": "yz", "Rz_tau": "zeta_z", "Ry_tau": "zeta_y", "Rx_tau": "zeta_x",
    "x,y": "xy", "x,z": "xz", "y,z": "yz", "zeta,z": "zeta_z", "zeta,y": "zeta_y", "zeta,x": "zeta_x",
}
_INVALID = "|beta| >= 1 or not finite"


def _kern(call: Call):
    return _k.KERNELS[wp_scalar(call.dtype)]


def _check(call: Call, name: str, check: bool) -> None:
    if check:
        raise_if_invalid(call, name, _lk.KERNELS[wp_scalar(call.dtype)].check_beta, _INVALID)


def _angle_call(device, psi, theta, phi, rest: dict) -> Call:
    return Call(device, {"psi": (psi, ()), "theta": (theta, ()), "phi": (phi, ())} | rest)


_PTP = ("psi", "theta", "phi")


def plane_rotation(plane: str, angle, *, out=None, device=None):
    """One of the six plane rotations of Eq. 27.

    Args:
        plane: ``"xy"`` (R_z(psi)), ``"xz"`` (R_y(theta)), ``"yz"`` (R_x(phi)), ``"zeta_z"`` (R_z(psi_tau)),
            ``"zeta_y"`` (R_y(theta_tau)), ``"zeta_x"`` (R_x(phi_tau)); aliases ``"Rz"``, ``"Rz_tau"``, ``"x,y"``...
        angle: radians, shape ``(...)``, float32 or float64.
        out: optional ``(..., 4, 4)`` buffer of angle's dtype.
        device: the launch device (see the module docstring).

    Returns:
        ``(..., 4, 4)`` orthogonal matrices with det +1 on ``[zeta, x, y, z]``, the kind and dtype of ``angle``.

    Raises:
        ValueError: an unknown plane; the argument errors of the module docstring.
        TypeError: the argument errors of the module docstring.

    Examples:
        >>> import numpy as np
        >>> from relvis_warp import plane_rotation
        >>> print(np.round(plane_rotation("xy", np.pi / 2, device="cpu"), 4))
        [[ 1.  0.  0.  0.]
         [ 0.  0. -1.  0.]
         [ 0.  1.  0.  0.]
         [ 0.  0.  0.  1.]]
    """
    name = _ALIASES.get(plane, plane)
    if name not in _k.PLANES:
        raise ValueError(f"plane: expected one of {PLANES} (or an alias), got {plane!r}")
    a, b, s = _k.PLANES[name]
    call = Call(device, {"angle": (angle, ())})
    res = call.output((4, 4), out=out)
    T = wp_scalar(call.dtype)
    call.launch(_kern(call).plane_rotation, [call.view("angle"), a, b, T(s), res.view], bands=True)
    return res.result()


_ANG = ("psi", "theta", "phi", "psi_t", "theta_t", "phi_t")


def rotation4d(psi, theta, phi, psi_t, theta_t, phi_t, *, out=None, device=None):
    """R_1,4 of Eq. 28: R_z(psi) R_y(theta) R_x(phi) R_z(psi_tau) R_y(theta_tau) R_x(phi_tau).

    The first three are the spatial planes xy, xz, yz; the last three the zeta planes zeta-z,
    zeta-y, zeta-x of Eq. 27. Use :func:`temporal_angles` for the paper's psi_tau = psi (1 + tau).

    Args:
        psi, theta, phi: the spatial angles in radians, each ``(...)``.
        psi_t, theta_t, phi_t: the temporal (zeta-plane) angles in radians, each ``(...)``; batches broadcast.
        out: optional ``(..., 4, 4)`` buffer.
        device: the launch device (see the module docstring).

    Returns:
        ``(..., 4, 4)``, the kind and dtype of the first array argument.

    Raises:
        ValueError, TypeError: the argument errors of the module docstring.

    Examples:
        >>> import numpy as np
        >>> from relvis_warp import rotate4d, rotation4d
        >>> R = rotation4d(np.pi / 2, 0.0, 0.0, 0.0, 0.0, 0.0, device="cpu")
        >>> print(np.round(R, 4))
        [[ 1.  0.  0.  0.]
         [ 0.  0. -1.  0.]
         [ 0.  1.  0.  0.]
         [ 0.  0.  0.  1.]]
        >>> x = np.array([0.0, 1.0, 0.0, 0.0])
        >>> print(np.round(rotate4d(x, np.pi / 2, 0.0, 0.0, 0.0, 0.0, 0.0, device="cpu"), 4))
        [[0. 0. 1. 0.]]
    """
    vals = (psi, theta, phi, psi_t, theta_t, phi_t)
    how = grad_mode(*vals)
    if how:
        return grad_apply("rotation4d", how, dict(zip(_ANG, vals, strict=True)), out=out, device=device)
    call = Call(device, {n: (v, ()) for n, v in zip(_ANG, vals, strict=True)})
    res = call.output((4, 4), out=out)
    call.launch(_kern(call).rotation4d, [call.view(n) for n in _ANG] + [res.view], bands=True)
    return res.result()


def rotate4d(x, psi, theta, phi, psi_t, theta_t, phi_t, *, out=None, device=None):
    """Rotate four-vectors by Eq. 28 without materialising per-vector matrices.

    With scalar angles the single matrix is built once and applied (one read and one write per
    vector: on CUDA each thread of a fixed grid forms it and loops over the vectors); with per-vector
    angles the six plane rotations are applied in registers.

    Args:
        x: four-vectors ``(..., 4)`` as ``[zeta, x, y, z]``, float32 or float64.
        psi, theta, phi, psi_t, theta_t, phi_t: the six angles of :func:`rotation4d` in radians, each ``(...)``,
            broadcasting with ``x``'s batch.
        out: optional buffer of the result's shape and x's dtype.
        device: the launch device (see the module docstring).

    Returns:
        ``(..., 4)`` in ``x``'s units, kind and dtype.

    Raises:
        ValueError, TypeError: the argument errors of the module docstring.
    """
    vals = (psi, theta, phi, psi_t, theta_t, phi_t)
    how = grad_mode(x, *vals)
    if how:
        return grad_apply("rotate4d", how, {"x": x} | dict(zip(_ANG, vals, strict=True)), out=out, device=device)
    call = Call(device, {"x": (x, (4,))} | {n: (v, ()) for n, v in zip(_ANG, vals, strict=True)})
    if all(int(np.prod(call.args[n].batch)) == 1 for n in _ANG):
        nthreads = launch_plan.strided_plan(call, "x", _ANG, _kern(call).strided_blocks)
        if nthreads:
            # contiguous vectors: one launch, the matrix in registers (no R array, no zero-translation upload)
            res = call.output((4,), out=out)
            launch_plan.launch_strided(call, _kern(call).rotate4d_strided, "x", res, [call.view(n) for n in _ANG],
                                       nthreads)
            return res.result()
        R = rotation4d(*(call.args[n].dev for n in _ANG), device=call.device)
        return transform(x, R.reshape((4, 4)) if R.ndim == 2 else R, out=out, device=call.device)
    res = call.output((4,), out=out)
    call.launch_rows(_kern(call).rotate4d, [call.view("x")] + [call.view(n) for n in _ANG] + [res.view])
    return res.result()


def temporal_angles(psi, theta, phi, beta, *, check: bool = True, out=None, device=None):
    """The time-dependent angles psi_tau = psi (1 + tau_Gamma), likewise theta, phi (Fig. 8, Eq. 28).

    Args:
        psi, theta, phi: radians ``(...)``.
        beta: velocities v/c ``(..., 3)``; batches broadcast.
        check: raise for an invalid velocity; False: NaN angles instead (see the module docstring).
        out: optional ``(..., 3)`` buffer.
        device: the launch device (see the module docstring).

    Returns:
        ``(..., 3)`` as ``[psi_tau, theta_tau, phi_tau]`` in radians, the kind and dtype of the first array argument.

    Raises:
        ValueError: with ``check=True``, an invalid velocity; the argument errors of the module docstring.
        TypeError: the argument errors of the module docstring.

    Examples:
        >>> import numpy as np
        >>> from relvis_warp import temporal_angles
        >>> print(np.round(temporal_angles(0.1, 0.2, 0.3, np.array([0.6, 0.0, 0.0]), device="cpu"), 4))
        [0.175 0.35  0.525]
    """
    call = _angle_call(device, psi, theta, phi, {"beta": (beta, (3,))})
    _check(call, "beta", check)
    res = call.output((3,), out=out)
    call.launch(_kern(call).temporal_angles, [call.view(n) for n in _PTP] + [call.view("beta"), res.view], bands=True)
    return res.result()


def rotation4d_factored(psi, theta, phi, beta, *, check: bool = True, out=None, device=None):
    """Eq. 29, a named approximation of Eq. 28: R_1,4 ~ R_1,3^2 R_zeta(psi tau, theta tau, phi tau).

    It differs from Eq. 28 (with :func:`temporal_angles`) at every non-zero angle, even for a single axis at
    beta = 0: the paper's derivation of Eq. 29 uses the zeta-plane rotation R_z(psi_tau) of R_zeta as if it were
    the spatial R_z(psi), so at rest Eq. 28 is R_z(psi) R_zeta,z(psi) while Eq. 29 is R_z(psi)^2, a spectral-norm
    difference of 2 sin(|psi| / 2) (0.52 at 30 degrees, 2 at 180). Over |beta| < 0.9 and angles in [-pi, pi] the
    median deviation is about 1.9. Use :func:`rotation4d` for Eq. 28 itself.

    Args:
        psi, theta, phi: radians ``(...)``.
        beta: velocities v/c ``(..., 3)``; batches broadcast.
        check: raise for an invalid velocity; False: NaN matrices instead.
        out: optional ``(..., 4, 4)`` buffer.
        device: the launch device (see the module docstring).

    Returns:
        ``(..., 4, 4)``, the kind and dtype of the first array argument.

    Raises:
        ValueError: with ``check=True``, an invalid velocity; the argument errors of the module docstring.
        TypeError: the argument errors of the module docstring.
    """
    call = _angle_call(device, psi, theta, phi, {"beta": (beta, (3,))})
    _check(call, "beta", check)
    res = call.output((4, 4), out=out)
    call.launch(_kern(call).rotation4d_factored, [call.view(n) for n in _PTP] + [call.view("beta"), res.view],
                bands=True)
    return res.result()


def rotation4d_small_angle(psi, theta, phi, beta, *, check: bool = True, out=None, device=None):
    """Eq. 30-32: Eq. 28 with each temporal rotation R(a + a tau) replaced by R(a) + a tau dR/da.

    The error bound per point is :func:`small_angle_error_bound` (spectral norm).

    Args:
        psi, theta, phi: radians ``(...)``.
        beta: velocities v/c ``(..., 3)``; batches broadcast.
        check: raise for an invalid velocity; False: NaN matrices instead.
        out: optional ``(..., 4, 4)`` buffer.
        device: the launch device (see the module docstring).

    Returns:
        ``(..., 4, 4)``, the kind and dtype of the first array argument.

    Raises:
        ValueError: with ``check=True``, an invalid velocity; the argument errors of the module docstring.
        TypeError: the argument errors of the module docstring.
    """
    call = _angle_call(device, psi, theta, phi, {"beta": (beta, (3,))})
    _check(call, "beta", check)
    res = call.output((4, 4), out=out)
    call.launch(_kern(call).rotation4d_small_angle, [call.view(n) for n in _PTP] + [call.view("beta"), res.view],
                bands=True)
    return res.result()


def small_angle_error_bound(psi, theta, phi, beta, *, out=None, device=None):
    """Spectral-norm bound of ``rotation4d_small_angle - rotation4d(temporal_angles)``, evaluated in float64.

    Each first-order factor R(a)(I + d J) (d = a tau) differs from R(a + d) by
    e(d) = |(cos d - 1) I + (sin d - d) J| = sqrt((1 - cos d)^2 + (d - sin d)^2) <= d^2/2 sqrt(1 + d^2/9),
    and has norm sqrt(1 + d^2); the product of three such factors errs by at most
    sum_i e(d_i) prod_{j != i} sqrt(1 + d_j^2). The formula runs in NumPy on the host (device arguments are read
    back: a sync), on the arguments' own values widened to float64; no velocity check (|beta| >= 1 gives NaN).

    Args:
        psi, theta, phi: radians ``(...)``.
        beta: velocities v/c ``(..., 3)``; batches broadcast.
        out: optional float64 buffer ``(...)``.
        device: where the result lives for host arguments (see the module docstring).

    Returns:
        float64 ``(...)`` (dimensionless), the kind of the first array argument.

    Raises:
        ValueError, TypeError: the argument errors of the module docstring.

    Examples:
        >>> import numpy as np
        >>> from relvis_warp import small_angle_error_bound
        >>> float(small_angle_error_bound(0.0, 0.0, 0.0, np.array([0.6, 0.0, 0.0]), device="cpu"))
        0.0
    """
    call = _angle_call(device, psi, theta, phi, {"beta": (beta, (3,))})
    res = call.output((), dtype=np.float64, out=out)
    beta = to_numpy(beta).astype(np.float64)
    bm = np.linalg.norm(beta, axis=-1)
    tau = bm / np.sqrt((1 - bm) * (1 + bm))
    ang = np.stack(np.broadcast_arrays(*(to_numpy(a).astype(np.float64) for a in (psi, theta, phi))), axis=-1)
    d = np.abs(ang * tau[..., None])
    e = np.sqrt((1 - np.cos(d)) ** 2 + (d - np.sin(d)) ** 2)
    n = np.sqrt(1 + d**2)
    bound = e[..., 0] * n[..., 1] * n[..., 2] + e[..., 1] * n[..., 0] * n[..., 2] + e[..., 2] * n[..., 0] * n[..., 1]
    if call.size:
        res.dev.assign(np.ascontiguousarray(np.broadcast_to(bound, call.batch)).reshape(res.dev.shape))
    return res.result()


def temporal_factor(beta, *, inverse: bool = False, check: bool = True, out=None, device=None):
    """The temporal factor of Eq. 22 between R^3 and R^4: T_1,4 / T_1,3 = sqrt(1 + tau^2) (= Gamma).

    Args:
        beta: velocities v/c ``(..., 3)``.
        inverse: the reverse factor (R^4 -> R^3), 1 / sqrt(1 + tau^2).
        check: raise for an invalid velocity; False: NaN instead.
        out: optional ``(...)`` buffer of beta's dtype.
        device: the launch device (see the module docstring).

    Returns:
        ``(...)`` (dimensionless), the kind and dtype of ``beta``.

    Raises:
        ValueError: with ``check=True``, an invalid velocity; the argument errors of the module docstring.
        TypeError: the argument errors of the module docstring.
    """
    call = Call(device, {"beta": (beta, (3,))})
    _check(call, "beta", check)
    res = call.output((), out=out)
    call.launch(_kern(call).temporal_factor, [call.view("beta"), int(inverse), res.view], bands=True)
    return res.result()


def translation4d(T, beta, *, matrix: bool = False, check: bool = True, out=None, device=None):
    """The 4D translation of Eq. 19-22: ``[T_zeta, T_x, T_y, T_z]`` with T_zeta = tau_Gamma T_1,3 (Eq. 20).

    Its Euclidean norm is T_1,4 = sqrt(T_1,3^2 (1 + tau^2)) = Gamma T_1,3 (Eq. 22).

    Args:
        T: spatial translations ``(..., 3)`` in metres.
        beta: velocities v/c ``(..., 3)``; batches broadcast.
        matrix: also return Eq. 19's ``(..., 3, 3)`` matrix ``[[1, 0, T_zeta], [0, -1, T_1,3], [0, 0, 1]]``.
        check: raise for an invalid velocity; False: NaN T_zeta instead.
        out: optional ``(..., 4)`` buffer for the translation (the matrices are always allocated).
        device: the launch device (see the module docstring).

    Returns:
        ``(..., 4)`` as ``[T_zeta, T_x, T_y, T_z]`` in metres, the kind and dtype of ``T`` (and the matrices when
        ``matrix=True``: ``(translations, matrices)``).

    Raises:
        ValueError: with ``check=True``, an invalid velocity; the argument errors of the module docstring.
        TypeError: the argument errors of the module docstring.

    Examples:
        >>> import numpy as np
        >>> from relvis_warp import temporal_factor, translation4d
        >>> float(np.round(temporal_factor(np.array([0.6, 0.0, 0.0]), device="cpu"), 4))
        1.25
        >>> print(np.round(translation4d(np.array([1.0, 2.0, 3.0]), np.array([0.6, 0.0, 0.0]), device="cpu"), 4))
        [2.8062 1.     2.     3.    ]
    """
    call = Call(device, {"T": (T, (3,)), "beta": (beta, (3,))})
    _check(call, "beta", check)
    res = call.output((4,), out=out)
    call.launch(_kern(call).translation4d, [call.view("T"), call.view("beta"), res.view], bands=True)
    if not matrix:
        return res.result()
    mat = call.output((3, 3), name="matrix")
    call.launch(_kern(call).translation4d_matrix, [call.view("T"), call.view("beta"), mat.view], bands=True)
    return res.result(), mat.result()


def dof_four_vector(psi, theta, phi, T, beta, *, check: bool = True, out=None, device=None):
    """The DoF-extended four-vector of Eq. 33 as a homogeneous ``(..., 5, 5)`` transform.

    ``[[R, t], [0, 1]]`` with the 6 rotations R = R_1,3^2 R_zeta (Eq. 29, as Eq. 33 writes it) and the
    4 translations t = :func:`translation4d` (T, beta), whose norm is T_1,3 sqrt(1 + tau^2) (Eq. 22;
    Eq. 33 prints the factor as (1 + tau^2), the square of that relation: see docs/equations.md).

    Args:
        psi, theta, phi: radians ``(...)``.
        T: spatial translations ``(..., 3)`` in metres.
        beta: velocities v/c ``(..., 3)``; batches broadcast.
        check: raise for an invalid velocity; False: NaN transforms instead.
        out: optional ``(..., 5, 5)`` buffer.
        device: the launch device (see the module docstring).

    Returns:
        ``(..., 5, 5)`` acting on ``[zeta, x, y, z, 1]`` (translation column in metres), the kind and dtype of the
        first array argument.

    Raises:
        ValueError: with ``check=True``, an invalid velocity; the argument errors of the module docstring.
        TypeError: the argument errors of the module docstring.

    Examples:
        >>> import numpy as np
        >>> from relvis_warp import dof_four_vector
        >>> dof_four_vector(0.1, 0.2, 0.3, np.array([1.0, 2.0, 3.0]), np.array([0.6, 0.0, 0.0]), device="cpu").shape
        (5, 5)
    """
    call = _angle_call(device, psi, theta, phi, {"T": (T, (3,)), "beta": (beta, (3,))})
    _check(call, "beta", check)
    res = call.output((5, 5), out=out)
    views = [call.view(n) for n in (*_PTP, "T", "beta")]
    call.launch(_kern(call).dof_four_vector, [*views, res.view], bands=True)
    return res.result()


__all__ = [
    "PLANES", "plane_rotation", "rotation4d", "rotate4d", "temporal_angles", "rotation4d_factored",
    "rotation4d_small_angle", "small_angle_error_bound", "temporal_factor", "translation4d", "dof_four_vector",
]
