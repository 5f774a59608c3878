"""The label job: clip planning, pose times, segments, bad inputs, resume after a kill, and the command."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from citywalker.camera import Intrinsics
from citywalker.config import to_dict
from citywalker.dataset.format import Dataset
from citywalker.labeling import LabelConfig, clip_spans, plan_clips, run_label_job
from citywalker.labeling.worker import unknowns
from citywalker.odometry import evaluate
from citywalker.trajectory import Trajectory, read_kitti, write_tum
from media import kitti_frames, write_audio_only, write_frames, write_video

SRC = Path(__file__).resolve().parents[2] / "src"
SMALL = (612, 184)  # KITTI frames at half size: fast, still trackable


def cli(*args: str, **kw) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(SRC))
    return subprocess.run([sys.executable, "-m", "citywalker", *args], capture_output=True, text=True, env=env, **kw)


@pytest.fixture(scope="module")
def kitti_video(kitti07, tmp_path_factory) -> tuple[Path, np.ndarray]:
    """The 80 KITTI frames at half size as H.264 at their own (variable, ~9.6 Hz) times, first pts at 2 s."""
    times = np.loadtxt(kitti07 / "times.txt")
    path = tmp_path_factory.mktemp("kv") / "drive.mp4"
    write_frames(path, kitti_frames(kitti07, range(80), SMALL), 2.0 + times)
    k = Intrinsics(707.0912, 707.0912, 601.8873, 183.1104).scaled((1226, 370), SMALL)
    (path.parent / "drive.intrinsics.json").write_text(json.dumps(to_dict(k)))
    return path, times


def test_clip_spans_fixed_length_and_short_tail():
    assert clip_spans(0, 10, 4, 1) == [(0, 4), (4, 8), (8, 10)]
    assert clip_spans(0, 10, 4, 5) == [(0, 4), (4, 10)]  # a 2 s tail joins the clip before it
    assert clip_spans(3, 5, 120, 5) == [(3, 5)]


def test_plan_clips_ids_and_times(tmp_path):
    a = write_video(tmp_path / "a.mp4", np.arange(300) / 30)  # 10 s
    (tmp_path / "x").mkdir()
    b = write_video(tmp_path / "x" / "a.mp4", np.arange(30) / 30)  # same stem, other folder
    tasks = plan_clips([a, b], clip_s=4.0, min_clip_s=1.0)
    ids = [t.id for t in tasks]
    assert len(ids) == len(set(ids)) == 4
    first = [t for t in tasks if t.source == a]
    assert [(t.t_start, t.t_end) for t in first] == [(0, 4), (4, 8), (8, pytest.approx(10, abs=1e-3))]
    assert first[0].id.endswith("_000") and first[2].id.endswith("_002")


def test_kitti_with_opencv_matches_ground_truth(kitti07, tmp_path):
    """The acceptance numbers: all 80 frames (10 Hz), one segment, against KITTI ground truth."""
    summary = run_label_job([kitti07], tmp_path / "ds", LabelConfig(pose_rate_hz=10.0, workers=1), progress=False)
    assert summary.ok == 1 and not summary.any_failed
    ds = Dataset(tmp_path / "ds")
    (rec,) = ds.records()
    segs = ds.segment_trajectories(rec.id)
    assert len(segs) == 1 and len(segs[0]) == 80
    gt = read_kitti(kitti07 / "poses.txt", kitti07 / "times.txt")
    e = evaluate(segs[0], gt)
    print(json.dumps(e.to_dict()))
    assert e.pairs == 80 and e.path_length == pytest.approx(37.95, abs=0.05)
    assert e.rpe_rot_mean_deg <= 0.1
    assert e.ate_percent <= 0.25 and e.ate_rmse <= 0.1  # the goal; measured 0.095 % (0.036 m), see docs/labeling.md
    meta = ds.meta(rec.id)
    assert meta["intrinsics_origin"].startswith("calib.txt") and meta["quality"]["tracked_points_mean"] > 100
    cam = meta["camera"]  # calib.txt states the focal length, not the lens distortion: that is estimated
    assert cam["calibrate"] == "auto" and cam["estimated"] == ["k1", "k2", "k3"] and cam["fx"] == 707.0912
    assert cam["params"]["f"]["origin"] == "given" and cam["params"]["k1"]["origin"] == "estimated"


def test_what_is_calibrated_follows_the_mode_and_what_the_source_states():
    assert unknowns("auto", set()) == ("f", "k1", "k2", "k3")
    assert unknowns("auto", {"focal"}) == ("k1", "k2", "k3")
    assert unknowns("auto", {"focal", "distortion"}) == ()
    assert unknowns("always", {"focal", "distortion"}) == ("f", "k1", "k2", "k3")
    assert unknowns("never", set()) == ()


def test_pose_rows_carry_the_time_of_their_frame(kitti_video, kitti07, tmp_path):
    """Video at KITTI's own irregular times, starting at pts 2 s, labelled at 5 Hz: each row's t is the pts
    (from the stream start) of the frame shown at k / 5 s, and the poses follow the ground truth."""
    path, times = kitti_video
    cfg = LabelConfig(pose_rate_hz=5.0, workers=1)
    assert run_label_job([path], tmp_path / "ds", cfg, progress=False).ok == 1
    ds = Dataset(tmp_path / "ds")
    (rec,) = ds.records()
    traj = ds.poses(rec.id)
    grid = np.arange(0, times[-1] + 0.1, 0.2)
    shown = times[np.searchsorted(times, grid + 1e-6, side="right") - 1]
    expected = np.unique(shown)
    assert len(traj) >= len(expected) - 4  # at most a few frames before initialisation
    assert np.allclose(traj.t, expected[-len(traj) :], atol=1e-3)
    assert ds.meta(rec.id)["intrinsics_origin"] == "drive.intrinsics.json"
    gt = read_kitti(kitti07 / "poses.txt", kitti07 / "times.txt")
    for seg in ds.segment_trajectories(rec.id):
        if len(seg) > 10:
            assert evaluate(seg, gt).rpe_rot_mean_deg < 1.0


def test_black_frames_and_cuts_end_segments(kitti07, tmp_path):
    """Frames 40–64 of KITTI with three black frames, then a cut to other (flipped) frames."""
    frames = kitti_frames(kitti07, range(40, 65), SMALL)
    for i in range(12, 15):
        frames[i] = np.zeros_like(frames[i])
    frames += [np.ascontiguousarray(f[::-1, ::-1]) for f in kitti_frames(kitti07, range(79, 64, -1), SMALL)]
    path = write_frames(tmp_path / "cuts.mp4", frames, np.arange(len(frames)) / 10)
    summary = run_label_job([path], tmp_path / "ds", LabelConfig(pose_rate_hz=10.0, workers=1), progress=False)
    assert summary.ok == 1
    ds = Dataset(tmp_path / "ds")
    (rec,) = ds.records()
    segs = ds.segments(rec.id)
    assert [s.end_reason for s in segs] == ["black_frame", "cut", "end"]
    traj = ds.poses(rec.id)
    assert np.isfinite(traj.poses).all()
    assert not np.isin(np.round(traj.t, 3), np.round(np.arange(12, 15) / 10, 3)).any()  # nothing posed on black
    assert traj.t[segs[1].stop - 1] < 2.5 <= traj.t[segs[2].start]  # the cut at 2.5 s separates segments
    assert [s.start for s in segs[1:]] == [s.stop for s in segs[:-1]]


def test_bad_inputs_fail_alone_with_reasons(kitti_video, tmp_path):
    good, _ = kitti_video
    empty = tmp_path / "empty.mp4"
    empty.write_bytes(b"")
    garbage = tmp_path / "garbage.mp4"
    garbage.write_bytes(os.urandom(5000))
    full = write_video(tmp_path / "full.mp4", np.arange(90) / 30, options={"movflags": "faststart"}).read_bytes()
    truncated = tmp_path / "truncated.mp4"
    truncated.write_bytes(full[: len(full) // 3])
    audio = write_audio_only(tmp_path / "audio.m4a")
    one = write_video(tmp_path / "one.mp4", [0.0])
    still = tmp_path / "still.jpg"
    cv2.imwrite(str(still), np.full((40, 60, 3), 128, np.uint8))
    inputs = [good, empty, garbage, truncated, audio, one, still]
    out = tmp_path / "ds"
    res = cli("label", *map(str, inputs), "--out", str(out), "--workers", "2", "--no-progress")
    assert res.returncode == 1, res.stderr
    recs = {r.id: r for r in Dataset(out).records(status=None)}
    assert recs["drive_000"].status == "ok"
    want = {
        "empty_000": "empty file",
        "garbage_000": "unreadable",
        "truncated_000": "truncated",
        "audio_000": "audio only",
        "one_000": "1 frame",
        "still_000": "still image",
    }
    for cid, words in want.items():
        r = recs[cid]
        assert r.status == "failed" and words in r.error and "\n" not in r.error, (cid, r.error)
        assert not Dataset(out).path("poses", cid).exists()
    assert "labelled 1 clips ok, 6 failed" in res.stdout


def test_import_backend_cuts_existing_poses_to_clips(kitti_video, kitti07, tmp_path):
    path, times = kitti_video
    gt = read_kitti(kitti07 / "poses.txt", kitti07 / "times.txt")
    poses = tmp_path / "poses"
    poses.mkdir()
    write_tum(poses / "drive.tum", Trajectory(gt.t, gt.poses))
    cfg = LabelConfig(vo="import", vo_params={"path": str(poses)}, clip_seconds=4.0, min_clip_seconds=1.0, workers=1)
    s = run_label_job([path], tmp_path / "ds", cfg, progress=False)
    assert s.ok == 2  # 8.24 s: [0, 4) and [4, 8.24) (the 0.24 s tail joins the second)
    ds = Dataset(tmp_path / "ds")
    total = sum(len(ds.poses(r.id)) for r in ds.records())
    assert total == 80
    first = ds.poses("drive_000")
    assert first.t[-1] < 4.0 and np.allclose(first.poses, gt.poses[: len(first)])


def test_optional_backends_name_their_install_step(tmp_path):
    import importlib.util

    from citywalker.odometry import BackendUnavailable, backend_names, build_backend

    assert {"opencv", "pycolmap", "dpvo", "import"} <= set(backend_names())
    if importlib.util.find_spec("dpvo") is None:
        with pytest.raises(BackendUnavailable, match="DPVO is not installed"):
            build_backend("dpvo")
    if importlib.util.find_spec("pycolmap") is None:
        with pytest.raises(BackendUnavailable, match=r"citywalker\[colmap\]"):
            build_backend("pycolmap")
    res = cli("label", str(tmp_path), "--out", str(tmp_path / "ds"), "--vo", "nope")
    assert res.returncode == 2 and "unknown VO backend" in res.stderr


def test_ray_engine_gives_the_same_outputs(kitti_video, tmp_path, require):
    require.module("ray")
    path, _ = kitti_video
    cfg = dict(pose_rate_hz=5.0, clip_seconds=4.0, min_clip_seconds=1.0, workers=2)
    run_label_job([path], tmp_path / "a", LabelConfig(**cfg), progress=False)
    run_label_job([path], tmp_path / "b", LabelConfig(**cfg, engine="ray"), progress=False)
    for r in Dataset(tmp_path / "a").records():
        assert (tmp_path / "a" / "poses" / f"{r.id}.tum").read_text() == (
            tmp_path / "b" / "poses" / f"{r.id}.tum"
        ).read_text()


def _copies(video: Path, n: int, folder: Path) -> list[Path]:
    """`n` links to one video (with its intrinsics sidecar) under other names: a job long enough that a signal
    sent after its first clips always finds it running."""
    folder.mkdir()
    out = []
    for i in range(n):
        link = folder / f"drive{i}.mp4"
        link.symlink_to(video)
        (folder / f"drive{i}.intrinsics.json").symlink_to(video.with_suffix(".intrinsics.json"))
        out.append(link)
    return out


@pytest.mark.slow
def test_resume_after_kill_leaves_no_half_clip(kitti_video, tmp_path):
    """Kill a real `citywalker label` mid-job (SIGKILL), check every recorded clip is whole, re-run, and get the
    same outputs as an uninterrupted run."""
    path, _ = kitti_video
    args = ["--pose-rate", "10", "--clip-seconds", "1", "--workers", "1", "--no-progress"]
    out = tmp_path / "killed"
    videos = [str(v) for v in _copies(path, 6, tmp_path / "videos")]
    proc = subprocess.Popen(
        [sys.executable, "-m", "citywalker", "label", *videos, "--out", str(out), *args],
        env=dict(os.environ, PYTHONPATH=str(SRC)),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    clips = out / "clips.jsonl"
    deadline = time.time() + 60
    while time.time() < deadline and proc.poll() is None:
        if clips.exists() and len(clips.read_text().splitlines()) >= 2:
            break
        time.sleep(0.02)
    assert proc.poll() is None, "the job ended before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = Dataset(out).records(status=None)
    assert 2 <= len(done) < 6 * 8
    for r in done:
        if r.status == "ok":
            ds = Dataset(out)
            assert len(ds.poses(r.id)) == r.counts["poses"] and "segments" in ds.meta(r.id)
    assert not list(out.rglob("*.tmp*")) or all(p.name.startswith(".") for p in out.rglob("*.tmp*"))
    res = cli("label", *videos, "--out", str(out), *args)
    assert f"{len(done)} already done" in res.stdout, res.stderr
    ref = tmp_path / "ref"
    assert cli("label", *videos, "--out", str(ref), *args).returncode == res.returncode
    a, b = Dataset(out), Dataset(ref)
    key = [(r.id, r.status, r.error, r.counts) for r in b.records(status=None)]
    assert [(r.id, r.status, r.error, r.counts) for r in a.records(status=None)] == key
    assert len(b.records()) >= 6 * 4
    for r in b.records():
        assert a.path("poses", r.id).read_text() == b.path("poses", r.id).read_text()


def test_ctrl_c_stops_cleanly(kitti_video, tmp_path):
    path, _ = kitti_video
    out = tmp_path / "int"
    videos = [str(v) for v in _copies(path, 6, tmp_path / "videos")]
    proc = subprocess.Popen(
        [sys.executable, "-m", "citywalker", "label", *videos, "--out", str(out), "--clip-seconds", "1"]
        + ["--pose-rate", "10", "--workers", "2", "--no-progress"],
        env=dict(os.environ, PYTHONPATH=str(SRC)),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # a shell without job control starts background jobs with Ctrl-C ignored, and Python keeps that:
        # the job must see SIGINT however the test run was launched
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    clips = out / "clips.jsonl"
    deadline = time.time() + 60
    while time.time() < deadline and proc.poll() is None and not (clips.exists() and clips.read_text().strip()):
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "re-run the same command to resume" in err
    for r in Dataset(out).records():
        assert Dataset(out).path("poses", r.id).exists()
