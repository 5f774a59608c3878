"""The recording loop: render, annotate and encode a stream of views with the stages overlapped.

Per frame i the loop queues frame i's draws (`Renderer.submit`), and while the rasteriser threads fill its pixels
it annotates frame i − 1 and asks the caller's view generator for frame i + 1 (the simulation step); then it
reads frame i's pixels and depth and hands the pixels to the encoder thread (`VideoWriter`). Every stage sees
the same inputs in the same order as a plain render → annotate → encode loop, so the outputs are identical.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from citywalker.dataset.format import Intrinsics
from citywalker.sim.annotate import Annotator, WindowDepth
from citywalker.sim.renderer import PedestrianInstances, Renderer
from citywalker.sim.video_out import VideoWriter


@dataclass
class View:
    """One frame to record: time t (seconds), camera-to-world `pose` (4×4, OpenCV axes), the pedestrians' render
    state, and whether it gets an annotation row (with `agent_xy`, the walker's or robot's ground position)."""

    t: float
    pose: np.ndarray
    people: PedestrianInstances | None
    annotate: bool = True
    agent_xy: np.ndarray | None = None


def record_views(
    renderer: Renderer,
    annotator: Annotator,
    k: Intrinsics,
    width: int,
    height: int,
    views: Iterable[View],
    writer: VideoWriter,
) -> list[dict[str, Any]]:
    """Render every view into `writer`; returns the annotation rows of the views that asked for one, in order.

    `views` may be a generator that steps a simulation: it is advanced while the previous frame rasterises.
    """
    rows: list[dict[str, Any]] = []
    it = iter(views)
    view = next(it, None)
    pending: tuple[View, WindowDepth] | None = None
    while view is not None:
        renderer.submit(view.pose, k, width, height, view.t, view.people)
        if pending is not None:
            rows.append(_annotate(annotator, k, width, height, *pending))
            pending = None
        upcoming = next(it, None)
        frame = renderer.read()
        if view.annotate:
            pending = (view, WindowDepth(renderer.depth_window()))
        writer.write(frame)
        view = upcoming
    if pending is not None:
        rows.append(_annotate(annotator, k, width, height, *pending))
    return rows


def _annotate(annotator: Annotator, k: Intrinsics, width: int, height: int, view: View, depth: WindowDepth):
    return annotator.frame(view.t, view.pose, k, width, height, view.people, depth, view.agent_xy)
