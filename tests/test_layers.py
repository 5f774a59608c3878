"""The import graph against the layer order of docs/architecture.md: imports run one way, and no module imports
itself back through others. Every import counts, those inside functions too (a lazy import is still a
dependency)."""

from __future__ import annotations

import ast
from pathlib import Path

import citywalker

PACKAGE = Path(citywalker.__file__).resolve().parent
BOTTOM = {
    "(root)",
    "errors",
    "atomic",
    "config",
    "registry",
    "lazy",
    "geometry",
    "rosmsg",
    "camera",
    "trajectory",
    "spec",
    "provenance",
    "progress",
    "stats",
}
FACADE = {"citywalker": {"citywalker.models.policy"}}  # `citywalker.load_policy`, imported when called
# what each part may import besides itself and the bottom modules (docs/architecture.md, "Layers")
ALLOWED = {
    "video": set(),
    "odometry": set(),
    "dataset": {"video"},
    "labeling": {"video", "odometry", "dataset"},
    "models": set(),
    "features": {"video", "dataset", "models"},
    "training": {"video", "dataset", "models"},
    "evaluation": {"video", "dataset", "models"},
    "sim": {"dataset"},  # only where it writes datasets: SIM_WRITES_DATASETS
    "deploy": {"models", "sim", "evaluation"},  # evaluation: its light detectors, for the red-light stop layer
    "cli": None,  # the top: anything
    "demo": None,
    "experiments": None,  # the top: it runs the demo's stages
    "__main__": {"cli"},
}
SIM_WRITES_DATASETS = {"citywalker.sim.recorder"}


def _modules() -> dict[str, Path]:
    out = {}
    for p in PACKAGE.rglob("*.py"):
        name = ".".join(("citywalker", *p.relative_to(PACKAGE).with_suffix("").parts)).removesuffix(".__init__")
        out[name] = p
    return out


def _imports(path: Path, known: set[str]) -> set[str]:
    """The package's own modules that `path` imports anywhere in it."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            base = node.module
            cands = [f"{base}.{a.name}" for a in node.names] + [base]
        elif isinstance(node, ast.Import):
            cands = [a.name for a in node.names]
        else:
            continue
        for c in cands:
            while c and c not in known:  # `from citywalker.sim.config import SimConfig` → citywalker.sim.config
                c = c.rpartition(".")[0]
            if c:
                found.add(c)
    return found


def _part(module: str) -> str:
    """`citywalker.sim.env` → `sim`; `citywalker.config` → `config`; `citywalker` → `(root)`."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "(root)"


def graph() -> dict[str, set[str]]:
    mods = _modules()
    return {m: _imports(p, set(mods)) - {m} for m, p in mods.items()}


def test_every_part_is_placed_in_a_layer():
    parts = {_part(m) for m in _modules()}
    assert parts <= BOTTOM | set(ALLOWED), f"not in the documented layers: {sorted(parts - BOTTOM - set(ALLOWED))}"


def test_imports_run_one_way():
    bad = []
    for mod, deps in graph().items():
        part = _part(mod)
        allowed = ALLOWED.get(part, set())
        for d in deps - FACADE.get(mod, set()):
            other = _part(d)
            if other == part or other in BOTTOM or allowed is None or other in allowed:
                if part == "sim" and other == "dataset" and mod not in SIM_WRITES_DATASETS:
                    bad.append(f"{mod} → {d} (sim imports dataset only where it writes datasets)")
                continue
            if part in BOTTOM and other in BOTTOM:
                continue
            bad.append(f"{mod} → {d}")
    bottom_up = [
        f"{m} → {d}"
        for m, deps in graph().items()
        if _part(m) in BOTTOM
        for d in deps - FACADE.get(m, set())
        if _part(d) not in BOTTOM
    ]
    assert not bad and not bottom_up, "imports against the layer order:\n" + "\n".join(sorted(bad + bottom_up))


def test_no_import_cycles():
    g = graph()
    index, low, stack, on, cycles, counter = {}, {}, [], set(), [], [0]

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in g.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in sorted(g):
        if v not in index:
            visit(v)
    # a package's __init__ importing its own modules is not a cycle of design; ignore edges module → its package
    real = [c for c in cycles if not _only_package_inits(c, g)]
    assert not real, f"import cycles: {real}"


def _only_package_inits(comp: list[str], g: dict[str, set[str]]) -> bool:
    """True when every edge that closes the cycle goes from a module to its own package's __init__."""
    members = set(comp)
    trimmed = {m: {d for d in g[m] & members if not m.startswith(d + ".")} for m in comp}

    def reaches(a: str, b: str) -> bool:
        todo, seen_local = [a], set()
        while todo:
            x = todo.pop()
            for y in trimmed[x]:
                if y == b:
                    return True
                if y not in seen_local:
                    seen_local.add(y)
                    todo.append(y)
        return False

    return not any(reaches(m, m) for m in comp)
