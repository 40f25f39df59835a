"""Lorentz formulas as Warp device functions (``@wp.func``), to call per thread inside your own ``@wp.kernel``.

These are the functions the batch API (:mod:`relvis_warp.lorentz`) launches, so a kernel that calls them gets the
batch results bit for bit. Each is one Warp function with a float32 and a float64 overload: pass ``wp.vec3f`` /
``wp.vec4f`` / ``wp.mat44f`` or ``wp.vec3d`` / ``wp.vec4d`` / ``wp.mat44d``, all arguments of one dtype; the result
has that dtype.

Conventions (docs/conventions.md): c = 1; velocities beta = v/c as a vec3 (dimensionless); four-vectors
``[zeta, x, y, z]`` as a vec4 with zeta = c t, in metres; metric (+,-,-,-); 4x4 matrices act on four-vectors from
the left. :func:`boost` and :func:`boost_matrix` are the paper's *passive* tau_Gamma (Eq. 8); the ``_active`` forms
are the passive ones by -beta. Nothing raises inside a kernel: an invalid velocity (|beta| >= 1, NaN or inf) gives
NaN results (:func:`valid_beta` tells which), and beta = 0 gives the identity exactly.

* ``valid_beta(beta) -> bool``
* ``lorentz_factor(beta) -> scalar`` (Gamma, Eq. 3), ``rapidity(beta) -> scalar`` (artanh |beta|, Eq. 9-10)
* ``boost(x, beta) -> vec4``, ``boost_active(x, beta) -> vec4``
* ``boost_matrix(beta) -> mat44``, ``boost_matrix_active(beta) -> mat44``
* ``compose(a, b) -> mat44`` (a @ b: b first), ``lorentz_inverse(L) -> mat44`` (eta L^T eta),
  ``boost_velocity(L) -> vec3`` (the velocity of L's boost part)
* ``wigner_rotation(beta1, beta2) -> mat44``: R with boost(beta2) @ boost(beta1) = R @ boost(u)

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

__all__ = [
    "valid_beta", "lorentz_factor", "rapidity", "boost", "boost_active", "boost_matrix", "boost_matrix_active",
    "compose", "lorentz_inverse", "boost_velocity", "wigner_rotation",
]
