"""End to end: ``relvis run`` frames/s against decode-only frames/s of the same file, same machine, same run.

For each video and backend, the contenders are interleaved (decode-only, then the pipeline, ``--repeats`` times);
each figure is the median. Decode-only is the frame source's own loop (OpenCV's ``cv2.VideoCapture`` frames, or
NVDEC's device frames with one device sync at the end). The pipeline is :class:`relvis_warp.pipeline.Pipeline`
with the CLI's defaults (k = 2, every map axis the IMU log has plus time, histograms), no plots, optionally
``--features fast``. A third contender feeds host frames already in memory through
:class:`relvis_warp.stream.FrameStream` (the Python API) and reports its bytes/s against the pinned upload ceiling
measured in the same process.

Usage::

    python benchmarks/stream_e2e.py VIDEO [VIDEO ...] [--device cuda:0] [--backend opencv nvdec]
        [--imu imu.csv --imu-format phone --frames-csv frames.csv] [--features fast] [--repeats 3] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time


def decode_only(path: str, backend: str, device: str, max_frames: int | None) -> tuple[int, float]:
    import warp as wp

    from relvis_warp.io import open_source

    src = open_source(path, backend=backend, device=device)
    n = 0
    t = time.perf_counter()
    for _ts, _frame in src:
        n += 1
        if max_frames and n >= max_frames:
            break
    if wp.get_device(device).is_cuda:
        wp.synchronize_device(device)
    dt = time.perf_counter() - t
    src.close()
    return n, dt


def pipeline(path: str, backend: str, device: str, a) -> tuple[int, float]:
    from relvis_warp.io import open_source, read_imu, with_frame_timestamps
    from relvis_warp.pipeline import Pipeline, PipelineConfig

    src = open_source(path, backend=backend, device=device)
    if a.frames_csv:
        src = with_frame_timestamps(src, a.frames_csv, reference="frame_mid")
    imu = read_imu(a.imu, format=a.imu_format) if a.imu else None
    feats = tuple(a.features.split(",")) if a.features else ()
    cfg = PipelineConfig(out=tempfile.mkdtemp(), device=device, plots=False, progress=False, features=feats,
                         max_frames=a.max_frames)
    t = time.perf_counter()
    s = Pipeline(cfg).run(src, imu)
    dt = time.perf_counter() - t
    if s.error:
        raise RuntimeError(s.error)
    return s.frames, dt


def host_api(shape, device: str, frames: int) -> dict:
    """Host frames from memory through FrameStream.step, against the pinned upload ceiling of the same bytes."""
    import numpy as np
    import warp as wp

    from relvis_warp.stream import FrameStream

    rng = np.random.default_rng(0)
    host = [rng.integers(0, 256, size=shape, dtype=np.uint8) for _ in range(4)]
    st = FrameStream(shape, 2, n_maps=7, batch=32, device=device)
    s = np.ones(7)
    for i in range(8):
        st.step(host[i % 4], s * (1 + i))
    st.read()
    wp.synchronize_device(device)
    t = time.perf_counter()
    for i in range(frames):
        st.step(host[i % 4], s * (1 + i % 7))
        if st.pending == st.batch:
            st.flush()
    st.read()
    wp.synchronize_device(device)
    dt = time.perf_counter() - t
    n = int(np.prod(shape))
    pin = wp.empty(n, dtype=wp.uint8, device="cpu", pinned=True)
    dst = wp.empty(n, dtype=wp.uint8, device=device)
    for _ in range(5):
        wp.copy(dst, pin)
    wp.synchronize_device(device)
    t = time.perf_counter()
    reps = 200
    for _ in range(reps):
        wp.copy(dst, pin)
    wp.synchronize_device(device)
    ceiling = n * reps / (time.perf_counter() - t)
    got = n * frames / dt
    return {"contender": "FrameStream.step, host frames", "shape": list(shape), "frames": frames,
            "fps": frames / dt, "bytes_per_s": got, "pinned_h2d_bytes_per_s": ceiling, "share": got / ceiling}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("videos", nargs="+")
    p.add_argument("--device", default="cpu")
    p.add_argument("--backend", nargs="+", default=["opencv"])
    p.add_argument("--imu")
    p.add_argument("--imu-format", default="phone")
    p.add_argument("--frames-csv")
    p.add_argument("--features", default="")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--max-frames", type=int, default=None)
    p.add_argument("--host-api", default="", help="also time host frames through FrameStream, e.g. 1080x1920x3")
    p.add_argument("--json")
    a = p.parse_args(argv)
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    rows = []
    for path in a.videos:
        for backend in a.backend:
            try:
                decode_only(path, backend, a.device, 30)  # warm: codec, kernels, caches
                pipeline(path, backend, a.device, a)
                d, r = [], []
                for _ in range(a.repeats):
                    n, dt = decode_only(path, backend, a.device, a.max_frames)
                    d.append(n / dt)
                    m, dt = pipeline(path, backend, a.device, a)
                    r.append(m / dt)
                row = {"video": path, "backend": backend, "device": a.device, "features": a.features,
                       "decode_fps": statistics.median(d), "run_fps": statistics.median(r),
                       "ratio": statistics.median(r) / statistics.median(d), "decode_frames": n, "run_frames": m,
                       "repeats": a.repeats}
            except Exception as e:  # noqa: BLE001 - one failed contender must not lose the others
                row = {"video": path, "backend": backend, "device": a.device, "error": f"{type(e).__name__}: {e}"}
            rows.append(row)
            print(json.dumps(row), flush=True)
    if a.host_api:
        try:
            shape = tuple(int(v) for v in a.host_api.split("x"))
            row = host_api(shape, a.device, 300)
        except Exception as e:  # noqa: BLE001
            row = {"contender": "host api", "error": f"{type(e).__name__}: {e}"}
        rows.append(row)
        print(json.dumps(row), flush=True)
    if a.json:
        with open(a.json, "a") as f:
            for r in rows:
                f.write(json.dumps(r) + "\n")
    print(f"{'video':40s} {'backend':8s} {'decode f/s':>11s} {'run f/s':>9s} {'ratio':>6s}", file=sys.stderr)
    for r in rows:
        if "decode_fps" in r:
            print(f"{r['video'][-40:]:40s} {r['backend']:8s} {r['decode_fps']:11.1f} {r['run_fps']:9.1f} "
                  f"{r['ratio']:6.2f}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
