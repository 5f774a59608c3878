"""MobileNetV2's feature layers (Sandler et al. 2018) for stacked-frame inputs, named as torchvision names them.

GNM encodes its context frames (and the goal) stacked on the channel axis, so the first convolution takes
3 · `num_images` channels. The module tree is torchvision's `MobileNetV2.features`: `N.0` convolution, `N.1`
BatchNorm for the stem and the last 1×1 block, and `N.conv.*` for each inverted residual block, so that released
GNM weights load unchanged. Written here because torchvision cannot be installed beside the CPU build of torch.

`MobileNetFeatures(num_images)(x)`: (B, 3·num_images, H, W) → (B, 1280, ⌈H/32⌉, ⌈W/32⌉).
"""

from __future__ import annotations

from torch import nn

# expansion t, output channels c, repeats n, first stride s (the paper's Table 2)
INVERTED_RESIDUALS = (
    (1, 16, 1, 1),
    (6, 24, 2, 2),
    (6, 32, 3, 2),
    (6, 64, 4, 2),
    (6, 96, 3, 1),
    (6, 160, 3, 2),
    (6, 320, 1, 1),
)
STEM_CHANNELS = 32
LAST_CHANNELS = 1280


def make_divisible(v: float, divisor: int = 8) -> int:
    """The channel count nearest `v` that is a multiple of `divisor`, never more than 10 % below `v`."""
    new_v = max(divisor, int(v + divisor / 2) // divisor * divisor)
    return new_v + divisor if new_v < 0.9 * v else new_v


def conv_bn_relu6(cin: int, cout: int, kernel: int = 3, stride: int = 1, groups: int = 1) -> nn.Sequential:
    """Convolution (no bias, 'same' padding) → BatchNorm → ReLU6: entries `0`, `1`, `2`."""
    return nn.Sequential(
        nn.Conv2d(cin, cout, kernel, stride, (kernel - 1) // 2, groups=groups, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU6(inplace=True),
    )


class InvertedResidual(nn.Module):
    """1×1 expansion (skipped when t = 1) → 3×3 depthwise → 1×1 linear projection; a skip connection when the
    stride is 1 and the channel count is kept."""

    def __init__(self, cin: int, cout: int, stride: int, expand_ratio: int):
        super().__init__()
        hidden = int(round(cin * expand_ratio))
        self.use_res_connect = stride == 1 and cin == cout
        layers: list[nn.Module] = [conv_bn_relu6(cin, hidden, kernel=1)] if expand_ratio != 1 else []
        layers += [
            conv_bn_relu6(hidden, hidden, stride=stride, groups=hidden),
            nn.Conv2d(hidden, cout, 1, bias=False),
            nn.BatchNorm2d(cout),
        ]
        self.conv = nn.Sequential(*layers)

    def forward(self, x):
        return x + self.conv(x) if self.use_res_connect else self.conv(x)


class MobileNetFeatures(nn.Sequential):
    """MobileNetV2 (width 1.0) feature layers over `num_images` RGB frames stacked on channels."""

    last_channel = LAST_CHANNELS

    def __init__(self, num_images: int = 1):
        cin = make_divisible(STEM_CHANNELS)
        layers: list[nn.Module] = [conv_bn_relu6(3 * num_images, cin, stride=2)]
        for t, c, n, s in INVERTED_RESIDUALS:
            cout = make_divisible(c)
            for i in range(n):
                layers.append(InvertedResidual(cin, cout, s if i == 0 else 1, t))
                cin = cout
        layers.append(conv_bn_relu6(cin, LAST_CHANNELS, kernel=1))
        super().__init__(*layers)
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)
