"""A synthetic city rendered on the CPU: walking videos with ground truth, expert runs, closed-loop episodes.

`Env` + `SimConfig` are the closed-loop interface (see `citywalker.sim.env`); `World` is the generated city,
`RoutePlanner` its sidewalk routes, `Renderer` the moderngl renderer. docs/sim.md has the commands and numbers.
"""

from citywalker.sim.config import CameraConfig, CityConfig, GpsConfig, LookConfig, SimConfig
from citywalker.sim.env import Env, EpisodeRecord, Observation, RobotState
from citywalker.sim.gps import GpsFix, GpsModel

__all__ = [
    "CameraConfig",
    "CityConfig",
    "Env",
    "EpisodeRecord",
    "GpsConfig",
    "GpsFix",
    "GpsModel",
    "LookConfig",
    "Observation",
    "RobotState",
    "SimConfig",
]
