"""Correspondences, the vanishing point, the Fig. 20 mask check, temporal intersections and near / far (Fig. 19-21),
against exact geometry and the synthetic road scene's ground truth (relvis_warp.io.synthetic)."""

import json

import numpy as np
import pytest

from relvis_warp import correspondence as C
from relvis_warp.errors import InputError
from relvis_warp.io.synthetic import LABELS, SyntheticScene

# The test bed: 960 x 540 with a longer lens (fx = 1400 px, about 38 deg across instead of the default 70 deg) so
# that the delineator posts (12 cm wide) are several pixels wide out to 100 m; the renderer takes one ray per pixel,
# and thinner posts are tracked with a few tenths of a pixel of error (their window is mostly background).
# Camera rotation (the scene's default sway) is removed with the truth's rotations (C.derotate).
T1 = 40          # t1; the overtaking car is well inside the image from here on
GAP = 8          # t2 = t1 + 8 frames = 0.267 s (5.3 m at 20 m/s), tracked frame to frame
ZMAX = 120.0     # posts nearer than this at t1 (their dr over the gap is >= about 1 px)


@pytest.fixture(scope="module")
def scene():
    s = SyntheticScene(960, 540, n_frames=T1 + GAP + 1, device="cpu", fx=1400.0)
    frames = {i: s.frame(i) for i in range(T1, T1 + GAP + 1)}
    labels = s.label_image(T1)
    yield s, frames, labels
    s.close()


def post_tracks(s, frames, i1, i2):
    """The posts nearer than ZMAX, visible and unoccluded at i1 and i2, tracked from i1 to i2 at four heights each
    (the reflector, 0.95, 0.6 and 0.35 m): ``(index of the posts, Matches, owner post of each tracked point)``."""
    tr = s.truth
    vis = np.flatnonzero(tr.post_visible[i1] & tr.post_visible[i2] & ~tr.post_occluded[i1] & ~tr.post_occluded[i2]
                         & (tr.post_depth[i1] < ZMAX))
    pts = []
    for y in (tr.posts[0, 1], -0.95, -0.6, -0.35):
        q = tr.posts[vis].copy()
        q[:, 1] = y
        pts.append(q)
    px, _ = s.project(np.concatenate(pts), i1)
    m = C.track([frames[i] for i in range(i1, i2 + 1)], points=px)
    return vis, m, np.tile(np.arange(len(vis)), len(pts))


def rel_rot(tr, i1, i2):
    """The rotation that maps the t2 camera's view into the t1 camera's orientation."""
    return tr.R[i1].T @ tr.R[i2]


def radial_scene(rng, n=200, foe=(320.0, 180.0), noise=0.0):
    """Static points seen by a camera translating forward: p2 - f = s (p1 - f), s = Z1 / Z2 > 1."""
    f = np.asarray(foe)
    p1 = rng.uniform([0, 0], [640, 360], size=(n, 2))
    z1 = rng.uniform(10, 100, n)
    z2 = z1 - 3.0
    p2 = f + (z1 / z2)[:, None] * (p1 - f)
    return p1 + rng.normal(0, noise, p1.shape), p2 + rng.normal(0, noise, p2.shape), z1, z2


# ------------------------------------------------------------------------------------------------------------------
# the vanishing point


def test_vanishing_point_synthetic_scene(scene, capsys):
    s, frames, _ = scene
    tr = s.truth
    m = C.match_features(frames[T1], frames[T1 + 1])  # consecutive frames: LK's best case
    vp = C.vanishing_point(m.p1, C.derotate(m.p2, tr.K, rel_rot(tr, T1, T1 + 1)))
    assert vp.found and vp.reason == ""
    err = float(np.linalg.norm(vp.point - tr.foe[T1]))
    raw = C.vanishing_point(m)  # the same pairs without derotation: the sway's flow moves the lines
    raw_err = float(np.linalg.norm(raw.point - tr.foe[T1])) if raw.found else float("inf")
    mo = C.match_features(frames[T1], frames[T1 + 1], "orb")
    vo = C.vanishing_point(mo.p1, C.derotate(mo.p2, tr.K, rel_rot(tr, T1, T1 + 1)))
    orb_err = float(np.linalg.norm(vo.point - tr.foe[T1])) if vo.found else float("inf")
    with capsys.disabled():
        print(f"\nsynthetic FOE (frames {T1}, {T1 + 1}, derotated with the truth): LK error {err:.2f} px, residual "
              f"{vp.residual:.2f} px, {vp.n_inliers}/{vp.n_lines} lines; ORB error {orb_err:.2f} px "
              f"({int(mo.good.sum())} matches); LK without derotation {raw_err:.2f} px")
    assert err < 2.0
    assert vp.n_inliers >= 0.8 * vp.n_lines
    assert np.isfinite(vp.residual) and vp.residual > 0
    assert vp.inliers.shape == (len(m.p1),) and vp.inliers.sum() == vp.n_inliers
    assert orb_err < 10.0
    json.dumps(vp.as_record())


def test_vanishing_point_exact_and_outliers(rng):
    p1, p2, _, _ = radial_scene(rng, 200, noise=0.0)
    vp = C.vanishing_point(p1, p2)
    assert vp.found and np.allclose(vp.point, [320, 180], atol=1e-6) and vp.residual < 1e-6
    # noise and 30 % wrong correspondences
    p1, p2, _, _ = radial_scene(rng, 300, noise=0.2)
    bad = rng.random(300) < 0.3
    p2[bad] = p1[bad] + rng.uniform(-20, 20, (bad.sum(), 2))
    vp = C.vanishing_point(np.stack([p1, p2], 1))  # the (N, 2, 2) form
    assert vp.found and np.linalg.norm(vp.point - [320, 180]) < 0.5
    assert vp.inliers[~bad].mean() > 0.9 and vp.inliers[bad].mean() < 0.3
    # deterministic
    assert np.array_equal(C.vanishing_point(p1, p2).point, C.vanishing_point(p1, p2).point)


@pytest.mark.parametrize("case", ["empty", "single", "zero_displacement", "collinear", "parallel", "nan", "two_same"])
def test_vanishing_point_degenerate(case, rng):
    """Degenerate input says "no vanishing point" (found False, a reason, None fields), never raises or gives NaN."""
    if case == "empty":
        p1 = p2 = np.zeros((0, 2))
    elif case == "single":
        p1, p2 = np.array([[10.0, 10.0]]), np.array([[14.0, 12.0]])
    elif case == "zero_displacement":
        p1 = rng.uniform(0, 100, (50, 2))
        p2 = p1.copy()
    elif case == "collinear":  # every correspondence on the line y = 50
        x = np.linspace(0, 100, 12)
        p1, p2 = np.c_[x, np.full(12, 50.0)], np.c_[x + 3.0, np.full(12, 50.0)]
    elif case == "parallel":  # a sideways motion: lines parallel, the vanishing point at infinity
        p1 = rng.uniform(0, 100, (30, 2))
        p2 = p1 + [5.0, 0.0]
    elif case == "nan":
        p1, p2 = np.full((4, 2), np.nan), np.full((4, 2), np.nan)
    else:  # two identical correspondences: one line twice
        p1, p2 = np.array([[0.0, 0.0], [0.0, 0.0]]), np.array([[3.0, 4.0], [3.0, 4.0]])
    vp = C.vanishing_point(p1, p2)
    assert vp.found is False and vp.point is None and vp.residual is None and vp.reason
    want = {"zero_displacement": "static camera", "collinear": "no consistent focus", "parallel": "no consistent focus"}
    assert vp.code == want.get(case, "too few moving points"), vp.reason
    assert vp.inliers.shape == (len(p1),) and not vp.inliers.any()
    rec = vp.as_record()
    assert rec["vp_found"] is False and rec["vp_x"] is None and rec["vp_residual_px"] is None
    assert not any(isinstance(v, float) and not np.isfinite(v) for v in rec.values())
    json.dumps(rec)
    # everything downstream says so too
    ma = C.mask_agreement(p1, p2, vp, (100, 120))
    assert ma.found is False and ma.share is None and ma.n_used == 0
    nf = C.near_far(p1, p2, vp, 0.1, 20.0)
    assert nf.found is False and not nf.valid.any() and not np.isnan(nf.depth).any()
    ti = C.temporal_intersections(p1, p2, labels=np.arange(len(p1)) % 2)
    assert sum(ti.counts.values()) == len(ti.kind)


def test_vanishing_point_bad_arguments():
    with pytest.raises(InputError):
        C.vanishing_point(np.zeros((3, 3)), np.zeros((3, 3)))
    with pytest.raises(InputError):
        C.vanishing_point(np.zeros((3, 2)), np.zeros((4, 2)))
    with pytest.raises(InputError):
        C.vanishing_point(np.zeros((3, 2)), np.ones((3, 2)), weights="huber")
    for bad in ({"motion_px": -1.0}, {"min_moving": 1}, {"min_confidence": 1.5}, {"static_share": -0.1},
                {"min_sector": 400.0}):
        with pytest.raises(InputError, match=next(iter(bad))):
            C.vanishing_point(np.zeros((3, 2)), np.ones((3, 2)), **bad)


# ------------------------------------------------------------------------------------------------------------------
# the model choice: a point only where the flow supports one

SCENE_PAIRS = 30  # frame pairs (i, i + 1), i = 0, 2, ..., 58, of each scene below


def scene_pairs(**kw):
    """``(truth, [(i, Matches, t2 points derotated with the truth)])`` over SCENE_PAIRS consecutive pairs of the
    test bed's camera with the scene's settings ``kw``."""
    s = SyntheticScene(960, 540, n_frames=2 * SCENE_PAIRS, device="cpu", fx=1400.0, **kw)
    tr = s.truth
    out = []
    for i in range(0, 2 * SCENE_PAIRS, 2):
        m = C.match_features(s.frame(i), s.frame(i + 1))
        out.append((i, m, C.derotate(m.p2, tr.K, rel_rot(tr, i, i + 1))))
    s.close()
    return tr, out


def test_vanishing_point_static_camera_scene(capsys):
    """A camera at rest (no sway) while the car drives away: no focus of expansion, in >= 95 % of the pairs."""
    _, pairs = scene_pairs(speed=0.0, sway_amplitude=(0.0, 0.0, 0.0))
    vps = [C.vanishing_point(m) for _, m, _ in pairs]
    codes = [v.code for v in vps]
    with capsys.disabled():
        print(f"\nstatic camera: found in {sum(v.found for v in vps)} of {len(vps)} pairs; reasons "
              f"{ {c: codes.count(c) for c in set(codes)} }")
    assert sum(not v.found for v in vps) >= 0.95 * len(vps)
    assert all(v.code in C.REASONS and v.reason.startswith(v.code + ": ") for v in vps if not v.found)
    assert codes.count("static camera") >= 0.95 * len(vps)
    # the car's own flow converges on the road's vanishing point: consistent, but one compact group of movers
    assert any(v.sector is not None and v.confidence > 0.5 for v in vps)


def test_vanishing_point_driving_scene_over_many_pairs(capsys):
    """The driving test bed, derotated: found in every pair (as before the model choice), within 2 px, and the
    1-sigma radius honest: it covers the truth in >= 60 % of the pairs, and is <= 5 x the error in median."""
    tr, pairs = scene_pairs()
    err, sig = [], []
    for i, m, q2 in pairs:
        vp = C.vanishing_point(m.p1, q2)
        assert vp.found, (i, vp.reason)
        assert vp.covariance.shape == (2, 2) and np.all(np.linalg.eigvalsh(vp.covariance) > 0)
        assert vp.sigma == pytest.approx(np.sqrt(np.trace(vp.covariance)))
        assert 0.5 <= vp.confidence <= 1.0 and vp.sector >= 112.5
        err.append(float(np.linalg.norm(vp.point - tr.foe[i])))
        sig.append(vp.sigma)
    err, sig = np.array(err), np.array(sig)
    cover, ratio = float(np.mean(err <= sig)), float(np.median(sig / err))
    with capsys.disabled():
        print(f"\ndriving scene, {len(pairs)} pairs: found in all; error median {np.median(err):.2f} px, max "
              f"{err.max():.2f} px; 1-sigma radius median {np.median(sig):.2f} px, covers the truth in {cover:.0%}, "
              f"radius / error median {ratio:.2f}")
    assert err.max() <= 2.0
    assert cover >= 0.6
    assert ratio <= 5.0


def test_vanishing_point_panning_camera(capsys):
    """A camera at rest that pans (yaw 0.15 rad at 0.3 Hz, up to 13 px a frame): after derotation nothing of the
    world moves, so there is no focus of expansion ("static camera"). The raw flow is a rotation's, which the module
    documents as not a focus of expansion; its results are reported, not asserted."""
    _, pairs = scene_pairs(speed=0.0, sway_amplitude=(0.15, 0.0, 0.0), sway_frequency=(0.3, 0.0, 0.0))
    vps = [C.vanishing_point(m.p1, q2) for _, m, q2 in pairs]
    raw = [C.vanishing_point(m) for _, m, _ in pairs]
    with capsys.disabled():
        off = sum(r.found and not (0 <= r.point[0] < 960 and 0 <= r.point[1] < 540) for r in raw)
        print(f"\npanning camera: derotated, found in {sum(v.found for v in vps)} of {len(vps)}; raw flow, found in "
              f"{sum(r.found for r in raw)} ({off} of them off the image)")
    assert sum(not v.found for v in vps) >= 0.95 * len(vps)
    assert all(v.code == "static camera" for v in vps if not v.found)
    assert all(r.found or r.code in C.REASONS for r in raw)


def test_vanishing_point_reasons(rng):
    """Each reason on flow built for it."""
    # a still background with one compact group moving away from (600, 100): independent movers
    bg = rng.uniform([0, 0], [640, 360], (300, 2))
    car = rng.uniform([100, 250], [200, 330], (40, 2))
    p1 = np.concatenate([bg, car])
    p2 = np.concatenate([bg + rng.normal(0, 0.1, bg.shape), [600, 100] + (car - [600, 100]) * 1.05])
    vp = C.vanishing_point(p1, p2)
    assert not vp.found and vp.code == "static camera" and "independent movers" in vp.reason
    assert vp.sector < 112.5 and vp.confidence > 0.9  # the group agrees on its own focus, from one side
    # the same group over a moving background whose flow radiates from (320, 180): ego-motion, found
    p2e = np.concatenate([[320, 180] + (bg - [320, 180]) * 1.03, p2[len(bg):]])
    ve = C.vanishing_point(p1, p2e)
    assert ve.found and np.linalg.norm(ve.point - [320, 180]) < 1.0
    # few matches: not enough to call the camera still either
    few = C.vanishing_point(p1[:6], p2e[:6])
    assert not few.found and few.code == "too few moving points"
    # nothing moves but noise: static camera
    st = C.vanishing_point(bg, bg + rng.normal(0, 0.1, bg.shape))
    assert not st.found and st.code == "static camera" and st.n_moving == 0
    # everything moves in random directions: no consistent focus
    rnd = C.vanishing_point(bg, bg + rng.normal(0, 5.0, bg.shape))
    assert not rnd.found and rnd.code == "no consistent focus"
    # a sideways translation: parallel lines, no consistent focus
    side = C.vanishing_point(bg, bg + [4.0, 0.0])
    assert not side.found and side.code == "no consistent focus"
    for v in (vp, few, st, rnd, side):
        rec = v.as_record()
        assert rec["vp_sigma_px"] is None and rec["vp_confidence"] is None and rec["vp_reason"] == v.reason


def test_vanishing_point_sigma_calibrated(rng):
    """With the noise the model assumes (0.25 px on each endpoint), the 1-sigma radius (the RMS radial error)
    covers the true point about as often as a 2D Gaussian's RMS radius does (63 % isotropic, up to 68 %)."""
    hits, ratios = [], []
    for _ in range(200):
        foe = rng.uniform([200, 100], [440, 260])
        p1, p2, _, _ = radial_scene(rng, n=150, foe=foe, noise=0.25)
        vp = C.vanishing_point(p1, p2)
        assert vp.found
        e = float(np.linalg.norm(vp.point - foe))
        hits.append(e <= vp.sigma)
        ratios.append(vp.sigma / e)
    assert 0.55 <= np.mean(hits) <= 0.85
    assert np.median(ratios) <= 5.0


# ------------------------------------------------------------------------------------------------------------------
# correspondences


def test_match_features_both_methods(scene):
    s, frames, _ = scene
    f1, f2 = frames[T1], frames[T1 + 1]
    lk = C.match_features(f1, f2)
    orb = C.match_features(f1, f2, "orb")
    for m in (lk, orb):
        assert m.pairs.ndim == 3 and m.pairs.shape[1:] == (2, 2) and m.pairs.dtype == np.float64
        assert m.flags.shape == m.good.shape == m.error.shape == (len(m),)
        assert m.good.sum() > 200
        need = C.FLAG_FOUND | C.FLAG_CONSISTENT | C.FLAG_INSIDE
        assert np.all((m.flags[m.good] & need) == need)
        assert np.all(np.isfinite(m.p1)) and np.all(np.isfinite(m.p2))
    assert lk.method == "lk" and lk.params["fb_tol"] == C.LK_DEFAULTS["fb_tol"]
    assert np.all(lk.error[lk.good] <= lk.params["fb_tol"])
    assert orb.geometry_checked and np.all(orb.flags[orb.good] & C.FLAG_GEOMETRY)
    # LK tracks given points, in order
    pts = lk.p1[:10]
    m = C.match_features(f1, f2, points=pts)
    assert np.allclose(m.pairs[:, 0], pts, atol=1e-3)
    # device frames give the same result
    wp = pytest.importorskip("warp")
    md = C.match_features(wp.array(f1, dtype=wp.uint8, device="cpu"), wp.array(f2, dtype=wp.uint8, device="cpu"))
    assert np.array_equal(md.pairs, lk.pairs)


def test_match_features_bad_input():
    blank = np.zeros((60, 80, 3), np.uint8)
    for method in C.METHODS:
        m = C.match_features(blank, blank, method)  # no features: an empty set, not an error
        assert len(m) == 0 and m.pairs.shape == (0, 2, 2)
        assert C.vanishing_point(m).found is False
    with pytest.raises(InputError):
        C.match_features(blank, np.zeros((60, 81, 3), np.uint8))
    with pytest.raises(InputError):
        C.match_features(blank, blank, "sift")
    with pytest.raises(InputError):
        C.match_features(blank, blank, window=3)
    with pytest.raises(InputError):
        C.match_features(blank.astype(np.float32), blank)
    with pytest.raises(InputError):
        C.track([blank])


def test_derotate(scene):
    s, _, _ = scene
    tr = s.truth
    p = np.array([[10.0, 20.0], [480.0, 270.0]])
    assert np.allclose(C.derotate(p, tr.K, np.eye(3)), p)
    R = rel_rot(tr, T1, T1 + GAP)
    assert np.allclose(C.derotate(C.derotate(p, tr.K, R), tr.K, R.T), p)
    # a point at infinity (the road's vanishing point) seen at t2 maps to where the t1 camera sees it
    assert np.allclose(C.derotate(tr.vanishing_point[T1 + GAP][None], tr.K, R)[0], tr.vanishing_point[T1], atol=1e-6)


# ------------------------------------------------------------------------------------------------------------------
# the Fig. 20 mask


def test_mask_agreement(scene, rng):
    p1, p2, _, _ = radial_scene(rng, 100)
    ma = C.mask_agreement(p1, p2, (320.0, 180.0), (360, 640), return_mask=True)
    assert ma.found and ma.share == 1.0 and ma.n_used == ma.n_agree >= 95
    assert ma.outward[ma.agree].all()
    assert ma.mask.shape == (360, 640) and ma.mask.dtype == np.float32
    assert np.all((ma.mask_t1 >= 0) & (ma.mask_t1 < 1)) and np.all((ma.mask_t2 >= 0) & (ma.mask_t2 < 1))
    assert ma.mask[180, 320] == 0  # the mask is zero at its centre (and on the four lines through it)
    # random directions mostly miss the centre
    q2 = p1 + rng.normal(0, 10, p1.shape)
    assert C.mask_agreement(p1, q2, (320.0, 180.0), (360, 640)).share < 0.3
    # a correspondence that jumps across the centre lies on its line but not on one ray
    ma = C.mask_agreement(np.array([[300.0, 180.0]]), np.array([[340.0, 180.0]]), (320.0, 180.0), (360, 640))
    assert ma.distance[0] == 0 and ma.share == 0.0
    # the synthetic scene's static correspondences follow the mask centred at the estimated FOE
    s, frames, labels = scene
    tr = s.truth
    m = C.match_features(frames[T1], frames[T1 + 1])
    q2 = C.derotate(m.p2, tr.K, rel_rot(tr, T1, T1 + 1))
    vp = C.vanishing_point(m.p1, q2)
    ma = C.mask_agreement(m.p1, q2, vp, labels.shape)
    assert ma.found and ma.share > 0.8


# ------------------------------------------------------------------------------------------------------------------
# temporal intersections (Fig. 21)


def test_temporal_intersection_kinds():
    """Exact geometry: a camera translating forward, FOE at the origin; p2 = s p1 with s = Z1 / Z2."""
    f = np.zeros(2)
    a = np.array([100.0, 50.0])   # static, Z1 = 20 -> 19.5
    b = np.array([-80.0, 60.0])   # static at the same depth
    c = np.array([-60.0, 70.0])   # static, farther (Z1 = 40 -> 39.5)
    d = np.array([-90.0, 40.0])   # receding (an overtaking car): Z1 = 20 -> 20.5
    e = np.array([40.0, -30.0])   # at infinity: s = 1
    g = np.array([200.0, 100.0])  # on the line through a and the FOE
    s = {"a": 20 / 19.5, "b": 20 / 19.5, "c": 40 / 39.5, "d": 20 / 20.5, "e": 1.0, "g": 10 / 9.5}
    pts = {"a": a, "b": b, "c": c, "d": d, "e": e, "g": g}
    names = list(pts)
    p1 = np.array([pts[k] for k in names])
    p2 = np.array([f + s[k] * (pts[k] - f) for k in names])
    idx = {k: i for i, k in enumerate(names)}
    pairs = np.array([[idx["a"], idx["b"]], [idx["a"], idx["d"]], [idx["a"], idx["c"]], [idx["a"], idx["e"]],
                      [idx["a"], idx["g"]]])
    ti = C.temporal_intersections(p1, p2, pairs=pairs, tol_px=0.05)
    assert list(ti.kind_names) == ["parallel", "intersecting", "diverging", "undefined", "undefined"]
    # the intersection lies on both lines, between a and d on the t2 segment
    P = ti.point[1]
    for q, r in ((p1[idx["a"]], p1[idx["d"]]), (p2[idx["a"]], p2[idx["d"]])):
        u, v = r - q, P - q
        assert abs(u[0] * v[1] - u[1] * v[0]) / np.linalg.norm(u) < 1e-9
    assert 0 < ti.mu[1] < 1
    # and it is the point of the line where the interpolated inverse time to contact, dt / tau = 1 - 1 / s, is zero
    ia, id_ = 1 - 1 / s["a"], 1 - 1 / s["d"]
    lam = ia / (ia - id_)
    assert np.allclose(P, (1 - lam) * p1[idx["a"]] + lam * p1[idx["d"]], atol=1e-9)
    assert np.isnan(ti.point[0]).all() and np.isnan(ti.mu[0])  # parallel: no intersection
    assert ti.counts == {"undefined": 2, "parallel": 1, "intersecting": 1, "diverging": 1}
    # every pair by default
    assert len(C.temporal_intersections(p1, p2).pairs) == len(names) * (len(names) - 1) // 2
    with pytest.raises(InputError):
        C.temporal_intersections(p1, p2, pairs=np.array([[0, 99]]))
    with pytest.raises(InputError):
        C.temporal_intersections(p1, p2, labels=np.zeros(3, int))


def test_temporal_intersections_synthetic_scene(scene, capsys):
    """Static posts read static, the overtaking car moving (truth labels: the car's features, one object per post)."""
    s, frames, labels = scene
    tr = s.truth
    i2 = T1 + GAP
    R = rel_rot(tr, T1, i2)
    m = C.track([frames[i] for i in range(T1, i2 + 1)])
    pix = np.clip(np.floor(m.p1 + 0.5).astype(int), 0, [labels.shape[1] - 1, labels.shape[0] - 1])
    on_car = labels[pix[:, 1], pix[:, 0]] == LABELS["vehicle"]
    vis, mp, owner = post_tracks(s, frames, T1, i2)
    p1 = np.concatenate([m.p1[on_car], mp.p1])
    p2 = C.derotate(np.concatenate([m.p2[on_car], mp.p2]), tr.K, R)
    lab = np.concatenate([np.zeros(on_car.sum(), int), 1 + owner[mp.good]])
    vp = C.vanishing_point(m.p1, C.derotate(m.p2, tr.K, R))
    ti = C.temporal_intersections(p1, p2, labels=lab, vp=vp)
    v = ti.verdicts()
    posts = [v[k] for k in v if k > 0]
    with capsys.disabled():
        print(f"\ntemporal intersections, frames {T1} -> {i2}: car ({int(on_car.sum())} features) {v[0]}; "
              f"{len(posts)} of {len(vis)} posts: {posts.count('static')} static, {posts.count('moving')} moving, "
              f"{posts.count('undetermined')} undetermined; pairs {ti.counts}")
    assert v[0] == "moving"
    assert "moving" not in posts and posts.count("static") >= 0.75 * len(vis)
    car = next(o for o in ti.objects if o["label"] == 0)
    assert car["intersecting"] > car["parallel"] + car["diverging"]
    # without the vanishing point the majority rule decides: the same here (one car, many posts)
    assert C.temporal_intersections(p1, p2, labels=lab).verdicts()[0] == "moving"


def test_cluster_features(rng):
    a = rng.normal([100, 100], 3, (30, 2))
    b = rng.normal([300, 100], 3, (30, 2))
    c = rng.normal([110, 105], 3, (30, 2))  # next to a, but moving the other way
    p1 = np.concatenate([a, b, c, [[900.0, 900.0]]])
    flow = np.concatenate([np.tile([5.0, 0], (30, 1)), np.tile([5.0, 0], (30, 1)), np.tile([-5.0, 0], (30, 1)),
                           [[0.0, 0.0]]])
    lab = C.cluster_features(p1, p1 + flow)
    assert lab.shape == (91,) and lab.dtype == np.int64
    assert len(set(lab[:30])) == len(set(lab[30:60])) == len(set(lab[60:90])) == 1
    assert len({lab[0], lab[30], lab[60]}) == 3 and lab[90] == -1
    assert (C.cluster_features(np.zeros((0, 2)), np.zeros((0, 2))) == np.zeros(0)).all()


# ------------------------------------------------------------------------------------------------------------------
# near and far


def test_near_far_exact(rng):
    p1, p2, z1, z2 = radial_scene(rng, 50)
    # the synthetic radial scene moved 3 m between t1 and t2: dt = 0.15 s at 20 m/s
    nf = C.near_far(p1, p2, (320.0, 180.0), 0.15, 20.0, min_radius=0.0)
    ok = nf.valid
    assert ok.sum() >= 45  # points within min_growth of no motion drop out
    assert np.allclose(nf.depth[ok], z2[ok], rtol=1e-9) and np.allclose(nf.depth_t1[ok], z1[ok], rtol=1e-9)
    assert np.allclose(nf.tau[ok], z2[ok] / 20.0, rtol=1e-9)
    assert np.array_equal(nf.order, np.flatnonzero(ok)[np.argsort(z2[ok], kind="stable")])
    # receding and still points: no contact, no depth (inf, never NaN)
    q2 = p1 - 0.1 * (p1 - [320.0, 180.0])
    nf = C.near_far(p1, q2, (320.0, 180.0), 0.05, 20.0)
    assert not nf.valid.any() and np.isinf(nf.depth).all() and np.isinf(nf.tau).all() and len(nf.order) == 0
    # the paper's near / far: at equal r, the larger displacement is the nearer point
    d = np.array([[420.0, 180.0], [420.0, 180.0]]), np.array([[430.0, 180.0], [425.0, 180.0]])
    nf = C.near_far(*d, (320.0, 180.0), 0.05, 20.0)
    assert nf.displacement[0] > nf.displacement[1] and nf.depth[0] < nf.depth[1]
    with pytest.raises(InputError):
        C.near_far(p1, p2, (320.0, 180.0), 0.0, 20.0)
    with pytest.raises(InputError):
        C.near_far(p1, p2, (320.0, 180.0), 0.05, -1.0)


def test_near_far_posts_depth_ranking(scene, capsys):
    """The depth ranking of the delineator posts (tracked over 8 frames, FOE estimated) matches the truth."""
    s, frames, _ = scene
    tr = s.truth
    i2 = T1 + GAP
    m = C.match_features(frames[T1], frames[T1 + 1])
    vp = C.vanishing_point(m.p1, C.derotate(m.p2, tr.K, rel_rot(tr, T1, T1 + 1)))
    vis, mp, owner = post_tracks(s, frames, T1, i2)
    nf = C.near_far(mp.pairs[:, 0], C.derotate(mp.pairs[:, 1], tr.K, rel_rot(tr, T1, i2)), vp, GAP / s.fps, s.speed)
    ok = mp.good & nf.valid
    # a post's depth: the median over its tracked points
    est = np.array([np.median(nf.depth[ok & (owner == q)]) if (ok & (owner == q)).any() else np.inf
                    for q in range(len(vis))])
    have = np.isfinite(est)
    truth = tr.post_depth[i2][vis]
    rho = C.spearman(est[have], truth[have])
    rel = np.abs(est[have] / truth[have] - 1)
    with capsys.disabled():
        print(f"\npost depth ranking, frames {T1} -> {i2}: {int(have.sum())} of {len(vis)} posts (< {ZMAX:g} m), "
              f"Spearman {rho:.3f}, depth error median {100 * np.median(rel):.1f} %, max {100 * rel.max():.1f} %")
    assert have.sum() >= 0.75 * len(vis) and have.sum() >= 6
    assert rho >= 0.9


def test_spearman_is_the_stats_one():
    """Spearman's rho lives in relvis_warp.stats (tested there, with and without SciPy); the name stays here."""
    from relvis_warp import stats

    assert C.spearman is stats.spearman


# ------------------------------------------------------------------------------------------------------------------
# the subpackage: one job per module, every name where it was

#: the public names of relvis_warp.correspondence when it was one module, and REASONS, added since
NAMES = ["FLAG_CONSISTENT", "FLAG_FOUND", "FLAG_GEOMETRY", "FLAG_INSIDE", "GEOMETRIES", "INTERSECTION_KINDS",
         "LK_DEFAULTS", "METHODS", "ORB_DEFAULTS", "REASONS", "MaskAgreement", "Matches", "NearFar",
         "TemporalIntersections", "VanishingPoint", "cluster_features", "derotate", "mask_agreement",
         "match_features", "near_far", "spearman", "temporal_intersections", "track", "vanishing_point"]


def test_public_names():
    import importlib

    assert sorted(C.__all__) == sorted(NAMES)
    owners = {}
    for sub in ("matching", "derotation", "vanishing", "masks", "temporal", "clusters", "depth"):
        mod = importlib.import_module(f"relvis_warp.correspondence.{sub}")
        for n in mod.__all__:
            assert getattr(mod, n) is not None
            owners.setdefault(n, sub)
            if n in NAMES:
                assert getattr(C, n) is getattr(mod, n), n
    assert set(NAMES) - set(owners) == {"spearman"}
    # no function shadows a submodule of the same name
    assert not set(C.__all__) & {"matching", "derotation", "vanishing", "masks", "temporal", "clusters", "depth"}


def test_array_results_follow_the_caller(device):
    """derotate and cluster_features return the caller's kind of array (NumPy in, NumPy out; wp.array in,
    wp.array out on its device) and write into out=."""
    import warp as wp

    rng = np.random.default_rng(3)
    K = np.array([[500.0, 0, 320], [0, 500, 180], [0, 0, 1]])
    a = np.array([[0.0, 0.1, 0.0], [-0.1, 0.0, 0.0], [0.0, 0.0, 0.0]])
    R = np.eye(3) + a + a @ a / 2  # not exactly orthogonal: any 3 x 3 works
    p = rng.uniform(0, 300, (40, 2))
    ref = C.derotate(p, K, R)
    assert type(ref) is np.ndarray and ref.dtype == np.float64
    got = C.derotate(wp.array(p, dtype=wp.float64, device=device), K, R)
    assert isinstance(got, wp.array) and str(got.device) == device and got.dtype == wp.float64
    assert np.array_equal(got.numpy(), ref)
    buf = np.zeros((40, 2))
    assert C.derotate(p, K, R, out=buf) is buf and np.array_equal(buf, ref)
    wbuf = wp.zeros((40, 2), dtype=wp.float64, device=device)
    assert C.derotate(wp.array(p, dtype=wp.float32, device=device), K, R, out=wbuf) is wbuf
    assert np.allclose(wbuf.numpy(), ref, atol=1e-3)
    with pytest.raises(TypeError):
        C.derotate(p, K, R, out=np.zeros((40, 2), np.float32))
    with pytest.raises(ValueError):
        C.derotate(p, K, R, out=np.zeros((41, 2)))

    p2 = p + rng.normal(0, 0.1, p.shape)
    lab = C.cluster_features(p, p2, eps=40.0)
    dl = C.cluster_features(wp.array(np.stack([p, p2], 1), dtype=wp.float64, device=device), eps=40.0)
    assert isinstance(dl, wp.array) and dl.dtype == wp.int64 and np.array_equal(dl.numpy(), lab)
    lbuf = np.full(40, 7, np.int64)
    assert C.cluster_features(p, p2, eps=40.0, out=lbuf) is lbuf and np.array_equal(lbuf, lab)
    assert C.cluster_features(C.Matches(np.stack([p, p2], 1), np.zeros(40, np.uint8), np.ones(40, bool),
                                        np.zeros(40), "lk"), eps=40.0).tolist() == lab.tolist()
