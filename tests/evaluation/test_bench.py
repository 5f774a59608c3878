"""bench/detector_accuracy.py on the tiny annotated dataset: ground truth, counts and skipped backends."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parents[2] / "bench" / "detector_accuracy.py"


def test_detector_accuracy_bench(tiny_expert):
    env = {**os.environ, "PYTHONPATH": str(BENCH.parents[1] / "src")}
    out = subprocess.run(
        [sys.executable, str(BENCH), str(tiny_expert), "--max-frames", "40"],
        capture_output=True,
        text=True,
        env=env,
        check=True,
    )
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["frames"] == 40 and result["clips"] == 3
    hog = result["detectors"]["hog"]
    assert hog["Crossing"] == "not labelled" and hog["light in view"] == "not labelled"
    # 80×60 frames are smaller than HOG's 64×128 window: it finds nobody, so every true Crowd frame is missed
    crowd = hog["Crowd"]
    assert crowd["tp"] == 0 and crowd["fp"] == 0 and crowd["recall"] == 0.0 and crowd["precision"] is None
    assert crowd["fn"] == round(result["prevalence"]["Crowd"] * 40)
    assert "skipped" in result["detectors"]["maskrcnn"]  # no torchvision (or no weights) here
    assert "model=PATH" in result["detectors"]["opencv-dnn"]["skipped"]
