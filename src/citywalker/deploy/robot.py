"""The robot interface: read a camera frame and the position sensors, send a velocity command. Nothing else.

A bridge to a real robot (ROS 2, Unitree SDK, a phone on a stick) implements the three methods of `Robot`; see
examples/ros2_bridge.py. All times are seconds on one clock — the robot's (e.g. `time.time()`, which is also what
`citywalker serve-gps` stamps fixes with) or the simulator's.

`SimRobot` is the first robot: it wraps `citywalker.sim.Env`, and each `command` advances the simulation by one
control period.

Every robot kind is configured by a dataclass that extends `RobotConfig` — what the runtime must know about the
robot it drives: its cruise speed (which, with a policy's label rate, sets the step length that scales the model's
coordinates) and its speed limits. Kinds are registered in `ROBOTS` (`sim`; other packages add theirs through the
entry point group `citywalker.robots`): `build_robot("sim", {"sim": {"seed": 3}})`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from citywalker.config import ConfigError
from citywalker.deploy.fusion import Sensors
from citywalker.registry import Registry
from citywalker.sim.config import SimConfig
from citywalker.spec import PolicySpec


@dataclass
class RobotConfig:
    """What the runtime needs to know about a robot (every robot kind's config has these fields).

    Attributes:
        cruise_speed_mps: the speed it walks at on a clear path. Its step length — metres per label step, the unit
            of the policy's coordinates — is this ÷ the policy's label rate (`step_length`).
        max_v: m/s, the controller's forward speed limit.
        max_omega: rad/s, the controller's turn-rate limit.
    """

    cruise_speed_mps: float = 1.0
    max_v: float = 1.0
    max_omega: float = 1.0

    def validate(self) -> None:
        if not (self.cruise_speed_mps > 0 and self.max_v > 0 and self.max_omega > 0):
            raise ConfigError("cruise_speed_mps, max_v and max_omega must be > 0")

    def step_length(self, spec: PolicySpec) -> float:
        """Metres per label step of a policy with this `spec` (its label rate)."""
        return spec.step_length(self.cruise_speed_mps)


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


@dataclass
class SimRobotConfig(RobotConfig):
    """The simulated robot: `RobotConfig` plus the city and its sensors.

    Attributes:
        sim: the simulated city, camera, crowd, GPS, compass and odometry (`citywalker.sim.SimConfig`).
    """

    sim: SimConfig = field(default_factory=SimConfig)


class SimRobot:
    """`citywalker.sim.Env` as a robot. `reset` starts an episode; `command` steps the simulation once.

    `done` turns true when the simulator ends the episode (collision, timeout, leaving the walkable area, or its
    own success check); `env.episode` then holds the outcome and statistics.
    """

    def __init__(self, env: Any, config: RobotConfig | None = None):
        self.env = env
        self.config = config or RobotConfig()
        self.obs: Any = None
        self.done = False
        self.info: dict = {}

    @classmethod
    def create(cls, config: SimRobotConfig | None = None) -> SimRobot:
        """Build the simulator from `config.sim` (default: `SimConfig()`); renders with moderngl."""
        from citywalker.sim import Env

        config = config or SimRobotConfig()
        return cls(Env(config.sim), config)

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


ROBOTS: Registry[Robot] = Registry("robot", "citywalker.robots", ["citywalker.deploy.robot", "citywalker.deploy.ros1"])
ROBOTS.register("sim", config=SimRobotConfig)(SimRobot.create)


def build_robot(name: str, options: dict | None = None) -> Robot:
    """A registered robot kind from its config's fields."""
    return ROBOTS.build(name, options)
