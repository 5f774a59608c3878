"""What the sub-commands share: help formatting with examples, option groups that several commands take, passing
parsed options on as keyword arguments, and the closing summary line."""

from __future__ import annotations

import argparse
import time
from typing import Any


def add_command(sub, name: str, help: str, example: str, description: str | None = None) -> argparse.ArgumentParser:
    """Add a sub-command whose --help ends with a usage example.

    The one-line `help` is shown in the parent's --help, where argparse %-formats it: a literal "%" is escaped.
    """
    return sub.add_parser(
        name,
        help=help.replace("%", "%%"),
        description=description or help,
        epilog=f"example:\n  {example}",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )


def pick(args: argparse.Namespace, *names: str, **renamed: str) -> dict[str, Any]:
    """Parsed options as keyword arguments: each of `names` under its own name, each `keyword="option"` renamed.

    For commands whose options are the fields of the job or config they build, e.g.
    `WalkJob(**pick(args, "out", "hours"))` or `GpsServer(**pick(args, "port", log_path="log"))`.
    """
    return {**{n: getattr(args, n) for n in names}, **{k: getattr(args, v) for k, v in renamed.items()}}


def add_config_options(p: argparse.ArgumentParser, config_help: str) -> None:
    """`--config YAML` and repeatable `--set KEY=VALUE` (into `args.overrides`), for
    `citywalker.config.load_config(cls, args.config, args.overrides)`."""
    p.add_argument("--config", default=None, help=config_help)
    p.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE", help="override a config field"
    )


def add_threads_option(p: argparse.ArgumentParser) -> None:
    """`--threads N`: torch CPU threads of the command, applied by `set_threads`."""
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads (0 = torch's default)")


def set_threads(args: argparse.Namespace) -> None:
    """Apply `--threads` (0 leaves torch's default; torch is imported only when it is set)."""
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)


def add_eval_set_options(p: argparse.ArgumentParser) -> None:
    """`--split` and `--seed`: which stored evaluation set a command reads, and the seed that draws a missing one."""
    p.add_argument("--split", default="test", help="which evaluation set (default: test)")
    p.add_argument("--seed", type=int, default=0, help="seed to draw the evaluation set with, if it is not stored yet")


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
