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


@pytest.fixture
def one_torch_thread():
    """torch on one thread for the test: small tensors on a shared 2-core machine run faster and steadier so.

    Folders of small-model tests make it autouse in their conftest (a fixture of the same name that asks for it).
    """
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
