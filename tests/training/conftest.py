from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from citywalker.dataset.format import ClipRecord, Dataset, DatasetInfo, DatasetWriter
from citywalker.geometry import make_pose
from citywalker.training import load_train_config
from citywalker.trajectory import Trajectory

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


@pytest.fixture()
def tiny_cfg(tmp_path):
    """The shipped tiny config, shrunk further so a run takes a few seconds on one CPU."""

    def make(name: str = "run", *more: str):
        return load_train_config(
            str(CONFIGS / "tiny.yaml"),
            [
                f"output_dir={tmp_path / name}",
                "model.width=32",
                "model.depth=1",
                "model.ff_dim=64",
                "synthetic.train=256",
                "synthetic.val=64",
                "trainer.logger=none",
                *more,
            ],
        )

    return make


@pytest.fixture(autouse=True)
def one_torch_thread(one_torch_thread):
    """Every test here runs torch on one thread (the fixture of tests/conftest.py)."""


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
