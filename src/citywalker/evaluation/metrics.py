"""The paper's offline metrics (AOE(k), MAOE, L2, arrival accuracy) per critical scenario, vectorised in numpy.

Definitions (docs/evaluation.md):
- AOE(k): mean over samples of the angle between the predicted and the ground-truth action k (the vectors from
  the current position to waypoint k), in degrees; MAOE: mean over samples of the largest of the five angles.
  Angles count only for samples whose last ground-truth waypoint is more than `min_dist` metres away (tiny
  actions have meaningless directions); that count is reported with every record. A zero-length vector has no
  direction: two zero-length vectors agree (0°), one zero-length vector against a real one is 90°.
- L2: Euclidean distance in metres between predicted and ground-truth waypoints, per step, and the mean over
  samples of the largest of the five (the "L2" column of the tables).
- Arrival: accuracy in percent of `sigmoid(logit) > 0.5` against the 0/1 label.
- Scenario cells: a sample may be in several scenarios; "All" is the mean over samples, "Mean" the unweighted mean
  over the six scenarios that hold samples. An empty cell has all metrics None, never 0.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from citywalker.dataset.evalset import SCENARIOS

STEPS = 5
ZERO_LENGTH = 1e-9  # metres: a vector shorter than this has no direction


@dataclass(frozen=True)
class ScoreRecord:
    """One cell of the tables. Angles in degrees, distances in metres, arrival in percent; None = no samples.

    n: samples in the cell (L2 and arrival use all of them); n_angle: samples whose angles count;
    n_scenarios: for "Mean" only, how many non-empty scenarios were averaged.
    """

    n: int
    n_angle: int
    maoe: float | None
    aoe: tuple[float, ...] | None  # AOE(1..5)
    l2: float | None  # mean over samples of the largest per-step error
    l2_steps: tuple[float, ...] | None  # mean error at steps 1..5
    arrival: float | None
    n_scenarios: int | None = None

    def to_dict(self) -> dict:
        d = asdict(self)
        for k in ("aoe", "l2_steps"):
            if d[k] is not None:
                d[k] = list(d[k])
        return d


def action_angles(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Angles (N, 5) in degrees between predicted and ground-truth action vectors (N, 5, 2), range [0, 180].

    atan2(|cross|, dot) equals the arccos of the cosine but is exact for identical vectors and accurate near 0°
    and 180°.
    """
    pred = np.asarray(pred, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    cross = pred[..., 0] * gt[..., 1] - pred[..., 1] * gt[..., 0]
    dot = pred[..., 0] * gt[..., 0] + pred[..., 1] * gt[..., 1]
    ang = np.degrees(np.arctan2(np.abs(cross), dot))
    zp = np.hypot(pred[..., 0], pred[..., 1]) < ZERO_LENGTH
    zg = np.hypot(gt[..., 0], gt[..., 1]) < ZERO_LENGTH
    ang = np.where(zp | zg, 90.0, ang)
    return np.where(zp & zg, 0.0, ang)


def _errors(pred: np.ndarray, gt: np.ndarray, min_dist: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Angles (N, 5) degrees, whether they count (N,), Euclidean errors (N, 5) metres."""
    angles = action_angles(pred, gt)
    angle_ok = np.hypot(gt[:, -1, 0], gt[:, -1, 1]) > min_dist
    err = np.hypot(pred[..., 0] - gt[..., 0], pred[..., 1] - gt[..., 1])
    return angles, angle_ok, err


def sample_errors(pred: np.ndarray, gt: np.ndarray, min_dist: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Per sample: the largest angle error (N,) in degrees (NaN where angles do not count) and the largest
    Euclidean error (N,) in metres — what ranks samples for the qualitative plots."""
    pred = np.asarray(pred, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    angles, ok, err = _errors(pred, gt, min_dist)
    return np.where(ok, angles.max(axis=1, initial=0.0), np.nan), err.max(axis=1, initial=0.0)


def _check(pred, gt, logits, labels, flags) -> tuple[np.ndarray, ...]:
    pred = np.asarray(pred, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    if pred.ndim != 3 or pred.shape[1:] != (STEPS, 2):
        raise ValueError(f"score: pred must be (N, {STEPS}, 2) metres, got {pred.shape}")
    if gt.shape != pred.shape:
        raise ValueError(f"score: gt must have the shape of pred {pred.shape}, got {gt.shape}")
    n = len(pred)
    logits = np.asarray(logits, dtype=np.float64).reshape(-1)
    labels = np.asarray(labels, dtype=np.float64).reshape(-1)
    if logits.shape != (n,) or labels.shape != (n,):
        raise ValueError(f"score: arrival logits and labels must be (N,) = ({n},), got {logits.shape}, {labels.shape}")
    if not (np.isfinite(pred).all() and np.isfinite(gt).all()):
        raise ValueError("score: pred and gt must be finite (NaN or inf found)")
    if flags is not None:
        flags = np.asarray(flags)
        if flags.shape != (n, len(SCENARIOS)):
            raise ValueError(f"score: flags must be (N, 6) = ({n}, 6) in the order {SCENARIOS}, got {flags.shape}")
        flags = flags.astype(bool)
    return pred, gt, logits, labels, flags


def _cell(angles: np.ndarray, angle_ok: np.ndarray, err: np.ndarray, correct: np.ndarray, m: np.ndarray) -> ScoreRecord:
    n = int(m.sum())
    if n == 0:
        return ScoreRecord(0, 0, None, None, None, None, None)
    a = m & angle_ok
    na = int(a.sum())
    if na:
        aoe = tuple(float(v) for v in angles[a].mean(axis=0))
        maoe = float(angles[a].max(axis=1).mean())
    else:
        aoe, maoe = None, None
    e = err[m]
    return ScoreRecord(
        n=n,
        n_angle=na,
        maoe=maoe,
        aoe=aoe,
        l2=float(e.max(axis=1).mean()),
        l2_steps=tuple(float(v) for v in e.mean(axis=0)),
        arrival=float(100.0 * correct[m].mean()),
    )


def _mean_of(cells: list[ScoreRecord], n: int, n_angle: int) -> ScoreRecord:
    """Unweighted mean over the non-empty cells, metric by metric (angles over the cells that have angles)."""
    full = [c for c in cells if c.n > 0]
    with_angles = [c for c in full if c.aoe is not None]

    def avg(vals: list) -> float | None:
        return float(np.mean(vals)) if vals else None

    def avg_vec(vecs: list) -> tuple[float, ...] | None:
        return tuple(float(v) for v in np.mean(np.asarray(vecs), axis=0)) if vecs else None

    return ScoreRecord(
        n=n if full else 0,
        n_angle=n_angle if with_angles else 0,
        maoe=avg([c.maoe for c in with_angles]),
        aoe=avg_vec([c.aoe for c in with_angles]),
        l2=avg([c.l2 for c in full]),
        l2_steps=avg_vec([c.l2_steps for c in full]),
        arrival=avg([c.arrival for c in full]),
        n_scenarios=len(full),
    )


def score(
    pred: np.ndarray,
    gt: np.ndarray,
    arrival_logits: np.ndarray,
    arrival_labels: np.ndarray,
    flags: np.ndarray | None = None,
    min_dist: float = 1.0,
) -> dict[str, ScoreRecord]:
    """Score predictions against ground truth, per critical scenario.

    pred, gt: (N, 5, 2) waypoints in metres, agent frame (x right, y forward, origin = current position);
    arrival_logits (N,) or (N, 1) raw logits; arrival_labels (N,) 0/1; flags (N, 6) bool in the order
    Turn, Crossing, Detour, Proximity, Crowd, Other, or None; min_dist: metres the last ground-truth waypoint must
    be away for a sample's angles to count.

    Returns {"Mean", "Turn", ..., "Other", "All"} → ScoreRecord, or only {"All"} when flags is None.
    """
    pred, gt, logits, labels, flags = _check(pred, gt, arrival_logits, arrival_labels, flags)
    n = len(pred)
    angles, angle_ok, err = _errors(pred, gt, min_dist)
    correct = (logits > 0.0) == (labels > 0.5)  # sigmoid(l) > 0.5 ⇔ l > 0
    everything = np.ones(n, dtype=bool)
    all_rec = _cell(angles, angle_ok, err, correct, everything)
    if flags is None:
        return {"All": all_rec}
    cells = {name: _cell(angles, angle_ok, err, correct, flags[:, i]) for i, name in enumerate(SCENARIOS)}
    covered = flags.any(axis=1)
    mean = _mean_of(list(cells.values()), int(covered.sum()), int((covered & angle_ok).sum()))
    return {"Mean": mean, **cells, "All": all_rec}


def shares(flags: np.ndarray) -> dict[str, float]:
    """Percentage of samples in each scenario (they overlap, so the shares need not sum to 100)."""
    flags = np.asarray(flags, dtype=bool)
    if len(flags) == 0:
        return {name: 0.0 for name in SCENARIOS}
    return {name: float(100.0 * flags[:, i].mean()) for i, name in enumerate(SCENARIOS)}
