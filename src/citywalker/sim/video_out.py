"""H.264 video writing with PyAV (libx264, yuv420p), atomically: the file appears under its name only when whole.

Frames are encoded on the writer's own thread (PyAV converts and encodes without holding the GIL), so the
caller renders the next frame meanwhile; the bitstream is the same as encoding in the caller's thread.
`join_segments` puts videos encoded separately (each starting on a key frame, with the same encoder settings)
one after the other in one file without re-encoding: segments of one video can be encoded in parallel.
"""

from __future__ import annotations

import contextlib
import queue
import threading
from collections.abc import Iterator, Sequence
from fractions import Fraction
from pathlib import Path

import numpy as np

from citywalker.atomic import atomic_path

QUEUE_FRAMES = 8  # frames waiting for the encoder at most (640×360: under 6 MB)


class VideoWriter:
    """Encode RGB uint8 frames (H, W, 3) at a constant rate; frame i has presentation time i / fps seconds.

    `write` queues the frame and returns; the array is encoded later, so the caller must not change it
    afterwards. An encoder error is raised by the next `write` or by `close`.
    """

    def __init__(self, path: Path, width: int, height: int, fps: int, crf: int = 23, preset: str = "superfast"):
        import av

        if width % 2 or height % 2:
            raise ValueError(f"{path}: H.264 (yuv420p) needs even frame sizes, got {width}×{height}")
        self.path = path
        self.width, self.height = width, height
        self.container = av.open(str(path), mode="w")
        self.stream = self.container.add_stream("libx264", rate=fps)
        self.stream.width, self.stream.height = width, height
        self.stream.pix_fmt = "yuv420p"
        self.time_base = Fraction(1, fps)  # kept: the muxer replaces the stream's own time base when it starts
        self.stream.time_base = self.time_base
        self.stream.codec_context.time_base = self.time_base
        self.stream.options = {"crf": str(crf), "preset": preset, "g": str(2 * fps)}
        self.stream.codec_context.thread_count = 1  # on its own thread already; x264's threads cost more CPU
        self.frames = 0
        self._av = av
        self._queue: queue.Queue[np.ndarray | None] = queue.Queue(maxsize=QUEUE_FRAMES)
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="h264-encoder", daemon=True)
        self._thread.start()

    def write(self, rgb: np.ndarray) -> None:
        if self._error is not None:
            raise RuntimeError(f"{self.path}: encoding failed: {self._error}") from self._error
        if rgb.shape != (self.height, self.width, 3) or rgb.dtype != np.uint8:
            raise ValueError(
                f"{self.path}: expected ({self.height}, {self.width}, 3) uint8, got {rgb.shape} {rgb.dtype}"
            )
        self._queue.put(np.ascontiguousarray(rgb))
        self.frames += 1

    def _run(self) -> None:
        pts = 0
        while True:
            rgb = self._queue.get()
            if rgb is None:
                return
            if self._error is not None:
                continue  # keep draining so that `write` never blocks on a dead encoder
            try:
                frame = self._av.VideoFrame.from_ndarray(rgb, format="rgb24")
                frame.pts = pts
                frame.time_base = self.time_base
                for packet in self.stream.encode(frame):
                    self.container.mux(packet)
                pts += 1
            except BaseException as e:  # noqa: BLE001 - handed to the caller's thread
                self._error = e

    def close(self) -> None:
        self._queue.put(None)
        self._thread.join()
        try:
            if self._error is None:
                for packet in self.stream.encode():
                    self.container.mux(packet)
        finally:
            self.container.close()
        if self._error is not None:
            raise RuntimeError(f"{self.path}: encoding failed: {self._error}") from self._error


@contextlib.contextmanager
def open_video(path: str | Path, width: int, height: int, fps: int, **kw) -> Iterator[VideoWriter]:
    """A `VideoWriter` on a temporary name, renamed onto `path` when the block finishes without error."""
    with atomic_path(path) as tmp:
        w = VideoWriter(tmp, width, height, fps, **kw)
        try:
            yield w
        finally:
            w.close()


def join_segments(parts: Sequence[Path], path: str | Path) -> int:
    """Write the videos `parts` (made by `VideoWriter` with one frame rate and encoder settings) one after the
    other into `path`, atomically, copying their packets; frame j of part i keeps its place after all frames of
    the parts before. Returns the number of frames.

    Packets are not re-encoded, so every part must begin on a key frame (a new encoder does) and carry the same
    codec parameters (SPS/PPS); a part that does not is named in the error.
    """
    import av

    if not parts:
        raise ValueError(f"{path}: no video segments to join")
    frames = 0
    with atomic_path(path) as tmp:
        out = av.open(str(tmp), mode="w")
        try:
            ostream = None
            extradata = None
            for part in parts:
                with av.open(str(part)) as src:
                    s = src.streams.video[0]
                    if ostream is None:
                        ostream, extradata = out.add_stream_from_template(s), s.codec_context.extradata
                        fps = s.average_rate
                    elif s.codec_context.extradata != extradata or s.average_rate != fps:
                        raise ValueError(f"{part}: encoded with other settings than {parts[0]}; cannot join")
                    shift = None
                    n = 0
                    for packet in src.demux(s):
                        if packet.size == 0:
                            continue  # the demuxer's end marker
                        if shift is None:
                            if not packet.is_keyframe:
                                raise ValueError(f"{part}: does not begin on a key frame; cannot join")
                            shift = int(round(frames / fps / s.time_base))  # exact: time base 1/(k * fps)
                        packet.pts += shift
                        packet.dts += shift
                        packet.stream = ostream
                        out.mux(packet)
                        n += 1
                    frames += n
        finally:
            out.close()
    return frames
