"""The `citywalker` command: one sub-command per module in this package, each thin (parse → call → summarise).

Each module listed in COMMANDS defines `register(subparsers)` that adds its parser and sets `func(args) -> int`.
Modules are imported only to build the parser, so `citywalker --help` stays quick.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from citywalker import __version__

# module name → imported lazily; each registers one or more sub-commands
COMMANDS = [
    "label",  # label, vo-eval
    "sim",  # sim record-walks | record-expert
    "features",
    "train",  # train, finetune
    "import_checkpoint",
    "scenarios",
    "eval",
    "serve_gps",
    "closed_loop",
    "demo",
    "bench",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="citywalker",
        description="Learn urban navigation from city-walking videos. Run `citywalker COMMAND --help` for details.",
    )
    parser.add_argument("--version", action="version", version=f"citywalker {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"citywalker.cli.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted; finished work is kept, re-run the same command to resume", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
