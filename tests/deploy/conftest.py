import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))  # gps_fix.py, tiny_policy.py: shared by the tests here
from tiny_policy import save_tiny_policy  # noqa: E402


@pytest.fixture(scope="session")
def tiny_ckpt(tmp_path_factory):
    """A tiny random policy checkpoint (tiny encoder, 1-layer transformer)."""
    return save_tiny_policy(tmp_path_factory.mktemp("ckpt") / "tiny.ckpt")
