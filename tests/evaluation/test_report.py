"""End to end on a tiny expert dataset: label scenarios, evaluate checkpoints and baselines, write the report."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from citywalker.cli import main
from citywalker.dataset.evalset import SCENARIOS, EvalSet, eval_set_path
from citywalker.evaluation import score
from citywalker.evaluation.report import write_report
from citywalker.evaluation.run import evaluate


def _flags_by_hand(t: np.ndarray) -> dict[str, np.ndarray]:
    """The tiny dataset's annotation rules (conftest `_annotation`) at pose row k = 2 t."""
    k = np.round(np.asarray(t) * 2).astype(int)
    return {"Crossing": k % 4 == 0, "Proximity": k % 3 == 1, "Crowd": k % 3 == 0}


def test_scenarios_from_annotations(tiny_expert, capsys):
    assert main(["scenarios", str(tiny_expert)]) == 0  # auto: every clip has annotations
    assert "labelled by annotations" in capsys.readouterr().out
    es = EvalSet.load(eval_set_path(tiny_expert, "test"))
    assert es.flag_source == "annotations" and es.info["scenarios"]["unlabelled"] == []
    for name, truth in _flags_by_hand(es.t).items():
        assert es.flags[:, SCENARIOS.index(name)].tolist() == truth.tolist(), name
    assert (es.flags[:, 5] == ~es.flags[:, :5].any(axis=1)).all()
    # persons shorter than 30 px (the crowd's 20 px) count as not in view; the 53 px close person stays
    assert (
        main(["scenarios", str(tiny_expert), "--detector", "annotations", "--detector-option", "min_height_px=30"]) == 0
    )
    es = EvalSet.load(eval_set_path(tiny_expert, "test"))
    assert not es.flags[:, SCENARIOS.index("Crowd")].any()
    assert es.flags[:, SCENARIOS.index("Proximity")].tolist() == _flags_by_hand(es.t)["Proximity"].tolist()
    assert es.info["scenarios"]["detector"]["options"] == {"min_height_px": 30}


def test_hog_cannot_label_crossing_and_says_so(tiny_expert, tiny_checkpoint, tmp_path):
    assert main(["scenarios", str(tiny_expert), "--detector", "hog"]) == 0
    es = EvalSet.load(eval_set_path(tiny_expert, "test"))
    assert es.info["scenarios"]["unlabelled"] == ["Crossing"]
    out = tmp_path / "rep"
    assert main(["eval", "--data", str(tiny_expert), "--out", str(out), "--no-plots"]) == 0  # baselines only
    md = (out / "report.md").read_text()
    assert "Not labelled: Crossing" in md and "persons only" in md
    row = next(line for line in md.splitlines() if line.startswith("| *share of data"))
    assert "not labelled" in row.split("|")[5]
    assert (
        json.loads((out / "metrics.json").read_text())["methods"]["constant velocity"]["scores"]["Crossing"]["maoe"]
        is None
    )


def _predict_by_hand(policy, root, es: EvalSet) -> tuple[np.ndarray, np.ndarray]:
    """The policy on the obs frames read straight from the PNG files, features rounded to the cache's float16."""
    import cv2
    import torch

    wps, logits = [], []
    for i in range(len(es)):
        folder = root / "frames" / str(es.clip_ids[i])
        frames = [
            cv2.cvtColor(cv2.imread(str(folder / f"{round(float(t) * 2):05d}.png")), cv2.COLOR_BGR2RGB)
            for t in es.obs_times[i]
        ]
        x = torch.from_numpy(np.stack(frames)).permute(0, 3, 1, 2).float()[None] / 255.0
        feats = policy.encode(x).half().float()
        w, a = policy.predict_features(feats, torch.from_numpy(es.coords[i : i + 1]).float())
        wps.append(w[0].double().numpy())
        logits.append(float(a.reshape(-1)[0]))
    return np.stack(wps), np.array(logits)


def test_eval_end_to_end(tiny_expert, tiny_checkpoint, tmp_path):
    import matplotlib.image

    import citywalker

    assert main(["scenarios", str(tiny_expert), "--detector", "annotations"]) == 0
    ckpt_a, ckpt_b = tiny_checkpoint("a.ckpt", seed=0), tiny_checkpoint("b.ckpt", seed=1)
    out = tmp_path / "results" / "run"
    argv = ["eval", "--checkpoint", str(ckpt_a), "--name", "ours", "--data", str(tiny_expert)]
    assert main([*argv, "--compare", f"seed1={ckpt_b}", "--out", str(out), "--qualitative", "Crowd", "All"]) == 0
    assert sorted(p.name for p in out.glob("qualitative_*.png")) == ["qualitative_all.png", "qualitative_crowd.png"]

    metrics = json.loads((out / "metrics.json").read_text())
    assert list(metrics["methods"]) == ["ours", "seed1", "constant velocity", "straight to target"]
    assert metrics["angle_rule"]["min_dist_m"] == 1.0 and metrics["scenarios"]["source"] == "annotations"

    # the harness's numbers equal score() on predictions made here from the PNG files
    es = EvalSet.load(eval_set_path(tiny_expert, "test"))
    wps, logits = _predict_by_hand(citywalker.load_policy(str(ckpt_a)), tiny_expert, es)
    mine = score(es.metres(wps), es.metres(es.waypoints), logits, es.arrival, es.flags)
    for cell, rec in mine.items():
        got = metrics["methods"]["ours"]["scores"][cell]
        assert got["n"] == rec.n
        assert got["maoe"] == pytest.approx(rec.maoe, abs=1e-4), cell
        assert got["l2"] == pytest.approx(rec.l2, abs=1e-5), cell
        assert got["arrival"] == pytest.approx(rec.arrival), cell

    with open(out / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 4 * 8 and {r["scenario"] for r in rows} == {"Mean", *SCENARIOS, "All"}
    ours_all = next(r for r in rows if r["method"] == "ours" and r["scenario"] == "All")
    assert float(ours_all["maoe"]) == pytest.approx(metrics["methods"]["ours"]["scores"]["All"]["maoe"])

    md = (out / "report.md").read_text()
    assert "| Metric | Method | Mean | Turn | Crossing | Detour | Proximity | Crowd | Other | All |" in md
    assert "| Method | AOE(1) | AOE(2) | AOE(3) | AOE(4) | AOE(5) | MAOE |" in md
    assert "more than 1 m away" in md and "ground truth from the recorder's annotations" in md
    for png in ("maoe_by_scenario.png", "aoe_per_step.png", "qualitative_all.png", "qualitative_crowd.png"):
        assert f"]({png})" in md
        img = matplotlib.image.imread(str(out / png))
        assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100 and img.std() > 0.01


def test_deterministic_and_cache_equals_frames(tiny_expert, tiny_checkpoint, tmp_path):
    import citywalker
    from citywalker.dataset.format import Dataset
    from citywalker.video import read_frames_at

    ckpt = tiny_checkpoint()
    runs = []
    for k in range(2):
        ev = evaluate(tiny_expert, [("ours", ckpt)], progress=False)
        write_report(ev, tmp_path / f"r{k}", progress=False)
        runs.append(ev)
    for name in ("metrics.json", "metrics.csv", "report.md", "qualitative_all.png", "maoe_by_scenario.png"):
        assert (tmp_path / "r0" / name).read_bytes() == (tmp_path / "r1" / name).read_bytes(), name
    assert runs[0].methods[0].about["inputs"].startswith("frames")

    # a feature cache made the way `citywalker features` does (one float16 row per pose row) gives the same inputs
    policy = citywalker.load_policy(str(ckpt))
    ds = Dataset(tiny_expert)
    import torch

    for rec in ds.records():
        frames = [f for _, f in read_frames_at(ds.source_path(rec.id), ds.poses(rec.id).t.tolist())]
        x = torch.from_numpy(np.stack(frames)).permute(0, 3, 1, 2).float() / 255.0
        feats = policy.encoder(x).numpy().astype(np.float16)
        path = tiny_expert / "features" / policy.encoder_key / f"{rec.id}.npy"
        path.parent.mkdir(parents=True, exist_ok=True)
        np.save(path, feats)
    cached = evaluate(tiny_expert, [("ours", ckpt)], baselines=False, progress=False).methods[0]
    assert cached.about["inputs"].startswith("feature cache")
    np.testing.assert_allclose(cached.waypoints, runs[0].methods[0].waypoints, atol=1e-5)


def test_unlabelled_set_gets_geometry_only(tiny_expert, tmp_path):
    ev = evaluate(tiny_expert, [], progress=False)  # baselines only; eval set drawn now, never labelled
    assert ev.scenarios["source"] == "geometry"
    assert ev.scenarios["unlabelled"] == ["Crossing", "Proximity", "Crowd"]
    for m in ev.methods:
        assert m.scores["Crowd"].n == 0 and m.scores["Crowd"].maoe is None
    md = write_report(ev, tmp_path / "geo", plots=False)["md"].read_text()
    assert "geometry only" in md


def test_bad_inputs_fail_clearly(tiny_expert, tmp_path, capsys):
    assert main(["eval", "--checkpoint", str(tmp_path / "none.ckpt"), "--data", str(tiny_expert)]) == 2
    assert "no such checkpoint" in capsys.readouterr().err
    assert main(["scenarios", str(tiny_expert), "--detector", "opencv-dnn"]) == 2
    assert "model=PATH" in capsys.readouterr().err
    assert main(["scenarios", str(tmp_path)]) == 2
    assert "dataset.json" in capsys.readouterr().err
    assert main(["eval", "--data", str(tiny_expert), "--qualitative", "Turns"]) == 2
    assert "unknown scenario" in capsys.readouterr().err
