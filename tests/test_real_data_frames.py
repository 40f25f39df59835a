"""Frame kernels on a real recording: the first 60 frames of phone-walk with its IMU log (../shared/data)."""

import os

import numpy as np
import pytest
from conftest import DATA

from relvis_warp import frames as F

WALK = os.path.join(DATA, "phone-walk")
N_FRAMES = 60

pytestmark = pytest.mark.skipif(not os.path.exists(os.path.join(WALK, "video.mp4")), reason="no ../shared/data")


def load_walk(n):
    cv2 = pytest.importorskip("cv2")
    cap = cv2.VideoCapture(os.path.join(WALK, "video.mp4"))
    frames = []
    while len(frames) < n:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f)
    cap.release()
    ts = np.loadtxt(os.path.join(WALK, "frames.csv"), delimiter=",", skiprows=1, usecols=0, dtype=np.int64)[:n]
    imu = np.loadtxt(os.path.join(WALK, "imu.csv"), delimiter=",", skiprows=1)
    t_imu = imu[:, 0].astype(np.int64)
    # the frame timestamps are on the IMU's clock: interpolate each axis linearly at every frame
    acc = np.stack([np.interp(ts, t_imu, imu[:, 4 + i]) for i in range(3)], -1)
    gyr = np.stack([np.interp(ts, t_imu, imu[:, 1 + i]) for i in range(3)], -1)
    t_s = (ts - ts[0]) / 1e9 + 1.0  # time axis (s, offset so it never sums to zero)
    return np.stack(frames), np.concatenate([acc, gyr, t_s[:, None]], -1)


@pytest.mark.parametrize("delta", [128.0, 1.0], ids=["delta128", "delta1"])
def test_phone_walk_maps_and_peaks(device, capsys, delta):
    frames, samples = load_walk(N_FRAMES)
    assert frames.shape == (N_FRAMES, 1280, 960, 3)
    h, w, c = frames.shape[1:]
    names = ["ax", "ay", "az", "gx", "gy", "gz", "t"]
    fp = F.FramePass((h, w, c), k=2, n_maps=len(names), delta=delta, out_of_range="clip", device=device)
    lams, peaks = [], []
    for n in range(N_FRAMES):
        fp.update(frames[n], samples[n])
        r = fp.results()
        # every map's histogram sums to H * W per channel, and so does the image's
        assert (r["map_hist"].sum(-1) == h * w).all()
        assert (r["hist"].sum(-1) == h * w).all()
        lams.append(r["lam"])
        peaks.append(r["map_hist"].argmax(-1))  # (M, C)
    lams, peaks = np.array(lams), np.array(peaks)
    # does a map's histogram peak sit at lambda? (the paper's claim for Fig. 24-25)
    at = np.abs(peaks - lams[:, :, None]) <= 1.0
    with capsys.disabled():
        print(f"\nphone-walk, first {N_FRAMES} frames, delta = {delta:g} (scale {128 / delta:g}), out of range: clip")
        print("axis  lambda (median, min..max)      peak bin per channel B/G/R (median)   peak within 1 of lambda")
        for m, name in enumerate(names):
            med = np.median(peaks[:, m, :], axis=0)
            print(f"{name:>4}  {np.median(lams[:, m]):7.3f} ({lams[:, m].min():7.3f}..{lams[:, m].max():7.3f})"
                  f"      {med[0]:5.0f} {med[1]:5.0f} {med[2]:5.0f}                     {at[:, m].mean():6.1%}")
    assert np.isfinite(lams).all()


# -- readings of Eq. 55-56 against the paper's Fig. 25 and Fig. 28 claims (issue 14) --------------------------------
# Each reading is a NumPy table (byte value -> map value, round half up, clamped to [0, 255]) of lambda; the
# sentence of the paper that allows it is quoted in docs/equations.md ("Other readings of Eq. 55-56").

def _t(a, b):
    """The paper's relativistic vector addition T = (a + b) / (1 + a b) (c = 1)."""
    return (a + b) / (1 + a * b)


def _round(x):
    return np.clip(np.floor(x + 0.5), 0, 255).astype(np.int64)


_V = np.arange(256.0)
READINGS = {
    # the project's reading: normalised by 255 (equal to un-normalised values with T's c = 255)
    "norm255": lambda lam: _round(255 * _t((_V / 255 + lam / 255) / 2, lam / 255)),
    # normalised by 256, the text's "intensity spectrum (0 to 256)" (equal to c = 256)
    "norm256": lambda lam: _round(256 * _t((_V / 256 + lam / 256) / 2, lam / 256)),
    # Eq. 56 as printed on raw byte values, no c
    "raw": lambda lam: _round(_t((_V + lam) / 2, lam)),
    # I_s the plain image intensity (no averaging)
    "plain": lambda lam: _round(255 * _t(_V / 255, lam / 255)),
    # the averaging after the addition: (T(I, l) + l) / 2
    "avg_after": lambda lam: _round(255 * (_t(_V / 255, lam / 255) + lam / 255) / 2),
    # signed intensities in [-1, 1] (velocities may be negative)
    "signed": lambda lam: _round(255 * (_t((2 * _V / 255 - 1 + 2 * lam / 255 - 1) / 2, 2 * lam / 255 - 1) + 1) / 2),
}
#: what "the histogram peak" is taken of: the map, the pixel difference map - image, the histogram difference
PEAKS = ("map", "map-image", "hist(map)-hist(image)")
NAMES = ("ax", "ay", "az", "gx", "gy", "gz", "t")


def _reading_peaks(tab, h):
    """Peak bin per channel (3,) and occupied bins per channel (3,) of each peak meaning, for table ``tab`` and the
    image's histogram ``h`` (3, 256): a map value depends on the byte alone, so every histogram is ``h`` pushed
    through a function of the byte."""
    mh = np.stack([np.bincount(tab, weights=h[c], minlength=256) for c in range(3)])
    dh = np.stack([np.bincount(tab - np.arange(256) + 255, weights=h[c], minlength=511) for c in range(3)])
    return {"map": (mh.argmax(-1), (mh > 0).sum(-1)), "map-image": (dh.argmax(-1) - 255, (dh > 0).sum(-1)),
            "hist(map)-hist(image)": ((mh - h).argmax(-1), (mh > 0).sum(-1))}


_WALK_STATS = {}


def _walk_stats():
    """The first 60 frames' per-channel histograms (N, 3, 256), joint histograms of (G, max(B, R)) (N, 256, 256) and
    the image's strict-green ratio (N,), and the samples; computed once."""
    if not _WALK_STATS:
        frames, samples = load_walk(N_FRAMES)
        hist = np.stack([[np.bincount(f[..., c].ravel(), minlength=256) for c in range(3)] for f in frames])
        joint, green = [], []
        for f in frames:
            b, g, r = (f[..., i].astype(np.int64).ravel() for i in range(3))
            joint.append(np.bincount(g * 256 + np.maximum(b, r), minlength=65536).reshape(256, 256))
            green.append(np.mean((g > b) & (g > r)))
        _WALK_STATS.update(hist=hist, joint=np.stack(joint), green=np.array(green), samples=samples,
                           npix=frames.shape[1] * frames.shape[2])
    return _WALK_STATS


def _walk_lambdas(samples, delta, sign, device):
    """lambda per frame and axis (N, A) as the fused pass computes it (frame 0: scale), under clip; ``sign = -1``
    flips r (lambda = scale (1 + r))."""
    scale = 128.0 / delta
    lam = F.sensor_intensities(samples, delta, out_of_range="black", device=device)  # as computed
    lam = np.concatenate([np.full((1, samples.shape[1]), scale), lam])
    if sign < 0:
        lam = 2 * scale - lam
    return np.clip(lam, 0, 255)


def test_eq56_readings_norm255_is_the_library(device):
    """The NumPy table of the project's reading equals :func:`relvis_warp.frames.sensor_lut`."""
    lam = np.array([0.0, 0.4, 1.0, 1.01, 38.0, 127.5, 128.0, 156.0, 254.6, 255.0])
    lut = np.asarray(F.sensor_lut(lam, out_of_range=None, device=device))
    np.testing.assert_array_equal(lut, np.stack([READINGS["norm255"](x) for x in lam]))


@pytest.mark.parametrize("delta", [128.0, 1.0], ids=["delta128", "delta1"])
def test_eq56_readings_peak_at_lambda(device, capsys, delta):
    """No reading of Eq. 55-56 puts the map histograms' peaks at lambda on phone-walk, except where the histogram
    the peak is taken from has collapsed to a few bins (delta = 128: lambda is about 1 and the map, or map - image,
    is nearly constant, as a map of the constant round(lambda) would be): there the peak sits at lambda whatever the
    image, with none of the paper's "color gradients" left."""
    st = _walk_stats()
    hist = st["hist"]
    rows = []
    for sign, sname in ((1.0, "r"), (-1.0, "-r")):
        lam = _walk_lambdas(st["samples"], delta, sign, device)
        for rname, fn in READINGS.items():
            at = {k: [] for k in PEAKS}
            occ = {k: [] for k in PEAKS}
            for n in range(N_FRAMES):
                for m in range(len(NAMES)):
                    for k, (p, o) in _reading_peaks(fn(lam[n, m]), hist[n]).items():
                        at[k].append(np.abs(p - lam[n, m]) <= 1.0)
                        occ[k].append(o)
            rows.append((sname, rname, {k: (np.mean(at[k]), np.mean(occ[k])) for k in PEAKS}))
    with capsys.disabled():
        print(f"\nphone-walk, first {N_FRAMES} frames, delta = {delta:g}: maps whose histogram peak lies within 1 of "
              "lambda (mean occupied bins of that histogram; the image's: "
              f"{(hist > 0).sum(-1).mean():.0f})")
        print(f"{'r':>3} {'reading':>10}  " + "  ".join(f"{k:>26}" for k in PEAKS))
        for sname, rname, res in rows:
            print(f"{sname:>3} {rname:>10}  " + "  ".join(f"{res[k][0]:>17.1%} ({res[k][1]:5.1f})" for k in PEAKS))
    for sname, rname, res in rows:
        for k, (frac, occupied) in res.items():
            if delta == 1.0:
                # lambda spread over 0..255 (median about 125, like the paper's 38 and 128-156): every reading fails
                assert frac < 0.2, (sname, rname, k, frac)
            else:
                # lambda about 1: a reading "holds" only where its histogram has collapsed to a handful of bins
                assert frac < 0.2 or occupied <= 12, (sname, rname, k, frac, occupied)
    # the project's reading never puts a majority of peaks at lambda, with either sign of r
    assert all(res["map"][0] < 0.1 for _, rname, res in rows if rname == "norm255")


@pytest.mark.parametrize("delta", [128.0, 1.0], ids=["delta128", "delta1"])
def test_eq56_readings_green_ratio(device, capsys, delta):
    """Fig. 28's "the inclusion of time increases the green ratio": under every reading the tables are
    non-decreasing in the byte (or, "raw" with lambda > 1, falling over at most 3 values), and a non-decreasing
    table applied to B, G and R alike cannot make green the strict maximum where it was not, so no map, time's
    included, has a larger strict-green ratio than its image. (phone-walk is a walk, not a camera at rest, and shows
    no people: the distance claim is not testable here.)"""
    st = _walk_stats()
    joint, img, npix = st["joint"], st["green"], st["npix"]
    lam = _walk_lambdas(st["samples"], delta, 1.0, device)
    lines = []
    for rname, fn in READINGS.items():
        g = np.zeros((N_FRAMES, len(NAMES)))
        for n in range(N_FRAMES):
            for m in range(len(NAMES)):
                tab = fn(lam[n, m])
                d = np.diff(tab)
                if (d >= 0).all():
                    g[n, m] = (joint[n] * (tab[:, None] > tab[None, :])).sum() / npix
                    assert g[n, m] <= img[n], (rname, n, NAMES[m])
                else:  # a falling table (raw, lambda > 1) rounds to at most a few values: green ties
                    assert (d <= 0).all() and np.unique(tab).size <= 3, (rname, n, NAMES[m])
                    g[n, m] = np.nan
        lines.append(f"{rname:>10}  time {np.nanmean(g[:, 6]):.2e}  accel {np.nanmean(g[:, :3]):.2e}  "
                     f"gyro {np.nanmean(g[:, 3:6]):.2e}  time > accel mean in {np.mean(g[:, 6] > g[:, :3].mean(1)):.0%}"
                     " of frames")
    with capsys.disabled():
        print(f"\nphone-walk, delta = {delta:g}: strict-green ratio of the maps (image: {img.mean():.2e})")
        print("\n".join(lines))
