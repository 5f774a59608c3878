"""Offline evaluation: the paper's metrics per critical scenario, scenario labelling, baselines, reports and plots.

`score(pred, gt, arrival_logits, arrival_labels, flags)` is the entry point for scoring arrays; `citywalker eval`
and `citywalker scenarios` wrap the rest (docs/evaluation.md).
"""

from __future__ import annotations

from citywalker.evaluation.metrics import ScoreRecord, action_angles, score

__all__ = ["ScoreRecord", "action_angles", "score"]
