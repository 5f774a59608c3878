"""Policy families: CityWalker and the field's baselines (GNM, ViNT, NoMaD), one registered part each.

`POLICY_FAMILIES.build(name, options)` gives the family object for a config (the fields of its dataclass); a
checkpoint records the family's name in `PolicyConfig.family` (a file without the field is a CityWalker one) and,
for the goal-image families, the options in `PolicyConfig.network`. Other packages add families through the
entry-point group `citywalker.policy_families`.

- `citywalker` (`ModelConfig`): point goals over cached frozen-encoder features (`citywalker.models.citywalker`);
- `gnm` (`GNMConfig`), `vint` (`ViNTConfig`), `nomad` (`NoMaDConfig`): goal images over raw frames
  (`citywalker.models.baselines`).
"""

from __future__ import annotations

from citywalker.models.baselines.families import GNMFamily, GoalImageFamily, NoMaDFamily, ViNTFamily
from citywalker.models.baselines.gnm import GNMConfig
from citywalker.models.baselines.nomad import NoMaDConfig
from citywalker.models.baselines.vint import ViNTConfig
from citywalker.models.citywalker import ModelConfig
from citywalker.registry import Registry


class CityWalkerFamily:
    """The paper's model; its checkpoints are built and loaded by `citywalker.models.policy`."""

    name = "citywalker"

    def __init__(self, cfg: ModelConfig):
        self.cfg = cfg


POLICY_FAMILIES: Registry = Registry("policy family", "citywalker.policy_families", ["citywalker.models.families"])
POLICY_FAMILIES.register("citywalker", config=ModelConfig)(CityWalkerFamily)
POLICY_FAMILIES.register("gnm", config=GNMConfig)(GNMFamily)
POLICY_FAMILIES.register("vint", config=ViNTConfig)(ViNTFamily)
POLICY_FAMILIES.register("nomad", config=NoMaDConfig)(NoMaDFamily)

GOAL_IMAGE_FAMILIES = ("gnm", "vint", "nomad")


def goal_image_family(name: str, options: dict | None = None) -> GoalImageFamily:
    """The GNM / ViNT / NoMaD family object for `options` (validated against its config)."""
    fam = POLICY_FAMILIES.build(name, options or {})
    if not isinstance(fam, GoalImageFamily):
        raise ValueError(f"{name!r} is not a goal-image family ({', '.join(GOAL_IMAGE_FAMILIES)})")
    return fam


__all__ = ["GOAL_IMAGE_FAMILIES", "POLICY_FAMILIES", "CityWalkerFamily", "goal_image_family"]
