"""Superimposition (Eq. 48) as Warp kernels: exact integer sums of absolute frame differences.

N_0 = 0 and N_i = |max(I_{i-1}, I_i) - min(I_{i-1}, I_i)| + N_{i-1} per pixel and channel, and
max(a, b) - min(a, b) = |a - b|. "N_K" is K frames superimposed, K - 1 differences (CONVENTIONS.md).

Frames are flat byte arrays (H * W * C contiguous bytes; the layout does not matter to an elementwise
sum). Every kernel here is a *row kernel*: thread ``t`` handles bytes ``[t * chunk, (t+1) * chunk)``,
so the CPU backend (one thread per launch) gets a row per thread and CUDA one byte per thread.

The sliding window keeps the k - 1 newest differences in a ring (uint8: a difference of two bytes fits)
plus the previous frame, so the oldest difference leaves the sum exactly. Its per-frame scalars live
on the device (``state``), so an update is a fixed sequence of launches that a CUDA graph can replay.
"""

import warp as wp

# -O3 for the CPU backend too (its default is -O2): loop unswitching and unrolling pay off in the per-byte loops
wp.set_module_options({"optimization_level": 3})

ACC_TYPES = (wp.uint16, wp.uint32)

# state[0]: frames seen so far; state[1]: this frame's ring slot; state[2]: 1 if the window is full
STATE_SIZE = 3


@wp.func
def absdiff(a: wp.uint8, b: wp.uint8) -> wp.uint8:
    # max - min of Eq. 48, without leaving unsigned arithmetic
    return wp.max(a, b) - wp.min(a, b)


def _build(A):
    sfx = A.__name__

    @wp.kernel(enable_backward=False, name=f"_stack_sum_{sfx}")
    def _stack_sum(frames: wp.array2d(dtype=wp.uint8), k: int, out: wp.array(dtype=A), n: int, chunk: int):
        """N_k of the first k frames of a (T, n) stack."""
        t = wp.tid()
        b0 = t * chunk
        for b in range(b0, wp.min(b0 + chunk, n)):
            s = A(0)
            prev = frames[0, b]
            for i in range(1, k):
                cur = frames[i, b]
                s += A(absdiff(prev, cur))
                prev = cur
            out[b] = s

    @wp.kernel(enable_backward=False, name=f"_stack_cumsum_{sfx}")
    def _stack_cumsum(frames: wp.array2d(dtype=wp.uint8), out: wp.array2d(dtype=A), n: int, chunk: int):
        """Every N_1 .. N_T of a (T, n) stack: out[i] = N_{i+1}, N_1 = 0."""
        t = wp.tid()
        b0 = t * chunk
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

    @wp.kernel(enable_backward=False, name=f"_window_step_{sfx}")
    def _window_step(frame: wp.array(dtype=wp.uint8), state: wp.array(dtype=wp.int32),
                     prev: wp.array(dtype=wp.uint8), ring: wp.array2d(dtype=wp.uint8), acc: wp.array(dtype=A),
                     n: int, chunk: int):
        t = wp.tid()
        b0 = t * chunk
        first = int(state[0] == 0)
        slot = state[1]
        full = state[2]
        for b in range(b0, wp.min(b0 + chunk, n)):
            window_update(frame[b], b, first, slot, full, prev, ring, acc)

    @wp.func
    def display_value(s: A, mode: int, denom: A) -> wp.uint8:
        if mode == 0:
            return wp.uint8(wp.min(s, A(255)))
        # round half up: (s + d/2) / d in integers, one width up (uint16: 65535 + 128 at k = 258 would wrap)
        if wp.static(A == wp.uint16):
            return wp.uint8((wp.uint32(s) + wp.uint32(denom / A(2))) / wp.uint32(denom))
        return wp.uint8((wp.uint64(s) + wp.uint64(denom / A(2))) / wp.uint64(denom))

    @wp.kernel(enable_backward=False, name=f"_display_{sfx}")
    def _display(acc: wp.array(dtype=A), mode: int, denom: A, out: wp.array(dtype=wp.uint8), n: int, chunk: int):
        """uint8 view of N_k: mode 0 saturates at 255, mode 1 divides by the number of differences (rounded)."""
        t = wp.tid()
        b0 = t * chunk
        for b in range(b0, wp.min(b0 + chunk, n)):
            out[b] = display_value(acc[b], mode, denom)

    return _stack_sum, _stack_cumsum, _window_step, _display, window_update, display_value


KERNELS = {}
for _A in ACC_TYPES:
    _s, _c, _w, _d, _wu, _dv = _build(_A)
    KERNELS[_A] = dict(stack_sum=_s, stack_cumsum=_c, window_step=_w, display=_d, window_update=_wu,
                       display_value=_dv)


@wp.kernel(enable_backward=False)
def _window_advance(state: wp.array(dtype=wp.int32), diffs: int):
    """After a frame: count it and pick the next frame's ring slot (diffs = k - 1 ring entries)."""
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


@wp.kernel(enable_backward=False)
def _window_reset(state: wp.array(dtype=wp.int32)):
    state[0] = 0
    state[1] = 0
    state[2] = 0
