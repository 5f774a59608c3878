"""`citywalker experiment scale|mix|size|ablation`: the paper's experiments, each one resumable command."""

from __future__ import annotations

from pathlib import Path

from citywalker.cli.common import Stopwatch, add_command


def _size(text: str) -> tuple[int, int]:
    width, _, depth = text.partition("x")
    return int(width), int(depth)


def register(sub) -> None:
    from citywalker.experiments.plan import ABLATIONS, KINDS, MIXES

    p = add_command(
        sub,
        "experiment",
        help="the paper's experiments: data scale, driving vs walking vs mixed, model size, ablations (with plots)",
        example="citywalker experiment scale --hours 0.25 0.5 1 2 --seeds 0 1 --out experiments/scale",
        description="Records (or reuses) synthetic web videos, labels and encodes them once, pre-trains one "
        "zero-shot model per point (same epochs at every point), scores each on held-out expert runs and in closed "
        "loop, and writes OUT/points.json, OUT/<kind>.md and, for scale, OUT/scale.png. Points run as independent "
        "jobs (--workers processes, or Ray tasks with --engine ray); a re-run resumes.",
    )
    p.add_argument("kind", choices=KINDS, help="what varies between the points")
    p.add_argument("--hours", type=float, nargs="+", default=None, help="hours of video (other kinds: the amount)")
    p.add_argument("--mix", choices=MIXES, default=None, help="videos of scale / size / ablation points")
    p.add_argument("--seeds", type=int, nargs="+", default=None, help="trainer seeds of every point")
    p.add_argument("--sizes", type=_size, nargs="+", default=None, metavar="WxD", help="size points, e.g. 64x2 256x4")
    p.add_argument("--ablations", nargs="+", choices=sorted(ABLATIONS), default=None, help="ablation rows")
    p.add_argument("--finetune", action="store_true", help="also fine-tune every point on the expert runs")
    p.add_argument("--no-closed-loop", action="store_true", help="offline scores only")
    p.add_argument("--scale", choices=("tiny", "small", "medium", "large"), default="small", help="data and sizes")
    p.add_argument("--epochs", type=int, default=None, help="pre-training epochs of every point")
    p.add_argument("--workers", type=int, default=None, help="processes (data stages and points at a time)")
    p.add_argument("--engine", choices=("local", "ray"), default="local", help="processes here, or Ray tasks")
    p.add_argument("--data", default="", help="train on another experiment's data folder (OUT/data) instead")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE", help="any plan field")
    p.add_argument("--out", type=Path, required=True, help="output folder (re-runs resume)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars (for logs)")
    p.set_defaults(func=run)


def plan_from_args(args):
    """The `ExperimentPlan` the options describe (the scale's demo plan as the base, then the flags)."""
    from citywalker.config import apply_overrides, from_dict, to_dict
    from citywalker.demo.plan import preset
    from citywalker.experiments.plan import ExperimentPlan

    raw = to_dict(ExperimentPlan(kind=args.kind, base=preset(args.scale)))
    flags = {"hours": args.hours, "mix": args.mix, "seeds": args.seeds, "sizes": args.sizes}
    raw.update({k: list(v) if isinstance(v, tuple | list) else v for k, v in flags.items() if v is not None})
    if args.ablations is not None:
        raw["ablations"] = args.ablations
    raw.update(finetune=args.finetune, closed_loop=not args.no_closed_loop, engine=args.engine, data_dir=args.data)
    if args.epochs is not None:
        raw["base"]["train"]["pretrain_epochs"] = args.epochs
    if args.workers is not None:
        raw["base"]["workers"] = args.workers
    raw["base"]["engine"] = args.engine
    return from_dict(ExperimentPlan, apply_overrides(raw, args.overrides), source="experiment options")


def run(args) -> int:
    from citywalker.experiments import run_experiment

    watch = Stopwatch()
    paths = run_experiment(plan_from_args(args), args.out, progress=not args.no_progress)
    print(f"experiment: report {paths['md']} ({watch})")
    return 0
