"""`citywalker closed-loop`: drive the policy, the straight-line floor and the expert ceiling through seeded
simulator episodes in one or more cities."""

from __future__ import annotations

from pathlib import Path

from citywalker.cli.common import Stopwatch, add_command, add_threads_option, set_threads
from citywalker.config import ConfigError


def register(sub) -> None:
    from citywalker.deploy.closed_loop import ROUTE_KINDS, ClosedLoopConfig
    from citywalker.deploy.fusion import POSITION_SOURCES

    d = ClosedLoopConfig()
    p = add_command(
        sub,
        "closed-loop",
        help="closed-loop benchmark in the simulator: success, red lights, pedestrian contacts (95 % CIs), time",
        example="citywalker closed-loop --checkpoint runs/best.ckpt --planners policy straight expert policy+stop "
        "--episodes 18 --gps-noise 0 2.5 5 --city-seed 901 902 --out cl/\n"
        "  citywalker closed-loop --checkpoint cw.ckpt --planners policy vint nomad straight "
        "--planner-checkpoint vint=vint.ckpt nomad=nomad.ckpt --out cl/",
    )
    p.add_argument("--checkpoint", type=Path, default=None, help="policy checkpoint (needed for the policy planner)")
    p.add_argument(
        "--planner-checkpoint",
        nargs="*",
        default=[],
        metavar="NAME=CKPT",
        help="checkpoints of other planners, e.g. vint=vint.ckpt nomad=nomad.ckpt (run on a topological map)",
    )
    p.add_argument("--episodes", type=int, default=d.episodes, help="episodes per planner and GPS level")
    p.add_argument("--gps-noise", type=float, nargs="+", default=list(d.gps_noise), help="GPS σ levels (m)")
    p.add_argument(
        "--scenarios", nargs="+", default=list(d.scenarios), choices=ROUTE_KINDS, help="route kinds, in turn"
    )
    p.add_argument(
        "--planners",
        nargs="+",
        default=list(d.planners),
        help="registered planners (policy, straight, expert, gnm, vint, nomad, …); NAME+stop adds the red-light stop "
        "layer",
    )
    p.add_argument(
        "--position-source",
        default=d.position_source,
        choices=POSITION_SOURCES,
        help="pose source (matched: the fused filter with the GPS drift in its state, held to the route)",
    )
    p.add_argument("--seed", type=int, default=d.seed, help="first episode seed")
    p.add_argument(
        "--city-seed", type=int, nargs="+", default=list(d.city_seeds), help="simulated cities (each runs all episodes)"
    )
    p.add_argument("--pedestrians", type=int, default=d.robot.sim.pedestrians, help="pedestrians in the city")
    p.add_argument("--max-time", type=float, default=d.robot.sim.timeout_s, help="seconds per episode (0 = automatic)")
    p.add_argument(
        "--cruise-speed",
        type=float,
        default=d.robot.cruise_speed_mps,
        help="the robot's cruise speed (m/s); ÷ the policy's label rate = its step length",
    )
    p.add_argument("--plan-hz", type=float, default=d.plan_hz, help="policy re-plan rate (0 = every control step)")
    p.add_argument(
        "--route-simplify",
        type=float,
        default=d.route_simplify_m,
        help="drop waypoints this close to a line (m; 0 = keep all)",
    )
    p.add_argument(
        "--target-lookahead",
        type=float,
        default=d.target_lookahead_m,
        help="head for the route point this far ahead, not past the sub-goal (m; 0 = the sub-goal)",
    )
    p.add_argument("--plot-episodes", type=int, default=d.plot_episodes, help="episodes per planner in the plot")
    add_threads_option(p)
    p.add_argument("--out", type=Path, default=Path("closed-loop"), help="output folder (re-runs resume)")
    p.set_defaults(func=run)


def config_from_args(args):
    """The `ClosedLoopConfig` that the parsed options describe."""
    import dataclasses

    from citywalker.config import build
    from citywalker.deploy.closed_loop import ClosedLoopConfig

    robot = ClosedLoopConfig().robot
    sim = dataclasses.replace(robot.sim, pedestrians=args.pedestrians, timeout_s=args.max_time)
    return build(
        ClosedLoopConfig,
        episodes=args.episodes,
        scenarios=tuple(args.scenarios),
        planners=tuple(args.planners),
        gps_noise=tuple(args.gps_noise),
        position_source=args.position_source,
        seed=args.seed,
        city_seeds=tuple(args.city_seed),
        robot=dataclasses.replace(robot, cruise_speed_mps=args.cruise_speed, sim=sim),
        plan_hz=args.plan_hz,
        route_simplify_m=args.route_simplify,
        target_lookahead_m=args.target_lookahead,
        plot_episodes=args.plot_episodes,
    )


def run(args) -> int:
    from citywalker.deploy.closed_loop import run_closed_loop

    watch = Stopwatch()
    set_threads(args)
    named = {}
    for item in args.planner_checkpoint:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            raise ConfigError(f"--planner-checkpoint wants NAME=CKPT, got {item!r}")
        named[name] = path
    rows = run_closed_loop(config_from_args(args), args.checkpoint, args.out, checkpoints=named)
    print((args.out / "closed_loop.md").read_text())
    best = ", ".join(
        f"{r['planner']} σ={r['gps_noise']:g}: {100 * r['success_rate']:.0f} %" for r in rows if r["group"] == "all"
    )
    print(f"closed-loop: success {best}; reports in {args.out} in {watch}")
    return 0
