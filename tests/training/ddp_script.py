"""Run by test_ddp.py: a tiny synthetic training run; Lightning's DDP launcher re-runs this file for rank 1.

usage: python ddp_script.py OUTPUT_DIR DEVICES BATCH_SIZE
"""

from __future__ import annotations

import sys
from pathlib import Path

from citywalker.training import load_train_config, train

CONFIGS = Path(__file__).resolve().parents[2] / "configs"

out, devices, batch = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
cfg = load_train_config(
    str(CONFIGS / "tiny.yaml"),
    [
        f"output_dir={out}",
        "model.width=32",
        "model.depth=1",
        "model.ff_dim=64",
        "model.dropout=0.0",
        "synthetic.train=256",
        "synthetic.val=64",
        f"synthetic.batch_size={batch}",
        "trainer.logger=none",
        "trainer.max_epochs=1",
        f"trainer.devices={devices}",
    ],
)
train(cfg, progress=False)
