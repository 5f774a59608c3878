"""`citywalker export CKPT --format onnx --out DIR`: the policy as ONNX graphs for ONNX Runtime and other runtimes."""

from __future__ import annotations

import argparse
from pathlib import Path

from citywalker.cli.common import Stopwatch, add_command


def register(sub) -> None:
    from citywalker.models.export import DEFAULT_FRAME, OPSET, PRECISIONS

    p = add_command(
        sub,
        "export",
        help=f"export a policy checkpoint as ONNX (encoder + network, opset {OPSET}, dynamic batch)",
        example="citywalker export runs/best.ckpt --format onnx --out best-onnx/ --quantize int8",
        description="Writes encoder.onnx and policy.onnx with their preprocessing and the checkpoint's spec in "
        "citywalker-onnx.json; `citywalker.load_policy(DIR)` (and every command taking --checkpoint) runs the "
        "folder with ONNX Runtime.",
    )
    p.add_argument("checkpoint", type=Path, help="the policy checkpoint")
    p.add_argument("--format", choices=("onnx",), default="onnx", help="export format")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument(
        "--frame",
        type=int,
        nargs=2,
        default=list(DEFAULT_FRAME),
        metavar=("HEIGHT", "WIDTH"),
        help="camera frame size the policy will see (fixes the encoder's input with its crop and resize)",
    )
    p.add_argument("--quantize", choices=PRECISIONS, default="fp32", help="int8: dynamic quantisation of the weights")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from citywalker.models.export import export_onnx

    watch = Stopwatch()
    m = export_onnx(args.checkpoint, args.out, frame=tuple(args.frame), quantize=args.quantize)
    h, w = m["input_size"]
    print(
        f"export: {args.checkpoint} → {args.out} ({m['precision']}, opset {m['opset']}, encoder input {h}×{w} for "
        f"{m['frame'][0]}×{m['frame'][1]} frames) in {watch}"
    )
    return 0
