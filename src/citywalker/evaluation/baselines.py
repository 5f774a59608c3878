"""Reference predictors scored by the same harness as the policies, so every table has a floor.

Both read only the sample's coords (N, C + 1, 2) in step units (C past positions, the last (0, 0), then the
target) and return waypoints (N, H, 2) in step units plus arrival logits (N,), H the evaluation set's horizon:
- constant velocity: repeat the last observed step (t−1 → t) H times;
- straight to target: walk at one step unit per step (the clip's mean pace, by the definition of step units)
  straight at the target, stopping on it.
Arrival: a baseline says "arrived" when, at its own pace, it would reach the target within the evaluation set's
arrival horizon (`arrived_steps[1]` of its sample config: the target is at most that many steps ahead).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from citywalker.spec import HORIZON

DEFAULT_ARRIVAL_STEPS = 10.0  # the reference's arrived targets lie 5..10 label steps ahead
ZERO = 1e-9

Baseline = Callable[[np.ndarray, float, int], tuple[np.ndarray, np.ndarray]]


def _logit(arrived: np.ndarray) -> np.ndarray:
    return np.where(arrived, 1.0, -1.0)


def constant_velocity(
    coords: np.ndarray, arrival_steps: float = DEFAULT_ARRIVAL_STEPS, horizon: int = HORIZON
) -> tuple[np.ndarray, np.ndarray]:
    coords = np.asarray(coords, dtype=np.float64)
    v = coords[:, -2] - coords[:, -3]
    k = np.arange(1, horizon + 1, dtype=np.float64)[None, :, None]
    wps = k * v[:, None, :]
    speed = np.hypot(v[:, 0], v[:, 1])
    dist = np.hypot(coords[:, -1, 0], coords[:, -1, 1])
    return wps, _logit(dist <= arrival_steps * speed)


def straight_to_target(
    coords: np.ndarray, arrival_steps: float = DEFAULT_ARRIVAL_STEPS, horizon: int = HORIZON
) -> tuple[np.ndarray, np.ndarray]:
    coords = np.asarray(coords, dtype=np.float64)
    target = coords[:, -1]
    dist = np.hypot(target[:, 0], target[:, 1])
    unit = np.where(dist[:, None] > ZERO, target / np.maximum(dist, ZERO)[:, None], 0.0)
    k = np.arange(1, horizon + 1, dtype=np.float64)[None, :]
    along = np.minimum(k, dist[:, None])
    return along[..., None] * unit[:, None, :], _logit(dist <= arrival_steps)


BASELINES: dict[str, tuple[Baseline, str]] = {
    "constant velocity": (constant_velocity, "repeats the last observed step five times"),
    "straight to target": (straight_to_target, "walks one step unit per step straight at the target"),
}


def arrival_steps_of(info: dict) -> float:
    """The arrival horizon (label steps) of an evaluation set, from its stored sample config."""
    try:
        return float(info["sample_config"]["arrived_steps"][1])
    except (KeyError, TypeError, IndexError):
        return DEFAULT_ARRIVAL_STEPS
