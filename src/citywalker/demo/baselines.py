"""The field's baselines in the demo: GNM, ViNT and NoMaD trained like CityWalker, scored beside it.

Stage `baselines`: the `pixels` image cache of the three datasets at `plan.baselines.image_size`, then for each
family a pre-training on the pseudo-labelled videos (`<family>-zero-shot`) and a fine-tuning on the expert runs
(`<family>-fine-tuned`), each from a config written under `<out>/configs/` (the printed commands redo them).
Stage `baselines-closed-loop`: the fine-tuned ones driven on a topological map of each route, on the same
seeded routes and GPS levels as the policy, into `<out>/closed-loop-baselines/` (fewer episodes per scenario:
`plan.baselines.closed_loop_episodes`). The offline stage scores both phases of each family on goal images.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from citywalker.atomic import atomic_write_text
from citywalker.config import save_config, to_dict
from citywalker.demo.features import roots
from citywalker.demo.runner import Context, argv
from citywalker.demo.train import FINE_TUNED, ZERO_SHOT, _fit, _trainer

# the reference's action ranges (label steps of goal distance whose actions are trained)
ACTION_STEPS = {"gnm": (2, 10), "vint": (0, 10), "nomad": (3, 20)}
LABELS = {"gnm": "GNM", "vint": "ViNT", "nomad": "NoMaD"}


def run_name(family: str, phase: str) -> str:
    return f"{family}-{phase}"


def method_name(family: str, phase: str) -> str:
    """The baseline's name in the tables: `ViNT zero-shot`, `ViNT fine-tuned`."""
    return f"{LABELS[family]} {phase}"


def pixels_options(ctx: Context) -> dict[str, int]:
    w, h = ctx.plan.baselines.image_size
    return {"width": int(w), "height": int(h)}


def network_options(ctx: Context, family: str) -> dict[str, Any]:
    b = ctx.plan.baselines
    opts: dict[str, Any] = {"image_size": list(b.image_size)}
    if family != "gnm":
        opts["mha_num_attention_layers"] = b.attention_layers
    return opts


def _data(ctx: Context, root: Path) -> dict[str, Any]:
    from citywalker.demo.record import eval_sample_config
    from citywalker.training.data import DataConfig

    b = ctx.plan.baselines
    samples = eval_sample_config(ctx)
    samples.stride = b.stride
    return to_dict(DataConfig(datasets=[str(root)], inputs="features", batch_size=b.batch_size, samples=samples))


def _common(ctx: Context, family: str, phase: str, root: Path, epochs: int) -> dict[str, Any]:
    from citywalker.dataset.goal_samples import GoalSampleConfig
    from citywalker.training.module import OptimConfig

    return {
        "output_dir": str(ctx.layout.run(run_name(family, phase))),
        "data": _data(ctx, root),
        "goal_samples": to_dict(GoalSampleConfig(distance_steps=(0, 20), action_steps=ACTION_STEPS[family])),
        "optim": to_dict(OptimConfig(lr=ctx.plan.baselines.lr)),
        "trainer": to_dict(_trainer(ctx, epochs)),
    }


def config_paths(ctx: Context, family: str) -> tuple[Path, Path]:
    return ctx.layout.configs / f"{family}-pretrain.yaml", ctx.layout.configs / f"{family}-finetune.yaml"


def train_baselines(ctx: Context) -> dict[str, Any]:
    from citywalker.config import from_dict
    from citywalker.features import cache_features
    from citywalker.training.config import TrainConfig, finetune_config, load_train_config

    b, lay = ctx.plan.baselines, ctx.layout
    for root in roots(ctx):
        cache_features(root, "pixels", pixels_options(ctx), progress=ctx.progress)
    runs: dict[str, Any] = {}
    for fam in b.families:
        pre, fine = config_paths(ctx, fam)
        raw = {**_common(ctx, fam, ZERO_SHOT, lay.web_labels, b.pretrain_epochs), "family": fam}
        save_config(from_dict(TrainConfig, {**raw, "network": network_options(ctx, fam)}, str(pre)), pre)
        runs[run_name(fam, ZERO_SHOT)] = _fit(load_train_config(pre), None, ctx)
        start = lay.checkpoint(run_name(fam, ZERO_SHOT))
        atomic_write_text(
            fine, yaml.safe_dump(_common(ctx, fam, FINE_TUNED, lay.expert, b.finetune_epochs), sort_keys=False)
        )
        runs[run_name(fam, FINE_TUNED)] = _fit(finetune_config(fine, start), start, ctx)
    steps = ", ".join(f"{k} {v['steps']} steps" for k, v in runs.items())
    return {"runs": runs, "line": f"{len(b.families)} baselines trained ({steps or 'none'})"}


def train_commands(ctx: Context) -> list[list[str]]:
    if not ctx.plan.baselines.families:
        return []
    opts = [f"{k}={v}" for k, v in pixels_options(ctx).items()]
    cmds = [
        argv("citywalker features", root, encoder="pixels") + [a for o in opts for a in ("--set", o)]
        for root in roots(ctx)
    ]
    for fam in ctx.plan.baselines.families:
        pre, fine = config_paths(ctx, fam)
        cmds.append(argv("citywalker train", pre))
        cmds.append(argv("citywalker finetune", fine, from_=ctx.layout.checkpoint(run_name(fam, ZERO_SHOT))))
    return cmds


def offline_methods(ctx: Context) -> list[tuple[str, Path]]:
    """(name, checkpoint) of every trained baseline, fine-tuned first, for the offline benchmark."""
    return [
        (method_name(fam, phase), ctx.layout.checkpoint(run_name(fam, phase)))
        for phase in (FINE_TUNED, ZERO_SHOT)
        for fam in ctx.plan.baselines.families
    ]


def closed_loop_config(ctx: Context):
    from dataclasses import replace

    from citywalker.demo.closed_loop import closed_loop_config as policy_config

    b = ctx.plan.baselines
    cfg = policy_config(ctx)
    episodes = b.closed_loop_episodes * len(cfg.scenarios)
    if b.closed_loop_max_time_s:
        cfg = replace(cfg, robot=replace(cfg.robot, sim=replace(cfg.robot.sim, timeout_s=b.closed_loop_max_time_s)))
    return replace(cfg, planners=tuple(b.closed_loop_families), episodes=episodes, plan_hz=b.closed_loop_plan_hz)


def checkpoints(ctx: Context) -> dict[str, str]:
    return {
        fam: str(ctx.layout.checkpoint(run_name(fam, FINE_TUNED))) for fam in ctx.plan.baselines.closed_loop_families
    }


def run_closed_loop_trials(ctx: Context) -> dict[str, Any]:
    from citywalker.demo.closed_loop import run_sharded

    cfg = closed_loop_config(ctx)
    if not cfg.planners:
        return {"line": "no baseline in closed loop"}
    rows = run_sharded(ctx, cfg, ctx.layout.closed_loop_baselines, checkpoints(ctx))
    table = {f"{r['planner']}|{r['gps_noise']:g}|{r['group']}": r["success_rate"] for r in rows}
    parts = [f"{p} σ={g:g} m {100 * table.get(f'{p}|{g:g}|all', 0):.0f} %" for p in cfg.planners for g in cfg.gps_noise]
    return {"success": table, "line": "success (all routes): " + ", ".join(parts)}


def closed_loop_commands(ctx: Context) -> list[list[str]]:
    from citywalker.demo.closed_loop import closed_loop_command

    cfg = closed_loop_config(ctx)
    if not cfg.planners:
        return []
    named = [f"{k}={v}" for k, v in checkpoints(ctx).items()]
    return [closed_loop_command(cfg, ctx.layout.closed_loop_baselines, planners=cfg.planners, planner_checkpoint=named)]
