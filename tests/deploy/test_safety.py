"""The red-light stop layer on hand-drawn frames: where a lamp must be to stop the robot, and how long it holds."""

import math

import numpy as np
import pytest

from citywalker.camera import Intrinsics
from citywalker.deploy.fusion import Pose
from citywalker.deploy.safety import RedLightStop, RedLightStopConfig

K = Intrinsics(205.0, 205.0, 160.0, 120.0)
CAMERA_M = 0.5  # the camera's height: the default lamps (2.75 m above the ground) stand 2.25 m above it
RED = (251, 43, 27)


def frame(u0=170, v0=78, h=4, rgb=RED, w=4):
    """A 320 × 240 frame with one lit lamp `w` px wide and `h` px tall whose top-left pixel is (u0, v0)."""
    f = np.full((240, 320, 3), 40, np.uint8)
    if h:
        f[v0 : v0 + h, u0 : u0 + w] = rgb
    return f


def test_a_red_lamp_on_the_route_ahead_stops_the_robot_and_nothing_else_does():
    """A lamp 2.25 m above the camera whose centre is 40 px above the image centre is 205 · 2.25 / 40 = 11.53 m
    ahead, 12 px right of the centre 0.68 m to the right; 4 px tall, its size says 40 · 0.22 / 4 = 2.2 m above
    the camera (a pedestrian head's height): on a route straight ahead (north) it counts."""
    guard = RedLightStop(RedLightStopConfig(), K, CAMERA_M)
    pose = Pose(0.0, 0.0, 0.0, 0.0)  # at the origin facing north
    ahead = np.array([[0.0, -5.0], [0.0, 40.0]])
    z = 205.0 * 2.25 / 40
    lamps = guard.lamps_ahead(frame(), pose, ahead)
    assert lamps == pytest.approx(np.array([[12 * z / 205.0, z]]), abs=1e-6)
    assert guard.stop(0.0, frame(), pose, ahead)
    guard.reset()
    turning = np.array([[0.0, -5.0], [0.0, 3.0], [-40.0, 3.0]])  # the route turns left before the light
    assert not guard.stop(0.0, frame(), pose, turning)
    assert not guard.stop(0.0, frame(v0=116), pose, ahead)  # 0.11 m above the camera: not a signal head
    assert not guard.stop(0.0, frame(h=2, v0=79), pose, ahead)  # as high in the image, 2 px: 4.4 m up, a vehicle head
    assert not guard.stop(0.0, frame(h=2, v0=99), pose, ahead)  # 20 px above the centre: 23.1 m away, too far
    assert not guard.stop(0.0, frame(h=5, v0=60), pose, ahead)  # 57.5 px up, 8.02 m: the crossing it is on
    assert guard.stop(0.0, frame(h=5), pose, ahead)  # a larger box at the same elevation: as far, it counts
    guard.reset()
    assert not guard.stop(0.0, frame(rgb=(85, 244, 139)), pose, ahead)  # green
    assert not guard.stop(0.0, frame(w=1), pose, ahead)  # 1 × 4 px: a head seen edge-on, facing the cross street
    assert guard.stop(0.0, frame(w=3), pose, ahead)  # 3 × 4 px: seen ~50° off its axis, it faces this way
    guard.reset()
    beside = frame()
    for du in (8, 16):  # two more lamps 8 and 16 px away (within 6 lamp heights): heads side by side, it counts
        beside[78:82, 170 + du : 174 + du] = RED
    assert guard.stop(0.0, beside, pose, ahead)
    guard.reset()
    beside[78:82, 194:198] = RED  # a third, 24 px away: a row of red blobs is a striped surface, not a lamp
    assert not guard.stop(0.0, beside, pose, ahead)
    facing_east = Pose(0.0, 0.0, 0.0, math.pi / 2)  # the same lamp now lies east, far from the route
    assert not guard.stop(0.0, frame(), facing_east, ahead)
    low = RedLightStop(RedLightStopConfig(), K, 0.25)  # a camera 0.25 m high: the lamp 2.5 m above it, 12.81 m away
    assert low.lamps_ahead(frame(), pose, ahead)[0, 1] == pytest.approx(205.0 * 2.5 / 40)


def test_the_stop_holds_a_second_after_the_last_sighting():
    guard = RedLightStop(RedLightStopConfig(hold_s=1.0), K, CAMERA_M)
    pose, ahead = Pose(0.0, 0.0, 0.0, 0.0), np.array([[0.0, 0.0], [0.0, 40.0]])
    assert guard.stop(0.0, frame(), pose, ahead)
    assert guard.stop(0.6, frame(h=0), pose, ahead)  # the lamp dropped out of one frame: still stopped
    assert not guard.stop(1.2, frame(h=0), pose, ahead)
    with pytest.raises(Exception, match="min_height_m"):
        RedLightStop(RedLightStopConfig(min_height_m=6.0), K, CAMERA_M)
    with pytest.raises(Exception, match="camera"):
        RedLightStop(RedLightStopConfig(), K, 3.0)  # above the lamps
