"""Tests of Pass 3 object motion (analysis.md §5)."""

from __future__ import annotations

import numpy as np

from grasptrace.hand import GLOVE18_COLUMNS, HandModel, segments_from_glove
from grasptrace.motion import object_motion, propagate_correction, weighted_rigid_fit
from grasptrace.transforms import apply_transform, invert_transform, make_transform, rot_x, rot_z


def _hand(n, T_W_Hs, glove=None):
    if glove is None:
        glove = np.deg2rad(np.full((n, 18), 30.0))
    return segments_from_glove(glove, T_W_Hs, HandModel())


def test_rigid_fit_recovers_transform():
    rng = np.random.default_rng(0)
    src = rng.normal(size=(6, 3)) * 0.05
    T = make_transform(rot_z(np.array([0.0, 0.4, -1.0])) @ rot_x(0.3), rng.normal(size=(3, 3)))
    dst = apply_transform(T, np.broadcast_to(src, (3, 6, 3)))
    fit = weighted_rigid_fit(src, dst, np.linspace(0.5, 1.0, 6))
    assert np.allclose(fit, T, atol=1e-10)


def test_rigid_fit_two_points_translation_only():
    src = np.array([[0.0, 0, 0], [0.1, 0, 0]])
    dst = (src + [0.01, 0.02, 0.0])[None]
    fit = weighted_rigid_fit(src, dst, np.ones(2))
    assert np.allclose(fit[0, :3, :3], np.eye(3)) and np.allclose(fit[0, :3, 3], [0.01, 0.02, 0])


def test_object_follows_rigid_hand_motion():
    """Fingers fixed: no distal motion; the object moves exactly with T_W_H (proximal)."""
    n = 50
    s = np.linspace(0, 1, n)
    T_W_Hs = make_transform(rot_z(0.8 * s), np.column_stack([0.3 * s, 0.1 * s, 0.2 + 0 * s]))
    kp, seg = _hand(n, T_W_Hs)
    k = 0
    T_W_O_k = make_transform(np.eye(3), [0.12, -0.01, 0.15])
    ids = np.array([6, 9, 12])  # index, middle, ring distal
    pts = kp[k, [8, 12, 16]]
    m = object_motion(seg, T_W_Hs, k=k, end=n - 1, T_W_O_k=T_W_O_k, contact_segment_ids=ids,
                      contact_points_W=pts)  # fmt: skip
    expected = T_W_Hs @ invert_transform(T_W_Hs[0]) @ T_W_O_k
    assert np.allclose(m.T_W_Os, expected, atol=1e-9)
    assert np.allclose(m.D, np.eye(4), atol=1e-9)
    assert m.dominant == "proximal" and m.distal_path_m < 1e-9


def test_distal_motion_of_fingers_moves_object():
    """Hand still, fingers flex: contact points move in H and carry the object (distal)."""
    n = 40
    T_W_Hs = np.repeat(np.eye(4)[None], n, axis=0)
    glove = np.deg2rad(np.full((n, 18), 20.0))
    for name in ("index_mcp", "middle_mcp", "ring_mcp", "thumb_mcp"):
        glove[:, GLOVE18_COLUMNS.index(name)] = np.deg2rad(np.linspace(10, 40, n))
    kp, seg = _hand(n, T_W_Hs, glove)
    ids = np.array([3, 6, 9, 12])  # thumb_dist, index_dist, middle_dist, ring_dist
    pts = kp[0, [4, 8, 12, 16]]
    T_W_O_k = make_transform(np.eye(3), kp[0, [4, 8, 12, 16]].mean(axis=0))
    m = object_motion(seg, T_W_Hs, k=0, end=n - 1, T_W_O_k=T_W_O_k, contact_segment_ids=ids,
                      contact_points_W=pts)  # fmt: skip
    assert m.dominant == "distal" and m.distal_path_m > 0.01
    # The object's centre follows the contacts' weighted centroid.
    w = np.array([1.0, 1.0, 1.0, 1.0])
    centroid_end = (w @ kp[-1, [4, 8, 12, 16]]) / w.sum()
    centroid_start = (w @ kp[0, [4, 8, 12, 16]]) / w.sum()
    moved = m.T_W_Os[-1, :3, 3] - T_W_O_k[:3, 3]
    assert np.linalg.norm(moved - (centroid_end - centroid_start)) < 0.01


def test_propagate_correction_is_hand_fixed():
    n = 5
    T_W_Hs = make_transform(
        rot_z(np.linspace(0, 1, n)),
        np.column_stack([np.arange(n), 0 * np.arange(n), 0 * np.arange(n)]),
    )
    C = make_transform(rot_x(0.1), [0, 0, 0])
    out = propagate_correction(T_W_Hs, 2, C)
    assert np.allclose(out[2], C @ T_W_Hs[2])
    # The correction in H is the same at every frame.
    rel = invert_transform(T_W_Hs) @ out
    assert np.allclose(rel, rel[2])
