"""How well each detector backend labels the detector-based scenarios, against the simulator's ground truth.

For every annotated frame at the label rate (all clips of a recorded dataset, up to --max-frames), the scenario
rules (`citywalker.evaluation.scenarios`) are applied once to the ground-truth annotations and once to each
available detector's output on the rendered frame; the JSON gives precision, recall and counts per scenario
(Crossing, Proximity, Crowd) and for "a traffic light in view" (the detector alone, without the Crossing rule),
the prevalence of each, and the time per frame. A scenario a detector
cannot see (Crossing for `hog`) is reported as not labelled. Unavailable backends say why.

    python bench/detector_accuracy.py DATASET [--detector-option model=ssd.pb ...] [--out result.json]

Without DATASET it records a short expert walk with `citywalker sim record-expert` into a temporary folder (or
reports itself skipped where the simulator cannot run). The last line of standard output is the JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from citywalker.atomic import atomic_write_json
from citywalker.dataset.format import Dataset
from citywalker.evaluation.detectors import (
    TRAFFIC_LIGHT,
    DetectorError,
    build_detector,
    detector_names,
    parse_option_strings,
)
from citywalker.evaluation.detectors.annotations import read_annotations, to_detections
from citywalker.evaluation.scenarios import NEEDS, ScenarioConfig, detection_flags
from citywalker.video import read_frames_at

SCENES = ("Crossing", "Proximity", "Crowd")
LIGHT = "light in view"  # a traffic light detected (score > light_score) vs one annotated: the detector alone


def annotated_frames(ds: Dataset, rate_hz: float, max_frames: int) -> list[tuple[str, float, tuple[bool, ...]]]:
    """(clip, t, ground truth (Crossing, Proximity, Crowd, light in view)) at about `rate_hz`, over all clips."""
    cfg = ScenarioConfig()
    out = []
    for rec in ds.records():
        path = ds.path("annotations", rec.id)
        if not path.exists():
            continue
        rows = read_annotations(path)
        next_t = -np.inf
        for row in rows:
            t = float(row["t"])
            if t + 1e-6 >= next_t:
                d = to_detections(row, rec.width, rec.height)
                out.append((rec.id, t, (*detection_flags(d, cfg), bool(len(d.light_boxes)))))
                next_t = t + 1.0 / rate_hz
    if len(out) > max_frames:
        keep = np.linspace(0, len(out) - 1, max_frames).round().astype(int)
        out = [out[i] for i in keep]
    return out


def _pr(pred: np.ndarray, truth: np.ndarray) -> dict:
    tp = int((pred & truth).sum())
    fp = int((pred & ~truth).sum())
    fn = int((~pred & truth).sum())
    return {
        "precision": None if tp + fp == 0 else round(tp / (tp + fp), 4),
        "recall": None if tp + fn == 0 else round(tp / (tp + fn), 4),
        "tp": tp,
        "fp": fp,
        "fn": fn,
    }


def run_detector(det, ds: Dataset, frames, truth: np.ndarray) -> dict:
    cfg = ScenarioConfig()
    pred = np.zeros_like(truth)
    by_clip: dict[str, list[int]] = {}
    for i, (clip, _, _) in enumerate(frames):
        by_clip.setdefault(clip, []).append(i)
    t0 = time.perf_counter()
    for clip, idx in by_clip.items():
        times = [frames[i][1] for i in idx]
        for i, (_, frame) in zip(idx, read_frames_at(ds.source_path(clip), times), strict=True):
            d = det.detect(frame)
            pred[i] = (*detection_flags(d, cfg), bool(np.any(d.light_scores > cfg.light_score)))
    seconds = time.perf_counter() - t0
    out: dict = {"limits": det.limits, "ms_per_frame (incl. decoding)": round(1000 * seconds / max(len(frames), 1), 1)}
    for j, s in enumerate(SCENES):
        out[s] = _pr(pred[:, j], truth[:, j]) if NEEDS[s] in det.labels else "not labelled"
    out[LIGHT] = _pr(pred[:, 3], truth[:, 3]) if TRAFFIC_LIGHT in det.labels else "not labelled"
    return out


def record_default(tmp: Path) -> Path | None:
    """A short expert walk from the simulator, or None where it cannot run here."""
    from citywalker.cli import main

    root = tmp / "sim"
    try:
        rc = main(
            [
                "sim",
                "record-expert",
                "--out",
                str(root),
                "--clips",
                "3",
                "--splits",
                "test=3",
                "--fps",
                "2",
                "--pose-hz",
                "1",
                "--seed",
                "3",
            ]
        )
    except SystemExit as e:  # no such command (simulator not built) or bad arguments
        rc = e.code
    except Exception as e:  # the renderer needs EGL
        print(f"detector_accuracy: cannot record a sim walk: {e}", file=sys.stderr)
        return None
    return root if rc == 0 and (root / "dataset.json").exists() else None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dataset", nargs="?", type=Path, help="a recorded dataset with annotations/ (default: record one)")
    ap.add_argument("--rate", type=float, default=1.0, help="frames per second of video to test")
    ap.add_argument("--max-frames", type=int, default=200, help="at most this many frames in all")
    ap.add_argument(
        "--detector-option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="options for opencv-dnn (model=…, config=…); it is tried only when given",
    )
    ap.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    args = ap.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        root = args.dataset or record_default(Path(tmp))
        if root is None:
            print(json.dumps({"skipped": "no dataset given and the simulator could not record one here"}))
            return 0
        ds = Dataset(root)
        frames = annotated_frames(ds, args.rate, args.max_frames)
        if not frames:
            print(json.dumps({"skipped": f"{root}: no annotations/ (only recorded sim data has ground truth)"}))
            return 0
        truth = np.array([f[2] for f in frames], dtype=bool)
        result: dict = {
            "dataset": str(args.dataset) if args.dataset else "sim record-expert (temporary)",
            "frames": len(frames),
            "clips": len({f[0] for f in frames}),
            "truth": "annotations (Crossing = the recorder's crossing flag, else a light in view)",
            "rules": vars(ScenarioConfig()),
            "prevalence": {s: round(float(truth[:, j].mean()), 4) for j, s in enumerate((*SCENES, LIGHT))},
            "detectors": {},
        }
        dnn_opts = parse_option_strings(args.detector_option)
        for name in detector_names():
            if name == "annotations":
                continue
            if name == "opencv-dnn" and not dnn_opts:
                result["detectors"][name] = {"skipped": "needs --detector-option model=PATH (a COCO SSD model file)"}
                continue
            try:
                det = build_detector(name, **(dnn_opts if name == "opencv-dnn" else {}))
            except DetectorError as e:
                result["detectors"][name] = {"skipped": str(e)}
                continue
            print(f"detector_accuracy: {name} on {len(frames)} frames …", file=sys.stderr, flush=True)
            result["detectors"][name] = run_detector(det, ds, frames, truth)
    if args.out:
        atomic_write_json(args.out, result)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
