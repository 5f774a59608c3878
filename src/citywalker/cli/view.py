"""`citywalker view closed-loop --out episode.rrd`: one closed-loop episode as a Rerun recording."""

from __future__ import annotations

import argparse
from pathlib import Path

from citywalker.cli.common import Stopwatch, add_command


def register(sub) -> None:
    from citywalker.sim.planner import ROUTE_KINDS

    p = add_command(
        sub,
        "view",
        help="record one closed-loop episode to a Rerun .rrd: frames, plans, truth, GPS, commands",
        example="citywalker view closed-loop --checkpoint runs/best.ckpt --scenario crossing --seed 3 --out ep.rrd",
    )
    p.add_argument("what", choices=("closed-loop",), help="what to record: one closed-loop episode in the simulator")
    p.add_argument("--checkpoint", default=None, help="policy checkpoint or ONNX export folder (policy planner)")
    p.add_argument("--planner", default="policy", help="registered planner (policy, straight, …)")
    p.add_argument("--scenario", choices=ROUTE_KINDS, default="forward", help="route kind")
    p.add_argument("--seed", type=int, default=0, help="episode seed")
    p.add_argument("--out", type=Path, required=True, help="the .rrd to write (open it with `rerun FILE`)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from citywalker.config import ConfigError
    from citywalker.deploy.view import record_episode

    watch = Stopwatch()
    if args.planner == "policy" and not args.checkpoint:
        raise ConfigError("the policy planner needs --checkpoint")
    options = {"checkpoint": args.checkpoint} if args.planner == "policy" else {}
    res = record_episode(args.out, args.planner, options, args.scenario, args.seed)
    print(f"view: {res['outcome']} after {res['steps']} steps ({res['time']:.1f} s simulated) → {args.out} in {watch}")
    return 0
