"""The feature cache on disk: `features/<encoder key>/<clip>.npy` and its `encoder.json`.

`features/<encoder.key>/<clip>.npy` float16 [T, D] holds one row per row of `poses/<clip>.tum` (the frame shown
at that row's time); `features/<key>/encoder.json` describes the encoder (key, name, dim, `describe()`), so a
cache is never mistaken for another: the key hashes the weights and the preprocessing. Files are renamed into
place when whole. The job that fills the cache is `citywalker.features`; this module only reads and writes it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from citywalker import __version__
from citywalker.atomic import atomic_path, atomic_write_json
from citywalker.dataset.format import Dataset, DatasetError


def cache_dir(dataset: Dataset, key: str) -> Path:
    return dataset.root / "features" / key


def encoder_record(encoder: Any) -> dict[str, Any]:
    """The contents of `encoder.json` for a `FrameEncoder` (anything with key, name, dim and describe())."""
    return {
        "key": encoder.key,
        "name": encoder.name,
        "dim": int(encoder.dim),
        "describe": encoder.describe(),
        "creator": f"citywalker {__version__}",
    }


def clip_done(dataset: Dataset, key: str, clip_id: str, n_rows: int) -> bool:
    """A clip's features are done when the file exists and holds one row per pose row."""
    p = cache_dir(dataset, key) / f"{clip_id}.npy"
    if not p.exists():
        return False
    try:
        arr = np.load(p, mmap_mode="r")
    except (OSError, ValueError):
        return False
    return arr.ndim == 2 and arr.shape[0] == n_rows


def write_clip_features(dataset: Dataset, key: str, clip_id: str, feats: np.ndarray) -> None:
    with atomic_path(cache_dir(dataset, key) / f"{clip_id}.npy") as tmp:
        np.save(tmp, feats)


def write_encoder_json(dataset: Dataset, record: dict[str, Any]) -> None:
    """Write `encoder.json` of a cache (kept as it is when it already describes the same encoder)."""
    p = cache_dir(dataset, record["key"]) / "encoder.json"
    if p.exists():
        try:
            old = json.loads(p.read_text())
        except (OSError, json.JSONDecodeError):
            old = None
        if old is not None and old.get("describe") == record["describe"]:
            return
    atomic_write_json(p, record)


def resolve_feature_key(dataset: Dataset, name_or_key: str) -> str:
    """The cache key under `features/` for an encoder name (`efficientnet-lite0`) or a full key.

    A name matches the caches whose `encoder.json` has that name; several matches (e.g. two crops) need the key.
    """
    base = dataset.root / "features"
    if (base / name_or_key).is_dir():
        return name_or_key
    found = []
    for d in sorted(base.glob("*/encoder.json")) if base.is_dir() else []:
        try:
            if json.loads(d.read_text()).get("name") == name_or_key:
                found.append(d.parent.name)
        except (OSError, json.JSONDecodeError):
            continue
    if len(found) == 1:
        return found[0]
    if not found:
        raise DatasetError(
            f"{base}: no features for {name_or_key!r} (run `citywalker features {dataset.root} --encoder NAME`)"
        )
    raise DatasetError(f"{base}: several caches for {name_or_key!r} ({', '.join(found)}); give the full key")


def feature_dim(dataset: Dataset, key: str) -> int:
    """Feature width D of a cache, from its `encoder.json`."""
    p = Path(dataset.root) / "features" / key / "encoder.json"
    try:
        return int(json.loads(p.read_text())["dim"])
    except (OSError, KeyError, ValueError) as e:
        raise DatasetError(f"{p}: cannot read the encoder description: {e}") from e
