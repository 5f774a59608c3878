"""Every registered encoder, built offline; preprocessing by hand; DINOv2 against transformers directly."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from citywalker.models.encoders import ENCODERS, build_encoder
from citywalker.models.encoders.preprocess import center_crop, resize


@pytest.fixture(scope="module")
def tiny_dinov2(tmp_path_factory):
    """A randomly initialised DINOv2 (2 layers, 32 wide, patch 14) saved like a hub checkpoint."""
    from transformers import Dinov2Config, Dinov2Model

    d = tmp_path_factory.mktemp("dinov2")
    torch.manual_seed(0)
    cfg = Dinov2Config(
        hidden_size=32, num_hidden_layers=2, num_attention_heads=4, intermediate_size=64, image_size=28, patch_size=14
    )
    Dinov2Model(cfg).save_pretrained(d)
    return d


def offline_kwargs(name: str, tiny_dinov2) -> dict:
    """What each family needs to build without a network: DINOv2 takes local weights, the others nothing."""
    if name.startswith("dinov2-"):
        return {"weights": str(tiny_dinov2), "crop": (28, 42)}
    if name == "efficientnet-lite0":
        return {"resize": (64, 64)}
    return {}


def test_every_registered_encoder_runs_offline(tiny_dinov2):
    assert {"tiny", "efficientnet-lite0", "dinov2-small", "dinov2-base", "dinov2-large", "dinov2-giant"} <= set(
        ENCODERS.names()
    )
    frames = torch.rand(2, 3, 36, 64)
    for name in ENCODERS.names():
        enc = build_encoder(name, **offline_kwargs(name, tiny_dinov2))
        out = enc(frames)
        assert out.shape == (2, enc.dim) and out.dtype == torch.float32 and torch.isfinite(out).all(), name
        assert torch.equal(out, enc(frames)), f"{name} is not deterministic"
        assert enc.key.startswith(name + "-") and not any(p.requires_grad for p in enc.parameters())
        assert enc.key == build_encoder(name, **offline_kwargs(name, tiny_dinov2)).key


def test_crop_and_resize_by_hand():
    x = torch.arange(360 * 640, dtype=torch.float32).view(1, 1, 360, 640).expand(1, 3, 360, 640)
    c = center_crop(x, (350, 630))
    assert c.shape[-2:] == (350, 630) and c[0, 0, 0, 0] == 5 * 640 + 5 and c[0, 0, -1, -1] == 354 * 640 + 634
    assert center_crop(x, (400, 400)).shape[-2:] == (360, 400)  # smaller than the crop: the whole height kept
    y = resize(torch.ones(1, 3, 400, 400) * 0.25, (392, 392))
    assert y.shape[-2:] == (392, 392) and torch.allclose(y, torch.full_like(y, 0.25))


def test_dinov2_is_the_normalised_class_token(tiny_dinov2):
    from transformers import Dinov2Model

    enc = build_encoder("dinov2-base", weights=str(tiny_dinov2), crop=(28, 42))
    ref = Dinov2Model.from_pretrained(str(tiny_dinov2)).eval()
    frames = torch.rand(3, 3, 36, 64)
    crop = frames[:, :, 4:32, 11:53]
    mean = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
    std = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)
    with torch.no_grad():
        hidden = ref(pixel_values=(crop - mean) / std).last_hidden_state
    torch.testing.assert_close(enc(frames), hidden[:, 0], rtol=1e-5, atol=1e-5)
    assert enc.dim == 32 and enc.describe()["crop"] == [28, 42] and enc.describe()["token"] == "cls"
    # the paper's two preprocessings give different keys, and so different caches
    teleop = build_encoder("dinov2-base", weights=str(tiny_dinov2), crop=(400, 400), resize=(392, 392))
    assert teleop.key != enc.key and teleop.describe()["resize"] == [392, 392]
    with pytest.raises(RuntimeError, match="cannot load weights"):
        build_encoder("dinov2-small", weights="no/such-model-here", local_files_only=True)


def test_efficientnet_normalisation_matches_its_batchnorm_statistics(kitti07):
    """Independent truth for the input normalisation: on real frames, the stem convolution's outputs have the
    mean and variance the stem batch-norm saw in training — with (x·255 − 127) / 128, not ImageNet mean/std."""
    import cv2

    enc = build_encoder("efficientnet-lite0")
    files = sorted((kitti07 / "image_0").glob("*.png"))[:6]
    frames = torch.from_numpy(np.stack([cv2.imread(str(f))[..., ::-1] for f in files]).copy())
    frames = frames.permute(0, 3, 1, 2).float() / 255.0
    net = enc.net
    rm, rv = net._bn0.running_mean, net._bn0.running_var

    def misfit(x):
        y = net._conv_stem(x)
        return float((y.var(dim=(0, 2, 3)) / rv).log().abs().median())

    with torch.no_grad():
        ours = misfit(enc.preprocess(frames))
        x = resize(frames, (224, 224))
        imagenet = misfit((x - torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)) / 0.226)
    assert ours < 0.5 < imagenet
    assert rm.shape == (32,)
