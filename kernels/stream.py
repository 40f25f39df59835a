"""The stream stage's bookkeeping kernels: one frame's results into the batch history, on the device.

The write position is a device counter, so a CUDA graph of the per-frame step (which bakes every launch argument
in) still writes each frame into its own row: ``record`` copies into row ``slot[0]``, ``advance`` moves the
counter on (a second launch: no thread of ``record`` may change the row while others still read it).
"""

from types import SimpleNamespace

import warp as wp

from .registry import KernelTable

__all__ = ["KERNELS"]


def _build() -> SimpleNamespace:
    """``KERNELS[()]``: ``record`` (one frame's results into row ``slot[0]`` of the history) and ``advance``."""

    @wp.kernel(enable_backward=False)
    def _record(slot: wp.array(dtype=wp.int32), hist: wp.array(dtype=wp.int64), hist_n: wp.array(dtype=wp.int64),
                map_hist: wp.array(dtype=wp.int64), lam: wp.array(dtype=wp.float64), green: wp.array(dtype=wp.int64),
                found_a: wp.array(dtype=wp.int32), found_b: wp.array(dtype=wp.int32),
                h_hist: wp.array2d(dtype=wp.int64), h_n: wp.array2d(dtype=wp.int64), h_map: wp.array2d(dtype=wp.int64),
                h_lam: wp.array2d(dtype=wp.float64), h_green: wp.array2d(dtype=wp.int64),
                h_found: wp.array2d(dtype=wp.int32)):
        i = wp.tid()
        s = slot[0]
        if i < hist.shape[0]:
            h_hist[s, i] = hist[i]
            h_n[s, i] = hist_n[i]
        if i < map_hist.shape[0]:
            h_map[s, i] = map_hist[i]
        if i < h_lam.shape[1]:
            h_lam[s, i] = lam[i]
            h_green[s, i] = green[i]
        if i == 0:
            if found_a.shape[0] > 0:
                h_found[s, 0] = found_a[0]
            if found_b.shape[0] > 0:
                h_found[s, 1] = found_b[0]


    @wp.kernel(enable_backward=False)
    def _advance(slot: wp.array(dtype=wp.int32)):
        slot[0] = slot[0] + 1

    return SimpleNamespace(record=_record, advance=_advance)


KERNELS = KernelTable(_build, keys=[()])
