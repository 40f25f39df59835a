"""The streaming pipeline: a frame source and an IMU log through the per-frame device stage, into records.

Data path (one way): a decode thread fills a bounded queue (host decoders; a source of device frames is iterated on
the main thread) -> :mod:`relvis_warp.io.sync` aligns each frame to the
IMU log (:class:`~relvis_warp.io.sync.StreamAligner`, the same interpolation as ``align``) -> the device stage
:class:`relvis_warp.stream.FrameStream` (upload, fused pass, N_k view, FAST, result history; one CUDA graph per
frame on CUDA) -> host detectors and correspondence where they must run on the host -> one read-back per batch,
overlapped with the next batch -> records -> ``frames.parquet`` row groups, ``summary.json``, plots.

``Pipeline`` only orchestrates: it never touches the stage's buffers. The per-frame step allocates nothing and
never syncs; memory stays flat with stream length (every buffer is allocated once, records go to disk per batch).
Channel columns are named by colour (``peak_b``, ``peak_g``, ``peak_r``; ``gray`` for one channel), whatever
order the frames arrive in (a source's ``order`` attribute, else the configuration's).

Partial results survive: a source that ends early or breaks, a size change, an interrupt (KeyboardInterrupt)
or any error stops the loop, the frames done are flushed, ``frames.parquet`` is closed valid, and ``summary.json``
says what stopped the run.
"""

from __future__ import annotations

import json
import os
import queue
import signal
import sys
import threading
import time
import warnings
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from ._arrays import get_device, to_numpy
from .errors import InputError, RelvisError, RelvisWarning
from .io.imu import ImuLog
from .io.sync import StreamAligner, align
from .io.video import FrameSource
from .parallel import cpu_threads
from .records import GROUPS, RecordWriter, columns, lock_folder, unlock_folder, video_id
from .stream import FrameStream

__all__ = ["LOCK", "OUTPUTS", "Pipeline", "PipelineConfig", "RunSummary", "Terminated", "run_video", "versions"]

_DENSITY_FRAMES = 8  # frames kept for the feature-density-vs-k plot (k = 1 .. 4 over 5 end frames)

@dataclass
class PipelineConfig:
    """Settings of a run, checked when made.

    Args:
        out: the output folder (made if absent; a run takes its lock).
        k: frames superimposed (Eq. 48's sliding window), >= 1.
        maps: sensor groups (``accel``, ``gyro``, ``mag``, ``time``); groups the IMU log does not have are skipped
            (with no IMU log only ``time`` remains: the paper's camera-at-rest case).
        delta: Eq. 55's working range (> 0; 128 is scale 1).
        zero, out_of_range: the sensor-intensity policies of :func:`relvis_warp.frames.sensor_intensity`.
        display: N_k's uint8 view, ``"saturate"`` or ``"mean"``.
        order: the frames' channel order where the source does not set one (``"bgr"``, ``"rgb"``, ...).
        device: where the stage runs (None: :func:`relvis_warp.default_device`).
        batch: frames per read-back and per records batch (>= 1).
        queue: frames the decode thread may hold ahead (>= 1).
        max_frames: stop after this many frames (None: all).
        shift_ns: the camera-to-IMU clock offset, ``t_imu = t_cam + shift_ns`` (integer ns within +-2**62).
        snapshot: the frame (1-based) kept for the snapshot plot.
        plots: write the PNG plots.
        progress: a progress line on stderr (None: when stderr is a terminal).
        features: per-frame detectors: ``"fast"`` on the device (Warp FAST-9), ``"brisk"``, ``"orb"``, ``"sift"``
            OpenCV's on the host frame (one device-to-host copy a frame when frames live on the device).
        fast_threshold: FAST's threshold, 0-255.
        correspondence: temporal correspondence between frames ``n - corr_gap`` and ``n`` (matches, the vanishing
            point).
        corr_gap: that distance in frames (>= 1).

    Raises:
        InputError: any setting of the wrong type or out of its range (the message names it).

    Examples:
        >>> from relvis_warp.pipeline import PipelineConfig
        >>> cfg = PipelineConfig(out="run", k=4, device="cpu")
        >>> cfg.k, cfg.maps
        (4, ('accel', 'gyro', 'mag', 'time'))
        >>> try:
        ...     PipelineConfig(out="run", k=0)
        ... except ValueError as e:
        ...     print(type(e).__name__)
        ...
        InputError
    """

    out: str
    k: int = 2
    maps: tuple[str, ...] = ("accel", "gyro", "mag", "time")
    delta: float = 128.0
    zero: str = "previous"
    out_of_range: str = "black"
    display: str = "saturate"
    order: str = "bgr"
    device: str | None = None
    batch: int = 32
    queue: int = 8
    max_frames: int | None = None
    shift_ns: int = 0
    snapshot: int = 30
    plots: bool = True
    progress: bool | None = None
    #: feature detectors per frame: "fast" runs on the device (Warp FAST-9, no host round trip); "brisk", "orb",
    #: "sift" are OpenCV's on the host frame (one device-to-host copy a frame when frames live on the device)
    features: tuple[str, ...] = ()
    fast_threshold: int = 20
    #: temporal correspondence between frames n - corr_gap and n: matches, the vanishing point, mask agreement
    correspondence: bool = False
    corr_gap: int = 1

    def __post_init__(self):
        from .frames import DISPLAY_MODES, RANGE_POLICIES, ZERO_POLICIES

        bad = [g for g in self.maps if g not in GROUPS]
        if bad:
            raise InputError(f"maps: unknown sensor group(s) {bad}; expected some of {tuple(GROUPS)}")
        bad = [f for f in self.features if f not in ("fast", "brisk", "orb", "sift")]
        if bad:
            raise InputError(f"features: unknown detector(s) {bad}; expected some of fast, brisk, orb, sift")
        for name, lo in (("k", 1), ("batch", 1), ("queue", 1), ("corr_gap", 1), ("snapshot", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
                raise InputError(f"{name} must be an integer >= {lo}, got {v!r}")
        if self.max_frames is not None and (isinstance(self.max_frames, bool) or
                                            not isinstance(self.max_frames, (int, np.integer)) or self.max_frames < 1):
            raise InputError(f"max_frames must be a positive integer (or None for all frames), got {self.max_frames!r}")
        try:
            delta = float(self.delta)
        except (TypeError, ValueError):
            delta = float("nan")
        if not np.isfinite(delta) or delta <= 0:
            raise InputError(f"delta must be a positive finite number (Eq. 55's working range), got {self.delta!r}")
        for name, table in (("zero", ZERO_POLICIES), ("out_of_range", RANGE_POLICIES)):
            if getattr(self, name) not in table:
                raise InputError(f"{name}: expected one of {tuple(table)}, got {getattr(self, name)!r}")
        if self.display not in DISPLAY_MODES:
            raise InputError(f"display: expected one of {DISPLAY_MODES}, got {self.display!r}")
        if isinstance(self.shift_ns, bool) or not isinstance(self.shift_ns, (int, np.integer)) or \
                not -(2**62) <= int(self.shift_ns) <= 2**62:
            raise InputError(f"shift_ns must be an integer number of ns within +-2**62 (146 years), got "
                             f"{self.shift_ns!r}")
        if isinstance(self.fast_threshold, bool) or not isinstance(self.fast_threshold, (int, np.integer)) or \
                not 0 <= self.fast_threshold <= 255:
            raise InputError(f"fast_threshold must be an integer in [0, 255], got {self.fast_threshold!r}")


@dataclass
class RunSummary:
    """What a run did; written as ``summary.json`` (``docs/outputs.md`` describes every field).

    Args:
        frames: frames processed (the rows on disk).
        stopped: why the run ended: ``"end of stream"``, ``"truncated"``, ``"error"``, ``"interrupted"``,
            ``"terminated"``.
        error: the error's one-line message, or None.
        interrupted: stopped by SIGINT or SIGTERM.
        seconds, fps: the run's wall time and rate.
        device: where the stage ran.
        source, imu, config: the source's ``info()``, the IMU log's provenance, the configuration.
        axes: the sensor-map axes.
        outputs: the files the run wrote.
        alignment: frame counts ``in_range``, ``outside``, ``gaps`` (with an IMU log).
        warnings: the repairs warned during the run.
        feature_density: the feature-density table, when features ran.
        versions: :func:`versions`.

    Raises:
        Nothing beyond the dataclass constructor.

    Examples:
        >>> from relvis_warp.pipeline import RunSummary
        >>> s = RunSummary(frames=3)
        >>> s.frames, s.stopped, s.interrupted
        (3, 'end of stream', False)
    """

    frames: int = 0
    stopped: str = "end of stream"
    error: str | None = None
    interrupted: bool = False
    seconds: float = 0.0
    fps: float = 0.0
    device: str = ""
    source: dict = field(default_factory=dict)
    imu: dict = field(default_factory=dict)
    config: dict = field(default_factory=dict)
    axes: list = field(default_factory=list)
    outputs: list = field(default_factory=list)
    alignment: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    feature_density: dict = field(default_factory=dict)
    versions: dict = field(default_factory=dict)


def _progress_line(done: int, total: int | None, t0: float) -> str:
    el = max(time.perf_counter() - t0, 1e-9)
    rate = done / el
    if total:
        eta = (total - done) / rate if rate > 0 else float("inf")
        return f"\r{done}/{total} frames  {rate:6.1f} frames/s  ETA {eta:5.0f} s "
    return f"\r{done} frames  {rate:6.1f} frames/s "


class Pipeline:
    """Run a frame source (and optionally an IMU log) through the fused frame pass and write the records.

    Example::

        from relvis_warp.io import open_source, read_imu
        summary = Pipeline(PipelineConfig(out="out")).run(open_source("video.mp4"), read_imu("imu.csv", "phone"))

    Args:
        config: the run's :class:`PipelineConfig`.

    Raises:
        ValueError: an unknown ``config.device``.

    Examples:
        >>> import os, tempfile
        >>> import numpy as np
        >>> from relvis_warp.io.video import MemorySource
        >>> from relvis_warp.pipeline import Pipeline, PipelineConfig
        >>> tmp = tempfile.TemporaryDirectory()
        >>> frames = np.stack([np.full((8, 8, 3), 10 * i, np.uint8) for i in range(4)])
        >>> cfg = PipelineConfig(out=tmp.name, k=2, maps=("time",), device="cpu", plots=False)
        >>> summary = Pipeline(cfg).run(MemorySource(frames, fps=10), None)
        >>> summary.frames, summary.stopped
        (4, 'end of stream')
        >>> "frames.parquet" in os.listdir(tmp.name)
        True
        >>> tmp.cleanup()
    """

    def __init__(self, config: PipelineConfig):
        self.config = config
        self.device = get_device(config.device)
        self.summary = RunSummary(device=str(self.device), config=asdict(config))

    # -- setup ------------------------------------------------------------------------------------
    def _axes(self, imu) -> list[str]:
        axes = []
        for g in self.config.maps:
            if g == "time":
                axes.append("time")
            elif imu is not None and getattr(imu, g) is not None:  # an ImuLog's gyro, accel or mag
                axes.extend(GROUPS[g])
        return axes

    def _open_out(self):
        """Make the output folder and take its lock (``.relvis.lock``, :func:`~relvis_warp.records.lock_folder`)."""
        self._lock = lock_folder(self.config.out, LOCK, "run", "; wait for it or choose another --out")

    def _release(self):
        if getattr(self, "_lock", None):
            unlock_folder(self._lock)
            self._lock = None

    # -- the run ----------------------------------------------------------------------------------
    def run(self, source: Iterable, imu=None) -> RunSummary:
        """Process ``source`` with ``imu`` and write the records, the summary and the plots into ``config.out``.

        Errors during the stream end the run with the frames so far written (``stopped`` says why); outputs appear
        under their final names only when complete.

        Args:
            source: a :class:`~relvis_warp.io.video.FrameSource` (its ``info()``, the timestamps it knows before
                decoding, whether its frames live on the device and its channel order are used), or any other
                iterable of ``(timestamp_ns, frame)`` (a plain stream: no metadata). Frames are ``(H, W[, C])``
                uint8 NumPy arrays or ``wp.array`` s.
            imu: an :class:`~relvis_warp.io.imu.ImuLog` (or an object with ``t_ns`` and ``(N, 3)`` sensor arrays),
                or None.
        Returns:
            The :class:`RunSummary` (also written as ``summary.json``).
        Raises:
            InputError: bad input found before the first frame (no IMU overlap, a window that cannot fit in
                memory, an output folder that cannot be written or is in use), after writing a ``summary.json``
                that says so.
            KeyboardInterrupt: SIGINT (:class:`Terminated`: SIGTERM) after the run's last safe point, once the
                summary says so.
            Exception: a bug (recorded as an internal error in ``summary.json``, then raised).
        """
        self._open_out()
        self._finished = False
        self._state: _Run | None = None
        self._written: set = set()
        try:
            with _DeferredSignals() as self._signals:
                summary = self._run(source, imu)
                if self._signals.signum is not None and not summary.interrupted:
                    # a signal after the run's last safe point: the summary says so, then the run stops with it
                    e = _signal_error(self._signals.signum)
                    summary.interrupted, summary.stopped = True, _stopped(e)
                    self._write_summary(self._written)
                    raise e
                return summary
        except BaseException as e:
            if not self._finished:  # stopped before the stream began: say so in summary.json, then raise
                s = self.summary
                s.stopped = "error"
                s.error = str(e) if isinstance(e, RelvisError) else f"internal error: {type(e).__name__}: {e}"
                if isinstance(e, KeyboardInterrupt):
                    s.stopped, s.error, s.interrupted = _stopped(e), None, True
                self._write_summary(set(self._state.written) if self._state is not None else set())
            raise
        finally:
            self._release()

    def _run(self, source: Iterable, imu) -> RunSummary:
        cfg, s = self.config, self.summary
        if imu is not None and not isinstance(imu, ImuLog):
            # any object with t_ns and (N, 3) sensor arrays (validated by ImuLog)
            imu = ImuLog(t_ns=imu.t_ns, **{k: getattr(imu, k, None) for k in ("gyro", "accel", "mag")},
                         provenance=dict(getattr(imu, "provenance", {}) or {}))
        src = source if isinstance(source, FrameSource) else None  # else a plain iterable: no metadata
        s.source = _source_info(source)
        axes = self._axes(imu)
        s.axes = axes
        imu_axes = [a for a in axes if a != "time"]
        aligner = StreamAligner(imu, imu_axes, shift_ns=cfg.shift_ns) if imu is not None and imu_axes else None
        known = src.timestamps_ns if src is not None else None
        if aligner is not None and known is not None and len(known):
            # frame times known before decoding (a frames CSV): a log that misses them all is bad input, said now
            limit = cfg.max_frames if cfg.max_frames is not None else len(known)
            align(np.asarray(known)[:limit], imu, shift_ns=cfg.shift_ns, axes=imu_axes)
        if imu is not None:
            s.imu = dict(imu.provenance)
            s.imu.setdefault("samples", int(len(imu.t_ns)))
        if cfg.k > 1 and s.source.get("width") and s.source.get("height"):
            shape = (int(s.source["height"]), int(s.source["width"]), int(s.source.get("channels") or 3))
            _check_memory(shape, cfg.k, self.device)
        # A source that yields device frames launches its own kernels (NVDEC's colour conversion, the renderer) on
        # the device's current stream, which the stage captures its CUDA graph on: it is iterated on this thread,
        # so nothing else can launch into a capture, and its ring of frame buffers is reused strictly in stream
        # order. Host decoders run in a decode thread that fills a bounded queue.
        inline = src is not None and bool(src.device_frames)
        q: queue.Queue = queue.Queue(maxsize=cfg.queue)
        stop = threading.Event()
        reader = None if inline else threading.Thread(target=_decode, args=(source, q, stop, cfg.max_frames),
                                                      name="relvis-decode")
        items = _inline(source, cfg.max_frames) if inline else _queued(q, self._signals.check)
        t_start = time.perf_counter()
        progress = cfg.progress if cfg.progress is not None else sys.stderr.isatty()
        total = s.source.get("frame_count")
        if cfg.max_frames is not None and total:
            total = min(total, cfg.max_frames)
        # CPU: the decode thread keeps one core busy, so the stage's bands take the others (measured on 2 cores:
        # 114 frames/s with one band against 82 with two competing with the decoder)
        threads = max(1, cpu_threads() - 1) if self.device.is_cpu and not inline else None
        run = self._state = _Run(axes=axes, aligner=aligner, source=s.source, threads=threads)
        if reader is not None:
            reader.start()
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", RelvisWarning)
                try:
                    order = src.order if src is not None and src.order is not None else cfg.order
                    self._loop(items, run, progress, total, t_start, order)
                finally:
                    s.warnings += sorted({str(w.message) for w in caught})
            if aligner is not None and s.frames and run.counts["in_range"] == 0:
                raise InputError(f"the IMU log ({aligner.t0_ns / 1e9:.3f} .. {aligner.t1_ns / 1e9:.3f} s) does not "
                                 f"overlap the video's frames on the IMU clock: no frame was aligned")
            if aligner is not None and run.counts["gaps"]:
                s.warnings.append(f"{run.counts['gaps']} frame(s) have an IMU gap longer than their frame interval "
                                  f"(flagged in imu_gap)")
            ended_early = src.ended_early if src is not None else None
            if ended_early:
                s.stopped, s.error = "truncated", str(ended_early)
        except KeyboardInterrupt as e:
            s.interrupted, s.stopped = True, _stopped(e)
        except RelvisError as e:
            s.stopped, s.error = "error", str(e)
        except BaseException as e:
            # a bug: recorded as one (the caller sees the exception and its traceback)
            s.stopped, s.error = "error", f"internal error: {type(e).__name__}: {e}"
            raise
        finally:
            stop.set()
            _drain(q)
            if reader is not None:
                reader.join(timeout=10.0)  # the decode thread ends at its next frame: never left running
            if inline:
                items.close()  # the source's generator ends here (its reader is released)
            try:
                self._flush(run, final=True)
            finally:
                self._close(run)
                s.seconds = time.perf_counter() - t_start
                s.fps = s.frames / s.seconds if s.seconds > 0 else 0.0
                s.alignment = run.counts if aligner is not None else {}
                if progress:
                    sys.stderr.write(_progress_line(s.frames, total, t_start) + "\n")
                self._finished = True
                self._finish(run)
        return s

    def _close(self, run: _Run) -> None:
        if run.writer is not None:
            # finished now, under its final name together with the other outputs (_write_summary): a run killed
            # outright in between (plots take a while) leaves the earlier run's files as they were
            name = run.writer.close(commit=False)
            if name:
                run.written.add(name)
            # the frames of the run are the rows on disk, whichever instruction an interrupt arrived at
            self.summary.frames = run.writer.rows_on_disk() if name else 0

    def _stage(self, frame_shape, run: _Run, order: str) -> FrameStream:
        cfg = self.config
        shape = tuple(int(x) for x in frame_shape)
        if len(shape) == 2:
            shape = shape + (1,)
        _check_memory(shape, cfg.k, self.device)  # before any allocation
        density = bool(cfg.features) and cfg.plots
        run.stage = FrameStream(
            shape, cfg.k, n_maps=len(run.axes), delta=cfg.delta, zero=cfg.zero, out_of_range=cfg.out_of_range,
            display=cfg.display, order=order if shape[2] >= 3 else "bgr",
            fast_threshold=cfg.fast_threshold if "fast" in cfg.features else None, batch=cfg.batch,
            keep_first=_DENSITY_FRAMES if density else 0, view=cfg.plots, threads=run.threads, device=self.device)
        run.shape = shape
        host = [f for f in cfg.features if f != "fast"]
        if host:
            from .features import make_detector

            run.host_det = {f: make_detector(f) for f in host}
        cols = columns(axes=run.axes, channels=run.stage.channels, imu=run.aligner is not None,
                       host_detectors=host, fast={"threshold": cfg.fast_threshold} if "fast" in cfg.features else None,
                       correspondence=cfg.correspondence)
        src = run.source
        path = src.get("path")
        size = os.path.getsize(path) if path and os.path.isfile(path) else None
        meta = {**versions(), "input_path": path or "", "input_bytes": size if size is not None else "",
                "video_id": video_id(path, size), "device": str(self.device), "shape": "x".join(map(str, shape)),
                "config": json.dumps(asdict(cfg), default=_json_default)}
        run.writer = RecordWriter(cfg.out, cols, meta)
        return run.stage

    def _host_features(self, frame, run: _Run, rec: dict) -> None:
        """Per-frame host work: OpenCV detectors and correspondence on the host frame (one device-to-host copy a
        frame when the frame lives on the device)."""
        cfg = self.config
        host = to_numpy(frame)
        from .features import detect, to_gray

        for name, det in run.host_det.items():
            rec[f"{name}_count"] = int(len(detect(host, det)))
        if cfg.correspondence:
            from .correspondence import match_features, vanishing_point

            g = run.gray
            g.append(to_gray(host))
            if len(g) > cfg.corr_gap + 1:
                g.pop(0)
            if len(g) == cfg.corr_gap + 1:
                m = match_features(g[0], g[-1])
                vp = vanishing_point(m.p1, m.p2)
                rec["matches"] = int(m.good.sum())
                rec.update(vp.as_record())
                run.last_corr = (m.p1, m.p2, vp, host, rec["frame"])
                if cfg.plots:
                    x, y = (float(vp.point[0]), float(vp.point[1])) if vp.found else (np.nan, np.nan)
                    run.vp_series.append((rec["frame"], bool(vp.found), x, y,
                                          float(vp.sigma) if vp.found else np.nan, vp.code))
            else:
                rec["matches"] = 0
                rec.update({"vp_found": False, "vp_x": None, "vp_y": None, "vp_residual_px": None,
                            "vp_sigma_px": None, "vp_confidence": None, "vp_lines": 0, "vp_inliers": 0,
                            "vp_moving": 0, "vp_reason": "no earlier frame yet"})
                if cfg.plots:
                    run.vp_series.append((rec["frame"], False, np.nan, np.nan, np.nan, "no earlier frame yet"))

    def _loop(self, items, run: _Run, progress, total, t_start, order: str):
        cfg, s = self.config, self.summary
        axes, aligner, counts = run.axes, run.aligner, run.counts
        t_first = None
        last_progress = 0.0
        i = 0
        time_axis = axes.index("time") if "time" in axes else None
        host_work = bool([f for f in cfg.features if f != "fast"]) or cfg.correspondence
        vals = np.zeros(len(axes))
        for ts, frame in items:
            self._signals.check()  # a frame boundary: a safe point to stop at
            ts = int(ts)
            if run.stage is None:
                self._stage(frame.shape, run, order)
                t_first = ts
            shape = run.shape
            fshape = tuple(frame.shape) if len(frame.shape) == 3 else tuple(frame.shape) + (1,)
            if fshape != shape:
                raise InputError(f"frame {i}: size changed mid-stream from {shape} to {fshape}")
            rec = {"frame": i, "timestamp_ns": ts}
            if aligner is not None:
                if i == 0 and ts + aligner.shift_ns > aligner.t1_ns:
                    raise InputError(f"the IMU log ({aligner.t0_ns / 1e9:.3f} .. {aligner.t1_ns / 1e9:.3f} s) ends "
                                     f"before the video's first frame ({(ts + aligner.shift_ns) / 1e9:.3f} s on the "
                                     f"IMU clock): no overlap; check --frames-csv or --time-shift-ns")
                v, inside, n_in, gap = aligner(ts)
                vals[: len(v)] = v
                counts["in_range" if inside else "outside"] += 1
                counts["gaps"] += int(gap)
                rec.update(imu_in_range=inside, imu_samples=n_in, imu_gap=gap)
            if time_axis is not None:
                # seconds since the first frame, offset by 1 s so s[n-1] + s[n] never vanishes
                vals[time_axis] = (ts - t_first) / 1e9 + 1.0
            run.stage.step(frame, vals)
            if host_work:
                self._host_features(frame, run, rec)
            run.rows.append(rec)
            i += 1
            s.frames = i
            if i == 1 or i == cfg.snapshot:
                if cfg.plots:
                    run.stage.snapshot()
                run.snap_corr = run.last_corr
            if len(run.rows) == cfg.batch:
                self._flush(run)
            if progress and time.perf_counter() - last_progress > 0.25:
                last_progress = time.perf_counter()
                sys.stderr.write(_progress_line(i, total, t_start))
                sys.stderr.flush()

    def _flush(self, run: _Run, final: bool = False):
        """Hand the batch's read-back to the device (no wait) and write the batch before it: the host builds
        records of batch b while the device works on batch b + 1. ``final`` writes everything."""
        if run.stage is not None and run.rows:
            run.inflight.append((run.stage.flush(), run.rows))
            run.rows = []
        while run.inflight and (final or len(run.inflight) > 1):
            batch, rows = run.inflight.pop(0)
            run.writer.write(self._records(run, batch.result(), rows))

    def _records(self, run: _Run, cols: dict, rows: list[dict]) -> dict:
        """One batch as record columns: the host's per-frame values, then the stage's, named by colour. An interrupt
        between a frame's step and its record leaves the stage one frame ahead: only frames with a record count."""
        n = len(rows)
        cols = {k: v[:n] for k, v in cols.items()}
        out: dict[str, list | np.ndarray] = {}
        for key in rows[0]:
            out[key] = [r.get(key) for r in rows]
        out["k"] = cols["k"]
        if "fast_count" in cols:
            out["fast_count"], out["fast_count_nk"] = cols["fast_count"], cols["fast_count_nk"]
        for c, ch in enumerate(run.stage.channels):
            out[f"peak_{ch}"] = cols["peak"][:, c]
            out[f"peak_height_{ch}"] = cols["peak_height"][:, c]
            out[f"n_peak_{ch}"] = cols["n_peak"][:, c]
            out[f"n_peak_height_{ch}"] = cols["n_peak_height"][:, c]
        for a, name in enumerate(run.axes):
            out[f"lam_{name}"] = cols["lam"][:, a]
            out[f"green_{name}"] = cols["green_ratio"][:, a]
            for c, ch in enumerate(run.stage.channels):
                out[f"map_peak_{name}_{ch}"] = cols["map_peak"][:, a, c]
        return out

    def _finish(self, run: _Run):
        cfg, s = self.config, self.summary
        out = cfg.out
        written = self._written = set(run.written)
        stop = None
        if cfg.plots and s.frames and run.stage is not None:
            try:
                self._signals.check()
                from .plot import feature_plots, stream_plots

                snap = run.stage.snapshot_arrays()
                if snap is not None:
                    snap["corr"] = run.snap_corr
                    snap["index"] += 1
                written.update(stream_plots(out, s, snap, records=run.writer.finished_path if run.writer else None))
                self._signals.check()
                if cfg.features or cfg.correspondence:
                    density = None
                    first = run.stage.first_frames()
                    if cfg.features and first is not None and first.shape[0] >= 2:
                        from .features import feature_density

                        ks = tuple(range(1, min(4, first.shape[0]) + 1))
                        # the same FAST as the fast_count column: threshold and suppression of the run
                        params = {"fast": {"threshold": cfg.fast_threshold, "nonmaxSuppression": True}} \
                            if "fast" in cfg.features else None
                        density = feature_density(first, ks=ks, detectors=list(cfg.features), params=params,
                                                  device=self.device)
                        s.feature_density = density.to_dict()
                    written.update(feature_plots(out, density, run.snap_corr or run.last_corr,
                                                 vp_series=run.vp_series if cfg.correspondence else None))
            except ImportError as e:
                s.warnings.append(f"plots skipped: {e}")
            except KeyboardInterrupt as e:  # stopped while plotting: the plots done so far, and a true summary
                stop = e
                s.interrupted, s.stopped = True, _stopped(e)
        self._write_summary(written)
        if stop is not None:
            raise stop

    def _write_summary(self, written: set) -> None:
        """``summary.json`` (atomically), listing the outputs of this run; a previous run's outputs that this run
        did not write again are removed, so the folder never mixes two runs. The summary is written first under its
        ``.partial`` name, then ``frames.parquet`` and the summary take their final names one right after the other:
        a run killed outright leaves the earlier run's pair or this run's, not one of each (but for the microseconds
        between two renames)."""
        s, out = self.summary, self.config.out
        writer = self._state.writer if self._state is not None else None
        pending = writer.finished_path if writer is not None else None  # this run's records, not yet in place
        staged = {os.path.basename(writer.path)} if pending is not None and pending != writer.path else set()
        s.outputs = sorted(n for n in written | {"summary.json"} if n == "summary.json" or n in staged or
                           os.path.exists(os.path.join(out, n)))
        s.versions = versions()
        tmp = os.path.join(out, "summary.json.partial")
        with open(tmp, "w") as f:
            json.dump(asdict(s), f, indent=2, default=_json_default)
        for name in OUTPUTS:
            if name not in written and name != "summary.json":
                _remove(os.path.join(out, name))
        keep = {tmp, pending}
        for name in os.listdir(out) if os.path.isdir(out) else ():
            if name.endswith(".partial") and os.path.join(out, name) not in keep:
                _remove(os.path.join(out, name))
        if writer is not None:
            writer.commit()
        os.replace(tmp, os.path.join(out, "summary.json"))



def run_video(video, config: PipelineConfig, *, imu=None, imu_format: str = "auto", imu_columns: str | None = None,
              frames_csv=None, frame_time: str = "frame_mid", backend: str = "auto") -> RunSummary:
    """One video file (and its IMU log) through a :class:`Pipeline`: the path of ``relvis run`` and of each video
    of ``relvis batch``.

    Args:
        video: a video file, or an image-sequence folder with ``cam0/data.csv``.
        config: the run's :class:`PipelineConfig` (``config.out`` is the output folder).
        imu: the IMU log (CSV path), or None.
        imu_format: the log's layout: ``auto``, ``asl``, ``phone``, ``xio``, ``csv``.
        imu_columns: with ``imu_format="csv"``, the column of each field (``t=time,gyro_x=gx,...``).
        frames_csv: per-frame sensor-clock timestamps, or None.
        frame_time: which instant of a frames-CSV row is the frame's time (``start``, ``exposure_mid``,
            ``frame_mid``).
        backend: the decoder: ``auto``, ``opencv``, ``pyav``, ``nvdec``.

    Returns:
        The run's :class:`RunSummary` (also written as ``summary.json``).

    Raises:
        InputError: bad options, an unreadable IMU log or frames CSV, media that cannot be opened (a
            :class:`~relvis_warp.errors.SourceError`), a decoder whose optional package is missing, and what
            :meth:`Pipeline.run` raises.
        FileNotFoundError: the video or a log does not exist.
        KeyboardInterrupt: as :meth:`Pipeline.run`.
    """
    from .io import open_source, read_imu, with_frame_timestamps

    cols = None
    if imu_columns is not None:
        if imu_format != "csv":
            raise InputError("--imu-columns goes with --imu-format csv")
        from .io.imu import parse_columns

        cols = parse_columns(imu_columns)
    elif imu and imu_format == "csv":
        raise InputError("--imu-format csv needs --imu-columns (e.g. t=time,gyro_x=gx,...); or use --imu-format auto")
    log = None
    if imu:
        log = read_imu(imu, format=imu_format, columns=cols) if cols else read_imu(imu, format=imu_format)
    try:
        source = open_source(video, backend=backend, device=config.device)
    except ImportError as e:  # the decoder's optional package is missing: a user error, said in one line
        raise InputError(str(e)) from None
    if frames_csv:
        source = with_frame_timestamps(source, frames_csv, reference=frame_time)
    return Pipeline(config).run(source, log)


@dataclass(eq=False)
class _Run:
    """The state of one run: the stage (made at the first frame), the batch being stepped and the one in flight."""

    axes: list
    aligner: StreamAligner | None
    source: dict
    #: CPU threads of the stage (None: relvis_warp.cpu_threads())
    threads: int | None = None
    writer: RecordWriter | None = None
    written: set = field(default_factory=set)
    stage: FrameStream | None = None
    shape: tuple = ()
    rows: list = field(default_factory=list)
    inflight: list = field(default_factory=list)
    counts: dict = field(default_factory=lambda: {"in_range": 0, "outside": 0, "gaps": 0})
    host_det: dict = field(default_factory=dict)
    gray: list = field(default_factory=list)
    last_corr: Any = None
    snap_corr: Any = None
    #: with correspondence and plots, per frame (frame, found, x, y, sigma, code): a few numbers, not the matches
    vp_series: list = field(default_factory=list)


_END = object()


def _decode(source, q: queue.Queue, stop: threading.Event, max_frames):
    """The decode thread: frames into the bounded queue; an exception travels as an item."""
    try:
        for i, item in enumerate(source):
            if stop.is_set() or (max_frames is not None and i >= max_frames):
                break
            _put(q, stop, item)
    except BaseException as e:  # noqa: BLE001 - handed to the main thread, which decides
        _put(q, stop, e)
    finally:
        _put(q, stop, _END)


def _queued(q: queue.Queue, check=None):
    """The decode thread's items, in order; an exception it caught is raised here. ``check`` runs at every frame and
    while waiting (a deferred signal is raised from here)."""
    while True:
        if check is not None:
            check()
        try:
            item = q.get(timeout=0.1)
        except queue.Empty:
            continue
        if item is _END:
            return
        if isinstance(item, BaseException):
            raise item
        yield item


def _inline(source, max_frames):
    for i, item in enumerate(source):
        if max_frames is not None and i >= max_frames:
            return
        yield item


def _put(q, stop, item):
    """Put ``item`` unless the run is stopping (a full queue is retried, so a stop is never missed)."""
    while not stop.is_set():
        try:
            q.put(item, timeout=0.1)
            return
        except queue.Full:
            continue


def _drain(q):
    try:
        while True:
            q.get_nowait()
    except queue.Empty:
        pass


def _source_info(source) -> dict:
    """A FrameSource's :meth:`~relvis_warp.io.video.FrameSource.info` (with its size and rate where info fails);
    for any other iterable only its type."""
    if not isinstance(source, FrameSource):
        return {"kind": type(source).__name__}
    try:
        info = dict(source.info())
    except Exception as e:  # noqa: BLE001 - info is best effort
        info = {"info_error": str(e)}
    for k in ("path", "width", "height", "channels", "frame_count", "fps"):
        if k not in info:
            info[k] = getattr(source, k)
    info.setdefault("kind", type(source).__name__)
    return info


def _json_default(o):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


#: the files a run writes into its output folder (a new run removes those of an earlier run it does not write)
OUTPUTS = ("frames.parquet", "frames.csv", "summary.json", "histograms.png", "snapshot.png", "feature_density.png",
           "correspondence.png")
#: the lock file of a folder a run is writing into (it holds the run's pid)
LOCK = ".relvis.lock"


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread by the CLI's handler: a run stops as on Ctrl-C (flushed, closed).

    Args:
        *args: as for ``KeyboardInterrupt``.

    Raises:
        Nothing beyond ``KeyboardInterrupt``'s constructor.

    Examples:
        >>> from relvis_warp.pipeline import Terminated
        >>> issubclass(Terminated, KeyboardInterrupt)
        True
    """


def _stopped(e: KeyboardInterrupt) -> str:
    return "terminated" if isinstance(e, Terminated) else "interrupted"


def _signal_error(signum: int) -> KeyboardInterrupt:
    return Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()


class _DeferredSignals:
    """SIGINT and SIGTERM during a run, from the main thread: recorded, and raised (as KeyboardInterrupt /
    :class:`Terminated`) by the run at its next safe point (:meth:`check`: a frame boundary, a wait for the decoder,
    between plots, the end). So no finalizer, kernel launch or file write is ever cut in the middle, and every
    output is complete under its final name. A second SIGINT raises at once. Off the main thread (an embedding
    application's worker) Python runs no signal handler: nothing is installed."""

    def __init__(self):
        self.signum: int | None = None
        self._old: dict = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self._old = {n: signal.getsignal(n) for n in (signal.SIGINT, signal.SIGTERM)}
            for n in self._old:
                signal.signal(n, self._record)
        return self

    def _record(self, signum, frame):
        if self.signum is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt  # a second Ctrl-C: now
        if self.signum is None:
            self.signum = signum

    def check(self) -> None:
        """Raise the recorded signal's exception, if any (once)."""
        if self.signum is not None and not getattr(self, "_raised", False):
            self._raised = True
            raise _signal_error(self.signum)

    def __exit__(self, *exc):
        for n, h in self._old.items():
            signal.signal(n, h)
        self._old = {}
        return False


def versions() -> dict:
    """The versions a run's outputs record.

    Returns:
        ``{"relvis_warp", "warp", "numpy", "opencv", "python"}`` -> version strings.
    Raises:
        ImportError: OpenCV or Warp cannot be imported.

    Examples:
        >>> from relvis_warp.pipeline import versions
        >>> isinstance(versions(), dict)
        True
    """
    import platform

    import cv2
    import warp as wp

    from . import __version__

    return {"relvis_warp": __version__, "warp": wp.config.version, "numpy": np.__version__,
            "opencv": cv2.__version__, "python": platform.python_version()}


def _remove(path: str) -> None:
    try:
        os.remove(path)
    except FileNotFoundError:
        pass


def _check_memory(shape, k: int, device) -> None:
    """Refuse a window that cannot fit before any work: the stage holds k - 1 difference frames, the accumulator,
    the previous frame and a few frame-sized buffers."""
    from .frames import accumulator_dtype

    n = int(np.prod(shape))
    need = (k - 1) * n + n * accumulator_dtype(k).itemsize + 8 * n
    if device.is_cuda:
        have = int(device.free_memory)
        where = f"{device} has {have / 1e9:.1f} GB free"
    else:
        try:
            have = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            return
        where = f"this machine has {have / 1e9:.1f} GB of memory available"
    if need > 0.9 * have:
        raise InputError(f"k = {k} needs about {need / 1e9:.1f} GB for {shape[1]}x{shape[0]}x{shape[2]} frames "
                         f"(k - 1 difference frames); {where}: choose a smaller --k")
