"""A synthetic road scene with exact ground truth: ``relvis demo``'s built-in input and the correspondence test bed.

A vehicle camera drives forward along a straight two-lane road past delineator posts while another vehicle
overtakes in the left lane (the paper's Fig. 19-21). Frames are ray-cast by one Warp launch each
(``relvis_warp.kernels.render``; on the CPU one launch per host thread, over interleaved rows); the IMU stream and
every truth value are derived analytically from the same trajectory, so tests can check estimates against them.

Coordinates and units (metres, seconds, radians; SI throughout):

* World: origin on the road surface below the camera's start, ``X`` right (across the road), ``Y`` down (gravity
  is ``g = (0, +9.80665, 0)`` m/s^2), ``Z`` forward along the road. The ground is ``Y = 0``; points above it have
  ``Y < 0``. The right lane's centre is ``X = 0`` (the camera's lane), the left lane's ``X = -3.5``; lane lines at
  ``X = +1.75`` (right edge, solid), ``-1.75`` (centre, dashed) and ``-5.25`` (left edge, solid).
* Camera = IMU body frame: OpenCV axes, ``x`` right, ``y`` down, ``z`` forward (the optical axis); the IMU sits at
  the camera centre. ``R`` rotates camera coordinates to world coordinates, ``X_w = R X_c + c``, with the camera
  centre ``c(t) = (0, -camera_height, speed t + acceleration t^2 / 2)``.
* Sway: ``R = R_y(yaw) R_x(pitch) R_z(roll)`` with ``angle(t) = amplitude sin(2 pi frequency t + phase)`` per
  angle (phases from the seed). Positive yaw turns the camera to the right (+X), positive pitch up (-Y), positive
  roll turns the camera's x axis towards the ground. With no sway ``R = I``.
* Pixels: ``(u, v)`` = (column, row), pixel centres at integers; ``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``
  (Eq. 49). A camera-frame point projects to ``(fx x / z + cx, fy y / z + cy)``; its depth is ``z``.
  For :func:`relvis_warp.camera.projection` (Eq. 51, ``M = K [R | T]``) use ``truth.R_cw`` and ``truth.T_cw``.
* Frames: ``(H, W, 3)`` uint8 BGR (OpenCV order). Frame ``i`` is at ``t = i / fps`` seconds, timestamp
  ``start_ns + round(i * 1e9 / fps)`` ns; the IMU shares that clock.
* IMU (:meth:`SyntheticScene.imu`): ``gyro`` is the body angular velocity (rad/s, ``[w]_x = R^T dR/dt``), ``accel``
  the specific force ``R^T (a - g)`` (m/s^2, gravity included: at constant velocity and no sway
  ``(0, -9.80665, 0)``, i.e. 9.80665 upward), ``mag`` ``R^T B`` with ``B = (0, 44, 20)`` uT in the world (the
  road heads magnetic north; inclination about 65.6 deg), in tesla.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import warp as wp

from .._arrays import get_device
from ..errors import InputError
from ..kernels import render as _r
from .imu import STANDARD_GRAVITY, ImuLog
from .video import FrameSource

__all__ = ["LABELS", "FrameTruth", "SyntheticScene", "SyntheticSource", "SyntheticTruth"]

LABELS = {"background": _r.LABEL_BACKGROUND, "ground": _r.LABEL_GROUND, "post": _r.LABEL_POST,
          "vehicle": _r.LABEL_VEHICLE}
"""Label image values (:meth:`SyntheticScene.render` with ``labels=``): what each pixel shows ("background" is the
sky, the clouds and the distant tree line, all at infinity)."""

GRAVITY = np.array([0.0, STANDARD_GRAVITY, 0.0])
"""Gravity in the world frame (m/s^2; Y is down)."""

MAGNETIC_FIELD = np.array([0.0, 44.0e-6, 20.0e-6])
"""The Earth's field in the world frame (tesla): 20 uT north (+Z), 44 uT down (+Y)."""

LANE_WIDTH = 3.5
POST_SIZE = (0.12, 1.0, 0.10)  # X, height, Z (metres)
REFLECTOR = (0.76, 0.89)  # reflector band, height above ground (metres)
MAX_THREADS = 4
NEAR = 1.0e-3  # points nearer than this (camera z, metres) have no projection
VIEW_RANGE = 300.0  # posts are placed this far beyond the camera's last position

# a box's 12 edges as corner index pairs (a < b), corner a = 4 ix + 2 iy + iz (x, y, z: 0 low, 1 high)
_EDGES = np.array([(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]).T

_PALETTE = [(0.62, 0.22, 0.10), (0.12, 0.12, 0.62), (0.70, 0.70, 0.72), (0.15, 0.40, 0.18), (0.10, 0.45, 0.75),
            (0.18, 0.18, 0.20)]  # BGR: blue, red, silver, green, orange, black


# the truth's fields, in the order of SyntheticTruth's positional arguments; per frame ones by how they are computed
_TRUTH_FIELDS = ("K", "t_ns", "t", "R", "position", "R_cw", "T_cw", "angles", "angle_rates", "velocity", "gyro",
                 "foe", "vanishing_point", "posts", "post_side", "post_index", "post_depth", "post_px",
                 "post_visible", "post_occluded", "vehicle_min", "vehicle_max", "vehicle_velocity", "vehicle_box",
                 "vehicle_box_raw", "vehicle_visible", "vehicle_rear")
_GROUPS = {
    "time": ("t_ns", "t"),
    "pose": ("R", "position", "R_cw", "T_cw", "angles", "angle_rates", "velocity", "gyro", "foe",
             "vanishing_point"),
    "vehicle": ("vehicle_min", "vehicle_max", "vehicle_box", "vehicle_box_raw", "vehicle_visible", "vehicle_rear"),
    "posts": ("post_depth", "post_px", "post_visible", "post_occluded"),
    "static": ("K", "posts", "post_side", "post_index", "vehicle_velocity"),
}
_GROUP_OF = {name: g for g, names in _GROUPS.items() for name in names}
_FRAME_FIELDS = tuple(n for n in _TRUTH_FIELDS if _GROUP_OF[n] != "static")
_IMU_BLOCK = 1 << 14  # IMU samples per block (:meth:`SyntheticScene.imu`)
_BLOCK_CELLS = 1 << 16  # frames x posts per block when a whole post table is computed (bounds the temporaries)


@dataclass(eq=False)
class FrameTruth:
    """One frame's ground truth (:meth:`SyntheticTruth.at`): the row ``i`` of each of :class:`SyntheticTruth`'s
    per-frame tables, e.g. ``R`` ``(3, 3)``, ``post_depth`` ``(P,)``, ``post_px`` ``(P, 2)``, ``vehicle_box``
    ``(4,)``, ``t_ns`` an ``np.int64``. Equal, bit for bit, to ``truth.<name>[i]``.

    Args:
        i: the frame index; every other argument: that frame's row of the :class:`SyntheticTruth` attribute of the
            same name (made by :meth:`SyntheticTruth.at`).

    Raises:
        Nothing beyond the dataclass constructor (the values are taken as given).

    Examples:
        >>> from relvis_warp.io.synthetic import SyntheticScene
        >>> ft = SyntheticScene(width=32, height=24, n_frames=3, device="cpu").truth.at(1)
        >>> ft.i, int(ft.t_ns), ft.R.shape
        (1, 33333333, (3, 3))
    """

    i: int
    t_ns: np.int64
    t: np.float64
    R: np.ndarray
    position: np.ndarray
    R_cw: np.ndarray
    T_cw: np.ndarray
    angles: np.ndarray
    angle_rates: np.ndarray
    velocity: np.ndarray
    gyro: np.ndarray
    foe: np.ndarray
    vanishing_point: np.ndarray
    post_depth: np.ndarray
    post_px: np.ndarray
    post_visible: np.ndarray
    post_occluded: np.ndarray
    vehicle_min: np.ndarray
    vehicle_max: np.ndarray
    vehicle_box: np.ndarray
    vehicle_box_raw: np.ndarray
    vehicle_visible: np.bool_
    vehicle_rear: np.ndarray

    @property
    def visible_posts(self) -> np.ndarray:
        """Indices of the posts in front of the camera and inside the image (occlusion aside)."""
        return np.flatnonzero(self.post_visible)


class _Table:
    """A truth attribute computed on first access, with the rest of its group, and then kept (a non-data
    descriptor: the computed array lands in the instance's ``__dict__``, so later reads are plain attribute reads)."""

    def __set_name__(self, owner, name):
        self.name = name

    def __get__(self, obj, owner=None):
        if obj is None:
            return self
        obj._materialize(_GROUP_OF[self.name])
        return obj.__dict__[self.name]


class SyntheticTruth:
    """The scene's ground truth, per frame (``n`` frames) and per post (``P`` posts), computed on demand. Units:
    metres, seconds, radians, pixels; frames as in the module docstring.

    Nothing is computed when the scene is made. :meth:`at` gives one frame's entries (``O(P)`` time and memory, any
    frame, nothing kept); reading an attribute computes its whole table (all ``n`` frames, in blocks) together
    with the others of its group (the timestamps; the pose; the vehicle; the post tables) and keeps them, so later
    reads are free. The post tables are ``(n, P)`` with ``P`` growing with the road's length, i.e. with ``n``:
    for long scenes use :meth:`at` rather than ``truth.post_depth[i]``. Either way the values are the same, bit for
    bit. ``SyntheticTruth(K=..., t_ns=..., ...)`` (every attribute below, by keyword or in this order) wraps
    given arrays instead (:meth:`at` then indexes them).

    Args:
        *args: the :class:`SyntheticScene` (the scene makes its own as ``scene.truth``), or the attributes' arrays
            in the order below.
        **arrays: the attributes' arrays by name.

    Raises:
        TypeError: too many, unknown, repeated or missing arrays.

    Attributes:
        K: ``(3, 3)`` intrinsics.
        t_ns: ``(n,)`` int64 frame timestamps; ``t``: ``(n,)`` seconds since the start.
        R: ``(n, 3, 3)`` camera -> world rotations; ``position``: ``(n, 3)`` camera centres in the world.
        R_cw, T_cw: ``(n, 3, 3)``, ``(n, 3)`` world -> camera, ``X_c = R_cw X_w + T_cw`` (Eq. 51's R and T).
        angles: ``(n, 3)`` yaw, pitch, roll (rad); ``angle_rates``: ``(n, 3)`` their time derivatives (rad/s).
        velocity: ``(n, 3)`` camera velocity in the world (m/s); ``gyro``: ``(n, 3)`` body angular velocity (rad/s).
        foe: ``(n, 2)`` the focus of expansion (u, v): the projection of the camera's velocity direction, where the
            image motion of static points radiates from, apart from the rotation's own flow (NaN at rest).
        vanishing_point: ``(n, 2)`` the road's vanishing point (the projection of +Z); equals ``foe`` without sway.
        posts: ``(P, 3)`` world position of each post's reflector centre (on its face towards -Z, i.e. towards the
            approaching camera); ``post_side``: ``(P,)`` -1 left, +1 right; ``post_index``: ``(P,)`` k along its row
            (posts at ``Z = post_start + k * post_spacing``).
        post_depth: ``(n, P)`` camera-frame z of each post (m); ``post_px``: ``(n, P, 2)`` projections (NaN where
            the depth is below 1 mm); ``post_visible``: ``(n, P)`` in front and inside the image (occlusion aside);
            ``post_occluded``: ``(n, P)`` the vehicle hides the reflector centre.
        vehicle_min, vehicle_max: ``(n, 3)`` the overtaking vehicle's axis-aligned box in the world.
        vehicle_velocity: ``(3,)`` its velocity in the world (m/s).
        vehicle_box: ``(n, 4)`` its projected bounding box ``(u0, v0, u1, v1)`` clipped to the image (pixel-centre
            coordinates, inclusive), NaN when not visible; ``vehicle_box_raw``: the same unclipped (NaN when entirely
            behind the camera); ``vehicle_visible``: ``(n,)``.
        vehicle_rear: ``(n, 3)`` the centre of its rear face in the world.

    Examples:
        >>> from relvis_warp.io.synthetic import SyntheticScene
        >>> truth = SyntheticScene(width=32, height=24, n_frames=3, device="cpu").truth
        >>> truth.t_ns.tolist(), truth.R.shape
        ([0, 33333333, 66666667], (3, 3, 3))
    """

    K = _Table()
    t_ns = _Table()
    t = _Table()
    R = _Table()
    position = _Table()
    R_cw = _Table()
    T_cw = _Table()
    angles = _Table()
    angle_rates = _Table()
    velocity = _Table()
    gyro = _Table()
    foe = _Table()
    vanishing_point = _Table()
    posts = _Table()
    post_side = _Table()
    post_index = _Table()
    post_depth = _Table()
    post_px = _Table()
    post_visible = _Table()
    post_occluded = _Table()
    vehicle_min = _Table()
    vehicle_max = _Table()
    vehicle_velocity = _Table()
    vehicle_box = _Table()
    vehicle_box_raw = _Table()
    vehicle_visible = _Table()
    vehicle_rear = _Table()

    def __init__(self, *args, **arrays):
        if len(args) == 1 and not arrays and isinstance(args[0], SyntheticScene):
            self._scene = args[0]
            return
        # the arrays themselves, as the dataclass this class once was took them
        if len(args) > len(_TRUTH_FIELDS):
            raise TypeError(f"SyntheticTruth: expected at most {len(_TRUTH_FIELDS)} positional arguments, "
                            f"got {len(args)}")
        given = dict(zip(_TRUTH_FIELDS, args, strict=False))
        for k, v in arrays.items():
            if k not in _TRUTH_FIELDS:
                raise TypeError(f"SyntheticTruth: unexpected argument {k!r}")
            if k in given:
                raise TypeError(f"SyntheticTruth: got multiple values for argument {k!r}")
            given[k] = v
        missing = [k for k in _TRUTH_FIELDS if k not in given]
        if missing:
            raise TypeError(f"SyntheticTruth: missing argument(s) {missing}")
        self._scene = None
        self.__dict__.update(given)

    @property
    def computed(self) -> tuple[str, ...]:
        """The attributes held in memory now (computed or given)."""
        return tuple(k for k in _TRUTH_FIELDS if k in self.__dict__)

    def at(self, i: int) -> FrameTruth:
        """Frame ``i``'s truth (each per-frame table's row ``i``), computed for that frame alone.

        Args:
            i: the frame index, 0 <= i < n_frames.
        Returns:
            A :class:`FrameTruth` (host-side NumPy values, equal bit for bit to the tables' rows).
        Raises:
            InputError: ``i`` is not an integer frame index in range (a scene's truth).
            IndexError: ``i`` out of range (given arrays).
        """
        if self._scene is None:
            return FrameTruth(i=int(i), **{k: self.__dict__[k][i] for k in _FRAME_FIELDS})
        i = self._scene._index(i)
        rows = self._scene._truth_rows(np.array([i]), ("time", "pose", "vehicle", "posts"))
        return FrameTruth(i=i, **{k: rows[k][0] for k in _FRAME_FIELDS})

    def _materialize(self, group: str) -> None:
        names = _GROUPS[group]
        if all(k in self.__dict__ for k in names):
            return
        s = self._scene
        if group == "static":
            posts, side, kk = s._post_positions()
            self.__dict__.update(K=s.K.copy(), posts=posts, post_side=side, post_index=kk,
                                 vehicle_velocity=np.array([0.0, 0.0, s.vehicle_speed]))
            return
        n = s.frame_count
        block = max(1, _BLOCK_CELLS // (2 * s._posts_per_side)) if group == "posts" else 4096
        out = {}
        for a in range(0, n, block):
            rows = s._truth_rows(np.arange(a, min(a + block, n)), (group,))
            for k in names:
                if k not in out:
                    out[k] = np.empty((n,) + rows[k].shape[1:], rows[k].dtype)
                out[k][a:a + len(rows[k])] = rows[k]
        self.__dict__.update(out)

    def __repr__(self) -> str:
        if self._scene is None:
            return f"SyntheticTruth(arrays: {len(self.t_ns)} frames, {len(self.posts)} posts)"
        s = self._scene
        return (f"SyntheticTruth({s.frame_count} frames, {2 * s._posts_per_side} posts, computed on demand; "
                f"held: {', '.join(self.computed) or 'nothing'})")


# ------------------------------------------------------------------------------------------------------------------
# argument checks


def _int(name: str, value, minimum: int) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise InputError(f"{name}: expected an integer, got {value!r}")
    if value < minimum:
        raise InputError(f"{name}: must be >= {minimum}, got {value}")
    return int(value)


def _float(name: str, value, *, positive: bool = False, nonnegative: bool = False) -> float:
    if isinstance(value, (bool, np.bool_)):
        raise InputError(f"{name}: expected a number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a number, got {value!r}") from None
    if not math.isfinite(v):
        raise InputError(f"{name}: must be finite, got {v}")
    if positive and v <= 0.0:
        raise InputError(f"{name}: must be > 0, got {v}")
    if nonnegative and v < 0.0:
        raise InputError(f"{name}: must be >= 0, got {v}")
    return v


def _triple(name: str, value, *, positive: bool = False, nonnegative: bool = False) -> np.ndarray:
    try:
        vals = list(value)
    except TypeError:
        raise InputError(f"{name}: expected 3 numbers, got {value!r}") from None
    if len(vals) != 3:
        raise InputError(f"{name}: expected 3 numbers, got {len(vals)}")
    return np.array([_float(name, v, positive=positive, nonnegative=nonnegative) for v in vals])


# ------------------------------------------------------------------------------------------------------------------
# rotations


def _rot_x(a):
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


def _rot_y(a):
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)


def _rot_z(a):
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def _mT(m):
    return np.swapaxes(m, -1, -2)


def _mv(m, v):
    return np.einsum("...ij,...j->...i", m, v)


def _segment_hits_box(a, b, lo, hi) -> np.ndarray:
    """Whether the open segments a -> b (..., 3) cross the axis-aligned boxes [lo, hi] (slab test, broadcast)."""
    d = b - a
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (lo - a) / d
        t2 = (hi - a) / d
    # a segment parallel to a slab is inside it for all s, or for none
    inside = (a >= lo) & (a <= hi)
    t_lo = np.where(d == 0, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2))
    t_hi = np.where(d == 0, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2))
    s0 = np.maximum(t_lo.max(-1), 0.0)
    s1 = np.minimum(t_hi.min(-1), 1.0 - 1e-9)
    return s0 <= s1


class SyntheticScene:
    """The procedural road scene: frames on a Warp device, an analytic IMU and exact truth.

    ``__init__`` validates the parameters and sets up the kernel's constants: ``O(1)``, nothing per frame or per
    post. The trajectory and the truth (NumPy, float64) are computed on demand: :meth:`render` computes its frame's
    pose and vehicle box (a few small host arrays) and launches the kernel (one launch on CUDA; on the CPU one per
    thread), with no host sync on CUDA, and into ``out=`` it allocates no device memory; :attr:`truth` computes a
    frame's entries (:meth:`SyntheticTruth.at`) or a whole table when asked. As a frame source it has ``width``,
    ``height``, ``channels``, ``frame_count``, ``fps`` and iterates ``(timestamp_ns, frame)``. Not thread-safe:
    render from one thread at a time.

    Args:
        width, height: image size in pixels (>= 1). On a 2-core CPU 640 x 360 renders in about 9 ms with 2 threads
            (16 ms with one), 1280 x 720 in about 40 ms (65 ms).
        n_frames: number of frames (>= 1); fps: frames per second (> 0).
        speed: the camera's forward speed at t = 0 in m/s (>= 0; 20 m/s = 72 km/h, about Fig. 19's 70 km/h);
            acceleration: its forward acceleration in m/s^2 (the IMU then reads it).
        seed: the texture, the sway phases and the vehicle's colour.
        device: where frames are rendered (default :func:`relvis_warp.default_device`).
        fx, fy, cx, cy: intrinsics in pixels (default fx = fy = 0.72 width, about 70 deg horizontal field of view;
            cx, cy the image centre, (width - 1) / 2, (height - 1) / 2).
        camera_height: the camera centre's height above the road (m).
        sway_amplitude: (yaw, pitch, roll) amplitudes in rad (0 for none); sway_frequency: their frequencies in Hz.
        vehicle_speed: the overtaking vehicle's speed in m/s (28 m/s = 100 km/h, Fig. 21); vehicle_start: how far
            its rear is ahead of the camera centre at t = 0 (m); vehicle_lane: its centre's X (m);
            vehicle_size: (width, height, length) in m.
        post_spacing: distance between posts along the road (m); post_start: Z of the first post (m).
        imu_rate: IMU samples per second (> 0); start_ns: the timestamp of frame 0 (int ns).
        noise: sensor noise, standard deviation in 8-bit levels (uniform, per pixel, channel and frame; 0 for none).
        device_frames: iterate ``wp.array`` frames instead of NumPy (the default of :meth:`source`).
        threads: CPU only: render each frame as this many row bands launched side by side from host threads (a
            Warp CPU launch runs on one thread; default: the number of cores, at most 4). The result does not
            depend on it. CUDA always renders a frame with one launch.

    Raises:
        InputError: a parameter of the wrong type or out of its range (the message names it).
        ValueError: an unknown ``device``.

    Examples:
        >>> from relvis_warp.io.synthetic import SyntheticScene
        >>> scene = SyntheticScene(width=32, height=24, n_frames=3, device="cpu")
        >>> frame = scene.render(0)
        >>> frame.shape, frame.numpy().dtype
        ((24, 32, 3), dtype('uint8'))
        >>> scene.timestamps_ns.tolist()
        [0, 33333333, 66666667]
        >>> scene.imu().sensors
        ('gyro', 'accel', 'mag')
    """

    channels = 3

    def __init__(self, width: int = 640, height: int = 360, n_frames: int = 120, fps: float = 30.0,
                 speed: float = 20.0, seed: int = 0, device=None, *, fx: float | None = None,
                 fy: float | None = None, cx: float | None = None, cy: float | None = None,
                 acceleration: float = 0.0, camera_height: float = 1.3,
                 sway_amplitude=(0.0087, 0.0070, 0.0044), sway_frequency=(0.35, 0.90, 0.60),
                 vehicle_speed: float = 28.0, vehicle_start: float = 4.0, vehicle_lane: float = -LANE_WIDTH,
                 vehicle_size=(1.8, 1.5, 4.5), post_spacing: float = 20.0, post_start: float = 10.0,
                 imu_rate: float = 200.0, start_ns: int = 0, noise: float = 0.0, device_frames: bool = False,
                 threads: int | None = None):
        self.width = _int("width", width, 1)
        self.height = _int("height", height, 1)
        self.frame_count = _int("n_frames", n_frames, 1)
        self.fps = _float("fps", fps, positive=True)
        self.speed = _float("speed", speed, nonnegative=True)
        self.seed = _int("seed", seed, 0)
        self.fx = _float("fx", 0.72 * self.width if fx is None else fx, positive=True)
        self.fy = _float("fy", self.fx if fy is None else fy, positive=True)
        self.cx = _float("cx", (self.width - 1) / 2.0 if cx is None else cx)
        self.cy = _float("cy", (self.height - 1) / 2.0 if cy is None else cy)
        self.acceleration = _float("acceleration", acceleration)
        self.camera_height = _float("camera_height", camera_height, positive=True)
        self.sway_amplitude = _triple("sway_amplitude", sway_amplitude, nonnegative=True)
        self.sway_frequency = _triple("sway_frequency", sway_frequency, nonnegative=True)
        self.vehicle_speed = _float("vehicle_speed", vehicle_speed)
        self.vehicle_start = _float("vehicle_start", vehicle_start)
        self.vehicle_lane = _float("vehicle_lane", vehicle_lane)
        self.vehicle_size = _triple("vehicle_size", vehicle_size, positive=True)
        self.post_spacing = _float("post_spacing", post_spacing, positive=True)
        self.post_start = _float("post_start", post_start)
        self.imu_rate = _float("imu_rate", imu_rate, positive=True)
        if isinstance(start_ns, (bool, np.bool_)) or not isinstance(start_ns, (int, np.integer)):
            raise InputError(f"start_ns: expected an integer number of nanoseconds, got {start_ns!r}")
        self.start_ns = int(start_ns)
        self.noise = _float("noise", noise, nonnegative=True)
        self.device_frames = bool(device_frames)
        self.device = get_device(device)
        threads = min(os.cpu_count() or 1, MAX_THREADS) if threads is None else _int("threads", threads, 1)
        self.threads = min(threads, self.height) if self.device.is_cpu else 1
        self.shape = (self.height, self.width, 3)

        rng = np.random.default_rng(self.seed)
        self.sway_phase = rng.uniform(0.0, 2.0 * np.pi, 3)
        self._vehicle_colour = _PALETTE[int(rng.integers(len(_PALETTE)))]
        self.K = np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

        self.duration = (self.frame_count - 1) / self.fps
        z_end = float(np.max(self.position(np.array([0.0, self.duration]))[:, 2]))
        self._posts_per_side = max(1, int(np.floor((z_end + VIEW_RANGE - self.post_start) / self.post_spacing)) + 1)
        # the truth is computed on demand (per frame for rendering): nothing here is per frame or per post
        self.truth = SyntheticTruth(self)
        self._kernels = _r.KERNELS[()]  # the renderer: Scene, View, render_rows
        self._scene = self._make_scene()
        self._view = self._kernels.View()
        self._no_labels = wp.empty(0, dtype=wp.uint8, device=self.device)
        self._pool = ThreadPoolExecutor(self.threads - 1, thread_name_prefix="relvis-render") \
            if self.threads > 1 else None
        self._loaded = False

    # --------------------------------------------------------------------------------------------------------------
    # trajectory (vectorised over t, seconds)

    def sway(self, t) -> tuple[np.ndarray, np.ndarray]:
        """The camera's sway at ``t``.

        Args:
            t: times in seconds since frame 0, any shape ``(...)``.
        Returns:
            ``(angles, rates)``: yaw, pitch, roll (rad) and their derivatives (rad/s), each ``(..., 3)`` float64.
        Raises:
            Nothing beyond NumPy's conversion of ``t`` to float64.
        """
        t = np.asarray(t, dtype=np.float64)[..., None]
        w = 2.0 * np.pi * self.sway_frequency
        arg = w * t + self.sway_phase
        return self.sway_amplitude * np.sin(arg), self.sway_amplitude * w * np.cos(arg)

    def rotation(self, t) -> np.ndarray:
        """Camera -> world rotations at ``t``: ``R_y(yaw) R_x(pitch) R_z(roll)``.

        Args:
            t: times in seconds since frame 0, any shape ``(...)``.
        Returns:
            ``(..., 3, 3)`` float64.
        Raises:
            Nothing beyond NumPy's conversion of ``t`` to float64.
        """
        a, _ = self.sway(t)
        return _rot_y(a[..., 0]) @ _rot_x(a[..., 1]) @ _rot_z(a[..., 2])

    def position(self, t) -> np.ndarray:
        """The camera centre in the world at ``t``.

        Args:
            t: times in seconds since frame 0, any shape ``(...)``.
        Returns:
            ``(..., 3)`` float64 metres.
        Raises:
            Nothing beyond NumPy's conversion of ``t`` to float64.
        """
        t = np.asarray(t, dtype=np.float64)
        z = self.speed * t + 0.5 * self.acceleration * t * t
        return np.stack([np.zeros_like(t), np.full_like(t, -self.camera_height), z], -1)

    def velocity(self, t) -> np.ndarray:
        """The camera's velocity in the world at ``t``.

        Args:
            t: times in seconds since frame 0, any shape ``(...)``.
        Returns:
            ``(..., 3)`` float64 m/s.
        Raises:
            Nothing beyond NumPy's conversion of ``t`` to float64.
        """
        t = np.asarray(t, dtype=np.float64)
        return np.stack([np.zeros_like(t), np.zeros_like(t), self.speed + self.acceleration * t], -1)

    def angular_velocity(self, t) -> np.ndarray:
        """Body angular velocity ``(..., 3)`` (rad/s, camera frame) at ``t`` s: ``[w]_x = R^T dR/dt``.

        With ``R = R_y R_x R_z``: ``w = yaw' (R_x R_z)^T e_y + pitch' R_z^T e_x + roll' e_z``.

        Args:
            t: times in seconds since frame 0, any shape ``(...)``.
        Returns:
            ``(..., 3)`` float64 rad/s in the camera frame.
        Raises:
            Nothing beyond NumPy's conversion of ``t`` to float64.
        """
        a, r = self.sway(t)
        rx, rz = _rot_x(a[..., 1]), _rot_z(a[..., 2])
        ey, ex = np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0])
        w = r[..., 0:1] * _mv(_mT(rx @ rz), ey) + r[..., 1:2] * _mv(_mT(rz), ex)
        w[..., 2] += r[..., 2]
        return w

    def specific_force(self, t) -> np.ndarray:
        """The accelerometer reading ``R^T (a - g)`` at ``t``.

        Args:
            t: times in seconds since frame 0, any shape ``(...)``.
        Returns:
            ``(..., 3)`` float64 m/s^2 in the camera frame (gravity included).
        Raises:
            Nothing beyond NumPy's conversion of ``t`` to float64.
        """
        t = np.asarray(t, dtype=np.float64)
        a = np.zeros(t.shape + (3,))
        a[..., 2] = self.acceleration
        return _mv(_mT(self.rotation(t)), a - GRAVITY)

    def vehicle_box_world(self, t) -> tuple[np.ndarray, np.ndarray]:
        """The overtaking vehicle's axis-aligned box in the world at ``t`` (it stands on the road; its rear is
        ``vehicle_start + vehicle_speed t`` metres ahead of the camera's start).

        Args:
            t: times in seconds since frame 0, any shape ``(...)``.
        Returns:
            ``(min, max)``, each ``(..., 3)`` float64 metres.
        Raises:
            Nothing beyond NumPy's conversion of ``t`` to float64.
        """
        t = np.asarray(t, dtype=np.float64)
        w, h, ln = self.vehicle_size
        rear = self.vehicle_start + self.vehicle_speed * t
        lo = np.stack([np.full_like(t, self.vehicle_lane - w / 2), np.full_like(t, -h), rear], -1)
        hi = np.stack([np.full_like(t, self.vehicle_lane + w / 2), np.zeros_like(t), rear + ln], -1)
        return lo, hi

    def vehicle_parts_world(self, t) -> list[tuple[np.ndarray, np.ndarray]]:
        """The vehicle's two boxes at ``t``: the body, the lower part of :meth:`vehicle_box_world`, and the cabin, a
        shorter, narrower box on it.

        Args:
            t: times in seconds since frame 0, any shape ``(...)``.
        Returns:
            ``[(min, max) of the body, (min, max) of the cabin]``, each ``(..., 3)`` float64 metres.
        Raises:
            Nothing beyond NumPy's conversion of ``t`` to float64.
        """
        lo, hi = self.vehicle_box_world(t)
        w, h, ln = self.vehicle_size
        body_lo = lo.copy()
        body_lo[..., 1] = -_r.BODY * h
        c_lo, c_hi = lo.copy(), hi.copy()
        c_lo[..., 0] += _r.CABIN_INSET
        c_hi[..., 0] -= _r.CABIN_INSET
        c_hi[..., 1] = -_r.BODY * h
        c_lo[..., 2] = lo[..., 2] + _r.CABIN_REAR * ln
        c_hi[..., 2] = lo[..., 2] + _r.CABIN_FRONT * ln
        return [(body_lo, hi), (c_lo, c_hi)]

    def frame_time(self, i) -> np.ndarray:
        """The time of frame(s) ``i``.

        Args:
            i: frame index or indices, any shape.
        Returns:
            Seconds since frame 0, float64 of ``i``'s shape.
        Raises:
            Nothing beyond NumPy's conversion of ``i`` to float64.
        """
        return np.asarray(i, dtype=np.float64) / self.fps

    @property
    def timestamps_ns(self) -> np.ndarray:
        """``(n_frames,)`` int64 frame timestamps (``truth.t_ns``)."""
        return self.truth.t_ns

    def __len__(self) -> int:
        return self.frame_count

    # --------------------------------------------------------------------------------------------------------------
    # truth

    def _post_positions(self):
        n = self._posts_per_side
        k = np.arange(n)
        z = self.post_start + k * self.post_spacing - POST_SIZE[2] / 2
        y = -0.5 * (REFLECTOR[0] + REFLECTOR[1])
        left = np.stack([np.full(n, self._post_x(-1)), np.full(n, y), z], -1)
        right = np.stack([np.full(n, self._post_x(+1)), np.full(n, y), z], -1)
        return np.concatenate([left, right]), np.repeat([-1, 1], n), np.concatenate([k, k])

    @staticmethod
    def _post_x(side: int) -> float:
        return 2.75 if side > 0 else -6.25

    def project(self, points, i) -> tuple[np.ndarray, np.ndarray]:
        """World points as frame ``i`` sees them (the truth's projection; a host-side NumPy computation).

        Args:
            points: ``(..., 3)`` world points in metres.
            i: the frame index.
        Returns:
            ``(pixels, depth)``: ``(..., 2)`` float64 pixel coordinates (NaN at depth < 1 mm) and ``(...)`` camera z
            in metres.
        Raises:
            InputError: ``i`` is not an integer frame index in range.
        """
        i = self._index(i)
        rows = self._truth_rows(np.array([i]), ())
        pc = _mv(rows["R_cw"][0], np.asarray(points, dtype=np.float64)) + rows["T_cw"][0]
        return self._pixels(pc), pc[..., 2]

    def _pixels(self, pc):
        z = pc[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = np.stack([self.fx * pc[..., 0] / z + self.cx, self.fy * pc[..., 1] / z + self.cy], -1)
        uv[z < NEAR] = np.nan
        return uv

    def _timestamps(self, idx: np.ndarray) -> np.ndarray:
        return self.start_ns + np.round(idx * (1e9 / self.fps)).astype(np.int64)

    def _truth_rows(self, idx: np.ndarray, groups) -> dict:
        """The truth of frames ``idx`` (a 1-D int array), as arrays with a leading ``len(idx)`` axis: ``t`` and,
        unless ``groups`` is ``("time",)``, the camera pose (``R``, ``position``, ``R_cw``, ``T_cw``); with ``"time"``
        in ``groups`` the timestamps, with ``"pose"`` the rest of the pose group, with ``"vehicle"`` the vehicle's
        boxes (and its ``parts``), with ``"posts"`` the post tables. Every value is computed frame by frame
        (elementwise, or per frame's row), so a frame's values do not depend on which other frames are in ``idx``:
        :meth:`SyntheticTruth.at`, the whole tables and :meth:`render` agree bit for bit."""
        n = len(idx)
        t = self.frame_time(idx)
        rows = {"t": t}
        if "time" in groups:
            rows["t_ns"] = self._timestamps(idx)
            if len(groups) == 1:
                return rows
        R = self.rotation(t)
        c = self.position(t)
        R_cw = _mT(R)
        T_cw = -_mv(R_cw, c)
        rows.update(R=R, position=c, R_cw=R_cw, T_cw=T_cw)
        if "pose" in groups:
            angles, rates = self.sway(t)
            vel = self.velocity(t)

            def direction_px(dw):
                dc = _mv(R_cw, dw)
                with np.errstate(divide="ignore", invalid="ignore"):
                    uv = np.stack([self.fx * dc[:, 0] / dc[:, 2] + self.cx, self.fy * dc[:, 1] / dc[:, 2] + self.cy],
                                  -1)
                uv[~(dc[:, 2] > 0)] = np.nan
                return uv

            rows.update(angles=angles, angle_rates=rates, velocity=vel, gyro=self.angular_velocity(t),
                        foe=direction_px(vel), vanishing_point=direction_px(np.broadcast_to([0.0, 0.0, 1.0], (n, 3))))
        if "vehicle" in groups or "posts" in groups:
            rows["parts"] = parts = self.vehicle_parts_world(t)
        if "vehicle" in groups:
            vmin, vmax = self.vehicle_box_world(t)
            raw = self._vehicle_raw_boxes(R_cw, T_cw, parts)
            box = raw.copy()
            box[:, [0, 2]] = np.clip(raw[:, [0, 2]], 0.0, self.width - 1.0)
            box[:, [1, 3]] = np.clip(raw[:, [1, 3]], 0.0, self.height - 1.0)
            visible = np.isfinite(raw[:, 0]) & (raw[:, 2] >= -0.5) & (raw[:, 0] <= self.width - 0.5) \
                & (raw[:, 3] >= -0.5) & (raw[:, 1] <= self.height - 0.5)
            box[~visible] = np.nan
            rear = np.stack([(vmin[:, 0] + vmax[:, 0]) / 2, (vmin[:, 1] + vmax[:, 1]) / 2, vmin[:, 2]], -1)
            rows.update(vehicle_min=vmin, vehicle_max=vmax, vehicle_box=box, vehicle_box_raw=raw,
                        vehicle_visible=visible, vehicle_rear=rear)
        if "posts" in groups:
            posts, _, _ = self._post_positions()
            pc = np.einsum("nij,pj->npi", R_cw, posts) + T_cw[:, None, :]
            depth = pc[..., 2]
            ppx = self._pixels(pc)
            inside = (ppx[..., 0] > -0.5) & (ppx[..., 0] < self.width - 0.5) & (ppx[..., 1] > -0.5) \
                & (ppx[..., 1] < self.height - 0.5)
            vis = (depth >= NEAR) & inside
            occluded = np.zeros_like(vis)
            for lo, hi in parts:
                occluded |= _segment_hits_box(c[:, None, :], posts[None, :, :], lo[:, None, :], hi[:, None, :])
            rows.update(post_depth=depth, post_px=ppx, post_visible=vis, post_occluded=occluded)
        return rows

    def _vehicle_raw_boxes(self, R_cw, T_cw, parts) -> np.ndarray:
        """``(m, 4)`` unclipped image boxes of the vehicle (NaN when entirely behind the camera), per frame."""
        raw = np.full((len(R_cw), 4), np.nan)
        for f in range(len(R_cw)):
            bb = np.array([self._box_bbox(R_cw[f], T_cw[f], lo[f], hi[f]) for lo, hi in parts])
            if np.isfinite(bb).any():
                raw[f] = [np.nanmin(bb[:, 0]), np.nanmin(bb[:, 1]), np.nanmax(bb[:, 2]), np.nanmax(bb[:, 3])]
        return raw

    def _box_bbox(self, R_cw, T_cw, lo, hi) -> np.ndarray:
        """Image bounding box of a world box: its corners in front of the camera plus the points where its edges
        cross the near plane (the projection of a convex body clipped at the near plane is their convex hull)."""
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        pc = corners @ R_cw.T + T_cw
        z = pc[:, 2] - NEAR
        za, zb = z[_EDGES[0]], z[_EDGES[1]]
        cross = za * zb < 0  # the edges that cross the near plane
        s = (za[cross] / (za[cross] - zb[cross]))[:, None]
        pa, pb = pc[_EDGES[0][cross]], pc[_EDGES[1][cross]]
        pts = np.concatenate([pc[pc[:, 2] >= NEAR], pa + s * (pb - pa)])
        if not len(pts):
            return np.full(4, np.nan)
        uv = self._pixels(pts)
        return np.array([uv[:, 0].min(), uv[:, 1].min(), uv[:, 0].max(), uv[:, 1].max()])

    # --------------------------------------------------------------------------------------------------------------
    # IMU

    def imu(self, rate: float | None = None) -> ImuLog:
        """The IMU stream at ``rate`` Hz (default ``imu_rate``) on the frames' clock, from frame 0's time to the first
        sample at or after the last frame's (so every frame time lies inside the log).

        Args:
            rate: samples per second (> 0); None: the scene's ``imu_rate``.
        Returns:
            An :class:`~relvis_warp.io.imu.ImuLog`: ``t_ns`` int64, ``gyro`` (rad/s), ``accel`` (m/s^2, gravity
            included), ``mag`` (tesla), all ``(N, 3)`` float64 in the camera/IMU frame, exact (no noise).
        Raises:
            InputError: a rate that is not a positive finite number.
        """
        rate = self.imu_rate if rate is None else _float("rate", rate, positive=True)
        m = int(np.ceil(self.duration * rate - 1e-9)) + 1  # the last sample at or after the last frame
        t_ns = np.empty(m, np.int64)
        gyro, accel, mag = np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 3))
        # in blocks of samples: the temporaries stay small however long the log (every value is per sample)
        for a in range(0, m, _IMU_BLOCK):
            b = min(a + _IMU_BLOCK, m)
            k = np.arange(a, b)
            t = k / rate
            t_ns[a:b] = self.start_ns + np.round(k * (1e9 / rate)).astype(np.int64)
            gyro[a:b] = self.angular_velocity(t)
            accel[a:b] = self.specific_force(t)
            mag[a:b] = _mv(_mT(self.rotation(t)), MAGNETIC_FIELD)
        prov = {"format": "synthetic", "source": "relvis_warp.io.synthetic.SyntheticScene",
                "rate_hz": rate, "seed": self.seed, "frame": "camera (x right, y down, z forward)",
                "units": {"t": "ns", "gyro": "rad/s", "accel": "m/s^2", "mag": "T"}}
        return ImuLog(t_ns=t_ns, gyro=gyro, accel=accel, mag=mag, provenance=prov)

    # --------------------------------------------------------------------------------------------------------------
    # rendering

    def _make_scene(self):
        s = self._kernels.Scene()
        s.width, s.height = self.width, self.height
        s.fx, s.fy, s.cx, s.cy = self.fx, self.fy, self.cx, self.cy
        s.seed = self.seed & 0x7FFFFFFF
        half = LANE_WIDTH / 2
        s.edge_right, s.centre, s.edge_left = half, -half, -3 * half
        s.road_right, s.road_left = half + 0.5, -3 * half - 0.5
        s.shoulder = 0.6
        s.line_width = 0.15
        s.dash_length, s.dash_period = 3.0, 9.0
        s.post_x_left, s.post_x_right = self._post_x(-1), self._post_x(+1)
        s.post_z0, s.post_dz, s.post_n = self.post_start, self.post_spacing, self._posts_per_side
        s.post_half_x, s.post_height, s.post_half_z = POST_SIZE[0] / 2, POST_SIZE[1], POST_SIZE[2] / 2
        s.band_low, s.band_high = 0.70, 0.95
        s.refl_low, s.refl_high = REFLECTOR
        s.refl_half = 0.035
        s.vehicle_colour = wp.vec3(*self._vehicle_colour)
        sun = np.array([0.45, -0.75, -0.50])
        s.sun = wp.vec3(*(sun / np.linalg.norm(sun)))
        s.ambient, s.diffuse = 0.42, 0.68
        s.haze = wp.vec3(0.90, 0.84, 0.78)
        s.fog = 1.0 / 900.0
        s.noise = self.noise
        return s

    def _index(self, i) -> int:
        if isinstance(i, (bool, np.bool_)) or not isinstance(i, (int, np.integer)):
            raise InputError(f"i: expected an integer frame index, got {i!r}")
        if not 0 <= i < self.frame_count:
            raise InputError(f"i: frame index {i} out of range [0, {self.frame_count})")
        return int(i)

    def _check_out(self, name: str, out, shape) -> wp.array:
        if not isinstance(out, wp.array):
            raise TypeError(f"{name}: expected a wp.array, got {type(out).__name__}")
        if out.dtype != wp.uint8 or tuple(out.shape) != shape:
            raise InputError(f"{name}: expected a {shape} uint8 wp.array, got {tuple(out.shape)} "
                             f"{wp.types.type_repr(out.dtype)}")
        if out.device != self.device:
            raise InputError(f"{name}: is on {out.device}, the scene renders on {self.device}")
        if not out.is_contiguous:
            raise InputError(f"{name}: must be contiguous")
        return out

    def empty_frame(self) -> wp.array:
        """A frame buffer for ``render(i, out=...)``.

        Returns:
            A new ``(H, W, 3)`` uint8 ``wp.array`` on the scene's device (uninitialised).
        Raises:
            Nothing beyond Warp's allocation.
        """
        return wp.empty(self.shape, dtype=wp.uint8, device=self.device)

    def render(self, i: int, out: wp.array | None = None, labels: wp.array | None = None) -> wp.array:
        """Frame ``i`` as a ``(H, W, 3)`` uint8 BGR ``wp.array`` on the scene's device (no host copy, no sync).

        Args:
            i: frame index, 0 <= i < n_frames.
            out: a contiguous ``(H, W, 3)`` uint8 ``wp.array`` on the scene's device to render into (then nothing is
                allocated); default: a new one.
            labels: optionally a ``(H, W)`` uint8 ``wp.array`` that receives what each pixel shows
                (:data:`LABELS`: 0 background (sky, clouds, distant trees), 1 ground, 2 post, 3 vehicle).
        Returns:
            ``out`` (or the new array).
        Raises:
            InputError: ``i`` not an integer frame index in range; ``out`` / ``labels`` of the wrong shape or dtype,
                on another device, or not contiguous.
            TypeError: ``out`` / ``labels`` not a ``wp.array``.
        """
        i = self._index(i)
        out = self.empty_frame() if out is None else self._check_out("out", out, self.shape)
        lab = self._no_labels if labels is None else self._check_out("labels", labels, self.shape[:2])
        # this frame's pose and vehicle, computed for it alone (the same values as the truth's tables)
        tr = self._truth_rows(np.array([i]), ("vehicle",))
        raw = tr["vehicle_box_raw"][0]
        cabin = tr["parts"][1]
        vw = self._view
        vw.R = wp.mat33(*tr["R"][0].ravel().tolist())
        vw.o = wp.vec3(*tr["position"][0].tolist())
        vw.vmin = wp.vec3(*tr["vehicle_min"][0].tolist())
        vw.vmax = wp.vec3(*tr["vehicle_max"][0].tolist())
        vw.cmin = wp.vec3(*cabin[0][0].tolist())
        vw.cmax = wp.vec3(*cabin[1][0].tolist())
        # the pixels that may show the vehicle: its exact image box plus a margin (none when behind)
        vw.vbox = wp.vec4(*(raw + [-2.0, -2.0, 2.0, 2.0]).tolist()) if np.isfinite(raw).all() \
            else wp.vec4(1.0, 1.0, -1.0, -1.0)
        vw.frame = i
        args = [self._scene, vw, out.reshape((out.size,)), lab.reshape((lab.size,)), int(labels is not None)]
        if not self._loaded:
            # the first launch compiles or loads the kernel module: do that once, on this thread
            wp.load_module(_r, device=self.device)
            self._loaded = True
        if self._pool is not None:
            # interleaved rows side by side: a Warp CPU launch runs on one thread and releases the GIL while it runs
            futures = [self._pool.submit(self._launch_rows, args, j) for j in range(1, self.threads)]
            self._launch_rows(args, 0)
            for f in futures:
                f.result()
        elif self.device.is_cpu:
            self._launch_rows(args, 0)
        else:
            n = self.width * self.height
            wp.launch(self._kernels.render_rows, dim=n, inputs=[*args, 0, 1, n, 1], device=self.device)
        return out

    def _launch_rows(self, args, j: int) -> None:
        """CPU: rows j, j + threads, ... of the frame, a row per Warp thread."""
        w, h, k = self.width, self.height, self.threads
        wp.launch(self._kernels.render_rows, dim=(h - j + k - 1) // k, inputs=[*args, j * w, k * w, h * w, w],
                  device=self.device)

    def label_image(self, i: int) -> np.ndarray:
        """What each pixel of frame ``i`` shows (:data:`LABELS`).

        Args:
            i: the frame index.
        Returns:
            ``(H, W)`` uint8 NumPy label image (a host copy: ground truth, not a kernel result in the caller's kind).
        Raises:
            InputError: ``i`` is not an integer frame index in range.
        """
        lab = wp.empty(self.shape[:2], dtype=wp.uint8, device=self.device)
        self.render(i, labels=lab)
        return np.array(lab.numpy(), copy=True)

    def frame(self, i: int) -> np.ndarray:
        """Frame ``i`` on the host (:meth:`render` gives the device array).

        Args:
            i: the frame index.
        Returns:
            ``(H, W, 3)`` uint8 BGR NumPy array (a host copy).
        Raises:
            InputError: ``i`` is not an integer frame index in range.
        """
        return np.array(self.render(i).numpy(), copy=True)

    # --------------------------------------------------------------------------------------------------------------
    # the frame-source protocol

    def source(self, device_frames: bool | None = None, *, reuse: bool = False) -> SyntheticSource:
        """The frames as a frame source: an iterable of ``(timestamp_ns, frame)`` in order, with the scene's
        ``width``, ``height``, ``channels``, ``frame_count``, ``fps``, ``timestamps_ns`` and :meth:`info`.

        Args:
            device_frames: yield ``(H, W, 3)`` uint8 ``wp.array``s on the scene's device (default: the scene's
                ``device_frames``); else NumPy arrays (each its own copy).
            reuse: with device frames, render every frame into one buffer (nothing is allocated per frame; a
                frame is valid only until the next one is asked for, so not for consumers that queue frames).
                Default: a new array per frame.
        Returns:
            A :class:`SyntheticSource` (a :class:`~relvis_warp.io.video.FrameSource`).
        Raises:
            Nothing beyond the source's constructor.
        """
        dev = self.device_frames if device_frames is None else bool(device_frames)
        return SyntheticSource(self, dev, bool(reuse))

    def _frames(self, device_frames: bool, reuse: bool) -> Iterator[tuple[int, object]]:
        buf = self.empty_frame() if reuse or not device_frames else None
        for i in range(self.frame_count):
            t = int(self._timestamps(np.array([i]))[0])
            if device_frames:
                yield t, self.render(i, out=buf)
            else:
                self.render(i, out=buf)
                yield t, np.array(buf.numpy(), copy=True)

    def info(self) -> dict:
        """What the scene is, for run summaries.

        Returns:
            A JSON-friendly dict: ``kind`` (``"synthetic"``), ``path`` (None), size, ``frame_count``, ``fps``,
            ``seed``, speeds, ``device`` and ``intrinsics``.
        Raises:
            Nothing beyond building the dict.
        """
        return {"kind": "synthetic", "path": None, "width": self.width, "height": self.height,
                "channels": self.channels, "frame_count": self.frame_count, "fps": self.fps, "seed": self.seed,
                "speed_m_s": self.speed, "vehicle_speed_m_s": self.vehicle_speed, "device": str(self.device),
                "intrinsics": {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy}}

    def __iter__(self):
        return iter(self.source())

    def close(self) -> None:
        """Stop the CPU render threads; rendering afterwards runs on the calling thread.

        Returns:
            None.
        Raises:
            Nothing beyond the thread pool's shutdown.
        """
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
            self.threads = 1

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __repr__(self) -> str:
        return (f"SyntheticScene({self.width}x{self.height}, {self.frame_count} frames at {self.fps:g} fps, "
                f"{self.speed:g} m/s, seed={self.seed}, device={self.device})")


class SyntheticSource(FrameSource):
    """A :class:`SyntheticScene`'s frames as a :class:`~relvis_warp.io.video.FrameSource`
    (:meth:`SyntheticScene.source`): each pass renders the scene's frames from the first, ``(timestamp_ns, frame)``
    with ``frame`` a ``(H, W, 3)`` uint8 BGR ``wp.array`` on the scene's device (``device_frames``) or a NumPy copy.

    Args:
        scene: the scene.
        device_frames: yield ``wp.array`` frames on the scene's device, else NumPy arrays (each its own copy).
        reuse: with device frames, render every frame into one buffer (a frame is valid until the next is asked
            for: :attr:`ring` is 1).

    Raises:
        TypeError: ``scene`` is not a :class:`SyntheticScene`.

    Examples:
        >>> from relvis_warp.io.synthetic import SyntheticScene, SyntheticSource
        >>> src = SyntheticSource(SyntheticScene(width=32, height=24, n_frames=2, device="cpu"))
        >>> [(t, frame.shape) for t, frame in src]
        [(0, (24, 32, 3)), (33333333, (24, 32, 3))]
    """

    _kind = "synthetic"

    def __init__(self, scene: SyntheticScene, device_frames: bool = False, reuse: bool = False):
        if not isinstance(scene, SyntheticScene):
            raise TypeError(f"scene: expected a SyntheticScene, got {type(scene).__name__}")
        super().__init__()
        self.scene = scene
        self.device_frames = bool(device_frames)
        self.reuse = bool(reuse)
        self._shape = scene.shape
        self._fps = scene.fps
        self._frame_count = scene.frame_count
        self._stamps = scene.timestamps_ns  # the truth's time table: 8 bytes a frame

    @property
    def device(self):
        """The Warp device the scene renders on."""
        return self.scene.device

    @property
    def timestamps_ns(self) -> np.ndarray:
        """``(n_frames,)`` int64 frame timestamps (the scene's, known before rendering)."""
        return self._stamps

    @property
    def ring(self) -> int | None:
        """1 where every device frame is rendered into one buffer (``reuse``), else None."""
        return 1 if self.reuse and self.device_frames else None

    def _generate(self) -> Iterator[tuple[int, int, object]]:
        for i, (t, frame) in enumerate(self.scene._frames(self.device_frames, self.reuse)):
            if self._closed:
                return
            yield i, t, frame

    def __len__(self) -> int:
        return self.scene.frame_count

    def info(self) -> dict:
        """What the scene is (:meth:`SyntheticScene.info`).

        Returns:
            The scene's JSON-friendly dict (kind ``"synthetic"``, size, rate, seed, speeds, device, intrinsics).
        Raises:
            Nothing beyond the scene's.
        """
        return self.scene.info()

    def close(self) -> None:
        """Close the source and stop the scene's CPU render threads (:meth:`SyntheticScene.close`).

        Returns:
            None.
        Raises:
            Nothing beyond what stopping the threads raises.
        """
        super().close()
        self.scene.close()
