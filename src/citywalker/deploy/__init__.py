"""Deployment: the live runtime that drives a robot along a GPS route with the CityWalker policy.

- `route`: GPS waypoints from CSV / GPX / GeoJSON → local metres; `RouteTracker` advances the sub-goal.
- `fusion`: pose from GPS, odometry, or a Kalman fusion of both (`build_estimator`).
- `navigator`: `Navigator` (policy + rolling caches of encoded frames and positions) and `StraightPlanner`.
- `controller`: waypoints → (v, ω) with limits, look-ahead, watchdog and stop on arrival.
- `robot`: the `Robot` interface (read, command, stop), `RobotConfig` (cruise speed, limits), the `ROBOTS` registry
  and `SimRobot`.
- `runtime`: one control step wiring all of the above.
- `gps_server`: `citywalker serve-gps`, the phone GPS page (imports aiohttp only when used).
- `closed_loop`: `citywalker closed-loop`, the benchmark in the simulator.

Names are imported on first use, so `import citywalker.deploy.route` does not pull in torch.
"""

from __future__ import annotations

from citywalker.lazy import lazy_namespace

__getattr__, __all__ = lazy_namespace(
    __name__,
    {
        "controller": "Command Controller ControllerConfig",
        "fusion": (
            "FusedEstimator FusionConfig GpsEstimator OdometryEstimator Pose Sensors build_estimator route_estimator"
        ),
        "navigator": "Navigator NavigatorInputError PLANNERS Plan StaleInputError StraightPlanner build_planner",
        "robot": "ROBOTS Reading Robot RobotConfig SimRobot SimRobotConfig build_robot",
        "route": "Route RouteError RouteTracker load_route",
        "runtime": "Runtime",
    },
)
