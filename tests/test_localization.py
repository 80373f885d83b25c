"""Pass 1/3 localization: each way of finding the moved object, the stack under the fingers,
the refinement after the task and the error against a measured pose track."""

from __future__ import annotations

import dataclasses
import json
import types

import numpy as np
import pytest

from grasptrace.elevation import fit_table_plane
from grasptrace.io import ObjectInfo, load_recording
from grasptrace.localization import (
    LocalizationConfig,
    locate_before,
    refine_after,
    stack_under,
    table_scene,
    track_error,
)
from grasptrace.profiles import compute_profiles
from grasptrace.registration import RegistrationConfig
from grasptrace.segmentation import segment
from grasptrace.simulate import simulate
from grasptrace.track import hand_track

LOC, REG = LocalizationConfig(), RegistrationConfig()


@pytest.fixture(scope="module")
def cylinder(tmp_path_factory):
    """A simulated pick-and-place of a cylinder: recording, track, its one subtask, truth."""
    path = simulate("paper-cylinder", tmp_path_factory.mktemp("loc") / "rec", seed=1)
    rec = load_recording(path)
    track = hand_track(rec)
    seg = segment(compute_profiles(track.t, track.tips_W, track.origin_W))
    (st,) = seg.subtasks
    truth = json.loads((path / "truth.json").read_text())["subtasks"][0]
    return rec, track, st, truth


def _locate(rec, track, st, scene=None, **kw):
    scene = scene or table_scene(rec, 1, config=LOC)
    return locate_before(st, track, rec, scene, config=LOC, registration=REG, **kw)


def test_the_taken_region_gives_the_object_by_3dtm(cylinder):
    rec, track, st, truth = cylinder
    loc, warnings = _locate(rec, track, st)
    assert loc.method == "3DTM" and loc.converged and loc.from_taken_region and loc.touched
    assert loc.name == truth["object"] == "cylinder"
    assert loc.region_index is not None and warnings == ()
    T_true = np.asarray(truth["T_world_object_before"])
    assert np.linalg.norm(loc.T_W_O[:3, 3] - T_true[:3, 3]) < 0.003
    # A region an earlier subtask took is not given again: the object is searched under the hand.
    again, w = _locate(rec, track, st, used_regions=frozenset({loc.region_index}))
    assert not again.from_taken_region and any("no taken region" in x for x in w)


def test_a_measured_pose_track_gives_the_pose_directly(cylinder):
    rec, track, st, truth = cylinder
    T = np.asarray(truth["T_world_object_before"])
    T_later = T.copy()
    T_later[:3, 3] += [0.2, 0.0, 0.0]
    (obj,) = rec.objects
    tracked = ObjectInfo(obj.name, obj.file, obj.mesh, np.array([0.0, st.pregrasp[0] + 0.01,
                         st.grasp_time + 1.0]), np.stack([T, T, T_later]))  # fmt: skip
    loc, warnings = _locate(dataclasses.replace(rec, objects=(tracked,)), track, st)
    assert (loc.method, loc.converged, loc.rms, loc.registration) == ("track", True, None, None)
    # The sample nearest the start of the pregrasp phase, exactly.
    np.testing.assert_array_equal(loc.T_W_O, T)
    assert warnings == ()


def test_an_object_moved_before_is_found_at_its_last_pose_if_at_the_hand(cylinder):
    rec, track, st, truth = cylinder
    T = np.asarray(truth["T_world_object_before"])
    loc, _ = _locate(rec, track, st, last_pose={"cylinder": T})
    assert loc.method == "previous subtask" and loc.converged
    np.testing.assert_array_equal(loc.T_W_O, T)
    far = T.copy()
    far[:3, 3] += [LOC.hand_search_radius + 0.1, 0.0, 0.0]
    loc, _ = _locate(rec, track, st, last_pose={"cylinder": far})
    assert loc.method == "3DTM"  # too far from the hand: not the object grasped


def test_without_a_table_nothing_is_localized(cylinder):
    rec, track, st, _ = cylinder
    bare = dataclasses.replace(rec, range_images=())
    loc, warnings = _locate(bare, track, st)
    assert loc is None and any("object not localized" in w for w in warnings)


def test_track_error_is_the_distance_to_the_nearest_track_sample():
    obj = types.SimpleNamespace(track_t=np.array([0.0, 1.0, 2.0]),
                                track_T_W_O=np.repeat(np.eye(4)[None], 3, axis=0))  # fmt: skip
    track = types.SimpleNamespace(t=np.linspace(0.0, 3.0, 31))
    T = np.repeat(np.eye(4)[None], 31, axis=0)
    T[:, 0, 3] = np.linspace(0.0, 0.03, 31)  # 1 mm more per frame
    motion = types.SimpleNamespace(frames=np.arange(31), T_W_Os=T)
    e = track_error(obj, track, motion)
    assert e.frames == 21  # t in [0, 2]
    assert e.median_position_error_m == pytest.approx(0.010)
    assert e.max_position_error_m == pytest.approx(0.020)
    assert track_error(types.SimpleNamespace(track_t=None), track, motion) is None


def test_stack_under_reads_the_top_under_the_tips():
    rng = np.random.default_rng(0)
    table = np.column_stack([rng.uniform(-0.2, 0.2, (4000, 2)), np.zeros(4000)])
    box = np.column_stack([rng.uniform(-0.02, 0.02, (800, 2)), np.full(800, 0.05)])
    pts = np.vstack([table, box + [0.1, 0.0, 0.0]])
    plane = fit_table_plane(pts, rng=0)
    top, gross = stack_under(pts, plane, np.array([[0.1, 0.0, 0.06]]), config=LOC)
    assert top == pytest.approx(0.05, abs=1e-6)
    assert np.linalg.norm(gross[:2] - [0.1, 0.0]) < 0.005 and abs(gross[2]) < 1e-6
    assert stack_under(pts, plane, np.array([[-0.1, 0.0, 0.02]]), config=LOC) is None
    few = dataclasses.replace(LOC, stack_min_points=10**6)
    assert stack_under(pts, plane, np.array([[0.1, 0.0, 0.06]]), config=few) is None


def test_refine_after_reports_an_image_without_the_object(cylinder):
    rec, track, st, truth = cylinder
    scene = table_scene(rec, 1, config=LOC)
    T_after = np.asarray(truth["T_world_object_after"])
    after, w = refine_after(0, scene.models["cylinder"], T_after, scene.after, config=LOC,
                            registration=REG)  # fmt: skip
    assert after.T_W_O is not None and after.registration.converged and w == ()
    assert np.linalg.norm(after.T_W_O[:3, 3] - T_after[:3, 3]) < 0.003
    away = T_after.copy()
    away[:3, 3] += [5.0, 0.0, 0.0]
    after, w = refine_after(0, scene.models["cylinder"], away, scene.after, config=LOC,
                            registration=REG)  # fmt: skip
    assert after is None and "no points near the predicted pose" in w[0]


def _cap_off_its_jar(rng: int):
    """A cap taken off its jar and put on the table: models, range images, fingertips, truth."""
    import trimesh
    from test_registration import CAMERA, _posed, _render

    from grasptrace.io import RangeImage
    from grasptrace.surface import oriented_points_from_mesh
    from grasptrace.transforms import make_transform, rot_z

    jar_h, cap_h, r_cap = 0.095, 0.026, 0.035
    jar = trimesh.creation.cylinder(radius=r_cap - 0.003, height=jar_h, sections=48)
    cap = trimesh.creation.cylinder(radius=r_cap, height=cap_h, sections=48)
    T_jar = make_transform(np.eye(3), [0.02, 0.05, jar_h / 2])
    T_cap = make_transform(rot_z(0.3), [0.02, 0.05, jar_h + cap_h / 2])
    T_cap_after = make_transform(np.eye(3), [-0.12, 0.0, cap_h / 2])
    kw = {"target": (0.02, 0.05, 0.0), "size": (640, 480), "f": 525.0, "noise": 0.0005}
    before = _render([_posed(jar, T_jar), _posed(cap, T_cap)], rng=rng, **kw)
    after = _render([_posed(jar, T_jar), _posed(cap, T_cap_after)], rng=rng + 1, **kw)
    models = {"jar": oriented_points_from_mesh(jar), "cap": oriented_points_from_mesh(cap)}
    ang = np.linspace(0, 2 * np.pi, 5, endpoint=False)
    tips = np.column_stack([0.02 + (r_cap + 0.008) * np.cos(ang),
                            0.05 + (r_cap + 0.008) * np.sin(ang),
                            np.full(5, jar_h + cap_h / 2)])  # fmt: skip
    images = [RangeImage(r, r, "points-ply", p, CAMERA, None) for r, p in
              (("before", before), ("after", after))]  # fmt: skip
    return models, images, tips, T_cap


def _hand_with_tips(tips):
    kp = np.full((1, 21, 3), np.nan)
    kp[0, [4, 8, 12, 16, 20]] = tips
    palm = types.SimpleNamespace(palm=(tips[:4] + [0.0, 0.0, 0.03])[None])
    track = types.SimpleNamespace(keypoints_W=kp, segments_at=lambda k: palm)
    st = types.SimpleNamespace(index=0, grasp_frame_index=0, grasp_time=1.0, pregrasp=(0.0, 1.0))
    return track, st


@pytest.mark.parametrize("rng", [15, 21])
def test_a_cap_taken_off_its_jar_is_the_cap(rng):
    # The jar stays: the 'after' image stands high under the cap's vanished points, so the cap
    # stood on it; fitted up to the region's top and chosen by the fingertips, the cap is
    # found where it was, not the jar raised to the cap's top (which explains more points).
    from grasptrace.localization import scene_of_images

    models, (before, after), tips, T_cap = _cap_off_its_jar(rng)
    scene = scene_of_images(models, before, after, config=LOC)
    track, st = _hand_with_tips(tips)
    loc, warnings = locate_before(st, track, types.SimpleNamespace(objects=()), scene,
                                  config=LOC, registration=REG)  # fmt: skip
    assert (loc.name, loc.method, loc.converged, loc.from_taken_region) == (
        "cap", "3DTM", True, True,
    )  # fmt: skip
    centre = loc.T_W_O[:3, :3] @ models["cap"].points.mean(axis=0) + loc.T_W_O[:3, 3]
    assert np.linalg.norm(centre - T_cap[:3, 3]) < 0.002 and warnings == ()
