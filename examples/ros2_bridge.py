"""A ROS 2 robot for the citywalker runtime, in one file: camera + odometry in, /cmd_vel out, phone GPS via
`citywalker serve-gps` running inside this process.

    python examples/ros2_bridge.py --checkpoint model.ckpt --route walk.gpx --cruise-speed 0.8 \
        --image /camera/color/image_raw --odom /odom --cmd /cmd_vel

Needs rclpy (a sourced ROS 2 install) and the message packages sensor_msgs, nav_msgs, geometry_msgs. Topics:
- image: sensor_msgs/Image, encoding rgb8 or bgr8;
- odom: nav_msgs/Odometry (REP-103: x forward, y left, yaw counter-clockwise) → citywalker odometry (x right,
  y forward, heading clockwise);
- cmd: geometry_msgs/Twist, linear.x = v, angular.z = ω (positive = left, as citywalker's ω).
For a Unitree Go2 without ROS, the same class works with `command` calling the SDK's `SportClient.Move(v, 0, ω)`.
"""

from __future__ import annotations

import argparse
import math
import threading
import time

import numpy as np
import rclpy
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import Image

from citywalker.deploy import (
    Controller,
    ControllerConfig,
    Navigator,
    Reading,
    RobotConfig,
    RouteTracker,
    Sensors,
    build_estimator,
    load_route,
)
from citywalker.deploy.gps_server import GpsServer, print_qr
from citywalker.deploy.runtime import Runtime


class Ros2Robot(Node):
    """The `citywalker.deploy.Robot` interface over ROS 2 topics; GPS and compass from the phone page."""

    def __init__(self, image: str, odom: str, cmd: str, gps: GpsServer):
        super().__init__("citywalker")
        self.gps, self.lock = gps, threading.Lock()
        self.frame, self.frame_t, self.odo = None, 0.0, None
        self.create_subscription(Image, image, self._on_image, 1)
        self.create_subscription(Odometry, odom, self._on_odom, 10)
        self.pub = self.create_publisher(Twist, cmd, 1)

    def _on_image(self, msg: Image) -> None:
        img = np.frombuffer(msg.data, np.uint8).reshape(msg.height, msg.step)[:, : msg.width * 3]
        img = img.reshape(msg.height, msg.width, 3)
        with self.lock:
            self.frame = img[..., ::-1].copy() if msg.encoding == "bgr8" else img.copy()
            self.frame_t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9

    def _on_odom(self, msg: Odometry) -> None:
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
        with self.lock:
            self.odo = (-p.y, p.x, -yaw)  # REP-103 → x right, y forward, heading clockwise

    def read(self) -> Reading:
        fix = self.gps.store.latest()
        compass = None if fix is None or fix.compass is None else math.radians(fix.compass)
        with self.lock:
            frame, frame_t, odo = self.frame, self.frame_t, self.odo
        if frame is None:
            frame, frame_t = np.zeros((8, 8, 3), np.uint8), 0.0  # no camera yet: the watchdog stops the robot
        return Reading(time.time(), frame, frame_t, Sensors(time.time(), fix, odo, compass))

    def command(self, v: float, omega: float) -> None:
        msg = Twist()
        msg.linear.x, msg.angular.z = float(v), float(omega)
        self.pub.publish(msg)

    def stop(self) -> None:
        self.command(0.0, 0.0)


def main() -> None:
    ap = argparse.ArgumentParser(description="drive a ROS 2 robot along a GPS route with a citywalker policy")
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--route", required=True, help="CSV, GPX or GeoJSON of GPS waypoints")
    ap.add_argument("--cruise-speed", type=float, default=1.0, help="m/s the robot walks at (÷ label rate = step)")
    ap.add_argument("--image", default="/camera/color/image_raw")
    ap.add_argument("--odom", default="/odom")
    ap.add_argument("--cmd", default="/cmd_vel")
    ap.add_argument("--rate", type=float, default=5.0, help="control steps per second")
    args = ap.parse_args()

    route = load_route(args.route)
    robot_config = RobotConfig(cruise_speed_mps=args.cruise_speed, max_v=args.cruise_speed)
    gps = GpsServer().start()
    print_qr(gps.url)
    rclpy.init()
    robot = Ros2Robot(args.image, args.odom, args.cmd, gps)
    spinner = threading.Thread(target=rclpy.spin, args=(robot,), daemon=True)
    spinner.start()
    runtime = Runtime(
        robot,
        Navigator.from_checkpoint(args.checkpoint, robot_config),  # label rate etc. from the checkpoint
        build_estimator("fused", route.geo),  # phone GPS + the robot's odometry (Kalman filter)
        RouteTracker.for_route(route),
        Controller(ControllerConfig(max_v=robot_config.max_v, max_omega=robot_config.max_omega)),
    )
    try:
        while not runtime.tracker.done:
            t0 = time.time()
            step = runtime.step()
            print(
                f"{step.status:16s} goal {step.goal_index + 1}/{len(route)} v={step.command.v:.2f} "
                f"ω={step.command.omega:+.2f}",
                end="\r",
            )
            time.sleep(max(0.0, 1.0 / args.rate - (time.time() - t0)))
        print("\narrived")
    finally:
        robot.stop()
        gps.stop()
        rclpy.shutdown()


if __name__ == "__main__":
    main()
