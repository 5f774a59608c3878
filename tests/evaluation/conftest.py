"""Fixtures for the evaluation tests: a hand-encoded ONNX detector (no onnx package needed).

`fixed_ssd(path, rows)` writes a graph `detections = ReduceMean(image) * 0 + rows`: OpenCV runs it like any
detector and always returns `rows` (K, 7) = [image, class, score, x0, y0, x1, y1], so the parsing of real SSD
outputs can be tested.
"""

from __future__ import annotations

import numpy as np
import pytest

from citywalker.spec import PolicySpec


def _varint(v: int) -> bytes:
    out = bytearray()
    while True:
        b = v & 0x7F
        v >>= 7
        if v:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def _key(field: int, wire: int) -> bytes:
    return _varint(field << 3 | wire)


def _int(field: int, v: int) -> bytes:
    return _key(field, 0) + _varint(v)


def _bytes(field: int, b: bytes) -> bytes:
    return _key(field, 2) + _varint(len(b)) + b


def _str(field: int, s: str) -> bytes:
    return _bytes(field, s.encode())


def _tensor(name: str, arr: np.ndarray) -> bytes:
    arr = np.asarray(arr, dtype="<f4")
    dims = b"".join(_int(1, d) for d in arr.shape)
    return dims + _int(2, 1) + _str(8, name) + _bytes(9, arr.tobytes())


def _value_info(name: str, shape: tuple[int, ...]) -> bytes:
    dims = b"".join(_bytes(1, _int(1, d)) for d in shape)
    tensor_type = _int(1, 1) + _bytes(2, dims)
    return _str(1, name) + _bytes(2, _bytes(1, tensor_type))


def _node(op: str, inputs: list[str], outputs: list[str], name: str) -> bytes:
    return b"".join(_str(1, i) for i in inputs) + b"".join(_str(2, o) for o in outputs) + _str(3, name) + _str(4, op)


def write_fixed_ssd(path, rows: np.ndarray, size: tuple[int, int] = (64, 64)) -> None:
    """Write the model to `path`: input `image` (1, 3, h, w), output `detections` (1, 1, K, 7) = rows."""
    rows = np.asarray(rows, dtype=np.float32).reshape(1, 1, -1, 7)
    w, h = size
    graph = (
        _bytes(1, _node("ReduceMean", ["image"], ["m"], "mean"))
        + _bytes(1, _node("Mul", ["m", "zero"], ["z"], "mul"))
        + _bytes(1, _node("Add", ["z", "rows"], ["detections"], "add"))
        + _str(2, "fixed_ssd")
        + _bytes(5, _tensor("zero", np.zeros((1, 1, 1, 1))))
        + _bytes(5, _tensor("rows", rows))
        + _bytes(11, _value_info("image", (1, 3, h, w)))
        + _bytes(12, _value_info("detections", rows.shape))
    )
    model = _int(1, 7) + _str(2, "citywalker-tests") + _bytes(7, graph) + _bytes(8, _str(1, "") + _int(2, 13))
    with open(path, "wb") as f:
        f.write(model)


@pytest.fixture
def fixed_ssd():
    def make(path, rows, size=(64, 64)):
        write_fixed_ssd(path, rows, size)
        return path

    return make


# ------------------------------------------------------------------------------------ a tiny expert dataset


def _walk(rate_hz: float, seconds: float, turn_at: float, turn_rate: float, speed: float = 1.2):
    """Times, ground points (x, z) and headings of a walk that turns at `turn_rate` rad/s from `turn_at` on
    for π/2 rad (positive = towards +x, right)."""
    t = np.arange(0.0, seconds + 1e-9, 1.0 / rate_hz)
    heading = np.clip(
        (t - turn_at) * turn_rate, min(0.0, np.sign(turn_rate) * np.pi / 2), max(0.0, np.sign(turn_rate) * np.pi / 2)
    )
    heading = np.where(t < turn_at, 0.0, heading)
    xz = np.zeros((len(t), 2))
    for i in range(1, len(t)):
        h = heading[i - 1]
        xz[i] = xz[i - 1] + speed / rate_hz * np.array([np.sin(h), np.cos(h)])
    return t, xz, heading


def _upright(xz: np.ndarray, heading: np.ndarray) -> np.ndarray:
    from citywalker.geometry import make_pose

    r = np.zeros((len(xz), 3, 3))
    for i, h in enumerate(heading):
        r[i] = np.stack([[np.cos(h), 0, -np.sin(h)], [0, 1, 0], [np.sin(h), 0, np.cos(h)]], axis=1)
    return make_pose(r, np.stack([xz[:, 0], np.zeros(len(xz)), xz[:, 1]], axis=1))


def _frame(k: int, w: int = 80, h: int = 60) -> np.ndarray:
    """A small RGB picture that changes with k (so encoded features differ from frame to frame)."""
    yy, xx = np.mgrid[0:h, 0:w]
    img = np.stack([(xx * 3 + k * 7) % 256, (yy * 4 + k * 13) % 256, ((xx + yy) * 2 + k * 29) % 256], axis=-1)
    return img.astype(np.uint8)


def _annotation(t: float, k: int, w: int, h: int) -> dict:
    persons = []
    if k % 3 == 0:  # a crowd of small people
        persons = [{"id": j, "box": [5 + 12 * j, 20, 12 + 12 * j, 40], "dist": 12.0} for j in range(6)]
    elif k % 3 == 1:  # one person close by
        persons = [{"id": 99, "box": [10, 5, 60, 58], "dist": 1.5}]
    lights = [{"box": [70, 2, 74, 10], "state": "red", "dist": 9.0}] if k % 4 == 0 else []
    return {"t": round(t, 6), "persons": persons, "lights": lights, "crossing": bool(k % 4 == 0)}


def build_tiny_expert(root, clips=(("walk_a", 0.35), ("walk_b", -0.3), ("walk_c", 0.0)), rate_hz=2.0, seconds=45.0):
    """An expert-kind dataset in our format: image-folder frames, poses = ground truth, annotations; all test."""
    import json

    import cv2

    from citywalker.camera import Intrinsics
    from citywalker.dataset.format import ClipRecord, DatasetInfo, DatasetWriter
    from citywalker.trajectory import Trajectory

    w, h = 80, 60
    writer = DatasetWriter(root, DatasetInfo(kind="expert", pose_rate_hz=rate_hz, label_rate_hz=1.0))
    for n, (cid, turn_rate) in enumerate(clips):
        t, xz, heading = _walk(rate_hz, seconds, turn_at=12.0 + 4 * n, turn_rate=turn_rate)
        folder = root / "frames" / cid
        folder.mkdir(parents=True)
        for k in range(len(t)):
            cv2.imwrite(str(folder / f"{k:05d}.png"), cv2.cvtColor(_frame(k + 100 * n, w, h), cv2.COLOR_RGB2BGR))
        (folder / "times.txt").write_text("".join(f"{v:.6f}\n" for v in t))
        traj = Trajectory(t, _upright(xz, heading))
        ann = "".join(json.dumps(_annotation(float(v), k, w, h)) + "\n" for k, v in enumerate(t))
        rec = ClipRecord(
            id=cid,
            source=f"frames/{cid}",
            t_start=float(t[0]),
            t_end=float(t[-1]),
            width=w,
            height=h,
            fps=rate_hz,
            intrinsics=Intrinsics.default_for(w, h),
            kind="expert",
            split="test",
        )
        writer.write_clip(rec, traj, {"producer": "tests"}, gt=traj, extra_files={"annotations": ann})
    return root


@pytest.fixture
def tiny_expert(tmp_path):
    return build_tiny_expert(tmp_path / "expert")


@pytest.fixture
def tiny_checkpoint(tmp_path):
    """A tiny random policy checkpoint (tiny encoder, 1-layer transformer)."""

    def make(name="tiny.ckpt", seed=0):
        import torch

        from citywalker.models import CityWalkerModel, EncoderConfig, ModelConfig, save_policy

        torch.manual_seed(seed)
        model = CityWalkerModel(ModelConfig(width=32, depth=1, heads=2, ff_dim=64), encoder_dim=32)
        path = tmp_path / name
        save_policy(
            path, model, EncoderConfig(name="tiny", options={"dim": 32, "seed": seed}), spec=PolicySpec.reference()
        )
        return path

    return make
