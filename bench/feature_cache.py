"""Feature-cache throughput: frames/s of `citywalker features` per encoder against decode-only on the same file.

A 640×360, 30 fps H.264 video (a textured scene panned sideways, made here) is split into clips with poses at
5 Hz; the baseline decodes exactly the frames the cache needs, through the same decoder, in the same run. Each
encoder then fills a fresh cache. Default encoders: efficientnet-lite0 (224×224) and the tiny test encoder.

    python bench/feature_cache.py [--frames 60] [--threads 2] [--encoders efficientnet-lite0 tiny]

The last line of standard output is the JSON.
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from citywalker.dataset.format import ClipRecord, Dataset, DatasetInfo, DatasetWriter
from citywalker.dataset.frames import read_frames
from citywalker.features import cache_features
from citywalker.geometry import make_pose
from citywalker.trajectory import Trajectory


def make_video(path: Path, seconds: float, fps: int = 30, size=(640, 360)) -> None:
    import av

    w, h = size
    rng = np.random.default_rng(0)
    texture = (rng.random((h, w * 4, 3)) * 255).astype(np.uint8)
    texture = np.repeat(np.repeat(texture[::8, ::8], 8, 0), 8, 1)[:h]
    with av.open(str(path), "w") as out:
        st = out.add_stream("libx264", rate=fps)
        st.width, st.height, st.pix_fmt = w, h, "yuv420p"
        for i in range(int(seconds * fps)):
            x = (i * 4) % (texture.shape[1] - w)
            for pkt in st.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(texture[:, x : x + w]), "rgb24")):
                out.mux(pkt)
        for pkt in st.encode():
            out.mux(pkt)


def make_dataset(root: Path, video: Path, frames: int, rate_hz: float = 5.0, clips: int = 2) -> Dataset:
    w = DatasetWriter(root, DatasetInfo(kind="web"))
    per = frames // clips
    for c in range(clips):
        t = c * (per / rate_hz + 1.0) + np.arange(per) / rate_hz
        poses = make_pose(np.tile(np.eye(3), (per, 1, 1)), np.stack([np.zeros(per), np.zeros(per), t], 1))
        rec = ClipRecord(f"bench_{c:03d}", str(video), float(t[0]), float(t[-1]), 640, 360, 30.0)
        w.write_clip(rec, Trajectory(t, poses), {"producer": "bench"})
    return Dataset(root)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60, help="pose rows to encode in all (default: %(default)s)")
    ap.add_argument("--threads", type=int, default=torch.get_num_threads(), help="torch threads")
    ap.add_argument("--batch-size", type=int, default=16)
    ap.add_argument("--encoders", nargs="+", default=["efficientnet-lite0", "tiny"])
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        video = tmp / "bench.mp4"
        ds = make_dataset(tmp / "ds", video, args.frames)
        last = max(float(ds.poses(r.id).t[-1]) for r in ds.records())
        make_video(video, last + 1.0)
        t0 = time.perf_counter()
        n = 0
        for r in ds.records():
            n += sum(1 for _ in read_frames(video, ds.poses(r.id).t))
        decode = n / (time.perf_counter() - t0)
        result = {
            "bench": "feature_cache",
            "machine": f"{platform.machine()}, {torch.get_num_threads()} torch threads, CPU",
            "frames": n,
            "frame_size": [640, 360],
            "baseline_decode_frames_per_s": round(decode, 2),
            "encoders": {},
        }
        for name in args.encoders:
            s = cache_features(ds, name, batch_size=args.batch_size, progress=False)
            if s.failed:
                result["encoders"][name] = {"error": next(iter(s.failed.values()))}
                continue
            result["encoders"][name] = {
                "key": s.key,
                "frames_per_s": round(s.frames_per_s, 2),
                "ms_per_frame": round(1000 / s.frames_per_s, 1),
                "share_of_decode_speed": round(s.frames_per_s / decode, 4),
            }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
