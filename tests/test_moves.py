"""Subtasks the range images demand (grasptrace.moves) and adding them to a segmentation."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from grasptrace.config import Config
from grasptrace.elevation import Region, TablePlane
from grasptrace.errors import ConfigError
from grasptrace.io import load_recording
from grasptrace.moves import MovesConfig, scene_moves
from grasptrace.pipeline import analyze
from grasptrace.profiles import ProfilesConfig, compute_profiles
from grasptrace.schema import validate_task
from grasptrace.segmentation import SegmentationError, add_subtasks, segment
from grasptrace.simulate import simulate
from grasptrace.task import human_summary, task_document

RATE = 100.0
# Fingertips about the hand's point (thumb, index, middle, ring, little), m: the index tip
# leads along +y, the others curled behind it.
TIPS_H = np.array([[0.03, -0.04, 0.0], [0.0, 0.0, 0.0], [-0.02, -0.05, 0.01],
                   [-0.04, -0.05, 0.01], [-0.06, -0.045, 0.01]])  # fmt: skip


def _min_jerk(p0, p1, n):
    s = np.linspace(0.0, 1.0, n)
    s = 10 * s**3 - 15 * s**4 + 6 * s**5
    return p0 + np.outer(s, np.subtract(p1, p0))


def _push_task(push=(0.0, 0.10, 0.0)):
    """A hand that reaches a box's face with its index tip, pushes it by ``push`` and leaves:
    (t, tips_W, origin_W) and the frames (arrival, departure)."""
    home = np.array([0.0, -0.25, 0.12])
    face = np.array([0.0, 0.06, 0.03])  # the near face of a box centred at y = 0.1
    pushed = face + np.asarray(push)
    parts = [
        np.repeat(home[None], 100, axis=0),  # 1 s still
        _min_jerk(home, face, 120),  # reach, 1.2 s
        np.repeat(face[None], 50, axis=0),  # at the box, 0.5 s
        _min_jerk(face, pushed, 130),  # push, 1.3 s
        np.repeat(pushed[None], 40, axis=0),  # 0.4 s
        _min_jerk(pushed, home, 110),  # retreat
        np.repeat(home[None], 100, axis=0),
    ]
    path = np.concatenate(parts)
    rng = np.random.default_rng(0)
    path = path + rng.normal(0.0, 2e-4, path.shape)  # tracker noise
    t = np.arange(len(path)) / RATE
    tips = path[:, None, :] + TIPS_H[None]
    return t, tips, path - np.array([0.0, 0.08, 0.0]), (220, 220 + 50 + 130 + 40 - 1)


def _region(kind, centre, size=0.07, top=0.06):
    c = np.array([centre[0], centre[1], 0.0])
    h = size / 2
    bbox = np.array([[c[0] - h, c[1] - h], [c[0] + h, c[1] + h]])
    return Region(kind, 100, size * size, c, top * 0.9, top, bbox, size * size * top, top)


PLANE = TablePlane(np.array([0.0, 0.0, 1.0]), 0.0, np.ones(10, bool), 0.001, np.eye(4))


def _inputs(push=(0.0, 0.10, 0.0)):
    t, tips, origin, frames = _push_task(push)
    prof = compute_profiles(t, tips, origin, ProfilesConfig())
    return prof, tips, segment(prof), frames


def test_a_push_no_finger_shows_becomes_a_subtask_from_arrival_to_departure():
    prof, tips, seg, (arrive, leave) = _inputs()
    assert seg.n == 0  # the fingers never closed: the segmentation alone finds nothing
    regions = (_region("taken", (0.0, 0.10)), _region("put", (0.0, 0.20)))
    pairs, warnings = scene_moves(prof, tips, seg, regions, PLANE, config=MovesConfig())
    assert len(pairs) == 1 and len(warnings) == 1
    g, r = pairs[0]
    # The hand's stops about the push, to within the smoothing of the speed (0.2 s).
    assert abs(g - arrive) <= 0.2 * RATE
    assert abs(r - leave) <= 0.2 * RATE
    assert "moved 10 cm" in warnings[0] and "index tip" in warnings[0]
    out = add_subtasks(prof, seg, pairs, warnings=warnings)
    (st,) = out.subtasks
    assert (st.grasp_index, st.release_index) == (g, r)
    assert st.pregrasp == (prof.t[0], prof.t[g]) and st.depart == (prof.t[r], prof.t[-1])
    assert g <= st.grasp_frame_index <= r
    assert st.found_by == "scene"
    assert out.warnings[-1] == warnings[0]


def test_no_subtask_when_the_hand_went_elsewhere_or_the_regions_are_not_one_object():
    prof, tips, seg, _ = _inputs()
    cfg = MovesConfig()
    # The object went the other way (the hand's travel disagrees with it).
    regions = (_region("taken", (0.0, 0.10)), _region("put", (0.0, 0.0)))
    assert scene_moves(prof, tips, seg, regions, PLANE, config=cfg) == ((), ())
    # What stands after is taller: another object, not this one pushed.
    regions = (_region("taken", (0.0, 0.10)), _region("put", (0.0, 0.20), top=0.09))
    assert scene_moves(prof, tips, seg, regions, PLANE, config=cfg) == ((), ())
    # The hand never came to it.
    regions = (_region("taken", (0.3, 0.10)), _region("put", (0.3, 0.20)))
    assert scene_moves(prof, tips, seg, regions, PLANE, config=cfg) == ((), ())
    # Nothing moved, or no table, or switched off.
    regions = (_region("taken", (0.0, 0.10)), _region("put", (0.0, 0.20)))
    assert scene_moves(prof, tips, seg, (), PLANE, config=cfg) == ((), ())
    assert scene_moves(prof, tips, seg, regions, None, config=cfg) == ((), ())
    off = MovesConfig(enabled=False)
    assert scene_moves(prof, tips, seg, regions, PLANE, config=off) == ((), ())


def test_a_move_a_subtask_explains_is_not_added_again():
    prof, tips, seg, (arrive, leave) = _inputs()
    regions = (_region("taken", (0.0, 0.10)), _region("put", (0.0, 0.20)))
    found = add_subtasks(prof, seg, [(arrive, leave)])
    assert scene_moves(prof, tips, found, regions, PLANE, config=MovesConfig()) == ((), ())


def test_a_subtask_whose_fingertips_were_not_measured_does_not_hide_one_that_was_there():
    from grasptrace.moves import _explained

    prof, tips, seg, (arrive, leave) = _inputs()
    found = add_subtasks(prof, seg, [(10, 50), (arrive, leave)])
    taken = _region("taken", (0.0, 0.10))
    tips = tips.copy()
    tips[found.subtasks[0].grasp_frame_index] = np.nan  # the first grasp's tips unmeasured
    assert _explained(found, tips, taken, PLANE, 0.05)
    # only grasps up to a frame count: the one at the region comes later
    assert not _explained(found, tips, taken, PLANE, 0.05, before=arrive - 1)


def test_add_subtasks_orders_numbers_and_refuses_overlaps():
    prof, _, seg, (arrive, leave) = _inputs()
    out = add_subtasks(prof, seg, [(arrive + 200, leave + 200), (10, 50)])
    assert [s.index for s in out.subtasks] == [0, 1]
    assert [s.grasp_index for s in out.subtasks] == [10, arrive + 200]
    assert [s.found_by for s in out.subtasks] == ["scene", "scene"]
    assert out.subtasks[1].pregrasp == (prof.t[50], prof.t[arrive + 200])
    assert out.subtasks[0].depart is None and out.subtasks[1].depart is not None
    with pytest.raises(SegmentationError, match="overlaps"):
        add_subtasks(prof, out, [(40, 60)])
    with pytest.raises(SegmentationError, match="expected 0 <= grasp <= release"):
        add_subtasks(prof, seg, [(50, 10)])
    assert add_subtasks(prof, seg, []) is seg
    # The segmentation's warnings that name a subtask follow it to its new number.
    one = dataclasses.replace(add_subtasks(prof, seg, [(arrive, leave)]),
                              warnings=("subtask 0: still held", "no grasp"))  # fmt: skip
    assert add_subtasks(prof, one, [(10, 50)], warnings=("moved",)).warnings == (
        "subtask 1: still held", "no grasp", "moved")  # fmt: skip
    # Added again later, a subtask the scene showed keeps saying so.
    twice = add_subtasks(prof, add_subtasks(prof, seg, [(arrive, leave)]), [(10, 50)])
    assert [s.found_by for s in twice.subtasks] == ["scene", "scene"]


@pytest.mark.parametrize(
    "field, value",
    [
        ("still_fraction", 0.0),
        ("direction_cos", 1.0),
        ("area_ratio", 0.5),
        ("reach_margin", -0.01),
        ("noise_factor", 0.5),
    ],  # fmt: skip
)
def test_config_is_validated(field, value):
    with pytest.raises(ConfigError, match=field):
        MovesConfig(**{field: value})


def test_a_simulated_push_the_fingers_do_not_show_is_found(tmp_path):
    # Our simulator's one-finger push of a box (seed of a development suite, metal tracker
    # error): the glove shows no grasp, the range images show the box moved 11 cm.
    path = simulate("grasp-unknown", tmp_path / "push", seed=9700068, bias_deg=(3.0, 12.0),
                    label_margin_m=0.003, bias_model="metal")  # fmt: skip
    truth = json.loads((path / "truth.json").read_text())["subtasks"][0]
    rec = load_recording(path)
    off = dataclasses.replace(Config(), moves=MovesConfig(enabled=False))
    assert analyze(rec, off).segmentation.n == 0
    an = analyze(rec)
    (st,) = an.subtasks
    assert abs(st.grasp_time - truth["grasp_time"]) < 0.5
    assert abs(st.release_time - truth["release_time"]) < 0.5
    assert st.localization is not None and st.localization.name == "box"
    assert any("no grasp found explains it" in w for w in an.warnings)
    assert st.found_by == "scene"
    doc = task_document(an)
    assert doc["subtasks"][0]["found_by"] == "scene"
    validate_task(doc)
    assert "from the range images" in human_summary(an, tmp_path / "out")
