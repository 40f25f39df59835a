"""boost and rotate4d at 16M four-vectors: the row kernels against the grid-stride plan, as % of a device copy.

For each kernel and dtype (float32, float64) it times, on cuda:0 by default:

* ``rows``: the kernels CUDA used before the grid-stride plan (forced with ``relvis_warp.launch_plan.FORCE_PLAN =
  "rows"``): boost's per-vector kernel; rotate4d's rotation4d + transform (a matrix launch, a zero-translation
  upload and the affine kernel),
* ``strided``: the default plan (one velocity / angle set, contiguous vectors: a fixed grid of SMs x blocks x 256
  threads, each forming the matrix once and looping over vectors t, t + T, ...),
* ``copy``: ``wp.copy`` of the same bytes (n four-vectors in, n out), the ceiling,

each as CUDA-graph replays of ``--batch`` calls between CUDA events (the median of ``--repeats`` samples, divided by
the batch), with device inputs (wp.array vectors, a device velocity / device angle scalars, ``check=False``) as
``relvis bench`` passes them. It then compares the two plans' outputs bit for bit (count of differing values and
the largest difference in units in the last place) and both against NumPy float64 on the first 100k vectors. On
CUDA both plans apply the same per-vector formula (boost: boost_vec's; rotate4d: the rotation4d matrix times x plus
the zero translation), so 0 differing values is expected there; on the CPU the row plan boosts with the matrix and
differs by rounding.

    python benchmarks/gpu/boost_check.py [--n 16777216] [--batch 20] [--repeats 15] [--device cuda:0]

``--device cpu`` runs the same steps with perf_counter (a smoke test of the script; no % of copy claims).
"""

from __future__ import annotations

import argparse
import statistics

import numpy as np
import warp as wp
from relvis_warp.kernels.lorentz import KERNELS

import relvis_warp as rv
from relvis_warp import launch_plan
from relvis_warp.bench.harness import device_time, graph_of

BETA = (0.3, -0.4, 0.5)
ANGLES = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6)


def _time(step, device, batch: int, repeats: int) -> float:
    """Seconds per call: CUDA-graph replays of ``batch`` calls between events (perf_counter on the CPU)."""
    step()  # loads the modules and allocates outside the capture
    wp.synchronize_device(device)

    def calls():
        for _ in range(batch):
            step()

    replay = calls
    if device.is_cuda:
        try:
            replay = graph_of(device, calls)
        except Exception as e:  # a step that cannot be captured: events around plain calls instead
            print(f"  (not capturable, timing plain calls: {type(e).__name__}: {e})")
        replay()
        wp.synchronize_device(device)
    return statistics.median(device_time(device, replay, sync=False) / batch for _ in range(repeats))


def _ulps(a: np.ndarray, b: np.ndarray) -> int:
    """The largest distance in units in the last place between two float arrays of one dtype (NaN-free)."""
    it = np.int32 if a.dtype == np.float32 else np.int64
    ia = a.view(it).astype(np.int64)
    ib = b.view(it).astype(np.int64)
    top = np.int64(np.iinfo(it).min)
    # map the sign-magnitude bit patterns onto one monotonic integer line
    ia = np.where(ia < 0, top - ia, ia)
    ib = np.where(ib < 0, top - ib, ib)
    return int(np.abs(ia - ib).max()) if a.size else 0


def _reference(kernel: str, x: np.ndarray, device) -> np.ndarray:
    """x @ M.T in NumPy float64, M the float64 matrix (tested against the paper's equations in tests/)."""
    if kernel == "boost":
        M = rv.boost_matrix(np.array(BETA), device=device)
    else:
        M = rv.rotation4d(*ANGLES, device=device)
    return x.astype(np.float64) @ np.asarray(M, np.float64).reshape(4, 4).T


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--n", type=int, default=16 * 2**20, help="four-vectors (default 16M)")
    p.add_argument("--batch", type=int, default=20, help="calls per timed graph replay")
    p.add_argument("--repeats", type=int, default=15, help="timed replays (the median is printed)")
    p.add_argument("--device", default="cuda:0")
    args = p.parse_args(argv)

    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    device = wp.get_device(args.device)
    n = args.n
    sms = device.sm_count if device.is_cuda else 0
    print(f"device {device.name} ({args.device}, {sms} SMs), Warp {wp.config.version}, {n} four-vectors, "
          f"graph batch {args.batch}, median of {args.repeats}" + ("" if device.is_cuda else " (CPU smoke run)"))
    print(f"{'kernel':8} {'dtype':8} {'plan':8} {'ms':>9} {'GB/s':>8} {'% copy':>7} {'vs rows':>8}")
    rng = np.random.default_rng(0)
    x0 = rng.standard_normal((n, 4), dtype=np.float32)
    ok = True
    for dt in (np.float32, np.float64):
        wdt = wp.float32 if dt == np.float32 else wp.float64
        xh = x0.astype(dt)
        x = wp.array(xh, dtype=wdt, device=device)
        out = wp.empty_like(x)
        dst = wp.empty_like(x)
        moved = 2 * x.capacity  # read once, written once: the copy moves the same bytes
        t_copy = _time(lambda dst=dst, x=x: wp.copy(dst, x), device, args.batch, args.repeats)
        print(f"{'copy':8} {dt.__name__:8} {'':8} {t_copy * 1e3:9.4f} {moved / t_copy / 1e9:8.1f} {100.0:7.1f}")
        beta = wp.array(np.array(BETA, dt), dtype=wdt, device=device)
        ang = [wp.array(np.array([a], dt), dtype=wdt, device=device) for a in ANGLES]
        # one velocity, contiguous vectors: the grid-stride plan on CUDA, the rows on the CPU
        strided = device.is_cuda and 0 < n <= 2**30
        grid = launch_plan.strided_threads(device, n, KERNELS[wdt].strided_blocks) if strided else 0
        print(f"  default plan for one velocity here: {f'grid-stride, {grid} threads' if grid else 'row kernels'}")
        steps = {
            "boost": lambda x=x, out=out, beta=beta: rv.boost(x, beta, out=out, check=False),
            "rotate4d": lambda x=x, out=out, ang=ang: rv.rotate4d(x, *ang, out=out),
        }
        for kernel, step in steps.items():
            results, times = {}, {}
            for plan in ("rows", "strided"):
                launch_plan.FORCE_PLAN = plan if device.is_cpu or plan == "rows" else None  # the default plan on CUDA
                try:
                    times[plan] = t = _time(step, device, args.batch, args.repeats)
                    step()
                    results[plan] = out.numpy().copy()
                finally:
                    launch_plan.FORCE_PLAN = None
                rel = "" if plan == "rows" else f"{times['rows'] / t:7.2f}x"
                print(f"{kernel:8} {dt.__name__:8} {plan:8} {t * 1e3:9.4f} {moved / t / 1e9:8.1f} "
                      f"{100.0 * t_copy / t:7.1f} {rel:>8}")
            a, b = results["rows"], results["strided"]
            bits = np.uint32 if dt == np.float32 else np.uint64
            differ = int(np.count_nonzero(a.view(bits) != b.view(bits)))
            k = min(n, 100_000)
            ref = _reference(kernel, xh[:k], device)
            scale = np.abs(ref).max()
            err = {plan: float(np.abs(r[:k] - ref).max() / scale) for plan, r in results.items()}
            gap = float(np.abs(a.astype(np.float64) - b).max() / max(np.abs(a).max(), 1e-300))
            print(f"  {kernel} {dt.__name__}: strided vs rows: {differ} of {a.size} values differ bitwise "
                  f"(largest {_ulps(a, b)} ulp, {gap:.1e} of max |x'|); max |err| / max |ref| vs NumPy float64: "
                  f"rows {err['rows']:.2e}, strided {err['strided']:.2e}")
            limit = 1e-5 if dt == np.float32 else 1e-13
            if not all(e <= limit for e in err.values()):
                print(f"  FAIL: a result differs from NumPy by more than {limit:g} of its largest value")
                ok = False
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
