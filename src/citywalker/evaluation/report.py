"""Reports of an `Evaluation`: metrics.json, metrics.csv and report.md (the paper's Table 1 and Table 4 layouts).

Nothing in them depends on the clock or the machine, so the same checkpoint and data give the same files.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from citywalker import __version__
from citywalker.atomic import atomic_write_text
from citywalker.config import git_revision
from citywalker.dataset.evalset import SCENARIOS
from citywalker.evaluation.metrics import ScoreRecord, shares
from citywalker.evaluation.run import Evaluation

CELLS = ("Mean", *SCENARIOS, "All")


def summary(ev: Evaluation) -> dict[str, Any]:
    """The content of metrics.json: setup, scenario labelling, shares and every method's records."""
    es = ev.evalset
    return {
        "creator": f"citywalker {__version__}",
        "git_revision": git_revision(),
        "dataset": str(ev.dataset.root),
        "split": ev.split,
        "samples": len(es),
        "clips": int(len(set(np.asarray(es.clip_ids).astype(str).tolist()))),
        "eval_set": {k: es.info.get(k) for k in ("seed", "sample_config", "label_rate_hz") if k in es.info},
        "angle_rule": {
            "min_dist_m": ev.min_dist,
            "text": f"angles count only where the last ground-truth waypoint is more than {ev.min_dist:g} m away",
        },
        "scenarios": ev.scenarios,
        "shares_pct": shares(ev.flags),
        "counts": {s: int(ev.flags[:, i].sum()) for i, s in enumerate(SCENARIOS)},
        "methods": {
            m.name: {"kind": m.kind, "about": m.about, "scores": {c: r.to_dict() for c, r in m.scores.items()}}
            for m in ev.methods
        },
    }


CSV_FIELDS = (
    ["method", "kind", "scenario", "n", "n_angle", "share_pct", "maoe"]
    + [f"aoe{k}" for k in range(1, 6)]
    + ["l2"]
    + [f"l2_{k}" for k in range(1, 6)]
    + ["arrival"]
)


def csv_text(ev: Evaluation) -> str:
    """One row per method × cell; empty fields where a cell has no samples (never 0)."""
    sh = shares(ev.flags)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_FIELDS)
    for m in ev.methods:
        for cell in CELLS:
            r = m.scores.get(cell)
            if r is None:
                continue
            share = 100.0 if cell == "All" else sh.get(cell)
            row: list[Any] = [m.name, m.kind, cell, r.n, r.n_angle, _num(share, 3)]
            row += [_num(r.maoe)] + [_num(v) for v in (r.aoe or (None,) * 5)]
            row += [_num(r.l2)] + [_num(v) for v in (r.l2_steps or (None,) * 5)]
            row += [_num(r.arrival)]
            w.writerow(row)
    return buf.getvalue()


def _num(v: float | None, digits: int = 6) -> str:
    return "" if v is None else f"{v:.{digits}f}"


def _fmt(v: float | None, digits: int) -> str:
    return "n/a" if v is None else f"{v:.{digits}f}"


def _table1(ev: Evaluation) -> list[str]:
    sh = shares(ev.flags)
    counts = ev.flags.sum(axis=0)
    unl = set(ev.scenarios.get("unlabelled") or [])
    head = "| Metric | Method | " + " | ".join(CELLS) + " |"
    lines = [head, "|" + "---|" * (len(CELLS) + 2)]
    share_cells = ["—"]
    for i, s in enumerate(SCENARIOS):
        share_cells.append("not labelled" if s in unl else f"{sh[s]:.1f} % ({int(counts[i])})")
    share_cells.append(f"100 % ({len(ev.flags)})")
    lines.append("| *share of data (samples)* | | " + " | ".join(share_cells) + " |")
    first = ev.methods[0].scores
    angle_cells = [str(first[c].n_angle) if c in first and first[c].n else "—" for c in CELLS]
    lines.append("| *samples scored for angles* | | " + " | ".join(angle_cells) + " |")
    for label, attr, digits in (("L2 (m) ↓", "l2", 2), ("MAOE (°) ↓", "maoe", 1), ("Arrival (%) ↑", "arrival", 1)):
        for j, m in enumerate(ev.methods):
            vals = []
            for c in CELLS:
                r: ScoreRecord | None = m.scores.get(c)
                vals.append("n/a" if r is None else _fmt(getattr(r, attr), digits))
            lines.append(f"| {label if j == 0 else ''} | {m.name} | " + " | ".join(vals) + " |")
    return lines


def _table4(ev: Evaluation, cell: str) -> list[str]:
    lines = ["| Method | AOE(1) | AOE(2) | AOE(3) | AOE(4) | AOE(5) | MAOE |", "|---|---|---|---|---|---|---|"]
    for m in ev.methods:
        r = m.scores.get(cell)
        aoe = r.aoe if r is not None and r.aoe is not None else (None,) * 5
        maoe = r.maoe if r is not None else None
        lines.append(f"| {m.name} | " + " | ".join(_fmt(v, 2) for v in (*aoe, maoe)) + " |")
    return lines


def _scenario_text(ev: Evaluation) -> list[str]:
    sc = ev.scenarios
    det = sc.get("detector") or {}
    out = []
    source = sc.get("source", "geometry")
    if source == "geometry":
        out.append(
            "- Scenario labels: geometry only (Turn, Detour) — the set was not labelled by a detector; run "
            "`citywalker scenarios` to add Crossing, Proximity and Crowd."
        )
    else:
        out.append(f"- Scenario labels: `{source}`. {det.get('limits', '')}".rstrip())
        if det:
            extra = {k: v for k, v in det.items() if k not in ("name", "labels", "limits")}
            if extra:
                out.append(f"  Detector details: {json.dumps(extra, sort_keys=True)}.")
    cfg = sc.get("config")
    if cfg:
        out.append(
            f"- Rules: Turn |φ_action| > {cfg['turn_deg']:g}°; Detour |φ_action − φ_target| > {cfg['detour_deg']:g}° "
            f"(both only where the 5th waypoint is more than {cfg.get('min_action_m', 0):g} m away); "
            f"Crossing: a traffic light with score > {cfg['light_score']:g}; Proximity: the largest person box "
            f"> {100 * cfg['proximity_area']:g} % of the image; Crowd: ≥ {cfg['crowd_persons']} persons with score "
            f"> {cfg['person_score']:g}; Other: none of these. Scenarios overlap."
        )
    unl = sc.get("unlabelled") or []
    if unl:
        out.append(
            f"- Not labelled: {', '.join(unl)} (shown as n/a, left out of Mean); Other means none of the "
            "labelled scenarios, so it also holds samples of the unlabelled ones."
        )
    return out


def markdown(ev: Evaluation, plots: list[str] | None = None) -> str:
    es = ev.evalset
    n_clips = len(set(np.asarray(es.clip_ids).astype(str).tolist()))
    seed = es.info.get("seed")
    all_rec = ev.methods[0].scores["All"]
    lines = [
        f"# Evaluation: `{Path(ev.dataset.root).name}` / {ev.split}",
        "",
        f"- {len(es)} samples from {n_clips} clip(s); evaluation set `eval/{ev.split}.npz`"
        + (f", drawn once with seed {seed}" if seed is not None else "")
        + " (targets, arrival labels and input noise stored, so every run scores the same samples).",
        f"- Angles (AOE, MAOE) count only where the last ground-truth waypoint is more than {ev.min_dist:g} m away: "
        f"{all_rec.n_angle} of {all_rec.n} samples. L2 and Arrival use every sample.",
        "- L2: Euclidean error in metres (step units × each clip's step length), the largest of the 5 steps, "
        "averaged; MAOE: the largest of the 5 angle errors, averaged. Arrival: accuracy of sigmoid(logit) > 0.5.",
        "- Mean: unweighted mean over the scenarios that hold samples; All: mean over samples. Empty cells: n/a.",
        *_scenario_text(ev),
        "",
        "## Table 1: metrics per critical scenario",
        "",
        *_table1(ev),
        "",
        "## Table 4: AOE per step, scenario mean",
        "",
        *_table4(ev, "Mean"),
        "",
        "AOE per step over all samples:",
        "",
        *_table4(ev, "All"),
        "",
        "## Methods",
        "",
    ]
    for m in ev.methods:
        about = "; ".join(f"{k}: {v}" for k, v in m.about.items() if v is not None)
        lines.append(f"- **{m.name}** ({m.kind}) — {about}")
    if plots:
        lines += ["", "## Plots", ""]
        for p in plots:
            lines += [f"![{Path(p).stem}]({p})", ""]
    return "\n".join(lines).rstrip() + "\n"


def write_report(
    ev: Evaluation,
    out: str | Path,
    plots: bool = True,
    qualitative_for: list[str] | None = None,
    progress: bool = True,
) -> dict[str, Path]:
    """Write metrics.json, metrics.csv, report.md (and the PNG plots) into `out`; returns the paths.

    `qualitative_for` picks the scenarios with a qualitative figure (None = all labelled ones and All)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"json": out / "metrics.json", "csv": out / "metrics.csv", "md": out / "report.md"}
    atomic_write_text(paths["json"], json.dumps(summary(ev), indent=2) + "\n")
    atomic_write_text(paths["csv"], csv_text(ev))
    names: list[str] = []
    if plots:
        from citywalker.evaluation.plots import write_plots

        for p in write_plots(ev, out, qualitative_for, progress=progress):
            paths[p.stem] = p
            names.append(p.name)
    atomic_write_text(paths["md"], markdown(ev, names))
    return paths
