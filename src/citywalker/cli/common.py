"""Helpers shared by the sub-commands: help formatting with examples, and the closing summary line."""

from __future__ import annotations

import argparse
import time


def add_command(sub, name: str, help: str, example: str, description: str | None = None) -> argparse.ArgumentParser:
    """Add a sub-command whose --help ends with a usage example."""
    return sub.add_parser(
        name,
        help=help,
        description=description or help,
        epilog=f"example:\n  {example}",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )


class Stopwatch:
    """Wall time since creation, for the one-line summary every command ends with."""

    def __init__(self) -> None:
        self.t0 = time.perf_counter()

    @property
    def seconds(self) -> float:
        return time.perf_counter() - self.t0

    def __str__(self) -> str:
        s = self.seconds
        return f"{s:.1f} s" if s < 120 else f"{s / 60:.1f} min"
