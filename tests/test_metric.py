"""Cross-dimensional metric (Eq. 37-47) against independent NumPy float64 references.

The reference matrices are written out here from the paper's Eq. 47 (with the bottom-left ``zeta e_z`` read as
S = zeta e_zeta, docs/equations.md), not taken from the library. Characteristic polynomials are checked against
``np.poly`` (eigenvalue-based), products against ``numpy.matmul``. Tolerances: the conftest ``tol(dtype)`` rtol
(float32 2e-5, float64 1e-12), always relative to the magnitude the quantity can have: ``C(4, k) ||M||_F^k``
for the lambda^(4-k) coefficient, the entries of ``|A| |B| ...`` (elementwise absolute values) for products.
The test against the printed Eq. 38-46 only prints which equations agree; it asserts nothing about the paper.
"""

from math import comb

import numpy as np
import pytest
import warp as wp
from conftest import one_thread, poison, tol

from relvis_warp import metric as m

# -- reference: Eq. 47's six factors, transcribed -------------------------------------------------------------


def ref_paths(p: np.ndarray) -> np.ndarray:
    """``(..., 6, 4, 4)`` float64 from ``(..., 4)`` points [S, X, Y, Z], written out entry by entry."""
    p = np.asarray(p, dtype=np.float64)
    S, X, Y, Z = (p[..., i] for i in range(4))
    o = np.zeros_like(S)
    last = [S, -X, -Y, -Z]
    mats = [
        [[o, o, o, Z], [o, X, o, Z], [o, X, Y, Z], last],  # M1: z, zx (Eq. 38)
        [[o, o, o, Z], [o, o, Y, Z], [o, X, Y, Z], last],  # M2: z, zy (Eq. 39)
        [[o, X, o, o], [o, X, o, Z], [o, X, Y, Z], last],  # M3: x, xz (Eq. 40)
        [[o, X, o, o], [o, X, Y, o], [o, X, Y, Z], last],  # M4: x, xy (Eq. 41; Eq. 37)
        [[o, o, Y, o], [o, X, Y, o], [o, X, Y, Z], last],  # M5: y, yx (Eq. 42)
        [[o, o, Y, o], [o, o, Y, Z], [o, X, Y, Z], last],  # M6: y, yz (Eq. 43)
    ]
    return np.stack([np.stack([np.stack(r, axis=-1) for r in mat], axis=-2) for mat in mats], axis=-3)


def ref_poly(mats: np.ndarray) -> np.ndarray:
    """np.poly of every 4x4 matrix: ``(..., 4, 4) -> (..., 5)``."""
    flat = mats.reshape(-1, 4, 4)
    return np.array([np.real(np.poly(a)) for a in flat]).reshape(mats.shape[:-2] + (5,))


def coef_scale(mats: np.ndarray) -> np.ndarray:
    """The magnitude bound C(4, k) ||M||_F^k of the lambda^(4-k) coefficient, ``(..., 4, 4) -> (..., 5)``."""
    f = np.linalg.norm(mats, axis=(-2, -1))
    return np.stack([comb(4, k) * f**k for k in range(5)], axis=-1)


def chain(mats) -> np.ndarray:
    r = mats[0]
    for a in mats[1:]:
        r = r @ a
    return r


def points(rng, shape, dtype):
    """Points with |entries| in [0.25, 2], random signs and a few exact zeros, in ``dtype``."""
    p = rng.uniform(0.25, 2.0, shape + (4,)) * rng.choice([-1.0, 1.0], shape + (4,))
    p[rng.random(shape + (4,)) < 0.05] = 0.0
    return p.astype(dtype)


def close(got, want, scale, dtype):
    rtol = tol(dtype)[0]
    got = np.asarray(got, dtype=np.float64)
    assert got.shape == want.shape
    err = np.abs(got - want)
    bad = err > rtol * scale
    assert not bad.any(), f"{bad.sum()} entries off; worst relative error {np.max(err / scale):.3g} > {rtol}"


# -- matrices -------------------------------------------------------------------------------------------------


def test_paths_table():
    assert [p.eq for p in m.PATHS] == [38, 39, 40, 41, 42, 43]
    assert [p.name for p in m.PATHS] == ["z->zx", "z->zy", "x->xz", "x->xy", "y->yx", "y->yz"]
    assert m.PRINTED_EQS == tuple(range(38, 47))
    assert [(d.axis, d.paths, d.eq) for d in m.DIRECTIONS] == [("x", (3, 2), 44), ("y", (4, 5), 45),
                                                               ("z", (0, 1), 46)]


def test_path_matrices(device, dtype, rng):
    p = points(rng, (5, 7), dtype)
    out = poison((5, 7, 6, 4, 4), dtype)
    got = m.path_matrices(p, out=out, device=device)
    assert got is out and got.dtype == dtype
    # the kernel only copies and negates entries: exact
    np.testing.assert_array_equal(got, ref_paths(p).astype(dtype))


def test_eq37_is_path_x_xy(device, rng):
    """Eq. 37: the 0/+-1 pattern with its columns scaled by [zeta, x, y, z] is path 3 (x -> xy)."""
    pattern = np.array([[0, 1, 0, 0], [0, 1, 1, 0], [0, 1, 1, 1], [1, -1, -1, -1]], dtype=np.float64)
    p = points(rng, (9,), np.float64)
    got = m.path_matrices(p, device=device)[:, 3]
    np.testing.assert_array_equal(got, pattern[None] * p[:, None, :])


def test_characteristic_polynomials(device, dtype, rng):
    p = points(rng, (4, 6), dtype)
    out = poison((4, 6, 6, 5), dtype)
    got = m.characteristic_polynomials(p, out=out, device=device)
    assert got is out
    mats = ref_paths(p)
    close(got, ref_poly(mats), coef_scale(mats), dtype)
    assert np.all(got[..., 0] == 1)


def test_characteristic_polynomials_vieta(device, rng):
    """c3 = -trace M and c0 = det M, a second reference independent of np.poly."""
    p = points(rng, (50,), np.float64)
    got = m.characteristic_polynomials(p, device=device)
    mats = ref_paths(p)
    s = coef_scale(mats)
    assert np.all(np.abs(got[..., 1] + np.trace(mats, axis1=-2, axis2=-1)) <= 1e-12 * s[..., 1])
    assert np.all(np.abs(got[..., 4] - np.linalg.det(mats)) <= 1e-12 * s[..., 4])


def test_direction_matrices(device, dtype, rng):
    p = points(rng, (3, 5), dtype)
    out = poison((3, 5, 3, 4, 4), dtype)
    got = m.direction_matrices(p, out=out, device=device)
    assert got is out
    M = ref_paths(p)
    a = np.abs(M)
    pairs = [(3, 2), (4, 5), (0, 1)]  # x: M4 M3, y: M5 M6, z: M1 M2
    want = np.stack([M[..., i, :, :] @ M[..., j, :, :] for i, j in pairs], axis=-3)
    scale = np.stack([a[..., i, :, :] @ a[..., j, :, :] for i, j in pairs], axis=-3)
    close(got, want, scale + np.finfo(np.float64).tiny, dtype)


def test_direction_polynomials(device, dtype, rng):
    p = points(rng, (3, 5), dtype)
    out = poison((3, 5, 3, 5), dtype)
    got = m.direction_polynomials(p, out=out, device=device)
    assert got is out
    M = ref_paths(p)
    D = np.stack([M[..., 3, :, :] @ M[..., 2, :, :], M[..., 4, :, :] @ M[..., 5, :, :],
                  M[..., 0, :, :] @ M[..., 1, :, :]], axis=-3)
    close(got, ref_poly(D), coef_scale(D), dtype)
    # the order inside a product does not change the polynomial (AB and BA are similar when A is invertible)
    Dr = np.stack([M[..., 2, :, :] @ M[..., 3, :, :], M[..., 5, :, :] @ M[..., 4, :, :],
                   M[..., 1, :, :] @ M[..., 0, :, :]], axis=-3)
    close(got, ref_poly(Dr), coef_scale(Dr), dtype)


def test_metric_product(device, dtype, rng):
    p = points(rng, (6, 4), dtype)
    out = poison((6, 4, 4, 4), dtype)
    got = m.metric_product(p, out=out, device=device)
    assert got is out
    M = ref_paths(p)
    want = chain([M[..., n, :, :] for n in range(6)])
    scale = chain([np.abs(M[..., n, :, :]) for n in range(6)])
    close(got, want, scale + np.finfo(np.float64).tiny, dtype)


def test_metric_surface(device, dtype, rng):
    p = points(rng, (40,), dtype)
    M = ref_paths(p)
    P = chain([M[..., n, :, :] for n in range(6)])
    A = chain([np.abs(M[..., n, :, :]) for n in range(6)])
    p64 = p.astype(np.float64)
    closed = -np.prod(p64, axis=-1) ** 6

    out = poison((40,), dtype)
    det = m.metric_surface(p, "det", out=out, device=device)
    assert det is out
    close(det, np.prod(np.linalg.det(M), axis=-1), np.abs(closed) + np.finfo(np.float64).tiny, dtype)
    close(det, closed, np.abs(closed) + np.finfo(np.float64).tiny, dtype)
    # det of the numerical product: float64 LU of a degree-6 matrix, a looser check of the same quantity
    nz = closed != 0
    np.testing.assert_allclose(np.linalg.det(P)[nz], closed[nz], rtol=1e-8)

    tr = m.metric_surface(p, "trace", out=poison((40,), dtype), device=device)
    close(tr, np.trace(P, axis1=-2, axis2=-1), np.trace(A, axis1=-2, axis2=-1) + 1e-300, dtype)
    fro = m.metric_surface(p, "frobenius", out=poison((40,), dtype), device=device)
    close(fro, np.linalg.norm(P, axis=(-2, -1)), np.linalg.norm(A, axis=(-2, -1)) + 1e-300, dtype)


def test_metric_surface_det_symmetry(device, rng):
    """The default Fig. 14 scalar is invariant under x <-> y and under sign changes of x and y."""
    p = points(rng, (30,), np.float64)
    q = p[:, [0, 2, 1, 3]] * np.array([1.0, -1.0, 1.0, 1.0])
    np.testing.assert_allclose(m.metric_surface(p, device=device), m.metric_surface(q, device=device), rtol=1e-13)


def test_frobenius_no_float32_overflow(device):
    """|S X Y Z| = 1e8: entries of the product ~ 1e16 fit float32, their squares would not."""
    p = np.array([100.0, 100.0, 100.0, 100.0], dtype=np.float32)
    got = float(m.metric_surface(p, "frobenius", device=device))
    M = ref_paths(p.astype(np.float64))
    want = np.linalg.norm(chain([M[n] for n in range(6)]))
    assert np.isfinite(got) and abs(got - want) <= 2e-5 * want


# -- grid --------------------------------------------------------------------------------------------------------


def ref_grid(shape, center, spacing, z, zeta, e):
    h, w = shape
    sx, sy = np.broadcast_to(np.asarray(spacing, dtype=np.float64), (2,))
    x = center[0] + (np.arange(w) - (w - 1) / 2) * sx
    y = center[1] + (np.arange(h) - (h - 1) / 2) * sy
    yy, xx = np.meshgrid(y, x, indexing="ij")
    return np.stack([np.full(xx.shape, zeta * e[0]), xx * e[1], yy * e[2], np.full(xx.shape, z * e[3])], axis=-1)


def test_metric_grid(device, dtype, rng):
    shape = (5, 8)
    center = tuple(rng.uniform(-1, 1, 2))
    spacing = tuple(rng.uniform(0.05, 0.3, 2))
    z, zeta = rng.uniform(0.5, 1.5, 2)
    e = rng.uniform(0.5, 2.0, 4)
    out = poison(shape + (4,), dtype)
    got = m.metric_grid(shape, center=center, spacing=spacing, z=z, zeta=zeta, e=e.astype(dtype), out=out,
                        device=device)
    assert got is out
    want = ref_grid(shape, center, spacing, z, zeta, e.astype(dtype).astype(np.float64))
    close(got, want, np.abs(want) + 1.0, dtype)


@pytest.mark.parametrize("quantity", ["det", "trace", "frobenius"])
def test_metric_surface_grid(device, dtype, rng, quantity):
    shape = (6, 9)
    kw = dict(center=(0.3, -0.2), spacing=0.25, z=1.2, zeta=0.8, e=np.array([1.0, 1.5, 0.5, 2.0], dtype=dtype))
    out = poison(shape, dtype)
    got = m.metric_surface_grid(shape, quantity, out=out, device=device, **kw)
    assert got is out
    grid = m.metric_grid(shape, device=device, **kw)
    assert grid.dtype == dtype
    np.testing.assert_array_equal(got, m.metric_surface(grid, quantity, device=device))
    # and against the float64 reference of the reference grid
    g = ref_grid(shape, kw["center"], kw["spacing"], kw["z"], kw["zeta"], kw["e"].astype(np.float64))
    M = ref_paths(g)
    P = chain([M[..., n, :, :] for n in range(6)])
    A = chain([np.abs(M[..., n, :, :]) for n in range(6)])
    want = {"det": np.prod(np.linalg.det(M), axis=-1), "trace": np.trace(P, axis1=-2, axis2=-1),
            "frobenius": np.linalg.norm(P, axis=(-2, -1))}[quantity]
    scale = {"det": np.abs(np.prod(g, axis=-1)) ** 6, "trace": np.trace(A, axis1=-2, axis2=-1),
             "frobenius": np.linalg.norm(A, axis=(-2, -1))}[quantity]
    # the grid points themselves carry float32 rounding: allow a few ulps per factor of the degree-24 det
    close(got, want, 8 * scale + 1e-300, dtype)


def test_metric_grid_default_dtype():
    assert m.metric_grid((2, 3), device="cpu").dtype == np.float64
    assert m.metric_grid((2, 3), dtype=np.float32, device="cpu").dtype == np.float32
    assert m.metric_surface_grid((0, 3), device="cpu").shape == (0, 3)


# -- shapes, kinds, broadcasting ---------------------------------------------------------------------------------


def test_shapes_and_layouts(device, rng):
    p = points(rng, (2, 3, 4, 5), np.float64)
    want = ref_paths(p)
    np.testing.assert_array_equal(m.path_matrices(p, device=device), want)
    # a single point, a non-contiguous view, an empty batch, nested lists
    np.testing.assert_array_equal(m.path_matrices(p[1, 2, 3], device=device), want[1, 2, 3])
    np.testing.assert_array_equal(m.path_matrices(p[:, ::2, 1], device=device), want[:, ::2, 1])
    assert m.path_matrices(np.zeros((0, 4)), device=device).shape == (0, 6, 4, 4)
    assert m.characteristic_polynomials(np.zeros((3, 0, 4)), device=device).shape == (3, 0, 6, 5)
    np.testing.assert_array_equal(m.path_matrices(p[0, 0, 0].tolist(), device=device), want[0, 0, 0])
    assert m.metric_surface(p[0, 0, 0, 0], device=device).shape == ()


def test_warp_in_warp_out(device, rng):
    p = points(rng, (7,), np.float32)
    a = wp.array(p, dtype=wp.vec4f, device=device)
    got = m.characteristic_polynomials(a)
    assert isinstance(got, wp.array) and str(got.device) == device and got.shape == (7, 6)
    mats = ref_paths(p)
    close(got.numpy(), ref_poly(mats), coef_scale(mats), np.float32)
    P = m.metric_product(a)
    assert isinstance(P, wp.array) and P.shape == (7,)


# -- bad inputs ----------------------------------------------------------------------------------------------------


def to_host(r):
    return np.asarray(r[0] if isinstance(r, tuple) else r)


@pytest.mark.parametrize("fn", [m.path_matrices, m.characteristic_polynomials, m.direction_matrices,
                                m.direction_polynomials, m.metric_product, m.metric_surface])
def test_bad_points(fn):
    with pytest.raises(TypeError, match="points"):
        fn(np.ones((3, 4), dtype=np.bool_), device="cpu")
    # integers convert exactly: the float result
    np.testing.assert_array_equal(to_host(fn(np.ones((3, 4), dtype=np.int32), device="cpu")),
                                  to_host(fn(np.ones((3, 4)), device="cpu")))
    with pytest.raises(TypeError, match="points"):
        fn(np.ones((3, 4), dtype=np.float16), device="cpu")
    with pytest.raises(ValueError, match="points"):
        fn(np.ones((3, 3)), device="cpu")
    with pytest.raises(ValueError, match="points"):
        fn(np.float64(1.0), device="cpu")


def test_bad_outputs():
    p = np.ones((3, 4))
    with pytest.raises(ValueError, match="out"):
        m.path_matrices(p, out=np.empty((3, 4, 4)), device="cpu")
    with pytest.raises(TypeError, match="out"):
        m.characteristic_polynomials(p, out=np.empty((3, 6, 5), dtype=np.float32), device="cpu")
    with pytest.raises(ValueError, match="out"):
        m.metric_surface_grid((2, 3), out=np.empty((3, 2)), device="cpu")


def test_bad_grid_arguments():
    with pytest.raises(ValueError, match="quantity"):
        m.metric_surface(np.ones(4), "norm", device="cpu")
    with pytest.raises(ValueError, match="quantity"):
        m.metric_surface_grid((2, 2), "norm", device="cpu")
    for shape in [(2,), (2, 3, 4), (-1, 2), (2.5, 3), "ab"]:
        with pytest.raises(ValueError, match="shape"):
            m.metric_grid(shape, device="cpu")
    with pytest.raises(ValueError, match="center"):
        m.metric_grid((2, 2), center=(1.0, 2.0, 3.0), device="cpu")
    with pytest.raises(ValueError, match="spacing"):
        m.metric_grid((2, 2), spacing=(1.0, 2.0, 3.0), device="cpu")
    with pytest.raises(ValueError, match="e"):
        m.metric_grid((2, 2), e=(1.0, 2.0, 3.0), device="cpu")
    with pytest.raises(ValueError, match="e"):
        m.metric_grid((2, 2), e=np.ones((2, 4)), device="cpu")
    with pytest.raises(TypeError, match="e"):
        m.metric_grid((2, 2), e=np.ones(4, dtype=np.bool_), device="cpu")


# -- the printed polynomials (Eq. 38-46) ----------------------------------------------------------------------------


def test_printed_polynomials_report(rng):
    """Print, per equation, whether the printed polynomial agrees with the matrices' (asserts only the library)."""
    p = points(rng, (200,), np.float64)
    p[p == 0] = 0.5  # generic points: every monomial nonzero
    res = m.compare_printed(p, device="cpu")
    assert list(res) == list(m.PRINTED_EQS)

    # what must hold: the library side is np.poly of the reference matrices, and the comparison measures it
    M = ref_paths(p)
    D = np.stack([M[..., 3, :, :] @ M[..., 2, :, :], M[..., 4, :, :] @ M[..., 5, :, :],
                  M[..., 0, :, :] @ M[..., 1, :, :]], axis=-3)
    lib = np.concatenate([m.characteristic_polynomials(p, device="cpu"), m.direction_polynomials(p, device="cpu")],
                         axis=-2)
    ref = np.concatenate([ref_poly(M), ref_poly(D)], axis=-2)
    scale = np.concatenate([coef_scale(M), coef_scale(D)], axis=-2)
    close(lib, ref, scale, np.float64)
    printed = m.printed_polynomials(p)
    assert printed.shape == (200, 9, 5) and printed.dtype == np.float64
    for n, eq in enumerate(m.PRINTED_EQS):
        assert res[eq].max_abs == pytest.approx(np.abs(lib[:, n] - printed[:, n]).max(), rel=1e-12, abs=1e-300)

    names = {4: "lambda^4", 3: "lambda^3", 2: "lambda^2", 1: "lambda^1", 0: "lambda^0"}
    print("\nEq. 38-46 as printed vs det(lambda I - M) of the matrices (200 random points):")
    for eq, r in res.items():
        verdict = "agrees" if r.agrees else "DISAGREES in " + ", ".join(names[k] for k in r.disagreeing_powers)
        print(f"  Eq. {eq} {r.what:<26} {verdict:<45} max abs {r.max_abs:.3g}, max rel {r.max_rel:.3g}")


def test_printed_polynomials_inputs():
    with pytest.raises(ValueError, match="points"):
        m.printed_polynomials(np.ones((2, 3)))
    with pytest.raises(TypeError, match="points"):
        m.printed_polynomials(np.ones((2, 4), dtype=np.bool_))
    assert m.printed_polynomials([1.0, 2.0, 3.0, 4.0]).shape == (9, 5)


def test_symbolic_reference(rng):
    """Exact arithmetic (sympy, when installed): the kernels' polynomials and the Eq. 47 determinant."""
    sp = pytest.importorskip("sympy")
    S, X, Y, Z, lam = sp.symbols("S X Y Z lambda")
    sym = ref_paths_symbolic(sp, S, X, Y, Z)
    p = points(rng, (20,), np.float64)
    got = m.characteristic_polynomials(p, device="cpu")
    for n, a in enumerate(sym):
        coeffs = sp.Poly((lam * sp.eye(4) - a).det(), lam).all_coeffs()
        f = sp.lambdify((S, X, Y, Z), coeffs, "numpy")
        want = np.stack([np.broadcast_to(np.asarray(c, dtype=np.float64), (20,)) for c in f(*p.T)], axis=-1)
        close(got[:, n], want, coef_scale(ref_paths(p)[:, n]), np.float64)
        print(f"\n  M{n + 1} ({m.PATHS[n].name}): det(lambda I - M) coefficients {coeffs[1:]}")
    prod = sym[0]
    for a in sym[1:]:
        prod = prod * a
    assert sp.expand(prod.det() + (S * X * Y * Z) ** 6) == 0


def ref_paths_symbolic(sp, S, X, Y, Z):
    last = [S, -X, -Y, -Z]
    return [sp.Matrix(r) for r in (
        [[0, 0, 0, Z], [0, X, 0, Z], [0, X, Y, Z], last],
        [[0, 0, 0, Z], [0, 0, Y, Z], [0, X, Y, Z], last],
        [[0, X, 0, 0], [0, X, 0, Z], [0, X, Y, Z], last],
        [[0, X, 0, 0], [0, X, Y, 0], [0, X, Y, Z], last],
        [[0, 0, Y, 0], [0, X, Y, 0], [0, X, Y, Z], last],
        [[0, 0, Y, 0], [0, 0, Y, Z], [0, X, Y, Z], last],
    )]


def test_bands_any_thread_count(rng, cpu_threads):
    """CPU bands of the element kernels (1, 2 or 7 threads) give the single-launch values bit for bit."""
    p = rng.normal(size=(2, 60007, 4))

    def run():
        return m.metric_product(p, device="cpu"), m.metric_surface(p, "det", device="cpu")

    got, want = run(), one_thread(run)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, w)


def test_printed_polynomials_kinds(device, rng):
    """printed_polynomials: float64 in the kind of ``points`` (a wp.array on its device), and out=."""
    p = points(rng, (7,), np.float32)
    ref = m.printed_polynomials(p)
    assert isinstance(ref, np.ndarray) and ref.dtype == np.float64 and ref.shape == (7, 9, 5)
    wp_p = wp.array(p, dtype=wp.vec4f, device=device)
    got = m.printed_polynomials(wp_p)  # vector-typed in, matrix-typed (9, 5) float64 out
    assert isinstance(got, wp.array) and str(got.device) == str(wp.get_device(device))
    assert got.shape == (7,) and got.dtype._wp_scalar_type_ == wp.float64
    np.testing.assert_array_equal(got.numpy().reshape(7, 9, 5), ref)
    buf = poison((7, 9, 5), np.float64)
    assert m.printed_polynomials(p, out=buf, device=device) is buf
    np.testing.assert_array_equal(buf, ref)
    with pytest.raises(TypeError, match="out"):
        m.printed_polynomials(p, out=np.zeros((7, 9, 5), np.float32), device=device)
