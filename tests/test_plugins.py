"""Plug-ins from another package: a tiny package, installed with pip beside citywalker, adds an encoder, a VO
backend, a detector, a planner and a robot kind through entry points — none of our files names it — and each is
listed, built from its config dataclass and refused with a bad option like a built-in part."""

from __future__ import annotations

import subprocess
import sys
import textwrap

PLUGIN = '''
from dataclasses import dataclass

import numpy as np
import torch

from citywalker.deploy.navigator import StraightPlanner
from citywalker.deploy.robot import RobotConfig
from citywalker.evaluation.detectors import Detections, Detector
from citywalker.models.encoders import FrameEncoder
from citywalker.odometry import OdometryBackend, OdometryResult


class MeanColour(FrameEncoder):
    """Features: the mean of each colour channel, times `gain`."""

    name, dim = "mean-colour", 3

    @dataclass
    class Config:
        gain: float = 1.0

    def __init__(self, config):
        super().__init__()
        self.config = config

    def preprocess(self, frames):
        return frames

    def encode(self, x):
        return x.mean(dim=(2, 3)) * self.config.gain

    def describe(self):
        return {"name": self.name, "gain": self.config.gain}


@dataclass
class StillConfig:
    frames_needed: int = 2


class StandStill(OdometryBackend):
    Config = StillConfig

    def run(self, frames, intrinsics, clip):
        return OdometryResult([], {"frames_needed": self.config.frames_needed})


class Nobody(Detector):
    name, labels, limits = "nobody", frozenset({"person"}), "sees nobody"

    @dataclass
    class Config:
        min_score: float = 0.5

    def __init__(self, config):
        self.config = config

    def detect(self, frame):
        return Detections(frame.shape[1], frame.shape[0])


@dataclass
class SlowConfig:
    factor: float = 0.5


def slow_straight(config, robot):
    return StraightPlanner(robot.cruise_speed_mps * config.factor)


slow_straight.Config = SlowConfig  # a factory function names its config the same way a class does


@dataclass
class ParkedConfig(RobotConfig):
    where: str = "kerb"


class Parked:
    """A robot that never moves (its camera sees grey)."""

    Config = ParkedConfig

    def __init__(self, config):
        self.config, self.commands = config, []

    def read(self):
        return None

    def command(self, v, omega):
        self.commands.append((v, omega))

    def stop(self):
        self.command(0.0, 0.0)
'''

SETUP = """
[build-system]
requires = ["setuptools>=68"]
build-backend = "setuptools.build_meta"

[project]
name = "citywalker-plugin-probe"
version = "0.1"

[project.entry-points."citywalker.encoders"]
mean-colour = "citywalker_plugin_probe:MeanColour"

[project.entry-points."citywalker.vo_backends"]
stand-still = "citywalker_plugin_probe:StandStill"

[project.entry-points."citywalker.detectors"]
nobody = "citywalker_plugin_probe:Nobody"

[project.entry-points."citywalker.planners"]
slow-straight = "citywalker_plugin_probe:slow_straight"

[project.entry-points."citywalker.robots"]
parked = "citywalker_plugin_probe:Parked"
"""

CHECK = """
import numpy as np, torch
from citywalker.config import ConfigError
from citywalker.deploy.navigator import PLANNERS, build_planner
from citywalker.deploy.robot import ROBOTS, RobotConfig, build_robot
from citywalker.evaluation.detectors import build_detector, detector_names
from citywalker.models.encoders import ENCODERS, build_encoder
from citywalker.odometry import backend_names, build_backend

assert "mean-colour" in ENCODERS.names() and "tiny" in ENCODERS.names()
enc = build_encoder("mean-colour", gain=2.0)
assert torch.allclose(enc(torch.full((1, 3, 8, 8), 0.25)), torch.full((1, 3), 0.5))
assert "stand-still" in backend_names()
assert build_backend("stand-still", frames_needed=4).params() == {"frames_needed": 4}
assert "nobody" in detector_names() and build_detector("nobody", min_score="0.7").config.min_score == 0.7
assert "slow-straight" in PLANNERS.names()
assert build_planner("slow-straight", {"factor": 0.25}, RobotConfig(cruise_speed_mps=2.0)).step_length == 0.5
assert {"parked", "sim"} <= set(ROBOTS.names())
robot = build_robot("parked", {"where": "corner", "cruise_speed_mps": 0.8})
assert (robot.config.where, robot.config.cruise_speed_mps) == ("corner", 0.8)
try:
    build_encoder("mean-colour", colour="red")
except ConfigError as e:
    assert "colour" in str(e)
else:
    raise AssertionError("a bad option was accepted")
print("plugins ok")
"""


def test_a_plugin_package_adds_parts_through_entry_points(tmp_path):
    src = tmp_path / "src"
    (src / "citywalker_plugin_probe").mkdir(parents=True)
    (src / "citywalker_plugin_probe" / "__init__.py").write_text(textwrap.dedent(PLUGIN))
    (src / "pyproject.toml").write_text(textwrap.dedent(SETUP))
    target = tmp_path / "site"
    pip = [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation", "--no-index"]
    subprocess.run([*pip, "--target", str(target), str(src)], check=True, capture_output=True, text=True)
    env = {"PYTHONPATH": str(target), "PATH": "/usr/bin:/bin"}
    run = subprocess.run([sys.executable, "-c", CHECK], capture_output=True, text=True, env=env)
    assert run.returncode == 0 and "plugins ok" in run.stdout, run.stderr
    bare = subprocess.run(
        [sys.executable, "-c", "from citywalker.models.encoders import ENCODERS; print(ENCODERS.names())"],
        capture_output=True,
        text=True,
    )
    assert "mean-colour" not in bare.stdout  # without the package, nothing of it is found
