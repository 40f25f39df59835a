"""Property tests (hypothesis): boost invariants, and the integer kernels against NumPy and OpenCV, exactly.

Examples are derandomized (the same on every run and in CI), small (at most a few hundred pixels or 16 vectors)
and 100 per test: Warp compiles each kernel once, so the file takes seconds on 2 cores once the kernel cache is
warm (about 25 s cold). The device parameter comes from conftest's DEVICES (the ``device`` fixture
cannot be combined with ``@given``).
"""

import warnings

import numpy as np
import pytest
from conftest import DEVICES
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import relvis_warp as rv
from relvis_warp import frames as F

cv2 = pytest.importorskip("cv2")

# On a failure hypothesis's pytest plugin imports its patch writer, and with it libcst where installed, whose import
# warns (mypy_extensions' DeprecationWarning); filterwarnings = error would turn the failure into an INTERNALERROR.
with warnings.catch_warnings():
    warnings.simplefilter("ignore", DeprecationWarning)
    try:
        import hypothesis.extra._patching  # noqa: F401
    except Exception:  # private and optional: without it hypothesis skips the patch itself
        pass

PROPS = settings(max_examples=100, derandomize=True, deadline=None, database=None, print_blob=True,
                 suppress_health_check=[HealthCheck.too_slow])
FEW = settings(PROPS, max_examples=40)
EPS = {np.float32: float(np.finfo(np.float32).eps), np.float64: float(np.finfo(np.float64).eps)}
#: below the smallest normal number rounding (and a flush to zero) is absolute: tolerances get this floor
TINY = {np.float32: float(np.finfo(np.float32).tiny), np.float64: float(np.finfo(np.float64).tiny)}
on_devices = pytest.mark.parametrize("device", DEVICES)

# -- strategies ------------------------------------------------------------------------------------------------

finite = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False, width=64)


@st.composite
def velocities(draw, n, vmax=0.999):
    """``(n, 3)`` velocities with |beta| <= vmax: a direction (any, the x axis for a zero draw) times a speed."""
    d = draw(hnp.arrays(np.float64, (n, 3), elements=st.floats(-1, 1, width=64)))
    norm = np.linalg.norm(d, axis=-1, keepdims=True)
    d = np.where(norm > 1e-6, d / np.where(norm > 1e-6, norm, 1), [1.0, 0.0, 0.0])
    speed = draw(hnp.arrays(np.float64, (n, 1), elements=st.floats(0, vmax, width=64)))
    return d * speed


def four_vectors(n):
    return hnp.arrays(np.float64, (n, 4), elements=finite)


def assert_within(err, tol, what):
    """``err <= tol`` everywhere (both may be 0: an exact zero vector), naming the worst ratio on failure."""
    err, tol = np.broadcast_arrays(np.asarray(err, np.float64), np.asarray(tol, np.float64))
    bad = err > tol
    if bad.any():
        i = np.unravel_index(np.argmax(np.where(bad, err / np.maximum(tol, 1e-300), 0)), err.shape)
        raise AssertionError(f"{what}: {int(bad.sum())} of {err.size} beyond tolerance; worst {err[i]:.3g} > "
                             f"{tol[i]:.3g} at {tuple(int(j) for j in i)}")


def gamma(beta):
    return 1.0 / np.sqrt(1.0 - np.sum(np.asarray(beta, np.float64) ** 2, axis=-1))


def interval(v):
    return v[..., 0] ** 2 - np.sum(v[..., 1:] ** 2, axis=-1)


def cast(beta, dtype):
    """``beta`` in ``dtype``, shrunk where rounding up would reach |beta| = 1 (float32 near the bound)."""
    b = beta.astype(dtype)
    while (np.sum(b.astype(np.float64) ** 2, axis=-1) >= 1).any():
        b = (b * dtype(0.999)).astype(dtype)
    return b


dtypes = pytest.mark.parametrize("dtype", [np.float32, np.float64], ids=["f32", "f64"])


# -- boosts ----------------------------------------------------------------------------------------------------

@on_devices
@dtypes
@PROPS
@given(data=st.data(), n=st.integers(1, 16))
def test_boost_preserves_the_minkowski_norm(device, dtype, data, n):
    x = data.draw(four_vectors(n)).astype(dtype)
    beta = cast(data.draw(velocities(n)), dtype)
    y = rv.boost(x, beta, device=device).astype(np.float64)
    # the interval's rounding is relative to its terms, the squared coordinates (measured: <= 6 eps of them)
    scale = np.sum(y**2, axis=-1) + np.sum(x.astype(np.float64) ** 2, axis=-1)
    err = np.abs(interval(y) - interval(x.astype(np.float64)))
    assert_within(err, 16 * EPS[dtype] * scale + TINY[dtype], "interval")


@on_devices
@dtypes
@PROPS
@given(data=st.data(), n=st.integers(1, 16))
def test_boost_by_minus_beta_is_the_inverse(device, dtype, data, n):
    x = data.draw(four_vectors(n)).astype(dtype)
    beta = cast(data.draw(velocities(n)), dtype)
    back = rv.boost(rv.boost(x, beta, device=device), -beta, device=device).astype(np.float64)
    g2 = gamma(beta) ** 2  # the round trip's condition (measured: <= 5 eps Gamma^2 |x|)
    size = np.abs(x.astype(np.float64)).max(axis=-1)
    assert_within(np.abs(back - x).max(axis=-1), 16 * g2 * (EPS[dtype] * size + TINY[dtype]),
                  "boost(boost(x, beta), -beta) - x")
    # and as matrices: the inverse of a boost is the boost by -beta, and active(beta) is passive(-beta) bit for bit
    L = rv.boost_matrix(beta, device=device)
    np.testing.assert_allclose(rv.inverse(L, device=device), rv.boost_matrix(-beta, device=device), rtol=0,
                               atol=64 * EPS[dtype] * g2.max())
    np.testing.assert_array_equal(rv.boost(x, beta, active=True, device=device), rv.boost(x, -beta, device=device))


@on_devices
@dtypes
@PROPS
@given(data=st.data(), n=st.integers(1, 8))
def test_compose_matches_sequential_boosts(device, dtype, data, n):
    x = data.draw(four_vectors(n)).astype(dtype)
    b1 = cast(data.draw(velocities(n, 0.99)), dtype)
    b2 = cast(data.draw(velocities(n, 0.99)), dtype)
    seq = rv.boost(rv.boost(x, b1, device=device), b2, device=device).astype(np.float64)
    L = rv.compose(rv.boost_matrix(b2, device=device), rv.boost_matrix(b1, device=device), device=device)
    once = rv.transform(x, L, device=device).astype(np.float64)
    g = gamma(b1) * gamma(b2)  # the composed matrix's entries are O(Gamma1 Gamma2) (measured: <= 8 eps of that |x|)
    size = np.abs(x.astype(np.float64)).max(axis=-1)
    assert_within(np.abs(seq - once).max(axis=-1), 32 * g * (EPS[dtype] * size + TINY[dtype]), "sequential - composed")
    # the composed velocity is the relativistic sum: its Gamma is Gamma1 Gamma2 (1 + b1 . b2)
    u = rv.boost_velocity(L, device=device).astype(np.float64)
    want = g * (1 + np.sum(b1.astype(np.float64) * b2, axis=-1))
    np.testing.assert_allclose(gamma(u), want, rtol=64 * EPS[dtype] * (g**2).max())


@on_devices
@PROPS
@given(data=st.data(), n=st.integers(1, 16))
def test_float32_against_float64(device, data, n):
    """float32 results are the float64 ones to within a few float32 ulps, scaled by Gamma^2 (the condition)."""
    x = data.draw(four_vectors(n)).astype(np.float32)
    beta = cast(data.draw(velocities(n)), np.float32)
    x64, b64 = x.astype(np.float64), beta.astype(np.float64)  # the same values, exactly
    g2 = gamma(b64) ** 2
    y32 = rv.boost(x, beta, device=device).astype(np.float64)
    y64 = rv.boost(x64, b64, device=device)
    # measured: <= 16 float32 eps Gamma^2 |x|
    size = np.abs(x64).max(axis=-1)
    assert_within(np.abs(y32 - y64).max(axis=-1), 64 * g2 * (EPS[np.float32] * size + TINY[np.float32]), "f32 - f64")
    np.testing.assert_allclose(rv.lorentz_factor(beta, device=device), rv.lorentz_factor(b64, device=device),
                               rtol=16 * EPS[np.float32] * g2.max())
    L32 = rv.boost_matrix(beta, device=device).astype(np.float64)
    np.testing.assert_allclose(L32, rv.boost_matrix(b64, device=device), rtol=0,
                               atol=64 * EPS[np.float32] * g2.max())


@on_devices
@PROPS
@given(speed=st.floats(-0.9999, 0.9999, width=64), axis=st.sampled_from(["x", "y", "z"]))
def test_speed_and_axis_boost_agree(device, speed, axis):
    """A speed's Gamma is the axis boost's L[0, 0], and the velocity's along that axis."""
    g = rv.lorentz_factor(speed, device=device)
    L = rv.boost_matrix(np.array([speed]), axis=axis, device=device)
    v = np.zeros(3)
    v["xyz".index(axis)] = speed
    assert g == rv.lorentz_factor(v, device=device)
    np.testing.assert_allclose(L[0, 0, 0], g, rtol=4 * EPS[np.float64])


# -- superimposition (Eq. 48) ----------------------------------------------------------------------------------

def frames_strategy(max_t=6):
    shape = st.tuples(st.integers(1, max_t), st.integers(1, 6), st.integers(1, 7), st.sampled_from([1, 3, 4]))
    return shape.flatmap(lambda s: hnp.arrays(np.uint8, s))


def ref_superimpose(frames, k):
    return np.abs(np.diff(frames[:k].astype(np.int64), axis=0)).sum(axis=0)


@on_devices
@PROPS
@given(frames=frames_strategy(), data=st.data())
def test_superimpose_equals_numpy(device, frames, data):
    T = frames.shape[0]
    k = data.draw(st.integers(1, T))
    N = F.superimpose(frames, k, device=device)
    assert N.dtype == np.uint16 and N.shape == frames.shape[1:]
    np.testing.assert_array_equal(N, ref_superimpose(frames, k))
    C = F.superimpose(frames, cumulative=True, device=device)
    np.testing.assert_array_equal(C, [ref_superimpose(frames, j) for j in range(1, T + 1)])


@on_devices
@FEW
@given(frames=frames_strategy(max_t=9), k=st.integers(1, 5))
def test_superimposer_window_equals_numpy(device, frames, k):
    s = F.Superimposer(frames.shape[1:], k, device=device)
    for n in range(frames.shape[0]):
        s.update(frames[n])
        lo = max(0, n + 1 - k)
        np.testing.assert_array_equal(s.N.numpy(), ref_superimpose(frames[lo:n + 1], n + 1 - lo))
    assert s.frames_seen == frames.shape[0]


# -- histograms ------------------------------------------------------------------------------------------------

def images(max_side=12):
    shape = st.tuples(st.integers(1, max_side), st.integers(1, max_side), st.sampled_from([1, 3, 4]))
    return shape.flatmap(lambda s: hnp.arrays(np.uint8, s))


def ref_hist(img, bins=256, lo=0, hi=256, mask=None):
    v = img.reshape(-1, img.shape[-1]).astype(np.int64)
    keep = np.ones(len(v), bool) if mask is None else mask.reshape(-1) != 0
    out = []
    for c in range(v.shape[1]):
        x = v[keep, c]
        x = x[(x >= lo) & (x < hi)]
        out.append(np.bincount((x - lo) * bins // (hi - lo), minlength=bins))
    return np.stack(out)


@on_devices
@PROPS
@given(img=images(), bins=st.sampled_from([1, 7, 16, 100, 256, 1000]), data=st.data())
def test_histogram_equals_numpy(device, img, bins, data):
    h = rv.histogram(img, bins, device=device)
    assert h.dtype == np.int64 and h.shape == (img.shape[-1], bins)
    np.testing.assert_array_equal(h, ref_hist(img, bins))
    mask = data.draw(hnp.arrays(np.bool_, img.shape[:2]))
    np.testing.assert_array_equal(rv.histogram(img, bins, mask=mask, device=device), ref_hist(img, bins, mask=mask))


@on_devices
@PROPS
@given(data=st.data(), dt=st.sampled_from([np.uint16, np.uint32, np.int32]), bins=st.integers(1, 300))
def test_accumulator_histogram_equals_numpy(device, data, dt, bins):
    lo = data.draw(st.integers(-50 if dt == np.int32 else 0, 100))
    hi = data.draw(st.integers(lo + 1, lo + 5000))
    shape = data.draw(st.tuples(st.integers(1, 9), st.integers(1, 9), st.sampled_from([1, 3])))
    img = data.draw(hnp.arrays(dt, shape, elements=st.integers(max(0, lo - 20) if dt != np.int32 else lo - 20,
                                                               hi + 20)))
    np.testing.assert_array_equal(rv.histogram(img, bins, range=(lo, hi), device=device),
                                  ref_hist(img, bins, lo, hi))


# -- sensor maps (Eq. 56) --------------------------------------------------------------------------------------

@on_devices
@PROPS
@given(img=images(), lam=hnp.arrays(np.float64, st.integers(1, 5),
                                    elements=st.floats(0, 255, allow_nan=False, width=64)))
def test_sensor_map_is_its_table(device, img, lam):
    lut = F.sensor_lut(lam, device=device)
    maps = F.sensor_map(img, lam, device=device)
    assert maps.shape == (len(lam),) + img.shape and maps.dtype == np.uint8
    np.testing.assert_array_equal(maps, lut[:, img])


# -- FAST-9 against OpenCV -------------------------------------------------------------------------------------

def cv_fast(img, threshold, nonmax):
    """OpenCV's keypoints as (N, 3) float32 (x, y, response), in row-major order."""
    det = cv2.FastFeatureDetector_create(threshold, nonmax, cv2.FAST_FEATURE_DETECTOR_TYPE_9_16)
    a = np.array([(k.pt[0], k.pt[1], k.response) for k in det.detect(img)], np.float32).reshape(-1, 3)
    return a[np.lexsort((a[:, 0], a[:, 1]))]


@st.composite
def gray_images(draw):
    shape = draw(st.tuples(st.integers(7, 40), st.integers(7, 40)))
    img = draw(hnp.arrays(np.uint8, shape))
    if draw(st.booleans()):  # smooth content has fewer, isolated corners; raw noise has many, adjacent ones
        img = cv2.GaussianBlur(img, (5, 5), draw(st.floats(0.5, 2.0)))
    return img


@on_devices
@PROPS
@given(img=gray_images(), threshold=st.integers(0, 80), nonmax=st.booleans())
def test_fast_equals_opencv(device, img, threshold, nonmax):
    got, count = rv.fast(img, threshold, nonmax, device=device)
    want = cv_fast(img, threshold, nonmax)
    np.testing.assert_array_equal(got, want)
    assert count == len(want)
