"""PNG plots of an `Evaluation` (matplotlib, Agg backend, no display needed).

- `qualitative_<scenario>.png`: for the worst, median and best sample of a scenario (ranked by the first method's
  largest angle error, or its L2 where no angle counts), the current frame beside a top-down view in metres
  (agent frame: x right, y forward): past positions, ground-truth and predicted waypoints, and the target.
- `maoe_by_scenario.png`: MAOE per scenario, methods side by side.
- `aoe_per_step.png`: AOE(k), k = 1..5, per method (scenario mean and all samples).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from citywalker.atomic import atomic_path  # noqa: E402
from citywalker.config import ConfigError  # noqa: E402
from citywalker.dataset.evalset import SCENARIOS  # noqa: E402
from citywalker.evaluation.metrics import sample_errors  # noqa: E402
from citywalker.evaluation.run import Evaluation, MethodResult  # noqa: E402

CELLS = ("Mean", *SCENARIOS, "All")
COLORS = ("#d62728", "#1f77b4", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22")
DPI = 90


def _save(fig, path: Path) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=DPI, format="png", metadata={"Software": None})
    plt.close(fig)
    return path


def pick_samples(values: np.ndarray, members: np.ndarray) -> list[tuple[str, int]]:
    """(label, index) of the worst, median and best member by `values` (NaN = not ranked), ties by index."""
    idx = np.flatnonzero(members & np.isfinite(values))
    if len(idx) == 0:
        return []
    order = idx[np.lexsort((idx, values[idx]))]  # ascending value, then index
    picks = [("worst", int(order[-1])), ("median", int(order[(len(order) - 1) // 2])), ("best", int(order[0]))]
    seen: set[int] = set()
    out = []
    for label, i in picks:
        if i not in seen:
            seen.add(i)
            out.append((label, i))
    return out


def _frame(ev: Evaluation, i: int) -> np.ndarray | None:
    from citywalker.video import read_frames_at

    clip = str(ev.evalset.clip_ids[i])
    try:
        for _, frame in read_frames_at(ev.dataset.source_path(clip), [float(ev.evalset.t[i])]):
            return frame
    except (OSError, ValueError):
        return None
    return None


def _top_down(ax, ev: Evaluation, i: int, methods: list[MethodResult]) -> None:
    es = ev.evalset
    s = float(es.step_length[i])
    past = np.asarray(es.coords[i, :5], dtype=np.float64) * s
    target = np.asarray(es.coords[i, 5], dtype=np.float64) * s
    gt = np.vstack([[0.0, 0.0], np.asarray(es.waypoints[i], dtype=np.float64) * s])
    ax.plot(past[:, 0], past[:, 1], "o-", color="0.55", ms=3, lw=1.2, label="past")
    ax.plot(gt[:, 0], gt[:, 1], "o-", color="#2ca02c", ms=4, lw=2.0, label="ground truth")
    pts = [past, gt]
    for j, m in enumerate(methods):
        p = np.vstack([[0.0, 0.0], m.waypoints[i] * s])
        pts.append(p)
        ax.plot(
            p[:, 0],
            p[:, 1],
            "x--" if j else "s-",
            color=COLORS[j % len(COLORS)],
            ms=4,
            lw=1.5 if j == 0 else 1.0,
            alpha=1.0 if j == 0 else 0.6,
            label=m.name,
        )
    box = np.vstack(pts)
    lo, hi = box.min(axis=0), box.max(axis=0)
    span = max(float((hi - lo).max()), 2.0)
    centre = (lo + hi) / 2
    half = 0.6 * span
    if np.all(np.abs(target - centre) <= 1.5 * half):
        ax.plot(*target, "*", color="gold", mec="k", ms=12, label="target")
        half = max(half, float(np.abs(target - centre).max()) * 1.1)
    else:  # far target: an arrow towards it at the edge of the view
        d = (target - centre) / np.linalg.norm(target - centre)
        tip = centre + d * half * 0.95
        ax.annotate("", xy=tip, xytext=centre + d * half * 0.55, arrowprops={"arrowstyle": "->", "color": "goldenrod"})
        ha = "left" if d[0] < -0.3 else "right" if d[0] > 0.3 else "center"  # keep the label inside the view
        ax.text(*tip, f"target {np.linalg.norm(target):.0f} m", fontsize=7, ha=ha, va="bottom")
    ax.plot(0, 0, "k^", ms=7)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_xlabel("x right (m)", fontsize=7)
    ax.set_ylabel("y forward (m)", fontsize=7)
    ax.tick_params(labelsize=6)


def qualitative(ev: Evaluation, scenario: str, path: Path) -> Path | None:
    """The qualitative figure of one scenario ("All" for every sample); None when it has no samples."""
    members = np.ones(len(ev.flags), bool) if scenario == "All" else ev.flags[:, SCENARIOS.index(scenario)]
    if not members.any():
        return None
    es = ev.evalset
    first = ev.methods[0]
    maoe, l2 = sample_errors(es.metres(first.waypoints), es.metres(es.waypoints), ev.min_dist)
    by_angle = members & np.isfinite(maoe)
    picks = pick_samples(maoe, members) if by_angle.any() else pick_samples(l2, members)
    fig, axes = plt.subplots(
        len(picks), 2, figsize=(8.0, 2.9 * len(picks)), squeeze=False, gridspec_kw={"width_ratios": [1.5, 1.0]}
    )
    for row, (label, i) in enumerate(picks):
        frame = _frame(ev, i)
        ax = axes[row, 0]
        if frame is not None:
            ax.imshow(frame)
        else:
            ax.text(0.5, 0.5, "frame unavailable", ha="center", va="center", transform=ax.transAxes)
        ax.set_xticks([])
        ax.set_yticks([])
        err = f"MAOE {maoe[i]:.1f}°" if np.isfinite(maoe[i]) else "angles not scored"
        ax.set_title(
            f"{scenario} — {label}: {first.name} {err}, L2 {l2[i]:.2f} m\n{es.clip_ids[i]} t = {float(es.t[i]):.1f} s",
            fontsize=8,
        )
        _top_down(axes[row, 1], ev, i, ev.methods)
    axes[0, 1].legend(fontsize=6, loc="best")
    fig.tight_layout()
    return _save(fig, path)


def maoe_bars(ev: Evaluation, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(10.0, 3.6))
    k = len(ev.methods)
    width = 0.8 / k
    x = np.arange(len(CELLS))
    for j, m in enumerate(ev.methods):
        vals = [m.scores.get(c).maoe if m.scores.get(c) is not None else None for c in CELLS]
        ys = [np.nan if v is None else v for v in vals]
        ax.bar(x - 0.4 + width * (j + 0.5), ys, width, label=m.name, color=COLORS[j % len(COLORS)])
    for xi, c in enumerate(CELLS):
        if all(m.scores.get(c) is None or m.scores[c].maoe is None for m in ev.methods):
            ax.text(xi, 0.5, "n/a", ha="center", va="bottom", fontsize=8, color="0.4")
    ax.set_xticks(x, CELLS)
    ax.set_ylabel("MAOE (°)")
    ax.set_title("MAOE per scenario (lower is better)")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def aoe_steps(ev: Evaluation, path: Path) -> Path:
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.4), sharey=True)
    steps = np.arange(1, 6)
    for ax, cell in zip(axes, ("Mean", "All"), strict=True):
        for j, m in enumerate(ev.methods):
            r = m.scores.get(cell)
            if r is not None and r.aoe is not None:
                ax.plot(steps, r.aoe, "o-", label=m.name, color=COLORS[j % len(COLORS)])
        ax.set_xticks(steps)
        ax.set_xlabel("step k (s ahead)")
        ax.set_title("scenario mean" if cell == "Mean" else "all samples")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("AOE(k) (°)")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def write_plots(
    ev: Evaluation, out: Path, qualitative_for: list[str] | None = None, progress: bool = True
) -> list[Path]:
    """All plots into `out`; returns their paths in report order.

    `qualitative_for`: the scenarios (or "All") that get a qualitative figure; None = every labelled one and All.
    """
    out = Path(out)
    paths = [maoe_bars(ev, out / "maoe_by_scenario.png"), aoe_steps(ev, out / "aoe_per_step.png")]
    unl = set(ev.scenarios.get("unlabelled") or [])
    wanted = [*[s for s in SCENARIOS if s not in unl], "All"] if qualitative_for is None else list(qualitative_for)
    unknown = sorted(set(wanted) - {*SCENARIOS, "All"})
    if unknown:
        raise ConfigError(f"qualitative plots: unknown scenario(s) {unknown}; known: {[*SCENARIOS, 'All']}")
    for scenario in tqdm(wanted, desc="plots", disable=not progress):
        p = qualitative(ev, scenario, out / f"qualitative_{scenario.lower()}.png")
        if p is not None:
            paths.append(p)
    return paths
