"""`citywalker demo`: the paper in miniature, end to end, on one machine.

1. `record`: synthetic "web" walking and driving videos (`citywalker sim record-walks`) and, beside them, expert
   robot runs for fine-tuning and a held-out test split whose samples get scenario flags
   (`citywalker sim record-expert`, `eval-sets`, `scenarios --detector annotations`);
2. `label`: the videos labelled by visual odometry only (`citywalker label`), the labels scored against the
   simulator's ground truth (ATE after Sim(3) alignment, RPE) and thinned to the label rate;
3. `features`: frozen-encoder features (`citywalker features`, efficientnet-lite0's mid-level block on a 3 × 6 grid);
4. `pretrain` on the pseudo-labelled videos (the zero-shot model) and 5. `finetune` on the expert data;
6. `evaluate` offline (Table 1 and Table 4 layouts with the constant-velocity and straight-to-target floors,
   `citywalker eval`) and 7. `closed-loop` (`citywalker closed-loop`, with the straight-to-target baseline);
8. `report`: `<out>/report.md`.

Each stage calls the library, prints the stand-alone command that redoes it, and keeps its output under the
output folder; a complete stage is skipped on a re-run. `DemoPlan` (`citywalker.demo.plan`) holds the sizes of
the scales. docs/demo.md has the measured numbers.
"""

from citywalker.demo.pipeline import STAGES, run_demo
from citywalker.demo.plan import SCALES, DemoPlan, make_plan

__all__ = ["SCALES", "STAGES", "DemoPlan", "make_plan", "run_demo"]
