"""The one error type for user mistakes and unusable inputs: `CitywalkerError`.

Every error the package raises because of what a user gave it (a missing or malformed file, a refused config, a
checkpoint that cannot be used, an optional package that is not installed) is a `CitywalkerError`, and its
message names the file or setting and the problem in one line. The command line prints
`citywalker <command>: <message>` and exits 2 for these, with the traceback only under `--debug`; anything else
is a bug and keeps its traceback. The stage-specific types below subclass it (and keep the built-in type they
always were, so `except ValueError` in users' code still works).
"""

from __future__ import annotations


class CitywalkerError(Exception):
    """A user error or an unusable input; `str(e)` is the one-line message the CLI prints."""


class MissingDependencyError(CitywalkerError, RuntimeError):
    """An optional package, model file or system program that is not installed; the message says how to get it."""


class UnknownNameError(CitywalkerError, KeyError):
    """A name that no registry knows (an encoder, VO backend, detector, planner, robot); lists the known ones."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


__all__ = ["CitywalkerError", "MissingDependencyError", "UnknownNameError"]
