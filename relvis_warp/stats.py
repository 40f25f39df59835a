"""Generic statistics the package needs: SciPy's where SciPy is installed (``pip install relvis-warp[stats]``),
else a NumPy equivalent here. Both give the same value to within 1e-12 (the tests check both paths)."""

from __future__ import annotations

import numpy as np

from .errors import InputError

__all__ = ["spearman"]


def _scipy_stats():
    """``scipy.stats``, or None when SciPy is not installed."""
    try:
        from scipy import stats
    except ImportError:
        return None
    return stats


def _average_ranks(v: np.ndarray) -> np.ndarray:
    """0-based ranks of ``v`` with ties sharing their average rank (``scipy.stats.rankdata`` minus 1)."""
    order = np.argsort(v, kind="mergesort")
    r = np.empty(len(v))
    r[order] = np.arange(len(v), dtype=np.float64)
    _, inv, cnt = np.unique(v, return_inverse=True, return_counts=True)
    sums = np.bincount(inv, weights=r)
    return sums[inv] / cnt[inv]


def spearman(a, b) -> float | None:
    """Spearman's rank correlation of two samples: the Pearson correlation of their ranks, ties averaged.

    Pairs where either value is not finite are left out. With SciPy installed the value is
    ``scipy.stats.spearmanr``'s; without it the same formula in NumPy.

    Args:
        a: ``(N,)`` numbers (any shape is flattened; host data: NumPy or sequences).
        b: ``(N,)`` numbers, the same length as ``a``.
    Returns:
        rho in [-1, 1] as a Python float, or None when it is undefined: fewer than 2 finite pairs, or a sample
        that is constant over them (never NaN).
    Raises:
        InputError: ``a`` and ``b`` of different lengths.

    Examples:
        >>> from relvis_warp.stats import spearman
        >>> spearman([1, 2, 3, 4], [10, 20, 30, 50])
        1.0
        >>> spearman([1, 2, 3, 4], [4, 3, 2, 1])
        -1.0
    """
    x = np.asarray(a, dtype=np.float64).ravel()
    y = np.asarray(b, dtype=np.float64).ravel()
    if x.shape != y.shape:
        raise InputError(f"a {x.shape} and b {y.shape}: expected the same length")
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    if len(x) < 2 or np.all(x == x[0]) or np.all(y == y[0]):
        return None
    stats = _scipy_stats()
    if stats is not None:
        rho = float(stats.spearmanr(x, y)[0])
        return rho if np.isfinite(rho) else None
    rx, ry = _average_ranks(x), _average_ranks(y)
    rx -= rx.mean()
    ry -= ry.mean()
    den = np.sqrt((rx * rx).sum() * (ry * ry).sum())
    if den == 0:
        return None
    return float((rx * ry).sum() / den)
