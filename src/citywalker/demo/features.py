"""Stage 3: the feature cache of the frozen encoder (efficientnet-lite0-mid by default), for the label-rate web
dataset and the expert datasets.

Only the frames that samples use are encoded: the web videos' VO poses were thinned to the label rate first and
the expert runs are recorded at it, so every cached row is one a sample reads. Clips are shared out over
`plan.workers` processes (one thread each: on a shared 2-core machine one torch thread per core was the fastest).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from citywalker.demo.parallel import map_items
from citywalker.demo.runner import Context, argv


def _encode_chunk(item: tuple[str, str, list[str] | None, str]) -> dict[str, Any]:
    from citywalker.features import cache_features

    root, encoder, clips, engine = item
    s = cache_features(root, encoder, clips=clips, engine=engine, progress=False)
    return {"key": s.key, "frames": s.frames, "encode_seconds": s.encode_seconds, "failed": s.failed}


def chunks(sizes: dict[str, int], n: int) -> list[list[str]]:
    """Clip ids shared out into ≤ n lists of about equal total size (largest first, each to the lightest list)."""
    out: list[list[str]] = [[] for _ in range(max(1, n))]
    load = [0] * len(out)
    for cid in sorted(sizes, key=lambda c: (-sizes[c], c)):
        i = load.index(min(load))
        out[i].append(cid)
        load[i] += sizes[cid]
    return [c for c in out if c]


def roots(ctx: Context) -> tuple[Path, ...]:
    from citywalker.demo.record import expert_roots

    return (ctx.layout.web_labels, *expert_roots(ctx))


def cache_all(ctx: Context) -> dict[str, Any]:
    from citywalker.dataset.format import Dataset

    enc = ctx.plan.train.encoder
    if ctx.plan.engine == "ray":  # one Ray task per clip, wherever the cluster runs them
        results = [_encode_chunk((str(root), enc, None, "ray")) for root in roots(ctx)]
    else:
        items = []
        for root in roots(ctx):
            ds = Dataset(root)
            sizes = {r.id: len(ds.poses(r.id)) for r in ds.records(status="ok")}
            items += [(str(root), enc, c, "local") for c in chunks(sizes, ctx.plan.workers)]
        results = map_items(_encode_chunk, items, ctx.plan.workers, "features", "chunk", ctx.progress)
    failed = {cid: err for r in results for cid, err in r["failed"].items()}
    if failed:
        raise RuntimeError(f"features: {len(failed)} clips failed: {failed}")
    frames = sum(r["frames"] for r in results)
    busy = sum(r["encode_seconds"] for r in results)
    fps = frames / busy if busy > 0 else 0.0
    return {
        "encoder": enc,
        "key": results[0]["key"] if results else None,
        "frames": frames,
        "frames_per_s_per_process": round(fps, 1),
        "line": f"{frames} frames encoded with {enc} ({fps:.1f} frames/s per process, {ctx.plan.workers} processes)",
    }


def cache_commands(ctx: Context) -> list[list[str]]:
    enc = ctx.plan.train.encoder
    return [argv("citywalker features", root, encoder=enc) for root in roots(ctx)]
