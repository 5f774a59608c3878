"""The control loop on a kinematic robot (a unicycle, no renderer): route following, watchdog, bad input."""

import math

import numpy as np
import pytest
from gps_fix import GEO, Fix

from citywalker.deploy import (
    Controller,
    ControllerConfig,
    Reading,
    RouteTracker,
    Sensors,
    StraightPlanner,
    build_estimator,
)
from citywalker.deploy.runtime import Runtime


class UnicycleRobot:
    """A robot in ~25 lines: the whole `Robot` interface (read, command, stop) over a unicycle model."""

    def __init__(self, dt=0.2, gps_until=math.inf, frame_shape=(32, 32, 3)):
        self.x = self.y = self.h = self.t = 0.0  # east, north, heading clockwise from north
        self.dt, self.gps_until, self.frame_shape = dt, gps_until, frame_shape
        self.commands = []

    def read(self) -> Reading:
        fix = None
        if self.t <= self.gps_until:
            lat, lon = GEO.to_latlon(np.array([self.x, self.y]))
            fix = Fix(math.floor(self.t + 1e-9), lat, lon, 1.0)  # a fix each second, dated at the second
        frame = np.zeros(self.frame_shape, np.uint8)
        return Reading(self.t, frame, self.t, Sensors(self.t, fix, None, self.h))

    def command(self, v, omega):
        self.commands.append((v, omega))
        self.h -= omega * self.dt  # ω > 0 turns left = heading (clockwise) decreases
        self.x += v * self.dt * math.sin(self.h)
        self.y += v * self.dt * math.cos(self.h)
        self.t += self.dt

    def stop(self):
        self.commands.append((0.0, 0.0))


def make(robot, waypoints, **tracker_kw):
    tracker = RouteTracker(np.array(waypoints, dtype=float), **tracker_kw)
    est = build_estimator("gps", GEO)
    ctl = Controller(ControllerConfig(max_v=1.0, max_omega=1.0))
    return Runtime(robot, StraightPlanner(1.0), est, tracker, ctl), tracker


def test_follows_a_route_with_a_turn_behind_and_stops_at_the_goal():
    robot = UnicycleRobot()
    # east 10 m, then back west and north: the second sub-goal lies behind the robot
    rt, tracker = make(robot, [[10.0, 0.0], [3.0, 6.0]], reach_radius=1.0, arrival_radius=2.0)
    statuses = []
    for _ in range(400):
        s = rt.step()
        statuses.append(s.status)
        if tracker.done:
            break
    assert tracker.done and s.status == "arrived" and robot.commands[-1] == (0.0, 0.0)
    assert math.hypot(robot.x - 3.0, robot.y - 6.0) < 1.5
    assert robot.t < 40  # ~18 m of route at ≤ 1 m/s, with turns on the spot


def test_watchdog_stops_when_gps_goes_silent():
    robot = UnicycleRobot(gps_until=3.0)
    rt, _ = make(robot, [[0.0, 50.0]])
    out = [rt.step() for _ in range(40)]
    moving = [s for s in out if s.command.v > 0]
    assert moving and all(s.t <= 3.0 + 3.0 + 1e-9 for s in moving)  # stale after the 3 s position timeout
    assert out[-1].command.is_stop and out[-1].command.status == "stale_position"


def test_bad_frames_stop_the_robot_without_crashing():
    robot = UnicycleRobot(frame_shape=(32, 32))  # a grey-scale camera: the planner refuses it
    rt, _ = make(robot, [[0.0, 50.0]])
    s = rt.step()
    assert s.command.is_stop and s.status.startswith("bad_input") and "shape" in s.status


def test_ros2_bridge_example_compiles_and_imports_where_rclpy_exists():
    import importlib.util
    import py_compile
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "examples" / "ros2_bridge.py"
    py_compile.compile(str(path), doraise=True)  # always: the file stays valid Python
    if importlib.util.find_spec("rclpy") is None:
        return  # no ROS 2 here: importing it needs rclpy and the message packages
    spec = importlib.util.spec_from_file_location("ros2_bridge", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert hasattr(mod.Ros2Robot, "read") and hasattr(mod.Ros2Robot, "command")


def test_a_guard_holds_the_robot_without_planning_and_the_planner_is_told_on_release():
    class Always:
        def __init__(self):
            self.calls = 0

        def stop(self, t, frame, pose, route_ahead):
            self.calls += 1
            assert route_ahead.shape == (2, 2)
            return t < 1.0

    class Recording(StraightPlanner):
        def __init__(self):
            super().__init__(1.0)
            self.plans, self.resumed = [], []

        def plan(self, t, frame, pose, goal):
            self.plans.append(t)
            return super().plan(t, frame, pose, goal)

        def resume_after_hold(self, t, pose_t):
            self.resumed.append((t, pose_t))

    robot = UnicycleRobot()
    rt, tracker = make(robot, [[0.0, 5.0], [0.0, 10.0]])
    rt.planner = planner = Recording()
    rt.guard = guard = Always()
    steps = [rt.step() for _ in range(10)]
    held = [s for s in steps if s.status == "red_light"]
    # 0 … 0.8 s held (5 steps of 0.2 s): stopped, nothing planned; released at 1.0 s: told once, then plans
    assert len(held) == 5 and all(s.command.is_stop and not s.new_plan for s in held)
    assert planner.plans[0] == pytest.approx(1.0) and planner.resumed == [(pytest.approx(1.0), pytest.approx(1.0))]
    assert steps[-1].status == "ok" and robot.y > 0.5 and guard.calls == 10


def test_a_plan_that_stands_holds_the_robot_still_while_it_is_in_use():
    """A stop head's plan (zeroed waypoints, `stands`) carried to a later pose lies behind a robot still rolling
    to a halt: the runtime must stand the robot still, not turn it back towards where the plan was made."""
    import dataclasses

    class StopsAt(StraightPlanner):
        """Walks north; its plan made at 1 s stands (like `Navigator` with a stop head)."""

        def plan(self, t, frame, pose, goal):
            p = super().plan(t, frame, pose, goal)
            if 0.5 < t < 1.5:
                return dataclasses.replace(p, waypoints=np.zeros_like(p.waypoints), stop_prob=0.9, stands=True)
            return p

    robot = UnicycleRobot()
    rt, tracker = make(robot, [[0.0, 5.0], [0.0, 10.0]])
    rt.plan_period = 1.0  # plans at 0, 1, 2 s: each carried over four 0.2 s control steps
    rt.planner = StopsAt(1.0)
    steps = [rt.step() for _ in range(15)]
    stood = [s for s in steps if s.status == "stop_head"]
    # the plan made at 1.0 s is in use for five steps: stopped, heading unchanged, then it walks on at 2.0 s
    assert [round(s.t, 1) for s in stood] == [1.0, 1.2, 1.4, 1.6, 1.8]
    assert all(s.command.is_stop for s in stood) and robot.h == 0.0
    assert steps[-1].status == "ok" and robot.y > 1.5 and not tracker.done


def test_a_robot_that_stands_turns_on_the_spot_to_face_its_target():
    """Standing at an angle to its target (45° to the right), the robot turns in place until it faces it within
    the controller's tolerance, and never moves forward while the plan stands."""
    import dataclasses
    import math

    class Stands(StraightPlanner):
        def plan(self, t, frame, pose, goal):
            p = super().plan(t, frame, pose, goal)
            return dataclasses.replace(p, waypoints=np.zeros_like(p.waypoints), stop_prob=0.9, stands=True)

    robot = UnicycleRobot()
    rt, _ = make(robot, [[5.0, 5.0], [10.0, 10.0]])
    rt.planner = Stands(1.0)
    steps = [rt.step() for _ in range(30)]
    assert {s.status for s in steps} == {"stop_head"} and all(s.command.v == 0.0 for s in steps)
    assert steps[0].command.omega < 0  # right turns are negative
    heading = math.degrees(robot.h)
    assert abs(heading - 45.0) <= math.degrees(rt.controller.config.face_tolerance) + 1e-6, heading
    assert steps[-1].command.omega == 0.0 and math.hypot(robot.x, robot.y) < 1e-9
