"""`citywalker experiment`: the paper's experiments as commands — does more web video make a better navigator?

`run_experiment(plan, out)` records, labels and encodes the data once (the demo's stages, `experiments.data`),
prepares one point per model (`experiments.plan`: amounts of video, driving / walking / mixed, model sizes,
ablations, × trainer seeds), runs the points as independent jobs (local processes or Ray tasks,
`experiments.points`), and writes `points.json`, a markdown table and the data-scaling plot (`experiments.report`).
Everything resumes: finished stages and points are skipped, interrupted trainings continue from their checkpoint.
docs/experiments.md has what the experiments showed here.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from citywalker.experiments.plan import ABLATIONS, KINDS, MIXES, ExperimentPlan, Point

__all__ = ["ABLATIONS", "KINDS", "MIXES", "ExperimentPlan", "Point", "run_experiment"]


def run_experiment(plan: ExperimentPlan, out: str | Path, progress: bool = True) -> dict[str, Path]:
    """Run (or resume) `plan` into `out`; returns the report's paths (json, md, png for `scale`)."""
    from citywalker.config import to_dict
    from citywalker.demo.runner import argv, command_text
    from citywalker.experiments import data, points, report
    from citywalker.provenance import Identity, claim

    plan.validate()
    out = Path(out)
    settings = {k: v for k, v in to_dict(plan).items() if k != "engine"}
    claim(out / "identity.json", Identity("experiment", settings), "use another --out for other settings")
    t0 = time.perf_counter()
    ctx, stage_summaries = data.prepare(plan, out, progress)
    todo = plan.points()
    print(f"\n[points] {len(todo)} models ({plan.kind}); each trains with its own config:", flush=True)
    for p in todo:
        path = points.prepare_point(ctx, p, out)
        print(f"    $ {command_text(argv('citywalker train', path))}", flush=True)
    results = points.run_points(plan, todo, out, progress)
    floors = points.floors(plan, ctx, out)
    summary = report.summarise(plan, results, floors)
    paths = report.write(plan, out, results, summary, costs(ctx.plan.video.hours, stage_summaries, results))
    print(f"experiment {plan.kind}: {len(results)} points in {(time.perf_counter() - t0) / 60:.1f} min → {paths['md']}")
    return paths


def costs(hours: float, stages: list[dict[str, Any]], results: list[dict[str, Any]]) -> dict[str, Any]:
    """Wall and CPU seconds per hour of web video: of each data stage (over the `hours` recorded — the expert runs
    included), and of each point stage (over the hours the point trained on)."""
    out = {
        s["stage"]: {"seconds_per_hour": s["seconds"] / hours, "cpu_seconds_per_hour": s["cpu_seconds"] / hours}
        for s in stages
        if "seconds" in s
    }
    for name in ("pretrain", "finetune", "evaluate", "closed_loop"):
        rows = [(r["times"][name], r["point"]["hours"]) for r in results if name in r["times"]]
        if rows:
            out[name] = {
                "seconds_per_hour": sum(t["seconds"] / h for t, h in rows) / len(rows),
                "cpu_seconds_per_hour": sum(t["cpu_seconds"] / h for t, h in rows) / len(rows),
            }
    return out
