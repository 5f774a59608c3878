"""The visual-odometry interface and its registry of backends.

A backend turns a clip's frames (streamed, in time order) into one or more tracked segments of camera-to-world
poses. Tracking loss ends a segment and records why; nothing is interpolated across a gap and no row is NaN.
Backends register themselves by name (`@register_backend("opencv")`); optional ones raise `BackendUnavailable`
naming the install step when built without their package.
"""

from __future__ import annotations

import importlib
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from citywalker.dataset.format import Intrinsics, Segment
from citywalker.trajectory import Trajectory


class BackendUnavailable(RuntimeError):
    """An optional backend whose package is not installed; the message says how to install it."""


@dataclass
class ClipSpan:
    """What a backend may need to know about the clip besides its frames."""

    id: str
    source: Path
    t_start: float
    t_end: float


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
    """Monocular VO over one clip.

    Class attributes say what frames to feed: `gray` (uint8 (H, W) luma, else (H, W, 3) RGB), `needs_frames`
    (False: the backend reads poses from elsewhere), `max_width` (frames wider than this are scaled down, with
    the intrinsics scaled to match, before `run`).
    """

    name: ClassVar[str] = ""
    gray: ClassVar[bool] = True
    needs_frames: ClassVar[bool] = True
    max_width: int | None = None

    @abstractmethod
    def run(self, frames: Iterable[tuple[float, np.ndarray]], intrinsics: Intrinsics, clip: ClipSpan) -> OdometryResult:
        """Track `frames` ((t seconds, image) in increasing t) seen through `intrinsics` (pixels of those frames)."""

    def params(self) -> dict[str, Any]:
        """The backend's resolved parameters, recorded in each clip's meta."""
        return {}


BACKENDS: dict[str, Callable[..., OdometryBackend]] = {}
_BUILTIN = {"opencv": "opencv_vo", "pycolmap": "colmap", "dpvo": "dpvo", "import": "imported"}


def register_backend(name: str) -> Callable[[type[OdometryBackend]], type[OdometryBackend]]:
    def deco(cls: type[OdometryBackend]) -> type[OdometryBackend]:
        cls.name = name
        BACKENDS[name] = cls
        return cls

    return deco


def backend_names() -> list[str]:
    return sorted(set(BACKENDS) | set(_BUILTIN))


def build_backend(name: str, **params: Any) -> OdometryBackend:
    """Build a registered backend by name; unknown names and missing optional packages fail with a clear message."""
    if name not in BACKENDS and name in _BUILTIN:
        importlib.import_module(f"citywalker.odometry.{_BUILTIN[name]}")
    if name not in BACKENDS:
        raise KeyError(f"unknown VO backend {name!r}; known: {backend_names()}")
    return BACKENDS[name](**params)


def working_size(width: int, height: int, max_width: int | None) -> tuple[int, int]:
    """Frame size a backend works at: the source size, or scaled down to `max_width` (even pixel counts)."""
    if max_width is None or width <= max_width:
        return width, height
    s = max_width / width
    return max_width - max_width % 2, max(2, int(round(height * s / 2)) * 2)


def scale_intrinsics(k: Intrinsics, src: tuple[int, int], dst: tuple[int, int]) -> Intrinsics:
    """Intrinsics at `src` (width, height) pixels → the same camera at `dst` pixels."""
    sx, sy = dst[0] / src[0], dst[1] / src[1]
    return Intrinsics(k.fx * sx, k.fy * sy, (k.cx + 0.5) * sx - 0.5, (k.cy + 0.5) * sy - 0.5)
