"""The cross-dimensional metric (Eq. 37-47): path matrices, characteristic polynomials, Eq. 47's product.

Conventions (docs/conventions.md, docs/equations.md):

* A point is ``(..., 4)`` as ``[S, X, Y, Z] = [zeta e_zeta, x e_x, y e_y, z e_z]`` (the project's
  ``[zeta, x, y, z]`` order), the coordinates already multiplied by the paper's e-coefficients, because the
  printed polynomials (Eq. 38-46) are polynomials in exactly these products. Units are those of the inputs
  (metres with c = 1 for zeta = c t); the metric quantities are products of them and have no unit of their own.
* Eq. 47 prints the bottom-left entry of every factor as ``zeta e_z``; the project reads it as
  ``S = zeta e_zeta``, the varsigma e_varsigma of Eq. 38-46 (with ``zeta e_z`` no printed polynomial has the
  ``S`` terms it has).
* The six paths (Table 1, Fig. 12) are the factors of Eq. 47 in the printed order, matching the headers of
  Eq. 38-43 (see :data:`PATHS`); path 3 (``x -> xy``) is the matrix of Eq. 37 with its columns scaled by
  ``[S, X, Y, Z]``. Each matrix has the 0/+-1 pattern of Eq. 37's kind: rows ``R^1, R^2, R^3, R^4``, columns
  ``zeta, x, y, z``, rows 2 and 3 ``[0, X, Y, Z]`` and ``[S, -X, -Y, -Z]``.
* Characteristic polynomials are ``det(lambda I - M) = lambda^4 + c3 lambda^3 + c2 lambda^2 + c1 lambda + c0``
  (the printed sign convention: the lambda^3 coefficient is ``-trace M``), stored highest power first as
  ``[1, c3, c2, c1, c0]``.
* The direction polynomials of Eq. 44-46 are the characteristic polynomials of the products of a direction's
  two paths (:data:`DIRECTIONS`): ``D_x = M4 M3``, ``D_y = M5 M6``, ``D_z = M1 M2``. This reproduces Eq. 44
  and Eq. 45 exactly; Eq. 46 as printed is not the polynomial of ``M1 M2`` (it equals Eq. 44 with ``Z -> -Z``):
  see docs/equations.md, "Where the printed polynomials disagree with the matrices".
* The Fig. 14 surface is a scalar of Eq. 47's product, by default its determinant (= the product of the six
  path determinants = ``-(S X Y Z)^6``), the one scalar of those offered that has the symmetry the paper
  describes (invariant under x <-> y and under sign changes of x and y); ``"trace"`` and ``"frobenius"`` are
  offered too.

Every point with finite entries is valid; non-finite entries propagate (no checks, no host syncs), so the
kernels are graph-safe. Every function takes ``device`` ("cpu", "cuda:0", a ``wp.Device`` or ``torch.device``, or
None: the arguments' device, else :func:`relvis_warp.default_device`); the array functions take ``out`` and return
the kind of their first array argument (``relvis_warp._arrays``). :func:`compare_printed` returns a host summary.

Argument errors, common to every function (the Raises sections refer to them): ``ValueError`` for points not
``(..., 4)``, arguments on another device than ``device``, an unknown device, or an ``out`` of the wrong shape or
not writable in place; ``TypeError`` for values that are not float32 or float64 numbers (integer host arrays are
converted when exact) or an ``out`` of another dtype; :class:`~relvis_warp.errors.NotDifferentiableError` (a
``TypeError``) for a torch tensor that requires grad while autograd records.
"""

from __future__ import annotations

from math import comb
from typing import NamedTuple

import numpy as np

from ._arrays import Call, contiguous_view, read_arg, vec_type, wp_scalar
from ._validate import number_pair
from .kernels import metric as _k


class Path(NamedTuple):
    """One commutative path of Table 1: its R^1 axis, its R^2 plane and the equation of its polynomial.

    Args:
        r1: the R^1 axis, ``"x"``, ``"y"`` or ``"z"``.
        r2: the R^2 plane, e.g. ``"zx"`` (its first letter is ``r1``).
        eq: the number of the equation printing its polynomial (38-43).

    Raises:
        Nothing beyond Python's own errors (a NamedTuple: the fields are not checked).

    Examples:
        >>> from relvis_warp.metric import DIRECTIONS, PATHS
        >>> PATHS[0]
        Path(r1='z', r2='zx', eq=38)
        >>> PATHS[0].name, len(PATHS)
        ('z->zx', 6)
    """

    r1: str
    r2: str
    eq: int

    @property
    def name(self) -> str:
        """The short name, e.g. ``"z->zx"``.

        Returns:
            ``f"{r1}->{r2}"``.

        Raises:
            Nothing beyond Python's own errors.
        """
        return f"{self.r1}->{self.r2}"

    @property
    def chain(self) -> str:
        """The whole chain of Table 1, e.g. ``"z -> zx -> xyz -> zeta xyz"``.

        Returns:
            the chain as text.

        Raises:
            Nothing beyond Python's own errors.
        """
        return f"{self.r1} -> {self.r2} -> xyz -> zeta xyz"


class Direction(NamedTuple):
    """A reference direction of Eq. 44-46: the 0-based indices of its two paths, multiplied in that order.

    Args:
        axis: ``"x"``, ``"y"`` or ``"z"``.
        paths: the indices into :data:`PATHS` of its two paths, multiplied in that order.
        eq: the number of the equation printing its polynomial (44-46).

    Raises:
        Nothing beyond Python's own errors (a NamedTuple: the fields are not checked).

    Examples:
        >>> from relvis_warp.metric import DIRECTIONS
        >>> DIRECTIONS[0]
        Direction(axis='x', paths=(3, 2), eq=44)
        >>> [d.axis for d in DIRECTIONS]
        ['x', 'y', 'z']
    """

    axis: str
    paths: tuple[int, int]
    eq: int


#: the six paths in the order of Eq. 47's factors and of Eq. 38-43 (index n is the matrix M_{n+1})
PATHS: tuple[Path, ...] = (
    Path("z", "zx", 38), Path("z", "zy", 39), Path("x", "xz", 40),
    Path("x", "xy", 41), Path("y", "yx", 42), Path("y", "yz", 43),
)
#: the three reference directions of Eq. 44-46: D_x = M4 M3, D_y = M5 M6, D_z = M1 M2
DIRECTIONS: tuple[Direction, ...] = (Direction("x", (3, 2), 44), Direction("y", (4, 5), 45), Direction("z", (0, 1), 46))
#: the equations :func:`printed_polynomials` transcribes, in its output order
PRINTED_EQS: tuple[int, ...] = tuple(p.eq for p in PATHS) + tuple(d.eq for d in DIRECTIONS)
#: scalars of Eq. 47's product offered as the Fig. 14 surface
SURFACE_QUANTITIES = {"det": _k.Q_DET, "trace": _k.Q_TRACE, "frobenius": _k.Q_FROBENIUS}


def _kern(call: Call):
    return _k.KERNELS[wp_scalar(call.dtype)]


def _stacked(call: Call, n: int, inner: tuple[int, ...], out, name: str = "out"):
    """An output ``batch + (n,) + inner`` and its 4-D view ``dim[:3] + (dim[3] * n,)`` (see kernels.metric)."""
    res = call.output(inner, out=out, name=name, batch=call.batch + (n,))
    d = call.dim
    res.view = contiguous_view(res.dev, d[:3] + (d[3] * n,), vec_type(inner, wp_scalar(call.dtype)), call.device)
    return res


def _points_call(points, device) -> Call:
    return Call(device, {"points": (points, (4,))})


def path_matrices(points, *, out=None, device=None):
    """The six path matrices of Table 1 / Eq. 47 (Eq. 37 is path 3, ``x -> xy``).

    Args:
        points: ``(..., 4)`` as ``[S, X, Y, Z] = [zeta e_zeta, x e_x, y e_y, z e_z]``, float32 or float64.
        out: optional ``(..., 6, 4, 4)`` buffer of the points' dtype.
        device: the launch device (see the module docstring).

    Returns:
        ``(..., 6, 4, 4)``, index ``n`` the matrix M_{n+1} of :data:`PATHS` (Eq. 37-43; see docs/equations.md), in
        the points' units, kind and dtype.

    Raises:
        ValueError, TypeError: the argument errors of the module docstring.
    """
    call = _points_call(points, device)
    res = _stacked(call, _k.N_PATHS, (4, 4), out)
    call.launch(_kern(call).path_matrices, [call.view("points"), res.view])
    return res.result()


def characteristic_polynomials(points, *, out=None, device=None):
    """Characteristic polynomials det(lambda I - M_n) of the six paths (Eq. 38-43), by Faddeev-LeVerrier.

    Args:
        points: ``(..., 4)`` as ``[S, X, Y, Z]``.
        out: optional ``(..., 6, 5)`` buffer of the points' dtype.
        device: the launch device (see the module docstring).

    Returns:
        ``(..., 6, 5)`` coefficients ``[1, c3, c2, c1, c0]``, highest power first, in the order of :data:`PATHS`
        (Eq. 38-43; see docs/equations.md), the kind and dtype of ``points``.

    Raises:
        ValueError, TypeError: the argument errors of the module docstring.
    """
    call = _points_call(points, device)
    res = _stacked(call, _k.N_PATHS, (5,), out)
    call.launch(_kern(call).path_polynomials, [call.view("points"), res.view])
    return res.result()


def direction_matrices(points, *, out=None, device=None):
    """The x-, y- and z-referred direction matrices of Eq. 44-46: D_x = M4 M3, D_y = M5 M6, D_z = M1 M2.

    Each is the product of the direction's two paths in the order of the printed header (Eq. 44:
    ``x -> xy`` & ``x -> xz``); the paper does not print the matrices, only their polynomials.

    Args:
        points: ``(..., 4)`` as ``[S, X, Y, Z]``.
        out: optional ``(..., 3, 4, 4)`` buffer of the points' dtype.
        device: the launch device (see the module docstring).

    Returns:
        ``(..., 3, 4, 4)`` in the order x, y, z of :data:`DIRECTIONS` (Eq. 44-46; see docs/equations.md), the kind
        and dtype of ``points``.

    Raises:
        ValueError, TypeError: the argument errors of the module docstring.
    """
    call = _points_call(points, device)
    res = _stacked(call, _k.N_DIRECTIONS, (4, 4), out)
    call.launch(_kern(call).direction_matrices, [call.view("points"), res.view])
    return res.result()


def direction_polynomials(points, *, out=None, device=None):
    """Characteristic polynomials of the direction matrices (the combined polynomials of Eq. 44-46).

    Args:
        points: ``(..., 4)`` as ``[S, X, Y, Z]``.
        out: optional ``(..., 3, 5)`` buffer of the points' dtype.
        device: the launch device (see the module docstring).

    Returns:
        ``(..., 3, 5)`` coefficients ``[1, c3, c2, c1, c0]`` for x, y, z, the kind and dtype of ``points``. These
        equal the printed Eq. 44 and Eq. 45; Eq. 46 as printed differs (Eq. 44-46; see docs/equations.md).

    Raises:
        ValueError, TypeError: the argument errors of the module docstring.
    """
    call = _points_call(points, device)
    res = _stacked(call, _k.N_DIRECTIONS, (5,), out)
    call.launch(_kern(call).direction_polynomials, [call.view("points"), res.view])
    return res.result()


def metric_product(points, *, out=None, device=None):
    """Eq. 47: the product M1 M2 M3 M4 M5 M6 of the six path matrices, in the printed order.

    Args:
        points: ``(..., 4)`` as ``[S, X, Y, Z]``.
        out: optional ``(..., 4, 4)`` buffer of the points' dtype.
        device: the launch device (see the module docstring).

    Returns:
        ``(..., 4, 4)``, the kind and dtype of ``points``; every entry is a homogeneous polynomial of degree 6 in
        S, X, Y, Z (Eq. 47; see docs/equations.md).

    Raises:
        ValueError, TypeError: the argument errors of the module docstring.
    """
    call = _points_call(points, device)
    res = call.output((4, 4), out=out)
    call.launch(_kern(call).metric_product, [call.view("points"), res.view], bands=True)
    return res.result()


def _quantity(quantity: str) -> int:
    if quantity not in SURFACE_QUANTITIES:
        raise ValueError(f"quantity: expected one of {sorted(SURFACE_QUANTITIES)}, got {quantity!r}")
    return SURFACE_QUANTITIES[quantity]


def metric_surface(points, quantity: str = "det", *, out=None, device=None):
    """The scalar Fig. 14 surface value of Eq. 47's product at each point.

    Args:
        points: ``(..., 4)`` as ``[S, X, Y, Z]``.
        quantity: ``"det"`` (default): det(M1 ... M6), computed as the product of the six path determinants,
            which equals ``-(S X Y Z)^6`` (symmetric under x <-> y and sign changes; it grows with degree 24
            and overflows float32 once |S X Y Z| exceeds about 2.6e6); ``"trace"``: the trace of the product;
            ``"frobenius"``: its Frobenius norm (scaled, so float32 squares do not overflow).
        out: optional ``(...)`` buffer of the points' dtype.
        device: the launch device (see the module docstring).

    Returns:
        ``(...)``, the kind and dtype of ``points`` (Eq. 47, Fig. 14; see docs/equations.md).

    Raises:
        ValueError: an unknown ``quantity``; the argument errors of the module docstring.
        TypeError: the argument errors of the module docstring.

    Examples:
        >>> import numpy as np
        >>> from relvis_warp import metric_grid, metric_surface, path_matrices
        >>> pts = metric_grid((2, 3), device="cpu")
        >>> pts.shape
        (2, 3, 4)
        >>> path_matrices(pts, device="cpu").shape
        (2, 3, 6, 4, 4)
        >>> metric_surface(pts, device="cpu").shape
        (2, 3)
    """
    q = _quantity(quantity)
    call = _points_call(points, device)
    res = call.output((), out=out)
    call.launch(_kern(call).metric_surface, [call.view("points"), q, res.view], bands=True)
    return res.result()


def _grid_args(shape, center, spacing, e, device, dtype):
    try:
        h, w = (int(v) for v in shape)
        ok = (h, w) == tuple(shape) and h >= 0 and w >= 0
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"shape: expected two non-negative integers (H, W), got {shape!r}")
    c = number_pair("center", center, "(cx, cy)")
    s = number_pair("spacing", spacing, "a number or (sx, sy)")
    call = Call(device, {"e": (e, (4,))}, dtype=dtype)
    if call.batch != ():
        raise ValueError(f"e: expected shape (4,), got {call.args['e'].shape}")
    return call, h, w, c, s


def metric_grid(shape, *, center=(0.0, 0.0), spacing=1.0, z=1.0, zeta=1.0, e=(1.0, 1.0, 1.0, 1.0), out=None,
                dtype=None, device=None):
    """Points ``[S, X, Y, Z]`` of an (H, W) pixel grid of x, y around ``center`` at fixed z and zeta.

    Pixel (row r, column c) has x = cx + (c - (W-1)/2) sx and y = cy + (r - (H-1)/2) sy (x along the columns,
    y along the rows, as in image coordinates), and the point is ``[zeta e[0], x e[1], y e[2], z e[3]]``.

    Args:
        shape: ``(H, W)``.
        center: ``(cx, cy)``; spacing: a number or ``(sx, sy)`` per pixel; z, zeta: the fixed coordinates
            (zeta = c t in metres); e: the e-coefficients ``[e_zeta, e_x, e_y, e_z]`` (``(4,)``, any array kind:
            a device array picks the device).
        out: optional ``(H, W, 4)`` buffer of the dtype.
        dtype: float32 or float64 (default: the dtype of ``e`` if it is an array, else float64).
        device: the launch device (see the module docstring).

    Returns:
        ``(H, W, 4)``, the kind of ``e`` (NumPy when it is not an array) (Eq. 47, Fig. 14; see docs/equations.md).

    Raises:
        ValueError: ``shape`` not two non-negative integers, ``center`` or ``spacing`` of the wrong shape, ``e`` not
            ``(4,)``; the argument errors of the module docstring.
        TypeError: ``center`` or ``spacing`` not numbers, a ``dtype`` other than float32 or float64; the argument
            errors of the module docstring.
    """
    call, h, w, c, s = _grid_args(shape, center, spacing, e, device, dtype)
    T = wp_scalar(call.dtype)
    res = call.output((4,), out=out, batch=(h, w))
    view = contiguous_view(res.dev, (1, 1, h, w), vec_type((4,), T), call.device)
    call.launch(_kern(call).grid_points, [call.view("e"), T(c[0]), T(c[1]), T(s[0]), T(s[1]), T(z), T(zeta), view],
                dim=(1, 1, h, w))
    return res.result()


def metric_surface_grid(shape, quantity: str = "det", *, center=(0.0, 0.0), spacing=1.0, z=1.0, zeta=1.0,
                        e=(1.0, 1.0, 1.0, 1.0), out=None, dtype=None, device=None):
    """The Fig. 14 surface on an (H, W) grid: ``metric_surface(metric_grid(...))`` in one launch, no point buffer.

    Args:
        shape: ``(H, W)``.
        quantity: ``"det"`` (default), ``"trace"`` or ``"frobenius"``, as in :func:`metric_surface`.
        center, spacing, z, zeta, e, dtype, device: as in :func:`metric_grid`.
        out: optional ``(H, W)`` buffer of the dtype.

    Returns:
        ``(H, W)``, the kind of ``e`` (NumPy when it is not an array) (Eq. 47, Fig. 14; see docs/equations.md).

    Raises:
        ValueError: an unknown ``quantity``; as :func:`metric_grid`.
        TypeError: as :func:`metric_grid`.
    """
    q = _quantity(quantity)
    call, h, w, c, s = _grid_args(shape, center, spacing, e, device, dtype)
    T = wp_scalar(call.dtype)
    res = call.output((), out=out, batch=(h, w))
    view = contiguous_view(res.dev, (1, 1, h, w), T, call.device)
    call.launch(_kern(call).surface_grid,
                [call.view("e"), T(c[0]), T(c[1]), T(s[0]), T(s[1]), T(z), T(zeta), q, view], dim=(1, 1, h, w))
    return res.result()


# -- the polynomials as printed ----------------------------------------------------------------------------------


def _host_points(points) -> np.ndarray:
    a = read_arg("points", points, (4,))
    host = a.host if a.host is not None else a.dev.numpy()
    return np.asarray(host, dtype=np.float64).reshape(a.shape)


def printed_polynomials(points, *, out=None, device=None):
    """The polynomials of Eq. 38-46 exactly as printed, evaluated in float64 on the host (NumPy, no kernel).

    Transcribed term by term from the paper, with X = x e_x, Y = y e_y, Z = z e_z, S = varsigma e_varsigma.
    Eq. 41 has no lambda^1 term in print, so its c1 is 0.

    Args:
        points: ``(..., 4)`` as ``[S, X, Y, Z]`` (any array kind; device data is read back to the host).
        out: optional float64 ``(..., 9, 5)`` buffer.
        device: where the result lives for host points (see the module docstring).

    Returns:
        float64 ``(..., 9, 5)``: ``[1, c3, c2, c1, c0]`` for Eq. 38, ..., 46 (:data:`PRINTED_EQS`), the kind of
        ``points`` (NumPy for host data).

    Raises:
        ValueError, TypeError: the argument errors of the module docstring.
    """
    call = _points_call(points, device)
    res = call.output((len(PRINTED_EQS), 5), dtype=np.float64, out=out)
    if call.size:
        res.dev.assign(_printed(_host_points(points)).reshape(res.dev.shape))
    return res.result()


def _printed(p: np.ndarray) -> np.ndarray:
    """:func:`printed_polynomials` of host float64 points ``(..., 4)``: NumPy ``(..., 9, 5)``."""
    S, X, Y, Z = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    one = np.ones_like(S)
    xyzs = X * Y * Z * S
    eqs = [
        # (38) z, zx
        [one, Z - X - Y, Y * X - Z * S, X * Z * S + Y * Z * S, -xyzs],
        # (39) z, zy
        [one, -Y + Z, -Y * X + X * Z - Z * S, Y * Z * S, xyzs],
        # (40) x, xz
        [one, Z - X - Y, Y * X, -S * X * Z, xyzs],
        # (41) x, xy: no lambda^1 term printed
        [one, Z - Y - X, -X * Z, 0.0 * one, -xyzs],
        # (42) y, yx
        [one, Z - Y - X, -X * Z, -Y * Z * S, xyzs],
        # (43) y, yz
        [one, Z - Y, -Y * X + X * Z, -Y * Z * S, -xyzs],
        # (44) x-referred
        [one,
         -X**2 - Y * X + X * Z - Y**2 + 2 * Y * Z - Z**2,
         -X**2 * Y * Z - X**2 * Z * S - X * Y * Z * S + Z**2 * S * X,
         -X**2 * Y**2 * Z * S - X**2 * Y * Z**2 * S,
         -X**2 * Y**2 * Z**2 * S**2],
        # (45) y-referred
        [one,
         -2 * X * Y + X * Z - Y**2 + 2 * Y * Z - Z**2,
         X**2 * Y * Z - X**2 * Z**2 - X * Y * Z * S - 2 * Y**2 * Z * S + 2 * Y * Z**2 * S,
         -X**2 * Y**2 * Z * S + 2 * X**2 * Y * Z**2 * S - Y**2 * Z**2 * S**2,
         -X**2 * Y**2 * Z**2 * S**2],
        # (46) z-referred
        [one,
         -X**2 - X * Y - X * Z - Y**2 - 2 * Y * Z - Z**2,
         X**2 * Y * Z + X**2 * Z * S + X * Y * Z * S + X * Z**2 * S,
         X**2 * Y**2 * Z * S - X**2 * Y * Z**2 * S,
         -X**2 * Y**2 * Z**2 * S**2],
    ]
    return np.stack([np.stack(c, axis=-1) for c in eqs], axis=-2)


class PrintedComparison(NamedTuple):
    """How the library's polynomial of one equation compares with the printed one (:func:`compare_printed`).

    ``max_abs``: the largest |library - printed| over the points and coefficients; ``max_rel``: the largest
    |library - printed| / scale, with the scale of the lambda^(4-k) coefficient ``C(4, k) ||M||_F^k + tiny``
    (the bound on that coefficient for the matrix M); ``disagreeing_powers``: the powers of lambda whose
    coefficient exceeds ``rtol`` relative to that scale at some point (empty: the equation agrees).

    Args:
        eq: the equation number (38-46).
        what: what the equation is, e.g. ``"path z->zx (M1)"``.
        max_abs: the largest absolute deviation.
        max_rel: the largest relative deviation.
        disagreeing_powers: the powers of lambda that disagree.

    Raises:
        Nothing beyond Python's own errors (a NamedTuple: the fields are not checked).

    Examples:
        >>> import numpy as np
        >>> from relvis_warp import compare_printed
        >>> c = compare_printed(np.array([[1.0, 0.5, 0.25, 2.0]]), device="cpu")[44]
        >>> c.eq, c.what
        (44, 'x-referred (M4 M3)')
        >>> c.agrees in (True, False)
        True
    """

    eq: int
    what: str
    max_abs: float
    max_rel: float
    disagreeing_powers: tuple[int, ...]

    @property
    def agrees(self) -> bool:
        """Whether every coefficient agrees within ``rtol``.

        Returns:
            True when :attr:`disagreeing_powers` is empty.

        Raises:
            Nothing beyond Python's own errors.
        """
        return not self.disagreeing_powers


def _coef_scale(m: np.ndarray) -> np.ndarray:
    """Per-coefficient scale C(4, k) ||M||_F^k of [1, c3, c2, c1, c0] for matrices ``(..., 4, 4)``."""
    f = np.sqrt(np.sum(m * m, axis=(-2, -1)))
    return np.stack([comb(4, k) * f**k for k in range(5)], axis=-1) + np.finfo(np.float64).tiny


def compare_printed(points, *, rtol: float = 1e-9, device=None) -> dict[int, PrintedComparison]:
    """Compare the library's polynomials (float64 kernels) with the printed Eq. 38-46 at ``points``.

    Args:
        points: ``(..., 4)`` as ``[S, X, Y, Z]``; read to the host and evaluated in float64.
        rtol: the relative deviation (see :class:`PrintedComparison`) above which a coefficient disagrees.
        device: where the library's kernels run (see the module docstring).

    Returns:
        ``{eq: PrintedComparison}`` for eq in :data:`PRINTED_EQS` (Eq. 38-46; see docs/equations.md): a host
        summary, whatever the kind of ``points``.

    Raises:
        ValueError, TypeError: the argument errors of the module docstring.

    Examples:
        >>> import numpy as np
        >>> from relvis_warp import compare_printed
        >>> res = compare_printed(np.array([[1.0, 0.5, 0.25, 2.0]]), device="cpu")
        >>> sorted(res)
        [38, 39, 40, 41, 42, 43, 44, 45, 46]
        >>> type(res[38]).__name__
        'PrintedComparison'
    """
    p = _host_points(points)
    lib = np.concatenate([characteristic_polynomials(p, device=device),
                          direction_polynomials(p, device=device)], axis=-2)
    mats = np.concatenate([path_matrices(p, device=device), direction_matrices(p, device=device)], axis=-3)
    printed = _printed(p)
    dev = np.abs(lib - printed).reshape(-1, len(PRINTED_EQS), 5)
    rel = (dev / _coef_scale(mats).reshape(-1, len(PRINTED_EQS), 5))
    names = [f"path {q.name} (M{i + 1})" for i, q in enumerate(PATHS)]
    names += [f"{d.axis}-referred (M{d.paths[0] + 1} M{d.paths[1] + 1})" for d in DIRECTIONS]
    result = {}
    for n, eq in enumerate(PRINTED_EQS):
        d, r = dev[:, n], rel[:, n]
        bad = tuple(4 - k for k in range(5) if d.size and np.max(r[:, k]) > rtol)
        result[eq] = PrintedComparison(eq, names[n], float(d.max(initial=0.0)), float(r.max(initial=0.0)), bad)
    return result


__all__ = [
    "PATHS", "DIRECTIONS", "PRINTED_EQS", "SURFACE_QUANTITIES", "Path", "Direction", "PrintedComparison",
    "path_matrices", "characteristic_polynomials", "direction_matrices", "direction_polynomials", "metric_product",
    "metric_surface", "metric_grid", "metric_surface_grid", "printed_polynomials", "compare_printed",
]
