"""Time alignment of camera frames to an IMU log.

Clock convention (Kalibr's): ``t_imu = t_cam + shift``. A frame logged at ``t_cam`` is looked up in the IMU log
at ``t_cam + shift_ns``; a positive shift means the IMU clock runs ahead of the camera's.

For frame n at IMU time ``t_n`` (:func:`align`):

* its interval is ``[t_{n-1}, t_n)``: ``start[n]:stop[n]`` indexes the IMU samples inside it. Frame 0 has no
  predecessor; its interval is empty (``start[0] == stop[0]``, the first sample at or after ``t_0``). So
  ``(stop - start).sum()`` is the number of samples in ``[t_0, t_{N-1})``.
* ``values[n]`` are the chosen axes interpolated linearly at ``t_n``: these are Eq. 55's ``s[n]`` (and
  ``values[n-1]`` its ``s[n-1]``), docs/conventions.md "Sensor intensity".
* ``in_range[n]``: ``t_n`` lies in the log's closed time range ``[t_imu[0], t_imu[-1]]``. Outside it the values
  are NaN; nothing is extrapolated.
* ``largest_gap_ns[n]``: the longest interval between consecutive IMU samples that overlaps
  ``[t_{n-1}, t_n]`` (frame 0: the interval around ``t_0``), the frame interval clipped to the log's range;
  0 where nothing of it is in range. ``gap[n]`` is ``largest_gap_ns[n] > max_gap_ns`` (default: the median
  frame interval), i.e. interpolation at ``t_n`` or the interval's samples rest on a hole in the log.
* ``valid = in_range & ~gap``.

:class:`StreamAligner` matches frames one at a time as a stream delivers them, with the same rules (one
implementation, ``_match``); only the gap threshold differs (the frame's own interval, the median not being known).

No overlap at all (no frame time in the log's range) raises :class:`~relvis_warp.errors.InputError` with both
time ranges in seconds; a partial overlap warns (:class:`~relvis_warp.errors.RelvisWarning`) with the number of
frames outside.

:func:`frame_timestamps_from_csv` reads a per-frame timestamp log (phone-walk's ``frames.csv``).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from ..errors import InputError, warn
from .imu import ImuLog, expand_axes
from .table import Table, read_table

__all__ = ["FRAME_REFERENCES", "Alignment", "StreamAligner", "align", "frame_timestamps_from_csv"]


@dataclass(eq=False)
class Alignment:
    """Frames matched to IMU samples; every per-frame array has the frames' length N. See the module docstring.

    Made by :func:`align`; the constructor's arguments are the attributes of the same names.

    Args:
        frame_t_ns: ``(N,)`` int64 frame times on the camera clock, as given.
        imu_t_ns: ``(N,)`` int64 the same instants on the IMU clock, ``frame_t_ns + shift_ns``.
        shift_ns: the clock offset used (``t_imu = t_cam + shift``).
        axes: the axis names of ``values``' columns.
        values: ``(N, A)`` float64 axes interpolated at ``imu_t_ns``; NaN where not ``in_range``.
        start, stop: ``(N,)`` int64: IMU samples ``start[n]:stop[n]`` lie in ``[t_{n-1}, t_n)``.
        in_range: ``(N,)`` bool, the frame time inside the IMU log's time range.
        largest_gap_ns: ``(N,)`` int64, the longest IMU sample interval overlapping the frame's interval.
        max_gap_ns: the threshold ``gap`` uses.
        gap: ``(N,)`` bool, ``largest_gap_ns > max_gap_ns``.

    Raises:
        Nothing beyond the dataclass constructor (the arrays are taken as given).

    Examples:
        >>> import numpy as np
        >>> from relvis_warp.io.imu import ImuLog
        >>> from relvis_warp.io.sync import align
        >>> log = ImuLog(np.arange(11, dtype=np.int64) * 10_000_000, gyro=np.tile(np.arange(11.0)[:, None], (1, 3)))
        >>> al = align(np.array([0, 33_000_000, 66_000_000]), log, axes="gyro_x")
        >>> al.axes, np.round(al.values[:, 0], 3).tolist()
        (('gyro_x',), [0.0, 3.3, 6.6])
        >>> al.in_range.tolist()
        [True, True, True]
    """

    frame_t_ns: np.ndarray
    imu_t_ns: np.ndarray
    shift_ns: int
    axes: tuple[str, ...]
    values: np.ndarray
    start: np.ndarray
    stop: np.ndarray
    in_range: np.ndarray
    largest_gap_ns: np.ndarray
    max_gap_ns: float
    gap: np.ndarray

    def __len__(self) -> int:
        return int(self.frame_t_ns.shape[0])

    @property
    def counts(self) -> np.ndarray:
        """``(N,)`` the number of IMU samples in each frame's interval (0 for frame 0)."""
        return self.stop - self.start

    @property
    def valid(self) -> np.ndarray:
        """``(N,)`` bool: in range and not over a gap."""
        return self.in_range & ~self.gap

    def interval(self, n: int) -> slice:
        """The IMU samples in frame n's interval ``[t_{n-1}, t_n)``.

        Args:
            n: the frame index.
        Returns:
            The slice of IMU sample indices (empty for frame 0).
        Raises:
            IndexError: no frame ``n``.
        """
        return slice(int(self.start[n]), int(self.stop[n]))

    @property
    def summary(self) -> dict:
        """Counts: ``frames``, ``in_range``, ``out_of_range``, ``gap``, ``valid``, ``samples`` (in intervals),
        and the ``shift_ns`` and ``max_gap_ns`` used."""
        n_in = int(self.in_range.sum())
        return {"frames": len(self), "in_range": n_in, "out_of_range": len(self) - n_in,
                "gap": int(self.gap.sum()), "valid": int(self.valid.sum()), "samples": int(self.counts.sum()),
                "shift_ns": self.shift_ns, "max_gap_ns": self.max_gap_ns}


def _frame_times(frame_t_ns) -> np.ndarray:
    f = np.asarray(frame_t_ns)
    if f.ndim != 1 or f.size == 0:
        raise InputError(f"frame_t_ns must be a non-empty 1-D array, got shape {f.shape}")
    if not np.issubdtype(f.dtype, np.integer):
        raise InputError(f"frame_t_ns must be integer nanoseconds, got dtype {f.dtype}")
    f = f.astype(np.int64)
    bad = np.flatnonzero(np.diff(f) <= 0)
    if bad.size:
        raise InputError(f"frame_t_ns must be strictly increasing; {bad.size} steps are not, the first at index "
                         f"{bad[0] + 1} ({f[bad[0]]} -> {f[bad[0] + 1]})")
    return f


def _s(t_ns) -> str:
    return f"{int(t_ns) / 1e9:.6f}"


def _gaps(t: np.ndarray) -> np.ndarray:
    """The sample intervals of ``t`` and a trailing 0 (the ``reduceat`` table of :func:`_match`)."""
    return np.append(np.diff(t), 0)


def _match(t: np.ndarray, data: np.ndarray, tq: np.ndarray, t_before: int, gaps: np.ndarray | None = None):
    """The one implementation of frame-to-IMU matching (:func:`align` and :class:`StreamAligner` both call it).

    ``tq`` are frame times on the IMU clock (strictly increasing), ``t_before`` the IMU-clock time of the frame
    before ``tq[0]`` (``tq[0]`` itself for a stream's first frame: an empty interval). Returns ``(values, in_range,
    start, stop, largest_gap_ns)`` as :class:`Alignment` defines them. ``gaps`` is :func:`_gaps` of ``t``, passed by
    a caller that matches one frame at a time (computing it is O(len(t))).
    """
    m, n = t.size, tq.size
    in_range = (tq >= t[0]) & (tq <= t[-1])
    # linear interpolation at tq (exact at the samples), NaN outside
    if m == 1:
        values = np.repeat(data[:1], n, axis=0)
    else:
        i = np.clip(np.searchsorted(t, tq, "right") - 1, 0, m - 2)
        w = ((tq - t[i]).astype(np.float64) / (t[i + 1] - t[i]).astype(np.float64))[:, None]
        values = (1.0 - w) * data[i] + w * data[i + 1]
    values[~in_range] = np.nan

    # samples in [t_{n-1}, t_n)
    before = np.empty_like(tq)
    before[0] = t_before
    before[1:] = tq[:-1]
    stop = np.searchsorted(t, tq, "left").astype(np.int64)
    start = np.searchsorted(t, before, "left").astype(np.int64)

    # the largest sample interval overlapping [lo, hi] = [t_{n-1}, t_n] clipped to the log
    largest = np.zeros(n, dtype=np.int64)
    if m > 1:
        lo = np.maximum(before, t[0])
        hi = np.minimum(tq, t[-1])
        some = hi >= lo
        if some.any():
            if gaps is None:
                gaps = _gaps(t)
            j_lo = np.clip(np.searchsorted(t, lo[some], "left") - 1, 0, m - 2)
            j_hi = np.clip(np.searchsorted(t, hi[some], "right") - 1, 0, m - 2)
            idx = np.empty(2 * j_lo.size, dtype=np.intp)
            idx[0::2] = j_lo
            idx[1::2] = j_hi + 1
            largest[some] = np.maximum.reduceat(gaps, idx)[0::2]
    return values, in_range, start, stop, largest


def align(frame_t_ns, imu: ImuLog, *, shift_ns: int = 0, axes: Iterable[str] | str | None = None,
          max_gap_ns: float | None = None) -> Alignment:
    """Match frame timestamps to an IMU log (Kalibr's ``t_imu = t_cam + shift``); see the module docstring.

    Args:
        frame_t_ns: ``(N,)`` integer frame times in ns on the camera clock, strictly increasing.
        imu: the log (:class:`~relvis_warp.io.imu.ImuLog`).
        shift_ns: integer clock offset, ``t_imu = t_cam + shift_ns``.
        axes: axis or sensor names for ``values`` (:meth:`ImuLog.stack`); None: every axis of the log.
        max_gap_ns: > 0; an IMU sample interval longer than this flags ``gap``. Default: the median frame
            interval (infinite for a single frame).
    Returns:
        An :class:`Alignment`.
    Raises:
        InputError: bad arguments, unknown axes, or no frame time inside the log's time range (the message
            gives both ranges in seconds).
    Warns:
        RelvisWarning: some (not all) frames fall outside the log's range; their values are NaN.
    """
    if not isinstance(imu, ImuLog):
        raise InputError(f"imu must be an ImuLog (see relvis_warp.io.read_imu), got {type(imu).__name__}")
    if isinstance(shift_ns, (bool, np.bool_)) or not isinstance(shift_ns, (int, np.integer)):
        raise InputError("shift_ns must be an integer number of nanoseconds", value=shift_ns)
    shift = int(shift_ns)
    f = _frame_times(frame_t_ns)
    names = expand_axes(imu.axes if axes is None else axes)
    data = imu.stack(names)
    t = imu.t_ns
    m = t.size
    if m == 0:
        raise InputError("the IMU log is empty", path=imu.provenance.get("path"))
    if max_gap_ns is None:
        max_gap = float(np.median(np.diff(f))) if f.size > 1 else float("inf")
    else:
        max_gap = float(max_gap_ns)
        if not max_gap > 0:
            raise InputError("max_gap_ns must be > 0", value=max_gap_ns)

    tq = f + np.int64(shift)
    n = tq.size
    in_range = (tq >= t[0]) & (tq <= t[-1])
    n_in = int(in_range.sum())
    where = f"frames span [{_s(tq[0])}, {_s(tq[-1])}] s on the IMU clock (shift {shift} ns), the IMU log " \
            f"[{_s(t[0])}, {_s(t[-1])}] s"
    if n_in == 0:
        raise InputError(f"the IMU log does not overlap the frames: {where}", path=imu.provenance.get("path"))
    if n_in < n:
        src = imu.provenance.get("path")
        warn(f"{n - n_in} of {n} frames lie outside the IMU log's time range{f' ({src})' if src else ''}; "
             f"their values are NaN: {where}")
    values, in_range, start, stop, largest = _match(t, data, tq, tq[0])
    gap = largest > max_gap
    return Alignment(frame_t_ns=f, imu_t_ns=tq, shift_ns=shift, axes=names, values=values, start=start,
                     stop=stop, in_range=in_range, largest_gap_ns=largest, max_gap_ns=max_gap, gap=gap)


class StreamAligner:
    """Frame-by-frame alignment for streams whose frame times are known only as frames arrive.

    Each call matches one frame exactly as :func:`align` matches it inside a whole sequence (the same
    interpolation, interval and gap rules), given the frames before it in this stream. One difference, since the
    median frame interval of a stream is not known in advance: ``gap`` compares with ``max_gap_ns`` if given,
    else with the frame's own interval ``t_n - t_{n-1}`` (the first frame is never a gap).

    Args:
        imu: the log (:class:`~relvis_warp.io.imu.ImuLog`).
        axes: axis or sensor names (:meth:`ImuLog.stack`); None: every axis of the log.
        shift_ns: ``t_imu = t_cam + shift_ns``.
        max_gap_ns: > 0, or None (see above).
    Raises:
        InputError: bad arguments, unknown axes, an empty log.

    Examples:
        >>> import numpy as np
        >>> from relvis_warp.io.imu import ImuLog
        >>> from relvis_warp.io.sync import StreamAligner
        >>> log = ImuLog(np.arange(11, dtype=np.int64) * 10_000_000, gyro=np.tile(np.arange(11.0)[:, None], (1, 3)))
        >>> step = StreamAligner(log, "gyro_x")
        >>> values, in_range, samples, gap = step(50_000_000)
        >>> values.tolist(), in_range
        ([5.0], True)
    """

    def __init__(self, imu: ImuLog, axes: Iterable[str] | str | None = None, *, shift_ns: int = 0,
                 max_gap_ns: float | None = None):
        if not isinstance(imu, ImuLog):
            raise InputError(f"imu must be an ImuLog (see relvis_warp.io.read_imu), got {type(imu).__name__}")
        if isinstance(shift_ns, (bool, np.bool_)) or not isinstance(shift_ns, (int, np.integer)):
            raise InputError("shift_ns must be an integer number of nanoseconds", value=shift_ns)
        if max_gap_ns is not None and not float(max_gap_ns) > 0:
            raise InputError("max_gap_ns must be > 0", value=max_gap_ns)
        if imu.t_ns.size == 0:
            raise InputError("the IMU log is empty", path=imu.provenance.get("path"))
        self.axes = expand_axes(imu.axes if axes is None else axes)
        self.shift_ns = int(shift_ns)
        self.max_gap_ns = None if max_gap_ns is None else float(max_gap_ns)
        self._t = imu.t_ns
        self._data = imu.stack(self.axes)
        self._gaps = _gaps(self._t)
        self._prev: int | None = None
        #: the log's time range on the IMU clock, ns
        self.t0_ns, self.t1_ns = int(self._t[0]), int(self._t[-1])

    def reset(self) -> None:
        """Start a new stream (the next frame is a first frame).

        Returns:
            None.
        Raises:
            Nothing beyond attribute assignment.
        """
        self._prev = None

    def __call__(self, t_cam_ns: int) -> tuple[np.ndarray, bool, int, bool]:
        """Match the next frame of the stream.

        Args:
            t_cam_ns: the frame's time in integer ns on the camera clock, later than the frame before.
        Returns:
            ``(values, in_range, samples, gap)``: ``(A,)`` float64 axes interpolated at the frame's IMU time (NaN
            outside the log's range), whether that time lies in the log's range, the number of IMU samples in
            ``[t_{n-1}, t_n)``, and whether an IMU gap longer than the threshold overlaps the interval.
        Raises:
            InputError: a time not later than the previous frame's.
        """
        tq = int(t_cam_ns) + self.shift_ns
        if self._prev is not None and tq <= self._prev:
            raise InputError(f"frame times must strictly increase: {tq - self.shift_ns} ns after "
                             f"{self._prev - self.shift_ns} ns")
        before = tq if self._prev is None else self._prev
        values, in_range, start, stop, largest = _match(self._t, self._data, np.array([tq], np.int64), before,
                                                        self._gaps)
        limit = self.max_gap_ns if self.max_gap_ns is not None else (
            float(tq - self._prev) if self._prev is not None else float("inf"))
        self._prev = tq
        return values[0], bool(in_range[0]), int(stop[0] - start[0]), bool(largest[0] > limit)


FRAME_REFERENCES = ("start", "exposure_mid", "frame_mid")
"""Which instant of a frame :func:`frame_timestamps_from_csv` returns (see there)."""


def _frame_numbers(table: Table, i: int) -> np.ndarray:
    """Column ``i`` as int64 frame numbers: whole numbers >= 0 written as integers, else an InputError at the cell
    (read as a time, ``1.5`` would be rounded to frame 2)."""
    out = np.empty(len(table), dtype=np.int64)
    for j, cell in enumerate(table.column(i)):
        text = cell.strip()
        try:
            v = int(text) if text.isascii() else None  # int() also reads '١٢' and '1_2'
        except ValueError:
            v = None
        if v is None or "_" in text or not 0 <= v < 2**63:
            if not text:
                problem = "missing or non-finite value"
            elif v is not None and v < 0:
                problem = "frame numbers are >= 0"
            else:
                problem = "not a frame number (a whole number >= 0)"
            raise InputError(problem, path=table.path, line=int(table.lines[j]), column=table.header[i],
                             value=cell)
        out[j] = v
    return out


def frame_timestamps_from_csv(path, *, reference: str = "start") -> tuple[np.ndarray, np.ndarray]:
    """Read a per-frame log (phone-walk's ``frames.csv``) into ``(frame_number, timestamp_ns)`` int64 arrays.

    Columns used: ``timestamp_ns`` and ``frame_number``; with ``reference="exposure_mid"`` also ``exposure_ns``,
    with ``"frame_mid"`` also ``readout_ns``. Other columns are ignored.

    Args:
        path: the file.
        reference: which instant of each frame to return. Android's sensor timestamp (what VideoIMUCapture
            logs) is the start of exposure of the first row: ``"start"`` returns it as logged;
            ``"exposure_mid"`` adds ``exposure_ns / 2`` (the middle of the first row's exposure);
            ``"frame_mid"`` adds ``(exposure_ns + readout_ns) / 2`` (the middle of the middle row's exposure
            under a rolling shutter), the instant that best represents the whole frame.
    Returns:
        ``(frame_number, timestamp_ns)``: two ``(F,)`` int64 arrays in file order (a host-side table, not a kernel
        result).
    Raises:
        InputError: unreadable file, missing columns, non-numeric or empty cells, a frame number that is not a
            whole number >= 0, a time outside int64 nanoseconds, timestamps not strictly increasing or frame
            numbers repeated (each naming the line and column), an unknown ``reference``.
    """
    if reference not in FRAME_REFERENCES:
        raise InputError(f"unknown frame time reference {reference!r}; expected one of {', '.join(FRAME_REFERENCES)}")
    table = read_table(path)
    wanted = {"t": "timestamp_ns", "n": "frame_number"}
    if reference != "start":
        wanted["exposure"] = "exposure_ns"
    if reference == "frame_mid":
        wanted["readout"] = "readout_ns"
    cols = table.find_columns(wanted)

    def ints(key):
        v, ok = table.times(cols[key], "ns")
        if not ok.all():
            j = int(np.flatnonzero(~ok)[0])
            raise InputError("missing or non-finite value", path=table.path, line=int(table.lines[j]),
                             column=wanted[key], value=table.cell(j, cols[key]))
        return v

    def plus(t, offset, key):
        # int64 wraps silently: a sum past its range is reported at its first row
        big = np.iinfo(np.int64)
        over = np.flatnonzero(((offset > 0) & (t > big.max - offset)) | ((offset < 0) & (t < big.min - offset)))
        if over.size:
            j = int(over[0])
            raise InputError(f"timestamp plus {key} is out of the int64 nanosecond range", path=table.path,
                             line=int(table.lines[j]), column=wanted[key], value=table.cell(j, cols[key]))
        return t + offset

    t = ints("t")
    num = _frame_numbers(table, cols["n"])
    if reference == "exposure_mid":
        t = plus(t, ints("exposure") // 2, "exposure")
    elif reference == "frame_mid":
        t = plus(t, plus(ints("exposure"), ints("readout"), "readout") // 2, "exposure")
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        j = int(bad[0]) + 1
        raise InputError(f"frame timestamps must be strictly increasing; {bad.size} steps are not "
                         f"({t[j - 1]} -> {t[j]}, reference {reference!r})", path=table.path,
                         line=int(table.lines[j]), column="timestamp_ns", value=table.cell(j, cols["t"]))
    order = np.argsort(num, kind="stable")
    rep = np.flatnonzero(num[order][1:] == num[order][:-1])
    if rep.size:
        j = int(max(order[rep[0]], order[rep[0] + 1]))
        raise InputError(f"frame number repeats ({rep.size} repeats)", path=table.path,
                         line=int(table.lines[j]), column="frame_number", value=table.cell(j, cols["n"]))
    if table.truncated:
        warn(f"{table.path}: the last line is cut off ({len(table.header)} fields expected); dropped it")
    return num, t
