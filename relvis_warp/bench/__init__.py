"""``relvis bench``: the machine's ceilings and every kernel family in one run, against baselines.

One run measures, in order:

1. The ceilings: a device-to-device ``wp.copy`` of a buffer larger than the last-level cache (256 MiB on CUDA,
   64 MiB on the CPU; ``--quick``: 64 / 32 MiB); on CUDA the host-to-device upload from pinned and from pageable
   memory; on the CPU a host memory probe (``np.copyto`` single-threaded, and split over the CPU's threads).
2. Each kernel family at the chosen sizes: ``boost``, ``rotate4d`` (four-vectors), and on uint8 RGB frames the
   superimpose step (:meth:`Superimposer.update`, k = 4), ``histogram``, sensor maps (3 and 12 maps), the fused
   pass (:meth:`FramePass.update`, k = 4, 3 maps written) and FAST (:meth:`FastDetector.detect`).
   Each row: median time and spread (IQR, min, max) over the repeats, the minimal bytes moved (``bytes_*``),
   GB/s, % of the same run's device-copy ceiling, and a baseline (NumPy / OpenCV on the CPU, PyTorch on CUDA
   when torch has CUDA, else NumPy / OpenCV on the host) with ratio = baseline time / relvis time (> 1: faster).
3. The per-frame host overhead of :meth:`FramePass.update` (kernel ``"fused pass host overhead"``): host time
   per frame of plain launches and of CUDA-graph replay (CUDA only; N/A rows on the CPU).

Inputs rotate through a ring of buffers sized so that the working set exceeds the last-level cache (4x the cache,
at most 16 inputs; each row records ``ring``, ``working_set_bytes`` and ``exceeds_cache``). CPU kernels run split
in row bands over :func:`relvis_warp.cpu_threads` threads. How each figure is timed: :mod:`.harness`.

The package, one job per module:

- :mod:`relvis_warp.bench.harness`: the timing (warm-up, CUDA graphs and events, ``perf_counter``), the ceilings,
  the round-robin timing of the CPU comparisons in ``benchmarks/``;
- :mod:`relvis_warp.bench.specs`: per kernel family the inputs, the call, the minimal bytes, the check and the
  baselines;
- :mod:`relvis_warp.bench.machine`: the machine's facts (card, drivers, CPU, caches, threads, versions, commit);
- :mod:`relvis_warp.bench.report`: the row schema, the table and the JSON lines;
- this module: the command (its options, :func:`run`, :func:`main`, :func:`add_parser`).

API: :func:`run` (returns the rows), :func:`main` (the command: ``python -m relvis_warp.bench --quick``),
:func:`add_parser` (registers ``bench`` on the ``relvis`` CLI's sub-parsers), and the byte counts
:func:`bytes_copy`, :func:`bytes_upload`, :func:`bytes_boost`, :func:`bytes_rotate4d`, :func:`bytes_superimpose`,
:func:`bytes_histogram`, :func:`bytes_sensor_maps`, :func:`bytes_fused`, :func:`bytes_fast`.
"""

from __future__ import annotations

import argparse
import re
import sys

import numpy as np
import warp as wp

from .._arrays import init
from ..errors import InputError
from ..parallel import cpu_threads
from .harness import Context, bytes_copy, bytes_upload, ceilings, measure
from .machine import blas_threads, facts
from .report import COLUMNS, JsonLines, format_row, run_footer, run_header, table_header, vector_label
from .specs import (
    OVERHEAD_TINY,
    bytes_boost,
    bytes_fast,
    bytes_fused,
    bytes_histogram,
    bytes_rotate4d,
    bytes_sensor_maps,
    bytes_superimpose,
    fast_spec,
    fused_spec,
    histogram_spec,
    measure_overhead,
    sensor_spec,
    superimpose_spec,
    vector_spec,
)

__all__ = [
    "run", "main", "add_parser", "table_header", "format_row", "BenchError", "Rows", "COLUMNS", "KERNELS",
    "blas_threads",
    "bytes_copy", "bytes_upload", "bytes_boost", "bytes_rotate4d", "bytes_superimpose", "bytes_histogram",
    "bytes_sensor_maps", "bytes_fused", "bytes_fast",
]

EXIT_OK, EXIT_BUG, EXIT_INPUT, EXIT_INTERRUPT = 0, 1, 2, 130

#: kernel families, in the order they run (``--kernels`` takes these names; "ceilings" always run first)
KERNELS = ("boost", "rotate4d", "superimpose", "histogram", "sensor_maps", "fused", "fast", "overhead")
_ALIASES = {"superimpose_step": "superimpose", "sensor_map": "sensor_maps", "maps": "sensor_maps",
            "fused_pass": "fused", "host_overhead": "overhead", "ceiling": "ceilings"}
VECTOR_KERNELS = ("boost", "rotate4d")
FRAMES = {"180p": (180, 320), "360p": (360, 640), "720p": (720, 1280), "1080p": (1080, 1920), "4k": (2160, 3840),
          "2160p": (2160, 3840)}
DEFAULT_VECTORS, QUICK_VECTORS = (1 << 20, 1 << 24), (1 << 16,)
DEFAULT_FRAMES, QUICK_FRAMES = ("720p", "1080p", "4K"), ("180p",)


class BenchError(InputError):
    """A bad option (unknown kernel or size, bad device, an unwritable ``--json``): the command exits with 2 and
    one line on stderr.

    Args:
        problem: the message, naming the option, e.g. ``"--sizes: cannot read '12q'"``.

    Raises:
        Nothing beyond what the interpreter raises.

    Examples:
        >>> from relvis_warp.bench import BenchError
        >>> from relvis_warp.errors import InputError
        >>> issubclass(BenchError, InputError)
        True
    """


# ----------------------------------------------------------------------------------------------------------------
# options


def _parse_sizes(text: str | None, quick: bool) -> tuple[tuple[int, ...], tuple[tuple[str, int, int], ...]]:
    """``--sizes`` -> (vector counts, frames as (label, h, w)). A kind with no size given gets its defaults."""
    vectors: list[int] = []
    frames: list[tuple[str, int, int]] = []
    for tok in (t.strip() for t in (text or "").split(",")):
        if not tok:
            continue
        low = tok.lower()
        if low in FRAMES:
            h, w = FRAMES[low]
            frames.append(("4K" if low == "4k" else low, h, w))
            continue
        m = re.fullmatch(r"(\d+)x(\d+)", low)
        if m:
            w, h = int(m.group(1)), int(m.group(2))
            if w < 1 or h < 1:
                raise BenchError(f"--sizes: frame size {tok!r} must be at least 1x1")
            frames.append((f"{w}x{h}", h, w))
            continue
        m = re.fullmatch(r"(\d+)([kmg]?)", low)
        if m:
            n = int(m.group(1)) << {"": 0, "k": 10, "m": 20, "g": 30}[m.group(2)]
            if n < 1:
                raise BenchError(f"--sizes: vector count {tok!r} must be at least 1")
            vectors.append(n)
            continue
        raise BenchError(f"--sizes: cannot read {tok!r}; expected frame sizes ({', '.join(sorted(set(FRAMES)))}, or "
                         f"WIDTHxHEIGHT such as 640x360) or four-vector counts (1M, 16M, 65536)")
    if not vectors:
        vectors = list(QUICK_VECTORS if quick else DEFAULT_VECTORS)
    if not frames:
        frames = [(s if s == "4K" else s, *FRAMES[s.lower()]) for s in (QUICK_FRAMES if quick else DEFAULT_FRAMES)]
    return tuple(dict.fromkeys(vectors)), tuple(dict.fromkeys(frames))


def _parse_kernels(text: str | None) -> tuple[str, ...]:
    if not text:
        return KERNELS
    picked = []
    for tok in (t.strip().lower() for t in text.split(",")):
        if not tok:
            continue
        name = _ALIASES.get(tok, tok)
        if name == "ceilings":
            continue  # always measured
        if name not in KERNELS:
            raise BenchError(f"--kernels: unknown kernel {tok!r}; choose from ceilings, {', '.join(KERNELS)}")
        picked.append(name)
    return tuple(k for k in KERNELS if k in picked)


def _parse_dtypes(text: str | None) -> tuple[np.dtype, ...]:
    out = []
    for tok in (t.strip().lower() for t in (text or "float32").split(",")):
        if not tok:
            continue
        if tok not in ("float32", "float64", "f32", "f64"):
            raise BenchError(f"--dtype: expected float32 and/or float64, got {tok!r}")
        out.append(np.dtype(np.float32 if tok in ("float32", "f32") else np.float64))
    if not out:
        raise BenchError("--dtype: give float32, float64 or both")
    return tuple(dict.fromkeys(out))


def _options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--device", default=None, help='"cpu" or "cuda:0" (default: CUDA when present)')
    p.add_argument("--quick", action="store_true",
                   help="small sizes and 3 repeats: a smoke run that takes seconds (CI)")
    p.add_argument("--sizes", default=None,
                   help="comma-separated: frame sizes (720p, 1080p, 4K, 180p, 360p, WIDTHxHEIGHT) for the frame "
                        "kernels and four-vector counts (1M, 16M, 65536) for boost and rotate4d; a kind not named "
                        "keeps its defaults (720p,1080p,4K and 1M,16M; --quick: 180p and 64K)")
    p.add_argument("--repeats", type=int, default=None,
                   help="timed samples per measurement (default 10 on the CPU, 30 on CUDA; --quick: 3)")
    p.add_argument("--kernels", default=None, help=f"comma-separated subset of {','.join(KERNELS)} (default: all; "
                                                   "the ceilings always run)")
    p.add_argument("--dtype", default="float32", help="four-vector dtypes: float32, float64 or both (default float32)")
    p.add_argument("--json", default=None, metavar="PATH", help="also write JSON lines, one row per measurement")
    p.add_argument("--no-graph", action="store_true",
                   help="CUDA: time plain launches (events around B calls) instead of CUDA-graph replay")
    p.add_argument("--no-baseline", action="store_true", help="skip the NumPy / OpenCV / PyTorch baselines")


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register the ``bench`` sub-command (with its options) on the ``relvis`` CLI's sub-parsers; run the parsed
    namespace with :func:`main`.

    Args:
        subparsers: the object ``argparse.ArgumentParser.add_subparsers`` returned.

    Returns:
        The ``bench`` sub-parser.

    Raises:
        argparse.ArgumentError: ``subparsers`` already has a ``bench`` command.
    """
    p = subparsers.add_parser("bench", help="measure the ceilings and every kernel family, with baselines",
                              description=__doc__.split("\n\n")[0])
    _options(p)
    return p


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="relvis bench", description=__doc__.split("\n\n")[0])
    _options(p)
    return p


# ----------------------------------------------------------------------------------------------------------------
# the run


class Rows(list):
    """The rows of a run (dicts with every name in :data:`COLUMNS`), in the order measured; ``failures`` lists
    ``(what, exception)`` for each measurement that raised (the run goes on without it).

    Raises:
        Nothing beyond what the interpreter raises.

    Examples:
        >>> from relvis_warp.bench import COLUMNS, Rows
        >>> rows = Rows()
        >>> rows.append({c: None for c in COLUMNS})
        >>> len(rows), rows.failures
        (1, [])
    """

    def __init__(self):
        super().__init__()
        self.failures: list[tuple[str, BaseException]] = []


def _pick_device(device):
    try:
        return wp.get_device(device if device is not None else ("cuda:0" if wp.is_cuda_available() else "cpu"))
    except (RuntimeError, ValueError, TypeError):
        raise BenchError(f"--device: unknown or unavailable device {device!r} (have "
                         f"{', '.join(str(d) for d in wp.get_devices())})") from None


def _cuda_torch(dev, baselines: bool):
    """torch, when the baselines run on a CUDA device and torch has CUDA; else None."""
    if not (dev.is_cuda and baselines):
        return None
    try:
        import torch
    except ImportError:
        return None
    return torch if torch.cuda.is_available() else None


def _plan(picked, vectors, frames, dtypes):
    """``(what, measure(ctx))`` for each measurement after the ceilings, in the order they run; ``measure`` returns
    a spec to time or None where it emits its rows itself."""
    for kern in picked:
        if kern in VECTOR_KERNELS:
            for dt in dtypes:
                for n in vectors:
                    yield f"{kern} {vector_label(n)} {dt.name}", lambda c, k=kern, n=n, dt=dt: vector_spec(c, k, n, dt)
            continue
        todo = list(frames)
        if kern == "overhead":
            todo = [(f"{OVERHEAD_TINY[1]}x{OVERHEAD_TINY[0]}", *OVERHEAD_TINY)] + todo
        for label, h, w in todo:
            what = f"{kern} {label}"
            if kern == "sensor_maps":
                for m in (3, 12):
                    yield f"{what} x{m}", lambda c, a=(label, h, w, m): sensor_spec(c, *a)
            elif kern == "overhead":
                yield what, lambda c, a=(label, h, w): measure_overhead(c, *a)
            else:
                build = {"superimpose": superimpose_spec, "histogram": histogram_spec, "fused": fused_spec,
                         "fast": fast_spec}[kern]
                yield what, lambda c, f=build, a=(label, h, w): f(c, *a)


def run(device=None, *, quick: bool = False, sizes: str | None = None, repeats: int | None = None,
        kernels: str | None = None, dtype: str = "float32", json_path: str | None = None, graphs: bool = True,
        baselines: bool = True, out=None, err=None, quiet: bool = False) -> Rows:
    """Measure the ceilings, then the chosen kernel families; print the table as rows come and, with
    ``json_path``, write one JSON line per row as it is measured.

    Args:
        device: ``"cpu"``, ``"cuda:0"``, a ``wp.Device``; None: CUDA when present, else the CPU.
        quick: small sizes and 3 repeats (a smoke run: seconds).
        sizes: comma-separated frame sizes (``720p``, ``4K``, ``640x360``) and four-vector counts (``1M``,
            ``65536``), as ``--sizes``; a kind not named keeps its defaults.
        repeats: timed samples per measurement (None: 10 on the CPU, 30 on CUDA, 3 with ``quick``).
        kernels: comma-separated subset of :data:`KERNELS` (None: all; the ceilings always run).
        dtype: four-vector dtypes, ``"float32"``, ``"float64"`` or ``"float32,float64"``.
        json_path: also write the rows as JSON lines to this file.
        graphs: CUDA-graph replay where a step can be captured (False is ``--no-graph``).
        baselines: time the baselines (False is ``--no-baseline``).
        out: the table's stream (None: stdout).
        err: the stream of the failure lines (None: stderr).
        quiet: print nothing on ``out``.

    Returns:
        :class:`Rows`. A measurement that raises is reported on ``err`` as one line, recorded in
        ``Rows.failures`` and skipped; the others still run.

    Raises:
        BenchError: a bad option (before anything is measured).
        KeyboardInterrupt: the run was interrupted (the JSON lines so far are written and closed).
    """
    out = sys.stdout if out is None else out
    err = sys.stderr if err is None else err
    init()  # the package's one quiet start of Warp
    picked = _parse_kernels(kernels)
    vectors, frames = _parse_sizes(sizes, quick)
    dtypes = _parse_dtypes(dtype)
    if repeats is not None and (isinstance(repeats, bool) or not isinstance(repeats, (int, np.integer))
                                or repeats < 1):
        raise BenchError(f"--repeats: expected a positive integer, got {repeats!r}")
    dev = _pick_device(device)
    reps = int(repeats) if repeats is not None else (3 if quick else (30 if dev.is_cuda else 10))
    sink = None
    if json_path:
        try:
            sink = JsonLines(json_path)
        except OSError as e:
            raise BenchError(f"--json: cannot write {json_path}: {e.strerror or e}") from None
    import cv2  # here, not at import: the CLI quiets OpenCV's logging before cv2 loads

    torch = _cuda_torch(dev, baselines)
    rows = Rows()

    def say(line):
        if not quiet:
            print(line, file=out, flush=True)

    def emit(r):
        rows.append(r)
        say(format_row(r))
        if sink is not None:
            sink.write(r)

    meta = facts(dev, torch, cv2)
    ctx = Context(device=dev, quick=quick, repeats=reps, warmup=1 if quick else 2, graphs=graphs,
                  baselines=baselines, cache=meta["cache_bytes"], facts=meta, emit=emit, torch=torch, cv2=cv2)
    threads = "CUDA" if dev.is_cuda else f"Warp CPU launches in row bands on {cpu_threads()} threads"
    say(run_header(dev, meta, threads, reps))
    say(table_header())

    def attempt(what, fn):
        try:
            fn()
        except Exception as e:  # a kernel that fails does not stop the others
            rows.failures.append((what, e))
            print(f"relvis: error: {what}: {type(e).__name__}: {e}", file=err, flush=True)

    def one(build):
        spec = build(ctx)
        if spec is not None:
            emit(measure(ctx, spec))

    try:
        with wp.ScopedDevice(dev):
            attempt("ceilings", lambda: ceilings(ctx))
            for what, build in _plan(picked, vectors, frames, dtypes):
                attempt(what, lambda b=build: one(b))
    finally:
        ctx.frame_cache.clear()
        if sink is not None:
            sink.close()
    if ctx.ceiling_gbps:
        say(run_footer(ctx.ceiling, ctx.ceiling_gbps, None if dev.is_cuda else cpu_threads()))
    return rows


def main(args=None) -> int:
    """Run the command: :func:`run` with the options, errors as one line on stderr.

    Args:
        args: the ``argparse.Namespace`` of :func:`add_parser`'s sub-command, or a list of command-line strings
            (None: ``sys.argv[1:]``).

    Returns:
        The exit code: 0 done; 2 a bad option (one line on stderr, nothing measured); 1 a measurement failed (the
        others are printed and written); 130 interrupted.

    Raises:
        SystemExit: from argparse, for ``--help`` or options it cannot parse (``args`` given as strings).
    """
    if args is None or isinstance(args, (list, tuple)):
        args = _parser().parse_args(args)
    try:
        rows = run(args.device, quick=args.quick, sizes=args.sizes, repeats=args.repeats, kernels=args.kernels,
                   dtype=args.dtype, json_path=args.json, graphs=not args.no_graph, baselines=not args.no_baseline)
    except BenchError as e:
        print(f"relvis: error: {e}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print("relvis: interrupted", file=sys.stderr)
        return EXIT_INTERRUPT
    return EXIT_BUG if rows.failures else EXIT_OK
