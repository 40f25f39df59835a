"""Containers that trip a naive timestamp reader (relvis_warp.io.video), each written here with PyAV.

MPEG-4 Part 2 (``mpeg4``, which PyAV always bundles) with B-frames: in an AVI, which stores no pts, so FFmpeg guesses
them per packet and OpenCV reports the flushed last frame at 0 ms (the report: 269 of 270 frames, exit 3); the same
with DivX-style packed B-frames (PyAV's frame pts then come out permuted: the report's early pyav stop); an MP4
whose last pts repeats; a clean MP4 with B-frames; and files really cut short. Every clean file must give every
frame (as many as a ``cv2.VideoCapture`` loop and PyAV's decoder give), strictly increasing timestamps and, in
both backends, the same timestamps; a cut file gives the frames before the cut and sets ``ended_early``.
"""

import json
import subprocess
import sys
import warnings
from fractions import Fraction
from pathlib import Path

import cv2
import numpy as np
import pytest

from relvis_warp.errors import RelvisWarning
from relvis_warp.io.video import VideoSource

av = pytest.importorskip("av")

N, FPS = 60, 30
BACKENDS = ["opencv", "pyav"]
REPAIRED = r"frames decoded had a container timestamp that did not increase"


# --- writing the files --------------------------------------------------------------------------------------------


def encode(path, n=N, b_frames=2, options=None):
    """``n`` 64x48 mpeg4 frames at 30 fps with up to ``b_frames`` B-frames; frame i is filled with grey 4 i, so the
    pictures' order shows in their means."""
    with av.open(str(path), "w", options=options or {}) as c:
        s = c.add_stream("mpeg4", rate=FPS)
        s.width, s.height, s.pix_fmt = 64, 48, "yuv420p"
        s.codec_context.max_b_frames = b_frames
        s.codec_context.qmax = 3
        for i in range(n):
            c.mux(s.encode(av.VideoFrame.from_ndarray(np.full((48, 64, 3), 4 * i, np.uint8), format="bgr24")))
        c.mux(s.encode(None))
    return str(path)


def remux(src, dst, edit):
    """``src``'s packets, changed in place by ``edit(packets)``, muxed into ``dst`` with the same stream parameters."""
    with av.open(str(src)) as i, av.open(str(dst), "w") as o:
        si = i.streams.video[0]
        so = o.add_stream_from_template(si)
        packets = [p for p in i.demux(si) if p.size]
        edit(packets)
        for p in packets:
            p.stream = so
            o.mux(p)
    return str(dst)


def repeat_last_pts(packets):
    pts = sorted(p.pts for p in packets)
    next(p for p in packets if p.pts == pts[-1]).pts = pts[-2]


_VOP = b"\x00\x00\x01\xb6"


def _n_vop() -> bytes:
    """A not-coded P-VOP (DivX's placeholder): type P, time increment 0 in 5 bits (resolution 30), vop_coded 0."""
    bits = "01" + "0" + "1" + "00000" + "1" + "0"
    bits += "0" + "1" * ((8 - (len(bits) + 1) % 8) % 8)  # next_start_code() stuffing
    return _VOP + int(bits, 2).to_bytes(len(bits) // 8, "big")


def packed_avi(path, tmp):
    """An AVI with DivX-style packed B-frames: each P-VOP shares its packet with the first B-VOP after it and an
    N-VOP takes the P's slot, so every packet shows one frame (the DivX user data tells FFmpeg to unpack)."""
    packets = []
    with av.open(encode(tmp)) as c:
        for p in c.demux(video=0):
            if p.size:
                data = bytes(p)
                packets.append((data[: data.index(_VOP)], data[data.index(_VOP):], p.is_keyframe))
    kind = [("I", "P", "B")[vop[4] >> 6] for _, vop, _ in packets]
    chunks, i = [], 0
    while i < len(packets):
        head, vop, key = packets[i]
        if kind[i] != "B" and i + 1 < len(packets) and kind[i + 1] == "B":
            chunks.append((head + vop + packets[i + 1][1], key))
            i += 2
            while i < len(packets) and kind[i] == "B":
                chunks.append((packets[i][0] + packets[i][1], False))
                i += 1
            chunks.append((_n_vop(), False))
        else:
            chunks.append((head + vop, key))
            i += 1
    first, key = chunks[0]
    at = first.index(_VOP)
    chunks[0] = (first[:at] + b"\x00\x00\x01\xb2DivX503b1393p" + first[at:], key)
    with av.open(str(path), "w") as c:
        s = c.add_stream("mpeg4", rate=FPS)
        s.width, s.height, s.pix_fmt = 64, 48, "yuv420p"
        for k, (data, key) in enumerate(chunks):
            p = av.Packet(data)
            p.stream, p.time_base, p.pts, p.dts, p.is_keyframe = s, Fraction(1, FPS), k, k, key
            c.mux(p)
    assert len(chunks) == N
    return str(path)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("containers")
    return {
        "b-frames.avi": encode(d / "b-frames.avi"),
        "packed.avi": packed_avi(d / "packed.avi", d / "unpacked.avi"),
        "repeated-last.mp4": remux(encode(d / "src.mp4"), d / "repeated-last.mp4", repeat_last_pts),
        "b-frames.mp4": encode(d / "b-frames.mp4"),
        "faststart.mp4": encode(d / "faststart.mp4", options={"movflags": "faststart"}),
    }


CLEAN = ["b-frames.avi", "packed.avi", "repeated-last.mp4", "b-frames.mp4"]


# --- what the decoders themselves give ----------------------------------------------------------------------------


def cv_loop(path):
    """``(CAP_PROP_POS_MSEC, mean)`` of every frame a plain cv2.VideoCapture loop reads."""
    cap, out = cv2.VideoCapture(path), []
    while True:
        ok, frame = cap.read()
        if not ok:
            return out
        out.append((cap.get(cv2.CAP_PROP_POS_MSEC), float(frame.mean())))


def av_pts(path):
    """The pts of every frame PyAV's decoder gives, in output order."""
    with av.open(path) as c:
        return [f.pts for f in c.decode(video=0)]


def not_increasing(values) -> int:
    return sum(1 for a, b in zip(values[:-1], values[1:], strict=True) if not b > a)


def read(path, backend):
    """``(timestamps, means, repaired, relvis warnings)`` of a whole pass."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RelvisWarning)
        with VideoSource(path, backend) as s:
            got = [(t, float(f.mean())) for t, f in s]
            repaired, early = s.info()["timestamps_repaired"], s.ended_early
    messages = [str(w.message) for w in caught if issubclass(w.category, RelvisWarning)]
    assert early is None, early
    return [t for t, _ in got], [m for _, m in got], repaired, messages


# --- the tests ----------------------------------------------------------------------------------------------------


def test_the_files_reproduce_the_report(files):
    """What a naive reader sees: OpenCV's last POS_MSEC falls back (0 ms) in an AVI with B-frames, PyAV's frame pts
    of packed B-frames are permuted, and the muxed MP4's last pts repeats in both."""
    for name in CLEAN:
        assert len(cv_loop(files[name])) == len(av_pts(files[name])) == N, name
    ms = [m for m, _ in cv_loop(files["b-frames.avi"])]
    assert not_increasing(ms) == 1 and ms[-1] == 0.0
    pts = av_pts(files["packed.avi"])
    assert pts != sorted(pts) and sorted(pts) == list(range(1, N + 1))
    ms = [m for m, _ in cv_loop(files["repeated-last.mp4"])]
    assert ms[-1] == ms[-2] and not_increasing(ms) == 1
    assert not_increasing(av_pts(files["repeated-last.mp4"])) == 1


@pytest.mark.parametrize("name", CLEAN)
@pytest.mark.parametrize("backend", BACKENDS)
def test_every_frame_in_order(files, name, backend):
    ts, means, repaired, messages = read(files[name], backend)
    assert len(ts) == len(cv_loop(files[name])) == len(av_pts(files[name])) == N
    assert all(type(t) is int for t in ts) and np.all(np.diff(ts) > 0)
    np.testing.assert_allclose(np.diff(ts), 1e9 / FPS, atol=1)  # a repaired frame is one frame interval on
    assert np.all(np.diff(means) > 0)  # pictures in presentation order
    assert len(messages) == (1 if repaired else 0)
    if repaired:
        assert f"{repaired} of the {N} {REPAIRED}" in messages[0] and "frame rate (30 fps)" in messages[0]
    if backend == "opencv":  # exactly the POS_MSEC values that do not increase are repaired
        assert repaired == not_increasing([m for m, _ in cv_loop(files[name])])
    if name == "b-frames.mp4":
        assert repaired == 0 and ts == [round(i * 1e9 / FPS) for i in range(N)]


@pytest.mark.parametrize("name", CLEAN)
def test_backends_agree(files, name):
    assert read(files[name], "opencv")[0] == read(files[name], "pyav")[0]


@pytest.mark.parametrize("backend", BACKENDS)
def test_selection_gets_the_full_pass_times(files, backend):
    """start/stop/step on a file with a repaired last frame: the frames' times are those of the whole pass (the
    repair is counted from the container's first frame, whatever the selection)."""
    path = files["b-frames.avi"]
    full = read(path, backend)[0]
    for start, step in ((0, 7), (50, 3), (59, 1)):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RelvisWarning)
            with VideoSource(path, backend, start=start, step=step) as s:
                got = [(i, t) for i, t, _ in s.iter_indexed()]
        assert got == [(i, full[i]) for i in range(start, N, step)]


@pytest.mark.parametrize("name, keep", [("b-frames.avi", 0.6), ("faststart.mp4", 0.6)])
@pytest.mark.parametrize("backend", BACKENDS)
def test_cut_file_ends_early(files, tmp_path, name, keep, backend):
    """A file cut short (an indexed MP4, an AVI whose index is lost): the frames before the cut, then ended_early."""
    data = Path(files[name]).read_bytes()
    cut = tmp_path / name
    cut.write_bytes(data[: int(len(data) * keep)])
    n = len(cv_loop(str(cut)))
    assert 5 < n < N
    full = read(files[name], backend)[0]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RelvisWarning)
        with VideoSource(cut, backend) as s:
            ts = [t for t, _ in s]
            early = s.ended_early
    assert len(ts) == n and np.all(np.diff(ts) > 0) and ts == full[:n]
    assert early is not None and f"ended early, after {n} frames; the container reports {N}" in early
    assert early in [str(w.message) for w in caught]


@pytest.mark.parametrize("backend", BACKENDS)
def test_cli_run_exits_0(files, tmp_path, backend):
    """The report, end to end: `relvis run` on the packed B-frame AVI writes every frame and exits 0."""
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "relvis_warp.cli", "run", files["packed.avi"], "--out", str(out),
                        "--device", "cpu", "--backend", backend, "--quiet"], capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, p.stderr
    assert "Traceback" not in p.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["frames"] == N and s["stopped"] == "end of stream"
    assert all("did not increase" in w for w in s["warnings"])
