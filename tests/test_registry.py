"""The one registry mechanism, worked by hand: parts built from their config dataclass, presets, names, errors."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from citywalker.config import ConfigError
from citywalker.errors import CitywalkerError, UnknownNameError
from citywalker.registry import Registry


@dataclass
class Lens:
    focal_mm: float = 35.0
    name: str = "prime"

    def validate(self) -> None:
        if self.focal_mm <= 0:
            raise ValueError("focal_mm must be positive")


def test_parts_are_built_from_their_config_with_presets_and_checked_options():
    reg: Registry = Registry("lens", "citywalker.tests-lenses")
    reg.register("prime", config=Lens)(lambda cfg: ("built", cfg))
    reg.register("tele", config=Lens, focal_mm=200.0)(lambda cfg: ("built", cfg))
    reg.register("pinhole")(lambda: "no options")
    assert reg.names() == ["pinhole", "prime", "tele"]
    assert reg.build("prime", focal_mm=50) == ("built", Lens(50.0, "prime"))
    assert reg.build("tele")[1].focal_mm == 200.0  # the preset of the name
    assert reg.build("pinhole") == "no options"
    # a command line's strings: numbers read as YAML, a string field kept as typed
    assert reg.build("prime", {"focal_mm": "85", "name": "1.4"}, parse_strings=True)[1] == Lens(85.0, "1.4")
    for bad, says in (
        ({"colour": "red"}, r"unknown key\(s\) \['colour'\] for Lens"),
        ({"focal_mm": "wide"}, "focal_mm: expected a number"),
        ({"focal_mm": -1.0}, "focal_mm must be positive"),
    ):
        with pytest.raises(ConfigError, match=says):
            reg.build("prime", bad)
    with pytest.raises(ConfigError, match=r"fixes \['focal_mm'\]"):
        reg.build("tele", focal_mm=50.0)
    with pytest.raises(ConfigError, match="takes no options"):
        reg.build("pinhole", zoom=2)
    with pytest.raises(UnknownNameError, match="unknown lens 'fisheye'; known: pinhole, prime, tele") as e:
        reg.build("fisheye")
    assert isinstance(e.value, CitywalkerError) and isinstance(e.value, KeyError)
    assert reg.options_of("tele", Lens(200.0, "x")) == {"name": "x"}  # presets left out: they come with the name


def test_a_config_must_be_a_dataclass_and_presets_its_fields():
    reg: Registry = Registry("lens", "citywalker.tests-lenses")
    with pytest.raises(TypeError, match="must be a dataclass"):
        reg.register("bad", config=dict)(lambda cfg: cfg)
    with pytest.raises(TypeError, match=r"presets \['zoom'\]"):
        reg.register("bad", config=Lens, zoom=2)(lambda cfg: cfg)
