"""Tests of the exact point-to-segment-surface distances."""

from __future__ import annotations

import numpy as np
import pytest

from grasptrace import hand
from grasptrace.proximity import (
    GeometryInputError,
    aligned_box_penetration_depths,
    box_penetration_depths,
    box_surface_distances,
    capsule_surface_distances,
    nearest_contacts,
    palm_surface_distances,
    point_triangle_closest,
    segment_surface_distances,
)


def _dense_triangle(A, B, C, n=601):
    u, v = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    keep = u + v <= 1
    return A + u[keep, None] * (B - A) + v[keep, None] * (C - A)


def test_capsule_analytic_distances():
    a, b, r = np.array([0.0, 0, 0]), np.array([0.1, 0, 0]), 0.01
    pts = np.array(
        [[0.05, 0.03, 0.0], [0.13, 0.0, 0.04], [-0.03, 0.0, 0.0], [0.05, 0.0, 0.004], [0.02, 0, 0]]
    )
    d = capsule_surface_distances(pts, a, b, r)
    assert np.allclose(d, [0.02, 0.04, 0.02, -0.006, -0.01], atol=1e-15)


def test_capsule_zero_length_is_a_sphere_and_batches_broadcast():
    pts = np.array([[0.0, 0.0, 0.05], [0.03, 0.04, 0.0]])
    d = capsule_surface_distances(pts, np.zeros(3), np.zeros(3), 0.01)
    assert np.allclose(d, [0.04, 0.04], atol=1e-15)
    a = np.zeros((4, 2, 3))
    b = np.zeros((4, 2, 3))
    b[..., 0] = 0.1
    out = capsule_surface_distances(pts, a, b, np.array([0.01, 0.02]))
    assert out.shape == (4, 2, 2)
    assert np.allclose(out[:, 1, 0], 0.03)


def test_capsule_nan_geometry_is_inf_not_nan():
    a = np.array([[0.0, 0, 0], [np.nan, 0, 0]])
    b = np.array([[0.1, 0, 0], [0.1, 0, 0]])
    d = capsule_surface_distances(np.array([[0.0, 0.02, 0.0]]), a, b, 0.01)
    assert np.isclose(d[0, 0], 0.01) and d[1, 0] == np.inf


def test_point_triangle_matches_dense_sampling():
    rng = np.random.default_rng(1)
    A, B, C = rng.normal(size=(3, 3))
    P = rng.normal(size=(100, 3)) * 1.5
    S = _dense_triangle(A, B, C)
    ref = np.min(np.linalg.norm(P[:, None] - S[None], axis=-1), axis=1)
    closest, d = point_triangle_closest(P, A, B, C)
    spacing = np.max(np.linalg.norm([B - A, C - A, C - B], axis=1)) / 600
    assert np.all(d <= ref + 1e-12) and np.all(ref - d < spacing)
    assert np.allclose(np.linalg.norm(closest - P, axis=1), d, atol=1e-14)


def test_palm_planar_square_slab():
    palm = np.array([[0.1, 0.05, 0], [0.1, -0.05, 0], [0.0, -0.05, 0], [0.0, 0.05, 0]])
    h = 0.014
    pts = np.array(
        [[0.05, 0.0, 0.03], [0.05, 0.0, -0.02], [0.13, 0.0, 0.04], [0.05, 0.0, 0.005],
         [0.05, 0.08, 0.0], [0.02, 0.04, 0.0]]
    )  # fmt: skip
    d = palm_surface_distances(pts, palm, h)
    assert np.allclose(d, [0.016, 0.006, 0.05 - h, -0.009, 0.03 - h, -h], atol=1e-15)


def test_palm_non_planar_uses_the_two_spec_triangles():
    rng = np.random.default_rng(2)
    palm = np.array([[0.09, 0.02, 0], [0.07, -0.035, 0], [0.01, -0.03, -0.012], [0.01, 0.02, 0]])
    S = np.concatenate(
        [_dense_triangle(palm[0], palm[1], palm[2]), _dense_triangle(palm[0], palm[2], palm[3])]
    )
    P = rng.uniform([-0.02, -0.06, -0.04], [0.12, 0.05, 0.04], size=(60, 3))
    ref = np.min(np.linalg.norm(P[:, None] - S[None], axis=-1), axis=1) - 0.01
    d = palm_surface_distances(P, palm, 0.01)
    assert np.all(d <= ref + 1e-12) and np.all(ref - d < 2e-4)
    # The other diagonal would give a different slab: the split matters.
    alt = palm_surface_distances(P, palm[[1, 2, 3, 0]], 0.01)
    assert np.abs(alt - d).max() > 1e-3


def _grasp_segments():
    deg = dict(thumb_rotate=60, thumb_mcp=20, index_mcp=40, index_pip=60, middle_mcp=30)
    glove = np.deg2rad([deg.get(c, 0.0) for c in hand.GLOVE18_COLUMNS])
    _, segs = hand.segments_from_glove(glove[None], np.eye(4)[None])
    return segs


def test_segment_surface_distances_match_the_primitives_and_mask_invalid():
    segs = _grasp_segments()
    rng = np.random.default_rng(3)
    P = rng.uniform([-0.02, -0.06, -0.08], [0.2, 0.08, 0.04], size=(50, 3))
    d = segment_surface_distances(segs, P)
    assert d.shape == (1, 16, 50)
    assert np.array_equal(d[0, 1:], capsule_surface_distances(P, segs.a[0], segs.b[0], segs.radius))
    assert np.array_equal(
        d[0, 0], palm_surface_distances(P, segs.palm[0], segs.palm_half_thickness)
    )
    kp = hand.glove_to_keypoints_H(np.zeros(18))[None].copy()
    kp[0, 8] = np.nan  # index tip missing: index_dist invalid
    T = np.eye(4)[None]
    broken = hand.segments_from_keypoints(kp, T)
    db = segment_surface_distances(broken, P)
    k = hand.SEGMENT_INDEX["index_dist"]
    assert np.all(db[0, k] == np.inf) and np.all(np.isfinite(np.delete(db[0], k, axis=0)))


def test_nearest_contacts_hand_points_lie_on_the_surface():
    segs = _grasp_segments()
    rng = np.random.default_rng(4)
    P = rng.uniform([-0.02, -0.06, -0.08], [0.2, 0.08, 0.04], size=(300, 3))
    nc = nearest_contacts(segs, P)
    d = segment_surface_distances(segs, P)[0]
    assert np.array_equal(nc.distance, d.min(axis=1))
    assert np.array_equal(nc.distance, d[np.arange(16), nc.point_index])
    gap = np.linalg.norm(P[nc.point_index] - nc.hand_point, axis=1)
    assert np.allclose(gap, np.abs(nc.distance), atol=1e-12)
    # Each hand point is on its segment's surface (surface distance 0).
    on = segment_surface_distances(segs, nc.hand_point)[0]
    assert np.allclose(np.diag(on), 0.0, atol=1e-12)


def test_nearest_contacts_invalid_segments_and_errors():
    kp = hand.glove_to_keypoints_H(np.zeros(18))[None].copy()
    kp[0, 17] = np.nan  # little_mcp: palm and little_prox invalid
    segs = hand.segments_from_keypoints(kp, np.eye(4)[None])
    nc = nearest_contacts(segs, np.array([[0.1, 0.0, -0.03]]))
    bad = [hand.SEGMENT_INDEX["palm"], hand.SEGMENT_INDEX["little_prox"]]
    assert not nc.valid[bad].any() and nc.valid.sum() == 14
    assert np.all(nc.distance[bad] == np.inf) and np.all(nc.point_index[bad] == -1)
    assert np.all(np.isnan(nc.hand_point[bad])) and np.all(np.isfinite(nc.hand_point[nc.valid]))
    with pytest.raises(GeometryInputError, match="at least one"):
        nearest_contacts(segs, np.zeros((0, 3)))
    with pytest.raises(GeometryInputError, match="shape"):
        segment_surface_distances(segs, np.zeros((4, 2)))
    with pytest.raises(GeometryInputError, match="finite"):
        capsule_surface_distances(np.array([[np.nan, 0, 0]]), np.zeros(3), np.ones(3), 0.01)


def test_segment_kernel_is_bit_identical_to_the_plain_formula():
    # The in-place kernel must give exactly the plain expression's values (the search's
    # brute-force equivalence and every caller rely on one rounding).
    from grasptrace.proximity import _inv_or_zero, _segment_sq

    rng = np.random.default_rng(3)
    p = rng.normal(scale=0.1, size=(3, 5000))
    a = rng.normal(scale=0.1, size=(3, 5000))
    d = rng.normal(scale=0.05, size=(3, 5000))
    d[:, :10] = 0.0  # zero-length bones
    inv = _inv_or_zero(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    sq, t = _segment_sq(*p, *a, *d, inv)
    vx, vy, vz = p - a
    t_ref = np.clip((vx * d[0] + vy * d[1] + vz * d[2]) * inv, 0.0, 1.0)
    ex, ey, ez = vx - t_ref * d[0], vy - t_ref * d[1], vz - t_ref * d[2]
    assert np.array_equal(t, t_ref)
    assert np.array_equal(sq, ex * ex + ey * ey + ez * ez)
    # Scalars and broadcasting (points (m,) against geometry (k, 1)) work as before.
    s0, _ = _segment_sq(0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0)
    assert s0 == 0.0
    sq2, _ = _segment_sq(p[0], p[1], p[2], a[0, :4, None], a[1, :4, None], a[2, :4, None],
                         d[0, :4, None], d[1, :4, None], d[2, :4, None], inv[:4, None])  # fmt: skip
    assert sq2.shape == (4, 5000)


def test_box_penetration_depths_are_the_deepest_inside_distance():
    """The depth-only twin of box_surface_distances: max(0, -min distance) per box, for
    rotated boxes and, with R None, for boxes along the frame's axes; 0 with nothing inside."""
    rng = np.random.default_rng(7)
    pts = rng.uniform(-0.05, 0.05, size=(4, 1, 300, 3))  # a batch of point sets
    R = np.stack([np.linalg.qr(rng.normal(size=(3, 3)))[0] for _ in range(4 * 3)])
    R = R.reshape(4, 3, 3, 3)
    c = rng.uniform(-0.02, 0.02, size=(4, 3, 3))
    h = rng.uniform(0.005, 0.03, size=(4, 3, 3))
    d = box_surface_distances(pts, R, c, h)  # (4, 3, 300)
    np.testing.assert_allclose(box_penetration_depths(pts, R, c, h),
                               np.maximum(-d.min(axis=-1), 0.0), rtol=0, atol=1e-15)  # fmt: skip
    eye = np.broadcast_to(np.eye(3), R.shape)
    d0 = box_surface_distances(pts, eye, c, h)
    np.testing.assert_allclose(box_penetration_depths(pts, None, c, h),
                               np.maximum(-d0.min(axis=-1), 0.0), rtol=0, atol=1e-15)  # fmt: skip
    # a point 2 mm inside the +x face of a 10-mm box, another outside: depth 2 mm
    q = np.array([[0.003, 0.0, 0.0], [0.02, 0.0, 0.0]])
    assert box_penetration_depths(q, None, np.zeros(3), np.full(3, 0.005)) == pytest.approx(0.002)
    assert box_penetration_depths(q[1:], None, np.zeros(3), np.full(3, 0.005)) == 0.0
    with pytest.raises(GeometryInputError):
        box_penetration_depths(np.full((2, 3), np.nan), None, np.zeros(3), np.ones(3))


def test_aligned_box_penetration_depths_equal_the_dense_evaluation_to_the_bit():
    """Each point set against its own axis-aligned boxes, evaluated only in the boxes'
    thinnest slabs: bit for bit the dense box_penetration_depths, points inside, on faces
    and outside alike; 0 where nothing is inside; bad shapes and NaN refused."""
    rng = np.random.default_rng(11)
    f, b, m = 7, 4, 400
    pts = rng.uniform(-0.05, 0.05, size=(f, m, 3))
    c = rng.uniform(-0.02, 0.02, size=(f, b, 3))
    h = np.array([[0.011, 0.004, 0.019], [0.011, 0.004, 0.019], [0.04, 0.065, 0.03],
                  [0.0, 0.01, 0.01]])  # fmt: skip
    # points exactly on a face and exactly at a centre
    pts[0, 0] = c[0, 0] + np.array([0.0, 0.004, 0.0])
    pts[1, 1] = c[1, 2]
    dense = box_penetration_depths(pts[:, None], None, c, np.broadcast_to(h, c.shape))
    got = aligned_box_penetration_depths(pts, c, h)
    assert got.shape == (f, b)
    assert np.array_equal(got, dense)
    assert got[1, 2] == pytest.approx(0.03)  # the centre of the palm-like box: its least half
    assert (got > 0).sum() > 5 and (got == 0).sum() > 3  # both kinds were tested
    assert np.array_equal(aligned_box_penetration_depths(pts + 1.0, c, h), np.zeros((f, b)))
    with pytest.raises(GeometryInputError):
        aligned_box_penetration_depths(pts[0], c, h)
    with pytest.raises(GeometryInputError):
        aligned_box_penetration_depths(np.full_like(pts, np.nan), c, h)
    with pytest.raises(GeometryInputError):
        aligned_box_penetration_depths(pts, c, -h)
