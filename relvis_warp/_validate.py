"""Value checks of the checked API: one counting launch, one small read-back, a ValueError that names the entry."""

from __future__ import annotations

import numpy as np
import warp as wp

from ._arrays import Call


def raise_if_invalid(call: Call, name: str, count_kernel, what: str) -> None:
    """Launch ``count_kernel(view, counts)`` over argument ``name``'s own batch and raise if any entry is invalid.

    ``counts`` receives ``[number invalid, first flat index]``. This reads two integers back to the
    host (a sync): the graph-safe path skips it (``check=False``) and gets NaN outputs instead.
    """
    view, dim = call.own_view(name)
    if int(np.prod(dim)) == 0:
        return
    counts = wp.array(np.array([0, np.iinfo(np.int64).max], dtype=np.int64), device=call.device)
    # a check is no part of any gradient: never recorded on an active wp.Tape
    wp.launch(count_kernel, dim=dim, inputs=[view, counts], device=call.device, record_tape=False)
    n, first = (int(v) for v in counts.numpy())
    if n == 0:
        return
    a = call.args[name]
    batch = a.batch
    idx = np.unravel_index(first, batch) if batch else ()
    flat = a.dev.numpy().reshape(batch + a.inner) if a.dev is not None else np.asarray(a.host)
    value = flat[idx] if batch else flat
    size = int(np.prod(batch)) if batch else 1
    raise ValueError(
        f"{name}: {n} of {size} entries are invalid ({what}); first at index {tuple(int(i) for i in idx)}: "
        f"{np.array2string(np.asarray(value), precision=6)}"
    )


def number_pair(name: str, value, what: str) -> np.ndarray:
    """``value`` as two float64 numbers: a scalar is repeated, anything else must have shape (2,) (TypeError /
    ValueError naming ``name``; ``what`` says what was expected)."""
    try:
        v = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError(f"{name}: expected numbers, got {value!r}") from None
    if v.shape == ():
        v = np.array([v, v])
    if v.shape != (2,):
        raise ValueError(f"{name}: expected {what}, got shape {v.shape}")
    return v
