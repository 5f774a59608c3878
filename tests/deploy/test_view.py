"""A closed-loop episode recorded to Rerun and read back: every step's frame, the plans' waypoints, the route."""

from __future__ import annotations

import numpy as np
import pytest

from citywalker.cli import main
from citywalker.deploy.closed_loop import ClosedLoopConfig


@pytest.mark.slow
def test_episode_recording_holds_frames_and_waypoints(require, tmp_path, tiny_ckpt, monkeypatch):
    require.module("rerun")
    import dataclasses

    from rerun.chunk import RrdReader

    import citywalker.deploy.view as view

    base = ClosedLoopConfig()
    sim = dataclasses.replace(base.robot.sim, timeout_s=4.0, pedestrians=5)
    small = dataclasses.replace(base, robot=dataclasses.replace(base.robot, sim=sim))
    monkeypatch.setattr(view, "ClosedLoopConfig", lambda: small)
    out = tmp_path / "episode.rrd"
    assert main(["view", "closed-loop", "--checkpoint", str(tiny_ckpt), "--seed", "1", "--out", str(out)]) == 0
    chunks = list(RrdReader(out).store().stream())
    rows = {}
    for ch in chunks:
        rows.setdefault(ch.entity_path, []).append(ch.to_record_batch())
    steps = sum(b.num_rows for b in rows["/camera/image"])
    assert steps >= 4 * sim.control_hz - 1  # one frame per control step of the 4 s episode
    image = rows["/camera/image"][0]
    fmt = image.column("Image:format")[0].as_py()
    assert fmt and (fmt[0]["height"], fmt[0]["width"]) == (sim.camera.height, sim.camera.width)
    plans = [p for b in rows["/world/plan"] for p in b.column("Points2D:positions").to_pylist()]
    assert len(plans) >= steps - 1 and all(len(p) == 5 for p in plans)  # five waypoints per plan
    route = rows["/world/route"][0].column("Points2D:positions").to_pylist()[0]
    assert len(route) >= 2 and np.isfinite(np.array(route)).all()
    assert "/world/truth" in rows and "/control/status" in rows
