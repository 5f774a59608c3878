"""GNM, ViNT and NoMaD deployed as the reference deploys them: on a topological map of goal images.

Before a route is driven, its map is recorded (`record_topomap`, the reference's `create_topomap`): the camera's
view every `spacing_m` metres along the route's walkable path, facing along it (perfect localisation, the
crowd where it is at the start). While driving, `TopomapPlanner.plan` localises the robot on the map by the
predicted temporal distance from its context frames to the nodes within `radius` of the last closest node,
takes the closest one — or, once that is within `close_threshold` label steps, the next — and returns that
node's predicted waypoints (step units × the robot's step length, agent frame at the pose) to our controller.
The GPS sub-goal is not used for steering; at the last node within the threshold the planner reports arrival.

Context frames are the frames nearest the slot times t − (C − 1 − i) / rate (the oldest stands in before enough
history exists), as CityWalker's `Navigator` keeps its encoded frames.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
import torch

from citywalker.deploy.fusion import Pose
from citywalker.deploy.navigator import PLANNERS, Plan, _TimeOrder, check_frame, check_pose_goal
from citywalker.deploy.robot import RobotConfig


@dataclass
class Topomap:
    """positions (N, 2) local metres (east, north) of the nodes; frames N × (H, W, 3) uint8 RGB."""

    positions: np.ndarray
    frames: list[np.ndarray]


def record_topomap(env, spacing_m: float = 2.0) -> Topomap:
    """The map of the env's current route (module docstring); the last node is the goal."""
    path = env.path
    s = list(np.arange(0.0, path.length, spacing_m)) + [path.length]
    pts = [np.asarray(path.at(x), dtype=np.float64) for x in s]
    frames = [
        env.render_at(p[0], p[1], path.heading_at(min(x, path.length - 1e-6))) for p, x in zip(pts, s, strict=True)
    ]
    return Topomap(np.stack(pts), frames)


def _tensor(frame: np.ndarray) -> torch.Tensor:
    x = torch.from_numpy(np.ascontiguousarray(frame)).permute(2, 0, 1).float()
    return x / 255.0 if frame.dtype == np.uint8 else x


class TopomapPlanner:
    """A GNM / ViNT / NoMaD policy on a topological map (module docstring); `prepare(env)` records the map."""

    def __init__(
        self,
        policy,
        step_length: float,
        spacing_m: float = 2.0,
        radius: int = 4,
        close_threshold: float = 3.0,
        max_pose_age: float = 3.0,
        seed: int = 0,
    ):
        self.policy, self.step_length = policy, float(step_length)
        self.spacing_m, self.radius, self.close_threshold = spacing_m, radius, close_threshold
        self.max_pose_age, self.seed = max_pose_age, seed
        spec = policy.spec
        self.rate_hz, self.context = float(spec.label_rate_hz), spec.context
        self.topomap: Topomap | None = None
        self._nodes: torch.Tensor | None = None
        self.reset()

    def prepare(self, env) -> None:
        """Record the route's map from the env (before its episode starts)."""
        self.topomap = record_topomap(env, self.spacing_m)
        self._nodes = self.policy.preprocess(torch.stack([_tensor(f) for f in self.topomap.frames])[:, None])

    def reset(self) -> None:
        self.frames: deque[tuple[float, torch.Tensor]] = deque()
        self.closest = 0
        self._order = _TimeOrder("frame")
        self._gen = torch.Generator().manual_seed(self.seed)

    def plan(self, t: float, frame: np.ndarray, pose: Pose, goal: np.ndarray) -> Plan:
        if self._nodes is None:
            raise RuntimeError("TopomapPlanner: record the route's map first (prepare(env))")
        check_frame(frame)
        check_pose_goal(t, pose, goal, self.max_pose_age)
        self._order.check(t)
        self._order.commit(t)
        self.frames.append((t, self.policy.preprocess(_tensor(frame)[None, None])[0]))
        span = (self.context - 1) / self.rate_hz
        while len(self.frames) > 1 and self.frames[1][0] <= t - span:
            self.frames.popleft()
        ft = np.array([ti for ti, _ in self.frames])
        slots = t - np.arange(self.context - 1, -1, -1) / self.rate_hz
        obs = torch.cat([self.frames[int(np.argmin(np.abs(ft - s)))][1] for s in slots])[None]
        n = len(self._nodes)
        lo, hi = max(self.closest - self.radius, 0), min(self.closest + self.radius, n - 1)
        with torch.no_grad():
            closest, chosen, dist, wp = self.policy.family.localize(
                self.policy.network,
                obs.to(self.policy.device),
                self._nodes[lo : hi + 1].to(self.policy.device),
                self.close_threshold,
                self._gen,
            )
        self.closest = lo + closest
        from citywalker.geometry import robot_to_agent

        waypoints = robot_to_agent(wp.double().cpu().numpy()) * self.step_length
        at_goal = lo + chosen == n - 1 and float(dist[chosen]) < self.close_threshold
        return Plan(t, pose, waypoints, 1.0 if at_goal else None, 1.0 / self.rate_hz)


@dataclass
class TopomapPlannerConfig:
    """A GNM / ViNT / NoMaD checkpoint on a topological map (the reference's `navigate.py` settings).

    Attributes:
        checkpoint: the policy checkpoint (its family must match the planner's name).
        spacing_m: metres between the map's nodes.
        radius: nodes on either side of the last closest one compared each step (the reference's 4).
        close_threshold: label steps within which a node counts as reached (the reference's 3).
        step_length_m: metres per label step; None = the robot's cruise speed ÷ the checkpoint's label rate.
        max_pose_age_s: seconds a pose may lag its frame.
        device: torch device.
    """

    checkpoint: str = ""
    spacing_m: float = 2.0
    radius: int = 4
    close_threshold: float = 3.0
    step_length_m: float | None = None
    max_pose_age_s: float = 3.0
    device: str = "cpu"

    def validate(self) -> None:
        if not self.checkpoint:
            raise ValueError("a topological-map planner needs a checkpoint of its family")
        if not self.spacing_m > 0 or self.radius < 1 or not self.close_threshold >= 0:
            raise ValueError(f"need spacing_m > 0, radius ≥ 1, close_threshold ≥ 0, got {self}")


def _topomap_planner(family: str):
    def build(cfg: TopomapPlannerConfig, robot: RobotConfig) -> TopomapPlanner:
        from citywalker.models.checkpoint import CheckpointError
        from citywalker.models.policy import load_policy

        policy = load_policy(cfg.checkpoint, device=cfg.device)
        if getattr(policy.config, "family", "citywalker") != family:
            raise CheckpointError(f"{cfg.checkpoint}: a {policy.config.family} checkpoint, not {family}")
        step = cfg.step_length_m if cfg.step_length_m is not None else robot.step_length(policy.spec)
        return TopomapPlanner(policy, step, cfg.spacing_m, cfg.radius, cfg.close_threshold, cfg.max_pose_age_s)

    return build


for _name in ("gnm", "vint", "nomad"):
    PLANNERS.register(_name, config=TopomapPlannerConfig)(_topomap_planner(_name))

__all__ = ["Topomap", "TopomapPlanner", "TopomapPlannerConfig", "record_topomap"]
