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


# correspondence.png: what was decided about the vanishing point


def _vp(found, point=None, sigma=None, covariance=None, confidence=None, reason=""):
    from relvis_warp.correspondence import VanishingPoint

    return VanishingPoint(found, None if point is None else np.asarray(point, float), 0.5 if found else None,
                          np.zeros(0, bool), 10 if found else 0, 10 if found else 0, reason=reason,
                          covariance=None if covariance is None else np.asarray(covariance, float), sigma=sigma,
                          confidence=confidence)


def _corr_png(tmp_path, monkeypatch, vp, series=None, index=3):
    """feature_plots' overlay of a 320 x 180 frame; the figure it saved (captured) and the PNG read back."""
    cv2 = pytest.importorskip("cv2")
    pytest.importorskip("matplotlib")
    saved, save = [], plot._save
    monkeypatch.setattr(plot, "_save", lambda canvas, fig, out, name: (saved.append(fig), save(canvas, fig, out, name)))
    rng = np.random.default_rng(1)
    frame = (rng.random((180, 320, 3)) * 200).astype(np.uint8)
    p1 = rng.random((20, 2)) * [320, 180]
    corr = (p1, p1 + 2.0, vp, frame, index)
    got = plot.feature_plots(str(tmp_path), None, corr) if series is None else \
        plot.feature_plots(str(tmp_path), None, corr, vp_series=series)
    assert got == ["correspondence.png"] and not (tmp_path / "correspondence.png.partial").exists()
    img = cv2.imread(str(tmp_path / "correspondence.png"))
    assert img is not None and img.shape[0] > 500 and img.shape[1] > 700 and img.std() > 5
    return saved[0], img


def _texts(ax):
    return [t.get_text() for t in ax.texts]


def test_correspondence_point_inside(tmp_path, monkeypatch):
    cov = [[64.0, 20.0], [20.0, 36.0]]
    fig, _ = _corr_png(tmp_path, monkeypatch, _vp(True, (150.0, 80.0), 10.0, cov, 0.87))
    (ax,) = fig.axes  # no series: the overlay alone, as before
    labels = ax.get_legend_handles_labels()[1]
    assert any("(150, 80) px" in s and "1-sigma 10 px" in s and "confidence 87%" in s for s in labels)
    (ell,) = [ln for ln in ax.lines if ln.get_label() == "1-sigma ellipse (covariance)"]
    # the 1-sigma ellipse of the covariance: (p - c)^T C^-1 (p - c) = 1 all round
    d = np.stack([ell.get_xdata() - 150.0, ell.get_ydata() - 80.0], 1)
    np.testing.assert_allclose(np.einsum("ij,jk,ik->i", d, np.linalg.inv(cov), d), 1.0, atol=1e-9)
    assert not [c for c in ax.texts if getattr(c, "arrow_patch", None) is not None]


def test_correspondence_point_inside_without_covariance(tmp_path, monkeypatch):
    fig, _ = _corr_png(tmp_path, monkeypatch, _vp(True, (10.0, 170.0), 4.0, None, 0.5))
    (circle,) = [ln for ln in fig.axes[0].lines if ln.get_label() == "1-sigma circle"]
    np.testing.assert_allclose(np.hypot(circle.get_xdata() - 10.0, circle.get_ydata() - 170.0), 4.0)


def test_correspondence_point_off_the_image(tmp_path, monkeypatch):
    fig, _ = _corr_png(tmp_path, monkeypatch, _vp(True, (-3012.0, 351.0), 850.0, [[7e5, 0], [0, 2e4]], 0.72))
    ax = fig.axes[0]
    (arrow,) = [c for c in ax.texts if getattr(c, "arrow_patch", None) is not None]
    assert "vanishing point (-3012, 351) px, off the image" in arrow.get_text()
    assert "1-sigma 850 px" in arrow.get_text() and "confidence 72%" in arrow.get_text()
    np.testing.assert_allclose(arrow.xy, plot._border_point((-3012.0, 351.0), 320, 180))
    assert arrow.xy[0] == pytest.approx(-0.5)  # the left border: the point lies far to the left
    assert ax.get_xlim() == (-0.5, 319.5) and ax.get_ylim() == (179.5, -0.5)  # the view stays the image


@pytest.mark.parametrize("point", [(-3012.0, 351.0), (900.0, -2000.0), (1e5, 1e5 * 180 / 320), (159.5, 5e4),
                                   (-40.0, 89.5), (319.6, 179.6), (2000.0, -50.0)])
def test_border_point_geometry(point):
    W, H = 320, 180
    c = np.array([(W - 1) / 2, (H - 1) / 2])
    b = plot._border_point(point, W, H)
    p = np.asarray(point)
    # on the image border ...
    assert -0.5 - 1e-9 <= b[0] <= W - 0.5 + 1e-9 and -0.5 - 1e-9 <= b[1] <= H - 0.5 + 1e-9
    assert min(abs(b[0] + 0.5), abs(b[0] - (W - 0.5)), abs(b[1] + 0.5), abs(b[1] - (H - 0.5))) < 1e-9
    # ... on the segment from the image centre to the point
    d, e = p - c, b - c
    assert abs(d[0] * e[1] - d[1] * e[0]) <= 1e-9 * np.hypot(*d) * np.hypot(*e)
    assert 0.0 < e @ d <= d @ d
    # a point inside is its own border point
    np.testing.assert_array_equal(plot._border_point((12.0, 170.0), W, H), [12.0, 170.0])


def test_correspondence_without_a_point(tmp_path, monkeypatch):
    vp = _vp(False, reason="static camera: 0 of 20 matched pairs moved more than 1.06 px (at least 10 needed)")
    fig, _ = _corr_png(tmp_path, monkeypatch, vp)
    texts = _texts(fig.axes[0])
    assert "no vanishing point: static camera" in texts  # on the image, not only in the title
    assert any("0 of 20 matched pairs moved" in t for t in texts)
    assert "static camera" in fig.axes[0].get_title()


def test_correspondence_series(tmp_path, monkeypatch):
    nan = float("nan")
    series = [(0, False, nan, nan, nan, "no earlier frame yet"), (1, True, 150.0, 80.0, 2.0, ""),
              (2, False, None, None, None, "static camera"), (3, True, -3012.0, 351.0, 850.0, ""),
              (4, True, 152.0, 79.0, 2.5, ""), (5, False, nan, nan, nan, "static camera"),
              (6, False, nan, nan, nan, "no consistent focus")]
    fig, _ = _corr_png(tmp_path, monkeypatch, _vp(True, (-3012.0, 351.0), 850.0, None, 0.72), series, index=3)
    ax, panel, strip = fig.axes
    assert ax.get_position().height > 2 * panel.get_position().height  # a narrow panel under the overlay
    assert panel.get_position().y0 < ax.get_position().y0 and strip.get_position().y0 < panel.get_position().y0
    assert "found in 3 of 7 frames" in panel.get_title()
    assert panel.get_yscale() == "symlog"  # -3012 px next to points inside the image
    legend = [t.get_text() for t in strip.get_legend().get_texts()]
    for entry in ("found (3 frames)", "no earlier frame yet (1 frame)", "static camera (2 frames)",
                  "no consistent focus (1 frame)", "x (column) ± 1 sigma", "y (row) ± 1 sigma"):
        assert entry in legend
    # every frame has one decision marker, at its frame index
    marks = {ln.get_label(): ln.get_xdata().tolist() for ln in strip.lines if ln.get_marker() == "|"}
    assert marks == {"found (3 frames)": [1, 3, 4], "no earlier frame yet (1 frame)": [0],
                     "static camera (2 frames)": [2, 5], "no consistent focus (1 frame)": [6]}
    # x and y with their sigma where found, gaps where not
    bars = {c.get_label(): c for c in panel.containers}
    x_line, y_line = bars["x (column) ± 1 sigma"].lines[0], bars["y (row) ± 1 sigma"].lines[0]
    np.testing.assert_array_equal(np.asarray(x_line.get_ydata(), float), [nan, 150, nan, -3012, 152, nan, nan])
    np.testing.assert_array_equal(np.asarray(y_line.get_ydata(), float), [nan, 80, nan, 351, 79, nan, nan])


def test_correspondence_series_without_any_point(tmp_path, monkeypatch):
    vp = _vp(False, reason="no consistent focus: the lines are parallel (the vanishing point is at infinity)")
    series = [(i, False, None, None, None, "no earlier frame yet" if i == 0 else "no consistent focus")
              for i in range(4)]
    fig, _ = _corr_png(tmp_path, monkeypatch, vp, series, index=2)
    assert "no vanishing point in any frame" in _texts(fig.axes[1])
    assert "no vanishing point: no consistent focus" in _texts(fig.axes[0])
