"""The `features` job: every pose row of every ok clip encoded once by a frozen encoder, into the feature cache.

Where the features go and how they are named is `citywalker.dataset.feature_cache`. Each clip's file is renamed
into place when whole, so an interrupted run resumes with the clips that are missing; one bad clip is reported and
the others finish. `engine="ray"` encodes one clip per Ray task (extra `ray`), each worker building its own encoder.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from citywalker.dataset.feature_cache import (
    cache_dir,
    clip_done,
    encoder_record,
    write_clip_features,
    write_encoder_json,
)
from citywalker.dataset.format import Dataset, DatasetError
from citywalker.dataset.frames import read_frames
from citywalker.errors import MissingDependencyError
from citywalker.models.encoders import FrameEncoder, build_encoder


@dataclass
class CacheSummary:
    """What one run of the cache did. `seconds`: wall time of the run; `encode_seconds`: decoding + encoding
    only (frames/s is over that, without building the encoder or starting Ray)."""

    key: str
    directory: Path
    encoded: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)
    frames: int = 0
    seconds: float = 0.0
    encode_seconds: float = 0.0

    @property
    def frames_per_s(self) -> float:
        return self.frames / self.encode_seconds if self.encode_seconds > 0 else 0.0

    def line(self) -> str:
        return (
            f"features: {len(self.encoded)} clips encoded, {len(self.skipped)} already done, {len(self.failed)} "
            f"failed; {self.frames} frames at {self.frames_per_s:.1f} frames/s → {self.directory} "
            f"({self.seconds:.1f} s)"
        )


def encode_clip(
    dataset: Dataset,
    clip_id: str,
    encoder: FrameEncoder,
    batch_size: int = 16,
    on_frames: Callable[[int], None] | None = None,
) -> np.ndarray:
    """Encode the frames at every pose time of a clip → float16 (T, D). Frames are streamed in batches."""
    times = dataset.poses(clip_id).t
    out = np.empty((len(times), encoder.dim), dtype=np.float16)
    batch: list[np.ndarray] = []
    done = 0

    def flush() -> None:
        nonlocal done, batch
        x = torch.from_numpy(np.stack(batch)).permute(0, 3, 1, 2).float().div_(255.0)
        out[done : done + len(batch)] = encoder(x).cpu().numpy().astype(np.float16)
        done += len(batch)
        if on_frames:
            on_frames(len(batch))
        batch = []

    for frame in read_frames(dataset.source_path(clip_id), times):
        batch.append(frame)
        if len(batch) == batch_size:
            flush()
    if batch:
        flush()
    if done != len(times):
        raise DatasetError(f"{dataset.source_path(clip_id)}: decoded {done} frames for {len(times)} pose rows")
    return out


def cache_features(
    dataset: Dataset | str | Path,
    encoder: str,
    encoder_kwargs: dict[str, Any] | None = None,
    batch_size: int = 16,
    engine: str = "local",
    address: str | None = None,
    clips: list[str] | None = None,
    progress: bool = True,
) -> CacheSummary:
    """Encode every pose row of the dataset's ok clips (or `clips`) with the encoder named `encoder`.

    Resumable: clips whose file is whole are skipped. `engine="ray"` encodes one clip per Ray task (extra
    `ray`; `address` joins an existing cluster), each worker building its own encoder.
    """
    if engine not in ("local", "ray"):
        raise ValueError(f"engine must be 'local' or 'ray', got {engine!r}")
    if engine == "ray":
        _require_ray()
    ds = dataset if isinstance(dataset, Dataset) else Dataset(dataset)
    kwargs = dict(encoder_kwargs or {})
    t0 = time.perf_counter()
    enc = build_encoder(encoder, **kwargs)
    record = encoder_record(enc)
    summary = CacheSummary(key=enc.key, directory=cache_dir(ds, enc.key))
    write_encoder_json(ds, record)
    ids = clips if clips is not None else [r.id for r in ds.records(status="ok")]
    todo: list[tuple[str, int]] = []
    for cid in sorted(ids):
        n = len(ds.poses(cid))
        if clip_done(ds, enc.key, cid, n):
            summary.skipped.append(cid)
        else:
            todo.append((cid, n))
    t1 = time.perf_counter()
    if engine != "ray":
        _run_local(ds, enc, todo, batch_size, summary, progress)
    else:
        del enc
        _run_ray(ds, encoder, kwargs, todo, batch_size, summary, progress, address)
    summary.encode_seconds = time.perf_counter() - t1
    summary.seconds = time.perf_counter() - t0
    return summary


def _run_local(ds, enc, todo, batch_size, summary, progress) -> None:
    from tqdm import tqdm

    with tqdm(total=sum(n for _, n in todo), unit="frame", desc="features", disable=not progress) as bar:
        for cid, n in todo:
            bar.set_postfix_str(cid)
            try:
                feats = encode_clip(ds, cid, enc, batch_size, on_frames=bar.update)
                write_clip_features(ds, enc.key, cid, feats)
            except Exception as e:  # one bad clip must not stop the others; the summary names it
                summary.failed[cid] = " ".join(str(e).split()) or type(e).__name__
                continue
            summary.encoded.append(cid)
            summary.frames += n


def _require_ray():
    try:
        import ray
    except ModuleNotFoundError:
        raise MissingDependencyError("engine 'ray' needs Ray: pip install 'citywalker[ray]'") from None
    return ray


def _run_ray(ds, name, kwargs, todo, batch_size, summary, progress, address) -> None:
    from tqdm import tqdm

    ray = _require_ray()

    @ray.remote
    def work(root: str, cid: str) -> tuple[str, int, str | None]:
        d = Dataset(root)
        e = build_encoder(name, **kwargs)
        try:
            write_clip_features(d, e.key, cid, encode_clip(d, cid, e, batch_size))
        except Exception as err:  # reported back to the driver, which records it
            return cid, 0, " ".join(str(err).split()) or type(err).__name__
        return cid, len(d.poses(cid)), None

    if not ray.is_initialized():
        ray.init(address=address, ignore_reinit_error=True, log_to_driver=False)
    pending = [work.remote(str(ds.root), cid) for cid, _ in todo]
    with tqdm(total=len(pending), unit="clip", desc="features", disable=not progress) as bar:
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            cid, n, err = ray.get(ready[0])
            if err is None:
                summary.encoded.append(cid)
                summary.frames += n
            else:
                summary.failed[cid] = err
            bar.update(1)
