"""The `citywalker` command: one sub-command per module in this package, each thin (parse → call → summarise).

Each module listed in COMMANDS defines `register(subparsers)` that adds its parser and sets `func(args) -> int`.
Modules are imported only to build the parser, so `citywalker --help` stays quick.

A user error (`citywalker.errors.CitywalkerError`: a missing or malformed file, a refused config or checkpoint, a
package that is not installed) prints one line, `citywalker <command>: <message>`, and exits 2; `--debug` shows
its traceback too. Any other exception is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import traceback

from citywalker import __version__
from citywalker.errors import CitywalkerError

# module name → imported lazily; each registers one or more sub-commands
COMMANDS = [
    "label",  # label, vo-eval
    "sim",  # sim record-walks | record-expert
    "features",
    "train",  # train, finetune
    "import_checkpoint",
    "export",
    "import_bag",
    "scenarios",
    "eval",
    "serve_gps",
    "closed_loop",
    "ros_node",
    "view",
    "demo",
    "experiment",
    "bench",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="citywalker",
        description="Learn urban navigation from city-walking videos. Run `citywalker COMMAND --help` for details.",
    )
    parser.add_argument("--version", action="version", version=f"citywalker {__version__}")
    parser.add_argument("--debug", action="store_true", help="show the traceback of user errors too")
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
    except CitywalkerError as e:
        if args.debug:
            traceback.print_exc()
        message = " ".join(str(e).split()) or type(e).__name__
        print(f"citywalker {args.command}: {message}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
