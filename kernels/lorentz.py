"""Lorentz factors and boosts (Eq. 3-10) as Warp kernels, float32 and float64.

Layout (docs/conventions.md): four-vectors ``[zeta, x, y, z]``, metric (+,-,-,-), c = 1.
``boost_matrix`` is the paper's passive tau_Gamma (Eq. 8); ``sign = -1`` gives the active boost.
Every kernel runs over a 4-D batch launch (see ``relvis_warp._arrays``); invalid velocities
(|beta| >= 1 or not finite) give NaN outputs instead of raising, so the kernels are graph-safe.
"""


from types import SimpleNamespace

import warp as wp

from .common import FLOATS, count_invalid, flat_index
from .common import KERNELS as _COMMON
from .registry import KernelTable

#: grid-stride kernels (boost, rotate4d): CUDA blocks of STRIDED_BLOCK threads, ``strided_blocks`` of them per SM
#: (in each kernel namespace). Their launch bounds (STRIDED_BLOCK, strided_blocks) cap registers at
#: 65536 / (256 strided_blocks) per thread, so the wrapper's grid of SMs x strided_blocks blocks is resident at once:
#: one wave, every thread the same share of vectors, no second wave of blocks
STRIDED_BLOCK = 256


def _build(T):
    v3 = wp.types.vector(3, T)
    v4 = wp.types.vector(4, T)
    m44 = wp.types.matrix((4, 4), T)
    zero = T(0.0)
    one = T(1.0)
    half = T(0.5)
    nan = T(float("nan"))
    sfx = T.__name__
    nan_m44 = _COMMON[T].nan_m44

    # below this |b|^2 the squares of the components near or under the smallest normal number lose digits
    # (|b| < ~1e-19 in float32, ~1e-154 in float64 underflows to 0): speed() then scales first, as a hypot does
    tiny_sq = T(2.0**-100) if T is wp.float32 else T(2.0**-900)

    @wp.func
    def speed(b: v3) -> T:
        """|b| without underflow: sqrt(b.b), or m sqrt((b/m).(b/m)) with m = max |b_i| where b.b is tiny."""
        d = wp.dot(b, b)
        if d < tiny_sq:
            m = wp.max(wp.max(wp.abs(b[0]), wp.abs(b[1])), wp.abs(b[2]))
            if m == zero:
                return zero
            s = b / m
            return m * wp.sqrt(wp.dot(s, s))
        return wp.sqrt(d)

    @wp.func
    def gamma_of_speed(bm: T) -> T:
        # (1 - |b|)(1 + |b|) keeps the digits that 1 - |b|^2 loses near |b| = 1 (cosh of the rapidity)
        return one / wp.sqrt((one - bm) * (one + bm))

    if T is wp.float32:
        @wp.func
        def complement_sq(b: v3) -> T:
            """1 - |b|^2, formed in float64 (the squares of float32 values are exact there): float32's rounding of
            |b|^2 near 1 would cost up to a few % of Gamma for a general direction. NaN or <= 0 when invalid."""
            x = wp.float64(b[0])
            y = wp.float64(b[1])
            z = wp.float64(b[2])
            return T(wp.float64(1.0) - (x * x + y * y + z * z))
    else:
        @wp.func
        def complement_sq(b: v3) -> T:
            """1 - |b|^2 as (1 - |b|)(1 + |b|), which keeps the digits 1 - |b|^2 loses near |b| = 1."""
            bm = speed(b)
            return (one - bm) * (one + bm)

    @wp.func
    def valid_beta(b: v3) -> wp.bool:
        # |b|^2 < 1, judged on the complement Gamma is formed from; NaN and inf fail the comparison
        return complement_sq(b) > zero

    @wp.func
    def gamma_of_beta(b: v3) -> T:
        """Gamma of a velocity (cosh of the rapidity); meaningful where valid_beta(b)."""
        return one / wp.sqrt(complement_sq(b))

    @wp.func
    def log1p(x: T) -> T:
        # Goldberg's trick: log(u) * x / (u - 1) cancels the rounding of u = 1 + x (Warp has no log1p)
        u = one + x
        if u == one:
            return x
        return wp.log(u) * x / (u - one)

    @wp.func
    def boost_vec_pre(x: v4, b: v3, g: T, c: T) -> v4:
        """``boost_vec`` given Gamma ``g`` and ``c = g g / (1 + g)`` of a valid velocity b (set-up hoisted)."""
        bx = b[0] * x[1] + b[1] * x[2] + b[2] * x[3]
        # spatial block delta_ij + Gamma^2/(1+Gamma) b_i b_j: exact identity at b = 0 (docs/conventions.md)
        k = c * bx - g * x[0]
        return v4(g * (x[0] - bx), x[1] + k * b[0], x[2] + k * b[1], x[3] + k * b[2])

    @wp.func
    def boost_vec(x: v4, b: v3) -> v4:
        """Passive boost (Eq. 8) of one four-vector, without forming the matrix."""
        if not valid_beta(b):
            return v4(nan, nan, nan, nan)
        g = gamma_of_beta(b)
        return boost_vec_pre(x, b, g, g * g / (one + g))

    @wp.func
    def boost_mat(b: v3) -> m44:
        """The general passive boost matrix tau_Gamma of Eq. 8."""
        if not valid_beta(b):
            return nan_m44()
        g = gamma_of_beta(b)
        c = g * g / (one + g)
        # zero - g b keeps +0.0 (not -0.0) at b = 0, so beta = 0 is the identity bit for bit
        t0 = zero - g * b[0]
        t1 = zero - g * b[1]
        t2 = zero - g * b[2]
        return m44(
            g, t0, t1, t2,
            t0, one + c * b[0] * b[0], c * b[0] * b[1], c * b[0] * b[2],
            t1, c * b[1] * b[0], one + c * b[1] * b[1], c * b[1] * b[2],
            t2, c * b[2] * b[0], c * b[2] * b[1], one + c * b[2] * b[2],
        )  # fmt: skip

    @wp.func
    def eta_transpose_eta(L: m44) -> m44:
        """eta L^T eta, the inverse of a Lorentz matrix."""
        r = wp.transpose(L)
        for i in range(1, 4):
            r[0, i] = -r[0, i]
            r[i, 0] = -r[i, 0]
        return r

    @wp.kernel(enable_backward=False, name=f"_lorentz_factor_{sfx}")
    def _lorentz_factor(beta: wp.array4d(dtype=v3), out: wp.array4d(dtype=T)):
        i, j, k, l = wp.tid()
        b = beta[i, j, k, l]
        if valid_beta(b):
            out[i, j, k, l] = gamma_of_beta(b)
        else:
            out[i, j, k, l] = nan

    @wp.kernel(enable_backward=False, name=f"_rapidity_{sfx}")
    def _rapidity(beta: wp.array4d(dtype=v3), out: wp.array4d(dtype=T)):
        i, j, k, l = wp.tid()
        b = beta[i, j, k, l]
        if valid_beta(b):
            bm = speed(b)
            # artanh(b) = 1/2 log((1+b)/(1-b)) = 1/2 log1p(2b/(1-b)), 1 - b = (1 - b^2)/(1 + b) from the accurate
            # complement; log1p keeps small speeds exact
            out[i, j, k, l] = half * log1p(T(2.0) * bm * (one + bm) / complement_sq(b))
        else:
            out[i, j, k, l] = nan

    @wp.kernel(enable_backward=False, name=f"_boost_matrix_{sfx}")
    def _boost_matrix(beta: wp.array4d(dtype=v3), sign: T, out: wp.array4d(dtype=m44)):
        i, j, k, l = wp.tid()
        out[i, j, k, l] = boost_mat(sign * beta[i, j, k, l])

    @wp.kernel(enable_backward=False, name=f"_axis_boost_matrix_{sfx}")
    def _axis_boost_matrix(speed: wp.array4d(dtype=T), axis: int, sign: T, out: wp.array4d(dtype=m44)):
        i, j, k, l = wp.tid()
        b = sign * speed[i, j, k, l]
        m = wp.identity(n=4, dtype=T)
        if not (wp.abs(b) < one):
            m = nan_m44()
        else:
            g = gamma_of_speed(wp.abs(b))
            a = axis + 1
            m[0, 0] = g
            m[a, a] = g
            m[0, a] = zero - g * b
            m[a, 0] = zero - g * b
        out[i, j, k, l] = m

    @wp.kernel(enable_backward=False, name=f"_boost_{sfx}")
    def _boost(x: wp.array4d(dtype=v4), beta: wp.array4d(dtype=v3), sign: T, beta_row_const: int,
               out: wp.array4d(dtype=v4), chunk: int):
        # row kernel: thread (i, j, k, c) boosts elements [c chunk, (c+1) chunk) of the innermost dim
        i, j, k, c = wp.tid()
        l0 = c * chunk
        l1 = wp.min(l0 + chunk, out.shape[3])
        if beta_row_const != 0 and l1 - l0 > 1:
            # one velocity for the whole row: form the matrix once, then a 4x4 product per vector
            m = boost_mat(sign * beta[i, j, k, l0])
            for l in range(l0, l1):
                out[i, j, k, l] = m @ x[i, j, k, l]
        else:
            for l in range(l0, l1):
                out[i, j, k, l] = boost_vec(x[i, j, k, l], sign * beta[i, j, k, l])

    blocks = 4  # 34 (float32) / 56 (float64) registers on sm_90: within the 64 this allows, no spills

    @wp.kernel(enable_backward=False, name=f"_boost_strided_{sfx}", launch_bounds=(STRIDED_BLOCK, blocks))
    def _boost_strided(x: wp.array(dtype=v4), beta: wp.array4d(dtype=v3), sign: T, nthreads: int,
                       out: wp.array(dtype=v4)):
        # one velocity, contiguous vectors, a fixed grid of nthreads: thread t takes vectors t, t + nthreads, ...,
        # so a warp's loads stay coalesced while Gamma (a sqrt and a divide) is formed once per thread, not per
        # vector; the per-vector arithmetic is boost_vec's, so results equal the per-vector kernel's
        t = wp.tid()
        n = out.shape[0]
        b = sign * beta[0, 0, 0, 0]
        ok = valid_beta(b)
        g = gamma_of_beta(b)
        c = g * g / (one + g)
        nanv = v4(nan, nan, nan, nan)
        i = int(t)
        # two vectors per step, both loads before either store (out may alias x): twice the loads in flight
        while i + nthreads < n:
            p = x[i]
            q = x[i + nthreads]
            if ok:
                out[i] = boost_vec_pre(p, b, g, c)
                out[i + nthreads] = boost_vec_pre(q, b, g, c)
            else:
                out[i] = nanv
                out[i + nthreads] = nanv
            i += 2 * nthreads
        if i < n:
            if ok:
                out[i] = boost_vec_pre(x[i], b, g, c)
            else:
                out[i] = nanv

    @wp.kernel(enable_backward=False, name=f"_matmul44_{sfx}")
    def _matmul44(a: wp.array4d(dtype=m44), b: wp.array4d(dtype=m44), out: wp.array4d(dtype=m44)):
        i, j, k, l = wp.tid()
        out[i, j, k, l] = a[i, j, k, l] @ b[i, j, k, l]

    @wp.kernel(enable_backward=False, name=f"_lorentz_inverse_{sfx}")
    def _lorentz_inverse(a: wp.array4d(dtype=m44), out: wp.array4d(dtype=m44)):
        i, j, k, l = wp.tid()
        out[i, j, k, l] = eta_transpose_eta(a[i, j, k, l])

    @wp.kernel(enable_backward=False, name=f"_affine4_{sfx}")
    def _affine4(x: wp.array4d(dtype=v4), L: wp.array4d(dtype=m44), a: wp.array4d(dtype=v4),
                 row_const: int, out: wp.array4d(dtype=v4), chunk: int):
        i, j, k, c = wp.tid()
        l0 = c * chunk
        l1 = wp.min(l0 + chunk, out.shape[3])
        if row_const != 0 and l1 - l0 > 1:
            # one transform for the whole row: keep it in registers
            m = L[i, j, k, l0]
            t = a[i, j, k, l0]
            for l in range(l0, l1):
                out[i, j, k, l] = m @ x[i, j, k, l] + t
        else:
            for l in range(l0, l1):
                out[i, j, k, l] = L[i, j, k, l] @ x[i, j, k, l] + a[i, j, k, l]

    # -- CPU row kernels: Warp's CPU backend runs a launch on one thread, and relvis_warp._arrays.launch_bands runs
    # bands of rows side by side. A row of contiguous four-vectors with one transform is read through a raw pointer
    # hoisted out of the loop, as flat scalars: an array access ``x[i, j, k, l]`` costs a stride multiplication and
    # a negative-index fix-up per index per element, and the loop over Warp's range iterator is not one LLVM
    # vectorises. The arithmetic is ``m @ x`` (+ t) written out in the order Warp's mat-vec product uses,
    # ((m[r,0] x0 + m[r,1] x1) + m[r,2] x2) + m[r,3] x3, each product and sum its own statement (nothing to fuse
    # into an FMA), so the values are the matrix path's bit for bit. Separate modules ("unique"): CUDA never
    # builds them.

    @wp.func_native("""
    return (wp::uint64)((const char*)a.data + (wp::int64)i * a.strides[0] + (wp::int64)j * a.strides[1]
                        + (wp::int64)k * a.strides[2]);
    """)
    def row_addr(a: wp.array4d(dtype=v4), i: int, j: int, k: int) -> wp.uint64:
        """Address of element (i, j, k, 0) of a 4-D array of four-vectors."""
        ...

    @wp.func_native(f"return reinterpret_cast<const wp::{sfx}*>(p)[e];")
    def load_at(p: wp.uint64, e: wp.int64) -> T:
        """Scalar ``e`` of the contiguous scalars at address ``p``."""
        ...

    @wp.func_native(f"reinterpret_cast<wp::{sfx}*>(p)[e] = v;")
    def store_at(p: wp.uint64, e: wp.int64, v: T):
        """Write scalar ``e`` of the contiguous scalars at address ``p``."""
        ...

    def make_transform_flat(translate: bool):
        @wp.func
        def transform_flat(px: wp.uint64, po: wp.uint64, n: wp.int64, m: m44, t: v4):
            """``out = m @ x + t`` (``m @ x`` without ``translate``: no ``+ 0`` to turn -0 into +0) for n contiguous
            four-vectors at px (in) and po (out; may be px: each vector's four loads come before its stores)."""
            m00 = m[0, 0]
            m01 = m[0, 1]
            m02 = m[0, 2]
            m03 = m[0, 3]
            m10 = m[1, 0]
            m11 = m[1, 1]
            m12 = m[1, 2]
            m13 = m[1, 3]
            m20 = m[2, 0]
            m21 = m[2, 1]
            m22 = m[2, 2]
            m23 = m[2, 3]
            m30 = m[3, 0]
            m31 = m[3, 1]
            m32 = m[3, 2]
            m33 = m[3, 3]
            e = wp.int64(0)
            ne = n * wp.int64(4)
            # a while loop with one exit: the form LLVM's loop vectoriser takes (it adds the run-time alias check)
            while e < ne:
                a = load_at(px, e)
                b = load_at(px, e + wp.int64(1))
                c = load_at(px, e + wp.int64(2))
                d = load_at(px, e + wp.int64(3))
                r0 = m00 * a + m01 * b + m02 * c + m03 * d
                r1 = m10 * a + m11 * b + m12 * c + m13 * d
                r2 = m20 * a + m21 * b + m22 * c + m23 * d
                r3 = m30 * a + m31 * b + m32 * c + m33 * d
                if wp.static(translate):
                    r0 = r0 + t[0]
                    r1 = r1 + t[1]
                    r2 = r2 + t[2]
                    r3 = r3 + t[3]
                store_at(po, e, r0)
                store_at(po, e + wp.int64(1), r1)
                store_at(po, e + wp.int64(2), r2)
                store_at(po, e + wp.int64(3), r3)
                e += wp.int64(4)

        return transform_flat

    affine_flat = make_transform_flat(True)
    linear_flat = make_transform_flat(False)
    zero4 = v4(zero, zero, zero, zero)

    @wp.kernel(enable_backward=False, module="unique", name=f"_boost_cpu_{sfx}")
    def _boost_cpu(x: wp.array4d(dtype=v4), beta: wp.array4d(dtype=v3), sign: T, beta_row_const: int,
                   flat: int, out: wp.array4d(dtype=v4), chunk: int):
        # _boost on the CPU: one thread a row (chunk = the row); flat != 0: x's and out's rows are contiguous
        i, j, k, c = wp.tid()
        l0 = c * chunk
        l1 = wp.min(l0 + chunk, out.shape[3])
        if beta_row_const != 0 and l1 - l0 > 1:
            m = boost_mat(sign * beta[i, j, k, l0])
            if flat != 0:
                s = wp.uint64(l0) * wp.uint64(wp.static(4 * wp.types.type_size_in_bytes(T)))
                linear_flat(row_addr(x, i, j, k) + s, row_addr(out, i, j, k) + s, wp.int64(l1 - l0), m, zero4)
            else:
                for l in range(l0, l1):
                    out[i, j, k, l] = m @ x[i, j, k, l]
        else:
            for l in range(l0, l1):
                out[i, j, k, l] = boost_vec(x[i, j, k, l], sign * beta[i, j, k, l])

    @wp.kernel(enable_backward=False, module="unique", name=f"_affine4_cpu_{sfx}")
    def _affine4_cpu(x: wp.array4d(dtype=v4), L: wp.array4d(dtype=m44), a: wp.array4d(dtype=v4),
                     row_const: int, flat: int, out: wp.array4d(dtype=v4), chunk: int):
        # _affine4 on the CPU (see _boost_cpu)
        i, j, k, c = wp.tid()
        l0 = c * chunk
        l1 = wp.min(l0 + chunk, out.shape[3])
        if row_const != 0 and l1 - l0 > 1:
            m = L[i, j, k, l0]
            t = a[i, j, k, l0]
            if flat != 0:
                s = wp.uint64(l0) * wp.uint64(wp.static(4 * wp.types.type_size_in_bytes(T)))
                affine_flat(row_addr(x, i, j, k) + s, row_addr(out, i, j, k) + s, wp.int64(l1 - l0), m, t)
            else:
                for l in range(l0, l1):
                    out[i, j, k, l] = m @ x[i, j, k, l] + t
        else:
            for l in range(l0, l1):
                out[i, j, k, l] = L[i, j, k, l] @ x[i, j, k, l] + a[i, j, k, l]

    @wp.kernel(enable_backward=False, name=f"_boost_velocity_{sfx}")
    def _boost_velocity(L: wp.array4d(dtype=m44), out: wp.array4d(dtype=v3)):
        i, j, k, l = wp.tid()
        m = L[i, j, k, l]
        # passive row 0 is [Gamma, -Gamma beta]
        out[i, j, k, l] = v3(-m[0, 1], -m[0, 2], -m[0, 3]) / m[0, 0]

    @wp.kernel(enable_backward=False, name=f"_wigner_{sfx}")
    def _wigner(b1: wp.array4d(dtype=v3), b2: wp.array4d(dtype=v3), rot: wp.array4d(dtype=m44),
                vel: wp.array4d(dtype=v3)):
        i, j, k, l = wp.tid()
        L = boost_mat(b2[i, j, k, l]) @ boost_mat(b1[i, j, k, l])
        # L = R B(u): the boost part comes from row 0, the rotation is L B(u)^-1 = L B(-u)
        u = v3(-L[0, 1], -L[0, 2], -L[0, 3]) / L[0, 0]
        r = L @ eta_transpose_eta(boost_mat(u))
        rot[i, j, k, l] = r
        vel[i, j, k, l] = u

    @wp.kernel(enable_backward=False, name=f"_check_beta_{sfx}")
    def _check_beta(beta: wp.array4d(dtype=v3), counts: wp.array(dtype=wp.int64)):
        i, j, k, l = wp.tid()
        if not valid_beta(beta[i, j, k, l]):
            count_invalid(counts, flat_index(i, j, k, l, beta.shape[1], beta.shape[2], beta.shape[3]))

    @wp.kernel(enable_backward=False, name=f"_check_speed_{sfx}")
    def _check_speed(speed: wp.array4d(dtype=T), counts: wp.array(dtype=wp.int64)):
        i, j, k, l = wp.tid()
        if not (wp.abs(speed[i, j, k, l]) < one):
            count_invalid(counts, flat_index(i, j, k, l, speed.shape[1], speed.shape[2], speed.shape[3]))

    @wp.kernel(enable_backward=False, name=f"_valid_beta_{sfx}")
    def _valid_beta(beta: wp.array4d(dtype=v3), out: wp.array4d(dtype=wp.uint8)):
        i, j, k, l = wp.tid()
        out[i, j, k, l] = wp.uint8(1) if valid_beta(beta[i, j, k, l]) else wp.uint8(0)

    @wp.kernel(enable_backward=False, name=f"_valid_speed_{sfx}")
    def _valid_speed(speed: wp.array4d(dtype=T), out: wp.array4d(dtype=wp.uint8)):
        i, j, k, l = wp.tid()
        out[i, j, k, l] = wp.uint8(1) if wp.abs(speed[i, j, k, l]) < one else wp.uint8(0)

    return SimpleNamespace(
        lorentz_factor=_lorentz_factor, rapidity=_rapidity, boost_matrix=_boost_matrix,
        axis_boost_matrix=_axis_boost_matrix, boost=_boost, boost_strided=_boost_strided, strided_blocks=blocks,
        boost_cpu=_boost_cpu, matmul44=_matmul44,
        lorentz_inverse=_lorentz_inverse, affine4=_affine4, affine4_cpu=_affine4_cpu, boost_velocity=_boost_velocity,
        wigner=_wigner,
        check_beta=_check_beta, check_speed=_check_speed, valid_beta=_valid_beta, valid_speed=_valid_speed,
        # helpers for other kernel modules
        boost_vec=boost_vec, boost_vec_pre=boost_vec_pre, boost_mat=boost_mat, gamma_of_speed=gamma_of_speed,
        gamma_of_beta=gamma_of_beta, speed=speed, valid_beta_func=valid_beta,
    )


#: kernels by Warp scalar type, declared at import (one overload per float dtype)
KERNELS = KernelTable(_build, keys=FLOATS)

__all__ = ["STRIDED_BLOCK", "KERNELS"]
