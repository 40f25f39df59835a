"""Warp FAST-9 on cuda:0 against OpenCV's FAST with every host thread, same image, same run.

OpenCV's ``FastFeatureDetector`` runs on one thread; the expert's multi-core form splits the image into horizontal
bands (with the 3-pixel circle margin plus one row for suppression) detected side by side on a thread pool (OpenCV
releases the GIL), the keypoints merged. relvis: ``FastDetector.detect`` replayed in a CUDA graph, timed with a
device sync per call. Both are checked to give the same keypoints.

    python benchmarks/gpu/fast_check.py [--size 1920x1080] [--threads 16] [--json PATH] [--device cuda:0]

The three are timed round-robin (``relvis_warp.bench.harness.round_robin``), each with ``perf_counter``
(``wall_time``; relvis with a device sync before and after, the second inside). ``--device cpu`` is a dry run of
the script (no graph: the plain call is timed).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from concurrent.futures import ThreadPoolExecutor

import cv2
import numpy as np
import warp as wp

from relvis_warp.bench.harness import graph_of, round_robin, wall_time


def scene(h, w):
    """Real-looking texture: blurred noise with edges, so FAST finds tens of thousands of corners at 1080p."""
    rng = np.random.default_rng(0)
    img = cv2.GaussianBlur(rng.integers(0, 256, size=(h, w), dtype=np.uint8), (0, 0), 1.2)
    return cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX)


def main(argv=None):
    p = argparse.ArgumentParser()
    p.add_argument("--size", default="1920x1080")
    p.add_argument("--threads", type=int, default=os.cpu_count())
    p.add_argument("--threshold", type=int, default=20)
    p.add_argument("--repeats", type=int, default=50)
    p.add_argument("--json")
    p.add_argument("--device", default="cuda:0", help="cuda:0; cpu is a dry run of the script's logic")
    a = p.parse_args(argv)
    from relvis_warp.corners import FastDetector

    w, h = (int(v) for v in a.size.split("x"))
    img = scene(h, w)
    det = cv2.FastFeatureDetector_create(a.threshold, True)
    ref = sorted((k.pt[0], k.pt[1]) for k in det.detect(img))
    nb = a.threads
    edges = np.linspace(0, h, nb + 1).astype(int)
    pool = ThreadPoolExecutor(nb)
    dets = [cv2.FastFeatureDetector_create(a.threshold, True) for _ in range(nb)]

    def band(i):
        lo, hi = max(edges[i] - 4, 0), min(edges[i + 1] + 4, h)
        kps = dets[i].detect(img[lo:hi])
        return [(k.pt[0], k.pt[1] + lo) for k in kps if edges[i] <= k.pt[1] + lo < edges[i + 1]]

    def cv_threads():
        out = []
        for r in pool.map(band, range(nb)):
            out.extend(r)
        return out

    got = sorted(cv_threads())
    assert got == ref, f"banded OpenCV differs: {len(got)} vs {len(ref)}"
    dev = wp.get_device(a.device)
    fd = FastDetector((h, w), a.threshold, True, device=dev)
    dimg = wp.array(img, dtype=wp.uint8, device=dev)
    fd.detect(dimg)
    kp, _ = fd.to_numpy()
    mine = sorted((float(x), float(y)) for x, y, _s in kp)
    assert mine == ref, f"Warp FAST differs from OpenCV: {len(mine)} vs {len(ref)}"
    replay = graph_of(dev, lambda: fd.detect(dimg))

    def sync():
        wp.synchronize_device(dev)

    med = round_robin({"opencv_1": lambda: wall_time(lambda: det.detect(img)),  # interleaved
                       "opencv_threads": lambda: wall_time(cv_threads),
                       "warp": lambda: wall_time(replay, 1, sync)}, a.repeats)
    row = {"size": a.size, "keypoints": len(ref), "threads": nb, "opencv_1_ms": med["opencv_1"] * 1e3,
           "opencv_threads_ms": med["opencv_threads"] * 1e3, "warp_ms": med["warp"] * 1e3, "card": dev.name}
    row["speedup_vs_threads"] = row["opencv_threads_ms"] / row["warp_ms"]
    print(json.dumps(row))
    if a.json:
        with open(a.json, "a") as f:
            f.write(json.dumps(row) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
