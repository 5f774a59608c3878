"""GNM / ViNT / NoMaD in `citywalker eval`: goal images are the target's frames, context frames at the policy's
own rate, the same predictions from the pixels cache and from decoded frames, refusals of mismatched sets."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from citywalker.config import ConfigError, to_dict
from citywalker.dataset.evalset import EvalSet
from citywalker.dataset.samples import write_eval_set
from citywalker.evaluation.goal_image import context_rows
from citywalker.evaluation.run import evaluate
from citywalker.features import cache_features
from citywalker.models.checkpoint import save_family_policy
from citywalker.models.families import goal_image_family


def test_context_rows_by_hand():
    times = np.arange(0.0, 10.0, 0.2)  # poses at 5 Hz
    assert list(context_rows(times, 4.0, 3, 1.0)) == [10, 15, 20]  # 2 s, 3 s, 4 s
    assert list(context_rows(times, 1.05, 4, 2.0)) == [0, 0, 3, 5]  # −0.45 s is before the clip: its first row
    assert list(context_rows(times, 4.09, 1, 1.0)) == [20]  # the nearest row


@pytest.fixture(scope="module")
def gnm_on_walks(walks, tmp_path_factory):
    ds = walks()
    write_eval_set(ds, "val", seed=0)
    fam = goal_image_family("gnm", {"image_size": [32, 32]})
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("ckpt") / "gnm.ckpt"
    save_family_policy(path, "gnm", fam.build_network().eval(), to_dict(fam.cfg), spec=fam.spec(1.0))
    return ds, path


def test_goal_image_policy_is_scored_on_the_target_frames(gnm_on_walks):
    ds, path = gnm_on_walks
    decoded = evaluate(ds.root, [("gnm", path)], split="val", baselines=False, progress=False)
    m = decoded.methods[0]
    es = EvalSet.load(ds.root / "eval" / "val.npz")
    assert m.waypoints.shape == (len(es), 5, 2) and m.about["inputs"] == "decoded frames"
    assert m.about["family"] == "gnm"
    # sample 0 by hand: the frames at t−5 … t (1 Hz) and the target's frame, through the policy
    import citywalker
    from citywalker.dataset.frames import FrameReader

    policy = citywalker.load_policy(path)
    times = ds.poses(str(es.clip_ids[0])).t
    rows = np.append(context_rows(times, float(es.t[0]), 6, 1.0), es.target_rows[0])
    order = np.argsort(rows, kind="stable")
    imgs = torch.empty(7, 3, 32, 32)
    imgs[order] = FrameReader(ds, (32, 32)).rows(str(es.clip_ids[0]), rows[order])
    wp, dist = policy.predict(imgs[None, :6], imgs[None, 6])
    assert np.allclose(m.waypoints[0], wp[0].numpy(), atol=1e-5)
    assert m.arrival_logits[0] == pytest.approx(10.5 - float(dist[0]), abs=1e-5)  # arrived targets: ≤ 10 steps
    cache_features(ds, "pixels", {"width": 32, "height": 32}, progress=False)
    cached = evaluate(ds.root, [("gnm", path)], split="val", baselines=False, progress=False).methods[0]
    assert cached.about["inputs"].startswith("image cache features/pixels-")
    assert np.allclose(cached.waypoints, m.waypoints, atol=0.05)  # float16 pixels vs decoded ones


def test_mismatched_sets_are_refused(gnm_on_walks, tmp_path):
    ds, _ = gnm_on_walks
    fam = goal_image_family("gnm", {"image_size": [32, 32]})
    path = tmp_path / "gnm4.ckpt"
    save_family_policy(path, "gnm", fam.build_network(), to_dict(fam.cfg), spec=fam.spec(4.0))
    with pytest.raises(ConfigError, match="4 Hz policy"):
        evaluate(ds.root, [("gnm", path)], split="val", baselines=False, progress=False)
