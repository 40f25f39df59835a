"""The ``relvis`` command line.

Commands:
  relvis demo [--out DIR]                  the built-in synthetic road scene through the whole pipeline
  relvis run VIDEO --out DIR [options]     a video file (and an IMU log) through the pipeline
  relvis info VIDEO                        what the container says about a video
  relvis bench [--quick] [--device D]      every kernel against the machine's measured ceilings and baselines

Exit codes: 0 done; 2 bad input or unusable output (one line on stderr, no traceback; every option is checked
before any work starts); 3 the stream stopped early (a truncated or corrupt file, a size change: the frames before
are written and valid); 130 interrupted (Ctrl-C) and 143 terminated (SIGTERM): the frames done are written and
valid; 1 an unexpected internal error (with a traceback: a bug). In every case but bad options, ``summary.json``
says how the run ended and lists only files that exist.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

from . import bench
from ._arrays import get_device, init
from .errors import InputError

__all__ = ["entry", "main"]

EXIT_OK, EXIT_BUG, EXIT_INPUT, EXIT_PARTIAL, EXIT_INTERRUPT, EXIT_TERMINATED = 0, 1, 2, 3, 130, 143


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="relvis", description="Relativistic image processing with NVIDIA Warp kernels.")
    sub = p.add_subparsers(dest="cmd", required=True)

    def common(sp, out_default=None):
        sp.add_argument("--out", default=out_default, required=out_default is None, help="output directory")
        sp.add_argument("--device", default=None, help='"cpu", "cuda:0" (default: CUDA when present)')
        sp.add_argument("--k", type=int, default=2, help="frames superimposed (sliding window, Eq. 48; default 2)")
        sp.add_argument("--maps", default="accel,gyro,mag,time",
                        help="sensor map groups, comma-separated: accel,gyro,mag,time (default: all present)")
        sp.add_argument("--delta", type=float, default=128.0, help="Eq. 55's delta (default 128: scale 1)")
        sp.add_argument("--max-frames", type=int, default=None, help="stop after this many frames")
        sp.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
        sp.add_argument("--features", default="", help="detectors per frame, comma-separated: fast,brisk,orb,sift "
                        "(fast runs on the device)")
        sp.add_argument("--correspondence", action="store_true",
                        help="match each frame with the one before; record the vanishing point (Fig. 19-20)")
        sp.add_argument("--quiet", action="store_true", help="no progress bar and no summary line")

    d = sub.add_parser("demo", help="run the built-in synthetic scene (no files needed)")
    common(d, "./relvis-demo")
    d.add_argument("--frames", type=int, default=120, help="frames to render (default 120)")
    d.add_argument("--size", default="640x360", help="WIDTHxHEIGHT (default 640x360)")
    d.add_argument("--seed", type=int, default=0)

    r = sub.add_parser("run", help="process a video file (and an IMU log)")
    r.add_argument("video", help="video file, or an image-sequence folder with cam0/data.csv")
    common(r)
    r.add_argument("--imu", default=None, help="IMU log (CSV)")
    r.add_argument("--imu-format", default="auto", choices=["auto", "asl", "phone", "xio", "csv"],
                   help="the IMU log's layout (default auto: detected from its header)")
    r.add_argument("--imu-columns", default=None,
                   help="--imu-format csv: the column of each field, e.g. t=time,gyro_x=gx,gyro_y=gy,gyro_z=gz")
    r.add_argument("--frames-csv", default=None, help="per-frame sensor-clock timestamps (frame_number, timestamp_ns)")
    r.add_argument("--frame-time", default="frame_mid", choices=["start", "exposure_mid", "frame_mid"],
                   help="which instant of a frames-CSV row is the frame's time: exposure start, exposure middle, or "
                        "the middle of exposure and rolling-shutter readout (default)")
    r.add_argument("--time-shift-ns", type=int, default=0, help="t_imu = t_cam + shift (Kalibr's convention)")
    r.add_argument("--backend", default="auto", choices=["auto", "opencv", "pyav", "nvdec"],
                   help="video decoder: nvdec (GPU, the nvdec extra; frames stay on the device), opencv, pyav; auto "
                        "(default): nvdec when the run's device is CUDA and PyNvVideoCodec is installed, else opencv")

    i = sub.add_parser("info", help="print what the container says about a video")
    i.add_argument("video")

    bench.add_parser(sub)
    return p


def _config(a, out, **extra):
    """Every option checked before any thread or Warp work starts (PipelineConfig validates the values)."""
    from .pipeline import PipelineConfig

    if a.k < 1:
        raise InputError(f"--k must be >= 1, got {a.k}")
    if a.max_frames is not None and a.max_frames < 1:
        raise InputError(f"--max-frames must be >= 1, got {a.max_frames}")
    maps = tuple(m.strip() for m in a.maps.split(",") if m.strip())
    feats = tuple(f.strip() for f in a.features.split(",") if f.strip())
    cfg = PipelineConfig(out=out, k=a.k, maps=maps, delta=a.delta, device=a.device, max_frames=a.max_frames,
                         plots=not a.no_plots, progress=False if a.quiet else None, features=feats,
                         correspondence=a.correspondence, **extra)
    get_device(cfg.device)  # an unknown device is bad input, said now
    return cfg


def _report(summary, quiet: bool) -> int:
    for w in summary.warnings:
        print(f"relvis: warning: {w}", file=sys.stderr)
    if not quiet:
        line = (f"relvis: {summary.frames} frames in {summary.seconds:.1f} s ({summary.fps:.1f} frames/s) on "
                f"{summary.device}; wrote {', '.join(summary.outputs)} to {summary.config['out']}")
        print(line)
    if summary.interrupted:
        how = "terminated" if summary.stopped == "terminated" else "interrupted"
        print(f"relvis: {how} after {summary.frames} frames; the records so far are in "
              f"{summary.config['out']}", file=sys.stderr)
        return EXIT_TERMINATED if how == "terminated" else EXIT_INTERRUPT
    if summary.error:
        print(f"relvis: stopped after {summary.frames} frames: {summary.error}", file=sys.stderr)
        return EXIT_PARTIAL
    return EXIT_OK


def _demo(a) -> int:
    from .io.synthetic import SyntheticScene
    from .pipeline import Pipeline

    try:
        w, h = (int(v) for v in a.size.lower().split("x"))
    except ValueError:
        raise InputError(f"--size: expected WIDTHxHEIGHT such as 640x360, got {a.size!r}") from None
    cfg = _config(a, a.out)
    scene = SyntheticScene(width=w, height=h, n_frames=a.frames, seed=a.seed, device=cfg.device)
    source = scene.source(device_frames=True)
    summary = Pipeline(cfg).run(source, scene.imu())
    return _report(summary, a.quiet)


def _run(a) -> int:
    from .io import open_source, read_imu, with_frame_timestamps
    from .pipeline import Pipeline

    cfg = _config(a, a.out, shift_ns=a.time_shift_ns)
    cols = None
    if a.imu_columns is not None:
        if a.imu_format != "csv":
            raise InputError("--imu-columns goes with --imu-format csv")
        from .io.imu import parse_columns

        cols = parse_columns(a.imu_columns)
    elif a.imu and a.imu_format == "csv":
        raise InputError("--imu-format csv needs --imu-columns (e.g. t=time,gyro_x=gx,...); or use --imu-format auto")
    imu = None
    if a.imu:
        imu = read_imu(a.imu, format=a.imu_format, columns=cols) if cols else read_imu(a.imu, format=a.imu_format)
    try:
        source = open_source(a.video, backend=a.backend, device=cfg.device)
    except ImportError as e:  # the decoder's optional package is missing: a user error, said in one line
        raise InputError(str(e)) from None
    if a.frames_csv:
        source = with_frame_timestamps(source, a.frames_csv, reference=a.frame_time)
    summary = Pipeline(cfg).run(source, imu)
    return _report(summary, a.quiet)


def _info(a) -> int:
    from .io import open_source

    with open_source(a.video) as src:
        print(json.dumps(src.info(), indent=2, default=str))
    return EXIT_OK


def _quiet_decoders():
    """OpenCV's and FFmpeg's own log lines ("moov atom not found", ...) would come before relvis's one-line message;
    the CLI reports decoding problems itself. Set before cv2 is imported; a user's own settings win."""
    import os

    os.environ.setdefault("OPENCV_LOG_LEVEL", "ERROR")
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")  # AV_LOG_QUIET


def _one_line_warnings():
    """A warning raised outside a run's loop (e.g. while aligning) prints as one 'relvis: warning:' line."""
    import warnings

    def show(message, category, filename, lineno, file=None, line=None):
        print(f"relvis: warning: {message}", file=sys.stderr)

    warnings.showwarning = show


def _on_sigterm():
    """SIGTERM ends a run like Ctrl-C (flushed, closed, exit 143): the handler raises in the main thread."""
    import signal

    from .pipeline import Terminated

    def handler(signum, frame):
        raise Terminated()

    try:
        signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread (an embedding application): leave its handlers alone
        pass


def main(argv=None) -> int:
    """Run one ``relvis`` command: parse the options, then demo, run, info or bench (:func:`relvis_warp.bench.main`).

    Args:
        argv: the command line after ``relvis`` (a list of strings); None: ``sys.argv[1:]``.

    Returns:
        The exit code: 0 done; 2 bad input or unusable output (one ``relvis: error:`` line on stderr); 3 the stream
        stopped early (the frames before are written); 130 interrupted; 143 terminated (SIGTERM); bench: 1 when a
        measurement failed.

    Raises:
        SystemExit: from argparse, for ``--help`` or options it cannot parse (exit code 2, its usage on stderr).
        Exception: an unexpected internal error (a bug), with its traceback.
    """
    a = _parser().parse_args(argv)
    _quiet_decoders()  # before anything imports cv2
    init()  # Warp's start-up lines and its "no CUDA driver" notice are not the CLI's output
    _on_sigterm()
    _one_line_warnings()
    try:
        if a.cmd == "bench":
            return bench.main(a)
        return {"demo": _demo, "run": _run, "info": _info}[a.cmd](a)
    except (InputError, ValueError) as e:
        # InputError is bad input by definition; a ValueError here comes from validating the user's settings
        print(f"relvis: error: {e}", file=sys.stderr)
        return EXIT_INPUT
    except FileNotFoundError as e:
        print(f"relvis: error: {e.filename or e}: no such file", file=sys.stderr)
        return EXIT_INPUT
    except PermissionError as e:
        print(f"relvis: error: {e.filename or e}: permission denied", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt as e:
        from .pipeline import Terminated

        term = isinstance(e, Terminated)
        print(f"relvis: {'terminated' if term else 'interrupted'}", file=sys.stderr)
        return EXIT_TERMINATED if term else EXIT_INTERRUPT


def entry() -> None:
    """The ``relvis`` console script: :func:`main` on ``sys.argv``, then a prompt exit.

    Once main has returned every output is complete, so a SIGINT / SIGTERM from then on is ignored, and the
    interpreter's teardown (half a second of freeing Warp's modules and arrays, during which Python no longer
    handles signals) is skipped after the exit handlers ran.

    Returns:
        Never: the process exits with :func:`main`'s code.

    Raises:
        SystemExit: from argparse, for ``--help`` or options it cannot parse.
    """
    import atexit
    import signal

    rc = main()
    for n in (signal.SIGINT, signal.SIGTERM):
        signal.signal(n, signal.SIG_IGN)
    atexit._run_exitfuncs()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(rc)


if __name__ == "__main__":  # pragma: no cover
    entry()
