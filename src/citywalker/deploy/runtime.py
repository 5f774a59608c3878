"""One control step of the live loop: read the robot → estimate the pose → (re)plan → advance the route →
control → command. The same loop drives a real robot and the simulator.

The planner may run slower than the controller (`plan_hz`): between plans the latest waypoints are carried over
into the robot's current agent frame, and the controller's frame timeout applies to the age of the frame the plan
was made from. A plan is made only from a frame newer than the last plan's, so a camera slower than the control
loop carries plans over instead of re-planning on the same frame. Bad or stale input never crashes the loop: the
robot is stopped and the step says why. A `guard` (`citywalker.deploy.safety.RedLightStop`) may hold the robot
whatever the plan says (status `red_light`). While it holds, nothing is planned; on release a planner with a
`resume_after_hold(t, pose_t)` method (the `Navigator`) is told, so that the hold does not enter its history.
A plan that `stands` (a policy's learned stop head) holds the robot where it is (status `stop_head`) while it is in
use, turning it on the spot to face its target (`Controller.face`: a robot that stopped at an angle to the crossing
would keep its signal at the edge of the frame); the planner goes on planning, so that its stop head sees the light
change.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from citywalker.deploy.controller import Command, Controller
from citywalker.deploy.fusion import Estimator, Pose
from citywalker.deploy.navigator import NavigatorInputError, Plan, Planner, StaleInputError
from citywalker.deploy.robot import Robot
from citywalker.deploy.route import RouteTracker
from citywalker.geometry import to_agent_frame

if TYPE_CHECKING:
    from citywalker.deploy.safety import RedLightStop


@dataclass(frozen=True)
class Step:
    """What one control step did: the pose, the plan in use (new or carried over), the command and the
    sub-goal index after the step. `status` is the command's status, `no_position` before a first fix,
    `stale_position: …` / `bad_input: …` (with the reason) when the planner refused its input, `red_light`
    when the guard held the robot, or `stop_head` when the plan in use stands (`Plan.stands`)."""

    t: float
    pose: Pose | None
    plan: Plan | None
    new_plan: bool
    command: Command
    goal_index: int
    status: str


class Runtime:
    """Wires a robot, a pose estimator, a planner, a route tracker and a controller."""

    def __init__(
        self,
        robot: Robot,
        planner: Planner,
        estimator: Estimator,
        tracker: RouteTracker,
        controller: Controller | None = None,
        plan_hz: float | None = None,
        guard: RedLightStop | None = None,
    ):
        self.robot, self.planner, self.estimator, self.tracker = robot, planner, estimator, tracker
        self.guard = guard
        self.controller = controller or Controller()
        self.plan_period = 0.0 if not plan_hz else 1.0 / plan_hz
        self.plan: Plan | None = None
        self._replan = True
        self._held = False

    def _due(self, t: float) -> bool:
        if self.plan is not None and t <= self.plan.t:
            return False  # no frame since the last plan (a camera slower than the control loop): carry it over
        return self._replan or self.plan is None or t - self.plan.t >= self.plan_period - 1e-9

    def step(self) -> Step:
        reading = self.robot.read()
        pose = self.estimator.update(reading.sensors)
        if pose is None:
            self.robot.command(0.0, 0.0)
            stop = Command(0.0, 0.0, "no_position")
            return Step(reading.t, None, None, False, stop, self.tracker.index, "no_position")
        new_plan, status = False, None
        guarded = self.guard is not None and not self.tracker.done
        if guarded and self.guard.stop(reading.frame_t, reading.frame, pose, self.tracker.ahead()):
            # held whatever the plan says: no plan, so the planner's history does not fill with a standstill
            # that it did not choose (a policy trained on walkers keeps standing once its history stands)
            self._held = True
            self.tracker.update(pose.xy, None)
            self.robot.command(0.0, 0.0)
            held = Command(0.0, 0.0, "red_light")
            return Step(reading.t, pose, self.plan, False, held, self.tracker.index, "red_light")
        if self._held:
            self._held, self._replan = False, True
            resume = getattr(self.planner, "resume_after_hold", None)
            if resume is not None:
                resume(reading.frame_t, pose.t)
        if not self.tracker.done and self._due(reading.frame_t):
            try:
                self.plan = self.planner.plan(reading.frame_t, reading.frame, pose, self.tracker.target(pose.xy))
                new_plan, self._replan = True, False
            except StaleInputError as e:
                status, stop = f"stale_position: {e}", "stale_position"
            except NavigatorInputError as e:
                status, stop = f"bad_input: {e}", "bad_input"
        before = self.tracker.index
        self.tracker.update(pose.xy, self.plan.arrival_prob if new_plan else None)
        if self.tracker.index != before:
            self._replan = True  # the plan aimed at the old sub-goal (still close by): re-plan next step
        if status is None and self.plan is not None and self.plan.stands and not self.tracker.done:
            target = to_agent_frame(self.tracker.target(pose.xy), pose.xy, pose.heading)
            command = self.controller.face(target, reading.t, self.plan.t, pose.t, "stop_head")
            status = command.status
        elif status is not None:
            command = Command(0.0, 0.0, stop)
        else:
            waypoints = None if self.plan is None else carried_waypoints(self.plan, pose)
            command = self.controller.command(
                waypoints,
                now=reading.t,
                frame_time=None if self.plan is None else self.plan.t,
                position_time=pose.t,
                arrived=self.tracker.done,
                dt=None if self.plan is None else self.plan.dt,
            )
            status = command.status
        self.robot.command(command.v, command.omega)
        return Step(reading.t, pose, self.plan, new_plan, command, self.tracker.index, status)


def carried_waypoints(plan: Plan, pose: Pose) -> np.ndarray:
    """(5, 2) a plan's waypoints seen from a later pose (agent frame at `pose`, metres)."""
    return to_agent_frame(plan.world(), pose.xy, pose.heading)
