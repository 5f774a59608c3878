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
    """N stored samples. Array contracts (agent frame: x right, y forward; step units unless said; C = context,
    H = horizon, 5 and 5 by default):

    clip_ids (N,) str; t (N,) source seconds of the current frame;
    obs_rows (N, C) / future_rows (N, H) int pose-row indices of frames t−C+1..t and t+1..t+H (feature rows);
    obs_times (N, C) source seconds of the past frames (for decoding pixels);
    coords (N, C + 1, 2) float32: C past positions (last = (0, 0)) and the target;
    waypoints (N, H, 2) float32: ground-truth future positions; arrival (N,) float32 0/1;
    step_length (N,) metres (or VO units for web clips) per step: multiply step units by it to get metres;
    flags (N, 6) bool in SCENARIOS order, or None until labelled; flag_source names the labeller;
    target_rows (N,) int pose row of the target's frame (the goal image of GNM / ViNT / NoMaD), or None in sets
    drawn before it was stored.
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
    target_rows: np.ndarray | None = None

    def __post_init__(self) -> None:
        n, c, h = len(self.clip_ids), self.context, self.horizon
        shapes = {
            "t": (n,),
            "obs_rows": (n, c),
            "future_rows": (n, h),
            "obs_times": (n, c),
            "coords": (n, c + 1, 2),
            "waypoints": (n, h, 2),
            "arrival": (n,),
            "step_length": (n,),
        }
        for name, shape in shapes.items():
            arr = np.asarray(getattr(self, name))
            if arr.shape != shape:
                raise ValueError(f"EvalSet.{name}: expected shape {shape}, got {arr.shape}")
        if self.target_rows is not None and np.asarray(self.target_rows).shape != (n,):
            raise ValueError(f"EvalSet.target_rows: expected shape {(n,)}, got {np.shape(self.target_rows)}")
        if self.flags is not None and np.asarray(self.flags).shape != (n, len(SCENARIOS)):
            raise ValueError(f"EvalSet.flags: expected shape {(n, len(SCENARIOS))}, got {np.shape(self.flags)}")

    def __len__(self) -> int:
        return len(self.clip_ids)

    @property
    def context(self) -> int:
        """C: past positions and frames per sample."""
        return int(np.shape(self.obs_rows)[1]) if np.ndim(self.obs_rows) == 2 else 0

    @property
    def horizon(self) -> int:
        """H: ground-truth waypoints per sample."""
        return int(np.shape(self.waypoints)[1]) if np.ndim(self.waypoints) == 3 else 0

    def metres(self, steps: np.ndarray) -> np.ndarray:
        """Step-unit points (N, K, 2) → metres, using each sample's step length."""
        return np.asarray(steps) * self.step_length[:, None, None]

    def save(self, path: str | Path) -> None:
        arrays = {name: np.asarray(getattr(self, name)) for name in SAMPLE_ARRAYS}
        arrays["clip_ids"] = arrays["clip_ids"].astype(str)
        if self.flags is not None:
            arrays["flags"] = np.asarray(self.flags, dtype=bool)
        if self.target_rows is not None:
            arrays["target_rows"] = np.asarray(self.target_rows, dtype=np.int64)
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
        rows = None if self.target_rows is None else np.asarray(self.target_rows)[mask]
        return EvalSet(**take, flags=flags, flag_source=self.flag_source, info=dict(self.info), target_rows=rows)


def eval_set_path(root: str | Path, split: str) -> Path:
    return Path(root) / "eval" / f"{split}.npz"
