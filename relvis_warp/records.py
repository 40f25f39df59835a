"""The per-frame records of a run: their declared schema and the writer that makes ``frames.parquet``.

The schema is built from the run's configuration before the first row is written (every column typed, nullable
only where a value can be absent), with each field's unit and meaning in its metadata and the run's provenance
(relvis and Warp versions, input path and size, ``video_id``) in the schema's metadata. ``docs/outputs.md`` lists
every column.

The writer is atomic: rows go to ``frames.parquet.partial`` in the output folder (row groups of at least
:data:`ROW_GROUP_ROWS` rows), and :meth:`RecordWriter.close` renames it to ``frames.parquet``. So the final name
is always absent or a complete, readable file; a run killed outright leaves a ``.partial`` that the next run
removes. Without pyarrow the same rows go to ``frames.csv`` (also through a ``.partial`` name).
"""

from __future__ import annotations

import hashlib
import os

import numpy as np

#: rows per Parquet row group (the last may be smaller)
ROW_GROUP_ROWS = 1024

#: the map groups and their axes, in the order the records and maps use
GROUPS = {
    "accel": ("accel_x", "accel_y", "accel_z"),
    "gyro": ("gyro_x", "gyro_y", "gyro_z"),
    "mag": ("mag_x", "mag_y", "mag_z"),
    "time": ("time",),
}
_UNITS = {"accel": "m/s^2", "gyro": "rad/s", "mag": "T", "time": "s"}


def video_id(path: str | None, size: int | None) -> str:
    """A stable id of an input: the first 16 hex digits of SHA-256 over its absolute path and size in bytes.

    Args:
        path: the input file, or None (frames from memory).
        size: its size in bytes, or None.
    Returns:
        16 lowercase hex digits.
    Raises:
        Nothing beyond ``os.path.abspath``.
    """
    key = f"{os.path.abspath(path) if path else '<memory>'}\0{size if size is not None else -1}"
    return hashlib.sha256(key.encode()).hexdigest()[:16]


def columns(*, axes, channels, imu: bool, host_detectors=(), fast: dict | None = None,
            correspondence: bool = False) -> list[tuple[str, str, bool, str, str]]:
    """The record columns of a run, in order (``docs/outputs.md`` lists them).

    Args:
        axes: the sensor-map axis names (``accel_x`` ... ``time``), one ``lam_`` / ``green_`` / ``map_peak_`` group
            each.
        channels: the channel names by colour (``b``, ``g``, ``r``; ``gray``), one ``peak_`` group each.
        imu: whether the run has an IMU log (the ``imu_*`` columns).
        host_detectors: OpenCV detector names with a ``<name>_count`` column.
        fast: the device FAST detector's settings (``{"threshold": t}``), or None for no ``fast_count`` columns.
        correspondence: the ``matches`` and ``vp_*`` columns.
    Returns:
        ``(name, type, nullable, unit, description)`` tuples; type is one of ``int64``, ``float64``, ``bool``,
        ``string``.
    Raises:
        KeyError: an axis of no known sensor group.

    Examples:
        >>> from relvis_warp.records import columns, schema, video_id
        >>> cols = columns(axes=("gyro_x",), channels=("b", "g", "r"), imu=True)
        >>> cols[0][:3]
        ('frame', 'int64', False)
        >>> len(schema(cols, {}).names) == len(cols)
        True
        >>> len(video_id("/tmp/clip.mp4", 1234))
        16
    """
    out = [("frame", "int64", False, "", "frame index in the stream, from 0"),
           ("timestamp_ns", "int64", False, "ns", "frame time: ns since the video's clock zero (container "
            "presentation time), or on the sensor clock when a frames CSV retimes the stream")]
    if imu:
        out += [("imu_in_range", "bool", False, "", "the frame time (+ shift) lies in the IMU log's time range"),
                ("imu_samples", "int64", False, "", "IMU samples in [t_{n-1}, t_n) on the IMU clock (0 for frame 0)"),
                ("imu_gap", "bool", False, "", "an IMU sample interval overlapping the frame's is longer than the "
                 "frame interval")]
    for d in host_detectors:
        out.append((f"{d}_count", "int64", False, "", f"OpenCV {d.upper()} keypoints on the frame (default "
                    "parameters of relvis_warp.features.DEFAULT_PARAMS)"))
    if correspondence:
        out += [("matches", "int64", False, "", "matches between this frame and the one corr_gap frames before"),
                ("vp_found", "bool", False, "", "a vanishing point (focus of expansion) was found: the flow "
                 "supports one (relvis_warp.correspondence.vanishing_point's model choice)"),
                ("vp_x", "float64", True, "px", "vanishing point, image column (null when not found; may lie "
                 "outside the image)"),
                ("vp_y", "float64", True, "px", "vanishing point, image row (null when not found)"),
                ("vp_residual_px", "float64", True, "px", "RMS distance of the inlier flow lines from the point"),
                ("vp_sigma_px", "float64", True, "px", "1-sigma radius of the point: sqrt of its covariance's "
                 "trace, the RMS of its radial error (null when not found)"),
                ("vp_confidence", "float64", True, "share", "share (0 to 1) of the moving matched pairs that agree "
                 "on the point (null when not found)"),
                ("vp_lines", "int64", False, "", "flow lines used"),
                ("vp_inliers", "int64", False, "", "inlier flow lines"),
                ("vp_moving", "int64", False, "", "matched pairs that moved more than the match noise floor"),
                ("vp_reason", "string", True, "", "why no point was found (null when found): 'too few moving "
                 "points', 'static camera' or 'no consistent focus', then ': ' and the figures")]
    out.append(("k", "int64", False, "frames", "frames superimposed so far: min(frame + 1, k) (Eq. 48)"))
    if fast is not None:
        what = f"Warp FAST-9 (OpenCV's keypoints), threshold {fast['threshold']}, non-max suppression on"
        out += [("fast_count", "int64", False, "", f"corners on the frame: {what}"),
                ("fast_count_nk", "int64", False, "", f"corners on N_k's uint8 view: {what}")]
    for ch in channels:
        out += [(f"peak_{ch}", "int64", False, "level", f"histogram peak of channel {ch}: lowest bin of the "
                 "largest count"),
                (f"peak_height_{ch}", "int64", False, "pixels", f"pixels in that bin (channel {ch})"),
                (f"n_peak_{ch}", "int64", False, "level", f"histogram peak of N_k's uint8 view, channel {ch}"),
                (f"n_peak_height_{ch}", "int64", False, "pixels", f"pixels in that bin (N_k view, channel {ch})")]
    for a in axes:
        unit = _UNITS[a.split("_")[0]]
        out += [(f"lam_{a}", "float64", False, "", f"Eq. 55 lambda of axis {a} (samples in {unit}; NaN where the "
                 "IMU log has no value)"),
                (f"green_{a}", "float64", False, "", f"share of pixels whose green is the strict maximum in the "
                 f"{a} sensor map (Fig. 28)")]
        out += [(f"map_peak_{a}_{ch}", "int64", False, "level", f"histogram peak of the {a} sensor map (Eq. 56), "
                 f"channel {ch}") for ch in channels]
    return out


def schema(cols, metadata: dict):
    """The pyarrow schema of :func:`columns`' output with field and schema metadata.

    Args:
        cols: :func:`columns`' list.
        metadata: the schema's metadata (values written as strings).
    Returns:
        A ``pyarrow.Schema`` (each field's ``unit`` and ``description`` in its metadata).
    Raises:
        ImportError: pyarrow is not installed.
    """
    import pyarrow as pa

    types = {"int64": pa.int64(), "float64": pa.float64(), "bool": pa.bool_(), "string": pa.string()}
    fields = [pa.field(n, types[t], nullable=null, metadata={"unit": u, "description": d})
              for n, t, null, u, d in cols]
    return pa.schema(fields, metadata={k: str(v) for k, v in metadata.items()})


def _drop(path: str) -> None:
    try:
        os.remove(path)
    except FileNotFoundError:
        pass


class RecordWriter:
    """Rows into ``frames.parquet`` through ``frames.parquet.partial`` (see the module docstring).

    Args:
        out: the output folder (it exists).
        cols: :func:`columns`' list.
        metadata: the schema's metadata.

    Raises:
        OSError: the ``.partial`` file cannot be created.

    Examples:
        >>> import os, tempfile
        >>> import pyarrow.parquet as pq
        >>> from relvis_warp.records import RecordWriter, columns
        >>> cols = [c for c in columns(axes=(), channels=("gray",), imu=False) if c[0] == "frame"]
        >>> tmp = tempfile.TemporaryDirectory()
        >>> w = RecordWriter(tmp.name, cols, {"example": "1"})
        >>> w.write({"frame": [0, 1]})
        >>> w.close()
        'frames.parquet'
        >>> pq.read_table(os.path.join(tmp.name, "frames.parquet")).to_pydict()
        {'frame': [0, 1]}
        >>> tmp.cleanup()
    """

    def __init__(self, out: str, cols, metadata: dict):
        self.cols, self.metadata = list(cols), dict(metadata)
        self.names = [c[0] for c in self.cols]
        try:
            import pyarrow  # noqa: F401

            self.parquet = True
        except ImportError:
            self.parquet = False
        name = "frames.parquet" if self.parquet else "frames.csv"
        self.path = os.path.join(out, name)
        self.partial = self.path + ".partial"
        self._closed = self._committed = False
        _drop(self.partial)
        self._writer = None
        self._fh = None
        self._buf: list = []
        self._buffered = 0
        self.rows = 0
        if self.parquet:
            import pyarrow.parquet as pq

            self.schema = schema(self.cols, self.metadata)
            self._writer = pq.ParquetWriter(self.partial, self.schema)
        else:
            import csv

            self._fh = open(self.partial, "w", newline="")
            self._csv = csv.writer(self._fh)
            self._csv.writerow(self.names)

    def write(self, batch: dict) -> None:
        """Append rows (Parquet: buffered into row groups of at least :data:`ROW_GROUP_ROWS`).

        Args:
            batch: every column name -> equal-length lists or 1-D arrays (extra keys are ignored).
        Returns:
            None.
        Raises:
            KeyError: a column missing from ``batch``.
            OSError: the file cannot be written.
        """
        missing = [n for n in self.names if n not in batch]
        if missing:
            raise KeyError(f"records: batch lacks columns {missing}")
        n = len(batch[self.names[0]])
        if self.parquet:
            import pyarrow as pa

            arrays = [pa.array(batch[f.name] if isinstance(batch[f.name], list) else np.asarray(batch[f.name]),
                               type=f.type) for f in self.schema]
            self._buf.append(pa.Table.from_arrays(arrays, schema=self.schema))
            self._buffered += n
            if self._buffered >= ROW_GROUP_ROWS:
                self._flush_groups()
        else:
            self._csv.writerows([[_plain(batch[k][r]) for k in self.names] for r in range(n)])
        self.rows += n

    def _flush_groups(self) -> None:
        import pyarrow as pa

        if not self._buf:
            return
        table = pa.concat_tables(self._buf)
        self._writer.write_table(table, row_group_size=max(ROW_GROUP_ROWS, table.num_rows))
        self._buf, self._buffered = [], 0

    def rows_on_disk(self) -> int:
        """The rows in the finished file, read from the file itself.

        Returns:
            The row count after :meth:`close` (committed or not); 0 while open or when there is no file.
        Raises:
            OSError: the file cannot be read.
        """
        path = self.path if self._committed else self.partial
        if not os.path.exists(path) or self._writer is not None or self._fh is not None:
            return 0
        if self.parquet:
            import pyarrow.parquet as pq

            return int(pq.read_metadata(path).num_rows)
        with open(path, newline="") as f:
            return max(sum(1 for _ in f) - 1, 0)

    @property
    def finished_path(self) -> str | None:
        """Where the finished file is now (its ``.partial`` name until :meth:`commit`), None if there is none."""
        path = self.path if self._committed else self.partial
        return path if self._closed and os.path.exists(path) else None

    def close(self, commit: bool = True) -> str | None:
        """Finish the file.

        Args:
            commit: give it its final name now (else at :meth:`commit`, so that a run can put all its outputs in
                place together).
        Returns:
            The final file name (``frames.parquet`` or ``frames.csv``), or None if no row was written (then no file
            is left).
        Raises:
            OSError: the file cannot be finished or renamed.
        """
        if self._writer is not None:
            self._flush_groups()
            self._writer.close()
            self._writer = None
        if self._fh is not None:
            self._fh.close()
            self._fh = None
        self._closed = True
        if not os.path.exists(self.partial) and not self._committed:
            return None
        if self.rows == 0:
            _drop(self.partial)
            return None
        if commit:
            self.commit()
        return os.path.basename(self.path)

    def commit(self) -> None:
        """Give the finished file its final name (after ``close(commit=False)``; once, later calls do nothing).

        Returns:
            None.
        Raises:
            OSError: the rename fails.
        """
        if self._closed and not self._committed and os.path.exists(self.partial):
            os.replace(self.partial, self.path)
            self._committed = True


def _plain(v):
    return v.item() if isinstance(v, np.generic) else v


__all__ = ["GROUPS", "ROW_GROUP_ROWS", "RecordWriter", "columns", "lock_folder", "schema", "unlock_folder",
           "video_id"]


def lock_folder(out: str, name: str, what: str = "run", hint: str = "") -> str:
    """Make an output folder and take its lock: a file ``name`` holding this process's pid. A second writer into
    the same folder is refused while the first lives; a lock left by a dead process is taken over.

    Args:
        out: the output folder (made if absent).
        name: the lock file's name inside it (e.g. ``".relvis.lock"``).
        what: what holds the folder, for the message ("run", "batch").
        hint: appended to the refusal, e.g. "; wait for it or choose another --out".

    Returns:
        The lock's path (give it to :func:`unlock_folder`).

    Raises:
        InputError: the folder cannot be written, or a live process holds its lock.
    """
    from .errors import InputError

    try:
        os.makedirs(out, exist_ok=True)
    except OSError as e:
        raise InputError(f"output directory {out!r} cannot be written: {e.strerror or e}") from None
    lock = os.path.join(out, name)
    for _ in range(2):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            pid = _lock_pid(lock)
            if pid is not None and pid != os.getpid() and _alive(pid):
                raise InputError(f"output directory {out!r} is in use by another {what} (pid {pid}){hint}") from None
            unlock_folder(lock)  # stale: its process is gone
            continue
        except OSError as e:
            raise InputError(f"output directory {out!r} cannot be written: {e.strerror or e}") from None
        with os.fdopen(fd, "w") as f:
            f.write(f"{os.getpid()}\n")
        return lock
    raise InputError(f"output directory {out!r}: cannot take its lock {lock}")


def unlock_folder(lock: str) -> None:
    """Remove a lock taken by :func:`lock_folder` (one already gone is fine).

    Args:
        lock: its path.

    Raises:
        Nothing.
    """
    try:
        os.remove(lock)
    except FileNotFoundError:
        pass


def _lock_pid(path: str) -> int | None:
    try:
        with open(path) as f:
            return int(f.read().strip() or -1)
    except (OSError, ValueError):
        return None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
