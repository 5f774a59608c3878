"""Released GNM / ViNT / NoMaD checkpoints: the reference's layouts (a pickled nn.Module, maybe in DataParallel,
with its optimiser; a plain state dict) import without running their pickles, load with the reference's forward,
and hostile pickles are refused with the global named, nothing run, nothing written."""

from __future__ import annotations

import os
import subprocess
import sys
import types
from pathlib import Path

import pytest
import torch

import citywalker
from citywalker.cli import main
from citywalker.models.baselines.gnm import GNM, GNMConfig
from citywalker.models.baselines.nomad import NoMaD, NoMaDConfig
from citywalker.models.baselines.released import ReleasedCheckpointError, import_released
from citywalker.models.baselines.safe_pickle import UnsafePickleError, load_inert


def _as_reference_class(cls: type, module: str, name: str) -> type:
    """A subclass of ours that pickles under the reference's dotted name (as their training loop saved it)."""
    parts = module.split(".")
    for i in range(1, len(parts) + 1):
        sys.modules.setdefault(".".join(parts[:i]), types.ModuleType(".".join(parts[:i])))
    ref_cls = type(name, (cls,), {"__module__": module, "__qualname__": name})
    setattr(sys.modules[module], name, ref_cls)
    return ref_cls


@pytest.fixture(scope="module")
def released_gnm(tmp_path_factory):
    """gnm_large.pth's layout: {"epoch", "model": DataParallel(GNM), "optimizer": Adam, "scheduler", "avg_…"}."""
    ref_gnm = _as_reference_class(GNM, "vint_train.models.gnm.gnm", "GNM")
    torch.manual_seed(0)
    net = ref_gnm(GNMConfig())
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    net(torch.randn(2, 18, 64, 85), torch.randn(2, 3, 64, 85))[1].sum().backward()
    opt.step()  # optimiser state holds tensors too
    sched = torch.optim.lr_scheduler.StepLR(opt, 5)
    path = tmp_path_factory.mktemp("released") / "gnm_large.pth"
    model = torch.nn.DataParallel(net.eval())
    torch.save({"epoch": 29, "model": model, "optimizer": opt, "scheduler": sched, "avg_total_test_loss": 0.5}, path)
    return path, net.eval()


def test_pickled_module_imports_and_loads_with_the_reference_forward(released_gnm, tmp_path):
    path, net = released_gnm
    out = tmp_path / "gnm.ckpt"
    report = import_released(path, out)
    assert report.family == "gnm" and report.layout == "pickled vint_train.models.gnm.gnm.GNM"
    assert report.tensors == len(net.state_dict())
    policy = citywalker.load_policy(out)
    assert policy.spec.goal == "image" and (policy.spec.context, policy.spec.horizon) == (6, 5)
    assert policy.spec.label_rate_hz == 4.0
    x, g = torch.randn(2, 18, 64, 85), torch.randn(2, 3, 64, 85)
    with torch.no_grad():
        for theirs, ours in zip(net(x, g), policy.network(x, g), strict=True):
            assert torch.equal(theirs, ours)


def test_plain_state_dict_imports_as_nomad(tmp_path):
    cfg = NoMaDConfig(mha_num_attention_layers=2, down_dims=(32, 64, 128))
    net = NoMaD(cfg).eval()
    path = tmp_path / "nomad.pth"
    torch.save(net.state_dict(), path)
    out = tmp_path / "nomad.ckpt"
    assert main(["import-checkpoint", str(path), "--out", str(out)]) == 0
    policy = citywalker.load_policy(out)
    assert policy.family.cfg.down_dims == (32, 64, 128) and policy.family.cfg.mha_num_attention_layers == 2
    x, g = torch.randn(1, 12, 96, 96), torch.randn(1, 3, 96, 96)
    mask = torch.zeros(1, dtype=torch.long)
    with torch.no_grad():
        a = net("vision_encoder", obs_img=x, goal_img=g, input_goal_mask=mask)
        b = policy.network("vision_encoder", obs_img=x, goal_img=g, input_goal_mask=mask)
    assert torch.equal(a, b)


class _Hostile:
    def __init__(self, call, *args):
        self.call, self.args = call, args

    def __reduce__(self):
        return self.call, self.args


@pytest.mark.parametrize(
    ("call", "args", "named"),
    [
        (os.system, ("touch {marker}",), "system"),
        (subprocess.Popen, (["touch", "{marker}"],), "subprocess.Popen"),
        (eval, ("open('{marker}', 'w')",), "builtins.eval"),
    ],
)
def test_hostile_pickle_is_refused_before_anything_runs(tmp_path, capsys, call, args, named):
    marker = tmp_path / "ran"
    args = tuple(a.format(marker=marker) if isinstance(a, str) else [x.format(marker=marker) for x in a] for a in args)
    path = tmp_path / "vint.pth"
    torch.save({"epoch": 0, "model": _Hostile(call, *args), "optimizer": None}, path)
    out = tmp_path / "ours.ckpt"
    with pytest.raises(UnsafePickleError, match=named):
        import_released(path, out)
    assert main(["import-checkpoint", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "refused" in err[0] and named in err[0] and "nothing from it was run" in err[0]
    assert not marker.exists() and not out.exists() and list(tmp_path.iterdir()) == [path]


def test_unknown_classes_stay_inert_and_odd_files_are_refused(tmp_path):
    path = tmp_path / "x.pth"
    torch.save({"model": torch.nn.Linear(2, 3), "note": "hello"}, path)
    obj = load_inert(path)
    assert type(obj["model"]).ref_name == "torch.nn.modules.linear.Linear" and obj["note"] == "hello"
    with pytest.raises(ReleasedCheckpointError, match="no GNM, ViNT or NoMaD tensors"):
        import_released(path, tmp_path / "o.ckpt")
    (tmp_path / "junk.pth").write_bytes(b"not a zip")
    with pytest.raises(citywalker.errors.CitywalkerError, match="not a torch.save zip archive"):
        import_released(tmp_path / "junk.pth", tmp_path / "o.ckpt")
    torch.save({k: v for k, v in GNM(GNMConfig()).state_dict().items() if "dist_predictor" not in k}, path)
    with pytest.raises(ReleasedCheckpointError, match="missing"):
        import_released(path, tmp_path / "o.ckpt")
    assert not (tmp_path / "o.ckpt").exists() and Path(path).exists()
