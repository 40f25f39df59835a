"""Camera intrinsics and projections (Eq. 49-54) as Warp kernels, float32 and float64.

K = [[fx, gamma, u0], [0, fy, v0], [0, 0, 1]] with fx = F / px, fy = F / py (Eq. 49-50, docs/conventions.md);
M = K [R | T] (Eq. 51). Four-vectors are ``[zeta, x, y, z]``; the intrinsics act on the spatial part only,
so a 3x3 K extends to the four-vector as ``K4 = diag(1, K)`` (the temporal component passes through): this
is the project's reading of the paper's ``K . chi`` in Eq. 51-54 (docs/equations.md, "Camera").

Element kernels run over a 4-D batch launch (``relvis_warp._arrays``); row kernels (last argument
``chunk``) loop over ``chunk`` elements of the innermost dimension, a whole row per thread on the CPU.
Invalid inputs give NaN instead of raising, so every kernel is graph-safe. K (``intrinsic_matrix``) and the
projection of a 3D point (``project``) are the device functions of :mod:`.func_geometry`, called here.
"""


from types import SimpleNamespace

import warp as wp

from . import func_geometry as _g
from .common import FLOATS, count_invalid, flat_index
from .common import KERNELS as _COMMON
from .registry import KernelTable


def _build(T):
    v2 = wp.types.vector(2, T)
    v3 = wp.types.vector(3, T)
    v4 = wp.types.vector(4, T)
    v5 = wp.types.vector(5, T)
    m33 = wp.types.matrix((3, 3), T)
    m34 = wp.types.matrix((3, 4), T)
    m35 = wp.types.matrix((3, 5), T)
    m45 = wp.types.matrix((4, 5), T)
    m55 = wp.types.matrix((5, 5), T)
    zero = T(0.0)
    one = T(1.0)
    sfx = T.__name__
    nan_m33 = _COMMON[T].nan_m33
    positive = _g.positive
    intrinsic_mat = _g.intrinsic_matrix
    finish_pixel = _g.finish_pixel
    project = _g.project

    @wp.func
    def k4_rows(K: m33, D: m55, r: int, c: int) -> T:
        """Row r (0..3) of diag(1, K) @ D[0:4, :] at column c: row 0 is D's time row, rows 1-3 are K D[1:4]."""
        if r == 0:
            return D[0, c]
        acc = zero
        for q in range(3):
            acc += K[r - 1, q] * D[q + 1, c]
        return acc

    @wp.kernel(enable_backward=False, name=f"_intrinsics_{sfx}")
    def _intrinsics(F: wp.array4d(dtype=T), px: wp.array4d(dtype=T), py: wp.array4d(dtype=T),
                    u0: wp.array4d(dtype=T), v0: wp.array4d(dtype=T), skew: wp.array4d(dtype=T),
                    out: wp.array4d(dtype=m33)):
        i, j, k, l = wp.tid()
        f = F[i, j, k, l]
        sx = px[i, j, k, l]
        sy = py[i, j, k, l]
        if positive(f) and positive(sx) and positive(sy):
            # Eq. 50: fx = F / px, fy = F / py
            out[i, j, k, l] = intrinsic_mat(f / sx, f / sy, u0[i, j, k, l], v0[i, j, k, l], skew[i, j, k, l])
        else:
            out[i, j, k, l] = nan_m33()

    @wp.kernel(enable_backward=False, name=f"_intrinsics_pixels_{sfx}")
    def _intrinsics_pixels(fx: wp.array4d(dtype=T), fy: wp.array4d(dtype=T), cx: wp.array4d(dtype=T),
                           cy: wp.array4d(dtype=T), skew: wp.array4d(dtype=T), out: wp.array4d(dtype=m33)):
        i, j, k, l = wp.tid()
        out[i, j, k, l] = intrinsic_mat(fx[i, j, k, l], fy[i, j, k, l], cx[i, j, k, l], cy[i, j, k, l],
                                        skew[i, j, k, l])

    @wp.kernel(enable_backward=False, name=f"_check_positive_{sfx}")
    def _check_positive(x: wp.array4d(dtype=T), counts: wp.array(dtype=wp.int64)):
        i, j, k, l = wp.tid()
        if not positive(x[i, j, k, l]):
            count_invalid(counts, flat_index(i, j, k, l, x.shape[1], x.shape[2], x.shape[3]))

    @wp.kernel(enable_backward=False, name=f"_check_finite_{sfx}")
    def _check_finite(x: wp.array4d(dtype=T), counts: wp.array(dtype=wp.int64)):
        i, j, k, l = wp.tid()
        if not wp.isfinite(x[i, j, k, l]):
            count_invalid(counts, flat_index(i, j, k, l, x.shape[1], x.shape[2], x.shape[3]))

    @wp.kernel(enable_backward=False, name=f"_projection_{sfx}")
    def _projection(K: wp.array4d(dtype=m33), R: wp.array4d(dtype=m33), t: wp.array4d(dtype=v3),
                    out: wp.array4d(dtype=m34)):
        i, j, k, l = wp.tid()
        kk = K[i, j, k, l]
        kr = kk @ R[i, j, k, l]
        kt = kk @ t[i, j, k, l]
        m = m34()
        for r in range(3):
            for c in range(3):
                m[r, c] = kr[r, c]
            m[r, 3] = kt[r]
        out[i, j, k, l] = m

    @wp.kernel(enable_backward=False, name=f"_projection4d_{sfx}")
    def _projection4d(K: wp.array4d(dtype=m33), D: wp.array4d(dtype=m55), out: wp.array4d(dtype=m35)):
        i, j, k, l = wp.tid()
        kk = K[i, j, k, l]
        d = D[i, j, k, l]
        m = m35()
        for r in range(3):
            for c in range(5):
                m[r, c] = k4_rows(kk, d, r + 1, c)
        out[i, j, k, l] = m

    @wp.kernel(enable_backward=False, name=f"_projection4d_time_{sfx}")
    def _projection4d_time(K: wp.array4d(dtype=m33), D: wp.array4d(dtype=m55), out: wp.array4d(dtype=m45)):
        i, j, k, l = wp.tid()
        kk = K[i, j, k, l]
        d = D[i, j, k, l]
        m = m45()
        for r in range(4):
            for c in range(5):
                m[r, c] = k4_rows(kk, d, r, c)
        out[i, j, k, l] = m

    @wp.kernel(enable_backward=False, name=f"_sensor_projection_{sfx}")
    def _sensor_projection(K: wp.array4d(dtype=m33), R: wp.array4d(dtype=m33), s: wp.array4d(dtype=v4),
                           out: wp.array4d(dtype=v4), chunk: int):
        i, j, k, c = wp.tid()
        l0 = c * chunk
        for l in range(l0, wp.min(l0 + chunk, out.shape[3])):
            x = s[i, j, k, l]
            # K4 = diag(1, K) applied to [s_zeta, R s_xyz]: the temporal component passes through
            h = K[i, j, k, l] @ (R[i, j, k, l] @ v3(x[1], x[2], x[3]))
            out[i, j, k, l] = v4(x[0], h[0], h[1], h[2])

    @wp.kernel(enable_backward=False, name=f"_project_34_3_{sfx}")
    def _project_34_3(M: wp.array4d(dtype=m34), X: wp.array4d(dtype=v3), out: wp.array4d(dtype=v2),
                      valid: wp.array4d(dtype=wp.uint8), chunk: int):
        i, j, k, c = wp.tid()
        l0 = c * chunk
        for l in range(l0, wp.min(l0 + chunk, out.shape[3])):
            # project gives NaN depth exactly where the pixel is not a finite point in front
            r = project(M[i, j, k, l], X[i, j, k, l])
            out[i, j, k, l] = v2(r[0], r[1])
            valid[i, j, k, l] = wp.uint8(0) if wp.isnan(r[2]) else wp.uint8(1)

    @wp.kernel(enable_backward=False, name=f"_project_34_4_{sfx}")
    def _project_34_4(M: wp.array4d(dtype=m34), X: wp.array4d(dtype=v4), out: wp.array4d(dtype=v2),
                      valid: wp.array4d(dtype=wp.uint8), chunk: int):
        i, j, k, c = wp.tid()
        l0 = c * chunk
        for l in range(l0, wp.min(l0 + chunk, out.shape[3])):
            x = X[i, j, k, l]
            r = finish_pixel(M[i, j, k, l] @ x, x[3])
            out[i, j, k, l] = v2(r[0], r[1])
            valid[i, j, k, l] = wp.uint8(1) if r[2] > zero else wp.uint8(0)

    @wp.kernel(enable_backward=False, name=f"_project_35_4_{sfx}")
    def _project_35_4(M: wp.array4d(dtype=m35), X: wp.array4d(dtype=v4), out: wp.array4d(dtype=v2),
                      valid: wp.array4d(dtype=wp.uint8), chunk: int):
        i, j, k, c = wp.tid()
        l0 = c * chunk
        for l in range(l0, wp.min(l0 + chunk, out.shape[3])):
            x = X[i, j, k, l]
            h = M[i, j, k, l] @ v5(x[0], x[1], x[2], x[3], one)
            r = finish_pixel(h, one)
            out[i, j, k, l] = v2(r[0], r[1])
            valid[i, j, k, l] = wp.uint8(1) if r[2] > zero else wp.uint8(0)

    @wp.kernel(enable_backward=False, name=f"_project_35_5_{sfx}")
    def _project_35_5(M: wp.array4d(dtype=m35), X: wp.array4d(dtype=v5), out: wp.array4d(dtype=v2),
                      valid: wp.array4d(dtype=wp.uint8), chunk: int):
        i, j, k, c = wp.tid()
        l0 = c * chunk
        for l in range(l0, wp.min(l0 + chunk, out.shape[3])):
            x = X[i, j, k, l]
            r = finish_pixel(M[i, j, k, l] @ x, x[4])
            out[i, j, k, l] = v2(r[0], r[1])
            valid[i, j, k, l] = wp.uint8(1) if r[2] > zero else wp.uint8(0)

    return SimpleNamespace(
        intrinsics=_intrinsics, intrinsics_pixels=_intrinsics_pixels, check_positive=_check_positive,
        check_finite=_check_finite, projection=_projection, projection4d=_projection4d,
        projection4d_time=_projection4d_time, sensor_projection=_sensor_projection,
        project={(4, 3): _project_34_3, (4, 4): _project_34_4, (5, 4): _project_35_4, (5, 5): _project_35_5},
        # helpers for other kernel modules
        intrinsic_mat=intrinsic_mat, finish_pixel=finish_pixel,
    )


#: kernels by Warp scalar type, declared at import (one overload per float dtype)
KERNELS = KernelTable(_build, keys=FLOATS)

__all__ = ["KERNELS"]
