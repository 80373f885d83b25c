"""Pass 2's chain in one place: re-orientation, contact web, virtual fingers, label."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from grasptrace.grasp import GraspConfig, grasp_at_frame, hold_hands, recognize_grasp
from grasptrace.io import load_recording
from grasptrace.localization import world_points
from grasptrace.search import SearchConfig
from grasptrace.simulate import simulate
from grasptrace.surface import oriented_points_from_mesh
from grasptrace.track import hand_track
from grasptrace.transforms import make_transform


@pytest.fixture(scope="module")
def at_grasp(tmp_path_factory):
    """The simulated cylinder's hand track, grasp frame and the object posed in truth."""
    path = simulate("paper-cylinder", tmp_path_factory.mktemp("grasp") / "rec", seed=1)
    rec = load_recording(path)
    track = hand_track(rec)
    truth = json.loads((path / "truth.json").read_text())["subtasks"][0]
    k = int(np.argmin(np.abs(track.t - truth["grasp_time"])))
    model = oriented_points_from_mesh(rec.objects[0].mesh)
    return track, k, world_points(model, np.asarray(truth["T_world_object_before"])), truth


def test_the_cylinder_is_a_coal_hammer_grasp(at_grasp):
    track, k, obj_W, truth = at_grasp
    g = grasp_at_frame(track, k, obj_W, touched=True)
    assert g.id == truth["grasp"] == "volar.cylindrical.type2" and g.grasp_class == "power"
    assert g.reorientation is not None and g.web.n0 >= 3
    np.testing.assert_allclose(g.T_W_correction, g.reorientation.T_W_correction)
    # The same chain from the averaged hand directly, and without the search.
    seg, pivot = track.averaged_at(k, int(round(0.1 * track.n / (track.t[-1] - track.t[0]))))
    same = recognize_grasp(seg, pivot, obj_W, touched=True)
    assert same.id == g.id and same.reorientation.angle_deg == g.reorientation.angle_deg
    plain = recognize_grasp(seg, pivot, obj_W, config=GraspConfig(reorient=False))
    assert plain.reorientation is None
    np.testing.assert_array_equal(plain.T_W_correction, np.eye(4))


def test_a_hand_away_from_the_object_is_no_grasp(at_grasp):
    track, k, obj_W, _ = at_grasp
    away = world_points(obj_W, make_transform(np.eye(3), np.array([0.5, 0.0, 0.0])))
    g = grasp_at_frame(track, k, away, subject="subtask 3", object_name="cylinder")
    assert g.id == "none" and g.label is None and g.web is None and g.grasp_class is None
    assert (
        g.warnings[0].startswith("subtask 3: at the grasp frame") and "'cylinder'" in g.warnings[0]
    )


def test_the_hold_hands_are_the_hold_s_fingers_at_the_grasp_pose(at_grasp):
    track, k, obj_W, truth = at_grasp
    end = int(np.argmin(np.abs(track.t - truth["release_time"])))
    cfg = GraspConfig(hold_frames=3)
    hold = hold_hands(track, k, end, cfg)
    assert hold is not None and hold.n == 3
    half = int(round(cfg.average_s * track.n / (track.t[-1] - track.t[0])))
    seg_k, _ = track.averaged_at(k, half)
    # The palm is the hand frame's (one corner follows the glove's palm arch): placed at the
    # grasp frame's pose, it is the grasp frame's palm; the fingers are the hold's (the
    # cylinder is held with still fingers: within a few millimetres of the grasp frame's,
    # glove noise apart), though the hand moved far.
    np.testing.assert_allclose(hold.palm[:, 0], np.repeat(seg_k.palm[:, 0], 3, axis=0), atol=1e-9)
    np.testing.assert_allclose(hold.palm, np.repeat(seg_k.palm, 3, axis=0), atol=0.001)
    tips = np.linalg.norm(hold.b - seg_k.b, axis=-1)
    assert np.nanmax(tips) < 0.005
    moved = np.linalg.norm(track.pivot_W[end] - track.pivot_W[k])
    assert moved > 0.05
    assert hold_hands(track, k, None, cfg) is None
    assert hold_hands(track, k, end, GraspConfig()) is None
    # and Pass 2 with the estimate over the hold names the paper's grasp
    est = dataclasses.replace(SearchConfig(), reorient="estimate")
    g = grasp_at_frame(track, k, obj_W, end=end, touched=True, config=cfg, search=est)
    assert g.id == truth["grasp"] == "volar.cylindrical.type2"
