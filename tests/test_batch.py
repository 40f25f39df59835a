"""relvis batch: many videos on a local Ray (2 CPUs) into one hive dataset, nothing lost, nothing redone.

One Ray cluster serves the module; each batch builds its own actor pool on it. The CLI test starts its own local
Ray in a subprocess, as a user's ``relvis batch`` does.
"""

import os
import subprocess
import sys
import warnings

import numpy as np
import pytest
from conftest import DATA

ray = pytest.importorskip("ray", reason="Ray Data is the scale extra")
pytest.importorskip("ray.data")
pa = pytest.importorskip("pyarrow")
pds = pytest.importorskip("pyarrow.dataset")
pq = pytest.importorskip("pyarrow.parquet")
cv2 = pytest.importorskip("cv2")

from relvis_warp.batch import (  # noqa: E402
    batch_id,
    open_dataset,
    part_path,
    read_videos,
    resolve_inputs,
    run_batch,
)
from relvis_warp.batch.runner import FAULT_ENV  # noqa: E402
from relvis_warp.errors import InputError  # noqa: E402
from relvis_warp.pipeline import PipelineConfig, run_video  # noqa: E402

WALK = os.path.join(DATA, "phone-walk")
HAVE_WALK = os.path.exists(os.path.join(WALK, "video.mp4"))
CFG = dict(device="cpu", plots=False, progress=False)
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def cluster():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def write_clip(path, n, seed, size=(160, 120)):
    """A short MJPG clip: a moving bright disc over a seeded colour ramp."""
    w, h = size
    rng = np.random.default_rng(seed)
    base = rng.integers(0, 160, size=3)
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, (w, h))
    assert vw.isOpened()
    for f in range(n):
        img = np.empty((h, w, 3), np.uint8)
        img[:] = (base + f * 3) % 256
        cv2.circle(img, (10 + (f * 5) % (w - 20), h // 2), 9, (255, 255, 255), -1)
        vw.write(img)
    vw.release()


@pytest.fixture(scope="module")
def videos(tmp_path_factory):
    d = tmp_path_factory.mktemp("videos")
    clips = []
    for i in range(6):
        p = d / f"clip{i}.avi"
        write_clip(p, 20 + 4 * i, seed=i)
        clips.append(str(p))
    bad = d / "corrupt.mp4"
    bad.write_bytes(np.random.default_rng(9).integers(0, 256, 4096, dtype=np.uint8).tobytes())
    return {"dir": d, "clips": clips, "corrupt": str(bad), "missing": str(d / "missing.mp4")}


def config(out, **kw):
    return PipelineConfig(out=str(out), **{**CFG, **kw})


def scan(out):
    """The dataset exactly as the issue reads it back."""
    return pds.dataset(os.path.join(out, "frames"), partitioning="hive").to_table()


# -- inputs -------------------------------------------------------------------------------------------------------

def test_inputs_folders_globs_manifests(videos, tmp_path):
    d = videos["dir"]
    jobs = resolve_inputs([d])
    assert [os.path.basename(j.video) for j in jobs] == ["clip0.avi", "clip1.avi", "clip2.avi", "clip3.avi",
                                                        "clip4.avi", "clip5.avi", "corrupt.mp4"]
    assert [j.video for j in resolve_inputs([d / "clip*.avi", videos["clips"][0]])] == videos["clips"]  # once each
    assert resolve_inputs([videos["missing"]])[0].size is None
    man = tmp_path / "m.csv"
    rel = os.path.relpath(videos["clips"][1], tmp_path)
    man.write_text(f"video,imu,imu_format\n{rel},,\n")
    (job,) = resolve_inputs([man])
    assert job.video == videos["clips"][1] and job.imu is None and job.imu_format == "auto"
    with pytest.raises(InputError, match="matches no file"):
        resolve_inputs([d / "*.nothing"])
    bad = tmp_path / "bad.csv"
    bad.write_text("file\nx.mp4\n")
    with pytest.raises(InputError, match="'video' column") as e:
        resolve_inputs([bad])
    assert "bad.csv" in str(e.value)
    bad.write_text("video,imu_format\nx.mp4,sonar\n")
    with pytest.raises(InputError, match="bad.csv:2: column 'imu_format'.*sonar"):
        resolve_inputs([bad])


def test_ids_always_hold_a_letter():
    """Hive type inference reads an all-digit partition value as an integer (and then clashes with the files'
    string column): every id starts with a letter."""
    ids = {batch_id(f"/videos/{i}.mp4", i) for i in range(2000)}
    assert len(ids) == 2000 and all(i[0] == "v" and len(i) == 17 for i in ids)
    assert batch_id("/a.mp4", 10) == batch_id("/a.mp4", 10) != batch_id("/a.mp4", 11)


# -- the batch ------------------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def first(cluster, videos, tmp_path_factory):
    out = tmp_path_factory.mktemp("batch") / "out"
    jobs = resolve_inputs([*videos["clips"], videos["corrupt"], videos["missing"]])
    res = run_batch(jobs, str(out), config(out), workers=2, retries=1)
    return out, jobs, res


def test_six_done_two_failed_one_dataset(first, videos, tmp_path):
    out, jobs, res = first
    assert res.stopped == "end" and res.processed == 8
    by_path = {r["path"]: r for r in read_videos(out)}
    assert [by_path[c]["status"] for c in videos["clips"]] == ["done"] * 6
    assert "cannot open" in by_path[videos["corrupt"]]["error"] and by_path[videos["corrupt"]]["status"] == "failed"
    assert "no such file" in by_path[videos["missing"]]["error"] and by_path[videos["missing"]]["status"] == "failed"
    assert [by_path[c]["frames"] for c in videos["clips"]] == [20, 24, 28, 32, 36, 40]
    assert all(r["relvis_warp"] and r["warp"] and r["run_id"] == res.run_id for r in by_path.values())

    t = scan(out)
    assert t.schema.field("video_id").type == pa.string()
    assert t.num_rows == sum(range(20, 44, 4))
    keys = list(zip(t.column("video_id").to_pylist(), t.column("frame").to_pylist(), strict=True))
    assert len(set(keys)) == len(keys)  # each frame once
    ids = {j.video: j.video_id for j in jobs}
    assert set(t.column("video_id").to_pylist()) == {ids[c] for c in videos["clips"]}
    assert not os.path.exists(part_path(out, ids[videos["corrupt"]]))

    # the same records as relvis run's path on each video alone, column for column (video_id is the batch's own)
    for clip in videos["clips"]:
        alone = tmp_path / os.path.basename(clip)
        run_video(clip, config(alone))
        want = pq.read_table(alone / "frames.parquet")
        got = t.filter(pds.field("video_id") == ids[clip]).sort_by("frame")
        assert got.column_names == [*want.column_names, "video_id"]
        for name in want.column_names:
            assert got.column(name).to_pylist() == want.column(name).to_pylist(), (clip, name)
    assert (out / "videos" / ids[videos["clips"][0]] / "summary.json").exists()
    assert all(n.startswith("video_id=") for n in os.listdir(out / "frames"))  # nothing else in the dataset


def test_rerun_redoes_nothing_done(first, videos):
    out, jobs, res = first
    before = {r["video_id"]: r for r in read_videos(out)}
    mtimes = {j.video_id: os.stat(part_path(out, j.video_id)).st_mtime_ns for j in jobs
              if before[j.video_id]["status"] == "done"}
    again = run_batch(jobs, str(out), config(out), workers=2, retries=1)
    assert again.processed == 2  # only the two failed inputs are run again
    after = {r["video_id"]: r for r in read_videos(out)}
    for vid, m in mtimes.items():
        assert after[vid]["run_id"] == res.run_id  # the row of the first run, not redone
        assert os.stat(part_path(out, vid)).st_mtime_ns == m
    assert {after[j.video_id]["run_id"] for j in jobs if j.video_id not in mtimes} == {again.run_id}
    assert scan(out).num_rows == sum(range(20, 44, 4))


def test_other_options_redo_the_videos(cluster, videos, tmp_path):
    out = tmp_path / "o"
    jobs = resolve_inputs(videos["clips"][:1])
    run_batch(jobs, str(out), config(out, k=2))
    res = run_batch(jobs, str(out), config(out, k=3))
    assert res.processed == 1 and scan(out).column("k").to_pylist()[-1] == 3


def test_a_killed_worker_is_retried(cluster, videos, tmp_path, monkeypatch):
    clips = videos["clips"][:3]
    victim = os.path.basename(clips[1])
    monkeypatch.setenv(FAULT_ENV, f"{victim}:1")  # dies on its first attempt only
    out = tmp_path / "retry"
    res = run_batch(resolve_inputs(clips), str(out), config(out), workers=2, retries=1)
    rows = {os.path.basename(r["path"]): r for r in res.rows}
    assert rows[victim]["status"] == "done" and rows[victim]["attempts"] == 2
    assert [rows[os.path.basename(c)]["status"] for c in clips] == ["done"] * 3
    assert scan(out).num_rows == 20 + 24 + 28


def test_a_worker_killed_with_no_retries_fails_only_its_video(cluster, videos, tmp_path, monkeypatch):
    clips = videos["clips"][:3]
    victim = os.path.basename(clips[0])
    monkeypatch.setenv(FAULT_ENV, victim)  # dies on every attempt
    out = tmp_path / "noretry"
    res = run_batch(resolve_inputs(clips), str(out), config(out), workers=2, retries=0)
    rows = {os.path.basename(r["path"]): r for r in res.rows}
    assert rows[victim]["status"] == "failed" and "worker process died" in rows[victim]["error"]
    assert rows[victim]["attempts"] == 1
    assert [rows[os.path.basename(c)]["status"] for c in clips[1:]] == ["done", "done"]
    t = scan(out)
    assert t.num_rows == 24 + 28 and rows[victim]["video_id"] not in set(t.column("video_id").to_pylist())
    assert {r["status"] for r in read_videos(out)} == {"done", "failed"}  # videos.parquet is valid and complete


@pytest.mark.skipif(not HAVE_WALK, reason="no ../shared/data (the phone recording)")
def test_manifest_with_imu_matches_relvis_run(cluster, videos, tmp_path):
    man = tmp_path / "manifest.csv"
    rel = os.path.relpath(WALK, tmp_path)
    man.write_text("video,imu,imu_format,frames_csv\n"
                   f"{rel}/video.mp4,{rel}/imu.csv,phone,{rel}/frames.csv\n"
                   f"{os.path.relpath(videos['clips'][0], tmp_path)},,,\n")
    out = tmp_path / "imu"
    jobs = resolve_inputs([man])
    assert jobs[0].imu == os.path.join(str(tmp_path), rel, "imu.csv")
    res = run_batch(jobs, str(out), config(out, max_frames=30), workers=2)
    assert [r["status"] for r in res.rows] == ["done", "done"]
    alone = tmp_path / "alone"
    run_video(f"{WALK}/video.mp4", config(alone, max_frames=30), imu=f"{WALK}/imu.csv", imu_format="phone",
              frames_csv=f"{WALK}/frames.csv")
    want = pq.read_table(alone / "frames.parquet")
    imu_cols = [c for c in want.column_names if c.startswith(("imu_", "lam_", "green_", "map_peak_"))]
    assert any(c.startswith("lam_gyro") for c in imu_cols)
    # videos with and without an IMU log: open_dataset reads the union of their columns
    t = open_dataset(str(out)).to_table()
    got = t.filter(pds.field("video_id") == jobs[0].video_id).sort_by("frame")
    for name in want.column_names:
        assert got.column(name).to_pylist() == want.column(name).to_pylist(), name
    other = t.filter(pds.field("video_id") == jobs[1].video_id)
    assert other.num_rows == 20 and other.column("imu_in_range").null_count == 20


def test_cli_exit_codes_and_one_line_each(videos, tmp_path):
    out = tmp_path / "cli"
    env = {**os.environ, "RELVIS_CPU_THREADS": "1"}
    cmd = [sys.executable, "-m", "relvis_warp.cli", "batch"]
    p = subprocess.run([*cmd, videos["clips"][0], "--out", out, "--workers", "0"], capture_output=True, text=True,
                       env=env, timeout=120)
    assert p.returncode == 2 and p.stderr.strip().startswith("relvis: error: --workers") and "Traceback" not in p.stderr
    p = subprocess.run([*cmd, videos["clips"][0], videos["clips"][1], videos["corrupt"], videos["missing"], "--out",
                        out, "--device", "cpu", "--no-plots", "--workers", "2"],
                       capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 3, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 2 and all(ln.startswith("relvis: failed: ") for ln in lines), p.stderr
    assert {ln.split(": ")[2] for ln in lines} == {videos["corrupt"], videos["missing"]}
    assert "2 done, 2 failed" in p.stdout
    assert scan(out).num_rows == 20 + 24


def test_ctrl_c_keeps_finished_videos_and_a_valid_table(videos, tmp_path):
    """SIGINT once the first video is recorded: exit 130, videos.parquet readable, every done video's partition
    whole and scannable, the rest pending; a rerun then finishes only those."""
    import signal
    import time

    d = tmp_path / "long"
    d.mkdir()
    clips = []
    for i in range(6):
        p = d / f"long{i}.avi"
        write_clip(p, 300, seed=10 + i)
        clips.append(str(p))
    out = tmp_path / "out"
    env = {**os.environ, "RELVIS_CPU_THREADS": "1"}
    cmd = [sys.executable, "-m", "relvis_warp.cli", "batch", *clips, "--out", str(out), "--device", "cpu",
           "--no-plots", "--workers", "1"]
    table = out / "videos.parquet"

    def statuses():
        # one read of the bytes: the writer replaces the file whole, but a reader that opens it twice (metadata,
        # then pages) could straddle a replace
        try:
            return pq.read_table(pa.BufferReader(table.read_bytes())).column("status").to_pylist()
        except FileNotFoundError:
            return []

    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        deadline = time.monotonic() + 240
        while p.poll() is None and time.monotonic() < deadline and "done" not in statuses():
            time.sleep(0.05)
        assert p.poll() is None, "the batch ended before any video was recorded"
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
        p.communicate()
    assert p.returncode == 130, err
    assert "Traceback" not in err
    rows = {r["path"]: r for r in read_videos(out)}
    assert set(rows) == set(clips)
    done = [c for c in clips if rows[c]["status"] == "done"]
    assert 1 <= len(done) < len(clips)
    assert {rows[c]["status"] for c in clips if c not in done} <= {"pending"}
    assert scan(out).num_rows == 300 * len(done)
    mtimes = {c: os.path.getmtime(part_path(out, rows[c]["video_id"])) for c in done}
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    assert {c: os.path.getmtime(part_path(out, rows[c]["video_id"])) for c in done} == mtimes
    assert scan(out).num_rows == 300 * len(clips)
