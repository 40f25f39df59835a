"""Superimposition (Eq. 48) as Warp kernels: exact integer sums of absolute frame differences.

N_0 = 0 and N_i = |max(I_{i-1}, I_i) - min(I_{i-1}, I_i)| + N_{i-1} per pixel and channel, and
max(a, b) - min(a, b) = |a - b|. "N_K" is K frames superimposed, K - 1 differences (docs/conventions.md).

Frames are flat byte arrays (H * W * C contiguous bytes; the layout does not matter to an elementwise
sum). Every kernel here is a *row kernel*: thread ``t`` handles bytes ``start + [t * chunk, (t+1) * chunk)``,
so the CPU backend (one thread per launch) gets a row per thread and CUDA one byte per thread.

The sliding window keeps the k - 1 newest differences in a ring (uint8: a difference of two bytes fits)
plus the previous frame, so the oldest difference leaves the sum exactly. Its per-frame scalars live
on the device (``state``), so an update is a fixed sequence of launches that a CUDA graph can replay.
"""

from types import SimpleNamespace

import warp as wp

from . import swar as S
from .registry import KernelTable

__all__ = ["ACC_TYPES", "KERNELS", "STATE_SIZE", "magic16", "mean16", "mean32", "window_advance"]

# -O3 for the CPU backend too (its default is -O2): loop unswitching and unrolling pay off in the per-byte loops
wp.set_module_options({"optimization_level": 3})

ACC_TYPES = (wp.uint16, wp.uint32)

# state[0]: frames seen so far; state[1]: this frame's ring slot; state[2]: 1 if the window is full
STATE_SIZE = 3


VEC4UL = wp.types.vector(4, wp.uint64)


@wp.func
def mean16(s: wp.uint32, half: wp.uint32, magic: wp.uint64) -> wp.uint32:
    """The "mean" view byte of a uint16 N: (s + d/2) // d as a multiply by ceil(2^32 / d) (exact: n d < 2^32 for
    n < 2^17, d <= 257), truncated to 8 bits as ``display_value``'s uint8 conversion."""
    return wp.uint32((wp.uint64(s + half) * magic) >> wp.uint64(32)) & wp.uint32(0xFF)


@wp.func
def mean32(s: wp.uint32, half: wp.uint32, denom: wp.uint32) -> wp.uint32:
    return wp.uint32((wp.uint64(s) + wp.uint64(half)) / wp.uint64(denom)) & wp.uint32(0xFF)


def magic16(denom: int) -> int:
    """ceil(2^32 / denom): :func:`mean16`'s multiplier."""
    return -(-(1 << 32) // int(denom))


@wp.func
def absdiff(a: wp.uint8, b: wp.uint8) -> wp.uint8:
    # max - min of Eq. 48, without leaving unsigned arithmetic
    return wp.max(a, b) - wp.min(a, b)


@wp.func
def window_advance(state: wp.array(dtype=wp.int32), diffs: int):
    """After a frame: count it and pick the next frame's ring slot (diffs = k - 1 ring entries); the window
    bookkeeping of every sliding-window kernel (``state[0:3]``, see :data:`STATE_SIZE`)."""
    seen = state[0] + 1
    state[0] = seen
    # the next frame adds difference number `seen` (1-based); its slot and whether it evicts one
    d = seen - 1
    if diffs > 0:
        state[1] = d % diffs
        state[2] = int(d >= diffs)
    else:
        state[1] = 0
        state[2] = 0


def _build(A=None):
    """``KERNELS[A]`` (A in :data:`ACC_TYPES`): the stack and window kernels and their ``wp.func`` s for accumulator
    dtype A; ``KERNELS[()]``: the window's dtype-free bookkeeping kernels (``window_advance``, ``window_reset``)."""
    if A is None:
        return _build_bookkeeping()
    sfx = A.__name__

    @wp.kernel(enable_backward=False, name=f"_stack_sum_{sfx}")
    def _stack_sum(frames: wp.array2d(dtype=wp.uint8), k: int, out: wp.array(dtype=A), start: int, n: int, chunk: int):
        """N_k of the first k frames of a (T, n) stack."""
        t = wp.tid()
        b0 = start + t * chunk
        for b in range(b0, wp.min(b0 + chunk, n)):
            s = A(0)
            prev = frames[0, b]
            for i in range(1, k):
                cur = frames[i, b]
                s += A(absdiff(prev, cur))
                prev = cur
            out[b] = s

    @wp.kernel(enable_backward=False, name=f"_stack_cumsum_{sfx}")
    def _stack_cumsum(frames: wp.array2d(dtype=wp.uint8), out: wp.array2d(dtype=A), start: int, n: int, chunk: int):
        """Every N_1 .. N_T of a (T, n) stack: out[i] = N_{i+1}, N_1 = 0."""
        t = wp.tid()
        b0 = start + t * chunk
        nt = frames.shape[0]
        for b in range(b0, wp.min(b0 + chunk, n)):
            s = A(0)
            prev = frames[0, b]
            out[0, b] = s
            for i in range(1, nt):
                cur = frames[i, b]
                s += A(absdiff(prev, cur))
                prev = cur
                out[i, b] = s

    @wp.func
    def window_update(cur: wp.uint8, b: int, first: int, slot: int, full: int, prev: wp.array(dtype=wp.uint8),
                      ring: wp.array2d(dtype=wp.uint8), acc: wp.array(dtype=A)) -> A:
        """One byte of the sliding-window update; returns the new N_k value (shared with the fused pass)."""
        if first != 0:
            prev[b] = cur
            acc[b] = A(0)
            return A(0)
        d = absdiff(prev[b], cur)
        prev[b] = cur
        s = acc[b]
        if ring.shape[0] > 0:
            if full != 0:
                s -= A(ring[slot, b])
            ring[slot, b] = d
            s += A(d)
            acc[b] = s
        return s

    U16 = A == wp.uint16

    @wp.func
    def window_word(cw: wp.uint64, b: int, first: int, slot: int, full: int, prev: wp.array(dtype=wp.uint8),
                    ring: wp.array2d(dtype=wp.uint8), acc: wp.array(dtype=A)) -> VEC4UL:
        """:func:`window_update` of bytes b .. b + 7 (frame word ``cw``) with byte lanes (kernels/swar.py);
        returns N's new lanes: four uint16 in words 0-1 (A = uint16) or two uint32 in words 0-3 (A = uint32)."""
        old = wp.uint64(0)
        d = wp.uint64(0)
        # mode: 0 N unchanged (k = 1), 1 N = 0 (the first frame), 2 N = d (k = 2: the one difference in the window
        # is all of N, so nothing is read back), 3 N = N - old + d
        mode = int(0)
        if first != 0:
            S.st8(prev, b, cw)
            mode = 1
        else:
            d = S.absdiff8(S.ld8(prev, b), cw)
            S.st8(prev, b, cw)
            if ring.shape[0] > 0:
                mode = 3
                if ring.shape[0] == 1:
                    mode = 2
                elif full != 0:
                    old = S.ld8_row(ring, slot, b)
                S.st8_row(ring, slot, b, d)
        # acc - old + d never leaves a lane (old is part of acc, N_k fits A): word arithmetic is exact per lane
        n = VEC4UL()
        if wp.static(U16):
            lo = wp.uint64(0)
            hi = wp.uint64(0)
            if mode == 2:
                lo = S.widen16(d)
                hi = S.widen16(d >> wp.uint64(32))
            elif mode != 1:
                lo = S.ld16(acc, b)
                hi = S.ld16(acc, b + 4)
                if mode == 3:
                    lo = lo - S.widen16(old) + S.widen16(d)
                    hi = hi - S.widen16(old >> wp.uint64(32)) + S.widen16(d >> wp.uint64(32))
            if mode != 0:
                S.st16(acc, b, lo)
                S.st16(acc, b + 4, hi)
            n[0] = lo
            n[1] = hi
        else:
            for q in range(4):
                sh = wp.uint64(16 * q)
                x = wp.uint64(0)
                if mode == 2:
                    x = S.widen32(d >> sh)
                elif mode != 1:
                    x = S.ld32(acc, b + 2 * q)
                    if mode == 3:
                        x = x - S.widen32(old >> sh) + S.widen32(d >> sh)
                if mode != 0:
                    S.st32(acc, b + 2 * q, x)
                n[q] = x
        return n

    @wp.func
    def display_word(n: VEC4UL, mode: int, denom: A, half: wp.uint32, magic: wp.uint64) -> wp.uint64:
        """:func:`display_value` of the eight lanes of :func:`window_word`'s result, as one word of bytes."""
        vw = wp.uint64(0)
        if wp.static(U16):
            if mode == 0:
                return S.narrow16(S.sat16(n[0])) | (S.narrow16(S.sat16(n[1])) << wp.uint64(32))
            for i in range(4):
                vw = vw | (wp.uint64(mean16(S.lane16(n[0], i), half, magic)) << wp.uint64(8 * i))
                vw = vw | (wp.uint64(mean16(S.lane16(n[1], i), half, magic)) << wp.uint64(8 * i + 32))
        else:
            for q in range(4):
                if mode == 0:
                    vw = vw | (S.narrow32(S.sat32(n[q])) << wp.uint64(16 * q))
                else:
                    for i in range(2):
                        vw = vw | (wp.uint64(mean32(S.lane32(n[q], i), half, wp.uint32(denom)))
                                   << wp.uint64(16 * q + 8 * i))
        return vw

    @wp.kernel(enable_backward=False, name=f"_window_step_{sfx}")
    def _window_step(frame: wp.array(dtype=wp.uint8), state: wp.array(dtype=wp.int32),
                     prev: wp.array(dtype=wp.uint8), ring: wp.array2d(dtype=wp.uint8), acc: wp.array(dtype=A),
                     start: int, n: int, chunk: int):
        t = wp.tid()
        b0 = start + t * chunk
        b1 = wp.min(b0 + chunk, n)
        first = int(state[0] == 0)
        slot = state[1]
        full = state[2]
        b = b0
        while b + 8 <= b1:
            window_word(S.ld8(frame, b), b, first, slot, full, prev, ring, acc)
            b += 8
        while b < b1:
            window_update(frame[b], b, first, slot, full, prev, ring, acc)
            b += 1

    @wp.func
    def display_value(s: A, mode: int, denom: A) -> wp.uint8:
        if mode == 0:
            return wp.uint8(wp.min(s, A(255)))
        # round half up: (s + d/2) / d in integers, one width up (uint16: 65535 + 128 at k = 258 would wrap)
        if wp.static(A == wp.uint16):
            return wp.uint8((wp.uint32(s) + wp.uint32(denom / A(2))) / wp.uint32(denom))
        return wp.uint8((wp.uint64(s) + wp.uint64(denom / A(2))) / wp.uint64(denom))

    @wp.kernel(enable_backward=False, name=f"_display_{sfx}")
    def _display(acc: wp.array(dtype=A), mode: int, denom: A, half: wp.uint32, magic: wp.uint64,
                 out: wp.array(dtype=wp.uint8), start: int, n: int, chunk: int):
        """uint8 view of N_k: mode 0 saturates at 255, mode 1 divides by the number of differences (rounded)."""
        t = wp.tid()
        b0 = start + t * chunk
        b1 = wp.min(b0 + chunk, n)
        b = b0
        while b + 8 <= b1:
            w = VEC4UL()
            if wp.static(U16):
                w[0] = S.ld16(acc, b)
                w[1] = S.ld16(acc, b + 4)
            else:
                for q in range(4):
                    w[q] = S.ld32(acc, b + 2 * q)
            S.st8(out, b, display_word(w, mode, denom, half, magic))
            b += 8
        while b < b1:
            out[b] = display_value(acc[b], mode, denom)
            b += 1

    return SimpleNamespace(stack_sum=_stack_sum, stack_cumsum=_stack_cumsum, window_step=_window_step, display=_display,
                           window_update=window_update, display_value=display_value, window_word=window_word,
                           display_word=display_word)


def _build_bookkeeping():
    @wp.kernel(enable_backward=False)
    def _window_advance(state: wp.array(dtype=wp.int32), diffs: int):
        """After a frame: count it and pick the next frame's ring slot (diffs = k - 1 ring entries)."""
        window_advance(state, diffs)

    @wp.kernel(enable_backward=False)
    def _window_reset(state: wp.array(dtype=wp.int32)):
        state[0] = 0
        state[1] = 0
        state[2] = 0

    return SimpleNamespace(window_advance=_window_advance, window_reset=_window_reset)


#: ``KERNELS[A]`` for each accumulator dtype, ``KERNELS[()]`` the bookkeeping (see :func:`_build`)
KERNELS = KernelTable(_build, keys=[(), *ACC_TYPES])
