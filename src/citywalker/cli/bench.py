"""`citywalker bench`: run the benchmarks in bench/ and write one JSON summary.

Each bench script prints one JSON object on its last line of standard output and compares itself against a
baseline measured in the same run; this command only runs them and collects what they print.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from citywalker.atomic import atomic_write_json
from citywalker.cli.common import Stopwatch, add_command


def default_bench_dir() -> Path:
    """bench/ of the source checkout this package runs from (src layout), else ./bench."""
    here = Path(__file__).resolve()
    for parent in here.parents:
        if (parent / "bench").is_dir() and (parent / "pyproject.toml").exists():
            return parent / "bench"
    return Path("bench")


def register(sub) -> None:
    p = add_command(
        sub,
        "bench",
        help="run the benchmarks in bench/ and write one JSON summary",
        example="citywalker bench --only label_throughput sim_throughput --out bench-results.json",
    )
    p.add_argument("--dir", type=Path, default=None, help="folder of bench scripts (default: the checkout's bench/)")
    p.add_argument("--only", nargs="*", default=None, help="names of benches to run (file stems)")
    p.add_argument("--out", type=Path, default=Path("bench-results.json"), help="summary JSON to write")
    p.add_argument("--timeout", type=float, default=900.0, help="seconds allowed per bench")
    p.set_defaults(func=run)


def _last_json(text: str) -> dict | None:
    for line in reversed(text.strip().splitlines()):
        line = line.strip()
        if line.startswith("{"):
            try:
                return json.loads(line)
            except json.JSONDecodeError:
                continue
    return None


def run(args) -> int:
    watch = Stopwatch()
    bench_dir = args.dir or default_bench_dir()
    scripts = sorted(p for p in bench_dir.glob("*.py") if not p.name.startswith("_"))
    if args.only:
        wanted = set(args.only)
        unknown = wanted - {p.stem for p in scripts}
        if unknown:
            print(f"bench: unknown bench(es) {sorted(unknown)} in {bench_dir}", file=sys.stderr)
            return 2
        scripts = [p for p in scripts if p.stem in wanted]
    if not scripts:
        print(f"bench: no bench scripts in {bench_dir}", file=sys.stderr)
        return 2
    summary: dict[str, object] = {}
    failed = 0
    for script in scripts:
        print(f"bench: running {script.stem} …", file=sys.stderr, flush=True)
        try:
            proc = subprocess.run(
                [sys.executable, str(script)], capture_output=True, text=True, timeout=args.timeout, check=False
            )
            result = _last_json(proc.stdout)
            if proc.returncode != 0 or result is None:
                failed += 1
                tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or [""]
                summary[script.stem] = {"error": f"exit {proc.returncode}: {tail[0]}"}
            else:
                summary[script.stem] = result
        except subprocess.TimeoutExpired:
            failed += 1
            summary[script.stem] = {"error": f"timed out after {args.timeout:.0f} s"}
    atomic_write_json(args.out, summary)
    print(f"bench: {len(scripts) - failed}/{len(scripts)} benches ran, summary in {args.out} ({watch})")
    return 1 if failed else 0
