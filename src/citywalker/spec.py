"""What a policy's inputs and outputs mean: label rate, context, horizon, target range, coordinate units.

One `PolicySpec` is resolved when training starts — from the training data's sample settings and datasets — and
stored in every checkpoint (`citywalker.models.checkpoint.PolicyConfig.spec`). Evaluation, the runtime, the
closed loop and export read these values from the checkpoint only; nothing downstream re-types them, so a model
trained on 2 Hz labels runs at 2 Hz without anyone passing a flag.

Coordinates are in step units: metres (or VO units) divided by a step length, the distance covered in one label
step. In training that is each clip segment's mean step; at run time the robot's own (its cruise speed ÷ the label
rate). `step_stats` records what the training data's step lengths were, so a deployer can compare.

At the bottom of the package: it imports nothing of ours but the error types.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

CONTEXT = 5
"""past observations and positions t−4 … t (the paper's)"""
HORIZON = 5
"""predicted waypoints t+1 … t+5 (the paper's)"""


@dataclass
class StepStats:
    """The training data's step lengths, one value per clip segment (its mean step at the label rate).

    Attributes:
        units: `metres` (simulator and expert data), `vo` (web videos: visual odometry's arbitrary scale, one per
            clip), or `mixed` (both kinds in one run).
        mean: mean over segments.
        std: standard deviation over segments.
        p05: 5th percentile.
        p95: 95th percentile.
        segments: how many segments.
    """

    units: Literal["metres", "vo", "mixed"]
    mean: float
    std: float
    p05: float
    p95: float
    segments: int

    @classmethod
    def of(cls, lengths: Any, units: Literal["metres", "vo", "mixed"]) -> StepStats:
        """Statistics of per-segment step lengths (a non-empty sequence of positive numbers)."""
        x = np.asarray(lengths, dtype=np.float64).reshape(-1)
        if x.size == 0:
            raise ValueError("StepStats.of: no step lengths")
        p05, p95 = np.percentile(x, [5, 95])
        return cls(units, float(x.mean()), float(x.std()), float(p05), float(p95), int(x.size))


@dataclass
class PolicySpec:
    """The meaning of a policy's inputs and outputs (see the module docstring). Every field is required: a
    checkpoint that lacks one is refused with the field's name.

    Attributes:
        label_rate_hz: label steps per second: the context frames and the predicted waypoints are 1 / rate s apart.
        context: past frames and positions the policy reads (t−context+1 … t).
        horizon: waypoints it predicts (t+1 … t+horizon).
        arrived_steps: (lo, hi) label steps ahead at which training targets counted as arrived.
        target_steps: (lo, hi) label steps ahead of the targets that were not yet arrived; `target_steps[1]` is the
            farthest target the policy ever saw, and farther ones are pulled in to it at run time.
        coordinates: `step`: positions divided by the step length (the only normalisation there is).
        step_stats: the training data's step lengths, or None where the data has none (the synthetic task, an
            imported checkpoint whose config does not say).
        image: the encoder's preprocessing and weights identity (its `describe()`), for exported models that run
            without our encoder classes.
        goal: what the target is: `point` (the last entry of `coords`, step units; CityWalker) or `image` (a goal
            image, the frame at the target's time: GNM, ViNT, NoMaD). For image goals `target_steps` is the range
            of the goal's temporal distance (label steps) in training and `arrived_steps` the distances the policy
            counts as at the goal.
    """

    label_rate_hz: float
    context: int
    horizon: int
    arrived_steps: tuple[int, int]
    target_steps: tuple[int, int]
    coordinates: Literal["step"]
    step_stats: StepStats | None
    image: dict[str, Any] = field(default_factory=dict)
    goal: Literal["point", "image"] = "point"

    def validate(self) -> None:
        if not self.label_rate_hz > 0:
            raise ValueError(f"label_rate_hz must be positive, got {self.label_rate_hz}")
        if self.context < 1 or self.horizon < 1:
            raise ValueError(f"context and horizon must be ≥ 1, got {self.context}, {self.horizon}")
        if self.goal == "image":
            if not 0 <= self.arrived_steps[0] <= self.arrived_steps[1] <= self.target_steps[1]:
                raise ValueError(
                    f"need 0 ≤ arrived_steps ≤ target_steps[1], got {self.arrived_steps}, {self.target_steps}"
                )
            if not 0 <= self.target_steps[0] <= self.target_steps[1]:
                raise ValueError(f"need 0 ≤ target_steps[0] ≤ target_steps[1], got {self.target_steps}")
            return
        if not 0 < self.arrived_steps[0] <= self.arrived_steps[1] < self.target_steps[0] <= self.target_steps[1]:
            raise ValueError(
                f"need 0 < arrived_steps ≤ … < target_steps ≤ …, got {self.arrived_steps}, {self.target_steps}"
            )

    @classmethod
    def reference(
        cls,
        label_rate_hz: float = 1.0,
        context: int = CONTEXT,
        horizon: int = HORIZON,
        step_stats: StepStats | None = None,
    ) -> PolicySpec:
        """The paper's settings (1 Hz labels, 5 + 5 steps, arrived targets 5–10 steps ahead, others 11–50): what
        the synthetic task, random test models and imported reference checkpoints were made with."""
        return cls(label_rate_hz, context, horizon, (5, 10), (11, 50), "step", step_stats)

    @property
    def period_s(self) -> float:
        """Seconds between label steps."""
        return 1.0 / self.label_rate_hz

    @property
    def max_target_steps(self) -> int:
        """The farthest target (label steps) the policy was trained with."""
        return self.target_steps[1]

    def step_length(self, speed_mps: float) -> float:
        """Metres a robot cruising at `speed_mps` covers in one label step (its step length at run time)."""
        if not speed_mps > 0:
            raise ValueError(f"speed must be positive, got {speed_mps}")
        return speed_mps / self.label_rate_hz


__all__ = ["CONTEXT", "HORIZON", "PolicySpec", "StepStats"]
