"""The lit-lamp detector on hand-drawn frames, and on the simulator's signals against its annotations."""

import numpy as np

from citywalker.evaluation.detectors import build_detector
from citywalker.evaluation.detectors.annotations import to_detections
from citywalker.evaluation.detectors.signal_lamps import lamp_states

RED, AMBER, GREEN = (251, 43, 27), (255, 178, 0), (85, 244, 139)  # the renderer's lit lamps


def frame_with(*patches):
    f = np.full((120, 160, 3), 40, np.uint8)
    for (x, y, w, h), rgb in patches:
        f[y : y + h, x : x + w] = rgb
    return f


def test_lamps_by_colour_size_and_shape():
    f = frame_with(
        ((10, 10, 3, 4), RED),
        ((30, 10, 4, 4), AMBER),
        ((50, 10, 4, 3), GREEN),
        ((70, 10, 4, 4), (120, 30, 20)),  # an unlit (dim) red lamp
        ((90, 10, 40, 40), RED),  # a red wall: far more than a lamp
        ((10, 60, 30, 2), RED),  # a red stripe: 15 times longer than wide
        ((60, 60, 4, 4), (200, 200, 200)),  # bright but grey
    )
    d = build_detector("signal-lamps").detect(f)
    got = sorted(zip(d.light_boxes.tolist(), d.light_states.tolist(), strict=True))
    assert got == [([10, 10, 13, 14], "red"), ([30, 10, 34, 14], "yellow"), ([50, 10, 54, 13], "green")]
    assert np.all(d.light_scores > 0.5) and len(d.person_boxes) == 0
    states = lamp_states(f, np.array([[8, 8, 16, 16], [48, 8, 56, 16], [60, 60, 70, 70], [200, 0, 210, 5]]))
    assert states.tolist() == ["red", "green", "unknown", "unknown"]


def test_lamps_of_the_simulated_signals_match_the_annotations():
    """The robot's camera (0.5 m) at a crossing's curb, facing across, over a whole light cycle: the pedestrian head
    on the far side is found with the state the annotations give it."""
    from citywalker.sim import CameraConfig, Env
    from citywalker.sim.annotate import Annotator

    from ..sim.conftest import small_config

    env = Env(small_config(pedestrians=0, camera=CameraConfig(width=320, height=240, height_m=0.5)))
    try:
        env.reset(seed=1, scenario="crossing")
        s_in, _, ci = env.path.crossings[0]
        x, y = env.path.at(s_in - 1.5)
        env._x, env._y, env._h = float(x), float(y), env.path.heading_at(s_in)
        ann = Annotator(env.world)
        agree = seen = 0
        for t in np.arange(0.0, env.world.lights.cycle_s, 2.0):
            env._t = float(t)
            frame = env.render()
            row = ann.frame(env.t, env.camera_pose(), env.intrinsics, 320, 240, None, env.renderer.depth())
            truth = [lt for lt in row["lights"] if lt["kind"] == "pedestrian" and lt["facing"] and lt["dist"] < 20]
            assert len(truth) == 1, row["lights"]
            found = lamp_states(frame, to_detections({"lights": truth}, 320, 240).light_boxes)
            seen += 1
            agree += found[0] == truth[0]["state"] == env.world.crossing_state(ci, t)
        assert seen == 20 and agree == seen
    finally:
        env.close()
