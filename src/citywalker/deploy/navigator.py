"""The runtime policy: from (camera frame, pose, current sub-goal) to metric waypoints and an arrival probability.

`Navigator` wraps a loaded `Policy`. Each call encodes only the newest frame and keeps a time-stamped cache of
encoded frames and of positions covering the model's context (its checkpoint's `PolicySpec`: 5 observations at
the label rate, 1 Hz for the paper's model: t−4 s … t). For each context slot it takes the cached frame nearest in
time and the position interpolated at that time (before enough history exists, the oldest entry stands in — the
robot "was standing still"). Positions and the target are expressed in the current agent frame (x right,
y forward) and divided by the robot's own step length — metres it covers per label step, its cruise speed ÷ the
label rate unless given — the model's step units; the predicted waypoints are multiplied back, so they come out
in metres, spaced `Plan.dt` = one label period apart. Targets farther than the farthest the policy was trained
with (`spec.target_steps[1]`) are pulled in along their direction. A policy with a stop head
(`ModelConfig.stop_head`) stands while it says so: when its stop probability reaches `stop_threshold` the
waypoints are all the current position (the controller stops); the history keeps flowing. A hold by a safety
layer does not enter the history (`resume_after_hold`).

Inputs are checked every call: frame shape / dtype / range, finite poses, time order, and the age of the pose
relative to the frame; bad input raises `NavigatorInputError` (stale pose: `StaleInputError`) instead of
producing silent garbage.

`StraightPlanner` has the same interface and walks straight at the sub-goal: the closed-loop baseline.

Planners are registered by name (`PLANNERS`: `policy`, `straight`, `expert` — the simulator's ground-truth
ceiling, `citywalker.deploy.expert` —, and `gnm`, `vint`, `nomad` on a topological map of goal images,
`citywalker.deploy.topomap`; other packages add theirs through the entry point group `citywalker.planners`) and
built for a robot: `build_planner("policy", {"checkpoint": PATH}, robot)`.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
import torch

from citywalker.deploy.fusion import Pose
from citywalker.deploy.robot import RobotConfig
from citywalker.errors import CitywalkerError
from citywalker.geometry import from_agent_frame, to_agent_frame
from citywalker.registry import Registry
from citywalker.spec import HORIZON


class NavigatorInputError(CitywalkerError, ValueError):
    """Input the navigator refuses (wrong shape, NaN, time going backwards)."""


class StaleInputError(NavigatorInputError):
    """A pose too old (or from the future) relative to the frame it should go with."""


@dataclass(frozen=True)
class Plan:
    """One prediction.

    Attributes:
        t: seconds, the frame time it was made for.
        pose: the pose it was made from (its agent frame is the waypoints' frame).
        waypoints: (H, 2) metres in the agent frame at `pose` (x right, y forward), one label step apart.
        arrival_prob: probability that the sub-goal is reached, or None when the planner has no arrival head.
        dt: seconds between consecutive waypoints (the policy's label period).
        stop_prob: probability that the robot must stand now, from a policy's stop head (None without one).
        stands: the stop head says stand (`stop_prob` ≥ the navigator's `stop_threshold`): the runtime holds the
            robot still while this plan is in use. Its zeroed waypoints are not a target: carried to a later
            pose they would lie behind a robot still rolling to a halt and turn it away from what made it stop.
    """

    t: float
    pose: Pose
    waypoints: np.ndarray
    arrival_prob: float | None
    dt: float
    stop_prob: float | None = None
    stands: bool = False

    def world(self) -> np.ndarray:
        """(5, 2) waypoints in local metres (east, north)."""
        return from_agent_frame(self.waypoints, self.pose.xy, self.pose.heading)


class Planner(Protocol):
    def reset(self) -> None: ...

    def plan(self, t: float, frame: np.ndarray, pose: Pose, goal: np.ndarray) -> Plan: ...


def check_frame(frame: np.ndarray) -> None:
    """A frame must be (H, W, 3) RGB, uint8 or float in [0, 1], finite."""
    if not isinstance(frame, np.ndarray):
        raise NavigatorInputError(f"frame must be a numpy array (H, W, 3), got {type(frame).__name__}")
    if frame.ndim != 3 or frame.shape[2] != 3 or min(frame.shape[:2]) < 8:
        raise NavigatorInputError(f"frame must be (H, W, 3) RGB with H, W ≥ 8, got shape {frame.shape}")
    if frame.dtype != np.uint8:
        if not np.issubdtype(frame.dtype, np.floating):
            raise NavigatorInputError(f"frame must be uint8 or float in [0, 1], got dtype {frame.dtype}")
        if not np.all(np.isfinite(frame)) or frame.min() < 0.0 or frame.max() > 1.0:
            raise NavigatorInputError("float frame must be finite and in [0, 1]")


MAX_POSE_LEAD_S = 0.25
"""seconds a pose may be newer than its frame: a live robot's odometry runs ahead of its camera by the camera's
latency; more than this means two clocks"""


def check_pose_goal(t: float, pose: Pose, goal: np.ndarray, max_age: float) -> np.ndarray:
    """Validate the frame time, the pose (finite, not older than `max_age` s, at most `MAX_POSE_LEAD_S` after `t`)
    and the goal (2,)."""
    if not math.isfinite(t):
        raise NavigatorInputError(f"frame time must be finite, got {t}")
    if not all(math.isfinite(v) for v in (pose.t, pose.east, pose.north, pose.heading)):
        raise NavigatorInputError(f"pose must be finite, got {pose}")
    if pose.t > t + MAX_POSE_LEAD_S:
        raise StaleInputError(f"pose at t={pose.t:.3f} s is newer than the frame at t={t:.3f} s (clocks differ?)")
    if t - pose.t > max_age:
        raise StaleInputError(f"pose is {t - pose.t:.2f} s older than the frame (limit {max_age:g} s)")
    g = np.asarray(goal, dtype=np.float64)
    if g.shape != (2,) or not np.all(np.isfinite(g)):
        raise NavigatorInputError(f"goal must be 2 finite metres (east, north), got {goal!r}")
    return g


class _TimeOrder:
    """Refuses times that do not increase; `check` first, `commit` once the whole input is accepted."""

    def __init__(self, what: str):
        self.what, self.last = what, -math.inf

    def check(self, t: float) -> None:
        if t <= self.last:
            raise NavigatorInputError(f"{self.what} time {t:.3f} s is not after the previous one ({self.last:.3f} s)")

    def commit(self, t: float) -> None:
        self.last = t


class Navigator:
    """The CityWalker policy at run time (see the module docstring).

    Args:
        policy: a loaded `citywalker.models.policy.Policy` (`.encoder`, `.predict_features`, `.spec`).
        step_length: metres the robot covers per label step (`RobotConfig.step_length(policy.spec)`).
        max_pose_age: seconds a pose may lag the frame (phone GPS: one fix a second, some dropped).
        stop_threshold: stop probability at which a policy with a stop head stands.
    """

    def __init__(self, policy, step_length: float, max_pose_age: float = 3.0, stop_threshold: float = 0.5):
        if not step_length > 0:
            raise ValueError(f"step_length must be positive metres, got {step_length}")
        spec = policy.spec
        self.policy = policy
        self.step_length = float(step_length)
        self.rate_hz = float(spec.label_rate_hz)
        self.context, self.horizon = spec.context, spec.horizon
        self.max_target_steps = float(spec.max_target_steps)
        self.max_pose_age = float(max_pose_age)
        self.stop_threshold = float(stop_threshold)
        self.span = (self.context - 1) / self.rate_hz
        self.reset()

    @classmethod
    def from_checkpoint(
        cls,
        path: str | Path,
        robot: RobotConfig,
        step_length: float | None = None,
        device: str = "cpu",
        max_pose_age: float = 3.0,
    ) -> Navigator:
        """Load a policy for `robot`: the label rate, context and target range come from the checkpoint, the step
        length is `step_length` or the robot's cruise speed ÷ the label rate."""
        from citywalker.models.policy import load_policy

        policy = load_policy(path, device=device)
        step = step_length if step_length is not None else robot.step_length(policy.spec)
        return cls(policy, step, max_pose_age)

    def reset(self) -> None:
        """Forget the history (a new route or a relocated robot)."""
        self.features: deque[tuple[float, torch.Tensor]] = deque()
        self.positions: deque[tuple[float, np.ndarray]] = deque()
        self._frames = _TimeOrder("frame")
        self._last_pose_t = -math.inf

    def resume_after_hold(self, t: float, pose_t: float) -> None:
        """The robot was held since the last plan by something other than the policy (a safety layer): move the
        history forward by the held time, so that the context shows the motion before the hold rather than a
        standstill the policy did not choose — trained on walkers, it keeps standing once its history stands.
        `t` is the next plan's frame time, `pose_t` its pose time. The robot stood where the last plan saw it,
        so that plan's frame and position make way for the next plan's."""
        if not self.features or not self.positions:
            return
        shift = min(t - self.features[-1][0], pose_t - self._last_pose_t)
        if shift <= 0:
            return
        self.features = deque((ti + shift, f) for ti, f in list(self.features)[:-1])
        self.positions = deque((ti + shift, p) for ti, p in list(self.positions)[:-1])
        self._last_pose_t = self.positions[-1][0] if self.positions else -math.inf

    def _encode(self, frame: np.ndarray) -> torch.Tensor:
        x = torch.from_numpy(np.ascontiguousarray(frame)).permute(2, 0, 1).unsqueeze(0)
        x = x.float() / 255.0 if frame.dtype == np.uint8 else x.float()
        return self.policy.encoder(x.to(self.policy.device))[0]

    def _prune(self, buf: deque, t: float) -> None:
        # keep the newest entry at or before the oldest slot time, so interpolation there stays possible
        while len(buf) > 1 and buf[1][0] <= t - self.span:
            buf.popleft()

    def slot_times(self, t: float) -> np.ndarray:
        """(C,) the context times t−(C−1)/rate … t."""
        return t - np.arange(self.context - 1, -1, -1) / self.rate_hz

    def _slot_features(self, times: np.ndarray) -> torch.Tensor:
        ft = np.array([ti for ti, _ in self.features])
        idx = [int(np.argmin(np.abs(ft - ti))) for ti in times]
        return torch.stack([self.features[i][1] for i in idx])

    def _slot_positions(self, times: np.ndarray) -> np.ndarray:
        pt = np.array([ti for ti, _ in self.positions])
        pxy = np.stack([p for _, p in self.positions])
        return np.stack([np.interp(times, pt, pxy[:, 0]), np.interp(times, pt, pxy[:, 1])], axis=1)

    def coords(self, t: float, pose: Pose, goal: np.ndarray) -> np.ndarray:
        """(C + 1, 2) model input: positions at the slot times and the target, agent frame at `pose`, step units."""
        past = self._slot_positions(self.slot_times(t))
        past[-1] = pose.xy
        pts = to_agent_frame(np.vstack([past, goal[None]]), pose.xy, pose.heading) / self.step_length
        r = float(np.linalg.norm(pts[-1]))
        if r > self.max_target_steps:
            pts[-1] *= self.max_target_steps / r
        return pts

    @torch.no_grad()
    def plan(self, t: float, frame: np.ndarray, pose: Pose, goal: np.ndarray) -> Plan:
        """Frame (H, W, 3) RGB taken at `t` s, pose (metres east/north, heading) at `pose.t` ≤ t, sub-goal (2,)
        metres east/north → `Plan` (waypoints in metres, agent frame at `pose`)."""
        check_frame(frame)
        g = check_pose_goal(t, pose, goal, self.max_pose_age)
        self._frames.check(t)
        if pose.t < self._last_pose_t:
            raise NavigatorInputError(f"pose time {pose.t:.3f} s goes back (previous {self._last_pose_t:.3f} s)")
        self._frames.commit(t)
        self.features.append((t, self._encode(frame)))
        if pose.t > self._last_pose_t:
            self.positions.append((pose.t, pose.xy))
            self._last_pose_t = pose.t
        self._prune(self.features, t)
        self._prune(self.positions, t)
        obs = self._slot_features(self.slot_times(t)).unsqueeze(0)
        coords = torch.as_tensor(self.coords(t, pose, g), dtype=torch.float32).unsqueeze(0)
        out = self.policy.outputs(obs, coords)
        waypoints = out.waypoints[0].double().cpu().numpy() * self.step_length
        stop = None if out.stop_logits is None else float(torch.sigmoid(out.stop_logits[0, 0]))
        stands = stop is not None and stop >= self.stop_threshold
        if stands:
            waypoints = np.zeros_like(waypoints)
        arrival = float(torch.sigmoid(out.arrival_logits[0, 0]))
        return Plan(t, pose, waypoints, arrival, 1.0 / self.rate_hz, stop, stands)


class StraightPlanner:
    """Baseline: `horizon` waypoints on the straight line to the sub-goal, `step_length` metres and `dt` seconds
    apart (the robot's cruise speed); no arrival head."""

    def __init__(self, step_length: float, dt: float = 1.0, horizon: int = HORIZON, max_pose_age: float = 3.0):
        if not step_length > 0 or not dt > 0:
            raise ValueError(f"step_length and dt must be positive, got {step_length}, {dt}")
        self.step_length, self.dt, self.horizon = float(step_length), float(dt), int(horizon)
        self.max_pose_age = max_pose_age
        self.reset()

    def reset(self) -> None:
        self._frames = _TimeOrder("frame")

    def plan(self, t: float, frame: np.ndarray, pose: Pose, goal: np.ndarray) -> Plan:
        check_frame(frame)
        g = check_pose_goal(t, pose, goal, self.max_pose_age)
        self._frames.check(t)
        self._frames.commit(t)
        rel = to_agent_frame(g, pose.xy, pose.heading)
        d = float(np.linalg.norm(rel))
        steps = np.minimum(np.arange(1, self.horizon + 1) * self.step_length, d)
        unit = rel / d if d > 1e-9 else np.array([0.0, 1.0])
        return Plan(t, pose, steps[:, None] * unit[None], None, self.dt)


@dataclass
class PolicyPlannerConfig:
    """The `policy` planner: a checkpoint through `Navigator`.

    Attributes:
        checkpoint: the policy checkpoint.
        step_length_m: metres per label step; None = the robot's cruise speed ÷ the checkpoint's label rate.
        max_pose_age_s: seconds a pose may lag its frame.
        device: torch device.
    """

    checkpoint: str = ""
    step_length_m: float | None = None
    max_pose_age_s: float = 3.0
    device: str = "cpu"

    def validate(self) -> None:
        if not self.checkpoint:
            raise ValueError("the policy planner needs a checkpoint (or run only the straight baseline)")


@dataclass
class StraightPlannerConfig:
    """The `straight` baseline.

    Attributes:
        step_length_m: metres between waypoints; None = the robot's cruise speed × `dt_s`.
        dt_s: seconds between waypoints.
        max_pose_age_s: seconds a pose may lag its frame.
    """

    step_length_m: float | None = None
    dt_s: float = 1.0
    max_pose_age_s: float = 3.0


PLANNERS: Registry[Planner] = Registry(
    "planner",
    "citywalker.planners",
    ["citywalker.deploy.navigator", "citywalker.deploy.expert", "citywalker.deploy.topomap"],
)


@PLANNERS.register("policy", config=PolicyPlannerConfig)
def _policy_planner(cfg: PolicyPlannerConfig, robot: RobotConfig) -> Navigator:
    return Navigator.from_checkpoint(cfg.checkpoint, robot, cfg.step_length_m, cfg.device, cfg.max_pose_age_s)


@PLANNERS.register("straight", config=StraightPlannerConfig)
def _straight_planner(cfg: StraightPlannerConfig, robot: RobotConfig) -> StraightPlanner:
    step = cfg.step_length_m if cfg.step_length_m is not None else robot.cruise_speed_mps * cfg.dt_s
    return StraightPlanner(step, cfg.dt_s, max_pose_age=cfg.max_pose_age_s)


def build_planner(name: str, options: dict | None, robot: RobotConfig) -> Planner:
    """A registered planner for `robot` (options: the fields of its config)."""
    return PLANNERS.build(name, options, robot)
