"""The label job calibrates a camera it is not told about: a real hand-held wide-angle lens (vamr-handheld-dev),
against the data set's own calibration (K.txt, D.txt), which the labeller never reads."""

from __future__ import annotations

import numpy as np
import pytest

from citywalker.dataset.format import Dataset
from citywalker.labeling import LabelConfig, run_label_job
from citywalker.odometry import evaluate
from citywalker.trajectory import read_tum


@pytest.mark.slow
def test_a_barrel_lens_is_found_without_being_told(require, tmp_path):
    data = require.shared("data", "vamr-handheld-dev")
    k = np.loadtxt(data / "K.txt").reshape(3, 3)
    d = np.loadtxt(data / "D.txt").ravel()
    f = k[0, 0]
    k1_true = d[0] * f**2  # D.txt is in pixel units (its README): k·r_px² = k·f²·r²
    assert k1_true == pytest.approx(-0.297, abs=0.001)
    assert run_label_job([data], tmp_path / "ds", LabelConfig(workers=1), progress=False).ok == 1
    ds = Dataset(tmp_path / "ds")
    (rec,) = ds.records()
    meta = ds.meta(rec.id)
    cam = meta["camera"]
    assert meta["intrinsics_origin"].startswith("default")  # nothing was given
    assert cam["params"]["f"]["origin"] == "estimated" and cam["params"]["k1"]["origin"] == "estimated"
    assert cam["fx"] == pytest.approx(f, rel=0.05) and cam["k1"] == pytest.approx(k1_true, abs=0.05)
    assert cam["params"]["f"]["confidence"] > 0.5
    assert rec.counts["poses"] == rec.counts["frames"]  # every frame posed
    (seg,) = ds.segment_trajectories(rec.id)
    # the board-based ground truth: 2.2 m in all; the known camera gives the same ATE (bench/label_accuracy.py)
    assert evaluate(seg, read_tum(data / "groundtruth.tum")).ate_rmse < 0.05
