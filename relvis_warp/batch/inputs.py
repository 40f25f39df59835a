"""What ``relvis batch`` processes: INPUTS (files, globs, folders, manifests) resolved to one :class:`Job` per video.

* A video file is one job; a path that does not exist is one job too (it ends ``failed``, "no such file"), so a
  missing file never stops the others.
* A glob (``*``, ``?``, ``[``) is expanded (``**`` recurses); a glob that matches nothing is bad input.
* A folder is searched recursively for video files (:data:`VIDEO_EXTENSIONS`), in sorted order; a folder holding
  ``cam0/data.csv`` is one image-sequence job.
* A manifest is a ``.csv`` or ``.parquet`` file with a ``video`` column and optional ``imu``, ``imu_format``,
  ``imu_columns`` and ``frames_csv`` columns; relative paths are resolved against the manifest's folder, and an
  empty cell means "none".

Every job carries its ``video_id``: ``"v"`` and :func:`relvis_warp.records.video_id` (16 hex digits of SHA-256
over the absolute path and size). The letter keeps hive partitioning from reading an all-digit id as an integer.
The same video named twice is one job.
"""

from __future__ import annotations

import glob
import os
from dataclasses import dataclass

from ..errors import InputError
from ..records import video_id

__all__ = ["IMU_FORMATS", "MANIFEST_COLUMNS", "VIDEO_EXTENSIONS", "Job", "batch_id", "read_manifest",
           "resolve_inputs"]

#: file name endings a folder search takes as videos
VIDEO_EXTENSIONS = (".mp4", ".mov", ".avi", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg", ".ts", ".mts", ".wmv", ".flv",
                    ".y4m", ".h264", ".h265", ".hevc")
#: the columns a manifest may have (``video`` is required)
MANIFEST_COLUMNS = ("video", "imu", "imu_format", "imu_columns", "frames_csv")
#: the IMU layouts a manifest's ``imu_format`` may name
IMU_FORMATS = ("auto", "asl", "phone", "xio", "csv")
_MANIFESTS = (".csv", ".parquet", ".pq")


@dataclass(frozen=True)
class Job:
    """One video of a batch.

    Args:
        video: the video's absolute path (or image-sequence folder).
        video_id: :func:`batch_id` of the path and size.
        size: the file's size in bytes, None when it does not exist (or for a folder).
        imu: the IMU log's absolute path, or None.
        imu_format: the log's layout (:data:`IMU_FORMATS`).
        imu_columns: with ``imu_format="csv"``, the column of each field, or None.
        frames_csv: per-frame timestamps' absolute path, or None.

    Raises:
        Nothing beyond the dataclass constructor.

    Examples:
        >>> from relvis_warp.batch.inputs import Job
        >>> job = Job(video="clip.mp4", video_id="v0123", imu="imu.csv")
        >>> job.video, job.imu_format
        ('clip.mp4', 'auto')
    """

    video: str
    video_id: str
    size: int | None = None
    imu: str | None = None
    imu_format: str = "auto"
    imu_columns: str | None = None
    frames_csv: str | None = None


def batch_id(path: str, size: int | None) -> str:
    """The batch's id of a video: ``"v"`` + :func:`relvis_warp.records.video_id` (the letter keeps it a string under
    hive partitioning's type inference).

    Args:
        path: the video's path.
        size: its size in bytes, or None.

    Returns:
        ``"v"`` and 16 lowercase hex digits.

    Raises:
        Nothing beyond ``os.path.abspath``.
    """
    return "v" + video_id(path, size)


def _job(video: str, **kw) -> Job:
    path = os.path.abspath(video)
    size = os.path.getsize(path) if os.path.isfile(path) else None
    return Job(video=path, video_id=batch_id(path, size), size=size, **kw)


def _is_sequence(folder: str) -> bool:
    return os.path.isfile(os.path.join(folder, "cam0", "data.csv"))


def _folder(folder: str) -> list[str]:
    if _is_sequence(folder):
        return [folder]
    found = []
    for root, dirs, files in os.walk(folder):
        dirs.sort()
        seqs = [d for d in dirs if _is_sequence(os.path.join(root, d))]
        found += [os.path.join(root, d) for d in seqs]
        dirs[:] = [d for d in dirs if d not in seqs and not d.startswith(".")]
        found += [os.path.join(root, f) for f in sorted(files) if f.lower().endswith(VIDEO_EXTENSIONS)]
    return sorted(found)


def _cell(value) -> str | None:
    if value is None:
        return None
    text = str(value).strip()
    return text or None


def _resolved(row: dict, name: str, base: str) -> str | None:
    v = _cell(row.get(name))
    return None if v is None else os.path.join(base, os.path.expanduser(v))


def read_manifest(path: str) -> list[Job]:
    """A manifest's jobs (see the module docstring).

    Args:
        path: a ``.csv`` or ``.parquet`` manifest.

    Returns:
        One :class:`Job` per row, in order.

    Raises:
        InputError: no ``video`` column, an empty ``video`` cell, an unknown ``imu_format``, an unreadable file
            (the message names the manifest and the line or row).
    """
    base = os.path.dirname(os.path.abspath(path))
    if path.lower().endswith(".csv"):
        from ..io.table import read_table

        t = read_table(path)
        header = list(t.header)
        rows = [dict(zip(header, r, strict=False)) for r in t.rows]
        where = [int(n) for n in t.lines]
    else:
        try:
            import pyarrow.parquet as pq

            table = pq.read_table(path)
        except ImportError:
            raise InputError("a Parquet manifest needs pyarrow (the stream extra)", path=path) from None
        except Exception as e:  # noqa: BLE001 - pyarrow's errors have no common base: a bad file is bad input
            raise InputError(f"cannot read the manifest: {e}", path=path) from None
        header = table.column_names
        rows = table.to_pylist()
        where = list(range(1, len(rows) + 1))
    if "video" not in header:
        raise InputError(f"a manifest needs a 'video' column; it has {header}", path=path)
    jobs = []
    for row, line in zip(rows, where, strict=True):
        video = _cell(row.get("video"))
        if video is None:
            raise InputError("empty video cell", path=path, line=line, column="video")

        fmt = _cell(row.get("imu_format")) or "auto"
        if fmt not in IMU_FORMATS:
            raise InputError(f"unknown IMU format; expected one of {IMU_FORMATS}", path=path, line=line,
                             column="imu_format", value=fmt)
        jobs.append(_job(os.path.join(base, os.path.expanduser(video)), imu=_resolved(row, "imu", base), imu_format=fmt,
                         imu_columns=_cell(row.get("imu_columns")), frames_csv=_resolved(row, "frames_csv", base)))
    return jobs


def resolve_inputs(inputs) -> list[Job]:
    """INPUTS (video files, globs, folders, manifests) as jobs, in the order given, each video once.

    Args:
        inputs: the paths, globs and manifests (strings or ``os.PathLike``).

    Returns:
        The jobs (a video named twice keeps its first job).

    Raises:
        InputError: no inputs, a glob that matches nothing, a folder with no video, a bad manifest.
    """
    jobs: list[Job] = []
    for item in inputs:
        text = os.fspath(item)
        if any(c in text for c in "*?[") and not os.path.exists(text):
            paths = sorted(glob.glob(text, recursive=True))
            if not paths:
                raise InputError("the glob matches no file", value=text)
            for p in paths:
                jobs += [_job(v) for v in (_folder(p) if os.path.isdir(p) else [p])]
        elif os.path.isdir(text):
            found = _folder(text)
            if not found:
                raise InputError(f"no video file ({', '.join(VIDEO_EXTENSIONS[:4])}, ...) in the folder", path=text)
            jobs += [_job(v) for v in found]
        elif text.lower().endswith(_MANIFESTS) and os.path.isfile(text):
            jobs += read_manifest(text)
        else:
            jobs.append(_job(text))  # a missing file too: it becomes a failed row, the others go on
    if not jobs:
        raise InputError("no inputs: name video files, globs, folders or a manifest")
    seen, out = set(), []
    for j in jobs:
        if j.video_id not in seen:
            seen.add(j.video_id)
            out.append(j)
    return out
