"""Lit signal lamps found by their colour: offline, no weights, traffic lights with their state.

A lit lamp is the brightest, most saturated thing of its hue in a street scene: red, amber or green blobs of a
few pixels (a pedestrian head's 0.22 m lamp is 4 px tall at 11 m in a 320 × 240 frame with a 205 px focal
length). Pixels above `min_value` in their brightest channel and `min_saturation` in saturation are split by hue
into the three states and joined into 8-connected blobs; blobs of `min_area_px`–`max_area_px` pixels and at most
`max_aspect` long for their width are lamps. The box is the lamp's, not its housing's; the score grows with the
blob's saturation. A detector of traffic-light boxes that cannot tell their state (`opencv-dnn`, `maskrcnn`) can
take the states from `lamp_states` over its boxes (`opencv-dnn` and `maskrcnn` do).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from citywalker.evaluation.detectors.base import (
    TRAFFIC_LIGHT,
    UNKNOWN_STATE,
    Detections,
    Detector,
    register_detector,
)

# OpenCV hue (0–179) ranges of each lamp colour; red wraps around 0
HUES = {"red": ((0, 9), (170, 179)), "yellow": ((12, 32),), "green": ((45, 95),)}


@register_detector("signal-lamps")
class SignalLampDetector(Detector):
    name = "signal-lamps"
    labels = frozenset({TRAFFIC_LIGHT})
    limits = (
        "lit signal lamps by colour, with their state: lights only (no persons); finds a lamp that faces the camera "
        "and is lit, not a housing or a lamp seen from behind; other bright saturated blobs of a lamp's hue (a sunlit "
        "red car, a shirt) pass as lamps, so a user of its boxes should check where they are (height, size)"
    )

    @dataclass
    class Config:
        min_value: int = 200
        """a lamp pixel's brightest channel (0–255)"""
        min_saturation: float = 0.55
        """a lamp pixel's saturation, (max − min) / max of its channels"""
        min_area_px: int = 2
        """smallest blob, pixels"""
        max_area_px: int = 600
        """largest blob, pixels"""
        max_aspect: float = 3.0
        """largest ratio of a blob's longer side to its shorter"""

        def __post_init__(self) -> None:
            if not 0 < self.min_value <= 255 or not 0 < self.min_saturation < 1:
                raise ValueError("signal-lamps: need min_value in (0, 255] and min_saturation in (0, 1)")
            if not 1 <= self.min_area_px <= self.max_area_px or self.max_aspect < 1:
                raise ValueError("signal-lamps: need 1 ≤ min_area_px ≤ max_area_px and max_aspect ≥ 1")

    def __init__(self, config: Config | None = None):
        self.config = config or self.Config()

    def detect(self, frame: np.ndarray) -> Detections:
        h, w = frame.shape[:2]
        o = self.config
        hsv = cv2.cvtColor(np.ascontiguousarray(frame, dtype=np.uint8), cv2.COLOR_RGB2HSV)
        hue, sat, val = hsv[..., 0], hsv[..., 1], hsv[..., 2]
        lit = (val >= o.min_value) & (sat >= round(255 * o.min_saturation))
        boxes, scores, states = [], [], []
        for state, ranges in HUES.items():
            mask = np.zeros((h, w), np.uint8)
            for lo, hi in ranges:
                mask |= (lit & (hue >= lo) & (hue <= hi)).astype(np.uint8)
            n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
            for i in range(1, n):
                x, y, bw, bh, area = (int(v) for v in stats[i])
                if not o.min_area_px <= area <= o.max_area_px or max(bw, bh) > o.max_aspect * min(bw, bh):
                    continue
                boxes.append([x, y, x + bw, y + bh])
                scores.append(float(sat[labels == i].mean()) / 255.0)
                states.append(state)
        return Detections(
            w,
            h,
            light_boxes=np.asarray(boxes, dtype=np.float64).reshape(-1, 4),
            light_scores=np.asarray(scores),
            light_states=np.asarray(states, dtype=str),
        )


def lamp_states(frame: np.ndarray, boxes: np.ndarray, config: SignalLampDetector.Config | None = None) -> np.ndarray:
    """(K,) what the traffic lights in `boxes` ((K, 4) pixels x0, y0, x1, y1 of an RGB uint8 frame) show: the
    state of each box's largest lit lamp, or `unknown` where none is lit."""
    h, w = frame.shape[:2]
    detector = SignalLampDetector(config)
    out = []
    for box in np.asarray(boxes, dtype=np.float64).reshape(-1, 4):
        x0, y0 = max(0, int(np.floor(box[0]))), max(0, int(np.floor(box[1])))
        x1, y1 = min(w, int(np.ceil(box[2]))), min(h, int(np.ceil(box[3])))
        d = detector.detect(frame[y0:y1, x0:x1]) if x1 > x0 and y1 > y0 else None
        if d is None or not len(d.light_boxes):
            out.append(UNKNOWN_STATE)
            continue
        area = (d.light_boxes[:, 2] - d.light_boxes[:, 0]) * (d.light_boxes[:, 3] - d.light_boxes[:, 1])
        out.append(str(d.light_states[int(np.argmax(area))]))
    return np.asarray(out, dtype=str)
