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


def strided_plan(call: Call, x: str, single: tuple[str, ...], blocks_per_sm: int) -> int:
    """The thread count of the grid-stride plan for argument ``x`` (four-vectors), or 0 for the row kernels.

    It applies when every argument in ``single`` is one value for the whole batch and ``x`` is n contiguous
    four-vectors (the batch merges to one dimension), on CUDA unless :data:`FORCE_PLAN` says otherwise. On CUDA
    the grid is one resident wave, ``blocks_per_sm`` blocks per SM (the kernel's launch bounds).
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
    if call.device.is_cuda:
        cap = call.device.sm_count * blocks_per_sm * STRIDED_BLOCK
    else:
        cap = STRIDED_THREADS_CPU
    return max(1, min(n, cap))


def flat(v: wp.array, n: int) -> wp.array:
    """A 1-D view of n contiguous elements of the 4-D view ``v`` (same element type, owner kept alive)."""
    f = wp.array(ptr=v.ptr, dtype=v.dtype, shape=(n,), device=v.device, copy=False)
    f._ref = v
    return f


def launch_strided(call: Call, kernel, x: str, res, args: list, nthreads: int) -> None:
    """Launch a grid-stride kernel ``kernel(x, *args, nthreads, out)`` over the flat vectors of ``x`` into ``res``."""
    n = call.dim[3]
    wp.launch(kernel, dim=nthreads, inputs=[flat(call.view(x), n), *args, nthreads, flat(res.view, n)],
              device=call.device, block_dim=STRIDED_BLOCK)
