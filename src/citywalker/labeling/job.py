"""The `label` job: plan clips, label them in parallel (process pool or Ray), write them resumably.

Safety: only this (parent) process writes the dataset. Each finished clip's files are renamed into place and its
record written last (`DatasetWriter`), so Ctrl-C, a kill or a crash leaves whole clips and nothing that looks
whole but is not; a re-run skips done clips. Workers exit when the parent dies.
"""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from citywalker.camera import Intrinsics
from citywalker.config import ConfigError, to_dict
from citywalker.dataset.format import DatasetError, DatasetInfo, DatasetWriter
from citywalker.errors import MissingDependencyError
from citywalker.labeling.plan import ClipTask, plan_clips
from citywalker.labeling.worker import ClipOutcome, LabelSettings, label_clip
from citywalker.odometry import build_backend
from citywalker.provenance import Identity, claim


@dataclass
class LabelConfig:
    """Settings of a labelling job (saved in dataset.json).

    Attributes:
        vo: VO backend name (`citywalker.odometry.backend_names()`).
        vo_params: backend parameters (e.g. for `import`: path, time_unit).
        pose_rate_hz: frames sampled per second of video; one pose row per sampled frame.
        label_rate_hz: rate of training labels (recorded for the later stages).
        clip_seconds: clip length.
        min_clip_seconds: a last piece shorter than this joins the clip before it.
        intrinsics: fx, fy, cx, cy in source pixels for every input, optionally followed by the radial distortion
            k1 [k2 [k3]], or None (sidecar/calibration, else default).
        calibrate: estimate the camera from the images: "auto" what the source does not state (the focal length
            without a calibration file or flag, the radial distortion unless one states it), "always" all of it
            (the given values as the start), "never" nothing (given or default values as they are).
        kind: web | expert | sim, recorded per clip.
        workers: processes; 0 means one per CPU core.
        engine: local (process pool) or ray.
        ray_address: Ray cluster address (None starts a local Ray).
        retry_failed: redo clips recorded as failed.
    """

    vo: str = "opencv"
    vo_params: dict[str, Any] = field(default_factory=dict)
    pose_rate_hz: float = 5.0
    label_rate_hz: float = 1.0
    clip_seconds: float = 120.0
    min_clip_seconds: float = 5.0
    intrinsics: list[float] | None = None
    calibrate: Literal["auto", "always", "never"] = "auto"
    kind: Literal["web", "expert", "sim"] = "web"
    workers: int = 0
    engine: Literal["local", "ray"] = "local"
    ray_address: str | None = None
    retry_failed: bool = False

    def validate(self) -> None:
        if self.pose_rate_hz <= 0 or self.clip_seconds <= 0:
            raise ConfigError("pose_rate_hz and clip_seconds must be positive")
        if self.intrinsics is not None and not 4 <= len(self.intrinsics) <= 7:
            raise ConfigError("intrinsics must be fx fy cx cy (pixels), optionally followed by k1 [k2 [k3]]")


@dataclass
class JobSummary:
    """What a job did; `line()` is the closing summary."""

    out: Path
    planned: int
    skipped: int
    ok: int = 0
    failed: int = 0
    failed_earlier: int = 0
    video_s: float = 0.0
    frames: int = 0
    wall_s: float = 0.0
    workers: int = 1
    failures: list[tuple[str, str]] = field(default_factory=list)

    @property
    def realtime_factor(self) -> float:
        return self.video_s / self.wall_s if self.wall_s > 0 else 0.0

    @property
    def any_failed(self) -> bool:
        return self.failed + self.failed_earlier > 0

    def line(self) -> str:
        rt = self.realtime_factor
        earlier = f", {self.failed_earlier} failed earlier" if self.failed_earlier else ""
        return (
            f"labelled {self.ok} clips ok, {self.failed} failed{earlier}, {self.skipped} already done; "
            f"{self.video_s / 3600:.3f} h of video in {_fmt_s(self.wall_s)} "
            f"({rt:.1f}× real time, {rt / max(self.workers, 1):.1f}× per worker) → {self.out}"
        )


def label_identity(cfg: LabelConfig, backend_params: dict[str, Any]) -> Identity:
    """What makes a dataset's labels: the VO backend and its resolved parameters, the rates, the clip cutting,
    the camera given and what of it is estimated (how many workers ran it does not matter)."""
    keep = (
        "vo",
        "pose_rate_hz",
        "label_rate_hz",
        "clip_seconds",
        "min_clip_seconds",
        "intrinsics",
        "calibrate",
        "kind",
    )
    settings = {k: getattr(cfg, k) for k in keep} | {"vo_params": backend_params}
    return Identity("labelling", to_dict(settings))


def run_label_job(
    inputs: list[str | Path],
    out: str | Path,
    config: LabelConfig | None = None,
    progress: bool = True,
    on_outcome: Callable[[ClipOutcome], None] | None = None,
) -> JobSummary:
    """Label `inputs` (videos and image folders) into the dataset at `out`; see the module docstring."""
    import time

    cfg = config or LabelConfig()
    cfg.validate()
    t0 = time.perf_counter()
    backend = build_backend(cfg.vo, **cfg.vo_params)  # fail early (unknown name, missing extra) before any work
    claim(Path(out) / "identity.json", label_identity(cfg, backend.params()), "use another --out for other settings")
    info = DatasetInfo(kind=cfg.kind, pose_rate_hz=cfg.pose_rate_hz, label_rate_hz=cfg.label_rate_hz)
    info.config = {"label": to_dict(cfg)}
    writer = DatasetWriter(out, info)
    if abs(writer.info.pose_rate_hz - cfg.pose_rate_hz) > 1e-9:
        raise DatasetError(
            f"{out}: labelled at {writer.info.pose_rate_hz:g} Hz poses; this job asks {cfg.pose_rate_hz:g} Hz "
            "(use another --out, or the same --pose-rate)"
        )
    tasks = plan_clips(inputs, cfg.clip_seconds, cfg.min_clip_seconds)
    todo, skipped, failed_earlier = [], 0, 0
    for task in tasks:
        rec = writer.record(task.id)
        if writer.is_done(task.id) and not (cfg.retry_failed and rec is not None and rec.status == "failed"):
            skipped += 1
            failed_earlier += rec is not None and rec.status == "failed"
        else:
            todo.append(task)
    workers = cfg.workers or os.cpu_count() or 1
    workers = max(1, min(workers, len(todo))) if todo else 1
    summary = JobSummary(Path(out), len(tasks), skipped, failed_earlier=failed_earlier, workers=workers)
    k = Intrinsics(*cfg.intrinsics) if cfg.intrinsics else None
    settings = LabelSettings(
        cfg.vo, dict(cfg.vo_params), cfg.pose_rate_hz, k, cfg.kind, cfg.calibrate, bool(k and len(cfg.intrinsics) > 4)
    )
    bar = _progress(len(todo), progress)
    try:
        with _sigterm_as_interrupt():
            engine = _ray_engine if cfg.engine == "ray" else _local_engine
            for outcome in engine(todo, settings, workers, cfg.ray_address):
                writer.write_clip(outcome.record, outcome.poses, outcome.meta)
                if outcome.record.status == "ok":
                    summary.ok += 1
                else:
                    summary.failed += 1
                    summary.failures.append((outcome.record.id, outcome.record.error or ""))
                summary.video_s += outcome.record.t_end - outcome.record.t_start
                summary.frames += outcome.frames
                if on_outcome:
                    on_outcome(outcome)
                if bar is not None:
                    el = time.perf_counter() - t0
                    bar.set_postfix_str(f"{summary.frames / max(el, 1e-9):.0f} frames/s, {summary.failed} failed")
                    bar.update(1)
    finally:
        if bar is not None:
            bar.close()
        summary.wall_s = time.perf_counter() - t0
    return summary


# ---------------------------------------------------------------------------------------------- engines


def _local_engine(tasks: list[ClipTask], s: LabelSettings, workers: int, _address) -> Iterator[ClipOutcome]:
    """Process pool; results come back in completion order. One worker runs in this process (no pool)."""
    if workers <= 1:
        for task in tasks:
            yield label_clip(task, s)
        return
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    ctx = mp.get_context("spawn")
    pool = ProcessPoolExecutor(workers, mp_context=ctx, initializer=_worker_init, initargs=(os.getpid(),))
    pending = set()
    queue = list(reversed(tasks))
    try:
        while queue or pending:
            while queue and len(pending) < 2 * workers:  # bounded: never a whole job's futures at once
                pending.add(pool.submit(label_clip, queue.pop(), s))
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in done:
                yield f.result()
    finally:
        for f in pending:
            f.cancel()
        _kill_pool(pool)


def _ray_engine(tasks: list[ClipTask], s: LabelSettings, workers: int, address: str | None) -> Iterator[ClipOutcome]:
    try:
        import ray
    except ModuleNotFoundError:
        raise MissingDependencyError("--engine ray needs Ray: pip install citywalker[ray]") from None
    started = not ray.is_initialized()
    if started:
        ray.init(address=address, num_cpus=None if address else workers, include_dashboard=False)
    remote = ray.remote(num_cpus=1)(label_clip)
    pending = []
    queue = list(reversed(tasks))
    try:
        while queue or pending:
            while queue and len(pending) < 2 * workers:
                pending.append(remote.remote(queue.pop(), s))
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                yield ray.get(ref)
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
        if started:
            ray.shutdown()


def _worker_init(parent_pid: int) -> None:
    """Workers ignore Ctrl-C (the parent decides) and exit if the parent disappears."""
    import threading
    import time

    signal.signal(signal.SIGINT, signal.SIG_IGN)

    def watch() -> None:
        while True:
            time.sleep(1.0)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


def _kill_pool(pool) -> None:
    procs = list(getattr(pool, "_processes", {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(timeout=5)


class _sigterm_as_interrupt:
    """Treat SIGTERM like Ctrl-C while the job runs, so `kill` also stops cleanly between clips."""

    def __enter__(self):
        self.prev = None
        if sys.platform != "win32":
            try:
                self.prev = signal.signal(signal.SIGTERM, self._handler)
            except ValueError:  # not the main thread
                self.prev = None
        return self

    @staticmethod
    def _handler(signum, frame):
        raise KeyboardInterrupt

    def __exit__(self, *exc):
        if self.prev is not None:
            signal.signal(signal.SIGTERM, self.prev)
        return False


def _progress(total: int, enabled: bool):
    if not enabled or total == 0:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="clip", desc="label", dynamic_ncols=True, file=sys.stderr)


def _fmt_s(s: float) -> str:
    return f"{s:.1f} s" if s < 120 else f"{s / 60:.1f} min" if s < 7200 else f"{s / 3600:.2f} h"
