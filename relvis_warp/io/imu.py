"""IMU logs: one in-memory layout, :class:`ImuLog`, and readers for the recording formats the project meets.

After loading, every log is SI with int64 nanosecond timestamps (docs/conventions.md, "Units and layout"):
``t_ns`` strictly increasing, ``gyro`` in rad/s, ``accel`` in m/s^2 (gravity included, as recorded), ``mag``
in tesla, each ``(N, 3)`` float64 or ``None`` when the file has no such sensor.

Formats (:func:`read_imu` dispatches on ``format``; ``"auto"`` looks at the header, or reads ``"csv"`` when
``columns`` are given; :func:`parse_columns` / :func:`parse_units` read the command line's ``key=value,...``):

* ``"asl"`` (alias ``"euroc"``): the ASL/EuRoC ``imu0/data.csv`` layout,
  ``#timestamp [ns],w_RS_S_x [rad s^-1],...,a_RS_S_z [m s^-2]`` (:func:`read_asl_imu`).
* ``"phone"``: the phone-walk layout, ``timestamp_ns,gyro_x_rad_s,...,accel_z_m_s2`` (:func:`read_phone_imu`).
* ``"xio"``: x-io Fusion CSV, ``Time (s)``, gyroscope deg/s, accelerometer g, magnetometer uT
  (:func:`read_xio_imu`; converted with g = 9.80665 m/s^2).
* ``"csv"``: any CSV with named columns and declared units (:func:`read_csv_imu`).

Policies for bad input (each tested in tests/test_imu.py). Errors are :class:`~relvis_warp.errors.InputError`
with a one-line message naming the file (and line, column and value where there is one); repairs warn with a
:class:`~relvis_warp.errors.RelvisWarning` and are counted in ``provenance``:

* missing file, a directory, a file that is not UTF-8 text, malformed CSV: error.
* an empty file, or a header with no data rows: error.
* missing columns: error naming every missing column (and the header found).
* a cell that is not a number: error naming file, line, column and value. An empty cell, ``nan`` or ``inf``
  is a missing value, not an error.
* rows with a missing or non-finite value in a used column: dropped, warned, ``rows_dropped_nan``.
* a row with the wrong number of fields: error, except a short *last* row (a recording cut off mid-write),
  which is dropped with a warning (``rows_dropped_truncated``). Extra empty trailing fields are ignored.
* timestamps out of order: stable sort by time, warned, ``rows_sorted`` (rows that changed position).
* repeated timestamps (after sorting): the first row in file order is kept, later ones dropped, warned,
  ``rows_dropped_duplicate``.
* an unknown format or unit name: error listing the known ones.

Sensors that hold their value between updates (x-io's magnetometer updates at about 20 Hz in a 100 Hz log)
are kept as recorded: no rows are dropped; ``provenance["updates"][sensor]`` gives the measured update rate
and the fraction of rows that repeat the previous row, and ``provenance["notes"]`` says so in words.

Files are read by :func:`relvis_warp.io.table.read_table` (the CSV rules, line numbers and reading-level errors
are its own). Timestamps are parsed exactly (decimal strings to integer nanoseconds, no float64 round trip), so
epoch nanoseconds (ASL/EuRoC) and decimal seconds (x-io) keep every digit. A 100k-row, 7-column file reads in about
0.1 s with pyarrow's CSV reader (the ``stream`` extra) and 0.5 s without (the csv module and one ``float()`` per
cell); a slower per-cell path only runs to locate a bad cell.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError, warn
from .table import TIME_UNITS, Table, read_header, read_table

__all__ = [
    "AXES",
    "FORMATS",
    "SENSORS",
    "STANDARD_GRAVITY",
    "ImuLog",
    "detect_imu_format",
    "expand_axes",
    "parse_columns",
    "parse_units",
    "read_asl_imu",
    "read_csv_imu",
    "read_imu",
    "read_phone_imu",
    "read_xio_imu",
]

SENSORS = ("gyro", "accel", "mag")
"""Sensor names, in the order :attr:`ImuLog.axes` lists them."""

AXES = tuple(f"{s}_{a}" for s in SENSORS for a in "xyz")
"""Every axis name :meth:`ImuLog.stack` knows: ``gyro_x`` ... ``mag_z``."""

FORMATS = ("asl", "phone", "xio", "csv")
"""The format names :func:`read_imu` takes (plus ``"auto"`` and the alias ``"euroc"`` for ``"asl"``)."""

STANDARD_GRAVITY = 9.80665
"""m/s^2 per g (the standard gravity, exact by definition), used for accelerometers that log in g."""

SENSOR_UNITS = {
    "gyro": {"rad/s": 1.0, "deg/s": math.pi / 180.0},
    "accel": {"m/s^2": 1.0, "g": STANDARD_GRAVITY},
    "mag": {"T": 1.0, "mT": 1e-3, "uT": 1e-6, "nT": 1e-9, "G": 1e-4},
}
"""Sensor -> unit name -> factor to SI (rad/s, m/s^2, tesla). ``µT`` / ``μT`` are accepted for ``uT``."""

_SI = {"t": "ns", "gyro": "rad/s", "accel": "m/s^2", "mag": "T"}
_UNIT_ALIASES = {"µT": "uT", "μT": "uT", "µs": "us", "μs": "us"}


# --------------------------------------------------------------------------------------------------------------
# the layout


@dataclass(eq=False)
class ImuLog:
    """One IMU recording in SI units with int64 nanosecond timestamps.

    The constructor's arguments are the attributes of the same names.

    Args:
        t_ns: ``(N,)`` int64 timestamps, strictly increasing.
        gyro: ``(N, 3)`` float64 angular rate in rad/s, or None.
        accel: ``(N, 3)`` float64 specific force in m/s^2 (gravity included), or None.
        mag: ``(N, 3)`` float64 magnetic flux density in tesla, or None.
        provenance: where the data came from: ``path``, ``format``, ``columns`` (canonical name -> header
            name), ``units`` (as in the file), ``conversions`` (what was applied to reach SI), ``rows_read``,
            ``rows_dropped_nan``, ``rows_dropped_truncated``, ``rows_dropped_duplicate``, ``rows_sorted``,
            ``warnings`` (the messages warned), ``updates`` and ``notes`` (sensors that repeat values), and
            ``offset_ns`` / ``slice_ns`` after :meth:`with_offset` / :meth:`slice`.

    Constructing one directly validates shapes, dtypes and the time order; at least one sensor must be present.

    Raises:
        InputError: ``t_ns`` not 1-D integers or not strictly increasing, a sensor array not ``(N, 3)``, no sensor.

    Examples:
        >>> import numpy as np
        >>> from relvis_warp.io.imu import ImuLog
        >>> log = ImuLog(np.arange(5, dtype=np.int64) * 5_000_000, gyro=np.zeros((5, 3)), accel=np.ones((5, 3)))
        >>> log.sensors, log.rate_hz
        (('gyro', 'accel'), 200.0)
        >>> log.axes[:3]
        ('gyro_x', 'gyro_y', 'gyro_z')
        >>> log.stack("gyro").shape
        (5, 3)
        >>> log.slice(0, 10_000_000).t_ns.tolist()
        [0, 5000000]
    """

    t_ns: np.ndarray
    gyro: np.ndarray | None = None
    accel: np.ndarray | None = None
    mag: np.ndarray | None = None
    provenance: dict = field(default_factory=dict)

    def __post_init__(self):
        t = np.asarray(self.t_ns)
        if t.ndim != 1 or not (np.issubdtype(t.dtype, np.integer) or t.size == 0):
            raise InputError(f"ImuLog.t_ns must be a 1-D integer array of nanoseconds, got {t.dtype} {t.shape}")
        t = np.ascontiguousarray(t, dtype=np.int64)
        if t.size > 1:
            bad = np.flatnonzero(np.diff(t) <= 0)
            if bad.size:
                raise InputError(f"ImuLog.t_ns must be strictly increasing; {bad.size} steps are not, the first "
                                 f"at index {bad[0] + 1} ({t[bad[0]]} -> {t[bad[0] + 1]})")
        self.t_ns = t
        for name in SENSORS:
            v = getattr(self, name)
            if v is None:
                continue
            v = np.ascontiguousarray(v, dtype=np.float64)
            if v.shape != (t.size, 3):
                raise InputError(f"ImuLog.{name} must have shape ({t.size}, 3), got {v.shape}")
            setattr(self, name, v)
        if not self.sensors:
            raise InputError("an ImuLog needs at least one of gyro, accel, mag")
        if not isinstance(self.provenance, dict):
            self.provenance = dict(self.provenance)

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])

    def __repr__(self) -> str:
        src = self.provenance.get("path", "<memory>")
        return (f"ImuLog({len(self)} samples, {self.duration_s:.3f} s, {self.rate_hz:.1f} Hz, "
                f"sensors={self.sensors}, source={src!r})")

    @property
    def sensors(self) -> tuple[str, ...]:
        """The sensors present, in the order ``("gyro", "accel", "mag")``."""
        return tuple(s for s in SENSORS if getattr(self, s) is not None)

    @property
    def axes(self) -> tuple[str, ...]:
        """The axis names present, e.g. ``("gyro_x", ..., "accel_z")``: what :meth:`stack` takes."""
        return tuple(f"{s}_{a}" for s in self.sensors for a in "xyz")

    @property
    def duration_s(self) -> float:
        """Last minus first timestamp, in seconds (0 for fewer than two samples)."""
        return float(self.t_ns[-1] - self.t_ns[0]) / 1e9 if len(self) > 1 else 0.0

    @property
    def rate_hz(self) -> float:
        """The sample rate from the median interval between samples (NaN for fewer than two samples)."""
        if len(self) < 2:
            return float("nan")
        return 1e9 / float(np.median(np.diff(self.t_ns)))

    @property
    def time_range_ns(self) -> tuple[int, int]:
        """``(first, last)`` timestamp in nanoseconds."""
        if not len(self):
            raise InputError("an empty ImuLog has no time range")
        return int(self.t_ns[0]), int(self.t_ns[-1])

    def _derived(self, t_ns, keep, **prov) -> ImuLog:
        p = copy.deepcopy(self.provenance)
        p.update(prov)
        sel = {s: (getattr(self, s)[keep] if getattr(self, s) is not None else None) for s in SENSORS}
        return ImuLog(t_ns, provenance=p, **sel)

    def slice(self, t0_ns: int | None = None, t1_ns: int | None = None) -> ImuLog:
        """The samples with ``t0_ns <= t < t1_ns``, as a new log (provenance ``slice_ns``).

        Args:
            t0_ns: the first time kept (int ns), or None: from the start.
            t1_ns: the first time no longer kept (int ns), or None: to the end.
        Returns:
            A new :class:`ImuLog` (possibly empty).
        Raises:
            InputError: a bound that is not an integer.
        """
        lo = 0 if t0_ns is None else int(np.searchsorted(self.t_ns, _as_int(t0_ns, "t0_ns"), "left"))
        hi = len(self) if t1_ns is None else int(np.searchsorted(self.t_ns, _as_int(t1_ns, "t1_ns"), "left"))
        hi = max(hi, lo)
        return self._derived(self.t_ns[lo:hi], slice(lo, hi), slice_ns=(t0_ns, t1_ns))

    def with_offset(self, shift_ns: int) -> ImuLog:
        """A copy with ``shift_ns`` added to every timestamp (provenance ``offset_ns`` accumulates).

        With Kalibr's convention ``t_imu = t_cam + shift``, ``imu.with_offset(-shift)`` puts the log on the
        camera's clock.

        Args:
            shift_ns: integer nanoseconds.
        Returns:
            A new :class:`ImuLog`.
        Raises:
            InputError: ``shift_ns`` is not an integer.
        """
        s = _as_int(shift_ns, "shift_ns")
        return self._derived(self.t_ns + np.int64(s), slice(None),
                             offset_ns=int(self.provenance.get("offset_ns", 0)) + s)

    def stack(self, axes: Iterable[str] | str | None = None) -> np.ndarray:
        """The named axes side by side: ``(N, A)`` float64, columns in the order asked.

        Args:
            axes: axis names such as ``["accel_x", "gyro_z", "mag_x"]``; a sensor name (``"gyro"``) stands for
                its three axes; None: every axis present (:attr:`axes`).
        Returns:
            ``(N, A)`` float64, C-contiguous (a new array: the log's own data in SI units).
        Raises:
            InputError: an unknown axis name, or an axis of a sensor this log does not have.
        """
        names = expand_axes(self.axes if axes is None else axes)
        cols = []
        for name in names:
            sensor, comp = name.rsplit("_", 1)
            data = getattr(self, sensor)
            if data is None:
                src = self.provenance.get("path")
                raise InputError(f"axis {name!r} asked for, but the log has no {sensor} "
                                 f"(sensors: {', '.join(self.sensors)})", path=src)
            cols.append(data[:, "xyz".index(comp)])
        return np.ascontiguousarray(np.stack(cols, axis=1)) if cols else np.empty((len(self), 0))


def expand_axes(axes: Iterable[str] | str) -> tuple[str, ...]:
    """Validate axis names and expand sensor names (``"gyro"`` -> ``gyro_x, gyro_y, gyro_z``).

    Args:
        axes: a name or names, each a sensor (:data:`SENSORS`) or an axis (:data:`AXES`).
    Returns:
        The axis names, in the order given.
    Raises:
        InputError: an unknown name, or no name at all.
    """
    if isinstance(axes, str):
        axes = [axes]
    out = []
    for a in axes:
        if a in SENSORS:
            out.extend(f"{a}_{c}" for c in "xyz")
        elif a in AXES:
            out.append(a)
        else:
            raise InputError(f"unknown IMU axis {a!r}; expected a sensor ({', '.join(SENSORS)}) "
                             f"or an axis ({', '.join(AXES)})")
    if not out:
        raise InputError("no IMU axes given")
    return tuple(out)


def _as_int(x, name: str) -> int:
    if isinstance(x, (bool, np.bool_)) or not isinstance(x, (int, np.integer)):
        raise InputError(f"{name} must be an integer number of nanoseconds", value=x)
    return int(x)


def _check_units(units: Mapping[str, str] | None) -> dict[str, str]:
    out = dict(_SI)
    for k, v in (units or {}).items():
        if k not in _SI:
            raise InputError(f"unknown unit key {k!r}; expected one of {', '.join(_SI)}")
        v = _UNIT_ALIASES.get(v, v)
        known = TIME_UNITS if k == "t" else SENSOR_UNITS[k]
        if v not in known:
            raise InputError(f"unknown {k} unit {v!r}; expected one of {', '.join(known)}")
        out[k] = v
    return out


def _conversion(kind: str, unit: str) -> str:
    if kind == "t":
        return "ns" if unit == "ns" else f"{unit} -> ns (x1e{TIME_UNITS[unit]}, exact decimal)"
    si = _SI[kind]
    if unit == si:
        return si
    factor = SENSOR_UNITS[kind][unit]
    text = {"deg/s": "pi/180", "g": f"{STANDARD_GRAVITY}"}.get(unit, f"{factor:g}")
    return f"{unit} -> {si} (x{text})"


def _build_log(table: Table, cols: dict[str, int], units: dict[str, str], fmt: str) -> ImuLog:
    """Parse, convert, drop/sort/deduplicate with warnings, and wrap in an ImuLog with provenance."""
    path = table.path
    sensors = [s for s in SENSORS if f"{s}_x" in cols]
    prov: dict = {
        "path": path,
        "format": fmt,
        "columns": {k: table.header[i] for k, i in cols.items()},
        "units": {k: units[k] for k in ["t", *sensors]},
        "conversions": {k: _conversion(k, units[k]) for k in ["t", *sensors]},
        "rows_read": len(table) + table.truncated,
        "rows_dropped_truncated": table.truncated,
        "rows_dropped_nan": 0,
        "rows_dropped_duplicate": 0,
        "rows_sorted": 0,
        "warnings": [],
        "notes": [],
    }

    def _warn(msg):
        prov["warnings"].append(msg)
        warn(msg)

    if table.truncated:
        _warn(f"{path}: the last line is cut off ({len(table.header)} fields expected); dropped it")

    t, t_ok = table.times(cols["t"], units["t"])
    data = {}
    for s in sensors:
        v = np.stack([table.floats(cols[f"{s}_{c}"]) for c in "xyz"], axis=1)
        factor = SENSOR_UNITS[s][units[s]]
        data[s] = v * factor if factor != 1.0 else v
    lines = table.lines
    n = t.size

    bad = ~t_ok
    for v in data.values():
        bad |= ~np.isfinite(v).all(axis=1)
    if bad.any():
        k = int(bad.sum())
        if k == n:
            raise InputError(f"all {n} rows have missing or non-finite values", path=path)
        _warn(f"{path}: dropped {k} of {n} rows with missing or non-finite values (first at line "
              f"{int(lines[bad][0])})")
        prov["rows_dropped_nan"] = k
        keep = ~bad
        t, lines = t[keep], lines[keep]
        data = {s: v[keep] for s, v in data.items()}

    steps = np.flatnonzero(np.diff(t) < 0)
    if steps.size:
        order = np.argsort(t, kind="stable")
        moved = int(np.count_nonzero(order != np.arange(t.size)))
        _warn(f"{path}: timestamps go backwards {steps.size} times (first at line {int(lines[steps[0] + 1])}); "
              f"sorted by time (stable), {moved} rows moved")
        prov["rows_sorted"] = moved
        t, lines = t[order], lines[order]
        data = {s: v[order] for s, v in data.items()}

    dup = np.zeros(t.size, dtype=bool)
    dup[1:] = t[1:] == t[:-1]
    if dup.any():
        k = int(dup.sum())
        _warn(f"{path}: {k} rows repeat an earlier timestamp (first at line {int(lines[dup].min())}); "
              f"kept the first row of each timestamp")
        prov["rows_dropped_duplicate"] = k
        keep = ~dup
        t = t[keep]
        data = {s: v[keep] for s, v in data.items()}

    log = ImuLog(t, provenance=prov, **data)
    _describe_updates(log)
    return log


def _describe_updates(log: ImuLog) -> None:
    """Measure how often each sensor's value changes; note sensors that hold values between updates."""
    prov = log.provenance
    prov["updates"] = {}
    if len(log) < 2 or log.duration_s <= 0:
        return
    for s in log.sensors:
        v = getattr(log, s)
        changed = np.any(v[1:] != v[:-1], axis=1)
        held = 1.0 - float(changed.mean())
        hz = float(changed.sum()) / log.duration_s
        prov["updates"][s] = {"update_hz": hz, "held_fraction": held}
        if held > 0.25:
            prov["notes"].append(f"{s} updates at about {hz:.1f} Hz in a {log.rate_hz:.1f} Hz log: "
                                 f"{100 * held:.0f}% of rows repeat the previous value (rows kept)")


# --------------------------------------------------------------------------------------------------------------
# the readers


def _xyz(prefix: str, suffix: str, upper: bool = False) -> dict[str, str]:
    return {c: f"{prefix}{c.upper() if upper else c}{suffix}" for c in "xyz"}


_ASL_COLUMNS = {"t": "timestamp",
                **{f"gyro_{c}": n for c, n in _xyz("w_RS_S_", "").items()},
                **{f"accel_{c}": n for c, n in _xyz("a_RS_S_", "").items()}}
_PHONE_COLUMNS = {"t": "timestamp_ns",
                  **{f"gyro_{c}": n for c, n in _xyz("gyro_", "_rad_s").items()},
                  **{f"accel_{c}": n for c, n in _xyz("accel_", "_m_s2").items()}}
_XIO_COLUMNS = {"t": "Time (s)",
                **{f"gyro_{c}": n for c, n in _xyz("Gyroscope ", " (deg/s)", True).items()},
                **{f"accel_{c}": n for c, n in _xyz("Accelerometer ", " (g)", True).items()}}
_XIO_MAG = {f"mag_{c}": n for c, n in _xyz("Magnetometer ", " (uT)", True).items()}


def _asl_key(name: str) -> str:
    return name.split("[", 1)[0].strip()


def read_asl_imu(path) -> ImuLog:
    """Read an ASL/EuRoC ``imu0/data.csv``: ns timestamps, gyro in rad/s, accelerometer in m/s^2.

    The header is ``#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],
    a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]``; columns are matched by the name before the
    bracket, so spacing inside the unit brackets does not matter. Bad-input policies: see the module docstring.

    Args:
        path: the file.
    Returns:
        An :class:`ImuLog` with ``gyro`` and ``accel``.
    Raises:
        InputError: every bad-input case of the module docstring.
    Warns:
        RelvisWarning: rows dropped, sorted or deduplicated.
    """
    table = read_table(path)
    cols = table.find_columns(_ASL_COLUMNS, key=_asl_key)
    return _build_log(table, cols, _check_units(None), "asl")


def read_phone_imu(path) -> ImuLog:
    """Read the phone-walk layout: ``timestamp_ns``, ``gyro_{x,y,z}_rad_s``, ``accel_{x,y,z}_m_s2`` (SI already).

    Bad-input policies: see the module docstring.

    Args:
        path: the file.
    Returns:
        An :class:`ImuLog` with ``gyro`` and ``accel``.
    Raises:
        InputError: every bad-input case of the module docstring.
    Warns:
        RelvisWarning: rows dropped, sorted or deduplicated.
    """
    table = read_table(path)
    cols = table.find_columns(_PHONE_COLUMNS)
    return _build_log(table, cols, _check_units(None), "phone")


def read_xio_imu(path) -> ImuLog:
    """Read an x-io Fusion CSV: ``Time (s)``, ``Gyroscope X (deg/s)``..., ``Accelerometer X (g)``...,
    and, when present, ``Magnetometer X (uT)``...

    Converts deg/s -> rad/s (x pi/180), g -> m/s^2 (x 9.80665), uT -> T (x 1e-6); seconds -> ns exactly.
    The magnetometer updates more slowly than the log (about 20 Hz in Fusion's example) and repeats its value
    in between: rows are kept, and ``provenance["updates"]["mag"]`` / ``provenance["notes"]`` report it.
    Bad-input policies: see the module docstring.

    Args:
        path: the file.
    Returns:
        An :class:`ImuLog` with ``gyro``, ``accel`` and, when the file has it, ``mag``.
    Raises:
        InputError: every bad-input case of the module docstring (a magnetometer with only some of its three
            columns: missing columns).
    Warns:
        RelvisWarning: rows dropped, sorted or deduplicated.
    """
    table = read_table(path)
    wanted = dict(_XIO_COLUMNS)
    if any(n in table.header for n in _XIO_MAG.values()):
        wanted.update(_XIO_MAG)  # all three, or a missing-column error for the rest
    cols = table.find_columns(wanted)
    units = _check_units({"t": "s", "gyro": "deg/s", "accel": "g", "mag": "uT"})
    return _build_log(table, cols, units, "xio")


def read_csv_imu(path, columns: Mapping[str, str], units: Mapping[str, str] | None = None,
                 delimiter: str = ",") -> ImuLog:
    """Read any delimited file with a header, given which column is which and in what units.

    Args:
        path: the file.
        columns: canonical name -> header name. ``"t"`` is required; a sensor is included by naming all three
            of its axes (``"gyro_x"``, ``"gyro_y"``, ``"gyro_z"``; likewise ``accel_*``, ``mag_*``); at least
            one sensor. Header names are compared after stripping whitespace and a leading ``#``.
        units: ``{"t": "s"|"ms"|"us"|"ns", "gyro": "rad/s"|"deg/s", "accel": "m/s^2"|"g",
            "mag": "T"|"mT"|"uT"|"nT"|"G"}``; missing keys mean ns and SI.
        delimiter: one character.
    Returns:
        An :class:`ImuLog` with the sensors ``columns`` names.
    Raises:
        InputError: unknown column keys or units, incomplete sensors, and every bad-input case of the module
            docstring.
    Warns:
        RelvisWarning: rows dropped, sorted or deduplicated.
    """
    _check_column_keys(columns)
    u = _check_units(units)
    table = read_table(path, delimiter)
    cols = table.find_columns({k: str(v).strip().lstrip("#").strip() for k, v in columns.items()})
    return _build_log(table, cols, u, "csv")


def _check_column_keys(columns) -> None:
    """A column mapping names 't' and every axis of at least one sensor, and nothing else."""
    if not isinstance(columns, Mapping) or "t" not in columns:
        raise InputError("columns must map 't' (and sensor axes such as 'gyro_x') to header names", value=columns)
    unknown = [k for k in columns if k != "t" and k not in AXES]
    if unknown:
        raise InputError(f"unknown column key{'s' if len(unknown) > 1 else ''} {', '.join(map(repr, unknown))}; "
                         f"expected 't' and axes such as {', '.join(AXES)}")
    for s in SENSORS:
        have = [c for c in "xyz" if f"{s}_{c}" in columns]
        if 0 < len(have) < 3:
            lacking = ", ".join(f"{s}_{c}" for c in "xyz" if c not in have)
            raise InputError(f"columns name only part of the {s}: add {lacking}")
    if not any(f"{s}_x" in columns for s in SENSORS):
        raise InputError("columns name no sensor: give all three axes of gyro, accel or mag")


def _parse_pairs(text, what: str, example: str) -> dict[str, str]:
    """``key=value,key=value`` -> dict, keys and values stripped; an InputError for anything else."""
    if not isinstance(text, str) or not text.strip():
        raise InputError(f"{what}: expected key=value pairs separated by commas (e.g. {example})", value=text)
    out: dict[str, str] = {}
    for item in text.split(","):
        key, eq, value = (part.strip() for part in item.partition("="))
        if not eq or not key or not value:
            raise InputError(f"{what}: expected key=value (e.g. {example})", value=item.strip())
        if key in out:
            raise InputError(f"{what}: {key!r} is given twice", value=text)
        out[key] = value
    return out


def parse_columns(text: str) -> dict[str, str]:
    """Parse the command-line column mapping ``t=time,gyro_x=gx,gyro_y=gy,gyro_z=gz`` for :func:`read_csv_imu`.

    Keys are ``t`` and axis names (:data:`AXES`); values are header names (taken after the first ``=``, spaces
    around both stripped; a header name cannot contain a comma). The result names ``t`` and all three axes of at
    least one sensor, as :func:`read_csv_imu` needs.

    Args:
        text: the mapping as typed, e.g. ``"t=time,gyro_x=gx,gyro_y=gy,gyro_z=gz"``.
    Returns:
        ``{"t": "time", "gyro_x": "gx", ...}`` in the order given.
    Raises:
        InputError: empty text, an item without ``key=value``, a key given twice, an unknown key, ``t`` missing,
            only part of a sensor's axes, or no sensor.
    """
    columns = _parse_pairs(text, "IMU columns", "t=time,gyro_x=gx,gyro_y=gy,gyro_z=gz")
    _check_column_keys(columns)
    return columns


def parse_units(text: str) -> dict[str, str]:
    """Parse the command-line units ``t=s,gyro=deg/s,accel=g,mag=uT`` for :func:`read_csv_imu` (keys ``t``,
    ``gyro``, ``accel``, ``mag``; unit names as :func:`read_csv_imu` lists them).

    Args:
        text: the units as typed.
    Returns:
        ``{"t": "s", "gyro": "deg/s", ...}`` as given (``µT`` kept as typed; :func:`read_csv_imu` accepts it).
    Raises:
        InputError: bad syntax (as :func:`parse_columns`), an unknown key or unit name.
    """
    units = _parse_pairs(text, "IMU units", "t=s,gyro=deg/s,accel=g")
    _check_units(units)
    return units


_READERS = {"asl": read_asl_imu, "euroc": read_asl_imu, "phone": read_phone_imu, "xio": read_xio_imu,
            "csv": read_csv_imu}
_CSV_OPTIONS = ("columns", "units", "delimiter")


def detect_imu_format(path) -> str:
    """The format name (``"asl"``, ``"phone"`` or ``"xio"``) that a file's header line matches.

    Args:
        path: the file (only its header is read).
    Returns:
        ``"phone"``, ``"xio"`` or ``"asl"``.
    Raises:
        InputError: the file cannot be read, or the header matches none (use ``format="csv"`` with columns).
    """
    header = read_header(path)
    names = set(header)
    if set(_PHONE_COLUMNS.values()) <= names:
        return "phone"
    if set(_XIO_COLUMNS.values()) <= names:
        return "xio"
    if set(_ASL_COLUMNS.values()) <= {_asl_key(h) for h in header}:
        return "asl"
    raise InputError(f"cannot tell the IMU format from the header ({', '.join(header)}); pass format= one of "
                     f"{', '.join(FORMATS)} (csv with columns=)", path=path)


def read_imu(path, format: str = "auto", **kw) -> ImuLog:
    """Read an IMU log in one of :data:`FORMATS` or ``"auto"``.

    ``"auto"`` (the default) reads the header with :func:`detect_imu_format` (asl, phone or xio), unless
    ``columns`` is given: then the file is read as ``"csv"``. ``columns``, ``units`` and ``delimiter`` go to
    :func:`read_csv_imu` (``columns`` as a mapping, e.g. from :func:`parse_columns`); a keyword left at None
    counts as not given, so a caller can always pass all three.

    Args:
        path: the file.
        format: one of :data:`FORMATS`, ``"euroc"`` (``"asl"``) or ``"auto"``; case-insensitive.
        **kw: ``columns``, ``units``, ``delimiter`` for the csv format (see :func:`read_csv_imu`).
    Returns:
        An :class:`ImuLog`.
    Raises:
        InputError: an unknown format name, ``columns``/``units``/``delimiter`` for a format other than csv,
            csv without ``columns``, and everything the reader raises.
        TypeError: a keyword argument no reader takes.

    Examples:
        >>> import os, tempfile
        >>> from relvis_warp.io.imu import detect_imu_format, expand_axes, read_imu
        >>> tmp = tempfile.TemporaryDirectory()
        >>> path = os.path.join(tmp.name, "imu.csv")
        >>> with open(path, "w") as f:
        ...     _ = f.write("timestamp_ns,gyro_x_rad_s,gyro_y_rad_s,gyro_z_rad_s,")
        ...     _ = f.write("accel_x_m_s2,accel_y_m_s2,accel_z_m_s2\\n")
        ...     _ = f.write("0,0,0,0.1,0,0,9.8\\n5000000,0,0,0.1,0,0,9.8\\n")
        ...
        >>> detect_imu_format(path)
        'phone'
        >>> log = read_imu(path)
        >>> log.t_ns.tolist(), log.gyro[0].tolist()
        ([0, 5000000], [0.0, 0.0, 0.1])
        >>> expand_axes("accel")
        ('accel_x', 'accel_y', 'accel_z')
        >>> tmp.cleanup()
    """
    unknown = sorted(set(kw) - set(_CSV_OPTIONS))
    if unknown:
        raise TypeError(f"read_imu() got unexpected keyword argument(s) {', '.join(unknown)}; the csv format takes "
                        f"{', '.join(_CSV_OPTIONS)}")
    kw = {k: v for k, v in kw.items() if v is not None}
    fmt = format.lower() if isinstance(format, str) else format
    if fmt == "auto":
        fmt = "csv" if "columns" in kw else detect_imu_format(path)
    reader = _READERS.get(fmt) if isinstance(fmt, str) else None
    if reader is None:
        raise InputError(f"unknown IMU format {format!r}; expected one of auto, {', '.join(FORMATS)}", path=path)
    if fmt != "csv" and kw:
        raise InputError(f"format {fmt!r} has fixed columns and units; {', '.join(kw)} only apply to format 'csv'",
                         path=path)
    if fmt == "csv" and "columns" not in kw:
        raise InputError("format 'csv' needs columns (which header names t and the sensor axes, e.g. "
                         "t=time,gyro_x=gx,gyro_y=gy,gyro_z=gz)", path=path)
    return reader(path, **kw)
