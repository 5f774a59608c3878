"""`citywalker demo`: the whole pipeline at a chosen scale, resumable, ending with `<out>/report.md`."""

from __future__ import annotations

from pathlib import Path

from citywalker.cli.common import Stopwatch, add_command


def register(sub) -> None:
    from citywalker.demo.pipeline import STAGE_NAMES  # light: stages import their heavy parts when they run

    p = add_command(
        sub,
        "demo",
        help="the paper in miniature: record, label, encode, train, fine-tune, evaluate offline and in closed loop",
        example="citywalker demo --scale tiny --out demo-tiny",
        description=(
            "Records synthetic walking/driving videos, labels them with VO, records expert runs, caches features, "
            "pre-trains (zero-shot) and fine-tunes the policy, evaluates it offline and in closed loop against the "
            "floors, and writes OUT/report.md. Every stage keeps its output under OUT and prints the stand-alone "
            "command that redoes it; a re-run skips complete stages. Scales: tiny (CI, ~3 min), small (default, "
            "~55 min on 2 CPU cores), medium, large (GPU)."
        ),
    )
    p.add_argument("--scale", choices=("tiny", "small", "medium", "large"), default="small", help="size of the run")
    p.add_argument("--hours", type=float, default=None, help="hours of web video (changes the scale's default)")
    p.add_argument("--out", type=Path, default=Path("demo-output"), help="output folder (default: %(default)s)")
    p.add_argument("--workers", type=int, default=None, help="processes for the parallel stages (default: the scale's)")
    p.add_argument("--only", nargs="+", choices=STAGE_NAMES, metavar="STAGE", help="run only these stages")
    p.add_argument("--redo", nargs="+", choices=STAGE_NAMES, metavar="STAGE", help="run these stages even if complete")
    p.add_argument("--no-progress", action="store_true", help="no progress bars (for logs)")
    p.set_defaults(func=run)


def run(args) -> int:
    from citywalker.demo import make_plan, run_demo

    watch = Stopwatch()
    plan = make_plan(args.scale, args.hours, args.workers)
    report = run_demo(plan, args.out, args.only, args.redo, progress=not args.no_progress)
    print(f"\ndemo: {plan.scale} run finished in {watch}; report: {report}")
    return 0
