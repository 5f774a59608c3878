"""Critical scenarios of the paper (Turn, Crossing, Detour, Proximity, Crowd, Other), labelled once per sample.

Turn and Detour come from geometry (the ground-truth actions and the target, agent frame, angles from +y):
Turn: |φ_action| > turn_deg, φ_action the angle of the 5th ground-truth waypoint; Detour: |φ_action − φ_target|
> detour_deg (wrapped to [−180°, 180°)). A sample whose 5th waypoint is no farther than min_action_m (1 m, the
angle metrics' rule) turns nowhere: a standing agent's direction is noise.
Crossing, Proximity and Crowd come from a detector run on the current frame: a traffic light with score >
light_score; the largest person box (clipped to the image) covering more than proximity_area of the image; at
least crowd_persons persons with score > person_score. Other: none of the five. Samples can be in several.

`label_dataset` writes the flags into `<dataset>/eval/<split>.npz` together with what labelled them
(`EvalSet.info["scenarios"]`): the detector, its limits, which scenarios it could label, and the thresholds.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from citywalker.config import ConfigError
from citywalker.dataset.evalset import SCENARIOS, EvalSet, eval_set_path
from citywalker.evaluation.detectors import PERSON, TRAFFIC_LIGHT, Detections, Detector, build_detector
from citywalker.geometry import agent_angle, wrap_angle

GEOMETRIC = ("Turn", "Detour")
DETECTED = ("Crossing", "Proximity", "Crowd")
NEEDS = {"Crossing": TRAFFIC_LIGHT, "Proximity": PERSON, "Crowd": PERSON}


@dataclass
class ScenarioConfig:
    """Thresholds of the scenario rules (the paper's values by default)."""

    turn_deg: float = 20.0
    """Turn: |angle of the 5th ground-truth waypoint from forward| above this (degrees)"""
    detour_deg: float = 45.0
    """Detour: |angle between the 5th waypoint and the target direction| above this (degrees)"""
    min_action_m: float = 1.0
    """Turn and Detour need the 5th waypoint farther than this (metres): a (nearly) standing agent's direction is
    noise, so it turns nowhere (the angle metrics' rule)"""
    light_score: float = 0.5
    """Crossing: a traffic light detected with a score above this"""
    person_score: float = 0.5
    """persons count (Proximity, Crowd) when detected with a score above this"""
    proximity_area: float = 0.25
    """Proximity: the largest person box covers more than this fraction of the image"""
    crowd_persons: int = 5
    """Crowd: at least this many persons"""

    def validate(self) -> None:
        if not (0 < self.turn_deg < 180 and 0 < self.detour_deg < 180):
            raise ConfigError("turn_deg and detour_deg must be in (0, 180)")
        if not 0 < self.proximity_area <= 1:
            raise ConfigError("proximity_area must be in (0, 1]")
        if self.min_action_m < 0:
            raise ConfigError("min_action_m must be ≥ 0")
        if self.crowd_persons < 1:
            raise ConfigError("crowd_persons must be ≥ 1")

    def __post_init__(self) -> None:
        self.validate()


def geometric_flags(
    waypoints: np.ndarray, targets: np.ndarray, config: ScenarioConfig | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Turn and Detour (N,) bool from ground-truth waypoints (N, 5, 2) and targets (N, 2): agent frame, metres."""
    cfg = config or ScenarioConfig()
    last = np.asarray(waypoints, dtype=np.float64)[:, -1]
    targets = np.asarray(targets, dtype=np.float64)
    moves = np.hypot(last[:, 0], last[:, 1]) > max(cfg.min_action_m, 1e-9)
    has_target = np.hypot(targets[:, 0], targets[:, 1]) > 1e-9
    phi_action = agent_angle(last)
    turn = moves & (np.abs(phi_action) > math.radians(cfg.turn_deg))
    gap = np.abs(wrap_angle(phi_action - agent_angle(targets)))
    detour = moves & has_target & (gap > math.radians(cfg.detour_deg))
    return turn, detour


def detection_flags(dets: Detections, config: ScenarioConfig | None = None) -> tuple[bool, bool, bool]:
    """(Crossing, Proximity, Crowd) of one frame's detections."""
    cfg = config or ScenarioConfig()
    crossing = dets.crossing if dets.crossing is not None else bool(np.any(dets.light_scores > cfg.light_score))
    persons = dets.person_boxes[dets.person_scores > cfg.person_score]
    if len(persons):
        b = persons.copy()
        b[:, [0, 2]] = np.clip(b[:, [0, 2]], 0, dets.width)
        b[:, [1, 3]] = np.clip(b[:, [1, 3]], 0, dets.height)
        largest = float(np.max((b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1]))) / float(dets.width * dets.height)
    else:
        largest = 0.0
    return crossing, largest > cfg.proximity_area, len(persons) >= cfg.crowd_persons


def labelled_scenarios(detector: Detector | None) -> list[str]:
    """The scenarios a detector (or geometry alone, when None) can label."""
    out = list(GEOMETRIC)
    if detector is not None:
        out += [s for s in DETECTED if NEEDS[s] in detector.labels]
    return [s for s in SCENARIOS if s in out or s == "Other"]


def label_scenarios(
    evalset: EvalSet,
    dataset=None,
    detector: Detector | None = None,
    config: ScenarioConfig | None = None,
    progress: bool = True,
) -> tuple[np.ndarray, dict[str, Any]]:
    """Flags (N, 6) bool in SCENARIOS order and a description of how they were made.

    Detector-based scenarios that the detector cannot see (all of them when `detector` is None) stay False and are
    listed under "unlabelled"; "Other" then means "none of the labelled five".
    """
    cfg = config or ScenarioConfig()
    n = len(evalset)
    flags = np.zeros((n, len(SCENARIOS)), dtype=bool)
    turn, detour = geometric_flags(evalset.metres(evalset.waypoints), evalset.metres(evalset.coords)[:, 5], cfg)
    flags[:, SCENARIOS.index("Turn")] = turn
    flags[:, SCENARIOS.index("Detour")] = detour
    labelled = labelled_scenarios(detector)
    if detector is not None and n:
        if dataset is None:
            raise ValueError("label_scenarios: a detector needs the dataset (frames or annotations)")
        cols = [SCENARIOS.index(s) for s in DETECTED]
        clips = np.asarray(evalset.clip_ids).astype(str)
        bar = tqdm(total=n, desc=f"scenarios ({detector.name})", unit="sample", disable=not progress)
        for clip in sorted(set(clips.tolist())):
            idx = np.flatnonzero(clips == clip)
            idx = idx[np.argsort(evalset.t[idx], kind="stable")]
            dets = detector.detect_clip(dataset, clip, [float(t) for t in evalset.t[idx]])
            for i, d in zip(idx, dets, strict=True):
                flags[i, cols] = detection_flags(d, cfg)
            bar.update(len(idx))
        bar.close()
        for s in DETECTED:
            if s not in labelled:
                flags[:, SCENARIOS.index(s)] = False
    flags[:, SCENARIOS.index("Other")] = ~flags[:, :5].any(axis=1)
    info = {
        "source": detector.name if detector is not None else "geometry",
        "detector": detector.describe() if detector is not None else None,
        "labelled": labelled,
        "unlabelled": [s for s in SCENARIOS if s not in labelled],
        "config": asdict(cfg),
    }
    return flags, info


def label_dataset(
    root: str | Path,
    split: str = "test",
    detector: str | None = "hog",
    options: dict[str, Any] | None = None,
    config: ScenarioConfig | None = None,
    progress: bool = True,
) -> EvalSet:
    """Label `<root>/eval/<split>.npz` once and store the flags (and how they were made) in it."""
    from citywalker.dataset.format import Dataset

    path = eval_set_path(root, split)
    evalset = EvalSet.load(path)
    det = build_detector(detector, **(options or {})) if detector else None
    flags, info = label_scenarios(evalset, Dataset(root), det, config, progress)
    evalset.flags = flags
    evalset.flag_source = info["source"]
    evalset.info = {**evalset.info, "scenarios": info}
    evalset.save(path)
    return evalset


def scenario_description(evalset: EvalSet) -> dict[str, Any]:
    """How an evaluation set's flags were made; geometry-only flags when it was never labelled."""
    info = evalset.info.get("scenarios")
    if evalset.flags is not None and info:
        return info
    if evalset.flags is not None:  # flags from elsewhere (e.g. the expert data's own labels)
        return {
            "source": evalset.flag_source or "unknown",
            "detector": None,
            "labelled": list(SCENARIOS),
            "unlabelled": [],
            "config": None,
        }
    return {}
