"""The recording loop: render, annotate and encode a stream of views with the stages overlapped.

Per frame i the loop queues frame i's draws (`Renderer.submit`), and while the rasteriser threads fill its pixels
it annotates frame i − 1 and asks the caller's view generator for frame i + 1 (the simulation step); then it
reads frame i's pixels and depth and hands the pixels to the encoder thread (`VideoWriter`). Every stage sees
the same inputs in the same order as a plain render → annotate → encode loop, so the outputs are identical.

`record_video` records a whole video that way in segments of `segment_frames` frames, each encoded on its own
(starting on a key frame) and joined without re-encoding (`video_out.join_segments`). The segments can be drawn
by several render processes at once: the caller steps the simulation once, in order, and hands each segment's
views to whichever process is free; each process rebuilds the city from its `SimConfig` (bit for bit) and
returns the segment's video and annotation rows. A segment's bytes depend only on its views, so the video, rows
and frames are the same for any number of processes.
"""

from __future__ import annotations

import itertools
import multiprocessing as mp
import os
import queue
import tempfile
import traceback
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from citywalker.camera import Intrinsics
from citywalker.sim.annotate import Annotator, WindowDepth
from citywalker.sim.camera import intrinsics_of
from citywalker.sim.config import SimConfig
from citywalker.sim.renderer import PedestrianInstances, Renderer
from citywalker.sim.video_out import VideoWriter, join_segments

RASTER_THREADS = 0
"""llvmpipe rasteriser threads per render process (LP_NUM_THREADS, unless set): 0 rasterises on the process's
own thread, which costs the least CPU (no hand-over between threads); the other render processes fill the other
cores."""


@dataclass
class View:
    """One frame to record: time t (seconds), camera-to-world `pose` (4×4, OpenCV axes), the pedestrians' render
    state, and whether it gets an annotation row (with `agent_xy`, the walker's or robot's ground position)."""

    t: float
    pose: np.ndarray
    people: PedestrianInstances | None
    annotate: bool = True
    agent_xy: np.ndarray | None = None
    exposure: list[np.ndarray] | None = None
    """more camera-to-world poses during the frame's exposure (motion blur): the frame is the mean of the
    views from `pose` and these; annotations and depth are `pose`'s"""


def record_views(
    renderer: Renderer,
    annotator: Annotator,
    k: Intrinsics,
    width: int,
    height: int,
    views: Iterable[View],
    writer: VideoWriter,
) -> list[dict[str, Any]]:
    """Render every view into `writer`; returns the annotation rows of the views that asked for one, in order.

    `views` may be a generator that steps a simulation: it is advanced while the previous frame rasterises.
    """
    rows: list[dict[str, Any]] = []
    it = iter(views)
    view = next(it, None)
    pending: tuple[View, WindowDepth] | None = None
    while view is not None:
        renderer.submit(view.pose, k, width, height, view.t, view.people)
        if pending is not None:
            rows.append(_annotate(annotator, k, width, height, *pending))
            pending = None
        upcoming = next(it, None)
        frame = renderer.read()
        if view.annotate:
            pending = (view, WindowDepth(renderer.depth_window()))
        if view.exposure:
            acc = frame.astype(np.float32)
            for p in view.exposure:
                acc += renderer.render(p, k, width, height, view.t, view.people)
            frame = np.round(acc / (1 + len(view.exposure))).astype(np.uint8)
        writer.write(frame)
        view = upcoming
    if pending is not None:
        rows.append(_annotate(annotator, k, width, height, *pending))
    return rows


def _annotate(annotator: Annotator, k: Intrinsics, width: int, height: int, view: View, depth: WindowDepth):
    return annotator.frame(view.t, view.pose, k, width, height, view.people, depth, view.agent_xy)


@dataclass(frozen=True)
class VideoSpec:
    """What a render process needs besides the views: the city's config (`cfg.camera` sets the frame size and
    intrinsics), the frame rate and the encoder settings."""

    cfg: SimConfig
    fps: int
    crf: int = 23
    preset: str = "superfast"


def _draw_segment(renderer: Renderer, annotator: Annotator, spec: VideoSpec, views: Iterable[View], path: Path):
    cam = spec.cfg.camera
    writer = VideoWriter(path, cam.width, cam.height, spec.fps, crf=spec.crf, preset=spec.preset)
    try:
        return record_views(renderer, annotator, intrinsics_of(cam), cam.width, cam.height, views, writer)
    finally:
        writer.close()


def _render_process(spec: VideoSpec, folder: Path, tasks, results) -> None:
    """A render process: builds the city's renderer, then draws the segments it is handed until it gets None."""
    os.environ.setdefault("LP_NUM_THREADS", str(RASTER_THREADS))  # read once, when the first context is made
    try:
        from citywalker.sim.textures import load as load_textures
        from citywalker.sim.world import World

        world = World.generate(spec.cfg.city, spec.cfg.seed)
        renderer = Renderer(world, spec.cfg.look, load_textures(spec.cfg.look.textures, spec.cfg.seed))
        annotator = Annotator(world)
        try:
            while (task := tasks.get()) is not None:
                index, views = task
                results.put((index, _draw_segment(renderer, annotator, spec, views, folder / f"{index:06d}.mp4")))
        finally:
            renderer.release()
    except BaseException:  # noqa: BLE001 - reported to the parent, which raises it
        results.put((-1, traceback.format_exc()))


class _Pool:
    """Up to `processes` render processes fed through a bounded queue (the simulation runs at most a few segments
    ahead); one is started per segment handed out until there are `processes`, so a short video starts fewer."""

    def __init__(self, spec: VideoSpec, folder: Path, processes: int):
        self.ctx = mp.get_context("spawn")  # a fresh interpreter: no OpenGL or thread state inherited
        self.args = (spec, folder)
        self.n = processes
        self.tasks = self.ctx.Queue(maxsize=processes)
        self.results = self.ctx.Queue()
        self.procs: list[Any] = []
        self.rows: dict[int, list[dict[str, Any]]] = {}

    def _take(self, index: int, got: Any) -> None:
        if index < 0:
            raise RuntimeError(f"a render process failed:\n{got}")
        self.rows[index] = got

    def _check(self) -> None:
        while True:
            try:
                self._take(*self.results.get_nowait())
            except queue.Empty:
                break
        dead = [p.exitcode for p in self.procs if p.exitcode not in (None, 0)]
        if dead:
            raise RuntimeError(f"a render process died (exit code {dead[0]})")

    def put(self, task) -> None:
        if task is not None and len(self.procs) < self.n:
            p = self.ctx.Process(target=_render_process, args=(*self.args, self.tasks, self.results), daemon=True)
            p.start()
            self.procs.append(p)
        while True:
            try:
                self.tasks.put(task, timeout=0.5)
                return
            except queue.Full:
                self._check()

    def wait(self, n: int) -> list[list[dict[str, Any]]]:
        """Stop the processes once they have drawn segments 0..n−1; returns their rows in order."""
        for _ in self.procs:
            self.put(None)
        while len(self.rows) < n:
            try:
                self._take(*self.results.get(timeout=0.5))
            except queue.Empty:
                self._check()
        for p in self.procs:
            p.join()
        return [self.rows[i] for i in range(n)]

    def close(self) -> None:
        for p in self.procs:
            if p.is_alive():
                p.kill()
            p.join()


def record_video(
    path: str | Path,
    spec: VideoSpec,
    views: Iterable[View],
    segment_frames: int,
    processes: int = 1,
    scene: tuple[Renderer, Annotator] | None = None,
) -> list[dict[str, Any]]:
    """Record `views` into the H.264 video `path` (atomically) in segments of `segment_frames` frames; returns
    the annotation rows of the views that asked for one, in order.

    processes = 1 draws in this process with `scene` (renderer and annotator of `spec.cfg`'s city); more start
    up to that many render processes (`scene` unused). `views` is consumed in order, once, in this process.
    """
    path = Path(path)
    if segment_frames < 1 or processes < 1:
        raise ValueError(f"{path}: segment_frames and processes must be ≥ 1")
    if processes == 1 and scene is None:
        raise ValueError(f"{path}: one process draws with the caller's renderer; pass scene=(renderer, annotator)")
    it = iter(views)
    path.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=path.parent, prefix=f".{path.stem}.segments") as tmp:
        folder = Path(tmp)
        parts: list[Path] = []
        rows: list[list[dict[str, Any]]] = []
        pool = _Pool(spec, folder, processes) if processes > 1 else None
        try:
            for index in itertools.count():
                segment = list(itertools.islice(it, segment_frames)) if pool else None
                if pool is not None:
                    if not segment:
                        break
                    pool.put((index, segment))
                else:
                    first = next(it, None)
                    if first is None:
                        break
                    chunk = itertools.chain([first], itertools.islice(it, segment_frames - 1))
                    assert scene is not None
                    rows.append(_draw_segment(*scene, spec, chunk, folder / f"{index:06d}.mp4"))
                parts.append(folder / f"{index:06d}.mp4")
            if pool is not None:
                rows = pool.wait(len(parts))
        finally:
            if pool is not None:
                pool.close()
        join_segments(parts, path)
    return [r for seg in rows for r in seg]
