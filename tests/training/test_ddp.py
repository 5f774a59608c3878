"""DDP on CPUs with the gloo backend: 2 processes × batch 16 give the same weights as 1 process × batch 32."""

from __future__ import annotations

import os
import runpy
import subprocess
import sys
from pathlib import Path

import pytest
import torch

import citywalker

REPO = Path(__file__).resolve().parents[2]
SCRIPT = Path(__file__).with_name("ddp_script.py")


def _run(out: Path, devices: int, batch: int) -> None:
    env = dict(os.environ, PYTHONPATH=str(REPO / "src"), OMP_NUM_THREADS="1")
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), str(out), str(devices), str(batch)],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]


@pytest.mark.slow
def test_ddp_gloo_matches_single_process(tmp_path, monkeypatch):
    monkeypatch.setattr(sys, "argv", list(sys.argv))
    _run(tmp_path / "ddp", 2, 16)
    sys.argv = [str(SCRIPT), str(tmp_path / "single"), "1", "32"]  # the same script, in this process
    runpy.run_path(str(SCRIPT), run_name="__main__")
    a = torch.load(tmp_path / "ddp" / "last.ckpt", weights_only=True)
    b = torch.load(tmp_path / "single" / "last.ckpt", weights_only=True)
    assert a["global_step"] == b["global_step"] == 8
    for k, v in a["state_dict"].items():
        w = b["state_dict"][k]
        if k.endswith("self_attn.in_proj_bias"):
            # the key bias has no effect on attention (softmax is shift-invariant), so its gradient is rounding
            # noise that Adam scales up to ±lr per step; compare the query and value biases only
            v, w = torch.cat([v[:32], v[64:]]), torch.cat([w[:32], w[64:]])
        torch.testing.assert_close(v, w, atol=2e-5, rtol=1e-4, msg=k)
    run = (tmp_path / "ddp" / "run.json").read_text()
    assert '"world_size": 2' in run
    citywalker.load_policy(tmp_path / "ddp" / "last.ckpt")
