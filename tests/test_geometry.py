import math

import numpy as np
import pytest

from citywalker import geometry as g


def test_quaternion_round_trip_and_known_rotation():
    # 90° about z: x → y
    q = np.array([0, 0, math.sin(math.pi / 4), math.cos(math.pi / 4)])
    r = g.quat_to_rot(q)
    np.testing.assert_allclose(r @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    rng = np.random.default_rng(0)
    qs = rng.normal(size=(50, 4))
    qs /= np.linalg.norm(qs, axis=1, keepdims=True)
    qs[qs[:, 3] < 0] *= -1
    np.testing.assert_allclose(g.rot_to_quat(g.quat_to_rot(qs)), qs, atol=1e-10)


def test_rotvec_matches_quaternion():
    v = np.array([0.1, -0.2, 0.3])
    ang = np.linalg.norm(v)
    q = np.concatenate([v / ang * math.sin(ang / 2), [math.cos(ang / 2)]])
    np.testing.assert_allclose(g.rotvec_to_rot(v), g.quat_to_rot(q), atol=1e-12)
    assert g.rot_angle_deg(g.rotvec_to_rot(v)) == pytest.approx(math.degrees(ang))


def test_invert_pose():
    p = g.make_pose(g.rotvec_to_rot([0.3, 0.1, -0.5]), [1.0, 2.0, 3.0])
    np.testing.assert_allclose(g.invert_pose(p) @ p, np.eye(4), atol=1e-12)


def test_agent_frame_hand_worked():
    # agent at (1, 1) facing east (90° from +y towards +x): 2 m east is 2 m ahead, 1 m south is 1 m right
    pts = np.array([[3.0, 1.0], [1.0, 0.0]])
    out = g.to_agent_frame(pts, origin=[1.0, 1.0], heading=math.pi / 2)
    np.testing.assert_allclose(out, [[0.0, 2.0], [1.0, 0.0]], atol=1e-12)


def test_agent_frame_right_is_positive_x():
    # facing north (heading 0): east is right (+x), north is forward (+y)
    out = g.to_agent_frame(np.array([[1.0, 0.0], [0.0, 2.0]]), origin=[0, 0], heading=0.0)
    np.testing.assert_allclose(out, [[1.0, 0.0], [0.0, 2.0]], atol=1e-12)
    # facing east: south is right
    out = g.to_agent_frame(np.array([[0.0, -1.0]]), origin=[0, 0], heading=math.pi / 2)
    np.testing.assert_allclose(out, [[1.0, 0.0]], atol=1e-12)
    back = g.from_agent_frame(out, origin=[0, 0], heading=math.pi / 2)
    np.testing.assert_allclose(back, [[0.0, -1.0]], atol=1e-12)
    assert g.agent_angle(np.array([1.0, 1.0])) == pytest.approx(math.pi / 4)


def _walk(pitch_deg: float, roll_deg: float) -> np.ndarray:
    """A camera walking 10 m forward then turning right, pitched and rolled, OpenCV axes, y-down world."""
    poses = []
    pitch = g.rotvec_to_rot([math.radians(pitch_deg), 0, 0])
    roll = g.rotvec_to_rot([0, 0, math.radians(roll_deg)])
    for i in range(20):
        yaw = 0.0 if i < 10 else math.radians(9 * (i - 9))  # turn right (clockwise from above)
        # yaw about the world's −y (up) axis: positive yaw turns forward (z) towards right (x)
        r_yaw = g.rotvec_to_rot([0, yaw, 0])
        pos = np.array([0.0, 0.0, float(i)]) if i < 10 else None
        poses.append((r_yaw @ pitch @ roll, pos))
    out = []
    p = np.zeros(3)
    for r, pos in poses:
        if pos is None:
            p = p + r[:, 2] * np.array([1, 0, 1]) / np.linalg.norm(r[:, 2] * np.array([1, 0, 1]))
        else:
            p = pos
        out.append(g.make_pose(r, p))
    return np.stack(out)


def test_gravity_alignment_removes_pitch_and_roll():
    flat = g.project_to_ground(_walk(0, 0))
    tilted = g.project_to_ground(_walk(8, 5), up=np.array([0, -1.0, 0]))
    # with the true up, positions are unchanged by pitch and roll and headings only differ by roll's leak
    np.testing.assert_allclose(tilted.xy, flat.xy, atol=1e-9)
    # the first 10 steps go straight: constant heading; then a 90° right turn increases it by 90°
    np.testing.assert_allclose(flat.heading[:10], flat.heading[0], atol=1e-9)
    assert math.degrees(g.wrap_angle(flat.heading[-1] - flat.heading[0])) == pytest.approx(90.0, abs=1e-6)
    np.testing.assert_allclose(tilted.heading, flat.heading, atol=1e-9)


def test_estimate_up_from_tilted_cameras():
    up = g.estimate_up(_walk(8, 0)[:10])
    # on the straight part a constant 8° pitch tilts every camera's up axis by 8°
    ang = math.degrees(math.acos(np.dot(up, [0, -1, 0])))
    assert ang == pytest.approx(8.0, abs=0.5)


def test_geo_reference_known_points():
    ref = g.GeoReference(40.7128, -74.0060)  # New York
    # one degree of latitude at 40.7° N is 111,034 m on WGS-84 (meridional arc, standard tables: 111,03x m)
    north = ref.to_local(41.7128, -74.0060)[1]
    assert north == pytest.approx(111_034, rel=2e-3)
    # one degree of longitude at 40.7128° N: 84,400 m (prime-vertical radius × cos φ)
    east = ref.to_local(40.7128, -73.0060)[0]
    assert east == pytest.approx(84_400, rel=2e-3)
    pts = np.array([[10.0, -25.0], [300.0, 400.0]])
    np.testing.assert_allclose(ref.to_local(*ref.to_latlon(pts).T), pts, atol=1e-6)
    with pytest.raises(ValueError):
        g.GeoReference(95.0, 0.0)


def test_wrap_angle():
    assert g.wrap_angle(3 * math.pi) == pytest.approx(-math.pi)
    np.testing.assert_allclose(g.wrap_angle(np.array([0.1, 2 * math.pi + 0.1])), [0.1, 0.1])


def test_polyline_nearest_by_hand():
    from citywalker.geometry import polyline_nearest

    line = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    foot, d, s, tangent = polyline_nearest(line, np.array([5.0, 2.0]))
    assert foot == pytest.approx([5.0, 0.0]) and d == pytest.approx(2.0) and s == pytest.approx(5.0)
    assert tangent == pytest.approx([1.0, 0.0])
    foot, d, s, tangent = polyline_nearest(line, np.array([12.0, 5.0]))
    assert foot == pytest.approx([10.0, 5.0]) and d == pytest.approx(2.0) and s == pytest.approx(15.0)
    assert tangent == pytest.approx([0.0, 1.0])
    # only arc lengths 12–18 count: the nearest such point to (5, 1) is (10, 2), 12 m along
    foot, d, s, _ = polyline_nearest(line, np.array([5.0, 1.0]), near=15.0, window=3.0)
    assert foot == pytest.approx([10.0, 2.0]) and s == pytest.approx(12.0) and d == pytest.approx(math.hypot(5, 1))
