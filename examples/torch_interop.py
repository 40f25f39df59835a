"""A PyTorch loop on the device: torch tensors in and out of relvis functions, with no copies.

Each step boosts a batch of four-vectors into a preallocated torch tensor (``out=``), builds the sliding-window
superimposition of a torch frame and takes its histogram, all on the tensors' own device and stream (DLPack views,
no host round trip). torch is optional: without it the script says so and exits 0.

    python examples/torch_interop.py --device cuda:0 --steps 100
"""

from __future__ import annotations

import argparse
import sys


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default=None, help="torch device (default cuda:0 when available, else cpu)")
    ap.add_argument("--steps", type=int, default=5, help="loop iterations (default 5)")
    ap.add_argument("--n", type=int, default=1024, help="four-vectors per step (default 1024)")
    ap.add_argument("--size", default="64x48", help="frame size WxH (default 64x48)")
    ap.add_argument("--out", default=None, help="optional .pt file for the last step's tensors")
    args = ap.parse_args(argv)
    try:
        import torch
    except ImportError:
        print("torch is not installed: skipping the torch interop example (pip install torch to run it)")
        return 0

    import relvis_warp as rv

    dev = torch.device(args.device or ("cuda:0" if torch.cuda.is_available() else "cpu"))
    w, h = (int(v) for v in args.size.lower().split("x"))
    g = torch.Generator(device=dev).manual_seed(0)
    beta = torch.tensor([0.6, 0.0, 0.0], device=dev, dtype=torch.float32)
    x = torch.rand((args.n, 4), device=dev, generator=g)
    xb = torch.empty_like(x)                                  # preallocated: relvis writes into it in place
    win = rv.Superimposer((h, w, 3), k=3, device=str(dev) if dev.type == "cuda" else "cpu")
    hist = torch.zeros((3, 256), dtype=torch.int64, device=dev)
    ptr = xb.data_ptr()
    for _ in range(args.steps):
        rv.boost(x, beta, out=xb)                             # torch in, torch out, same storage
        frame = (torch.rand((h, w, 3), device=dev, generator=g) * 255).to(torch.uint8)
        N = win.update(frame)                                 # DLPack view of the torch frame
        rv.histogram(frame, out=hist)
        x.copy_(xb)                                           # user code between relvis calls, in torch
    if dev.type == "cuda":
        torch.cuda.synchronize(dev)
    same = xb.data_ptr() == ptr
    print(f"torch {torch.__version__} on {dev}: {args.steps} steps of {args.n} boosts, a k=3 window and a histogram")
    print(f"boost output is the preallocated tensor: {same}; dtype {xb.dtype}; shape {tuple(xb.shape)}")
    print(f"histogram counts per channel: {hist.sum(dim=1).tolist()} (= {h * w} pixels)")
    print(f"window frames seen: {win.frames_seen}; N dtype {rv.to_numpy(N).dtype}")
    gamma = float(rv.lorentz_factor(beta))
    print(f"Gamma(0.6) = {gamma:.4f}")
    if args.out:
        torch.save({"x": xb.cpu(), "hist": hist.cpu()}, args.out)
        print(f"wrote {args.out}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
