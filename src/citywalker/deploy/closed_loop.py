"""The closed-loop benchmark: the runtime drives the simulated robot along seeded 50–100 m routes.

Episode i of a run uses route kind `scenarios[i % len(scenarios)]` and seed `seed + i`, so every planner and GPS
noise level sees the same routes, pedestrians and GPS noise draws. Groups follow the paper's real-world table
(forward, left turn, right turn) and the critical scenarios (crossing, crowd, detour). Planners come from the
registry (`citywalker.deploy.navigator.PLANNERS`): `policy` (the checkpoint through `Navigator`) and `straight`
(walks straight at the sub-goal: the baseline).

Per episode: outcome (the simulator's: success within 5 m of the goal, collision, off_walkable, timeout; plus
`stopped_short` when the robot believed it had arrived but was not within 5 m), collisions, red-light
crossings, time, path length / route length. Per group: success rate, collision rate, mean red-light crossings,
mean time to goal and mean path-length ratio (both over successful episodes).

Outputs in `out_dir`: `episodes.jsonl` (one record per finished episode, so an interrupted run resumes where it
stopped), `closed_loop.json` (config + summary), `closed_loop.md` (table), `closed_loop.png` (top-down plot), and
what produced them (`citywalker.provenance`): `identity.json` (the settings that change an episode) and
`planner-<name>.json` (each planner, with its checkpoint's content digest). A re-run whose settings or checkpoint
differ refuses to add to the folder, so one report never mixes two models' episodes.
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from citywalker.atomic import atomic_path, atomic_write_json, atomic_write_text
from citywalker.config import ConfigError, to_dict
from citywalker.deploy.controller import Controller, ControllerConfig
from citywalker.deploy.fusion import build_estimator
from citywalker.deploy.navigator import PLANNERS, build_planner
from citywalker.deploy.robot import SimRobot, SimRobotConfig
from citywalker.deploy.route import Route, RouteTracker
from citywalker.provenance import Identity, claim, file_digest
from citywalker.sim.config import SimConfig
from citywalker.sim.planner import ROUTE_KINDS


def _closed_loop_sim() -> SimConfig:
    """The closed loop's default city: a phone-like compass (5°) and wheel odometry that drifts 2 %."""
    return SimConfig(compass_sigma_deg=5.0, odometry_drift=0.02)


def _closed_loop_robot() -> SimRobotConfig:
    return SimRobotConfig(sim=_closed_loop_sim())


@dataclass
class ClosedLoopConfig:
    """Attributes:
    episodes: episodes per planner and GPS noise level (route kinds taken in turn).
    scenarios: route kinds (`citywalker.sim.planner.ROUTE_KINDS`), in the order episodes cycle through them.
    planners: registered planner names (`citywalker.deploy.navigator.PLANNERS`: `policy`, `straight`, …).
    gps_noise: GPS noise levels: per-axis σ (m) of the white noise; each level scales the robot's GPS model
        (`robot.sim.gps`: white σ and drifting-bias σ) to this σ, keeping their ratio; 0 = perfect GPS.
    position_source: `gps`, `odometry` or `fused` (Kalman filter of both).
    start_known: odometry / fused start at the route's first waypoint (the robot is placed there), not the
        first GPS fix.
    seed: first episode seed; the city is `robot.sim.seed`.
    robot: the simulated robot — cruise speed (with a policy's label rate, its step length), speed limits — and
        its city, crowd and sensors (`robot.sim`: seed, pedestrians, control rate, time limit, compass, odometry).
    plan_hz: how often the policy re-plans (0 = every control step; the simulator steps at `robot.sim.control_hz`).
    plot_episodes: how many episodes (per planner, first noise level) go into the plot.
    subgoal_arrival_m: metres; a predicted arrival moves the policy on from a sub-goal before the last only this
        close to it (`RouteTracker.subgoal_arrival_radius`). The baseline has no arrival prediction and moves on
        at 1.5 m either way.
    goal_arrival_m: metres; a predicted arrival ends the route only this close to the goal by the robot's own
        estimate (`RouteTracker.arrival_radius`); kept well below the simulator's 5 m success radius, to leave room
        for the position error (docs/deployment.md).
    route_simplify_m: metres; the route's waypoints that lie this close to the line through their neighbours
        are dropped (`Route.simplified`; 0 keeps all). The simulator puts one every 10 m.
    target_lookahead_m: metres; both planners head for the point this far ahead along the leg to the sub-goal
        (`RouteTracker.target_lookahead_m`; 0 = the sub-goal itself).
    """

    episodes: int = 12
    scenarios: tuple[str, ...] = ROUTE_KINDS
    planners: tuple[str, ...] = ("policy", "straight")
    gps_noise: tuple[float, ...] = (2.5,)
    position_source: str = "fused"
    start_known: bool = True
    seed: int = 0
    robot: SimRobotConfig = field(default_factory=_closed_loop_robot)
    plan_hz: float = 0.0
    plot_episodes: int = 4
    subgoal_arrival_m: float = 2.5
    goal_arrival_m: float = 2.5
    route_simplify_m: float = 0.0
    target_lookahead_m: float = 0.0

    def validate(self) -> None:
        if self.episodes < 1:
            raise ConfigError("episodes must be ≥ 1")
        bad = [s for s in self.scenarios if s not in ROUTE_KINDS]
        if bad or not self.scenarios:
            raise ConfigError(f"unknown route kind(s) {bad}; choose from {list(ROUTE_KINDS)}")
        known = PLANNERS.names()
        bad = [p for p in self.planners if p not in known]
        if bad or not self.planners:
            raise ConfigError(f"unknown planner(s) {bad}; choose from {known}")
        if any(s < 0 for s in self.gps_noise) or not self.gps_noise:
            raise ConfigError("gps_noise levels must be ≥ 0")
        if self.position_source not in ("gps", "odometry", "fused"):
            raise ConfigError("position_source must be gps, odometry or fused")
        if self.route_simplify_m < 0 or self.target_lookahead_m < 0:
            raise ConfigError("route_simplify_m and target_lookahead_m must be ≥ 0")

    def robot_at(self, gps_noise: float) -> SimRobotConfig:
        """The robot with its GPS model scaled to white-noise σ = `gps_noise` (bias σ in the same ratio)."""
        gps = self.robot.sim.gps
        ratio = gps.bias_sigma_m / gps.sigma_m if gps.sigma_m > 0 else 0.0
        scaled = dataclasses.replace(gps, sigma_m=gps_noise, bias_sigma_m=ratio * gps_noise)
        return dataclasses.replace(self.robot, sim=dataclasses.replace(self.robot.sim, gps=scaled))

    def episode_settings(self) -> dict[str, Any]:
        """What changes an episode's outcome besides its planner: the run's identity (`citywalker.provenance`)."""
        keep = ("position_source", "start_known", "robot", "plan_hz", "subgoal_arrival_m", "goal_arrival_m")
        keep += ("route_simplify_m", "target_lookahead_m")
        return {k: to_dict(getattr(self, k)) for k in keep}


@dataclass
class EpisodeResult:
    """One finished episode; `collided_with` what the first collision hit (building, pedestrian, a prop kind);
    `trajectory` (N, 3) t, east, north (truth) and `estimate` (N, 2) the robot's belief."""

    planner: str
    gps_noise: float
    scenario: str
    seed: int
    outcome: str
    collisions: int
    red_light_crossings: int
    time: float
    path_length: float
    route_length: float
    final_distance: float
    steps: int
    wall_s: float
    rejected_arrivals: int
    collided_with: str | None = None
    route: list[list[float]] = field(default_factory=list)
    trajectory: list[list[float]] = field(default_factory=list)
    estimate: list[list[float]] = field(default_factory=list)

    @property
    def key(self) -> tuple:
        return (self.planner, float(self.gps_noise), self.scenario, int(self.seed))


def run_episode(
    robot: SimRobot, planner, cfg: ClosedLoopConfig, name: str, noise: float, scenario: str, seed: int
) -> EpisodeResult:
    """Drive one episode to its end; returns an `EpisodeResult`."""
    from citywalker.deploy.runtime import Runtime

    t0 = time.perf_counter()
    robot.reset(seed=seed, scenario=scenario)
    route = Route.from_latlon(robot.route, robot.geo)
    if cfg.route_simplify_m > 0:
        route = route.simplified(cfg.route_simplify_m)
    tracker = RouteTracker.for_route(
        route,
        arrival_radius=cfg.goal_arrival_m,
        subgoal_arrival_radius=cfg.subgoal_arrival_m,
        target_lookahead_m=cfg.target_lookahead_m or None,
    )
    kwargs = {"start": tuple(route.local[0])} if cfg.start_known and cfg.position_source != "gps" else {}
    estimator = build_estimator(cfg.position_source, robot.geo, **kwargs)
    if callable(getattr(planner, "prepare", None)):  # a topological map of the route, recorded beforehand
        planner.prepare(robot.env)
    planner.reset()
    step_length = getattr(planner, "step_length", cfg.robot.cruise_speed_mps)
    r = cfg.robot
    controller = Controller(ControllerConfig(max_v=r.max_v, max_omega=r.max_omega, lookahead=min(1.0, step_length)))
    runtime = Runtime(robot, planner, estimator, tracker, controller, plan_hz=cfg.plan_hz or None)
    estimate, steps = [], 0
    while not robot.done and not tracker.done:
        step = runtime.step()
        steps += 1
        estimate.append([np.nan, np.nan] if step.pose is None else [step.pose.east, step.pose.north])
    ep = robot.env.episode
    outcome = ep.outcome or ("stopped_short" if tracker.done else "timeout")
    traj = np.asarray(ep.trajectory)
    goal = route.local[-1]
    return EpisodeResult(
        planner=name,
        gps_noise=float(noise),
        scenario=scenario,
        seed=int(seed),
        outcome=outcome,
        collisions=len(ep.collisions),
        red_light_crossings=int(ep.red_light_crossings),
        time=float(ep.time),
        path_length=float(ep.path_length),
        route_length=float(route.length),
        final_distance=float(np.hypot(*(traj[-1, 1:3] - goal))),
        steps=steps,
        wall_s=time.perf_counter() - t0,
        rejected_arrivals=tracker.rejected_arrivals,
        collided_with=ep.collisions[0]["with"] if ep.collisions else None,
        route=route.local.round(3).tolist(),
        trajectory=traj[:, :3].round(3).tolist(),
        estimate=np.asarray(estimate).round(3).tolist(),
    )


def summarise(results: list[EpisodeResult]) -> list[dict[str, Any]]:
    """One row per (planner, GPS noise, group); groups: each scenario and `all`."""
    rows = []
    order = list(dict.fromkeys(r.planner for r in results))
    keys = sorted({(r.planner, r.gps_noise) for r in results}, key=lambda k: (order.index(k[0]), k[1]))
    for planner, noise in keys:
        mine = [r for r in results if r.planner == planner and r.gps_noise == noise]
        groups = [s for s in ROUTE_KINDS if any(r.scenario == s for r in mine)] + ["all"]
        for g in groups:
            rs = [r for r in mine if g in ("all", r.scenario)]
            ok = [r for r in rs if r.outcome == "success"]
            rows.append(
                {
                    "planner": planner,
                    "gps_noise": noise,
                    "group": g,
                    "episodes": len(rs),
                    "success_rate": len(ok) / len(rs),
                    "collision_rate": sum(r.collisions > 0 for r in rs) / len(rs),
                    "red_light_crossings": float(np.mean([r.red_light_crossings for r in rs])),
                    "time_to_goal": float(np.mean([r.time for r in ok])) if ok else None,
                    "path_length_ratio": float(np.mean([r.path_length / r.route_length for r in ok])) if ok else None,
                    "steps_per_s": sum(r.steps for r in rs) / max(1e-9, sum(r.wall_s for r in rs)),
                    "outcomes": {o: sum(r.outcome == o for r in rs) for o in sorted({r.outcome for r in rs})},
                    "collided_with": {
                        w: sum(r.collided_with == w for r in rs) for w in sorted({r.collided_with for r in rs} - {None})
                    },
                }
            )
    return rows


def markdown_table(rows: list[dict[str, Any]]) -> str:
    cols = ["planner", "GPS σ (m)", "group", "episodes", "success", "collisions", "red lights / ep"]
    cols += ["time to goal (s)", "path / route"]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        t = "—" if r["time_to_goal"] is None else f"{r['time_to_goal']:.1f}"
        p = "—" if r["path_length_ratio"] is None else f"{r['path_length_ratio']:.2f}"
        lines.append(
            f"| {r['planner']} | {r['gps_noise']:g} | {r['group']} | {r['episodes']} | {100 * r['success_rate']:.0f} % "
            f"| {100 * r['collision_rate']:.0f} % | {r['red_light_crossings']:.2f} | {t} | {p} |"
        )
    return "\n".join(lines) + "\n"


def plot_episodes(world, results: list[EpisodeResult], path: Path) -> None:
    """Top-down view: sidewalks and buildings, the route, the true path (solid) and the robot's belief (dotted)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    n = len(results)
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 4.6), squeeze=False)
    colours = {"success": "tab:green", "collision": "tab:red", "off_walkable": "tab:orange"}
    for ax, r in zip(axes[0], results, strict=True):
        for b in world.blocks:
            c, lot = b.rect, b.lot
            ax.add_patch(Rectangle((c.x0, c.y0), c.x1 - c.x0, c.y1 - c.y0, color="0.85", lw=0))
            ax.add_patch(Rectangle((lot.x0, lot.y0), lot.x1 - lot.x0, lot.y1 - lot.y0, color="0.55", lw=0))
        route, traj = np.asarray(r.route), np.asarray(r.trajectory)
        est = np.asarray(r.estimate) if r.estimate else np.zeros((0, 2))
        ax.plot(route[:, 0], route[:, 1], "o--", color="tab:blue", ms=3, lw=1, label="route")
        ax.plot(traj[:, 1], traj[:, 2], "-", color=colours.get(r.outcome, "k"), lw=2, label=f"robot ({r.outcome})")
        if len(est):
            ax.plot(est[:, 0], est[:, 1], ":", color="k", lw=1, label="estimate")
        pts = np.vstack([route, traj[:, 1:3]])
        lo, hi = pts.min(0) - 12, pts.max(0) + 12
        side = max(hi - lo)
        mid = (lo + hi) / 2
        ax.set_xlim(mid[0] - side / 2, mid[0] + side / 2)
        ax.set_ylim(mid[1] - side / 2, mid[1] + side / 2)
        ax.set_aspect("equal")
        ax.set_title(f"{r.planner} · {r.scenario} · seed {r.seed}", fontsize=9)
        ax.set_xlabel("east (m)")
        ax.legend(fontsize=7, loc="best")
    axes[0][0].set_ylabel("north (m)")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90)
    plt.close(fig)


def load_done(path: Path) -> dict[tuple, EpisodeResult]:
    """Episodes already in `episodes.jsonl` (a torn last line from a crash is ignored)."""
    done: dict[tuple, EpisodeResult] = {}
    if path.exists():
        for line in path.read_text().splitlines():
            try:
                r = EpisodeResult(**json.loads(line))
            except (json.JSONDecodeError, TypeError):
                continue
            done[r.key] = r
    return done


def run_closed_loop(
    cfg: ClosedLoopConfig,
    checkpoint: str | Path | None,
    out_dir: str | Path,
    progress: bool = True,
    checkpoints: dict[str, str | Path] | None = None,
):
    """Run every (planner, noise level, episode) not yet in `out_dir/episodes.jsonl`; write the reports.
    `checkpoint` is the `policy` planner's; `checkpoints` those of other planners by name (`vint`, …).
    Returns the summary rows."""
    from tqdm import tqdm

    cfg.validate()
    out = Path(out_dir)
    if "policy" in cfg.planners and checkpoint is None:
        raise ConfigError("the policy planner needs a checkpoint (or run only the straight baseline)")
    hint = "use another --out (or delete it) to run these settings"
    out.mkdir(parents=True, exist_ok=True)
    claim(out / "identity.json", Identity("closed-loop run", cfg.episode_settings()), hint)
    planners: dict[str, Any] = {}
    ckpts = {**(checkpoints or {}), **({"policy": checkpoint} if checkpoint is not None else {})}
    for name in cfg.planners:
        options = {"checkpoint": str(ckpts[name])} if name in ckpts else {}
        inputs = {"checkpoint": file_digest(ckpts[name])} if name in ckpts else {}
        claim(out / f"planner-{name}.json", Identity(f"{name} planner", {"name": name}, inputs), hint)
        planners[name] = build_planner(name, options, cfg.robot)
    jobs = [
        (noise, name, cfg.scenarios[i % len(cfg.scenarios)], cfg.seed + i)
        for noise in cfg.gps_noise
        for i in range(cfg.episodes)
        for name in cfg.planners
    ]
    log_path = out / "episodes.jsonl"
    done = load_done(log_path)
    todo = [j for j in jobs if (j[1], float(j[0]), j[2], j[3]) not in done]
    world = None
    bar = tqdm(total=len(jobs), initial=len(jobs) - len(todo), desc="closed-loop", unit="ep", disable=not progress)
    with open(log_path, "a") as log:
        for noise in cfg.gps_noise:
            mine = [j for j in todo if j[0] == noise]
            if not mine:
                continue
            robot = SimRobot.create(cfg.robot_at(noise))
            world = robot.env.world
            try:
                for _, name, scenario, seed in mine:
                    r = run_episode(robot, planners[name], cfg, name, noise, scenario, seed)
                    done[r.key] = r
                    log.write(json.dumps(r.__dict__) + "\n")
                    log.flush()
                    bar.set_postfix_str(f"{name} {scenario} {r.outcome}")
                    bar.update()
            finally:
                robot.env.close()
    bar.close()
    results = [done[(name, float(noise), sc, seed)] for noise, name, sc, seed in jobs]
    rows = summarise(results)
    report = {"config": to_dict(cfg), "checkpoint": None if checkpoint is None else str(checkpoint), "summary": rows}
    atomic_write_json(out / "closed_loop.json", report)
    note = (
        f"Closed loop: {cfg.episodes} episodes per planner and GPS level, position from `{cfg.position_source}`, "
        f"{cfg.robot.sim.pedestrians} pedestrians, city seed {cfg.robot.sim.seed}. Time to goal and path/route over "
        "successes.\n\n"
    )
    atomic_write_text(out / "closed_loop.md", note + markdown_table(rows))
    if cfg.plot_episodes > 0:
        if world is None:
            from citywalker.sim.world import World

            world = World.generate(cfg.robot.sim.city, cfg.robot.sim.seed)
        first = [r for r in results if r.gps_noise == cfg.gps_noise[0]]
        picked = [r for name in cfg.planners for r in [x for x in first if x.planner == name][: cfg.plot_episodes]]
        plot_episodes(world, picked, out / "closed_loop.png")
    return rows
