"""Metrics against values worked out by hand and against a plain per-sample loop (math.acos of the cosine)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from citywalker.evaluation import action_angles, score
from citywalker.evaluation.metrics import shares

STRAIGHT = np.array([[0, 1], [0, 2], [0, 3], [0, 4], [0, 5]], dtype=float)


def test_hand_worked_single_sample():
    pred = np.array([[1, 1], [0, 2], [1, 0], [0, -4], [0, 5]], dtype=float)
    rec = score(pred[None], STRAIGHT[None], [2.0], [1.0])["All"]
    # angles: (1,1) vs (0,1) = 45°, equal = 0°, (1,0) vs (0,3) = 90°, opposite = 180°, equal = 0°
    assert rec.aoe == pytest.approx((45, 0, 90, 180, 0))
    assert rec.maoe == pytest.approx(180)
    # errors: |(1,0)| = 1, 0, |(1,-3)| = √10, |(0,-8)| = 8, 0
    assert rec.l2_steps == pytest.approx((1, 0, math.sqrt(10), 8, 0))
    assert rec.l2 == pytest.approx(8)
    assert rec.arrival == 100.0
    assert (rec.n, rec.n_angle) == (1, 1)


def test_hand_worked_scenarios_mask_and_arrival():
    gt = np.stack([STRAIGHT, STRAIGHT * 0.1, STRAIGHT])  # sample 1 ends 0.5 m away: its angles do not count
    pred = np.stack(
        [
            STRAIGHT + [1.0, 0.0],  # every step shifted 1 m right
            np.tile([[1.0, 0.0]], (5, 1)),  # 90° off, but masked
            STRAIGHT,  # perfect
        ]
    )
    logits = [2.0, -1.0, 0.0]  # → arrived, not, not (0 is not > 0)
    labels = [1, 1, 0]
    flags = np.zeros((3, 6), bool)
    flags[0, 0] = True  # Turn
    flags[1, [0, 4]] = True  # Turn + Crowd
    flags[2, 5] = True  # Other
    s = score(pred, gt, logits, labels, flags)
    assert list(s) == ["Mean", "Turn", "Crossing", "Detour", "Proximity", "Crowd", "Other", "All"]

    shift = [math.degrees(math.atan2(1, k)) for k in range(1, 6)]  # (1, k) vs (0, k)
    turn = s["Turn"]
    assert (turn.n, turn.n_angle) == (2, 1)
    assert turn.aoe == pytest.approx(shift)
    assert turn.maoe == pytest.approx(45)
    # L2: sample 0 errs 1 m at every step; sample 1: |(1,0) - (0, 0.1k)| = sqrt(1 + 0.01 k²)
    s1 = [math.sqrt(1 + 0.01 * k * k) for k in range(1, 6)]
    assert turn.l2_steps == pytest.approx([(1 + e) / 2 for e in s1])
    assert turn.l2 == pytest.approx((1 + s1[-1]) / 2)
    assert turn.arrival == pytest.approx(50)

    crowd = s["Crowd"]  # only the masked sample: L2 and arrival yes, angles no
    assert (crowd.n, crowd.n_angle, crowd.maoe, crowd.aoe) == (1, 0, None, None)
    assert crowd.l2 == pytest.approx(s1[-1]) and crowd.arrival == 0

    for empty in ("Crossing", "Detour", "Proximity"):
        r = s[empty]
        assert r.n == 0 and r.maoe is None and r.l2 is None and r.arrival is None

    other = s["Other"]
    assert other.maoe == 0 and other.l2 == 0 and other.arrival == 100

    mean = s["Mean"]  # unweighted over Turn, Crowd, Other; angles over Turn and Other only
    assert mean.n_scenarios == 3
    assert mean.maoe == pytest.approx((45 + 0) / 2)
    assert mean.l2 == pytest.approx((turn.l2 + crowd.l2 + 0) / 3)
    assert mean.arrival == pytest.approx((50 + 0 + 100) / 3)

    every = s["All"]
    assert (every.n, every.n_angle) == (3, 2)
    assert every.maoe == pytest.approx(45 / 2)
    assert every.arrival == pytest.approx(200 / 3)


def test_zero_length_actions():
    gt = np.array([[[0, 0], [0, 0], [0, 2], [0, 3], [0, 4]]], dtype=float)  # stands still, then walks
    pred = np.array([[[0, 0], [1, 0], [0, 0], [0, 3], [0, 4]]], dtype=float)
    ang = action_angles(pred, gt)[0]
    # both zero → agree (0°); zero gt vs real pred → 90°; zero pred vs real gt → 90°
    assert ang.tolist() == [0.0, 90.0, 90.0, 0.0, 0.0]
    rec = score(pred, gt, [0.0], [0.0])["All"]
    assert rec.maoe == 90.0


def test_all_samples_masked():
    gt = np.tile(STRAIGHT * 0.15, (4, 1, 1))  # last waypoint 0.75 m away
    pred = gt[:, ::-1]
    rec = score(pred, gt, np.zeros(4), np.zeros(4), min_dist=1.0)["All"]
    assert (rec.n, rec.n_angle, rec.maoe, rec.aoe) == (4, 0, None, None)
    assert rec.l2 is not None and rec.arrival == 100
    # the rule is configurable: with min_dist 0.5 the same samples count
    assert score(pred, gt, np.zeros(4), np.zeros(4), min_dist=0.5)["All"].n_angle == 4


def test_no_samples_and_no_flags():
    empty = np.zeros((0, 5, 2))
    s = score(empty, empty, np.zeros(0), np.zeros(0))
    assert list(s) == ["All"] and s["All"].n == 0 and s["All"].maoe is None
    s = score(empty, empty, np.zeros(0), np.zeros(0), flags=np.zeros((0, 6), bool))
    assert s["Mean"].n_scenarios == 0 and s["Mean"].maoe is None


def _turning_paths(n: int, seed: int = 0) -> np.ndarray:
    """Smooth walks of 1 m steps with curvature, starting forward: (n, 5, 2) metres."""
    rng = np.random.default_rng(seed)
    out = np.zeros((n, 5, 2))
    for i in range(n):
        heading, pos, turn = rng.normal(0, 0.2), np.zeros(2), rng.normal(0, 0.35)
        for k in range(5):
            heading += turn
            pos = pos + [math.sin(heading), math.cos(heading)]
            out[i, k] = pos
    return out


def test_perfect_predictor_and_swapped_or_mirrored_axes():
    gt = _turning_paths(200)
    labels = (np.arange(200) % 3 == 0).astype(float)
    logits = np.where(labels > 0, 3.0, -3.0)
    flags = np.zeros((200, 6), bool)
    flags[np.arange(200), np.arange(200) % 6] = True
    perfect = score(gt, gt, logits, labels, flags)
    for name, rec in perfect.items():
        assert rec.maoe == 0.0 and rec.aoe == (0.0,) * 5, name
        assert rec.l2 == 0.0 and rec.arrival == 100.0, name

    swapped = score(gt[..., ::-1], gt, logits, labels, flags)["All"]
    mirrored = score(gt * [-1.0, 1.0], gt, logits, labels, flags)["All"]
    assert swapped.maoe > 45 and swapped.l2 > 1.0  # swapping x/y turns forward into right
    assert mirrored.maoe > 10 and mirrored.l2 > 0.5  # mirroring flips every turn


def test_matches_a_plain_loop_with_acos():
    rng = np.random.default_rng(3)
    pred, gt = rng.normal(size=(50, 5, 2)) * 3, rng.normal(size=(50, 5, 2)) * 3
    rec = score(pred, gt, rng.normal(size=50), rng.integers(0, 2, 50))["All"]
    ok = [i for i in range(50) if math.hypot(*gt[i, -1]) > 1.0]
    angles = [
        [
            math.degrees(
                math.acos(
                    max(
                        -1.0,
                        min(
                            1.0,
                            float(
                                np.dot(pred[i, k], gt[i, k]) / (np.linalg.norm(pred[i, k]) * np.linalg.norm(gt[i, k]))
                            ),
                        ),
                    )
                )
            )
            for k in range(5)
        ]
        for i in ok
    ]
    assert rec.n_angle == len(ok)
    assert rec.aoe == pytest.approx(np.mean(angles, axis=0), abs=1e-9)
    assert rec.maoe == pytest.approx(np.mean([max(a) for a in angles]), abs=1e-9)
    l2 = [[float(np.linalg.norm(pred[i, k] - gt[i, k])) for k in range(5)] for i in range(50)]
    assert rec.l2 == pytest.approx(np.mean([max(e) for e in l2]))


def test_logits_column_shape_shares_and_bad_input():
    gt = _turning_paths(4)
    a = score(gt, gt, np.ones((4, 1)), np.ones(4))["All"]
    assert a.arrival == 100
    flags = np.array([[1, 0, 0, 0, 1, 0], [0, 0, 0, 0, 0, 1], [0, 0, 0, 0, 0, 1], [1, 0, 0, 0, 0, 0]], bool)
    assert shares(flags) == {"Turn": 50, "Crossing": 0, "Detour": 0, "Proximity": 0, "Crowd": 25, "Other": 50}
    with pytest.raises(ValueError, match="pred must be"):
        score(gt[:, :4], gt[:, :4], np.ones(4), np.ones(4))
    with pytest.raises(ValueError, match="flags must be"):
        score(gt, gt, np.ones(4), np.ones(4), flags[:, :5])
    with pytest.raises(ValueError, match="finite"):
        score(gt * np.nan, gt, np.ones(4), np.ones(4))


def test_deterministic_bit_for_bit():
    rng = np.random.default_rng(7)
    pred, gt = rng.normal(size=(300, 5, 2)), rng.normal(size=(300, 5, 2)) * 4
    logits, labels = rng.normal(size=300), rng.integers(0, 2, 300)
    flags = rng.random((300, 6)) > 0.6
    first = score(pred, gt, logits, labels, flags)
    again = score(pred.copy(), gt.copy(), logits.copy(), labels.copy(), flags.copy())
    assert {k: v.to_dict() for k, v in first.items()} == {k: v.to_dict() for k, v in again.items()}
