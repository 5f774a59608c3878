"""One point of an experiment: pre-train a zero-shot model on its view of the videos (and fine-tune it when asked),
score it offline on the held-out test runs and drive it in the simulator. Each point is an independent job.

A point's folder (`<out>/points/<name>/`) holds its configs, runs, evaluation, closed-loop episodes, `identity.json`
(what it is: the point and the training settings) and, last, `result.json`; a point with a result is done, and an
interrupted one continues from its last checkpoint.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

from citywalker.atomic import atomic_write_json
from citywalker.config import save_config, to_dict
from citywalker.demo.runner import Context, cpu_seconds
from citywalker.experiments.data import data_context, training_view
from citywalker.experiments.plan import ExperimentPlan, Point, heads_for
from citywalker.provenance import Identity, claim

CELLS = ("Mean", "All", "Turn", "Crossing", "Detour", "Proximity", "Crowd", "Other")
ZERO_SHOT, FINE_TUNED = "zero-shot", "fine-tuned"


def train_config(ctx: Context, point: Point, data: Path, out: Path):
    """The demo's pre-training config with the point's data, size, seed and ablation."""
    import yaml

    from citywalker.config import apply_overrides, from_dict
    from citywalker.demo.train import pretrain_config
    from citywalker.training.config import TrainConfig

    cfg = pretrain_config(ctx)
    raw = to_dict(cfg)
    raw["output_dir"] = str(out / "runs" / ZERO_SHOT)
    raw["data"]["datasets"] = [str(data)]
    raw["model"].update(width=point.width, depth=point.depth, heads=heads_for(point.width), ff_dim=4 * point.width)
    raw["trainer"].update(seed=point.seed, logger="none")
    sets = {f"data.{k}" if k.startswith("samples.") else k: v for k, v in point.overrides.items()}
    flow = {k: yaml.safe_dump(list(v) if isinstance(v, tuple) else v, default_flow_style=True) for k, v in sets.items()}
    text = [f"{k}={v.splitlines()[0]}" for k, v in flow.items()]
    return from_dict(TrainConfig, apply_overrides(raw, text), source=f"point {point.name}")


def _fit(cfg, init_from: Path | None, progress: bool) -> Path:
    from citywalker.training import train

    last = Path(cfg.output_dir) / "last.ckpt"
    resume = last if last.exists() else None
    train(cfg, init_from=None if resume else init_from, resume=resume, progress=progress)
    for old in Path(cfg.output_dir).glob("epoch=*.ckpt"):  # last.ckpt is what is used
        old.unlink()
    return last


def _scores(method) -> dict[str, Any]:
    return {
        c: {"maoe": r.maoe, "l2": r.l2, "arrival": r.arrival, "n": r.n}
        for c in CELLS
        if (r := method.scores.get(c)) is not None
    }


def point_home(out: Path, point: Point) -> Path:
    return out / "points" / point.name


def prepare_point(ctx: Context, point: Point, out: Path) -> Path:
    """Write the point's view of the data and its pre-training config (the file `citywalker train` reads) and
    claim its folder; returns the config's path."""
    home = point_home(out, point)
    cfg = train_config(ctx, point, training_view(ctx, point, out), home)
    claim(
        home / "identity.json",
        Identity("experiment point", {"point": to_dict(point), "train": to_dict(cfg)}),
        "use another --out for other settings",
    )
    path = home / "configs" / "pretrain.yaml"
    save_config(cfg, path)
    return path


def run_point(item: tuple[dict[str, Any], Point, str]) -> dict[str, Any]:
    """Run one prepared point (a job: `(plan as data, point, output folder)` → its result); skipped when done."""
    import json

    from citywalker.config import from_dict
    from citywalker.evaluation.run import evaluate
    from citywalker.experiments.data import test_view
    from citywalker.training.config import finetune_config, load_train_config

    raw, point, out_s = item
    plan = from_dict(ExperimentPlan, raw, source="experiment plan")
    out = Path(out_s)
    ctx = data_context(plan, out, progress=False)
    home = point_home(out, point)
    result_path = home / "result.json"
    if result_path.exists():
        return json.loads(result_path.read_text())
    cfg = load_train_config(home / "configs" / "pretrain.yaml")
    times_path = home / "times.json"
    # each stage's time is added up over the attempts that reached its end, so that a resumed point still reports
    # what its training cost (a resumed, finished training itself takes a second)
    times: dict[str, dict[str, float]] = json.loads(times_path.read_text()) if times_path.exists() else {}

    def timed(name: str, fn, *args):
        t0, c0 = time.perf_counter(), cpu_seconds()
        value = fn(*args)
        spent = times.get(name, {"seconds": 0.0, "cpu_seconds": 0.0})
        times[name] = {
            "seconds": round(spent["seconds"] + time.perf_counter() - t0, 1),
            "cpu_seconds": round(spent["cpu_seconds"] + cpu_seconds() - c0, 1),
        }
        atomic_write_json(times_path, times)
        return value

    models = [(ZERO_SHOT, timed("pretrain", _fit, cfg, None, False))]
    if plan.finetune:
        import yaml

        from citywalker.demo.train import finetune_file

        ft = finetune_file(ctx)
        ft["output_dir"] = str(home / "runs" / FINE_TUNED)
        ft["trainer"].update(seed=point.seed, logger="none")
        path = home / "configs" / "finetune.yaml"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(yaml.safe_dump(ft, sort_keys=False))
        models.append((FINE_TUNED, timed("finetune", _fit, finetune_config(path, models[0][1]), models[0][1], False)))
    ev = timed("evaluate", evaluate, test_view(ctx, point.context, out), models, "test")
    result = {
        "point": to_dict(point),
        "samples": len(ev.evalset),
        "offline": {m.name: _scores(m) for m in ev.methods},
        "closed_loop": timed("closed_loop", closed_loop, plan, ctx, home, models[-1][1]) if plan.closed_loop else None,
        "times": times,
    }
    atomic_write_json(result_path, result)
    return result


def closed_loop_config(plan: ExperimentPlan, ctx: Context, planners: tuple[str, ...]):
    """The demo's closed-loop trials (its city, routes and GPS levels) for these planners."""
    from citywalker.demo.closed_loop import closed_loop_config as demo_config

    return dataclasses.replace(demo_config(ctx), planners=planners, plot_episodes=0)


def closed_loop(plan: ExperimentPlan, ctx: Context, home: Path, checkpoint: Path) -> dict[str, float]:
    """Success rate of the point's last model per GPS level (all routes)."""
    from citywalker.deploy.closed_loop import run_closed_loop

    rows = run_closed_loop(closed_loop_config(plan, ctx, ("policy",)), checkpoint, home / "closed-loop", progress=False)
    return {f"{r['gps_noise']:g}": r["success_rate"] for r in rows if r["group"] == "all"}


def floors(plan: ExperimentPlan, ctx: Context, out: Path) -> dict[str, Any]:
    """The straight-to-target floor in closed loop, once for the whole experiment."""
    from citywalker.deploy.closed_loop import run_closed_loop

    if not plan.closed_loop:
        return {}
    rows = run_closed_loop(
        closed_loop_config(plan, ctx, ("straight",)), None, out / "floor" / "closed-loop", progress=False
    )
    return {f"{r['gps_noise']:g}": r["success_rate"] for r in rows if r["group"] == "all"}


def run_points(plan: ExperimentPlan, points: list[Point], out: Path, progress: bool = True) -> list[dict[str, Any]]:
    """Every point as an independent job: `base.workers` processes locally, or one Ray task each."""
    items = [(to_dict(plan), p, str(out)) for p in points]
    if plan.engine == "ray":
        from citywalker.errors import MissingDependencyError

        try:
            import ray
        except ModuleNotFoundError:
            raise MissingDependencyError("--engine ray needs Ray: pip install 'citywalker[ray]'") from None
        if not ray.is_initialized():
            ray.init(ignore_reinit_error=True, log_to_driver=False)
        remote = ray.remote(num_cpus=1)(run_point)
        return ray.get([remote.remote(it) for it in items])
    from citywalker.demo.parallel import map_items

    return map_items(run_point, items, plan.base.workers, "points", "point", progress)
