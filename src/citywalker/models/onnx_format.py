"""The ONNX export folder's names and manifest (written by `citywalker.models.export`, read by
`citywalker.models.onnx_policy`)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from citywalker.errors import CitywalkerError

FORMAT = "citywalker-onnx"
VERSION = 1
MANIFEST = "citywalker-onnx.json"
FILES = {"encoder": "encoder.onnx", "policy": "policy.onnx"}


class ExportError(CitywalkerError, ValueError):
    """A policy that cannot be exported, or an output folder that cannot take the export."""


def read_manifest(folder: str | Path) -> dict[str, Any]:
    """The manifest of an export folder, checked for format and version."""
    path = Path(folder) / MANIFEST
    if not path.is_file():
        raise ExportError(f"{folder}: not an ONNX export (no {MANIFEST}; make one with `citywalker export`)")
    try:
        manifest = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ExportError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise ExportError(f"{path}: not a {FORMAT} manifest")
    if manifest.get("version") != VERSION:
        raise ExportError(f"{path}: export version {manifest.get('version')!r}; this citywalker reads {VERSION}")
    return manifest
