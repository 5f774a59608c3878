"""The `import` backend: poses a user already has (TUM or KITTI files), cut to each clip's time span.

Why: web-scale labelling is expensive; poses from an earlier run (e.g. the reference project's DPVO TUM files)
can be reused. A pose file is found per source: `path` itself when it is a file, else `<path>/<source stem>.tum`
(or `.txt`, `.kitti`). Times are seconds of the source; files whose first column counts rows (the reference
project's) need `time_unit="rows"` and the rate of those rows. KITTI files carry no times: their rows are taken
at `rate_hz` from `time_offset_s`, or from a `times.txt` beside them.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from citywalker.camera import Intrinsics
from citywalker.odometry.base import ClipSpan, OdometryBackend, OdometryResult, TrackedSegment, register_backend
from citywalker.trajectory import TrajectoryFormatError, read_trajectory

SUFFIXES = (".tum", ".txt", ".kitti")


@dataclass
class ImportConfig:
    """Where existing poses are and how their times read.

    Attributes:
        path: a pose file (TUM or KITTI) or a folder of `<video-stem>.tum|.txt|.kitti` files.
        time_unit: the file's times are `seconds` of the source, or `rows` (a counter at `rate_hz`).
        rate_hz: poses per second when times are rows (or the file is KITTI without a times.txt).
        time_offset_s: seconds added to every pose time.
    """

    path: str | None = None
    time_unit: Literal["seconds", "rows"] = "seconds"
    rate_hz: float = 5.0
    time_offset_s: float = 0.0

    def validate(self) -> None:
        if not self.path:
            raise ValueError("the import backend needs `path`: a pose file or a folder of <video-stem>.tum files")


@register_backend("import", config=ImportConfig)
class ImportedPoses(OdometryBackend):
    """Read existing camera-to-world poses instead of computing them."""

    needs_frames = False

    def __init__(self, config: ImportConfig):
        super().__init__(config)
        self.path = Path(config.path)

    def pose_file(self, source: Path) -> Path:
        if self.path.is_file():
            return self.path
        for suf in SUFFIXES:
            p = self.path / f"{source.stem if source.suffix else source.name}{suf}"
            if p.is_file():
                return p
        raise FileNotFoundError(f"{self.path}: no pose file for {source.name} (tried {', '.join(SUFFIXES)})")

    def run(self, frames: Iterable[tuple[float, np.ndarray]], intrinsics: Intrinsics, clip: ClipSpan) -> OdometryResult:
        path = self.pose_file(clip.source)
        times_txt = path.with_name("times.txt")
        try:
            traj = read_trajectory(path, times_txt if times_txt.exists() else None)
        except TrajectoryFormatError as e:
            raise ValueError(str(e)) from e
        t = traj.t
        kitti_rows = len(path.read_text().split("\n", 1)[0].split()) == 12 and not times_txt.exists()
        if self.config.time_unit == "rows" or kitti_rows:
            t = t / self.config.rate_hz + self.config.time_offset_s
        else:
            t = t + self.config.time_offset_s
        sel = (t >= clip.t_start - 1e-6) & (t < clip.t_end - 1e-6)
        stats = {"rows_in_file": len(t), "poses": int(sel.sum()), "file": str(path)}
        if not sel.any():
            return OdometryResult([], stats | {"reason": f"{path.name}: no pose inside {clip.t_start}–{clip.t_end} s"})
        return OdometryResult([TrackedSegment(t[sel], traj.poses[sel], "end")], stats)
