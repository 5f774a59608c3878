"""`citywalker scenarios`: label a dataset's evaluation samples with the critical scenarios, once, and store them."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from citywalker.cli.common import Stopwatch, add_command, add_eval_set_options, pick


def register(sub) -> None:
    p = add_command(
        sub,
        "scenarios",
        help="label evaluation samples with Turn, Crossing, Detour, Proximity, Crowd, Other and store the flags",
        example="citywalker scenarios data/sim --split test --detector annotations",
        description="Label the samples of <dataset>/eval/<split>.npz once: Turn and Detour from the ground-truth "
        "actions, Crossing, Proximity and Crowd from a detector run on each sample's current frame (or from the "
        "simulator's annotations). The flags, the detector and its limits are stored with the evaluation set and "
        "written into every report.",
    )
    p.add_argument("dataset", type=Path, help="dataset folder")
    add_eval_set_options(p)
    p.add_argument(
        "--detector",
        default="auto",
        help="hog | opencv-dnn | maskrcnn | annotations | none (geometry only); auto: annotations when every clip "
        "has them, else hog",
    )
    p.add_argument(
        "--detector-option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="detector option, repeatable (e.g. model=ssd.pb config=ssd.pbtxt for opencv-dnn)",
    )
    p.add_argument("--turn-deg", type=float, default=20.0, help="Turn threshold (degrees)")
    p.add_argument("--detour-deg", type=float, default=45.0, help="Detour threshold (degrees)")
    p.add_argument(
        "--min-action-m", type=float, default=1.0, help="Turn and Detour need the 5th waypoint this far (metres)"
    )
    p.add_argument("--light-score", type=float, default=0.5, help="Crossing: traffic-light score above this")
    p.add_argument("--person-score", type=float, default=0.5, help="persons count above this score")
    p.add_argument("--proximity-area", type=float, default=0.25, help="Proximity: largest person box fraction")
    p.add_argument("--crowd-persons", type=int, default=5, help="Crowd: at least this many persons")
    p.set_defaults(func=run)


def _auto_detector(dataset, split: str) -> str:
    clips = dataset.records(split=split)
    if clips and all(dataset.path("annotations", c.id).exists() for c in clips):
        return "annotations"
    return "hog"


def run(args) -> int:
    import sys

    from citywalker.config import build
    from citywalker.dataset.format import Dataset
    from citywalker.evaluation.detectors import parse_option_strings
    from citywalker.evaluation.metrics import shares
    from citywalker.evaluation.run import load_or_build_eval_set
    from citywalker.evaluation.scenarios import ScenarioConfig, label_dataset

    watch = Stopwatch()
    dataset = Dataset(args.dataset)
    evalset, built = load_or_build_eval_set(dataset, args.split, args.seed)
    if built:
        print(f"scenarios: drew eval/{args.split}.npz ({len(evalset)} samples, seed {args.seed})", file=sys.stderr)
    if evalset.flags is not None:
        print(f"scenarios: replacing the stored flags (from {evalset.flag_source})", file=sys.stderr)
    name = _auto_detector(dataset, args.split) if args.detector == "auto" else args.detector
    cfg = build(ScenarioConfig, **pick(args, *(f.name for f in dataclasses.fields(ScenarioConfig))))
    out = label_dataset(
        args.dataset,
        args.split,
        None if name == "none" else name,
        parse_option_strings(args.detector_option),
        cfg,
    )
    info = out.info["scenarios"]
    sh = shares(out.flags)
    parts = ", ".join(f"{s} {sh[s]:.0f} %" if s not in info["unlabelled"] else f"{s} not labelled" for s in sh)
    print(f"scenarios: {len(out)} samples labelled by {info['source']}: {parts} ({watch})")
    return 0
