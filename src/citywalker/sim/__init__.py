"""A synthetic city rendered on the CPU: walking videos with ground truth, expert runs, closed-loop episodes.

`Env` + `SimConfig` are the closed-loop interface (see `citywalker.sim.env`); `World` is the generated city,
`RoutePlanner` its sidewalk routes, `Renderer` the moderngl renderer. docs/sim.md has the commands and numbers.

Names are imported on first use, so `from citywalker.sim.config import SimConfig` does not start the renderer's
or the crowd's imports.
"""

from __future__ import annotations

from citywalker.lazy import lazy_namespace

__getattr__, __all__ = lazy_namespace(
    __name__,
    {
        "config": "CameraConfig CityConfig GpsConfig LookConfig SimConfig",
        "env": "Env EpisodeRecord Observation RobotState",
        "gps": "GpsFix GpsModel",
    },
)
