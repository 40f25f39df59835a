"""Byte-lane (SWAR) helpers of kernels/swar.py against NumPy, exhaustively over lane values where that is small."""

import numpy as np
import warp as wp
from relvis_warp.kernels import swar as S


@wp.kernel(enable_backward=False)
def _lanes(a: wp.array(dtype=wp.uint64), b: wp.array(dtype=wp.uint64), out: wp.array2d(dtype=wp.uint64)):
    i = wp.tid()
    x = a[i]
    y = b[i]
    out[0, i] = S.absdiff8(x, y)
    out[1, i] = S.widen16(x)
    out[2, i] = S.widen32(x)
    out[3, i] = S.narrow16(x)
    out[4, i] = S.narrow32(x)
    out[5, i] = S.sat16(x)
    out[6, i] = S.sat32(x)


@wp.kernel(enable_backward=False)
def _memory(src: wp.array(dtype=wp.uint8), lut: wp.array2d(dtype=wp.uint8), dst: wp.array(dtype=wp.uint8),
            look: wp.array2d(dtype=wp.uint64), h16: wp.array(dtype=wp.uint16), h32: wp.array(dtype=wp.uint32),
            hist: wp.array(dtype=wp.int32)):
    i = wp.tid()  # an unaligned byte offset
    w = S.ld8(src, i)
    S.st8(dst, 8 * i + 3, w)
    for m in range(lut.shape[0]):
        look[m, i] = S.lookup8(lut, m, w)
    S.st16(h16, 4 * i + 1, S.ld16(h16, 4 * i + 1) + wp.uint64(0x0001000100010001))
    S.st32(h32, 2 * i + 1, S.ld32(h32, 2 * i + 1) + wp.uint64(0x0000000100000001))
    for j in range(8):
        S.inc(hist, S.lane8(w, j))


def _words(lanes: np.ndarray) -> np.ndarray:
    return lanes.astype(np.uint8).reshape(-1, 8).view(np.uint64).reshape(-1)


def _bytes(w: np.ndarray) -> np.ndarray:
    return w.astype(np.uint64).view(np.uint8).reshape(-1, 8)


def test_lanes_exhaustive(device):
    # every (a, b) byte pair in every lane position; random upper bits for the widening / narrowing checks
    rng = np.random.default_rng()
    aa, bb = np.meshgrid(np.arange(256), np.arange(256), indexing="ij")
    la, lb = aa.ravel(), bb.ravel()
    perm = rng.permutation(la.size)
    a = _words(np.concatenate([la, la[perm]]))
    b = _words(np.concatenate([lb, lb[perm]]))
    a = np.concatenate([a, rng.integers(0, 2**63, 4096, dtype=np.uint64) * np.uint64(2) + np.uint64(1)])
    b = np.concatenate([b, rng.integers(0, 2**63, 4096, dtype=np.uint64)])
    out = wp.full((7, a.size), 0xA5A5A5A5A5A5A5A5, dtype=wp.uint64, device=device)
    wp.launch(_lanes, dim=a.size, inputs=[wp.array(a, device=device), wp.array(b, device=device), out], device=device)
    r = out.numpy()
    ab, bbb = _bytes(a).astype(np.int64), _bytes(b).astype(np.int64)
    np.testing.assert_array_equal(_bytes(r[0]), np.abs(ab - bbb))
    u16 = ab[:, :4].astype(np.uint16)
    np.testing.assert_array_equal(r[1].view(np.uint16).reshape(-1, 4), u16)
    np.testing.assert_array_equal(r[2].view(np.uint32).reshape(-1, 2), ab[:, :2])
    l16 = a.view(np.uint16).reshape(-1, 4)
    np.testing.assert_array_equal(_bytes(r[3])[:, :4], l16 & 0xFF)
    np.testing.assert_array_equal(_bytes(r[3])[:, 4:], 0)
    l32 = a.view(np.uint32).reshape(-1, 2)
    np.testing.assert_array_equal(_bytes(r[4])[:, :2], l32 & 0xFF)
    np.testing.assert_array_equal(_bytes(r[4])[:, 2:], 0)
    np.testing.assert_array_equal(r[5].view(np.uint16).reshape(-1, 4), np.minimum(l16, 255))
    np.testing.assert_array_equal(r[6].view(np.uint32).reshape(-1, 2), np.minimum(l32, 255))


def test_sat16_every_lane_value(device):
    v = np.arange(65536, dtype=np.uint16)
    words = np.stack([np.roll(v, s) for s in range(4)], axis=1).reshape(-1).view(np.uint64)
    out = wp.full((7, words.size), 7, dtype=wp.uint64, device=device)
    wp.launch(_lanes, dim=words.size, inputs=[wp.array(words, device=device), wp.array(words, device=device), out],
              device=device)
    got = out.numpy()[5].view(np.uint16).reshape(-1, 4)
    np.testing.assert_array_equal(got, np.minimum(words.view(np.uint16).reshape(-1, 4), 255))


def test_unaligned_memory(device):
    rng = np.random.default_rng()
    n = 37
    src = rng.integers(0, 256, n + 8, dtype=np.uint8)
    lut = rng.integers(0, 256, (3, 256), dtype=np.uint8)
    dst = np.full(8 * n + 16, 0x5A, np.uint8)
    h16 = rng.integers(0, 60000, 4 * n + 8, dtype=np.uint16)
    h32 = rng.integers(0, 2**31, 2 * n + 8, dtype=np.uint32)
    d_dst, d16, d32 = (wp.array(x, device=device) for x in (dst, h16, h32))
    look = wp.full((3, n), 1, dtype=wp.uint64, device=device)
    hist = wp.zeros(256, dtype=wp.int32, device=device)
    wp.launch(_memory, dim=n, inputs=[wp.array(src, device=device), wp.array(lut, device=device), d_dst, look, d16,
                                      d32, hist], device=device)
    win = np.lib.stride_tricks.sliding_window_view(src, 8)[:n]
    exp = dst.copy()
    for i in range(n):
        exp[8 * i + 3: 8 * i + 11] = win[i]
    np.testing.assert_array_equal(d_dst.numpy(), exp)
    np.testing.assert_array_equal(_bytes(look.numpy().reshape(-1)).reshape(3, n, 8), lut[:, win])
    e16 = h16.copy()
    e16[1: 4 * n + 1] += 1
    np.testing.assert_array_equal(d16.numpy(), e16)
    e32 = h32.copy()
    e32[1: 2 * n + 1] += 1
    np.testing.assert_array_equal(d32.numpy(), e32)
    if wp.get_device(device).is_cpu:  # plain increments: one CPU thread at a time
        np.testing.assert_array_equal(hist.numpy(), np.bincount(win.ravel(), minlength=256))
