"""Triangle meshes of the city, built once per world as flat float32 vertex arrays.

Static vertex layout (14 float32): position xyz (world metres), normal xyz, uv (texture repeats), texture layer,
tint rgb, signal id (−1 for ordinary surfaces), lamp colour (0 red, 1 yellow, 2 green). Signal lamps are static
geometry; the shader lights the one whose colour equals the signal's state that frame.

The pedestrian mesh (10 float32: position in a local frame with +y forward, normal, part id, pivot height,
swing sign, colour slot) is animated in the vertex shader per instance.
"""

from __future__ import annotations

import math

import numpy as np

from citywalker.sim.textures import FACADES, LAYER
from citywalker.sim.world import CURB_M, Building, Prop, World

STATIC_FLOATS = 14
PED_FLOATS = 10
BAY_M, FLOOR_M, SHOP_M = 3.0, 3.2, 4.0


class MeshBuilder:
    """Accumulates triangles in the static vertex layout, each marked one- or two-sided.

    Triangles are counter-clockwise seen from the side they face. Closed solids seen only from outside (the
    ground, sidewalks, buildings) are added with `two_sided = False`: the renderer culls their faces turned away
    from the camera, which are always hidden. Surfaces that may be seen from behind or from below (props with
    open ends, signal lamps, thin boards) are added while `two_sided` is True (the default) and drawn without
    culling.
    """

    def __init__(self) -> None:
        self.chunks: list[np.ndarray] = []
        self.sides: list[bool] = []  # two-sided, per chunk
        self.two_sided = True

    def array(self) -> np.ndarray:
        if not self.chunks:
            return np.zeros((0, STATIC_FLOATS), np.float32)
        return np.concatenate(self.chunks).astype(np.float32)

    def two_sided_mask(self) -> np.ndarray:
        """(T,) bool per triangle of `array()`: True where the triangle is two-sided."""
        if not self.chunks:
            return np.zeros(0, bool)
        return np.concatenate([np.full(len(c) // 3, s) for c, s in zip(self.chunks, self.sides, strict=True)])

    def tris(
        self,
        pos: np.ndarray,
        nrm: np.ndarray,
        uv: np.ndarray,
        layer: str,
        tint=(1.0, 1.0, 1.0),
        signal: int = -1,
        lamp: int = 0,
    ) -> None:
        n = len(pos)
        v = np.empty((n, STATIC_FLOATS), np.float64)
        v[:, 0:3], v[:, 3:6], v[:, 6:8] = pos, nrm, uv
        v[:, 8] = LAYER[layer]
        v[:, 9:12] = np.broadcast_to(np.asarray(tint, dtype=np.float64).reshape(-1, 3), (n, 3))
        v[:, 12], v[:, 13] = signal, lamp
        self.chunks.append(v)
        self.sides.append(self.two_sided)

    def quad(self, p0, p1, p2, p3, uv=((0, 0), (1, 0), (1, 1), (0, 1)), layer="plain", tint=(1, 1, 1), **kw) -> None:
        """A planar quad p0→p1→p2→p3 counter-clockwise seen from the side its normal points to."""
        p = np.asarray([p0, p1, p2, p3], dtype=np.float64)
        n = np.cross(p[1] - p[0], p[2] - p[0])
        n /= max(np.linalg.norm(n), 1e-12)
        idx = [0, 1, 2, 0, 2, 3]
        self.tris(p[idx], np.tile(n, (6, 1)), np.asarray(uv, dtype=np.float64)[idx], layer, tint, **kw)

    def wall(self, a, b, z0, z1, layer, tint, u_scale: float, v_scale: float, v_off: float = 0.0, **kw) -> None:
        """A vertical quad from ground point a to b (outward normal on the right of a→b seen from above)."""
        (ax, ay), (bx, by) = a, b
        length = math.hypot(bx - ax, by - ay)
        u1 = length / u_scale
        v0, v1 = v_off, v_off + (z1 - z0) / v_scale
        self.quad(
            (ax, ay, z0),
            (bx, by, z0),
            (bx, by, z1),
            (ax, ay, z1),
            ((0, v0), (u1, v0), (u1, v1), (0, v1)),
            layer,
            tint,
            **kw,
        )

    def box(
        self, cx, cy, yaw, hl, hw, z0, z1, layer="plain", tint=(1, 1, 1), uv_m: float = 1.0, top=True, **kw
    ) -> None:
        """A box whose length (±hl) runs along heading `yaw` (radians from north, clockwise), width ±hw."""
        f = np.array([math.sin(yaw), math.cos(yaw)])
        r = np.array([math.cos(yaw), -math.sin(yaw)])
        c = np.array([cx, cy])
        corners = [c - hl * f - hw * r, c - hl * f + hw * r, c + hl * f + hw * r, c + hl * f - hw * r]
        ring = _ccw2(corners)
        for i in range(4):
            a, b = ring[i], ring[(i + 1) % 4]
            self.wall(a, b, z0, z1, layer, tint, uv_m, uv_m, **kw)
        if top:
            p = [(x, y, z1) for x, y in ring]
            self.quad(*p, uv=[(x / uv_m, y / uv_m) for x, y in ring], layer=layer, tint=tint, **kw)

    def cylinder(self, x, y, z0, z1, r0, r1=None, n=8, layer="plain", tint=(1, 1, 1), top=True) -> None:
        """A (possibly tapered) cylinder; r1 = 0 makes a cone."""
        r1 = r0 if r1 is None else r1
        ang = np.linspace(0, 2 * math.pi, n + 1)
        slope = (r0 - r1) / max(z1 - z0, 1e-6)
        for k in range(n):
            a0, a1 = ang[k], ang[k + 1]
            c0, s0, c1, s1 = math.cos(a0), math.sin(a0), math.cos(a1), math.sin(a1)
            p = np.array(
                [
                    [x + r0 * c0, y + r0 * s0, z0],
                    [x + r0 * c1, y + r0 * s1, z0],
                    [x + r1 * c1, y + r1 * s1, z1],
                    [x + r1 * c0, y + r1 * s0, z1],
                ]
            )
            nr = np.array([[c0, s0, slope], [c1, s1, slope], [c1, s1, slope], [c0, s0, slope]])
            nr /= np.linalg.norm(nr, axis=1, keepdims=True)
            uv = np.array([[k / n, 0], [(k + 1) / n, 0], [(k + 1) / n, 1], [k / n, 1]]) * [2.0, (z1 - z0)]
            idx = [0, 1, 2, 0, 2, 3]
            self.tris(p[idx], nr[idx], uv[idx], layer, tint)
            if top and r1 > 0:
                tp = np.array([[x, y, z1], p[3], p[2]])
                self.tris(tp, np.tile([0, 0, 1.0], (3, 1)), np.zeros((3, 2)), layer, tint)

    def blob(self, x, y, z, rx, rz, layer="leaves", tint=(1, 1, 1), n_lat=5, n_lon=8, jitter=None) -> None:
        """A low-poly ellipsoid (tree crowns): lat/long grid, optionally with radial jitter (n_lat+1, n_lon)."""
        th = np.linspace(0, math.pi, n_lat + 1)
        ph = np.linspace(0, 2 * math.pi, n_lon + 1)
        rad = np.ones((n_lat + 1, n_lon + 1)) if jitter is None else np.concatenate([jitter, jitter[:, :1]], axis=1)
        rad[0, :], rad[-1, :] = rad[0, 0], rad[-1, 0]
        dirs = np.stack(
            [
                np.sin(th)[:, None] * np.cos(ph)[None],
                np.sin(th)[:, None] * np.sin(ph)[None],
                np.cos(th)[:, None] * np.ones_like(ph)[None],
            ],
            axis=-1,
        )
        pts = dirs * rad[..., None] * np.array([rx, rx, rz]) + np.array([x, y, z])
        pos, nrm, uv = [], [], []
        for i in range(n_lat):
            for k in range(n_lon):
                q = [(i, k), (i + 1, k), (i + 1, k + 1), (i, k + 1)]
                for a, b, c in ((0, 1, 2), (0, 2, 3)):
                    for m in (a, b, c):
                        pos.append(pts[q[m]])
                        nrm.append(dirs[q[m]])
                        uv.append((q[m][1] / n_lon * 3, q[m][0] / n_lat * 2))
        self.tris(np.array(pos), np.array(nrm), np.array(uv), layer, tint)


def _ccw2(pts) -> list[tuple[float, float]]:
    pts = [tuple(map(float, p)) for p in pts]
    area = sum(pts[i][0] * pts[(i + 1) % 4][1] - pts[(i + 1) % 4][0] * pts[i][1] for i in range(4))
    return pts if area > 0 else pts[::-1]


# ---------------------------------------------------------------------------------------------- city


def building_mesh(mb: MeshBuilder, b: Building, base_z: float = CURB_M) -> None:
    """Walls with a storefront ground floor and tiled upper floors, and a flat roof with a parapet."""
    r = b.rect
    facade = FACADES[b.facade % len(FACADES)]
    ring = [(r.x0, r.y0), (r.x1, r.y0), (r.x1, r.y1), (r.x0, r.y1)]
    top = base_z + b.height
    shop = b.facade != 2 and b.height > 9
    for i in range(4):
        a, c = ring[i], ring[(i + 1) % 4]
        if shop:
            mb.wall(a, c, base_z, base_z + SHOP_M, "storefront", b.tint, 6.0, SHOP_M)
            mb.wall(a, c, base_z + SHOP_M, top, facade, b.tint, BAY_M, FLOOR_M)
        else:
            mb.wall(a, c, base_z, top, facade, b.tint, BAY_M, FLOOR_M)
    mb.quad(*[(x, y, top) for x, y in ring], uv=[(x / 8, y / 8) for x, y in ring], layer="roof", tint=b.tint)
    mb.box(
        *r.center,
        0.0,
        (r.y1 - r.y0) / 2,
        (r.x1 - r.x0) / 2,
        top,
        top + 0.6,
        "concrete",
        (0.8, 0.8, 0.8),
        uv_m=4.0,
        top=False,
    )


def prop_mesh(mb: MeshBuilder, p: Prop, z: float, rng: np.random.Generator) -> None:
    if p.kind == "tree":
        mb.cylinder(p.x, p.y, z, z + p.height * 0.55, 0.18, 0.12, n=5, layer="bark", top=False)
        crown = p.height * 0.28
        jit = rng.uniform(0.8, 1.15, size=(5, 6))
        tint = tuple(rng.uniform(0.8, 1.1, 3))
        mb.blob(p.x, p.y, z + p.height * 0.62, crown, crown * 1.1, "leaves", tint, n_lat=4, n_lon=6, jitter=jit)
    elif p.kind == "bench":
        mb.box(p.x, p.y, p.yaw, p.half_len, p.half_wid, z + 0.38, z + 0.45, "bark", (1.2, 1.0, 0.8))
        for s in (-1, 1):
            ox, oy = s * (p.half_len - 0.1) * math.sin(p.yaw), s * (p.half_len - 0.1) * math.cos(p.yaw)
            mb.box(p.x + ox, p.y + oy, p.yaw, 0.05, p.half_wid, z, z + 0.38, "plain", (0.2, 0.2, 0.2))
    elif p.kind in ("bollard", "pole"):
        mb.cylinder(p.x, p.y, z, z + p.height, p.radius, n=6, layer="plain", tint=(0.25, 0.26, 0.27))
    elif p.kind == "bin":
        mb.cylinder(p.x, p.y, z, z + p.height, p.radius, p.radius * 0.9, n=8, layer="plain", tint=(0.15, 0.3, 0.2))
    elif p.kind == "lamp":
        mb.cylinder(p.x, p.y, z, z + p.height, p.radius, 0.07, n=6, layer="plain", tint=(0.2, 0.2, 0.22))
        mb.box(p.x, p.y, 0.0, 0.3, 0.2, z + p.height, z + p.height + 0.15, "plain", (0.85, 0.85, 0.7))
    elif p.kind == "cone":
        mb.cylinder(p.x, p.y, z, z + p.height, p.radius, 0.02, n=8, layer="barrier", tint=(1.0, 0.8, 0.7))
    elif p.kind == "zone":
        # barrier panels around the closed area, on legs, with a striped board
        f = (math.sin(p.yaw), math.cos(p.yaw))
        r = (math.cos(p.yaw), -math.sin(p.yaw))
        for sl, sw, hl, hw, yaw in (
            (1, 0, 0.05, p.half_wid, p.yaw),
            (-1, 0, 0.05, p.half_wid, p.yaw),
            (0, 1, p.half_len, 0.05, p.yaw),
            (0, -1, p.half_len, 0.05, p.yaw),
        ):
            cx = p.x + sl * p.half_len * f[0] + sw * p.half_wid * r[0]
            cy = p.y + sl * p.half_len * f[1] + sw * p.half_wid * r[1]
            mb.box(cx, cy, yaw, hl, hw, z + 0.55, z + 1.0, "barrier", uv_m=0.8)
            mb.box(cx, cy, yaw, hl * 0.9 + 0.02, hw * 0.9 + 0.02, z, z + 0.55, "plain", (0.9, 0.9, 0.9), top=False)
        mb.quad(*[(x, y, z + 0.01) for x, y in p.footprint()], layer="asphalt", tint=(0.9, 0.8, 0.7))
    elif p.kind == "car":
        col = p.tint
        mb.box(p.x, p.y, p.yaw, p.half_len, p.half_wid, 0.3, 0.95, "plain", col)
        mb.box(
            p.x, p.y, p.yaw, p.half_len * 0.55, p.half_wid * 0.92, 0.95, p.height, "glass", (0.5, 0.5, 0.55), uv_m=3.0
        )
        mb.box(p.x, p.y, p.yaw, p.half_len - 0.4, p.half_wid - 0.1, 0.0, 0.3, "plain", (0.05, 0.05, 0.05), top=False)


def city_mesh(world: World) -> np.ndarray:
    """Every static surface of `world` in the static vertex layout (N, STATIC_FLOATS) float32."""
    return city_geometry(world).array()


def city_geometry(world: World) -> MeshBuilder:
    """Every static surface of `world`: `.array()` the vertices, `.two_sided_mask()` which triangles are two-sided
    (see `MeshBuilder`)."""
    mb = MeshBuilder()
    mb.two_sided = False  # the ground, sidewalks, curbs, lawns and buildings: closed, seen from outside
    rng = np.random.default_rng(np.random.SeedSequence([world.seed, 0x3E5]))
    b = world.bounds
    # ground in 40 m tiles (so the renderer can cull them), with a far apron beyond the city
    pad, tile = 600.0, 40.0
    xs = np.arange(b.x0 - 40.0, b.x1 + 40.0 + tile, tile)
    ys = np.arange(b.y0 - 40.0, b.y1 + 40.0 + tile, tile)
    for x0, x1 in zip(xs[:-1], xs[1:], strict=True):
        for y0, y1 in zip(ys[:-1], ys[1:], strict=True):
            g = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
            mb.quad(*[(x, y, 0.0) for x, y in g], uv=[(x / 6, y / 6) for x, y in g], layer="asphalt")
    gx0, gx1, gy0, gy1 = xs[0], xs[-1], ys[0], ys[-1]
    for g in (
        [(gx0 - pad, gy0 - pad), (gx1 + pad, gy0 - pad), (gx1 + pad, gy0), (gx0 - pad, gy0)],
        [(gx0 - pad, gy1), (gx1 + pad, gy1), (gx1 + pad, gy1 + pad), (gx0 - pad, gy1 + pad)],
        [(gx0 - pad, gy0), (gx0, gy0), (gx0, gy1), (gx0 - pad, gy1)],
        [(gx1, gy0), (gx1 + pad, gy0), (gx1 + pad, gy1), (gx1, gy1)],
    ):
        mb.quad(*[(x, y, 0.0) for x, y in g], uv=[(x / 6, y / 6) for x, y in g], layer="asphalt")
    for blk in world.blocks:
        r = blk.rect
        ring = [(r.x0, r.y0), (r.x1, r.y0), (r.x1, r.y1), (r.x0, r.y1)]
        mb.quad(*[(x, y, CURB_M) for x, y in ring], uv=[(x / 3, y / 3) for x, y in ring], layer="sidewalk")
        for i in range(4):
            mb.wall(ring[i], ring[(i + 1) % 4], 0.0, CURB_M, "curb", (1, 1, 1), 1.0, 1.0)
        if blk.park:
            lot = blk.lot
            lr = [(lot.x0, lot.y0), (lot.x1, lot.y0), (lot.x1, lot.y1), (lot.x0, lot.y1)]
            mb.quad(*[(x, y, CURB_M + 0.02) for x, y in lr], uv=[(x / 4, y / 4) for x, y in lr], layer="grass")
            mb.two_sided = True
            for i in range(4):  # low hedge around the park
                a, c = lr[i], lr[(i + 1) % 4]
                mx, my = (a[0] + c[0]) / 2, (a[1] + c[1]) / 2
                yaw = math.atan2(c[0] - a[0], c[1] - a[1])
                hl = math.hypot(c[0] - a[0], c[1] - a[1]) / 2
                mb.box(mx, my, yaw, hl, 0.3, CURB_M, CURB_M + 0.8, "leaves", (0.8, 0.9, 0.8), uv_m=1.0)
            mb.two_sided = False
    for bd in world.buildings + world.backdrop():
        building_mesh(mb, bd, CURB_M if bd in world.buildings else 0.0)
    _road_markings(mb, world)
    mb.two_sided = True  # props and signals: open boxes, boards and lamps may be seen from behind or below
    for p in world.props:
        z = world.ground_z(p.x, p.y)
        if p.kind == "tree" and world.surface(p.x, p.y) == "lot":
            z = CURB_M
        prop_mesh(mb, p, z, rng)
    for si, s in enumerate(world.signals):
        _signal_mesh(mb, si, s)
    return mb


def _road_markings(mb: MeshBuilder, world: World) -> None:
    """Zebra stripes on every crossing and dashed centre lines on roads (a few mm above the asphalt)."""
    z = 0.01
    for c in world.crossings:
        r = c.rect
        if c.walk_axis == "ew":  # stripes run north–south, repeated along x
            x = r.x0 + 0.3
            while x + 0.5 <= r.x1 - 0.2:
                mb.quad((x, r.y0, z), (x + 0.5, r.y0, z), (x + 0.5, r.y1, z), (x, r.y1, z), layer="paint")
                x += 1.0
        else:
            y = r.y0 + 0.3
            while y + 0.5 <= r.y1 - 0.2:
                mb.quad((r.x0, y, z), (r.x1, y, z), (r.x1, y + 0.5, z), (r.x0, y + 0.5, z), layer="paint")
                y += 1.0
    rx, ry = world.road_x, world.road_y
    for k in range(len(rx)):
        xc = (rx[k, 0] + rx[k, 1]) / 2
        for j in range(len(ry) - 1):
            y = ry[j, 1] + world.sw + 1.0
            while y + 3 < ry[j + 1, 0] - world.sw - 1.0:
                mb.quad(
                    (xc - 0.08, y, z),
                    (xc + 0.08, y, z),
                    (xc + 0.08, y + 3, z),
                    (xc - 0.08, y + 3, z),
                    layer="paint",
                    tint=(1.0, 0.85, 0.3),
                )
                y += 6.0
    for l in range(len(ry)):  # noqa: E741
        yc = (ry[l, 0] + ry[l, 1]) / 2
        for i in range(len(rx) - 1):
            x = rx[i, 1] + world.sw + 1.0
            while x + 3 < rx[i + 1, 0] - world.sw - 1.0:
                mb.quad(
                    (x, yc - 0.08, z),
                    (x + 3, yc - 0.08, z),
                    (x + 3, yc + 0.08, z),
                    (x, yc + 0.08, z),
                    layer="paint",
                    tint=(1.0, 0.85, 0.3),
                )
                x += 6.0


def _signal_mesh(mb: MeshBuilder, si: int, s) -> None:
    """A dark housing and its lamps on the face towards `s.facing`; lamps carry the signal id."""
    zb = CURB_M
    mb.box(s.x, s.y, s.facing, 0.12, s.half_w, zb + s.z0, zb + s.z1, "plain", (0.12, 0.12, 0.1))
    f = np.array([math.sin(s.facing), math.cos(s.facing)])
    r = np.array([math.cos(s.facing), -math.sin(s.facing)])
    lamps = (0, 2) if s.kind == "pedestrian" else (0, 1, 2)
    h = (s.z1 - s.z0) / len(lamps)
    c = np.array([s.x, s.y]) + f * 0.125
    for n, lamp in enumerate(lamps):
        zt = zb + s.z1 - n * h - 0.04
        zl = zt - h + 0.08
        a = c - r * (s.half_w - 0.04)
        b = c + r * (s.half_w - 0.04)
        # counter-clockwise seen from the front: right-to-left is b → a when looking back along -f
        mb.quad(
            (a[0], a[1], zl), (b[0], b[1], zl), (b[0], b[1], zt), (a[0], a[1], zt), layer="plain", signal=si, lamp=lamp
        )


# ---------------------------------------------------------------------------------------------- people


def pedestrian_mesh() -> np.ndarray:
    """A 1.75 m person of boxes in a local frame (x right, y forward, z up), ready for instanced drawing.

    Parts: 0 torso (shirt colour), 1 head (skin), 2 legs (trouser colour), 3 arms (shirt), 4 hands/feet (skin/shoes).
    Legs and arms swing about a horizontal axis at their pivot height; `swing` is ±1 (left/right opposite).
    """
    out = []

    def part(x0, x1, y0, y1, z0, z1, pid, pivot, swing, slot):
        corners = np.array([[x, y, z] for z in (z0, z1) for y in (y0, y1) for x in (x0, x1)], dtype=np.float64)
        faces = [
            ((0, 1, 3, 2), (0, 0, -1)),
            ((4, 6, 7, 5), (0, 0, 1)),
            ((0, 4, 5, 1), (0, -1, 0)),
            ((2, 3, 7, 6), (0, 1, 0)),
            ((0, 2, 6, 4), (-1, 0, 0)),
            ((1, 5, 7, 3), (1, 0, 0)),
        ]
        for q, n in faces:
            for m in (q[0], q[1], q[2], q[0], q[2], q[3]):
                out.append([*corners[m], *n, pid, pivot, swing, slot])

    part(-0.19, 0.19, -0.11, 0.11, 0.88, 1.45, 0, 0.0, 0.0, 0)  # torso
    part(-0.1, 0.1, -0.1, 0.12, 1.5, 1.75, 1, 0.0, 0.0, 2)  # head
    part(-0.08, 0.08, -0.08, 0.1, 1.45, 1.52, 1, 0.0, 0.0, 2)  # neck
    for sx, sg in ((-1, 1.0), (1, -1.0)):
        part(sx * 0.17 - 0.075, sx * 0.17 + 0.075 - sx * 0.02, -0.08, 0.08, 0.06, 0.9, 2, 0.9, sg, 1)  # legs
        part(sx * 0.1 - 0.065, sx * 0.1 + 0.065, -0.07, 0.16, 0.0, 0.07, 4, 0.9, sg, 3)  # shoes
        part(sx * 0.25 - 0.05, sx * 0.25 + 0.05, -0.06, 0.06, 0.78, 1.43, 3, 1.42, -sg, 0)  # arms
        part(sx * 0.25 - 0.04, sx * 0.25 + 0.04, -0.05, 0.05, 0.68, 0.78, 4, 1.42, -sg, 2)  # hands
    return np.asarray(out, dtype=np.float32)
