"""``relvis batch`` on Ray Data: one row per video, an actor pool that runs ``relvis run``'s path on each.

The plan: ``ray.data.from_items`` (one block per video, so a lost block loses one video) ->
``map_batches(VideoWorker, batch_size=1)`` on an actor pool of ``workers`` actors (one task in flight each; Ray
Data's backpressure feeds them) -> the driver iterates the results as they finish, renames each finished video's
staged file into the dataset and rewrites ``videos.parquet`` after each. Each actor initialises Warp, loads the
kernels (a three-frame warm-up run) and sets its CPU threads once, then runs :func:`relvis_warp.pipeline.run_video`
per video (:func:`process_video`).

Failures: a video that cannot be read, decoded or aligned is a ``failed`` row returned by the actor (the others go
on). A worker process that dies mid-video is restarted by Ray (``max_restarts=-1``) and the video retried up to
``retries`` times (``max_task_retries``); after that Ray Data drops its block (``DataContext.max_errored_blocks =
-1``) and the driver records it ``failed`` from the attempt counter the actor keeps on disk. A video lost without
having started (a queued task on a dying actor) is run again in a further pass.

Fault injection for tests: ``RELVIS_BATCH_FAULT=NAME[:N]`` (read by the driver) makes the actor ``os._exit(1)`` when
it starts the video whose file name is NAME, on its first N attempts (every attempt without N).
"""

from __future__ import annotations

import contextlib
import datetime
import json
import os
import shutil
import sys
import tempfile
import time
import uuid
import warnings
from dataclasses import asdict, dataclass, field

import numpy as np

from ..errors import InputError, RelvisError
from ..pipeline import PipelineConfig, run_video, versions
from .inputs import Job
from .outputs import (
    WORK,
    acquire,
    part_path,
    publish_frames,
    read_videos,
    release,
    remove_partition,
    stage_frames,
    write_videos,
)

__all__ = ["FAULT_ENV", "BatchResult", "VideoWorker", "options_key", "process_video", "run_batch"]

#: the fault-injection variable (see the module docstring)
FAULT_ENV = "RELVIS_BATCH_FAULT"


def options_key(config: PipelineConfig, backend: str, frame_time: str) -> str:
    """The per-video options that change the records, as canonical JSON: a rerun redoes a ``done`` video whose
    options differ.

    Args:
        config: the batch's configuration (its ``out``, ``progress`` and ``plots`` do not count).
        backend: the decoder.
        frame_time: the frames-CSV reference instant.

    Returns:
        A JSON string.

    Raises:
        Nothing beyond ``json.dumps``.
    """
    d = {k: v for k, v in asdict(config).items() if k not in ("out", "progress", "plots")}
    d.update(backend=backend, frame_time=frame_time)
    return json.dumps(d, sort_keys=True, default=str)


def _bump(path: str) -> int:
    try:
        with open(path) as f:
            n = int(f.read().strip() or 0)
    except (OSError, ValueError):
        n = 0
    with open(path, "w") as f:
        f.write(str(n + 1))
    return n + 1


def _attempts(out: str, vid: str) -> int:
    try:
        with open(os.path.join(out, WORK, vid + ".attempts")) as f:
            return int(f.read().strip() or 0)
    except (OSError, ValueError):
        return 0


def _faulty(fault: str | None, video: str, attempt: int) -> bool:
    if not fault:
        return False
    name, _, times = fault.partition(":")
    return os.path.basename(video) == name and (not times or attempt <= int(times))


def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


def process_video(job: dict, out: str, config: dict, *, run_id: str, backend: str = "auto",
                  frame_time: str = "frame_mid", fault: str | None = None) -> dict:
    """One video of a batch: ``relvis run``'s path into a staging folder, its records staged as the video's
    partition file (:func:`~relvis_warp.batch.outputs.stage_frames`; the driver publishes it when the row arrives).

    Args:
        job: a :class:`~relvis_warp.batch.inputs.Job` as a dict.
        out: the batch's output folder.
        config: :class:`~relvis_warp.pipeline.PipelineConfig` fields (``out`` is replaced by the staging folder).
        run_id: the batch run's id.
        backend: the decoder.
        frame_time: the frames-CSV reference instant.
        fault: the fault-injection setting (see the module docstring), or None.

    Returns:
        The video's ``videos.parquet`` row (:data:`~relvis_warp.batch.outputs.VIDEO_COLUMNS`).

    Raises:
        Nothing for bad input (a ``failed`` row says it); the process exits when ``fault`` names the video.
    """
    vid = job["video_id"]
    work = os.path.join(out, WORK)
    os.makedirs(work, exist_ok=True)
    attempt = _bump(os.path.join(work, vid + ".attempts"))
    if _faulty(fault, job["video"], attempt):
        os._exit(1)  # a worker killed mid-video, for the retry tests
    stage = os.path.join(work, vid)
    shutil.rmtree(stage, ignore_errors=True)  # an earlier attempt's leftovers
    v = versions()
    row = {"path": job["video"], "video_id": vid, "status": "failed", "frames": 0, "seconds": 0.0, "fps": 0.0,
           "error": None, "attempts": attempt, "imu": job.get("imu"), "frames_csv": job.get("frames_csv"),
           "device": None, "relvis_warp": v["relvis_warp"], "warp": v["warp"], "run_id": run_id}
    t0 = time.perf_counter()
    summary = None
    try:
        cfg = PipelineConfig(**{**config, "out": stage, "progress": False})
        summary = run_video(job["video"], cfg, imu=job.get("imu"), imu_format=job.get("imu_format") or "auto",
                            imu_columns=job.get("imu_columns"), frames_csv=job.get("frames_csv"),
                            frame_time=frame_time, backend=backend)
    except KeyboardInterrupt:
        row.update(status="pending", error="interrupted")
    except FileNotFoundError as e:
        row["error"] = f"{e.filename or job['video']}: no such file"
    except PermissionError as e:
        row["error"] = f"{e.filename or job['video']}: permission denied"
    except (RelvisError, ValueError, OSError) as e:
        row["error"] = " ".join(str(e).split())
    except Exception as e:  # noqa: BLE001 - a bug on one video must not stop the others; the row says what it was
        row["error"] = f"internal error: {type(e).__name__}: {e}"
    row["seconds"] = time.perf_counter() - t0
    if summary is not None:
        row["device"] = summary.device
        frames = os.path.join(stage, "frames.parquet")
        if summary.interrupted:
            row.update(status="pending", error="interrupted")
        elif summary.frames and os.path.exists(frames):
            row["frames"] = stage_frames(out, vid, frames, run_id)  # the driver publishes it
            clean = summary.error is None and summary.stopped == "end of stream"
            row.update(status="done" if clean else "partial", error=summary.error)
        else:
            row["error"] = summary.error or "no frames"
    row["fps"] = row["frames"] / row["seconds"] if row["seconds"] > 0 else 0.0
    row["finished"] = _now()
    if os.path.isdir(stage):  # summary.json and plots, beside the dataset
        dest = os.path.join(out, "videos", vid)
        shutil.rmtree(dest, ignore_errors=True)
        os.makedirs(os.path.dirname(dest), exist_ok=True)
        os.replace(stage, dest)
    return row


class VideoWorker:
    """The Ray Data actor: Warp, its kernels and the CPU threads set up once, then many videos.

    Args:
        out: the batch's output folder.
        config: :class:`~relvis_warp.pipeline.PipelineConfig` fields without ``out``.
        run_id: the batch run's id.
        backend: the decoder.
        frame_time: the frames-CSV reference instant.
        threads: CPU threads of each run (None: the process's default).
        fault: the fault-injection setting, or None.

    Raises:
        Nothing: a failed warm-up only costs the first video its kernel loading.

    Examples:
        Ray Data builds one per worker; called directly it is a plain object (a missing file is a failed row):

        >>> import json, tempfile
        >>> from dataclasses import asdict
        >>> import numpy as np
        >>> from relvis_warp.batch import resolve_inputs
        >>> from relvis_warp.batch.runner import VideoWorker
        >>> (job,) = resolve_inputs(["/nonexistent/clip.mp4"])
        >>> w = VideoWorker(tempfile.mkdtemp(), {"device": "cpu", "plots": False}, run_id="r1")
        >>> res = w({"job": np.array([json.dumps(asdict(job))], dtype=object)})
        >>> row = json.loads(res["result"][0])
        >>> row["status"], row["error"]
        ('failed', '/nonexistent/clip.mp4: no such file or directory')
    """

    def __init__(self, out: str, config: dict, run_id: str, backend: str = "auto", frame_time: str = "frame_mid",
                 threads: int | None = None, fault: str | None = None):
        from .._arrays import init
        from ..parallel import set_cpu_threads

        self.out, self.config, self.run_id = out, dict(config), run_id
        self.backend, self.frame_time, self.fault = backend, frame_time, fault
        init()
        if threads:
            set_cpu_threads(int(threads))
        self._warm_up()

    def _warm_up(self) -> None:
        """Three small frames through the batch's configuration: Warp loads the kernels now, not on the first video."""
        from ..pipeline import Pipeline

        frames = [(i * 33_000_000, np.full((16, 16, 3), 40 * i, np.uint8)) for i in range(3)]
        try:
            with tempfile.TemporaryDirectory(prefix="relvis-warm-") as tmp:
                cfg = PipelineConfig(**{**self.config, "out": tmp, "plots": False, "progress": False,
                                        "max_frames": None})
                Pipeline(cfg).run(frames)
        except Exception:  # noqa: BLE001, S110 - warming is an optimisation; the videos report their own errors
            pass

    def __call__(self, batch: dict) -> dict:
        """Process the batch's videos (one, with ``batch_size=1``).

        Args:
            batch: ``{"job": array of Job JSON strings}``.

        Returns:
            ``{"result": array of row JSON strings}``, one per job.

        Raises:
            Nothing for bad input (see :func:`process_video`).
        """
        rows = [process_video(json.loads(str(j)), self.out, self.config, run_id=self.run_id, backend=self.backend,
                              frame_time=self.frame_time, fault=self.fault) for j in batch["job"]]
        return {"result": np.array([json.dumps(r) for r in rows], dtype=object)}


@dataclass
class BatchResult:
    """What a batch did.

    Args:
        out: the output folder.
        rows: the ``videos.parquet`` rows of this batch's inputs, in input order.
        processed: videos run this time (the others were ``done`` before and skipped).
        seconds: the batch's wall time.
        stopped: ``"end"``, ``"interrupted"`` or ``"terminated"``.
        run_id: this run's id (in the rows it wrote and in the partition files' metadata).

    Raises:
        Nothing beyond the dataclass constructor.

    Examples:
        >>> from relvis_warp.batch.runner import BatchResult
        >>> r = BatchResult(out="out", rows=[{"status": "done"}, {"status": "failed"}])
        >>> r.count("done"), r.stopped
        (1, 'end')
    """

    out: str
    rows: list = field(default_factory=list)
    processed: int = 0
    seconds: float = 0.0
    stopped: str = "end"
    run_id: str = ""

    def count(self, status: str) -> int:
        """Rows with a status.

        Args:
            status: ``done``, ``partial``, ``failed`` or ``pending``.

        Returns:
            How many rows have it.

        Raises:
            Nothing.
        """
        return sum(r["status"] == status for r in self.rows)


@contextlib.contextmanager
def _quiet_ray(log: str | None):
    """Ray's own output (its C++ and Python log lines, worker deaths) into ``log``, not the terminal: fds 1 and 2 are
    pointed at the file while Ray runs (Ray's processes inherit them). Yields the original stderr as a stream."""
    if log is None:
        yield sys.stderr
        return
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    term = os.fdopen(os.dup(saved[1]), "w")
    try:
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        yield term
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for f in (*saved, fd):
            os.close(f)
        term.close()


def _cuda_present() -> bool:
    try:
        import warp as wp

        return wp.get_cuda_device_count() > 0
    except Exception:  # noqa: BLE001 - no driver: no CUDA
        return False


def _progress(stream, n: int, total: int, t0: float, frames: int, failed: int) -> None:
    el = max(time.perf_counter() - t0, 1e-9)
    stream.write(f"\r{n}/{total} videos  {n / el:6.2f} videos/s  {frames / el:7.1f} frames/s  {failed} failed ")
    stream.flush()


def run_batch(jobs: list[Job], out: str, config: PipelineConfig, *, backend: str = "auto",
              frame_time: str = "frame_mid", workers: int = 1, gpus_per_worker: float | None = None,
              address: str | None = None, retries: int = 2, progress: bool | None = False,
              log: str | None = None) -> BatchResult:
    """Run every job on Ray Data into ``out`` (see :mod:`relvis_warp.batch.outputs` for the layout).

    A ``done`` row whose partition exists and whose options match is skipped; every other job is run.
    ``videos.parquet`` is rewritten after each video, so it is valid whenever the batch stops.

    Args:
        jobs: :func:`~relvis_warp.batch.inputs.resolve_inputs`' jobs.
        out: the output folder (made if absent; a batch takes its lock).
        config: the per-video settings (its ``out`` is ignored).
        backend: the decoder of every video.
        frame_time: the frames-CSV reference instant.
        workers: actors (videos processed at once), >= 1.
        gpus_per_worker: GPUs each actor reserves (None: 1 when CUDA is present and the device is not the CPU).
        address: None or ``"local"`` starts a local Ray (unless one is already initialised in this process);
            ``"auto"`` or ``"ray://host:port"`` joins a cluster (``out`` must then be on a shared file system).
        retries: reruns of a video whose worker process died, >= 0.
        progress: one progress line on stderr (None: when stderr is a terminal).
        log: a file for Ray's own output while it runs (None: leave it on the terminal).

    Returns:
        The :class:`BatchResult`; on Ctrl-C / SIGTERM its ``stopped`` says so and unfinished videos are ``pending``.

    Raises:
        InputError: bad ``workers``, ``retries`` or ``gpus_per_worker``, an output folder that cannot be written or
            is in use by another batch.
        ImportError: Ray Data is not installed (the ``scale`` extra).
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise InputError(f"--workers must be an integer >= 1, got {workers!r}")
    if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
        raise InputError(f"--retries must be an integer >= 0, got {retries!r}")
    if gpus_per_worker is not None and not gpus_per_worker >= 0:
        raise InputError(f"--gpus-per-worker must be >= 0, got {gpus_per_worker!r}")
    import ray  # noqa: F401 - the scale extra, checked before any work

    t0 = time.perf_counter()
    run_id = uuid.uuid4().hex[:12]
    result = BatchResult(out=out, run_id=run_id)
    lock = acquire(out)
    try:
        opts = options_key(config, backend, frame_time)
        rows = {r["video_id"]: r for r in read_videos(out)}
        todo = []
        for j in jobs:
            old = rows.get(j.video_id)
            if old and old["status"] == "done" and old.get("options") == opts and \
                    os.path.exists(part_path(out, j.video_id)):
                continue
            rows[j.video_id] = {"path": j.video, "video_id": j.video_id, "status": "pending", "frames": 0,
                                "attempts": 0, "imu": j.imu, "frames_csv": j.frames_csv, "run_id": run_id,
                                "options": opts}
            todo.append(j)
        for j in todo:  # a video to (re)do has no partition until its new row arrives
            remove_partition(out, j.video_id)
            with contextlib.suppress(FileNotFoundError):
                os.remove(os.path.join(out, WORK, j.video_id + ".attempts"))
        write_videos(out, rows.values())
        result.processed = len(todo)
        if todo:
            _execute(todo, out, config, rows, opts, result, backend=backend, frame_time=frame_time, workers=workers,
                     gpus=gpus_per_worker, address=address, retries=retries, progress=progress, log=log, t0=t0)
        _tidy(out, todo)
        result.rows = [rows[j.video_id] for j in jobs]
    finally:
        release(lock)
    result.seconds = time.perf_counter() - t0
    return result


def _tidy(out: str, todo) -> None:
    """The attempt counters and unpublished staged files of this batch's videos go, then an empty staging folder."""
    work = os.path.join(out, WORK)
    for j in todo:
        for name in (j.video_id + ".attempts", j.video_id + ".parquet"):
            with contextlib.suppress(FileNotFoundError):
                os.remove(os.path.join(work, name))
    with contextlib.suppress(OSError):
        os.rmdir(work)


def _execute(todo, out, config, rows, opts, result, *, backend, frame_time, workers, gpus, address, retries, progress,
             log, t0):
    """The Ray part of :func:`run_batch`: passes over the videos not yet returned, each row recorded as it comes."""
    import ray

    cfg = {k: v for k, v in asdict(config).items() if k != "out"}
    if gpus is None:
        gpus = 1.0 if config.device != "cpu" and _cuda_present() else 0.0
    fault = os.environ.get(FAULT_ENV) or None
    total, done_frames, failed, n = len(todo), 0, 0, 0
    with _quiet_ray(log) as term, warnings.catch_warnings():
        # Ray's deprecation notices and its ResourceWarnings are not the batch's output
        for cat in (DeprecationWarning, PendingDeprecationWarning, FutureWarning, ResourceWarning):
            warnings.simplefilter("ignore", cat)
        show = term.isatty() if progress is None else bool(progress)
        started = not ray.is_initialized()
        if started:
            import logging

            kw = {"include_dashboard": False} if address in (None, "local") else {}
            ray.init(address=address or "local", log_to_driver=False, logging_level=logging.WARNING, **kw)
        try:
            cpus = float(ray.cluster_resources().get("CPU", 1.0))
            node_cpus = max((float(nd["Resources"].get("CPU", 0)) for nd in ray.nodes() if nd.get("Alive")),
                            default=cpus)
            per = max(1, int(min(cpus // workers, node_cpus)))
            remaining = list(todo)
            for _pass in range(retries + 2):
                got = set()
                for row in _dataset_pass(remaining, out, cfg, run_id=result.run_id, backend=backend,
                                         frame_time=frame_time, workers=workers, cpus=per, gpus=gpus, retries=retries,
                                         fault=fault):
                    row["options"] = opts
                    if row["status"] in ("done", "partial"):
                        publish_frames(out, row["video_id"])
                    rows[row["video_id"]] = row
                    got.add(row["video_id"])
                    n += 1
                    done_frames += row["frames"]
                    failed += row["status"] == "failed"
                    write_videos(out, rows.values())
                    if show:
                        _progress(term, n, total, t0, done_frames, failed)
                lost = [j for j in remaining if j.video_id not in got]
                remaining = []
                for j in lost:
                    tries = _attempts(out, j.video_id)
                    if tries > retries or _pass == retries + 1:
                        r = rows[j.video_id]
                        r.update(status="failed", attempts=tries, finished=_now(),
                                 error=f"the worker process died while processing it ({tries} attempt(s))")
                        failed += 1
                        n += 1
                    else:
                        remaining.append(j)  # lost before it ran (or with attempts left): another pass
                write_videos(out, rows.values())
                if not remaining:
                    break
        except KeyboardInterrupt as e:
            from ..pipeline import Terminated

            result.stopped = "terminated" if isinstance(e, Terminated) else "interrupted"
            write_videos(out, rows.values())
        finally:
            if show:
                term.write("\n")
                term.flush()
            if started:
                ray.shutdown()


def _dataset_pass(jobs, out, cfg, *, run_id, backend, frame_time, workers, cpus, gpus, retries, fault):
    """One Ray Data run over ``jobs``; yields each returned row (lost blocks yield nothing)."""
    import ray.data
    from ray.data import ActorPoolStrategy, DataContext

    ctx = DataContext.get_current()
    saved = ctx.max_errored_blocks, ctx.enable_progress_bars
    # a block whose worker died more than `retries` times is dropped, not fatal: the driver records the video
    ctx.max_errored_blocks, ctx.enable_progress_bars = -1, False
    try:
        items = [{"job": json.dumps(asdict(j))} for j in jobs]
        ds = ray.data.from_items(items, override_num_blocks=len(items))
        ds = ds.map_batches(
            VideoWorker, batch_size=1,
            compute=ActorPoolStrategy(size=min(workers, len(jobs)), max_tasks_in_flight_per_actor=1),
            fn_constructor_kwargs={"out": os.path.abspath(out), "config": cfg, "run_id": run_id, "backend": backend,
                                   "frame_time": frame_time, "threads": cpus if not gpus else None, "fault": fault},
            num_cpus=cpus, num_gpus=gpus or None, max_restarts=-1, max_task_retries=retries)
        for r in ds.iter_rows():
            yield json.loads(r["result"])
    finally:
        ctx.max_errored_blocks, ctx.enable_progress_bars = saved
