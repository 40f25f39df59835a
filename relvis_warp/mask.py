"""The parabolic mask of Fig. 14 / Fig. 20: the Eq. 47 surface rasterised around a vanishing point, and its use.

Fig. 20 overlays "the parabolic geometry of Fig. 14" on a superimposed frame, centred at the vanishing point,
and checks that corresponding features lie along its lines. The paper gives no formula for the image, so the
project defines it (docs/equations.md, "Fig. 14 / Fig. 20 mask"):

* Pixel (row r, column c), centre ``(u, v)`` in pixels (OpenCV: column, row, pixel centres at integers), scale
  ``(sx, sy)`` in pixels per unit: offset ``a = (c - u) / sx``, ``b = (r - v) / sy``.
* ``form="parabolic"`` (Fig. 14 right, the form Fig. 20 uses): ``(a, b)`` are parabolic coordinates of the
  Cartesian point ``x = a b``, ``y = (b^2 - a^2) / 2``. ``form="cartesian"`` (Fig. 14 left): ``x = a``, ``y = b``.
* The surface is :func:`relvis_warp.metric_surface` of ``[zeta e_zeta, x e_x, y e_y, z e_z]`` (Eq. 47; the
  determinant by default, ``-(S X Y Z)^6``).
* Normalisation: ``t = (|f| / |f_ref|)^(1/d)`` with ``f_ref`` the surface at x = y = 1 (same z, zeta, e) and d the
  quantity's degree in the point (24 for det, 6 for trace and Frobenius norm), then ``m = t / (1 + t)`` in
  [0, 1). The d-th root makes the value a length (degree 1), so the grey levels grow linearly with distance
  instead of as its 24th power; the fixed reference (not the image's maximum) makes the value at a given offset
  from the vanishing point independent of the image size and of where the vanishing point is, so masks of
  successive frames compare, and a threshold is a fixed level set of Eq. 47: ``m >= theta`` exactly where
  ``|f| >= (theta / (1 - theta))^d |f_ref|``.

With the determinant, the parabolic mask is zero on four lines through the vanishing point (a = 0, b = 0,
b = +-a: where x or y vanishes), the "geometric lines" along which Fig. 20's correspondences run, and is
symmetric under a -> -a, b -> -b and a <-> b (for sx = sy); z, zeta and e cancel in the ratio.

Both functions take ``device`` ("cpu", "cuda:0", a ``wp.Device`` or ``torch.device``, or None: the arguments'
device, else :func:`relvis_warp.default_device`) and ``out``, and return the kind of their first array argument
(``relvis_warp._arrays``).
"""

from __future__ import annotations

from functools import lru_cache, partial

import numpy as np
import warp as wp

from . import parallel
from ._arrays import Call, read_arg, to_numpy, wp_scalar
from ._validate import number_pair
from .kernels import mask as _k
from .metric import SURFACE_QUANTITIES

#: the mask forms of Fig. 14
FORMS = {"cartesian": _k.FORM_CARTESIAN, "parabolic": _k.FORM_PARABOLIC}
#: degree of each surface quantity in the point [S, X, Y, Z] (every entry of Eq. 47's product has degree 6)
QUANTITY_DEGREE = {"det": 24, "trace": 6, "frobenius": 6}
_OUT_DTYPES = {np.dtype(np.float32): np.float32, np.dtype(np.uint8): np.uint8}


def _finite_number(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name}: expected a real number, got {value!r}")
    v = float(value)
    if not np.isfinite(v):
        raise ValueError(f"{name}: must be finite, got {v}")
    return v


def _shape(shape) -> tuple[int, int]:
    try:
        h, w = (int(v) for v in shape)
        ok = (h, w) == tuple(shape) and h >= 0 and w >= 0
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"shape: expected two non-negative integers (H, W), got {shape!r}")
    return h, w


def _scale(scale, h: int, w: int) -> tuple[float, float]:
    if scale is None:
        s = max(min(h, w), 1) / 4.0
        return s, s
    v = number_pair("scale", scale, "a number or (sx, sy)")
    if not (np.all(np.isfinite(v)) and np.all(v > 0)):
        raise ValueError(f"scale: must be > 0 and finite, got {v.tolist()}")
    return float(v[0]), float(v[1])


#: (R^1 axis, second R^2 axis) of the six paths, Eq. 38-43, as in kernels.metric.path_matrix
_PATH_AXES = ((3, 1), (3, 2), (1, 3), (1, 2), (2, 1), (2, 3))


def _host_surface(p: np.ndarray, quantity: str) -> float:
    """Eq. 47's scalar at one point [S, X, Y, Z] in NumPy float64, the kernels' definition (kernels.metric).

    On the host, not a CPU launch: a CUDA-only Warp (no CPU compiler) must still build masks on the GPU.
    """
    mats = []
    for a, b in _PATH_AXES:
        m = np.zeros((4, 4))
        m[0, a] = m[1, a] = p[a]
        m[1, b] = p[b]
        m[2, 1:] = p[1:]
        m[3, 1:] = -p[1:]
        m[3, 0] = p[0]
        mats.append(m)
    if quantity == "det":
        return float(np.prod([np.linalg.det(m) for m in mats]))
    P = mats[0]
    for m in mats[1:]:
        P = P @ m
    if quantity == "trace":
        return float(np.trace(P))
    mx = np.abs(P).max()  # scaled like the kernel's Frobenius norm, so squares do not overflow
    return float(np.linalg.norm(P / mx) * mx) if mx > 0 and np.isfinite(mx) else float(mx)


@lru_cache(maxsize=64)
def _reference(quantity: str, zeta: float, z: float, e: tuple[float, ...]) -> float:
    """``|f_ref|^(1/d)``: the surface at x = y = 1, float64 on the host (cached)."""
    p = np.array([zeta * e[0], e[1], e[2], z * e[3]], dtype=np.float64)
    f = _host_surface(p, quantity)
    g = abs(f) ** (1.0 / QUANTITY_DEGREE[quantity])
    if not (np.isfinite(g) and g > 0):
        raise ValueError(f"z, zeta, e: the Eq. 47 surface ({quantity}) is {f} at the reference point x = y = 1 "
                         f"(S = zeta e_zeta = {p[0]}, Z = z e_z = {p[3]}, e = {list(e)}); the mask's normalisation "
                         f"needs it finite and non-zero (with det: zeta, z and every e non-zero)")
    return g


def parabolic_mask(shape, center, *, form: str = "parabolic", scale=None, quantity: str = "det", z=1.0, zeta=1.0,
                   e=(1.0, 1.0, 1.0, 1.0), invert: bool = False, threshold=None, dtype="float32", out=None,
                   device=None):
    """The Fig. 14 surface (Eq. 47) as an image mask of shape ``(H, W)`` centred at a vanishing point (Fig. 20).

    One launch, computed in float64 (see the module docstring for the definition):
    ``m = t / (1 + t)``, ``t = (|f(p)| / |f_ref|)^(1/d)``, p the Eq. 47 point of the pixel's (parabolic or
    Cartesian) coordinates around ``center``.

    Args:
        shape: ``(H, W)``.
        center: the vanishing point ``(u, v)`` in pixels (column, row; pixel centres at integers); may lie outside
            the image. Host data must be finite (``ValueError``); a device array ``(2,)`` is read in the kernel
            (no host sync; a non-finite centre gives NaN, or 0 in uint8).
        form: ``"parabolic"`` (default, Fig. 14 right and Fig. 20) or ``"cartesian"`` (Fig. 14 left).
        scale: pixels per unit of the offset, a number or ``(sx, sy)``, > 0; default ``min(H, W) / 4``.
        quantity: the scalar of Eq. 47's product, ``"det"`` (default), ``"trace"`` or ``"frobenius"``
            (:data:`relvis_warp.metric.SURFACE_QUANTITIES`).
        z, zeta: the fixed coordinates of the surface (zeta = c t in metres); e: ``[e_zeta, e_x, e_y, e_z]``.
            With det they cancel; they must give a finite non-zero surface at x = y = 1 (``ValueError``).
        invert: return ``1 - m`` (bright on the zero lines), applied before ``threshold``.
        threshold: None for the graded mask; a number in [0, 1] for a binary mask, 1 where the (inverted)
            float32 mask is ``>= threshold``, else 0 (NaN gives 0).
        dtype: ``"float32"`` (values in [0, 1]) or ``"uint8"`` (``floor(255 m32 + 1/2)`` of the float32 value
            ``m32``, so 0..255; binary masks are 0 / 255).
        out: optional ``(H, W)`` array of that dtype.
        device: the launch device (see the module docstring).

    Returns:
        ``(H, W)`` float32 or uint8, the kind of ``center`` when it is an array, else NumPy
        (Eq. 47, Fig. 14, Fig. 20; see docs/equations.md).

    Raises:
        ValueError: ``shape`` not two non-negative integers; an unknown ``form`` or ``quantity``; ``threshold``
            outside [0, 1]; ``scale`` not > 0 and finite or of the wrong shape; ``z``, ``zeta``, ``e`` or a host
            ``center`` not finite; ``e`` not ``(4,)`` or ``center`` not ``(2,)``; z, zeta and e giving a zero or
            non-finite surface at the reference point; ``center`` on another device than ``device``, an ``out`` of
            the wrong shape or not writable in place.
        TypeError: ``dtype`` not float32 or uint8; ``threshold``, ``z`` or ``zeta`` not a real number; ``center``,
            ``scale`` or ``e`` not float numbers; an ``out`` of another dtype.

    Examples:
        >>> import numpy as np
        >>> from relvis_warp import apply_mask, parabolic_mask
        >>> m = parabolic_mask((4, 6), (3.0, 2.0), device="cpu")
        >>> m.shape, m.dtype
        ((4, 6), dtype('float32'))
        >>> img = np.full((4, 6, 3), 200, np.uint8)
        >>> apply_mask(img, m, device="cpu").shape
        (4, 6, 3)
    """
    h, w = _shape(shape)
    if form not in FORMS:
        raise ValueError(f"form: expected one of {tuple(FORMS)}, got {form!r}")
    if quantity not in SURFACE_QUANTITIES:
        raise ValueError(f"quantity: expected one of {tuple(SURFACE_QUANTITIES)}, got {quantity!r}")
    try:
        odt = np.dtype(dtype)
    except TypeError:
        odt = None
    if odt not in _OUT_DTYPES:
        raise TypeError(f"dtype: expected float32 or uint8, got {dtype!r}")
    if threshold is not None:
        thr = _finite_number("threshold", threshold)
        if not 0.0 <= thr <= 1.0:
            raise ValueError(f"threshold: expected None or a number in [0, 1], got {thr}")
    else:
        thr = -1.0
    sx, sy = _scale(scale, h, w)
    zf = _finite_number("z", z)
    zetaf = _finite_number("zeta", zeta)
    ea = read_arg("e", e)
    if ea.shape != (4,):
        raise ValueError(f"e: expected shape (4,), got {ea.shape}")
    ev = np.asarray(to_numpy(e) if ea.host is None else ea.host, dtype=np.float64)
    if not np.all(np.isfinite(ev)):
        raise ValueError(f"e: must be finite, got {ev.tolist()}")
    g_ref = _reference(quantity, zetaf, zf, tuple(float(x) for x in ev))

    call = Call(device, {"center": (center, (2,))})
    ca = call.args["center"]
    if ca.batch != ():
        raise ValueError(f"center: expected shape (2,), got {ca.shape}")
    if ca.host is not None and not np.all(np.isfinite(ca.host)):
        raise ValueError(f"center: must be finite, got {np.asarray(ca.host).tolist()}")
    res = call.output((), dtype=odt, out=out, batch=(h, w))
    if h * w:
        kern = _k.KERNELS[wp_scalar(call.dtype)].mask[wp_scalar(odt)]
        F = wp.float64
        args = [call.view("center"), F(1.0 / sx), F(1.0 / sy), FORMS[form], SURFACE_QUANTITIES[quantity],
                F(1.0 / QUANTITY_DEGREE[quantity]), F(zetaf), F(zf), wp.vec4d(*ev.tolist()), F(g_ref),
                int(bool(invert)), F(thr)]
        if call.device.is_cpu:
            # bands of rows side by side; each pixel's value depends on its (row, column) only
            _run_row_bands(kern, h, w, lambda r0, r1: [*args, r0, res.dev, w], call.device)
        else:
            wp.launch(kern, dim=(h, w), device=call.device, inputs=[*args, 0, res.dev, 1])
    return res.result()


def apply_mask(image, mask, *, out=None, device=None):
    """Multiply a uint8 image by a mask, per pixel and channel: the masked view of Fig. 20.

    * uint8 mask (0..255): ``round(image * mask / 255)``, exact in integers as ``(image * mask + 127) // 255``
      (255 is odd, so no product is halfway between two integers); 255 keeps the pixel, 0 blanks it.
    * float32 / float64 mask: ``floor(image * m + 1/2)`` (round half up) with m clipped to [0, 1] and NaN as 0.

    Args:
        image: ``(H, W)`` or ``(H, W, C)`` uint8 (any channel count and order).
        mask: ``(H, W)`` uint8, float32 or float64 (e.g. :func:`parabolic_mask`), applied to every channel.
        out: optional uint8 buffer of the image's shape.
        device: the launch device (see the module docstring).

    Returns:
        uint8, the shape of ``image``, the kind of ``image``.

    Raises:
        TypeError: ``image`` not uint8, ``mask`` not uint8, float32 or float64; an ``out`` of another dtype.
        ValueError: ``image`` not 2-D or 3-D, ``mask`` not the image's ``(H, W)``; arguments on different devices
            (or not on ``device``), an ``out`` of the wrong shape or not writable in place.
    """
    ia = read_arg("image", image, allow_int=True)
    if ia.dtype != np.uint8:
        raise TypeError(f"image: expected uint8, got {ia.dtype}")
    if len(ia.shape) not in (2, 3):
        raise ValueError(f"image: expected shape (H, W) or (H, W, C), got {ia.shape}")
    ma = read_arg("mask", mask, allow_int=True)
    if ma.dtype not in (np.dtype(np.uint8), np.dtype(np.float32), np.dtype(np.float64)):
        raise TypeError(f"mask: expected uint8, float32 or float64, got {ma.dtype}")
    if ma.shape != ia.shape[:2]:
        raise ValueError(f"mask: expected shape {ia.shape[:2]} (the image's H, W), got {ma.shape}")
    inner = (None,) if len(ia.shape) == 3 else ()
    call = Call(device, {"image": (image, inner), "mask": (mask, ())}, allow_int=("image", "mask"),
                dtype=ma.dtype if ma.dtype.kind == "f" else None)
    res = call.output(ia.shape[2:], dtype=np.uint8, out=out)
    h, w = ia.shape[:2]
    c = ia.shape[2] if len(ia.shape) == 3 else 1
    if h * w * c:
        img = _as3d(call.args["image"].dev, c)
        o = _as3d(res.dev, c)
        m = call.args["mask"].dev
        kern = _k.KERNELS[m.dtype].apply_mask
        if call.device.is_cpu:
            # bands of rows side by side: each band's image, mask and output rows (views, no copies)
            _run_row_bands(kern, h, w * c,
                           lambda r0, r1: [_rows(img, r0, r1), _rows(m, r0, r1), _rows(o, r0, r1), w], call.device)
        else:
            wp.launch(kern, dim=(h, w), inputs=[img, m, o, 1], device=call.device)
    return res.result()


#: fewest values (pixels times channels) a CPU band gets: a band launch costs tens of microseconds
CPU_BAND_VALUES = 1 << 15


def _rows(a: wp.array, r0: int, r1: int) -> wp.array:
    """Rows ``[r0, r1)`` of a 2-D or 3-D array (a view)."""
    v = wp.array(ptr=a.ptr + r0 * a.strides[0], dtype=a.dtype, shape=(r1 - r0, *a.shape[1:]), strides=a.strides,
                 device=a.device, copy=False)
    v._ref = a
    return v


def _run_row_bands(kernel, h: int, row_values: int, inputs, device) -> None:
    """Launch a CPU row kernel (one thread a row) over ``h`` rows as bands side by side on the package's thread
    pool; ``inputs(r0, r1)`` gives the launch arguments of rows ``[r0, r1)``."""
    parts = min(parallel.cpu_threads(), max(1, h * row_values // CPU_BAND_VALUES))
    cuts = parallel.bands(h, parts)
    if len(cuts) > 1:
        parallel.ensure_loaded(kernel, device)
    parallel.run([partial(wp.launch, kernel, dim=(r1 - r0, 1), inputs=inputs(r0, r1), device=device)
                  for r0, r1 in cuts])


def _as3d(a, c: int):
    """A 3-D (H, W, C) view of a scalar-typed (H, W) or (H, W, C) wp.array."""
    if a.ndim == 3:
        return a
    v = wp.array(ptr=a.ptr, dtype=a.dtype, shape=(a.shape[0], a.shape[1], 1),
                 strides=(a.strides[0], a.strides[1], wp.types.type_size_in_bytes(a.dtype)), device=a.device,
                 copy=False)
    v._ref = a
    return v


__all__ = ["FORMS", "QUANTITY_DEGREE", "parabolic_mask", "apply_mask"]
