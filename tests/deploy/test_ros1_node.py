"""The ROS 1 node against a real roscore: the test plays the simulator's camera frames, GPS fixes, odometry and
compass into ROS, steps the simulator with the `cmd_vel` that comes back (a closed loop through ROS), and checks
the node's outputs against the simulator's ground truth and the watchdog's rules."""

from __future__ import annotations

import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from citywalker.rosmsg import (
    compass_from_enu_yaw,
    fix_accuracy,
    odometry_from_rep103,
    waypoints_to_rep103,
)

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.slow


def test_conversions_by_hand():
    # REP-103 odometry: 2 m forward, 1 m left, yaw 90° left → 1 m left = x −1, 2 m forward = y 2, heading −90°
    x, y, h = odometry_from_rep103(2.0, 1.0, math.pi / 2)
    assert (x, y) == (-1.0, 2.0) and h == pytest.approx(-math.pi / 2)
    assert compass_from_enu_yaw(0.0) == pytest.approx(math.pi / 2)  # facing east
    assert compass_from_enu_yaw(math.pi / 2) == pytest.approx(0.0)  # facing north
    assert np.allclose(waypoints_to_rep103(np.array([[1.0, 3.0]])), [[3.0, -1.0]])  # 1 m right → y = −1
    assert fix_accuracy([4.0, 0, 0, 0, 4.0, 0, 0, 0, 9.0], 2) == pytest.approx(1.515 * 2.0)
    assert fix_accuracy([0.0] * 9, 0) is None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def ros(require, tmp_path_factory):
    """A roscore on a free port, and rospy in this process as a node that plays the robot."""
    require(shutil.which("roscore") is not None, "roscore not installed (apt-get install ros-core; scripts/setup.sh)")
    from citywalker.deploy.ros1 import import_ros
    from citywalker.errors import MissingDependencyError

    try:
        r = import_ros()
    except MissingDependencyError as e:
        require(False, str(e))
    home = tmp_path_factory.mktemp("ros-home")
    port = _free_port()
    env = {**os.environ, "ROS_MASTER_URI": f"http://127.0.0.1:{port}", "ROS_HOME": str(home)}
    env.update(ROS_LOG_DIR=str(home / "log"), ROS_HOSTNAME="127.0.0.1")
    core = subprocess.Popen(
        ["roscore", "-p", str(port)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    saved = {k: os.environ.get(k) for k in ("ROS_MASTER_URI", "ROS_HOME", "ROS_LOG_DIR", "ROS_HOSTNAME")}
    os.environ.update({k: env[k] for k in saved})
    try:
        deadline = time.monotonic() + 60
        import rosgraph

        while not rosgraph.is_master_online():
            assert core.poll() is None, "roscore exited"
            assert time.monotonic() < deadline, "roscore did not come up in 60 s"
            time.sleep(0.3)
        r.rospy.init_node("citywalker_test_robot", anonymous=True, disable_signals=True)
        yield r, env
    finally:
        if "rospy" in sys.modules:
            sys.modules["rospy"].signal_shutdown("tests done")
        os.killpg(core.pid, signal.SIGINT)
        try:
            core.wait(15)
        except subprocess.TimeoutExpired:
            os.killpg(core.pid, signal.SIGKILL)
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


@pytest.fixture(scope="module")
def sim():
    from citywalker.sim import CameraConfig, CityConfig, Env, SimConfig

    env = Env(
        SimConfig(
            seed=7,
            city=CityConfig(blocks_x=3, blocks_y=3, construction_zones=0),
            pedestrians=0,
            camera=CameraConfig(width=160, height=120, height_m=1.0),
        )
    )
    yield env
    env.close()


class Player:
    """The robot side: publishes the simulator's sensors into ROS and steps it with the node's last `cmd_vel`."""

    def __init__(self, r, env, prefix: str, compressed: bool):
        rospy = r.rospy
        self.r, self.env, self.compressed = r, env, compressed
        self.image = rospy.Publisher(
            f"{prefix}/image" + ("/compressed" if compressed else ""),
            r.CompressedImage if compressed else r.Image,
            queue_size=1,
        )
        self.fix = rospy.Publisher(f"{prefix}/fix", r.NavSatFix, queue_size=5)
        self.odom = rospy.Publisher(f"{prefix}/odom", r.Odometry, queue_size=5)
        self.imu = rospy.Publisher(f"{prefix}/imu", r.Imu, queue_size=5)
        self.cmds: list[tuple[float, float, float]] = []
        self.statuses: list[str] = []
        self.paths: list = []
        self.arrived = False
        rospy.Subscriber(
            f"{prefix}/cmd_vel", r.Twist, lambda m: self.cmds.append((time.monotonic(), m.linear.x, m.angular.z))
        )
        rospy.Subscriber(f"{prefix}/status", r.String, lambda m: self.statuses.append(m.data))
        rospy.Subscriber(f"{prefix}/path", r.Path, self.paths.append)
        rospy.Subscriber(f"{prefix}/arrived", r.Bool, lambda m: setattr(self, "arrived", bool(m.data)))
        self.last_fix_t = -1.0
        self.done = False  # the simulator ended the episode (it is then held where it is)

    def connected(self) -> bool:
        return self.image.get_num_connections() > 0 and self.fix.get_num_connections() > 0 and len(self.cmds) > 0

    def publish(self, obs, frames: bool = True, position: bool = True) -> None:
        import cv2

        r, now = self.r, self.r.rospy.Time.now()
        if frames:
            if self.compressed:
                msg = r.CompressedImage(format="jpeg", data=cv2.imencode(".jpg", obs.frame[..., ::-1])[1].tobytes())
            else:
                h, w = obs.frame.shape[:2]
                msg = r.Image(height=h, width=w, encoding="rgb8", step=3 * w, data=obs.frame.tobytes())
            msg.header.stamp = now
            self.image.publish(msg)
        if position and obs.gps is not None and obs.gps.t > self.last_fix_t:
            self.last_fix_t = obs.gps.t
            fix = r.NavSatFix(latitude=obs.gps.lat, longitude=obs.gps.lon)
            sigma = obs.gps.accuracy / 1.515
            fix.position_covariance = [sigma**2, 0, 0, 0, sigma**2, 0, 0, 0, 4 * sigma**2]
            fix.position_covariance_type = 2
            fix.header.stamp = now
            self.fix.publish(fix)
        if position:
            x, y, heading = obs.odometry  # ours (x right, y forward, heading clockwise) → REP-103
            odom = r.Odometry()
            odom.header.stamp = now
            odom.pose.pose.position.x, odom.pose.pose.position.y = y, -x
            odom.pose.pose.orientation.z, odom.pose.pose.orientation.w = math.sin(-heading / 2), math.cos(-heading / 2)
            self.odom.publish(odom)
        imu = r.Imu()
        imu.header.stamp = now
        yaw = math.pi / 2 - obs.compass  # compass → ENU yaw
        imu.orientation.z, imu.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
        self.imu.publish(imu)

    def drive(self, obs, seconds: float, **publish):
        """Play at the simulator's control rate for `seconds`, stepping it with the latest command."""
        period = 1.0 / self.env.cfg.control_hz
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            t0 = time.monotonic()
            self.publish(obs, **publish)
            v, omega = self.cmds[-1][1:] if self.cmds else (0.0, 0.0)
            if not self.done:
                obs, self.done, _ = self.env.step(v, omega)
            time.sleep(max(0.0, period - (time.monotonic() - t0)))
        return obs


def _start_node(ros_env, tmp_path, route_csv, extra: list[str]) -> subprocess.Popen:
    env = {**ros_env, "PYTHONPATH": str(REPO / "src")}
    with open(tmp_path / "node.log", "w") as log:  # the child keeps its own descriptor
        return subprocess.Popen(
            [sys.executable, "-m", "citywalker", "ros-node", "--route", str(route_csv), "--threads", "1", *extra],
            env=env,
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )


def _stop(node: subprocess.Popen, tmp_path) -> str:
    if node.poll() is None:
        os.killpg(node.pid, signal.SIGINT)
        try:
            node.wait(20)
        except subprocess.TimeoutExpired:
            os.killpg(node.pid, signal.SIGKILL)
    return (tmp_path / "node.log").read_text()


def _route_csv(env, path: Path, seed: int, scenario: str):
    obs = env.reset(seed=seed, scenario=scenario)
    path.write_text("lat,lon\n" + "".join(f"{lat!r},{lon!r}\n" for lat, lon in env.route))
    return obs


def _wait_connected(player, node, tmp_path, obs):
    deadline = time.monotonic() + 90  # the node imports torch and loads the policy first
    while not player.connected():
        assert node.poll() is None, f"node exited:\n{(tmp_path / 'node.log').read_text()[-3000:]}"
        assert time.monotonic() < deadline, f"node never answered:\n{(tmp_path / 'node.log').read_text()[-3000:]}"
        player.publish(obs)
        time.sleep(0.2)


def test_policy_node_drives_from_frames_and_fixes_and_stops_on_stale_inputs(ros, sim, tmp_path, tiny_ckpt):
    r, ros_env = ros
    obs = _route_csv(sim, tmp_path / "route.csv", seed=1, scenario="forward")
    player = Player(r, sim, "/robot", compressed=False)
    topics = [f"--set=topics.{k}=/robot/{k}" for k in ("fix", "odom", "imu", "cmd_vel", "path", "arrived", "status")]
    topics[0] = "--set=topics.gps=/robot/fix"
    node = _start_node(ros_env, tmp_path, tmp_path / "route.csv", ["--checkpoint", str(tiny_ckpt), *topics])
    try:
        r.rospy.set_param("/citywalker/topics/image", "/robot/image")  # from the parameter server, not --set
        _wait_connected(player, node, tmp_path, obs)
        start = sim.episode.trajectory[-1, 1:4].copy()  # east, north, heading
        n0 = len(player.cmds)
        obs = player.drive(obs, 3.0)
        fresh = player.statuses[-10:]
        moving = [c for c in player.cmds[n0:] if c[1] > 0 or c[2] != 0]
        assert "ok" in fresh and moving, (fresh, player.cmds[-5:])
        assert all(0 <= v <= 1.0 + 1e-9 and abs(w) <= 1.0 + 1e-9 for _, v, w in player.cmds)  # RobotConfig limits
        path = player.paths[-1]
        assert path.header.frame_id == "base_link" and len(path.poses) == 5
        moved = np.abs(sim.episode.trajectory[-1, 1:4] - start)  # it moved or turned under the node's commands
        assert moved.max() > 0.05, (moved, player.done, player.cmds[-5:])
        # the camera goes silent: within the 1 s frame timeout (+ one control period) the robot is stopped
        t_silent = time.monotonic()
        obs = player.drive(obs, 2.0, frames=False)
        late = [c for c in player.cmds if c[0] > t_silent + 1.0 + 0.5]
        assert late and all(v == 0.0 and w == 0.0 for _, v, w in late)
        assert player.statuses[-1] == "stale_frame"
        # frames come back but GPS and odometry go silent: stopped once the position is older than the 3 s limit
        # (with odometry alone the fused estimate stays current: dead reckoning)
        obs = player.drive(obs, 1.0)
        assert player.statuses[-1] == "ok"
        t_silent = time.monotonic()
        obs = player.drive(obs, 5.0, position=False)
        late = [c for c in player.cmds if c[0] > t_silent + 4.5]
        assert late and all(v == 0.0 and w == 0.0 for _, v, w in late)
        assert player.statuses[-1].startswith("stale_position")
    finally:
        log = _stop(node, tmp_path)
        r.rospy.delete_param("/citywalker/topics/image")
    assert "Traceback" not in log, log[-3000:]


def test_straight_node_with_compressed_frames_and_the_matched_position_closes_the_loop(ros, sim, tmp_path):
    r, ros_env = ros
    obs = _route_csv(sim, tmp_path / "route.csv", seed=2, scenario="forward")
    goal = sim.geo.to_local(*sim.route[-1])
    config = tmp_path / "robot.yaml"
    names = {k: f"/cam_robot/{k}" for k in ("fix", "odom", "imu", "cmd_vel", "path", "arrived", "status")}
    names["gps"] = names.pop("fix")
    names["image"] = "/cam_robot/image/compressed"
    lines = "".join(f"  {k}: {v}\n" for k, v in names.items())
    # the fused filter held to the route (the simulator's route is the walkable path)
    config.write_text(f"image_transport: compressed\ncontrol_hz: 5\nposition_source: matched\ntopics:\n{lines}")
    player = Player(r, sim, "/cam_robot", compressed=True)
    node = _start_node(ros_env, tmp_path, tmp_path / "route.csv", ["--planner", "straight", "--config", str(config)])
    try:
        _wait_connected(player, node, tmp_path, obs)
        d0 = float(np.hypot(*(sim.episode.trajectory[-1, 1:3] - goal)))
        obs = player.drive(obs, 6.0)
        d1 = float(np.hypot(*(sim.episode.trajectory[-1, 1:3] - goal)))
        # ≤ 1 m/s for 6 s, turning first: the true distance to the goal fell by metres, without a collision
        assert d0 - d1 > 2.0, (d0, d1, player.statuses[-5:])
        assert not sim.episode.collisions
    finally:
        log = _stop(node, tmp_path)
    assert "Traceback" not in log, log[-3000:]
    assert "matched position" in log, log[-3000:]
