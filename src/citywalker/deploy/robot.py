"""The robot interface: read a camera frame and the position sensors, send a velocity command. Nothing else.

A bridge to a real robot (ROS 2, Unitree SDK, a phone on a stick) implements the three methods of `Robot`; see
examples/ros2_bridge.py. All times are seconds on one clock — the robot's (e.g. `time.time()`, which is also what
`citywalker serve-gps` stamps fixes with) or the simulator's.

`SimRobot` is the first robot: it wraps `citywalker.sim.Env`, and each `command` advances the simulation by one
control period.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from citywalker.deploy.fusion import Sensors


@dataclass(frozen=True)
class Reading:
    """One look at the world.

    Attributes:
        t: seconds, when the reading was taken.
        frame: (H, W, 3) uint8 RGB camera image.
        frame_t: seconds, when the frame was captured (≤ t).
        sensors: GPS / odometry / compass (see `citywalker.deploy.fusion.Sensors`).
    """

    t: float
    frame: np.ndarray
    frame_t: float
    sensors: Sensors


class Robot(Protocol):
    """What the runtime needs from a robot."""

    def read(self) -> Reading:
        """The latest frame and sensor values (non-blocking; old data is the watchdog's business)."""
        ...

    def command(self, v: float, omega: float) -> None:
        """Drive: v m/s forward, omega rad/s (positive = turn left, counter-clockwise seen from above)."""
        ...

    def stop(self) -> None:
        """Zero velocity now."""
        ...


class SimRobot:
    """`citywalker.sim.Env` as a robot. `reset` starts an episode; `command` steps the simulation once.

    `done` turns true when the simulator ends the episode (collision, timeout, leaving the walkable area, or its
    own success check); `env.episode` then holds the outcome and statistics.
    """

    def __init__(self, env: Any):
        self.env = env
        self.obs: Any = None
        self.done = False
        self.info: dict = {}

    @classmethod
    def create(cls, config: Any = None, **fields: Any) -> SimRobot:
        """Build the simulator with a `SimConfig` (or `SimConfig(**fields)`); renders with moderngl."""
        from citywalker.sim import Env, SimConfig

        return cls(Env(config if config is not None else SimConfig(**fields)))

    def reset(self, **kwargs: Any) -> Reading:
        """`Env.reset(seed=…, scenario=… | route=…)` → the first reading."""
        self.obs = self.env.reset(**kwargs)
        self.done, self.info = False, {}
        return self.read()

    @property
    def route(self) -> list[tuple[float, float]]:
        return list(self.env.route)

    @property
    def geo(self):
        return self.env.geo

    def read(self) -> Reading:
        if self.obs is None:
            raise RuntimeError("SimRobot: call reset() before read()")
        o = self.obs
        odo = None if o.odometry is None else tuple(float(v) for v in o.odometry)
        sensors = Sensors(t=float(o.t), gps=o.gps, odometry=odo, compass=o.compass)
        return Reading(t=float(o.t), frame=o.frame, frame_t=float(o.t), sensors=sensors)

    def command(self, v: float, omega: float) -> None:
        if self.done:
            return
        self.obs, self.done, self.info = self.env.step(float(v), float(omega))

    def stop(self) -> None:
        """The simulator holds each command for one period only; stopping needs no action."""
