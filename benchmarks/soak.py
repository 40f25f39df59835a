"""Soak: does memory stay flat over long runs? Host RSS (and, on CUDA, device memory) after warm-up against the end.

Two runs, one after the other:

1. ``--frames`` (100,000) frames at ``--size`` (160x90) through :class:`relvis_warp.pipeline.Pipeline`, in this
   process: a generator cycles ``--cycle`` (8) pre-rendered frames of the synthetic scene with increasing timestamps
   (as ``stream_memory.py`` does), with the IMU log of a synthetic scene as long as the run, so every sensor map is
   made. RSS (psutil when installed, else ``/proc/self/statm``) and, on CUDA, the device memory in use
   (``total - free``) are sampled every ``--every`` frames once ``--warmup`` frames have gone by, and at the end.
2. ``relvis demo --frames --demo-frames (20,000) --size --demo-size (320x180) --quiet`` as a child process: its
   RSS and peak RSS (``/proc/PID/status``: VmRSS, VmHWM) are polled every ``--poll`` seconds. The warm-up point is
   ``--demo-warmup`` seconds after its first output file appears; the end is the frame loop's, the last sample
   before the records are closed or a plot or ``summary.json`` appears (the final plots import matplotlib and
   draw: tens of MB that are no part of streaming). The whole run's peak, plots included, is the demo's maximum
   resident set size from ``/usr/bin/time -v`` (else the last polled VmHWM; not ``getrusage(RUSAGE_CHILDREN)``,
   which on Linux also carries this process's own peak: see :func:`soak_demo`). On CUDA the device's memory in use
   is polled too (the whole device's, this process's context included).

"Flat" means the end value is within 5 % (``--tolerance``) of the value after warm-up, for the peak RSS and (CUDA)
the device memory. The table gives MiB; ``--json PATH`` writes every figure and the samples.

Usage: python benchmarks/soak.py [--device cpu|cuda:0] [--frames 100000] [--demo-frames 20000] [--json PATH]
       (``--demo-frames 0`` or ``--frames 0`` skips that run)
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time

MIB = 2.0**20

try:
    import psutil
except ImportError:  # optional: /proc does the same on Linux
    psutil = None


def rss_bytes(pid: int | None = None) -> int | None:
    """Resident set size of this process (or ``pid``) now, in bytes; None where neither psutil nor /proc has it."""
    if psutil is not None:
        try:
            return psutil.Process(pid).memory_info().rss
        except psutil.Error:
            return None
    try:
        with open(f"/proc/{pid or 'self'}/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return None


def peak_rss_self() -> int:
    """This process's peak RSS so far, in bytes (ru_maxrss: KiB on Linux, bytes on macOS)."""
    r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return r if sys.platform == "darwin" else r * 1024


def proc_status(pid: int) -> dict:
    """VmRSS and VmHWM (current and peak RSS) of ``pid`` in bytes from /proc/PID/status; {} where unreadable."""
    out = {}
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith(("VmRSS:", "VmHWM:")):
                    k, v = line.split(":", 1)
                    out[k] = int(v.split()[0]) * 1024
    except (OSError, ValueError):
        pass
    if "VmRSS" not in out and psutil is not None:
        r = rss_bytes(pid)
        if r is not None:
            out["VmRSS"] = r
    return out


def device_used(device: str) -> int | None:
    """Bytes in use on a CUDA device (the whole device: total - free); None on the CPU."""
    if not device.startswith("cuda"):
        return None
    import warp as wp

    d = wp.get_device(device)
    return int(d.total_memory - d.free_memory)


def growth(a, b) -> float | None:
    return None if a in (None, 0) or b is None else b / a - 1.0


# ----------------------------------------------------------------------------------------------------------------
# 1. the pipeline, in this process


def soak_pipeline(a) -> dict:
    import numpy as np
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    from relvis_warp.io.synthetic import SyntheticScene
    from relvis_warp.pipeline import Pipeline, PipelineConfig

    w, h = (int(v) for v in a.size.lower().split("x"))
    n, cycle = a.frames, a.cycle
    with SyntheticScene(width=w, height=h, n_frames=max(n, cycle), device="cpu") as scene:
        frames = [np.array(scene.render(i).numpy(), copy=True) for i in range(cycle)]
        imu = scene.imu()  # covers all n frames: the accel, gyro and mag maps are made throughout
        dt = int(round(1e9 / scene.fps))
    warmup = min(a.warmup, max(n - 1, 0))
    samples = []

    def sample(i):
        samples.append({"frame": i, "t_s": time.perf_counter() - t0, "rss": rss_bytes(), "peak_rss": peak_rss_self(),
                        "device": device_used(a.device)})

    class Source:
        """Cycles the pre-rendered frames with increasing timestamps; samples memory as it goes."""

        def __iter__(self):
            for i in range(n):
                if i >= warmup and (i - warmup) % a.every == 0:
                    sample(i)
                yield i * dt, frames[i % cycle]

    out = tempfile.mkdtemp(prefix="relvis-soak-")
    try:
        cfg = PipelineConfig(out=out, device=a.device, maps=tuple(a.maps.split(",")), plots=False, progress=False)
        t0 = time.perf_counter()
        s = Pipeline(cfg).run(Source(), imu)
        took = time.perf_counter() - t0
        sample(s.frames)  # the end, after the last batch is written and the run closed
        written = sum(os.path.getsize(os.path.join(out, f)) for f in os.listdir(out))
    finally:
        shutil.rmtree(out, ignore_errors=True)
    warm, end = samples[0], samples[-1]
    after = samples[1:]
    return {
        "run": "pipeline", "frames": s.frames, "stopped": s.stopped, "error": s.error, "size": a.size,
        "device": a.device, "maps": a.maps, "seconds": took, "fps": s.frames / took if took > 0 else None,
        "warmup_frames": warmup, "every": a.every, "output_bytes": written,
        "rss_warm": warm["rss"], "rss_end": end["rss"], "rss_max": max((x["rss"] or 0) for x in after or [end]),
        "peak_warm": warm["peak_rss"], "peak_end": end["peak_rss"],
        "device_warm": warm["device"], "device_end": end["device"],
        "device_max": max((x["device"] or 0) for x in after or [end]) if a.device.startswith("cuda") else None,
        "samples": samples,
    }


# ----------------------------------------------------------------------------------------------------------------
# 2. relvis demo, a child process


def _children(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(x) for x in f.read().split()]
    except (OSError, ValueError):
        pass
    kids = []
    for d in os.listdir("/proc") if os.path.isdir("/proc") else []:
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    if int(f.read().rsplit(")", 1)[1].split()[1]) == pid:
                        kids.append(int(d))
            except (OSError, ValueError, IndexError):
                pass
    return kids


def soak_demo(a) -> dict:
    """The demo's whole-run peak RSS comes from ``/usr/bin/time -v`` where it exists (the demo is then its child and
    this script polls the demo itself). Not from this process's ``getrusage(RUSAGE_CHILDREN)``: Python starts
    children with vfork, and Linux then carries this process's own high-water mark over into the child's ru_maxrss
    (after the pipeline run that is this process's peak, not the demo's). Without /usr/bin/time, the polled VmHWM."""
    out = tempfile.mkdtemp(prefix="relvis-soak-demo-")
    exe = shutil.which("relvis")
    demo = ([exe] if exe else [sys.executable, "-m", "relvis_warp.cli"]) + [
        "demo", "--frames", str(a.demo_frames), "--size", a.demo_size, "--out", out, "--quiet", "--device", a.device]
    gnu_time = "/usr/bin/time" if os.access("/usr/bin/time", os.X_OK) else None
    time_report = os.path.join(out, "..", os.path.basename(out) + ".time")
    cmd = [gnu_time, "-v", "-o", time_report] + demo if gnu_time else demo
    samples = []
    first_output = warm = loop_end = None
    log = tempfile.TemporaryFile("w+")
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, text=True)
    target = None if gnu_time else p.pid  # the process to poll: the demo itself
    try:
        while p.poll() is None:
            now = time.perf_counter() - t0
            if target is None:
                kids = _children(p.pid)
                target = kids[0] if kids else None
            st = proc_status(target) if target else {}
            names = os.listdir(out) if os.path.isdir(out) else []
            if first_output is None and names:
                first_output = now
            if loop_end is None and any(f.endswith((".png", ".json")) or f == "frames.parquet" for f in names):
                # the records are closed or the plots are being written: the frame loop is over
                loop_end = samples[-1] if samples else None
            if st:
                x = {"t_s": now, "rss": st.get("VmRSS"), "peak_rss": st.get("VmHWM"), "device": device_used(a.device)}
                samples.append(x)
                if warm is None and first_output is not None and now >= first_output + a.demo_warmup:
                    warm = x
            time.sleep(a.poll)
        took = time.perf_counter() - t0
        rc = p.returncode
        log.seek(0)
        text = log.read()
        peak, peak_from = None, "polled VmHWM"
        if gnu_time:
            try:
                with open(time_report) as f:
                    rep = f.read()
                for line in rep.splitlines():
                    if "Maximum resident set size" in line:
                        peak, peak_from = int(line.rsplit(":", 1)[1]) * 1024, "/usr/bin/time -v"
                    elif "Exit status" in line:
                        rc = int(line.rsplit(":", 1)[1])
            except (OSError, ValueError):
                pass
        if peak is None and samples:
            peak = max((x["peak_rss"] or 0) for x in samples)
        summary = {}
        try:
            with open(os.path.join(out, "summary.json")) as f:
                summary = json.load(f)
        except (OSError, ValueError):
            pass
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
        log.close()
        shutil.rmtree(out, ignore_errors=True)
        if os.path.exists(time_report):
            os.remove(time_report)
    if warm is None and samples:
        warm = samples[len(samples) // 10]  # a run shorter than the warm-up: its first tenth
    last = samples[-1] if samples else {}
    warm = warm or {}
    loop_end = loop_end or last
    after = [x for x in samples if warm.get("t_s", 0.0) <= x["t_s"] <= loop_end.get("t_s", float("inf"))]
    return {
        "run": "demo", "cmd": " ".join(cmd), "returncode": rc, "frames": summary.get("frames"),
        "stopped": summary.get("stopped"), "error": summary.get("error"), "size": a.demo_size, "device": a.device,
        "seconds": took, "fps": summary.get("fps"), "pipeline_seconds": summary.get("seconds"),
        "first_output_s": first_output, "warmup_s": a.demo_warmup,
        # flatness is judged over the frame loop: warm-up to the loop's end (the last sample before the records are
        # closed and the plots are made); the whole run's peak, plots included, is peak_run
        "loop_end_s": loop_end.get("t_s"), "rss_warm": warm.get("rss"), "rss_end": loop_end.get("rss"),
        "rss_max": max((x["rss"] or 0) for x in after) if after else None,
        "peak_warm": warm.get("peak_rss"), "peak_end": loop_end.get("peak_rss"),
        "peak_run": peak, "peak_run_from": peak_from,
        "rss_last_polled": last.get("rss"), "peak_last_polled": last.get("peak_rss"),
        "device_warm": warm.get("device"), "device_end": loop_end.get("device"),
        "device_max": max((x["device"] or 0) for x in after) if after and a.device.startswith("cuda") else None,
        "log_tail": text[-2000:] if rc else "", "samples": samples,
    }


# ----------------------------------------------------------------------------------------------------------------


def verdicts(r: dict, tol: float) -> dict:
    g_peak = growth(r["peak_warm"], r["peak_end"])
    g_rss = growth(r["rss_warm"], r["rss_end"])
    g_dev = growth(r["device_warm"], r["device_end"])
    r.update(peak_growth=g_peak, rss_growth=g_rss, device_growth=g_dev,
             flat=(g_peak is not None and g_peak <= tol) and (g_dev is None or g_dev <= tol))
    return r


def table(rows: list[dict], tol: float) -> str:
    def mib(v):
        return "-" if v is None else f"{v / MIB:.1f}"

    def pct(v):
        return "-" if v is None else f"{100 * v:+.1f} %"

    head = ["run", "frames", "size", "s", "frames/s", "RSS warm", "RSS end", "RSS max", "peak warm", "peak end",
            "peak growth", "dev warm", "dev end", "dev growth", f"flat (<= {100 * tol:g} %)"]
    body = []
    for r in rows:
        fps = r.get("fps")
        body.append([r["run"], str(r.get("frames")), r["size"], f"{r['seconds']:.1f}",
                     "-" if fps is None else f"{fps:.1f}", mib(r["rss_warm"]), mib(r["rss_end"]), mib(r["rss_max"]),
                     mib(r["peak_warm"]), mib(r["peak_end"]), pct(r["peak_growth"]), mib(r["device_warm"]),
                     mib(r["device_end"]), pct(r["device_growth"]), "yes" if r["flat"] else "NO"])
    widths = [max(len(x[i]) for x in [head] + body) for i in range(len(head))]
    lines = ["  ".join(c.rjust(wd) for c, wd in zip(x, widths, strict=True)) for x in [head] + body]
    lines.insert(1, "  ".join("-" * wd for wd in widths))
    return "\n".join(lines) + "\n(MiB; RSS = resident now, peak = the process's high-water mark; warm = after warm-up)"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--frames", type=int, default=100_000, help="pipeline frames (0: skip)")
    ap.add_argument("--size", default="160x90", help="pipeline frame size")
    ap.add_argument("--cycle", type=int, default=8, help="pre-rendered frames the pipeline's source cycles")
    ap.add_argument("--maps", default="accel,gyro,mag,time")
    ap.add_argument("--warmup", type=int, default=2000, help="pipeline frames before the first sample")
    ap.add_argument("--every", type=int, default=1000, help="pipeline frames between samples")
    ap.add_argument("--demo-frames", type=int, default=20_000, help="relvis demo frames (0: skip)")
    ap.add_argument("--demo-size", default="320x180")
    ap.add_argument("--demo-warmup", type=float, default=15.0,
                    help="seconds after the demo's first output file appears before its warm-up sample")
    ap.add_argument("--poll", type=float, default=0.5, help="seconds between the demo's samples")
    ap.add_argument("--tolerance", type=float, default=0.05)
    ap.add_argument("--json", default=None, metavar="PATH")
    a = ap.parse_args(argv)
    if a.every < 1 or a.cycle < 1 or a.warmup < 0 or a.poll <= 0:
        ap.error("--every and --cycle must be >= 1, --warmup >= 0, --poll > 0")

    rows = []
    if a.frames > 0:
        print(f"pipeline: {a.frames} frames at {a.size} on {a.device} ...", flush=True)
        rows.append(verdicts(soak_pipeline(a), a.tolerance))
    if a.demo_frames > 0:
        print(f"relvis demo: {a.demo_frames} frames at {a.demo_size} on {a.device} ...", flush=True)
        rows.append(verdicts(soak_demo(a), a.tolerance))
    if not rows:
        ap.error("nothing to run (--frames 0 and --demo-frames 0)")
    print(table(rows, a.tolerance))
    for r in rows:
        if r["run"] == "demo":
            fo = r["first_output_s"]
            le = r["loop_end_s"]
            pk = r["peak_run"]
            print(f"demo: exit status {r['returncode']}; first output file after "
                  f"{'-' if fo is None else f'{fo:.2f}'} s, frame loop over at {'-' if le is None else f'{le:.1f}'} s "
                  f"(its 'end' above); peak RSS of the whole run, final plots included: "
                  f"{'-' if pk is None else f'{pk / MIB:.1f}'} MiB ({r['peak_run_from']})")
            if r["returncode"]:
                print(r["log_tail"], file=sys.stderr)
        if r.get("error"):
            print(f"{r['run']}: the run stopped: {r['error']}", file=sys.stderr)
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"argv": sys.argv[1:], "tolerance": a.tolerance, "psutil": psutil is not None, "runs": rows},
                      f, indent=2, default=str)
    ok = all(r.get("returncode", 0) == 0 and not r.get("error") for r in rows)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
