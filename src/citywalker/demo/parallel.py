"""Spread independent work items over a few processes (recording, encoding and trials are one core's work each).

Workers are spawned (not forked: a GL context or torch's thread pool does not survive a fork) and run one item at
a time with one torch / llvmpipe thread each, so `workers` processes use `workers` cores. With one worker the
items run in this process, which keeps tracebacks simple.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any, TypeVar

from tqdm import tqdm

T = TypeVar("T")


def _single_thread() -> None:
    os.environ["LP_NUM_THREADS"] = "1"  # llvmpipe's render threads
    os.environ["OMP_NUM_THREADS"] = "1"
    import torch

    torch.set_num_threads(1)


def map_items(
    fn: Callable[[Any], T], items: Sequence[Any], workers: int, desc: str, unit: str, progress: bool = True
) -> list[T]:
    """[fn(item) for item in items], in order, over `workers` spawned processes (`fn` must be importable)."""
    if not items:
        return []
    if workers <= 1 or len(items) == 1:
        return [fn(it) for it in tqdm(items, desc=desc, unit=unit, disable=not progress)]
    results: list[Any] = [None] * len(items)
    ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(min(workers, len(items)), mp_context=ctx, initializer=_single_thread) as pool:
        futures = {pool.submit(fn, it): i for i, it in enumerate(items)}
        with tqdm(total=len(items), desc=desc, unit=unit, disable=not progress) as bar:
            for fut in as_completed(futures):
                results[futures[fut]] = fut.result()
                bar.update(1)
    return results
