"""Feature detectors, density maps and the feature density of superimposed frames (Fig. 16-18)."""

import json
import os

import numpy as np
import pytest
from conftest import DATA

from relvis_warp import features as FT
from relvis_warp.errors import InputError
from relvis_warp.io.synthetic import SyntheticScene

cv2 = pytest.importorskip("cv2")
WALK = os.path.join(DATA, "phone-walk", "video.mp4")


def blocks(h=96, w=128, cell=32, size=16):
    """Bright squares on a dark ground: their corners are the L-corners every detector finds."""
    img = np.full((h, w), 30, np.uint8)
    for y in range(8, h - size, cell):
        for x in range(8, w - size, cell):
            img[y:y + size, x:x + size] = 230
    return cv2.GaussianBlur(img, (5, 5), 1.0)  # soft edges: on a perfect step FAST's scores tie and NMS drops them


@pytest.fixture(scope="module")
def road():
    s = SyntheticScene(320, 180, n_frames=6, device="cpu")
    frames = np.stack([s.frame(i) for i in range(6)])
    s.close()
    return frames


def test_make_detector_records_parameters():
    for name in FT.available_detectors():
        d = FT.make_detector(name)
        assert d.name == name and d.params == FT.DEFAULT_PARAMS[name] and d.where.startswith("cv2.")
        json.dumps(d.params)
    d = FT.make_detector("FAST", threshold=25, type="TYPE_7_12")
    assert d.params["threshold"] == 25 and d.params["type"] == "TYPE_7_12"
    assert FT.DEFAULT_PARAMS["fast"]["threshold"] == 10  # the defaults are not changed by an override
    assert FT.DEFAULT_PARAMS["orb"]["nfeatures"] == 100_000  # no cap that would clip the density
    with pytest.raises(InputError, match="unknown parameter"):
        FT.make_detector("fast", thresh=3)
    with pytest.raises(InputError):
        FT.make_detector("surf")
    with pytest.raises(InputError):
        FT.make_detector("fast", type="TYPE_3_4")
    assert set(FT.available_detectors()) >= {"fast", "orb", "sift"}


def test_brisk_location():
    """BRISK: OpenCV 4.x main module, OpenCV 5 contrib (xfeatures2d) only; either works, or a clear error."""
    if "brisk" in FT.available_detectors():
        d = FT.make_detector("brisk")
        assert d.where in ("cv2.BRISK_create", "cv2.BRISK.create", "cv2.xfeatures2d.BRISK_create")
        assert FT.detect(blocks(), d).shape[1] == 5
    else:
        assert not hasattr(cv2, "BRISK_create") and not hasattr(getattr(cv2, "xfeatures2d", None), "BRISK_create")
        with pytest.raises(FT.DetectorUnavailable, match="xfeatures2d"):
            FT.make_detector("brisk")


def test_detect(rng):
    g = blocks()
    kp = FT.detect(g, "fast")
    assert kp.dtype == np.float32 and kp.ndim == 2 and kp.shape[1] == len(FT.KEYPOINT_COLUMNS) == 5
    assert len(kp) > 0 and np.all((kp[:, 0] >= 0) & (kp[:, 0] < 128) & (kp[:, 1] >= 0) & (kp[:, 1] < 96))
    # the corners of the squares are found (within a pixel or two)
    corner = np.array([8.0, 8.0])
    assert np.min(np.linalg.norm(kp[:, :2] - corner, axis=1)) <= 1.5
    # grey, BGR, BGRA and (H, W, 1) give the same keypoints; so does a device array
    bgr = np.repeat(g[..., None], 3, axis=2)
    bgra = np.concatenate([bgr, np.full_like(g[..., None], 255)], axis=2)
    for img in (bgr, bgra, g[..., None]):
        assert np.array_equal(FT.detect(img, "fast"), kp)
    wp = pytest.importorskip("warp")
    assert np.array_equal(FT.detect(wp.array(bgr, dtype=wp.uint8, device="cpu"), "fast"), kp)
    # every available detector, through a Detector or a raw cv2 object
    for name in FT.available_detectors():
        assert FT.detect(bgr, FT.make_detector(name)).shape[1] == 5
    assert np.array_equal(FT.detect(g, cv2.FastFeatureDetector_create()), kp)
    # no features in a flat image
    assert FT.detect(np.zeros((40, 50), np.uint8), "fast").shape == (0, 5)
    with pytest.raises(InputError):
        FT.detect(g.astype(np.float32), "fast")
    with pytest.raises(InputError):
        FT.detect(np.zeros((4, 4, 2), np.uint8), "fast")
    with pytest.raises(InputError):
        FT.detect(g, 42)


def test_density_map():
    kp = np.array([[0, 0], [31.4, 0], [31.6, 0], [40, 50], [127, 95], [-1, 5], [np.nan, 3], [128, 0]], float)
    m = FT.density_map(kp, (96, 128), cell=32)
    assert m.shape == (3, 4) and m.dtype == np.int64
    # x = 31.6 rounds to column 32: the next cell; the last three points are outside the image or not finite
    assert m[0, 0] == 2 and m[0, 1] == 1 and m[1, 1] == 1 and m[2, 3] == 1 and m.sum() == 5
    assert FT.density_map(np.zeros((0, 5)), (10, 10), cell=4).shape == (3, 3)
    assert FT.density_map(FT.detect(blocks(), "fast"), (96, 128, 3)).sum() == len(FT.detect(blocks()))
    for bad in (0, 2.5, True):
        with pytest.raises(InputError):
            FT.density_map(kp, (96, 128), cell=bad)
    with pytest.raises(InputError):
        FT.density_map(np.zeros((3, 1)), (96, 128))


def test_density_map_follows_the_caller(device):
    """NumPy in, NumPy out; wp.array in, wp.array out on its device; out= is written in place."""
    import warp as wp

    kp = FT.detect(blocks(), "fast")
    ref = FT.density_map(kp, (96, 128), cell=16)
    got = FT.density_map(wp.array(kp, dtype=wp.float32, device=device), (96, 128), cell=16)
    assert isinstance(got, wp.array) and str(got.device) == device and got.dtype == wp.int64
    assert np.array_equal(got.numpy(), ref)
    buf = np.zeros((6, 8), np.int64)
    assert FT.density_map(kp, (96, 128), cell=16, out=buf) is buf and np.array_equal(buf, ref)
    wbuf = wp.zeros((6, 8), dtype=wp.int64, device=device)
    assert FT.density_map(wp.array(kp, dtype=wp.float32, device=device), (96, 128), 16, out=wbuf) is wbuf
    assert np.array_equal(wbuf.numpy(), ref)
    with pytest.raises(ValueError):
        FT.density_map(kp, (96, 128), cell=16, out=np.zeros((6, 7), np.int64))
    with pytest.raises(TypeError):
        FT.density_map(kp, (96, 128), cell=16, out=np.zeros((6, 8), np.int32))


def test_feature_density_synthetic(road, monkeypatch):
    calls = []
    real = FT.to_gray

    def counting(image):
        calls.append(image.shape)
        return real(image)

    monkeypatch.setattr(FT, "to_gray", counting)
    r = FT.feature_density(road, ks=(1, 2, 3))
    names = FT.available_detectors()
    assert r.detectors == names and r.ks == (1, 2, 3) and r.views == (2, 3, 4, 5)
    assert r.counts.shape == (len(names), 3, 4) and r.counts.dtype == np.int64 and (r.counts >= 0).all()
    # one grey conversion (the only host copy) per view, shared by every detector
    assert len(calls) == 3 * 4
    assert r.params == {n: FT.DEFAULT_PARAMS[n] for n in names} and r.display_mode == "saturate"
    assert r.shape == (180, 320, 3) and r.opencv == cv2.__version__
    if "brisk" not in names:
        assert "brisk" in r.unavailable
    d = r.to_dict()
    json.dumps(d)
    assert len(d["table"]) == len(names) * 3 and d["table"][0]["ratio_to_k1"] == 1.0
    # k = 1 counts the frames themselves
    fast = FT.make_detector("fast")
    assert r.counts[names.index("fast"), 0].tolist() == [len(fast.detect(road[e])) for e in r.views]
    # k >= 2 counts the displayed N_k of the k frames ending at each view
    from relvis_warp import frames as F

    v = F.display(F.superimpose(road[1:4], 3), 3, "saturate")
    assert r.counts[names.index("fast"), 2, 1] == len(fast.detect(v))
    # a device stack and a list of frames give the same counts; "mean" is offered
    wp = pytest.importorskip("warp")
    monkeypatch.setattr(FT, "to_gray", real)
    r2 = FT.feature_density(wp.array(road, dtype=wp.uint8, device="cpu"), ks=(1, 2, 3), detectors=["fast"])
    assert r2.counts[0].tolist() == r.counts[names.index("fast")].tolist()
    r3 = FT.feature_density(list(road), ks=(1, 2), detectors=("fast",), display_mode="mean", views=[5])
    assert r3.views == (5,) and r3.display_mode == "mean" and r3.counts.shape == (1, 2, 1)


def test_feature_density_bad_input(road):
    with pytest.raises(InputError):
        FT.feature_density(road, ks=(1, 7))
    with pytest.raises(InputError):
        FT.feature_density(road, ks=(0, 1))
    with pytest.raises(InputError):
        FT.feature_density(road, ks=())
    with pytest.raises(InputError):
        FT.feature_density([], ks=(1,))
    with pytest.raises(InputError):
        FT.feature_density(road.astype(np.float32), ks=(1,))
    with pytest.raises(InputError):
        FT.feature_density(road, display_mode="max")
    with pytest.raises(InputError):
        FT.feature_density(road, ks=(1, 3), views=[1])
    with pytest.raises(InputError):
        FT.feature_density(road, ks=(1,), detectors=["fast"], params={"orb": {"nfeatures": 5}})
    with pytest.raises(InputError):
        FT.feature_density(road, ks=(1,), detectors=["surf"])
    # frames with no features: zero counts, no error
    r = FT.feature_density(np.zeros((3, 40, 50, 3), np.uint8), ks=(1, 2, 3), detectors=["fast", "orb"])
    assert (r.counts == 0).all()


@pytest.mark.skipif(not os.path.exists(WALK), reason="no ../shared/data")
def test_feature_density_phone_walk(capsys):
    """phone-walk, first 10 frames, k = 1..4 on the views ending at frames 3, 5, 7, 9 (FAST, ORB, SIFT; BRISK if
    this OpenCV has it). Asserts only what must hold; prints the figures."""
    cap = cv2.VideoCapture(WALK)
    frames = []
    while len(frames) < 10:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f)
    cap.release()
    assert len(frames) == 10
    r = FT.feature_density(np.stack(frames), ks=(1, 2, 3, 4), views=(3, 5, 7, 9))
    assert r.counts.dtype == np.int64 and (r.counts >= 0).all()
    assert r.params == {n: FT.DEFAULT_PARAMS[n] for n in r.detectors}
    m = r.mean()
    with capsys.disabled():
        print(f"\nphone-walk feature density (first 10 frames, {r.shape[1]}x{r.shape[0]}, views ending at frames "
              f"{list(r.views)}, N_k shown as '{r.display_mode}', OpenCV {r.opencv}"
              f"{'; unavailable: ' + ', '.join(r.unavailable) if r.unavailable else ''})")
        print("detector   " + "".join(f"k={k:<10d}" for k in r.ks) + "  ratio k=max/k=1")
        for d, name in enumerate(r.detectors):
            print(f"{name:<10s} " + "".join(f"{m[d, j]:<12.1f}" for j in range(len(r.ks)))
                  + f"{m[d, -1] / max(m[d, 0], 1e-9):.2f}")
        print("per view: " + json.dumps({n: r.counts[d].tolist() for d, n in enumerate(r.detectors)}))
