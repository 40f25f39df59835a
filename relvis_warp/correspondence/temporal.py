"""Temporal intersections (Fig. 21): the line through two features at t1 and at t2, and which objects move."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._arrays import to_numpy
from ..errors import InputError
from .matching import read_pairs
from .vanishing import read_vp

__all__ = ["INTERSECTION_KINDS", "TemporalIntersections", "temporal_intersections"]

INTERSECTION_KINDS = ("undefined", "parallel", "intersecting", "diverging")
"""Per pair of features: ``kind`` codes 0..3 of :func:`temporal_intersections`."""


@dataclass
class TemporalIntersections:
    """:func:`temporal_intersections`'s result.

    Args:
        pairs: ``(P, 2)`` int64 feature indices (i, j).
        kind: ``(P,)`` int8 codes into :data:`INTERSECTION_KINDS`; see :attr:`kind_names`.
        gaps: ``(P, 2)`` float64 (g_i, g_j): the perpendicular offsets (px) of each feature's t2 position from the
            t1 line through both (the signed distance of the t2 line from the t1 line at each feature).
        point: ``(P, 2)`` float64 intersection of the t1 and t2 lines (px); NaN where none (parallel, undefined).
        mu: ``(P,)`` float64, the intersection's position on the t2 segment (0 at feature i, 1 at j; NaN where
            none).
        counts: ``{kind: number of pairs}``.
        objects: per cluster label (when ``labels`` were given) a dict: ``label``, ``n_features``, ``partners``
            (other clusters with a defined relation), ``parallel`` / ``intersecting`` / ``diverging`` (partner
            clusters of each majority kind), ``share`` (intersecting / partners, None without partners),
            ``verdict`` (``"static"``, ``"moving"`` or ``"undetermined"``).
        params: the parameters used.

    Each argument is kept as the attribute of the same name.

    Raises:
        Nothing beyond Python's ``TypeError`` for a missing argument (the fields are not validated).

    Examples:
        >>> import numpy as np
        >>> p1 = np.array([[60.0, 40.0], [40.0, 60.0], [80.0, 60.0], [60.0, 80.0], [70.0, 70.0]])
        >>> p2 = 50.0 + (p1 - 50.0) * 1.2
        >>> from relvis_warp.correspondence.temporal import temporal_intersections
        >>> ti = temporal_intersections(p1, p2, pairs=np.array([[0, 1], [0, 3]]))
        >>> ti.pairs.shape, len(ti.kind_names)
        ((2, 2), 2)
    """

    pairs: np.ndarray
    kind: np.ndarray
    gaps: np.ndarray
    point: np.ndarray
    mu: np.ndarray
    counts: dict
    objects: list = field(default_factory=list)
    params: dict = field(default_factory=dict)

    @property
    def kind_names(self) -> np.ndarray:
        """``(P,)`` object array: the kinds as strings (:data:`INTERSECTION_KINDS`)."""
        return np.asarray(INTERSECTION_KINDS, dtype=object)[self.kind]

    def verdicts(self) -> dict:
        """The verdict of each object.

        Returns:
            ``{label: verdict}`` of :attr:`objects` (``"static"``, ``"moving"`` or ``"undetermined"``); empty
            without ``labels``.
        Raises:
            Nothing beyond ``KeyError`` for an ``objects`` entry without ``label`` or ``verdict``.
        """
        return {o["label"]: o["verdict"] for o in self.objects}


def _classify_pairs(P1, P2, ii, jj, tol, min_length, margin):
    a1, b1 = P1[ii], P1[jj]
    a2, b2 = P2[ii], P2[jj]
    d1, d2 = b1 - a1, b2 - a2
    L1, L2 = np.hypot(*d1.T), np.hypot(*d2.T)
    ok = np.isfinite(L1) & np.isfinite(L2) & (L1 >= min_length) & (L2 >= min_length)
    with np.errstate(divide="ignore", invalid="ignore"):
        nrm = np.stack([-d1[:, 1], d1[:, 0]], 1) / L1[:, None]
        gi = np.einsum("ij,ij->i", nrm, a2 - a1)
        gj = np.einsum("ij,ij->i", nrm, b2 - a1)
    kind = np.zeros(len(ii), np.int8)
    still = np.minimum(np.abs(gi), np.abs(gj)) <= tol  # a feature that does not move across the pair's line
    coincide = (np.abs(gi) <= tol) & (np.abs(gj) <= tol)
    par = ok & ~coincide & (np.abs(gj - gi) <= tol)
    rest = ok & ~coincide & ~par & ~still
    with np.errstate(divide="ignore", invalid="ignore"):
        mu = np.where(rest, gi / (gi - gj), np.nan)
        clear = rest & (np.minimum(np.abs(mu), np.abs(mu - 1.0)) >= margin)  # not at (or next to) a feature
    kind[par] = 1
    kind[clear & (mu > 0) & (mu < 1)] = 2
    kind[clear & ((mu < 0) | (mu > 1))] = 3
    mu = np.where(kind >= 2, mu, np.nan)
    point = a2 + mu[:, None] * d2
    gaps = np.stack([gi, gj], 1)
    gaps[~ok] = np.nan
    return kind, gaps, point, mu


def _two_colour(ids, edges):
    """Signs (0 / 1) for the nodes of a signed graph: ``edges[(a, b)] = (opposite, weight)``. A maximum-weight
    spanning forest fixes the signs, then nodes flip while that raises the weight of satisfied edges."""
    parent = {u: u for u in ids}

    def find(u):
        while parent[u] != u:
            parent[u] = parent[parent[u]]
            u = parent[u]
        return u

    tree = {u: [] for u in ids}
    for (a, b), (opp, _w) in sorted(edges.items(), key=lambda e: -e[1][1]):
        ra, rb = find(a), find(b)
        if ra != rb:
            parent[ra] = rb
            tree[a].append((b, opp))
            tree[b].append((a, opp))
    colour, comp = {}, {}
    for root in ids:
        if root in colour:
            continue
        colour[root], comp[root] = 0, root
        stack = [root]
        while stack:
            u = stack.pop()
            for v, opp in tree[u]:
                if v not in colour:
                    colour[v], comp[v] = colour[u] ^ int(opp), root
                    stack.append(v)
    adj = {u: [] for u in ids}
    for (a, b), (opp, w) in edges.items():
        adj[a].append((b, opp, w))
        adj[b].append((a, opp, w))
    for _ in range(10):
        changed = False
        for u in ids:
            keep = sum(w for v, opp, w in adj[u] if (colour[u] ^ colour[v]) == int(opp))
            flip = sum(w for v, opp, w in adj[u] if ((1 - colour[u]) ^ colour[v]) == int(opp))
            if flip > keep:
                colour[u] ^= 1
                changed = True
        if not changed:
            break
    return colour, comp


def _object_verdicts(P1, P2, lab, tol, min_length, margin, per_objects, min_share, rng, vp):
    ids = [int(u) for u in np.unique(lab) if u >= 0]
    members = {u: np.flatnonzero(lab == u) for u in ids}
    votes, chunks = {}, []
    for a_i, a in enumerate(ids):
        for b in ids[a_i + 1:]:
            ma, mb = members[a], members[b]
            if len(ma) * len(mb) <= per_objects:
                gi_, gj_ = np.meshgrid(ma, mb, indexing="ij")
                pr = np.stack([gi_.ravel(), gj_.ravel()], 1)
            else:
                pr = np.stack([rng.choice(ma, per_objects), rng.choice(mb, per_objects)], 1)
            k, _, _, _ = _classify_pairs(P1, P2, pr[:, 0], pr[:, 1], tol, min_length, margin)
            votes[(a, b)] = np.bincount(k, minlength=4)
            chunks.append(pr)
    obj_pairs = np.concatenate(chunks) if chunks else np.zeros((0, 2), np.int64)
    # the relation of two objects: intersecting (opposite signs of s - 1) against parallel + diverging (same sign)
    edges, rel = {}, {}
    for key, v in votes.items():
        opp, same, total = int(v[2]), int(v[1] + v[3]), int(v.sum())
        if opp == same or opp + same < min_share * total:
            rel[key] = 0
            continue
        rel[key] = 2 if opp > same else (1 if v[1] >= v[3] else 3)
        edges[key] = (opp > same, abs(opp - same))
    colour, comp = _two_colour(ids, edges)
    linked = {u for key in edges for u in key}
    # per connected part, which colour is the scene at rest: the one that expands from the vanishing point
    # (a camera driving forward) when vp is given, else the one with more objects
    groups = {}
    if vp is not None:
        grow = np.sign(np.hypot(*(P2 - vp).T) - np.hypot(*(P1 - vp).T))
        for u in linked:
            groups.setdefault(comp[u], [0.0, 0.0])[colour[u]] += float(np.nansum(grow[members[u]]))
    else:
        for u in linked:
            groups.setdefault(comp[u], [0, 0])[colour[u]] += 1
    objects = []
    for a in ids:
        kinds = [rel[(min(a, b), max(a, b))] for b in ids if b != a]
        kinds = [k for k in kinds if k > 0]
        partners = len(kinds)
        inter = sum(k == 2 for k in kinds)
        if a not in linked:
            verdict = "undetermined"
        else:
            n0, n1 = groups[comp[a]]
            if n0 == n1:
                verdict = "undetermined"
            else:
                verdict = "static" if colour[a] == (0 if n0 > n1 else 1) else "moving"
        objects.append({"label": a, "n_features": int(len(members[a])), "partners": partners,
                        "parallel": sum(k == 1 for k in kinds), "intersecting": inter,
                        "diverging": sum(k == 3 for k in kinds), "share": inter / partners if partners else None,
                        "verdict": verdict})
    return objects, obj_pairs


def temporal_intersections(p1, p2=None, pairs=None, labels=None, *, tol_px: float = 0.5, min_length: float = 5.0,
                           margin: float = 0.1, max_pairs: int = 100_000, pairs_per_objects: int = 64,
                           min_share: float = 0.25, vp=None, seed: int = 0) -> TemporalIntersections:
    """Temporal intersections (Fig. 21): for two features i, j, the line through them at t1 and the line through
    them at t2, classified as parallel, intersecting or diverging, and a static / moving verdict per object.

    Geometry. Let g_i, g_j be the signed perpendicular offsets of the t2 positions from the t1 line (the distance
    of the t2 line from the t1 line, measured at each feature). Along the t2 line that distance is linear, so

    * ``parallel``: ``|g_j - g_i| <= tol_px`` (the t2 line turns by less than ``tol_px`` over the pair's extent);
    * otherwise the lines meet at ``point`` = p2_i + mu (p2_j - p2_i), mu = g_i / (g_i - g_j) (0 at feature i,
      1 at j): ``intersecting`` when they cross *between* the features, ``margin`` < mu < 1 - ``margin`` (g_i, g_j
      of opposite signs), ``diverging`` when they meet outside, mu < -``margin`` or mu > 1 + ``margin`` (same
      sign, different size: the gap between the lines grows from one feature to the other);
    * ``undefined``: the pair spans less than ``min_length`` px at t1 or t2, a position is not finite, both
      offsets are within ``tol_px`` (the pair's line passes through the FOE: the two lines coincide), one is
      (a feature that does not move across the line, e.g. a point at infinity), or the lines meet within
      ``margin`` of a feature: the boundary between intersecting and diverging, which position noise decides.

    What it means (derived in docs/equations.md, "Features"). Under a translating camera every point moves
    radially from the FOE f, p2 - f = s (p1 - f), with s = Z1 / Z2: s > 1 approaching (every static point when
    driving forward), s < 1 receding, s = 1 at infinity or moving with the camera. Then g = (s - 1) h with h the
    same for both features (the t1 line's distance from f), so the t1 and t2 lines are parallel iff s_i = s_j
    (equal time to contact: two delineators at the same distance, Fig. 19), they cross between the features iff
    one approaches and the other recedes (a static delineator and a car overtaking us, Fig. 21: the paper's
    "if one of the objects is moving forwards, the lines intersect"), and they diverge when both approach at
    different rates (static points at different depths, or an oncoming object: "moves backwards ... diverge";
    a single camera cannot tell these two apart without depth). The intersection point is where the inverse
    time to contact, interpolated along the pair, is zero: the one point of the line that does not move.
    Remove camera rotation first (:func:`~relvis_warp.correspondence.derotate`): a rotational flow breaks the
    radial model.

    Per object (``labels``: a cluster id per feature, -1 = unassigned, e.g. from
    :func:`~relvis_warp.correspondence.cluster_features`): for each two clusters up to ``pairs_per_objects``
    random feature pairs (one feature from each) are classified.
    Intersecting means opposite signs of s - 1, parallel and diverging the same sign, so the clusters' relation
    is "opposite" when intersecting pairs outnumber parallel + diverging ones and "same" when fewer, weighted by
    the margin (the difference of the two counts: more evidence, more weight); ties, and relations where fewer
    than ``min_share`` of the pairs are defined (e.g. a cluster at infinity: its features do not move), do not
    count. The objects then split into
    two groups (a signed graph, two-coloured by a maximum-weight spanning forest of the relations, refined by
    flipping objects while that satisfies more weight). Pairs only tell *relative* signs; which group is the
    scene at rest (``"static"``) is decided per connected part: with ``vp`` given, the group whose features
    expand from it (a camera driving forward: static points approach), else the group with more objects. The
    other group is ``"moving"`` (receding: moving forwards faster than the camera, like Fig. 21's overtaking
    car); an object without a defined relation, or a tie, is ``"undetermined"``. A near object can split into
    many clusters and outnumber the scene, which is why ``vp`` is the better rule where it is known. Objects
    that approach faster than the scene (oncoming) or slower (moving forwards, slower than the camera) keep the
    scene's sign and read ``"static"``: temporal intersections do not reveal them.

    Args:
        p1: ``(N, 2)`` t1 positions (pixels), or with ``p2=None`` an ``(N, 2, 2)`` array or a
            :class:`~relvis_warp.correspondence.Matches` (:func:`~relvis_warp.correspondence.matching.read_pairs`);
            ideally derotated (:func:`~relvis_warp.correspondence.derotate`).
        p2: ``(N, 2)`` t2 positions (pixels), or None.
        pairs: ``(P, 2)`` integer feature index pairs to classify; default: with ``labels`` the cross-cluster
            pairs used for the verdicts, else every pair i < j (at most ``max_pairs``, drawn at random beyond).
        labels: ``(N,)`` integer cluster ids (optional; -1 = unassigned).
        tol_px: the parallel / coincidence tolerance (px): about three times the position noise of the features.
        min_length: the shortest pair (px) whose line direction counts.
        margin: how far from a feature (as a share of the pair's length) the intersection must lie to count.
        max_pairs: the most pairs classified without ``pairs`` and ``labels``.
        pairs_per_objects: the most feature pairs drawn per two clusters.
        min_share: the least share of defined pairs for a relation between two clusters.
        vp: optional vanishing point (:class:`~relvis_warp.correspondence.VanishingPoint` or (x, y) pixels) that
            decides which group is at rest.
        seed: the random draws (deterministic).
    Returns:
        :class:`TemporalIntersections` (host arrays and lists).
    Raises:
        InputError: ``labels`` not ``(N,)`` integers; ``pairs`` not ``(P, 2)`` integers or out of ``[0, N)``;
            ``vp`` not a point; correspondences of another shape.
    """
    P1, P2 = read_pairs(p1, p2)
    N = len(P1)
    tol = float(tol_px)
    margin = float(margin)
    prm = {"tol_px": tol, "min_length": min_length, "margin": margin, "max_pairs": max_pairs,
           "pairs_per_objects": pairs_per_objects, "min_share": min_share, "seed": seed,
           "static_rule": "expands from vp" if read_vp(vp) is not None else "more objects"}
    rng = np.random.default_rng(seed)
    lab = None
    if labels is not None:
        lab = np.asarray(to_numpy(labels) if not isinstance(labels, (np.ndarray, list, tuple)) else labels)
        if lab.shape != (N,) or (lab.size and lab.dtype.kind not in "iu"):
            raise InputError(f"labels: expected ({N},) integer cluster ids, got {lab.shape} {lab.dtype}")
        lab = lab.astype(np.int64)

    objects = []
    obj_pairs = np.zeros((0, 2), np.int64)
    if lab is not None:
        objects, obj_pairs = _object_verdicts(P1, P2, lab, tol, float(min_length), margin, int(pairs_per_objects),
                                              float(min_share), rng, read_vp(vp))

    if pairs is not None:
        pr = np.asarray(to_numpy(pairs) if not isinstance(pairs, (np.ndarray, list, tuple)) else pairs)
        if pr.size == 0:
            pr = np.zeros((0, 2), np.int64)
        if pr.ndim != 2 or pr.shape[1] != 2 or pr.dtype.kind not in "iu":
            raise InputError(f"pairs: expected (P, 2) integer feature indices, got {pr.shape} {pr.dtype}")
        pr = pr.astype(np.int64)
        if pr.size and (pr.min() < 0 or pr.max() >= N):
            raise InputError(f"pairs: indices must lie in [0, {N}), got {pr.min()}..{pr.max()}")
    elif lab is not None:
        pr = obj_pairs
    elif N * (N - 1) // 2 <= max_pairs:
        ii, jj = np.triu_indices(N, 1)
        pr = np.stack([ii, jj], 1).astype(np.int64)
    else:
        ii = rng.integers(0, N, int(max_pairs))
        jj = (ii + rng.integers(1, N, int(max_pairs))) % N
        pr = np.stack([ii, jj], 1).astype(np.int64)
    if len(pr):
        kind, gaps, point, mu = _classify_pairs(P1, P2, pr[:, 0], pr[:, 1], tol, float(min_length), margin)
    else:
        kind, gaps, point, mu = np.zeros(0, np.int8), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0)
    counts = {name: int((kind == i).sum()) for i, name in enumerate(INTERSECTION_KINDS)}
    return TemporalIntersections(pr, kind, gaps, point, mu, counts, objects, prm)
