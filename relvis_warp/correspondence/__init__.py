"""Temporal correspondences, the vanishing point, the Fig. 20 mask check, temporal intersections, near and far
(Fig. 19-21).

The paper superimposes two frames of one moving camera (t1, t2), connects corresponding features and observes
that (Fig. 19-20) the lines through each feature's two positions meet at the vanishing point (here: the focus
of expansion, FOE), that they follow the parabolic mask of Eq. 47 centred there, and that the distance between
corresponding features tells near from far; and (Fig. 21) that the line through two features of one time, drawn
at t1 and at t2, is parallel for objects at rest and crosses ("temporal intersection") when one of them moves.

One job per module, every public name re-exported here:

* :mod:`~relvis_warp.correspondence.matching`: correspondences between two times (:func:`match_features`,
  :func:`track`, :class:`Matches`) and the forms a set of them takes (``read_pairs``);
* :mod:`~relvis_warp.correspondence.derotation`: removing the camera's rotation (:func:`derotate`);
* :mod:`~relvis_warp.correspondence.vanishing`: the vanishing point (:func:`vanishing_point`);
* :mod:`~relvis_warp.correspondence.masks`: agreement with the parabolic mask (:func:`mask_agreement`);
* :mod:`~relvis_warp.correspondence.temporal`: temporal intersections (:func:`temporal_intersections`);
* :mod:`~relvis_warp.correspondence.clusters`: features grouped into objects (:func:`cluster_features`);
* :mod:`~relvis_warp.correspondence.depth`: near and far, time to contact and depth (:func:`near_far`);
* :func:`spearman` is :func:`relvis_warp.stats.spearman` (generic statistics live in :mod:`relvis_warp.stats`).

Conventions: pixels ``(x, y)`` = (column, row), centres at integers (OpenCV). A set of correspondences is either
``p1, p2`` (each ``(N, 2)``) or one ``(N, 2, 2)`` array ``pairs`` (``pairs[:, 0]`` at t1, ``pairs[:, 1]`` at t2;
pass it as ``p1`` with ``p2=None``), or a :class:`Matches` (its ``good`` pairs). Times in seconds, speeds in
m/s, depths in metres.

The geometry assumes the image motion of static points is a pure translation flow (radial from the FOE). Camera
rotation between t1 and t2 adds a rotational flow that moves the lines off the FOE: remove it first with
:func:`derotate` (from the IMU's gyroscope or, in tests, the synthetic scene's truth).

Functions never fail on degenerate data (no features, one feature, all lines parallel or collinear, zero motion):
they say so (``found=False`` and a ``reason``, or ``"undefined"``), with ``None`` rather than NaN in the fields a
record or table takes (:meth:`VanishingPoint.as_record`).
"""

from ..stats import spearman
from .clusters import cluster_features
from .depth import NearFar, near_far
from .derotation import derotate
from .masks import MaskAgreement, mask_agreement
from .matching import (
    FLAG_CONSISTENT,
    FLAG_FOUND,
    FLAG_GEOMETRY,
    FLAG_INSIDE,
    GEOMETRIES,
    LK_DEFAULTS,
    METHODS,
    ORB_DEFAULTS,
    Matches,
    match_features,
    track,
)
from .temporal import INTERSECTION_KINDS, TemporalIntersections, temporal_intersections
from .vanishing import REASONS, VanishingPoint, vanishing_point

__all__ = [
    "FLAG_CONSISTENT",
    "FLAG_FOUND",
    "FLAG_GEOMETRY",
    "FLAG_INSIDE",
    "GEOMETRIES",
    "INTERSECTION_KINDS",
    "LK_DEFAULTS",
    "METHODS",
    "ORB_DEFAULTS",
    "REASONS",
    "MaskAgreement",
    "Matches",
    "NearFar",
    "TemporalIntersections",
    "VanishingPoint",
    "cluster_features",
    "derotate",
    "mask_agreement",
    "match_features",
    "near_far",
    "spearman",
    "temporal_intersections",
    "track",
    "vanishing_point",
]
