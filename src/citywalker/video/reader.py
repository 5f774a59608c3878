"""Frames by timestamp, streamed: for each requested time, the frame on screen at that time.

The rule (one place, used by every stage): the frame shown at time t is the last frame whose presentation time
is ≤ t (+ `TIME_EPS`, so times rounded to microseconds in text files still find their frame). A frame stays on
screen until the next one; the last frame until the source's end. Requests are served in one forward pass with
one decoded frame held at a time, so memory does not grow with the video's length.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np

from citywalker.video.source import SourceInfo, VideoError, _one_line, probe

TIME_EPS = 1e-4  # seconds; far below any frame interval, far above text rounding (1e-6)
SEEK_MIN_S = 2.0  # a first request later than this after the start seeks instead of decoding from the start


def read_frames_at(
    source: str | Path | SourceInfo,
    times: Iterable[float],
    *,
    gray: bool = False,
    size: tuple[int, int] | None = None,
    threads: int = 0,
) -> Iterator[tuple[float, np.ndarray]]:
    """Yield `(t_actual, frame)` for each requested time: the frame displayed at that time.

    Args:
        source: video file, image folder, or the `SourceInfo` of a previous `probe`.
        times: seconds in the source (see `citywalker.video.source`), non-decreasing.
        gray: frames as (H, W) uint8 luma instead of (H, W, 3) uint8 RGB (cheaper, what VO needs).
        size: (width, height) to scale to, or None for the source size.
        threads: decoder threads; 0 lets FFmpeg choose, 1 suits one process per core.

    Yields:
        t_actual: presentation time (s) of the frame returned (≤ the requested time, except that a time
            between 0 and a late first frame gets that first frame); requests faster than the frame rate get
            the same frame (and the same t_actual) again.
        frame: RGB uint8 (H, W, 3), or uint8 (H, W) when `gray`.

    Raises:
        VideoError: unreadable source, a time before the first frame or after the end (e.g. a truncated file).
        ValueError: times that decrease.
    """
    info = source if isinstance(source, SourceInfo) else probe(source)
    if info.kind == "images":
        yield from _read_images(info, times, gray, size)
    else:
        yield from _read_video(info, times, gray, size, threads)


def sample_times(t_start: float, t_end: float, rate_hz: float) -> np.ndarray:
    """Times t_start + k / rate_hz in [t_start, t_end): the pose-rate grid (seconds)."""
    if rate_hz <= 0:
        raise ValueError(f"rate must be positive, got {rate_hz}")
    n = int(np.floor((t_end - t_start) * rate_hz - 1e-9)) + 1 if t_end > t_start else 0
    return t_start + np.arange(max(n, 0)) / rate_hz


def sample_frames(
    source: str | Path | SourceInfo,
    rate_hz: float,
    t_start: float | None = None,
    t_end: float | None = None,
    **kwargs,
) -> Iterator[tuple[float, np.ndarray]]:
    """Frames at the pose rate: the frames shown at `sample_times(t_start, t_end, rate_hz)`, each frame once.

    When the rate exceeds the source's frame rate a frame would be shown at several grid times; it is yielded
    only the first time, so `t_actual` increases strictly. Keyword arguments go to `read_frames_at`.
    """
    info = source if isinstance(source, SourceInfo) else probe(source)
    t0 = info.t_start if t_start is None else t_start
    t1 = info.t_end if t_end is None else t_end
    last = None
    for t, frame in read_frames_at(info, sample_times(t0, t1, rate_hz), **kwargs):
        if last is None or t > last:
            last = t
            yield t, frame


# ----------------------------------------------------------------------------------------------- helpers


def _checked_times(times: Iterable[float]) -> Iterator[float]:
    prev = -np.inf
    for t in times:
        t = float(t)
        if not np.isfinite(t):
            raise ValueError(f"requested time {t} is not finite")
        if t < prev:
            raise ValueError(f"requested times must not decrease ({t} after {prev})")
        prev = t
        yield t


def _resize(img: np.ndarray, size: tuple[int, int] | None) -> np.ndarray:
    if size is None or (img.shape[1], img.shape[0]) == tuple(size):
        return img
    import cv2

    return cv2.resize(img, tuple(size), interpolation=cv2.INTER_AREA)


def _read_images(info: SourceInfo, times: Iterable[float], gray: bool, size) -> Iterator[tuple[float, np.ndarray]]:
    import cv2

    assert info.times is not None and info.files is not None
    cache: tuple[int, np.ndarray] | None = None
    for t in _checked_times(times):
        if t > info.t_end + TIME_EPS:
            raise VideoError(f"{info.path}: no image at {t:.3f} s (the sequence ends at {info.t_end:.3f} s)")
        i = int(np.searchsorted(info.times, t + TIME_EPS, side="right")) - 1
        if i < 0:
            raise VideoError(f"{info.path}: {t:.3f} s is before the first image ({info.times[0]:.3f} s)")
        if cache is None or cache[0] != i:
            img = cv2.imread(str(info.files[i]), cv2.IMREAD_UNCHANGED)
            if img is None:
                raise VideoError(f"{info.files[i]}: unreadable image")
            if img.dtype != np.uint8:  # 16-bit PNGs
                img = (img / 257).astype(np.uint8) if img.dtype == np.uint16 else img.astype(np.uint8)
            if img.ndim == 2:
                img = img if gray else cv2.cvtColor(img, cv2.COLOR_GRAY2RGB)
            else:
                code = cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY
                if not gray:
                    code = cv2.COLOR_BGRA2RGB if img.shape[2] == 4 else cv2.COLOR_BGR2RGB
                img = cv2.cvtColor(img, code)
            cache = (i, _resize(img, size))
        yield float(info.times[i]), cache[1]


def _read_video(
    info: SourceInfo, times: Iterable[float], gray: bool, size, threads: int
) -> Iterator[tuple[float, np.ndarray]]:
    import av

    wanted = _checked_times(times)
    t_req = next(wanted, None)
    if t_req is None:
        return
    if t_req < -TIME_EPS:
        raise VideoError(f"{info.path}: {t_req:.3f} s is before the first frame (0 s)")
    try:
        container = av.open(str(info.path))
    except (av.FFmpegError, OSError) as e:
        raise VideoError(f"{info.path}: unreadable ({_one_line(e)})") from e
    with container:
        stream = container.streams.video[0]
        stream.codec_context.thread_type = "AUTO" if threads != 1 else "SLICE"
        stream.codec_context.thread_count = threads
        frames = _VideoFrames(container, stream, info)
        fmt = "gray" if gray else "rgb24"
        width, height = size if size is not None else (None, None)
        turns = info.rotation // 90
        if turns % 2 and size is not None:
            width, height = height, width  # the decoder scales the stored (sideways) frame

        def convert(frame) -> np.ndarray:
            img = frame.to_ndarray(format=fmt, width=width, height=height)
            return np.ascontiguousarray(np.rot90(img, turns)) if turns else img

        seek_to = t_req if t_req > SEEK_MIN_S else None
        held = frames.first(seek_to)  # (t, av frame) at or before t_req, or the first frame of the stream
        if held is None:
            raise VideoError(f"{info.path}: no decodable video frame")
        held_arr: np.ndarray | None = None
        nxt = frames.next()
        nominal = 1.0 / info.fps if info.fps > 0 else 0.0
        last_interval, max_interval = nominal, nominal
        while t_req is not None:
            # advance until the next frame is after t_req: then `held` is on screen at t_req
            while nxt is not None and nxt[0] <= t_req + TIME_EPS:
                last_interval = nxt[0] - held[0]
                max_interval = max(max_interval, last_interval)
                held, held_arr, nxt = nxt, None, frames.next()
            if nxt is None:
                # the last frame stays until the stated end, if decoding got there; else for one interval
                complete = held[0] + 2 * max_interval >= info.t_end
                end = info.t_end if complete else held[0] + last_interval
                if t_req > end + TIME_EPS:
                    raise VideoError(
                        f"{info.path}: no frame after {held[0]:.3f} s but {t_req:.3f} s was requested "
                        f"(the file states {info.t_end:.3f} s): truncated?"
                    )
            if held_arr is None:
                held_arr = convert(held[1])
            yield held[0], held_arr
            t_req = next(wanted, None)


class _VideoFrames:
    """Decoded frames of one stream in presentation order, as (t seconds from the stream start, av frame).

    Undecodable packets are skipped (counted in `errors`); frames whose time does not increase are dropped.
    """

    def __init__(self, container, stream, info: SourceInfo):
        self.container, self.stream, self.info = container, stream, info
        self.tb = float(stream.time_base)
        self.t0 = float(stream.start_time * stream.time_base) if stream.start_time is not None else 0.0
        self.errors = 0
        self._it: Iterator | None = None
        self._last_t = -np.inf
        self._count = 0

    def _decode(self) -> Iterator:
        import av

        for packet in self.container.demux(self.stream):
            try:
                decoded = packet.decode()
            except av.FFmpegError:
                self.errors += 1
                continue
            yield from decoded

    def _time(self, frame) -> float:
        if frame.pts is not None:
            return float(frame.pts * frame.time_base) - self.t0
        # no timestamps: count frames at the nominal rate
        return self._count / self.info.fps if self.info.fps > 0 else float(self._count)

    def next(self) -> tuple[float, object] | None:
        assert self._it is not None
        for frame in self._it:
            t = self._time(frame)
            self._count += 1
            if t <= self._last_t:
                continue
            self._last_t = t
            return t, frame
        return None

    def first(self, t: float | None) -> tuple[float, object] | None:
        """Start decoding at a frame shown at or before t (from the first frame when t is None) and return it."""
        if t is not None:
            back = 0.0
            while True:
                target = max(t - back, 0.0)
                self.container.seek(int((target + self.t0) / self.tb), stream=self.stream, backward=True)
                self._it, self._last_t, self._count = self._decode(), -np.inf, 0
                frame = self.next()
                if frame is None or frame[0] <= t + TIME_EPS or target == 0.0:
                    return frame  # on or before t, or at the start (nothing earlier exists)
                back = max(1.0, 2 * back)
        self._it = self._decode()
        return self.next()
