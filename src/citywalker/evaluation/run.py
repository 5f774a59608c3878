"""The evaluation harness: predictions of checkpoints and baselines on a stored evaluation set, scored per scenario.

Predictions are made from the feature cache (`features/<encoder key>/<clip>.npy`) when it holds the policy's
encoder, else from the frames (decoded once per distinct time, encoded by the policy's own encoder and rounded to
float16 like the cache). Both paths give the policy the same inputs; the report says which one ran. All arrays are
in step units until scoring, which turns them into metres with each sample's step length.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from citywalker.config import ConfigError
from citywalker.dataset.evalset import EvalSet, eval_set_path
from citywalker.dataset.format import Dataset, DatasetError
from citywalker.evaluation.baselines import BASELINES, arrival_steps_of
from citywalker.evaluation.metrics import ScoreRecord, score
from citywalker.evaluation.scenarios import label_scenarios, scenario_description


@dataclass
class MethodResult:
    """One method's predictions (step units) and scores. `kind`: checkpoint | baseline."""

    name: str
    kind: str
    waypoints: np.ndarray  # (N, 5, 2) step units, agent frame
    arrival_logits: np.ndarray  # (N,)
    scores: dict[str, ScoreRecord]
    about: dict[str, Any] = field(default_factory=dict)


@dataclass
class Evaluation:
    """Everything a report needs: the samples, their flags and how they were made, and every method's results."""

    dataset: Dataset
    split: str
    evalset: EvalSet
    flags: np.ndarray  # (N, 6) bool
    scenarios: dict[str, Any]  # labeller, limits, labelled / unlabelled scenarios, thresholds
    min_dist: float
    methods: list[MethodResult]


def load_or_build_eval_set(dataset: Dataset, split: str, seed: int = 0) -> tuple[EvalSet, bool]:
    """The stored `eval/<split>.npz`, or one drawn now with `seed` and stored (True when built)."""
    path = eval_set_path(dataset.root, split)
    if path.exists():
        return EvalSet.load(path), False
    from citywalker.dataset.samples import build_eval_set

    evalset = build_eval_set(dataset, split, seed)
    evalset.save(path)
    return evalset, True


def _features_from_cache(dataset: Dataset, evalset: EvalSet, key: str) -> np.ndarray | None:
    clips = np.asarray(evalset.clip_ids).astype(str)
    try:
        caches = {c: dataset.features(key, c) for c in sorted(set(clips.tolist()))}
    except DatasetError:
        return None
    out = None
    for c, feats in caches.items():
        idx = np.flatnonzero(clips == c)
        rows = evalset.obs_rows[idx]
        if rows.max(initial=0) >= len(feats):
            raise DatasetError(
                f"{dataset.root}/features/{key}/{c}.npy: {len(feats)} rows, samples need row {rows.max()}"
            )
        block = np.asarray(feats[rows.reshape(-1)], dtype=np.float32).reshape(len(idx), rows.shape[1], -1)
        if out is None:
            out = np.zeros((len(evalset), rows.shape[1], block.shape[-1]), dtype=np.float32)
        out[idx] = block
    return out


def _features_from_frames(dataset: Dataset, evalset: EvalSet, policy, progress: bool, batch: int = 16) -> np.ndarray:
    import torch

    from citywalker.video import read_frames_at

    clips = np.asarray(evalset.clip_ids).astype(str)
    out = np.zeros((len(evalset), evalset.obs_times.shape[1], policy.encoder.dim), dtype=np.float32)
    bar = tqdm(total=len(evalset), desc="encoding frames", unit="sample", disable=not progress)
    for c in sorted(set(clips.tolist())):
        idx = np.flatnonzero(clips == c)
        times = np.unique(evalset.obs_times[idx])
        feats = np.zeros((len(times), policy.encoder.dim), dtype=np.float32)
        frames: list[np.ndarray] = []
        done = 0
        for _, frame in read_frames_at(dataset.source_path(c), times.tolist()):
            frames.append(frame)
            if len(frames) == batch:
                feats[done : done + batch] = _encode(policy, frames, torch)
                done += batch
                frames = []
        if frames:
            feats[done : done + len(frames)] = _encode(policy, frames, torch)
        out[idx] = feats[np.searchsorted(times, evalset.obs_times[idx])]
        bar.update(len(idx))
    bar.close()
    return out


def _encode(policy, frames: list[np.ndarray], torch) -> np.ndarray:
    x = torch.from_numpy(np.stack(frames)).permute(0, 3, 1, 2).float() / 255.0
    with torch.no_grad():
        f = policy.encoder(x.to(policy.device)).cpu().numpy()
    return f.astype(np.float16).astype(np.float32)  # the feature cache's precision


def predict_checkpoint(
    policy, dataset: Dataset, evalset: EvalSet, batch_size: int = 64, progress: bool = True
) -> tuple[np.ndarray, np.ndarray, str]:
    """A policy's waypoints (N, 5, 2) step units and arrival logits (N,), and where its features came from."""
    import torch

    feats = _features_from_cache(dataset, evalset, policy.encoder_key)
    source = f"feature cache features/{policy.encoder_key}"
    if feats is None:
        feats = _features_from_frames(dataset, evalset, policy, progress)
        source = f"frames encoded by {policy.encoder_key}"
    wps = np.zeros((len(evalset), evalset.horizon, 2), dtype=np.float64)
    logits = np.zeros(len(evalset), dtype=np.float64)
    coords = np.asarray(evalset.coords, dtype=np.float32)
    for s in range(0, len(evalset), batch_size):
        e = min(s + batch_size, len(evalset))
        w, a = policy.predict_features(torch.from_numpy(feats[s:e]), torch.from_numpy(coords[s:e]))
        wps[s:e] = w.cpu().double().numpy()
        logits[s:e] = a.cpu().double().numpy().reshape(-1)
    return wps, logits, source


def _scored(evalset: EvalSet, flags: np.ndarray, wps: np.ndarray, logits: np.ndarray, min_dist: float):
    return score(evalset.metres(wps), evalset.metres(evalset.waypoints), logits, evalset.arrival, flags, min_dist)


def check_spec(spec, evalset: EvalSet, name: str) -> None:
    """Refuse a policy whose label rate, context or horizon differ from the evaluation set's samples: its inputs
    would mean other things than it was trained on."""
    rate = evalset.info.get("label_rate_hz")
    theirs = {"label_rate_hz": rate, "context": evalset.context, "horizon": evalset.horizon}
    mine = {"label_rate_hz": spec.label_rate_hz, "context": spec.context, "horizon": spec.horizon}
    bad = [f"{k} {mine[k]} (set: {theirs[k]})" for k in mine if theirs[k] is not None and float(theirs[k]) != mine[k]]
    if bad:
        raise ConfigError(
            f"{name}: trained with {', '.join(bad)}; draw an evaluation set with the checkpoint's settings "
            "(citywalker eval-sets --set label_rate_hz=…)"
        )


def evaluate(
    data: str | Path,
    checkpoints: list[tuple[str, str | Path]],
    split: str = "test",
    min_dist: float = 1.0,
    baselines: bool = True,
    batch_size: int = 64,
    seed: int = 0,
    progress: bool = True,
) -> Evaluation:
    """Score each (name, checkpoint path) and the baselines on `<data>/eval/<split>.npz` (drawn with `seed` if
    missing). Samples never labelled by `citywalker scenarios` get the geometric scenarios only."""
    from citywalker.models.policy import load_policy

    dataset = Dataset(data)
    evalset, _ = load_or_build_eval_set(dataset, split, seed)
    if evalset.flags is not None:
        flags, about = np.asarray(evalset.flags, dtype=bool), scenario_description(evalset)
    else:
        flags, about = label_scenarios(evalset, progress=False)
    methods: list[MethodResult] = []
    names = [n for n, _ in checkpoints]
    if len(set(names)) != len(names):
        raise ConfigError(f"method names must be unique, got {names}")
    for name, path in checkpoints:
        if name in BASELINES:
            raise ConfigError(f"method name {name!r} is taken by a baseline; choose another (name=path)")
        policy = load_policy(str(path))
        if policy.spec.goal == "image":
            from citywalker.evaluation.goal_image import check_goal_image_policy, predict_goal_image

            check_goal_image_policy(policy, evalset, str(path))
            wps, logits, source = predict_goal_image(policy, dataset, evalset, progress=progress, seed=seed)
        else:
            check_spec(policy.spec, evalset, str(path))
            wps, logits, source = predict_checkpoint(policy, dataset, evalset, batch_size, progress)
        cfg = policy.config
        methods.append(
            MethodResult(
                name,
                "checkpoint",
                wps,
                logits,
                _scored(evalset, flags, wps, logits, min_dist),
                {
                    "checkpoint": str(path),
                    "weights": cfg.source,
                    "family": cfg.family,
                    "encoder": cfg.encoder.name if cfg.family == "citywalker" else "its own (raw images)",
                    "encoder_key": cfg.encoder_key,
                    "checkpoint_git_revision": cfg.git_revision,
                    "inputs": source,
                },
            )
        )
    if baselines:
        horizon = arrival_steps_of(evalset.info)
        for name, (fn, text) in BASELINES.items():
            wps, logits = fn(evalset.coords, horizon, evalset.horizon)
            methods.append(
                MethodResult(
                    name,
                    "baseline",
                    wps,
                    logits,
                    _scored(evalset, flags, wps, logits, min_dist),
                    {"baseline": text, "arrival": f"target within {horizon:g} steps at its own pace"},
                )
            )
    if not methods:
        raise ConfigError("nothing to evaluate: give a checkpoint or keep the baselines")
    return Evaluation(dataset, split, evalset, flags, about, min_dist, methods)
