"""YUV to BGR/RGB colour conversion on the device: :func:`nv12_to_bgr` (NV12 planes -> packed 8-bit BGR or RGB).

The kernel (``relvis_warp.kernels.color``) computes in exact integer arithmetic, so the result is identical on the
CPU and on CUDA: the BT.601 or BT.709 matrix (``KR_KB``), limited (Y 16-235, chroma 16-240) or full range, with
coefficients quantised to 16 fractional bits (< 0.005 levels from the exact matrix), rounded to nearest (half up)
and saturated to 0-255. Chroma is the sample of the 2x2 block (``chroma="nearest"``, what FFmpeg's unscaled yuv2rgb
path does and so what OpenCV's FFmpeg backend gives for same-size decoding) or bilinear with the MPEG-2/H.264 "left"
siting (``chroma="bilinear"``). The planes may be larger than the frame (a decoder surface with padding, each plane
with its own pitch): only the ``width x height`` display area is read.

:func:`coefficients` gives the quantised matrix (for references and tests).
"""

from __future__ import annotations

from functools import partial
from types import SimpleNamespace

import numpy as np
import warp as wp

from . import parallel
from ._arrays import get_device, read_arg, resolve_device
from .kernels import color as _k

__all__ = [
    "CHROMA", "CPU_BAND_PIXELS", "KR_KB", "MATRICES", "ORDERS", "ROTATIONS", "Nv12Params", "coefficients",
    "exact_coefficients", "launch_nv12", "matrix_name", "nv12_to_bgr",
]

KR_KB = {"bt601": (0.299, 0.114), "bt709": (0.2126, 0.0722)}
"""The luma weights (Kr, Kb) of each matrix (ITU-R BT.601 and BT.709); Kg = 1 - Kr - Kb."""

MATRICES = tuple(KR_KB)
ORDERS = ("bgr", "rgb")
CHROMA = ("nearest", "bilinear")
ROTATIONS = {0: _k.ROT_NONE, 90: _k.ROT_CW90, 180: _k.ROT_180, 270: _k.ROT_CCW90}
"""Clockwise rotations in degrees (OpenCV's convention for a container's rotation tag: 90 -> ``ROTATE_90_CLOCKWISE``,
270 -> ``ROTATE_90_COUNTERCLOCKWISE``) and the kernel's codes."""
#: fewest output pixels a CPU band converts: a band launch costs tens of microseconds
CPU_BAND_PIXELS = 1 << 14


def matrix_name(matrix) -> str:
    """The canonical name of a colour matrix.

    Args:
        matrix: a matrix name: ``"bt601"``, ``"bt709"`` (case, dots and hyphens ignored: ``"BT.709"``, ``"bt-601"``).

    Returns:
        ``"bt601"`` or ``"bt709"``.

    Raises:
        ValueError: an unknown matrix (the message names the choices).
    """
    if not isinstance(matrix, str) or matrix.lower().replace(".", "").replace("-", "") not in KR_KB:
        raise ValueError(f"matrix: expected one of {MATRICES}, got {matrix!r}")
    return matrix.lower().replace(".", "").replace("-", "")


def _flag(value, name: str) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name}: expected True or False, got {value!r}")
    return bool(value)


def exact_coefficients(matrix: str = "bt709", full_range: bool = False) -> dict:
    """The exact (float64) conversion, a host summary.

    ``R = a (Y - y0) + crv V'``, ``G = a (Y - y0) - cgu U' - cgv V'``, ``B = a (Y - y0) + cbu U'``, ``U' = U - 128``.

    Args:
        matrix: ``"bt601"`` or ``"bt709"`` (see :func:`matrix_name`).
        full_range: True for full-range (0-255) YUV, else limited (16-235/240).

    Returns:
        ``{"y0": int, "a", "crv", "cgu", "cgv", "cbu": float}``.

    Raises:
        ValueError: an unknown matrix.
        TypeError: ``full_range`` not a bool.
    """
    kr, kb = KR_KB[matrix_name(matrix)]
    kg = 1.0 - kr - kb
    a, s, y0 = (1.0, 1.0, 0) if _flag(full_range, "full_range") else (255.0 / 219.0, 255.0 / 224.0, 16)
    return {"y0": y0, "a": a, "crv": s * 2.0 * (1.0 - kr), "cgu": s * 2.0 * kb * (1.0 - kb) / kg,
            "cgv": s * 2.0 * kr * (1.0 - kr) / kg, "cbu": s * 2.0 * (1.0 - kb)}


def coefficients(matrix: str = "bt709", full_range: bool = False) -> dict:
    """The kernel's integer matrix: the :func:`exact_coefficients` times 2^16, rounded (``y0`` unchanged).

    Args:
        matrix: ``"bt601"`` or ``"bt709"`` (see :func:`matrix_name`).
        full_range: True for full-range (0-255) YUV, else limited (16-235/240).

    Returns:
        ``{"y0", "a", "crv", "cgu", "cgv", "cbu"}``, Python ints.

    Raises:
        ValueError: an unknown matrix.
        TypeError: ``full_range`` not a bool.

    Examples:
        >>> from relvis_warp.color import coefficients, matrix_name
        >>> matrix_name("BT.709")
        'bt709'
        >>> sorted(coefficients("bt601"))
        ['a', 'cbu', 'cgu', 'cgv', 'crv', 'y0']
    """
    e = exact_coefficients(matrix, full_range)
    scale = float(1 << _k.FRACTION_BITS)
    return {"y0": e["y0"], **{k: int(round(e[k] * scale)) for k in ("a", "crv", "cgu", "cgv", "cbu")}}


# ----------------------------------------------------------------------------------------------------------------
# plane arguments


def _cai_view(name: str, value, device) -> wp.array:
    """A ``__cuda_array_interface__`` object (e.g. PyNvVideoCodec's plane views) as a strided uint8 wp.array."""
    cai = value.__cuda_array_interface__
    if np.dtype(cai["typestr"]) != np.uint8:
        raise TypeError(f"{name}: expected uint8 data, got typestr {cai['typestr']!r}")
    shape = tuple(int(s) for s in cai["shape"])
    strides = cai.get("strides")
    if strides is None:
        strides = tuple(int(np.prod(shape[i + 1:])) for i in range(len(shape)))
    dev = get_device(device if device is not None else "cuda")
    if not dev.is_cuda:
        raise ValueError(f"{name}: CUDA array interface data is device memory; device={str(dev)!r} is not CUDA")
    v = wp.array(ptr=int(cai["data"][0]), dtype=wp.uint8, shape=shape, strides=tuple(int(s) for s in strides),
                 device=dev, copy=False)
    v._ref = value  # keep the producer alive
    return v


def _plane(name: str, value, device) -> tuple[wp.array | np.ndarray, str | None, str]:
    """``(data, device_or_None, kind)``: a strided wp.array for device data, a NumPy array for host data."""
    if isinstance(value, np.ndarray):
        return value, None, "numpy"
    if not isinstance(value, wp.array) and hasattr(value, "__cuda_array_interface__") \
            and not hasattr(value, "__dlpack__"):
        v = _cai_view(name, value, device)
        return v, str(v.device), "cai"
    a = read_arg(name, value, (), allow_int=True)
    if a.dev is None:
        return np.asarray(a.host), None, "numpy"
    return a.dev, a.device, a.kind


def _shape2d(name: str, a, pairs: bool) -> tuple[int, int]:
    """Check a plane's rank and dtype; ``(rows, bytes per row)``."""
    dt = np.dtype(a.dtype) if isinstance(a, np.ndarray) else np.dtype(wp.dtype_to_numpy(a.dtype))
    if dt != np.uint8:
        raise TypeError(f"{name}: expected a uint8 plane, got dtype {dt}")
    shape = tuple(a.shape)
    if len(shape) == 3 and shape[2] == (2 if pairs else 1):
        return shape[0], shape[1] * shape[2]
    if len(shape) != 2:
        want = "(rows, 2 * chroma columns) or (rows, chroma columns, 2)" if pairs else "(rows, columns)"
        raise ValueError(f"{name}: expected a {want} plane, got shape {shape}")
    return shape


def _as_2d(a, rows: int, cols: int, device) -> wp.array:
    """The plane as a 2-D uint8 wp.array of ``rows x cols`` bytes on ``device`` (a view where possible)."""
    if isinstance(a, np.ndarray):
        if a.ndim == 3:
            a = a.reshape(a.shape[0], -1) if a.flags.c_contiguous else np.ascontiguousarray(a).reshape(rows, cols)
        if device.is_cpu and a.strides[1] == 1 and a.strides[0] >= cols and a.flags.aligned:
            v = wp.array(ptr=a.ctypes.data, dtype=wp.uint8, shape=(rows, cols), strides=(a.strides[0], 1),
                         device=device, copy=False)
            v._ref = a
            return v
        return wp.array(np.ascontiguousarray(a), dtype=wp.uint8, device=device)
    if a.ndim == 2:
        return a
    s0, s1, s2 = a.strides
    if s1 != a.shape[2] * s2:
        raise ValueError(f"the interleaved chroma plane must hold its U, V bytes side by side (strides {a.strides})")
    v = wp.array(ptr=a.ptr, dtype=wp.uint8, shape=(rows, cols), strides=(s0, s2), device=a.device, copy=False)
    v._ref = a
    return v


def _check_size(value, name: str) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name}: expected a positive integer, got {value!r}")
    if int(value) < 1:
        raise ValueError(f"{name}: expected a positive integer, got {value}")
    return int(value)


class Nv12Params:
    """Validated launch parameters of one conversion setup (matrix, range, order, chroma, rotation, size).

    Args:
        width: the display width in pixels (a positive int).
        height: the display height in pixels (a positive int).
        matrix, full_range, order, chroma, rotate: as :func:`nv12_to_bgr`.
        cw: chroma pairs per row to read (default ``ceil(width / 2)``).

    Raises:
        TypeError: a non-integer size, ``full_range`` not a bool.
        ValueError: a size < 1, an unknown matrix, order, chroma or rotation.

    Examples:
        >>> from relvis_warp.color import Nv12Params
        >>> p = Nv12Params(4, 2, matrix="bt601", order="rgb")
        >>> p.width, p.height, p.cw
        (4, 2, 2)
    """

    __slots__ = ("width", "height", "cw", "ch", "args", "out_shape", "matrix", "full_range", "order", "chroma",
                 "rotate")

    def __init__(self, width, height, *, matrix="bt709", full_range=False, order="bgr", chroma="nearest",
                 rotate=0, cw=None):
        self.width, self.height = _check_size(width, "width"), _check_size(height, "height")
        self.matrix = matrix_name(matrix)
        self.full_range = _flag(full_range, "full_range")
        if order not in ORDERS:
            raise ValueError(f"order: expected one of {ORDERS}, got {order!r}")
        if chroma not in CHROMA:
            raise ValueError(f"chroma: expected one of {CHROMA}, got {chroma!r}")
        if isinstance(rotate, (bool, np.bool_)) or rotate not in ROTATIONS:
            raise ValueError(f"rotate: expected one of {tuple(ROTATIONS)} (degrees clockwise), got {rotate!r}")
        self.order, self.chroma, self.rotate = order, chroma, int(rotate)
        self.ch = (self.height + 1) // 2
        self.cw = (self.width + 1) // 2 if cw is None else int(cw)
        k = coefficients(self.matrix, self.full_range)
        self.args = [k["y0"], k["a"], k["crv"], k["cgu"], k["cgv"], k["cbu"], int(chroma == "bilinear"),
                     int(order == "rgb"), ROTATIONS[self.rotate]]
        quarter = self.rotate in (90, 270)
        self.out_shape = (self.width, self.height, 3) if quarter else (self.height, self.width, 3)


def launch_nv12(y: wp.array, uv: wp.array, p: Nv12Params, out: wp.array, device, stream=None) -> None:
    """Launch the conversion, without validation (the allocation-free step of a decoder loop).

    Args:
        y: the luma plane, a 2-D uint8 ``wp.array`` on ``device`` (any row pitch).
        uv: the interleaved chroma plane, a 2-D uint8 ``wp.array`` on ``device``.
        p: the conversion's :class:`Nv12Params`.
        out: ``p.out_shape`` uint8 ``wp.array`` on ``device``, written.
        device: the launch device (a ``wp.Device``).
        stream: the CUDA stream to launch on (default: the device's current stream; ignored on the CPU).

    Returns:
        None.

    Raises:
        Nothing beyond Warp's launch errors (the arguments are not checked).
    """
    oh, ow = p.out_shape[0], p.out_shape[1]
    args = [y, uv, p.width, p.height, p.cw, p.ch, *p.args]
    kernel = _k.KERNELS[()].nv12_to_bgr
    if not device.is_cpu:
        wp.launch(kernel, dim=(oh, ow), inputs=[*args, 0, out, 1], device=device, stream=stream)
        return
    # bands of output rows side by side on the package's thread pool (integer arithmetic: any split, same bytes)
    parts = min(parallel.cpu_threads(), max(1, oh * ow // CPU_BAND_PIXELS))
    cuts = parallel.bands(oh, parts)
    if len(cuts) > 1:
        parallel.ensure_loaded(kernel, device)
    parallel.run([partial(wp.launch, kernel, dim=(r1 - r0, 1), inputs=[*args, r0, out, ow], device=device)
                  for r0, r1 in cuts])


def nv12_to_bgr(y, uv, width: int, height: int, *, matrix: str = "bt709", full_range: bool = False,
                order: str = "bgr", chroma: str = "nearest", rotate: int = 0, out=None, device=None):
    """Convert NV12 planes to a packed ``(height, width, 3)`` uint8 BGR (or RGB) image.

    Args:
        y: the luma plane, 2-D uint8 ``(rows >= height, columns >= width)`` (or ``(rows, columns, 1)``), any row
            pitch (a strided view of a padded surface is read in place on the device).
        uv: the interleaved chroma plane, 2-D uint8 ``(rows >= ceil(height / 2), bytes >= 2 * (width // 2))`` of
            ``U, V`` pairs (or ``(rows, pairs, 2)``), its own pitch. With fewer than ``ceil(width / 2)`` pairs
            (an odd width whose last pair is cut) the last column uses the last pair.
        width, height: the display size to convert (the planes may be larger: the rest is not read).
        matrix: ``"bt601"`` or ``"bt709"``; full_range: True for full-range (0-255) YUV, else limited (16-235/240).
        order: ``"bgr"`` (OpenCV's) or ``"rgb"``.
        chroma: ``"nearest"`` (the 2x2 block's sample) or ``"bilinear"`` (MPEG-2 "left" siting).
        rotate: 0, 90, 180 or 270 degrees clockwise (the output is then ``(width, height, 3)`` for 90 and 270).
        out: optional output, uint8 of the output shape on the launch device (C-contiguous). Never allocated
            when given.
        device: the launch device; default: the planes' device (device data), else ``default_device()``.

    Returns:
        ``out`` or a new array: NumPy for NumPy planes (a host copy when the launch was on CUDA), else a ``wp.array``
        on the device. Nothing synchronises the host for device planes (the launch is on the device's current
        stream).

    Raises:
        TypeError / ValueError: a plane of another dtype or rank, too small for the display size, planes (or
        ``out``) on different devices, an unknown matrix, order, chroma or rotation.

    Examples:
        >>> import numpy as np
        >>> from relvis_warp.color import nv12_to_bgr
        >>> y = np.full((2, 4), 128, np.uint8)
        >>> uv = np.full((1, 4), 128, np.uint8)
        >>> bgr = nv12_to_bgr(y, uv, 4, 2, device="cpu")
        >>> bgr.shape, bgr.dtype
        ((2, 4, 3), dtype('uint8'))
        >>> bgr[0, 0].tolist()
        [130, 130, 130]
    """
    p = Nv12Params(width, height, matrix=matrix, full_range=full_range, order=order, chroma=chroma, rotate=rotate)
    ya, ydev, ykind = _plane("y", y, device)
    ua, udev, _ = _plane("uv", uv, device)
    yr, yc = _shape2d("y", ya, pairs=False)
    ur, uc = _shape2d("uv", ua, pairs=True)
    if yr < p.height or yc < p.width:
        raise ValueError(f"y: a {yr}x{yc} plane is smaller than the {p.height}x{p.width} display frame")
    if ur < p.ch or uc < 2 * max(1, p.width // 2):
        raise ValueError(f"uv: a {ur}x{uc}-byte plane is smaller than the chroma of a {p.height}x{p.width} frame "
                         f"(needs {p.ch} rows of {2 * p.cw} bytes)")
    p.cw = min(p.cw, uc // 2)

    dev = resolve_device(device, [SimpleNamespace(name="y", device=ydev), SimpleNamespace(name="uv", device=udev)])
    yv = _as_2d(ya, yr, yc, dev)
    uvv = _as_2d(ua, ur, uc, dev)

    host_out = None
    if out is None:
        res = wp.empty(p.out_shape, dtype=wp.uint8, device=dev)
    elif isinstance(out, np.ndarray):
        if out.shape != p.out_shape or out.dtype != np.uint8:
            raise ValueError(f"out: expected a {p.out_shape} uint8 array, got {out.shape} {out.dtype}")
        if not (out.flags.c_contiguous and out.flags.writeable):
            raise ValueError("out: must be a writeable C-contiguous array")
        if dev.is_cpu:
            res = wp.array(ptr=out.ctypes.data, dtype=wp.uint8, shape=p.out_shape, device=dev, copy=False)
        else:
            res, host_out = wp.empty(p.out_shape, dtype=wp.uint8, device=dev), out
    else:
        o, odev, _ = _plane("out", out, device)
        if isinstance(o, np.ndarray):
            raise TypeError(f"out: expected a NumPy array or a device array, got {type(out).__name__}")
        if tuple(o.shape) != p.out_shape or np.dtype(wp.dtype_to_numpy(o.dtype)) != np.uint8:
            raise ValueError(f"out: expected a {p.out_shape} uint8 array, got {tuple(o.shape)} "
                             f"{np.dtype(wp.dtype_to_numpy(o.dtype))}")
        if odev != str(dev):
            raise ValueError(f"out: is on {odev}, the planes on {dev}")
        if not o.is_contiguous:
            raise ValueError("out: must be contiguous")
        res = o
    launch_nv12(yv, uvv, p, res, dev)
    if host_out is not None:
        host_out[...] = res.numpy()
        return host_out
    if out is not None:
        return out
    if ykind == "numpy":
        return res.numpy()
    return res
