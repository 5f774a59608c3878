"""A robot's ROS bag → a citywalker dataset, so its own runs become fine-tuning and evaluation data.

    citywalker import-bag run.bag --camera /camera/image_raw --gps /fix --odom /odom --out DATA

Reads ROS 1 `.bag` files and ROS 2 bags (a folder with `metadata.yaml` and `.db3` or `.mcap` storage, or one of
its storage files) with `rosbags` (pure Python; ROS 2 message types from its Humble type store when the bag does
not carry their definitions). One bag = one clip:
- `images/<clip>/NNNNNN.jpg` + `times.txt`: the camera's frames (`sensor_msgs/Image` or `CompressedImage`, by the
  topic's type), taken at `rate_hz` (the frame nearest each tick), at their header stamps; times are seconds
  since the bag's first camera frame (the epoch of that frame is in the clip's meta);
- `poses/<clip>.tum`: a camera pose at each kept frame, camera-to-world in OpenCV axes. With `odom`: the
  `nav_msgs/Odometry` pose interpolated at the frame time (position linearly, orientation by slerp), world =
  the odometry frame, camera looking along the base's +x (REP-103: x forward, y left, z up). Without: east/north
  from the GPS fixes interpolated at the frame time, heading from the direction of travel (noisy: metres);
- `gps/<clip>.csv`: every valid fix (status ≥ 0) with its accuracy from the covariance (68 % radius), and the
  dataset's `geo_reference` at the first fix;
- the clip's `intrinsics` from `sensor_msgs/CameraInfo` (`camera_info`, default: the camera topic's sibling
  `camera_info` when the bag has it).
Frames before the first or after the last pose source message are dropped (no extrapolation). Re-running skips a
bag whose clip is done.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from citywalker.atomic import atomic_path, atomic_write_text
from citywalker.camera import Intrinsics
from citywalker.dataset.format import ClipRecord, DatasetError, DatasetInfo, DatasetWriter
from citywalker.dataset.gps import format_gps
from citywalker.errors import MissingDependencyError
from citywalker.geometry import GeoReference, heading_from_east_north, make_pose
from citywalker.rosmsg import decode_image, fix_accuracy
from citywalker.trajectory import Trajectory

# base (REP-103: x forward, y left, z up) ← camera (OpenCV: x right, y down, z forward): columns = camera axes
BASE_FROM_CAMERA = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
# ENU world ← camera of a robot heading north (x right = east, y down, z forward = north)
ENU_FROM_CAMERA_NORTH = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


@dataclass
class BagTopics:
    """Attributes:
    camera: the image topic (`sensor_msgs/Image` or `sensor_msgs/CompressedImage`).
    gps: the `sensor_msgs/NavSatFix` topic.
    odom: the `nav_msgs/Odometry` topic, or None (poses from GPS).
    camera_info: the `sensor_msgs/CameraInfo` topic; None = `<camera namespace>/camera_info` if present.
    """

    camera: str
    gps: str
    odom: str | None = None
    camera_info: str | None = None


def _bag_paths(bag: Path) -> list[Path]:
    """What rosbags opens: a ROS 1 file, or a ROS 2 bag folder (given as the folder or one of its storage files)."""
    if not bag.exists():
        raise DatasetError(f"{bag}: no such bag")
    if bag.is_file() and bag.suffix == ".bag":
        return [bag]
    folder = bag if bag.is_dir() else bag.parent
    if bag.suffix in ("", ".db3", ".mcap") and (folder / "metadata.yaml").is_file():
        return [folder]
    raise DatasetError(f"{bag}: not a ROS 1 .bag file nor a ROS 2 bag folder (with metadata.yaml and .db3/.mcap)")


def _stamp(msg, fallback_ns: int) -> float:
    s = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
    return s if s > 0 else fallback_ns * 1e-9


def clip_id_of(bag: Path) -> str:
    """A clip id from the bag's name (letters, digits, `_-.`)."""
    name = bag.stem if bag.is_file() else bag.name
    return re.sub(r"[^A-Za-z0-9_.-]", "_", name).lstrip("_.-") or "bag"


@dataclass
class _Messages:
    frames: list[tuple[float, object, bool]]  # (t, message, compressed)
    fixes: np.ndarray  # (N, 4) t, lat, lon, accuracy (NaN when unknown)
    odom: tuple[np.ndarray, np.ndarray, np.ndarray] | None  # t (N,), xyz (N, 3), quaternions xyzw (N, 4)
    intrinsics: Intrinsics | None


def _read(paths: list[Path], topics: BagTopics, rate_hz: float) -> _Messages:
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ModuleNotFoundError:
        raise MissingDependencyError("reading bags needs rosbags (pip install 'citywalker[robot]')") from None
    where = paths[0]
    try:
        reader = AnyReader(paths, default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except Exception as e:  # rosbags raises its own error types for damaged files
        raise DatasetError(f"{where}: cannot open the bag ({type(e).__name__}: {e})") from None
    try:
        by_topic = {c.topic: c for c in reader.connections}
        info_topic = topics.camera_info or topics.camera.rsplit("/", 1)[0] + "/camera_info"
        for name, topic in (("camera", topics.camera), ("gps", topics.gps), ("odom", topics.odom)):
            if topic and topic not in by_topic:
                raise DatasetError(f"{where}: no topic {topic!r} for --{name}; the bag has {sorted(by_topic)}")
        if topics.camera_info and info_topic not in by_topic:
            raise DatasetError(f"{where}: no topic {info_topic!r} for --camera-info")
        cam_type = by_topic[topics.camera].msgtype
        if cam_type not in ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage"):
            raise DatasetError(f"{where}: {topics.camera} carries {cam_type}, not sensor_msgs Image/CompressedImage")
        wanted = [by_topic[t] for t in (topics.camera, topics.gps, topics.odom, info_topic) if t in by_topic]
        frames, fixes, odom_t, odom_p, odom_q, intrinsics = [], [], [], [], [], None
        next_tick = -np.inf
        for conn, ts, raw in reader.messages(connections=wanted):
            if conn.topic == topics.camera:
                # decode only the frames kept at rate_hz (the frame nearest each tick, by header stamp order)
                msg = reader.deserialize(raw, conn.msgtype)
                t = _stamp(msg, ts)
                if t + 0.5 / rate_hz >= next_tick:
                    frames.append((t, msg, cam_type.endswith("CompressedImage")))
                    next_tick = t + 1.0 / rate_hz
            elif conn.topic == topics.gps:
                msg = reader.deserialize(raw, conn.msgtype)
                if msg.status.status >= 0 and np.isfinite([msg.latitude, msg.longitude]).all():
                    acc = fix_accuracy(msg.position_covariance, msg.position_covariance_type)
                    fixes.append((_stamp(msg, ts), msg.latitude, msg.longitude, np.nan if acc is None else acc))
            elif conn.topic == topics.odom:
                msg = reader.deserialize(raw, conn.msgtype)
                p, q = msg.pose.pose.position, msg.pose.pose.orientation
                odom_t.append(_stamp(msg, ts))
                odom_p.append((p.x, p.y, p.z))
                odom_q.append((q.x, q.y, q.z, q.w))
            elif intrinsics is None:
                info = reader.deserialize(raw, conn.msgtype)
                k = info.k if hasattr(info, "k") else info.K  # ROS 2 / ROS 1 field names
                intrinsics = Intrinsics(fx=float(k[0]), fy=float(k[4]), cx=float(k[2]), cy=float(k[5]))
    finally:
        reader.close()
    if len(frames) < 2:
        raise DatasetError(f"{where}: {len(frames)} frames on {topics.camera}; need at least two")
    if not fixes:
        raise DatasetError(f"{where}: no valid fix (status ≥ 0) on {topics.gps}")
    odom = None
    if topics.odom:
        if len(odom_t) < 2:
            raise DatasetError(f"{where}: {len(odom_t)} messages on {topics.odom}; need at least two")
        order = np.argsort(odom_t)
        odom = (np.asarray(odom_t)[order], np.asarray(odom_p)[order], np.asarray(odom_q)[order])
    frames.sort(key=lambda f: f[0])
    return _Messages(frames, np.asarray(sorted(fixes)), odom, intrinsics)


def _odometry_poses(times: np.ndarray, odom) -> tuple[np.ndarray, np.ndarray]:
    """(K, 4, 4) camera poses at `times` inside the odometry's span, and which times those are."""
    from scipy.spatial.transform import Rotation, Slerp

    t, xyz, quats = odom
    inside = (times >= t[0]) & (times <= t[-1])
    ts = times[inside]
    pos = np.stack([np.interp(ts, t, xyz[:, i]) for i in range(3)], axis=1)
    rot = Slerp(t, Rotation.from_quat(quats))(ts).as_matrix()
    return np.stack([make_pose(r @ BASE_FROM_CAMERA, p) for r, p in zip(rot, pos, strict=True)]), inside


def _gps_poses(times: np.ndarray, fixes: np.ndarray, geo: GeoReference) -> tuple[np.ndarray, np.ndarray]:
    """(K, 4, 4) camera poses at `times` from the fixes (ENU metres, heading along the track), and which times."""
    en = geo.to_local(fixes[:, 1], fixes[:, 2])
    inside = (times >= fixes[0, 0]) & (times <= fixes[-1, 0])
    ts = times[inside]
    xy = np.stack([np.interp(ts, fixes[:, 0], en[:, 0]), np.interp(ts, fixes[:, 0], en[:, 1])], axis=1)
    heading, poses = 0.0, []
    for i in range(len(xy)):
        ahead = xy[min(i + 1, len(xy) - 1)] - xy[max(i - 1, 0)]
        if np.hypot(*ahead) > 0.2:  # standing still keeps the last heading
            heading = heading_from_east_north(*ahead)
        c, s = np.cos(heading), np.sin(heading)
        yaw = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # north → heading, clockwise
        poses.append(make_pose(yaw @ ENU_FROM_CAMERA_NORTH, np.array([xy[i, 0], xy[i, 1], 0.0])))
    return np.asarray(poses).reshape(-1, 4, 4), inside


def import_bag(
    bag: str | Path,
    out: str | Path,
    topics: BagTopics,
    kind: Literal["expert", "web"] = "expert",
    split: Literal["train", "val", "test"] = "train",
    rate_hz: float = 5.0,
) -> str:
    """Convert one bag into a clip of the dataset at `out` (created or extended); returns a one-line summary."""
    import cv2

    bag, out = Path(bag), Path(out)
    if not rate_hz > 0:
        raise DatasetError(f"rate must be > 0 frames per second, got {rate_hz}")
    paths = _bag_paths(bag)
    cid = clip_id_of(bag)
    msgs = _read(paths, topics, rate_hz)
    t0 = msgs.frames[0][0]
    geo = GeoReference(float(msgs.fixes[0, 1]), float(msgs.fixes[0, 2]))
    info = DatasetInfo(
        kind=kind,
        pose_rate_hz=rate_hz,
        geo_reference=[geo.lat, geo.lon],
        config={"import": "ros-bag", "topics": vars(topics), "rate_hz": rate_hz},
    )
    writer = DatasetWriter(out, info)
    if writer.is_done(cid):
        return f"{cid}: already imported into {out}"
    frame_t = np.array([f[0] for f in msgs.frames]) - t0
    fixes = msgs.fixes.copy()
    fixes[:, 0] -= t0
    if msgs.odom is not None:
        odom = (msgs.odom[0] - t0, msgs.odom[1], msgs.odom[2])
        poses, inside = _odometry_poses(frame_t, odom)
        pose_source = f"odometry {topics.odom}"
    else:
        poses, inside = _gps_poses(frame_t, fixes, geo)
        pose_source = f"GPS {topics.gps} (heading along the track)"
    if inside.sum() < 2:
        raise DatasetError(f"{bag}: fewer than two frames lie within the {pose_source} messages' time span")
    kept = [f for f, k in zip(msgs.frames, inside, strict=True) if k]
    times = frame_t[inside]
    img_dir = out / "images" / cid
    img_dir.mkdir(parents=True, exist_ok=True)
    for i, (_, msg, compressed) in enumerate(kept):
        rgb = decode_image(msg, compressed)
        with atomic_path(img_dir / f"{i:06d}.jpg") as tmp:
            cv2.imwrite(str(tmp), rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 95])
    atomic_write_text(img_dir / "times.txt", "".join(f"{t:.6f}\n" for t in times))
    h, w = decode_image(kept[0][1], kept[0][2]).shape[:2]
    acc = np.where(np.isfinite(fixes[:, 3]), fixes[:, 3], 0.0)
    meta = {
        "producer": {"name": "bag-import", "bag": str(bag.resolve()), "pose": pose_source},
        "segments": [{"start": 0, "stop": len(times), "end_reason": "end"}],
        "epoch_of_t0": t0,
    }
    rec = ClipRecord(
        id=cid,
        source=f"images/{cid}",
        t_start=float(times[0]),
        t_end=float(times[-1] + 1.0 / rate_hz),
        width=w,
        height=h,
        fps=rate_hz,
        intrinsics=msgs.intrinsics,
        kind=kind,
        split=split,
        counts={"frames": len(times), "fixes": len(fixes), "odometry": 0 if msgs.odom is None else len(msgs.odom[0])},
    )
    gps_rows = np.column_stack([fixes[:, :3], acc])
    writer.write_clip(rec, Trajectory(times, poses), meta, extra_files={"gps": format_gps(gps_rows)})
    return f"{cid}: {len(times)} frames ({w}×{h}, {rate_hz:g} Hz), {len(fixes)} fixes, poses from {pose_source} → {out}"


__all__ = ["BagTopics", "clip_id_of", "import_bag"]
