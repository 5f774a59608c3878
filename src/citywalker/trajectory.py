"""Timestamped camera trajectories and their files: TUM (`t tx ty tz qx qy qz qw`) and KITTI (3×4 row-major).

Every stage that reads or writes poses goes through here, so there is one parser with one set of error messages.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from citywalker.atomic import atomic_write_text
from citywalker.errors import CitywalkerError
from citywalker.geometry import poses_to_tum_rows, tum_rows_to_poses


class TrajectoryFormatError(CitywalkerError, ValueError):
    """A trajectory file that cannot be read; the message names the file, the line and the problem."""


@dataclass
class Segment:
    """Rows [start, stop) of a clip's pose file that form one trajectory (one world frame and scale)."""

    start: int
    stop: int
    end_reason: str = "end"  # why tracking stopped: end, few_inliers, black_frame, cut, ...


@dataclass
class Trajectory:
    """Camera-to-world poses (N, 4, 4), OpenCV camera axes, with times (N,) in seconds of the source video."""

    t: np.ndarray
    poses: np.ndarray

    def __post_init__(self) -> None:
        self.t = np.asarray(self.t, dtype=np.float64).reshape(-1)
        self.poses = np.asarray(self.poses, dtype=np.float64).reshape(-1, 4, 4)
        if len(self.t) != len(self.poses):
            raise ValueError(f"{len(self.t)} times but {len(self.poses)} poses")
        if not (np.isfinite(self.t).all() and np.isfinite(self.poses).all()):
            raise ValueError("trajectory holds NaN or infinite values")
        if len(self.t) > 1 and not (np.diff(self.t) > 0).all():
            raise ValueError("trajectory times must increase strictly")

    def __len__(self) -> int:
        return len(self.t)

    @property
    def positions(self) -> np.ndarray:
        """(N, 3) camera centres in world coordinates."""
        return self.poses[:, :3, 3]

    def path_length(self) -> float:
        """Sum of the distances between consecutive camera centres (world units)."""
        return float(np.linalg.norm(np.diff(self.positions, axis=0), axis=1).sum()) if len(self) > 1 else 0.0

    def slice(self, start: int, stop: int) -> Trajectory:
        return Trajectory(self.t[start:stop], self.poses[start:stop])


def nearest_rows(times: np.ndarray, want: np.ndarray) -> np.ndarray:
    """For each time in `want`, the row of the sorted, non-empty `times` nearest to it (the earlier row on a tie)."""
    times, want = np.asarray(times), np.asarray(want)
    j = np.searchsorted(times, want)
    lo, hi = np.clip(j - 1, 0, len(times) - 1), np.clip(j, 0, len(times) - 1)
    return np.where(np.abs(times[lo] - want) <= np.abs(times[hi] - want), lo, hi)


def _parse_rows(path: Path, ncols: int) -> np.ndarray:
    rows = []
    try:
        text = path.read_text()
    except OSError as e:
        raise TrajectoryFormatError(f"{path}: cannot read: {e.strerror or e}") from e
    for lineno, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = s.replace(",", " ").split()
        if len(parts) != ncols:
            raise TrajectoryFormatError(f"{path}:{lineno}: expected {ncols} numbers, found {len(parts)}")
        try:
            vals = [float(p) for p in parts]
        except ValueError as e:
            raise TrajectoryFormatError(f"{path}:{lineno}: not a number ({e})") from e
        if not all(np.isfinite(vals)):
            raise TrajectoryFormatError(f"{path}:{lineno}: NaN or infinite value")
        rows.append(vals)
    if not rows:
        raise TrajectoryFormatError(f"{path}: no poses in file")
    return np.asarray(rows, dtype=np.float64)


def read_tum(path: str | Path) -> Trajectory:
    """Read a TUM file (`t tx ty tz qx qy qz qw`, camera-to-world)."""
    path = Path(path)
    rows = _parse_rows(path, 8)
    try:
        return Trajectory(rows[:, 0], tum_rows_to_poses(rows[:, 1:]))
    except ValueError as e:
        raise TrajectoryFormatError(f"{path}: {e}") from e


def format_tum(traj: Trajectory) -> str:
    rows = poses_to_tum_rows(traj.poses)
    return "".join(f"{t:.6f} " + " ".join(f"{v:.9g}" for v in row) + "\n" for t, row in zip(traj.t, rows, strict=True))


def write_tum(path: str | Path, traj: Trajectory) -> None:
    """Write a TUM file atomically (temporary name, then rename)."""
    atomic_write_text(Path(path), format_tum(traj))


def read_kitti(path: str | Path, times: np.ndarray | str | Path | None = None) -> Trajectory:
    """Read a KITTI pose file (12 numbers per line: row-major 3×4 [R|t], camera-to-world).

    `times` is an array or a `times.txt` path; without it the row index is used as time (frames at 1 Hz).
    """
    path = Path(path)
    rows = _parse_rows(path, 12)
    poses = np.tile(np.eye(4), (len(rows), 1, 1))
    poses[:, :3, :4] = rows.reshape(-1, 3, 4)
    if times is None:
        t = np.arange(len(rows), dtype=np.float64)
    elif isinstance(times, str | Path):
        t = _parse_rows(Path(times), 1)[:, 0]
    else:
        t = np.asarray(times, dtype=np.float64)
    if len(t) != len(rows):
        raise TrajectoryFormatError(f"{path}: {len(rows)} poses but {len(t)} timestamps")
    try:
        return Trajectory(t, poses)
    except ValueError as e:
        raise TrajectoryFormatError(f"{path}: {e}") from e


def write_kitti(path: str | Path, traj: Trajectory) -> None:
    """Write a KITTI pose file atomically (times are not part of the format)."""
    lines = "".join(" ".join(f"{v:.9e}" for v in p[:3, :4].reshape(-1)) + "\n" for p in traj.poses)
    atomic_write_text(Path(path), lines)


def read_trajectory(path: str | Path, times: np.ndarray | str | Path | None = None) -> Trajectory:
    """Read a TUM or KITTI file, telling them apart by the number of columns (8 or 12)."""
    path = Path(path)
    try:
        first = next((ln for ln in path.read_text().splitlines() if ln.strip() and not ln.lstrip().startswith("#")), "")
    except OSError as e:
        raise TrajectoryFormatError(f"{path}: cannot read: {e.strerror or e}") from e
    n = len(first.replace(",", " ").split())
    if n == 8:
        return read_tum(path)
    if n == 12:
        return read_kitti(path, times)
    raise TrajectoryFormatError(f"{path}: neither TUM (8 columns) nor KITTI (12 columns): found {n} columns")
