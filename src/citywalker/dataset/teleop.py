"""The reference project's public teleop benchmark (quadruped in New York, 1 Hz records) → a citywalker dataset.

Input layout:
```
<teleop>/pose_label/pose_traj_XX.txt   three lines per record:
    1. GPS CSV: timestamp, lat, lon, accuracy, altitude, …
    2. id tx ty tz rx ry rz img_idx     LiDAR-SLAM pose (rotation vector), LiDAR frame: forward = −x, z up
    3. six 0/1 flags: crowd, person_close_by, turn, action_target_mismatch, crossing, other
<teleop>/obs/traj_XX/forward_NNNN.jpg  the webcam image of a record (NNNN = img_idx)
```
(values separated by commas or spaces). Trajectories 01–08 are the fine-tuning split, 09 validation, 10–18 test.

Output: one expert clip `traj_XX` per file: `poses/` camera-to-world in OpenCV camera axes (camera x = LiDAR +y
(right), y = LiDAR −z (down), z = LiDAR −x (forward)), one row per record at t = record index (s, 1 Hz);
`gps/` the fixes at the same times (the dataset's `geo_reference` is the first fix); `images/traj_XX/`
links to the record images in record order with `times.txt`, so `citywalker.video` finds each record's image;
`meta.scenario_flags` the flags per row in citywalker's order (Turn, Crossing, Detour, Proximity, Crowd, Other).
Evaluating like the paper: `citywalker eval-sets OUT --set history_source=gps --set gps_heading=fixes --set stride=1`.
"""

from __future__ import annotations

import os
import re
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from citywalker.atomic import atomic_write_text
from citywalker.dataset.evalset import SCENARIOS
from citywalker.dataset.format import ClipRecord, DatasetError, DatasetInfo, DatasetWriter
from citywalker.dataset.gps import format_gps
from citywalker.geometry import make_pose, rotvec_to_rot
from citywalker.trajectory import Trajectory

TELEOP_FLAGS = ("crowd", "person_close_by", "turn", "action_target_mismatch", "crossing", "other")
# citywalker's order (SCENARIOS) taken from the teleop order
OURS_FROM_TELEOP = [
    TELEOP_FLAGS.index(n) for n in ("turn", "crossing", "action_target_mismatch", "person_close_by", "crowd", "other")
]
FLAG_SOURCE = "teleop labels (reference project)"
RECORD_RATE_HZ = 1.0
# LiDAR ← camera rotation: columns are the camera's x (right), y (down), z (forward) in LiDAR axes
LIDAR_FROM_CAMERA = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
FILE_RE = re.compile(r"^pose_traj_(\d+)\.txt$")


def teleop_split(number: int) -> str:
    """The reference's split of trajectory XX: 01–08 train (fine-tuning), 09 val, 10–18 test; others train."""
    return "val" if number == 9 else "test" if 10 <= number <= 18 else "train"


@dataclass
class TeleopTrajectory:
    """One pose_traj_XX.txt. gps (N, 4): timestamp, lat, lon, accuracy; lidar_poses (N, 4, 4) LiDAR-to-world;
    img_idx (N,) int; flags (N, 6) bool in the teleop order (TELEOP_FLAGS)."""

    number: int
    gps: np.ndarray
    lidar_poses: np.ndarray
    img_idx: np.ndarray
    flags: np.ndarray

    def __len__(self) -> int:
        return len(self.img_idx)

    def camera_poses(self) -> np.ndarray:
        """(N, 4, 4) camera-to-world poses in OpenCV camera axes."""
        return self.lidar_poses @ make_pose(LIDAR_FROM_CAMERA, np.zeros(3))

    def flags_ours(self) -> np.ndarray:
        """(N, 6) bool in SCENARIOS order."""
        return self.flags[:, OURS_FROM_TELEOP]


def _numbers(line: str, path: Path, lineno: int, n: int | None, what: str) -> list[str]:
    parts = [p for p in re.split(r"[,\s]+", line.strip()) if p]
    if n is not None and len(parts) != n:
        raise DatasetError(f"{path}:{lineno}: {what} needs {n} values, found {len(parts)}")
    return parts


def read_teleop_trajectory(path: str | Path) -> TeleopTrajectory:
    """Parse one `pose_traj_XX.txt` (three lines per record); errors name the file and line."""
    path = Path(path)
    m = FILE_RE.match(path.name)
    if not m:
        raise DatasetError(f"{path}: expected a file named pose_traj_XX.txt")
    try:
        lines = [ln for ln in path.read_text().splitlines()]
    except OSError as e:
        raise DatasetError(f"{path}: cannot read: {e.strerror or e}") from e
    while lines and not lines[-1].strip():
        lines.pop()
    if not lines or len(lines) % 3:
        raise DatasetError(f"{path}: {len(lines)} lines; expected three per record (GPS, pose, flags)")
    gps, poses, img, flags = [], [], [], []
    for i in range(0, len(lines), 3):
        g = [p.strip() for p in lines[i].split(",")]
        if len(g) < 5:
            raise DatasetError(f"{path}:{i + 1}: GPS line needs timestamp, lat, lon, accuracy, altitude")
        p = _numbers(lines[i + 1], path, i + 2, 8, "pose line (id tx ty tz rx ry rz img_idx)")
        f = _numbers(lines[i + 2], path, i + 3, 6, "flag line")
        try:
            ts = float(g[0]) if re.fullmatch(r"[-+0-9.eE]+", g[0]) else np.nan
            lat, lon, acc = float(g[1]), float(g[2]), float(g[3])
            vals = [float(v) for v in p]
            fl = [int(float(v)) for v in f]
        except ValueError as e:
            raise DatasetError(f"{path}:{i + 1}-{i + 3}: not a number ({e})") from e
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            raise DatasetError(f"{path}:{i + 1}: latitude/longitude out of range ({lat}, {lon})")
        if any(v not in (0, 1) for v in fl):
            raise DatasetError(f"{path}:{i + 3}: flags must be 0 or 1, got {f}")
        if not np.isfinite(vals).all():
            raise DatasetError(f"{path}:{i + 2}: NaN or infinite pose value")
        gps.append([ts, lat, lon, acc])
        poses.append(make_pose(rotvec_to_rot(np.array(vals[4:7])), np.array(vals[1:4])))
        img.append(int(vals[7]))
        flags.append(fl)
    return TeleopTrajectory(
        number=int(m.group(1)),
        gps=np.asarray(gps),
        lidar_poses=np.asarray(poses),
        img_idx=np.asarray(img, dtype=np.int64),
        flags=np.asarray(flags, dtype=bool),
    )


def _link_images(src_dir: Path, img_idx: np.ndarray, times: np.ndarray, out_dir: Path, copy: bool) -> tuple[int, int]:
    """Link (or copy) the records' images into `out_dir` in record order with `times.txt`; returns (w, h)."""
    import cv2

    out_dir.mkdir(parents=True, exist_ok=True)
    first = None
    for k, idx in enumerate(img_idx):
        src = src_dir / f"forward_{int(idx):04d}.jpg"
        if not src.is_file():
            raise DatasetError(f"{src}: image of record {k} missing")
        dst = out_dir / f"{k:06d}.jpg"
        if dst.is_symlink() or dst.exists():
            dst.unlink()
        if copy:
            shutil.copyfile(src, dst)
        else:
            try:
                os.symlink(src.resolve(), dst)
            except OSError:
                shutil.copyfile(src, dst)
        if first is None:
            first = src
    img = cv2.imread(str(first))
    if img is None:
        raise DatasetError(f"{first}: unreadable image")
    atomic_write_text(out_dir / "times.txt", "".join(f"{t:.6f}\n" for t in times))
    return img.shape[1], img.shape[0]


def import_teleop(teleop: str | Path, out: str | Path, copy: bool = False) -> str:
    """Convert a teleop folder into a dataset at `out` (resumable: finished trajectories are skipped).

    Returns a one-line summary.
    """
    teleop, out = Path(teleop), Path(out)
    files = sorted((teleop / "pose_label").glob("pose_traj_*.txt"))
    files = [f for f in files if FILE_RE.match(f.name)]
    if not files:
        raise DatasetError(f"{teleop / 'pose_label'}: no pose_traj_XX.txt files")
    trajs = [read_teleop_trajectory(f) for f in files]
    first = next(t for t in trajs if len(t))
    info = DatasetInfo(
        kind="expert",
        pose_rate_hz=RECORD_RATE_HZ,
        label_rate_hz=RECORD_RATE_HZ,
        geo_reference=[float(first.gps[0, 1]), float(first.gps[0, 2])],
        config={"import": "teleop", "source": str(teleop.resolve())},
    )
    writer = DatasetWriter(out, info)
    splits: dict[str, int] = {"train": 0, "val": 0, "test": 0}
    records = 0
    for f, tr in zip(files, trajs, strict=True):
        cid = f"traj_{tr.number:02d}"
        split = teleop_split(tr.number)
        splits[split] += 1
        records += len(tr)
        if writer.is_done(cid):
            continue
        if len(tr) < 2:
            raise DatasetError(f"{f}: fewer than two records")
        times = np.arange(len(tr)) / RECORD_RATE_HZ
        w, h = _link_images(teleop / "obs" / cid, tr.img_idx, times, out / "images" / cid, copy)
        gps_rows = np.column_stack([times, tr.gps[:, 1], tr.gps[:, 2], tr.gps[:, 3]])
        meta = {
            "producer": {"name": "teleop-import", "file": str(f.resolve()), "pose": "LiDAR SLAM"},
            "segments": [{"start": 0, "stop": len(tr), "end_reason": "end"}],
            "scenario_flags": {"order": list(SCENARIOS), "source": FLAG_SOURCE, "rows": tr.flags_ours().tolist()},
            "img_idx": tr.img_idx.tolist(),
        }
        rec = ClipRecord(
            id=cid,
            source=f"images/{cid}",
            t_start=0.0,
            t_end=float(times[-1] + 1.0 / RECORD_RATE_HZ),
            width=w,
            height=h,
            fps=RECORD_RATE_HZ,
            kind="expert",
            split=split,  # type: ignore[arg-type]
            counts={"records": len(tr)},
        )
        writer.write_clip(rec, Trajectory(times, tr.camera_poses()), meta, extra_files={"gps": format_gps(gps_rows)})
    hours = records / RECORD_RATE_HZ / 3600
    return (
        f"{len(trajs)} trajectories ({splits['train']} train, {splits['val']} val, {splits['test']} test), "
        f"{records} records ({hours:.2f} h)"
    )
