"""citywalker: learn urban point-goal navigation from city-walking videos.

Stages (one sub-package each): `video` → `odometry` → `labeling` → `dataset` → `models` / `training` →
`evaluation`; `sim` (a synthetic city) and `deploy` (the live runtime). See docs/architecture.md.
"""

from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["__version__", "load_policy"]


def load_policy(path: str, device: str = "cpu"):
    """Load a checkpoint (ours or an imported official one) as a ready policy: see `citywalker.models.policy`."""
    from citywalker.models.policy import load_policy as _load

    return _load(path, device=device)
