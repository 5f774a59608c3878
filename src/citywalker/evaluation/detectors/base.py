"""The detector interface and its registry: persons and traffic lights per frame, for scenario labelling.

Contract: `detector.detect(frame)` takes one RGB uint8 frame (H, W, 3) and returns `Detections` (pixel boxes
x0, y0, x1, y1 with x right, y down, and a score each). `detect_clip(dataset, clip_id, times)` returns one
`Detections` per requested time (seconds in the clip's source); image detectors decode the frames, the
`annotations` labeller reads the simulator's ground truth instead. `labels` says which classes a backend can see
at all, so a scenario it cannot label is reported as not labelled rather than as absent. Detectors are built
once and reused; optional dependencies are checked when one is built, with a message naming what to install.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from citywalker.config import to_dict
from citywalker.errors import CitywalkerError
from citywalker.registry import Registry

PERSON = "person"
TRAFFIC_LIGHT = "traffic_light"
PERSONS_AND_LIGHTS = frozenset({PERSON, TRAFFIC_LIGHT})
LIGHT_STATES = ("red", "yellow", "green")
UNKNOWN_STATE = "unknown"


class DetectorError(CitywalkerError, RuntimeError):
    """A detector that cannot be built or run here (missing package, weights or model file, bad option)."""


@dataclass
class Detections:
    """Objects in one frame: boxes (K, 4) float pixels x0, y0, x1, y1 and scores (K,), per class.

    `crossing` is set only by ground-truth labellers that know whether the agent is at a street crossing.
    `light_states` (K,) says what each light shows — `red`, `yellow`, `green`, or `unknown` from detectors that
    find lights but not their state.
    """

    width: int
    height: int
    person_boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    person_scores: np.ndarray = field(default_factory=lambda: np.zeros(0))
    light_boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    light_scores: np.ndarray = field(default_factory=lambda: np.zeros(0))
    crossing: bool | None = None
    light_states: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.person_boxes = np.asarray(self.person_boxes, dtype=np.float64).reshape(-1, 4)
        self.person_scores = np.asarray(self.person_scores, dtype=np.float64).reshape(-1)
        self.light_boxes = np.asarray(self.light_boxes, dtype=np.float64).reshape(-1, 4)
        self.light_scores = np.asarray(self.light_scores, dtype=np.float64).reshape(-1)
        if self.light_states is None:
            self.light_states = np.full(len(self.light_boxes), UNKNOWN_STATE)
        self.light_states = np.asarray(self.light_states, dtype=str).reshape(-1)
        if len(self.person_boxes) != len(self.person_scores) or len(self.light_boxes) != len(self.light_scores):
            raise ValueError("Detections: every box needs one score")
        if len(self.light_states) != len(self.light_boxes):
            raise ValueError("Detections: every light box needs one state")

    @classmethod
    def from_classes(
        cls,
        width: int,
        height: int,
        boxes: np.ndarray,
        scores: np.ndarray,
        classes: np.ndarray,
        person_ids: Sequence[int],
        light_ids: Sequence[int],
        min_score: float,
    ) -> Detections:
        """A class-id detector's output (boxes (K, 4) pixels, scores (K,), class ids (K,) of its label map) as
        persons and traffic lights; detections scoring below `min_score` are dropped."""
        scores = np.asarray(scores)
        keep = scores >= min_score
        person = keep & np.isin(classes, person_ids)
        light = keep & np.isin(classes, light_ids)
        return cls(width, height, boxes[person], scores[person], boxes[light], scores[light])


class Detector:
    """Base class: subclasses set `name`, `labels`, `limits`, implement `detect`, and describe their model; a
    detector with settings has a `Config` dataclass and takes one in `__init__` (`self.config`)."""

    name: ClassVar[str] = "base"
    labels: ClassVar[frozenset[str]] = frozenset()
    limits: ClassVar[str] = ""
    needs_frames: ClassVar[bool] = True
    config: Any = None

    def detect(self, frame: np.ndarray) -> Detections:
        """One RGB uint8 frame (H, W, 3) → its detections."""
        raise NotImplementedError

    def describe(self) -> dict[str, Any]:
        """What produced the labels (name, model file, options) and what it cannot see: goes into every report."""
        about = {"name": self.name, "labels": sorted(self.labels), "limits": self.limits}
        return about if self.config is None else {**about, "options": to_dict(self.config)}

    def detect_clip(self, dataset, clip_id: str, times: Sequence[float]) -> list[Detections]:
        """Detections at each time (non-decreasing seconds in the clip's source), decoding the clip's frames."""
        from citywalker.video import read_frames_at

        source = dataset.source_path(clip_id)
        return [self.detect(frame) for _, frame in read_frames_at(source, times)]


DETECTORS: Registry[Detector] = Registry(
    "detector",
    "citywalker.detectors",
    [f"citywalker.evaluation.detectors.{m}" for m in ("hog", "opencv_dnn", "maskrcnn", "annotations", "signal_lamps")],
)


def register_detector(name: str):
    """Class decorator: register a `Detector` subclass (configured by its `Config` dataclass) under `name`."""
    return DETECTORS.register(name)


def detector_names() -> list[str]:
    return DETECTORS.names()


def build_detector(name: str, **options: Any) -> Detector:
    """Build a registered detector; options are the fields of its `Config` dataclass (strings from a command line
    are read as YAML scalars or lists).

    Raises a `CitywalkerError` (`DetectorError` for a missing package, weights or model file; `UnknownNameError`;
    `ConfigError` for a bad option).
    """
    return DETECTORS.build(name, options, parse_strings=True)


def parse_option_strings(items: Sequence[str]) -> dict[str, str]:
    """`["model=ssd.pb", "size=300"]` → {"model": "ssd.pb", "size": "300"} (command-line `--detector-option`)."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise DetectorError(f"detector option {item!r} must look like key=value")
        out[key.strip()] = value.strip()
    return out
