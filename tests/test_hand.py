"""Tests of the kinematic hand model against hand-model.md and its conformance vectors."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from grasptrace.errors import GrasptraceError
from grasptrace.hand import (
    CAPSULE_NAMES,
    GLOVE18_COLUMNS,
    GLOVE22_COLUMNS,
    KEYPOINT_NAMES,
    SEGMENT_NAMES,
    SEGMENT_WEIGHTS,
    HandModel,
    glove_to_keypoints_H,
    hand_frames_from_keypoints,
    segments_from_glove,
    segments_from_keypoints,
)
from grasptrace.transforms import apply_transform, make_transform, rot_z


def _cases(spec_dir):
    data = json.loads((spec_dir / "hand-fk-vectors.json").read_text())
    assert data["keypoint_order"] == list(KEYPOINT_NAMES)
    return data["cases"], data["tolerance_m"]


def test_fk_conformance_vectors(spec_dir):
    """Every case of hand-fk-vectors.json within 1e-9 m."""
    cases, tol = _cases(spec_dir)
    assert tol == 1e-9 and len(cases) == 62
    for case in cases:
        cols = GLOVE18_COLUMNS if case["sensors"] == 18 else GLOVE22_COLUMNS
        glove = np.deg2rad([case["glove_deg"][c] for c in cols])
        model = HandModel(case["hand"], case["hand_length"], case["hand_breadth"])
        kp = glove_to_keypoints_H(glove[None, :], model)
        err = np.abs(kp[0] - np.array(case["keypoints_H"])).max()
        assert err <= tol, (case["name"], err)


def test_fk_vectorized_equals_per_frame(spec_dir):
    """A batch gives the same keypoints as one frame at a time."""
    cases, tol = _cases(spec_dir)
    right18 = [c for c in cases if c["sensors"] == 18 and c["hand"] == "right"]
    model = HandModel("right", right18[0]["hand_length"], right18[0]["hand_breadth"])
    right18 = [c for c in right18 if c["hand_length"] == model.hand_length]
    glove = np.deg2rad([[c["glove_deg"][k] for k in GLOVE18_COLUMNS] for c in right18])
    batch = glove_to_keypoints_H(glove, model)
    expected = np.array([c["keypoints_H"] for c in right18])
    assert np.abs(batch - expected).max() <= tol
    single = glove_to_keypoints_H(glove[3], model)
    assert single.shape == (21, 3)
    assert np.allclose(single, batch[3], atol=0, rtol=0)


def test_left_hand_is_mirror_of_right():
    rng = np.random.default_rng(1)
    glove = np.deg2rad(rng.uniform(0, 60, size=(5, 22)))
    right = glove_to_keypoints_H(glove, HandModel("right"))
    left = glove_to_keypoints_H(glove, HandModel("left"))
    assert np.allclose(left * [1, -1, 1], right, atol=1e-15)


def test_fk_flat_hand_lengths():
    """With the hand flat, the middle finger's tip lies at the summed lengths along +x."""
    model = HandModel(hand_length=0.2, hand_breadth=0.09)
    kp = glove_to_keypoints_H(np.zeros(18), model)
    assert np.allclose(kp[12], [0.2 * (0.446 + 0.277 + 0.170 + 0.108), 0, 0], atol=1e-12)
    # Bone lengths are preserved under any flexion.
    kp2 = glove_to_keypoints_H(np.deg2rad(np.full(18, 50.0)), model)
    for i, j in [(9, 10), (10, 11), (11, 12), (1, 2), (2, 3), (3, 4)]:
        assert np.isclose(np.linalg.norm(kp[j] - kp[i]), np.linalg.norm(kp2[j] - kp2[i]))


def test_fk_rejects_wrong_shapes():
    with pytest.raises(GrasptraceError, match=r"\(n, 18\) or \(n, 22\)"):
        glove_to_keypoints_H(np.zeros((3, 17)))
    with pytest.raises(GrasptraceError, match="side"):
        HandModel("both")
    with pytest.raises(GrasptraceError, match="hand_length"):
        HandModel(hand_length=1.9)


def test_flexion_moves_fingers_palmar():
    """Positive flexion moves the tips toward -z (palmar) for both hands, by the bone lengths.

    The index MCP flexed 45° alone (PIP 0, so DIP 0): the straight finger of length
    (0.265 + 0.143 + 0.097) HL turns about the MCP (0.447 HL, ±0.251 HB) toward the palm.
    """
    glove = np.zeros((1, 18))
    glove[0, GLOVE18_COLUMNS.index("index_mcp")] = np.deg2rad(45)
    hl, hb = 0.19, 0.085
    length = (0.265 + 0.143 + 0.097) * hl
    for side, y in (("right", 0.251 * hb), ("left", -0.251 * hb)):
        kp = glove_to_keypoints_H(glove, HandModel(side))
        s = np.sqrt(0.5)
        np.testing.assert_allclose(kp[0, 8], [0.447 * hl + length * s, y, -length * s], atol=1e-12)
        np.testing.assert_allclose(kp[0, 5], [0.447 * hl, y, 0.0], atol=1e-12)


def test_hand_frames_from_fk_keypoints_recover_pose():
    """H built from keypoints of a flat hand equals the pose used to place them."""
    model = HandModel()
    kp_H = glove_to_keypoints_H(np.zeros((2, 18)), model)
    T_W_H = make_transform(rot_z(np.array([0.3, -1.2])), np.array([[0.1, 0.2, 0.3], [0, 0, 1]]))
    kp_W = apply_transform(T_W_H, kp_H)
    T, valid = hand_frames_from_keypoints(kp_W, "right")
    assert valid.all()
    # With a flat hand, middle_mcp lies on +x of H and the palm plane is z = 0.
    assert np.allclose(T, T_W_H, atol=1e-12)
    kp_left = kp_W.copy()
    T_l, _ = hand_frames_from_keypoints(kp_left * [1, 1, 1], "left")
    assert np.allclose(T_l[:, :3, 2], -T_W_H[:, :3, 2], atol=1e-12)


def test_hand_frames_missing_keypoints_marked_invalid():
    kp = glove_to_keypoints_H(np.zeros((3, 18)))
    kp[1, 17] = np.nan
    T, valid = hand_frames_from_keypoints(kp)
    assert valid.tolist() == [True, False, True]
    assert np.array_equal(T[1], np.eye(4))


def test_segments_geometry_and_weights():
    model = HandModel(hand_breadth=0.0935)  # 10 % broader: radii scale with the breadth
    glove = np.deg2rad(np.tile([20.0] * 18, (2, 1)))
    T = np.repeat(np.eye(4)[None], 2, axis=0)
    T[1, :3, 3] = [1.0, 2.0, 3.0]
    kp, seg = segments_from_glove(glove, T, model)
    assert len(SEGMENT_NAMES) == 16 and SEGMENT_NAMES[0] == "palm"
    assert seg.a.shape == (2, 15, 3) and seg.palm.shape == (2, 4, 3)
    assert np.allclose(seg.radius[CAPSULE_NAMES.index("thumb_mc")], 0.0132)
    assert np.isclose(seg.palm_half_thickness, 0.0154)
    assert seg.valid.all()
    # index_dist runs from index_dip to index_tip.
    i = CAPSULE_NAMES.index("index_dist")
    assert np.allclose(seg.a[:, i], kp[:, 7]) and np.allclose(seg.b[:, i], kp[:, 8])
    assert np.allclose(seg.palm[1, 2], [0.05 * 0.19 + 1, -0.35 * 0.0935 + 2, 3])
    # Pad vectors are unit, perpendicular to the bones; lateral completes the frame.
    bone = seg.b - seg.a
    assert np.allclose(np.linalg.norm(seg.pad, axis=-1), 1)
    assert np.allclose(np.sum(seg.pad * bone, axis=-1), 0, atol=1e-12)
    assert np.allclose(np.sum(seg.lateral * seg.pad, axis=-1), 0, atol=1e-12)
    assert SEGMENT_WEIGHTS.tolist() == [0.7, 0.5, 0.5, 1.0] + [0.5, 0.7, 1.0] * 4


@pytest.mark.parametrize("side", ["right", "left"])
def test_segments_pad_estimate_matches_fk(side):
    """The keypoint path's pad estimate is exact for curled fingers (their bones span the
    flexion plane) and for straight fingers without splay and arch."""
    rng = np.random.default_rng(3)
    model = HandModel(side)
    n = 8
    glove = np.deg2rad(rng.uniform(0, 20, size=(n, 18)))
    for name in GLOVE18_COLUMNS:
        if name.endswith(("_mcp", "_pip")) and not name.startswith("thumb"):
            glove[:, GLOVE18_COLUMNS.index(name)] = np.deg2rad(rng.uniform(20, 95, n))
    T = np.repeat(np.eye(4)[None], n, axis=0)
    kp, exact = segments_from_glove(glove, T, model)
    est = segments_from_keypoints(kp, T, model)
    assert np.allclose(est.pad[:, 3:], exact.pad[:, 3:], atol=1e-9)
    flat = np.zeros((1, 18))
    kp, exact = segments_from_glove(flat, T[:1], model)
    est = segments_from_keypoints(kp, T[:1], model)
    assert np.allclose(est.pad[:, 3:], exact.pad[:, 3:], atol=1e-12)
    # Thumb estimate points to the same side as the exact pad.
    kp, exact = segments_from_glove(glove, T, model)
    est = segments_from_keypoints(kp, T, model)
    assert np.all(np.sum(est.pad[:, :3] * exact.pad[:, :3], axis=-1) > 0)


def test_a_frame_without_palm_keypoints_is_invalid_without_a_warning():
    kp = glove_to_keypoints_H(np.zeros((1, 18)))[None][0]
    kp = np.concatenate([kp, kp]).copy()
    kp[1, [0, 5, 9, 13, 17]] = np.nan  # the second frame has no palm keypoint
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        seg = segments_from_keypoints(kp, np.repeat(np.eye(4)[None], 2, axis=0))
    assert seg.valid[0].all()
    assert not seg.valid[1, SEGMENT_NAMES.index("palm")]


def test_segments_missing_keypoints():
    kp = glove_to_keypoints_H(np.zeros((1, 18)))[None][0]
    kp = kp.copy()
    kp[0, 8] = np.nan  # index tip missing
    T = np.eye(4)[None]
    seg = segments_from_keypoints(kp, T)
    names = np.array(SEGMENT_NAMES)
    assert names[~seg.valid[0]].tolist() == ["index_dist"]


def test_segments_transformed_and_frame():
    glove = np.deg2rad(np.full((3, 18), 30.0))
    T = np.repeat(np.eye(4)[None], 3, axis=0)
    _, seg = segments_from_glove(glove, T)
    M = make_transform(rot_z(0.7), [0.1, 0, 0])
    moved = seg.transformed(M)
    assert np.allclose(moved.a, apply_transform(M, seg.a))
    assert np.allclose(moved.pad, seg.pad @ M[:3, :3].T)
    one = moved.frame(2)
    assert one.n == 1 and np.array_equal(one.palm[0], moved.palm[2])
