"""`citywalker label` (videos / image folders → VO trajectories) and `citywalker vo-eval` (ATE / RPE)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import yaml

from citywalker.cli.common import add_command, add_config_options
from citywalker.config import ConfigError


def register(sub) -> None:
    p = add_command(
        sub,
        "label",
        help="label videos and image folders with visual-odometry trajectories",
        example="citywalker label walks/*.mp4 kitti/07 --out data/walks --workers 4",
        description=(
            "Cut each input into clips (default 120 s), sample frames at the pose rate (default 5 Hz), run "
            "monocular VO and write poses/, meta/ and clips.jsonl (docs/dataset-format.md). Resumable: a re-run "
            "skips finished clips. Exit code 1 when any clip failed (the reasons are in clips.jsonl)."
        ),
    )
    p.add_argument("inputs", nargs="+", metavar="INPUT", help="video files or image folders (with times.txt)")
    p.add_argument("--out", required=True, help="dataset folder (created or extended)")
    add_config_options(p, "YAML file of LabelConfig fields")
    p.add_argument("--vo", help="VO backend: opencv (default), pycolmap, dpvo, import")
    p.add_argument("--vo-param", action="append", default=[], metavar="KEY=VALUE", help="backend parameter")
    p.add_argument("--pose-rate", type=float, help="poses per second of video (default 5)")
    p.add_argument("--clip-seconds", type=float, help="clip length in seconds (default 120)")
    p.add_argument(
        "--intrinsics",
        type=float,
        nargs="+",
        metavar="V",
        help="FX FY CX CY in pixels of the source frames, optionally followed by the radial distortion K1 [K2 [K3]]",
    )
    p.add_argument(
        "--calibrate",
        choices=["auto", "always", "never"],
        help="estimate the camera from the images: auto (default) what no flag or file states, always, never",
    )
    p.add_argument("--kind", choices=["web", "expert", "sim"], help="recorded per clip (default web)")
    p.add_argument("--workers", type=int, help="worker processes (default: one per CPU core)")
    p.add_argument("--engine", choices=["local", "ray"], help="local process pool (default) or Ray")
    p.add_argument("--address", help="Ray cluster address (with --engine ray)")
    p.add_argument("--retry-failed", action="store_true", help="redo clips that failed before")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run_label)

    e = add_command(
        sub,
        "vo-eval",
        help="ATE (Sim(3)-aligned) and RPE of an estimated trajectory against ground truth",
        example="citywalker vo-eval data/walks/poses/07_000.tum kitti/07/poses.txt --json ate.json",
        description=(
            "EST and GT are TUM (t tx ty tz qx qy qz qw) or KITTI (12 numbers a row) files; a KITTI file takes its "
            "times from --*-times or a times.txt beside it (else the row number). Rows are matched by time."
        ),
    )
    e.add_argument("est")
    e.add_argument("gt")
    e.add_argument("--est-times", help="times.txt for a KITTI estimate")
    e.add_argument("--gt-times", help="times.txt for KITTI ground truth")
    e.add_argument("--max-diff", type=float, default=0.01, help="seconds between matched rows (default 0.01)")
    e.add_argument("--json", help="write the numbers as JSON here ('-' prints only JSON)")
    e.set_defaults(func=run_vo_eval)


def _parse_params(items: list[str]) -> dict:
    out = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--vo-param {item!r}: expected KEY=VALUE")
        k, v = item.split("=", 1)
        out[k.strip()] = yaml.safe_load(v)
    return out


def run_label(args) -> int:
    from citywalker.config import build, load_config, to_dict
    from citywalker.labeling import LabelConfig, run_label_job

    cfg = load_config(LabelConfig, args.config, args.overrides)
    flags = {
        "vo": args.vo,
        "pose_rate_hz": args.pose_rate,
        "clip_seconds": args.clip_seconds,
        "intrinsics": list(args.intrinsics) if args.intrinsics else None,
        "calibrate": args.calibrate,
        "kind": args.kind,
        "workers": args.workers,
        "engine": args.engine,
        "ray_address": args.address,
    }
    fields = to_dict(cfg) | {k: v for k, v in flags.items() if v is not None}
    fields["vo_params"] = {**cfg.vo_params, **_parse_params(args.vo_param)}
    fields["retry_failed"] = cfg.retry_failed or args.retry_failed
    summary = run_label_job(args.inputs, args.out, build(LabelConfig, **fields), progress=not args.no_progress)
    for clip_id, why in summary.failures:
        print(f"failed {clip_id}: {why}", file=sys.stderr)
    print(summary.line())
    return 1 if summary.any_failed else 0


def run_vo_eval(args) -> int:
    from citywalker.odometry import evaluate
    from citywalker.trajectory import TrajectoryFormatError, read_trajectory

    def load(path: str, times: str | None):
        p = Path(path)
        side = p.with_name("times.txt")
        return read_trajectory(p, times or (side if side.exists() else None))

    try:
        est, gt = load(args.est, args.est_times), load(args.gt, args.gt_times)
        err = evaluate(est, gt, args.max_diff)
    except (TrajectoryFormatError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    d = err.to_dict()
    if args.json == "-":
        print(json.dumps(d, indent=2))
        return 0
    print(f"matched rows      {err.pairs} (of {len(est)} estimated, {len(gt)} ground truth)")
    print(f"path length       {err.path_length:.3f} m   Sim(3) scale {err.scale:.6g}")
    print(f"ATE rmse          {err.ate_rmse:.4f} m  ({err.ate_percent:.3f} % of the path)  max {err.ate_max:.4f} m")
    print(f"RPE translation   {err.rpe_trans_percent:.3f} %  (mean {err.rpe_trans_mean:.4f} m/frame)")
    print(f"RPE rotation      {err.rpe_rot_mean_deg:.4f} °/frame  (max {err.rpe_rot_max_deg:.4f} °)")
    if args.json:
        from citywalker.atomic import atomic_write_json

        atomic_write_json(args.json, d)
        print(f"wrote {args.json}")
    return 0
