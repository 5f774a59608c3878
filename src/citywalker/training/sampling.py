"""Resumable, seeded data order: the training loader's shuffle is a function of (seed, epoch) only.

Lightning draws the first batch of a (resumed) epoch before any epoch hook runs, so reseeding the global RNG in a
hook cannot fix the order, and it does not restore loader state when resuming from an epoch-end checkpoint.
Instead `ResumableLoader` counts its epochs and shuffles with a permutation drawn from (seed, epoch), split
between DDP ranks; `SeededData` wraps any LightningDataModule, rebuilds its training loader that way, and keeps
the epoch count in the datamodule state that Lightning saves in every checkpoint and restores first — so a
resumed run sees the batches the uninterrupted run would have seen. Items that draw randomness (training samples
draw target, arrival and noise anew) draw it from torch's generator seeded by (seed, epoch, index), in the main
process or a worker alike, so their content is reproducible too.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import lightning as L
import torch
from torch.utils.data import DataLoader, Dataset, Sampler


def mix_seed(*parts: int) -> int:
    """A deterministic 63-bit seed from integers (seed, purpose, counter, …)."""
    h = 0
    for p in parts:
        h = (h * 1_000_003 + int(p)) % (2**63 - 1)
    return h


class EpochPermutation(Sampler[int]):
    """Indices of this rank's share of a permutation of range(n) drawn from (seed, epoch).

    Ranks take every world_size-th index (rank r: perm[r], perm[r + W], …), so with per-process batch b the W
    ranks' k-th batches together are exactly the k-th batch of size W·b of a single process.
    """

    def __init__(self, n: int, seed: int, rank: int = 0, world_size: int = 1):
        self.n, self.seed, self.rank, self.world_size, self.epoch = n, seed, rank, world_size, 0

    def __iter__(self) -> Iterator[int]:
        g = torch.Generator().manual_seed(mix_seed(self.seed, 1, self.epoch))
        perm = torch.randperm(self.n, generator=g)
        per_rank = self.n // self.world_size  # equal shares, so every rank runs the same number of steps
        return iter(perm[self.rank : per_rank * self.world_size : self.world_size].tolist())

    def __len__(self) -> int:
        return self.n // self.world_size


class EpochSeededItems(Dataset):
    """`inner[i]` drawn with torch's global generator seeded from (seed, epoch, i), restored afterwards."""

    def __init__(self, inner: Dataset, seed: int):
        self.inner, self.seed, self.epoch = inner, seed, 0

    def __len__(self) -> int:
        return len(self.inner)

    def __getitem__(self, i: int):
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(mix_seed(self.seed, 5, self.epoch, i))
            return self.inner[i]


class ResumableLoader(DataLoader):
    """A shuffling DataLoader whose order and worker seeds depend only on (seed, epoch); stateful for resume."""

    def __init__(self, dataset, *, seed: int, rank: int = 0, world_size: int = 1, epoch: int = 0, **kwargs: Any):
        self._order = EpochPermutation(len(dataset), seed, rank, world_size)
        self._items = EpochSeededItems(dataset, seed)
        self._seed = seed
        self.epochs = epoch  # epochs started so far: the next iteration uses this epoch's order
        kwargs["persistent_workers"] = False  # workers must be restarted to see the new epoch
        super().__init__(self._items, sampler=self._order, **kwargs)

    def __iter__(self):
        self._order.epoch = self._items.epoch = self.epochs
        self.generator = torch.Generator().manual_seed(mix_seed(self._seed, 2, self.epochs))  # worker seeds
        self.epochs += 1
        return super().__iter__()


class SeededData(L.LightningDataModule):
    """Wraps a datamodule: its training loader is rebuilt as a `ResumableLoader` (sharded over DDP ranks)."""

    def __init__(self, inner: L.LightningDataModule, seed: int):
        super().__init__()
        self.inner, self.seed = inner, seed
        self._start_epoch = 0
        self._loader: ResumableLoader | None = None

    def prepare_data(self) -> None:
        self.inner.prepare_data()

    def setup(self, stage: str) -> None:
        self.inner.trainer = self.trainer
        self.inner.setup(stage)

    def train_dataloader(self) -> DataLoader:
        dl = self.inner.train_dataloader()
        t = self.trainer
        self._loader = ResumableLoader(
            dl.dataset,
            seed=self.seed,
            epoch=self._start_epoch,
            rank=t.global_rank if t else 0,
            world_size=t.world_size if t else 1,
            batch_size=dl.batch_size,
            drop_last=dl.drop_last,
            num_workers=dl.num_workers,
            collate_fn=dl.collate_fn,
            pin_memory=dl.pin_memory,
            worker_init_fn=dl.worker_init_fn,
        )
        return self._loader

    def val_dataloader(self):
        return self.inner.val_dataloader()

    def state_dict(self) -> dict[str, Any]:
        epochs = self._loader.epochs if self._loader is not None else self._start_epoch
        return {"epochs": epochs, "inner": self.inner.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self._start_epoch = int(state["epochs"])
        self.inner.load_state_dict(state["inner"])
