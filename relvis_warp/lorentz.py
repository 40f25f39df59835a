"""Lorentz factors, rapidities and boosts (Eq. 3-10), batched over leading dimensions.

Conventions (docs/conventions.md, docs/equations.md): c = 1, four-vectors ``[zeta, x, y, z]`` with
zeta = c t in metres, metric (+,-,-,-), velocities beta = v/c as ``(..., 3)`` (:func:`lorentz_factor` and
:func:`rapidity` also take one speed: a Python number or a 0-d array). Boosts are
*passive* (the paper's tau_Gamma, Eq. 8: coordinates seen from a frame moving with velocity beta);
``active=True`` gives the active boost, which equals the passive boost by -beta.

Every function takes ``device`` ("cpu", "cuda:0", a ``wp.Device`` or ``torch.device``, or None: see
:func:`relvis_warp.default_device`) and ``check``: with ``check=True`` (default) an invalid velocity
(|beta| >= 1, NaN or inf) raises ``ValueError`` naming the number of invalid entries and the first
index. ``check=False`` is the graph-safe path: no host sync, invalid entries give NaN, and
``return_valid=True`` returns a uint8 validity mask alongside.

Results follow the package rule (``relvis_warp._arrays``): the kind (NumPy, ``wp.array``, torch, ...) and float
dtype of the first array argument, on its device; ``out=`` takes a buffer to write into instead.

Argument errors, common to every function (the Raises sections refer to them): ``ValueError`` for a wrong trailing
shape, batch shapes that do not broadcast, arguments on different devices (or not on ``device``), an unknown device, or
an ``out`` of the wrong shape or not writable in place; ``TypeError`` for values that are not float32 or float64 numbers
(integer host arrays are converted when exact), a device array of another float dtype than the first array's, or an
``out`` of another dtype; :class:`~relvis_warp.errors.NotDifferentiableError` (a ``TypeError``) for a torch tensor that
requires grad while autograd records, from every function but the differentiable ones.

**Gradients.** :func:`boost_matrix`, :func:`boost`, :func:`transform` are differentiable with respect to their float
arguments: give ``wp.array`` arguments with ``requires_grad`` under a ``wp.Tape`` (``tape.backward`` fills their
``.grad``), or torch tensors with ``requires_grad`` (``torch.autograd``; Warp's adjoint kernels run on the tensors'
device and stream). The result is then a new array or tensor (no ``out=``, no ``return_valid``); batch shapes broadcast,
and a broadcast argument's gradient sums over the results that used it. The values equal the forward path's.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from . import launch_plan
from ._arrays import Call, contiguous_view, vec_type, wp_scalar
from ._autodiff import grad_apply, grad_mode
from ._validate import raise_if_invalid
from .kernels import lorentz as _k

_AXES = {"x": 0, "y": 1, "z": 2, 0: 0, 1: 1, 2: 2}
#: vectors per CUDA thread when one velocity is shared along a row (measured on an H100: benchmarks/NOTES.md)
GPU_CHUNK_BOOST = 1
_INVALID = "|beta| >= 1 or not finite"


def _rows_flat(call: Call, x: str, res) -> int:
    """1 when the four-vectors of argument ``x`` and of the output lie contiguously along each launch row (the CPU
    row kernels then read and write them through raw pointers), else 0."""
    isz = 4 * call.dtype.itemsize
    d3 = call.dim[3]
    return int(d3 == 1 or (call.view(x).strides[3] == isz and res.view.strides[3] == isz))


def _kern(call: Call):
    return _k.KERNELS[wp_scalar(call.dtype)]


def _finish(call: Call, out, valid_name: str | None, return_valid: bool, speed: bool = False):
    """Return ``out.result()``, with the validity mask of argument ``valid_name`` when asked."""
    if not return_valid:
        return out.result()
    mask = call.output((), dtype=np.uint8, name="valid")
    kern = _kern(call).valid_speed if speed else _kern(call).valid_beta
    call.launch(kern, [call.view(valid_name), mask.view], bands=True)
    return out.result(), mask.result()


def _checked(call: Call, name: str, check: bool, speed: bool = False) -> None:
    if check:
        kern = _kern(call).check_speed if speed else _kern(call).check_beta
        raise_if_invalid(call, name, kern, _INVALID)


def _checked_for_grad(beta, inner: tuple, check: bool, device, speed: bool = False) -> None:
    """:func:`_checked` for the gradient path: the same count kernel and message on the velocities' values."""
    if check:
        value = beta.detach() if type(beta).__module__.split(".")[0] == "torch" else beta
        _checked(Call(device, {"beta": (value, inner)}), "beta", True, speed=speed)


def _is_speed(beta) -> bool:
    """A Python number or a 0-d array: one speed |beta| along any axis (a velocity is ``(..., 3)``)."""
    if isinstance(beta, bool):
        return False
    if isinstance(beta, (int, float, np.integer, np.floating)):
        return True
    shape = getattr(beta, "shape", None)
    return shape is not None and not isinstance(beta, wp.array) and tuple(shape) == ()


def _of_velocity(kernel_name: str, beta, check: bool, return_valid: bool, out, device):
    """Launch a velocity -> scalar kernel (Gamma, rapidity) on velocities ``(..., 3)`` or on one speed."""
    if not _is_speed(beta):
        call = Call(device, {"beta": (beta, (3,))})
        _checked(call, "beta", check)
        res = call.output((), out=out)
        call.launch(getattr(_kern(call), kernel_name), [call.view("beta"), res.view], bands=True)
        return _finish(call, res, "beta", return_valid)
    call = Call(device, {"beta": (beta, ())})
    _checked(call, "beta", check, speed=True)
    res = call.output((), out=out)
    # the speed as the velocity (b, 0, 0), copied on the device: the same kernel (and digits) as a vector
    T = wp_scalar(call.dtype)
    vel = wp.zeros(3, dtype=T, device=call.device)
    wp.copy(vel, call.args["beta"].dev, 0, 0, 1)
    view = contiguous_view(vel, (1, 1, 1, 1), vec_type((3,), T), call.device)
    call.launch(getattr(_kern(call), kernel_name), [view, res.view], bands=True)
    return _finish(call, res, "beta", return_valid, speed=True)


def lorentz_factor(beta, *, check: bool = True, return_valid: bool = False, out=None, device=None):
    """Lorentz factor Gamma = 1 / sqrt(1 - |beta|^2) (Eq. 3).

    1 - |beta|^2 is formed as (1-|b|)(1+|b|) in float64 and in float64 arithmetic for float32 input (the squares
    of float32 numbers are exact there), so Gamma keeps float32 precision up to |beta| = 1 - 1e-6 in any
    direction (float32 arithmetic alone was off by up to 3 % there); |b| is scaled before it is squared, so tiny
    velocities do not underflow.

    Args:
        beta: velocities v/c, shape ``(..., 3)``, float32 or float64; or one speed: a Python number or a 0-d
            array (NumPy, torch, JAX), read as a speed along any axis, so ``lorentz_factor(0.6) == 1.25`` and
            the sign does not matter. A 1-d array is always a velocity (shape ``(3,)``), never a list of speeds:
            for speeds ``s`` along x use ``boost_matrix(s, axis="x")[..., 0, 0]`` or stack ``(s, 0, 0)``.
        check: raise for an invalid velocity (|beta| >= 1 or not finite); False: NaN instead, no host sync.
        return_valid: also return the uint8 validity mask ``(...)`` (1 where |beta| < 1 and finite).
        out: optional buffer ``(...)`` of beta's dtype.
        device: the launch device (default: the arguments' device, else :func:`relvis_warp.default_device`).

    Returns:
        Gamma (dimensionless), shape ``(...)`` (``()`` for a speed), >= 1 (NaN for invalid entries when
        ``check=False``), the kind and dtype of ``beta``; with ``return_valid``, ``(Gamma, valid)``.

    Raises:
        ValueError: with ``check=True``, an invalid velocity (naming the count and the first index); the argument
            errors of the module docstring.
        TypeError: the argument errors of the module docstring.
    """
    return _of_velocity("lorentz_factor", beta, check, return_valid, out, device)


def rapidity(beta, *, check: bool = True, return_valid: bool = False, out=None, device=None):
    """Rapidity chi = artanh(|beta|) (Eq. 9-10): cosh(chi) = Gamma and sinh(chi) = Gamma |beta|.

    Args:
        beta: velocities v/c, shape ``(..., 3)``; or one speed (a Python number or a 0-d array, as in
            :func:`lorentz_factor`): ``rapidity(-0.6) == rapidity(0.6) == artanh(0.6)``.
        check, return_valid, out, device: as :func:`lorentz_factor`.

    Returns:
        chi >= 0 (dimensionless), shape ``(...)`` (``()`` for a speed), the kind and dtype of ``beta``; with
        ``return_valid``, ``(chi, valid)``.

    Raises:
        ValueError: with ``check=True``, an invalid velocity; the argument errors of the module docstring.
        TypeError: the argument errors of the module docstring.
    """
    return _of_velocity("rapidity", beta, check, return_valid, out, device)


def boost_matrix(beta, axis=None, *, active: bool = False, check: bool = True, return_valid: bool = False,
                 out=None, device=None):
    """Boost matrices: the axis boosts of Eq. 4-6 (``axis`` given) or the general boost tau_Gamma of Eq. 8.

    Args:
        beta: with ``axis=None``, velocities ``(..., 3)``; with ``axis`` in ``"x", "y", "z"`` (or 0, 1, 2),
            signed speeds ``(...)`` along that axis.
        axis: None for the general boost.
        active: the active boost (= passive boost by -beta) instead of the paper's passive one.
        check: raise for an invalid velocity or speed (|beta| >= 1 or not finite); False: NaN matrices instead.
        return_valid: also return the uint8 validity mask ``(...)``.
        out: optional buffer ``(..., 4, 4)`` of beta's dtype.
        device: as :func:`lorentz_factor`.

    Returns:
        ``(..., 4, 4)`` matrices acting on ``[zeta, x, y, z]`` (dimensionless), the kind and dtype of ``beta``;
        exactly the identity at beta = 0. With ``return_valid``, ``(matrices, valid)``.

    Raises:
        ValueError: an ``axis`` other than None, "x", "y", "z", 0, 1, 2; with ``check=True``, an invalid velocity;
            the argument errors of the module docstring.
        TypeError: the argument errors of the module docstring.
    """
    sign = -1.0 if active else 1.0
    sign = -1.0 if active else 1.0
    how = grad_mode(beta)
    if how:
        if axis is None:
            _checked_for_grad(beta, (3,), check, device)
            return grad_apply("boost_matrix", how, {"beta": beta}, (sign,), out=out,
                                   return_valid=return_valid, device=device)
        if axis not in _AXES:
            raise ValueError(f"axis: expected None, 'x', 'y', 'z', 0, 1 or 2, got {axis!r}")
        _checked_for_grad(beta, (), check, device, speed=True)
        return grad_apply("axis_boost_matrix", how, {"speed": beta}, (_AXES[axis], sign),
                               out=out, return_valid=return_valid, device=device)
    if axis is None:
        call = Call(device, {"beta": (beta, (3,))})
        _checked(call, "beta", check)
        res = call.output((4, 4), out=out)
        T = wp_scalar(call.dtype)
        call.launch(_kern(call).boost_matrix, [call.view("beta"), T(sign), res.view], bands=True)
        return _finish(call, res, "beta", return_valid)
    if axis not in _AXES:
        raise ValueError(f"axis: expected None, 'x', 'y', 'z', 0, 1 or 2, got {axis!r}")
    call = Call(device, {"beta": (beta, ())})
    _checked(call, "beta", check, speed=True)
    res = call.output((4, 4), out=out)
    T = wp_scalar(call.dtype)
    call.launch(_kern(call).axis_boost_matrix, [call.view("beta"), _AXES[axis], T(sign), res.view], bands=True)
    return _finish(call, res, "beta", return_valid, speed=True)


def boost(x, beta, *, active: bool = False, check: bool = True, return_valid: bool = False, out=None,
          device=None):
    """Boost four-vectors without forming matrices: x' = tau_Gamma(beta) x (Eq. 8, passive by default).

    Args:
        x: four-vectors ``(..., 4)`` as ``[zeta, x, y, z]`` (zeta = c t and x, y, z in metres).
        beta: velocities v/c ``(..., 3)``; batch shapes broadcast with ``x``.
        active: the active boost (= passive boost by -beta).
        check: raise for an invalid velocity; False: NaN four-vectors instead, no host sync.
        return_valid: also return the uint8 validity mask of ``beta``'s batch, broadcast to the result's.
        out: optional buffer of the result's shape and x's dtype.
        device: as :func:`lorentz_factor`.

    Returns:
        boosted four-vectors in metres, shape ``broadcast(x.batch, beta.batch) + (4,)``, the kind and dtype of ``x``;
        with ``return_valid``, ``(x', valid)``.

    Raises:
        ValueError: with ``check=True``, an invalid velocity; the argument errors of the module docstring.
        TypeError: the argument errors of the module docstring.
    """
    how = grad_mode(x, beta)
    if how:
        _checked_for_grad(beta, (3,), check, device)
        return grad_apply("boost", how, {"x": x, "beta": beta}, (-1.0 if active else 1.0,),
                               out=out, return_valid=return_valid, device=device)
    call = Call(device, {"x": (x, (4,)), "beta": (beta, (3,))})
    _checked(call, "beta", check)
    res = call.output((4,), out=out)
    T = wp_scalar(call.dtype)
    sign = T(-1.0 if active else 1.0)
    nthreads = launch_plan.strided_plan(call, "x", ("beta",), _kern(call).strided_blocks)
    if nthreads:
        # one velocity, contiguous vectors: a fixed grid loops over them (the CUDA default, benchmarks/NOTES.md)
        launch_plan.launch_strided(call, _kern(call).boost_strided, "x", res, [call.view("beta"), sign], nthreads)
        return _finish(call, res, "beta", return_valid)
    const = call.broadcast_in_rows("beta")
    if call.device.is_cpu:
        # a row forms its matrix once and, contiguous, streams through raw pointers (kernels.lorentz, CPU kernels)
        call.launch_rows(_kern(call).boost_cpu, [call.view("x"), call.view("beta"), sign, int(const),
                                                 _rows_flat(call, "x", res), res.view])
        return _finish(call, res, "beta", return_valid)
    # one velocity for many vectors: on CUDA a thread forms the matrix once for GPU_CHUNK_BOOST vectors
    call.launch_rows(_kern(call).boost, [call.view("x"), call.view("beta"), sign, int(const), res.view],
                     gpu_chunk=GPU_CHUNK_BOOST if const else 1)
    return _finish(call, res, "beta", return_valid)


def compose(a, b, *, out=None, device=None):
    """Matrix product ``a @ b`` of batched 4x4 transforms: apply ``b`` first, then ``a``.

    Args:
        a, b: ``(..., 4, 4)``, float32 or float64; batch shapes broadcast.
        out: optional ``(..., 4, 4)`` buffer of a's dtype.
        device: as :func:`lorentz_factor`.

    Returns:
        ``(..., 4, 4)``, the broadcast batch, the kind and dtype of ``a``.

    Raises:
        ValueError, TypeError: the argument errors of the module docstring.

    Examples:
        >>> import numpy as np
        >>> from relvis_warp import boost, boost_matrix, compose, inverse, lorentz_factor
        >>> beta = np.array([0.6, 0.0, 0.0])
        >>> float(lorentz_factor(beta, device="cpu"))
        1.25
        >>> L = boost_matrix(beta, device="cpu")
        >>> print(np.round(L, 4))
        [[ 1.25 -0.75  0.    0.  ]
         [-0.75  1.25  0.    0.  ]
         [ 0.    0.    1.    0.  ]
         [ 0.    0.    0.    1.  ]]
        >>> print(np.round(boost(np.array([1.0, 0.0, 0.0, 0.0]), beta, device="cpu"), 4))
        [ 1.25 -0.75  0.    0.  ]
        >>> print(np.round(compose(L, inverse(L, device="cpu"), device="cpu"), 4))
        [[1. 0. 0. 0.]
         [0. 1. 0. 0.]
         [0. 0. 1. 0.]
         [0. 0. 0. 1.]]
    """
    call = Call(device, {"a": (a, (4, 4)), "b": (b, (4, 4))})
    res = call.output((4, 4), out=out)
    call.launch(_kern(call).matmul44, [call.view("a"), call.view("b"), res.view], bands=True)
    return res.result()


def inverse(L, *, out=None, device=None):
    """Inverse of Lorentz matrices as eta L^T eta (exact for any L with L^T eta L = eta).

    For a boost this equals the boost by -beta. Nothing checks that ``L`` is a Lorentz matrix.

    Args:
        L: Lorentz matrices ``(..., 4, 4)``, float32 or float64.
        out: optional ``(..., 4, 4)`` buffer of L's dtype.
        device: as :func:`lorentz_factor`.

    Returns:
        ``(..., 4, 4)``, the kind and dtype of ``L``.

    Raises:
        ValueError, TypeError: the argument errors of the module docstring.
    """
    call = Call(device, {"L": (L, (4, 4))})
    res = call.output((4, 4), out=out)
    call.launch(_kern(call).lorentz_inverse, [call.view("L"), res.view], bands=True)
    return res.result()


def boost_velocity(L, *, out=None, device=None):
    """The velocity of a passive Lorentz transform's boost part, beta_i = -L[0, i] / L[0, 0].

    For ``L = R @ boost_matrix(u)`` (a rotation after a boost) this is ``u``: with ``L`` the
    composition of two boosts it gives the relativistic velocity addition.

    Args:
        L: passive Lorentz transforms ``(..., 4, 4)``, float32 or float64.
        out: optional ``(..., 3)`` buffer of L's dtype.
        device: as :func:`lorentz_factor`.

    Returns:
        velocities v/c ``(..., 3)``, the kind and dtype of ``L`` (non-finite where L[0, 0] = 0).

    Raises:
        ValueError, TypeError: the argument errors of the module docstring.
    """
    call = Call(device, {"L": (L, (4, 4))})
    res = call.output((3,), out=out)
    call.launch(_kern(call).boost_velocity, [call.view("L"), res.view], bands=True)
    return res.result()


def wigner_rotation(beta1, beta2, *, check: bool = True, out=None, device=None):
    """Thomas-Wigner rotation of two successive boosts: boost(beta2) @ boost(beta1) = R @ boost(u).

    Args:
        beta1: the first boost's velocity v/c ``(..., 3)``.
        beta2: the second's ``(..., 3)``, measured in the first's frame; batches broadcast.
        check: raise for an invalid velocity in either; False: NaN results instead, no host sync.
        out: optional pair ``(R, u)`` of buffers ``(..., 4, 4)`` and ``(..., 3)`` of beta1's dtype (either may be
            None).
        device: as :func:`lorentz_factor`.

    Returns:
        ``(R, u)``: rotations ``(..., 4, 4)`` (R[0, 0] = 1; the identity for collinear boosts) and the
        composed velocity ``u`` ``(..., 3)``, the kind and dtype of ``beta1``.

    Raises:
        ValueError: with ``check=True``, an invalid velocity (naming ``beta1`` or ``beta2``); the argument errors of
            the module docstring.
        TypeError: ``out`` that is not None or a pair; the argument errors of the module docstring.

    Examples:
        >>> import numpy as np
        >>> from relvis_warp import boost_velocity, boost_matrix, wigner_rotation
        >>> R, u = wigner_rotation(np.array([0.5, 0.0, 0.0]), np.array([0.0, 0.5, 0.0]), device="cpu")
        >>> R.shape, u.shape
        ((4, 4), (3,))
        >>> print(np.round(boost_velocity(boost_matrix(np.array([0.3, 0.0, 0.4]), device="cpu"), device="cpu"), 4))
        [0.3 0.  0.4]
    """
    if out is None:
        out = (None, None)
    elif not isinstance(out, (tuple, list)) or len(out) != 2:
        raise TypeError(f"out: expected None or a pair (R, u) of arrays, got {type(out).__name__}")
    call = Call(device, {"beta1": (beta1, (3,)), "beta2": (beta2, (3,))})
    _checked(call, "beta1", check)
    _checked(call, "beta2", check)
    rot = call.output((4, 4), out=out[0], name="out[0]")
    vel = call.output((3,), out=out[1], name="out[1]")
    call.launch(_kern(call).wigner, [call.view("beta1"), call.view("beta2"), rot.view, vel.view], bands=True)
    return rot.result(), vel.result()


def transform(x, L, a=None, *, out=None, device=None):
    """Apply batched 4x4 transforms to four-vectors: x' = L x (+ a).

    Args:
        x: four-vectors ``(..., 4)``, float32 or float64.
        L: transforms ``(..., 4, 4)``.
        a: optional translations ``(..., 4)`` in x's units; batches broadcast.
        out: optional buffer of the result's shape and x's dtype.
        device: as :func:`lorentz_factor`.

    Returns:
        ``(..., 4)``, the broadcast batch, the kind and dtype of ``x``.

    Raises:
        ValueError, TypeError: the argument errors of the module docstring.
    """
    how = grad_mode(x, L, a)
    if how:
        return grad_apply("transform", how, {"x": x, "L": L, "a": a}, out=out, device=device)
    if a is None:
        a = np.zeros(4)
    call = Call(device, {"x": (x, (4,)), "L": (L, (4, 4)), "a": (a, (4,))})
    res = call.output((4,), out=out)
    const = int(call.broadcast_in_rows("L") and call.broadcast_in_rows("a"))
    if call.device.is_cpu:
        call.launch_rows(_kern(call).affine4_cpu, [call.view("x"), call.view("L"), call.view("a"), const,
                                                   _rows_flat(call, "x", res), res.view])
        return res.result()
    call.launch_rows(_kern(call).affine4, [call.view("x"), call.view("L"), call.view("a"), const, res.view])
    return res.result()


def poincare(x, L, a, *, out=None, device=None):
    """Poincare transform x' = Lambda x + a (the paper's Lambda^mu_nu T^nu + chi^mu, Eq. 20).

    Args:
        x: four-vectors ``(..., 4)`` in metres.
        L: Lorentz transforms ``(..., 4, 4)``.
        a: translations ``(..., 4)`` in metres; batches broadcast.
        out, device: as :func:`transform`.

    Returns:
        ``(..., 4)`` in metres, the kind and dtype of ``x``.

    Raises:
        ValueError, TypeError: the argument errors of the module docstring.

    Examples:
        >>> import numpy as np
        >>> from relvis_warp import boost_matrix, poincare, transform
        >>> L = boost_matrix(np.array([0.6, 0.0, 0.0]), device="cpu")
        >>> x = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
        >>> print(np.round(transform(x, L, device="cpu"), 4))
        [[ 1.25 -0.75  0.    0.  ]
         [-0.75  1.25  0.    0.  ]]
        >>> print(np.round(poincare(x, L, np.array([1.0, 0.0, 0.0, 0.0]), device="cpu"), 4))
        [[ 2.25 -0.75  0.    0.  ]
         [ 0.25  1.25  0.    0.  ]]
    """
    return transform(x, L, a, out=out, device=device)


__all__ = [
    "lorentz_factor", "rapidity", "boost_matrix", "boost", "compose", "inverse", "boost_velocity",
    "wigner_rotation", "transform", "poincare",
]
