"""Stage 6: the offline benchmark on the held-out expert test split — zero-shot and fine-tuned models beside the
constant-velocity and straight-to-target floors, in the paper's Table 1 and Table 4 layouts, with plots."""

from __future__ import annotations

from typing import Any

from citywalker.demo.runner import Context, argv
from citywalker.demo.train import FINE_TUNED, ZERO_SHOT


def evaluate_offline(ctx: Context) -> dict[str, Any]:
    from citywalker.demo.baselines import offline_methods
    from citywalker.evaluation.report import write_report
    from citywalker.evaluation.run import evaluate

    lay = ctx.layout
    methods = [(FINE_TUNED, lay.checkpoint(FINE_TUNED)), (ZERO_SHOT, lay.checkpoint(ZERO_SHOT))]
    methods += offline_methods(ctx)
    ev = evaluate(lay.expert_test, methods, split="test", progress=ctx.progress)
    paths = write_report(ev, lay.offline, plots=True, progress=ctx.progress)
    cells = ("Mean", "All", "Turn", "Crossing", "Detour", "Proximity", "Crowd", "Other")
    table = {
        m.name: {
            c: {"maoe": r.maoe, "l2": r.l2, "arrival": r.arrival, "n": r.n}
            for c in cells
            if (r := m.scores.get(c)) is not None
        }
        for m in ev.methods
    }

    def maoe(name: str) -> str:
        v = table[name].get("Mean", {}).get("maoe")
        return "n/a" if v is None else f"{v:.1f}°"

    names = [m.name for m in ev.methods]
    return {
        "samples": len(ev.evalset),
        "methods": names,
        "scores": table,
        "report": str(paths["md"]),
        "line": "scenario-mean MAOE " + ", ".join(f"{n} {maoe(n)}" for n in names) + f" → {paths['md']}",
    }


def offline_commands(ctx: Context) -> list[list[str]]:
    from citywalker.demo.baselines import offline_methods

    lay = ctx.layout
    others = [(ZERO_SHOT, lay.checkpoint(ZERO_SHOT)), *offline_methods(ctx)]
    cmd = argv(
        "citywalker eval",
        checkpoint=lay.checkpoint(FINE_TUNED),
        name=FINE_TUNED,
        data=lay.expert_test,
        split="test",
        compare=[f"{n}={p}" for n, p in others],
        out=lay.offline,
    )
    return [cmd]
