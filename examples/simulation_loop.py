"""Embedding relvis in a simulation loop: a boost and a frame pass stepped from user code, as one CUDA graph.

The user's simulation renders a frame and its sensor sample into preallocated device arrays (its own Warp kernel);
relvis boosts the simulation's four-vectors into a preallocated output and runs the fused frame pass (N_k, sensor
map, histograms) on the frame in place. On CUDA the three launches are captured once with ``wp.ScopedCapture`` and
each step is one ``wp.capture_launch``; on the CPU the same loop runs the launches directly (no graphs there).

    python examples/simulation_loop.py --device cuda:0 --steps 1000
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np
import warp as wp

import relvis_warp as rv


@wp.kernel
def render(step: wp.array(dtype=wp.int32), frame: wp.array(dtype=wp.uint8, ndim=3),
           sample: wp.array(dtype=wp.float64)):
    """The user's simulation: a bar moving one pixel per step; its sensor reads the bar's position."""
    y, x = wp.tid()
    s = step[0]
    w = frame.shape[1]
    v = wp.uint8(30)
    if (x - s % w + w) % w < 4:
        v = wp.uint8(220)
    for c in range(frame.shape[2]):
        frame[y, x, c] = v
    if x == 0 and y == 0:
        sample[0] = wp.float64(1.0) + wp.float64(s % w)


@wp.kernel
def advance(step: wp.array(dtype=wp.int32)):
    """The user's clock: one tick per replay (inside the graph, so no host write per step)."""
    step[0] = step[0] + 1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default=None, help="Warp device (default: Warp's default, cuda:0 if present)")
    ap.add_argument("--steps", type=int, default=10, help="simulation steps, >= 1 (default 10)")
    ap.add_argument("--n", type=int, default=4096, help="four-vectors boosted per step (default 4096)")
    ap.add_argument("--size", default="64x48", help="frame size WxH (default 64x48)")
    ap.add_argument("--k", type=int, default=3, help="superimposition window (default 3)")
    ap.add_argument("--out", default=None, help="optional folder for the last step's results (results.npz)")
    args = ap.parse_args(argv)
    if args.steps < 1:
        ap.error("--steps must be >= 1")

    device = wp.get_device(args.device)
    w, h = (int(v) for v in args.size.lower().split("x"))
    rng = np.random.default_rng(0)
    with wp.ScopedDevice(device):
        # everything allocated once, before the loop
        step = wp.zeros(1, dtype=wp.int32)
        frame = wp.zeros((h, w, 3), dtype=wp.uint8)
        sample = wp.zeros(1, dtype=wp.float64)
        x = wp.array(rng.random((args.n, 4)).astype(np.float32))
        xb = wp.empty_like(x)
        beta = wp.array(np.array([0.5, 0.0, 0.0], np.float32))
        fp = rv.FramePass((h, w, 3), k=args.k, n_maps=1, device=device)

        def one_step():
            wp.launch(render, dim=(h, w), inputs=[step, frame, sample])
            rv.boost(x, beta, out=xb)
            fp.update(frame, sample)
            wp.launch(advance, dim=1, inputs=[step])

        # the first call outside the capture loads the kernels (a graph cannot load modules)
        one_step()
        if device.is_cuda:
            with wp.ScopedCapture() as capture:  # recorded, not run
                one_step()
            graph = capture.graph
            print(f"{device}: captured one step (render, boost, frame pass, clock) as a CUDA graph")
            for _ in range(args.steps - 1):
                wp.capture_launch(graph)
        else:
            print(f"{device}: CPU, no CUDA graphs: the same loop launches each step directly")
            for _ in range(args.steps - 1):
                one_step()
        wp.synchronize_device(device)
        res = fp.results()
    steps_done = int(step.numpy()[0])
    print(f"steps: {steps_done}; four-vectors boosted per step: {args.n}; frame {w}x{h}, k = {args.k}")
    first = np.round(xb.numpy()[0].astype(float), 4).tolist()
    print(f"boost out is the preallocated array: {xb.shape}, first vector {first}")
    print(f"lambda (Eq. 55) of the last sample: {np.round(res['lam'], 4).tolist()}")
    print(f"N_k histogram peak bin per channel: {res['hist_N'].argmax(axis=1).tolist()}")
    if args.out:
        os.makedirs(args.out, exist_ok=True)
        np.savez(os.path.join(args.out, "results.npz"), **res, boosted=xb.numpy())
        print(f"wrote {os.path.join(args.out, 'results.npz')}")
    return 0 if steps_done == args.steps else 1


if __name__ == "__main__":
    sys.exit(main())
