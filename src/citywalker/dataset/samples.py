"""Training samples: label-rate ground tracks per segment, windows, targets and arrival labels.

Per clip segment (samples never cross a segment boundary, nothing is interpolated across a gap):
1. pick the pose rows on the label-rate grid by timestamp: grid times t0 + j / rate from the segment's first
   row, each matched to the nearest row within `grid_tolerance` of a period; a grid time with no row splits
   the segment into separate tracks;
2. gravity-align the segment (`geometry.estimate_up_from_path`: the plane the camera centres move in, checked
   by the cameras' mean up; or `geometry.estimate_up`) and project it onto the ground plane;
3. the segment's step length = mean distance between consecutive grid steps (metres for sim and expert
   clips, VO units for web clips); every position is divided by it;
4. a window at step t: past positions t−4..t and future positions t+1..t+5 in the agent frame at t
   (x right, y forward, origin at the position at t, heading = the camera's forward axis on the ground).

Targets and arrival (the reference's sampling, ranges inclusive, in label steps after t):
- with probability `arrived_prob` the sample is *arrived*: the target is the walked position k steps ahead,
  k ∈ `arrived_steps` (5..10); otherwise k ∈ `target_steps` (11..50);
- so `arrival = 1` means "the target lies at most `arrived_steps[1]` label steps (10 s at 1 Hz) ahead along
  the path": the agent is about to reach it. The ground-truth waypoints are always the walked path
  t+1..t+5, arrived or not (k ≥ 5, so the target is never inside the predicted horizon);
- near the segment end the upper bound is cut to the steps left (`target_beyond_end="truncate"`, as the
  reference) or such windows are skipped (`"skip"`); a window always has room for `target_steps[0]`, so both
  labels stay drawable and the arrived share stays `arrived_prob`.
Gaussian noise σ = `noise_std` (step units) is added to the 4 past positions t−4..t−1 (not to the current
position, which stays (0, 0), nor to the target).

Heading augmentation (training draws only, `augment=True`; off by default): with probability
`heading_aug_prob` the target and the 5 future waypoints are rotated together about the current position by
δ ~ U(−`heading_aug_deg`, +`heading_aug_deg`), the history kept. Why: expert runs never leave their path, so in
their agent frame the path is almost always straight ahead and a policy can ignore its target; a robot in closed
loop drifts off its heading and must turn back towards the target. The rotated samples teach that the future
follows the target. With `heading_aug_max_steps` only draws whose target lies at most that many steps ahead are
rotated: a far target off to the side (past a corner the walk has not reached) then keeps its meaning of "not
yet", while the near targets a deployed robot heads for still teach turning towards the target.

Target noise (training draws only, `augment=True`; off by default): Gaussian noise σ = `target_noise_std` (step
units) is added to the target. Why: a deployed robot's target is the route waypoint minus its own position
estimate, so a GPS error of a metre or two moves the target by as much, while the past positions (all from the
same slowly drifting estimate) keep their shape. Expert runs keep to the sidewalk whatever such an error says,
so the policy learns to take the direction from the target and its place on the walk from the images.

Route targets (training draws only, `augment=True`; expert clips whose meta holds the `route` they were given,
as [lat, lon] waypoints, and whose poses are east / north metres of the dataset's `geo_reference`, as the
simulator writes them): with probability `route_target_prob` the target is moved onto the route, to the point
where the walked position k steps ahead projects onto it. Why: a deployed robot heads for route waypoints, not
for where it will walk; around a construction zone, a crowd or a push the expert leaves the route line while the
target stays on it, and only these samples show that the waypoints should follow the free walk, not the target.

Stop labels (`stop_labels`, clips with per-pose-row `annotations/<clip>.jsonl`: the simulator writes them, a
detector pipeline could for real video): a window is labelled *must stand* when the walker stands at one of its
next two label steps (moves less than `STAND_STEPS` of a step in it: so the last second of walking up to the
stop counts, seen with a moving history) while a red (or amber) signal faces it ahead — a light in
the frame's annotations that faces the camera, at most `RED_AHEAD_M` away, its box's centre in the middle
`AHEAD_BAND` of the width. Standing for any other reason (a green too short to cross on, a crowd) is not a stop
at red, and walking up to a red light is not standing: the label asks the image, not the history, why.

History from GPS (`history_source="gps"`, expert clips with `gps/<clip>.csv`): the past positions come from
the fixes (linear between the two fixes around a grid time, never across a gap of more than two periods),
while the target and the waypoints come from the poses. The fixes (local metres through the dataset's
`geo_reference`) are brought into the segment's ground frame by the 2-D rotation and translation that best fit
them to the pose track (least squares over the segment); the history's heading is the poses' heading at t
(`gps_heading="poses"`) or the direction of the last two fixes (`"fixes"`, the reference's way).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from citywalker.config import ConfigError, to_dict
from citywalker.dataset.evalset import SCENARIOS, EvalSet, eval_set_path
from citywalker.dataset.format import Dataset, DatasetError
from citywalker.dataset.gps import interpolate_fixes, read_gps
from citywalker.geometry import (
    GeoReference,
    estimate_up,
    estimate_up_from_path,
    project_to_ground,
    to_agent_frame,
)
from citywalker.spec import CONTEXT, HORIZON

MIN_GPS_SPREAD_M = 2.0  # RMS spread of a segment's fixes below which the GPS ↔ pose rotation is not fitted
STAND_STEPS = 0.3  # a walker moving less than this share of a step to its next label step stands
RED_AHEAD_M = 20.0  # a red signal this close (metres, the annotation's distance) can hold the walker
AHEAD_BAND = (0.2, 0.8)  # … when its box's centre lies in this band of the image width


@dataclass
class SampleConfig:
    """How windows, targets, arrival labels and input noise are drawn (defaults: the paper's reference).

    Attributes:
        label_rate_hz: rate of the label grid; None = the dataset's `label_rate_hz` (1 Hz by default).
        context: past positions (and frames) of a window, t−context+1 … t (the paper: 5).
        horizon: future waypoints of a window, t+1 … t+horizon (the paper: 5).
        grid_tolerance: how far (fraction of a label period) a pose row may lie from a grid time.
        stride: label steps between the current steps of consecutive windows (reference: 5).
        arrived_prob: probability that a sample is drawn as arrived.
        arrived_steps: inclusive range of target offsets (label steps after t) for arrived samples.
        target_steps: inclusive range of target offsets for samples not yet arrived.
        target_beyond_end: near a segment end, cut the offset range to the steps left (`truncate`) or skip
            windows without room for `target_steps[1]` (`skip`).
        noise_std: σ of the Gaussian noise on the past positions t−4..t−1, step units (training only; eval sets
            draw it once).
        heading_aug_prob: share of training draws whose target and future waypoints are rotated about the current
            position (see the module docstring); 0 = off. Evaluation sets are never augmented.
        heading_aug_deg: largest rotation of the heading augmentation, degrees.
        heading_aug_max_steps: rotate only draws whose target lies at most this many label steps ahead; None =
            any (see the module docstring).
        target_noise_std: σ of the Gaussian noise on the target, step units (training draws only); 0 = off.
        route_target_prob: share of training draws whose target is moved onto the clip's route; 0 = off.
        stop_labels: label each window whether the walker must stand at a red light (see the module docstring).
        history_source: past positions from the poses or from the clip's GPS fixes.
        gps_heading: heading of a GPS history: the poses' heading at t or the direction of the last two fixes.
        min_step_length: segments whose mean step is not above this (standing still) give no samples.
        up: gravity estimate per segment: the plane the camera centres move in, checked by the cameras' mean up
            (`path`, robust to a constant camera pitch), or the cameras' mean up alone (`camera`).
    """

    label_rate_hz: float | None = None
    context: int = CONTEXT
    horizon: int = HORIZON
    grid_tolerance: float = 0.25
    stride: int = 5
    arrived_prob: float = 0.3
    arrived_steps: tuple[int, int] = (5, 10)
    target_steps: tuple[int, int] = (11, 50)
    target_beyond_end: Literal["truncate", "skip"] = "truncate"
    noise_std: float = 0.1
    heading_aug_prob: float = 0.0
    heading_aug_deg: float = 25.0
    heading_aug_max_steps: int | None = None
    target_noise_std: float = 0.0
    route_target_prob: float = 0.0
    stop_labels: bool = False
    history_source: Literal["poses", "gps"] = "poses"
    gps_heading: Literal["poses", "fixes"] = "poses"
    min_step_length: float = 1e-6
    up: Literal["path", "camera"] = "path"

    def validate(self) -> None:
        if self.label_rate_hz is not None and self.label_rate_hz <= 0:
            raise ConfigError(f"label_rate_hz must be positive, got {self.label_rate_hz}")
        if self.context < 2 or self.horizon < 1:
            raise ConfigError(f"context must be ≥ 2 and horizon ≥ 1, got {self.context}, {self.horizon}")
        if not 0 < self.grid_tolerance < 0.5:
            raise ConfigError(f"grid_tolerance must be in (0, 0.5), got {self.grid_tolerance}")
        if self.stride < 1:
            raise ConfigError(f"stride must be ≥ 1, got {self.stride}")
        if not 0 <= self.arrived_prob <= 1:
            raise ConfigError(f"arrived_prob must be in [0, 1], got {self.arrived_prob}")
        a0, a1 = self.arrived_steps
        b0, b1 = self.target_steps
        if not (1 <= a0 <= a1 < b0 <= b1):
            raise ConfigError(
                f"need 1 ≤ arrived_steps[0] ≤ arrived_steps[1] < target_steps[0] ≤ target_steps[1], "
                f"got arrived_steps={self.arrived_steps}, target_steps={self.target_steps}"
            )
        if self.noise_std < 0 or self.target_noise_std < 0:
            raise ConfigError(
                f"noise_std and target_noise_std must be ≥ 0, got {self.noise_std}, {self.target_noise_std}"
            )
        if not 0 <= self.route_target_prob <= 1:
            raise ConfigError(f"route_target_prob must be in [0, 1], got {self.route_target_prob}")
        if not 0 <= self.heading_aug_prob <= 1 or not 0 <= self.heading_aug_deg <= 180:
            raise ConfigError(
                f"need heading_aug_prob in [0, 1] and heading_aug_deg in [0, 180], got {self.heading_aug_prob}, "
                f"{self.heading_aug_deg}"
            )
        if self.heading_aug_max_steps is not None and self.heading_aug_max_steps < 1:
            raise ConfigError(f"heading_aug_max_steps must be ≥ 1 or None, got {self.heading_aug_max_steps}")

    def __post_init__(self) -> None:
        self.arrived_steps = tuple(self.arrived_steps)  # type: ignore[assignment]
        self.target_steps = tuple(self.target_steps)  # type: ignore[assignment]
        self.validate()

    def min_future(self) -> int:
        """Label steps a window needs after t."""
        return self.target_steps[1] if self.target_beyond_end == "skip" else self.target_steps[0]


@dataclass(frozen=True)
class Track:
    """One contiguous label-rate run of a clip segment. Arrays have one entry per grid step (M,).

    rows: pose-row indices (= feature rows); t: source seconds; xy (M, 2) and heading: ground-plane positions
    (segment units) and camera headings (radians from the ground +y towards +x); history_xy / history_heading:
    what the past positions are built from (= xy / heading, or GPS, NaN where no fix); step_length: the
    segment's mean step (metres or VO units); flags (M, 6) bool in SCENARIOS order, or None; route_xy (M, 2):
    where each position projects onto the clip's route (ground frame), or None; stop (M,) bool: must stand at
    a red light (`SampleConfig.stop_labels`), or None.
    """

    clip_id: str
    segment: int
    rows: np.ndarray
    t: np.ndarray
    xy: np.ndarray
    heading: np.ndarray
    history_xy: np.ndarray
    history_heading: np.ndarray
    step_length: float
    flags: np.ndarray | None = None
    route_xy: np.ndarray | None = None
    stop: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.rows)


@dataclass
class Sample:
    """One drawn sample (agent frame at t, step units). Shapes (C = context, H = horizon): coords (C + 1, 2),
    waypoints (H, 2), obs_rows / obs_times (C,), future_rows / future_times (H,). `target_offset` = label steps
    from t to the target, `target_row` the pose row of the walked position it was taken from."""

    clip_id: str
    t: float
    coords: np.ndarray
    waypoints: np.ndarray
    arrival: float
    target_offset: int
    obs_rows: np.ndarray
    future_rows: np.ndarray
    obs_times: np.ndarray
    future_times: np.ndarray
    step_length: float
    flags: np.ndarray | None = None
    stop: float | None = None
    target_row: int = -1


# ---------------------------------------------------------------------------------------------- grid


def label_grid(times: np.ndarray, rate_hz: float, tolerance: float) -> np.ndarray:
    """Row index (or −1) for each grid time t0 + j / rate over a segment's times (N,), t0 = times[0].

    A grid time takes the nearest row within `tolerance` periods; −1 marks a grid time with no such row.
    """
    times = np.asarray(times, dtype=np.float64)
    if len(times) == 0:
        return np.zeros(0, dtype=np.int64)
    period = 1.0 / rate_hz
    n = int(math.floor((times[-1] - times[0]) / period + tolerance)) + 1
    grid = times[0] + np.arange(n) * period
    after = np.searchsorted(times, grid)
    lo = np.clip(after - 1, 0, len(times) - 1)
    hi = np.clip(after, 0, len(times) - 1)
    pick = np.where(np.abs(times[lo] - grid) <= np.abs(times[hi] - grid), lo, hi)
    ok = np.abs(times[pick] - grid) <= tolerance * period + 1e-9
    return np.where(ok, pick, -1)


def _runs(picks: np.ndarray) -> list[np.ndarray]:
    """Split grid picks into runs of consecutive grid steps that all have a row."""
    out, cur = [], []
    for p in picks:
        if p < 0:
            if cur:
                out.append(np.asarray(cur))
            cur = []
        else:
            cur.append(p)
    if cur:
        out.append(np.asarray(cur))
    return out


def _fit_rotation(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """2-D rotation R and translation c minimising Σ |R·src + c − dst|² (no scale, no reflection)."""
    ms, md = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - ms, dst - md
    ang = math.atan2(float((a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]).sum()), float((a * b).sum()))
    c, s = math.cos(ang), math.sin(ang)
    r = np.array([[c, -s], [s, c]])
    return r, md - r @ ms


# ---------------------------------------------------------------------------------------------- tracks


def clip_tracks(dataset: Dataset, clip_id: str, config: SampleConfig) -> list[Track]:
    """The label-rate tracks of one clip, one or more per segment."""
    rate = config.label_rate_hz or dataset.info.label_rate_hz
    traj = dataset.poses(clip_id)
    segments = dataset.segments(clip_id)
    meta = dataset.meta(clip_id)
    flags_all = _meta_flags(meta, len(traj), dataset.path("meta", clip_id))
    gps = _clip_gps(dataset, clip_id) if config.history_source == "gps" else None
    route = _clip_route(dataset, clip_id, meta) if config.route_target_prob > 0 else None
    red_ahead = _red_ahead(dataset, clip_id, traj.t) if config.stop_labels else None
    tracks: list[Track] = []
    for si, seg in enumerate(segments):
        if seg.stop - seg.start < 2:
            continue
        poses = traj.poses[seg.start : seg.stop]
        times = traj.t[seg.start : seg.stop]
        up = estimate_up_from_path(poses) if config.up == "path" else estimate_up(poses)
        ground = project_to_ground(poses, up)
        runs = _runs(label_grid(times, rate, config.grid_tolerance))
        steps = [np.linalg.norm(np.diff(ground.xy[r], axis=0), axis=1) for r in runs if len(r) > 1]
        if not steps:
            continue
        step_length = float(np.concatenate(steps).mean())
        if not step_length > config.min_step_length:
            continue
        hist_xy_seg, hist_head_seg = ground.xy, ground.heading
        if gps is not None:
            hist_xy_seg, hist_head_seg = _gps_history(gps, times, ground.xy, ground.heading, rate, config)
        route_xy_seg = None
        if route is not None:
            route_xy_seg = _route_projection(route, poses[:, :2, 3], ground.xy, dataset.path("meta", clip_id))
        for r in runs:
            stop = None
            if red_ahead is not None:
                still = np.append(
                    np.linalg.norm(np.diff(ground.xy[r], axis=0), axis=1) < STAND_STEPS * step_length, False
                )
                stop = (still | np.append(still[1:], False)) & red_ahead[r + seg.start]
            tracks.append(
                Track(
                    clip_id=clip_id,
                    segment=si,
                    rows=r + seg.start,
                    t=times[r],
                    xy=ground.xy[r],
                    heading=ground.heading[r],
                    history_xy=hist_xy_seg[r],
                    history_heading=hist_head_seg[r],
                    step_length=step_length,
                    flags=None if flags_all is None else flags_all[r + seg.start],
                    route_xy=None if route_xy_seg is None else route_xy_seg[r],
                    stop=stop,
                )
            )
    if config.gps_heading == "fixes" and config.history_source == "gps":
        tracks = [_heading_from_fixes(tr) for tr in tracks]
    return tracks


def _clip_gps(dataset: Dataset, clip_id: str) -> tuple[np.ndarray, np.ndarray]:
    path = dataset.path("gps", clip_id)
    if not path.exists():
        raise DatasetError(f"{path}: history_source=gps but the clip has no GPS fixes")
    if dataset.info.geo_reference is None:
        raise DatasetError(f"{dataset.root / 'dataset.json'}: history_source=gps needs geo_reference [lat, lon]")
    rows = read_gps(path)
    ref = GeoReference(*dataset.info.geo_reference)
    return rows[:, 0], ref.to_local(rows[:, 1], rows[:, 2])


def _red_ahead(dataset: Dataset, clip_id: str, times: np.ndarray) -> np.ndarray:
    """(N,) bool per pose row: a red or amber signal faces the walker ahead in that row's annotation (see the
    module docstring); rows are matched by time."""
    path = dataset.path("annotations", clip_id)
    if not path.exists():
        raise DatasetError(f"{path}: stop_labels needs the clip's per-pose-row annotations")
    width = dataset.record(clip_id).width
    by_t: dict[float, bool] = {}
    for lineno, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
            lights = row.get("lights") or []
            red = any(
                lt.get("facing")
                and lt.get("state") in ("red", "yellow")
                and float(lt["dist"]) <= RED_AHEAD_M
                and AHEAD_BAND[0] <= (lt["box"][0] + lt["box"][2]) / 2 / width <= AHEAD_BAND[1]
                for lt in lights
            )
            by_t[round(float(row["t"]), 3)] = red
        except (json.JSONDecodeError, KeyError, TypeError, ValueError, IndexError) as e:
            raise DatasetError(f"{path}:{lineno}: not an annotation row with lights: {e}") from e
    missing = [t for t in np.round(times, 3) if float(t) not in by_t]
    if missing:
        raise DatasetError(f"{path}: no annotation row at t = {missing[0]:.3f} s (stop_labels needs one per pose)")
    return np.array([by_t[float(t)] for t in np.round(times, 3)], dtype=bool)


def _clip_route(dataset: Dataset, clip_id: str, meta: dict[str, Any]) -> np.ndarray:
    """The clip's route (R, 2) in east / north metres of the dataset's geo_reference."""
    path = dataset.path("meta", clip_id)
    route = np.asarray(meta.get("route", []), dtype=np.float64)
    if route.ndim != 2 or route.shape[1] != 2 or len(route) < 2:
        raise DatasetError(f"{path}: route_target_prob > 0 needs a `route` of ≥ 2 [lat, lon] waypoints")
    if dataset.info.geo_reference is None:
        raise DatasetError(f"{dataset.root / 'dataset.json'}: route_target_prob > 0 needs geo_reference [lat, lon]")
    return GeoReference(*dataset.info.geo_reference).to_local(route[:, 0], route[:, 1])


def _route_projection(route: np.ndarray, world_xy: np.ndarray, ground_xy: np.ndarray, path: Path) -> np.ndarray:
    """Where each of a segment's positions projects onto the route, in the segment's ground frame (N, 2).

    The route is in the poses' east / north frame; the 2-D rotation from the poses' (x, y) to the ground frame
    brings it over. Positions are projected in order, each within 15 m ahead of the last projection, so a route
    that passes near itself (a turn, a crossing and back) is not jumped along."""
    r, c = _fit_rotation(world_xy, ground_xy)
    if np.abs(world_xy @ r.T + c - ground_xy).max() > 0.05:
        raise DatasetError(f"{path}: the poses are not level east / north metres, so the route cannot be placed")
    a, b = route[:-1] @ r.T + c, route[1:] @ r.T + c
    seg = b - a
    seg_len = np.maximum(np.linalg.norm(seg, axis=1), 1e-9)
    s0 = np.concatenate([[0.0], np.cumsum(seg_len)[:-1]])
    out, s_last = np.empty_like(ground_xy), None
    for i, p in enumerate(ground_xy):
        u = np.clip(((p - a) * seg).sum(axis=1) / seg_len**2, 0.0, 1.0)
        foot = a + u[:, None] * seg
        d = np.linalg.norm(p - foot, axis=1)
        s = s0 + u * seg_len
        if s_last is not None:
            d = np.where((s >= s_last - 1.0) & (s <= s_last + 15.0), d, np.inf)
        k = int(np.argmin(d)) if np.isfinite(d).any() else int(np.argmin(np.abs(s - s_last)))
        out[i], s_last = foot[k], float(s[k])
    if float(np.median(np.linalg.norm(out - ground_xy, axis=1))) > 5.0:
        raise DatasetError(f"{path}: the route lies more than 5 m from the walked path (median); wrong geo_reference?")
    return out


def _gps_history(
    gps: tuple[np.ndarray, np.ndarray],
    times: np.ndarray,
    xy: np.ndarray,
    heading: np.ndarray,
    rate: float,
    config: SampleConfig,
) -> tuple[np.ndarray, np.ndarray]:
    """GPS positions at a segment's row times, in the segment's ground frame; NaN where there is no fix."""
    en = interpolate_fixes(gps[0], gps[1], times, max_gap=2.0 / rate)
    ok = np.isfinite(en).all(axis=1)
    out = np.full_like(xy, np.nan)
    if ok.sum() >= 2 and np.sqrt(((en[ok] - en[ok].mean(axis=0)) ** 2).sum(axis=1).mean()) >= MIN_GPS_SPREAD_M:
        r, c = _fit_rotation(en[ok], xy[ok])
        out[ok] = en[ok] @ r.T + c
    return out, heading.copy()


def _heading_from_fixes(tr: Track) -> Track:
    """Heading at each step from the previous history position to the current one (poses' heading where the
    two coincide or the previous one is missing)."""
    d = np.diff(tr.history_xy, axis=0)
    head = tr.heading.copy()
    good = np.isfinite(d).all(axis=1) & (np.linalg.norm(np.nan_to_num(d), axis=1) > 1e-6)
    head[1:][good] = np.arctan2(d[good, 0], d[good, 1])
    return dataclasses.replace(tr, history_heading=head)


def _meta_flags(meta: dict[str, Any], n_rows: int, path) -> np.ndarray | None:
    """Per-row scenario flags stored in the clip's meta (`scenario_flags`: {order, rows}), in SCENARIOS order."""
    sf = meta.get("scenario_flags")
    if sf is None:
        return None
    order = list(sf.get("order", []))
    if sorted(order) != sorted(SCENARIOS):
        raise DatasetError(f"{path}: scenario_flags.order must name {list(SCENARIOS)}, got {order}")
    rows = np.asarray(sf.get("rows", []), dtype=bool)
    if rows.shape != (n_rows, len(SCENARIOS)):
        raise DatasetError(f"{path}: scenario_flags.rows must be ({n_rows}, 6), got {rows.shape}")
    return rows[:, [order.index(s) for s in SCENARIOS]]


# ---------------------------------------------------------------------------------------------- index


@dataclass
class SampleIndex:
    """All windows of a set of clips: `windows` (N, 2) int = (track index, current step j in that track)."""

    tracks: list[Track]
    windows: np.ndarray
    config: SampleConfig
    info: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.windows)

    @classmethod
    def build(
        cls, dataset: Dataset, split: str | None, config: SampleConfig, clip_ids: list[str] | None = None
    ) -> SampleIndex:
        """Windows of the `ok` clips of `split` (None = all), in clip order."""
        ids = clip_ids if clip_ids is not None else [r.id for r in dataset.records(status="ok", split=split)]
        tracks = [tr for cid in sorted(ids) for tr in clip_tracks(dataset, cid, config)]
        return cls.from_tracks(tracks, config, {"dataset": str(dataset.root), "split": split})

    @classmethod
    def from_tracks(cls, tracks: list[Track], config: SampleConfig, info: dict | None = None) -> SampleIndex:
        wins = []
        need, c = max(config.horizon, config.min_future()), config.context
        for ti, tr in enumerate(tracks):
            hist_ok = np.isfinite(tr.history_xy).all(axis=1)
            for j in range(c - 1, len(tr) - need, config.stride):
                if hist_ok[j - c + 1 : j + 1].all():
                    wins.append((ti, j))
        windows = np.asarray(wins, dtype=np.int64).reshape(-1, 2)
        return cls(tracks, windows, config, dict(info or {}))

    def draw(self, i: int, rng: np.random.Generator, noise: bool = True, augment: bool = False) -> Sample:
        """Draw sample i: target offset, arrival, (if `noise`) input noise and (if `augment`) the heading
        augmentation from `rng`."""
        ti, j = (int(v) for v in self.windows[i])
        return draw_sample(self.tracks[ti], j, rng, self.config, noise, augment)


def draw_sample(
    tr: Track, j: int, rng: np.random.Generator, config: SampleConfig, noise: bool = True, augment: bool = False
) -> Sample:
    """The sample at step j of a track. Random draws, in order: arrived?, target offset, 4×2 noise values, then
    (only with `augment` and a route) on the route?, then (only with `augment` and `heading_aug_prob` > 0)
    augmented? and, if so and the target is within `heading_aug_max_steps`, δ, then (only with `augment` and
    `target_noise_std` > 0) the 2 target noise values."""
    arrived = bool(rng.random() < config.arrived_prob)
    lo, hi = config.arrived_steps if arrived else config.target_steps
    hi = min(hi, len(tr) - 1 - j)
    k = int(rng.integers(lo, hi + 1))
    s, first, last = tr.step_length, j - config.context + 1, j + 1 + config.horizon
    past = to_agent_frame(tr.history_xy[first : j + 1], tr.history_xy[j], tr.history_heading[j]) / s
    if noise and config.noise_std > 0:
        past[:-1] += rng.normal(0.0, config.noise_std, size=(config.context - 1, 2))
    target = to_agent_frame(tr.xy[j + k], tr.xy[j], tr.heading[j]) / s
    future = to_agent_frame(tr.xy[j + 1 : last], tr.xy[j], tr.heading[j]) / s
    if augment and tr.route_xy is not None and rng.random() < config.route_target_prob:
        target = to_agent_frame(tr.route_xy[j + k], tr.xy[j], tr.heading[j]) / s
    near = config.heading_aug_max_steps is None or k <= config.heading_aug_max_steps
    if augment and config.heading_aug_prob > 0 and rng.random() < config.heading_aug_prob and near:
        d = math.radians(rng.uniform(-config.heading_aug_deg, config.heading_aug_deg))
        rot = np.array([[math.cos(d), math.sin(d)], [-math.sin(d), math.cos(d)]])  # turns by d towards +x
        target, future = target @ rot.T, future @ rot.T
    if augment and config.target_noise_std > 0:
        target = target + rng.normal(0.0, config.target_noise_std, size=2)
    return Sample(
        clip_id=tr.clip_id,
        t=float(tr.t[j]),
        coords=np.concatenate([past, target[None]]).astype(np.float32),
        waypoints=future.astype(np.float32),
        arrival=float(arrived),
        target_offset=k,
        obs_rows=tr.rows[first : j + 1].copy(),
        future_rows=tr.rows[j + 1 : last].copy(),
        obs_times=tr.t[first : j + 1].copy(),
        future_times=tr.t[j + 1 : last].copy(),
        step_length=s,
        flags=None if tr.flags is None else tr.flags[j].copy(),
        stop=None if tr.stop is None else float(tr.stop[j]),
        target_row=int(tr.rows[j + k]),
    )


# ---------------------------------------------------------------------------------------------- eval sets


def build_eval_set(dataset: Dataset, split: str, seed: int, config: SampleConfig | None = None) -> EvalSet:
    """Draw every window of `split` once with `seed` (targets, arrival, input noise) → an EvalSet.

    Same dataset, split, seed and config → identical arrays. Scenario flags are filled when every clip's meta
    carries `scenario_flags` (expert data imported with its labels); otherwise `citywalker scenarios` adds them.
    """
    config = config or SampleConfig()
    index = SampleIndex.build(dataset, split, config)
    if len(index) == 0:
        raise DatasetError(f"{dataset.root}: no samples in split {split!r} (clips too short or none in the split)")
    rng = np.random.default_rng(seed)
    samples = [index.draw(i, rng, noise=True) for i in range(len(index))]
    have_flags = all(s.flags is not None for s in samples)
    return EvalSet(
        clip_ids=np.array([s.clip_id for s in samples]),
        t=np.array([s.t for s in samples]),
        obs_rows=np.stack([s.obs_rows for s in samples]),
        future_rows=np.stack([s.future_rows for s in samples]),
        obs_times=np.stack([s.obs_times for s in samples]),
        coords=np.stack([s.coords for s in samples]),
        waypoints=np.stack([s.waypoints for s in samples]),
        arrival=np.array([s.arrival for s in samples], dtype=np.float32),
        step_length=np.array([s.step_length for s in samples]),
        flags=np.stack([s.flags for s in samples]) if have_flags else None,
        target_rows=np.array([s.target_row for s in samples], dtype=np.int64),
        flag_source=dataset.meta(samples[0].clip_id).get("scenario_flags", {}).get("source") if have_flags else None,
        info={
            "seed": seed,
            "split": split,
            "dataset": str(dataset.root),
            "sample_config": to_dict(config),
            "label_rate_hz": config.label_rate_hz or dataset.info.label_rate_hz,
        },
    )


TRAINING_ONLY_FIELDS = (
    "route_target_prob",
    "heading_aug_prob",
    "heading_aug_deg",
    "heading_aug_max_steps",
    "target_noise_std",
    "stop_labels",
)
"""`SampleConfig` fields that change only training draws (`augment=True`) or labels an evaluation set does not
store: a set drawn under other values of these is the same set."""


def eval_identity(sample_config: dict[str, Any]) -> dict[str, Any]:
    """The part of a sample config (as a dict) that decides an evaluation set's arrays."""
    return {k: v for k, v in sample_config.items() if k not in TRAINING_ONLY_FIELDS}


def write_eval_set(
    dataset: Dataset, split: str, seed: int = 0, config: SampleConfig | None = None, overwrite: bool = False
) -> tuple[Path, bool]:
    """Build `eval/<split>.npz` once; returns (path, built). An existing set is kept when it was drawn with the
    same seed and a sample config that draws the same arrays (`eval_identity`), refused (DatasetError) when
    not, unless `overwrite` (which drops any scenario flags stored with it)."""
    config = config or SampleConfig()
    path = eval_set_path(dataset.root, split)
    if path.exists() and not overwrite:
        old = EvalSet.load(path).info
        if old.get("seed") == seed and eval_identity(old.get("sample_config") or {}) == eval_identity(to_dict(config)):
            return path, False
        raise DatasetError(
            f"{path}: drawn with seed {old.get('seed')} and another sample config; pass overwrite to redraw it "
            "(its scenario flags are then dropped)"
        )
    build_eval_set(dataset, split, seed, config).save(path)
    return path, True
