"""Exact per-channel histograms of frames (uint8 images, integer accumulators) as Warp kernels.

Counting (the public wrapper is ``relvis_warp.histograms.histogram``)
---------------------------------------------------------------------
A frame is ``n`` interleaved values, ``C`` channels per pixel (value ``e`` of the frame has channel
``e % C`` and pixel ``e // C``). A value ``v`` falls into bin ``(v - lo) * bins // span`` of its
channel when ``lo <= v < lo + span`` and is not counted otherwise; :func:`bin_index` computes that
with integer arithmetic in one of four modes chosen once per call by the wrapper:

* ``MODE_DIRECT`` - the bin is the value itself (``lo == 0``, ``span == bins``, every value of the
  dtype in range: uint8 with 256 bins);
* ``MODE_OFFSET`` - ``span == bins``: the bin is ``v - lo``;
* ``MODE_SHIFT`` - ``span == bins << shift``: the bin is ``(v - lo) >> shift``;
* ``MODE_DIV`` - anything else: ``(v - lo) * bins // span`` in int64.

GPU design (``KERNELS[(dtype, C, bins)].tiled``, ``wp.launch_tiled(dim=(frames, nblk), block_dim=BLOCK_DIM)``)
-------------------------------------------------------------------------------------------------------------
Each block privatises the histogram of its frame in a shared-memory tile of ``C * bins`` rows and
``R`` replica columns (int32; lane ``l`` counts into column ``l % R``, so equal neighbouring values,
which neighbouring lanes read, hit ``R`` different banks instead of serialising on one address).
Each lane walks the frame with a grid-stride loop; a uint8 frame is read as coalesced uint32
words (4 bytes a load; the next word is loaded before the current one is counted), the bytes
that do not fill a word, and wider dtypes, one value at a time. A value is counted with one
shared-memory atomic on the tile's storage (``tile_inc``, a ``func_native`` that uses the
documented ``t.data`` access to a shared tile): ``wp.tile_scatter_add`` would do the same but ends
every call with a block barrier (``WP_TILE_SYNC`` in ``tile.h``), one barrier per counted value,
which measured about 2x slower on an H100 (19-36 us against 15 us for a 1080p RGB frame). After one
barrier the block adds its non-empty bins (replicas summed) to the int64 output with global
atomics (``flush``). The output is zeroed beforehand with ``array.zero_()`` (a memset), so a call is
two graph-capturable operations and no host sync. Histograms wider than ``MAX_TILE_ROWS`` rows do
not fit the shared-memory budget: that variant adds every value with a global int64 atomic instead.
Measured on an H100 (graph replay, memset + kernel, defaults): 12 us at 720p, 15 us at 1080p and
36 us at 4K for 3-channel frames, random, flat or smooth content alike.

CPU design (``KERNELS[(dtype, C)].cpu``)
----------------------------------------
Warp's CPU backend runs a launch on one thread, thread after thread, and tile operations run with a
single lane per block. The CPU kernels therefore take one thread per frame, which loops over a range
of the frame and increments the int64 output with plain read-modify-writes (no two threads of a
launch run at once, so no atomics are needed and none are used). ``relvis_warp.histograms`` runs one
launch per band of frames, or per band of each frame's pixels, side by side on the package's thread
pool: each band counts into its own zeroed partial histogram, and the partials are summed afterwards
(integers: the same counts for any thread count). Unmasked uint8 frames are read as uint32 words in
groups that hold whole pixels (1 word for C = 1 and 4, 3 words = 4 pixels for C = 3), so each byte's
channel is a compile-time constant; 256-bin uint8 histograms index the output directly, other bin
layouts go through a ``C * 256`` lookup table of output indices (-1: not counted). The uint8 kernel
reads and counts through row pointers hoisted out of its loops (no stride multiplication per byte)
into ``CPU_REPLICAS`` copies of the counts, byte ``b`` of a group into copy ``b % CPU_REPLICAS``, so
the long runs of equal values of real frames do not serialise on one counter.

Building blocks for a fused per-frame kernel
--------------------------------------------
``acc = KERNELS[(wp.uint8, C, bins, R)].acc`` holds the constants and ``wp.func`` s the tiled kernels are made
of, so a fused kernel (launched tiled, block size ``BLOCK_DIM`` or any other) can add its frame's
histogram in the same pass that reads the pixels for other work::

    acc = KERNELS[(wp.uint8, 3, 256)].acc
    NB, R, add_word, flush = acc.NB, acc.R, acc.add_word, acc.flush   # closure names the kernel can see

    @wp.kernel(enable_backward=False)
    def fused(..., hist: wp.array(dtype=wp.int64)):        # hist: (frames * NB,), zeroed first (zero_())
        t, b, lane = wp.tid()
        h = wp.tile_zeros(shape=(wp.static(NB), wp.static(R)), dtype=wp.int32, storage="shared")
        r = lane % wp.static(R)
        for w in range(b * wp.block_dim() + lane, nw, stride):   # any per-thread loop
            x = words[t, w]                                        # 4 bytes of the frame, byte 4 * w first
            ... other per-pixel work on x ...
            add_word(h, x, w, r, t, mask, has_mask, lo, span, mode, shift)
        flush(h, hist, t * wp.static(NB), lane)              # every lane calls it, once, at the end

``add_word`` and ``add_value`` are per-thread (one shared-memory atomic per counted value, no
barrier); ``flush`` is cooperative and ends the block's work (a barrier, then one global atomic per
non-empty bin). ``bin_index`` is a plain per-thread function usable anywhere (a CPU kernel, say). A fused
kernel on the CPU backend should follow the CPU design above instead (one thread per frame).
"""

from types import SimpleNamespace
from typing import Any

import warp as wp

from . import swar as S
from .registry import KernelTable

__all__ = [
    "BLOCK_DIM", "CHANNELS", "CPU_REPLICAS", "DTYPES", "KERNELS", "MAX_TILE_ROWS", "MODE_DIRECT", "MODE_DIV",
    "MODE_OFFSET", "MODE_SHIFT", "PEAK_DTYPES", "PREFETCH", "TILE_BYTES", "bin_index",
]

MODE_DIRECT = 0
MODE_OFFSET = 1
MODE_SHIFT = 2
MODE_DIV = 3

#: threads per block of the tiled GPU kernels
BLOCK_DIM = 256
#: load a lane's next word before counting the current one (software pipelining)
PREFETCH = True
#: shared-memory budget of one block's private histogram (int32, all replicas)
TILE_BYTES = 24 * 1024
#: widest histogram (C * bins rows) kept in shared memory; wider ones use global atomics
MAX_TILE_ROWS = TILE_BYTES // 4
#: the integer dtypes a histogram accepts (uint8 images, and accumulators such as superimposition sums)
DTYPES = (wp.uint8, wp.uint16, wp.uint32, wp.int32)
#: channel counts of a frame
CHANNELS = (1, 3, 4)
#: the count dtypes histogram_peaks reads on the device
PEAK_DTYPES = (wp.int32, wp.int64)


@wp.func
def bin_index(v: wp.int64, lo: wp.int64, span: wp.int64, bins: int, mode: int, shift: int) -> int:
    """Bin of ``v`` among ``bins`` equal integer bins over ``[lo, lo + span)``; -1 outside (see the module doc)."""
    if mode == MODE_DIRECT:
        return int(v)
    d = v - lo
    if d < wp.int64(0) or d >= span:
        return -1
    if mode == MODE_OFFSET:
        return int(d)
    if mode == MODE_SHIFT:
        return int(d >> wp.int64(shift))
    return int(d * wp.int64(bins) // span)


def _replicas(nb: int) -> int:
    """Replica columns of a shared histogram of ``nb`` rows: the most (up to 8, a power of 2) that fit TILE_BYTES."""
    r = 8
    while r > 1 and nb * r * 4 > TILE_BYTES:
        r //= 2
    return r


def _accumulator(C: int, bins: int, R: int | None = None) -> SimpleNamespace:
    """The shared-memory accumulation of a ``C``-channel, ``bins``-bin histogram, as constants and ``wp.func`` s.

    Returns a namespace with ``C``, ``BINS``, ``NB = C * bins`` (rows), ``R`` (replica columns) and:

    * ``add_word(h, x, w, r, t, mask, has_mask, lo, span, mode, shift)`` - count the 4 bytes of uint32
      word ``w`` of frame ``t`` (frame bytes ``4w .. 4w+3``, little-endian); ``mask[t, pixel]`` is
      read when ``has_mask != 0``;
    * ``add_value(h, v, e, r, t, mask, has_mask, lo, span, mode, shift)`` - count one value ``v``
      (int64) at element ``e`` of frame ``t``;
    * ``flush(h, out, offset, lane)`` - after a block barrier, add the block's counts (replicas summed)
      to the int64 ``out[offset : offset + NB]`` with global atomics, skipping empty bins.

    ``h`` is ``wp.tile_zeros(shape=(NB, R), dtype=wp.int32, storage="shared")`` and ``r`` the lane's
    replica, ``lane % R``. ``add_word`` and ``add_value`` are per-thread (a shared-memory atomic, no
    barrier: call them any number of times, from any lane); ``flush`` is cooperative (every lane of the
    block calls it once, at the end).
    """
    NB = C * bins
    R = _replicas(NB) if R is None else R

    # Warp's tile_scatter_add ends with a block barrier (tile.h), one per counted value: a shared-memory
    # atomic on the tile's storage (the documented func_native access to a shared tile) needs none
    @wp.func_native("wp::tile_atomic_add_value(&h.data(wp::tile_coord(i, j)), 1);")
    def tile_inc(h: wp.tile[wp.int32, NB, R], i: int, j: int): ...

    @wp.func_native("WP_TILE_SYNC();")
    def tile_barrier(h: wp.tile[wp.int32, NB, R]): ...

    @wp.func
    def add_value(h: Any, v: wp.int64, e: int, r: int, t: int, mask: wp.array2d(dtype=wp.uint8), has_mask: int,
                  lo: wp.int64, span: wp.int64, mode: int, shift: int):
        keep = True
        if has_mask != 0:
            if mask[t, e // wp.static(C)] == wp.uint8(0):
                keep = False
        if keep:
            bi = bin_index(v, lo, span, wp.static(bins), mode, shift)
            if bi >= 0:
                tile_inc(h, (e % wp.static(C)) * wp.static(bins) + bi, r)

    @wp.func
    def add_word(h: Any, x: wp.uint32, w: int, r: int, t: int, mask: wp.array2d(dtype=wp.uint8), has_mask: int,
                 lo: wp.int64, span: wp.int64, mode: int, shift: int):
        # channel of the word's first byte, frame byte 4w: (4w) % C
        c = 0
        if wp.static(C == 3):
            c = w % 3
        for j in range(4):
            v = int((x >> wp.uint32(8 * j)) & wp.uint32(0xFF))
            if wp.static(C == 4):
                c = j
            keep = True
            if has_mask != 0:
                if mask[t, (4 * w + j) // wp.static(C)] == wp.uint8(0):
                    keep = False
            if keep:
                if mode == MODE_DIRECT:
                    tile_inc(h, c * wp.static(bins) + v, r)
                else:
                    bi = bin_index(wp.int64(v), lo, span, wp.static(bins), mode, shift)
                    if bi >= 0:
                        tile_inc(h, c * wp.static(bins) + bi, r)
            if wp.static(C == 3):
                c = c + 1
                if c == 3:
                    c = 0

    @wp.func
    def flush(h: Any, out: wp.array(dtype=wp.int64), offset: int, lane: int):
        tile_barrier(h)
        for j in range(lane, wp.static(NB), wp.block_dim()):
            s = wp.int32(0)
            for q in range(wp.static(R)):
                s += h[j, q]
            if s != 0:
                wp.atomic_add(out, offset + j, wp.int64(s))

    return SimpleNamespace(C=C, BINS=bins, NB=NB, R=R, add_word=add_word, add_value=add_value, flush=flush)


def _build_tiled(dtype, C: int, bins: int, R: int | None, prefetch: bool) -> SimpleNamespace:
    """``tiled``: the GPU histogram kernel of ``dtype`` frames with ``C`` channels and ``bins`` bins, and ``acc``: its
    :func:`_accumulator` (None for a histogram too wide for shared memory).

    Arguments: ``img`` (frames, n) values; ``words`` (frames, nw) uint32 view of the same bytes (uint8
    only; ``nw = 0`` reads every value singly); ``mask`` (frames, n // C) uint8 (frame stride 0 to
    share one mask) with ``has_mask``; ``lo, span, mode, shift`` (see :func:`bin_index`); ``nblk``
    blocks per frame; ``out`` (frames * C * bins,) int64, zeroed by the caller.
    Launch: ``wp.launch_tiled(k, dim=(frames, nblk), inputs=[...], block_dim=BLOCK_DIM)``.
    """
    NB = C * bins
    packed = dtype == wp.uint8
    use_tile = NB <= MAX_TILE_ROWS
    acc = _accumulator(C, bins, R) if use_tile else None
    name = f"_hist_tiled_{dtype.__name__}_c{C}_b{bins}" + (f"_r{acc.R}" if use_tile else "_global")
    name += "_p" if prefetch else ""

    if use_tile:
        add_word, add_value, flush = acc.add_word, acc.add_value, acc.flush
        NR = acc.R

        @wp.kernel(enable_backward=False, module="unique", name=name)
        def kernel(img: wp.array2d(dtype=dtype), words: wp.array2d(dtype=wp.uint32), nw: int,
                   mask: wp.array2d(dtype=wp.uint8), has_mask: int, lo: wp.int64, span: wp.int64, mode: int,
                   shift: int, nblk: int, out: wp.array(dtype=wp.int64)):
            t, b, lane = wp.tid()
            h = wp.tile_zeros(shape=(wp.static(NB), wp.static(NR)), dtype=wp.int32, storage="shared")
            r = lane % wp.static(NR)
            stride = wp.block_dim() * nblk
            first = b * wp.block_dim() + lane
            n = img.shape[1]
            if wp.static(packed):
                if wp.static(prefetch):
                    # the next word is loaded before this one is counted: its latency hides behind the atomics
                    w = first
                    x = wp.uint32(0)
                    if w < nw:
                        x = words[t, w]
                    while w < nw:
                        wn = w + stride
                        xn = wp.uint32(0)
                        if wn < nw:
                            xn = words[t, wn]
                        add_word(h, x, w, r, t, mask, has_mask, lo, span, mode, shift)
                        x = xn
                        w = wn
                else:
                    for w in range(first, nw, stride):
                        add_word(h, words[t, w], w, r, t, mask, has_mask, lo, span, mode, shift)
            # single values: the bytes after the last whole word, or every value of a wider dtype
            for e in range(4 * nw + first, n, stride):
                add_value(h, wp.int64(img[t, e]), e, r, t, mask, has_mask, lo, span, mode, shift)
            flush(h, out, t * wp.static(NB), lane)

        return SimpleNamespace(tiled=kernel, acc=acc)

    @wp.kernel(enable_backward=False, module="unique", name=name)
    def kernel_global(img: wp.array2d(dtype=dtype), words: wp.array2d(dtype=wp.uint32), nw: int,
                      mask: wp.array2d(dtype=wp.uint8), has_mask: int, lo: wp.int64, span: wp.int64, mode: int,
                      shift: int, nblk: int, out: wp.array(dtype=wp.int64)):
        # too wide for shared memory: one global int64 atomic per counted value
        t, b, lane = wp.tid()
        stride = wp.block_dim() * nblk
        n = img.shape[1]
        for e in range(b * wp.block_dim() + lane, n, stride):
            if has_mask != 0:
                if mask[t, e // wp.static(C)] == wp.uint8(0):
                    continue
            bi = bin_index(wp.int64(img[t, e]), lo, span, wp.static(bins), mode, shift)
            if bi >= 0:
                wp.atomic_add(out, t * wp.static(NB) + (e % wp.static(C)) * wp.static(bins) + bi, wp.int64(1))

    return SimpleNamespace(tiled=kernel_global, acc=None)


#: replicas of a CPU histogram: byte ``b`` of a word group counts into replica ``b % CPU_REPLICAS``, so runs of equal
#: values (smooth frames) spread their increments over independent counters instead of one chain through memory
CPU_REPLICAS = 4


def _build_cpu_u8(C: int):
    G = 3 if C == 3 else 1  # words per group of whole pixels
    R = CPU_REPLICAS

    @wp.kernel(enable_backward=False, name=f"_hist_cpu_u8_c{C}")
    def cpu_u8(img: wp.array2d(dtype=wp.uint8), words: wp.array2d(dtype=wp.uint32), g0: int, g1: int, p0: int,
               p1: int, mask: wp.array2d(dtype=wp.uint8), has_mask: int, lut: wp.array(dtype=wp.int32), direct: int,
               nb: int, out: wp.array2d(dtype=wp.int64)):
        # one thread per frame: groups [g0, g1) of G words (unmasked frames), then pixels [p0, p1) one at a time,
        # counted into CPU_REPLICAS replicas of the nb counts (out row t: (R, nb), zeroed; summed by the caller).
        # A band of a frame gets its own out, and Warp's CPU backend runs a launch's threads one after another, so
        # the plain read-modify-writes never race. Rows are read and counted through raw pointers hoisted out of
        # the loops: an indexed access costs a stride multiplication per byte
        t = wp.tid()
        pw = S.ptr_row_u32(words, t)
        po = S.ptr_row_i64(out, t)
        g = g0
        if direct != 0:
            while g < g1:
                for k in range(wp.static(G)):
                    x = S.ptr_load_u32(pw, g * wp.static(G) + k)
                    for j in range(4):
                        v = int((x >> wp.uint32(8 * j)) & wp.uint32(0xFF))
                        b = 4 * k + j  # the byte of the group: its channel and replica are constants
                        S.ptr_inc64(po, (b % wp.static(R)) * nb + (b % wp.static(C)) * 256 + v)
                g += 1
        else:
            while g < g1:
                for k in range(wp.static(G)):
                    x = S.ptr_load_u32(pw, g * wp.static(G) + k)
                    for j in range(4):
                        v = int((x >> wp.uint32(8 * j)) & wp.uint32(0xFF))
                        b = 4 * k + j
                        i = lut[(b % wp.static(C)) * 256 + v]
                        if i >= 0:
                            S.ptr_inc64(po, (b % wp.static(R)) * nb + i)
                g += 1
        pi = S.ptr_row_u8(img, t)
        pm = S.ptr_row_u8(mask, t)
        p = p0
        while p < p1:
            keep = True
            if has_mask != 0:
                if S.ptr_load_u8(pm, p) == wp.uint8(0):
                    keep = False
            if keep:
                r = (p % wp.static(R)) * nb
                for c in range(wp.static(C)):
                    i = lut[c * 256 + int(S.ptr_load_u8(pi, p * wp.static(C) + c))]
                    if i >= 0:
                        S.ptr_inc64(po, r + i)
            p += 1

    return cpu_u8


def _build_cpu_int(dtype, C: int):
    @wp.kernel(enable_backward=False, name=f"_hist_cpu_{dtype.__name__}_c{C}")
    def cpu_int(img: wp.array2d(dtype=dtype), p0: int, p1: int, mask: wp.array2d(dtype=wp.uint8), has_mask: int,
                lo: wp.int64, span: wp.int64, bins: int, mode: int, shift: int, out: wp.array2d(dtype=wp.int64)):
        # one thread per frame, pixels [p0, p1), plain increments (as cpu_u8)
        t = wp.tid()
        for p in range(p0, p1):
            if has_mask != 0:
                if mask[t, p] == wp.uint8(0):
                    continue
            for c in range(wp.static(C)):
                bi = bin_index(wp.int64(img[t, p * wp.static(C) + c]), lo, span, bins, mode, shift)
                if bi >= 0:
                    i = c * bins + bi
                    out[t, i] = out[t, i] + wp.int64(1)

    return cpu_int


def _build_peaks(dtype):
    @wp.kernel(enable_backward=False, name=f"_hist_peaks_{dtype.__name__}")
    def peaks(hist: wp.array2d(dtype=dtype), pos: wp.array(dtype=wp.int64), height: wp.array(dtype=wp.int64)):
        # one thread per histogram row: the first (lowest) bin of the largest count
        i = wp.tid()
        best = hist[i, 0]
        at = wp.int32(0)
        for j in range(1, hist.shape[1]):
            v = hist[i, j]
            if v > best:
                best = v
                at = j
        pos[i] = wp.int64(at)
        height[i] = wp.int64(best)

    return peaks


def _build_cpu(dtype, C: int) -> SimpleNamespace:
    """``cpu``: the CPU counting kernel of ``dtype`` frames with ``C`` channels (see the module doc)."""
    return SimpleNamespace(cpu=_build_cpu_u8(C) if dtype == wp.uint8 else _build_cpu_int(dtype, C))


def _build(dtype, C: int | None = None, bins: int | None = None, R: int | None = None,
           prefetch: bool = PREFETCH) -> SimpleNamespace:
    """The entry of ``KERNELS[key]``, by the form of the key:

    * ``KERNELS[T]`` (T in :data:`PEAK_DTYPES`): ``peaks``, histogram_peaks' kernel for T counts (at import);
    * ``KERNELS[(T, C)]`` (T in :data:`DTYPES`, C in :data:`CHANNELS`): ``cpu``, the CPU kernel (at import);
    * ``KERNELS[(T, C, bins[, R[, prefetch]])]``: ``tiled``, the GPU kernel (``R`` replica columns, None: the most
      that fit :data:`TILE_BYTES`), and ``acc``, its shared-memory accumulation (built on first lookup, each in its
      own Warp module; the uint8 256-bin frame histograms at import).
    """
    if C is None:
        return SimpleNamespace(peaks=_build_peaks(dtype))
    if bins is None:
        return _build_cpu(dtype, C)
    return _build_tiled(dtype, C, bins, R, prefetch)


KERNELS = KernelTable(_build, keys=[*PEAK_DTYPES, *((T, C) for T in DTYPES for C in CHANNELS),
                                    *((wp.uint8, C, 256) for C in CHANNELS)])
