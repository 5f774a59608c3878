"""The experiment's data, made once: the demo's record, label and features stages under `<out>/data/`, and views.

A view is a dataset folder that lists some of another's clips (`clips.jsonl`) and links to its files (poses, meta,
features, annotations, …) instead of copying them, with an `eval/` of its own: a point trains on the view of its
videos, and a point that reads another context is scored on a view of the test runs whose evaluation samples were
drawn with that context. Views are cheap (a few kB) and are rebuilt only when missing.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from citywalker.atomic import atomic_write_json, atomic_write_text
from citywalker.config import ConfigError, to_dict
from citywalker.dataset.format import Dataset
from citywalker.demo.plan import Layout, load_or_save_plan
from citywalker.demo.runner import Context, run_stages
from citywalker.experiments.plan import TRUE_LABELS, ExperimentPlan, Point, videos_for

DATA_STAGES = ("record", "label", "features")
LINKED = ("poses", "meta", "gt", "gps", "annotations", "features")


def data_context(plan: ExperimentPlan, out: Path, progress: bool = True) -> Context:
    """The data stages' context: this experiment's own data (`<out>/data`, its plan saved there on the first run),
    or with `plan.data_dir` another experiment's, as they were made (their saved plan)."""
    import yaml

    from citywalker.config import from_dict
    from citywalker.demo.pipeline import STAGES
    from citywalker.demo.plan import DemoPlan

    stages = [s for s in STAGES if s.name in DATA_STAGES]
    if not plan.data_dir:
        layout = Layout(out / "data")
        return Context(load_or_save_plan(layout, plan.data_plan()), layout, progress, stages)
    layout = Layout(Path(plan.data_dir))
    if not layout.plan.exists():
        raise ConfigError(f"{layout.root}: no experiment data here (no plan.yaml)")
    saved = from_dict(DemoPlan, yaml.safe_load(layout.plan.read_text()), str(layout.plan))
    return Context(saved, layout, progress, stages)


def prepare(plan: ExperimentPlan, out: Path, progress: bool = True) -> tuple[Context, list[dict[str, Any]]]:
    """Run (or resume) the shared data stages; returns their context and summaries (seconds, CPU seconds)."""
    ctx = data_context(plan, out, progress)
    return ctx, run_stages(ctx, ctx.stages)


def video_durations(ctx: Context) -> dict[str, float]:
    """Recorded web video stem → seconds, from the recorder's plan."""
    from citywalker.demo.record import walk_job

    return {v["stem"]: float(v["duration_s"]) for v in walk_job(ctx).videos()}


def make_view(
    src: Path,
    dst: Path,
    clip_ids: list[str],
    linked: tuple[str, ...] = LINKED,
    fill: Callable[[Path], None] | None = None,
) -> Path:
    """A dataset at `dst` holding the clips `clip_ids` of `src`, the folders `linked` linked (see the module
    docstring); `fill(dst)` writes what is not linked."""
    if (dst / "clips.jsonl").exists():
        return dst
    ds = Dataset(src)
    dst.mkdir(parents=True, exist_ok=True)
    if fill is not None:
        fill(dst)
    for name in linked:
        target, link = (src / name).resolve(), dst / name
        if target.exists() and not link.exists():
            os.symlink(target, link, target_is_directory=True)
    info = json.loads((src / "dataset.json").read_text())
    info["config"] = {**info.get("config", {}), "view_of": str(src), "clips": len(clip_ids)}
    atomic_write_json(dst / "dataset.json", info)
    wanted = set(clip_ids)
    lines = [json.dumps(to_dict(r)) for r in ds.records(status=None) if r.id in wanted]
    atomic_write_text(dst / "clips.jsonl", "".join(line + "\n" for line in lines))  # written last: the view is whole
    return dst


def training_view(ctx: Context, point: Point, out: Path) -> Path:
    """The label-rate web dataset restricted to the point's videos (with their true poses for `true-labels`)."""
    stems = set(videos_for(point.hours, point.mix, video_durations(ctx)))
    src = ctx.layout.web_labels
    records = [r for r in Dataset(src).records(status="ok") if Path(r.source).stem in stems]
    clips = [r.id for r in records]
    name = f"{point.mix}-{point.hours:g}h"
    if point.ablation != TRUE_LABELS:
        return make_view(src, out / "views" / name, clips)
    truth = {r.id: ctx.layout.walks / "gt" / f"{Path(r.source).stem}.tum" for r in records}
    linked = tuple(n for n in LINKED if n != "poses")
    return make_view(src, out / "views" / f"{name}-true", clips, linked, lambda dst: true_poses(src, truth, dst))


def true_poses(src: Path, truth: dict[str, Path], dst: Path) -> None:
    """`dst/poses/<clip>.tum`: for every pose row of `src` (the frames its labels and features belong to), the
    true camera pose of that frame, so that only the labels change."""
    from citywalker.trajectory import Trajectory, nearest_rows, read_tum, write_tum

    for clip, gt_path in truth.items():
        labels, gt = read_tum(src / "poses" / f"{clip}.tum"), read_tum(gt_path)
        rows = nearest_rows(gt.t, labels.t)
        off = np.abs(gt.t[rows] - labels.t).max()
        if off > 1e-3:
            raise ConfigError(f"{gt_path}: no true pose within 1 ms of a label row of {clip} (off by {off:.3f} s)")
        write_tum(dst / "poses" / f"{clip}.tum", Trajectory(labels.t, gt.poses[rows]))


def test_view(ctx: Context, context: int | None, out: Path) -> Path:
    """The test runs, with evaluation samples drawn for `context` frames (None: the data's own test set)."""
    if context is None:
        return ctx.layout.expert_test
    from citywalker.dataset.samples import write_eval_set
    from citywalker.demo.record import eval_sample_config
    from citywalker.evaluation.scenarios import label_dataset

    src = ctx.layout.expert_test
    view = make_view(src, out / "views" / f"expert-test-context{context}", [r.id for r in Dataset(src).records()])
    from citywalker.dataset.evalset import EvalSet, eval_set_path

    path = eval_set_path(view, "test")
    if not path.exists() or EvalSet.load(path).flags is None:
        config = dataclasses.replace(eval_sample_config(ctx), context=context)
        write_eval_set(Dataset(view), "test", seed=0, config=config)
        label_dataset(view, "test", detector="annotations", progress=False)
    return view
