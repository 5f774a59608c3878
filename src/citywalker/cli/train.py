"""`citywalker train CONFIG` and `citywalker finetune CONFIG --from CKPT`: thin wrappers over training.train."""

from __future__ import annotations

import argparse

from citywalker.cli.common import Stopwatch, add_command


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", help="training config (YAML), e.g. configs/tiny.yaml")
    p.add_argument("overrides", nargs="*", help="config overrides key=value, e.g. trainer.max_epochs=2")
    p.add_argument("--devices", type=int, help="processes per node (>1 runs DDP); overrides trainer.devices")
    p.add_argument("--num-nodes", type=int, help="nodes for multi-node DDP; overrides trainer.num_nodes")
    p.add_argument("--output-dir", help="run folder; overrides output_dir")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (for logs)")


def _overrides(args: argparse.Namespace) -> list[str]:
    ov = list(args.overrides)
    if args.devices is not None:
        ov.append(f"trainer.devices={args.devices}")
    if args.num_nodes is not None:
        ov.append(f"trainer.num_nodes={args.num_nodes}")
    if args.output_dir:
        ov.append(f"output_dir={args.output_dir}")
    return ov


def register(sub) -> None:
    p = add_command(
        sub,
        "train",
        help="train the CityWalker policy from cached features (Lightning; one CPU by default, DDP with --devices)",
        example="citywalker train configs/tiny.yaml trainer.max_epochs=2",
    )
    _common(p)
    p.add_argument("--resume", help="continue this run from one of its checkpoints (e.g. RUN/last.ckpt)")
    p.set_defaults(func=run_train)

    p = add_command(
        sub,
        "finetune",
        help="fine-tune a trained or imported policy (model and encoder come from the checkpoint)",
        example="citywalker finetune configs/finetune.yaml 'data.datasets=[DATA]' --from RUN/last.ckpt",
    )
    _common(p)
    p.add_argument("--from", dest="init_from", required=True, help="starting policy checkpoint")
    p.set_defaults(func=run_finetune)


def _summary(kind: str, result, clock: Stopwatch) -> None:
    from citywalker.training.fit import is_launched_rank

    if not is_launched_rank():
        print(f"{kind}: {result.epochs} epochs, {result.steps} steps → {result.last_checkpoint} in {clock}")


def run_train(args: argparse.Namespace) -> int:
    from citywalker.training import load_train_config, train

    clock = Stopwatch()
    cfg = load_train_config(args.config, _overrides(args))
    result = train(cfg, resume=args.resume, progress=not args.no_progress)
    _summary("trained", result, clock)
    return 0


def run_finetune(args: argparse.Namespace) -> int:
    from citywalker.training import train
    from citywalker.training.config import finetune_config

    clock = Stopwatch()
    cfg = finetune_config(args.config, args.init_from, _overrides(args))
    result = train(cfg, init_from=args.init_from, progress=not args.no_progress)
    _summary("fine-tuned", result, clock)
    return 0
