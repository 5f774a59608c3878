"""One registry mechanism for every kind of plug-in part: encoders, VO backends, detectors, planners, robots, policy
families.

A part is registered by name with the dataclass that configures it:

    @ENCODERS.register("tiny", config=TinyConfig)
    class TinyEncoder(FrameEncoder):
        def __init__(self, config: TinyConfig): ...

and built from plain options, which are checked against that dataclass (unknown keys and wrong types are refused
with the part and the key named, `citywalker.config.from_dict`):

    ENCODERS.build("tiny", dim=32)              # == TinyEncoder(TinyConfig(dim=32))

So a part's parameters are its config's fields and nothing can drift between what it takes and what it records
(`to_dict(part.config)`). One factory may be registered under several names with preset options
(`register("efficientnet-lite0-mid", config=..., pool="mid")`).

Other packages add parts without touching ours, through entry points in their `pyproject.toml`:

    [project.entry-points."citywalker.encoders"]
    my-encoder = "my_package.encoder"          # a module that registers itself, or
    my-other = "my_package.encoder:MyEncoder"  # a class (its `Config` attribute configures it)

Built-in parts live in modules listed when a registry is made; they are imported the first time a registry is
asked for a name, so importing the package stays cheap.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import typing
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Any, Generic, TypeVar

import yaml

from citywalker.config import ConfigError, from_dict, to_dict
from citywalker.errors import MissingDependencyError, UnknownNameError

T = TypeVar("T")


@dataclass(frozen=True)
class Plugin:
    """One registered part: `factory(config)` builds it (`factory()` when it takes no config)."""

    name: str
    factory: Callable[..., Any]
    config: type | None = None
    presets: dict[str, Any] = field(default_factory=dict)
    source: str = ""  # the module (or entry point) that registered it

    def make_config(self, options: dict[str, Any] | None = None, *, parse_strings: bool = False) -> Any:
        """The part's config from `options` over its presets; strings are read as YAML when `parse_strings` (values
        typed on a command line)."""
        opts = dict(options or {})
        if self.config is None:
            if opts:
                raise ConfigError(f"{self.name!r} takes no options, got {sorted(opts)}")
            return None
        if parse_strings:
            hints = typing.get_type_hints(self.config)
            opts = {k: v if hints.get(k) in (str, str | None) else _parse(v) for k, v in opts.items()}
        clash = sorted(k for k in opts if k in self.presets and opts[k] != self.presets[k])
        if clash:
            raise ConfigError(f"{self.name!r} fixes {clash} (to {[self.presets[k] for k in clash]}); do not set them")
        return from_dict(self.config, {**self.presets, **opts}, source=self.name)


def _parse(value: Any) -> Any:
    """A command-line string as the YAML scalar or list it spells (`300` → 300, `[0, 9]` → [0, 9])."""
    if not isinstance(value, str):
        return value
    try:
        return yaml.safe_load(value)
    except yaml.YAMLError:
        return value


class Registry(Generic[T]):
    """Named parts of one kind (see the module docstring).

    Args:
        kind: what the parts are, for messages (`encoder`, `VO backend`, …).
        group: the entry-point group other packages register under (`citywalker.encoders`).
        builtin: modules of this package that register the built-in parts.
    """

    def __init__(self, kind: str, group: str, builtin: Iterable[str] = ()):
        self.kind, self.group, self.builtin = kind, group, tuple(builtin)
        self._plugins: dict[str, Plugin] = {}
        self._loaded = False
        self._broken: dict[str, str] = {}  # entry points that failed to load → why

    def register(self, name: str, *, config: type | None = None, **presets: Any) -> Callable[[Callable], Callable]:
        """Decorator: register a class or factory under `name`, configured by the dataclass `config` (default: the
        class's own `Config` attribute, if any), with `presets` fixed for this name."""

        def deco(factory: Callable) -> Callable:
            cfg = config if config is not None else getattr(factory, "Config", None)
            if cfg is not None and not dataclasses.is_dataclass(cfg):
                raise TypeError(f"{self.kind} {name!r}: its config must be a dataclass, got {cfg!r}")
            unknown = sorted(set(presets) - {f.name for f in dataclasses.fields(cfg)}) if cfg else sorted(presets)
            if unknown:
                raise TypeError(f"{self.kind} {name!r}: presets {unknown} are not fields of its config")
            self._plugins[name] = Plugin(name, factory, cfg, dict(presets), getattr(factory, "__module__", ""))
            return factory

        return deco

    def _load(self) -> None:
        if self._loaded:
            return
        self._loaded = True
        for mod in self.builtin:
            importlib.import_module(mod)
        for ep in entry_points(group=self.group):
            if ep.name in self._plugins:
                continue
            try:
                obj = ep.load()
                if not inspect.ismodule(obj) and ep.name not in self._plugins:
                    self.register(ep.name)(obj)
            except Exception as e:  # a broken plug-in must not break the others; asking for it says why
                self._broken[ep.name] = f"entry point {ep.value!r} of group {self.group} failed to load: {e}"
                continue
            if ep.name in self._plugins:
                self._plugins[ep.name] = dataclasses.replace(self._plugins[ep.name], source=f"entry point {ep.value}")

    def names(self) -> list[str]:
        """Every known name: built-in, registered and from entry points."""
        self._load()
        return sorted(self._plugins)

    def __contains__(self, name: str) -> bool:
        return name in self.names()

    def plugin(self, name: str) -> Plugin:
        self._load()
        if name not in self._plugins:
            if name in self._broken:
                raise MissingDependencyError(f"{self.kind} {name!r}: {self._broken[name]}")
            raise UnknownNameError(f"unknown {self.kind} {name!r}; known: {', '.join(self.names())}")
        return self._plugins[name]

    def make_config(self, name: str, options: dict[str, Any] | None = None, *, parse_strings: bool = False) -> Any:
        """The validated config of part `name` from plain options."""
        return self.plugin(name).make_config(options, parse_strings=parse_strings)

    def build(
        self, name: str, options: dict[str, Any] | None = None, /, *context: Any, parse_strings: bool = False, **kw: Any
    ) -> T:
        """Build part `name` from options (a mapping and / or keywords); `context` goes to the factory after the
        config (what the kind of part is built for, e.g. a planner's robot)."""
        plugin = self.plugin(name)
        cfg = plugin.make_config({**(options or {}), **kw}, parse_strings=parse_strings)
        return plugin.factory(*context) if plugin.config is None else plugin.factory(cfg, *context)

    def options_of(self, name: str, config: Any) -> dict[str, Any]:
        """A config as the plain options that rebuild it under `name` (its presets left out)."""
        plugin = self.plugin(name)
        return {k: v for k, v in to_dict(config).items() if k not in plugin.presets}


__all__ = ["Plugin", "Registry"]
