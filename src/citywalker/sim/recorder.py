"""Recording jobs: web-style walking (and driving) videos with ground truth, and expert robot runs as a dataset.

`record_walks` writes, per video `<stem>` (a fresh city, light, fog, crowd and walker each):
```
<out>/videos/<stem>.mp4               H.264, 30 fps by default (t = frame index / fps)
<out>/videos/<stem>.intrinsics.json   {"fx", "fy", "cx", "cy", "k1", "k2"} (read by `citywalker label`); left out
                                      with `hide_intrinsics`, so that the labeller must calibrate
<out>/gt/<stem>.tum                   camera-to-world per frame, OpenCV axes, t in seconds of the video
<out>/gt/<stem>.intrinsics.json       the true camera, always
<out>/annotations/<stem>.jsonl        one row per frame (persons, lights, crossing), see sim.annotate
<out>/meta/<stem>.json                city seed, look, walker parameters
```
The video is renamed into place last, so an existing video means a whole recording; a re-run skips those.

`record_expert` writes a `citywalker.dataset` of kind "expert": one clip per route (scenarios cycled), the video
inside the dataset, poses = ground truth at the pose rate, GPS fixes from the GPS model, annotations per pose row.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import Any

import numpy as np
from tqdm import tqdm

from citywalker.atomic import atomic_path, atomic_write_json, atomic_write_text
from citywalker.camera import Intrinsics
from citywalker.config import ConfigError, to_dict
from citywalker.dataset.format import ClipRecord, DatasetInfo, DatasetWriter
from citywalker.progress import advance
from citywalker.sim.annotate import Annotator
from citywalker.sim.camera import CAMERA_CLASSES, blend_pose, camera_pose, draw_camera, intrinsics_of
from citywalker.sim.config import CameraConfig, LookConfig, SimConfig
from citywalker.sim.crowd import Crowd, lerp_instances
from citywalker.sim.drivers import CarDriver, HeadRig, PathFollower
from citywalker.sim.gps import GpsModel, gps_csv
from citywalker.sim.pipeline import VideoSpec, View, record_video, record_views
from citywalker.sim.planner import CROSSING_ARRIVALS, ROUTE_KINDS, Path, RoutePlanner
from citywalker.sim.renderer import Renderer
from citywalker.sim.textures import load as load_textures
from citywalker.sim.video_out import open_video
from citywalker.sim.world import World
from citywalker.trajectory import Trajectory, write_tum

WALK_SPEED = (1.15, 1.5)
EYE_HEIGHT = (1.55, 1.72)
CAR_HEIGHT_M = 1.35
CROWD_HZ = 10.0
SEGMENT_S = 2.0  # walking videos are encoded in segments this long (one key-frame interval), in parallel
PARALLEL_MIN_S = 10.0  # shorter videos are drawn in the calling process: render processes take ~2 s to start
BLUR_SUBFRAMES = 4  # views averaged into a motion-blurred frame


@dataclass
class Scene:
    """A city with its planner, crowd, renderer and annotator: built once, used for many frames.

    `render=False` leaves out the renderer and annotator (None), for a simulation whose frames other processes
    draw."""

    cfg: SimConfig
    render: bool = True
    world: World = field(init=False)
    planner: RoutePlanner = field(init=False)
    crowd: Crowd = field(init=False)
    renderer: Renderer = field(init=False)
    annotator: Annotator = field(init=False)

    def __post_init__(self) -> None:
        self.world = World.generate(self.cfg.city, self.cfg.seed)
        self.planner = RoutePlanner(self.world)
        self.crowd = Crowd(self.world, self.planner, 0.1)
        if self.render:
            textures = load_textures(self.cfg.look.textures, self.cfg.seed)
            self.renderer = Renderer(self.world, self.cfg.look, textures)
            self.annotator = Annotator(self.world)
        else:
            self.renderer = self.annotator = None  # type: ignore[assignment]

    def close(self) -> None:
        if self.renderer is not None:
            self.renderer.release()


def random_look(rng: np.random.Generator, textures: str = "procedural") -> LookConfig:
    """Web-video variety: time of day 7–19 h, fog from clear to hazy."""
    fog = float(rng.choice([0.002, 0.004, 0.006, 0.009, 0.014]))
    return LookConfig(time_of_day_h=round(float(rng.uniform(7.0, 19.0)), 2), fog_density=fog, textures=textures)


def intrinsics_json(k: Intrinsics) -> dict[str, float]:
    return {"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy, "k1": k.k1, "k2": k.k2}


class CrowdClock:
    """Steps the crowd (and an optional path follower) at CROWD_HZ and interpolates between steps for each frame.

    ORCA and steering at 10 Hz are plenty for walking people; rendering them at 30 fps from interpolated states
    costs a third of stepping them every frame. `at(t)` returns (pedestrians, follower xy, follower heading) at t.
    """

    def __init__(self, scene: Scene, rng: np.random.Generator, follower: PathFollower | None):
        self.scene, self.rng, self.follower = scene, rng, follower
        self.dt = 1.0 / CROWD_HZ
        self.t0 = self.t1 = 0.0
        self.a = self.b = scene.crowd.instances(scene.world)
        xy = follower.pos.copy() if follower else np.zeros(2)
        h = follower.heading if follower else 0.0
        self.wa, self.wb, self.ha, self.hb = xy, xy, h, h

    def at(self, t: float):
        while t > self.t1 + 1e-9:
            self.a, self.wa, self.ha, self.t0 = self.b, self.wb, self.hb, self.t1
            if self.follower:
                self.follower.plan(self.t1)
            self.scene.crowd.step(self.t1, self.dt, self.rng)
            if self.follower:
                self.follower.update(self.dt)
                self.wb, self.hb = self.follower.pos.copy(), self.follower.heading
            self.t1 += self.dt
            self.b = self.scene.crowd.instances(self.scene.world)
        f = 0.0 if self.t1 <= self.t0 else (t - self.t0) / (self.t1 - self.t0)
        dh = (self.hb - self.ha + math.pi) % (2 * math.pi) - math.pi
        return lerp_instances(self.a, self.b, f), self.wa + f * (self.wb - self.wa), self.ha + f * dh


# ------------------------------------------------------------------------------------------------ walks


@dataclass(kw_only=True)
class VideoJob:
    """What both recorders take: where to write, the seed everything is drawn from, and the rendered video."""

    out: FsPath
    seed: int = 0
    width: int = 640
    height: int = 360
    fps: int = 30
    hfov_deg: float = CameraConfig().hfov_deg
    textures: str = "procedural"


@dataclass(kw_only=True)
class WalkJob(VideoJob):
    """What `citywalker sim record-walks` records."""

    hours: float
    clip_minutes: float = 10.0
    driving_fraction: float = 0.0
    pedestrians: tuple[int, int] = (20, 220)
    cameras: tuple[str, ...] = ()
    """camera classes (`sim.camera.CAMERA_CLASSES`) cycled over the videos, each video's lens drawn from its
    class; empty: every video a pinhole of `hfov_deg`"""
    hide_intrinsics: bool = False
    """leave the intrinsics sidecar out (the true camera is still in gt/), so that the labeller must calibrate"""
    motion_blur: float = 0.0
    """exposure as a fraction of the frame interval, drawn from BLUR_SUBFRAMES views along it (0 = off)"""
    processes: int = field(default_factory=lambda: min(os.cpu_count() or 1, 8))
    """render processes per video of at least PARALLEL_MIN_S (the frames and bytes are the same for any number;
    1 = draw in this one)"""

    def videos(self) -> list[dict[str, Any]]:
        """The planned videos: stem, kind (walk | drive), duration and seed of each, drawn from `seed`."""
        total = self.hours * 3600.0
        clip = self.clip_minutes * 60.0
        n = max(1, int(math.ceil(total / clip - 1e-9)))
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, 0xA1C]))
        n_drive = int(round(n * self.driving_fraction))
        drive = set(rng.permutation(n)[:n_drive].tolist())
        out = []
        for i in range(n):
            kind = "drive" if i in drive else "walk"
            dur = min(clip, total - i * clip)
            spec = {
                "stem": f"{kind}_{self.seed}_{i:04d}",
                "kind": kind,
                "duration_s": round(dur, 3),
                "seed": [self.seed, i],
            }
            if self.cameras:
                spec["camera"] = self.cameras[i % len(self.cameras)]
            out.append(spec)
        return out

    def validate(self) -> None:
        bad = [c for c in self.cameras if c not in CAMERA_CLASSES]
        if bad:
            raise ConfigError(f"unknown camera class(es) {bad}; choose from {', '.join(CAMERA_CLASSES)}")
        if not 0.0 <= self.motion_blur <= 1.0:
            raise ConfigError("motion_blur must be between 0 and 1 (a fraction of the frame interval)")


def _walk_done(out: FsPath, stem: str, hidden: bool) -> bool:
    files = [out / "videos" / f"{stem}.mp4", out / "gt" / f"{stem}.tum", out / "gt" / f"{stem}.intrinsics.json"]
    files += [out / "annotations" / f"{stem}.jsonl"] + ([] if hidden else [out / "videos" / f"{stem}.intrinsics.json"])
    return all(p.exists() for p in files)


def record_walks(job: WalkJob, progress: bool = True) -> list[dict[str, Any]]:
    """Record every planned video that is not already whole; returns one summary per video."""
    job.validate()
    out = FsPath(job.out)
    summaries = []
    for spec in job.videos():
        if _walk_done(out, spec["stem"], job.hide_intrinsics):
            summaries.append({**spec, "skipped": True})
            continue
        summaries.append(record_walk_video(job, spec, progress))
    return summaries


def record_walk_video(job: WalkJob, spec: dict[str, Any], progress: bool = True) -> dict[str, Any]:
    """One walking (or driving) video with its ground truth and annotations (see the module docstring).

    The summary adds `setup_s` (city, renderer, crowd and walker built) and `wall_s` (everything) in seconds.
    """
    started = time.perf_counter()
    out = FsPath(job.out)
    stem = spec["stem"]
    rng = np.random.default_rng(np.random.SeedSequence(spec["seed"]))
    city_seed = int(rng.integers(0, 2**31 - 1))
    n_peds = int(rng.integers(job.pedestrians[0], job.pedestrians[1] + 1))
    cam = CameraConfig(width=job.width, height=job.height, hfov_deg=job.hfov_deg, height_m=1.6)
    if "camera" in spec:  # drawn from its own stream: the rest of the video is the same with or without
        cam = draw_camera(np.random.default_rng(np.random.SeedSequence([*spec["seed"], 0xCA])), spec["camera"], cam)
    cfg = SimConfig(seed=city_seed, camera=cam, look=random_look(rng, job.textures), pedestrians=n_peds)
    cfg.validate()
    processes = job.processes if spec["duration_s"] >= PARALLEL_MIN_S else 1
    scene = Scene(cfg, render=processes == 1)
    world, crowd = scene.world, scene.crowd
    k = intrinsics_of(cam)
    dt = 1.0 / job.fps
    n_frames = int(round(spec["duration_s"] * job.fps))
    crowd.reset()
    crowd.spawn(rng, n_peds)
    meta: dict[str, Any] = {
        "kind": spec["kind"],
        "city_seed": city_seed,
        "look": to_dict(cfg.look),
        "pedestrians": n_peds,
        "camera": {"class": spec.get("camera", "pinhole"), "hfov_deg": cam.hfov_deg, "k1": cam.k1, "k2": cam.k2},
        "motion_blur": job.motion_blur,
    }
    if spec["kind"] == "walk":
        speed = float(rng.uniform(*WALK_SPEED))
        start = list(scene.planner.edges)[int(rng.integers(0, len(scene.planner.edges)))]
        n_edges = int(spec["duration_s"] * speed / 25.0) + 8
        nodes = scene.planner.random_walk(rng, start, n_edges)
        path = scene.planner.path_through(nodes)
        crowd.spawn_along(rng, Path(path.points[: min(len(path.points), 6)]), int(n_peds * 0.1))
        follower = PathFollower(world, crowd, path, speed, 0.3, preferred_offset=float(rng.uniform(-0.5, 0.5)))
        rig = HeadRig(rng, float(rng.uniform(*EYE_HEIGHT)), pitch_deg=float(rng.uniform(-8.0, -1.0)))
        meta.update({"speed": speed, "eye_height": rig.eye, "route_length": path.length})
    else:
        follower = None
        car = CarDriver(world, rng, speed=float(rng.uniform(7.0, 11.0)))
        meta.update({"speed": car.speed, "camera_height": CAR_HEIGHT_M})
    times: list[float] = []
    poses: list[np.ndarray] = []
    video = out / "videos" / f"{stem}.mp4"
    clock = CrowdClock(scene, rng, follower if spec["kind"] == "walk" else None)
    setup_s = time.perf_counter() - started

    def views():
        last_xy, last_pose = None, None
        for i in tqdm(range(n_frames), desc=stem, unit="frame", disable=not progress, leave=False):
            t = i * dt
            people, walker_xy, walker_h = clock.at(t)
            if spec["kind"] == "walk":
                moved = 0.0 if last_xy is None else float(np.hypot(*(walker_xy - last_xy)))
                last_xy = walker_xy
                x, y = walker_xy
                pose = rig.pose(t, x, y, world.ground_z(x, y), walker_h, moved, dt)
                agent_xy = walker_xy
            else:
                car.step(t, dt)
                x, y = car.pos
                vib = 0.004 * math.sin(2 * math.pi * 7.3 * t)
                pose = camera_pose(x, y, CAR_HEIGHT_M + vib, car.heading, math.radians(-2.0))
                agent_xy = car.pos
            times.append(t)
            poses.append(pose)
            advance(1)
            exposure = None
            if job.motion_blur > 0 and last_pose is not None:  # the shutter was open since 1 − blur of the interval
                steps = np.arange(1, BLUR_SUBFRAMES) / (BLUR_SUBFRAMES - 1)
                exposure = [blend_pose(last_pose, pose, 1.0 - job.motion_blur * a) for a in steps]
            last_pose = pose
            yield View(t, pose, people, True, np.array(agent_xy, dtype=np.float64), exposure)

    try:
        with atomic_path(video) as tmp:
            segment = int(round(SEGMENT_S * job.fps))
            draw = (scene.renderer, scene.annotator) if processes == 1 else None
            rows = record_video(tmp, VideoSpec(cfg, job.fps), views(), segment, processes, draw)
            write_tum(out / "gt" / f"{stem}.tum", Trajectory(np.array(times), np.array(poses)))
            atomic_write_text(out / "annotations" / f"{stem}.jsonl", "".join(json.dumps(r) + "\n" for r in rows))
            atomic_write_json(out / "gt" / f"{stem}.intrinsics.json", intrinsics_json(k))
            if not job.hide_intrinsics:
                atomic_write_json(out / "videos" / f"{stem}.intrinsics.json", intrinsics_json(k))
            atomic_write_json(out / "meta" / f"{stem}.json", meta)
    finally:
        scene.close()
    wall_s = round(time.perf_counter() - started, 3)
    return {**spec, "frames": n_frames, **meta, "setup_s": round(setup_s, 3), "wall_s": wall_s}


# ------------------------------------------------------------------------------------------------ expert


def parse_splits(text: str, n_default: int | None) -> list[tuple[str, float]]:
    """`train=0.8,val=0.1,test=0.1` (fractions) or `train=20,test=5` (counts) → [(split, amount)]."""
    out = []
    for part in text.split(","):
        if "=" not in part:
            raise ConfigError(f"--splits {text!r}: expected name=amount pairs, e.g. train=0.8,test=0.2")
        name, val = part.split("=", 1)
        name = name.strip()
        if name not in ("train", "val", "test"):
            raise ConfigError(f"--splits: unknown split {name!r} (train, val, test)")
        try:
            out.append((name, float(val)))
        except ValueError:
            raise ConfigError(f"--splits: {val!r} is not a number") from None
    return out


def assign_splits(n: int, splits: list[tuple[str, float]], seed: int) -> list[str]:
    """Split names for clips 0..n−1: fractions (summing to ≤ 1, rest to train) or counts; drawn with `seed`."""
    amounts = [a for _, a in splits]
    if all(a <= 1.0 for a in amounts) and not all(float(a).is_integer() and a >= 1 for a in amounts):
        counts = [int(math.floor(a * n + 1e-9)) for a in amounts]
    else:
        counts = [int(a) for a in amounts]
    if sum(counts) > n:
        raise ConfigError(f"splits ask for {sum(counts)} clips but only {n} are recorded")
    names: list[str] = []
    for (name, _), c in zip(splits, counts, strict=True):
        names += [name] * c
    names += [splits[0][0] if splits[0][0] == "train" else "train"] * (n - len(names))
    perm = np.random.default_rng(np.random.SeedSequence([seed, 0x5B1])).permutation(n)
    return [names[int(i)] for i in np.argsort(perm)]


@dataclass(kw_only=True)
class ExpertJob(VideoJob):
    """What `citywalker sim record-expert` records."""

    clips: int = 12
    splits: str = "train=0.7,val=0.1,test=0.2"
    fps: int = 15
    pose_hz: float = 5.0
    camera_height_m: float = 0.5
    speed_mps: float = 1.1
    clips_per_city: int = 6
    pedestrians: tuple[int, int] = (30, 200)
    scenarios: tuple[str, ...] = ROUTE_KINDS
    """route kinds, cycled over the clips (repeat a name to record more of it)"""
    push_every_s: float = 0.0
    """mean seconds between pushes off the path (`PathFollower`, DART-style noise injection); 0 = off"""
    push_m: float = 1.2
    """largest sideways push, metres"""
    crossing_arrival: str = "red"
    """when a crossing route reaches its light (`citywalker.sim.planner.CROSSING_ARRIVALS`): `red` (timed into a red
    phase) or `any` (anywhere in the cycle)"""
    clearance_m: float = 0.5
    """metres the expert keeps from static obstacles (a construction zone); a policy learns a little less than
    the expert's swerve, so a swerve that only just clears teaches one that does not (docs/demo.md)"""

    def validate(self) -> None:
        bad = [s for s in self.scenarios if s not in ROUTE_KINDS]
        if bad or not self.scenarios:
            raise ConfigError(f"unknown scenario(s) {bad}; choose from {', '.join(ROUTE_KINDS)}")
        if self.crossing_arrival not in CROSSING_ARRIVALS:
            raise ConfigError(f"crossing_arrival must be one of {', '.join(CROSSING_ARRIVALS)}")
        if min(self.push_every_s, self.push_m, self.clearance_m) < 0:
            raise ConfigError("push_every_s, push_m and clearance_m must be ≥ 0")
        ratio = self.fps / self.pose_hz
        if abs(ratio - round(ratio)) > 1e-9 or ratio < 1:
            raise ConfigError(f"fps ({self.fps}) must be a whole multiple of the pose rate ({self.pose_hz} Hz)")
        if self.clips < 1:
            raise ConfigError("clips must be ≥ 1")


def record_expert(job: ExpertJob, progress: bool = True) -> dict[str, Any]:
    """Record `job.clips` expert runs into the dataset at `job.out` (resumable); returns a summary."""
    job.validate()
    splits = assign_splits(job.clips, parse_splits(job.splits, job.clips), job.seed)
    geo = World.generate(SimConfig().city, 0).geo
    cfg_dict = {k: (str(v) if isinstance(v, FsPath) else v) for k, v in to_dict(job).items()}
    writer = DatasetWriter(
        job.out, DatasetInfo(kind="expert", pose_rate_hz=job.pose_hz, geo_reference=[geo.lat, geo.lon], config=cfg_dict)
    )
    done = failed = skipped = 0
    scene: Scene | None = None
    scene_city = -1
    try:
        for i in tqdm(range(job.clips), desc="expert clips", unit="clip", disable=not progress):
            clip_id = f"expert_{job.seed}_{i:04d}"
            if writer.is_done(clip_id):
                skipped += 1
                continue
            city = i // job.clips_per_city
            if city != scene_city:
                if scene is not None:
                    scene.close()
                crng = np.random.default_rng(np.random.SeedSequence([job.seed, city, 0xC17]))
                cam = CameraConfig(job.width, job.height, job.hfov_deg, job.camera_height_m)
                cfg = SimConfig(seed=int(crng.integers(0, 2**31 - 1)), camera=cam, look=random_look(crng, job.textures))
                scene = Scene(cfg)
                scene_city = city
            ok = _record_expert_clip(job, scene, writer, clip_id, i, splits[i])
            done += ok
            failed += not ok
    finally:
        if scene is not None:
            scene.close()
    return {"clips": job.clips, "recorded": done, "failed": failed, "skipped": skipped, "out": str(job.out)}


def _record_expert_clip(
    job: ExpertJob, scene: Scene, writer: DatasetWriter, clip_id: str, index: int, split: str
) -> bool:
    rng = np.random.default_rng(np.random.SeedSequence([job.seed, index, 0xE4]))
    world, crowd = scene.world, scene.crowd
    scenario = job.scenarios[index % len(job.scenarios)]
    path = scene.planner.scenario(scenario, rng, walk_speed=job.speed_mps, crossing_arrival=job.crossing_arrival)
    crowd.reset()
    n_peds = int(rng.integers(job.pedestrians[0], job.pedestrians[1] + 1))
    crowd.spawn(rng, n_peds)
    crowd.spawn_along(rng, path, 25 if scenario == "crowd" else 4)
    follower = PathFollower(
        world,
        crowd,
        path,
        job.speed_mps,
        0.3,
        clearance=job.clearance_m,
        push_every_s=job.push_every_s,
        push_m=job.push_m,
        rng=rng,
    )
    gps = GpsModel(scene.cfg.gps, world.geo, rng)
    k = intrinsics_of(scene.cfg.camera)
    dt = 1.0 / job.fps
    every = int(round(job.fps / job.pose_hz))
    timeout = 60.0 + 3.0 * path.length / job.speed_mps
    pitch = math.radians(float(rng.uniform(-3.0, 2.0)))
    t_frames, frame_poses, pose_t, pose_rows, fixes = [], [], [], [], []
    video_rel = f"videos/{clip_id}.mp4"

    def views():
        i = 0
        while True:
            t = i * dt
            if i > 0:
                follower.plan(t)
                crowd.step(t, dt, rng)
                follower.update(dt)
            x, y = follower.pos
            shake = 0.003 * math.sin(2 * math.pi * 3.1 * t)
            pose = camera_pose(x, y, world.ground_z(x, y) + job.camera_height_m + shake, follower.heading, pitch)
            people = crowd.instances(world)
            fix = gps.update(t, follower.pos)
            if fix is not None:
                fixes.append(fix)
            pose_row = i % every == 0
            if pose_row:
                pose_t.append(t)
                pose_rows.append(pose)
            t_frames.append(t)
            frame_poses.append(pose)
            advance(1)
            yield View(t, pose, people, pose_row, np.array(follower.pos, dtype=np.float64))
            i += 1
            if (follower.done and (i - 1) % every == 0) or t > timeout:  # end on a pose row
                return

    with open_video(writer.root / video_rel, job.width, job.height, job.fps) as vw:
        rows = record_views(scene.renderer, scene.annotator, k, job.width, job.height, views(), vw)
    reached = follower.done
    rec = ClipRecord(
        id=clip_id,
        source=video_rel,
        t_start=0.0,
        t_end=round(t_frames[-1], 6),
        width=job.width,
        height=job.height,
        fps=float(job.fps),
        intrinsics=k,
        kind="expert",
        split=split,  # type: ignore[arg-type]
        status="ok" if reached else "failed",
        error=None if reached else f"the expert did not reach the target within {timeout:.0f} s",
        counts={"frames": len(t_frames), "poses": len(pose_t), "gps_fixes": len(fixes)},
    )
    if not reached:
        (writer.root / video_rel).unlink(missing_ok=True)
        writer.write_clip(rec)
        return False
    meta = {
        "producer": {"name": "citywalker.sim", "city_seed": scene.cfg.seed, "look": to_dict(scene.cfg.look)},
        "scenario": scenario,
        "route": [list(map(float, p)) for p in world.geo.to_latlon(path.waypoints())],
        "route_length": path.length,
        "camera_height_m": job.camera_height_m,
        "pushes": follower.pushes,
        "push_spans": [[round(a, 3), round(b, 3)] for a, b in follower.push_spans],
        "red_waits": [[round(a, 3), round(b, 3)] for a, b in follower.red_waits],
        "segments": [{"start": 0, "stop": len(pose_t), "end_reason": "end"}],
    }
    writer.write_clip(
        rec,
        poses=Trajectory(np.array(pose_t), np.array(pose_rows)),
        meta=meta,
        gt=Trajectory(np.array(t_frames), np.array(frame_poses)),
        extra_files={"gps": gps_csv(fixes), "annotations": "".join(json.dumps(r) + "\n" for r in rows)},
    )
    return True
