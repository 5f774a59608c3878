"""Stages 4 and 5: pre-train on the pseudo-labelled web videos (the zero-shot model), then fine-tune on the expert runs.

Both runs are written as ordinary configs under `<out>/configs/` first and read back from there, so the printed
`citywalker train` / `citywalker finetune` commands redo exactly what ran. An interrupted run continues from its
last checkpoint.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from citywalker.atomic import atomic_write_text
from citywalker.config import save_config, to_dict
from citywalker.demo.record import expert_recordings, expert_root, train_sample_config
from citywalker.demo.runner import Context, argv

ZERO_SHOT = "zero-shot"
FINE_TUNED = "fine-tuned"


def _trainer(ctx: Context, epochs: int):
    from citywalker.training.config import TrainerConfig

    gpu = ctx.plan.scale == "large"
    return TrainerConfig(
        max_epochs=epochs,
        accelerator="auto" if gpu else "cpu",
        precision="auto" if gpu else "32",
        seed=0,
        logger="tensorboard",
        log_every_n_steps=10,
    )


def pretrain_config(ctx: Context):
    from citywalker.models.checkpoint import EncoderConfig
    from citywalker.models.citywalker import ModelConfig
    from citywalker.training.config import TrainConfig
    from citywalker.training.data import DataConfig
    from citywalker.training.module import OptimConfig

    t = ctx.plan.train
    return TrainConfig(
        output_dir=str(ctx.layout.run(ZERO_SHOT)),
        model=ModelConfig(width=t.width, depth=t.depth, heads=t.heads, ff_dim=t.ff_dim),
        encoder=EncoderConfig(name=t.encoder),
        data=DataConfig(
            datasets=[str(ctx.layout.web_labels)],
            features=t.encoder,
            batch_size=t.batch_size,
            samples=train_sample_config(ctx),
        ),
        optim=OptimConfig(lr=t.pretrain_lr),
        trainer=_trainer(ctx, t.pretrain_epochs),
    )


def finetune_file(ctx: Context) -> dict[str, Any]:
    """The fine-tuning config file: data, loss, optimiser, trainer (model and encoder come from the checkpoint)."""
    from citywalker.training.data import DataConfig
    from citywalker.training.losses import LossConfig
    from citywalker.training.module import OptimConfig

    t = ctx.plan.train
    data = DataConfig(
        datasets=[str(expert_root(ctx, w)) for w in expert_recordings(ctx) if w != "test"],
        features=t.encoder,
        batch_size=t.batch_size,
        samples=train_sample_config(ctx, expert=True),
    )
    loss = LossConfig(stop=t.stop_loss if t.stop_head else 0.0, stop_pos_weight=t.stop_pos_weight)
    head = {"model": {"stop_head": True}} if t.stop_head else {}
    return {
        "output_dir": str(ctx.layout.run(FINE_TUNED)),
        **head,
        "data": to_dict(data),
        "loss": to_dict(loss),
        "optim": to_dict(OptimConfig(lr=t.finetune_lr)),
        "trainer": to_dict(_trainer(ctx, t.finetune_epochs)),
    }


def config_paths(ctx: Context) -> tuple[Path, Path]:
    return ctx.layout.configs / "pretrain.yaml", ctx.layout.configs / "finetune.yaml"


def _fit(cfg, init_from: Path | None, ctx: Context) -> dict[str, Any]:
    from citywalker.training import train

    last = Path(cfg.output_dir) / "last.ckpt"
    resume = last if last.exists() else None
    result = train(cfg, init_from=None if resume else init_from, resume=resume, progress=ctx.progress)
    for old in Path(cfg.output_dir).glob("epoch=*.ckpt"):  # one per epoch, 16 MB each: last.ckpt is what is used
        old.unlink()
    return {"checkpoint": str(result.last_checkpoint), "epochs": result.epochs, "steps": result.steps}


def pretrain(ctx: Context) -> dict[str, Any]:
    from citywalker.training.config import load_train_config

    path, _ = config_paths(ctx)
    save_config(pretrain_config(ctx), path)
    out = _fit(load_train_config(path), None, ctx)
    return {**out, "line": f"zero-shot model: {out['epochs']} epochs, {out['steps']} steps → {out['checkpoint']}"}


def finetune(ctx: Context) -> dict[str, Any]:
    from citywalker.training.config import finetune_config

    _, path = config_paths(ctx)
    start = ctx.layout.checkpoint(ZERO_SHOT)
    atomic_write_text(path, yaml.safe_dump(finetune_file(ctx), sort_keys=False))
    out = _fit(finetune_config(path, start), start, ctx)
    return {**out, "line": f"fine-tuned model: {out['epochs']} epochs, {out['steps']} steps → {out['checkpoint']}"}


def pretrain_commands(ctx: Context) -> list[list[str]]:
    return [argv("citywalker train", config_paths(ctx)[0])]


def finetune_commands(ctx: Context) -> list[list[str]]:
    return [argv("citywalker finetune", config_paths(ctx)[1], from_=ctx.layout.checkpoint(ZERO_SHOT))]
