"""Frame sources (relvis_warp.io.video): the protocol, the real phone-walk video, and every bad-input policy."""

import json
import os
import struct
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import DATA

from relvis_warp.errors import InputError, RelvisWarning, SourceError
from relvis_warp.io import video as V
from relvis_warp.io.opener import open_source
from relvis_warp.io.sync import frame_timestamps_from_csv
from relvis_warp.io.video import (
    ImageSequence,
    MemorySource,
    RetimedSource,
    VideoSource,
    with_frame_timestamps,
)

PHONE = os.path.join(DATA, "phone-walk")
PHONE_VIDEO = os.path.join(PHONE, "video.mp4")
PHONE_FRAMES = os.path.join(PHONE, "frames.csv")
needs_phone = pytest.mark.skipif(not os.path.exists(PHONE_VIDEO), reason="shared/data/phone-walk is absent")


def _has_pyav():
    try:
        import av  # noqa: F401
    except ImportError:
        return False
    return True


BACKENDS = ["opencv", pytest.param("pyav", marks=pytest.mark.skipif(not _has_pyav(), reason="PyAV (av) absent"))]


# --- helpers ------------------------------------------------------------------------------------------------------


def write_avi(path, n=10, size=(64, 48), fps=10.0):
    """An MJPG AVI of n frames whose pixels encode the frame index (frame i is filled with 20 i)."""
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, size)
    assert w.isOpened()
    for i in range(n):
        w.write(np.full((size[1], size[0], 3), 20 * i, np.uint8))
    w.release()
    return str(path)


def write_sequence(root, shapes, stamps=None, missing=()):
    """An EuRoC/ASL cam0 folder under root with one PNG per shape; returns the root."""
    data = root / "cam0" / "data"
    data.mkdir(parents=True)
    stamps = stamps if stamps is not None else [1_403_636_579_763_555_584 + 50_000_000 * i for i in range(len(shapes))]
    lines = ["#timestamp [ns],filename"]
    for i, (t, shape) in enumerate(zip(stamps, shapes, strict=True)):
        name = f"{t}.png"
        lines.append(f"{t},{name}")
        if i not in missing:
            assert cv2.imwrite(str(data / name), np.full(shape, 10 * i, np.uint8))
    (root / "cam0" / "data.csv").write_text("\n".join(lines) + "\n")
    return root


def _boxes(d, start, end):
    i = start
    while i < end:
        size, kind = struct.unpack(">I4s", d[i:i + 8])
        head = 8
        if size == 1:
            size, head = struct.unpack(">Q", d[i + 8:i + 16])[0], 16
        elif size == 0:
            size = end - i
        yield kind, i, head, size
        i += size


def faststart(d: bytes) -> bytes:
    """Move an MP4's moov box in front of mdat (fixing the chunk offsets), as `ffmpeg -movflags faststart` does.

    phone-walk's index (moov) is at the end of the file, so a plain cut loses it; a truncated file that keeps
    its index (a faststart file, or one whose recorder was killed) needs moov first.
    """
    top = list(_boxes(d, 0, len(d)))
    kind, at, _, size = next(b for b in top if b[0] == b"moov")
    moov = bytearray(d[at:at + size])

    def shift(s, e):
        for kind, i, head, size in _boxes(moov, s, e):
            if kind in (b"trak", b"mdia", b"minf", b"stbl"):
                shift(i + head, i + size)
            elif kind in (b"stco", b"co64"):
                w, fmt = (4, ">I") if kind == b"stco" else (8, ">Q")
                n = struct.unpack(">I", moov[i + head + 4:i + head + 8])[0]
                for k in range(n):
                    o = i + head + 8 + w * k
                    moov[o:o + w] = struct.pack(fmt, struct.unpack(fmt, moov[o:o + w])[0] + len(moov))

    shift(8, len(moov))
    out = bytearray()
    for kind, i, _, size in top:
        if kind == b"mdat":
            out += moov
        if kind != b"moov":
            out += d[i:i + size]
    return bytes(out)


def take(source, n):
    out = []
    for item in source.iter_indexed():
        out.append(item)
        if len(out) == n:
            break
    return out


# --- the real video -----------------------------------------------------------------------------------------------


@needs_phone
def test_opencv_phone_walk():
    with VideoSource(PHONE_VIDEO) as s:
        assert (s.width, s.height, s.channels, s.shape) == (960, 1280, 3, (1280, 960, 3))
        assert s.frame_count == 635 and s.fps == pytest.approx(30.0) and s.path == PHONE_VIDEO
        info = s.info()
        assert info["backend"] == "opencv" and info["timestamps"] == "container"
        assert info["width"] == 960 and info["height"] == 1280 and info["frame_count"] == 635
        assert info["duration_s"] == pytest.approx(635 / 30) and info["fourcc"]
        items = take(s, 30)
    assert [i for i, _, _ in items] == list(range(30))
    ts = [t for _, t, _ in items]
    assert all(type(t) is int for t in ts) and ts[0] == 0
    assert np.all(np.diff(ts) > 0)
    np.testing.assert_allclose(np.diff(ts), 1e9 / 30, atol=2)
    for _, _, f in items:
        assert f.shape == (1280, 960, 3) and f.dtype == np.uint8
    assert items[0][2].mean() > 5  # a picture, not a blank buffer
    assert s.closed
    with pytest.raises(SourceError, match="closed"):
        iter(s)


@needs_phone
def test_pyav_matches_opencv():
    pytest.importorskip("av")
    with VideoSource(PHONE_VIDEO, backend="pyav") as a, VideoSource(PHONE_VIDEO) as b:
        assert a.shape == b.shape == (1280, 960, 3) and a.frame_count == 635 and a.fps == pytest.approx(30)
        info = a.info()
        assert info["backend"] == "pyav" and info["codec"] == "hevc" and info["timestamps"] == "container"
        for (ia, ta, fa), (ib, tb, fb) in zip(take(a, 30), take(b, 30), strict=True):
            assert ia == ib and abs(ta - tb) <= 1000  # PyAV exact, OpenCV through float milliseconds
            assert fa.shape == fb.shape and fa.dtype == np.uint8
            assert np.abs(fa.astype(np.int16) - fb).mean() < 1.0


@needs_phone
@pytest.mark.parametrize("backend", BACKENDS)
def test_start_stop_step_and_reiterate(backend):
    with VideoSource(PHONE_VIDEO, backend, stop=21) as full:
        ref = {i: (t, f) for i, t, f in full.iter_indexed()}
    s = VideoSource(PHONE_VIDEO, backend, start=5, stop=21, step=5)
    for _ in range(2):  # a second pass reopens the file and gives the same frames
        got = list(s.iter_indexed())
        assert [i for i, _, _ in got] == [5, 10, 15, 20]
        for i, t, f in got:
            assert t == ref[i][0]
            np.testing.assert_array_equal(f, ref[i][1])
    assert s.info()["start"] == 5 and s.frame_count == 635  # the container's count, not the selection's
    s.close()
    s.close()  # idempotent


@needs_phone
@pytest.mark.slow
def test_frame_timestamps_phone_walk():
    """The whole file: frames 0..632 get frames.csv's timestamps, the 2 frames past the log are dropped."""
    numbers, stamps = frame_timestamps_from_csv(PHONE_FRAMES)
    assert len(stamps) == 633 and numbers.tolist() == list(range(633))
    with with_frame_timestamps(VideoSource(PHONE_VIDEO), PHONE_FRAMES) as s:
        assert isinstance(s, RetimedSource) and s.frame_count == 633 and s.shape == (1280, 960, 3)
        info = s.info()
        assert info["container_frame_count"] == 635 and info["timestamps"].endswith("frames.csv (start)")
        with pytest.warns(RelvisWarning, match=r"2 of the 635 frames .*frames 633-634.* dropped"):
            got = [(i, t) for i, t, _ in s.iter_indexed()]
    assert [i for i, _ in got] == list(range(633))
    assert [t for _, t in got] == stamps.tolist()


@needs_phone
def test_frame_timestamps_head_no_warning():
    """Reading only the head drops nothing, so nothing is warned (the pytest config turns warnings into errors)."""
    _, stamps = frame_timestamps_from_csv(PHONE_FRAMES)
    s = open_source(PHONE_VIDEO, stop=30, frame_timestamps=PHONE_FRAMES)
    assert [t for t, _ in s] == stamps[:30].tolist()
    s.close()


# --- truncated and damaged files ----------------------------------------------------------------------------------


@needs_phone
@pytest.mark.slow
@pytest.mark.parametrize("backend", BACKENDS)
def test_truncated_video(tmp_path, backend):
    """Half of a (faststart) phone-walk: the frames before the cut come out, then a warning, then a clean stop."""
    data = faststart(Path(PHONE_VIDEO).read_bytes())
    cut = tmp_path / "half.mp4"
    cut.write_bytes(data[: len(data) // 2])
    s = VideoSource(cut, backend)
    assert s.frame_count == 635  # the index survived the cut
    with pytest.warns(RelvisWarning, match=r"ended early, after \d+ frames; the container reports 635"):
        got = list(s.iter_indexed())
    n = len(got)
    assert 100 < n < 635
    assert [i for i, _, _ in got] == list(range(n))
    with VideoSource(PHONE_VIDEO, backend, start=n - 2, stop=n) as ref:
        for (i, t, f), (j, u, g) in zip(got[-2:], ref.iter_indexed(), strict=True):
            assert i == j and t == u
            np.testing.assert_array_equal(f, g)  # frames before the cut are decoded exactly


@needs_phone
@pytest.mark.parametrize("backend", BACKENDS)
def test_truncated_video_without_index(tmp_path, backend):
    """A plain cut of phone-walk loses the index at the end of the file: the file cannot be opened at all."""
    cut = tmp_path / "half.mp4"
    data = Path(PHONE_VIDEO).read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(SourceError, match="half.mp4"):
        VideoSource(cut, backend)


@pytest.mark.parametrize("backend", BACKENDS)
def test_missing_file(tmp_path, backend):
    path = tmp_path / "nope.mp4"
    with pytest.raises(SourceError, match=r"nope\.mp4: no such file") as e:
        VideoSource(path, backend)
    assert e.value.path == str(path) and "\n" not in str(e.value)
    with pytest.raises(SourceError, match="nope.mp4"):
        open_source(path)
    with pytest.raises(SourceError, match="nope.mp4"):
        ImageSequence(path)


@pytest.mark.parametrize("backend", BACKENDS)
def test_corrupt_file(tmp_path, backend):
    path = tmp_path / "junk.mp4"
    path.write_bytes(np.random.default_rng(0).bytes(20_000))
    with pytest.raises(SourceError, match=r"junk\.mp4: .*cannot open") as e:
        VideoSource(path, backend)
    assert isinstance(e.value, ValueError) and "\n" not in str(e.value)


@pytest.mark.parametrize("backend", BACKENDS)
def test_video_with_no_frames(tmp_path, backend):
    """A container with a video stream but no frame: SourceError at open (the first frame is decoded there)."""
    path = write_avi(tmp_path / "empty.avi", n=0)
    with pytest.raises(SourceError, match=r"empty\.avi: .*(no frame|cannot open)"):
        VideoSource(path, backend)


@pytest.mark.parametrize("backend", BACKENDS)
def test_small_video(tmp_path, backend):
    path = write_avi(tmp_path / "ten.avi", n=10, fps=10.0)
    with VideoSource(path, backend) as s:
        assert s.shape == (48, 64, 3) and s.frame_count == 10 and s.fps == pytest.approx(10.0)
        assert json.loads(json.dumps(s.info()))["frame_count"] == 10
        got = list(s)
    assert [t for t, _ in got] == [100_000_000 * i for i in range(10)]
    assert [int(round(f.mean() / 20)) for _, f in got] == list(range(10))
    with pytest.raises(SourceError, match=r"start=12 is past the end"):
        VideoSource(path, backend, start=12)
    with VideoSource(path, backend, start=9) as s:  # the last frame alone
        assert [(i, t) for i, t, _ in s.iter_indexed()] == [(9, 900_000_000)]


def test_bad_arguments(tmp_path):
    path = write_avi(tmp_path / "a.avi", n=2)
    with pytest.raises(ValueError, match="backend"):
        VideoSource(path, "ffmpeg")
    with pytest.raises(ValueError, match="step"):
        VideoSource(path, step=0)
    with pytest.raises(ValueError, match="stop"):
        VideoSource(path, start=3, stop=3)
    with pytest.raises(TypeError, match="start"):
        VideoSource(path, start=1.5)
    with pytest.raises(SourceError, match="is a directory"):
        VideoSource(tmp_path)


class _FakeCapture:
    """A real capture whose CAP_PROP_POS_MSEC is replaced by a script (None: 0 always, as with no timestamps)."""

    script = None

    def __init__(self, *args):
        self._cap, self._n = _RealCapture(*args), -1

    def grab(self):
        ok = self._cap.grab()
        self._n += ok
        return ok

    def get(self, prop):
        if prop == cv2.CAP_PROP_POS_MSEC:
            return 0.0 if self.script is None else self.script[self._n]
        return self._cap.get(prop)

    def __getattr__(self, name):
        return getattr(self._cap, name)


_RealCapture = cv2.VideoCapture


def test_opencv_timestamps_fall_back_to_index_over_fps(tmp_path, monkeypatch):
    path = write_avi(tmp_path / "nots.avi", n=6, fps=25.0)
    monkeypatch.setattr(V.cv2, "VideoCapture", _FakeCapture)
    with VideoSource(path) as s:
        assert s.info()["timestamps"] == "index/fps"
        assert [t for t, _ in s] == [40_000_000 * i for i in range(6)]
    with VideoSource(path, start=2, step=2) as s:
        assert [t for t, _ in s] == [80_000_000, 160_000_000]


def test_container_timestamps_that_go_back_are_repaired(tmp_path, monkeypatch):
    """A step back, a repeat or a missing (0 ms) timestamp after the first frames: repaired from the frame rate
    (10 fps here), one warning per pass with the count, every frame yielded, strictly increasing."""
    path = write_avi(tmp_path / "back.avi", n=6)
    monkeypatch.setattr(_FakeCapture, "script", [0.0, 100.0, 200.0, 150.0, 400.0, 400.0])
    monkeypatch.setattr(V.cv2, "VideoCapture", _FakeCapture)
    s = VideoSource(path)
    assert s.info()["timestamps"] == "container"
    with pytest.warns(RelvisWarning, match=r"back\.avi: 2 of the 6 frames decoded .*did not increase \(first: frame 3, "
                      r"150000000 ns after 200000000 ns\); repaired from the frame rate \(10 fps\)"):
        got = [t for t, _ in s]
    assert got == [0, 100_000_000, 200_000_000, 300_000_000, 400_000_000, 500_000_000]
    assert s.info()["timestamps_repaired"] == 2 and s.ended_early is None
    with pytest.warns(RelvisWarning, match="2 of the 6 frames"):  # a selection gets the same times
        assert [(i, t) for i, t, _ in VideoSource(path, start=3, step=2).iter_indexed()] == [
            (3, 300_000_000), (5, 500_000_000)]
    monkeypatch.setattr(_FakeCapture, "script", [0.0, 100.0, 200.0, 300.0, 400.0, 0.0])  # the flushed last frame
    with pytest.warns(RelvisWarning, match=r"1 of the 6 frames .*frame 5, 0 ns after 400000000 ns"):
        assert [t for t, _ in VideoSource(path)][-1] == 500_000_000
    s.close()


def _mjpeg_with_size_change(path):
    """A raw MJPEG stream: 3 frames of 64x48, then 3 of 80x40."""
    with open(path, "wb") as f:
        for i in range(6):
            shape = (48, 64, 3) if i < 3 else (40, 80, 3)
            f.write(cv2.imencode(".jpg", np.full(shape, 40 * i, np.uint8))[1].tobytes())
    return str(path)


def test_size_change_pyav(tmp_path):
    pytest.importorskip("av")
    s = VideoSource(_mjpeg_with_size_change(tmp_path / "sizes.mjpeg"), "pyav")
    it = iter(s)
    assert [next(it)[1].shape for _ in range(3)] == [(48, 64, 3)] * 3
    with pytest.raises(InputError, match=r"mjpeg: frame 3 has shape \(40, 80, 3\), the first frame \(48, 64, 3\)"):
        next(it)
    s.close()


def test_size_change_opencv_never_yields_a_mismatch(tmp_path):
    """OpenCV's FFmpeg backend scales a changed size back to the first; either way no odd frame comes out."""
    s = VideoSource(_mjpeg_with_size_change(tmp_path / "sizes.mjpeg"))
    try:
        shapes = [f.shape for _, f in s]
    except InputError as e:
        assert "(40, 80, 3)" in str(e) and "(48, 64, 3)" in str(e)
    else:
        assert shapes == [(48, 64, 3)] * 6
    s.close()


def test_size_change_memory_and_sequence(tmp_path):
    with pytest.raises(InputError, match=r"frame 2 has shape \(8, 9, 3\), the first frame \(8, 8, 3\)"):
        MemorySource([np.zeros((8, 8, 3), np.uint8)] * 2 + [np.zeros((8, 9, 3), np.uint8)])
    root = write_sequence(tmp_path / "seq", [(8, 8), (8, 8), (9, 8)])
    it = iter(ImageSequence(root))
    assert next(it)[1].shape == (8, 8, 1) and next(it)[1].shape == (8, 8, 1)
    with pytest.raises(InputError, match=r"data\.csv: frame 2 has shape \(9, 8, 1\), the first frame \(8, 8, 1\)"):
        next(it)


# --- image sequences ----------------------------------------------------------------------------------------------


def test_image_sequence(tmp_path):
    stamps = [1_403_636_579_763_555_584 + 50_000_000 * i for i in range(5)]
    root = write_sequence(tmp_path / "euroc", [(6, 7)] * 5, stamps)
    for path in (root, root / "cam0", root / "cam0" / "data.csv"):
        s = ImageSequence(path)
        assert s.path == str(root / "cam0" / "data.csv")
        assert s.shape == (6, 7, 1) and s.frame_count == 5 and s.fps == pytest.approx(20.0)
        got = list(s)
        assert [t for t, _ in got] == stamps  # epoch nanoseconds, every digit
        assert [int(f[0, 0, 0]) for _, f in got] == [0, 10, 20, 30, 40] and got[0][1].dtype == np.uint8
        assert s.info()["timestamps"] == "data.csv"
    assert isinstance(open_source(root), ImageSequence)
    s = ImageSequence(root, start=1, step=2)
    assert [(i, t) for i, t, _ in s.iter_indexed()] == [(1, stamps[1]), (3, stamps[3])]


def test_image_sequence_colour_and_alpha(tmp_path):
    root = write_sequence(tmp_path / "c", [(4, 5, 3), (4, 5, 3)])
    assert ImageSequence(root).shape == (4, 5, 3)
    root = write_sequence(tmp_path / "a", [(4, 5, 4)])
    assert [f.shape for _, f in ImageSequence(root)] == [(4, 5, 3)]


def test_image_sequence_missing_image(tmp_path):
    root = write_sequence(tmp_path / "m", [(4, 4)] * 4, missing={2})
    with pytest.raises(SourceError, match=r"image .*cam0/data/\d+\.png is missing \(1 of the 4"):
        ImageSequence(root)
    assert len(list(ImageSequence(root, stop=2))) == 2  # only the rows selected must exist


def test_image_sequence_damaged_image(tmp_path):
    root = write_sequence(tmp_path / "d", [(4, 4)] * 3)
    name = sorted(os.listdir(root / "cam0" / "data"))[1]
    (root / "cam0" / "data" / name).write_bytes(b"not a png")
    it = iter(ImageSequence(root))
    next(it)
    with pytest.raises(SourceError, match=name):
        next(it)


def test_image_sequence_bad_csv(tmp_path):
    root = write_sequence(tmp_path / "b", [(4, 4)] * 3, stamps=[300, 200, 400])
    with pytest.raises(InputError, match=r"data\.csv:3: timestamps do not increase: 200 after 300"):
        ImageSequence(root)
    (tmp_path / "e").mkdir()
    with pytest.raises(SourceError, match="not an image sequence"):
        open_source(tmp_path / "e")
    (tmp_path / "e" / "data.csv").write_text("#timestamp [ns],filename\n")
    with pytest.raises(SourceError, match="lists no images"):
        ImageSequence(tmp_path / "e")


@pytest.mark.parametrize("cell, match", [
    ("1e99999999", "out of the int64 range"),  # used to build a hundred-million-digit integer (a hang)
    ("99999999999999999999", "out of the int64 range"),  # used to overflow numpy later
    ("12.5", "not an integer"),
    ("x17", "not an integer"),
])
def test_image_sequence_bad_timestamp(tmp_path, cell, match):
    root = write_sequence(tmp_path / "t", [(4, 4)] * 2)
    csv = root / "cam0" / "data.csv"
    lines = csv.read_text().splitlines()
    csv.write_text("\n".join([lines[0], lines[1], cell + "," + lines[2].split(",")[1]]) + "\n")
    with pytest.raises(InputError, match=rf"data\.csv:3: column 'timestamp \[ns\]': {match}"):
        ImageSequence(root)


def test_image_sequence_damaged_first_row_is_not_a_header(tmp_path):
    """Only the first line may be a header without '#': a damaged first row after one is an error, not skipped."""
    root = write_sequence(tmp_path / "h", [(4, 4)] * 3)
    csv = root / "cam0" / "data.csv"
    lines = csv.read_text().splitlines()
    csv.write_text("\n".join([lines[0], "x" + lines[1][1:], *lines[2:]]) + "\n")
    with pytest.raises(InputError, match=r"data\.csv:2: column 'timestamp \[ns\]': not an integer"):
        ImageSequence(root)
    csv.write_text("\n".join(["timestamp,filename", *lines[1:]]) + "\n")  # a header without '#' is fine
    assert ImageSequence(root).frame_count == 3


def test_image_sequence_malformed_csv(tmp_path):
    root = write_sequence(tmp_path / "q", [(4, 4)] * 2)
    csv = root / "cam0" / "data.csv"
    csv.write_text(csv.read_text() + '"' + "x" * 200_000 + "\n")  # an open quote: a field past csv's limit
    with pytest.raises(InputError, match=r"data\.csv:\d+: malformed CSV \(field larger than field limit"):
        ImageSequence(root)
    lines = csv.read_text().splitlines()[:3]
    csv.write_text('\n'.join([lines[0], '"1","a\nb"', lines[1], "2,c.png"]) + "\n")  # a cell over two lines
    with pytest.raises(InputError, match=r"data\.csv:5: timestamps do not increase: 2 after"):
        ImageSequence(root)  # the line number is the file's line, not the row's


def test_repair_without_a_frame_rate_uses_the_mean_interval(tmp_path, monkeypatch):
    path = write_avi(tmp_path / "norate.avi", n=5)
    meta = V._CvReader.meta
    monkeypatch.setattr(V._CvReader, "meta", lambda self: {**meta(self), "fps": None})
    monkeypatch.setattr(_FakeCapture, "script", [0.0, 40.0, 80.0, 80.0, 0.0])
    monkeypatch.setattr(V.cv2, "VideoCapture", _FakeCapture)
    with pytest.warns(RelvisWarning, match=r"2 of the 5 frames .*frame 3, 80000000 ns after 80000000 ns\); "
                      r"repaired from the mean frame interval$"):
        assert [t for t, _ in VideoSource(path)] == [0, 40_000_000, 80_000_000, 120_000_000, 160_000_000]


def test_no_timestamps_and_no_rate_says_what_to_pass(tmp_path, monkeypatch):
    path = write_avi(tmp_path / "norate.avi", n=3)
    meta = V._CvReader.meta
    monkeypatch.setattr(V._CvReader, "meta", lambda self: {**meta(self), "fps": None})
    monkeypatch.setattr(V.cv2, "VideoCapture", _FakeCapture)
    with pytest.raises(SourceError, match=r"norate\.avi: the container gives neither frame timestamps nor a frame "
                                          r"rate; pass a frames CSV \(--frames-csv\)$") as e:
        VideoSource(path)
    assert "with_frame_timestamps" not in str(e.value)


# --- memory -------------------------------------------------------------------------------------------------------


def test_memory_source():
    stack = np.arange(4 * 3 * 2 * 3, dtype=np.uint8).reshape(4, 3, 2, 3)
    s = MemorySource(stack, fps=25)
    assert (s.width, s.height, s.channels, s.frame_count, s.fps, s.path) == (2, 3, 3, 4, 25.0, None)
    got = list(s)
    assert [t for t, _ in got] == [0, 40_000_000, 80_000_000, 120_000_000]
    assert all(np.shares_memory(f, stack) for _, f in got)
    s = MemorySource(stack[..., 0], timestamps_ns=[5, 6, 9, 10])
    assert s.shape == (3, 2, 1) and [t for t, _ in s] == [5, 6, 9, 10]
    assert isinstance(open_source(list(stack), stop=2), MemorySource)
    with pytest.raises(InputError, match=r"not strictly increasing at frame 2 \(6 after 6\)"):
        MemorySource(stack, timestamps_ns=[5, 6, 6, 7])
    with pytest.raises(InputError, match="expected 4 values"):
        MemorySource(stack, timestamps_ns=[1, 2])
    with pytest.raises(InputError, match="float32"):
        MemorySource(stack.astype(np.float32))
    with pytest.raises(InputError, match="C in"):
        MemorySource(np.zeros((2, 3, 3, 2), np.uint8))
    with pytest.raises(SourceError, match="empty"):
        MemorySource([])


# --- frames CSVs --------------------------------------------------------------------------------------------------


def test_frame_timestamps_on_memory_with_gaps(tmp_path):
    csv = tmp_path / "frames.csv"
    csv.write_text("timestamp_ns,frame_number,exposure_ns\n1000,0,5\n2000,1,5\n3000,3,5\n")
    src = with_frame_timestamps(MemorySource(np.zeros((5, 2, 2, 3), np.uint8)), csv)
    assert src.frame_count == 3
    with pytest.warns(RelvisWarning, match=r"2 of the 5 frames read have no row in .*frames\.csv \(frames 2, 4\)"):
        assert [(i, t) for i, t, _ in src.iter_indexed()] == [(0, 1000), (1, 2000), (3, 3000)]
    src = with_frame_timestamps(MemorySource(np.zeros((5, 2, 2, 3), np.uint8), stop=2), csv, reference="exposure_mid")
    assert [t for t, _ in src] == [1002, 2002]  # + exposure / 2, integer nanoseconds


def test_frame_timestamps_from_arrays():
    src = with_frame_timestamps(MemorySource(np.zeros((3, 2, 2, 1), np.uint8)), ([2, 0, 1], [30, 10, 20]))
    assert [t for t, _ in src] == [10, 20, 30] and src.info()["timestamps"] == "given"
    mem = MemorySource(np.zeros((3, 2, 2, 1), np.uint8))
    with pytest.raises(InputError, match="do not increase with the frame number"):
        with_frame_timestamps(mem, ([0, 1, 2], [10, 30, 20]))
    with pytest.raises(InputError, match="repeats"):
        with_frame_timestamps(mem, ([0, 0], [10, 20]))
    with pytest.raises(InputError, match="integer"):
        with_frame_timestamps(mem, ([0, 1], [0.5, 1.5]))
    with pytest.raises(TypeError, match="frames CSV path"):
        with_frame_timestamps(mem, 5)


def test_frames_csv_errors(tmp_path):
    mem = MemorySource(np.zeros((3, 2, 2, 3), np.uint8))
    csv = tmp_path / "frames.csv"
    csv.write_text("timestamp_ns,frame_number\n1000,0\n3000,1\n2000,2\n")
    with pytest.raises(InputError, match=r"frames\.csv:4: column 'timestamp_ns': .*strictly increasing"):
        with_frame_timestamps(mem, csv)
    csv.write_text("timestamp_ns,frame_number\n1000,0\n2000,0\n")
    with pytest.raises(InputError, match=r"frames\.csv:3: column 'frame_number'"):
        with_frame_timestamps(mem, csv)
    with pytest.raises(InputError, match=r"missing\.csv"):
        with_frame_timestamps(mem, tmp_path / "missing.csv")


def test_open_source_dispatch(tmp_path):
    path = write_avi(tmp_path / "v.avi", n=3)
    s = open_source(path)
    assert isinstance(s, VideoSource) and open_source(s) is s
    with pytest.raises(ValueError, match="start/stop/step"):
        open_source(s, start=1)
    s.close()
    csv = tmp_path / "frames.csv"
    csv.write_text("timestamp_ns,frame_number\n7,0\n8,1\n9,2\n")
    with open_source(path, frame_timestamps=csv) as r:
        assert isinstance(r, RetimedSource) and [t for t, _ in r] == [7, 8, 9]
        assert r.info()["container_timestamps"] == "container"
    assert r.closed


def test_pyav_missing_says_how_to_install(tmp_path, monkeypatch):
    import sys

    path = write_avi(tmp_path / "a.avi", n=2)
    monkeypatch.setitem(sys.modules, "av", None)  # `import av` now fails as if PyAV were not installed
    with pytest.raises(ImportError, match="pip install av"):
        VideoSource(path, "pyav")
