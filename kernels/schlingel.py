"""Schlingel diagram (Eq. 11-16, Fig. 2-5) as Warp kernels, float32 and float64.

A four-vector ``[zeta, x, y, z]`` (docs/conventions.md, c = 1, zeta = c t in metres) is projected onto the six
coordinate planes of the Schlingel diagram in one pass. Output row r of the ``(6, 2)`` block is plane
E_{r+1}; its two columns are the plane's axes in the order the paper's span lists them (Eq. 11-16),
given here as indices into ``[zeta, x, y, z]``:

    E1 = span{x*, zeta} -> (x, zeta)   E2 = span{y*, zeta} -> (y, zeta)   E3 = span{x*, y*} -> (x, y)
    E4 = span{y*, z*}   -> (y, z)      E5 = span{x*, z*}   -> (x, z)      E6 = span{z*, zeta} -> (z, zeta)

The inverse forms of Fig. 4 act on the coordinates before the projection (form codes below):
``FORM_UNRESTRICTED`` (Fig. 4b) keeps signs, ``FORM_POSITIVE`` (Fig. 4a) takes every coordinate's
magnitude, ``FORM_TEMPORAL_POSITIVE`` (Fig. 4c) takes |zeta| and keeps the spatial signs.
NaN passes through; nothing raises (graph-safe). See docs/equations.md for the interpretations.
"""


from types import SimpleNamespace

import warp as wp

from .common import FLOATS
from .registry import KernelTable

#: output row order of the projection kernels: (first, second) axis index into [zeta, x, y, z], Eq. 11-16
PLANE_AXES = ((1, 0), (2, 0), (1, 2), (2, 3), (1, 3), (3, 0))

#: Fig. 4 inverse forms as kernel codes
FORM_UNRESTRICTED = 0
FORM_POSITIVE = 1
FORM_TEMPORAL_POSITIVE = 2


def _build(T):
    v2 = wp.types.vector(2, T)
    v4 = wp.types.vector(4, T)
    m62 = wp.types.matrix((6, 2), T)
    zero = T(0.0)
    sfx = T.__name__
    positive = FORM_POSITIVE
    temporal_positive = FORM_TEMPORAL_POSITIVE

    @wp.func
    def fold(p: v4, form: int) -> v4:
        """The inverse form of Fig. 4 applied to one four-vector (unknown codes: unrestricted)."""
        if form == positive:
            return v4(wp.abs(p[0]), wp.abs(p[1]), wp.abs(p[2]), wp.abs(p[3]))
        if form == temporal_positive:
            return v4(wp.abs(p[0]), p[1], p[2], p[3])
        return p

    @wp.func
    def in_plane(p: v4, c0: int, c1: int, atol: T) -> int:
        """1 when both complementary coordinates are within atol of 0."""
        if wp.abs(p[c0]) <= atol and wp.abs(p[c1]) <= atol:
            return 1
        return 0

    @wp.func
    def is_top(ma: T, mb: T, t1: T, t2: T) -> wp.bool:
        return wp.max(ma, mb) == t1 and wp.min(ma, mb) == t2

    @wp.kernel(enable_backward=False, name=f"_schlingel_project_{sfx}")
    def _project(x: wp.array4d(dtype=v4), form: int, out: wp.array4d(dtype=m62)):
        i, j, k, l = wp.tid()
        q = fold(x[i, j, k, l], form)
        # rows E1..E6 (Eq. 11-16), columns as PLANE_AXES
        out[i, j, k, l] = m62(
            q[1], q[0],
            q[2], q[0],
            q[1], q[2],
            q[2], q[3],
            q[1], q[3],
            q[3], q[0],
        )  # fmt: skip

    @wp.kernel(enable_backward=False, name=f"_schlingel_plane_{sfx}")
    def _plane(x: wp.array4d(dtype=v4), a: int, b: int, form: int, out: wp.array4d(dtype=v2)):
        i, j, k, l = wp.tid()
        q = fold(x[i, j, k, l], form)
        out[i, j, k, l] = v2(q[a], q[b])

    @wp.kernel(enable_backward=False, name=f"_schlingel_membership_{sfx}")
    def _membership(x: wp.array4d(dtype=v4), atol: T, out: wp.array4d(dtype=wp.uint8)):
        i, j, k, l = wp.tid()
        p = x[i, j, k, l]
        # p lies in E_r (a span of two axes) when the two other coordinates vanish; bit r-1 per plane
        m = wp.int32(0)
        # a point with a NaN coordinate lies in no plane
        if not wp.isnan(p):
            m = in_plane(p, 2, 3, atol)
            m = m + 2 * in_plane(p, 1, 3, atol)
            m = m + 4 * in_plane(p, 0, 3, atol)
            m = m + 8 * in_plane(p, 0, 1, atol)
            m = m + 16 * in_plane(p, 0, 2, atol)
            m = m + 32 * in_plane(p, 1, 2, atol)
        out[i, j, k, l] = wp.uint8(m)

    @wp.kernel(enable_backward=False, name=f"_schlingel_dominant_{sfx}")
    def _dominant(x: wp.array4d(dtype=v4), out: wp.array4d(dtype=wp.int32)):
        i, j, k, l = wp.tid()
        p = x[i, j, k, l]
        r = wp.int32(-1)
        # NaN is rejected by an explicit test up front, never left to comparisons or max/min, whose NaN rules
        # differ between backends: CUDA's compiler folded the former guard |p_i| >= 0 to true (it is absent from
        # the SASS) and its fmaxf/fminf drop a NaN operand, so NaN points got plane 5. Past this line every
        # comparison and max/min is NaN-free, so both backends agree by construction
        if not wp.isnan(p):
            m0 = wp.abs(p[0])
            m1 = wp.abs(p[1])
            m2 = wp.abs(p[2])
            m3 = wp.abs(p[3])
            # the longest projection has the two largest magnitudes; compare them exactly, no squares
            # (no overflow, no rounding ties): t1 the largest, t2 the second largest (max of pairwise mins)
            t1 = wp.max(wp.max(m0, m1), wp.max(m2, m3))
            t2 = wp.max(wp.max(wp.max(wp.min(m0, m1), wp.min(m0, m2)), wp.max(wp.min(m0, m3), wp.min(m1, m2))),
                        wp.max(wp.min(m1, m3), wp.min(m2, m3)))
            # the origin lies in all six planes: undefined (-1)
            if t1 > zero:
                # ties: the first plane in E1..E6 order
                if is_top(m1, m0, t1, t2):
                    r = 0
                elif is_top(m2, m0, t1, t2):
                    r = 1
                elif is_top(m1, m2, t1, t2):
                    r = 2
                elif is_top(m2, m3, t1, t2):
                    r = 3
                elif is_top(m1, m3, t1, t2):
                    r = 4
                else:
                    r = 5
        out[i, j, k, l] = wp.int32(r)

    return SimpleNamespace(
        project=_project, plane=_plane, membership=_membership, dominant=_dominant,
        # helpers for other kernel modules
        fold=fold,
    )


#: kernels by Warp scalar type, declared at import (one overload per float dtype)
KERNELS = KernelTable(_build, keys=FLOATS)

__all__ = ["PLANE_AXES", "FORM_UNRESTRICTED", "FORM_POSITIVE", "FORM_TEMPORAL_POSITIVE", "KERNELS"]
