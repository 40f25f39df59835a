"""Inputs: IMU logs (:mod:`.imu`), their time alignment to frames (:mod:`.sync`), frame sources (:mod:`.video`,
:mod:`.nvdec`, :mod:`.synthetic`; :func:`open_source` in :mod:`.opener` picks one), and the CSV reader they share
(:mod:`.table`).

IMU data are SI after loading (rad/s, m/s^2, tesla) with int64 nanosecond timestamps. Every frame source is a
:class:`FrameSource`. Bad input raises :class:`relvis_warp.errors.InputError` (media that cannot be opened or
decoded: its subclass :class:`relvis_warp.errors.SourceError`); documented repairs warn with
:class:`relvis_warp.errors.RelvisWarning`.
"""

from .imu import (
    AXES,
    FORMATS,
    SENSORS,
    STANDARD_GRAVITY,
    ImuLog,
    detect_imu_format,
    read_asl_imu,
    read_csv_imu,
    read_imu,
    read_phone_imu,
    read_xio_imu,
)
from .nvdec import NvdecSource
from .opener import open_source
from .sync import FRAME_REFERENCES, Alignment, StreamAligner, align, frame_timestamps_from_csv
from .synthetic import LABELS, SyntheticScene, SyntheticSource, SyntheticTruth
from .table import Table, read_table
from .video import (
    BACKENDS as VIDEO_BACKENDS,
)
from .video import (
    FrameSource,
    ImageSequence,
    MemorySource,
    RetimedSource,
    VideoSource,
    with_frame_timestamps,
)

__all__ = [
    # imu
    "AXES",
    "FORMATS",
    "SENSORS",
    "STANDARD_GRAVITY",
    "ImuLog",
    "detect_imu_format",
    "read_asl_imu",
    "read_csv_imu",
    "read_imu",
    "read_phone_imu",
    "read_xio_imu",
    # sync
    "FRAME_REFERENCES",
    "Alignment",
    "StreamAligner",
    "align",
    "frame_timestamps_from_csv",
    # synthetic
    "LABELS",
    "SyntheticScene",
    "SyntheticSource",
    "SyntheticTruth",
    # table
    "Table",
    "read_table",
    # video, nvdec, opener
    "NvdecSource",
    "VIDEO_BACKENDS",
    "FrameSource",
    "ImageSequence",
    "MemorySource",
    "RetimedSource",
    "VideoSource",
    "open_source",
    "with_frame_timestamps",
]
