"""Tests of the candidate rotations of the Pass-2 search."""

from __future__ import annotations

import numpy as np
import pytest

from grasptrace.errors import ConfigError
from grasptrace.rotations import (
    axis_angle_matrices,
    candidate_rotations,
    candidate_set,
    icosahedron_face_axes,
)
from grasptrace.transforms import rotation_angle


def test_face_axes_are_80_distinct_unit_vectors_in_antipodal_pairs():
    axes = icosahedron_face_axes()
    assert axes.shape == (80, 3)
    assert np.allclose(np.linalg.norm(axes, axis=1), 1.0, atol=1e-15)
    cos = axes @ axes.T
    np.fill_diagonal(cos, -2.0)
    assert cos.max() < np.cos(np.deg2rad(15.0))  # distinct: neighbours ~20 degrees apart
    # Every axis has its antipode in the set.
    anti = np.min(np.linalg.norm(axes[:, None] + axes[None], axis=-1), axis=1)
    assert np.all(anti < 1e-12)
    assert np.allclose(axes.sum(axis=0), 0.0, atol=1e-12)


def test_face_axes_cover_the_sphere_evenly():
    axes = icosahedron_face_axes()
    # Geodesic subdivision: neighbour angles within 19-22 degrees; no direction far from all.
    cos = axes @ axes.T
    np.fill_diagonal(cos, -2.0)
    nearest = np.rad2deg(np.arccos(cos.max(axis=1)))
    assert 18.0 < nearest.min() and nearest.max() < 22.0
    rng = np.random.default_rng(0)
    v = rng.normal(size=(2000, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    # The farthest directions are the 42 tessellation vertices, ~19.5 degrees from a centre.
    assert np.rad2deg(np.arccos((v @ axes.T).max(axis=1))).max() < 20.5


def test_candidate_count_order_and_angles():
    cs = candidate_set()
    assert len(cs) == 4161 and cs.n_steps == 52
    assert np.array_equal(cs.R[0], np.eye(3))
    assert cs.angle[0] == 0.0 and np.all(cs.axis[0] == 0.0) and cs.axis_index[0] == -1
    assert np.isclose(np.rad2deg(cs.angle.max()), 59.8, atol=1e-12)
    # Candidate 1 + i * 52 + (k - 1) is k * 1.15 degrees about axis i.
    i, k = 17, 30
    j = 1 + i * 52 + (k - 1)
    assert cs.axis_index[j] == i and cs.step_index[j] == k
    assert np.isclose(np.rad2deg(cs.angle[j]), 1.15 * k, atol=1e-12)
    assert np.allclose(cs.R[j] @ cs.axes[i], cs.axes[i], atol=1e-15)
    assert np.allclose(rotation_angle(cs.R[1:]), cs.angle[1:], atol=1e-12)
    angles = np.rad2deg(cs.angle[1:53])
    assert np.allclose(angles, 1.15 * np.arange(1, 53), atol=1e-12)


def test_candidates_are_rotations():
    R = candidate_rotations()
    assert R.shape == (4161, 3, 3)
    eye = np.einsum("nji,njk->nik", R, R)
    assert np.abs(eye - np.eye(3)).max() < 1e-14
    assert np.allclose(np.linalg.det(R), 1.0, atol=1e-14)
    R[0, 0, 0] = 5.0  # a copy: the cached set is untouched
    assert candidate_set().R[0, 0, 0] == 1.0


def test_rotation_about_the_antipode_is_the_inverse():
    cs = candidate_set()
    axes = cs.axes
    i = 0
    i_anti = int(np.argmin(np.linalg.norm(axes + axes[i], axis=1)))
    k = 10
    Ra = cs.R[1 + i * 52 + k - 1]
    Rb = cs.R[1 + i_anti * 52 + k - 1]
    assert np.allclose(Ra @ Rb, np.eye(3), atol=1e-12)


def test_axis_angle_matrices_right_handed():
    R = axis_angle_matrices(np.array([0.0, 0.0, 1.0]), np.pi / 2)
    assert np.allclose(R @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)


def test_other_steps_and_bad_config():
    cs = candidate_set(step_deg=1.2, max_deg=60.0)
    assert cs.n_steps == 50 and len(cs) == 4001
    with pytest.raises(ConfigError, match="step_deg"):
        candidate_set(step_deg=0.0)
    with pytest.raises(ConfigError, match="max_deg"):
        candidate_set(max_deg=np.nan)
