"""Lorentz factors and boosts (Eq. 3-10) as Warp kernels, float32 and float64.

Layout (docs/conventions.md): four-vectors ``[zeta, x, y, z]``, metric (+,-,-,-), c = 1.
``boost_matrix`` is the paper's passive tau_Gamma (Eq. 8); ``sign = -1`` gives the active boost.
The per-element formulas are the device functions of :mod:`.func_lorentz` (public as ``relvis_warp.func``): these
kernels call them, so a user kernel calling ``relvis_warp.func`` gets the same bits. Every kernel runs over a 4-D
batch launch (see ``relvis_warp._arrays``); invalid velocities (|beta| >= 1 or not finite) give NaN outputs instead
of raising, so the kernels are graph-safe.
"""


from types import SimpleNamespace

import warp as wp

from . import func_lorentz as _f
from .common import FLOATS, count_invalid, flat_index
from .common import KERNELS as _COMMON
from .registry import KernelTable, merge_overloads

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
    nan = T(float("nan"))
    sfx = T.__name__
    nan_m44 = _COMMON[T].nan_m44

    @wp.kernel(enable_backward=False, name=f"_lorentz_factor_{sfx}")
    def _lorentz_factor(beta: wp.array4d(dtype=v3), out: wp.array4d(dtype=T)):
        i, j, k, l = wp.tid()
        out[i, j, k, l] = _f.lorentz_factor(beta[i, j, k, l])

    @wp.kernel(enable_backward=False, name=f"_rapidity_{sfx}")
    def _rapidity(beta: wp.array4d(dtype=v3), out: wp.array4d(dtype=T)):
        i, j, k, l = wp.tid()
        out[i, j, k, l] = _f.rapidity(beta[i, j, k, l])

    @wp.kernel(enable_backward=False, name=f"_boost_matrix_{sfx}")
    def _boost_matrix(beta: wp.array4d(dtype=v3), sign: T, out: wp.array4d(dtype=m44)):
        i, j, k, l = wp.tid()
        out[i, j, k, l] = _f.boost_matrix(sign * beta[i, j, k, l])

    @wp.kernel(enable_backward=False, name=f"_axis_boost_matrix_{sfx}")
    def _axis_boost_matrix(speed: wp.array4d(dtype=T), axis: int, sign: T, out: wp.array4d(dtype=m44)):
        i, j, k, l = wp.tid()
        b = sign * speed[i, j, k, l]
        m = wp.identity(n=4, dtype=T)
        if not (wp.abs(b) < one):
            m = nan_m44()
        else:
            g = _f.gamma_of_speed(wp.abs(b))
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
            m = _f.boost_matrix(sign * beta[i, j, k, l0])
            for l in range(l0, l1):
                out[i, j, k, l] = m @ x[i, j, k, l]
        else:
            for l in range(l0, l1):
                out[i, j, k, l] = _f.boost(x[i, j, k, l], sign * beta[i, j, k, l])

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
        ok = _f.valid_beta(b)
        g = _f.gamma_of_beta(b)
        c = g * g / (one + g)
        nanv = v4(nan, nan, nan, nan)
        i = int(t)
        # two vectors per step, both loads before either store (out may alias x): twice the loads in flight
        while i + nthreads < n:
            p = x[i]
            q = x[i + nthreads]
            if ok:
                out[i] = _f.boost_vec_pre(p, b, g, c)
                out[i + nthreads] = _f.boost_vec_pre(q, b, g, c)
            else:
                out[i] = nanv
                out[i + nthreads] = nanv
            i += 2 * nthreads
        if i < n:
            if ok:
                out[i] = _f.boost_vec_pre(x[i], b, g, c)
            else:
                out[i] = nanv

    @wp.kernel(enable_backward=False, name=f"_matmul44_{sfx}")
    def _matmul44(a: wp.array4d(dtype=m44), b: wp.array4d(dtype=m44), out: wp.array4d(dtype=m44)):
        i, j, k, l = wp.tid()
        out[i, j, k, l] = _f.compose(a[i, j, k, l], b[i, j, k, l])

    @wp.kernel(enable_backward=False, name=f"_lorentz_inverse_{sfx}")
    def _lorentz_inverse(a: wp.array4d(dtype=m44), out: wp.array4d(dtype=m44)):
        i, j, k, l = wp.tid()
        out[i, j, k, l] = _f.lorentz_inverse(a[i, j, k, l])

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

    @wp.func_native("return (wp::uint64)a.data;")
    def data_addr(a: wp.array(dtype=v4)) -> wp.uint64:
        """Address of element 0 of a 1-D array of four-vectors."""
        ...

    @wp.func
    def boost_range(x: wp.array(dtype=v4), out: wp.array(dtype=v4), start: int, count: int, beta: v3):
        """Boost ``count`` contiguous four-vectors from index ``start`` by one velocity: ``out[i] = boost(x[i],
        beta)`` for ``start <= i < start + count`` (clipped to the arrays), the batch API's CPU inner loop.

        The matrix is formed once and the vectors stream through raw pointers in a loop the CPU compiler
        vectorises: on the CPU, where a Warp launch runs its threads one after another, a user kernel with one thread
        per block of vectors calling this runs as fast as ``relvis_warp.boost``; on CUDA call :func:`boost` once per
        thread instead (a loop in one thread is not coalesced). The values equal the batch API's on the CPU bit for
        bit (the same matrix product).

        Args:
            x: contiguous four-vectors ``[zeta, x, y, z]``, a 1-D array of vec4 (float32 or float64, metres).
            out: contiguous 1-D array of x's dtype; may be ``x`` (each vector is read before it is written).
            start: the first index.
            count: how many vectors.
            beta: the velocity v/c, a vec3 of x's dtype.

        Returns:
            Nothing: ``out`` holds the result.

        Raises:
            Nothing: an invalid velocity gives NaN four-vectors; the arrays must be contiguous (not checked).
        """
        n = wp.min(count, wp.min(x.shape[0], out.shape[0]) - start)
        if start >= 0 and n > 0:
            s = wp.uint64(start) * wp.uint64(wp.static(4 * wp.types.type_size_in_bytes(T)))
            linear_flat(data_addr(x) + s, data_addr(out) + s, wp.int64(n), _f.boost_matrix(beta), zero4)
    zero4 = v4(zero, zero, zero, zero)

    @wp.kernel(enable_backward=False, module="unique", name=f"_boost_cpu_{sfx}")
    def _boost_cpu(x: wp.array4d(dtype=v4), beta: wp.array4d(dtype=v3), sign: T, beta_row_const: int,
                   flat: int, out: wp.array4d(dtype=v4), chunk: int):
        # _boost on the CPU: one thread a row (chunk = the row); flat != 0: x's and out's rows are contiguous
        i, j, k, c = wp.tid()
        l0 = c * chunk
        l1 = wp.min(l0 + chunk, out.shape[3])
        if beta_row_const != 0 and l1 - l0 > 1:
            m = _f.boost_matrix(sign * beta[i, j, k, l0])
            if flat != 0:
                s = wp.uint64(l0) * wp.uint64(wp.static(4 * wp.types.type_size_in_bytes(T)))
                linear_flat(row_addr(x, i, j, k) + s, row_addr(out, i, j, k) + s, wp.int64(l1 - l0), m, zero4)
            else:
                for l in range(l0, l1):
                    out[i, j, k, l] = m @ x[i, j, k, l]
        else:
            for l in range(l0, l1):
                out[i, j, k, l] = _f.boost(x[i, j, k, l], sign * beta[i, j, k, l])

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
        out[i, j, k, l] = _f.boost_velocity(L[i, j, k, l])

    @wp.kernel(enable_backward=False, name=f"_wigner_{sfx}")
    def _wigner(b1: wp.array4d(dtype=v3), b2: wp.array4d(dtype=v3), rot: wp.array4d(dtype=m44),
                vel: wp.array4d(dtype=v3)):
        i, j, k, l = wp.tid()
        # _f.wigner_rotation, keeping the composed velocity u it passes through
        L = _f.compose(_f.boost_matrix(b2[i, j, k, l]), _f.boost_matrix(b1[i, j, k, l]))
        u = _f.boost_velocity(L)
        rot[i, j, k, l] = _f.rotation_part(L, u)
        vel[i, j, k, l] = u

    @wp.kernel(enable_backward=False, name=f"_check_beta_{sfx}")
    def _check_beta(beta: wp.array4d(dtype=v3), counts: wp.array(dtype=wp.int64)):
        i, j, k, l = wp.tid()
        if not _f.valid_beta(beta[i, j, k, l]):
            count_invalid(counts, flat_index(i, j, k, l, beta.shape[1], beta.shape[2], beta.shape[3]))

    @wp.kernel(enable_backward=False, name=f"_check_speed_{sfx}")
    def _check_speed(speed: wp.array4d(dtype=T), counts: wp.array(dtype=wp.int64)):
        i, j, k, l = wp.tid()
        if not (wp.abs(speed[i, j, k, l]) < one):
            count_invalid(counts, flat_index(i, j, k, l, speed.shape[1], speed.shape[2], speed.shape[3]))

    @wp.kernel(enable_backward=False, name=f"_valid_beta_{sfx}")
    def _valid_beta(beta: wp.array4d(dtype=v3), out: wp.array4d(dtype=wp.uint8)):
        i, j, k, l = wp.tid()
        out[i, j, k, l] = wp.uint8(1) if _f.valid_beta(beta[i, j, k, l]) else wp.uint8(0)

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
        # helpers for other kernel modules: the device functions of func_lorentz (one Function, both dtypes)
        boost_vec=_f.boost, boost_vec_pre=_f.boost_vec_pre, boost_mat=_f.boost_matrix, gamma_of_speed=_f.gamma_of_speed,
        gamma_of_beta=_f.gamma_of_beta, speed=_f.speed, valid_beta_func=_f.valid_beta,
        boost_range=boost_range,
    )


#: kernels by Warp scalar type, declared at import (one overload per float dtype)
KERNELS = KernelTable(_build, keys=FLOATS)

#: the public device function (re-exported by relvis_warp.func): one Function, an overload per float dtype
boost_range = merge_overloads(*({"f": KERNELS[T].boost_range} for T in FLOATS))["f"]

__all__ = ["STRIDED_BLOCK", "KERNELS", "boost_range"]
