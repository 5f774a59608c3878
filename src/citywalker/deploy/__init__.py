"""Deployment: the live runtime that drives a robot along a GPS route with the CityWalker policy.

- `route`: GPS waypoints from CSV / GPX / GeoJSON → local metres; `RouteTracker` advances the sub-goal.
- `fusion`: pose from GPS, odometry, or a Kalman fusion of both (`build_estimator`).
- `navigator`: `Navigator` (policy + rolling caches of encoded frames and positions) and `StraightPlanner`.
- `controller`: waypoints → (v, ω) with limits, look-ahead, watchdog and stop on arrival.
- `robot`: the `Robot` interface (read, command, stop) and `SimRobot`.
- `runtime`: one control step / one episode wiring all of the above.
- `gps_server`: `citywalker serve-gps`, the phone GPS page (imports aiohttp only when used).
- `closed_loop`: `citywalker closed-loop`, the benchmark in the simulator.
"""

from citywalker.deploy.controller import Command, Controller, ControllerConfig
from citywalker.deploy.fusion import (
    FusedEstimator,
    FusionConfig,
    GpsEstimator,
    OdometryEstimator,
    Pose,
    Sensors,
    build_estimator,
)
from citywalker.deploy.navigator import Navigator, NavigatorInputError, Plan, StaleInputError, StraightPlanner
from citywalker.deploy.robot import Reading, Robot, SimRobot
from citywalker.deploy.route import Route, RouteError, RouteTracker, load_route

__all__ = [
    "Command",
    "Controller",
    "ControllerConfig",
    "FusedEstimator",
    "FusionConfig",
    "GpsEstimator",
    "Navigator",
    "NavigatorInputError",
    "OdometryEstimator",
    "Plan",
    "Pose",
    "Reading",
    "Robot",
    "Route",
    "RouteError",
    "RouteTracker",
    "Sensors",
    "SimRobot",
    "StaleInputError",
    "StraightPlanner",
    "build_estimator",
    "load_route",
]
