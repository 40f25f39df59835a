"""relvis_warp.bench (``relvis bench``): the quick CPU run, its JSON rows, the table, byte counts, bad options."""

import argparse
import datetime
import io
import json
import math
import subprocess
import sys

import numpy as np
import pytest
import warp as wp

from relvis_warp import bench, cpu_threads

FAST = bench._fast_usable(bench._fast_module())

#: what a quick CPU run must contain: (kernel, impl)
EXPECTED = {("ceiling: d2d copy", "wp.copy"), ("ceiling: host memory", "np.copyto x1"), ("boost", "relvis"),
            ("rotate4d", "relvis"), ("superimpose step", "relvis"), ("histogram", "relvis"),
            ("sensor maps x3", "relvis"), ("sensor maps x12", "relvis"), ("fused pass", "relvis"),
            ("fused pass host overhead", "plain launches"), ("fused pass host overhead", "graph replay"),
            ("stream step host overhead", "plain launches")}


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
    assert (("fast", "relvis") in have) == FAST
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
    body = [ln for ln in lines[2:-1] if "  skipped: " not in ln]  # FAST says so when it cannot run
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
