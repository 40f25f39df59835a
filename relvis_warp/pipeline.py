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
from .stream import FrameStream

_DENSITY_FRAMES = 8  # frames kept for the feature-density-vs-k plot (k = 1 .. 4 over 5 end frames)

#: map groups and their axes, in the order the records and maps use
GROUPS = {
    "accel": ("accel_x", "accel_y", "accel_z"),
    "gyro": ("gyro_x", "gyro_y", "gyro_z"),
    "mag": ("mag_x", "mag_y", "mag_z"),
    "time": ("time",),
}


@dataclass
class PipelineConfig:
    """Settings of a run. ``maps`` names sensor groups (``accel``, ``gyro``, ``mag``, ``time``); groups the IMU log
    does not have are skipped (with no IMU log only ``time`` remains: the paper's camera-at-rest case)."""

    out: str
    k: int = 2
    maps: tuple[str, ...] = ("accel", "gyro", "mag", "time")
    delta: float = 128.0
    zero: str = "previous"
    out_of_range: str = "zero"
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
        bad = [g for g in self.maps if g not in GROUPS]
        if bad:
            raise InputError(f"maps: unknown sensor group(s) {bad}; expected some of {tuple(GROUPS)}")
        bad = [f for f in self.features if f not in ("fast", "brisk", "orb", "sift")]
        if bad:
            raise InputError(f"features: unknown detector(s) {bad}; expected some of fast, brisk, orb, sift")
        if self.corr_gap < 1:
            raise InputError(f"corr_gap must be >= 1, got {self.corr_gap}")
        if self.batch < 1 or self.queue < 1:
            raise InputError(f"batch and queue must be >= 1, got batch={self.batch}, queue={self.queue}")


@dataclass
class RunSummary:
    """What a run did; written as ``summary.json``."""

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
            elif imu is not None and getattr(imu, g, None) is not None:
                axes.extend(GROUPS[g])
        return axes

    def _open_out(self):
        out = self.config.out
        try:
            os.makedirs(out, exist_ok=True)
            probe = os.path.join(out, ".relvis-write-test")
            with open(probe, "w") as f:
                f.write("")
            os.remove(probe)
        except OSError as e:
            raise InputError(f"output directory {out!r} cannot be written: {e.strerror or e}") from None

    # -- the run ----------------------------------------------------------------------------------
    def run(self, source: Iterable, imu=None) -> RunSummary:
        """Process ``source`` (an iterable of ``(timestamp_ns, frame)``) with ``imu`` (an IMU log or None)."""
        cfg, s = self.config, self.summary
        self._open_out()
        if imu is not None and not isinstance(imu, ImuLog):
            # any object with t_ns and (N, 3) sensor arrays (validated by ImuLog)
            imu = ImuLog(t_ns=imu.t_ns, **{k: getattr(imu, k, None) for k in ("gyro", "accel", "mag")},
                         provenance=dict(getattr(imu, "provenance", {}) or {}))
        s.source = _source_info(source)
        axes = self._axes(imu)
        s.axes = axes
        imu_axes = [a for a in axes if a != "time"]
        aligner = StreamAligner(imu, imu_axes, shift_ns=cfg.shift_ns) if imu is not None and imu_axes else None
        known = getattr(source, "timestamps_ns", None)
        if aligner is not None and known is not None and len(known):
            # frame times known before decoding (a frames CSV): a log that misses them all is bad input, said now
            limit = cfg.max_frames if cfg.max_frames is not None else len(known)
            align(np.asarray(known)[:limit], imu, shift_ns=cfg.shift_ns, axes=imu_axes)
        if imu is not None:
            s.imu = dict(getattr(imu, "provenance", {}) or {})
            s.imu.setdefault("samples", int(len(imu.t_ns)))
        writer = _RecordWriter(os.path.join(cfg.out, "frames.parquet"), s)
        # A source that yields device frames launches its own kernels (NVDEC's colour conversion, the renderer) on
        # the device's current stream, which the stage captures its CUDA graph on: it is iterated on this thread,
        # so nothing else can launch into a capture, and its ring of frame buffers is reused strictly in stream
        # order. Host decoders run in a decode thread that fills a bounded queue.
        inline = bool(getattr(source, "device_frames", False))
        q: queue.Queue = queue.Queue(maxsize=cfg.queue)
        stop = threading.Event()
        reader = None if inline else threading.Thread(target=_decode, args=(source, q, stop, cfg.max_frames),
                                                      daemon=True)
        items = _inline(source, cfg.max_frames) if inline else _queued(q)
        t_start = time.perf_counter()
        progress = cfg.progress if cfg.progress is not None else sys.stderr.isatty()
        total = s.source.get("frame_count")
        if cfg.max_frames is not None and total:
            total = min(total, cfg.max_frames)
        run = _Run(axes=axes, aligner=aligner, writer=writer)
        if reader is not None:
            reader.start()
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", RelvisWarning)
                try:
                    self._loop(items, run, progress, total, t_start, getattr(source, "order", cfg.order))
                finally:
                    s.warnings += sorted({str(w.message) for w in caught})
            if aligner is not None and s.frames and run.counts["in_range"] == 0:
                raise InputError(f"the IMU log ({aligner.t0_ns / 1e9:.3f} .. {aligner.t1_ns / 1e9:.3f} s) does not "
                                 f"overlap the video's frames on the IMU clock: no frame was aligned")
            if aligner is not None and run.counts["gaps"]:
                s.warnings.append(f"{run.counts['gaps']} frame(s) have an IMU gap longer than their frame interval "
                                  f"(flagged in imu_gap)")
            ended_early = getattr(source, "ended_early", None)
            if ended_early:
                s.stopped, s.error = "truncated", str(ended_early)
        except KeyboardInterrupt:
            s.interrupted, s.stopped = True, "interrupted"
        except RelvisError as e:
            s.stopped, s.error = "error", str(e)
        finally:
            stop.set()
            _drain(q)
            if inline:
                items.close()  # the source's generator ends here (its reader is released)
            try:
                self._flush(run, final=True)
            finally:
                writer.close()
                s.seconds = time.perf_counter() - t_start
                s.fps = s.frames / s.seconds if s.seconds > 0 else 0.0
                s.alignment = run.counts if aligner is not None else {}
                if progress:
                    sys.stderr.write(_progress_line(s.frames, total, t_start) + "\n")
                self._finish(run)
        return s

    def _stage(self, frame_shape, run: _Run, order: str) -> FrameStream:
        cfg = self.config
        shape = tuple(int(x) for x in frame_shape)
        if len(shape) == 2:
            shape = shape + (1,)
        density = bool(cfg.features) and cfg.plots
        run.stage = FrameStream(
            shape, cfg.k, n_maps=len(run.axes), delta=cfg.delta, zero=cfg.zero, out_of_range=cfg.out_of_range,
            display=cfg.display, order=order if shape[2] >= 3 else "bgr",
            fast_threshold=cfg.fast_threshold if "fast" in cfg.features else None, batch=cfg.batch,
            keep_first=_DENSITY_FRAMES if density else 0, view=cfg.plots, device=self.device)
        run.shape = shape
        host = [f for f in cfg.features if f != "fast"]
        if host:
            from .features import make_detector

            run.host_det = {f: make_detector(f) for f in host}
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
            else:
                rec["matches"] = 0
                rec.update({"vp_found": False, "vp_x": None, "vp_y": None, "vp_residual_px": None, "vp_lines": 0,
                            "vp_inliers": 0, "vp_reason": "no earlier frame yet"})

    def _loop(self, items, run: _Run, progress, total, t_start, order: str):
        cfg, s = self.config, self.summary
        axes, aligner, counts = run.axes, run.aligner, run.counts
        t_first = None
        last_progress = 0.0
        i = 0
        time_axis = axes.index("time") if "time" in axes else None
        host_work = bool(run.host_det) or cfg.correspondence
        vals = np.zeros(len(axes))
        for ts, frame in items:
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
        """One batch as record columns: the host's per-frame values, then the stage's, named by colour."""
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
        s.outputs = sorted({*s.outputs, "frames.parquet" if os.path.exists(os.path.join(out, "frames.parquet"))
                            else "frames.csv", "summary.json"})
        if cfg.plots and s.frames and run.stage is not None:
            try:
                from .plot import feature_plots, stream_plots

                snap = run.stage.snapshot_arrays()
                if snap is not None:
                    snap["corr"] = run.snap_corr
                    snap["index"] += 1
                s.outputs = sorted({*s.outputs, *stream_plots(out, s, snap)})
                if cfg.features or cfg.correspondence:
                    density = None
                    first = run.stage.first_frames()
                    if cfg.features and first is not None and first.shape[0] >= 2:
                        from .features import feature_density

                        ks = tuple(range(1, min(4, first.shape[0]) + 1))
                        density = feature_density(first, ks=ks, detectors=list(cfg.features), device=self.device)
                        s.feature_density = density.to_dict()
                    s.outputs = sorted({*s.outputs, *feature_plots(out, density, run.snap_corr or run.last_corr)})
            except ImportError as e:
                s.warnings.append(f"plots skipped: {e}")
        with open(os.path.join(out, "summary.json"), "w") as f:
            json.dump(asdict(s), f, indent=2, default=_json_default)


@dataclass(eq=False)
class _Run:
    """The state of one run: the stage (made at the first frame), the batch being stepped and the one in flight."""

    axes: list
    aligner: StreamAligner | None
    writer: Any
    stage: FrameStream | None = None
    shape: tuple = ()
    rows: list = field(default_factory=list)
    inflight: list = field(default_factory=list)
    counts: dict = field(default_factory=lambda: {"in_range": 0, "outside": 0, "gaps": 0})
    host_det: dict = field(default_factory=dict)
    gray: list = field(default_factory=list)
    last_corr: Any = None
    snap_corr: Any = None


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


def _queued(q: queue.Queue):
    """The decode thread's items, in order; an exception it caught is raised here."""
    while True:
        item = q.get()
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
    info = {}
    if hasattr(source, "info"):
        try:
            info = dict(source.info())
        except Exception as e:  # noqa: BLE001 - info is best effort
            info = {"info_error": str(e)}
    for k in ("path", "width", "height", "channels", "frame_count", "fps"):
        if k not in info and hasattr(source, k):
            info[k] = getattr(source, k)
    info.setdefault("kind", type(source).__name__)
    return info


def _plain(v):
    return v.item() if isinstance(v, np.generic) else v


def _json_default(o):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


class _RecordWriter:
    """Per-batch row groups into ``frames.parquet`` (pyarrow), or ``frames.csv`` when pyarrow is missing; always
    a valid file of the rows written so far once closed."""

    def __init__(self, path: str, summary: RunSummary):
        self.path, self.summary = path, summary
        self._writer = None
        self._csv = None
        self._cols = None
        try:
            import pyarrow  # noqa: F401
            self._pa = True
        except ImportError:
            self._pa = False
            summary.warnings.append("pyarrow is not installed: records written to frames.csv "
                                    "(pip install 'relvis-warp[stream]' for Parquet)")
        if os.path.exists(path):
            os.remove(path)

    def write(self, cols: dict):
        """Append one batch: ``cols`` maps column names to equal-length lists or 1-D arrays."""
        if self._cols is None:
            self._cols = list(cols)
        if self._pa:
            import pyarrow as pa
            import pyarrow.parquet as pq

            table = pa.Table.from_pydict({k: (v if isinstance(v, list) else np.asarray(v)) for k, v in cols.items()})
            if self._writer is None:
                self._writer = pq.ParquetWriter(self.path, table.schema)
            self._writer.write_table(table.cast(self._writer.schema))
        else:
            import csv

            if self._csv is None:
                self._fh = open(os.path.splitext(self.path)[0] + ".csv", "w", newline="")
                self._csv = csv.writer(self._fh)
                self._csv.writerow(self._cols)
            n = len(next(iter(cols.values())))
            self._csv.writerows([[_plain(cols[k][r]) for k in self._cols] for r in range(n)])
            self._fh.flush()

    def close(self):
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        if self._csv is not None:
            self._fh.close()
            self._csv = None
