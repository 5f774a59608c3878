from __future__ import annotations

import pytest

from citywalker.sim import CameraConfig, CityConfig, Env, SimConfig


def small_config(**kw) -> SimConfig:
    """A 3×3-block city: the same code paths as the default, built in a few seconds."""
    base = dict(seed=7, city=CityConfig(blocks_x=3, blocks_y=3, construction_zones=3), pedestrians=40)
    base.update(kw)
    return SimConfig(**base)


@pytest.fixture(scope="session")
def env() -> Env:
    """One rendering Env shared by the tests that only read it or reset it."""
    e = Env(small_config(camera=CameraConfig(width=320, height=240, height_m=1.6)))
    yield e
    e.close()
