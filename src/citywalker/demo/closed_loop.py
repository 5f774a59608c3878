"""Stage 7: closed-loop trials in a simulated city never seen in training — the fine-tuned policy and the
straight-to-target baseline on the same seeded routes (forward, left, right, crossing, detour, crowd), with a
perfect GPS and a noisy one.

The work is cut into shards (one planner at one GPS level each), run in `plan.workers` processes into
`<out>/closed-loop/shards/`; their episodes are gathered into `<out>/closed-loop/episodes.jsonl`, from which the
benchmark itself writes `closed_loop.json`, `closed_loop.md` and `closed_loop.png` — the files one
`citywalker closed-loop` run over everything writes (the episodes are seeded, so they are the same).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

from citywalker.demo.parallel import map_items
from citywalker.demo.runner import Context, argv
from citywalker.demo.train import FINE_TUNED

# cost of a policy episode relative to a baseline one (it encodes a frame at every plan), to balance the shards
POLICY_COST = 3.0


def closed_loop_config(ctx: Context):
    from citywalker.config import build
    from citywalker.deploy.closed_loop import ClosedLoopConfig

    c = ctx.plan.closed_loop
    robot = ClosedLoopConfig().robot
    sim = replace(robot.sim, timeout_s=c.max_time_s)
    robot = replace(robot, cruise_speed_mps=c.cruise_speed_mps, sim=sim)
    return build(
        ClosedLoopConfig,
        episodes=c.episodes * len(c.scenarios),
        scenarios=tuple(c.scenarios),
        planners=("policy", "straight"),
        gps_noise=tuple(c.gps_sigma_m),
        city_seeds=(c.city_seed,),
        robot=robot,
        plan_hz=c.plan_hz,
    )


def _run_shard(item: tuple[Any, dict[str, str], str]) -> str:
    from citywalker.deploy.closed_loop import base_planner, run_closed_loop

    cfg, ckpts, out = item
    mine = {k: v for k, v in ckpts.items() if k in {base_planner(p) for p in cfg.planners}}
    run_closed_loop(cfg, mine.pop("policy", None), out, progress=False, checkpoints=mine)
    return out


def shards(cfg, root: Path) -> list[tuple[Any, Path, float]]:
    """(config, folder, cost) per planner × GPS level."""
    out = []
    for noise in cfg.gps_noise:
        for planner in cfg.planners:
            sub = replace(cfg, planners=(planner,), gps_noise=(noise,), plot_episodes=0)
            cost = cfg.episodes * (1.0 if planner == "straight" else POLICY_COST)
            out.append((sub, root / "shards" / f"{planner}-gps{noise:g}", cost))
    return sorted(out, key=lambda s: -s[2])


def run_sharded(ctx: Context, cfg, root: Path, checkpoints: dict[str, str]) -> list[dict[str, Any]]:
    """Run `cfg`'s shards in `plan.workers` processes, gather their episodes into `root/episodes.jsonl`, and let
    the benchmark write its reports from them (it finds every episode done and only summarises); its rows."""
    from citywalker.atomic import atomic_write_text
    from citywalker.deploy.closed_loop import run_closed_loop

    parts = shards(cfg, root)
    items = [(c, checkpoints, str(p)) for c, p, _ in parts]
    map_items(_run_shard, items, ctx.plan.workers, "closed loop", "shard", ctx.progress)
    lines = [ln for _, p, _ in parts for ln in (p / "episodes.jsonl").read_text().splitlines() if ln.strip()]
    atomic_write_text(root / "episodes.jsonl", "".join(ln + "\n" for ln in lines))
    named = dict(checkpoints)
    return run_closed_loop(cfg, named.pop("policy", None), root, progress=False, checkpoints=named)


def run_trials(ctx: Context) -> dict[str, Any]:
    """The fine-tuned policy and the straight baseline (`run_sharded`)."""
    cfg = closed_loop_config(ctx)
    root = ctx.layout.closed_loop
    rows = run_sharded(ctx, cfg, root, {"policy": str(ctx.layout.checkpoint(FINE_TUNED))})
    table = {f"{r['planner']}|{r['gps_noise']:g}|{r['group']}": r["success_rate"] for r in rows}
    return {
        "episodes": sum(r["episodes"] for r in rows if r["group"] == "all"),
        "success": table,
        "line": "success (all routes, GPS σ = "
        + ", ".join(
            f"{g:g} m: policy {100 * table.get(f'policy|{g:g}|all', 0):.0f} %, "
            f"straight {100 * table.get(f'straight|{g:g}|all', 0):.0f} %"
            for g in cfg.gps_noise
        )
        + f") → {root / 'closed_loop.md'}",
    }


def closed_loop_commands(ctx: Context) -> list[list[str]]:
    return [
        closed_loop_command(
            closed_loop_config(ctx), ctx.layout.closed_loop, checkpoint=ctx.layout.checkpoint(FINE_TUNED)
        )
    ]


def closed_loop_command(cfg, out: Path, **planners: Any) -> list[str]:
    """The `citywalker closed-loop` command of `cfg` into `out`; `planners`: its planner flags (`checkpoint`,
    `planners`, `planner_checkpoint`)."""
    return argv(
        "citywalker closed-loop",
        **planners,
        episodes=cfg.episodes,
        scenarios=cfg.scenarios,
        gps_noise=cfg.gps_noise,
        city_seed=cfg.city_seeds,
        max_time=cfg.robot.sim.timeout_s or None,
        cruise_speed=cfg.robot.cruise_speed_mps,
        plan_hz=cfg.plan_hz,
        out=out,
    )
