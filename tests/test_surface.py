"""Tests of grasptrace.surface: Poisson-disk oriented points."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from grasptrace.errors import GrasptraceError
from grasptrace.surface import (
    OrientedPoints,
    _greedy_min_distance,
    crop_near,
    normals_from_points,
    object_spacing,
    oriented_points_from_mesh,
)

BOX_EXTENTS = np.array([0.10, 0.06, 0.04])


def _box() -> trimesh.Trimesh:
    return trimesh.creation.box(BOX_EXTENTS)


def test_object_spacing_clips_diagonal_over_40():
    # diagonal 0.2 m -> 5 mm, inside the clip range
    mid = trimesh.creation.box((0.2 / np.sqrt(3),) * 3)
    assert object_spacing(mid) == pytest.approx(0.005, rel=1e-9)
    assert object_spacing(trimesh.creation.box((0.02, 0.02, 0.02))) == 0.004
    assert object_spacing(trimesh.creation.box((0.5, 0.4, 0.3))) == 0.0075


def test_points_are_at_least_spacing_apart_and_on_the_surface():
    op = oriented_points_from_mesh(_box(), spacing=0.005)
    assert op.spacing == 0.005
    d, _ = cKDTree(op.points).query(op.points, k=2)
    assert d[:, 1].min() >= 0.005
    # on the surface of the box: some coordinate at +-half extent, all within it
    half = BOX_EXTENTS / 2
    on_face = np.isclose(np.abs(op.points), half, atol=1e-12).any(axis=1)
    assert on_face.all()
    assert (np.abs(op.points) <= half + 1e-12).all()


def test_points_cover_the_surface():
    mesh = _box()
    op = oriented_points_from_mesh(mesh, spacing=0.005)
    probe, _ = trimesh.sample.sample_surface_even(mesh, 3000, seed=3)
    d, _ = cKDTree(op.points).query(probe)
    # a maximal greedy packing leaves no surface point farther than ~spacing from a kept point
    assert d.max() < 0.005 * 1.25
    # and is dense: a random packing keeps at least ~0.5 points per spacing^2 of area
    assert len(op) > 0.5 * mesh.area / 0.005**2


def test_normals_are_unit_outward_face_normals_even_for_inverted_mesh():
    mesh = _box()
    mesh.invert()  # inward winding: must be repaired on a copy
    faces_before = mesh.faces.copy()
    op = oriented_points_from_mesh(mesh, spacing=0.006)
    np.testing.assert_array_equal(mesh.faces, faces_before)  # the input is untouched
    np.testing.assert_allclose(np.linalg.norm(op.normals, axis=1), 1.0, atol=1e-12)
    half = BOX_EXTENTS / 2
    # each point's normal is the axis of the face it lies on, pointing away from the centre
    axis = np.argmax(np.abs(op.points) / half, axis=1)
    expected = np.zeros_like(op.points)
    expected[np.arange(len(op)), axis] = np.sign(op.points[np.arange(len(op)), axis])
    np.testing.assert_allclose(op.normals, expected, atol=1e-9)


def test_cylinder_normals_radial_on_side():
    mesh = trimesh.creation.cylinder(radius=0.03, height=0.1, sections=64)
    op = oriented_points_from_mesh(mesh)
    side = np.abs(op.points[:, 2]) < 0.05 - 1e-9
    radial = op.points[side, :2] / np.linalg.norm(op.points[side, :2], axis=1, keepdims=True)
    cos = np.einsum("ij,ij->i", op.normals[side, :2], radial)
    assert cos.min() > np.cos(np.pi / 64) - 1e-9  # faceted: within half a facet
    caps = ~side
    np.testing.assert_allclose(op.normals[caps, 2], np.sign(op.points[caps, 2]), atol=1e-9)


def test_default_spacing_and_cache_returns_same_object():
    mesh = _box()
    a = oriented_points_from_mesh(mesh)
    b = oriented_points_from_mesh(mesh.copy())
    assert a is b
    assert a.spacing == object_spacing(mesh)
    assert not a.points.flags.writeable
    c = oriented_points_from_mesh(mesh, spacing=0.007)
    assert c is not a and c.spacing == 0.007


def test_open_mesh_still_gives_points():
    plane = trimesh.Trimesh(
        vertices=[[0, 0, 0], [0.1, 0, 0], [0.1, 0.1, 0], [0, 0.1, 0]], faces=[[0, 1, 2], [0, 2, 3]]
    )
    op = oriented_points_from_mesh(plane, spacing=0.005)
    np.testing.assert_allclose(op.points[:, 2], 0.0)
    np.testing.assert_allclose(op.normals, np.tile([0.0, 0.0, 1.0], (len(op), 1)))


def test_bad_meshes_raise():
    empty = trimesh.Trimesh(vertices=np.zeros((0, 3)), faces=np.zeros((0, 3), dtype=int))
    with pytest.raises(GrasptraceError, match="faces"):
        oriented_points_from_mesh(empty)
    flat = trimesh.Trimesh(vertices=[[0, 0, 0], [1, 0, 0], [2, 0, 0]], faces=[[0, 1, 2]])
    with pytest.raises(GrasptraceError, match="area"):
        oriented_points_from_mesh(flat)
    with pytest.raises(GrasptraceError, match="spacing"):
        oriented_points_from_mesh(_box(), spacing=0.0)
    with pytest.raises(GrasptraceError, match="Trimesh"):
        oriented_points_from_mesh(np.zeros((3, 3)))


def test_greedy_equals_sequential_pass():
    rng = np.random.default_rng(5)
    pts = rng.random((600, 3)) * 0.1
    r = 0.012
    kept: list[int] = []
    for i in range(len(pts)):  # reference: the plain sequential greedy
        if all(np.linalg.norm(pts[i] - pts[j]) > r for j in kept):
            kept.append(i)
    np.testing.assert_array_equal(_greedy_min_distance(pts, r), kept)


def test_oriented_points_validation():
    with pytest.raises(GrasptraceError, match=r"\(m, 3\)"):
        OrientedPoints(np.zeros((4, 3)), np.zeros((3, 3)), 0.005)
    with pytest.raises(GrasptraceError, match="spacing"):
        OrientedPoints(np.zeros((1, 3)), np.ones((1, 3)), -1.0)


def test_normals_from_points_plane_faces_viewpoint():
    rng = np.random.default_rng(1)
    xy = rng.random((500, 2))
    tilt = np.array([0.1, -0.2])
    pts = np.column_stack([xy, xy @ tilt])  # the plane z = 0.1 x - 0.2 y
    n = normals_from_points(pts, viewpoint=np.array([0.5, 0.5, -3.0]), k=10)
    expected = np.array([tilt[0], tilt[1], -1.0]) / np.linalg.norm([tilt[0], tilt[1], -1.0])
    np.testing.assert_allclose(n, np.tile(expected, (500, 1)), atol=1e-9)


def _crop_brute_force(points, centres, radius):
    """The points within radius of any centre, one point and one centre at a time."""
    kept = []
    for p in points:
        for c in np.atleast_2d(centres):
            if np.sqrt(sum((p[j] - c[j]) ** 2 for j in range(3))) <= radius:
                kept.append(p)
                break
    return np.array(kept).reshape(-1, 3)


@pytest.mark.parametrize("n_centres", [1, 2, 8, 9, 40])
def test_crop_near_matches_a_brute_force_loop(n_centres):
    rng = np.random.default_rng(17)
    points = rng.uniform(-0.3, 0.3, (600, 3))
    points[::50] = np.nan  # missing range readings are never kept
    centres = rng.uniform(-0.2, 0.2, (n_centres, 3))
    got = crop_near(points, centres, 0.12)
    want = _crop_brute_force(points, centres, 0.12)
    assert 0 < len(got) < 600
    np.testing.assert_array_equal(got, want)


def test_crop_near_edges():
    pts = np.array([[0.1, 0.0, 0.0], [0.0, 0.25, 0.0], [0.5, 0.0, 0.0]])
    # A single (3,) centre; a point at exactly the radius is kept, in both code paths.
    np.testing.assert_array_equal(crop_near(pts, np.zeros(3), 0.1), pts[:1])
    far = np.full((20, 3), 9.0)
    np.testing.assert_array_equal(crop_near(pts, np.vstack([far, np.zeros(3)]), 0.25), pts[:2])
    assert crop_near(pts[:0], np.zeros(3), 1.0).shape == (0, 3)
    with pytest.raises(GrasptraceError, match="radius"):
        crop_near(pts, np.zeros(3), -1.0)
    with pytest.raises(GrasptraceError, match="centres"):
        crop_near(pts, np.zeros((2, 2)), 1.0)
