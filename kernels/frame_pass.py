"""The fused per-frame pass: superimposition, sensor maps, histograms and green counts in one read of the frame.

Per frame, with M map axes, and all arguments fixed (so a CUDA graph can replay the launches):

The kernels are in :data:`KERNELS` (``KERNELS[()]``: begin, joint, end, begin_tiled; ``KERNELS[(A, C)].band``;
``KERNELS[(A, C, R, block_dim, min_blocks)].pass_words``: see :func:`_build`).

CPU (``begin``, then one ``band`` launch per row band side by side on the package's thread pool, then
``joint`` and ``end``): ``begin`` (M x 256 threads) computes lambda of every map from the previous and current
samples (Eq. 55, with the project's policies) and the map tables (Eq. 56). A band (``KERNELS[(A, C)].band``, whole
rows of the frame) walks its bytes in groups of whole words and whole pixels (8 bytes for C = 1, 24 for C = 3, 16 for
C = 4): per 8-byte word, Eq. 48's window with byte lanes in a uint64 (kernels/swar.py: one word load of the frame,
the previous frame and the ring, N as four uint16 lanes per word; for k = 2 N is the new difference and nothing is
read back), the uint8 view of N_k the same way, the requested map images (eight table lookups, one word store) and
both histograms (plain increments into the band's own counters, pixel p into replica p % HIST_REPLICAS so runs of
equal values do not serialise on one counter). Per pixel, one increment of a joint histogram of
(G, max(B, R)) (and of (G, min(B, R)) when some table falls): every Eq. 56 table is monotone in v, so map m's green
value lut[G] is strictly the largest iff max(B, R) < ps[G] (ps[G] the first index of G's plateau) for a
non-decreasing table, iff min(B, R) > pe[G] for a non-increasing one; the green count of every map then comes from
the joint histogram (``joint``: prefix sums per G; ``end``: one lookup per G and map), and the pass costs the same
for 1 or 16 axes. A table that is neither (none is, but it is checked) is tested pixel by pixel. Bytes that do not
fill a group at a band's end take the scalar form. ``end`` (M x C threads) sums the band partials in band order
(so results do not depend on the thread count), pushes the image histogram through the tables (the map histograms:
no pixel pass) and keeps the samples for the next frame.

CUDA (``begin_tiled``, then ``pass_words``): two launches, designed for the copy bandwidth.

* ``begin_tiled`` (one block per map) computes lambda and the table, and from the table the two things the pixel
  pass reads from shared memory, packed 4 maps to a uint32 word (byte i: map 4 q + i, word v of group q):
  ``tab`` (the tables) and ``thr`` (green thresholds, below). It also classifies each table as non-decreasing,
  non-increasing or neither (``flags``).
* ``pass_words``: a persistent grid (one block of ``BLOCK_DIM`` threads per SM by default) walks the frame as
  uint32 words, a grid-stride loop whose next frame word is loaded before the current one is processed. Per word:
  prev, the ring slot and N (4 uint16 as one uint64) are read and written 4 lanes at a time (``__vabsdiffu4``,
  ``__vadd2``/``__vsub2``: exact modular uint16 lanes, as the scalar code); the view of N is 4 bytes (``__vminu2``
  and one byte permute for "saturate"); both histograms count with one shared-memory atomic per byte on ``R``
  replica columns (the ``acc`` of :data:`relvis_warp.kernels.histograms.KERNELS`, no block barrier per value);
  each map image gets one 32-bit store per word: one shared load of ``tab`` per byte serves 4 maps, a 4 x 4 byte
  transpose gives the 4 output words.
* Green counts without table lookups of the other channels: every Eq. 56 table is monotone in v (non-decreasing
  for lambda <= 255, non-increasing above: the first frame's lambda = 128 / delta is not range-checked), so for a
  non-decreasing table the green value lut[G] is strictly the largest iff max(B, R) < ps[G], ps[G] the first index
  of G's plateau (lut[ps[G]] = lut[G]); for a non-increasing one iff min(B, R) > pe[G] (the last index of the
  plateau), i.e. 255 - min(B, R) < 255 - pe[G]. ``thr`` holds ps or 255 - pe, so a pixel costs one shared load and
  one byte-wise compare (``__vcmpltu4``) per 4 maps; a table that is neither (none is, but it is checked) takes
  the three lookups. Counts are 16-bit lanes of 8 registers (a thread sees < 65536 pixels: ``MAX_ITERS``).
* The end of the block: replicas summed into global int64 counters (one atomic per non-empty bin), green sums
  (warp reductions into shared memory, one global atomic per map); then a ticket: the last block to finish
  (``__threadfence`` before the ticket) reads the counters back with atomic exchanges (leaving them zero for the
  next frame: no memset launch), writes ``hist``, ``hist_N``, ``green``, the map histograms (the image histogram
  scattered through the tables in shared memory) and the window/sample bookkeeping.

The same kernels run on Warp's CPU backend (one lane per block, or real lanes with ``wp.config.enable_cpu_blocks``),
where every CUDA intrinsic has a portable form: that is how the tests check the CUDA arithmetic without a GPU.
"""

from types import SimpleNamespace

import warp as wp

from . import histograms as _hist
from . import superimpose as _si
from . import swar as S
from .histograms import MODE_DIRECT
from .registry import KernelTable
from .sensor_map import (
    block_sync,
    byte_perm,
    intensity,
    load_row_word,
    load_word,
    lookup4,
    map_hist_add,
    map_hist_zero,
    store_row_word,
    store_word,
    strict_green,
    tab_get,
    table_value,
    transpose4,
    vcmpgtu4,
    vcmpltu4,
)
from .superimpose import mean16, mean32, window_advance

# -O3 for the CPU backend too (its default is -O2): loop unswitching and unrolling pay off in the per-byte loops
wp.set_module_options({"optimization_level": 3})

__all__ = [
    "BAND_FLAGS", "BEGIN_BLOCK", "BLOCK_DIM", "BLOCKS_PER_SM", "CHANNELS", "FLAG_WORDS", "HIST_REPLICAS", "JOINT_BINS",
    "JOINT_REPLICAS", "KERNELS", "MAX_BINS", "MAX_ITERS", "MAX_MAPS", "NEED_MIN", "PASS_STATE", "SLOTS", "TAB_WORDS",
    "TICKET_SLOT", "replicas", "shared_bytes",
]

MAX_MAPS = 16
#: channel counts of a frame
CHANNELS = (1, 3, 4)
MAX_BINS = 4 * 256  # C <= 4 channels x 256 values

VEC8U = wp.types.vector(8, wp.uint32)

#: per-band CPU counters: [0, MAX_MAPS) direct green counts, then whether a table is non-increasing
NEED_MIN = wp.constant(16)
BAND_FLAGS = 20
#: replica histograms of a CPU band: pixel p counts into replica p % HIST_REPLICAS, so runs of equal values (real
#: frames, N's view) do not serialise on one counter's store-to-load round trip; (G, max) / (G, min) likewise
HIST_REPLICAS = 4
JOINT_REPLICAS = 2
JOINT_BINS = 65536

# pass_state: [0] frames seen, [1] ring slot, [2] window full, [3] have previous samples
PASS_STATE = 4

#: threads per block of the CUDA pass, and blocks per SM (the grid is persistent: sm_count * BLOCKS_PER_SM blocks)
BLOCK_DIM = 1024
BLOCKS_PER_SM = 1
#: threads per block of ``begin_tiled`` (one block per map, one thread per table entry)
BEGIN_BLOCK = 256
#: most words one thread of the pass may take: its 16-bit green counters see at most 2 pixels a word (and the
#: tail thread 2 more)
MAX_ITERS = 32000
#: the packed tables: 4 groups of 4 maps x 256 words
TAB_WORDS = 1024
#: shared slots of the pass: per-map green sums, then the block's ticket
SLOTS = MAX_MAPS + 4
TICKET_SLOT = MAX_MAPS
#: kinds of a table (``flags``): bytes of flags[q] mark non-increasing maps of group q, of flags[4 + q] neither
FLAG_WORDS = 8


def shared_bytes(C: int, R: int) -> int:
    """Dynamic shared memory of ``pass_words`` (two histograms, two tables, the kinds, the slots)."""
    return 2 * C * 256 * R * 4 + 2 * TAB_WORDS * 4 + FLAG_WORDS * 4 + SLOTS * 4


def replicas(C: int, max_shared: int = 227 * 1024, block_dim: int = BLOCK_DIM) -> int:
    """Replica columns of the pass's two shared histograms: 32 (one per lane of a warp, so two lanes of a warp
    never count into one address: no bank conflicts either) when they fit a block's shared memory (227 KiB on
    H100 / H200: C <= 3), else the most that fit (16 for C = 4 there)."""
    R = 32
    while R > 1 and shared_bytes(C, R) + 4 * block_dim + 1024 > max_shared:
        R //= 2
    return R


# -- byte-lane arithmetic on uint32 words (CUDA SIMD intrinsics; a portable form for the CPU backend) -----------

@wp.func_native("""
#if defined(__CUDA_ARCH__)
return __vabsdiffu4(a, b);
#else
wp::uint32 r = 0;
for (int j = 0; j < 32; j += 8) {
    const wp::uint32 x = (a >> j) & 0xFFu, y = (b >> j) & 0xFFu;
    r |= (x > y ? x - y : y - x) << j;
}
return r;
#endif
""")
def vabsdiffu4(a: wp.uint32, b: wp.uint32) -> wp.uint32:
    """|a - b| per byte (Eq. 48's max - min)."""
    ...


@wp.func_native("""
#if defined(__CUDA_ARCH__)
return __vadd2(a, b);
#else
return ((a + b) & 0xFFFFu) | (((a >> 16) + (b >> 16)) << 16);
#endif
""")
def vadd2(a: wp.uint32, b: wp.uint32) -> wp.uint32:
    """Per uint16 lane, modulo 2^16 (what uint16 arithmetic does)."""
    ...


@wp.func_native("""
#if defined(__CUDA_ARCH__)
return __vsub2(a, b);
#else
return ((a - b) & 0xFFFFu) | (((a >> 16) - (b >> 16)) << 16);
#endif
""")
def vsub2(a: wp.uint32, b: wp.uint32) -> wp.uint32:
    """Per uint16 lane, modulo 2^16."""
    ...


@wp.func_native("""
#if defined(__CUDA_ARCH__)
return __vminu2(a, b);
#else
const wp::uint32 lo = (a & 0xFFFFu) < (b & 0xFFFFu) ? (a & 0xFFFFu) : (b & 0xFFFFu);
const wp::uint32 hi = (a >> 16) < (b >> 16) ? (a >> 16) : (b >> 16);
return lo | (hi << 16);
#endif
""")
def vminu2(a: wp.uint32, b: wp.uint32) -> wp.uint32:
    """Per uint16 lane."""
    ...


@wp.func_native("return reinterpret_cast<const wp::uint64*>(a.data)[i];")
def load_u64_16(a: wp.array(dtype=wp.uint16), i: int) -> wp.uint64: ...


@wp.func_native("reinterpret_cast<wp::uint64*>(a.data)[i] = v;")
def store_u64_16(a: wp.array(dtype=wp.uint16), i: int, v: wp.uint64): ...


@wp.func_native("return reinterpret_cast<const wp::uint64*>(a.data)[i];")
def load_u64_32(a: wp.array(dtype=wp.uint32), i: int) -> wp.uint64: ...


@wp.func_native("reinterpret_cast<wp::uint64*>(a.data)[i] = v;")
def store_u64_32(a: wp.array(dtype=wp.uint32), i: int, v: wp.uint64): ...


@wp.func_native("""
#if defined(__CUDA_ARCH__)
__threadfence();
#endif
""")
def fence():
    """Device-scope memory fence (the CPU backend runs blocks one after another: nothing to order)."""
    ...


@wp.func_native("return t.data(wp::tile_coord(i));")
def slot_get(t: wp.tile[wp.int32, SLOTS], i: int) -> int: ...


@wp.func_native("t.data(wp::tile_coord(i)) = v;")
def slot_set(t: wp.tile[wp.int32, SLOTS], i: int, v: int): ...


@wp.func_native("""
#if defined(__CUDA_ARCH__)
#if __CUDA_ARCH__ >= 800
const unsigned s = __reduce_add_sync(0xffffffffu, (unsigned)v);
#else
unsigned s = (unsigned)v;
for (int o = 16; o > 0; o >>= 1) s += __shfl_down_sync(0xffffffffu, s, o);
#endif
if ((threadIdx.x & 31) == 0 && s != 0) atomicAdd(&t.data(wp::tile_coord(i)), (int)s);
#else
t.data(wp::tile_coord(i)) += v;
#endif
""")
def slot_add_warp(t: wp.tile[wp.int32, SLOTS], i: int, v: int):
    """Add v of every lane to slot i: one warp reduction, one shared atomic per warp. Every lane of the warp must
    call it (the CPU backend's lanes never run concurrently: a plain add)."""
    ...


@wp.func_native("return t.data(wp::tile_coord(i));")
def kind_get(t: wp.tile[wp.uint32, FLAG_WORDS], i: int) -> wp.uint32: ...


@wp.func
def green_px(px: wp.uint32, g: int, ng: int, tab: wp.tile[wp.uint32, TAB_WORDS], thr: wp.tile[wp.uint32, TAB_WORDS],
             kinds: wp.tile[wp.uint32, FLAG_WORDS], special: int, cnt: VEC8U) -> VEC8U:
    """Count the pixel (channels 0..2 in bytes 0..2 of px) in every map where its green value is the strict maximum.

    Map 4 q + i has its count in the 16-bit lane i // 2 of cnt[2 q + i % 2]."""
    c0 = int(px & wp.uint32(0xFF))
    c1 = int((px >> wp.uint32(8)) & wp.uint32(0xFF))
    c2 = int((px >> wp.uint32(16)) & wp.uint32(0xFF))
    gv = c1
    o1 = c0
    o2 = c2
    if g == 0:
        gv = c0
        o1 = c1
    elif g == 2:
        gv = c2
        o2 = c1
    kn = wp.uint32(wp.max(o1, o2)) * wp.uint32(0x01010101)
    kf = wp.uint32(0)
    if special != 0:
        kf = wp.uint32(255 - wp.min(o1, o2)) * wp.uint32(0x01010101)
    out = cnt
    for q in range(4):
        if q < ng:
            # non-decreasing table: max(B, R) < ps[G]; non-increasing: 255 - min(B, R) < 255 - pe[G]
            win = wp.uint32(0)
            if special == 0:
                win = vcmpltu4(kn, tab_get(thr, q * 256 + gv))
            else:
                # some table is not non-decreasing (lambda > 255, or neither kind): the general form
                flip = kind_get(kinds, q)
                gen = kind_get(kinds, 4 + q)
                win = vcmpltu4((kn & ~flip) | (kf & flip), tab_get(thr, q * 256 + gv))
                if gen != wp.uint32(0):
                    tg = tab_get(tab, q * 256 + gv)
                    wg = vcmpgtu4(tg, tab_get(tab, q * 256 + o1)) & vcmpgtu4(tg, tab_get(tab, q * 256 + o2))
                    win = (win & ~gen) | (wg & gen)
            w1 = win & wp.uint32(0x01010101)
            out[2 * q] = out[2 * q] + (w1 & wp.uint32(0x00010001))
            out[2 * q + 1] = out[2 * q + 1] + ((w1 >> wp.uint32(8)) & wp.uint32(0x00010001))
    return out


# -- CPU: begin, rows, end --------------------------------------------------------------------------------------

@wp.func
def _advance(state: wp.array(dtype=wp.int32), diffs: int):
    """After a frame: count it, and the next frame's ring slot and whether it evicts one (diffs = k - 1); from now
    on there are previous samples."""
    window_advance(state, diffs)
    state[3] = 1


@wp.func
def _table_kinds(lut: wp.array2d(dtype=wp.uint8), m: int) -> int:
    """Bit 0: table m is non-decreasing in v; bit 1: non-increasing (a constant table is both)."""
    up = int(1)
    down = int(2)
    for v in range(1, 256):
        a = S.byte_at_row(lut, m, v - 1)
        b = S.byte_at_row(lut, m, v)
        if b < a:
            up = 0
        if b > a:
            down = 0
    return up | down


@wp.func
def _green_kind(kinds: int) -> int:
    """How a map's strict-green count is found: 0 from the (G, max) joint histogram (non-decreasing table),
    1 from the (G, min) one (non-increasing), 2 by testing every pixel (neither; no Eq. 56 table is)."""
    if kinds & 1 != 0:
        return 0
    if kinds & 2 != 0:
        return 1
    return 2


def _build_band(A, C: int) -> SimpleNamespace:
    """``band``: the CPU band kernel for accumulator dtype A and C channels (see the module doc)."""
    sfx = f"{A.__name__}_c{C}"
    window = _si.KERNELS[A]
    window_update = window.window_update
    display_value = window.display_value
    window_word = window.window_word
    display_word = window.display_word
    #: bytes a group: whole words and whole pixels
    GROUP = {1: 8, 3: 24, 4: 16}[C]
    WORDS = GROUP // 8
    PIX = GROUP // C
    R = HIST_REPLICAS

    @wp.func
    def byte_tail(frame: wp.array(dtype=wp.uint8), b: int, c: int, first: int, slot: int, full: int,
                  prev: wp.array(dtype=wp.uint8), ring: wp.array2d(dtype=wp.uint8), acc: wp.array(dtype=A),
                  lut: wp.array2d(dtype=wp.uint8), n_maps: int, write_maps: int, maps: wp.array2d(dtype=wp.uint8),
                  mode: int, denom: A, write_view: int, view: wp.array(dtype=wp.uint8),
                  hist: wp.array(dtype=wp.int32), histn: wp.array(dtype=wp.int32)):
        """One byte the groups leave over (fewer than a group at the band's end), in scalar form."""
        v = frame[b]
        s = window_update(v, b, first, slot, full, prev, ring, acc)
        if write_maps != 0:
            for m in range(n_maps):
                maps[m, b] = lut[m, int(v)]
        dv = display_value(s, mode, denom)
        if write_view != 0:
            view[b] = dv
        S.inc(hist, c * 256 + int(v))
        S.inc(histn, c * 256 + int(dv))

    @wp.func
    def word(frame: wp.array(dtype=wp.uint8), b: int, o: int, first: int, slot: int, full: int,
             prev: wp.array(dtype=wp.uint8), ring: wp.array2d(dtype=wp.uint8), acc: wp.array(dtype=A),
             lut: wp.array2d(dtype=wp.uint8), n_maps: int, write_maps: int, maps: wp.array2d(dtype=wp.uint8),
             mode: int, denom: A, half: wp.uint32, magic: wp.uint64, write_view: int, view: wp.array(dtype=wp.uint8),
             hist: wp.array(dtype=wp.int32), histn: wp.array(dtype=wp.int32)):
        """Bytes b .. b + 7, byte o of a group (a constant after unrolling): Eq. 48's window, the view, the maps,
        both histograms (byte o + i: channel (o + i) % C, replica of its pixel)."""
        cw = S.ld8(frame, b)
        vw = display_word(window_word(cw, b, first, slot, full, prev, ring, acc), mode, denom, half, magic)
        if write_view != 0:
            S.st8(view, b, vw)
        if write_maps != 0:
            for m in range(n_maps):
                S.st8_row(maps, m, b, S.lookup8(lut, m, cw))
        for i in range(8):
            base = ((((o + i) // C) % R) * C + (o + i) % C) * 256
            S.inc(hist, base + S.lane8(cw, i))
            S.inc(histn, base + S.lane8(vw, i))

    @wp.func
    def green_pixel(frame: wp.array(dtype=wp.uint8), q: int, r: int, need_min: int, j1: wp.array(dtype=wp.int32),
                    j2: wp.array(dtype=wp.int32)):
        """Pixel at byte q into the joint histograms: (G, max(B, R)) always (entries with G <= max are never read),
        (G, min(B, R)) when a table is non-increasing."""
        gv = S.byte_at(frame, q + 1)
        x = S.byte_at(frame, q)
        y = S.byte_at(frame, q + 2)
        o = r * wp.static(JOINT_BINS) + gv * 256
        S.inc(j1, o + wp.max(x, y))
        if need_min != 0:
            S.inc(j2, o + wp.min(x, y))

    @wp.func
    def green_direct(frame: wp.array(dtype=wp.uint8), q: int, lut: wp.array2d(dtype=wp.uint8), n_maps: int,
                     flags: wp.array(dtype=wp.int32)):
        """A table that is neither non-decreasing nor non-increasing: test the pixel through it."""
        for m in range(n_maps):
            if _green_kind(_table_kinds(lut, m)) == 2:
                gv = S.byte_at_row(lut, m, S.byte_at(frame, q + 1))
                b = S.byte_at_row(lut, m, S.byte_at(frame, q))
                r = S.byte_at_row(lut, m, S.byte_at(frame, q + 2))
                if strict_green(gv, b, r) != 0:
                    flags[m] = flags[m] + 1

    @wp.kernel(enable_backward=False, name=f"_pass_band_{sfx}")
    def _pass_band(frame: wp.array(dtype=wp.uint8), b0: int, b1: int, green_on: int, state: wp.array(dtype=wp.int32),
                   prev: wp.array(dtype=wp.uint8), ring: wp.array2d(dtype=wp.uint8), acc: wp.array(dtype=A),
                   lut: wp.array2d(dtype=wp.uint8), n_maps: int, write_maps: int, maps: wp.array2d(dtype=wp.uint8),
                   mode: int, denom: A, half: wp.uint32, magic: wp.uint64, write_view: int,
                   view: wp.array(dtype=wp.uint8), hist: wp.array(dtype=wp.int32), histn: wp.array(dtype=wp.int32),
                   j1: wp.array(dtype=wp.int32), j2: wp.array(dtype=wp.int32), flags: wp.array(dtype=wp.int32)):
        """Bytes [b0, b1) of the frame (whole rows), one band: everything per byte, the green joint histograms per
        pixel, into this band's own partial counters (zeroed here)."""
        first = int(state[0] == 0)
        slot = state[1]
        full = state[2]
        need_min = int(0)
        neither = int(0)
        if green_on != 0:
            for m in range(n_maps):
                kind = _green_kind(_table_kinds(lut, m))
                if kind == 1:
                    need_min = 1
                if kind == 2:
                    neither = 1
        S.zero32(hist, hist.shape[0])
        S.zero32(histn, histn.shape[0])
        S.zero32(flags, flags.shape[0])
        flags[NEED_MIN] = need_min
        if green_on != 0:
            S.zero32(j1, j1.shape[0])
            if need_min != 0:
                S.zero32(j2, j2.shape[0])
        ng = (b1 - b0) // GROUP
        for t in range(ng):
            b = b0 + t * GROUP
            for w in range(WORDS):
                word(frame, b + 8 * w, 8 * w, first, slot, full, prev, ring, acc, lut, n_maps,
                     write_maps, maps, mode, denom, half, magic, write_view, view, hist, histn)
            if wp.static(C >= 3):
                if green_on != 0:
                    for p in range(PIX):
                        green_pixel(frame, b + p * C, p % wp.static(JOINT_REPLICAS), need_min, j1, j2)
        bt = b0 + ng * GROUP
        for b in range(bt, b1):
            byte_tail(frame, b, (b - b0) % C, first, slot, full, prev, ring, acc, lut, n_maps, write_maps, maps,
                      mode, denom, write_view, view, hist, histn)
        if wp.static(C >= 3):
            if green_on != 0:
                q = bt
                while q < b1:
                    green_pixel(frame, q, 0, need_min, j1, j2)
                    q += C
                if neither != 0:
                    q = b0
                    while q < b1:
                        green_direct(frame, q, lut, n_maps, flags)
                        q += C

    return SimpleNamespace(band=_pass_band)


# -- CUDA: begin (tables, thresholds, kinds) and the word pass --------------------------------------------------

@wp.func_native("return t.data(wp::tile_coord(i));")
def lut_get(t: wp.tile[wp.int32, 256], i: int) -> int: ...


@wp.func_native("t.data(wp::tile_coord(i)) = v;")
def lut_set(t: wp.tile[wp.int32, 256], i: int, v: int): ...


@wp.func_native("wp::tile_atomic_add_value(&t.data(wp::tile_coord(i)), 1);")
def count_inc(t: wp.tile[wp.int32, 2], i: int): ...


@wp.func_native("return t.data(wp::tile_coord(i));")
def count_get(t: wp.tile[wp.int32, 2], i: int) -> int: ...


def _build_frame() -> SimpleNamespace:
    """``KERNELS[()]``: the per-frame kernels around the pixel pass, the same for every dtype and channel count."""

    @wp.kernel(enable_backward=False)
    def _begin(prev_s: wp.array(dtype=wp.float64), cur_s: wp.array(dtype=wp.float64),
               prev_lam: wp.array(dtype=wp.float64), state: wp.array(dtype=wp.int32), scale: wp.float64,
               eps: wp.float64, zero_policy: int, range_policy: int, lam: wp.array(dtype=wp.float64),
               lut: wp.array2d(dtype=wp.uint8)):
        """CPU, thread (m, v): lambda of map m (Eq. 55) and its table entry v (Eq. 56)."""
        m, v = wp.tid()
        # the first frame of a stream has no s[n-1]: lambda = scale (r = 0)
        lm = scale
        if state[3] != 0:
            lm = intensity(prev_s[m], cur_s[m], scale, eps, prev_lam[m], zero_policy, range_policy)
        lut[m, v] = table_value(v, lm, range_policy)
        if v == 0:
            lam[m] = lm

    @wp.kernel(enable_backward=False)
    def _joint(j1: wp.array2d(dtype=wp.int32), j2: wp.array2d(dtype=wp.int32), flags: wp.array2d(dtype=wp.int32),
               e1: wp.array2d(dtype=wp.int32), f2: wp.array2d(dtype=wp.int32)):
        """CPU, after the bands, thread G: e1[G, t] = pixels (all bands) with green G and max(others) < t (t <= G);
        f2[G, t] = pixels with green G and min(others) > t (t >= G), the latter only when some table is
        non-increasing (``flags[0, NEED_MIN]``)."""
        G = wp.tid()
        nb = j1.shape[0]
        nr = wp.static(JOINT_REPLICAS)
        acc = int(0)
        e1[G, 0] = 0
        for x in range(G):
            for j in range(nb):
                for r in range(nr):
                    acc += j1[j, r * wp.static(JOINT_BINS) + G * 256 + x]
            e1[G, x + 1] = acc
        if flags[0, NEED_MIN] != 0:
            acc = int(0)
            f2[G, 255] = 0
            x = int(255)
            while x > G:
                for j in range(nb):
                    for r in range(nr):
                        acc += j2[j, r * wp.static(JOINT_BINS) + G * 256 + x]
                f2[G, x - 1] = acc
                x -= 1

    @wp.kernel(enable_backward=False)
    def _end(hist32: wp.array2d(dtype=wp.int32), histn32: wp.array2d(dtype=wp.int32),
             flags: wp.array2d(dtype=wp.int32), e1: wp.array2d(dtype=wp.int32), f2: wp.array2d(dtype=wp.int32),
             lut: wp.array2d(dtype=wp.uint8), lam: wp.array(dtype=wp.float64), cur_s: wp.array(dtype=wp.float64),
             n_maps: int, green_on: int, diffs: int, state: wp.array(dtype=wp.int32), hist: wp.array2d(dtype=wp.int64),
             histn: wp.array2d(dtype=wp.int64), map_hist: wp.array3d(dtype=wp.int64), green: wp.array(dtype=wp.int64),
             prev_s: wp.array(dtype=wp.float64), prev_lam: wp.array(dtype=wp.float64)):
        """CPU, after the bands, thread (m, c): the band partials summed in band order, the map histograms through
        the tables (no pixel pass), map m's green count, the bookkeeping for the next frame."""
        m, c = wp.tid()
        nb = hist32.shape[0]
        if m < n_maps:
            map_hist_zero(map_hist, m, c)
        nc = hist32.shape[1] // (256 * wp.static(HIST_REPLICAS))
        for v in range(256):
            h = int(0)
            hn = int(0)
            for j in range(nb):
                for r in range(wp.static(HIST_REPLICAS)):
                    i = (r * nc + c) * 256 + v
                    h += hist32[j, i]
                    hn += histn32[j, i]
            if m < n_maps:
                map_hist_add(map_hist, lut, m, c, v, wp.int64(h))
            if m == 0:
                hist[c, v] = wp.int64(h)
                histn[c, v] = wp.int64(hn)
        if c == 0 and m < n_maps:
            kind = _green_kind(_table_kinds(lut, m))
            tot = wp.int64(0)
            if green_on == 0:
                kind = 3  # fewer than 3 channels: no green
            if kind == 0:
                # strict green iff max(others) < ps[G], ps[G] the first index of G's plateau
                ps = int(0)
                for v in range(256):
                    if v > 0 and lut[m, v] != lut[m, v - 1]:
                        ps = v
                    tot += wp.int64(e1[v, ps])
            elif kind == 1:
                # iff min(others) > pe[G], pe[G] the last index of G's plateau
                pe = int(255)
                v = int(255)
                while v >= 0:
                    if v < 255 and lut[m, v] != lut[m, v + 1]:
                        pe = v
                    tot += wp.int64(f2[v, pe])
                    v -= 1
            elif kind == 2:
                for j in range(nb):
                    tot += wp.int64(flags[j, m])
            green[m] = tot
        if c == 0 and m < n_maps:
            prev_s[m] = cur_s[m]
            if wp.isfinite(lam[m]):
                prev_lam[m] = lam[m]
        if m == 0 and c == 0:
            _advance(state, diffs)

    @wp.kernel(enable_backward=False)
    def _begin_tiled(prev_s: wp.array(dtype=wp.float64), cur_s: wp.array(dtype=wp.float64),
                     prev_lam: wp.array(dtype=wp.float64), state: wp.array(dtype=wp.int32), scale: wp.float64,
                     eps: wp.float64, zero_policy: int, range_policy: int, lam: wp.array(dtype=wp.float64),
                     lut: wp.array2d(dtype=wp.uint8), tab8: wp.array(dtype=wp.uint8), thr8: wp.array(dtype=wp.uint8),
                     flags8: wp.array(dtype=wp.uint8)):
        """One block per map m: lambda, the table, and the packed bytes of map m in ``tab`` and ``thr`` (byte m % 4 of
        word m // 4 * 256 + v) and in ``flags`` (see the module doc)."""
        m, lane = wp.tid()
        bd = wp.block_dim()
        lm = scale
        if state[3] != 0:
            lm = intensity(prev_s[m], cur_s[m], scale, eps, prev_lam[m], zero_policy, range_policy)
        row = wp.tile_zeros(shape=256, dtype=wp.int32, storage="shared")
        turns = wp.tile_zeros(shape=2, dtype=wp.int32, storage="shared")
        q = m // 4
        i = m % 4
        for v in range(lane, 256, bd):
            val = table_value(v, lm, range_policy)
            lut[m, v] = val
            tab8[(q * 256 + v) * 4 + i] = val
            lut_set(row, v, int(val))
        if lane == 0:
            lam[m] = lm
        block_sync()
        for v in range(lane, 255, bd):
            a = lut_get(row, v)
            b = lut_get(row, v + 1)
            if a > b:
                count_inc(turns, 0)
            if a < b:
                count_inc(turns, 1)
        block_sync()
        kind = int(2)
        if count_get(turns, 0) == 0:
            kind = 0  # non-decreasing (a constant table too)
        elif count_get(turns, 1) == 0:
            kind = 1  # non-increasing
        for v in range(lane, 256, bd):
            x = lut_get(row, v)
            t = int(0)
            if kind == 0:
                # ps[v]: the first index whose value is >= x (= x), in [0, v]
                lo = int(0)
                hi = int(v)
                while lo < hi:
                    mid = (lo + hi) // 2
                    if lut_get(row, mid) < x:
                        lo = mid + 1
                    else:
                        hi = mid
                t = lo
            elif kind == 1:
                # pe[v] + 1: the first index >= v whose value is < x
                lo = int(v)
                hi = int(256)
                while lo < hi:
                    mid = (lo + hi) // 2
                    if lut_get(row, mid) < x:
                        hi = mid
                    else:
                        lo = mid + 1
                t = 255 - (lo - 1)
            thr8[(q * 256 + v) * 4 + i] = wp.uint8(t)
        if lane == 0:
            fl = wp.uint8(0)
            fg = wp.uint8(0)
            if kind == 1:
                fl = wp.uint8(255)
            if kind == 2:
                fg = wp.uint8(255)
            flags8[q * 4 + i] = fl
            flags8[(4 + q) * 4 + i] = fg

    return SimpleNamespace(begin=_begin, joint=_joint, end=_end, begin_tiled=_begin_tiled)


def _build_pass(A, C: int, R: int, block_dim: int = BLOCK_DIM, min_blocks: int = BLOCKS_PER_SM) -> SimpleNamespace:
    """``pass_words``: the CUDA pass for accumulator dtype ``A``, ``C`` channels, ``R`` histogram replicas, in its own
    Warp module.

    Launch: ``wp.launch_tiled(k, dim=[nblk], block_dim=block_dim)`` (any smaller block_dim works too, 1 on the
    CPU); see ``FramePass`` for the arguments. ``(block_dim, min_blocks)`` are the CUDA launch bounds
    (at most 64 registers a thread for 1024 threads an SM).
    """
    NB = C * 256
    hist = _hist.KERNELS[(wp.uint8, C, 256, R)].acc
    add_word, add_value = hist.add_word, hist.add_value
    U16 = A == wp.uint16
    window_update = _si.KERNELS[A].window_update

    @wp.func_native("t.data(wp::tile_coord(i, j)) = 0;")
    def bins_clear(t: wp.tile[wp.int32, NB, R], i: int, j: int): ...

    @wp.func_native("t.data(wp::tile_coord(i, j)) = v;")
    def bins_set(t: wp.tile[wp.int32, NB, R], i: int, j: int, v: int): ...

    @wp.func_native("wp::tile_atomic_add_value(&t.data(wp::tile_coord(i, j)), v);")
    def bins_add(t: wp.tile[wp.int32, NB, R], i: int, j: int, v: int): ...

    @wp.func_native("return t.data(wp::tile_coord(i, j));")
    def bins_get(t: wp.tile[wp.int32, NB, R], i: int, j: int) -> int: ...

    @wp.func
    def window_word(x: wp.uint32, w: int, first: int, slot: int, full: int, prev: wp.array(dtype=wp.uint8),
                    ring: wp.array2d(dtype=wp.uint8), acc: wp.array(dtype=A)) -> wp.vec4ui:
        """``window_update`` for the 4 bytes of frame word w; returns the new N: uint16 as two words of two lanes
        (elements 4w, 4w+1 | 4w+2, 4w+3), uint32 as four."""
        pw = load_word(prev, w)
        if wp.static(U16):
            a = wp.uint64(0)
            if first == 0:
                a = load_u64_16(acc, w)
            store_word(prev, w, x)
            if first != 0:
                store_u64_16(acc, w, wp.uint64(0))
                return wp.vec4ui(wp.uint32(0))
            lo = wp.uint32(a & wp.uint64(0xFFFFFFFF))
            hi = wp.uint32(a >> wp.uint64(32))
            if ring.shape[0] > 0:
                d = vabsdiffu4(pw, x)
                if full != 0:
                    old = load_row_word(ring, slot, w)
                    lo = vsub2(lo, byte_perm(old, wp.uint32(0), wp.uint32(0x4140)))
                    hi = vsub2(hi, byte_perm(old, wp.uint32(0), wp.uint32(0x4342)))
                store_row_word(ring, slot, w, d)
                lo = vadd2(lo, byte_perm(d, wp.uint32(0), wp.uint32(0x4140)))
                hi = vadd2(hi, byte_perm(d, wp.uint32(0), wp.uint32(0x4342)))
                store_u64_16(acc, w, (wp.uint64(hi) << wp.uint64(32)) | wp.uint64(lo))
            return wp.vec4ui(lo, hi, wp.uint32(0), wp.uint32(0))
        else:
            a0 = wp.uint64(0)
            a1 = wp.uint64(0)
            if first == 0:
                a0 = load_u64_32(acc, 2 * w)
                a1 = load_u64_32(acc, 2 * w + 1)
            store_word(prev, w, x)
            if first != 0:
                store_u64_32(acc, 2 * w, wp.uint64(0))
                store_u64_32(acc, 2 * w + 1, wp.uint64(0))
                return wp.vec4ui(wp.uint32(0))
            s = wp.vec4ui(wp.uint32(a0 & wp.uint64(0xFFFFFFFF)), wp.uint32(a0 >> wp.uint64(32)),
                          wp.uint32(a1 & wp.uint64(0xFFFFFFFF)), wp.uint32(a1 >> wp.uint64(32)))
            if ring.shape[0] > 0:
                d = vabsdiffu4(pw, x)
                old = wp.uint32(0)
                if full != 0:
                    old = load_row_word(ring, slot, w)
                store_row_word(ring, slot, w, d)
                for j in range(4):
                    sh = wp.uint32(8 * j)
                    s[j] = s[j] - ((old >> sh) & wp.uint32(0xFF)) + ((d >> sh) & wp.uint32(0xFF))
                store_u64_32(acc, 2 * w, (wp.uint64(s[1]) << wp.uint64(32)) | wp.uint64(s[0]))
                store_u64_32(acc, 2 * w + 1, (wp.uint64(s[3]) << wp.uint64(32)) | wp.uint64(s[2]))
            return s

    @wp.func
    def view_word(sv: wp.vec4ui, mode: int, half: wp.uint32, denom: wp.uint32, magic: wp.uint64) -> wp.uint32:
        """The 4 view bytes of ``display_value`` as one word."""
        if wp.static(U16):
            if mode == 0:
                sat = wp.uint32(0x00FF00FF)
                return byte_perm(vminu2(sv[0], sat), vminu2(sv[1], sat), wp.uint32(0x6420))
            m16 = wp.uint32(0xFFFF)
            return (mean16(sv[0] & m16, half, magic) | (mean16(sv[0] >> wp.uint32(16), half, magic) << wp.uint32(8))
                    | (mean16(sv[1] & m16, half, magic) << wp.uint32(16))
                    | (mean16(sv[1] >> wp.uint32(16), half, magic) << wp.uint32(24)))
        else:
            out = wp.uint32(0)
            for j in range(4):
                b = wp.uint32(0)
                if mode == 0:
                    b = wp.min(sv[j], wp.uint32(255))
                else:
                    b = mean32(sv[j], half, denom)
                out = out | (b << wp.uint32(8 * j))
            return out

    @wp.func
    def view_byte(s: A, mode: int, half: wp.uint32, denom: wp.uint32, magic: wp.uint64) -> wp.uint32:
        """One view byte, as a lane of :func:`view_word`."""
        if mode == 0:
            return wp.min(wp.uint32(s), wp.uint32(255))
        if wp.static(U16):
            return mean16(wp.uint32(s), half, magic)
        return mean32(wp.uint32(s), half, denom)

    @wp.func
    def map_byte(tab: wp.tile[wp.uint32, TAB_WORDS], m: int, v: int) -> int:
        return int((tab_get(tab, (m // 4) * 256 + v) >> wp.uint32(8 * (m % 4))) & wp.uint32(0xFF))

    @wp.kernel(enable_backward=False, module="unique",
               name=f"_pass_words_{A.__name__}_c{C}_r{R}_b{block_dim}x{min_blocks}",
               launch_bounds=(block_dim, min_blocks), grid_stride=False)
    def kernel(frame: wp.array(dtype=wp.uint8), n: int, nw: int, npix: int, g: int, state: wp.array(dtype=wp.int32),
               prev: wp.array(dtype=wp.uint8), ring: wp.array2d(dtype=wp.uint8), acc: wp.array(dtype=A),
               tab_g: wp.array(dtype=wp.uint32), thr_g: wp.array(dtype=wp.uint32), flags: wp.array(dtype=wp.uint32),
               nmaps: int, write_maps: int, maps: wp.array2d(dtype=wp.uint8), write_view: int,
               view: wp.array(dtype=wp.uint8), mode: int, denom: A, magic: wp.uint64,
               hist64: wp.array(dtype=wp.int64), histn64: wp.array(dtype=wp.int64), green64: wp.array(dtype=wp.int64),
               ticket: wp.array(dtype=wp.int32), nblk: int, hist_out: wp.array(dtype=wp.int64),
               histn_out: wp.array(dtype=wp.int64), maphist_out: wp.array(dtype=wp.int64),
               green_out: wp.array(dtype=wp.int64), lam: wp.array(dtype=wp.float64),
               cur_s: wp.array(dtype=wp.float64), prev_s: wp.array(dtype=wp.float64),
               prev_lam: wp.array(dtype=wp.float64), diffs: int, nomask: wp.array2d(dtype=wp.uint8)):
        blk, lane = wp.tid()
        bd = wp.block_dim()
        first = int(state[0] == 0)
        slot = state[1]
        full = state[2]
        ng = (nmaps + 3) // 4
        half = wp.uint32(denom / A(2))
        den = wp.uint32(denom)
        stride = nblk * bd
        w = blk * bd + lane
        # the lane's first word is requested before the shared memory is set up
        x = wp.uint32(0)
        if w < nw:
            x = load_word(frame, w)
        tab = wp.tile_load(tab_g, shape=TAB_WORDS, storage="shared")
        thr = wp.tile_load(thr_g, shape=TAB_WORDS, storage="shared")
        th = wp.tile_zeros(shape=(NB, R), dtype=wp.int32, storage="shared")
        tn = wp.tile_zeros(shape=(NB, R), dtype=wp.int32, storage="shared")
        slots = wp.tile_zeros(shape=SLOTS, dtype=wp.int32, storage="shared")
        kinds = wp.tile_load(flags, shape=FLAG_WORDS, storage="shared")
        special = int(flags[0] | flags[1] | flags[2] | flags[3] | flags[4] | flags[5] | flags[6] | flags[7] != 0)
        r = lane % R
        lo = wp.int64(0)
        span = wp.int64(256)
        cnt = VEC8U()
        block_sync()
        while w < nw:
            wn = w + stride
            xf = wp.uint32(0)
            if wn < nw:
                xf = load_word(frame, wn)
            vv = view_word(window_word(x, w, first, slot, full, prev, ring, acc), mode, half, den, magic)
            if write_view != 0:
                store_word(view, w, vv)
            add_word(th, x, w, r, 0, nomask, 0, lo, span, MODE_DIRECT, 0)
            add_word(tn, vv, w, r, 0, nomask, 0, lo, span, MODE_DIRECT, 0)
            if write_maps != 0:
                for q in range(4):
                    if q < ng:
                        t = lookup4(tab, q, x)
                        for i in range(4):
                            if 4 * q + i < nmaps:
                                store_row_word(maps, 4 * q + i, w, transpose4(t[0], t[1], t[2], t[3], i))
            if wp.static(C == 4):
                if ng > 0:
                    cnt = green_px(x, g, ng, tab, thr, kinds, special, cnt)
            if wp.static(C == 3):
                if ng > 0:
                    # pixels starting in this word: at offset o (o = 0: also at 3); one ending beyond the last
                    # whole word waits for the tail
                    o = (3 - w % 3) % 3
                    inner = w < nw - 1
                    xn = wp.uint32(0)
                    if o != 1 and inner:
                        xn = load_word(frame, w + 1)
                    if o <= 1 or inner:
                        sel = wp.uint32(o | ((o + 1) << 4) | ((o + 2) << 8))
                        cnt = green_px(byte_perm(x, xn, sel), g, ng, tab, thr, kinds, special, cnt)
                    if o == 0 and inner:
                        cnt = green_px(byte_perm(x, xn, wp.uint32(0x543)), g, ng, tab, thr, kinds, special, cnt)
            x = xf
            w = wn
        # the n % 4 bytes after the last whole word and the pixels they end: the one thread whose walk stops at nw
        if w == nw:
            for e in range(4 * nw, n):
                v = frame[e]
                dv = view_byte(window_update(v, e, first, slot, full, prev, ring, acc), mode, half, den, magic)
                if write_view != 0:
                    view[e] = wp.uint8(dv)
                add_value(th, wp.int64(v), e, r, 0, nomask, 0, lo, span, MODE_DIRECT, 0)
                add_value(tn, wp.int64(dv), e, r, 0, nomask, 0, lo, span, MODE_DIRECT, 0)
                if write_maps != 0:
                    for m in range(nmaps):
                        maps[m, e] = wp.uint8(map_byte(tab, m, int(v)))
            if wp.static(C == 3):
                if ng > 0:
                    for p in range((4 * nw) // 3, npix):
                        px = (wp.uint32(frame[3 * p]) | (wp.uint32(frame[3 * p + 1]) << wp.uint32(8))
                              | (wp.uint32(frame[3 * p + 2]) << wp.uint32(16)))
                        cnt = green_px(px, g, ng, tab, thr, kinds, special, cnt)
        # the block's counts to the global counters: replicas summed (rotated: a warp reads 32 banks), empty bins
        # skipped
        block_sync()
        for j in range(lane, NB, bd):
            a = int(0)
            b = int(0)
            for k in range(R):
                col = (k + j) % R
                a += bins_get(th, j, col)
                b += bins_get(tn, j, col)
            if a != 0:
                wp.atomic_add(hist64, j, wp.int64(a))
            if b != 0:
                wp.atomic_add(histn64, j, wp.int64(b))
        if wp.static(C >= 3):
            for q in range(4):
                for i in range(4):
                    if 4 * q + i < nmaps:
                        gc = (cnt[2 * q + i % 2] >> wp.uint32(16 * (i // 2))) & wp.uint32(0xFFFF)
                        slot_add_warp(slots, 4 * q + i, int(gc))
            block_sync()
            for m in range(lane, nmaps, bd):
                s = slot_get(slots, m)
                if s != 0:
                    wp.atomic_add(green64, m, wp.int64(s))
        # the last block to finish writes the frame's results
        fence()
        block_sync()
        if lane == 0:
            slot_set(slots, TICKET_SLOT, wp.atomic_add(ticket, 0, 1))
        block_sync()
        if slot_get(slots, TICKET_SLOT) == nblk - 1:
            fence()
            # atomic exchanges read what every block added (at L2) and leave zeros for the next frame
            for j in range(lane, NB, bd):
                h64 = wp.atomic_exch(hist64, j, wp.int64(0))
                hist_out[j] = h64
                histn_out[j] = wp.atomic_exch(histn64, j, wp.int64(0))
                bins_set(th, j, 0, int(h64))  # the image histogram again, for the scatter below (th is flushed)
            # map histograms, R maps a round: the image histogram scattered through the tables (map m of the round
            # in column (i + row) % R, rotated as above)
            m0 = int(0)
            while m0 < nmaps:
                mc = wp.min(R, nmaps - m0)
                block_sync()
                for e in range(lane, NB * R, bd):
                    bins_clear(tn, e // R, e % R)
                block_sync()
                for j in range(lane, NB, bd):
                    tot = bins_get(th, j, 0)  # this thread's own write above
                    if tot != 0:
                        base = (j // 256) * 256
                        for i in range(mc):
                            rw = base + map_byte(tab, m0 + i, j % 256)
                            bins_add(tn, rw, (i + rw) % R, tot)
                block_sync()
                for j in range(lane, NB, bd):
                    for i in range(mc):
                        maphist_out[(m0 + i) * NB + j] = wp.int64(bins_get(tn, j, (i + j) % R))
                m0 += R
            for m in range(lane, nmaps, bd):
                green_out[m] = wp.atomic_exch(green64, m, wp.int64(0))
                prev_s[m] = cur_s[m]
                if wp.isfinite(lam[m]):
                    prev_lam[m] = lam[m]
            if lane == 0:
                _advance(state, diffs)
                ticket[0] = 0

    return SimpleNamespace(pass_words=kernel)


def _build(*key) -> SimpleNamespace:
    """The entry of ``KERNELS[key]``, by the form of the key:

    * ``KERNELS[()]``: ``begin``, ``joint``, ``end`` (CPU) and ``begin_tiled`` (CUDA), the kernels around the pixel
      pass (at import);
    * ``KERNELS[(A, C)]`` (A in :data:`relvis_warp.kernels.superimpose.ACC_TYPES`, C in :data:`CHANNELS`):
      ``band``, the CPU band kernel (at import);
    * ``KERNELS[(A, C, R, block_dim, min_blocks)]``: ``pass_words``, the CUDA pass with ``R`` histogram replicas
      (:func:`replicas`) and launch bounds ``(block_dim, min_blocks)`` (built on first lookup).
    """
    if not key:
        return _build_frame()
    if len(key) == 2:
        return _build_band(*key)
    return _build_pass(*key)


KERNELS = KernelTable(_build, keys=[(), *((A, C) for A in _si.ACC_TYPES for C in CHANNELS)])
