"""The visual-odometry interface and its registry of backends.

A backend turns a clip's frames (streamed, in time order) into one or more tracked segments of camera-to-world
poses. Tracking loss ends a segment and records why; nothing is interpolated across a gap and no row is NaN.
Backends register themselves by name (`@register_backend("opencv")`); optional ones raise `BackendUnavailable`
naming the install step when built without their package.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from citywalker.camera import Intrinsics
from citywalker.config import to_dict
from citywalker.errors import MissingDependencyError
from citywalker.registry import Registry
from citywalker.trajectory import Segment, Trajectory


class BackendUnavailable(MissingDependencyError):
    """An optional backend whose package is not installed; the message says how to install it."""


@dataclass
class ClipSpan:
    """What a backend may need to know about the clip besides its frames."""

    id: str
    source: Path
    t_start: float
    t_end: float
    calibrate: tuple[str, ...] = ()
    """intrinsics to estimate from the images ('f', 'k1', 'k2': what the source does not state, or all of them
    with `--calibrate always`); a backend that cannot leaves "calibration" out of its stats"""


@dataclass
class TrackedSegment:
    """One trajectory: times (N,) seconds of the source, poses (N, 4, 4) camera-to-world (OpenCV axes)."""

    t: np.ndarray
    poses: np.ndarray
    end_reason: str = "end"


@dataclass
class OdometryResult:
    """A backend's output for one clip: its segments in time order and quality statistics."""

    segments: list[TrackedSegment]
    stats: dict[str, Any] = field(default_factory=dict)

    def trajectory(self) -> tuple[Trajectory | None, list[Segment]]:
        """All segments as one pose file (rows in time order) and the `Segment` row ranges over it."""
        rows, segs, start = [], [], 0
        for s in self.segments:
            if len(s.t) == 0:
                continue
            rows.append(s)
            segs.append(Segment(start, start + len(s.t), s.end_reason))
            start += len(s.t)
        if not rows:
            return None, []
        traj = Trajectory(np.concatenate([s.t for s in rows]), np.concatenate([s.poses for s in rows]))
        return traj, segs


class OdometryBackend(ABC):
    """Monocular VO over one clip, configured by one dataclass (`config`, recorded in each clip's meta).

    Class attributes say what frames to feed: `gray` (uint8 (H, W) luma, else (H, W, 3) RGB), `needs_frames`
    (False: the backend reads poses from elsewhere), `max_width` (frames wider than this are scaled down, with
    the intrinsics scaled to match, before `run`).
    """

    name: ClassVar[str] = ""
    gray: ClassVar[bool] = True
    needs_frames: ClassVar[bool] = True
    max_width: int | None = None

    def __init__(self, config: Any = None):
        self.config = config

    @abstractmethod
    def run(self, frames: Iterable[tuple[float, np.ndarray]], intrinsics: Intrinsics, clip: ClipSpan) -> OdometryResult:
        """Track `frames` ((t seconds, image) in increasing t) seen through `intrinsics` (pixels of those frames)."""

    def params(self) -> dict[str, Any]:
        """The backend's resolved parameters (its config's fields), recorded in each clip's meta."""
        return {} if self.config is None else to_dict(self.config)


BACKENDS: Registry[OdometryBackend] = Registry(
    "VO backend",
    "citywalker.vo_backends",
    [f"citywalker.odometry.{m}" for m in ("opencv_vo", "colmap", "dpvo", "imported")],
)


def register_backend(name: str, *, config: type | None = None):
    """Class decorator: register an `OdometryBackend` subclass under `name` (its config: `config` or its `Config`)."""

    def deco(cls: type[OdometryBackend]) -> type[OdometryBackend]:
        cls.name = name
        return BACKENDS.register(name, config=config)(cls)

    return deco


def backend_names() -> list[str]:
    return BACKENDS.names()


def build_backend(name: str, **params: Any) -> OdometryBackend:
    """Build a registered backend by name; unknown names, bad parameters and missing optional packages fail with
    a clear message (`CitywalkerError`)."""
    return BACKENDS.build(name, params)


def working_size(width: int, height: int, max_width: int | None) -> tuple[int, int]:
    """Frame size a backend works at: the source size, or scaled down to `max_width` (even pixel counts)."""
    if max_width is None or width <= max_width:
        return width, height
    s = max_width / width
    return max_width - max_width % 2, max(2, int(round(height * s / 2)) * 2)
