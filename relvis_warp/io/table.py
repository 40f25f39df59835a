"""Delimited text tables (CSV): the one reader behind every CSV file relvis-warp reads.

:func:`read_table` gives a :class:`Table`: the header, the rows as text cells and the file line each row starts on;
the table finds columns by header name (:meth:`Table.find_columns`) and converts them (:meth:`Table.floats`,
:meth:`Table.times`). :func:`read_header` reads only the header. The IMU readers (:mod:`.imu`), the frame
timestamp log (:mod:`.sync`), the image sequence's ``data.csv`` (:mod:`.video`) and the run records' CSV read back
by :mod:`relvis_warp.plot` all go through it.

The rules (the same in both engines below):

* UTF-8 text (a leading byte-order mark is skipped), the ``csv`` module's excel dialect with the given delimiter
  (quotes, doubled quotes, quoted line breaks);
* a blank row (no field holding anything but whitespace) is skipped; a row's line is the 1-based file line it
  starts on;
* ``header=True``: the first row is the header (names stripped; with ``strip_hash`` a leading ``#`` of the first
  name is dropped, as in ``#timestamp [ns]``; empty trailing names are dropped). Every row must have as many
  fields as the header; extra empty trailing fields are dropped, and a short *last* row (a recording cut off
  mid-write) is dropped and counted in :attr:`Table.truncated`. A file without rows is an error;
* ``header=False``: every row is a row, with any number of fields;
* errors are :class:`~relvis_warp.errors.InputError` with one line naming the file and, where there is one, the
  line, the column and the value (``path:line: column 'name': problem (value '...')``).

Two engines give the same table, the same values and the same errors. With pyarrow installed (the ``stream``
extra) a plain file (ASCII after the header line, no quote character, no NUL, ``\\r`` only in ``\\r\\n``, no
blank line between rows, no line past the csv module's field limit) is parsed by pyarrow's multithreaded CSV
reader into text columns, and a column whose every cell has the plain form of a number (``-12``, ``1.5e-3``,
``nan``, ``inf``; times: decimals with at most the unit's digits after the point) is converted by pyarrow: the
values Python's ``float`` / ``int`` / ``decimal`` give, bit for bit (both round correctly; the forms pyarrow takes
and Python does not, ``0x1f`` and ``nan(...)``, are sent to Python). Anything else takes the exact path: the whole
file through the ``csv`` module (``Table.engine == "python"``), or one column through Python's conversions, which
locate a bad cell. A 100k-row, 7-column IMU log is read and converted in about 0.1 s with pyarrow, 0.6 s without.
"""

from __future__ import annotations

import csv
import decimal
import os
from collections.abc import Mapping

import numpy as np

from ..errors import InputError

__all__ = ["TIME_UNITS", "Table", "read_header", "read_table"]

TIME_UNITS = {"s": 9, "ms": 6, "us": 3, "ns": 0}
"""Time unit -> power of ten that turns it into nanoseconds (the units :meth:`Table.times` takes)."""

_BOM = b"\xef\xbb\xbf"
# Python's str.strip() whitespace within ASCII, but for the line breaks (which never occur inside a plain cell)
_BLANK_RE = r"^[ \t\x0b\x0c\x1c-\x1f]*$"
# cells pyarrow converts exactly as Python does (anything else takes Python's conversion, which locates bad cells)
_FLOAT_RE = r"^[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?$|^[+-]?(?i:nan|inf|infinity)$"
_INT_RE = r"^-?[0-9]+$"
_FIXED_RE = r"^(?P<neg>-?)(?P<int>[0-9]+)(?:\.(?P<frac>[0-9]*))?$"
# unbounded exponents: a cell such as 1e999999999 stays a (finite, out of range) number, not an Infinity
_DEC_CTX = decimal.Context(prec=60, Emax=decimal.MAX_EMAX, Emin=decimal.MIN_EMIN, traps=[decimal.InvalidOperation])
_INT64 = np.iinfo(np.int64)


def _pyarrow():
    """``(pyarrow, pyarrow.compute, pyarrow.csv)``, or None without pyarrow (tests replace it to force Python)."""
    try:
        import pyarrow as pa
        import pyarrow.compute as pc
        import pyarrow.csv as pacsv
    except ImportError:
        return None
    return pa, pc, pacsv


class Table:
    """A delimited text file as read by :func:`read_table`: header, text rows, the line of each row.

    Args:
        path: the file the table was read from (named in every error).
        header: the column names (stripped), or None for a table read with ``header=False``.
        lines: ``(R,)`` int64, the 1-based file line each row starts on.
        rows: the rows as lists of text cells (the Python engine's storage), or None.
        columns: the columns as pyarrow string arrays (the pyarrow engine's storage), or None.
        truncated: short last rows dropped (0 or 1).

    Raises:
        Nothing beyond what building the attributes raises: tables come from :func:`read_table`, which checks
        the file.

    Examples:
        >>> import os, tempfile
        >>> from relvis_warp.io.table import read_header, read_table
        >>> tmp = tempfile.TemporaryDirectory()
        >>> path = os.path.join(tmp.name, "t.csv")
        >>> with open(path, "w") as f:
        ...     _ = f.write("time,value\\n0.0,1.5\\n0.1,2.5\\n")
        ...
        >>> read_header(path)
        ['time', 'value']
        >>> t = read_table(path)
        >>> t.header, t.column(1)
        (['time', 'value'], ['1.5', '2.5'])
        >>> t.floats(1).tolist()
        [1.5, 2.5]
        >>> tmp.cleanup()
    """

    def __init__(self, path: str, header: list[str] | None, lines: np.ndarray, *, rows: list[list[str]] | None = None,
                 columns: list | None = None, truncated: int = 0):
        self.path = path
        #: the column names, or None (``header=False``)
        self.header = header
        #: ``(R,)`` int64 1-based line of each row
        self.lines = np.asarray(lines, dtype=np.int64)
        #: short last rows dropped (a line cut off mid-write)
        self.truncated = int(truncated)
        #: which engine parsed the file: ``"pyarrow"`` or ``"python"``
        self.engine = "pyarrow" if columns is not None else "python"
        self._rows = rows
        self._columns = columns

    def __len__(self) -> int:
        return int(self.lines.shape[0])

    def __repr__(self) -> str:
        cols = len(self.header) if self.header is not None else "?"
        return f"Table({self.path!r}, {len(self)} rows x {cols} columns, engine={self.engine!r})"

    @property
    def rows(self) -> list[list[str]]:
        """The rows as lists of text cells (built from the columns once, for a table the pyarrow engine read)."""
        if self._rows is None:
            cols = [c.to_pylist() for c in self._columns]
            self._rows = [list(r) for r in zip(*cols, strict=True)] if cols else [[] for _ in range(len(self))]
        return self._rows

    def column(self, i: int) -> list[str]:
        """Column ``i``'s text cells.

        Args:
            i: the column index (a value of :meth:`find_columns`).
        Returns:
            One ``str`` per row.
        Raises:
            IndexError: ``i`` is not a column (or, for ``header=False``, a row has fewer fields).
        """
        if self._columns is not None:
            return self._columns[i].to_pylist()
        return [r[i] for r in self._rows]

    def cell(self, j: int, i: int) -> str:
        """The text of row ``j``, column ``i``.

        Args:
            j: the row index (0-based; its file line is ``lines[j]``).
            i: the column index.
        Returns:
            The cell as read (not stripped).
        Raises:
            IndexError: no such row or column.
        """
        if self._columns is not None:
            return self._columns[i][j].as_py()
        return self._rows[j][i]

    def find_columns(self, wanted: Mapping[str, str], key=None) -> dict[str, int]:
        """The column index of each wanted header name.

        Args:
            wanted: canonical name -> header name, e.g. ``{"t": "timestamp_ns"}``.
            key: a function applied to both the header names and the wanted names before comparing (e.g. one that
                drops a unit in brackets); default: compare as they are.
        Returns:
            canonical name -> column index.
        Raises:
            InputError: a wanted name that appears more than once in the header; names that are missing (all of
                them named in one message with the header found).
        """
        key = key or (lambda s: s)
        index: dict[str, int] = {}
        for i, h in enumerate(self.header or ()):
            k = key(h)
            index[k] = -1 if k in index else i  # -1: ambiguous
        found, missing = {}, []
        for canon, name in wanted.items():
            i = index.get(key(name))
            if i is None:
                missing.append(name)
            elif i < 0:
                raise InputError("column appears more than once in the header", path=self.path, column=name)
            else:
                found[canon] = i
        if missing:
            raise InputError(f"missing column{'s' if len(missing) > 1 else ''} {', '.join(map(repr, missing))} "
                             f"(header: {', '.join(self.header or ())})", path=self.path)
        return found

    def floats(self, i: int) -> np.ndarray:
        """Column ``i`` as numbers, as Python's ``float`` reads them; an empty cell is NaN.

        Args:
            i: the column index.
        Returns:
            ``(R,)`` float64 (``nan`` / ``inf`` cells give NaN / infinity).
        Raises:
            InputError: a cell that is not a number, naming its line, column and value.
        """
        fast = self._arrow_floats(i)
        if fast is not None:
            return fast
        col = self.column(i)
        try:
            return np.fromiter(map(float, col), dtype=np.float64, count=len(col))
        except ValueError:
            pass
        out = np.empty(len(col), dtype=np.float64)
        for j, s in enumerate(col):
            s2 = s.strip()
            if not s2:
                out[j] = np.nan
                continue
            try:
                out[j] = float(s2)
            except ValueError:
                raise InputError("not a number", path=self.path, line=int(self.lines[j]),
                                 column=self._name(i), value=s) from None
        return out

    def times(self, i: int, unit: str = "ns") -> tuple[np.ndarray, np.ndarray]:
        """Column ``i`` as exact integer nanoseconds: decimal text scaled by the unit without a float round trip
        (epoch nanoseconds and decimal seconds keep every digit; half-way cases round to even).

        Args:
            i: the column index.
            unit: the column's unit, one of :data:`TIME_UNITS` (``"s"``, ``"ms"``, ``"us"``, ``"ns"``).
        Returns:
            ``(t_ns, ok)``: ``(R,)`` int64 nanoseconds and ``(R,)`` bool, False where a cell is empty or not finite
            (``nan``, ``inf``; its ``t_ns`` is 0).
        Raises:
            InputError: a cell that is not a number, or a time outside int64 nanoseconds, naming its line, column
                and value.
            KeyError: an unknown unit.
        """
        exp = TIME_UNITS[unit]
        n = len(self)
        fast = self._arrow_times(i, exp)
        if fast is not None:
            return fast, np.ones(n, dtype=bool)
        col = self.column(i)
        if exp == 0:
            try:
                return np.fromiter(map(int, col), dtype=np.int64, count=n), np.ones(n, dtype=bool)
            except (ValueError, OverflowError):
                pass
        out = np.zeros(n, dtype=np.int64)
        ok = np.ones(n, dtype=bool)
        for j, s in enumerate(col):
            s2 = s.strip()
            if not s2:
                ok[j] = False
                continue
            try:
                d = _DEC_CTX.create_decimal(s2)
            except decimal.InvalidOperation:
                raise InputError("not a number", path=self.path, line=int(self.lines[j]),
                                 column=self._name(i), value=s) from None
            if not d.is_finite():
                ok[j] = False
                continue
            # int64 ns have at most 19 digits: a larger exponent would overflow the context (Infinity) or build a
            # huge integer, so it is out of range before any conversion
            v = None if d and d.adjusted() + exp > 19 else int(
                d.scaleb(exp, _DEC_CTX).to_integral_value(decimal.ROUND_HALF_EVEN, _DEC_CTX))
            if v is None or not _INT64.min <= v <= _INT64.max:
                raise InputError(f"time out of the int64 nanosecond range (unit {unit!r})", path=self.path,
                                 line=int(self.lines[j]), column=self._name(i), value=s)
            out[j] = v
        return out, ok

    # --- the pyarrow engine's conversions ------------------------------------------------------------------------
    def _name(self, i: int):
        return self.header[i] if self.header is not None and i < len(self.header) else i + 1

    def _pyarrow_column(self, i: int, pattern: str):
        """``(pa, pc, column)`` when the table holds pyarrow columns and every cell of column ``i`` matches
        ``pattern``; else None (the caller converts in Python)."""
        if self._columns is None:
            return None
        mods = _pyarrow()
        if mods is None:
            return None
        pa, pc, _ = mods
        col = self._columns[i]
        if not pc.all(pc.match_substring_regex(col, pattern)).as_py() and len(col):
            return None
        return pa, pc, col

    def _arrow_floats(self, i: int) -> np.ndarray | None:
        """Column ``i`` as float64 by pyarrow when every cell is a plain number (the value Python's ``float`` gives:
        both round correctly); else None."""
        mods = _pyarrow() if self._columns is not None else None
        if mods is None:
            return None
        pa, pc, _ = mods
        col = self._columns[i]
        try:
            out = np.array(pc.cast(col, pa.float64()).to_numpy(), dtype=np.float64)
        except pa.ArrowInvalid:
            return None
        # what pyarrow reads is a plain number, an infinity or a NaN, or "nan(...)", which Python refuses: where a
        # NaN came out, the cells' form decides
        if np.isnan(out).any() and not pc.all(pc.match_substring_regex(col, _FLOAT_RE)).as_py():
            return None
        return out

    def _arrow_times(self, i: int, exp: int) -> np.ndarray | None:
        """Column ``i`` in ns by pyarrow when every cell is a plain decimal with at most ``exp`` fraction digits
        (exact, no rounding) and in range; else None."""
        if exp == 0:
            arrow = self._pyarrow_column(i, _INT_RE)
            if arrow is None:
                return None
            pa, pc, col = arrow
            try:
                return np.array(pc.cast(col, pa.int64()).to_numpy(), dtype=np.int64)
            except pa.ArrowInvalid:  # past int64: Python's path names the cell
                return None
        arrow = self._pyarrow_column(i, _FIXED_RE)
        if arrow is None:
            return None
        pa, pc, col = arrow
        if not len(col):
            return np.zeros(0, dtype=np.int64)
        parts = pc.extract_regex(col, _FIXED_RE).combine_chunks()
        frac = parts.field("frac")
        if pc.max(pc.utf8_length(frac)).as_py() > exp:
            return None  # rounding needed: Python's decimal path
        try:
            whole = np.asarray(pc.cast(parts.field("int"), pa.int64()).to_numpy(), dtype=np.int64)
        except pa.ArrowInvalid:
            return None
        if whole.max() > _INT64.max // 10**exp - 1:
            return None  # near or past the int64 range: Python's path decides and names the cell
        part = np.asarray(pc.cast(pc.utf8_rpad(frac, exp, "0"), pa.int64()).to_numpy(), dtype=np.int64)
        out = whole * np.int64(10**exp) + part
        neg = np.asarray(pc.equal(parts.field("neg"), "-").to_numpy(zero_copy_only=False), dtype=bool)
        out[neg] = -out[neg]
        return out


def _check_path(path, error) -> str:
    try:
        p = os.fspath(path)
    except TypeError:
        raise InputError("expected a file path", value=path) from None
    if not os.path.exists(p):
        raise error("no such file", path=p)
    if os.path.isdir(p):
        raise error("is a directory, not a file", path=p)
    return p


def _blank(row) -> bool:
    return not any(c.strip() for c in row)


def _clean_header(row: list[str], strip_hash: bool) -> list[str]:
    header = [c.strip() for c in row]
    if strip_hash and header:
        header[0] = header[0].lstrip("#").strip()
    while header and not header[-1]:
        header.pop()  # a trailing delimiter on the header line
    return header


def _check_delimiter(delimiter) -> None:
    if not isinstance(delimiter, str) or len(delimiter) != 1:
        raise InputError("delimiter must be a single character", value=delimiter)


def read_header(path, delimiter: str = ",", *, strip_hash: bool = True, error: type[InputError] = InputError
                ) -> list[str]:
    """The header of a delimited text file (its first non-blank row, cleaned as :func:`read_table` cleans it),
    without reading the rest.

    Args:
        path: the file (``str`` or ``os.PathLike``).
        delimiter: one character.
        strip_hash: drop a leading ``#`` from the first name.
        error: the exception class for a file that is missing, a directory or unreadable.
    Returns:
        The column names.
    Raises:
        InputError: not a path, a delimiter that is not one character, not UTF-8 text, malformed CSV, an empty
            file; ``error`` (an InputError by default) for a missing, directory or unreadable file.
    """
    _check_delimiter(delimiter)
    p = _check_path(path, error)
    reader = None
    try:
        with open(p, encoding="utf-8-sig", newline="") as f:
            reader = csv.reader(f, delimiter=delimiter)
            for row in reader:
                if not _blank(row):
                    return _clean_header(row, strip_hash)
    except UnicodeDecodeError:
        raise InputError("cannot read: not UTF-8 text (a binary file?)", path=p) from None
    except csv.Error as e:
        raise InputError(f"malformed CSV ({e})", path=p, line=reader.line_num if reader else None) from None
    except OSError as e:
        raise error(f"cannot read: {e.strerror or e}", path=p) from None
    raise InputError("empty file: no header line", path=p)


def read_table(path, delimiter: str = ",", *, header: bool = True, strip_hash: bool = True,
               error: type[InputError] = InputError) -> Table:
    """Read a delimited text file (see the module docstring for the rules and the two engines).

    Args:
        path: the file (``str`` or ``os.PathLike``).
        delimiter: one character (``","``, ``";"``, ``"\\t"``, ...).
        header: the first row is the header (then every row has its number of fields); False: every row is a
            row, of any length.
        strip_hash: drop a leading ``#`` from the first header name.
        error: the exception class for a file that is missing, a directory or unreadable (an image sequence's
            ``data.csv`` is media: :class:`~relvis_warp.errors.SourceError`).
    Returns:
        A :class:`Table`.
    Raises:
        InputError: not a path, a delimiter that is not one character, not UTF-8 text, malformed CSV; with
            ``header``: an empty file, a header without rows, a row with another number of fields than the
            header (but a cut-off last row), only a cut-off row. ``error`` (an InputError by default) for a
            missing, directory or unreadable file.
    """
    _check_delimiter(delimiter)
    p = _check_path(path, error)
    table = _read_pyarrow(p, delimiter, header, strip_hash)
    if table is None:
        table = _read_python(p, delimiter, header, strip_hash, error)
    return table


def _read_python(p: str, delimiter: str, header: bool, strip_hash: bool, error) -> Table:
    """The exact engine: the csv module, row by row."""
    head, rows, lines = None, [], []
    reader = None
    try:
        with open(p, encoding="utf-8-sig", newline="") as f:
            reader = csv.reader(f, delimiter=delimiter)
            end = 0
            for row in reader:
                line, end = end + 1, reader.line_num  # where the row starts (a quoted cell may span lines)
                if _blank(row):
                    continue
                if header and head is None:
                    head = _clean_header(row, strip_hash)
                    continue
                rows.append(row)
                lines.append(line)
    except UnicodeDecodeError:
        raise InputError("cannot read: not UTF-8 text (a binary file?)", path=p) from None
    except csv.Error as e:
        raise InputError(f"malformed CSV ({e})", path=p, line=reader.line_num if reader else None) from None
    except OSError as e:
        raise error(f"cannot read: {e.strerror or e}", path=p) from None
    if not header:
        return Table(p, None, np.asarray(lines, dtype=np.int64), rows=rows)
    if head is None:
        raise InputError("empty file: no header line", path=p)
    if not rows:
        raise InputError(f"no data rows after the header ({', '.join(head)})", path=p)
    table = Table(p, head, np.asarray(lines, dtype=np.int64), rows=rows)
    _check_field_counts(table)
    return table


def _check_field_counts(table: Table) -> None:
    """Every row as long as the header: extra empty trailing fields are dropped, a short last row is dropped and
    counted (a cut-off line), anything else is an error at its line."""
    rows = table.rows
    n = len(table.header)
    lens = np.fromiter((len(r) for r in rows), dtype=np.int64, count=len(rows))
    for i in np.flatnonzero(lens != n):
        row = rows[i]
        if len(row) > n and not any(c.strip() for c in row[n:]):
            rows[i] = row[:n]  # trailing empty fields
            continue
        if len(row) < n and i == len(rows) - 1:
            continue  # handled below: a cut-off last line
        raise InputError(f"expected {n} fields (as in the header), found {len(row)}", path=table.path,
                         line=int(table.lines[i]))
    if lens[-1] < n:
        line = int(table.lines[-1])
        rows.pop()
        table.lines = table.lines[:-1]
        table.truncated = 1
        if not rows:
            raise InputError(f"no complete data rows (line {line} has {lens[-1]} of {n} fields)", path=table.path)


def _read_pyarrow(p: str, delimiter: str, header: bool, strip_hash: bool) -> Table | None:
    """The fast engine: pyarrow's CSV reader on a plain file (the module docstring says which), text columns.
    None where pyarrow is absent or the file is not plain: the exact engine then reads it (and raises any error)."""
    mods = _pyarrow()
    if mods is None or not delimiter.isascii() or delimiter in "\"\r\n":
        return None
    pa, pc, pacsv = mods
    try:
        with open(p, "rb") as f:
            data = f.read()
    except OSError:
        return None
    # offsets into data, no copies: [begin, end) holds the lines after any blank ones at the end
    begin = len(_BOM) if data.startswith(_BOM) else 0
    end = len(data)
    while end > begin and data[end - 1] in b"\r\n":
        end -= 1  # blank lines at the end are skipped by either engine
    if data.find(b'"', begin) >= 0 or data.find(b"\0", begin) >= 0 or data.count(b"\r") != data.count(b"\r\n"):
        return None
    nl = data.find(b"\n", begin, end)
    stop = end if nl < 0 else nl  # the first line
    try:
        cells = data[begin:stop].removesuffix(b"\r").decode("utf-8").split(delimiter)
    except UnicodeDecodeError:
        return None
    if _blank(cells):
        return None  # blank lines at the start: the exact engine skips and numbers them
    rest = end if nl < 0 else nl + 1  # where the line after the first starts
    if data.startswith((b"\n", b"\r\n"), rest, end) or data.find(b"\n\n", rest, end) >= 0 \
            or data.find(b"\n\r\n", rest, end) >= 0:
        return None  # a blank line between rows: the exact engine skips and numbers them
    if not data.isascii() and not data[rest:end].isascii():
        return None  # non-ASCII cells: Python's whitespace and number rules are Unicode's
    limit = csv.field_size_limit()
    if end - begin > limit and _longest_line(data, begin, end) > limit:
        return None  # the csv module refuses such a field
    if header:
        head = _clean_header(cells, strip_hash)
        if len(head) != len(cells) or rest >= end:
            return None  # a trailing delimiter on the header line, or no rows: the exact engine's rules
        first_row, start = 2, rest
    else:
        head, first_row, start = None, 1, begin
    names = [f"f{i}" for i in range(len(cells))]
    try:
        t = pacsv.read_csv(
            pa.py_buffer(memoryview(data)[start:end]),
            read_options=pacsv.ReadOptions(column_names=names, encoding="utf8"),
            parse_options=pacsv.ParseOptions(delimiter=delimiter, quote_char=False, double_quote=False,
                                             escape_char=False, newlines_in_values=False, ignore_empty_lines=True),
            convert_options=pacsv.ConvertOptions(column_types={n: pa.string() for n in names}, null_values=[],
                                                 strings_can_be_null=False, quoted_strings_can_be_null=False))
    except pa.ArrowException:
        return None  # another number of fields in some row, ...: the exact engine's rules and messages
    nrows = data.count(b"\n", start, end) + 1
    if t.num_rows != nrows:
        return None
    columns = [t.column(i) for i in range(t.num_columns)]
    blank = pc.match_substring_regex(columns[0], _BLANK_RE)
    if pc.any(blank).as_py():
        for c in columns[1:]:
            blank = pc.and_(blank, pc.match_substring_regex(c, _BLANK_RE))
        if pc.any(blank).as_py():
            return None  # a row of blank fields: skipped by the exact engine
    return Table(p, head, np.arange(first_row, first_row + nrows, dtype=np.int64), columns=columns)


def _longest_line(data: bytes, begin: int, end: int) -> int:
    """The length of the longest line of ``data[begin:end]`` (without its line break)."""
    breaks = np.flatnonzero(np.frombuffer(data, dtype=np.uint8, count=end - begin, offset=begin) == 10)
    return int(np.diff(np.concatenate([[-1], breaks, [end - begin]])).max()) - 1
