"""`citywalker import-checkpoint OFFICIAL.ckpt --out OURS.ckpt`: convert a reference CityWalker checkpoint."""

from __future__ import annotations

import argparse

from citywalker.cli.common import Stopwatch, add_command


def register(sub) -> None:
    p = add_command(
        sub,
        "import-checkpoint",
        help="convert a released CityWalker (reference project) checkpoint into a citywalker policy checkpoint",
        example="citywalker import-checkpoint CityWalker_2000hr.ckpt --out citywalker_2000h.ckpt",
        description="Reads the reference project's Lightning checkpoint without running any pickled code, maps its "
        "DINOv2 (torch.hub names) onto transformers' Dinov2Model and its network onto ours, accounts for every "
        "tensor, and writes a checkpoint that `citywalker.load_policy` reads (encoder weights included).",
    )
    _reads_and_writes(p, run)
    p = add_command(
        sub,
        "migrate-checkpoint",
        help="rewrite a version-1 citywalker checkpoint with the policy spec (label rate, context, targets) it lacks",
        example="citywalker migrate-checkpoint old.ckpt --out new.ckpt --label-rate 1",
    )
    _reads_and_writes(p, run_migrate)
    p.add_argument("--label-rate", type=float, default=None, help="Hz, when its training config left it to the data")


def _reads_and_writes(p: argparse.ArgumentParser, func) -> None:
    """The arguments of a command that reads one checkpoint and writes another: `CHECKPOINT --out OURS.ckpt`."""
    p.add_argument("checkpoint", help="the checkpoint to read")
    p.add_argument("--out", required=True, help="where to write the policy checkpoint")
    p.set_defaults(func=func)


def run(args: argparse.Namespace) -> int:
    from citywalker.models.import_official import import_official

    clock = Stopwatch()
    report = import_official(args.checkpoint, args.out)
    m = report.model
    print(f"network: {report.model_tensors} tensors ({m.depth} layers × {m.width} wide × {m.heads} heads)")
    print(f"encoder: {report.encoder_tensors} tensors → {report.encoder.name} {report.encoder.options}")
    for name, why in report.explained.items():
        print(f"  {name}: {why}")
    for note in report.notes:
        print(f"  note: {note}")
    print(f"imported {args.checkpoint} → {args.out} in {clock}")
    return 0


def run_migrate(args: argparse.Namespace) -> int:
    from citywalker.models.checkpoint import migrate_checkpoint

    spec = migrate_checkpoint(args.checkpoint, args.out, args.label_rate)
    print(
        f"migrated {args.checkpoint} → {args.out}: {spec.label_rate_hz:g} Hz labels, targets ≤ {spec.max_target_steps}"
    )
    return 0
