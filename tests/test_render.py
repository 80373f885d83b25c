"""Tests of the ray-cast range images: known depths, surfaces, occlusion, noise and dropout."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from grasptrace.simulate.render import backproject, camera_rays, default_camera, render_depth
from grasptrace.transforms import make_transform, rot_z

SCALE = 0.0001
EXACT = {"depth_noise_m": 0.0, "dropout": 0.0}


def small_camera(**kw):
    return default_camera(width=160, height=120, fx=130.0, fy=130.0, **kw)


def test_default_camera_straight_down_matches_the_spec_example():
    K, T = default_camera(look_at=(0, 0, 0), distance=1.0, elevation_deg=90.0)
    expected = [[1, 0, 0, 0], [0, -1, 0, 0], [0, 0, -1, 1.0], [0, 0, 0, 1]]
    np.testing.assert_allclose(T, expected, atol=1e-12)
    assert K == {"fx": 525.0, "fy": 525.0, "cx": 319.5, "cy": 239.5, "width": 640, "height": 480}


def test_default_camera_axes():
    K, T = default_camera(look_at=(0.1, 0.2, 0.0), distance=0.8, elevation_deg=60.0)
    R, p = T[:3, :3], T[:3, 3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    # optical axis through the target, at 60 deg below the horizontal; image x horizontal
    np.testing.assert_allclose(p + 0.8 * R[:, 2], [0.1, 0.2, 0.0], atol=1e-12)
    assert R[2, 2] == pytest.approx(-np.sin(np.radians(60)))
    assert R[2, 0] == pytest.approx(0.0, abs=1e-12)
    assert R[2, 1] < 0  # image +y points down in the world


def test_plane_at_known_depth_straight_down():
    K, T = small_camera(distance=0.8, elevation_deg=90.0)
    depth = render_depth([], K, T, table_extent=((-5, 5), (-5, 5)), rng=0, **EXACT)
    assert depth.shape == (120, 160) and depth.dtype == np.uint16
    assert np.all(depth == 8000)


def test_tilted_plane_depth_is_exact_per_pixel():
    K, T = small_camera(distance=1.0, elevation_deg=50.0)
    depth = render_depth(
        [],
        K,
        T,
        table_height=0.02,
        table_extent=((-3, 3), (-3, 3)),
        rng=0,
        grazing_angle_deg=89.9,
        **EXACT,
    )
    D = camera_rays(K) @ T[:3, :3].T
    z_true = (0.02 - T[2, 3]) / D[..., 2]
    assert np.all(depth > 0)
    assert np.max(np.abs(depth * SCALE - z_true)) <= SCALE / 2 + 1e-12
    pts = backproject(depth, SCALE, K, T)
    assert np.max(np.abs(pts[:, 2] - 0.02)) < 2 * SCALE


def test_table_extent_limits_the_table():
    K, T = small_camera(distance=1.0, elevation_deg=90.0)
    depth = render_depth([], K, T, table_extent=((-0.1, 0.1), (-0.2, 0.2)), rng=0, **EXACT)
    pts = backproject(depth, SCALE, K, T)
    assert np.all(np.abs(pts[:, 0]) <= 0.1 + 1e-3) and np.all(np.abs(pts[:, 1]) <= 0.2 + 1e-3)
    # the rectangle covers 0.2 x 0.4 m at 1 m: 26 x 52 pixels at f = 130
    assert abs(np.count_nonzero(depth) - 26 * 52) < 2 * (26 + 52)


BOX_SIZE = np.array([0.12, 0.08, 0.06])
T_W_BOX = make_transform(rot_z(0.5), [0.02, -0.03, 0.03])


def box_on_table():
    box = trimesh.creation.box(BOX_SIZE)
    box.apply_transform(T_W_BOX)
    return box


def box_surface_distance(points_W):
    """Exact distance of points from the surface of the box (|signed distance|)."""
    p = (points_W - T_W_BOX[:3, 3]) @ T_W_BOX[:3, :3]
    q = np.abs(p) - BOX_SIZE / 2
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    inside = np.minimum(np.max(q, axis=1), 0.0)
    return np.abs(outside + inside)


@pytest.mark.parametrize("noise", [0.0, 0.0015])
def test_box_backprojects_onto_its_faces(noise):
    K, T = default_camera(distance=0.7, elevation_deg=55.0, azimuth_deg=-60.0)
    box = box_on_table()
    depth = render_depth([box], K, T, rng=3, depth_noise_m=noise, dropout=0.0)
    pts = backproject(depth, SCALE, K, T)
    # the noise std at 0.7 m is noise * 0.49; quantization adds at most SCALE/2 along z
    tol = 5 * noise * 0.49 + SCALE
    # (trimesh.proximity needs rtree, not installed: the box's exact distance function instead)
    on_box = box_surface_distance(pts) < tol
    on_table = np.abs(pts[:, 2]) < tol
    assert np.all(on_box | on_table)  # every reading lies on the box or on the table
    assert np.count_nonzero(on_box & (pts[:, 2] > 0.01)) > 2000  # the box is seen
    if noise == 0.0:
        # the box top (z = 0.06) is seen and has the box's footprint
        top = pts[np.abs(pts[:, 2] - 0.06) < 1e-3]
        local = (top[:, :2] - [0.02, -0.03]) @ rot_z(0.5)[:2, :2]
        assert np.all(np.abs(local) <= [0.06 + 2e-3, 0.04 + 2e-3])
        assert np.ptp(local[:, 0]) > 0.11 and np.ptp(local[:, 1]) > 0.07


def test_occlusion_nearest_surface_wins_in_any_order():
    K, T = small_camera(distance=1.0, elevation_deg=90.0)
    low = trimesh.creation.box((0.3, 0.3, 0.1))
    low.apply_translation([0, 0, 0.05])  # top at z = 0.1: depth 0.9
    high = trimesh.creation.box((0.1, 0.1, 0.3))
    high.apply_translation([0, 0, 0.15])  # top at z = 0.3: depth 0.7
    a = render_depth([low, high], K, T, rng=0, **EXACT)
    b = render_depth([high, low], K, T, rng=0, **EXACT)
    assert np.array_equal(a, b)
    assert a[60, 80] == 7000  # centre pixel: the tall box in front of the wide one
    # the tall box's top (+-0.05 m at 0.7 m: +-9.3 px about the principal point (79.5, 59.5))
    # is whole, with no holes along its diagonal seam, and ends where it should
    assert np.all(a[51:69, 71:89] == 7000)
    assert np.all(a[50, 71:89] == 9000) and np.all(a[69, 71:89] == 9000)
    assert np.all(a[51:69, 70] == 9000) and np.all(a[51:69, 89] == 9000)
    assert a[60, 80 + 15] == 9000  # 0.10 m off-axis at 0.9 m: on the wide box, not the tall
    assert a[60, 80 + 70] == 10000  # beyond both boxes: the table at 1 m
    assert a[5, 5] == 10000


def test_grazing_pixels_read_zero():
    # A camera 0.2 m above the table looking almost horizontally: far rays graze the table.
    K, T = small_camera(look_at=(0, 0, 0), distance=1.0, elevation_deg=12.0)
    depth = render_depth(
        [], K, T, table_extent=((-20, 20), (-20, 20)), rng=0, grazing_angle_deg=80.0, **EXACT
    )
    D = camera_rays(K) @ T[:3, :3].T
    incidence = np.degrees(np.arccos(np.abs(D[..., 2]) / np.linalg.norm(D, axis=-1)))
    hits_table = D[..., 2] < 0
    assert np.all(depth[hits_table & (incidence < 79.5)] > 0)
    assert np.all(depth[incidence > 80.5] == 0)
    assert np.count_nonzero(hits_table & (incidence > 80.5)) > 100  # the test sees such pixels


def test_noise_std_grows_with_depth_squared_and_dropout_fraction():
    stds = []
    for distance in (0.5, 1.0):
        K, T = small_camera(distance=distance, elevation_deg=90.0)
        depth = render_depth(
            [], K, T, table_extent=((-5, 5), (-5, 5)), rng=7, depth_noise_m=0.004, dropout=0.0
        )
        stds.append(np.std(depth * SCALE))
    # std(z) = 0.004 (z / 1 m)^2: 0.001 at 0.5 m, 0.004 at 1 m (19200 pixels: ~1 % error)
    assert stds[0] == pytest.approx(0.001, rel=0.05)
    assert stds[1] == pytest.approx(0.004, rel=0.03)
    depth = render_depth(
        [], K, T, table_extent=((-5, 5), (-5, 5)), rng=8, depth_noise_m=0.0, dropout=0.05
    )
    assert np.mean(depth == 0) == pytest.approx(0.05, abs=0.006)
    assert set(np.unique(depth)) == {0, 10000}


def test_rendering_is_deterministic_per_seed():
    K, T = small_camera(distance=0.6)
    box = box_on_table()
    a = render_depth([box], K, T, rng=11)
    b = render_depth([box], K, T, rng=np.random.default_rng(11))
    c = render_depth([box], K, T, rng=12)
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_backproject_matches_the_recording_formula():
    K = {"fx": 500.0, "fy": 400.0, "cx": 1.5, "cy": 0.5, "width": 4, "height": 2}
    T = make_transform(rot_z(np.pi / 2), [1.0, 2.0, 3.0])
    depth = np.zeros((2, 4), np.uint16)
    depth[1, 3] = 2000
    (p,) = backproject(depth, 0.001, K, T)
    z = 2.0
    p_C = np.array([(3 - 1.5) * z / 500.0, (1 - 0.5) * z / 400.0, z])
    np.testing.assert_allclose(p, rot_z(np.pi / 2) @ p_C + [1, 2, 3], atol=1e-12)


def cylinder_surface_distance(points, radius, height):
    """Distance of points from the surface of a z-axis cylinder standing on z = 0."""
    r = np.linalg.norm(points[:, :2], axis=1)
    dr, dz = r - radius, np.abs(points[:, 2] - height / 2) - height / 2
    outside = np.hypot(np.maximum(dr, 0), np.maximum(dz, 0))
    return np.abs(outside + np.minimum(np.maximum(dr, dz), 0))


def test_thin_triangles_and_back_face_culling():
    # a finely faceted cylinder: long thin side triangles and cap fans
    cyl = trimesh.creation.cylinder(radius=0.04, height=0.1, sections=400)
    cyl.apply_translation([0, 0, 0.05])
    K, T = default_camera(distance=0.5, elevation_deg=50.0)
    culled = render_depth([cyl], K, T, table_extent=None, rng=0, **EXACT)
    both = render_depth([cyl], K, T, table_extent=None, rng=0, cull_back_faces=False, **EXACT)
    assert np.array_equal(culled, both)
    pts = backproject(culled, SCALE, K, T)
    assert len(pts) > 5000
    facet = 0.04 * (1 - np.cos(np.pi / 400))
    assert np.max(cylinder_surface_distance(pts, 0.04, 0.1)) < facet + SCALE
    # an open mesh (one triangle facing away from the camera) is drawn two-sided
    tri = trimesh.Trimesh([[-0.1, -0.1, 0.2], [-0.1, 0.1, 0.2], [0.1, 0.0, 0.2]], [[0, 1, 2]])
    K, T = small_camera(distance=1.0, elevation_deg=90.0)
    for mesh in (tri, trimesh.Trimesh(tri.vertices, [[0, 2, 1]])):
        depth = render_depth([mesh], K, T, table_extent=None, rng=0, **EXACT)
        assert depth[60, 80] == 8000
