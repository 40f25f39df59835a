"""Lorentz factors and boosts (Eq. 3-10) against NumPy float64 references written from the paper."""

import numpy as np
import pytest
import warp as wp
from conftest import DEVICES, one_thread, poison, tol

import relvis_warp as rv
from relvis_warp import launch_plan

ETA = np.diag([1.0, -1.0, -1.0, -1.0])
EPS = {np.float32: np.finfo(np.float32).eps, np.float64: np.finfo(np.float64).eps}


def random_beta(rng, n, vmax=0.95):
    """Velocities with uniform directions and speeds up to vmax."""
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    return d * rng.uniform(0.0, vmax, size=(n, 1))


def ref_boost_matrix(beta):
    """Eq. 8 as printed: the (Gamma - 1) v_i v_j / v^2 form (passive), with beta = 0 handled separately."""
    beta = np.asarray(beta, dtype=np.float64)
    out = np.zeros(beta.shape[:-1] + (4, 4))
    for idx in np.ndindex(beta.shape[:-1]):
        b = beta[idx]
        b2 = b @ b
        g = 1.0 / np.sqrt(1.0 - b2)
        m = np.eye(4)
        m[0, 0] = g
        m[0, 1:] = m[1:, 0] = -g * b
        if b2 > 0:
            m[1:, 1:] += (g - 1.0) * np.outer(b, b) / b2
        out[idx] = m
    return out


def ref_axis_boost(speed, axis):
    """Eq. 4-6 as printed."""
    g = 1.0 / np.sqrt(1.0 - speed**2)
    m = np.eye(4)
    a = axis + 1
    m[0, 0] = m[a, a] = g
    m[0, a] = m[a, 0] = -g * speed
    return m


def gamma_tol(dtype, beta):
    """Float tolerance that grows with Gamma^2 (the condition of the boost entries)."""
    g2 = 1.0 / (1.0 - np.sum(np.asarray(beta, np.float64) ** 2, axis=-1)).max()
    return 64 * EPS[np.dtype(dtype).type] * g2


# -- smoke ----------------------------------------------------------------------------------------

def test_gamma_at_0_6(device):
    assert rv.lorentz_factor([0.6, 0.0, 0.0], device=device) == pytest.approx(1.25, rel=1e-15)
    assert rv.lorentz_factor(np.array([0.0, 0.6, 0.0], np.float32), device=device) == pytest.approx(1.25, rel=1e-6)


def test_beta_zero_is_identity_exactly(device, dtype):
    z = np.zeros((7, 3), dtype)
    m = rv.boost_matrix(z, device=device)
    assert np.array_equal(m, np.broadcast_to(np.eye(4, dtype=dtype), m.shape))
    assert not np.signbit(m).any()  # no -0.0
    x = np.random.default_rng(0).normal(size=(7, 4)).astype(dtype)
    assert np.array_equal(rv.boost(x, z, device=device), x)
    for axis in "xyz":
        assert np.array_equal(rv.boost_matrix(np.zeros(3, dtype), axis=axis, device=device),
                              np.broadcast_to(np.eye(4), (3, 4, 4)))
    assert np.array_equal(rv.rapidity(z, device=device), np.zeros(7))


# -- references -----------------------------------------------------------------------------------

def test_lorentz_factor_reference(device, dtype, rng):
    beta = random_beta(rng, 1000).astype(dtype)
    out = poison((1000,), dtype)
    res = rv.lorentz_factor(beta, out=out, device=device)
    assert res is out
    ref = 1.0 / np.sqrt(1.0 - np.sum(beta.astype(np.float64) ** 2, axis=-1))
    rtol, _ = tol(dtype)
    np.testing.assert_allclose(out, ref, rtol=max(rtol, gamma_tol(dtype, beta)))
    assert (out >= 1.0).all()


def test_rapidity_reference(device, dtype, rng):
    beta = random_beta(rng, 1000).astype(dtype)
    beta[:5] *= 1e-9  # the small-speed end, where a plain log loses every digit
    out = poison((1000,), dtype)
    rv.rapidity(beta, out=out, device=device)
    bm = np.linalg.norm(beta.astype(np.float64), axis=-1)
    np.testing.assert_allclose(out, np.arctanh(bm), rtol=max(tol(dtype)[0], gamma_tol(dtype, beta)), atol=0)
    # Eq. 10: cosh(chi) = Gamma, sinh(chi) = Gamma beta
    g = 1.0 / np.sqrt(1.0 - bm**2)
    np.testing.assert_allclose(np.cosh(out.astype(np.float64)), g, rtol=gamma_tol(dtype, beta) * 10)
    np.testing.assert_allclose(np.sinh(out.astype(np.float64)), g * bm, rtol=gamma_tol(dtype, beta) * 10)


def test_boost_matrix_reference(device, dtype, rng):
    beta = random_beta(rng, 500).astype(dtype)
    out = poison((500, 4, 4), dtype)
    rv.boost_matrix(beta, out=out, device=device)
    np.testing.assert_allclose(out, ref_boost_matrix(beta), atol=gamma_tol(dtype, beta), rtol=0)


@pytest.mark.parametrize("axis", [0, 1, 2, "x", "y", "z"])
def test_axis_boost_reference_and_general(device, dtype, rng, axis):
    a = "xyz".index(axis) if isinstance(axis, str) else axis
    speed = rng.uniform(-0.95, 0.95, size=64).astype(dtype)
    out = poison((64, 4, 4), dtype)
    rv.boost_matrix(speed, axis=axis, out=out, device=device)
    ref = np.stack([ref_axis_boost(float(s), a) for s in speed])
    np.testing.assert_allclose(out, ref, atol=gamma_tol(dtype, speed[:, None]), rtol=0)
    # each axis boost equals the general boost along that axis
    vec = np.zeros((64, 3), dtype)
    vec[:, a] = speed
    np.testing.assert_allclose(out, rv.boost_matrix(vec, device=device), atol=gamma_tol(dtype, vec), rtol=0)


def test_boost_vectors_match_matrix(device, dtype, rng):
    n = 2000
    beta = random_beta(rng, n).astype(dtype)
    x = rng.normal(size=(n, 4)).astype(dtype)
    out = poison((n, 4), dtype)
    rv.boost(x, beta, out=out, device=device)
    ref = np.einsum("nij,nj->ni", ref_boost_matrix(beta), x.astype(np.float64))
    scale = np.abs(x).max()
    np.testing.assert_allclose(out, ref, atol=gamma_tol(dtype, beta) * scale * 4, rtol=0)


def test_boost_broadcasts(device, rng):
    x = rng.normal(size=(5, 1, 7, 4))
    beta = random_beta(rng, 6).reshape(1, 6, 1, 3)
    y = rv.boost(x, beta, device=device)
    assert y.shape == (5, 6, 7, 4)
    ref = np.einsum("...ij,...j->...i", ref_boost_matrix(np.broadcast_to(beta, (5, 6, 7, 3))),
                    np.broadcast_to(x, (5, 6, 7, 4)))
    np.testing.assert_allclose(y, ref, atol=1e-12)
    # one velocity for many vectors, and six batch dims that merge
    b1 = np.array([0.3, -0.2, 0.1])
    x6 = rng.normal(size=(2, 3, 2, 2, 3, 2, 4))
    np.testing.assert_allclose(rv.boost(x6, b1, device=device), x6 @ ref_boost_matrix(b1).T, atol=1e-12)


def test_non_contiguous_inputs(device, rng):
    x = rng.normal(size=(40, 8))[:, ::2]  # inner stride 16 bytes: copied, still correct
    beta = random_beta(rng, 40)[::-1]  # negative batch stride
    np.testing.assert_allclose(rv.boost(x, beta, device=device),
                               np.einsum("nij,nj->ni", ref_boost_matrix(beta), x), atol=1e-12)


# -- the grid-stride plan (one velocity, contiguous vectors; the CUDA default) -----------------------

# around the forced CPU grid (61 threads) and its two-vector steps (122): below, at and past each boundary
STRIDED_SIZES = [1, 2, 60, 61, 62, 121, 122, 123, 183, 244, 1000, 4097]


def same_on_cpu(device, got, want, dtype):
    """Bit for bit on the CPU, where Warp compiles each operation as written; within the dtype tolerance on CUDA,
    whose compiler may fuse multiply-adds differently in the two kernels (benchmarks/gpu/boost_check.py counts)."""
    if device == "cpu":
        np.testing.assert_array_equal(got, want)
    else:
        np.testing.assert_allclose(got, want, *tol(dtype))


@pytest.mark.parametrize("n", STRIDED_SIZES)
def test_boost_strided_plan(device, dtype, rng, monkeypatch, n):
    """The grid-stride kernel (forced on the CPU too) gives the per-vector kernel's results for any size."""
    beta = random_beta(rng, 1)[0].astype(dtype)
    x = (rng.normal(size=(n, 4)) * 3).astype(dtype)
    monkeypatch.setattr(launch_plan, "FORCE_PLAN", "strided")
    out = poison((n, 4), dtype)
    got = rv.boost(x, beta, out=out, device=device)
    assert got is out
    ref = x.astype(np.float64) @ ref_boost_matrix(beta).T
    np.testing.assert_allclose(got, ref, atol=gamma_tol(dtype, beta) * np.abs(x).max() * 4, rtol=0)
    # the same velocity once per vector takes the per-vector (boost_vec) kernel: the same arithmetic
    monkeypatch.setattr(launch_plan, "FORCE_PLAN", "rows")
    per_vector = rv.boost(x, np.repeat(beta[None], n, axis=0), device=device)
    same_on_cpu(device, got, per_vector, dtype)
    monkeypatch.setattr(launch_plan, "FORCE_PLAN", "strided")
    np.testing.assert_array_equal(rv.boost(x, beta, active=True, device=device),
                                  rv.boost(x, -beta, device=device))


def test_boost_strided_plan_in_place_batches_and_kinds(device, rng, monkeypatch):
    monkeypatch.setattr(launch_plan, "FORCE_PLAN", "strided")
    beta = np.array([0.3, -0.5, 0.2], np.float32)
    x = rng.normal(size=(3, 7, 11, 4)).astype(np.float32)  # a contiguous batch that merges to one dimension
    want = rv.boost(x, beta, device=device)
    monkeypatch.setattr(launch_plan, "FORCE_PLAN", "rows")
    per_vector = rv.boost(x, np.broadcast_to(beta, (3, 7, 11, 3)).copy(), device=device)
    same_on_cpu(device, want, per_vector, np.float32)
    monkeypatch.setattr(launch_plan, "FORCE_PLAN", "strided")
    # out aliasing x: each step reads its vectors before writing them
    wx = wp.array(x, dtype=wp.float32, device=device)
    wb = wp.array(beta, dtype=wp.float32, device=device)
    got = rv.boost(wx, wb, out=wx, check=False)
    assert got is wx
    np.testing.assert_array_equal(wx.numpy(), want)
    # not contiguous: the row kernels, same values
    xs = rng.normal(size=(50, 2, 4))[:, 0]
    np.testing.assert_allclose(rv.boost(xs, beta.astype(np.float64), device=device),
                               xs @ ref_boost_matrix(beta.astype(np.float64)).T, atol=1e-12)


def test_boost_strided_plan_invalid_velocity(device, monkeypatch):
    monkeypatch.setattr(launch_plan, "FORCE_PLAN", "strided")
    x = np.ones((300, 4))
    for bad in ([1.0, 0.0, 0.0], [np.nan, 0.0, 0.0], [0.0, np.inf, 0.0]):
        y, valid = rv.boost(x, bad, check=False, return_valid=True, device=device)
        assert np.isnan(y).all() and (valid == 0).all()


def test_plan_choice(device, monkeypatch):
    """CUDA takes the grid-stride plan for one velocity and contiguous vectors; the CPU keeps the row kernels."""
    from relvis_warp._arrays import Call

    def plan(x, beta):
        return launch_plan.strided_plan(Call(device, {"x": (x, (4,)), "beta": (beta, (3,))}), "x", ("beta",), 4)

    x = np.zeros((1000, 4))
    one = np.array([0.1, 0.2, 0.3])
    cuda = device.startswith("cuda")
    sms = wp.get_device(device).sm_count if cuda else 0
    assert plan(x, one) == (min(1000, sms * 4 * 256) if cuda else 0)
    assert plan(x, np.zeros((1000, 3))) == 0  # a velocity per vector
    monkeypatch.setattr(launch_plan, "FORCE_PLAN", "strided")
    assert plan(x, one) == (min(1000, sms * 4 * 256) if cuda else 61)
    assert plan(x, np.zeros((1, 1, 3))) > 0  # one velocity in any number of size-1 dims
    # strided host vectors: uploaded contiguous to CUDA, viewed in place (strided: the row kernels) on the CPU
    assert plan(np.zeros((1000, 8))[:, :4], one) == (min(1000, sms * 4 * 256) if cuda else 0)
    assert plan(np.zeros((7, 2, 4))[:, 0], one) == (7 if cuda else 0)
    assert plan(np.zeros((0, 4)), one) == 0
    assert plan(x, np.zeros((1000, 3))) == 0
    monkeypatch.setattr(launch_plan, "FORCE_PLAN", "rows")
    assert plan(x, one) == 0


# -- physics --------------------------------------------------------------------------------------

def test_lorentz_group_properties(device, dtype, rng):
    beta = random_beta(rng, 300).astype(dtype)
    L = rv.boost_matrix(beta, device=device).astype(np.float64)
    t = gamma_tol(dtype, beta)
    np.testing.assert_allclose(np.swapaxes(L, -1, -2) @ ETA @ L, np.broadcast_to(ETA, L.shape), atol=t * 4)
    np.testing.assert_allclose(np.linalg.det(L), 1.0, atol=t * 16)
    assert (L[:, 0, 0] >= 1.0).all()


@pytest.mark.parametrize("kind", ["timelike", "spacelike", "null"])
def test_interval_invariant(device, dtype, rng, kind):
    n = 500
    s = rng.normal(size=(n, 3))
    r = np.linalg.norm(s, axis=-1)
    zeta = {"timelike": r * 1.5 + 0.1, "spacelike": r * 0.5, "null": r}[kind] * rng.choice([-1, 1], n)
    x = np.concatenate([zeta[:, None], s], axis=-1).astype(dtype)
    beta = random_beta(rng, n, 0.9).astype(dtype)
    y = rv.boost(x, beta, device=device).astype(np.float64)
    x64 = x.astype(np.float64)

    def interval(v):
        return v[:, 0] ** 2 - np.sum(v[:, 1:] ** 2, axis=-1)

    scale = np.sum(y**2, axis=-1)  # Euclidean size after the boost sets the rounding scale
    assert np.all(np.abs(interval(y) - interval(x64)) <= 64 * EPS[np.dtype(dtype).type] * scale + 1e-300)
    sign = np.sign(interval(y))
    if kind != "null":
        assert (sign == (1 if kind == "timelike" else -1)).all()


def test_inverse_is_boost_by_minus_beta(device, dtype, rng):
    beta = random_beta(rng, 200).astype(dtype)
    L = rv.boost_matrix(beta, device=device)
    out = poison((200, 4, 4), dtype)
    rv.inverse(L, out=out, device=device)
    t = gamma_tol(dtype, beta)
    np.testing.assert_allclose(out, rv.boost_matrix(-beta, device=device), atol=t)
    np.testing.assert_allclose(out.astype(np.float64) @ L, np.broadcast_to(np.eye(4), L.shape), atol=t * 4)


def test_passive_equals_active_of_minus_beta(device, dtype, rng):
    beta = random_beta(rng, 100).astype(dtype)
    x = rng.normal(size=(100, 4)).astype(dtype)
    np.testing.assert_array_equal(rv.boost_matrix(beta, device=device),
                                  rv.boost_matrix(-beta, active=True, device=device))
    np.testing.assert_array_equal(rv.boost(x, beta, device=device), rv.boost(x, -beta, active=True, device=device))
    np.testing.assert_array_equal(rv.boost_matrix(beta[:, 0], axis="x", device=device),
                                  rv.boost_matrix(-beta[:, 0], axis="x", active=True, device=device))


def test_collinear_rapidities_add(device, dtype):
    b = np.array([0.6, 0.0, 0.0], dtype)
    L = rv.compose(rv.boost_matrix(b, device=device), rv.boost_matrix(b, device=device), device=device)
    u = rv.boost_velocity(L, device=device)
    rtol = tol(dtype)[0]
    np.testing.assert_allclose(u, [1.2 / 1.36, 0, 0], rtol=rtol, atol=rtol)
    assert u[0] == pytest.approx(0.88235294, rel=1e-6)
    chi = rv.rapidity(b, device=device)
    assert rv.rapidity(u, device=device) == pytest.approx(2 * chi, rel=rtol * 10)
    R, u2 = rv.wigner_rotation(b, b, device=device)
    np.testing.assert_allclose(R, np.eye(4), atol=rtol * 10)
    np.testing.assert_allclose(u2, u, rtol=rtol * 10)


def test_compose_reference(device, dtype, rng):
    a = rng.normal(size=(50, 4, 4)).astype(dtype)
    b = rng.normal(size=(50, 4, 4)).astype(dtype)
    out = poison((50, 4, 4), dtype)
    rv.compose(a, b, out=out, device=device)
    np.testing.assert_allclose(out, a.astype(np.float64) @ b, rtol=tol(dtype)[0] * 10, atol=tol(dtype)[1] * 10)


def test_wigner_rotation_reference(device, dtype, rng):
    n = 300
    b1 = random_beta(rng, n, 0.9).astype(dtype)
    b2 = random_beta(rng, n, 0.9).astype(dtype)
    R, u = rv.wigner_rotation(b1, b2, device=device)
    R = R.astype(np.float64)
    t = gamma_tol(dtype, b1) * gamma_tol(dtype, b2) / (64 * EPS[np.dtype(dtype).type]) * 4
    # a pure rotation: R00 = 1, orthogonal 3x3 block with det +1
    np.testing.assert_allclose(R[:, 0, 0], 1.0, atol=t)
    np.testing.assert_allclose(R[:, 0, 1:], 0.0, atol=t)
    r3 = R[:, 1:, 1:]
    np.testing.assert_allclose(np.swapaxes(r3, 1, 2) @ r3, np.broadcast_to(np.eye(3), r3.shape), atol=t)
    np.testing.assert_allclose(np.linalg.det(r3), 1.0, atol=t)
    # B(b2) B(b1) = R B(u)
    L = ref_boost_matrix(b2) @ ref_boost_matrix(b1)
    np.testing.assert_allclose(R @ ref_boost_matrix(u), L, atol=t * 4)
    # the Thomas-Wigner angle: cos w = (1 + g + g1 + g2)^2 / ((1 + g)(1 + g1)(1 + g2)) - 1
    g1 = 1 / np.sqrt(1 - np.sum(b1.astype(np.float64) ** 2, -1))
    g2 = 1 / np.sqrt(1 - np.sum(b2.astype(np.float64) ** 2, -1))
    g = g1 * g2 * (1 + np.sum(b1.astype(np.float64) * b2, -1))
    cosw = (1 + g + g1 + g2) ** 2 / ((1 + g) * (1 + g1) * (1 + g2)) - 1
    np.testing.assert_allclose((np.trace(r3, axis1=1, axis2=2) - 1) / 2, cosw, atol=t * 4)


def test_transform_and_poincare(device, dtype, rng):
    n = 100
    x = rng.normal(size=(n, 4)).astype(dtype)
    L = rv.boost_matrix(random_beta(rng, n).astype(dtype), device=device)
    a = rng.normal(size=(n, 4)).astype(dtype)
    out = poison((n, 4), dtype)
    rv.poincare(x, L, a, out=out, device=device)
    ref = np.einsum("nij,nj->ni", L.astype(np.float64), x) + a
    np.testing.assert_allclose(out, ref, rtol=tol(dtype)[0] * 10, atol=tol(dtype)[1] * 100)
    np.testing.assert_allclose(rv.transform(x, L, device=device), ref - a, rtol=tol(dtype)[0] * 10,
                               atol=tol(dtype)[1] * 100)


# -- array kinds ----------------------------------------------------------------------------------

def test_warp_in_warp_out(device, rng):
    beta = random_beta(rng, 10).astype(np.float32)
    x = rng.normal(size=(10, 4)).astype(np.float32)
    wx = wp.array(x, dtype=wp.vec4f, device=device)
    wb = wp.array(beta, dtype=wp.float32, device=device)
    y = rv.boost(wx, wb)
    assert isinstance(y, wp.array) and y.dtype == wp.vec4f and y.shape == (10,) and str(y.device) == device
    np.testing.assert_allclose(y.numpy(), rv.boost(x, beta, device=device), rtol=0, atol=0)
    m = rv.boost_matrix(wb)
    assert isinstance(m, wp.array) and m.shape == (10, 4, 4) and m.dtype == wp.float32


def test_torch_in_torch_out(device, rng):
    torch = pytest.importorskip("torch")
    tdev = "cuda" if device.startswith("cuda") else "cpu"
    x = torch.randn(20, 4, dtype=torch.float64, device=tdev)
    beta = torch.tensor(random_beta(rng, 20), device=tdev)
    y = rv.boost(x, beta)
    assert isinstance(y, torch.Tensor) and y.device.type == tdev and y.dtype == torch.float64
    np.testing.assert_allclose(y.cpu().numpy(), rv.boost(x.cpu().numpy(), beta.cpu().numpy(), device="cpu"),
                               atol=1e-12)


class _DLPackOnly:
    """A producer that offers nothing but DLPack (as JAX and others do)."""

    def __init__(self, a):
        self._a = a

    def __dlpack__(self, **kw):
        return self._a.__dlpack__(**kw)

    def __dlpack_device__(self):
        return self._a.__dlpack_device__()


@pytest.mark.skipif("cpu" not in DEVICES, reason="host DLPack data needs the cpu device")
def test_dlpack_input():
    x = np.random.default_rng(1).normal(size=(6, 4))
    y = rv.boost(_DLPackOnly(x), [0.5, 0, 0], device="cpu")
    np.testing.assert_allclose(rv.to_numpy(y), x @ ref_boost_matrix([0.5, 0, 0]).T, atol=1e-12)


def test_python_numbers_take_primary_dtype(device):
    x = np.ones((3, 4), np.float32)
    y = rv.boost(x, [0.1, 0.2, 0.3], device=device)
    assert y.dtype == np.float32
    assert rv.boost_matrix([0.1, 0.2, 0.3], device=device).dtype == np.float64


def test_empty_batch(device):
    y = rv.boost(np.zeros((0, 4)), np.zeros((0, 3)), device=device)
    assert y.shape == (0, 4)


# -- bad input ------------------------------------------------------------------------------------

@pytest.mark.parametrize("bad", [1.0, 1.5, np.nan, np.inf, -np.inf])
def test_invalid_beta_raises(device, bad):
    beta = np.zeros((4, 3))
    beta[2, 1] = bad
    with pytest.raises(ValueError, match=r"beta: 1 of 4 entries are invalid .*index \(2,\)"):
        rv.boost(np.zeros((4, 4)), beta, device=device)
    with pytest.raises(ValueError, match="beta"):
        rv.lorentz_factor(beta, device=device)
    with pytest.raises(ValueError, match="beta"):
        rv.boost_matrix(beta[:, 1], axis="y", device=device)
    with pytest.raises(ValueError, match="beta2"):
        rv.wigner_rotation(np.zeros(3), beta, device=device)


def test_graph_safe_path_writes_nan_and_mask(device):
    beta = np.array([[0.1, 0, 0], [0.99, 0.5, 0], [np.nan, 0, 0], [0, 0, 0.5]])
    y, valid = rv.boost(np.ones((4, 4)), beta, check=False, return_valid=True, device=device)
    assert valid.dtype == np.uint8 and valid.tolist() == [1, 0, 0, 1]
    assert np.isnan(y[1]).all() and np.isnan(y[2]).all() and np.isfinite(y[[0, 3]]).all()
    g, valid = rv.lorentz_factor(beta, check=False, return_valid=True, device=device)
    assert np.isnan(g[1:3]).all() and valid.tolist() == [1, 0, 0, 1]
    m, valid = rv.boost_matrix(np.array([0.5, 1.0]), axis=0, check=False, return_valid=True, device=device)
    assert valid.tolist() == [1, 0] and np.isnan(m[1]).all()


def test_wrong_last_dimension():
    with pytest.raises(ValueError, match=r"beta: expected shape \(\.\.\., 3\), got \(5, 4\)"):
        rv.boost(np.zeros((5, 4)), np.zeros((5, 4)), device="cpu")
    with pytest.raises(ValueError, match=r"x: expected shape \(\.\.\., 4\)"):
        rv.boost(np.zeros((5, 3)), np.zeros((5, 3)), device="cpu")
    with pytest.raises(ValueError, match=r"L: expected shape \(\.\.\., 4, 4\)"):
        rv.inverse(np.zeros((4, 3)), device="cpu")


def test_batches_that_do_not_broadcast():
    with pytest.raises(ValueError, match=r"batch shapes do not broadcast: x \(5,\), beta \(3,\)"):
        rv.boost(np.zeros((5, 4)), np.zeros((3, 3)), device="cpu")


@pytest.mark.parametrize("dt", [np.int8, np.int16, np.int32, np.int64, np.uint8, np.uint16, np.uint32])
def test_integer_host_arrays_cast_when_exact(device, dt):
    """Integers compute in float64 (exact for these values) unless a float argument fixes the dtype."""
    x = np.array([[3, 1, 0, 2], [5, 0, 1, 1]], dt)
    y = rv.boost(x, [0.6, 0, 0], device=device)
    assert y.dtype == np.float64
    np.testing.assert_array_equal(y, rv.boost(x.astype(np.float64), [0.6, 0, 0], device=device))
    y32 = rv.boost(x, np.array([0.6, 0, 0], np.float32), device=device)
    assert y32.dtype == np.float32
    np.testing.assert_array_equal(y32, rv.boost(x.astype(np.float32), np.array([0.6, 0, 0], np.float32),
                                                device=device))
    assert rv.lorentz_factor(np.zeros((2, 3), dt), device=device).tolist() == [1.0, 1.0]


def test_lossy_integer_casts_raise_type_error():
    big = np.array([[2**53 + 1, 0, 0, 0]], np.int64)
    with pytest.raises(TypeError, match=r"x: int64 value 9007199254740993 does not convert exactly to float64 "
                                        r"\(\|value\| <= 2\*\*53 does\)"):
        rv.boost(big, [0.1, 0, 0], device="cpu")
    with pytest.raises(TypeError, match="x: int64 value -9007199254740993 does not convert exactly"):
        rv.boost(-big, [0.1, 0, 0], device="cpu")
    np.testing.assert_array_equal(rv.boost(big - 1, [0, 0, 0], device="cpu"), (big - 1).astype(np.float64))
    # float32 from the other argument: 2**24 + 1 is the first integer float32 rounds
    x32 = np.zeros((1, 4), np.float32)
    with pytest.raises(TypeError, match=r"a: int32 value 16777217 does not convert exactly to float32"):
        rv.transform(x32, np.eye(4, dtype=np.float32), np.array([2**24 + 1, 0, 0, 0], np.int32), device="cpu")
    y = rv.transform(x32, np.eye(4, dtype=np.float32), np.array([-(2**24), 0, 0, 0], np.int32), device="cpu")
    assert y.dtype == np.float32 and float(y[0, 0]) == -(2.0**24)


@pytest.mark.parametrize("dt", [np.bool_, np.complex128, np.float16])
def test_other_dtypes_raise_type_error(dt):
    with pytest.raises(TypeError, match=rf"beta: expected .*float32 or float64.*{np.dtype(dt).name}"):
        rv.lorentz_factor(np.zeros((2, 3), dt), device="cpu")


def test_integer_device_arrays_raise_type_error(device):
    x = wp.zeros((2, 4), dtype=wp.int32, device=device)
    with pytest.raises(TypeError, match=r"x: expected a float32 or float64 array, got dtype int32 "
                                        r"\(device arrays are not converted\)"):
        rv.boost(x, [0.1, 0, 0])


@pytest.mark.parametrize("order", [">", "<"])
def test_byte_order(device, dtype, order, rng):
    """Non-native NumPy byte orders are swapped to native (on x86 ">" is the swapped one); results are native."""
    beta = random_beta(rng, 5).astype(np.dtype(dtype).newbyteorder(order))
    x = rng.normal(size=(5, 4)).astype(np.dtype(dtype).newbyteorder(order))
    y = rv.boost(x, beta, device=device)
    assert y.dtype == np.dtype(dtype) and y.dtype.isnative
    np.testing.assert_array_equal(y, rv.boost(x.astype(dtype), beta.astype(dtype), device=device))
    np.testing.assert_array_equal(rv.lorentz_factor(beta, device=device), rv.lorentz_factor(beta.astype(dtype),
                                                                                          device=device))


def test_non_native_out_raises():
    out = np.zeros((2, 4), np.dtype(np.float64).newbyteorder("S"))
    with pytest.raises(TypeError, match="out: byte order of dtype .* is not native"):
        rv.boost(np.zeros((2, 4)), np.zeros(3), out=out, device="cpu")


# -- speeds (Python numbers and 0-d arrays) ------------------------------------------------------------------------

def test_lorentz_factor_and_rapidity_of_a_speed(device):
    assert rv.lorentz_factor(0.6, device=device) == 1.25
    assert rv.lorentz_factor(-0.6, device=device) == 1.25
    assert rv.lorentz_factor(0, device=device) == 1.0
    g = rv.lorentz_factor(np.float64(0.6), device=device)
    assert isinstance(g, np.ndarray) and g.shape == () and g.dtype == np.float64
    assert rv.rapidity(0.6, device=device) == pytest.approx(np.arctanh(0.6), rel=1e-15)
    assert rv.rapidity(-0.6, device=device) == rv.rapidity(0.6, device=device)


@pytest.mark.parametrize("speed", [0.0, 1e-9, 0.3, -0.6, 0.999])
def test_speed_equals_the_velocity_along_an_axis(device, dtype, speed):
    """A speed is read as (|b|, 0, 0): the same kernel, so the same digits as the vector, in the speed's dtype."""
    s = np.asarray(speed, dtype)
    for fn in (rv.lorentz_factor, rv.rapidity):
        got = fn(s, device=device)
        assert got.dtype == np.dtype(dtype) and got.shape == ()
        for axis in range(3):
            v = np.zeros(3, dtype)
            v[axis] = s
            assert got == fn(v, device=device)


def test_speed_out_check_and_valid_mask(device):
    out = poison((), np.float64)
    assert rv.lorentz_factor(0.6, out=out, device=device) is out and out == 1.25
    for bad in (1.0, -1.0, 1.5, np.nan, np.inf):
        with pytest.raises(ValueError, match=r"beta: 1 of 1 entries are invalid \(\|beta\| >= 1 or not finite\)"):
            rv.lorentz_factor(bad, device=device)
        with pytest.raises(ValueError, match="beta: 1 of 1 entries are invalid"):
            rv.rapidity(np.float32(bad), device=device)
        g, valid = rv.lorentz_factor(bad, check=False, return_valid=True, device=device)
        assert np.isnan(g) and valid.dtype == np.uint8 and valid == 0
    g, valid = rv.rapidity(0.5, check=False, return_valid=True, device=device)
    assert valid == 1 and g == pytest.approx(np.arctanh(0.5), rel=1e-15)


def test_one_element_arrays_are_not_speeds():
    with pytest.raises(ValueError, match=r"beta: expected shape \(\.\.\., 3\), got \(1,\)"):
        rv.lorentz_factor([0.6], device="cpu")
    with pytest.raises(ValueError, match=r"beta: expected shape \(\.\.\., 3\), got \(\)"):
        rv.lorentz_factor(True, device="cpu")


def test_speed_as_a_0d_torch_tensor(device):
    tdev = "cuda" if device.startswith("cuda") else "cpu"
    torch = pytest.importorskip("torch")
    if tdev == "cuda" and not torch.cuda.is_available():
        pytest.skip("torch has no CUDA")
    g = rv.lorentz_factor(torch.tensor(0.6, dtype=torch.float64, device=tdev))
    assert isinstance(g, torch.Tensor) and g.shape == () and g.device.type == tdev and g.item() == 1.25
    chi = rv.rapidity(torch.tensor(-0.6, dtype=torch.float32, device=tdev))
    assert chi.dtype == torch.float32 and chi.item() == pytest.approx(np.arctanh(0.6), rel=1e-6)


def test_float16_and_objects_raise_type_error():
    with pytest.raises(TypeError, match="float32 or float64"):
        rv.lorentz_factor(np.zeros((2, 3), np.float16), device="cpu")
    with pytest.raises(TypeError, match="beta"):
        rv.lorentz_factor(["a", "b", "c"], device="cpu")


def test_bad_axis_and_device():
    with pytest.raises(ValueError, match="axis: expected None, 'x', 'y', 'z'"):
        rv.boost_matrix(0.5, axis="w")
    with pytest.raises(ValueError, match="device: unknown or unavailable device 'tpu:3'"):
        rv.lorentz_factor([0.1, 0, 0], device="tpu:3")


def test_out_checked():
    with pytest.raises(ValueError, match=r"out: expected shape \(4, 4\), got \(4, 3\)"):
        rv.boost(np.zeros((4, 4)), np.zeros(3), out=np.zeros((4, 3)), device="cpu")
    with pytest.raises(TypeError, match="out: expected dtype float64, got float32"):
        rv.boost(np.zeros((4, 4)), np.zeros(3), out=np.zeros((4, 4), np.float32), device="cpu")


def test_device_array_dtype_mismatch(device):
    x = wp.array(np.zeros((3, 4), np.float32), device=device)
    b = wp.array(np.zeros((3, 3), np.float64), device=device)
    with pytest.raises(TypeError, match="beta: dtype float64 does not match float32 of x"):
        rv.boost(x, b)


@pytest.mark.skipif("cuda:0" not in DEVICES, reason="needs two devices")
def test_arguments_on_different_devices():
    x = wp.zeros((3, 4), dtype=wp.float32, device="cpu")
    b = wp.zeros((3, 3), dtype=wp.float32, device="cuda:0")
    with pytest.raises(ValueError, match="arguments are on different devices: x on cpu, beta on cuda:0"):
        rv.boost(x, b)
    with pytest.raises(ValueError, match="x: is on cpu, but device='cuda:0'"):
        rv.boost(x, np.zeros(3, np.float32), device="cuda:0")


def test_zero_dim_results_for_device_arrays(device):
    """One velocity as a wp.array: the result is a one-element device array (Warp has no 0-d arrays)."""
    b = wp.array(np.array([0.6, 0.0, 0.0]), dtype=wp.float64, device=device)
    g = rv.lorentz_factor(b)
    assert isinstance(g, wp.array) and g.size == 1 and g.numpy().reshape(()) == pytest.approx(1.25, rel=1e-15)
    m = rv.boost_matrix(b)
    assert m.shape == (4, 4)
    # more than four result dimensions from NumPy input on any device
    x = np.zeros((2, 1, 3, 2, 4))
    assert rv.boost(x, [0.1, 0, 0], device=device).shape == (2, 1, 3, 2, 4)


# -- CPU bands (relvis_warp._arrays.launch_bands) and the flat row kernels ----------------------------------------
# A CPU launch is split into bands run side by side; every band must give the values one launch gives, bit for bit,
# whatever the thread count (7 divides none of the sizes) and wherever the cut falls (tiny bands force cuts in small
# batches, along the outer axes and along the rows).


@pytest.fixture(params=[1, None], ids=["tiny-bands", "default-bands"])
def band_min(request, monkeypatch):
    from relvis_warp import _arrays

    if request.param is not None:
        monkeypatch.setattr(_arrays, "BAND_MIN_ELEMENTS", request.param)
    return _arrays.BAND_MIN_ELEMENTS



# (x batch, beta batch): one velocity, a velocity per vector, broadcasts along outer axes and along rows
BAND_CASES = [((1,), ()), ((2,), ()), ((13,), ()), ((1001,), ()), ((1001,), (1001,)), ((5, 1, 7), (1, 6, 1)),
              ((3, 37), (3, 1)), ((37, 3), (37, 1)), ((40961,), ()), ((3, 40961), (3, 1)), ((114689,), ())]


@pytest.mark.requires_cpu
@pytest.mark.parametrize("xb, bb", BAND_CASES, ids=lambda s: "x".join(map(str, s)) or "one")
def test_boost_bands_bit_identical(cpu_threads, band_min, dtype, rng, xb, bb):
    x = (rng.normal(size=xb + (4,)) * 3).astype(dtype)
    beta = random_beta(rng, int(np.prod(bb))).reshape(bb + (3,)).astype(dtype)
    want = one_thread(lambda: rv.boost(x, beta, device="cpu"))
    shape = np.broadcast_shapes(xb, bb) + (4,)
    out = poison(shape, dtype)
    assert rv.boost(x, beta, out=out, device="cpu") is out
    np.testing.assert_array_equal(out, want)
    B = np.broadcast_to(ref_boost_matrix(beta.reshape(-1, 3)).reshape(bb + (4, 4)), shape[:-1] + (4, 4))
    ref = np.einsum("...ij,...j->...i", B, np.broadcast_to(x.astype(np.float64), shape))
    np.testing.assert_allclose(out, ref, atol=gamma_tol(dtype, beta) * np.abs(x).max() * 4, rtol=0)
    np.testing.assert_array_equal(rv.boost(x, beta, active=True, device="cpu"), rv.boost(x, -beta, device="cpu"))


@pytest.mark.requires_cpu
@pytest.mark.parametrize("n", [2, 3, 61, 1000, 40963])
def test_flat_rows_are_the_matrix_path(cpu_threads, band_min, dtype, rng, n):
    """Contiguous rows with one transform take the raw-pointer kernels; their values are the indexed matrix
    path's (a strided x, today's arithmetic) bit for bit, in place too."""
    from relvis_warp._arrays import Call

    beta = random_beta(rng, 1)[0].astype(dtype)
    x = (rng.normal(size=(n, 4)) * 3).astype(dtype)
    xs = np.zeros((n, 2, 4), dtype)
    xs[:, 1] = x
    xs = xs[:, 1]  # the same values, rows not contiguous
    for a, flat in ((x, 1), (xs, 0)):
        call = Call("cpu", {"x": (a, (4,)), "beta": (beta, (3,))})
        assert rv.lorentz._rows_flat(call, "x", call.output((4,))) == flat
    want = rv.boost(xs, beta, device="cpu")
    np.testing.assert_array_equal(rv.boost(x, beta, device="cpu"), want)
    wx = wp.array(x, dtype=wp.types.vector(4, wp.dtype_from_numpy(dtype)), device="cpu")
    assert rv.boost(wx, wp.array(beta, device="cpu"), out=wx, check=False) is wx
    np.testing.assert_array_equal(wx.numpy(), want)
    # transform / poincare: L x (+ a), the same comparison
    L = np.asarray(rv.boost_matrix(beta, device="cpu"))
    a = rng.normal(size=4).astype(dtype)
    np.testing.assert_array_equal(rv.poincare(x, L, a, device="cpu"), rv.poincare(xs, L, a, device="cpu"))
    np.testing.assert_array_equal(rv.transform(x, L, device="cpu"), rv.transform(xs, L, device="cpu"))
    ref = x.astype(np.float64) @ L.astype(np.float64).T + a
    np.testing.assert_allclose(rv.poincare(x, L, a, device="cpu"), ref, rtol=tol(dtype)[0] * 10,
                               atol=tol(dtype)[1] * 100)


@pytest.mark.requires_cpu
@pytest.mark.parametrize("xb, lb", [((1001,), ()), ((1001,), (1001,)), ((7, 301), (7, 1)), ((40961,), ())],
                         ids=lambda s: "x".join(map(str, s)) or "one")
def test_transform_bands_bit_identical(cpu_threads, band_min, dtype, rng, xb, lb):
    x = rng.normal(size=xb + (4,)).astype(dtype)
    L = rng.normal(size=lb + (4, 4)).astype(dtype)
    a = rng.normal(size=lb + (4,)).astype(dtype)
    want = one_thread(lambda: rv.poincare(x, L, a, device="cpu"))
    shape = np.broadcast_shapes(xb, lb) + (4,)
    out = poison(shape, dtype)
    assert rv.poincare(x, L, a, out=out, device="cpu") is out
    np.testing.assert_array_equal(out, want)
    ref = np.einsum("...ij,...j->...i", np.broadcast_to(L.astype(np.float64), shape[:-1] + (4, 4)), x) + a
    np.testing.assert_allclose(out, ref, rtol=tol(dtype)[0] * 10, atol=tol(dtype)[1] * 100)


@pytest.mark.requires_cpu
@pytest.mark.parametrize("batch", [(1001,), (3, 7, 11), (40961,)], ids=lambda s: "x".join(map(str, s)))
def test_element_kernels_bands_bit_identical(cpu_threads, band_min, dtype, rng, batch):
    b1 = random_beta(rng, int(np.prod(batch))).reshape(batch + (3,)).astype(dtype)
    b2 = random_beta(rng, int(np.prod(batch)), 0.6).reshape(batch + (3,)).astype(dtype)
    speed = rng.uniform(-0.9, 0.9, batch).astype(dtype)
    calls = {
        "gamma": lambda: rv.lorentz_factor(b1, device="cpu"),
        "rapidity": lambda: rv.rapidity(b1, device="cpu"),
        "matrix": lambda: rv.boost_matrix(b1, device="cpu"),
        "axis": lambda: rv.boost_matrix(speed, axis="y", active=True, device="cpu"),
        "valid": lambda: rv.boost(np.ones(4, dtype), b1, check=False, return_valid=True, device="cpu")[1],
        "compose": lambda: rv.compose(rv.boost_matrix(b2, device="cpu"), rv.boost_matrix(b1, device="cpu"),
                                      device="cpu"),
        "inverse": lambda: rv.inverse(rv.boost_matrix(b1, device="cpu"), device="cpu"),
        "velocity": lambda: rv.boost_velocity(rv.boost_matrix(b1, device="cpu"), device="cpu"),
        "wigner": lambda: np.concatenate([r.reshape(batch + (-1,)) for r in rv.wigner_rotation(b1, b2, device="cpu")],
                                         axis=-1),
    }
    for name, fn in calls.items():
        np.testing.assert_array_equal(fn(), one_thread(fn), err_msg=name)
    np.testing.assert_allclose(calls["matrix"](), ref_boost_matrix(b1), atol=gamma_tol(dtype, b1), rtol=0)


def test_wigner_rotation_out(device, rng):
    """wigner_rotation writes into a pair of buffers (either may be None)."""
    b1 = random_beta(rng, 30, 0.9)
    b2 = random_beta(rng, 30, 0.9)
    R, u = rv.wigner_rotation(b1, b2, device=device)
    oR, ou = poison((30, 4, 4), np.float64), poison((30, 3), np.float64)
    gR, gu = rv.wigner_rotation(b1, b2, out=(oR, ou), device=device)
    assert gR is oR and gu is ou
    np.testing.assert_array_equal(oR, R)
    np.testing.assert_array_equal(ou, u)
    oR = poison((30, 4, 4), np.float64)
    gR, gu = rv.wigner_rotation(b1, b2, out=[oR, None], device=device)
    assert gR is oR and gu is not ou
    np.testing.assert_array_equal(gu, u)
    with pytest.raises(TypeError, match="out: expected None or a pair"):
        rv.wigner_rotation(b1, b2, out=oR, device=device)
    with pytest.raises(ValueError, match=r"out\[1\]: expected shape"):
        rv.wigner_rotation(b1, b2, out=(None, np.zeros((30, 4))), device=device)


def test_strided_threads():
    """The grid of the grid-stride plan: never more threads than vectors; the CPU's fixed count."""
    cpu = wp.get_device("cpu")
    assert launch_plan.strided_threads(cpu, 10, 4) == 10
    assert launch_plan.strided_threads(cpu, 10**6, 4) == launch_plan.STRIDED_THREADS_CPU


def test_kernel_tables():
    """Every 4D-model kernel module publishes one KernelTable, its float dtypes built at import."""
    from relvis_warp.kernels import camera, common, lorentz, mask, metric, rotation, schlingel
    from relvis_warp.kernels.registry import KernelTable

    for mod in (camera, common, lorentz, metric, rotation, schlingel):
        assert isinstance(mod.KERNELS, KernelTable)
        assert mod.KERNELS.built() == common.FLOATS
    assert mask.KERNELS.built() == mask.MASK_TYPES
    assert mask.KERNELS[wp.uint8].apply_mask is not mask.KERNELS[wp.float32].apply_mask
    assert set(mask.KERNELS[wp.float64].mask) == {wp.float32, wp.uint8}


# -- the ends of the speed range ------------------------------------------------------------------

def ref_speed(beta):
    """|beta| in float64 without underflow: np.hypot twice."""
    b = np.asarray(beta, np.float64)
    return np.hypot(np.hypot(b[..., 0], b[..., 1]), b[..., 2])


@pytest.mark.parametrize("scale", [1e-20, 1e-25, 1e-38, 1e-40, 1e-160, 1e-300, 1e-320])
def test_small_velocities_do_not_underflow(device, dtype, rng, scale):
    """|beta| is scaled before it is squared: the rapidity of a tiny velocity is |beta| (artanh(b) = b to the last
    digit there), not 0, in any direction, down to the subnormal numbers of the dtype."""
    if scale < np.finfo(dtype).smallest_subnormal * 1e3:
        pytest.skip("below the dtype's range")
    d = rng.normal(size=(64, 3))
    d[:8, 1:] = 0.0  # single axes too
    beta = (d * scale).astype(dtype)
    out = poison((64,), dtype)
    rv.rapidity(beta, out=out, device=device)
    ref = ref_speed(beta)
    assert (ref > 0).all()
    # subnormal components carry fewer digits: compare against their own |beta| with a subnormal-aware atol
    atol = 4 * np.finfo(dtype).smallest_subnormal
    np.testing.assert_allclose(out.astype(np.float64), ref, rtol=8 * EPS[np.dtype(dtype).type], atol=atol)
    g = poison((64,), dtype)
    rv.lorentz_factor(beta, out=g, device=device)
    assert (g == 1.0).all()
    x = rng.normal(size=(64, 4)).astype(dtype)
    np.testing.assert_allclose(rv.boost(x, beta, device=device), x, rtol=EPS[np.dtype(dtype).type])
    assert rv.rapidity(np.array([1e-25, 0, 0], np.float32), device=device) == np.float32(1e-25)


def test_gamma_near_light_speed_float32(device, rng):
    """1 - |beta|^2 is formed in float64 inside the float32 kernels: Gamma of float32 velocities in general
    directions up to |beta| = 1 - 1e-6 (Gamma ~ 700) within 4 float32 ulps of the float64 Gamma of the same inputs
    (float32's own rounding of |beta|^2 cost up to a few %)."""
    d = rng.normal(size=(20000, 3))
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    speed = 1.0 - np.geomspace(1e-6, 1e-2, 20000)
    beta = (d * speed[:, None]).astype(np.float32)
    b64 = beta.astype(np.float64)
    ok = np.sum(b64**2, axis=-1) < 1.0  # the float32 inputs themselves: rounding may push a few to |beta| >= 1
    beta = beta[ok]
    ref = 1.0 / np.sqrt(1.0 - np.sum(beta.astype(np.float64) ** 2, axis=-1))
    out = poison(ref.shape, np.float32)
    rv.lorentz_factor(beta, out=out, device=device)
    rel = np.abs(out / ref - 1.0)
    assert rel.max() < 4 * EPS[np.float32], rel.max()
    # the boost's time row carries the same Gamma, the rapidity its artanh
    m = rv.boost_matrix(beta[:500], device=device)
    np.testing.assert_allclose(m[:, 0, 0], ref[:500], rtol=4 * EPS[np.float32])
    chi = rv.rapidity(beta[:500], device=device)
    np.testing.assert_allclose(np.cosh(chi.astype(np.float64)), ref[:500], rtol=1e-4)
