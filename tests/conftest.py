"""Fixtures every test folder shares. `require` is the only way a test may depend on something outside the
repository (the shared data sets, the reference name list, an optional package, a system program): locally a
missing one skips the test with the reason; with `CI=true` (as `.ci/run` sets) it fails it, because a skip in CI
is a test that did not run."""

from __future__ import annotations

import importlib
import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))  # media.py, dataset_fixtures.py: helpers several folders share
pytest_plugins = ["dataset_fixtures"]

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
KITTI07 = SHARED / "data" / "kitti07-dev"
IN_CI = os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")


def _require(ok: bool, why: str) -> None:
    if ok:
        return
    if IN_CI:
        pytest.fail(f"{why} — required in CI (CI=true): install or provide it in scripts/setup.sh", pytrace=False)
    pytest.skip(why)


class Requirements:
    """`require(condition, why)`, `require.module(name)`, `require.path(path)` (see the module docstring)."""

    def __call__(self, ok: bool, why: str) -> None:
        _require(ok, why)

    def module(self, name: str):
        try:
            return importlib.import_module(name)
        except ImportError as e:
            _require(False, f"{name} cannot be imported here ({e})")

    def path(self, path: Path) -> Path:
        _require(Path(path).exists(), f"{path} not present")
        return Path(path)

    def shared(self, *parts: str) -> Path:
        """A path under ../shared (data sets, reference files)."""
        return self.path(SHARED.joinpath(*parts))


@pytest.fixture(scope="session")
def require() -> Requirements:
    return Requirements()


@pytest.fixture(scope="session")
def kitti07(require) -> Path:
    return require.path(KITTI07)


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
