"""Per-frame ground-truth annotations: persons and traffic lights in view, with pixel boxes, and the crossing flag.

Boxes are projected with `citywalker.sim.camera.project`, the renderer's own projection, and clipped to the
image ([x0, y0, x1, y1] pixels, x right, y down). An object counts as visible when enough sample points on it are
in the image and not hidden behind something nearer in the rendered depth buffer, so a person behind a building
is not annotated. Row format (docs/dataset-format.md):
`{"t", "persons": [{"id", "box", "dist"}], "lights": [{"box", "state", "dist", "kind", "facing"}], "crossing"}`.

`Annotator` holds a world's signal and crossing geometry (built once) and annotates a frame with a few array
operations over all candidates; the depth buffer is read only at the sample points that need it.
"""

from __future__ import annotations

import math
from typing import Any, Protocol

import numpy as np

from citywalker.camera import Intrinsics
from citywalker.sim.camera import depth_from_buffer, project
from citywalker.sim.renderer import PedestrianInstances
from citywalker.sim.world import CURB_M, World

PERSON_HEIGHT_M = 1.75
PERSON_RADIUS_M = 0.32  # arms reach 0.3 m from the body axis
MAX_PERSON_DIST_M = 80.0
MAX_LIGHT_DIST_M = 80.0
MIN_BOX_PX = 2.0
CROSSING_NEAR_M = 2.5  # "at" a crossing: within this distance of its painted band
RING_N = 8
_RING_A = np.linspace(0, 2 * math.pi, RING_N, endpoint=False)
_AXIS_F = np.linspace(0.15, 0.92, 7)


class DepthLookup(Protocol):
    """Metric depth (H, W) indexable as `depth[rows, cols]`: an array, or a `WindowDepth`."""

    shape: tuple[int, ...]

    def __getitem__(self, index: Any) -> np.ndarray: ...


class WindowDepth:
    """The depth buffer as read (window values in [0, 1], (H, W), top row first), converted to metric depth z only
    where it is indexed: `depth[rows, cols]` equals `depth_from_buffer(buffer)[rows, cols]` without converting the
    whole image."""

    def __init__(self, buffer: np.ndarray):
        self.buffer = buffer
        self.shape = buffer.shape

    def __getitem__(self, index: Any) -> np.ndarray:
        return depth_from_buffer(self.buffer[index])


def _boxes(points: np.ndarray, pose: np.ndarray, k: Intrinsics, width: int, height: int) -> list[list[float] | None]:
    """Clipped pixel boxes of M point sets (M, P, 3) (world metres): only points in front of the camera count,
    None where fewer than two are or the box is under MIN_BOX_PX on a side."""
    m, p = points.shape[:2]
    if m == 0:
        return []
    uv, z = project(points.reshape(-1, 3), pose, k)
    uv, front = uv.reshape(m, p, 2), (z > 0.1).reshape(m, p)
    lo = np.where(front[..., None], uv, np.inf).min(axis=1)
    hi = np.where(front[..., None], uv, -np.inf).max(axis=1)
    size = np.array([width, height], dtype=np.float64)
    lo, hi = np.clip(lo, 0, size), np.clip(hi, 0, size)
    ok = (front.sum(axis=1) >= 2) & (hi[:, 0] - lo[:, 0] >= MIN_BOX_PX) & (hi[:, 1] - lo[:, 1] >= MIN_BOX_PX)
    return [
        [round(float(lo[i, 0]), 1), round(float(lo[i, 1]), 1), round(float(hi[i, 0]), 1), round(float(hi[i, 1]), 1)]
        if ok[i]
        else None
        for i in range(m)
    ]


def _visible(samples: np.ndarray, pose: np.ndarray, k: Intrinsics, depth: DepthLookup | None, need: int) -> np.ndarray:
    """(M,) bool: at least `need` of each set's sample points (M, Q, 3) are in the image and not behind the depth
    buffer (the tolerance grows with range)."""
    m, q = samples.shape[:2]
    if m == 0:
        return np.zeros(0, bool)
    uv, z = project(samples.reshape(-1, 3), pose, k)
    h, w = depth.shape if depth is not None else (int(2 * k.cy), int(2 * k.cx))
    ok = (z > 0.1) & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    if depth is not None:
        cols = np.clip(uv[ok, 0].astype(int), 0, w - 1)
        rows = np.clip(uv[ok, 1].astype(int), 0, h - 1)
        zs = z[ok]
        ok[ok] = zs <= depth[rows, cols] + 0.3 + 0.03 * zs
    return ok.reshape(m, q).sum(axis=1) >= need


class Annotator:
    """Annotates frames of one world; build once per world (signal and crossing geometry are laid out here)."""

    def __init__(self, world: World):
        self.world = world
        sig = world.signals
        self.sig_xy = np.array([[s.x, s.y] for s in sig], dtype=np.float64).reshape(-1, 2)
        self.sig_f = np.array([[math.sin(s.facing), math.cos(s.facing)] for s in sig]).reshape(-1, 2)
        corners, front, back = [], [], []
        for s in sig:
            z0, z1 = CURB_M + s.z0, CURB_M + s.z1
            f = np.array([math.sin(s.facing), math.cos(s.facing)])
            r = np.array([math.cos(s.facing), -math.sin(s.facing)])
            c = np.array([s.x, s.y])
            corners.append(
                [[*(c + a * 0.12 * f + b * s.half_w * r), z] for a in (-1, 1) for b in (-1, 1) for z in (z0, z1)]
            )
            # lamp faces on the side the camera sees (front when it faces the camera)
            zs = np.linspace(z0 + 0.08, z1 - 0.08, 3)
            for side, out in ((0.13, front), (-0.13, back)):
                out.append([[*(c + side * f + b * 0.6 * s.half_w * r), z] for b in (-1, 0, 1) for z in zs])
        self.sig_corners = np.array(corners, dtype=np.float64).reshape(-1, 8, 3)
        self.sig_front = np.array(front, dtype=np.float64).reshape(-1, 9, 3)
        self.sig_back = np.array(back, dtype=np.float64).reshape(-1, 9, 3)
        self.crossing_rects = np.array(
            [[c.rect.x0, c.rect.y0, c.rect.x1, c.rect.y1] for c in world.crossings], dtype=np.float64
        ).reshape(-1, 4)

    def frame(
        self,
        t: float,
        pose: np.ndarray,
        k: Intrinsics,
        width: int,
        height: int,
        people: PedestrianInstances | None,
        depth: DepthLookup | None,
        agent_xy: np.ndarray | None = None,
    ) -> dict[str, Any]:
        """The annotation row of one frame seen from camera-to-world `pose` at time t.

        `depth` (H, W) metric depth of the rendered frame (`Renderer.depth`, or a `WindowDepth` of
        `Renderer.depth_window`); None skips the occlusion test. `agent_xy` (the walker's or robot's ground
        position) sets the crossing flag; default: below the camera.
        """
        cam = pose[:3, 3]
        return {
            "t": round(float(t), 6),
            "persons": self._persons(pose, k, width, height, people, depth),
            "lights": self._lights(t, pose, k, width, height, depth),
            "crossing": self._at_crossing(cam[:2] if agent_xy is None else np.asarray(agent_xy, dtype=np.float64)),
        }

    def _persons(self, pose, k, width, height, people, depth) -> list[dict[str, Any]]:
        if people is None or len(people.heading) == 0:
            return []
        cam, fwd = pose[:3, 3], pose[:3, 2]
        pos = np.asarray(people.pos, dtype=np.float64)
        rel = pos - cam
        dist = np.hypot(rel[:, 0], rel[:, 1])
        ahead = rel[:, 0] * fwd[0] + rel[:, 1] * fwd[1] + rel[:, 2] * fwd[2]
        idx = np.nonzero((dist <= MAX_PERSON_DIST_M) & (ahead >= 0.2))[0]
        if len(idx) == 0:
            return []
        x, y, z = pos[idx, 0:1], pos[idx, 1:2], pos[idx, 2:3]
        top = z + PERSON_HEIGHT_M * np.asarray(people.scale, dtype=np.float64)[idx, None]
        n = len(idx)
        rx = np.broadcast_to(x + PERSON_RADIUS_M * np.cos(_RING_A), (n, RING_N))
        ry = np.broadcast_to(y + PERSON_RADIUS_M * np.sin(_RING_A), (n, RING_N))
        ring = np.concatenate([np.stack([rx, ry, np.broadcast_to(zz, (n, RING_N))], axis=2) for zz in (z, top)], axis=1)
        boxes = _boxes(ring, pose, k, width, height)
        has = np.array([b is not None for b in boxes])
        axis = np.stack(
            [
                np.broadcast_to(x, (n, len(_AXIS_F))),
                np.broadcast_to(y, (n, len(_AXIS_F))),
                z + _AXIS_F * (top - z),
            ],
            axis=2,
        )[has]
        seen = np.zeros(n, bool)
        seen[has] = _visible(axis, pose, k, depth, need=2)
        return [
            {"id": int(idx[j]), "box": boxes[j], "dist": round(float(dist[idx[j]]), 2)} for j in np.nonzero(seen)[0]
        ]

    def _lights(self, t, pose, k, width, height, depth) -> list[dict[str, Any]]:
        if len(self.sig_xy) == 0:
            return []
        cam = pose[:3, 3]
        rel = self.sig_xy - cam[:2]
        dist = np.hypot(rel[:, 0], rel[:, 1])
        idx = np.nonzero(dist <= MAX_LIGHT_DIST_M)[0]
        boxes = _boxes(self.sig_corners[idx], pose, k, width, height)
        has = np.array([b is not None for b in boxes], dtype=bool)
        idx, boxes = idx[has], [b for b in boxes if b is not None]
        to_cam = cam[:2] - self.sig_xy[idx]
        facing = self.sig_f[idx, 0] * to_cam[:, 0] + self.sig_f[idx, 1] * to_cam[:, 1] > 0
        samples = np.where(facing[:, None, None], self.sig_front[idx], self.sig_back[idx])
        seen = _visible(samples, pose, k, depth, need=2)
        out = []
        for j in np.nonzero(seen)[0]:
            s = self.world.signals[int(idx[j])]
            out.append(
                {
                    "box": boxes[j],
                    "state": self.world.signal_state(s, t),
                    "dist": round(float(dist[idx[j]]), 2),
                    "kind": s.kind,
                    "facing": bool(facing[j]),
                }
            )
        return out

    def _at_crossing(self, xy: np.ndarray) -> bool:
        r = self.crossing_rects
        if len(r) == 0:
            return False
        x, y = float(xy[0]), float(xy[1])
        dx = np.maximum(np.maximum(r[:, 0] - x, 0.0), x - r[:, 2])
        dy = np.maximum(np.maximum(r[:, 1] - y, 0.0), y - r[:, 3])
        return bool((np.hypot(dx, dy) <= CROSSING_NEAR_M).any())
