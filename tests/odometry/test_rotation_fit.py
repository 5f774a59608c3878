"""`rotation_fit`: a rotation and the lens terms fitted together, against views made with a known lens.

The truth is constructed: rays seen by a barrel lens (f 300 px, k1 −0.20, k2 +0.05) before and after a known
rotation, or from two places (a camera that walked), projected with `Intrinsics` and fitted from the default
camera (410 px, no distortion).
"""

from __future__ import annotations

import numpy as np

from citywalker.camera import Intrinsics
from citywalker.geometry import rot_angle_deg, rotvec_to_rot
from citywalker.odometry.rotation_fit import fit_rotation

LENS = Intrinsics(300.0, 300.0, 320.0, 180.0, k1=-0.20, k2=0.05)
START = Intrinsics(410.0, 410.0, 320.0, 180.0)
SIGMA = {"f": 0.5, "k1": 0.2, "k2": 0.05}


def _points(rng: np.random.Generator, n: int = 400) -> np.ndarray:
    """Points in front of the camera whose image fills the frame, 3–30 m away."""
    uv = np.stack([rng.uniform(10, 630, n), rng.uniform(10, 350, n)], axis=1)
    rays = np.hstack([LENS.pixels_to_normalised(uv), np.ones((n, 1))])
    return rays * rng.uniform(3.0, 30.0, (n, 1))


def test_a_turn_seen_through_an_unknown_lens_gives_the_rotation_and_the_lens():
    rng = np.random.default_rng(0)
    x = _points(rng)
    r = rotvec_to_rot(np.radians([2.0, 8.0, 0.5]))
    xa, xb = LENS.project(x), LENS.project(x @ r.T)
    fit = fit_rotation(xa, xb, START, ("f", "k1", "k2"), SIGMA)
    assert fit.unexplained_px < 0.05 and not fit.at_bound
    assert abs(fit.camera.fx / LENS.fx - 1) < 0.01
    assert abs(fit.camera.k1 - LENS.k1) < 0.01 and abs(fit.camera.k2 - LENS.k2) < 0.01
    assert rot_angle_deg(fit.rotation @ r.T) < 0.01
    assert fit.std["f"] < 0.01  # tracks without noise: the lens is determined


def test_with_the_lens_fixed_a_wrong_lens_leaves_motion_unexplained():
    """The same turn under the default camera: the lens error shows as image motion no rotation explains
    (what the tracker would take for parallax)."""
    rng = np.random.default_rng(1)
    x = _points(rng)
    r = rotvec_to_rot(np.radians([2.0, 8.0, 0.5]))
    fit = fit_rotation(LENS.project(x), LENS.project(x @ r.T), START)
    assert fit.unexplained_px > 1.0


def test_a_camera_that_walked_is_no_rotation_whatever_the_lens():
    """One metre forward and 0.3 m to the side with a 5° turn: no lens within the bounds turns that into a
    rotation (the median point is left pixels off)."""
    rng = np.random.default_rng(2)
    x = _points(rng)
    r = rotvec_to_rot(np.radians([0.0, 5.0, 0.0]))
    moved = (x - np.array([0.3, 0.0, 1.0])) @ r.T
    fit = fit_rotation(LENS.project(x), LENS.project(moved), START, ("f", "k1", "k2"), SIGMA)
    assert fit.unexplained_px > 2.0
