"""Run the demo's stages in order, skipping the ones whose output is complete.

A stage is a function of the run's `Context` that calls the library (never the command line) and returns a small
JSON summary; `commands(ctx)` gives the stand-alone `citywalker ...` commands that redo the same work, printed
before it runs so a user can rerun any stage alone. When a stage finishes, its summary is written to
`<out>/stages/<name>.json`; that file is what "complete" means, so an interrupted stage runs again (the library
jobs underneath resume from what they had finished) and a complete one is skipped.
"""

from __future__ import annotations

import json
import resource
import shlex
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from citywalker.atomic import atomic_write_json
from citywalker.config import ConfigError
from citywalker.demo.plan import DemoPlan, Layout
from citywalker.errors import CitywalkerError


@dataclass
class Context:
    """What every stage sees: the plan, where things go, whether to draw progress bars, and the run's stages (in
    order, for a stage that reports on the others)."""

    plan: DemoPlan
    layout: Layout
    progress: bool = True
    stages: list[Stage] = field(default_factory=list)

    def summary(self, stage: str) -> dict[str, Any]:
        """The summary a finished stage wrote (an earlier stage's numbers, for the report)."""
        p = self.layout.stages / f"{stage}.json"
        try:
            return json.loads(p.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise CitywalkerError(f"{p}: stage {stage!r} has not finished ({e}); run `citywalker demo` first") from e


@dataclass(frozen=True)
class Stage:
    """One step of the demo. `run` does the work and returns its summary; `commands` are its CLI equivalent;
    `outputs` are the paths it writes, removed before a redo (the jobs underneath skip finished work, so a redo
    over old outputs would change nothing)."""

    name: str
    title: str
    run: Callable[[Context], dict[str, Any]]
    commands: Callable[[Context], list[list[str]]]
    outputs: Callable[[Context], list[Path]] = lambda ctx: []


class ShellGlob(str):
    """A command-line argument the shell should expand (`videos/*.mp4`): printed without quotes."""


def argv(command: str, *positional: Any, **flags: Any) -> list[str]:
    """A command line: `argv("citywalker eval", data=p, split="test")` → [citywalker, eval, --data, p, --split,
    test]. Underscores in flag names become dashes (a trailing one is dropped: `from_` → `--from`); True is a bare
    flag, None / False leave the flag out, lists give several values, floats are written short (`%g`)."""

    def text(v: Any) -> str:
        return v if isinstance(v, ShellGlob) else f"{v:g}" if isinstance(v, float) else str(v)

    out = command.split() + [text(p) for p in positional]
    for k, v in flags.items():
        if v is None or v is False:
            continue
        out.append("--" + k.rstrip("_").replace("_", "-"))
        if isinstance(v, list | tuple):
            out += [text(x) for x in v]
        elif v is not True:
            out.append(text(v))
    return out


def command_text(args: list[str]) -> str:
    return " ".join(a if isinstance(a, ShellGlob) else shlex.quote(a) for a in args)


def stage_done(ctx: Context, stage: Stage) -> bool:
    return (ctx.layout.stages / f"{stage.name}.json").exists()


def run_stages(
    ctx: Context, stages: list[Stage], only: list[str] | None = None, redo: list[str] | None = None
) -> list[dict[str, Any]]:
    """Run `stages` (or just `only`), skipping complete ones unless named in `redo`; returns their summaries."""
    names = [s.name for s in stages]
    for n in (only or []) + (redo or []):
        if n not in names:
            raise ConfigError(f"unknown stage {n!r}; stages: {', '.join(names)}")
    out = []
    for i, stage in enumerate(stages, 1):
        if only and stage.name not in only:
            continue
        print(f"\n[{i}/{len(stages)}] {stage.title}", flush=True)
        for argv in stage.commands(ctx):
            print(f"    $ {command_text(argv)}", flush=True)
        marker = ctx.layout.stages / f"{stage.name}.json"
        if stage_done(ctx, stage) and not (redo and stage.name in redo):
            print(f"    complete ({marker}); skipped", flush=True)
            out.append(json.loads(marker.read_text()))
            continue
        if redo and stage.name in redo:
            marker.unlink(missing_ok=True)
            for path in stage.outputs(ctx):
                print(f"    removing {path} (redo)", flush=True)
                if path.is_dir():
                    shutil.rmtree(path)
                else:
                    path.unlink(missing_ok=True)
        t0, c0 = time.perf_counter(), cpu_seconds()
        summary = stage.run(ctx)
        wall, cpu = time.perf_counter() - t0, cpu_seconds() - c0
        summary = {"stage": stage.name, "seconds": round(wall, 1), "cpu_seconds": round(cpu, 1), **summary}
        atomic_write_json(marker, summary)
        done = f"    done in {wall:.0f} s ({cpu:.0f} CPU s): {summary.get('line', '')}"
        print(done.rstrip(), flush=True)
        out.append(summary)
    return out


def cpu_seconds() -> float:
    """CPU time (user + system) of this process and its finished child processes: on a shared machine the wall
    time says little about a stage's cost."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime
