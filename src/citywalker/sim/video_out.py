"""H.264 video writing with PyAV (libx264, yuv420p), atomically: the file appears under its name only when whole."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from fractions import Fraction
from pathlib import Path

import numpy as np

from citywalker.atomic import atomic_path


class VideoWriter:
    """Encode RGB uint8 frames (H, W, 3) at a constant rate; frame i has presentation time i / fps seconds."""

    def __init__(self, path: Path, width: int, height: int, fps: int, crf: int = 23, preset: str = "superfast"):
        import av

        if width % 2 or height % 2:
            raise ValueError(f"{path}: H.264 (yuv420p) needs even frame sizes, got {width}×{height}")
        self.container = av.open(str(path), mode="w")
        self.stream = self.container.add_stream("libx264", rate=fps)
        self.stream.width, self.stream.height = width, height
        self.stream.pix_fmt = "yuv420p"
        self.time_base = Fraction(1, fps)  # kept: the muxer replaces the stream's own time base when it starts
        self.stream.time_base = self.time_base
        self.stream.codec_context.time_base = self.time_base
        self.stream.options = {"crf": str(crf), "preset": preset, "g": str(2 * fps)}
        self.stream.codec_context.thread_count = 2
        self.frames = 0
        self._av = av

    def write(self, rgb: np.ndarray) -> None:
        frame = self._av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")
        frame.pts = self.frames
        frame.time_base = self.time_base
        for packet in self.stream.encode(frame):
            self.container.mux(packet)
        self.frames += 1

    def close(self) -> None:
        for packet in self.stream.encode():
            self.container.mux(packet)
        self.container.close()


@contextlib.contextmanager
def open_video(path: str | Path, width: int, height: int, fps: int, **kw) -> Iterator[VideoWriter]:
    """A `VideoWriter` on a temporary name, renamed onto `path` when the block finishes without error."""
    with atomic_path(path) as tmp:
        w = VideoWriter(tmp, width, height, fps, **kw)
        try:
            yield w
        finally:
            w.close()
