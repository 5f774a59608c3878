"""Independent plain-torch forwards of GNM, ViNT and NoMaD over a state dict in the reference's names, for tests.

Written from the reference's semantics (robodhruv/visualnav-transformer, and diffusion_policy's 1-D U-Net), not
from our modules: MobileNetV2 as torchvision's feature layers run functionally, EfficientNet-B0 from
efficientnet-pytorch (the library the reference uses; NoMaD's BatchNorms computed as group norms), a hand-written
pre-norm transformer layer, the U-Net functionally, and DDPM sampling from the formulas (squared-cosine betas,
ε-prediction, clipped x₀, the "fixed small" variance). Every function reads its tensors through `Weights`, which
records the names it used, so a test can check that a state dict holds exactly the tensors the reference runs.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F


class Weights:
    """A state dict that records which names were read."""

    def __init__(self, state: dict[str, torch.Tensor]):
        self.state, self.used = state, set()

    def __getitem__(self, name: str) -> torch.Tensor:
        self.used.add(name)
        return self.state[name]

    def sub(self, prefix: str) -> dict[str, torch.Tensor]:
        names = [k for k in self.state if k.startswith(prefix)]
        self.used.update(names)
        return {k[len(prefix) :]: self.state[k] for k in names}


# ----------------------------------------------------------------------------------------------- MobileNetV2


def _cbr(w: Weights, p: str, x, stride=1, groups=1, act=True):
    """Conv (no bias) + BatchNorm (eval) [+ ReLU6] at prefix p (p + "0" conv, p + "1" bn)."""
    k = w[p + "0.weight"]
    x = F.conv2d(x, k, None, stride, (k.shape[-1] - 1) // 2, groups=groups)
    x = F.batch_norm(
        x, w[p + "1.running_mean"], w[p + "1.running_var"], w[p + "1.weight"], w[p + "1.bias"], False, 0.0, 1e-5
    )
    return F.relu6(x) if act else x


def mobilenet_v2(w: Weights, p: str, x):
    """torchvision's MobileNetV2 `features` at prefix p, then global average pooling → (B, 1280)."""
    x = _cbr(w, p + "0.", x, stride=2)
    cin, i = 32, 1
    for t, c, n, s in (
        (1, 16, 1, 1),
        (6, 24, 2, 2),
        (6, 32, 3, 2),
        (6, 64, 4, 2),
        (6, 96, 3, 1),
        (6, 160, 3, 2),
        (6, 320, 1, 1),
    ):
        for r in range(n):
            stride, q, y = (s if r == 0 else 1), f"{p}{i}.conv.", x
            if t != 1:
                y = _cbr(w, q + "0.", y)
            j = 1 if t != 1 else 0
            y = _cbr(w, f"{q}{j}.", y, stride, groups=y.shape[1])
            y = F.conv2d(y, w[f"{q}{j + 1}.weight"])
            bn = f"{q}{j + 2}."
            y = F.batch_norm(
                y, w[bn + "running_mean"], w[bn + "running_var"], w[bn + "weight"], w[bn + "bias"], False, 0.0, 1e-5
            )
            x = x + y if stride == 1 and cin == c else y
            cin, i = c, i + 1
    return _cbr(w, f"{p}{i}.", x).mean(dim=(2, 3))


def _lin(w, p, x):
    return F.linear(x, w[p + "weight"], w[p + "bias"])


def _actions(raw, horizon, learn_angle=True):
    a = raw.reshape(raw.shape[0], horizon, 4 if learn_angle else 2)
    xy = torch.cumsum(a[..., :2], dim=1)
    return (
        torch.cat([xy, a[..., 2:] / a[..., 2:].norm(dim=-1, keepdim=True).clamp_min(1e-12)], -1) if learn_angle else xy
    )


def gnm(w: Weights, obs, goal, horizon=5):
    o = F.relu(_lin(w, "compress_observation.0.", mobilenet_v2(w, "obs_mobilenet.", obs)))
    g = mobilenet_v2(w, "goal_mobilenet.", torch.cat([obs, goal], 1))
    g = F.relu(_lin(w, "compress_goal.2.", F.relu(_lin(w, "compress_goal.0.", g))))
    z = F.relu(_lin(w, "linear_layers.2.", F.relu(_lin(w, "linear_layers.0.", torch.cat([o, g], 1)))))
    return _lin(w, "dist_predictor.0.", z), _actions(_lin(w, "action_predictor.0.", z), horizon)


# ----------------------------------------------------------------------------------------------- ViNT / NoMaD


def efficientnet_b0(w: Weights, prefix: str, in_channels: int, group_norm: bool = False):
    """efficientnet-pytorch's B0 holding the tensors under `prefix`; with `group_norm` its BatchNorms compute
    group norms of 16 channels a group (NoMaD), so their running statistics are absent."""
    from efficientnet_pytorch import EfficientNet

    net = EfficientNet.from_name("efficientnet-b0", in_channels=in_channels).eval()
    missing, unexpected = net.load_state_dict(w.sub(prefix), strict=False)
    assert not unexpected, unexpected
    if group_norm:
        assert all(k.endswith(("running_mean", "running_var", "num_batches_tracked")) for k in missing), missing
        for m in net.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.forward = lambda x, m=m: F.group_norm(x, m.num_features // 16, m.weight, m.bias, 1e-5)
    else:
        assert not missing, missing
    return lambda x: net._avg_pooling(net.extract_features(x)).flatten(1)


def encoder_layer(w: Weights, p: str, x, heads: int, key_mask=None):
    """Pre-norm transformer layer (batch first, GELU); key_mask (B, N) True = ignored key."""
    b, n, d = x.shape
    h = F.layer_norm(x, (d,), w[p + "norm1.weight"], w[p + "norm1.bias"], 1e-5)
    q, k, v = F.linear(h, w[p + "self_attn.in_proj_weight"], w[p + "self_attn.in_proj_bias"]).chunk(3, dim=-1)
    q, k, v = (t.reshape(b, n, heads, d // heads).transpose(1, 2) for t in (q, k, v))
    att = q @ k.transpose(-1, -2) / math.sqrt(d // heads)
    if key_mask is not None:
        att = att.masked_fill(key_mask[:, None, None, :], float("-inf"))
    a = (att.softmax(-1) @ v).transpose(1, 2).reshape(b, n, d)
    x = x + _lin(w, p + "self_attn.out_proj.", a)
    h = F.layer_norm(x, (d,), w[p + "norm2.weight"], w[p + "norm2.bias"], 1e-5)
    return x + _lin(w, p + "linear2.", F.gelu(_lin(w, p + "linear1.", h)))


def _sinusoid(n, d):
    pos = torch.arange(n, dtype=torch.float32)[:, None]
    div = torch.exp(torch.arange(0, d, 2).float() * (-math.log(10000.0) / d))
    pe = torch.zeros(n, d)
    pe[:, 0::2], pe[:, 1::2] = torch.sin(pos * div), torch.cos(pos * div)
    return pe[None]


def _tokens(w: Weights, p: str, obs, goal, context_size, group_norm):
    """Per-frame tokens + the obs-goal token (B, context+2, D), as ViNT and NoMaD's encoder build them."""
    obs_net = efficientnet_b0(w, p + "obs_encoder.", 3, group_norm)
    goal_net = efficientnet_b0(w, p + "goal_encoder.", 6, group_norm)
    g = _lin(w, p + "compress_goal_enc.", goal_net(torch.cat([obs[:, 3 * context_size :], goal], 1)))
    frames = [obs[:, 3 * i : 3 * i + 3] for i in range(context_size + 1)]
    o = torch.stack([_lin(w, p + "compress_obs_enc.", obs_net(f)) for f in frames], dim=1)
    return torch.cat([o, g[:, None]], dim=1)


def vint(w: Weights, obs, goal, context_size=5, heads=4, layers=4, horizon=5):
    x = _tokens(w, "", obs, goal, context_size, False)
    pe = w["decoder.positional_encoding.pos_enc"]
    assert torch.allclose(pe, _sinusoid(context_size + 2, x.shape[-1]), atol=1e-6)
    x = x + pe
    for i in range(layers):
        x = encoder_layer(w, f"decoder.sa_decoder.layers.{i}.", x, heads)
    x = x.flatten(1)
    for i in range(5):
        x = F.relu(_lin(w, f"decoder.output_layers.{i}.", x))
    return _lin(w, "dist_predictor.0.", x), _actions(_lin(w, "action_predictor.0.", x), horizon)


def nomad_encoder(w: Weights, obs, goal, goal_mask, context_size=3, heads=4, layers=4):
    """(B, D): masked goal tokens are ignored as keys and left out of the token average."""
    x = _tokens(w, "vision_encoder.", obs, goal, context_size, True)
    n = x.shape[1]
    pe = w["vision_encoder.positional_encoding.pos_enc"]
    assert torch.allclose(pe, _sinusoid(n, x.shape[-1]), atol=1e-6)
    x = x + pe
    key_mask = torch.zeros(x.shape[0], n, dtype=torch.bool)
    key_mask[:, -1] = goal_mask.bool()
    for i in range(layers):
        x = encoder_layer(w, f"vision_encoder.sa_encoder.layers.{i}.", x, heads, key_mask)
    keep = (~key_mask).float()[..., None]
    return (x * keep).sum(1) / keep.sum(1)


def nomad_distance(w: Weights, cond):
    x = F.relu(_lin(w, "dist_pred_net.network.0.", cond))
    return _lin(w, "dist_pred_net.network.4.", F.relu(_lin(w, "dist_pred_net.network.2.", x)))


def _block(w, p, x):  # Conv1d → GroupNorm(8) → Mish
    k = w[p + "block.0.weight"]
    x = F.conv1d(x, k, w[p + "block.0.bias"], padding=k.shape[-1] // 2)
    return F.mish(F.group_norm(x, 8, w[p + "block.1.weight"], w[p + "block.1.bias"], 1e-5))


def _res(w, p, x, cond):
    out = _block(w, p + "blocks.0.", x) + _lin(w, p + "cond_encoder.1.", F.mish(cond))[..., None]
    out = _block(w, p + "blocks.1.", out)
    skip = (
        F.conv1d(x, w[p + "residual_conv.weight"], w[p + "residual_conv.bias"])
        if p + "residual_conv.weight" in w.state
        else x
    )
    return out + skip


def nomad_noise(w: Weights, sample, t: int, cond, levels=3):
    """diffusion_policy's ConditionalUnet1D: (B, T, 2), step t, (B, D) → (B, T, 2)."""
    p = "noise_pred_net."
    d = w[p + "diffusion_step_encoder.1.weight"].shape[1]
    half = d // 2
    arg = torch.full((sample.shape[0], 1), float(t)) * torch.exp(torch.arange(half) * -(math.log(10000) / (half - 1)))
    emb = torch.cat([arg.sin(), arg.cos()], -1)
    emb = _lin(w, p + "diffusion_step_encoder.3.", F.mish(_lin(w, p + "diffusion_step_encoder.1.", emb)))
    c = torch.cat([emb, cond], -1)
    x, skips = sample.transpose(1, 2), []
    for i in range(levels):
        q = f"{p}down_modules.{i}."
        x = _res(w, q + "1.", _res(w, q + "0.", x, c), c)
        skips.append(x)
        if i < levels - 1:
            x = F.conv1d(x, w[q + "2.conv.weight"], w[q + "2.conv.bias"], stride=2, padding=1)
    for i in range(2):
        x = _res(w, f"{p}mid_modules.{i}.", x, c)
    for i in range(levels - 1):
        q = f"{p}up_modules.{i}."
        x = _res(w, q + "1.", _res(w, q + "0.", torch.cat([x, skips.pop()], 1), c), c)
        x = F.conv_transpose1d(x, w[q + "2.conv.weight"], w[q + "2.conv.bias"], stride=2, padding=1)
    x = _block(w, p + "final_conv.0.", x)
    return F.conv1d(x, w[p + "final_conv.1.weight"], w[p + "final_conv.1.bias"]).transpose(1, 2)


def ddpm_sample(w: Weights, cond, horizon: int, generator: torch.Generator, steps=10, lo=(-2.5, -4.0), hi=(5.0, 4.0)):
    """Reverse DDPM from the formulas, drawing the start and then one noise per step but the last from
    `generator`; → cumulative waypoints (B, horizon, 2)."""

    def alpha_bar(s):
        return math.cos((s + 0.008) / 1.008 * math.pi / 2) ** 2

    betas = torch.tensor([min(1 - alpha_bar((i + 1) / steps) / alpha_bar(i / steps), 0.999) for i in range(steps)])
    ac = torch.cumprod(1 - betas, 0)
    x = torch.randn((cond.shape[0], horizon, 2), generator=generator)
    for t in range(steps - 1, -1, -1):
        eps = nomad_noise(w, x, t, cond)
        a_t, a_prev = ac[t], (ac[t - 1] if t > 0 else torch.tensor(1.0))
        x0 = ((x - (1 - a_t).sqrt() * eps) / a_t.sqrt()).clamp(-1, 1)
        cur_a = a_t / a_prev
        mean = a_prev.sqrt() * (1 - cur_a) / (1 - a_t) * x0 + cur_a.sqrt() * (1 - a_prev) / (1 - a_t) * x
        if t > 0:
            var = ((1 - a_prev) / (1 - a_t) * (1 - cur_a)).clamp_min(1e-20)
            mean = mean + var.sqrt() * torch.randn(x.shape, generator=generator)
        x = mean
    lo_t, hi_t = torch.tensor(lo), torch.tensor(hi)
    return torch.cumsum((x + 1) / 2 * (hi_t - lo_t) + lo_t, dim=1)
