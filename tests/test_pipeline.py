"""The streaming pipeline on in-memory sources: records, batching, partial output on every kind of stop."""

import json
import os
from types import SimpleNamespace

import numpy as np
import pytest

from relvis_warp import frames as F
from relvis_warp.errors import InputError
from relvis_warp.pipeline import Pipeline, PipelineConfig

pq = pytest.importorskip("pyarrow.parquet")


def stream(rng, n, shape=(36, 48, 3), dt=33_333_333):
    return [(i * dt, rng.integers(0, 256, size=shape, dtype=np.uint8)) for i in range(n)]


def fake_imu(t0, t1, rate=200.0, rng=None):
    t = np.arange(t0, t1, int(1e9 / rate), dtype=np.int64)
    r = rng or np.random.default_rng(0)
    return SimpleNamespace(t_ns=t, accel=r.normal(size=(len(t), 3)) + [0, 0, 9.81], gyro=r.normal(size=(len(t), 3)),
                           mag=None, provenance={"format": "fake"})


def read(out):
    with open(os.path.join(out, "summary.json")) as f:
        summary = json.load(f)
    return pq.read_table(os.path.join(out, "frames.parquet")).to_pydict(), summary


def test_records_match_the_frame_pass(tmp_path, device, rng):
    src = stream(rng, 37)
    imu = fake_imu(-10_000_000, 40 * 33_333_333)
    cfg = PipelineConfig(out=str(tmp_path), k=3, batch=8, device=device, progress=False, plots=False)
    s = Pipeline(cfg).run(src, imu)
    assert s.frames == 37 and s.stopped == "end of stream" and s.error is None
    rec, summ = read(tmp_path)
    assert rec["frame"] == list(range(37)) and summ["frames"] == 37
    assert s.axes == ["accel_x", "accel_y", "accel_z", "gyro_x", "gyro_y", "gyro_z", "time"]
    # the same stream through FramePass directly, with the same aligned samples
    fp = F.FramePass(src[0][1].shape, 3, n_maps=7, device=device)
    for n, (ts, fr) in enumerate(src):
        vals = [np.interp(ts, imu.t_ns, imu.accel[:, i]) for i in range(3)]
        vals += [np.interp(ts, imu.t_ns, imu.gyro[:, i]) for i in range(3)]
        vals.append((ts - src[0][0]) / 1e9 + 1.0)
        fp.update(fr, vals)
        r = fp.results()
        for c, ch in enumerate("bgr"):
            assert rec[f"peak_{ch}"][n] == r["hist"][c].argmax()
            assert rec[f"n_peak_{ch}"][n] == r["hist_N"][c].argmax()
        for a, name in enumerate(s.axes):
            assert rec[f"lam_{name}"][n] == pytest.approx(r["lam"][a], rel=1e-12, abs=1e-12)
            assert rec[f"green_{name}"][n] == pytest.approx(r["green_ratio"][a], abs=0)
            assert rec[f"map_peak_{name}_g"][n] == r["map_hist"][a, 1].argmax()
        assert rec["k"][n] == min(n + 1, 3)
        assert rec["imu_in_range"][n]


def test_no_imu_uses_time_only(tmp_path, rng):
    s = Pipeline(PipelineConfig(out=str(tmp_path), device="cpu", progress=False)).run(stream(rng, 5))
    assert s.axes == ["time"] and s.frames == 5
    assert "frames.parquet" in s.outputs and "histograms.png" in s.outputs and "snapshot.png" in s.outputs


def test_imu_outside_the_video_is_flagged_not_extrapolated(tmp_path, rng):
    imu = fake_imu(10 * 33_333_333, 20 * 33_333_333)
    s = Pipeline(PipelineConfig(out=str(tmp_path), device="cpu", progress=False, plots=False)).run(
        stream(rng, 30), imu)
    rec, summ = read(tmp_path)
    inside = np.array(rec["imu_in_range"])
    assert inside.sum() == 10 and summ["alignment"]["outside"] == 20  # the log ends just before frame 20
    assert s.frames == 30


def test_size_change_mid_stream_keeps_frames_before(tmp_path, rng):
    src = stream(rng, 10)
    src[6] = (src[6][0], np.zeros((36, 50, 3), np.uint8))
    s = Pipeline(PipelineConfig(out=str(tmp_path), device="cpu", progress=False, batch=4)).run(src)
    assert s.frames == 6 and s.stopped == "error"
    assert "size changed mid-stream from (36, 48, 3) to (36, 50, 3)" in s.error
    rec, summ = read(tmp_path)
    assert rec["frame"] == list(range(6)) and summ["error"] == s.error


def test_source_error_mid_stream_keeps_frames_before(tmp_path, rng):
    frames = stream(rng, 9)

    def broken():
        yield from frames
        raise InputError("decoder gave up", path="clip.mp4")

    s = Pipeline(PipelineConfig(out=str(tmp_path), device="cpu", progress=False, batch=4)).run(broken())
    assert s.frames == 9 and s.stopped == "error" and "clip.mp4: decoder gave up" in s.error
    assert read(tmp_path)[0]["frame"] == list(range(9))


def test_interrupt_keeps_a_readable_parquet(tmp_path, rng):
    frames = stream(rng, 12)

    def interrupted():
        yield from frames
        raise KeyboardInterrupt

    s = Pipeline(PipelineConfig(out=str(tmp_path), device="cpu", progress=False, batch=5)).run(interrupted())
    assert s.interrupted and s.frames == 12
    rec, summ = read(tmp_path)
    assert rec["frame"] == list(range(12)) and summ["interrupted"]


def test_max_frames_and_empty_stream(tmp_path, rng):
    s = Pipeline(PipelineConfig(out=str(tmp_path / "a"), device="cpu", progress=False, max_frames=4)).run(
        stream(rng, 10))
    assert s.frames == 4
    s = Pipeline(PipelineConfig(out=str(tmp_path / "b"), device="cpu", progress=False)).run([])
    assert s.frames == 0
    assert json.loads((tmp_path / "b" / "summary.json").read_text())["frames"] == 0


def test_unwritable_output(tmp_path, rng):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(InputError, match="output directory .* cannot be written"):
        Pipeline(PipelineConfig(out=str(blocker / "sub"), device="cpu")).run(stream(rng, 2))


def test_bad_config():
    with pytest.raises(InputError, match="maps: unknown sensor group"):
        PipelineConfig(out="x", maps=("accel", "sonar"))
    with pytest.raises(InputError, match="batch must be an integer >= 1"):
        PipelineConfig(out="x", batch=0)


@pytest.mark.parametrize("kw, msg", [
    ({"delta": 0}, "delta must be a positive finite"), ({"delta": -1.0}, "delta"), ({"delta": float("nan")}, "delta"),
    ({"delta": float("inf")}, "delta"), ({"k": 0}, "k must be an integer >= 1"), ({"max_frames": 0}, "max_frames"),
    ({"max_frames": -3}, "max_frames"), ({"shift_ns": 2**63}, "shift_ns"), ({"fast_threshold": 256}, "fast_thr"),
    ({"zero": "nope"}, "zero"), ({"out_of_range": "nope"}, "out_of_range"), ({"display": "nope"}, "display")])
def test_every_setting_is_checked_before_work(kw, msg):
    with pytest.raises(InputError, match=msg):
        PipelineConfig(out="x", **kw)


def test_imu_gap_longer_than_a_frame_is_flagged(tmp_path, rng):
    imu = fake_imu(-10_000_000, 30 * 33_333_333)
    keep = (imu.t_ns < 10 * 33_333_333) | (imu.t_ns > 14 * 33_333_333)  # a 130 ms hole
    imu = SimpleNamespace(t_ns=imu.t_ns[keep], accel=imu.accel[keep], gyro=imu.gyro[keep], mag=None, provenance={})
    s = Pipeline(PipelineConfig(out=str(tmp_path), device="cpu", progress=False, plots=False)).run(
        stream(rng, 25), imu)
    rec, summ = read(tmp_path)
    gaps = [i for i, g in enumerate(rec["imu_gap"]) if g]
    assert gaps and set(gaps) <= set(range(10, 16)) and summ["alignment"]["gaps"] == len(gaps)
    assert any("IMU gap" in w for w in s.warnings)


def test_what_the_pipeline_reads_from_a_frame_source(tmp_path, rng):
    """A FrameSource's info and its timestamps known before decoding are used; any other iterable is a plain stream
    of (timestamp_ns, frame), whatever attributes it has."""
    from relvis_warp.io import MemorySource, with_frame_timestamps

    frames = np.stack([f for _, f in stream(rng, 6)])
    src = with_frame_timestamps(MemorySource(frames), (np.arange(6), 5_000_000_000 + 33_333_333 * np.arange(6)))
    cfg = dict(device="cpu", progress=False, plots=False)
    imu = fake_imu(0, 10 * 33_333_333)  # on the container's clock, not the frames CSV's: no overlap
    with pytest.raises(InputError, match="does not overlap"):  # found from timestamps_ns, before any frame
        Pipeline(PipelineConfig(out=str(tmp_path / "a"), **cfg)).run(src, imu)
    s = Pipeline(PipelineConfig(out=str(tmp_path / "b"), **cfg)).run(src)
    assert s.source["kind"] == "RetimedSource(MemorySource)" and s.source["width"] == 48 and s.frames == 6

    class Plain(list):
        width, height, timestamps_ns, device_frames = 1, 1, np.zeros(0, np.int64), True

    s = Pipeline(PipelineConfig(out=str(tmp_path / "c"), **cfg)).run(Plain(stream(rng, 3)))
    assert s.source == {"kind": "Plain"} and s.frames == 3


def test_features_and_correspondence_in_the_records(tmp_path):
    from relvis_warp.corners import fast
    from relvis_warp.io.synthetic import SyntheticScene

    scene = SyntheticScene(width=320, height=180, n_frames=6, device="cpu")
    frames = [(t, f) for t, f in scene.source()]
    cfg = PipelineConfig(out=str(tmp_path), device="cpu", progress=False, features=("fast", "orb"),
                         correspondence=True, k=2)
    s = Pipeline(cfg).run(frames)
    rec, summ = read(tmp_path)
    for n, (_, f) in enumerate(frames):
        _, found = fast(f, 20, True, device="cpu")
        assert rec["fast_count"][n] == found  # on the device, no host round trip, same as the functional API
        assert rec["orb_count"][n] >= 0
    assert rec["vp_found"][0] is False and rec["vp_reason"][0] == "no earlier frame yet"
    from relvis_warp.correspondence import REASONS, match_features, vanishing_point
    from relvis_warp.features import to_gray

    for n in range(1, len(frames)):  # each row is the functional API's answer for that pair
        want = vanishing_point(match_features(to_gray(frames[n - 1][1]), to_gray(frames[n][1]))).as_record()
        for key, v in want.items():
            if key != "vp_reason" or v:  # a found point's empty reason is stored as null
                assert rec[key][n] == v, key
        assert rec["vp_found"][n] or rec["vp_reason"][n].split(":")[0] in REASONS
    assert all((x is None) == (not f) for x, f in zip(rec["vp_x"], rec["vp_found"], strict=True))
    assert not any(isinstance(v, float) and np.isnan(v) for v in rec["vp_residual_px"] if v is not None)
    assert rec["fast_count_nk"][0] == 0  # N_2 of a single frame is black
    assert {"feature_density.png", "correspondence.png"} <= set(s.outputs)
    assert summ["feature_density"]["detectors"] == ["fast", "orb"]


def test_no_vanishing_point_is_a_record_not_a_crash(tmp_path):
    still = np.full((40, 60, 3), 90, np.uint8)
    cfg = PipelineConfig(out=str(tmp_path), device="cpu", progress=False, correspondence=True, plots=False)
    s = Pipeline(cfg).run([(i * 33_333_333, still) for i in range(4)])
    rec, _ = read(tmp_path)
    assert s.frames == 4 and rec["vp_found"] == [False] * 4 and rec["vp_x"] == [None] * 4
    with pytest.raises(InputError, match="features: unknown detector"):
        PipelineConfig(out="x", features=("harris",))


@pytest.mark.cuda
def test_cuda_run_equals_cpu_and_launches_no_cpu_kernel(tmp_path, rng, monkeypatch):
    """On a CUDA device every kernel of a run (stage, FAST, snapshot maps, feature density) runs on the GPU, and the
    records equal the CPU run's, column for column."""
    import warp as wp

    if not wp.is_cuda_available():
        pytest.skip("needs a CUDA device")
    src = stream(rng, 21)
    imu = fake_imu(-10_000_000, 40 * 33_333_333)
    recs = {}
    for dev in ("cpu", "cuda:0"):
        if dev == "cpu" and not wp.is_cpu_available():
            continue
        cpu_launches = []
        for name in ("launch", "launch_tiled"):
            real = getattr(wp, name)

            def spy(kernel, *a, _real=real, _log=cpu_launches, **kw):
                d = kw.get("device")
                if d is not None and wp.get_device(d).is_cpu:
                    _log.append(getattr(kernel, "key", kernel))
                return _real(kernel, *a, **kw)

            monkeypatch.setattr(wp, name, spy)
        out = tmp_path / dev.replace(":", "")
        cfg = PipelineConfig(out=str(out), k=3, batch=8, device=dev, progress=False, features=("fast",))
        s = Pipeline(cfg).run([(t, wp.array(f, dtype=wp.uint8, device=dev)) for t, f in src], imu)
        monkeypatch.undo()
        assert s.frames == 21 and s.error is None, s.error
        recs[dev] = read(out)[0]
        if dev != "cpu":
            assert cpu_launches == [], cpu_launches
    if "cpu" in recs:
        for key, v in recs["cpu"].items():
            assert recs["cuda:0"][key] == pytest.approx(v, rel=1e-12, abs=0) if key.startswith("lam") else \
                recs["cuda:0"][key] == v, key


def test_an_internal_error_is_recorded_as_one(tmp_path, rng, monkeypatch):
    """A bug mid-stream propagates (the CLI shows its traceback, exit 1) and summary.json says so, listing only
    files that exist; the frames before are in a readable frames.parquet."""
    from relvis_warp.stream import FrameStream

    real = FrameStream.step
    calls = {"n": 0}

    def step(self, *a, **kw):
        calls["n"] += 1
        if calls["n"] == 40:
            raise RuntimeError("boom")
        return real(self, *a, **kw)

    monkeypatch.setattr(FrameStream, "step", step)
    cfg = PipelineConfig(out=str(tmp_path), batch=8, device="cpu", progress=False, plots=False)
    with pytest.raises(RuntimeError, match="boom"):
        Pipeline(cfg).run(stream(rng, 60))
    rec, summ = read(tmp_path)
    assert summ["stopped"] == "error" and summ["error"] == "internal error: RuntimeError: boom"
    assert summ["frames"] == 39 and len(rec["frame"]) == 39
    assert all(os.path.exists(os.path.join(tmp_path, f)) for f in summ["outputs"])
    assert not os.path.exists(os.path.join(tmp_path, ".relvis.lock"))
