"""The cause of the illegal memory access once seen when replaying a captured ``FramePass.update`` at 720p+.

``benchmarks/conftest.py``'s ``graph_or_plain`` returned a closure over the graph only, so the FramePass, its
frames and samples were freed when the benchmark's set-up function returned, while the graph kept replaying
launches that point at them. ``--drop`` reproduces that (expect a fault under compute-sanitizer, or wrong results
once the freed memory is reused); without it the objects stay alive and replay is clean and exact.

    compute-sanitizer --tool memcheck python benchmarks/gpu/graph_fault_repro.py --drop
"""

import argparse
import gc

import numpy as np
import warp as wp


def make(shape, keep):
    from relvis_warp.frames import FramePass

    fp = FramePass(shape, 4, n_maps=3, write_maps=True, device="cuda:0")
    rng = np.random.default_rng(0)
    dev = [wp.array(rng.integers(0, 256, size=shape, dtype=np.uint8), device="cuda:0") for _ in range(6)]
    smp = [wp.array(np.array([1.0 + i, 2.0, 3.0]), dtype=wp.float64, device="cuda:0") for i in range(6)]
    for f, s in zip(dev, smp, strict=True):
        fp.update(f, s)
    with wp.ScopedCapture(device="cuda:0", force_module_load=False) as cap:
        fp.update(dev[0], smp[0])
    if keep:
        return cap.graph, (fp, dev, smp)
    return cap.graph, None


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--drop", action="store_true", help="let the graph outlive its arrays (the old benchmark)")
    p.add_argument("--size", default="1280x720")
    a = p.parse_args()
    wp.init()
    w, h = (int(v) for v in a.size.split("x"))
    graph, keep = make((h, w, 3), not a.drop)
    gc.collect()
    # other allocations take the freed memory, as the benchmarks after it did
    other = [wp.zeros(h * w * 3, dtype=wp.uint8, device="cuda:0") for _ in range(8)]
    for _ in range(50):
        wp.capture_launch(graph)
    wp.synchronize_device("cuda:0")
    print("replayed 50 times", "(objects dropped)" if a.drop else "(objects kept)", len(other), keep is not None)


if __name__ == "__main__":
    main()
