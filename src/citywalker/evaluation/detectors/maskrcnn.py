"""torchvision's Mask R-CNN (ResNet-50 FPN, COCO): the paper's detector, used only where torchvision and its
weights are present. Nothing is downloaded: give `weights=PATH`, or have torchvision's file in the torch hub cache.

torchvision is not a dependency of citywalker (the registry's torchvision wheel does not import beside the CPU
torch build), so on most installs this backend reports itself unavailable; use `hog` or `opencv-dnn` instead.
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from citywalker.evaluation.detectors.base import (
    PERSONS_AND_LIGHTS,
    Detections,
    Detector,
    DetectorError,
    register_detector,
)
from citywalker.evaluation.detectors.signal_lamps import lamp_states

WEIGHTS_FILE = "maskrcnn_resnet50_fpn_coco-bf2d0c1e.pth"  # torchvision's name in the hub cache
COCO_PERSON, COCO_TRAFFIC_LIGHT = 1, 10


def unavailable_reason() -> str | None:
    """Why this backend cannot be built here, or None."""
    if importlib.util.find_spec("torchvision") is None:
        return "maskrcnn needs torchvision, which is not installed (install a torchvision build matching your torch)"
    return None


@register_detector("maskrcnn")
class MaskRcnnDetector(Detector):
    name = "maskrcnn"
    labels = PERSONS_AND_LIGHTS
    limits = "torchvision Mask R-CNN ResNet-50 FPN (COCO), the paper's detector; slow on CPU (seconds per frame)"

    @dataclass
    class Config:
        weights: str | None = None
        """the state-dict file of maskrcnn_resnet50_fpn (COCO); default: torchvision's file in the torch hub cache"""
        min_score: float = 0.05
        """detections below this score are dropped before the scenario thresholds apply"""

    def __init__(self, config: Config | None = None):
        self.config = config or self.Config()
        reason = unavailable_reason()
        if reason:
            raise DetectorError(reason)
        import torch
        from torchvision.models.detection import maskrcnn_resnet50_fpn

        path = (
            Path(self.config.weights)
            if self.config.weights
            else Path(torch.hub.get_dir()) / "checkpoints" / WEIGHTS_FILE
        )
        if not path.is_file():
            raise DetectorError(f"{path}: Mask R-CNN weights not found (give weights=PATH; nothing is downloaded)")
        self._torch = torch
        self._model = maskrcnn_resnet50_fpn(weights=None, weights_backbone=None)
        try:
            self._model.load_state_dict(torch.load(path, map_location="cpu", weights_only=True))
        except (RuntimeError, OSError) as e:
            raise DetectorError(f"{path}: not maskrcnn_resnet50_fpn COCO weights: {e}") from e
        self._model.eval()
        self._weights = path.name

    def describe(self) -> dict:
        return {**super().describe(), "weights": self._weights}

    def detect(self, frame: np.ndarray) -> Detections:
        h, w = frame.shape[:2]
        torch = self._torch
        x = torch.from_numpy(np.ascontiguousarray(frame)).permute(2, 0, 1).float() / 255.0
        with torch.no_grad():
            out = self._model([x])[0]
        boxes = out["boxes"].numpy().astype(np.float64)
        scores = out["scores"].numpy().astype(np.float64)
        labels = out["labels"].numpy()
        d = Detections.from_classes(
            w, h, boxes, scores, labels, [COCO_PERSON], [COCO_TRAFFIC_LIGHT], self.config.min_score
        )
        d.light_states = lamp_states(frame, d.light_boxes)
        return d
