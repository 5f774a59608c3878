"""Deployment: the live runtime that drives a robot along a GPS route with the CityWalker policy.

- `route`: GPS waypoints from CSV / GPX / GeoJSON → local metres; `RouteTracker` advances the sub-goal.
- `fusion`: pose from GPS, odometry, or a Kalman fusion of both (`build_estimator`).
- `navigator`: `Navigator` (policy + rolling caches of encoded frames and positions) and `StraightPlanner`.
- `controller`: waypoints → (v, ω) with limits, look-ahead, watchdog and stop on arrival.
- `robot`: the `Robot` interface (read, command, stop) and `SimRobot`.
- `runtime`: one control step wiring all of the above.
- `gps_server`: `citywalker serve-gps`, the phone GPS page (imports aiohttp only when used).
- `closed_loop`: `citywalker closed-loop`, the benchmark in the simulator.

Names are imported on first use, so `import citywalker.deploy.route` does not pull in torch.
"""

from __future__ import annotations

import importlib

_WHERE = {
    "Command": "controller",
    "Controller": "controller",
    "ControllerConfig": "controller",
    "FusedEstimator": "fusion",
    "FusionConfig": "fusion",
    "GpsEstimator": "fusion",
    "OdometryEstimator": "fusion",
    "Pose": "fusion",
    "Sensors": "fusion",
    "build_estimator": "fusion",
    "Navigator": "navigator",
    "NavigatorInputError": "navigator",
    "Plan": "navigator",
    "StaleInputError": "navigator",
    "StraightPlanner": "navigator",
    "Reading": "robot",
    "Robot": "robot",
    "SimRobot": "robot",
    "Route": "route",
    "RouteError": "route",
    "RouteTracker": "route",
    "load_route": "route",
    "Runtime": "runtime",
}

__all__ = sorted(_WHERE)


def __getattr__(name: str):
    if name not in _WHERE:
        raise AttributeError(f"module 'citywalker.deploy' has no attribute {name!r}")
    return getattr(importlib.import_module(f"citywalker.deploy.{_WHERE[name]}"), name)
