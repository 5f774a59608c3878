"""The on-disk dataset format (docs/dataset-format.md): one folder of clips with poses, metadata and features.

```
<root>/dataset.json            DatasetInfo: format version, creator, rates, defaults
<root>/clips.jsonl             one ClipRecord a line
<root>/poses/<clip>.tum        camera-to-world poses, t = seconds in the source video; segments in meta
<root>/meta/<clip>.json        VO backend, parameters, segments, quality statistics
<root>/gt/<clip>.tum           ground truth when known
<root>/gps/<clip>.csv          GPS fixes when known (t, lat, lon, accuracy)
<root>/annotations/<clip>.jsonl  per-frame annotations when known (persons, traffic lights)
<root>/features/<key>/<clip>.npy float16 [T, D], one row per pose row
```
Readers refuse format versions they do not know. Writers rename every file into place, and a clip counts as
done only when its record says `ok` and all its files exist.
"""

from __future__ import annotations

import dataclasses
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from citywalker import __version__
from citywalker.atomic import atomic_write_json, atomic_write_text
from citywalker.camera import Intrinsics
from citywalker.config import ConfigError, from_dict, git_revision, to_dict
from citywalker.errors import CitywalkerError
from citywalker.trajectory import Segment, Trajectory, read_tum, write_tum

FORMAT_VERSION = 1
CLIP_ID_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


class DatasetError(CitywalkerError, ValueError):
    """A dataset folder that cannot be read; the message names the file and the problem."""


@dataclass
class DatasetInfo:
    """Contents of dataset.json."""

    format_version: int = FORMAT_VERSION
    creator: str = f"citywalker {__version__}"
    git_revision: str | None = None
    kind: Literal["web", "expert", "sim", "mixed"] = "web"
    pose_rate_hz: float = 5.0
    label_rate_hz: float = 1.0
    geo_reference: list[float] | None = None  # [lat, lon] of local metres (0, 0), when known
    config: dict[str, Any] = field(default_factory=dict)  # the resolved config of the job that made it


@dataclass
class ClipRecord:
    """One line of clips.jsonl. Times are seconds in the source video."""

    id: str
    source: str  # path (absolute, or relative to the dataset root) or URL of the video / image folder
    t_start: float
    t_end: float
    width: int
    height: int
    fps: float
    intrinsics: Intrinsics | None = None
    kind: Literal["web", "expert", "sim"] = "web"
    split: Literal["train", "val", "test"] = "train"
    status: Literal["ok", "failed"] = "ok"
    error: str | None = None
    counts: dict[str, Any] = field(default_factory=dict)  # frames, poses, segments, ...

    def validate(self) -> None:
        if not CLIP_ID_RE.match(self.id):
            raise ValueError(f"clip id {self.id!r} must be letters, digits, '_', '-', '.'")


class Dataset:
    """Read access to a dataset folder."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        info_path = self.root / "dataset.json"
        if not info_path.exists():
            raise DatasetError(f"{info_path}: missing (not a citywalker dataset)")
        try:
            raw = json.loads(info_path.read_text())
        except json.JSONDecodeError as e:
            raise DatasetError(f"{info_path}: not valid JSON: {e}") from e
        version = raw.get("format_version")
        if version != FORMAT_VERSION:
            raise DatasetError(
                f"{info_path}: format version {version!r} is not supported (this citywalker reads {FORMAT_VERSION})"
            )
        try:
            self.info: DatasetInfo = from_dict(DatasetInfo, raw, str(info_path))
        except ConfigError as e:
            raise DatasetError(str(e)) from e
        self._records = read_clip_records(self.root / "clips.jsonl")

    # -- clips
    def records(self, status: str | None = "ok", split: str | None = None) -> list[ClipRecord]:
        return [
            r
            for r in self._records.values()
            if (status is None or r.status == status) and (split is None or r.split == split)
        ]

    def record(self, clip_id: str) -> ClipRecord:
        try:
            return self._records[clip_id]
        except KeyError:
            raise DatasetError(f"{self.root}: no clip {clip_id!r}") from None

    def source_path(self, clip_id: str) -> Path:
        """The clip's source as a path; relative sources are resolved against the dataset root."""
        p = Path(self.record(clip_id).source)
        return p if p.is_absolute() else self.root / p

    # -- per-clip files
    def path(self, kind: str, clip_id: str) -> Path:
        return clip_path(self.root, kind, clip_id)

    def poses(self, clip_id: str) -> Trajectory:
        return read_tum(self.path("poses", clip_id))

    def gt(self, clip_id: str) -> Trajectory | None:
        p = self.path("gt", clip_id)
        return read_tum(p) if p.exists() else None

    def meta(self, clip_id: str) -> dict[str, Any]:
        p = self.path("meta", clip_id)
        try:
            return json.loads(p.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise DatasetError(f"{p}: cannot read clip metadata: {e}") from e

    def segments(self, clip_id: str) -> list[Segment]:
        """The clip's segments; a clip without a `segments` entry is one segment over all rows."""
        meta = self.meta(clip_id)
        if "segments" in meta:
            return [Segment(**{k: s[k] for k in ("start", "stop", "end_reason") if k in s}) for s in meta["segments"]]
        return [Segment(0, len(self.poses(clip_id)))]

    def segment_trajectories(self, clip_id: str) -> list[Trajectory]:
        traj = self.poses(clip_id)
        return [traj.slice(s.start, s.stop) for s in self.segments(clip_id)]

    def features(self, key: str, clip_id: str, mmap: bool = True) -> np.ndarray:
        p = self.root / "features" / key / f"{clip_id}.npy"
        if not p.exists():
            raise DatasetError(f"{p}: no cached features (run `citywalker features {self.root}`)")
        return np.load(p, mmap_mode="r" if mmap else None)


def clip_path(root: str | Path, kind: str, clip_id: str) -> Path:
    ext = {"poses": "tum", "gt": "tum", "meta": "json", "gps": "csv", "annotations": "jsonl"}[kind]
    return Path(root) / kind / f"{clip_id}.{ext}"


def read_clip_records(path: Path) -> dict[str, ClipRecord]:
    out: dict[str, ClipRecord] = {}
    if not path.exists():
        return out
    for lineno, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            rec = from_dict(ClipRecord, json.loads(line), f"{path}:{lineno}")
        except json.JSONDecodeError as e:
            raise DatasetError(f"{path}:{lineno}: not valid JSON: {e}") from e
        except ConfigError as e:
            raise DatasetError(str(e)) from e
        out[rec.id] = rec
    return out


class DatasetWriter:
    """Creates or extends a dataset folder. Single writer: run it in the process that owns the job."""

    def __init__(self, root: str | Path, info: DatasetInfo | None = None):
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        info_path = self.root / "dataset.json"
        if info_path.exists():
            self.info = Dataset(self.root).info
        else:
            self.info = info or DatasetInfo()
            if self.info.git_revision is None:
                self.info.git_revision = git_revision()
            atomic_write_json(info_path, to_dict(self.info))
        self._records = read_clip_records(self.root / "clips.jsonl")

    def record(self, clip_id: str) -> ClipRecord | None:
        """The clip's current record, or None when it has none yet."""
        return self._records.get(clip_id)

    def is_done(self, clip_id: str) -> bool:
        """A clip is done when its record is `ok` and its pose and meta files exist, or its record is `failed`."""
        rec = self._records.get(clip_id)
        if rec is None:
            return False
        if rec.status == "failed":
            return True
        return all(clip_path(self.root, k, clip_id).exists() for k in ("poses", "meta"))

    def write_clip(
        self,
        record: ClipRecord,
        poses: Trajectory | None = None,
        meta: dict[str, Any] | None = None,
        gt: Trajectory | None = None,
        extra_files: dict[str, str] | None = None,
    ) -> None:
        """Write a clip's files, each renamed into place, and its record last (so the record means done).

        `extra_files` maps a kind (`gps`, `annotations`) to its text content.
        """
        if record.status == "ok":
            if poses is None or meta is None:
                raise ValueError(f"clip {record.id}: an ok clip needs poses and meta")
            write_tum(clip_path(self.root, "poses", record.id), poses)
            atomic_write_json(clip_path(self.root, "meta", record.id), meta)
            if gt is not None:
                write_tum(clip_path(self.root, "gt", record.id), gt)
            for kind, text in (extra_files or {}).items():
                atomic_write_text(clip_path(self.root, kind, record.id), text)
        self._records[record.id] = record
        self._flush()

    def _flush(self) -> None:
        lines = [json.dumps(to_dict(r)) for r in sorted(self._records.values(), key=lambda r: r.id)]
        atomic_write_text(self.root / "clips.jsonl", "".join(ln + "\n" for ln in lines))


def record_to_dict(rec: ClipRecord) -> dict[str, Any]:
    return dataclasses.asdict(rec)
