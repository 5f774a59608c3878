"""Steps per second of the whole closed loop — simulator (render, crowd, GPS) + pose fusion + policy + controller
— with EfficientNet-Lite0 (224×224) and the cpu_small network (4 × 256; random weights: speed does not depend
on them), batch 1, on this machine's CPU cores.

Variants, each on its own simulator with the same episode (seed 0, forward, 80 pedestrians), stepped in turn so
that all see the same machine load:
- `sim_only`: the straight-line baseline drives: the loop's cost without the policy (the baseline);
- `policy`: the Navigator re-plans every control step, encoding only the newest frame (rolling cache);
- `policy_plan_2.5hz`: the Navigator re-plans every other control step (the model's context is 1 Hz, its
  waypoints are carried over in between); the control loop still runs at 5 Hz;
- `reencode`: the reference's way, re-encoding all 5 context frames every step (every third round: it is slow).
Each run is repeated for each torch thread count in --threads. Goal: ≥ 10 steps/s for `policy`. Besides wall
time, each run reports process CPU time per step (all threads, renderer included): on a machine shared with
other jobs the wall time measures the neighbours, and `steps_per_cpu_s` (1 thread) is what a dedicated machine
delivers.

    python bench/closed_loop.py [--steps 60] [--threads 1 2]

The last line of standard output is the JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np
import torch

from _policy import CPU_SMALL, random_policy
from citywalker.deploy.closed_loop import ClosedLoopConfig
from citywalker.deploy.controller import Controller, ControllerConfig
from citywalker.deploy.fusion import build_estimator
from citywalker.deploy.navigator import Navigator, Plan, StraightPlanner
from citywalker.deploy.robot import SimRobot
from citywalker.deploy.route import Route, RouteTracker
from citywalker.deploy.runtime import Runtime
from citywalker.models import EncoderConfig


class ReencodePlanner(Navigator):
    """The reference's runtime: every step encodes all 5 context frames again."""

    def reset(self) -> None:
        super().reset()
        self.frames: list[tuple[float, np.ndarray]] = []

    @torch.no_grad()
    def plan(self, t, frame, pose, goal) -> Plan:
        self.frames = [(ti, f) for ti, f in self.frames if ti > t - self.span - 1.0] + [(t, frame)]
        ft = np.array([ti for ti, _ in self.frames])
        picked = [self.frames[int(np.argmin(np.abs(ft - ti)))][1] for ti in self.slot_times(t)]
        x = torch.from_numpy(np.stack(picked)).permute(0, 3, 1, 2).float().div(255.0).unsqueeze(0)
        feats = self.policy.encode(x)
        self.positions.append((pose.t, pose.xy))
        self._prune(self.positions, t)
        coords = torch.as_tensor(self.coords(t, pose, np.asarray(goal)), dtype=torch.float32)[None]
        wp, logit = self.policy.predict_features(feats, coords)
        waypoints = wp[0].double().numpy() * self.step_length
        return Plan(t, pose, waypoints, float(torch.sigmoid(logit[0, 0])), 1.0 / self.rate_hz)


def make_runtime(robot: SimRobot, planner, plan_hz: float | None) -> Runtime:
    robot.reset(seed=0, scenario="forward")
    route = Route.from_latlon(robot.route, robot.geo)
    est = build_estimator("fused", robot.geo, start=tuple(route.local[0]))
    planner.reset()
    rt = Runtime(robot, planner, est, RouteTracker.for_route(route), Controller(ControllerConfig()), plan_hz=plan_hz)
    rt.step()  # warm-up (the first encode allocates)
    return rt


def run_interleaved(variants: dict[str, tuple[Runtime, int]], steps: int) -> dict[str, dict]:
    """Step every variant in turn (variant k only every k-th round) so that all see the same machine load."""
    wall = dict.fromkeys(variants, 0.0)
    cpu = dict.fromkeys(variants, 0.0)
    count = dict.fromkeys(variants, 0)
    for i in range(steps):
        for name, (rt, every) in variants.items():
            if i % every or rt.robot.done or rt.tracker.done:
                continue
            t0, c0 = time.perf_counter(), time.process_time()
            rt.step()
            wall[name] += time.perf_counter() - t0
            cpu[name] += time.process_time() - c0
            count[name] += 1
    return {
        name: {
            "steps": n,
            "steps_per_s": round(n / wall[name], 2),
            "ms_per_step": round(1000 * wall[name] / n, 1),
            "cpu_ms_per_step": round(1000 * cpu[name] / n, 1),
            "steps_per_cpu_s": round(n / cpu[name], 2),
        }
        for name, n in count.items()
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=60, help="control steps per run (reencode: a third)")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="torch thread counts to try")
    args = ap.parse_args()
    load_before = os.getloadavg()[0]
    robot_cfg = ClosedLoopConfig().robot_at(2.5)
    robots = [SimRobot.create(robot_cfg) for _ in range(4)]
    policy = random_policy(EncoderConfig(name="efficientnet-lite0"), CPU_SMALL)
    results: dict[str, dict] = {}
    for threads in args.threads:
        torch.set_num_threads(threads)
        variants = {
            "sim_only": (make_runtime(robots[0], StraightPlanner(1.0), None), 1),
            "policy": (make_runtime(robots[1], Navigator(policy, 1.0), None), 1),
            "policy_plan_2.5hz": (make_runtime(robots[2], Navigator(policy, 1.0), 2.5), 1),
            "reencode": (make_runtime(robots[3], ReencodePlanner(policy, 1.0), None), 3),
        }
        for name, r in run_interleaved(variants, args.steps).items():
            results[f"{name}/{threads}t"] = r
        print(json.dumps({k: v for k, v in results.items() if k.endswith(f"/{threads}t")}), flush=True)
    for robot in robots:
        robot.env.close()
    policy = {k: v for k, v in results.items() if k.startswith("policy/")}
    best = max(v["steps_per_s"] for v in policy.values())
    best_cpu = max(v["steps_per_cpu_s"] for v in policy.values())
    reenc = max(v["steps_per_s"] for k, v in results.items() if k.startswith("reencode/"))
    out = {
        "bench": "closed_loop",
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPU cores, no GPU",
        "encoder": "efficientnet-lite0 224x224",
        "model": "cpu_small 4x256",
        "camera": "320x240, 5 Hz control",
        "load_average_before": round(load_before, 2),
        "load_average_after": round(os.getloadavg()[0], 2),
        "results": results,
        "policy_steps_per_s": best,
        "policy_steps_per_cpu_s": best_cpu,
        "speedup_vs_reencode": round(best / reenc, 2),
        "goal_steps_per_s": 10.0,
        "meets_goal": best >= 10.0,
        "meets_goal_on_cpu_time": best_cpu >= 10.0,
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
