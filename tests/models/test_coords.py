"""The polar Fourier coordinate encoder against numbers worked out by hand."""

from __future__ import annotations

import math

import pytest
import torch

from citywalker.models.coords import PolarFourierEncoder


def _hand(r: float, theta: float) -> list[float]:
    f = [1, 2, 4, 8, 16, 32]
    return (
        [r, theta]
        + [math.sin(theta * k) for k in f]
        + [math.cos(theta * k) for k in f]
        + [math.sin(r * k) for k in f]
        + [math.cos(r * k) for k in f]
    )


def test_layout_and_hand_worked_values():
    enc = PolarFourierEncoder(num_freqs=6, include_input=True)
    assert enc.out_dim == 26
    assert enc.freq_bands.tolist() == [1, 2, 4, 8, 16, 32]
    pts = torch.tensor([[[0.0, 2.0], [1.0, 1.0], [0.0, 0.0], [-1.0, 0.0], [3.0, -4.0], [0.5, 0.0]]])
    out = enc(pts)
    assert out.shape == (1, 156)
    per = out.view(6, 26)
    # straight ahead, 2 steps: r = 2, θ = π/2 (θ from +x, counter-clockwise)
    expect_ahead = [2.0, math.pi / 2, 1, 0, 0, 0, 0, 0, 0, -1, 1, 1, 1, 1]
    assert per[0, :14].tolist() == pytest.approx(expect_ahead, abs=1e-5)
    assert per[0, 14:20].tolist() == pytest.approx([math.sin(2 * 2**i) for i in range(6)], abs=1e-5)
    # diagonal: r = √2, θ = π/4 → sin θ = cos θ = 0.7071, sin 2θ = 1, cos 2θ = 0, 4θ = π → cos = −1
    row = per[1].tolist()
    assert row[:2] == pytest.approx([math.sqrt(2), math.pi / 4], abs=1e-6)
    assert row[2:8] == pytest.approx([0.70710678, 1, 0, 0, 0, 0], abs=1e-5)
    assert row[8:14] == pytest.approx([0.70710678, 0, -1, 1, 1, 1], abs=1e-5)
    # the current position (0, 0): r = θ = 0 → sines 0, cosines 1
    assert per[2].tolist() == pytest.approx([0, 0] + [0] * 6 + [1] * 6 + [0] * 6 + [1] * 6, abs=1e-7)
    # behind-left (−1, 0): θ = π
    assert per[3, 1].item() == pytest.approx(math.pi, abs=1e-6)
    assert per[3, 8:14].tolist() == pytest.approx([-1, 1, 1, 1, 1, 1], abs=1e-5)
    # (3, −4): r = 5, θ = atan2(−4, 3)
    assert per[4].tolist() == pytest.approx(_hand(5.0, math.atan2(-4, 3)), abs=1e-4)
    assert per[5].tolist() == pytest.approx(_hand(0.5, 0.0), abs=1e-6)


def test_without_input_and_bad_shape():
    enc = PolarFourierEncoder(num_freqs=2, include_input=False)
    assert enc.out_dim == 8
    out = enc(torch.tensor([[[0.0, 1.0]]]))
    # θ = π/2: sin θ, sin 2θ, cos θ, cos 2θ, sin r, sin 2r, cos r, cos 2r
    assert out[0].tolist() == pytest.approx([1, 0, 0, -1, math.sin(1), math.sin(2), math.cos(1), math.cos(2)], abs=1e-6)
    with pytest.raises(ValueError, match=r"\(B, N, 2\)"):
        enc(torch.zeros(2, 3))
