"""The Fig. 14 / Fig. 20 mask (the surface of Eq. 47 rasterised around a vanishing point) and its application.

Per pixel (row r, column c) of an H x W image, with the vanishing point (u, v) in pixels (OpenCV convention,
pixel centres at integers) and the scale (sx, sy) in pixels per unit:

    a = (c - u) / sx,  b = (r - v) / sy                         pixel offset, image axes (b grows downwards)
    cartesian:  (x, y) = (a, b)
    parabolic:  (x, y) = (a b, (b - a)(b + a) / 2)              (a, b) read as parabolic coordinates
    p = [zeta e_zeta, x e_x, y e_y, z e_z]                      the point of Eq. 47 (kernels.metric)
    f = surface_value(p, quantity)                              Eq. 47's scalar (det by default)
    t = (|f| / |f_ref|)^(1/d)                                   d = degree of the quantity in p (24 det, 6 else)
    m = t / (1 + t)                                             in [0, 1), 1/2 where |f| = |f_ref|

``f_ref`` is the surface at x = y = 1 with the same z, zeta, e (computed once by the caller and passed as
``g_ref = |f_ref|^(1/d)``). Because f is homogeneous of degree d in p, ``|f(p)|^(1/d) = |p|_inf |f(p/|p|_inf)|^(1/d)``:
the kernel evaluates the surface at the point scaled to max-norm 1, so no power of large or small coordinates
overflows or underflows. Everything is computed in float64, whatever the output type; the output is
``float32(m)`` or ``uint8 = floor(255 float32(m) + 1/2)``, optionally inverted (1 - m) and thresholded first.

The module-level ``wp.func`` helpers are float64 throughout: one definition serves every key of ``KERNELS``.

Row kernels: thread (r, cc) handles columns [cc chunk, (cc + 1) chunk) of row r (a whole row on the CPU, where
``relvis_warp.mask`` launches bands of rows side by side: the mask kernel's rows start at ``row0``).
"""


from types import SimpleNamespace

import warp as wp

from .metric import KERNELS as _METRIC
from .registry import KernelTable

#: codes of the mask forms (relvis_warp.mask.FORMS)
FORM_CARTESIAN = 0
FORM_PARABOLIC = 1
#: the Warp scalar types of the masks ``apply_mask`` takes (KERNELS' keys)
MASK_TYPES = (wp.uint8, wp.float32, wp.float64)

_SURFACE_VALUE = _METRIC[wp.float64].surface_value
_ZERO = wp.float64(0.0)
_HALF = wp.float64(0.5)
_ONE = wp.float64(1.0)
_NAN = wp.float64(float("nan"))


@wp.func
def mask_value(r: int, c: int, u: wp.float64, v: wp.float64, isx: wp.float64, isy: wp.float64, form: int,
               quantity: int, inv_degree: wp.float64, zeta: wp.float64, z: wp.float64, e: wp.vec4d,
               g_ref: wp.float64) -> wp.float64:
    """The graded mask m in [0, 1) at pixel (r, c) (see the module docstring); NaN for a non-finite centre."""
    a = (wp.float64(c) - u) * isx
    b = (wp.float64(r) - v) * isy
    x = a
    y = b
    if form == FORM_PARABOLIC:
        x = a * b
        # (b - a)(b + a), not b b - a a: CUDA (nvcc's default --fmad=true) contracts the latter into
        # fma(b, b, -(a a)), which leaves a a's rounding error where |b| = |a|, so the zero lines b = +-a of det came
        # out ~1e-4 instead of 0. Here no product feeds an addition (nothing to fuse, on any backend or fusion
        # setting) and one factor is exactly 0 on those lines; it is also the more accurate form near them.
        y = (b - a) * (b + a) * _HALF
    p = wp.vec4d(zeta * e[0], x * e[1], y * e[2], z * e[3])
    n = wp.max(wp.max(wp.abs(p[0]), wp.abs(p[1])), wp.max(wp.abs(p[2]), wp.abs(p[3])))
    if not wp.isfinite(n):
        return _NAN
    if n == _ZERO:
        return _ZERO
    f = _SURFACE_VALUE(p / n, quantity)
    t = n * wp.pow(wp.abs(f), inv_degree) / g_ref
    return t / (_ONE + t)


@wp.func
def finish(m: wp.float64, invert: int, threshold: wp.float64) -> wp.float32:
    """float32 output value: optionally 1 - m, then, with threshold >= 0, 1 where m >= threshold else 0."""
    if invert != 0:
        m = _ONE - m
    mf = wp.float32(m)
    if threshold >= _ZERO:
        if wp.float64(mf) >= threshold:
            return wp.float32(1.0)
        return wp.float32(0.0)
    return mf


@wp.func
def to_u8(mf: wp.float32) -> wp.uint8:
    """round(255 mf), ties up; NaN gives 0 (mf is in [0, 1] or NaN)."""
    # 255 mf is exact in float64 (8 + 24 significant bits), so a fused multiply-add gives the same result
    if not wp.isfinite(mf):
        return wp.uint8(0)
    return wp.uint8(wp.floor(wp.float64(255.0) * wp.float64(mf) + _HALF))


@wp.func
def scale_by_u8(a: wp.uint8, m: wp.uint8) -> wp.uint8:
    """round(a m / 255) exactly in integers; 255 is odd, so a m / 255 is never halfway between two integers."""
    return wp.uint8((wp.int32(a) * wp.int32(m) + 127) // 255)


@wp.func
def scale_by_float(a: wp.uint8, m: wp.float64) -> wp.uint8:
    """round(a m), ties up, with m clipped to [0, 1] and NaN taken as 0 (float32 masks are widened exactly)."""
    w = m
    if not (w > _ZERO):  # NaN and negatives
        w = _ZERO
    if w > _ONE:
        w = _ONE
    return wp.uint8(wp.floor(wp.float64(a) * w + _HALF))


def _build(T):
    """The kernels of Warp scalar type ``T``: ``apply_mask`` for a mask of type T (uint8, float32 or float64) and, for
    a float T, ``mask[OT]``: the mask of a centre of type T with output type OT (float32 or uint8)."""
    sfx = T.__name__
    if T == wp.uint8:

        @wp.kernel(enable_backward=False, name=f"_apply_mask_{sfx}")
        def _apply_u8(image: wp.array3d(dtype=wp.uint8), mask: wp.array2d(dtype=T),
                      out: wp.array3d(dtype=wp.uint8), chunk: int):
            r, cc = wp.tid()
            c0 = cc * chunk
            for c in range(c0, wp.min(c0 + chunk, out.shape[1])):
                mv = mask[r, c]
                for ch in range(out.shape[2]):
                    out[r, c, ch] = scale_by_u8(image[r, c, ch], mv)

        return SimpleNamespace(apply_mask=_apply_u8)

    v2 = wp.types.vector(2, T)

    @wp.kernel(enable_backward=False, name=f"_apply_mask_{sfx}")
    def _apply_float(image: wp.array3d(dtype=wp.uint8), mask: wp.array2d(dtype=T), out: wp.array3d(dtype=wp.uint8),
                     chunk: int):
        r, cc = wp.tid()
        c0 = cc * chunk
        for c in range(c0, wp.min(c0 + chunk, out.shape[1])):
            mv = wp.float64(mask[r, c])
            for ch in range(out.shape[2]):
                out[r, c, ch] = scale_by_float(image[r, c, ch], mv)

    def make(OT, u8: int):
        # one body for both output types: the float mask, or its 8-bit rounding
        @wp.kernel(enable_backward=False, name=f"_mask_{OT.__name__}_{sfx}")
        def _mask(center: wp.array4d(dtype=v2), isx: wp.float64, isy: wp.float64, form: int, quantity: int,
                  inv_degree: wp.float64, zeta: wp.float64, z: wp.float64, e: wp.vec4d, g_ref: wp.float64,
                  invert: int, threshold: wp.float64, row0: int, out: wp.array2d(dtype=OT), chunk: int):
            rr, cc = wp.tid()
            r = rr + row0  # the image row: a CPU band launches rows [row0, row0 + its rows)
            ctr = center[0, 0, 0, 0]
            u = wp.float64(ctr[0])
            v = wp.float64(ctr[1])
            c0 = cc * chunk
            for c in range(c0, wp.min(c0 + chunk, out.shape[1])):
                m = finish(mask_value(r, c, u, v, isx, isy, form, quantity, inv_degree, zeta, z, e, g_ref), invert,
                           threshold)
                if wp.static(u8 != 0):
                    out[r, c] = to_u8(m)
                else:
                    out[r, c] = m

        return _mask

    return SimpleNamespace(apply_mask=_apply_float, mask={wp.float32: make(wp.float32, 0), wp.uint8: make(wp.uint8, 1)})


#: kernels by Warp scalar type, declared at import: the mask types (uint8 has ``apply_mask`` only)
KERNELS = KernelTable(_build, keys=MASK_TYPES)

__all__ = [
    "FORM_CARTESIAN", "FORM_PARABOLIC", "MASK_TYPES", "KERNELS", "mask_value", "finish", "to_u8", "scale_by_u8",
    "scale_by_float",
]
