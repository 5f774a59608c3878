"""Signal colours: where in the frame saturated red, amber and green light is, as a small fixed descriptor.

Why: a traffic signal across the street is 3–5 pixels wide in a 320 × 240 frame. The frozen ImageNet features
keep its shape and place but hardly its colour: on the simulator's expert runs, a linear probe on
EfficientNet-Lite0's block-10 grid told a red pedestrian signal ahead from a green one on 83 % of held-out
frames (74 % by always guessing red), at 448 px input 78–82 %, with max pooling 80–84 %; the same probe on this
descriptor, 100 %. A policy that must wait at red reads it beside the network's features (`colours=True` of the
EfficientNet encoder).

Per pixel of the network's input (RGB in [0, 1]): red = relu(r − max(g, b) − t), amber = relu(min(r, g) − b − t),
green = relu(g − max(r, b) − t/2) with t = `COLOUR_MARGIN` (brick, skin and foliage stay below it; lit lamps do
not); each map max- and mean-pooled over a `COLOUR_GRID` of cells → 3 · 2 · rows · cols numbers.
"""

from __future__ import annotations

import torch

COLOUR_GRID = (4, 8)  # rows × columns of cells
COLOUR_MARGIN = 0.4  # how far a channel must stand above the others (green: half of it; its lamps are darker)
COLOUR_DIM = 3 * 2 * COLOUR_GRID[0] * COLOUR_GRID[1]


def grid_pool(f: torch.Tensor, grid: tuple[int, int], op: str = "mean") -> torch.Tensor:
    """(B, C, H, W) → (B, C · rows · cols): the mean (or max) over each cell of a rows × cols grid, cells as
    `adaptive_avg_pool2d` bounds them (row i spans ⌊iH/rows⌋ … ⌈(i+1)H/rows⌉), flattened channel-major like it.
    Written out because ONNX export cannot take adaptive pooling over a map whose size it traces as symbolic
    (EfficientNet's "same" padding is computed from the input); the cell bounds are fixed by the exported size."""
    rows, cols = grid
    h, w = int(f.shape[2]), int(f.shape[3])
    reduce = {"mean": lambda c: c.mean(dim=(2, 3)), "max": lambda c: c.amax(dim=(2, 3))}[op]
    cells = [
        reduce(f[:, :, (i * h) // rows : -(-(i + 1) * h // rows), (j * w) // cols : -(-(j + 1) * w // cols)])
        for i in range(rows)
        for j in range(cols)
    ]
    return torch.stack(cells, dim=2).flatten(1)


def signal_colours(rgb: torch.Tensor) -> torch.Tensor:
    """(B, 3, H, W) RGB in [0, 1] → (B, COLOUR_DIM): the red, amber and green maps (module docstring), max-pooled
    then mean-pooled over the grid."""
    r, g, b = rgb[:, 0], rgb[:, 1], rgb[:, 2]
    t = COLOUR_MARGIN
    maps = torch.stack(
        [
            torch.relu(r - torch.maximum(g, b) - t),
            torch.relu(torch.minimum(r, g) - b - t),
            torch.relu(g - torch.maximum(r, b) - t / 2),
        ],
        dim=1,
    )
    return torch.cat([grid_pool(maps, COLOUR_GRID, "max"), grid_pool(maps, COLOUR_GRID, "mean")], dim=1)
