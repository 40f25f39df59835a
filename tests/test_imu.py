"""IMU readers (relvis_warp.io.imu): the layout, every format, every bad-input policy, and the real recordings."""

import math
import os
import pickle
import time
import warnings

import numpy as np
import pytest
from conftest import DATA

from relvis_warp.errors import InputError, RelvisError, RelvisWarning, SourceError
from relvis_warp.io import (
    AXES,
    STANDARD_GRAVITY,
    ImuLog,
    detect_imu_format,
    read_asl_imu,
    read_csv_imu,
    read_imu,
    read_phone_imu,
    read_xio_imu,
)
from relvis_warp.io import table as T
from relvis_warp.io.imu import parse_columns, parse_units

PHONE = os.path.join(DATA, "phone-walk", "imu.csv")
XIO = os.path.join(DATA, "xio-fusion", "sensor_data.csv")
needs_phone = pytest.mark.skipif(not os.path.exists(PHONE), reason="phone-walk recording absent")
needs_xio = pytest.mark.skipif(not os.path.exists(XIO), reason="x-io Fusion recording absent")

PHONE_HEADER = "timestamp_ns,gyro_x_rad_s,gyro_y_rad_s,gyro_z_rad_s,accel_x_m_s2,accel_y_m_s2,accel_z_m_s2"
ASL_HEADER = ("#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
              "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]")


@pytest.fixture(autouse=True, params=["pyarrow", "python"])
def engine(request, monkeypatch):
    """Every test twice: files read by pyarrow's CSV reader (where it takes them) and by the csv module alone
    (pyarrow made absent); the results and messages are the same."""
    if request.param == "python":
        monkeypatch.setattr(T, "_pyarrow", lambda: None)
    elif T._pyarrow() is None:
        pytest.skip("pyarrow is not installed")
    return request.param


def write(tmp_path, text, name="imu.csv"):
    p = tmp_path / name
    if isinstance(text, bytes):
        p.write_bytes(text)
    else:
        p.write_text(text)
    return str(p)


def phone_file(tmp_path, rows, header=PHONE_HEADER):
    return write(tmp_path, header + "\n" + "".join(r + "\n" for r in rows))


def row(t, *v):
    v = v or (0.1, 0.2, 0.3, 0.0, 0.0, 9.8)
    return ",".join([str(t), *map(str, v)])


# --------------------------------------------------------------------------------------------------------------
# the exceptions module


def test_error_hierarchy_and_message():
    assert issubclass(InputError, RelvisError) and issubclass(InputError, ValueError)
    assert issubclass(SourceError, InputError)
    assert issubclass(RelvisWarning, UserWarning)
    e = InputError("not a\nnumber", path="a/b.csv", line=3, column="gyro_x", value="abc")
    assert str(e) == "a/b.csv:3: column 'gyro_x': not a number (value 'abc')"
    assert (e.path, e.line, e.column, e.value, e.problem) == ("a/b.csv", 3, "gyro_x", "abc", "not a\nnumber")
    assert str(InputError("plain")) == "plain"
    assert str(pickle.loads(pickle.dumps(e))) == str(e)


# --------------------------------------------------------------------------------------------------------------
# the layout


def small_log():
    t = np.array([0, 10, 20, 30, 40], dtype=np.int64) * 1_000_000  # 100 Hz
    gyro = np.arange(15, dtype=float).reshape(5, 3)
    accel = 100 + np.arange(15, dtype=float).reshape(5, 3)
    return ImuLog(t, gyro=gyro, accel=accel, provenance={"path": "mem"})


def test_imulog_properties():
    log = small_log()
    assert len(log) == 5
    assert log.duration_s == pytest.approx(0.04)
    assert log.rate_hz == pytest.approx(100.0)
    assert log.sensors == ("gyro", "accel")
    assert log.axes == ("gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z")
    assert log.time_range_ns == (0, 40_000_000)
    assert log.t_ns.dtype == np.int64 and log.gyro.dtype == np.float64 and log.mag is None
    assert "5 samples" in repr(log)


def test_imulog_slice_is_half_open():
    log = small_log()
    s = log.slice(10_000_000, 30_000_000)
    np.testing.assert_array_equal(s.t_ns, [10_000_000, 20_000_000])
    np.testing.assert_array_equal(s.gyro, log.gyro[1:3])
    assert s.provenance["slice_ns"] == (10_000_000, 30_000_000) and s.provenance["path"] == "mem"
    assert len(log.slice(None, 0)) == 0 and len(log.slice(15_000_000)) == 3 and len(log.slice()) == 5
    assert len(log.slice(30_000_000, 10_000_000)) == 0


def test_imulog_with_offset():
    log = small_log()
    s = log.with_offset(-5)
    np.testing.assert_array_equal(s.t_ns, log.t_ns - 5)
    np.testing.assert_array_equal(s.accel, log.accel)
    assert s.provenance["offset_ns"] == -5 and s.with_offset(2).provenance["offset_ns"] == -3
    assert "offset_ns" not in log.provenance
    with pytest.raises(InputError, match="integer"):
        log.with_offset(1.5)


def test_imulog_stack():
    log = small_log()
    s = log.stack(["accel_z", "gyro_x", "accel_x"])
    assert s.shape == (5, 3) and s.flags.c_contiguous
    np.testing.assert_array_equal(s, np.stack([log.accel[:, 2], log.gyro[:, 0], log.accel[:, 0]], axis=1))
    np.testing.assert_array_equal(log.stack("gyro"), log.gyro)
    np.testing.assert_array_equal(log.stack(), np.hstack([log.gyro, log.accel]))
    with pytest.raises(InputError, match="'gyro_w'"):
        log.stack(["gyro_w"])
    with pytest.raises(InputError, match="no mag"):
        log.stack(["mag_x"])
    with pytest.raises(InputError, match="no IMU axes"):
        log.stack([])
    assert len(AXES) == 9


def test_imulog_validates():
    with pytest.raises(InputError, match="strictly increasing"):
        ImuLog(np.array([0, 2, 2]), gyro=np.zeros((3, 3)))
    with pytest.raises(InputError, match=r"shape \(3, 3\)"):
        ImuLog(np.array([0, 1, 2]), gyro=np.zeros((3, 2)))
    with pytest.raises(InputError, match="at least one"):
        ImuLog(np.array([0, 1, 2]))
    with pytest.raises(InputError, match="integer"):
        ImuLog(np.array([0.0, 1.0]), gyro=np.zeros((2, 3)))


# --------------------------------------------------------------------------------------------------------------
# the formats on small files


def test_phone_layout_small(tmp_path):
    p = phone_file(tmp_path, [row(100, 1, 2, 3, 4, 5, 6), row(200, 7, 8, 9, 10, 11, 12)])
    log = read_phone_imu(p)
    np.testing.assert_array_equal(log.t_ns, [100, 200])
    np.testing.assert_array_equal(log.gyro, [[1, 2, 3], [7, 8, 9]])
    np.testing.assert_array_equal(log.accel, [[4, 5, 6], [10, 11, 12]])
    assert log.provenance["format"] == "phone" and log.provenance["rows_read"] == 2
    assert log.provenance["warnings"] == [] and log.provenance["rows_sorted"] == 0


def test_asl_keeps_epoch_nanoseconds_exactly(tmp_path):
    t = [1403636579758555392, 1403636579763555584, 1403636579768555520]  # EuRoC MH_01 imu0 timestamps
    body = "".join(f"{ti},-0.099134701513277898,0.14730578886832138,0.02722713633111154,"
                   f"8.1476917083333333,-0.37592158333333331,-2.4026292499999999\n" for ti in t)
    p = write(tmp_path, ASL_HEADER + "\n" + body, "data.csv")
    for log in (read_asl_imu(p), read_imu(p, format="asl"), read_imu(p, format="euroc"), read_imu(p)):
        np.testing.assert_array_equal(log.t_ns, np.array(t, dtype=np.int64))
        assert log.gyro[0, 1] == 0.14730578886832138 and log.accel[2, 2] == -2.4026292499999999
        assert log.sensors == ("gyro", "accel") and log.provenance["format"] == "asl"
    assert detect_imu_format(p) == "asl"


def test_asl_header_spacing_and_crlf(tmp_path):
    header = "# timestamp [ns], w_RS_S_x [rad/s], w_RS_S_y [rad/s], w_RS_S_z [rad/s], a_RS_S_x, a_RS_S_y, a_RS_S_z"
    p = write(tmp_path, (header + "\r\n1,0,0,0,0,0,9.81\r\n2,0,0,0,0,0,9.81\r\n").encode())
    log = read_asl_imu(p)
    assert len(log) == 2 and log.accel[1, 2] == 9.81


def test_xio_small(tmp_path):
    header = ("Time (s),Gyroscope X (deg/s),Gyroscope Y (deg/s),Gyroscope Z (deg/s),Accelerometer X (g),"
              "Accelerometer Y (g),Accelerometer Z (g),Magnetometer X (uT),Magnetometer Y (uT),Magnetometer Z (uT)")
    p = write(tmp_path, header + "\n0,180,0,-90,0,0,1,10,20,30\n0.010078907,0,0,0,0,0,1,10,20,30\n")
    log = read_xio_imu(p)
    np.testing.assert_array_equal(log.t_ns, [0, 10_078_907])
    np.testing.assert_allclose(log.gyro[0], [math.pi, 0, -math.pi / 2], rtol=1e-15)
    assert log.accel[0, 2] == STANDARD_GRAVITY
    np.testing.assert_allclose(log.mag[0], [10e-6, 20e-6, 30e-6], rtol=1e-15)
    no_mag = write(tmp_path, header.rsplit(",Magnetometer X", 1)[0] + "\n0,1,2,3,0,0,1\n1,1,2,3,0,0,1\n", "b.csv")
    assert read_xio_imu(no_mag).mag is None


def test_xio_partial_magnetometer_is_missing_columns(tmp_path):
    header = ("Time (s),Gyroscope X (deg/s),Gyroscope Y (deg/s),Gyroscope Z (deg/s),Accelerometer X (g),"
              "Accelerometer Y (g),Accelerometer Z (g),Magnetometer X (uT)")
    p = write(tmp_path, header + "\n0,0,0,0,0,0,1,5\n")
    with pytest.raises(InputError, match=r"'Magnetometer Y \(uT\)', 'Magnetometer Z \(uT\)'"):
        read_xio_imu(p)


@pytest.mark.parametrize("unit, scale", [("s", 1e-9), ("ms", 1e-6), ("us", 1e-3), ("ns", 1)])
def test_csv_time_units(tmp_path, unit, scale):
    t_ns = [1_000_000_000, 1_010_000_000, 1_020_000_001]
    cells = [repr(round(t * scale, 9)) if unit != "ns" else str(t) for t in t_ns]
    if unit == "s":
        cells = ["1.000000000", "1.010000000", "1.020000001"]
    p = write(tmp_path, "time;wx;wy;wz\n" + "".join(f"{c};0;0;0\n" for c in cells))
    log = read_csv_imu(p, columns={"t": "time", "gyro_x": "wx", "gyro_y": "wy", "gyro_z": "wz"},
                       units={"t": unit}, delimiter=";")
    if unit in ("s", "ns"):
        np.testing.assert_array_equal(log.t_ns, t_ns)
    else:
        np.testing.assert_allclose(log.t_ns, t_ns, atol=1)
    assert log.provenance["units"]["t"] == unit


@pytest.mark.parametrize("unit, factor", [("T", 1.0), ("uT", 1e-6), ("µT", 1e-6), ("nT", 1e-9), ("G", 1e-4)])
def test_csv_mag_units(tmp_path, unit, factor):
    p = write(tmp_path, "t,mx,my,mz\n0,1,2,3\n5,4,5,6\n")
    log = read_csv_imu(p, columns={"t": "t", "mag_x": "mx", "mag_y": "my", "mag_z": "mz"}, units={"mag": unit})
    np.testing.assert_allclose(log.mag, np.array([[1, 2, 3], [4, 5, 6]]) * factor, rtol=1e-15)


def test_csv_generic_all_sensors(tmp_path):
    p = write(tmp_path, "#ms,ax,ay,az,gx,gy,gz,extra\n0,0,0,1,0,0,57.29577951308232,x\n10,0,0,-1,0,0,0,y\n")
    cols = {"t": "ms", "accel_x": "ax", "accel_y": "ay", "accel_z": "az", "gyro_x": "gx", "gyro_y": "gy",
            "gyro_z": "gz"}
    log = read_imu(p, format="csv", columns=cols, units={"t": "ms", "accel": "g", "gyro": "deg/s"})
    np.testing.assert_array_equal(log.t_ns, [0, 10_000_000])
    assert log.accel[0, 2] == STANDARD_GRAVITY and log.accel[1, 2] == -STANDARD_GRAVITY
    assert log.gyro[0, 2] == pytest.approx(1.0, rel=1e-15)
    assert log.provenance["conversions"]["accel"] == "g -> m/s^2 (x9.80665)"
    assert log.provenance["conversions"]["gyro"] == "deg/s -> rad/s (xpi/180)"


def test_csv_column_errors(tmp_path):
    p = write(tmp_path, "t,gx,gy,gz\n0,0,0,0\n")
    g = {"gyro_x": "gx", "gyro_y": "gy", "gyro_z": "gz"}
    with pytest.raises(InputError, match="'t'"):
        read_csv_imu(p, columns=g)
    with pytest.raises(InputError, match="unknown column key 'speed'"):
        read_csv_imu(p, columns={"t": "t", "speed": "gx", **g})
    with pytest.raises(InputError, match="part of the gyro: add gyro_z"):
        read_csv_imu(p, columns={"t": "t", "gyro_x": "gx", "gyro_y": "gy"})
    with pytest.raises(InputError, match="no sensor"):
        read_csv_imu(p, columns={"t": "t"})
    with pytest.raises(InputError, match="delimiter"):
        read_csv_imu(p, columns={"t": "t", **g}, delimiter="::")


@pytest.mark.parametrize("units, match", [({"gyro": "rpm"}, "unknown gyro unit 'rpm'"),
                                          ({"t": "min"}, "unknown t unit 'min'"),
                                          ({"accel": "ft/s^2"}, "unknown accel unit"),
                                          ({"mag": "gauss"}, "unknown mag unit 'gauss'"),
                                          ({"speed": "m/s"}, "unknown unit key 'speed'")])
def test_unknown_unit_name(tmp_path, units, match):
    p = write(tmp_path, "t,gx,gy,gz\n0,0,0,0\n")
    with pytest.raises(InputError, match=match):
        read_csv_imu(p, columns={"t": "t", "gyro_x": "gx", "gyro_y": "gy", "gyro_z": "gz"}, units=units)


def test_unknown_format_name(tmp_path):
    p = phone_file(tmp_path, [row(1)])
    with pytest.raises(InputError, match="unknown IMU format 'rosbag'.*asl, phone, xio, csv"):
        read_imu(p, format="rosbag")
    with pytest.raises(InputError, match="unknown IMU format"):
        read_imu(p, format=None)


def test_auto_format_detection(tmp_path):
    assert detect_imu_format(phone_file(tmp_path, [row(1)])) == "phone"
    p = write(tmp_path, "a,b,c\n1,2,3\n", "other.csv")
    with pytest.raises(InputError, match=r"other\.csv: cannot tell the IMU format"):
        read_imu(p)


def test_read_imu_auto_reads_every_format(tmp_path):
    files = {
        "phone": phone_file(tmp_path, [row(1), row(2)]),
        "asl": write(tmp_path, ASL_HEADER + "\n1,0,0,0,0,0,9.8\n2,0,0,0,0,0,9.8\n", "asl.csv"),
        "xio": write(tmp_path, "Time (s),Gyroscope X (deg/s),Gyroscope Y (deg/s),Gyroscope Z (deg/s),"
                     "Accelerometer X (g),Accelerometer Y (g),Accelerometer Z (g)\n0,0,0,0,0,0,1\n0.01,0,0,0,0,0,1\n",
                     "xio.csv"),
    }
    for fmt, p in files.items():
        for how in ("auto", "AUTO"):
            log = read_imu(p, format=how)
            assert log.provenance["format"] == fmt and len(log) == 2
        assert read_imu(p, columns=None, units=None, delimiter=None).provenance["format"] == fmt  # None: not given


def test_read_imu_csv_with_a_column_mapping(tmp_path):
    p = write(tmp_path, "time,gx,gy,gz\n0.00,1,2,3\n0.01,4,5,6\n", "g.csv")
    cols = parse_columns("t=time,gyro_x=gx,gyro_y=gy,gyro_z=gz")
    for fmt in ("csv", "auto"):  # auto with columns: the csv reader
        log = read_imu(p, format=fmt, columns=cols, units=parse_units("t=s,gyro=deg/s"))
        assert log.provenance["format"] == "csv" and log.provenance["columns"] == cols
        np.testing.assert_array_equal(log.t_ns, [0, 10_000_000])
        np.testing.assert_allclose(log.gyro[1], np.radians([4, 5, 6]), rtol=1e-15)
    with pytest.raises(InputError, match=r"g\.csv: format 'csv' needs columns"):
        read_imu(p, format="csv")
    with pytest.raises(InputError, match=r"format 'phone' has fixed columns and units; columns only apply"):
        read_imu(phone_file(tmp_path, [row(1)]), format="phone", columns=cols)
    with pytest.raises(TypeError, match="colums"):
        read_imu(p, format="csv", colums=cols)


def test_parse_columns():
    assert parse_columns(" t = Time (s) ,gyro_x=Gyroscope X (deg/s),gyro_y=gy,gyro_z=a=b") == {
        "t": "Time (s)", "gyro_x": "Gyroscope X (deg/s)", "gyro_y": "gy", "gyro_z": "a=b"}  # split at the first =
    full = "t=t,accel_x=ax,accel_y=ay,accel_z=az,mag_x=mx,mag_y=my,mag_z=mz"
    assert list(parse_columns(full)) == ["t", "accel_x", "accel_y", "accel_z", "mag_x", "mag_y", "mag_z"]


@pytest.mark.parametrize("text, match", [
    ("", "expected key=value pairs"),
    (None, "expected key=value pairs"),
    ("t=time,gyro_x", r"expected key=value .*\(value 'gyro_x'\)"),
    ("t=time,=gx", r"\(value '=gx'\)"),
    ("t=time,gyro_x=", r"\(value 'gyro_x='\)"),
    ("t=time,,gyro_x=gx", r"\(value ''\)"),
    ("t=a,t=b,gyro_x=gx,gyro_y=gy,gyro_z=gz", "'t' is given twice"),
    ("t=time,speed=v,gyro_x=gx,gyro_y=gy,gyro_z=gz", "unknown column key 'speed'"),
    ("gyro_x=gx,gyro_y=gy,gyro_z=gz", "must map 't'"),
    ("t=time,gyro_x=gx,gyro_y=gy", "part of the gyro: add gyro_z"),
    ("t=time", "no sensor"),
])
def test_parse_columns_errors(text, match):
    with pytest.raises(InputError, match=match) as e:
        parse_columns(text)
    assert "\n" not in str(e.value)


def test_parse_units():
    assert parse_units("t=ms, gyro=deg/s,accel=g,mag=µT") == {"t": "ms", "gyro": "deg/s", "accel": "g", "mag": "µT"}
    with pytest.raises(InputError, match="unknown gyro unit 'rpm'"):
        parse_units("gyro=rpm")
    with pytest.raises(InputError, match="unknown unit key 'speed'"):
        parse_units("speed=m/s")
    with pytest.raises(InputError, match=r"IMU units: expected key=value .*\(value 'ms'\)"):
        parse_units("ms")


# --------------------------------------------------------------------------------------------------------------
# bad input, one test per case


def test_missing_file(tmp_path):
    p = str(tmp_path / "nope.csv")
    for fn in (read_phone_imu, read_asl_imu, read_xio_imu, read_imu, detect_imu_format):
        with pytest.raises(InputError, match=f"{p}: no such file"):
            fn(p)


def test_unreadable_files(tmp_path):
    with pytest.raises(InputError, match="is a directory"):
        read_phone_imu(str(tmp_path))
    binary = write(tmp_path, b"\x89PNG\r\n\x1a\n\x00\xff\xfe\x80\x81garbage", "x.csv")
    with pytest.raises(InputError, match=r"x\.csv: cannot read: not UTF-8"):
        read_phone_imu(binary)
    with pytest.raises(InputError, match="not UTF-8"):
        read_imu(binary)
    with pytest.raises(InputError, match="expected a file path"):
        read_phone_imu(12.5)


def test_missing_columns_are_named(tmp_path):
    header = "timestamp_ns,gyro_x_rad_s,gyro_z_rad_s,accel_x_m_s2,accel_y_m_s2"
    p = write(tmp_path, header + "\n1,0,0,0,0\n")
    with pytest.raises(InputError) as ei:
        read_phone_imu(p)
    msg = str(ei.value)
    assert p in msg and "'gyro_y_rad_s', 'accel_z_m_s2'" in msg and header.replace(",", ", ") in msg
    assert "\n" not in msg


def test_duplicate_header_name(tmp_path):
    p = write(tmp_path, PHONE_HEADER + ",gyro_x_rad_s\n" + row(1) + ",5\n")
    with pytest.raises(InputError, match="'gyro_x_rad_s': column appears more than once"):
        read_phone_imu(p)


@pytest.mark.parametrize("col", [0, 2])
def test_non_numeric_cell_names_file_line_column_value(tmp_path, col):
    rows = [row(100), row(200), row(300)]
    cells = rows[1].split(",")
    cells[col] = "12abc"
    rows[1] = ",".join(cells)
    p = phone_file(tmp_path, rows)
    with pytest.raises(InputError) as ei:
        read_phone_imu(p)
    e = ei.value
    name = PHONE_HEADER.split(",")[col]
    assert (e.path, e.line, e.column, e.value) == (p, 3, name, "12abc")
    assert str(e) == f"{p}:3: column '{name}': not a number (value '12abc')"


def test_nan_rows_dropped_with_warning(tmp_path):
    rows = [row(100), row(200, "nan", 0, 0, 0, 0, 9.8), row(300), row(400, 0, "", 0, 0, 0, 9.8), row(500),
            row("", 0, 0, 0, 0, 0, 9.8), row(600, 0, 0, 0, "inf", 0, 9.8)]
    p = phone_file(tmp_path, rows)
    with pytest.warns(RelvisWarning, match=r"dropped 4 of 7 rows with missing or non-finite values \(first at line 3"):
        log = read_phone_imu(p)
    np.testing.assert_array_equal(log.t_ns, [100, 300, 500])
    assert log.provenance["rows_dropped_nan"] == 4 and log.provenance["rows_read"] == 7
    assert len(log.provenance["warnings"]) == 1 and "dropped 4" in log.provenance["warnings"][0]
    with pytest.warns(RelvisWarning) as rec:
        read_imu(p)  # through the dispatcher too, the warning points at the caller's line
    assert rec[0].filename == __file__


def test_all_rows_nan_is_an_error(tmp_path):
    p = phone_file(tmp_path, [row(1, "nan", 0, 0, 0, 0, 0), row(2, "nan", 0, 0, 0, 0, 0)])
    with pytest.raises(InputError, match="all 2 rows"):
        read_phone_imu(p)


def test_duplicate_timestamps_keep_first(tmp_path):
    rows = [row(100, 1, 0, 0, 0, 0, 0), row(200, 2, 0, 0, 0, 0, 0), row(200, 3, 0, 0, 0, 0, 0),
            row(300, 4, 0, 0, 0, 0, 0), row(200, 5, 0, 0, 0, 0, 0)]
    p = phone_file(tmp_path, rows)
    with pytest.warns(RelvisWarning) as rec:
        log = read_phone_imu(p)
    msgs = [str(w.message) for w in rec]
    assert any("2 rows repeat an earlier timestamp (first at line 4); kept the first" in m for m in msgs)
    assert any("go backwards 1 times" in m for m in msgs)  # the last row also came out of order
    np.testing.assert_array_equal(log.t_ns, [100, 200, 300])
    np.testing.assert_array_equal(log.gyro[:, 0], [1, 2, 4])  # the first 200 in file order
    assert log.provenance["rows_dropped_duplicate"] == 2


def test_non_monotonic_timestamps_stable_sort(tmp_path):
    rows = [row(100, 1, 0, 0, 0, 0, 0), row(300, 3, 0, 0, 0, 0, 0), row(200, 2, 0, 0, 0, 0, 0),
            row(400, 4, 0, 0, 0, 0, 0), row(150, 5, 0, 0, 0, 0, 0)]
    p = phone_file(tmp_path, rows)
    with pytest.warns(RelvisWarning, match=r"go backwards 2 times \(first at line 4\); sorted by time \(stable\), "
                                           r"3 rows moved"):
        log = read_phone_imu(p)
    np.testing.assert_array_equal(log.t_ns, [100, 150, 200, 300, 400])
    np.testing.assert_array_equal(log.gyro[:, 0], [1, 5, 2, 3, 4])
    assert log.provenance["rows_sorted"] == 3 and log.provenance["rows_dropped_duplicate"] == 0


@pytest.mark.parametrize("text", ["", "\n\n  \n"])
def test_empty_file(tmp_path, text):
    p = write(tmp_path, text)
    with pytest.raises(InputError, match=f"{p}: empty file"):
        read_phone_imu(p)
    with pytest.raises(InputError, match="empty file"):
        read_imu(p)


def test_header_only(tmp_path):
    p = write(tmp_path, PHONE_HEADER + "\n\n")
    with pytest.raises(InputError, match=f"{p}: no data rows after the header"):
        read_phone_imu(p)


def test_wrong_field_count_is_an_error(tmp_path):
    p = phone_file(tmp_path, [row(1), "2,0,0", row(3)])
    with pytest.raises(InputError, match=r":3: expected 7 fields \(as in the header\), found 3"):
        read_phone_imu(p)
    p = phone_file(tmp_path, [row(1), row(2) + ",5", row(3)])
    with pytest.raises(InputError, match="found 8"):
        read_phone_imu(p)


def test_trailing_empty_fields_are_ignored(tmp_path):
    p = phone_file(tmp_path, [row(1) + ",", row(2) + ",,"], header=PHONE_HEADER + ",")
    log = read_phone_imu(p)
    assert len(log) == 2 and log.provenance["warnings"] == []


def test_cut_off_last_line_dropped_with_warning(tmp_path):
    p = write(tmp_path, PHONE_HEADER + "\n" + row(1) + "\n" + row(2) + "\n3,0.1,0.2")
    with pytest.warns(RelvisWarning, match="last line is cut off"):
        log = read_phone_imu(p)
    assert len(log) == 2 and log.provenance["rows_dropped_truncated"] == 1 and log.provenance["rows_read"] == 3
    p = write(tmp_path, PHONE_HEADER + "\n3,0.1,0.2", "b.csv")
    with pytest.raises(InputError, match="no complete data rows"):
        read_phone_imu(p)


@pytest.mark.parametrize("cell", ["1e30", "1e999999", "-1e999999999", "9223372036.854775808"])
def test_time_out_of_int64_range(tmp_path, cell):
    """Any finite number past int64 ns is out of range, however large its exponent (1e999999 used to overflow the
    decimal context to Infinity: an OverflowError; a huge exponent is rejected before building the integer)."""
    p = write(tmp_path, f"t,gx,gy,gz\n1,0,0,0\n{cell},0,0,0\n")
    t0 = time.perf_counter()
    with pytest.raises(InputError, match=rf":3: column 't': time out of the int64 nanosecond range .*{cell}"):
        read_csv_imu(p, columns={"t": "t", "gyro_x": "gx", "gyro_y": "gy", "gyro_z": "gz"}, units={"t": "s"})
    assert time.perf_counter() - t0 < 1


def test_100k_rows_is_fast(tmp_path):
    n = 100_000
    rng = np.random.default_rng(0)
    t = 1_700_000_000_000_000_000 + np.arange(n, dtype=np.int64) * 5_000_000
    v = rng.normal(size=(n, 6))
    lines = "\n".join(f"{a}," + ",".join(f"{x:.9g}" for x in r) for a, r in zip(t.tolist(), v.tolist(), strict=True))
    p = write(tmp_path, ASL_HEADER + "\n" + lines + "\n", "data.csv")
    t0 = time.perf_counter()
    log = read_imu(p)
    elapsed = time.perf_counter() - t0
    assert len(log) == n and log.t_ns[-1] == t[-1]
    np.testing.assert_allclose(log.stack(), v, rtol=1e-8)
    assert elapsed < 10.0, f"{elapsed:.2f} s for {n} rows"


# --------------------------------------------------------------------------------------------------------------
# the real recordings


@needs_phone
def test_phone_walk_real():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        log = read_imu(PHONE)
    assert log.provenance["format"] == "phone" and len(log) == 2238
    assert 100 < log.rate_hz < 112
    assert log.sensors == ("gyro", "accel") and log.mag is None
    assert np.all(np.diff(log.t_ns) > 0)
    raw = np.loadtxt(PHONE, delimiter=",", skiprows=1)
    np.testing.assert_array_equal(log.t_ns, raw[:, 0].astype(np.int64))
    np.testing.assert_array_equal(log.stack(), raw[:, 1:])
    assert 9.3 < np.median(np.linalg.norm(log.accel, axis=1)) < 10.3
    assert log.provenance["rows_dropped_nan"] == log.provenance["rows_sorted"] == 0


@needs_xio
def test_xio_fusion_real():
    log = read_imu(XIO)
    assert log.provenance["format"] == "xio"
    raw = np.loadtxt(XIO, delimiter=",", skiprows=1)
    # the data README says 13,513 samples; the file has 13,514 data rows and none is dropped
    assert len(log) == raw.shape[0] == 13514 and log.provenance["rows_read"] == 13514
    assert 95 < log.rate_hz < 105 and log.duration_s == pytest.approx(135.326642)
    assert np.abs(log.t_ns - np.rint(raw[:, 0] * 1e9)).max() <= 1
    np.testing.assert_allclose(log.gyro, raw[:, 1:4] * np.pi / 180, rtol=1e-15, atol=0)
    np.testing.assert_allclose(log.accel, raw[:, 4:7] * 9.80665, rtol=1e-15, atol=0)
    np.testing.assert_allclose(log.mag, raw[:, 7:10] * 1e-6, rtol=1e-15, atol=0)
    assert 9.3 < np.median(np.linalg.norm(log.accel, axis=1)) < 10.3  # gravity, at rest most of the time
    assert 20e-6 < np.median(np.linalg.norm(log.mag, axis=1)) < 70e-6  # the Earth's field, in tesla
    upd = log.provenance["updates"]["mag"]
    assert 15 < upd["update_hz"] < 25 and upd["held_fraction"] > 0.5
    assert any(n.startswith("mag updates at about") for n in log.provenance["notes"])
    assert log.provenance["updates"]["gyro"]["held_fraction"] < 0.05
    assert log.provenance["conversions"]["mag"] == "uT -> T (x1e-06)"
