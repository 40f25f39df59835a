"""Array protocols in and out, dtype and device resolution.

This is the one module that decides where data lives and what kind of array a caller gets back.
Every public function follows the same path: read its arguments into :class:`Call`, validate,
allocate outputs, launch on 4-D (batch) views, and return the caller's kind of array.

Rules
-----
* Accepted inputs: NumPy arrays, ``wp.array``, objects with ``__cuda_array_interface__`` or DLPack
  (torch tensors, CuPy arrays), and Python numbers or nested lists. Device data is never copied
  unless it is non-contiguous in its inner (vector/matrix) dimensions.
* ``device=None`` picks the device of the device-resident arguments (``wp.array``, torch, CuPy), and
  :func:`default_device` when all arguments are host data. Device-resident arguments on different
  devices, or on another device than an explicit ``device``, raise ``ValueError``; host data is copied
  to the device.
* ``device`` is a name (``"cpu"``, ``"cuda:0"``, ``"cuda"``), a ``wp.Device`` or a ``torch.device``
  (:func:`get_device`, the one resolver).
* Floating dtype: the first array argument (the *primary*) decides float32 or float64; an integer
  primary leaves it to the first float array, and with none it is float64. Host arguments of the other
  float dtype and Python numbers are cast to it; device arguments must match it.
* Host (NumPy) data in a non-native byte order (``>f8`` on x86) is byte-swapped to native. Host integer
  arrays given to a float function are cast to the computation dtype when that is exact for every value:
  |v| <= 2**53 for float64 (int8/16/32 and uint8/16/32 always), |v| <= 2**24 for float32; a larger value
  raises ``TypeError`` naming the dtype, and so do boolean arrays and integer device arrays (device arrays
  are not converted).
* torch tensors that require grad raise :class:`~relvis_warp.errors.NotDifferentiableError` while autograd
  is recording: the kernels are not differentiable, and a silently detached result would lose the graph.
* The result has the kind of the primary argument: NumPy in, NumPy out; ``wp.array`` in,
  ``wp.array`` out on the same device (vector-typed if the primary was vector-typed); torch in,
  torch out; JAX in, JAX out (``jax.dlpack``, same device; in JAX's default 32-bit mode JAX itself turns
  int64 and float64 results into int32 and float32); another DLPack producer gets its own module's
  ``from_dlpack``. ``out=`` must be writable in place: a JAX array or a non-native-order NumPy array raises
  ``TypeError``.
* Functions that compute on the host (OpenCV geometry, clustering) return through :func:`host_result`: the same
  rule for the result's kind and ``out=``; NumPy in costs no copy and no Warp start-up.
* Warp is initialised on first use (:func:`init`), not at import. Importing relvis_warp makes Warp quiet
  (log level WARNING: no start-up banner, no module-load lines, and the native "no CUDA driver" notice of
  ``wp.init`` is dropped) unless Warp was configured first: already initialised, ``wp.config.log_level``
  changed from its default, or ``RELVIS_WARP_QUIET=0`` in the environment. Setting ``wp.config.log_level``
  after importing relvis_warp and before its first call also keeps Warp's output.
* Leading (batch) dimensions broadcast like NumPy. Kernels see every operand as a 4-D array view
  whose broadcast dimensions have stride 0, after merging dimensions that are contiguous in every
  operand, so one kernel serves any batch rank that merges to four dimensions or fewer.
"""

from __future__ import annotations

import os
import re
import sys
import tempfile
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import numpy as np
import warp as wp

from . import parallel
from .errors import NotDifferentiableError

FLOAT_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))
_WP_SCALARS = {
    np.dtype(np.float32): wp.float32,
    np.dtype(np.float64): wp.float64,
    np.dtype(np.uint8): wp.uint8,
    np.dtype(np.uint16): wp.uint16,
    np.dtype(np.uint32): wp.uint32,
    np.dtype(np.int32): wp.int32,
    np.dtype(np.int64): wp.int64,
    np.dtype(np.uint64): wp.uint64,
    np.dtype(np.int16): wp.int16,
    np.dtype(np.int8): wp.int8,
}


def wp_scalar(dtype) -> type:
    """The Warp scalar type of a NumPy dtype."""
    return _WP_SCALARS[np.dtype(dtype)]


# -- Warp start-up ---------------------------------------------------------------------------------------------

_INIT_LOCK = threading.Lock()
_READY = False
#: the log level relvis_warp set at import (None: it left Warp's configuration alone)
_QUIET_LEVEL: int | None = None
_DRIVER_NOTICE = re.compile(r"Warp CUDA warning: Could not find or load the NVIDIA CUDA driver")


def _warp_runtime():
    """Warp's runtime object, or None before ``wp.init`` (its module moved to ``warp._src`` in Warp 1.10)."""
    for name in ("warp._src.context", "warp.context"):
        mod = sys.modules.get(name)
        if mod is not None and hasattr(mod, "runtime"):
            return mod.runtime
    return None


def _quiet_warp_by_default() -> None:
    """At import: Warp's banner and per-module load lines are not relvis_warp's output, unless the user asked."""
    global _QUIET_LEVEL
    if os.environ.get("RELVIS_WARP_QUIET", "").strip().lower() in ("0", "false", "no", "off"):
        return
    if _warp_runtime() is not None:  # initialised by the user (or another library): their settings stand
        return
    cfg = wp.config
    if hasattr(cfg, "log_level"):
        if cfg.log_level != getattr(wp, "LOG_INFO", 20):  # the user chose a level before importing us
            return
        cfg.log_level = _QUIET_LEVEL = getattr(wp, "LOG_WARNING", 30)
    elif hasattr(cfg, "quiet") and not cfg.quiet:  # Warp before log levels
        cfg.quiet = True
        _QUIET_LEVEL = -1


def _still_quiet() -> bool:
    cfg = wp.config
    if _QUIET_LEVEL is None:
        return False
    return cfg.quiet if _QUIET_LEVEL == -1 else cfg.log_level == _QUIET_LEVEL


def _init_without_driver_notice() -> None:
    """``wp.init`` with its native "no CUDA driver" line (printed from C to fd 2) dropped; other output is kept."""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError, AttributeError):  # no fd 2 (embedded or GUI interpreters)
        wp.init()
        return
    with tempfile.TemporaryFile() as tmp:
        try:
            os.dup2(tmp.fileno(), 2)
            try:
                wp.init()
            finally:
                try:
                    sys.stderr.flush()
                finally:
                    os.dup2(saved, 2)
                    os.close(saved)
        finally:
            tmp.seek(0)
            text = tmp.read().decode(errors="replace")
            rest = "".join(ln for ln in text.splitlines(keepends=True) if not _DRIVER_NOTICE.search(ln))
            if rest:
                sys.stderr.write(rest)


def init() -> None:
    """Initialise Warp once (quietly where :func:`_quiet_warp_by_default` applied); cheap after the first call.

    Every entry point that converts arrays calls this first: ``wp.from_torch`` and friends need the runtime.
    """
    global _READY
    if _READY:
        return
    with _INIT_LOCK:
        if _READY:
            return
        if _warp_runtime() is None and _still_quiet():
            _init_without_driver_notice()
        else:
            wp.init()
        _READY = True


_quiet_warp_by_default()


# -- devices ---------------------------------------------------------------------------------------------------

def default_device() -> str:
    """The device used when no argument is device-resident and ``device=None``: Warp's current default device.

    That is the device set with ``wp.ScopedDevice`` (inside its ``with`` block) or ``wp.set_device`` when the
    user set one; else Warp's initial choice: CUDA when present (``cuda:0``, or the device whose CUDA context was
    current when Warp initialised), else ``"cpu"``.

    Returns:
        Warp's alias of the device, e.g. ``"cuda:0"`` or ``"cpu"``.

    Raises:
        Nothing beyond Warp's own initialisation errors.
    """
    init()
    return str(wp.get_device().alias)


def _device_ident(device):
    """A Warp device identifier for ``device``: Warp devices and names as they are, ``torch.device`` mapped."""
    t = type(device)
    if t.__module__.split(".")[0] != "torch" or t.__name__ != "device":
        return device
    if device.type == "cpu":
        return "cpu"
    if device.type == "cuda":
        index = device.index
        if index is None:  # torch's "cuda" means its current CUDA device
            import torch

            index = torch.cuda.current_device() if torch.cuda.is_available() else 0
        return f"cuda:{index}"
    raise ValueError(f"device: torch device {str(device)!r} has no Warp equivalent (use 'cpu' or 'cuda:N')")


def get_device(device) -> wp.Device:
    """Resolve a device to a Warp device, or raise ``ValueError`` naming it.

    ``device``: ``None`` (:func:`default_device`), a name (``"cpu"``, ``"cuda:0"``, ``"cuda"``: Warp's current
    CUDA device), a ``wp.Device``, or a ``torch.device`` (``torch.device("cuda")`` is torch's current CUDA device).
    """
    init()
    if device is None:
        return wp.get_device()
    ident = _device_ident(device)
    try:
        return wp.get_device(ident)
    except (RuntimeError, ValueError, TypeError, AttributeError):
        have = [str(d) for d in wp.get_devices()]
        raise ValueError(f"device: unknown or unavailable device {device!r} (have {have})") from None


def vec_type(inner: tuple[int, ...], scalar) -> type:
    """The element type for trailing dims ``inner``: Warp's named types (vec4f, mat44d, ...) where they exist."""
    if len(inner) == 0:
        return scalar
    sfx = {wp.float32: "f", wp.float64: "d"}.get(scalar)
    if len(inner) == 1:
        named = getattr(wp, f"vec{inner[0]}{sfx}", None) if sfx else None
        return named or wp.types.vector(inner[0], scalar)
    if len(inner) == 2:
        named = getattr(wp, f"mat{inner[0]}{inner[1]}{sfx}", None) if sfx else None
        return named or wp.types.matrix(inner, scalar)
    raise ValueError(f"unsupported inner shape {inner}")


@dataclass
class _Arg:
    name: str
    value: Any
    kind: str  # python | numpy | warp | torch | jax | dlpack
    shape: tuple[int, ...]
    dtype: np.dtype
    host: np.ndarray | None = None  # host data (numpy / python) not yet placed on a device
    dev: wp.array | None = None  # scalar-typed device array, shape == self.shape
    device: str | None = None  # device of device-resident data
    vec_typed: bool = False  # the caller's wp.array had a vector/matrix dtype
    module: str | None = None  # producer module, for dlpack return
    inner: tuple[int, ...] = field(default_factory=tuple)
    strides: tuple[int, ...] | None = None  # byte strides of ``shape`` (dev may be a flat copy: Warp has <= 4 dims)
    keep_int: bool = False  # an integer argument that stays integer (allow_int); others are cast to the float dtype

    @property
    def batch(self) -> tuple[int, ...]:
        return self.shape[: len(self.shape) - len(self.inner)]


def _scalar_view(a: wp.array) -> tuple[wp.array, bool]:
    """A scalar-typed view of a vector- or matrix-typed wp.array (shape gains the inner dims)."""
    dt = a.dtype
    if not wp.types.type_is_vector(dt) and not wp.types.type_is_matrix(dt):
        return a, False
    inner = tuple(dt._shape_)
    scalar = dt._wp_scalar_type_
    ss = wp.types.type_size_in_bytes(scalar)
    inner_strides = (ss,) if len(inner) == 1 else (inner[1] * ss, ss)
    v = wp.array(
        ptr=a.ptr, dtype=scalar, shape=tuple(a.shape) + inner, strides=tuple(a.strides) + inner_strides,
        device=a.device, copy=False,
    )
    v._ref = a  # keep the owner alive
    return v, True


def _np_dtype_of_wp(a: wp.array) -> np.dtype:
    return np.dtype(wp.dtype_to_numpy(a.dtype))


#: the largest integer magnitude each float dtype holds exactly, with every integer below it
_EXACT_INT = {np.dtype(np.float32): 2**24, np.dtype(np.float64): 2**53}


def check_exact_int(name: str, host: np.ndarray, dtype) -> None:
    """Raise ``TypeError`` unless every value of the integer array ``host`` converts exactly to float ``dtype``."""
    dt = np.dtype(dtype)
    lim = _EXACT_INT[dt]
    info = np.iinfo(host.dtype)
    if info.max <= lim and info.min >= -lim or host.size == 0:
        return
    lo, hi = int(host.min()), int(host.max())  # min/max, not abs: abs(int64 min) overflows
    if hi > lim or lo < -lim:
        bad = hi if hi > lim else lo
        raise TypeError(f"{name}: {host.dtype} value {bad} does not convert exactly to {dt} (|value| <= 2**"
                        f"{lim.bit_length() - 1} does); cast it yourself if the rounding is intended")


def _device_0d(value):
    """Warp cannot wrap a 0-d device array: its one-element reshape (a view for torch and CuPy)."""
    shape = getattr(value, "shape", None)
    if shape is not None and tuple(shape) == () and hasattr(value, "reshape"):
        return value.reshape(1), True
    return value, False


def read_arg(name: str, value, inner: Sequence[int | None] = (), *, allow_int: bool = False) -> _Arg:
    """Classify one argument and check its inner (trailing) dimensions; nothing is copied yet.

    ``inner`` lists the required trailing dimensions, ``None`` for any size. With ``allow_int`` an integer
    array keeps its dtype; without it, a host integer array is accepted when float64 holds its values exactly
    (the computation dtype is checked again in :class:`Call`), and an integer device array is refused.
    """
    if value is None:
        raise TypeError(f"{name}: expected an array, got None")
    init()  # wp.from_torch / from_dlpack need Warp's runtime
    mod = type(value).__module__.split(".")[0]
    if isinstance(value, wp.array):
        dev, vec = _scalar_view(value)
        arg = _Arg(name, value, "warp", tuple(dev.shape), _np_dtype_of_wp(dev), dev=dev, device=str(dev.device),
                   vec_typed=vec)
    elif isinstance(value, np.ndarray):
        host = value if value.dtype.isnative else value.astype(value.dtype.newbyteorder("="))
        arg = _Arg(name, value, "numpy", value.shape, host.dtype, host=host)
    elif mod == "torch":
        if value.requires_grad:
            import torch

            if torch.is_grad_enabled():
                raise NotDifferentiableError(
                    f"{name} requires grad, and this function is forward-only (the differentiable ones: boost, "
                    f"boost_matrix, rotation4d, rotate4d, transform, projection): pass {name}.detach() (or call under "
                    f"torch.no_grad())")
            value = value.detach()
        src, zero_d = _device_0d(value)
        dev, _ = _scalar_view(wp.from_torch(src))
        arg = _Arg(name, value, "torch", () if zero_d else tuple(dev.shape), _np_dtype_of_wp(dev), dev=dev,
                   device=str(dev.device), module="torch")
    elif hasattr(value, "__dlpack__"):
        src, zero_d = _device_0d(value)
        dev, _ = _scalar_view(wp.from_dlpack(src))
        kind = "jax" if mod in ("jax", "jaxlib") else "dlpack"
        arg = _Arg(name, value, kind, () if zero_d else tuple(dev.shape), _np_dtype_of_wp(dev), dev=dev,
                   device=str(dev.device), module="jax" if kind == "jax" else mod)
    elif hasattr(value, "__cuda_array_interface__"):
        src, zero_d = _device_0d(value)
        dev, _ = _scalar_view(wp.array(src, copy=False))
        arg = _Arg(name, value, "dlpack", () if zero_d else tuple(dev.shape), _np_dtype_of_wp(dev), dev=dev,
                   device=str(dev.device), module=mod)
    else:
        try:
            host = np.asarray(value)
        except (TypeError, ValueError) as e:
            raise TypeError(f"{name}: cannot read {type(value).__name__} as an array ({e})") from None
        if host.dtype == object or host.dtype.kind not in "biuf":
            raise TypeError(f"{name}: expected numbers, got {type(value).__name__} of dtype {host.dtype}")
        arg = _Arg(name, value, "python", host.shape, host.dtype, host=host)

    if arg.kind != "python" and arg.dtype.kind != "f":
        if arg.dtype.kind in "iu" and allow_int:
            arg.keep_int = True
        elif arg.dtype.kind in "iu" and arg.host is not None:
            check_exact_int(name, arg.host, np.float64)
        else:
            where = " (device arrays are not converted)" if arg.dev is not None and arg.dtype.kind in "iu" else ""
            raise TypeError(f"{name}: expected a float32 or float64 array, got dtype {arg.dtype}{where}")
    if arg.dtype.kind == "f" and arg.dtype not in FLOAT_DTYPES:
        raise TypeError(f"{name}: expected float32 or float64, got {arg.dtype}")
    n = len(inner)
    if n:
        got = arg.shape[-n:] if len(arg.shape) >= n else arg.shape
        ok = len(arg.shape) >= n and all(w is None or w == g for w, g in zip(inner, got, strict=True))
        if not ok:
            want = "(..., " + ", ".join("N" if w is None else str(w) for w in inner) + ")"
            raise ValueError(f"{name}: expected shape {want}, got {arg.shape}")
        arg.inner = tuple(arg.shape[-n:])
    return arg


def broadcast_batch(args: Sequence[_Arg]) -> tuple[int, ...]:
    """The broadcast of the arguments' batch shapes, or ``ValueError`` naming them."""
    try:
        return tuple(np.broadcast_shapes(*[a.batch for a in args]))
    except ValueError:
        desc = ", ".join(f"{a.name} {a.batch}" for a in args)
        raise ValueError(f"batch shapes do not broadcast: {desc}") from None


def _coalesce(batch: tuple[int, ...], strides: list[tuple[int, ...]]) -> tuple[tuple[int, ...], list[tuple[int, ...]]]:
    """Drop size-1 dimensions and merge neighbours that are contiguous in every operand (C order kept)."""
    dims = [i for i, n in enumerate(batch) if n != 1]
    shape = [batch[i] for i in dims]
    st = [[s[i] for i in dims] for s in strides]
    i = len(shape) - 2
    while i >= 0:
        if all(s[i] == s[i + 1] * shape[i + 1] for s in st):
            shape[i] *= shape[i + 1]
            del shape[i + 1]
            for s in st:
                s[i] = s[i + 1]
                del s[i + 1]
        i -= 1
    return tuple(shape), [tuple(s) for s in st]


def resolve_device(device, args) -> wp.Device:
    """The launch device for ``args`` (see the module rules), or ``ValueError`` naming the arguments."""
    resident = [(a.name, a.device) for a in args if a.device is not None]
    if device is None:
        devs = {d for _, d in resident}
        if len(devs) > 1:
            desc = ", ".join(f"{n} on {d}" for n, d in resident)
            raise ValueError(f"arguments are on different devices: {desc}")
        return get_device(devs.pop() if devs else None)
    dev = get_device(device)
    for n, d in resident:
        if d != str(dev):
            raise ValueError(f"{n}: is on {d}, but device={str(dev)!r} was asked for (no silent copies)")
    return dev


class Image:
    """A uint8 (or integer) image argument as one flat, contiguous byte array on the launch device.

    ``shape`` is the caller's shape; ``flat`` a 1-D ``wp.array`` of ``prod(shape)`` elements (a view of the
    caller's memory where it is contiguous and on the device, else a copy). ``result(arr, shape)`` returns a
    flat device array in the caller's kind.
    """

    def __init__(self, name: str, value, *, device=None, ndims=(3,), channels=(1, 3, 4), dtypes=(np.uint8,),
                 allow_2d: bool = False):
        a = read_arg(name, value, (), allow_int=True)
        if a.kind == "python":
            raise TypeError(f"{name}: expected an image array, got {type(value).__name__}")
        if a.dtype not in [np.dtype(d) for d in dtypes]:
            names = "/".join(np.dtype(d).name for d in dtypes)
            hint = " (convert floats in [0, 1] with (x * 255).round().clip(0, 255).astype(np.uint8))" \
                if a.dtype.kind == "f" and np.dtype(np.uint8) in [np.dtype(d) for d in dtypes] else ""
            raise TypeError(f"{name}: expected a {names} image, got dtype {a.dtype}{hint}")
        shape = tuple(a.shape)
        if allow_2d and len(shape) == min(ndims) - 1:
            shape = shape + (1,)
        if len(shape) not in ndims:
            want = " or ".join({3: "(H, W, C)", 4: "(T, H, W, C)", 2: "(H, W)"}.get(n, f"{n}-d") for n in ndims)
            raise ValueError(f"{name}: expected shape {want}, got {tuple(a.shape)}")
        if channels and shape[-1] not in channels:
            raise ValueError(f"{name}: expected {channels} channels in the last dimension, got {shape[-1]} "
                             f"(shape {tuple(a.shape)})")
        if 0 in shape:
            raise ValueError(f"{name}: empty image of shape {tuple(a.shape)}")
        self.name, self.arg, self.shape, self.kind = name, a, shape, a.kind
        self.device = resolve_device(device, [a])
        self.dtype = a.dtype
        n = int(np.prod(shape))
        if a.dev is not None:
            dev = a.dev if a.dev.is_contiguous else a.dev.contiguous()
            self.flat = dev.reshape((n,))
        else:
            host = np.ascontiguousarray(a.host)
            self.host = host
            if self.device.is_cpu:
                self.flat = wp.array(host.reshape(n), dtype=wp_scalar(a.dtype), device=self.device, copy=False)
            else:
                self.flat = wp.array(host.reshape(n), dtype=wp_scalar(a.dtype), device=self.device)
        self.size = n

    def empty(self, shape, dtype=np.uint8, out=None) -> tuple[wp.array, Any]:
        """A flat output of ``prod(shape)`` elements and the function returning it in the caller's kind.

        With ``out`` (an array of exactly ``shape`` and ``dtype`` on the launch device, contiguous) the kernel
        writes into it and ``out`` itself is returned.
        """
        n = int(np.prod(shape))
        dt = np.dtype(dtype)
        if out is not None:
            o = read_out("out", out)
            if tuple(o.shape) != tuple(shape):
                raise ValueError(f"out: expected shape {tuple(shape)}, got {tuple(o.shape)}")
            if o.dtype != dt:
                raise TypeError(f"out: expected dtype {dt}, got {o.dtype}")
            if o.kind == "numpy":
                if not (o.host.flags.c_contiguous and o.host.flags.writeable):
                    raise ValueError("out: must be a writeable C-contiguous array")
                if self.device.is_cpu:
                    return wp.array(o.host.reshape(n), dtype=wp_scalar(dt), device=self.device, copy=False), \
                        lambda: out
                dev = wp.empty(n, dtype=wp_scalar(dt), device=self.device)

                def ret():
                    out[...] = dev.numpy().reshape(shape)
                    return out
                return dev, ret
            if o.kind == "python":
                raise TypeError(f"out: must be an array, got {type(out).__name__}")
            if o.device != str(self.device):
                raise ValueError(f"out: is on {o.device}, expected {self.device}")
            if not o.dev.is_contiguous:
                raise ValueError("out: must be contiguous")
            return o.dev.reshape((n,)), lambda: out
        if self.kind in ("numpy",) and self.device.is_cpu:
            host = np.empty(shape, dtype=dt)
            return wp.array(host.reshape(n), dtype=wp_scalar(dt), device=self.device, copy=False), lambda: host
        dev = wp.empty(n, dtype=wp_scalar(dt), device=self.device)
        return dev, lambda: self.wrap(dev, shape)

    def wrap(self, dev: wp.array, shape):
        """A device array (any shape) reshaped to ``shape`` in the caller's kind."""
        shaped = dev.reshape(tuple(shape))
        if self.kind == "numpy":
            return shaped.numpy()
        if self.kind == "warp":
            return shaped
        if self.kind == "torch":
            return wp.to_torch(shaped)
        if self.kind == "jax":
            return _to_jax(shaped)
        mod = sys.modules.get(self.arg.module or "")
        return mod.from_dlpack(shaped) if mod is not None and hasattr(mod, "from_dlpack") else shaped


def read_out(name: str, out) -> _Arg:
    """Read an ``out=`` argument: like :func:`read_arg`, but it must be written in place, so no copies."""
    if isinstance(out, np.ndarray) and not out.dtype.isnative:
        raise TypeError(f"{name}: byte order of dtype {out.dtype.str!r} is not native; pass a native-order array")
    o = read_arg(name, out, (), allow_int=True)
    if o.kind == "jax":
        raise TypeError(f"{name}: JAX arrays are immutable and cannot be written in place; leave out=None")
    return o


def _to_jax(dev: wp.array):
    """A Warp array as a JAX array on the same device, without a copy (JAX's DLPack import)."""
    import jax.dlpack

    return jax.dlpack.from_dlpack(dev)


def row_launch(kernel, n: int, row: int, inputs, device) -> None:
    """Launch a flat row kernel over ``n`` elements, whose last three arguments are ``start``, ``n`` and ``chunk``:
    thread t covers elements ``[start + t * chunk, min(start + (t + 1) * chunk, n))``.

    CPU: rows of ``row`` elements a thread, the rows split into :func:`relvis_warp.parallel.bands` launched side by
    side on the package's thread pool (every band writes its own elements: the result does not depend on the
    thread count). CUDA: one element a thread, one launch."""
    if n == 0:
        return
    dev = get_device(device)
    if not dev.is_cpu:
        wp.launch(kernel, dim=n, inputs=[*inputs, 0, n, 1], device=dev)
        return
    chunk = max(1, row)
    rows = (n + chunk - 1) // chunk
    parts = parallel.bands(rows)
    if len(parts) > 1:
        parallel.ensure_loaded(kernel, dev)
    parallel.run([partial(wp.launch, kernel, dim=r1 - r0, inputs=[*inputs, r0 * chunk, n, chunk], device=dev)
                  for r0, r1 in parts])


class Output:
    """An output allocated (or supplied through ``out=``) by :meth:`Call.output`."""

    def __init__(self, call: Call, name: str, dev: wp.array, inner: tuple[int, ...], ret):
        self.call, self.name, self.dev, self.inner, self._ret = call, name, dev, inner, ret

    def result(self):
        """The output in the kind of the call's primary argument."""
        return self._ret()


class Call:
    """One call of a public function: its arguments on one device, with one float dtype and batch shape.

    ``args`` maps names to ``(value, inner)``; the primary (``primary``, else the first argument that
    is an array rather than a Python number) gives the results their kind and dtype.
    """

    def __init__(self, device, args: dict[str, tuple[Any, Sequence[int | None]]], *, dtype=None, allow_int=(),
                 primary: str | None = None):
        init()
        self.args: dict[str, _Arg] = {
            k: read_arg(k, v, inner, allow_int=k in allow_int) for k, (v, inner) in args.items()
        }
        arrays = [a for a in self.args.values() if a.kind != "python"]
        first = arrays[0] if arrays else next(iter(self.args.values()))
        self.primary = self.args[primary] if primary else first
        self.device = self._resolve_device(device)
        self.dtype = self._resolve_dtype(dtype)
        for a in self.args.values():
            self._place(a)
        self.batch = broadcast_batch(list(self.args.values()))
        self.size = int(np.prod(self.batch)) if self.batch else 1
        self._dim = None
        self._views: dict[str, wp.array] = {}

    # -- resolution -------------------------------------------------------------------------------
    def _resolve_device(self, device) -> wp.Device:
        return resolve_device(device, self.args.values())

    def _resolve_dtype(self, dtype) -> np.dtype:
        if dtype is not None:
            dt = np.dtype(dtype)
        elif self.primary.kind != "python" and self.primary.dtype.kind == "f":
            dt = self.primary.dtype
        else:
            # an integer or Python-number primary: the first float array fixes the dtype, else float64
            floats = [a.dtype for a in self.args.values() if a.kind != "python" and a.dtype.kind == "f"]
            dt = floats[0] if floats else np.dtype(np.float64)
        if dt not in FLOAT_DTYPES:
            raise TypeError(f"dtype: expected float32 or float64, got {dt}")
        return dt

    def _place(self, a: _Arg):
        want = a.dtype if a.keep_int else self.dtype
        if a.kind == "numpy" and a.dtype.kind in "iu" and not a.keep_int:
            check_exact_int(a.name, a.host, want)
        if a.dev is not None:
            if a.dtype != want:
                raise TypeError(f"{a.name}: dtype {a.dtype} does not match {want} of {self.primary.name} "
                                f"(device arrays are not converted)")
            if not _inner_contiguous(a.dev, len(a.inner)):
                a.dev = a.dev.contiguous()
            a.strides = tuple(a.dev.strides)
            return
        host = a.host if a.host.dtype == want else a.host.astype(want)
        if self.device.is_cpu and 0 < host.ndim <= 4 and _np_inner_contiguous(host, len(a.inner)) \
                and min(host.strides) >= 0:
            # zero-copy view of the caller's memory, strides and all
            a.host = host
            a.dev = wp.array(host, dtype=wp_scalar(want), device=self.device, copy=False)
            a.strides = tuple(a.dev.strides)
            return
        # contiguous; flat where Warp cannot hold the shape (more than 4 dims; a 0-d value travels as one element)
        host = np.ascontiguousarray(host).reshape(host.shape)  # ascontiguousarray makes 0-d arrays 1-d
        a.host = host
        arr = host if 1 <= host.ndim <= 4 else host.reshape(-1) if host.ndim else host.reshape(1)
        a.dev = wp.array(arr, dtype=wp_scalar(want), device=self.device, copy=not self.device.is_cpu)
        a.strides = _c_strides(host.shape, host.itemsize)

    # -- launch geometry --------------------------------------------------------------------------
    def _strides(self, a: _Arg) -> tuple[int, ...]:
        nb = len(self.batch)
        ab = a.batch
        st = tuple(a.strides[: len(ab)])
        full = [0] * nb
        for i in range(len(ab)):
            j = nb - len(ab) + i
            full[j] = 0 if ab[i] == 1 and self.batch[j] != 1 else st[i]
        return tuple(full)

    @property
    def dim(self) -> tuple[int, int, int, int]:
        """The 4-D launch dimension (after merging contiguous batch dimensions)."""
        if self._dim is None:
            names = list(self.args)
            strides = [self._strides(self.args[n]) for n in names]
            # an output is C-contiguous over the batch; include it so merges keep it valid
            c = [0] * len(self.batch)
            acc = 1
            for i in reversed(range(len(self.batch))):
                c[i] = acc
                acc *= self.batch[i]
            shape, merged = _coalesce(self.batch, strides + [tuple(c)])
            if len(shape) > 4:
                raise ValueError(f"batch {self.batch}: more than 4 batch dimensions remain after merging contiguous "
                                 f"ones; pass contiguous arrays")
            self._merged_shape = shape
            self._merged = dict(zip(names, merged[:-1], strict=True))
            self._dim = (1,) * (4 - len(shape)) + tuple(shape)
        return self._dim

    def view(self, name: str) -> wp.array:
        """A 4-D view of an argument broadcast over the launch batch, typed as vector/matrix/scalar."""
        if name not in self._views:
            a = self.args[name]
            dim = self.dim
            merged = self._merged[name]
            pad = 4 - len(merged)
            strides = (0,) * pad + tuple(merged)
            inner = a.inner
            el = vec_type(inner, a.dev.dtype)
            v = wp.array(ptr=a.dev.ptr, dtype=el, shape=dim, strides=strides, device=self.device, copy=False)
            v._ref = a.dev
            self._views[name] = v
        return self._views[name]

    def own_view(self, name: str) -> tuple[wp.array, tuple[int, ...]]:
        """A 4-D view of one argument over its own batch (not broadcast), and that batch shape."""
        a = self.args[name]
        nb = len(a.batch)
        st = tuple(a.strides[:nb])
        shape, (merged,) = _coalesce(a.batch, [st])
        if len(shape) > 4:
            a.dev = a.dev.contiguous()
            a.strides = _c_strides(a.shape, wp.types.type_size_in_bytes(a.dev.dtype))
            shape, (merged,) = _coalesce(a.batch, [tuple(a.strides[:nb])])
        dim = (1,) * (4 - len(shape)) + tuple(shape)
        strides = (0,) * (4 - len(shape)) + tuple(merged)
        el = vec_type(a.inner, a.dev.dtype)
        v = wp.array(ptr=a.dev.ptr, dtype=el, shape=dim, strides=strides, device=self.device, copy=False)
        v._ref = a.dev
        return v, dim

    def output(self, inner: Sequence[int] = (), *, dtype=None, out=None, name: str = "out",
               batch: tuple[int, ...] | None = None) -> Output:
        """Allocate an output of shape ``batch + inner`` (or check the caller's ``out``) and its 4-D view."""
        inner = tuple(inner)
        dt = np.dtype(dtype) if dtype is not None else self.dtype
        batch = self.batch if batch is None else tuple(batch)
        shape = batch + inner
        el = vec_type(inner, wp_scalar(dt))
        if out is not None:
            o = read_out(name, out)
            if o.shape != shape:
                raise ValueError(f"{name}: expected shape {shape}, got {o.shape}")
            if o.dtype != dt:
                raise TypeError(f"{name}: expected dtype {dt}, got {o.dtype}")
            if o.kind == "python":
                raise TypeError(f"{name}: must be an array, got {type(out).__name__}")
            if o.kind == "numpy":
                if not o.host.flags.c_contiguous or not o.host.flags.writeable:
                    raise ValueError(f"{name}: must be a writeable C-contiguous array")
                if self.device.is_cpu:
                    dev = wp.array(o.host, dtype=wp_scalar(dt), device=self.device, copy=False)

                    def ret(out=out):
                        return out
                else:
                    dev = _flat_empty(shape, dt, self.device)

                    def ret(out=out, dev=dev):
                        out[...] = dev.numpy().reshape(-1)[: out.size].reshape(out.shape)
                        return out
            else:
                if o.device != str(self.device):
                    raise ValueError(f"{name}: is on {o.device}, expected {self.device}")
                if not o.dev.is_contiguous:
                    raise ValueError(f"{name}: must be contiguous")
                dev = o.dev

                def ret(out=out):
                    return out
        else:
            p = self.primary
            if p.kind in ("numpy", "python") and self.device.is_cpu and int(np.prod(shape)):
                host = np.empty(shape, dtype=dt)
                dev = wp.array(host if len(shape) <= 4 else host.reshape(-1), dtype=wp_scalar(dt), device=self.device,
                               copy=False)

                def ret(host=host):
                    return host
            else:
                dev = _flat_empty(shape, dt, self.device)
                ret = _returner(p, dev, shape, inner, el)
        view = None
        if batch == self.batch:
            view = contiguous_view(dev, self.dim, el, self.device)
        out_obj = Output(self, name, dev, inner, ret)
        out_obj.view = view
        return out_obj

    def launch(self, kernel, inputs: Sequence, dim=None, *, bands: bool = False):
        """Launch an element kernel (one thread per batch element; skipped for an empty batch).

        ``bands=True`` (for a kernel that indexes its batch arrays by ``wp.tid()`` only, never by a flat index built
        from their shapes): on the CPU the batch is split into bands launched side by side (:func:`launch_bands`).
        """
        dim = self.dim if dim is None else dim
        if int(np.prod(dim)) == 0:
            return
        if bands and self.device.is_cpu and tuple(dim) == tuple(self.dim):
            launch_bands(kernel, dim, inputs, self.device, rows=False)
            return
        wp.launch(kernel, dim=dim, inputs=list(inputs), device=self.device)

    def launch_rows(self, kernel, inputs: Sequence, gpu_chunk: int = 1):
        """Launch a row kernel, whose last argument is ``chunk`` and whose threads loop over ``chunk`` elements.

        Warp's CPU backend runs a launch on one thread with a per-thread call overhead, so there each
        thread takes a whole row of the innermost (merged) dimension, and the rows (or, for few long rows, pieces
        of them) are split into bands launched side by side on the package's thread pool (:func:`launch_bands`:
        the same values for any thread count). On CUDA each thread takes ``gpu_chunk`` consecutive elements (1
        unless a kernel amortises per-thread set-up over a few), in one launch.
        """
        d = self.dim
        if int(np.prod(d)) == 0:
            return
        if self.device.is_cpu:
            # bands side by side on the package's thread pool (launch_bands): one launch per band
            launch_bands(kernel, d, inputs, self.device, rows=True)
            return
        chunk = max(1, int(gpu_chunk))
        dim = (d[0], d[1], d[2], (d[3] + chunk - 1) // chunk)
        wp.launch(kernel, dim=dim, inputs=[*inputs, chunk], device=self.device)

    def broadcast_in_rows(self, name: str) -> bool:
        """True when argument ``name`` is constant along the innermost launch dimension (stride 0 there)."""
        v = self.view(name)
        return v.strides[3] == 0 or v.shape[3] == 1


#: fewest batch elements a CPU band gets (:func:`launch_bands`): a band launch costs tens of microseconds in Python
BAND_MIN_ELEMENTS = 1 << 14


def _band_view(a: wp.array, axis: int, start: int, stop: int) -> wp.array:
    """Elements ``[start, stop)`` along ``axis`` of the 4-D view ``a`` (a stride-0 axis keeps its pointer)."""
    shape = list(a.shape)
    shape[axis] = stop - start
    v = wp.array(ptr=a.ptr + start * a.strides[axis], dtype=a.dtype, shape=tuple(shape), strides=a.strides,
                 device=a.device, copy=False)
    v._ref = a
    return v


def launch_bands(kernel, dim, inputs: Sequence, device, *, rows: bool) -> None:
    """Launch a 4-D batch kernel on the CPU as bands run side by side on the package's thread pool.

    ``dim`` is the batch ``(d0, d1, d2, d3)``. Every ``wp.array`` input of shape ``dim`` (the :meth:`Call.view`
    views and outputs, broadcast axes at stride 0) is cut along one axis, the same for all; other inputs pass as
    they are. So the kernel must index those arrays by ``wp.tid()`` (and its row) only, never by a flat index
    built from their shapes. ``rows=False``: an element kernel, one thread per element. ``rows=True``: a row
    kernel (:meth:`Call.launch_rows`), launched over ``(d0, d1, d2, 1)`` with ``chunk``, the band's row length,
    appended to ``inputs``; a row then never has fewer than 2 elements unless ``d3`` has (row kernels may take a
    per-row path, such as forming one matrix, only for longer rows: a band must not change which path runs).

    The cut is along the largest outer axis when it splits evenly enough (at least 4 items a band), else along
    ``d3``; bands have at least :data:`BAND_MIN_ELEMENTS` elements, at most
    :func:`relvis_warp.parallel.cpu_threads` of them. Every element is written by exactly the same arithmetic as
    in one launch, so results do not depend on the thread count, bit for bit.
    """
    d = tuple(int(v) for v in dim)
    total = int(np.prod(d))
    if total == 0:
        return
    parts = min(parallel.cpu_threads(), max(1, total // max(1, BAND_MIN_ELEMENTS)))
    outer = max(range(3), key=lambda i: d[i])
    if parts > 1 and d[outer] < 4 * parts and d[3] >= 2 * parts:
        axis, cuts = 3, parallel.bands(d[3], parts, min_size=2 if rows else 1)
    else:
        axis, cuts = outer, parallel.bands(d[outer], parts)

    def band_args(s: int, e: int) -> tuple[tuple[int, ...], list]:
        if len(cuts) == 1:
            bd, args = d, list(inputs)
        else:
            bd = d[:axis] + (e - s,) + d[axis + 1:]
            args = [_band_view(a, axis, s, e) if isinstance(a, wp.array) and a.ndim == 4 and tuple(a.shape) == d
                    else a for a in inputs]
        if rows:
            return (bd[0], bd[1], bd[2], 1), [*args, bd[3]]
        return bd, args

    launches = [band_args(s, e) for s, e in cuts]
    if len(launches) > 1:
        parallel.ensure_loaded(kernel, device)  # a module is loaded on this thread, never by several bands at once
    parallel.run([partial(wp.launch, kernel, dim=bd, inputs=args, device=device) for bd, args in launches])


def _flat_empty(shape, dt, device) -> wp.array:
    """A device allocation for ``shape``: shaped where Warp can hold it (1 to 4 dims), else flat (0-d: one element)."""
    if 1 <= len(shape) <= 4:
        return wp.empty(tuple(shape), dtype=wp_scalar(dt), device=device)
    return wp.empty(max(int(np.prod(shape)), 1), dtype=wp_scalar(dt), device=device)


def _c_strides(shape, itemsize: int) -> tuple[int, ...]:
    st, acc = [], itemsize
    for n in reversed(shape):
        st.append(acc)
        acc *= max(int(n), 1)
    return tuple(reversed(st))


def _returner(p: _Arg, dev: wp.array, shape, inner, el):
    """How a flat device result goes back in the primary argument's kind, shaped ``shape``."""
    size = int(np.prod(shape))
    if p.kind in ("numpy", "python"):
        return lambda: dev.numpy().reshape(-1)[:size].reshape(shape)
    if p.kind == "warp":
        batch = shape[: len(shape) - len(inner)]
        if p.vec_typed and inner and len(inner) <= 2 and 0 < len(batch) <= 4:
            v = wp.array(ptr=dev.ptr, dtype=el, shape=batch, device=dev.device, copy=False)
            v._ref = dev
            return lambda: v
        if 0 < len(shape) <= 4:
            return lambda: dev.reshape(shape)
        if len(shape) > 4 and 0 < len(batch) <= 4 and len(inner) <= 2:
            # more dims than a wp.array holds: the trailing ones become a vector or matrix element type
            v = wp.array(ptr=dev.ptr, dtype=el, shape=batch, device=dev.device, copy=False)
            v._ref = dev
            return lambda: v
        return lambda: dev  # 0-d: a one-element array
    if p.kind == "torch":
        return lambda: wp.to_torch(dev).reshape(-1)[:size].reshape(shape)
    if p.kind == "jax":
        return lambda: _to_jax(dev).reshape(-1)[:size].reshape(shape)
    mod = sys.modules.get(p.module or "")
    if mod is not None and hasattr(mod, "from_dlpack"):
        return lambda: mod.from_dlpack(dev).reshape(-1)[:size].reshape(shape)
    return (lambda: dev.reshape(shape)) if 0 < len(shape) <= 4 else (lambda: dev)


def contiguous_view(dev: wp.array, dim, el, device) -> wp.array:
    itemsize = wp.types.type_size_in_bytes(el)
    strides = [0, 0, 0, 0]
    acc = itemsize
    for i in reversed(range(4)):
        strides[i] = acc if dim[i] != 1 else 0
        acc *= dim[i]
    v = wp.array(ptr=dev.ptr, dtype=el, shape=tuple(dim), strides=tuple(strides), device=device, copy=False)
    v._ref = dev
    return v


def _inner_contiguous(a: wp.array, n: int) -> bool:
    if n == 0:
        return True
    ss = wp.types.type_size_in_bytes(a.dtype)
    acc = ss
    for i in range(a.ndim - 1, a.ndim - 1 - n, -1):
        if a.shape[i] != 1 and a.strides[i] != acc:
            return False
        acc *= a.shape[i]
    return all(s >= 0 for s in a.strides)


def _np_inner_contiguous(a: np.ndarray, n: int) -> bool:
    if n == 0 or a.ndim == 0:
        return True
    acc = a.itemsize
    for i in range(a.ndim - 1, a.ndim - 1 - n, -1):
        if a.shape[i] != 1 and a.strides[i] != acc:
            return False
        acc *= a.shape[i]
    return True


def to_numpy(x) -> np.ndarray:
    """Any supported array as a NumPy array.

    Args:
        x: a NumPy array, ``wp.array``, torch tensor, ``__cuda_array_interface__`` / DLPack object, or Python
            numbers / nested lists.

    Returns:
        ``x`` itself for a NumPy array, else a host copy of its values (vector-typed ``wp.array`` values gain their
        inner dimensions).

    Raises:
        TypeError: ``x`` is not an array kind the package reads.

    Examples:
        >>> import numpy as np, warp as wp
        >>> import relvis_warp as rv
        >>> a = wp.array(np.arange(3, dtype=np.float32), device="cpu")
        >>> rv.to_numpy(a)
        array([0., 1., 2.], dtype=float32)
        >>> isinstance(rv.default_device(), str)
        True
    """
    if isinstance(x, np.ndarray):
        return x
    if isinstance(x, wp.array):
        return _scalar_view(x)[0].numpy()
    if type(x).__module__.split(".")[0] == "torch" and getattr(x, "requires_grad", False):
        x = x.detach()  # reading values back is not a computation: no graph to lose
    a = read_arg("x", x, allow_int=True)
    return a.host if a.host is not None else a.dev.numpy().reshape(a.shape)


# -- host-computed results ---------------------------------------------------------------------------------


def _device_array(value) -> bool:
    """Whether ``value`` is an array outside NumPy (``wp.array``, torch, CuPy, JAX, any DLPack producer)."""
    if isinstance(value, np.ndarray):
        return False
    return isinstance(value, wp.array) or hasattr(value, "__cuda_array_interface__") or hasattr(value, "__dlpack__")


def host_result(result: np.ndarray, like, *, out=None):
    """``result`` in the kind (and on the device) of ``like``, or written into ``out``.

    Args:
        result: the host result, any shape, a dtype Warp holds (float32/64, int8..64, uint8..64).
        like: the caller's primary argument. A device array (``wp.array``, torch, CuPy, JAX, DLPack) gives the
            same kind on its device (one upload); anything else (NumPy, Python data, a result object) gives NumPy.
        out: optional array to write into, of ``result``'s shape and dtype, on ``like``'s device (the host for
            host ``like``, unless ``out`` itself is a device array).
    Returns:
        ``out`` when given, else ``result`` itself (host ``like``) or a new array of ``like``'s kind.
    Raises:
        TypeError: ``out`` has another dtype, is a JAX array or is not native-endian.
        ValueError: ``out`` has another shape, is not contiguous and writable, or lies on another device.
    """
    result = np.ascontiguousarray(result)
    device_like = _device_array(like)
    if out is None and not device_like:
        return result
    if device_like:
        call = Call(None, {"like": (like, ())}, allow_int=("like",))
    else:
        # the launch device is out's (the host for NumPy out); result itself stands in for the host argument
        call = Call(read_out("out", out).device or "cpu", {"like": (result, ())}, allow_int=("like",))
    o = call.output((), dtype=result.dtype, out=out, batch=result.shape)
    if result.size:
        src = wp.array(result.reshape(o.dev.shape), dtype=wp_scalar(result.dtype), device="cpu")
        wp.copy(o.dev, src)
    return o.result()
