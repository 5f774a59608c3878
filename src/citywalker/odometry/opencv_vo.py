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
Frames seen before initialisation are located by PnP once the map exists. Tracking loss (few inliers, a cut, a
black frame, no parallax for too long) ends the segment with that reason, and the next frame starts a new one.

Radial distortion: geometry runs on pixels undistorted with k1 (OpenCV's model, normalised coordinates). A k1
that is off bends rotation-induced image motion in a way no pose can explain, and a monocular tracker absorbs it
as scale drift in turns. KITTI's rectified frames keep such a residual (k1 ≈ +0.02): with k1 = 0 the dev
sequence's scale drifts ~15 % through its 90° turn. So at keyframe `calib_keyframes` of each segment k1 is
estimated from the images alone: the bundle-adjustment cost over all keyframes so far at five values of k1, a
parabola through the best three (`calibrate_k1`).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from citywalker.camera import Intrinsics
from citywalker.odometry.base import ClipSpan, OdometryBackend, OdometryResult, TrackedSegment, register_backend
from citywalker.odometry.bundle import bundle_adjust

# the two fixed keyframes of a sliding adjustment window must be at least this share of its extent apart
MIN_FIXED_BASELINE = 0.05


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
        k1: radial distortion of the frames (OpenCV k1 in normalised coordinates), when known; the start of the
            estimate when `calibrate_k1`.
        calibrate_k1: estimate k1 on each segment (carried on to the next segment of the clip as its start).
        calib_keyframes: the keyframe of a segment at which k1 is estimated, over all keyframes so far.
        calib_step: spacing of the five k1 values tried (so ±2 steps around the start are searched).
        calib_iterations: most Levenberg–Marquardt steps per adjustment while estimating k1.
        calib_min_gain: the estimate replaces the start only when it lowers the cost by this fraction; where k1 is
            barely observable the start is kept.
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
    kf_parallax_px: float = 12.0
    kf_min_points: int = 150
    min_angle_deg: float = 1.0
    min_inliers: int = 30
    cut_fraction: float = 0.9
    cut_ncc: float = 0.25
    black_level: float = 12.0
    flat_std: float = 3.0
    max_init_frames: int = 30
    min_segment_poses: int = 3
    pure_rotation_deg: float = 0.5
    refine_to_keyframe: bool = True
    refine_max_px: float = 2.0
    retriangulate: bool = False
    retriangulate_gain: float = 1.5
    ba_window: int = 6
    ba_iterations: int = 5
    k1: float = 0.0
    calibrate_k1: bool = True
    calib_keyframes: int = 12
    calib_step: float = 0.02
    calib_iterations: int = 8
    calib_min_gain: float = 0.02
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
        cv2.setRNGSeed(self.config.seed)  # RANSAC draws: the same clip gives the same poses in any process
        tracker = _Tracker(self.config, intrinsics.matrix())
        for t, img in frames:
            tracker.step(t, img)
        tracker.finish("end")
        return OdometryResult(tracker.segments, tracker.stats())


class _Tracker:
    def __init__(self, cfg: OpenCVVOConfig, k: np.ndarray):
        self.cfg = cfg
        self.px = 1.0  # width / 640, set by the first frame
        self.thumb: np.ndarray | None = None  # normalised thumbnail of the previous frame (cut detection)
        self.ncc = 1.0
        self.k = k.astype(np.float64)
        self.k_inv = np.linalg.inv(self.k)
        self.k1 = cfg.k1  # radial distortion in use (normalised units); estimated per segment when calibrate_k1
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
        self.k1_found: list[float] = []  # k1 estimated on each segment
        self._reset()

    # ------------------------------------------------------------------ state
    def _reset(self) -> None:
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
        self.buffer: list[tuple[float, np.ndarray, np.ndarray]] = []  # frames before initialisation
        self.rvec = np.zeros(3)
        self.tvec = np.zeros(3)

    def _keep(self, m: np.ndarray) -> None:
        for name in ("pts", "prev_pts", "kf_pts", "kf_of", "xyz", "ray_deg", "last_kf_pts", "tid"):
            setattr(self, name, getattr(self, name)[m])

    def finish(self, reason: str) -> None:
        """End the current segment (if any) with `reason`."""
        if self.state == "init":
            self.n_unposed += len(self.buffer)
        elif self.state == "track":
            if len(self.seg_t) >= self.cfg.min_segment_poses:
                wc = np.array([_inv34(p) for p in self._final_poses()])
                self.segments.append(TrackedSegment(np.array(self.seg_t), wc, reason))
                self.reasons[reason] = self.reasons.get(reason, 0) + 1
            else:
                self.n_dropped_segments += 1
                self.n_unposed += len(self.seg_t)
        self._reset()

    def stats(self) -> dict[str, Any]:
        poses = int(sum(len(s.t) for s in self.segments))
        return {
            "frames": self.n_frames,
            "poses": poses,
            "segments": len(self.segments),
            "unposed_frames": self.n_unposed,
            "black_frames": self.n_black,
            "dropped_short_segments": self.n_dropped_segments,
            "keyframes": self.n_keyframes,
            "init_restarts": self.n_init_restarts,
            "pure_rotation_frames": self.n_pure_rotation,
            "tracked_points_mean": float(np.mean(self.tracked)) if self.tracked else 0.0,
            "inlier_ratio_mean": float(np.mean(self.inlier_ratio)) if self.inlier_ratio else 0.0,
            "end_reasons": dict(self.reasons),
            "k1": [round(k, 4) for k in self.k1_found],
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
        if self.state == "init":
            self._try_init(t, img)
        else:
            self._locate(t, img)
        self.prev = img

    def _start(self, t: float, img: np.ndarray) -> None:
        self._reset()
        self.prev = img
        self.kfs = [np.hstack([np.eye(3), np.zeros((3, 1))])]
        self._detect(img, kf_index=0)
        self.state = "init"
        self.buffer = [(t, self.tid.copy(), self.pts.copy())]

    def _detect(self, img: np.ndarray, kf_index: int) -> None:
        self.kf_imgs = {kf_index: img}
        want = self.cfg.max_features - len(self.pts)
        if want < self.cfg.max_features // 4:
            return
        dist = max(2, int(round(self.cfg.min_distance * self.px)))
        c = self._corners(img, want, dist)
        if c is None:
            return
        c = c.reshape(-1, 2).astype(np.float32)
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

    def _corners(self, img: np.ndarray, want: int, dist: int) -> np.ndarray | None:
        """Up to `want` strong corners (minimum eigenvalue, Shi–Tomasi) `dist` apart, away from current tracks."""
        mask = np.full(img.shape[:2], 255, np.uint8)
        for x, y in self.pts.astype(int):
            cv2.circle(mask, (int(x), int(y)), dist, 0, -1)
        c = cv2.goodFeaturesToTrack(img, want, self.cfg.quality, dist, mask=mask, blockSize=5)
        return None if c is None else c.reshape(-1, 2)

    def _track(self, img: np.ndarray) -> None:
        """LK-track all points into `img`, dropping failed tracks; `prev_pts` keeps their previous positions."""
        if len(self.pts) == 0:
            return
        p0 = self.pts.reshape(-1, 1, 2)
        p1, st1, _ = cv2.calcOpticalFlowPyrLK(self.prev, img, p0, None, **self.lk)
        h, w = img.shape[:2]
        ok = st1.ravel() == 1
        if self.cfg.fb_max_px > 0:
            p0b, st2, _ = cv2.calcOpticalFlowPyrLK(img, self.prev, p1, None, **self.lk)
            ok &= (st2.ravel() == 1) & (np.linalg.norm(p0b.reshape(-1, 2) - self.pts, axis=1) < self.cfg.fb_max_px)
        p1 = p1.reshape(-1, 2)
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
        cfg = self.cfg
        self.buffer.append((t, self.tid.copy(), self.pts.copy()))
        lost = len(self.pts) < 0.6 * len(self.buffer[0][1])  # the reference view is fading: start again here
        if len(self.pts) < 2 * cfg.min_inliers or len(self.buffer) > cfg.max_init_frames or lost:
            self.n_unposed += len(self.buffer) - 1
            self.n_init_restarts += 1
            self._start(t, img)
            return
        if np.median(np.linalg.norm(self.pts - self.kf_pts, axis=1)) < cfg.init_parallax_px * self.px:
            return
        xa, xb = self._u(self.kf_pts), self._u(self.pts)
        e, mask = cv2.findEssentialMat(xa, xb, self.k, cv2.RANSAC, 0.999, cfg.ransac_px)
        if e is None or e.shape[0] < 3:
            return
        e = e[:3]  # several solutions come stacked; the first is the best supported
        n, r, tv, mask = cv2.recoverPose(e, xa, xb, self.k, mask=mask)
        if n < cfg.min_inliers or self._parallax(r, xa, xb) < cfg.init_parallax_px * self.px:
            return  # mostly rotation so far: wait for more baseline
        p1 = np.hstack([r, tv.reshape(3, 1)])
        inl = mask.ravel() > 0
        xyz, good, _, ang = self._triangulate(self.kfs[0], p1, xa, xb)
        good &= inl
        if good.sum() < 2 * cfg.min_inliers:
            return  # mostly rotation so far: wait for more baseline
        self.kf_obs = [(self.tid[inl].copy(), self.kf_pts[inl].copy())]
        self.kf_row = [0]
        self._keep(inl)
        self.xyz[good[inl]] = xyz[good][:, :]
        self.ray_deg[good[inl]] = ang[good]
        self.kfs.append(p1)
        self.n_keyframes += 2
        # locate the frames seen while waiting, by PnP against the new map
        has = ~np.isnan(self.xyz[:, 0])
        pos = {int(i): k for k, i in enumerate(self.tid[has])}
        pts3 = self.xyz[has]
        last = len(self.buffer) - 1
        for j, (tb, ids, pb) in enumerate(self.buffer):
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
        # the two decisions below read raw pixels: the distortion moves both ends of a short track alike
        self._count_pure_rotation(prev_pose, pose, self.prev_pts[keep], self.pts[keep])
        self._keep(keep)
        n3d = int((~np.isnan(self.xyz[:, 0])).sum())
        r_rel = pose[:, :3] @ self.kfs[-1][:, :3].T
        parallax = self._parallax(r_rel, self.last_kf_pts, self.pts)
        if parallax > cfg.kf_parallax_px * self.px or n3d < cfg.kf_min_points:
            self._keyframe(img, pose)

    def _keyframe(self, img: np.ndarray, pose: np.ndarray) -> None:
        self.kfs.append(pose)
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
        if self.cfg.ba_window >= 3 or self.cfg.calibrate_k1:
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

    def _adjust(self, first: int, k1: float, iterations: int) -> _Adjusted | None:
        """Bundle-adjust keyframes `first`… and the map points they see at least twice, observations undistorted
        with `k1`; the oldest two keyframes stay fixed (they hold position, orientation and scale)."""
        n_fixed = 2
        if len(self.kfs) - first <= n_fixed or not len(self.map_tid):
            return None
        cam_idx, pt_idx, uv = [], [], []
        for c, j in enumerate(range(first, len(self.kfs))):
            ids, pix = self.kf_obs[j]
            pos, hit = _lookup(self.map_tid, ids)
            found = np.nonzero(hit)[0]
            cam_idx.append(np.full(len(found), c))
            pt_idx.append(pos[found])
            uv.append(pix[found])
        cam_idx, pt_idx, uv = np.concatenate(cam_idx), np.concatenate(pt_idx), self._u(np.concatenate(uv), k1)
        n_obs = np.bincount(pt_idx, minlength=len(self.map_tid))
        n_free = np.bincount(pt_idx[cam_idx >= n_fixed], minlength=len(self.map_tid))
        use = (n_obs >= 2) & (n_free >= 1)
        if use.sum() < self.cfg.min_inliers:
            return None
        remap = np.full(len(use), -1)
        remap[use] = np.arange(use.sum())
        o = use[pt_idx]
        cams = np.array(self.kfs[first:])
        cams, pts, err = bundle_adjust(
            cams, self.map_xyz[use], cam_idx[o], remap[pt_idx[o]], uv[o], self.k, n_fixed, iterations
        )
        e = np.minimum(err, 10.0)  # an observation that fell behind a camera counts as a 10 px error
        cost = float(np.where(e <= 1.5, 0.5 * e**2, 1.5 * (e - 0.75)).sum())
        bad = np.zeros(len(use), bool)
        bad[np.nonzero(use)[0][remap[pt_idx[o]][err > 2 * self.cfg.reproj_max_px]]] = True
        return _Adjusted(first, cams, np.nonzero(use)[0], pts, bad, cost)

    def _apply(self, a: _Adjusted) -> None:
        """Take an adjustment's keyframes and points; points that still disagree leave the map with their tracks."""
        self.map_xyz[a.points] = a.xyz
        for c, j in enumerate(range(a.first, len(self.kfs))):
            self.kfs[j] = a.cams[c]
        self.rvec, self.tvec = cv2.Rodrigues(a.cams[-1][:, :3])[0].ravel(), a.cams[-1][:, 3].copy()
        pos, hit = _lookup(self.map_tid, self.tid)
        live = hit & ~np.isnan(self.xyz[:, 0])
        self.xyz[live] = self.map_xyz[pos[live]]
        self._keep(~(live & a.bad[pos]))
        self.map_tid, self.map_xyz = self.map_tid[~a.bad], self.map_xyz[~a.bad]

    def _local_ba(self) -> None:
        """Refine the last `ba_window` keyframes; at keyframe `calib_keyframes` first estimate k1 over all of them."""
        cfg = self.cfg
        n = len(self.kfs)
        if cfg.calibrate_k1 and n == cfg.calib_keyframes:
            self._calibrate()
        first = max(0, n - max(cfg.ba_window, 1))
        first_kept = 0 if cfg.calibrate_k1 and n < cfg.calib_keyframes else first  # the calibration needs them all
        seen = np.unique(np.concatenate([self.kf_obs[j][0] for j in range(first_kept, n)]))
        keep = np.isin(self.map_tid, seen, assume_unique=True)
        self.map_tid, self.map_xyz = self.map_tid[keep], self.map_xyz[keep]
        adjustable = cfg.ba_window >= 3 and holds_scale(self.kfs[first:])
        a = self._adjust(first, self.k1, cfg.ba_iterations) if adjustable else None
        if a is not None:
            self._apply(a)

    def _calibrate(self) -> None:
        """Estimate the radial distortion k1 from the keyframes so far: the bundle-adjustment cost at five values
        `calib_step` apart around the current one, a parabola through the best three, the adjustment at its vertex.

        Why: see the module docstring (a k1 that is off shows up as scale drift in turns). The cost is compared
        at each value after the same adjustment, so the values differ only in how well the images fit.
        """
        cfg = self.cfg
        ks = self.k1 + cfg.calib_step * np.arange(-2, 3)
        runs = [self._adjust(0, float(k), cfg.calib_iterations) for k in ks]
        if any(r is None for r in runs):
            return
        costs = np.array([r.cost for r in runs])
        i = int(np.clip(np.argmin(costs), 1, len(ks) - 2))
        c0, c1, c2 = costs[i - 1 : i + 2]
        curv = c0 - 2 * c1 + c2
        k1 = ks[i] + (0.5 * cfg.calib_step * (c0 - c2) / curv if curv > 0 else 0.0)
        k1 = float(np.clip(k1, ks[0], ks[-1]))
        best = self._adjust(0, k1, cfg.calib_iterations)
        if best is None or best.cost > costs.min():
            k1, best = float(ks[np.argmin(costs)]), runs[int(np.argmin(costs))]
        if best.cost > (1 - cfg.calib_min_gain) * costs[2]:  # no clear gain (e.g. no turn yet): keep the start
            k1, best = self.k1, runs[2]
        self.k1 = k1
        self.k1_found.append(k1)
        self._apply(best)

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

    def _u(self, x: np.ndarray, k1: float | None = None) -> np.ndarray:
        """Image pixels (N, 2) → the pixels of a distortion-free camera with the same K (radial k1)."""
        k1 = self.k1 if k1 is None else k1
        x = np.asarray(x, np.float64).reshape(-1, 2)
        if k1 == 0.0 or len(x) == 0:
            return x
        d = np.array([k1, 0.0, 0.0, 0.0])
        return cv2.undistortPoints(x.reshape(-1, 1, 2), self.k, d, P=self.k).reshape(-1, 2)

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
        angle = np.degrees(np.arccos(np.clip((np.trace(r_rel) - 1) / 2, -1, 1)))
        if angle >= self.cfg.pure_rotation_deg and len(xa) and self._parallax(r_rel, xa, xb) < 0.5:
            self.n_pure_rotation += 1


@dataclass
class _Adjusted:
    """One bundle adjustment's outcome: keyframes `first`… (world-to-camera 3×4), the map rows it moved and their
    new positions, map rows that still disagree, and the robust cost (pixels², Huber 1.5 px)."""

    first: int
    cams: np.ndarray
    points: np.ndarray
    xyz: np.ndarray
    bad: np.ndarray
    cost: float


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
