"""Predictions of GNM / ViNT / NoMaD on a stored evaluation set, tested with goal images as the paper did.

Each sample's goal image is the frame of its target (`EvalSet.target_rows`: the walked position the target was
taken from), its context the frames at t − (C − 1 − i) / rate, i < C (the policy's own context C; the pose row
nearest each time, the first row standing in before a clip starts). Frames come from the dataset's `pixels`
cache of the family's image size when there is one, else they are decoded (the report says which). The
policy's waypoints are in its step units and agent frame, like the set's; its first H (the set's horizon) are
scored. Its arrival logit is `arrived_steps[1] + 0.5 − distance`: arrived when it predicts the goal at most as
many label steps away as the set's arrived targets lie. The label rate must be the set's.
"""

from __future__ import annotations

import numpy as np
import torch
from tqdm import tqdm

from citywalker.config import ConfigError
from citywalker.dataset.evalset import EvalSet
from citywalker.dataset.format import Dataset, DatasetError
from citywalker.dataset.frames import FrameReader
from citywalker.evaluation.baselines import arrival_steps_of
from citywalker.models.encoders.pixels import as_images
from citywalker.trajectory import nearest_rows


def context_rows(times: np.ndarray, t: float, context: int, rate_hz: float) -> np.ndarray:
    """(context,) pose rows nearest the times t − (context − 1 − i) / rate of a clip's pose times (sorted)."""
    return nearest_rows(times, t - np.arange(context - 1, -1, -1) / rate_hz)


def check_goal_image_policy(policy, evalset: EvalSet, name: str) -> None:
    rate = evalset.info.get("label_rate_hz")
    if rate is not None and float(rate) != policy.spec.label_rate_hz:
        raise ConfigError(
            f"{name}: a {policy.spec.label_rate_hz:g} Hz policy; the set is labelled at {rate} Hz (draw one at its "
            "rate: citywalker eval-sets --set label_rate_hz=…)"
        )
    if policy.spec.horizon < evalset.horizon:
        raise ConfigError(f"{name}: predicts {policy.spec.horizon} waypoints, the set scores {evalset.horizon}")
    if evalset.target_rows is None:
        raise ConfigError(f"{name}: the evaluation set has no target rows (drawn by an older citywalker): redraw it")


def predict_goal_image(
    policy, dataset: Dataset, evalset: EvalSet, batch_size: int = 32, progress: bool = True, seed: int = 0
):
    """Waypoints (N, H, 2) step units, arrival logits (N,), and where the frames came from (module docstring)."""
    key, hw = policy.family.pixels_key, policy.family.image_hw
    try:
        dataset.features(key, str(evalset.clip_ids[0]))
        reader, source = None, f"image cache features/{key}"
    except DatasetError:
        reader, source = FrameReader(dataset, (hw[1], hw[0])), "decoded frames"
    c, rate = policy.spec.context, policy.spec.label_rate_hz
    clips = np.asarray(evalset.clip_ids).astype(str)
    times = {cl: dataset.poses(cl).t for cl in sorted(set(clips.tolist()))}
    rows = np.stack(
        [
            np.append(context_rows(times[cl], float(t), c, rate), r)
            for cl, t, r in zip(clips, evalset.t, evalset.target_rows, strict=True)
        ]
    )
    wps = np.zeros((len(evalset), evalset.horizon, 2))
    dist = np.zeros(len(evalset))
    gen = torch.Generator().manual_seed(seed)  # NoMaD's diffusion noise: the same draws every evaluation
    cache: dict[str, np.ndarray] = {}
    for s in tqdm(
        range(0, len(evalset), batch_size), desc=f"{policy.family.name} on goal images", disable=not progress
    ):
        e = min(s + batch_size, len(evalset))
        imgs = []
        for i in range(s, e):
            if reader is None:
                arr = cache.get(clips[i])
                if arr is None:
                    arr = cache[clips[i]] = dataset.features(key, clips[i], mmap=True)
                imgs.append(as_images(torch.from_numpy(np.asarray(arr[rows[i]], dtype=np.float32)), hw))
            else:
                imgs.append(reader.rows(clips[i], np.sort(rows[i]))[np.argsort(np.argsort(rows[i]))])
        x = torch.stack(imgs)
        w, d = policy.predict(x[:, :c], x[:, c], generator=gen)
        wps[s:e], dist[s:e] = w[:, : evalset.horizon].double().numpy(), d.double().numpy()
    logits = arrival_steps_of(evalset.info) + 0.5 - dist
    return wps, logits, source
