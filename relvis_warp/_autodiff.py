"""Gradients of the 4D model's batch functions (boost, boost_matrix, rotation4d, rotate4d, transform, projection).

A public function hands its call here when an argument asks for gradients:

* a ``wp.array`` with ``requires_grad``: the differentiable kernel (``relvis_warp.kernels.autodiff``) runs on the
  arrays themselves (contiguous views that keep their ``.grad``), so an active ``wp.Tape`` records it and
  ``tape.backward`` fills the arguments' ``.grad``; the result is a new array with ``requires_grad``;
* a torch tensor with ``requires_grad`` while autograd records: a ``torch.autograd.Function`` runs the forward
  kernel and, in ``backward``, Warp's adjoint kernel on the tensors' device and current stream.

Batch shapes broadcast as in the forward path; a broadcast argument's gradient is the sum over the results that
used it. The values equal the forward path's (the same device functions). What the gradient path does not do:
``out=`` (a caller's buffer is not part of a recorded graph) and ``return_valid``; an invalid velocity with
``check=False`` gives NaN values and NaN gradients. The frame kernels (integer images, histograms, sensor maps)
are forward-only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

from .errors import InputError
from .kernels import autodiff as _k


@dataclass(frozen=True)
class _Op:
    args: tuple[tuple[str, tuple[int, ...]], ...]  # (name, inner shape) in the kernel's order
    out: tuple[int, ...]  # the result's inner shape


_ANGLES = tuple((n, ()) for n in ("psi", "theta", "phi", "psi_t", "theta_t", "phi_t"))
OPS = {
    "boost": _Op((("x", (4,)), ("beta", (3,))), (4,)),
    "boost_matrix": _Op((("beta", (3,)),), (4, 4)),
    "axis_boost_matrix": _Op((("speed", ()),), (4, 4)),
    "rotation4d": _Op(_ANGLES, (4, 4)),
    "rotate4d": _Op((("x", (4,)),) + _ANGLES, (4,)),
    "transform": _Op((("x", (4,)), ("L", (4, 4)), ("a", (4,))), (4,)),
    "projection": _Op((("K", (3, 3)), ("R", (3, 3)), ("T", (3,))), (3, 4)),
}


def _is_torch(v) -> bool:
    return type(v).__module__.split(".")[0] == "torch"


def grad_mode(*values) -> str | None:
    """``"torch"`` when a torch tensor requires grad while autograd records, ``"warp"`` when a ``wp.array``
    requires grad, else None (the forward path)."""
    for v in values:
        if _is_torch(v) and v.requires_grad:
            import torch

            if torch.is_grad_enabled():
                return "torch"
        elif isinstance(v, wp.array) and v.requires_grad:
            return "warp"
    return None


def _scalar_type(dtype) -> type:
    if dtype in (wp.float32, wp.float64):
        return dtype
    return getattr(dtype, "_wp_scalar_type_", dtype)


def _typed(scalars: tuple, T) -> list:
    """Kernel scalars: a Python int stays an int (an axis), a float becomes the dtype's scalar (a sign)."""
    return [s if isinstance(s, int) else T(s) for s in scalars]


def _index(batch: tuple[int, ...], out_batch: tuple[int, ...], device) -> wp.array:
    """The element of an argument of batch shape ``batch`` that each result element reads (empty: the same)."""
    if batch == out_batch:
        return wp.empty(0, dtype=wp.int32, device=device)
    n = math.prod(batch)
    if n == 1:  # one element read by every result (kernels.autodiff.at)
        return wp.zeros(1, dtype=wp.int32, device=device)
    return wp.array(np.broadcast_to(np.arange(n, dtype=np.int32).reshape(batch), out_batch).ravel(),
                    dtype=wp.int32, device=device)


def _batch_of(name: str, shape: tuple[int, ...], inner: tuple[int, ...]) -> tuple[int, ...]:
    if tuple(shape[len(shape) - len(inner):]) != inner or len(shape) < len(inner):
        raise ValueError(f"{name}: expected shape (..., {', '.join(map(str, inner))})" if inner else
                         f"{name}: expected an array of angles")
    return tuple(shape[: len(shape) - len(inner)])


SHARED_BLOCK = 256  # threads per block of the one-velocity boost backward (kernels.autodiff._boost_bwd_shared)


def _active_tape():
    """The ``wp.Tape`` recording now, or None (Warp keeps it in its runtime; None where that is not found)."""
    try:
        from warp._src.context import runtime
    except ImportError:  # another Warp layout: the generated adjoint is used instead
        return None
    return getattr(runtime, "tape", None)


def boost_backward(T, dev, x, ix, beta, ibeta, sign: float, g, gx, gbeta, accumulate: int, stream=None) -> None:
    """The boost's backward pass: ``gx`` (``(n_x, 4)``) and ``gbeta`` (``(n_beta, 3)``) from the result's gradient
    ``g`` (``(n, 4)``); a gradient of 0 rows is not computed. ``accumulate``: add into the gradients (else they are
    written; a broadcast argument's gradient must then start at zero). One velocity for many vectors takes the
    block-reduction kernel (on the CPU one loop)."""
    k = _k.KERNELS[T]
    n = g.shape[0]
    if beta.shape[0] == 1 and ix.shape[0] == 0 and n > 1:
        # on the CPU one block of one thread: a single loop with the velocity's terms formed once
        block = SHARED_BLOCK if dev.is_cuda else 1
        nblocks = max(1, min((n + block - 1) // block, 4 * dev.sm_count)) if dev.is_cuda else 1
        gb1 = gbeta.reshape((3,)) if gbeta.shape[0] else wp.empty(0, dtype=T, device=dev)
        wp.launch_tiled(k.boost_bwd_shared, dim=[nblocks], inputs=[x, beta, T(sign), g, gx, gb1, accumulate, nblocks],
                        block_dim=block, device=dev, stream=stream)
        return
    wp.launch(k.boost_bwd, dim=n, inputs=[x, ix, beta, ibeta, T(sign), g, gx, gbeta, accumulate], device=dev,
              stream=stream)


def grad_apply(op: str, how: str, values: dict, scalars: tuple = (), *, out=None,
          return_valid: bool = False, device=None):
    """Run ``op`` on the gradient path ``how`` (:func:`grad_mode`); ``values`` by argument name (None: absent, for
    ``transform``'s ``a``). Returns the result in the kind of the first argument."""
    if out is not None:
        raise InputError(f"{op}: out= is not supported while gradients are recorded (the result is a new array)")
    if return_valid:
        raise InputError(f"{op}: return_valid is not supported while gradients are recorded")
    spec = OPS[op]
    if how == "torch":
        return _torch_apply(op, spec, values, scalars, device)
    return _warp_apply(op, spec, values, scalars, device)


# -- wp.Tape -------------------------------------------------------------------------------------------------------


def _warp_view(name: str, v, T, inner, device) -> tuple[wp.array, tuple[int, ...]]:
    """A contiguous ``(n, *inner)`` scalar view of argument ``v`` that keeps its gradient, and its batch shape."""
    if _is_torch(v):
        raise InputError(f"{name}: a torch tensor next to wp.arrays that require grad; pass one kind")
    if not isinstance(v, wp.array):  # a constant: no gradient
        host = np.asarray(v, dtype=wp.dtype_to_numpy(T))
        batch = _batch_of(name, host.shape, inner)
        return wp.array(host.reshape((math.prod(batch),) + inner), dtype=T, device=device), batch
    if str(v.device) != str(device):
        raise ValueError(f"{name}: on {v.device}, expected {device}")
    if _scalar_type(v.dtype) is not T:
        raise TypeError(f"{name}: dtype {wp.types.type_repr(v.dtype)}, expected {T.__name__} like the first array")
    if not v.is_contiguous:
        raise InputError(f"{name}: not contiguous; a copy would cut the recorded graph (pass a contiguous array)")
    dt = v.dtype
    vec = tuple(getattr(dt, "_shape_", ()))
    shape = tuple(v.shape) + vec
    batch = _batch_of(name, shape, inner)
    n = math.prod(batch)
    view = wp.array(ptr=v.ptr, dtype=T, shape=(n,) + inner, device=v.device, copy=False)
    view._ref = v  # keep the owner alive
    if v.requires_grad:
        g = wp.array(ptr=v.grad.ptr, dtype=T, shape=(n,) + inner, device=v.device, copy=False)
        g._ref = v.grad
        view.grad = g
    return view, batch


def _warp_apply(op, spec, values, scalars, device):
    first = next(v for v in values.values() if isinstance(v, wp.array))
    T = _scalar_type(first.dtype)
    dev = wp.get_device(device if device is not None else first.device)
    views, batches = {}, {}
    for name, inner in spec.args:
        v = values.get(name)
        if v is None:  # transform without a
            views[name] = wp.empty((0,) + inner, dtype=T, device=dev)
            batches[name] = None
            continue
        views[name], batches[name] = _warp_view(name, v, T, inner, dev)
    out_batch = np.broadcast_shapes(*(b for b in batches.values() if b is not None))
    n = math.prod(out_batch)
    # every element is written: no fill of the result (its gradient starts at zero, for the adjoints to add into)
    res = wp.empty(tuple(out_batch) + spec.out, dtype=T, device=dev, requires_grad=True)
    flat = res.reshape((n,) + spec.out)
    inputs = []
    for name, _ in spec.args:
        inputs += [views[name], _index(batches[name] if batches[name] is not None else tuple(out_batch),
                                       tuple(out_batch), dev)]
    inputs += _typed(scalars, T)
    tape = _active_tape() if op == "boost" else None
    wp.launch(getattr(_k.KERNELS[T], op), dim=n, inputs=inputs, outputs=[flat], device=dev,
              record_tape=tape is None)
    if tape is not None:
        # the boost's own backward pass instead of Warp's generated adjoint (fewer operations, and one velocity's
        # gradient reduced per block rather than added atomically by every vector)
        xv, ixv, bv, ibv = inputs[0], inputs[1], inputs[2], inputs[3]

        def backward():
            gx = xv.grad if xv.grad is not None else wp.empty((0, 4), dtype=T, device=dev)
            gb = bv.grad if bv.grad is not None else wp.empty((0, 3), dtype=T, device=dev)
            boost_backward(T, dev, xv, ixv, bv, ibv, float(scalars[0]), flat.grad, gx, gb, 1)

        tape.record_func(backward, arrays=[a for a in (xv, bv) if a.grad is not None])
    if wp.types.type_is_vector(first.dtype) and len(spec.out) == 1:
        # a vector-typed first argument gets a vector-typed result, as on the forward path
        vt = first.dtype if tuple(first.dtype._shape_) == spec.out else wp.types.vector(spec.out[0], T)
        vres = wp.array(ptr=res.ptr, dtype=vt, shape=tuple(out_batch), device=dev, copy=False)
        vres._ref = res
        vres.grad = wp.array(ptr=res.grad.ptr, dtype=vt, shape=tuple(out_batch), device=dev, copy=False)
        vres.grad._ref = res.grad
        return vres
    return res


# -- torch.autograd ------------------------------------------------------------------------------------------------

_FUNCTION = None


def _function():
    """The ``torch.autograd.Function`` (defined on first use: torch is optional)."""
    global _FUNCTION
    if _FUNCTION is not None:
        return _FUNCTION
    import torch

    class RelvisFunction(torch.autograd.Function):
        """Forward and Warp adjoint kernels of one op on the tensors' device and current stream."""

        @staticmethod
        def forward(ctx, op, scalars, present, *tensors):
            spec = OPS[op]
            T = wp.float32 if tensors[0].dtype == torch.float32 else wp.float64
            dev = wp.device_from_torch(tensors[0].device)
            batches = [_batch_of(name, tuple(t.shape), inner) if p else None
                       for (name, inner), t, p in zip(spec.args, tensors, present, strict=True)]
            out_batch = tuple(np.broadcast_shapes(*(b for b in batches if b is not None)))
            n = math.prod(out_batch)
            res = torch.empty(out_batch + spec.out, dtype=tensors[0].dtype, device=tensors[0].device)
            idx = [_index(b if b is not None else out_batch, out_batch, dev) for b in batches]
            ctx.meta = (op, T, dev, n, scalars, present, idx)
            ctx.save_for_backward(*tensors, res)
            _launch(spec, T, dev, n, op, tensors, present, idx, scalars, res, None, None)
            return res

        @staticmethod
        def backward(ctx, grad):
            op, T, dev, n, scalars, present, idx = ctx.meta
            *tensors, res = ctx.saved_tensors
            spec = OPS[op]
            need = ctx.needs_input_grad[3:]
            if op == "boost":
                return (None, None, None, *_torch_boost_backward(T, dev, tensors, idx, scalars[0], grad, need))
            grads = [torch.zeros_like(t) if p else None for t, p in zip(tensors, present, strict=True)]
            _launch(spec, T, dev, n, op, tensors, present, idx, scalars, res, grads, grad.contiguous())
            return (None, None, None, *(g if (g is not None and w) else None
                                        for g, w in zip(grads, need, strict=True)))

    _FUNCTION = RelvisFunction
    return _FUNCTION


def _torch_boost_backward(T, dev, tensors, idx, sign, grad, need):
    """The boost's backward pass for torch: ``(grad x, grad beta)`` (None where not needed), written by
    :func:`boost_backward` into fresh tensors (zeroed only where results add into them)."""
    import torch

    x, beta = tensors
    ix, ib = idx
    shared = beta.numel() == 3 and ix.shape[0] == 0
    gx = gb = None
    if need[0]:
        gx = torch.zeros_like(x) if ix.shape[0] else torch.empty_like(x)
    if need[1]:
        gb = torch.zeros_like(beta) if (ib.shape[0] or shared) else torch.empty_like(beta)
    empty4 = wp.empty((0, 4), dtype=T, device=dev)
    empty3 = wp.empty((0, 3), dtype=T, device=dev)
    stream = wp.stream_from_torch(x.device) if dev.is_cuda else None
    boost_backward(T, dev, _flat(x, (4,), T), ix, _flat(beta, (3,), T), ib, float(sign),
                   _flat(grad.contiguous(), (4,), T), _flat(gx, (4,), T) if gx is not None else empty4,
                   _flat(gb, (3,), T) if gb is not None else empty3, 0, stream)
    return gx, gb


def _flat(t, inner, T):
    """A Warp view ``(n, *inner)`` of a contiguous tensor (no gradient attached: the adjoint gets its own)."""
    n = t.numel() // max(1, math.prod(inner))
    return wp.from_torch(t.detach().reshape((n,) + inner), dtype=T, requires_grad=False)


def _launch(spec, T, dev, n, op, tensors, present, idx, scalars, res, grads, grad_out):
    inputs, adj = [], []
    for (_, inner), t, p, ix, g in zip(spec.args, tensors, present, idx,
                                       grads if grads is not None else [None] * len(tensors), strict=True):
        view = _flat(t, inner, T) if p else wp.empty((0,) + inner, dtype=T, device=dev)
        inputs += [view, ix]
        adj += [_flat(g, inner, T) if g is not None else (wp.empty((0,) + inner, dtype=T, device=dev)), None]
    inputs += _typed(scalars, T)
    adj += [0 if isinstance(s, int) else T(0.0) for s in scalars]
    out = _flat(res, spec.out, T)
    kernel = getattr(_k.KERNELS[T], op)
    stream = wp.stream_from_torch(res.device) if dev.is_cuda else None
    if grads is None:
        wp.launch(kernel, dim=n, inputs=inputs, outputs=[out], device=dev, stream=stream)
    else:
        wp.launch(kernel, dim=n, inputs=inputs, outputs=[out], adj_inputs=adj,
                  adj_outputs=[_flat(grad_out, spec.out, T)], adjoint=True, device=dev, stream=stream)


def _torch_apply(op, spec, values, scalars, device):
    import torch

    first = next(v for v in values.values() if _is_torch(v))
    if first.dtype not in (torch.float32, torch.float64):
        raise TypeError(f"{spec.args[0][0]}: dtype {first.dtype}, expected float32 or float64")
    if device is not None and wp.get_device(device) != wp.device_from_torch(first.device):
        raise ValueError(f"arguments on {first.device}, not on device {device}")
    tensors, present = [], []
    for name, inner in spec.args:
        v = values.get(name)
        if v is None:
            tensors.append(torch.empty((0,) + inner, dtype=first.dtype, device=first.device))
            present.append(False)
            continue
        if isinstance(v, wp.array):
            raise InputError(f"{name}: a wp.array next to torch tensors that require grad; pass one kind")
        t = v if _is_torch(v) else torch.as_tensor(np.asarray(v), device=first.device)
        if t.device != first.device:
            raise ValueError(f"{name}: on {t.device}, expected {first.device}")
        if t.dtype != first.dtype:
            if t.is_floating_point() or t.requires_grad:
                raise TypeError(f"{name}: dtype {t.dtype}, expected {first.dtype} like the first tensor")
            t = t.to(first.dtype)
        _batch_of(name, tuple(t.shape), inner)
        tensors.append(t.contiguous())  # differentiable: the gradient comes back in t's layout
        present.append(True)
    return _function().apply(op, tuple(scalars), tuple(present), *tensors)
