"""Tests of grasptrace.registration (3DTM) on synthetic range images of known scenes."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from grasptrace.elevation import difference_regions, elevation_map, fit_table_plane, largest_region
from grasptrace.errors import ConfigError, GrasptraceError
from grasptrace.registration import (
    RegistrationConfig,
    initial_poses,
    localize,
    localize_best,
    lorentzian,
    register,
)
from grasptrace.surface import oriented_points_from_mesh
from grasptrace.transforms import invert_transform, make_transform, rot_x, rot_y, rot_z

BOX = (0.10, 0.06, 0.04)
CAMERA = np.array([0.35, -0.45, 0.65])


# ---------------------------------------------------------------------------------------------
# A small exact range renderer: table plane z = 0 plus meshes, rays through pixel centres.


def _look_at(camera_W: np.ndarray, target_W: np.ndarray) -> np.ndarray:
    z = target_W - camera_W
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    return make_transform(np.stack([x, np.cross(z, x), z], axis=1), camera_W)


def _ray_depth(o: np.ndarray, d: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Nearest hit parameter of rays o + s d with triangles (Moller-Trumbore); inf if none."""
    v0, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    tvec = o - v0
    qvec = np.cross(tvec, e1)
    out = np.full(d.shape[0], np.inf)
    for a in range(0, d.shape[0], 2048):  # chunks bound the (rays, faces) temporaries
        dd = d[a : a + 2048]
        pvec = np.cross(dd[:, None, :], e2[None])
        det = np.einsum("rfi,fi->rf", pvec, e1)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            u = np.einsum("rfi,fi->rf", pvec, tvec) * inv
            v = np.einsum("ri,fi->rf", dd, qvec) * inv
            s = np.einsum("fi,fi->f", e2, qvec)[None] * inv
        hit = (np.abs(det) > 1e-14) & (u >= 0) & (v >= 0) & (u + v <= 1) & (s > 1e-9)
        out[a : a + 2048] = np.where(hit, s, np.inf).min(axis=1)
    return out


def _render(meshes_W, camera=CAMERA, target=(0.0, 0.0, 0.0), size=(320, 240), f=420.0, noise=0.0,
            outliers=0, rng=0):  # fmt: skip
    """World points of a range image of the table z = 0 and the meshes (camera-z noise)."""
    gen = np.random.default_rng(rng)
    T_W_C = _look_at(np.asarray(camera, float), np.asarray(target, float))
    w, h = size
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    d_C = np.stack([(u - w / 2) / f, (v - h / 2) / f, np.ones_like(u)], -1).reshape(-1, 3)
    d_W = d_C @ T_W_C[:3, :3].T  # scaled so the ray parameter is the camera z
    o = T_W_C[:3, 3]
    with np.errstate(divide="ignore"):
        s = -o[2] / d_W[:, 2]
    depth = np.where(s > 0, s, np.inf)
    for mesh in meshes_W:
        vC = (mesh.vertices - o) @ T_W_C[:3, :3]
        uu, vv = vC[:, 0] / vC[:, 2] * f + w / 2, vC[:, 1] / vC[:, 2] * f + h / 2
        uf, vf = u.ravel(), v.ravel()
        cand = np.flatnonzero(
            (uf >= uu.min() - 1)
            & (uf <= uu.max() + 1)
            & (vf >= vv.min() - 1)
            & (vf <= vv.max() + 1)
        )
        depth[cand] = np.minimum(depth[cand], _ray_depth(o, d_W[cand], mesh.triangles))
    ok = np.isfinite(depth)
    z = depth[ok] + noise * gen.standard_normal(ok.sum())
    pts = o + d_W[ok] * z[:, None]
    if outliers:
        idx = gen.choice(pts.shape[0], outliers, replace=False)
        pts[idx] += gen.uniform(-0.05, 0.05, (outliers, 3))
    return pts


def _posed(mesh: trimesh.Trimesh, T: np.ndarray) -> trimesh.Trimesh:
    out = mesh.copy()
    out.apply_transform(T)
    return out


def _box_errors(T_true: np.ndarray, T_est: np.ndarray) -> tuple[float, float]:
    """Position error (m) and rotation error (deg) modulo the box's 180-degree symmetries."""
    dT = invert_transform(T_true) @ T_est
    syms = [np.eye(3), rot_x(np.pi), rot_y(np.pi), rot_z(np.pi)]
    ang = min(Rotation.from_matrix(S.T @ dT[:3, :3]).magnitude() for S in syms)
    return float(np.linalg.norm(dT[:3, 3])), float(np.degrees(ang))


def _axis_error_deg(T_true: np.ndarray, T_est: np.ndarray) -> float:
    """Angle (deg) between the objects' z axes, sign ignored (a cylinder's axis)."""
    c = abs(T_true[:3, 2] @ T_est[:3, 2])
    return float(np.degrees(np.arccos(min(c, 1.0))))


@pytest.fixture(scope="module")
def box_model():
    return oriented_points_from_mesh(trimesh.creation.box(BOX))


@pytest.fixture(scope="module")
def cylinder_mesh():
    return trimesh.creation.cylinder(radius=0.03, height=0.12, sections=48)


# ---------------------------------------------------------------------------------------------


def test_lorentzian_values():
    sigma = 0.002
    np.testing.assert_allclose(lorentzian([0.0, sigma, 2 * sigma], sigma), np.log([1, 1.5, 3]))


def test_register_recovers_box_pose_from_perturbed_starts(box_model):
    T_true = make_transform(rot_z(0.4), [0.03, -0.02, BOX[2] / 2])
    box_mesh = trimesh.creation.box(BOX)
    pts = _render([_posed(box_mesh, T_true)], noise=0.001, outliers=300, rng=1)
    rng = np.random.default_rng(0)
    for _ in range(4):
        axis = rng.normal(size=3)
        dR = Rotation.from_rotvec(axis / np.linalg.norm(axis) * np.radians(20)).as_matrix()
        T0 = make_transform(dR @ T_true[:3, :3], T_true[:3, 3] + rng.uniform(-0.02, 0.02, 3))
        res = register(box_model, pts, T0, CAMERA)
        dp, da = _box_errors(T_true, res.T_W_O)
        assert dp < 0.0015 and da < 1.5
        assert res.converged and res.warnings == ()
        assert res.inlier_fraction > 0.85
        assert 0.0004 < res.rms < 0.0012  # about the 1 mm sensor noise (inlier RMS)
        assert res.sigma_final == RegistrationConfig().sigma_end


def test_register_exact_data_gives_exact_pose(box_model):
    T_true = make_transform(rot_z(-0.3), [0.0, 0.01, BOX[2] / 2])
    pts = _render([_posed(trimesh.creation.box(BOX), T_true)], noise=0.0)
    T0 = make_transform(rot_z(-0.2) @ rot_x(0.05), [0.005, 0.0, BOX[2] / 2 + 0.004])
    res = register(box_model, pts, T0, CAMERA)
    dp, da = _box_errors(T_true, res.T_W_O)
    assert dp < 2e-4 and da < 0.1
    assert res.rms < 1e-4


def test_several_initial_poses_keep_the_best(box_model):
    T_true = make_transform(rot_z(0.2), [0.0, 0.0, BOX[2] / 2])
    pts = _render([_posed(trimesh.creation.box(BOX), T_true)], noise=0.001, rng=2)
    wrong = make_transform(rot_x(np.pi / 2) @ rot_z(0.2), [0.0, 0.0, BOX[1] / 2])
    near = make_transform(rot_z(0.3), [0.005, 0.0, BOX[2] / 2])
    res = register(box_model, pts, np.stack([wrong, near]), CAMERA)
    assert res.initial_index == 1
    assert res.candidate_score.shape == (2,) and res.candidate_score[1] < res.candidate_score[0]
    dp, da = _box_errors(T_true, res.T_W_O)
    assert dp < 0.0015 and da < 1.5


def test_localize_standing_cylinder_axis_and_position(cylinder_mesh):
    model = oriented_points_from_mesh(cylinder_mesh)
    T_true = make_transform(np.eye(3), [0.02, 0.03, 0.06])
    pts = _render([_posed(cylinder_mesh, T_true)], noise=0.001, outliers=200, rng=3)
    plane = fit_table_plane(pts, rng=0)
    res = localize(model, pts, np.array([0.03, 0.02, 0.0]), CAMERA, plane)
    assert res.converged
    assert _axis_error_deg(T_true, res.T_W_O) < 1.5
    assert np.linalg.norm(res.T_W_O[:3, 3] - T_true[:3, 3]) < 0.002


def test_localize_box_on_its_side_picks_the_right_initial_pose(box_model):
    # standing on its 10 x 4 cm face: the middle principal axis (6 cm) is vertical
    T_true = make_transform(rot_z(0.5) @ rot_x(np.pi / 2), [-0.02, 0.01, BOX[1] / 2])
    pts = _render([_posed(trimesh.creation.box(BOX), T_true)], noise=0.001, outliers=200, rng=4)
    plane = fit_table_plane(pts, rng=0)
    res = localize(box_model, pts, np.array([-0.015, 0.015, 0.0]), CAMERA, plane)
    assert res.initial_index == 1  # principal axes by decreasing variance: 10, 6, 4 cm
    assert res.converged
    dp, da = _box_errors(T_true, res.T_W_O)
    assert dp < 0.002 and da < 2.0


def test_localize_without_table_plane_keeps_the_table(box_model):
    T_true = make_transform(rot_z(-0.8), [0.01, 0.02, BOX[2] / 2])
    pts = _render([_posed(trimesh.creation.box(BOX), T_true)], noise=0.001, rng=9)
    res = localize(box_model, pts, np.array([0.015, 0.02, 0.0]), CAMERA)
    dp, da = _box_errors(T_true, res.T_W_O)
    assert res.converged and dp < 0.002 and da < 2.0


def test_localize_cylinder_lying_on_its_side(cylinder_mesh):
    model = oriented_points_from_mesh(cylinder_mesh)
    T_true = make_transform(rot_z(-0.7) @ rot_y(np.pi / 2), [0.0, -0.01, 0.03])
    pts = _render([_posed(cylinder_mesh, T_true)], noise=0.001, outliers=200, rng=5)
    plane = fit_table_plane(pts, rng=0)
    res = localize(model, pts, np.array([0.005, -0.005, 0.0]), CAMERA, plane)
    assert res.initial_index != 0  # pose 0 stands the cylinder on its axis
    assert res.converged
    assert _axis_error_deg(T_true, res.T_W_O) < 2.0
    assert np.linalg.norm(res.T_W_O[:3, 3] - T_true[:3, 3]) < 0.002


def test_initial_poses_rest_on_the_table_at_the_gross_position(box_model):
    g = np.array([0.1, -0.05, 0.02])
    poses = initial_poses(box_model, g)
    assert poses.shape == (3, 4, 4)
    heights = [BOX[0] / 2, BOX[1] / 2, BOX[2] / 2]  # axis i vertical: half its extent up
    for i, T in enumerate(poses):
        p = box_model.points @ T[:3, :3].T + T[:3, 3]
        assert p[:, 2].min() == pytest.approx(g[2], abs=1e-9)
        np.testing.assert_allclose(p.mean(axis=0)[:2], g[:2], atol=1e-9)
        # principal axes of sampled points: within a degree of the box's axes
        assert abs(T[:3, :3] @ np.eye(3)[:, i] @ [0, 0, 1]) > np.cos(np.radians(1.0))
        assert p[:, 2].max() - g[2] == pytest.approx(2 * heights[i], abs=1e-3)
    # mutually orthogonal vertical axes: each pose puts a different object axis upward
    ups = np.array([np.abs(T[:3, :3].T @ [0, 0, 1]) for T in poses])
    np.testing.assert_allclose(ups, np.eye(3), atol=0.02)
    assert len(initial_poses(box_model, g, yaw_offsets_deg=(0.0, 90.0))) == 6


def test_model_that_fits_nowhere_is_reported(box_model):
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.025)
    pts = _render([_posed(sphere, make_transform(np.eye(3), [0.0, 0.0, 0.025]))], noise=0.001)
    plane = fit_table_plane(pts, rng=0)
    big = oriented_points_from_mesh(trimesh.creation.box((0.24, 0.16, 0.12)))
    res = localize(big, pts, np.zeros(3), CAMERA, plane)
    assert not res.converged
    assert res.inlier_fraction < RegistrationConfig().min_inlier_fraction
    assert any("rejected" in w or "failed" in w for w in res.warnings)
    # nothing above the table near the gross position
    res = localize(box_model, pts, np.array([0.2, 0.15, 0.0]), CAMERA, plane)
    assert not res.converged and res.rms is None and res.iterations == 0
    assert "failed" in res.warnings[0]
    # register() started far from every range point
    res = register(box_model, pts, make_transform(np.eye(3), [1.0, 1.0, 1.0]), CAMERA)
    assert not res.converged and res.n_inliers == 0 and res.rms is None
    assert res.warnings[0].startswith("3DTM failed: only 0 model points")


def test_localize_best_chooses_the_right_model(box_model, cylinder_mesh):
    cyl = oriented_points_from_mesh(cylinder_mesh)
    T_true = make_transform(np.eye(3), [0.0, 0.0, 0.06])
    pts = _render([_posed(cylinder_mesh, T_true)], noise=0.001, rng=6)
    plane = fit_table_plane(pts, rng=0)
    choice = localize_best({"box": box_model, "cylinder": cyl}, pts, np.zeros(3), CAMERA, plane)
    assert choice.name == "cylinder"
    assert choice.scores["cylinder"] > choice.scores["box"]
    assert set(choice.results) == {"box", "cylinder"}
    assert _axis_error_deg(T_true, choice.result.T_W_O) < 1.5


def test_pipeline_from_elevation_difference(box_model):
    """Before/after images -> gross position -> 3DTM pose."""
    box_mesh = trimesh.creation.box(BOX)
    T_before = make_transform(rot_z(0.3), [-0.04, 0.03, BOX[2] / 2])
    T_after = make_transform(rot_z(-0.6), [0.08, -0.05, BOX[2] / 2])
    before = _render([_posed(box_mesh, T_before)], noise=0.001, rng=7)
    after = _render([_posed(box_mesh, T_after)], noise=0.001, rng=8)
    plane = fit_table_plane(before, rng=0)
    bounds = (-0.2, -0.15, 0.2, 0.15)
    regions = difference_regions(
        elevation_map(before, plane, bounds=bounds), elevation_map(after, plane, bounds=bounds)
    )
    taken, _ = largest_region(regions, "taken")
    assert np.linalg.norm(taken.centroid_W[:2] - T_before[:2, 3]) < 0.01
    res = localize(box_model, before, taken.centroid_W, CAMERA, plane)
    dp, da = _box_errors(T_before, res.T_W_O)
    assert res.converged and dp < 0.0015 and da < 1.5


def test_bad_inputs_raise(box_model):
    pts = np.random.default_rng(0).random((100, 3))
    with pytest.raises(GrasptraceError, match="rigid"):
        register(box_model, pts, np.diag([2.0, 1.0, 1.0, 1.0]), CAMERA)
    with pytest.raises(GrasptraceError, match=r"\(4, 4\)"):
        register(box_model, pts, np.eye(3), CAMERA)
    with pytest.raises(GrasptraceError, match="camera_center_W"):
        register(box_model, pts, np.eye(4), np.zeros(2))
    with pytest.raises(GrasptraceError, match="none"):
        register(box_model, np.full((4, 3), np.nan), np.eye(4), CAMERA)
    with pytest.raises(ConfigError, match="sigma_end"):
        RegistrationConfig(sigma_start=0.001, sigma_end=0.002)
    with pytest.raises(ConfigError, match="selection"):
        RegistrationConfig(selection="best")


def test_non_finite_scene_points_are_dropped_with_a_warning(box_model):
    T_true = make_transform(np.eye(3), [0.0, 0.0, BOX[2] / 2])
    pts = _render([_posed(trimesh.creation.box(BOX), T_true)], noise=0.0)
    pts = np.vstack([pts, np.full((5, 3), np.nan)])
    res = register(box_model, pts, T_true, CAMERA)
    assert res.warnings[0].startswith("5 non-finite")
    assert _box_errors(T_true, res.T_W_O)[0] < 2e-4


def test_initial_poses_rest_a_square_stick_on_a_face():
    # Across a square stick every direction has the same variance: principal axes alone
    # would stand it on an edge (top at width * sqrt 2); the face normals decide instead.
    w = 0.025
    stick = oriented_points_from_mesh(trimesh.creation.box((0.24, w, w)))
    poses = initial_poses(stick, np.zeros(3))
    tops = [(stick.points @ T[:3, :3].T + T[:3, 3])[:, 2].max() for T in poses]
    assert tops[0] == pytest.approx(0.24, abs=1e-3)
    np.testing.assert_allclose(tops[1:], [w, w], atol=1e-3)


def test_localize_best_on_the_points_that_are_gone():
    # A key standing in a holder that stays: on the whole image the holder wins and the key's
    # fit is pulled onto the holder's walls; on the points gone after the task (the key
    # above the holder), with the rest as occluders that hide the key's foot, the key is
    # found where it stood.
    hold, key = (0.06, 0.05, 0.02), (0.03, 0.004, 0.055)
    hold_mesh, key_mesh = trimesh.creation.box(hold), trimesh.creation.box(key)
    T_hold = make_transform(rot_z(0.2), [0.0, 0.0, hold[2] / 2])
    T_key = make_transform(rot_z(0.2), [0.0, 0.0, key[2] / 2])
    before = _render([_posed(hold_mesh, T_hold), _posed(key_mesh, T_key)], noise=0.0005, rng=11)
    plane = fit_table_plane(before, rng=0)
    models = {"holder": oriented_points_from_mesh(hold_mesh),
              "key": oriented_points_from_mesh(key_mesh)}  # fmt: skip
    g = np.zeros(3)
    whole = localize_best(models, before, g, CAMERA, plane, top_height=key[2])
    # On the whole image no fit of either model reaches the measured top (the key's are
    # pulled onto the holder's walls): none converges, and the key's resting pose that
    # matches the top is kept, unconfirmed.
    assert whole.name == "key" and not whole.result.converged
    assert any("kept the resting pose" in w for w in whole.results["key"].warnings)
    assert not whole.results["holder"].converged
    is_gone = before[:, 2] > hold[2] + 0.004
    gone, stayed = before[is_gone], before[~is_gone]
    choice = localize_best(models, gone, g, CAMERA, plane, top_height=key[2], occluders_W=stayed)
    assert choice.name == "key" and choice.result.converged
    dp, da = _box_errors(T_key, choice.result.T_W_O)
    assert dp < 0.002 and da < 3.0
    # without the occluders the key's hidden foot counts against the right pose
    blind = localize(models["key"], gone, g, CAMERA, plane, top_height=key[2])
    assert blind.candidate_inlier_fraction[0] < choice.result.inlier_fraction - 0.15
    with pytest.raises(GrasptraceError, match="occluders_W"):
        register(models["key"], gone, T_key, CAMERA, occluders_W=stayed[:, :2])


def test_localize_with_the_top_height_keeps_a_plate_upright():
    # A thin plate standing on its edge, seen mostly from its top edge: lying flat fits the
    # few points as well, but the elevation map says how high the object stood.
    size = (0.03, 0.003, 0.055)
    mesh = trimesh.creation.box(size)
    model = oriented_points_from_mesh(mesh)
    T_true = make_transform(rot_z(1.1), [0.0, 0.0, size[2] / 2])
    pts = _render([_posed(mesh, T_true)], noise=0.0005, rng=12)
    plane = fit_table_plane(pts, rng=0)
    res = localize(model, pts, np.zeros(3), CAMERA, plane, top_height=0.055)
    top = (model.points @ res.T_W_O[:3, :3].T + res.T_W_O[:3, 3])[:, 2].max()
    assert top == pytest.approx(0.055, abs=0.004)
    assert res.initial_index == 0  # the 5.5 cm axis vertical
    assert res.candidate_score.shape == (3,)
    with pytest.raises(GrasptraceError, match="top_height"):
        localize(model, pts, np.zeros(3), CAMERA, plane, top_height=float("nan"))


def test_a_face_the_sensor_lost_does_not_pull_the_fit(box_model):
    # Range sensors lose the returns of faces seen nearly edge-on. Remove one visible side
    # face's returns: its model points must not latch onto the table or the top face.
    T_true = make_transform(rot_z(0.4), [0.03, -0.02, BOX[2] / 2])
    box_mesh = trimesh.creation.box(BOX)
    pts = _render([_posed(box_mesh, T_true)], noise=0.001, rng=13)
    p_O = (pts - T_true[:3, 3]) @ T_true[:3, :3]
    on_face = (np.abs(p_O[:, 1] + BOX[1] / 2) < 0.002) & (np.abs(p_O[:, 2]) < BOX[2] / 2 - 0.001)
    assert on_face.sum() > 50  # the face was seen
    pts = pts[~on_face]
    plane = fit_table_plane(pts, rng=0)
    g = T_true[:3, 3] + [0.005, 0.005, 0.0]
    res = localize(box_model, pts, g, CAMERA, plane)
    dp, da = _box_errors(T_true, res.T_W_O)
    # The lost face leaves the box free to slide along its normal but for the top's edge.
    assert res.converged and dp < 0.0035 and da < 1.0
    ungated = localize(
        box_model, pts, g, CAMERA, plane, config=RegistrationConfig(normal_gate_cos=-1)
    )
    assert _box_errors(T_true, ungated.T_W_O)[0] > dp
    with pytest.raises(ConfigError, match="normal_gate_cos"):
        RegistrationConfig(normal_gate_cos=1.5)


def test_no_fit_on_a_few_top_edge_points_keeps_the_resting_pose_that_matches_the_top():
    # A thin blade seen edge-on in a holder: only a row of points along its top edge is left
    # (too few for any fit). The resting pose whose top matches the region's is kept, and of
    # two models the one that can stand that high is chosen.
    blade, holder = (0.03, 0.003, 0.06), (0.055, 0.027, 0.02)
    models = {
        "holder": oriented_points_from_mesh(trimesh.creation.box(holder)),
        "blade": oriented_points_from_mesh(trimesh.creation.box(blade)),
    }
    yaw = 0.4
    u = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    s = np.linspace(-0.013, 0.013, 14)
    edge = np.array([0.01, 0.02, 0.0]) + s[:, None] * u + np.array([0.0, 0.0, blade[2]])
    plane = fit_table_plane(
        np.column_stack([np.random.default_rng(3).uniform(-0.2, 0.2, (4000, 2)), np.zeros(4000)]),
        rng=0,
    )
    choice = localize_best(models, edge, edge.mean(axis=0), CAMERA, plane, top_height=blade[2])
    assert choice.name == "blade"
    res = choice.result
    assert not res.converged
    assert any("kept the resting pose" in w for w in res.warnings)
    T = res.T_W_O
    top = (models["blade"].points @ T[:3, :3].T + T[:3, 3])[:, 2].max()
    assert top == pytest.approx(blade[2], abs=1e-6)
    # standing on its 6 cm axis, its 3 cm axis along the edge, centred under it
    assert abs(T[:3, 2] @ [0, 0, 1]) == pytest.approx(1.0, abs=1e-6)
    assert abs(T[:3, 0] @ u) == pytest.approx(1.0, abs=0.01)
    assert np.linalg.norm(T[:2, 3] - edge.mean(axis=0)[:2]) < 0.002


def test_without_a_fit_the_pose_the_camera_saw_through_loses():
    # A blade standing in its holder: too few top-edge points for any fit. The holder, stood
    # on its end, reaches the blade's top too and its kept pose overlaps the holder's own top
    # face, so it explained more points; but the camera saw the holder's top 4 cm below where
    # that pose puts it, and the before image's map says so.
    blade = (0.03, 0.003, 0.06)
    models = {
        "holder": oriented_points_from_mesh(trimesh.creation.box((0.062, 0.012, 0.02))),
        "blade": oriented_points_from_mesh(trimesh.creation.box(blade)),
    }
    yaw = 0.4
    u, v = np.array([np.cos(yaw), np.sin(yaw), 0.0]), np.array([-np.sin(yaw), np.cos(yaw), 0.0])
    c = np.array([0.01, 0.02, 0.0])
    edge = c + np.linspace(-0.013, 0.013, 14)[:, None] * u + [0.0, 0.0, blade[2]]
    gx, gy = (g.ravel() for g in np.meshgrid(np.arange(-0.018, 0.018, 0.002),
                                             np.arange(-0.006, 0.006, 0.002)))  # fmt: skip
    top = (c + gx[:, None] * u + gy[:, None] * v + [0.0, 0.0, 0.02])[np.abs(gy) > 0.002]
    table = np.column_stack(
        [np.random.default_rng(3).uniform(-0.2, 0.2, (20000, 2)), np.zeros(20000)]
    )
    d = table[:, :2] - c[:2]
    table = table[~((np.abs(d @ u[:2]) < 0.018) & (np.abs(d @ v[:2]) < 0.006))]
    pts = np.vstack([table, top, edge])
    plane = fit_table_plane(table, rng=0)
    g = edge.mean(axis=0)
    old = localize_best(models, pts, g, CAMERA, plane, top_height=blade[2])
    assert old.name == "holder"  # without the map: the more points explained
    emap = elevation_map(pts, plane, 0.003)
    choice = localize_best(models, pts, g, CAMERA, plane, top_height=blade[2], free_space=emap)
    assert choice.name == "blade"
    assert not any(r.converged for r in choice.results.values())
    with pytest.raises(ConfigError, match="free_space_tolerance"):
        RegistrationConfig(free_space_tolerance=0.0)


def test_a_block_nearly_as_wide_as_tall_is_not_fitted_turned_over():
    # 48 x 104 x 51 mm: turned 90° about its long axis it fits the visible faces nearly as
    # well, floating 2 mm over the table; with the top height known the resting fit wins.
    size = (0.0484, 0.1037, 0.0507)
    mesh = trimesh.creation.box(size)
    model = oriented_points_from_mesh(mesh)
    T_true = make_transform(rot_z(1.48), [-0.015, 0.086, size[2] / 2])
    g = T_true[:3, 3] * [1, 1, 0]
    pts = _render([_posed(mesh, T_true)], target=g, size=(640, 480), f=525.0, noise=0.0005, rng=14)
    plane = fit_table_plane(pts, rng=0)
    res = localize(model, pts, g, CAMERA, plane, top_height=size[2] + 0.001)
    assert res.converged
    assert abs(res.T_W_O[:3, 2] @ [0.0, 0.0, 1.0]) > 0.99  # its 51 mm axis stands up
    low = (model.points @ res.T_W_O[:3, :3].T + res.T_W_O[:3, 3])[:, 2].min()
    assert abs(low) < 0.001
    loose = localize(model, pts, g, CAMERA, plane, config=RegistrationConfig(support_slack=1.0),
                     top_height=size[2] + 0.001)  # fmt: skip
    assert abs(loose.T_W_O[:3, 2] @ [0.0, 0.0, 1.0]) < 0.1  # without the rule: turned over
    with pytest.raises(ConfigError, match="support_slack"):
        RegistrationConfig(support_slack=-0.001)


def test_a_cap_on_its_jar_is_found_with_the_stack_top_and_the_fingertips():
    # No taken region (the cap was turned in place): fitted only on the table, the cap has
    # nowhere to go and the jar wins; raised to the top under the fingertips, and chosen by
    # the fingertips' nearness, the cap is found on its jar.
    jar_h, cap_h, r_cap = 0.095, 0.026, 0.035
    jar = trimesh.creation.cylinder(radius=r_cap - 0.003, height=jar_h, sections=48)
    cap = trimesh.creation.cylinder(radius=r_cap, height=cap_h, sections=48)
    T_jar = make_transform(np.eye(3), [0.02, 0.05, jar_h / 2])
    T_cap = make_transform(rot_z(0.3), [0.02, 0.05, jar_h + cap_h / 2])
    g = np.array([0.02, 0.05, 0.0])
    pts = _render([_posed(jar, T_jar), _posed(cap, T_cap)], target=g, size=(640, 480), f=525.0,
                  noise=0.0005, rng=15)  # fmt: skip
    plane = fit_table_plane(pts, rng=0)
    models = {"jar": oriented_points_from_mesh(jar), "cap": oriented_points_from_mesh(cap)}
    ang = np.linspace(0, 2 * np.pi, 4, endpoint=False)
    tips = g + np.column_stack([(r_cap + 0.008) * np.cos(ang), (r_cap + 0.008) * np.sin(ang),
                                np.full(4, jar_h + cap_h / 2)])  # fmt: skip
    top = jar_h + cap_h
    flat = localize_best(models, pts, g, CAMERA, plane)
    assert flat.name == "jar"
    choice = localize_best(models, pts, g, CAMERA, plane, top_height=top, stacked=True,
                           near_W=tips)  # fmt: skip
    assert choice.name == "cap" and choice.result.converged
    centre = (
        choice.result.T_W_O[:3, :3] @ models["cap"].points.mean(axis=0) + choice.result.T_W_O[:3, 3]
    )
    assert np.linalg.norm(centre - T_cap[:3, 3]) < 0.0015
    assert abs(choice.result.T_W_O[:3, 2] @ [0.0, 0.0, 1.0]) > 0.999
    with pytest.raises(GrasptraceError, match="top_height"):
        localize(models["cap"], pts, g, CAMERA, plane, stacked=True)
    # In this noise draw the cap's fit dithers between neighbouring matches at the last σ:
    # counted as converged it is found, otherwise the jar is kept.
    pts = _render([_posed(jar, T_jar), _posed(cap, T_cap)], target=g, size=(640, 480), f=525.0,
                  noise=0.0005, rng=17)  # fmt: skip
    plane = fit_table_plane(pts, rng=0)
    kw = {"top_height": top, "stacked": True, "near_W": tips}
    assert localize_best(models, pts, g, CAMERA, plane, **kw).name == "cap"
    strict = RegistrationConfig(dither_iterations=10**6)
    assert localize_best(models, pts, g, CAMERA, plane, config=strict, **kw).name == "jar"
    with pytest.raises(ConfigError, match="dither_iterations"):
        RegistrationConfig(dither_iterations=0)
