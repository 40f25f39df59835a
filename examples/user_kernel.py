"""A user kernel that calls relvis's device functions per thread: boost each particle's four-momentum and event,
then project the event into a camera.

Each thread takes one particle (its four-momentum ``p = [E, p_x, p_y, p_z]`` and the event ``x = [zeta, x, y, z]``
where it was seen, c = 1, metres), boosts both into the frame moving with ``beta`` (``relvis_warp.func.boost``, the
paper's passive boost), checks that the invariant mass ``p.p`` is kept, and projects the boosted event's spatial
part with the pinhole camera ``M = K [R | T]`` (``relvis_warp.func.project``). On CUDA the kernel is captured once
as a CUDA graph and replayed; the results equal the batch API's (``relvis_warp.boost``, ``project_points``).

    python examples/user_kernel.py --device cuda:0 --n 100000
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np
import warp as wp

import relvis_warp as rv
from relvis_warp import func as rf

mat34d = wp.types.matrix((3, 4), wp.float64)


@wp.kernel
def particles(p: wp.array(dtype=wp.vec4d), x: wp.array(dtype=wp.vec4d), beta: wp.vec3d, M: mat34d,
              p_out: wp.array(dtype=wp.vec4d), x_out: wp.array(dtype=wp.vec4d), pix: wp.array(dtype=wp.vec3d),
              mass_drift: wp.array(dtype=wp.float64)):
    i = wp.tid()
    pb = rf.boost(p[i], beta)
    xb = rf.boost(x[i], beta)
    p_out[i] = pb
    x_out[i] = xb
    # the Minkowski norm E^2 - |p|^2 is frame-independent: record how far rounding moved it
    m0 = p[i][0] * p[i][0] - (p[i][1] * p[i][1] + p[i][2] * p[i][2] + p[i][3] * p[i][3])
    m1 = pb[0] * pb[0] - (pb[1] * pb[1] + pb[2] * pb[2] + pb[3] * pb[3])
    wp.atomic_max(mass_drift, 0, wp.abs(m1 - m0) / wp.max(wp.abs(m0), wp.float64(1e-300)))
    pix[i] = rf.project(M, wp.vec3d(xb[1], xb[2], xb[3]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default=None, help="Warp device (default: Warp's default, cuda:0 if present)")
    ap.add_argument("--n", type=int, default=10000, help="particles (default 10000)")
    ap.add_argument("--steps", type=int, default=3, help="launches (graph replays on CUDA; default 3)")
    ap.add_argument("--beta", default="0.0,0.0,0.6", help="the frame's velocity v/c, three numbers")
    ap.add_argument("--out", default=None, help="optional folder for particles.npz")
    args = ap.parse_args(argv)
    device = wp.get_device(args.device)
    beta = np.array([float(v) for v in args.beta.split(",")])
    rng = np.random.default_rng(0)
    mass = rng.uniform(0.1, 1.0, args.n)
    mom = rng.normal(0.0, 1.0, (args.n, 3))
    p = np.c_[np.sqrt(mass ** 2 + (mom ** 2).sum(1)), mom]
    x = np.c_[rng.uniform(0, 5, args.n), rng.uniform(-2, 2, (args.n, 2)), rng.uniform(20, 40, args.n)]
    K = np.array([[800.0, 0.0, 320.0], [0.0, 800.0, 240.0], [0.0, 0.0, 1.0]])
    M = np.asarray(rv.projection(K, np.eye(3), np.zeros(3), device="cpu"))
    with wp.ScopedDevice(device):
        pa, xa = wp.array(p, dtype=wp.vec4d), wp.array(x, dtype=wp.vec4d)
        p_out, x_out = wp.empty_like(pa), wp.empty_like(xa)
        pix = wp.empty(args.n, dtype=wp.vec3d)
        drift = wp.zeros(1, dtype=wp.float64)
        inputs = [pa, xa, wp.vec3d(*beta), mat34d(*M.ravel()), p_out, x_out, pix, drift]
        wp.launch(particles, dim=args.n, inputs=inputs)  # loads the module outside any capture
        if device.is_cuda:
            with wp.ScopedCapture() as capture:
                wp.launch(particles, dim=args.n, inputs=inputs)
            for _ in range(args.steps):
                wp.capture_launch(capture.graph)
            how = "captured as a CUDA graph and replayed"
        else:
            for _ in range(args.steps):
                wp.launch(particles, dim=args.n, inputs=inputs)
            how = "CPU, launched directly"
        wp.synchronize_device(device)
    # the batch API forms one matrix for a shared velocity and applies it: equal to rounding, not bit for bit
    same_p = np.allclose(p_out.numpy(), np.asarray(rv.boost(p, beta, device="cpu")), rtol=1e-12, atol=1e-12)
    same_pix = np.allclose(pix.numpy()[:, :2], np.asarray(rv.project_points(M, x_out.numpy()[:, 1:], device="cpu")),
                           rtol=1e-12, atol=1e-9)
    print(f"{device}: {args.n} particles, {how}; boost equals relvis_warp.boost (to rounding): {same_p}; pixels equal "
          f"project_points: {same_pix}; largest relative change of p.p: {drift.numpy()[0]:.1e}")
    if args.out:
        os.makedirs(args.out, exist_ok=True)
        np.savez(os.path.join(args.out, "particles.npz"), p=p_out.numpy(), x=x_out.numpy(), pixels=pix.numpy())
    return 0 if same_p and same_pix else 1


if __name__ == "__main__":
    sys.exit(main())
