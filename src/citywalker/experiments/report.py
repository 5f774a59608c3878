"""An experiment's results: `points.json` (every point), a markdown table and, for the data-scaling sweep, the
paper's plot (scenario-mean MAOE ↓ against hours of video, log x; zero-shot and fine-tuned, floors as lines).

Each row of the table is one value of what the experiment varies (an amount, a mix, a size, an ablation), with
the mean over trainer seeds and their spread (min–max). Costs are stage wall and CPU seconds per hour of video.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from citywalker.atomic import atomic_path, atomic_write_json, atomic_write_text
from citywalker.experiments.plan import ABLATIONS, ExperimentPlan

FLOORS = ("constant velocity", "straight to target")


def group_key(plan: ExperimentPlan, point: dict[str, Any]) -> str:
    """What the point's row is: its amount, mix, size or ablation."""
    if plan.kind == "scale":
        return f"{point['hours']:g} h"
    if plan.kind == "mix":
        return point["mix"]
    if plan.kind == "size":
        return f"{point['width']} × {point['depth']}"
    return point["ablation"] or "baseline"


def _maoe(result: dict[str, Any], method: str, cell: str = "Mean") -> float | None:
    v = result["offline"].get(method, {}).get(cell, {}).get("maoe")
    return None if v is None else float(v)


def summarise(plan: ExperimentPlan, results: list[dict[str, Any]], floors_cl: dict[str, Any]) -> dict[str, Any]:
    """Rows (mean, min, max over seeds of each method's scenario-mean MAOE, All, closed-loop success) and floors."""
    rows: dict[str, dict[str, Any]] = {}
    for r in results:
        rows.setdefault(group_key(plan, r["point"]), {"points": []})["points"].append(r)
    methods = ["zero-shot"] + (["fine-tuned"] if plan.finetune else [])
    for row in rows.values():
        pts = row["points"]
        for m in methods:
            for cell in ("Mean", "All"):
                vals = [v for p in pts if (v := _maoe(p, m, cell)) is not None]
                if vals:
                    row[f"{m} {cell}"] = {
                        "mean": float(np.mean(vals)),
                        "min": min(vals),
                        "max": max(vals),
                        "n": len(vals),
                    }
        if plan.closed_loop:
            levels = sorted({k for p in pts for k in (p["closed_loop"] or {})}, key=float)
            row["closed_loop"] = {lv: float(np.mean([p["closed_loop"][lv] for p in pts])) for lv in levels}
        row["seconds"] = float(np.mean([sum(t["seconds"] for t in p["times"].values()) for p in pts]))
    first = results[0]
    floor = {f: {c: _maoe(first, f, c) for c in ("Mean", "All")} for f in FLOORS}
    return {
        "rows": {k: {kk: vv for kk, vv in v.items() if kk != "points"} for k, v in rows.items()},
        "floors_offline": floor,
        "floors_closed_loop": floors_cl,
    }


def _cell(stat: dict[str, Any] | None) -> str:
    if not stat:
        return "—"
    spread = f" ({stat['min']:.1f}–{stat['max']:.1f})" if stat["n"] > 1 else ""
    return f"{stat['mean']:.1f}°{spread}"


def markdown(plan: ExperimentPlan, summary: dict[str, Any], costs: dict[str, Any]) -> str:
    methods = ["zero-shot"] + (["fine-tuned"] if plan.finetune else [])
    head = ["row"] + [f"{m} MAOE mean (seeds min–max)" for m in methods] + [f"{m} MAOE All" for m in methods]
    levels = sorted({lv for r in summary["rows"].values() for lv in r.get("closed_loop", {})}, key=float)
    head += [f"closed loop σ {lv} m" for lv in levels] + ["s / point"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, r in summary["rows"].items():
        label = f"{name}: {ABLATIONS[name][0]}" if name in ABLATIONS else name
        cells = [label] + [_cell(r.get(f"{m} Mean")) for m in methods] + [_cell(r.get(f"{m} All")) for m in methods]
        cells += [f"{100 * r['closed_loop'][lv]:.0f} %" for lv in levels] + [f"{r['seconds']:.0f}"]
        lines.append("| " + " | ".join(cells) + " |")
    for f, v in summary["floors_offline"].items():
        cl = [
            f"{100 * summary['floors_closed_loop'][lv]:.0f} %"
            if f == "straight to target" and lv in summary["floors_closed_loop"]
            else "—"
            for lv in levels
        ]
        mean = "—" if v["Mean"] is None else f"{v['Mean']:.1f}°"
        every = "—" if v["All"] is None else f"{v['All']:.1f}°"
        lines.append(
            "| " + " | ".join([f"floor: {f}", *[mean] * len(methods), *[every] * len(methods), *cl, "—"]) + " |"
        )
    out = [f"# Experiment `{plan.kind}`", "", "\n".join(lines), ""]
    out += [
        "Offline: scenario-mean and all-sample MAOE on the held-out expert test runs (lower is better); the mean "
        "over trainer seeds, their spread in brackets. Closed loop: success over the demo's routes.",
        "",
    ]
    if costs:
        out += ["| stage | seconds per hour of video | CPU seconds per hour |", "|---|---|---|"]
        out += [f"| {k} | {v['seconds_per_hour']:.0f} | {v['cpu_seconds_per_hour']:.0f} |" for k, v in costs.items()]
    return "\n".join(out) + "\n"


def plot_scale(plan: ExperimentPlan, summary: dict[str, Any], path: Path) -> None:
    """MAOE (scenario mean) against hours of video, log x: zero-shot (and fine-tuned) with the seeds' spread."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.2, 3.8))
    hours = sorted(float(k.split()[0]) for k in summary["rows"])
    for m, colour in (("zero-shot", "tab:red"), ("fine-tuned", "tab:purple")):
        stats = [summary["rows"][f"{h:g} h"].get(f"{m} Mean") for h in hours]
        if not all(stats):
            continue
        mean = np.array([s["mean"] for s in stats])
        err = np.array([[s["mean"] - s["min"] for s in stats], [s["max"] - s["mean"] for s in stats]])
        ax.errorbar(hours, mean, yerr=err, marker="o", capsize=3, color=colour, label=f"CityWalker {m}")
    for (name, v), style in zip(summary["floors_offline"].items(), (":", "--"), strict=True):
        if v["Mean"] is not None:
            ax.axhline(v["Mean"], color="0.4", linestyle=style, label=name)
    ax.set_xscale("log")
    ax.set_xticks(hours, [f"{h:g}" for h in hours])
    ax.set_xticks([], minor=True)  # the log axis's minor labels would print over the amounts
    ax.set_xlabel("hours of web video (log)")
    ax.set_ylabel("MAOE scenario mean (°) ↓")
    ax.set_title(f"Data scale ({plan.mix} videos)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


def write(
    plan: ExperimentPlan, out: Path, results: list[dict[str, Any]], summary: dict[str, Any], costs: dict[str, Any]
) -> dict[str, Path]:
    paths = {"json": out / "points.json", "md": out / f"{plan.kind}.md"}
    atomic_write_json(paths["json"], {"kind": plan.kind, "points": results, "summary": summary, "costs": costs})
    atomic_write_text(paths["md"], markdown(plan, summary, costs))
    if plan.kind == "scale" and len(summary["rows"]) > 1:
        paths["png"] = out / "scale.png"
        plot_scale(plan, summary, paths["png"])
    return paths
