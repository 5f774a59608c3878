"""Label one clip: sample its frames at the pose rate, run the VO backend, and return everything to write.

Runs in a worker process (or a Ray task) and writes nothing: the parent process owns the dataset and renames the
clip's files into place, so a killed worker never leaves a half clip.
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from citywalker import __version__
from citywalker.camera import Intrinsics
from citywalker.config import to_dict
from citywalker.dataset.format import ClipRecord
from citywalker.labeling.plan import ClipTask
from citywalker.odometry import ClipSpan, build_backend, working_size
from citywalker.trajectory import Trajectory
from citywalker.video import SourceInfo, VideoError, crop_bars, sample_frames

_BACKENDS: dict[tuple, Any] = {}  # one backend per process and parameter set, built once


@dataclass
class ClipOutcome:
    """What the parent writes for one clip; `poses` is None for a failed clip."""

    record: ClipRecord
    poses: Trajectory | None = None
    meta: dict[str, Any] | None = None
    frames: int = 0
    wall_s: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass
class LabelSettings:
    """Per-job settings a worker needs (picklable)."""

    backend: str
    backend_params: dict[str, Any]
    pose_rate_hz: float
    intrinsics: Intrinsics | None
    kind: str = "web"
    calibrate: str = "auto"  # auto | always | never (`LabelConfig.calibrate`)
    intrinsics_distortion: bool = False  # `intrinsics` states the lens distortion
    decoder_threads: int = 1
    opencv_threads: int = 1  # one worker per core: no nested thread pools


def _backend(s: LabelSettings):
    key = (s.backend, tuple(sorted((k, repr(v)) for k, v in s.backend_params.items())))
    if key not in _BACKENDS:
        _BACKENDS[key] = build_backend(s.backend, **s.backend_params)
    return _BACKENDS[key]


def label_clip(task: ClipTask, s: LabelSettings) -> ClipOutcome:
    """Label one planned clip; any failure becomes a failed record with a one-line reason."""
    import cv2

    cv2.setNumThreads(s.opencv_threads)
    t0 = time.perf_counter()
    c0 = time.process_time()
    info = task.info
    base = dict(id=task.id, source=str(task.source), t_start=task.t_start, t_end=task.t_end, kind=s.kind)
    if info is None:
        return _failed(ClipRecord(**base, width=0, height=0, fps=0.0), task.error or "unreadable source", t0)
    base["source"] = str(info.path.resolve())
    k_src, k_origin = info.camera(s.intrinsics)
    stated = info.stated(s.intrinsics, s.intrinsics_distortion)
    free = unknowns(s.calibrate, stated)
    record = ClipRecord(**base, width=info.width, height=info.height, fps=round(info.fps, 6), intrinsics=k_src)
    box = None
    try:
        backend = _backend(s)
        size = working_size(info.width, info.height, backend.max_width)
        counter = _Counter()
        frames: Iterator[tuple[float, np.ndarray]] = iter(())
        if backend.needs_frames:
            sampled = sample_frames(
                info,
                s.pose_rate_hz,
                task.t_start,
                task.t_end,
                gray=backend.gray,
                size=None if size == (info.width, info.height) else size,
                threads=s.decoder_threads,
            )
            frames, box = crop_bars(counter.wrap(sampled))
        view = _View(info, size, box)
        if box is not None and k_origin.startswith("default"):  # the paper's camera, for the picture
            k_src = view.to_source(Intrinsics.default_for(*view.picture))
            record.intrinsics = k_src
        k = view.to_working(k_src)
        result = backend.run(frames, k, ClipSpan(task.id, info.path, task.t_start, task.t_end, free))
    except (VideoError, ValueError, FileNotFoundError, RuntimeError) as e:
        return _failed(record, _one_line(e), t0)
    except Exception as e:  # a backend bug must not stop the other clips
        return _failed(record, f"{type(e).__name__}: {_one_line(e)} ({_where(e)})", t0)
    traj, segments = result.trajectory()
    n_frames = counter.n if backend.needs_frames else 0
    if traj is None:
        why = result.stats.get("reason") or (
            f"only {n_frames} frame(s) at {s.pose_rate_hz:g} Hz: too short to track"
            if backend.needs_frames and n_frames < 2
            else "tracking never started (no parallax or too few features)"
        )
        return _failed(record, why, t0, n_frames)
    seg_dicts = [
        {**to_dict(g), "t_start": float(traj.t[g.start]), "t_end": float(traj.t[g.stop - 1])} for g in segments
    ]
    record.counts = {"frames": n_frames, "poses": len(traj), "segments": len(segments)}
    calibration = result.stats.get("calibration")
    final = view.to_source(Intrinsics(**calibration["camera"])) if calibration else k_src
    record.intrinsics = final
    meta = {
        "producer": {"backend": s.backend, "params": backend.params(), "citywalker": __version__},
        "pose_rate_hz": s.pose_rate_hz,
        "intrinsics_origin": k_origin,
        "camera": camera_meta(final, k_origin, stated, free, calibration) | {"calibrate": s.calibrate},
        "working_size": list(size),
        "working_intrinsics": to_dict(k),
        "picture": None if box is None else {"box_working": list(box), "box_source": view.box_source()},
        "segments": seg_dicts,
        "quality": result.stats,
        "timing": {"wall_s": round(time.perf_counter() - t0, 3), "cpu_s": round(time.process_time() - c0, 3)},
    }
    return ClipOutcome(record, traj, meta, n_frames, time.perf_counter() - t0)


INTRINSICS = ("f", "k1", "k2", "k3")  # what a self-calibration may estimate: focal length, radial terms


def unknowns(mode: str, stated: set[str]) -> tuple[str, ...]:
    """The intrinsics to estimate from the images: with "auto" what the source does not state (the focal length
    when no calibration was found, the radial terms unless a file or flag gives them), "always" all, "never"
    none."""
    if mode == "never":
        return ()
    if mode == "always":
        return INTRINSICS
    return (() if "focal" in stated else ("f",)) + (() if "distortion" in stated else INTRINSICS[1:])


def camera_meta(
    final: Intrinsics, origin: str, stated: set[str], free: tuple[str, ...], calibration: dict[str, Any] | None
) -> dict[str, Any]:
    """The clip's camera (`final`, source pixels) as labelled, and per intrinsic how it was obtained: "given" (a
    flag or calibration file), "estimated" (from the images, with its std and confidence) or "fallback" (the
    default, or the given value where the images could not tell)."""
    params: dict[str, dict[str, Any]] = {}
    found = (calibration or {}).get("params", {})
    for p in INTRINSICS:
        given = ("focal" if p == "f" else "distortion") in stated
        value = final.fx if p == "f" else getattr(final, p)
        if p in found:
            est = found[p]
            std = est["std"] * value if p == "f" else est["std"]  # a focal length's std is relative
            params[p] = {"value": value, "std": std, "confidence": est["confidence"], "origin": est["origin"]}
        else:
            params[p] = {"value": value, "origin": "given" if given else "fallback"}
        if p in free and p not in found:
            params[p]["note"] = "the VO backend does not estimate intrinsics"
    return {**to_dict(final), "origin": origin, "estimated": list(free), "params": params}


@dataclass
class _View:
    """How the frames a backend sees relate to the source's: scaled to `size`, then cut to `box` (working
    pixels, None: whole)."""

    info: SourceInfo
    size: tuple[int, int]
    box: tuple[int, int, int, int] | None

    @property
    def source(self) -> tuple[int, int]:
        return self.info.width, self.info.height

    @property
    def picture(self) -> tuple[int, int]:
        """The picture's size in working pixels."""
        return self.size if self.box is None else (self.box[2] - self.box[0], self.box[3] - self.box[1])

    def box_source(self) -> list[int]:
        sx, sy = self.source[0] / self.size[0], self.source[1] / self.size[1]
        x0, y0, x1, y1 = self.box or (0, 0, *self.size)
        return [round(x0 * sx), round(y0 * sy), round(x1 * sx), round(y1 * sy)]

    def to_working(self, k: Intrinsics) -> Intrinsics:
        """A camera in source pixels → the same in the pixels the backend sees."""
        k = k.scaled(self.source, self.size)
        return k if self.box is None else k.shifted(self.box[0], self.box[1])

    def to_source(self, k: Intrinsics) -> Intrinsics:
        """A camera in the pixels the backend sees → the same in source pixels."""
        if self.box is not None:
            k = k.shifted(-self.box[0], -self.box[1])
        return k.scaled(self.size, self.source)


class _Counter:
    def __init__(self) -> None:
        self.n = 0

    def wrap(self, it):
        for item in it:
            self.n += 1
            yield item


def _failed(record: ClipRecord, error: str, t0: float, frames: int = 0) -> ClipOutcome:
    record.status = "failed"
    record.error = error
    record.counts = {"frames": frames}
    return ClipOutcome(record, frames=frames, wall_s=time.perf_counter() - t0)


def _one_line(e: BaseException) -> str:
    return " ".join(str(e).split()) or type(e).__name__


def _where(e: BaseException) -> str:
    tb = traceback.extract_tb(e.__traceback__)
    return f"{tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno}" if tb else "?"
