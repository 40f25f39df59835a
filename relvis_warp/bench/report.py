"""What a benchmark prints and writes: the row schema, the fixed-width table, JSON lines, round-robin tables.

- :data:`COLUMNS`: every key of a ``relvis bench`` row (measurement, ceiling, baseline, machine facts);
- :func:`table_header` / :func:`format_row`: the stdout table, one line per row;
- :func:`run_header` / :func:`run_footer`: the lines before and after it;
- :class:`JsonLines`: one JSON object per row, flushed as each row is measured;
- :func:`rounds_table`: the text table of the round-robin CPU comparisons in ``benchmarks/``;
- :func:`mib` and :func:`vector_label`: the size labels the rows use.
"""

from __future__ import annotations

import json

__all__ = ["COLUMNS", "JsonLines", "format_row", "mib", "rounds_table", "run_footer", "run_header", "table_header",
           "vector_label"]

#: the keys of every row, in this order
COLUMNS = (
    "kernel", "impl", "size", "n", "shape", "dtype", "device", "seconds", "spread", "seconds_min", "seconds_max",
    "repeats", "batch", "timing", "ring", "working_set_bytes", "exceeds_cache", "bytes", "gbps", "ceiling",
    "ceiling_gbps", "pct_of_ceiling", "baseline", "baseline_device", "baseline_threads", "baseline_timing",
    "baseline_seconds",
    "baseline_spread", "baseline_gbps", "ratio", "threads", "verified", "note",
    "card", "driver", "nvidia_driver", "cache_bytes", "cpu_count", "warp", "numpy", "opencv", "torch", "python",
    "commit", "commit_dirty", "date",
)

_TABLE = (("kernel", 26, "<"), ("impl", 15, "<"), ("size", 10, "<"), ("dtype", 7, "<"), ("median ms", 10, ">"),
          ("IQR ms", 9, ">"), ("GB/s", 8, ">"), ("% ceil", 6, ">"), ("baseline", 34, "<"), ("base ms", 10, ">"),
          ("ratio", 8, ">"), ("timing", 0, "<"))


def mib(n: int) -> str:
    """A byte count in MiB for labels.

    Args:
        n: bytes.

    Returns:
        E.g. ``"64 MiB"``, ``"0.5 MiB"``.

    Raises:
        Nothing beyond what the interpreter raises.
    """
    return f"{n / (1 << 20):g} MiB"


def vector_label(n: int) -> str:
    """The size label of n four-vectors: binary suffixes where exact.

    Args:
        n: the count.

    Returns:
        ``"64K"``, ``"1M"``, ``"16M"``, ``"1G"``, or the plain number (``"1000"``).

    Raises:
        Nothing beyond what the interpreter raises.
    """
    for shift, suffix in ((30, "G"), (20, "M"), (10, "K")):
        if n >= 1 << shift and n % (1 << shift) == 0:
            return f"{n >> shift}{suffix}"
    return str(n)


def _cell(v, width, align):
    s = str(v)
    if width and len(s) > width:
        s = s[: width - 1] + "~"
    return f"{s:{align}{width}}" if width else s


def _ms(v):
    return "N/A" if v is None else f"{v * 1e3:.4g}"


def table_header() -> str:
    """The column names of the table rows :func:`format_row` prints, fixed width.

    Returns:
        One line, trailing spaces stripped.

    Raises:
        Nothing beyond what the interpreter raises.
    """
    return "  ".join(_cell(h, w, a) for h, w, a in _TABLE).rstrip()


def format_row(row: dict) -> str:
    """One row of the stdout table (fixed-width columns; a value wider than its column is cut with ``~``, except
    the last, timing, which runs on).

    Args:
        row: a row with every key of :data:`COLUMNS` (None where not measured).

    Returns:
        One line, trailing spaces stripped: times in ms (``N/A`` for an unmeasured time), GB/s, % of the ceiling,
        the baseline and its ms, the ratio (``1.23x``) and the timing method.

    Raises:
        KeyError: ``row`` lacks a column the table prints.
    """
    r = row
    vals = (r["kernel"], r["impl"], r["size"], r["dtype"], _ms(r["seconds"]),
            "" if r["spread"] is None else _ms(r["spread"]),
            "" if r["gbps"] is None else f"{r['gbps']:.1f}",
            "" if r["pct_of_ceiling"] is None else f"{r['pct_of_ceiling']:.0f}",
            r["baseline"] or "", "" if r["baseline_seconds"] is None else _ms(r["baseline_seconds"]),
            "" if r["ratio"] is None else f"{r['ratio']:.2f}x", r["timing"] or "")
    return "  ".join(_cell(v, w, a) for v, (_, w, a) in zip(vals, _TABLE, strict=True)).rstrip()


def run_header(device, facts: dict, threads: str, repeats: int) -> str:
    """The first line of a ``relvis bench`` run: device, card, threads, cache, versions, commit, date, repeats.

    Args:
        device: the ``wp.Device`` measured (printed as ``cpu`` / ``cuda:0``).
        facts: :func:`relvis_warp.bench.machine.facts` of the run.
        threads: how the kernels run, e.g. ``"CUDA"`` or ``"Warp CPU launches in row bands on 2 threads"``.
        repeats: timed samples per measurement.

    Returns:
        One line.

    Raises:
        KeyError: ``facts`` lacks a key :func:`~relvis_warp.bench.machine.facts` returns.
    """
    cache = facts["cache_bytes"]
    return (f"relvis bench: {device} ({facts['card']}; {threads}; cache {mib(cache) if cache else 'unknown'}), "
            f"Warp {facts['warp']}, NumPy {facts['numpy']}, OpenCV {facts['opencv']}"
            + (f", torch {facts['torch']}" if facts["torch"] else "")
            + (f", CUDA driver {facts['driver']}" if facts["driver"] else "")
            + f", commit {(facts['commit'] or 'unknown')[:10]}{' (modified)' if facts['commit_dirty'] else ''}, "
            f"{facts['date']}, {repeats} repeats")


def run_footer(ceiling: str, ceiling_gbps: float, cpu_threads: int | None = None) -> str:
    """The last line of a run: the ceiling every row's % refers to, and how to read GB/s and the ratio.

    Args:
        ceiling: the ceiling's name, e.g. ``"d2d copy 256 MiB (wp.copy)"``.
        ceiling_gbps: its GB/s.
        cpu_threads: the CPU kernels' threads (CPU runs); None on CUDA.

    Returns:
        One line.

    Raises:
        Nothing beyond what the interpreter raises.
    """
    return (f"ceiling: {ceiling} = {ceiling_gbps:.1f} GB/s; GB/s counts each kernel's minimal traffic; "
            "ratio = baseline time / relvis time (> 1: relvis faster)"
            + ("" if cpu_threads is None else f"; CPU kernels on {cpu_threads} threads (RELVIS_CPU_THREADS)"))


class JsonLines:
    """A JSON-lines file of rows, one object per line, flushed after each (a run cut short keeps what it measured).

    Args:
        path: the file to create (or truncate).

    Raises:
        OSError: the file cannot be opened for writing.

    Examples:
        >>> import json, os, tempfile
        >>> from relvis_warp.bench.report import JsonLines, mib
        >>> tmp = tempfile.TemporaryDirectory()
        >>> path = os.path.join(tmp.name, "rows.jsonl")
        >>> out = JsonLines(path)
        >>> out.write({"kernel": "boost", "n": 4})
        >>> out.close()
        >>> with open(path) as f:
        ...     [json.loads(line) for line in f]
        [{'kernel': 'boost', 'n': 4}]
        >>> mib(3 * 2**20)
        '3 MiB'
        >>> tmp.cleanup()
    """

    def __init__(self, path):
        self.path = path
        self._fh = open(path, "w")

    def write(self, row: dict) -> None:
        """Append one row and flush.

        Args:
            row: a JSON-serialisable dict.

        Returns:
            None.

        Raises:
            TypeError: a value JSON cannot encode.
            ValueError: the file is closed.
        """
        self._fh.write(json.dumps(row) + "\n")
        self._fh.flush()

    def close(self) -> None:
        """Close the file (again: nothing).

        Returns:
            None.

        Raises:
            OSError: the final flush fails (a full disk).
        """
        self._fh.close()

    def __enter__(self) -> JsonLines:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def rounds_table(rows: list[dict], keys: tuple[str, ...], base) -> str:
    """A text table of round-robin results, each row with its ratio to its group's baseline row.

    Args:
        rows: dicts with every name in ``keys`` and ``impl``, ``threads`` and ``ms`` (median milliseconds).
        keys: the columns that group rows (rows with equal values are compared with each other), printed first.
        base: ``base(row) -> bool``: whether a row is its group's reference (the first such row is used).

    Returns:
        The table, one line per row after the header; ``ratio`` = ms / the reference's ms (``-`` where the group has
        no reference).

    Raises:
        KeyError: a row lacks one of ``keys``, ``impl``, ``threads`` or ``ms``.
    """
    head = " ".join(f"{k:>10}" for k in keys)
    lines = [f"{head} {'impl':40} {'thr':>4} {'median ms':>10} {'ratio':>7}"]
    for r in rows:
        same = [b for b in rows if all(b[k] == r[k] for k in keys)]
        ref = next((b for b in same if base(b)), None)
        ratio = f"{r['ms'] / ref['ms']:6.2f}x" if ref else "      -"
        vals = " ".join(f"{r[k]!s:>10}" for k in keys)
        lines.append(f"{vals} {r['impl']:40} {r['threads']!s:>4} {r['ms']:10.3f} {ratio}")
    return "\n".join(lines)
