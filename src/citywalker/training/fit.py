"""Run a training or fine-tuning job with Lightning: `train(cfg)` (what `citywalker train` calls).

Output folder: `config.yaml` (the resolved typed config), `run.json` (git revision, start time, what it started
from), checkpoints `epoch=NN.ckpt` + `last.ckpt` (each a Lightning checkpoint that `citywalker.load_policy`
reads), and `logs/` (TensorBoard by default). `resume=` continues a run from one of its checkpoints — with the
same config, the result equals an uninterrupted run's.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import logging
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import lightning as L
import torch

from citywalker.atomic import atomic_write_json
from citywalker.config import ConfigError, git_revision, save_config, to_dict
from citywalker.models.checkpoint import CheckpointError, read_checkpoint, with_image
from citywalker.provenance import Identity, claim, file_digest
from citywalker.spec import PolicySpec
from citywalker.training.config import TrainConfig
from citywalker.training.data import build_datamodule, data_for_encoder
from citywalker.training.module import CityWalkerLightning
from citywalker.training.sampling import SeededData


@dataclass
class TrainResult:
    output_dir: Path
    last_checkpoint: Path
    epochs: int
    steps: int


# Lightning warnings that say nothing about a citywalker run: the run folder is checked by `train` itself (a fresh
# one holds our config and logs before the first checkpoint), metrics are logged per epoch whatever the logging
# interval, a resume into a new folder is how `--resume` works, and the pytree deprecation is Lightning's own.
HARMLESS_WARNINGS = (
    r"Checkpoint directory .* exists and is not empty",
    r"The number of training batches .* is smaller than the logging interval",
    r"The dirpath has changed from",
    r"`isinstance\(treespec, LeafSpec\)` is deprecated",
    r"The '\w+_dataloader' does not have many workers",
    r"Total length of `\w+` across ranks is zero",  # a run without a validation split
)


@contextlib.contextmanager
def quiet_lightning():
    """Lightning without its start-up chatter (device lines, tips: INFO logs) and the warnings listed above."""
    loggers = [logging.getLogger(n) for n in ("lightning.pytorch", "lightning.fabric", "pytorch_lightning")]
    levels = [lg.level for lg in loggers]
    with warnings.catch_warnings():
        for pattern in HARMLESS_WARNINGS:
            warnings.filterwarnings("ignore", message=pattern)
        for lg in loggers:
            lg.setLevel(logging.WARNING)
        try:
            yield
        finally:
            for lg, level in zip(loggers, levels, strict=True):
                lg.setLevel(level)


def resolve_precision(precision: str, accelerator: str) -> str:
    """`auto` → bf16-mixed on a CUDA GPU that supports it, else 32-bit."""
    if precision != "auto":
        return precision
    on_gpu = accelerator in ("gpu", "auto") and torch.cuda.is_available()
    return "bf16-mixed" if on_gpu and torch.cuda.is_bf16_supported() else "32"


def _logger(cfg: TrainConfig, out: Path):
    kind = cfg.trainer.logger
    if kind == "none":
        return False
    if kind == "wandb":
        try:
            import wandb  # noqa: F401
        except ImportError as e:
            raise ImportError("trainer.logger 'wandb' needs the wandb extra: pip install 'citywalker[wandb]'") from e
        from lightning.pytorch.loggers import WandbLogger

        return WandbLogger(project=cfg.trainer.wandb_project, save_dir=str(out / "logs"), name=out.name)
    from lightning.pytorch.loggers import TensorBoardLogger

    return TensorBoardLogger(save_dir=str(out / "logs"), name="", version="")


class _WriteRunFiles(L.Callback):
    """Writes config.yaml and run.json next to the checkpoints (rank 0 only)."""

    def __init__(self, cfg: TrainConfig, out: Path, started_from: str | None, resumed_from: str | None):
        self.cfg, self.out, self.started_from, self.resumed_from = cfg, out, started_from, resumed_from

    def on_fit_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if not trainer.is_global_zero:
            return
        save_config(self.cfg, self.out / "config.yaml")
        atomic_write_json(
            self.out / "run.json",
            {
                "git_revision": git_revision(),
                "started": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
                "init_from": self.started_from,
                "resumed_from": self.resumed_from,
                "world_size": trainer.world_size,
                "precision": str(trainer.precision),
            },
        )


def build_module(cfg: TrainConfig, spec: PolicySpec, encoder=None, with_encoder: bool = False) -> CityWalkerLightning:
    """The LightningModule for `cfg` and the run's `spec` (the encoder is built to learn its key and feature size;
    its preprocessing goes into the spec)."""
    enc = encoder if encoder is not None else cfg.encoder.build()
    return CityWalkerLightning(
        cfg.model,
        cfg.encoder,
        encoder_dim=enc.dim,
        encoder_key=enc.key,
        spec=with_image(spec, enc),
        loss=cfg.loss,
        optim=cfg.optim,
        seed=cfg.trainer.seed,
        training_config=to_dict(cfg),
        encoder=enc if with_encoder else None,
    )


def load_initial_weights(module: CityWalkerLightning, path: str | Path) -> None:
    """Start from a policy checkpoint's network weights (fine-tuning); its model, encoder, label rate, context and
    horizon must match the run's. The run may add a stop head the checkpoint lacks: it starts from its own
    initialisation, every other tensor from the checkpoint."""
    ckpt = read_checkpoint(path)
    old, new = ckpt.config.spec, module.spec
    for name in ("label_rate_hz", "context", "horizon"):
        if getattr(old, name) != getattr(new, name):
            raise ConfigError(
                f"{path}: trained with {name} = {getattr(old, name)}, but the fine-tuning data give "
                f"{getattr(new, name)} (set data.samples.{name} to match)"
            )
    mine = module.model.cfg
    added = mine.stop_head and not ckpt.config.model.stop_head
    head = {"stop_head": mine.stop_head, "stop_input": mine.stop_input} if added else {}
    if dataclasses.replace(ckpt.config.model, **head) != mine or (ckpt.config.model.stop_head and not mine.stop_head):
        raise CheckpointError(f"{path}: its model {ckpt.config.model} differs from the configured {module.model.cfg}")
    if ckpt.config.encoder_key != module.encoder_key:
        raise CheckpointError(
            f"{path}: trained on features of {ckpt.config.encoder_key}, but this run reads {module.encoder_key}"
        )
    missing, unexpected = module.model.load_state_dict(ckpt.model_state, strict=not added)
    if added and (unexpected or any(not k.startswith("stop_predictor.") for k in missing)):
        raise CheckpointError(f"{path}: its weights do not fit the model (missing {missing}, unexpected {unexpected})")


def train(
    cfg: TrainConfig,
    *,
    datamodule: L.LightningDataModule | None = None,
    init_from: str | Path | None = None,
    resume: str | Path | None = None,
    encoder=None,
    progress: bool = True,
) -> TrainResult:
    """Train (or fine-tune with `init_from`, or continue with `resume`) and return where the results are.

    The run folder records what produced it (`identity.json`: the config without its bookkeeping fields, the
    starting checkpoint's digest); a run or resume with other settings into the same folder is refused."""
    out = Path(cfg.output_dir)
    if not is_launched_rank():
        claim(out / "identity.json", run_identity(cfg, init_from), "use another output_dir for other settings")
    L.seed_everything(cfg.trainer.seed, workers=True, verbose=False)
    if cfg.family != "citywalker":
        module, dm = _goal_image_run(cfg, datamodule, init_from)
        n = sum(p.numel() for p in module.model.parameters())
        return _fit(
            cfg, module, dm, out, init_from, resume, progress, f"{cfg.family} network ({n / 1e6:.2f} M parameters)"
        )
    if encoder is None and init_from is not None:  # fine-tuning: the checkpoint's encoder, with its weights
        from citywalker.models.policy import load_policy

        encoder = load_policy(init_from).encoder
    encoder = encoder if encoder is not None else cfg.encoder.build()
    if cfg.synthetic is None:  # record the cache actually read: data.features = the encoder's key
        cfg = dataclasses.replace(cfg, data=data_for_encoder(cfg.data, cfg.encoder.name, encoder.key))
    frames = cfg.synthetic is None and cfg.data.inputs == "frames"  # the reference's way: encoder in the loop
    stored = str(cfg.encoder.options.get("weights", "")).startswith("checkpoint:")  # saved with the network
    dm = datamodule or build_datamodule(
        cfg.data, cfg.synthetic, cfg.encoder.name, encoder.key, encoder.dim, cfg.trainer.seed
    )
    if not callable(getattr(dm, "policy_spec", None)):
        raise ConfigError(f"{type(dm).__name__}: a DataModule given to train() must say its policy_spec()")
    module = build_module(cfg, dm.policy_spec(), encoder, with_encoder=frames or stored)
    if init_from is not None:
        load_initial_weights(module, init_from)
    m = module.model.cfg
    n = sum(p.numel() for p in module.model.parameters())
    return _fit(
        cfg, module, dm, out, init_from, resume, progress, f"{m.depth} × {m.width} network ({n / 1e6:.2f} M parameters)"
    )


def _goal_image_run(cfg: TrainConfig, datamodule, init_from):
    """The LightningModule and DataModule of a GNM / ViNT / NoMaD run (`citywalker.training.goal_image`)."""
    from citywalker.models.families import goal_image_family
    from citywalker.training.goal_image import GoalImageDataModule, GoalImageLightning

    family = goal_image_family(cfg.family, cfg.network)
    dm = datamodule or GoalImageDataModule(cfg.data, family, cfg.goal_samples)
    module = GoalImageLightning(family, dm.policy_spec(), cfg.optim, cfg.trainer.seed, to_dict(cfg))
    if init_from is not None:
        ckpt = read_checkpoint(init_from)
        if ckpt.config.family != cfg.family or ckpt.config.network != to_dict(family.cfg):
            raise CheckpointError(
                f"{init_from}: a {ckpt.config.family} {ckpt.config.network}, not this run's "
                f"{cfg.family} {to_dict(family.cfg)}"
            )
        module.model.load_state_dict(ckpt.model_state, strict=True)
    return module, dm


def _fit(
    cfg: TrainConfig, module: L.LightningModule, dm, out: Path, init_from, resume, progress: bool, what: str
) -> TrainResult:
    """Run Lightning on `module` and `dm` with the run's devices, precision, checkpoints and logs."""
    dm = SeededData(dm, cfg.trainer.seed)
    world = cfg.trainer.devices * cfg.trainer.num_nodes
    strategy = "auto"
    if world > 1:
        from lightning.pytorch.strategies import DDPStrategy

        on_cpu = cfg.trainer.accelerator == "cpu" or not torch.cuda.is_available()
        strategy = DDPStrategy(process_group_backend="gloo" if on_cpu else "nccl")
    ckpt_cb = L.pytorch.callbacks.ModelCheckpoint(
        dirpath=str(out),
        filename="epoch={epoch:02d}",
        auto_insert_metric_name=False,
        save_top_k=-1,
        save_last=True,
        every_n_epochs=1,
    )
    with quiet_lightning():
        trainer = L.Trainer(
            accelerator=cfg.trainer.accelerator,
            devices=cfg.trainer.devices,
            num_nodes=cfg.trainer.num_nodes,
            strategy=strategy,
            precision=resolve_precision(cfg.trainer.precision, cfg.trainer.accelerator),
            max_epochs=cfg.trainer.max_epochs,
            logger=_logger(cfg, out),
            callbacks=[
                ckpt_cb,
                _WriteRunFiles(cfg, out, str(init_from) if init_from else None, str(resume) if resume else None),
            ],
            log_every_n_steps=cfg.trainer.log_every_n_steps,
            check_val_every_n_epoch=cfg.trainer.val_every_n_epochs,
            gradient_clip_val=cfg.trainer.gradient_clip or None,
            num_sanity_val_steps=0,
            use_distributed_sampler=False,  # SeededData shards the training order itself
            enable_progress_bar=progress,
            enable_model_summary=False,
            default_root_dir=str(out),
        )
        if progress and trainer.is_global_zero:
            print(f"training {what} for {cfg.trainer.max_epochs} epochs → {out}", flush=True)
        trainer.fit(module, datamodule=dm, ckpt_path=str(resume) if resume else None)
    return TrainResult(out, out / "last.ckpt", trainer.current_epoch, trainer.global_step)


def run_identity(cfg: TrainConfig, init_from: str | Path | None) -> Identity:
    """What makes a run's results: its config (less the output folder and how it logs) and its starting weights."""
    settings = to_dict(cfg)
    settings.pop("output_dir")
    for k in ("logger", "wandb_project", "log_every_n_steps"):
        settings["trainer"].pop(k)
    return Identity("training run", settings, {"init_from": file_digest(init_from)} if init_from else {})


def is_launched_rank() -> bool:
    """True inside a DDP worker process that Lightning started (not the one the user ran)."""
    return int(os.environ.get("LOCAL_RANK", "0")) > 0 or int(os.environ.get("NODE_RANK", "0")) > 0
