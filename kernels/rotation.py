"""4D plane rotations (Eq. 27-32), 4D translation (Eq. 19-22) and the DoF-extended four-vector (Eq. 33).

Index order is the library's ``[zeta, x, y, z]``; the planes (``PLANES``, Eq. 27 permuted to that order), their
products and the temporal angles and factor are the device functions of :mod:`.func_geometry`: these kernels call
them, so a user kernel calling them gets the same bits. The zeta-plane rotations are circular, as printed (they keep
the Euclidean norm of R^4, not the Minkowski interval).

The scalar tau_Gamma of Eq. 19-33 is Gamma |beta| = sinh(rapidity) (docs/conventions.md).
"""

from types import SimpleNamespace

import warp as wp

from . import func_geometry as _g
from .common import FLOATS
from .common import KERNELS as _COMMON
from .func_geometry import PLANES
from .lorentz import KERNELS as _LORENTZ
from .lorentz import STRIDED_BLOCK
from .registry import KernelTable


def _build(T):
    v3 = wp.types.vector(3, T)
    v4 = wp.types.vector(4, T)
    m44 = wp.types.matrix((4, 4), T)
    m55 = wp.types.matrix((5, 5), T)
    m33 = wp.types.matrix((3, 3), T)
    zero = T(0.0)
    one = T(1.0)
    nan = T(float("nan"))
    sfx = T.__name__
    valid_beta = _LORENTZ[T].valid_beta_func
    nan_m44 = _COMMON[T].nan_m44
    plane = _g.plane
    spatial3 = _g.spatial3
    temporal3 = _g.temporal3
    tau_of = _g.tau_gamma
    rotation4d = _g.rotation4d
    rotate4d = _g.rotate4d
    temporal_angles = _g.temporal_angles
    temporal_factor = _g.temporal_factor

    @wp.func
    def plane_d(a: int, b: int, s: T, angle: T) -> m44:
        """d/d(angle) of ``plane``: zero outside the rotated block."""
        m = m44()
        c = wp.cos(angle)
        sn = wp.sin(angle)
        m[a, a] = zero - sn
        m[b, b] = zero - sn
        m[a, b] = zero - s * c
        m[b, a] = zero + s * c
        return m

    @wp.kernel(enable_backward=False, name=f"_plane_rotation_{sfx}")
    def _plane_rotation(angle: wp.array4d(dtype=T), a: int, b: int, s: T, out: wp.array4d(dtype=m44)):
        i, j, k, l = wp.tid()
        out[i, j, k, l] = plane(a, b, s, angle[i, j, k, l])

    @wp.kernel(enable_backward=False, name=f"_rotation4d_{sfx}")
    def _rotation4d(psi: wp.array4d(dtype=T), theta: wp.array4d(dtype=T), phi: wp.array4d(dtype=T),
                    psi_t: wp.array4d(dtype=T), theta_t: wp.array4d(dtype=T), phi_t: wp.array4d(dtype=T),
                    out: wp.array4d(dtype=m44)):
        i, j, k, l = wp.tid()
        out[i, j, k, l] = rotation4d(psi[i, j, k, l], theta[i, j, k, l], phi[i, j, k, l], psi_t[i, j, k, l],
                                     theta_t[i, j, k, l], phi_t[i, j, k, l])

    @wp.kernel(enable_backward=False, name=f"_rotate4d_{sfx}")
    def _rotate4d(x: wp.array4d(dtype=v4), psi: wp.array4d(dtype=T), theta: wp.array4d(dtype=T),
                  phi: wp.array4d(dtype=T), psi_t: wp.array4d(dtype=T), theta_t: wp.array4d(dtype=T),
                  phi_t: wp.array4d(dtype=T), out: wp.array4d(dtype=v4), chunk: int):
        i, j, k, c = wp.tid()
        l0 = c * chunk
        for l in range(l0, wp.min(l0 + chunk, out.shape[3])):
            out[i, j, k, l] = rotate4d(x[i, j, k, l], psi[i, j, k, l], theta[i, j, k, l], phi[i, j, k, l],
                                       psi_t[i, j, k, l], theta_t[i, j, k, l], phi_t[i, j, k, l])

    # float64 keeps its 16 matrix entries in 32 registers: 3 blocks (85 registers) instead of 4 (64) avoids spills
    blocks = 3 if T == wp.float64 else 4

    @wp.kernel(enable_backward=False, name=f"_rotate4d_strided_{sfx}", launch_bounds=(STRIDED_BLOCK, blocks))
    def _rotate4d_strided(x: wp.array(dtype=v4), psi: wp.array4d(dtype=T), theta: wp.array4d(dtype=T),
                          phi: wp.array4d(dtype=T), psi_t: wp.array4d(dtype=T), theta_t: wp.array4d(dtype=T),
                          phi_t: wp.array4d(dtype=T), nthreads: int, out: wp.array(dtype=v4)):
        # one angle set, contiguous vectors, a fixed grid of nthreads: thread t takes vectors t, t + nthreads, ...
        # (coalesced), with Eq. 28's matrix formed once per thread in registers: the rotation4d kernel's product,
        # applied as lorentz.transform applies it (m x + 0: the zero translation too, so -0 comes out as +0 there)
        t = wp.tid()
        n = out.shape[0]
        m = rotation4d(psi[0, 0, 0, 0], theta[0, 0, 0, 0], phi[0, 0, 0, 0], psi_t[0, 0, 0, 0], theta_t[0, 0, 0, 0],
                       phi_t[0, 0, 0, 0])
        z = v4(zero, zero, zero, zero)
        i = int(t)
        # two vectors per step, both loads before either store (out may alias x): twice the loads in flight
        while i + nthreads < n:
            p = x[i]
            q = x[i + nthreads]
            out[i] = m @ p + z
            out[i + nthreads] = m @ q + z
            i += 2 * nthreads
        if i < n:
            out[i] = m @ x[i] + z

    @wp.kernel(enable_backward=False, name=f"_temporal_angles_{sfx}")
    def _temporal_angles(psi: wp.array4d(dtype=T), theta: wp.array4d(dtype=T), phi: wp.array4d(dtype=T),
                         beta: wp.array4d(dtype=v3), out: wp.array4d(dtype=v3)):
        i, j, k, l = wp.tid()
        out[i, j, k, l] = temporal_angles(psi[i, j, k, l], theta[i, j, k, l], phi[i, j, k, l], beta[i, j, k, l])

    @wp.kernel(enable_backward=False, name=f"_rotation4d_factored_{sfx}")
    def _rotation4d_factored(psi: wp.array4d(dtype=T), theta: wp.array4d(dtype=T), phi: wp.array4d(dtype=T),
            beta: wp.array4d(dtype=v3), out: wp.array4d(dtype=m44)):
        i, j, k, l = wp.tid()
        b = beta[i, j, k, l]
        if not valid_beta(b):
            out[i, j, k, l] = nan_m44()
            return
        a = v3(psi[i, j, k, l], theta[i, j, k, l], phi[i, j, k, l])
        t = tau_of(b)
        r13 = spatial3(a[0], a[1], a[2])
        # Eq. 29: R_1,4 = R_1,3^2 R_zeta(psi tau, theta tau, phi tau)
        out[i, j, k, l] = r13 @ r13 @ temporal3(a[0] * t, a[1] * t, a[2] * t)

    @wp.kernel(enable_backward=False, name=f"_rotation4d_small_angle_{sfx}")
    def _rotation4d_small_angle(psi: wp.array4d(dtype=T), theta: wp.array4d(dtype=T), phi: wp.array4d(dtype=T),
            beta: wp.array4d(dtype=v3),
                                out: wp.array4d(dtype=m44)):
        i, j, k, l = wp.tid()
        b = beta[i, j, k, l]
        if not valid_beta(b):
            out[i, j, k, l] = nan_m44()
            return
        a = v3(psi[i, j, k, l], theta[i, j, k, l], phi[i, j, k, l])
        t = tau_of(b)
        # Eq. 30-32: R(alpha + alpha tau) ~ R(alpha) + alpha tau dR/dalpha for each temporal rotation
        rz = plane(0, 3, one, a[0]) + (a[0] * t) * plane_d(0, 3, one, a[0])
        ry = plane(0, 2, one, a[1]) + (a[1] * t) * plane_d(0, 2, one, a[1])
        rx = plane(0, 1, -one, a[2]) + (a[2] * t) * plane_d(0, 1, -one, a[2])
        out[i, j, k, l] = spatial3(a[0], a[1], a[2]) @ rz @ ry @ rx

    @wp.kernel(enable_backward=False, name=f"_temporal_factor_{sfx}")
    def _temporal_factor(beta: wp.array4d(dtype=v3), inverse: int, out: wp.array4d(dtype=T)):
        i, j, k, l = wp.tid()
        f = temporal_factor(beta[i, j, k, l])  # Eq. 22: T_1,4 / T_1,3; NaN (either way) for an invalid velocity
        out[i, j, k, l] = one / f if inverse != 0 else f

    @wp.func
    def t_zeta(tr: v3, b: v3) -> T:
        # Eq. 20: T_zeta = tau_Gamma T_1,3
        if valid_beta(b):
            return tau_of(b) * wp.length(tr)
        return nan

    @wp.kernel(enable_backward=False, name=f"_translation4d_{sfx}")
    def _translation4d(trans: wp.array4d(dtype=v3), beta: wp.array4d(dtype=v3), out: wp.array4d(dtype=v4)):
        i, j, k, l = wp.tid()
        tr = trans[i, j, k, l]
        out[i, j, k, l] = v4(t_zeta(tr, beta[i, j, k, l]), tr[0], tr[1], tr[2])

    @wp.kernel(enable_backward=False, name=f"_translation4d_matrix_{sfx}")
    def _translation4d_matrix(trans: wp.array4d(dtype=v3), beta: wp.array4d(dtype=v3), out: wp.array4d(dtype=m33)):
        i, j, k, l = wp.tid()
        tr = trans[i, j, k, l]
        # Eq. 19
        out[i, j, k, l] = m33(one, zero, t_zeta(tr, beta[i, j, k, l]), zero, -one, wp.length(tr), zero, zero, one)

    @wp.kernel(enable_backward=False, name=f"_dof_four_vector_{sfx}")
    def _dof_four_vector(psi: wp.array4d(dtype=T), theta: wp.array4d(dtype=T), phi: wp.array4d(dtype=T),
                         trans: wp.array4d(dtype=v3), beta: wp.array4d(dtype=v3), out: wp.array4d(dtype=m55)):
        i, j, k, l = wp.tid()
        b = beta[i, j, k, l]
        m = m55()
        if not valid_beta(b):
            for ii in range(5):
                for jj in range(5):
                    m[ii, jj] = nan
            out[i, j, k, l] = m
            return
        a = v3(psi[i, j, k, l], theta[i, j, k, l], phi[i, j, k, l])
        tr = trans[i, j, k, l]
        t = tau_of(b)
        r13 = spatial3(a[0], a[1], a[2])
        rot = r13 @ r13 @ temporal3(a[0] * t, a[1] * t, a[2] * t)
        for rr in range(4):
            for cc in range(4):
                m[rr, cc] = rot[rr, cc]
        m[0, 4] = t * wp.length(tr)
        m[1, 4] = tr[0]
        m[2, 4] = tr[1]
        m[3, 4] = tr[2]
        m[4, 4] = one
        out[i, j, k, l] = m

    return SimpleNamespace(
        plane_rotation=_plane_rotation, rotation4d=_rotation4d, rotate4d=_rotate4d, rotate4d_strided=_rotate4d_strided,
        strided_blocks=blocks, temporal_angles=_temporal_angles,
        rotation4d_factored=_rotation4d_factored, rotation4d_small_angle=_rotation4d_small_angle,
        temporal_factor=_temporal_factor, translation4d=_translation4d, translation4d_matrix=_translation4d_matrix,
        dof_four_vector=_dof_four_vector,
    )


#: kernels by Warp scalar type, declared at import (one overload per float dtype)
KERNELS = KernelTable(_build, keys=FLOATS)

__all__ = ["PLANES", "KERNELS"]  # PLANES: func_geometry's table, kept here for relvis_warp.rotation
