"""Recover a velocity from boosted four-vectors by gradient descent through relvis's differentiable boost.

Four-vectors ``x`` and their boosts ``x' = boost(x, beta_true)`` (plus noise) are given; starting from rest,
``beta`` is fitted by minimising the mean squared residual ``|boost(x, beta) - x'|^2``. With torch installed the
fit runs through ``torch.autograd`` (``torch.optim.SGD``, the tensors on ``--device``); without it, or with
``--backend warp``, through ``wp.Tape`` (the same gradient descent on a ``wp.array``). Either way the gradient comes
from Warp's adjoint of the boost kernel.

    python examples/fit_velocity.py --device cuda:0 --n 4096 --steps 300
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np
import warp as wp

import relvis_warp as rv


def data(n: int, beta_true: np.ndarray, noise: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """``n`` random events (zeta, x, y, z in metres) and their boosts by ``beta_true`` with Gaussian noise."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-10.0, 10.0, (n, 4))
    xb = np.asarray(rv.boost(x, beta_true, device="cpu")) + rng.normal(0.0, noise, (n, 4))
    return x, xb


def fit_torch(x, xb, device, steps: int, lr: float):
    import torch

    dev = torch.device(str(wp.get_device(device)))
    xt = torch.tensor(x, device=dev)
    xbt = torch.tensor(xb, device=dev)
    beta = torch.zeros(3, dtype=torch.float64, device=dev, requires_grad=True)
    opt = torch.optim.SGD([beta], lr=lr)
    for _ in range(steps):
        opt.zero_grad()
        loss = ((rv.boost(xt, beta) - xbt) ** 2).mean()
        loss.backward()
        opt.step()
        with torch.no_grad():  # stay inside the light cone
            beta.clamp_(-0.99, 0.99)
    return beta.detach().cpu().numpy(), float(loss.detach())


@wp.kernel
def _sq_error(y: wp.array2d(dtype=wp.float64), target: wp.array2d(dtype=wp.float64), scale: wp.float64,
              loss: wp.array(dtype=wp.float64)):
    i, j = wp.tid()
    d = y[i, j] - target[i, j]
    wp.atomic_add(loss, 0, scale * d * d)


@wp.kernel
def _descend(beta: wp.array(dtype=wp.float64), grad: wp.array(dtype=wp.float64), lr: wp.float64):
    i = wp.tid()
    beta[i] = wp.clamp(beta[i] - lr * grad[i], wp.float64(-0.99), wp.float64(0.99))


def fit_warp(x, xb, device, steps: int, lr: float):
    dev = wp.get_device(device)
    xa = wp.array(x, dtype=wp.float64, device=dev)
    ta = wp.array(xb, dtype=wp.float64, device=dev)
    beta = wp.zeros(3, dtype=wp.float64, device=dev, requires_grad=True)
    loss = wp.zeros(1, dtype=wp.float64, device=dev, requires_grad=True)
    scale = wp.float64(1.0 / x.size)
    for _ in range(steps):
        loss.zero_()
        tape = wp.Tape()
        with tape:
            y = rv.boost(xa, beta)
            wp.launch(_sq_error, dim=y.shape, inputs=[y, ta, scale], outputs=[loss], device=dev)
        tape.backward(loss=loss)
        wp.launch(_descend, dim=3, inputs=[beta, beta.grad, wp.float64(lr)], device=dev)
        tape.zero()
    return beta.numpy(), float(loss.numpy()[0])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default=None, help="Warp device (default: Warp's default, cuda:0 if present)")
    ap.add_argument("--backend", choices=("auto", "torch", "warp"), default="auto",
                    help="torch.autograd, wp.Tape, or torch when installed (default auto)")
    ap.add_argument("--n", type=int, default=1024, help="four-vectors (default 1024)")
    ap.add_argument("--steps", type=int, default=200, help="gradient steps (default 200)")
    ap.add_argument("--noise", type=float, default=0.01, help="noise on the boosted four-vectors, metres (0.01)")
    ap.add_argument("--beta", default="0.3,-0.2,0.5", help="the true velocity v/c, three numbers")
    ap.add_argument("--out", default=None, help="optional folder for fit.json")
    args = ap.parse_args(argv)
    beta_true = np.array([float(v) for v in args.beta.split(",")])
    backend = args.backend
    if backend == "auto":
        try:
            import torch  # noqa: F401

            backend = "torch"
        except ImportError:
            backend = "warp"
    x, xb = data(args.n, beta_true, args.noise)
    if backend == "torch":
        beta, loss = fit_torch(x, xb, args.device, args.steps, lr=0.005)
    else:
        beta, loss = fit_warp(x, xb, args.device, args.steps, lr=0.005)
    err = float(np.abs(beta - beta_true).max())
    device = str(wp.get_device(args.device))
    print(f"{backend} on {device}: {args.steps} steps, {args.n} four-vectors; beta {np.round(beta, 5).tolist()} "
          f"(true {beta_true.tolist()}), max error {err:.2e}, final loss {loss:.3e} m^2")
    if args.out:
        os.makedirs(args.out, exist_ok=True)
        with open(os.path.join(args.out, "fit.json"), "w") as f:
            json.dump({"backend": backend, "device": device, "beta": beta.tolist(), "beta_true": beta_true.tolist(),
                       "max_error": err, "loss": loss}, f)
    return 0 if err < 1e-2 else 1


if __name__ == "__main__":
    sys.exit(main())
