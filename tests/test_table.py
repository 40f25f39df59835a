"""The CSV reader (relvis_warp.io.table): its rules, and the pyarrow engine giving exactly what the csv module gives."""

import os

import numpy as np
import pytest
from conftest import DATA
from hypothesis import given, settings
from hypothesis import strategies as st

from relvis_warp.errors import InputError, SourceError
from relvis_warp.io import table as T
from relvis_warp.io.table import TIME_UNITS, read_header, read_table

HAS_PYARROW = T._pyarrow() is not None
needs_pyarrow = pytest.mark.skipif(not HAS_PYARROW, reason="pyarrow is not installed")


@pytest.fixture
def python_engine(monkeypatch):
    """pyarrow made absent: the csv module reads every file."""
    monkeypatch.setattr(T, "_pyarrow", lambda: None)


def write(tmp_path, data, name="t.csv"):
    p = tmp_path / name
    p.write_bytes(data if isinstance(data, bytes) else data.encode())
    return str(p)


def summary(path, **kw):
    """Everything a table gives (or the error), for comparing the two engines."""
    try:
        t = read_table(path, **kw)
    except InputError as e:
        return ("error", type(e).__name__, str(e))
    out = {"header": t.header, "rows": t.rows, "lines": t.lines.tolist(), "truncated": t.truncated,
           "len": len(t), "columns": []}
    width = len(t.header) if t.header is not None else min((len(r) for r in t.rows), default=0)
    for i in range(width):
        col = {"text": t.column(i), "cells": [t.cell(j, i) for j in range(len(t))]}
        try:
            col["floats"] = t.floats(i).view(np.int64).tolist()  # bit for bit (NaN payloads, -0.0)
        except InputError as e:
            col["floats"] = str(e)
        for unit in TIME_UNITS:
            try:
                v, ok = t.times(i, unit)
                col[unit] = (v.tolist(), ok.tolist())
            except InputError as e:
                col[unit] = str(e)
        out["columns"].append(col)
    return out


def both_engines(monkeypatch, path, **kw):
    """The table by pyarrow (when installed and the file is plain) and by the csv module: equal in every part."""
    fast = summary(path, **kw)
    with monkeypatch.context() as m:
        m.setattr(T, "_pyarrow", lambda: None)
        exact = summary(path, **kw)
    assert fast == exact
    return fast


CASES = {
    "plain": "t,a,b\n1,2.5,-3\n2,1e-3,4\n",
    "crlf": "t,a,b\r\n1,2.5,-3\r\n2,1e-3,4\r\n",
    "bom": b"\xef\xbb\xbft,a\n1,2\n",
    "hash header": "# t [ns],a\n1,2\n",
    "no final newline": "t,a\n1,2\n3,4",
    "blank lines at the end": "t,a\n1,2\n\n\n",
    "blank lines inside": "t,a\n\n1,2\n\r\n3,4\n",
    "blank lines first": "\n  \nt,a\n1,2\n",
    "row of blank fields": "t,a\n1,2\n , \n3,4\n",
    "whitespace cells": "t,a\n 1 , 2 \n\t3,4\n",
    "header trailing delimiter": "t,a,\n1,2,\n3,4,,\n",
    "trailing empty fields": "t,a\n1,2,\n3,4, ,\n",
    "cut-off last row": "t,a,b\n1,2,3\n4,5",
    "only a cut-off row": "t,a,b\n4,5",
    "too many fields": "t,a\n1,2\n3,4,5\n",
    "too few fields": "t,a,b\n1,2\n3,4,5\n",
    "header only": "t,a\n",
    "empty": "",
    "blank": "\n \n",
    "quotes": 't,a\n"1","2"\n"3","x,y"\n',
    "quoted line break": 't,a\n"1","2\n3"\n4,5\n',
    "NUL": b"t,a\n1,\x002\n",
    "lone CR": "t,a\r1,2\r3,4\r",
    "not UTF-8": b"t,a\n1,\xff\n",
    "non-ASCII cell": "t,a\n1,\u00b5\n2,\u0663\n",
    "non-ASCII header": "t [\u00b5s],a\n1,2\n",
    "missing values": "t,a\n1,\n,2\n3,nan\n4,inf\n5,-Infinity\n",
    "odd numbers": "t,a\n+1,nan(1)\n0x1,1_0\n1.,.5\n-0,1e999\n007,5e-324\n1e5,+.5e-3\n",
    "text": "t,a\n1,abc\n2,3\n",
    "long decimals": "t,a\n1.0000000001,2\n2.5,3\n-3.25,4\n",
    "int64 edges": "t,a\n9223372036854775807,1\n-9223372036854775808,2\n",
    "int64 past": "t,a\n9223372036854775808,1\n",
    "seconds edges": "t,a\n9223372036.854775807,1\n9223372035.999999999,2\n",
    "seconds past": "t,a\n9223372036.854775808,1\n",
    "huge exponent": "t,a\n1e999999999,1\n",
    "semicolons": "t;a;b\n1;2;3\n",
    "one column": "t\n1\n  \n2\n",
}


@pytest.mark.parametrize("name", list(CASES))
def test_engines_agree(tmp_path, monkeypatch, name):
    p = write(tmp_path, CASES[name])
    delimiter = ";" if name == "semicolons" else ","
    both_engines(monkeypatch, p, delimiter=delimiter)
    both_engines(monkeypatch, p, delimiter=delimiter, header=False)
    both_engines(monkeypatch, p, delimiter=delimiter, strip_hash=False)


@needs_pyarrow
def test_plain_files_take_pyarrow(tmp_path):
    for name in ("plain", "crlf", "bom", "no final newline", "blank lines at the end", "missing values"):
        assert read_table(write(tmp_path, CASES[name])).engine == "pyarrow", name
    for name in ("quotes", "blank lines inside", "cut-off last row", "non-ASCII cell", "row of blank fields"):
        assert read_table(write(tmp_path, CASES[name])).engine == "python", name


@needs_pyarrow
@pytest.mark.parametrize("name, unit", [("phone-walk/imu.csv", "ns"), ("phone-walk/frames.csv", "ns"),
                                        ("xio-fusion/sensor_data.csv", "s")])
def test_real_recordings_take_pyarrow(monkeypatch, name, unit):
    path = os.path.join(DATA, name)
    if not os.path.exists(path):
        pytest.skip(f"{name} is absent")

    def read():
        t = read_table(path)
        return t, t.times(0, unit), [t.floats(i) for i in range(1, len(t.header))]

    (fast, (ft, fok), ff) = read()
    with monkeypatch.context() as m:
        m.setattr(T, "_pyarrow", lambda: None)
        (exact, (et, eok), ef) = read()
    assert fast.engine == "pyarrow" and exact.engine == "python"
    assert fast.header == exact.header and np.array_equal(fast.lines, exact.lines) and fast.rows == exact.rows
    assert np.array_equal(ft, et) and np.array_equal(fok, eok)
    assert all(np.array_equal(a.view(np.int64), b.view(np.int64)) for a, b in zip(ff, ef, strict=True))


def test_without_pyarrow_the_csv_module_reads(tmp_path, python_engine):
    t = read_table(write(tmp_path, CASES["plain"]))
    assert t.engine == "python" and t.header == ["t", "a", "b"] and t.lines.tolist() == [2, 3]
    np.testing.assert_array_equal(t.floats(1), [2.5, 1e-3])


def test_rules(tmp_path):
    t = read_table(write(tmp_path, CASES["blank lines inside"]))
    assert t.header == ["t", "a"] and t.rows == [["1", "2"], ["3", "4"]] and t.lines.tolist() == [3, 5]
    t = read_table(write(tmp_path, CASES["hash header"]))
    assert t.header == ["t [ns]", "a"]
    assert read_table(write(tmp_path, CASES["hash header"]), strip_hash=False).header == ["# t [ns]", "a"]
    t = read_table(write(tmp_path, CASES["cut-off last row"]))
    assert len(t) == 1 and t.truncated == 1
    t = read_table(write(tmp_path, CASES["quoted line break"]))
    assert t.rows == [["1", "2\n3"], ["4", "5"]] and t.lines.tolist() == [2, 4]  # the line a row starts on
    t = read_table(write(tmp_path, "#c\n1,a.png,x\n2\n"), header=False)
    assert t.header is None and t.rows == [["#c"], ["1", "a.png", "x"], ["2"]] and t.lines.tolist() == [1, 2, 3]
    v, ok = read_table(write(tmp_path, CASES["missing values"])).times(0, "s")
    assert v.tolist() == [1_000_000_000, 0, 3_000_000_000, 4_000_000_000, 5_000_000_000] and ok.tolist() == \
        [True, False, True, True, True]


@pytest.mark.parametrize("name, message", [
    ("too many fields", r"t\.csv:3: expected 2 fields \(as in the header\), found 3$"),
    ("too few fields", r"t\.csv:2: expected 3 fields \(as in the header\), found 2$"),
    ("only a cut-off row", r"t\.csv: no complete data rows \(line 2 has 2 of 3 fields\)$"),
    ("header only", r"t\.csv: no data rows after the header \(t, a\)$"),
    ("empty", r"t\.csv: empty file: no header line$"),
    ("blank", r"t\.csv: empty file: no header line$"),
    ("not UTF-8", r"t\.csv: cannot read: not UTF-8 text \(a binary file\?\)$"),
])
def test_reading_errors(tmp_path, name, message):
    with pytest.raises(InputError, match=message):
        read_table(write(tmp_path, CASES[name]))


@pytest.mark.parametrize("cell, call, message", [
    ("abc", "floats", r":3: column 'a': not a number \(value 'abc'\)$"),
    ("nan(1)", "floats", r":3: column 'a': not a number \(value 'nan\(1\)'\)$"),
    ("0x1", "ns", r":3: column 'a': not a number \(value '0x1'\)$"),
    ("9223372036.854775808", "s", r":3: column 'a': time out of the int64 nanosecond range \(unit 's'\) "
                                  r"\(value '9223372036.854775808'\)$"),
])
def test_cell_errors_name_file_line_column_value(tmp_path, monkeypatch, cell, call, message):
    p = write(tmp_path, f"t,a\n1,2\n3,{cell}\n")
    for absent in (False, True):
        with monkeypatch.context() as m:
            if absent:
                m.setattr(T, "_pyarrow", lambda: None)
            t = read_table(p)
            with pytest.raises(InputError, match=message):
                t.floats(1) if call == "floats" else t.times(1, call)


def test_find_columns(tmp_path):
    t = read_table(write(tmp_path, "t [ns],a [m],a [m],b\n1,2,3,4\n"))
    assert t.find_columns({"x": "t [ns]", "y": "b"}) == {"x": 0, "y": 3}
    assert t.find_columns({"x": "t"}, key=lambda s: s.split("[")[0].strip()) == {"x": 0}
    with pytest.raises(InputError, match=r"column 'a \[m\]': column appears more than once"):
        t.find_columns({"x": "a [m]"})
    with pytest.raises(InputError, match=r"missing columns 'c', 'd' \(header: t \[ns\], a \[m\], a \[m\], b\)"):
        t.find_columns({"x": "c", "y": "d", "z": "b"})


def test_read_header(tmp_path):
    assert read_header(write(tmp_path, "\n\n#t,a , b,\n1,2,3\n")) == ["t", "a", "b"]
    assert read_header(write(tmp_path, "t;a\n"), ";") == ["t", "a"]
    with pytest.raises(InputError, match="empty file"):
        read_header(write(tmp_path, " \n"))


def test_path_errors(tmp_path):
    for fn in (read_table, read_header):
        with pytest.raises(InputError, match="no such file"):
            fn(tmp_path / "absent.csv")
        with pytest.raises(SourceError, match="is a directory"):
            fn(tmp_path, error=SourceError)
        with pytest.raises(InputError, match="expected a file path"):
            fn(12.5)
        with pytest.raises(InputError, match="delimiter must be a single character"):
            fn(write(tmp_path, "t\n1\n"), "::")


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads any file")
def test_unreadable_file(tmp_path):
    p = write(tmp_path, "t\n1\n")
    os.chmod(p, 0)
    with pytest.raises(SourceError, match="cannot read"):
        read_table(p, error=SourceError)


# cells made of the characters numbers are written with (and a few others), so that most are near-misses
CELL = st.text(st.sampled_from("0123456789+-.eEnaifINFxX_ ,\t"), max_size=12) | st.sampled_from(
    ["nan", "-inf", "Infinity", "1e999", "-0", "0x10", "nan(2)", "1.5e-7", "9223372036854775807",
     "9223372036854775808", "9223372036.854775807", "1_000", " 7", "+5", ""])


@needs_pyarrow
@settings(max_examples=300, deadline=None, derandomize=True, database=None)
@given(cells=st.lists(st.tuples(CELL, CELL), min_size=1, max_size=6))
def test_engines_agree_on_any_cells(tmp_path_factory, cells):
    p = tmp_path_factory.mktemp("cells") / "c.csv"
    p.write_text("t,a\n" + "".join(f"{a},{b}\n" for a, b in cells))
    fast = summary(str(p))
    saved, T._pyarrow = T._pyarrow, lambda: None
    try:
        exact = summary(str(p))
    finally:
        T._pyarrow = saved
    assert fast == exact
