"""Generic statistics (relvis_warp.stats): SciPy's where it is installed, the NumPy fallback otherwise, the same
values to within 1e-12."""

import sys

import numpy as np
import pytest

from relvis_warp import stats
from relvis_warp.errors import InputError

TOL = 1e-12  # the two paths: one formula, rounded differently


@pytest.fixture
def no_scipy(monkeypatch):
    """``import scipy`` fails, as where SciPy is not installed."""
    monkeypatch.setitem(sys.modules, "scipy", None)
    monkeypatch.setitem(sys.modules, "scipy.stats", None)
    assert stats._scipy_stats() is None


@pytest.fixture(params=["scipy", "numpy"])
def path(request):
    """Both implementations: SciPy's (skipped without SciPy) and the NumPy fallback (SciPy's import removed)."""
    if request.param == "scipy":
        pytest.importorskip("scipy.stats")
        assert stats._scipy_stats() is not None
    else:
        request.getfixturevalue("no_scipy")
    return request.param


def test_spearman(path):
    sp = stats.spearman
    assert sp([1, 2, 3, 4], [10, 20, 30, 40]) == pytest.approx(1.0, abs=TOL)
    assert sp([1, 2, 3, 4], [4, 3, 2, 1]) == pytest.approx(-1.0, abs=TOL)
    # 1 - 6 sum d^2 / (n (n^2 - 1)) without ties
    assert sp([1, 2, 3, 4, 5], [2, 1, 4, 3, 5]) == pytest.approx(1 - 6 * 4 / 120, abs=TOL)
    # ties: the Pearson correlation of average ranks
    x, y = [1, 2, 2, 3], [1, 3, 2, 4]
    rx, ry = np.array([1, 2.5, 2.5, 4]), np.array([1, 3, 2, 4])
    assert sp(x, y) == pytest.approx(np.corrcoef(rx, ry)[0, 1], abs=TOL)
    # undefined: None, never NaN
    assert sp([1, 1, 1], [1, 2, 3]) is None and sp([1, 2, 3], [5, 5, 5]) is None
    assert sp([1], [2]) is None and sp([], []) is None and sp([np.nan, 1], [1, 2]) is None
    # pairs with a non-finite value are left out
    assert sp([1, np.nan, 2, 3], [1, 5, 2, 3]) == pytest.approx(1.0, abs=TOL)
    assert sp([1, 2, np.inf, 3], [3, 2, 1, np.nan]) == pytest.approx(-1.0, abs=TOL)
    assert sp(np.arange(6.0).reshape(2, 3), [0, 1, 2, 3, 5, 4]) == pytest.approx(1 - 6 * 2 / 210, abs=TOL)
    with pytest.raises(InputError):
        sp([1, 2, 3], [1, 2])
    assert isinstance(sp([3, 1, 2], [1, 2, 3]), float)


def test_spearman_paths_agree(rng, monkeypatch):
    """SciPy's spearmanr and the NumPy fallback give the same rho to within TOL, ties and gaps included."""
    pytest.importorskip("scipy.stats")
    cases = []
    for n in (2, 3, 10, 257, 5000):
        a, b = rng.normal(size=n), rng.normal(size=n)
        cases.append((a, b))
        cases.append((np.round(a * 2), np.round(a + b)))  # many ties
        g = a.copy()
        g[rng.random(n) < 0.1] = np.nan
        cases.append((g, b))
    with_scipy = [stats.spearman(a, b) for a, b in cases]
    monkeypatch.setitem(sys.modules, "scipy", None)
    monkeypatch.setitem(sys.modules, "scipy.stats", None)
    without = [stats.spearman(a, b) for a, b in cases]
    for u, v in zip(with_scipy, without, strict=True):
        assert (u is None) == (v is None)
        if u is not None:
            assert abs(u - v) <= TOL
