"""Evaluation sets: samples drawn once with a seed and stored, so every evaluation of a checkpoint is comparable.

The reference implementation redrew targets and input noise at every validation and test pass, so its scores
moved with the random seed; here `eval/<split>.npz` fixes them. Scenario flags are added later by
`citywalker scenarios` (with the name of the labeller that made them).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from citywalker.atomic import atomic_path

SCENARIOS = ("Turn", "Crossing", "Detour", "Proximity", "Crowd", "Other")
# the per-sample arrays every EvalSet holds (flags are optional and handled apart)
SAMPLE_ARRAYS = (
    "clip_ids",
    "t",
    "obs_rows",
    "future_rows",
    "obs_times",
    "coords",
    "waypoints",
    "arrival",
    "step_length",
)


@dataclass
class EvalSet:
    """N stored samples. Array contracts (agent frame: x right, y forward; step units unless said):

    clip_ids (N,) str; t (N,) source seconds of the current frame;
    obs_rows / future_rows (N, 5) int pose-row indices of frames t−4..t and t+1..t+5 (feature rows);
    obs_times (N, 5) source seconds of the past frames (for decoding pixels);
    coords (N, 6, 2) float32: 5 past positions (last = (0, 0)) and the target;
    waypoints (N, 5, 2) float32: ground-truth future positions; arrival (N,) float32 0/1;
    step_length (N,) metres (or VO units for web clips) per step: multiply step units by it to get metres;
    flags (N, 6) bool in SCENARIOS order, or None until labelled; flag_source names the labeller.
    """

    clip_ids: np.ndarray
    t: np.ndarray
    obs_rows: np.ndarray
    future_rows: np.ndarray
    obs_times: np.ndarray
    coords: np.ndarray
    waypoints: np.ndarray
    arrival: np.ndarray
    step_length: np.ndarray
    flags: np.ndarray | None = None
    flag_source: str | None = None
    info: dict[str, Any] = field(default_factory=dict)  # seed, sample config, dataset root, split

    def __post_init__(self) -> None:
        n = len(self.clip_ids)
        shapes = {
            "t": (n,),
            "obs_rows": (n, 5),
            "future_rows": (n, 5),
            "obs_times": (n, 5),
            "coords": (n, 6, 2),
            "waypoints": (n, 5, 2),
            "arrival": (n,),
            "step_length": (n,),
        }
        for name, shape in shapes.items():
            arr = np.asarray(getattr(self, name))
            if arr.shape != shape:
                raise ValueError(f"EvalSet.{name}: expected shape {shape}, got {arr.shape}")
        if self.flags is not None and np.asarray(self.flags).shape != (n, len(SCENARIOS)):
            raise ValueError(f"EvalSet.flags: expected shape {(n, len(SCENARIOS))}, got {np.shape(self.flags)}")

    def __len__(self) -> int:
        return len(self.clip_ids)

    def metres(self, steps: np.ndarray) -> np.ndarray:
        """Step-unit points (N, K, 2) → metres, using each sample's step length."""
        return np.asarray(steps) * self.step_length[:, None, None]

    def save(self, path: str | Path) -> None:
        arrays = {name: np.asarray(getattr(self, name)) for name in SAMPLE_ARRAYS}
        arrays["clip_ids"] = arrays["clip_ids"].astype(str)
        if self.flags is not None:
            arrays["flags"] = np.asarray(self.flags, dtype=bool)
        arrays["meta"] = np.array(json.dumps({"flag_source": self.flag_source, "info": self.info}))
        with atomic_path(path) as tmp:
            np.savez(tmp, **arrays)

    @classmethod
    def load(cls, path: str | Path) -> EvalSet:
        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(f"{path}: no evaluation set (build it with the dataset's sample builder)")
        try:
            z = np.load(path, allow_pickle=False)
            meta = json.loads(str(z["meta"]))
            kwargs = {k: z[k] for k in z.files if k not in ("meta",)}
        except (OSError, ValueError, KeyError) as e:
            raise ValueError(f"{path}: not a citywalker evaluation set: {e}") from e
        return cls(**kwargs, flag_source=meta.get("flag_source"), info=meta.get("info", {}))

    def subset(self, mask: np.ndarray) -> EvalSet:
        take = {name: np.asarray(getattr(self, name))[mask] for name in SAMPLE_ARRAYS}
        flags = None if self.flags is None else np.asarray(self.flags)[mask]
        return EvalSet(**take, flags=flags, flag_source=self.flag_source, info=dict(self.info))


def eval_set_path(root: str | Path, split: str) -> Path:
    return Path(root) / "eval" / f"{split}.npz"
