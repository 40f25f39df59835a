"""The relvis CLI, as a user runs it: exit codes, one readable line on stderr, partial output that stays valid."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import DATA

WALK = os.path.join(DATA, "phone-walk")
HAVE_WALK = os.path.exists(os.path.join(WALK, "video.mp4"))
pq = pytest.importorskip("pyarrow.parquet")


def relvis(*args, timeout=600, **kw):
    return subprocess.run([sys.executable, "-m", "relvis_warp.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, **kw)


def one_line_error(p):
    err = p.stderr.strip()
    assert "Traceback" not in p.stderr, p.stderr
    assert err.startswith("relvis: "), p.stderr
    return err


def rows(out):
    return pq.read_table(os.path.join(out, "frames.parquet")).num_rows


def test_demo(tmp_path):
    out = tmp_path / "demo"
    t = time.perf_counter()
    p = relvis("demo", "--out", out, "--device", "cpu")
    took = time.perf_counter() - t
    assert p.returncode == 0, p.stderr
    assert p.stderr.strip() == ""  # no progress bar when stderr is not a terminal
    assert "frames" in p.stdout
    for f in ("frames.parquet", "summary.json", "histograms.png", "snapshot.png"):
        assert (out / f).exists(), f
    s = json.loads((out / "summary.json").read_text())
    assert s["frames"] == 120 and s["stopped"] == "end of stream"
    assert rows(out) == 120
    print(f"\nrelvis demo: {took:.1f} s wall (including start-up) on this machine")


def test_missing_and_unreadable_files(tmp_path):
    p = relvis("run", tmp_path / "nope.mp4", "--out", tmp_path / "o")
    assert p.returncode == 2 and "nope.mp4" in one_line_error(p)
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(os.urandom(4096))
    p = relvis("run", bad, "--out", tmp_path / "o")
    assert p.returncode == 2 and "bad.mp4" in one_line_error(p)
    p = relvis("info", tmp_path / "nope.mp4")
    assert p.returncode == 2 and "nope.mp4" in one_line_error(p)


def test_bad_arguments(tmp_path):
    p = relvis("demo", "--out", tmp_path / "o", "--size", "big")
    assert p.returncode == 2 and "--size" in one_line_error(p)
    p = relvis("demo", "--out", tmp_path / "o", "--maps", "accel,sonar")
    assert p.returncode == 2 and "sonar" in one_line_error(p)
    p = relvis("demo", "--out", tmp_path / "o", "--k", "0")
    assert p.returncode == 2 and "--k" in one_line_error(p)


def test_unwritable_output(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    p = relvis("demo", "--out", f / "sub", "--frames", "3")
    assert p.returncode == 2 and "cannot be written" in one_line_error(p)


@pytest.mark.skipif(not HAVE_WALK, reason="no ../shared/data")
class TestPhoneWalk:
    def test_imu_formats_auto_and_csv_columns(self, tmp_path):
        """The default --imu-format auto reads the phone log; csv takes its columns from --imu-columns and gives
        the same records; csv without them is one line and exit 2."""
        base = ["run", f"{WALK}/video.mp4", "--imu", f"{WALK}/imu.csv", "--frames-csv", f"{WALK}/frames.csv",
                "--max-frames", "4", "--device", "cpu", "--no-plots"]
        p = relvis(*base, "--out", tmp_path / "auto")
        assert p.returncode == 0, p.stderr
        cols = ("t=timestamp_ns,gyro_x=gyro_x_rad_s,gyro_y=gyro_y_rad_s,gyro_z=gyro_z_rad_s,accel_x=accel_x_m_s2,"
                "accel_y=accel_y_m_s2,accel_z=accel_z_m_s2")
        p = relvis(*base, "--imu-format", "csv", "--imu-columns", cols, "--out", tmp_path / "csv")
        assert p.returncode == 0, p.stderr
        a = pq.read_table(tmp_path / "auto" / "frames.parquet").to_pydict()
        b = pq.read_table(tmp_path / "csv" / "frames.parquet").to_pydict()
        assert a["lam_accel_x"] == b["lam_accel_x"] and a["lam_gyro_z"] == b["lam_gyro_z"]
        p = relvis(*base, "--imu-format", "csv", "--out", tmp_path / "bad")
        assert p.returncode == 2 and "--imu-columns" in one_line_error(p)

    def test_end_to_end(self, tmp_path):
        out = tmp_path / "walk"
        p = relvis("run", f"{WALK}/video.mp4", "--imu", f"{WALK}/imu.csv", "--imu-format", "phone",
                   "--frames-csv", f"{WALK}/frames.csv", "--out", out, "--device", "cpu")
        assert p.returncode == 0, p.stderr
        s = json.loads((out / "summary.json").read_text())
        # the container holds 635 frames, the log 633: every logged frame is aligned to the IMU
        assert s["frames"] == 633 and s["alignment"] == {"in_range": 633, "outside": 0, "gaps": 0}
        t = pq.read_table(out / "frames.parquet").to_pydict()
        assert t["frame"] == list(range(633)) and all(t["imu_in_range"])
        assert any("2 of the 635 frames" in w for w in s["warnings"])
        assert s["axes"][:6] == ["accel_x", "accel_y", "accel_z", "gyro_x", "gyro_y", "gyro_z"]

    def test_truncated_video(self, tmp_path):
        # a file cut in half loses its index (moov at the end): it cannot be opened at all
        half = tmp_path / "half.mp4"
        data = Path(f"{WALK}/video.mp4").read_bytes()
        half.write_bytes(data[: len(data) // 2])
        p = relvis("run", half, "--out", tmp_path / "o")
        assert p.returncode == 2 and "half.mp4" in one_line_error(p)

    def test_truncated_but_indexed_video_keeps_frames_before_the_cut(self, tmp_path):
        from test_video import faststart  # the index moved to the front, then the file cut

        cut = tmp_path / "cut.mp4"
        data = faststart(Path(f"{WALK}/video.mp4").read_bytes())
        cut.write_bytes(data[: len(data) // 2])
        p = relvis("run", cut, "--out", tmp_path / "o", "--device", "cpu")
        assert p.returncode == 3, p.stderr
        assert "ended early" in one_line_error(p)
        n = rows(tmp_path / "o")
        assert 0 < n < 635
        s = json.loads((tmp_path / "o" / "summary.json").read_text())
        assert s["frames"] == n and s["stopped"] == "truncated"

    def test_imu_problems(self, tmp_path):
        good = Path(f"{WALK}/imu.csv").read_text().splitlines()
        missing = tmp_path / "missing.csv"
        missing.write_text("\n".join([",".join(good[0].split(",")[:4])] + [",".join(r.split(",")[:4])
                                                                        for r in good[1:50]]) + "\n")
        base = ["run", f"{WALK}/video.mp4", "--frames-csv", f"{WALK}/frames.csv", "--max-frames", "3", "--device",
                "cpu", "--imu-format", "phone"]
        p = relvis(*base, "--imu", missing, "--out", tmp_path / "a")
        assert p.returncode == 2 and "missing.csv" in one_line_error(p) and "accel" in p.stderr
        cells = tmp_path / "cells.csv"
        cells.write_text("\n".join(good[:10] + [good[10].replace(good[10].split(",")[2], "abc")] + good[11:]) + "\n")
        p = relvis(*base, "--imu", cells, "--out", tmp_path / "b")
        assert p.returncode == 2 and "cells.csv:11" in one_line_error(p) and "abc" in p.stderr
        # an IMU log an hour later than the video: no overlap
        late = tmp_path / "late.csv"
        late.write_text("\n".join([good[0]] + [str(int(r.split(",")[0]) + 3600 * 10**9) + "," +
                                               r.split(",", 1)[1] for r in good[1:]]) + "\n")
        p = relvis(*base, "--imu", late, "--out", tmp_path / "c")
        assert p.returncode == 2 and "overlap" in one_line_error(p)

    def test_sigint_leaves_a_readable_parquet(self, tmp_path):
        out = tmp_path / "o"
        proc = subprocess.Popen([sys.executable, "-m", "relvis_warp.cli", "run", f"{WALK}/video.mp4", "--out",
                                 str(out), "--device", "cpu"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)
        deadline = time.time() + 120
        while not (out / "frames.parquet.partial").exists() and time.time() < deadline:
            time.sleep(0.2)
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 130, err
        assert "Traceback" not in err and "interrupted" in err
        n = rows(out)
        s = json.loads((out / "summary.json").read_text())
        assert s["interrupted"] and s["frames"] == n and 0 < n < 635


def test_no_frames_video(tmp_path):
    cv2 = pytest.importorskip("cv2")
    empty = tmp_path / "empty.avi"
    w = cv2.VideoWriter(str(empty), cv2.VideoWriter_fourcc(*"MJPG"), 10, (32, 24))
    w.release()
    if not empty.exists():
        shutil.copy(os.devnull, empty)
    p = relvis("run", empty, "--out", tmp_path / "o")
    assert p.returncode == 2 and "empty.avi" in one_line_error(p)


def test_size_change_mid_stream_keeps_frames_before(tmp_path):
    from test_video import write_sequence

    root = write_sequence(tmp_path / "seq", [(24, 32, 3)] * 5 + [(24, 40, 3)] + [(24, 32, 3)] * 2)
    p = relvis("run", root, "--out", tmp_path / "o", "--device", "cpu")
    assert p.returncode == 3, p.stderr
    err = one_line_error(p)
    assert "(24, 32, 3)" in err and "(24, 40, 3)" in err
    assert rows(tmp_path / "o") == 5


@pytest.mark.skipif(not HAVE_WALK, reason="no ../shared/data")
def test_imu_repairs_are_one_line_warnings(tmp_path):
    lines = Path(f"{WALK}/imu.csv").read_text().splitlines()
    rows_ = lines[1:]
    rows_[5] = rows_[5].split(",")[0] + ",nan,nan,nan,nan,nan,nan"  # a NaN row: dropped
    rows_[9], rows_[10] = rows_[10], rows_[9]  # out of order: sorted
    rows_.insert(20, rows_[20])  # a duplicate timestamp: the first kept
    bad = tmp_path / "imu.csv"
    bad.write_text("\n".join([lines[0]] + rows_) + "\n")
    p = relvis("run", f"{WALK}/video.mp4", "--imu", bad, "--frames-csv", f"{WALK}/frames.csv", "--max-frames", "4",
               "--device", "cpu", "--out", tmp_path / "o", "--no-plots")
    assert p.returncode == 0, p.stderr
    warns = [w for w in p.stderr.strip().splitlines() if w]
    assert warns and all(w.startswith("relvis: warning: ") for w in warns), p.stderr
    text = p.stderr.lower()
    assert "non-finite" in text and "sorted" in text and "repeat an earlier timestamp" in text
    assert rows(tmp_path / "o") == 4


def test_bench_quick_json(tmp_path):
    out = tmp_path / "b.jsonl"
    p = relvis("bench", "--quick", "--device", "cpu", "--kernels", "boost,histogram", "--json", out)
    assert p.returncode == 0, p.stderr
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    need = {"kernel", "size", "device", "seconds", "bytes", "gbps", "ceiling_gbps", "pct_of_ceiling", "baseline",
            "ratio", "card", "driver", "warp", "commit"}
    assert rows and all(need <= set(r) for r in rows)
    assert {r["kernel"] for r in rows} >= {"boost", "histogram"}
    p = relvis("bench", "--quick", "--device", "cpu", "--kernels", "boots")
    assert p.returncode == 2 and "boots" in one_line_error(p)


def test_bench_help_lists_its_options():
    """``relvis bench --help`` is the bench package's own parser, wired in by the CLI (which bench never imports)."""
    p = relvis("bench", "--help")
    assert p.returncode == 0 and p.stdout.startswith("usage: relvis bench ")
    for opt in ("--device", "--quick", "--sizes", "--repeats", "--kernels", "--dtype", "--json", "--no-graph",
                "--no-baseline"):
        assert opt in p.stdout, opt


def tiny_video(path, w=1, h=1, n=3):
    cv2 = pytest.importorskip("cv2")
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (w, h))
    import numpy as np

    for i in range(n):
        vw.write(np.full((h, w, 3), 40 * i % 256, np.uint8))
    vw.release()
    if not path.exists() or path.stat().st_size == 0:
        pytest.skip("OpenCV could not write a tiny MJPG AVI here")
    return path


def test_every_failure_is_recorded(tmp_path):
    """Each case: its exit code, one line, and (where the run began) a true summary.json."""
    video = tiny_video(tmp_path / "v.avi", 640, 480, 5)
    cases = [
        (["--k", "100000"], 2, "k = 100000 needs"),  # 92 GB of window for 640x480: refused before any allocation
        (["--max-frames", "0"], 2, "--max-frames must be >= 1"),
        (["--max-frames", "-4"], 2, "--max-frames must be >= 1"),
        (["--time-shift-ns", str(2**64)], 2, "shift_ns"),
        (["--delta", "nan"], 2, "delta"),
        (["--device", "tpu:0"], 2, "device"),
    ]
    for i, (extra, code, msg) in enumerate(cases):
        out = tmp_path / f"o{i}"
        p = relvis("run", video, "--out", out, *extra)
        assert p.returncode == code and msg in one_line_error(p), (extra, p.stderr)
        if (out / "summary.json").exists():  # a run that began says how it ended, listing files that exist
            s = json.loads((out / "summary.json").read_text())
            assert s["stopped"] == "error" and msg.split()[0] in s["error"]
            assert all((out / f).exists() for f in s["outputs"])


def test_features_on_a_frame_too_small_for_the_detector(tmp_path):
    video = tiny_video(tmp_path / "v.avi", 1, 1, 3)
    out = tmp_path / "o"
    p = relvis("run", video, "--out", out, "--features", "orb,brisk,fast", "--device", "cpu", "--no-plots")
    assert p.returncode == 0, p.stderr
    t = pq.read_table(out / "frames.parquet").to_pydict()
    assert t["orb_count"] == [0, 0, 0] and t["brisk_count"] == [0, 0, 0] and t["fast_count"] == [0, 0, 0]


def test_correspondence_when_the_first_batch_has_no_vanishing_point(tmp_path):
    video = tiny_video(tmp_path / "v.avi", 64, 48, 40)  # flat frames: never a vanishing point
    out = tmp_path / "o"
    p = relvis("run", video, "--out", out, "--correspondence", "--device", "cpu", "--no-plots")
    assert p.returncode == 0, p.stderr
    schema = pq.read_schema(out / "frames.parquet")
    assert str(schema.field("vp_x").type) == "double" and schema.field("vp_x").nullable
    t = pq.read_table(out / "frames.parquet").to_pydict()
    assert t["vp_found"] == [False] * 40 and t["vp_x"] == [None] * 40


def test_missing_decoder_extra_is_one_line(tmp_path):
    video = tiny_video(tmp_path / "v.avi", 64, 48, 3)
    # a PyAV that cannot be imported, whatever is installed
    block = tmp_path / "block"
    block.mkdir()
    (block / "av.py").write_text("raise ImportError('No module named av')\n")
    env = {**os.environ, "PYTHONPATH": f"{block}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    p = relvis("run", video, "--out", tmp_path / "o", "--backend", "pyav", env=env)
    assert p.returncode == 2 and "relvis-warp[video]" in one_line_error(p) or "pip install" in p.stderr, p.stderr
