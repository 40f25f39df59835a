"""Opening a frame source from what the caller has: :func:`open_source`.

The one place that knows every kind of source: the frame sources of :mod:`.video` (videos on the CPU, image
sequences, frames in memory, retimed sources) and :mod:`.nvdec`'s GPU decoder, with the NVDEC -> OpenCV fallback.
Its own module so that neither of those imports the other's caller (``nvdec`` builds on ``video``).
"""

from __future__ import annotations

import os

import numpy as np

from ..errors import SourceError, warn
from . import nvdec
from .video import (
    BACKENDS,
    CPU_BACKENDS,
    FrameSource,
    ImageSequence,
    MemorySource,
    VideoSource,
    with_frame_timestamps,
)

__all__ = ["open_source"]


def _open_video(path: str, backend: str, device, start: int, stop: int | None, step: int) -> FrameSource:
    """A video file with ``backend`` (see :data:`~relvis_warp.io.video.BACKENDS`), with the nvdec -> opencv
    fallback."""
    if backend in CPU_BACKENDS:
        return VideoSource(path, backend, start=start, stop=stop, step=step)
    if backend not in BACKENDS:
        raise ValueError(f"backend: expected one of {BACKENDS}, got {backend!r}")
    if backend == "auto" and not nvdec.use_nvdec(device):
        return VideoSource(path, "opencv", start=start, stop=stop, step=step)
    nvdec.pynvvideocodec()  # backend="nvdec" without PyNvVideoCodec: NvdecUnavailable, naming the extra
    try:
        return nvdec.NvdecSource(path, "cuda:0" if device is None else device, start=start, stop=stop, step=step)
    except nvdec.NvdecUnsupported as e:
        warn(f"{path}: NVDEC cannot decode it ({e.problem}); decoding it with OpenCV instead")
    return VideoSource(path, "opencv", start=start, stop=stop, step=step)


def open_source(source, backend: str = "opencv", *, start: int = 0, stop: int | None = None, step: int = 1,
                frame_timestamps=None, camera: str = "cam0", device=None) -> FrameSource:
    """Open a frame source from a path (or pass one through).

    * a :class:`~relvis_warp.io.video.FrameSource`: returned as is (``start``/``stop``/``step`` must be left at
      their defaults);
    * a NumPy array or a list/tuple of frames: :class:`~relvis_warp.io.video.MemorySource`;
    * a directory holding ``<camera>/data.csv`` or ``data.csv``, or a ``.csv`` file:
      :class:`~relvis_warp.io.video.ImageSequence`;
    * any other file: a video with ``backend`` (:data:`~relvis_warp.io.video.BACKENDS`):
      :class:`~relvis_warp.io.video.VideoSource` for ``"opencv"`` and ``"pyav"``;
      :class:`~relvis_warp.io.nvdec.NvdecSource` on ``device`` (default ``"cuda:0"``) for ``"nvdec"``; for
      ``"auto"`` NvdecSource when ``device`` (default: :func:`relvis_warp.default_device`) is CUDA and
      PyNvVideoCodec imports, else the OpenCV VideoSource. A file NVDEC refuses (its codec, a 10-bit or 4:4:4
      stream) is opened with OpenCV instead, with one :class:`~relvis_warp.errors.RelvisWarning` naming the file
      and the reason.

    Args:
        source: a path (``str`` / ``os.PathLike``), a ``(T, H, W[, C])`` uint8 array or a list/tuple of frames, or
            a FrameSource.
        backend: the video decoder, one of :data:`~relvis_warp.io.video.BACKENDS` (videos only).
        start, stop, step: the container frames to yield, ``range(start, stop, step)``.
        frame_timestamps: a frames CSV path: the result is wrapped with
            :func:`~relvis_warp.io.video.with_frame_timestamps` (sensor-clock timestamps).
        camera: the camera folder of an image-sequence dataset.
        device: the decoding device for ``"nvdec"`` / ``"auto"``.
    Returns:
        The :class:`~relvis_warp.io.video.FrameSource` (open: its first frame is decoded).
    Raises:
        SourceError: a missing path, media that cannot be opened or decoded (see :mod:`relvis_warp.io.video`).
        InputError: bad content (a frames CSV, an image sequence's CSV, frames of mixed shapes).
        NvdecUnavailable: ``"nvdec"`` without PyNvVideoCodec (an ``ImportError`` naming the ``nvdec`` extra).
        ValueError: an unknown backend, bad ``start``/``stop``/``step``, or a range given with an open source.
        TypeError: ``source`` of another type.

    Examples:
        >>> import numpy as np
        >>> from relvis_warp.io.opener import open_source
        >>> from relvis_warp.io.video import MemorySource
        >>> src = MemorySource(np.zeros((2, 4, 4), np.uint8))
        >>> open_source(src) is src
        True
    """
    if isinstance(source, FrameSource):
        if (start, stop, step) != (0, None, 1):
            raise ValueError("start/stop/step: give them when opening the source, not for an open one")
        src = source
    elif isinstance(source, (np.ndarray, list, tuple)):
        src = MemorySource(source, start=start, stop=stop, step=step)
    else:
        try:
            path = os.fspath(source)
        except TypeError:
            raise TypeError(f"source: expected a path, an array or list of frames or a FrameSource, got "
                            f"{type(source).__name__}") from None
        if not os.path.exists(path):
            raise SourceError("no such file or directory", path=path)
        if os.path.isdir(path) or path.lower().endswith(".csv"):
            src = ImageSequence(path, camera=camera, start=start, stop=stop, step=step)
        else:
            src = _open_video(path, backend, device, start, stop, step)
    if frame_timestamps is not None:
        try:
            src = with_frame_timestamps(src, frame_timestamps)
        except BaseException:
            if src is not source:
                src.close()
            raise
    return src
