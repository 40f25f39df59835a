"""The output folder of ``relvis batch``: one hive-partitioned dataset, one row per input, nothing half-written.

Layout of ``DIR``::

    frames/video_id=<id>/part-0.parquet   a video's records (relvis run's columns and a video_id column)
    videos.parquet                        one row per input: status done | partial | failed | pending, ...
    videos/<id>/summary.json              the video's summary.json (and plots) as relvis run writes them
    _work/                                per-video staging folders and attempt counters (removed when done)
    batch.log                             Ray's own log lines of the CLI's runs

``pyarrow.dataset.dataset(DIR/frames, partitioning="hive")`` reads every video: only complete files carry a
``part-*.parquet`` name (a file is written in ``_work`` and renamed into its partition), and ids always hold a
letter, so the partition key stays a string equal to the files' own ``video_id`` column. ``videos.parquet`` is
rewritten through a temporary name after each video, so it is valid whenever a batch stops.
"""

from __future__ import annotations

import os
import shutil

from ..errors import InputError
from ..records import lock_folder, unlock_folder

__all__ = ["FRAMES", "LOCK", "PART", "STATUSES", "VIDEOS", "VIDEO_COLUMNS", "WORK", "acquire", "open_dataset",
           "part_path", "publish_frames", "read_videos", "release", "remove_partition", "stage_frames",
           "staged_path", "write_videos"]

FRAMES = "frames"
VIDEOS = "videos.parquet"
WORK = "_work"
PART = "part-0.parquet"
LOCK = ".relvis-batch.lock"
#: a row's status: done (every frame), partial (the stream stopped early; its frames are in the dataset), failed
#: (no frames: the reason is in ``error``), pending (not finished when the batch stopped)
STATUSES = ("done", "partial", "failed", "pending")
#: videos.parquet's columns and their pyarrow types
VIDEO_COLUMNS = (("path", "string"), ("video_id", "string"), ("status", "string"), ("frames", "int64"),
                 ("seconds", "float64"), ("fps", "float64"), ("error", "string"), ("attempts", "int64"),
                 ("imu", "string"), ("frames_csv", "string"), ("device", "string"), ("relvis_warp", "string"),
                 ("warp", "string"), ("run_id", "string"), ("finished", "string"), ("options", "string"))


def part_path(out: str, vid: str) -> str:
    """Where a video's records live in the dataset.

    Args:
        out: the batch's output folder.
        vid: the video's id.

    Returns:
        ``out/frames/video_id=<vid>/part-0.parquet``.

    Raises:
        Nothing.
    """
    return os.path.join(out, FRAMES, f"video_id={vid}", PART)


def staged_path(out: str, vid: str) -> str:
    """Where a worker leaves a video's finished partition file for the driver to publish (under ``_work``, which a
    dataset scan ignores).

    Args:
        out: the batch's output folder.
        vid: the video's id.

    Returns:
        ``DIR/_work/<vid>.parquet``.

    Raises:
        Nothing.
    """
    return os.path.join(out, WORK, vid + ".parquet")


def stage_frames(out: str, vid: str, frames_parquet: str, run_id: str) -> int:
    """Turn a finished run's ``frames.parquet`` into the video's partition file (its columns and a ``video_id``
    column) at :func:`staged_path`, for :func:`publish_frames`.

    Args:
        out: the batch's output folder.
        vid: the video's id.
        frames_parquet: the run's finished ``frames.parquet`` (removed once staged).
        run_id: the batch run's id (kept in the file's schema metadata).

    Returns:
        The rows staged.

    Raises:
        OSError: the file cannot be read or written.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    from ..records import ROW_GROUP_ROWS

    table = pq.read_table(frames_parquet)
    field = pa.field("video_id", pa.string(), nullable=False,
                     metadata={"unit": "", "description": "the video's id: 'v' and 16 hex digits of SHA-256 over "
                               "its absolute path and size (also the partition key)"})
    table = table.append_column(field, pa.array([vid] * table.num_rows, pa.string()))
    meta = dict(table.schema.metadata or {})
    meta[b"batch_run_id"] = run_id.encode()
    table = table.replace_schema_metadata(meta)
    pq.write_table(table, staged_path(out, vid), row_group_size=ROW_GROUP_ROWS)
    os.remove(frames_parquet)
    return table.num_rows


def publish_frames(out: str, vid: str) -> None:
    """Rename a staged partition file into the dataset (the file replaced whole, or not at all). The driver does
    this when the video's row reaches it, so the dataset never holds a video that ``videos.parquet`` does not
    record as done or partial, whatever happens to a worker or to the driver.

    Args:
        out: the batch's output folder.
        vid: the video's id.

    Returns:
        None.

    Raises:
        OSError: the staged file is missing or cannot be renamed.
    """
    dest = part_path(out, vid)
    os.makedirs(os.path.dirname(dest), exist_ok=True)
    os.replace(staged_path(out, vid), dest)


def remove_partition(out: str, vid: str) -> None:
    """Remove a video's partition (a video that now fails must not keep an earlier run's frames in the dataset).

    Args:
        out: the batch's output folder.
        vid: the video's id.

    Returns:
        None.

    Raises:
        OSError: the folder cannot be removed.
    """
    shutil.rmtree(os.path.dirname(part_path(out, vid)), ignore_errors=True)


def _schema():
    import pyarrow as pa

    types = {"string": pa.string(), "int64": pa.int64(), "float64": pa.float64()}
    return pa.schema([pa.field(n, types[t]) for n, t in VIDEO_COLUMNS])


def read_videos(out: str) -> list[dict]:
    """The rows of ``out/videos.parquet``.

    Args:
        out: the batch's output folder.

    Returns:
        One dict per row (empty when there is no file yet).

    Raises:
        InputError: the file exists but is not a videos table.
    """
    path = os.path.join(out, VIDEOS)
    if not os.path.exists(path):
        return []
    import pyarrow.parquet as pq

    try:
        rows = pq.read_table(path).to_pylist()
    except Exception as e:  # noqa: BLE001 - pyarrow's errors have no common base
        raise InputError(f"not a relvis batch table: {e}", path=path) from None
    if rows and "video_id" not in rows[0]:
        raise InputError("not a relvis batch table (no video_id column)", path=path)
    return rows


def write_videos(out: str, rows) -> None:
    """Write ``out/videos.parquet`` atomically (a temporary name, then a rename).

    Args:
        out: the batch's output folder.
        rows: dicts with :data:`VIDEO_COLUMNS` (missing keys are null).

    Returns:
        None.

    Raises:
        OSError: the file cannot be written.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    schema = _schema()
    table = pa.Table.from_pylist([{n: r.get(n) for n in schema.names} for r in rows], schema=schema)
    tmp = os.path.join(out, "." + VIDEOS + ".partial")
    pq.write_table(table, tmp)
    os.replace(tmp, os.path.join(out, VIDEOS))


def open_dataset(out: str):
    """Every video's records as one ``pyarrow.dataset``, over the union of the files' schemas (videos with and
    without an IMU log have different columns; pyarrow's default takes the first file's schema).

    Args:
        out: the batch's output folder.

    Returns:
        A ``pyarrow.dataset.Dataset`` partitioned by ``video_id`` (a string).

    Raises:
        InputError: ``out`` has no ``frames`` folder.
    """
    import pyarrow as pa
    import pyarrow.dataset as ds
    import pyarrow.parquet as pq

    root = os.path.join(out, FRAMES)
    if not os.path.isdir(root):
        raise InputError("no frames folder: not a relvis batch output", path=out)
    files = ds.dataset(root, partitioning="hive").files
    schema = pa.unify_schemas([pq.read_schema(f) for f in files]) if files else None
    part = ds.partitioning(pa.schema([("video_id", pa.string())]), flavor="hive")
    return ds.dataset(root, schema=schema, partitioning=part)


def acquire(out: str) -> str:
    """Take the output folder's batch lock (:func:`relvis_warp.records.lock_folder`, ``.relvis-batch.lock``).

    Args:
        out: the batch's output folder (made if absent).

    Returns:
        The lock's path.

    Raises:
        InputError: the folder cannot be written, or another live batch holds it.
    """
    return lock_folder(out, LOCK, "batch")


def release(lock: str) -> None:
    """Remove a lock taken by :func:`acquire`.

    Args:
        lock: its path.

    Returns:
        None.

    Raises:
        Nothing (a lock already gone is fine).
    """
    unlock_folder(lock)


