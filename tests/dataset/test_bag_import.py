"""ROS bags as data: a simulator run written as a ROS 1 bag (raw frames) and a ROS 2 MCAP bag (JPEG frames) with
rosbags, imported, checked against the simulator's ground truth, and then trained on and evaluated."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from citywalker.cli import main
from citywalker.dataset.bag import BagTopics, import_bag
from citywalker.dataset.format import Dataset, DatasetError
from citywalker.sim.camera import intrinsics_of

pytestmark = pytest.mark.slow
CONFIGS = Path(__file__).resolve().parents[2] / "configs"
TOPICS = BagTopics(camera="/cam/image", gps="/gps/fix", odom="/odom")


@pytest.fixture(scope="module")
def run(require):
    """40 s of the simulated robot walking a route with the straight planner: frames, fixes, odometry, truth."""
    require.module("rosbags")
    from citywalker.deploy import Controller, RouteTracker, SimRobot, StraightPlanner, build_estimator
    from citywalker.deploy.route import Route
    from citywalker.deploy.runtime import Runtime
    from citywalker.sim import CameraConfig, CityConfig, Env, SimConfig

    cfg = SimConfig(
        seed=3,
        city=CityConfig(blocks_x=3, blocks_y=3, construction_zones=0),
        pedestrians=0,
        camera=CameraConfig(width=160, height=120, height_m=1.0),
    )
    env = Env(cfg)
    robot = SimRobot(env)
    records = []
    for seed in (0, 1):
        robot.reset(seed=seed, scenario="forward")
        route = Route.from_latlon(robot.route, robot.geo)
        rt = Runtime(
            robot,
            StraightPlanner(1.0),
            build_estimator("fused", robot.geo, start=tuple(route.local[0])),
            RouteTracker.for_route(route),
            Controller(),
        )
        steps = []
        for _ in range(200):
            o = robot.obs
            steps.append((o.t, o.frame.copy(), o.gps, tuple(o.odometry), tuple(env.episode.trajectory[-1])))
            rt.step()
            if robot.done or rt.tracker.done:
                break
        records.append(steps)
    env.close()
    return records, cfg.camera


def _write(steps, camera, path, ros2: bool):
    import cv2
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE if ros2 else Stores.ROS1_NOETIC)
    m = {
        n: ts.types[f"{n.split('/')[0]}/msg/{n.split('/')[1]}"]
        for n in (
            "sensor_msgs/Image",
            "sensor_msgs/CompressedImage",
            "sensor_msgs/NavSatFix",
            "sensor_msgs/NavSatStatus",
            "sensor_msgs/CameraInfo",
            "sensor_msgs/RegionOfInterest",
            "nav_msgs/Odometry",
            "std_msgs/Header",
            "geometry_msgs/PoseWithCovariance",
            "geometry_msgs/TwistWithCovariance",
            "geometry_msgs/Pose",
            "geometry_msgs/Twist",
            "geometry_msgs/Point",
            "geometry_msgs/Quaternion",
            "geometry_msgs/Vector3",
        )
    }
    Time = ts.types["builtin_interfaces/msg/Time"]
    epoch = 1_700_000_000.0

    def header(t):
        s = epoch + t
        kw = {"stamp": Time(sec=int(s), nanosec=int(round((s % 1) * 1e9))), "frame_id": "camera"}
        return m["std_msgs/Header"](**({"seq": 0} if not ros2 else {}), **kw)

    if ros2:
        from rosbags.rosbag2 import StoragePlugin, Writer

        writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
        image_type = "sensor_msgs/msg/CompressedImage"
    else:
        from rosbags.rosbag1 import Writer

        writer = Writer(path)
        image_type = "sensor_msgs/msg/Image"
    ser = ts.serialize_cdr if ros2 else ts.serialize_ros1
    with writer:
        conns = {
            "image": writer.add_connection(TOPICS.camera, image_type, typestore=ts),
            "fix": writer.add_connection(TOPICS.gps, "sensor_msgs/msg/NavSatFix", typestore=ts),
            "odom": writer.add_connection(TOPICS.odom, "nav_msgs/msg/Odometry", typestore=ts),
            "info": writer.add_connection("/cam/camera_info", "sensor_msgs/msg/CameraInfo", typestore=ts),
        }

        def put(kind, t, msg, typ):
            writer.write(conns[kind], int((epoch + t) * 1e9), ser(msg, typ))

        h, w = camera.height, camera.width
        fx = intrinsics_of(camera).fx
        roi = m["sensor_msgs/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        k = np.array([fx, 0, w / 2, 0, fx, h / 2, 0, 0, 1], dtype=np.float64)
        info_kw = {"D": np.zeros(5), "K": k, "R": np.eye(3).ravel(), "P": np.zeros(12)}
        if ros2:
            info_kw = {key.lower(): v for key, v in info_kw.items()}
        info = m["sensor_msgs/CameraInfo"](
            header=header(0),
            height=h,
            width=w,
            distortion_model="plumb_bob",
            binning_x=0,
            binning_y=0,
            roi=roi,
            **info_kw,
        )
        put("info", 0.0, info, "sensor_msgs/msg/CameraInfo")
        last_fix = -1.0
        Point, Quat = m["geometry_msgs/Point"], m["geometry_msgs/Quaternion"]
        Vec = m["geometry_msgs/Vector3"]
        for t, frame, fix, (x, y, heading), _ in steps:
            if ros2:
                jpg = cv2.imencode(".jpg", frame[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 98])[1].ravel()
                img = m["sensor_msgs/CompressedImage"](header=header(t), format="jpeg", data=jpg)
            else:
                img = m["sensor_msgs/Image"](
                    header=header(t),
                    height=h,
                    width=w,
                    encoding="rgb8",
                    is_bigendian=0,
                    step=3 * w,
                    data=frame.reshape(-1),
                )
            put("image", t, img, image_type)
            if fix is not None and fix.t > last_fix:
                last_fix = fix.t
                status = m["sensor_msgs/NavSatStatus"](status=0, service=1)
                sig2 = (fix.accuracy / 1.515) ** 2
                nav = m["sensor_msgs/NavSatFix"](
                    header=header(fix.t),
                    status=status,
                    latitude=fix.lat,
                    longitude=fix.lon,
                    altitude=0.0,
                    position_covariance=np.array([sig2, 0, 0, 0, sig2, 0, 0, 0, sig2]),
                    position_covariance_type=2,
                )
                put("fix", fix.t, nav, "sensor_msgs/msg/NavSatFix")
            pose = m["geometry_msgs/Pose"](
                position=Point(x=y, y=-x, z=0.0),  # ours → REP-103
                orientation=Quat(x=0.0, y=0.0, z=math.sin(-heading / 2), w=math.cos(-heading / 2)),
            )
            twist = m["geometry_msgs/Twist"](linear=Vec(x=0.0, y=0.0, z=0.0), angular=Vec(x=0.0, y=0.0, z=0.0))
            odom = m["nav_msgs/Odometry"](
                header=header(t),
                child_frame_id="base_link",
                pose=m["geometry_msgs/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
                twist=m["geometry_msgs/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)),
            )
            put("odom", t, odom, "nav_msgs/msg/Odometry")
    return path


def _check_against_truth(ds: Dataset, cid: str, steps, camera):
    traj = ds.poses(cid)
    truth_t = np.array([s[0] for s in steps]) - steps[0][0]
    truth = np.array([s[4][1:3] for s in steps])  # east, north of the robot
    pos = traj.poses[:, :3, 3]
    idx = np.searchsorted(truth_t, traj.t - 1e-6)
    assert np.allclose(truth_t[idx], traj.t, atol=1e-3)  # frames at their stamps (seconds since the first)
    # odometry is exact in this city: the imported poses are the true path up to one rigid motion
    d_imp = np.linalg.norm(pos[:, None, :2] - pos[None, :, :2], axis=-1)
    d_true = np.linalg.norm(truth[idx][:, None] - truth[idx][None], axis=-1)
    assert np.abs(d_imp - d_true).max() < 0.05 and d_true.max() > 10
    assert np.abs(pos[:, 2]).max() < 1e-9
    # the camera looks where the robot goes (OpenCV z forward along the base's x)
    step = np.diff(pos, axis=0)
    moving = np.linalg.norm(step, axis=1) > 0.1
    forward = traj.poses[:-1, :3, 2][moving]
    cos = np.sum(forward * step[moving], axis=1) / np.linalg.norm(step[moving], axis=1)
    assert np.median(cos) > 0.95
    rec = ds.record(cid)
    assert rec.intrinsics is not None and rec.intrinsics.fx == pytest.approx(intrinsics_of(camera).fx)
    assert (rec.width, rec.height) == (camera.width, camera.height)
    gps = np.loadtxt(ds.path("gps", cid), delimiter=",", skiprows=1)
    fixes = [s[2] for s in steps if s[2] is not None]
    assert gps[0, 1] == pytest.approx(fixes[0].lat, abs=1e-9) and gps[0, 3] == pytest.approx(
        fixes[0].accuracy, abs=1e-3
    )


def test_ros1_and_ros2_mcap_bags_import_train_and_evaluate(run, tmp_path):
    (walk_a, walk_b), camera = run
    bag1 = _write(walk_a, camera, tmp_path / "walk_a.bag", ros2=False)
    bag2 = _write(walk_b, camera, tmp_path / "walk_b", ros2=True)
    out = tmp_path / "robot"
    print(import_bag(bag1, out, TOPICS, split="train"))
    mcap = next(bag2.glob("*.mcap"))  # a storage file stands for its bag folder
    assert (
        main(
            [
                "import-bag",
                str(mcap),
                "--camera",
                "/cam/image",
                "--gps",
                "/gps/fix",
                "--odom",
                "/odom",
                "--split",
                "test",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    ds = Dataset(out)
    assert sorted(r.id for r in ds.records()) == ["walk_a", "walk_b"] and ds.info.kind == "expert"
    _check_against_truth(ds, "walk_a", walk_a, camera)
    _check_against_truth(ds, "walk_b", walk_b, camera)
    assert "already imported" in import_bag(bag1, out, TOPICS)  # a re-run skips done bags
    # the imported runs are data like any other: features, evaluation samples, training, evaluation
    assert main(["features", str(out), "--encoder", "tiny", "--batch-size", "16"]) == 0
    assert main(["eval-sets", str(out), "--splits", "test", "--seed", "0", "--set", "stride=1"]) == 0
    runs = tmp_path / "runs"
    sets = [
        "data.batch_size=8",
        "data.samples.stride=1",
        "encoder.name=tiny",
        "encoder.options={dim: 32}",
        "model.width=32",
        "model.depth=1",
        "model.heads=2",
        "model.ff_dim=64",
        "trainer.logger=none",
        "trainer.max_epochs=1",
        f"data.datasets=[{out}]",
    ]
    assert main(["train", str(CONFIGS / "cpu_small.yaml"), *sets, "--output-dir", str(runs), "--no-progress"]) == 0
    assert (
        main(["eval", "--checkpoint", str(runs / "last.ckpt"), "--data", str(out), "--out", str(tmp_path / "ev")]) == 0
    )
    assert (tmp_path / "ev" / "report.md").is_file()


def test_bad_bags_and_topics_say_what_is_wrong(run, tmp_path):
    (walk_a, _), camera = run
    bag = _write(walk_a[:20], camera, tmp_path / "short.bag", ros2=False)
    with pytest.raises(DatasetError, match="no topic '/nope'.*the bag has"):
        import_bag(bag, tmp_path / "o", BagTopics(camera="/nope", gps="/gps/fix"))
    (tmp_path / "short.txt").write_text("x")
    with pytest.raises(DatasetError, match="not a ROS 1 .bag"):
        import_bag(tmp_path / "short.txt", tmp_path / "o", TOPICS)
    (tmp_path / "broken.bag").write_bytes(b"#ROSBAG V2.0\nnot really")
    with pytest.raises(DatasetError, match="cannot open the bag"):
        import_bag(tmp_path / "broken.bag", tmp_path / "o", TOPICS)
