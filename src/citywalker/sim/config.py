"""Typed configuration of the simulated city, its camera, crowd, GPS model and closed-loop episodes.

Every field is documented next to it; `SimConfig.validate` refuses values that would make no sense, with a message
naming the field. One `seed` fixes the whole city (layout, facades, props); episode seeds only pick routes,
pedestrians and GPS noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from citywalker.config import ConfigError


@dataclass
class GpsConfig:
    """A phone-like GPS receiver: white noise plus a slowly drifting bias, a fixed update rate and dropouts."""

    sigma_m: float = 2.5
    """standard deviation (metres) of the white noise on each axis (east, north) of a fix"""
    bias_sigma_m: float = 2.0
    """stationary standard deviation (metres, per axis) of the bias, a first-order Gauss–Markov process"""
    bias_tau_s: float = 60.0
    """correlation time (seconds) of the bias drift"""
    rate_hz: float = 1.0
    """how often a fix arrives"""
    dropout_prob: float = 0.05
    """probability that an update is lost (no fix that second)"""

    def validate(self) -> None:
        for name in ("sigma_m", "bias_sigma_m"):
            if getattr(self, name) < 0:
                raise ConfigError(f"gps.{name} must be ≥ 0")
        if self.bias_tau_s <= 0 or self.rate_hz <= 0:
            raise ConfigError("gps.bias_tau_s and gps.rate_hz must be > 0")
        if not 0.0 <= self.dropout_prob < 1.0:
            raise ConfigError("gps.dropout_prob must be in [0, 1)")


@dataclass
class CityConfig:
    """Layout of the procedural street grid."""

    blocks_x: int = 4
    """number of blocks west–east"""
    blocks_y: int = 4
    """number of blocks south–north"""
    block_min_m: float = 70.0
    """shortest block side (metres, curb to curb)"""
    block_max_m: float = 110.0
    """longest block side (metres)"""
    road_width_m: float = 10.0
    """carriageway width between curbs (metres)"""
    sidewalk_width_m: float = 4.5
    """sidewalk width from curb to building line (metres)"""
    construction_zones: int = 4
    """sidewalk stretches closed by barriers and cones, forcing detours"""
    light_cycle_s: float = 40.0
    """full traffic-light cycle (seconds): half green one way, half the other, minus the all-red gap"""
    origin_lat: float = 40.7306
    """latitude of local metres (0, 0)"""
    origin_lon: float = -73.9866
    """longitude of local metres (0, 0)"""

    def validate(self) -> None:
        if self.blocks_x < 2 or self.blocks_y < 2:
            raise ConfigError("city.blocks_x and city.blocks_y must be ≥ 2")
        if not 40.0 <= self.block_min_m <= self.block_max_m:
            raise ConfigError("city.block_min_m must be ≥ 40 and ≤ city.block_max_m")
        if self.road_width_m < 4 or self.sidewalk_width_m < 2.5:
            raise ConfigError("city.road_width_m must be ≥ 4 and city.sidewalk_width_m ≥ 2.5")
        if self.light_cycle_s < 10:
            raise ConfigError("city.light_cycle_s must be ≥ 10")


@dataclass
class CameraConfig:
    """A camera rigidly mounted on the agent (OpenCV axes: x right, y down, z forward): a pinhole, or a lens with
    radial distortion (drawn through `sim.camera.Lens`)."""

    width: int = 320
    height: int = 240
    hfov_deg: float = 2 * math.degrees(math.atan(320.0 / 410.0))
    """horizontal field of view (the angle between the rays at the left and right image edges); the default
    matches fx = 410 px at 640 px width (the paper's assumption)"""
    height_m: float = 0.5
    """camera height above the ground (metres); ~0.5 for a quadruped, ~1.6 for a walking person"""
    pitch_deg: float = 0.0
    """camera pitch, positive looks up"""
    k1: float = 0.0
    """radial distortion of the lens (OpenCV's model, normalised units; < 0 barrel, as wide-angle lenses)"""
    k2: float = 0.0
    """fourth-order radial distortion"""

    def validate(self) -> None:
        if self.width < 16 or self.height < 16:
            raise ConfigError("camera.width and camera.height must be ≥ 16 pixels")
        if not 20.0 <= self.hfov_deg <= 150.0:
            raise ConfigError("camera.hfov_deg must be in [20, 150]")
        if not 0.1 <= self.height_m <= 3.0:
            raise ConfigError("camera.height_m must be in [0.1, 3] metres")


@dataclass
class LookConfig:
    """Lighting and atmosphere (web videos vary in all of these)."""

    time_of_day_h: float = 14.0
    """local solar time in hours, 6–19: sets the sun direction, its colour and the sky"""
    fog_density: float = 0.006
    """exponential fog density per metre (0 = clear)"""
    textures: str = "procedural"
    """"procedural" (always available) or "miniworld" (needs `pip install --no-deps miniworld`)"""

    def validate(self) -> None:
        if not 5.0 <= self.time_of_day_h <= 20.0:
            raise ConfigError("look.time_of_day_h must be in [5, 20]")
        if self.fog_density < 0:
            raise ConfigError("look.fog_density must be ≥ 0")
        if self.textures not in ("procedural", "miniworld"):
            raise ConfigError("look.textures must be 'procedural' or 'miniworld'")


@dataclass
class SimConfig:
    """Everything that defines a simulated city and its closed-loop episodes."""

    seed: int = 0
    """city seed: the same seed gives the same city, bit for bit"""
    city: CityConfig = field(default_factory=CityConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    look: LookConfig = field(default_factory=LookConfig)
    gps: GpsConfig = field(default_factory=GpsConfig)
    pedestrians: int = 80
    """pedestrians in the whole city (0 = empty streets; ~300 is crowded)"""
    control_hz: float = 5.0
    """closed-loop control rate: each `Env.step` holds (v, ω) for 1 / control_hz seconds"""
    robot_radius_m: float = 0.3
    """robot footprint radius for collisions"""
    max_speed_mps: float = 2.0
    """commands are clipped to |v| ≤ this"""
    max_omega_rps: float = 2.0
    """commands are clipped to |ω| ≤ this"""
    timeout_s: float = 0.0
    """episode time limit; 0 = automatic, 30 s + route length / 0.4 m/s"""
    compass_sigma_deg: float = 0.0
    """noise of the compass reading"""
    odometry_drift: float = 0.0
    """relative scale error of odometry (0.02 = 2 % of the distance travelled, per axis noise)"""

    def validate(self) -> None:
        if self.pedestrians < 0:
            raise ConfigError("pedestrians must be ≥ 0")
        if self.control_hz <= 0 or self.robot_radius_m <= 0:
            raise ConfigError("control_hz and robot_radius_m must be > 0")
        if self.timeout_s < 0:
            raise ConfigError("timeout_s must be ≥ 0")
        for sub in (self.city, self.camera, self.look, self.gps):
            sub.validate()
