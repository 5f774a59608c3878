"""The overlapped recording loop, the encoder thread and back-face culling give what the plain path gives."""

from __future__ import annotations

import dataclasses
import json
import math

import av
import numpy as np
import pytest

from citywalker.sim.annotate import Annotator, WindowDepth
from citywalker.sim.camera import camera_pose
from citywalker.sim.meshes import STATIC_FLOATS, MeshBuilder
from citywalker.sim.pipeline import VideoSpec, View, record_video, record_views
from citywalker.sim.recorder import PARALLEL_MIN_S, WalkJob, record_walks
from citywalker.sim.video_out import join_segments, open_video


class _Frames:
    """Stands in for a VideoWriter: keeps what it is given."""

    def __init__(self):
        self.frames = []

    def write(self, rgb):
        self.frames.append(rgb)


def _walk_views(env, n: int):
    """A camera walking north along a sidewalk through the crowd, the crowd stepped between frames."""
    env.reset(seed=4, scenario="crowd")
    w = env.world
    r = w.block(1, 1).rect
    x, y0 = r.x0 + w.sw / 2, r.y0 + 5.0
    rng = np.random.default_rng(0)
    for i in range(n):
        if i:
            env.crowd.step(0.1 * i, 0.1, rng)
        pose = camera_pose(x, y0 + 0.4 * i, 0.15 + 1.6, 0.05 * math.sin(i))
        yield View(0.1 * i, pose, env.crowd.instances(w), annotate=i % 2 == 0, agent_xy=np.array([x, y0 + 0.4 * i]))


def test_overlapped_loop_equals_render_then_annotate(env):
    """Frames and rows of `record_views` are those of render() → Annotator.frame(depth()) frame by frame."""
    k, c = env.intrinsics, env.cfg.camera
    out = _Frames()
    rows = record_views(env.renderer, Annotator(env.world), k, c.width, c.height, _walk_views(env, 8), out)
    frames, want_rows = [], []
    for v in _walk_views(env, 8):
        frames.append(env.renderer.render(v.pose, k, c.width, c.height, v.t, v.people))
        if v.annotate:
            depth = env.renderer.depth()
            want_rows.append(Annotator(env.world).frame(v.t, v.pose, k, c.width, c.height, v.people, depth, v.agent_xy))
    assert len(out.frames) == 8 and all(np.array_equal(a, b) for a, b in zip(out.frames, frames, strict=True))
    assert rows == want_rows and len(rows) == 4
    assert sum(len(r["persons"]) for r in rows) > 0  # the walk sees people


def test_window_depth_is_metric_depth_where_looked_at(env):
    k, c = env.intrinsics, env.cfg.camera
    v = next(_walk_views(env, 1))
    env.renderer.render(v.pose, k, c.width, c.height, v.t, v.people)
    metric, lazy = env.renderer.depth(), WindowDepth(env.renderer.depth_window())
    rows = np.array([0, 10, c.height // 2, c.height - 1])
    cols = np.array([0, c.width // 3, c.width // 2, c.width - 1])
    assert lazy.shape == metric.shape and np.array_equal(lazy[rows, cols], metric[rows, cols])


def test_culling_back_faces_leaves_the_frame_as_drawn_without_culling(env, monkeypatch):
    """Only closed solids are culled and their back faces are hidden, so culling changes at most the odd pixel
    where a hidden back face tied in depth with the visible surface. The views look along a sidewalk and across
    crossings at the signals (lamps, housings open below), at eye and robot height."""
    import moderngl

    k, c = env.intrinsics, env.cfg.camera
    views = list(_walk_views(env, 3))
    for cr in [x for x in env.world.crossings if x.walk_axis == "ew"][:2]:
        (ax, ay), (bx, by) = cr.ends
        h = math.atan2(bx - ax, by - ay)
        views += [View(1.0, camera_pose(ax, ay, 0.15 + z, h, math.radians(9)), None) for z in (1.6, 0.5)]
    culled = [env.renderer.render(v.pose, k, c.width, c.height, v.t, v.people) for v in views]
    ctx = env.renderer.ctx
    enable = ctx.enable
    monkeypatch.setattr(ctx, "enable", lambda flag: None if flag == moderngl.CULL_FACE else enable(flag))
    drawn = [env.renderer.render(v.pose, k, c.width, c.height, v.t, v.people) for v in views]
    differ = [
        int((np.abs(a.astype(int) - b.astype(int)).max(axis=2) > 0).sum()) for a, b in zip(culled, drawn, strict=True)
    ]
    assert max(differ) <= 10, differ  # culling lamps and open boxes too would lose 30-170 pixels in these views


def test_mesh_marks_two_sided_triangles():
    mb = MeshBuilder()
    mb.quad((0, 0, 0), (1, 0, 0), (1, 0, 1), (0, 0, 1))  # two-sided by default
    mb.two_sided = False
    mb.quad((0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0))
    v = mb.array().reshape(-1, 3, STATIC_FLOATS)
    assert mb.two_sided_mask().tolist() == [True, True, False, False] and len(v) == 4
    area = np.cross(v[2, 1, :3] - v[2, 0, :3], v[2, 2, :3] - v[2, 0, :3])
    assert area[2] > 0  # counter-clockwise seen from above: faces up


def test_writer_encodes_every_frame_in_order_on_its_thread(tmp_path):
    yy, xx = np.mgrid[0:48, 0:64]
    base = np.stack([xx, yy, (xx + yy) // 2], axis=2)  # smooth, so 4:2:0 chroma loses little
    frames = [(base + 8 * i).astype(np.uint8) for i in range(20)]  # each frame 8 levels brighter than the last
    path = tmp_path / "v.mp4"
    with open_video(path, 64, 48, 10, crf=0) as w:
        for f in frames:
            w.write(f)
    with av.open(str(path)) as c:
        decoded = list(c.decode(video=0))
        got = [fr.to_ndarray(format="rgb24") for fr in decoded]
        times = [float(fr.time) for fr in decoded]
    assert len(got) == 20 and times == pytest.approx([i / 10 for i in range(20)])
    err = [np.abs(g.astype(int) - f.astype(int)).mean() for g, f in zip(got, frames, strict=True)]
    assert max(err) < 3  # every decoded frame is its own input, in order


def test_writer_rejects_a_wrong_frame_and_leaves_no_file(tmp_path):
    path = tmp_path / "bad.mp4"
    with pytest.raises(ValueError, match="expected"), open_video(path, 64, 48, 10) as w:
        w.write(np.zeros((48, 64, 3), np.uint8))
        w.write(np.zeros((40, 64, 3), np.uint8))
    assert not path.exists()


@pytest.mark.slow
def test_recording_is_deterministic(tmp_path):
    """The same job twice, drawn by this process and then by two render processes: identical videos (the encoded
    bytes), poses and annotations."""
    outs = []
    for name, processes in (("a", 1), ("b", 2)):
        kw = dict(hours=PARALLEL_MIN_S / 3600, clip_minutes=PARALLEL_MIN_S / 60, processes=processes)
        record_walks(WalkJob(out=tmp_path / name, seed=9, width=160, height=96, **kw), progress=False)
        outs.append(tmp_path / name)
    for rel in ("videos/walk_9_0000.mp4", "gt/walk_9_0000.tum", "annotations/walk_9_0000.jsonl"):
        assert (outs[0] / rel).read_bytes() == (outs[1] / rel).read_bytes(), rel
    rows = [json.loads(x) for x in (outs[0] / "annotations/walk_9_0000.jsonl").read_text().splitlines()]
    assert len(rows) == 30 * PARALLEL_MIN_S
    with av.open(str(outs[1] / "videos/walk_9_0000.mp4")) as c:
        assert c.streams.video[0].frames == 30 * PARALLEL_MIN_S


def test_joined_segments_play_as_one_video(tmp_path):
    """Segments encoded separately and joined: every frame once, in order, at i / fps, as encoded."""
    yy, xx = np.mgrid[0:48, 0:64]
    base = np.stack([xx, yy, (xx + yy) // 2], axis=2)
    frames = [(base + 8 * i).astype(np.uint8) for i in range(17)]
    parts = []
    for j, first in enumerate(range(0, 17, 6)):  # 6 + 6 + 5 frames
        parts.append(tmp_path / f"part{j}.mp4")
        with open_video(parts[-1], 64, 48, 10, crf=0) as w:
            for f in frames[first : first + 6]:
                w.write(f)
    assert join_segments(parts, tmp_path / "v.mp4") == 17
    with av.open(str(tmp_path / "v.mp4")) as c:
        decoded = list(c.decode(video=0))
    assert [float(fr.time) for fr in decoded] == pytest.approx([i / 10 for i in range(17)])
    err = [np.abs(fr.to_ndarray(format="rgb24").astype(int) - f).mean() for fr, f in zip(decoded, frames, strict=True)]
    assert max(err) < 3
    with pytest.raises(ValueError, match="other settings"):
        other = tmp_path / "other.mp4"
        with open_video(other, 32, 48, 10, crf=0) as w:
            w.write(np.zeros((48, 32, 3), np.uint8))
        join_segments([parts[0], other], tmp_path / "bad.mp4")
    assert not (tmp_path / "bad.mp4").exists()


def test_render_processes_record_what_one_process_records(env, tmp_path):
    """Segments drawn by two render processes (each rebuilding the city from its config) give the same video
    bytes and annotation rows as one process drawing them all; the frames are those `record_views` renders."""
    c = env.cfg.camera
    spec = VideoSpec(env.cfg, fps=10)
    one = record_video(tmp_path / "one.mp4", spec, _walk_views(env, 10), 4, 1, (env.renderer, Annotator(env.world)))
    two = record_video(tmp_path / "two.mp4", spec, list(_walk_views(env, 10)), 4, processes=2)
    assert (tmp_path / "one.mp4").read_bytes() == (tmp_path / "two.mp4").read_bytes()
    assert one == two and len(one) == 5
    assert sorted(p.name for p in tmp_path.iterdir()) == ["one.mp4", "two.mp4"]  # no segment files left
    drawn = [
        env.renderer.render(v.pose, env.intrinsics, c.width, c.height, v.t, v.people) for v in _walk_views(env, 10)
    ]
    with av.open(str(tmp_path / "two.mp4")) as cont:
        got = [fr.to_ndarray(format="rgb24") for fr in cont.decode(video=0)]
    assert len(got) == 10
    assert max(np.abs(g.astype(int) - d).mean() for g, d in zip(got, drawn, strict=True)) < 4  # H.264 at crf 23


def test_a_failing_render_process_is_reported(env, tmp_path):
    """An error inside a render process (here: an odd frame width H.264 cannot take) reaches the caller, and no
    video is left behind."""
    cfg = dataclasses.replace(env.cfg, camera=dataclasses.replace(env.cfg.camera, width=321))
    with pytest.raises(RuntimeError, match="even frame sizes"):
        record_video(tmp_path / "v.mp4", VideoSpec(cfg, fps=10), list(_walk_views(env, 3)), 2, processes=2)
    assert list(tmp_path.iterdir()) == []
