from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
KITTI07 = SHARED / "data" / "kitti07-dev"


@pytest.fixture(scope="session")
def kitti07() -> Path:
    if not KITTI07.exists():
        pytest.skip(f"{KITTI07} not present")
    return KITTI07
