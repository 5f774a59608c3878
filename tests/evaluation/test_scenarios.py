"""Scenario rules on hand-made geometry and detections, and every registered detector backend."""

from __future__ import annotations

import numpy as np
import pytest

from citywalker.config import ConfigError
from citywalker.dataset.evalset import SCENARIOS
from citywalker.errors import CitywalkerError
from citywalker.evaluation.detectors import (
    DETECTORS,
    Detections,
    DetectorError,
    build_detector,
    detector_names,
    parse_option_strings,
)
from citywalker.evaluation.scenarios import (
    ScenarioConfig,
    detection_flags,
    geometric_flags,
    label_scenarios,
    labelled_scenarios,
)


def _wp(last):
    """Five waypoints on the straight line to `last`."""
    return np.linspace(0, 1, 6)[1:, None] * np.asarray(last, float)


def test_turn_and_detour_by_hand():
    cases = [
        # 5th waypoint, target, turn?, detour?
        ((0.0, 5.0), (0.0, 20.0), False, False),  # straight at the target
        ((1.0, 1.0), (0.0, 20.0), True, False),  # 45° right, target 45° off: not more than 45°
        ((3.0, 1.0), (0.0, 20.0), True, True),  # 71.6° right of a straight-ahead target
        ((0.3, 1.0), (0.0, 20.0), False, False),  # 16.7°: below the 20° turn rule
        ((0.0, 5.0), (-20.0, 5.0), False, True),  # walks straight, target 76° to the left
        ((-1.0, -0.2), (1.0, -0.2), True, True),  # behind left vs behind right: 157° apart through the back
        ((0.0, 0.0), (5.0, 0.0), False, False),  # stands still: no direction, no scenario
        ((0.5, 0.1), (-5.0, 5.0), False, False),  # 0.51 m: a shuffle, not an action (min_action_m = 1)
    ]
    wps = np.stack([_wp(c[0]) for c in cases])
    targets = np.array([c[1] for c in cases])
    turn, detour = geometric_flags(wps, targets)
    assert turn.tolist() == [c[2] for c in cases]
    assert detour.tolist() == [c[3] for c in cases]
    # thresholds are configurable
    turn, _ = geometric_flags(wps, targets, ScenarioConfig(turn_deg=10.0))
    assert turn[3]
    turn, detour = geometric_flags(wps, targets, ScenarioConfig(min_action_m=0.1))
    assert turn[-1] and detour[-1]


def test_wrap_around_behind():
    # 170° right and 170° left are 20° apart through the back, not 340°
    a = np.deg2rad(170.0)
    wps = np.stack([_wp((5 * np.sin(a), 5 * np.cos(a)))])
    turn, detour = geometric_flags(wps, np.array([[np.sin(-a), np.cos(-a)]]))
    assert turn[0] and not detour[0]


def test_detection_rules_by_hand():
    cfg = ScenarioConfig()
    w, h = 200, 100  # 20 000 px²
    big = [0, 0, 110, 50]  # 5 500 px² = 27.5 %
    quarter = [0, 0, 100, 50]  # exactly 25 %: not more
    d = Detections(w, h, [big], [0.9], [[0, 0, 5, 10]], [0.6])
    assert detection_flags(d, cfg) == (True, True, False)
    d = Detections(w, h, [quarter], [0.9], [[0, 0, 5, 10]], [0.5])  # light at exactly 0.5: not more
    assert detection_flags(d, cfg) == (False, False, False)
    d = Detections(w, h, [[-100, -50, 60, 90]], [0.9])  # clipped to the image: 60 × 90 = 27 %
    assert detection_flags(d, cfg)[1]
    d = Detections(w, h, [big], [0.4])  # person below the person score
    assert detection_flags(d, cfg) == (False, False, False)
    small = [[i * 10, 0, i * 10 + 5, 10] for i in range(6)]
    assert detection_flags(Detections(w, h, small[:5], [0.6] * 5), cfg)[2]
    assert not detection_flags(Detections(w, h, small[:5], [0.6] * 4 + [0.4]), cfg)[2]
    assert detection_flags(Detections(w, h, crossing=True), cfg)[0]  # ground truth overrides light boxes


def test_config_validation():
    with pytest.raises(ValueError, match="proximity_area"):
        ScenarioConfig(proximity_area=0.0)


class _Fixed:
    """A detector stand-in over a fake dataset: the frame at time t has `persons[t]` big persons."""

    name = "fixed"
    labels = frozenset({"person"})
    limits = "test"
    needs_frames = False

    def __init__(self, persons):
        self.persons = persons
        self.calls = []

    def describe(self):
        return {"name": self.name}

    def detect_clip(self, dataset, clip_id, times):
        self.calls.append((clip_id, list(times)))
        return [Detections(10, 10, [[0, 0, 9, 9]] * self.persons[t], [1.0] * self.persons[t]) for t in times]


def _evalset(n, clip_ids, ts):
    from citywalker.dataset.evalset import EvalSet

    wps = np.stack([_wp((0.0, 5.0))] * n)
    coords = np.zeros((n, 6, 2))
    coords[:, 5] = (0, 20)
    return EvalSet(
        clip_ids=np.array(clip_ids),
        t=np.array(ts, float),
        obs_rows=np.zeros((n, 5), int),
        future_rows=np.zeros((n, 5), int),
        obs_times=np.zeros((n, 5)),
        coords=coords,
        waypoints=wps,
        arrival=np.zeros(n),
        step_length=np.ones(n),
    )


def test_label_scenarios_groups_by_clip_in_time_order_and_reports_unlabelled():
    ev = _evalset(4, ["b", "a", "b", "a"], [3.0, 2.0, 1.0, 1.0])
    det = _Fixed({1.0: 5, 2.0: 0, 3.0: 1})
    flags, info = label_scenarios(ev, dataset=object(), detector=det, progress=False)
    assert det.calls == [("a", [1.0, 2.0]), ("b", [1.0, 3.0])]
    crowd, prox, other = (SCENARIOS.index(s) for s in ("Crowd", "Proximity", "Other"))
    assert flags[:, crowd].tolist() == [False, False, True, True]
    assert flags[:, prox].tolist() == [True, False, True, True]
    assert flags[:, other].tolist() == [False, True, False, False]
    assert info["unlabelled"] == ["Crossing"] and "Crossing" not in info["labelled"]
    assert not flags[:, SCENARIOS.index("Crossing")].any()

    geo, info = label_scenarios(ev, progress=False)
    assert info["source"] == "geometry" and info["unlabelled"] == ["Crossing", "Proximity", "Crowd"]
    assert geo[:, other].all()


def test_registry_every_backend_builds_or_says_why():
    names = detector_names()
    assert {"hog", "opencv-dnn", "maskrcnn", "annotations"} <= set(names)
    frame = np.zeros((96, 128, 3), np.uint8)
    for name in names:
        try:
            det = build_detector(name)
        except CitywalkerError as e:  # a missing model file or package, or a required option
            assert name in ("opencv-dnn", "maskrcnn"), f"{name} should build with defaults: {e}"
            assert ("model" in str(e)) or ("torchvision" in str(e)) or ("weights" in str(e))
            continue
        desc = det.describe()
        assert desc["name"] == name and desc["limits"]
        assert labelled_scenarios(det)[:1] == ["Turn"]
        if det.needs_frames:
            d = det.detect(frame)
            assert isinstance(d, Detections) and (d.width, d.height) == (128, 96)
        else:
            with pytest.raises(DetectorError, match="annotations"):
                det.detect(frame)
    assert DETECTORS.names() == names


def test_maskrcnn_without_torchvision_says_so(require):
    import importlib.util

    require(importlib.util.find_spec("torchvision") is None, "torchvision is installed here: this checks its absence")
    with pytest.raises(DetectorError, match="torchvision"):
        build_detector("maskrcnn")


def test_options_parsing_and_errors(tmp_path):
    assert parse_option_strings(["model=a.pb", "size=[300, 300]"]) == {"model": "a.pb", "size": "[300, 300]"}
    with pytest.raises(DetectorError, match="key=value"):
        parse_option_strings(["oops"])
    with pytest.raises(ConfigError, match=r"hog: unknown key\(s\) \['colour'\]"):
        build_detector("hog", colour="red")
    with pytest.raises(DetectorError, match="not found"):
        build_detector("opencv-dnn", model=str(tmp_path / "missing.pb"))
    with pytest.raises(KeyError, match="unknown detector"):
        build_detector("yolo")


def test_opencv_dnn_reads_an_ssd_layout_model(tmp_path, fixed_ssd):
    rows = [
        [0, 1, 0.9, 0.1, 0.2, 0.5, 0.9],  # person
        [0, 10, 0.7, 0.7, 0.1, 0.75, 0.3],  # traffic light
        [0, 3, 0.8, 0.0, 0.0, 1.0, 1.0],  # a car: ignored
        [0, 1, 0.01, 0.0, 0.0, 1.0, 1.0],  # below min_score: dropped
    ]
    model = fixed_ssd(tmp_path / "ssd.onnx", rows)
    det = build_detector("opencv-dnn", model=str(model), size="[64, 64]")
    d = det.detect(np.zeros((100, 200, 3), np.uint8))
    np.testing.assert_allclose(d.person_boxes, [[20, 20, 100, 90]], atol=1e-4)
    np.testing.assert_allclose(d.person_scores, [0.9], atol=1e-6)
    np.testing.assert_allclose(d.light_boxes, [[140, 10, 150, 30]], atol=1e-4)
    assert detection_flags(d) == (True, True, False)  # light 0.7 > 0.5; person 80×70 = 28 % of 200×100
    # another label map: class 3 as the person id
    d = build_detector("opencv-dnn", model=str(model), size="[64, 64]", person_ids="[3]").detect(
        np.zeros((100, 200, 3), np.uint8)
    )
    np.testing.assert_allclose(d.person_boxes, [[0, 0, 200, 100]], atol=1e-4)


def test_hog_finds_the_pedestrian_in_kitti07(kitti07):
    import cv2

    img = cv2.cvtColor(cv2.imread(str(kitti07 / "image_0" / "000000.png")), cv2.COLOR_BGR2RGB)
    d = build_detector("hog").detect(img)
    # the pedestrian on the right pavement, boxed by hand: x 722–760, y 170–252
    truth = np.array([722, 170, 760, 252], float)
    assert len(d.person_boxes) >= 1
    best = max(d.person_boxes, key=lambda b: _iou(b, truth))
    assert _iou(best, truth) > 0.4
    assert d.person_scores.max() > 0.5
    # upscaling maps boxes back to the frame's pixels
    d2 = build_detector("hog", upscale=2.0).detect(img)
    assert max(_iou(b, truth) for b in d2.person_boxes) > 0.4


def _iou(a, b):
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    return inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)
