"""The machine's own ceilings, measured in the same run as the kernels: large device copies and host uploads.

- device-to-device copy of 256 MiB (read + write: 512 MiB moved);
- host-to-device upload of 64 MiB from pinned and from pageable memory (CUDA only).
"""

import numpy as np
import pytest
import warp as wp
from conftest import sync

from relvis_warp.bench.harness import bytes_copy, bytes_upload

D2D = 256 << 20
H2D = 64 << 20


def test_copy_ceiling_large(benchmark, bench_device):
    src = wp.zeros(D2D, dtype=wp.uint8, device=bench_device)
    dst = wp.empty_like(src)
    wp.copy(dst, src)
    sync(bench_device)
    benchmark.group = f"ceiling {bench_device}"
    benchmark.extra_info.update(kernel="copy 256 MiB", impl="warp.copy", n=D2D, dtype="uint8", device=bench_device,
                                bytes=bytes_copy(D2D))
    benchmark(lambda: (wp.copy(dst, src), sync(bench_device)))


@pytest.mark.parametrize("pinned", [True, False], ids=["pinned", "pageable"])
def test_upload_ceiling(benchmark, bench_device, pinned):
    if bench_device == "cpu":
        pytest.skip("host-to-device uploads are a CUDA ceiling")
    host = wp.array(np.zeros(H2D, np.uint8), dtype=wp.uint8, device="cpu", pinned=pinned)
    dev = wp.empty(H2D, dtype=wp.uint8, device=bench_device)
    wp.copy(dev, host)
    sync(bench_device)
    benchmark.group = f"ceiling {bench_device}"
    benchmark.extra_info.update(kernel=f"upload 64 MiB {'pinned' if pinned else 'pageable'}", impl="warp.copy",
                                n=H2D, dtype="uint8", device=bench_device, bytes=bytes_upload(H2D))
    benchmark(lambda: (wp.copy(dev, host), sync(bench_device)))
