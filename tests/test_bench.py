"""relvis_warp.bench (``relvis bench``): the quick CPU run, its JSON rows, the table, byte counts, bad options; the
machine facts with and without their optional libraries; the baselines against relvis; the package's imports."""

import argparse
import datetime
import io
import json
import math
import os
import subprocess
import sys
import types

import numpy as np
import pytest
import warp as wp

from relvis_warp import bench, cpu_threads

#: what a quick CPU run must contain: (kernel, impl)
EXPECTED = {("ceiling: d2d copy", "wp.copy"), ("ceiling: host memory", "np.copyto x1"), ("boost", "relvis"),
            ("rotate4d", "relvis"), ("superimpose step", "relvis"), ("histogram", "relvis"),
            ("sensor maps x3", "relvis"), ("sensor maps x12", "relvis"), ("fused pass", "relvis"),
            ("fast", "relvis"), ("fused pass host overhead", "plain launches"),
            ("fused pass host overhead", "graph replay"), ("stream step host overhead", "plain launches")}


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    """One quick CPU run through :func:`bench.main` (the command), shared by the tests below."""
    path = tmp_path_factory.mktemp("bench") / "bench.jsonl"
    out, err = io.StringIO(), io.StringIO()
    saved = sys.stdout, sys.stderr
    sys.stdout, sys.stderr = out, err
    try:
        rc = bench.main(["--quick", "--device", "cpu", "--json", str(path)])
    finally:
        sys.stdout, sys.stderr = saved
    rows = [json.loads(line) for line in path.read_text().splitlines()]
    return rc, rows, out.getvalue(), err.getvalue()


def _finite_pos(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0


def test_quick_run_rows(quick):
    rc, rows, _, err = quick
    assert rc == 0, err
    assert err == ""
    have = {(r["kernel"], r["impl"]) for r in rows}
    assert EXPECTED <= have, EXPECTED - have
    for r in rows:
        assert set(bench.COLUMNS) <= set(r), set(bench.COLUMNS) - set(r)
        assert r["device"] == "cpu" and r["driver"] is None
        assert r["card"] and r["warp"] == wp.config.version and r["numpy"] == np.__version__
        assert r["commit"] is None or len(r["commit"]) == 40
        datetime.datetime.fromisoformat(r["date"])
        if r["timing"] == "N/A":  # the CPU has no CUDA graph: said, not measured
            assert r["impl"] == "graph replay" and r["seconds"] is None and r["note"].startswith("N/A")
            continue
        for k in ("seconds", "seconds_min", "seconds_max", "repeats", "batch", "ring"):
            assert _finite_pos(r[k]), (r["kernel"], k, r[k])
        assert r["seconds_min"] <= r["seconds"] <= r["seconds_max"]
        assert r["spread"] >= 0 and math.isfinite(r["spread"])
        assert r["repeats"] == 3
        if r["kernel"] in ("fused pass host overhead", "stream step host overhead"):
            assert r["bytes"] is None and r["gbps"] is None
            continue
        for k in ("bytes", "gbps", "ceiling_gbps", "pct_of_ceiling", "working_set_bytes"):
            assert _finite_pos(r[k]), (r["kernel"], k, r[k])
        assert r["gbps"] == pytest.approx(r["bytes"] / r["seconds"] / 1e9)
        assert r["pct_of_ceiling"] == pytest.approx(100 * r["gbps"] / r["ceiling_gbps"])
        if r["kernel"].startswith("ceiling"):
            continue
        assert r["threads"] == f"{cpu_threads()} CPU threads (row bands)"  # Warp CPU launches in row bands
        assert r["baseline"] and r["baseline_device"] == "cpu" and r["baseline_threads"]
        assert _finite_pos(r["baseline_seconds"]) and _finite_pos(r["ratio"])
        assert r["ratio"] == pytest.approx(r["baseline_seconds"] / r["seconds"])
        assert r["verified"] in (True, None)
    # every kernel row is compared with the d2d copy measured first in the same run
    assert rows[0]["kernel"] == "ceiling: d2d copy" and rows[0]["pct_of_ceiling"] == pytest.approx(100)
    assert {r["ceiling_gbps"] for r in rows if r["bytes"]} == {rows[0]["gbps"]}


def test_rows_use_the_byte_counts(quick):
    rows = {(r["kernel"], r["size"]): r for r in quick[1]}
    n = 180 * 320 * 3
    assert rows[("fused pass", "180p")]["bytes"] == bench.bytes_fused(180, 320, 3, 4, 3) == 12 * n
    assert rows[("superimpose step", "180p")]["bytes"] == 9 * n
    assert rows[("sensor maps x12", "180p")]["bytes"] == 13 * n
    assert rows[("histogram", "180p")]["bytes"] == n
    assert rows[("boost", "64K")]["bytes"] == bench.bytes_boost(1 << 16, np.float32) == 32 << 16


def test_byte_counts_by_hand():
    # boost: a float32 four-vector read and written, 2 * 16 B; float64 2 * 32 B
    assert bench.bytes_boost(1 << 20, np.float32) == 33_554_432
    assert bench.bytes_boost(1000, np.float64) == 64_000
    assert bench.bytes_rotate4d(1000, "float32") == 32_000
    # fused pass at 1080p, k = 4 (uint16 N), 3 maps written: 9 n + 3 n with n = 1920 * 1080 * 3 = 6,220,800
    assert bench.bytes_fused(1080, 1920, 3, 4, 3) == 74_649_600
    assert bench.bytes_fused(1080, 1920, 3, 4, 0) == bench.bytes_superimpose(1080, 1920, 3, 4) == 55_987_200
    # window step at 720p: frame + previous + oldest difference + N (2 B) read, N + difference + previous written
    assert bench.bytes_superimpose(720, 1280, 3, 4) == 24_883_200
    assert bench.bytes_superimpose(10, 10, 1, 300) == 13 * 100  # k > 258: a uint32 accumulator
    assert bench.bytes_sensor_maps(1080, 1920, 3, 12) == 80_870_400
    assert bench.bytes_histogram(2160, 3840, 3) == 24_883_200
    assert bench.bytes_copy(256 << 20) == 512 << 20 and bench.bytes_upload(64 << 20) == 64 << 20
    assert bench.bytes_fast(1080, 1920) == 2_073_600
    with pytest.raises(ValueError, match="k >= 2"):
        bench.bytes_superimpose(10, 10, 3, 1)


def test_table_prints(quick):
    _, rows, text, _ = quick
    lines = text.splitlines()
    assert lines[0].startswith("relvis bench: cpu (")
    assert lines[1] == bench.table_header()
    body = lines[2:-1]
    assert len(body) == len(rows)
    # parsed, not sliced: a value wider than its column (a ratio of 10.00x, say) shifts the fields after it, so
    # the fields are read by splitting at runs of two or more spaces, in the header's order
    import re

    names = re.split(r" {2,}", lines[1].strip())
    assert names[:4] == ["kernel", "impl", "size", "dtype"]
    for ln, r in zip(body, rows, strict=True):
        assert ln == bench.format_row(r)
        fields = re.split(r" {2,}", ln.strip())
        assert fields[:4] == [r["kernel"], r["impl"], r["size"], r["dtype"]], (fields, r)
    assert any(" N/A" in ln for ln in body)  # the CPU's graph-replay row
    assert lines[-1].startswith("ceiling: d2d copy")


@pytest.mark.parametrize("argv, msg", [
    (["--kernels", "boost,nope"], "--kernels: unknown kernel 'nope'; choose from ceilings, boost, rotate4d"),
    (["--sizes", "720p,12q"], "--sizes: cannot read '12q'"),
    (["--device", "tpu:3"], "--device: unknown or unavailable device 'tpu:3'"),
    (["--repeats", "0"], "--repeats: expected a positive integer"),
    (["--dtype", "float16"], "--dtype: expected float32 and/or float64"),
])
def test_bad_options(capsys, argv, msg):
    assert bench.main(["--device", "cpu", *argv]) == 2
    out, err = capsys.readouterr()
    assert err.startswith(f"relvis: error: {msg}"), err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert out == ""  # nothing measured


def test_unwritable_json(capsys, tmp_path):
    assert bench.main(["--device", "cpu", "--quick", "--json", str(tmp_path / "no" / "such" / "dir.jsonl")]) == 2
    assert capsys.readouterr().err.startswith("relvis: error: --json: cannot write")


def test_sizes_parse():
    vectors, frames = bench._parse_sizes("720p,1080p,4K,1M,16M,640x360,65536", quick=False)
    assert vectors == (1 << 20, 1 << 24, 65536)
    assert frames == (("720p", 720, 1280), ("1080p", 1080, 1920), ("4K", 2160, 3840), ("640x360", 360, 640))
    v, f = bench._parse_sizes("1080p", quick=True)  # a kind not named keeps its (quick) defaults
    assert v == bench.QUICK_VECTORS and f == (("1080p", 1080, 1920),)
    assert bench._parse_kernels("fused_pass,boost,ceilings") == ("boost", "fused")


def test_cli_subcommand_and_api():
    """The way the CLI wires it (add_parser + main(namespace)), and run() as an API with a subset."""
    p = argparse.ArgumentParser(prog="relvis")
    sub = p.add_subparsers(dest="cmd", required=True)
    bench.add_parser(sub)
    a = p.parse_args(["bench", "--quick", "--device", "cpu", "--kernels", "histogram", "--repeats", "2",
                      "--no-baseline"])
    assert a.cmd == "bench"
    out = io.StringIO()
    saved, sys.stdout = sys.stdout, out
    try:
        assert bench.main(a) == 0
    finally:
        sys.stdout = saved
    assert "histogram" in out.getvalue()
    rows = bench.run("cpu", quick=True, kernels="boost", repeats=2, dtype="float32,float64", quiet=True)
    assert [(r["kernel"], r["dtype"]) for r in rows if r["kernel"] == "boost"] == [("boost", "float32"),
                                                                                 ("boost", "float64")]
    assert rows.failures == []
    assert {r["bytes"] for r in rows if r["kernel"] == "boost"} == {32 << 16, 64 << 16}


def test_module_entry_point():
    p = subprocess.run([sys.executable, "-m", "relvis_warp.bench", "--quick", "--device", "cpu", "--kernels",
                        "histogram", "--repeats", "1"], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert p.stderr == ""
    assert bench.table_header() in p.stdout and "\nhistogram " in p.stdout
    p = subprocess.run([sys.executable, "-m", "relvis_warp.bench", "--kernels", "histgram"], capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == 2 and p.stderr.startswith("relvis: error: --kernels: unknown kernel 'histgram'")


# ------------------------------------------------------------------------------------------------------------------
# the machine's facts, with and without each optional library

from relvis_warp.bench import harness, machine, report, specs  # noqa: E402


@pytest.fixture
def no_cpuinfo_cache():
    machine._cpu_info.cache_clear()
    yield
    machine._cpu_info.cache_clear()


def _module(name, **attrs):
    import types

    mod = types.ModuleType(name)
    mod.__dict__.update(attrs)
    return mod


def test_cpu_from_py_cpuinfo(monkeypatch, no_cpuinfo_cache):
    fake = _module("cpuinfo", get_cpu_info=lambda: {"brand_raw": "Test CPU 9000", "flags": ["sse2", "avx2", "fma"]})
    monkeypatch.setitem(sys.modules, "cpuinfo", fake)
    assert machine.cpu_model() == "Test CPU 9000"
    assert machine.cpu_flags() == ("avx2", "fma", "sse2")
    assert machine.cpu_summary() == f"Test CPU 9000, AVX2, {machine.cpu_count()} cores"


def test_cpu_without_py_cpuinfo(monkeypatch, no_cpuinfo_cache):
    monkeypatch.setitem(sys.modules, "cpuinfo", None)  # import cpuinfo raises ImportError
    assert machine._cpu_info() is None
    model = machine._proc_cpuinfo("model name")
    import platform

    assert machine.cpu_model() == (model or platform.processor() or platform.machine() or None)
    flags = machine._proc_cpuinfo("flags")
    assert machine.cpu_flags() == (tuple(sorted(flags.split())) if flags else None)
    # a library that fails on this CPU counts as missing
    monkeypatch.setitem(sys.modules, "cpuinfo", _module("cpuinfo", get_cpu_info=lambda: 1 / 0))
    machine._cpu_info.cache_clear()
    assert machine._cpu_info() is None and machine.cpu_model() == (model or platform.processor()
                                                                   or platform.machine() or None)


def test_nvidia_driver_from_nvml(monkeypatch):
    calls = []
    fake = _module("pynvml", nvmlInit=lambda: calls.append("init"), nvmlShutdown=lambda: calls.append("shutdown"),
                   nvmlSystemGetDriverVersion=lambda: b"570.124.06")
    monkeypatch.setitem(sys.modules, "pynvml", fake)
    monkeypatch.setattr(machine, "_read", lambda path: pytest.fail("NVML answered: /proc is not read"))
    assert machine.nvidia_driver() == "570.124.06"
    assert calls == ["init", "shutdown"]


PROC_VERSION = ("NVRM version: NVIDIA UNIX x86_64 Kernel Module  550.54.15  Tue Mar  5 22:23:56 UTC 2024\n"
                "GCC version:  gcc version 12.3.0\n")


def test_nvidia_driver_without_nvml(monkeypatch):
    def no_nvml():
        raise RuntimeError("NVML Shared Library Not Found")

    monkeypatch.setattr(machine, "_read", lambda path: PROC_VERSION)
    monkeypatch.setitem(sys.modules, "pynvml", None)  # not installed
    assert machine.nvidia_driver() == "550.54.15"
    monkeypatch.setitem(sys.modules, "pynvml", _module("pynvml", nvmlInit=no_nvml))  # installed, no driver library
    assert machine.nvidia_driver() == "550.54.15"

    def missing(path):
        raise FileNotFoundError(path)

    monkeypatch.setattr(machine, "_read", missing)
    assert machine.nvidia_driver() is None


def test_blas_threads_both_ways(monkeypatch):
    fake = _module("threadpoolctl", threadpool_info=lambda: [{"user_api": "openmp", "num_threads": 3},
                                                             {"user_api": "blas", "num_threads": 7}])
    monkeypatch.setitem(sys.modules, "threadpoolctl", fake)
    assert machine.blas_threads() == 7
    monkeypatch.setitem(sys.modules, "threadpoolctl", _module("threadpoolctl", threadpool_info=lambda: []))
    assert machine.blas_threads() is None
    monkeypatch.setitem(sys.modules, "threadpoolctl", None)  # the bundled OpenBLAS, asked directly
    n = machine.blas_threads()
    assert n is None or (isinstance(n, int) and n >= 1)
    monkeypatch.undo()
    try:
        from threadpoolctl import threadpool_info
    except ImportError:
        return
    real = [p["num_threads"] for p in threadpool_info() if p.get("user_api") == "blas"]
    if real and n is not None and "openblas" in str(threadpool_info()):
        assert n == real[0]  # both ways tell the same


def test_cuda_l2_from_torch_then_driver(monkeypatch):
    props = _module("props", L2_cache_size=50 << 20)
    torch = _module("torch", cuda=_module("torch.cuda", get_device_properties=lambda i: props))
    assert machine.cuda_l2_bytes(0, torch) == 50 << 20

    def broken(i):
        raise RuntimeError("no such device")

    torch = _module("torch", cuda=_module("torch.cuda", get_device_properties=broken))
    got = machine.cuda_l2_bytes(0, torch)  # falls back to the driver: None where there is none
    assert got == machine.cuda_l2_bytes(0)
    if not wp.is_cuda_available():
        assert got is None


def test_commit_with_and_without_git(monkeypatch):
    head, dirty = machine.commit()
    assert head is None or (len(head) == 40 and dirty in (True, False, None))

    def no_git(*a, **kw):
        raise FileNotFoundError("git")

    monkeypatch.setattr(machine.subprocess, "run", no_git)
    assert machine.commit() == (None, None)


def test_facts_and_conditions():
    f = machine.facts(wp.get_device("cpu"), None, None)
    assert set(f) <= set(report.COLUMNS)
    assert f["driver"] is None and f["nvidia_driver"] is None and f["warp"] == wp.config.version
    assert f["cpu_count"] == machine.cpu_count() >= 1
    line = machine.conditions()
    assert line.startswith(f"cores {os.cpu_count()}, parallelism now ") and "BLAS threads" in line
    with pytest.raises(ValueError, match="jobs"):
        machine.parallelism(0)


# ------------------------------------------------------------------------------------------------------------------
# the harness and the report


def test_rounds_round_robin():
    order = []
    contenders = {"a": lambda: order.append("a"), "b": lambda: order.append("b")}
    checked = []
    med = harness.rounds(contenders, 3, check=lambda: checked.append(list(order)))
    assert checked == [["a", "b"]]  # after one warm-up call each, before timing
    assert order == ["a", "b"] * 4  # warm-up, then 3 rounds, each contender once per round
    assert set(med) == {"a", "b"} and all(v >= 0 for v in med.values())
    with pytest.raises(ValueError, match="round"):
        harness.rounds(contenders, 0)


def test_wall_time_and_device_time_on_the_cpu():
    log = []
    t = harness.wall_time(lambda: log.append("f"), 3, sync=lambda: log.append("s"))
    assert log == ["s", "f", "f", "f", "s"] and t >= 0  # sync before (untimed) and after the calls
    calls = []
    assert harness.device_time("cpu", lambda: calls.append(1), 4) >= 0 and len(calls) == 4
    for f in (lambda: harness.wall_time(lambda: None, 0), lambda: harness.device_time("cpu", lambda: None, 0)):
        with pytest.raises(ValueError, match="reps"):
            f()


def test_graph_of_and_copy_step_on_the_cpu():
    def fn():
        return None

    assert harness.graph_of(wp.get_device("cpu"), fn) is fn  # no graphs on the CPU: the plain call
    step = harness.copy_step("cpu", 16, pairs=2)
    step()
    with pytest.raises(ValueError, match="pairs"):
        harness.copy_step("cpu", 16, pairs=0)


class _FakeCuda:
    """Just enough of Warp's CUDA API for device_time and graph_of: every call is logged."""

    def __init__(self):
        self.log = []
        fake = self

        class Event:
            def __init__(self, device, enable_timing=False):
                assert enable_timing
                self.name = f"e{sum(1 for x in fake.log if x.startswith('new'))}"
                fake.log.append("new " + self.name)

        class Stream:
            def record_event(self, e):
                fake.log.append("record " + e.name)

        class Capture:
            def __init__(self, device, force_module_load):
                assert force_module_load is False
                self.graph = "G"

            def __enter__(self):
                fake.log.append("capture")
                return self

            def __exit__(self, *exc):
                fake.log.append("end capture")

        self.Event, self.ScopedCapture, self.stream = Event, Capture, Stream()

    def get_device(self, d):
        return types.SimpleNamespace(is_cuda=True)

    def get_stream(self, device):
        return self.stream

    def synchronize_device(self, device):
        self.log.append("sync")

    def get_event_elapsed_time(self, a, b):
        self.log.append(f"elapsed {a.name} {b.name}")
        return 8.0  # ms

    def capture_launch(self, graph):
        self.log.append("launch " + graph)


def test_device_time_and_graph_of_on_cuda(monkeypatch):
    fake = _FakeCuda()
    monkeypatch.setattr(harness, "wp", fake)
    assert harness.device_time("cuda:0", lambda: fake.log.append("f"), 4) == pytest.approx(2e-3)
    assert fake.log == ["sync", "new e0", "new e1", "record e0", "f", "f", "f", "f", "record e1", "elapsed e0 e1"]
    fake.log.clear()
    harness.device_time("cuda:0", lambda: None, sync=False)
    assert "sync" not in fake.log  # behind the queued work
    fake.log.clear()
    replay = harness.graph_of("cuda:0", lambda: fake.log.append("f"))
    assert fake.log == ["capture", "f", "end capture"]
    replay()
    assert fake.log[-1] == "launch G"


def test_torch_time_with_a_fake_torch():
    log = []

    class Event:
        def __init__(self, enable_timing=False):
            self.name = "start" if not any(x.startswith("new") for x in log) else "end"
            log.append("new " + self.name)

        def record(self):
            log.append("record " + self.name)

        def synchronize(self):
            log.append("wait " + self.name)

        def elapsed_time(self, other):
            return 6.0  # ms

    torch = types.SimpleNamespace(cuda=types.SimpleNamespace(Event=Event, synchronize=lambda: log.append("sync")))
    assert harness.torch_time(torch, lambda: log.append("f"), 3) == pytest.approx(2e-3)
    assert log == ["sync", "new start", "new end", "record start", "f", "f", "f", "record end", "wait end"]
    log.clear()
    harness.torch_time(torch, lambda: None, sync=False)
    assert "sync" not in log
    with pytest.raises(ValueError, match="reps"):
        harness.torch_time(torch, lambda: None, 0)


def test_round_robin_order_and_medians():
    order = []
    vals = {"a": iter([3.0, 1.0, 2.0]), "b": iter([5.0, 5.0, 4.0])}

    def sampler(k):
        def sample():
            order.append(k)
            return next(vals[k])
        return sample

    med = harness.round_robin({"a": sampler("a"), "b": sampler("b")}, 3)
    assert order == ["a", "b"] * 3 and med == {"a": 2.0, "b": 5.0}
    with pytest.raises(ValueError, match="round"):
        harness.round_robin({}, 0)


def test_stats_and_rows():
    st = harness.stats([3.0, 1.0, 2.0, 4.0])
    assert st == {"seconds": 2.5, "spread": 1.5, "seconds_min": 1.0, "seconds_max": 4.0, "repeats": 4}
    with pytest.raises(ValueError):
        harness.stats([])
    ctx = harness.Context(device=wp.get_device("cpu"), quick=True, repeats=1, warmup=1, graphs=False,
                          baselines=False, cache=None, facts={"card": "x"}, emit=lambda r: None, ceiling="c",
                          ceiling_gbps=2.0)
    r = harness.row(ctx, kernel="k", seconds=0.5, bytes=10**9, baseline_seconds=1.0)
    assert list(r) == list(report.COLUMNS) and r["card"] == "x"
    assert r["gbps"] == 2.0 and r["pct_of_ceiling"] == 100.0 and r["ratio"] == 2.0 and r["baseline_gbps"] == 1.0
    assert ctx.ring_len(1 << 20) == 4 and ctx.ring_len(1 << 30) == 1  # quick: at most 4


def test_rounds_table_and_json_lines(tmp_path):
    rows = [dict(size="s", impl="cv2", threads=1, ms=2.0), dict(size="s", impl="relvis", threads=2, ms=1.0),
            dict(size="t", impl="relvis", threads=2, ms=1.0)]
    lines = report.rounds_table(rows, ("size",), lambda r: r["impl"] == "cv2").splitlines()
    assert lines[0].split() == ["size", "impl", "thr", "median", "ms", "ratio"]
    assert lines[1].endswith("1.00x") and lines[2].endswith("0.50x") and lines[3].endswith("-")
    path = tmp_path / "rows.jsonl"
    with report.JsonLines(path) as sink:
        sink.write({"a": 1})
        assert path.read_text() == '{"a": 1}\n'  # flushed as written
    with pytest.raises(OSError):
        report.JsonLines(tmp_path / "no" / "dir.jsonl")
    assert report.vector_label(1 << 16) == "64K" and report.vector_label(1000) == "1000"


# ------------------------------------------------------------------------------------------------------------------
# the references and baselines do the work they stand for


def test_reference_matrices():
    import relvis_warp as rv

    np.testing.assert_allclose(specs.numpy_boost_matrix(specs.BETA), np.asarray(rv.boost_matrix(specs.BETA)),
                               rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(specs.reference_matrix("rotate4d"), np.asarray(rv.rotation4d(*specs.ANGLES)),
                               rtol=1e-12, atol=1e-12)
    with pytest.raises(ValueError, match="kernel"):
        specs.reference_matrix("boots")
    with pytest.raises(ValueError, match="3 components"):
        specs.numpy_boost_matrix([0.1, 0.2])


def _scene(n=6, shape=(24, 32, 3)):
    rng = np.random.default_rng(1)
    base = rng.integers(0, 256, size=shape, dtype=np.uint8)
    return [np.ascontiguousarray(np.roll(base, 3 * i, axis=1) // 2 + rng.integers(0, 64, size=shape, dtype=np.uint8))
            for i in range(n)]


def test_cv2_window_is_the_superimposer():
    import cv2

    import relvis_warp as rv

    frames = _scene()
    win = specs.cv2_window(cv2, frames[0].shape, specs.K)
    s = rv.Superimposer(frames[0].shape, specs.K, device="cpu")
    for f in frames:
        got = win(f)
        s.update(f)
    np.testing.assert_array_equal(got, s.N.numpy())
    with pytest.raises(ValueError, match="k >= 2"):
        specs.cv2_window(cv2, frames[0].shape, 1)


def test_cv2_composition_outputs():
    import cv2

    frames = _scene()
    luts = np.stack([np.arange(256, dtype=np.uint8), 255 - np.arange(256, dtype=np.uint8)])
    comp = specs.cv2_composition(cv2, frames[0].shape, specs.K, luts)
    win = specs.cv2_window(cv2, frames[0].shape, specs.K)
    for f in frames:
        hists, green = comp(f)
        n = win(f)
    view = np.minimum(n, 255).astype(np.uint8)
    cur = frames[-1]
    for c in range(3):
        np.testing.assert_array_equal(hists[c].ravel(), np.bincount(cur[..., c].ravel(), minlength=256))
        np.testing.assert_array_equal(hists[3 + c].ravel(), np.bincount(view[..., c].ravel(), minlength=256))
    for j, lut in enumerate(luts):
        mp = lut[cur]
        want = int(np.count_nonzero((mp[..., 1] > mp[..., 0]) & (mp[..., 1] > mp[..., 2])))
        assert green[j] == want
    assert specs.cv2_histogram(cv2, cur)[1].ravel().tolist() == np.bincount(cur[..., 1].ravel(),
                                                                           minlength=256).tolist()


def test_torch_baselines_match():
    torch = pytest.importorskip("torch")
    x = torch.randn(100, 4, dtype=torch.float64)
    out = torch.empty_like(x)
    specs.torch_boost(torch, x, torch.tensor(specs.BETA), out)
    np.testing.assert_allclose(out.numpy(), x.numpy() @ specs.numpy_boost_matrix(specs.BETA).T, rtol=1e-12)
    frames = _scene()
    hist = specs.torch_histogram(torch, 3, "cpu")
    got = hist(torch.from_numpy(frames[0])).numpy().reshape(3, 256)
    np.testing.assert_array_equal(got, np.stack([np.bincount(frames[0][..., c].ravel(), minlength=256)
                                                 for c in range(3)]))


# ------------------------------------------------------------------------------------------------------------------
# the package's imports: bench never imports the CLI, and its modules form no cycle


def _imports(path):
    import ast

    with open(path) as fh:
        tree = ast.parse(fh.read())
    out = set()
    for node in ast.walk(tree):  # module level and inside functions alike
        if isinstance(node, ast.ImportFrom):
            if node.level == 1 and node.module:
                out.add(node.module.split(".")[0])
            elif node.level == 1:
                out.update(a.name for a in node.names)
            elif node.level == 2 and node.module:
                out.add(".." + node.module.split(".")[0])
            elif node.level == 2:
                out.update(".." + a.name for a in node.names)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return out


def test_bench_imports_no_cli_and_no_cycle():
    import os.path

    pkg = os.path.dirname(bench.__file__)
    mods = {m[:-3]: _imports(os.path.join(pkg, m)) for m in os.listdir(pkg) if m.endswith(".py")}
    assert {"__init__", "harness", "specs", "machine", "report"} <= set(mods)
    for name, deps in mods.items():
        assert not {"..cli", "relvis_warp.cli", "..bench"} & deps, (name, deps)
        if name not in ("__init__", "__main__"):
            assert "__init__" not in deps and "." not in deps, name  # no submodule imports the package itself
    graph = {m: {d for d in deps if d in mods} for m, deps in mods.items()}
    done, stack = set(), []

    def visit(m):
        assert m not in stack, f"import cycle: {' -> '.join(stack + [m])}"
        if m in done:
            return
        stack.append(m)
        for d in graph[m]:
            visit(d)
        stack.pop()
        done.add(m)

    for m in graph:
        visit(m)
    # a fresh interpreter: importing bench loads neither the CLI nor OpenCV (the CLI quiets cv2 before it loads)
    code = "import sys, relvis_warp.bench; print('relvis_warp.cli' in sys.modules, 'cv2' in sys.modules)"
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0 and p.stdout.split() == ["False", "False"], p.stderr
