"""Host-computed array results in the caller's kind, through :class:`relvis_warp._arrays.Call`.

Some public functions compute on the host with NumPy (OpenCV geometry, clustering, counting) and still follow the
package's one rule for results: the caller's kind of array in, the same kind out, and ``out=`` written in place.
:func:`host_result` is that last step. NumPy (or Python) input without ``out=`` gets the NumPy result itself: no
copy and no Warp start-up, so the host path costs nothing.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ._arrays import Call, read_out, wp_scalar

__all__ = ["host_result"]


def _device_array(value) -> bool:
    """Whether ``value`` is an array outside NumPy (``wp.array``, torch, CuPy, JAX, any DLPack producer)."""
    if isinstance(value, np.ndarray):
        return False
    return isinstance(value, wp.array) or hasattr(value, "__cuda_array_interface__") or hasattr(value, "__dlpack__")


def host_result(result: np.ndarray, like, *, out=None):
    """``result`` in the kind (and on the device) of ``like``, or written into ``out``.

    Args:
        result: the host result, any shape, a dtype Warp holds (float32/64, int8..64, uint8..64).
        like: the caller's primary argument. A device array (``wp.array``, torch, CuPy, JAX, DLPack) gives the
            same kind on its device (one upload); anything else (NumPy, Python data, a result object) gives NumPy.
        out: optional array to write into, of ``result``'s shape and dtype, on ``like``'s device (the host for
            host ``like``, unless ``out`` itself is a device array).
    Returns:
        ``out`` when given, else ``result`` itself (host ``like``) or a new array of ``like``'s kind.
    Raises:
        TypeError: ``out`` has another dtype, is a JAX array or is not native-endian.
        ValueError: ``out`` has another shape, is not contiguous and writable, or lies on another device.
    """
    result = np.ascontiguousarray(result)
    device_like = _device_array(like)
    if out is None and not device_like:
        return result
    if device_like:
        call = Call(None, {"like": (like, ())}, allow_int=("like",))
    else:
        # the launch device is out's (the host for NumPy out); result itself stands in for the host argument
        call = Call(read_out("out", out).device or "cpu", {"like": (result, ())}, allow_int=("like",))
    o = call.output((), dtype=result.dtype, out=out, batch=result.shape)
    if result.size:
        src = wp.array(result.reshape(o.dev.shape), dtype=wp_scalar(result.dtype), device="cpu")
        wp.copy(o.dev, src)
    return o.result()
