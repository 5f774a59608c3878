"""Preparing a dataset for training and evaluation: `features`, `eval-sets` and `import-teleop`.

- `citywalker features DATASET --encoder NAME`: the feature cache (every pose row of every ok clip, once);
- `citywalker eval-sets DATASET`: draw the val/test samples once with a seed and store them (`eval/<split>.npz`);
- `citywalker import-teleop TELEOP_DIR --out DATASET`: the reference project's teleop benchmark as a dataset.
"""

from __future__ import annotations

import sys

from citywalker.cli.common import Stopwatch, add_command, add_config_options, add_threads_option, set_threads


def register(sub) -> None:
    p = add_command(
        sub,
        "features",
        help="encode every frame of a dataset once with a frozen encoder (feature cache for training)",
        example="citywalker features data/walks --encoder efficientnet-lite0 --batch-size 16\n"
        "  citywalker features data/walks --encoder pixels --set width=85 --set height=64  # GNM / ViNT images",
    )
    p.add_argument("dataset", help="dataset folder")
    p.add_argument("--encoder", default="efficientnet-lite0", help="registered encoder name (default: %(default)s)")
    p.add_argument("--weights", default=None, help="weights for encoders that take them (DINOv2: hub id or folder)")
    p.add_argument("--crop", type=int, nargs=2, metavar=("H", "W"), help="centre crop in source pixels")
    p.add_argument("--resize", type=int, nargs=2, metavar=("H", "W"), help="resize after the crop")
    p.add_argument(
        "--set",
        dest="options",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="another option of the encoder's config, e.g. --set width=85 --set height=64 for `pixels` (repeatable)",
    )
    p.add_argument("--batch-size", type=int, default=16, help="frames per encoder call (default: %(default)s)")
    p.add_argument("--engine", choices=["local", "ray"], default="local", help="one process, or one Ray task per clip")
    p.add_argument("--address", default=None, help="Ray cluster address (engine ray; default: start a local one)")
    add_threads_option(p)
    p.set_defaults(func=run_features)

    p = add_command(
        sub,
        "eval-sets",
        help="draw the evaluation samples of a dataset once with a seed and store them (eval/<split>.npz)",
        example="citywalker eval-sets data/expert --splits val test --seed 0 --set stride=1",
    )
    p.add_argument("dataset", help="dataset folder")
    p.add_argument("--splits", nargs="+", default=["val", "test"], help="splits to draw (default: val test)")
    p.add_argument("--seed", type=int, default=0, help="random seed of targets and noise (default: %(default)s)")
    add_config_options(p, "YAML SampleConfig (default: the reference's settings)")
    p.add_argument("--overwrite", action="store_true", help="redraw existing sets (drops their scenario flags)")
    p.set_defaults(func=run_eval_sets)

    p = add_command(
        sub,
        "import-teleop",
        help="convert the reference project's teleop benchmark (pose_label/ + obs/) into a dataset",
        example="citywalker import-teleop ~/CityWalker/teleop --out data/teleop",
    )
    p.add_argument("teleop", help="folder holding pose_label/pose_traj_XX.txt and obs/traj_XX/")
    p.add_argument("--out", required=True, help="dataset folder to write")
    p.add_argument("--copy", action="store_true", help="copy the images instead of linking them")
    p.set_defaults(func=run_import_teleop)


def _encoder_kwargs(args) -> dict:
    kw: dict = {}
    if args.weights is not None:
        kw["weights"] = args.weights
    if args.crop is not None:
        kw["crop"] = tuple(args.crop)
    if args.resize is not None:
        kw["resize"] = tuple(args.resize)
    for item in args.options:
        key, sep, value = item.partition("=")
        if not sep or not key:
            from citywalker.config import ConfigError

            raise ConfigError(f"--set wants KEY=VALUE, got {item!r}")
        kw[key] = value
    if args.options:  # command-line strings read as the YAML values they spell, checked by the encoder's config
        from citywalker.models.encoders import ENCODERS

        kw = ENCODERS.options_of(args.encoder, ENCODERS.make_config(args.encoder, kw, parse_strings=True))
    return kw


def run_features(args) -> int:
    from citywalker.dataset.format import Dataset
    from citywalker.features import cache_features

    set_threads(args)
    ds = Dataset(args.dataset)
    summary = cache_features(ds, args.encoder, _encoder_kwargs(args), args.batch_size, args.engine, args.address)
    for cid, err in summary.failed.items():
        print(f"features: {cid} failed: {err}", file=sys.stderr)
    print(summary.line())
    return 1 if summary.failed else 0


def run_eval_sets(args) -> int:
    from citywalker.config import load_config
    from citywalker.dataset.evalset import EvalSet
    from citywalker.dataset.format import Dataset
    from citywalker.dataset.samples import SampleConfig, write_eval_set

    watch = Stopwatch()
    ds = Dataset(args.dataset)
    config = load_config(SampleConfig, args.config, args.overrides)
    made = []
    for split in args.splits:
        if not ds.records(status="ok", split=split):
            print(f"eval-sets: no ok clips in split {split!r}, skipped", file=sys.stderr)
            continue
        path, built = write_eval_set(ds, split, args.seed, config, overwrite=args.overwrite)
        es = EvalSet.load(path)
        flags = "with scenario flags" if es.flags is not None else "no scenario flags yet"
        made.append(f"{split}: {len(es)} samples{'' if built else ' (kept)'}, {flags}")
    print(f"eval-sets: {'; '.join(made) or 'nothing to draw'} → {ds.root / 'eval'} (seed {args.seed}, {watch})")
    return 0 if made else 1


def run_import_teleop(args) -> int:
    from citywalker.dataset.teleop import import_teleop

    watch = Stopwatch()
    summary = import_teleop(args.teleop, args.out, copy=args.copy)
    print(f"import-teleop: {summary} → {args.out} ({watch})")
    return 0
