"""Hand-made datasets for the sample, feature-cache, DataModule and teleop tests (a pytest plugin that
tests/conftest.py loads, so every folder can use them)."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from citywalker.dataset.format import ClipRecord, Dataset, DatasetInfo, DatasetWriter
from citywalker.geometry import make_pose
from citywalker.trajectory import Trajectory


def upright_poses(xz: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """Camera-to-world poses of an upright camera (world y down) at ground points (x, z) facing `heading`
    (radians from +z towards +x). Camera axes: x right, y down, z forward."""
    n = len(xz)
    r = np.zeros((n, 3, 3))
    for i, h in enumerate(heading):
        fwd = np.array([math.sin(h), 0.0, math.cos(h)])
        right = np.array([math.cos(h), 0.0, -math.sin(h)])
        r[i] = np.stack([right, [0.0, 1.0, 0.0], fwd], axis=1)
    t = np.stack([xz[:, 0], np.zeros(n), xz[:, 1]], axis=1)
    return make_pose(r, t)


def l_path(rate_hz: float = 5.0, corner_s: float = 10.0, total_s: float = 60.0, speed: float = 1.0):
    """Walk forward (+z) for `corner_s` seconds, then turn right and walk along +x; times from 0."""
    t = np.arange(0.0, total_s + 1e-9, 1.0 / rate_hz)
    d = t * speed
    c = corner_s * speed
    xz = np.where(d[:, None] <= c, np.stack([np.zeros_like(d), d], 1), np.stack([d - c, np.full_like(d, c)], 1))
    heading = np.where(d <= c, 0.0, math.pi / 2)
    return t, xz, heading


@pytest.fixture
def make_dataset(tmp_path: Path) -> Callable[..., Path]:
    """make_dataset({clip_id: Trajectory}, splits={clip: split}, kind=..., segments={clip: [...]},
    gps={clip: csv text}, geo_reference=[lat, lon], annotations={clip: jsonl text}) → dataset root."""

    counter = {"n": 0}

    def make(
        clips: dict[str, Trajectory],
        splits: dict[str, str] | None = None,
        kind: str = "sim",
        segments: dict[str, list[dict]] | None = None,
        gps: dict[str, str] | None = None,
        geo_reference: list[float] | None = None,
        meta_extra: dict[str, dict] | None = None,
        source: str = "video.mp4",
        annotations: dict[str, str] | None = None,
    ) -> Path:
        counter["n"] += 1
        root = tmp_path / f"ds{counter['n']}"
        w = DatasetWriter(root, DatasetInfo(kind=kind, geo_reference=geo_reference))
        for cid, traj in clips.items():
            meta: dict = {"producer": "test"}
            if segments and cid in segments:
                meta["segments"] = segments[cid]
            meta.update((meta_extra or {}).get(cid, {}))
            rec = ClipRecord(
                id=cid,
                source=source,
                t_start=float(traj.t[0]),
                t_end=float(traj.t[-1]),
                width=64,
                height=48,
                fps=30.0,
                kind=kind,
                split=(splits or {}).get(cid, "train"),
            )
            extra = {"gps": gps[cid]} if gps and cid in gps else {}
            if annotations and cid in annotations:
                extra["annotations"] = annotations[cid]
            w.write_clip(rec, traj, meta, extra_files=extra or None)
        return root

    return make


class Paths:
    """Path helpers handed to tests as a fixture (test modules cannot import conftest under importlib mode)."""

    upright_poses = staticmethod(upright_poses)
    l_path = staticmethod(l_path)
    write_video = staticmethod(lambda *a, **k: write_video(*a, **k))


@pytest.fixture
def paths() -> type[Paths]:
    return Paths


def write_video(path: Path, n_frames: int, fps: int = 10, size: tuple[int, int] = (64, 48)) -> np.ndarray:
    """Encode a small H.264 video whose frame i is a flat colour that changes with i; returns the frames."""
    import av

    w, h = size
    frames = np.zeros((n_frames, h, w, 3), dtype=np.uint8)
    with av.open(str(path), "w") as out:
        st = out.add_stream("libx264", rate=fps)
        st.width, st.height, st.pix_fmt = w, h, "yuv420p"
        st.options = {"crf": "0", "g": "1"}
        for i in range(n_frames):
            frames[i, :, :, 0] = (i * 7) % 256
            frames[i, :, :, 1] = (i * 3) % 256
            frames[i, :, : w // 2, 2] = 255 - (i * 5) % 256
            f = av.VideoFrame.from_ndarray(frames[i], format="rgb24")
            for pkt in st.encode(f):
                out.mux(pkt)
        for pkt in st.encode():
            out.mux(pkt)
    return frames


def pyav_read_frames(source, times, size=None):
    """Test-only decode: the frame on screen at each time (last frame with presentation time ≤ t)."""
    import av

    with av.open(str(source)) as c:
        decoded = [(float(f.time), f.to_ndarray(format="rgb24")) for f in c.decode(video=0)]
    pts = np.array([t for t, _ in decoded])
    for t in times:
        i = max(int(np.searchsorted(pts, float(t) + 1e-4, side="right")) - 1, 0)
        yield decoded[i][1]


@pytest.fixture
def pyav_frames(monkeypatch):
    """Route frame decoding of the dataset package through `pyav_read_frames`."""
    import citywalker.dataset.frames as frames
    import citywalker.features.job as features

    monkeypatch.setattr(frames, "read_frames", pyav_read_frames)
    monkeypatch.setattr(features, "read_frames", pyav_read_frames)
    monkeypatch.setattr(frames.FrameReader, "source", lambda self, cid: self.dataset.source_path(cid))
    return pyav_read_frames


def _video(path, n: int, fps: int = 10, size=(64, 48)) -> None:
    import av

    w, h = size
    with av.open(str(path), "w") as out:
        st = out.add_stream("libx264", rate=fps)
        st.width, st.height, st.pix_fmt = w, h, "yuv420p"
        for i in range(n):
            img = np.zeros((h, w, 3), np.uint8)
            img[..., 0], img[:, : w // 2, 1] = (i * 7) % 256, (i * 3) % 256
            for pkt in st.encode(av.VideoFrame.from_ndarray(img, format="rgb24")):
                out.mux(pkt)
        for pkt in st.encode():
            out.mux(pkt)


def _walk(t: np.ndarray, turn_at: float) -> np.ndarray:
    """An upright camera walking 1 m/s forward (+z), turning right at `turn_at` s; camera-to-world poses."""
    heading = np.where(t < turn_at, 0.0, np.minimum((t - turn_at) * 0.3, math.pi / 2))
    step = np.stack([np.sin(heading), np.cos(heading)], 1) / 5.0
    xz = np.cumsum(step, 0)
    r = np.stack(
        [
            np.stack(
                [
                    np.cos(h) * np.array([1, 0, 0]) - np.sin(h) * np.array([0, 0, 1]),
                    [0, 1, 0],
                    np.array([np.sin(h), 0, np.cos(h)]),
                ],
                1,
            )
            for h in heading
        ]
    )
    return make_pose(r, np.stack([xz[:, 0], np.zeros(len(t)), xz[:, 1]], 1))


@pytest.fixture(scope="module")
def walks(tmp_path_factory):
    """walks() → a dataset of two 40 s walks (train, val) over one 90 s 64×48 video, poses at 5 Hz, turning right;
    no feature cache."""

    def make():
        return _walks(tmp_path_factory.mktemp("walks"))

    return make


def _walks(root):
    video = root / "walk.mp4"
    _video(video, 900)  # 90 s at 10 fps
    w = DatasetWriter(root / "ds", DatasetInfo(kind="sim"))
    for i, (t0, split) in enumerate([(0.0, "train"), (45.0, "val")]):
        t = np.arange(0.0, 40.0, 0.2)
        rec = ClipRecord(
            id=f"c_{i:03d}",
            source=str(video),
            t_start=t0,
            t_end=t0 + t[-1],
            width=64,
            height=48,
            fps=10.0,
            kind="sim",
            split=split,
        )
        w.write_clip(rec, Trajectory(t + t0, _walk(t, 15.0 + 5 * i)), {"producer": "test"})
    return Dataset(root / "ds")
