"""Labelling throughput: `citywalker label` (opencv VO, 5 Hz poses) against decode-only on the same file.

The video is 640×360, 30 fps H.264, built here from the KITTI-07 dev frames (letterboxed, driven forwards and
backwards, each frame held for 3 video frames with a little sensor noise so no two are identical; never
committed). The baseline decodes the same file with the same decoder and settings (one thread, the 5 Hz grid);
the label run uses one worker process, so its real-time factor is per core. The goal is ≥ 10× real time per core.
On a machine shared with other jobs wall time overstates the cost; the CPU-time factor (video seconds per CPU
second of the clip's worker) is reported beside it.

    python bench/label_throughput.py [--seconds 60] [--kitti PATH] [--vo-param KEY=VALUE ...]
                                     [--reference-vo-param KEY=VALUE ...] [--reference-calibrate never]

`--reference-vo-param` labels the same video a second time with other opencv parameters (e.g. an earlier
default), `--reference-calibrate never` without self-calibration, and reports the CPU-time ratio, so a change is
judged against a baseline measured in the same run. The bench video's sidecar states the focal length, not the
lens, so the label run estimates the radial distortion (`--calibrate auto`).

The last line of standard output is the JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import av
import cv2
import numpy as np

from citywalker.camera import Intrinsics
from citywalker.config import to_dict
from citywalker.dataset.format import Dataset
from citywalker.video import probe, sample_frames

REPO = Path(__file__).resolve().parents[1]
KITTI = REPO.parent / "shared" / "data" / "kitti07-dev"
W, H, FPS = 640, 360, 30


def make_video(kitti: Path, path: Path, seconds: float) -> Intrinsics:
    """Write the bench video; returns its intrinsics (KITTI's, scaled and shifted by the letterbox)."""
    files = sorted((kitti / "image_0").glob("*.png"))
    first = cv2.imread(str(files[0]), cv2.IMREAD_GRAYSCALE)
    h0, w0 = first.shape
    sh = int(round(h0 * W / w0)) // 2 * 2
    top = (H - sh) // 2
    order = list(range(len(files))) + list(range(len(files) - 2, 0, -1))  # forwards, then backwards
    rng = np.random.default_rng(0)
    n = int(seconds * FPS)
    with av.open(str(path), "w") as out:
        st = out.add_stream("libx264", rate=FPS)
        st.width, st.height, st.pix_fmt = W, H, "yuv420p"
        st.options = {"preset": "veryfast", "crf": "23"}
        cache: dict[int, np.ndarray] = {}
        for i in range(n):
            k = order[(i // 3) % len(order)]
            if k not in cache:
                g = cv2.resize(cv2.imread(str(files[k]), cv2.IMREAD_GRAYSCALE), (W, sh), interpolation=cv2.INTER_AREA)
                cache[k] = g
            canvas = np.zeros((H, W), np.uint8)
            noisy = cache[k].astype(np.int16) + rng.integers(-2, 3, cache[k].shape, dtype=np.int16)
            canvas[top : top + sh] = np.clip(noisy, 0, 255).astype(np.uint8)
            frame = av.VideoFrame.from_ndarray(cv2.cvtColor(canvas, cv2.COLOR_GRAY2RGB), "rgb24")
            for pkt in st.encode(frame):
                out.mux(pkt)
        for pkt in st.encode():
            out.mux(pkt)
    p = [float(v) for v in (kitti / "calib.txt").read_text().split("P0:")[1].split()[:12]]
    k = Intrinsics(p[0], p[5], p[2], p[6]).scaled((w0, h0), (W, sh))
    return Intrinsics(k.fx, k.fy, k.cx, k.cy + top)


def decode_only(path: Path, rate_hz: float) -> dict:
    """The ceiling: the same sampling and decoder (one thread, luma) as a label worker, no VO."""
    info = probe(path)
    t0, c0 = time.perf_counter(), time.process_time()
    n = sum(1 for _ in sample_frames(info, rate_hz, gray=True, threads=1))
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {
        "grid_frames": n,
        "seconds": round(dt, 3),
        "cpu_s": round(cpu, 3),
        "realtime_factor_cpu": round(info.duration / cpu, 1),
        "source_frames_per_s": round(info.duration * info.fps / dt, 1),
        "grid_frames_per_s": round(n / dt, 1),
        "realtime_factor": round(info.duration / dt, 1),
    }


def label(path: Path, out: Path, rate_hz: float, vo_params: list[str], calibrate: str = "auto") -> dict:
    cmd = [sys.executable, "-m", "citywalker", "label", str(path), "--out", str(out), "--workers", "1"]
    cmd += ["--pose-rate", str(rate_hz), "--no-progress", "--calibrate", calibrate]
    for kv in vo_params:
        cmd += ["--vo-param", kv]
    env = dict(os.environ, PYTHONPATH=str(REPO / "src") + os.pathsep + os.environ.get("PYTHONPATH", ""))
    t0 = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True, env=env)
    dt = time.perf_counter() - t0
    if res.returncode != 0:
        raise SystemExit(f"label failed ({res.returncode}): {res.stderr[-2000:]}")
    ds = Dataset(out)
    recs = ds.records()
    poses = sum(len(ds.poses(r.id)) for r in recs)
    frames = sum(r.counts["frames"] for r in recs)
    video_s = sum(r.t_end - r.t_start for r in recs)
    segs = sum(len(ds.segments(r.id)) for r in recs)
    return {
        "clips": len(recs),
        "wall_s_with_startup": round(dt, 3),
        "clip_wall_s": round(sum(ds.meta(r.id)["timing"]["wall_s"] for r in recs), 3),
        "clip_cpu_s": round(sum(ds.meta(r.id)["timing"]["cpu_s"] for r in recs), 3),
        "frames": frames,
        "poses": poses,
        "segments": segs,
        "video_s": round(video_s, 2),
        "summary": res.stdout.strip().splitlines()[-1],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=60.0, help="length of the bench video")
    ap.add_argument("--rate", type=float, default=5.0, help="pose rate (Hz)")
    ap.add_argument("--kitti", type=Path, default=KITTI)
    ap.add_argument("--vo-param", action="append", default=[], metavar="KEY=VALUE", help="opencv VO parameter")
    ap.add_argument(
        "--reference-vo-param", action="append", default=None, metavar="KEY=VALUE", help="parameters of a reference run"
    )
    ap.add_argument(
        "--reference-calibrate",
        choices=("auto", "always", "never"),
        help="label the same video a second time with this --calibrate (e.g. never: the cost of self-calibration)",
    )
    args = ap.parse_args()
    if not (args.kitti / "image_0").is_dir():
        raise SystemExit(f"{args.kitti}: KITTI-07 dev frames not found (pass --kitti)")
    with tempfile.TemporaryDirectory(prefix="bench-label-") as tmp:
        tmp = Path(tmp)
        video = tmp / "kitti640.mp4"
        t0 = time.perf_counter()
        k = make_video(args.kitti, video, args.seconds)
        (tmp / "kitti640.intrinsics.json").write_text(json.dumps(to_dict(k)))
        encode_s = time.perf_counter() - t0
        base = decode_only(video, args.rate)
        lab = label(video, tmp / "ds", args.rate, args.vo_param)
        ref = None
        if args.reference_vo_param or args.reference_calibrate:
            ref_calibrate = args.reference_calibrate or "auto"
            ref = label(video, tmp / "ref", args.rate, args.reference_vo_param or [], ref_calibrate)
        peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
        size_mb = video.stat().st_size / 2**20
    vo_s = lab["clip_wall_s"]
    rt = lab["video_s"] / vo_s
    rt_cpu = lab["video_s"] / lab["clip_cpu_s"]
    result = {
        "bench": "label_throughput",
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, no GPU",
        "load_1min_at_end": round(os.getloadavg()[0], 2),
        "video": {"size": [W, H], "fps": FPS, "seconds": args.seconds, "codec": "h264", "mb": round(size_mb, 1)},
        "pose_rate_hz": args.rate,
        "vo_params": args.vo_param,
        "encode_s": round(encode_s, 1),
        "decode_only": base,
        "label": lab,
        "label_pose_frames_per_s": round(lab["frames"] / vo_s, 1),
        "label_source_frames_per_s": round(lab["video_s"] * FPS / vo_s, 1),
        "realtime_factor_per_core": round(rt, 1),
        "realtime_factor_per_cpu_second": round(rt_cpu, 1),
        "realtime_factor_per_core_with_startup": round(lab["video_s"] / lab["wall_s_with_startup"], 1),
        "fraction_of_decode_ceiling": round(rt / base["realtime_factor"], 3),
        "goal_realtime_factor_per_core": 10.0,
        "meets_goal": rt >= 10.0,
        "meets_goal_in_cpu_time": rt_cpu >= 10.0,
        "peak_rss_mb_label_process": round(peak_mb, 1),
    }
    if ref is not None:
        result["reference"] = {
            "vo_params": args.reference_vo_param,
            "calibrate": args.reference_calibrate or "auto",
            "label": ref,
            "realtime_factor_per_core": round(ref["video_s"] / ref["clip_wall_s"], 1),
            "realtime_factor_per_cpu_second": round(ref["video_s"] / ref["clip_cpu_s"], 1),
            "cpu_time_vs_reference": round(lab["clip_cpu_s"] / ref["clip_cpu_s"], 3),
        }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
