"""Sensor intensities (Eq. 55) and sensor maps (Eq. 56) as Warp kernels.

Eq. 55, per axis, from consecutive samples s[n-1], s[n]:  r = (s[n-1] - s[n]) / (s[n-1] + s[n]),
lambda = scale * (1 - r), scale = 128 / delta (the paper's delta_max / 2; docs/conventions.md).

Eq. 56 on normalised intensities (c = 1): I = I_n / 255, l = lambda / 255, I_s = (I + l) / 2,
Lambda_t = (I_s + l) / (1 + I_s l), output round(255 Lambda_t) (half up) as uint8. For a fixed lambda this
is a function of one byte, so a sensor map is a gather through a 256-entry table per axis, and a map's
histogram is the image's histogram pushed through that table (no pixel pass). Both formulas are the device
functions of :mod:`.func_geometry` (``eq55_lambda``'s formula, ``eq56_value``), called here.
"""

from types import SimpleNamespace

import warp as wp

from . import swar as S
from .func_geometry import eq55_formula
from .func_geometry import eq56_value as map_value  # Eq. 56 for one byte value; a non-finite lambda maps to 0
from .registry import KernelTable

__all__ = [
    "GATHER_BLOCK", "GATHER_BLOCKS_PER_SM", "GATHER_MAPS", "KERNELS", "NAN", "RANGE_AS_GIVEN", "RANGE_BLACK",
    "RANGE_CLIP", "RANGE_WRAP", "RANGE_ZERO", "ZERO_NAN", "ZERO_PREVIOUS", "ZERO_SCALE", "block_sync", "byte_perm",
    "intensity", "is_green_max", "load_row_word", "load_word", "lookup4", "map_hist_add", "map_hist_zero",
    "map_value", "range_lambda", "store_row_word", "store_word", "strict_green", "tab_get", "tab_set",
    "table_value", "transpose4", "vcmpgtu4", "vcmpltu4",
]

# -O3 for the CPU backend too (its default is -O2): loop unswitching and unrolling pay off in the per-byte loops
wp.set_module_options({"optimization_level": 3})

NAN = wp.constant(wp.float64(float("nan")))

# zero-denominator policies (|s[n-1] + s[n]| < eps)
ZERO_PREVIOUS = 0  # the previous lambda of the same axis, else scale
ZERO_SCALE = 1  # scale (r = 0)
ZERO_NAN = 2  # undefined: NaN (the map is black and flagged invalid)
# out-of-range policies (lambda outside [0, 255])
RANGE_ZERO = 0  # lambda = 0 (whose map, Eq. 56, is I/2: not black)
RANGE_CLIP = 1
RANGE_WRAP = 2
RANGE_BLACK = 3  # the paper's "the sensor map remains black": lambda is kept as computed, its table is all 0
RANGE_AS_GIVEN = -1  # tables only (sensor_lut): Eq. 56 of the lambda as given, no range check


@wp.func
def intensity(sp: wp.float64, sc: wp.float64, scale: wp.float64, eps: wp.float64, prev: wp.float64,
              zero_policy: int, range_policy: int) -> wp.float64:
    """Eq. 55 for one axis with the project's policies; NaN for non-finite samples."""
    nan = NAN
    if not (wp.isfinite(sp) and wp.isfinite(sc)):
        return nan
    den = sp + sc
    lam = wp.float64(0.0)
    if wp.abs(den) < eps:
        if zero_policy == ZERO_NAN:
            return nan
        lam = scale
        if zero_policy == ZERO_PREVIOUS and wp.isfinite(prev):
            lam = prev
    else:
        lam = eq55_formula(sp, sc, scale, den)
    return range_lambda(lam, range_policy)


@wp.func
def range_lambda(lam: wp.float64, range_policy: int) -> wp.float64:
    """lambda under the out-of-range policy: outside [0, 255], 0 (zero), clamped (clip) or mod 256 (wrap); black
    (and RANGE_AS_GIVEN) keep it, :func:`table_value` makes black's table 0. NaN passes through."""
    if lam < wp.float64(0.0) or lam > wp.float64(255.0):
        if range_policy == RANGE_CLIP:
            lam = wp.clamp(lam, wp.float64(0.0), wp.float64(255.0))
        elif range_policy == RANGE_WRAP:
            lam = lam - wp.float64(256.0) * wp.floor(lam / wp.float64(256.0))
        elif range_policy == RANGE_ZERO:
            lam = wp.float64(0.0)
    return lam


@wp.func
def table_value(v: int, lam: wp.float64, range_policy: int) -> wp.uint8:
    """Entry v of lambda's Eq. 56 table under the out-of-range policy: 0 (a black map) under RANGE_BLACK for lambda
    outside [0, 255], else :func:`map_value`."""
    if range_policy == RANGE_BLACK and (lam < wp.float64(0.0) or lam > wp.float64(255.0)):
        return wp.uint8(0)
    return map_value(v, lam)


# -- uint8 data as uint32 words, and byte-lane arithmetic (the CUDA kernels; each has a portable CPU form) -----
# Warp's array accessors read one element a load: these read and write 4 bytes (one coalesced 32-bit access per
# lane), little-endian, so byte j of word w is element 4 w + j. Callers keep the base pointers and row strides
# 4-aligned (FramePass pads its rows; sensor_map falls back to the byte kernel otherwise).

@wp.func_native("return reinterpret_cast<const wp::uint32*>(a.data)[i];")
def load_word(a: wp.array(dtype=wp.uint8), i: int) -> wp.uint32: ...


@wp.func_native("reinterpret_cast<wp::uint32*>(a.data)[i] = v;")
def store_word(a: wp.array(dtype=wp.uint8), i: int, v: wp.uint32): ...


@wp.func_native("return reinterpret_cast<const wp::uint32*>(a.data + row * a.strides[0])[i];")
def load_row_word(a: wp.array2d(dtype=wp.uint8), row: int, i: int) -> wp.uint32: ...


@wp.func_native("reinterpret_cast<wp::uint32*>(a.data + row * a.strides[0])[i] = v;")
def store_row_word(a: wp.array2d(dtype=wp.uint8), row: int, i: int, v: wp.uint32): ...


@wp.func_native("""
#if defined(__CUDA_ARCH__)
return __byte_perm(x, y, s);
#else
const wp::uint64 xy = (wp::uint64(y) << 32) | x;
wp::uint32 r = 0;
for (int j = 0; j < 4; ++j) r |= wp::uint32((xy >> (8 * ((s >> (4 * j)) & 7u))) & 0xFFu) << (8 * j);
return r;
#endif
""")
def byte_perm(x: wp.uint32, y: wp.uint32, s: wp.uint32) -> wp.uint32:
    """CUDA's __byte_perm: byte j of the result is byte (s >> 4 j) & 7 of the 8 bytes y:x (selector bit 3 unused)."""
    ...


@wp.func_native("""
#if defined(__CUDA_ARCH__)
return __vcmpltu4(a, b);
#else
wp::uint32 r = 0;
for (int j = 0; j < 32; j += 8) r |= (((a >> j) & 0xFFu) < ((b >> j) & 0xFFu) ? 0xFFu : 0u) << j;
return r;
#endif
""")
def vcmpltu4(a: wp.uint32, b: wp.uint32) -> wp.uint32:
    """Per byte: 0xFF where a < b, else 0."""
    ...


@wp.func_native("""
#if defined(__CUDA_ARCH__)
return __vcmpgtu4(a, b);
#else
wp::uint32 r = 0;
for (int j = 0; j < 32; j += 8) r |= (((a >> j) & 0xFFu) > ((b >> j) & 0xFFu) ? 0xFFu : 0u) << j;
return r;
#endif
""")
def vcmpgtu4(a: wp.uint32, b: wp.uint32) -> wp.uint32:
    """Per byte: 0xFF where a > b, else 0."""
    ...


@wp.func
def transpose4(t0: wp.uint32, t1: wp.uint32, t2: wp.uint32, t3: wp.uint32, i: int) -> wp.uint32:
    """Byte i of each of t0..t3, as the bytes 0..3 of one word (a 4 x 4 byte transpose, one output row)."""
    lo = byte_perm(t0, t1, wp.uint32(0x5140))  # t0.0 t1.0 t0.1 t1.1
    hi = byte_perm(t2, t3, wp.uint32(0x5140))
    if i >= 2:
        lo = byte_perm(t0, t1, wp.uint32(0x7362))  # t0.2 t1.2 t0.3 t1.3
        hi = byte_perm(t2, t3, wp.uint32(0x7362))
    if i % 2 == 0:
        return byte_perm(lo, hi, wp.uint32(0x5410))
    return byte_perm(lo, hi, wp.uint32(0x7632))


@wp.func_native("return t.data(wp::tile_coord(i));")
def tab_get(t: wp.tile[wp.uint32, 1024], i: int) -> wp.uint32: ...


@wp.func_native("t.data(wp::tile_coord(i)) = v;")
def tab_set(t: wp.tile[wp.uint32, 1024], i: int, v: wp.uint32): ...


@wp.func_native("WP_TILE_SYNC();")
def block_sync(): ...


#: maps one gather launch writes (4 per packed table word, 4 words a table entry)
GATHER_MAPS = 16
#: threads per block of the gather and blocks per SM it is sized for (launch bounds: <= 40 registers, 6 blocks)
GATHER_BLOCK = 256
GATHER_BLOCKS_PER_SM = 6


@wp.func
def lookup4(tab: wp.tile[wp.uint32, 1024], q: int, x: wp.uint32) -> wp.vec4ui:
    """The packed table words (4 maps each) of group q for the 4 bytes of x."""
    o = q * 256
    m8 = wp.uint32(0xFF)
    return wp.vec4ui(tab_get(tab, o + int(x & m8)), tab_get(tab, o + int((x >> wp.uint32(8)) & m8)),
                     tab_get(tab, o + int((x >> wp.uint32(16)) & m8)), tab_get(tab, o + int(x >> wp.uint32(24))))


@wp.func
def strict_green(gv: int, a: int, b: int) -> int:
    """The strict-green test: 1 if the green value ``gv`` is strictly larger than both other colour values ``a``,
    ``b`` (a tie does not count), else 0."""
    if a < gv and b < gv:
        return 1
    return 0


@wp.func
def is_green_max(px: wp.array(dtype=wp.uint8), base: int, g: int, C: int) -> int:
    """:func:`strict_green` of the pixel at ``base`` (C >= 3 channels, green at channel ``g`` < 3; alpha, channel 3,
    does not compete)."""
    # the two other colour channels of {0, 1, 2}
    a = int(g == 0)
    b = 2 - int(g == 2)
    return strict_green(int(px[base + g]), int(px[base + a]), int(px[base + b]))


@wp.func
def map_hist_zero(out: wp.array3d(dtype=wp.int64), m: int, c: int):
    """Clear map m's histogram of channel c (``out[m, c, :] = 0``)."""
    for v in range(256):
        out[m, c, v] = wp.int64(0)


@wp.func
def map_hist_add(out: wp.array3d(dtype=wp.int64), lut: wp.array2d(dtype=wp.uint8), m: int, c: int, v: int,
                 count: wp.int64):
    """Add ``count`` pixels of value v in channel c to map m's histogram: a map value is a function of the byte alone
    (Eq. 56), so they all land in bin ``lut[m, v]`` (a map's histogram needs no pass over its pixels)."""
    w = int(lut[m, v])
    out[m, c, w] = out[m, c, w] + count


def _build():
    """``KERNELS[()]``: every kernel of the module (none depends on a dtype)."""

    @wp.kernel(enable_backward=False)
    def _intensity_sequence(samples: wp.array2d(dtype=wp.float64), scale: wp.float64, eps: wp.float64,
                            zero_policy: int, range_policy: int, prev0: wp.array(dtype=wp.float64),
                            out: wp.array2d(dtype=wp.float64)):
        """lambda for every consecutive pair of an (N, A) sample sequence: one thread per axis, in order, so the
        "previous" policy sees the lambda of the pair before."""
        a = wp.tid()
        prev = prev0[a]
        for n in range(1, samples.shape[0]):
            lam = intensity(samples[n - 1, a], samples[n, a], scale, eps, prev, zero_policy, range_policy)
            out[n - 1, a] = lam
            if wp.isfinite(lam):
                prev = lam

    @wp.kernel(enable_backward=False)
    def _intensity_pairs(sp: wp.array(dtype=wp.float64), sc: wp.array(dtype=wp.float64),
                         prev: wp.array(dtype=wp.float64), scale: wp.float64, eps: wp.float64, zero_policy: int,
                         range_policy: int, out: wp.array(dtype=wp.float64)):
        i = wp.tid()
        out[i] = intensity(sp[i], sc[i], scale, eps, prev[i], zero_policy, range_policy)

    @wp.kernel(enable_backward=False)
    def _lut(lam: wp.array(dtype=wp.float64), range_policy: int, lut: wp.array2d(dtype=wp.uint8)):
        m, v = wp.tid()
        lut[m, v] = table_value(v, range_lambda(lam[m], range_policy), range_policy)

    @wp.kernel(enable_backward=False)
    def _gather_maps(image: wp.array(dtype=wp.uint8), lut: wp.array2d(dtype=wp.uint8),
                     out: wp.array2d(dtype=wp.uint8), start: int, n: int, chunk: int):
        """out[m, b] = lut[m, image[b]] for every map m: each input byte is read once, eight bytes a step."""
        t = wp.tid()
        b0 = start + t * chunk
        b1 = wp.min(b0 + chunk, n)
        nm = lut.shape[0]
        b = b0
        while b + 8 <= b1:
            w = S.ld8(image, b)
            for m in range(nm):
                S.st8_row(out, m, b, S.lookup8(lut, m, w))
            b += 8
        while b < b1:
            v = int(image[b])
            for m in range(nm):
                out[m, b] = lut[m, v]
            b += 1

    @wp.kernel(enable_backward=False, launch_bounds=(GATHER_BLOCK, GATHER_BLOCKS_PER_SM), grid_stride=False)
    def _gather_words(image: wp.array(dtype=wp.uint8), n: int, nw: int, lut: wp.array2d(dtype=wp.uint8), m0: int,
                      mc: int, out: wp.array2d(dtype=wp.uint8), nblk: int):
        """CUDA form of ``gather_maps`` for maps m0 .. m0 + mc - 1 (mc <= 16): a grid-stride loop over uint32 words.

        The block packs the tables into shared memory first, 4 maps per word (byte i: map 4 q + i), so one shared
        load serves 4 maps; a 4 x 4 byte transpose then gives each map's output word, written with one 32-bit
        store."""
        blk, lane = wp.tid()
        bd = wp.block_dim()
        stride = nblk * bd
        w = blk * bd + lane
        # the first word is requested before the table is built: both latencies overlap
        x = wp.uint32(0)
        if w < nw:
            x = load_word(image, w)
        tab = wp.tile_zeros(shape=1024, dtype=wp.uint32, storage="shared")
        for e in range(lane, 1024, bd):
            q = e // 256
            v = e % 256
            word = wp.uint32(0)
            for i in range(4):
                if 4 * q + i < mc:
                    word = word | (wp.uint32(lut[m0 + 4 * q + i, v]) << wp.uint32(8 * i))
            tab_set(tab, e, word)
        block_sync()
        ng = (mc + 3) // 4
        while w < nw:
            # the next word is requested before this one is stored: its latency hides behind the lookups
            wn = w + stride
            xn = wp.uint32(0)
            if wn < nw:
                xn = load_word(image, wn)
            for q in range(4):
                if q < ng:
                    t = lookup4(tab, q, x)
                    for i in range(4):
                        if 4 * q + i < mc:
                            store_row_word(out, m0 + 4 * q + i, w, transpose4(t[0], t[1], t[2], t[3], i))
            x = xn
            w = wn
        # the bytes after the last whole word (n % 4 of them), one per thread
        e = 4 * nw + blk * bd + lane
        if e < n:
            v = int(image[e])
            for j in range(mc):
                out[m0 + j, e] = lut[m0 + j, v]

    @wp.kernel(enable_backward=False)
    def _map_histograms(hist: wp.array2d(dtype=wp.int64), lut: wp.array2d(dtype=wp.uint8),
                        out: wp.array3d(dtype=wp.int64)):
        """The histogram of each map from the image histogram: out[m, c, lut[m, v]] += hist[c, v]."""
        m, c = wp.tid()
        map_hist_zero(out, m, c)
        for v in range(256):
            map_hist_add(out, lut, m, c, v, hist[c, v])

    @wp.kernel(enable_backward=False)
    def _green_count(images: wp.array(dtype=wp.uint8), npix: int, C: int, g: int, counts: wp.array(dtype=wp.int64),
                     p_start: int, pix_chunk: int):
        """Per image (dim 0) count pixels whose green channel is the strict maximum; rows of pixels per thread,
        from pixel ``p_start`` (a CPU band adds into its own ``counts``)."""
        m, t = wp.tid()
        p0 = p_start + t * pix_chunk
        s = wp.int64(0)
        base0 = m * npix * C
        for p in range(p0, wp.min(p0 + pix_chunk, npix)):
            s += wp.int64(is_green_max(images, base0 + p * C, g, C))
        if s > wp.int64(0):
            wp.atomic_add(counts, m, s)

    return SimpleNamespace(intensity_sequence=_intensity_sequence, intensity_pairs=_intensity_pairs, lut=_lut,
                           gather_maps=_gather_maps, gather_words=_gather_words, map_histograms=_map_histograms,
                           green_count=_green_count)


KERNELS = KernelTable(_build, keys=[()])
