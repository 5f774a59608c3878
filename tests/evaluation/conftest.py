"""Fixtures for the evaluation tests: a hand-encoded ONNX detector (no onnx package needed).

`fixed_ssd(path, rows)` writes a graph `detections = ReduceMean(image) * 0 + rows`: OpenCV runs it like any
detector and always returns `rows` (K, 7) = [image, class, score, x0, y0, x1, y1], so the parsing of real SSD
outputs can be tested.
"""

from __future__ import annotations

import numpy as np
import pytest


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
