"""Test media made on the fly: videos whose frames show their own index, and broken files.

Frame i shows the 12 bits of i as vertical stripes (white = 1) across its top half, big enough to survive
H.264, so a decoded frame says which source frame it is.
"""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import av
import numpy as np

BITS = 12


def index_frame(i: int, width: int = 192, height: int = 96) -> np.ndarray:
    img = np.full((height, width, 3), 60, np.uint8)
    w = width // BITS
    for b in range(BITS):
        if (i >> b) & 1:
            img[: height // 2, b * w : (b + 1) * w] = 230
    return img


def frame_index(img: np.ndarray) -> int:
    gray = img if img.ndim == 2 else img.mean(axis=2)
    h, width = gray.shape[:2]
    w = width // BITS
    bits = [gray[h // 8 : 3 * h // 8, b * w + w // 4 : (b + 1) * w - w // 4].mean() > 145 for b in range(BITS)]
    return sum(1 << b for b, on in enumerate(bits) if on)


def write_video(
    path: Path,
    pts_s: list[float] | np.ndarray,
    *,
    width: int = 192,
    height: int = 96,
    codec: str = "libx264",
    frames: list[np.ndarray] | None = None,
    time_base: Fraction = Fraction(1, 1000),
    options: dict | None = None,
) -> Path:
    """Encode frames (default: `index_frame(i)`) shown at the given presentation times (seconds)."""
    container = av.open(str(path), "w", options=options or {})
    stream = container.add_stream(codec, rate=30)
    stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
    stream.time_base = time_base
    stream.codec_context.time_base = time_base
    if codec == "libx264":
        stream.options = {"preset": "ultrafast", "g": "15"}

    def video_frames():
        for i, t in enumerate(pts_s):
            img = frames[i] if frames is not None else index_frame(i, width, height)
            frame = av.VideoFrame.from_ndarray(img, format="rgb24")
            frame.pts = int(round(t / time_base))
            frame.time_base = time_base
            yield frame

    _encode_and_close(container, stream, video_frames())
    return path


def set_display_rotation(path: Path, clockwise_deg: int) -> Path:
    """Write the matrix of an MP4's first track header (`tkhd`) as a phone does for a video filmed upright:
    the stored frames are shown turned `clockwise_deg` (90, 180, 270) clockwise (ISO/IEC 14496-12 §8.3.2)."""
    import struct

    one, w = 1 << 16, 1 << 30  # 16.16 and 2.30 fixed point
    cos, sin = {90: (0, 1), 180: (-1, 0), 270: (0, -1)}[clockwise_deg]
    matrix = (cos * one, sin * one, 0, -sin * one, cos * one, 0, 0, 0, w)
    data = bytearray(path.read_bytes())
    i = data.find(b"tkhd")
    v1 = data[i + 4] == 1
    # after the box type: version/flags, creation and modification time, track id, reserved, duration,
    # reserved (8), layer, alternate group, volume, reserved (2 each), then the 3×3 matrix
    at = i + 4 + 4 + (16 if v1 else 8) + 4 + 4 + (8 if v1 else 4) + 8 + 8
    data[at : at + 36] = struct.pack(">9i", *matrix)
    path.write_bytes(bytes(data))
    return path


def write_audio_only(path: Path, seconds: float = 1.0) -> Path:
    container = av.open(str(path), "w")
    stream = container.add_stream("aac", rate=16000)
    n = int(16000 * seconds)
    samples = (0.1 * np.sin(np.arange(n) / 10.0)).astype(np.float32).reshape(1, -1)

    def audio_frames():
        for start in range(0, n, 1024):
            frame = av.AudioFrame.from_ndarray(samples[:, start : start + 1024], format="fltp", layout="mono")
            frame.sample_rate = 16000
            frame.pts = start
            yield frame

    _encode_and_close(container, stream, audio_frames())
    return path


def _encode_and_close(container, stream, frames) -> None:
    """Encode every frame into `stream`, flush the encoder's delayed packets, and close the file."""
    for frame in frames:
        for packet in stream.encode(frame):
            container.mux(packet)
    for packet in stream.encode():
        container.mux(packet)
    container.close()


def kitti_frames(kitti: Path, indices, size: tuple[int, int] | None = None) -> list[np.ndarray]:
    """KITTI greyscale frames as RGB, optionally resized to (width, height)."""
    import cv2

    out = []
    for i in indices:
        g = cv2.imread(str(kitti / "image_0" / f"{i:06d}.png"), cv2.IMREAD_GRAYSCALE)
        if size is not None:
            g = cv2.resize(g, size, interpolation=cv2.INTER_AREA)
        out.append(cv2.cvtColor(g, cv2.COLOR_GRAY2RGB))
    return out


def write_frames(path: Path, frames: list[np.ndarray], pts_s, **kwargs) -> Path:
    h, w = frames[0].shape[:2]
    return write_video(path, pts_s, width=w, height=h, frames=frames, **kwargs)
