"""The demo's stages, in order (see `citywalker.demo`)."""

from __future__ import annotations

from pathlib import Path

from citywalker.demo import baselines, closed_loop, features, label, offline, record, report, train
from citywalker.demo.plan import DemoPlan, Layout, load_or_save_plan
from citywalker.demo.runner import Context, Stage, run_stages

STAGES = [
    Stage(
        "record",
        "record web videos and expert runs (test set with scenario flags)",
        record.record,
        record.record_commands,
        lambda ctx: [ctx.layout.walks, *record.expert_roots(ctx)],
    ),
    Stage(
        "label",
        "label the videos with VO and score the labels",
        label.label_videos,
        label.label_commands,
        lambda ctx: [ctx.layout.web, ctx.layout.web_labels, ctx.layout.root / "label-quality.json"],
    ),
    Stage(
        "features",
        "cache the frozen encoder's features",
        features.cache_all,
        features.cache_commands,
        lambda ctx: [root / "features" for root in features.roots(ctx)],
    ),
    Stage(
        "pretrain",
        "pre-train on the pseudo-labelled videos (zero-shot)",
        train.pretrain,
        train.pretrain_commands,
        lambda ctx: [ctx.layout.run(train.ZERO_SHOT)],
    ),
    Stage(
        "finetune",
        "fine-tune on the expert runs",
        train.finetune,
        train.finetune_commands,
        lambda ctx: [ctx.layout.run(train.FINE_TUNED)],
    ),
    Stage(
        "baselines",
        "train GNM, ViNT and NoMaD on the same data (zero-shot, fine-tuned)",
        baselines.train_baselines,
        baselines.train_commands,
        lambda ctx: [
            ctx.layout.run(baselines.run_name(f, p))
            for f in ctx.plan.baselines.families
            for p in (train.ZERO_SHOT, train.FINE_TUNED)
        ],
    ),
    Stage(
        "evaluate",
        "offline benchmark (Table 1, Table 4)",
        offline.evaluate_offline,
        offline.offline_commands,
        lambda ctx: [ctx.layout.offline],
    ),
    Stage(
        "closed-loop",
        "closed-loop trials in an unseen city",
        closed_loop.run_trials,
        closed_loop.closed_loop_commands,
        lambda ctx: [ctx.layout.closed_loop],
    ),
    Stage(
        "baselines-closed-loop",
        "GNM, ViNT and NoMaD in closed loop on topological maps",
        baselines.run_closed_loop_trials,
        baselines.closed_loop_commands,
        lambda ctx: [ctx.layout.closed_loop_baselines],
    ),
    Stage("report", "write the report", report.write_report, report.report_commands),
]
STAGE_NAMES = [s.name for s in STAGES]


def run_demo(
    plan: DemoPlan,
    out: str | Path = "demo-output",
    only: list[str] | None = None,
    redo: list[str] | None = None,
    progress: bool = True,
) -> Path:
    """Run (or resume) the demo into `out`; returns the report's path."""
    layout = Layout(Path(out))
    plan = load_or_save_plan(layout, plan)
    if plan.threads:
        import torch

        torch.set_num_threads(plan.threads)
    ctx = Context(plan, layout, progress, STAGES)
    run_stages(ctx, STAGES, only, redo)
    return layout.report
