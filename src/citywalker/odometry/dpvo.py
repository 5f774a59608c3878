"""The `dpvo` backend: Deep Patch Visual Odometry (Teed et al., 2023) when the user has it installed (CUDA).

DPVO is not on the package index and needs a CUDA build: install it from https://github.com/princeton-vl/DPVO
(`pip install .` in its checkout, plus its `dpvo.pth` weights), then pass `weights=/path/to/dpvo.pth`.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from citywalker.camera import Intrinsics
from citywalker.geometry import tum_rows_to_poses
from citywalker.odometry.base import (
    BackendUnavailable,
    ClipSpan,
    OdometryBackend,
    OdometryResult,
    TrackedSegment,
    register_backend,
)

INSTALL = (
    "DPVO is not installed: build it from https://github.com/princeton-vl/DPVO (needs CUDA; `pip install .` in "
    "its checkout) and download its dpvo.pth weights, then use `--vo dpvo --vo-param weights=PATH`"
)


@dataclass
class DPVOConfig:
    """Parameters of the DPVO backend.

    Attributes:
        weights: path of DPVO's network weights (dpvo.pth).
        config: DPVO's own YAML config file (None = its default).
        max_width: frames wider than this are scaled down (DPVO was trained on about 640 px).
    """

    weights: str | None = None
    config: str | None = None
    max_width: int | None = 640


@register_backend("dpvo", config=DPVOConfig)
class DPVOBackend(OdometryBackend):
    """Runs DPVO on RGB frames; DPVO returns one trajectory per clip (it does not report tracking loss)."""

    gray = False

    def __init__(self, config: DPVOConfig | None = None):
        if importlib.util.find_spec("dpvo") is None:
            raise BackendUnavailable(INSTALL)
        super().__init__(config or DPVOConfig())
        if not self.config.weights:
            raise BackendUnavailable("DPVO needs its network weights: `--vo-param weights=/path/to/dpvo.pth`")
        self.max_width = self.config.max_width

    def run(self, frames: Iterable[tuple[float, np.ndarray]], intrinsics: Intrinsics, clip: ClipSpan) -> OdometryResult:
        import torch
        from dpvo.config import cfg
        from dpvo.dpvo import DPVO

        if not torch.cuda.is_available():
            raise BackendUnavailable("DPVO needs a CUDA GPU; none is visible to torch")
        if self.config.config:
            cfg.merge_from_file(self.config.config)
        slam = None
        k = torch.tensor([intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy], device="cuda")
        n = 0
        for t, rgb in frames:
            bgr = np.ascontiguousarray(rgb[..., ::-1])
            if slam is None:
                slam = DPVO(cfg, self.config.weights, ht=bgr.shape[0], wd=bgr.shape[1], viz=False)
            with torch.no_grad():
                slam(t, torch.from_numpy(bgr).permute(2, 0, 1).cuda(), k)
            n += 1
        if slam is None or n < 2:
            return OdometryResult([], {"frames": n})
        poses, tstamps = slam.terminate()  # camera-to-world (tx ty tz qx qy qz qw), our timestamps
        rows = np.asarray(poses, dtype=np.float64)
        return OdometryResult(
            [TrackedSegment(np.asarray(tstamps, dtype=np.float64), tum_rows_to_poses(rows), "end")],
            {"frames": n, "poses": len(rows)},
        )
