"""`citywalker sim record-walks | record-expert`: synthetic city recordings with ground truth."""

from __future__ import annotations

import argparse
from pathlib import Path

from citywalker.cli.common import Stopwatch, add_command, pick
from citywalker.config import ConfigError
from citywalker.sim.camera import CAMERA_CLASSES
from citywalker.sim.planner import CROSSING_ARRIVALS, ROUTE_KINDS


def register(sub) -> None:
    p = add_command(
        sub,
        "sim",
        help="record synthetic city videos and expert datasets (CPU renderer)",
        example="citywalker sim record-walks --out data/sim-walks --hours 0.5 --seed 0",
    )
    ss = p.add_subparsers(dest="sim_command", metavar="SUBCOMMAND")
    w = add_command(
        ss,
        "record-walks",
        help="first-person walking (and driving) videos with ground-truth poses and annotations",
        example="citywalker sim record-walks --out data/sim-walks --hours 1 --seed 0 --driving-fraction 0.2 "
        "--cameras normal wide fisheye --hide-intrinsics",
    )
    w.add_argument("--out", type=Path, required=True, help="output folder (videos/, gt/, annotations/, meta/)")
    w.add_argument("--hours", type=float, required=True, help="total video length to record")
    w.add_argument("--seed", type=int, default=0, help="seed of every city, walker and look (default 0)")
    _video_options(w, fps=30)
    w.add_argument("--clip-minutes", type=float, default=10.0, help="length of each video (default 10)")
    w.add_argument("--driving-fraction", type=float, default=0.0, help="share of videos filmed from a car (0–1)")
    w.add_argument(
        "--cameras",
        nargs="+",
        default=[],
        metavar="CLASS",
        help=f"camera classes cycled over the videos, each lens drawn from its class ({', '.join(CAMERA_CLASSES)}); "
        "default: a pinhole of the paper's field of view",
    )
    w.add_argument(
        "--hide-intrinsics",
        action="store_true",
        help="write no intrinsics sidecar (the true camera is in gt/), so that `citywalker label` must calibrate",
    )
    w.add_argument(
        "--motion-blur", type=float, default=0.0, help="exposure as a fraction of the frame interval (default 0: off)"
    )
    w.set_defaults(func=_walks)
    e = add_command(
        ss,
        "record-expert",
        help="robot-height expert runs along planned routes, written as an expert dataset",
        example="citywalker sim record-expert --out data/sim-expert --clips 24 --splits train=0.7,val=0.1,test=0.2",
    )
    e.add_argument("--out", type=Path, required=True, help="dataset folder (created or extended)")
    e.add_argument("--clips", type=int, default=12, help="number of routes to record (default 12)")
    e.add_argument("--seed", type=int, default=0)
    e.add_argument(
        "--splits", default="train=0.7,val=0.1,test=0.2", help="fractions or counts per split, e.g. train=20,test=4"
    )
    _video_options(e, fps=15, fps_help="video frame rate, a multiple of --pose-hz (default 15)")
    e.add_argument("--pose-hz", type=float, default=5.0, help="rate of poses and annotations (default 5)")
    e.add_argument("--camera-height", type=float, default=0.5, help="robot camera height in metres (default 0.5)")
    e.add_argument("--scenarios", nargs="+", default=list(ROUTE_KINDS), help="route kinds cycled over the clips")
    e.add_argument(
        "--push-every", type=float, default=0.0, help="mean seconds between pushes off the path (default 0: none)"
    )
    e.add_argument("--push-m", type=float, default=1.2, help="largest sideways push in metres (default 1.2)")
    e.add_argument(
        "--clearance", type=float, default=0.5, help="metres the expert keeps from static obstacles (default 0.5)"
    )
    e.add_argument(
        "--crossing-arrival",
        choices=CROSSING_ARRIVALS,
        default="red",
        help="crossing routes reach their light timed into red (default) or anywhere in its cycle",
    )
    e.set_defaults(func=_expert)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


_VIDEO = ("width", "height", "fps", "textures")  # the options `_video_options` adds


def _video_options(p: argparse.ArgumentParser, fps: int, fps_help: str | None = None) -> None:
    """What both recorders take about the rendered video: frame size, frame rate and textures."""
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=360)
    p.add_argument("--fps", type=int, default=fps, help=fps_help)
    p.add_argument("--textures", choices=("procedural", "miniworld"), default="procedural")


def _walks(args: argparse.Namespace) -> int:
    from citywalker.sim.recorder import WalkJob, record_walks

    if not 0.0 <= args.driving_fraction <= 1.0:
        raise ConfigError("--driving-fraction must be between 0 and 1")
    sw = Stopwatch()
    picked = pick(args, "out", "hours", "seed", *_VIDEO, "clip_minutes", "driving_fraction", "hide_intrinsics")
    job = WalkJob(**picked, cameras=tuple(args.cameras), motion_blur=args.motion_blur)
    res = record_walks(job)
    made = [r for r in res if not r.get("skipped")]
    print(f"recorded {len(made)} videos ({len(res) - len(made)} already done) in {args.out} in {sw}")
    return 0


def _expert(args: argparse.Namespace) -> int:
    from citywalker.sim.recorder import ExpertJob, record_expert

    sw = Stopwatch()
    picked = pick(
        args,
        "out",
        "clips",
        "seed",
        "splits",
        *_VIDEO,
        "pose_hz",
        "push_m",
        "crossing_arrival",
        camera_height_m="camera_height",
        clearance_m="clearance",
    )
    job = ExpertJob(**picked, scenarios=tuple(args.scenarios), push_every_s=args.push_every)
    res = record_expert(job)
    print(
        f"expert dataset {args.out}: {res['recorded']} clips recorded, {res['failed']} failed, "
        f"{res['skipped']} already done, in {sw}"
    )
    return 0 if res["failed"] == 0 else 1
