"""relvis_warp.func: the Lorentz device functions called per thread from user kernels equal the batch API.

The batch kernels call these same functions, so every comparison is bit for bit (NaN where either is NaN).
Outputs start as a finite sentinel no function returns, so an entry a kernel skipped shows.
"""

from typing import Any

import numpy as np
import pytest
import warp as wp

import relvis_warp.func as rf
from relvis_warp import lorentz

SENTINEL = -7777.0
VEC3 = {np.float32: wp.vec3f, np.float64: wp.vec3d}
VEC4 = {np.float32: wp.vec4f, np.float64: wp.vec4d}
MAT44 = {np.float32: wp.mat44f, np.float64: wp.mat44d}
BAD = [[1.0, 0.0, 0.0], [0.0, -1.5, 0.0], [np.nan, 0.0, 0.0], [0.0, 0.0, np.inf], [0.6, 0.6, 0.6]]


# -- user kernels: generic over the array dtypes, so each call site picks the float32 or float64 overload


@wp.kernel
def k_valid(beta: wp.array(dtype=Any), out: wp.array(dtype=wp.uint8)):
    i = wp.tid()
    out[i] = wp.uint8(1) if rf.valid_beta(beta[i]) else wp.uint8(0)


@wp.kernel
def k_lorentz_factor(beta: wp.array(dtype=Any), out: wp.array(dtype=Any)):
    i = wp.tid()
    out[i] = rf.lorentz_factor(beta[i])


@wp.kernel
def k_rapidity(beta: wp.array(dtype=Any), out: wp.array(dtype=Any)):
    i = wp.tid()
    out[i] = rf.rapidity(beta[i])


@wp.kernel
def k_boost(x: wp.array(dtype=Any), beta: wp.array(dtype=Any), active: int, out: wp.array(dtype=Any)):
    i = wp.tid()
    if active != 0:
        out[i] = rf.boost_active(x[i], beta[i])
    else:
        out[i] = rf.boost(x[i], beta[i])


@wp.kernel
def k_boost_matrix(beta: wp.array(dtype=Any), active: int, out: wp.array(dtype=Any)):
    i = wp.tid()
    if active != 0:
        out[i] = rf.boost_matrix_active(beta[i])
    else:
        out[i] = rf.boost_matrix(beta[i])


@wp.kernel
def k_compose(a: wp.array(dtype=Any), b: wp.array(dtype=Any), out: wp.array(dtype=Any)):
    i = wp.tid()
    out[i] = rf.compose(a[i], b[i])


@wp.kernel
def k_inverse(a: wp.array(dtype=Any), out: wp.array(dtype=Any)):
    i = wp.tid()
    out[i] = rf.lorentz_inverse(a[i])


@wp.kernel
def k_boost_velocity(a: wp.array(dtype=Any), out: wp.array(dtype=Any)):
    i = wp.tid()
    out[i] = rf.boost_velocity(a[i])


@wp.kernel
def k_wigner(b1: wp.array(dtype=Any), b2: wp.array(dtype=Any), out: wp.array(dtype=Any)):
    i = wp.tid()
    out[i] = rf.wigner_rotation(b1[i], b2[i])


@wp.kernel
def k_both_dtypes(b32: wp.array(dtype=wp.vec3f), b64: wp.array(dtype=wp.vec3d), g32: wp.array(dtype=wp.float32),
                  g64: wp.array(dtype=wp.float64)):
    # one kernel, one Python function object, both overloads
    i = wp.tid()
    g32[i] = rf.lorentz_factor(b32[i])
    g64[i] = rf.lorentz_factor(b64[i])


def betas(rng, dtype, n=301, bad=True):
    """Random velocities (uniform directions, speeds up to 0.9999, some tiny), beta = 0, and invalid ones."""
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    s = rng.uniform(0.0, 0.9999, size=(n, 1))
    s[:5, 0] = 10.0 ** rng.uniform(-30, -3, size=5)
    rows = [d * s, np.zeros((1, 3))] + ([np.array(BAD)] if bad else [])
    return np.concatenate(rows).astype(dtype)


def four_vectors(rng, dtype, n):
    return rng.normal(scale=10.0, size=(n, 4)).astype(dtype)


def run_kernel(kernel, device, inputs, out_shape, dtype, extra=()):
    """Launch ``kernel`` over the leading dimension of ``inputs`` (NumPy), into a sentinel-filled output."""
    n = inputs[0].shape[0]
    wp_types = {3: VEC3[dtype], 4: VEC4[dtype], (4, 4): MAT44[dtype]}
    arrs = [wp.array(a, dtype=wp_types[a.shape[1] if a.ndim == 2 else a.shape[1:]], device=device) for a in inputs]
    if out_shape is None:
        out = wp.array(np.full(n, 0xAB, np.uint8), device=device)
    elif out_shape == ():
        out = wp.array(np.full(n, SENTINEL, dtype), device=device)
    else:
        key = out_shape[0] if len(out_shape) == 1 else out_shape
        out = wp.array(np.full((n, *out_shape), SENTINEL, dtype), dtype=wp_types[key], device=device)
    wp.launch(kernel, dim=n, inputs=[*arrs, *extra, out], device=device)
    return out.numpy()


def same_bits(got, want):
    """Equal bit for bit where finite or inf (+0 and -0 differ), NaN in the same places."""
    got, want = np.asarray(got), np.asarray(want)
    assert got.dtype == want.dtype and got.shape == want.shape
    nan = np.isnan(want)
    assert np.array_equal(np.isnan(got), nan)
    ints = {4: np.uint32, 8: np.uint64}[got.dtype.itemsize]
    assert np.array_equal(got[~nan].view(ints), want[~nan].view(ints))


def test_valid_beta(device, dtype, rng):
    b = betas(rng, dtype)
    got = run_kernel(k_valid, device, [b], None, dtype)
    _, want = lorentz.lorentz_factor(b, check=False, return_valid=True, device=device)
    assert np.array_equal(got, want)
    assert got[-len(BAD):].tolist() == [0] * len(BAD) and got[:-len(BAD)].all()


@pytest.mark.parametrize("name", ["lorentz_factor", "rapidity"])
def test_scalar_of_velocity(device, dtype, rng, name):
    b = betas(rng, dtype)
    got = run_kernel({"lorentz_factor": k_lorentz_factor, "rapidity": k_rapidity}[name], device, [b], (), dtype)
    same_bits(got, getattr(lorentz, name)(b, check=False, device=device))
    assert np.isnan(got[-len(BAD):]).all()
    # against NumPy's float64 formula on the valid ones (float32: Gamma up to 1e4 costs digits of the input only)
    speed = np.linalg.norm(b[:-len(BAD)].astype(np.float64), axis=-1)
    ref = 1.0 / np.sqrt((1.0 - speed) * (1.0 + speed)) if name == "lorentz_factor" else np.arctanh(speed)
    rtol = 1e-12 if dtype == np.float64 else 2e-5
    np.testing.assert_allclose(got[:-len(BAD)], ref, rtol=rtol, atol=0 if name == "lorentz_factor" else 1e-30)


@pytest.mark.parametrize("active", [False, True])
def test_boost(device, dtype, rng, active):
    b = betas(rng, dtype)
    x = four_vectors(rng, dtype, len(b))
    got = run_kernel(k_boost, device, [x, b], (4,), dtype, extra=[int(active)])
    same_bits(got, lorentz.boost(x, b, active=active, check=False, device=device))
    assert np.isnan(got[-len(BAD):]).all()
    assert np.array_equal(got[-len(BAD) - 1], x[-len(BAD) - 1])  # beta = 0


@pytest.mark.parametrize("active", [False, True])
def test_boost_matrix(device, dtype, rng, active):
    b = betas(rng, dtype)
    got = run_kernel(k_boost_matrix, device, [b], (4, 4), dtype, extra=[int(active)])
    same_bits(got, lorentz.boost_matrix(b, active=active, check=False, device=device))
    assert np.isnan(got[-len(BAD):]).all()
    same_bits(got[-len(BAD) - 1], np.eye(4, dtype=dtype))  # beta = 0: the identity, +0.0 off the diagonal


def test_compose_and_inverse(device, dtype, rng):
    n = 200
    a = lorentz.boost_matrix(betas(rng, dtype, n, bad=False)[:n], device=device)
    b = rng.normal(size=(n, 4, 4)).astype(dtype)
    got = run_kernel(k_compose, device, [a, b], (4, 4), dtype)
    same_bits(got, lorentz.compose(a, b, device=device))
    got = run_kernel(k_inverse, device, [b], (4, 4), dtype)
    same_bits(got, lorentz.inverse(b, device=device))
    inv = run_kernel(k_inverse, device, [a], (4, 4), dtype)
    rtol, atol = (2e-5, 2e-2) if dtype == np.float32 else (1e-12, 1e-9)  # Gamma up to ~70: entries up to ~5e3
    np.testing.assert_allclose(np.einsum("nij,njk->nik", a.astype(np.float64), inv), np.broadcast_to(np.eye(4),
                               (n, 4, 4)), rtol=rtol, atol=atol)


def test_boost_velocity(device, dtype, rng):
    b = betas(rng, dtype, bad=False)
    L = lorentz.boost_matrix(b, device=device)
    got = run_kernel(k_boost_velocity, device, [L], (3,), dtype)
    same_bits(got, lorentz.boost_velocity(L, device=device))


def test_wigner_rotation(device, dtype, rng):
    b1, b2 = betas(rng, dtype), betas(rng, dtype)
    got = run_kernel(k_wigner, device, [b1, b2], (4, 4), dtype)
    want, _ = lorentz.wigner_rotation(b1, b2, check=False, device=device)
    same_bits(got, want)
    assert np.isnan(got[-len(BAD):]).all()
    same_bits(got[-len(BAD) - 1], np.eye(4, dtype=dtype))  # both zero
    R = got[:-len(BAD)].astype(np.float64)
    atol = 1e-3 if dtype == np.float32 else 1e-9  # a rotation, up to the rounding of products of Gamma ~ 70
    np.testing.assert_allclose(R[:, 0, 0], 1.0, atol=atol)
    np.testing.assert_allclose(np.einsum("nji,njk->nik", R, R), np.broadcast_to(np.eye(4), R.shape), atol=atol)


def test_one_function_takes_both_dtypes(device, rng):
    assert set(rf.lorentz_factor.user_overloads) == {"v3f4", "v3f8"}
    b = betas(rng, np.float64)
    b32, b64 = b.astype(np.float32), b
    g32 = wp.array(np.full(len(b), SENTINEL, np.float32), device=device)
    g64 = wp.array(np.full(len(b), SENTINEL, np.float64), device=device)
    wp.launch(k_both_dtypes, dim=len(b), inputs=[wp.array(b32, dtype=wp.vec3f, device=device),
                                                 wp.array(b64, dtype=wp.vec3d, device=device), g32, g64],
              device=device)
    same_bits(g32.numpy(), lorentz.lorentz_factor(b32, check=False, device=device))
    same_bits(g64.numpy(), lorentz.lorentz_factor(b64, check=False, device=device))


def test_kernels_use_these_functions():
    """The batch kernels' shared helpers are the public device functions (one definition of each formula)."""
    from relvis_warp.kernels import lorentz as k

    for T in (wp.float32, wp.float64):
        ns = k.KERNELS[T]
        assert ns.boost_vec is rf.boost and ns.boost_mat is rf.boost_matrix and ns.valid_beta_func is rf.valid_beta


@wp.kernel
def k_user_step(p: wp.array(dtype=wp.vec4d), beta: wp.array(dtype=wp.vec3d), M: wp.array(dtype=wp.types.matrix((3, 4),
                wp.float64)), angle: wp.array(dtype=wp.float64), p_out: wp.array(dtype=wp.vec4d),
                pix: wp.array(dtype=wp.vec3d)):
    # a simulation step of the kind the device functions are for: rotate, boost, project, all per thread
    i = wp.tid()
    q = rf.rotate4d(p[i], angle[0], wp.float64(0.0), wp.float64(0.0), wp.float64(0.0), wp.float64(0.0),
                    wp.float64(0.0))
    b = rf.boost(q, beta[0])
    p_out[i] = b
    pix[i] = rf.project(M[0], wp.vec3d(b[1], b[2], b[3]))


def test_cuda_graph_of_a_user_kernel(rng):
    """A user kernel calling rotate4d, boost and project captured as a CUDA graph: each replay gives the eager
    launch's results, and a device-side input change between replays is picked up (nothing baked in)."""
    if wp.get_cuda_device_count() == 0:
        pytest.skip("needs a CUDA device")
    from relvis_warp import camera, rotation

    dev = "cuda:0"
    n = 1000
    p = np.c_[rng.uniform(0, 5, n), rng.uniform(-2, 2, (n, 2)), rng.uniform(20, 40, n)]
    K = np.array([[800.0, 0.0, 320.0], [0.0, 800.0, 240.0], [0.0, 0.0, 1.0]])
    M = np.asarray(camera.projection(K, np.eye(3), np.zeros(3)))
    pa = wp.array(p, dtype=wp.vec4d, device=dev)
    ba = wp.array(np.array([[0.0, 0.1, 0.6]]), dtype=wp.vec3d, device=dev)
    Ma = wp.array(M[None], dtype=wp.types.matrix((3, 4), wp.float64), device=dev)
    ang = wp.array(np.array([0.2]), dtype=wp.float64, device=dev)
    po = wp.full(n, wp.vec4d(-7.0, -7.0, -7.0, -7.0), dtype=wp.vec4d, device=dev)
    pix = wp.full(n, wp.vec3d(-7.0, -7.0, -7.0), dtype=wp.vec3d, device=dev)
    args = [pa, ba, Ma, ang, po, pix]
    wp.launch(k_user_step, dim=n, inputs=args, device=dev)  # load the module outside the capture
    with wp.ScopedCapture(device=dev) as cap:
        wp.launch(k_user_step, dim=n, inputs=args, device=dev)
    for a in (0.2, -0.4):
        ang.assign(np.array([a]))
        po.fill_(wp.vec4d(-7.0, -7.0, -7.0, -7.0))
        wp.capture_launch(cap.graph)
        wp.synchronize_device(dev)
        q = np.asarray(rotation.rotate4d(p, a, 0.0, 0.0, 0.0, 0.0, 0.0))
        want = np.asarray(lorentz.boost(q, np.array([0.0, 0.1, 0.6])))
        np.testing.assert_allclose(po.numpy(), want, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(pix.numpy()[:, :2], np.asarray(camera.project_points(M, want[:, 1:])),
                                   rtol=1e-12, atol=1e-9)


@wp.kernel
def k_boost_range(x: wp.array(dtype=Any), beta: wp.array(dtype=Any), chunk: int, out: wp.array(dtype=Any)):
    t = wp.tid()
    rf.boost_range(x, out, t * chunk, chunk, beta[0])


@pytest.mark.parametrize("chunk", [1, 64, 5000])
def test_boost_range(device, dtype, rng, chunk):
    """A block of contiguous four-vectors by one velocity: the batch API's values (bit for bit on the CPU, where both
    run the same loop), the blocks clipped to the array, NaN for an invalid velocity."""
    wt = wp.float32 if dtype == np.float32 else wp.float64
    v4 = wp.types.vector(4, wt)
    v3 = wp.types.vector(3, wt)
    n = 1001
    x = rng.normal(size=(n, 4)).astype(dtype)
    for b in (np.array([0.3, -0.2, 0.5], dtype), np.zeros(3, dtype), np.array([0.9, 0.5, 0.0], dtype)):
        out = wp.full(n, v4(-7.0, -7.0, -7.0, -7.0), dtype=v4, device=device)
        wp.launch(k_boost_range, dim=(n + chunk - 1) // chunk, device=device,
                  inputs=[wp.array(x, dtype=v4, device=device), wp.array(b[None], dtype=v3, device=device), chunk,
                          out])
        got = out.numpy()
        want = np.asarray(lorentz.boost(x, b, check=False, device=device))
        if np.dot(b.astype(np.float64), b) >= 1:
            assert np.isnan(got).all()
        elif wp.get_device(device).is_cpu:
            np.testing.assert_array_equal(got, want)
        else:
            np.testing.assert_allclose(got, want, rtol=1e-6 if dtype == np.float32 else 1e-14, atol=1e-6)
