"""The field's baselines — GNM, ViNT, NoMaD (robodhruv/visualnav-transformer) — with the reference's module names.

- `gnm`, `vint`, `nomad` (+ `mobilenet`, `unet1d`, `common`): the architectures and their configs;
- `families`: each as a policy family (spec, inference, training loss), registered in
  `citywalker.models.families.POLICY_FAMILIES`;
- `policy`: `GoalImagePolicy`, what `citywalker.load_policy` returns for them (our frame and units);
- `safe_pickle`, `released`: importing the released checkpoints without running their pickles.
"""
