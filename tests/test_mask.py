"""The Fig. 14 / Fig. 20 mask and apply_mask against independent NumPy float64 references.

The reference writes Eq. 47's six factors out again (bottom-left read as S = zeta e_zeta, docs/equations.md) and
follows the mask's definition step by step: pixel offset, parabolic or Cartesian coordinates, the surface, the
d-th root of its ratio to the surface at x = y = 1, t / (1 + t). The kernel computes in float64 and writes float32
or uint8, so float32 results are compared with the conftest float32 tolerance and uint8 results exactly against
the rounding rule applied to the kernel's own float32 output (and to within 1 of the reference).
"""

import numpy as np
import pytest
import warp as wp
from conftest import one_thread, poison, tol

from relvis_warp import mask as mk

DEGREE = {"det": 24, "trace": 6, "frobenius": 6}


def ref_factors(p):
    p = np.asarray(p, np.float64)
    S, X, Y, Z = (p[..., i] for i in range(4))
    o = np.zeros_like(S)
    last = [S, -X, -Y, -Z]
    mats = [
        [[o, o, o, Z], [o, X, o, Z], [o, X, Y, Z], last],
        [[o, o, o, Z], [o, o, Y, Z], [o, X, Y, Z], last],
        [[o, X, o, o], [o, X, o, Z], [o, X, Y, Z], last],
        [[o, X, o, o], [o, X, Y, o], [o, X, Y, Z], last],
        [[o, o, Y, o], [o, X, Y, o], [o, X, Y, Z], last],
        [[o, o, Y, o], [o, o, Y, Z], [o, X, Y, Z], last],
    ]
    return [np.stack([np.stack(r, axis=-1) for r in m], axis=-2) for m in mats]


def ref_surface(p, quantity):
    f = ref_factors(p)
    if quantity == "det":
        return np.prod([np.linalg.det(m) for m in f], axis=0)
    P = f[0]
    for m in f[1:]:
        P = P @ m
    if quantity == "trace":
        return np.trace(P, axis1=-2, axis2=-1)
    return np.linalg.norm(P, axis=(-2, -1))


def ref_points(shape, center, form, scale, z, zeta, e):
    h, w = shape
    sx, sy = (scale, scale) if np.ndim(scale) == 0 else scale
    r, c = np.mgrid[0:h, 0:w].astype(np.float64)
    a = (c - np.float64(center[0])) / sx
    b = (r - np.float64(center[1])) / sy
    x, y = (a, b) if form == "cartesian" else (a * b, (b * b - a * a) / 2)
    e = np.asarray(e, np.float64)
    return np.stack(np.broadcast_arrays(zeta * e[0], x * e[1], y * e[2], z * e[3]), -1)


def ref_mask(shape, center, form="parabolic", scale=None, quantity="det", z=1.0, zeta=1.0, e=(1, 1, 1, 1)):
    """Float64 mask and the raw surface f, |f_ref|."""
    if scale is None:
        scale = max(min(shape), 1) / 4.0
    e = np.asarray(e, np.float64)
    f = ref_surface(ref_points(shape, center, form, scale, z, zeta, e), quantity)
    fref = ref_surface(np.array([zeta * e[0], e[1], e[2], z * e[3]]), quantity)
    t = (np.abs(f) / np.abs(fref)) ** (1.0 / DEGREE[quantity])
    return t / (1 + t), f, abs(fref)


def as_u8(m32):
    return np.floor(255.0 * np.asarray(m32, np.float64) + 0.5).astype(np.uint8)


def check_float(got, want):
    assert got.dtype == np.float32 and got.shape == want.shape
    rtol, atol = tol(np.float32)
    np.testing.assert_allclose(got, want, rtol=rtol, atol=atol)
    assert np.all((got >= 0) & (got <= 1))


# -- against the reference --------------------------------------------------------------------------------------


@pytest.mark.parametrize("form", ["parabolic", "cartesian"])
@pytest.mark.parametrize("quantity", ["det", "trace", "frobenius"])
def test_mask_reference(device, dtype, rng, form, quantity):
    shape = (37, 53)
    center = (rng.uniform(-20, 73), rng.uniform(-20, 57))
    scale = tuple(rng.uniform(5, 30, 2))
    z, zeta = rng.uniform(0.5, 2, 2) * rng.choice([-1, 1], 2)
    e = rng.uniform(0.5, 2, 4) * rng.choice([-1, 1], 4)
    c = np.array(center, dtype)  # the centre's dtype: the kernel reads it at that precision
    out = poison(shape, np.float32)
    got = mk.parabolic_mask(shape, c, form=form, scale=scale, quantity=quantity, z=z, zeta=zeta, e=e, out=out,
                            device=device)
    assert got is out
    want, _, _ = ref_mask(shape, c.astype(np.float64), form, scale, quantity, z, zeta, e)
    check_float(got, want)
    u8 = mk.parabolic_mask(shape, c, form=form, scale=scale, quantity=quantity, z=z, zeta=zeta, e=e,
                           out=poison(shape, np.uint8), dtype="uint8", device=device)
    np.testing.assert_array_equal(u8, as_u8(got))
    assert np.abs(u8.astype(int) - np.round(255 * want)).max() <= 1


@pytest.mark.parametrize("shape", [(1, 1), (37, 53), (480, 640)])
def test_mask_sizes(device, rng, shape):
    center = (rng.uniform(0, shape[1]), rng.uniform(0, shape[0]))
    got = mk.parabolic_mask(shape, center, device=device)
    want, _, _ = ref_mask(shape, center)
    check_float(got, want)
    u8 = mk.parabolic_mask(shape, center, dtype=np.uint8, device=device)
    assert u8.dtype == np.uint8 and u8.shape == shape
    np.testing.assert_array_equal(u8, as_u8(got))


def test_mask_empty(device):
    assert mk.parabolic_mask((0, 5), (1.0, 1.0), device=device).shape == (0, 5)
    assert mk.parabolic_mask((4, 0), (1.0, 1.0), dtype="uint8", device=device).shape == (4, 0)


def test_center_outside_and_translation(device, rng):
    """Moving the centre by k columns (or rows) shifts the mask by k: exact, centre inside or outside the image."""
    shape = (37, 53)
    u, v = 20.25, 11.75  # exactly representable, so c - u is exact for either centre
    base = mk.parabolic_mask(shape, (u, v), scale=7.0, device=device)
    for du, dv in [(-40, 0), (60, 0), (0, -25), (0, 50), (-70, 45)]:
        moved = mk.parabolic_mask(shape, (u + du, v + dv), scale=7.0, device=device)
        want, _, _ = ref_mask(shape, (u + du, v + dv), scale=7.0)
        check_float(moved, want)
        h, w = shape
        r0, c0 = max(dv, 0), max(du, 0)
        r1, c1 = min(h + dv, h), min(w + du, w)
        if r0 < r1 and c0 < c1:
            np.testing.assert_array_equal(moved[r0:r1, c0:c1], base[r0 - dv:r1 - dv, c0 - du:c1 - du])
    far = mk.parabolic_mask(shape, (-1e4, 3e4), device=device)
    check_float(far, ref_mask(shape, (-1e4, 3e4))[0])


@pytest.mark.parametrize("quantity", ["det", "trace", "frobenius"])
def test_host_reference_matches_metric_kernel(device, rng, quantity):
    """The normalisation |f_ref| is computed on the host (no CPU launch, so a CUDA-only Warp can build masks): it
    is the same Eq. 47 scalar as the metric kernel's."""
    from relvis_warp import metric_surface

    p = rng.uniform(0.2, 3, (16, 4)) * rng.choice([-1, 1], (16, 4))
    host = np.array([mk._host_surface(q, quantity) for q in p])
    np.testing.assert_allclose(host, metric_surface(p, quantity, device=device), rtol=1e-12, atol=0)
    np.testing.assert_allclose(host, ref_surface(p, quantity), rtol=1e-12, atol=0)


# -- properties that follow from the definition -----------------------------------------------------------------


@pytest.mark.parametrize("quantity", ["det", "trace", "frobenius"])
def test_parabolic_point_symmetry(device, quantity):
    """(a, b) -> (-a, -b) leaves x = a b and y = (b^2 - a^2)/2 unchanged: a 180 degree symmetry for any quantity."""
    for shape in [(37, 53), (480, 640), (1, 1)]:
        h, w = shape
        m = mk.parabolic_mask(shape, ((w - 1) / 2, (h - 1) / 2), quantity=quantity, device=device)
        np.testing.assert_array_equal(m, m[::-1, ::-1])


@pytest.mark.parametrize("form", ["parabolic", "cartesian"])
def test_det_mirror_symmetries(device, form):
    """With det (-(S X Y Z)^6) the mask is even in x and in y: mirrors about the centre's row and column, and (square
    scale) the transpose about the centre."""
    shape = (41, 41)
    m = mk.parabolic_mask(shape, (20.0, 20.0), form=form, scale=6.0, device=device)
    np.testing.assert_allclose(m, m[:, ::-1], rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(m, m[::-1, :], rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(m, m.T, rtol=1e-6, atol=1e-7)
    m2 = mk.parabolic_mask((37, 53), (26.0, 18.0), form=form, scale=(4.0, 9.0), device=device)
    np.testing.assert_allclose(m2, m2[::-1, :], rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(m2, m2[:, ::-1], rtol=1e-6, atol=1e-7)


def test_det_zero_lines(device):
    """Parabolic det: zero on the four lines through the centre (a = 0, b = 0, b = +-a); Cartesian: on two."""
    n = 31
    k = np.arange(n)
    m = mk.parabolic_mask((n, n), (15.0, 15.0), device=device)
    assert np.all(m[15, :] == 0) and np.all(m[:, 15] == 0)
    assert np.all(m[k, k] == 0) and np.all(m[k, n - 1 - k] == 0)
    off = np.ones((n, n), bool)
    off[15, :] = off[:, 15] = False
    off[k, k] = off[k, n - 1 - k] = False
    assert np.all(m[off] > 0)
    c = mk.parabolic_mask((n, n), (15.0, 15.0), form="cartesian", device=device)
    assert np.all(c[15, :] == 0) and np.all(c[:, 15] == 0) and np.all(c[k[k != 15], k[k != 15]] > 0)


def test_det_independent_of_z_zeta_e(device, rng):
    """det = product of the six path determinants: S, Z and the e's cancel in |f| / |f_ref|."""
    shape = (37, 53)
    base = mk.parabolic_mask(shape, (30.5, 10.0), device=device)
    for _ in range(3):
        z, zeta = rng.uniform(0.1, 5, 2) * rng.choice([-1, 1], 2)
        e = rng.uniform(0.1, 5, 4) * rng.choice([-1, 1], 4)
        np.testing.assert_allclose(mk.parabolic_mask(shape, (30.5, 10.0), z=z, zeta=zeta, e=e, device=device), base,
                                   rtol=1e-6, atol=1e-7)


def test_reference_level_is_one_half(device):
    """Cartesian: the pixel at offset (scale, scale) is the point x = y = 1, where |f| = |f_ref| and m = 1/2."""
    for quantity in ["det", "trace", "frobenius"]:
        m = mk.parabolic_mask((30, 30), (4.0, 6.0), form="cartesian", scale=10.0, quantity=quantity, z=0.7,
                              zeta=1.3, device=device)
        assert m[16, 14] == pytest.approx(0.5, abs=1e-7)


def test_threshold_is_a_level_set_of_eq47(device, rng):
    shape = (37, 53)
    center = (rng.uniform(0, 53), rng.uniform(0, 37))
    graded = mk.parabolic_mask(shape, center, device=device)
    _, f, fref = ref_mask(shape, center)
    for thr in [0.0, 0.1, 0.25, 0.4, 1.0]:
        b = mk.parabolic_mask(shape, center, threshold=thr, device=device)
        assert b.dtype == np.float32
        np.testing.assert_array_equal(b, (graded.astype(np.float64) >= thr).astype(np.float32))
        np.testing.assert_array_equal(mk.parabolic_mask(shape, center, threshold=thr, dtype="uint8", device=device),
                                      255 * (graded.astype(np.float64) >= thr).astype(np.uint8))
        if 0 < thr < 1:
            level = (thr / (1 - thr)) ** 24 * fref
            clear = np.abs(np.abs(f) / level - 1) > 1e-3  # away from the boundary, where float32 decides
            np.testing.assert_array_equal(b[clear] == 1, np.abs(f[clear]) >= level)
    assert np.all(mk.parabolic_mask(shape, center, threshold=0.0, device=device) == 1)
    assert np.all(mk.parabolic_mask(shape, center, threshold=1.0, device=device) == 0)


def test_invert(device, rng):
    shape = (37, 53)
    center = (rng.uniform(0, 53), rng.uniform(0, 37))
    want, _, _ = ref_mask(shape, center)
    inv = mk.parabolic_mask(shape, center, invert=True, device=device)
    check_float(inv, 1 - want)
    b = mk.parabolic_mask(shape, center, invert=True, threshold=0.7, device=device)
    np.testing.assert_array_equal(b, (inv.astype(np.float64) >= 0.7).astype(np.float32))


# -- device centres and array kinds -----------------------------------------------------------------------------


def test_device_center(device, dtype):
    c = wp.array(np.array([20.5, 9.25], dtype), device=device)
    m = mk.parabolic_mask((37, 53), c)
    assert isinstance(m, wp.array) and m.dtype == wp.float32 and m.shape == (37, 53)
    np.testing.assert_array_equal(m.numpy(), mk.parabolic_mask((37, 53), (20.5, 9.25), device=device))
    # graph-safe: a non-finite device centre is not checked; it gives NaN (float32) and 0 (uint8)
    bad = wp.array(np.array([np.nan, 3.0], dtype), device=device)
    assert np.isnan(mk.parabolic_mask((4, 5), bad).numpy()).all()
    assert (mk.parabolic_mask((4, 5), bad, dtype="uint8").numpy() == 0).all()
    assert (mk.parabolic_mask((4, 5), bad, threshold=0.5).numpy() == 0).all()


# -- bad input ----------------------------------------------------------------------------------------------------


def test_bad_mask_arguments():
    ok = {"shape": (4, 5), "center": (1.0, 2.0)}
    for shape in [(2,), (2, 3, 4), (-1, 2), (2.5, 3), "ab"]:
        with pytest.raises(ValueError, match="shape"):
            mk.parabolic_mask(shape, (0.0, 0.0), device="cpu")
    for center, err in [((1.0, 2.0, 3.0), ValueError), ((np.nan, 1.0), ValueError), ((1.0, np.inf), ValueError),
                        (np.ones((2, 2)), ValueError), (np.array([True, False]), TypeError),
                        (["a", "b"], TypeError)]:
        with pytest.raises(err, match="center"):
            mk.parabolic_mask((4, 5), center, device="cpu")
    for scale, err in [(0.0, ValueError), (-2.0, ValueError), (np.nan, ValueError), ((1.0, 0.0), ValueError),
                       ((1.0, 2.0, 3.0), ValueError), ("x", TypeError)]:
        with pytest.raises(err, match="scale"):
            mk.parabolic_mask(**ok, scale=scale, device="cpu")
    for name in ["z", "zeta"]:
        with pytest.raises(ValueError, match=f"{name}: must be finite"):
            mk.parabolic_mask(**ok, **{name: np.nan}, device="cpu")
        with pytest.raises(TypeError, match=f"{name}: expected a real number"):
            mk.parabolic_mask(**ok, **{name: "1"}, device="cpu")
    with pytest.raises(ValueError, match=r"e: expected shape \(4,\)"):
        mk.parabolic_mask(**ok, e=(1.0, 1.0, 1.0), device="cpu")
    with pytest.raises(ValueError, match=r"e: expected shape \(4,\)"):
        mk.parabolic_mask(**ok, e=np.ones((2, 4)), device="cpu")
    with pytest.raises(ValueError, match="e: must be finite"):
        mk.parabolic_mask(**ok, e=(1.0, np.nan, 1.0, 1.0), device="cpu")
    for kw in [{"zeta": 0.0}, {"z": 0.0}, {"e": (1.0, 0.0, 1.0, 1.0)}]:
        with pytest.raises(ValueError, match=r"z, zeta, e: the Eq. 47 surface \(det\) is -?0\.0 at the reference"):
            mk.parabolic_mask(**ok, **kw, device="cpu")
    with pytest.raises(ValueError, match="form: expected one of"):
        mk.parabolic_mask(**ok, form="polar", device="cpu")
    with pytest.raises(ValueError, match="quantity: expected one of"):
        mk.parabolic_mask(**ok, quantity="norm", device="cpu")
    for thr, err in [(-0.1, ValueError), (1.5, ValueError), (np.nan, ValueError), ("0.5", TypeError)]:
        with pytest.raises(err, match="threshold"):
            mk.parabolic_mask(**ok, threshold=thr, device="cpu")
    for dt in ["float64", np.int16, "rgb"]:
        with pytest.raises(TypeError, match="dtype: expected float32 or uint8"):
            mk.parabolic_mask(**ok, dtype=dt, device="cpu")
    with pytest.raises(ValueError, match=r"out: expected shape \(4, 5\)"):
        mk.parabolic_mask(**ok, out=np.empty((5, 4), np.float32), device="cpu")
    with pytest.raises(TypeError, match="out: expected dtype uint8"):
        mk.parabolic_mask(**ok, dtype="uint8", out=np.empty((4, 5), np.float32), device="cpu")


# -- apply_mask ---------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("channels", [None, 1, 3, 4])
def test_apply_mask_uint8(device, rng, channels):
    shape = (37, 53) if channels is None else (37, 53, channels)
    img = rng.integers(0, 256, shape, dtype=np.uint8)
    m = rng.integers(0, 256, (37, 53), dtype=np.uint8)
    m[0, :] = 0
    m[1, :] = 255
    out = poison(shape, np.uint8)
    got = mk.apply_mask(img, m, out=out, device=device)
    assert got is out and got.dtype == np.uint8
    mm = m if channels is None else m[..., None]
    want = np.floor(img.astype(np.float64) * mm / 255 + 0.5).astype(np.uint8)  # round(a m / 255), never a tie
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(got[0], 0)
    np.testing.assert_array_equal(got[1], img[1])


@pytest.mark.parametrize("mdt", [np.float32, np.float64])
def test_apply_mask_float(device, rng, mdt):
    img = rng.integers(0, 256, (37, 53, 3), dtype=np.uint8)
    m = rng.uniform(-0.2, 1.2, (37, 53)).astype(mdt)
    m[0, :3] = [np.nan, 0.5, 1.0]
    got = mk.apply_mask(img, m, device=device)
    w = np.nan_to_num(np.clip(m.astype(np.float64), 0, 1), nan=0.0)
    np.testing.assert_array_equal(got, np.floor(img * w[..., None] + 0.5).astype(np.uint8))
    assert np.all(got[0, 0] == 0) and np.all(got[0, 2] == img[0, 2])


def test_apply_mask_with_parabolic_mask(device, rng):
    """The Fig. 20 use: a superimposed frame seen through the (inverted, binary) mask around its vanishing point."""
    frame = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
    lines = mk.parabolic_mask((48, 64), (31.0, 20.0), invert=True, threshold=0.9, dtype="uint8", device=device)
    seen = mk.apply_mask(frame, lines, device=device)
    on = lines == 255
    assert on[20, :].all() and on[:, 31].all()  # the zero lines through the vanishing point are kept
    np.testing.assert_array_equal(seen[on], frame[on])
    np.testing.assert_array_equal(seen[~on], 0)


def test_apply_mask_strided_and_warp(device, rng):
    big = rng.integers(0, 256, (40, 60, 3), dtype=np.uint8)
    img = big[::2, ::3]
    m = rng.integers(0, 256, (20, 20), dtype=np.uint8)
    want = ((img.astype(np.int32) * m[..., None] + 127) // 255).astype(np.uint8)
    np.testing.assert_array_equal(mk.apply_mask(img, m, device=device), want)
    wi = wp.array(np.ascontiguousarray(img), device=device)
    wm = wp.array(m, device=device)
    got = mk.apply_mask(wi, wm)
    assert isinstance(got, wp.array) and got.dtype == wp.uint8 and got.shape == (20, 20, 3)
    np.testing.assert_array_equal(got.numpy(), want)


def test_apply_mask_bad_input():
    img = np.zeros((4, 5, 3), np.uint8)
    with pytest.raises(TypeError, match="image: expected uint8"):
        mk.apply_mask(img.astype(np.float32), np.zeros((4, 5), np.uint8), device="cpu")
    with pytest.raises(ValueError, match=r"image: expected shape \(H, W\) or \(H, W, C\)"):
        mk.apply_mask(np.zeros((2, 4, 5, 3), np.uint8), np.zeros((4, 5), np.uint8), device="cpu")
    with pytest.raises(ValueError, match=r"mask: expected shape \(4, 5\)"):
        mk.apply_mask(img, np.zeros((5, 4), np.uint8), device="cpu")
    with pytest.raises(ValueError, match=r"mask: expected shape \(4, 5\)"):
        mk.apply_mask(img, np.zeros((4, 5, 1), np.uint8), device="cpu")
    with pytest.raises(TypeError, match="mask: expected uint8, float32 or float64"):
        mk.apply_mask(img, np.zeros((4, 5), np.int16), device="cpu")
    with pytest.raises(ValueError, match=r"out: expected shape \(4, 5, 3\)"):
        mk.apply_mask(img, np.zeros((4, 5), np.uint8), out=np.zeros((4, 5), np.uint8), device="cpu")
    assert mk.apply_mask(np.zeros((0, 5, 3), np.uint8), np.zeros((0, 5), np.uint8), device="cpu").shape == (0, 5, 3)


# -- CPU bands ----------------------------------------------------------------------------------------------------
# CPU calls run bands of rows side by side; each pixel depends on its (row, column) only, so every thread count
# (7 divides none of these heights) and every cut (tiny bands: a few rows each) gives the one-launch bytes.


@pytest.fixture(params=[1, None], ids=["tiny-bands", "default-bands"])
def band_values(request, monkeypatch):
    if request.param is not None:
        monkeypatch.setattr(mk, "CPU_BAND_VALUES", request.param)
    return mk.CPU_BAND_VALUES



@pytest.mark.requires_cpu
@pytest.mark.parametrize("shape", [(1, 1), (2, 301), (37, 53), (241, 317)], ids=lambda s: "x".join(map(str, s)))
@pytest.mark.parametrize("form", ["parabolic", "cartesian"])
def test_mask_bands_bit_identical(cpu_threads, band_values, rng, shape, form):
    center = (rng.uniform(0, shape[1]), rng.uniform(0, shape[0]))
    kw = dict(form=form, scale=(7.5, 5.25), invert=True)
    want = one_thread(lambda: mk.parabolic_mask(shape, center, device="cpu", **kw))
    out = poison(shape, np.float32)
    assert mk.parabolic_mask(shape, center, out=out, device="cpu", **kw) is out
    np.testing.assert_array_equal(out, want)
    check_float(out, 1 - ref_mask(shape, center, form, (7.5, 5.25))[0])
    u8 = mk.parabolic_mask(shape, center, dtype="uint8", threshold=0.5, device="cpu", **kw)
    np.testing.assert_array_equal(u8, one_thread(lambda: mk.parabolic_mask(shape, center, dtype="uint8",
                                                                           threshold=0.5, device="cpu", **kw)))


@pytest.mark.requires_cpu
@pytest.mark.parametrize("channels", [None, 1, 3, 4])
@pytest.mark.parametrize("hw", [(1, 1), (37, 53), (241, 317)], ids=lambda s: "x".join(map(str, s)))
def test_apply_mask_bands_exact(cpu_threads, band_values, rng, channels, hw):
    shape = hw if channels is None else hw + (channels,)
    img = rng.integers(0, 256, shape, dtype=np.uint8)
    m8 = rng.integers(0, 256, hw, dtype=np.uint8)
    mf = rng.uniform(-0.2, 1.2, hw).astype(np.float32)
    out = poison(shape, np.uint8)
    assert mk.apply_mask(img, m8, out=out, device="cpu") is out
    mm = m8 if channels is None else m8[..., None]
    np.testing.assert_array_equal(out, np.floor(img.astype(np.float64) * mm / 255 + 0.5).astype(np.uint8))
    w = np.clip(mf.astype(np.float64), 0, 1)
    w = w if channels is None else w[..., None]
    np.testing.assert_array_equal(mk.apply_mask(img, mf, device="cpu"), np.floor(img * w + 0.5).astype(np.uint8))
