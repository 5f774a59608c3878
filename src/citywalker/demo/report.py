"""Stage 8: `<out>/report.md` — the run in one page: data, label quality, the offline tables, the closed loop,
what they show, and the command that redoes each stage.

The offline tables and the closed-loop table are taken from the reports their own commands wrote (so the demo
never re-types a number), with headings demoted and image links made relative to the demo folder.
"""

from __future__ import annotations

import os
import platform
from pathlib import Path
from typing import Any

from citywalker.atomic import atomic_write_text
from citywalker.dataset.evalset import SCENARIOS as SCENARIO_COLUMNS
from citywalker.demo.runner import Context, argv, command_text

KEY_SCENARIOS = ("crossing", "detour", "crowd")


def machine() -> str:
    """CPU model, core count and GPU (or none): the numbers of a run mean little without them."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    gpu = "no GPU"
    try:
        import torch

        if torch.cuda.is_available():
            gpu = f"GPU {torch.cuda.get_device_name(0)}"
    except Exception:  # the report must not fail on a broken CUDA install
        pass
    return f"{os.cpu_count()}-core CPU ({cpu}), {gpu}"


def embed(md_path: Path, root: Path, start: str, stop: str | None = None, skip_title: bool = True) -> list[str]:
    """Lines of another report from the first line starting with `start` up to (not including) `stop`,
    headings demoted by one level and image links rewritten relative to `root`."""
    lines = md_path.read_text().splitlines()
    try:
        i = next(k for k, ln in enumerate(lines) if ln.startswith(start))
    except StopIteration:
        return [f"*({md_path} has no section {start!r})*"]
    j = next((k for k, ln in enumerate(lines[i + 1 :], i + 1) if stop and ln.startswith(stop)), len(lines))
    rel = os.path.relpath(md_path.parent, root)
    out = []
    for ln in lines[i:j]:
        if ln.startswith("#"):
            ln = "#" + ln
        if ln.startswith("![") and "](" in ln and "://" not in ln:
            alt, target = ln.split("](", 1)
            ln = f"{alt}]({rel}/{target}"
        out.append(ln)
    return out


def _fmt(v: Any, digits: int = 1, unit: str = "") -> str:
    if v is None or (isinstance(v, float) and v != v):
        return "n/a"
    return f"{v:.{digits}f}{unit}"


def label_section(ctx: Context) -> list[str]:
    import json

    q = json.loads((ctx.layout.root / "label-quality.json").read_text())
    head = (
        "| clip | segments | frames tracked | path (m) | ATE RMSE (m) | ATE (% of path) | RPE trans. (%) | "
        "RPE rot. (°/frame) |"
    )
    lines = [head, "|---|---|---|---|---|---|---|---|"]
    for cid, c in q["clips"].items():
        if c.get("status") != "ok":
            lines.append(f"| {cid} | — | 0 % | — | failed: {c.get('error')} | | | |")
            continue
        lines.append(
            f"| {cid} | {c['segments']} | {_fmt(c.get('tracked_pct'), 0, ' %')} | {_fmt(c.get('path_length_m'), 0)} "
            f"| {_fmt(c.get('ate_rmse_m'), 3)} | {_fmt(c.get('ate_percent'), 2)} | "
            f"{_fmt(c.get('rpe_trans_percent'), 2)} | {_fmt(c.get('rpe_rot_deg_per_frame'), 3)} |"
        )
    for kind, p in q["pooled"].items():
        name = {"all": "all clips", "walk": "walking clips", "drive": "driving clips"}[kind]
        lines.append(
            f"| **mean, {name}** ({p['clips']}) | | {_fmt(p.get('tracked_pct'), 0, ' %')} | "
            f"{_fmt(p.get('path_length_m'), 0)} (total) | **{_fmt(p.get('ate_rmse_m'), 3)}** | "
            f"**{_fmt(p.get('ate_percent'), 2)}** | {_fmt(p.get('rpe_trans_percent'), 2)} | "
            f"{_fmt(p.get('rpe_rot_deg_per_frame'), 3)} |"
        )
    return lines


def _median_ate(ctx: Context) -> float | None:
    return ctx.summary("label")["label_quality"].get("ate_percent_median")


def _column_split(ft: dict[str, Any], zs: dict[str, Any]) -> str:
    """The scenario columns (and All) where the fine-tuned model's MAOE is lower than the zero-shot model's, and
    the rest, as " (better in Turn, …, All; not in Detour)": one bad column cannot hide behind the mean."""
    cols = [c for c in (*SCENARIO_COLUMNS, "All") if None not in (ft.get(c, {}).get("maoe"), zs.get(c, {}).get("maoe"))]
    if not cols:
        return ""
    better = [c for c in cols if ft[c]["maoe"] < zs[c]["maoe"]]
    worse = [c for c in cols if c not in better]
    return f" (better in {', '.join(better) or 'none'}; not in {', '.join(worse) or 'none'})"


def findings(ctx: Context) -> list[str]:
    """The claims of the paper checked on this run, each stated as measured (true or not)."""
    import json

    out = []
    off = ctx.summary("evaluate")["scores"]

    def mean(name: str, attr: str = "maoe") -> float | None:
        return off.get(name, {}).get("Mean", {}).get(attr)

    from citywalker.evaluation.baselines import BASELINES

    ft, zs = mean("fine-tuned"), mean("zero-shot")
    floors = {n: mean(n) for n in off if n in BASELINES}
    best_floor = min((v for v in floors.values() if v is not None), default=None)
    floor_txt = ", ".join(f"{n} {_fmt(v, 1, '°')}" for n, v in floors.items())
    beats = ft is not None and best_floor is not None and ft < best_floor
    verdict = "beats every floor" if beats else "does NOT beat the best floor"
    out.append(
        f"- Offline (scenario-mean MAOE, lower is better): fine-tuned {_fmt(ft, 1, '°')}, zero-shot "
        f"{_fmt(zs, 1, '°')}; floors: {floor_txt}. The fine-tuned model {verdict}"
        + (
            f"; fine-tuning {'improves' if ft < zs else 'does not improve'} on zero-shot"
            f"{_column_split(off.get('fine-tuned', {}), off.get('zero-shot', {}))}."
            if ft is not None and zs is not None
            else "."
        )
    )
    field = [n for n in off if n not in BASELINES and n not in ("fine-tuned", "zero-shot")]
    if field and ft is not None:
        vals = {n: mean(n) for n in field}
        beaten = [n for n, v in vals.items() if v is not None and ft < v]
        out.append(
            "- Offline, the field's baselines on goal images (scenario-mean MAOE): "
            + ", ".join(f"{n} {_fmt(v, 1, '°')}" for n, v in vals.items())
            + f". CityWalker fine-tuned ({_fmt(ft, 1, '°')}) "
            + ("beats every one." if len(beaten) == len(vals) else f"beats {', '.join(beaten) or 'none'} of them.")
        )
    cl = json.loads((ctx.layout.closed_loop / "closed_loop.json").read_text())["summary"]
    levels = sorted({r["gps_noise"] for r in cl})
    groups = [(f"GPS σ = {g:g} m", [g]) for g in levels]
    if len(levels) > 1:
        groups.append(("all GPS levels together", levels))
    for label, gs in groups:
        line = _closed_loop_finding(cl, label, gs)
        if line:
            out.append(line)
    out += _baselines_closed_loop_findings(ctx, cl)
    return out


def _baselines_closed_loop_findings(ctx: Context, policy_rows: list[dict[str, Any]]) -> list[str]:
    """Success over all routes of each baseline beside the policy's, per GPS level (their own episodes: fewer
    per scenario, the same seeded routes first)."""
    import json

    path = ctx.layout.closed_loop_baselines / "closed_loop.json"
    if not path.exists():
        return []
    rows = json.loads(path.read_text())["summary"]
    out = []
    for g in sorted({r["gps_noise"] for r in rows}):
        mine = [r for r in rows if r["gps_noise"] == g and r["group"] == "all"]
        pol = next(
            (r for r in policy_rows if r["planner"] == "policy" and r["gps_noise"] == g and r["group"] == "all"), None
        )
        parts = [f"{r['planner']} {100 * r['success_rate']:.0f} % ({r['episodes']} routes)" for r in mine]
        if pol is not None:
            parts.append(f"the policy {100 * pol['success_rate']:.0f} % ({pol['episodes']} routes)")
        out.append(
            f"- Closed loop, GPS σ = {g:g} m, the baselines on topological maps (success, all routes): "
            f"{'; '.join(parts)}."
        )
    return out


def _closed_loop_finding(summary: list[dict[str, Any]], label: str, levels: list[float]) -> str | None:
    """One finding line: success of the policy vs straight-to-target per key scenario over the episodes of
    `levels` (rates pooled by episode count), and whether the policy beats the floor on all of them."""

    def rate(planner: str, group: str) -> float | None:
        rows = [r for r in summary if r["planner"] == planner and r["group"] == group and r["gps_noise"] in levels]
        n = sum(r["episodes"] for r in rows)
        return sum(r["success_rate"] * r["episodes"] for r in rows) / n if n else None

    parts, wins = [], []
    for s in (*KEY_SCENARIOS, "all"):
        p, b = rate("policy", s), rate("straight", s)
        if p is None or b is None:
            continue
        parts.append(f"{s} {100 * p:.0f} % vs {100 * b:.0f} %")
        if s != "all":
            wins.append(p > b)
    if not parts:
        return None
    claim = (
        "the policy beats straight-to-target on all of crossings, detours and crowds"
        if wins and all(wins)
        else "the policy does NOT beat straight-to-target on every one of crossings, detours and crowds"
        if wins
        else "crossings, detours and crowds were not run"
    )
    return f"- Closed loop, {label} (success, policy vs straight-to-target): {'; '.join(parts)} — {claim}."


def write_report(ctx: Context) -> dict[str, Any]:
    lay, plan = ctx.layout, ctx.plan
    rows = []
    for st in ctx.stages:
        if st.name == "report":
            continue
        s = ctx.summary(st.name)
        rows.append(f"| {st.title} | {s['seconds']:.0f} s | {s.get('line', '')} |")
    total = sum(ctx.summary(st.name)["seconds"] for st in ctx.stages if st.name != "report")
    rec = ctx.summary("record")
    lines = [
        "# CityWalker in miniature: demo report",
        "",
        f"- Scale `{plan.scale}`: {rec['minutes']:.1f} min of synthetic web video ({rec['walking']} walking, "
        f"{rec['driving']} driving, {plan.video.width}×{plan.video.height} at {plan.video.fps} fps), "
        f"{sum(rec['ok_clips'].values())} expert runs {rec['ok_clips']}; model {plan.train.width} wide × "
        f"{plan.train.depth} layers on `{plan.train.encoder}` features.",
        f"- Machine: {machine()}; {plan.workers} worker processes; stages took {total / 60:.1f} min in all.",
        "- The web videos are labelled by visual odometry alone; the simulator's ground truth is used only to score "
        "those labels. The test routes and the closed-loop city were never seen in training.",
        "",
        "## What this run shows",
        "",
        *findings(ctx),
        "",
        "## Stages",
        "",
        "| stage | time | result |",
        "|---|---|---|",
        *rows,
        "",
        "## Label quality: VO labels against the simulator's ground truth",
        "",
        f"ATE after Sim(3) alignment per tracked segment (each has its own scale), pooled per clip; RPE between "
        f"consecutive poses at {plan.label.pose_rate_hz:g} Hz (large where the walker stands still: tiny steps). "
        "Frames tracked: pose rows written ÷ frames sampled. Median ATE over all clips: "
        f"{_fmt(_median_ate(ctx), 2, ' %')} of the path.",
        "",
        *label_section(ctx),
        "",
        "## Offline benchmark: held-out expert test routes",
        "",
        *embed(lay.offline / "report.md", lay.root, "- ", "## Table 1"),
        "",
        *embed(lay.offline / "report.md", lay.root, "## Table 1", "## Methods"),
        "",
        *embed(lay.offline / "report.md", lay.root, "## Plots"),
        "",
        "## Closed loop in the simulator",
        "",
        *embed(lay.closed_loop / "closed_loop.md", lay.root, "Closed loop"),
        "",
        f"![closed loop]({os.path.relpath(lay.closed_loop / 'closed_loop.png', lay.root)})",
        "",
        *_baselines_closed_loop_section(ctx),
        "## Rerun any stage alone",
        "",
        "```bash",
    ]
    for st in ctx.stages:
        if st.name == "report":
            continue
        lines.append(f"# {st.title}")
        lines += [command_text(c) for c in st.commands(ctx)]
    lines.append("```")
    atomic_write_text(lay.report, "\n".join(lines).rstrip() + "\n")
    return {"report": str(lay.report), "line": str(lay.report)}


def _baselines_closed_loop_section(ctx: Context) -> list[str]:
    md = ctx.layout.closed_loop_baselines / "closed_loop.md"
    if not md.exists():
        return []
    return [
        "### GNM, ViNT and NoMaD in closed loop (topological maps of goal images, recorded along each route)",
        "",
        *embed(md, ctx.layout.root, "Closed loop"),
        "",
    ]


def report_commands(ctx: Context) -> list[list[str]]:
    return [argv("citywalker demo", out=ctx.layout.root, scale=ctx.plan.scale, only="report")]
