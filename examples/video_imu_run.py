"""A video and an IMU log through ``relvis run``'s path, and the records read back with pyarrow.

With ``--source phone`` (or ``auto`` when it is there) it runs the phone recording in ``../shared/data/phone-walk``
(``video.mp4``, ``imu.csv``, ``frames.csv``); otherwise, or when it is absent, it writes a short synthetic clip with
``cv2.VideoWriter`` and an IMU CSV in the phone layout into ``--out`` and runs those.

    python examples/video_imu_run.py --out /tmp/relvis-video-imu
    python examples/video_imu_run.py --source phone --frames 60 --device cuda:0 --out /tmp/phone
"""

from __future__ import annotations

import argparse
import os
import sys

import cv2
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
PHONE = os.path.join(HERE, "..", "..", "shared", "data", "phone-walk")


def write_synthetic(out: str, frames: int, width: int, height: int, fps: float = 30.0) -> tuple[str, str]:
    """A moving-bar clip (MJPG in AVI, which every OpenCV build writes) and a 200 Hz IMU log covering it."""
    video = os.path.join(out, "clip.avi")
    writer = cv2.VideoWriter(video, cv2.VideoWriter_fourcc(*"MJPG"), fps, (width, height))
    if not writer.isOpened():
        raise SystemExit(f"cv2.VideoWriter cannot write {video}")
    for i in range(frames):
        img = np.full((height, width, 3), 40, np.uint8)
        x = (4 * i) % width
        img[:, x:x + 6] = (60, 200, 90)
        writer.write(img)
    writer.release()
    imu = os.path.join(out, "imu.csv")
    t = np.arange(0.0, frames / fps + 0.1, 1 / 200.0)
    with open(imu, "w") as f:
        f.write("timestamp_ns,gyro_x_rad_s,gyro_y_rad_s,gyro_z_rad_s,accel_x_m_s2,accel_y_m_s2,accel_z_m_s2\n")
        for ti in t:
            f.write(f"{int(round(ti * 1e9))},{0.1 * np.sin(ti):.6f},0,0.05,{0.3 * np.cos(ti):.6f},0,9.81\n")
    return video, imu


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="video-imu-run", help="output folder (created)")
    ap.add_argument("--source", choices=("auto", "synthetic", "phone"), default="auto",
                    help="phone: the phone-walk recording; synthetic: a clip written here; auto: phone if present")
    ap.add_argument("--frames", type=int, default=24, help="frames to process (default 24)")
    ap.add_argument("--size", default="96x64", help="synthetic clip size WxH (default 96x64)")
    ap.add_argument("--k", type=int, default=2, help="superimposition window (default 2)")
    ap.add_argument("--device", default="cpu", help="Warp device (default cpu)")
    args = ap.parse_args(argv)

    import pyarrow.parquet as pq

    from relvis_warp.pipeline import PipelineConfig, run_video

    os.makedirs(args.out, exist_ok=True)
    phone = os.path.isfile(os.path.join(PHONE, "video.mp4"))
    if args.source == "phone" and not phone:
        print(f"no phone recording at {os.path.normpath(PHONE)}: using a synthetic clip")
    if args.source != "synthetic" and phone:
        video, imu, frames_csv = (os.path.join(PHONE, n) for n in ("video.mp4", "imu.csv", "frames.csv"))
        print(f"source: phone recording {os.path.normpath(PHONE)}")
    else:
        w, h = (int(v) for v in args.size.lower().split("x"))
        video, imu = write_synthetic(args.out, args.frames, w, h)
        frames_csv = None
        print(f"source: synthetic clip {video} ({args.frames} frames, {w}x{h}) and {imu}")

    run = os.path.join(args.out, "run")
    config = PipelineConfig(out=run, k=args.k, maps=("accel", "gyro"), device=args.device,
                            max_frames=args.frames, plots=False)
    summary = run_video(video, config, imu=imu, imu_format="phone", frames_csv=frames_csv)
    print(f"run: {summary.frames} frames, stopped: {summary.stopped}")
    if summary.error:
        print(f"error: {summary.error}", file=sys.stderr)
        return 1

    table = pq.read_table(os.path.join(run, "frames.parquet"))
    print(f"frames.parquet: {table.num_rows} rows, {table.num_columns} columns")
    show = [c for c in ("frame", "timestamp_ns", "imu_in_range", "k", "n_peak_g", "lam_gyro_x", "green_gyro_x")
            if c in table.column_names]
    for name in show:
        values = [round(v, 4) if isinstance(v, float) else v for v in table.column(name).to_pylist()[:5]]
        print(f"  {name:<14} {values}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
