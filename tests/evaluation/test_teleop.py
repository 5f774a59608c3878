"""End to end on a tiny dataset in the reference project's teleop format: import, draw, evaluate, report."""

from __future__ import annotations

import json
import math

import numpy as np

from citywalker.cli import main
from citywalker.dataset.evalset import SCENARIOS, EvalSet, eval_set_path

TELEOP_ORDER = ("crowd", "person_close_by", "turn", "action_target_mismatch", "crossing", "other")


def _write_teleop(root, number=10, records=40):
    """pose_label/pose_traj_XX.txt (GPS line, LiDAR pose line, flag line per 1 Hz record) and obs/ images.

    LiDAR frame: forward = −x, z up. The walk goes straight, then turns left at 0.3 rad/s for π/2.
    """
    import cv2

    from citywalker.geometry import GeoReference

    geo = GeoReference(40.7306, -73.9866)
    pos, yaw = np.zeros(2), 0.0
    lines, truth = [], []
    (root / "pose_label").mkdir(parents=True)
    obs = root / "obs" / f"traj_{number:02d}"
    obs.mkdir(parents=True)
    for k in range(records):
        lat, lon = geo.to_latlon(pos)
        flags = {"crowd": k % 5 == 0, "person_close_by": k % 7 == 0, "turn": 15 <= k < 21, "crossing": k % 6 == 0}
        flags["action_target_mismatch"] = False
        flags["other"] = not any(flags.values())
        truth.append(
            [flags[n] for n in ("turn", "crossing", "action_target_mismatch", "person_close_by", "crowd", "other")]
        )
        lines.append(f"{1700000000 + k}.0, {lat:.9f}, {lon:.9f}, 3.0, 10.0, 0.0")
        lines.append(f"{k} {pos[0]:.6f} {pos[1]:.6f} 0.0 0.0 0.0 {yaw:.6f} {100 + k}")
        lines.append(" ".join(str(int(flags[n])) for n in TELEOP_ORDER))
        img = np.full((60, 80, 3), (k * 37) % 256, np.uint8)
        img[:, : 2 * k % 80] = (200, 30, 30)
        cv2.imwrite(str(obs / f"forward_{100 + k:04d}.jpg"), img)
        # LiDAR forward is −x: move 1.3 m along the rotated −x axis
        fwd = np.array([-math.cos(yaw), -math.sin(yaw)])
        pos = pos + 1.3 * fwd
        if k >= 15:
            yaw = min(yaw + 0.3, math.pi / 2)
    (root / "pose_label" / f"pose_traj_{number:02d}.txt").write_text("\n".join(lines) + "\n")
    return np.array(truth, bool)


def test_teleop_format_end_to_end(tmp_path, tiny_checkpoint):
    import matplotlib.image

    from citywalker.dataset.format import Dataset
    from citywalker.dataset.samples import SampleConfig, build_eval_set
    from citywalker.dataset.teleop import FLAG_SOURCE, import_teleop

    truth = _write_teleop(tmp_path / "teleop")
    data = tmp_path / "data"
    import_teleop(tmp_path / "teleop", data)
    # as the paper evaluates the teleop set: past positions from GPS, heading from the last two fixes, every record
    cfg = SampleConfig(history_source="gps", gps_heading="fixes", stride=1)
    es = build_eval_set(Dataset(data), "test", seed=0, config=cfg)
    es.save(eval_set_path(data, "test"))
    assert es.flag_source == FLAG_SOURCE
    np.testing.assert_array_equal(es.flags, truth[np.round(es.t).astype(int)])

    out = tmp_path / "report"
    ckpt = tiny_checkpoint()
    assert main(["eval", "--checkpoint", str(ckpt), "--name", "ours", "--data", str(data), "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["scenarios"]["source"] == FLAG_SOURCE
    counts = {s: int(truth[np.round(es.t).astype(int), i].sum()) for i, s in enumerate(SCENARIOS)}
    assert metrics["counts"] == counts
    for cell, rec in metrics["methods"]["ours"]["scores"].items():
        if cell in counts and counts[cell] == 0:
            assert rec["maoe"] is None and rec["n"] == 0  # Detour: no sample → empty, not 0
    md = (out / "report.md").read_text()
    assert f"Scenario labels: `{FLAG_SOURCE}`" in md
    img = matplotlib.image.imread(str(out / "qualitative_turn.png"))
    assert img.ndim == 3 and img.shape[0] > 100
    loaded = EvalSet.load(eval_set_path(data, "test"))
    assert len(loaded) == len(es)
