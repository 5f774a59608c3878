"""Frames of a clip by pose row, decoded through `citywalker.video` (the one place that maps times to frames)."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from typing import Any

import numpy as np
import torch

from citywalker.dataset.format import Dataset


def read_frames(source: Any, times: Iterable[float], size: tuple[int, int] | None = None) -> Iterator[np.ndarray]:
    """RGB uint8 (H, W, 3) frames shown at `times` (non-decreasing source seconds); `size` = (width, height)."""
    from citywalker.video import read_frames_at

    for _, frame in read_frames_at(source, [float(t) for t in times], size=size):
        yield frame


class FrameReader:
    """Decodes a dataset's frames at pose rows; each clip's source is probed and its pose times read once."""

    def __init__(self, dataset: Dataset, size: tuple[int, int] | None = None):
        self.dataset, self.size = dataset, size
        self._sources: dict[str, Any] = {}
        self._times: dict[str, np.ndarray] = {}

    def times(self, clip_id: str) -> np.ndarray:
        if clip_id not in self._times:
            self._times[clip_id] = self.dataset.poses(clip_id).t
        return self._times[clip_id]

    def source(self, clip_id: str) -> Any:
        if clip_id not in self._sources:
            from citywalker.video import probe

            self._sources[clip_id] = probe(self.dataset.source_path(clip_id))
        return self._sources[clip_id]

    def rows(self, clip_id: str, rows: np.ndarray) -> torch.Tensor:
        """(K,) increasing pose rows → (K, 3, H, W) float32 RGB in [0, 1]."""
        frames = np.stack(list(read_frames(self.source(clip_id), self.times(clip_id)[rows], self.size)))
        return torch.from_numpy(frames).permute(0, 3, 1, 2).float().div_(255.0)
