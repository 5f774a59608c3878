"""What produced an output: the identity every resumable job records, so that a re-run never mixes results.

A job that resumes (labels, eval sets, training runs, closed-loop episodes, the demo's stages) writes an
`Identity` beside its outputs — a hash of the settings that change results, digests of the inputs it read (a
checkpoint's content, not its path) and the code version — and a re-run compares its own identity with the stored
one: where anything but the code version differs, it refuses with one line that says what differs and how to go on
(another output folder). The code version is recorded, not compared, so that an upgrade can finish a run.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from citywalker import __version__
from citywalker.atomic import atomic_write_json
from citywalker.config import git_revision, to_dict
from citywalker.errors import CitywalkerError

_DIGESTS: dict[tuple[str, int, int], str] = {}  # (resolved path, size, mtime_ns) → digest, for this process


class ProvenanceError(CitywalkerError):
    """An output folder that holds results of other settings or inputs than the job asks for."""


def config_hash(obj: Any) -> str:
    """A 16-hex hash of a config (dataclass or plain data) in canonical JSON."""
    text = json.dumps(to_dict(obj), sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def file_digest(path: str | Path) -> str:
    """A 16-hex SHA-256 digest of a file's content (computed once per process for an unchanged file)."""
    p = Path(path).resolve()
    st = p.stat()
    key = (str(p), st.st_size, st.st_mtime_ns)
    if key not in _DIGESTS:
        h = hashlib.sha256()
        with open(p, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
        _DIGESTS[key] = h.hexdigest()[:16]
    return _DIGESTS[key]


def code_version() -> str:
    """`citywalker <version>` and the git revision when running from a checkout."""
    rev = git_revision()
    return f"citywalker {__version__}" + (f" ({rev})" if rev else "")


@dataclass
class Identity:
    """What produced an output.

    Attributes:
        kind: the job (`closed-loop`, `train`, `label`, …).
        settings: the settings that change results, as plain data (hashed in `settings_hash`).
        inputs: name → content digest of each input file (e.g. `checkpoint`).
        code: the code version that wrote it (recorded, never compared).
    """

    kind: str
    settings: dict[str, Any]
    inputs: dict[str, str] = field(default_factory=dict)
    code: str = field(default_factory=code_version)

    @property
    def settings_hash(self) -> str:
        return config_hash(self.settings)

    def to_json(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "settings_hash": self.settings_hash,
            "settings": to_dict(self.settings),
            "inputs": dict(self.inputs),
            "code": self.code,
        }

    def differences(self, stored: dict[str, Any]) -> list[str]:
        """What differs from a stored identity (settings key by key, then inputs); empty when it is the same."""
        out = []
        if stored.get("kind") != self.kind:
            out.append(f"kind {stored.get('kind')!r} → {self.kind!r}")
        if stored.get("settings_hash") != self.settings_hash:
            out += diff_settings(stored.get("settings") or {}, to_dict(self.settings)) or ["settings"]
        old_in = stored.get("inputs") or {}
        for name in sorted(set(old_in) | set(self.inputs)):
            if old_in.get(name) != self.inputs.get(name):
                out.append(f"{name} {old_in.get(name)} → {self.inputs.get(name)}")
        return out


def claim(path: str | Path, identity: Identity, hint: str) -> None:
    """Record `identity` at `path` (JSON) for a new output, or check it against the one stored there.

    Raises `ProvenanceError` naming what differs, followed by `hint` (what the user can do), when the stored
    identity is another's. A file that cannot be read is refused too: results of unknown origin are not reused.
    """
    path = Path(path)
    if path.exists():
        try:
            stored = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise ProvenanceError(f"{path}: cannot read what produced this output ({e}); {hint}") from e
        diff = identity.differences(stored)
        if diff:
            raise ProvenanceError(
                f"{path.parent} holds results of another {identity.kind} ({'; '.join(diff[:4])}); {hint}"
            )
        return
    atomic_write_json(path, identity.to_json())


def diff_settings(a: Any, b: Any, prefix: str = "") -> list[str]:
    """`key: old → new` for every leaf where two plain-data settings differ."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            out += diff_settings(a.get(k), b.get(k), f"{prefix}{k}.")
        return out
    return [] if a == b else [f"{prefix.rstrip('.')}: {a} → {b}"]


__all__ = ["Identity", "ProvenanceError", "claim", "code_version", "config_hash", "diff_settings", "file_digest"]
