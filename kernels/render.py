"""The synthetic road scene as Warp kernels: one ray-cast launch per frame (``relvis_warp.io.synthetic``).

World frame (metres): origin on the road surface below the camera's start, X right (across the road), Y down
(gravity points along +Y), Z forward (along the road). The ground is the plane Y = 0, so everything above the
ground has Y < 0. The camera is a pinhole with OpenCV axes (x right, y down, z forward); a pixel (u, v) (column,
row, pixel centres at integers) looks along ``R @ [(u - cx) / fx, (v - cy) / fy, 1]`` from the camera centre ``o``
(``R`` camera -> world). Colours are computed as floats in [0, 1] per channel in BGR order and stored as uint8.

The scene: a two-lane road (asphalt of value noise, sharp-cornered stones and repair patches; solid edge lines and
a dashed centre line), gravel shoulders and grass; white delineator posts with a black band and a retro-reflector
(amber on the right, white on the left) at a regular spacing on both sides; one vehicle of two boxes, body and
cabin (windows, rear lights, number plate, wheels); a tree line and a sky with clouds at infinity; Lambertian
shading with one sun, cast shadows of the posts and the vehicle on the ground, and distance haze. Textures are
box-filtered with the pixel's footprint on the ground (lines, patches, stones) or faded out where a pixel covers
their lattice (noise), so distant texture averages out instead of aliasing.

The pixel kernel is a *row kernel*: thread ``t`` renders pixels ``[p0, p0 + chunk)``, ``p0 = start + t * step``, of
the flat image: one pixel per thread on CUDA, a row per thread on the CPU backend (which runs a launch on one
thread; the host may launch interleaved rows from several threads). Every random-looking value is an integer hash
of a lattice cell and the seed, so a frame is a deterministic function of the scene, the camera pose and the seed.

Registration: one specialisation, ``KERNELS[()]``, holding the argument structs ``Scene`` and ``View`` and the row
kernel ``render_rows``; the ``wp.func`` helpers live inside ``_build`` with it (no other module uses them).
"""


from types import SimpleNamespace

import warp as wp

from .registry import KernelTable

__all__ = ["BIG", "BODY", "CABIN_FRONT", "CABIN_INSET", "CABIN_REAR", "FOREST", "KERNELS", "LABEL_BACKGROUND",
           "LABEL_GROUND", "LABEL_POST", "LABEL_VEHICLE", "MAX_POST_STEPS", "TREE_MAX"]

# -O3 for the CPU backend too (its default is -O2)
wp.set_module_options({"optimization_level": 3})

LABEL_BACKGROUND = 0
LABEL_GROUND = 1
LABEL_POST = 2
LABEL_VEHICLE = 3

BIG = 1.0e30
MAX_POST_STEPS = 16

# the vehicle: a body box (the lower BODY fraction of its height, full length and width) and a cabin box on it
# (from CABIN_REAR to CABIN_FRONT of its length from the rear, CABIN_INSET metres in from each side)
BODY = 0.6
CABIN_REAR = 0.22
CABIN_FRONT = 0.72
CABIN_INSET = 0.1
FOREST = 400.0  # metres: the ground ends at a tree line this far away (except where the road leaves)

TREE_MAX = 0.052  # the tree line's highest elevation (sine)


def _build() -> SimpleNamespace:
    """The renderer (one specialisation, key ``()``): the ``Scene`` and ``View`` argument structs, the ``wp.func``
    helpers and the row kernel ``render_rows``."""

    @wp.struct
    class Scene:
        """Per-scene constants (lengths in metres, colours BGR in [0, 1])."""

        width: int
        height: int
        fx: float
        fy: float
        cx: float
        cy: float
        seed: int
        # road: asphalt X range, the two solid edge lines, the dashed centre line
        road_left: float
        road_right: float
        shoulder: float
        edge_left: float
        edge_right: float
        centre: float
        line_width: float
        dash_length: float
        dash_period: float
        # posts: one row per side, post k at Z = post_z0 + k * post_dz
        post_x_left: float
        post_x_right: float
        post_z0: float
        post_dz: float
        post_n: int
        post_half_x: float
        post_half_z: float
        post_height: float
        band_low: float
        band_high: float
        refl_low: float
        refl_high: float
        refl_half: float
        # the vehicle's colour (its box is per frame, in View)
        vehicle_colour: wp.vec3
        # lighting
        sun: wp.vec3
        ambient: float
        diffuse: float
        haze: wp.vec3
        fog: float
        noise: float


    @wp.struct
    class View:
        """Per-frame values: the camera pose and the vehicle's boxes in the world (axis-aligned: it drives along Z)."""

        R: wp.mat33
        o: wp.vec3
        vmin: wp.vec3  # the vehicle's box (both parts)
        vmax: wp.vec3
        cmin: wp.vec3  # its cabin (the body is the lower part of the box, from the ground up to cmax[1])
        cmax: wp.vec3
        vbox: wp.vec4  # the vehicle's image bounding box (u0, v0, u1, v1), conservative: pixels outside skip its test
        frame: int


    @wp.func
    def hash2(a: int, b: int, s: int) -> float:
        """A uniform value in [0, 1) from two lattice coordinates and a seed (integer hash, identical on CPU and
        CUDA)."""
        x = wp.uint32(a) * wp.uint32(668265261) ^ wp.uint32(b) * wp.uint32(374761393) ^ wp.uint32(s) * wp.uint32(
            1274126177)
        x = x ^ (x >> wp.uint32(16))
        x = x * wp.uint32(2146121005)
        x = x ^ (x >> wp.uint32(15))
        x = x * wp.uint32(741161069)
        x = x ^ (x >> wp.uint32(16))
        return float(x >> wp.uint32(8)) * (1.0 / 16777216.0)


    @wp.func
    def smooth(t: float) -> float:
        return t * t * (3.0 - 2.0 * t)


    @wp.func
    def vnoise(x: float, z: float, s: int) -> float:
        """Value noise in [0, 1] on the unit lattice, smoothstep-interpolated."""
        xf = wp.floor(x)
        zf = wp.floor(z)
        ix = int(xf)
        iz = int(zf)
        ux = smooth(x - xf)
        uz = smooth(z - zf)
        a = hash2(ix, iz, s)
        b = hash2(ix + 1, iz, s)
        c = hash2(ix, iz + 1, s)
        d = hash2(ix + 1, iz + 1, s)
        return wp.lerp(wp.lerp(a, b, ux), wp.lerp(c, d, ux), uz)


    @wp.func
    def fade(fp: float, cell: float) -> float:
        """Amplitude of a texture of lattice size ``cell`` seen with a pixel footprint ``fp``: 1 when resolved, 0 when a
        pixel covers a cell or more (the texture then averages out instead of aliasing). ``cell`` is a constant at every
        call, so its reciprocal folds at compile time."""
        return wp.clamp(1.5 - fp * (1.5 / cell), 0.0, 1.0)


    @wp.func
    def band(x: float, w: float, iw: float, a: float, b: float) -> float:
        """Coverage of [a, b] by a box filter of width w (iw = 1 / w) centred on x."""
        lo = wp.max(x - 0.5 * w, a)
        hi = wp.min(x + 0.5 * w, b)
        return wp.clamp((hi - lo) * iw, 0.0, 1.0)


    @wp.func
    def dash_integral(x: float, period: float, iperiod: float, on: float) -> float:
        n = wp.floor(x * iperiod)
        return n * on + wp.min(x - n * period, on)


    @wp.func
    def dashes(x: float, w: float, iw: float, period: float, iperiod: float, on: float) -> float:
        """Coverage of a periodic dash pattern (on for [0, on) of every period) by a box filter of width w at x."""
        return (dash_integral(x + 0.5 * w, period, iperiod, on) - dash_integral(x - 0.5 * w, period, iperiod, on)) * iw


    @wp.func
    def box_hit(o: wp.vec3, inv: wp.vec3, bmin: wp.vec3, bmax: wp.vec3, tmin: float, tmax: float) -> wp.vec3:
        """Slab test: (t_enter, t_exit, axis of entry or -1) of the ray o + t d (inv = 1 / d) with the box, clipped to
        [tmin, tmax]; t_enter > t_exit when it misses (checked after each axis, X first)."""
        miss = wp.vec3(1.0, 0.0, -1.0)
        ta = (bmin[0] - o[0]) * inv[0]
        tb = (bmax[0] - o[0]) * inv[0]
        lo = wp.min(ta, tb)
        t0 = tmin
        axis = wp.float32(-1.0)
        if lo > t0:
            t0 = lo
            axis = 0.0
        t1 = wp.min(tmax, wp.max(ta, tb))
        if t0 > t1:
            return miss
        ta = (bmin[1] - o[1]) * inv[1]
        tb = (bmax[1] - o[1]) * inv[1]
        lo = wp.min(ta, tb)
        if lo > t0:
            t0 = lo
            axis = 1.0
        t1 = wp.min(t1, wp.max(ta, tb))
        if t0 > t1:
            return miss
        ta = (bmin[2] - o[2]) * inv[2]
        tb = (bmax[2] - o[2]) * inv[2]
        lo = wp.min(ta, tb)
        if lo > t0:
            t0 = lo
            axis = 2.0
        t1 = wp.min(t1, wp.max(ta, tb))
        return wp.vec3(t0, t1, axis)


    @wp.func
    def post_row_hit(o: wp.vec3, d: wp.vec3, inv: wp.vec3, xp: float, sc: Scene, tmax: float) -> wp.vec3:
        """The nearest post of the row at X = xp hit before tmax: (t, post index, axis of entry), t = BIG if none.

        Posts are disjoint along Z and the ray's Z is monotonic, so the posts are tried in the ray's Z order from the
        row's entry to its exit, and the first one hit is the nearest."""
        zl = sc.post_z0 - sc.post_half_z
        zh = sc.post_z0 + float(sc.post_n - 1) * sc.post_dz + sc.post_half_z
        row = box_hit(o, inv, wp.vec3(xp - sc.post_half_x, -sc.post_height, zl),
                      wp.vec3(xp + sc.post_half_x, 0.0, zh), 1.0e-4, tmax)
        res = wp.vec3(BIG, -1.0, -1.0)
        if row[0] <= row[1]:
            za = o[2] + row[0] * d[2]
            zb = o[2] + row[1] * d[2]
            k0 = int(wp.ceil((wp.min(za, zb) - sc.post_half_z - sc.post_z0) / sc.post_dz))
            k1 = int(wp.floor((wp.max(za, zb) + sc.post_half_z - sc.post_z0) / sc.post_dz))
            k0 = wp.max(k0, 0)
            k1 = wp.min(k1, sc.post_n - 1)
            steps = wp.min(k1 - k0 + 1, MAX_POST_STEPS)
            for i in range(steps):
                k = k0 + i
                if d[2] < 0.0:
                    k = k1 - i
                zk = sc.post_z0 + float(k) * sc.post_dz
                h = box_hit(o, inv, wp.vec3(xp - sc.post_half_x, -sc.post_height, zk - sc.post_half_z),
                            wp.vec3(xp + sc.post_half_x, 0.0, zk + sc.post_half_z), row[0], row[1])
                if h[0] <= h[1]:
                    res = wp.vec3(h[0], float(k), h[2])
                    break
        return res


    @wp.func
    def safe_inv(d: wp.vec3) -> wp.vec3:
        e = 1.0e-12
        return wp.vec3(1.0 / wp.where(wp.abs(d[0]) > e, d[0], e), 1.0 / wp.where(wp.abs(d[1]) > e, d[1], e),
                       1.0 / wp.where(wp.abs(d[2]) > e, d[2], e))


    @wp.func
    def grey(v: float) -> wp.vec3:
        return wp.vec3(v, v, v)


    @wp.func
    def specks(x: float, z: float, fpx: float, fpz: float, ifx: float, ifz: float, fp: float, cell: float, size: float,
               prob: float, s: int) -> float:
        """Signed contrast in [-1, 1] of sparse square specks (one per ``cell`` with probability ``prob``, side
        ``size``, random position and sign): a sharp-cornered texture for corner detectors, box-filtered, faded out
        where a pixel covers a cell. ``cell`` is a constant at every call."""
        f = fade(fp, cell)
        res = wp.float32(0.0)
        if f > 0.0:
            cx = wp.floor(x * (1.0 / cell))
            cz = wp.floor(z * (1.0 / cell))
            ix = int(cx)
            iz = int(cz)
            h = hash2(ix, iz, s)
            if h < prob:
                x0 = cx * cell + (cell - size) * hash2(ix, iz, s + 1)
                z0 = cz * cell + (cell - size) * hash2(ix, iz, s + 2)
                res = f * band(x, fpx, ifx, x0, x0 + size) * band(z, fpz, ifz, z0, z0 + size)
                if h < 0.5 * prob:
                    res = -res
        return res


    @wp.func
    def asphalt_colour(x: float, z: float, fpx: float, fpz: float, ifx: float, ifz: float, fp: float,
                       sc: Scene) -> wp.vec3:
        """Asphalt (grain, stones, blotches, repair patches in 3.5 m x 7 m cells) with the lane markings."""
        s = sc.seed
        a = wp.float32(0.30)
        a += 0.14 * specks(x, z, fpx, fpz, ifx, ifz, fp, 0.1, 0.035, 0.55, s + 12)
        f1 = fade(fp, 0.09)
        if f1 > 0.0:
            a += 0.10 * f1 * (vnoise(x * 11.0, z * 11.0, s) - 0.5)
        f2 = fade(fp, 0.75)
        if f2 > 0.0:
            a += 0.06 * f2 * (vnoise(x * 1.3, z * 1.3, s + 1) - 0.5)
        cx = wp.floor(x * (1.0 / 3.5))
        cz = wp.floor(z * (1.0 / 7.0))
        icx = int(cx)
        icz = int(cz)
        r = hash2(icx, icz, s + 2)
        if r < 0.35:
            x0 = cx * 3.5 + 0.3 + 1.6 * hash2(icx, icz, s + 3)
            z0 = cz * 7.0 + 0.5 + 3.0 * hash2(icx, icz, s + 4)
            w = 0.5 + 1.2 * hash2(icx, icz, s + 5)
            ln = 0.8 + 2.5 * hash2(icx, icz, s + 6)
            cov = band(x, fpx, ifx, x0, x0 + w) * band(z, fpz, ifz, z0, z0 + ln)
            a = wp.lerp(a, a - 0.09 + 0.18 * r, cov)
        col = wp.vec3(a * 1.02, a, a * 0.98)
        # lane markings: solid edges, dashed centre
        hw = 0.5 * sc.line_width
        paint = band(x, fpx, ifx, sc.edge_left - hw, sc.edge_left + hw) \
            + band(x, fpx, ifx, sc.edge_right - hw, sc.edge_right + hw)
        cl = band(x, fpx, ifx, sc.centre - hw, sc.centre + hw)
        if cl > 0.0:
            paint += cl * dashes(z, fpz, ifz, sc.dash_period, 1.0 / sc.dash_period, sc.dash_length)
        if paint > 0.0:
            white = wp.float32(0.80)
            f3 = fade(fp, 0.045)
            if f3 > 0.0:
                white += 0.08 * f3 * (vnoise(x * 23.0, z * 23.0, s + 7) - 0.5)
            col = wp.lerp(col, grey(white), wp.min(paint, 1.0))
        return col


    @wp.func
    def ground_colour(x: float, z: float, fpx: float, fpz: float, sc: Scene) -> wp.vec3:
        """Albedo of the ground at (X, Z) seen with footprints fpx, fpz (metres per pixel along X and Z, > 0)."""
        fp = wp.max(fpx, fpz)
        ifx = 1.0 / fpx
        ifz = 1.0 / fpz
        s = sc.seed
        on_road = band(x, fpx, ifx, sc.road_left, sc.road_right)
        on_gravel = band(x, fpx, ifx, sc.road_left - sc.shoulder, sc.road_right + sc.shoulder) - on_road
        on_grass = 1.0 - on_road - on_gravel
        col = wp.vec3(0.0)
        if on_road > 0.0:
            col = asphalt_colour(x, z, fpx, fpz, ifx, ifz, fp, sc) * on_road
        if on_gravel > 0.0:
            g = wp.float32(0.42)
            f0 = fade(fp, 0.11)
            if f0 > 0.0:
                g += 0.10 * f0 * (vnoise(x * 9.0, z * 9.0, s + 8) - 0.5)
            col += wp.vec3(g * 0.82, g * 0.92, g) * on_gravel
        if on_grass > 0.0:
            gv = 1.0 + 0.45 * (vnoise(x * 0.4, z * 0.4, s + 10) - 0.5)
            f1 = fade(fp, 0.33)
            if f1 > 0.0:
                gv += 0.35 * f1 * (vnoise(x * 3.0, z * 3.0, s + 9) - 0.5)
            f2 = fade(fp, 0.07)
            if f2 > 0.0:
                gv += 0.30 * f2 * (vnoise(x * 14.0, z * 14.0, s + 11) - 0.5)
            gv += 0.45 * specks(x, z, fpx, fpz, ifx, ifz, fp, 0.35, 0.12, 0.5, s + 13)
            col += wp.vec3(0.13 * gv, 0.36 * gv, 0.25 * gv) * on_grass
        return col


    @wp.func
    def post_colour(p: wp.vec3, xp: float, axis: int, right: int, sc: Scene) -> wp.vec4:
        """Albedo (xyz) and emissive flag (w) of a post surface point: white body, black band, and on the faces along
        the road (towards -Z and +Z) a retro-reflector in the band."""
        hgt = -p[1]
        col = wp.vec4(0.90, 0.91, 0.92, 0.0)
        if hgt > sc.band_low and hgt < sc.band_high:
            col = wp.vec4(0.05, 0.05, 0.05, 0.0)
            if axis == 2 and hgt > sc.refl_low and hgt < sc.refl_high and wp.abs(p[0] - xp) < sc.refl_half:
                if right != 0:
                    col = wp.vec4(0.10, 0.55, 1.0, 1.0)  # amber (BGR)
                else:
                    col = wp.vec4(0.95, 0.97, 1.0, 1.0)
        return col


    @wp.func
    def rect(a: float, b: float, a0: float, a1: float, b0: float, b1: float) -> bool:
        return a > a0 and a < a1 and b > b0 and b < b1


    @wp.func
    def body_top(vw: View) -> float:
        """Y of the body's top (where the cabin stands)."""
        return vw.cmax[1]


    @wp.func
    def vehicle_hit(o: wp.vec3, inv: wp.vec3, vw: View, tmax: float) -> wp.vec3:
        """(t, part, axis of entry) of the nearest hit of body (part 0) or cabin (part 1) before tmax; t = BIG if
        none."""
        res = wp.vec3(BIG, -1.0, -1.0)
        b = box_hit(o, inv, wp.vec3(vw.vmin[0], body_top(vw), vw.vmin[2]), vw.vmax, 1.0e-4, tmax)
        if b[0] <= b[1]:
            res = wp.vec3(b[0], 0.0, b[2])
        c = box_hit(o, inv, vw.cmin, vw.cmax, 1.0e-4, wp.min(tmax, res[0]))
        if c[0] <= c[1]:
            res = wp.vec3(c[0], 1.0, c[2])
        return res


    @wp.func
    def in_shadow(p: wp.vec3, sc: Scene, vw: View) -> float:
        """1 where the ground point p sees the sun, else 0 (a post or the vehicle is in the way)."""
        d = sc.sun
        inv = safe_inv(d)
        v = vehicle_hit(p, inv, vw, BIG)
        if v[0] < BIG:
            return 0.0
        if post_row_hit(p, d, inv, sc.post_x_left, sc, BIG)[0] < BIG:
            return 0.0
        if post_row_hit(p, d, inv, sc.post_x_right, sc, BIG)[0] < BIG:
            return 0.0
        return 1.0


    @wp.func
    def vehicle_colour(p: wp.vec3, part: int, axis: int, sc: Scene, vw: View) -> wp.vec4:
        """Albedo and emissive flag of the vehicle at p: body colour, windows, rear lights, plate, bumper, wheels."""
        body = sc.vehicle_colour
        col = wp.vec4(body[0], body[1], body[2], 0.0)
        y = -p[1]  # height above ground (the vehicle stands on the ground)
        w = vw.vmax[0] - vw.vmin[0]
        ln = vw.vmax[2] - vw.vmin[2]
        hb = -body_top(vw)
        lx = p[0] - vw.vmin[0]
        lz = p[2] - vw.vmin[2]
        glass = wp.vec4(0.24, 0.17, 0.12, 0.0)
        if part == 1:
            # cabin: windows all round below the roof, pillars at the corners
            if axis != 1:
                top = -vw.cmin[1]
                if y < top - 0.07 and y > hb + 0.04:
                    if axis == 2 and lx > CABIN_INSET + 0.12 and lx < w - CABIN_INSET - 0.12:
                        col = glass
                    if axis == 0:
                        a = lz - (vw.cmin[2] - vw.vmin[2])
                        b = vw.cmax[2] - vw.vmin[2] - lz
                        if a > 0.15 and b > 0.15 and wp.abs(a - 0.5 * (a + b)) > 0.05:
                            col = glass
        elif axis == 2:
            # the body's rear (or front) face
            if rect(lx, y, 0.08, 0.42, 0.72 * hb, 0.90 * hb) or rect(lx, y, w - 0.42, w - 0.08, 0.72 * hb, 0.90 * hb):
                col = wp.vec4(0.05, 0.05, 0.85, 1.0)
            elif rect(lx, y, 0.5 * w - 0.26, 0.5 * w + 0.26, 0.40 * hb, 0.55 * hb):
                col = wp.vec4(0.92, 0.92, 0.92, 0.0)
                u = (lx - (0.5 * w - 0.22)) / 0.44
                if u > 0.0 and u < 1.0 and y > 0.43 * hb and y < 0.52 * hb and wp.floor(u * 13.0) % 2.0 == 0.0:
                    col = wp.vec4(0.08, 0.08, 0.08, 0.0)
            elif y < 0.25 * hb:
                col = wp.vec4(0.08, 0.08, 0.08, 0.0)
        elif axis == 0:
            # the body's sides: wheels, a door line
            if wp.abs(lz - 0.47 * ln) < 0.02 and y > 0.3 * hb:
                col = wp.vec4(body[0] * 0.5, body[1] * 0.5, body[2] * 0.5, 0.0)
            wr = wp.min(0.33, 0.45 * hb)
            for j in range(2):
                wz = wp.float32(0.85)
                if j == 1:
                    wz = ln - 0.85
                r2 = (lz - wz) * (lz - wz) + (y - wr) * (y - wr)
                if r2 < wr * wr:
                    col = wp.vec4(0.06, 0.06, 0.06, 0.0)
                    if r2 < 0.25 * wr * wr:
                        col = wp.vec4(0.55, 0.56, 0.58, 0.0)
        return col


    @wp.func
    def tree_height(az: float, sc: Scene) -> float:
        """Sine of the tree line's elevation at azimuth az (rad from +Z towards +X), with a gap where the road
        leaves."""
        gap = smooth(wp.clamp((wp.abs(az) - 0.015) / 0.05, 0.0, 1.0))
        return gap * (0.012 + 0.030 * vnoise(az * 45.0, 0.5, sc.seed + 20)
                      + 0.010 * vnoise(az * 260.0, 0.5, sc.seed + 21))


    @wp.func
    def tree_colour(az: float, e: float, sc: Scene) -> wp.vec3:
        t = 0.75 + 0.5 * vnoise(az * 700.0, e * 300.0, sc.seed + 22)
        return wp.lerp(wp.vec3(0.10 * t, 0.20 * t, 0.12 * t), sc.haze, 0.35)


    @wp.func
    def sky_colour(dn: wp.vec3, sc: Scene) -> wp.vec3:
        """Sky, clouds and a distant tree line, all at infinity (only the camera's rotation moves them)."""
        e = -dn[1]  # sine of the elevation
        if e < TREE_MAX:
            az = wp.atan2(dn[0], dn[2])
            if e < 0.0 or e < tree_height(az, sc):
                return tree_colour(az, e, sc)
        s = smooth(wp.clamp(e / 0.6, 0.0, 1.0))
        col = wp.lerp(sc.haze, wp.vec3(0.86, 0.58, 0.38), s)
        if e > 0.01:
            # clouds on a plane 1 km up
            q = 1000.0 / (400.0 * e)
            cx = dn[0] * q
            cz = dn[2] * q
            c = 0.65 * vnoise(cx, cz, sc.seed + 23) + 0.35 * vnoise(cx * 3.1, cz * 3.1, sc.seed + 24)
            cover = smooth(wp.clamp((c - 0.50) / 0.2, 0.0, 1.0)) * wp.clamp(e * 8.0, 0.0, 1.0)
            col = wp.lerp(col, wp.vec3(0.93, 0.93, 0.94), cover)
        return col


    @wp.func
    def lambert(albedo: wp.vec4, n: wp.vec3, shadow: float, sc: Scene) -> wp.vec3:
        a = wp.vec3(albedo[0], albedo[1], albedo[2])
        if albedo[3] > 0.0:
            return a  # retro-reflectors and lights: emissive
        return a * (sc.ambient + sc.diffuse * shadow * wp.max(wp.dot(n, sc.sun), 0.0))


    @wp.func
    def store(c: float) -> wp.uint8:
        return wp.uint8(wp.clamp(c * 255.0 + 0.5, 0.0, 255.0))


    @wp.kernel(enable_backward=False)
    def render_rows(sc: Scene, vw: View, out: wp.array(dtype=wp.uint8), labels: wp.array(dtype=wp.uint8),
                    write_labels: int, start: int, step: int, n: int, chunk: int):
        """Pixels [p0, p0 + chunk) (below n), p0 = start + t * step, of the flat (H * W) image: BGR bytes into out,
        labels where asked. CUDA: one pixel per thread (start 0, step = chunk = 1). CPU: a row per thread
        (chunk = W); with start = j W and step = T W, launch j of T renders rows j, j + T, ..., so T launches from T
        host threads share a frame evenly (sky rows are cheaper than ground rows).

        The per-pixel body is written out here rather than in a function: a function taking the scene by value would
        be called (and the structs copied) per pixel where the CPU compiler does not inline it."""
        t = wp.tid()
        p0 = start + t * step
        ifx = 1.0 / sc.fx
        ify = 1.0 / sc.fy
        ifmin = 1.0 / wp.min(sc.fx, sc.fy)
        for pix in range(p0, wp.min(p0 + chunk, n)):
            row = pix / sc.width
            u = float(pix - row * sc.width)
            v = float(row)
            dc = wp.vec3((u - sc.cx) * ifx, (v - sc.cy) * ify, 1.0)
            d = vw.R * dc
            o = vw.o
            inv = safe_inv(d)
            dlen = wp.length(d)
            dn = d * (1.0 / dlen)
            tbest = float(BIG)
            what = int(LABEL_BACKGROUND)
            axis = wp.int32(-1)
            right = wp.int32(0)
            if d[1] > 0.0:
                tbest = -o[1] * inv[1]
                what = LABEL_GROUND
            part = wp.int32(0)
            if u >= vw.vbox[0] and u <= vw.vbox[2] and v >= vw.vbox[1] and v <= vw.vbox[3]:
                vh = vehicle_hit(o, inv, vw, tbest)
                if vh[0] < tbest:
                    tbest = vh[0]
                    what = LABEL_VEHICLE
                    part = int(vh[1])
                    axis = int(vh[2])
            ph = post_row_hit(o, d, inv, sc.post_x_left, sc, tbest)
            if ph[0] < tbest:
                tbest = ph[0]
                what = LABEL_POST
                axis = int(ph[2])
            ph = post_row_hit(o, d, inv, sc.post_x_right, sc, tbest)
            if ph[0] < tbest:
                tbest = ph[0]
                what = LABEL_POST
                axis = int(ph[2])
                right = 1
            if what == LABEL_GROUND and tbest * dlen > FOREST:
                # the ground ends at a forest FOREST metres away, except in the gap where the road leaves
                az = wp.atan2(dn[0], dn[2])
                if tree_height(az, sc) > 0.004:
                    what = LABEL_BACKGROUND
            col = wp.vec3(0.0)
            if what == LABEL_BACKGROUND:
                col = sky_colour(dn, sc)
            else:
                p = o + d * tbest
                dist = tbest * dlen
                if what == LABEL_GROUND:
                    # a pixel's footprint on the ground: dist / f across the ray, stretched by 1 / sin(grazing) along it
                    # (|hx| / sin + |hz|, |hz| / sin + |hx| along X and Z: h the ray's unit horizontal direction)
                    fp = dist * ifmin
                    isg = 1.0 / wp.max(dn[1], 0.01)
                    ihl = 1.0 / wp.sqrt(wp.max(dn[0] * dn[0] + dn[2] * dn[2], 1.0e-12))
                    hx = wp.abs(dn[0]) * ihl
                    hz = wp.abs(dn[2]) * ihl
                    fpx = wp.max(fp * (hx * isg + hz), 1.0e-5)
                    fpz = wp.max(fp * (hz * isg + hx), 1.0e-5)
                    gc = ground_colour(p[0], p[2], fpx, fpz, sc)
                    sh = wp.float32(1.0)
                    if dist < 150.0:
                        sh = in_shadow(wp.vec3(p[0], -1.0e-3, p[2]), sc, vw)
                    col = lambert(wp.vec4(gc[0], gc[1], gc[2], 0.0), wp.vec3(0.0, -1.0, 0.0), sh, sc)
                else:
                    nrm = wp.vec3(0.0)
                    if axis >= 0:
                        nrm[axis] = -wp.sign(d[axis])
                    else:
                        nrm = -dn
                    alb = wp.vec4(0.0)
                    if what == LABEL_POST:
                        xp = sc.post_x_left
                        if right != 0:
                            xp = sc.post_x_right
                        alb = post_colour(p, xp, axis, right, sc)
                    else:
                        alb = vehicle_colour(p, part, axis, sc, vw)
                    col = lambert(alb, nrm, 1.0, sc)
                f = wp.exp(-dist * sc.fog)
                col = col * f + sc.haze * (1.0 - f)
            if sc.noise > 0.0:
                # sensor noise: uniform with standard deviation sc.noise (in 8-bit levels), per pixel, channel and frame
                for ch in range(3):
                    col[ch] = col[ch] + sc.noise * 3.4641016 / 255.0 * (
                        hash2(pix * 3 + ch, vw.frame, sc.seed + 99) - 0.5)
            b = pix * 3
            out[b] = store(col[0])
            out[b + 1] = store(col[1])
            out[b + 2] = store(col[2])
            if write_labels != 0:
                labels[pix] = wp.uint8(what)

    return SimpleNamespace(Scene=Scene, View=View, render_rows=render_rows)


KERNELS = KernelTable(_build, keys=[()])
"""The renderer's table: ``KERNELS[()]`` has ``Scene``, ``View`` and ``render_rows``."""
