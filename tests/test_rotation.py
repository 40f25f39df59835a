"""4D rotations (Eq. 27-32), translation (Eq. 19-22) and Eq. 33 against NumPy float64 references."""

import numpy as np
import pytest
import test_lorentz
import warp as wp
from conftest import one_thread, poison, tol
from test_lorentz import STRIDED_SIZES, random_beta, same_on_cpu

import relvis_warp as rv
from relvis_warp import launch_plan

# Eq. 27 as printed, in the paper's (x, y, z, zeta) index order


def eq27(plane, a):
    c, s = np.cos(a), np.sin(a)
    m = {
        "xy": [[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
        "xz": [[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1]],
        "yz": [[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1]],
        "zeta_z": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, c, s], [0, 0, -s, c]],
        "zeta_y": [[1, 0, 0, 0], [0, c, 0, s], [0, 0, 1, 0], [0, -s, 0, c]],
        "zeta_x": [[c, 0, 0, -s], [0, 1, 0, 0], [0, 0, 1, 0], [s, 0, 0, c]],
    }[plane]
    return np.array(m, dtype=np.float64)


PERM = [3, 0, 1, 2]  # library index (zeta, x, y, z) -> paper index (x, y, z, zeta)


def to_library(m):
    return m[np.ix_(PERM, PERM)]


def ref_plane(plane, angles):
    return np.stack([to_library(eq27(plane, a)) for a in np.ravel(angles)]).reshape(np.shape(angles) + (4, 4))


def ref_rotation4d(psi, theta, phi, psi_t, theta_t, phi_t):
    """Eq. 28 from Eq. 27's printed matrices."""
    args = np.broadcast_arrays(*(np.asarray(a, np.float64) for a in (psi, theta, phi, psi_t, theta_t, phi_t)))
    out = np.empty(args[0].shape + (4, 4))
    for idx in np.ndindex(args[0].shape):
        p, t, f, pt, tt, ft = (a[idx] for a in args)
        out[idx] = to_library(eq27("xy", p) @ eq27("xz", t) @ eq27("yz", f) @ eq27("zeta_z", pt)
                              @ eq27("zeta_y", tt) @ eq27("zeta_x", ft))
    return out


def ref_tau(beta):
    bm = np.linalg.norm(np.asarray(beta, np.float64), axis=-1)
    return bm / np.sqrt(1 - bm**2)


@pytest.mark.parametrize("plane", rv.rotation.PLANES)
def test_plane_rotation_equals_eq27(device, dtype, rng, plane):
    a = rng.uniform(-np.pi, np.pi, 64).astype(dtype)
    out = poison((64, 4, 4), dtype)
    rv.plane_rotation(plane, a, out=out, device=device)
    r, at = tol(dtype)
    np.testing.assert_allclose(out, ref_plane(plane, a), atol=at * 10, rtol=0)
    m = out.astype(np.float64)
    np.testing.assert_allclose(np.swapaxes(m, 1, 2) @ m, np.broadcast_to(np.eye(4), m.shape), atol=at * 10)
    np.testing.assert_allclose(np.linalg.det(m), 1.0, atol=at * 10)


def test_plane_aliases(device):
    np.testing.assert_array_equal(rv.plane_rotation("Rz", 0.3, device=device),
                                  rv.plane_rotation("xy", 0.3, device=device))
    np.testing.assert_array_equal(rv.plane_rotation("zeta,x", 0.3, device=device),
                                  rv.plane_rotation("zeta_x", 0.3, device=device))


def test_zeta_planes_keep_euclidean_not_minkowski_norm(device, rng):
    x = rng.normal(size=(100, 4))
    y = np.einsum("ij,nj->ni", rv.plane_rotation("zeta_z", 0.7, device=device), x)
    np.testing.assert_allclose(np.sum(y**2, -1), np.sum(x**2, -1), rtol=1e-12)
    mink = y[:, 0] ** 2 - np.sum(y[:, 1:] ** 2, -1)
    assert not np.allclose(mink, x[:, 0] ** 2 - np.sum(x[:, 1:] ** 2, -1))


def test_rotation4d_reference(device, dtype, rng):
    n = 200
    ang = [rng.uniform(-np.pi, np.pi, n).astype(dtype) for _ in range(6)]
    out = poison((n, 4, 4), dtype)
    rv.rotation4d(*ang, out=out, device=device)
    np.testing.assert_allclose(out, ref_rotation4d(*ang), atol=tol(dtype)[1] * 20, rtol=0)


def test_rotation4d_spatial_part_is_zyx_euler(device, rng):
    psi, theta, phi = rng.uniform(-np.pi, np.pi, 3)
    R = rv.rotation4d(psi, theta, phi, 0.0, 0.0, 0.0, device=device)
    cz, sz, cy, sy, cx, sx = np.cos(psi), np.sin(psi), np.cos(theta), np.sin(theta), np.cos(phi), np.sin(phi)
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    np.testing.assert_allclose(R[1:, 1:], Rz @ Ry @ Rx, atol=1e-14)
    np.testing.assert_allclose(R[0], [1, 0, 0, 0], atol=0)
    np.testing.assert_allclose(R[:, 0], [1, 0, 0, 0], atol=0)


def test_rotate4d_matches_matrix(device, dtype, rng):
    n = 300
    x = rng.normal(size=(n, 4)).astype(dtype)
    ang = [rng.uniform(-np.pi, np.pi, n).astype(dtype) for _ in range(6)]
    out = poison((n, 4), dtype)
    rv.rotate4d(x, *ang, out=out, device=device)
    ref = np.einsum("nij,nj->ni", ref_rotation4d(*ang), x.astype(np.float64))
    np.testing.assert_allclose(out, ref, atol=tol(dtype)[1] * 50, rtol=0)
    # scalar angles: one matrix, applied to every vector
    out2 = poison((n, 4), dtype)
    rv.rotate4d(x, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, out=out2, device=device)
    ref2 = x.astype(np.float64) @ ref_rotation4d(0.1, 0.2, 0.3, 0.4, 0.5, 0.6).T
    np.testing.assert_allclose(out2, ref2, atol=tol(dtype)[1] * 50, rtol=0)


@pytest.mark.parametrize("n", STRIDED_SIZES)
def test_rotate4d_strided_plan(device, dtype, rng, monkeypatch, n):
    """One angle set: the grid-stride kernel (forced on the CPU too) gives the rotation4d + transform results."""
    x = (rng.normal(size=(n, 4)) * 3).astype(dtype)
    ang = rng.uniform(-np.pi, np.pi, 6).astype(dtype)
    monkeypatch.setattr(launch_plan, "FORCE_PLAN", "strided")
    out = poison((n, 4), dtype)
    got = rv.rotate4d(x, *ang, out=out, device=device)
    assert got is out
    ref = x.astype(np.float64) @ ref_rotation4d(*ang).T
    np.testing.assert_allclose(got, ref, atol=tol(dtype)[1] * 50 * 3, rtol=0)
    monkeypatch.setattr(launch_plan, "FORCE_PLAN", "rows")
    same_on_cpu(device, got, rv.rotate4d(x, *ang, device=device), dtype)


def test_rotate4d_strided_plan_device_angles_in_place(device, rng, monkeypatch):
    monkeypatch.setattr(launch_plan, "FORCE_PLAN", "strided")
    a6 = (0.1, -0.2, 0.3, 0.4, 0.5, 0.6)
    x = rng.normal(size=(4, 9, 13, 4)).astype(np.float32)
    ang = [wp.array(np.array([a], np.float32), dtype=wp.float32, device=device) for a in a6]
    want = rv.rotate4d(x, *ang, device=device)
    assert want.shape == x.shape
    np.testing.assert_allclose(want, x @ ref_rotation4d(*a6).T, atol=1e-5, rtol=0)
    wx = wp.array(x, dtype=wp.float32, device=device)
    assert rv.rotate4d(wx, *ang, out=wx) is wx  # out aliasing x
    np.testing.assert_array_equal(wx.numpy(), want)
    # 0-d angles keep x's batch; size-1 dims in the angles add leading dims, as NumPy broadcasting does
    for angles, shape in [([np.float32(v) for v in a6], (13, 4)), ([[[v]] for v in a6], (1, 13, 4))]:
        got = rv.rotate4d(x[0, 0], *angles, device=device)
        assert got.shape == shape
        monkeypatch.setattr(launch_plan, "FORCE_PLAN", "rows")
        same_on_cpu(device, got, rv.rotate4d(x[0, 0], *angles, device=device), np.float32)
        monkeypatch.setattr(launch_plan, "FORCE_PLAN", "strided")


def test_temporal_angles(device, dtype, rng):
    beta = random_beta(rng, 50).astype(dtype)
    psi, theta, phi = (rng.uniform(-1, 1, 50).astype(dtype) for _ in range(3))
    out = rv.temporal_angles(psi, theta, phi, beta, device=device)
    ref = np.stack([psi, theta, phi], -1).astype(np.float64) * (1 + ref_tau(beta))[:, None]
    np.testing.assert_allclose(out, ref, rtol=tol(dtype)[0] * 50)


def test_factored_eq29_deviation_from_eq28(device, rng, capsys):
    """Eq. 29 is a named approximation: measure and report its deviation from Eq. 28, never assert equality."""
    n = 500
    beta = random_beta(rng, n, 0.9)
    angles = [rng.uniform(-np.pi, np.pi, n) for _ in range(3)]
    f = rv.rotation4d_factored(*angles, beta, device=device)
    # reference for Eq. 29 itself, from Eq. 27: R_1,3^2 R_zeta(psi tau, ...)
    tau = ref_tau(beta)
    r13 = ref_rotation4d(*angles, 0, 0, 0)
    rz = ref_rotation4d(0, 0, 0, *(a * tau for a in angles))
    np.testing.assert_allclose(f, r13 @ r13 @ rz, atol=1e-12)
    exact = rv.rotation4d(*angles, *np.moveaxis(rv.temporal_angles(*angles, beta, device=device), -1, 0),
                          device=device)
    dev = np.linalg.norm(f - exact, ord=2, axis=(1, 2))
    with capsys.disabled():
        print(f"\nEq. 29 vs Eq. 28, |beta| < 0.9, angles in [-pi, pi]: spectral-norm deviation median "
              f"{np.median(dev):.3f}, max {dev.max():.3f} (0 would mean equal)")
    assert np.isfinite(dev).all()
    # single spatial axis, no boost: Eq. 29 is R_z(psi)^2 while Eq. 28 is R_z(psi) R_zeta,z(psi): both orthogonal
    np.testing.assert_allclose(np.swapaxes(f, 1, 2) @ f, np.broadcast_to(np.eye(4), f.shape), atol=1e-12)


def test_small_angle_within_bound(device, dtype, rng):
    n = 400
    beta = random_beta(rng, n, 0.8).astype(dtype)
    angles = [rng.uniform(-0.1, 0.1, n).astype(dtype) for _ in range(3)]
    approx = rv.rotation4d_small_angle(*angles, beta, device=device).astype(np.float64)
    tau = ref_tau(beta)
    exact = ref_rotation4d(*angles, *(a * (1 + tau) for a in angles))
    err = np.linalg.norm(approx - exact, ord=2, axis=(1, 2))
    bound = rv.small_angle_error_bound(*angles, beta)
    slack = 1e-12 if dtype == np.float64 else 1e-5
    assert (err <= bound * (1 + 1e-9) + slack).all(), f"worst excess {np.max(err - bound):.3g}"
    # the bound is tight to second order: it is not vacuous
    assert np.median(err / np.maximum(bound, 1e-300)) > 0.3 or dtype == np.float32


def test_temporal_factor_and_translation(device, dtype, rng):
    n = 200
    beta = random_beta(rng, n).astype(dtype)
    T = rng.normal(size=(n, 3)).astype(dtype)
    g = 1 / np.sqrt(1 - np.sum(beta.astype(np.float64) ** 2, -1))
    rt = tol(dtype)[0] * 200
    np.testing.assert_allclose(rv.temporal_factor(beta, device=device), g, rtol=rt)
    np.testing.assert_allclose(rv.temporal_factor(beta, inverse=True, device=device), 1 / g, rtol=rt)
    out = poison((n, 4), dtype)
    a, m = rv.translation4d(T, beta, matrix=True, out=out, device=device)
    assert a is out
    t13 = np.linalg.norm(T.astype(np.float64), axis=-1)
    np.testing.assert_allclose(a[:, 0], ref_tau(beta) * t13, rtol=rt)
    np.testing.assert_array_equal(a[:, 1:], T)
    # Eq. 22: T_1,4 = T_1,3 sqrt(1 + tau^2) = Gamma T_1,3
    np.testing.assert_allclose(np.linalg.norm(a.astype(np.float64), axis=-1), g * t13, rtol=rt)
    # Eq. 19
    np.testing.assert_allclose(m[:, 0], np.stack([np.ones(n), np.zeros(n), a[:, 0]], -1), rtol=rt)
    np.testing.assert_allclose(m[:, 1], np.stack([np.zeros(n), -np.ones(n), t13], -1), rtol=rt)
    np.testing.assert_array_equal(m[:, 2], np.broadcast_to([0, 0, 1], (n, 3)))


def test_dof_four_vector(device, dtype, rng):
    n = 100
    beta = random_beta(rng, n).astype(dtype)
    T = rng.normal(size=(n, 3)).astype(dtype)
    angles = [rng.uniform(-1, 1, n).astype(dtype) for _ in range(3)]
    out = poison((n, 5, 5), dtype)
    rv.dof_four_vector(*angles, T, beta, out=out, device=device)
    at = tol(dtype)[1] * 200
    np.testing.assert_allclose(out[:, :4, :4], rv.rotation4d_factored(*angles, beta, device=device), atol=at)
    np.testing.assert_allclose(out[:, :4, 4], rv.translation4d(T, beta, device=device), atol=at, rtol=at)
    np.testing.assert_array_equal(out[:, 4], np.broadcast_to([0, 0, 0, 0, 1], (n, 5)))


def test_bad_input():
    with pytest.raises(ValueError, match="plane: expected one of"):
        rv.plane_rotation("xw", 0.1)
    with pytest.raises(TypeError, match="psi: expected a float32 or float64 array"):
        rv.rotation4d(np.zeros(3, np.bool_), 0, 0, 0, 0, 0)
    with pytest.raises(ValueError, match="batch shapes do not broadcast"):
        rv.rotation4d(np.zeros(3), np.zeros(2), 0, 0, 0, 0)
    with pytest.raises(ValueError, match="beta: 1 of 1 entries are invalid"):
        rv.rotation4d_factored(0.1, 0.2, 0.3, [1.0, 0, 0])
    with pytest.raises(ValueError, match=r"T: expected shape \(\.\.\., 3\)"):
        rv.translation4d(np.zeros(4), [0.1, 0, 0])
    a = rv.translation4d([1.0, 0, 0], [np.nan, 0, 0], check=False)
    assert np.isnan(a[0]) and a[1] == 1.0


# -- CPU bands (relvis_warp._arrays.launch_bands) -----------------------------------------------------------------

band_min = test_lorentz.band_min  # the band-size fixture (thread counts: conftest's cpu_threads)


@pytest.mark.requires_cpu
@pytest.mark.parametrize("xb, ab", [((1,), ()), ((13,), (13,)), ((1001,), (1001,)), ((3, 301), (3, 1)),
                                    ((7, 3), (1, 3)), ((40961,), ()), ((40961,), (40961,))],
                         ids=lambda s: "x".join(map(str, s)) or "one")
def test_rotate4d_bands_bit_identical(cpu_threads, band_min, dtype, rng, xb, ab):
    x = rng.normal(size=xb + (4,)).astype(dtype)
    ang = [rng.uniform(-np.pi, np.pi, ab).astype(dtype) for _ in range(6)]
    want = one_thread(lambda: rv.rotate4d(x, *ang, device="cpu"))
    shape = np.broadcast_shapes(xb, ab) + (4,)
    out = poison(shape, dtype)
    assert rv.rotate4d(x, *ang, out=out, device="cpu") is out
    np.testing.assert_array_equal(out, want)
    # the reference (a Python loop over Eq. 27's matrices) on the first 500 results
    k = min(500, int(np.prod(shape[:-1])))
    a6 = [np.broadcast_to(a, shape[:-1]).reshape(-1)[:k] for a in ang]
    ref = np.einsum("nij,nj->ni", ref_rotation4d(*a6), np.broadcast_to(x, shape).reshape(-1, 4)[:k].astype(np.float64))
    np.testing.assert_allclose(out.reshape(-1, 4)[:k], ref, atol=tol(dtype)[1] * 50, rtol=0)


@pytest.mark.requires_cpu
@pytest.mark.parametrize("batch", [(1001,), (3, 7, 11), (40961,)], ids=lambda s: "x".join(map(str, s)))
def test_rotation_element_kernels_bands_bit_identical(cpu_threads, band_min, dtype, rng, batch):
    n = int(np.prod(batch))
    ang = [rng.uniform(-1, 1, batch).astype(dtype) for _ in range(6)]
    beta = random_beta(rng, n, 0.8).reshape(batch + (3,)).astype(dtype)
    T = rng.normal(size=batch + (3,)).astype(dtype)
    calls = {
        "plane": lambda: rv.plane_rotation("zeta_y", ang[0], device="cpu"),
        "rotation4d": lambda: rv.rotation4d(*ang, device="cpu"),
        "temporal_angles": lambda: rv.temporal_angles(*ang[:3], beta, device="cpu"),
        "factored": lambda: rv.rotation4d_factored(*ang[:3], beta, device="cpu"),
        "small_angle": lambda: rv.rotation4d_small_angle(*ang[:3], beta, device="cpu"),
        "temporal_factor": lambda: rv.temporal_factor(beta, inverse=True, device="cpu"),
        "translation4d": lambda: np.concatenate([a.reshape(batch + (-1,)) for a in rv.translation4d(
            T, beta, matrix=True, device="cpu")], axis=-1),
        "dof": lambda: rv.dof_four_vector(*ang[:3], T, beta, device="cpu"),
    }
    for name, fn in calls.items():
        np.testing.assert_array_equal(fn(), one_thread(fn), err_msg=name)
    k = min(500, n)
    np.testing.assert_allclose(calls["rotation4d"]().reshape(-1, 4, 4)[:k],
                               ref_rotation4d(*(a.reshape(-1)[:k] for a in ang)), atol=tol(dtype)[1] * 50, rtol=0)


def test_temporal_angles_out_and_error_bound_kinds(device, rng):
    """temporal_angles takes out=; small_angle_error_bound returns float64 in the first array argument's kind."""
    n = 20
    beta = random_beta(rng, n, 0.8).astype(np.float32)
    angles = [rng.uniform(-0.1, 0.1, n).astype(np.float32) for _ in range(3)]
    out = poison((n, 3), np.float32)
    assert rv.temporal_angles(*angles, beta, out=out, device=device) is out
    np.testing.assert_array_equal(out, rv.temporal_angles(*angles, beta, device=device))

    ref = rv.small_angle_error_bound(*angles, beta)
    assert isinstance(ref, np.ndarray) and ref.dtype == np.float64 and ref.shape == (n,)
    wa = [wp.array(a, device=device) for a in angles]
    wb = wp.array(beta, dtype=wp.vec3f, device=device)
    got = rv.small_angle_error_bound(*wa, wb)
    assert isinstance(got, wp.array) and got.dtype == wp.float64 and str(got.device) == str(wp.get_device(device))
    np.testing.assert_array_equal(got.numpy(), ref)
    buf = poison((n,), np.float64)
    assert rv.small_angle_error_bound(*angles, beta, out=buf, device=device) is buf
    np.testing.assert_array_equal(buf, ref)
    # broadcasting: one angle set for many velocities, and a 0-d result for scalars
    assert rv.small_angle_error_bound(0.1, 0.2, 0.3, beta).shape == (n,)
    one = rv.small_angle_error_bound(0.1, 0.2, 0.3, np.array([0.5, 0.0, 0.0]))
    assert one.shape == () and one == rv.small_angle_error_bound([0.1], [0.2], [0.3], [[0.5, 0.0, 0.0]])[0]
    with pytest.raises(ValueError, match="beta"):
        rv.small_angle_error_bound(*angles, np.zeros((n, 4)))


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_factored_eq29_differs_on_one_axis_at_rest(device, dtype, rng, axis):
    """Eq. 29 is not Eq. 28 even for a single axis at beta = 0: tau = 0 makes Eq. 28 R(psi) R_zeta(psi) (R_zeta
    turns a zeta plane) and Eq. 29 R(psi)^2 (the spatial plane twice), so they differ by the spectral norm of
    R_zeta(psi) - R(psi), two rotations by psi of disjoint planes: 2 sin(|psi| / 2), at every non-zero angle."""
    n = 200
    a = rng.uniform(-np.pi, np.pi, n).astype(dtype)
    a[0] = 0.0
    angles = [np.zeros(n, dtype) for _ in range(3)]
    angles[axis] = a
    beta = np.zeros((n, 3), dtype)
    f = rv.rotation4d_factored(*angles, beta, device=device).astype(np.float64)
    exact = rv.rotation4d(*angles, *np.moveaxis(rv.temporal_angles(*angles, beta, device=device), -1, 0),
                          device=device).astype(np.float64)
    dev = np.linalg.norm(f - exact, ord=2, axis=(1, 2))
    atol = 1e-12 if dtype == np.float64 else 2e-6
    np.testing.assert_allclose(dev, 2 * np.abs(np.sin(a.astype(np.float64) / 2)), rtol=0, atol=atol)
    assert dev[0] == 0 and (dev[1:] > 0).all()
