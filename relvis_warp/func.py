"""The 4D model's formulas as Warp device functions (``@wp.func``), to call per thread inside your own
``@wp.kernel``: Lorentz factors and boosts, the 4D rotations, the pinhole projection, Eq. 55-56.

These are the functions the batch API (:mod:`relvis_warp.lorentz`, :mod:`relvis_warp.rotation`,
:mod:`relvis_warp.camera`, :mod:`relvis_warp.frames`) launches, so a kernel that calls them gets the batch results
bit for bit (on the same device: a compiler may fuse a multiply-add differently in another kernel, which the tests
check on every device they run on). Each is one Warp function with a float32 and a float64 overload: pass ``wp.vec3f`` /
``wp.vec4f`` / ``wp.mat44f`` or ``wp.vec3d`` / ``wp.vec4d`` / ``wp.mat44d``, all arguments of one dtype; the result
has that dtype.

Conventions (docs/conventions.md): c = 1; velocities beta = v/c as a vec3 (dimensionless); four-vectors
``[zeta, x, y, z]`` as a vec4 with zeta = c t, in metres; metric (+,-,-,-); 4x4 matrices act on four-vectors from
the left. :func:`boost` and :func:`boost_matrix` are the paper's *passive* tau_Gamma (Eq. 8); the ``_active`` forms
are the passive ones by -beta. Nothing raises inside a kernel: an invalid velocity (|beta| >= 1, NaN or inf) gives
NaN results (:func:`valid_beta` tells which), and beta = 0 gives the identity exactly.

* ``valid_beta(beta) -> bool``
* ``lorentz_factor(beta) -> scalar`` (Gamma, Eq. 3), ``rapidity(beta) -> scalar`` (artanh |beta|, Eq. 9-10)
* ``boost(x, beta) -> vec4``, ``boost_active(x, beta) -> vec4``; ``boost_range(x, out, start, count, beta)``: a
  contiguous block of four-vectors by one velocity, the batch API's CPU loop (for CPU kernels)
* ``boost_matrix(beta) -> mat44``, ``boost_matrix_active(beta) -> mat44``
* ``compose(a, b) -> mat44`` (a @ b: b first), ``lorentz_inverse(L) -> mat44`` (eta L^T eta),
  ``boost_velocity(L) -> vec3`` (the velocity of L's boost part)
* ``wigner_rotation(beta1, beta2) -> mat44``: R with boost(beta2) @ boost(beta1) = R @ boost(u)
* ``rotation_xy(angle)``, ``rotation_xz``, ``rotation_yz``, ``rotation_zeta_z``, ``rotation_zeta_y``,
  ``rotation_zeta_x -> mat44``: the six plane rotations of Eq. 27 (radians)
* ``rotation4d(psi, theta, phi, psi_t, theta_t, phi_t) -> mat44``: R_1,4 of Eq. 28;
  ``rotate4d(x, psi, theta, phi, psi_t, theta_t, phi_t) -> vec4``
* ``temporal_angles(psi, theta, phi, beta) -> vec3``, ``temporal_factor(beta) -> scalar`` (tau_Gamma = Gamma |beta|)
* ``intrinsic_matrix(fx, fy, cx, cy, skew) -> mat33`` (pixels), ``project(M, X) -> vec3``: (u, v) in pixels and
  the depth for ``M = K [R | T]`` (mat34) and a point X (vec3, metres); NaN behind the camera
* ``eq55_lambda(sp, sc, scale) -> scalar`` (Eq. 55), ``eq56_value(v, lam) -> uint8`` (Eq. 56 for a byte value v)

Example::

    import warp as wp
    import relvis_warp.func as rf

    @wp.kernel
    def to_moving_frame(x: wp.array(dtype=wp.vec4d), beta: wp.array(dtype=wp.vec3d),
                        gamma: wp.array(dtype=wp.float64), out: wp.array(dtype=wp.vec4d)):
        i = wp.tid()
        gamma[i] = rf.lorentz_factor(beta[i])  # NaN where |beta| >= 1
        out[i] = rf.boost(x[i], beta[i])
"""

from .kernels.func_geometry import (
    eq55_lambda,
    eq56_value,
    intrinsic_matrix,
    project,
    rotate4d,
    rotation4d,
    rotation_xy,
    rotation_xz,
    rotation_yz,
    rotation_zeta_x,
    rotation_zeta_y,
    rotation_zeta_z,
    temporal_angles,
    temporal_factor,
)
from .kernels.func_lorentz import (
    boost,
    boost_active,
    boost_matrix,
    boost_matrix_active,
    boost_velocity,
    compose,
    lorentz_factor,
    lorentz_inverse,
    rapidity,
    valid_beta,
    wigner_rotation,
)
from .kernels.lorentz import boost_range

__all__ = [
    "valid_beta", "lorentz_factor", "rapidity", "boost", "boost_active", "boost_matrix", "boost_matrix_active",
    "boost_range", "compose", "lorentz_inverse", "boost_velocity", "wigner_rotation",
    "rotation_xy", "rotation_xz", "rotation_yz", "rotation_zeta_z", "rotation_zeta_y", "rotation_zeta_x",
    "rotation4d", "rotate4d", "temporal_angles", "temporal_factor", "intrinsic_matrix", "project", "eq55_lambda",
    "eq56_value",
]
