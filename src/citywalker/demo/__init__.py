"""`citywalker demo`: the paper in miniature, end to end, on one machine.

1. record synthetic "web" walking and driving videos (`citywalker sim record-walks`);
2. label them with visual odometry only (`citywalker label`) and score the labels against the simulator's
   ground truth (ATE after Sim(3) alignment, RPE);
3. record expert robot runs for fine-tuning and a held-out test split with scenario flags
   (`citywalker sim record-expert`, `eval-sets`, `scenarios --detector annotations`);
4. cache frozen-encoder features (`citywalker features`, efficientnet-lite0);
5. pre-train on the pseudo-labelled videos (zero-shot) and fine-tune on the expert data (`train`, `finetune`);
6. evaluate offline (Table 1 and Table 4 layouts, with the constant-velocity and straight-to-target floors,
   `citywalker eval`) and in closed loop (`citywalker closed-loop`, with the straight-to-target baseline);
7. write `<out>/report.md`.

Each stage calls the library, prints the stand-alone command that redoes it, and keeps its output under the
output folder; a complete stage is skipped on a re-run. `DemoPlan` (`citywalker.demo.plan`) holds the sizes of
the scales. docs/demo.md has the measured numbers.
"""

from citywalker.demo.plan import SCALES, DemoPlan, make_plan

__all__ = ["SCALES", "DemoPlan", "make_plan", "run_demo"]


def run_demo(*args, **kwargs):
    """See `citywalker.demo.pipeline.run_demo` (imported lazily: it pulls in every stage)."""
    from citywalker.demo.pipeline import run_demo as _run

    return _run(*args, **kwargs)
