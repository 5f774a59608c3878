"""Ground-truth "detections" from a recorded dataset's `annotations/<clip>.jsonl` (the simulator writes them).

Each pose row has one JSON object (docs/dataset-format.md): persons and traffic lights in view with pixel boxes,
and, where the recorder knows it, `crossing` (the agent is on or at a street crossing). Every object is certain
(score 1). Crossing is that flag when present, else "a traffic light is in view" (the paper's rule). This is the
truth the detector-accuracy bench measures the image detectors against.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from citywalker.evaluation.detectors.base import (
    PERSONS_AND_LIGHTS,
    UNKNOWN_STATE,
    Detections,
    Detector,
    DetectorError,
    register_detector,
)

TIME_TOLERANCE = 1e-3  # seconds: sample times are pose-row times, written with microsecond precision


@register_detector("annotations")
class AnnotationLabeller(Detector):
    name = "annotations"
    labels = PERSONS_AND_LIGHTS
    limits = "ground truth from the recorder's annotations (simulator): every person and light in view, no misses"
    needs_frames = False

    @dataclass
    class Config:
        min_height_px: float = 0.0
        """persons and lights whose box is shorter than this count as not in view (a detector's resolution)"""

        def __post_init__(self) -> None:
            if self.min_height_px < 0:
                raise ValueError("annotations: min_height_px must be ≥ 0")

    def __init__(self, config: Config | None = None):
        self.config = config or self.Config()

    def detect(self, frame: np.ndarray) -> Detections:
        raise DetectorError("the annotations labeller reads annotations/<clip>.jsonl, not pixels: use detect_clip")

    def detect_clip(self, dataset, clip_id: str, times: Sequence[float]) -> list[Detections]:
        path = dataset.path("annotations", clip_id)
        if not path.exists():
            raise DetectorError(f"{path}: no annotations for clip {clip_id!r} (only recorded sim data has them)")
        rec = dataset.record(clip_id)
        rows = read_annotations(path)
        row_t = np.array([r["t"] for r in rows], dtype=np.float64)
        order = np.argsort(row_t, kind="stable")
        row_t = row_t[order]
        out = []
        for t in times:
            i = int(np.searchsorted(row_t, t))
            best = min((j for j in (i - 1, i) if 0 <= j < len(row_t)), key=lambda j: abs(row_t[j] - t), default=None)
            if best is None or abs(row_t[best] - t) > TIME_TOLERANCE:
                raise DetectorError(f"{path}: no annotation row at t = {t:.6f} s")
            where = f"{path} t={t:.3f}"
            out.append(to_detections(rows[order[best]], rec.width, rec.height, where, self.config.min_height_px))
        return out


def read_annotations(path) -> list[dict]:
    rows = []
    for lineno, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
            float(row["t"])
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
            raise DetectorError(f"{path}:{lineno}: not an annotation row with a time `t`: {e}") from e
        rows.append(row)
    return rows


def _boxes(items: list, where: str, min_height: float) -> tuple[np.ndarray, list]:
    """The boxes (K, 4) at least `min_height` tall, and their items."""
    items = [it for it in items if it.get("box") is not None]
    arr = np.asarray([it["box"] for it in items], dtype=np.float64).reshape(-1, 4)
    if len(arr) and not np.all(arr[:, 2:] >= arr[:, :2]):
        raise DetectorError(f"{where}: boxes must be [x0, y0, x1, y1] with x1 ≥ x0 and y1 ≥ y0")
    keep = arr[:, 3] - arr[:, 1] >= min_height
    return arr[keep], [it for it, k in zip(items, keep, strict=True) if k]


def to_detections(
    row: dict, width: int, height: int, where: str = "annotation", min_height_px: float = 0.0
) -> Detections:
    """One annotation row → Detections (score 1 each), keeping boxes at least `min_height_px` tall."""
    persons, _ = _boxes(row.get("persons") or [], where, min_height_px)
    lights, items = _boxes(row.get("lights") or [], where, min_height_px)
    crossing = row.get("crossing")
    return Detections(
        width,
        height,
        persons,
        np.ones(len(persons)),
        lights,
        np.ones(len(lights)),
        crossing=None if crossing is None else bool(crossing),
        light_states=[it.get("state", UNKNOWN_STATE) for it in items],
    )
