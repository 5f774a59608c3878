"""OpenCV's built-in HOG + linear SVM people detector (Dalal & Triggs): offline, no weights to fetch, persons only.

It cannot see traffic lights, so it cannot label Crossing; it finds upright, mostly unoccluded pedestrians whose
height is at least the 128 px detection window ÷ `upscale` (85 px by default), and misses sitting, cut-off or very
close people. Its boxes include the window's margin (about a third taller than the person), and its scores are SVM
margins, not probabilities.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from citywalker.evaluation.detectors.base import PERSON, Detections, Detector, register_detector

WINDOW = (64, 128)  # detection window (width, height) in pixels


@register_detector("hog")
class HogDetector(Detector):
    name = "hog"
    labels = frozenset({PERSON})
    limits = (
        "OpenCV HOG people detector: persons only (no traffic lights, so Crossing is not labelled); finds upright "
        "pedestrians at least 128 px ÷ upscale tall, misses occluded, sitting and very close people; boxes include a "
        "margin; scores are SVM margins"
    )

    @dataclass
    class Config:
        upscale: float = 1.5
        """resize frames by this factor first, so smaller (farther) people reach the 64×128 window"""
        win_stride: int = 8
        """window stride in pixels (multiple of 8); smaller finds more and costs more"""
        scale: float = 1.05
        """pyramid step between detection scales"""

        def __post_init__(self) -> None:
            if self.upscale <= 0 or self.scale <= 1.0 or self.win_stride <= 0 or self.win_stride % 8:
                raise ValueError("hog: need upscale > 0, scale > 1 and win_stride a positive multiple of 8")

    def __init__(self, config: Config | None = None):
        self.config = config or self.Config()
        self._hog = cv2.HOGDescriptor()
        self._hog.setSVMDetector(cv2.HOGDescriptor_getDefaultPeopleDetector())

    def describe(self) -> dict:
        return {**super().describe(), "opencv": cv2.__version__}

    def detect(self, frame: np.ndarray) -> Detections:
        h, w = frame.shape[:2]
        o = self.config
        img = frame if o.upscale == 1.0 else cv2.resize(frame, (round(w * o.upscale), round(h * o.upscale)))
        gray = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY) if img.ndim == 3 else img
        if gray.shape[0] < WINDOW[1] or gray.shape[1] < WINDOW[0]:
            return Detections(w, h)  # nobody fits the window (and OpenCV crashes on such images)
        rects, weights = self._hog.detectMultiScale(
            gray, winStride=(o.win_stride, o.win_stride), padding=(8, 8), scale=o.scale
        )
        rects = np.asarray(rects, dtype=np.float64).reshape(-1, 4) / o.upscale
        boxes = np.column_stack([rects[:, 0], rects[:, 1], rects[:, 0] + rects[:, 2], rects[:, 1] + rects[:, 3]])
        return Detections(w, h, person_boxes=boxes, person_scores=np.asarray(weights, dtype=np.float64).reshape(-1))
