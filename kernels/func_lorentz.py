"""Lorentz ``wp.func`` device functions (Eq. 3-10), one Warp function with a float32 and a float64 overload each.

The public face is :mod:`relvis_warp.func` (users call these inside their own kernels); the Lorentz kernels of
:mod:`.lorentz` call the same functions, so every formula has one definition. Layout (docs/conventions.md):
four-vectors ``[zeta, x, y, z]``, metric (+,-,-,-), c = 1; passive boosts are the paper's tau_Gamma (Eq. 8), the
active boost is the passive one by -beta; an invalid velocity (|beta| >= 1 or not finite) gives NaN.

How the overloads are made: ``_define(T)`` defines every function for one dtype; it runs once per float dtype at
import and the float64 definitions are added as overloads of the float32 ones (``Function.add_overload``). Warp
1.20.1 only merges same-named ``@wp.func`` definitions of one *scope* by itself; the two calls of a factory are two
scopes, which would give two separate Functions. The module-level names below are the merged Functions: Warp picks
the overload from the argument types at each call site.
"""

import warp as wp

from .common import FLOATS
from .common import KERNELS as _COMMON
from .registry import merge_overloads

#: the public device functions (re-exported by relvis_warp.func)
PUBLIC = (
    "valid_beta", "lorentz_factor", "rapidity", "boost", "boost_active", "boost_matrix", "boost_matrix_active",
    "compose", "lorentz_inverse", "boost_velocity", "wigner_rotation",
)
#: helpers the kernel modules share (the pieces the public functions are made of)
HELPERS = ("speed", "gamma_of_speed", "complement_sq", "gamma_of_beta", "log1p", "boost_vec_pre", "rotation_part")


def _define(T):
    v3 = wp.types.vector(3, T)
    v4 = wp.types.vector(4, T)
    m44 = wp.types.matrix((4, 4), T)
    zero = T(0.0)
    one = T(1.0)
    half = T(0.5)
    nan = T(float("nan"))
    nan_m44 = _COMMON[T].nan_m44

    # below this |b|^2 the squares of the components near or under the smallest normal number lose digits
    # (|b| < ~1e-19 in float32, ~1e-154 in float64 underflows to 0): speed() then scales first, as a hypot does
    tiny_sq = T(2.0**-100) if T is wp.float32 else T(2.0**-900)

    @wp.func
    def speed(b: v3) -> T:
        """|b| without underflow: sqrt(b.b), or m sqrt((b/m).(b/m)) with m = max |b_i| where b.b is tiny.

        Args:
            b: a vec3 (float32 or float64).

        Returns:
            its length, a scalar of b's dtype.
        """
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
        """Gamma of a speed |b| < 1 (cosh of the rapidity); meaningful only there.

        Args:
            bm: the speed |beta| (dimensionless), a float32 or float64 scalar.

        Returns:
            Gamma, a scalar of bm's dtype.
        """
        # (1 - |b|)(1 + |b|) keeps the digits that 1 - |b|^2 loses near |b| = 1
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
    def valid_beta(beta: v3) -> wp.bool:
        """Whether a velocity is valid: |beta| < 1 and finite.

        Args:
            beta: the velocity v/c, a vec3 (float32 or float64).

        Returns:
            bool; judged on the same 1 - |beta|^2 that Gamma is formed from, so a valid velocity has a finite Gamma.

        Raises:
            Nothing: NaN and inf components give False.
        """
        # NaN and inf fail the comparison
        return complement_sq(beta) > zero

    @wp.func
    def gamma_of_beta(b: v3) -> T:
        """Gamma of a velocity (cosh of the rapidity); meaningful where valid_beta(b)."""
        return one / wp.sqrt(complement_sq(b))

    @wp.func
    def log1p(x: T) -> T:
        """log(1 + x), accurate for small x."""
        # Goldberg's trick: log(u) * x / (u - 1) cancels the rounding of u = 1 + x (Warp has no log1p)
        u = one + x
        if u == one:
            return x
        return wp.log(u) * x / (u - one)

    @wp.func
    def lorentz_factor(beta: v3) -> T:
        """Lorentz factor Gamma = 1 / sqrt(1 - |beta|^2) (Eq. 3).

        Args:
            beta: the velocity v/c, a vec3 (float32 or float64).

        Returns:
            Gamma >= 1 (dimensionless), a scalar of beta's dtype; NaN for an invalid velocity. For float32,
            1 - |beta|^2 is formed in float64, so Gamma keeps float32 precision up to |beta| = 1 - 1e-6.

        Raises:
            Nothing: an invalid velocity gives NaN.
        """
        if valid_beta(beta):
            return gamma_of_beta(beta)
        return nan

    @wp.func
    def rapidity(beta: v3) -> T:
        """Rapidity chi = artanh(|beta|) (Eq. 9-10): cosh(chi) = Gamma.

        Args:
            beta: the velocity v/c, a vec3 (float32 or float64).

        Returns:
            chi >= 0 (dimensionless), a scalar of beta's dtype; NaN for an invalid velocity.

        Raises:
            Nothing: an invalid velocity gives NaN.
        """
        if valid_beta(beta):
            bm = speed(beta)
            # artanh(b) = 1/2 log((1+b)/(1-b)) = 1/2 log1p(2b/(1-b)), 1 - b = (1 - b^2)/(1 + b) from the accurate
            # complement; log1p keeps small speeds exact
            return half * log1p(T(2.0) * bm * (one + bm) / complement_sq(beta))
        return nan

    @wp.func
    def boost_vec_pre(x: v4, b: v3, g: T, c: T) -> v4:
        """``boost`` given Gamma ``g`` and ``c = g g / (1 + g)`` of a valid velocity b (set-up hoisted)."""
        bx = b[0] * x[1] + b[1] * x[2] + b[2] * x[3]
        # spatial block delta_ij + Gamma^2/(1+Gamma) b_i b_j: exact identity at b = 0 (docs/conventions.md)
        k = c * bx - g * x[0]
        return v4(g * (x[0] - bx), x[1] + k * b[0], x[2] + k * b[1], x[3] + k * b[2])

    @wp.func
    def boost(x: v4, beta: v3) -> v4:
        """Passive boost (Eq. 8) of one four-vector, without forming the matrix: tau_Gamma(beta) x.

        Args:
            x: the four-vector ``[zeta, x, y, z]`` (zeta = c t, metres), a vec4 of beta's dtype.
            beta: the velocity v/c of the observing frame, a vec3 (float32 or float64).

        Returns:
            the boosted four-vector (vec4, metres); exactly x at beta = 0; all NaN for an invalid velocity.

        Raises:
            Nothing: an invalid velocity gives NaN.
        """
        if not valid_beta(beta):
            return v4(nan, nan, nan, nan)
        g = gamma_of_beta(beta)
        return boost_vec_pre(x, beta, g, g * g / (one + g))

    @wp.func
    def boost_active(x: v4, beta: v3) -> v4:
        """Active boost of one four-vector: the passive boost by -beta.

        Args:
            x: the four-vector ``[zeta, x, y, z]`` (metres), a vec4 of beta's dtype.
            beta: the velocity v/c given to the event, a vec3 (float32 or float64).

        Returns:
            the boosted four-vector (vec4, metres); all NaN for an invalid velocity.

        Raises:
            Nothing: an invalid velocity gives NaN.
        """
        # (-1) beta, as the batch kernels' sign * beta: the same bits (and -0 at beta = 0)
        return boost(x, T(-1.0) * beta)

    @wp.func
    def boost_matrix(beta: v3) -> m44:
        """The general passive boost matrix tau_Gamma of Eq. 8.

        Args:
            beta: the velocity v/c, a vec3 (float32 or float64).

        Returns:
            mat44 of beta's dtype acting on ``[zeta, x, y, z]`` (dimensionless); exactly the identity at beta = 0;
            all NaN for an invalid velocity.

        Raises:
            Nothing: an invalid velocity gives NaN.
        """
        if not valid_beta(beta):
            return nan_m44()
        g = gamma_of_beta(beta)
        c = g * g / (one + g)
        # zero - g b keeps +0.0 (not -0.0) at b = 0, so beta = 0 is the identity bit for bit
        t0 = zero - g * beta[0]
        t1 = zero - g * beta[1]
        t2 = zero - g * beta[2]
        return m44(
            g, t0, t1, t2,
            t0, one + c * beta[0] * beta[0], c * beta[0] * beta[1], c * beta[0] * beta[2],
            t1, c * beta[1] * beta[0], one + c * beta[1] * beta[1], c * beta[1] * beta[2],
            t2, c * beta[2] * beta[0], c * beta[2] * beta[1], one + c * beta[2] * beta[2],
        )  # fmt: skip

    @wp.func
    def boost_matrix_active(beta: v3) -> m44:
        """The active boost matrix: the passive one by -beta.

        Args:
            beta: the velocity v/c, a vec3 (float32 or float64).

        Returns:
            mat44 of beta's dtype (dimensionless); exactly the identity at beta = 0; all NaN for an invalid velocity.

        Raises:
            Nothing: an invalid velocity gives NaN.
        """
        return boost_matrix(T(-1.0) * beta)

    @wp.func
    def compose(a: m44, b: m44) -> m44:
        """The composition ``a @ b`` of two 4x4 transforms: b first, then a.

        Args:
            a: mat44 (float32 or float64), applied second.
            b: mat44 of a's dtype, applied first.

        Returns:
            mat44 of a's dtype.

        Raises:
            Nothing.
        """
        return a @ b

    @wp.func
    def lorentz_inverse(L: m44) -> m44:
        """The inverse eta L^T eta of a Lorentz matrix (exact for any L with L^T eta L = eta; not checked).

        Args:
            L: mat44 (float32 or float64).

        Returns:
            mat44 of L's dtype; for a boost, the boost by -beta.

        Raises:
            Nothing.
        """
        r = wp.transpose(L)
        for i in range(1, 4):
            r[0, i] = -r[0, i]
            r[i, 0] = -r[i, 0]
        return r

    @wp.func
    def boost_velocity(L: m44) -> v3:
        """The velocity of a passive Lorentz transform's boost part, beta_i = -L[0, i] / L[0, 0].

        Args:
            L: a passive Lorentz transform, mat44 (float32 or float64); for ``R @ boost_matrix(u)`` this gives u.

        Returns:
            the velocity v/c, a vec3 of L's dtype (non-finite where L[0, 0] = 0).

        Raises:
            Nothing.
        """
        # passive row 0 is [Gamma, -Gamma beta]
        return v3(-L[0, 1], -L[0, 2], -L[0, 3]) / L[0, 0]

    @wp.func
    def rotation_part(L: m44, u: v3) -> m44:
        """R of L = R B(u), given u = boost_velocity(L): L B(u)^-1 = L B(-u)."""
        return L @ lorentz_inverse(boost_matrix(u))

    @wp.func
    def wigner_rotation(beta1: v3, beta2: v3) -> m44:
        """Thomas-Wigner rotation R of two successive boosts: boost(beta2) @ boost(beta1) = R @ boost(u).

        Args:
            beta1: the first boost's velocity v/c, a vec3 (float32 or float64).
            beta2: the second's, measured in the first's frame, a vec3 of beta1's dtype.

        Returns:
            the rotation R, mat44 of beta1's dtype (R[0, 0] = 1; the identity for collinear boosts); all NaN for an
            invalid velocity. u is ``boost_velocity(compose(boost_matrix(beta2), boost_matrix(beta1)))``.

        Raises:
            Nothing: an invalid velocity gives NaN.
        """
        L = compose(boost_matrix(beta2), boost_matrix(beta1))
        return rotation_part(L, boost_velocity(L))

    return {name: f for name, f in locals().items() if name in PUBLIC or name in HELPERS}


_FUNCS = merge_overloads(*(_define(T) for T in FLOATS))  # one Function per name, an overload per float dtype
speed = _FUNCS["speed"]
gamma_of_speed = _FUNCS["gamma_of_speed"]
complement_sq = _FUNCS["complement_sq"]
gamma_of_beta = _FUNCS["gamma_of_beta"]
log1p = _FUNCS["log1p"]
boost_vec_pre = _FUNCS["boost_vec_pre"]
rotation_part = _FUNCS["rotation_part"]
valid_beta = _FUNCS["valid_beta"]
lorentz_factor = _FUNCS["lorentz_factor"]
rapidity = _FUNCS["rapidity"]
boost = _FUNCS["boost"]
boost_active = _FUNCS["boost_active"]
boost_matrix = _FUNCS["boost_matrix"]
boost_matrix_active = _FUNCS["boost_matrix_active"]
compose = _FUNCS["compose"]
lorentz_inverse = _FUNCS["lorentz_inverse"]
boost_velocity = _FUNCS["boost_velocity"]
wigner_rotation = _FUNCS["wigner_rotation"]

__all__ = ["PUBLIC", "HELPERS", *PUBLIC, *HELPERS]
