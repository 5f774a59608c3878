"""The closed-loop benchmark: the runtime drives the simulated robot along seeded 50–100 m routes.

Episode i of a run uses route kind `scenarios[i % len(scenarios)]` and seed `seed + i` in each city of
`city_seeds`, so every planner and GPS noise level sees the same routes, pedestrians and GPS noise draws. Groups
follow the paper's real-world table (forward, left turn, right turn) and the critical scenarios (crossing, crowd,
detour). Planners come from the registry (`citywalker.deploy.navigator.PLANNERS`): `policy` (the checkpoint
through `Navigator`), `straight` (walks straight at the sub-goal: the floor) and `expert` (the simulator's
ground-truth expert, waiting at red: the ceiling). A name with `+stop` (`policy+stop`) runs that planner with
the red-light stop layer switched on (`citywalker.deploy.safety`), reported as a planner of its own.

Per episode: outcome (the simulator's: success within 5 m of the goal, collision, off_walkable, timeout; plus
`stopped_short` when the robot believed it had arrived but was not within 5 m), collisions, red-light crossings,
the red phases met at the route's crossings and how many of them it stepped on at red, time, path length / route
length, and for `+stop` planners the seconds the layer held the robot and how many of them were false stops.
The report (`citywalker.deploy.closed_loop_report`) gives each rate with its 95 % interval.

Outputs in `out_dir`: `episodes.jsonl` (one record per finished episode, so an interrupted run resumes where it
stopped), `closed_loop.json` (config + summary), `closed_loop.md` (tables), `closed_loop.png` (top-down plot), and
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

from citywalker.atomic import atomic_write_json, atomic_write_text
from citywalker.config import ConfigError, to_dict
from citywalker.deploy.closed_loop_report import headline_table, markdown_table, plot_episodes, summarise
from citywalker.deploy.controller import Controller, ControllerConfig
from citywalker.deploy.fusion import POSITION_SOURCES, Estimator, route_estimator
from citywalker.deploy.navigator import PLANNERS, build_planner
from citywalker.deploy.robot import SimRobot, SimRobotConfig
from citywalker.deploy.route import Route, RouteTracker
from citywalker.deploy.safety import RedLightStop, RedLightStopConfig
from citywalker.provenance import Identity, claim, file_digest
from citywalker.sim.config import SimConfig
from citywalker.sim.planner import ROUTE_KINDS

STOP_SUFFIX = "+stop"  # a planner name with this suffix runs with the red-light stop layer
FALSE_STOP_M = 20.0  # a stop of the layer is false unless a red crossing of the route lies this close (truth)


def _closed_loop_sim() -> SimConfig:
    """The closed loop's default city: a phone-like compass (5°) and wheel odometry that drifts 2 %."""
    return SimConfig(compass_sigma_deg=5.0, odometry_drift=0.02)


def _closed_loop_robot() -> SimRobotConfig:
    return SimRobotConfig(sim=_closed_loop_sim())


def episode_estimator(cfg: ClosedLoopConfig, route: Route) -> Estimator:
    """The position estimator of one episode on `route`: `cfg.position_source`, started at the route's first
    waypoint where the robot is placed (`cfg.start_known`), and held to the route when it is `matched`."""
    local = route.local
    return route_estimator(cfg.position_source, route.geo, local, tuple(local[0]) if cfg.start_known else None)


def base_planner(name: str) -> str:
    """The registered planner of a run's planner name (`policy+stop` → `policy`)."""
    return name.removesuffix(STOP_SUFFIX)


@dataclass
class ClosedLoopConfig:
    """Attributes:
    episodes: episodes per planner, GPS noise level and city (route kinds taken in turn).
    scenarios: route kinds (`citywalker.sim.planner.ROUTE_KINDS`), in the order episodes cycle through them.
    planners: registered planner names (`citywalker.deploy.navigator.PLANNERS`: `policy`, `straight`, `expert`,
        …), each optionally with `+stop`: the same planner with the red-light stop layer.
    gps_noise: GPS noise levels: per-axis σ (m) of the white noise; each level scales the robot's GPS model
        (`robot.sim.gps`: white σ and drifting-bias σ) to this σ, keeping their ratio; 0 = perfect GPS.
    position_source: `gps`, `odometry`, `fused` (Kalman filter of both) or `matched` (the default: the filter
        with the GPS bias in its state, map-matched onto the route, `citywalker.deploy.fusion` — the episode's
        route is the simulator's sidewalk route, the walkable path a navigation app gives; docs/demo.md has
        both).
    start_known: odometry / fused start at the route's first waypoint (the robot is placed there), not the
        first GPS fix.
    seed: first episode seed.
    city_seeds: the simulated cities; each replaces `robot.sim.seed` in turn, and every city runs all episodes.
    robot: the simulated robot — cruise speed (with a policy's label rate, its step length), speed limits — and
        its city, crowd and sensors (`robot.sim`: pedestrians, control rate, time limit, compass, odometry).
    plan_hz: how often the policy re-plans (0 = every control step; the simulator steps at `robot.sim.control_hz`).
    plot_episodes: how many episodes (per planner, first noise level and city) go into the plot.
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
    red_light_stop: the stop layer's settings (`+stop` planners).
    """

    episodes: int = 12
    scenarios: tuple[str, ...] = ROUTE_KINDS
    planners: tuple[str, ...] = ("policy", "straight")
    gps_noise: tuple[float, ...] = (2.5,)
    position_source: str = "matched"
    start_known: bool = True
    seed: int = 0
    city_seeds: tuple[int, ...] = (0,)
    robot: SimRobotConfig = field(default_factory=_closed_loop_robot)
    plan_hz: float = 0.0
    plot_episodes: int = 4
    subgoal_arrival_m: float = 2.5
    goal_arrival_m: float = 2.5
    route_simplify_m: float = 0.0
    target_lookahead_m: float = 0.0
    red_light_stop: RedLightStopConfig = field(default_factory=RedLightStopConfig)

    def validate(self) -> None:
        if self.episodes < 1:
            raise ConfigError("episodes must be ≥ 1")
        bad = [s for s in self.scenarios if s not in ROUTE_KINDS]
        if bad or not self.scenarios:
            raise ConfigError(f"unknown route kind(s) {bad}; choose from {list(ROUTE_KINDS)}")
        known = PLANNERS.names()
        bad = [p for p in self.planners if base_planner(p) not in known]
        if bad or not self.planners:
            raise ConfigError(f"unknown planner(s) {bad}; choose from {known}, each optionally with {STOP_SUFFIX}")
        if any(s < 0 for s in self.gps_noise) or not self.gps_noise:
            raise ConfigError("gps_noise levels must be ≥ 0")
        if self.position_source not in POSITION_SOURCES:
            raise ConfigError(f"position_source must be one of {', '.join(POSITION_SOURCES)}")
        if self.route_simplify_m < 0 or self.target_lookahead_m < 0:
            raise ConfigError("route_simplify_m and target_lookahead_m must be ≥ 0")
        if not self.city_seeds or len(set(self.city_seeds)) != len(self.city_seeds):
            raise ConfigError("city_seeds must name one or more different cities")
        self.red_light_stop.validate()

    def robot_at(self, gps_noise: float, city: int | None = None) -> SimRobotConfig:
        """The robot in `city` (default: its own `sim.seed`) with its GPS model scaled to white-noise σ = `gps_noise`
        (bias σ in the same ratio)."""
        gps = self.robot.sim.gps
        ratio = gps.bias_sigma_m / gps.sigma_m if gps.sigma_m > 0 else 0.0
        scaled = dataclasses.replace(gps, sigma_m=gps_noise, bias_sigma_m=ratio * gps_noise)
        seed = int(self.robot.sim.seed if city is None else city)
        return dataclasses.replace(self.robot, sim=dataclasses.replace(self.robot.sim, gps=scaled, seed=seed))

    def episode_settings(self) -> dict[str, Any]:
        """What changes an episode's outcome besides its planner: the run's identity (`citywalker.provenance`)."""
        keep = ("position_source", "start_known", "robot", "plan_hz", "subgoal_arrival_m", "goal_arrival_m")
        keep += ("route_simplify_m", "target_lookahead_m", "red_light_stop")
        return {k: to_dict(getattr(self, k)) for k in keep}


@dataclass
class EpisodeResult:
    """One finished episode; `collided_with` what the first collision hit (building, pedestrian, a prop kind);
    `red_light_encounters` the red phases met at the route's crossings, `red_light_violations` how many of those
    it stepped on at red, `red_wait_s` the seconds it stood at those curbs while red; `guard_stop_s` /
    `guard_false_stop_s` the seconds the stop layer held it, and of those the false stops; `stop_head_s` /
    `stop_head_false_s` the same for a policy's learned stop head (`Plan.stands`); `trajectory` (N, 3)
    t, east, north (truth) and `estimate` (N, 2) the robot's belief."""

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
    city: int = 0
    red_light_encounters: int = 0
    red_light_violations: int = 0
    red_wait_s: float = 0.0
    guard_stop_s: float = 0.0
    guard_false_stop_s: float = 0.0
    stop_head_s: float = 0.0
    stop_head_false_s: float = 0.0
    route: list[list[float]] = field(default_factory=list)
    trajectory: list[list[float]] = field(default_factory=list)
    estimate: list[list[float]] = field(default_factory=list)

    @property
    def key(self) -> tuple:
        return (self.planner, float(self.gps_noise), int(self.city), self.scenario, int(self.seed))


def run_episode(
    robot: SimRobot,
    planner,
    cfg: ClosedLoopConfig,
    name: str,
    noise: float,
    scenario: str,
    seed: int,
    guard: RedLightStop | None = None,
) -> EpisodeResult:
    """Drive one episode to its end (with the red-light stop layer when `guard` is given); an `EpisodeResult`."""
    from citywalker.deploy.runtime import Runtime

    t0 = time.perf_counter()
    robot.reset(seed=seed, scenario=scenario, walk_speed=cfg.robot.cruise_speed_mps)
    route = Route.from_latlon(robot.route, robot.geo)
    if cfg.route_simplify_m > 0:
        route = route.simplified(cfg.route_simplify_m)
    tracker = RouteTracker.for_route(
        route,
        arrival_radius=cfg.goal_arrival_m,
        subgoal_arrival_radius=cfg.subgoal_arrival_m,
        target_lookahead_m=cfg.target_lookahead_m or None,
    )
    estimator = episode_estimator(cfg, route)
    if hasattr(planner, "bind"):  # a privileged planner (the expert) reads the episode's truth
        planner.bind(robot)
    if callable(getattr(planner, "prepare", None)):  # a topological map of the route, recorded beforehand
        planner.prepare(robot.env)
    planner.reset()
    if guard is not None:
        guard.reset()
    step_length = getattr(planner, "step_length", cfg.robot.cruise_speed_mps)
    r = cfg.robot
    controller = Controller(ControllerConfig(max_v=r.max_v, max_omega=r.max_omega, lookahead=min(1.0, step_length)))
    runtime = Runtime(robot, planner, estimator, tracker, controller, plan_hz=cfg.plan_hz or None, guard=guard)
    period = 1.0 / cfg.robot.sim.control_hz
    estimate, steps = [], 0
    held = {"red_light": [0.0, 0.0], "stop_head": [0.0, 0.0]}  # status → [seconds held, of them false]
    while not robot.done and not tracker.done:
        red_near = robot.env.red_crossing_near(FALSE_STOP_M)  # the truth, before the step moves the robot
        step = runtime.step()
        steps += 1
        estimate.append([np.nan, np.nan] if step.pose is None else [step.pose.east, step.pose.north])
        if step.status in held:
            held[step.status][0] += period
            held[step.status][1] += 0.0 if red_near else period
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
        city=int(robot.env.cfg.seed),
        red_light_encounters=int(ep.red_light_encounters),
        red_light_violations=sum(p["entered_on"] == "red" for p in ep.red_phases),
        red_wait_s=float(sum(p["waited_s"] for p in ep.red_phases)),
        guard_stop_s=round(held["red_light"][0], 3),
        guard_false_stop_s=round(held["red_light"][1], 3),
        stop_head_s=round(held["stop_head"][0], 3),
        stop_head_false_s=round(held["stop_head"][1], 3),
        route=route.local.round(3).tolist(),
        trajectory=traj[:, :3].round(3).tolist(),
        estimate=np.asarray(estimate).round(3).tolist(),
    )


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
    """Run every (city, noise level, episode, planner) not yet in `out_dir/episodes.jsonl`; write the reports.
    `checkpoint` is the `policy` planner's; `checkpoints` those of other planners by name (`vint`, …); a `+stop`
    planner takes its base planner's.
    Returns the summary rows."""
    from tqdm import tqdm

    cfg.validate()
    out = Path(out_dir)
    if any(base_planner(p) == "policy" for p in cfg.planners) and checkpoint is None:
        raise ConfigError("the policy planner needs a checkpoint (or run only the straight and expert planners)")
    hint = "use another --out (or delete it) to run these settings"
    out.mkdir(parents=True, exist_ok=True)
    claim(out / "identity.json", Identity("closed-loop run", cfg.episode_settings()), hint)
    planners: dict[str, Any] = {}
    ckpts = {**(checkpoints or {}), **({"policy": checkpoint} if checkpoint is not None else {})}
    for name in cfg.planners:
        base = base_planner(name)
        options = {"checkpoint": str(ckpts[base])} if base in ckpts else {}
        inputs = {"checkpoint": file_digest(ckpts[base])} if base in ckpts else {}
        claim(out / f"planner-{name}.json", Identity(f"{name} planner", {"name": name}, inputs), hint)
        planners[name] = build_planner(base, options, cfg.robot)
    jobs = [
        (city, noise, name, cfg.scenarios[i % len(cfg.scenarios)], cfg.seed + i)
        for city in cfg.city_seeds
        for noise in cfg.gps_noise
        for i in range(cfg.episodes)
        for name in cfg.planners
    ]
    log_path = out / "episodes.jsonl"
    done = load_done(log_path)

    def key(job: tuple) -> tuple:
        city, noise, name, scenario, seed = job
        return (name, float(noise), int(city), scenario, int(seed))

    todo = [j for j in jobs if key(j) not in done]
    world = None
    bar = tqdm(total=len(jobs), initial=len(jobs) - len(todo), desc="closed-loop", unit="ep", disable=not progress)
    with open(log_path, "a") as log:
        for city in cfg.city_seeds:
            for noise in cfg.gps_noise:
                mine = [j for j in todo if j[0] == city and j[1] == noise]
                if not mine:
                    continue
                robot = SimRobot.create(cfg.robot_at(noise, city))
                if city == cfg.city_seeds[0]:
                    world = robot.env.world
                stops = any(n.endswith(STOP_SUFFIX) for n in cfg.planners)
                camera = robot.env.cfg.camera
                guard = RedLightStop(cfg.red_light_stop, robot.env.intrinsics, camera.height_m) if stops else None
                try:
                    for _, _, name, scenario, seed in mine:
                        g = guard if name.endswith(STOP_SUFFIX) else None
                        r = run_episode(robot, planners[name], cfg, name, noise, scenario, seed, guard=g)
                        done[r.key] = r
                        log.write(json.dumps(r.__dict__) + "\n")
                        log.flush()
                        bar.set_postfix_str(f"{name} {scenario} {r.outcome}")
                        bar.update()
                finally:
                    robot.env.close()
    bar.close()
    results = [done[key(j)] for j in jobs]
    rows = summarise(results)
    report = {"config": to_dict(cfg), "checkpoint": None if checkpoint is None else str(checkpoint), "summary": rows}
    atomic_write_json(out / "closed_loop.json", report)
    note = (
        f"Closed loop: {cfg.episodes} episodes per planner, GPS level and city (cities "
        f"{', '.join(map(str, cfg.city_seeds))}), position from `{cfg.position_source}`, "
        f"{cfg.robot.sim.pedestrians} pedestrians. Shares with their 95 % intervals (Wilson; contacts per km: "
        "exact Poisson); crossed on red: of the episodes that met a red phase at a crossing of their route. Time "
        "to goal and path/route over successes.\n\n"
    )
    atomic_write_text(out / "closed_loop.md", note + headline_table(rows) + "\n" + markdown_table(rows))
    if cfg.plot_episodes > 0:
        if world is None:
            from citywalker.sim.world import World

            world = World.generate(cfg.robot.sim.city, cfg.city_seeds[0])
        first = [r for r in results if r.gps_noise == cfg.gps_noise[0] and r.city == cfg.city_seeds[0]]
        picked = [r for name in cfg.planners for r in [x for x in first if x.planner == name][: cfg.plot_episodes]]
        plot_episodes(world, picked, out / "closed_loop.png")
    return rows
