"""Every reader fed damaged copies of real and generated files: cut short and bit-flipped (Hypothesis, derandomized).

A reader may return a clean (possibly partial) result or raise a RelvisError (InputError / SourceError) with a
one-line message; any other exception, a hang or a crash of the process is a failure, reported with the
falsifying cut and bit positions. The text readers run in this process under a SIGALRM time limit; the video
cases (OpenCV and PyAV, i.e. FFmpeg) run in a child process under subprocess.run's timeout, so a hang or a
segfault fails the example instead of the test run. RelvisWarnings (documented repairs) are expected here.

The real files are read from ../shared/data (tests/conftest.py's DATA); tests that need them skip when absent.
"""

import contextlib
import faulthandler
import json
import os
import signal
import subprocess
import sys
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import DATA
from hypothesis import given, note, settings
from hypothesis import strategies as st

from relvis_warp.errors import RelvisError, RelvisWarning
from relvis_warp.io import ImageSequence, ImuLog, detect_imu_format, frame_timestamps_from_csv, read_imu
from relvis_warp.io import table as T

WALK = os.path.join(DATA, "phone-walk")
XIO = os.path.join(DATA, "xio-fusion", "sensor_data.csv")
ROOT = str(Path(__file__).resolve().parent.parent)


def needs(path):
    return pytest.mark.skipif(not os.path.exists(path), reason=f"{os.path.relpath(path, ROOT)} is absent")


def fuzz(n):
    """n examples, the same ones on every run (CI is deterministic), no example database written to the tree."""
    return settings(max_examples=n, deadline=None, derandomize=True, database=None)


SPAN = 2**32
"""Cut and bit positions are drawn in [0, SPAN) and scaled to the file, so they spread over all of it (Hypothesis
favours small integers; scaled, its favourite values 0 and SPAN - 1 are the file's two ends)."""
CUT = st.none() | st.integers(0, SPAN - 1)
FLIPS = st.lists(st.integers(0, SPAN - 1), max_size=8)


def damage(data: bytes, cut, flips, region: int | None = None) -> bytes:
    """``data`` with the bits at ``flips`` flipped, then cut at ``cut`` (both scaled from [0, SPAN) to the first
    ``region`` bytes, default: all of them)."""
    region = min(region or len(data), len(data))
    bits = [f * 8 * region // SPAN for f in flips]
    b = bytearray(data)
    for bit in bits:
        b[bit // 8] ^= 1 << (bit % 8)
    if cut is not None:
        del b[cut * (region + 1) // SPAN:]
    note(f"damage: bit flips at {bits}, cut {'none' if cut is None else cut * (region + 1) // SPAN} of "
         f"{len(data)} bytes")
    return bytes(b)


class Hang(BaseException):
    """A reader ran past its time limit (a BaseException, so no reader's `except Exception` hides it)."""


@contextlib.contextmanager
def time_limit(seconds: float, what: str):
    """Fail a case that runs past ``seconds``. SIGALRM interrupts Python code only; a hang inside one C call (such
    as int() of a huge Decimal) is ended by faulthandler at 3x the limit: the run stops, with every thread's stack."""
    def expire(signum, frame):
        raise Hang(f"{what} took more than {seconds} s")

    old = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    faulthandler.dump_traceback_later(3 * seconds, exit=True)
    try:
        yield
    finally:
        faulthandler.cancel_dump_traceback_later()
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def outcome(call, what: str, seconds: float = 10):
    """``call()``'s result, or the RelvisError it raised; anything else propagates and fails the example."""
    with warnings.catch_warnings(), time_limit(seconds, what):
        warnings.simplefilter("ignore", RelvisWarning)
        try:
            return call()
        except RelvisError as e:
            assert "\n" not in str(e), repr(e)
            return e


def same(a, b) -> bool:
    """Two outcomes are the same: equal errors (type and message), logs, arrays, tuples or values."""
    if isinstance(a, RelvisError) or isinstance(b, RelvisError):
        return type(a) is type(b) and str(a) == str(b)
    if isinstance(a, ImuLog):
        return isinstance(b, ImuLog) and a.provenance == b.provenance and all(
            same(getattr(a, k), getattr(b, k)) for k in ("t_ns", "gyro", "accel", "mag"))
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.dtype == b.dtype and np.array_equal(a, b, equal_nan=a.dtype.kind == "f")
    if isinstance(a, (tuple, list)):
        return isinstance(b, (tuple, list)) and len(a) == len(b) and all(map(same, a, b))
    return a == b


def engines(call, what: str, seconds: float = 10):
    """``outcome(call)`` with pyarrow's CSV reader (where it takes the file), checked equal to the outcome with the
    csv module alone (pyarrow made absent): the two engines of relvis_warp.io.table agree on damaged files too."""
    fast = outcome(call, what, seconds)
    saved, T._pyarrow = T._pyarrow, lambda: None
    try:
        exact = outcome(call, what + " (csv module)", seconds)
    finally:
        T._pyarrow = saved
    assert same(fast, exact), (fast, exact)
    return fast


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


# --- IMU logs -----------------------------------------------------------------------------------------------------

ASL_HEADER = ("#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
              "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]")
CSV_COLUMNS = {"t": "time", "gyro_x": "gx", "gyro_y": "gy", "gyro_z": "gz", "mag_x": "mx", "mag_y": "my",
               "mag_z": "mz"}


def asl_bytes() -> bytes:
    rows = [f"{1_403_636_579_758_555_392 + 5_000_000 * i},{0.01 * i:.4f},-0.02,0.0815,9.81,0.{i:02d},-0.3"
            for i in range(60)]
    return ("\n".join([ASL_HEADER, *rows]) + "\n").encode()


def csv_bytes() -> bytes:
    rows = [f"{0.01 * i:.2f};{i % 7};-1.5;2e-1;{20 + i};-3;41.5" for i in range(60)]
    return ("\n".join(["time;gx;gy;gz;mx;my;mz", *rows]) + "\n").encode()


def check_imu(log):
    if not isinstance(log, RelvisError):
        assert len(log) > 0 and np.all(np.diff(log.t_ns) > 0)
        assert all(np.isfinite(getattr(log, s)).all() for s in log.sensors)


def read_all_formats(path, fmt, **kw):
    """detect_imu_format, the format's reader and read_imu(format="auto"), each by both CSV engines."""
    check_imu(engines(lambda: read_imu(path, format=fmt, **kw), f"read_imu({fmt!r})"))
    if fmt == "csv":  # auto with a column mapping reads csv
        check_imu(engines(lambda: read_imu(path, format="auto", **kw), "read_imu('auto', columns=...)"))
    else:
        detected = engines(lambda: detect_imu_format(path), "detect_imu_format")
        assert isinstance(detected, (str, RelvisError))
        check_imu(engines(lambda: read_imu(path, format="auto"), "read_imu('auto')"))


@needs(os.path.join(WALK, "imu.csv"))
@fuzz(100)
@given(cut=CUT, flips=FLIPS)
def test_phone_imu(scratch, cut, flips):
    p = scratch / "imu.csv"
    p.write_bytes(damage(Path(WALK, "imu.csv").read_bytes(), cut, flips))
    read_all_formats(p, "phone")


@needs(XIO)
@fuzz(40)
@given(cut=CUT, flips=FLIPS)
def test_xio_imu(scratch, cut, flips):
    p = scratch / "sensor_data.csv"
    p.write_bytes(damage(Path(XIO).read_bytes(), cut, flips))
    read_all_formats(p, "xio")


@fuzz(100)
@given(cut=CUT, flips=FLIPS)
def test_asl_imu(scratch, cut, flips):
    p = scratch / "data.csv"
    p.write_bytes(damage(asl_bytes(), cut, flips))
    read_all_formats(p, "asl")


@fuzz(100)
@given(cut=CUT, flips=FLIPS)
def test_csv_imu(scratch, cut, flips):
    p = scratch / "any.csv"
    p.write_bytes(damage(csv_bytes(), cut, flips))
    read_all_formats(p, "csv", columns=CSV_COLUMNS, units={"t": "s", "gyro": "deg/s", "mag": "uT"}, delimiter=";")


# --- frames CSV and image sequences -------------------------------------------------------------------------------


@needs(os.path.join(WALK, "frames.csv"))
@fuzz(100)
@given(cut=CUT, flips=FLIPS)
def test_frames_csv(scratch, cut, flips):
    p = scratch / "frames.csv"
    p.write_bytes(damage(Path(WALK, "frames.csv").read_bytes(), cut, flips))
    for reference in ("start", "exposure_mid", "frame_mid"):
        got = engines(lambda r=reference: frame_timestamps_from_csv(p, reference=r), f"frames CSV ({reference})")
        if not isinstance(got, RelvisError):
            numbers, stamps = got
            assert numbers.dtype == stamps.dtype == np.int64 and numbers.shape == stamps.shape
            assert numbers.size and numbers.min() >= 0 and np.all(np.diff(stamps) > 0)
            assert np.unique(numbers).size == numbers.size


SEQ_STAMPS = [1_403_636_579_763_555_584 + 50_000_000 * i for i in range(6)]


def sequence_files() -> dict[str, bytes]:
    """An EuRoC cam0 folder's files: data.csv and 6 images of 8x10 gray pixels, PNG and JPEG in turn."""
    files = {"data.csv": ("#timestamp [ns],filename\n" + "".join(
        f"{t},{t}.{'png' if i % 2 else 'jpg'}\n" for i, t in enumerate(SEQ_STAMPS))).encode()}
    for i, t in enumerate(SEQ_STAMPS):
        ext = ".png" if i % 2 else ".jpg"
        files[f"data/{t}{ext}"] = cv2.imencode(ext, np.full((8, 10), 40 * i, np.uint8))[1].tobytes()
    return files


@fuzz(80)
@given(which=st.integers(0, len(SEQ_STAMPS)), cut=CUT, flips=FLIPS)
def test_image_sequence(scratch, which, cut, flips):
    """Damage data.csv (which = 0) or one image, then read every frame."""
    root = scratch / "seq"
    files = sequence_files()
    name = sorted(files)[which]  # data.csv, then the images
    files[name] = damage(files[name], cut, flips)
    note(f"damaged {name}")
    for rel, data in files.items():
        (root / "cam0" / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / "cam0" / rel).write_bytes(data)

    def read():
        with ImageSequence(root) as s:
            got = [(t, f) for t, f in s]
        assert np.all(np.diff([t for t, _ in got]) > 0) and len({f.shape for _, f in got}) == 1
        return got

    engines(read, "ImageSequence")


# --- videos, in a child process -----------------------------------------------------------------------------------

# The child imports relvis_warp.io.video without the package's __init__ (which imports Warp, 0.6 s of each case's
# start-up) by registering the two package directories as bare packages; the modules themselves are the real ones.
_CHILD = r"""
import json, os, sys, traceback, types, warnings
root, path, stop, backends = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4:]
for name, sub in (("relvis_warp", ""), ("relvis_warp.io", "io")):
    pkg = types.ModuleType(name)
    pkg.__path__ = [os.path.join(root, "relvis_warp", sub)]
    sys.modules[name] = pkg
from relvis_warp.errors import RelvisError, RelvisWarning
from relvis_warp.io.video import VideoSource

warnings.simplefilter("ignore", RelvisWarning)
for backend in backends:
    out = {"backend": backend}
    try:
        with VideoSource(path, backend, stop=stop or None) as s:
            got = [(t, f.shape) for t, f in s]
        ts = [t for t, _ in got]
        assert all(type(t) is int for t in ts) and all(a < b for a, b in zip(ts, ts[1:])), ts
        assert len({shape for _, shape in got}) == 1
        out.update(outcome="frames", frames=len(got), ended_early=s.ended_early)
    except RelvisError as e:
        out.update(outcome="error", error=str(e))
    except BaseException as e:
        out.update(outcome="bug", error=f"{type(e).__name__}: {e}", traceback=traceback.format_exc())
    print(json.dumps(out), flush=True)
"""


def decode_in_child(path, stop=0, backends=("opencv", "pyav"), timeout=60):
    """Open and read ``path`` with each backend in a fresh process; fail on a hang, a crash or a non-Relvis error."""
    try:
        p = subprocess.run([sys.executable, "-c", _CHILD, ROOT, str(path), str(stop), *backends],
                           capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        pytest.fail(f"decoding {path} hung (more than {timeout} s)")
    if p.returncode != 0:
        sig = f" (signal {signal.Signals(-p.returncode).name})" if p.returncode < 0 else ""
        pytest.fail(f"decoding {path} crashed the process: exit {p.returncode}{sig}; stderr: {p.stderr[-2000:]}")
    results = [json.loads(line) for line in p.stdout.splitlines()]
    assert [r["backend"] for r in results] == list(backends), p.stdout + p.stderr[-2000:]
    for r in results:
        assert r["outcome"] != "bug", f"{r['backend']}: {r['error']}\n{r['traceback']}"
        if r["outcome"] == "error":
            assert "\n" not in r["error"]
    return results


@pytest.fixture(scope="module")
def small_videos(scratch):
    """30 frames of mpeg4 with B-frames: an AVI (no stored pts) and an MP4 with its index in front."""
    pytest.importorskip("av")
    from test_containers import encode

    return {"avi": Path(encode(scratch / "small.avi", n=30)).read_bytes(),
            "mp4": Path(encode(scratch / "small.mp4", n=30, options={"movflags": "faststart"})).read_bytes()}


@fuzz(40)
@given(kind=st.sampled_from(["avi", "mp4"]), cut=CUT, flips=FLIPS)
def test_small_video(scratch, small_videos, kind, cut, flips):
    p = scratch / f"damaged.{kind}"
    p.write_bytes(damage(small_videos[kind], cut, flips))
    decode_in_child(p)


def test_tag_that_is_not_utf8(scratch, small_videos):
    """The fuzzing's find: one bit flipped in the MP4's handler name (metadata) made PyAV's open raise
    UnicodeDecodeError; the tag is read with replacement characters now and every frame comes out."""
    data = bytearray(small_videos["mp4"])
    data[data.index(b"VideoHandler")] ^= 0x80
    p = scratch / "tag.mp4"
    p.write_bytes(data)
    assert [(r["outcome"], r["frames"]) for r in decode_in_child(p)] == [("frames", 30)] * 2


@pytest.fixture(scope="module")
def walk_faststart():
    """phone-walk with its index in front, and where its frame data start."""
    pytest.importorskip("av")
    from test_video import _boxes, faststart

    data = faststart(Path(WALK, "video.mp4").read_bytes())
    return data, next(at + head for kind, at, head, _ in _boxes(data, 0, len(data)) if kind == b"mdat")


@needs(os.path.join(WALK, "video.mp4"))
@fuzz(25)
@given(cut=CUT, flips=FLIPS)
def test_phone_walk_video_head(scratch, walk_faststart, cut, flips):
    """phone-walk with its index (moov, 10.7 kB) moved in front: damage in the index and the first 64 kB of frame
    data, the first 8 frames read."""
    data, frames_at = walk_faststart
    p = scratch / "walk-head.mp4"
    p.write_bytes(damage(data, cut, flips, region=frames_at + 65_536))
    decode_in_child(p, stop=8)


@needs(os.path.join(WALK, "video.mp4"))
@fuzz(10)
@given(cut=CUT, flips=FLIPS)
def test_phone_walk_video_as_recorded(scratch, cut, flips):
    """phone-walk as recorded (its index at the end): damage anywhere, the first 3 frames read."""
    pytest.importorskip("av")
    p = scratch / "walk.mp4"
    p.write_bytes(damage(Path(WALK, "video.mp4").read_bytes(), cut, flips))
    decode_in_child(p, stop=3)
