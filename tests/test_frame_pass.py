"""The fused frame pass equals the unfused chain of kernels and the NumPy references, exactly."""

import numpy as np
import pytest
import warp as wp
from test_frames import ref_map, ref_superimpose

from relvis_warp import frames as F

SIZES = [(1, 1, 1), (37, 53, 3), (480, 640, 4), (1080, 1920, 3)]


def bincounts(img):
    return np.stack([np.bincount(img[..., c].ravel(), minlength=256) for c in range(img.shape[-1])])


def ref_green(maps, g):
    """Strict-green pixel counts per map image ``(M, H, W, C)``."""
    if maps.shape[-1] < 3:
        return np.zeros(maps.shape[0], np.int64)
    others = [c for c in range(3) if c != g]
    gv = maps[..., g].astype(int)
    win = np.ones(gv.shape, bool)
    for c in others:
        win &= gv > maps[..., c]
    return win.reshape(maps.shape[0], -1).sum(-1)


def ref_view(N, k, mode):
    """N_k's uint8 view in NumPy: saturate at 255, or (N + d // 2) // d with d = k - 1 differences."""
    if mode == "saturate":
        return np.minimum(N, 255).astype(np.uint8)
    d = max(k - 1, 1)
    return ((N.astype(np.int64) + d // 2) // d).astype(np.uint8)


def run_chain(frames, samples, k, mode="saturate", g=1, **kw):
    """The unfused reference chain: NumPy for superimposition, the view and histograms, the library's own map
    functions (Eq. 55-56, tested against NumPy in test_frames.py)."""
    m = samples.shape[1]
    lam_seq = F.sensor_intensities(samples, **kw) if m else np.zeros((len(frames) - 1, 0))
    out = []
    scale = 128.0 / kw.get("delta", 128.0)
    for n in range(len(frames)):
        lo = max(0, n + 1 - k)
        N = ref_superimpose(frames[lo:n + 1], n + 1 - lo)
        lam = np.full(m, scale) if n == 0 else lam_seq[n - 1]
        # lambda is already the policy's (the first frame's scale is not range-checked); black blackens its table
        oor = "black" if kw.get("out_of_range", "black") == "black" else None
        maps = ref_map(frames[n], lam, oor) if m else np.zeros((0,) + frames.shape[1:], np.uint8)
        view = ref_view(N, k, mode)
        out.append(dict(N=N, lam=lam, maps=maps, view=view, hist=bincounts(frames[n]), hist_N=bincounts(view),
                        map_hist=np.stack([bincounts(x) for x in maps]) if m else np.zeros((0,) + view.shape[-1:]
                                                                                           + (256,), np.int64),
                        green=ref_green(maps, g) if m else np.zeros(0, np.int64)))
    return out


@pytest.mark.parametrize("tiled", [False, True], ids=["rows", "tiled"])
@pytest.mark.parametrize("shape", SIZES, ids=lambda s: "x".join(map(str, s)))
def test_fused_equals_unfused(device, rng, shape, tiled):
    if tiled and device != "cpu":
        pytest.skip("CUDA always runs the tiled kernel; covered by the rows id")
    if tiled and shape == (1080, 1920, 3):
        pytest.skip("the CPU's one-lane tiled path is only a logic check: small sizes are enough")
    t = 3 if shape == (1080, 1920, 3) else 6
    frames = rng.integers(0, 256, size=(t,) + shape, dtype=np.uint8)
    m = 4
    samples = rng.normal(size=(t, m))
    samples[2, 1] = -samples[1, 1]  # a zero denominator: the previous lambda carries over
    fp = F.FramePass(shape, k=3, n_maps=m, write_maps=True, device=device, _tiled_on_cpu=tiled)
    fp.acc.fill_(777)  # poisoned state: the first frame must reset it
    ref = run_chain(frames, samples, 3)
    for n in range(t):
        fp.update(frames[n], samples[n])
        r = fp.results()
        e = ref[n]
        np.testing.assert_array_equal(r["N"], e["N"])
        np.testing.assert_array_equal(r["hist"], e["hist"])
        np.testing.assert_array_equal(r["hist_N"], e["hist_N"])
        np.testing.assert_allclose(r["lam"], e["lam"], rtol=1e-15, atol=0)
        np.testing.assert_array_equal(r["maps"], e["maps"])
        np.testing.assert_array_equal(r["map_hist"], e["map_hist"])
        np.testing.assert_array_equal(r["green"], e["green"])
        assert (r["hist"].sum(-1) == shape[0] * shape[1]).all()
        assert (r["map_hist"].sum(-1) == shape[0] * shape[1]).all()


def test_fused_matches_library_chain(device, rng):
    """Against the library's own unfused kernels: Superimposer, sensor_map, map_histograms, green_ratio."""
    shape = (48, 64, 3)
    frames = rng.integers(0, 256, size=(5,) + shape, dtype=np.uint8)
    samples = rng.normal(size=(5, 3)) + 2.0
    fp = F.FramePass(shape, k=2, n_maps=3, write_maps=False, device=device)
    sup = F.Superimposer(shape, 2, device=device)
    for n in range(5):
        fp.update(frames[n], samples[n])
        sup.update(frames[n])
    r = fp.results()
    np.testing.assert_array_equal(r["N"], sup.N.numpy())
    lam = F.sensor_intensity(samples[3], samples[4])
    np.testing.assert_allclose(r["lam"], lam, rtol=1e-15)
    maps = F.sensor_map(frames[4], r["lam"], device=device)
    np.testing.assert_array_equal(r["map_hist"], F.map_histograms(bincounts(frames[4]), F.sensor_lut(r["lam"])))
    np.testing.assert_allclose(r["green_ratio"], F.green_ratio(maps, device=device))
    assert "maps" not in r
    with pytest.raises(RuntimeError, match="write_maps=False"):
        fp.maps  # noqa: B018


def test_no_maps_and_display_mean(device, rng):
    shape = (10, 12, 1)
    frames = rng.integers(0, 256, size=(4,) + shape, dtype=np.uint8)
    fp = F.FramePass(shape, k=4, display="mean", device=device)
    for n in range(4):
        fp.update(frames[n])
    r = fp.results()
    N = ref_superimpose(frames, 4)
    np.testing.assert_array_equal(r["N"], N)
    np.testing.assert_array_equal(r["hist_N"], bincounts(((N + 1) // 3).astype(np.uint8)))
    assert r["lam"].shape == (0,) and r["green"].shape == (0,)


def test_reset_starts_a_new_stream(device, rng):
    shape = (6, 7, 3)
    frames = rng.integers(0, 256, size=(4,) + shape, dtype=np.uint8)
    fp = F.FramePass(shape, k=2, n_maps=1, device=device)
    for n in range(3):
        fp.update(frames[n], [float(n + 1)])
    fp.reset()
    fp.update(frames[3], [5.0])
    r = fp.results()
    assert (r["N"] == 0).all() and r["lam"][0] == 1.0  # first frame again: no difference, lambda = scale


def test_frame_pass_in_cuda_graph():
    if not wp.is_cuda_available():
        pytest.skip("needs CUDA")
    rng = np.random.default_rng(5)
    shape = (120, 160, 3)
    frames = rng.integers(0, 256, size=(5,) + shape, dtype=np.uint8)
    samples = rng.normal(size=(5, 3))
    fp = F.FramePass(shape, k=3, n_maps=3, write_maps=True, write_view=True, device="cuda:0")
    src = wp.array(frames[0], dtype=wp.uint8, device="cuda:0")
    s_dev = wp.array(samples[0], dtype=wp.float64, device="cuda:0")
    fp.update(src, s_dev)  # compile and load outside the capture
    fp.reset()
    with wp.ScopedCapture(device="cuda:0") as cap:
        fp.update(src, s_dev)
    ref = run_chain(frames, samples, 3)
    for n in range(5):
        src.assign(frames[n])
        s_dev.assign(samples[n])
        wp.capture_launch(cap.graph)
    r = fp.results()
    np.testing.assert_array_equal(r["N"], ref[4]["N"])
    np.testing.assert_array_equal(r["maps"], ref[4]["maps"])
    np.testing.assert_array_equal(r["hist"], ref[4]["hist"])
    for key in ("hist_N", "view", "map_hist", "green"):
        np.testing.assert_array_equal(r[key], ref[4][key])


# -- the CUDA pass's arithmetic on every layout (on the CPU through _tiled_on_cpu) ------------------------------

PATHS = ["rows", "tiled"]
ODD_SIZES = [(1, 1, 1), (1, 1, 3), (1, 2, 3), (7, 5, 3), (9, 11, 1), (6, 7, 4), (13, 17, 3), (2, 3, 4)]
# k, maps, write_maps, write_view, display
CONFIGS = [(1, 0, False, True, "saturate"), (2, 1, True, True, "mean"), (4, 3, True, False, "mean"),
           (4, 12, True, True, "saturate"), (2, 16, False, True, "mean"), (3, 5, True, True, "saturate")]


def _frames(rng, shape, t, content="random"):
    if content == "flat":  # one value per frame and channel: every lane of a warp counts into one bin
        return np.broadcast_to(rng.integers(0, 256, size=(t, 1, 1, shape[2]), dtype=np.uint8), (t,) + shape).copy()
    if content == "extremes":  # 0 / 255 alternating: the largest differences, the saturated view
        fr = np.zeros((t,) + shape, np.uint8)
        fr[1::2] = 255
        return fr
    return rng.integers(0, 256, size=(t,) + shape, dtype=np.uint8)


def _pass(device, path, shape, k, m, wm, wv, mode, **kw):
    if path == "tiled" and device != "cpu":
        pytest.skip("CUDA always runs the tiled kernel; covered by the rows id")
    return F.FramePass(shape, k=k, n_maps=m, write_maps=wm, write_view=wv, display=mode, device=device,
                       _tiled_on_cpu=path == "tiled", **kw)


def _run_and_compare(fp, frames, samples, k, mode, **kw):
    ref = run_chain(frames, samples, k, mode, **{a: kw[a] for a in ("delta", "zero", "out_of_range") if a in kw})
    m = samples.shape[1]
    fp.acc.fill_(777)  # poisoned state and outputs: the first frame resets N, every byte of the images is written
    if fp.write_view:
        fp.view.fill_(0xEA)
    if fp.write_maps and m:
        fp.maps.fill_(0xEA)
    for n in range(len(frames)):
        fp.update(frames[n], samples[n] if m else None)
        r, e = fp.results(), ref[n]
        for key in ("N", "hist", "hist_N", "map_hist", "green") + (("maps",) if fp.write_maps else ()) + \
                (("view",) if fp.write_view else ()):
            np.testing.assert_array_equal(r[key], e[key], err_msg=f"frame {n}: {key}")
        np.testing.assert_allclose(r["lam"], e["lam"], rtol=1e-15, atol=0)


@pytest.mark.parametrize("cfg", CONFIGS, ids=lambda c: "k{}_m{}_{}{}_{}".format(c[0], c[1], "M" if c[2] else "-",
                                                                                   "V" if c[3] else "-", c[4]))
@pytest.mark.parametrize("shape", ODD_SIZES, ids=lambda s: "x".join(map(str, s)))
@pytest.mark.parametrize("path", PATHS)
def test_fused_layouts(device, rng, path, shape, cfg):
    """Byte counts that are not a multiple of 4 (the tail bytes, pixels across the last whole word), C in {1, 3, 4},
    k in {1, 2, 3, 4}, 0 to 16 maps (groups of 4), maps and view on and off, both display modes."""
    k, m, wm, wv, mode = cfg
    t = 5
    frames = _frames(rng, shape, t)
    samples = rng.normal(size=(t, m)) + 1.5
    if m > 1:
        samples[2, 1] = -samples[1, 1]  # a zero denominator: the previous lambda carries over
    fp = _pass(device, path, shape, k, m, wm, wv, mode)
    _run_and_compare(fp, frames, samples, k, mode)


@pytest.mark.parametrize("case", ["decreasing", "black", "nan", "wrap", "flat", "extremes", "uint32", "uint32_c3"])
@pytest.mark.parametrize("path", PATHS)
def test_fused_special_tables_and_content(device, rng, path, case):
    """Tables that fall (the first frame's lambda = 128 / delta > 255), constant tables (NaN lambda), lambda wrapped
    into [255, 256), black tables (the default policy, lambda out of range), single-valued and extreme frames, and the
    uint32 accumulator (k > 258)."""
    shape, k, m, kw, content = (13, 17, 3), 3, 6, {}, "random"
    if case == "decreasing":
        kw = dict(delta=0.3, out_of_range="zero")
    elif case == "black":
        kw = dict(delta=0.4)  # scale 320: the first frame's tables are black too
    elif case == "nan":
        kw = dict(zero="nan")
    elif case == "wrap":
        kw = dict(delta=0.3, out_of_range="wrap")
    elif case in ("flat", "extremes"):
        content = case
    else:
        shape, k = ((6, 7, 4) if case == "uint32" else (7, 5, 3)), 300
    t = 5
    frames = _frames(rng, shape, t, content)
    samples = rng.normal(size=(t, m)) + 1.5
    samples[2, :3] = -samples[1, :3]  # zero denominators: NaN lambda under zero="nan"
    for mode in ("saturate", "mean"):
        fp = _pass(device, path, shape, k, m, True, True, mode, **kw)
        assert fp.dtype == (np.uint32 if case.startswith("uint32") else np.uint16)
        _run_and_compare(fp, frames, samples, k, mode, **kw)


@pytest.mark.skipif(not hasattr(wp.config, "enable_cpu_blocks"), reason="Warp without CPU blocks")
@pytest.mark.parametrize("shape", [(7, 5, 3), (37, 53, 3), (24, 32, 4), (31, 17, 1)],
                         ids=lambda s: "x".join(map(str, s)))
def test_tiled_pass_with_real_blocks_on_cpu(rng, shape):
    """The CUDA pass's block logic (lanes, grid-stride walk, replicas, shared tables, block sums, the last block's
    read-back of every block's counters) with Warp's multi-lane CPU blocks, on several blocks."""
    saved = wp.config.enable_cpu_blocks
    wp.config.enable_cpu_blocks = True
    try:
        # R = 8 < 12 maps: the last block scatters the map histograms in two rounds
        for bd, R, content, (k, m, wm, wv, mode) in [(64, None, "random", (4, 12, True, True, "mean")),
                                                     (32, None, "flat", (2, 3, True, True, "saturate")),
                                                     (64, None, "extremes", (1, 0, False, True, "saturate")),
                                                     (64, 8, "random", (3, 12, True, True, "saturate"))]:
            t = 4
            frames = _frames(rng, shape, t, content)
            samples = rng.normal(size=(t, m)) + 1.5
            fp = F.FramePass(shape, k=k, n_maps=m, write_maps=wm, write_view=wv, display=mode, device="cpu",
                             _tiled_on_cpu=True, _block_dim=bd, _replicas=R)
            assert fp._nblk > 1 or fp.n < 4 * bd * 2
            _run_and_compare(fp, frames, samples, k, mode)
    finally:
        wp.config.enable_cpu_blocks = saved


def test_green_fallback_for_a_table_of_neither_kind(device, rng):
    """Eq. 56 tables are monotone, but the pass checks: a table that is neither non-decreasing nor non-increasing
    (injected here between _begin_tiled and the pass) takes the three-lookup green test, exactly."""
    shape, m = (13, 17, 3), 6
    frame = _frames(rng, shape, 1)[0]
    fp = F.FramePass(shape, 2, n_maps=m, write_maps=True, device=device, _tiled_on_cpu=True)
    cur = wp.array(np.linspace(1.0, 2.0, m), dtype=wp.float64, device=device)
    fp.update(frame, cur)
    lut = fp.lut.numpy().copy()
    lut[1] = rng.permutation(256)  # group 0, byte 1
    lut[5] = 255 - lut[5]  # group 1: a non-increasing table next to the general one
    tab8, thr8, flags8 = (np.array(a.numpy()) for a in (fp._tab8, fp._thr8, fp._flags8))
    for j in (1, 5):
        q, i = divmod(j, 4)
        row = lut[j].astype(int)
        tab8[(q * 256 + np.arange(256)) * 4 + i] = row
        if j == 1:
            thr8[(q * 256 + np.arange(256)) * 4 + i] = 0
            flags8[(4 + q) * 4 + i] = 255
        else:  # 255 - pe[v], pe[v] the last index of v's plateau
            pe = np.array([np.nonzero(row == row[v])[0].max() for v in range(256)])
            thr8[(q * 256 + np.arange(256)) * 4 + i] = 255 - pe
            flags8[q * 4 + i] = 255
    for a, h in ((fp._tab8, tab8), (fp._thr8, thr8), (fp._flags8, flags8)):
        a.assign(h)
    f = wp.array(frame.ravel(), dtype=wp.uint8, device=device)
    wp.launch_tiled(fp._pass, dim=[fp._nblk], block_dim=fp._bd, device=device, inputs=fp._pass_inputs(f, cur))
    maps = lut[:, frame]
    np.testing.assert_array_equal(fp.green.numpy()[:m], ref_green(maps, 1))
    np.testing.assert_array_equal(fp.maps.numpy(), maps)
    np.testing.assert_array_equal(fp.map_hist.numpy(), np.stack([bincounts(x) for x in maps]))


@pytest.mark.parametrize("mode", ["saturate", "mean"])
@pytest.mark.parametrize("path", PATHS)
def test_view_is_display_of_N(device, rng, path, mode):
    """``view`` is exactly ``display(N, k, mode)`` after every frame (the stream layer's FAST input and snapshots)."""
    shape, k = (37, 53, 3), 4
    frames = _frames(rng, shape, 7)
    fp = _pass(device, path, shape, k, 2, False, True, mode)
    assert fp.display_mode == mode and fp.write_view
    fp.view.fill_(0xEA)
    for n in range(len(frames)):
        fp.update(frames[n], [1.0 + n, 2.0])
        np.testing.assert_array_equal(fp.view.numpy(), F.display(fp.N, k, mode).numpy())
        assert fp.view.shape == shape and fp.view.dtype == wp.uint8
    with pytest.raises(RuntimeError, match="write_view=False"):
        F.FramePass(shape, k, device=device).view  # noqa: B018


def test_public_attributes(device):
    fp = F.FramePass((4, 6, 3), 5, n_maps=2, write_view=True, display="mean", device=device)
    assert (fp.shape, fp.k, fp.n_maps, fp.n, fp.npix) == ((4, 6, 3), 5, 2, 72, 24)
    assert (fp.write_maps, fp.write_view, fp.display_mode, fp.dtype) == (False, True, "mean", np.uint16)
    assert fp.device == wp.get_device(device)
    for name in ("shape", "k", "n_maps", "n", "npix", "dtype", "device", "display_mode", "write_maps", "write_view"):
        with pytest.raises(AttributeError):
            setattr(fp, name, None)
    assert fp.ring.shape == (4, 72)


def test_frame_off_a_word_boundary(device, rng):
    """A device frame that starts 1 byte past an allocation goes through the staging buffer (the pass reads words)."""
    shape, t = (9, 10, 3), 4
    frames = _frames(rng, shape, t)
    samples = rng.normal(size=(t, 3))
    fp = F.FramePass(shape, 3, n_maps=3, write_maps=True, write_view=True, device=device)
    ref = run_chain(frames, samples, 3)
    buf = wp.zeros(fp.n + 1, dtype=wp.uint8, device=device)
    for n in range(t):
        buf.assign(np.concatenate([[0], frames[n].ravel()]))
        fp.update(buf[1:].reshape(shape), samples[n])
        r = fp.results()
        for key in ("N", "hist", "hist_N", "maps", "view", "green", "map_hist"):
            np.testing.assert_array_equal(r[key], ref[n][key])


def test_frame_pass_bad_input(device):
    with pytest.raises(ValueError, match="shape"):
        F.FramePass((4, 5, 2), device=device)
    with pytest.raises(ValueError, match="n_maps"):
        F.FramePass((4, 5, 3), n_maps=17, device=device)
    with pytest.raises(ValueError, match="k: must be >= 1"):
        F.FramePass((4, 5, 3), k=0, device=device)
    with pytest.raises(ValueError, match="display"):
        F.FramePass((4, 5, 3), display="log", device=device)
    fp = F.FramePass((4, 5, 3), n_maps=2, device=device)
    with pytest.raises(ValueError, match=r"frame: shape \(4, 6, 3\) does not match the stream's \(4, 5, 3\)"):
        fp.update(np.zeros((4, 6, 3), np.uint8), [1.0, 2.0])
    with pytest.raises(ValueError, match="samples: 2 map axes need 2 samples per frame"):
        fp.update(np.zeros((4, 5, 3), np.uint8))
    with pytest.raises(ValueError, match="samples: expected 2 values, got 3"):
        fp.update(np.zeros((4, 5, 3), np.uint8), [1.0, 2.0, 3.0])
    with pytest.raises(TypeError, match="frame: expected a uint8 image"):
        fp.update(np.zeros((4, 5, 3), np.float32), [1.0, 2.0])


# -- the CPU bands: any thread count, exactly ---------------------------------------------------------------------

BAND_SIZES = [(13, 17, 3), (23, 37, 3), (20, 21, 4), (15, 29, 1), (61, 45, 3), (3, 1, 3)]


@pytest.mark.parametrize("cfg", [(2, 7, False, True, "saturate"), (4, 3, True, True, "mean"), (1, 2, True, False,
                                                                                                 "saturate")],
                         ids=["k2_m7", "k4_m3_maps_mean", "k1_m2_maps"])
@pytest.mark.parametrize("shape", BAND_SIZES, ids=lambda s: "x".join(map(str, s)))
def test_bands_any_thread_count(rng, cpu_threads, shape, cfg):
    """The CPU pass split in 1, 2 or 7 row bands (7 divides none of these heights; widths are not multiples of 8,
    so groups of words cross rows and every band has a tail) equals the reference, counters included."""
    k, m, wm, wv, mode = cfg
    frames = _frames(rng, shape, 5)
    samples = rng.normal(size=(5, m)) + 1.5
    fp = F.FramePass(shape, k=k, n_maps=m, write_maps=wm, write_view=wv, display=mode, device="cpu")
    assert len(fp._bands.launches) == min(cpu_threads, shape[0])
    _run_and_compare(fp, frames, samples, k, mode)


@pytest.mark.parametrize("case", ["decreasing", "uint32"])
def test_bands_special_tables(rng, cpu_threads, case):
    """Falling tables (the (G, min) joint histogram) and the uint32 accumulator, on every thread count."""
    shape, k, kw = ((29, 19, 3), 3, dict(delta=0.3)) if case == "decreasing" else ((17, 23, 4), 300, {})
    frames = _frames(rng, shape, 5)
    samples = rng.normal(size=(5, 5)) + 1.5
    for mode in ("saturate", "mean"):
        fp = F.FramePass(shape, k=k, n_maps=5, write_maps=True, write_view=True, display=mode, device="cpu", **kw)
        _run_and_compare(fp, frames, samples, k, mode, **kw)


def test_bands_green_fallback_for_a_table_of_neither_kind(rng, cpu_threads):
    """A table that is neither non-decreasing nor non-increasing (injected after _begin) is counted pixel by pixel
    in the bands, next to a falling table (the (G, min) histogram) and rising ones."""
    shape, m = (23, 37, 3), 6
    frames = _frames(rng, shape, 2)
    fp = F.FramePass(shape, 2, n_maps=m, write_maps=True, device="cpu")
    fp.update(frames[0], np.linspace(1.0, 2.0, m))
    lut = fp.lut.numpy()
    lut[1] = rng.permutation(256)
    lut[4] = 255 - lut[4]
    fp._bands.set_param_at_index(0, wp.array(frames[1].ravel(), dtype=wp.uint8, device="cpu"))
    fp._bound = (0, 0)
    fp._bands.launch()
    fp._joint_cmd.launch()
    fp._end_cmd.launch()
    maps = lut[:, frames[1]]
    np.testing.assert_array_equal(fp.green.numpy()[:m], ref_green(maps, 1))
    np.testing.assert_array_equal(fp.maps.numpy(), maps)
    np.testing.assert_array_equal(fp.map_hist.numpy(), np.stack([bincounts(x) for x in maps]))


def test_bands_thread_argument(rng):
    """``threads=`` picks the band count (default: cpu_threads() when made); a bad count is refused by name."""
    shape = (23, 37, 3)
    frames = _frames(rng, shape, 3)
    samples = rng.normal(size=(3, 2)) + 1.5
    fp = F.FramePass(shape, 2, n_maps=2, threads=5, device="cpu")
    assert len(fp._bands.launches) == 5
    _run_and_compare(fp, frames, samples, 2, "saturate")
    for bad, err in ((0, ValueError), (-1, ValueError), (2.0, TypeError), (True, TypeError)):
        with pytest.raises(err, match="threads"):
            F.FramePass(shape, 2, threads=bad, device="cpu")
