"""The detector interface and its registry: persons and traffic lights per frame, for scenario labelling.

Contract: `detector.detect(frame)` takes one RGB uint8 frame (H, W, 3) and returns `Detections` (pixel boxes
x0, y0, x1, y1 with x right, y down, and a score each). `detect_clip(dataset, clip_id, times)` returns one
`Detections` per requested time (seconds in the clip's source); image detectors decode the frames, the
`annotations` labeller reads the simulator's ground truth instead. `labels` says which classes a backend can see
at all, so a scenario it cannot label is reported as not labelled rather than as absent. Detectors are built
once and reused; optional dependencies are checked when one is built, with a message naming what to install.
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

PERSON = "person"
TRAFFIC_LIGHT = "traffic_light"


class DetectorError(RuntimeError):
    """A detector that cannot be built or run here (missing package, weights or model file, bad option)."""


@dataclass
class Detections:
    """Objects in one frame: boxes (K, 4) float pixels x0, y0, x1, y1 and scores (K,), per class.

    `crossing` is set only by ground-truth labellers that know whether the agent is at a street crossing.
    """

    width: int
    height: int
    person_boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    person_scores: np.ndarray = field(default_factory=lambda: np.zeros(0))
    light_boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    light_scores: np.ndarray = field(default_factory=lambda: np.zeros(0))
    crossing: bool | None = None

    def __post_init__(self) -> None:
        self.person_boxes = np.asarray(self.person_boxes, dtype=np.float64).reshape(-1, 4)
        self.person_scores = np.asarray(self.person_scores, dtype=np.float64).reshape(-1)
        self.light_boxes = np.asarray(self.light_boxes, dtype=np.float64).reshape(-1, 4)
        self.light_scores = np.asarray(self.light_scores, dtype=np.float64).reshape(-1)
        if len(self.person_boxes) != len(self.person_scores) or len(self.light_boxes) != len(self.light_scores):
            raise ValueError("Detections: every box needs one score")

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
    """Base class: subclasses set `name`, `labels`, `limits`, implement `detect`, and describe their model."""

    name: ClassVar[str] = "base"
    labels: ClassVar[frozenset[str]] = frozenset()
    limits: ClassVar[str] = ""
    needs_frames: ClassVar[bool] = True

    def detect(self, frame: np.ndarray) -> Detections:
        """One RGB uint8 frame (H, W, 3) → its detections."""
        raise NotImplementedError

    def describe(self) -> dict[str, Any]:
        """What produced the labels (name, model file, options) and what it cannot see: goes into every report."""
        return {"name": self.name, "labels": sorted(self.labels), "limits": self.limits}

    def detect_clip(self, dataset, clip_id: str, times: Sequence[float]) -> list[Detections]:
        """Detections at each time (non-decreasing seconds in the clip's source), decoding the clip's frames."""
        from citywalker.video import read_frames_at

        source = dataset.source_path(clip_id)
        return [self.detect(frame) for _, frame in read_frames_at(source, times)]


DETECTORS: dict[str, type[Detector]] = {}
_BUILTIN = ("hog", "opencv_dnn", "maskrcnn", "annotations")


def register_detector(name: str) -> Callable[[type[Detector]], type[Detector]]:
    def deco(cls: type[Detector]) -> type[Detector]:
        DETECTORS[name] = cls
        return cls

    return deco


def _load_builtin() -> None:
    import importlib

    for mod in _BUILTIN:
        importlib.import_module(f"citywalker.evaluation.detectors.{mod}")


def detector_names() -> list[str]:
    _load_builtin()
    return sorted(DETECTORS)


def build_detector(name: str, **options: Any) -> Detector:
    """Build a registered detector; options are the fields of its `Options` dataclass (strings are parsed).

    Raises DetectorError when its package, weights or model file is missing, KeyError for an unknown name.
    """
    _load_builtin()
    if name not in DETECTORS:
        raise KeyError(f"unknown detector {name!r}; known: {sorted(DETECTORS)}")
    cls = DETECTORS[name]
    opts_cls = getattr(cls, "Options", None)
    if opts_cls is None:
        if options:
            raise DetectorError(f"detector {name!r} takes no options, got {sorted(options)}")
        return cls()
    return cls(parse_options(opts_cls, options, name))


def parse_options(opts_cls: type, options: dict[str, Any], name: str):
    """Options from keyword values (strings from the command line are read as YAML scalars/lists)."""
    import yaml

    fields = {f.name: f for f in dataclasses.fields(opts_cls)}
    hints = typing.get_type_hints(opts_cls)
    unknown = sorted(set(options) - set(fields))
    if unknown:
        raise DetectorError(f"detector {name!r}: unknown option(s) {unknown}; known: {sorted(fields)}")
    kwargs = {}
    for key, value in options.items():
        if isinstance(value, str) and hints[key] is not str and hints[key] != (str | None):
            value = yaml.safe_load(value)
        if isinstance(value, list):
            value = tuple(value)
        kwargs[key] = value
    try:
        return opts_cls(**kwargs)
    except (TypeError, ValueError) as e:
        raise DetectorError(f"detector {name!r}: {e}") from e


def parse_option_strings(items: Sequence[str]) -> dict[str, str]:
    """`["model=ssd.pb", "size=300"]` → {"model": "ssd.pb", "size": "300"} (command-line `--detector-option`)."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise DetectorError(f"detector option {item!r} must look like key=value")
        out[key.strip()] = value.strip()
    return out
