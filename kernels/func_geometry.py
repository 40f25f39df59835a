"""Geometry ``wp.func`` device functions: 4D plane rotations (Eq. 27-28), the temporal angles and factor (Eq. 22, 28),
the pinhole projection (Eq. 49, 51) and the sensor intensity and map value (Eq. 55-56).

Each public function is one Warp function with a float32 and a float64 overload: call it per thread inside your own
``@wp.kernel`` with arguments of one float dtype (``wp.float32``, ``wp.vec4f``, ``wp.mat34f``... or their float64
forms) and the result has that dtype. The batch kernels of :mod:`.rotation`, :mod:`.camera` and :mod:`.sensor_map`
call these same functions, so every formula has one definition and a user kernel gets the batch results bit for bit.

Layout (docs/conventions.md): four-vectors ``[zeta, x, y, z]``; angles in radians; velocities beta = v/c as a vec3;
4x4 matrices act from the left. Eq. 27 prints its matrices in ``(x, y, z, zeta)`` order: each plane below is Eq. 27
after that permutation. A plane ``(a, b, s)`` rotates components a and b: ``M[a,a] = M[b,b] = cos``,
``M[a,b] = -s sin``, ``M[b,a] = s sin``, with the sign ``s`` read off Eq. 27 as printed. The zeta-plane rotations are
circular, as printed (they keep the Euclidean norm of R^4, not the Minkowski interval). Nothing raises inside a
kernel: invalid input gives NaN (each docstring says which).

How the overloads are made: ``_define(T)`` defines every function for one dtype; it runs once per float dtype at
import and the second dtype's definitions are added as overloads of the first's (``Function.add_overload``): Warp
merges same-named ``@wp.func`` definitions of one scope only, and the two calls of a factory are two scopes. The
module-level names are the merged Functions; Warp picks the overload from the argument types at each call site.
"""

import warp as wp

from .common import FLOATS
from .common import KERNELS as _COMMON
from .lorentz import KERNELS as _LORENTZ
from .registry import merge_overloads

#: (a, b, sign) per plane, in Eq. 27's order of appearance; names are the rotation planes
PLANES = {
    "xy": (1, 2, 1),  # R_x,y = R_z(psi)
    "xz": (1, 3, -1),  # R_x,z = R_y(theta)
    "yz": (2, 3, 1),  # R_y,z = R_x(phi)
    "zeta_z": (0, 3, 1),  # R_zeta,z = R_z(psi_tau)
    "zeta_y": (0, 2, 1),  # R_zeta,y = R_y(theta_tau)
    "zeta_x": (0, 1, -1),  # R_zeta,x = R_x(phi_tau)
}

#: the public device functions
PUBLIC = (
    "rotation_xy", "rotation_xz", "rotation_yz", "rotation_zeta_z", "rotation_zeta_y", "rotation_zeta_x",
    "rotation4d", "rotate4d", "temporal_angles", "temporal_factor", "intrinsic_matrix", "project", "eq55_lambda",
    "eq56_value",
)
#: pieces the kernel modules share (runtime-plane forms, products, the policy-free formulas)
HELPERS = ("plane", "rot_vec", "spatial3", "temporal3", "tau_gamma", "positive", "finish_pixel", "eq55_formula")


def _define(T, f64):
    v3 = wp.types.vector(3, T)
    v4 = wp.types.vector(4, T)
    m33 = wp.types.matrix((3, 3), T)
    m34 = wp.types.matrix((3, 4), T)
    m44 = wp.types.matrix((4, 4), T)
    zero = T(0.0)
    one = T(1.0)
    nan = T(float("nan"))
    lz = _LORENTZ[T]
    valid_beta = lz.valid_beta_func
    gamma_of_speed = lz.gamma_of_speed
    nan_m33 = _COMMON[T].nan_m33
    xy_a, xy_b, xy_s = PLANES["xy"][0], PLANES["xy"][1], T(PLANES["xy"][2])
    xz_a, xz_b, xz_s = PLANES["xz"][0], PLANES["xz"][1], T(PLANES["xz"][2])
    yz_a, yz_b, yz_s = PLANES["yz"][0], PLANES["yz"][1], T(PLANES["yz"][2])
    zz_a, zz_b, zz_s = PLANES["zeta_z"][0], PLANES["zeta_z"][1], T(PLANES["zeta_z"][2])
    zy_a, zy_b, zy_s = PLANES["zeta_y"][0], PLANES["zeta_y"][1], T(PLANES["zeta_y"][2])
    zx_a, zx_b, zx_s = PLANES["zeta_x"][0], PLANES["zeta_x"][1], T(PLANES["zeta_x"][2])

    # -- 4D plane rotations (Eq. 27-28) ------------------------------------------------------------------------------

    @wp.func
    def plane(a: int, b: int, s: T, angle: T) -> m44:
        """The rotation of plane (a, b) with sign s (a row of PLANES) by ``angle`` radians."""
        m = wp.identity(n=4, dtype=T)
        c = wp.cos(angle)
        sn = wp.sin(angle)
        m[a, a] = c
        m[b, b] = c
        m[a, b] = zero - s * sn
        m[b, a] = s * sn
        return m

    @wp.func
    def pick(i: int, a: int, b: int, ya: T, yb: T, xi: T) -> T:
        """Component i of a plane rotation's result: the rotated a or b component, else x's own."""
        if i == a:
            return ya
        if i == b:
            return yb
        return xi

    @wp.func
    def rot_vec(a: int, b: int, s: T, angle: T, x: v4) -> v4:
        """``plane(a, b, s, angle) @ x`` without forming the matrix."""
        c = wp.cos(angle)
        sn = wp.sin(angle)
        xa = x[a]
        xb = x[b]
        ya = c * xa - s * sn * xb
        yb = s * sn * xa + c * xb
        # a new vector, not y = x; y[a] = ...: Warp's adjoint of a component store at a run-time index is wrong
        return v4(pick(0, a, b, ya, yb, x[0]), pick(1, a, b, ya, yb, x[1]), pick(2, a, b, ya, yb, x[2]),
                  pick(3, a, b, ya, yb, x[3]))

    @wp.func
    def rotation_xy(angle: T) -> m44:
        """R_x,y = R_z(psi) of Eq. 27: the rotation of the x-y plane.

        Args:
            angle: psi in radians, a float32 or float64 scalar.

        Returns:
            mat44 of angle's dtype on ``[zeta, x, y, z]``, orthogonal with det +1 (dimensionless).

        Raises:
            Nothing: a non-finite angle gives NaN in the rotated block.
        """
        return plane(xy_a, xy_b, xy_s, angle)

    @wp.func
    def rotation_xz(angle: T) -> m44:
        """R_x,z = R_y(theta) of Eq. 27: the rotation of the x-z plane (the sign as Eq. 27 prints it).

        Args:
            angle: theta in radians, a float32 or float64 scalar.

        Returns:
            mat44 of angle's dtype on ``[zeta, x, y, z]``, orthogonal with det +1 (dimensionless).

        Raises:
            Nothing: a non-finite angle gives NaN in the rotated block.
        """
        return plane(xz_a, xz_b, xz_s, angle)

    @wp.func
    def rotation_yz(angle: T) -> m44:
        """R_y,z = R_x(phi) of Eq. 27: the rotation of the y-z plane.

        Args:
            angle: phi in radians, a float32 or float64 scalar.

        Returns:
            mat44 of angle's dtype on ``[zeta, x, y, z]``, orthogonal with det +1 (dimensionless).

        Raises:
            Nothing: a non-finite angle gives NaN in the rotated block.
        """
        return plane(yz_a, yz_b, yz_s, angle)

    @wp.func
    def rotation_zeta_z(angle: T) -> m44:
        """R_zeta,z = R_z(psi_tau) of Eq. 27: the circular rotation of the zeta-z plane.

        Args:
            angle: psi_tau in radians, a float32 or float64 scalar.

        Returns:
            mat44 of angle's dtype on ``[zeta, x, y, z]``, orthogonal with det +1 (dimensionless).

        Raises:
            Nothing: a non-finite angle gives NaN in the rotated block.
        """
        return plane(zz_a, zz_b, zz_s, angle)

    @wp.func
    def rotation_zeta_y(angle: T) -> m44:
        """R_zeta,y = R_y(theta_tau) of Eq. 27: the circular rotation of the zeta-y plane.

        Args:
            angle: theta_tau in radians, a float32 or float64 scalar.

        Returns:
            mat44 of angle's dtype on ``[zeta, x, y, z]``, orthogonal with det +1 (dimensionless).

        Raises:
            Nothing: a non-finite angle gives NaN in the rotated block.
        """
        return plane(zy_a, zy_b, zy_s, angle)

    @wp.func
    def rotation_zeta_x(angle: T) -> m44:
        """R_zeta,x = R_x(phi_tau) of Eq. 27: the circular rotation of the zeta-x plane.

        Args:
            angle: phi_tau in radians, a float32 or float64 scalar.

        Returns:
            mat44 of angle's dtype on ``[zeta, x, y, z]``, orthogonal with det +1 (dimensionless).

        Raises:
            Nothing: a non-finite angle gives NaN in the rotated block.
        """
        return plane(zx_a, zx_b, zx_s, angle)

    @wp.func
    def spatial3(psi: T, theta: T, phi: T) -> m44:
        """R_1,3 = R_z(psi) R_y(theta) R_x(phi), the spatial planes."""
        return rotation_xy(psi) @ rotation_xz(theta) @ rotation_yz(phi)

    @wp.func
    def temporal3(psi_t: T, theta_t: T, phi_t: T) -> m44:
        """R_zeta = R_z(psi_tau) R_y(theta_tau) R_x(phi_tau), the zeta planes."""
        return rotation_zeta_z(psi_t) @ rotation_zeta_y(theta_t) @ rotation_zeta_x(phi_t)

    @wp.func
    def rotation4d(psi: T, theta: T, phi: T, psi_t: T, theta_t: T, phi_t: T) -> m44:
        """R_1,4 of Eq. 28: R_z(psi) R_y(theta) R_x(phi) R_z(psi_tau) R_y(theta_tau) R_x(phi_tau).

        This is the R_1,4 of docs/equations.md; the batch ``relvis_warp.rotation.rotation4d`` forms the same
        product, grouped as (spatial three) @ (zeta three). Use :func:`temporal_angles` for psi_tau = psi (1 + tau).

        Args:
            psi, theta, phi: the spatial angles in radians; psi_t, theta_t, phi_t: the zeta-plane angles in radians;
                all float32 or all float64 scalars.

        Returns:
            mat44 of the angles' dtype on ``[zeta, x, y, z]``, orthogonal with det +1 (dimensionless).

        Raises:
            Nothing: a non-finite angle gives NaN entries.
        """
        return spatial3(psi, theta, phi) @ temporal3(psi_t, theta_t, phi_t)

    @wp.func
    def rotate4d(x: v4, psi: T, theta: T, phi: T, psi_t: T, theta_t: T, phi_t: T) -> v4:
        """``rotation4d(psi, ..., phi_t) @ x`` without forming the matrix (the six plane rotations in registers).

        The batch ``relvis_warp.rotation.rotate4d`` with per-vector angles gives the same bits; with one angle set
        for the whole batch it applies the matrix instead, equal to within rounding.

        Args:
            x: a four-vector ``[zeta, x, y, z]``, vec4 (any unit: metres for positions).
            psi, theta, phi, psi_t, theta_t, phi_t: the angles of :func:`rotation4d` in radians; scalars of x's dtype.

        Returns:
            vec4 of x's dtype and unit.

        Raises:
            Nothing: non-finite input gives NaN components.
        """
        # Eq. 28 applied right to left: the zeta planes first, then R_x(phi), R_y(theta), R_z(psi)
        v = rot_vec(zx_a, zx_b, zx_s, phi_t, x)
        v = rot_vec(zy_a, zy_b, zy_s, theta_t, v)
        v = rot_vec(zz_a, zz_b, zz_s, psi_t, v)
        v = rot_vec(yz_a, yz_b, yz_s, phi, v)
        v = rot_vec(xz_a, xz_b, xz_s, theta, v)
        return rot_vec(xy_a, xy_b, xy_s, psi, v)

    # -- the temporal scalar tau_Gamma (Eq. 19-33) -----------------------------------------------------------------

    @wp.func
    def tau_gamma(b: v3) -> T:
        """tau_Gamma = Gamma |beta| = sinh(rapidity) (docs/conventions.md); meaningful where valid_beta(b)."""
        bm = wp.sqrt(wp.dot(b, b))
        return gamma_of_speed(bm) * bm

    @wp.func
    def temporal_angles(psi: T, theta: T, phi: T, beta: v3) -> v3:
        """The time-dependent angles psi_tau = psi (1 + tau_Gamma), likewise theta, phi (Fig. 8, Eq. 28).

        Args:
            psi, theta, phi: radians; beta: the velocity v/c, a vec3 (dimensionless); all of one float dtype.

        Returns:
            vec3 ``[psi_tau, theta_tau, phi_tau]`` in radians, of beta's dtype.

        Raises:
            Nothing: an invalid velocity (|beta| >= 1 or not finite) gives NaN angles.
        """
        if valid_beta(beta):
            return v3(psi, theta, phi) * (one + tau_gamma(beta))
        return v3(nan, nan, nan)

    @wp.func
    def temporal_factor(beta: v3) -> T:
        """The temporal factor of Eq. 22: T_1,4 / T_1,3 = sqrt(1 + tau_Gamma^2) (= Gamma).

        Args:
            beta: the velocity v/c, a vec3 (float32 or float64).

        Returns:
            a scalar of beta's dtype (dimensionless); its reciprocal is the R^4 -> R^3 factor.

        Raises:
            Nothing: an invalid velocity (|beta| >= 1 or not finite) gives NaN.
        """
        if valid_beta(beta):
            t = tau_gamma(beta)
            return wp.sqrt(one + t * t)
        return nan

    # -- pinhole camera (Eq. 49, 51) -------------------------------------------------------------------------------

    @wp.func
    def positive(x: T) -> wp.bool:
        """x > 0 and finite."""
        # NaN fails the comparison; inf is excluded explicitly
        return x > zero and wp.isfinite(x)

    @wp.func
    def intrinsic_matrix(fx: T, fy: T, cx: T, cy: T, skew: T) -> m33:
        """The intrinsic matrix K of Eq. 49: ``[[fx, skew, cx], [0, fy, cy], [0, 0, 1]]``.

        Args:
            fx, fy: focal lengths in pixels (> 0); cx, cy: the optical centre (u0, v0) in pixels; skew: gamma
                (0 for rectangular pixels); all float32 or all float64 scalars.

        Returns:
            mat33 of the arguments' dtype, in pixels (last row ``[0, 0, 1]``).

        Raises:
            Nothing: fx or fy not > 0, or any argument not finite, gives an all-NaN matrix.
        """
        if not (positive(fx) and positive(fy) and wp.isfinite(cx) and wp.isfinite(cy) and wp.isfinite(skew)):
            return nan_m33()
        return m33(fx, skew, cx, zero, fy, cy, zero, zero, one)

    @wp.func
    def finish_pixel(h: v3, w: T) -> v3:
        """(u, v, ok) from a homogeneous image point h of a point with homogeneous weight w.

        In front of the camera: h[2] > 0 for w >= 0 (X and -X are the same homogeneous point, so a negative
        weight flips the sign); w = 0 is a direction, projected to its vanishing point when it points forward.
        """
        d = h[2]
        if w < zero:
            d = -d
        if d > zero:
            u = h[0] / h[2]
            v = h[1] / h[2]
            if wp.isfinite(u) and wp.isfinite(v):
                return v3(u, v, one)
        return v3(nan, nan, zero)

    @wp.func
    def project(M: m34, X: v3) -> v3:
        """The pinhole projection of a 3D point: ``h = M [X, 1]``, ``(u, v) = (h[0] / h[2], h[1] / h[2])``.

        The same rule as ``relvis_warp.camera.project_points`` for a (3, 4) M (Eq. 51, ``projection``).

        Args:
            M: the projection matrix K [R | T], mat34 (pixels per metre, pixels); X: the point in metres, vec3 of
                M's dtype.

        Returns:
            vec3 ``(u, v, depth)`` of M's dtype: the pixel (u, v) and depth h[2] (metres for an M whose K has last
            row ``[0, 0, 1]``).

        Raises:
            Nothing: depth <= 0 (behind the camera or on its focal plane), or a pixel that is not finite, gives
            ``(NaN, NaN, NaN)``.
        """
        h = M @ v4(X[0], X[1], X[2], one)
        r = finish_pixel(h, one)
        if r[2] > zero:
            return v3(r[0], r[1], h[2])
        return v3(nan, nan, nan)

    # -- sensor intensity and map (Eq. 55-56) ----------------------------------------------------------------------

    @wp.func
    def eq55_formula(sp: T, sc: T, scale: T, den: T) -> T:
        """Eq. 55 with den = sp + sc formed by the caller (which applies its own zero and finite policies)."""
        return scale * (one - (sp - sc) / den)

    @wp.func
    def eq55_lambda(sp: T, sc: T, scale: T) -> T:
        """The sensor intensity of Eq. 55 for one axis: ``scale (1 - (sp - sc) / (sp + sc))``.

        The batch ``relvis_warp.frames.sensor_intensity`` adds the zero-denominator and out-of-range policies; this
        is the plain formula.

        Args:
            sp, sc: the previous and current sample s[n-1], s[n] (the sensor's unit); scale: 128 / delta (the
                paper's delta_max / 2); all float32 or all float64 scalars.

        Returns:
            lambda, a scalar of the arguments' dtype (in [0, 255] for samples within the sensor's range).

        Raises:
            Nothing: sp + sc = 0, or a non-finite argument, gives NaN.
        """
        if not (wp.isfinite(sp) and wp.isfinite(sc) and wp.isfinite(scale)):
            return nan
        den = sp + sc
        if den == zero:
            return nan
        return eq55_formula(sp, sc, scale, den)

    if T is wp.float64:
        @wp.func
        def eq56_value(v: int, lam: T) -> wp.uint8:
            """The sensor map value of Eq. 56 for one byte value: ``round(255 Lambda_t)``, half up.

            With i = v / 255, l = lam / 255, I_s = (i + l) / 2: Lambda_t = (I_s + l) / (1 + I_s l). The arithmetic
            is float64 in both overloads (float32 lambda is widened exactly), so the rounding is exact for an integer
            lambda on every device.

            Args:
                v: the byte value (0..255), int; lam: lambda of Eq. 55, a float32 or float64 scalar.

            Returns:
                uint8 in [0, 255] (the same table as ``relvis_warp.frames.sensor_lut(lam, out_of_range=None)``).

            Raises:
                Nothing: a non-finite lambda gives 0.
            """
            if not wp.isfinite(lam):
                return wp.uint8(0)
            # 255 t with i = v / 255, l = lam / 255, i_s = (i + l) / 2, t = (i_s + l) / (1 + i_s l), cleared of
            # fractions: 255 t = 65025 (v + 3 lam) / (130050 + (v + lam) lam). For an integer lambda both are exact
            # integers in float64, so the half-up rounding below is exact: a tie (e.g. v = 215, lam = 108 gives
            # 212.5) rounds the same on every device, whatever FMA contraction the compiler does
            num = wp.float64(65025.0) * (wp.float64(v) + wp.float64(3.0) * lam)
            den = wp.float64(130050.0) + (wp.float64(v) + lam) * lam
            q = wp.floor(num / den)
            r = num - q * den
            # r < 0: the division rounded up onto the integer q, whose fraction below it rounds up to q anyway
            if wp.float64(2.0) * r >= den:
                q = q + wp.float64(1.0)
            return wp.uint8(wp.clamp(q, wp.float64(0.0), wp.float64(255.0)))
    else:
        eq56_f64 = f64["eq56_value"]

        @wp.func
        def eq56_value(v: int, lam: T) -> wp.uint8:
            """Eq. 56 of a float32 lambda: the float64 overload of the widened (exact) lambda."""
            return eq56_f64(v, wp.float64(lam))

    return {name: f for name, f in locals().items() if name in PUBLIC or name in HELPERS}


# one Function per name, an overload per float dtype; float64 first: the float32 eq56_value calls the float64 one
_F64 = _define(wp.float64, None)
_FUNCS = merge_overloads(_F64, *(_define(T, _F64) for T in FLOATS if T is not wp.float64))
plane = _FUNCS["plane"]
rot_vec = _FUNCS["rot_vec"]
spatial3 = _FUNCS["spatial3"]
temporal3 = _FUNCS["temporal3"]
tau_gamma = _FUNCS["tau_gamma"]
positive = _FUNCS["positive"]
finish_pixel = _FUNCS["finish_pixel"]
eq55_formula = _FUNCS["eq55_formula"]
rotation_xy = _FUNCS["rotation_xy"]
rotation_xz = _FUNCS["rotation_xz"]
rotation_yz = _FUNCS["rotation_yz"]
rotation_zeta_z = _FUNCS["rotation_zeta_z"]
rotation_zeta_y = _FUNCS["rotation_zeta_y"]
rotation_zeta_x = _FUNCS["rotation_zeta_x"]
rotation4d = _FUNCS["rotation4d"]
rotate4d = _FUNCS["rotate4d"]
temporal_angles = _FUNCS["temporal_angles"]
temporal_factor = _FUNCS["temporal_factor"]
intrinsic_matrix = _FUNCS["intrinsic_matrix"]
project = _FUNCS["project"]
eq55_lambda = _FUNCS["eq55_lambda"]
eq56_value = _FUNCS["eq56_value"]

__all__ = list(PUBLIC)
