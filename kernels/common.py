"""``wp.func`` helpers shared by the kernel modules: the float dtypes, flat batch indexing, the check-kernel counts and
NaN-filled matrices.

The untyped helpers are module-level ``wp.func`` objects; the typed ones (one overload per float dtype) are in
``KERNELS[T]``, as every kernel module's are (see ``relvis_warp.kernels``).
"""

from types import SimpleNamespace

import warp as wp

from .registry import KernelTable

#: the float dtypes every float kernel module is built for
FLOATS = (wp.float32, wp.float64)


@wp.func
def flat_index(i: int, j: int, k: int, l: int, n1: int, n2: int, n3: int) -> wp.int64:
    """C-order flat index of (i, j, k, l) in a 4-D batch (int64: batches may exceed 2^31)."""
    return ((wp.int64(i) * wp.int64(n1) + wp.int64(j)) * wp.int64(n2) + wp.int64(k)) * wp.int64(n3) + wp.int64(l)


@wp.func
def count_invalid(counts: wp.array(dtype=wp.int64), flat: wp.int64):
    """Record one invalid entry at flat index ``flat`` in a check kernel's ``counts``: ``counts[0]`` counts them,
    ``counts[1]`` keeps the smallest index (the protocol of ``relvis_warp._validate.raise_if_invalid``)."""
    wp.atomic_add(counts, 0, wp.int64(1))
    wp.atomic_min(counts, 1, flat)


def _build(T):
    m33 = wp.types.matrix((3, 3), T)
    m44 = wp.types.matrix((4, 4), T)
    nan = T(float("nan"))

    @wp.func
    def nan_m33() -> m33:
        return m33(nan, nan, nan, nan, nan, nan, nan, nan, nan)

    @wp.func
    def nan_m44() -> m44:
        return m44(nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, nan)

    return SimpleNamespace(nan_m33=nan_m33, nan_m44=nan_m44)


#: typed helpers by Warp scalar type, declared at import (one overload per float dtype)
KERNELS = KernelTable(_build, keys=FLOATS)

__all__ = ["FLOATS", "KERNELS", "flat_index", "count_invalid"]
