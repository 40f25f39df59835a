"""relvis_warp.plot: the Schlingel diagram PNG (Fig. 2-5), its errors, and the example script."""

import importlib.util
import os
import sys

import numpy as np
import pytest

from relvis_warp import plot

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
EXAMPLE = os.path.join(os.path.dirname(__file__), "..", "examples", "schlingel_diagram.py")


def check_png(path):
    mpl_image = pytest.importorskip("matplotlib.image")
    with open(path, "rb") as f:
        assert f.read(8) == PNG_MAGIC
    assert os.path.getsize(path) > 20_000
    img = mpl_image.imread(path)
    assert img.ndim == 3 and img.shape[0] > 500 and img.shape[1] > 700
    assert img[..., :3].std() > 0.05  # not a blank canvas
    return img


@pytest.mark.parametrize("form", ["unrestricted", "positive", "temporal_positive"])
def test_schlingel_png(tmp_path, device, rng, form):
    pytest.importorskip("matplotlib")
    rest = rng.standard_normal((30, 4))
    moved = rest * 1.5
    path = tmp_path / f"s_{form}.png"
    got = plot.schlingel([rest, moved], path, form=form, labels=["rest", "moved"], title="test", device=device)
    assert got == str(path)
    check_png(got)


def test_schlingel_single_group_and_edge_cases(tmp_path, device):
    pytest.importorskip("matplotlib")
    # one group from nested lists, float32, with a NaN point and a point at the origin
    pts = [[0.0, 0.0, 0.0, 0.0], [1.0, -2.0, 0.5, 3.0], [np.nan, 1.0, 1.0, 1.0]]
    check_png(plot.schlingel(pts, tmp_path / "one.png", connect=True, device=device))
    check_png(plot.schlingel(np.asarray(pts, np.float32), tmp_path / "f32.png", labels="one label", device=device))
    # all at the origin, and an empty group next to a full one: a unit scale, no crash
    check_png(plot.schlingel(np.zeros((3, 4)), tmp_path / "zero.png", device=device))
    check_png(plot.schlingel([np.zeros((0, 4)), np.ones((2, 4))], tmp_path / "empty.png", device=device))


def test_schlingel_errors(tmp_path, device):
    pytest.importorskip("matplotlib")
    pts = np.zeros((2, 4))
    with pytest.raises(ValueError, match="labels: expected 2 labels"):
        plot.schlingel([pts, pts], tmp_path / "x.png", labels=["only one"], device=device)
    with pytest.raises(ValueError, match="form: expected one of"):
        plot.schlingel(pts, tmp_path / "x.png", form="bogus", device=device)
    with pytest.raises(ValueError, match="points"):
        plot.schlingel(np.zeros((2, 3)), tmp_path / "x.png", device=device)
    assert not (tmp_path / "x.png").exists()


def test_schlingel_without_matplotlib(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib now raises ImportError
    with pytest.raises(ImportError, match=r'pip install "relvis-warp\[plot\]"'):
        plot.schlingel(np.zeros((1, 4)), tmp_path / "x.png")


def test_example_script(tmp_path, capsys, device):
    pytest.importorskip("matplotlib")
    spec = importlib.util.spec_from_file_location("schlingel_diagram_example", EXAMPLE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / "ex.png"
    got = mod.main(["--out", str(out), "--n", "12", "--beta", "0.5", "--device", device])
    assert got == str(out)
    check_png(got)
    line = capsys.readouterr().out.strip().splitlines()
    assert len(line) == 1 and line[0].startswith(f"wrote {out}")
    # the worldline is timelike through the origin, so its events stay inside the light cone after the boost
    ev = mod.sensor_events(12)
    assert (np.abs(ev[:, 1:]).max(axis=1) <= np.abs(ev[:, 0]) + 1e-12).all()
    with pytest.raises(SystemExit):
        mod.main(["--beta", "1.0", "--out", str(out)])


def test_records_csv_read_back(tmp_path, monkeypatch):
    """Without pyarrow a run's records are frames.csv (RecordWriter's fallback); the plots read them back through
    relvis_warp.io.table: numbers as float64 (an absent value NaN), flags as bool, text as text."""
    from relvis_warp.records import RecordWriter, columns

    monkeypatch.setitem(sys.modules, "pyarrow", None)  # import pyarrow now raises ImportError
    cols = columns(axes=["time"], channels=["gray"], imu=True, correspondence=True)
    w = RecordWriter(str(tmp_path), cols, {})
    assert not w.parquet
    batch = {name: [0, 1] for name, *_ in cols}
    batch.update(imu_in_range=[True, False], vp_found=[False, True], vp_x=[None, 12.5],
                 vp_reason=["no earlier frame yet", None], lam_time=[0.25, float("nan")])
    w.write(batch)
    assert w.close() == "frames.csv" and w.rows_on_disk() == 2
    got = plot._read_records(str(tmp_path))
    assert list(got) == [c[0] for c in cols]
    assert got["frame"].tolist() == [0.0, 1.0] and got["imu_in_range"].tolist() == [True, False]
    assert got["vp_x"][1] == 12.5 and np.isnan(got["vp_x"][0]) and np.isnan(got["lam_time"][1])
    assert got["vp_reason"].tolist() == ["no earlier frame yet", ""]
