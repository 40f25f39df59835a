"""Temporal correspondences, the vanishing point, the mask check, temporal intersections, near and far."""

from .temporal import *  # noqa: F403
from .temporal import GEOMETRIES, LK_DEFAULTS, ORB_DEFAULTS, __all__  # noqa: F401
