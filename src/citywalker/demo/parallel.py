"""Spread independent work items over a few processes (recording, encoding and trials are one core's work each).

Workers are spawned (not forked: a GL context or torch's thread pool does not survive a fork) and run one item at
a time with one torch / llvmpipe thread each, so `workers` processes use `workers` cores. With one worker the
items run in this process, which keeps tracebacks simple.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any, TypeVar

from tqdm import tqdm

from citywalker.progress import counting, report_to

T = TypeVar("T")


def _worker_init(queue: Any) -> None:
    os.environ["LP_NUM_THREADS"] = "1"  # llvmpipe's render threads
    os.environ["OMP_NUM_THREADS"] = "1"
    import torch

    torch.set_num_threads(1)
    if queue is not None:
        report_to(queue)


def map_items(
    fn: Callable[[Any], T],
    items: Sequence[Any],
    workers: int,
    desc: str,
    unit: str,
    progress: bool = True,
    work: Sequence[float] | None = None,
) -> list[T]:
    """[fn(item) for item in items], in order, over `workers` spawned processes (`fn` must be importable).

    The bar counts items, or — with `work`, each item's expected amount in `unit`s (e.g. frames) — what the items
    report through `citywalker.progress.advance` as they go, so a bar over a few long items moves."""
    if not items:
        return []
    total = len(items) if work is None else float(sum(work))
    with tqdm(total=total, desc=desc, unit=unit, disable=not progress) as bar:
        step = (lambda n: None) if work is not None else bar.update
        if workers <= 1 or len(items) == 1:
            with counting(bar.update if work is not None else lambda n: None):
                out = []
                for it in items:
                    out.append(fn(it))
                    step(1)
                return out
        results: list[Any] = [None] * len(items)
        ctx = mp.get_context("spawn")
        manager = ctx.Manager() if work is not None else None
        queue = manager.Queue() if manager is not None else None
        stop = threading.Event()
        drain = threading.Thread(target=_drain, args=(queue, bar, stop), daemon=True) if queue is not None else None
        if drain is not None:
            drain.start()
        try:
            n = min(workers, len(items))
            with ProcessPoolExecutor(n, mp_context=ctx, initializer=_worker_init, initargs=(queue,)) as pool:
                futures = {pool.submit(fn, it): i for i, it in enumerate(items)}
                for fut in as_completed(futures):
                    results[futures[fut]] = fut.result()
                    step(1)
        finally:
            stop.set()
            if drain is not None:
                drain.join()
            if manager is not None:
                manager.shutdown()
    return results


def _drain(queue: Any, bar: tqdm, stop: threading.Event) -> None:
    """Move the workers' reported work onto the bar until told to stop (then empty the queue)."""
    import queue as queue_errors

    while True:
        try:
            bar.update(queue.get(timeout=0.2))
        except queue_errors.Empty:
            if stop.is_set():
                return
