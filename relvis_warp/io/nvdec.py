"""GPU video decoding with NVIDIA PyNvVideoCodec (NVDEC): :class:`NvdecSource`, frames that never leave the device.

:class:`NvdecSource` is a :class:`~relvis_warp.io.video.FrameSource` (``open_source(path, backend="nvdec")``, or
``"auto"``) that demuxes with PyNvVideoCodec's FFmpeg demuxer, decodes on the GPU's NVDEC engines to NV12 and
converts each frame on the device with :func:`relvis_warp.color.nv12_to_bgr` into a ``(H, W, 3)`` uint8 ``wp.array``
(BGR, or RGB with ``order="rgb"``); no frame passes through host memory. It is meant to be a drop-in for the OpenCV
backend: the frame count, nominal fps and rotation tag are read with OpenCV (no frame is decoded for that), the
timestamps follow OpenCV's rule for ``CAP_PROP_POS_MSEC`` from the same container pts, and the pass over the stream
(``start``/``stop``/``step``, the container-pts-or-index/fps decision, the repair of timestamps that do not increase,
the early-end warning) is VideoSource's own code, so timestamps and counts are those of ``VideoSource(path, "opencv")``.
``benchmarks/gpu/nvdec_check.py`` measures exactly that on a GPU: decode-only frames/s (NvdecSource, the bare
PyNvVideoCodec loop, OpenCV), the count and timestamp equality, and per-frame mean / 99th-percentile absolute
differences against OpenCV's frames.

Colour: NV12 of 8-bit 4:2:0 streams only (10-bit or 4:2:2 / 4:4:4 streams raise :class:`NvdecUnsupported`, a
:class:`~relvis_warp.errors.SourceError`, at open). The matrix and range follow ``color``: ``"opencv"`` (default)
does what OpenCV's FFmpeg backend (swscale) does, so the two backends agree: the stream's tags when both its matrix
(BT.601 / BT.709) and its range are tagged, otherwise BT.601, in the tagged range or limited; ``"stream"`` uses the
tags where present and otherwise BT.709 for a height >= 720 (BT.601 below) and limited range, what most players do.
``matrix=`` / ``full_range=`` override both. Chroma is the 2x2 block's sample (``chroma="nearest"``, what swscale's
unscaled path does) or bilinear (``"bilinear"``). ``info()`` records ``color_matrix``, ``color_range`` and
``color_source``. A container rotation tag is applied like OpenCV applies it (``rotate="auto"``) or not
(``rotate="none"``: frames as stored, with a warning, like the pyav backend).

Buffering and streams: the yielded frame is one of ``ring`` device buffers allocated once per pass (default 8,
``8 H W 3`` bytes: 50 MB at 1080p), written in turn: **a yielded frame is valid until** ``ring`` **more frames have
been pulled** (copy it, or keep a consumer's queue at most ``ring - 2`` deep, as the pipeline does with
:attr:`NvdecSource.ring`). The decoder works on a stream of its own; each conversion is launched on the device's
current Warp stream (``wp.get_stream(device)`` when the frame is pulled) after that stream waits (on the device, no
host sync) for the decoder's copy of the surface, so a consumer that launches on the same stream sees the frame
ready in stream order. Before the decoder is given the next packet its stream waits for the conversions already
launched, so a decoder surface is never overwritten while a conversion reads it. A consumer on another stream must
wait for the current stream itself (``its_stream.wait_stream(wp.get_stream(device))``), and a ring buffer it still
reads is rewritten once ``ring`` more frames have been pulled, whatever stream reads it.

Fallback: ``open_source(..., backend="nvdec" | "auto")`` catches :class:`NvdecUnsupported` (a codec NVDEC refuses,
e.g. MJPEG or Cinepak in an AVI, a 10-bit or 4:4:4 stream, a stream NVDEC decodes no frame from) and warns once,
one line naming the file and the reason, then opens the OpenCV :class:`~relvis_warp.io.video.VideoSource` instead.
Without PyNvVideoCodec (or without a driver it can load), ``backend="nvdec"`` raises :class:`NvdecUnavailable`
(an ``ImportError``) naming the extra, ``pip install 'relvis-warp[nvdec]'``; ``"auto"`` quietly uses OpenCV.
"""

from __future__ import annotations

import math
import os
from collections import deque

import numpy as np
import warp as wp

from .._arrays import get_device, init
from ..color import CHROMA, ORDERS, Nv12Params, launch_nv12, matrix_name, nv12_to_bgr
from ..errors import RelvisError, SourceError, warn
from .video import FrameSource, VideoSource, opencv_metadata

__all__ = ["EXTRA", "NvdecSource", "NvdecUnavailable", "NvdecUnsupported", "available", "nv12_to_bgr",
           "pynvvideocodec", "use_nvdec"]

EXTRA = "pip install 'relvis-warp[nvdec]'"
"""How to install PyNvVideoCodec for this package."""

NOPTS = -(1 << 63)  # FFmpeg's AV_NOPTS_VALUE
COLOR_POLICIES = ("opencv", "stream")


class NvdecUnavailable(RelvisError, ImportError):
    """PyNvVideoCodec is not installed or cannot be loaded (no NVIDIA driver with NVDEC); names the extra.

    Args:
        *args: the message (as for ``ImportError``).

    Raises:
        Nothing beyond ``ImportError``'s constructor.

    Examples:
        >>> from relvis_warp.io.nvdec import NvdecUnavailable
        >>> from relvis_warp.errors import RelvisError
        >>> issubclass(NvdecUnavailable, RelvisError)
        True
    """


class NvdecUnsupported(SourceError):
    """NVDEC (or this source) cannot decode the file: an unsupported codec, bit depth or chroma format.

    ``open_source(..., backend="nvdec" | "auto")`` falls back to OpenCV on it; ``NvdecSource`` itself raises it.

    Args:
        problem, path, line, column, value: as for :class:`~relvis_warp.errors.InputError`.

    Raises:
        TypeError: as :class:`~relvis_warp.errors.InputError`.

    Examples:
        >>> from relvis_warp.io.nvdec import NvdecUnsupported
        >>> from relvis_warp.errors import SourceError
        >>> issubclass(NvdecUnsupported, SourceError)
        True
    """


def _one_line(e: BaseException) -> str:
    text = " ".join(str(e).split()) or type(e).__name__
    return text if len(text) <= 300 else text[:297] + "..."


def pynvvideocodec():
    """The ``PyNvVideoCodec`` module, imported.

    Returns:
        The module.
    Raises:
        NvdecUnavailable: it is not installed, or cannot load the driver's NVDEC libraries (the reason and the
            extra to install in the message).
    """
    try:
        import PyNvVideoCodec as nvc
    except ImportError as e:
        raise NvdecUnavailable(f"the nvdec backend needs PyNvVideoCodec ({EXTRA}): {_one_line(e)}") from e
    except Exception as e:  # its __init__ raises RuntimeError when the driver's NVDEC/NVENC libraries are missing
        raise NvdecUnavailable(f"the nvdec backend needs PyNvVideoCodec and an NVIDIA driver it can load ({EXTRA}): "
                               f"{_one_line(e)}") from e
    return nvc


def available() -> bool:
    """Whether PyNvVideoCodec can be imported here (and so ``backend="nvdec"`` can be tried).

    Returns:
        True where :func:`pynvvideocodec` succeeds.
    Raises:
        Nothing beyond the import itself (its failures give False).
    """
    try:
        pynvvideocodec()
    except NvdecUnavailable:
        return False
    return True


def use_nvdec(device) -> bool:
    """``backend="auto"``'s choice: NVDEC when ``device`` (None: the default device) is CUDA and PyNvVideoCodec
    imports.

    Args:
        device: a Warp device or its name, or None (any CUDA device present).
    Returns:
        Whether to decode with NVDEC (an unknown device name: False).
    Raises:
        Nothing beyond Warp's initialisation.
    """
    init()
    if device is None:
        cuda = wp.is_cuda_available()
    else:
        try:
            cuda = get_device(device).is_cuda
        except ValueError:
            return False
    return bool(cuda) and available()


def _enum_name(value) -> str:
    """``cudaVideoCodec.H264`` -> ``"H264"`` (pybind11 enums print as ``Type.NAME``)."""
    name = getattr(value, "name", None)
    return str(name if name is not None else value).split(".")[-1]


def _wrap64(v: int) -> int:
    """Two's-complement int64 wrap, as FFmpeg's int64 arithmetic would give (only for degenerate timestamps)."""
    return ((v + (1 << 63)) % (1 << 64)) - (1 << 63)


def _choose_color(policy: str, space, rng, height: int) -> tuple[str, bool, str]:
    """``(matrix, full_range, why)`` from the demuxer's ColorSpace / ColorRange (names BT_601, BT_709, UNSPEC and
    MPEG, JPEG, UDEF) under ``policy``."""
    sp, rg = _enum_name(space).upper(), _enum_name(rng).upper()
    tagged_matrix = {"BT_709": "bt709", "BT_601": "bt601"}.get(sp)
    tagged_full = {"JPEG": True, "MPEG": False}.get(rg)
    if policy == "opencv":
        # cap_ffmpeg_impl.hpp sets the frame's colour space only when it and the range are both specified; swscale's
        # default is BT.601 and the range of the pixel format (full for yuvj*, which the demuxer reports as JPEG)
        if tagged_matrix is not None and tagged_full is not None:
            return tagged_matrix, tagged_full, f"stream tags ({sp}, {rg}), as OpenCV"
        full = bool(tagged_full)
        return "bt601", full, (f"OpenCV's default for a stream tagged {sp}, {rg}: BT.601, "
                               f"{'full' if full else 'limited'} range")
    if tagged_matrix is not None:
        matrix, why = tagged_matrix, f"stream tag {sp}"
    else:
        matrix = "bt709" if height >= 720 else "bt601"
        why = f"untagged matrix: {'BT.709 for a height >= 720' if height >= 720 else 'BT.601 below 720 rows'}"
    full = bool(tagged_full)
    why += f", {'tagged' if tagged_full is not None else 'untagged (limited)'} range {rg}"
    return matrix, full, why


class _NvdecReader:
    """One pass over the file: PyNvVideoCodec's demuxer and decoder behind ``grab()`` / ``retrieve()``, the reader
    protocol of ``relvis_warp.io.video`` (``ts``: the grabbed frame's timestamp in ns or None; ``errors``)."""

    def __init__(self, src: NvdecSource):
        nvc = src._nvc
        self.src, self.path, self.ts, self.errors = src, src._path, None, []
        self.device, self.stream = src._device, src._dec_stream
        self.demux = self.dec = self._cur = None
        self._frames: deque = deque()
        self._eof = self._flushed = False
        self._fed = self._returned = 0
        self._table: dict[int, tuple[int, int]] = {}  # packet number -> (pts, dts), while its frame is pending
        self._seq = 0
        self._seq_mode = True  # the packet number is what the decoder carries as the frame's timestamp
        self._dts_by_pts: dict[int, int] = {}
        self._start_pts: int | None = None
        self._readers_since_decode: list = []  # streams that read decoder surfaces since the last Decode()
        self._views: dict[int, tuple] = {}
        self._ring: list[wp.array] | None = None
        self._slot = 0
        try:
            self.demux = nvc.CreateDemuxer(filename=self.path)
        except Exception as e:
            raise SourceError(f"PyNvVideoCodec cannot open it as a video: {_one_line(e)}", path=self.path) from None
        try:
            self._check_format()
            self.codec = self.demux.GetNvCodecId()
            # The bare decoder (not SimpleDecoder): SimpleDecoder refuses elementary streams (raw .h264) and decodes
            # by index; CreateDecoder + the demuxer's packets give every frame in presentation order (NVDEC's
            # display callback) with the timestamp we hand it per packet, which is how pts are kept exact.
            cuda = self.stream is not None
            # the decoder copies each surface out on our decoder stream (so conversions can wait for it there) in
            # Warp's context of the device (its primary context, which PyNvVideoCodec validates the stream against)
            self.dec = nvc.CreateDecoder(gpuid=max(self.device.ordinal, 0), codec=self.codec,
                                         cudacontext=int(self.device.context) if cuda else 0,
                                         cudastream=int(self.stream.cuda_stream) if cuda else 0, usedevicememory=True)
        except NvdecUnsupported:
            self.close()
            raise
        except Exception as e:
            name = self.codec_name()
            self.close()
            raise NvdecUnsupported(f"NVDEC refuses the {name} stream: {_one_line(e)}", path=self.path) from None
        self._packets = iter(self.demux)
        try:
            self._tb = float(self.demux.GetTimebaseNum()) / float(self.demux.GetTimebaseDen())
        except Exception:
            self._tb = None  # no time base: timestamps come from index/fps (VideoSource decides)
        if src._color is None:
            src._color = self._color()

    # --- format ------------------------------------------------------------------------------------------------
    def codec_name(self) -> str:
        try:
            return _enum_name(self.demux.GetNvCodecId())
        except Exception:
            return "unknown-codec"

    def _check_format(self) -> None:
        try:
            depth = int(self.demux.BitDepth())
        except Exception:
            depth = 8
        if depth != 8:
            raise NvdecUnsupported(f"{depth}-bit video (NVDEC gives P016 surfaces; NvdecSource converts 8-bit NV12 "
                                   "only)", path=self.path)
        try:
            chroma = _enum_name(self.demux.ChromaFormat())
        except Exception:
            chroma = "420"
        if not chroma.endswith("420"):  # cudaVideoChromaFormat.420 (Monochrome, 422, 444 are refused)
            raise NvdecUnsupported(f"chroma format {chroma} (NvdecSource converts 4:2:0 NV12 only)", path=self.path)

    def _color(self) -> tuple[str, bool, str]:
        s = self.src
        if s._matrix is not None and s._full is not None:
            return s._matrix, s._full, "given"
        try:
            space, rng = self.demux.ColorSpace(), self.demux.ColorRange()
        except Exception:
            space, rng = "UNSPEC", "UDEF"
        try:
            height = int(self.demux.Height())
        except Exception:
            height = 0
        matrix, full, why = _choose_color(s._policy, space, rng, height)
        if s._matrix is not None:
            matrix, why = s._matrix, why + "; matrix given"
        if s._full is not None:
            full, why = s._full, why + "; range given"
        return matrix, full, why

    # --- decoding ----------------------------------------------------------------------------------------------
    def _before_decode(self) -> None:
        """The decoder's next copies may overwrite the surfaces converted since the last Decode(): wait for them."""
        if self.stream is None:
            return
        for st in self._readers_since_decode:
            self.stream.wait_stream(st)
        self._readers_since_decode.clear()

    def _decode(self, packet, empty: bool) -> None:
        self._before_decode()
        try:
            frames = self.dec.Decode(packet)
        except Exception as e:
            if self._returned == 0 and not self._frames:
                raise NvdecUnsupported(f"NVDEC cannot decode the {self.codec_name()} stream: {_one_line(e)}",
                                       path=self.path) from None
            self.errors.append(_one_line(e))  # a damaged packet: skipped, like FFmpeg's own tools do
            frames = []
        if empty:
            self._flushed = True
        self._frames.extend(frames)

    def _feed(self) -> None:
        try:
            packet = next(self._packets)
        except StopIteration:
            packet = None
        except Exception as e:  # a read error: flush what the decoder holds, then stop
            self.errors.append(_one_line(e))
            packet = None
        if packet is None:
            if not self._flushed:
                self._decode(self.src._nvc.PacketData(), True)
            self._eof = True
            return
        size = int(packet.bsl)
        if size:
            pts, dts = int(packet.pts), int(packet.dts)
            if self._start_pts is None and pts != NOPTS:
                self._start_pts = pts  # FFmpeg's stream start_time: the first packet's pts (decode order)
            if self._seq_mode:
                try:
                    packet.pts = self._seq
                except (AttributeError, TypeError):
                    self._seq_mode = False
            if self._seq_mode:
                self._table[self._seq] = (pts, dts)
                self._seq += 1
                if len(self._table) > 512:  # packets whose frame never came (damaged): forget the oldest
                    for k in sorted(self._table)[:256]:
                        del self._table[k]
            else:
                self._dts_by_pts[pts] = dts
            self._fed += 1
        self._decode(packet, not size)
        if not size:
            self._eof = True

    def grab(self) -> bool:
        while not self._frames:
            if self._eof:
                self._cur = None
                if self._returned == 0 and self._fed:
                    raise NvdecUnsupported(f"NVDEC decoded no frame from the {self._fed} packets of the "
                                           f"{self.codec_name()} stream", path=self.path)
                return False
            self._feed()
        f = self._cur = self._frames.popleft()
        self._returned += 1
        key = int(f.getPTS() if hasattr(f, "getPTS") else f.timestamp)
        if self._seq_mode:
            pts, dts = self._table.pop(key, (NOPTS, NOPTS))
        else:
            pts, dts = key, self._dts_by_pts.pop(key, NOPTS)
        self.ts = self._timestamp(pts, dts)
        return True

    def _timestamp(self, pts: int, dts: int) -> int | None:
        """What ``VideoSource(path, "opencv")`` gives: OpenCV's ``CAP_PROP_POS_MSEC``,
        ``(pts - start_time) * time_base`` in ms as a double (a frame without pts: its dts; without either: 0 ms),
        rounded to ns, None if negative.

        OpenCV takes a frame whose pts is exactly 0 from the decoder's ``pkt_dts`` (the dts of the packet that made
        the decoder output it), which for a well-formed stream is that same instant; the pts is used here."""
        if self._tb is None:
            return None
        picture = pts if pts != NOPTS else dts
        if picture == NOPTS:
            ms = 0.0
        else:
            start = self._start_pts if self._start_pts is not None else NOPTS
            ms = float(_wrap64(picture - start)) * self._tb * 1000.0
        return int(round(ms * 1_000_000)) if math.isfinite(ms) and ms >= 0 else None

    # --- conversion --------------------------------------------------------------------------------------------
    def _planes(self, f):
        """``(y, uv, params)`` of a decoded NV12 frame: 2-D uint8 views of the decoder's surface (cached by address)."""
        views = f.cuda()
        yc = views[0].__cuda_array_interface__
        ptr = int(yc["data"][0])
        h, w = int(yc["shape"][0]), int(yc["shape"][1])
        strides = yc.get("strides")
        pitch = int(strides[0]) if strides else w
        key = (ptr, h, w, pitch)  # the decoder's output pool: a few buffers, reused (reallocated on a size change)
        hit = self._views.get(key)
        if hit is not None:
            return hit
        if len(self._views) > 64:
            self._views.clear()
        fmt = _enum_name(getattr(f, "format", "NV12")).upper()
        if "NV12" not in fmt:
            raise NvdecUnsupported(f"NVDEC returned {fmt} surfaces (NvdecSource converts NV12 only)", path=self.path)
        uv_ptr = int(views[1].__cuda_array_interface__["data"][0]) if len(views) > 1 else ptr + pitch * h
        # PyNvVideoCodec copies both planes with the luma pitch (NvDecoder::GenerateNativeOutput); for an odd width
        # its chroma rows end with a lone U byte, so only width // 2 pairs are read (the last column reuses the last)
        y = wp.array(ptr=ptr, dtype=wp.uint8, shape=(h, w), strides=(pitch, 1), device=self.device, copy=False)
        uv = wp.array(ptr=uv_ptr, dtype=wp.uint8, shape=((h + 1) // 2, 2 * max(1, w // 2)), strides=(pitch, 1),
                      device=self.device, copy=False)
        p = self.src._params_for(w, h)
        self._views[key] = (y, uv, p)
        return y, uv, p

    def retrieve(self) -> wp.array:
        y, uv, p = self._planes(self._cur)
        if self._ring is None or tuple(self._ring[0].shape) != p.out_shape:
            self._ring = [wp.empty(p.out_shape, dtype=wp.uint8, device=self.device) for _ in range(self.src._ring)]
            self._slot = 0
        out = self._ring[self._slot]
        self._slot = (self._slot + 1) % len(self._ring)
        stream = None
        if self.stream is not None:
            stream = wp.get_stream(self.device)
            if stream.cuda_stream != self.stream.cuda_stream:
                stream.wait_stream(self.stream)  # the decoder's copy of this surface, on the device
                if all(s.cuda_stream != stream.cuda_stream for s in self._readers_since_decode):
                    self._readers_since_decode.append(stream)
        launch_nv12(y, uv, p, out, self.device, stream=stream)
        return out

    # --- the rest ----------------------------------------------------------------------------------------------
    def meta(self) -> dict:
        return self.src._meta_dict(self)

    def close(self) -> None:
        if self.dec is None and self.demux is None:
            return
        if self.stream is not None:
            try:  # conversions may still read decoder surfaces: let them finish before the decoder frees them
                for st in [*self._readers_since_decode, self.stream]:
                    wp.synchronize_stream(st)
            except Exception:
                pass
        self._frames.clear()
        self._cur = None
        self._views.clear()
        self._packets = None
        self.dec = None
        self.demux = None


class NvdecSource(VideoSource):
    """A video file decoded by NVDEC through PyNvVideoCodec; frames are ``(H, W, 3)`` uint8 ``wp.array`` s on the
    CUDA device (see the module docstring for colour, buffering and stream rules).

    Args:
        path: the video file.
        device: the CUDA device that decodes and holds the frames (default ``"cuda:0"``).
        start, stop, step: the container frames to yield, ``range(start, stop, step)`` (frames before ``start``
            are decoded and dropped; unselected frames are not converted).
        order: ``"bgr"`` (default, OpenCV's) or ``"rgb"``.
        ring: the number of frame buffers a pass cycles through (>= 2, default 8): a yielded frame is valid until
            ``ring`` more frames have been pulled.
        chroma: ``"nearest"`` (default) or ``"bilinear"`` chroma upsampling.
        color: ``"opencv"`` (default: the matrix and range OpenCV would use) or ``"stream"`` (tags, else BT.709 from
            720 rows up, limited range).
        matrix, full_range: override the matrix (``"bt601"``, ``"bt709"``) and / or the range.
        rotate: ``"auto"`` (apply the container's rotation tag as OpenCV does) or ``"none"`` (frames as stored; a
            non-zero tag is warned about).

    Like :class:`~relvis_warp.io.video.VideoSource`, opening decodes up to frame ``start + 1``: a file NVDEC cannot
    decode raises :class:`NvdecUnsupported` here (``open_source`` then falls back to OpenCV), one that cannot be
    read at all :class:`~relvis_warp.errors.SourceError`, and ``shape`` is the decoded frame's. Without
    PyNvVideoCodec: :class:`NvdecUnavailable`. A CPU ``device``: ``ValueError``.

    Raises:
        NvdecUnsupported: a codec, bit depth or chroma format NVDEC (or this source) cannot decode, or no frame
            decoded.
        SourceError: a missing file, a directory, a file PyNvVideoCodec cannot open, ``start`` past the end.
        NvdecUnavailable: PyNvVideoCodec missing or unloadable.
        ValueError: a CPU device, an unknown ``order``/``chroma``/``color``/``rotate``/matrix, ``ring`` < 2, bad
            ``start``/``stop``/``step``.
        TypeError: ``full_range`` neither a bool nor None.
    Warns:
        RelvisWarning: a rotation tag left unapplied (``rotate="none"``); while iterating, as VideoSource.

    Examples:
        >>> from relvis_warp.io.nvdec import NvdecSource, available
        >>> from relvis_warp.io.video import FrameSource
        >>> issubclass(NvdecSource, FrameSource), isinstance(available(), bool)
        (True, True)
    """

    _kind = "nvdec"
    device_frames = True
    """Frames are ``wp.array`` s on :attr:`device` (the pipeline skips its host-to-device upload)."""
    _allow_cpu = False  # tests drive the source with a stand-in PyNvVideoCodec on the CPU (host "surfaces")

    # The pass logic (start/stop/step, container timestamps or index/fps, the timestamp repair, the early-end
    # warning, info and close) is VideoSource's, inherited: only the reader and the frames differ.

    def __init__(self, path, device="cuda:0", *, start: int = 0, stop: int | None = None, step: int = 1,
                 order: str = "bgr", ring: int = 8, chroma: str = "nearest", color: str = "opencv",
                 matrix: str | None = None, full_range: bool | None = None, rotate: str = "auto"):
        FrameSource.__init__(self)  # not VideoSource's: the reader and its checks are this class's own
        self._set_range(path, start, stop, step)
        if order not in ORDERS:
            raise ValueError(f"order: expected one of {ORDERS}, got {order!r}")
        if chroma not in CHROMA:
            raise ValueError(f"chroma: expected one of {CHROMA}, got {chroma!r}")
        if color not in COLOR_POLICIES:
            raise ValueError(f"color: expected one of {COLOR_POLICIES}, got {color!r}")
        if rotate not in ("auto", "none"):
            raise ValueError(f"rotate: expected 'auto' or 'none', got {rotate!r}")
        if isinstance(ring, (bool, np.bool_)) or not isinstance(ring, (int, np.integer)) or ring < 2:
            raise ValueError(f"ring: expected an integer >= 2 (frame buffers per pass), got {ring!r}")
        if matrix is not None:
            matrix = matrix_name(matrix)
        if full_range is not None and not isinstance(full_range, (bool, np.bool_)):
            raise TypeError(f"full_range: expected True, False or None, got {full_range!r}")
        self._order, self._ring, self._chroma, self._policy = order, int(ring), chroma, color
        self._matrix, self._full = matrix, (None if full_range is None else bool(full_range))
        self._rotate_policy = rotate
        if not os.path.exists(self._path):
            raise SourceError("no such file", path=self._path)
        if os.path.isdir(self._path):
            raise SourceError("is a directory, not a video", path=self._path)
        self._nvc = pynvvideocodec()
        dev = get_device(device)
        if not dev.is_cuda and not self._allow_cpu:
            raise ValueError(f"device: NVDEC decodes on a CUDA device, got {str(dev)!r} (on the CPU use "
                             "VideoSource / backend='opencv')")
        self._device = dev
        self._dec_stream = wp.Stream(dev) if dev.is_cuda else None
        self._color: tuple[str, bool, str] | None = None
        self._params: dict[tuple[int, int], Nv12Params] = {}
        self._probe = opencv_metadata(self._path)  # OpenCV opens the file; no frame is decoded
        self._rotation = self._rotation_to_apply()
        self._readers: list = []
        self._ts_mode: str | None = None
        self._pending = self._open()
        self._shape = tuple(self._pending.frame.shape)
        self._meta = self._pending.reader.meta()
        self._fps, self._frame_count = self._meta["fps"], self._meta["frame_count"]
        tag = self._probe.get("rotation") or 0
        if tag and not self._rotation:
            warn(f"{self._path}: the video has a {tag:g} degree rotation tag, which rotate='none' does not apply (the "
                 "opencv backend does); frames are as stored")

    # --- setup -------------------------------------------------------------------------------------------------
    def _new_reader(self) -> _NvdecReader:
        return _NvdecReader(self)


    def _rotation_to_apply(self) -> int:
        if self._rotate_policy == "none" or not self._probe.get("rotation_applied"):
            return 0
        deg = int(round(self._probe.get("rotation") or 0)) % 360
        return deg if deg in (90, 180, 270) else 0

    def _params_for(self, w: int, h: int) -> Nv12Params:
        p = self._params.get((w, h))
        if p is None:
            matrix, full, _ = self._color
            p = Nv12Params(w, h, matrix=matrix, full_range=full, order=self._order, chroma=self._chroma,
                           rotate=self._rotation, cw=max(1, w // 2))
            self._params[(w, h)] = p
        return p

    def _meta_dict(self, reader: _NvdecReader) -> dict:
        pr = self._probe
        fps = pr.get("fps")
        if fps is None:
            try:
                fps = float(reader.demux.FrameRate()) or None
            except Exception:
                fps = None
        matrix, full, why = self._color
        try:
            version = self._nvc.__version__
        except AttributeError:
            version = None
        return {
            "fps": fps,
            "frame_count": pr.get("frame_count"),
            "fourcc": pr.get("fourcc"),
            "codec": reader.codec_name().lower(),
            "duration_s": pr.get("duration_s"),
            "opencv_backend": pr.get("opencv_backend"),
            "metadata": "opencv" if pr else "pynvvideocodec",
            "rotation": pr.get("rotation", 0.0),
            "rotation_applied": bool(self._rotation),
            "decoder": f"PyNvVideoCodec {version} (NVDEC)",
            "device": str(self._device),
            "order": self._order,
            "ring": self._ring,
            "chroma": self._chroma,
            "color_matrix": matrix,
            "color_range": "full" if full else "limited",
            "color_source": why,
            "start_pts": reader._start_pts,
        }

    # --- FrameSource -------------------------------------------------------------------------------------------
    @property
    def device(self):
        """The CUDA device the frames live on."""
        return self._device

    @property
    def order(self) -> str:
        """The channel order of the yielded frames (``"bgr"`` or ``"rgb"``)."""
        return self._order

    @property
    def ring(self) -> int:
        """Frame buffers per pass: a yielded frame is valid until ``ring`` more frames have been pulled."""
        return self._ring

    @property
    def decoder_stream(self) -> wp.Stream | None:
        """The stream the decoder copies surfaces on (conversions run on the current stream after waiting for it)."""
        return self._dec_stream

