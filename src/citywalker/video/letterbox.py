"""Black bars: find the picture inside letterboxed (top and bottom) or pillarboxed (left and right) frames.

Why: web videos are often a 4:3 or portrait picture padded to 16:9 (or the reverse). The bars are not part of
the camera's image: corners on their edges never move, which a tracker reads as points at infinity; the
principal point is the centre of the picture, not of the padded frame; and the default focal length (410 px at
640 px width) is meant for the picture's width. The labeller crops frames to `content_box` before tracking.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator

import numpy as np

BAR_LEVEL = 24  # luma below this in every row (column) of a bar, in every frame looked at (video black is 16)
MIN_BAR = 0.02  # bars thinner than this share of the frame are left (compression fringes)
MIN_PICTURE = 0.3  # a picture smaller than this share of the frame in either direction is not believed
BLACK_FRAME = 12.0  # frames whose mean luma is below this (fades, cuts to black) are not looked at


def content_box(frames: list[np.ndarray]) -> tuple[int, int, int, int] | None:
    """The picture inside black bars common to `frames` (uint8 luma (H, W) or RGB): (x0, y0, x1, y1) pixels,
    [x0, x1) × [y0, y1); None when there are no bars (or no frame to tell)."""
    looked = [f if f.ndim == 2 else f.mean(axis=2) for f in frames]
    looked = [f for f in looked if f.mean() >= BLACK_FRAME]
    if not looked:
        return None
    peak = np.max([f.max(axis=1) for f in looked], axis=0), np.max([f.max(axis=0) for f in looked], axis=0)
    h, w = looked[0].shape
    (y0, y1), (x0, x1) = (_picture_span(p, n) for p, n in zip(peak, (h, w), strict=True))
    if (x0, y0, x1, y1) == (0, 0, w, h):
        return None
    return x0, y0, x1, y1


def _picture_span(peak: np.ndarray, n: int) -> tuple[int, int]:
    """[start, stop) of the rows (columns) whose brightest pixel reaches BAR_LEVEL, bars at either end cut off
    when thick enough, the whole range when what is left is too small."""
    lit = np.nonzero(peak >= BAR_LEVEL)[0]
    if len(lit) == 0:
        return 0, n
    a, b = int(lit[0]), int(lit[-1]) + 1
    a = a if a >= MIN_BAR * n else 0
    b = b if n - b >= MIN_BAR * n else n
    if b - a < MIN_PICTURE * n:
        return 0, n
    return a, b


def crop_bars(
    frames: Iterator[tuple[float, np.ndarray]], look: int = 5
) -> tuple[Iterator[tuple[float, np.ndarray]], tuple[int, int, int, int] | None]:
    """`frames` ((t, image) in time order) cut to the picture inside the black bars of their first `look`
    frames (`content_box`), and that box (None: no bars, frames as they are)."""
    head = list(itertools.islice(frames, look))
    box = content_box([img for _, img in head])
    rest = itertools.chain(head, frames)
    if box is None:
        return rest, None
    x0, y0, x1, y1 = box
    return ((t, np.ascontiguousarray(img[y0:y1, x0:x1])) for t, img in rest), box
