"""Exact histograms and their peaks against np.bincount references written with integer arithmetic."""

import numpy as np
import pytest
import warp as wp
from conftest import poison

from relvis_warp.histograms import histogram, histogram_peaks

SIZES = [(1, 1, 1), (37, 53, 3), (480, 640, 4), (1080, 1920, 3)]


# -- references ---------------------------------------------------------------------------------------------
def ref_hist(img, bins=256, value_range=(0, 256), mask=None):
    """Per frame and channel: bin (v - lo) * bins // (hi - lo) of the values in [lo, hi), counted by np.bincount."""
    img = np.asarray(img)
    single = img.ndim < 4
    x = img.reshape((1,) * (4 - img.ndim) + img.shape) if img.ndim == 4 or img.ndim == 3 else img[None, ..., None]
    T, H, W, C = x.shape
    m = None if mask is None else np.broadcast_to(np.asarray(mask) != 0, (T, H, W))
    lo, hi = value_range
    out = np.zeros((T, C, bins), np.int64)
    for t in range(T):
        for c in range(C):
            v = x[t, :, :, c].astype(np.int64)
            v = v[m[t]] if m is not None else v.ravel()
            v = v[(v >= lo) & (v < hi)] - lo
            out[t, c] = np.bincount(v * bins // (hi - lo), minlength=bins)
    return out[0] if single else out


def frame(rng, shape, dtype=np.uint8, high=256):
    return rng.integers(0, high, size=shape).astype(dtype)


def poisoned_out(shape, device, kind="numpy"):
    p = poison(shape, np.int64)
    return p if kind == "numpy" else wp.array(p, dtype=wp.int64, device=device)


# -- uint8 frames ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("shape", SIZES, ids=lambda s: "x".join(map(str, s)))
def test_uint8_reference(device, rng, shape):
    img = frame(rng, shape)
    out = poisoned_out((shape[-1], 256), device)
    res = histogram(img, out=out, device=device)
    assert res is out
    np.testing.assert_array_equal(out, ref_hist(img))
    assert out.sum() == img.size


@pytest.mark.parametrize("bins", [1, 2, 7, 64, 100, 255, 256, 1000])
def test_uint8_bins(device, rng, bins):
    for shape in [(37, 53, 3), (64, 48, 4), (31, 17, 1)]:
        img = frame(rng, shape)
        res = histogram(img, bins, device=device)
        assert res.shape == (shape[-1], bins) and res.dtype == np.int64
        np.testing.assert_array_equal(res, ref_hist(img, bins))


def test_uint8_explicit_range(device, rng):
    img = frame(rng, (37, 53, 3))
    for value_range, bins in [((0, 256), 256), ((16, 240), 56), ((100, 101), 1), ((-50, 300), 70), ((0, 128), 128)]:
        np.testing.assert_array_equal(histogram(img, bins, range=value_range, device=device),
                                      ref_hist(img, bins, value_range))


def test_flat_and_extreme_frames(device, rng):
    """Every pixel in one bin (the worst case for atomics) and the two end values."""
    for v in (0, 77, 255):
        img = np.full((480, 640, 3), v, np.uint8)
        res = histogram(img, device=device)
        np.testing.assert_array_equal(res, ref_hist(img))
        assert (res[:, v] == 480 * 640).all()
    img = rng.choice(np.array([0, 255], np.uint8), size=(123, 77, 4))
    np.testing.assert_array_equal(histogram(img, device=device), ref_hist(img))


def test_2d_image_is_one_channel(device, rng):
    img = frame(rng, (45, 61))
    res = histogram(img, device=device)
    assert res.shape == (1, 256)
    np.testing.assert_array_equal(res, ref_hist(img))
    np.testing.assert_array_equal(res, histogram(img[..., None], device=device))


def test_batched_frames(device, rng):
    for shape in [(3, 37, 53, 3), (2, 48, 64, 1), (4, 20, 30, 4), (2, 1, 1, 3)]:
        img = frame(rng, shape)
        out = poisoned_out((shape[0], shape[-1], 256), device)
        histogram(img, out=out, device=device)
        np.testing.assert_array_equal(out, ref_hist(img))
        for t in range(shape[0]):
            np.testing.assert_array_equal(out[t], ref_hist(img[t]))


def test_masks(device, rng):
    img = frame(rng, (37, 53, 3))
    m = rng.integers(0, 3, size=(37, 53)).astype(np.uint8) * 127  # 0, 127, 254: all non-zero values count
    out = poisoned_out((3, 256), device)
    histogram(img, mask=m, out=out, device=device)
    np.testing.assert_array_equal(out, ref_hist(img, mask=m))
    np.testing.assert_array_equal(histogram(img, mask=m != 0, device=device), out)  # bool mask
    np.testing.assert_array_equal(histogram(img, 10, mask=m, device=device), ref_hist(img, 10, mask=m))
    assert histogram(img, mask=np.zeros((37, 53), bool), device=device).sum() == 0
    np.testing.assert_array_equal(histogram(img, mask=np.ones((37, 53), bool), device=device), ref_hist(img))
    g = frame(rng, (480, 640, 1))
    mg = rng.integers(0, 2, size=(480, 640)).astype(np.uint8)
    np.testing.assert_array_equal(histogram(g, mask=mg, device=device), ref_hist(g, mask=mg))
    np.testing.assert_array_equal(histogram(g[..., 0], mask=mg, device=device), ref_hist(g, mask=mg))


def test_batched_masks(device, rng):
    img = frame(rng, (3, 40, 50, 4))
    per_frame = rng.integers(0, 2, size=(3, 40, 50)).astype(bool)
    shared = rng.integers(0, 2, size=(40, 50)).astype(np.uint8)
    np.testing.assert_array_equal(histogram(img, mask=per_frame, device=device), ref_hist(img, mask=per_frame))
    np.testing.assert_array_equal(histogram(img, mask=shared, device=device), ref_hist(img, mask=shared))


def test_odd_frame_sizes_and_unaligned_data(device, rng):
    """Frames whose byte counts are not multiples of 4 (read value by value) and a data pointer off by one."""
    img = frame(rng, (3, 37, 53, 3))  # 5883 bytes a frame
    np.testing.assert_array_equal(histogram(img, device=device), ref_hist(img))
    buf = np.empty(37 * 53 * 3 + 1, np.uint8)
    odd = buf[1:].reshape(37, 53, 3)
    odd[...] = frame(rng, (37, 53, 3))
    np.testing.assert_array_equal(histogram(odd, device=device), ref_hist(odd))


def test_non_contiguous_input(device, rng):
    img = frame(rng, (120, 160, 4))
    for view in [img[::-1], img[:, ::-1], img[::2, ::3], img[..., :3], img[..., 2:3], img.transpose(1, 0, 2),
                 img[10:50, 20:90]]:
        np.testing.assert_array_equal(histogram(view, device=device), ref_hist(view))
    wimg = wp.array(img, dtype=wp.uint8, device=device)
    sub = wimg[::2]  # a strided wp.array view (copied to a contiguous one)
    np.testing.assert_array_equal(histogram(sub).numpy(), ref_hist(img[::2]))


# -- integer accumulators ------------------------------------------------------------------------------------
@pytest.mark.parametrize("dtype", [np.uint16, np.uint32, np.int32])
def test_accumulator_range(device, rng, dtype):
    lo_v = -4000 if dtype == np.int32 else 0
    img = rng.integers(lo_v, 5000, size=(2, 37, 53, 3)).astype(dtype)
    cases = [
        ((0, 4096), 256),  # width 16: shift
        ((0, 4096), 4096),  # width 1: offset
        ((0, 5000), 100),  # width 50: division
        ((123, 4567), 7),  # division, an odd span
        ((-3, 1000), 10),  # a negative lower end
        ((4999, 5000), 1),  # a single value
        ((-(2**40), 2**40), 65536),  # a wide range
    ]
    for value_range, bins in cases:
        out = poisoned_out((2, 3, bins), device)
        histogram(img, bins, range=value_range, out=out, device=device)
        np.testing.assert_array_equal(out, ref_hist(img, bins, value_range), err_msg=f"{value_range} {bins}")


def test_accumulator_full_uint16_range(device, rng):
    """uint16 over (0, 65536) with 65536 bins: the direct mode, wider than shared memory (global atomics on CUDA)."""
    img = rng.integers(0, 65536, size=(100, 90, 1)).astype(np.uint16)
    img[:5] = 65535
    res = histogram(img, 65536, range=(0, 65536), device=device)
    np.testing.assert_array_equal(res, ref_hist(img, 65536, (0, 65536)))
    acc = rng.integers(0, 2**32, size=(64, 64, 4), dtype=np.uint64).astype(np.uint32)
    np.testing.assert_array_equal(histogram(acc, 4096, range=(0, 2**32), device=device),
                                  ref_hist(acc, 4096, (0, 2**32)))


def test_wide_uint8_histogram(device, rng):
    """C * bins over the shared-memory limit: the global-atomic variant on CUDA."""
    img = frame(rng, (64, 80, 4))
    np.testing.assert_array_equal(histogram(img, 4096, range=(0, 4096), device=device),
                                  ref_hist(img, 4096, (0, 4096)))
    np.testing.assert_array_equal(histogram(img, 4000, device=device), ref_hist(img, 4000))


def test_accumulator_with_mask(device, rng):
    img = rng.integers(0, 700, size=(33, 47, 3)).astype(np.uint16)
    m = rng.integers(0, 2, size=(33, 47)).astype(np.uint8)
    np.testing.assert_array_equal(histogram(img, 64, m, range=(0, 640), device=device),
                                  ref_hist(img, 64, (0, 640), m))


# -- array kinds and devices ---------------------------------------------------------------------------------
def test_warp_arrays_in_and_out(device, rng):
    img = frame(rng, (48, 64, 3))
    wimg = wp.array(img, dtype=wp.uint8, device=device)
    out = poisoned_out((3, 256), device, kind="warp")
    res = histogram(wimg, out=out)
    assert res is out
    np.testing.assert_array_equal(out.numpy(), ref_hist(img))
    res = histogram(wimg, 32)
    assert isinstance(res, wp.array) and str(res.device) == str(wimg.device) and res.dtype == wp.int64
    np.testing.assert_array_equal(res.numpy(), ref_hist(img, 32))
    vec = wp.array(img.reshape(48, 64, 3), dtype=wp.types.vector(3, wp.uint8), device=device)  # (H, W) of vec3ub
    np.testing.assert_array_equal(histogram(vec).numpy(), ref_hist(img))
    wmask = wp.array(rng.integers(0, 2, size=(48, 64)).astype(bool), dtype=wp.bool, device=device)
    np.testing.assert_array_equal(histogram(wimg, mask=wmask).numpy(), ref_hist(img, mask=wmask.numpy()))


def test_repeated_calls_overwrite_out(device, rng):
    """A streaming loop: the same out, new frames, each result exact (the output is zeroed on the device)."""
    out = wp.array(poison((3, 256), np.int64), dtype=wp.int64, device=device)
    buf = wp.empty((60, 80, 3), dtype=wp.uint8, device=device)
    for _ in range(3):
        img = frame(rng, (60, 80, 3))
        buf.assign(img)
        histogram(buf, out=out)
        np.testing.assert_array_equal(out.numpy(), ref_hist(img))


@pytest.mark.skipif(not hasattr(wp.config, "enable_cpu_blocks"), reason="Warp without CPU blocks")
def test_tiled_kernel_with_real_blocks_on_cpu(rng):
    """The CUDA kernel's block logic (lanes, grid-stride loops, replicas, words and tail bytes, the flush), run on
    the CPU with Warp's multi-lane CPU blocks, so a machine without a GPU checks it too."""
    import importlib

    from relvis_warp.kernels import histograms as K

    from relvis_warp._arrays import wp_scalar

    H = importlib.import_module("relvis_warp.histograms")  # the module (the package exports `histogram`, the function)

    def run(img, bins, value_range, mask, block_dim, nblk, words=True, prefetch=True):
        nf, n = img.shape[0], img[0].size
        dt = wp_scalar(img.dtype)
        flat = np.ascontiguousarray(img).reshape(nf, n)
        nw = n // 4 if words and img.dtype == np.uint8 and n % 4 == 0 else 0
        w = wp.array(flat.view(np.uint32) if nw else np.zeros((1, 1), np.uint32), dtype=wp.uint32, device="cpu")
        m = np.zeros((1, 1), np.uint8) if mask is None else np.broadcast_to(mask, img.shape[:3]).reshape(nf, -1)
        out = wp.array(poison(nf * img.shape[-1] * bins, np.int64), dtype=wp.int64, device="cpu")
        out.zero_()
        lo, hi = value_range
        mode, shift = H._mode(img.dtype, lo, hi, bins)
        m = wp.array(m.astype(np.uint8), device="cpu")
        kernel = K.KERNELS[(dt, img.shape[-1], bins, None, prefetch)].tiled
        wp.launch_tiled(kernel, dim=(nf, nblk), block_dim=block_dim, device="cpu",
                        inputs=[wp.array(flat, dtype=dt, device="cpu"), w, nw, m, int(mask is not None), lo, hi - lo,
                                mode, shift, nblk, out])
        got = out.numpy().reshape(nf, img.shape[-1], bins)
        np.testing.assert_array_equal(got, ref_hist(img, bins, value_range, mask))

    saved = wp.config.enable_cpu_blocks
    wp.config.enable_cpu_blocks = True
    try:
        for shape in [(1, 1, 1, 1), (1, 37, 53, 3), (2, 24, 32, 4), (1, 31, 17, 3)]:
            img = frame(rng, shape)
            mask = rng.integers(0, 2, size=shape[1:3]).astype(np.uint8)
            for block_dim, nblk in [(64, 1), (32, 5)]:
                run(img, 256, (0, 256), None, block_dim, nblk)
                run(img, 256, (0, 256), None, block_dim, nblk, words=False)
                run(img, 256, (0, 256), mask, block_dim, nblk)
            run(img, 10, (0, 256), None, 64, 3)
            run(img, 256, (0, 256), None, 64, 2, prefetch=False)
        acc = rng.integers(0, 5000, size=(2, 20, 30, 1)).astype(np.uint16)
        run(acc, 100, (0, 5000), None, 64, 2)
        run(acc, 65536, (0, 65536), None, 64, 2)  # global atomics
    finally:
        wp.config.enable_cpu_blocks = saved


def test_cuda_graph_capture(rng):
    if not wp.is_cuda_available():
        pytest.skip("needs CUDA")
    device = "cuda:0"
    buf = wp.array(frame(rng, (108, 192, 3)), dtype=wp.uint8, device=device)
    out = wp.array(poison((3, 256), np.int64), dtype=wp.int64, device=device)
    histogram(buf, out=out)  # compile and load outside the capture
    with wp.ScopedCapture(device=device) as cap:
        histogram(buf, out=out)
    for _ in range(2):
        img = frame(rng, (108, 192, 3))
        buf.assign(img)
        wp.capture_launch(cap.graph)
        np.testing.assert_array_equal(out.numpy(), ref_hist(img))


def test_torch_in_and_out(device, rng):
    torch = pytest.importorskip("torch")
    if device.startswith("cuda") and not torch.cuda.is_available():
        pytest.skip("torch has no CUDA")
    img = frame(rng, (40, 30, 4))
    t = torch.from_numpy(img).to("cuda" if device.startswith("cuda") else "cpu")
    res = histogram(t, mask=torch.from_numpy(img[..., 0] > 100).to(t.device))
    assert isinstance(res, torch.Tensor) and res.dtype == torch.int64
    np.testing.assert_array_equal(res.cpu().numpy(), ref_hist(img, mask=img[..., 0] > 100))


# -- peaks -----------------------------------------------------------------------------------------------------
def ref_peaks(h):
    h = np.asarray(h)
    pos = np.zeros(h.shape[:-1], np.int64)
    height = np.zeros(h.shape[:-1], np.int64)
    for idx in np.ndindex(h.shape[:-1]):
        row = h[idx]
        best = max(row)
        pos[idx] = min(i for i, v in enumerate(row) if v == best)  # ties: the lowest bin
        height[idx] = best
    return pos, height


def test_peaks_numpy(rng):
    h = ref_hist(frame(rng, (37, 53, 3), high=40))
    pos, height = histogram_peaks(h)
    assert pos.shape == (3,) and pos.dtype == np.int64 and height.dtype == np.int64
    np.testing.assert_array_equal(pos, ref_peaks(h)[0])
    np.testing.assert_array_equal(height, ref_peaks(h)[1])
    ties = np.array([[0, 5, 5, 1], [7, 7, 7, 7], [0, 0, 0, 0]])
    p, v = histogram_peaks(ties)
    np.testing.assert_array_equal(p, [1, 0, 0])
    np.testing.assert_array_equal(v, [5, 7, 0])


def test_peaks_on_device(device, rng):
    h = rng.integers(0, 6, size=(4, 3, 256))  # many ties
    h[1, 2, 255] = 100  # the last bin
    for dt in (np.int64, np.int32):
        wh = wp.array(h.astype(dt), dtype=wp.int64 if dt == np.int64 else wp.int32, device=device)
        pos, height = histogram_peaks(wh)
        assert isinstance(pos, wp.array) and pos.shape == (4, 3) and pos.dtype == wp.int64
        np.testing.assert_array_equal(pos.numpy(), ref_peaks(h)[0])
        np.testing.assert_array_equal(height.numpy(), ref_peaks(h)[1])
    p, v = histogram_peaks(h, device=device)  # NumPy in, computed on the device, NumPy out
    np.testing.assert_array_equal(p, ref_peaks(h)[0])
    np.testing.assert_array_equal(v, ref_peaks(h)[1])
    # straight from a device histogram
    img = frame(rng, (2, 30, 40, 4), high=9)
    hist = histogram(wp.array(img, dtype=wp.uint8, device=device))
    pos, height = histogram_peaks(hist)
    np.testing.assert_array_equal(pos.numpy(), ref_peaks(ref_hist(img))[0])
    np.testing.assert_array_equal(height.numpy(), ref_peaks(ref_hist(img))[1])


def test_peaks_into_out(device, rng):
    h = rng.integers(0, 6, size=(4, 3, 256))
    want = ref_peaks(h)
    out = (np.empty((4, 3), np.int64), np.empty((4, 3), np.int64))
    got = histogram_peaks(h, out=out)  # the NumPy path
    assert got[0] is out[0] and got[1] is out[1]
    np.testing.assert_array_equal(out[0], want[0])
    np.testing.assert_array_equal(out[1], want[1])
    wout = tuple(wp.empty((4, 3), dtype=wp.int64, device=device) for _ in range(2))
    got = histogram_peaks(wp.array(h, dtype=wp.int64, device=device), out=wout)  # on the device, no allocation
    assert got[0] is wout[0] and got[1] is wout[1]
    np.testing.assert_array_equal(wout[0].numpy(), want[0])
    np.testing.assert_array_equal(wout[1].numpy(), want[1])
    with pytest.raises(TypeError, match="pair"):
        histogram_peaks(h, out=out[0])
    with pytest.raises(ValueError, match="shape"):
        histogram_peaks(h, out=(np.empty((3,), np.int64), out[1]))


def test_peaks_bad_input():
    with pytest.raises(ValueError, match="hist"):
        histogram_peaks(np.zeros(256, np.int64))
    with pytest.raises(ValueError, match="hist"):
        histogram_peaks(np.zeros((3, 0), np.int64))
    with pytest.raises(TypeError, match="hist"):
        histogram_peaks(np.zeros((3, 256), np.float32))


# -- bad input -------------------------------------------------------------------------------------------------
def test_bad_input(device):
    img = np.zeros((8, 8, 3), np.uint8)
    with pytest.raises(TypeError, match=r"image: float images .*uint8"):
        histogram(np.zeros((8, 8, 3), np.float32), device=device)
    with pytest.raises(TypeError, match=r"image: float images"):
        histogram(wp.zeros((8, 8, 3), dtype=wp.float32, device=device))
    with pytest.raises(TypeError, match="image: dtype int64"):
        histogram(np.zeros((8, 8, 3), np.int64), device=device)
    with pytest.raises(TypeError, match="image"):
        histogram(np.zeros((8, 8, 3), bool), device=device)
    with pytest.raises(ValueError, match=r"image: expected C in \(1, 3, 4\)"):
        histogram(np.zeros((8, 8, 2), np.uint8), device=device)
    with pytest.raises(ValueError, match="image: expected shape"):
        histogram(np.zeros(8, np.uint8), device=device)
    with pytest.raises(ValueError, match="image: expected shape"):
        histogram(np.zeros((1, 2, 8, 8, 3), np.uint8), device=device)
    for empty in [(0, 8, 3), (8, 0, 3), (0, 8, 8, 3), (0, 8)]:
        with pytest.raises(ValueError, match="image: empty"):
            histogram(np.zeros(empty, np.uint8), device=device)
    for bins in (0, -1, 65537):
        with pytest.raises(ValueError, match="bins"):
            histogram(img, bins, device=device)
    for bins in (2.5, True, "256"):
        with pytest.raises(TypeError, match="bins"):
            histogram(img, bins, device=device)
    with pytest.raises(ValueError, match=r"range: required for uint16"):
        histogram(np.zeros((8, 8, 3), np.uint16), device=device)
    for bad in [(5, 5), (10, 0)]:
        with pytest.raises(ValueError, match="range: expected lo < hi"):
            histogram(img, range=bad, device=device)
    with pytest.raises(TypeError, match="range"):
        histogram(img, range=(0.0, 255.5), device=device)
    with pytest.raises(TypeError, match="range"):
        histogram(img, range=256, device=device)
    with pytest.raises(ValueError, match="range"):
        histogram(img, range=(0, 2**50), device=device)
    with pytest.raises(ValueError, match=r"mask: shape \(8, 9\) does not match image shape \(8, 8, 3\)"):
        histogram(img, mask=np.ones((8, 9), np.uint8), device=device)
    with pytest.raises(ValueError, match=r"mask: shape \(2, 8, 8\) does not match image shape \(3, 8, 8, 3\)"):
        histogram(np.zeros((3, 8, 8, 3), np.uint8), mask=np.ones((2, 8, 8), np.uint8), device=device)
    with pytest.raises(ValueError, match=r"mask: shape \(1, 8, 8\)"):
        histogram(img, mask=np.ones((1, 8, 8), np.uint8), device=device)
    with pytest.raises(TypeError, match="mask"):
        histogram(img, mask=np.ones((8, 8), np.float32), device=device)
    with pytest.raises(ValueError, match="out: expected shape"):
        histogram(img, out=np.zeros((3, 255), np.int64), device=device)
    with pytest.raises(TypeError, match="out: expected dtype int64"):
        histogram(img, out=np.zeros((3, 256), np.int32), device=device)


# -- CPU bands ----------------------------------------------------------------------------------------------------
# A CPU call counts in bands side by side: whole frames a band, or a range of every frame's pixels a band into its
# own partial histogram, summed afterwards. The counts are the reference's for any thread count (7 divides none of
# these sizes) and any cut (tiny bands force cuts in small frames).


@pytest.fixture(params=[1, 100, None], ids=["tiny-bands", "small-bands", "default-bands"])
def band_bytes(request, monkeypatch):
    import importlib

    H = importlib.import_module("relvis_warp.histograms")  # the package exports the function under that name

    if request.param is not None:
        monkeypatch.setattr(H, "CPU_BAND_BYTES", request.param)
    return H.CPU_BAND_BYTES


BAND_SHAPES = [(1, 1, 3), (3, 5, 1), (37, 53, 3), (31, 17), (40, 64, 4), (601, 503, 3), (2, 19, 23, 3), (9, 13, 11, 4),
               (14, 7, 5, 1)]


@pytest.mark.requires_cpu
@pytest.mark.parametrize("shape", BAND_SHAPES, ids=lambda s: "x".join(map(str, s)))
@pytest.mark.parametrize("bins, value_range", [(256, None), (10, None), (7, (10, 200))], ids=["direct", "lut", "range"])
def test_uint8_bands_exact(cpu_threads, band_bytes, rng, shape, bins, value_range):
    img = frame(rng, shape)
    c = shape[-1] if len(shape) >= 3 else 1
    out = poisoned_out(shape[:-3] + (c, bins), "cpu")
    assert histogram(img, bins, range=value_range, out=out, device="cpu") is out
    np.testing.assert_array_equal(out, ref_hist(img, bins, value_range or (0, 256)))


@pytest.mark.requires_cpu
@pytest.mark.parametrize("shape", [(37, 53, 3), (31, 17), (601, 503, 4), (5, 19, 23, 3), (9, 13, 11, 1)],
                         ids=lambda s: "x".join(map(str, s)))
def test_masked_bands_exact(cpu_threads, band_bytes, rng, shape):
    img = frame(rng, shape)
    hw = shape[-3:-1] if len(shape) >= 3 else shape
    m = rng.random(hw) > 0.4
    np.testing.assert_array_equal(histogram(img, mask=m, device="cpu"), ref_hist(img, mask=m))
    if len(shape) == 4:  # a mask per frame
        mt = rng.random(shape[:3]) > 0.4
        np.testing.assert_array_equal(histogram(img, mask=mt, device="cpu"), ref_hist(img, mask=mt))


@pytest.mark.requires_cpu
@pytest.mark.parametrize("dtype", [np.uint16, np.uint32, np.int32])
@pytest.mark.parametrize("shape", [(37, 53, 3), (301, 17), (3, 41, 43, 4)], ids=lambda s: "x".join(map(str, s)))
def test_accumulator_bands_exact(cpu_threads, band_bytes, rng, dtype, shape):
    acc = frame(rng, shape, dtype, high=1000)
    out = poisoned_out(shape[:-3] + (shape[-1] if len(shape) >= 3 else 1, 77), "cpu")
    histogram(acc, 77, range=(5, 700), out=out, device="cpu")
    np.testing.assert_array_equal(out, ref_hist(acc, 77, (5, 700)))
    hw = shape[-3:-1] if len(shape) >= 3 else shape
    m = rng.random(hw) > 0.5
    np.testing.assert_array_equal(histogram(acc, 77, m, range=(5, 700), device="cpu"), ref_hist(acc, 77, (5, 700), m))


@pytest.mark.requires_cpu
def test_bands_with_unaligned_and_warp_arrays(cpu_threads, band_bytes, rng):
    """A frame that does not start 4-aligned (read value by value) and wp.array in and out, banded the same way."""
    buf = frame(rng, (1 + 61 * 67 * 3,))
    img = buf[1:].reshape(61, 67, 3)
    np.testing.assert_array_equal(histogram(img, device="cpu"), ref_hist(img))
    w = wp.array(frame(rng, (45, 77, 3)), dtype=wp.uint8, device="cpu")
    out = wp.array(poison((3, 256), np.int64), dtype=wp.int64, device="cpu")
    assert histogram(w, out=out) is out
    np.testing.assert_array_equal(out.numpy(), ref_hist(w.numpy()))
