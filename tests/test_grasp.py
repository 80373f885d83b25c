"""Pass 2's chain in one place: re-orientation, contact web, virtual fingers, label."""

from __future__ import annotations

import json

import numpy as np
import pytest

from grasptrace.grasp import GraspConfig, grasp_at_frame, recognize_grasp
from grasptrace.io import load_recording
from grasptrace.localization import world_points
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
