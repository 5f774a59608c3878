"""The closed loop's ceiling: the simulator's own expert driving the same routes through the same runtime.

`ExpertPlanner` is privileged: bound to a `SimRobot` for each episode (`bind`), it reads the true pose, the
route's planned path with its crossings, and the lights. It plans as the recording expert walks
(`citywalker.sim.drivers`): along the path with the lateral profile that keeps `clearance_m` from static
obstacles, and standing at the curb while `citywalker.sim.planner.must_wait` says so (red, or a green too short
to get across). Its waypoints are expressed from the true pose, so the controller drives the truth whatever the
position estimate says: GPS noise does not touch it. It does not avoid pedestrians (they give the robot a berth).
What it fails at, the policy cannot be blamed for; what it passes shows the route can be done.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from citywalker.deploy.fusion import Pose
from citywalker.deploy.navigator import PLANNERS, Plan, _TimeOrder, check_frame
from citywalker.deploy.robot import RobotConfig
from citywalker.geometry import to_agent_frame
from citywalker.sim.drivers import lateral_profile
from citywalker.sim.planner import must_wait
from citywalker.spec import HORIZON

WAIT_NEAR_M = (-0.2, 2.0)  # it stands when the curb of a crossing it must wait at is this close ahead (metres)


@dataclass
class ExpertPlannerConfig:
    """The `expert` planner (simulator only).

    Attributes:
        clearance_m: metres it keeps from static obstacles (the demo's expert keeps 0.8).
        dt_s: seconds between waypoints.
    """

    clearance_m: float = 0.8
    dt_s: float = 1.0

    def validate(self) -> None:
        if self.clearance_m < 0 or not self.dt_s > 0:
            raise ValueError("expert planner: clearance_m must be ≥ 0 and dt_s > 0")


class ExpertPlanner:
    """Ground-truth route following with waits at red (see the module docstring); `bind(robot)` each episode."""

    def __init__(self, speed: float, clearance: float = 0.8, dt: float = 1.0, horizon: int = HORIZON):
        if not speed > 0 or not dt > 0:
            raise ValueError(f"ExpertPlanner: speed and dt must be positive, got {speed}, {dt}")
        self.speed, self.clearance, self.dt, self.horizon = float(speed), float(clearance), float(dt), int(horizon)
        self.env = None
        self.reset()

    def bind(self, robot) -> None:
        """Take the episode just reset on `robot` (a `SimRobot`): its path, crossings, lights and true pose."""
        env = robot.env
        self.env, self.path = env, env.path
        self.prof_s, self.prof_o = lateral_profile(env.world, env.path, env.cfg.robot_radius_m, 0.0, self.clearance)
        self.reset()

    def reset(self) -> None:
        self._frames = _TimeOrder("frame")
        self.s = 0.0

    def plan(self, t: float, frame: np.ndarray, pose: Pose, goal: np.ndarray) -> Plan:
        """Waypoints along the planned path from the true pose (zeros while it must wait), in the agent frame of
        the true pose; `pose` (the estimate) only dates the plan."""
        if self.env is None:
            raise RuntimeError("ExpertPlanner: bind(robot) to a reset simulator first")
        check_frame(frame)
        self._frames.check(t)
        self._frames.commit(t)
        env, path = self.env, self.path
        true = env.pose
        here = np.array([true.x, true.y])
        self.s = max(self.s, path.project(here, self.s, window=5.0))
        if must_wait(env.world, path, self.s, env.t, self.speed, near=WAIT_NEAR_M):
            return Plan(t, pose, np.zeros((self.horizon, 2)), None, self.dt)
        s = np.minimum(self.s + self.speed * self.dt * np.arange(1, self.horizon + 1), path.length)
        pts = []
        for si in s:
            h = path.heading_at(si)
            right = np.array([np.cos(h), -np.sin(h)])
            pts.append(path.at(si) + float(np.interp(si, self.prof_s, self.prof_o)) * right)
        return Plan(t, pose, to_agent_frame(np.asarray(pts), here, true.heading), None, self.dt)


@PLANNERS.register("expert", config=ExpertPlannerConfig)
def _expert_planner(cfg: ExpertPlannerConfig, robot: RobotConfig) -> ExpertPlanner:
    return ExpertPlanner(robot.cruise_speed_mps, cfg.clearance_m, cfg.dt_s)
