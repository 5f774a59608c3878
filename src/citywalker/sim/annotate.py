"""Per-frame ground-truth annotations: persons and traffic lights in view, with pixel boxes, and the crossing flag.

Boxes are projected with `citywalker.sim.camera.project`, the renderer's own projection, and clipped to the
image ([x0, y0, x1, y1] pixels, x right, y down). An object counts as visible when enough sample points on it are
in the image and not hidden behind something nearer in the rendered depth buffer, so a person behind a building
is not annotated. Row format (docs/dataset-format.md):
`{"t", "persons": [{"id", "box", "dist"}], "lights": [{"box", "state", "dist", "kind", "facing"}], "crossing"}`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from citywalker.dataset.format import Intrinsics
from citywalker.sim.camera import project
from citywalker.sim.renderer import PedestrianInstances
from citywalker.sim.world import CURB_M, World

PERSON_HEIGHT_M = 1.75
PERSON_RADIUS_M = 0.32  # arms reach 0.3 m from the body axis
MAX_PERSON_DIST_M = 80.0
MAX_LIGHT_DIST_M = 80.0
MIN_BOX_PX = 2.0
CROSSING_NEAR_M = 2.5  # "at" a crossing: within this distance of its painted band


def _ring(cx: float, cy: float, z0: float, z1: float, r: float, n: int = 8) -> np.ndarray:
    a = np.linspace(0, 2 * math.pi, n, endpoint=False)
    ring = np.stack([cx + r * np.cos(a), cy + r * np.sin(a)], axis=1)
    return np.concatenate([np.column_stack([ring, np.full(n, z)]) for z in (z0, z1)])


def _visible(samples: np.ndarray, pose: np.ndarray, k: Intrinsics, depth: np.ndarray | None, need: int) -> bool:
    """At least `need` sample points in the image and not behind the depth buffer (tolerance grows with range)."""
    uv, z = project(samples, pose, k)
    h, w = depth.shape if depth is not None else (int(2 * k.cy), int(2 * k.cx))
    ok = (z > 0.1) & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    if depth is None:
        return int(ok.sum()) >= need
    cols = np.clip(uv[ok, 0].astype(int), 0, w - 1)
    rows = np.clip(uv[ok, 1].astype(int), 0, h - 1)
    seen = z[ok] <= depth[rows, cols] + 0.3 + 0.03 * z[ok]
    return int(seen.sum()) >= need


def _box(points: np.ndarray, pose: np.ndarray, k: Intrinsics, width: int, height: int) -> list[float] | None:
    uv, z = project(points, pose, k)
    if (z <= 0.1).any():
        front = z > 0.1
        if front.sum() < 2:
            return None
        uv = uv[front]
    x0, y0 = np.clip(uv.min(axis=0), 0, [width, height])
    x1, y1 = np.clip(uv.max(axis=0), 0, [width, height])
    if x1 - x0 < MIN_BOX_PX or y1 - y0 < MIN_BOX_PX:
        return None
    return [round(float(x0), 1), round(float(y0), 1), round(float(x1), 1), round(float(y1), 1)]


def annotate_frame(
    world: World,
    t: float,
    pose: np.ndarray,
    k: Intrinsics,
    width: int,
    height: int,
    people: PedestrianInstances | None,
    depth: np.ndarray | None,
    agent_xy: np.ndarray | None = None,
) -> dict[str, Any]:
    """The annotation row of one frame seen from camera-to-world `pose` at time t.

    `depth` (H, W) metric depth of the rendered frame (`Renderer.depth`); None skips the occlusion test.
    `agent_xy` (the walker's or robot's ground position) sets the crossing flag; default: below the camera.
    """
    cam = pose[:3, 3]
    fwd = pose[:3, 2]
    persons = []
    if people is not None:
        for i in range(len(people.heading)):
            x, y, z = people.pos[i]
            rel = np.array([x, y, z]) - cam
            dist = float(np.hypot(rel[0], rel[1]))
            if dist > MAX_PERSON_DIST_M or float(rel @ fwd) < 0.2:
                continue
            top = z + PERSON_HEIGHT_M * people.scale[i]
            box = _box(_ring(x, y, z, top, PERSON_RADIUS_M), pose, k, width, height)
            if box is None:
                continue
            axis = np.column_stack([np.full(7, x), np.full(7, y), z + np.linspace(0.15, 0.92, 7) * (top - z)])
            if not _visible(axis, pose, k, depth, need=2):
                continue
            persons.append({"id": i, "box": box, "dist": round(dist, 2)})
    lights = []
    for s in world.signals:
        rel = np.array([s.x, s.y]) - cam[:2]
        dist = float(np.hypot(*rel))
        if dist > MAX_LIGHT_DIST_M:
            continue
        z0, z1 = CURB_M + s.z0, CURB_M + s.z1
        f = np.array([math.sin(s.facing), math.cos(s.facing)])
        r = np.array([math.cos(s.facing), -math.sin(s.facing)])
        c = np.array([s.x, s.y])
        corners = np.array(
            [[*(c + a * 0.12 * f + b * s.half_w * r), z] for a in (-1, 1) for b in (-1, 1) for z in (z0, z1)]
        )
        box = _box(corners, pose, k, width, height)
        if box is None:
            continue
        facing = bool(np.dot(f, cam[:2] - c) > 0)
        side = 0.13 if facing else -0.13
        samples = np.array(
            [
                [*(c + side * f + b * 0.6 * s.half_w * r), z]
                for b in (-1, 0, 1)
                for z in np.linspace(z0 + 0.08, z1 - 0.08, 3)
            ]
        )
        if not _visible(samples, pose, k, depth, need=2):
            continue
        lights.append(
            {"box": box, "state": world.signal_state(s, t), "dist": round(dist, 2), "kind": s.kind, "facing": facing}
        )
    xy = cam[:2] if agent_xy is None else np.asarray(agent_xy, dtype=np.float64)
    at_crossing = any(c.rect.distance(float(xy[0]), float(xy[1])) <= CROSSING_NEAR_M for c in world.crossings)
    return {"t": round(float(t), 6), "persons": persons, "lights": lights, "crossing": bool(at_crossing)}
