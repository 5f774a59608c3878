"""Object detectors for scenario labelling: one file per backend, one registry (`build_detector`).

Backends: `hog` (OpenCV's built-in people detector, offline, persons only), `opencv-dnn` (a COCO SSD-layout model
file you give), `maskrcnn` (torchvision's, the paper's, when torchvision and its weights are present) and
`annotations` (the simulator's ground truth).
"""

from __future__ import annotations

from citywalker.evaluation.detectors.base import (
    DETECTORS,
    PERSON,
    TRAFFIC_LIGHT,
    Detections,
    Detector,
    DetectorError,
    build_detector,
    detector_names,
    parse_option_strings,
    register_detector,
)

__all__ = [
    "DETECTORS",
    "PERSON",
    "TRAFFIC_LIGHT",
    "DetectorError",
    "Detections",
    "Detector",
    "build_detector",
    "detector_names",
    "parse_option_strings",
    "register_detector",
]
