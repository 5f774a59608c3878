"""The demo's own logic, checked against hand-worked numbers and against the library it sits on."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from citywalker.cli import build_parser
from citywalker.config import ConfigError
from citywalker.dataset.format import ClipRecord, Dataset, DatasetInfo, DatasetWriter
from citywalker.dataset.samples import SampleConfig, SampleIndex
from citywalker.demo.features import chunks
from citywalker.demo.label import clip_quality, pooled_quality, thin_to_label_rate
from citywalker.demo.pipeline import STAGES
from citywalker.demo.plan import SCALES, Layout, load_or_save_plan, make_plan
from citywalker.demo.runner import Context, ShellGlob, Stage, argv, command_text, run_stages
from citywalker.geometry import make_pose
from citywalker.trajectory import Trajectory


def _poses(xyz: np.ndarray) -> np.ndarray:
    return make_pose(np.repeat(np.eye(3)[None], len(xyz), axis=0), xyz)


def test_every_scale_is_a_valid_plan_and_hours_only_change_the_video():
    for scale in SCALES:
        make_plan(scale).validate()
    a, b = make_plan("small"), make_plan("small", hours=0.5)
    assert b.video.hours == 0.5 and b.expert == a.expert and b.train == a.train


def test_an_output_folder_refuses_another_plan(tmp_path: Path):
    lay = Layout(tmp_path / "out")
    load_or_save_plan(lay, make_plan("tiny"))
    load_or_save_plan(lay, make_plan("tiny"))  # same plan: fine
    with pytest.raises(ConfigError, match="video.hours"):
        load_or_save_plan(lay, make_plan("tiny", hours=1.0))


def test_argv_and_command_text():
    cmd = argv("citywalker eval", "data", checkpoint=Path("a b.ckpt"), min_dist=1.0, no_plots=True, seed=None)
    assert cmd == ["citywalker", "eval", "data", "--checkpoint", "a b.ckpt", "--min-dist", "1", "--no-plots"]
    assert argv("x", from_="c", gps_noise=(0.0, 2.5)) == ["x", "--from", "c", "--gps-noise", "0", "2.5"]
    assert command_text(["label", ShellGlob("v/*.mp4"), "a b"]) == "label v/*.mp4 'a b'"


def test_every_printed_command_is_one_the_cli_accepts(tmp_path: Path):
    ctx = Context(make_plan("small"), Layout(tmp_path / "demo-output"))
    parser = build_parser()
    for stage in STAGES:
        for cmd in stage.commands(ctx):
            assert cmd[0] == "citywalker"
            args = [a for a in cmd[1:] if not isinstance(a, ShellGlob)] + (["v.mp4"] if cmd[1] == "label" else [])
            ns = parser.parse_args(args)  # exits (SystemExit) on an unknown flag
            assert callable(ns.func), f"{stage.name}: {command_text(cmd)}"


def test_stages_run_once_and_redo_on_request(tmp_path: Path, capsys):
    calls = []

    def work_resumable(ctx):  # like the real jobs: skips what is already on disk
        out = tmp_path / "a-out"
        if not out.exists():
            calls.append(1)
            out.mkdir()
        return {"line": "made"}

    stages = [Stage("a", "first", work_resumable, lambda ctx: [["citywalker", "x"]], lambda ctx: [tmp_path / "a-out"])]
    ctx = Context(make_plan("tiny"), Layout(tmp_path), progress=False)
    run_stages(ctx, stages)
    run_stages(ctx, stages)
    assert len(calls) == 1 and "complete" in capsys.readouterr().out
    run_stages(ctx, stages, redo=["a"])  # the redo removes the stage's outputs first, so the work is done again
    assert len(calls) == 2 and ctx.summary("a")["line"] == "made"
    with pytest.raises(ValueError, match="unknown stage"):
        run_stages(ctx, stages, only=["b"])


def test_chunks_share_out_by_size():
    out = chunks({"a": 10, "b": 7, "c": 4, "d": 3}, 2)
    assert sorted(map(sorted, out)) == [["a", "d"], ["b", "c"]]  # 13 / 11: largest first, to the lightest list
    assert chunks({"a": 1}, 4) == [["a"]]


def test_clip_quality_by_hand():
    """A 12-point circle (r = 5 m) traced with a vertical wobble e_i = d·cos 2θ_i: the wobble is orthogonal to
    the positions, so Sim(3) keeps R = I and shrinks by s = r² / (r² + d²/2); ATE² = (1 − s)² r² + s² d² / 2.
    A second segment is an exact similarity copy (ATE 0). Pooled RMSE weights rows; path lengths add."""
    n, r, d = 12, 5.0, 0.2
    th = 2 * math.pi * np.arange(n) / n
    circle = np.stack([r * np.cos(th) + 3.0, np.zeros(n), r * np.sin(th) - 1.0], axis=1)
    wobble = circle + np.stack([np.zeros(n), d * np.cos(2 * th), np.zeros(n)], axis=1)
    line = np.stack([np.arange(8.0), np.zeros(8), 0.3 * np.arange(8.0) ** 2], axis=1)
    gt = Trajectory(np.arange(n + 8, dtype=float), _poses(np.vstack([circle, line])))
    est1 = Trajectory(gt.t[:n], _poses(wobble))
    est2 = Trajectory(gt.t[n:], _poses(0.5 * line[:, [2, 1, 0]] * [1, 1, -1] + 7.0))  # rotated, scaled, moved
    q = clip_quality([est1, est2], gt, frames_expected=25)
    s = r**2 / (r**2 + d**2 / 2)
    ate1 = math.sqrt((1 - s) ** 2 * r**2 + s**2 * d**2 / 2)
    chord = 2 * r * math.sin(math.pi / n)
    length2 = float(np.linalg.norm(np.diff(line, axis=0), axis=1).sum())
    assert q["segments"] == 2 and q["scored_rows"] == 20
    assert q["tracked_pct"] == pytest.approx(80.0)
    assert q["path_length_m"] == pytest.approx((n - 1) * chord + length2)
    assert q["ate_rmse_m"] == pytest.approx(math.sqrt(ate1**2 * n / 20), rel=1e-6)
    other = {**q, "ate_percent": 1.0, "ate_rmse_m": 0.5}
    pooled = pooled_quality([q, other, {"status": "failed", "tracked_pct": 0.0}])
    assert pooled["clips"] == 3 and pooled["scored_clips"] == 2
    assert pooled["ate_rmse_m"] == pytest.approx((q["ate_rmse_m"] + 0.5) / 2)
    assert pooled["ate_percent"] == pytest.approx((q["ate_percent"] + 1.0) / 2)
    assert pooled["ate_percent_median"] == pytest.approx((q["ate_percent"] + 1.0) / 2)
    assert pooled["tracked_pct"] == pytest.approx(160.0 / 3)


def test_thinning_keeps_the_rows_and_samples_of_the_label_grid(tmp_path: Path):
    """5 Hz poses, two segments and a hole: the 1 Hz copy holds exactly the grid rows, and the samples drawn
    from it equal those drawn from the original."""
    t_a = np.round(np.arange(0.0, 30.0 + 1e-9, 0.2), 6)
    t_a = t_a[(t_a < 14.7) | (t_a > 15.3)]  # no row within 0.25 s of the grid time 15 s
    t_b = np.round(np.arange(32.1, 70.1 + 1e-9, 0.2), 6)
    t = np.concatenate([t_a, t_b])
    xyz = np.stack([np.sin(t / 7.0) * 4.0, np.zeros_like(t), 1.2 * t], axis=1)
    src = tmp_path / "src"
    w = DatasetWriter(src, DatasetInfo(kind="web", pose_rate_hz=5.0))
    segs = [{"start": 0, "stop": len(t_a), "end_reason": "few_inliers"}, {"start": len(t_a), "stop": len(t)}]
    rec = ClipRecord("c_000", "v.mp4", 0.0, 71.0, 320, 180, 5.0, None, "web")
    w.write_clip(rec, Trajectory(t, _poses(xyz)), {"segments": segs})
    kept = thin_to_label_rate(src, tmp_path / "dst", 1.0)
    out = Dataset(tmp_path / "dst")
    want = [float(s) for s in range(0, 31) if s != 15] + [32.1 + k for k in range(39)]
    assert kept == len(want)
    np.testing.assert_allclose(out.poses("c_000").t, want, atol=1e-9)
    assert [(s.start, s.stop, s.end_reason) for s in out.segments("c_000")] == [(0, 30, "few_inliers"), (30, 69, "end")]
    assert out.info.pose_rate_hz == 1.0
    cfg = SampleConfig(stride=1)
    a, b = SampleIndex.build(Dataset(src), None, cfg), SampleIndex.build(out, None, cfg)
    assert len(a) == len(b) > 0
    for i in range(len(a)):
        sa, sb = a.draw(i, np.random.default_rng(i)), b.draw(i, np.random.default_rng(i))
        np.testing.assert_allclose(sa.coords, sb.coords, atol=1e-9)
        np.testing.assert_allclose(sa.waypoints, sb.waypoints, atol=1e-9)
        np.testing.assert_allclose(sa.obs_times, sb.obs_times, atol=1e-9)
    assert thin_to_label_rate(src, tmp_path / "dst", 1.0) == kept  # resumable: nothing redone


def _same_as_cli(job, ns, rename: dict[str, str] | None = None) -> None:
    """Every field of `job` that is required or differs from its default is set to that value by the command."""
    import dataclasses

    for f in dataclasses.fields(job):
        mine = getattr(job, f.name)
        if f.default_factory is not dataclasses.MISSING:
            base = f.default_factory()
        else:
            base = f.default
        if mine == base:
            continue
        got = getattr(ns, (rename or {}).get(f.name, f.name))
        got = tuple(got) if isinstance(got, list) else got
        got = str(got) if isinstance(mine, str) else got
        assert got == mine, f"{type(job).__name__}.{f.name}: the printed command gives {got!r}, the demo runs {mine!r}"


def test_printed_commands_redo_exactly_what_the_demo_runs(tmp_path: Path):
    from citywalker.demo import closed_loop, record
    from citywalker.deploy.closed_loop import ClosedLoopConfig

    ctx = Context(make_plan("small"), Layout(tmp_path / "demo-output"))
    parser = build_parser()
    walks = parser.parse_args(record.record_commands(ctx)[0][1:])
    _same_as_cli(record.walk_job(ctx), walks)
    assert record.expert_recordings(ctx) == ("tune", "test", "stop")
    for i, which in enumerate(record.expert_recordings(ctx), 1):
        expert = parser.parse_args(record.record_commands(ctx)[i][1:])
        _same_as_cli(
            record.expert_job(ctx, which),
            expert,
            {
                "camera_height_m": "camera_height",
                "push_every_s": "push_every",
                "clearance_m": "clearance",
            },
        )
    from citywalker.cli.closed_loop import config_from_args

    cl = parser.parse_args(closed_loop.closed_loop_commands(ctx)[0][1:])
    cfg = closed_loop.closed_loop_config(ctx)
    assert isinstance(cfg, ClosedLoopConfig) and config_from_args(cl) == cfg


def test_the_stop_head_fine_tunes_on_crossing_runs_that_meet_their_lights_anywhere_in_the_cycle(tmp_path: Path):
    """With the stop head on, a third recording (crossings and detours, `--crossing-arrival any`, train split) is
    recorded, encoded and read by fine-tuning beside the other runs; without it, none of that."""
    import dataclasses

    from citywalker.demo import features, record
    from citywalker.demo.train import finetune_file

    lay = Layout(tmp_path / "demo-output")
    ctx = Context(make_plan("small"), lay)
    job = record.expert_job(ctx, "stop")
    e = ctx.plan.expert
    assert (job.out, job.scenarios, job.crossing_arrival, job.splits, job.seed) == (
        lay.expert_stop,
        e.stop_scenarios,
        "any",
        f"train={e.stop_clips}",
        e.stop_seed,
    )
    assert "crossing" in e.stop_scenarios and "detour" in e.stop_scenarios
    assert {record.expert_job(ctx, w).crossing_arrival for w in ("tune", "test")} == {"red"}
    assert len({record.expert_job(ctx, w).seed for w in record.EXPERT_RECORDINGS}) == 3  # three sets of cities
    fine = finetune_file(ctx)
    assert fine["data"]["datasets"] == [str(lay.expert), str(lay.expert_stop)] and fine["model"]["stop_head"]
    assert fine["data"]["samples"]["stop_labels"] and fine["loss"]["stop"] > 0
    assert lay.expert_stop in features.roots(ctx)

    plan = make_plan("small")
    plan.train = dataclasses.replace(plan.train, stop_head=False)
    off = Context(plan, lay)
    assert record.expert_recordings(off) == ("tune", "test") and lay.expert_stop not in features.roots(off)
    assert finetune_file(off)["data"]["datasets"] == [str(lay.expert)] and "model" not in finetune_file(off)
    assert not any("crossing-arrival" in " ".join(c) for c in record.record_commands(off))


def test_only_fine_tuning_gets_route_targets_target_noise_and_its_own_rotation(tmp_path: Path):
    """The web videos have no routes and no GPS error to learn round: pre-training keeps the plain draws."""
    from citywalker.demo.train import finetune_file, pretrain_config

    ctx = Context(make_plan("small"), Layout(tmp_path / "demo-output"))
    t = ctx.plan.train
    pre = pretrain_config(ctx).data.samples
    fine = finetune_file(ctx)["data"]["samples"]
    assert (pre.heading_aug_deg, pre.heading_aug_max_steps, pre.target_noise_std, pre.route_target_prob) == (
        t.heading_aug_deg,
        None,
        0.0,
        0.0,
    )
    assert (fine["heading_aug_deg"], fine["heading_aug_max_steps"], fine["target_noise_std"]) == (
        t.finetune_heading_aug_deg,
        t.finetune_heading_aug_max_steps,
        t.finetune_target_noise_std,
    )
    assert fine["route_target_prob"] == t.route_target_prob
    assert t.finetune_target_noise_std > 0 and t.finetune_heading_aug_deg != t.heading_aug_deg


def _walk_north(n: int = 80):
    """A track walking north one step per second from the origin, heading north (label steps = metres)."""
    from citywalker.dataset.samples import Track

    xy = np.stack([np.zeros(n), np.arange(n, dtype=float)], axis=1)
    return Track("c", 0, np.arange(n), np.arange(n, dtype=float), xy, np.zeros(n), xy, np.zeros(n), 1.0)


def test_heading_augmentation_rotates_target_and_future_together_and_only_in_training():
    """A straight walk north at 1 step/s: unaugmented, the waypoints are (0, 1..5) and the target (0, k). With the
    augmentation the target and the waypoints turn by one angle δ (|δ| ≤ heading_aug_deg) about the current
    position, lengths kept, while the history stays; evaluation draws and heading_aug_prob = 0 are unchanged."""
    from citywalker.dataset.samples import draw_sample

    tr = _walk_north()
    cfg = SampleConfig(noise_std=0.0, heading_aug_prob=1.0, heading_aug_deg=30.0)
    plain = draw_sample(tr, 10, np.random.default_rng(3), cfg)  # augment defaults to False
    np.testing.assert_allclose(plain.waypoints, [[0, 1], [0, 2], [0, 3], [0, 4], [0, 5]], atol=1e-6)
    angles = []
    for seed in range(40):
        s = draw_sample(tr, 10, np.random.default_rng(seed), cfg, augment=True)
        ref = draw_sample(tr, 10, np.random.default_rng(seed), cfg)  # same first draws: same target offset
        d = math.atan2(s.waypoints[0, 0], s.waypoints[0, 1])
        c, si = math.cos(d), math.sin(d)
        rot = np.array([[c, si], [-si, c]])
        np.testing.assert_allclose(s.waypoints, ref.waypoints @ rot.T, atol=1e-5)
        np.testing.assert_allclose(s.coords[5], ref.coords[5] @ rot.T, atol=1e-5)
        np.testing.assert_allclose(s.coords[:5], ref.coords[:5], atol=1e-6)
        angles.append(math.degrees(d))
    assert max(abs(a) for a in angles) <= 30.0 and min(angles) < -10 < 10 < max(angles)
    off = SampleConfig(noise_std=0.0, heading_aug_prob=0.0)
    a = draw_sample(tr, 10, np.random.default_rng(5), off, augment=True)
    b = draw_sample(tr, 10, np.random.default_rng(5), off)
    np.testing.assert_array_equal(a.coords, b.coords)


def test_heading_augmentation_spares_targets_beyond_its_reach():
    """With `heading_aug_max_steps` = 20 on a straight walk north, every draw whose target lies more than 20 steps
    ahead keeps the target (0, k) and the waypoints (0, 1..5); every nearer one is turned off the +y axis."""
    from citywalker.dataset.samples import draw_sample

    tr = _walk_north()
    cfg = SampleConfig(noise_std=0.0, heading_aug_prob=1.0, heading_aug_deg=30.0, heading_aug_max_steps=20)
    near = far = 0
    for seed in range(60):
        s = draw_sample(tr, 10, np.random.default_rng(seed), cfg, augment=True)
        if s.target_offset > 20:
            far += 1
            np.testing.assert_allclose(s.coords[5], [0, s.target_offset], atol=1e-6)
            np.testing.assert_allclose(s.waypoints[:, 1], np.arange(1, 6), atol=1e-6)
            np.testing.assert_allclose(s.waypoints[:, 0], 0, atol=1e-6)
        else:
            near += 1
            assert abs(s.coords[5, 0]) > 1e-3 and abs(s.waypoints[4, 0]) > 1e-3
            assert np.linalg.norm(s.coords[5]) == pytest.approx(s.target_offset, abs=1e-4)
    assert near > 5 and far > 5
    with pytest.raises(ValueError, match="heading_aug_max_steps"):
        SampleConfig(heading_aug_max_steps=0)


def test_closed_loop_findings_per_gps_level_and_pooled():
    """Rates pooled over GPS levels by episode count: a tie at one level and a win at the other is a win."""
    from citywalker.demo.report import _closed_loop_finding

    def row(planner, g, group, n, ok):
        return {"planner": planner, "gps_noise": g, "group": group, "episodes": n, "success_rate": ok / n}

    summary = [
        *(row("policy", 0.0, s, 3, 3) for s in ("crossing", "crowd")),
        *(row("straight", 0.0, s, 3, 3) for s in ("crossing", "crowd")),
        row("policy", 0.0, "detour", 3, 2),
        row("straight", 0.0, "detour", 3, 0),
        *(row("policy", 2.5, s, 3, 1) for s in ("crossing", "crowd", "detour")),
        *(row("straight", 2.5, s, 3, 0) for s in ("crossing", "crowd")),
        row("straight", 2.5, "detour", 3, 1),
    ]
    assert "does NOT beat" in _closed_loop_finding(summary, "GPS σ = 0 m", [0.0])  # ties on crossings and crowds
    assert "does NOT beat" in _closed_loop_finding(summary, "GPS σ = 2.5 m", [2.5])  # ties on detours
    pooled = _closed_loop_finding(summary, "all GPS levels together", [0.0, 2.5])
    assert "crossing 67 % vs 50 %; detour 50 % vs 17 %; crowd 67 % vs 50 %" in pooled
    assert "the policy beats straight-to-target on all of" in pooled
    assert _closed_loop_finding(summary, "none", [5.0]) is None


def test_offline_finding_names_the_columns_either_way():
    """One bad column (here Detour) can drag the scenario mean; the finding says which columns went which way."""
    from citywalker.demo.report import _column_split

    ft = {"Turn": {"maoe": 40.0}, "Detour": {"maoe": 50.0}, "Crowd": {"maoe": 8.0}, "All": {"maoe": 7.0}}
    zs = {"Turn": {"maoe": 45.0}, "Detour": {"maoe": 13.0}, "Crowd": {"maoe": 10.0}, "All": {"maoe": 8.0}}
    assert _column_split(ft, zs) == " (better in Turn, Crowd, All; not in Detour)"
    assert _column_split({}, zs) == ""


def _advance_ten(item: int) -> int:
    from citywalker.progress import advance

    for _ in range(10):
        advance(1)
    return item * 2


@pytest.mark.parametrize("workers", [1, 2])
def test_a_bar_over_long_items_counts_the_work_they_report(workers, capsys):
    """map_items' bar with `work` moves as the items report through citywalker.progress.advance, from worker
    processes too (the record stage's bar counts frames, not its three jobs)."""
    from citywalker.demo.parallel import map_items

    assert map_items(_advance_ten, [1, 2, 3], workers, "work", "frame", progress=True, work=[10, 10, 10]) == [2, 4, 6]
    assert "30/30" in capsys.readouterr().err
