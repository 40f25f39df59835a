"""The Schlingel diagram (Eq. 11-16, Fig. 2-5) and the degrees of freedom per dimension (Eq. 34-36).

Conventions (docs/conventions.md, docs/equations.md): c = 1, four-vectors ``[zeta, x, y, z]`` with zeta = c t
in metres (Eq. 2). The Schlingel diagram's axes zeta, x*, y*, z* are the dual bases of Eq. 11-16 paired
one-to-one (Kronecker delta) with zeta, x, y, z, so a point's Schlingel coordinates are its four-vector
components and its place on plane E_k is the pair of components that spans E_k:

======  =================  ===============  =========
plane   span (Eq. 11-16)   coordinates      temporal
======  =================  ===============  =========
E1      {x*, zeta}         (x, zeta)        yes
E2      {y*, zeta}         (y, zeta)        yes
E3      {x*, y*}           (x, y)           no
E4      {y*, z*}           (y, z)           no
E5      {x*, z*}           (x, z)           no
E6      {z*, zeta}         (z, zeta)        yes
======  =================  ===============  =========

The six planes are all six coordinate planes of R^4, one per rotation of Eq. 27 (R_x,zeta ... R_y,z).
The inverse forms of Fig. 4 (``form=``) act on the coordinates before the projection:

* ``"unrestricted"`` (Fig. 4b, default): signed coordinates, each axis from -inf to inf.
* ``"positive"`` (Fig. 4a): every coordinate as its magnitude (|x|, |y|, |z|, |zeta|), the positive course.
* ``"temporal_positive"`` (Fig. 4c): |zeta|, spatial coordinates signed.

Every array function takes ``device`` ("cpu", "cuda:0", a ``wp.Device`` or ``torch.device``, or None: the
arguments' device, else :func:`relvis_warp.default_device`) and ``out``, and returns the kind and float dtype of
``points`` (``relvis_warp._arrays``). The kernels never raise on values (NaN passes through), so they are
graph-safe.

Argument errors, common to the array functions (the Raises sections refer to them): ``ValueError`` for points not
``(..., 4)``, arguments on another device than ``device``, an unknown device, or an ``out`` of the wrong shape or
not writable in place; ``TypeError`` for values that are not float32 or float64 numbers (integer host arrays are
converted when exact) or an ``out`` of another dtype; :class:`~relvis_warp.errors.NotDifferentiableError` (a
``TypeError``) for a torch tensor that requires grad while autograd records.
"""

from __future__ import annotations

import math
import operator
from types import MappingProxyType

import numpy as np

from ._arrays import Call, wp_scalar
from .kernels import schlingel as _k

#: Schlingel axis names, in four-vector order [zeta, x, y, z]
AXES = ("zeta", "x*", "y*", "z*")
#: the same as matplotlib mathtext
AXES_TEX = (r"$\zeta$", r"$x^{*}$", r"$y^{*}$", r"$z^{*}$")

#: plane name -> ((first, second) axis index into [zeta, x, y, z], temporal), E1..E6 in order (Eq. 11-16)
PLANES = MappingProxyType({
    f"E{r + 1}": (axes, 0 in axes) for r, axes in enumerate(_k.PLANE_AXES)
})

#: the inverse forms of Fig. 4 -> kernel code
_FORMS = {
    "positive": _k.FORM_POSITIVE,
    "unrestricted": _k.FORM_UNRESTRICTED,
    "temporal_positive": _k.FORM_TEMPORAL_POSITIVE,
}
#: accepted ``form=`` values: Fig. 4a, 4b, 4c
FORMS = tuple(_FORMS)


def _kern(call: Call):
    return _k.KERNELS[wp_scalar(call.dtype)]


def _form_code(form) -> int:
    if not isinstance(form, str) or form not in _FORMS:
        raise ValueError(f"form: expected one of {', '.join(map(repr, FORMS))} (Fig. 4a, 4b, 4c), got {form!r}")
    return _FORMS[form]


def _plane_entry(plane) -> tuple[tuple[int, int], bool]:
    if not isinstance(plane, str) or plane not in PLANES:
        raise ValueError(f"plane: expected one of {', '.join(map(repr, PLANES))}, got {plane!r}")
    return PLANES[plane]


def is_temporal(plane) -> bool:
    """Whether Schlingel plane ``plane`` contains the zeta axis (Eq. 11-16).

    Args:
        plane: ``"E1"`` .. ``"E6"``.

    Returns:
        True for E1, E2 and E6, False for E3, E4 and E5.

    Raises:
        ValueError: ``plane`` is not one of ``"E1"`` .. ``"E6"``.
    """
    return _plane_entry(plane)[1]


def plane_labels(*, tex: bool = False) -> dict[str, tuple[str, str]]:
    """The axis names of each plane, in coordinate order: ``{"E1": ("x*", "zeta"), ..., "E6": ("z*", "zeta")}``.

    Args:
        tex: matplotlib mathtext names (``r"$x^{*}$"``, ``r"$\\zeta$"``) instead of plain ones.

    Returns:
        a new dict, plane name -> (first axis name, second axis name), E1..E6 in order.

    Raises:
        Nothing beyond Python's own errors (``tex`` is only tested for truth).

    Examples:
        >>> from relvis_warp.schlingel import is_temporal, plane_labels
        >>> plane_labels()["E1"]
        ('x*', 'zeta')
        >>> is_temporal("E1")
        True
    """
    names = AXES_TEX if tex else AXES
    return {p: (names[a], names[b]) for p, ((a, b), _) in PLANES.items()}


def schlingel_project(points, form: str = "unrestricted", *, out=None, device=None):
    """Project four-vectors onto the six Schlingel planes E1..E6 in one pass (Eq. 11-16; see docs/equations.md).

    Args:
        points: four-vectors ``(..., 4)`` as ``[zeta, x, y, z]`` in metres (zeta = c t), float32 or float64.
        form: inverse form of Fig. 4: ``"unrestricted"`` (4b, signed), ``"positive"`` (4a, all magnitudes)
            or ``"temporal_positive"`` (4c, |zeta|, spatial signed).
        out: optional ``(..., 6, 2)`` buffer of the points' dtype.
        device: the launch device (see the module docstring).

    Returns:
        ``(..., 6, 2)`` plane coordinates in metres, the kind and dtype of ``points``: row r is plane
        E_{r+1}, its columns the coordinates in :data:`PLANES` order, e.g. E1 -> (x, zeta), E4 -> (y, z).

    Raises:
        ValueError: an unknown ``form``; the argument errors of the module docstring.
        TypeError: the argument errors of the module docstring.

    Examples:
        >>> import numpy as np
        >>> from relvis_warp import dof_counts, schlingel_dominant, schlingel_project
        >>> x = np.array([[1.0, 2.0, 0.0, 0.0], [0.5, 0.0, 0.0, 3.0]])
        >>> schlingel_project(x, device="cpu").shape
        (2, 6, 2)
        >>> schlingel_dominant(x, device="cpu").tolist()
        [0, 5]
        >>> dof_counts(4)
        (6, 4)
    """
    code = _form_code(form)
    call = Call(device, {"points": (points, (4,))})
    res = call.output((6, 2), out=out)
    call.launch(_kern(call).project, [call.view("points"), code, res.view], bands=True)
    return res.result()


def schlingel_plane(points, plane: str, form: str = "unrestricted", *, out=None, device=None):
    """Project four-vectors onto one Schlingel plane (Eq. 11-16; see docs/equations.md).

    Args:
        points: four-vectors ``(..., 4)`` as ``[zeta, x, y, z]`` in metres.
        plane: ``"E1"`` .. ``"E6"``.
        form: inverse form of Fig. 4, as in :func:`schlingel_project`.
        out: optional ``(..., 2)`` buffer of the points' dtype.
        device: the launch device (see the module docstring).

    Returns:
        ``(..., 2)`` coordinates in metres in :data:`PLANES` order (E1 -> (x, zeta)), the kind and dtype of
        ``points``; equal to ``schlingel_project(points, form)[..., r, :]`` for plane E_{r+1}.

    Raises:
        ValueError: an unknown ``plane`` or ``form``; the argument errors of the module docstring.
        TypeError: the argument errors of the module docstring.
    """
    (a, b), _ = _plane_entry(plane)
    code = _form_code(form)
    call = Call(device, {"points": (points, (4,))})
    res = call.output((2,), out=out)
    call.launch(_kern(call).plane, [call.view("points"), a, b, code, res.view], bands=True)
    return res.result()


def schlingel_membership(points, *, atol: float = 0.0, out=None, device=None):
    """Which Schlingel planes each point lies in, as a bitmask (Eq. 11-16 read as subspaces; see docs/equations.md).

    A point lies in E_k = span{a, b} when its two other coordinates are within ``atol`` of 0; bit k-1 is
    set for E_k (bit 0: E1, ..., bit 5: E6). A point at rest in time (zeta = 0, Fig. 3) with one more zero
    coordinate lies in a Euclidean plane E3, E4 or E5; a point on one axis lies in the three planes through
    that axis; the origin lies in all six (63); a general point or one with NaN lies in none (0).

    Args:
        points: four-vectors ``(..., 4)`` as ``[zeta, x, y, z]`` in metres.
        atol: tolerance in metres, finite and >= 0.
        out: optional uint8 ``(...)`` buffer.
        device: the launch device (see the module docstring).

    Returns:
        uint8 ``(...)`` bitmask, the kind of ``points``.

    Raises:
        TypeError: ``atol`` is not a real number; the argument errors of the module docstring.
        ValueError: ``atol`` is negative or not finite; the argument errors of the module docstring.
    """
    try:
        atol = float(atol)
    except (TypeError, ValueError):
        raise TypeError(f"atol: expected a real number, got {type(atol).__name__}") from None
    if not (math.isfinite(atol) and atol >= 0.0):
        raise ValueError(f"atol: expected a finite number >= 0, got {atol!r}")
    call = Call(device, {"points": (points, (4,))})
    res = call.output((), dtype=np.uint8, out=out)
    T = wp_scalar(call.dtype)
    call.launch(_kern(call).membership, [call.view("points"), T(atol), res.view], bands=True)
    return res.result()


def schlingel_dominant(points, *, out=None, device=None):
    """Index of the plane holding the longest projection of each point (project interpretation; docs/equations.md).

    The dominant plane is the E_k whose projection has the largest Euclidean length (a^2 + b^2), i.e. the
    plane of the point's two largest-magnitude coordinates; it is the same for every Fig. 4 form. Ties go
    to the first plane in E1..E6 order. Undefined (-1) at the origin (it lies in all planes) and for a point with
    a NaN in any coordinate (tested explicitly, so every backend agrees); an infinite coordinate is a largest
    magnitude like any other (ties between infinities: the first plane).

    Args:
        points: four-vectors ``(..., 4)`` as ``[zeta, x, y, z]``.
        out: optional int32 ``(...)`` buffer.
        device: the launch device (see the module docstring).

    Returns:
        int32 ``(...)``: 0..5 for E1..E6, or -1, the kind of ``points``.

    Raises:
        ValueError, TypeError: the argument errors of the module docstring.
    """
    call = Call(device, {"points": (points, (4,))})
    res = call.output((), dtype=np.int32, out=out)
    call.launch(_kern(call).dominant, [call.view("points"), res.view], bands=True)
    return res.result()


def dof_counts(N) -> tuple[int, int]:
    """Degrees of freedom of motion in R^N: ``(N_R, N_T) = (N (N - 1) / 2, N)`` (Eq. 34-36).

    Eq. 35: R^1 -> (0, 1), R^2 -> (1, 2), R^3 -> (3, 3), R^4 -> (6, 4): the 10 DoF of the Schlingel diagram,
    whose 6 rotations are the rotations in its 6 planes E1..E6. Eq. 36 rewrites the R^4 entry as
    (R_1,3^2 R_zeta | T_1,3 (1 + tau^2)); the counts are the same.

    Args:
        N: the dimension, a non-negative integer (Python or NumPy int; bool is refused).

    Returns:
        ``(N_R, N_T)`` as Python ints (a host summary, not an array).

    Raises:
        TypeError: ``N`` is not an integer (or is a bool).
        ValueError: ``N`` is negative.
    """
    if isinstance(N, (bool, np.bool_)):
        raise TypeError("N: expected a non-negative integer, got bool")
    try:
        n = operator.index(N)
    except TypeError:
        raise TypeError(f"N: expected a non-negative integer, got {type(N).__name__}") from None
    if n < 0:
        raise ValueError(f"N: expected a non-negative integer, got {n}")
    return n * (n - 1) // 2, n


__all__ = [
    "AXES", "FORMS", "PLANES", "is_temporal", "plane_labels", "schlingel_project", "schlingel_plane",
    "schlingel_membership", "schlingel_dominant", "dof_counts",
]
