"""The per-frame device stage (relvis_warp.stream.FrameStream): columns against NumPy/OpenCV references, the
batch protocol, snapshots, input kinds, and (CUDA) graph replay over hundreds of frames at 720p and 1080p."""

import cv2
import numpy as np
import pytest
import warp as wp

from relvis_warp import frames as F
from relvis_warp.stream import FrameStream, channel_names


def reference(frames, samples, k, fast_threshold=None, display="saturate"):
    """Per-frame columns from NumPy (N_k, histograms, peaks, green counts), the tested Eq. 55 and Eq. 56 functions
    (lambda, tables) and OpenCV's FAST: what the stage must reproduce frame by frame."""
    T, H, W, C = frames.shape
    out = {key: [] for key in ("peak", "peak_height", "n_peak", "n_peak_height", "map_peak", "lam", "green",
                               "fast_count", "fast_count_nk")}
    m = samples.shape[1] if samples is not None else 0
    prev_lam = None
    det = cv2.FastFeatureDetector_create(fast_threshold or 1, True)

    def peaks(h):  # (..., 256) -> lowest bin of the largest count, and the count
        return h.argmax(-1), h.max(-1)

    for t in range(T):
        lo = max(0, t - k + 1)
        win = frames[lo : t + 1].astype(np.int64)
        N = np.abs(np.diff(win, axis=0)).sum(0) if len(win) > 1 else np.zeros((H, W, C), np.int64)
        view = np.minimum(N, 255) if display == "saturate" else \
            np.floor(N / max(k - 1, 1) + 0.5).astype(np.int64)
        hist = np.stack([np.bincount(frames[t][..., c].ravel(), minlength=256) for c in range(C)])
        hist_n = np.stack([np.bincount(view[..., c].ravel().astype(np.int64), minlength=256) for c in range(C)])
        for name, h in (("peak", hist), ("n_peak", hist_n)):
            p, v = peaks(h)
            out[name].append(p)
            out[name + "_height"].append(v)
        if m:
            if t == 0:
                lam = np.full(m, 1.0)  # a stream's first frame has no s[n-1]: lambda = scale (delta 128: 1)
            else:
                lam = F.sensor_intensity(samples[t - 1], samples[t], previous=prev_lam, device="cpu")
            prev_lam = np.where(np.isfinite(lam), lam, prev_lam if prev_lam is not None else np.nan)
            maps = F.sensor_map(frames[t], lam, device="cpu")
            mh = np.stack([[np.bincount(maps[a][..., c].ravel(), minlength=256) for c in range(C)]
                           for a in range(m)])
            out["map_peak"].append(peaks(mh)[0])
            out["lam"].append(lam)
            if C >= 3:
                b, g, r = (maps[..., i].astype(np.int64) for i in range(3))
                out["green"].append(((g > b) & (g > r)).sum(axis=(1, 2)))
            else:
                out["green"].append(np.zeros(m, np.int64))
        if fast_threshold is not None:
            out["fast_count"].append(len(det.detect(frames[t])))
            out["fast_count_nk"].append(len(det.detect(view.astype(np.uint8))))
    return {key: np.array(v) for key, v in out.items() if v}


def check(cols, ref, rows):
    for key, v in ref.items():
        np.testing.assert_array_equal(cols[key], v[rows], err_msg=key)


@pytest.mark.parametrize("shape,k,m,fast", [((37, 29, 3), 3, 4, 20), ((24, 40, 1), 2, 1, None),
                                             ((19, 23, 4), 1, 0, 10)])
def test_columns_equal_the_reference(device, rng, shape, k, m, fast):
    T = 11
    base = rng.integers(0, 256, size=shape, dtype=np.uint8)
    # smooth content plus noise, so FAST finds some corners and the histograms have clear peaks
    frames = np.stack([np.clip(base.astype(int) + rng.integers(-30, 31, size=shape), 0, 255).astype(np.uint8)
                       for _ in range(T)])
    samples = rng.normal(size=(T, m)) + 3.0 if m else None
    st = FrameStream(shape, k, n_maps=m, fast_threshold=fast, batch=4, view=True, device=device)
    ref = reference(frames, samples, k, fast)
    got = []
    for t in range(T):
        st.step(frames[t], samples[t] if m else None)
        if st.pending == st.batch:
            got.append(st.flush())
    got.append(st.flush())
    for b in got:
        cols = b.result()
        rows = slice(b.first, b.first + b.n)
        check(cols, ref, rows)
        np.testing.assert_array_equal(cols["frame"], np.arange(b.first, b.first + b.n))
        np.testing.assert_array_equal(cols["k"], np.minimum(np.arange(b.first, b.first + b.n) + 1, k))
        if m:
            np.testing.assert_array_equal(cols["green_ratio"], ref["green"][rows] / (shape[0] * shape[1]))
    assert st.frames == T and st.pending == 0


def test_snapshot_first_frames_and_view(device, rng):
    shape, k = (30, 21, 3), 2
    frames = rng.integers(0, 256, size=(5,) + shape, dtype=np.uint8)
    st = FrameStream(shape, k, n_maps=2, batch=8, keep_first=3, view=True, device=device)
    assert st.snapshot_arrays() is None and st.first_frames() is None
    with pytest.raises(RuntimeError, match="no frame"):
        st.snapshot()
    s = np.array([[1.0, 2.0], [1.5, 1.0], [2.0, 4.0], [1.0, 1.0], [3.0, 2.0]])
    for t in range(4):
        st.step(frames[t], s[t])
    st.snapshot()
    st.step(frames[4], s[4])  # the snapshot keeps frame 3, not the newest
    snap = st.snapshot_arrays()
    np.testing.assert_array_equal(snap["frame"], frames[3])
    N = np.abs(frames[3].astype(int) - frames[2].astype(int))
    np.testing.assert_array_equal(snap["N"], np.minimum(N, 255))
    lam = F.sensor_intensity(s[2], s[3], device="cpu")
    np.testing.assert_allclose(snap["lam"], lam, rtol=1e-12)
    np.testing.assert_array_equal(snap["maps"], F.sensor_map(frames[3], lam, device="cpu"))
    assert snap["index"] == 3 and snap["channels"] == ("b", "g", "r")
    first = st.first_frames()
    assert first.shape == (3,) + shape
    np.testing.assert_array_equal(first.numpy(), frames[:3])


def test_device_inputs_and_flush_lag(device, rng):
    """Device frames (a ring that recurs and fresh arrays), host frames and two batches in flight at once."""
    shape = (16, 24, 3)
    T = 20
    frames = rng.integers(0, 256, size=(T,) + shape, dtype=np.uint8)
    ring = [wp.array(frames[i], dtype=wp.uint8, device=device) for i in range(3)]
    st = FrameStream(shape, 3, batch=5, fast_threshold=15, device=device)
    handles = []
    for t in range(T):
        if t < 9:  # a recurring ring of three device buffers, rewritten between steps
            buf = ring[t % 3]
            if t >= 3:
                wp.copy(buf, wp.array(frames[t], dtype=wp.uint8, device=device))
            st.step(buf)
        elif t < 14:
            st.step(wp.array(frames[t], dtype=wp.uint8, device=device))  # fresh device arrays
        else:
            st.step(frames[t])  # host frames
        if st.pending == st.batch:
            handles.append(st.flush())
    ref = reference(frames, None, 3, 15)
    for b in handles:  # read only now: every bank was read back before its reuse
        check(b.result(), ref, slice(b.first, b.first + b.n))


def test_errors(device, rng):
    st = FrameStream((8, 9, 3), 2, n_maps=2, batch=2, device=device)
    f = rng.integers(0, 256, size=(8, 9, 3), dtype=np.uint8)
    with pytest.raises(ValueError, match="samples: 2 map axes"):
        st.step(f)
    with pytest.raises(ValueError, match="expected 2 values"):
        st.step(f, [1.0])
    with pytest.raises(ValueError, match="does not match"):
        st.step(np.zeros((8, 10, 3), np.uint8), [1.0, 2.0])
    with pytest.raises(TypeError):
        st.step(f.astype(np.float32), [1.0, 2.0])
    st.step(f, [1.0, 2.0])
    st.step(f, [1.0, 2.0])
    with pytest.raises(RuntimeError, match="flush"):
        st.step(f, [1.0, 2.0])
    assert st.read()["frame"].tolist() == [0, 1]
    with pytest.raises(ValueError, match="shape"):
        FrameStream((8, 9, 2), device=device)
    with pytest.raises(ValueError, match="batch"):
        FrameStream((8, 9, 3), batch=0, device=device)
    with pytest.raises(ValueError, match="order"):
        FrameStream((8, 9, 3), order="bgra", device=device)


def test_channel_names():
    assert channel_names("bgr", 3) == ("b", "g", "r")
    assert channel_names("rgb", 3) == ("r", "g", "b")
    assert channel_names("bgr", 1) == ("gray",)
    assert channel_names("rgba", 4) == ("r", "g", "b", "a")
    assert channel_names("bgr", 4) == ("b", "g", "r", "a")
    with pytest.raises(ValueError):
        channel_names("rgba", 3)


@pytest.mark.cuda
@pytest.mark.slow
@pytest.mark.parametrize("res", [(720, 1280), (1080, 1920)])
def test_graph_replay_hundreds_of_frames(res):
    """The step as a replayed CUDA graph equals the same stage with plain launches, frame for frame, at 720p and
    1080p over hundreds of frames (the sizes at which a graph replay of the fused pass once faulted)."""
    if not wp.is_cuda_available():
        pytest.skip("needs a CUDA device")
    h, w = res
    shape = (h, w, 3)
    T = 300 if h == 720 else 200
    rng = np.random.default_rng(h)
    base = [rng.integers(0, 256, size=shape, dtype=np.uint8) for _ in range(4)]
    dev = [wp.array(b, dtype=wp.uint8, device="cuda:0") for b in base]
    samples = rng.normal(size=(T, 7)) + 2.0
    a = FrameStream(shape, 4, n_maps=7, fast_threshold=20, batch=32, view=True, device="cuda:0", graph=True)
    b = FrameStream(shape, 4, n_maps=7, fast_threshold=20, batch=32, view=True, device="cuda:0", graph=False)
    for t in range(T):
        x = dev[t % 4] if t % 5 else base[t % 4]  # device ring buffers and host frames, mixed
        a.step(x, samples[t])
        b.step(x, samples[t])
        if a.pending == a.batch or t == T - 1:
            ca, cb = a.read(), b.read()
            for key in cb:
                np.testing.assert_array_equal(ca[key], cb[key], err_msg=f"{key} at frame {t}")
    assert a.graphs and len(a._graph_for) >= 2
    np.testing.assert_array_equal(a.pass_.N.numpy(), b.pass_.N.numpy())
