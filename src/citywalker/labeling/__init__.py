"""The `label` job: videos and image folders → dataset of VO trajectories (docs/labeling.md).

```python
from citywalker.labeling import LabelConfig, run_label_job
summary = run_label_job(["walk.mp4", "kitti/07"], "data/ds", LabelConfig(pose_rate_hz=5.0, workers=4))
print(summary.line())
```
"""

from citywalker.labeling.job import JobSummary, LabelConfig, run_label_job
from citywalker.labeling.plan import ClipTask, clip_spans, plan_clips

__all__ = ["ClipTask", "JobSummary", "LabelConfig", "clip_spans", "plan_clips", "run_label_job"]
