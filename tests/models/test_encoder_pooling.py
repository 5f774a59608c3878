"""efficientnet-lite0's pooled variants: `grid3` (the left / centre / right thirds of the last feature map, each
averaged) and `mid` (block 10's output averaged over 3 × 6 cells)."""

from __future__ import annotations

import pytest
import torch

from citywalker.config import ConfigError
from citywalker.models.encoders.base import build_encoder
from citywalker.models.encoders.colours import grid_pool


@pytest.fixture(scope="module")
def encoders():
    return build_encoder("efficientnet-lite0"), build_encoder("efficientnet-lite0-grid3")


def test_grid3_cells_are_the_averages_of_the_thirds_of_the_feature_map(encoders):
    avg, grid = encoders
    x = torch.rand(2, 3, 240, 320, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        fmap = grid.net.extract_features(grid.preprocess(x))  # (2, 1280, 7, 7) for the 224 × 224 input
    assert fmap.shape[-1] == 7
    # adaptive pooling of 7 columns into 3: columns 0–2, 2–4, 4–6 (floor(i·7/3) .. ceil((i+1)·7/3))
    cells = [fmap[..., a:b].mean(dim=(2, 3)) for a, b in ((0, 3), (2, 5), (4, 7))]
    want = torch.stack(cells, dim=2).flatten(1)  # per channel: left, centre, right
    got = grid(x)
    assert got.shape == (2, 3 * 1280) and grid.dim == 3840
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(avg(x), fmap.mean(dim=(2, 3)), rtol=1e-5, atol=1e-5)


def test_grid3_has_its_own_cache_key_and_the_average_keeps_its_old_one(encoders):
    avg, grid = encoders
    assert avg.key == "efficientnet-lite0-91dcf3c942"  # caches written before the pool option stay valid
    assert grid.key.startswith("efficientnet-lite0-grid3-") and grid.key != avg.key
    with pytest.raises(ConfigError, match="pool"):
        build_encoder("efficientnet-lite0", pool="max")
    with pytest.raises(ConfigError, match="fixes"):  # a variant's name fixes its pooling
        build_encoder("efficientnet-lite0-mid", pool="avg")


def test_mid_cells_are_averages_of_block_10s_output_seen_by_a_hook(encoders):
    """The block-10 map is caught by a forward hook during the network's own full forward pass, then averaged
    by hand over adaptive pooling's cells: 14 rows into 3 (0–5, 4–10, 9–14), 14 columns into 6."""
    mid = build_encoder("efficientnet-lite0-mid")
    x = torch.rand(2, 3, 240, 320, generator=torch.Generator().manual_seed(1))
    seen = {}
    hook = mid.net._blocks[10].register_forward_hook(lambda m, i, o: seen.setdefault("map", o))
    with torch.no_grad():
        mid.net.extract_features(mid.preprocess(x))
        got = mid(x)
    hook.remove()
    fmap = seen["map"]
    assert fmap.shape[1:] == (112, 14, 14)
    rows = [(0, 5), (4, 10), (9, 14)]
    cols = [(i * 14 // 6, -(-(i + 1) * 14 // 6)) for i in range(6)]
    cells = [fmap[:, :, r0:r1, c0:c1].mean(dim=(2, 3)) for r0, r1 in rows for c0, c1 in cols]
    want = torch.stack(cells, dim=2).flatten(1)  # per channel: the 18 cells row by row
    assert got.shape == (2, 2016) and mid.dim == 2016
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)
    assert mid.key.startswith("efficientnet-lite0-mid-")


def test_mid_grid3_is_mid_then_grid3(encoders):
    """Both taps from one pass: the same numbers as the two variants run apart, block 10's cells first."""
    _, grid = encoders
    mid, both = build_encoder("efficientnet-lite0-mid"), build_encoder("efficientnet-lite0-mid-grid3")
    x = torch.rand(2, 3, 240, 320, generator=torch.Generator().manual_seed(2))
    with torch.no_grad():
        want = torch.cat([mid(x), grid(x)], dim=1)
        got = both(x)
    assert both.dim == 2016 + 3840 == got.shape[1]
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("shape, grid", [((2, 5, 14, 14), (3, 6)), ((1, 3, 7, 7), (1, 3)), ((1, 2, 9, 11), (4, 5))])
def test_grid_means_are_torchs_adaptive_average_pooling(shape, grid):
    f = torch.rand(*shape, generator=torch.Generator().manual_seed(1))
    want = torch.nn.functional.adaptive_avg_pool2d(f, grid).flatten(1)
    torch.testing.assert_close(grid_pool(f, grid), want, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("shape, grid", [((2, 3, 224, 224), (4, 8)), ((1, 2, 9, 11), (4, 5))])
def test_grid_maxima_are_torchs_adaptive_max_pooling(shape, grid):
    f = torch.rand(*shape, generator=torch.Generator().manual_seed(3))
    want = torch.nn.functional.adaptive_max_pool2d(f, grid).flatten(1)
    torch.testing.assert_close(grid_pool(f, grid, "max"), want, rtol=0, atol=0)


def test_signal_colours_find_a_lit_lamp_and_ignore_brick_and_foliage():
    from citywalker.models.encoders.colours import COLOUR_DIM, COLOUR_GRID, signal_colours

    rows, cols = COLOUR_GRID
    frame = torch.empty(1, 3, 224, 224)
    frame[:, :] = torch.tensor([0.55, 0.25, 0.20]).view(1, 3, 1, 1)  # brick
    frame[:, :, 150:, :] = torch.tensor([0.25, 0.40, 0.18]).view(1, 3, 1, 1)  # foliage, bottom rows
    frame[:, :, 60:63, 100:103] = torch.tensor([0.95, 0.10, 0.10]).view(1, 3, 1, 1)  # a lit red lamp, 3 × 3 px
    out = signal_colours(frame)
    assert out.shape == (1, COLOUR_DIM)
    cells = rows * cols
    red_max = out[0, :cells].view(rows, cols)
    # the lamp lies in row 60 // 56 = 1, column 100 // 28 = 3: 0.95 − 0.10 − 0.4 there, nothing anywhere else
    assert red_max[1, 3] == pytest.approx(0.45) and (red_max > 0).sum() == 1
    assert torch.all(out[0, cells : 3 * cells] == 0)  # no amber, no green (foliage is below the margin)
    red_mean = out[0, 3 * cells : 4 * cells].view(rows, cols)
    assert red_mean[1, 3] == pytest.approx(0.45 * 9 / (56 * 28))


def test_the_colours_encoder_is_the_mid_features_and_the_colours_of_its_input():
    from citywalker.models.encoders import build_encoder
    from citywalker.models.encoders.colours import COLOUR_DIM, signal_colours
    from citywalker.models.encoders.preprocess import resize

    mid, both = build_encoder("efficientnet-lite0-mid"), build_encoder("efficientnet-lite0-mid-colours")
    x = torch.rand(2, 3, 240, 320, generator=torch.Generator().manual_seed(4))
    with torch.no_grad():
        got = both(x)
        want = torch.cat([mid(x), signal_colours(resize(x, (224, 224)))], dim=1)
    assert both.dim == 2016 + COLOUR_DIM == got.shape[1] and both.key != mid.key
    assert "colours" not in mid.describe()  # the caches made before keep their keys
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)
