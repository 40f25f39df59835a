"""Cross-dimensional metric (Eq. 37-47) as Warp kernels, float32 and float64.

A point is the four-vector ``p = [S, X, Y, Z] = [zeta e_zeta, x e_x, y e_y, z e_z]`` (the project's
``[zeta, x, y, z]`` order, docs/conventions.md), the coordinates already multiplied by their e-coefficients.
The six commutative paths (Table 1, Fig. 12) are the factors of Eq. 47 in the printed order; each is the
0/+-1 pattern of Eq. 37 with its columns scaled by ``p``:

    rows 0 and 1 (R^1 and R^2) depend on the path, rows 2 and 3 are shared:
    row 2 (R^3)  = [0,  X,  Y,  Z]
    row 3 (R^4)  = [S, -X, -Y, -Z]

    n  path (R^1, R^2)   row 0          row 1          Eq.
    0  z, zx             [0, 0, 0, Z]   [0, X, 0, Z]   38
    1  z, zy             [0, 0, 0, Z]   [0, 0, Y, Z]   39
    2  x, xz             [0, X, 0, 0]   [0, X, 0, Z]   40
    3  x, xy             [0, X, 0, 0]   [0, X, Y, 0]   41 (the matrix of Eq. 37)
    4  y, yx             [0, 0, Y, 0]   [0, X, Y, 0]   42
    5  y, yz             [0, 0, Y, 0]   [0, 0, Y, Z]   43

Characteristic polynomials are det(lambda I - M) = lambda^4 + c3 lambda^3 + c2 lambda^2 + c1 lambda + c0,
stored highest power first ``[1, c3, c2, c1, c0]`` and computed with the Faddeev-LeVerrier recursion.
The direction matrices of Eq. 44-46 are products of a direction's two paths, in the order of the printed
headers: D_x = M4 M3 (x -> xy & x -> xz), D_y = M5 M6 (y -> yx & y -> yz), D_z = M1 M2 (z -> zx & z -> zy);
the characteristic polynomial does not depend on the order (AB and BA share it).

Stacked outputs (six paths, three directions) are written through a 4-D view whose last dimension is the
launch's last dimension times the stack size (C order: element ``n`` of batch entry ``(i, j, k, l)`` is at
``[i, j, k, l * N + n]``).
"""


from types import SimpleNamespace

import warp as wp

from .common import FLOATS
from .registry import KernelTable

#: number of paths (Eq. 38-43) and of directions (Eq. 44-46)
N_PATHS = 6
N_DIRECTIONS = 3

#: codes of the surface quantities (relvis_warp.metric.SURFACE_QUANTITIES)
Q_DET = 0
Q_TRACE = 1
Q_FROBENIUS = 2


def _build(T):
    v4 = wp.types.vector(4, T)
    v5 = wp.types.vector(5, T)
    m44 = wp.types.matrix((4, 4), T)
    zero = T(0.0)
    one = T(1.0)
    half = T(0.5)
    sfx = T.__name__

    @wp.func
    def path_matrix(p: v4, n: int) -> m44:
        """Path matrix M_{n+1} of Eq. 47 (n = 0..5, the order of Eq. 38-43) at p = [S, X, Y, Z]."""
        m = m44(zero, zero, zero, zero, zero, zero, zero, zero, zero, zero, zero, zero, zero, zero, zero, zero)
        # a: the R^1 axis (column 1 = x, 2 = y, 3 = z); b: the second axis of the R^2 plane
        a = 3
        b = 1
        if n == 1:
            b = 2
        elif n == 2:
            a = 1
            b = 3
        elif n == 3:
            a = 1
            b = 2
        elif n == 4:
            a = 2
            b = 1
        elif n == 5:
            a = 2
            b = 3
        m[0, a] = p[a]
        m[1, a] = p[a]
        m[1, b] = p[b]
        for c in range(1, 4):
            m[2, c] = p[c]
            m[3, c] = -p[c]
        m[3, 0] = p[0]
        return m

    @wp.func
    def direction_mat(p: v4, d: int) -> m44:
        """Direction matrix of Eq. 44-46 (d = 0: x, 1: y, 2: z): the product of that direction's two paths.

        x: M4 M3 (x -> xy, then x -> xz), y: M5 M6 (y -> yx, then y -> yz), z: M1 M2 (z -> zx, then z -> zy).
        """
        r = path_matrix(p, 0) @ path_matrix(p, 1)
        if d == 0:
            r = path_matrix(p, 3) @ path_matrix(p, 2)
        elif d == 1:
            r = path_matrix(p, 4) @ path_matrix(p, 5)
        return r

    @wp.func
    def metric_product_mat(p: v4) -> m44:
        """Eq. 47: M1 M2 M3 M4 M5 M6, multiplied left to right in the printed order."""
        r = path_matrix(p, 0)
        for n in range(1, 6):
            r = r @ path_matrix(p, n)
        return r

    @wp.func
    def charpoly(A: m44) -> v5:
        """[1, c3, c2, c1, c0] of det(lambda I - A) by Faddeev-LeVerrier: M_1 = I, c_{4-k} = -tr(A M_k) / k,
        M_{k+1} = A M_k + c_{4-k} I."""
        ident = wp.identity(n=4, dtype=T)
        am = A
        c3 = -wp.trace(am)
        am = A @ (am + c3 * ident)
        c2 = -wp.trace(am) * half
        am = A @ (am + c2 * ident)
        c1 = -wp.trace(am) / T(3.0)
        am = A @ (am + c1 * ident)
        c0 = -wp.trace(am) * T(0.25)
        return v5(one, c3, c2, c1, c0)

    @wp.func
    def frobenius(A: m44) -> T:
        """Frobenius norm, scaled by the largest entry so that float32 squares do not overflow."""
        mx = zero
        for r in range(4):
            for c in range(4):
                mx = wp.max(mx, wp.abs(A[r, c]))
        if mx == zero:
            return zero
        if not wp.isfinite(mx):
            return mx
        acc = zero
        for r in range(4):
            for c in range(4):
                q = A[r, c] / mx
                acc += q * q
        return wp.sqrt(acc) * mx

    @wp.func
    def surface_value(p: v4, quantity: int) -> T:
        """Scalar of Eq. 47 at p: 0 det (the product of the six path determinants, = -(S X Y Z)^6),
        1 trace, 2 Frobenius norm of the product matrix."""
        if quantity == 0:
            d = one
            for n in range(6):
                d = d * wp.determinant(path_matrix(p, n))
            return d
        P = metric_product_mat(p)
        if quantity == 1:
            return wp.trace(P)
        return frobenius(P)

    @wp.func
    def grid_point(r: int, c: int, h: int, w: int, cx: T, cy: T, sx: T, sy: T, z: T, zeta: T, e: v4) -> v4:
        """Point of pixel (row r, column c) of an h x w grid centred on (cx, cy): x grows with the column,
        y with the row, pixel centres at (c - (w-1)/2) sx and (r - (h-1)/2) sy; returns [S, X, Y, Z]."""
        x = cx + (T(c) - T(w - 1) * half) * sx
        y = cy + (T(r) - T(h - 1) * half) * sy
        return v4(zeta * e[0], x * e[1], y * e[2], z * e[3])

    @wp.kernel(enable_backward=False, name=f"_path_matrices_{sfx}")
    def _path_matrices(points: wp.array4d(dtype=v4), out: wp.array4d(dtype=m44)):
        i, j, k, l = wp.tid()
        p = points[i, j, k, l]
        for n in range(6):
            out[i, j, k, l * 6 + n] = path_matrix(p, n)

    @wp.kernel(enable_backward=False, name=f"_path_polynomials_{sfx}")
    def _path_polynomials(points: wp.array4d(dtype=v4), out: wp.array4d(dtype=v5)):
        i, j, k, l = wp.tid()
        p = points[i, j, k, l]
        for n in range(6):
            out[i, j, k, l * 6 + n] = charpoly(path_matrix(p, n))

    @wp.kernel(enable_backward=False, name=f"_direction_matrices_{sfx}")
    def _direction_matrices(points: wp.array4d(dtype=v4), out: wp.array4d(dtype=m44)):
        i, j, k, l = wp.tid()
        p = points[i, j, k, l]
        for d in range(3):
            out[i, j, k, l * 3 + d] = direction_mat(p, d)

    @wp.kernel(enable_backward=False, name=f"_direction_polynomials_{sfx}")
    def _direction_polynomials(points: wp.array4d(dtype=v4), out: wp.array4d(dtype=v5)):
        i, j, k, l = wp.tid()
        p = points[i, j, k, l]
        for d in range(3):
            out[i, j, k, l * 3 + d] = charpoly(direction_mat(p, d))

    @wp.kernel(enable_backward=False, name=f"_metric_product_{sfx}")
    def _metric_product(points: wp.array4d(dtype=v4), out: wp.array4d(dtype=m44)):
        i, j, k, l = wp.tid()
        out[i, j, k, l] = metric_product_mat(points[i, j, k, l])

    @wp.kernel(enable_backward=False, name=f"_metric_surface_{sfx}")
    def _metric_surface(points: wp.array4d(dtype=v4), quantity: int, out: wp.array4d(dtype=T)):
        i, j, k, l = wp.tid()
        out[i, j, k, l] = surface_value(points[i, j, k, l], quantity)

    @wp.kernel(enable_backward=False, name=f"_grid_points_{sfx}")
    def _grid_points(e: wp.array4d(dtype=v4), cx: T, cy: T, sx: T, sy: T, z: T, zeta: T,
                     out: wp.array4d(dtype=v4)):
        # launched over (1, 1, H, W)
        i, j, k, l = wp.tid()
        out[i, j, k, l] = grid_point(k, l, out.shape[2], out.shape[3], cx, cy, sx, sy, z, zeta, e[0, 0, 0, 0])

    @wp.kernel(enable_backward=False, name=f"_surface_grid_{sfx}")
    def _surface_grid(e: wp.array4d(dtype=v4), cx: T, cy: T, sx: T, sy: T, z: T, zeta: T, quantity: int,
                      out: wp.array4d(dtype=T)):
        # launched over (1, 1, H, W)
        i, j, k, l = wp.tid()
        p = grid_point(k, l, out.shape[2], out.shape[3], cx, cy, sx, sy, z, zeta, e[0, 0, 0, 0])
        out[i, j, k, l] = surface_value(p, quantity)

    return SimpleNamespace(
        path_matrices=_path_matrices, path_polynomials=_path_polynomials, direction_matrices=_direction_matrices,
        direction_polynomials=_direction_polynomials, metric_product=_metric_product, metric_surface=_metric_surface,
        grid_points=_grid_points, surface_grid=_surface_grid,
        # helpers for other kernel modules (e.g. the frame kernels rasterising the Fig. 14 mask)
        path_matrix=path_matrix, direction_mat=direction_mat, metric_product_mat=metric_product_mat,
        charpoly=charpoly, surface_value=surface_value, grid_point=grid_point,
    )


#: kernels by Warp scalar type, declared at import (one overload per float dtype)
KERNELS = KernelTable(_build, keys=FLOATS)

__all__ = ["N_PATHS", "N_DIRECTIONS", "Q_DET", "Q_TRACE", "Q_FROBENIUS", "KERNELS"]
