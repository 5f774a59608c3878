"""`citywalker import-bag BAG --camera TOPIC --gps TOPIC [--odom TOPIC] --out DATASET`: a robot's ROS 1 / ROS 2
bag as a clip of a dataset (docs/dataset-format.md)."""

from __future__ import annotations

import argparse

from citywalker.cli.common import Stopwatch, add_command


def register(sub) -> None:
    p = add_command(
        sub,
        "import-bag",
        help="convert ROS 1 .bag / ROS 2 (.db3, .mcap) bags into a dataset: frames, GPS, odometry poses, camera info",
        example="citywalker import-bag runs/*.bag --camera /camera/image_raw/compressed --gps /fix --odom /odom "
        "--out data/robot",
    )
    p.add_argument("bags", nargs="+", help="ROS 1 .bag files or ROS 2 bag folders (or their .db3 / .mcap files)")
    p.add_argument("--camera", required=True, help="sensor_msgs/Image or CompressedImage topic")
    p.add_argument("--gps", required=True, help="sensor_msgs/NavSatFix topic")
    p.add_argument("--odom", default=None, help="nav_msgs/Odometry topic (poses; without it poses come from GPS)")
    p.add_argument("--camera-info", default=None, help="sensor_msgs/CameraInfo topic (default: CAMERA/../camera_info)")
    p.add_argument("--kind", choices=("expert", "web"), default="expert", help="what the clips are")
    p.add_argument("--split", choices=("train", "val", "test"), default="train", help="which set the clips join")
    p.add_argument("--rate", type=float, default=5.0, help="frames (and poses) kept per second")
    p.add_argument("--out", required=True, help="dataset folder (created or extended; done bags are skipped)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from citywalker.dataset.bag import BagTopics, import_bag

    watch = Stopwatch()
    topics = BagTopics(args.camera, args.gps, args.odom, args.camera_info)
    for bag in args.bags:
        print(import_bag(bag, args.out, topics, kind=args.kind, split=args.split, rate_hz=args.rate))
    print(f"import-bag: {len(args.bags)} bag(s) → {args.out} in {watch}")
    return 0
