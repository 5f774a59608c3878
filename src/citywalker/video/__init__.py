"""Decoding: videos (PyAV) and image folders as one kind of source, frames streamed by timestamp.

```python
from citywalker.video import probe, read_frames_at, sample_frames

info = probe("walk.mp4")                      # SourceInfo: width, height, fps, t_start, t_end, intrinsics
K, origin = info.camera()                      # flag > sidecar / calib.txt > default (410 px at 640 wide)
for t, rgb in read_frames_at(info, [0.0, 0.2, 0.4]):   # the frame on screen at each time; rgb (H, W, 3) uint8
    ...
for t, gray in sample_frames(info, rate_hz=5.0, gray=True):   # the pose-rate grid, each frame once
    ...
```
Time is seconds in the source (videos: 0 = the first frame; image folders: `times.txt`). Frames are as displayed
(a phone video's rotation applied); `crop_bars` cuts letterboxed frames to their picture.
"""

from citywalker.video.letterbox import content_box, crop_bars
from citywalker.video.reader import TIME_EPS, read_frames_at, sample_frames, sample_times
from citywalker.video.source import SourceInfo, VideoError, probe

__all__ = [
    "TIME_EPS",
    "SourceInfo",
    "VideoError",
    "content_box",
    "crop_bars",
    "probe",
    "read_frames_at",
    "sample_frames",
    "sample_times",
]
