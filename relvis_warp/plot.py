"""Plots. matplotlib is optional (``pip install "relvis-warp[plot]"``) and imported inside each function.

Figures are drawn on matplotlib's Agg canvas directly (no pyplot, no global backend switch) and written
as PNG.
"""

from __future__ import annotations

import os

import numpy as np

from ._arrays import to_numpy
from .schlingel import AXES_TEX, PLANES, schlingel_project

__all__ = ["feature_plots", "schlingel", "stream_plots"]

_FIG4 = {"positive": "Fig. 4a", "unrestricted": "Fig. 4b", "temporal_positive": "Fig. 4c"}
_COLORS = ("#1f5fa8", "#c8321e", "#2a8a3e", "#7a3fa0", "#c07a00", "#1a8f8f", "#555555")
_MARKERS = ("o", "^", "s", "D", "v", "P", "X")
_TEMPORAL_BG = "#fdf1e3"
_EUCLID_BG = "#edf3fa"


def _mpl():
    try:
        import matplotlib  # noqa: F401
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from matplotlib.ticker import MultipleLocator
    except ImportError as e:
        raise ImportError('relvis_warp.plot needs matplotlib: pip install "relvis-warp[plot]"') from e
    return Figure, FigureCanvasAgg, MultipleLocator


def _groups(points) -> list:
    """A list or tuple of arrays is a list of groups; anything else (an array, nested numbers) is one group."""
    if isinstance(points, (list, tuple)) and len(points) > 0 and all(hasattr(g, "shape") for g in points):
        return list(points)
    return [points]


def schlingel(points, path, *, form: str = "unrestricted", labels=None, title=None, connect: bool = False,
              device=None):
    """Draw the Schlingel diagram (Fig. 2-5) of batches of four-vectors to a PNG (Eq. 11-16; see docs/equations.md).

    One panel per plane: the temporal planes E1, E2, E6 (tinted, with the light cone |zeta| = |s| dashed, c = 1)
    on top, the Euclidean planes E3, E4, E5 (Fig. 3) below. Each point is drawn at its projection
    :func:`relvis_warp.schlingel.schlingel_project` on every plane, all panels on one scale, in metres.

    Args:
        points: four-vectors ``(..., 4)`` as ``[zeta, x, y, z]`` in metres, or a list/tuple of such arrays
            (one group each, e.g. rest and boosted; each gets its own colour and legend entry).
            Nested Python lists of numbers are one group.
        path: the PNG file to write.
        form: inverse form of Fig. 4 (``"unrestricted"``, ``"positive"``, ``"temporal_positive"``); it also
            sets the drawn range of each axis (magnitudes: from 0).
        labels: one legend label per group, or one string for one group (default ``"points"``, or
            ``"group 1"``, ...).
        title: figure title (default: names the form).
        connect: join each group's points in order (a trajectory) as well as marking them.
        device: where the projection runs (default: see :func:`relvis_warp.default_device`).
    Returns:
        ``path`` as a string.
    Raises:
        ImportError: matplotlib is not installed (naming the ``plot`` extra).
        ValueError: a number of labels other than the number of groups; points or a form that
            :func:`relvis_warp.schlingel.schlingel_project` refuses.
        OSError: the PNG cannot be written.
    """
    Figure, FigureCanvasAgg, MultipleLocator = _mpl()
    groups = _groups(points)
    if labels is None:
        labels = ["points"] if len(groups) == 1 else [f"group {i + 1}" for i in range(len(groups))]
    else:
        labels = [labels] if isinstance(labels, str) else [str(s) for s in labels]
        if len(labels) != len(groups):
            raise ValueError(f"labels: expected {len(groups)} labels (one per group), got {len(labels)}")
    # the projection (and the form's validation) is relvis_warp.schlingel's, the one implementation
    proj = [to_numpy(schlingel_project(g, form, device=device)).reshape(-1, 6, 2).astype(np.float64)
            for g in groups]

    finite = [np.abs(p[np.isfinite(p)]) for p in proj]
    big = max((float(f.max()) for f in finite if f.size), default=0.0)
    L = big if big > 0 else 1.0
    pad = 0.12 * L

    def span(axis: int) -> tuple[float, float]:
        folded = form == "positive" or (form == "temporal_positive" and axis == 0)
        return (-pad, L + pad) if folded else (-L - pad, L + pad)

    # one tick step on every panel: 1, 2, 2.5 or 5 times a power of ten, about four per half axis
    e = 10.0 ** np.floor(np.log10(L / 4))
    step = next(m * e for m in (1.0, 2.0, 2.5, 5.0, 10.0) if m * e >= L / 4 * 0.999)

    fig = Figure(figsize=(13.0, 9.0), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    grid = fig.subplots(2, 3)
    order = [("E1", "E2", "E6"), ("E3", "E4", "E5")]
    handles = {}
    for row, names in enumerate(order):
        for col, name in enumerate(names):
            ax = grid[row][col]
            (a, b), temporal = PLANES[name]
            r = list(PLANES).index(name)
            ax.set_facecolor(_TEMPORAL_BG if temporal else _EUCLID_BG)
            (x0, x1), (y0, y1) = span(a), span(b)
            ax.set_xlim(x0, x1)
            ax.set_ylim(y0, y1)
            ax.set_aspect("equal", adjustable="box")
            ax.xaxis.set_major_locator(MultipleLocator(step))
            ax.yaxis.set_major_locator(MultipleLocator(step))
            for side in ax.spines.values():
                side.set_color("#b8b8b8")
            ax.tick_params(labelsize=8, colors="#555555")
            ax.grid(True, color="white", linewidth=0.9)
            ax.set_axisbelow(True)
            # the plane's two axes through the origin, arrows at the positive ends
            arrow = dict(arrowstyle="-|>", color="#303030", linewidth=1.2, mutation_scale=12)
            ax.annotate("", xy=(x1, 0), xytext=(x0, 0), arrowprops=arrow, annotation_clip=False)
            ax.annotate("", xy=(0, y1), xytext=(0, y0), arrowprops=arrow, annotation_clip=False)
            ax.text(x1, 0.03 * L, AXES_TEX[a], ha="right", va="bottom", fontsize=14, color="#202020")
            ax.text(0.03 * L, y1, AXES_TEX[b], ha="left", va="top", fontsize=14, color="#202020")
            if temporal:
                # the light cone |zeta| = |s| (c = 1), the branches inside the drawn range only
                R = L + pad
                for sx in (-1.0, 1.0):
                    for sz in (-1.0, 1.0):
                        if sx * R >= x0 and sz * R >= y0:
                            (cone,) = ax.plot([0.0, sx * R], [0.0, sz * R], "--", color="#9a8f80", linewidth=0.9,
                                              zorder=1)
                handles.setdefault("light cone $|\\zeta| = |s|$ (c = 1)", cone)
            for g, (p, lab) in enumerate(zip(proj, labels, strict=True)):
                color, marker = _COLORS[g % len(_COLORS)], _MARKERS[g % len(_MARKERS)]
                u, v = p[:, r, 0], p[:, r, 1]
                if connect and len(u) > 1:
                    ax.plot(u, v, "-", color=color, linewidth=1.0, alpha=0.5, zorder=2)
                # the first group small and filled on top, later ones larger and open beneath, so that
                # coinciding projections (a boost leaves the planes across it unchanged) stay visible
                top = 3 + len(proj)
                if g == 0:
                    sc = ax.scatter(u, v, s=14, color=color, marker=marker, edgecolors="none", zorder=top)
                else:
                    sc = ax.scatter(u, v, s=46, facecolors="none", edgecolors=color, marker=marker, linewidths=0.9,
                                    alpha=0.85, zorder=top - g)
                handles.setdefault(lab, sc)
            kind = "temporal" if temporal else "Euclidean"
            ax.set_title(f"$E_{r + 1}$ = span{{{AXES_TEX[a]}, {AXES_TEX[b]}}}   ({kind})", fontsize=11,
                         color="#8a4b00" if temporal else "#1d4f86")
            ax.set_xlabel(f"{AXES_TEX[a]} [m]", fontsize=9, color="#555555")
            ax.set_ylabel(f"{AXES_TEX[b]} [m]", fontsize=9, color="#555555")
    order_lab = list(dict.fromkeys(labels)) + [k for k in handles if k not in labels]
    fig.legend([handles[k] for k in order_lab], order_lab, loc="outside lower center", ncol=len(order_lab),
               frameon=False, fontsize=10)
    form_name = {"positive": "positive course", "unrestricted": "unrestricted",
                 "temporal_positive": "temporal positive"}[form]
    fig.suptitle(title if title is not None else
                 f"Schlingel diagram: planes $E_1 \\ldots E_6$, {form_name} form ({_FIG4[form]})", fontsize=14)
    path = os.fspath(path)
    fig.savefig(path, format="png")
    return path


def _save(canvas, fig, out: str, name: str) -> None:
    """A PNG under its final name only when complete: written as NAME.partial, then renamed."""
    tmp = os.path.join(out, name + ".partial")
    canvas(fig).print_png(tmp)
    os.replace(tmp, os.path.join(out, name))


_CHANNEL_COLORS = {"b": "#1f5fa8", "g": "#2a8a3e", "r": "#c8321e", "a": "#555555", "gray": "#222222"}


def _read_records(out: str, path: str | None = None) -> dict[str, np.ndarray]:
    """The per-frame records of a run as columns: ``path`` (Parquet or CSV by its name), else ``frames.parquet``,
    else ``frames.csv`` in ``out``."""
    if path is None:
        path = os.path.join(out, "frames.parquet")
        if not os.path.exists(path):
            path = os.path.join(out, "frames.csv")
    if ".parquet" in os.path.basename(path):
        import pyarrow.parquet as pq

        t = pq.read_table(path)
        return {n: t.column(n).to_numpy(zero_copy_only=False) for n in t.column_names}
    from .errors import InputError
    from .io.table import read_table

    table = read_table(path, strip_hash=False)
    cols = {}
    for i, name in enumerate(table.header):
        cells = table.column(i)
        if all(c in ("True", "False") for c in cells):
            cols[name] = np.array([c == "True" for c in cells])
            continue
        try:
            cols[name] = table.floats(i)  # an empty cell (a value that can be absent) is NaN
        except InputError:
            cols[name] = np.array(cells)  # a text column
    return cols


def stream_plots(out: str, summary, snap: dict | None, records: str | None = None) -> list[str]:
    """The PNGs of a pipeline run: histogram peaks and lambda over time (``histograms.png``), and one frame's N_k
    view and sensor maps (``snapshot.png``). Each is written under a ``.partial`` name, then renamed.

    Args:
        out: the run's output folder.
        summary: the run's :class:`~relvis_warp.pipeline.RunSummary` (its ``axes`` and ``config``).
        snap: the snapshot (``frame``, ``N``, ``maps``, ``lam``, ``index``, ``channels``), or None for no
            ``snapshot.png``.
        records: the run's records file, Parquet or CSV by its name (default ``frames.parquet``, else
            ``frames.csv`` in ``out``; a CSV is read by :func:`relvis_warp.io.table.read_table`).
    Returns:
        The file names written into ``out``.
    Raises:
        ImportError: matplotlib (or, for Parquet records, pyarrow) is not installed.
        InputError: a records CSV that cannot be read.
        OSError: a PNG cannot be written.
    """
    Figure, FigureCanvasAgg, _ = _mpl()
    cols = _read_records(out, records)
    written = []
    if cols:
        frame = cols["frame"]
        # channel columns are named by colour (peak_b, peak_g, peak_r; peak_gray for one channel)
        chans = [k[5:] for k in cols if k.startswith("peak_") and not k.startswith("peak_height_")]
        fig = Figure(figsize=(11, 7.5), dpi=110)
        ax1, ax2, ax3 = fig.subplots(3, 1, sharex=True)
        for ch in chans:
            col = _CHANNEL_COLORS.get(ch, "#555555")
            ax1.plot(frame, cols[f"peak_{ch}"], color=col, lw=1.2, label=f"frame, channel {ch}")
            ax1.plot(frame, cols[f"n_peak_{ch}"], color=col, lw=1.0, ls="--", label=f"N_k view, channel {ch}")
        ax1.set_ylabel("histogram peak bin")
        ax1.set_title(f"Histogram peaks over time (k = {summary.config.get('k')}, Fig. 15)")
        ax1.legend(ncol=3, fontsize=7, loc="upper right")
        for a, name in enumerate(summary.axes):
            ax2.plot(frame, cols[f"lam_{name}"], color=_COLORS[a % len(_COLORS)], lw=1.0, label=name)
            ax3.plot(frame, cols[f"green_{name}"], color=_COLORS[a % len(_COLORS)], lw=1.0, label=name)
        ax2.set_ylabel("lambda (Eq. 55)")
        ax2.legend(ncol=5, fontsize=7, loc="upper right")
        ax3.set_ylabel("green ratio (Fig. 28)")
        ax3.set_xlabel("frame")
        fig.tight_layout()
        _save(FigureCanvasAgg, fig, out, "histograms.png")
        written.append("histograms.png")
    if snap is not None:
        maps = snap["maps"]
        n_maps = 0 if maps is None else len(maps)
        ncol = min(4, n_maps + 2)
        nrow = 1 + (n_maps + 2 - 1) // ncol
        fig = Figure(figsize=(3.2 * ncol, 2.9 * nrow), dpi=100)
        panels = [("frame", snap["frame"]), (f"N_k view (k = {summary.config.get('k')})", snap["N"])]
        panels += [(f"map {name}, lambda = {lam:.3g}", m) for name, lam, m in
                   zip(summary.axes, snap["lam"], maps if maps is not None else [], strict=False)]
        for p, (title, img) in enumerate(panels):
            ax = fig.add_subplot(nrow, ncol, p + 1)
            bgr = tuple(snap.get("channels", ("b", "g", "r")))[:3] == ("b", "g", "r")
            im = (img[..., 2::-1] if bgr else img[..., :3]) if img.shape[-1] >= 3 else img[..., 0]  # as RGB
            ax.imshow(im, cmap=None if img.shape[-1] == 3 else "gray")
            ax.set_title(title, fontsize=8)
            ax.axis("off")
        fig.suptitle(f"Frame {snap['index'] - 1}: superimposition and sensor maps (Eq. 48, 56)", fontsize=10)
        fig.tight_layout()
        _save(FigureCanvasAgg, fig, out, "snapshot.png")
        written.append("snapshot.png")
    return written


# the per-frame decision strip: found, the first frames without a pair, then the codes of REASONS
_VP_CODE_COLORS = {"found": "#2a8a3e", "no earlier frame yet": "#9a9a9a", "too few moving points": "#d4a800",
                   "static camera": "#7a3fa0", "no consistent focus": "#c8321e"}
_VP_X, _VP_Y = "#1f5fa8", "#d9730d"


def _border_point(point, width: int, height: int) -> np.ndarray:
    """Where the segment from the image centre to ``point`` leaves the image (``point`` itself when inside).

    Pixel centres are at integers, so the image spans ``[-0.5, width - 0.5] x [-0.5, height - 0.5]`` px."""
    c = np.array([(width - 1) / 2.0, (height - 1) / 2.0])
    d = np.asarray(point, dtype=np.float64) - c
    half = np.array([width / 2.0, height / 2.0])
    with np.errstate(divide="ignore"):
        t = np.min(np.where(d != 0, half / np.abs(d), np.inf))
    return c + min(1.0, float(t)) * d


def _inside(point, width: int, height: int) -> bool:
    x, y = float(point[0]), float(point[1])
    return -0.5 <= x <= width - 0.5 and -0.5 <= y <= height - 0.5


def _draw_vp(ax, vp, width: int, height: int) -> None:
    """The decision on the overlay: the point and its 1-sigma ellipse, an arrow to a point off the image, or the
    reason there is none."""
    if not vp.found:
        code, _, detail = vp.reason.partition(":")
        ax.text(0.5, 0.97, f"no vanishing point: {code}", transform=ax.transAxes, ha="center", va="top",
                fontsize=15, color="#b01e10", fontweight="bold",
                bbox=dict(boxstyle="round,pad=0.4", fc="white", ec="#b01e10", alpha=0.85))
        if detail.strip():
            import textwrap

            ax.text(0.5, 0.86, textwrap.fill(detail.strip(), 110), transform=ax.transAxes, ha="center", va="top",
                    fontsize=7, color="#202020", bbox=dict(boxstyle="round,pad=0.3", fc="white", ec="none",
                                                           alpha=0.75))
        return
    x, y = float(vp.point[0]), float(vp.point[1])
    sig = float(vp.sigma) if vp.sigma is not None else float("nan")
    conf = f"{vp.confidence:.0%}" if vp.confidence is not None else "n/a"
    if _inside(vp.point, width, height):
        ax.plot([x], [y], marker="x", color="yellow", ms=14, mew=3, linestyle="none",
                label=f"vanishing point ({x:.0f}, {y:.0f}) px: 1-sigma {sig:.3g} px, confidence {conf}"
                      + ("" if vp.residual is None else f", residual {vp.residual:.2f} px"))
        a = np.linspace(0.0, 2.0 * np.pi, 181)
        if vp.covariance is not None and np.all(np.isfinite(vp.covariance)):
            # the covariance's 1-sigma ellipse: the axes are the square roots of its eigenvalues
            ev, V = np.linalg.eigh(np.asarray(vp.covariance, dtype=np.float64))
            e = V @ (np.sqrt(np.clip(ev, 0.0, None))[:, None] * np.stack([np.cos(a), np.sin(a)]))
            label = "1-sigma ellipse (covariance)"
        else:
            e = sig * np.stack([np.cos(a), np.sin(a)])
            label = "1-sigma circle"
        ax.plot(x + e[0], y + e[1], color="yellow", lw=1.4, label=label)
        return
    # off the image: an arrow at the border, along the line from the image centre towards the point
    tip = _border_point(vp.point, width, height)
    u = np.asarray(vp.point, dtype=np.float64) - np.array([(width - 1) / 2.0, (height - 1) / 2.0])
    u = u / np.hypot(*u)
    tail = tip - 0.16 * min(width, height) * u
    ha = "center" if abs(u[0]) < 0.3 else ("left" if u[0] < 0 else "right")
    va = "center" if abs(u[1]) < 0.3 else ("top" if u[1] < 0 else "bottom")  # rows grow downwards
    ax.annotate(f"vanishing point ({x:.0f}, {y:.0f}) px, off the image\n1-sigma {sig:.3g} px, confidence {conf}",
                xy=tuple(tip), xytext=tuple(tail), ha=ha, va=va, fontsize=8, color="#202020",
                bbox=dict(boxstyle="round,pad=0.3", fc="yellow", ec="none", alpha=0.85),
                arrowprops=dict(arrowstyle="-|>", color="yellow", lw=2.5, mutation_scale=22, shrinkA=0, shrinkB=0))


def _read_series(vp_series):
    """``(frame, found, x, y, sigma, code)`` rows as arrays; None (absent) values as NaN."""
    rows = list(vp_series)
    frame = np.array([float(r[0]) for r in rows])
    found = np.array([bool(r[1]) for r in rows], dtype=bool)
    xys = np.array([[np.nan if v is None else float(v) for v in r[2:5]] for r in rows], dtype=np.float64)
    xys = xys.reshape(-1, 3)
    xys[~found] = np.nan
    code = ["found" if f else str(r[5]) for f, r in zip(found, rows, strict=True)]
    return frame, found, xys[:, 0], xys[:, 1], xys[:, 2], code


def _draw_series(ax, strip, vp_series, width: int, height: int, index) -> None:
    """The run's vanishing point per frame (x and y with +-1 sigma) over a strip of every frame's decision."""
    frame, found, x, y, sig, code = _read_series(vp_series)
    sig0 = np.where(np.isfinite(sig), sig, 0.0)
    for v, color, name in ((x, _VP_X, "x (column)"), (y, _VP_Y, "y (row)")):
        ax.fill_between(frame, v - sig0, v + sig0, color=color, alpha=0.22, linewidth=0)
        # error bars show the sigma of isolated frames, which a band leaves out; over long runs the band suffices
        ax.errorbar(frame, v, yerr=sig0 if len(frame) <= 150 else None, fmt="-", marker=".", ms=4, lw=1.0,
                    color=color, elinewidth=0.7, capsize=0, label=f"{name} ± 1 sigma")
    ax.axhline(width - 0.5, color=_VP_X, lw=0.7, ls=":")
    ax.axhline(height - 0.5, color=_VP_Y, lw=0.7, ls=":")
    ax.axhline(-0.5, color="#808080", lw=0.7, ls=":", label="image edges")
    band = np.concatenate([x - sig0, x + sig0, y - sig0, y + sig0, [-0.5, width - 0.5]])
    band = band[np.isfinite(band)]
    lo, hi = float(band.min()), float(band.max())
    lin = float(max(width, height))
    if max(-lo, hi) > 1.5 * lin:
        # points far off the image: linear across the image, logarithmic beyond, so both stay readable
        ax.set_yscale("symlog", linthresh=lin, linscale=2.0)
        ax.set_ylim(lo - 0.1 * max(-lo, lin) if lo < 0 else -0.1 * lin, hi + 0.1 * max(hi, lin))
    else:
        ax.set_ylim(lo - 0.06 * (hi - lo), hi + 0.06 * (hi - lo))
    if index is not None:
        ax.axvline(float(index), color="#202020", lw=0.8, ls="--", label="frame shown above")
        strip.axvline(float(index), color="#202020", lw=0.8, ls="--")
    ax.set_ylabel("vanishing point [px]", fontsize=8)
    ax.tick_params(labelsize=7, labelbottom=False)
    ax.grid(True, color="#e4e4e4", linewidth=0.6)
    ax.set_title(f"Vanishing point per frame: found in {int(found.sum())} of {len(frame)} frames", fontsize=9)
    if not found.any():
        ax.text(0.5, 0.5, "no vanishing point in any frame", transform=ax.transAxes, ha="center", va="center",
                fontsize=10, color="#b01e10")
    extra = iter(_COLORS[4:] + _COLORS[:4])
    known = list(_VP_CODE_COLORS)
    for c in sorted(set(code), key=lambda k: (known.index(k) if k in known else len(known), k)):
        sel = np.array([k == c for k in code])
        color = _VP_CODE_COLORS.get(c) or next(extra, "#555555")
        n = int(sel.sum())
        strip.plot(frame[sel], np.zeros(n), "|", ms=12, mew=1.6, color=color,
                   label=f"{c} ({n} frame{'' if n == 1 else 's'})")
    strip.set_yticks([])
    strip.set_ylim(-1.0, 1.0)
    strip.set_xlabel("frame", fontsize=8)
    strip.tick_params(labelsize=7)
    strip.set_ylabel("decision", fontsize=7, rotation=0, ha="right", va="center")
    # one legend under the strip for both panels, so that neither covers its data
    h1, l1 = ax.get_legend_handles_labels() if found.any() else ([], [])
    h2, l2 = strip.get_legend_handles_labels()
    strip.legend(h1 + h2, l1 + l2, loc="upper center", bbox_to_anchor=(0.5, -0.9), ncol=4, fontsize=7,
                 frameon=False)
    if len(frame):
        pad = max(0.5, 0.01 * float(np.ptp(frame)))
        strip.set_xlim(float(frame.min()) - pad, float(frame.max()) + pad)


def feature_plots(out: str, density, corr, *, vp_series=None) -> list[str]:
    """The feature PNGs of a run: feature density against k (Fig. 16-18, ``feature_density.png``) and a
    correspondence overlay (Fig. 19-20, ``correspondence.png``): matched features at t1 and t2, the line through
    each pair, and what was decided about the vanishing point.

    On the overlay a found point inside the image is marked with its 1-sigma ellipse (from its covariance; a circle
    of radius ``sigma`` without one), its 1-sigma radius and confidence in the legend; a found point off the image
    is an arrow at the image border on the line from the image centre towards it, with its coordinates; a pair
    without a point says ``no vanishing point: <code>`` on the image, with the figures of its reason. With
    ``vp_series`` a narrow panel below shows the run's point per frame and every frame's decision.

    Args:
        out: the run's output folder.
        density: a :class:`~relvis_warp.features.FeatureDensity` (its ``detectors``, ``ks`` and ``mean()``), or
            None for no density plot.
        corr: ``(p1, p2, vanishing_point, frame, index)``: ``(M, 2)`` matched points at t1 and t2 in pixels, a
            :class:`~relvis_warp.correspondence.VanishingPoint`, the ``(H, W[, C])`` frame and its index; or None
            for no correspondence plot.
        vp_series: the run's vanishing point per frame, a sequence of ``(frame, found, x, y, sigma, code)``: frame
            index (int), found (bool), the point's column and row and its 1-sigma radius (float px; NaN or None
            when not found; the point may lie far off the image), and ``code`` (str: ``""`` when found, else one of
            :data:`~relvis_warp.correspondence.REASONS` or ``"no earlier frame yet"``). Drawn as x and y with
            +-1 sigma over the frame index, and a strip of markers coloured by decision with their counts, under
            the overlay (which needs ``corr``); None or empty for the overlay alone.
    Returns:
        The file names written into ``out``.
    Raises:
        ImportError: matplotlib is not installed.
        OSError: a PNG cannot be written.
    """
    Figure, FigureCanvasAgg, _ = _mpl()
    written = []
    if density is not None and len(density.detectors):
        fig = Figure(figsize=(6.5, 4.2), dpi=110)
        ax = fig.add_subplot(1, 1, 1)
        mean = density.mean()
        for d, name in enumerate(density.detectors):
            par = (getattr(density, "params", None) or {}).get(name, {})
            label = f"{name} (threshold {par['threshold']})" if name == "fast" and "threshold" in par else name
            ax.plot(density.ks, mean[d], marker=_MARKERS[d % len(_MARKERS)], color=_COLORS[d % len(_COLORS)],
                    label=label)
        ax.set_xlabel("k (frames superimposed; k = 1 is the original frame)")
        ax.set_ylabel("features per frame (mean)")
        ax.set_xticks(list(density.ks))
        ax.set_title("Feature density against superimposition (Fig. 16-18)")
        ax.legend()
        fig.tight_layout()
        _save(FigureCanvasAgg, fig, out, "feature_density.png")
        written.append("feature_density.png")
    if corr is not None:
        p1, p2, vp, frame, index = corr
        H, W = frame.shape[:2]
        series = vp_series is not None and len(vp_series) > 0
        img_h = 9 * H / W + 0.6
        fig = Figure(figsize=(9, img_h + (3.1 if series else 0.0)), dpi=110, layout="constrained")
        if series:
            ax, ax_s, strip = fig.subplots(3, 1, height_ratios=[img_h, 1.9, 0.35])
            strip.sharex(ax_s)
        else:
            ax = fig.add_subplot(1, 1, 1)
        ax.imshow(frame[..., ::-1] if frame.ndim == 3 and frame.shape[-1] == 3 else frame.squeeze(), cmap="gray")
        if len(p1):
            for a, b in zip(p1, p2, strict=True):
                ax.plot([a[0], b[0]], [a[1], b[1]], color="#2a8a3e", lw=0.6, alpha=0.8)
            ax.scatter(p1[:, 0], p1[:, 1], s=4, color="#1f5fa8", label="t1")
            ax.scatter(p2[:, 0], p2[:, 1], s=4, color="#c8321e", label="t2")
        _draw_vp(ax, vp, W, H)
        ax.set_xlim(-0.5, W - 0.5)
        ax.set_ylim(H - 0.5, -0.5)
        ax.axis("off")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="lower right", fontsize=8)
        ax.set_title(f"Frame {index}: correspondences and the vanishing point (Fig. 19-20)"
                     + ("" if vp.found else f": none ({vp.code})"), fontsize=9)
        if series:
            _draw_series(ax_s, strip, vp_series, W, H, index)
        _save(FigureCanvasAgg, fig, out, "correspondence.png")
        written.append("correspondence.png")
    return written
