"""What a source is: probe a video file or an image folder for its size, rate, time span and calibration.

Sources:
- a video file (any container/codec PyAV reads); calibration from a sidecar `X.intrinsics.json`
  (`{"fx", "fy", "cx", "cy"}` pixels, and `"k1"`, `"k2"`, `"k3"` when the lens distortion is known) next to
  `X.mp4`;
- an image folder (PNG/JPEG files sorted by name) with `times.txt` (one time in seconds per image) in the folder
  or its parent, as in a KITTI sequence; calibration from `calib.txt` (line `P<n>:` for `image_<n>/`, `P0:`
  otherwise) or `intrinsics.json` in the folder or its parent. A KITTI sequence folder itself (holding
  `image_0/`, `image_2/`, …) means its lowest-numbered image folder.

Time is seconds in the source: for videos 0 is the video stream's first timestamp (so a stream whose first pts is
not zero still starts at 0 s); for image folders it is the value in `times.txt`.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

import numpy as np

from citywalker.camera import Intrinsics
from citywalker.errors import CitywalkerError

IMAGE_EXTS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
# Demuxers that read one picture: a still image given as a "video".
STILL_FORMATS = ("image2", "png_pipe", "jpeg_pipe", "bmp_pipe", "webp_pipe", "tiff_pipe", "gif", "apng")


class VideoError(CitywalkerError, ValueError):
    """A source that cannot be read as frames; the message names the file and the problem in one line."""


@dataclass
class SourceInfo:
    """What `probe` learnt about a source.

    Attributes:
        path: the video file or image folder (for a KITTI sequence: its image folder).
        kind: "video" or "images".
        width, height: pixels of the decoded frames.
        fps: the stream's average frame rate (image folders: from the median time step).
        t_start: time of the first frame (0 for videos, see the module docstring).
        t_end: end of the source in seconds: the last frame stays shown until t_end.
        n_frames: frame count if the container states it, else None.
        rotation: degrees (0, 90, 180, 270) a video's decoded frames are turned counter-clockwise for display
            (its display matrix: phones store upright videos sideways); frames are read as displayed, and
            width, height and intrinsics are those of the displayed frames.
        intrinsics: calibration found in a file, None when there is none (see `camera`).
        intrinsics_origin: which file gave `intrinsics`.
        distortion_stated: whether that file states the lens distortion too (a sidecar with k1; KITTI's
            calib.txt does not: its frames are rectified, but not perfectly).
        times: per-image times (image folders only).
        files: image files sorted by name (image folders only).
    """

    path: Path
    kind: Literal["video", "images"]
    width: int
    height: int
    fps: float
    t_start: float
    t_end: float
    n_frames: int | None
    intrinsics: Intrinsics | None = None
    intrinsics_origin: str | None = None
    distortion_stated: bool = False
    times: np.ndarray | None = None
    files: list[Path] | None = None
    rotation: int = 0

    @property
    def duration(self) -> float:
        return self.t_end - self.t_start

    def camera(self, override: Intrinsics | None = None) -> tuple[Intrinsics, str]:
        """Intrinsics to use and where they came from: a flag beats a file, a file beats the default.

        The default is the paper's field of view: fx = fy = 410 px at 640 px width, scaled to this width.
        """
        if override is not None:
            return override, "flag"
        if self.intrinsics is not None:
            return self.intrinsics, self.intrinsics_origin or "file"
        return Intrinsics.default_for(self.width, self.height), "default (fx = 410 px at 640 px width)"

    def stated(self, override: Intrinsics | None = None, override_distortion: bool = False) -> set[str]:
        """What the camera of `camera(override)` states rather than assumes: "focal" (focal length and principal
        point) and "distortion"."""
        if override is not None:
            return {"focal", "distortion"} if override_distortion else {"focal"}
        if self.intrinsics is not None:
            return {"focal", "distortion"} if self.distortion_stated else {"focal"}
        return set()


def probe(source: str | Path) -> SourceInfo:
    """Describe a video file or image folder; raises `VideoError` with a one-line reason when unusable."""
    path = Path(source)
    if not path.exists():
        raise VideoError(f"{path}: no such file or folder")
    if path.is_dir():
        return _probe_images(path)
    return _probe_video(path)


# ----------------------------------------------------------------------------------------------- videos


def _probe_video(path: Path) -> SourceInfo:
    import av

    if path.stat().st_size == 0:
        raise VideoError(f"{path}: empty file (0 bytes)")
    try:
        container = av.open(str(path))
    except (av.FFmpegError, OSError, UnicodeDecodeError) as e:
        raise VideoError(f"{path}: unreadable ({_one_line(e)}); truncated or not a video?") from e
    with container:
        fmt = container.format.name.split(",")[0]
        if not container.streams.video:
            what = "audio only" if container.streams.audio else "no streams PyAV can read"
            raise VideoError(f"{path}: no video stream ({what})")
        if fmt in STILL_FORMATS:
            raise VideoError(f"{path}: a still image ({fmt}), not a video; put images in a folder with times.txt")
        stream = container.streams.video[0]
        ctx = stream.codec_context
        width, height = int(ctx.width or 0), int(ctx.height or 0)
        if width <= 0 or height <= 0:
            raise VideoError(f"{path}: video stream has no frame size (corrupt header?)")
        rate = stream.average_rate or stream.guessed_rate or stream.base_rate
        fps = float(rate) if rate else 0.0
        tb = float(stream.time_base) if stream.time_base else 0.0
        start = stream.start_time
        if stream.duration is not None and tb:
            duration = float(stream.duration * tb)
        elif container.duration is not None:
            duration = container.duration / 1e6 - (float(start * tb) if start is not None and tb else 0.0)
        else:
            duration = 0.0
        n_frames = int(stream.frames) if stream.frames else None
        if duration <= 0 and n_frames and fps:
            duration = n_frames / fps
        if fps <= 0 and n_frames and duration > 0:
            fps = n_frames / duration
        rotation = _display_rotation(container, stream)
    if duration <= 0:
        raise VideoError(f"{path}: the container states no duration (zero-length or broken stream)")
    if rotation in (90, 270):
        width, height = height, width
    info = SourceInfo(path, "video", width, height, fps, 0.0, duration, n_frames, rotation=rotation)
    side = path.with_name(path.stem + ".intrinsics.json")
    if side.exists():
        info.intrinsics, info.distortion_stated = read_intrinsics_json(side)
        info.intrinsics_origin = side.name
    return info


def _display_rotation(container, stream) -> int:
    """Degrees (0, 90, 180, 270) the stream's frames are turned counter-clockwise for display: the display
    matrix of its first frame (phones store upright videos sideways with one); 0 when none decodes."""
    import av

    try:
        for packet in container.demux(stream):
            for frame in packet.decode():
                return int(round((frame.rotation or 0) / 90.0)) % 4 * 90
    except av.FFmpegError:
        pass
    return 0


def read_intrinsics_json(p: Path) -> tuple[Intrinsics, bool]:
    """An intrinsics file (`{"fx", "fy", "cx", "cy"}` pixels, optionally `"k1"`, `"k2"`, `"k3"`) → the camera
    and whether it states the distortion."""
    try:
        raw = json.loads(p.read_text())
        k = Intrinsics(*(float(raw[n]) for n in ("fx", "fy", "cx", "cy")))
        radial = {n: float(raw[n]) for n in ("k1", "k2", "k3") if n in raw}
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise VideoError(
            f"{p}: intrinsics must be JSON {{fx, fy, cx, cy}} in pixels, optionally k1, k2, k3 ({_one_line(e)})"
        ) from e
    return replace(k, **radial), "k1" in radial


# ----------------------------------------------------------------------------------------------- images


def _probe_images(folder: Path) -> SourceInfo:
    import cv2

    files = _image_files(folder)
    if not files:
        subs = sorted(d for d in folder.iterdir() if d.is_dir() and re.fullmatch(r"image_\d+", d.name))
        if subs:
            return _probe_images(subs[0])
        raise VideoError(f"{folder}: no images ({', '.join(IMAGE_EXTS)}) and no image_<n>/ folder")
    times_path = _find_near(folder, "times.txt")
    if times_path is None:
        raise VideoError(f"{folder}: no times.txt (one time in seconds per image) here or in the parent folder")
    try:
        times = np.loadtxt(times_path, dtype=np.float64, ndmin=1)
    except ValueError as e:
        raise VideoError(f"{times_path}: not one number per line ({_one_line(e)})") from e
    if len(times) != len(files):
        raise VideoError(f"{times_path}: {len(times)} times for {len(files)} images in {folder}")
    if not np.isfinite(times).all() or (len(times) > 1 and not (np.diff(times) > 0).all()):
        raise VideoError(f"{times_path}: times must be finite and strictly increasing")
    first = cv2.imread(str(files[0]), cv2.IMREAD_UNCHANGED)
    if first is None:
        raise VideoError(f"{files[0]}: unreadable image")
    height, width = first.shape[:2]
    step = float(np.median(np.diff(times))) if len(times) > 1 else 0.0
    fps = 1.0 / step if step > 0 else 0.0
    intr, origin, stated = _folder_intrinsics(folder)
    return SourceInfo(
        folder,
        "images",
        width,
        height,
        fps,
        float(times[0]),
        float(times[-1] + step),
        len(files),
        intr,
        origin,
        stated,
        times=times,
        files=files,
    )


def _image_files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_EXTS)


def _find_near(folder: Path, name: str) -> Path | None:
    for d in (folder, folder.parent):
        if (d / name).is_file():
            return d / name
    return None


def _folder_intrinsics(folder: Path) -> tuple[Intrinsics | None, str | None, bool]:
    js = _find_near(folder, "intrinsics.json")
    if js is not None:
        k, stated = read_intrinsics_json(js)
        return k, str(js.name), stated
    calib = _find_near(folder, "calib.txt")
    if calib is None:
        return None, None, False
    m = re.fullmatch(r"image_(\d+)", folder.name)
    key = f"P{m.group(1) if m else 0}:"
    for line in calib.read_text().splitlines():
        parts = line.split()
        if parts and parts[0] == key:
            try:
                p = np.array([float(v) for v in parts[1:13]]).reshape(3, 4)
            except ValueError as e:
                raise VideoError(f"{calib}: line {key} is not 12 numbers ({_one_line(e)})") from e
            intr = Intrinsics(float(p[0, 0]), float(p[1, 1]), float(p[0, 2]), float(p[1, 2]))
            return intr, f"{calib.name} {key[:-1]}", False
    raise VideoError(f"{calib}: no line {key} (3×4 projection matrix) for {folder.name}")


def _one_line(e: BaseException) -> str:
    return " ".join(str(e).split()) or type(e).__name__
