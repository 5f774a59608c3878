from __future__ import annotations

import pytest


@pytest.fixture(autouse=True)
def one_torch_thread(one_torch_thread):
    """Every test here runs torch on one thread (the fixture of tests/conftest.py)."""
