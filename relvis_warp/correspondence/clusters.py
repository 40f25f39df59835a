"""Features grouped into objects by position and flow (DBSCAN), for the per-object verdicts of Fig. 21."""

from __future__ import annotations

import numpy as np

from .._arrays import host_result
from .matching import read_pairs

__all__ = ["cluster_features"]


def cluster_features(p1, p2=None, *, eps: float = 12.0, min_samples: int = 3, flow_weight: float = 4.0, out=None):
    """Group features into objects by position and flow: DBSCAN (NumPy) on ``(x1, y1, w dx, w dy)``.

    Two features are neighbours when their distance in that space is at most ``eps`` (px; the flow
    ``(dx, dy) = p2 - p1`` scaled by ``flow_weight``, so features of one object, close together and moving alike,
    join, and an object passing in front of a differently moving background separates from it). Core features have
    at least ``min_samples`` neighbours (themselves included); clusters are the connected core features plus the
    non-core features next to them. O(N^2) work on the host, the distances in chunks of 1024 rows.

    Args:
        p1: ``(N, 2)`` t1 positions (pixels), or with ``p2=None`` an ``(N, 2, 2)`` array or a
            :class:`~relvis_warp.correspondence.Matches` (:func:`~relvis_warp.correspondence.matching.read_pairs`).
        p2: ``(N, 2)`` t2 positions (pixels), or None.
        eps: the neighbourhood radius (px, in the scaled space).
        min_samples: the fewest neighbours (the feature itself included) of a core feature.
        flow_weight: the scale of the flow against the position.
        out: optional ``(N,)`` int64 array to write into (on ``p1``'s device).
    Returns:
        ``(N,)`` int64 labels 0, 1, ... in order of first appearance, -1 for noise and non-finite positions, in
        ``p1``'s kind (NumPy for NumPy, sequences, the ``(N, 2, 2)`` NumPy form and ``Matches``), or ``out``.
    Raises:
        InputError: correspondences of another shape.
        TypeError, ValueError: ``out`` of another dtype, shape or device, or not writable in place.

    Examples:
        >>> import numpy as np
        >>> p1 = np.array([[60.0, 40.0], [40.0, 60.0], [80.0, 60.0], [60.0, 80.0], [70.0, 70.0]])
        >>> p2 = 50.0 + (p1 - 50.0) * 1.2
        >>> from relvis_warp.correspondence.clusters import cluster_features
        >>> cluster_features(p1, p2, eps=50.0, min_samples=2).tolist()
        [0, 0, 0, 0, 0]
    """
    P1, P2 = read_pairs(p1, p2)
    N = len(P1)
    labels = np.full(N, -1, np.int64)
    if N == 0:
        return host_result(labels, p1, out=out)
    z = np.concatenate([P1, float(flow_weight) * (P2 - P1)], axis=1)
    fin = np.all(np.isfinite(z), axis=1)
    zi = np.flatnonzero(fin)
    Z = z[zi]
    e2 = float(eps) ** 2
    nbrs = []
    for s in range(0, len(Z), 1024):
        d2 = ((Z[s:s + 1024, None, :] - Z[None, :, :]) ** 2).sum(-1)
        nbrs.extend(np.flatnonzero(row) for row in d2 <= e2)
    core = np.array([len(nb) >= int(min_samples) for nb in nbrs], bool)
    lab = np.full(len(Z), -1, np.int64)
    cid = 0
    for i in range(len(Z)):
        if lab[i] != -1 or not core[i]:
            continue
        lab[i] = cid
        stack = [i]
        while stack:
            j = stack.pop()
            nb = nbrs[j]
            new = nb[lab[nb] == -1]
            lab[new] = cid
            stack.extend(int(q) for q in new[core[new]])
        cid += 1
    labels[zi] = lab
    return host_result(labels, p1, out=out)
