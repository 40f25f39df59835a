"""Launch plans of the four-vector kernels (``boost``, ``rotate4d``): the grid-stride plan for one velocity or one
angle set, shared by relvis_warp.lorentz and relvis_warp.rotation."""

from __future__ import annotations

import numpy as np
import warp as wp

from ._arrays import Call
from .kernels.lorentz import STRIDED_BLOCK

#: launch-plan override for boost and rotate4d with one velocity / angle set (tests,
#: benchmarks/gpu/boost_check.py): None picks (CUDA: the grid-stride kernel where it applies, else the row
#: kernels), "rows" forces the row kernels, "strided" the grid-stride kernel wherever it applies (CPU included)
FORCE_PLAN: str | None = None
#: threads of a forced grid-stride launch on the CPU (prime, so test sizes are seldom multiples of it)
STRIDED_THREADS_CPU = 61


def strided_threads(device: wp.Device, n: int, blocks_per_sm: int) -> int:
    """The thread count of a grid-stride launch over ``n`` four-vectors on ``device``.

    On CUDA the grid is one resident wave, ``blocks_per_sm`` blocks of ``STRIDED_BLOCK`` threads per SM (the
    kernel's launch bounds); on the CPU it is :data:`STRIDED_THREADS_CPU`; never more threads than vectors.

    Args:
        device: the launch device.
        n: the number of four-vectors, >= 1.
        blocks_per_sm: the kernel's resident blocks per SM (its namespace's ``strided_blocks``).

    Returns:
        The thread count, between 1 and ``n``.

    Raises:
        Nothing beyond Python's own errors.
    """
    cap = device.sm_count * blocks_per_sm * STRIDED_BLOCK if device.is_cuda else STRIDED_THREADS_CPU
    return max(1, min(n, cap))


def strided_plan(call: Call, x: str, single: tuple[str, ...], blocks_per_sm: int) -> int:
    """The thread count of the grid-stride plan for argument ``x`` (four-vectors), or 0 for the row kernels.

    It applies when every argument in ``single`` is one value for the whole batch and ``x`` is n contiguous
    four-vectors (the batch merges to one dimension), on CUDA unless :data:`FORCE_PLAN` says otherwise; the count
    is :func:`strided_threads`.

    Args:
        call: the public function's call (its arguments placed on the launch device).
        x: the name of the four-vector argument.
        single: the names of the arguments that must be one value (the velocity, the six angles).
        blocks_per_sm: the kernel's resident blocks per SM (its namespace's ``strided_blocks``).

    Returns:
        The grid's thread count, or 0 when the row kernels run.

    Raises:
        Nothing beyond Python's own errors.
    """
    plan = FORCE_PLAN
    if plan == "rows" or (plan is None and not call.device.is_cuda):
        return 0
    if any(int(np.prod(call.args[name].batch)) != 1 for name in single):
        return 0
    d = call.dim
    n = d[3]
    # int32 indices in the kernel: i + 2 nthreads must not overflow
    if d[:3] != (1, 1, 1) or not 0 < n <= 2**30:
        return 0
    v = call.view(x)
    if n > 1 and v.strides[3] != wp.types.type_size_in_bytes(v.dtype):
        return 0
    return strided_threads(call.device, n, blocks_per_sm)


def flat(v: wp.array, n: int) -> wp.array:
    """A 1-D view of the first n contiguous elements of a 4-D view.

    Args:
        v: a 4-D ``wp.array`` view whose elements are contiguous.
        n: the number of elements.

    Returns:
        A 1-D ``wp.array`` of ``v``'s element type over the same memory (``v`` is kept alive by it).

    Raises:
        Nothing beyond Warp's own errors.

    Examples:
        >>> import numpy as np, warp as wp
        >>> from relvis_warp.launch_plan import flat
        >>> v = wp.array(np.zeros((2, 3, 4), np.float32), device="cpu")
        >>> flat(v, 6).shape
        (6,)
    """
    f = wp.array(ptr=v.ptr, dtype=v.dtype, shape=(n,), device=v.device, copy=False)
    f._ref = v
    return f


def launch_strided(call: Call, kernel, x: str, res, args: list, nthreads: int) -> None:
    """Launch a grid-stride kernel ``kernel(x, *args, nthreads, out)`` over the flat vectors of ``x`` into ``res``.

    Args:
        call: the public function's call.
        kernel: the grid-stride kernel (``boost_strided``, ``rotate4d_strided``).
        x: the name of the four-vector argument.
        res: the call's output (:meth:`relvis_warp._arrays.Call.output`).
        args: the kernel arguments between ``x`` and ``nthreads``.
        nthreads: the grid's thread count (:func:`strided_plan`).

    Returns:
        None; the kernel writes ``res``.

    Raises:
        Nothing beyond Warp's own errors.
    """
    n = call.dim[3]
    wp.launch(kernel, dim=nthreads, inputs=[flat(call.view(x), n), *args, nthreads, flat(res.view, n)],
              device=call.device, block_dim=STRIDED_BLOCK)


__all__ = ["FORCE_PLAN", "STRIDED_THREADS_CPU", "strided_threads", "strided_plan", "flat", "launch_strided"]
