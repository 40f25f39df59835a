"""FAST-9 corners (the segment test on the 16-pixel circle of radius 3) as Warp kernels, bit-exact with OpenCV.

What is computed (OpenCV's ``FAST_t<16>`` and ``cornerScore<16>``, features2d/src/fast.cpp, fast_score.cpp)
--------------------------------------------------------------------------------------------------------------
The circle is OpenCV's ``offsets16`` (dx, dy), in order::

    (0, 3) (1, 3) (2, 2) (3, 1) (3, 0) (3, -1) (2, -2) (1, -3) (0, -3) (-1, -3) (-2, -2) (-3, -1) (-3, 0) (-3, 1)
    (-2, 2) (-1, 3)

For a pixel of value ``v`` and its circle values ``x_k``, let ``d_k = v - x_k`` (in [-255, 255]). Over the 16
arcs of 9 contiguous circle pixels, ``q0 = max_arc min_k d_k`` and ``q1 = min_arc max_k d_k``; the score is
``s = max(q0, -q1) - 1`` (in [-256, 254]). The pixel is a corner for threshold ``t`` exactly when ``s >= t``: some
arc is all darker than ``v - t`` (``x < v - t``) or all brighter than ``v + t`` (``x > v + t``), which is
OpenCV's segment test (9 contiguous ``x < v - t``, or 9 contiguous ``x > v + t``, strict), and ``s`` is then
OpenCV's ``cornerScore<16>`` (the largest threshold for which the pixel is still a corner): every OpenCV code
path (scalar, SSE2/SSSE3, the SIMD128 and AVX2 kernels of ``FAST_t``) reduces to this ``max(q0, -q1) - 1``.
Only pixels with ``3 <= x < W - 3`` and ``3 <= y < H - 3`` are tested (OpenCV's border).

Non-maximum suppression (OpenCV's): a corner is kept when its score is strictly greater than the scores of all 8
neighbours, where a neighbour that is not a corner counts as 0 (so ties drop both, and a corner of score 0 is
never kept). Without suppression every corner is kept and OpenCV reports response 0.

The corner map
--------------
The score pass gives one uint8 per pixel: ``s + 1`` (1..255) for a corner, 0 for anything else (border
included), so a corner of score 0 is told apart from a non-corner. The suppression compares
``max(code - 1, 0)``, which is OpenCV's per-pixel value (its ``curr`` rows). A pixel is first screened like
OpenCV does: a 9-arc holds one pixel of each opposite pair (k, k + 8), so the quarter points 0/8 and 4/12 (then,
on CUDA, all 8 pairs) must have a member beyond the threshold on the same side; only survivors get the full test
and the score.

Launch plans (the public wrapper is ``relvis_warp.corners``; every kernel is in ``KERNELS[()]``)
------------------------------------------------------------------------------------------
* CPU (``band_cpu``, in the Warp module :data:`CPU_MODULE`, so a CUDA load never builds it): the interior rows
  ``[3, H - 3)`` are cut into chunks (4 per thread; 1 for one thread), and one launch per CPU thread (prerecorded,
  run side by side on ``relvis_warp.parallel``' pool; a CPU launch releases the GIL) claims chunks from an atomic
  counter until none is left, so a thread that starts late (waking an idle core took 20 us typically and up to
  0.5 ms on the 2-core VM) or runs slowly takes fewer. Per row of a chunk:

  1. clear the 8-byte groups of the corner-map row that the last frame set (a per-row mask of groups: no memset);
  2. :func:`screen_row` (a C++ loop the compiler vectorises: several words an instruction) runs OpenCV's first
     test on the row, 8 pixels a uint64 word: the quarter points 0/8 and 4/12 in 16-bit lanes (even and odd
     pixels), where ``0x200 + x - y - 1`` stays inside its lane and its bit 9 is ``x > y``: no saturation, no
     table. It leaves a candidate word per 8 pixels (per byte: brighter / darker candidate) and a summary bit per
     word, so the row's other words cost nothing;
  3. :func:`corner_codes`, per word with a candidate: the 16 circle words as one clang vector, per-byte-lane
     unsigned compares (SWAR: the 7-bit parts by a lane-local subtraction, the top bits apart) against
     ``v +sat t`` / ``v -sat t`` (saturating per byte), a run of 9 contiguous circle pixels by doubling, and the
     scores of the corners on all 8 lanes at once (``s + 1`` = the max over the 16 arcs of the min of the
     saturated differences ``(v - x)+`` or ``(x - v)+``: a corner's own polarity has an arc ``>= t + 1``);
  4. :func:`store_codes` ORs the word's codes into the map (``score + 1``, as below) and sets the corners' bits in
     the row's bit mask (1 bit a pixel) and its dirty groups;
  5. suppression one row behind (:func:`nms_row_cpu`, per set bit: ``code > max(1, the 8 neighbours' codes)``,
     clearing the bit). The rows just outside the chunk (another chunk's) are scored again into a per-band
     ``halo`` buffer, so no chunk waits for another.

  The thread that finishes the frame's last chunk then walks the bit masks in row-major order into the
  keypoints, up to the capacity, zeroing them for the next frame; no thread ever waits for another inside a
  launch. Every output is a function of the frame alone, whatever the thread count and whichever thread ran a
  chunk: the keypoints, their order and the corner map are identical for 1, 2 or 7 threads. Colour frames first
  go through ``gray_cpu``, in row bands (a pool step before).
* CUDA: ``score_pixels`` (one thread per pixel, 2-D launch), then three tiled launches with one block per
  row: ``nms_count_tiled`` (the row's kept count, a block reduction), ``scan_rows_tiled`` (one block:
  an exclusive scan of the row counts into row offsets, and the totals) and ``write_tiled`` (a block scan
  of the kept flags gives each keypoint its slot ``row_offset + rank``). The output is in row-major order and
  deterministic, the first ``capacity`` keypoints are the ones kept on overflow, and every launch has fixed
  arguments and writes everything it reads later (graph-capturable, no memset, no host sync).

``gray_rows`` converts 3- or 4-channel BGR(A) to gray exactly as ``cv2.cvtColor(COLOR_BGR2GRAY)`` does for
uint8: ``(3735 B + 19235 G + 9798 R + 16384) >> 15`` (checked against cv2 5.1 for all 2**24 colours; the older
14-bit coefficients 1868/9617/4899 differ for 43,864 of them).
"""

import re
from types import SimpleNamespace

import warp as wp

from . import swar as S
from .registry import KernelTable

__all__ = ["BLOCK", "BORDER", "CPU_MODULE", "GRAY_B", "GRAY_G", "GRAY_R", "GRAY_SHIFT", "KERNELS"]

# -O3 for the CPU backend too (its default is -O2)
wp.set_module_options({"optimization_level": 3, "enable_backward": False})

#: threads per block of the tiled (CUDA) kernels
BLOCK = 256
#: pixels skipped at each border (the circle's radius)
BORDER = 3
#: BGR -> gray, Q15 fixed point (OpenCV's 8-bit RGB2Gray)
GRAY_B = 3735
GRAY_G = 19235
GRAY_R = 9798
GRAY_SHIFT = 15

VEC16I = wp.types.vector(16, wp.int32)


@wp.func
def arc_score(d: VEC16I) -> int:
    """``max(q0, -q1) - 1`` over the 16 arcs of 9 of the circle differences ``d`` (see the module doc)."""
    # sliding minima / maxima by doubling: after the three passes mn4[i] = min(d[i .. i + 7]) (indices mod 16)
    mn = VEC16I()
    mx = VEC16I()
    for i in range(16):
        mn[i] = wp.min(d[i], d[(i + 1) % 16])
        mx[i] = wp.max(d[i], d[(i + 1) % 16])
    mn2 = VEC16I()
    mx2 = VEC16I()
    for i in range(16):
        mn2[i] = wp.min(mn[i], mn[(i + 2) % 16])
        mx2[i] = wp.max(mx[i], mx[(i + 2) % 16])
    mn4 = VEC16I()
    mx4 = VEC16I()
    for i in range(16):
        mn4[i] = wp.min(mn2[i], mn2[(i + 4) % 16])
        mx4[i] = wp.max(mx2[i], mx2[(i + 4) % 16])
    q0 = int(-1000)
    q1 = int(1000)
    for i in range(16):
        q0 = wp.max(q0, wp.min(mn4[i], d[(i + 8) % 16]))  # min over the arc i .. i + 8
        q1 = wp.min(q1, wp.max(mx4[i], d[(i + 8) % 16]))
    return wp.max(q0, -q1) - 1


@wp.func
def full_test(img: wp.array(dtype=wp.uint8), W: int, p: int, v: int, t: int, x0: int, x4: int, x8: int,
              x12: int) -> int:
    """The corner code of a pixel that passed the quarter-point test: all 8 opposite pairs, then the score."""
    x1 = int(img[p + 1 + 3 * W])
    x2 = int(img[p + 2 + 2 * W])
    x3 = int(img[p + 3 + W])
    x5 = int(img[p + 3 - W])
    x6 = int(img[p + 2 - 2 * W])
    x7 = int(img[p + 1 - 3 * W])
    x9 = int(img[p - 1 - 3 * W])
    x10 = int(img[p - 2 - 2 * W])
    x11 = int(img[p - 3 - W])
    x13 = int(img[p - 3 + W])
    x14 = int(img[p - 2 + 2 * W])
    x15 = int(img[p - 1 + 3 * W])
    # every 9-arc holds one pixel of each opposite pair (k, k + 8) (OpenCV's second test): a brighter arc needs
    # max(x_k, x_k+8) > v + t for every k, a darker one min(x_k, x_k+8) < v - t
    hi = wp.min(wp.min(wp.min(wp.max(x1, x9), wp.max(x2, x10)), wp.min(wp.max(x3, x11), wp.max(x5, x13))),
                wp.min(wp.max(x6, x14), wp.max(x7, x15)))
    lo = wp.max(wp.max(wp.max(wp.min(x1, x9), wp.min(x2, x10)), wp.max(wp.min(x3, x11), wp.min(x5, x13))),
                wp.max(wp.min(x6, x14), wp.min(x7, x15)))
    if hi - v <= t and v - lo <= t:
        return 0
    d = VEC16I(v - x0, v - x1, v - x2, v - x3, v - x4, v - x5, v - x6, v - x7,
               v - x8, v - x9, v - x10, v - x11, v - x12, v - x13, v - x14, v - x15)
    s = arc_score(d)
    if s >= t:
        return s + 1
    return 0


@wp.func
def quarter_test(v: int, t: int, x0: int, x4: int, x8: int, x12: int) -> bool:
    """OpenCV's first test on the quarter points k = 0, 4, 8, 12: a 9-arc holds one of (0, 8) and one of (4, 12)."""
    hi = wp.min(wp.max(x0, x8), wp.max(x4, x12))  # > v + t: some brighter pair of neighbouring quarter points
    lo = wp.max(wp.min(x0, x8), wp.min(x4, x12))  # < v - t: some darker pair
    return hi - v > t or v - lo > t


@wp.func
def corner_code(img: wp.array(dtype=wp.uint8), W: int, p: int, t: int) -> int:
    """``score + 1`` when interior pixel ``p`` (flat, ``3 <= x < W - 3``, ``3 <= y < H - 3``) is a corner, else 0."""
    v = int(img[p])
    x0 = int(img[p + 3 * W])
    x4 = int(img[p + 3])
    x8 = int(img[p - 3 * W])
    x12 = int(img[p - 3])
    if not quarter_test(v, t, x0, x4, x8, x12):
        return 0
    return full_test(img, W, p, v, t, x0, x4, x8, x12)


@wp.func
def nms_value(code: wp.array(dtype=wp.uint8), p: int) -> int:
    """OpenCV's suppression value of pixel ``p``: its score for a corner, 0 otherwise."""
    return wp.max(int(code[p]) - 1, 0)


@wp.func
def kept(code: wp.array(dtype=wp.uint8), W: int, p: int, nonmax: int) -> int:
    """1 when pixel ``p`` is a corner that survives (``nonmax != 0``: strictly above its 8 neighbours), else 0."""
    c = int(code[p])
    if c == 0:
        return 0
    if nonmax == 0:
        return 1
    s = c - 1
    # a corner is interior (3 px from every border): its neighbours are in the image
    if s <= nms_value(code, p - W - 1) or s <= nms_value(code, p - W) or s <= nms_value(code, p - W + 1):
        return 0
    if s <= nms_value(code, p - 1) or s <= nms_value(code, p + 1):
        return 0
    if s <= nms_value(code, p + W - 1) or s <= nms_value(code, p + W) or s <= nms_value(code, p + W + 1):
        return 0
    return 1


@wp.func
def key_score(code: wp.array(dtype=wp.uint8), p: int, with_score: int) -> float:
    """The keypoint's score column: the corner score, or 0 (OpenCV's response without suppression)."""
    if with_score != 0:
        return float(int(code[p]) - 1)
    return 0.0


# -- CPU plan -------------------------------------------------------------------------------------------------------
# The CPU kernels live in their own Warp module, so the CUDA module (the kernels above) is unchanged by them and a
# CUDA load never builds them. Helpers are C++ snippets on raw pointers (no per-element stride multiplication);
# the byte-lane (SWAR) arithmetic is exact per lane: no lane carries or borrows into the next.

#: the Warp module of the CPU kernels
CPU_MODULE = __name__ + ".cpu"
# Warp's CPU flags as they are at import (None: Warp's default, host features), preferring 512-bit vectors where
# the host has them: the quarter test's loop then does 8 words an instruction (-20 % at 1080p with AVX-512; only a
# preference, so inert elsewhere)
_FLAGS = "-march=native" if wp.config.cpu_compiler_flags is None else wp.config.cpu_compiler_flags
wp.set_module_options({"optimization_level": 3, "enable_backward": False,
                       "cpu_compiler_flags": _FLAGS + " -mprefer-vector-width=512"}, module=CPU_MODULE)

# shared by the C++ snippets below. A word holds 8 pixels, byte i = pixel i (memory order); no lane's arithmetic
# carries or borrows into the next, so every lane is exact
_LANES = r"""
typedef wp::uint64 u64;
const u64 HI = 0x8080808080808080ull, LO7 = 0x7F7F7F7F7F7F7F7Full, ONES = 0x0101010101010101ull;
// an unaligned 8-byte load (memcpy: one mov on x86-64 and arm64), or the first len < 8 bytes, zero-filled
auto load = [](const unsigned char* q, int len) -> u64 {
    u64 r = 0;
#if !defined(__CUDA_ARCH__)
    if (len == 8) {
        __builtin_memcpy(&r, q, 8);
        return r;
    }
#endif
    for (int j = 0; j < len; ++j) r |= (u64)q[j] << (8 * j);
    return r;
};
"""

_SCREEN = _LANES + r"""
// OpenCV's first test (quarter_test) on pixels p0 + 8 i .. + 7 for i < ceil(nx / 8); the last word is moved back to
// end at p0 + nx - 1 (its lanes before p0 + 8 floor(nx / 8) masked off); for nx < 8 only nx bytes are loaded.
// Even and odd pixels go to 16-bit lanes, where 0x200 + x - y - 1 stays in [1, 767]: its bit 9 is x > y, with no
// saturation (x > v + t: bit 9 of x + (0x1FF - t - v); x < v - t: bit 9 of (v + 0x1FF - t) - x)
if (nx <= 0) return 0;
const u64 E = 0x00FF00FF00FF00FFull, B9 = 0x0200020002000200ull;
const u64 K = (0x1FFull - (u64)t) * 0x0001000100010001ull;
const unsigned char* c0 = reinterpret_cast<const unsigned char*>(img.data) + p0;
u64* o = reinterpret_cast<u64*>(out.data);
const long long w3 = 3LL * W;
auto quarter = [&](const unsigned char* q, int len) -> u64 {
    const u64 v = load(q, len), a0 = load(q + w3, len), a4 = load(q + 3, len), a8 = load(q - w3, len),
              a12 = load(q - 3, len);
    u64 r[2];
    for (int s = 0; s < 2; ++s) {  // even pixels, then odd
        const u64 vs = (v >> (8 * s)) & E, kb = K - vs, kd = K + vs;
        const u64 x0 = (a0 >> (8 * s)) & E, x4 = (a4 >> (8 * s)) & E, x8 = (a8 >> (8 * s)) & E,
                  x12 = (a12 >> (8 * s)) & E;
        const u64 br = ((x0 + kb) | (x8 + kb)) & ((x4 + kb) | (x12 + kb));
        const u64 dk = ((kd - x0) | (kd - x8)) & ((kd - x4) | (kd - x12));
        r[s] = (br & B9) | ((dk & B9) >> 1);
    }
    // bit 9 (8) of lane j -> bit 7 (6) of pixel 2 j (even) or 2 j + 1 (odd)
    return (r[0] >> 2) | (r[1] << 6);
};
const int full = nx >> 3;
u64 any = 0;
// branch-free over contiguous words: the compiler vectorises this loop (several words an instruction)
for (int i = 0; i < full; ++i) {
    const u64 q = quarter(c0 + 8 * i, 8);
    o[i] = q;
    any |= q;
}
const int rem = nx & 7;
if (rem != 0) {
    const u64 q = nx >= 8 ? quarter(c0 + nx - 8, 8) & (~0ull << (8 * (8 - rem)))
                          : quarter(c0, nx) & ((1ull << (8 * nx)) - 1);
    o[full] = q;
    any |= q;
}
// then bit i & 63 of out[nwt + i / 64]: word i has a candidate (so the caller visits only those)
if (any == 0) return 0;
const int nwt = (nx + 7) >> 3;
for (int g = 0; g < nwt; g += 64) {
    u64 sm = 0;
    const int e = nwt - g < 64 ? nwt - g : 64;
    for (int j = 0; j < e; ++j) sm |= (u64)(o[g + j] != 0) << j;
    o[nwt + (g >> 6)] = sm;
}
return 1;
"""


def _rotations(src: str) -> str:
    """C++: ``ROT(x, k)`` -> the 16-word clang vector ``x`` rotated by ``k`` words (word i = word i + k mod 16)."""
    return re.sub(r"ROT\((\w+), (\d+)\)", lambda m: "__builtin_shufflevector({0}, {0}, {1})".format(
        m[1], ", ".join(str((i + int(m[2])) % 16) for i in range(16))), src)


_CORNERS = _LANES + _rotations(r"""
#if defined(__CUDA_ARCH__)
return 0;  // never run: the CPU kernels are launched on the CPU only
#else
// The segment test and the score of 8 pixels at once, for the polarities the quarter test left (q: bit 7 of a
// lane brighter, bit 6 darker). The 16 circle words k (lane j: pixel j's circle pixel k) are one clang vector
// (two AVX-512 or four AVX2 registers), rotated by shuffles. Per word a lane mask m_k of x > v + t (x < v - t):
// unsigned byte compares, the 7-bit parts by a lane-local subtraction (0x80 + a7 - b7 - 1 stays in [0, 254]: its
// bit 7 is a7 > b7), the top bits apart; then 9 contiguous circle pixels (mod 16) by doubling: r2_k = m_k m_k+1,
// r4_k = r2_k r2_k+2, r9_k = r4_k r4_k+4 m_k+8.
typedef u64 v16 __attribute__((ext_vector_type(16)));
const unsigned char* c = reinterpret_cast<const unsigned char*>(img.data) + p;
const long long w = W;
const long long off[16] = {3 * w, 1 + 3 * w, 2 + 2 * w, 3 + w, 3, 3 - w, 2 - 2 * w, 1 - 3 * w,
                           -3 * w, -1 - 3 * w, -2 - 2 * w, -3 - w, -3, -3 + w, -2 + 2 * w, -1 + 3 * w};
const u64 v = load(c, n), T = (u64)t * ONES;
v16 a;
for (int k = 0; k < 16; ++k) a[k] = load(c + off[k], n);
auto seg9 = [](v16 m) -> u64 {
    const v16 r2 = m & ROT(m, 1);
    const v16 r4 = r2 & ROT(r2, 2);
    const v16 r9 = r4 & ROT(r4, 4) & ROT(m, 8);
    const auto h8 = r9.lo | r9.hi;
    const auto h4 = h8.lo | h8.hi;
    const auto h2 = h4.lo | h4.hi;
    return h2.x | h2.y;
};
u64 r = 0;
if (q & HI) {
    // hi = v +sat t: 7-bit sums, the top bits added back, an overflowed lane set to 255; then x > hi
    const u64 s7 = (v & LO7) + (T & LO7);
    const u64 ov = ((v & T) | ((v | T) & s7)) & HI;
    const u64 hi = (s7 ^ ((v ^ T) & HI)) | (ov - (ov >> 7)) | ov;
    const u64 nh = ~hi, ch = (hi & LO7) + ONES;
    r |= seg9((a & nh) | ((a ^ nh) & ((a | HI) - ch))) & q;
}
if (q & (HI >> 1)) {
    // lo = v -sat t: lane-local differences, a lane that borrowed set to 0; then x < lo
    const u64 d = ((v | HI) - (T & LO7)) ^ ((v ^ ~T) & HI);
    const u64 bw = ((~v & T) | (~(v ^ T) & d)) & HI;
    const u64 lo = d & ~((bw - (bw >> 7)) | bw);
    const u64 nl = ~lo, cl = (lo | HI) - ONES;
    r |= seg9((lo & ~a) | ((a ^ nl) & (cl - (a & LO7)))) & (q << 1);
}
r &= HI;
if (r == 0) return 0;
// The corners' codes (score + 1), per byte lane: max over the 16 arcs of 9 of min (v - x)+, or of min (x - v)+,
// on saturated differences (a corner's own polarity has an arc >= t + 1 > 0, so clamping at 0 changes nothing)
typedef unsigned char b128 __attribute__((ext_vector_type(128)));
typedef unsigned char b8 __attribute__((ext_vector_type(8)));
auto mn = [](v16 x, v16 y) -> v16 { return (v16)__builtin_elementwise_min((b128)x, (b128)y); };
auto arc = [&](v16 d) -> v16 {  // word k: min over circle pixels k .. k + 8
    const v16 m2 = mn(d, ROT(d, 1));
    const v16 m4 = mn(m2, ROT(m2, 2));
    return mn(mn(m4, ROT(m4, 4)), ROT(d, 8));
};
const v16 vv = v;
const b128 s = __builtin_elementwise_max((b128)arc((v16)__builtin_elementwise_sub_sat((b128)vv, (b128)a)),
                                         (b128)arc((v16)__builtin_elementwise_sub_sat((b128)a, (b128)vv)));
// the max over the 16 words (arcs), folded in halves: a word is 8 bytes, so lanes stay lanes
const auto s64 = __builtin_elementwise_max(s.lo, s.hi);
const auto s32 = __builtin_elementwise_max(s64.lo, s64.hi);
const auto s16 = __builtin_elementwise_max(s32.lo, s32.hi);
const b8 s8 = __builtin_elementwise_max(s16.lo, s16.hi);
return __builtin_bit_cast(u64, s8) & ((r >> 7) * 0xFFull);
#endif
""")


@wp.func_native(_SCREEN)
def screen_row(img: wp.array(dtype=wp.uint8), p0: int, nx: int, W: int, t: int,
               out: wp.array(dtype=wp.uint64)) -> int:
    """OpenCV's first test on the ``nx`` pixels of a row from flat index ``p0``: ``out[i]``, ``i < nw =
    ceil(nx / 8)``, the candidates of word i (per pixel's byte: bit 7 brighter, bit 6 darker), and bit ``i & 63``
    of ``out[nw + i // 64]`` set where word i has one; returns 0 (and writes no summary) when no pixel passed."""
    ...


@wp.func_native(_CORNERS)
def corner_codes(img: wp.array(dtype=wp.uint8), p: int, W: int, t: int, n: int, q: wp.uint64) -> wp.uint64:
    """The corner codes (score + 1, else 0) of pixels ``p .. p + 7`` (flat, interior; the first ``n`` loaded),
    byte i for pixel ``p + i``, of the candidates in ``q`` (a :func:`screen_row` word)."""
    ...


@wp.func_native("""
#if defined(__CUDA_ARCH__)
// never run: the CPU kernels are launched on the CPU only
#else
// OR, not store: lanes of an overlapping last word that an earlier word set are 0 here; a row shorter than a
// word (n < 8) touches only its own n bytes (the next ones may be another band's)
unsigned char* d = reinterpret_cast<unsigned char*>(dst.data) + i;
if (n == 8) {
    wp::uint64 old;
    __builtin_memcpy(&old, d, 8);
    old |= cw;
    __builtin_memcpy(d, &old, 8);
} else {
    for (int j = 0; j < n; ++j) d[j] |= (unsigned char)(cw >> (8 * j));
}
if (mark) {
    // a bit per pixel with a nonzero code, at bits x .. x + 7 of the row's mask (two words when it straddles)
    const wp::uint64 nz = (((cw & 0x7F7F7F7F7F7F7F7Full) + 0x7F7F7F7F7F7F7F7Full) | cw) & 0x8080808080808080ull;
    const wp::uint64 m8 = ((nz >> 7) * 0x0102040810204080ull) >> 56;
    wp::uint64* b = reinterpret_cast<wp::uint64*>(bits.data) + bi + (x >> 6);
    b[0] |= m8 << (x & 63);
    if ((x & 63) > 56) b[1] |= m8 >> (64 - (x & 63));
    // the 8-byte groups of the row this touched, to be cleared before the next frame scores the row
    wp::uint64* g = reinterpret_cast<wp::uint64*>(dirty.data) + di;
    const int g0 = x >> 3, g1 = (x + n - 1) >> 3;
    g[g0 >> 6] |= 1ull << (g0 & 63);
    g[g1 >> 6] |= 1ull << (g1 & 63);
}
#endif
""")
def store_codes(dst: wp.array(dtype=wp.uint8), i: int, n: int, cw: wp.uint64, bits: wp.array(dtype=wp.uint64), bi: int,
                x: int, mark: int, dirty: wp.array(dtype=wp.uint64), di: int):
    """``dst[i : i + n] |= cw`` (``n <= 8`` codes, byte j of ``cw`` for ``dst[i + j]``, the row's pixels ``x + j``);
    with ``mark`` (a row of the corner map), also bit ``x + j`` of the row's mask ``bits[bi ..]`` for each nonzero
    code j, and the row's 8-byte groups touched in ``dirty[di ..]``."""
    ...


@wp.func_native("""
#if !defined(__CUDA_ARCH__)
// zero the groups of 8 bytes the last frame set in this row (far fewer than the row's bytes: no memset per frame)
unsigned char* row = reinterpret_cast<unsigned char*>(code.data) + c0;
wp::uint64* g = reinterpret_cast<wp::uint64*>(dirty.data) + di;
for (int w = 0; w < n; ++w) {
    wp::uint64 m = g[w];
    g[w] = 0;
    while (m) {
        const int k = 8 * (64 * w + __builtin_ctzll(m));
        m &= m - 1;
        if (k + 8 <= W) {
            __builtin_memset(row + k, 0, 8);
        } else {
            for (int j = k; j < W; ++j) row[j] = 0;
        }
    }
}
#endif
""")
def clear_row(code: wp.array(dtype=wp.uint8), c0: int, W: int, dirty: wp.array(dtype=wp.uint64), di: int, n: int):
    """Zero the 8-byte groups of the corner map row ``code[c0 : c0 + W]`` marked in ``dirty[di : di + n]``, and the
    marks."""
    ...


@wp.func_native("""
#if defined(__CUDA_ARCH__)
return __ffsll((long long)x) - 1;
#else
return __builtin_ctzll(x);
#endif
""")
def ctz(x: wp.uint64) -> int:
    """Index of the lowest set bit of ``x`` (``x != 0``)."""
    ...


@wp.func
def score_row_cpu(img: wp.array(dtype=wp.uint8), W: int, y: int, t: int, dst: wp.array(dtype=wp.uint8), d0: int,
                  scratch: wp.array(dtype=wp.uint64), bits: wp.array(dtype=wp.uint64), b0: int, mark: int,
                  dirty: wp.array(dtype=wp.uint64), g0: int):
    """Row ``y``'s corner codes into ``dst[d0 + x]`` (corners only: the row is zero before); with ``mark``, also bit
    ``x`` of the row's bit mask ``bits[b0 ..]`` and its groups in ``dirty[g0 ..]``. Quarter test 8 pixels a word,
    then the segment test and the scores of the words with a candidate."""
    nx = W - 6
    p0 = y * W + 3
    if screen_row(img, p0, nx, W, t, scratch) != 0:
        n = wp.min(nx, 8)
        nwt = (nx + 7) // 8
        for g in range((nwt + 63) // 64):
            sm = S.word_at(scratch, nwt + g)  # the words with a candidate
            while sm != wp.uint64(0):
                i = 64 * g + ctz(sm)
                sm = sm & (sm - wp.uint64(1))
                o = wp.max(wp.min(8 * i, nx - 8), 0)  # the word's first pixel (the last word ends the row)
                cw = corner_codes(img, p0 + o, W, t, n, S.word_at(scratch, i))
                if cw != wp.uint64(0):
                    store_codes(dst, d0 + 3 + o, n, cw, bits, b0, 3 + o, mark, dirty, g0)


@wp.func
def nms_row_cpu(up: wp.array(dtype=wp.uint8), u0: int, code: wp.array(dtype=wp.uint8), c0: int,
                dn: wp.array(dtype=wp.uint8), n0: int, bits: wp.array(dtype=wp.uint64), b0: int, wpr: int):
    """Suppression of one row in place in its bit mask ``bits[b0 : b0 + wpr]``: the row's codes at ``code[c0 + x]``,
    the rows above and below at ``up[u0 + x]``, ``dn[n0 + x]``. Kept: ``code > max(1, the 8 neighbours' codes)``
    (OpenCV's ``score > neighbour score``, a non-corner counting as score 0)."""
    for w in range(wpr):
        word = S.word_at(bits, b0 + w)
        if word != wp.uint64(0):
            keep = word
            m = word
            while m != wp.uint64(0):
                j = ctz(m)
                m = m & (m - wp.uint64(1))
                x = 64 * w + j
                c = S.byte_at(code, c0 + x)
                a = wp.max(wp.max(S.byte_at(up, u0 + x - 1), S.byte_at(up, u0 + x)), S.byte_at(up, u0 + x + 1))
                b = wp.max(wp.max(S.byte_at(dn, n0 + x - 1), S.byte_at(dn, n0 + x)), S.byte_at(dn, n0 + x + 1))
                e = wp.max(wp.max(S.byte_at(code, c0 + x - 1), S.byte_at(code, c0 + x + 1)), 1)
                if c <= wp.max(wp.max(a, b), e):
                    keep = keep & ~(wp.uint64(1) << wp.uint64(j))
            if keep != word:
                S.set_word(bits, b0 + w, keep)


@wp.func_native("""
#if defined(__CUDA_ARCH__)
return (long long)atomicAdd(reinterpret_cast<unsigned long long*>(&a.data[i]), (unsigned long long)v);
#else
return __atomic_fetch_add(&a.data[i], v, __ATOMIC_SEQ_CST);
#endif
""")
def fetch_add(a: wp.array(dtype=wp.int64), i: int, v: wp.int64) -> wp.int64:
    """``a[i] += v`` atomically (also on the CPU, where Warp's atomics are plain); returns the old value."""
    ...


@wp.func
def chunk_cpu(img: wp.array(dtype=wp.uint8), H: int, W: int, t: int, nonmax: int, ya: int, yb: int,
              code: wp.array(dtype=wp.uint8), bits: wp.array(dtype=wp.uint64), wpr: int,
              dirty: wp.array(dtype=wp.uint64), dwpr: int, halo: wp.array(dtype=wp.uint8),
              scratch: wp.array(dtype=wp.uint64)):
    """Score rows ``[ya, yb)`` (each cleared of the last frame's codes first) and suppress them one row behind; the
    rows just outside (another chunk's) are scored again into ``halo`` (2 rows)."""
    if nonmax != 0:
        S.zero_bytes(halo, 0, 2 * W)
        if ya - 1 >= 3:
            score_row_cpu(img, W, ya - 1, t, halo, 0, scratch, bits, 0, 0, dirty, 0)
        if yb < H - 3:
            score_row_cpu(img, W, yb, t, halo, W, scratch, bits, 0, 0, dirty, 0)
    for y in range(ya, yb):
        clear_row(code, y * W, W, dirty, y * dwpr, dwpr)
        score_row_cpu(img, W, y, t, code, y * W, scratch, bits, y * wpr, 1, dirty, y * dwpr)
        if nonmax != 0 and y > ya:
            if y - 1 == ya:
                nms_row_cpu(halo, 0, code, (y - 1) * W, code, y * W, bits, (y - 1) * wpr, wpr)
            else:
                nms_row_cpu(code, (y - 2) * W, code, (y - 1) * W, code, y * W, bits, (y - 1) * wpr, wpr)
    if nonmax != 0 and ya < yb:
        if yb - 1 == ya:
            nms_row_cpu(halo, 0, code, ya * W, halo, W, bits, ya * wpr, wpr)
        else:
            nms_row_cpu(code, (yb - 2) * W, code, (yb - 1) * W, halo, W, bits, (yb - 1) * wpr, wpr)


@wp.func
def write_cpu(code: wp.array(dtype=wp.uint8), bits: wp.array(dtype=wp.uint64), H: int, W: int, wpr: int,
              with_score: int, cap: int, kps: wp.array2d(dtype=wp.float32), counts: wp.array(dtype=wp.int32)):
    """The kept bits in row-major order -> keypoints up to the capacity; ``counts`` = [written, found]. The bits are
    zeroed as they are read (the next frame's rows start from zero)."""
    n = int(0)
    for y in range(3, H - 3):
        for w in range(wpr):
            m = S.word_at(bits, y * wpr + w)
            if m != wp.uint64(0):
                S.set_word(bits, y * wpr + w, wp.uint64(0))
            while m != wp.uint64(0):
                if n < cap:
                    x = 64 * w + ctz(m)
                    kps[n, 0] = float(x)
                    kps[n, 1] = float(y)
                    s = float(0.0)
                    if with_score != 0:
                        s = float(S.byte_at(code, y * W + x) - 1)
                    kps[n, 2] = s
                n += 1
                m = m & (m - wp.uint64(1))
    counts[0] = wp.min(n, cap)
    counts[1] = n


@wp.func_native("""
#if !defined(__CUDA_ARCH__)
// BGR(A) -> gray as gray_rows, in a loop the compiler vectorises (the channel stride a constant in each branch)
const unsigned char* s = reinterpret_cast<const unsigned char*>(src.data);
unsigned char* d = reinterpret_cast<unsigned char*>(dst.data);
auto px = [](const unsigned char* q) -> unsigned char {
    return (unsigned char)((@B@u * q[0] + @G@u * q[1] + @R@u * q[2] + (1u << (@S@ - 1))) >> @S@);
};
if (C == 3) {
    for (long long p = p0; p < p1; ++p) d[p] = px(s + 3 * p);
} else {
    for (long long p = p0; p < p1; ++p) d[p] = px(s + 4 * p);
}
#endif
""".replace("@B@", str(GRAY_B)).replace("@G@", str(GRAY_G)).replace("@R@", str(GRAY_R)).replace("@S@", str(GRAY_SHIFT)))
def gray_span(src: wp.array(dtype=wp.uint8), C: int, dst: wp.array(dtype=wp.uint8), p0: int, p1: int):
    """Pixels ``[p0, p1)`` of a ``C``-channel (3 or 4) BGR(A) image -> ``dst`` gray (cv2.cvtColor's)."""
    ...


def _build() -> SimpleNamespace:
    """``KERNELS[()]``: the CUDA plan's kernels (``gray_rows``, ``score_pixels``, ``nms_count_tiled``,
    ``scan_rows_tiled``, ``write_tiled``) and, in the Warp module :data:`CPU_MODULE`, the CPU plan's (``band_cpu``,
    ``gray_cpu``)."""

    @wp.kernel(enable_backward=False)
    def gray_rows(src: wp.array(dtype=wp.uint8), C: int, dst: wp.array(dtype=wp.uint8), start: int, n: int, chunk: int):
        # ``chunk`` pixels per thread (a row on the CPU, 1 on CUDA): BGR(A) -> gray as cv2.cvtColor(COLOR_BGR2GRAY)
        p0 = start + wp.tid() * chunk
        for p in range(p0, wp.min(p0 + chunk, n)):
            q = p * C
            g = (wp.static(GRAY_B) * int(src[q]) + wp.static(GRAY_G) * int(src[q + 1])
                 + wp.static(GRAY_R) * int(src[q + 2]) + wp.static(1 << (GRAY_SHIFT - 1))) >> wp.static(GRAY_SHIFT)
            dst[p] = wp.uint8(g)


    @wp.kernel(enable_backward=False)
    def score_pixels(img: wp.array(dtype=wp.uint8), H: int, W: int, t: int, code: wp.array(dtype=wp.uint8)):
        # CUDA: one thread per pixel, launched (H, W)
        y, x = wp.tid()
        c = int(0)
        if y >= 3 and y < H - 3 and x >= 3 and x < W - 3:
            c = corner_code(img, W, y * W + x, t)
        code[y * W + x] = wp.uint8(c)


    @wp.kernel(enable_backward=False)
    def nms_count_tiled(code: wp.array(dtype=wp.uint8), H: int, W: int, nonmax: int,
                        row_count: wp.array(dtype=wp.int32)):
        # one block per row: the row's number of kept corners (a block reduction)
        y, lane = wp.tid()
        local = int(0)
        if y >= 3 and y < H - 3:
            for x in range(3 + lane, W - 3, wp.block_dim()):
                local += kept(code, W, y * W + x, nonmax)
        wp.tile_store(row_count, wp.tile_sum(wp.tile(local)), offset=y)


    @wp.kernel(enable_backward=False)
    def scan_rows_tiled(row_count: wp.array(dtype=wp.int32), H: int, cap: int, row_off: wp.array(dtype=wp.int32),
                        counts: wp.array(dtype=wp.int32)):
        # one block: row_off = exclusive scan of row_count; counts = [written (<= cap), found]
        _b, lane = wp.tid()
        carry = int(0)
        for base in range(0, H, wp.block_dim()):
            i = base + lane
            v = int(0)
            if i < H:
                v = row_count[i]
            inc = wp.tile_scan_inclusive(wp.tile(v))
            e = wp.tile_extract(inc, lane) - v
            if i < H:
                row_off[i] = carry + e
            carry += wp.tile_extract(inc, wp.block_dim() - 1)
        if lane == 0:
            counts[0] = wp.min(carry, cap)
            counts[1] = carry


    @wp.kernel(enable_backward=False)
    def write_tiled(code: wp.array(dtype=wp.uint8), H: int, W: int, nonmax: int, with_score: int,
                    row_count: wp.array(dtype=wp.int32), row_off: wp.array(dtype=wp.int32), cap: int,
                    kps: wp.array2d(dtype=wp.float32)):
        # one block per row: slot = the row's offset + the keypoint's rank in the row (a block scan per chunk)
        y, lane = wp.tid()
        if row_count[y] != 0:  # the same for every lane of the block
            base = row_off[y]
            carry = int(0)
            for x0 in range(3, W - 3, wp.block_dim()):
                x = x0 + lane
                k = int(0)
                if x < W - 3:
                    k = kept(code, W, y * W + x, nonmax)
                inc = wp.tile_scan_inclusive(wp.tile(k))
                slot = base + carry + wp.tile_extract(inc, lane) - k
                if k != 0 and slot < cap:
                    kps[slot, 0] = float(x)
                    kps[slot, 1] = float(y)
                    kps[slot, 2] = key_score(code, y * W + x, with_score)
                carry += wp.tile_extract(inc, wp.block_dim() - 1)

    @wp.kernel(enable_backward=False, module=CPU_MODULE)
    def band_cpu(img: wp.array(dtype=wp.uint8), H: int, W: int, t: int, nonmax: int, rows: wp.array(dtype=wp.int32),
                 code: wp.array(dtype=wp.uint8), bits: wp.array(dtype=wp.uint64), wpr: int,
                 dirty: wp.array(dtype=wp.uint64), dwpr: int, halo: wp.array(dtype=wp.uint8),
                 scratch: wp.array(dtype=wp.uint64), sync: wp.array(dtype=wp.int64), bands: int, with_score: int,
                 cap: int, kps: wp.array2d(dtype=wp.float32), counts: wp.array(dtype=wp.int32)):
        # CPU, one thread per band (one launch per pool thread): claim chunks of rows [rows[c], rows[c + 1]) until none
        # is left, so a thread that starts late or runs slowly does less, and no thread waits for another. sync[0]
        # counts claims: each frame makes exactly nc + bands (every band stops at its first claim past the chunks), so
        # claim k is chunk k mod (nc + bands), with no reset; sync[1] counts finished chunks (nc a frame): the band that
        # finishes a frame's last one writes the keypoints
        nc = rows.shape[0] - 1
        while True:
            c = int(fetch_add(sync, 0, wp.int64(1)) % wp.int64(nc + bands))
            if c >= nc:
                break
            chunk_cpu(img, H, W, t, nonmax, wp.max(rows[c], 3), wp.min(rows[c + 1], H - 3), code, bits, wpr, dirty,
                      dwpr, halo, scratch)
            if (fetch_add(sync, 1, wp.int64(1)) + wp.int64(1)) % wp.int64(nc) == wp.int64(0):
                write_cpu(code, bits, H, W, wpr, with_score, cap, kps, counts)

    @wp.kernel(enable_backward=False, module=CPU_MODULE)
    def gray_cpu(src: wp.array(dtype=wp.uint8), C: int, dst: wp.array(dtype=wp.uint8), p0: int, p1: int):
        # CPU, one thread per band: pixels [p0, p1)
        gray_span(src, C, dst, p0, p1)

    return SimpleNamespace(gray_rows=gray_rows, score_pixels=score_pixels, nms_count_tiled=nms_count_tiled,
                           scan_rows_tiled=scan_rows_tiled, write_tiled=write_tiled, band_cpu=band_cpu,
                           gray_cpu=gray_cpu)


KERNELS = KernelTable(_build, keys=[()])
