"""Pass 2's chain in one place: re-orientation, contact web, virtual fingers, label."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from grasptrace.errors import ConfigError
from grasptrace.grasp import (
    GraspConfig,
    grasp_at_frame,
    hold_hands,
    lifted_between,
    recognize_grasp,
)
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


def test_a_lifted_object_is_held_by_contacts_that_can_bear_it():
    """A two-finger pinch of a block (the simulator's, which can bear the block) measured
    with a 9-degree tracker error that pushes the thumb 7 mm into the block and takes the
    index 25 mm off it. The estimate alone removes the penetration and leaves the thumb
    alone on the block ('unknown'); told that the block was lifted, it takes the
    least-energy correction whose contacts name a grasp and bear the block's weight: the
    pinch, and a hand nearer its true orientation."""
    from scipy.spatial.transform import Rotation

    from grasptrace.friction import bears_weight
    from grasptrace.hand import HandModel, segments_from_glove
    from grasptrace.proximity import segment_surface_distances
    from grasptrace.simulate import grasps as G
    from grasptrace.simulate import scenes as S
    from grasptrace.transforms import rot_z

    leaf, model = "nonvolar.fingertip.prismatic.2", HandModel()
    T_W_block = make_transform(rot_z(np.pi / 2), [0.0, 0.15, 0.0])
    scene = S.Scene((S.PlacedObject(S.box_shape("block", (0.04, 0.05, 0.05)), T_W_block),))
    g = G.synthesize_grasp(leaf, scene, "block", model, np.random.default_rng(2))
    assert bears_weight(g.geometry.normal[g.geometry.touching], (0, 0, 1), friction=0.5)
    _, seg = segments_from_glove(g.glove[None], g.T_W_H[None], model)
    obj = oriented_points_from_mesh(scene.get("block").mesh_W())
    pivot = g.T_W_H[:3, 3] + g.T_W_H[:3, 2] * 0.03  # the sensor on the back of the hand
    err = np.radians(9.0) * np.array([7.9, 3.7, -2.2]) / np.linalg.norm([7.9, 3.7, -2.2])
    R = Rotation.from_rotvec(err).as_matrix()
    meas = seg.transformed(make_transform(R, pivot - R @ pivot))
    d = segment_surface_distances(meas, obj.points)[0].min(axis=1)
    assert d[3] < -0.006 and d[6] > 0.02  # thumb_dist inside, index_dist far
    est = dataclasses.replace(SearchConfig(), reorient="estimate")
    up = np.array([0.0, 0.0, 1.0])
    alone = recognize_grasp(meas, pivot, obj, touched=True, search=est)
    held = recognize_grasp(meas, pivot, obj, touched=True, search=est, lifted_up_W=up)
    assert alone.id == "unknown"
    assert held.id == leaf
    assert any("was lifted" in w for w in held.warnings)
    assert bears_weight([c.normal for c in held.web.contacts], up, friction=1.0)

    def residual(rec):  # the corrected hand's angle from the true one, degrees
        return np.degrees((Rotation.from_matrix(rec.T_W_correction[:3, :3])
                           * Rotation.from_rotvec(err)).magnitude())  # fmt: skip

    assert residual(held) < 3.0 < 9.0 < residual(alone)  # 1.7 vs 11.5 degrees
    # not lifted (slid or turned on the table), or the paper's search: no such constraint
    paper_search = SearchConfig(reorient="paper")
    paper = recognize_grasp(meas, pivot, obj, touched=True, lifted_up_W=up, search=paper_search)
    assert not any("was lifted" in w for w in paper.warnings)
    # Had the block not moved, the thumb alone on it would be no grasp (the hand reached for
    # the block and did not take it), with the reason in the path and a warning; with the
    # rule off, 'unknown' (analysis.md §4: some segment touches, no rule fits).
    for search in (est, paper_search):
        still = recognize_grasp(meas, pivot, obj, touched=False, search=search)
        kept = recognize_grasp(meas, pivot, obj, touched=False, search=search,
                               config=GraspConfig(unmoved_unknown_is_none=False))  # fmt: skip
        assert kept.id == "unknown" and kept.web.contacts
        assert still.id == "none" and still.label.grasp_class is None
        assert still.label.name == "no grasp"
        assert "did not move with the hand" in still.label.path[-1]
        assert any("did not move with the hand" in w for w in still.warnings)
        assert still.label.path[:-1] == kept.label.path
    # a moved object's unnamed grasp stays 'unknown' (a push)
    assert recognize_grasp(meas, pivot, obj, touched=True, search=est).id == "unknown"


def test_the_carried_cylinder_was_lifted(at_grasp):
    # the simulated person carries the cylinder over the table (6-10 cm up): the sensor rises
    track, k, _, truth = at_grasp
    end = int(np.argmin(np.abs(track.t - truth["release_time"])))
    rise = float(np.max(track.pivot_W[k : end + 1, 2] - track.pivot_W[k, 2]))
    assert rise > 0.05
    up = np.array([0.0, 0.0, 1.0])
    assert lifted_between(track, k, end, up)
    assert lifted_between(track, k, end, 2 * up)  # any length
    assert not lifted_between(track, k, end, -up)  # it was not pushed down by that much
    assert not lifted_between(track, k, None, up)  # no release: not asked
    assert not lifted_between(track, k, end, up, config=GraspConfig(lift_min=rise + 0.01))
    assert not lifted_between(track, k, end, up, config=GraspConfig(lift_min=0.0))  # off
    with pytest.raises(ConfigError, match="lift_min"):
        GraspConfig(lift_min=float("nan"))
    with pytest.raises(ConfigError, match="hold_friction"):
        GraspConfig(hold_friction=-0.5)


def test_the_unnamed_grasp_retry_widens_what_each_method_reads():
    # the paper's search reads cost_radius, the estimate its contact truncation: the retry of
    # an unnamed grasp must widen the one its method reads (it once widened cost_radius for
    # both, so the estimate ran again unchanged)
    from grasptrace.grasp import _widened

    paper = SearchConfig(reorient="paper")
    est = dataclasses.replace(paper, reorient="estimate")
    assert _widened(paper, 0.02).cost_radius == 0.02
    wide = _widened(est, 0.02)
    assert wide.estimate_contact_radius == 0.02 and wide.correction.contact_radius == 0.02
    assert wide.cost_radius == est.cost_radius
    assert _widened(paper, paper.cost_radius) is None
    assert _widened(est, est.estimate_contact_radius) is None


def test_a_pose_after_no_tracker_error_explains_is_told_before_a_second_look(at_grasp):
    # The pipeline asks after_unexplained before Pass 2's second look: with the cylinder's
    # true pose after the task (the simulated person put it down where the truth says), some
    # correction within max_deg explains it; found 10 cm off, none does, and the warning is
    # the estimate's own when it drops the evidence.
    from grasptrace.grasp import after_evidence, after_unexplained

    track, k, obj, truth = at_grasp
    end = int(np.argmin(np.abs(track.t - truth["release_time"])))
    from grasptrace.surface import OrientedPoints

    T_before = np.asarray(truth["T_world_object_before"])
    R, t = T_before[:3, :3], T_before[:3, 3]  # the model back in its own frame
    model = OrientedPoints((obj.points - t) @ R, obj.normals @ R, obj.spacing)
    T_after = np.asarray(truth["T_world_object_after"])
    good = after_evidence(track, k, end, model, T_before, T_after)
    assert after_unexplained(track, k, good) is None
    wrong = after_evidence(track, k, end, model, T_before,
                           make_transform(np.eye(3), [0.1, 0.0, 0.0]) @ T_after)  # fmt: skip
    why = after_unexplained(track, k, wrong)
    assert why is not None and "explains the pose after the task" in why
    est = SearchConfig(reorient="estimate")
    g = grasp_at_frame(track, k, obj, end=end, touched=True, search=est, after=wrong)
    assert why in g.warnings
