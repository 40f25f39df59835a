"""Differentiable kernels of the 4D model: boost, boost matrix, 4D rotation (matrix and applied), affine transform
and the camera matrix, each one thread per batch element with Warp's adjoint (``enable_backward``).

The forward kernels of the other modules are forward-only (``enable_backward=False``) and tuned (row kernels, raw
pointers, grid-stride loops); these are the plain per-element form for the gradient path
(``relvis_warp._autodiff``), built from the same device functions (``relvis_warp.func``), so their values equal the
forward kernels'. Arguments are contiguous ``(n, ...)`` views; ``i<name>`` maps a batch element to its element of
``<name>`` (a broadcast), holds the one element every result reads, or is empty for the identity. Warp's adjoint of
an array read adds into the gradient atomically, so a broadcast argument's gradient sums over the elements that read
it. The boost's backward pass is written by hand instead (``boost_bwd``, and ``boost_bwd_shared`` for one velocity:
a block reduction, not an atomic per vector on one address).
"""

from types import SimpleNamespace

import warp as wp

from . import func_geometry as _fg
from . import func_lorentz as _fl
from .common import FLOATS
from .registry import KernelTable


@wp.func
def at(ix: wp.array(dtype=wp.int32), t: int) -> int:
    """The argument element that batch element ``t`` reads: ``ix[t]``, ``t`` when ``ix`` is empty, ``ix[0]`` when it
    has one entry (one element read by every result: no per-result index to build)."""
    if ix.shape[0] == 0:
        return t
    if ix.shape[0] == 1:
        return ix[0]
    return ix[t]


def _build(T):
    v3 = wp.types.vector(3, T)
    v4 = wp.types.vector(4, T)
    m44 = wp.types.matrix((4, 4), T)
    m33 = wp.types.matrix((3, 3), T)
    v8 = wp.types.vector(8, T)
    sfx = T.__name__
    zero = T(0.0)
    one = T(1.0)
    nan = T(float("nan"))
    idx = wp.array(dtype=wp.int32)
    a1 = wp.array(dtype=T)
    a2 = wp.array2d(dtype=T)
    a3 = wp.array3d(dtype=T)

    @wp.func
    def load3(a: a2, i: int) -> v3:
        return v3(a[i, 0], a[i, 1], a[i, 2])

    @wp.func
    def load4(a: a2, i: int) -> v4:
        return v4(a[i, 0], a[i, 1], a[i, 2], a[i, 3])

    @wp.func
    def load44(a: a3, i: int) -> m44:
        m = m44()
        for r in range(4):
            for c in range(4):
                m[r, c] = a[i, r, c]
        return m

    @wp.func
    def load33(a: a3, i: int) -> m33:
        m = m33()
        for r in range(3):
            for c in range(3):
                m[r, c] = a[i, r, c]
        return m

    @wp.func
    def store4(a: a2, i: int, v: v4):
        for c in range(4):
            a[i, c] = v[c]

    @wp.func
    def store44(a: a3, i: int, m: m44):
        for r in range(4):
            for c in range(4):
                a[i, r, c] = m[r, c]

    @wp.func
    def boost_vjp_beta(x: v4, b: v3, g: v4, gm: T, c: T, dg: v3, dc: v3) -> v3:
        """d(g . boost(x, b)) / db: the velocity's part of the boost's vector-Jacobian product (the four-vector's
        part is boost(g, b), the passive boost matrix being symmetric). With k = c (b . x_s) - Gamma x_0 the boost
        is y_0 = Gamma (x_0 - b . x_s), y_s = x_s + k b; ``gm`` = Gamma, ``c`` = Gamma^2 / (1 + Gamma) and their
        gradients ``dg`` = Gamma^3 b, ``dc`` (:func:`velocity_terms`), hoisted where b is shared."""
        xs = v3(x[1], x[2], x[3])
        gs = v3(g[1], g[2], g[3])
        bx = wp.dot(b, xs)
        k = c * bx - gm * x[0]
        dk = dc * bx + c * xs - dg * x[0]
        return g[0] * (dg * (x[0] - bx) - gm * xs) + wp.dot(gs, b) * dk + k * gs

    @wp.func
    def velocity_terms(b: v3) -> v8:
        """Gamma, c = Gamma^2 / (1 + Gamma), dGamma/db = Gamma^3 b and dc/db of one velocity, packed
        (0: Gamma, 1: c, 2-4: dGamma/db, 5-7: dc/db); NaN for an invalid velocity."""
        gm = _fl.lorentz_factor(b)
        c = gm * gm / (one + gm)
        dg = gm * gm * gm * b
        dc = gm * (T(2.0) + gm) / ((one + gm) * (one + gm)) * dg
        return v8(gm, c, dg[0], dg[1], dg[2], dc[0], dc[1], dc[2])

    @wp.func
    def add_row4(a: a2, ia: idx, i: int, v: v4, accumulate: int):
        # several results read row i (a broadcast): they add atomically; else one writer (store, or add into a
        # gradient that already holds values)
        if ia.shape[0] > 0:
            for c in range(4):
                wp.atomic_add(a, i, c, v[c])
        elif accumulate != 0:
            store4(a, i, load4(a, i) + v)
        else:
            store4(a, i, v)

    @wp.func
    def add_row3(a: a2, ia: idx, i: int, v: v3, accumulate: int):
        if ia.shape[0] > 0:
            for c in range(3):
                wp.atomic_add(a, i, c, v[c])
        elif accumulate != 0:
            for c in range(3):
                a[i, c] = a[i, c] + v[c]
        else:
            for c in range(3):
                a[i, c] = v[c]

    @wp.kernel(enable_backward=False, name=f"_boost_bwd_{sfx}")
    def _boost_bwd(x: a2, ix: idx, beta: a2, ibeta: idx, sign: T, g: a2, gx: a2, gbeta: a2, accumulate: int):
        # the boost's backward pass, by hand: fewer operations than Warp's generated adjoint (which replays the
        # forward pass and adds every partial atomically); gx or gbeta of 0 rows: that gradient is not wanted
        t = wp.tid()
        i = at(ix, t)
        j = at(ibeta, t)
        b = sign * load3(beta, j)
        gt = load4(g, t)
        v = velocity_terms(b)  # Gamma once for both gradients
        if gx.shape[0] > 0:
            ax = v4(nan, nan, nan, nan)
            if _fl.valid_beta(b):
                ax = _fl.boost_vec_pre(gt, b, v[0], v[1])
            add_row4(gx, ix, i, ax, accumulate)
        if gbeta.shape[0] > 0:
            ab = boost_vjp_beta(load4(x, i), b, gt, v[0], v[1], v3(v[2], v[3], v[4]), v3(v[5], v[6], v[7]))
            add_row3(gbeta, ibeta, j, sign * ab, accumulate)

    @wp.kernel(enable_backward=False, name=f"_boost_bwd_shared_{sfx}")
    def _boost_bwd_shared(x: a2, beta: a2, sign: T, g: a2, gx: a2, gbeta: a1, accumulate: int, nblocks: int):
        # one velocity for every vector (CUDA, a tiled launch): each thread strides over the vectors and sums its
        # share of the velocity's gradient in registers, the block adds its threads' sums (a tile reduction) and one
        # thread adds the block's into gbeta: nblocks atomics instead of one per vector on one address
        blk, lane = wp.tid()
        b = sign * load3(beta, 0)
        v = velocity_terms(b)  # the velocity's terms once per thread, not per vector
        gm = v[0]
        c = v[1]
        dg = v3(v[2], v[3], v[4])
        dc = v3(v[5], v[6], v[7])
        ok = _fl.valid_beta(b)
        acc = v3()
        n = g.shape[0]
        i = blk * wp.block_dim() + lane
        while i < n:
            gt = load4(g, i)
            if gx.shape[0] > 0:
                ax = v4(nan, nan, nan, nan)
                if ok:
                    ax = _fl.boost_vec_pre(gt, b, gm, c)
                if accumulate != 0:
                    ax = ax + load4(gx, i)
                store4(gx, i, ax)
            acc = acc + boost_vjp_beta(load4(x, i), b, gt, gm, c, dg, dc)
            i += nblocks * wp.block_dim()
        s0 = wp.tile_sum(wp.tile(acc[0]))
        s1 = wp.tile_sum(wp.tile(acc[1]))
        s2 = wp.tile_sum(wp.tile(acc[2]))
        if lane == 0 and gbeta.shape[0] > 0:
            wp.atomic_add(gbeta, 0, sign * wp.tile_extract(s0, 0))
            wp.atomic_add(gbeta, 1, sign * wp.tile_extract(s1, 0))
            wp.atomic_add(gbeta, 2, sign * wp.tile_extract(s2, 0))

    @wp.kernel(name=f"_boost_ad_{sfx}")
    def _boost(x: a2, ix: idx, beta: a2, ibeta: idx, sign: T, out: a2):
        t = wp.tid()
        store4(out, t, _fl.boost(load4(x, at(ix, t)), sign * load3(beta, at(ibeta, t))))

    @wp.kernel(name=f"_boost_matrix_ad_{sfx}")
    def _boost_matrix(beta: a2, ibeta: idx, sign: T, out: a3):
        t = wp.tid()
        store44(out, t, _fl.boost_matrix(sign * load3(beta, at(ibeta, t))))

    @wp.kernel(name=f"_axis_boost_matrix_ad_{sfx}")
    def _axis_boost_matrix(speed: a1, ispeed: idx, axis: int, sign: T, out: a3):
        # the forward kernel's formula (kernels.lorentz._axis_boost_matrix): Eq. 4-6 along one axis
        t = wp.tid()
        b = sign * speed[at(ispeed, t)]
        m = wp.identity(n=4, dtype=T)
        if not (wp.abs(b) < one):
            m = m * nan
        else:
            g = one / wp.sqrt((one - wp.abs(b)) * (one + wp.abs(b)))
            c = axis + 1
            m[0, 0] = g
            m[c, c] = g
            m[0, c] = zero - g * b
            m[c, 0] = zero - g * b
        store44(out, t, m)

    @wp.kernel(name=f"_rotation4d_ad_{sfx}")
    def _rotation4d(psi: a1, ipsi: idx, theta: a1, itheta: idx, phi: a1, iphi: idx, psi_t: a1, ipsi_t: idx,
                    theta_t: a1, itheta_t: idx, phi_t: a1, iphi_t: idx, out: a3):
        t = wp.tid()
        store44(out, t, _fg.rotation4d(psi[at(ipsi, t)], theta[at(itheta, t)], phi[at(iphi, t)],
                                       psi_t[at(ipsi_t, t)], theta_t[at(itheta_t, t)], phi_t[at(iphi_t, t)]))

    @wp.kernel(name=f"_rotate4d_ad_{sfx}")
    def _rotate4d(x: a2, ix: idx, psi: a1, ipsi: idx, theta: a1, itheta: idx, phi: a1, iphi: idx, psi_t: a1,
                  ipsi_t: idx, theta_t: a1, itheta_t: idx, phi_t: a1, iphi_t: idx, out: a2):
        t = wp.tid()
        store4(out, t, _fg.rotate4d(load4(x, at(ix, t)), psi[at(ipsi, t)], theta[at(itheta, t)], phi[at(iphi, t)],
                                    psi_t[at(ipsi_t, t)], theta_t[at(itheta_t, t)], phi_t[at(iphi_t, t)]))

    @wp.kernel(name=f"_transform_ad_{sfx}")
    def _transform(x: a2, ix: idx, L: a3, iL: idx, a: a2, ia: idx, out: a2):
        # a is (0, 4) for L x alone: no "+ 0" that would turn -0 into +0, as the forward kernel
        t = wp.tid()
        y = load44(L, at(iL, t)) @ load4(x, at(ix, t))
        if a.shape[0] > 0:
            y = y + load4(a, at(ia, t))
        store4(out, t, y)

    @wp.kernel(name=f"_projection_ad_{sfx}")
    def _projection(K: a3, iK: idx, R: a3, iR: idx, Tr: a2, iT: idx, out: a3):
        # M = K [R | T] with the products of relvis_warp.camera.projection's kernel (K @ R, K @ T)
        t = wp.tid()
        kk = load33(K, at(iK, t))
        kr = kk @ load33(R, at(iR, t))
        kt = kk @ load3(Tr, at(iT, t))
        for r in range(3):
            for c in range(3):
                out[t, r, c] = kr[r, c]
            out[t, r, 3] = kt[r]

    return SimpleNamespace(boost=_boost, boost_bwd=_boost_bwd, boost_bwd_shared=_boost_bwd_shared,
                           boost_matrix=_boost_matrix, axis_boost_matrix=_axis_boost_matrix, rotation4d=_rotation4d,
                           rotate4d=_rotate4d, transform=_transform, projection=_projection)


#: differentiable kernels by Warp scalar type, declared at import
KERNELS = KernelTable(_build, keys=FLOATS)

__all__ = ["KERNELS"]
