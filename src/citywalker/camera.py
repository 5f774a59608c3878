"""Camera models shared by every stage: pinhole intrinsics in pixels, and the same camera at another frame size.

At the bottom of the package (it imports nothing of ours), so that video decoding, odometry, the simulator and
the dataset format all speak of one `Intrinsics` without depending on each other.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Intrinsics:
    """Pinhole intrinsics in pixels of the frames at (width, height)."""

    fx: float
    fy: float
    cx: float
    cy: float

    @classmethod
    def default_for(cls, width: int, height: int, fx_at_640: float = 410.0) -> Intrinsics:
        """The paper's assumption (fx = fy = 410 px at 640×360), scaled to the frame width."""
        f = fx_at_640 * width / 640.0
        return cls(f, f, width / 2.0, height / 2.0)

    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    def scaled(self, src: tuple[int, int], dst: tuple[int, int]) -> Intrinsics:
        """These intrinsics at `src` (width, height) pixels → the same camera at `dst` pixels (pixel centres at
        +0.5, so a resize maps centre to centre)."""
        sx, sy = dst[0] / src[0], dst[1] / src[1]
        return Intrinsics(self.fx * sx, self.fy * sy, (self.cx + 0.5) * sx - 0.5, (self.cy + 0.5) * sy - 0.5)


__all__ = ["Intrinsics"]
