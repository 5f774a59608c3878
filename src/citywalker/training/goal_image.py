"""Training GNM, ViNT and NoMaD with our Lightning trainer on the same datasets as CityWalker.

Items (`GoalSampleDataset`, drawn by `citywalker.dataset.goal_samples`): `obs` (C, 3, h, w) and `goal` (3, h, w)
RGB in [0, 1] — from the `pixels` image cache of the family's size (`citywalker features DATA --encoder pixels
--set width=W --set height=H`, `data.inputs: features`) or decoded live (`data.inputs: frames`) —, `actions`
(H, 4) robot frame, step units, `distance` (), `action_mask` (). Training items draw the goal anew at each
access; validation items draw it from (eval_seed, index), the same every epoch.

`GoalImageLightning` applies the family's preprocessing (`stack_frames`: the policy's own, so training and
deployment see the same inputs) and the family's loss (`citywalker.models.baselines.families`), with AdamW and
the run's schedule; checkpoints record the family, its options and the run's `PolicySpec`, so
`citywalker.load_policy` reads them.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset as TorchDataset

from citywalker.dataset.format import Dataset
from citywalker.dataset.frames import FrameReader
from citywalker.dataset.goal_samples import GoalSampleConfig, draw_goal_sample
from citywalker.dataset.samples import SampleIndex
from citywalker.models.baselines.families import GoalImageFamily
from citywalker.models.baselines.policy import stack_frames
from citywalker.models.checkpoint import META_KEY, PolicyConfig, policy_meta
from citywalker.models.encoders.pixels import as_images
from citywalker.spec import PolicySpec
from citywalker.training.data import CityWalkDataModule, DataConfig, _Features
from citywalker.training.module import OptimConfig, PolicyLightning
from citywalker.training.sampling import mix_seed


class GoalSampleDataset(TorchDataset):
    """Goal-image samples of one dataset (module docstring); `stored_seed` fixes the draws (validation)."""

    def __init__(
        self,
        dataset: Dataset,
        samples: SampleIndex,
        family: GoalImageFamily,
        goal: GoalSampleConfig,
        inputs: str,
        stored_seed: int | None = None,
    ):
        self.dataset, self.samples, self.family, self.goal = dataset, samples, family, goal
        self.hw, self.stored_seed = family.image_hw, stored_seed
        if inputs == "features":
            self._src: _Features | FrameReader = _Features(dataset, family.pixels_key)
        else:
            self._src = FrameReader(dataset, (self.hw[1], self.hw[0]))

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        seed = mix_seed(self.stored_seed, 5, i) if self.stored_seed is not None else int(torch.randint(0, 2**62, (1,)))
        ti, j = (int(v) for v in self.samples.windows[i])
        s = draw_goal_sample(
            self.samples.tracks[ti], j, np.random.default_rng(seed), self.goal, self.family.context, self.family.horizon
        )
        images = self._src.rows(s.clip_id, s.rows)
        if isinstance(self._src, _Features):
            images = as_images(images, self.hw)
        return {
            "obs": images[:-1],
            "goal": images[-1],
            "actions": torch.from_numpy(s.actions),
            "distance": torch.tensor(s.distance),
            "action_mask": torch.tensor(s.action_mask),
        }


class GoalImageDataModule(CityWalkDataModule):
    """`CityWalkDataModule`'s datasets, splits and batching, serving goal-image samples of `family`."""

    def __init__(self, config: DataConfig, family: GoalImageFamily, goal: GoalSampleConfig):
        self.family, self.goal = family, goal
        super().__init__(config)

    def _index_config(self):
        import dataclasses

        # windows need only the horizon after t: the goal is drawn from what the track has left
        s = self.config.samples
        return dataclasses.replace(
            s,
            context=self.family.context,
            horizon=self.family.horizon,
            arrived_steps=(1, 1),
            target_steps=(2, max(2, self.goal.distance_steps[1])),
        )

    def _part(self, ds: Dataset, split: str, stored: bool) -> TorchDataset | None:
        index = SampleIndex.build(ds, split, self._index_config())
        if not len(index):
            return None
        seed = self.config.eval_seed if stored else None
        return GoalSampleDataset(ds, index, self.family, self.goal, self.config.inputs, seed)

    def policy_spec(self) -> PolicySpec:
        """The family's spec at the data's label rate, with its goal ranges and the data's step lengths."""
        base = super().policy_spec()
        return self.family.spec(
            base.label_rate_hz, self.goal.distance_steps, (0, min(3, self.goal.distance_steps[1])), base.step_stats
        )


class GoalImageLightning(PolicyLightning):
    """Trains a GNM / ViNT / NoMaD network (`model`, the reference's names) with its family's loss."""

    def __init__(
        self,
        family: GoalImageFamily,
        spec: PolicySpec,
        optim: OptimConfig | None = None,
        seed: int = 0,
        training_config: dict[str, Any] | None = None,
    ):
        super().__init__()
        self.family, self.spec = family, spec
        self.model = family.build_network()
        self.optim_cfg = optim or OptimConfig()
        self.seed, self.training_config = seed, training_config

    def _step(self, batch: dict[str, torch.Tensor], stage: str) -> dict[str, torch.Tensor]:
        hw = self.family.image_hw
        inputs = dict(batch, obs=stack_frames(batch["obs"], hw), goal=stack_frames(batch["goal"][:, None], hw))
        terms = {"total" if k == "loss" else k: v for k, v in self.family.loss(self.model, inputs).items()}
        self._log_terms(terms, stage, batch["obs"].shape[0])
        return terms

    def validation_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> None:
        torch.manual_seed(mix_seed(self.seed, 4, batch_idx))  # the same diffusion noise and goal masks every epoch
        self._step(batch, "val")

    def policy_config(self) -> PolicyConfig:
        from citywalker.config import git_revision, to_dict

        return PolicyConfig(
            spec=self.spec,
            family=self.family.name,
            network=to_dict(self.family.cfg),
            training=self.training_config,
            source="train",
            git_revision=git_revision(),
        )

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        checkpoint[META_KEY] = policy_meta(self.policy_config())
