"""A user kernel calling ``relvis_warp.func.boost`` against the batch ``relvis_warp.boost``, and the cost of the
boost's gradient (Warp's adjoint) against its forward pass.

Contenders, on the same contiguous four-vectors and one velocity:

* ``batch``: ``rv.boost(x, beta, out=out, check=False)`` (on the CPU at 1 thread and at every core: its row bands
  run on a thread pool; a user's Warp CPU launch runs on one thread);
* ``user``: a user kernel, one thread per vector, ``out[i] = rf.boost(x[i], beta)``;
* ``user loop``: a user kernel, one thread per row of ``chunk`` vectors, looping ``rf.boost`` over its row;
* ``user matrix loop``: the same, forming ``rf.boost_matrix`` once per thread and applying it (``m @ x[i]``);
* ``user range``: a user kernel, one thread per block of ``RANGE`` vectors calling ``rf.boost_range`` (the batch's
  CPU loop as a device function); ``user range bands`` (CPU): that launch split into bands on every core with
  ``relvis_warp.parallel`` (``bands``, ``run``), as the batch splits its own;
* ``tape forward`` / ``tape backward``: ``rv.boost`` on arrays that require grad under a fresh ``wp.Tape`` (the
  result allocated, its gradient zeroed), and ``tape.backward()`` of a recorded call (the boost's backward pass,
  adding into the gradients; the velocity's summed per block on CUDA); ``torch forward`` / ``torch backward`` the
  same through ``torch.autograd`` (``y.backward(g, retain_graph=True)`` after ``.grad = None``, as ``zero_grad()``
  leaves it) where torch is installed; `` each``: one velocity per vector.

Run: ``python benchmarks/bench_func.py [--device cuda:0] [--n 4194304] [--rounds 15]``: the contenders' samples
are taken round-robin (each once per round), the median per contender; every sample ends with a device sync, and
each kernel is compiled and run once before the first round. ``pytest benchmarks/bench_func.py`` gives the same
calls through pytest-benchmark.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import pytest
import warp as wp

import relvis_warp as rv
from relvis_warp import func as rf
from relvis_warp import parallel
from relvis_warp.bench.harness import device_time, round_robin, torch_time, wall_time
from relvis_warp.parallel import set_cpu_threads

CHUNK = 64  # vectors per thread of the "user loop" kernels
RANGE = 4096  # vectors per thread of the "user range" kernel


@wp.kernel(enable_backward=False)
def user_boost(x: wp.array(dtype=wp.vec4f), beta: wp.array(dtype=wp.vec3f), out: wp.array(dtype=wp.vec4f)):
    i = wp.tid()
    out[i] = rf.boost(x[i], beta[0])


@wp.kernel(enable_backward=False)
def user_boost_loop(x: wp.array(dtype=wp.vec4f), beta: wp.array(dtype=wp.vec3f), chunk: int,
                    out: wp.array(dtype=wp.vec4f)):
    t = wp.tid()
    b = beta[0]
    for i in range(t * chunk, wp.min(t * chunk + chunk, x.shape[0])):
        out[i] = rf.boost(x[i], b)


@wp.kernel(enable_backward=False)
def user_matrix_loop(x: wp.array(dtype=wp.vec4f), beta: wp.array(dtype=wp.vec3f), chunk: int,
                     out: wp.array(dtype=wp.vec4f)):
    t = wp.tid()
    m = rf.boost_matrix(beta[0])  # one velocity: the matrix once per thread, as the batch row kernels do
    for i in range(t * chunk, wp.min(t * chunk + chunk, x.shape[0])):
        out[i] = m @ x[i]


@wp.kernel(enable_backward=False)
def user_range(x: wp.array(dtype=wp.vec4f), beta: wp.array(dtype=wp.vec3f), chunk: int, first: int,
               out: wp.array(dtype=wp.vec4f)):
    t = first + wp.tid()
    rf.boost_range(x, out, t * chunk, chunk, beta[0])  # a block of contiguous vectors: the batch's CPU loop


def contenders(device, n: int, seed: int = 0) -> dict:
    """``{name: (fn, timer)}``: ``fn()`` one call of that contender on ``n`` float32 four-vectors on ``device``;
    ``timer`` ``"warp"`` (Warp's stream) or ``"torch"`` (torch's current stream)."""
    device = wp.get_device(device)
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 4)).astype(np.float32)
    beta = np.array([0.3, -0.2, 0.5], np.float32)
    wx = wp.array(x, dtype=wp.vec4f, device=device)
    wb = wp.array(beta[None], dtype=wp.vec3f, device=device)
    out = wp.empty_like(wx)
    rows = (n + CHUNK - 1) // CHUNK
    range_rows = (n + RANGE - 1) // RANGE
    fns = {
        "batch": lambda: rv.boost(wx, wb, out=out, check=False),
        "user": lambda: wp.launch(user_boost, dim=n, inputs=[wx, wb, out], device=device),
        "user loop": lambda: wp.launch(user_boost_loop, dim=rows, inputs=[wx, wb, CHUNK, out], device=device),
        "user matrix loop": lambda: wp.launch(user_matrix_loop, dim=rows, inputs=[wx, wb, CHUNK, out], device=device),
        "user range": lambda: wp.launch(user_range, dim=range_rows, inputs=[wx, wb, RANGE, 0, out], device=device),
    }
    if device.is_cpu:
        # the same kernel on every core: its launch split into bands run side by side (relvis_warp.parallel)
        parallel.ensure_loaded(user_range, device)
        jobs = [lambda s=s, e=e: wp.launch(user_range, dim=e - s, inputs=[wx, wb, RANGE, s, out], device=device)
                for s, e in parallel.bands(range_rows)]
        fns["user range bands"] = lambda: parallel.run(jobs)
    ref = np.asarray(rv.boost(x, beta, device="cpu"))
    for name, fn in fns.items():  # compile, load, and check each once before any timing
        fn()
        wp.synchronize_device(device)
        np.testing.assert_allclose(out.numpy(), ref, rtol=1e-5, atol=1e-5, err_msg=name)
    timed = {name: (fn, "warp") for name, fn in fns.items()}
    # the gradient path through the public API: wp.Tape (one velocity, then one per vector)
    for tag, b in (("", beta[None]), (" each", np.broadcast_to(beta, (n, 3)).copy())):
        xg = wp.array(x, dtype=wp.float32, device=device, requires_grad=True)
        bg = wp.array(b, dtype=wp.float32, device=device, requires_grad=True)

        def forward(xg=xg, bg=bg):
            with wp.Tape():  # a fresh tape: the forward as a training step records it
                return rv.boost(xg, bg, check=False)

        tape = wp.Tape()
        with tape:
            y = rv.boost(xg, bg, check=False)
        y.grad.fill_(1.0)
        forward()
        tape.backward()  # compile and load outside the timing; later calls add into the same gradients
        wp.synchronize_device(device)
        np.testing.assert_allclose(y.numpy(), ref, rtol=1e-5, atol=1e-5)
        timed[f"tape forward{tag}"] = (forward, "warp")
        timed[f"tape backward{tag}"] = (tape.backward, "warp")
    try:
        import torch
    except ImportError:
        return timed
    if device.is_cuda and not torch.cuda.is_available():
        return timed
    tdev = torch.device(str(device))
    for tag, b in (("", beta), (" each", np.broadcast_to(beta, (n, 3)).copy())):
        xt = torch.tensor(x, device=tdev, requires_grad=True)
        bt = torch.tensor(b, device=tdev, requires_grad=True)
        gy = torch.ones((n, 4), device=tdev)
        yt = rv.boost(xt, bt, check=False)
        yt.backward(gy, retain_graph=True)
        timed[f"torch forward{tag}"] = (lambda xt=xt, bt=bt: rv.boost(xt, bt, check=False), "torch")
        def backward(yt=yt, gy=gy, xt=xt, bt=bt):
            xt.grad = bt.grad = None  # as zero_grad() leaves them: torch takes the returned gradients, adds nothing
            yt.backward(gy, retain_graph=True)

        timed[f"torch backward{tag}"] = (backward, "torch")
    return timed


def measure(device, n: int, rounds: int, reps: int) -> dict:
    """Median seconds per call of each contender (round-robin), plus the batch at one CPU thread on the CPU."""
    dev = wp.get_device(device)
    timed = contenders(dev, n)

    def sampler(fn, timer):
        if timer == "torch" and dev.is_cuda:
            import torch

            return lambda: torch_time(torch, fn, reps)
        if timer == "torch":
            return lambda: wall_time(fn, reps)
        return lambda: device_time(dev, fn, reps)

    samplers = {name: sampler(fn, timer) for name, (fn, timer) in timed.items()}
    if dev.is_cpu:
        def one_thread(f=timed["batch"][0]):
            set_cpu_threads(1)
            try:
                return device_time(dev, f, reps)
            finally:
                set_cpu_threads(None)

        samplers = {"batch 1 thread": one_thread} | samplers
    return round_robin(samplers, rounds)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--n", type=int, default=1 << 22, help="four-vectors (default 4M)")
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--reps", type=int, default=None, help="calls per sample (default 1 on the CPU, 20 on CUDA)")
    args = ap.parse_args(argv)
    dev = wp.get_device(args.device)
    reps = args.reps or (20 if dev.is_cuda else 1)
    med = measure(dev, args.n, args.rounds, reps)
    gbytes = 32 * args.n / 1e9  # a float32 four-vector read and written
    name = dev.name if dev.is_cuda else "CPU"
    print(f"{dev} ({name}), n = {args.n}, float32, {args.rounds} rounds x {reps} calls, medians")
    print(f"{'contender':<18} {'ms':>9} {'GB/s':>8} {'vs batch':>9}")
    for k, t in med.items():
        print(f"{k:<18} {t * 1e3:9.3f} {gbytes / t:8.1f} {med['batch'] / t:9.2f}")
    for path in ("tape", "torch"):
        if f"{path} backward" in med:
            one = med[f"{path} backward"] / med[f"{path} forward"]
            each = med[f"{path} backward each"] / med[f"{path} forward each"]
            print(f"{path}: backward / forward, one velocity {one:.2f}, one per vector {each:.2f}; backward / batch "
                  f"forward {med[f'{path} backward'] / med['batch']:.2f}")
    return 0


# -- pytest-benchmark ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["batch", "user", "user loop", "user matrix loop", "user range", "tape forward",
                                  "tape backward", "tape forward each", "tape backward each"])
def test_func_boost(benchmark, bench_device, name):
    n = 1 << 20
    fn, _ = contenders(bench_device, n)[name]
    benchmark.group = f"func boost {bench_device} float32 n={n}"
    benchmark.extra_info.update(kernel="boost", impl=name, n=n, dtype="float32", device=bench_device, bytes=32 * n)
    benchmark(lambda: (fn(), wp.synchronize_device(bench_device)))


if __name__ == "__main__":
    sys.exit(main())
