"""Training throughput: samples/s from cached features vs from raw frames with the encoder in the loop.

Same model, same optimiser, same batch layout, same run: a training step (forward, the four losses, backward,
AdamW) on batches that carry cached features (how citywalker trains) and on batches that carry the 5 past and
5 future frames, encoded by the frozen encoder inside every step (how the reference trains). Frames are
360×640 in memory — decoding is not counted, which favours the raw-frames path.

Configurations: `cpu_small` (configs/cpu_small.yaml: EfficientNet-Lite0 224×224 features, 4 × 256 transformer)
and `paper` (configs/citywalker_2000h.yaml: DINOv2 ViT-B/14 350×630 with random weights, 16 × 768).

The baselines (`--families gnm vint nomad`, at the reference's sizes): training steps/s and samples/s of their
own loss on preprocessed image batches (85×64 or 96×96, what the `pixels` cache serves), beside the CityWalker
feature steps of the same run.

    python bench/train_throughput.py [--configs cpu_small paper] [--families gnm vint nomad] [--threads 2]

The last line of standard output is the JSON.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import torch

from _baselines import GOAL_IMAGE_FAMILIES, family_policy, training_batch
from citywalker.models.checkpoint import EncoderConfig
from citywalker.spec import PolicySpec
from citywalker.training import load_train_config
from citywalker.training.fit import build_module

REPO = Path(__file__).resolve().parents[1]
CONFIGS = {"cpu_small": "configs/cpu_small.yaml", "paper": "configs/citywalker_2000h.yaml"}
# (feature batch, feature steps, frame batch, frame steps): raw frames are slow, so fewer and smaller batches
PLAN = {"cpu_small": (32, 6, 4, 2), "paper": (32, 3, 1, 1)}


def batch(n: int, dim: int, frames: bool, g: torch.Generator) -> dict[str, torch.Tensor]:
    b = {
        "coords": torch.randn(n, 6, 2, generator=g),
        "waypoints": torch.randn(n, 5, 2, generator=g),
        "arrival": (torch.rand(n, generator=g) < 0.3).float(),
    }
    if frames:
        b["frames"] = torch.rand(n, 5, 3, 360, 640, generator=g)
        b["future_frames"] = torch.rand(n, 5, 3, 360, 640, generator=g)
    else:
        b["obs_features"] = torch.randn(n, 5, dim, generator=g)
        b["future_features"] = torch.randn(n, 5, dim, generator=g)
    return b


def steps_per_second(module, opt, make_batch, steps: int, warm_up) -> tuple[float, float]:
    """(steps per wall second, steps per process-CPU second) after `warm_up()`."""
    module.log = lambda *a, **k: None  # no trainer attached: skip Lightning logging
    module.train()

    def one(b) -> None:
        opt.zero_grad(set_to_none=True)
        loss = module.training_step(b, 0)
        loss.backward()
        opt.step()

    warm_up(one)
    w, c = time.perf_counter(), time.process_time()
    for _ in range(steps):
        one(make_batch())
    return steps / (time.perf_counter() - w), steps / (time.process_time() - c)


def run(name: str) -> dict:
    cfg = load_train_config(REPO / CONFIGS[name], ["data.datasets=[unused]"])
    if cfg.encoder.name.startswith("dinov2"):
        cfg.encoder = EncoderConfig(cfg.encoder.name, dict(cfg.encoder.options, weights="random"))
    encoder = cfg.encoder.build()
    module = build_module(cfg, PolicySpec.reference(), encoder=encoder, with_encoder=True)
    opt = torch.optim.AdamW(module.model.parameters(), lr=cfg.optim.lr, weight_decay=cfg.optim.weight_decay)
    fb, fs, rb, rs = PLAN[name]
    g = torch.Generator().manual_seed(0)
    feats = lambda: batch(fb, encoder.dim, False, g)  # noqa: E731
    frames = lambda: batch(rb, encoder.dim, True, g)  # noqa: E731

    def warm_frames(one) -> None:  # the same kernels as a frames step: one encoder pass + one network step
        with torch.no_grad():
            encoder(torch.rand(1, 3, 360, 640))
        one(feats())

    feat, feat_cpu = (v * fb for v in steps_per_second(module, opt, feats, fs, lambda one: one(feats())))
    raw, raw_cpu = (v * rb for v in steps_per_second(module, opt, frames, rs, warm_frames))
    return {
        "encoder": encoder.key,
        "model": {"width": cfg.model.width, "depth": cfg.model.depth, "heads": cfg.model.heads},
        "params_trainable_M": round(sum(p.numel() for p in module.model.parameters()) / 1e6, 1),
        "features_samples_per_s": round(feat, 3),
        "features_batch": fb,
        "frames_samples_per_s": round(raw, 4),
        "frames_batch": rb,
        "speedup": round(feat / raw, 1),
        "speedup_cpu_time": round(feat_cpu / raw_cpu, 1),
    }


def run_family(name: str, n: int = 8, steps: int = 2) -> dict:
    """Training steps/s of a baseline family's loss (forward, backward, AdamW) on batches of `n`."""
    policy = family_policy(name)
    fam, net = policy.family, policy.network.train().requires_grad_(True)
    opt = torch.optim.AdamW(net.parameters(), lr=1e-4)
    g = torch.Generator().manual_seed(0)

    def one() -> None:
        opt.zero_grad(set_to_none=True)
        fam.loss(net, training_batch(fam, n, g))["loss"].backward()
        opt.step()

    one()
    w = time.perf_counter()
    for _ in range(steps):
        one()
    sps = steps / (time.perf_counter() - w)
    params = round(sum(p.numel() for p in net.parameters()) / 1e6, 1)
    out = {"params_M": params, "batch": n, "image_hw": list(fam.image_hw)}
    return {**out, "steps_per_s": round(sps, 3), "samples_per_s": round(sps * n, 2)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    ap.add_argument("--families", nargs="*", default=list(GOAL_IMAGE_FAMILIES), choices=list(GOAL_IMAGE_FAMILIES))
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    results = {}
    for name in args.configs:
        results[name] = run(name)
        print(name, results[name], flush=True)
    families = {}
    for name in args.families:
        families[name] = run_family(name)
        print(name, families[name], flush=True)
    out = {
        "bench": "train_throughput",
        "machine": f"{platform.machine()}, {torch.get_num_threads()} torch threads, no GPU"
        if not torch.cuda.is_available()
        else torch.cuda.get_device_name(),
        "goal_speedup": 100,
        "results": results,
        "families": families,
        "meets_goal": all(r["speedup"] >= 100 for r in results.values()),
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
