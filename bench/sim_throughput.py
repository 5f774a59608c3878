"""Simulator throughput (JSON): render fps, crowd step cost, closed-loop steps/s, time to record walking video.

Usage: PYTHONPATH=src python bench/sim_throughput.py [--threads 1] [--record-seconds 60] [--record-processes N]
`--threads` sets llvmpipe's rasteriser threads (LP_NUM_THREADS; the render goals are stated for one core). The
baseline measured in the same run is a plain textured city block drawn with no pedestrians, no sky pass and no
readback.

The recording runs in a child process: one `--record-seconds` walking video at 640×360, 30 fps, as `citywalker sim
record-walks` records it (`--record-processes` render processes, default one per core), timed end to end
(`record_wall_s`; `record_setup_s` of it builds the city and crowd before the first frame), with its CPU time over
all threads and processes (`record_cpu_s`, per frame `record_cpu_ms_per_frame`), the real-time factor (video seconds
per wall second) and the machine's 1-minute load average before and after. The 10-minute estimate is setup + the
measured wall time per frame × 18000; `*_10min_all_cores_s` is what it would be with every core to itself and kept
busy: CPU per frame (setup included) × 18000 / cores, a lower bound reached only with idle, fully used cores.
Same-run baselines: the same video recorded by one process drawing every frame itself (`record_1proc_*`, the
recording before render processes; `--record-threads` rasteriser threads, default one per core; skipped with
`--no-baseline-recording`), and that child rendering frames of the city with nothing else running
(`record_baseline_render_fps`: no crowd, annotations or encoding). The machine is shared, so wall times vary with
other jobs; CPU per frame is the steadier number.
Goals: ≥ 60 fps at 320×240 and ≥ 30 at 640×360; a 10-minute walking video recorded in under 5 minutes.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time


def record_child(seconds: float, frames: int, processes: int) -> dict:
    """In the child process: record one walking video, then render `frames` frames of its city alone."""
    import numpy as np

    from citywalker.sim.camera import camera_pose, intrinsics_of
    from citywalker.sim.config import CameraConfig, SimConfig
    from citywalker.sim.recorder import Scene, WalkJob, random_look, record_walks

    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        job = WalkJob(out=tmp, hours=seconds / 3600, seed=0, clip_minutes=seconds / 60, processes=processes)
        c0, t0 = _cpu(), time.perf_counter()
        (summary,) = record_walks(job, progress=False)
        wall, cpu = time.perf_counter() - t0, _cpu() - c0
    load1 = os.getloadavg()[0]
    out = {"frames": summary["frames"], "wall_s": wall, "setup_s": summary["setup_s"], "cpu_s": cpu}
    out["load"] = [round(load0, 1), round(load1, 1)]
    if not frames:
        return out
    cam = CameraConfig(width=job.width, height=job.height, height_m=1.6)
    rng = np.random.default_rng(0)
    scene = Scene(SimConfig(seed=summary["city_seed"], camera=cam, look=random_look(rng)))
    try:
        k = intrinsics_of(cam)
        path = scene.planner.path_through(scene.planner.random_walk(rng, next(iter(scene.planner.edges)), 12))
        poses = [camera_pose(*path.at(0.05 * i), 1.75, path.heading_at(0.05 * i)) for i in range(frames)]
        scene.renderer.render(poses[0], k, cam.width, cam.height, 0.0)
        t0 = time.perf_counter()
        for i, pose in enumerate(poses):
            scene.renderer.render(pose, k, cam.width, cam.height, i / 30)
        out["render_fps"] = frames / (time.perf_counter() - t0)
    finally:
        scene.close()
    return out


def _cpu() -> float:
    """CPU seconds of this process and its finished children (the render processes), all threads."""
    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + ch.ru_utime + ch.ru_stime


def _record(args, processes: int, render_frames: int) -> dict:
    """One recording in a fresh child process (llvmpipe reads LP_NUM_THREADS once per process)."""
    argv = [sys.executable, __file__, "--record-child", "--record-seconds", str(args.record_seconds)]
    argv += ["--frames", str(render_frames), "--record-processes", str(processes)]
    env_child = dict(os.environ)
    env_child.pop("LP_NUM_THREADS", None)  # render processes choose their own (`pipeline.RASTER_THREADS`)
    if processes == 1:
        env_child["LP_NUM_THREADS"] = str(args.record_threads)
    child = subprocess.run(argv, env=env_child, check=True, capture_output=True)
    return json.loads(child.stdout)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=1, help="llvmpipe threads (LP_NUM_THREADS), default 1")
    ap.add_argument("--record-seconds", type=float, default=60.0, help="length of the walking video to record")
    ap.add_argument(
        "--record-threads", type=int, default=os.cpu_count(), help="llvmpipe threads while recording (default: cores)"
    )
    ap.add_argument(
        "--record-processes", type=int, default=os.cpu_count(), help="render processes recording (default: cores)"
    )
    ap.add_argument("--no-baseline-recording", action="store_true", help="skip the one-process recording")
    ap.add_argument("--frames", type=int, default=60, help="frames per render measurement")
    ap.add_argument("--record-child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.record_child:
        json.dump(record_child(args.record_seconds, args.frames, args.record_processes), sys.stdout)
        return 0
    os.environ["LP_NUM_THREADS"] = str(args.threads)

    import numpy as np

    from citywalker.sim import Env, SimConfig
    from citywalker.sim.camera import camera_pose
    from citywalker.sim.config import CameraConfig
    from citywalker.sim.crowd import Crowd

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
        with r.ctx:  # `render` leaves no context current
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

    out["record_walk_seconds"] = args.record_seconds
    runs = [("record", args.record_processes, 0)]
    if not args.no_baseline_recording:
        runs.append(("record_1proc", 1, 5 * args.frames))
    for name, processes, render_frames in runs:
        rec = _record(args, processes, render_frames)
        dt = rec["wall_s"]
        per_frame = (dt - rec["setup_s"]) / rec["frames"]
        out[f"{name}_processes"] = processes
        if processes == 1:
            out[f"{name}_threads"] = args.record_threads
        out[f"{name}_wall_s"] = round(dt, 1)
        out[f"{name}_setup_s"] = round(rec["setup_s"], 1)
        out[f"{name}_cpu_s"] = round(rec["cpu_s"], 1)
        out[f"{name}_ms_per_frame"] = round(1000 * per_frame, 1)
        out[f"{name}_cpu_ms_per_frame"] = round(1000 * rec["cpu_s"] / rec["frames"], 1)
        out[f"{name}_realtime_factor"] = round(args.record_seconds / dt, 2)
        out[f"{name}_load_avg"] = rec["load"]
        out[f"{name}_10min_estimate_s"] = round(rec["setup_s"] + per_frame * 600 * 30, 1)
        cpu_frame = rec["cpu_s"] / rec["frames"]
        out[f"{name}_10min_all_cores_s"] = round(cpu_frame * 600 * 30 / (os.cpu_count() or 1), 1)
        if render_frames:
            out["record_baseline_render_fps"] = round(rec["render_fps"], 1)
    out["goals"] = {
        "render_fps_320x240>=60": out["render_fps_320x240"] >= 60,
        "render_fps_640x360>=30": out["render_fps_640x360"] >= 30,
        "record_10min<300s": out["record_10min_estimate_s"] < 300,
    }
    assert math.isfinite(out["record_wall_s"])
    json.dump(out, sys.stdout, indent=2)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
