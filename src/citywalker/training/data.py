"""Where training samples come from: datasets with a feature cache (the DataModule), or the synthetic task.

Items are dicts of tensors (agent frame x right / y forward, step units; C = context, H = horizon, 5 and 5):
- `obs_features` (C, D) float32, `future_features` (H, D) float32: cached encoder features of frames t−C+1..t and
  t+1..t+H (`features` inputs), or `frames` (C, 3, H, W) float32 RGB in [0, 1] and, when asked,
  `future_frames` (`frames` inputs, decoded through `citywalker.video`);
- `coords` (C + 1, 2): the C past positions (last = (0, 0)) and the target; `waypoints` (H, 2); `arrival` () 0/1;
- `step_length` () metres (or VO units) per step, to turn step units into metres;
- `stop` () 0/1, must stand at a red light (training items, with `SampleConfig.stop_labels`);
- stored (evaluation) items also carry `index` () int64, the sample's position in its EvalSet.

Training items draw target, arrival, input noise and the augmentations (`SampleConfig`) anew at every access from
torch's random generator (seeded per worker and epoch by PyTorch / `lightning.seed_everything`); evaluation items
are the stored `eval/<split>.npz`.

`TrainConfig.data` is the DataModule's `DataConfig`; its `features` entry is set from the run's encoder (its cache
key), so a run always reads the features of the encoder recorded in its checkpoints. `TrainConfig.synthetic`
replaces the datasets with `citywalker.training.synthetic` (smoke tests, quick demos). Both DataModules give the
run's `PolicySpec` (`policy_spec()`), resolved from what they actually serve.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Literal

import lightning as L
import numpy as np
import torch
from torch.utils.data import ConcatDataset, DataLoader
from torch.utils.data import Dataset as TorchDataset

from citywalker.config import ConfigError
from citywalker.dataset.evalset import EvalSet
from citywalker.dataset.feature_cache import resolve_feature_key
from citywalker.dataset.format import Dataset, DatasetError
from citywalker.dataset.frames import FrameReader
from citywalker.dataset.samples import SampleConfig, SampleIndex, write_eval_set
from citywalker.spec import PolicySpec, StepStats


class _Features:
    """Per-clip feature arrays (float16 [T, D], memory-mapped), opened once per process."""

    def __init__(self, dataset: Dataset, key: str):
        self.dataset, self.key = dataset, key
        self._open: dict[str, np.ndarray] = {}

    def rows(self, clip_id: str, rows: np.ndarray) -> torch.Tensor:
        arr = self._open.get(clip_id)
        if arr is None:
            arr = self._open[clip_id] = self.dataset.features(self.key, clip_id, mmap=True)
        return torch.from_numpy(np.asarray(arr[rows], dtype=np.float32))


class SampleDataset(TorchDataset):
    """Samples of one dataset: drawn anew per access from a `SampleIndex`, or stored in an `EvalSet`.

    `inputs="features"` reads the cache `features/<feature_key>/`; `inputs="frames"` decodes frames (resized to
    `frame_size` = (width, height) when given) and, with `future_frames`, the frames t+1..t+5 as well.
    """

    def __init__(
        self,
        dataset: Dataset,
        samples: SampleIndex | EvalSet,
        inputs: Literal["features", "frames"] = "features",
        feature_key: str | None = None,
        frame_size: tuple[int, int] | None = None,
        future_frames: bool = False,
    ):
        self.dataset, self.samples, self.inputs = dataset, samples, inputs
        self.future_frames = future_frames
        if inputs == "features":
            if feature_key is None:
                raise ValueError("inputs='features' needs a feature_key")
            self._src: _Features | FrameReader = _Features(dataset, feature_key)
        elif inputs == "frames":
            self._src = FrameReader(dataset, frame_size)
        else:
            raise ValueError(f"inputs must be 'features' or 'frames', got {inputs!r}")

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        if isinstance(self.samples, EvalSet):
            es = self.samples
            clip, obs_rows, fut_rows = str(es.clip_ids[i]), es.obs_rows[i], es.future_rows[i]
            item = {
                "coords": torch.as_tensor(es.coords[i], dtype=torch.float32),
                "waypoints": torch.as_tensor(es.waypoints[i], dtype=torch.float32),
                "arrival": torch.tensor(float(es.arrival[i])),
                "step_length": torch.tensor(float(es.step_length[i])),
                "index": torch.tensor(i, dtype=torch.int64),
            }
        else:
            seed = int(torch.randint(0, 2**62, (1,)).item())
            s = self.samples.draw(i, np.random.default_rng(seed), augment=True)
            clip, obs_rows, fut_rows = s.clip_id, s.obs_rows, s.future_rows
            item = {
                "coords": torch.from_numpy(s.coords),
                "waypoints": torch.from_numpy(s.waypoints),
                "arrival": torch.tensor(s.arrival),
                "step_length": torch.tensor(s.step_length),
            }
            if s.stop is not None:
                item["stop"] = torch.tensor(s.stop)
        if self.inputs == "features":
            item["obs_features"] = self._src.rows(clip, obs_rows)
            item["future_features"] = self._src.rows(clip, fut_rows)
        elif self.future_frames:
            both = self._src.rows(clip, np.concatenate([obs_rows, fut_rows]))
            item["frames"], item["future_frames"] = both[: len(obs_rows)], both[len(obs_rows) :]
        else:
            item["frames"] = self._src.rows(clip, obs_rows)
        return item


@dataclass
class DataConfig:
    """What the DataModule reads and how it batches.

    Attributes:
        datasets: dataset folders; several are mixed into one training set (e.g. walking + driving).
        features: encoder name (`efficientnet-lite0`) or full cache key under each dataset's `features/`.
        inputs: cached `features` (training) or decoded `frames` (encoder in the loop).
        frame_size: (width, height) to scale decoded frames to (frames inputs; None = source size).
        future_frames: frames inputs also decode t+1..t+5 (for the feature-hallucination target).
        train_split / val_split / test_split: clip splits of each dataset.
        eval_seed: seed of the stored val/test sets (drawn once per dataset if missing).
        batch_size / num_workers: DataLoader settings (workers also for the evaluation loaders).
        samples: window, target, arrival and noise settings (`SampleConfig`).
    """

    datasets: list[str] = field(default_factory=list)
    features: str = "efficientnet-lite0"
    inputs: Literal["features", "frames"] = "features"
    frame_size: tuple[int, int] | None = None
    future_frames: bool = False
    train_split: str = "train"
    val_split: str = "val"
    test_split: str = "test"
    eval_seed: int = 0
    batch_size: int = 32
    num_workers: int = 0
    samples: SampleConfig = field(default_factory=SampleConfig)


class CityWalkDataModule(L.LightningDataModule):
    """Training samples drawn anew every epoch over all `datasets`; val/test from stored eval sets."""

    def __init__(self, config: DataConfig):
        super().__init__()
        if not config.datasets:
            raise ValueError("DataConfig.datasets is empty: name at least one dataset folder")
        self.config = config
        self._sets: dict[str, TorchDataset | None] = {}

    def _make(self, ds: Dataset, samples: SampleIndex | EvalSet) -> SampleDataset:
        c = self.config
        key = resolve_feature_key(ds, c.features) if c.inputs == "features" else None
        return SampleDataset(ds, samples, c.inputs, key, c.frame_size, c.future_frames)

    def split_dataset(self, split: str, stored: bool) -> TorchDataset | None:
        """All datasets' samples of a split (None when no dataset has clips in it); `stored` = eval sets."""
        if split in self._sets:
            return self._sets[split]
        parts = []
        for root in self.config.datasets:
            ds = Dataset(root)
            part = self._part(ds, split, stored) if ds.records(status="ok", split=split) else None
            if part is not None:
                parts.append(part)
        out = None if not parts else parts[0] if len(parts) == 1 else ConcatDataset(parts)
        self._sets[split] = out
        return out

    def _part(self, ds: Dataset, split: str, stored: bool) -> TorchDataset | None:
        """One dataset's samples of a split (None when it has none): its stored eval set, or windows drawn anew."""
        if stored:
            path, _ = write_eval_set(ds, split, self.config.eval_seed, self.config.samples)
            return self._make(ds, EvalSet.load(path))
        index = SampleIndex.build(ds, split, self.config.samples)
        return self._make(ds, index) if len(index) else None

    def policy_spec(self) -> PolicySpec:
        """The run's `PolicySpec` from what the training split serves: the label rate (every dataset's must agree),
        the sample settings, and the step lengths of its segments (metres for simulator and expert clips, VO units
        for web clips)."""
        c, split = self.config.samples, self.config.train_split
        train = self.split_dataset(split, stored=False)
        parts = [] if train is None else train.datasets if isinstance(train, ConcatDataset) else [train]
        if not parts:
            raise DatasetError(f"no training samples in split {split!r} of {self.config.datasets}")
        rates = sorted({c.label_rate_hz or part.dataset.info.label_rate_hz for part in parts})
        if len(rates) > 1:
            raise ConfigError(
                f"the datasets {self.config.datasets} are labelled at different rates {rates} Hz; "
                "set data.samples.label_rate_hz to train on one grid"
            )
        lengths, units = {}, set()
        for part in parts:
            for tr in part.samples.tracks:
                lengths[(str(part.dataset.root), tr.clip_id, tr.segment)] = tr.step_length
                units.add("vo" if part.dataset.record(tr.clip_id).kind == "web" else "metres")
        return PolicySpec(
            label_rate_hz=float(rates[0]),
            context=c.context,
            horizon=c.horizon,
            arrived_steps=tuple(c.arrived_steps),
            target_steps=tuple(c.target_steps),
            coordinates="step",
            step_stats=StepStats.of(list(lengths.values()), units.pop() if len(units) == 1 else "mixed"),
        )

    def setup(self, stage: str | None = None) -> None:
        if stage in (None, "fit"):
            if self.split_dataset(self.config.train_split, stored=False) is None:
                split = self.config.train_split
                raise DatasetError(f"no training samples in split {split!r} of {self.config.datasets}")
            self.split_dataset(self.config.val_split, stored=True)
        if stage in (None, "validate"):
            self.split_dataset(self.config.val_split, stored=True)
        if stage in (None, "test"):
            self.split_dataset(self.config.test_split, stored=True)

    def _loader(self, data: TorchDataset | None, shuffle: bool) -> DataLoader | list:
        if data is None:
            return []
        c = self.config
        return DataLoader(
            data,
            batch_size=c.batch_size,
            shuffle=shuffle,
            num_workers=c.num_workers,
            persistent_workers=False,
            drop_last=False,
        )

    def train_dataloader(self) -> DataLoader:
        return self._loader(self.split_dataset(self.config.train_split, stored=False), shuffle=True)

    def val_dataloader(self) -> DataLoader | list:
        return self._loader(self.split_dataset(self.config.val_split, stored=True), shuffle=False)

    def test_dataloader(self) -> DataLoader | list:
        return self._loader(self.split_dataset(self.config.test_split, stored=True), shuffle=False)


@dataclass
class SyntheticConfig:
    """The synthetic task instead of datasets (see `citywalker.training.synthetic`).

    Attributes:
        train: number of training samples.
        val: number of validation samples.
        batch_size: samples per optimiser step and process.
    """

    train: int = 512
    val: int = 128
    batch_size: int = 32

    def validate(self) -> None:
        if self.batch_size < 1 or self.train < self.batch_size or self.val < 1:
            raise ConfigError(f"need batch_size ≥ 1, train ≥ batch_size, val ≥ 1; got {self}")


def data_for_encoder(data: DataConfig, encoder_name: str, encoder_key: str) -> DataConfig:
    """`data` reading the cache of this encoder; `data.features` may name the encoder, its key, or be left at
    the default — any other value is a contradiction and refused."""
    default = DataConfig().features
    if data.features not in (encoder_name, encoder_key, default):
        raise ConfigError(
            f"data.features is {data.features!r} but the run's encoder is {encoder_name!r} ({encoder_key}); "
            "set the encoder section instead (data.features follows it)"
        )
    return dataclasses.replace(data, features=encoder_key)


def build_datamodule(
    data: DataConfig,
    synthetic: SyntheticConfig | None,
    encoder_name: str,
    encoder_key: str,
    encoder_dim: int,
    seed: int,
) -> L.LightningDataModule:
    """The LightningDataModule yielding sample dicts (docs/architecture.md)."""
    if synthetic is not None:
        from citywalker.training.synthetic import SyntheticDataModule

        return SyntheticDataModule(synthetic.train, synthetic.val, encoder_dim, synthetic.batch_size, seed)
    return CityWalkDataModule(data_for_encoder(data, encoder_name, encoder_key))


__all__ = ["DataConfig", "SyntheticConfig", "build_datamodule", "data_for_encoder"]
