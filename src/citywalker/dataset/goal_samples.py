"""Goal-image samples, as GNM, ViNT and NoMaD are trained and as the paper tested them ("goal-images from our
collected data"): the goal is the frame k label steps ahead in the same track.

At step j of a track (`citywalker.dataset.samples.Track`, label-rate grid, step units):
- the context frames are rows j−C+1 … j, the goal frame row j+k, k drawn uniformly from `distance_steps`
  (inclusive; cut to the steps the track has left), and k is the distance label (label steps);
- the action labels are the walked positions t+1 … t+H in the ROS robot frame of the reference (x forward,
  y left; step units = the reference's positions ÷ its waypoint spacing) with each one's heading relative to
  the current one as (cos, sin), counter-clockwise positive;
- `action_mask` = 1 when k lies in `action_steps`: goals too far for the actions to mean "go there" train the
  distance only (the reference's `action` min/max_dist_cat).
The reference's negative mining (goals from other trajectories) is not drawn.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from citywalker.config import ConfigError
from citywalker.geometry import agent_to_robot, to_agent_frame, wrap_angle


@dataclass
class GoalSampleConfig:
    """Attributes:
    distance_steps: inclusive range of the goal's distance k (label steps ahead).
    action_steps: inclusive range of k whose actions are trained.
    """

    distance_steps: tuple[int, int] = (0, 20)
    action_steps: tuple[int, int] = (0, 10)

    def validate(self) -> None:
        d0, d1 = self.distance_steps
        a0, a1 = self.action_steps
        if not (0 <= d0 <= d1 and 0 <= a0 <= a1):
            raise ConfigError(
                f"need 0 ≤ lo ≤ hi for distance_steps and action_steps, got {self.distance_steps}, {self.action_steps}"
            )

    def __post_init__(self) -> None:
        self.distance_steps = tuple(self.distance_steps)  # type: ignore[assignment]
        self.action_steps = tuple(self.action_steps)  # type: ignore[assignment]
        self.validate()


@dataclass
class GoalSample:
    """rows (C + 1,): pose rows of the context frames then the goal; actions (H, 4) robot frame x, y (step units),
    cos, sin; distance: k; action_mask: 0 / 1."""

    clip_id: str
    rows: np.ndarray
    actions: np.ndarray
    distance: float
    action_mask: float


def draw_goal_sample(
    tr, j: int, rng: np.random.Generator, cfg: GoalSampleConfig, context: int, horizon: int
) -> GoalSample:
    """The goal-image sample at step j of a track (needs j ≥ context − 1 and horizon steps after j)."""
    lo, hi = cfg.distance_steps
    hi = min(hi, len(tr) - 1 - j)
    k = int(rng.integers(min(lo, hi), hi + 1))
    s, ahead = tr.step_length, slice(j + 1, j + 1 + horizon)
    xy = agent_to_robot(to_agent_frame(tr.xy[ahead], tr.xy[j], tr.heading[j]) / s)
    yaw = -wrap_angle(tr.heading[ahead] - tr.heading[j])  # the agent heading turns right, robot yaw turns left
    actions = np.concatenate([xy, np.cos(yaw)[:, None], np.sin(yaw)[:, None]], axis=1).astype(np.float32)
    rows = np.concatenate([tr.rows[j - context + 1 : j + 1], tr.rows[j + k : j + k + 1]])
    a0, a1 = cfg.action_steps
    return GoalSample(tr.clip_id, rows, actions, float(k), float(a0 <= k <= a1))
