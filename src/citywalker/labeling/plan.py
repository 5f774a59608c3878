"""Clip planning: cut each source into fixed-length clips by timestamps (no re-encoding).

Clips are the unit of parallel work and of resume. A clip covers [t_start, t_end) in source seconds; a tail
shorter than `min_clip_s` joins the clip before it. Clip ids are `<source-stem>_<index:03d>`; two sources with
the same stem get a short hash of their path appended to the stem.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass
from pathlib import Path

from citywalker.config import ConfigError
from citywalker.video import SourceInfo, VideoError, probe


@dataclass
class ClipTask:
    """One clip to label. `error` is set (and `info` None) when the source could not be probed."""

    id: str
    source: Path
    t_start: float
    t_end: float
    info: SourceInfo | None = None
    error: str | None = None

    @property
    def seconds(self) -> float:
        return max(self.t_end - self.t_start, 0.0)


def clip_spans(t_start: float, t_end: float, clip_s: float, min_clip_s: float) -> list[tuple[float, float]]:
    """[t_start, t_end) cut into pieces of `clip_s` seconds; a last piece shorter than `min_clip_s` is merged."""
    if clip_s <= 0:
        raise ConfigError(f"clip length must be positive, got {clip_s}")
    spans = []
    a = t_start
    while a < t_end - 1e-9:
        spans.append((a, min(a + clip_s, t_end)))
        a += clip_s
    if len(spans) > 1 and spans[-1][1] - spans[-1][0] < min_clip_s:
        last = spans.pop()
        spans[-1] = (spans[-1][0], last[1])
    return spans


def source_stems(sources: list[Path]) -> dict[Path, str]:
    """A clip-id stem per source, unique across the job."""
    stems = {s: _clean(s.stem if s.is_file() or s.suffix else s.name) for s in sources}
    counts: dict[str, int] = {}
    for v in stems.values():
        counts[v] = counts.get(v, 0) + 1
    for s, v in stems.items():
        if counts[v] > 1:
            stems[s] = f"{v}-{hashlib.sha1(str(s.resolve()).encode()).hexdigest()[:6]}"
    return stems


def plan_clips(sources: list[str | Path], clip_s: float = 120.0, min_clip_s: float = 5.0) -> list[ClipTask]:
    """Probe every source and cut it into clips; unusable sources become one task carrying the error."""
    paths = [Path(s) for s in sources]
    stems = source_stems(paths)
    tasks: list[ClipTask] = []
    for p in paths:
        try:
            info = probe(p)
        except VideoError as e:
            tasks.append(ClipTask(f"{stems[p]}_000", p, 0.0, 0.0, None, str(e)))
            continue
        for i, (a, b) in enumerate(clip_spans(info.t_start, info.t_end, clip_s, min_clip_s)):
            tasks.append(ClipTask(f"{stems[p]}_{i:03d}", p, a, b, info))
    return tasks


def _clean(stem: str) -> str:
    s = re.sub(r"[^A-Za-z0-9_.-]+", "-", stem).strip("-.") or "source"
    return s if s[0].isalnum() else "s" + s
