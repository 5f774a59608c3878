"""Frames of a camera that only turned, posed by their rotation alone: a walker standing at a light, looking around.

Why: a map starts only from two views with parallax. A walker who stands longer than the tracker keeps frames for
a later start, or to the end of the clip, would leave those frames unposed, and standing is part of walking in a
city (the stop a navigation policy must learn). Their position is one and the same (no parallax is what kept the
map from starting), and the rotation from frame to frame is what the image motion shows (`fit_rotation` with the
lens in use). A run ends where a rotation no longer explains the motion (the camera moved, a cut, a moving crowd
fills the view) or where too few points are left to tell; runs shorter than `min_poses` are not kept.
"""

from __future__ import annotations

import copy

import numpy as np

from citywalker.camera import Intrinsics
from citywalker.odometry.base import TrackedSegment
from citywalker.odometry.flow import corners_away_from, track_lk
from citywalker.odometry.rotation_fit import fit_rotation

END_REASON = "standing"  # the end reason of a standing run's segment


class StandingRuns:
    """Frames fed in time order (`feed`), chained into runs of rotation-only poses (`segments`, camera-to-world,
    the position 0 and the first frame's orientation the identity in each); `end` closes the current run where
    the frames fed next do not follow it in time."""

    def __init__(
        self,
        lk: dict,
        corners: int,
        min_distance: int,
        quality: float,
        rotation_px: float,
        min_points: int,
        min_poses: int,
    ):
        self.lk, self.corners, self.min_distance, self.quality = lk, corners, min_distance, quality
        self.rotation_px, self.min_points, self.min_poses = rotation_px, min_points, min_poses
        self.segments: list[TrackedSegment] = []
        self.unposed = 0  # frames fed that no kept run holds
        self._run_t: list[float] = []
        self._run_r: list[np.ndarray] = []  # world-to-camera rotations
        self._prev: np.ndarray | None = None
        self._pts = np.zeros((0, 2), np.float32)

    def copy(self) -> StandingRuns:
        """An independent copy (the images are shared: they are never written to)."""
        out = copy.copy(self)
        out.segments, out._run_t, out._run_r = list(self.segments), list(self._run_t), list(self._run_r)
        return out

    @property
    def posed(self) -> int:
        return sum(len(s.t) for s in self.segments) + len(self._run_t)

    def feed(self, t: float, img: np.ndarray, camera: Intrinsics) -> None:
        """The next frame (gray), seen through `camera`."""
        if self._prev is not None:
            p1, ok = track_lk(self._prev, img, self._pts, self.lk, 0.0)
            if ok.sum() >= self.min_points:
                fit = fit_rotation(self._pts[ok], p1[ok], camera)
                if fit.unexplained_px < self.rotation_px:
                    self._run_t.append(float(t))
                    self._run_r.append(fit.rotation @ self._run_r[-1])
                    self._pts = p1[ok]
                    self._prev = img
                    if len(self._pts) < self.corners // 2:
                        self._detect(img)
                    return
            self.end()
        self._run_t, self._run_r = [float(t)], [np.eye(3)]
        self._prev, self._pts = img, np.zeros((0, 2), np.float32)
        self._detect(img)

    def end(self) -> None:
        """Close the current run: kept as a segment when long enough."""
        if len(self._run_t) >= self.min_poses:
            poses = np.tile(np.eye(4), (len(self._run_t), 1, 1))
            poses[:, :3, :3] = np.transpose(np.array(self._run_r), (0, 2, 1))
            self.segments.append(TrackedSegment(np.array(self._run_t), poses, END_REASON))
        else:
            self.unposed += len(self._run_t)
        self._run_t, self._run_r, self._prev = [], [], None

    def _detect(self, img: np.ndarray) -> None:
        c = corners_away_from(img, self._pts, self.corners - len(self._pts), self.quality, self.min_distance)
        if c is not None:
            self._pts = np.vstack([self._pts, c.astype(np.float32)])
