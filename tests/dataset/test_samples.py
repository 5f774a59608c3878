"""Samples against hand-worked numbers: label grid, agent frame, normalisation, gravity, targets, segments."""

from __future__ import annotations

import math

import numpy as np
import pytest

from citywalker.dataset.evalset import EvalSet
from citywalker.dataset.format import Dataset, DatasetError
from citywalker.dataset.gps import format_gps
from citywalker.dataset.samples import (
    SampleConfig,
    SampleIndex,
    build_eval_set,
    draw_sample,
    label_grid,
    write_eval_set,
)
from citywalker.geometry import GeoReference, make_pose, rotvec_to_rot
from citywalker.trajectory import Trajectory

QUIET = SampleConfig(noise_std=0.0, stride=1)


class FixedRng:
    """Stands in for np.random.Generator: fixed answers, and a log of the integer ranges asked for."""

    def __init__(self, u: float, k: int | None = None, noise: np.ndarray | None = None):
        self.u, self.k, self.noise, self.ranges = u, k, noise, []

    def random(self):
        return self.u

    def integers(self, lo, hi):
        self.ranges.append((lo, hi))
        return lo if self.k is None else self.k

    def normal(self, mu, sigma, size):
        return self.noise * sigma if self.noise is not None else np.zeros(size)


def l_dataset(make_dataset, paths, speed=1.0, transform=None, **kw):
    t, xz, h = paths.l_path(speed=speed)
    poses = paths.upright_poses(xz, h)
    if transform is not None:
        poses = transform(poses)
    return Dataset(make_dataset({"walk": Trajectory(t, poses)}, **kw))


def window(index: SampleIndex, t_now: float) -> int:
    return next(i for i, (ti, j) in enumerate(index.windows) if index.tracks[ti].t[j] == pytest.approx(t_now))


def test_label_grid_picks_rows_by_timestamp_and_marks_holes():
    times = np.array([0.0, 0.21, 0.4, 0.98, 1.2, 2.03, 3.6, 4.01])  # no row near 3.0
    assert label_grid(times, 1.0, 0.25).tolist() == [0, 3, 5, -1, 7]
    assert label_grid(times, 2.0, 0.25).tolist() == [0, 2, 3, -1, 5, -1, -1, 6, 7]


def test_agent_frame_and_normalisation_on_an_l_walk(make_dataset, paths):
    ds = l_dataset(make_dataset, paths, speed=1.5)
    index = SampleIndex.build(ds, "train", QUIET)
    tr = index.tracks[0]
    assert tr.step_length == pytest.approx(1.5)  # metres per 1 Hz step
    assert np.all(np.diff(tr.t) == pytest.approx(1.0)) and tr.rows[:3].tolist() == [0, 5, 10]
    # before the corner (t = 8 s, corner at 10 s heading +z, then right along +x)
    s = draw_sample(tr, 8, FixedRng(u=0.9, k=13), QUIET)
    np.testing.assert_allclose(s.coords[:5], [[0, -4], [0, -3], [0, -2], [0, -1], [0, 0]], atol=1e-9)
    np.testing.assert_allclose(s.waypoints, [[0, 1], [0, 2], [1, 2], [2, 2], [3, 2]], atol=1e-9)
    np.testing.assert_allclose(s.coords[5], [13 - 2, 2], atol=1e-9)  # position at t = 21 s
    assert s.obs_rows.tolist() == [20, 25, 30, 35, 40] and s.future_rows.tolist() == [45, 50, 55, 60, 65]
    assert s.obs_times.tolist() == [4, 5, 6, 7, 8] and s.step_length == pytest.approx(1.5)
    # after the corner (t = 12 s, facing +x: right is −z)
    s = draw_sample(tr, 12, FixedRng(u=0.9, k=11), QUIET)
    np.testing.assert_allclose(s.coords[:5], [[2, -2], [1, -2], [0, -2], [0, -1], [0, 0]], atol=1e-9)
    np.testing.assert_allclose(s.waypoints, [[0, k] for k in range(1, 6)], atol=1e-9)
    np.testing.assert_allclose(s.coords[5], [0, 11], atol=1e-9)


def test_target_and_arrival_draws(make_dataset, paths):
    ds = l_dataset(make_dataset, paths)
    index = SampleIndex.build(ds, "train", QUIET)
    tr = index.tracks[0]  # 61 grid steps, t = 0..60 s
    rng = FixedRng(u=0.29)  # < 0.3 → arrived, offsets 5..10
    s = draw_sample(tr, 8, rng, QUIET)
    assert s.arrival == 1.0 and rng.ranges == [(5, 11)] and s.target_offset == 5
    rng = FixedRng(u=0.3)  # not arrived, 11..50
    s = draw_sample(tr, 8, rng, QUIET)
    assert s.arrival == 0.0 and rng.ranges == [(11, 51)]
    # near the end the range is cut to the 60 − 45 = 15 steps left (truncate, as the reference)
    rng = FixedRng(u=0.5)
    draw_sample(tr, 45, rng, QUIET)
    assert rng.ranges == [(11, 16)]
    # windows need room for the smallest not-arrived offset (11): last current step 60 − 11 = 49
    assert index.tracks[0].t[index.windows[-1, 1]] == 49 and index.windows[0, 1] == 4
    skip = SampleIndex.build(ds, "train", SampleConfig(stride=1, target_beyond_end="skip"))
    assert skip.windows[-1, 1] == 60 - 50
    # reference stride 5: current steps 4, 9, 14, ...
    assert SampleIndex.build(ds, "train", SampleConfig()).windows[:3, 1].tolist() == [4, 9, 14]
    # noise goes onto the 4 past positions only, in step units
    noise = np.arange(8.0).reshape(4, 2)
    s = draw_sample(tr, 8, FixedRng(u=0.9, k=20, noise=noise), SampleConfig(noise_std=0.5))
    np.testing.assert_allclose(s.coords[:4] - [[0, -4], [0, -3], [0, -2], [0, -1]], 0.5 * noise, atol=1e-9)
    np.testing.assert_allclose(s.coords[4:], [[0, 0], [18, 2]], atol=1e-9)
    # statistics of the real generator: arrived share and offset ranges
    rng = np.random.default_rng(0)
    draws = [index.draw(i % len(index), rng) for i in range(3000)]
    arr = np.array([d.arrival for d in draws])
    off = np.array([d.target_offset for d in draws])
    assert abs(arr.mean() - 0.3) < 0.03
    assert off[arr == 1].min() == 5 and off[arr == 1].max() == 10
    assert off[arr == 0].min() == 11 and off[arr == 0].max() == 50


def _tilt(poses: np.ndarray, pitch_deg: float, world_rotvec=(0.3, -0.5, 0.2), shake_deg: float = 0.0):
    """Pitch every camera by `pitch_deg` (about its x axis), optionally with alternating ±`shake_deg` roll,
    and express everything in a rotated world frame (as VO's first-camera frame would be)."""
    pitch = rotvec_to_rot(np.array([math.radians(pitch_deg), 0.0, 0.0]))
    w = make_pose(rotvec_to_rot(np.array(world_rotvec)), np.array([3.0, -1.0, 7.0]))
    out = poses.copy()
    for i in range(len(out)):
        roll = rotvec_to_rot(np.array([0.0, 0.0, math.radians(shake_deg * (-1) ** i)]))
        out[i, :3, :3] = out[i, :3, :3] @ pitch @ roll
    return w @ out


@pytest.mark.parametrize("pitch,shake", [(-20.0, 0.0), (-12.0, 8.0)])
def test_gravity_alignment_tilted_camera_gives_the_upright_samples(make_dataset, paths, pitch, shake):
    upright = SampleIndex.build(l_dataset(make_dataset, paths), "train", QUIET)
    tilted_ds = l_dataset(make_dataset, paths, transform=lambda p: _tilt(p, pitch, shake_deg=shake))
    tilted = SampleIndex.build(tilted_ds, "train", QUIET)
    assert len(upright) == len(tilted) > 30
    for i in range(len(upright)):
        a, b = upright.draw(i, np.random.default_rng(i)), tilted.draw(i, np.random.default_rng(i))
        np.testing.assert_allclose(b.coords, a.coords, atol=1e-6)
        np.testing.assert_allclose(b.waypoints, a.waypoints, atol=1e-6)
    # the cameras' mean up alone is biased by the constant pitch: turns come out distorted
    cam = SampleIndex.build(tilted_ds, "train", SampleConfig(noise_std=0.0, stride=1, up="camera"))
    err = max(
        np.abs(
            cam.draw(i, np.random.default_rng(i)).waypoints - upright.draw(i, np.random.default_rng(i)).waypoints
        ).max()
        for i in range(len(cam))
    )
    assert err > 0.05


def test_straight_walk_with_pitched_camera(make_dataset, paths):
    t = np.arange(0, 40.01, 0.2)
    xz = np.stack([0.3 * t, 1.2 * t], 1)
    poses = paths.upright_poses(xz, np.full(len(t), math.atan2(0.3, 1.2)))
    ds = Dataset(make_dataset({"a": Trajectory(t, _tilt(poses, -25.0))}))
    s = SampleIndex.build(ds, "train", QUIET).draw(0, np.random.default_rng(0))
    np.testing.assert_allclose(s.waypoints, [[0, k] for k in range(1, 6)], atol=1e-6)  # TUM files keep 9 digits
    np.testing.assert_allclose(s.coords[:5], [[0, k] for k in range(-4, 1)], atol=1e-6)


def test_samples_never_cross_segments_or_grid_holes(make_dataset, paths):
    t, xz, h = paths.l_path(total_s=80)
    poses = paths.upright_poses(xz, h)
    keep = ~((t > 50.1) & (t < 50.9))  # rows missing between grid times change nothing
    keep &= ~((t > 55.7) & (t < 56.3))  # no row within 0.25 s of 56 s → a hole in the grid
    t, poses = t[keep], poses[keep]
    seg_stop = int(np.searchsorted(t, 30.0))
    poses[seg_stop:] = make_pose(rotvec_to_rot(np.array([0, 1.0, 0])), np.array([5.0, 0, 0])) @ poses[seg_stop:]
    segs = [{"start": 0, "stop": seg_stop, "end_reason": "cut"}, {"start": seg_stop, "stop": len(t)}]
    ds = Dataset(make_dataset({"c": Trajectory(t, poses)}, segments={"c": segs}))
    index = SampleIndex.build(ds, "train", QUIET)
    # grid time 30 s takes the row at 29.8 s (within 0.25 s); no row near 56 s splits segment 1
    assert [(tr.segment, tr.t[0], tr.t[-1]) for tr in index.tracks] == [(0, 0, 29.8), (1, 30, 55), (1, 57, 80)]
    for i in range(len(index)):
        s = index.draw(i, np.random.default_rng(i))
        rows = np.concatenate([s.obs_rows, s.future_rows])
        assert (rows < seg_stop).all() or (rows >= seg_stop).all()
        assert np.all(np.diff(np.concatenate([s.obs_times, s.future_times])) == pytest.approx(1.0))
        assert s.step_length == pytest.approx((29 + 0.8) / 30 if rows[0] < seg_stop else 1.0)


def test_eval_set_is_deterministic_and_round_trips(make_dataset, paths, tmp_path):
    ds = l_dataset(make_dataset, paths, splits={"walk": "val"})
    a = build_eval_set(ds, "val", seed=7, config=SampleConfig(stride=2))
    b = build_eval_set(ds, "val", seed=7, config=SampleConfig(stride=2))
    c = build_eval_set(ds, "val", seed=8, config=SampleConfig(stride=2))
    for name in ("coords", "waypoints", "arrival", "obs_rows", "future_rows", "obs_times", "t", "step_length"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert not np.array_equal(a.coords, c.coords)
    assert a.flags is None and a.info["seed"] == 7 and a.info["sample_config"]["stride"] == 2
    a.save(tmp_path / "val.npz")
    d = EvalSet.load(tmp_path / "val.npz")
    np.testing.assert_array_equal(d.coords, a.coords)
    assert d.clip_ids.tolist() == ["walk"] * len(a)


def test_a_stored_eval_set_serves_configs_that_differ_only_in_training_draws(make_dataset, paths):
    ds = l_dataset(make_dataset, paths, splits={"walk": "val"})
    path, built = write_eval_set(ds, "val", seed=3, config=SampleConfig(stride=2))
    assert built
    kept = EvalSet.load(path).coords
    # augmentation and stop labels never enter an evaluation set's arrays: the stored set is kept as it is
    same = SampleConfig(stride=2, heading_aug_prob=0.9, target_noise_std=2.0)
    np.testing.assert_array_equal(build_eval_set(ds, "val", seed=3, config=same).coords, kept)
    assert write_eval_set(ds, "val", seed=3, config=same) == (path, False)
    assert write_eval_set(ds, "val", seed=3, config=SampleConfig(stride=2, stop_labels=True)) == (path, False)
    # input noise does: refused, and the file is left untouched
    with pytest.raises(DatasetError, match="another sample config"):
        write_eval_set(ds, "val", seed=3, config=SampleConfig(stride=2, noise_std=0.3))
    np.testing.assert_array_equal(EvalSet.load(path).coords, kept)


def test_gps_history_matches_the_pose_history(make_dataset, paths):
    t, xz, h = paths.l_path(total_s=40)
    poses = paths.upright_poses(xz, h)
    # the pose world frame is yawed and shifted against east/north; GPS fixes at 1 Hz from 1 s
    yaw = 0.7
    ref = GeoReference(40.73, -73.99)
    ft = np.arange(1.0, 40.01, 1.0)
    fx = np.interp(ft, t, xz[:, 0])
    fz = np.interp(ft, t, xz[:, 1])
    en = np.stack([math.cos(yaw) * fx - math.sin(yaw) * fz + 12, math.sin(yaw) * fx + math.cos(yaw) * fz - 4], 1)
    ll = ref.to_latlon(en)
    csv = format_gps(np.column_stack([ft, ll[:, 0], ll[:, 1], np.full(len(ft), 3.0)]))
    ds = Dataset(
        make_dataset({"e": Trajectory(t, poses)}, kind="expert", gps={"e": csv}, geo_reference=[40.73, -73.99])
    )
    base = SampleIndex.build(ds, None, QUIET)
    for heading in ("poses", "fixes"):
        gps = SampleIndex.build(
            ds, None, SampleConfig(noise_std=0, stride=1, history_source="gps", gps_heading=heading)
        )
        # the GPS history starts at the first fix (1 s): the first window is one step later
        assert len(gps) == len(base) - 1
        for i in range(len(gps)):
            a, b = base.draw(i + 1, np.random.default_rng(i)), gps.draw(i, np.random.default_rng(i))
            np.testing.assert_allclose(b.waypoints, a.waypoints, atol=1e-9)
            if heading == "poses" or not (9 <= b.t <= 15):  # the fixes' heading lags at the corner
                np.testing.assert_allclose(b.coords, a.coords, atol=1e-3)  # GPS files keep 0.1 mm


def _z_up_poses(en: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """Camera-to-world poses at east / north points `en` (world z up, 0.5 m eye height) facing `heading`
    (radians from north towards east), as the simulator writes them."""
    r = np.zeros((len(en), 3, 3))
    for i, h in enumerate(heading):
        right = [math.cos(h), -math.sin(h), 0.0]
        fwd = [math.sin(h), math.cos(h), 0.0]
        r[i] = np.stack([right, [0.0, 0.0, -1.0], fwd], axis=1)
    return make_pose(r, np.column_stack([en, np.full(len(en), 0.5)]))


def test_route_targets_lie_on_the_route_where_the_walk_leaves_it(make_dataset):
    """A route due north (waypoints every 10 m); the walk sidesteps 1 m east between 20 and 30 m, as around a
    construction zone. A route target is the route point level with the walked position k steps ahead."""
    ref = GeoReference(40.73, -73.99)
    t = np.arange(0.0, 60.01, 0.2)
    north = t.copy()
    east = np.interp(north, [0, 18, 20, 30, 32, 100], [0, 0, 1, 1, 0, 0])
    poses = _z_up_poses(np.column_stack([east, north]) + [100.0, 50.0], np.zeros(len(t)))
    route = ref.to_latlon(np.column_stack([np.full(7, 100.0), 50.0 + np.arange(0, 61, 10.0)])).tolist()
    ds = Dataset(
        make_dataset(
            {"e": Trajectory(t, poses)},
            kind="expert",
            geo_reference=[40.73, -73.99],
            meta_extra={"e": {"route": route}},
        )
    )
    cfg = SampleConfig(noise_std=0.0, stride=1, route_target_prob=1.0)
    tr = SampleIndex.build(ds, None, cfg).tracks[0]
    m = tr.step_length  # metres per step: a little over 1 (the sidestep)
    # at t = 10 s (on the route, facing north) the target 15 steps ahead: walked (1, 15), on the route (0, 15)
    on_route = draw_sample(tr, 10, FixedRng(u=0.5, k=15), cfg, augment=True)
    walked = draw_sample(tr, 10, FixedRng(u=0.5, k=15), cfg, augment=False)
    np.testing.assert_allclose(walked.coords[5] * m, [1.0, 15.0], atol=1e-5)
    np.testing.assert_allclose(on_route.coords[5] * m, [0.0, 15.0], atol=1e-5)
    np.testing.assert_allclose(on_route.waypoints, walked.waypoints)  # the waypoints stay the walked ones
    # inside the sidestep (t = 25 s, 1 m east of the route) the target 5 steps on lies 1 m to the left
    left = draw_sample(tr, 25, FixedRng(u=0.1, k=5), cfg, augment=True)
    np.testing.assert_allclose(left.coords[5] * m, [-1.0, 5.0], atol=1e-5)
    # off by default and in evaluation draws; target noise adds σ·n in step units
    noisy = SampleConfig(noise_std=0.0, stride=1, target_noise_std=0.5)
    s = draw_sample(tr, 10, FixedRng(u=0.5, k=15, noise=np.array([2.0, -1.0])), noisy, augment=True)
    np.testing.assert_allclose(s.coords[5], np.array([1.0, 15.0]) / m + [1.0, -0.5], atol=1e-5)
    # a clip without a route, or poses that are not level east / north metres, is refused by name
    bare = Dataset(make_dataset({"b": Trajectory(t, poses)}, kind="expert", geo_reference=[40.73, -73.99]))
    with pytest.raises(DatasetError, match=r"b\.json.*route"):
        SampleIndex.build(bare, None, cfg)
    y_down = Dataset(
        make_dataset(
            {"y": Trajectory(t, _tilt(poses, 0.0))},
            kind="expert",
            geo_reference=[40.73, -73.99],
            meta_extra={"y": {"route": route}},
        )
    )
    with pytest.raises(DatasetError, match=r"y\.json.*east / north"):
        SampleIndex.build(y_down, None, cfg)


def test_stop_labels_ask_the_light_why_the_walker_stands(make_dataset):
    """At 1 Hz: 10 s walking north at 1 m/s, 10 s standing, 10 s walking. A red signal faces the walker ahead
    (12 m, box centred) from 8 s to 16 s, then green. Must stand: standing at one of the next two steps while the
    red shows — steps 9 (the last second of walking up) to 16; not before (8), nor standing once it is green
    (17–19). Lights to the side, far away or seen from behind never count."""
    import json

    t = np.arange(0.0, 30.01, 1.0)
    north = np.interp(t, [0, 10, 20, 30], [0, 10, 10, 20])
    poses = _z_up_poses(np.column_stack([np.zeros(len(t)), north]), np.zeros(len(t)))

    def light(state, x, dist=12.0, facing=True):
        return {"box": [x - 1, 10, x + 1, 14], "state": state, "dist": dist, "kind": "pedestrian", "facing": facing}

    rows = []
    for ti in t:
        lights = [light("red", 5.0), light("red", 32.0, dist=30.0), light("red", 32.0, facing=False)]  # never count
        lights.append(light("red" if 8 <= ti <= 16 else "green", 32.0))
        rows.append(json.dumps({"t": float(ti), "persons": [], "lights": lights, "crossing": False}))
    root = make_dataset({"w": Trajectory(t, poses)}, kind="expert", annotations={"w": "\n".join(rows) + "\n"})
    cfg = SampleConfig(noise_std=0.0, stride=1, stop_labels=True, label_rate_hz=1.0)
    tr = SampleIndex.build(Dataset(root), None, cfg).tracks[0]
    assert np.flatnonzero(tr.stop).tolist() == list(range(9, 17))
    assert draw_sample(tr, 12, FixedRng(u=0.5, k=15), cfg).stop == 1.0
    assert draw_sample(tr, 8, FixedRng(u=0.5, k=15), cfg).stop == 0.0
    assert SampleIndex.build(Dataset(root), None, SampleConfig(stride=1)).tracks[0].stop is None
    bare = make_dataset({"b": Trajectory(t, poses)}, kind="expert")
    with pytest.raises(DatasetError, match=r"b\.jsonl.*annotations"):
        SampleIndex.build(Dataset(bare), None, cfg)
