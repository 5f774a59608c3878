"""Stages 1 and 3: synthetic "web" videos of walkers and cars, and expert robot runs with scenario flags.

The web videos (`<out>/walks/`) are ordinary H.264 files with an intrinsics sidecar; their ground truth
(`gt/`, `annotations/`) sits beside them and is read only to score the labels, never to train. The expert runs
(`<out>/expert/`, a dataset of kind `expert`) carry ground-truth poses at the label rate, GPS fixes and per-row
annotations; the held-out test split gets its evaluation samples drawn once and its critical-scenario flags from
the simulator's annotations.
"""

from __future__ import annotations

from typing import Any

from citywalker.demo.parallel import map_items
from citywalker.demo.runner import Context, argv


def walk_job(ctx: Context):
    from citywalker.sim.recorder import WalkJob

    v = ctx.plan.video
    return WalkJob(
        out=ctx.layout.walks,
        hours=v.hours,
        seed=v.seed,
        width=v.width,
        height=v.height,
        fps=v.fps,
        clip_minutes=v.clip_minutes,
        driving_fraction=v.driving_fraction,
    )


def _record_one(item: tuple[Any, dict[str, Any]]) -> dict[str, Any]:
    from citywalker.sim.recorder import record_walk_video

    job, spec = item
    return record_walk_video(job, spec, progress=False)


def record_walks(ctx: Context) -> dict[str, Any]:
    """Record every planned video not yet whole (one process per video, `plan.workers` at a time)."""
    from citywalker.sim.recorder import _walk_done

    job = walk_job(ctx)
    specs = job.videos()
    todo = [s for s in specs if not _walk_done(job.out, s["stem"])]
    map_items(_record_one, [(job, s) for s in todo], ctx.plan.workers, "record walks", "video", ctx.progress)
    kinds = [s["kind"] for s in specs]
    minutes = sum(s["duration_s"] for s in specs) / 60
    return {
        "videos": len(specs),
        "recorded": len(todo),
        "walking": kinds.count("walk"),
        "driving": kinds.count("drive"),
        "minutes": round(minutes, 2),
        "line": f"{len(specs)} videos ({kinds.count('walk')} walking, {kinds.count('drive')} driving), "
        f"{minutes:.1f} min → {job.out}",
    }


def record_walks_commands(ctx: Context) -> list[list[str]]:
    v = ctx.plan.video
    cmd = argv(
        "citywalker sim record-walks",
        out=ctx.layout.walks,
        hours=v.hours,
        seed=v.seed,
        width=v.width,
        height=v.height,
        fps=v.fps,
        clip_minutes=v.clip_minutes,
        driving_fraction=v.driving_fraction,
    )
    return [cmd]


def expert_splits(ctx: Context) -> str:
    e = ctx.plan.expert
    counts = (("train", e.train_clips), ("val", e.val_clips), ("test", e.test_clips))
    return ",".join(f"{n}={c}" for n, c in counts if c)


def expert_job(ctx: Context):
    from citywalker.sim.recorder import ExpertJob

    e = ctx.plan.expert
    return ExpertJob(
        out=ctx.layout.expert,
        clips=e.clips,
        seed=e.seed,
        splits=expert_splits(ctx),
        width=e.width,
        height=e.height,
        fps=e.fps,
        pose_hz=e.pose_hz,
    )


def record_expert(ctx: Context) -> dict[str, Any]:
    """Expert runs, then the test split's evaluation samples (drawn once) and their scenario flags."""
    from citywalker.dataset.format import Dataset
    from citywalker.dataset.samples import write_eval_set
    from citywalker.evaluation.metrics import shares
    from citywalker.evaluation.scenarios import label_dataset
    from citywalker.sim.recorder import record_expert as record

    rec = record(expert_job(ctx), progress=ctx.progress)
    ds = Dataset(ctx.layout.expert)
    counts = {s: len(ds.records(split=s)) for s in ("train", "val", "test")}
    if not counts["train"] or not counts["test"]:
        raise RuntimeError(f"{ds.root}: expert runs left {counts} ok clips; need train and test clips")
    write_eval_set(ds, "test", seed=0, config=sample_config(ctx))
    es = label_dataset(ds.root, "test", detector="annotations", progress=False)
    sh = {k: round(v, 1) for k, v in shares(es.flags).items()}
    return {
        **{k: rec[k] for k in ("recorded", "failed", "skipped")},
        "ok_clips": counts,
        "test_samples": len(es),
        "test_shares_pct": sh,
        "line": f"{sum(counts.values())} ok clips {counts}, {rec['failed']} failed; test set {len(es)} samples "
        f"({', '.join(f'{k} {v:.0f} %' for k, v in sh.items())})",
    }


def sample_config(ctx: Context):
    """The sample settings of training and of the stored evaluation sets (one window per label step)."""
    from citywalker.dataset.samples import SampleConfig

    return SampleConfig(stride=ctx.plan.train.stride)


def record_expert_commands(ctx: Context) -> list[list[str]]:
    e, out = ctx.plan.expert, ctx.layout.expert
    return [
        argv(
            "citywalker sim record-expert",
            out=out,
            clips=e.clips,
            seed=e.seed,
            splits=expert_splits(ctx),
            width=e.width,
            height=e.height,
            fps=e.fps,
            pose_hz=e.pose_hz,
        ),
        argv("citywalker eval-sets", out, splits="test", seed=0, set=f"stride={ctx.plan.train.stride}"),
        argv("citywalker scenarios", out, split="test", detector="annotations"),
    ]
