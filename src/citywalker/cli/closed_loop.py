"""`citywalker closed-loop`: drive the policy (and the straight-line baseline) through seeded simulator episodes."""

from __future__ import annotations

from pathlib import Path

from citywalker.cli.common import Stopwatch, add_command, add_threads_option, set_threads


def register(sub) -> None:
    from citywalker.deploy.closed_loop import PLANNERS, SCENARIOS, ClosedLoopConfig

    d = ClosedLoopConfig()
    p = add_command(
        sub,
        "closed-loop",
        help="closed-loop benchmark in the simulator: success, collisions, red lights, time, path ratio",
        example="citywalker closed-loop --checkpoint runs/best.ckpt --episodes 24 --gps-noise 0 2.5 5 --out cl/",
    )
    p.add_argument("--checkpoint", type=Path, default=None, help="policy checkpoint (needed for the policy planner)")
    p.add_argument("--episodes", type=int, default=d.episodes, help="episodes per planner and GPS level")
    p.add_argument("--gps-noise", type=float, nargs="+", default=list(d.gps_noise), help="GPS σ levels (m)")
    p.add_argument("--scenarios", nargs="+", default=list(d.scenarios), choices=SCENARIOS, help="scenarios, in turn")
    p.add_argument("--planners", nargs="+", default=list(d.planners), choices=PLANNERS, help="what drives")
    p.add_argument(
        "--position-source", default=d.position_source, choices=("gps", "odometry", "fused"), help="pose source"
    )
    p.add_argument("--seed", type=int, default=d.seed, help="first episode seed")
    p.add_argument("--city-seed", type=int, default=d.city_seed, help="simulated city")
    p.add_argument("--pedestrians", type=int, default=d.pedestrians, help="pedestrians in the city")
    p.add_argument("--max-time", type=float, default=d.max_time, help="seconds per episode (0 = automatic)")
    p.add_argument("--step-length", type=float, default=d.step_length, help="robot metres per label step")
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


def run(args) -> int:
    from citywalker.deploy.closed_loop import ClosedLoopConfig, run_closed_loop

    watch = Stopwatch()
    set_threads(args)
    cfg = ClosedLoopConfig(
        episodes=args.episodes,
        scenarios=tuple(args.scenarios),
        planners=tuple(args.planners),
        gps_noise=tuple(args.gps_noise),
        position_source=args.position_source,
        seed=args.seed,
        city_seed=args.city_seed,
        pedestrians=args.pedestrians,
        max_time=args.max_time,
        step_length=args.step_length,
        plan_hz=args.plan_hz,
        route_simplify_m=args.route_simplify,
        target_lookahead_m=args.target_lookahead,
        plot_episodes=args.plot_episodes,
    )
    try:
        rows = run_closed_loop(cfg, args.checkpoint, args.out)
    except ValueError as e:
        print(f"closed-loop: {e}")
        return 2
    print((args.out / "closed_loop.md").read_text())
    best = ", ".join(
        f"{r['planner']} σ={r['gps_noise']:g}: {100 * r['success_rate']:.0f} %" for r in rows if r["group"] == "all"
    )
    print(f"closed-loop: success {best}; reports in {args.out} in {watch}")
    return 0
