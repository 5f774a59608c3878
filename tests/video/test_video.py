"""Timestamp rules of `citywalker.video` on videos encoded here, whose frames show their own index."""

from __future__ import annotations

import json
from fractions import Fraction

import numpy as np
import pytest

from citywalker.camera import Intrinsics
from citywalker.video import VideoError, content_box, crop_bars, probe, read_frames_at, sample_frames, sample_times
from media import frame_index, index_frame, set_display_rotation, write_audio_only, write_frames, write_video


def expected_index(pts: np.ndarray, t: float) -> int:
    """The truth: the last frame whose presentation time is ≤ t."""
    return int(np.searchsorted(pts, t + 1e-9, side="right")) - 1


def test_constant_rate_frame_shown_at_each_time(tmp_path):
    pts = np.arange(60) / 30
    path = write_video(tmp_path / "cfr.mp4", pts, time_base=Fraction(1, 30))
    info = probe(path)
    assert (info.width, info.height, info.n_frames) == (192, 96, 60)
    assert info.fps == pytest.approx(30, rel=1e-3) and info.t_end == pytest.approx(2.0, abs=1e-3)
    times = [0.0, 0.01, 1 / 30, 0.05, 0.5, 0.999, 1.0, 1.99]
    got = list(read_frames_at(path, times))
    assert [frame_index(f) for _, f in got] == [expected_index(pts, t) for t in times]
    for (t_act, f), t in zip(got, times, strict=True):
        assert t_act == pytest.approx(pts[frame_index(f)], abs=1e-6) and t_act <= t + 1e-6


def test_variable_rate_and_nonzero_start(tmp_path):
    rng = np.random.default_rng(0)
    pts = np.cumsum(rng.uniform(0.01, 0.12, 80))
    pts -= pts[0]
    path = write_video(tmp_path / "vfr.mkv", 5.0 + pts)  # first pts at 5 s: time 0 is still the first frame
    times = np.sort(rng.uniform(0, pts[-1], 50))
    got = list(read_frames_at(path, times))
    assert [frame_index(f) for _, f in got] == [expected_index(pts, t) for t in times]
    assert np.allclose([t for t, _ in got], pts[[frame_index(f) for _, f in got]], atol=1e-3)


def test_seek_to_late_start_matches_decoding_from_the_start(tmp_path):
    pts = np.arange(300) / 30  # 10 s, keyframe every 15 frames
    path = write_video(tmp_path / "long.mp4", pts)
    late = [7.0, 7.01, 8.5, 9.99]
    assert [frame_index(f) for _, f in read_frames_at(path, late)] == [expected_index(pts, t) for t in late]


def test_text_rounded_times_find_their_frame(tmp_path):
    pts = np.arange(30) / 30
    path = write_video(tmp_path / "r.mp4", pts, time_base=Fraction(1, 30))
    rounded = [float(f"{t:.6f}") for t in pts]  # 0.033333 < 1/30: still frame 1
    assert [frame_index(f) for _, f in read_frames_at(path, rounded)] == list(range(30))


def test_sample_frames_at_pose_rate(tmp_path):
    pts = np.arange(90) / 30
    path = write_video(tmp_path / "s.mp4", pts, time_base=Fraction(1, 30))
    got = list(sample_frames(path, 5.0, gray=True))
    assert [frame_index(f) for _, f in got] == list(range(0, 90, 6))
    assert got[0][1].ndim == 2
    # faster than the frame rate: each frame once, times strictly increasing
    fast = list(sample_frames(path, 100.0, t_end=0.5))
    assert [frame_index(f) for _, f in fast] == list(range(15))
    assert np.allclose(sample_times(0.0, 1.0, 5.0), [0, 0.2, 0.4, 0.6, 0.8])


@pytest.mark.parametrize("rate", [Fraction(24), Fraction(25), Fraction(30000, 1001), Fraction(60000, 1001)])
def test_common_frame_rates_at_the_pose_rate(tmp_path, rate):
    """Film, PAL, NTSC and NTSC at 60: the 5 Hz grid shows the frame the rule says (the last one at or before
    each grid time), with its own time."""
    pts = np.arange(int(2 * rate)) / float(rate)
    path = write_video(tmp_path / "r.mp4", pts, time_base=1 / rate)
    info = probe(path)
    assert info.fps == pytest.approx(float(rate), rel=0.01)  # the helper's stream states 30 fps; pts rule
    got = list(sample_frames(info, 5.0, gray=True))
    grid = sample_times(0.0, info.t_end, 5.0)
    assert [frame_index(f) for _, f in got] == [expected_index(pts, t) for t in grid]
    assert np.allclose([t for t, _ in got], pts[[expected_index(pts, t) for t in grid]], atol=1e-4)


def test_resize_and_bad_requests(tmp_path):
    path = write_video(tmp_path / "x.mp4", np.arange(10) / 30)
    ((t, f),) = read_frames_at(path, [0.1], size=(96, 48))
    assert f.shape == (48, 96, 3) and f.dtype == np.uint8
    with pytest.raises(ValueError, match="must not decrease"):
        list(read_frames_at(path, [0.2, 0.1]))
    with pytest.raises(VideoError, match="before the first frame"):
        list(read_frames_at(path, [-1.0]))
    with pytest.raises(VideoError, match="truncated"):
        list(read_frames_at(path, [5.0]))


def test_image_folder_times_and_calibration(kitti07):
    info = probe(kitti07)
    assert info.kind == "images" and info.n_frames == 80 and (info.width, info.height) == (1226, 370)
    k, origin = info.camera()
    assert (k.fx, k.cx, k.cy) == (707.0912, 601.8873, 183.1104) and "calib.txt" in origin
    times = np.loadtxt(kitti07 / "times.txt")
    got = list(read_frames_at(info, [times[3], times[3] + 0.05, times[10]]))
    assert [t for t, _ in got] == [times[3], times[3], times[10]]
    assert got[0][1].shape == (370, 1226, 3)
    override = Intrinsics(1, 2, 3, 4)
    assert info.camera(override) == (override, "flag")


def test_sidecar_and_default_intrinsics(tmp_path):
    path = write_video(tmp_path / "walk.mp4", np.arange(5) / 30, width=320, height=180)
    k, origin = probe(path).camera()
    assert origin.startswith("default") and (k.fx, k.fy, k.cx, k.cy) == (205.0, 205.0, 160.0, 90.0)
    (tmp_path / "walk.intrinsics.json").write_text(json.dumps({"fx": 300, "fy": 301, "cx": 150, "cy": 95}))
    k, origin = probe(path).camera()
    assert origin == "walk.intrinsics.json" and (k.fx, k.fy, k.cx, k.cy) == (300, 301, 150, 95)


@pytest.mark.parametrize("clockwise", [90, 270])
def test_portrait_phone_video_is_read_upright(tmp_path, clockwise):
    """A phone stores an upright (portrait) video sideways with a display matrix; frames come out as shown, also
    when scaled, with the displayed size in `SourceInfo`."""
    upright = [index_frame(i, 96, 192) for i in range(6)]
    stored = [np.ascontiguousarray(np.rot90(f, clockwise // 90)) for f in upright]  # undone by the matrix
    path = set_display_rotation(write_frames(tmp_path / "phone.mp4", stored, np.arange(6) * 0.04), clockwise)
    info = probe(path)
    assert (info.width, info.height, info.rotation) == (96, 192, 360 - clockwise)
    k, _ = info.camera()
    assert (k.cx, k.cy) == (48.0, 96.0)
    got = list(read_frames_at(info, np.arange(6) * 0.04))
    assert [frame_index(f) for _, f in got] == list(range(6))
    assert np.abs(got[2][1].astype(int) - upright[2]).mean() < 6
    small = list(sample_frames(info, 12.5, size=(48, 96), gray=True))
    assert small[0][1].shape == (96, 48) and [frame_index(f) for _, f in small] == [0, 2, 4]


def test_letterbox_and_pillarbox_are_cut_to_the_picture():
    rng = np.random.default_rng(0)

    def framed(box, shape=(90, 160)):
        img = np.full(shape, 16, np.uint8)  # video black
        x0, y0, x1, y1 = box
        img[y0:y1, x0:x1] = rng.integers(20, 255, (y1 - y0, x1 - x0))
        img[y0:y1, x0:x1][:, :4] = 30  # a dark picture edge stays picture
        return img

    assert content_box([framed((0, 12, 160, 78)) for _ in range(3)]) == (0, 12, 160, 78)
    assert content_box([framed((40, 0, 120, 90)) for _ in range(3)]) == (40, 0, 120, 90)
    assert content_box([framed((0, 0, 160, 90))]) is None
    assert content_box([framed((0, 1, 160, 90))]) is None  # a one-row fringe is no bar
    frames, box = crop_bars(iter([(0.1 * i, framed((20, 10, 140, 80))) for i in range(8)]))
    got = list(frames)
    assert box == (20, 10, 140, 80) and len(got) == 8 and got[7][0] == pytest.approx(0.7)
    assert all(img.shape == (70, 120) for _, img in got)


@pytest.mark.parametrize("kind", ["empty", "garbage", "audio", "still", "truncated", "missing"])
def test_unusable_sources_name_the_problem(tmp_path, kind):
    import cv2

    p = tmp_path / f"{kind}.mp4"
    if kind == "empty":
        p.write_bytes(b"")
        match = "empty file"
    elif kind == "garbage":
        p.write_bytes(b"not a video at all" * 100)
        match = "unreadable"
    elif kind == "audio":
        p = write_audio_only(tmp_path / "a.m4a")
        match = "audio only"
    elif kind == "still":
        p = tmp_path / "still.png"
        cv2.imwrite(str(p), np.zeros((20, 20, 3), np.uint8))
        match = "still image"
    elif kind == "truncated":
        full = write_video(tmp_path / "full.mp4", np.arange(30) / 30).read_bytes()
        p.write_bytes(full[: len(full) // 2])  # index at the end: lost
        match = "unreadable"
    else:
        match = "no such file"
    with pytest.raises(VideoError, match=match) as e:
        probe(p)
    assert str(p) in str(e.value) and "\n" not in str(e.value)
