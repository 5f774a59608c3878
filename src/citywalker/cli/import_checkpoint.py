"""`citywalker import-checkpoint OFFICIAL.ckpt --out OURS.ckpt`: convert a reference CityWalker checkpoint."""

from __future__ import annotations

import argparse

from citywalker.cli.common import Stopwatch, add_command


def register(sub) -> None:
    p = add_command(
        sub,
        "import-checkpoint",
        help="convert a released CityWalker, GNM, ViNT or NoMaD checkpoint into a citywalker policy checkpoint",
        example="citywalker import-checkpoint CityWalker_2000hr.ckpt --out citywalker_2000h.ckpt\n"
        "  citywalker import-checkpoint vint.pth --out vint.ckpt --label-rate 4",
        description="Reads the file without running any pickled code. A reference CityWalker Lightning checkpoint: "
        "its DINOv2 (torch.hub names) is mapped onto transformers' Dinov2Model and its network onto ours, every "
        "tensor accounted for, encoder weights included. A GNM / ViNT release ({'model': the pickled nn.Module, "
        "...}, gnm_large.pth, vint.pth) or a NoMaD state dict (nomad.pth): every class in the pickle is read as "
        "inert data, the reference's tensor names load strictly into the same architecture, and the label rate "
        "is the reference's 4 Hz unless --label-rate says otherwise. `citywalker.load_policy` reads the output.",
    )
    _reads_and_writes(p, run)
    p.add_argument("--label-rate", type=float, default=None, help="Hz of a GNM / ViNT / NoMaD's data (default 4)")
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
    from citywalker.models.baselines.released import import_released
    from citywalker.models.baselines.safe_pickle import NotATorchFileError, load_inert
    from citywalker.models.import_official import import_official

    clock = Stopwatch()
    try:  # runs nothing: refuses hostile pickles before either importer reads them
        raw = load_inert(args.checkpoint)
    except NotATorchFileError:
        raw = None  # not a torch.save zip archive: the CityWalker importer's own reader says what it is
    if raw is not None and not (isinstance(raw, dict) and isinstance(raw.get("state_dict"), dict)):
        rel = import_released(args.checkpoint, args.out, label_rate_hz=args.label_rate or 4.0)
        print(f"{rel.family}: {rel.tensors} tensors ({rel.layout}) → {rel.options}")
        for note in rel.notes:
            print(f"  note: {note}")
        print(f"imported {args.checkpoint} → {args.out} in {clock}")
        return 0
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
