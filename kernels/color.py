"""NV12 (8-bit YUV 4:2:0, interleaved chroma) to packed 8-bit BGR / RGB, in exact integer arithmetic.

Planes: ``y`` is a 2-D uint8 array (rows >= the display height, columns >= the display width, any row pitch: a
``wp.array`` with strides ``(pitch, 1)``); ``uv`` a 2-D uint8 array of interleaved ``U, V`` bytes (chroma row
``i`` holds the pairs ``uv[i, 2 j], uv[i, 2 j + 1]``, its own pitch). A decoder surface may be taller or wider than
the visible frame: the kernel reads only the display ``width x height`` (and the chroma samples covering it).

Per output pixel (source row ``sy``, column ``sx`` after the optional rotation), with ``U8``, ``V8`` the chroma at
that pixel in units of 1/8 (see below) and the matrix coefficients quantised to 16 fractional bits::

    acc_R = cy * 8 (Y - y0) + crv (V8 - 1024)
    acc_G = cy * 8 (Y - y0) - cgu (U8 - 1024) - cgv (V8 - 1024)
    acc_B = cy * 8 (Y - y0) + cbu (U8 - 1024)
    out   = clamp(floor((acc + 2^18) / 2^19), 0, 255)          round half up, saturate

``cy = round(65536 a)``, ``crv = round(65536 s 2 (1 - Kr))``, ``cgu = round(65536 s 2 Kb (1 - Kb) / Kg)``,
``cgv = round(65536 s 2 Kr (1 - Kr) / Kg)``, ``cbu = round(65536 s 2 (1 - Kb))`` with ``Kg = 1 - Kr - Kb`` and, for
limited range, ``a = 255 / 219``, ``s = 255 / 224``, ``y0 = 16`` (full range: ``a = s = 1``, ``y0 = 0``). The
products and sums are exact in int32 (|acc| < 2^29), so the result is the same on every device and equals
``floor(x + 1/2)`` of the float64 value of the quantised matrix; the quantisation moves a value by less than 0.005
levels against the exact matrix. The coefficients are computed by ``relvis_warp.color``.

Chroma (``bilinear = 0``): the sample of the pixel's 2x2 block, ``U8 = 8 U[sy / 2, sx / 2]`` (what FFmpeg's
unscaled yuv2rgb path, used by OpenCV for same-size decoding, does). ``bilinear = 1``: MPEG-2 / H.264 "left" siting
(chroma co-sited with the even luma columns, centred between luma rows ``2 i`` and ``2 i + 1``): vertical weights
3/4 and 1/4 (the nearer and the farther chroma row), horizontal 1/2 and 1/2 on odd columns, so ``U8`` is an exact
integer sum of eighths; neighbours are clamped to the ``cw x ch`` chroma samples that cover the display frame.

Rotation ``rot`` (the output shape is the rotated one): 0 none; 1 clockwise by 90 degrees (OpenCV's
``ROTATE_90_CLOCKWISE``: ``out[r, c] = src[H - 1 - c, r]``); 2 by 180; 3 counter-clockwise by 90
(``out[r, c] = src[c, W - 1 - r]``). ``swap = 0`` writes B, G, R; ``swap = 1`` R, G, B.

Row kernel: thread ``(r, t)`` writes output columns ``[t chunk, (t + 1) chunk)`` of output row ``row0 + r``: one pixel
per thread on CUDA (``chunk = 1``, ``row0 = 0``), a whole row on the CPU backend (which runs a launch on one thread;
``relvis_warp.color`` launches bands of rows side by side, each from its own ``row0``).
"""

from types import SimpleNamespace

import warp as wp

from .registry import KernelTable

__all__ = [
    "CHROMA_EIGHTHS", "FRACTION_BITS", "HALF", "KERNELS", "ROT_180", "ROT_CCW90", "ROT_CW90", "ROT_NONE", "SHIFT",
]

wp.set_module_options({"optimization_level": 3, "enable_backward": False})

FRACTION_BITS = 16  # of the matrix coefficients
CHROMA_EIGHTHS = 8  # chroma is interpolated in units of 1/8
SHIFT = FRACTION_BITS + 3
HALF = 1 << (SHIFT - 1)

ROT_NONE = 0
ROT_CW90 = 1
ROT_180 = 2
ROT_CCW90 = 3


@wp.func
def _saturate(acc: int) -> wp.uint8:
    v = acc + HALF
    if v < 0:
        return wp.uint8(0)
    v = v >> SHIFT
    if v > 255:
        return wp.uint8(255)
    return wp.uint8(v)


def _build() -> SimpleNamespace:
    """``KERNELS[()]``: ``nv12_to_bgr``, the row kernel of the module doc."""

    @wp.kernel(enable_backward=False)
    def _nv12_to_bgr(y: wp.array2d(dtype=wp.uint8), uv: wp.array2d(dtype=wp.uint8), width: int, height: int, cw: int,
                     ch: int, y0: int, cy: int, crv: int, cgu: int, cgv: int, cbu: int, bilinear: int, swap: int,
                     rot: int, row0: int, out: wp.array3d(dtype=wp.uint8), chunk: int):
        rr, t = wp.tid()
        r = rr + row0  # the output row: a CPU band launches rows [row0, row0 + its rows)
        ow = out.shape[1]
        c_end = wp.min(t * chunk + chunk, ow)
        for c in range(t * chunk, c_end):
            sy = r
            sx = c
            if rot == ROT_CW90:
                sy = height - 1 - c
                sx = r
            elif rot == ROT_180:
                sy = height - 1 - r
                sx = width - 1 - c
            elif rot == ROT_CCW90:
                sy = c
                sx = width - 1 - r
            i = wp.min(sy >> 1, ch - 1)
            j = wp.min(sx >> 1, cw - 1)
            u8 = int(0)
            v8 = int(0)
            if bilinear == 0:
                u8 = int(uv[i, 2 * j]) * 8
                v8 = int(uv[i, 2 * j + 1]) * 8
            else:
                i2 = wp.max(i - 1, 0)  # even rows: the chroma row above is the farther one
                if (sy & 1) == 1:
                    i2 = wp.min(i + 1, ch - 1)
                if (sx & 1) == 0:
                    u8 = (3 * int(uv[i, 2 * j]) + int(uv[i2, 2 * j])) * 2
                    v8 = (3 * int(uv[i, 2 * j + 1]) + int(uv[i2, 2 * j + 1])) * 2
                else:
                    j2 = wp.min(j + 1, cw - 1)
                    u8 = 3 * (int(uv[i, 2 * j]) + int(uv[i, 2 * j2])) + int(uv[i2, 2 * j]) + int(uv[i2, 2 * j2])
                    v8 = (3 * (int(uv[i, 2 * j + 1]) + int(uv[i, 2 * j2 + 1])) + int(uv[i2, 2 * j + 1])
                          + int(uv[i2, 2 * j2 + 1]))
            yd = cy * ((int(y[sy, sx]) - y0) * 8)
            ud = u8 - 1024
            vd = v8 - 1024
            red = _saturate(yd + crv * vd)
            green = _saturate(yd - cgu * ud - cgv * vd)
            blue = _saturate(yd + cbu * ud)
            if swap == 0:
                out[r, c, 0] = blue
                out[r, c, 2] = red
            else:
                out[r, c, 0] = red
                out[r, c, 2] = blue
            out[r, c, 1] = green

    return SimpleNamespace(nv12_to_bgr=_nv12_to_bgr)


KERNELS = KernelTable(_build, keys=[()])
