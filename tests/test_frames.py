"""Superimposition (Eq. 48) and sensor maps (Eq. 55-56) against NumPy references; exact for integers."""

from fractions import Fraction

import numpy as np
import pytest
import warp as wp
from conftest import poison

from relvis_warp import frames as F

SIZES = [(1, 1, 1), (37, 53, 3), (480, 640, 4), (1080, 1920, 3)]


def ref_superimpose(frames, k):
    """Eq. 48 literally: N_0 = 0, N_i = |max - min| + N_{i-1}, over the first k frames (k - 1 differences)."""
    f = frames.astype(np.int64)
    n = np.zeros(f.shape[1:], np.int64)
    for i in range(1, k):
        n = (np.maximum(f[i - 1], f[i]) - np.minimum(f[i - 1], f[i])) + n
    return n


def ref_range(lam, out_of_range):
    """The out-of-range policy on one lambda (black and None keep it; NaN passes through)."""
    if lam < 0 or lam > 255:
        if out_of_range == "zero":
            return 0.0
        if out_of_range == "clip":
            return min(max(lam, 0.0), 255.0)
        if out_of_range == "wrap":
            return lam % 256.0
    return lam


def ref_map(image, lam, out_of_range="black"):
    """Eq. 56 with c = 1, float64, rounded half up, after the out-of-range policy; "black": a map of zeros for
    lambda outside [0, 255] (None: Eq. 56 of lambda as given)."""
    i = image.astype(np.float64) / 255.0
    out = []
    for l in np.atleast_1d(lam):
        l = ref_range(l, out_of_range)
        if not np.isfinite(l) or (out_of_range == "black" and not 0 <= l <= 255):
            out.append(np.zeros(image.shape, np.uint8))
            continue
        if float(l).is_integer():
            # exact: 255 t is a fraction of integers, and a tie (215 at lambda 108 gives 212.5) rounds up
            lut = np.array([round_half_up(Fraction(65025 * (v + 3 * int(l)), 130050 + (v + int(l)) * int(l)))
                            for v in range(256)])
            out.append(np.clip(lut[image], 0, 255).astype(np.uint8))
            continue
        ll = l / 255.0
        i_s = (i + ll) * 0.5
        t = (i_s + ll) / (1.0 + i_s * ll)
        x = 255.0 * t
        fl = np.floor(x)
        out.append(np.clip(fl + (x - fl >= 0.5), 0, 255).astype(np.uint8))
    return np.stack(out)


def round_half_up(f: Fraction) -> int:
    return (2 * f.numerator + f.denominator) // (2 * f.denominator)


def ref_intensity(sp, sc, delta=128.0, zero="previous", out_of_range="black", previous=np.nan, eps=1e-12):
    scale = 128.0 / delta
    den = sp + sc
    if abs(den) < eps:
        if zero == "nan":
            return np.nan
        lam = previous if (zero == "previous" and np.isfinite(previous)) else scale
    else:
        lam = scale * (1 - (sp - sc) / den)
    return ref_range(lam, out_of_range)


def frames_for(rng, shape, t):
    if shape == (1080, 1920, 3):
        t = min(t, 3)  # keep the suite quick: the large size is about layout, not depth
    return rng.integers(0, 256, size=(t,) + shape, dtype=np.uint8)


# -- superimposition ------------------------------------------------------------------------------

@pytest.mark.parametrize("shape", SIZES, ids=lambda s: "x".join(map(str, s)))
def test_superimpose_reference(device, rng, shape):
    fr = frames_for(rng, shape, 6)
    for k in sorted({1, 2, fr.shape[0]}):
        N = F.superimpose(fr, k, device=device)
        assert N.dtype == np.uint16 and N.shape == shape
        np.testing.assert_array_equal(N, ref_superimpose(fr, k))
    C = F.superimpose(fr, cumulative=True, device=device)
    for k in range(1, fr.shape[0] + 1):
        np.testing.assert_array_equal(C[k - 1], ref_superimpose(fr, k))


def test_superimpose_extremes_and_wide_accumulator(device):
    # alternating 0/255 frames: every difference is 255, the worst case for the accumulator
    fr = np.zeros((300, 2, 3, 1), np.uint8)
    fr[1::2] = 255
    N = F.superimpose(fr, 258, device=device)
    assert N.dtype == np.uint16 and (N == 255 * 257).all()
    N = F.superimpose(fr, 300, device=device)
    assert N.dtype == np.uint32 and (N == 255 * 299).all()


@pytest.mark.parametrize("k", [1, 2, 3, 5])
def test_superimposer_sliding_window(device, rng, k):
    shape = (37, 53, 3)
    fr = rng.integers(0, 256, size=(11,) + shape, dtype=np.uint8)
    s = F.Superimposer(shape, k, device=device)
    s.acc.fill_(12345)  # poison: the first frame must reset it
    for n in range(fr.shape[0]):
        s.update(fr[n])
        lo = max(0, n + 1 - k)
        np.testing.assert_array_equal(s.N.numpy(), ref_superimpose(fr[lo:n + 1], n + 1 - lo))
    assert s.frames_seen == fr.shape[0]
    s.reset()
    s.update(fr[0])
    assert (s.N.numpy() == 0).all() and s.frames_seen == 1


def test_superimposer_device_frames_and_display(device, rng):
    shape = (16, 24, 4)
    fr = rng.integers(0, 256, size=(6,) + shape, dtype=np.uint8)
    s = F.Superimposer(shape, 4, device=device)
    for n in range(6):
        s.update(wp.array(fr[n], dtype=wp.uint8, device=device))
    ref = ref_superimpose(fr[2:], 4)
    np.testing.assert_array_equal(s.N.numpy(), ref)
    np.testing.assert_array_equal(s.display("saturate").numpy(), np.minimum(ref, 255))
    np.testing.assert_array_equal(s.display("mean").numpy(), (ref + 1) // 3)  # round half up of ref / 3
    np.testing.assert_array_equal(F.display(ref.astype(np.uint16), 4, "mean", device=device), (ref + 1) // 3)


def test_superimposer_in_cuda_graph():
    if not wp.is_cuda_available():
        pytest.skip("needs CUDA")
    shape = (8, 8, 3)
    rng = np.random.default_rng(3)
    fr = rng.integers(0, 256, size=(5,) + shape, dtype=np.uint8)
    s = F.Superimposer(shape, 3, device="cuda:0")
    src = wp.array(fr[0], dtype=wp.uint8, device="cuda:0")
    s.update(src)  # compile outside the capture
    s.reset()
    with wp.ScopedCapture(device="cuda:0") as cap:
        s.update(src)
    for n in range(5):
        src.assign(fr[n])
        wp.capture_launch(cap.graph)
    np.testing.assert_array_equal(s.N.numpy(), ref_superimpose(fr[2:], 3))


def test_superimpose_bad_input(device):
    ok = np.zeros((3, 4, 5, 3), np.uint8)
    with pytest.raises(TypeError, match="frames: expected a uint8 image, got dtype float32"):
        F.superimpose(ok.astype(np.float32), device=device)
    with pytest.raises(ValueError, match=r"frames: expected shape \(T, H, W, C\)"):
        F.superimpose(ok[0], device=device)
    with pytest.raises(ValueError, match="frames: empty image"):
        F.superimpose(ok[:0], device=device)
    with pytest.raises(ValueError, match="k: must be >= 1"):
        F.superimpose(ok, 0, device=device)
    with pytest.raises(ValueError, match="k: 4 frames asked for, the stack has 3"):
        F.superimpose(ok, 4, device=device)
    with pytest.raises(ValueError, match="channels"):
        F.superimpose(np.zeros((3, 4, 5, 2), np.uint8), device=device)
    with pytest.raises(ValueError, match="k: must be >= 1"):
        F.Superimposer((4, 5, 3), 0, device=device)
    s = F.Superimposer((4, 5, 3), 2, device=device)
    with pytest.raises(ValueError, match=r"frame: shape \(4, 6, 3\) does not match the stream's \(4, 5, 3\)"):
        s.update(np.zeros((4, 6, 3), np.uint8))
    with pytest.raises(TypeError, match="frame: expected a uint8 image"):
        s.update(np.zeros((4, 5, 3), np.float64))
    with pytest.raises(ValueError, match="mode"):
        s.display("log")


def test_superimpose_non_contiguous(device, rng):
    big = rng.integers(0, 256, size=(4, 20, 30, 3), dtype=np.uint8)
    view = big[::-1, ::2, 1:-1]  # negative and skipping strides: one copy, same result
    np.testing.assert_array_equal(F.superimpose(view, device=device), ref_superimpose(np.ascontiguousarray(view), 4))


# -- sensor intensities ---------------------------------------------------------------------------

def test_intensity_reference(device, rng):
    sp = rng.normal(size=(200, 3))
    sc = rng.normal(size=(200, 3))
    for delta in (128.0, 1.0, 0.5):
        for oor in ("black", "zero", "clip", "wrap"):
            lam = F.sensor_intensity(sp, sc, delta, out_of_range=oor, device=device)
            ref = np.vectorize(ref_intensity)(sp, sc, delta, "previous", oor)
            np.testing.assert_allclose(lam, ref, rtol=1e-14, atol=1e-12)
            if oor != "black":
                assert ((lam >= 0) & (lam < (256 if oor == "wrap" else 255.0 + 1e-12))).all()
    # black keeps the computed lambda, in range or not
    np.testing.assert_allclose(F.sensor_intensity(sp, sc, 0.5, device=device),
                               128 / 0.5 * (1 - (sp - sc) / (sp + sc)), rtol=1e-14, atol=1e-12)


def test_range_policies_tables_reference(device, rng):
    """Every out-of-range policy (and None: the lambda as given) on lambdas in and out of [0, 255]: the tables equal
    the NumPy reference, black's are all 0 exactly where lambda leaves [0, 255]."""
    lam = np.concatenate([rng.uniform(-600.0, 900.0, 40), rng.uniform(254.0, 257.0, 8), rng.uniform(0, 255, 8),
                          [-1e-300, 0.0, 255.0, 255.5, 256.0, -1e9, 1e9, np.nan]])
    lam = rng.permutation(lam)
    v = np.arange(256, dtype=np.uint8)
    for oor in ("black", "zero", "clip", "wrap", None):
        out = wp.array(poison((lam.size, 256), np.uint8), dtype=wp.uint8, device=device)
        lut = F.sensor_lut(lam, out_of_range=oor, out=out, device=device).numpy()
        np.testing.assert_array_equal(lut, ref_map(v, lam, oor), err_msg=str(oor))
        if oor == "black":
            outside = ~((lam >= 0) & (lam <= 255))  # NaN included
            assert (lut[outside] == 0).all() and (lut[~outside].max(axis=1) > 0).all()
    assert (F.sensor_lut(lam, device=device) == F.sensor_lut(lam, out_of_range="black", device=device)).all()
    with pytest.raises(ValueError, match="out_of_range: expected one of"):
        F.sensor_lut(lam, out_of_range="saturate")


def test_black_is_the_paper_example(device, rng):
    """delta = 1 (scale 128): lambda_x and lambda_z leave the intensity spectrum and their maps "remain black" under
    the default; "zero" gives the I/2 map of lambda = 0 instead."""
    sp, sc = np.array([9.0, 0.5, -2.0]), np.array([-7.0, 0.45, 2.5])
    lam = F.sensor_intensity(sp, sc, 1.0, device=device)
    assert lam[0] < 0 and lam[2] > 255 and 0 <= lam[1] <= 255
    img = rng.integers(0, 256, size=(9, 11, 3), dtype=np.uint8)
    maps = F.sensor_map(img, lam, device=device)
    assert (maps[0] == 0).all() and (maps[2] == 0).all()
    np.testing.assert_array_equal(maps[1], ref_map(img, lam[1:2])[0])
    lam0 = F.sensor_intensity(sp, sc, 1.0, out_of_range="zero", device=device)
    assert lam0[0] == 0.0
    np.testing.assert_array_equal(F.sensor_map(img, lam0, out_of_range="zero", device=device)[0],
                                  ref_map(img, [0.0])[0])  # I/2, rounded: not black


def test_intensity_paper_example_delta():
    # delta = 1 (scale 128) pushes typical ratios out of [0, 255]; delta = 128 (scale 1) keeps them in range
    sp, sc = np.array([9.0, 0.5, -2.0]), np.array([-7.0, 0.45, 2.5])
    lam1 = F.sensor_intensity(sp, sc, 1.0, out_of_range="clip")
    np.testing.assert_allclose(lam1, [0.0, 128 * (1 - 0.05 / 0.95), 255.0], rtol=1e-15)  # -896, 1280 clipped
    lam128 = F.sensor_intensity(sp, sc, 128.0)
    np.testing.assert_allclose(lam128, [ref_intensity(a, b) for a, b in zip(sp, sc, strict=True)])


def test_zero_denominator_policies(device):
    sp, sc = np.array([1.0, 2.0]), np.array([-1.0, 3.0])
    assert F.sensor_intensity(sp, sc, device=device)[0] == 1.0  # scale
    assert F.sensor_intensity(sp, sc, previous=[7.5, 0.0], device=device)[0] == 7.5
    assert np.isnan(F.sensor_intensity(sp, sc, zero="nan", device=device)[0])
    assert F.sensor_intensity(sp, sc, 2.0, zero="scale", previous=[7.5, 0], device=device)[0] == 64.0
    seq = np.array([[1.0], [2.0], [-2.0], [0.5]])
    lam = F.sensor_intensities(seq, 1.0, out_of_range="clip", device=device)
    # pair (2, -2) has a zero denominator: the previous pair's lambda carries over
    r01 = 128 * (1 - (1 - 2) / 3)
    np.testing.assert_allclose(lam[:, 0], [r01, r01, 0.0])  # the last pair gives -85.3: clipped to 0


def test_intensity_bad_input():
    with pytest.raises(ValueError, match=r"cur: 1 sample\(s\) are NaN or infinite; first at index \(1,\)"):
        F.sensor_intensity([1.0, 2.0], [1.0, np.nan])
    with pytest.raises(ValueError, match="delta: must be a positive finite number"):
        F.sensor_intensity([1.0], [1.0], 0.0)
    with pytest.raises(ValueError, match="zero: expected one of"):
        F.sensor_intensity([1.0], [1.0], zero="last")
    with pytest.raises(ValueError, match="out_of_range: expected one of"):
        F.sensor_intensity([1.0], [1.0], out_of_range="saturate")
    with pytest.raises(ValueError, match="do not broadcast"):
        F.sensor_intensity([1.0, 2.0], [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="samples: 1 sample"):
        F.sensor_intensities(np.array([[1.0], [np.inf]]))


# -- sensor maps ----------------------------------------------------------------------------------

def test_lut_reference(device):
    lam = np.array([0.0, 1.0, 0.5, 17.25, 128.0, 200.0, 255.0, np.nan])
    lut = F.sensor_lut(lam, device=device)
    assert isinstance(lut, np.ndarray)  # NumPy in, NumPy out
    np.testing.assert_array_equal(lut, ref_map(np.arange(256, dtype=np.uint8), lam))
    # monotone in the pixel value, and Lambda in [0, 1] maps into [0, 255]
    assert (np.diff(lut[:-1].astype(int), axis=1) >= 0).all()


def test_lut_monotone_for_every_lambda(device):
    """The fused pass's green test relies on it: every Eq. 56 table is non-decreasing in v for lambda <= 255 and
    non-increasing above (lambda = 128 / delta on a stream's first frame is not range-checked), rounding included."""
    lam = np.concatenate([np.linspace(0.0, 300.0, 30001), np.geomspace(1e-9, 1e6, 4001),
                          [254.999999999, 255.0, 255.000000001, 256.0, np.nan, np.inf]])
    d = np.diff(F.sensor_lut(lam, out_of_range=None, device=device).astype(int), axis=1)
    up, down = (d >= 0).all(axis=1), (d <= 0).all(axis=1)
    assert (up | down).all()
    assert up[lam <= 255].all() and down[lam >= 255].all()
    assert not up[lam > 300].all()  # the decreasing kind exists: the pass must handle it


def test_display_mean_at_the_uint16_limit(device):
    # k = 258 (uint16 N up to 65535): (N + 128) // 257 must not wrap around in 16 bits
    fr = np.zeros((258, 2, 3, 1), np.uint8)
    fr[1::2] = 255
    N = F.superimpose(fr, 258, device=device)
    assert N.dtype == np.uint16 and (N == 65535).all()
    np.testing.assert_array_equal(F.display(N, 258, "mean", device=device), 255)
    np.testing.assert_array_equal(F.display(N - 200, 258, "mean", device=device), (65335 + 128) // 257)


@pytest.mark.parametrize("shape", [(1, 1, 1), (1, 1, 4), (3, 5, 4), (16, 24, 3), (37, 53, 4)],
                         ids=lambda s: "x".join(map(str, s)))
@pytest.mark.parametrize("block_dim", [1, 64])
def test_gather_words_kernel_on_cpu(rng, shape, block_dim):
    """The CUDA gather (uint32 words, packed tables in shared memory, 16 maps a launch, tail bytes) on the CPU."""
    if block_dim > 1 and not hasattr(wp.config, "enable_cpu_blocks"):
        pytest.skip("Warp without CPU blocks")
    from relvis_warp.kernels import sensor_map as K

    img = rng.integers(0, 256, size=shape, dtype=np.uint8)
    lam = rng.uniform(0, 300, size=19)
    lut = F.sensor_lut(wp.array(lam, dtype=wp.float64, device="cpu"))  # wp.array in, wp.array out
    n = img.size
    out = wp.array(poison((19, n), np.uint8), dtype=wp.uint8, device="cpu")
    saved = getattr(wp.config, "enable_cpu_blocks", False)
    wp.config.enable_cpu_blocks = block_dim > 1
    try:
        for m0 in range(0, 19, K.GATHER_MAPS):
            nblk = 3
            wp.launch_tiled(K.KERNELS[()].gather_words, dim=[nblk], block_dim=block_dim, device="cpu",
                            inputs=[wp.array(img.ravel(), dtype=wp.uint8, device="cpu"), n, n // 4, lut, m0,
                                    min(K.GATHER_MAPS, 19 - m0), out, nblk])
    finally:
        wp.config.enable_cpu_blocks = saved
    np.testing.assert_array_equal(out.numpy().reshape((19,) + shape), ref_map(img, lam))


@pytest.mark.parametrize("shape", SIZES, ids=lambda s: "x".join(map(str, s)))
def test_sensor_map_reference(device, rng, shape):
    img = rng.integers(0, 256, size=shape, dtype=np.uint8)
    lam = rng.uniform(0, 255, size=12)  # accelerometer, gyroscope, magnetometer, time: 12 maps in one pass
    out = F.sensor_map(img, lam, device=device)
    assert out.shape == (12,) + shape and out.dtype == np.uint8
    np.testing.assert_array_equal(out, ref_map(img, lam))


def test_sensor_map_into_warp_array(device, rng):
    img = rng.integers(0, 256, size=(9, 11, 3), dtype=np.uint8)
    w = wp.array(img, dtype=wp.uint8, device=device)
    out = F.sensor_map(w, [3.0, 40.0], device=device)
    assert isinstance(out, wp.array) and out.shape == (2, 9, 11, 3)
    np.testing.assert_array_equal(out.numpy(), ref_map(img, [3.0, 40.0]))


def test_map_histograms_equal_histograms_of_maps(device, rng):
    img = rng.integers(0, 256, size=(40, 50, 3), dtype=np.uint8)
    lam = np.array([0.0, 9.0, 100.0, 250.0])
    hist = np.stack([np.bincount(img[..., c].ravel(), minlength=256) for c in range(3)]).astype(np.int64)
    lut = F.sensor_lut(lam, device=device)
    mh = F.map_histograms(hist, lut, device=device)
    maps = ref_map(img, lam)
    for m in range(4):
        for c in range(3):
            np.testing.assert_array_equal(mh[m, c], np.bincount(maps[m, ..., c].ravel(), minlength=256))
        assert (mh[m].sum(axis=-1) == 40 * 50).all()


def test_results_in_the_callers_kind_and_into_out(device, rng):
    """NumPy in, NumPy out; wp.array in, wp.array out on its device; ``out=`` is written and returned."""
    sp, sc = np.array([1.0, 2.0, 3.0]), np.array([2.0, 2.0, 1.0])
    want = F.sensor_intensity(sp, sc, device=device)
    got = F.sensor_intensity(wp.array(sp, dtype=wp.float64, device=device), sc)
    assert isinstance(got, wp.array) and str(got.device) == str(wp.get_device(device))
    np.testing.assert_array_equal(got.numpy(), want)
    out = np.empty(3)
    assert F.sensor_intensity(sp, sc, out=out, device=device) is out
    np.testing.assert_array_equal(out, want)
    seq = np.array([[1.0, 2.0], [2.0, 2.0], [3.0, 1.0]])
    lam_seq = F.sensor_intensities(wp.array(seq, dtype=wp.float64, device=device))
    assert isinstance(lam_seq, wp.array) and lam_seq.shape == (2, 2)
    np.testing.assert_array_equal(lam_seq.numpy(), F.sensor_intensities(seq, device=device))
    lam = np.array([3.0, 40.0, 200.0])
    lut = F.sensor_lut(lam, device=device)
    wlut = wp.empty((3, 256), dtype=wp.uint8, device=device)
    assert F.sensor_lut(wp.array(lam, dtype=wp.float64, device=device), out=wlut) is wlut
    np.testing.assert_array_equal(wlut.numpy(), lut)
    img = rng.integers(0, 256, size=(9, 11, 3), dtype=np.uint8)
    np.testing.assert_array_equal(F.apply_lut(img, lut, device=device), F.sensor_map(img, lam, device=device))
    maps = wp.empty((3, 9, 11, 3), dtype=wp.uint8, device=device)
    assert F.apply_lut(wp.array(img, dtype=wp.uint8, device=device), wlut, out=maps) is maps
    np.testing.assert_array_equal(maps.numpy(), ref_map(img, lam))
    hist = np.stack([np.bincount(img[..., c].ravel(), minlength=256) for c in range(3)]).astype(np.int64)
    mh = F.map_histograms(hist, lut, device=device)
    assert isinstance(mh, np.ndarray) and mh.shape == (3, 3, 256)
    wmh = wp.empty((3, 3, 256), dtype=wp.int64, device=device)
    assert F.map_histograms(wp.array(hist, dtype=wp.int64, device=device), lut, out=wmh) is wmh
    np.testing.assert_array_equal(wmh.numpy(), mh)
    with pytest.raises(ValueError, match="out: expected shape"):
        F.sensor_lut(lam, out=np.empty((2, 256), np.uint8), device=device)
    with pytest.raises(TypeError, match="lut: expected"):
        F.apply_lut(img, lut.astype(np.int32), device=device)


def test_green_ratio(device, rng):
    img = rng.integers(0, 256, size=(33, 47, 3), dtype=np.uint8)
    img[0, 0] = [10, 200, 200]  # a tie does not count
    g = img[..., 1].astype(int)
    ref = np.mean((g > img[..., 0]) & (g > img[..., 2]))
    assert F.green_ratio(img, device=device) == pytest.approx(ref, abs=0)
    stack = np.stack([img, np.zeros_like(img)])
    np.testing.assert_allclose(F.green_ratio(stack, device=device), [ref, 0.0])
    rgba = np.concatenate([img, np.full(img.shape[:2] + (1,), 255, np.uint8)], axis=-1)
    assert F.green_ratio(rgba, "rgba", device=device) == pytest.approx(ref, abs=0)
    with pytest.raises(ValueError, match="order"):
        F.green_ratio(img, "gbr")
    with pytest.raises(ValueError, match="channels"):
        F.green_ratio(img[..., :1])


@pytest.mark.parametrize("m", [1, 3, 16, 17, 33])
def test_sensor_map_many_maps_and_layouts(device, rng, m):
    """Every map count (CUDA: 16 maps a launch), a 4-aligned and an odd byte count, and an offset image."""
    lam = rng.uniform(0, 255, size=m)
    for shape in [(24, 40, 3), (5, 7, 3)]:
        img = rng.integers(0, 256, size=shape, dtype=np.uint8)
        out = wp.array(poison((m,) + shape, np.uint8), dtype=wp.uint8, device=device)
        F.sensor_map(wp.array(img, dtype=wp.uint8, device=device), lam, out=out)
        np.testing.assert_array_equal(out.numpy(), ref_map(img, lam))
    flat = wp.array(rng.integers(0, 256, size=24 * 40 * 3 + 1, dtype=np.uint8), dtype=wp.uint8, device=device)
    shifted = flat[1:].reshape((24, 40, 3))  # starts 1 byte past an allocation: the byte kernel takes it
    np.testing.assert_array_equal(F.sensor_map(shifted, lam).numpy(), ref_map(shifted.numpy(), lam))


def test_outputs_poisoned(device, rng):
    """Every element of every output is written: out= buffers start as garbage, never zeros."""
    img = rng.integers(0, 256, size=(7, 13, 3), dtype=np.uint8)
    out = poison((2,) + img.shape, np.uint8)
    assert F.sensor_map(img, [1.0, 2.0], out=out, device=device) is out
    np.testing.assert_array_equal(out, ref_map(img, [1.0, 2.0]))
    fr = rng.integers(0, 256, size=(4,) + img.shape, dtype=np.uint8)
    n = poison(img.shape, np.uint16)
    assert F.superimpose(fr, 3, out=n, device=device) is n
    np.testing.assert_array_equal(n, ref_superimpose(fr, 3))
    c = wp.array(poison((4,) + img.shape, np.uint16), dtype=wp.uint16, device=device)
    assert F.superimpose(fr, cumulative=True, out=c, device=device) is c
    np.testing.assert_array_equal(c.numpy()[3], ref_superimpose(fr, 4))
    d = poison(img.shape, np.uint8)
    F.display(n, 3, "mean", out=d, device=device)
    np.testing.assert_array_equal(d, (ref_superimpose(fr, 3) + 1) // 2)
    with pytest.raises(ValueError, match=r"out: expected shape \(7, 13, 3\)"):
        F.superimpose(fr, 3, out=np.zeros((7, 13), np.uint16), device=device)
    with pytest.raises(TypeError, match="out: expected dtype uint16"):
        F.superimpose(fr, 3, out=np.zeros(img.shape, np.uint32), device=device)


# -- CPU row bands: any thread count, words and tails ---------------------------------------------------------------

@pytest.mark.parametrize("shape", [(13, 17, 3), (23, 5, 4), (9, 37, 1), (2, 3, 3)], ids=lambda s: "x".join(map(str, s)))
def test_cpu_bands_any_thread_count(rng, cpu_threads, shape):
    """Superimposition (stack, cumulative, sliding window with both views), sensor maps and green ratios split in
    1, 2 or 7 row bands, on widths whose rows are not whole words: exactly the references."""
    frames = frames_for(rng, shape, 6)
    for k in (2, 4):
        np.testing.assert_array_equal(F.superimpose(frames, k, device="cpu"), ref_superimpose(frames, k))
    cum = F.superimpose(frames, cumulative=True, device="cpu")
    for i in range(6):
        np.testing.assert_array_equal(cum[i], ref_superimpose(frames, i + 1))
    for k in (1, 3, 300):
        s = F.Superimposer(shape, k, device="cpu")
        s.acc.fill_(999)
        for i in range(6):
            s.update(frames[i])
            N = ref_superimpose(frames[max(0, i + 1 - k): i + 1], min(k, i + 1))
            np.testing.assert_array_equal(s.N.numpy(), N)
            d = max(k - 1, 1)
            np.testing.assert_array_equal(s.display("saturate").numpy(), np.minimum(N, 255))
            np.testing.assert_array_equal(s.display("mean").numpy(), (N + d // 2) // d)
    lam = np.array([0.5, 40.0, 250.0])
    np.testing.assert_array_equal(F.sensor_map(frames[0], lam, device="cpu"), ref_map(frames[0], lam))
    if shape[2] >= 3:
        maps = ref_map(frames[1], lam)
        g = maps[..., 1].astype(int)
        want = ((g > maps[..., 0]) & (g > maps[..., 2])).reshape(3, -1).mean(-1)
        np.testing.assert_allclose(F.green_ratio(maps, "bgr" if shape[2] == 3 else "bgra", device="cpu"), want,
                                   rtol=0, atol=0)


def test_map_values_never_below_lambda(device):
    """Under the normalised reading of Eq. 56 (I, lambda / 255 in [0, 1], relativistic addition) every map value is
    >= lambda, and one within a bin of lambda (<= lambda + 1) exists only for lambda in {0..3, 253..255} (exactly
    lambda only for {0, 1, 255}): a map histogram's peak can sit at lambda only there, not in general."""
    lam = np.arange(256.0)
    lut = F.sensor_lut(lam, device=device).astype(int)
    ref = ref_map(np.arange(256, dtype=np.uint8), lam).astype(int)
    np.testing.assert_array_equal(lut, ref)
    assert (lut >= lam[:, None]).all()
    near = [int(x) for x in lam if (lut[int(x)] <= x + 1).any()]
    assert near == [0, 1, 2, 3, 253, 254, 255]
    assert [int(x) for x in lam if (lut[int(x)] == x).any()] == [0, 1, 255]
    fine = np.linspace(0.0, 255.0, 2551)  # non-integer lambdas too: nothing below lambda - 1/2 after rounding
    assert (F.sensor_lut(fine, device=device) >= np.floor(fine + 0.5)[:, None]).all()
