"""FAST-9 against OpenCV's cv2.FastFeatureDetector (TYPE_9_16): the same keypoints, positions and responses.

Two oracles besides OpenCV: an independent NumPy form of the definition, and the CUDA plan's kernels run on the CPU
backend (``_path="tiled"``, unchanged by the CPU plan, so they give today's results). The CPU plan (row chunks on
the package's thread pool, see ``relvis_warp.kernels.corners``) must equal both for 1, 2 and 7 threads, bit for bit.
"""

import os

import numpy as np
import pytest
import warp as wp
from conftest import DATA

from relvis_warp import parallel
from relvis_warp.corners import FastDetector, default_capacity, fast
from relvis_warp.errors import RelvisWarning

cv2 = pytest.importorskip("cv2")

WALK = os.path.join(DATA, "phone-walk", "video.mp4")
THRESHOLDS = [10, 20, 40]
SIZES = [(7, 7), (37, 53), (480, 640)]

# OpenCV's offsets16 (dx, dy): the NumPy reference below is an independent oracle of the same definition
CIRCLE = [(0, 3), (1, 3), (2, 2), (3, 1), (3, 0), (3, -1), (2, -2), (1, -3),
          (0, -3), (-1, -3), (-2, -2), (-3, -1), (-3, 0), (-3, 1), (-2, 2), (-1, 3)]


def cv_fast(img, threshold, nonmax):
    """OpenCV's keypoints as (N, 3) float32 (x, y, response), sorted by row then column."""
    det = cv2.FastFeatureDetector_create(threshold, nonmax, cv2.FAST_FEATURE_DETECTOR_TYPE_9_16)
    kps = det.detect(img)
    a = np.array([(k.pt[0], k.pt[1], k.response) for k in kps], np.float32).reshape(-1, 3)
    return a[np.lexsort((a[:, 0], a[:, 1]))]


def ref_scores(img, t):
    """cornerScore of every corner (max over 9-arcs of min d, or of -max d, minus 1), -1 elsewhere (NumPy)."""
    H, W = img.shape
    out = np.full((H, W), -1, np.int32)
    if H < 7 or W < 7:
        return out
    v = img[3:H - 3, 3:W - 3].astype(np.int32)
    d = np.stack([v - img[3 + dy:H - 3 + dy, 3 + dx:W - 3 + dx].astype(np.int32) for dx, dy in CIRCLE])
    dd = np.concatenate([d, d[:8]])
    q0 = np.stack([dd[s:s + 9].min(0) for s in range(16)]).max(0)
    q1 = np.stack([dd[s:s + 9].max(0) for s in range(16)]).min(0)
    s = np.maximum(q0, -q1) - 1
    out[3:H - 3, 3:W - 3] = np.where(s >= t, s, -1)
    return out


def ref_fast(img, t, nonmax):
    s = ref_scores(img, t)
    keep = s >= 0
    if nonmax:
        val = np.maximum(s, 0)
        p = np.pad(val, 1)
        H, W = s.shape
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                if dx or dy:
                    keep &= val > p[1 + dy:1 + dy + H, 1 + dx:1 + dx + W]
    ys, xs = np.nonzero(keep)
    return np.stack([xs, ys, s[ys, xs] if nonmax else np.zeros(len(ys))], 1).astype(np.float32)


def make(kind, shape, rng):
    H, W = shape
    if kind == "smooth_noise":
        return cv2.GaussianBlur(rng.integers(0, 256, (H, W), dtype=np.uint8), (5, 5), 1.2)
    if kind == "checker_noise":
        c = ((np.arange(H)[:, None] // 5 + np.arange(W)[None] // 5) % 2) * 160 + 40
        return np.clip(c + rng.integers(-25, 26, (H, W)), 0, 255).astype(np.uint8)
    if kind == "rectangles":
        img = np.full((H, W), 100, np.uint8)
        for _ in range(max(4, H * W // 600)):
            y0, x0 = rng.integers(0, H), rng.integers(0, W)
            h, w = rng.integers(2, max(3, H // 3)), rng.integers(2, max(3, W // 3))
            img[y0:y0 + h, x0:x0 + w] = rng.integers(0, 256)
        return img
    if kind == "noise":
        return rng.integers(0, 256, (H, W), dtype=np.uint8)
    raise ValueError(kind)


def check(img, t, nonmax, device, **kw):
    got, count = fast(img, t, nonmax, device=device, **kw)
    want = cv_fast(img, t, nonmax)
    assert got.dtype == np.float32 and got.shape == (len(want), 3)
    np.testing.assert_array_equal(got, want)
    assert count == len(want)
    return got


def test_reference_is_opencv(rng):
    # the NumPy oracle itself, on every kind of content and the edge thresholds
    for kind in ("smooth_noise", "checker_noise", "rectangles", "noise"):
        img = make(kind, (41, 67), rng)
        for t in (0, 1, 10, 40, 255):
            for nonmax in (True, False):
                np.testing.assert_array_equal(ref_fast(img, t, nonmax), cv_fast(img, t, nonmax))


@pytest.mark.parametrize("nonmax", [True, False], ids=["nms", "no_nms"])
@pytest.mark.parametrize("threshold", THRESHOLDS)
@pytest.mark.parametrize("shape", SIZES, ids=[f"{h}x{w}" for h, w in SIZES])
@pytest.mark.parametrize("kind", ["smooth_noise", "checker_noise", "rectangles"])
def test_matches_opencv(device, rng, kind, shape, threshold, nonmax):
    check(make(kind, shape, rng), threshold, nonmax, device)


@pytest.mark.parametrize("threshold", [0, 1, 254, 255])
def test_edge_thresholds(device, rng, threshold):
    # t = 0: corners of score 0 exist and never survive suppression (0 > 0 is false)
    for kind in ("noise", "checker_noise"):
        img = make(kind, (60, 70), rng)
        for nonmax in (True, False):
            check(img, threshold, nonmax, device)


@pytest.mark.parametrize("shape", [(1, 1), (3, 3), (6, 40), (40, 6), (7, 8), (8, 7), (9, 33), (33, 9), (2, 200)])
def test_tiny_and_thin(device, rng, shape):
    img = make("noise", shape, rng)
    for t in (0, 10):
        for nonmax in (True, False):
            check(img, t, nonmax, device)


def test_flat_and_ramp_have_no_corners(device):
    flat = np.full((50, 64), 77, np.uint8)
    ramp = np.tile(np.arange(64, dtype=np.uint8) * 3, (50, 1))
    for img in (flat, ramp):
        for t in (0, 20):
            for nonmax in (True, False):
                kps, n = fast(img, t, nonmax, device=device)
                assert n == 0 and kps.shape == (0, 3) and kps.dtype == np.float32
                assert len(cv_fast(img, t, nonmax)) == 0


def test_opposite_polarities(device, rng):
    # a bright and a dark square: corners of both kinds (x > p + t arcs and x < p - t arcs)
    img = np.full((40, 40), 128, np.int32)
    img[8:16, 8:16] = 240
    img[24:32, 24:32] = 15
    for nonmax in (True, False):
        # exact squares: equal neighbouring scores suppress each other (strictly greater), so none is kept
        assert len(check(img.astype(np.uint8), 40, nonmax, device)) == (0 if nonmax else 48)  # 24 per square
    img = (img + rng.integers(-8, 9, img.shape)).astype(np.uint8)  # noise breaks the ties
    kps = check(img, 40, True, device)
    assert (kps[:, 1] < 20).any() and (kps[:, 1] > 20).any()


@pytest.mark.parametrize("plan", ["bands", "tiled"])
def test_both_launch_plans(rng, plan):
    # the CUDA plan (per-pixel score, block-per-row counts, block scan, block-per-row write) also runs on the CPU
    # backend (one lane per block), so the kernels CUDA uses are checked here on every machine
    for shape in [(7, 7), (37, 53), (120, 250)]:
        img = make("checker_noise", shape, rng)
        for t in THRESHOLDS + [0]:
            for nonmax in (True, False):
                det = FastDetector(shape, t, nonmax, device="cpu", _path=plan)
                det.detect(img)
                kps, found = det.to_numpy()
                np.testing.assert_array_equal(kps, cv_fast(img, t, nonmax))
                assert found == len(kps)


@pytest.mark.skipif(not os.path.exists(WALK), reason="no ../shared/data")
def test_phone_walk(device):
    cap = cv2.VideoCapture(WALK)
    frames = []
    while len(frames) < 4:
        ok, f = cap.read()
        assert ok
        frames.append(f)
    cap.release()
    for bgr in frames:
        gray = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
        for t in THRESHOLDS:
            for nonmax in (True, False):
                got = check(gray, t, nonmax, device)
                assert len(got) > 0
    # colour frames go through the same BGR -> gray conversion as cv2's detect
    for t in THRESHOLDS:
        np.testing.assert_array_equal(fast(frames[0], t, True, device=device)[0], cv_fast(frames[0], t, True))


def test_bgr_conversion_is_cvtcolor(device):
    # every one of the 2**24 BGR colours, and a BGRA frame: the gray image equals cv2.cvtColor's
    v = np.arange(1 << 24, dtype=np.uint32)
    bgr = np.stack([(v >> 16) & 255, (v >> 8) & 255, v & 255], -1).astype(np.uint8).reshape(4096, 4096, 3)
    det = FastDetector(bgr.shape, 20, device=device)
    det.detect(bgr)
    np.testing.assert_array_equal(det._gray.numpy().reshape(4096, 4096), cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY))
    rng = np.random.default_rng(0)
    bgra = rng.integers(0, 256, (97, 131, 4), dtype=np.uint8)
    bgra[..., :3] = cv2.GaussianBlur(bgra[..., :3], (5, 5), 1.0)
    for t in THRESHOLDS:
        for img in (bgra, np.ascontiguousarray(bgra[..., :3])):
            for nonmax in (True, False):
                np.testing.assert_array_equal(fast(img, t, nonmax, device=device)[0], cv_fast(img, t, nonmax))


def test_channel_axis_and_layouts(device, rng):
    img = make("smooth_noise", (64, 80), rng)
    want = cv_fast(img, 20, True)
    np.testing.assert_array_equal(fast(img[..., None], 20, device=device)[0], want)  # (H, W, 1)
    big = make("smooth_noise", (64, 160), rng)
    view = big[:, ::2]  # not contiguous: copied once
    np.testing.assert_array_equal(fast(view, 20, device=device)[0], cv_fast(np.ascontiguousarray(view), 20, True))


def test_warp_array_in_warp_array_out(device, rng):
    img = make("checker_noise", (90, 110), rng)
    want = cv_fast(img, 20, True)
    a = wp.array(img, dtype=wp.uint8, device=device)
    kps, n = fast(a, 20)
    assert isinstance(kps, wp.array) and str(kps.device) == str(a.device) and kps.shape == (n, 3)
    np.testing.assert_array_equal(kps.numpy(), want)
    flat = wp.array(np.full((20, 20), 3, np.uint8), dtype=wp.uint8, device=device)
    kps, n = fast(flat, 20)
    assert n == 0 and kps.shape[0] == 0


def test_detector_equals_fast(device, rng):
    shape = (72, 96)
    for nonmax in (True, False):
        det = FastDetector(shape, 20, nonmax, device=device)
        frames = [make("checker_noise", shape, rng), make("rectangles", shape, rng), np.full(shape, 9, np.uint8),
                  make("smooth_noise", shape, rng)]
        for img in frames:  # one detector, reused: nothing of an earlier frame may leak into a later one
            kps_dev, count = det.detect(wp.array(img, dtype=wp.uint8, device=device))
            assert kps_dev.shape == (det.capacity, 3) and count.shape == (1,) and count.dtype == wp.int32
            kps, found = det.to_numpy()
            ref, n = fast(img, 20, nonmax, device=device)
            np.testing.assert_array_equal(kps, ref)
            np.testing.assert_array_equal(kps, cv_fast(img, 20, nonmax))
            assert found == n == int(count.numpy()[0]) == int(det.found.numpy()[0])
            det.detect(img)  # host frames work too
            np.testing.assert_array_equal(det.to_numpy()[0], ref)


def test_corner_map_and_full_scores(device, rng):
    img = make("checker_noise", (64, 64), rng)
    ref = ref_scores(img, 10)
    det = FastDetector(img.shape, 10, False, device=device, opencv_scores=False)
    det.detect(img)
    np.testing.assert_array_equal(det.corners.numpy().astype(np.int32) - 1, np.maximum(ref, -1))
    kps, _ = det.to_numpy()
    xs, ys = kps[:, 0].astype(int), kps[:, 1].astype(int)
    np.testing.assert_array_equal(kps[:, 2], ref[ys, xs])  # the corner score, where OpenCV reports 0
    np.testing.assert_array_equal(kps[:, :2], cv_fast(img, 10, False)[:, :2])
    nms, _ = fast(img, 10, True, device=device)
    assert set(map(tuple, nms.tolist())) <= set(map(tuple, kps.tolist()))  # suppression keeps a subset


def test_capacity_overflow(device, rng):
    img = make("checker_noise", (80, 90), rng)
    want = cv_fast(img, 10, False)
    k = len(want) // 3
    with pytest.warns(RelvisWarning, match="max_keypoints"):
        kps, n = fast(img, 10, False, max_keypoints=k, device=device)
    assert n == len(want)
    np.testing.assert_array_equal(kps, want[:k])  # the first k in row-major order
    det = FastDetector(img.shape, 10, False, max_keypoints=k, device=device)
    det.detect(img)
    assert int(det.count.numpy()[0]) == k and int(det.found.numpy()[0]) == len(want)
    with pytest.warns(RelvisWarning):
        kps2, found = det.to_numpy()
    np.testing.assert_array_equal(kps2, want[:k])
    assert found == len(want)
    # exactly full is no overflow
    kps, n = fast(img, 10, False, max_keypoints=len(want), device=device)
    assert n == len(kps) == len(want)


def test_default_capacity_cannot_overflow(device):
    assert default_capacity((480, 640), True) == 237 * 317
    assert default_capacity((480, 640), False) == 474 * 634
    assert default_capacity((5, 5), True) == 1
    # dense corners: isolated one-pixel dots every 4 pixels (each dot a corner), and noise at threshold 0
    dots = np.zeros((40, 50), np.uint8)
    dots[::4, ::4] = 200
    noise = np.random.default_rng(0).integers(0, 256, (40, 50), dtype=np.uint8)
    for img, t in ((dots, 10), (noise, 0)):
        for nonmax in (True, False):
            kps, n = fast(img, t, nonmax, device=device)
            np.testing.assert_array_equal(kps, cv_fast(img, t, nonmax))
            assert 0 < n <= default_capacity(img.shape, nonmax)


def test_bad_input(device):
    img = np.zeros((20, 20), np.uint8)
    with pytest.raises(TypeError, match="image"):
        fast(img.astype(np.float32), device=device)
    with pytest.raises(TypeError, match="image"):
        fast(img.astype(np.uint16), device=device)
    with pytest.raises(ValueError, match="image"):
        fast(np.zeros((20, 20, 2), np.uint8), device=device)
    with pytest.raises(ValueError, match="image"):
        fast(np.zeros((2, 20, 20, 1), np.uint8), device=device)
    with pytest.raises(ValueError, match="image"):
        fast(np.zeros((0, 20), np.uint8), device=device)
    for t in (-1, 256, 1000):
        with pytest.raises(ValueError, match="threshold"):
            fast(img, t, device=device)
    for t in (2.5, True, "20", None):
        with pytest.raises(TypeError, match="threshold"):
            fast(img, t, device=device)
    with pytest.raises(TypeError, match="nonmax"):
        fast(img, 20, "yes", device=device)
    with pytest.raises(ValueError, match="max_keypoints"):
        fast(img, max_keypoints=0, device=device)
    with pytest.raises(TypeError, match="max_keypoints"):
        fast(img, max_keypoints=1.5, device=device)
    with pytest.raises(ValueError, match="shape"):
        FastDetector((20, 20, 2), device=device)
    with pytest.raises(ValueError, match="shape"):
        FastDetector((20,), device=device)
    det = FastDetector((20, 20), device=device)
    with pytest.raises(ValueError, match="frame"):
        det.detect(np.zeros((20, 21), np.uint8))
    with pytest.raises(ValueError, match="frame"):
        det.detect(np.zeros((20, 20, 3), np.uint8))
    with pytest.raises(TypeError, match="frame"):
        det.detect(np.zeros((20, 20), np.float64))


# -- the CPU plan: row chunks on the thread pool ------------------------------------------------------------------

THREADS = [1, 2, 7]  # 7 threads (28 chunks of rows) divide none of the interior row counts below


@pytest.fixture(params=THREADS, ids=[f"threads{n}" for n in THREADS])
def fast_threads(request):
    """The package's CPU thread count for the test (FastDetector reads it when made), restored afterwards."""
    old = parallel.cpu_threads()
    parallel.set_cpu_threads(request.param)
    yield request.param
    parallel.set_cpu_threads(old)


def tiled(img, t, nonmax, **kw):
    """Keypoints, found count and corner map of the CUDA plan's kernels on the CPU (today's results)."""
    det = FastDetector(img.shape, t, nonmax, device="cpu", _path="tiled", **kw)
    det.detect(img)
    kps, found = det.to_numpy()
    return kps, found, det.corners.numpy()


def check_bands(det, img, t, nonmax, frame=None):
    """``det`` (the CPU plan) on ``img`` (or ``frame``, the same pixels in another container) equals OpenCV and the
    tiled plan: keypoints, counts and the corner map."""
    det.detect(img if frame is None else frame)
    kps, found = det.to_numpy()
    want = cv_fast(img, t, nonmax)
    np.testing.assert_array_equal(kps, want)
    ref_kps, ref_found, ref_code = tiled(img, t, nonmax)
    np.testing.assert_array_equal(kps, ref_kps)
    assert found == ref_found == len(want)
    np.testing.assert_array_equal(det.corners.numpy(), ref_code)
    return kps


@pytest.mark.requires_cpu
def test_bands_smoke(fast_threads):
    det = FastDetector((64, 90), 20, device="cpu")
    assert det._path == "bands" and det.threads == fast_threads
    kps, count = det.detect(np.zeros((64, 90), np.uint8))
    assert kps.shape == (det.capacity, 3) and count.shape == (1,) and det.counts() == (0, 0)
    assert FastDetector((64, 90), device="cpu", threads=3).threads == 3  # the keyword wins over the setting
    parallel.set_cpu_threads(fast_threads % 7 + 1)
    assert det.threads == fast_threads  # read when the detector was made


@pytest.mark.requires_cpu
@pytest.mark.parametrize("shape", [(37, 53), (61, 67), (98, 131), (128, 200), (203, 333)],
                         ids=lambda s: f"{s[0]}x{s[1]}")
@pytest.mark.parametrize("kind", ["smooth_noise", "checker_noise", "rectangles", "noise"])
def test_bands_match_opencv_and_tiled(fast_threads, rng, kind, shape):
    # widths that are no multiple of 8 (the last word of a row overlaps the one before), row counts no thread
    # count divides (chunk borders everywhere), both polarities, suppression across chunk borders
    img = make(kind, shape, rng)
    for t in (0, 10, 20, 40):
        for nonmax in (True, False):
            check_bands(FastDetector(shape, t, nonmax, device="cpu"), img, t, nonmax)


@pytest.mark.requires_cpu
@pytest.mark.parametrize("shape", [(1, 1), (2, 200), (6, 6), (6, 40), (40, 6), (7, 7), (7, 8), (8, 7), (7, 13),
                                   (13, 7), (9, 13), (13, 14), (14, 15), (8, 22), (21, 21), (10, 70), (70, 10)],
                         ids=lambda s: f"{s[0]}x{s[1]}")
def test_bands_tiny_and_thin(fast_threads, rng, shape):
    # below 7 x 7 nothing is tested (all zero); rows shorter than a word (W - 6 < 8) load byte by byte
    for kind in ("noise", "checker_noise"):
        img = make(kind, shape, rng)
        for t in (0, 10):
            for nonmax in (True, False):
                det = FastDetector(shape, t, nonmax, device="cpu")
                kps = check_bands(det, img, t, nonmax)
                if min(shape) < 7:
                    assert len(kps) == 0 and not det.corners.numpy().any()


@pytest.mark.requires_cpu
def test_bands_flat_after_texture(fast_threads, rng):
    # one detector, reused: a flat frame after a textured one leaves no corner of it in the map or the keypoints
    shape = (150, 203)
    det = FastDetector(shape, 10, True, device="cpu")
    tex = make("checker_noise", shape, rng)
    for img in (tex, np.full(shape, 200, np.uint8), np.zeros(shape, np.uint8), np.full(shape, 255, np.uint8), tex):
        kps = check_bands(det, img, 10, True)
        if img is not tex:
            assert len(kps) == 0 and not det.corners.numpy().any()


@pytest.mark.requires_cpu
def test_bands_all_corners(fast_threads):
    # dense corners: dots every 4 pixels (every dot a corner; closer, none) and noise at t = 0 (most pixels
    # corners): all of them, in order, with and without suppression
    noise = np.random.default_rng(5).integers(0, 256, (71, 93), dtype=np.uint8)
    for step in (2, 3, 4):
        dots = np.zeros((71, 93), np.uint8)
        dots[::step, ::step] = 250
        for nonmax in (True, False):
            kps = check_bands(FastDetector(dots.shape, 10, nonmax, device="cpu"), dots, 10, nonmax)
            assert len(kps) > 0 or step < 4  # (closer dots put others on a dot's circle: no corner)
    for t in (0, 1):
        for nonmax in (True, False):
            kps = check_bands(FastDetector(noise.shape, t, nonmax, device="cpu"), noise, t, nonmax)
            if not nonmax:
                assert len(kps) > 0.3 * 65 * 87


@pytest.mark.requires_cpu
@pytest.mark.parametrize("channels", [3, 4])
def test_bands_colour(fast_threads, rng, channels):
    img = rng.integers(0, 256, (97, 131, channels), dtype=np.uint8)
    img[..., :3] = cv2.GaussianBlur(img[..., :3], (5, 5), 1.0)
    det = FastDetector(img.shape, 20, True, device="cpu")
    det.detect(img)
    np.testing.assert_array_equal(det._gray.numpy().reshape(97, 131), cv2.cvtColor(img[..., :3], cv2.COLOR_BGR2GRAY))
    for t in (10, 20):
        for nonmax in (True, False):
            det = FastDetector(img.shape, t, nonmax, device="cpu")
            det.detect(wp.array(img, dtype=wp.uint8, device="cpu"))
            np.testing.assert_array_equal(det.to_numpy()[0], cv_fast(img, t, nonmax))
            np.testing.assert_array_equal(fast(img, t, nonmax, device="cpu")[0], cv_fast(img, t, nonmax))


@pytest.mark.requires_cpu
def test_bands_capacity_overflow(fast_threads, rng):
    img = make("checker_noise", (83, 101), rng)
    for nonmax in (True, False):
        want = cv_fast(img, 10, nonmax)
        for k in (1, len(want) // 3, len(want) - 1, len(want)):  # cut inside a row, inside a chunk, at the end
            det = FastDetector(img.shape, 10, nonmax, max_keypoints=k, device="cpu")
            det.detect(img)
            assert det.counts() == (k, len(want))
            if k < len(want):
                with pytest.warns(RelvisWarning, match="max_keypoints"):
                    kps, found = det.to_numpy()
            else:
                kps, found = det.to_numpy()
            np.testing.assert_array_equal(kps, want[:k])  # the first k in row-major order
            assert found == len(want)


@pytest.mark.requires_cpu
def test_bands_frames_and_buffers(fast_threads, rng):
    # the recorded launches follow the frame buffer: new arrays, the same array rewritten in place, and many frames
    # in a row (the chunk claims count on across frames)
    shape = (77, 85)
    frames = [make(kind, shape, rng) for kind in ("smooth_noise", "checker_noise", "rectangles")]
    det = FastDetector(shape, 20, True, device="cpu")
    buf = wp.zeros(shape, dtype=wp.uint8, device="cpu")
    for i in range(12):
        img = frames[i % 3]
        if i % 2:
            buf.assign(img)
            check_bands(det, img, 20, True, frame=buf)
        else:
            check_bands(det, img, 20, True)


@pytest.mark.requires_cpu
def test_bands_recover_after_interrupted_detect(rng):
    # a detect that stopped part-way (an exception between launches) leaves the chunk claims, the corner map and the
    # bit masks mid-frame: the next detect starts from a clean state
    img = make("checker_noise", (64, 64), rng)
    det = FastDetector(img.shape, 10, True, device="cpu", threads=2)
    det.detect(make("noise", (64, 64), rng))
    det._sync.assign(np.array([12345, 0], np.int64))
    det._code.fill_(7)
    det._bits.fill_(0xFF)
    det._pending = True
    check_bands(det, img, 10, True)


@pytest.mark.requires_cpu
def test_bands_thread_counts_agree(rng):
    # the same frame through 1 to 8 threads: every output identical, byte for byte
    img = make("smooth_noise", (211, 157), rng)
    ref = None
    for n in range(1, 9):
        det = FastDetector(img.shape, 15, True, device="cpu", threads=n, opencv_scores=False)
        det.detect(img)
        out = (det.to_numpy()[0], det.corners.numpy(), det.counts())
        if ref is None:
            ref = out
        np.testing.assert_array_equal(out[0], ref[0])
        np.testing.assert_array_equal(out[1], ref[1])
        assert out[2] == ref[2]


@pytest.mark.requires_cpu
@pytest.mark.skipif(not os.path.exists(WALK), reason="no ../shared/data")
def test_bands_phone_walk(fast_threads):
    cap = cv2.VideoCapture(WALK)
    frames = []
    for _ in range(2):
        ok, f = cap.read()
        assert ok
        frames.append(f)
    cap.release()
    gray = cv2.cvtColor(frames[0], cv2.COLOR_BGR2GRAY)
    for t in (10, 20):
        for nonmax in (True, False):
            assert len(check_bands(FastDetector(gray.shape, t, nonmax, device="cpu"), gray, t, nonmax)) > 0
    det = FastDetector(frames[1].shape, 20, True, device="cpu")  # colour, as FrameStream gives it
    det.detect(frames[1])
    np.testing.assert_array_equal(det.to_numpy()[0], cv_fast(frames[1], 20, True))


def test_bands_bad_arguments():
    for n in (0, -1):
        with pytest.raises(ValueError, match="threads"):
            FastDetector((20, 20), device="cpu", threads=n)
    for n in (1.5, True, "2"):
        with pytest.raises(TypeError, match="threads"):
            FastDetector((20, 20), device="cpu", threads=n)
    with pytest.raises(ValueError, match="_path"):
        FastDetector((20, 20), device="cpu", _path="rows")
    if wp.is_cuda_available():
        with pytest.raises(ValueError, match="_path"):
            FastDetector((20, 20), device="cuda:0", _path="bands")
