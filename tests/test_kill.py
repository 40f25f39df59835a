"""A run stopped from outside: SIGINT, SIGTERM and SIGKILL at random points of a real video's run, bad options over
and over. Afterwards every file under its final name is complete and readable, the exit code is the documented one
and summary.json (where present) is true."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import DATA

pq = pytest.importorskip("pyarrow.parquet")
WALK = os.path.join(DATA, "phone-walk")
pytestmark = pytest.mark.skipif(not os.path.exists(os.path.join(WALK, "video.mp4")),
                                reason="needs ../shared/data/phone-walk (the real recording)")
EXPECTED = {signal.SIGINT: 130, signal.SIGTERM: 143}


def cmd(out, frames=90):
    return [sys.executable, "-m", "relvis_warp.cli", "run", os.path.join(WALK, "video.mp4"), "--out", str(out),
            "--imu", os.path.join(WALK, "imu.csv"), "--frames-csv", os.path.join(WALK, "frames.csv"),
            "--max-frames", str(frames), "--device", "cpu", "--quiet"]


def check_folder(out, expect_summary=True):
    """Every final-name file is complete: the Parquet reads, the PNGs have their end chunk, summary.json is valid
    and agrees with the records."""
    names = set(os.listdir(out))
    rows = None
    if "frames.parquet" in names:
        rows = pq.read_table(os.path.join(out, "frames.parquet")).num_rows
    for png in (n for n in names if n.endswith(".png")):
        with open(os.path.join(out, png), "rb") as f:
            assert f.read().endswith(b"IEND\xaeB`\x82"), png
    if "summary.json" in names:
        with open(os.path.join(out, "summary.json")) as f:
            s = json.load(f)
        assert set(s["outputs"]) <= names, (s["outputs"], names)
        if "frames.parquet" in s["outputs"]:
            assert s["frames"] == rows
        return s, rows
    assert not expect_summary, names
    return None, rows


def test_bad_options_exit_2_every_time(tmp_path):
    for i, delta in enumerate(["0", "-1", "nan", "inf"] * 5):
        p = subprocess.run(cmd(tmp_path / f"o{i}")[:-1] + ["--quiet", "--delta", delta], capture_output=True,
                           text=True, timeout=120)
        assert p.returncode == 2, p.stderr
        assert p.stderr.count("\n") == 1 and p.stderr.startswith("relvis: error: delta"), p.stderr
        assert "FATAL" not in p.stderr and "terminate called" not in p.stderr


@pytest.mark.slow
def test_signals_at_random_points(tmp_path):
    rng = np.random.default_rng(20261215)
    prev = tmp_path / "prev"
    p = subprocess.run(cmd(prev, 20), capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    good = pq.read_table(os.path.join(prev, "frames.parquet")).to_pydict()
    for i in range(20):
        sig = [signal.SIGINT, signal.SIGTERM, signal.SIGKILL][i % 3]
        out = prev if sig == signal.SIGKILL else tmp_path / f"o{i}"  # a kill must leave the earlier run intact
        proc = subprocess.Popen(cmd(out), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.time() + 120
        while not os.path.exists(os.path.join(out, ".relvis.lock")) and time.time() < deadline \
                and proc.poll() is None:
            time.sleep(0.05)
        time.sleep(float(rng.uniform(0.0, 4.0)))
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=120)
        rc = proc.returncode
        if sig == signal.SIGKILL:
            assert rc in (-9, 0), (rc, err)
            s, rows = check_folder(out)
            if rc == -9 and s["frames"] != 90:
                # killed before its outputs were in place: the earlier run's files are untouched (a kill after the
                # new run's summary.json, while the process exits, leaves the complete new run instead)
                assert pq.read_table(os.path.join(out, "frames.parquet")).to_pydict() == good
                assert s["frames"] == 20
            continue
        assert rc in (EXPECTED[sig], 0), (sig, rc, err)
        assert "Traceback" not in err and "terminate called" not in err, err
        s, rows = check_folder(out)
        if rc != 0:
            assert s["interrupted"] and s["stopped"] == ("terminated" if sig == signal.SIGTERM else "interrupted")
        assert not os.path.exists(os.path.join(out, ".relvis.lock"))
        assert not [n for n in os.listdir(out) if n.endswith(".partial")]


def test_second_run_into_a_busy_folder_is_refused(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / ".relvis.lock").write_text(f"{os.getppid()}\n")  # a live process holds it
    p = subprocess.run(cmd(out, 3), capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "in use by another run" in p.stderr, p.stderr
    (out / ".relvis.lock").write_text("999999999\n")  # a dead one: taken over
    p = subprocess.run(cmd(out, 3), capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert not (out / ".relvis.lock").exists()
    check_folder(out)


def test_a_new_run_removes_stale_outputs(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "correspondence.png").write_bytes(b"old")
    (out / "frames.parquet.partial").write_bytes(b"cut")
    p = subprocess.run(cmd(out, 3) + ["--no-plots"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert sorted(os.listdir(out)) == ["frames.parquet", "summary.json"]
    s, rows = check_folder(out)
    assert s["outputs"] == ["frames.parquet", "summary.json"] and rows == 3
    schema = pq.read_schema(out / "frames.parquet")
    assert schema.field("lam_time").metadata[b"description"].startswith(b"Eq. 55")
    meta = schema.metadata
    assert meta[b"video_id"] and meta[b"relvis_warp"] and meta[b"warp"] and b"video.mp4" in meta[b"input_path"]
    assert s["versions"]["warp"] == meta[b"warp"].decode()
