"""Stage 2: label the web videos with visual odometry only, score the labels against the simulator's ground
truth, and thin them to the label rate.

- `citywalker label` (OpenCV VO at the pose rate) writes `<out>/web/`; the ground truth recorded with the videos
  (`<out>/walks/gt/`) is never copied into it, so training sees VO labels only.
- Label quality per clip: ATE after Sim(3) alignment and RPE (`citywalker.odometry.evaluate`), per tracked segment
  (each segment has its own world frame and scale), pooled over the clip's segments; `label-quality.json`.
- `<out>/web-1hz/`: the same clips with the pose rows on the label-rate grid only (`samples.label_grid`, the rows
  samples read), so the feature cache encodes 1 frame a second instead of 5. Segments keep their boundaries.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from citywalker.atomic import atomic_write_json
from citywalker.demo.runner import Context, ShellGlob, argv


def label_config(ctx: Context):
    from citywalker.labeling import LabelConfig

    p = ctx.plan.label
    return LabelConfig(
        vo=p.backend,
        vo_params=dict(p.vo_params),
        pose_rate_hz=p.pose_rate_hz,
        label_rate_hz=p.label_rate_hz,
        workers=ctx.plan.workers,
        engine=ctx.plan.engine,
    )


def videos(ctx: Context) -> list[Path]:
    return sorted((ctx.layout.walks / "videos").glob("*.mp4"))


def label_videos(ctx: Context) -> dict[str, Any]:
    from citywalker.labeling import run_label_job

    vids = videos(ctx)
    if not vids:
        raise RuntimeError(f"{ctx.layout.walks / 'videos'}: no videos (record them first)")
    job = run_label_job(vids, ctx.layout.web, label_config(ctx), progress=ctx.progress)
    if job.ok + job.skipped - job.failed_earlier == 0:
        reasons = "; ".join(f"{c}: {why}" for c, why in job.failures[:3])
        raise RuntimeError(f"label: no clip could be tracked ({reasons})")
    quality = label_quality(ctx)
    atomic_write_json(ctx.layout.root / "label-quality.json", quality)
    thin = thin_to_label_rate(ctx.layout.web, ctx.layout.web_labels, ctx.plan.label.label_rate_hz)
    pooled = quality["pooled"]["all"]
    return {
        "clips_ok": job.ok + job.skipped - job.failed_earlier,
        "clips_failed": job.failed + job.failed_earlier,
        "realtime_factor": round(job.realtime_factor, 2),
        "label_quality": pooled,
        "label_rate_rows": thin,
        "line": f"{job.line()}; label ATE {pooled['ate_percent']:.2f} % of the path on average over clips (median "
        f"{pooled['ate_percent_median']:.2f} %, {pooled['ate_rmse_m']:.2f} m RMSE); {pooled['tracked_pct']:.0f} % of "
        "frames tracked",
    }


def label_commands(ctx: Context) -> list[list[str]]:
    p = ctx.plan.label
    vids = videos(ctx)
    stem = vids[0].stem if vids else "VIDEO"
    label = argv(
        "citywalker label",
        ShellGlob(ctx.layout.walks / "videos" / "*.mp4"),
        out=ctx.layout.web,
        vo=p.backend,
        pose_rate=p.pose_rate_hz,
        workers=ctx.plan.workers,
    )
    label += [a for k, v in p.vo_params.items() for a in ("--vo-param", f"{k}={v:g}")]
    score = argv(
        "citywalker vo-eval", ctx.layout.web / "poses" / f"{stem}_000.tum", ctx.layout.walks / "gt" / f"{stem}.tum"
    )
    return [label, score]


# ---------------------------------------------------------------------------------------------- quality


def clip_quality(est_segments: list, gt, frames_expected: int) -> dict[str, Any]:
    """ATE / RPE of one clip's segments (Trajectory each, own frame and scale) against ground truth, pooled:
    RMSE over all matched rows, path lengths summed, RPE weighted by each segment's frame count."""
    from citywalker.odometry import evaluate

    per = []
    for seg in est_segments:
        if len(seg) < 3:
            continue
        try:
            per.append(evaluate(seg, gt))
        except ValueError:  # a segment on a straight line cannot be aligned; it counts as untracked
            continue
    rows = sum(e.pairs for e in per)
    if not per:
        return {"segments": len(est_segments), "scored_rows": 0, "tracked_pct": 0.0}
    length = sum(e.path_length for e in per)
    ate = math.sqrt(sum(e.ate_rmse**2 * e.pairs for e in per) / rows)
    w = np.array([e.pairs - 1 for e in per], dtype=float)
    return {
        "segments": len(est_segments),
        "scored_rows": rows,
        "tracked_pct": 100.0 * rows / max(frames_expected, 1),
        "path_length_m": length,
        "ate_rmse_m": ate,
        "ate_percent": 100.0 * ate / length if length > 0 else float("nan"),
        "rpe_trans_percent": float(np.average([e.rpe_trans_percent for e in per], weights=w)),
        "rpe_rot_deg_per_frame": float(np.average([e.rpe_rot_mean_deg for e in per], weights=w)),
    }


def label_quality(ctx: Context) -> dict[str, Any]:
    """Per-clip quality of the VO labels against the recorded ground truth (metres), and its means over all clips
    and over the walking and the driving ones."""
    import json

    from citywalker.dataset.format import Dataset
    from citywalker.trajectory import read_tum

    ds = Dataset(ctx.layout.web)
    clips: dict[str, Any] = {}
    for rec in sorted(ds.records(status=None), key=lambda r: r.id):
        stem = Path(rec.source).stem
        kind = json.loads((ctx.layout.walks / "meta" / f"{stem}.json").read_text()).get("kind", "walk")
        entry: dict[str, Any] = {"video": stem, "kind": kind, "status": rec.status}
        expected = int(math.floor((rec.t_end - rec.t_start) * ctx.plan.label.pose_rate_hz)) + 1
        if rec.status != "ok":
            clips[rec.id] = {**entry, "error": rec.error, "tracked_pct": 0.0}
            continue
        gt = read_tum(ctx.layout.walks / "gt" / f"{stem}.tum")
        clips[rec.id] = {**entry, **clip_quality(ds.segment_trajectories(rec.id), gt, expected)}
    groups = {"all": list(clips.values())}
    for kind in ("walk", "drive"):
        groups[kind] = [c for c in clips.values() if c["kind"] == kind]
    return {"clips": clips, "pooled": {k: pooled_quality(v) for k, v in groups.items() if v}}


MEANS = ("ate_rmse_m", "ate_percent", "rpe_trans_percent", "rpe_rot_deg_per_frame")


def pooled_quality(clips: list[dict[str, Any]]) -> dict[str, Any]:
    """Means over clips (each clip's ATE is relative to its own path, so metres are not pooled across clips) and
    the median ATE %; clips that failed or could not be scored count as 0 % tracked."""
    scored = [c for c in clips if c.get("scored_rows")]
    out: dict[str, Any] = {
        "clips": len(clips),
        "scored_clips": len(scored),
        "path_length_m": float(sum(c["path_length_m"] for c in scored)),
        "tracked_pct": float(np.mean([c.get("tracked_pct", 0.0) for c in clips])) if clips else 0.0,
    }
    for k in MEANS:
        out[k] = float(np.mean([c[k] for c in scored])) if scored else float("nan")
    out["ate_percent_median"] = float(np.median([c["ate_percent"] for c in scored])) if scored else float("nan")
    return out


# ---------------------------------------------------------------------------------------------- thinning


def thin_to_label_rate(src: Path, dst: Path, rate_hz: float, tolerance: float = 0.25) -> int:
    """Copy the ok clips of dataset `src` into `dst` keeping only the pose rows on each segment's label grid.

    Returns the rows kept. Clips already in `dst` are skipped (the copy is resumable like any dataset job)."""
    import dataclasses

    from citywalker.dataset.format import Dataset, DatasetInfo, DatasetWriter
    from citywalker.dataset.samples import label_grid
    from citywalker.trajectory import Trajectory

    ds = Dataset(src)
    info = DatasetInfo(
        kind=ds.info.kind,
        pose_rate_hz=rate_hz,
        label_rate_hz=rate_hz,
        geo_reference=ds.info.geo_reference,
        config={"thinned_from": str(src), "rate_hz": rate_hz, "source_config": ds.info.config},
    )
    out = DatasetWriter(dst, info)
    kept = 0
    for rec in sorted(ds.records(status="ok"), key=lambda r: r.id):
        if out.is_done(rec.id):
            done = out.record(rec.id)
            kept += done.counts.get("label_rate_rows", 0) if done is not None else 0
            continue
        traj = ds.poses(rec.id)
        rows, segs, start = [], [], 0
        for seg in ds.segments(rec.id):
            pick = label_grid(traj.t[seg.start : seg.stop], rate_hz, tolerance)
            pick = pick[pick >= 0] + seg.start
            if len(pick) < 2:
                continue
            segs.append({"start": start, "stop": start + len(pick), "end_reason": seg.end_reason})
            rows.append(pick)
            start += len(pick)
        if not rows:
            continue
        idx = np.concatenate(rows)
        meta = {**ds.meta(rec.id), "segments": segs, "thinned": {"from": str(src), "rate_hz": rate_hz}}
        counts = {**rec.counts, "label_rate_rows": int(len(idx))}
        out.write_clip(dataclasses.replace(rec, counts=counts), Trajectory(traj.t[idx], traj.poses[idx]), meta)
        kept += len(idx)
    return kept
