"""Frozen image encoders behind one interface, one file each, found by name in a registry.

`build_encoder("efficientnet-lite0")` → a `FrameEncoder`. Adding an encoder = one file that calls
`register_encoder` (here: listed in `ENCODERS`' built-in modules; elsewhere: an entry point in the group
`citywalker.encoders`, see `citywalker.registry`); tests iterate `ENCODERS.names()`, so nothing is skipped by a
hand-kept list.
"""

from citywalker.models.encoders.base import ENCODERS, FrameEncoder, build_encoder, register_encoder

__all__ = ["ENCODERS", "FrameEncoder", "build_encoder", "register_encoder"]
