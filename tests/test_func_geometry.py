"""The geometry device functions (kernels/func_geometry.py) called per element inside test kernels, float32 and
float64, against the batch API: bit for bit where the batch kernel calls the same function, else within the stated
tolerances. Outputs start as a sentinel no function returns, so an element left unwritten (or a NaN case) shows."""

import numpy as np
import warp as wp
from conftest import tol
from relvis_warp.kernels import func_geometry as fg
from test_lorentz import random_beta

import relvis_warp as rv
from relvis_warp import camera, frames, rotation

SENTINEL = -12345.0  # finite, never a rotation entry, pixel, factor or lambda below
NAMES = ("rotation_xy", "rotation_xz", "rotation_yz", "rotation_zeta_z", "rotation_zeta_y", "rotation_zeta_x")
PLANE_OF = {n: n.removeprefix("rotation_") for n in NAMES}
_KERNELS = {}


def _build(T):
    v3 = wp.types.vector(3, T)
    v4 = wp.types.vector(4, T)
    m33 = wp.types.matrix((3, 3), T)
    m34 = wp.types.matrix((3, 4), T)
    m44 = wp.types.matrix((4, 4), T)
    sfx = T.__name__

    # one kernel for the six planes: each function per element, written to its own slot
    @wp.kernel(enable_backward=False, name=f"planes_{sfx}")
    def planes(a: wp.array(dtype=T), out: wp.array2d(dtype=m44)):
        i = wp.tid()
        out[0, i] = fg.rotation_xy(a[i])
        out[1, i] = fg.rotation_xz(a[i])
        out[2, i] = fg.rotation_yz(a[i])
        out[3, i] = fg.rotation_zeta_z(a[i])
        out[4, i] = fg.rotation_zeta_y(a[i])
        out[5, i] = fg.rotation_zeta_x(a[i])

    @wp.kernel(enable_backward=False, name=f"rot4_{sfx}")
    def rot4(ang: wp.array2d(dtype=T), x: wp.array(dtype=v4), m: wp.array(dtype=m44), y: wp.array(dtype=v4)):
        i = wp.tid()
        m[i] = fg.rotation4d(ang[i, 0], ang[i, 1], ang[i, 2], ang[i, 3], ang[i, 4], ang[i, 5])
        y[i] = fg.rotate4d(x[i], ang[i, 0], ang[i, 1], ang[i, 2], ang[i, 3], ang[i, 4], ang[i, 5])

    @wp.kernel(enable_backward=False, name=f"temporal_{sfx}")
    def temporal(ang: wp.array2d(dtype=T), beta: wp.array(dtype=v3), a: wp.array(dtype=v3), f: wp.array(dtype=T)):
        i = wp.tid()
        a[i] = fg.temporal_angles(ang[i, 0], ang[i, 1], ang[i, 2], beta[i])
        f[i] = fg.temporal_factor(beta[i])

    @wp.kernel(enable_backward=False, name=f"intrinsic_{sfx}")
    def intrinsic(p: wp.array2d(dtype=T), out: wp.array(dtype=m33)):
        i = wp.tid()
        out[i] = fg.intrinsic_matrix(p[i, 0], p[i, 1], p[i, 2], p[i, 3], p[i, 4])

    @wp.kernel(enable_backward=False, name=f"project_{sfx}")
    def project(M: wp.array(dtype=m34), X: wp.array(dtype=v3), out: wp.array(dtype=v3)):
        i = wp.tid()
        out[i] = fg.project(M[i], X[i])

    @wp.kernel(enable_backward=False, name=f"eq55_{sfx}")
    def eq55(s: wp.array2d(dtype=T), out: wp.array(dtype=T)):
        i = wp.tid()
        out[i] = fg.eq55_lambda(s[i, 0], s[i, 1], s[i, 2])

    @wp.kernel(enable_backward=False, name=f"eq56_{sfx}")
    def eq56(lam: wp.array(dtype=T), out: wp.array2d(dtype=wp.uint8)):
        m, v = wp.tid()
        out[m, v] = fg.eq56_value(v, lam[m])

    return dict(planes=planes, rot4=rot4, temporal=temporal, intrinsic=intrinsic, project=project, eq55=eq55,
                eq56=eq56)


def kern(dtype, name):
    T = wp.float32 if np.dtype(dtype) == np.float32 else wp.float64
    if T not in _KERNELS:
        _KERNELS[T] = _build(T)
    return _KERNELS[T][name]


def _wp_array(x, vec, dtype, device):
    T = wp.float32 if np.dtype(dtype) == np.float32 else wp.float64
    typ = wp.types.vector(vec, T) if isinstance(vec, int) else wp.types.matrix(vec, T)
    return wp.array(np.ascontiguousarray(x, dtype=dtype), dtype=typ, device=device)


def _scal(x, dtype, device):
    return wp.array(np.ascontiguousarray(x, dtype=dtype), device=device)


def _out(shape, vec, dtype, device):
    T = wp.float32 if np.dtype(dtype) == np.float32 else wp.float64
    typ = T if vec is None else (wp.types.vector(vec, T) if isinstance(vec, int) else wp.types.matrix(vec, T))
    inner = () if vec is None else ((vec,) if isinstance(vec, int) else vec)
    return wp.array(np.full(shape + inner, SENTINEL, dtype=dtype), dtype=typ, device=device)


def _angles(rng, n, dtype):
    a = rng.uniform(-np.pi, np.pi, size=(n, 6)).astype(dtype)
    a[:4] = a[:4] * 20  # well outside [-pi, pi] too
    a[4, 2] = 0.0
    a[5, 0] = -0.0
    return a


def test_plane_rotations(device, dtype, rng):
    n = 64
    a = rng.uniform(-4 * np.pi, 4 * np.pi, size=n).astype(dtype)
    a[:3] = [0.0, -0.0, np.pi]
    out = _out((6, n), (4, 4), dtype, device)
    wp.launch(kern(dtype, "planes"), dim=n, inputs=[_scal(a, dtype, device), out], device=device)
    got = out.numpy()
    for k, name in enumerate(NAMES):
        # the batch kernel calls the same plane formula (with runtime plane indices)
        want = rotation.plane_rotation(PLANE_OF[name], a, device=device)
        np.testing.assert_array_equal(got[k], np.asarray(want), err_msg=name)
        assert got[k].dtype == dtype


def test_plane_rotations_of_nan_and_inf(device, dtype):
    a = np.array([np.nan, np.inf, -np.inf], dtype=dtype)
    out = _out((6, 3), (4, 4), dtype, device)
    wp.launch(kern(dtype, "planes"), dim=3, inputs=[_scal(a, dtype, device), out], device=device)
    got = out.numpy()
    for k, name in enumerate(NAMES):
        a_, b_, _ = fg.PLANES[PLANE_OF[name]]
        block = got[k][:, [a_, a_, b_, b_], [a_, b_, a_, b_]]
        assert np.isnan(block).all(), name
        rest = np.ones((4, 4), bool)
        rest[np.ix_([a_, b_], [a_, b_])] = False
        np.testing.assert_array_equal(got[k][:, rest], np.broadcast_to(np.eye(4)[rest], (3, rest.sum())))


def test_rotation4d_and_rotate4d(device, dtype, rng):
    n = 80
    a = _angles(rng, n, dtype)
    x = rng.normal(size=(n, 4)).astype(dtype) * 10
    m = _out((n,), (4, 4), dtype, device)
    y = _out((n,), 4, dtype, device)
    wp.launch(kern(dtype, "rot4"), dim=n, inputs=[_scal(a, dtype, device), _wp_array(x, 4, dtype, device), m, y],
              device=device)
    cols = [a[:, k] for k in range(6)]
    # same functions: the batch Eq. 28 product and the per-vector-angle rotate4d, bit for bit
    np.testing.assert_array_equal(m.numpy(), np.asarray(rotation.rotation4d(*cols, device=device)))
    np.testing.assert_array_equal(y.numpy(), np.asarray(rotation.rotate4d(x, *cols, device=device)))
    # one angle set for the batch: the batch applies the matrix instead of the planes, equal within rounding
    rtol, atol = tol(dtype)
    one = rotation.rotate4d(x, *(c[7] for c in cols), device=device)
    y1 = _out((n,), 4, dtype, device)
    m1 = _out((n,), (4, 4), dtype, device)
    wp.launch(kern(dtype, "rot4"), dim=n, inputs=[_scal(np.repeat(a[7:8], n, axis=0), dtype, device),
                                               _wp_array(x, 4, dtype, device), m1, y1], device=device)
    np.testing.assert_allclose(y1.numpy(), np.asarray(one), rtol=rtol, atol=atol * 10)


def test_rotate4d_of_nan(device, dtype):
    a = np.zeros((2, 6), dtype=dtype)
    a[0, 3] = np.nan
    x = np.array([[1, 2, 3, 4], [np.nan, 0, 0, 0]], dtype=dtype)
    m = _out((2,), (4, 4), dtype, device)
    y = _out((2,), 4, dtype, device)
    wp.launch(kern(dtype, "rot4"), dim=2, inputs=[_scal(a, dtype, device), _wp_array(x, 4, dtype, device), m, y],
              device=device)
    assert np.isnan(y.numpy()[0, [0, 3]]).all() and np.isnan(y.numpy()[1, 0])
    assert np.isnan(m.numpy()[0]).any() and not np.isnan(m.numpy()[1]).any()


def test_temporal_angles_and_factor(device, dtype, rng):
    n = 64
    a = _angles(rng, n, dtype)[:, :3]
    beta = random_beta(rng, n, vmax=0.999).astype(dtype)
    beta[0] = 0.0
    beta[1] = [1.0, 0.0, 0.0]  # |beta| = 1
    beta[2] = [np.nan, 0.0, 0.0]
    beta[3] = [0.0, np.inf, 0.0]
    beta[4] = [0.8, 0.7, 0.0]  # |beta| > 1
    ang = _out((n,), 3, dtype, device)
    fac = _out((n,), None, dtype, device)
    wp.launch(kern(dtype, "temporal"), dim=n,
              inputs=[_scal(a, dtype, device), _wp_array(beta, 3, dtype, device), ang, fac], device=device)
    want_a = rotation.temporal_angles(a[:, 0], a[:, 1], a[:, 2], beta, check=False, device=device)
    want_f = rotation.temporal_factor(beta, check=False, device=device)
    np.testing.assert_array_equal(ang.numpy(), np.asarray(want_a))
    np.testing.assert_array_equal(fac.numpy(), np.asarray(want_f))
    assert np.isnan(ang.numpy()[1:5]).all() and np.isnan(fac.numpy()[1:5]).all()
    np.testing.assert_array_equal(ang.numpy()[0], a[0])
    assert fac.numpy()[0] == 1.0


def _intrinsic_params(rng, n, dtype):
    p = np.stack([rng.uniform(100, 3000, n), rng.uniform(100, 3000, n), rng.uniform(0, 1920, n),
                  rng.uniform(0, 1080, n), rng.normal(0, 2, n)], axis=-1).astype(dtype)
    p[0, 0] = 0.0
    p[1, 1] = -5.0
    p[2, 2] = np.nan
    p[3, 4] = np.inf
    p[4, 0] = np.inf
    p[5, 4] = 0.0
    return p


def test_intrinsic_matrix(device, dtype, rng):
    n = 48
    p = _intrinsic_params(rng, n, dtype)
    out = _out((n,), (3, 3), dtype, device)
    wp.launch(kern(dtype, "intrinsic"), dim=n, inputs=[_scal(p, dtype, device), out], device=device)
    want = camera.intrinsics_from_pixels(*(p[:, k] for k in range(5)), check=False, device=device)
    np.testing.assert_array_equal(out.numpy(), np.asarray(want))
    assert np.isnan(out.numpy()[:5]).all() and not np.isnan(out.numpy()[5:]).any()


def test_project(device, dtype, rng):
    n = 96
    K = np.asarray(camera.intrinsics_from_pixels(*(_intrinsic_params(rng, n, np.float64)[:, k] for k in range(5)),
                                                 check=False, device="cpu"))
    K[:6] = np.eye(3) * [800, 800, 1] + [[0, 0, 320], [0, 0, 240], [0, 0, 0]]
    R = np.asarray(rv.rotation4d(*(rng.uniform(-0.3, 0.3, (6, n)) * [[1], [1], [1], [0], [0], [0]]),
                                 device="cpu"))[:, 1:, 1:]
    t = rng.normal(size=(n, 3))
    M = np.asarray(camera.projection(K, R, t, device="cpu")).astype(dtype)
    X = (rng.normal(size=(n, 3)) * [2, 2, 4] + [0, 0, 6]).astype(dtype)
    M[6] = M[10] = np.eye(3, 4)
    X[6] = [1.0, 1.0, 0.0]  # depth exactly 0
    X[10] = [0.5, 0.5, -1.0]  # behind
    X[7] = np.nan
    X[8, 0] = np.inf
    M[9, 2, 3] = -1e6  # far behind
    out = _out((n,), 3, dtype, device)
    wp.launch(kern(dtype, "project"), dim=n,
              inputs=[_wp_array(M, (3, 4), dtype, device), _wp_array(X, 3, dtype, device), out], device=device)
    got = out.numpy()
    uv, valid = camera.project_points(M, X, return_valid=True, device=device)
    # the batch kernel calls project: the same pixels bit for bit, NaN exactly where it flags a point invalid
    np.testing.assert_array_equal(got[:, :2], np.asarray(uv))
    np.testing.assert_array_equal(np.isnan(got[:, 2]), np.asarray(valid) == 0)
    assert np.isnan(got[6:11]).all()
    ok = np.asarray(valid) == 1
    assert ok.sum() > n // 2
    # depth: h[2] of the NumPy float64 product of the same (dtype) inputs
    h2 = np.einsum("nc,nc->n", M[:, 2, :3].astype(np.float64), X.astype(np.float64)) + M[:, 2, 3]
    rtol, atol = tol(dtype)
    np.testing.assert_allclose(got[ok, 2], h2[ok], rtol=rtol, atol=atol * 10)
    assert (got[ok, 2] > 0).all()


def ref_eq55(s):
    s = s.astype(np.float64)
    sp, sc, scale = s[:, 0], s[:, 1], s[:, 2]
    with np.errstate(all="ignore"):
        lam = scale * (1.0 - (sp - sc) / (sp + sc))
    bad = ~(np.isfinite(s).all(axis=1)) | (sp + sc == 0)
    return np.where(bad, np.nan, lam), (sp - sc) / np.where(bad, 1.0, sp + sc)


def test_eq55_lambda(device, dtype, rng):
    n = 200
    s = np.stack([rng.uniform(-20, 20, n), rng.uniform(-20, 20, n), 128 / rng.uniform(1, 40, n)], axis=-1).astype(dtype)
    s[0, :2] = [3.0, -3.0]  # den = 0
    s[1, :2] = [0.0, 0.0]
    s[2, 0] = np.nan
    s[3, 1] = np.inf
    s[4, 2] = np.inf
    s[5, :2] = [2.0, 2.0]  # r = 0: lambda = scale
    out = _out((n,), None, dtype, device)
    wp.launch(kern(dtype, "eq55"), dim=n, inputs=[_scal(s, dtype, device), out], device=device)
    got = out.numpy()
    want, r = ref_eq55(s)
    assert np.isnan(got[:5]).all() and np.isnan(want[:5]).all()
    assert got[5] == s[5, 2]
    if dtype == np.float64:
        # no multiply-add in the formula: NumPy's float64 rounds each operation the same way
        np.testing.assert_array_equal(got, want)
    else:
        # float32: a few roundings of r (relative) and of 1 - r (absolute), scaled
        err = np.abs(got[5:].astype(np.float64) - want[5:])
        bound = 8 * np.finfo(np.float32).eps * s[5:, 2].astype(np.float64) * (1 + np.abs(r[5:]))
        assert (err <= bound).all(), float(np.max(err / bound))


def test_eq55_formula_is_the_batch_intensity(device, rng):
    # the batch intensity (finite samples, den != 0, lambda in range) is the same formula
    n = 64
    sp = rng.uniform(1, 20, n)
    sc = sp * rng.uniform(0.5, 1.5, n)
    s = np.stack([sp, sc, np.full(n, 4.0)], axis=-1)
    out = _out((n,), None, np.float64, device)
    wp.launch(kern(np.float64, "eq55"), dim=n, inputs=[_scal(s, np.float64, device), out], device=device)
    want = frames.sensor_intensity(sp, sc, delta=32.0, device=device)
    np.testing.assert_array_equal(out.numpy(), np.asarray(want))


def test_eq56_value(device, dtype, rng):
    lam = np.concatenate([rng.uniform(0, 255, 20), np.arange(0, 256, 17), [108, 0, 255, -3.5, 300, np.nan, np.inf,
                                                                            -np.inf]]).astype(dtype)
    m = lam.size
    out = wp.array(np.full((m, 256), 0xEA, dtype=np.uint8), device=device)
    wp.launch(kern(dtype, "eq56"), dim=(m, 256), inputs=[_scal(lam, dtype, device), out], device=device)
    # the table kernel calls the same function; a float32 lambda widens exactly, so its table is float64's
    want = frames.sensor_lut(lam.astype(np.float64), out_of_range=None, device=device)
    np.testing.assert_array_equal(out.numpy(), np.asarray(want))
    assert (out.numpy()[-3:] == 0).all()
    assert out.numpy()[np.flatnonzero(lam == 108)[0], 215] == 213  # the tie 212.5 rounds half up


def test_one_function_per_name():
    # both dtypes resolve through one Function per public name; sensor_map's Eq. 56 is the same object
    from relvis_warp.kernels import sensor_map

    assert sensor_map.map_value is fg.eq56_value
    for name in fg.__all__:
        f = getattr(fg, name)
        assert type(f).__name__ == "Function", name
        assert len(f.user_overloads) == 2, name
        assert f.__doc__ and "Args:" in f.__doc__ and "Returns:" in f.__doc__ and "Raises:" in f.__doc__, name
