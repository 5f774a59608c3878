"""Stage 1: synthetic "web" videos of walkers and cars, and expert robot runs with scenario flags.

The recordings are independent, so they run side by side in `plan.workers` processes: the expert jobs (each
one dataset with one writer, one process) and the web videos, one per process.

- The web videos (`<out>/walks/`) are ordinary H.264 files with an intrinsics sidecar; their ground truth
  (`gt/`, `annotations/`) sits beside them and is read only to score the labels, never to train.
- The expert runs (`<out>/expert/` for fine-tuning, `<out>/expert-test/` held out, and with the stop head
  `<out>/expert-stop/` for fine-tuning too; datasets of kind `expert`) carry ground-truth poses at the label rate,
  GPS fixes and per-row annotations; the test runs get their evaluation samples drawn once and their
  critical-scenario flags from the simulator's annotations.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from citywalker.demo.parallel import map_items
from citywalker.demo.runner import Context, argv

EXPERT_ROUTE_M = 75.0  # routes are 50–100 m


def walk_fields(ctx: Context) -> dict[str, Any]:
    """The web-video recording's settings, named as `WalkJob` fields and `sim record-walks` options alike."""
    v = ctx.plan.video
    return {
        "out": ctx.layout.walks,
        "hours": v.hours,
        "seed": v.seed,
        "width": v.width,
        "height": v.height,
        "fps": v.fps,
        "clip_minutes": v.clip_minutes,
        "driving_fraction": v.driving_fraction,
    }


def walk_job(ctx: Context):
    from citywalker.sim.recorder import WalkJob

    return WalkJob(**walk_fields(ctx))


EXPERT_RECORDINGS = ("tune", "test", "stop")
"""The expert recordings: fine-tuning runs (train, val), held-out test runs, the stop head's own runs."""


def expert_recordings(ctx: Context) -> tuple[str, ...]:
    return EXPERT_RECORDINGS if ctx.plan.stop_runs else EXPERT_RECORDINGS[:2]


def expert_root(ctx: Context, which: str) -> Path:
    """The dataset folder of one of `EXPERT_RECORDINGS`."""
    lay = ctx.layout
    return {"tune": lay.expert, "test": lay.expert_test, "stop": lay.expert_stop}[which]


def expert_roots(ctx: Context) -> list[Path]:
    """The folders of the expert recordings this plan makes, in `EXPERT_RECORDINGS` order."""
    return [expert_root(ctx, which) for which in expert_recordings(ctx)]


def expert_splits(ctx: Context, which: str) -> tuple[int, str]:
    """(clips, `--splits`) of one expert recording."""
    e = ctx.plan.expert
    if which == "test":
        return e.test_clips, f"test={e.test_clips}"
    if which == "stop":
        return e.stop_clips, f"train={e.stop_clips}"
    counts = (("train", e.train_clips), ("val", e.val_clips))
    return e.train_clips + e.val_clips, ",".join(f"{n}={c}" for n, c in counts if c)


def expert_job(ctx: Context, which: str = "tune"):
    """The `ExpertJob` of one of `EXPERT_RECORDINGS`: the test runs cycle through every route kind once, unpushed;
    the stop runs' crossings reach their lights anywhere in the cycle."""
    from citywalker.sim.planner import ROUTE_KINDS
    from citywalker.sim.recorder import ExpertJob

    e = ctx.plan.expert
    clips, splits = expert_splits(ctx, which)
    scenarios = {"tune": tuple(e.train_scenarios), "test": ROUTE_KINDS, "stop": tuple(e.stop_scenarios)}[which]
    return ExpertJob(
        out=expert_root(ctx, which),
        clips=clips,
        seed={"tune": e.seed, "test": e.test_seed, "stop": e.stop_seed}[which],
        splits=splits,
        scenarios=scenarios,
        push_every_s=0.0 if which == "test" else e.push_every_s,
        push_m=e.push_m,
        clearance_m=e.clearance_m,
        crossing_arrival="any" if which == "stop" else "red",
        width=e.width,
        height=e.height,
        fps=e.fps,
        pose_hz=e.pose_hz,
    )


def eval_sample_config(ctx: Context):
    """The stored evaluation sets' sample settings: the reference's, with one window per label step."""
    from citywalker.dataset.samples import SampleConfig

    return SampleConfig(stride=ctx.plan.train.stride)


def train_sample_config(ctx: Context, expert: bool = False):
    """Training draws: the evaluation settings plus the heading augmentation and, when fine-tuning on the expert
    runs (which carry their routes and annotations), its own largest rotation and reach, target noise, the route
    targets and the stop labels (none ever applied to stored sets)."""
    import dataclasses

    t = ctx.plan.train
    return dataclasses.replace(
        eval_sample_config(ctx),
        heading_aug_prob=t.heading_aug_prob,
        heading_aug_deg=t.finetune_heading_aug_deg if expert else t.heading_aug_deg,
        heading_aug_max_steps=t.finetune_heading_aug_max_steps if expert else None,
        target_noise_std=t.finetune_target_noise_std if expert else 0.0,
        route_target_prob=t.route_target_prob if expert else 0.0,
        stop_labels=t.stop_head and expert,
    )


def _record_item(item: tuple[str, Any]) -> dict[str, Any]:
    """One unit of recording work: ("expert", ExpertJob) or ("walk", (WalkJob, video spec))."""
    kind, payload = item
    if kind == "expert":
        from citywalker.sim.recorder import record_expert

        return record_expert(payload, progress=False)
    from citywalker.sim.recorder import record_walk_video

    job, spec = payload
    return record_walk_video(job, spec, progress=False)


def record(ctx: Context) -> dict[str, Any]:
    """Record what is missing (the expert jobs first: they are the longest items), then label the test runs."""
    from citywalker.sim.recorder import _walk_done

    walks = walk_job(ctx)
    specs = walks.videos()
    todo = [s for s in specs if not _walk_done(walks.out, s["stem"], walks.hide_intrinsics)]
    experts = [expert_job(ctx, which) for which in expert_recordings(ctx)]
    items: list[tuple[str, Any]] = [("expert", e) for e in experts] + [("walk", (walks, s)) for s in todo]
    # the bar counts frames: a video's are known, an expert run's estimated from the routes' mean length (~75 m)
    work = [e.clips * EXPERT_ROUTE_M / e.speed_mps * e.fps for e in experts]
    work += [s["duration_s"] * walks.fps for s in todo]
    results = map_items(_record_item, items, ctx.plan.workers, "record", "frame", ctx.progress, work)
    expert = _test_set(ctx, sum(r["failed"] for r in results[: len(experts)]))
    kinds = [s["kind"] for s in specs]
    minutes = sum(s["duration_s"] for s in specs) / 60
    return {
        "videos": len(specs),
        "walking": kinds.count("walk"),
        "driving": kinds.count("drive"),
        "minutes": round(minutes, 2),
        **expert,
        "line": f"{len(specs)} web videos ({kinds.count('walk')} walking, {kinds.count('drive')} driving, "
        f"{minutes:.1f} min) → {walks.out}; {expert['line']}",
    }


def _test_set(ctx: Context, failed: int) -> dict[str, Any]:
    """Draw the test runs' evaluation samples once and flag their scenarios from the annotations."""
    from citywalker.dataset.format import Dataset
    from citywalker.dataset.samples import write_eval_set
    from citywalker.evaluation.metrics import shares
    from citywalker.evaluation.scenarios import label_dataset

    tune, test = Dataset(ctx.layout.expert), Dataset(ctx.layout.expert_test)
    counts = {s: len(tune.records(split=s)) for s in ("train", "val")} | {"test": len(test.records(split="test"))}
    if ctx.plan.stop_runs:
        counts["stop"] = len(Dataset(ctx.layout.expert_stop).records(split="train"))
    if not counts["train"] or not counts["test"]:
        raise RuntimeError(f"the expert runs left {counts} ok clips; need train and test clips")
    write_eval_set(test, "test", seed=0, config=eval_sample_config(ctx))
    es = label_dataset(test.root, "test", detector="annotations", progress=False)
    sh = {k: round(v, 1) for k, v in shares(es.flags).items()}
    kinds = ", ".join(f"{k} {v:.0f} %" for k, v in sh.items())
    return {
        "expert_failed": failed,
        "ok_clips": counts,
        "test_samples": len(es),
        "test_shares_pct": sh,
        "line": f"{sum(counts.values())} expert runs {counts} ({failed} did not reach the goal) → "
        f"{', '.join(map(str, expert_roots(ctx)))}; test set {len(es)} samples ({kinds})",
    }


def record_commands(ctx: Context) -> list[list[str]]:
    e = ctx.plan.expert
    walks = argv("citywalker sim record-walks", **walk_fields(ctx))
    experts = []
    for which in expert_recordings(ctx):
        job = expert_job(ctx, which)
        experts.append(
            argv(
                "citywalker sim record-expert",
                out=job.out,
                clips=job.clips,
                seed=job.seed,
                splits=job.splits,
                width=e.width,
                height=e.height,
                fps=e.fps,
                pose_hz=e.pose_hz,
                scenarios=job.scenarios,
                push_every=job.push_every_s or None,
                push_m=job.push_m,
                clearance=job.clearance_m,
                crossing_arrival=None if job.crossing_arrival == "red" else job.crossing_arrival,
            )
        )
    test_root = ctx.layout.expert_test
    return [
        walks,
        *experts,
        argv("citywalker eval-sets", test_root, splits="test", seed=0, set=f"stride={ctx.plan.train.stride}"),
        argv("citywalker scenarios", test_root, split="test", detector="annotations"),
    ]
