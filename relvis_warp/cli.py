"""The ``relvis`` command line.

Commands:
  relvis demo [--out DIR]                  the built-in synthetic road scene through the whole pipeline
  relvis run VIDEO --out DIR [options]     a video file (and an IMU log) through the pipeline
  relvis batch INPUTS... --out DIR [opts]  many videos (files, globs, folders, manifests) on Ray Data, one dataset
  relvis info VIDEO                        what the container says about a video
  relvis bench [--quick] [--device D]      every kernel against the machine's measured ceilings and baselines

Exit codes: 0 done; 2 bad input or unusable output (one line on stderr, no traceback; every option is checked
before any work starts); 3 the stream stopped early (a truncated or corrupt file, a size change: the frames before
are written and valid); 130 interrupted (Ctrl-C) and 143 terminated (SIGTERM): the frames done are written and
valid; 1 an unexpected internal error (with a traceback: a bug). In every case but bad options, ``summary.json``
says how the run ended and lists only files that exist. ``relvis batch``: 0 every video done, 3 some failed or
partial (one line each on stderr), 2 bad arguments, 130 / 143 interrupted (finished videos kept, ``videos.parquet``
valid).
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

    b = sub.add_parser("batch", help="process many videos on Ray Data into one dataset (the scale extra)")
    b.add_argument("inputs", nargs="+", metavar="INPUTS",
                   help="video files, globs, folders, or a manifest (.csv / .parquet with a video column and optional "
                        "imu, imu_format, imu_columns, frames_csv columns)")
    common(b)
    b.add_argument("--backend", default="auto", choices=["auto", "opencv", "pyav", "nvdec"], help="video decoder")
    b.add_argument("--frame-time", default="frame_mid", choices=["start", "exposure_mid", "frame_mid"],
                   help="which instant of a frames-CSV row is the frame's time (default frame_mid)")
    b.add_argument("--time-shift-ns", type=int, default=0, help="t_imu = t_cam + shift (Kalibr's convention)")
    b.add_argument("--workers", type=int, default=1, help="videos processed at once (Ray actors; default 1)")
    b.add_argument("--gpus-per-worker", type=float, default=None,
                   help="GPUs each worker reserves (default 1 when CUDA is present, else 0)")
    b.add_argument("--address", default=None,
                   help="Ray cluster: auto or ray://host:port joins one (default: a local Ray on this machine)")
    b.add_argument("--retries", type=int, default=2,
                   help="reruns of a video whose worker process died (default 2)")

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
    from .pipeline import run_video

    cfg = _config(a, a.out, shift_ns=a.time_shift_ns)
    summary = run_video(a.video, cfg, imu=a.imu, imu_format=a.imu_format, imu_columns=a.imu_columns,
                        frames_csv=a.frames_csv, frame_time=a.frame_time, backend=a.backend)
    return _report(summary, a.quiet)


def _batch(a) -> int:
    cfg = _config(a, a.out, shift_ns=a.time_shift_ns)
    if a.workers < 1:
        raise InputError(f"--workers must be >= 1, got {a.workers}")
    if a.retries < 0:
        raise InputError(f"--retries must be >= 0, got {a.retries}")
    if a.gpus_per_worker is not None and not a.gpus_per_worker >= 0:
        raise InputError(f"--gpus-per-worker must be >= 0, got {a.gpus_per_worker}")
    try:
        import ray.data  # noqa: F401
    except ImportError:
        raise InputError("relvis batch needs Ray Data: pip install 'relvis-warp[scale]'") from None
    from .batch import resolve_inputs, run_batch

    jobs = resolve_inputs(a.inputs)
    log = os.path.join(a.out, "batch.log")
    os.makedirs(a.out, exist_ok=True)
    res = run_batch(jobs, a.out, cfg, backend=a.backend, frame_time=a.frame_time, workers=a.workers,
                    gpus_per_worker=a.gpus_per_worker, address=a.address, retries=a.retries,
                    progress=False if a.quiet else None, log=log)
    bad = [r for r in res.rows if r["status"] in ("failed", "partial")]
    for r in bad:
        why = r.get("error") or "stopped early"
        why = why[len(r["path"]) + 2:] if why.startswith(r["path"] + ": ") else why  # the path is said once
        print(f"relvis: {r['status']}: {r['path']}: {why}", file=sys.stderr)
    frames = sum(r["frames"] or 0 for r in res.rows if r.get("run_id") == res.run_id)
    if not a.quiet:
        counts = ", ".join(f"{res.count(s)} {s}" for s in ("done", "partial", "failed", "pending") if res.count(s))
        skipped = len(res.rows) - res.processed
        el = max(res.seconds, 1e-9)
        before = f" ({skipped} done before, skipped)" if skipped else ""
        print(f"relvis: batch of {len(res.rows)} videos: {counts}{before}; {res.processed} run in {res.seconds:.1f} s "
              f"({res.processed / el:.2f} videos/s, {frames / el:.1f} frames/s); dataset {a.out}/frames")
    if res.stopped != "end":
        print(f"relvis: {res.stopped}; the finished videos are kept, videos.parquet lists the rest as pending",
              file=sys.stderr)
        return EXIT_TERMINATED if res.stopped == "terminated" else EXIT_INTERRUPT
    return EXIT_PARTIAL if bad else EXIT_OK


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
    """Run one ``relvis`` command: parse the options, then demo, run, batch, info or bench
    (:func:`relvis_warp.bench.main`).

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
        return {"demo": _demo, "run": _run, "batch": _batch, "info": _info}[a.cmd](a)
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
