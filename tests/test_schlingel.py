"""Schlingel diagram (Eq. 11-16, Fig. 4) and DoF counts (Eq. 34-36) against NumPy float64 references."""

import numpy as np
import pytest
import warp as wp
from conftest import one_thread, poison, tol

import relvis_warp as rv
from relvis_warp import schlingel as S

FORMS = ["positive", "unrestricted", "temporal_positive"]

# Eq. 11-16 as printed: E_k = span{first, second}; coordinates named, not indexed, to stay independent of the code
SPANS = {
    "E1": ("x", "zeta"), "E2": ("y", "zeta"), "E3": ("x", "y"),
    "E4": ("y", "z"), "E5": ("x", "z"), "E6": ("z", "zeta"),
}
COMPONENT = {"zeta": 0, "x": 1, "y": 2, "z": 3}  # Eq. 2: [zeta, x, y, z]


# -- references ---------------------------------------------------------------------------------------------
def ref_fold(p, form):
    """Fig. 4: (a) positive course = magnitudes of all coordinates, (b) signed, (c) |zeta| with signed space."""
    q = np.asarray(p, dtype=np.float64).copy()
    if form == "positive":
        q = np.abs(q)
    elif form == "temporal_positive":
        q[..., 0] = np.abs(q[..., 0])
    return q


def ref_project(p, form):
    q = ref_fold(p, form)
    rows = [np.stack([q[..., COMPONENT[a]], q[..., COMPONENT[b]]], axis=-1) for a, b in SPANS.values()]
    return np.stack(rows, axis=-2)


def ref_membership(p, atol):
    p = np.asarray(p, dtype=np.float64)
    m = np.zeros(p.shape[:-1], dtype=np.uint8)
    for bit, span in enumerate(SPANS.values()):
        others = [COMPONENT[c] for c in COMPONENT if c not in span]
        inside = np.all(np.abs(p[..., others]) <= atol, axis=-1) & ~np.isnan(p).any(axis=-1)
        m |= (inside.astype(np.uint8) << bit).astype(np.uint8)
    return m


def ref_dominant(p):
    """argmax of the projection's squared length a^2 + b^2 over E1..E6; first on ties; -1 at 0 or NaN."""
    p = np.asarray(p, dtype=np.float64)
    sq = np.stack([p[..., COMPONENT[a]] ** 2 + p[..., COMPONENT[b]] ** 2 for a, b in SPANS.values()], axis=-1)
    r = np.argmax(sq, axis=-1).astype(np.int32)
    bad = np.any(np.isnan(p), axis=-1) | np.all(p == 0, axis=-1)
    r[bad] = -1
    return r


def random_points(rng, shape, dtype, scale=3.0):
    return (rng.standard_normal(shape + (4,)) * scale).astype(dtype)


# -- the plane table ----------------------------------------------------------------------------------------
def test_planes_table_matches_eq_11_16():
    assert list(S.PLANES) == ["E1", "E2", "E3", "E4", "E5", "E6"]
    for name, (first, second) in SPANS.items():
        axes, temporal = S.PLANES[name]
        assert axes == (COMPONENT[first], COMPONENT[second])
        # the paper: temporal E1, E2, E6; non-temporal E3, E4, E5
        assert temporal == (name in ("E1", "E2", "E6"))
        assert S.is_temporal(name) == temporal
    assert S.plane_labels()["E1"] == ("x*", "zeta")
    assert S.plane_labels()["E6"] == ("z*", "zeta")
    assert S.plane_labels()["E4"] == ("y*", "z*")
    assert S.plane_labels(tex=True)["E1"] == (r"$x^{*}$", r"$\zeta$")
    # the six planes are all six coordinate pairs of R^4, once each
    assert len({frozenset(a) for a, _ in S.PLANES.values()}) == 6
    with pytest.raises(TypeError):
        S.PLANES["E7"] = ((0, 1), True)


# -- projection ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("form", FORMS)
def test_project_matches_reference(device, dtype, rng, form):
    p = random_points(rng, (3, 5), dtype)
    out = poison((3, 5, 6, 2), dtype)
    got = S.schlingel_project(p, form, out=out, device=device)
    assert got is out
    rtol, atol = tol(dtype)
    np.testing.assert_allclose(got, ref_project(p, form), rtol=rtol, atol=atol)
    assert not np.isnan(got).any()


@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("plane", list(SPANS))
def test_plane_matches_reference(device, dtype, rng, form, plane):
    p = random_points(rng, (17,), dtype)
    out = poison((17, 2), dtype)
    got = S.schlingel_plane(p, plane, form, out=out, device=device)
    assert got is out
    rtol, atol = tol(dtype)
    r = list(SPANS).index(plane)
    np.testing.assert_allclose(got, ref_project(p, form)[:, r, :], rtol=rtol, atol=atol)
    np.testing.assert_array_equal(got, S.schlingel_project(p, form, device=device)[:, r, :])


@pytest.mark.parametrize("shape", [(), (1,), (7,), (2, 3, 5), (2, 1, 3, 2, 2)])
def test_project_shapes(device, dtype, rng, shape):
    p = random_points(rng, shape, dtype)
    got = S.schlingel_project(p, device=device)
    assert isinstance(got, np.ndarray) and got.dtype == dtype and got.shape == shape + (6, 2)
    rtol, atol = tol(dtype)
    np.testing.assert_allclose(got, ref_project(p, "unrestricted"), rtol=rtol, atol=atol)
    one = S.schlingel_plane(p, "E5", device=device)
    assert one.shape == shape + (2,)


def test_project_empty_and_strided(device, dtype, rng):
    assert S.schlingel_project(np.zeros((0, 4), dtype), device=device).shape == (0, 6, 2)
    base = random_points(rng, (6, 8), dtype)
    p = base[::2, ::3]  # non-contiguous batch
    np.testing.assert_allclose(S.schlingel_project(p, "positive", device=device), ref_project(p, "positive"),
                               *tol(dtype))


def test_project_python_input_is_float64(device):
    got = S.schlingel_project([1, -2, 3, -4], "positive", device=device)
    assert got.dtype == np.float64
    np.testing.assert_array_equal(got, [[2, 1], [3, 1], [2, 3], [3, 4], [2, 4], [4, 1]])


def test_project_warp_array_in_warp_out(device, dtype, rng):
    p = random_points(rng, (9,), dtype)
    wa = wp.array(p, dtype=wp.types.vector(4, {np.float32: wp.float32, np.float64: wp.float64}[dtype]),
                  device=device)
    got = S.schlingel_project(wa, "temporal_positive")
    assert isinstance(got, wp.array) and str(got.device) == str(wa.device)
    np.testing.assert_allclose(rv.to_numpy(got).reshape(9, 6, 2), ref_project(p, "temporal_positive"), *tol(dtype))


def test_forms_relations(device, dtype, rng):
    p = random_points(rng, (50,), dtype)
    u = S.schlingel_project(p, "unrestricted", device=device)
    a = S.schlingel_project(p, "positive", device=device)
    c = S.schlingel_project(p, "temporal_positive", device=device)
    # (a) is the magnitude of (b) everywhere
    np.testing.assert_array_equal(a, np.abs(u))
    # (c): Euclidean planes E3, E4, E5 and the spatial column of the temporal planes stay signed
    np.testing.assert_array_equal(c[:, 2:5], u[:, 2:5])
    temporal = [0, 1, 5]
    np.testing.assert_array_equal(c[:, temporal, 0], u[:, temporal, 0])
    np.testing.assert_array_equal(c[:, temporal, 1], np.abs(u[:, temporal, 1]))
    assert (a >= 0).all() and (c[:, temporal, 1] >= 0).all()
    # (b) is exact: the plane coordinates are the four-vector's components bit for bit
    np.testing.assert_array_equal(u[:, 0], p[:, [1, 0]])


def test_nan_passes_through(device, dtype):
    p = np.array([np.nan, 1.0, 2.0, 3.0], dtype)
    got = S.schlingel_project(p, "positive", device=device)
    np.testing.assert_array_equal(np.isnan(got), [[False, True], [False, True], [False, False],
                                                  [False, False], [False, False], [False, True]])


def test_boost_along_x_leaves_e4(device, dtype, rng):
    # Eq. 4: a boost along x changes only zeta and x, so E4 = span{y*, z*} keeps every point
    p = random_points(rng, (20,), dtype, scale=1.0)
    moved = rv.boost(p, [0.8, 0.0, 0.0], device=device)
    np.testing.assert_array_equal(S.schlingel_plane(moved, "E4", device=device),
                                  S.schlingel_plane(p, "E4", device=device))


# -- membership and dominant plane -------------------------------------------------------------------------
def test_membership_matches_reference(device, dtype, rng):
    p = random_points(rng, (4, 64), dtype)
    p[rng.random(p.shape) < 0.5] = 0  # many points on planes and axes
    out = poison((4, 64), np.uint8)
    got = S.schlingel_membership(p, out=out, device=device)
    assert got is out
    np.testing.assert_array_equal(got, ref_membership(p, 0.0))
    q = p + (rng.standard_normal(p.shape) * 1e-3).astype(dtype)
    np.testing.assert_array_equal(S.schlingel_membership(q, atol=0.01, device=device), ref_membership(q, 0.01))


@pytest.mark.parametrize("point, mask", [
    ([0, 0, 0, 0], 63),            # the origin: all six planes
    ([0, 2, 0, 0], 1 | 4 | 16),    # on x*: E1, E3, E5
    ([0, 0, -2, 0], 2 | 4 | 8),    # on y*: E2, E3, E4
    ([0, 0, 0, 2], 8 | 16 | 32),   # on z*: E4, E5, E6
    ([3, 0, 0, 0], 1 | 2 | 32),    # on zeta: E1, E2, E6
    ([0, 1, 2, 0], 4),             # at rest (zeta = 0, Fig. 3), z = 0: E3 only
    ([1, 0, 0, 2], 32),            # E6 only
    ([1, 2, 3, 4], 0),             # a general point: none
    ([np.nan, 0, 0, 0], 0),        # NaN anywhere: none
    ([0, np.nan, 0, 0], 0),
])
def test_membership_cases(device, dtype, point, mask):
    assert int(S.schlingel_membership(np.array(point, dtype), device=device)) == mask


def test_dominant_matches_reference(device, dtype, rng):
    p = random_points(rng, (3, 40), dtype)
    out = poison((3, 40), np.int32)
    got = S.schlingel_dominant(p, out=out, device=device)
    assert got is out
    np.testing.assert_array_equal(got, ref_dominant(p))
    # the same for every Fig. 4 form (magnitudes decide)
    np.testing.assert_array_equal(S.schlingel_dominant(ref_fold(p, "positive").astype(dtype), device=device), got)


def test_dominant_nan_anywhere_is_undefined(device, dtype, rng):
    """A NaN in any coordinate gives -1, whatever the others (finite, infinite, zero): the kernel tests NaN
    explicitly instead of relying on comparison or max/min NaN rules, which differ between backends."""
    p = random_points(rng, (8, 40), dtype)
    p[rng.random(p.shape) < 0.2] = np.nan
    p[:, :4] = [[np.nan, 1, 2, 3], [1, np.nan, 2, 3], [1, 2, np.nan, 3], [1, 2, 3, np.nan]]
    p[:, 4:8] = [[np.nan, np.inf, np.inf, 0], [0, 0, 0, np.nan], [np.nan] * 4, [-np.inf, np.nan, -np.inf, 1e30]]
    out = poison(p.shape[:-1], np.int32)
    got = S.schlingel_dominant(p, out=out, device=device)
    assert got is out
    nan = np.isnan(p).any(axis=-1)
    assert nan.sum() > 40 and (~nan).sum() > 40  # both kinds present
    np.testing.assert_array_equal(got[nan], -1)
    np.testing.assert_array_equal(got[~nan], ref_dominant(p[~nan]))


@pytest.mark.parametrize("point, index", [
    ([0.5, 1, 2, 3], 3),           # the two largest magnitudes are y, z: E4
    ([-4, 3, 0, 0], 0),            # zeta and x: E1
    ([5, 0, 0, -6], 5),            # zeta and z: E6
    ([0, 1, 1, 0], 2),             # tie (x, y) vs (x, zeta)... the top pair {x, y}: E3
    ([1, 1, 1, 1], 0),             # all tie: the first plane, E1
    ([0, 2, 0, 0], 0),             # on x*: E1, E3, E5 tie: E1
    ([0, 0, 0, 0], -1),            # origin: undefined
    ([np.nan, 1, 2, 3], -1),       # NaN: undefined
    ([np.inf, 0, 2, 1], 1),        # inf is the largest magnitude: zeta and y: E2
    ([1e30, 3e30, 0, 0], 0),       # no overflow in float32 (no squares)
])
def test_dominant_cases(device, dtype, point, index):
    assert int(S.schlingel_dominant(np.array(point, dtype), device=device)) == index


# -- DoF counts (Eq. 34-36) ---------------------------------------------------------------------------------
@pytest.mark.parametrize("N, counts", [(1, (0, 1)), (2, (1, 2)), (3, (3, 3)), (4, (6, 4))])
def test_dof_counts_eq_35(N, counts):
    assert S.dof_counts(N) == counts


def test_dof_counts_general():
    assert S.dof_counts(0) == (0, 0)
    for n in range(0, 30):
        nr, nt = S.dof_counts(n)
        assert nr == 0.5 * n**2 - 0.5 * n and nt == n  # Eq. 34, second form
        assert isinstance(nr, int) and isinstance(nt, int)
    assert S.dof_counts(np.int64(5)) == (10, 5)
    # the 10 DoF of R^4: 6 rotations (one per Schlingel plane) and 4 translations (one per axis)
    assert S.dof_counts(4) == (len(S.PLANES), len(S.AXES))


@pytest.mark.parametrize("N, exc", [(-1, ValueError), (2.0, TypeError), (True, TypeError), ("3", TypeError),
                                    (None, TypeError)])
def test_dof_counts_rejects(N, exc):
    with pytest.raises(exc, match="N:"):
        S.dof_counts(N)


# -- exceptions ---------------------------------------------------------------------------------------------
def test_bad_shape(device):
    with pytest.raises(ValueError, match=r"points: expected shape \(\.\.\., 4\)"):
        S.schlingel_project(np.zeros((5, 3)), device=device)
    with pytest.raises(ValueError, match="points"):
        S.schlingel_plane(np.zeros(3), "E1", device=device)
    with pytest.raises(ValueError, match="points"):
        S.schlingel_membership(np.zeros((2, 5)), device=device)
    with pytest.raises(ValueError, match="points"):
        S.schlingel_dominant(np.zeros((2, 5)), device=device)


@pytest.mark.parametrize("form", ["bogus", "Positive", "a", None, 1])
def test_bad_form(device, form):
    with pytest.raises(ValueError, match="form: expected one of 'positive', 'unrestricted', 'temporal_positive'"):
        S.schlingel_project(np.zeros(4), form, device=device)
    with pytest.raises(ValueError, match="form:"):
        S.schlingel_plane(np.zeros(4), "E1", form, device=device)


@pytest.mark.parametrize("plane", ["E0", "E7", "e1", 1, None, ["E1"]])
def test_bad_plane(device, plane):
    with pytest.raises(ValueError, match="plane: expected one of 'E1', 'E2', 'E3', 'E4', 'E5', 'E6'"):
        S.schlingel_plane(np.zeros(4), plane, device=device)
    with pytest.raises(ValueError, match="plane:"):
        S.is_temporal(plane)


@pytest.mark.parametrize("int_dtype", [np.int32, np.int64, np.uint8])
def test_integer_points_cast_exactly(device, int_dtype, rng):
    """Integer points convert exactly to float64: the same results as float input; bool is refused."""
    p = rng.integers(-5, 6, size=(7, 4)).astype(int_dtype) if int_dtype != np.uint8 else \
        rng.integers(0, 6, size=(7, 4)).astype(np.uint8)
    for f in (S.schlingel_project, S.schlingel_membership, S.schlingel_dominant):
        np.testing.assert_array_equal(f(p, device=device), f(p.astype(np.float64), device=device))
    with pytest.raises(TypeError, match="points"):
        S.schlingel_project(p.astype(bool), device=device)


def test_bad_out(device, dtype):
    p = np.zeros((3, 4), dtype)
    with pytest.raises(ValueError, match="out: expected shape"):
        S.schlingel_project(p, out=np.zeros((3, 6), dtype), device=device)
    other = np.float64 if dtype == np.float32 else np.float32
    with pytest.raises(TypeError, match="out: expected dtype"):
        S.schlingel_project(p, out=np.zeros((3, 6, 2), other), device=device)
    with pytest.raises(TypeError, match="out: expected dtype"):
        S.schlingel_membership(p, out=np.zeros(3, np.int32), device=device)


@pytest.mark.parametrize("atol, exc", [(-1.0, ValueError), (np.nan, ValueError), (np.inf, ValueError),
                                       ("x", TypeError), (None, TypeError)])
def test_bad_atol(device, atol, exc):
    with pytest.raises(exc, match="atol"):
        S.schlingel_membership(np.zeros(4), atol=atol, device=device)


@pytest.mark.parametrize("shape", [(120001,), (3, 41003)], ids=["flat", "batch"])
def test_bands_any_thread_count(rng, cpu_threads, shape):
    """CPU bands (1, 2 or 7 threads; the flat batch is cut along its vectors, the (3, n) one too: 3 rows are too few
    to cut) give the single-launch values bit for bit; NaN points and exact zeros included."""
    x = rng.normal(size=shape + (4,))
    x[..., ::97, 1:3] = 0.0
    x[..., ::101, 2] = np.nan

    def run():
        return [S.schlingel_project(x, device="cpu"), S.schlingel_plane(x, "E3", device="cpu"),
                S.schlingel_membership(x, device="cpu"), S.schlingel_dominant(x, device="cpu")]

    got, want = run(), one_thread(run)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, w)
