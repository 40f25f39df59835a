"""Frame sources: video files (OpenCV or PyAV), EuRoC/ASL image sequences and in-memory stacks.

Every source is a :class:`FrameSource` (so are :class:`~relvis_warp.io.nvdec.NvdecSource` and
:class:`~relvis_warp.io.synthetic.SyntheticSource`): iterable, it yields ``(timestamp_ns, frame)``,
``timestamp_ns`` a Python ``int`` (strictly increasing), ``frame`` a ``(H, W, C)`` uint8 NumPy array with C in
{1, 3}, channels in OpenCV's order (BGR). Videos always give C = 3; image sequences keep what the files hold
(gray -> C = 1, colour -> 3, BGRA loses its alpha). :meth:`FrameSource.iter_indexed` also yields the container
index: ``(index, timestamp_ns, frame)``.

Each source has ``width``, ``height``, ``channels``, ``shape`` (of the frames it yields, known at open),
``frame_count`` (what the container or list reports for the whole file, ignoring ``start``/``stop``/``step``;
``None`` if unknown), ``fps`` (nominal, or ``None``), ``path``, :meth:`~FrameSource.info` (a JSON-friendly dict)
and :meth:`~FrameSource.close`; it is a context manager. Iterating again starts again from ``start`` (a video
is reopened). ``start``/``stop``/``step`` select container frames ``range(start, stop, step)``; frames before
``start`` are decoded and dropped (exact, not a keyframe seek).

* :class:`VideoSource`: ``backend="opencv"`` (``cv2.VideoCapture``, the default) or ``"pyav"`` (the optional
  ``av`` package, threaded decoding). :func:`~relvis_warp.io.opener.open_source` also takes ``"nvdec"``
  (:class:`relvis_warp.io.nvdec.NvdecSource`: NVDEC decoding, frames as ``wp.array`` s on the CUDA device, the same
  timestamps and counts as ``"opencv"``) and ``"auto"`` (nvdec on a CUDA device when PyNvVideoCodec imports).
  Timestamps are the presentation timestamps relative to the stream's start, in presentation order
  (OpenCV's ``CAP_PROP_POS_MSEC``; PyAV's decoded frames' ``(pts - start_time) * time_base``, exact, handed out in
  increasing order over a few frames, since an AVI's pts are FFmpeg's per-packet guesses in decode order), in ns.
  When the container gives none (the container's first two frames lack one or do not increase), they are
  ``round(index * 1e9 / fps)`` and ``info()["timestamps"]`` says ``"index/fps"`` instead of ``"container"``.
  A later frame whose container timestamp is missing or does not increase (OpenCV reports the flushed last
  frame of a B-frame AVI at 0 ms; a muxer repeated the last pts) is repaired to the last container timestamp plus
  the frames since at the frame rate; one :class:`~relvis_warp.errors.RelvisWarning` at the end of the pass says
  how many (``info()["timestamps_repaired"]``). Timestamps strictly increase, and for a clean file both backends
  give the same.
* :class:`ImageSequence`: ``<dir>/cam0/data.csv`` (``#timestamp [ns],filename``) with images in
  ``<dir>/cam0/data/``; timestamps from the CSV; pixels as stored (``cv2.IMREAD_UNCHANGED``, no EXIF rotation).
* :class:`MemorySource`: a ``(T, H, W[, C])`` stack or a list of frames (yielded as views, not copies).
* :func:`with_frame_timestamps`: replaces a source's timestamps by sensor-clock ones from a frames CSV
  (``timestamp_ns,frame_number,...``, read by :func:`relvis_warp.io.sync.frame_timestamps_from_csv`) or a
  ``(frame_numbers, timestamps_ns)`` pair: container frame ``i`` gets the entry with ``frame_number == i``.
* :func:`relvis_warp.io.opener.open_source` picks the class from a path (or passes a source / array through).

Bad input (each tested in tests/test_video.py). Errors are :class:`~relvis_warp.errors.SourceError` (media that
cannot be opened or read) or :class:`~relvis_warp.errors.InputError` (bad content), one line naming the file:

* a missing path, a file that is no video (random bytes, an mp4 whose index is cut off), a video with no
  decodable frame, ``start`` past the end: ``SourceError`` **at open** (the first frame is decoded at open, so
  ``shape`` is the true frame shape).
* a video that ends before the frame count its container reports (truncated, damaged): the frames decoded are
  yielded, then iteration stops cleanly with a :class:`~relvis_warp.errors.RelvisWarning` giving both counts.
* a frame whose shape differs from the first frame's: ``InputError`` naming both shapes, raised when that frame
  is reached (the frames before were yielded). Caveat: OpenCV's FFmpeg backend scales frames after a mid-stream
  resolution change to the first size itself, so only the PyAV backend (and image sequences, lists) can see one.
* container timestamps that stop increasing after the first frames: repaired with a warning (above), not an
  error; a container with neither timestamps nor a frame rate: ``SourceError`` at open (pass a frames CSV).
* an image sequence whose CSV lists a missing image: ``SourceError`` at open naming it (and how many are
  missing); an image that cannot be decoded: ``SourceError`` when reached; non-8-bit images: ``InputError``.
* a frames CSV that is missing, lacks a column, has unparsable or repeated values or timestamps that do not
  strictly increase: ``InputError`` at :func:`with_frame_timestamps` (the rules of
  :func:`~relvis_warp.io.sync.frame_timestamps_from_csv`). Container frames without a row are dropped with one
  ``RelvisWarning`` at the end of the stream saying how many (phone-walk: 635 frames in the container, 633
  rows, 2 dropped).
"""

from __future__ import annotations

import abc
import decimal
import heapq
import math
import os
from collections import deque
from collections.abc import Iterator
from fractions import Fraction

import cv2
import numpy as np

from ..errors import InputError, SourceError, warn
from .sync import frame_timestamps_from_csv
from .table import read_table

__all__ = [
    "BACKENDS",
    "CPU_BACKENDS",
    "FrameSource",
    "ImageSequence",
    "MemorySource",
    "RetimedSource",
    "VideoSource",
    "opencv_metadata",
    "with_frame_timestamps",
]

BACKENDS = ("opencv", "pyav", "nvdec", "auto")
"""The video backends :func:`~relvis_warp.io.opener.open_source` takes: ``"opencv"`` (default) and ``"pyav"``
(optional ``av``), the CPU decoders of :class:`VideoSource`; ``"nvdec"`` (:class:`relvis_warp.io.nvdec.NvdecSource`,
optional PyNvVideoCodec: frames decoded and kept on the CUDA device) and ``"auto"`` (nvdec when the device is CUDA and
PyNvVideoCodec imports, else opencv)."""

CPU_BACKENDS = ("opencv", "pyav")
"""The decoders :class:`VideoSource` itself takes."""

CHANNELS = (1, 3)

_PTS_LOOKAHEAD = 4
"""Decoded frames the pyav reader holds ahead to hand out pts in increasing order (more than a B-frame run)."""


def _fspath(path) -> str:
    try:
        return os.fspath(path)
    except TypeError:
        raise TypeError(f"path: expected a str or os.PathLike, got {type(path).__name__}") from None


def _check_range(start, stop, step) -> tuple[int, int | None, int]:
    def integer(v, name):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
            raise TypeError(f"{name}: expected an integer frame index, got {v!r}")
        return int(v)

    start, step = integer(start, "start"), integer(step, "step")
    if start < 0:
        raise ValueError(f"start: must be >= 0, got {start}")
    if step < 1:
        raise ValueError(f"step: must be >= 1, got {step}")
    if stop is not None:
        stop = integer(stop, "stop")
        if stop <= start:
            raise ValueError(f"stop: must be > start ({start}), got {stop}")
    return start, stop, step


def _ns_from_seconds(t: Fraction) -> int:
    """Round a rational number of seconds to integer nanoseconds (half up), exactly."""
    t = t * 1_000_000_000
    return (t.numerator * 2 + t.denominator) // (2 * t.denominator)


def _or_none(get):
    """``get()``, or None where a damaged container's value cannot be read (a zero denominator, a tag that is not
    UTF-8: UnicodeDecodeError is a ValueError)."""
    try:
        return get()
    except (TypeError, ValueError, ZeroDivisionError, OverflowError):
        return None


def _fraction(get) -> Fraction | None:
    """``get()`` as a positive rational (PyAV's time base or frame rate), or None."""
    v = _or_none(lambda: Fraction(get()))
    return v if v is not None and v > 0 else None


def _rate(fps) -> Fraction | None:
    """A positive finite frame rate as an exact Fraction, or None."""
    if fps is None:
        return None
    try:
        r = Fraction(fps) if not isinstance(fps, float) else Fraction(fps).limit_denominator(1_000_000)
    except (TypeError, ValueError, OverflowError):
        return None
    return r if r > 0 else None


class FrameSource(abc.ABC):
    """The base of every frame source: iterating yields ``(timestamp_ns, frame)`` (see the module docstring for the
    guarantees), the properties describe the stream, and a source is a context manager that closes it.

    A subclass sets ``_shape``, ``_path``, ``_fps`` and ``_frame_count`` when it opens and implements
    ``_generate`` (one pass: ``(index, timestamp_ns, frame)``); it may override :attr:`timestamps_ns`,
    :attr:`order`, :attr:`ring` and :attr:`device_frames` where it knows them. Consumers such as
    :class:`relvis_warp.pipeline.Pipeline` read those from any source, without asking what kind it is.

    Raises:
        Nothing beyond what a subclass's constructor raises (this class cannot be made itself: ``_generate`` is
        abstract, TypeError).

    Examples:
        >>> import numpy as np
        >>> from relvis_warp.io.video import FrameSource, MemorySource
        >>> src = MemorySource(np.zeros((3, 4, 6, 3), np.uint8), fps=30)
        >>> isinstance(src, FrameSource), src.shape, src.frame_count
        (True, (4, 6, 3), 3)
        >>> [t for t, frame in src]
        [0, 33333333, 66666667]
    """

    _kind = "source"
    device_frames = False
    """True where frames are ``wp.array`` s on the source's device (:class:`~relvis_warp.io.nvdec.NvdecSource`,
    :class:`~relvis_warp.io.synthetic.SyntheticSource` with device frames), else ``(H, W, C)`` uint8 NumPy arrays."""

    def __init__(self):
        self._closed = False
        self._shape: tuple[int, int, int] | None = None
        self._path: str | None = None
        self._fps: float | None = None
        self._frame_count: int | None = None
        self._start, self._stop, self._step = 0, None, 1
        self._ended_early: str | None = None
        self._ts_repaired = 0  # container timestamps repaired in the last complete pass

    @property
    def ended_early(self) -> str | None:
        """Why the last pass over the stream stopped before the container's frame count (None if it did not)."""
        return self._ended_early

    # --- properties -------------------------------------------------------------------------------------------
    @property
    def path(self) -> str | None:
        """The file the frames come from (an image sequence: its CSV), or None (memory, a synthetic scene)."""
        return self._path

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(height, width, channels)`` of every frame yielded."""
        return self._shape

    @property
    def width(self) -> int:
        """Frame width in pixels."""
        return self._shape[1]

    @property
    def height(self) -> int:
        """Frame height in pixels."""
        return self._shape[0]

    @property
    def channels(self) -> int:
        """Channels per pixel (1 or 3)."""
        return self._shape[2]

    @property
    def frame_count(self) -> int | None:
        """Frames in the whole container as it reports them (before ``start``/``stop``/``step``), or None."""
        return self._frame_count

    @property
    def fps(self) -> float | None:
        """Nominal frame rate, or None."""
        return self._fps

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` was called (iterating then raises)."""
        return self._closed

    @property
    def timestamps_ns(self) -> np.ndarray | None:
        """The timestamps of the frames a pass yields, int64 ns, where known before decoding (a frames CSV, a
        synthetic scene); None otherwise."""
        return None

    @property
    def order(self) -> str | None:
        """The frames' channel order (``"bgr"``, ``"rgb"``) where the source sets it (NVDEC's ``order=``); None:
        OpenCV's BGR as decoded, the consumer's configuration decides."""
        return None

    @property
    def ring(self) -> int | None:
        """The number of frame buffers the source cycles through (a yielded frame is valid until ``ring`` more are
        pulled), or None where every frame is its own array."""
        return None

    @property
    def _name(self) -> str:
        return self._path if self._path is not None else f"<{type(self).__name__}>"

    # --- iteration --------------------------------------------------------------------------------------------
    def iter_indexed(self) -> Iterator[tuple[int, int, np.ndarray]]:
        """One pass over the stream, with each frame's position in the container.

        Returns:
            An iterator of ``(index, timestamp_ns, frame)``: ``index`` the container frame number, ``timestamp_ns``
            a Python ``int`` (strictly increasing), ``frame`` ``(H, W, C)`` uint8 (NumPy, or ``wp.array`` where
            :attr:`device_frames`).
        Raises:
            SourceError: the source is closed (and, while iterating, what the source raises for a damaged
                stream: see the module docstring).
        """
        if self._closed:
            raise SourceError("the source is closed", path=self._name)
        return self._generate()

    def __iter__(self) -> Iterator[tuple[int, np.ndarray]]:
        return (item[1:] for item in self.iter_indexed())

    @abc.abstractmethod
    def _generate(self) -> Iterator[tuple[int, int, np.ndarray]]:
        """One pass: ``(index, timestamp_ns, frame)`` in order."""

    def _check_frame(self, frame: np.ndarray, index: int) -> np.ndarray:
        if frame.shape != self._shape:
            raise InputError(f"frame {index} has shape {tuple(frame.shape)}, the first frame {self._shape}: "
                             "the frame size changed mid-stream", path=self._name)
        return frame

    def _selected(self, index: int) -> bool:
        return index >= self._start and (index - self._start) % self._step == 0

    # --- the rest ---------------------------------------------------------------------------------------------
    def info(self) -> dict:
        """What the source knows about itself.

        Returns:
            A JSON-friendly dict: ``kind``, ``backend``, ``path``, ``width``, ``height``, ``channels``, ``fps``,
            ``frame_count``, ``start``, ``stop``, ``step`` and what the kind of source adds (timestamps' origin,
            codec, ...).
        Raises:
            Nothing beyond the subclass's own metadata lookups.
        """
        return {
            "kind": type(self).__name__,
            "backend": self._kind,
            "path": self._path,
            "width": self.width,
            "height": self.height,
            "channels": self.channels,
            "fps": self._fps,
            "frame_count": self._frame_count,
            "start": self._start,
            "stop": self._stop,
            "step": self._step,
        }

    def close(self) -> None:
        """Release the decoder (idempotent); a pass in progress stops at its next frame.

        Returns:
            None.
        Raises:
            Nothing beyond what releasing the decoder raises.
        """
        self._closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def __repr__(self) -> str:
        return (f"{type(self).__name__}({self._name!r}, {self.width}x{self.height}x{self.channels}, "
                f"frame_count={self._frame_count}, fps={self._fps})")


# ------------------------------------------------------------------------------------------------------------------
# Videos
# ------------------------------------------------------------------------------------------------------------------


class _CvReader:
    """cv2.VideoCapture behind grab() / retrieve(); ``ts`` is the grabbed frame's timestamp in ns (or None)."""

    def __init__(self, path: str):
        cap = cv2.VideoCapture(path, cv2.CAP_FFMPEG)
        if not cap.isOpened():
            cap.release()
            cap = cv2.VideoCapture(path)
        if not cap.isOpened():
            cap.release()
            raise SourceError("OpenCV cannot open it as a video (not a video file, damaged or cut off, or an "
                              "unsupported codec)", path=path)
        self.cap, self.path, self.ts, self.errors = cap, path, None, []

    def grab(self) -> bool:
        try:
            if not self.cap.grab():
                return False
        except cv2.error as e:
            raise SourceError(f"OpenCV failed to decode a frame: {' '.join(str(e).split())}", path=self.path) from e
        ns = self.cap.get(cv2.CAP_PROP_POS_MSEC) * 1_000_000
        self.ts = int(round(ns)) if math.isfinite(ns) and 0 <= ns < 2**63 else None  # a damaged pts: none
        return True

    def retrieve(self) -> np.ndarray:
        try:
            ok, frame = self.cap.retrieve()
        except cv2.error as e:
            raise SourceError(f"OpenCV failed to convert a frame: {' '.join(str(e).split())}", path=self.path) from e
        if not ok or frame is None:
            raise SourceError("OpenCV decoded a frame but could not convert it", path=self.path)
        if frame.ndim == 2:
            frame = cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR)
        return frame

    def meta(self) -> dict:
        g = self.cap.get
        fps, count = g(cv2.CAP_PROP_FPS), g(cv2.CAP_PROP_FRAME_COUNT)
        fps = float(fps) if math.isfinite(fps) and fps > 0 else None
        count = int(round(count)) if math.isfinite(count) and 0 < count < 2**40 else None
        code = _or_none(lambda: int(g(cv2.CAP_PROP_FOURCC))) or 0
        code = code if -(2**31) <= code < 2**32 else 0  # four bytes, or none
        raw = code.to_bytes(4, "little", signed=code < 0)
        fourcc = raw.decode("ascii") if code and all(32 <= b < 127 for b in raw) else (hex(code) if code else None)
        return {
            "fps": fps,
            "frame_count": count,
            "fourcc": fourcc,
            "codec": None,
            "duration_s": count / fps if count and fps else None,
            "opencv_backend": self.cap.getBackendName(),
            "rotation": g(cv2.CAP_PROP_ORIENTATION_META),
            "rotation_applied": bool(g(cv2.CAP_PROP_ORIENTATION_AUTO)),
        }

    def close(self) -> None:
        self.cap.release()  # idempotent


def opencv_metadata(path) -> dict:
    """The container's metadata as the OpenCV backend reports it, without decoding a frame.

    Args:
        path: the video file.
    Returns:
        ``fps``, ``frame_count``, ``fourcc``, ``codec`` (None), ``duration_s``, ``opencv_backend``, ``rotation``
        (degrees) and ``rotation_applied``, as in :meth:`VideoSource.info`; an empty dict where OpenCV cannot open
        the file.
    Raises:
        TypeError: ``path`` is not a str or ``os.PathLike``.
    """
    try:
        r = _CvReader(_fspath(path))
    except SourceError:
        return {}
    try:
        return r.meta()
    finally:
        r.close()


class _AvReader:
    """PyAV behind grab() / retrieve(): demux and decode with threads, decode errors counted, not fatal."""

    def __init__(self, path: str):
        try:
            import av
        except ImportError as e:
            raise ImportError("backend='pyav' needs PyAV (`pip install av`); the default backend is 'opencv'") from e
        self._av, self.path, self.ts, self.errors, self._frame = av, path, None, [], None
        try:
            # metadata that is not UTF-8 (a damaged tag) would fail the open with a UnicodeDecodeError
            self.container = av.open(path, metadata_errors="replace")
        except (av.error.FFmpegError, OSError, ValueError) as e:
            raise SourceError(f"PyAV cannot open it as a video: {e}", path=path) from e
        if not self.container.streams.video:
            self.container.close()
            raise SourceError("the file has no video stream", path=path)
        self.stream = self.container.streams.video[0]
        self.stream.thread_type = "AUTO"
        self._start_pts = self.stream.start_time or 0
        self._tb = _fraction(lambda: self.stream.time_base)
        self._frames = self._presented()
        self.rotation = 0

    def _record(self, e) -> None:
        self.errors.append(str(e))

    def _decode(self):
        err = self._av.error.FFmpegError
        demux = self.container.demux(self.stream)
        while True:
            try:
                packet = next(demux)
            except StopIteration:
                return
            except err as e:  # a read error: flush what the decoder holds, then stop
                self._record(e)
                try:
                    yield from self.stream.codec_context.decode(None)
                except err:
                    pass
                return
            try:
                frames = packet.decode()
            except (err, ValueError) as e:  # a damaged packet: skip it, as FFmpeg's own tools do
                self._record(e)
                continue
            yield from frames

    def _presented(self):
        """``(frame, pts)`` in output order, the pts handed out in increasing order over a short look-ahead.

        An AVI stores no pts: FFmpeg guesses them per packet in decode order, so a B-frame stream's pictures come
        out in presentation order with their pts permuted (1, 2, 4, 3, 5, 7, 6, ...). The pictures are right, so
        the k-th picture gets the smallest pts still pending; for increasing pts this changes nothing. A frame
        without pts keeps None (the source repairs it)."""
        window, pending = deque(), []
        for f in self._decode():
            window.append(f)
            if f.pts is not None:
                heapq.heappush(pending, f.pts)
            if len(window) > _PTS_LOOKAHEAD:
                f = window.popleft()
                yield f, (heapq.heappop(pending) if f.pts is not None else None)
        while window:
            f = window.popleft()
            yield f, (heapq.heappop(pending) if f.pts is not None else None)

    def grab(self) -> bool:
        if self._frames is None:  # closed
            return False
        try:
            f, pts = next(self._frames)
        except StopIteration:
            return False
        self._frame = f
        if pts is None or self._tb is None:
            self.ts = None
        else:
            t = _ns_from_seconds((pts - self._start_pts) * self._tb)
            self.ts = t if t >= 0 else None  # OpenCV's rule: no negative position
        self.rotation = _or_none(lambda: f.rotation) or 0
        return True

    def retrieve(self) -> np.ndarray:
        try:
            return self._frame.to_ndarray(format="bgr24")
        except (self._av.error.FFmpegError, ValueError) as e:
            raise SourceError(f"PyAV decoded a frame but could not convert it to BGR: {e}", path=self.path) from e

    def meta(self) -> dict:
        s, c = self.stream, self.container
        rate = _fraction(lambda: s.average_rate) or _fraction(lambda: s.guessed_rate)
        fps = float(rate) if rate else None
        if s.duration is not None and self._tb is not None:
            duration = float(s.duration * self._tb)
        else:
            duration = c.duration / 1e6 if c.duration is not None else None
        frames = s.frames
        return {
            "fps": fps,
            "frame_count": int(frames) if frames and 0 < frames < 2**40 else None,
            "fourcc": _or_none(lambda: s.codec_context.codec_tag) or None,
            "codec": s.codec_context.name,
            "duration_s": duration,
            "container_format": c.format.name,
            "time_base": str(s.time_base),
            "rotation": self.rotation,
            "rotation_applied": False,
        }

    def close(self) -> None:
        if self._frames is not None:
            self._frames.close()
            self._frames = None
            self.container.close()


class _Retimer:
    """The timestamps of one pass over a container, frame by frame in output order (every decoder uses it).

    ``"index/fps"`` mode: ``round(index / fps)``. ``"container"`` mode: the reader's timestamp when it is later
    than the one given to the frame before; otherwise (none, a repeat, a step back) the frame is repaired to the
    last container timestamp used plus the frames since at the frame rate (without one, the mean interval so
    far), so a repeated last timestamp becomes one frame interval later and the result always strictly increases.
    """

    __slots__ = ("mode", "rate", "path", "prev", "anchor", "first", "repaired", "first_repair")

    def __init__(self, mode: str, rate: Fraction | None, path: str):
        self.mode, self.rate, self.path = mode, rate, path
        self.prev: int | None = None  # the timestamp given to the frame before
        self.anchor: tuple[int, int] | None = None  # (index, ns) of the last container timestamp used
        self.first: tuple[int, int] | None = None  # (index, ns) of the first one
        self.repaired = 0
        self.first_repair: tuple[int, int | None, int | None] | None = None  # (index, raw, prev)

    def __call__(self, index: int, raw: int | None) -> int:
        if self.mode != "container":
            return _ns_from_seconds(Fraction(index) / self.rate)
        if raw is not None and (self.prev is None or raw > self.prev):
            self.prev, self.anchor = raw, (index, raw)
            if self.first is None:
                self.first = self.anchor
            return raw
        self.repaired += 1
        if self.first_repair is None:
            self.first_repair = (index, raw, self.prev)
        period = self._period(index)
        if self.anchor is None:  # nothing to count from yet (frames before those the mode was decided on)
            t = _ns_from_seconds(index * period)
        else:
            at, since = Fraction(self.anchor[1], 1_000_000_000), index - self.anchor[0]
            grid = round(at / period)
            if abs(at - grid * period) <= Fraction(1, 1_000_000_000):
                # the anchor is a frame-rate multiple, rounded to ns: count from the exact multiple, so a backend
                # that repairs gets what one that reads the exact timestamp gets
                t = _ns_from_seconds((grid + since) * period)
            else:
                t = _ns_from_seconds(at + since * period)
        if self.prev is not None:
            t = max(t, self.prev + 1)
        self.prev = t
        return t

    def _period(self, index: int) -> Fraction:
        if self.rate is not None:
            return 1 / self.rate
        if self.first is not None and self.anchor[0] > self.first[0]:
            return Fraction(self.anchor[1] - self.first[1], 1_000_000_000 * (self.anchor[0] - self.first[0]))
        raise InputError(f"the container's timestamp of frame {index} does not increase and there is no frame "
                         "rate to repair it from; pass a frames CSV (--frames-csv)", path=self.path)

    def report(self, decoded: int) -> str:
        """The one-line warning for a pass that repaired timestamps."""
        index, raw, prev = self.first_repair
        what = "no timestamp" if raw is None else f"{raw} ns after {prev} ns"
        how = f"the frame rate ({float(self.rate):g} fps)" if self.rate is not None else "the mean frame interval"
        return (f"{self.path}: {self.repaired} of the {decoded} frames decoded had a container timestamp that did not "
                f"increase (first: frame {index}, {what}); repaired from {how}")


class _Position:
    """A reader positioned at frame ``index`` (grabbed and, if selected, retrieved) with the next frame grabbed;
    ``ts`` is the frame's timestamp and ``retime`` the pass's :class:`_Retimer`."""

    __slots__ = ("reader", "index", "ts", "frame", "has_next", "retime")

    def __init__(self, reader, index, ts, frame, has_next, retime):
        self.reader, self.index, self.ts, self.frame, self.has_next = reader, index, ts, frame, has_next
        self.retime = retime


class VideoSource(FrameSource):
    """A video file, decoded by OpenCV (default) or PyAV; frames ``(H, W, 3)`` uint8 BGR.

    Args:
        path: the video file.
        backend: ``"opencv"`` or ``"pyav"`` (needs the ``av`` package).
        start, stop, step: the container frames to yield, ``range(start, stop, step)``.

    Opening decodes up to frame ``start + 1``: a file that cannot be opened or has no frame raises
    :class:`~relvis_warp.errors.SourceError` here, and ``shape`` is the decoded frame's. OpenCV applies the
    container's rotation tag (``info()["rotation"]``); PyAV does not (a non-zero tag is warned about).

    Raises:
        SourceError: a missing file, a directory, a file no decoder can open, no decodable frame, ``start`` past
            the end, a container with neither timestamps nor a frame rate.
        ImportError: ``backend="pyav"`` without the ``av`` package.
        ValueError: another backend, or bad ``start``/``stop``/``step``.
        TypeError: ``path`` not a str / ``os.PathLike``, or a non-integer frame index.
    Warns:
        RelvisWarning: a rotation tag the pyav backend does not apply; while iterating, a stream that ends early
            or timestamps repaired.

    Examples:
        >>> import os, tempfile
        >>> import cv2, numpy as np
        >>> from relvis_warp.io.video import VideoSource, opencv_metadata
        >>> tmp = tempfile.TemporaryDirectory()
        >>> path = os.path.join(tmp.name, "clip.avi")
        >>> vw = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (32, 24))
        >>> for v in range(3):
        ...     vw.write(np.full((24, 32, 3), 50 * v, np.uint8))
        ...
        >>> vw.release()
        >>> opencv_metadata(path)["frame_count"]
        3
        >>> with VideoSource(path) as src:
        ...     shapes = [frame.shape for _, frame in src]
        ...
        >>> shapes
        [(24, 32, 3), (24, 32, 3), (24, 32, 3)]
        >>> tmp.cleanup()
    """

    def __init__(self, path, backend: str = "opencv", *, start: int = 0, stop: int | None = None, step: int = 1):
        super().__init__()
        if backend not in CPU_BACKENDS:
            hint = " (use open_source(path, backend=...) or NvdecSource for it)" if backend in BACKENDS else ""
            raise ValueError(f"backend: expected one of {CPU_BACKENDS}, got {backend!r}{hint}")
        self._kind = backend
        self._set_range(path, start, stop, step)
        if not os.path.exists(self._path):
            raise SourceError("no such file", path=self._path)
        if os.path.isdir(self._path):
            raise SourceError("is a directory, not a video (an image sequence needs cam0/data.csv or data.csv)",
                              path=self._path)
        self._readers: list = []
        self._ts_mode: str | None = None  # decided on the first open
        self._pending = self._open()
        self._shape = tuple(self._pending.frame.shape)
        self._meta = self._pending.reader.meta()
        self._fps, self._frame_count = self._meta["fps"], self._meta["frame_count"]
        if backend == "pyav" and self._meta["rotation"]:
            warn(f"{self._path}: the video has a {self._meta['rotation']} degree rotation tag, which the pyav "
                 "backend does not apply (the opencv backend does); frames are as stored")

    def _new_reader(self):
        return (_CvReader if self._kind == "opencv" else _AvReader)(self._path)

    def _set_range(self, path, start, stop, step) -> None:
        """The file and the selection, checked (shared with the GPU decoder's source, a subclass)."""
        self._path = _fspath(path)
        self._start, self._stop, self._step = _check_range(start, stop, step)

    def _open(self) -> _Position:
        reader = self._new_reader()
        self._readers.append(reader)
        try:
            raws = []  # the reader's timestamps of frames 0..start
            for i in range(self._start + 1):
                if not reader.grab():
                    if i == 0:
                        raise SourceError("the video has no frame that can be decoded", path=self._path)
                    raise SourceError(f"start={self._start} is past the end of the video ({i} frames)",
                                      path=self._path)
                raws.append(reader.ts)
            frame = reader.retrieve()
            has_next = (self._stop is None or self._start + 1 < self._stop) and reader.grab()
            rate = _rate(reader.meta()["fps"])
            if self._ts_mode is None:
                # decided once, on the container's first two frames, so every start/stop/step gets the same times
                head = (raws + ([reader.ts] if has_next else []))[:2]
                ok = all(r is not None for r in head) and all(a < b for a, b in zip(head[:-1], head[1:], strict=True))
                self._ts_mode = "container" if ok else "index/fps"
                if not ok and rate is None:
                    raise SourceError("the container gives neither frame timestamps nor a frame rate; pass a "
                                      "frames CSV (--frames-csv)", path=self._path)
            retime = _Retimer(self._ts_mode, rate, self._path)
            for i, raw in enumerate(raws):
                ts = retime(i, raw)
            return _Position(reader, self._start, ts, frame, has_next, retime)
        except BaseException:
            self._release(reader)
            raise

    def _release(self, reader) -> None:
        reader.close()
        if reader in self._readers:
            self._readers.remove(reader)

    def _stamp(self, index: int, raw: int | None) -> int:
        """A frame's timestamp out of its pass: the container's, or ``index / fps`` (no repair; see _Retimer)."""
        if self._ts_mode == "container":
            return raw
        return _ns_from_seconds(Fraction(index) / _rate(self._fps))

    def _generate(self):
        pos, self._pending = (self._pending or self._open()), None
        reader, index, ts, frame, has_next, retime = (pos.reader, pos.index, pos.ts, pos.frame, pos.has_next,
                                                      pos.retime)
        self._ended_early = None
        try:
            while True:
                if frame is not None:
                    yield index, ts, self._check_frame(frame, index)
                if not has_next or self._closed:
                    break
                index += 1
                ts = retime(index, reader.ts)
                frame = reader.retrieve() if self._selected(index) else None
                has_next = (self._stop is None or index + 1 < self._stop) and reader.grab()
            if self._closed:
                return
            decoded = index + 1
            self._ts_repaired = retime.repaired
            expected = self._frame_count
            if expected is not None and self._stop is not None:
                expected = min(expected, self._stop)
            if expected is not None and decoded < expected and (self._stop is None or decoded < self._stop):
                why = f"; decode errors: {len(reader.errors)} (first: {reader.errors[0]})" if reader.errors else ""
                self._ended_early = (f"{self._path}: the stream ended early, after {decoded} frames; the container "
                                     f"reports {self._frame_count} (truncated or damaged file?){why}")
                warn(self._ended_early)
            if retime.repaired:
                warn(retime.report(decoded))
        finally:
            self._release(reader)

    def info(self) -> dict:
        d = super().info()
        d.update(self._meta)
        d["timestamps"] = self._ts_mode
        d["timestamps_repaired"] = self._ts_repaired
        return d

    def close(self) -> None:
        """Release every open reader (idempotent).

        Returns:
            None.
        Raises:
            Nothing beyond what releasing the decoder raises.
        """
        super().close()
        self._pending = None
        for r in list(self._readers):
            self._release(r)


# ------------------------------------------------------------------------------------------------------------------
# Image sequences and memory
# ------------------------------------------------------------------------------------------------------------------


def _find_sequence_csv(path: str, camera: str) -> str:
    if not os.path.exists(path):
        raise SourceError("no such file or directory", path=path)
    if os.path.isfile(path):
        return path
    for candidate in (os.path.join(path, camera, "data.csv"), os.path.join(path, "data.csv")):
        if os.path.isfile(candidate):
            return candidate
    raise SourceError(f"not an image sequence: no {camera}/data.csv or data.csv in the directory", path=path)


_INT64 = (-(1 << 63), (1 << 63) - 1)


def _parse_int(text: str, *, path, line, column) -> int:
    """An integer cell in the int64 range (``12``, ``1.2e3``), else an InputError naming the cell."""
    try:
        d = decimal.Decimal(text.strip())
    except decimal.InvalidOperation:
        d = None
    if d is None or not d.is_finite():
        raise InputError("not an integer", path=path, line=line, column=column, value=text)
    # the exponent first: int(Decimal("1e99999999")) would build a hundred-million-digit integer
    if d and d.adjusted() > 18 or not _INT64[0] <= int(d.to_integral_value()) <= _INT64[1]:
        raise InputError("out of the int64 range", path=path, line=line, column=column, value=text)
    if d != d.to_integral_value():
        raise InputError("not an integer", path=path, line=line, column=column, value=text)
    return int(d)


def _read_sequence_csv(csv_path: str) -> tuple[list[int], list[str]]:
    """``(timestamps, file names)`` of a ``#timestamp [ns],filename`` CSV; comment lines start with ``#``, and the
    first line may be a header without one."""
    table = read_table(csv_path, header=False, error=SourceError)
    stamps, names = [], []
    for j, row in enumerate(table.rows):
        line = int(table.lines[j])
        if row[0].lstrip().startswith("#"):
            continue
        if len(row) < 2:
            raise InputError("expected 'timestamp [ns],filename'", path=csv_path, line=line, value=",".join(row))
        if j == 0 and not row[0].strip().lstrip("-").isdigit():
            continue  # a header without '#' (only as the first line: later, a damaged row is an error)
        t = _parse_int(row[0], path=csv_path, line=line, column="timestamp [ns]")
        if stamps and t <= stamps[-1]:
            raise InputError(f"timestamps do not increase: {t} after {stamps[-1]}", path=csv_path, line=line)
        stamps.append(t)
        names.append(row[1].strip())
    return stamps, names


def _median_fps(stamps) -> float | None:
    if len(stamps) < 2:
        return None
    dt = float(np.median(np.diff(np.asarray(stamps, dtype=np.int64))))
    return 1e9 / dt if dt > 0 else None


class ImageSequence(FrameSource):
    """An EuRoC/ASL camera folder: ``data.csv`` (``#timestamp [ns],filename``) and the images in ``data/``.

    Args:
        path: the dataset folder (holding ``<camera>/data.csv``), the camera folder (holding ``data.csv``) or
            the CSV itself. ``self.path`` is the CSV.
        camera: the camera folder under a dataset folder (default ``"cam0"``).
        start, stop, step: the rows to yield, ``range(start, stop, step)``.

    Frames are ``(H, W, C)`` uint8 as the files hold them (``cv2.IMREAD_UNCHANGED``): gray -> C = 1, colour
    -> C = 3 BGR, BGRA -> BGR. ``fps`` is the median row rate; ``frame_count`` the number of rows. The CSV is read
    by :func:`relvis_warp.io.table.read_table`.

    Raises:
        SourceError: no such path, no ``data.csv``, a CSV that cannot be read or lists no images, ``start`` past
            the end, a selected image that is missing, a first image that cannot be decoded.
        InputError: a CSV row without a file name, a timestamp that is not an integer in int64 or does not
            increase (naming its line), a CSV that is not UTF-8 or malformed, non-8-bit images.
        ValueError, TypeError: bad ``start``/``stop``/``step``.

    Examples:
        >>> import os, tempfile
        >>> import cv2, numpy as np
        >>> from relvis_warp.io.video import ImageSequence
        >>> tmp = tempfile.TemporaryDirectory()
        >>> os.makedirs(os.path.join(tmp.name, "cam0", "data"))
        >>> with open(os.path.join(tmp.name, "cam0", "data.csv"), "w") as f:
        ...     for i in range(2):
        ...         _ = f.write(f"{i * 50_000_000},{i}.png\\n")
        ...         _ = cv2.imwrite(os.path.join(tmp.name, "cam0", "data", f"{i}.png"), np.zeros((4, 6), np.uint8))
        ...
        >>> seq = ImageSequence(tmp.name)
        >>> [(t, frame.shape) for t, frame in seq]
        [(0, (4, 6, 1)), (50000000, (4, 6, 1))]
        >>> tmp.cleanup()
    """

    _kind = "imread"

    def __init__(self, path, *, camera: str = "cam0", start: int = 0, stop: int | None = None, step: int = 1):
        super().__init__()
        self._start, self._stop, self._step = _check_range(start, stop, step)
        self._path = _find_sequence_csv(_fspath(path), camera)
        stamps, names = _read_sequence_csv(self._path)
        if not stamps:
            raise SourceError("the sequence lists no images", path=self._path)
        data = os.path.join(os.path.dirname(self._path), "data")
        self._files = [os.path.join(data, n) for n in names]
        self._stamps = stamps
        self._rows = range(self._start, min(self._stop or len(stamps), len(stamps)), self._step)
        if not self._rows:
            raise SourceError(f"start={self._start} is past the end of the sequence ({len(stamps)} images)",
                              path=self._path)
        missing = [self._files[i] for i in self._rows if not os.path.isfile(self._files[i])]
        if missing:
            raise SourceError(f"image {missing[0]} is missing ({len(missing)} of the {len(self._rows)} images "
                              "selected are missing)", path=self._path)
        self._frame_count, self._fps = len(stamps), _median_fps(stamps)
        self._first = self._read(self._rows[0])
        self._shape = tuple(self._first.shape)

    def _read(self, i: int) -> np.ndarray:
        f = self._files[i]
        try:
            img = cv2.imread(f, cv2.IMREAD_UNCHANGED)
        except cv2.error:  # e.g. a damaged header claiming a size past OpenCV's limit
            img = None
        if img is None:
            raise SourceError("cv2.imread cannot read it (missing, damaged or not an image)", path=f)
        if img.dtype != np.uint8:
            raise InputError(f"{img.dtype} pixels; only 8-bit images are supported", path=f)
        if img.ndim == 2:
            img = img[:, :, None]
        elif img.shape[2] == 4:
            img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
        if img.shape[2] not in CHANNELS:
            raise InputError(f"{img.shape[2]} channels; expected 1, 3 or 4", path=f)
        return img

    def _generate(self):
        first, self._first = self._first, None
        for i in self._rows:
            if self._closed:
                return
            img = first if first is not None else self._read(i)
            first = None
            yield i, self._stamps[i], self._check_frame(img, i)

    def info(self) -> dict:
        d = super().info()
        d.update({"timestamps": "data.csv", "data_dir": os.path.dirname(self._files[0]),
                  "duration_s": (self._stamps[-1] - self._stamps[0]) / 1e9})
        return d


class MemorySource(FrameSource):
    """Frames held in memory: a ``(T, H, W[, C])`` uint8 stack or a list of ``(H, W[, C])`` uint8 frames.

    Args:
        frames: the frames (C in {1, 3}; 2-D frames become C = 1). Yielded as views (not copies).
        timestamps_ns: ``T`` strictly increasing integers; default ``round(i * 1e9 / fps)``.
        fps: the nominal rate (also used for the default timestamps); None only with ``timestamps_ns``.
        start, stop, step: the frames to yield.

    Raises:
        SourceError: no frames.
        InputError: frames that are not uint8, not ``(H, W[, C])`` with C in {1, 3}, or of different shapes;
            timestamps of the wrong length, not integers or not strictly increasing.
        ValueError: an ``fps`` that is not a positive number, or none without ``timestamps_ns``; bad
            ``start``/``stop``/``step``.

    Examples:
        >>> import numpy as np
        >>> from relvis_warp.io.video import MemorySource
        >>> src = MemorySource([np.full((2, 2), v, np.uint8) for v in range(4)], step=2)
        >>> [int(frame.max()) for _, frame in src]
        [0, 2]
        >>> src.info()["frame_count"]
        4
    """

    _kind = "memory"

    def __init__(self, frames, timestamps_ns=None, fps: float | None = 30, *, start: int = 0,
                 stop: int | None = None, step: int = 1):
        super().__init__()
        self._start, self._stop, self._step = _check_range(start, stop, step)
        if isinstance(frames, np.ndarray):
            if frames.ndim == 3:
                frames = frames[..., None]
            if frames.ndim != 4:
                raise InputError(f"frames: expected a (T, H, W[, C]) stack, got shape {frames.shape}")
            items = frames
        else:
            items = [np.asarray(f) for f in frames]
            items = [f[..., None] if f.ndim == 2 else f for f in items]
        if len(items) == 0:
            raise SourceError("frames: the stack is empty")
        for i, f in enumerate(items if not isinstance(items, np.ndarray) else items[:1]):
            if f.dtype != np.uint8:
                raise InputError(f"frames: frame {i} is {f.dtype}; frames are uint8")
            if f.ndim != 3 or f.shape[2] not in CHANNELS:
                raise InputError(f"frames: frame {i} has shape {f.shape}; expected (H, W) or (H, W, C), C in {{1, 3}}")
            if f.shape != items[0].shape:
                raise InputError(f"frames: frame {i} has shape {f.shape}, the first frame {items[0].shape}")
        self._frames = items
        n = len(items)
        self._fps = float(fps) if fps is not None else None
        if fps is not None and not (math.isfinite(self._fps) and self._fps > 0):
            raise ValueError(f"fps: must be a positive number, got {fps!r}")
        if timestamps_ns is None:
            if fps is None:
                raise ValueError("fps: needed when timestamps_ns is not given")
            rate = _rate(fps)
            self._stamps = [_ns_from_seconds(Fraction(i) / rate) for i in range(n)]
            self._ts_mode = "index/fps"
        else:
            t = np.asarray(timestamps_ns)
            if t.shape != (n,):
                raise InputError(f"timestamps_ns: expected {n} values (one per frame), got shape {t.shape}")
            if t.dtype.kind == "f" and np.all(np.isfinite(t)) and np.all(t == np.round(t)):
                t = t.astype(np.int64)
            if t.dtype.kind not in "iu":
                raise InputError(f"timestamps_ns: expected integer nanoseconds, got {t.dtype}")
            bad = np.flatnonzero(np.diff(t) <= 0)
            if bad.size:
                j = int(bad[0]) + 1
                raise InputError(f"timestamps_ns: not strictly increasing at frame {j} ({int(t[j])} after "
                                 f"{int(t[j - 1])})")
            self._stamps = [int(v) for v in t]
            self._ts_mode = "given"
        self._frame_count = n
        self._shape = tuple(items[0].shape)

    def _generate(self):
        for i in range(self._start, min(self._stop or self._frame_count, self._frame_count), self._step):
            if self._closed:
                return
            yield i, self._stamps[i], self._check_frame(self._frames[i], i)

    def info(self) -> dict:
        d = super().info()
        d["timestamps"] = self._ts_mode
        return d


# ------------------------------------------------------------------------------------------------------------------
# Sensor-clock timestamps
# ------------------------------------------------------------------------------------------------------------------


def _frame_table(frames, reference: str) -> tuple[np.ndarray, np.ndarray, str]:
    """``(frame_numbers, timestamps_ns, description)`` from a frames CSV path or a pair of integer arrays."""
    if isinstance(frames, (str, os.PathLike)):
        numbers, stamps = frame_timestamps_from_csv(frames, reference=reference)
        return np.asarray(numbers, np.int64), np.asarray(stamps, np.int64), f"{os.fspath(frames)} ({reference})"
    try:
        numbers, stamps = frames
    except (TypeError, ValueError):
        raise TypeError("frames: expected a frames CSV path or a (frame_numbers, timestamps_ns) pair, got "
                        f"{type(frames).__name__}") from None
    numbers, stamps = np.asarray(numbers), np.asarray(stamps)
    if numbers.ndim != 1 or numbers.shape != stamps.shape or numbers.size == 0:
        raise InputError(f"frames: expected two 1-D arrays of one length, got shapes {numbers.shape} and "
                         f"{stamps.shape}")
    if numbers.dtype.kind not in "iu" or stamps.dtype.kind not in "iu":
        raise InputError(f"frames: expected integer frame numbers and nanoseconds, got {numbers.dtype} and "
                         f"{stamps.dtype}")
    numbers, stamps = numbers.astype(np.int64), stamps.astype(np.int64)
    if numbers.min() < 0:
        raise InputError(f"frames: negative frame number {int(numbers.min())}")
    order = np.argsort(numbers, kind="stable")
    numbers, stamps = numbers[order], stamps[order]
    if np.any(np.diff(numbers) == 0):
        raise InputError(f"frames: frame number {int(numbers[np.flatnonzero(np.diff(numbers) == 0)[0]])} repeats")
    bad = np.flatnonzero(np.diff(stamps) <= 0)
    if bad.size:
        j = int(bad[0]) + 1
        raise InputError(f"frames: timestamps do not increase with the frame number: frame {int(numbers[j])} at "
                         f"{int(stamps[j])} ns, frame {int(numbers[j - 1])} at {int(stamps[j - 1])} ns")
    return numbers, stamps, "given"


def _describe_indices(indices: list[int]) -> str:
    """``frame 7``, ``frames 633-634`` (a run) or ``frames 2, 4, 9, ...`` (the first five)."""
    if len(indices) == 1:
        return f"frame {indices[0]}"
    if indices[-1] - indices[0] == len(indices) - 1:
        return f"frames {indices[0]}-{indices[-1]}"
    return "frames " + ", ".join(map(str, indices[:5])) + (", ..." if len(indices) > 5 else "")


class RetimedSource(FrameSource):
    """A source whose timestamps come from a per-frame log; see :func:`with_frame_timestamps`.

    Args:
        source: the source whose frames are retimed.
        frames: a frames CSV path or a ``(frame_numbers, timestamps_ns)`` pair.
        reference: for a CSV, which instant of each frame.

    Raises:
        TypeError: ``source`` is not a FrameSource, or ``frames`` neither a path nor a pair.
        InputError: a frame table that breaks the rules of :func:`with_frame_timestamps`.

    Examples:
        >>> import numpy as np
        >>> from relvis_warp.io.video import MemorySource, RetimedSource, with_frame_timestamps
        >>> src = MemorySource(np.zeros((2, 2, 2), np.uint8))
        >>> log = (np.array([0, 1]), np.array([1_000, 34_000]))
        >>> timed = with_frame_timestamps(src, log)
        >>> isinstance(timed, RetimedSource), [t for t, _ in timed]
        (True, [1000, 34000])
    """

    def __init__(self, source: FrameSource, frames, *, reference: str = "start"):
        super().__init__()
        if not isinstance(source, FrameSource):
            raise TypeError(f"source: expected a FrameSource, got {type(source).__name__}")
        numbers, stamps, self._described = _frame_table(frames, reference)
        self._inner = source
        self._map = dict(zip(numbers.tolist(), stamps.tolist(), strict=True))
        self._csv = os.fspath(frames) if isinstance(frames, (str, os.PathLike)) else "the frame table"
        self._path, self._shape, self._fps = source.path, source.shape, source.fps
        self._start, self._stop, self._step = source._start, source._stop, source._step
        self._kind = source._kind
        fc = source.frame_count
        self._frame_count = int(np.count_nonzero(numbers < fc)) if fc is not None else len(numbers)
        self._rows = len(numbers)

    @property
    def ended_early(self) -> str | None:
        return self._inner.ended_early

    @property
    def device_frames(self) -> bool:
        return self._inner.device_frames

    @property
    def order(self) -> str:
        """The inner source's channel order (``"bgr"`` where the inner source leaves it unset)."""
        inner = self._inner.order
        return inner if inner is not None else "bgr"

    @property
    def ring(self) -> int | None:
        """The inner source's frame-buffer ring (a frame is valid until ``ring`` more are pulled), or None."""
        return self._inner.ring

    @property
    def timestamps_ns(self) -> np.ndarray:
        """The sensor-clock timestamps of the frames this source yields (known before decoding), int64."""
        fc = self._inner.frame_count
        keys = sorted(k for k in self._map if fc is None or k < fc)
        keys = [k for k in keys if k >= self._start and (self._stop is None or k < self._stop)
                and (k - self._start) % self._step == 0]
        return np.array([self._map[k] for k in keys], dtype=np.int64)

    def _generate(self):
        dropped, seen = [], 0
        for index, _, frame in self._inner.iter_indexed():
            seen += 1
            ts = self._map.get(index)
            if ts is None:
                dropped.append(index)
                continue
            yield index, ts, frame
        if dropped and not (self._closed or self._inner.closed):
            warn(f"{self._name}: {len(dropped)} of the {seen} frames read have no row in {self._csv} "
                 f"({_describe_indices(dropped)}); they are dropped")

    def info(self) -> dict:
        d = self._inner.info()
        d.update({"kind": f"{type(self).__name__}({type(self._inner).__name__})", "frame_count": self._frame_count,
                  "container_frame_count": self._inner.frame_count, "container_timestamps": d.get("timestamps"),
                  "timestamps": self._described, "frame_table_rows": self._rows})
        return d

    def close(self) -> None:
        """Close this source and the inner one.

        Returns:
            None.
        Raises:
            Nothing beyond the inner source's ``close``.
        """
        super().close()
        self._inner.close()


def with_frame_timestamps(source: FrameSource, frames, *, reference: str = "start") -> RetimedSource:
    """``source`` with sensor-clock timestamps: container frame ``i`` gets the entry with ``frame_number == i``.

    Args:
        source: any frame source (its ``iter_indexed`` index is the container frame number).
        frames: a per-frame log like phone-walk's ``frames.csv`` (``timestamp_ns,frame_number,...``), read and
            checked here by :func:`relvis_warp.io.sync.frame_timestamps_from_csv`, or a pair of integer arrays
            ``(frame_numbers, timestamps_ns)`` (checked the same way: unique numbers >= 0, timestamps strictly
            increasing with the frame number).
        reference: for a CSV, which instant of each frame (``"start"``, ``"exposure_mid"``, ``"frame_mid"``;
            see :func:`~relvis_warp.io.sync.frame_timestamps_from_csv`).

    Frames without an entry are dropped; when the stream has been read to its end, one
    :class:`~relvis_warp.errors.RelvisWarning` says how many and which. The result's ``frame_count`` is the
    number of container frames that have an entry (phone-walk: 633 of 635).

    Returns:
        A :class:`RetimedSource` (closing it closes ``source``).
    Raises:
        InputError: the CSV breaks :func:`~relvis_warp.io.sync.frame_timestamps_from_csv`'s rules, or the pair is
            not two equal-length 1-D integer arrays with unique numbers >= 0 and timestamps increasing with them.
        TypeError: ``source`` is not a FrameSource, or ``frames`` neither a path nor a pair.
    """
    return RetimedSource(source, frames, reference=reference)
