"""`citywalker demo --scale tiny` end to end: every stage leaves its output, the report has every table, and a
second run skips every stage."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from citywalker.cli import main
from citywalker.dataset.evalset import EvalSet
from citywalker.dataset.format import Dataset
from citywalker.demo.pipeline import STAGE_NAMES


@pytest.mark.slow
def test_tiny_demo_end_to_end(tmp_path: Path, capsys):
    out = tmp_path / "demo-output"
    assert main(["demo", "--scale", "tiny", "--out", str(out), "--no-progress"]) == 0
    printed = capsys.readouterr().out

    # every stage finished and printed a stand-alone command
    for name in STAGE_NAMES:
        assert (out / "stages" / f"{name}.json").exists(), name
    for cmd in (
        "citywalker sim record-walks",
        "citywalker label",
        "citywalker vo-eval",
        "citywalker sim record-expert",
        "citywalker scenarios",
        "citywalker features",
        "citywalker train",
        "citywalker finetune",
        "citywalker eval",
        "citywalker closed-loop",
        "--encoder pixels",
        "--planner-checkpoint",
    ):
        assert cmd in printed, cmd

    # 1–2: videos with ground truth beside them, VO labels without it, their quality, the 1 Hz copy
    videos = sorted((out / "walks" / "videos").glob("*.mp4"))
    assert videos and all((out / "walks" / "gt" / f"{v.stem}.tum").exists() for v in videos)
    web = Dataset(out / "web")
    assert web.records(status="ok") and not (out / "web" / "gt").exists()
    quality = json.loads((out / "label-quality.json").read_text())
    pooled = quality["pooled"]["all"]
    assert np.isfinite(pooled["ate_percent"]) and pooled["ate_percent"] < 20.0  # loose: the numbers go in the report
    thin = Dataset(out / "web-1hz")
    for rec in thin.records():
        assert np.allclose(np.diff(thin.poses(rec.id).t)[:3], 1.0, atol=0.25)

    # expert runs for fine-tuning and a held-out, labelled test set; features of all three datasets
    assert Dataset(out / "expert").records(split="train") and Dataset(out / "expert-test").records(split="test")
    test_set = EvalSet.load(out / "expert-test" / "eval" / "test.npz")
    assert test_set.flags is not None and test_set.flag_source == "annotations"
    for root in (out / "web-1hz", out / "expert", out / "expert-test"):
        assert list((root / "features").glob("efficientnet-lite0-*/*.npy"))

    # 5–6: both checkpoints, the offline report and the closed-loop report
    for run in ("zero-shot", "fine-tuned"):
        assert (out / "runs" / run / "last.ckpt").exists()
    metrics = json.loads((out / "eval" / "metrics.json").read_text())
    assert {"fine-tuned", "zero-shot", "constant velocity", "straight to target"} <= set(metrics["methods"])
    # the field's baselines, trained on the same data, scored on goal images and (ViNT at this scale) driven
    for fam in ("GNM", "ViNT", "NoMaD"):
        assert {f"{fam} zero-shot", f"{fam} fine-tuned"} <= set(metrics["methods"]), fam
    base = json.loads((out / "closed-loop-baselines" / "closed_loop.json").read_text())
    assert {(r["planner"], r["gps_noise"]) for r in base["summary"]} == {("vint", 0.0), ("vint", 2.5)}
    assert list((out / "eval").glob("*.png"))
    cl = json.loads((out / "closed-loop" / "closed_loop.json").read_text())
    planners = {(r["planner"], r["gps_noise"]) for r in cl["summary"]}
    assert {("policy", 0.0), ("straight", 0.0), ("policy", 2.5), ("straight", 2.5)} <= planners
    assert (out / "closed-loop" / "closed_loop.png").exists()

    # 7: the report has every table, and its images exist
    report = (out / "report.md").read_text()
    for heading in (
        "What this run shows",
        "Label quality",
        "Table 1",
        "Table 4",
        "Closed loop in the simulator",
        "GNM, ViNT and NoMaD in closed loop",
        "the field's baselines on goal images",
        "Rerun any stage alone",
    ):
        assert heading in report, heading
    assert "| clip | segments |" in report and "| Metric | Method |" in report and "| planner | GPS σ (m) |" in report
    assert "| AOE(1) |" in report
    for line in report.splitlines():
        if line.startswith("!["):
            assert (out / line.split("](", 1)[1].rstrip(")")).exists(), line

    # a second run finds every stage complete and rewrites nothing
    written = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}
    assert main(["demo", "--scale", "tiny", "--out", str(out), "--no-progress"]) == 0
    assert capsys.readouterr().out.count("skipped") == len(STAGE_NAMES)
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()} == written
