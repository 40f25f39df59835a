"""Gradients of the 4D model's batch functions: wp.Tape for wp.arrays that require grad, torch.autograd for torch
tensors that do. Checked against central finite differences of the forward path in float64, against torch's own
autograd of the same formula (where torch is installed), and the gradient path's values against the forward
path's, bit for bit."""

import numpy as np
import pytest
import warp as wp

import relvis_warp as rv
from relvis_warp.errors import InputError, NotDifferentiableError

ANGLES = ("psi", "theta", "phi", "psi_t", "theta_t", "phi_t")
#: (function, argument names, inner shapes, keyword arguments) of each differentiable call checked below
CASES = {
    "boost": (lambda a, **k: rv.boost(a["x"], a["beta"], **k), {"x": (4,), "beta": (3,)}, {}),
    "boost_active": (lambda a, **k: rv.boost(a["x"], a["beta"], active=True, **k), {"x": (4,), "beta": (3,)}, {}),
    "boost_matrix": (lambda a, **k: rv.boost_matrix(a["beta"], **k), {"beta": (3,)}, {}),
    "axis_boost_matrix": (lambda a, **k: rv.boost_matrix(a["speed"], axis="y", **k), {"speed": ()}, {}),
    "rotation4d": (lambda a, **k: rv.rotation4d(*(a[n] for n in ANGLES), **k), {n: () for n in ANGLES}, {}),
    "rotate4d": (lambda a, **k: rv.rotate4d(a["x"], *(a[n] for n in ANGLES), **k),
                 {"x": (4,)} | {n: () for n in ANGLES}, {}),
    "transform": (lambda a, **k: rv.transform(a["x"], a["L"], a["a"], **k), {"x": (4,), "L": (4, 4), "a": (4,)}, {}),
    "transform_linear": (lambda a, **k: rv.transform(a["x"], a["L"], **k), {"x": (4,), "L": (4, 4)}, {}),
    "projection": (lambda a, **k: rv.projection(a["K"], a["R"], a["T"], **k), {"K": (3, 3), "R": (3, 3), "T": (3,)},
                   {}),
}
BATCH = (5,)


def inputs(rng, case, batch=BATCH, beta_norm=None):
    """Fresh float64 inputs for ``case``; velocities of norm ``beta_norm`` (default: uniform in [0.1, 0.8])."""
    _, shapes, _ = CASES[case]
    out = {}
    for name, inner in shapes.items():
        if name == "beta":
            d = rng.normal(size=batch + (3,))
            d /= np.linalg.norm(d, axis=-1, keepdims=True)
            r = rng.uniform(0.1, 0.8, batch + (1,)) if beta_norm is None else np.full(batch + (1,), beta_norm)
            out[name] = d * r
        elif name == "speed":
            out[name] = rng.uniform(-0.8, 0.8, batch)
        elif name == "K":
            k = np.zeros(batch + (3, 3))
            k[..., 0, 0], k[..., 1, 1] = rng.uniform(300, 900, batch), rng.uniform(300, 900, batch)
            k[..., 0, 2], k[..., 1, 2], k[..., 2, 2] = rng.uniform(100, 400, batch), rng.uniform(100, 300, batch), 1
            k[..., 0, 1] = rng.uniform(-1, 1, batch)
            out[name] = k
        else:
            out[name] = rng.uniform(-1.5, 1.5, batch + inner)
    return out


def forward(case, values, device="cpu"):
    """The forward (non-differentiable) path on host arrays, computed on ``device`` (a compiler may contract a
    multiply-add differently on another device, so bit-for-bit comparisons stay on one)."""
    fn, _, _ = CASES[case]
    return np.asarray(fn(values, device=device))


def loss_grads_fd(case, values, w, h=1e-6, h_beta=None):
    """d(sum w * f)/d(each input) by central differences of the forward path, float64 (step ``h``; ``h_beta`` for
    the velocity, whose scale near |beta| = 1 is 1 - |beta|)."""
    grads = {}
    for name, v in values.items():
        step = h_beta if (h_beta is not None and name == "beta") else h
        g = np.zeros_like(v)
        for idx in np.ndindex(v.shape):
            up = {k: a.copy() for k, a in values.items()}
            dn = {k: a.copy() for k, a in values.items()}
            up[name][idx] += step
            dn[name][idx] -= step
            g[idx] = (np.sum(w * forward(case, up)) - np.sum(w * forward(case, dn))) / (2 * step)
        grads[name] = g
    return grads


def tape_grads(case, values, w, dtype, device):
    """d(sum w * f)/d(each input) through wp.Tape: (result as NumPy, grads by name)."""
    fn, _, _ = CASES[case]
    arrays = {k: wp.array(v.astype(dtype), dtype=wp.float32 if dtype == np.float32 else wp.float64, device=device,
                          requires_grad=True) for k, v in values.items()}
    tape = wp.Tape()
    with tape:
        y = fn(arrays)
    assert isinstance(y, wp.array) and y.requires_grad
    tape.backward(grads={y: wp.array(w.astype(dtype), dtype=y.dtype, device=device)})
    return y.numpy(), {k: a.grad.numpy() for k, a in arrays.items()}


@pytest.mark.parametrize("case", list(CASES))
def test_tape_gradients_match_finite_differences(case, rng, device):
    values = inputs(rng, case)
    y = forward(case, values)
    w = rng.normal(size=y.shape)
    fd = loss_grads_fd(case, values, w)
    got_y, got = tape_grads(case, values, w, np.float64, device)
    np.testing.assert_array_equal(got_y, forward(case, values, device))  # the gradient path's values: the forward's
    for name in values:
        scale = max(1.0, float(np.abs(fd[name]).max()))
        np.testing.assert_allclose(got[name], fd[name], rtol=0, atol=1e-6 * scale, err_msg=name)
    # float32: the same gradients within float32's precision
    y32, got32 = tape_grads(case, values, w, np.float32, device)
    np.testing.assert_array_equal(y32, forward(case, {k: v.astype(np.float32) for k, v in values.items()}, device))
    for name in values:
        scale = max(1.0, float(np.abs(fd[name]).max()))
        np.testing.assert_allclose(got32[name], fd[name], rtol=0, atol=2e-4 * scale, err_msg=name)


@pytest.mark.parametrize("beta_norm", [0.0, 0.9, 0.999, 0.999999])
@pytest.mark.parametrize("case", ["boost", "boost_matrix"])
def test_boost_gradients_at_rest_and_near_light_speed(case, beta_norm, rng, device):
    values = inputs(rng, case, beta_norm=beta_norm)
    y = forward(case, values)
    w = rng.normal(size=y.shape)
    # the velocity's step well inside 1 - |beta|, so that the differences stay on the valid side and the curvature
    # (on that scale) does not show
    fd = loss_grads_fd(case, values, w, h_beta=1e-4 * (1.0 - beta_norm) if beta_norm > 0 else 1e-6)
    _, got = tape_grads(case, values, w, np.float64, device)
    for name in values:
        scale = max(1.0, float(np.abs(fd[name]).max()))
        np.testing.assert_allclose(got[name], fd[name], rtol=0, atol=1e-5 * scale, err_msg=name)
    assert np.all(np.isfinite(got["beta"]))


def test_broadcast_argument_gradient_is_a_sum(rng, device):
    """One velocity for many four-vectors: its gradient sums over them (Warp's adjoint adds atomically)."""
    x = rng.uniform(-1, 1, (7, 4))
    beta = np.array([0.3, -0.2, 0.5])
    w = rng.normal(size=(7, 4))
    xa = wp.array(x, dtype=wp.float64, device=device, requires_grad=True)
    ba = wp.array(beta, dtype=wp.float64, device=device, requires_grad=True)
    tape = wp.Tape()
    with tape:
        y = rv.boost(xa, ba)
    tape.backward(grads={y: wp.array(w, dtype=wp.float64, device=device)})
    each = np.zeros((7, 3))
    for i in range(7):
        _, g = tape_grads("boost", {"x": x[i:i + 1], "beta": beta[None]}, w[i:i + 1], np.float64, device)
        each[i] = g["beta"][0]
    np.testing.assert_allclose(ba.grad.numpy(), each.sum(axis=0), rtol=1e-12, atol=1e-12)
    assert y.shape == (7, 4)


def test_vector_typed_arrays_and_constants(rng, device):
    """wp.vec4d / wp.vec3d arrays work and give a vector-typed result; NumPy arguments are constants."""
    x = rng.uniform(-1, 1, (6, 4))
    beta = rng.uniform(-0.4, 0.4, (6, 3))
    xa = wp.array(x, dtype=wp.vec4d, device=device, requires_grad=True)
    tape = wp.Tape()
    with tape:
        y = rv.boost(xa, beta)
    assert y.dtype == wp.vec4d and y.shape == (6,)
    tape.backward(grads={y: wp.array(np.ones((6, 4)), dtype=wp.vec4d, device=device)})
    _, g = tape_grads("boost", {"x": x, "beta": beta}, np.ones((6, 4)), np.float64, device)
    np.testing.assert_allclose(xa.grad.numpy(), g["x"], rtol=1e-12, atol=1e-12)


def test_gradient_path_errors(rng):
    x = wp.array(rng.uniform(-1, 1, (4, 4)), dtype=wp.float64, requires_grad=True)
    with pytest.raises(InputError, match="out="):
        rv.boost(x, np.zeros(3), out=np.zeros((4, 4)))
    with pytest.raises(InputError, match="return_valid"):
        rv.boost(x, np.zeros(3), return_valid=True)
    with pytest.raises(ValueError, match="invalid"):
        rv.boost(x, np.array([0.6, 0.9, 0.0]))  # |beta| > 1, check=True
    y = rv.boost(x, np.array([0.6, 0.9, 0.0]), check=False)
    assert np.isnan(y.numpy()).all()
    speed = wp.array(np.array([0.5, 1.5]), dtype=wp.float64, requires_grad=True)
    with pytest.raises(ValueError, match=r"beta: 1 of 2 entries are invalid.*index \(1,\)"):
        rv.boost_matrix(speed, axis="x")
    assert np.isnan(rv.boost_matrix(speed, axis="x", check=False).numpy()[1]).all()
    wide = wp.array(rng.uniform(-1, 1, (4, 8)), dtype=wp.float64, requires_grad=True)
    with pytest.raises(InputError, match="contiguous"):
        rv.boost(wide[:, :4], np.zeros(3))
    with pytest.raises(TypeError):
        rv.boost(x, wp.array(np.zeros(3), dtype=wp.float32, requires_grad=True))


# -- torch ---------------------------------------------------------------------------------------------------------


def torch_reference(case, t, torch):
    """The same formulas in torch, for torch's own autograd."""
    if case in ("boost", "boost_active", "boost_matrix"):
        b = t["beta"] * (-1.0 if case == "boost_active" else 1.0)
        g = 1.0 / torch.sqrt(1.0 - (b * b).sum(-1))
        if case == "boost_matrix":
            n = b.shape[:-1]
            m = torch.zeros(n + (4, 4), dtype=b.dtype, device=b.device)
            m[..., 0, 0] = g
            m[..., 0, 1:] = -g[..., None] * b
            m[..., 1:, 0] = -g[..., None] * b
            c = (g * g / (1 + g))[..., None, None]
            m[..., 1:, 1:] = torch.eye(3, dtype=b.dtype, device=b.device) + c * b[..., :, None] * b[..., None, :]
            return m
        x = t["x"]
        bx = (b * x[..., 1:]).sum(-1)
        k = g * g / (1 + g) * bx - g * x[..., 0]
        return torch.cat([(g * (x[..., 0] - bx))[..., None], x[..., 1:] + k[..., None] * b], -1)
    if case == "axis_boost_matrix":
        s = t["speed"]
        g = 1.0 / torch.sqrt(1.0 - s * s)
        m = torch.eye(4, dtype=s.dtype, device=s.device).repeat(s.shape + (1, 1))
        m[..., 0, 0], m[..., 2, 2], m[..., 0, 2], m[..., 2, 0] = g, g, -g * s, -g * s
        return m
    if case in ("rotation4d", "rotate4d"):
        def plane(a, b, s, ang):
            m = torch.eye(4, dtype=ang.dtype, device=ang.device).repeat(ang.shape + (1, 1))
            m[..., a, a], m[..., b, b] = torch.cos(ang), torch.cos(ang)
            m[..., a, b], m[..., b, a] = -s * torch.sin(ang), s * torch.sin(ang)
            return m
        planes = ((1, 2, 1), (1, 3, -1), (2, 3, 1), (0, 3, 1), (0, 2, 1), (0, 1, -1))
        m = None
        for (a, b, s), n in zip(planes, ANGLES, strict=True):
            p = plane(a, b, s, t[n])
            m = p if m is None else m @ p
        return m if case == "rotation4d" else (m @ t["x"][..., None])[..., 0]
    if case in ("transform", "transform_linear"):
        y = (t["L"] @ t["x"][..., None])[..., 0]
        return y + t["a"] if case == "transform" else y
    K = t["K"]
    return torch.cat([K @ t["R"], (K @ t["T"][..., None])], -1)


@pytest.mark.parametrize("case", list(CASES))
def test_torch_autograd(case, rng, device):
    torch = pytest.importorskip("torch")
    if device.startswith("cuda") and not torch.cuda.is_available():
        pytest.skip("torch without CUDA")
    tdev = torch.device(device)
    fn, _, _ = CASES[case]
    values = inputs(rng, case)
    t = {k: torch.tensor(v, dtype=torch.float64, device=tdev, requires_grad=True) for k, v in values.items()}
    y = fn(t)
    assert isinstance(y, torch.Tensor) and y.requires_grad and y.device == tdev
    np.testing.assert_array_equal(y.detach().cpu().numpy(), forward(case, values, device))
    w = torch.tensor(rng.normal(size=tuple(y.shape)), dtype=torch.float64, device=tdev)
    (y * w).sum().backward()
    r = {k: torch.tensor(v, dtype=torch.float64, device=tdev, requires_grad=True) for k, v in values.items()}
    (torch_reference(case, r, torch) * w).sum().backward()
    for k in values:
        np.testing.assert_allclose(t[k].grad.cpu().numpy(), r[k].grad.cpu().numpy(), rtol=1e-10, atol=1e-10,
                                   err_msg=k)
    # finite differences (torch's gradcheck, float64)
    names = list(values)

    def f(*args):
        return fn(dict(zip(names, args, strict=True)))

    assert torch.autograd.gradcheck(f, tuple(torch.tensor(values[k], dtype=torch.float64, device=tdev,
                                                          requires_grad=True) for k in names), eps=1e-6, atol=1e-6)


def test_torch_mixed_and_forward_only(rng):
    torch = pytest.importorskip("torch")
    x = torch.tensor(rng.uniform(-1, 1, (3, 4)), requires_grad=True)
    y = rv.boost(x, np.array([0.1, 0.2, 0.3]))  # a NumPy velocity is a constant
    y.sum().backward()
    assert x.grad is not None and x.grad.shape == (3, 4)
    with torch.no_grad():
        assert not rv.boost(x, np.zeros(3)).requires_grad  # no graph recorded: the forward path
    with pytest.raises(NotDifferentiableError, match="forward-only"):
        rv.lorentz_factor(torch.tensor([0.1, 0.2, 0.3], requires_grad=True))


@pytest.mark.parametrize("nblocks", [1, 3])
def test_one_velocity_backward_kernel(nblocks, rng, device):
    """The block-reduction backward pass for one velocity (what CUDA runs) equals the per-vector one."""
    from relvis_warp.kernels import autodiff as K

    from relvis_warp import _autodiff as A

    n, T = 1000, wp.float64
    x, g = rng.normal(size=(n, 4)), rng.normal(size=(n, 4))
    xv, gv = wp.array(x, dtype=T, device=device), wp.array(g, dtype=T, device=device)
    bv = wp.array(np.array([[0.3, -0.2, 0.5]]), dtype=T, device=device)
    gx1, gb1 = wp.full((n, 4), 5.0, dtype=T, device=device), wp.full((1, 3), 5.0, dtype=T, device=device)
    gx2, gb2 = wp.full((n, 4), 5.0, dtype=T, device=device), wp.full((1, 3), 5.0, dtype=T, device=device)
    ib = wp.array(np.zeros(n, np.int32), dtype=wp.int32, device=device)
    none = wp.empty(0, dtype=wp.int32, device=device)
    wp.launch(K.KERNELS[T].boost_bwd, dim=n, inputs=[xv, none, bv, ib, T(-1.0), gv, gx1, gb1, 1], device=device)
    block = A.SHARED_BLOCK if wp.get_device(device).is_cuda else 1
    wp.launch_tiled(K.KERNELS[T].boost_bwd_shared, dim=[nblocks], block_dim=block, device=device,
                    inputs=[xv, bv, T(-1.0), gv, gx2, gb2.reshape((3,)), 1, nblocks])
    np.testing.assert_array_equal(gx2.numpy(), gx1.numpy())
    np.testing.assert_allclose(gb2.numpy(), gb1.numpy(), rtol=1e-12)
    assert np.all(gb1.numpy() != 5.0)
