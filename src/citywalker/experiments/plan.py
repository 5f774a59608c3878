"""What an experiment runs: the shared data, and the points — one zero-shot model each — that differ in one thing.

Kinds (the paper's questions, §4.3 and its appendix):
- `scale`: hours of web video (`hours`, nested: a larger amount holds the smaller ones' videos) × trainer seeds;
- `mix`: walking only, driving only, both (half each) at one amount;
- `size`: transformer width × depth at one amount;
- `ablation`: one change each at one amount (`ABLATIONS`), beside the unchanged baseline row.

Every point trains with the same number of epochs (`base.train.pretrain_epochs`): the paper trains 10 epochs at
every data size, so each sample is seen equally often and a larger amount also means more optimiser steps. Early
stopping on the videos' own validation split was the alternative; it measures fit to noisy VO labels, not
navigation, so it is not used.

The data (`base`: the demo's plan, with the recording sized to the experiment) is recorded, labelled and encoded
once; each point reads a view of it (`citywalker.experiments.data`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Literal

from citywalker.config import ConfigError
from citywalker.demo.plan import DemoPlan, preset

KINDS = ("scale", "mix", "size", "ablation")
MIXES = ("walk", "drive", "both")

# name → (what changes, plan overrides as dotted TrainPlan / sample fields): one row each of the ablation table
ABLATIONS: dict[str, tuple[str, dict[str, Any]]] = {
    "no-feature-loss": ("feature hallucination loss off", {"loss.feature": 0.0}),
    "no-orientation-loss": ("orientation loss off", {"loss.orientation": 0.0}),
    "arrival-7": ("arrived when the target is ≤ 7 steps ahead (not 10)", {"samples.arrived_steps": (5, 7)}),
    "context-3": ("3 context frames (not 5)", {"samples.context": 3}),
    "context-8": ("8 context frames (not 5)", {"samples.context": 8}),
    "no-rotations": ("no heading rotations in pre-training", {"samples.heading_aug_prob": 0.0}),
    "target-noise": ("target noise σ 1 step in pre-training", {"samples.target_noise_std": 1.0}),
    # the same clips, frames and features with the simulator's true poses as labels: what label noise costs
    "true-labels": ("the recording's true poses as labels instead of VO's", {}),
}
TRUE_LABELS = "true-labels"


@dataclass(frozen=True)
class Point:
    """One trained model of an experiment and what sets it apart.

    Attributes:
        name: folder name under `points/` (unique in the experiment).
        hours: hours of web video it is pre-trained on.
        mix: which videos: walking, driving, or both (half each).
        seed: trainer seed (weights, data order, dropout).
        width / depth: transformer size (heads and feed-forward follow: width / 32 heads, 4 × width).
        ablation: a name in ABLATIONS, or "" for none.
    """

    name: str
    hours: float
    mix: str
    seed: int
    width: int
    depth: int
    ablation: str = ""

    @property
    def overrides(self) -> dict[str, Any]:
        return ABLATIONS[self.ablation][1] if self.ablation else {}

    @property
    def context(self) -> int | None:
        """The context the point trains with, when its ablation changes it."""
        return self.overrides.get("samples.context")


@dataclass
class ExperimentPlan:
    """Every setting of one experiment (saved as `<out>/experiment.yaml`; a re-run must ask for the same).

    Attributes:
        kind: `scale`, `mix`, `size` or `ablation`.
        hours: amounts of web video (scale: each a point; other kinds: the first is the fixed amount).
        mix: the videos of `scale`, `size` and `ablation` points: walk, drive or both.
        seeds: trainer seeds of every point (the spread over them is reported).
        sizes: (width, depth) pairs of `size`.
        ablations: names in ABLATIONS for `ablation` (the unchanged baseline is always added).
        finetune: also fine-tune each point on the expert runs.
        closed_loop: also drive each point in the simulator (its GPS levels, the floor once).
        base: the demo plan the data and the training settings come from.
        engine: `local` (trainings as processes, `base.workers` at a time) or `ray` (one Ray task each).
        data_dir: the data of another experiment to train on ("" = record this experiment's own, `<out>/data`):
            its recording must hold every point's videos.
    """

    kind: Literal["scale", "mix", "size", "ablation"] = "scale"
    hours: tuple[float, ...] = (0.25, 0.5, 1.0, 2.0)
    mix: Literal["walk", "drive", "both"] = "walk"
    seeds: tuple[int, ...] = (0, 1)
    sizes: tuple[tuple[int, int], ...] = ((64, 2), (128, 4), (256, 4), (512, 8))
    ablations: tuple[str, ...] = tuple(ABLATIONS)
    finetune: bool = False
    closed_loop: bool = True
    base: DemoPlan = field(default_factory=lambda: preset("small"))
    engine: Literal["local", "ray"] = "local"
    data_dir: str = ""

    def validate(self) -> None:
        if not self.hours or min(self.hours) <= 0:
            raise ConfigError("hours must be positive amounts")
        if not self.seeds:
            raise ConfigError("give at least one seed")
        bad = [a for a in self.ablations if a not in ABLATIONS]
        if bad:
            raise ConfigError(f"unknown ablation(s) {bad}; known: {', '.join(ABLATIONS)}")
        if any(w < 32 or w % 32 or d < 1 for w, d in self.sizes):
            raise ConfigError("sizes must be (width, depth) with width a multiple of 32 and depth ≥ 1")

    @property
    def amount(self) -> float:
        """The fixed amount of the kinds that vary something else."""
        return self.hours[0]

    def recording(self) -> tuple[float, float]:
        """(hours, driving fraction) of web video to record so that every point's videos exist."""
        if self.kind == "mix":
            return 2 * self.amount, 0.5
        hours = max(self.hours) if self.kind == "scale" else self.amount
        fraction = {"walk": 0.0, "drive": 1.0, "both": 0.5}[self.mix]
        return hours, fraction

    def data_plan(self) -> DemoPlan:
        """The demo plan that records, labels and encodes the shared data."""
        hours, fraction = self.recording()
        video = dataclasses.replace(self.base.video, hours=hours, driving_fraction=fraction)
        return dataclasses.replace(self.base, video=video)

    def points(self) -> list[Point]:
        t = self.base.train
        out = []
        for seed in self.seeds:
            if self.kind == "scale":
                out += [Point(f"h{h:g}-s{seed}", h, self.mix, seed, t.width, t.depth) for h in self.hours]
            elif self.kind == "mix":
                out += [Point(f"{m}-s{seed}", self.amount, m, seed, t.width, t.depth) for m in MIXES]
            elif self.kind == "size":
                out += [Point(f"w{w}xd{d}-s{seed}", self.amount, self.mix, seed, w, d) for w, d in self.sizes]
            else:
                rows = ["", *self.ablations]
                out += [
                    Point(f"{a or 'baseline'}-s{seed}", self.amount, self.mix, seed, t.width, t.depth, a) for a in rows
                ]
        return out


def videos_for(hours: float, mix: str, durations: dict[str, float]) -> list[str]:
    """The stems a point trains on: from the recorded videos (stem → seconds, stems `walk_…` / `drive_…` in
    recording order), the first walking (or driving) ones until `hours` are covered; `both`: half the hours each."""

    def first(kind: str, seconds: float) -> list[str]:
        picked, total = [], 0.0
        for stem in sorted(s for s in durations if s.startswith(kind + "_")):
            if total >= seconds - 1e-6:
                break
            picked.append(stem)
            total += durations[stem]
        if total < seconds - 1e-6:
            raise ConfigError(f"only {total / 3600:.3g} h of {kind} video recorded; {seconds / 3600:.3g} h asked")
        return picked

    need = hours * 3600.0
    if mix == "both":
        return first("walk", need / 2) + first("drive", need / 2)
    return first(mix, need)


def heads_for(width: int) -> int:
    """Attention heads of a width: 32 channels per head, 2 at least."""
    return max(2, width // 32)


__all__ = ["ABLATIONS", "KINDS", "MIXES", "ExperimentPlan", "Point", "heads_for", "videos_for"]
