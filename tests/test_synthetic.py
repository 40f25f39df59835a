"""The synthetic road scene: frames, the frame-source protocol, the analytic IMU and the ground truth."""

import gc
import hashlib
import tracemalloc

import numpy as np
import pytest
import warp as wp
from conftest import DEVICES

from relvis_warp.errors import InputError, SourceError
from relvis_warp.io import FrameSource
from relvis_warp.io import synthetic as synth
from relvis_warp.io.imu import STANDARD_GRAVITY, ImuLog
from relvis_warp.io.synthetic import LABELS, FrameTruth, SyntheticScene, SyntheticTruth

W, H = 320, 180  # small frames keep the suite quick; the geometry is resolution-independent

# the truth and IMU tests build scenes on "cpu" but render nothing there (no CPU kernel is compiled for them)
needs_cpu = pytest.mark.skipif("cpu" not in DEVICES, reason="renders on the CPU (RELVIS_TEST_DEVICES excludes it)")


def scene(device, **kw):
    kw.setdefault("width", W)
    kw.setdefault("height", H)
    kw.setdefault("n_frames", 40)
    return SyntheticScene(device=device, **kw)


def host(a):
    return np.array(a.numpy(), copy=True)


def line_distance(p, q, x):
    """Distance of the points x (..., 2) from the lines through p and q (..., 2)."""
    d = q - p
    r = x - p
    return np.abs(d[..., 0] * r[..., 1] - d[..., 1] * r[..., 0]) / np.linalg.norm(d, axis=-1)


# ----------------------------------------------------------------------------------------------------------------
# frames


def test_frames_shape_dtype_and_motion(device):
    s = scene(device)
    f0 = s.render(0)
    assert isinstance(f0, wp.array) and f0.dtype == wp.uint8 and tuple(f0.shape) == (H, W, 3)
    assert str(f0.device) == str(wp.get_device(device))
    a, b = host(f0), host(s.render(1))
    assert not np.array_equal(a, b), "consecutive frames must differ (the camera moves)"
    # a textured scene: every channel spans a wide range, and sky (top) differs from road (bottom)
    assert all(a[..., c].max() - a[..., c].min() > 150 for c in range(3))
    assert abs(float(a[: H // 4].mean()) - float(a[-H // 4:].mean())) > 30


def test_deterministic_for_a_seed(device):
    a = host(scene(device, seed=7).render(5))
    b = host(scene(device, seed=7).render(5))
    c = host(scene(device, seed=8).render(5))
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_out_equals_fresh(device):
    s = scene(device)
    buf = s.empty_frame()
    buf.fill_(123)
    for i in (0, 17, 39):
        got = s.render(i, out=buf)
        assert got is buf
        assert np.array_equal(host(buf), host(s.render(i)))


def test_out_is_checked(device):
    s = scene(device)
    with pytest.raises(ValueError, match="out"):
        s.render(0, out=wp.empty((H, W, 4), dtype=wp.uint8, device=device))
    with pytest.raises(TypeError, match="out"):
        s.render(0, out=np.empty((H, W, 3), np.uint8))
    with pytest.raises(ValueError, match="i"):
        s.render(40)


@needs_cpu
def test_cpu_threads_do_not_change_the_frame():
    one = scene("cpu", threads=1)
    two = scene("cpu", threads=2)
    three = scene("cpu", threads=3)
    for i in (0, 21):
        ref = host(one.render(i))
        assert np.array_equal(ref, host(two.render(i)))
        assert np.array_equal(ref, host(three.render(i)))
    two.close()
    assert np.array_equal(host(one.render(3)), host(two.render(3)))  # after close: one thread, same frame


def test_noise_option(device):
    clean = host(scene(device).render(3))
    noisy = host(scene(device, noise=2.0).render(3)).astype(int)
    d = noisy - clean
    assert 1.0 < d.std() < 3.0 and abs(d.mean()) < 0.2


@pytest.mark.skipif(not {"cpu", "cuda:0"} <= set(DEVICES), reason="needs the CPU and a CUDA device")
def test_cpu_and_cuda_agree():
    a = host(scene("cpu").render(11)).astype(int)
    b = host(scene("cuda:0").render(11)).astype(int)
    # float rounding may differ (FMA contraction): almost every byte within one level, edge pixels aside
    assert np.mean(np.abs(a - b) <= 1) > 0.995


# ----------------------------------------------------------------------------------------------------------------
# the frame-source protocol


def test_source_numpy_and_device_frames(device):
    s = scene(device, n_frames=5)
    assert (s.width, s.height, s.channels, s.frame_count, s.fps) == (W, H, 3, 5, 30.0)
    assert len(s) == 5
    items = list(s)
    assert [t for t, _ in items] == s.truth.t_ns.tolist()
    assert all(isinstance(f, np.ndarray) and f.shape == (H, W, 3) and f.dtype == np.uint8 for _, f in items)
    assert not np.array_equal(items[0][1], items[1][1])  # each frame is its own copy
    dev = list(s.source(device_frames=True))
    assert all(isinstance(f, wp.array) and tuple(f.shape) == (H, W, 3) and f.dtype == wp.uint8 for _, f in dev)
    for (_, a), (_, b) in zip(items, dev, strict=True):
        assert np.array_equal(a, host(b))
    d2 = SyntheticScene(W, H, n_frames=2, device=device, device_frames=True)
    assert all(isinstance(f, wp.array) for _, f in d2)
    # the source object carries the frame-source attributes, and iterates again from the start
    src = s.source(device_frames=True)
    assert isinstance(src, FrameSource) and src.device_frames and src.ring is None and src.order is None
    assert (src.width, src.height, src.channels, src.frame_count, src.fps) == (W, H, 3, 5, 30.0)
    assert np.array_equal(src.timestamps_ns, s.truth.t_ns) and len(src) == 5
    assert src.info()["kind"] == "synthetic" and src.info()["frame_count"] == 5
    assert [t for t, _ in src] == [t for t, _ in src] == s.truth.t_ns.tolist()
    # reuse: one buffer, overwritten frame after frame
    bufs = {id(f) for _, f in s.source(device_frames=True, reuse=True)}
    assert len(bufs) == 1 and s.source(device_frames=True, reuse=True).ring == 1
    with s.source() as closed:
        pass
    with pytest.raises(SourceError, match="closed"):
        list(closed)
    assert len(list(s)) == 5  # the scene renders on after a source of it is closed (on the calling thread)


def test_timestamps():
    s = SyntheticScene(64, 36, n_frames=31, fps=30.0, start_ns=1_000, device="cpu")
    t = s.truth.t_ns
    assert t.dtype == np.int64 and t[0] == 1_000 and t[-1] == 1_000 + 1_000_000_000
    assert np.all(np.diff(t) > 0)


# ----------------------------------------------------------------------------------------------------------------
# the IMU


def test_imu_stream_layout():
    s = SyntheticScene(64, 36, n_frames=61, fps=30.0, device="cpu")
    imu = s.imu()
    assert isinstance(imu, ImuLog)
    assert imu.t_ns.dtype == np.int64 and imu.t_ns[0] == 0 and imu.t_ns[-1] == 2_000_000_000
    assert len(imu) == 401 and abs(imu.rate_hz - 200.0) < 1e-6
    assert imu.gyro.shape == imu.accel.shape == imu.mag.shape == (401, 3)
    assert np.any(np.abs(imu.gyro) > 1e-3), "the sway must move the gyroscope"


def test_imu_covers_every_frame():
    s = SyntheticScene(64, 36, n_frames=120, fps=30.0, start_ns=5, device="cpu")
    for rate in (200.0, 106.0, 7.0):
        t = s.imu(rate).t_ns
        assert t[0] == s.truth.t_ns[0] and t[-1] >= s.truth.t_ns[-1] and t[-2] < s.truth.t_ns[-1]


def test_accel_is_gravity_at_constant_velocity():
    s = SyntheticScene(64, 36, n_frames=61, device="cpu")
    a = s.imu().accel
    assert np.allclose(np.linalg.norm(a, axis=1), STANDARD_GRAVITY, rtol=0, atol=1e-9)
    # with the sway, "up" (-y in the camera frame) carries nearly all of it
    assert np.all(a[:, 1] < -0.999 * STANDARD_GRAVITY)
    still = SyntheticScene(64, 36, n_frames=61, sway_amplitude=(0, 0, 0), device="cpu").imu()
    assert np.allclose(still.accel, [0.0, -STANDARD_GRAVITY, 0.0], atol=1e-12)
    assert np.allclose(still.gyro, 0.0, atol=1e-15)


def test_accel_reads_the_acceleration():
    acc = 1.5
    s = SyntheticScene(64, 36, n_frames=61, acceleration=acc, sway_amplitude=(0, 0, 0), device="cpu")
    imu = s.imu()
    assert np.allclose(imu.accel, [0.0, -STANDARD_GRAVITY, acc], atol=1e-12)
    # and the trajectory agrees: the camera's z is speed t + acc t^2 / 2
    t = s.truth.t
    assert np.allclose(s.truth.position[:, 2], s.speed * t + 0.5 * acc * t * t)


def test_gyro_is_the_derivative_of_the_sway():
    s = SyntheticScene(64, 36, n_frames=91, device="cpu")
    imu = s.imu()
    t = (imu.t_ns - s.start_ns) / 1e9
    h = 1e-5
    # 1) the rates are the derivatives of the angles
    ang_p, _ = s.sway(t + h)
    ang_m, _ = s.sway(t - h)
    _, rates = s.sway(t)
    assert np.allclose((ang_p - ang_m) / (2 * h), rates, rtol=0, atol=1e-8)
    # 2) the gyroscope is the body rate of the rotation: [w]_x = R^T dR/dt, by central differences
    R = s.rotation(t)
    dR = (s.rotation(t + h) - s.rotation(t - h)) / (2 * h)
    Wx = np.swapaxes(R, -1, -2) @ dR
    w = np.stack([Wx[:, 2, 1], Wx[:, 0, 2], Wx[:, 1, 0]], -1)
    assert np.allclose(imu.gyro, w, rtol=0, atol=1e-8)
    # 3) for small sway angles it reads (pitch', yaw', roll') about (x, y, z)
    approx = rates[:, [1, 0, 2]]
    assert np.max(np.abs(imu.gyro - approx)) < 0.02 * np.max(np.abs(approx))
    # the truth's per-frame gyro is the same function at the frame times
    assert np.allclose(s.truth.gyro, s.angular_velocity(s.truth.t))


def test_mag_is_the_field_in_the_body():
    imu = SyntheticScene(64, 36, n_frames=31, device="cpu").imu()
    n = np.linalg.norm(imu.mag, axis=1)
    assert np.allclose(n, np.hypot(44e-6, 20e-6), rtol=1e-12)


# ----------------------------------------------------------------------------------------------------------------
# the truth


def test_foe_is_where_static_points_radiate_from():
    # no sway: the image motion of every static point lies on a line through the FOE
    s = SyntheticScene(W, H, n_frames=30, sway_amplitude=(0, 0, 0), device="cpu")
    tr = s.truth
    assert np.allclose(tr.foe, [s.cx, s.cy])
    for i in (0, 10, 28):
        ok = tr.post_visible[i] & tr.post_visible[i + 1]
        assert ok.sum() >= 6
        p, q = tr.post_px[i, ok], tr.post_px[i + 1, ok]
        assert np.all(line_distance(p, q, tr.foe[i]) < 1.0)
        # ... and away from it: the camera approaches the posts
        assert np.all(np.linalg.norm(q - tr.foe[i], axis=1) > np.linalg.norm(p - tr.foe[i], axis=1))


def test_foe_with_sway_after_derotation():
    s = SyntheticScene(W, H, n_frames=40, device="cpu")
    tr = s.truth
    assert np.ptp(tr.foe[:, 0]) > 0.5, "the sway moves the FOE"
    for i in (0, 20, 38):
        ok = tr.post_visible[i] & tr.post_visible[i + 1]
        p = tr.post_px[i, ok]
        # the posts at frame i + 1 seen with frame i's rotation: pure translation, radial from frame i's FOE
        pc = (tr.posts[ok] - tr.position[i + 1]) @ tr.R[i]
        q = s._pixels(pc)
        assert np.all(line_distance(p, q, tr.foe[i]) < 1.0)
        # the FOE is the projection of the camera's velocity
        v = tr.velocity[i] @ tr.R[i]
        assert np.allclose(tr.foe[i], [s.fx * v[0] / v[2] + s.cx, s.fy * v[1] / v[2] + s.cy])


def test_post_truth_is_consistent():
    s = SyntheticScene(W, H, n_frames=40, device="cpu")
    tr = s.truth
    P = len(tr.posts)
    assert tr.post_depth.shape == (40, P) and tr.post_px.shape == (40, P, 2)
    assert set(np.unique(tr.post_side)) == {-1, 1}
    # regular spacing along the road on both sides
    for side in (-1, 1):
        z = np.sort(tr.posts[tr.post_side == side, 2])
        assert np.allclose(np.diff(z), s.post_spacing)
    # depths decrease as the camera approaches
    assert np.all(np.diff(tr.post_depth, axis=0) < 0)
    # project() agrees with the tables
    uv, depth = s.project(tr.posts, 12)
    assert np.allclose(depth, tr.post_depth[12])
    assert np.allclose(uv[tr.post_visible[12]], tr.post_px[12][tr.post_visible[12]])


def test_vehicle_moves_differently_from_the_posts():
    s = SyntheticScene(W, H, n_frames=90, device="cpu")
    tr = s.truth
    assert np.allclose(tr.vehicle_velocity, [0.0, 0.0, s.vehicle_speed])
    assert tr.vehicle_visible.all()
    _, d0 = s.project(tr.vehicle_rear[10], 10)
    _, d1 = s.project(tr.vehicle_rear[40], 40)
    assert d1 > d0, "the overtaking vehicle moves away"
    box = tr.vehicle_box
    height = box[:, 3] - box[:, 1]
    assert height[80] < height[20], "its image shrinks ..."
    centre = 0.5 * (box[:, :2] + box[:, 2:])
    assert np.linalg.norm(centre[80] - tr.foe[80]) < np.linalg.norm(centre[20] - tr.foe[20]), \
        "... and moves towards the FOE, while the static posts move away from it"
    ok = tr.post_visible[20] & tr.post_visible[21]
    r20 = np.linalg.norm(tr.post_px[20, ok] - tr.foe[20], axis=1)
    r21 = np.linalg.norm(tr.post_px[21, ok] - tr.foe[21], axis=1)
    assert np.all(r21 > r20)


def test_rendered_labels_match_the_truth(device):
    s = SyntheticScene(W, H, n_frames=60, device=device)
    tr = s.truth
    for i in (5, 30, 59):
        lab = s.label_image(i)
        assert set(np.unique(lab)) <= set(LABELS.values())
        # the vehicle's pixels fill its projected box
        vv = np.argwhere(lab == LABELS["vehicle"])
        assert len(vv) > 20
        u0, v0, u1, v1 = tr.vehicle_box[i]
        assert abs(vv[:, 1].min() - u0) <= 1.0 and abs(vv[:, 1].max() - u1) <= 1.0
        assert abs(vv[:, 0].min() - v0) <= 1.0 and abs(vv[:, 0].max() - v1) <= 1.0
        # every nearby post's reflector centre is a post pixel (posts nearer than 40 m are several pixels wide)
        near = tr.post_visible[i] & (tr.post_depth[i] < 40)
        assert near.sum() >= 2
        for (u, v), hidden in zip(np.rint(tr.post_px[i, near]).astype(int), tr.post_occluded[i, near], strict=True):
            assert lab[v, u] == (LABELS["vehicle"] if hidden else LABELS["post"]), (i, u, v)
        assert (~tr.post_occluded[i, near]).sum() >= 2
        # ground below the horizon, background above it, at the image's centre column
        assert lab[H - 1, W // 2] == LABELS["ground"] and lab[0, W // 2] == LABELS["background"]


def test_truth_pose_conventions():
    s = SyntheticScene(W, H, n_frames=10, device="cpu")
    tr = s.truth
    assert np.allclose(tr.R @ np.swapaxes(tr.R, -1, -2), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(tr.R), 1.0)
    assert np.allclose(tr.R_cw, np.swapaxes(tr.R, -1, -2))
    assert np.allclose(tr.T_cw, -np.einsum("nij,nj->ni", tr.R_cw, tr.position))
    assert np.allclose(tr.position[:, 1], -s.camera_height)
    assert np.allclose(tr.K, [[s.fx, 0, s.cx], [0, s.fy, s.cy], [0, 0, 1]])
    assert np.all(np.abs(tr.angles) <= s.sway_amplitude + 1e-15)


# ----------------------------------------------------------------------------------------------------------------
# the output is frozen: frames and IMU bit-identical to the eager-truth implementation (before the truth became lazy)
#
# sha256 of the raw bytes, recorded with that implementation (NumPy 2.4, Warp 1.20, x86-64 CPU backend). A frame is a
# deterministic function of the pose and the seed, but float rounding in the CPU kernel (compiler, FMA contraction)
# and in NumPy's SIMD sin/cos may differ on another platform: if these fail with the scene unchanged, re-record them.

def sha(a) -> str:
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()


REF_FRAMES = {  # SyntheticScene(96, 64, n_frames=60, device="cpu").frame(i)
    0: "491f821c42dd2f741252cd861bd02818d9c046b4e4af3b610cf3a9596e3a6354",
    7: "0d83bf16de17bedcbd4a9cc46018c0a223c548695736f2c62960b825227016a9",
    59: "1cd93452a917918e6ae104b163eb88e44586fd7c41148ccfe9e74ddd88b1c5fd",
}
REF_LABELS_30 = "5b47dfb5e835159c12cba1d7b51e343c4f3c1cb40a9bc3455a1bb5728608e341"
REF_IMU = {  # SyntheticScene(96, 64, n_frames=60, device="cpu").imu()
    "t_ns": "8644c4a4bae7c4bcf1cfdd8fa85eae8e7437cc1169e08c66d9174bc7598b98db",
    "gyro": "bc473dedf3206122a7543302bc1d6e7c53301fd3d9d4bdfd2961b6fe00f42c75",
    "accel": "0cef77529d94bdbece0809ea99bf2f08dbd53f5c2b5e59ca165b2de46cdd446b",
    "mag": "ac15461d46e7c6f1849f9d122e9341a57dd89b55033898bd538c2d912fe7ff92",
}
REF_IMU_106_ACCEL = "2e31fc0f82d38ae224345fed27a59460db867c094c37594c383eb7d80bbcc1ae"
REF_TIMESTAMPS = "99bbe0afaba416f67d9cb3670cf63d404cda547151618915ee19649f49f54546"
# the vehicle starting behind the camera (its box crosses the near plane), accelerating, with noise
ACC = dict(n_frames=300, acceleration=1.5, noise=2.0, seed=3, vehicle_start=-2.0)
REF_ACC_FRAMES = {
    0: "aea4bc4685a5d2976e06a689434b79e808d050687e530658682ed2d165e1dfc5",
    150: "8802e4c9229b09ca1b9eb89822a7854541a3d68981ffef1677ea79f40da51c94",
    299: "846db7ec67ea9c16750ad61fcce59510f4720bbc12cd7f23bcc6075c22520482",
}
REF_ACC_IMU = {
    "gyro": "7ff68aa91b83cc594e16dd904f45b9c17b674667503627348791fbeba24f90d5",
    "accel": "541ac1986b1f75ec1acc698ef53f33420bbcd90ae87a16c4882b124f2b2468fd",
    "mag": "fca0402ead19490012be8d6cd1fe7dd5a3795e5c03e30a1eb0b2da9beed3145f",
}


@needs_cpu
def test_frames_are_bit_identical_to_the_reference():
    s = SyntheticScene(96, 64, n_frames=60, device="cpu")
    assert {i: sha(s.frame(i)) for i in REF_FRAMES} == REF_FRAMES
    assert sha(s.label_image(30)) == REF_LABELS_30
    # iterating renders the same frames (in order, with the truth computed per frame)
    got = {i: sha(f) for i, (_, f) in enumerate(s) if i in REF_FRAMES}
    assert got == REF_FRAMES
    a = SyntheticScene(96, 64, device="cpu", **ACC)
    assert {i: sha(a.frame(i)) for i in REF_ACC_FRAMES} == REF_ACC_FRAMES


@pytest.mark.parametrize("block", [None, 64, 1])
def test_imu_is_bit_identical_to_the_reference(block, monkeypatch):
    if block:  # the log computed in many blocks of samples (bounded temporaries) is the same log
        monkeypatch.setattr(synth, "_IMU_BLOCK", block)
    s = SyntheticScene(96, 64, n_frames=60, device="cpu")
    imu = s.imu()
    assert {k: sha(getattr(imu, k)) for k in REF_IMU} == REF_IMU
    assert sha(s.imu(106.0).accel) == REF_IMU_106_ACCEL
    assert sha(s.timestamps_ns) == REF_TIMESTAMPS
    imu = SyntheticScene(96, 64, device="cpu", **ACC).imu()
    assert {k: sha(getattr(imu, k)) for k in REF_ACC_IMU} == REF_ACC_IMU


# ----------------------------------------------------------------------------------------------------------------
# the truth is lazy: nothing per frame or per post up front, memory flat in n_frames


def test_construction_computes_no_truth():
    s = SyntheticScene(64, 36, n_frames=500, device="cpu")
    assert s.truth.computed == ()
    s.project([0.0, 0.0, 50.0], 499)
    s.truth.at(250)
    assert s.truth.computed == ()  # per-frame access keeps nothing
    s.source()
    assert set(s.truth.computed) == {"t_ns", "t"}  # the frame-source protocol's timestamps: 8 bytes a frame
    assert s.truth.post_visible.shape == (500, len(s.truth.posts))
    assert {"post_depth", "post_px", "post_visible", "post_occluded"} <= set(s.truth.computed)
    assert "R" not in s.truth.computed
    assert "SyntheticTruth(500 frames" in repr(s.truth)


@needs_cpu
def test_rendering_computes_no_truth_tables():
    s = SyntheticScene(64, 36, n_frames=20, device="cpu")
    s.render(3)
    s.label_image(4)
    assert s.truth.computed == ()
    for _ in s.source(device_frames=True, reuse=True):
        pass
    assert set(s.truth.computed) == {"t_ns", "t"}


def _same(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and np.array_equal(a, b, equal_nan=a.dtype.kind == "f")


@pytest.mark.parametrize("kw", [dict(n_frames=40), dict(n_frames=120, vehicle_start=-2.0, acceleration=-1.0),
                                dict(n_frames=25, sway_amplitude=(0, 0, 0), speed=0.0)])
def test_at_equals_the_tables_bit_for_bit(kw, monkeypatch):
    # small blocks: the whole tables come from many blocks of frames, and must still equal the per-frame values
    monkeypatch.setattr(synth, "_BLOCK_CELLS", 100)
    s = SyntheticScene(W, H, device="cpu", **kw)
    tr = s.truth
    n = s.frame_count
    for i in sorted({0, 1, n // 2, n - 2, n - 1}):
        f = tr.at(i)
        assert isinstance(f, FrameTruth) and f.i == i
        for k in synth._FRAME_FIELDS:
            assert _same(getattr(f, k), getattr(tr, k)[i]), (i, k)
        assert np.array_equal(f.visible_posts, np.flatnonzero(tr.post_visible[i]))
        uv, depth = s.project(tr.posts, i)
        assert _same(depth, f.post_depth) and _same(uv, f.post_px)
    P = len(tr.posts)
    assert tr.post_depth.shape == (n, P) and tr.post_px.shape == (n, P, 2) and tr.post_occluded.dtype == bool
    assert tr.R.shape == (n, 3, 3) and tr.vehicle_box.shape == (n, 4) and tr.t_ns.dtype == np.int64
    assert tr.post_depth is tr.post_depth  # computed once, then kept
    with pytest.raises(ValueError, match="i"):
        tr.at(n)


def test_truth_from_arrays():
    s = SyntheticScene(64, 36, n_frames=12, device="cpu")
    arrays = {k: getattr(s.truth, k) for k in synth._TRUTH_FIELDS}
    tr = SyntheticTruth(**arrays)
    assert tr.post_depth is arrays["post_depth"] and set(tr.computed) == set(synth._TRUTH_FIELDS)
    f = tr.at(5)
    assert _same(f.post_px, arrays["post_px"][5]) and _same(f.R, arrays["R"][5])
    positional = SyntheticTruth(*arrays.values())
    assert positional.vehicle_rear is arrays["vehicle_rear"]
    with pytest.raises(TypeError, match="missing"):
        SyntheticTruth(K=arrays["K"])
    with pytest.raises(TypeError, match="unexpected"):
        SyntheticTruth(**arrays, colour=1)


def test_long_scene_late_frame_truth():
    s = SyntheticScene(64, 36, n_frames=20000, device="cpu")
    f = s.truth.at(19999)
    assert len(f.post_depth) == 2 * s._posts_per_side
    vis = f.visible_posts
    assert len(vis) >= 4 and np.all(f.post_depth[vis] > 0)
    assert np.isclose(f.position[2], s.speed * 19999 / s.fps) and f.t_ns == s.start_ns + round(19999e9 / s.fps)
    assert s.truth.computed == ()


def _peak_bytes(n_frames: int) -> int:
    """tracemalloc's peak (Python and NumPy allocations) over making a 64 x 36 scene and iterating 50 frames."""
    gc.collect()
    tracemalloc.start()
    try:
        s = SyntheticScene(64, 36, n_frames=n_frames, device="cpu")
        for k, _ in enumerate(s):
            if k == 49:
                break
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    s.close()
    return peak


@needs_cpu
def test_memory_does_not_grow_with_n_frames():
    # the eager truth held (n, P) post tables, P growing with the road's length: 5.3 GB at 20000 frames (320 x 180)
    SyntheticScene(64, 36, n_frames=2, device="cpu").render(0)  # the kernel module loaded outside the measurement
    small, large = _peak_bytes(2000), _peak_bytes(20000)
    assert large - small < 5 * 2**20, (small, large)
    assert large < 16 * 2**20, large


# ----------------------------------------------------------------------------------------------------------------
# bad parameters


@pytest.mark.parametrize("kw, name", [
    (dict(width=0), "width"), (dict(width=-3), "width"), (dict(width=2.5), "width"), (dict(height=0), "height"),
    (dict(n_frames=0), "n_frames"), (dict(fps=0.0), "fps"), (dict(fps=-30.0), "fps"), (dict(fps=float("nan")), "fps"),
    (dict(speed=-1.0), "speed"), (dict(speed=float("inf")), "speed"), (dict(seed=-1), "seed"),
    (dict(seed=1.5), "seed"), (dict(fx=0.0), "fx"), (dict(fy=-1.0), "fy"), (dict(cx=float("nan")), "cx"),
    (dict(camera_height=0.0), "camera_height"), (dict(sway_amplitude=(0.1, 0.1)), "sway_amplitude"),
    (dict(sway_amplitude=(0.1, -0.1, 0)), "sway_amplitude"), (dict(vehicle_size=(1, 0, 4)), "vehicle_size"),
    (dict(post_spacing=0.0), "post_spacing"), (dict(imu_rate=0.0), "imu_rate"), (dict(noise=-1.0), "noise"),
    (dict(threads=0), "threads"), (dict(start_ns=1.0), "start_ns"), (dict(acceleration="x"), "acceleration"),
])
def test_bad_parameters(kw, name):
    with pytest.raises(InputError, match=rf"^{name}:") as e:
        SyntheticScene(**{"width": 16, "height": 9, "n_frames": 2, "device": "cpu", **kw})
    assert isinstance(e.value, ValueError)  # the io error family, still a ValueError for callers that catch one


def test_bad_device():
    with pytest.raises(ValueError, match="device"):
        SyntheticScene(16, 9, device="nonsense")
