"""What the robot saw and did, as a Rerun recording (`.rrd`, opened with the Rerun viewer: `rerun episode.rrd`).

`record_episode` drives one closed-loop episode in the simulator (as `citywalker closed-loop` does) and logs, on
the `sim_time` timeline, every control step:
- `camera/image`: the frame the runtime read;
- `world/route` (static): the route's waypoints, local metres (east, north);
- `world/plan`: the plan's predicted waypoints in the world (east, north), `world/truth` the true path so far,
  `world/estimate` the robot's belief, `world/gps` the fixes received;
- `control/v`, `control/omega` (scalars) and `control/status` (text): the command and why.
A user debugging a failure scrubs through it and sees where the plan and the truth part.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from citywalker.deploy.closed_loop import ClosedLoopConfig, episode_estimator
from citywalker.deploy.controller import Controller, ControllerConfig
from citywalker.deploy.navigator import build_planner
from citywalker.deploy.robot import SimRobot
from citywalker.deploy.route import Route, RouteTracker
from citywalker.deploy.runtime import Runtime
from citywalker.errors import MissingDependencyError


def _rerun():
    try:
        import rerun as rr
    except ModuleNotFoundError:
        raise MissingDependencyError("recording needs rerun-sdk (pip install 'citywalker[robot]')") from None
    return rr


def record_episode(
    out: str | Path,
    planner: str = "policy",
    planner_options: dict | None = None,
    scenario: str = "forward",
    seed: int = 0,
    config: ClosedLoopConfig | None = None,
) -> dict:
    """One episode into the recording `out`; returns its outcome, steps and time."""
    rr = _rerun()
    cfg = config or ClosedLoopConfig()
    robot = SimRobot.create(cfg.robot)
    try:
        robot.reset(seed=seed, scenario=scenario)
        route = Route.from_latlon(robot.route, robot.geo)
        tracker = RouteTracker.for_route(
            route, arrival_radius=cfg.goal_arrival_m, subgoal_arrival_radius=cfg.subgoal_arrival_m
        )
        plan = build_planner(planner, planner_options or {}, cfg.robot)
        step_length = getattr(plan, "step_length", cfg.robot.cruise_speed_mps)
        r = cfg.robot
        controller = Controller(ControllerConfig(max_v=r.max_v, max_omega=r.max_omega, lookahead=min(1.0, step_length)))
        runtime = Runtime(robot, plan, episode_estimator(cfg, route), tracker, controller)
        out = Path(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        rec = rr.RecordingStream("citywalker")
        rec.save(str(out))
        rec.log("world/route", rr.LineStrips2D([route.local]), rr.Points2D(route.local), static=True)
        gps, steps = [], 0
        while not robot.done and not tracker.done:
            reading = robot.read()
            rec.set_time("sim_time", duration=reading.t)
            rec.log("camera/image", rr.Image(reading.frame))
            fix = reading.sensors.gps
            if fix is not None and (not gps or fix.t > gps[-1][0]):
                gps.append((fix.t, *robot.geo.to_local(fix.lat, fix.lon)))
                rec.log("world/gps", rr.Points2D(np.array(gps)[:, 1:]))
            step = runtime.step()
            steps += 1
            truth = robot.env.episode.trajectory[:, 1:3]
            rec.log("world/truth", rr.LineStrips2D([truth]))
            if step.pose is not None:
                rec.log("world/estimate", rr.Points2D([step.pose.xy]))
            if step.plan is not None and step.new_plan:
                rec.log("world/plan", rr.Points2D(step.plan.world()), rr.LineStrips2D([step.plan.world()]))
            rec.log("control/v", rr.Scalars(step.command.v))
            rec.log("control/omega", rr.Scalars(step.command.omega))
            rec.log("control/status", rr.TextLog(step.status))
        rec.flush()
        ep = robot.env.episode
        return {
            "outcome": ep.outcome or ("stopped_short" if tracker.done else "timeout"),
            "steps": steps,
            "time": ep.time,
        }
    finally:
        robot.env.close()
