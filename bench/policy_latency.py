"""Deployment latency: one policy step with a rolling cache of encoded frames vs re-encoding all 5 frames.

At the paper's configuration — DINOv2 ViT-B/14 (random weights, built from its transformers config; the
reference's torch.hub position-embedding resampling), 360×640 frames centre-cropped to 350×630, the 16 × 768
network, batch 1 — a stream of frames is fed to the policy two ways, in the same run:
- `reencode` (the reference's way): every step encodes the last 5 frames, then runs the network;
- `rolling` (citywalker's runtime): every step encodes only the newest frame, keeps the last 5 encodings, then
  runs the network on them.
Both must give the same waypoints (max |difference| reported). Steps of the two ways are interleaved so that
both see the same machine load; the speedup is given on wall time and on process CPU time. Then steps/s of
both with EfficientNet-Lite0 (224×224) and the cpu_small network (4 × 256).

`runtimes`: the rolling step of the same policy exported with `citywalker export` and run by ONNX Runtime (all
graph optimisations, the torch thread count), in fp32 and with int8 dynamic quantisation of the MatMul weights,
against torch fp32 in the same run (steps interleaved), with the max |waypoint difference| from torch. Random
weights say nothing about the accuracy of int8: `--maoe-checkpoint CKPT --maoe-data DATASET` adds the offline MAOE
of a trained model on its stored test set for torch, ONNX fp32 and ONNX int8 (frames re-encoded by each).

The baselines (GNM, ViNT, NoMaD at the reference's sizes, random weights, 360×640 frames): steps/s of one
`predict` (context frames + one goal image; NoMaD samples its 10 diffusion steps) and of one topological-map
localisation against 9 nodes, what each closed-loop plan costs (`citywalker.deploy.topomap`).

    python bench/policy_latency.py [--steps 2] [--family-steps 3] [--threads 2]
                                   [--maoe-checkpoint CKPT --maoe-data DATASET]

The last line of standard output is the JSON.
"""

from __future__ import annotations

import argparse
import json
import platform
import shutil
import tempfile
import time
from collections import deque
from pathlib import Path

import torch

from _baselines import GOAL_IMAGE_FAMILIES, family_policy
from _policy import CPU_SMALL, random_policy
from citywalker.models import EncoderConfig, ModelConfig, Policy


def _timed(fn):
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w, time.process_time() - c


def compare(policy: Policy, steps: int) -> dict:
    """Both ways over the same frames; steps interleaved so that both see the same machine load."""
    g = torch.Generator().manual_seed(0)
    frames = torch.rand(4 + steps, 3, 360, 640, generator=g)
    coords = torch.randn(1, 6, 2, generator=g)
    coords[:, 4] = 0
    wall = {"reencode": 0.0, "rolling": 0.0}
    cpu = {"reencode": 0.0, "rolling": 0.0}
    diff = 0.0
    with torch.no_grad():
        # rolling cache: filled with t−4 … t−1 once (not timed: it happens once per run), then one frame per step
        cache = deque((policy.encode(f[None, None])[0, 0] for f in frames[:4]), maxlen=5)

        def rolling_step(t: int) -> torch.Tensor:
            cache.append(policy.encode(frames[t][None, None])[0, 0])
            return policy.predict_features(torch.stack(list(cache))[None], coords)[0]

        for t in range(4, 4 + steps):
            ref, w, c = _timed(lambda t=t: policy.predict(frames[t - 4 : t + 1][None], coords)[0])  # 5 frames
            wall["reencode"], cpu["reencode"] = wall["reencode"] + w, cpu["reencode"] + c
            out, w, c = _timed(lambda t=t: rolling_step(t))
            wall["rolling"], cpu["rolling"] = wall["rolling"] + w, cpu["rolling"] + c
            diff = max(diff, (ref - out).abs().max().item())
    return {
        "encoder": policy.encoder_key,
        "reencode_ms_per_step": round(wall["reencode"] / steps * 1000, 1),
        "rolling_ms_per_step": round(wall["rolling"] / steps * 1000, 1),
        "reencode_steps_per_s": round(steps / wall["reencode"], 3),
        "rolling_steps_per_s": round(steps / wall["rolling"], 3),
        "speedup": round(wall["reencode"] / wall["rolling"], 2),
        "speedup_cpu_time": round(cpu["reencode"] / cpu["rolling"], 2),
        "max_abs_waypoint_diff": diff,
        "steps": steps,
    }


def runtimes(policy: Policy, work: Path, steps: int, frame_hw=(360, 640)) -> dict:
    """Rolling steps/s of torch fp32, ONNX Runtime fp32 and ONNX Runtime int8, interleaved, on the same frames."""
    import citywalker
    from citywalker.models import save_policy
    from citywalker.models.export import export_onnx

    ckpt = work / "policy.ckpt"
    save_policy(ckpt, policy.model, policy.config.encoder, spec=policy.spec, encoder_module=policy.encoder)
    t0 = time.perf_counter()
    export_onnx(ckpt, work / "fp32", frame=frame_hw)
    export_s = time.perf_counter() - t0
    export_onnx(ckpt, work / "int8", frame=frame_hw, quantize="int8")
    ways = {"torch_fp32": policy, "onnx_fp32": citywalker.load_policy(str(work / "fp32"))}
    ways["onnx_int8"] = citywalker.load_policy(str(work / "int8"))
    g = torch.Generator().manual_seed(0)
    frames = torch.rand(4 + steps, 3, *frame_hw, generator=g)
    coords = torch.randn(1, 6, 2, generator=g)
    coords[:, 4] = 0
    caches = {k: deque((p.encode(f[None, None])[0, 0] for f in frames[:4]), maxlen=5) for k, p in ways.items()}
    wall = dict.fromkeys(ways, 0.0)
    diff = dict.fromkeys(ways, 0.0)
    for t in range(4, 4 + steps):
        out = {}
        for k, p in ways.items():
            w0 = time.perf_counter()
            caches[k].append(p.encode(frames[t][None, None])[0, 0])
            out[k] = p.predict_features(torch.stack(list(caches[k]))[None], coords)[0]
            wall[k] += time.perf_counter() - w0
        for k in ways:
            diff[k] = max(diff[k], (out[k] - out["torch_fp32"]).abs().max().item())
    res = {k: {"steps_per_s": round(steps / wall[k], 3), "max_abs_waypoint_diff": diff[k]} for k in ways}
    for k in ways:
        res[k]["speedup_vs_torch"] = round(wall["torch_fp32"] / wall[k], 2)
    res["export_s"] = round(export_s, 1)
    return res


def maoe(checkpoint: str, data: str, work: Path, frame_hw) -> dict:
    """Offline MAOE (scenario mean and All) of a trained checkpoint: torch, ONNX fp32, ONNX int8."""
    from citywalker.evaluation.run import evaluate
    from citywalker.models.export import export_onnx

    export_onnx(checkpoint, work / "m-fp32", frame=frame_hw)
    export_onnx(checkpoint, work / "m-int8", frame=frame_hw, quantize="int8")
    methods = [("torch_fp32", checkpoint), ("onnx_fp32", work / "m-fp32"), ("onnx_int8", work / "m-int8")]
    ev = evaluate(data, methods, baselines=False, progress=False)
    return {m.name: {k: round(v.maoe, 3) for k, v in m.scores.items() if v.maoe is not None} for m in ev.methods}


def family_latency(name: str, steps: int) -> dict:
    policy = family_policy(name)
    g = torch.Generator().manual_seed(0)
    c = policy.spec.context
    frames, goal = torch.rand(1, c, 3, 360, 640, generator=g), torch.rand(1, 3, 360, 640, generator=g)
    nodes = policy.preprocess(torch.rand(9, 1, 3, 360, 640, generator=g))
    policy.predict(frames, goal, generator=g)
    w = time.perf_counter()
    for _ in range(steps):
        policy.predict(frames, goal, generator=g)
    predict = steps / (time.perf_counter() - w)
    obs = policy.preprocess(frames)
    w = time.perf_counter()
    with torch.no_grad():
        for _ in range(steps):
            policy.family.localize(policy.network, obs, nodes, 3.0, g)
    localize = steps / (time.perf_counter() - w)
    return {"predict_steps_per_s": round(predict, 2), "localize_9_nodes_steps_per_s": round(localize, 2)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2, help="timed steps at the paper's configuration")
    ap.add_argument("--lite-steps", type=int, default=10, help="timed steps with efficientnet-lite0")
    ap.add_argument("--family-steps", type=int, default=3, help="timed steps of each baseline (0 = none)")
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    ap.add_argument("--maoe-checkpoint", default=None, help="a trained checkpoint whose MAOE int8 must keep")
    ap.add_argument("--maoe-data", default=None, help="its dataset with a stored test evaluation set")
    ap.add_argument("--maoe-frame", type=int, nargs=2, default=[240, 320], help="that dataset's frame size")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="policy-latency-"))
    if args.threads:
        torch.set_num_threads(args.threads)
    paper = random_policy(
        EncoderConfig("dinov2-base", {"weights": "random", "crop": [350, 630], "pos_embed": "hub"}), ModelConfig()
    )
    res_paper = compare(paper, args.steps)
    print("paper", res_paper, flush=True)
    res_paper["runtimes"] = runtimes(paper, work / "paper", args.steps)
    print("paper runtimes", res_paper["runtimes"], flush=True)
    del paper
    lite = random_policy(EncoderConfig("efficientnet-lite0"), CPU_SMALL)
    res_lite = compare(lite, args.lite_steps)
    print("efficientnet-lite0", res_lite, flush=True)
    res_lite["runtimes"] = runtimes(lite, work / "lite", args.lite_steps)
    print("efficientnet-lite0 runtimes", res_lite["runtimes"], flush=True)
    maoe_res = None
    if args.maoe_checkpoint:
        maoe_res = maoe(args.maoe_checkpoint, args.maoe_data, work / "maoe", tuple(args.maoe_frame))
        print("maoe", maoe_res, flush=True)
    shutil.rmtree(work, ignore_errors=True)
    families = {}
    for name in GOAL_IMAGE_FAMILIES if args.family_steps > 0 else ():
        families[name] = family_latency(name, args.family_steps)
        print(name, families[name], flush=True)
    out = {
        "bench": "policy_latency",
        "machine": f"{platform.machine()}, {torch.get_num_threads()} torch threads, no GPU",
        "batch": 1,
        "frame": [360, 640],
        "goal_speedup": 4.5,
        "paper_dinov2_base": res_paper,
        "efficientnet_lite0": res_lite,
        "families": families,
        "meets_goal": res_paper["speedup"] >= 4.5 and res_paper["max_abs_waypoint_diff"] < 1e-4,
        "goal_paper_steps_per_s": 2.0,
        "goal_lite_steps_per_s": 30.0,
        "best_paper_steps_per_s": max(v["steps_per_s"] for k, v in res_paper["runtimes"].items() if k != "export_s"),
        "best_lite_steps_per_s": max(v["steps_per_s"] for k, v in res_lite["runtimes"].items() if k != "export_s"),
        "maoe": maoe_res,
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
