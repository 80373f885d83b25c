"""Tests of Pass 3 object motion (analysis.md §5)."""

from __future__ import annotations

import numpy as np
import pytest

from grasptrace.hand import GLOVE18_COLUMNS, HandModel, segments_from_glove
from grasptrace.motion import (
    object_motion,
    propagate_correction,
    smoothed_path,
    weighted_rigid_fit,
)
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


def test_smoothed_path_keeps_smooth_paths_and_quiets_noise():
    """A path of degree ≤ 2 and a half circle keep their lengths; 1 mm of white noise on a
    30-cm line adds 0.41 m to the raw path and < 1 cm to the smoothed one."""
    s = np.linspace(0.0, 1.0, 301)
    line = np.column_stack([0.3 * s, 0 * s, 0 * s])
    quad = np.column_stack([0.3 * s**2, 0.1 * s, 0 * s])
    th = np.pi * s
    arc = np.column_stack([0.1 * np.cos(th), 0.1 * np.sin(th), 0 * s])
    assert smoothed_path(line, window=21) == pytest.approx(0.3, abs=1e-12)
    assert smoothed_path(quad, window=21) == pytest.approx(smoothed_path(quad, window=0), abs=1e-12)
    assert smoothed_path(arc, window=21) == pytest.approx(0.1 * np.pi, rel=1e-5)
    noisy = line + np.random.default_rng(1).normal(0.0, 0.001, line.shape)
    assert smoothed_path(noisy, window=0) > 0.7
    assert smoothed_path(noisy, window=21) == pytest.approx(0.3, abs=0.01)
    assert smoothed_path(line[:1], window=21) == 0.0


@pytest.mark.parametrize("seed", range(3))
def test_glove_noise_does_not_make_a_carried_object_distal(seed):
    """A hand carries a pinched object 30 cm in 3 s at 100 Hz, its glove with 2° of white
    noise per joint: the fingers' jitter in the hand is no distal motion once smoothed (the
    profiles' 0.2 s window, 21 frames); unsmoothed, the jitter's path is the longer."""
    rng = np.random.default_rng(seed)
    n = 300
    s = np.linspace(0.0, 1.0, n)
    s = 3 * s**2 - 2 * s**3  # a reach's smooth speed profile
    T_W_Hs = make_transform(
        rot_z(0.3 * s), np.column_stack([0.3 * s, 0 * s, 0.2 + 0.05 * np.sin(np.pi * s)])
    )
    glove = np.deg2rad(np.full((n, 18), 30.0) + rng.normal(0.0, 2.0, (n, 18)))
    kp, seg = _hand(n, T_W_Hs, glove)
    ids = np.array([3, 6, 9])  # thumb, index, middle distal
    pts = kp[0, [4, 8, 12]]
    T_W_O_k = make_transform(np.eye(3), pts.mean(axis=0))
    kw = dict(k=0, end=n - 1, T_W_O_k=T_W_O_k, contact_segment_ids=ids, contact_points_W=pts)
    smoothed = object_motion(seg, T_W_Hs, window=21, **kw)
    raw = object_motion(seg, T_W_Hs, window=0, **kw)
    assert smoothed.dominant == "proximal"
    assert smoothed.distal_path_m < 0.4 * smoothed.proximal_path_m
    assert raw.dominant == "distal"  # the paper's unsmoothed paths: the failure fixed here
    # the trajectory itself does not depend on how the paths are measured
    assert np.array_equal(smoothed.T_W_Os, raw.T_W_Os)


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
