"""Simulator throughput (JSON): render fps, crowd step cost, closed-loop steps/s, time to record walking video.

Usage: PYTHONPATH=src python bench/sim_throughput.py [--threads 1] [--record-seconds 60]
`--threads` sets llvmpipe's rasteriser threads (LP_NUM_THREADS; the goals are stated for one core). The baseline
measured in the same run is a plain textured city block drawn with no pedestrians, no sky pass and no readback.
Goals: ≥ 60 fps at 320×240 and ≥ 30 at 640×360; a 10-minute walking video recorded in under 5 minutes.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import tempfile
import time


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=1, help="llvmpipe threads (LP_NUM_THREADS), default 1")
    ap.add_argument("--record-seconds", type=float, default=60.0, help="length of the walking video to record")
    ap.add_argument("--frames", type=int, default=60, help="frames per render measurement")
    args = ap.parse_args()
    os.environ["LP_NUM_THREADS"] = str(args.threads)

    import numpy as np

    from citywalker.sim import Env, SimConfig
    from citywalker.sim.camera import camera_pose
    from citywalker.sim.config import CameraConfig
    from citywalker.sim.crowd import Crowd
    from citywalker.sim.recorder import WalkJob, record_walks

    out: dict = {"machine": f"{platform.machine()} {os.cpu_count()} cores, llvmpipe threads {args.threads}"}
    env = Env(SimConfig(camera=CameraConfig(width=320, height=240)))
    out["renderer"] = env.renderer.ctx.info["GL_RENDERER"]
    env.reset(seed=0, scenario="crowd")
    pose = env.camera_pose()
    people = env.crowd.instances(env.world)
    r = env.renderer

    def fps(w: int, h: int, with_people: bool) -> float:
        cam = CameraConfig(width=w, height=h)
        from citywalker.sim.camera import intrinsics_of

        k = intrinsics_of(cam)
        r.render(pose, k, w, h, 0.0, people if with_people else None)
        t0 = time.perf_counter()
        for i in range(args.frames):
            r.render(pose, k, w, h, 0.1 * i, people if with_people else None)
        return args.frames / (time.perf_counter() - t0)

    # baseline: the static city only (one draw of every chunk), no sky, no people, no readback
    import moderngl

    def baseline(w: int, h: int) -> float:
        fbo = r._fbo(w, h)
        fbo.use()
        r.ctx.enable(moderngl.DEPTH_TEST)
        t0 = time.perf_counter()
        for _ in range(args.frames):
            fbo.clear(0.5, 0.5, 0.5, 1.0)
            r.static_vao.render(moderngl.TRIANGLES, vertices=min(r.n_static, 30000))
            r.ctx.finish()
        return args.frames / (time.perf_counter() - t0)

    for w, h in ((320, 240), (640, 360)):
        out[f"render_fps_{w}x{h}"] = round(fps(w, h, True), 1)
        out[f"render_fps_{w}x{h}_no_people"] = round(fps(w, h, False), 1)
        out[f"baseline_block_fps_{w}x{h}"] = round(baseline(w, h), 1)
    del camera_pose

    rng = np.random.default_rng(0)
    for n in (100, 300):
        crowd = Crowd(env.world, env.planner, 0.1)
        crowd.spawn(rng, n)
        crowd.step(0.0, 0.1, rng)
        t0 = time.perf_counter()
        steps = 50
        for i in range(steps):
            crowd.step(0.1 * i, 0.1, rng)
        out[f"crowd_step_ms_{n}"] = round(1000 * (time.perf_counter() - t0) / steps, 2)

    env.reset(seed=1, scenario="forward")
    t0 = time.perf_counter()
    n = 0
    while n < 100:
        _, done, _ = env.step(1.0, 0.05)
        n += 1
        if done:
            env.reset(seed=n, scenario="forward")
    out["closed_loop_steps_per_s_320x240"] = round(n / (time.perf_counter() - t0), 1)
    env.close()

    with tempfile.TemporaryDirectory() as tmp:
        job = WalkJob(out=tmp, hours=args.record_seconds / 3600, seed=0, clip_minutes=args.record_seconds / 60)
        t0 = time.perf_counter()
        record_walks(job, progress=False)
        dt = time.perf_counter() - t0
    out["record_walk_seconds"] = args.record_seconds
    out["record_wall_s"] = round(dt, 1)
    out["record_10min_extrapolated_s"] = round(dt * 600.0 / args.record_seconds, 1)
    out["goals"] = {
        "render_fps_320x240>=60": out["render_fps_320x240"] >= 60,
        "render_fps_640x360>=30": out["render_fps_640x360"] >= 30,
        "record_10min<300s": out["record_10min_extrapolated_s"] < 300,
    }
    assert math.isfinite(dt)
    json.dump(out, sys.stdout, indent=2)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
