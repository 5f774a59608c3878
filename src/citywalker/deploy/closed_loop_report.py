"""The closed loop's report: per planner, GPS level and route group (each scenario and `all`), over every city.

Each rate stands beside its 95 % interval (`citywalker.stats`), since a group rests on few episodes:
- success: episodes that reached the goal (Wilson);
- red lights: of the episodes that met a red phase at a crossing of their route (`red_light_encounters` > 0),
  those that stepped on at red at one of them (Wilson) — a route that reached its light on green proves
  nothing; `red_light_crossings` per episode (every entry on red) is kept beside it;
- pedestrians: episodes that ended touching a pedestrian (Wilson) and contacts per km walked (exact Poisson);
- the red-light stop layer (`+stop` planners): seconds it held the robot, and how many of them were false
  stops (no red crossing of the route within `FALSE_STOP_M` by the simulator's truth); the same for a policy's
  learned stop head (the seconds it stood the robot, and of them false);
- the share of the position error walked: over every step, the robot's true offset across the route regressed
  on its estimate's error across the route (through the origin, sign flipped): 1 = it walks all of the error
  (it keeps its belief on the route line), 0 = the images keep it where it should be whatever it believes;
- time to goal and path / route length over successes.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from citywalker.atomic import atomic_path
from citywalker.geometry import polyline_nearest
from citywalker.sim.planner import ROUTE_KINDS
from citywalker.stats import rate_interval, share_interval


def sideways(result) -> tuple[np.ndarray, np.ndarray]:
    """(offset, error): per step of an episode, the robot's true offset across its route (metres, + = left of
    the direction of travel) and the error of its estimate across the route there (estimate − truth)."""
    route = np.asarray(result.route, dtype=np.float64).reshape(-1, 2)
    truth = np.asarray(result.trajectory, dtype=np.float64).reshape(-1, 3)[:, 1:3]
    est = np.asarray(result.estimate, dtype=np.float64).reshape(-1, 2)
    offset, error = [], []
    for p, q in zip(truth[: len(est)], est, strict=True):
        if len(route) < 2 or not np.all(np.isfinite(q)):
            continue
        foot, _, _, tangent = polyline_nearest(route, p)
        normal = np.array([-tangent[1], tangent[0]])
        offset.append(float(normal @ (p - foot)))
        error.append(float(normal @ (q - p)))
    return np.asarray(offset), np.asarray(error)


def error_walked(results: list, min_error_m: float = 0.1) -> float | None:
    """The share of the estimate's sideways error the robots walked (see the module docstring); None when the
    errors are too small to tell (RMS below `min_error_m`, e.g. a perfect GPS)."""
    pairs = [sideways(r) for r in results]
    off = np.concatenate([p[0] for p in pairs]) if pairs else np.zeros(0)
    err = np.concatenate([p[1] for p in pairs]) if pairs else np.zeros(0)
    if len(err) == 0 or float(np.sqrt(np.mean(err**2))) < min_error_m:
        return None
    return float(-(off @ err) / (err @ err))


def _share(k: int, n: int) -> dict[str, Any]:
    return {"k": k, "n": n, "rate": k / n if n else None, "ci": share_interval(k, n)}


def summarise(results: list) -> list[dict[str, Any]]:
    """One row per (planner, GPS noise, group) of `EpisodeResult`s; groups: each scenario and `all`."""
    rows = []
    order = list(dict.fromkeys(r.planner for r in results))
    keys = sorted({(r.planner, r.gps_noise) for r in results}, key=lambda k: (order.index(k[0]), k[1]))
    for planner, noise in keys:
        mine = [r for r in results if r.planner == planner and r.gps_noise == noise]
        groups = [s for s in ROUTE_KINDS if any(r.scenario == s for r in mine)] + ["all"]
        for g in groups:
            rs = [r for r in mine if g in ("all", r.scenario)]
            ok = [r for r in rs if r.outcome == "success"]
            met = [r for r in rs if r.red_light_encounters > 0]
            contacts = sum(r.collided_with == "pedestrian" for r in rs)
            km = sum(r.path_length for r in rs) / 1000.0
            stop_s = sum(r.guard_stop_s for r in rs)
            rows.append(
                {
                    "planner": planner,
                    "gps_noise": noise,
                    "group": g,
                    "episodes": len(rs),
                    "cities": sorted({r.city for r in rs}),
                    "success_rate": len(ok) / len(rs),
                    "success": _share(len(ok), len(rs)),
                    "collision_rate": sum(r.collisions > 0 for r in rs) / len(rs),
                    "red_light_crossings": float(np.mean([r.red_light_crossings for r in rs])),
                    "red_light": _share(sum(r.red_light_violations > 0 for r in met), len(met)),
                    "red_wait_s": float(np.mean([r.red_wait_s for r in met])) if met else None,
                    "pedestrian_contact": _share(contacts, len(rs)),
                    "km": km,
                    "contacts_per_km": contacts / km if km > 0 else None,
                    "contacts_per_km_ci": rate_interval(contacts, km),
                    "guard_stop_s": stop_s,
                    "guard_false_stop_s": sum(r.guard_false_stop_s for r in rs),
                    "stop_head_s": sum(r.stop_head_s for r in rs),
                    "stop_head_false_s": sum(r.stop_head_false_s for r in rs),
                    "error_walked": error_walked(rs),
                    "time_to_goal": float(np.mean([r.time for r in ok])) if ok else None,
                    "path_length_ratio": float(np.mean([r.path_length / r.route_length for r in ok])) if ok else None,
                    "steps_per_s": sum(r.steps for r in rs) / max(1e-9, sum(r.wall_s for r in rs)),
                    "outcomes": {o: sum(r.outcome == o for r in rs) for o in sorted({r.outcome for r in rs})},
                    "collided_with": {
                        w: sum(r.collided_with == w for r in rs) for w in sorted({r.collided_with for r in rs} - {None})
                    },
                }
            )
    return rows


def _pct(share: dict[str, Any]) -> str:
    """`67 % (44–84)`: a share and its interval, or — when it has no episodes."""
    if not share["n"]:
        return "—"
    lo, hi = share["ci"]
    return f"{100 * share['rate']:.0f} % ({100 * lo:.0f}–{100 * hi:.0f})"


def headline_table(rows: list[dict[str, Any]]) -> str:
    """Per planner and GPS level, all routes: success, red lights (of the episodes that met red), pedestrians."""
    cols = ["planner", "GPS σ (m)", "episodes", "success (95 % CI)", "met red", "crossed on red (of met red)"]
    cols += ["pedestrian contact", "contacts / km (95 % CI)", "error walked", "stop layer held (false) s"]
    cols += ["stop head stood (false) s"]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        if r["group"] != "all":
            continue
        per_km = "—"
        if r["contacts_per_km"] is not None:
            lo, hi = r["contacts_per_km_ci"]
            per_km = f"{r['contacts_per_km']:.2f} ({lo:.2f}–{hi:.2f})"
        held = f"{r['guard_stop_s']:.0f} ({r['guard_false_stop_s']:.0f})" if r["guard_stop_s"] else "—"
        stood = f"{r['stop_head_s']:.0f} ({r['stop_head_false_s']:.0f})" if r["stop_head_s"] else "—"
        red = r["red_light"]
        walked = "—" if r["error_walked"] is None else f"{100 * r['error_walked']:.0f} %"
        lines.append(
            f"| {r['planner']} | {r['gps_noise']:g} | {r['episodes']} | {_pct(r['success'])} | {red['n']} "
            f"| {_pct(red)} | {_pct(r['pedestrian_contact'])} | {per_km} | {walked} | {held} | {stood} |"
        )
    return "\n".join(lines) + "\n"


def markdown_table(rows: list[dict[str, Any]]) -> str:
    """Every group: success, collisions, red lights, time and path ratio."""
    cols = ["planner", "GPS σ (m)", "group", "episodes", "success", "collisions", "red lights / ep"]
    cols += ["crossed on red / met red", "time to goal (s)", "path / route"]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        t = "—" if r["time_to_goal"] is None else f"{r['time_to_goal']:.1f}"
        p = "—" if r["path_length_ratio"] is None else f"{r['path_length_ratio']:.2f}"
        red = r["red_light"]
        lines.append(
            f"| {r['planner']} | {r['gps_noise']:g} | {r['group']} | {r['episodes']} "
            f"| {100 * r['success_rate']:.0f} % | {100 * r['collision_rate']:.0f} % | {r['red_light_crossings']:.2f} "
            f"| {red['k']} / {red['n']} | {t} | {p} |"
        )
    return "\n".join(lines) + "\n"


def plot_episodes(world, results: list, path: Path) -> None:
    """Top-down view: sidewalks and buildings, the route, the true path (solid) and the robot's belief (dotted)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    n = len(results)
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 4.6), squeeze=False)
    colours = {"success": "tab:green", "collision": "tab:red", "off_walkable": "tab:orange"}
    for ax, r in zip(axes[0], results, strict=True):
        for b in world.blocks:
            c, lot = b.rect, b.lot
            ax.add_patch(Rectangle((c.x0, c.y0), c.x1 - c.x0, c.y1 - c.y0, color="0.85", lw=0))
            ax.add_patch(Rectangle((lot.x0, lot.y0), lot.x1 - lot.x0, lot.y1 - lot.y0, color="0.55", lw=0))
        route, traj = np.asarray(r.route), np.asarray(r.trajectory)
        est = np.asarray(r.estimate) if r.estimate else np.zeros((0, 2))
        ax.plot(route[:, 0], route[:, 1], "o--", color="tab:blue", ms=3, lw=1, label="route")
        ax.plot(traj[:, 1], traj[:, 2], "-", color=colours.get(r.outcome, "k"), lw=2, label=f"robot ({r.outcome})")
        if len(est):
            ax.plot(est[:, 0], est[:, 1], ":", color="k", lw=1, label="estimate")
        pts = np.vstack([route, traj[:, 1:3]])
        lo, hi = pts.min(0) - 12, pts.max(0) + 12
        side = max(hi - lo)
        mid = (lo + hi) / 2
        ax.set_xlim(mid[0] - side / 2, mid[0] + side / 2)
        ax.set_ylim(mid[1] - side / 2, mid[1] + side / 2)
        ax.set_aspect("equal")
        ax.set_title(f"{r.planner} · {r.scenario} · city {r.city} · seed {r.seed}", fontsize=9)
        ax.set_xlabel("east (m)")
        ax.legend(fontsize=7, loc="best")
    axes[0][0].set_ylabel("north (m)")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90)
    plt.close(fig)
