"""Work done, reported from wherever it is done — this process or a worker process — to one progress bar.

A long job's inner loops call `advance(n)` for each n units done (frames rendered, decoded, encoded); whoever
runs the job decides where that goes: `counting(bar.update)` for a bar in this process, or `report_to(queue)` in
a worker's initializer so a parent process can draw one bar over all its workers (`citywalker.demo.parallel`).
Without a sink, `advance` does nothing, so library code can always call it.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from typing import Any

_sink: Callable[[float], Any] | None = None


def advance(n: float = 1) -> None:
    """Report `n` more units of work done."""
    if _sink is not None:
        _sink(n)


@contextlib.contextmanager
def counting(sink: Callable[[float], Any]) -> Iterator[None]:
    """Send this process's `advance` calls to `sink` while the block runs."""
    global _sink
    old, _sink = _sink, sink
    try:
        yield
    finally:
        _sink = old


def report_to(queue: Any) -> None:
    """Send this process's `advance` calls to `queue.put` from now on (a worker process's initializer)."""
    global _sink
    _sink = queue.put
