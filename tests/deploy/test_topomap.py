"""GNM / ViNT / NoMaD in the closed loop: the sub-goal rule by hand, a route's topological map, and a ViNT run
through `citywalker closed-loop --planners vint …` beside the straight baseline."""

from __future__ import annotations

import json

import pytest
import torch

from citywalker.cli import main
from citywalker.config import to_dict
from citywalker.models.baselines.families import choose_subgoal
from citywalker.models.checkpoint import save_family_policy
from citywalker.models.families import goal_image_family


def test_subgoal_rule_by_hand():
    assert choose_subgoal(torch.tensor([6.0, 4.0, 5.0]), 3.0) == (1, 1)  # nearest node still 4 steps away
    assert choose_subgoal(torch.tensor([6.0, 2.0, 5.0]), 3.0) == (1, 2)  # within 3: head for the next one
    assert choose_subgoal(torch.tensor([6.0, 5.0, 1.0]), 3.0) == (2, 2)  # the last node stays


@pytest.mark.slow
def test_vint_drives_on_a_recorded_topomap(tmp_path):
    fam = goal_image_family("vint", {"mha_num_attention_layers": 1, "image_size": [32, 32]})
    torch.manual_seed(0)
    ckpt = tmp_path / "vint.ckpt"
    save_family_policy(ckpt, "vint", fam.build_network().eval(), to_dict(fam.cfg), spec=fam.spec(1.0))
    out = tmp_path / "cl"
    argv = ["closed-loop", "--planners", "vint", "straight", "--planner-checkpoint", f"vint={ckpt}"]
    argv += ["--episodes", "1", "--gps-noise", "0", "--max-time", "4", "--pedestrians", "5", "--plot-episodes", "0"]
    argv += ["--plan-hz", "1"]  # re-plan at the label rate: each plan compares the frames with up to 9 nodes
    assert main([*argv, "--out", str(out)]) == 0
    eps = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    assert {e["planner"] for e in eps} == {"vint", "straight"}
    vint = next(e for e in eps if e["planner"] == "vint")
    assert vint["steps"] > 5 and vint["time"] <= 4.0 + 1e-6
    assert json.loads((out / "planner-vint.json").read_text())["inputs"]["checkpoint"]  # its digest is recorded


def test_topomap_records_the_route(tmp_path):
    from citywalker.deploy.topomap import record_topomap
    from citywalker.sim import Env
    from citywalker.sim.config import SimConfig

    env = Env(SimConfig(pedestrians=0))
    try:
        env.reset(seed=0, scenario="forward")
        before = env.pose
        m = record_topomap(env, spacing_m=10.0)
        assert env.pose == before  # the robot did not move
        assert len(m.frames) == len(m.positions) >= 6 and m.frames[0].shape == env.render().shape
        assert (abs(m.positions[1:] - m.positions[:-1]).sum(1) > 0).all()
        assert m.frames[0].tobytes() == env.render().tobytes()  # node 0 is the start's view
    finally:
        env.close()
