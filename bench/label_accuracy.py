"""Labelling accuracy on footage the labeller is not told about: real sequences and simulated hidden cameras.

Every case is labelled twice through the label job (`run_label_job`, the defaults unless given): once as a user
would, with only what the source states (KITTI: calib.txt, no distortion; vamr-handheld-dev: nothing, its K.txt
and D.txt are not read; the simulated videos: no sidecar), and once with the true camera given, as the baseline.
For KITTI the truth about the lens is not known (its rectified frames keep a small residual distortion), so its
baseline is calib.txt taken as exact (`calibrate=never`). Reported per case: ATE (Sim(3), per segment, weighted
by matched rows) in % of the ground-truth path, rotation RPE (°/pose), the share of sampled frames posed, the
focal length found and its error in %, k1 found and its error. `highway-video-dev` (no ground truth) reports
frames posed and the focal length found.

Simulated: `--sim-videos` walks and drives (every fourth a drive) recorded here with `record_walks`, cameras
cycled over the classes normal, wide and fisheye (field of view and distortion drawn per video), the sidecar
left out (`hide_intrinsics`); the truth is `gt/<stem>.intrinsics.json` and `gt/<stem>.tum`.

    python bench/label_accuracy.py [--rate 5] [--sim-videos 12] [--sim-seconds 20] [--sim-fps 10] [--sim-blur 0]
                                   [--cases kitti07 ...]
                                   [--vo-param KEY=VALUE ...] [--workers 1] [--keep DIR]

The last line of standard output is the JSON (one line per case is printed before it).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from citywalker.camera import Intrinsics
from citywalker.dataset.format import Dataset
from citywalker.labeling import LabelConfig, run_label_job
from citywalker.odometry import evaluate
from citywalker.trajectory import Trajectory, read_kitti, read_tum
from citywalker.video.source import read_intrinsics_json

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"
REAL = ("kitti07", "kitti06", "vamr", "highway")
CLASSES = ("normal", "wide", "fisheye")


def _kitti_p0(folder: Path) -> Intrinsics:
    p = [float(v) for v in (folder / "calib.txt").read_text().split("P0:")[1].split()[:12]]
    return Intrinsics(p[0], p[5], p[2], p[6])


def _vamr_camera(folder: Path) -> Intrinsics:
    """K.txt and D.txt (pixel units: k·r_px² → k·fx²·r_n²) as OpenCV's normalised radial model."""
    k = np.loadtxt(folder / "K.txt").reshape(3, 3)
    d = np.loadtxt(folder / "D.txt").ravel()
    f = float(k[0, 0])
    return Intrinsics(f, float(k[1, 1]), float(k[0, 2]), float(k[1, 2]), float(d[0]) * f**2, float(d[1]) * f**4)


def _linked(src: Path, dst: Path, camera: Intrinsics | None) -> Path:
    """An image folder seen as `src` (frames and times linked), with `camera` as its intrinsics.json."""
    dst.mkdir(parents=True)
    (dst / "image_0").symlink_to(src / "image_0")
    (dst / "times.txt").symlink_to(src / "times.txt")
    if camera is not None:
        c = camera
        (dst / "intrinsics.json").write_text(
            json.dumps({"fx": c.fx, "fy": c.fy, "cx": c.cx, "cy": c.cy, "k1": c.k1, "k2": c.k2})
        )
    return dst


def label(source: Path, out: Path, cfg: LabelConfig) -> tuple[Dataset, float]:
    t0 = time.perf_counter()
    run_label_job([source], out, cfg, progress=False)
    return Dataset(out), time.perf_counter() - t0


def score(ds: Dataset, gt: Trajectory | None, truth: Intrinsics | None, wall_s: float) -> dict[str, Any]:
    """One labelled source against its ground truth and true camera (either may be None)."""
    recs = ds.records(status=None)
    failed = [r.error for r in recs if r.status != "ok"]
    ok = [r for r in recs if r.status == "ok"]
    frames = sum(r.counts["frames"] for r in ok)
    poses = sum(r.counts["poses"] for r in ok)
    out: dict[str, Any] = {"clips": len(recs), "failed": failed, "frames": frames, "poses": poses}
    out["posed"] = round(poses / frames, 4) if frames else 0.0
    out["segments"] = sum(r.counts["segments"] for r in ok)
    if ok:
        cam = ds.meta(ok[0].id)["camera"]
        out["camera"] = {k: round(cam[k], 5) for k in ("fx", "cx", "cy", "k1", "k2")}
        out["camera_origin"] = {p: v["origin"] for p, v in cam["params"].items()}
        out["focal_confidence"] = cam["params"]["f"].get("confidence")
        if truth is not None:
            out["focal_error_percent"] = round(100 * abs(cam["fx"] / truth.fx - 1), 3)
            if np.isfinite(truth.k1):  # KITTI's residual distortion is not known
                out["k1_error"] = round(abs(cam["k1"] - truth.k1), 4)
    if gt is not None and ok:
        errs, unscored = [], 0
        for seg in (seg for r in ok for seg in ds.segment_trajectories(r.id)):
            try:
                errs.append(evaluate(seg, gt))
            except ValueError:  # a segment standing still (at a light): no alignment, no path to measure on
                unscored += len(seg)
        out["poses_unscored"] = unscored
        n = sum(e.pairs for e in errs)
        if not n:
            return out | {"wall_s": round(wall_s, 1)}
        out["ate_percent"] = round(sum(e.ate_percent * e.pairs for e in errs) / n, 4)
        out["ate_m"] = round(sum(e.ate_rmse * e.pairs for e in errs) / n, 4)
        out["rpe_rot_deg"] = round(sum(e.rpe_rot_mean_deg * e.pairs for e in errs) / n, 4)
        out["path_m"] = round(sum(e.path_length for e in errs), 2)
    out["wall_s"] = round(wall_s, 1)
    return out


def real_case(name: str, tmp: Path, cfg: LabelConfig) -> dict[str, Any]:
    folder = DATA / {"kitti07": "kitti07-dev", "kitti06": "kitti06-dev", "vamr": "vamr-handheld-dev"}.get(
        name, "highway-video-dev"
    )
    if not folder.is_dir():
        raise SystemExit(f"{folder}: shared data set not found")
    res: dict[str, Any] = {"case": name, "data": folder.name}
    if name == "highway":
        ds, dt = label(folder / "solidWhiteRight.mp4", tmp / name, cfg)
        res["default"] = score(ds, None, None, dt)
        return res
    if name == "vamr":
        gt, truth = read_tum(folder / "groundtruth.tum"), _vamr_camera(folder)
        unknown, known, known_cfg = _linked(folder, tmp / "vamr-src", None), _linked(folder, tmp / "vamr-k", truth), cfg
    else:
        gt = read_kitti(folder / "poses.txt", folder / "times.txt")
        truth = replace(_kitti_p0(folder), k1=float("nan"), k2=float("nan"))
        unknown, known = folder, folder
        known_cfg = LabelConfig(**{**vars(cfg), "calibrate": "never"})
    res["truth"] = {"fx": round(truth.fx, 3)} | (
        {"k1": round(truth.k1, 4), "k2": round(truth.k2, 4)} if name == "vamr" else {}
    )
    ds, dt = label(unknown, tmp / f"{name}-default", cfg)
    res["default"] = score(ds, gt, truth, dt)
    ds, dt = label(known, tmp / f"{name}-known", known_cfg)
    res["known_camera"] = score(ds, gt, truth, dt)
    return res


def record_sim(out: Path, n: int, seconds: float, seed: int, fps: int, blur: float) -> list[str]:
    from citywalker.sim.recorder import WalkJob, record_walks

    job = WalkJob(
        out=out,
        seed=seed,
        hours=n * seconds / 3600.0,
        clip_minutes=seconds / 60.0,
        driving_fraction=0.25,
        cameras=CLASSES,
        hide_intrinsics=True,
        fps=fps,
        motion_blur=blur,
        processes=1,
    )
    return [s["stem"] for s in record_walks(job, progress=False)]


def sim_case(stem: str, sim: Path, tmp: Path, cfg: LabelConfig) -> dict[str, Any]:
    video = sim / "videos" / f"{stem}.mp4"
    gt = read_tum(sim / "gt" / f"{stem}.tum")
    truth, _ = read_intrinsics_json(sim / "gt" / f"{stem}.intrinsics.json")
    meta = json.loads((sim / "meta" / f"{stem}.json").read_text())
    res: dict[str, Any] = {"case": stem, "camera_class": meta["camera"]["class"]}
    res["truth"] = {"fx": round(truth.fx, 3), "hfov_deg": meta["camera"]["hfov_deg"], "k1": truth.k1, "k2": truth.k2}
    ds, dt = label(video, tmp / f"{stem}-default", cfg)
    res["default"] = score(ds, gt, truth, dt)
    known = tmp / f"{stem}-k"
    known.mkdir(exist_ok=True)
    if not (known / video.name).exists():
        (known / video.name).symlink_to(video)
    (known / f"{stem}.intrinsics.json").write_text((sim / "gt" / f"{stem}.intrinsics.json").read_text())
    ds, dt = label(known / video.name, tmp / f"{stem}-known", cfg)
    res["known_camera"] = score(ds, gt, truth, dt)
    return res


def summarise(rows: list[dict[str, Any]], run: str) -> dict[str, Any]:
    vals = [r[run] for r in rows]
    med = lambda key: round(statistics.median(v[key] for v in vals if key in v), 4)  # noqa: E731
    return {
        "videos": len(vals),
        "median_ate_percent": med("ate_percent"),
        "median_focal_error_percent": med("focal_error_percent"),
        "median_k1_error": med("k1_error"),
        "median_rpe_rot_deg": med("rpe_rot_deg"),
        "posed": round(sum(v["poses"] for v in vals) / max(1, sum(v["frames"] for v in vals)), 4),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rate", type=float, default=5.0, help="pose rate (Hz)")
    ap.add_argument("--cases", nargs="+", default=list(REAL), choices=REAL, help="real sequences to label")
    ap.add_argument("--sim-videos", type=int, default=12, help="simulated videos with hidden cameras (0: none)")
    ap.add_argument("--sim-seconds", type=float, default=20.0, help="length of each simulated video")
    ap.add_argument("--sim-fps", type=int, default=10, help="frame rate of the simulated videos")
    ap.add_argument("--sim-blur", type=float, default=0.0, help="motion blur of the simulated videos (exposure)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--vo-param", action="append", default=[], metavar="KEY=VALUE", help="opencv VO parameter")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--keep", type=Path, help="keep the labelled datasets (and simulated videos) here")
    args = ap.parse_args()
    params = dict(kv.split("=", 1) for kv in args.vo_param)
    cfg = LabelConfig(pose_rate_hz=args.rate, workers=args.workers, vo_params=params)
    t0 = time.perf_counter()
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="bench-acc-") as scratch:
        tmp = args.keep or Path(scratch)
        tmp.mkdir(parents=True, exist_ok=True)
        real = []
        for name in args.cases:
            real.append(real_case(name, tmp, cfg))
            print(json.dumps(real[-1]), flush=True)
        sim_rows: list[dict[str, Any]] = []
        sim_s = 0.0
        if args.sim_videos:
            ts = time.perf_counter()
            stems = record_sim(tmp / "sim", args.sim_videos, args.sim_seconds, args.seed, args.sim_fps, args.sim_blur)
            sim_s = time.perf_counter() - ts
            for stem in stems:
                sim_rows.append(sim_case(stem, tmp / "sim", tmp, cfg))
                print(json.dumps(sim_rows[-1]), flush=True)
    result: dict[str, Any] = {
        "bench": "label_accuracy",
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, no GPU",
        "load_1min_at_start": round(load, 2),
        "load_1min_at_end": round(os.getloadavg()[0], 2),
        "pose_rate_hz": args.rate,
        "vo_params": params,
        "real": {r["case"]: {k: r[k] for k in ("default", "known_camera") if k in r} for r in real},
    }
    if sim_rows:
        result["sim"] = {
            "videos": args.sim_videos,
            "seconds_each": args.sim_seconds,
            "fps": args.sim_fps,
            "motion_blur": args.sim_blur,
            "record_s": round(sim_s, 1),
            "default": summarise(sim_rows, "default"),
            "known_camera": summarise(sim_rows, "known_camera"),
            "per_class": {
                c: summarise([r for r in sim_rows if r["camera_class"] == c], "default")
                for c in CLASSES
                if any(r["camera_class"] == c for r in sim_rows)
            },
        }
    result["wall_s"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
