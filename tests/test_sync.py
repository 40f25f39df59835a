"""Frame/IMU time alignment (relvis_warp.io.sync): intervals, interpolation, range, gaps, and phone-walk."""

import os

import numpy as np
import pytest
from conftest import DATA

from relvis_warp.errors import InputError, RelvisWarning
from relvis_warp.io import FRAME_REFERENCES, Alignment, ImuLog, align, frame_timestamps_from_csv, read_imu

PHONE_IMU = os.path.join(DATA, "phone-walk", "imu.csv")
PHONE_FRAMES = os.path.join(DATA, "phone-walk", "frames.csv")
needs_phone = pytest.mark.skipif(not (os.path.exists(PHONE_IMU) and os.path.exists(PHONE_FRAMES)),
                                 reason="phone-walk recording absent")

T0 = 159_538_629_079_887  # ns since boot, like phone-walk


def imu_log(rng, n=400, period=9_448_021, jitter=True, t0=T0):
    steps = np.full(n - 1, period, dtype=np.int64)
    if jitter:
        steps += rng.integers(-30_000, 30_000, size=n - 1)
    t = t0 + np.concatenate([[0], np.cumsum(steps)])
    return ImuLog(t, gyro=rng.normal(size=(n, 3)), accel=rng.normal(9.8, 1.0, size=(n, 3)),
                  provenance={"path": "synthetic.csv"})


def frames(first, n=60, period=33_320_000):
    return first + np.arange(n, dtype=np.int64) * period


def reference_np_interp(a: Alignment, imu: ImuLog):
    data = imu.stack(a.axes)
    x = (a.imu_t_ns - imu.t_ns[0]).astype(np.float64)
    xp = (imu.t_ns - imu.t_ns[0]).astype(np.float64)
    return np.stack([np.interp(x, xp, data[:, k]) for k in range(data.shape[1])], axis=1)


# --------------------------------------------------------------------------------------------------------------
# synthetic logs


def test_interpolation_matches_np_interp(rng):
    imu = imu_log(rng)
    f = frames(T0 + 1_234_567)
    a = align(f, imu)
    assert a.values.shape == (60, 6) and a.axes == imu.axes and a.in_range.all()
    np.testing.assert_allclose(a.values, reference_np_interp(a, imu), rtol=1e-12, atol=1e-12)


def test_interpolation_is_exact_at_samples(rng):
    imu = imu_log(rng)
    idx = np.array([0, 5, 17, 200, 399])
    a = align(imu.t_ns[idx], imu, axes=["accel_z", "gyro_x"])
    np.testing.assert_array_equal(a.values, imu.stack(["accel_z", "gyro_x"])[idx])


def test_linear_signal_is_reproduced(rng):
    imu = imu_log(rng)
    slope = np.array([1e-9, -2e-9, 3e-9])
    lin = ImuLog(imu.t_ns, gyro=(imu.t_ns - T0)[:, None] * slope)
    f = frames(T0 + 5_000_000)
    a = align(f, lin, axes="gyro")
    np.testing.assert_allclose(a.values, (f - T0)[:, None] * slope, rtol=1e-12)


def test_intervals_are_half_open_and_sum(rng):
    imu = imu_log(rng)
    f = frames(T0 + 3_000_000)
    t = imu.t_ns
    on = int(np.searchsorted(t, f[7]))
    f[7] = t[on]  # a frame exactly on a sample: the sample belongs to the next interval
    a = align(f, imu)
    assert a.start[0] == a.stop[0] == np.searchsorted(t, f[0])
    for n in range(1, f.size):
        want = np.flatnonzero((t >= f[n - 1]) & (t < f[n]))
        got = np.arange(a.start[n], a.stop[n])
        np.testing.assert_array_equal(got, want)
        assert a.interval(n) == slice(int(want[0]), int(want[-1]) + 1) if want.size else True
    assert a.start[8] == on and a.stop[7] == on
    assert a.counts.sum() == np.count_nonzero((t >= f[0]) & (t < f[-1])) == a.summary["samples"]
    assert a.counts[0] == 0 and set(a.counts[1:].tolist()) <= {3, 4}


def test_shift_follows_kalibr_convention(rng):
    imu = imu_log(rng)
    f = frames(T0 + 2_000_000, n=40)
    shift = 7_654_321
    a = align(f, imu, shift_ns=shift)
    b = align(f + shift, imu)
    c = align(f, imu.with_offset(-shift))
    np.testing.assert_array_equal(a.imu_t_ns, f + shift)
    np.testing.assert_array_equal(a.frame_t_ns, f)
    np.testing.assert_array_equal(a.values, b.values)
    np.testing.assert_array_equal(a.start, b.start)
    np.testing.assert_allclose(a.values, c.values, rtol=1e-12, atol=1e-12)
    assert a.shift_ns == shift and a.summary["shift_ns"] == shift


def test_partial_overlap_warns_and_never_extrapolates(rng):
    imu = imu_log(rng, n=100)  # about 0.94 s
    f = frames(imu.t_ns[0] - 2 * 33_320_000, n=40)  # two frames before the log, several after
    t = imu.t_ns
    outside = int(np.count_nonzero((f < t[0]) | (f > t[-1])))
    with pytest.warns(RelvisWarning, match=rf"{outside} of 40 frames lie outside the IMU log's time range "
                                           rf"\(synthetic\.csv\)"):
        a = align(f, imu)
    assert outside > 2 and a.summary["out_of_range"] == outside and a.summary["in_range"] == 40 - outside
    assert not a.in_range[:2].any() and a.in_range[2]
    assert np.isnan(a.values[~a.in_range]).all() and np.isfinite(a.values[a.in_range]).all()
    assert not a.gap[~a.in_range].any() and (a.largest_gap_ns[a.in_range] > 0).all()
    after = f > t[-1]
    assert a.counts[np.argmax(after)] > 0  # the first frame past the log still owns the log's last samples
    assert (a.counts[after & np.concatenate([[False], after[:-1]])] == 0).all()


def test_log_edges_are_in_range(rng):
    imu = imu_log(rng)
    a = align(np.array([imu.t_ns[0], imu.t_ns[-1]]), imu)
    assert a.in_range.all()
    np.testing.assert_array_equal(a.values, imu.stack()[[0, -1]])


def test_no_overlap_raises_with_both_ranges(rng):
    imu = imu_log(rng, n=50)
    f = frames(imu.t_ns[-1] + 10_000_000, n=5)
    with pytest.raises(InputError) as ei:
        align(f, imu)
    msg = str(ei.value)
    assert msg.startswith("synthetic.csv: the IMU log does not overlap the frames")
    assert f"frames span [{f[0] / 1e9:.6f}, {f[-1] / 1e9:.6f}] s" in msg
    assert f"the IMU log [{imu.t_ns[0] / 1e9:.6f}, {imu.t_ns[-1] / 1e9:.6f}] s" in msg
    with pytest.raises(InputError, match="does not overlap"):
        align(frames(imu.t_ns[0], n=5), imu, shift_ns=-10**12)


def test_gaps_are_flagged(rng):
    imu = imu_log(rng, n=300, jitter=False)
    t = imu.t_ns
    hole = (t > t[100]) & (t < t[100] + 120_000_000)  # drop about 120 ms of samples
    keep = ~hole
    holed = ImuLog(t[keep], gyro=imu.gyro[keep], accel=imu.accel[keep])
    f = frames(T0 + 1_000_000, n=70)
    a = align(f, holed)
    g = np.diff(holed.t_ns).max()
    assert g > 120_000_000 and a.max_gap_ns == pytest.approx(33_320_000)
    a0, a1 = holed.t_ns[np.argmax(np.diff(holed.t_ns))], holed.t_ns[np.argmax(np.diff(holed.t_ns)) + 1]
    prev = np.concatenate([[f[0]], f[:-1]])
    expect = (prev <= a1) & (f >= a0)  # [t_{n-1}, t_n] touches the hole
    np.testing.assert_array_equal(a.gap, expect)
    assert a.gap.sum() >= 4 and (a.largest_gap_ns[a.gap] == g).all()
    assert (a.counts[a.gap][1:-1] == 0).any()
    assert a.summary["gap"] == a.gap.sum() and a.summary["valid"] == 70 - a.gap.sum()
    np.testing.assert_array_equal(a.valid, a.in_range & ~a.gap)
    assert not align(f, holed, max_gap_ns=200_000_000).gap.any()
    assert align(f, holed, max_gap_ns=5_000_000).gap.all()  # every interval is longer than 5 ms


def test_single_frame_and_axes(rng):
    imu = imu_log(rng)
    a = align(imu.t_ns[10:11] + 1, imu, axes=["accel_x"])
    assert a.values.shape == (1, 1) and a.max_gap_ns == float("inf") and not a.gap.any() and len(a) == 1
    with pytest.raises(InputError, match="'accel_q'"):
        align(imu.t_ns[10:12], imu, axes=["accel_q"])
    with pytest.raises(InputError, match="no mag"):
        align(imu.t_ns[10:12], imu, axes=["mag_x"])


@pytest.mark.parametrize("bad, kw, match", [
    (np.array([1.0, 2.0]), {}, "integer nanoseconds"),
    (np.array([], dtype=np.int64), {}, "non-empty"),
    (np.array([[1, 2]]), {}, "1-D"),
    (np.array([5, 5, 6]), {}, "strictly increasing"),
    (None, {"shift_ns": 0.5}, "shift_ns must be an integer"),
    (None, {"max_gap_ns": 0}, "max_gap_ns must be > 0"),
])
def test_bad_arguments(rng, bad, kw, match):
    imu = imu_log(rng)
    f = imu.t_ns[5:9] if bad is None else bad
    with pytest.raises(InputError, match=match):
        align(f, imu, **kw)
    with pytest.raises(InputError, match="must be an ImuLog"):
        align(imu.t_ns[5:9], imu.t_ns)


# --------------------------------------------------------------------------------------------------------------
# frames.csv


FRAMES_HEADER = "timestamp_ns,frame_number,exposure_ns,frame_duration_ns,readout_ns,iso,est_focal_length_px"


def frames_file(tmp_path, rows):
    p = tmp_path / "frames.csv"
    p.write_text(FRAMES_HEADER + "\n" + "".join(r + "\n" for r in rows))
    return str(p)


def frow(t, n, exposure=10_000_000, readout=30_000_000):
    return f"{t},{n},{exposure},33333333,{readout},82,1047.711"


def test_frames_csv_small(tmp_path):
    p = frames_file(tmp_path, [frow(1000, 0), frow(2000, 1), frow(3000, 3)])
    num, t = frame_timestamps_from_csv(p)
    assert num.dtype == t.dtype == np.int64
    np.testing.assert_array_equal(num, [0, 1, 3])
    np.testing.assert_array_equal(t, [1000, 2000, 3000])
    np.testing.assert_array_equal(frame_timestamps_from_csv(p, reference="exposure_mid")[1], t + 5_000_000)
    np.testing.assert_array_equal(frame_timestamps_from_csv(p, reference="frame_mid")[1], t + 20_000_000)
    assert FRAME_REFERENCES == ("start", "exposure_mid", "frame_mid")


def test_frames_csv_errors(tmp_path):
    p = frames_file(tmp_path, [frow(1000, 0), frow(3000, 1), frow(2000, 2)])
    with pytest.raises(InputError, match=r"frames\.csv:4: column 'timestamp_ns': frame timestamps must be strictly"):
        frame_timestamps_from_csv(p)
    p = frames_file(tmp_path, [frow(1000, 0), frow(2000, 0)])
    with pytest.raises(InputError, match=r":3: column 'timestamp_ns'|:3: column 'frame_number': frame number repeats"):
        frame_timestamps_from_csv(p)
    p = frames_file(tmp_path, [frow(1000, 0), frow(1000, 1)])
    with pytest.raises(InputError, match="strictly increasing"):
        frame_timestamps_from_csv(p)
    p = frames_file(tmp_path, [frow(1000, 0), frow("x17", 1)])
    with pytest.raises(InputError, match=r":3: column 'timestamp_ns': not a number \(value 'x17'\)"):
        frame_timestamps_from_csv(p)
    p = frames_file(tmp_path, [frow(1000, 0), frow(2000, "")])
    with pytest.raises(InputError, match=r":3: column 'frame_number': missing or non-finite value"):
        frame_timestamps_from_csv(p)
    q = tmp_path / "f2.csv"
    q.write_text("timestamp_ns,iso\n1,2\n")
    with pytest.raises(InputError, match="missing column 'frame_number'"):
        frame_timestamps_from_csv(str(q))
    with pytest.raises(InputError, match="missing column 'readout_ns'"):
        q.write_text("timestamp_ns,frame_number,exposure_ns\n1,0,5\n")
        frame_timestamps_from_csv(str(q), reference="frame_mid")
    with pytest.raises(InputError, match="no such file"):
        frame_timestamps_from_csv(str(tmp_path / "none.csv"))
    with pytest.raises(InputError, match="unknown frame time reference 'middle'"):
        frame_timestamps_from_csv(p, reference="middle")


@pytest.mark.parametrize("n, match", [("1.5", "not a frame number"), ("2e0", "not a frame number"),
                                      ("-1", "frame numbers are >= 0"), ("1_0", "not a frame number"),
                                      ("\u0661", "not a frame number"), ("9" * 5000, "not a frame number"),
                                      ("9223372036854775808", "not a frame number")])
def test_frames_csv_frame_number_must_be_a_whole_number(tmp_path, n, match):
    """Frame numbers are read as integers, not times: 1.5 used to be rounded to frame 2."""
    p = frames_file(tmp_path, [frow(1000, 0), frow(2000, n)])
    with pytest.raises(InputError, match=rf"frames\.csv:3: column 'frame_number': {match}"):
        frame_timestamps_from_csv(p)


@pytest.mark.parametrize("cell", ["1e999999999", "9223372036854775808", "1e19"])
def test_frames_csv_time_out_of_range(tmp_path, cell):
    p = frames_file(tmp_path, [frow(1000, 0), frow(2000, 1, exposure=cell)])
    with pytest.raises(InputError, match=r":3: column 'exposure_ns': time out of the int64 nanosecond range"):
        frame_timestamps_from_csv(p, reference="exposure_mid")


def test_frames_csv_reference_sum_out_of_range(tmp_path):
    """t + exposure / 2 past int64 used to wrap around silently."""
    p = frames_file(tmp_path, [frow(1000, 0), frow(9_223_372_036_854_775_000, 1, exposure=10_000)])
    assert frame_timestamps_from_csv(p)[1][-1] == 9_223_372_036_854_775_000
    with pytest.raises(InputError, match=r":3: column 'exposure_ns': timestamp plus exposure is out of the int64"):
        frame_timestamps_from_csv(p, reference="exposure_mid")


def test_frames_csv_repeated_frame_number(tmp_path):
    p = frames_file(tmp_path, [frow(1000, 4), frow(2000, 5), frow(3000, 4)])
    with pytest.raises(InputError, match=r":4: column 'frame_number': frame number repeats \(1 repeats\) "
                                         r"\(value '4'\)"):
        frame_timestamps_from_csv(p)


# --------------------------------------------------------------------------------------------------------------
# phone-walk


@needs_phone
def test_phone_walk_frames_csv():
    num, t = frame_timestamps_from_csv(PHONE_FRAMES)
    assert num.size == t.size == 633
    np.testing.assert_array_equal(num, np.arange(633))
    d = np.diff(t)
    assert (d > 0).all() and 33.0e6 < np.median(d) < 33.7e6


@needs_phone
def test_phone_walk_alignment_all_frames():
    imu = read_imu(PHONE_IMU)
    num, t = frame_timestamps_from_csv(PHONE_FRAMES, reference="frame_mid")  # mid-exposure of the middle row
    a = align(t, imu)  # no warning: every frame is inside the log
    assert len(a) == 633 and a.in_range.all() and not a.gap.any() and a.valid.all()
    assert a.summary == {"frames": 633, "in_range": 633, "out_of_range": 0, "gap": 0, "valid": 633,
                         "samples": int(a.counts.sum()), "shift_ns": 0, "max_gap_ns": a.max_gap_ns}
    np.testing.assert_allclose(a.values, reference_np_interp(a, imu), rtol=1e-12, atol=1e-12)
    inside = np.count_nonzero((imu.t_ns >= t[0]) & (imu.t_ns < t[-1]))
    assert a.counts.sum() == inside
    assert set(a.counts[1:].tolist()) <= {3, 4}  # 106 Hz over 30 fps: 3.5 samples per frame
    assert (a.largest_gap_ns < 10_000_000).all()
    s_prev, s_cur = a.values[:-1], a.values[1:]  # Eq. 55's s[n-1], s[n]
    assert np.isfinite(s_prev).all() and np.isfinite(s_cur).all()


@needs_phone
def test_phone_walk_raw_timestamps_first_frame_precedes_imu():
    """frames.csv's logged times are exposure starts; frame 0 starts 5.2 ms before the first IMU sample."""
    imu = read_imu(PHONE_IMU)
    _, t = frame_timestamps_from_csv(PHONE_FRAMES)
    assert 5_000_000 < imu.t_ns[0] - t[0] < 5_500_000
    with pytest.warns(RelvisWarning, match="1 of 633 frames lie outside"):
        a = align(t, imu)
    assert a.summary["in_range"] == 632 and not a.in_range[0] and np.isnan(a.values[0]).all()
    np.testing.assert_allclose(a.values[1:], reference_np_interp(a, imu)[1:], rtol=1e-12, atol=1e-12)
