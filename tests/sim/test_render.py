"""Renderer and annotations: frames are deterministic and agree with the camera model and the scene."""

from __future__ import annotations

import math

import numpy as np

from citywalker.sim import CameraConfig
from citywalker.sim.annotate import Annotator
from citywalker.sim.camera import CAMERA_CLASSES, camera_pose, draw_camera, intrinsics_of, project
from citywalker.sim.renderer import PedestrianInstances, RendererUnavailable, create_context


def _person(x: float, y: float, z: float) -> PedestrianInstances:
    return PedestrianInstances(
        pos=np.array([[x, y, z]]),
        heading=np.array([0.3]),
        phase=np.array([0.0]),
        amplitude=np.array([0.0]),
        scale=np.array([1.0]),
        colours=np.array([[[0.9, 0.1, 0.1], [0.1, 0.1, 0.8], [0.9, 0.7, 0.6]]]),
    )


def _street_view(env):
    """A camera on the west sidewalk of block (1, 1) looking north along it."""
    w = env.world
    r = w.block(1, 1).rect
    x, y = r.x0 + w.sw / 2, r.y0 + 10.0
    return x, y, camera_pose(x, y, 0.15 + 1.6, 0.0)


def test_context_error_names_what_is_missing(monkeypatch):
    import moderngl

    def fail(**kw):
        raise Exception("no display")

    monkeypatch.setattr(moderngl, "create_standalone_context", fail)
    try:
        create_context()
    except RendererUnavailable as e:
        assert "EGL" in str(e) and "libegl1" in str(e)
    else:
        raise AssertionError("expected RendererUnavailable")


def test_same_inputs_same_pixels(env):
    x, y, pose = _street_view(env)
    k, c = env.intrinsics, env.cfg.camera
    a = env.renderer.render(pose, k, c.width, c.height, 3.0, _person(x + 0.5, y + 8, 0.15))
    b = env.renderer.render(pose, k, c.width, c.height, 3.0, _person(x + 0.5, y + 8, 0.15))
    assert a.dtype == np.uint8 and a.shape == (c.height, c.width, 3)
    assert np.array_equal(a, b)


def test_projected_person_lands_where_it_was_drawn(env):
    x, y, pose = _street_view(env)
    k, c = env.intrinsics, env.cfg.camera
    px, py = x + 0.6, y + 7.0
    empty = env.renderer.render(pose, k, c.width, c.height, 0.0, _person(px, py - 1000, 0.15))
    people = _person(px, py, 0.15)
    frame = env.renderer.render(pose, k, c.width, c.height, 0.0, people)
    depth = env.renderer.depth()
    mask = np.abs(frame.astype(int) - empty.astype(int)).sum(axis=2) > 0
    rows, cols = np.nonzero(mask)
    drawn = [cols.min(), rows.min(), cols.max() + 1, rows.max() + 1]
    row = Annotator(env.world).frame(0.0, pose, k, c.width, c.height, people, depth)
    assert len(row["persons"]) == 1
    box = row["persons"][0]["box"]
    # the drawn pixels lie inside the annotated box, and fill most of it (the box is the body's bounding cylinder)
    assert drawn[0] >= box[0] - 1 and drawn[1] >= box[1] - 1 and drawn[2] <= box[2] + 1 and drawn[3] <= box[3] + 1
    assert (drawn[2] - drawn[0]) > 0.6 * (box[2] - box[0]) and (drawn[3] - drawn[1]) > 0.9 * (box[3] - box[1])
    # the head top projects onto the top of the drawn person
    uv, _ = project(np.array([[px, py, 0.15 + 1.75]]), pose, k)
    assert abs(uv[0, 1] - drawn[1]) < 2.5
    assert row["persons"][0]["dist"] == round(math.hypot(px - x, py - y), 2)


def test_lens_classes_see_their_field_of_view():
    """Each class's lens: the rays ±hfov/2 off the axis meet the left and right image edges, and its k1, k2 lie
    in the class's range."""
    rng = np.random.default_rng(1)
    for kind, (fov, k1s, k2s) in CAMERA_CLASSES.items():
        cam = draw_camera(rng, kind, CameraConfig(width=640, height=360))
        k = intrinsics_of(cam)
        edge = math.tan(math.radians(cam.hfov_deg) / 2)
        uv = k.normalised_to_pixels(np.array([[-edge, 0.0], [edge, 0.0]]))
        assert np.allclose(uv[:, 0], [0.0, 640.0], atol=1e-6) and np.allclose(uv[:, 1], 180.0)
        assert fov[0] <= cam.hfov_deg <= fov[1] and k1s[0] <= k.k1 <= k1s[1] and k2s[0] <= k.k2 <= k2s[1]


def test_a_distorted_lens_draws_where_its_model_projects(env):
    """A barrel lens is drawn through a wider pinhole view resampled by the distortion: a person off the axis
    moves, from where a pinhole of the same focal length draws them, by what `project` with k1, k2 says, and the
    annotated box (projected with the lens) holds the drawn person."""
    x, y, pose = _street_view(env)
    c = env.cfg.camera
    lens = intrinsics_of(CameraConfig(width=c.width, height=c.height, hfov_deg=100.0, k1=-0.25, k2=0.05))
    px, py = x + 2.2, y + 4.0
    waist = np.array([[px, py, 0.15 + 0.9]])  # on the body's axis
    centre, projected, masks = [], [], []
    for k in (lens, lens.pinhole()):
        empty = env.renderer.render(pose, k, c.width, c.height, 0.0, _person(px, py - 1000, 0.15))
        frame = env.renderer.render(pose, k, c.width, c.height, 0.0, _person(px, py, 0.15))
        mask = np.abs(frame.astype(int) - empty.astype(int)).sum(axis=2) > 0
        masks.append(mask)
        uv, _ = project(waist, pose, k)
        across = np.nonzero(mask[int(uv[0, 1])])[0]
        centre.append((across.min() + across.max() + 1) / 2)
        projected.append(uv[0, 0])
    moved, predicted = centre[0] - centre[1], projected[0] - projected[1]
    assert predicted < -5 and abs(moved - predicted) < 1.5
    people = _person(px, py, 0.15)
    env.renderer.render(pose, lens, c.width, c.height, 0.0, people)
    depth = env.renderer.depth()
    assert depth.shape == (c.height, c.width)
    rows, cols = np.nonzero(masks[0])
    box = Annotator(env.world).frame(0.0, pose, lens, c.width, c.height, people, depth)["persons"][0]["box"]
    assert cols.min() >= box[0] - 1 and cols.max() + 1 <= box[2] + 1 and rows.max() + 1 <= box[3] + 1


def test_depth_of_a_wall_matches_the_geometry(env):
    """Facing a building's west wall from the sidewalk: the centre pixel's depth is the distance to the wall."""
    w = env.world
    bld = next(b for b in w.buildings if w.block(1, 1).lot.contains(*b.rect.center))
    x0 = bld.rect.x0
    yc = (bld.rect.y0 + bld.rect.y1) / 2
    cam_x = x0 - 3.0
    pose = camera_pose(cam_x, yc, 0.15 + 1.6, math.pi / 2)  # looking east
    c = env.cfg.camera
    env.renderer.render(pose, env.intrinsics, c.width, c.height, 0.0, None)
    d = env.renderer.depth()
    assert abs(d[c.height // 2, c.width // 2] - 3.0) < 0.02


def test_hidden_person_is_not_annotated(env):
    """A person inside the view frustum but behind a building is drawn over by it and left out."""
    w = env.world
    lot = w.block(1, 1).lot
    x, y = lot.x0 - 2.0, (lot.y0 + lot.y1) / 2
    pose = camera_pose(x, y, 0.15 + 1.6, math.pi / 2)  # looking east into the lot's buildings
    c = env.cfg.camera
    people = _person(lot.x0 + 15.0, y, 0.15)
    env.renderer.render(pose, env.intrinsics, c.width, c.height, 0.0, people)
    row = Annotator(w).frame(0.0, pose, env.intrinsics, c.width, c.height, people, env.renderer.depth())
    assert row["persons"] == []
    row = Annotator(w).frame(0.0, pose, env.intrinsics, c.width, c.height, people, None)  # without the occlusion test
    assert len(row["persons"]) == 1


def test_light_annotations_show_the_state_that_was_drawn(env):
    """Standing at a crossing: annotated facing lights have their state's lamp colour inside their box."""
    w = env.world
    cr = next(c for c in w.crossings if c.walk_axis == "ew")
    (ax, ay), (bx, by) = cr.ends
    pose = camera_pose(ax, ay, 0.15 + 1.6, math.pi / 2)  # at the west end, looking east across the road
    c = env.cfg.camera
    seen = 0
    for t in (1.0, 21.0):
        frame = env.renderer.render(pose, env.intrinsics, c.width, c.height, t, None)
        row = Annotator(w).frame(
            t, pose, env.intrinsics, c.width, c.height, None, env.renderer.depth(), np.array([ax, ay])
        )
        assert row["crossing"] is True
        for light in row["lights"]:
            if not light["facing"] or light["dist"] > 20:
                continue
            x0, y0, x1, y1 = (int(round(v)) for v in light["box"])
            patch = frame[y0 : y1 + 1, x0 : x1 + 1].reshape(-1, 3).astype(int)
            red = ((patch[:, 0] > 180) & (patch[:, 1] < 90)).any()
            green = ((patch[:, 1] > 180) & (patch[:, 0] < 120)).any()
            if light["state"] == "red":
                assert red and not green
            elif light["state"] == "green":
                assert green and not red
            seen += 1
    assert seen >= 2
