"""Camera intrinsics and projections (Eq. 49-54) against independent NumPy float64 references.

The references are written here from the paper's definitions (K of Eq. 49 with fx = F/px, fy = F/py of Eq. 50,
M = K [R | T] of Eq. 51, the pinhole division by depth) and from the project's reading of ``K . chi`` as
``diag(1, K)`` on ``[zeta, x, y, z]`` (docs/equations.md). Errors are measured against the magnitude a quantity can
have (the entries of ``|A| |B|`` for a product), with the conftest tolerances ``tol(dtype)``.
"""

import json
import os
import re

import numpy as np
import pytest
import test_lorentz
import warp as wp
from conftest import DATA, one_thread, poison, tol

import relvis_warp as rv
from relvis_warp import camera as cam

# -- references ----------------------------------------------------------------------------------------------------


def ref_K(fx, fy, u0, v0, skew):
    fx, fy, u0, v0, skew = np.broadcast_arrays(*(np.asarray(a, np.float64) for a in (fx, fy, u0, v0, skew)))
    K = np.zeros(fx.shape + (3, 3))
    K[..., 0, 0], K[..., 0, 1], K[..., 0, 2] = fx, skew, u0
    K[..., 1, 1], K[..., 1, 2] = fy, v0
    K[..., 2, 2] = 1.0
    return K


def euler_zyx(psi, theta, phi):
    """R_z(psi) R_y(theta) R_x(phi), the standard right-handed axis rotations."""
    def rz(a):
        c, s = np.cos(a), np.sin(a)
        return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])

    def ry(a):
        c, s = np.cos(a), np.sin(a)
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])

    def rx(a):
        c, s = np.cos(a), np.sin(a)
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])

    return rz(psi) @ ry(theta) @ rx(phi)


def random_rotations(rng, shape):
    q, r = np.linalg.qr(rng.normal(size=shape + (3, 3)))
    q = q * np.sign(np.diagonal(r, axis1=-2, axis2=-1))[..., None, :]
    q[np.linalg.det(q) < 0] *= -1.0
    return q


def random_K(rng, shape):
    return ref_K(rng.uniform(300, 2000, shape), rng.uniform(300, 2000, shape), rng.uniform(0, 1920, shape),
                 rng.uniform(0, 1080, shape), rng.uniform(-2, 2, shape))


def close(got, want, scale, dtype, what=""):
    rtol = tol(dtype)[0]
    got = np.asarray(got, dtype=np.float64)
    assert got.shape == want.shape, (got.shape, want.shape)
    err = np.abs(got - want)
    bad = ~(err <= rtol * scale)
    assert not bad.any(), f"{what}: {bad.sum()} entries off; worst relative error {np.nanmax(err / scale):.3g} > {rtol}"


def ref_project(M, X):
    """Pixels (NaN unless in front) and the valid mask, float64, from M (..., 3, n) and X (..., n-1 or n)."""
    M = np.asarray(M, np.float64)
    X = np.asarray(X, np.float64)
    n = M.shape[-1]
    w = np.ones(X.shape[:-1]) if X.shape[-1] == n - 1 else X[..., -1]
    Xh = np.concatenate([X, np.ones(X.shape[:-1] + (1,))], -1) if X.shape[-1] == n - 1 else X
    h = np.einsum("...ij,...j->...i", M, Xh)
    depth = np.where(w < 0, -h[..., 2], h[..., 2])
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = h[..., :2] / h[..., 2:3]
    ok = (depth > 0) & np.all(np.isfinite(uv), axis=-1)
    uv[~ok] = np.nan
    # the magnitude bound of each coordinate: (|M| |Xh|)_i / |h_2|, plus the pixel itself
    bound = np.einsum("...ij,...j->...i", np.abs(M), np.abs(Xh))
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = bound[..., :2] / np.abs(h[..., 2:3]) + bound[..., 2:3] * np.abs(uv) / np.abs(h[..., 2:3])
    return uv, ok.astype(np.uint8), scale


# -- intrinsics (Eq. 49-50) ------------------------------------------------------------------------------------------


def test_intrinsics_reference(device, dtype, rng):
    F = rng.uniform(1e-3, 1e-2, (5, 1)).astype(dtype)
    px = rng.uniform(1e-6, 5e-6, (3,)).astype(dtype)
    py = rng.uniform(1e-6, 5e-6, (5, 3)).astype(dtype)
    u0, v0 = rng.uniform(0, 2000, (5, 3)).astype(dtype), rng.uniform(0, 2000, (1, 3)).astype(dtype)
    skew = rng.uniform(-1, 1, (5, 3)).astype(dtype)
    out = poison((5, 3, 3, 3), dtype)
    K = cam.intrinsics(F, px, py, u0, v0, skew, out=out, device=device)
    assert K is out and K.dtype == dtype
    f64 = [a.astype(np.float64) for a in (F, px, py, u0, v0, skew)]
    want = ref_K(f64[0] / f64[1], f64[0] / f64[2], f64[3], f64[4], f64[5])
    close(K, want, np.abs(want) + tol(dtype)[1], dtype, "K")
    assert np.all(K[..., 1, 0] == 0) and np.all(K[..., 2, :2] == 0) and np.all(K[..., 2, 2] == 1)


def test_intrinsics_defaults_and_dtype(device):
    K = cam.intrinsics(0.004, 2e-6, 4e-6, 320, 240, device=device)
    assert K.dtype == np.float64 and K.shape == (3, 3)
    np.testing.assert_allclose(K, [[2000, 0, 320], [0, 1000, 240], [0, 0, 1]], rtol=1e-15)
    K32 = cam.intrinsics(0.004, 2e-6, 4e-6, 320, 240, dtype=np.float32, device=device)
    assert K32.dtype == np.float32
    np.testing.assert_allclose(K32, K, rtol=1e-6)


def test_intrinsics_from_pixels_reference(device, dtype, rng):
    fx, fy = rng.uniform(100, 3000, (2, 7)).astype(dtype)
    cx, cy, skew = rng.uniform(-50, 2000, (3, 7)).astype(dtype)
    out = poison((7, 3, 3), dtype)
    K = cam.intrinsics_from_pixels(fx, fy, cx, cy, skew, out=out, device=device)
    assert K is out
    want = ref_K(*(a.astype(np.float64) for a in (fx, fy, cx, cy, skew)))
    np.testing.assert_array_equal(K, want.astype(dtype))  # a copy of the inputs: exact
    # the same matrix as from metres, for any focal length F
    F = 0.0042
    K2 = cam.intrinsics(F, F / fx.astype(np.float64), F / fy.astype(np.float64), cx, cy, skew, dtype=dtype,
                        device=device)
    close(K2, want, np.abs(want) + tol(dtype)[1], dtype, "K from metres")


def test_intrinsics_characteristic_polynomial(device, rng):
    """The text after Eq. 50: det(lambda I - K) = lambda^3 - (fx + fy + 1) lambda^2 - (-fx fy - fx - fy) lambda - fx fy.

    The paper states it "where gamma = 1"; K is upper triangular, so it holds for every gamma, u0, v0.
    """
    fx, fy = rng.uniform(100, 3000, (2, 6))
    for skew in (0.0, 1.0, -3.5):
        K = cam.intrinsics_from_pixels(fx, fy, rng.uniform(0, 999, 6), rng.uniform(0, 999, 6), skew, device=device)
        for k, a, b in zip(K, fx, fy, strict=True):
            printed = [1.0, -(a + b + 1), -(-a * b - a - b), -a * b]
            np.testing.assert_allclose(np.poly(k), printed, rtol=1e-9)


def test_camera_json_principal_point(device):
    path = os.path.join(DATA, "phone-walk", "camera.json")
    if not os.path.exists(path):
        pytest.skip("phone-walk data not present")
    with open(path) as f:
        c = json.load(f)
    K = cam.intrinsics_from_pixels(c["fx"], c["fy"], c["cx"], c["cy"], c["skew"], device=device)
    np.testing.assert_array_equal(K, ref_K(c["fx"], c["fy"], c["cx"], c["cy"], c["skew"]))
    M = cam.projection(K, np.eye(3), np.zeros(3), device=device)
    uv = cam.project_points(M, [[0.0, 0.0, 3.0], [0.5, -0.25, 2.0]], device=device)
    np.testing.assert_allclose(uv[0], [c["cx"], c["cy"]], rtol=1e-15)
    np.testing.assert_allclose(uv[1], [c["cx"] + c["fx"] * 0.25, c["cy"] - c["fy"] * 0.125], rtol=1e-14)
    assert 0 <= c["cx"] < c["width"] and 0 <= c["cy"] < c["height"]


@pytest.mark.parametrize("name", ["F", "px", "py"])
@pytest.mark.parametrize("bad", [0.0, -1e-3, np.nan, np.inf, -np.inf])
def test_intrinsics_rejects_non_positive(device, name, bad):
    args = {"F": 4e-3, "px": 2e-6, "py": 2e-6, "u0": 320.0, "v0": 240.0}
    args[name] = bad
    with pytest.raises(ValueError, match=rf"^{name}: 1 of 1 entries are invalid \(must be > 0 and finite\)"):
        cam.intrinsics(**args, device=device)
    arr = np.full(4, 2e-6 if name != "F" else 4e-3)
    arr[2] = bad
    args[name] = arr
    shown = re.escape(np.array2string(np.float64(bad), precision=6))
    with pytest.raises(ValueError, match=rf"^{name}: 1 of 4 entries .*index \(2,\): {shown}$"):
        cam.intrinsics(**args, device=device)
    # the graph-safe path: NaN matrices where invalid, the others exact
    K = cam.intrinsics(**args, check=False, device=device)
    assert np.isnan(K[2]).all() and np.isfinite(K[[0, 1, 3]]).all()


@pytest.mark.parametrize("name", ["u0", "v0", "skew"])
def test_intrinsics_rejects_non_finite(device, name):
    args = {"F": 4e-3, "px": 2e-6, "py": 2e-6, "u0": 320.0, "v0": 240.0, "skew": 0.0}
    args[name] = np.nan
    with pytest.raises(ValueError, match=rf"^{name}: 1 of 1 entries are invalid \(must be finite\)"):
        cam.intrinsics(**args, device=device)
    assert np.isnan(cam.intrinsics(**args, check=False, device=device)).all()
    pix = {"fx": 1000.0, "fy": 1000.0, "cx": 320.0, "cy": 240.0, "skew": 0.0}
    key = {"u0": "cx", "v0": "cy", "skew": "skew"}[name]
    pix[key] = np.inf
    with pytest.raises(ValueError, match=rf"^{key}: 1 of 1 entries are invalid \(must be finite\)"):
        cam.intrinsics_from_pixels(**pix, device=device)


@pytest.mark.parametrize("name", ["fx", "fy"])
def test_intrinsics_from_pixels_rejects(device, name):
    pix = {"fx": 1000.0, "fy": 1000.0, "cx": 320.0, "cy": 240.0}
    pix[name] = np.array([1000.0, -1.0])
    with pytest.raises(ValueError, match=rf"^{name}: 1 of 2 entries are invalid \(must be > 0 and finite\); "
                                         r"first at index \(1,\): -1\."):
        cam.intrinsics_from_pixels(**pix, device=device)


def test_bool_arrays_raise_type_error():
    dt = np.bool_
    with pytest.raises(TypeError, match="F: expected a float32 or float64 array"):
        cam.intrinsics(np.ones(2, dt), 1e-6, 1e-6, 0.0, 0.0, device="cpu")
    with pytest.raises(TypeError, match="R: expected a float32 or float64 array"):
        cam.projection(np.eye(3), np.eye(3, dtype=dt), np.zeros(3), device="cpu")


@pytest.mark.parametrize("dt", [np.int32, np.int64])
def test_integer_arrays_cast_exactly(dt):
    """Integers convert exactly to float64: the same results as the float input."""
    a = cam.intrinsics_from_pixels(1000.0, np.full(2, 900, dt), 0.0, 0.0, device="cpu")
    b = cam.intrinsics_from_pixels(1000.0, np.full(2, 900.0), 0.0, 0.0, device="cpu")
    np.testing.assert_array_equal(a, b)
    with pytest.raises(TypeError, match="does not convert exactly"):
        cam.intrinsics_from_pixels(1000.0, np.full(2, 2**53 + 1, np.int64), 0.0, 0.0, device="cpu")


def test_python_ints_are_numbers(device):
    K = cam.intrinsics(4, 2, 2, 320, 240, 1, device=device)  # Python numbers, not integer arrays
    np.testing.assert_array_equal(K, [[2, 1, 320], [0, 2, 240], [0, 0, 1]])


def test_bad_shapes_and_outputs():
    with pytest.raises(ValueError, match=r"batch shapes do not broadcast: F \(3,\), px \(2,\)"):
        cam.intrinsics(np.ones(3), np.ones(2), 1.0, 0.0, 0.0, device="cpu")
    with pytest.raises(ValueError, match=r"K: expected shape \(\.\.\., 3, 3\)"):
        cam.projection(np.eye(4), np.eye(3), np.zeros(3), device="cpu")
    with pytest.raises(ValueError, match=r"T: expected shape \(\.\.\., 3\)"):
        cam.projection(np.eye(3), np.eye(3), np.zeros(4), device="cpu")
    with pytest.raises(ValueError, match=r"out: expected shape \(3, 3\)"):
        cam.intrinsics(1.0, 1.0, 1.0, 0.0, 0.0, out=np.empty((3, 4)), device="cpu")
    with pytest.raises(TypeError, match="out: expected dtype float64, got float32"):
        cam.projection(np.eye(3), np.eye(3), np.zeros(3), out=np.empty((3, 4), np.float32), device="cpu")
    with pytest.raises(TypeError, match="dtype: expected float32 or float64"):
        cam.intrinsics(1.0, 1.0, 1.0, 0.0, 0.0, dtype=np.float16, device="cpu")


# -- projection (Eq. 51) ------------------------------------------------------------------------------------------


def test_projection_reference(device, dtype, rng):
    K = random_K(rng, (4, 1)).astype(dtype)
    R = random_rotations(rng, (4, 6)).astype(dtype)
    T = rng.uniform(-5, 5, (6, 3)).astype(dtype)
    out = poison((4, 6, 3, 4), dtype)
    M = cam.projection(K, R, T, out=out, device=device)
    assert M is out
    K64, R64, T64 = (a.astype(np.float64) for a in (K, R, T))
    want = np.concatenate([K64 @ R64, (K64 @ np.broadcast_to(T64, (4, 6, 3))[..., None])], axis=-1)
    scale = np.concatenate([np.abs(K64) @ np.abs(R64), np.abs(K64) @ np.abs(np.broadcast_to(T64, (4, 6, 3)))[
        ..., None]], axis=-1) + tol(dtype)[1]
    close(M, want, scale, dtype, "M")


def test_projection_identity_pose_is_K(device, rng):
    K = random_K(rng, (3,))
    M = cam.projection(K, np.eye(3), np.zeros(3), device=device)
    np.testing.assert_array_equal(M[..., :3], K)
    np.testing.assert_array_equal(M[..., 3], 0.0)


# -- project_points -------------------------------------------------------------------------------------------------


def _scene(rng, n, dtype):
    """Camera-frame points: most in front (depth 0.5..20), some behind, and their world coordinates."""
    K = random_K(rng, ())
    R = random_rotations(rng, ())
    T = rng.uniform(-2, 2, 3)
    pc = np.stack([rng.uniform(-4, 4, n), rng.uniform(-3, 3, n), rng.uniform(0.5, 20, n)], -1)
    pc[rng.random(n) < 0.2, 2] *= -1.0
    Xw = (pc - T) @ R  # R^T (pc - T)
    M = np.concatenate([K @ R, (K @ T)[:, None]], -1)
    return M.astype(dtype), Xw.astype(dtype)


def test_project_points_reference(device, dtype, rng):
    M, X = _scene(rng, 257, dtype)
    out = poison((257, 2), dtype)
    uv, valid = cam.project_points(M, X, return_valid=True, out=out, device=device)
    assert uv is out and valid.dtype == np.uint8
    want, ok, scale = ref_project(M, X)
    np.testing.assert_array_equal(valid, ok)
    assert 0 < ok.sum() < 257
    assert np.isnan(uv[ok == 0]).all()
    close(uv[ok == 1], want[ok == 1], scale[ok == 1] + tol(dtype)[1], dtype, "uv")


def test_project_points_homogeneous(device, dtype, rng):
    M, X = _scene(rng, 64, dtype)
    w = rng.uniform(0.2, 3.0, 64) * rng.choice([-1.0, 1.0], 64)
    Xh = np.concatenate([X.astype(np.float64) * w[:, None], w[:, None]], -1).astype(dtype)
    uv, valid = cam.project_points(M, Xh, return_valid=True, device=device)
    want, ok, scale = ref_project(M, Xh)
    np.testing.assert_array_equal(valid, ok)
    # X w with weight w is the point X, negative weights included: the same pixels as the 3-D points
    np.testing.assert_array_equal(ok, ref_project(M, X.astype(np.float64))[1])
    close(uv[ok == 1], want[ok == 1], scale[ok == 1] + tol(dtype)[1], dtype, "uv")
    assert np.isnan(uv[ok == 0]).all()


def test_project_points_directions_and_edges(device):
    K = ref_K(1000.0, 900.0, 320.0, 240.0, 0.0)
    M = np.concatenate([K, np.zeros((3, 1))], -1)
    X = np.array([
        [0.1, 0.2, 1.0, 0.0],  # a forward direction: its vanishing point
        [0.1, 0.2, -1.0, 0.0],  # a backward direction: NaN
        [1.0, 1.0, 0.0, 1.0],  # depth exactly 0: NaN
        [np.nan, 0.0, 1.0, 1.0],  # NaN point: NaN
        [0.0, 0.0, 2.0, 1.0],  # on the optical axis: the principal point
    ])
    uv, valid = cam.project_points(M, X, return_valid=True, device=device)
    assert valid.tolist() == [1, 0, 0, 0, 1]
    np.testing.assert_allclose(uv[0], [320 + 100, 240 + 180], rtol=1e-14)
    np.testing.assert_array_equal(uv[4], [320, 240])
    assert np.isnan(uv[1:4]).all()


def test_project_points_check_raises(device):
    M = np.concatenate([np.eye(3), np.zeros((3, 1))], -1)
    X = np.array([[0, 0, 1.0], [0, 0, -1.0], [0, 0, 2.0], [0, 0, 0.0]])
    with pytest.raises(ValueError, match=r"X: 2 of 4 points do not project .*first at index \(1,\)"):
        cam.project_points(M, X, check=True, device=device)
    uv = cam.project_points(M, X[[0, 2]], check=True, device=device)
    np.testing.assert_array_equal(uv, [[0, 0], [0, 0]])


def test_project_points_shapes(device, rng):
    M = rng.normal(size=(2, 1, 3, 4))
    X = rng.normal(size=(7, 3))
    assert cam.project_points(M, X, device=device).shape == (2, 7, 2)
    assert cam.project_points(M[0, 0], X[:, None, :], device=device).shape == (7, 1, 2)
    M5 = rng.normal(size=(3, 5))
    assert cam.project_points(M5, rng.normal(size=(4, 4)), device=device).shape == (4, 2)
    assert cam.project_points(M5, rng.normal(size=(4, 5)), device=device).shape == (4, 2)
    assert cam.project_points(M, np.zeros((0, 3)), device=device).shape == (2, 0, 2)
    with pytest.raises(ValueError, match=r"M: expected shape \(\.\.\., 3, 4\) or \(\.\.\., 3, 5\)"):
        cam.project_points(np.ones((3, 3)), X, device="cpu")
    with pytest.raises(ValueError, match=r"X: expected shape \(\.\.\., 3\) or \(\.\.\., 4\)"):
        cam.project_points(M, np.ones((7, 2)), device="cpu")
    with pytest.raises(ValueError, match=r"X: expected shape \(\.\.\., 4\) or \(\.\.\., 5\)"):
        cam.project_points(M5, X, device="cpu")
    with pytest.raises(ValueError, match=r"M: expected shape \(\.\.\., 3, N\)"):
        cam.project_points(np.ones((4, 4)), X, device="cpu")


def test_project_points_non_contiguous(device, rng):
    M, X = _scene(rng, 40, np.float64)
    Xs = np.asfortranarray(np.concatenate([X, X], 0))[::2]
    want, ok, _ = ref_project(M, Xs)
    np.testing.assert_allclose(cam.project_points(M, Xs, device=device), want, rtol=1e-12)


# -- sensor projections (Eq. 52-54) -------------------------------------------------------------------------------


def test_sensor_projection_reference(device, dtype, rng):
    K = random_K(rng, (5, 1)).astype(dtype)
    R = random_rotations(rng, (5, 9)).astype(dtype)
    s = rng.normal(size=(5, 9, 4)).astype(dtype) * 9.81
    out = poison((5, 9, 4), dtype)
    got = cam.sensor_projection(K, s, R, out=out, device=device)
    assert got is out
    K64, R64, s64 = (a.astype(np.float64) for a in (K, R, s))
    sp = np.einsum("...ij,...j->...i", K64 @ R64, s64[..., 1:])
    want = np.concatenate([s64[..., :1], sp], -1)
    scale = np.concatenate([np.abs(s64[..., :1]), np.einsum("...ij,...j->...i", np.abs(K64) @ np.abs(R64),
                                                            np.abs(s64[..., 1:]))], -1) + tol(dtype)[1]
    close(got, want, scale, dtype, "K . chi_s")
    # the temporal component passes through exactly; R defaults to the identity
    np.testing.assert_array_equal(got[..., 0], s[..., 0])
    np.testing.assert_array_equal(cam.sensor_projection(K, s, device=device),
                                  cam.sensor_projection(K, s, np.eye(3, dtype=dtype), device=device))


def test_sensor_projection_is_vanishing_point(device, rng):
    """The spatial part of K . chi_s, divided by its last entry, is where the sensor's direction points."""
    K = random_K(rng, ())
    R = random_rotations(rng, ())
    s = np.concatenate([rng.normal(size=(30, 1)), rng.normal(size=(30, 3))], -1)
    h = cam.sensor_projection(K, s, R, device=device)
    fwd = (s[:, 1:] @ R.T)[:, 2] > 0
    vp = cam.project_points(cam.projection(K, R, np.zeros(3), device=device),
                            np.concatenate([s[:, 1:], np.zeros((30, 1))], -1), device=device)
    np.testing.assert_allclose(h[fwd, 1:3] / h[fwd, 3:4], vp[fwd], rtol=1e-10)
    assert np.isnan(vp[~fwd]).all()


def test_sensor_projection_of_a_position_is_eq51(device, rng):
    """For a camera-frame position four-vector, K . chi^mu is the homogeneous pixel with its time carried along."""
    K = random_K(rng, ())
    chi = np.stack([rng.uniform(-5, 5, 20), rng.uniform(-2, 2, 20), rng.uniform(-2, 2, 20),
                    rng.uniform(1, 9, 20)], -1)
    h = cam.sensor_projection(K, chi, device=device)
    uv = cam.project_points(cam.projection(K, np.eye(3), np.zeros(3), device=device), chi[:, 1:], device=device)
    np.testing.assert_allclose(h[:, 1:3] / h[:, 3:4], uv, rtol=1e-12)
    np.testing.assert_array_equal(h[:, 0], chi[:, 0])
    np.testing.assert_array_equal(h[:, 3], chi[:, 3])


# -- the 4D projection (Eq. 51 with Eq. 33) -----------------------------------------------------------------------


def _dof_args(rng, shape, dtype):
    psi, theta, phi = rng.uniform(-np.pi, np.pi, (3,) + shape)
    T = rng.uniform(-3, 3, shape + (3,))
    beta = rng.uniform(-0.5, 0.5, shape + (3,))
    return [a.astype(dtype) for a in (psi, theta, phi, T, beta)]


def test_projection4d_reference(device, dtype, rng):
    K = random_K(rng, (6,)).astype(dtype)
    args = _dof_args(rng, (6,), dtype)
    D = rv.dof_four_vector(*(a.astype(np.float64) for a in args), device="cpu")
    K4 = np.zeros((6, 4, 4))
    K4[:, 0, 0] = 1.0
    K4[:, 1:, 1:] = K.astype(np.float64)
    want = K4 @ D[:, :4, :]
    scale = np.abs(K4) @ np.abs(D[:, :4, :]) + tol(dtype)[1]
    out = poison((6, 4, 5), dtype)
    got = cam.projection4d(K, *args, time_row=True, out=out, device=device)
    assert got is out
    close(got, want, scale, dtype, "M4")
    np.testing.assert_array_equal(cam.projection4d(K, *args, device=device), got[:, 1:, :])
    np.testing.assert_array_equal(got[:, 0, :], rv.dof_four_vector(*args, device=device)[:, 0, :])


def test_projection4d_at_rest_is_eq51(device, dtype, rng):
    """beta = 0: no temporal rotation or translation, so M = [0 | K R_1,3^2 | K T] (R_1,3 = R_z R_y R_x, Eq. 29)."""
    K = random_K(rng, ())
    psi, theta, phi = rng.uniform(-np.pi, np.pi, 3)
    T = rng.uniform(-3, 3, 3)
    r = euler_zyx(psi, theta, phi)
    want = np.concatenate([np.zeros((3, 1)), K @ r @ r, (K @ T)[:, None]], -1)
    got = cam.projection4d(K.astype(dtype), psi, theta, phi, T, np.zeros(3), device=device)
    assert got.dtype == dtype
    scale = np.concatenate([np.zeros((3, 1)), np.abs(K) @ np.abs(r) @ np.abs(r), (np.abs(K) @ np.abs(T))[:, None]],
                           -1) + tol(dtype)[1]
    close(got, want, scale, dtype, "M at rest")
    assert np.all(got[:, 0] == 0)
    np.testing.assert_allclose(got[:, 1:], cam.projection(K, r @ r, T, device=device), rtol=10 * tol(dtype)[0],
                               atol=10 * tol(dtype)[0] * np.abs(K).max() * 4)


def test_projection4d_projects_four_vectors(device, rng):
    K = random_K(rng, ())
    args = _dof_args(rng, (), np.float64)
    M = cam.projection4d(K, *args, device=device)
    chi = np.stack([rng.uniform(-1, 1, 50), rng.uniform(-2, 2, 50), rng.uniform(-2, 2, 50),
                    rng.uniform(-9, 9, 50)], -1)
    uv, valid = cam.project_points(M, chi, return_valid=True, device=device)
    want, ok, _ = ref_project(M, chi)
    np.testing.assert_array_equal(valid, ok)
    np.testing.assert_allclose(uv[ok == 1], want[ok == 1], rtol=1e-11)
    # the full 4x5 form: rows 1-3 give the same pixels, row 0 the transformed time
    M4 = cam.projection4d(K, *args, time_row=True, device=device)
    np.testing.assert_allclose(cam.project_points(M4[1:], chi, device=device)[ok == 1], uv[ok == 1], rtol=1e-12)


def test_projection4d_broadcast_and_kinds(device, rng):
    K = random_K(rng, (2, 1))
    args = _dof_args(rng, (3,), np.float64)
    got = cam.projection4d(K, *args, device=device)
    assert got.shape == (2, 3, 3, 5)
    for i in range(2):
        np.testing.assert_allclose(got[i], cam.projection4d(K[i, 0], *args, device=device), rtol=1e-15)
    # a Python-number angle and a wp.array K: the result is the kind of the first array argument (K)
    Kw = wp.array(K[0, 0][None], dtype=wp.mat33d, device=device)
    r = cam.projection4d(Kw, 0.3, 0.2, 0.1, args[3], args[4], device=device)
    assert isinstance(r, wp.array) and r.shape == (3,) and r.dtype == wp.types.matrix((3, 5), wp.float64)
    np.testing.assert_allclose(r.numpy()[:, 0], cam.projection4d(K[0, 0], 0.3, 0.2, 0.1, args[3], args[4])[:, 0])


def test_projection4d_invalid_beta(device):
    K = np.eye(3)
    beta = np.array([[0.1, 0, 0], [1.0, 0, 0]])
    with pytest.raises(ValueError, match=r"beta: 1 of 2 entries are invalid .*index \(1,\)"):
        cam.projection4d(K, 0.1, 0.2, 0.3, np.zeros(3), beta, device=device)
    M = cam.projection4d(K, 0.1, 0.2, 0.3, np.zeros(3), beta, check=False, device=device)
    assert np.isfinite(M[0]).all() and np.isnan(M[1]).all()


# -- array kinds --------------------------------------------------------------------------------------------------


def test_warp_in_warp_out(device, rng):
    K = random_K(rng, (4,)).astype(np.float32)
    R = random_rotations(rng, (4,)).astype(np.float32)
    T = rng.normal(size=(4, 3)).astype(np.float32)
    Kw = wp.array(K, dtype=wp.mat33f, device=device)
    M = cam.projection(Kw, wp.array(R, dtype=wp.mat33f, device=device), wp.array(T, dtype=wp.vec3f, device=device))
    assert isinstance(M, wp.array) and M.shape == (4,) and M.device == wp.get_device(device)
    np.testing.assert_allclose(M.numpy(), cam.projection(K, R, T, device=device), rtol=1e-6)
    X = wp.array(rng.normal(size=(4, 3)).astype(np.float32) + [0, 0, 5], dtype=wp.vec3f, device=device)
    uv = cam.project_points(M, X)
    assert isinstance(uv, wp.array) and uv.dtype == wp.vec2f and uv.shape == (4,)
    fx = wp.array(np.array([1000.0, 1200.0], np.float32), device=device)
    Kp = cam.intrinsics_from_pixels(fx, 1000.0, 320.0, 240.0)
    assert isinstance(Kp, wp.array) and Kp.shape == (2, 3, 3) and Kp.dtype == wp.float32


# -- CPU bands (relvis_warp._arrays.launch_bands) -----------------------------------------------------------------

band_min = test_lorentz.band_min  # the band-size fixture (thread counts: conftest's cpu_threads)


@pytest.mark.requires_cpu
@pytest.mark.parametrize("n", [1, 13, 1001, 40961])
def test_project_points_bands_bit_identical(cpu_threads, band_min, dtype, rng, n):
    M, X = _scene(rng, n, dtype)
    w = rng.uniform(0.2, 3.0, n) * rng.choice([-1.0, 1.0], n)
    Xh = np.concatenate([X.astype(np.float64) * w[:, None], w[:, None]], -1).astype(dtype)
    for pts in (X, Xh):
        want = one_thread(lambda pts=pts: cam.project_points(M, pts, return_valid=True, device="cpu"))
        out = poison((n, 2), dtype)
        uv, valid = cam.project_points(M, pts, return_valid=True, out=out, device="cpu")
        assert uv is out
        np.testing.assert_array_equal(uv, want[0])
        np.testing.assert_array_equal(valid, want[1])
        ref, ok, scale = ref_project(M, pts)
        np.testing.assert_array_equal(valid, ok)
        close(uv[ok == 1], ref[ok == 1], scale[ok == 1] + tol(dtype)[1], dtype, "uv")
    # per-point matrices (a batch of 3 x 5 projections) broadcast over the rows
    M4 = rv.projection4d(random_K(rng, (3, 1)).astype(dtype), *_dof_args(rng, (3, 1), dtype), device="cpu")
    chi = rng.normal(size=(3, n, 4)).astype(dtype) + np.array([0, 0, 0, 10], dtype)
    np.testing.assert_array_equal(cam.project_points(M4, chi, device="cpu"),
                                  one_thread(lambda: cam.project_points(M4, chi, device="cpu")))


@pytest.mark.requires_cpu
@pytest.mark.parametrize("batch", [(13,), (3, 301), (40961,)], ids=lambda s: "x".join(map(str, s)))
def test_camera_kernels_bands_bit_identical(cpu_threads, band_min, dtype, rng, batch):
    K = random_K(rng, batch).astype(dtype)
    R = random_rotations(rng, batch).astype(dtype)
    s = rng.normal(size=batch + (4,)).astype(dtype)
    T = rng.uniform(-2, 2, batch + (3,)).astype(dtype)
    F, px, py = (rng.uniform(a, b, batch).astype(dtype) for a, b in ((1e-3, 1e-2), (1e-6, 5e-6), (1e-6, 5e-6)))
    calls = {
        "sensor_projection": lambda: cam.sensor_projection(K, s, R, device="cpu"),
        "sensor_projection_one_K": lambda: cam.sensor_projection(K.reshape(-1, 3, 3)[0], s, device="cpu"),
        "intrinsics": lambda: cam.intrinsics(F, px, py, 320.0, 240.0, 0.5, device="cpu"),
        "intrinsics_pixels": lambda: cam.intrinsics_from_pixels(F * 1e5, F * 1e5, 320.0, 240.0, device="cpu"),
        "projection": lambda: cam.projection(K, R, T, device="cpu"),
        "projection4d": lambda: cam.projection4d(K, *_dof_args(np.random.default_rng(1), batch, dtype),
                                                 time_row=True, device="cpu"),
    }
    for name, fn in calls.items():
        np.testing.assert_array_equal(fn(), one_thread(fn), err_msg=name)
    got = calls["sensor_projection"]()
    K64, R64, s64 = (a.astype(np.float64) for a in (K, R, s))
    want = np.concatenate([s64[..., :1], np.einsum("...ij,...j->...i", K64 @ R64, s64[..., 1:])], -1)
    scale = np.concatenate([np.abs(s64[..., :1]), np.einsum("...ij,...j->...i", np.abs(K64) @ np.abs(R64),
                                                            np.abs(s64[..., 1:]))], -1) + tol(dtype)[1]
    close(got, want, scale, dtype, "K . chi_s")
