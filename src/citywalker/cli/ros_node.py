"""`citywalker ros-node --checkpoint CKPT --route ROUTE`: drive a ROS 1 robot along a GPS route (docs/deployment.md)."""

from __future__ import annotations

import argparse
from pathlib import Path

from citywalker.cli.common import Stopwatch, add_command, add_config_options, add_threads_option, set_threads


def register(sub) -> None:
    p = add_command(
        sub,
        "ros-node",
        help="a ROS 1 node: camera, NavSatFix, odometry, IMU in; cmd_vel, the predicted path, arrival, status out",
        example="citywalker ros-node --checkpoint runs/best.ckpt --route walk.gpx --set topics.odom=/odom "
        "--set cruise_speed_mps=0.8",
        description="Runs the citywalker runtime as a ROS 1 node until the route's goal is reached or the node is "
        "shut down. Parameters (the fields of Ros1RobotConfig: topics, rates, cruise speed, limits) come from "
        "--config YAML, then the node's private parameters on the parameter server (~topics/image, ~control_hz, "
        "...), then --set.",
    )
    p.add_argument("--checkpoint", default=None, help="policy checkpoint or ONNX export folder")
    p.add_argument("--route", type=Path, required=True, help="CSV, GPX or GeoJSON of GPS waypoints")
    p.add_argument("--planner", default="policy", help="registered planner: policy (default) or straight")
    add_config_options(p, "YAML of Ros1RobotConfig fields (topics, control_hz, cruise_speed_mps, …)")
    add_threads_option(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from citywalker.config import ConfigError, read_yaml_mapping
    from citywalker.deploy.ros1 import run_node

    watch = Stopwatch()
    set_threads(args)
    data = read_yaml_mapping(args.config) if args.config else {}
    if args.planner == "policy" and not args.checkpoint:
        raise ConfigError("the policy planner needs --checkpoint")
    options = {"checkpoint": str(args.checkpoint)} if args.planner == "policy" else {}
    ended, steps = run_node(data, str(args.route), args.planner, options, args.overrides)
    print(f"ros-node: {ended} after {steps} control steps in {watch}")
    return 0
