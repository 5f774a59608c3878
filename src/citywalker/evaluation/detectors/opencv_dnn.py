"""A COCO object detector run by OpenCV's DNN module from a model file the user gives (no download).

Any network OpenCV reads (`cv2.dnn.readNet`: TensorFlow .pb + .pbtxt, Caffe, ONNX, …) whose output is the SSD
`DetectionOutput` layout works: (1, 1, K, 7) rows of [image, class, score, x0, y0, x1, y1] with corners in [0, 1]
of the input image — e.g. the TensorFlow Object Detection API's ssd_mobilenet_v2_coco frozen graph with OpenCV's
.pbtxt. Class ids default to that graph's COCO label map (person 1, traffic light 10); set `person_ids` and
`light_ids` for other label maps (e.g. 0 and 9 for 80-class contiguous ids).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from citywalker.evaluation.detectors.base import (
    PERSONS_AND_LIGHTS,
    Detections,
    Detector,
    DetectorError,
    register_detector,
)
from citywalker.evaluation.detectors.signal_lamps import lamp_states


@register_detector("opencv-dnn")
class OpenCvDnnDetector(Detector):
    name = "opencv-dnn"
    labels = PERSONS_AND_LIGHTS
    limits = (
        "OpenCV-DNN SSD-layout detector from a user-given model file: accuracy is that model's (SSD-MobileNet "
        "misses small, distant traffic lights and people at 300×300 input)"
    )

    @dataclass
    class Config:
        model: str = ""
        """the network file (.pb, .onnx, .caffemodel, …)"""
        config: str | None = None
        """its text graph or prototxt, when the format needs one (.pbtxt, .prototxt)"""
        size: tuple[int, int] = (300, 300)
        """network input (width, height) in pixels"""
        scale: float = 1.0
        """multiplier applied to pixel values after subtracting `mean` (e.g. 1/127.5 for Caffe MobileNet-SSD)"""
        mean: tuple[float, float, float] = (0.0, 0.0, 0.0)
        """per-channel value subtracted from RGB pixels in 0..255"""
        person_ids: tuple[int, ...] = (1,)
        """class ids meaning person in the model's label map"""
        light_ids: tuple[int, ...] = (10,)
        """class ids meaning traffic light"""
        min_score: float = 0.05
        """detections below this score are dropped before the scenario thresholds apply"""

        def __post_init__(self) -> None:
            if not self.model:
                raise ValueError("opencv-dnn needs model=PATH (a COCO detector file; nothing is downloaded)")
            self.size = tuple(int(v) for v in self.size)
            self.mean = tuple(float(v) for v in self.mean)
            self.person_ids = tuple(int(v) for v in self.person_ids)
            self.light_ids = tuple(int(v) for v in self.light_ids)

    def __init__(self, config: Config):
        self.config = config
        model = Path(config.model)
        if not model.is_file():
            raise DetectorError(f"{model}: detector model file not found")
        if config.config is not None and not Path(config.config).is_file():
            raise DetectorError(f"{config.config}: detector config file not found")
        try:
            self._net = cv2.dnn.readNet(str(model), config.config or "")
        except cv2.error as e:
            raise DetectorError(f"{model}: OpenCV cannot read this network: {str(e).strip().splitlines()[-1]}") from e

    def describe(self) -> dict:
        o = self.config
        return {
            **super().describe(),
            "model": Path(o.model).name,
            "config": Path(o.config).name if o.config else None,
            "size": list(o.size),
            "person_ids": list(o.person_ids),
            "light_ids": list(o.light_ids),
            "opencv": cv2.__version__,
        }

    def detect(self, frame: np.ndarray) -> Detections:
        h, w = frame.shape[:2]
        o = self.config
        # frames are RGB already: no channel swap
        blob = cv2.dnn.blobFromImage(frame, o.scale, o.size, o.mean, swapRB=False, crop=False)
        self._net.setInput(blob)
        try:
            out = np.asarray(self._net.forward())
        except cv2.error as e:
            raise DetectorError(f"{o.model}: forward pass failed: {str(e).strip().splitlines()[-1]}") from e
        if out.ndim != 4 or out.shape[:2] != (1, 1) or out.shape[3] != 7:
            raise DetectorError(
                f"{o.model}: output shape {out.shape} is not the SSD DetectionOutput layout (1, 1, K, 7)"
            )
        rows = out[0, 0].astype(np.float64)
        boxes = np.clip(rows[:, 3:7], 0.0, 1.0) * [w, h, w, h]
        classes = rows[:, 1].astype(int)
        d = Detections.from_classes(w, h, boxes, rows[:, 2], classes, o.person_ids, o.light_ids, o.min_score)
        d.light_states = lamp_states(frame, d.light_boxes)  # what each light shows, from its lit lamp
        return d
