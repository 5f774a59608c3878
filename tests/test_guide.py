"""docs/guide.md runs: every `bash` block of the user's guide, in order, at a tiny scale, so it cannot rot.

The guide's first block sets the names its commands use (VIDEOS, DATA, WEIGHTS, …); here they point at a 40 s
simulated walk, a tiny DINOv2 saved like a hub checkpoint, a three-trajectory teleop set in the reference's
format, and training overrides that make a one-layer network. Blocks preceded by a
`<!-- not run by the guide test: why -->` line are left out (they need a phone or a robot); every other block
must exit 0, and the outputs the guide promises must be there.
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
GUIDE = REPO / "docs" / "guide.md"
BLOCK = re.compile(r"(<!-- not run by the guide test: [^>]*-->\n)?```bash\n(.*?)```", re.S)


def guide_blocks() -> list[tuple[str, bool]]:
    """(script, run by this test?) for each bash block of the guide, in order."""
    return [(m.group(2), m.group(1) is None) for m in BLOCK.finditer(GUIDE.read_text())]


def _teleop(root: Path) -> None:
    """Trajectories 01 (train), 09 (val) and 10 (test) of the reference's teleop format (tests/dataset)."""
    spec = importlib.util.spec_from_file_location("teleop_files", REPO / "tests" / "dataset" / "test_teleop.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    for number in (1, 9, 10):
        mod.write_teleop(root, number, n=40)


def _tiny_dinov2(folder: Path) -> None:
    import torch
    from transformers import Dinov2Config, Dinov2Model

    torch.manual_seed(0)
    cfg = Dinov2Config(
        hidden_size=32, num_hidden_layers=2, num_attention_heads=4, intermediate_size=64, image_size=28, patch_size=14
    )
    Dinov2Model(cfg).save_pretrained(folder)


def test_the_guide_commands_run_end_to_end(tmp_path):
    blocks = guide_blocks()
    assert len(blocks) >= 8 and blocks[0][1], "the guide starts with the block that sets its names"
    assert any(not run for _, run in blocks), "the phone / robot steps are marked as not run"
    names = set(re.findall(r"^([A-Z_]+)=", blocks[0][0], re.M))
    venv_bin = Path(sys.executable).parent
    env = dict(os.environ, PATH=f"{venv_bin}:{os.environ['PATH']}", PYTHONPATH=str(REPO / "src"))
    rec = tmp_path / "rec"
    subprocess.run(
        ["citywalker", "sim", "record-walks", "--out", str(rec), "--hours", "0.011", "--width", "320", "--height",
         "180", "--seed", "4"],
        check=True, env=env, capture_output=True, text=True,
    )  # fmt: skip
    _tiny_dinov2(tmp_path / "dinov2")
    _teleop(tmp_path / "teleop")
    small = "model.width=32 model.depth=1 model.heads=2 model.ff_dim=64 data.batch_size=4 data.num_workers=0"
    tiny = {
        "VIDEOS": str(rec / "videos"),
        "DATA": str(tmp_path / "data"),
        "RUNS": str(tmp_path / "runs"),
        "ENCODER": "dinov2-base",
        "WEIGHTS": str(tmp_path / "dinov2"),
        "TELEOP": str(tmp_path / "teleop"),
        "GPUS": "1",
        "TRAIN_SET": f"trainer.accelerator=cpu trainer.max_epochs=1 trainer.logger=none {small}",
        "FINETUNE_SET": "trainer.accelerator=cpu trainer.max_epochs=1 trainer.logger=none data.batch_size=4 "
        "data.num_workers=0",
        "CLOSED_LOOP_SET": "--episodes 1 --max-time 4 --pedestrians 5 --plot-episodes 1",
    }
    assert names == set(tiny), f"the guide's names changed: {sorted(names)}"
    prelude = "set -euo pipefail\ncd " + str(REPO) + "\n" + "".join(f"{k}='{v}'\n" for k, v in tiny.items())
    for i, (script, run) in enumerate(blocks[1:], 1):
        if not run:
            continue
        r = subprocess.run(["bash", "-c", prelude + script], env=env, capture_output=True, text=True)
        assert r.returncode == 0, f"guide block {i} failed:\n{script}\n{r.stderr[-3000:]}"
    runs = tmp_path / "runs"
    for promised in ("pretrain/last.ckpt", "finetune/last.ckpt", "eval/report.md", "closed-loop/closed_loop.json"):
        assert (runs / promised).is_file(), promised
    report = json.loads((runs / "closed-loop" / "closed_loop.json").read_text())
    assert {r["planner"] for r in report["summary"]} == {"policy", "straight"}
    assert (tmp_path / "data" / "walks" / "identity.json").is_file()


@pytest.mark.parametrize("script", [s for s, run in guide_blocks() if not run])
def test_the_blocks_left_out_still_name_real_commands(script):
    """What the test cannot run (a phone, a robot) at least names a command and options that exist."""
    from citywalker.cli import build_parser

    for line in script.replace("\\\n", " ").splitlines():  # a command wrapped with "\" is one line
        line = line.split("#")[0].strip()
        if line.startswith("citywalker "):
            args = line.split()[1:]
            build_parser().parse_args([a for a in args if not a.startswith("$")])
        elif line.startswith("python "):
            assert (REPO / line.split()[1]).is_file(), line
