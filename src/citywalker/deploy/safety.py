"""A safety layer a deployer can switch on: stop at red from the light detector on the robot's own camera.

Whatever the policy plans, `RedLightStop` holds the robot while a red (or amber) signal stands on the route ahead.
Each frame goes through a registered light detector that tells a lamp's state (`signal-lamps` by default:
`citywalker.evaluation.detectors`). A lit lamp whose centre stands `H` above a level camera (`lamp_above_ground_m`
less the camera's height) and appears `cy − v` pixels above the image centre lies `fy · H / (cy − v)` metres
ahead along the optical axis: at the distances that matter (10–14 m) that angle spans 30–45 pixels of a
240-pixel frame, where the lamp's own size spans 3–5 pixels, and a detector's box is a pixel or so larger than
the lamp (at the curb the size put the far signal 7.5–9 m away instead of 10 m, and the robot, taking itself for
on the crossing, walked on at red). Its pixel position then places it in the agent frame and, with the pose
estimate, in the world. It counts when it is
- near, but not too near: `min_distance_m`–`max_distance_m` away. The far side's signal stands about 10 m past
  the near curb, so the robot stops up to 4 m before the curb; a lamp nearer than `min_distance_m` is the far
  signal of a crossing the robot is already on, where a stop would strand it on the road when the light turns
  while it crosses (half a metre onto the crossing it still stops: the distance is good to ~0.2 m);
- where pedestrian heads are: `min_height_m`–`max_height_m` above the camera by its size (`lamp_height_m`
  tall): cones, cars and shirts are lower, and vehicle heads higher (the simulator's hold their red lamp 4.45 m
  above the ground), whose elevation would put them at half their distance;
- facing the robot: its box at least `min_aspect` as wide as tall. A lamp face seen within ~60° of its axis is
  about as wide as tall (the simulator's are 0.28 × 0.22 m); the heads of the cross street's crossing are seen
  edge-on, one pixel wide, and show red while the robot's own light is green;
- alone: at most `pattern_max_blobs` other red or amber blobs within `pattern_radius` × its pixel height. Near
  a striped barrier board its red stripes break into dozens of small blobs, some where a distant lamp would be
  (by elevation and by size alike), which held robots at construction zones; a lit lamp in its housing has at
  most a neighbouring head's lamp near it;
- on the route ahead: within `route_corridor_m` of the route's polyline from the current leg on, so the light
  straight ahead at a corner where the route turns does not stop the robot, nor one beyond the goal.
The robot stays stopped until no such lamp has been seen for `hold_s` seconds (a lamp a few pixels tall drops
out of single frames). `Runtime(guard=...)` applies it: the command is zero with status `red_light`, and nothing is
planned while it holds; on release the `Navigator` moves its history past the hold (`resume_after_hold`), since
a policy whose past positions stand still keeps standing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from citywalker.camera import Intrinsics
from citywalker.config import ConfigError
from citywalker.deploy.fusion import Pose
from citywalker.evaluation.detectors import build_detector
from citywalker.geometry import from_agent_frame, polyline_nearest

STOP_STATES = ("red", "yellow")


@dataclass
class RedLightStopConfig:
    """The red-light stop layer (see the module docstring).

    Attributes:
        detector: a registered detector that tells a light's state (`signal-lamps`).
        lamp_above_ground_m: height (metres) of a pedestrian head's red lamp centre above the ground the robot
            stands on: less the camera's height, with the focal length, its elevation in the image gives its
            distance. The simulator's heads hold it 2.75 m above the curb; set it for the signals of your city.
        lamp_height_m: height of a lit lamp (metres): with its pixel height, a second, coarser distance that
            tells how high above the camera the lamp is.
        min_distance_m: lamps nearer than this (metres, along the camera's axis) are ignored: the robot is on
            their crossing, and must finish it.
        max_distance_m: lamps farther than this are ignored.
        min_height_m: a lamp lower than this above the camera (metres, by its size) is not a pedestrian head.
        max_height_m: nor one higher than this (a vehicle head).
        min_aspect: a lamp whose box is narrower than this × its height faces elsewhere (seen edge-on).
        pattern_radius: in lamp heights (pixels): how near other blobs must be to make a lamp part of a pattern.
        pattern_max_blobs: a lamp with more red or amber blobs than this that near is part of a patterned surface.
        route_corridor_m: a lamp counts only this close (metres) to the route ahead.
        hold_s: the robot stays stopped this long after the last counted sighting.
    """

    detector: str = "signal-lamps"
    lamp_above_ground_m: float = 2.75
    lamp_height_m: float = 0.22
    min_distance_m: float = 9.5
    max_distance_m: float = 14.0
    min_height_m: float = 1.2
    max_height_m: float = 3.0
    min_aspect: float = 0.6
    pattern_radius: float = 6.0
    pattern_max_blobs: int = 2
    route_corridor_m: float = 6.0
    hold_s: float = 1.0

    def validate(self) -> None:
        positive = (self.lamp_above_ground_m, self.lamp_height_m, self.max_distance_m, self.route_corridor_m)
        if min(positive) <= 0 or self.hold_s < 0:
            raise ConfigError(
                "red-light stop: lamp_above_ground_m, lamp_height_m, max_distance_m, route_corridor_m > 0; hold_s ≥ 0"
            )
        if not 0 <= self.min_distance_m < self.max_distance_m:
            raise ConfigError("red-light stop: need 0 ≤ min_distance_m < max_distance_m")
        if self.pattern_radius < 0 or self.pattern_max_blobs < 0:
            raise ConfigError("red-light stop: pattern_radius and pattern_max_blobs must be ≥ 0")
        if self.min_aspect < 0:
            raise ConfigError("red-light stop: min_aspect must be ≥ 0")
        if not self.min_height_m < self.max_height_m:
            raise ConfigError("red-light stop: min_height_m must be below max_height_m")


class RedLightStop:
    """Holds the robot while a red signal stands on the route ahead (see the module docstring); `camera_height_m`
    is the robot camera's height above the ground it stands on."""

    def __init__(self, config: RedLightStopConfig, intrinsics: Intrinsics, camera_height_m: float):
        config.validate()
        if not 0 < camera_height_m < config.lamp_above_ground_m:
            raise ConfigError(
                f"red-light stop: the camera ({camera_height_m} m) must stand above the ground and below the lamps "
                f"({config.lamp_above_ground_m} m)"
            )
        self.config, self.k = config, intrinsics
        self.lamp_above_camera_m = config.lamp_above_ground_m - camera_height_m
        self.detector = build_detector(config.detector)
        self.reset()

    def reset(self) -> None:
        self.last_seen = -math.inf

    def lamps_ahead(self, frame: np.ndarray, pose: Pose, route_ahead: np.ndarray) -> np.ndarray:
        """(M, 2) world positions (metres east, north) of the red or amber lamps in `frame` that count (near,
        at a signal's height, within the corridor of `route_ahead` (R, 2))."""
        c, k = self.config, self.k
        d = self.detector.detect(frame)
        stops = d.light_boxes[np.isin(d.light_states, STOP_STATES)]
        centres = (stops[:, :2] + stops[:, 2:]) / 2
        out = []
        for box, (u, v) in zip(stops, centres, strict=True):
            h = max(float(box[3] - box[1]), 1.0)
            if float(box[2] - box[0]) < c.min_aspect * h:
                continue
            near = np.hypot(centres[:, 0] - u, centres[:, 1] - v) <= c.pattern_radius * h
            if int(near.sum()) - 1 > c.pattern_max_blobs:
                continue
            up = k.cy - v  # pixels above the image centre
            if up <= 0 or not c.min_height_m <= up * c.lamp_height_m / h <= c.max_height_m:
                continue
            z = k.fy * self.lamp_above_camera_m / up
            if not c.min_distance_m <= z <= c.max_distance_m:
                continue
            xy = from_agent_frame(np.array([(u - k.cx) * z / k.fx, z]), pose.xy, pose.heading)
            if len(route_ahead) > 1 and polyline_nearest(route_ahead, xy)[1] <= c.route_corridor_m:
                out.append(xy)
        return np.asarray(out, dtype=np.float64).reshape(-1, 2)

    def stop(self, t: float, frame: np.ndarray, pose: Pose, route_ahead: np.ndarray) -> bool:
        """Whether to hold the robot at time t (seconds) given the frame, the pose estimate and the route ahead."""
        if len(self.lamps_ahead(frame, pose, route_ahead)):
            self.last_seen = t
        return t - self.last_seen <= self.config.hold_s
