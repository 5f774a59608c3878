"""The default VO backend: OpenCV feature tracking with a local map, so a clip is one consistently scaled trajectory.

Why this design: chaining two-view essential matrices gives unit-length steps with no common scale. Here the
first two views with enough parallax fix the scale once (their baseline = 1 unit); every later frame is located by
PnP against triangulated map points, and new points are triangulated from located keyframes, so the scale carries
through the whole segment.

Per frame: Shi–Tomasi corners tracked by pyramidal Lucas–Kanade and re-tracked from the last keyframe's image
(so tracks drift from keyframe to keyframe, not frame by frame) → PnP + RANSAC against the tracks that have 3-D
points → Levenberg–Marquardt refinement on the inliers. A new keyframe is made when the image motion not explained
by rotation exceeds `kf_parallax_px`, or few 3-D points remain: pending tracks are triangulated (cheirality,
reprojection and ray-angle checks), new corners are detected in empty image areas, and the last `ba_window`
keyframes are bundle-adjusted with every map point they see at least twice (whether or not its track is still
alive); the window's oldest two keyframes stay fixed, so the scale passes from window to window through shared
points rather than through PnP alone. Every pose row hangs from the keyframe before it and follows its adjustment.
Frames seen before initialisation are located by PnP once the map exists; so are the frames of earlier attempts
that gave up (the reference view faded, or no parallax came in time), tracked backwards from the first keyframe
while they still see its points, so that a walker who stood still or was passed close by at the start of a
segment is not left out. Tracking loss (few inliers, a cut, a
black frame, no parallax for too long) ends the segment with that reason, and the next frame starts a new one.

Self-calibration: geometry runs on pixels undistorted with the camera's radial terms (OpenCV's model, normalised
coordinates). A focal length or distortion that is off bends the image motion of a rotation in a way no pose can
explain, and a monocular tracker absorbs it as scale drift in turns (KITTI's rectified frames keep k1 ≈ +0.02;
with k1 = 0 the dev sequence's scale drifts ~15 % through its 90° turn). So the intrinsics the clip does not state
(`ClipSpan.calibrate`) are estimated by a bundle adjustment of the latest `calib_window` keyframes with shared
intrinsics and a prior around the start camera, whenever the motion makes them observable: first at
`calib_min_keyframes`, again when the window doubled or its keyframes' viewing directions span
`calib_rotation_gain` times the last run's, and at the end of a segment. Each run adds one radial term more than
the images supported so far and keeps only what they determined (`_Calibration`); a clip's first run starts from
an epipolar scan of raw tracks for k1 (`radial_scan`), and a segment's first frames are tracked again when the
camera moved beyond its uncertainty while they were tracked. The estimate carries from segment to segment.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from typing import Any

import cv2
import numpy as np

from citywalker.camera import Intrinsics
from citywalker.config import to_dict
from citywalker.geometry import rot_angle_deg
from citywalker.odometry.base import ClipSpan, OdometryBackend, OdometryResult, TrackedSegment, register_backend
from citywalker.odometry.bundle import INTRINSIC_DIMS, Adjustment, IntrinsicsPrior, bundle_adjust
from citywalker.odometry.flow import corners_away_from, track_lk
from citywalker.odometry.radial_scan import scan_k1
from citywalker.odometry.rotation_fit import LENS_TERMS, RotationFit, fit_rotation
from citywalker.odometry.standing import END_REASON as STANDING
from citywalker.odometry.standing import StandingRuns

RADIAL = ("k1", "k2", "k3")  # radial distortion terms, in the order a self-calibration adds them
MIN_CALIB_KEYFRAMES = 4  # fewer keyframes than this are never self-calibrated on
CONDITIONING_MARGIN = 2.0  # see _Calibration.improves
# the two fixed keyframes of a sliding adjustment window must be at least this share of its extent apart
MIN_FIXED_BASELINE = 0.05
# a reference view that is fading (under 60 % of its tracks left) initialises only when this share of the tracks
# left fits the essential matrix (its first two keyframes stay fixed for good: a weak pair is never corrected)
FADING_INLIER_SHARE = 0.5
# map positions this share of the near depth apart may be one place (see _calibrate_on_turn)
STANDING_DEPTH_SHARE = 0.05
TURN_GAIN = 1.5  # a turn on the spot is calibrated on again once it is this many times as wide as the last


@dataclass
class OpenCVVOConfig:
    """Parameters of the OpenCV backend. Distances between corners and parallax thresholds are pixels of a
    640 px wide frame (scaled to the working width); tracking and reprojection thresholds are pixels as they are.

    Attributes:
        max_features: corners kept per image.
        min_distance: pixels (at 640 px width) between corners.
        quality: Shi–Tomasi quality level (fraction of the strongest corner response).
        lk_window: Lucas–Kanade window (pixels).
        lk_levels: pyramid levels above the full image.
        fb_max_px: forward–backward tracking error above which a track is dropped (0: no backward pass; the
            re-tracking from the keyframe then is the consistency check).
        ransac_px: essential-matrix RANSAC threshold (initialisation).
        pnp_px: PnP RANSAC reprojection threshold.
        reproj_max_px: largest reprojection error of a new triangulated point.
        init_parallax_px: median image motion not explained by rotation that initialisation needs.
        rotation_px: two views whose motion a rotation explains to within this median (pixels at 640 px width),
            with the lens terms the clip does not state fitted as well (`rotation_fit`), show no parallax: the
            map does not start from them, a turn on the spot self-calibrates from them, and frames no map
            locates are posed by rotation alone while it explains them frame to frame (`standing`).
        turn_calib_deg: a segment's camera that turned this far on the spot self-calibrates from the turn.
        turn_frames: how many frames back a turn on the spot is looked for.
        kf_parallax_px: median image motion not explained by rotation, since the last keyframe, that makes a
            new keyframe (so keyframes are spaced by baseline, not by turning).
        kf_min_points: fewer 3-D points than this in view makes a new keyframe.
        min_angle_deg: smallest angle between the two rays of a triangulated point.
        min_inliers: fewer PnP / essential-matrix inliers than this is tracking loss.
        cut_fraction: losing more than this fraction of tracks in one frame is a cut.
        cut_ncc: a frame whose 32×18 thumbnail correlates less than this with the previous frame's is a cut
            (a change of scene: KITTI at 2.5 Hz stays above 0.3); so is tracking lost below twice this.
        black_level: frames whose mean luma is below this are black.
        flat_std: frames whose luma standard deviation (of a 64×36 thumbnail) is below this are blank.
        max_init_frames: frames to wait for parallax before restarting initialisation.
        backfill_frames: frames of a segment's earlier, abandoned initialisation attempts kept (the latest ones)
            to be located backwards from the first keyframe once initialisation succeeds (0: none).
        min_segment_poses: segments shorter than this are dropped (too short to be a trajectory).
        pure_rotation_deg: a frame turning more than this with almost no parallax counts as pure rotation.
        refine_to_keyframe: re-track each point from the last keyframe's image (less drift than chaining).
        refine_max_px: largest disagreement between chained and re-tracked positions before a track is dropped.
        retriangulate: at each keyframe, re-triangulate mapped points from their birth keyframe to the new one
            when the rays are now `retriangulate_gain` times wider apart (a better-conditioned depth). Off by
            default: the window adjustment refines the points; it helped only without adjustment (docs/labeling.md).
        retriangulate_gain: how much wider the rays must be before a point is replaced.
        ba_window: keyframes refined together by bundle adjustment at each new keyframe (< 3: off); the oldest
            two stay fixed. 6 costs ~25 % of the backend's time at 640 px, 5 Hz.
        ba_iterations: most Levenberg–Marquardt steps per adjustment (it stops earlier once a step gains < 0.3 %).
        calib_min_keyframes: a segment's first self-calibration runs once it has this many keyframes.
        calib_window: keyframes (the latest ones) a self-calibration adjusts together with the intrinsics.
        calib_iterations: most Levenberg–Marquardt steps per self-calibration.
        calib_rotation_gain: a calibration window whose keyframes' viewing directions span this many times the
            angle of the last run's window is worth a new run (rotation is what makes the focal length
            observable); so is a window that doubled since the last run (while windows grow to `calib_window`),
            and the last window of a segment.
        focal_prior: standard deviation of the prior on the focal length, log units (0.5: a factor of 1.65),
            around the default or given one.
        k1_prior, k2_prior, k3_prior: standard deviations of the priors on the radial terms (normalised units),
            around 0 or the given values.
        min_confidence: a focal length is estimated only when it is this sure: 1 − posterior std / prior std
            (the share of the prior's uncertainty the images removed); else the start value stays (a fallback).
        distortion_significance: a radial term is estimated only when it moved this many posterior standard
            deviations from its start (so k2 and k3 are used where they pay); else it stays at its start.
        calib_points: map points (evenly spread) a self-calibration adjusts; the rest are refined after it.
        scan_gain: the first self-calibration of a clip starts from the k1 of an epipolar scan of raw tracks
            (`radial_scan`) when that lowers the scan's cost to this fraction of the start value's.
        calib_replay_frames: the first frames of a segment are kept until this many (or the segment ends); when
            a self-calibration moved the camera by more than its standard deviation while they were tracked, they
            are tracked again with the new camera and calibrated on again.
        calib_replays: most times a segment's first frames are tracked again.
        std_inflation: factor on the adjustment's posterior standard deviations of intrinsics before they are
            judged or reported (tracks are not independent measurements; docs/labeling.md).
        seed: OpenCV's random seed for RANSAC, set at the start of every clip (reproducible poses).
        max_width: frames wider than this are scaled down first.
    """

    max_features: int = 600
    min_distance: int = 6
    quality: float = 0.001
    lk_window: int = 11
    lk_levels: int = 4
    fb_max_px: float = 0.0
    ransac_px: float = 1.0
    pnp_px: float = 2.0
    reproj_max_px: float = 2.0
    init_parallax_px: float = 6.0
    rotation_px: float = 0.5
    turn_calib_deg: float = 6.0
    turn_frames: int = 10
    kf_parallax_px: float = 12.0
    kf_min_points: int = 150
    min_angle_deg: float = 1.0
    min_inliers: int = 30
    cut_fraction: float = 0.9
    cut_ncc: float = 0.25
    black_level: float = 12.0
    flat_std: float = 3.0
    max_init_frames: int = 30
    backfill_frames: int = 75
    min_segment_poses: int = 3
    pure_rotation_deg: float = 0.5
    refine_to_keyframe: bool = True
    refine_max_px: float = 2.0
    retriangulate: bool = False
    retriangulate_gain: float = 1.5
    ba_window: int = 6
    ba_iterations: int = 5
    calib_min_keyframes: int = 8
    calib_window: int = 24
    calib_iterations: int = 12
    calib_rotation_gain: float = 1.5
    focal_prior: float = 0.5
    k1_prior: float = 0.2
    k2_prior: float = 0.05
    k3_prior: float = 0.02
    min_confidence: float = 0.5
    distortion_significance: float = 3.0
    std_inflation: float = 4.0
    calib_points: int = 1000
    calib_replay_frames: int = 64
    calib_replays: int = 2
    scan_gain: float = 0.8
    seed: int = 0
    max_width: int | None = 1280


@register_backend("opencv", config=OpenCVVOConfig)
class OpenCVVO(OdometryBackend):
    """Monocular VO with OpenCV (CPU); see the module docstring."""

    gray = True

    def __init__(self, config: OpenCVVOConfig | None = None):
        super().__init__(config or OpenCVVOConfig())
        self.max_width = self.config.max_width

    def run(self, frames: Iterable[tuple[float, np.ndarray]], intrinsics: Intrinsics, clip: ClipSpan) -> OdometryResult:
        from threadpoolctl import threadpool_limits

        cv2.setRNGSeed(self.config.seed)  # RANSAC draws: the same clip gives the same poses in any process
        tracker = _Tracker(self.config, intrinsics, clip.calibrate)
        # one BLAS thread: the adjustments' small solves took 20–60× longer with OpenBLAS's threads on a busy core
        with threadpool_limits(1, user_api="blas"):
            for t, img in frames:
                tracker.step(t, img)
            tracker.finish("end")
        return OdometryResult(tracker.all_segments(), tracker.stats())


class _Tracker:
    def __init__(self, cfg: OpenCVVOConfig, camera: Intrinsics, free: tuple[str, ...]):
        self.cfg = cfg
        self.px = 1.0  # width / 640, set by the first frame
        self.thumb: np.ndarray | None = None  # normalised thumbnail of the previous frame (cut detection)
        self.ncc = 1.0
        self._set_camera(camera)
        sigma = {"f": cfg.focal_prior, "k1": cfg.k1_prior, "k2": cfg.k2_prior, "k3": cfg.k3_prior}
        unknown = [p for p in free if p not in sigma]
        if unknown:
            raise ValueError(f"opencv VO estimates f, k1 and k2, not {', '.join(unknown)}")
        self.calib = _Calibration(free, IntrinsicsPrior(camera, {p: sigma[p] for p in free}), cfg.std_inflation)
        self.lk = dict(
            winSize=(cfg.lk_window, cfg.lk_window),
            maxLevel=cfg.lk_levels,
            criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01),
        )
        self.segments: list[TrackedSegment] = []
        self.n_frames = self.n_black = self.n_unposed = self.n_dropped_segments = 0
        self.n_keyframes = self.n_pure_rotation = self.n_init_restarts = 0
        self.tracked: list[int] = []
        self.inlier_ratio: list[float] = []
        self.reasons: dict[str, int] = {}
        self.replay: _Replay | None = None  # the current segment's first frames, while they may be tracked again
        # (t, image) of the segment's abandoned initialisation attempts, oldest first; outlives `_reset` (a replay
        # starts at the last attempt and locates them again), let go when the segment ends
        self.abandoned: list[tuple[float, np.ndarray]] = []
        # frames no map was started for, posed by their rotation alone where it explains them (set at the first
        # frame, which gives the pixel scale)
        self.standing: StandingRuns | None = None
        self.replaying = False
        self._reset()

    def _set_camera(self, camera: Intrinsics) -> None:
        self.cam = camera  # in use: the start camera, then each self-calibration adopted
        self.k = camera.matrix()
        self.k_inv = np.linalg.inv(self.k)

    # ------------------------------------------------------------------ state
    def _reset(self) -> None:
        self.calib.new_segment()
        self.state = "empty"
        self.prev: np.ndarray | None = None
        self.pts = np.zeros((0, 2), np.float32)
        self.prev_pts = np.zeros((0, 2), np.float32)  # positions in the previous frame
        self.kf_pts = np.zeros((0, 2), np.float32)
        self.kf_of = np.zeros(0, np.int32)
        self.xyz = np.zeros((0, 3))
        self.ray_deg = np.zeros(0)  # angle between the rays each 3-D point was triangulated from
        self.last_kf_pts = np.zeros((0, 2), np.float32)
        self.tid = np.zeros(0, np.int64)
        self.next_id = 0
        self.kfs: list[np.ndarray] = []  # world-to-camera 3×4
        self.kf_imgs: dict[int, np.ndarray] = {}  # keyframe index → image, for keyframes that still have tracks
        self.kf_obs: list[tuple[np.ndarray, np.ndarray]] = []  # per keyframe: track ids (sorted), pixels
        self.kf_row: list[int] = []  # per keyframe: its row in the segment
        self.row_kf: list[int] = []  # per segment row: the keyframe its pose hangs from
        self.row_rel: list[np.ndarray] = []  # per segment row: its pose relative to that keyframe (3×4)
        self.map_tid = np.zeros(0, np.int64)  # every triangulated point still seen by a window keyframe (sorted)
        self.map_xyz = np.zeros((0, 3))
        self.seg_t: list[float] = []
        self.seg_poses: list[np.ndarray] = []  # world-to-camera 3×4
        self.buffer: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = []  # (t, ids, pixels, image) to init
        self.rvec = np.zeros(3)
        self.tvec = np.zeros(3)
        # the last frames' (pose, track ids, pixels), and the turn on the spot last calibrated on since a keyframe
        self.turn_hist: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self.turn_deg = 0.0

    def _keep(self, m: np.ndarray) -> None:
        for name in ("pts", "prev_pts", "kf_pts", "kf_of", "xyz", "ray_deg", "last_kf_pts", "tid"):
            setattr(self, name, getattr(self, name)[m])

    def finish(self, reason: str) -> None:
        """End the current segment (if any) with `reason`."""
        if self.state == "track":
            n = len(self.kfs)
            if not self.replaying and self.calib.due_at_end(self.cfg, n):  # a last window reaching the end
                self._calibrate(n)
            if self.replay is not None:
                # the frame that ends the segment starts the next one: a replay must not pose it in this one too
                self.replay.frames = [f for f in self.replay.frames if f[0] <= self.seg_t[-1]]
                self._replay_if_moved()
        if self.state == "init":
            self._stand(self.abandoned + [(tb, ib) for tb, _, _, ib in self.buffer])
        elif self.state == "track":
            if len(self.seg_t) >= self.cfg.min_segment_poses:
                wc = np.array([_inv34(p) for p in self._final_poses()])
                self.segments.append(TrackedSegment(np.array(self.seg_t), wc, reason))
                self.reasons[reason] = self.reasons.get(reason, 0) + 1
            else:
                self.n_dropped_segments += 1
                self.n_unposed += len(self.seg_t)
        self.abandoned = []
        self._reset()

    def all_segments(self) -> list[TrackedSegment]:
        """The map's segments and the standing runs, in time order."""
        segments = self.segments + (self.standing.segments if self.standing else [])
        return sorted(segments, key=lambda s: s.t[0])

    def stats(self) -> dict[str, Any]:
        segments = self.all_segments()
        return {
            "frames": self.n_frames,
            "poses": int(sum(len(s.t) for s in segments)),
            "segments": len(segments),
            "unposed_frames": self.n_unposed + (self.standing.unposed if self.standing else 0),
            "standing_frames": sum(len(s.t) for s in segments if s.end_reason == STANDING),
            "black_frames": self.n_black,
            "dropped_short_segments": self.n_dropped_segments,
            "keyframes": self.n_keyframes,
            "init_restarts": self.n_init_restarts,
            "pure_rotation_frames": self.n_pure_rotation,
            "tracked_points_mean": float(np.mean(self.tracked)) if self.tracked else 0.0,
            "inlier_ratio_mean": float(np.mean(self.inlier_ratio)) if self.inlier_ratio else 0.0,
            "end_reasons": dict(self.reasons),
            "calibration": self.calib.summary(self.cam),
        }

    # ------------------------------------------------------------------ per frame
    def step(self, t: float, img: np.ndarray) -> None:
        self.n_frames += 1
        if img.ndim == 3:
            img = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
        small = cv2.resize(img, (64, 36), interpolation=cv2.INTER_AREA).astype(np.float32)
        if small.mean() < self.cfg.black_level or small.std() < self.cfg.flat_std:
            self.n_black += 1
            self.thumb = None
            if self.state != "empty":
                self.finish("black_frame")
            return
        thumb = cv2.resize(small, (32, 18), interpolation=cv2.INTER_AREA)
        thumb = (thumb - thumb.mean()) / (thumb.std() + 1e-6)
        self.ncc = float((thumb * self.thumb).mean()) if self.thumb is not None else 1.0
        self.thumb = thumb
        if self.state == "empty":
            self.px = img.shape[1] / 640.0
            if self.standing is None:
                cfg = self.cfg
                dist = max(2, int(round(cfg.min_distance * self.px)))
                self.standing = StandingRuns(
                    self.lk,
                    cfg.max_features,
                    dist,
                    cfg.quality,
                    cfg.rotation_px * self.px,
                    cfg.min_inliers,
                    cfg.min_segment_poses,
                )
            self._start(t, img)
            return
        n_before = len(self.pts)
        if self.ncc < self.cfg.cut_ncc:
            self.finish("cut")
            self._start(t, img)
            return
        self._track(img)
        if n_before and len(self.pts) < (1 - self.cfg.cut_fraction) * n_before and n_before >= 2 * self.cfg.min_inliers:
            self.finish("cut")
            self._start(t, img)
            return
        if self.replay is not None:
            self.replay.frames.append((t, img))
        if self.state == "init":
            self._try_init(t, img)
        else:
            self._locate(t, img)
        self.prev = img
        rp = self.replay
        if rp is not None and not self.replaying:
            if rp.now and rp.replays < self.cfg.calib_replays:  # the k1 scan changed the camera: again, now
                self._replay(rp, keep=True)
            elif len(rp.frames) >= self.cfg.calib_replay_frames:
                self._replay_if_moved()

    def _counters(self) -> dict[str, Any]:
        names = ("n_frames", "n_black", "n_unposed", "n_dropped_segments", "n_keyframes", "n_pure_rotation")
        out: dict[str, Any] = {k: getattr(self, k) for k in (*names, "n_init_restarts")}
        lists = {"tracked": list(self.tracked), "inlier_ratio": list(self.inlier_ratio)}
        standing = self.standing.copy() if self.standing else None
        return out | lists | {"abandoned": list(self.abandoned), "standing": standing}

    def _replay_if_moved(self) -> None:
        """The segment's first frames are let go (the buffer is full, or the segment ends). Before that, while
        the camera moved beyond its uncertainty since they were tracked, they are calibrated on and tracked
        again, up to `calib_replays` times in all: a map built with one camera keeps the tracks that camera
        explains and loses the others, so each estimate leans towards the camera it was tracked with, and
        tracking again with the new one lets the next estimate see what the old one had lost."""
        rp = self.replay
        while rp is not None:
            n = len(self.kfs)
            if self.state == "track" and self.calib.free and n >= MIN_CALIB_KEYFRAMES and self.calib.last_run != n:
                self._calibrate(n)
            if rp.replays >= self.cfg.calib_replays or not self.calib.moved(rp.camera, self.cam):
                break
            self._replay(rp, keep=True)
        self.replay = None

    def _replay(self, rp: _Replay, keep: bool) -> None:
        """Track `rp`'s frames again from the segment's start with the camera in use (the statistics as before
        them); with `keep` the frames stay for one more replay, once the camera is better known. When the replay
        poses fewer of them than the first tracking did (a start that needed a lucky pair, a walker who then stood
        and turned: initialising again may not come until the walk goes on), the first tracking is kept, with the
        camera it led to."""
        posed, frames = self._posed(), {id(img): img for _, img in rp.frames}
        skip = ("replay", "abandoned")  # shared with the replay; the frames' images are shared, not copied
        first = copy.deepcopy({k: v for k, v in vars(self).items() if k not in skip}, frames)
        for k, v in rp.counters.items():
            setattr(self, k, v.copy() if isinstance(v, list | StandingRuns) else v)  # a copy: they grow in place
        self.replay = None
        self.replaying = True
        self.thumb = None
        self._reset()
        for t, img in rp.frames:
            self.step(t, img)
        self.replaying = False
        if self._posed() < posed:
            vars(self).update(first)
        rp.now, rp.camera, rp.replays = False, self.cam, rp.replays + 1
        self.replay = rp if keep else None
        n = len(self.kfs)
        self.calib.resume(None if keep else n, self._view_span(max(0, n - self.cfg.calib_window)))

    def _posed(self) -> int:
        """Rows posed so far in the clip (finished segments and the current one)."""
        return sum(len(s.t) for s in self.segments) + len(self.seg_t) + (self.standing.posed if self.standing else 0)

    def _start(self, t: float, img: np.ndarray) -> None:
        self._reset()
        if not self.replaying and self.calib.free and self.cfg.calib_replay_frames > 0:
            counters = self._counters() | {"n_frames": self.n_frames - 1}  # as before this frame
            self.replay = _Replay(self.cam, counters, [(t, img)])
        self.prev = img
        self.kfs = [np.hstack([np.eye(3), np.zeros((3, 1))])]
        self._detect(img, kf_index=0)
        self.state = "init"
        self.buffer = [(t, self.tid.copy(), self.pts.copy(), img)]

    def _detect(self, img: np.ndarray, kf_index: int) -> None:
        self.kf_imgs = {kf_index: img}
        want = self.cfg.max_features - len(self.pts)
        if want < self.cfg.max_features // 4:
            return
        dist = max(2, int(round(self.cfg.min_distance * self.px)))
        c = corners_away_from(img, self.pts, want, self.cfg.quality, dist)
        if c is None:
            return
        c = c.astype(np.float32)
        n = len(c)
        self.pts = np.vstack([self.pts, c])
        self.prev_pts = np.vstack([self.prev_pts, c])
        self.kf_pts = np.vstack([self.kf_pts, c])
        self.last_kf_pts = np.vstack([self.last_kf_pts, c])
        self.kf_of = np.concatenate([self.kf_of, np.full(n, kf_index, np.int32)])
        self.xyz = np.vstack([self.xyz, np.full((n, 3), np.nan)])
        self.ray_deg = np.concatenate([self.ray_deg, np.zeros(n)])
        self.tid = np.concatenate([self.tid, np.arange(self.next_id, self.next_id + n)])
        self.next_id += n

    def _track(self, img: np.ndarray) -> None:
        """LK-track all points into `img`, dropping failed tracks; `prev_pts` keeps their previous positions."""
        if len(self.pts) == 0:
            return
        p1, ok = track_lk(self.prev, img, self.pts, self.lk, self.cfg.fb_max_px)
        h, w = img.shape[:2]
        ok &= (p1[:, 0] >= 0) & (p1[:, 0] < w - 1) & (p1[:, 1] >= 0) & (p1[:, 1] < h - 1)
        self.prev_pts = self.pts
        self._keep(ok)
        self.pts = p1[ok]
        if self.cfg.refine_to_keyframe and self.kf_imgs:
            self._refine(img)

    def _refine(self, img: np.ndarray) -> None:
        """Re-track every point from the last keyframe's image (the chained position as the start), so tracks
        drift only from keyframe to keyframe, not frame by frame; points whose two positions disagree are dropped.
        """
        ref = self.kf_imgs.get(len(self.kfs) - 1)
        if ref is None or ref is self.prev:
            return
        lk = dict(self.lk, flags=cv2.OPTFLOW_USE_INITIAL_FLOW, maxLevel=1)
        p, st, _ = cv2.calcOpticalFlowPyrLK(
            ref, img, self.last_kf_pts.reshape(-1, 1, 2), self.pts.reshape(-1, 1, 2).copy(), **lk
        )
        p = p.reshape(-1, 2)
        good = (st.ravel() == 1) & (np.linalg.norm(p - self.pts, axis=1) < self.cfg.refine_max_px)
        self.pts[good] = p[good]
        self._keep(good)

    # ------------------------------------------------------------------ initialisation
    def _try_init(self, t: float, img: np.ndarray) -> None:
        """Initialise from the first frame of the attempt and this one when they allow it; else start a new
        attempt here when too few tracks are left, the wait is too long, or the reference view is fading (a
        fading view that still gives a good pair is used first: walking at 5 Hz, the near half of the tracks
        can leave the view within one frame of plenty of parallax)."""
        cfg = self.cfg
        self.buffer.append((t, self.tid.copy(), self.pts.copy(), img))
        lost = len(self.pts) < 0.6 * len(self.buffer[0][1])  # the reference view is fading: start again here
        few = len(self.pts) < 2 * cfg.min_inliers
        if not few and self._initialise(FADING_INLIER_SHARE if lost else 0.0):
            return
        if few or len(self.buffer) > cfg.max_init_frames or lost:
            self.abandoned += [(tb, ib) for tb, _, _, ib in self.buffer[:-1]]
            drop = max(0, len(self.abandoned) - cfg.backfill_frames)
            self._stand(self.abandoned[:drop], end=False)  # the later ones may still be located by a map
            self.abandoned = self.abandoned[drop:]
            self.n_init_restarts += 1
            self._start(t, img)

    def _initialise(self, min_share: float) -> bool:
        """The two-view start: an essential matrix between the attempt's first frame and the latest, the map
        triangulated from it, and the frames between (and abandoned before) located against it."""
        cfg, img = self.cfg, self.buffer[-1][3]
        if np.median(np.linalg.norm(self.pts - self.kf_pts, axis=1)) < cfg.init_parallax_px * self.px:
            return False
        xa, xb = self._u(self.kf_pts), self._u(self.pts)
        e, mask = cv2.findEssentialMat(xa, xb, self.k, cv2.RANSAC, 0.999, cfg.ransac_px)
        if e is None or e.shape[0] < 3:
            return False
        e = e[:3]  # several solutions come stacked; the first is the best supported
        n, r, tv, mask = cv2.recoverPose(e, xa, xb, self.k, mask=mask)
        if n < max(cfg.min_inliers, min_share * len(xa)) or self._parallax(r, xa, xb) < cfg.init_parallax_px * self.px:
            return False  # mostly rotation so far: wait for more baseline
        if self._turned_only(r):
            return False  # a rotation seen through another lens: no parallax either
        p1 = np.hstack([r, tv.reshape(3, 1)])
        inl = mask.ravel() > 0
        xyz, good, _, ang = self._triangulate(self.kfs[0], p1, xa, xb)
        good &= inl
        if good.sum() < 2 * cfg.min_inliers:
            return False  # mostly rotation so far: wait for more baseline
        self.kf_obs = [(self.tid[inl].copy(), self.kf_pts[inl].copy())]
        self._keep(inl)
        self.xyz[good[inl]] = xyz[good][:, :]
        self.ray_deg[good[inl]] = ang[good]
        self.kfs.append(p1)
        self.n_keyframes += 2
        has = ~np.isnan(self.xyz[:, 0])
        earlier = self._backfill(self.xyz[has], self.kf_pts[has])
        for tb, pose in earlier:
            self._add_pose(tb, pose)
        self.kf_row = [len(earlier)]
        # locate the frames seen while waiting, by PnP against the new map
        pos = {int(i): k for k, i in enumerate(self.tid[has])}
        pts3 = self.xyz[has]
        last = len(self.buffer) - 1
        for j, (tb, ids, pb, _) in enumerate(self.buffer):
            if j == 0:
                self._add_pose(tb, self.kfs[0])
            elif j == last:
                self._add_pose(tb, p1)
            else:
                sel = np.array([k in pos for k in ids])
                idx = [pos[int(k)] for k in ids[sel]]
                pose = self._pnp(pts3[idx], self._u(pb[sel]), p1)
                if pose is not None:
                    self._add_pose(tb, pose)
                else:
                    self.n_unposed += 1
        self.buffer = []
        self.rvec, self.tvec = cv2.Rodrigues(r)[0].ravel(), tv.ravel().astype(np.float64)
        self.state = "track"
        self.last_kf_pts = self.pts.copy()
        self._detect(img, kf_index=1)
        self.kf_obs.append((self.tid.copy(), self.pts.copy()))
        self.kf_row.append(len(self.seg_t) - 1)
        return True

    def _turned_only(self, r: np.ndarray) -> bool:
        """Whether a rotation explains the motion from the attempt's first frame to this one with the lens terms
        the clip does not state fitted too (`rotation_fit`): the parallax under the lens in use may be its error."""
        free, sigma = self._lens_prior()
        if not free:
            return False
        fit = fit_rotation(self.kf_pts, self.pts, self.cam, free, sigma, rotation=r)
        if fit.at_bound or fit.unexplained_px >= self.cfg.rotation_px * self.px:
            return False
        if not self.replaying:  # a turn on the spot shows the lens as well as a map would (no depths to fit)

            def turn(free: tuple[str, ...]) -> RotationFit | None:
                again = fit_rotation(self.kf_pts, self.pts, self.cam, free, sigma, rotation=fit.rotation)
                return None if again.at_bound else again

            self._choose(turn)
        return True

    def _calibrate_on_turn(self, pose: np.ndarray) -> None:
        """Self-calibrate from a turn on the spot within a segment (a walker stopped at a light, looking around):
        when the view turned by `turn_calib_deg` (and then each `TURN_GAIN` times as far again until the next
        keyframe) from one of the last `turn_frames` frames, the rotation between the two is fitted with the
        lens free (`rotation_fit`: no map, so no leaning towards the camera it was built with). Where the
        rotation explains the motion (no parallax: the camera stood), the fit is adopted when it determines the
        lens better than the estimate in use. Only frames the map places near the current one are tried (a walk
        is metres), but it is the image that tells standing from moving: under a lens that is off the map's
        positions take small false steps."""
        cfg = self.cfg
        self.turn_hist.append((pose, self.tid.copy(), self.pts.copy()))
        del self.turn_hist[: -cfg.turn_frames]
        has = ~np.isnan(self.xyz[:, 0])
        wide = max(cfg.turn_calib_deg, TURN_GAIN * self.turn_deg)
        angles = [float(rot_angle_deg(pose[:, :3] @ p[:, :3].T)) for p, _, _ in self.turn_hist]
        if not has.any() or max(angles) < wide:
            return
        near = float(np.percentile((self.xyz[has] @ pose[:, :3].T + pose[:, 3])[:, 2], 25))
        # frames the map has within STANDING_DEPTH_SHARE of the near depth: the image decides, not the map
        for j, (p, _, _) in enumerate(self.turn_hist):
            if np.linalg.norm(_centre(pose) - _centre(p)) >= STANDING_DEPTH_SHARE * near:
                angles[j] = 0.0
        i = int(np.argmax(angles))
        if angles[i] < wide:
            return
        self.turn_deg = angles[i]
        ref_pose, ref_tid, ref_pts = self.turn_hist[i]
        _, ia, ib = np.intersect1d(ref_tid, self.tid, assume_unique=True, return_indices=True)
        if len(ia) < 2 * cfg.min_inliers:
            return
        xa, xb, r_rel = ref_pts[ia], self.pts[ib], pose[:, :3] @ ref_pose[:, :3].T
        free, sigma = self._lens_prior()
        fits: dict[tuple[str, ...], RotationFit | None] = {}  # per trial: the selection may ask for `free` again

        def turn(trial: tuple[str, ...]) -> RotationFit | None:
            if trial not in fits:
                fit = fit_rotation(xa, xb, self.cam, trial, sigma, rotation=r_rel)
                fits[trial] = None if fit.at_bound or fit.unexplained_px >= cfg.rotation_px * self.px else fit
            return fits[trial]

        if turn(free) is not None and self._choose(turn) is not None:  # the map follows the new camera
            self._refit_points(max(0, len(self.kfs) - cfg.calib_window))

    def _lens_prior(self) -> tuple[tuple[str, ...], dict[str, float]]:
        """The lens terms a rotation fit frees (what the clip does not state) and their prior widths."""
        free = tuple(p for p in LENS_TERMS if p in self.calib.free)
        return free, {p: self.calib.prior.sigma[p] for p in free}

    def _refit_points(self, first: int) -> None:
        """Every map point keyframes `first`… see, adjusted to them and the camera in use (the keyframes fixed):
        after the camera changed."""
        points = self._adjust(first, self.cfg.ba_iterations, n_fixed=len(self.kfs) - first)
        if points is not None:
            self._apply(points)

    def _backfill(self, xyz: np.ndarray, px: np.ndarray) -> list[tuple[float, np.ndarray]]:
        """Locate the abandoned attempts' frames, newest first, by tracking the first keyframe's mapped points
        (`xyz`, seen at pixels `px` there) backwards frame by frame, with a forward–backward check, and PnP. Only
        frames that saw the first keyframe's points with less than `init_parallax_px` of motion that their
        rotation does not explain are taken (a walker standing or turning on the spot): the two-view map is
        built for the frames after that keyframe, and from a baseline behind it PnP came out metres off on the
        simulator's walks. It stops at the first frame not taken; the frames before it stay unposed. Returns
        (t, pose) oldest first."""
        ref, pose, out = self.buffer[0][3], self.kfs[0], []
        pts = px0 = px.astype(np.float32)
        for t, img in reversed(self.abandoned):
            if len(pts) < self.cfg.min_inliers:
                break
            p1, ok = track_lk(ref, img, pts, self.lk, self.cfg.refine_max_px)
            p1 = p1[ok]
            located = self._pnp(xyz[ok], self._u(p1), pose)
            if located is None:
                break
            r_rel = located[:, :3] @ self.kfs[0][:, :3].T
            if self._parallax(r_rel, self._u(px0[ok]), self._u(p1)) >= self.cfg.init_parallax_px * self.px:
                break
            pose, ref, pts, px0, xyz = located, img, p1, px0[ok], xyz[ok]
            out.append((t, pose))
        self._stand(self.abandoned[: len(self.abandoned) - len(out)])
        return out[::-1]

    def _stand(self, frames: list[tuple[float, np.ndarray]], end: bool = True) -> None:
        """Frames no map will locate, in time order, posed by rotation alone where it explains them
        (`standing`); `end`: the frames after them do not follow on (a map's segment, or none)."""
        for t, img in frames:
            self.standing.feed(t, img, self.cam)
        if end:
            self.standing.end()

    # ------------------------------------------------------------------ tracking
    def _locate(self, t: float, img: np.ndarray) -> None:
        cfg = self.cfg
        has = ~np.isnan(self.xyz[:, 0])
        if has.sum() < cfg.min_inliers:
            self.finish("cut" if self.ncc < 2 * cfg.cut_ncc else "few_points")
            self._start(t, img)
            return
        prev_pose = self.seg_poses[-1]
        uv = self._u(self.pts[has])
        ok, rvec, tvec, inl = cv2.solvePnPRansac(
            self.xyz[has],
            uv,
            self.k,
            None,
            self.rvec.copy(),
            self.tvec.copy(),
            useExtrinsicGuess=True,
            iterationsCount=100,
            reprojectionError=cfg.pnp_px,
            confidence=0.999,
            flags=cv2.SOLVEPNP_ITERATIVE,
        )
        n_inl = 0 if inl is None else len(inl)
        if not ok or n_inl < cfg.min_inliers:
            self.finish("cut" if self.ncc < 2 * cfg.cut_ncc else "few_inliers")
            self._start(t, img)
            return
        inl = inl.ravel()
        rvec, tvec = cv2.solvePnPRefineLM(self.xyz[has][inl], uv[inl], self.k, None, rvec, tvec)
        self.rvec, self.tvec = rvec.ravel(), tvec.ravel()
        self.tracked.append(len(self.pts))
        self.inlier_ratio.append(n_inl / has.sum())
        # drop tracks whose 3-D point disagrees with the pose
        keep = np.ones(len(self.pts), bool)
        outl = np.ones(has.sum(), bool)
        outl[inl] = False
        keep[np.nonzero(has)[0][outl]] = False
        r = cv2.Rodrigues(self.rvec)[0]
        pose = np.hstack([r, self.tvec.reshape(3, 1)])
        self._add_pose(t, pose)
        # the two decisions below measure parallax in undistorted pixels: a rotation moves them as K R K⁻¹ says
        self._count_pure_rotation(prev_pose, pose, self._u(self.prev_pts[keep]), self._u(self.pts[keep]))
        self._keep(keep)
        if self.calib.free and not self.replaying:
            self._calibrate_on_turn(pose)
        n3d = int((~np.isnan(self.xyz[:, 0])).sum())
        r_rel = pose[:, :3] @ self.kfs[-1][:, :3].T
        parallax = self._parallax(r_rel, self._u(self.last_kf_pts), self._u(self.pts))
        if parallax > cfg.kf_parallax_px * self.px or n3d < cfg.kf_min_points:
            self._keyframe(img, pose)

    def _keyframe(self, img: np.ndarray, pose: np.ndarray) -> None:
        self.kfs.append(pose)
        self.turn_deg = 0.0
        self.n_keyframes += 1
        if self.cfg.retriangulate:
            sel = np.arange(len(self.pts))
        else:
            sel = np.nonzero(np.isnan(self.xyz[:, 0]))[0]
        births = np.array(self.kfs)[self.kf_of[sel]]  # (n, 3, 4): each pending point's birth keyframe
        xyz, good, bad, ang = self._triangulate(births, pose, self._u(self.kf_pts[sel]), self._u(self.pts[sel]))
        pending = np.isnan(self.xyz[sel, 0])
        # a mapped point is re-triangulated when its rays are now clearly wider apart (a better depth)
        better = good & (pending | (ang > self.cfg.retriangulate_gain * self.ray_deg[sel]))
        self.xyz[sel[better]] = xyz[better]
        self.ray_deg[sel[better]] = ang[better]
        bad &= pending
        drop = np.zeros(len(self.pts), bool)
        drop[sel[bad]] = True
        self._keep(~drop)
        self.kf_obs.append((self.tid.copy(), self.pts.copy()))
        self.kf_row.append(len(self.seg_t) - 1)
        self.row_kf[-1], self.row_rel[-1] = len(self.kfs) - 1, np.hstack([np.eye(3), np.zeros((3, 1))])
        if self.cfg.ba_window >= 3 or self.calib.free:
            self._update_map()
            self._local_ba()
        self.last_kf_pts = self.pts.copy()
        self._detect(img, kf_index=len(self.kfs) - 1)
        self.kf_obs[-1] = (self.tid.copy(), self.pts.copy())

    def _update_map(self) -> None:
        """Copy the live tracks' 3-D points into the map (which also keeps points whose tracks ended)."""
        has = ~np.isnan(self.xyz[:, 0])
        tid, xyz = self.tid[has], self.xyz[has]
        found = np.zeros(len(tid), bool)
        if len(self.map_tid):
            pos, found = _lookup(self.map_tid, tid)
            self.map_xyz[pos[found]] = xyz[found]
        if (~found).any():
            t_all = np.concatenate([self.map_tid, tid[~found]])
            order = np.argsort(t_all, kind="stable")
            self.map_tid, self.map_xyz = t_all[order], np.vstack([self.map_xyz, xyz[~found]])[order]

    def _adjust(
        self,
        first: int,
        iterations: int,
        free: tuple[str, ...] = (),
        n_fixed: int | None = None,
        max_points: int | None = None,
    ) -> _Adjusted | None:
        """Bundle-adjust keyframes `first`… and the map points they see at least twice (at most `max_points` of
        them, evenly spread over the map). By default, with no `free` intrinsics, the oldest two keyframes stay
        fixed (they hold position, orientation and scale); with free ones (a self-calibration) only the oldest,
        and the scale by its distance to the next. `n_fixed` = all keyframes refines the points alone."""
        n_cams = len(self.kfs) - first
        n_fixed = (1 if free else 2) if n_fixed is None else n_fixed
        if n_cams <= min(n_fixed, 1) or not len(self.map_tid):
            return None
        cam_idx, pt_idx, uv = [], [], []
        for c, j in enumerate(range(first, len(self.kfs))):
            ids, pix = self.kf_obs[j]
            pos, hit = _lookup(self.map_tid, ids)
            found = np.nonzero(hit)[0]
            cam_idx.append(np.full(len(found), c))
            pt_idx.append(pos[found])
            uv.append(pix[found])
        cam_idx, pt_idx, uv = np.concatenate(cam_idx), np.concatenate(pt_idx), np.concatenate(uv).astype(np.float64)
        n_obs = np.bincount(pt_idx, minlength=len(self.map_tid))
        n_free = np.bincount(pt_idx[cam_idx >= n_fixed], minlength=len(self.map_tid))
        use = (n_obs >= 2) & ((n_free >= 1) | (n_fixed >= n_cams))
        if max_points is not None and use.sum() > max_points:
            idx = np.nonzero(use)[0]
            use[:] = False
            use[idx[:: int(np.ceil(len(idx) / max_points))]] = True
        if use.sum() < self.cfg.min_inliers:
            return None
        remap = np.full(len(use), -1)
        remap[use] = np.arange(use.sum())
        o = use[pt_idx]
        a = bundle_adjust(
            np.array(self.kfs[first:]),
            self.map_xyz[use],
            cam_idx[o],
            remap[pt_idx[o]],
            uv[o],
            self.cam,
            n_fixed,
            iterations,
            free=free,
            prior=self.calib.prior if free else None,
        )
        bad = np.zeros(len(use), bool)
        bad[np.nonzero(use)[0][remap[pt_idx[o]][a.residuals > 2 * self.cfg.reproj_max_px]]] = True
        return _Adjusted(first, np.nonzero(use)[0], bad, a)

    def _apply(self, a: _Adjusted) -> None:
        """Take an adjustment's keyframes, points and camera; points that still disagree leave the map with their
        tracks."""
        self.map_xyz[a.points] = a.result.points
        for c, j in enumerate(range(a.first, len(self.kfs))):
            self.kfs[j] = a.result.cams[c]
        last = a.result.cams[-1]
        self.rvec, self.tvec = cv2.Rodrigues(last[:, :3])[0].ravel(), last[:, 3].copy()
        self._set_camera(a.result.camera)
        pos, hit = _lookup(self.map_tid, self.tid)
        live = hit & ~np.isnan(self.xyz[:, 0])
        self.xyz[live] = self.map_xyz[pos[live]]
        self._keep(~(live & a.bad[pos]))
        self.map_tid, self.map_xyz = self.map_tid[~a.bad], self.map_xyz[~a.bad]

    def _local_ba(self) -> None:
        """Refine the last `ba_window` keyframes; first, when it is due, self-calibrate over the last
        `calib_window` (whose points the map keeps while intrinsics are being estimated)."""
        cfg = self.cfg
        n = len(self.kfs)
        if not self.replaying and self.calib.due(self, n):
            self._calibrate(n)
        first = max(0, n - max(cfg.ba_window, 1))
        first_kept = max(0, n - cfg.calib_window) if self.calib.free else first
        seen = np.unique(np.concatenate([self.kf_obs[j][0] for j in range(first_kept, n)]))
        keep = np.isin(self.map_tid, seen, assume_unique=True)
        self.map_tid, self.map_xyz = self.map_tid[keep], self.map_xyz[keep]
        adjustable = cfg.ba_window >= 3 and holds_scale(self.kfs[first:])
        a = self._adjust(first, cfg.ba_iterations) if adjustable else None
        if a is not None:
            self._apply(a)

    def _calibrate(self, n: int) -> None:
        """Self-calibrate: adjust the last `calib_window` keyframes, their points (at most `calib_points`) and
        the free intrinsics together (`bundle_adjust`, with a prior around the start camera), choosing how many
        radial terms the images support: a focal length they did not determine and a highest radial term not
        significantly different from its start are put back, and the rest estimated again. The outcome is kept
        when it determines its main unknown (the focal length, else k1) better than the estimate in use; then
        every point the window sees is refined to the new keyframes and camera.

        Why: see the module docstring (intrinsics that are off bend the image motion of turns).
        """
        cfg, c = self.cfg, self.calib
        first = max(0, n - cfg.calib_window)
        c.start_run(n, self._view_span(first))
        if "k1" in c.trial() and not c.scanned and self.replay is not None:
            c.scanned = True  # once per clip: a first guess of k1 from the raw tracks of the segment's start
            guess = scan_k1(
                [img for _, img in self.replay.frames], self.cam, self.lk, cfg.init_parallax_px * 3 * self.px
            )
            if guess is not None and guess[1] < cfg.scan_gain:
                self._set_camera(replace(self.cam, k1=guess[0]))  # the map was built without it: track again
                self.replay.now = True
                return
        runs: dict[tuple[str, ...], _Adjusted] = {}

        def adjust(free: tuple[str, ...]) -> Adjustment | None:
            runs[free] = a = self._adjust(first, cfg.calib_iterations, free, max_points=cfg.calib_points)
            return None if a is None else a.result

        free = self._choose(adjust)
        if free is not None:
            self._apply(runs[free])
            self._refit_points(first)

    def _choose(self, estimate: Callable[[tuple[str, ...]], Any]) -> tuple[str, ...] | None:
        """How many intrinsics the images support, for any estimator of them (the map's bundle adjustment, a
        rotation fit): `estimate(free)` returns a result with `camera`, `std` and `noise_px`, or None. A focal
        length it did not determine and a highest radial term not significantly different from its start are put
        back, and the rest estimated again; the outcome is adopted (`_Calibration.adopt`) when it determines its
        main unknown better than the estimate in use. Returns the free terms of the adopted result (the camera in
        use is then its camera), or None (the camera in use as before)."""
        c, start = self.calib, self.cam
        free = c.trial()
        paired = False  # whether k1 and k2 are being tried together, k1 alone not having been significant
        while free:  # the camera in use holds the values of whatever is not free
            result = estimate(free)
            if result is None:
                break
            drop = c.weak(result, free, self.cfg)
            if drop == ("k1",) and c.order == 0 and "k2" in c.radial and not paired:
                # a lens whose k2 partly cancels k1 towards the edges (fisheyes: k1 ≈ −0.15, k2 ≈ +0.07) shows
                # no significant k1 alone; the pair is judged by k2, the highest term
                paired, free = True, (*free, "k2")
                continue
            if paired and "k2" in drop:
                drop = (*drop, "k1")
            if not drop:
                if c.improves(result, free):
                    c.adopt(result, free)
                    self._set_camera(result.camera)
                    return free
                break
            free = tuple(p for p in free if p not in drop)
            self._set_camera(c.without(start, drop))
        self._set_camera(start)
        return None

    def _view_span(self, first: int) -> float:
        """Largest angle (degrees) between the optical axes of keyframes `first`…: how far the view turned."""
        axes = np.array([p[2, :3] for p in self.kfs[first:]])  # third row of R: the optical axis in the world
        return float(np.degrees(np.arccos(np.clip((axes @ axes.T).min(), -1.0, 1.0))))

    # ------------------------------------------------------------------ geometry helpers
    def _triangulate(
        self, pa: np.ndarray, pb: np.ndarray, xa: np.ndarray, xb: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Points seen at xa (N, 2) by cameras pa and at xb by pb → (xyz (N, 3), good, bad, ray angle (N,) °).

        pa, pb: world-to-camera 3×4, one for all points or (N, 3, 4) one per point. Linear (DLT) triangulation
        in normalised coordinates, batched. good: in front of both, reprojecting within `reproj_max_px`, rays at
        least `min_angle_deg` apart; bad: fails the first two (the track is wrong); neither: too little
        parallax yet.
        """
        n = len(xa)
        if n == 0:
            z = np.zeros(0, bool)
            return np.zeros((0, 3)), z, z, np.zeros(0)
        pa = np.broadcast_to(pa, (n, 3, 4))
        pb = np.broadcast_to(pb, (n, 3, 4))
        rows = []
        for p, x in ((pa, xa), (pb, xb)):
            xn = (np.hstack([x, np.ones((n, 1))]) @ self.k_inv.T)[:, :2]
            rows += [xn[:, :1] * p[:, 2] - p[:, 0], xn[:, 1:2] * p[:, 2] - p[:, 1]]
        a = np.stack(rows, axis=1)  # (N, 4, 4)
        h = np.linalg.svd(a)[2][:, -1]
        w = h[:, 3]
        finite = np.abs(w) > 1e-12
        xyz = np.where(finite[:, None], h[:, :3] / np.where(finite, w, 1.0)[:, None], 0.0)
        ok = finite.copy()
        centres = []
        for p, x in ((pa, xa), (pb, xb)):
            c = np.einsum("nij,nj->ni", p[:, :, :3], xyz) + p[:, :, 3]
            ok &= c[:, 2] > 0
            with np.errstate(divide="ignore", invalid="ignore"):
                uv = (c @ self.k.T)[:, :2] / c[:, 2:3]
            ok &= np.linalg.norm(uv - x, axis=1) < self.cfg.reproj_max_px
            centres.append(-np.einsum("nji,nj->ni", p[:, :, :3], p[:, :, 3]))
        ra, rb = xyz - centres[0], xyz - centres[1]
        cosang = (ra * rb).sum(1) / (np.linalg.norm(ra, axis=1) * np.linalg.norm(rb, axis=1) + 1e-12)
        wide = cosang < np.cos(np.radians(self.cfg.min_angle_deg))
        return xyz, ok & wide, ~ok, np.degrees(np.arccos(np.clip(cosang, -1, 1)))

    def _pnp(self, xyz: np.ndarray, uv: np.ndarray, guess: np.ndarray) -> np.ndarray | None:
        if len(xyz) < self.cfg.min_inliers:
            return None
        rv, tv = cv2.Rodrigues(guess[:, :3])[0], guess[:, 3].copy()
        ok, rv, tv, inl = cv2.solvePnPRansac(
            xyz, uv, self.k, None, rv, tv, useExtrinsicGuess=True, reprojectionError=self.cfg.pnp_px, confidence=0.999
        )
        if not ok or inl is None or len(inl) < self.cfg.min_inliers:
            return None
        inl = inl.ravel()
        rv, tv = cv2.solvePnPRefineLM(xyz[inl], uv[inl], self.k, None, rv, tv)
        return np.hstack([cv2.Rodrigues(rv)[0], tv.reshape(3, 1)])

    def _u(self, x: np.ndarray) -> np.ndarray:
        """Image pixels (N, 2) → the pixels of the distortion-free camera with the same K (the camera in use)."""
        return self.cam.undistort_pixels(x)

    def _parallax(self, r_rel: np.ndarray, xa: np.ndarray, xb: np.ndarray) -> float:
        """Median image motion from xa to xb that the rotation r_rel (b ← a) does not explain (pixels)."""
        if len(xa) == 0:
            return 0.0
        h = np.hstack([xa, np.ones((len(xa), 1))]) @ (self.k @ r_rel @ self.k_inv).T
        return float(np.median(np.linalg.norm(h[:, :2] / h[:, 2:3] - xb, axis=1)))

    def _add_pose(self, t: float, pose: np.ndarray) -> None:
        """Record a row; its pose is kept relative to the last keyframe, so it follows that keyframe's adjustment."""
        self.seg_t.append(float(t))
        self.seg_poses.append(pose.astype(np.float64))
        ref = len(self.kfs) - 1
        self.row_kf.append(ref)
        self.row_rel.append(_compose(pose, _inv_w2c(self.kfs[ref])))

    def _final_poses(self) -> list[np.ndarray]:
        """World-to-camera 3×4 of every row: its relative pose applied to its keyframe as last adjusted, and for a
        row between two keyframes blended (by time) with the same for the next keyframe, so that the
        adjustment of the next keyframe does not leave a step in the path."""
        out = [_compose(rel, self.kfs[j]) for rel, j in zip(self.row_rel, self.row_kf, strict=True)]
        for r, j in enumerate(self.row_kf):
            if j + 1 >= len(self.kfs) or not self.kf_row[j] < r < self.kf_row[j + 1]:
                continue
            r0, r1 = self.kf_row[j], self.kf_row[j + 1]
            alpha = (self.seg_t[r] - self.seg_t[r0]) / (self.seg_t[r1] - self.seg_t[r0])
            # the next keyframe's correction: the row keeps its pose relative to where that keyframe was located
            via_next = _compose(_compose(self.seg_poses[r], _inv_w2c(self.seg_poses[r1])), self.kfs[j + 1])
            out[r] = _blend(out[r], via_next, alpha)
        return out

    def _count_pure_rotation(self, pa: np.ndarray, pb: np.ndarray, xa: np.ndarray, xb: np.ndarray) -> None:
        """A frame that turns but whose tracks move only as the rotation explains (no parallax)."""
        r_rel = pb[:, :3] @ pa[:, :3].T
        angle = rot_angle_deg(r_rel)
        if angle >= self.cfg.pure_rotation_deg and len(xa) and self._parallax(r_rel, xa, xb) < 0.5:
            self.n_pure_rotation += 1


@dataclass
class _Replay:
    """A segment's first frames (t, image), kept with the camera and statistics counters at its start."""

    camera: Intrinsics
    counters: dict[str, Any]
    frames: list[tuple[float, np.ndarray]]
    now: bool = False  # to be tracked again at the end of this frame (the camera changed much)
    replays: int = 0  # how often they were tracked again


@dataclass
class _Adjusted:
    """One bundle adjustment of keyframes `first`…: the map rows it moved, those that still disagree, and the
    adjustment itself (keyframes, points, camera, posterior std of free intrinsics)."""

    first: int
    points: np.ndarray
    bad: np.ndarray
    result: Adjustment


class _Calibration:
    """The self-calibration's state over a clip: which intrinsics are free, their prior, how the values in use
    were obtained, how many radial terms the images have supported, and when the next run is due. The camera
    does not change within a video, so the estimate carries from segment to segment.

    Posterior standard deviations are multiplied by `std_inflation` wherever they are judged or reported: the
    adjustment treats every tracked pixel as an independent measurement, which tracks re-found from keyframe to
    keyframe are not (docs/labeling.md has the measurement of the factor)."""

    def __init__(self, free: tuple[str, ...], prior: IntrinsicsPrior, inflation: float):
        self.free = tuple(p for p in INTRINSIC_DIMS if p in free)
        self.radial = tuple(p for p in self.free if p in RADIAL)
        self.prior = prior
        self.inflation = inflation
        # per free intrinsic: how its value in use was obtained, its std, and its std per pixel of noise
        self.state: dict[str, tuple[str, float, float]] = {p: ("fallback", prior.sigma[p], np.inf) for p in self.free}
        self.order = 0  # radial terms the last adopted run supported
        self.scanned = False  # whether the epipolar scan for k1 has run
        self.runs = self.adopted = 0
        self.last_run: int | None = None  # keyframe count of this segment's last run
        self.span = 0.0  # view span of the last run's window (degrees)

    def confidence(self, p: str, std: float) -> float:
        """The share of the prior's uncertainty the images removed (0: none, 1: all)."""
        return 1.0 - std / self.prior.sigma[p]

    def due(self, tracker: _Tracker, n: int) -> bool:
        cfg = tracker.cfg
        if not self.free or n < cfg.calib_min_keyframes:
            return False
        if self.last_run is None or (n <= cfg.calib_window and n >= 2 * self.last_run):
            return True
        span = tracker._view_span(max(0, n - cfg.calib_window))
        return span >= cfg.calib_rotation_gain * max(self.span, 1.0)

    def due_at_end(self, cfg: OpenCVVOConfig, n: int) -> bool:
        return bool(self.free) and n >= cfg.calib_min_keyframes and self.last_run != n

    def start_run(self, n: int, span: float) -> None:
        self.runs += 1
        self.last_run, self.span = n, span

    def new_segment(self) -> None:
        self.last_run, self.span = None, 0.0

    def resume(self, n: int | None, span: float) -> None:
        """After a replay: the schedule goes on from keyframe `n` (None: a run is due at once)."""
        self.last_run, self.span = n, span

    def moved(self, before: Intrinsics, now: Intrinsics) -> bool:
        """Whether the camera changed by more than the std of the estimate in use in some intrinsic."""
        for p in self.free:
            _, std, _ = self.state[p]
            change = np.log(now.fx / before.fx) if p == "f" else getattr(now, p) - getattr(before, p)
            if abs(change) > std:
                return True
        return False

    def trial(self) -> tuple[str, ...]:
        """What a run starts with free: the focal length (if free) and one radial term more than the images
        supported so far."""
        return tuple(p for p in self.free if p not in RADIAL) + self.radial[: self.order + 1]

    def weak(self, result: Adjustment, free: tuple[str, ...], cfg: OpenCVVOConfig) -> tuple[str, ...]:
        """What a run did not determine: the focal length below `min_confidence`, and the highest free radial
        term when it is within `distortion_significance` standard deviations of its start."""
        out = []
        if "f" in free and self.confidence("f", self.inflation * result.std["f"]) < cfg.min_confidence:
            out.append("f")
        top = [p for p in free if p in RADIAL][-1:]
        for p in top:
            moved = abs(getattr(result.camera, p) - getattr(self.prior.mean, p))
            if moved < cfg.distortion_significance * self.inflation * result.std[p]:
                out.append(p)
        return tuple(out)

    def without(self, camera: Intrinsics, drop: tuple[str, ...]) -> Intrinsics:
        """`camera` with dropped radial terms back at the prior's values (a focal length a window could not
        determine stays where the estimate in use has it)."""
        return replace(camera, **{p: getattr(self.prior.mean, p) for p in drop if p in RADIAL})

    def improves(self, result: Adjustment, free: tuple[str, ...]) -> bool:
        """Whether a run replaces the estimate in use: it supports more radial terms, or as many and determines
        its main unknown (the focal length, else k1) at least 1 / CONDITIONING_MARGIN as well, by conditioning:
        posterior std per pixel of noise (the noise grows with a window's drift, which is no lack of information
        about the camera). The margin lets a newer window, tracked with a better camera, take over from one as
        informative (each estimate leans towards the camera its map was built with)."""
        order = sum(p in RADIAL for p in free)
        if order != self.order:
            return order > self.order
        p = free[0]
        return result.std[p] / result.noise_px < CONDITIONING_MARGIN * self.state[p][2]

    def adopt(self, result: Adjustment, free: tuple[str, ...]) -> None:
        """Take a run that ended with `free` determined: those are estimated now, radial terms above them are
        back at the prior (a fallback), a focal length the run could not determine keeps what it had."""
        self.adopted += 1
        self.order = sum(p in RADIAL for p in free)
        for p in self.free:
            if p in free:
                self.state[p] = ("estimated", self.inflation * result.std[p], result.std[p] / result.noise_px)
            elif p in RADIAL:
                self.state[p] = ("fallback", self.prior.sigma[p], np.inf)

    def summary(self, camera: Intrinsics) -> dict[str, Any]:
        """Per free intrinsic: its value, std, confidence and whether the images determined it."""
        values = {"f": camera.fx, "k1": camera.k1, "k2": camera.k2, "k3": camera.k3}
        out: dict[str, Any] = {"runs": self.runs, "adopted": self.adopted, "camera": to_dict(camera), "params": {}}
        for p in self.free:
            origin, std, _ = self.state[p]
            out["params"][p] = {
                "value": float(values[p]),
                "std": float(std),
                "confidence": round(max(self.confidence(p, std), 0.0), 4),
                "origin": origin,
            }
        return out


def holds_scale(keyframes: list[np.ndarray]) -> bool:
    """Whether the two oldest of these world-to-camera [R | t] keyframes (the ones an adjustment window keeps
    fixed) are far enough apart to hold the window's scale.

    Why: a walker standing at a light and looking around makes keyframes (points leave the view) at one place;
    with the two fixed ones almost coincident the scale is free and the adjustment shrinks it (docs/labeling.md has
    the walk where it did). Such windows are left unadjusted."""
    centres = np.array([_centre(c) for c in keyframes])
    spread = np.linalg.norm(centres - centres[0], axis=1)
    return bool(spread[1] > 0 and spread[1] >= MIN_FIXED_BASELINE * spread.max())


def _lookup(sorted_ids: np.ndarray, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each of `ids`: its index in the sorted, non-empty `sorted_ids` (clipped to the last), and whether it
    is there."""
    pos = np.minimum(np.searchsorted(sorted_ids, ids), len(sorted_ids) - 1)
    return pos, sorted_ids[pos] == ids


def _centre(p: np.ndarray) -> np.ndarray:
    """Camera centre (world coordinates) of a world-to-camera 3×4 [R | t]: −Rᵀt."""
    return -p[:, :3].T @ p[:, 3]


def _blend(a: np.ndarray, b: np.ndarray, alpha: float) -> np.ndarray:
    """World-to-camera 3×4 a … b at fraction alpha: rotation along the geodesic, camera centre on the line."""
    rot = a[:, :3] @ cv2.Rodrigues(alpha * cv2.Rodrigues(a[:, :3].T @ b[:, :3])[0])[0]
    centre = (1 - alpha) * _centre(a) + alpha * _centre(b)
    return np.hstack([rot, (-rot @ centre)[:, None]])


def _inv_w2c(p: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 3×4 [R | t]."""
    return np.hstack([p[:, :3].T, _centre(p)[:, None]])


def _compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """3×4 rigid transforms: a ∘ b (apply b first)."""
    return np.hstack([a[:, :3] @ b[:, :3], (a[:, :3] @ b[:, 3] + a[:, 3])[:, None]])


def _inv34(p: np.ndarray) -> np.ndarray:
    """World-to-camera 3×4 → camera-to-world 4×4."""
    out = np.eye(4)
    out[:3, :3] = p[:, :3].T
    out[:3, 3] = _centre(p)
    return out
