"""`citywalker eval`: score checkpoints and the reference baselines on a dataset's evaluation set, write a report."""

from __future__ import annotations

from pathlib import Path

from citywalker.cli.common import Stopwatch, add_command, add_eval_set_options


def register(sub) -> None:
    p = add_command(
        sub,
        "eval",
        help="the paper's offline benchmark: metrics per scenario, tables (JSON, CSV, Markdown) and plots",
        example="citywalker eval --checkpoint runs/ft/last.ckpt --data data/teleop --compare zero-shot=zs.ckpt "
        "--out results/ft",
    )
    p.add_argument("--checkpoint", type=Path, default=None, help="policy checkpoint to evaluate (named by --name)")
    p.add_argument("--name", default=None, help="name of --checkpoint in the tables (default: its file stem)")
    p.add_argument("--data", type=Path, required=True, help="dataset folder with eval/<split>.npz")
    add_eval_set_options(p)
    p.add_argument(
        "--compare", nargs="*", default=[], metavar="NAME=CKPT", help="more checkpoints side by side, each NAME=PATH"
    )
    p.add_argument("--out", type=Path, default=None, help="report folder (default: results/<name>-<split>)")
    p.add_argument("--min-dist", type=float, default=1.0, help="metres the last waypoint must be away for angles")
    p.add_argument("--no-baselines", action="store_true", help="leave out constant velocity and straight to target")
    p.add_argument("--no-plots", action="store_true", help="tables only")
    p.add_argument(
        "--qualitative",
        nargs="*",
        default=None,
        metavar="SCENARIO",
        help="scenarios (or All) that get a qualitative figure (default: every labelled one and All; none: no names)",
    )
    p.add_argument("--batch-size", type=int, default=64, help="samples per forward pass")
    p.set_defaults(func=run)


def _named(item: str) -> tuple[str, str]:
    name, sep, path = item.partition("=")
    return (name, path) if sep and name else (Path(item).stem, item)


def run(args) -> int:
    from citywalker.config import ConfigError
    from citywalker.dataset.evalset import SCENARIOS
    from citywalker.evaluation.report import write_report
    from citywalker.evaluation.run import evaluate
    from citywalker.models.checkpoint import CheckpointError

    watch = Stopwatch()
    methods = []
    if args.checkpoint is not None:
        methods.append((args.name or args.checkpoint.stem, str(args.checkpoint)))
    methods += [_named(c) for c in args.compare]
    for _, path in methods:
        if not Path(path).is_file():
            raise CheckpointError(f"{path}: no such checkpoint")
    bad = sorted(set(args.qualitative or []) - {*SCENARIOS, "All"})
    if bad:
        raise ConfigError(f"--qualitative: unknown scenario(s) {bad}; known: {[*SCENARIOS, 'All']}")
    run_name = methods[0][0] if methods else "baselines"
    out = args.out or Path("results") / f"{run_name}-{args.split}"
    ev = evaluate(
        args.data,
        methods,
        split=args.split,
        min_dist=args.min_dist,
        baselines=not args.no_baselines,
        batch_size=args.batch_size,
        seed=args.seed,
    )
    paths = write_report(ev, out, plots=not args.no_plots, qualitative_for=args.qualitative)
    head = ev.methods[0]
    mean, every = head.scores.get("Mean"), head.scores["All"]
    maoe = f"{every.maoe:.1f}°" if every.maoe is not None else "n/a"
    mean_txt = f", scenario-mean MAOE {mean.maoe:.1f}°" if mean is not None and mean.maoe is not None else ""
    print(
        f"eval: {len(ev.evalset)} samples, {len(ev.methods)} methods; {head.name}: MAOE {maoe}{mean_txt}; "
        f"report in {paths['md']} ({watch})"
    )
    return 0
