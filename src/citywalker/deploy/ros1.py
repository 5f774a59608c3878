"""A ROS 1 robot: camera, GPS fix, odometry and compass topics in, `cmd_vel` out, the same `Runtime` loop as the
simulator's — `citywalker ros-node --checkpoint CKPT --route ROUTE`.

Subscribed (names in `RosTopics`; an empty name turns an optional input off):
- `image`: `sensor_msgs/Image` (rgb8, bgr8, rgba8, bgra8, mono8) or, with `image_transport: compressed`,
  `sensor_msgs/CompressedImage` (JPEG / PNG); the frame's time is its header stamp;
- `gps`: `sensor_msgs/NavSatFix`; fixes with status < 0 (no fix) are ignored; the accuracy handed to the estimator
  (a 68 % radius) is 1.515 × the per-axis σ from `position_covariance` when its type is known;
- `odom` (optional): `nav_msgs/Odometry`, REP-103 axes (x forward, y left, yaw counter-clockwise) → citywalker's
  odometry (x right, y forward, heading clockwise);
- `imu` (optional): `sensor_msgs/Imu` whose orientation is in ENU (REP-145, a magnetometer-aided IMU) → compass
  (radians from north, clockwise) = π/2 − yaw.
Published: `cmd_vel` (`geometry_msgs/Twist`: linear.x = v, angular.z = ω, positive left, as citywalker's ω), `path`
(`nav_msgs/Path`: the waypoints in the robot's `frame_id`, REP-103 axes, one label step apart in time), `arrived`
(`std_msgs/Bool`) and `status` (`std_msgs/String`: the step's status — ok, stale_frame, stale_position: …,
no_position, arrived, …). The runtime's watchdog stops the robot when the frame or the position goes stale.

Parameters: the fields of `Ros1RobotConfig` from a YAML file (`--config`), then the node's private parameters on
the ROS parameter server (`~topics/image`, `~control_hz`, …), then `--set KEY=VALUE`; later ones win.

rospy is Debian's (`apt-get install ros-core python3-rospy python3-sensor-msgs python3-geometry-msgs
python3-nav-msgs`), built for Debian's python3. Our environment's Python is the same minor version, and rospy and
the message packages are pure Python, so when they are not importable `import_ros` appends Debian's
dist-packages (or `CITYWALKER_ROS_PYTHONPATH`) to the end of `sys.path`: everything the environment has still
comes from the environment.
"""

from __future__ import annotations

import math
import os
import sys
import threading
import types
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from citywalker.config import ConfigError, from_dict, to_dict
from citywalker.deploy.controller import Controller, ControllerConfig
from citywalker.deploy.fusion import Sensors, route_estimator
from citywalker.deploy.robot import ROBOTS, Reading, RobotConfig
from citywalker.deploy.route import RouteTracker, load_route
from citywalker.errors import MissingDependencyError
from citywalker.rosmsg import (
    compass_from_enu_yaw,
    decode_image,
    fix_accuracy,
    odometry_from_rep103,
    waypoints_to_rep103,
    yaw_of,
)

DEBIAN_DIST_PACKAGES = "/usr/lib/python3/dist-packages"


def import_ros() -> types.SimpleNamespace:
    """rospy and the message classes the node uses (see the module docstring for where they come from)."""
    try:
        import rospy  # noqa: F401
    except ModuleNotFoundError:
        for p in os.environ.get("CITYWALKER_ROS_PYTHONPATH", DEBIAN_DIST_PACKAGES).split(os.pathsep):
            if p and p not in sys.path:
                sys.path.append(p)
    try:
        import rospy
        from geometry_msgs.msg import PoseStamped, Twist
        from nav_msgs.msg import Odometry, Path
        from sensor_msgs.msg import CompressedImage, Image, Imu, NavSatFix
        from std_msgs.msg import Bool, String
    except ModuleNotFoundError as e:
        raise MissingDependencyError(
            f"the ROS 1 node needs rospy and the ROS message packages ({e}); on Debian: apt-get install ros-core "
            "python3-rospy python3-sensor-msgs python3-geometry-msgs python3-nav-msgs (scripts/setup.sh does)"
        ) from None
    return types.SimpleNamespace(
        rospy=rospy,
        Image=Image,
        CompressedImage=CompressedImage,
        NavSatFix=NavSatFix,
        Imu=Imu,
        Odometry=Odometry,
        Twist=Twist,
        Path=Path,
        PoseStamped=PoseStamped,
        Bool=Bool,
        String=String,
    )


@dataclass
class RosTopics:
    """Topic names; an empty `odom` or `imu` means the robot has none."""

    image: str = "/camera/image_raw"
    gps: str = "/fix"
    odom: str = ""
    imu: str = ""
    cmd_vel: str = "/cmd_vel"
    path: str = "/citywalker/path"
    arrived: str = "/citywalker/arrived"
    status: str = "/citywalker/status"

    def validate(self) -> None:
        for name in ("image", "gps", "cmd_vel", "path", "arrived", "status"):
            if not getattr(self, name):
                raise ValueError(f"topics.{name} must be a topic name")


@dataclass
class Ros1RobotConfig(RobotConfig):
    """A robot on ROS 1: `RobotConfig` plus its topics, rates and the runtime's settings.

    Attributes:
        topics: what is subscribed and published (`RosTopics`).
        image_transport: `raw` (`sensor_msgs/Image`) or `compressed` (`sensor_msgs/CompressedImage`).
        control_hz: control steps per second (each reads the inputs, may re-plan, publishes one `cmd_vel`).
        plan_hz: policy re-plans per second (0 = every control step).
        position_source: `gps`, `odometry`, `fused` or `matched` (the fused filter held to the route, which
            must then be the walkable path: docs/deployment.md); `auto` = fused when an odometry topic is set,
            else gps.
        frame_id: the robot's frame, in which `path` is published.
        frame_timeout_s: the watchdog: a plan made from a frame older than this stops the robot.
        position_timeout_s: the watchdog: a position older than this stops the robot.
        node_name: the ROS node's name.
    """

    topics: RosTopics = field(default_factory=RosTopics)
    image_transport: Literal["raw", "compressed"] = "raw"
    control_hz: float = 5.0
    plan_hz: float = 0.0
    position_source: Literal["auto", "gps", "odometry", "fused", "matched"] = "auto"
    frame_id: str = "base_link"
    frame_timeout_s: float = 1.0
    position_timeout_s: float = 3.0
    node_name: str = "citywalker"

    def validate(self) -> None:
        super().validate()
        if not self.control_hz > 0 or self.plan_hz < 0:
            raise ConfigError("control_hz must be > 0 and plan_hz ≥ 0")
        if not (self.frame_timeout_s > 0 and self.position_timeout_s > 0):
            raise ConfigError("frame_timeout_s and position_timeout_s must be > 0")
        if self.position_source in ("odometry", "fused", "matched") and not self.topics.odom:
            raise ConfigError(f"position_source {self.position_source!r} needs an odometry topic (topics.odom)")

    @property
    def estimator(self) -> str:
        if self.position_source == "auto":
            return "fused" if self.topics.odom else "gps"
        return self.position_source


@dataclass(frozen=True)
class NavSatFixReading:
    """A GPS fix as the estimators take it (`citywalker.deploy.fusion.GpsFixLike`)."""

    t: float
    lat: float
    lon: float
    accuracy: float | None


# ------------------------------------------------------------------------------------------- the robot


class Ros1Robot:
    """The `citywalker.deploy.Robot` interface over ROS 1 topics (see the module docstring)."""

    def __init__(self, config: Ros1RobotConfig, ros: types.SimpleNamespace | None = None):
        self.config, self.ros = config, ros or import_ros()
        r, t = self.ros, config.topics
        self.lock = threading.Lock()
        self.frame: np.ndarray | None = None
        self.frame_t = 0.0
        self.fix: NavSatFixReading | None = None
        self.odometry: tuple[float, float, float] | None = None
        self.odometry_t = 0.0
        self.compass: float | None = None
        self.bad_frames = 0
        compressed = config.image_transport == "compressed"
        image_type = r.CompressedImage if compressed else r.Image
        self._subs = [
            r.rospy.Subscriber(t.image, image_type, self._on_image, queue_size=1, buff_size=1 << 24),
            r.rospy.Subscriber(t.gps, r.NavSatFix, self._on_fix, queue_size=10),
        ]
        if t.odom:
            self._subs.append(r.rospy.Subscriber(t.odom, r.Odometry, self._on_odom, queue_size=10))
        if t.imu:
            self._subs.append(r.rospy.Subscriber(t.imu, r.Imu, self._on_imu, queue_size=10))
        self.cmd = r.rospy.Publisher(t.cmd_vel, r.Twist, queue_size=1)
        self.path = r.rospy.Publisher(t.path, r.Path, queue_size=1)
        self.arrived = r.rospy.Publisher(t.arrived, r.Bool, queue_size=1, latch=True)
        self.status = r.rospy.Publisher(t.status, r.String, queue_size=10)

    def _stamp(self, header) -> float:
        s = header.stamp.to_sec()
        return s if s > 0 else self.ros.rospy.get_time()

    def _on_image(self, msg) -> None:
        try:
            frame = decode_image(msg, self.config.image_transport == "compressed")
        except ValueError as e:
            self.bad_frames += 1
            self.ros.rospy.logwarn_throttle(5.0, f"citywalker: frame refused: {e}")
            return
        with self.lock:
            self.frame, self.frame_t = frame, self._stamp(msg.header)

    def _on_fix(self, msg) -> None:
        if msg.status.status < 0 or not (math.isfinite(msg.latitude) and math.isfinite(msg.longitude)):
            return
        acc = fix_accuracy(msg.position_covariance, msg.position_covariance_type)
        with self.lock:
            self.fix = NavSatFixReading(self._stamp(msg.header), msg.latitude, msg.longitude, acc)

    def _on_odom(self, msg) -> None:
        p = msg.pose.pose
        odo = odometry_from_rep103(p.position.x, p.position.y, yaw_of(p.orientation))
        with self.lock:
            self.odometry, self.odometry_t = odo, self._stamp(msg.header)

    def _on_imu(self, msg) -> None:
        with self.lock:
            self.compass = compass_from_enu_yaw(yaw_of(msg.orientation))

    def read(self) -> Reading:
        """The latest of each input; the sensors are dated at the odometry's stamp when there is odometry (so
        silent odometry goes stale for the watchdog), else now."""
        now = self.ros.rospy.get_time()
        with self.lock:
            frame, frame_t, fix, compass = self.frame, self.frame_t, self.fix, self.compass
            odo, odo_t = self.odometry, self.odometry_t
        if frame is None:  # no camera yet: a placeholder older than any timeout, so the watchdog stops the robot
            frame, frame_t = np.zeros((8, 8, 3), np.uint8), 0.0
        return Reading(now, frame, frame_t, Sensors(odo_t if odo is not None else now, fix, odo, compass))

    def command(self, v: float, omega: float) -> None:
        msg = self.ros.Twist()
        msg.linear.x, msg.angular.z = float(v), float(omega)
        self.cmd.publish(msg)

    def stop(self) -> None:
        self.command(0.0, 0.0)

    def publish_step(self, step, done: bool) -> None:
        """The step's plan as a `nav_msgs/Path`, its status and whether the route is done."""
        r = self.ros
        if step.plan is not None and step.new_plan:
            path = r.Path()
            path.header.stamp = r.rospy.Time.from_sec(step.plan.t)
            path.header.frame_id = self.config.frame_id
            for k, (x, y) in enumerate(waypoints_to_rep103(step.plan.waypoints)):
                pose = r.PoseStamped()
                pose.header.frame_id = self.config.frame_id
                pose.header.stamp = r.rospy.Time.from_sec(step.plan.t + (k + 1) * step.plan.dt)
                pose.pose.position.x, pose.pose.position.y = float(x), float(y)
                pose.pose.orientation.w = 1.0
                path.poses.append(pose)
            self.path.publish(path)
        self.status.publish(r.String(data=step.status))
        self.arrived.publish(r.Bool(data=bool(done)))


def _merged(base: dict, over: dict) -> dict:
    """`over` laid onto `base`, nested mappings merged key by key."""
    out = dict(base)
    for k, v in over.items():
        out[k] = _merged(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def node_config(yaml_data: dict, params: dict, overrides: list[str]) -> Ros1RobotConfig:
    """Defaults ← the YAML file's mapping ← the parameter server's private parameters ← `--set` overrides."""
    from citywalker.config import apply_overrides

    data = _merged(_merged(to_dict(Ros1RobotConfig()), yaml_data), params)
    return from_dict(Ros1RobotConfig, apply_overrides(data, overrides), source="ros-node parameters")


def run_node(
    config_data: dict,
    route_path: str,
    planner: str = "policy",
    planner_options: dict[str, Any] | None = None,
    overrides: list[str] | None = None,
) -> tuple[str, int]:
    """Start the node, drive the route until arrival or shutdown; returns (how it ended, control steps)."""
    from citywalker.deploy.navigator import build_planner
    from citywalker.deploy.runtime import Runtime

    ros = import_ros()
    base = node_config(config_data, {}, overrides or [])
    ros.rospy.init_node(base.node_name, anonymous=False, disable_signals=False)
    params = ros.rospy.get_param("~", {})
    cfg = node_config(config_data, params if isinstance(params, dict) else {}, overrides or [])
    route = load_route(route_path)
    plan = build_planner(planner, planner_options or {}, cfg)
    robot = Ros1Robot(cfg, ros)
    step_length = getattr(plan, "step_length", cfg.cruise_speed_mps)
    controller = Controller(
        ControllerConfig(
            max_v=cfg.max_v,
            max_omega=cfg.max_omega,
            lookahead=min(1.0, step_length),
            frame_timeout=cfg.frame_timeout_s,
            position_timeout=cfg.position_timeout_s,
        )
    )
    tracker = RouteTracker.for_route(route)
    estimator = route_estimator(cfg.estimator, route.geo, route.local)
    runtime = Runtime(robot, plan, estimator, tracker, controller, cfg.plan_hz or None)
    rate = ros.rospy.Rate(cfg.control_hz)
    steps, ended = 0, "shutdown"
    ros.rospy.loginfo(f"citywalker: {len(route)} waypoints, {cfg.estimator} position, {cfg.control_hz:g} Hz control")
    try:
        while not ros.rospy.is_shutdown():
            if cfg.estimator != "gps" and robot.odometry is None:  # the estimator starts from odometry
                robot.stop()
                robot.status.publish(ros.String(data="waiting_for_odometry"))
            else:
                step = runtime.step()
                steps += 1
                robot.publish_step(step, tracker.done)
            if tracker.done:
                ended = "arrived"
                break
            try:
                rate.sleep()
            except ros.rospy.ROSInterruptException:
                break
    finally:
        robot.stop()
    return ended, steps


ROBOTS.register("ros1", config=Ros1RobotConfig)(Ros1Robot)
