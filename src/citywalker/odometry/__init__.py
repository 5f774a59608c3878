"""Monocular visual odometry: one interface (`OdometryBackend`), a registry of backends, and trajectory metrics.

Backends: `opencv` (default, CPU), `pycolmap` (extra `colmap`), `dpvo` (GPU, user-installed), `import` (poses a
user already has). `build_backend(name, **params)` builds one; `evaluate(est, gt)` gives ATE (Sim(3)) and RPE.
"""

from citywalker.odometry.base import (
    BACKENDS,
    BackendUnavailable,
    ClipSpan,
    OdometryBackend,
    OdometryResult,
    TrackedSegment,
    backend_names,
    build_backend,
    register_backend,
    working_size,
)
from citywalker.odometry.metrics import TrajectoryErrors, evaluate, umeyama

__all__ = [
    "BACKENDS",
    "BackendUnavailable",
    "ClipSpan",
    "OdometryBackend",
    "OdometryResult",
    "TrackedSegment",
    "TrajectoryErrors",
    "backend_names",
    "build_backend",
    "evaluate",
    "register_backend",
    "umeyama",
    "working_size",
]
