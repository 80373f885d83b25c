"""Tests of grasptrace.robot (analysis.md §8) and grasptrace.feix."""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
import re

import numpy as np
import pytest
import trimesh

from grasptrace.contacts import Contact, ContactWeb
from grasptrace.elevation import TablePlane
from grasptrace.errors import ConfigError, GrasptraceError
from grasptrace.feix import FEIX, feix_block
from grasptrace.fingers import VirtualFinger, VirtualFingers
from grasptrace.proximity import box_surface_distances
from grasptrace.robot import (
    GRIPPERS,
    RobotConfig,
    antipodal,
    closing_axis_angle_deg,
    contact_wrenches,
    epsilon_from_wrenches,
    ferrari_canny_epsilon,
    flat_pads_pair,
    gripper_boxes,
    robot_grasps,
    robot_plan,
)
from grasptrace.surface import OrientedPoints, oriented_points_from_mesh
from grasptrace.taxonomy import LEAVES
from grasptrace.transforms import apply_transform, make_transform, rot_x, rot_z

MU = 0.5
TABLE = TablePlane(np.array([0.0, 0.0, 1.0]), 0.0, np.zeros(0, bool), 0.0, np.eye(4))


def contact(segment, p, n) -> Contact:
    p = np.asarray(p, float)
    return Contact(segment, p, np.asarray(n, float), 0.0, p)


def web_of(*contacts) -> ContactWeb:
    return ContactWeb(tuple(contacts), np.zeros(16, bool), len(contacts), len(contacts))


def fingers_of(*groups) -> VirtualFingers:
    units = tuple(u for m, _ in groups for u in m)
    dirs = np.array([np.asarray(d, float) / np.linalg.norm(d) for m, d in groups for _ in m])
    return VirtualFingers(
        tuple(VirtualFinger(tuple(m), 1.0, np.asarray(d, float)) for m, d in groups),
        1.0,
        True,
        units,
        dirs,
    )


# --------------------------------------------------------------------------- box distances


def test_box_distances_are_exact_on_faces_edges_corners_and_inside():
    R = rot_z(0.3)[:3, :3]
    c = np.array([0.1, -0.2, 0.05])
    h = np.array([0.01, 0.02, 0.03])
    local = np.array(
        [[0.0, 0.0, 0.0], [0.015, 0.0, 0.0], [0.015, 0.025, 0.0], [0.015, 0.025, 0.034],
         [0.0, 0.019, 0.0], [0.01, 0.0, 0.0]]
    )  # fmt: skip
    expected = [-0.01, 0.005, math.hypot(0.005, 0.005), math.sqrt(0.005**2 * 2 + 0.004**2),
                -0.001, 0.0]  # fmt: skip
    d = box_surface_distances(local @ R.T + c, R, c, h)
    np.testing.assert_allclose(d, expected, atol=1e-15)
    # batches of boxes broadcast: (2, m)
    pts = local @ R.T + c
    d2 = box_surface_distances(pts, np.stack([R, R]), np.stack([c, c]), np.stack([h, h]))
    np.testing.assert_allclose(d2, [expected, expected], atol=1e-15)


# --------------------------------------------------------------------------- quality


def test_antipodal_box_squeezed_across_its_faces_and_two_contacts_on_one_face():
    a = 0.02
    assert antipodal([0, a, 0], [0, 1, 0], [0, -a, 0], [0, -1, 0], friction=MU)
    # two contacts on one face push the same way: never antipodal
    assert not antipodal([0.01, a, 0], [0, 1, 0], [-0.01, a, 0], [0, 1, 0], friction=MU)
    # the cone's edge: a line 1 % inside atan(mu) from the normals passes, 1 % beyond fails
    tilt = math.atan(MU)

    def across(angle):
        return np.array([0.0, a, 0.0]) + 0.04 * np.array([math.sin(angle), -math.cos(angle), 0])

    assert antipodal([0, a, 0], [0, 1, 0], across(0.99 * tilt), [0, -1, 0], friction=MU)
    assert not antipodal([0, a, 0], [0, 1, 0], across(1.01 * tilt), [0, -1, 0], friction=MU)
    # batches: the same answers element by element
    p2 = np.array([across(0.99 * tilt), across(1.01 * tilt), [0, -a, 0]])
    got = antipodal(np.array([0, a, 0]), np.array([0, 1, 0]), p2, np.array([0, -1, 0]),
                    friction=MU)  # fmt: skip
    assert got.tolist() == [True, False, True]


def test_contact_wrenches_by_hand():
    a, r = 0.02, 0.05
    w = contact_wrenches([[0, a, 0]], [[0, 1, 0]], [0, 0, 0], r, friction=MU, edges=8)
    assert w.shape == (8, 6)
    # every edge: unit inward normal component, tangential part of length mu
    np.testing.assert_allclose(w[:, 1], -1.0, atol=1e-15)
    np.testing.assert_allclose(np.hypot(w[:, 0], w[:, 2]), MU, atol=1e-15)
    # torque (p x f) / r with p = (0, a, 0): (a f_z, 0, -a f_x) / r
    np.testing.assert_allclose(w[:, 3], a * w[:, 2] / r, atol=1e-15)
    np.testing.assert_allclose(w[:, 4], 0.0, atol=1e-15)
    np.testing.assert_allclose(w[:, 5], -a * w[:, 0] / r, atol=1e-15)


def test_epsilon_of_hand_computed_hulls():
    eye = np.eye(6)
    # cross-polytope: the facets are the 2^6 planes sum(s_i x_i) = 1, at distance 1/sqrt(6)
    assert epsilon_from_wrenches(np.concatenate([eye, -eye])) == pytest.approx(1 / math.sqrt(6))
    # hypercube [-1, 1]^6: distance 1
    cube = np.array(np.meshgrid(*[[-1.0, 1.0]] * 6)).reshape(6, -1).T
    assert epsilon_from_wrenches(cube) == pytest.approx(1.0)
    # a shifted hull not containing the origin: 0
    assert epsilon_from_wrenches(cube + 2.0) == 0.0
    # the origin on a facet (to rounding): not inside, exactly 0 (a wrench along the facet's
    # outward normal cannot be resisted), also when rounding puts it a hair inside
    shift = np.zeros(6)
    shift[0] = 1.0
    for tiny in (0.0, 1e-13, -1e-13):
        assert epsilon_from_wrenches(cube + shift + tiny * np.eye(6)[0]) == 0.0


def test_epsilon_agrees_with_qhulls_exact_merging_on_random_grasps():
    # The joggled hull against Qhull's default (exact merging) on friction-cone wrenches of
    # 2-4 random contacts around a sphere, patch ends sharing their cone as for flat pads:
    # within 1e-9, and both kinds (force closure and not) occur.
    from scipy.spatial import ConvexHull

    rng = np.random.default_rng(3)
    kinds = set()
    for _ in range(60):
        k = int(rng.integers(2, 5))
        n = rng.normal(size=(k, 3))
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        p = 0.03 * n
        if rng.random() < 0.5:  # two ends of each patch, one cone
            off = 0.003 * np.cross(n, rng.normal(size=3))
            p, n = np.concatenate([p + off, p - off]), np.concatenate([n, n])
        w = contact_wrenches(p, n, np.zeros(3), 0.03, friction=MU)
        exact = 0.0
        if np.linalg.matrix_rank(w, tol=1e-9) == 6:
            d = float((-ConvexHull(w).equations[:, -1]).min())
            exact = d if d > 1e-9 else 0.0
        got = epsilon_from_wrenches(w)
        assert got == pytest.approx(exact, abs=1e-9)
        kinds.add(got > 0)
    assert kinds == {True, False}


def test_epsilon_of_a_symmetric_two_point_grasp_is_zero_by_hand():
    # Two hard point contacts on a line cannot resist a torque about that line: every wrench
    # has zero torque about y, the hull is flat in 6-D, and epsilon is 0 although the pair is
    # antipodal (which is why pads are patches, see the next test).
    a = 0.02
    eps = ferrari_canny_epsilon([[0, a, 0], [0, -a, 0]], [[0, 1, 0], [0, -1, 0]], [0, 0, 0],
                                0.03, friction=MU)  # fmt: skip
    assert eps == 0.0
    # two contacts on one face: every force has f_y < 0, the origin is outside: 0
    eps = ferrari_canny_epsilon(
        [[0.01, a, 0], [-0.01, a, 0], [0, a, 0.01], [0, a, -0.01]], [[0, 1, 0]] * 4,
        [0, 0, 0], 0.03, friction=MU,
    )  # fmt: skip
    assert eps == 0.0


def test_epsilon_of_two_patches_is_below_every_support_value():
    a, s = 0.02, 0.005
    pts, nrm = [], []
    for side in (1, -1):
        for off in ([s, 0, 0], [-s, 0, 0], [0, 0, s], [0, 0, -s]):
            pts.append(np.array([0, side * a, 0]) + off)
            nrm.append([0, side, 0])
    w = contact_wrenches(pts, nrm, [0, 0, 0], 0.03, friction=MU)
    eps = epsilon_from_wrenches(w)
    assert eps > 0
    # epsilon = min over unit u of max_i u . w_i: never above the support in any direction
    rng = np.random.default_rng(7)
    u = rng.normal(size=(20000, 6))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    support = (u @ w.T).max(axis=1)
    assert eps <= support.min() + 1e-12
    # and the support along a pure force across the closing axis (x) is mu: eps <= mu
    assert eps <= MU


# --------------------------------------------------------------------------- grasps on a box


def box_model(size=(0.04, 0.05, 0.06)) -> OrientedPoints:
    return oriented_points_from_mesh(trimesh.creation.box(size))


def pinch_on_box(T_W_O, half_y=0.025, z=0.01):
    p1 = apply_transform(T_W_O, np.array([[0.0, -half_y, z]]))[0]
    p2 = apply_transform(T_W_O, np.array([[0.0, half_y, z]]))[0]
    n2 = T_W_O[:3, :3] @ [0, 1, 0]
    web = web_of(contact("thumb_dist", p1, -n2), contact("index_dist", p2, n2))
    vf = fingers_of((("thumb",), n2), (("index",), -n2))
    return web, vf


@pytest.mark.parametrize("gripper", list(GRIPPERS))
def test_pinch_on_a_box_maps_to_a_force_closure_grasp_across_it(gripper):
    T = make_transform(rot_z(0.4)[:3, :3], [0.3, 0.1, 0.03])  # box standing on the table
    web, vf = pinch_on_box(T)
    (g,) = robot_grasps("nonvolar.fingertip.prismatic.2", web, vf, box_model(), T, TABLE,
                        grippers=(gripper,), approach_W=np.array([0.0, 0.0, -1.0]))  # fmt: skip
    assert g.made, g
    # the box's 50 mm plus the clearance on each side (the pads stand off it before closing)
    clr = RobotConfig().clearance
    assert clr == 0.001
    assert g.opening_m == pytest.approx(0.05 + 2 * clr, abs=1e-9)
    # the closing axis is the box's y (the line thumb -> index), +y toward the thumb
    np.testing.assert_allclose(g.closing_axis_object, [0, -1, 0], atol=1e-9)
    np.testing.assert_allclose(g.approach_object, [0, 0, -1], atol=1e-9)
    assert g.force_closure and g.epsilon > 0
    assert g.penetration_m == 0.0
    assert g.table_clearance_m >= 0
    assert np.all(g.face_gaps_m <= 0.003) and np.all(g.face_gaps_m >= clr - 1e-12)
    assert g.from_virtual_fingers == (("thumb",), ("index",))
    # the pad contacts lie on the two faces (the pair's pads of the three-finger gripper
    # overhang the box's edges, whose samples lie up to 1 mm, the patch band, inside)
    np.testing.assert_allclose(np.abs(g.contacts_object[:, 1]), 0.025, atol=0.001)
    # the frame is a rotation, x = y cross z
    R = g.T_object_gripper[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(np.cross(R[:, 1], R[:, 2]), R[:, 0], atol=1e-12)
    doc = g.to_json()
    json.dumps(doc, allow_nan=False)
    assert doc["made"] and doc["gripper"] == gripper


def test_boxes_of_the_grasp_do_not_penetrate_and_pads_stand_off_the_faces_by_the_clearance():
    T = make_transform(np.eye(3), [0.0, 0.0, 0.03])
    web, vf = pinch_on_box(T)
    (g,) = robot_grasps("x", web, vf, box_model(), T, TABLE, grippers=("parallel_jaw",),
                        approach_W=np.array([0.0, 0.0, -1.0]))  # fmt: skip
    corners, labels = gripper_boxes(g)
    assert corners.shape == (3, 8, 3) and labels == ("pad_0", "pad_1", "palm")
    # the pads' inner faces stand the clearance off the box's faces y = +-0.025
    for k in range(2):
        ys = corners[k, :, 1]
        inner = ys[np.argmin(np.abs(ys))]
        assert abs(inner) == pytest.approx(0.025 + RobotConfig().clearance, abs=1e-9)
        np.testing.assert_allclose(np.ptp(corners[k], axis=0), [0.022, 0.008, 0.038], atol=1e-9)
    np.testing.assert_allclose(g.face_gaps_m, RobotConfig().clearance, atol=1e-9)
    # with no clearance they lie on the faces
    (g0,) = robot_grasps("x", web, vf, box_model(), T, TABLE, grippers=("parallel_jaw",),
                         approach_W=np.array([0.0, 0.0, -1.0]),
                         config=RobotConfig(clearance=0.0))  # fmt: skip
    assert g0.opening_m == pytest.approx(0.05, abs=1e-9)
    np.testing.assert_allclose(g0.face_gaps_m, 0.0, atol=1e-9)
    # palm: 80 x 130 x 60 mm, 19 mm behind the pads' centres, above the box (approach down).
    # The pinch is 20 mm below the box's top (z = 0.03 in O): the palm's face at 19 mm would
    # come within 1 mm of it, so the gripper backs off 4 mm (the least tried) to keep the 1 mm
    # clearance; without clearance the 1 mm penetration allowed lets it stay.
    np.testing.assert_allclose(np.sort(np.ptp(corners[2], axis=0)), [0.06, 0.08, 0.13], atol=1e-9)
    assert g.adjustment["backoff_m"] == pytest.approx(0.004)
    assert corners[2, :, 2].min() == pytest.approx(0.01 + 0.019 + 0.004, abs=1e-9)
    assert g0.adjustment["backoff_m"] == 0.0


def test_an_unconfirmed_pose_is_planned_farther_off_and_says_so():
    T = make_transform(np.eye(3), [0.0, 0.0, 0.03])
    web, vf = pinch_on_box(T)
    cfg = RobotConfig(max_face_gap=0.0025)  # the 1-mm clearance passes it, 3 mm would not
    kw = dict(grippers=("parallel_jaw",), approach_W=np.array([0.0, 0.0, -1.0]), config=cfg)
    (sure,) = robot_grasps("x", web, vf, box_model(), T, TABLE, **kw)
    (unsure,) = robot_grasps("x", web, vf, box_model(), T, TABLE, pose_confirmed=False, **kw)
    assert sure.made and unsure.made
    # the pads stand 3 mm off the faces instead of 1 mm: the opening grows by 2 x 2 mm
    assert sure.opening_m == pytest.approx(0.05 + 2 * 0.001, abs=1e-9)
    assert unsure.opening_m == pytest.approx(0.05 + 2 * cfg.unconfirmed_clearance, abs=1e-9)
    np.testing.assert_allclose(unsure.face_gaps_m, cfg.unconfirmed_clearance, atol=1e-9)
    # the face gaps were judged without the extra standoff (else 3 mm > 2.5 mm would fail)
    assert any("not confirmed" in w for w in unsure.warnings)
    assert not any("not confirmed" in w for w in sure.warnings)
    # no extra when the unconfirmed clearance is not larger
    same = RobotConfig(max_face_gap=0.0025, unconfirmed_clearance=0.001)
    (g,) = robot_grasps("x", web, vf, box_model(), T, TABLE, grippers=("parallel_jaw",),
                        approach_W=np.array([0.0, 0.0, -1.0]), pose_confirmed=False,
                        config=same)  # fmt: skip
    assert g.opening_m == pytest.approx(sure.opening_m, abs=1e-12)


def test_a_palm_that_would_hit_the_object_is_backed_off():
    # a tall box pinched 30 mm below its top: the palm, 19 mm behind the pads' centres, hits
    # the top unless the gripper backs off along the approach: by 11 mm plus the 1 mm
    # clearance, less the 1 mm penetration allowed, so 12 mm is the least back-off tried
    size = (0.04, 0.05, 0.10)
    T = make_transform(np.eye(3), [0.0, 0.0, 0.05])
    web, vf = pinch_on_box(T, z=0.020)
    (g,) = robot_grasps("x", web, vf, box_model(size), T, TABLE, grippers=("parallel_jaw",),
                        approach_W=np.array([0.0, 0.0, -1.0]))  # fmt: skip
    assert g.made
    assert g.penetration_m == 0.0
    assert g.adjustment["backoff_m"] == pytest.approx(0.012)
    # a palm with 5 mm clearance would need 16 mm: passes; with 10 mm, no back-off tried
    # suffices, and the reason says the penetration check failed
    (g5,) = robot_grasps("x", web, vf, box_model(size), T, TABLE, grippers=("parallel_jaw",),
                         approach_W=np.array([0.0, 0.0, -1.0]),
                         config=RobotConfig(clearance=0.005, max_face_gap=0.006))  # fmt: skip
    assert g5.made and g5.adjustment["backoff_m"] == pytest.approx(0.016)
    (f,) = robot_grasps("x", web, vf, box_model(size), T, TABLE, grippers=("parallel_jaw",),
                        approach_W=np.array([0.0, 0.0, -1.0]),
                        config=RobotConfig(clearance=0.010, max_face_gap=0.011))  # fmt: skip
    assert not f.made and "0 of the" in f.reason and "pass the penetration check" in f.reason


def test_too_wide_and_no_contact_are_reported_with_a_reason_never_invented():
    T = make_transform(np.eye(3), [0.0, 0.0, 0.025])
    size = (0.04, 0.12, 0.05)
    web, vf = pinch_on_box(T, half_y=0.06, z=0.01)
    pj, tf = robot_grasps("x", web, vf, box_model(size), T, TABLE,
                          approach_W=np.array([0.0, 0.0, -1.0]))  # fmt: skip
    assert not pj.made and "opens 85 mm at most" in pj.reason and "120 mm" in pj.reason
    assert tf.made and tf.opening_m == pytest.approx(0.12 + 2 * RobotConfig().clearance, abs=1e-9)
    empty = web_of()
    (f,) = robot_grasps("none", empty, VirtualFingers((), None, False), box_model(), T, TABLE,
                        grippers=("parallel_jaw",))  # fmt: skip
    assert not f.made and "does not touch" in f.reason
    assert f.to_json() == {"gripper": "parallel_jaw", "made": False, "reason": f.reason,
                           "warnings": []}  # fmt: skip
    with pytest.raises(GrasptraceError, match="unknown gripper"):
        robot_grasps("x", web, vf, box_model(), T, TABLE, grippers=("suction",))


def test_a_thin_key_flat_on_the_table_cannot_be_grasped_across_its_thickness():
    # pads 38 mm tall cannot reach a 3-mm key's edges from the side without going under the
    # table: the reason says so
    size = (0.03, 0.05, 0.003)
    T = make_transform(np.eye(3), [0.0, 0.0, 0.0015])
    p1, p2 = [0, 0, 0.003], [0, 0, 0.0]
    web = web_of(contact("thumb_dist", p1, [0, 0, 1]), contact("index_mid", p2, [0, 0, -1]))
    vf = fingers_of((("thumb",), [0, 0, -1]), (("index",), [0, 0, 1]))
    (g,) = robot_grasps("x", web, vf, box_model(size), T, TABLE, grippers=("parallel_jaw",),
                        approach_W=np.array([1.0, 0.0, 0.0]))  # fmt: skip
    assert not g.made and "table" in g.reason


def test_volar_grasp_puts_the_palm_with_the_thumb_and_one_finger_group_opposes():
    T = make_transform(np.eye(3), [0.0, 0.0, 0.03])
    web = web_of(
        contact("palm", [0, -0.025, 0.04], [0, -1, 0]),
        contact("thumb_dist", [0.01, -0.025, 0.04], [0, -1, 0]),
        contact("index_dist", [0, 0.025, 0.04], [0, 1, 0]),
        contact("middle_dist", [0.01, 0.025, 0.04], [0, 1, 0]),
    )
    vf = fingers_of((("palm",), [0, 1, 0]), (("thumb",), [0, 1, 0]),
                    (("index", "middle"), [0, -1, 0]))  # fmt: skip
    (g,) = robot_grasps("volar.cylindrical.type2", web, vf, box_model(), T, TABLE,
                        grippers=("parallel_jaw",), approach_W=np.array([0, 1.0, 0]))  # fmt: skip
    assert g.made, g
    assert g.from_virtual_fingers == (("thumb", "palm"), ("index", "middle"))
    # approach along the palm normal (+y) is along the closing axis: from above instead
    assert any("from above" in w for w in g.warnings)
    np.testing.assert_allclose(g.approach_object, [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(g.closing_axis_object, [0, -1, 0], atol=1e-12)


def test_robot_config_checks():
    with pytest.raises(ConfigError):
        RobotConfig(friction=-1)
    with pytest.raises(ConfigError):
        RobotConfig(cone_edges=2)


def test_closing_axis_angle_ignores_sign():
    assert closing_axis_angle_deg([0, 1, 0], [0, -1, 0]) == pytest.approx(0.0)
    assert closing_axis_angle_deg([0, 1, 0], [1, 1, 0]) == pytest.approx(45.0)


# --------------------------------------------------------------------------- the plan


def test_plan_waypoints_follow_the_trajectory_composed_with_the_grasp():
    T_OG = make_transform(rot_z(0.2)[:3, :3], [0.01, 0.0, 0.02])
    t = np.linspace(1.0, 3.0, 201)
    T_W_Os = np.repeat(np.eye(4)[None], t.size, axis=0)
    T_W_Os[:, 2, 3] = 0.1 * (t - 1.0)  # lifted 20 cm
    T_W_Os[:, :3, :3] = np.array([rot_z(a)[:3, :3] for a in 0.3 * (t - 1.0)])
    after = T_W_Os[-1].copy()
    after[2, 3] -= 0.001
    plan = robot_plan(T_OG, 0.04, t, T_W_Os, after, gripper="parallel_jaw")
    names = plan.names
    assert names[:3] == ("pregrasp", "grasp", "lift") and names[-2:] == ("place", "retreat")
    assert np.all(np.diff(plan.t) >= 0)
    for n, tt, T in zip(names, plan.t, plan.T_W_G, strict=True):
        if n in ("grasp", "lift", "transport"):
            i = int(np.argmin(np.abs(t - tt)))
            np.testing.assert_allclose(T, T_W_Os[i] @ T_OG, atol=1e-12)
    # pre-grasp 10 cm back along the approach from the grasp
    d = plan.T_W_G[1, :3, 3] - plan.T_W_G[0, :3, 3]
    np.testing.assert_allclose(d, 0.10 * plan.T_W_G[1, :3, 2], atol=1e-12)
    np.testing.assert_allclose(plan.T_W_G[-2], after @ T_OG, atol=1e-12)
    # transport thinned to 20 Hz at most (the trajectory's last sample always kept)
    tr = plan.t[np.array(names) == "transport"]
    assert np.all(np.diff(tr[:-1]) >= 0.05 - 1e-9) and tr[-1] == t[-1]
    assert plan.opening[0] == pytest.approx(0.06) and plan.opening[1] == 0.04
    wp = plan.waypoints_json()
    q = np.array(wp[1]["quaternion_xyzw"])
    from scipy.spatial.transform import Rotation

    np.testing.assert_allclose(Rotation.from_quat(q).as_matrix(), plan.T_W_G[1, :3, :3], atol=1e-12)
    with pytest.raises(GrasptraceError):
        robot_plan(T_OG, 0.04, t[:3], T_W_Os[:2], after)


# --------------------------------------------------------------------------- Feix


def test_every_leaf_has_a_feix_entry_in_code_and_docs():
    assert set(FEIX) == set(LEAVES)
    doc = (pathlib.Path(__file__).resolve().parents[1] / "docs" / "feix.md").read_text()
    for leaf, f in FEIX.items():
        row = next((line for line in doc.splitlines() if line.startswith(f"| `{leaf}` |")), None)
        assert row is not None, leaf
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert len(cells) == 4 and cells[3], leaf  # a line of reasoning
        if f.number is None:
            assert cells[1] == "—"
        else:
            assert cells[1] == f"{f.name} ({f.number})" and 1 <= f.number <= 33
            assert cells[2] == f.opposition
    assert feix_block("volar.cylindrical.type2")["name"] == "Small Diameter"
    assert feix_block("nonvolar.composite.lateral_pinch")["name"] == "Lateral"
    assert feix_block("nonvolar.composite.lateral_pinch")["opposition"] == "side"
    assert feix_block("none")["id"] is None
    with pytest.raises(GrasptraceError):
        feix_block("volar.nothing")
    assert re.search(r"Feix", doc)


def test_a_hook_under_a_handle_is_squeezed_across_the_handle_with_a_pad_in_the_gap():
    # A handle (20 mm thick) 30 mm above a body: two finger groups side by side pull up on
    # its underside. They do not oppose, so they are one side; the gripper squeezes along
    # their force direction, one pad entering the gap under the handle.
    handle = trimesh.creation.box((0.12, 0.03, 0.02))
    handle.apply_translation([0, 0, 0.09])
    body = trimesh.creation.box((0.16, 0.03, 0.05))  # the palm, behind, must clear it
    body.apply_translation([0, 0, 0.025])
    model = oriented_points_from_mesh(trimesh.util.concatenate([handle, body]))
    T = np.eye(4)
    web = web_of(contact("index_mid", [-0.01, 0, 0.08], [0, 0, -1]),
                 contact("middle_mid", [0.01, 0, 0.08], [0, 0, -1]),
                 contact("ring_mid", [0.03, 0, 0.08], [0, 0, -1]))  # fmt: skip
    vf = fingers_of((("index", "middle"), [0, 0, 1]), (("ring",), [0, 0, 1]))
    (g,) = robot_grasps("nonvolar.composite.hook", web, vf, model, T, TABLE,
                        grippers=("parallel_jaw",), approach_W=np.array([0, 1.0, 0]))  # fmt: skip
    assert g.made, g
    assert g.from_virtual_fingers == (("index", "middle", "ring"), ())
    np.testing.assert_allclose(np.abs(g.closing_axis_object), [0, 0, 1], atol=1e-9)
    assert g.opening_m == pytest.approx(0.02 + 2 * RobotConfig().clearance, abs=1e-9)
    corners, _ = gripper_boxes(g)
    lower = corners[np.argmin(corners[:2, :, 2].mean(axis=1))]
    assert lower[:, 2].min() > 0.05  # in the gap, above the body
    assert g.force_closure


# --------------------------------------------------------------------------- contact normals


def _pinch(p_thumb, p_index, n_thumb, n_index):
    web = web_of(contact("thumb_dist", p_thumb, n_thumb), contact("index_dist", p_index, n_index))
    vf = fingers_of((("thumb",), -np.asarray(n_thumb, float)),
                    (("index",), -np.asarray(n_index, float)))  # fmt: skip
    return web, vf


def test_a_thin_plate_pinched_off_centre_is_squeezed_across_its_faces():
    # A key-like plate 3 mm thick, 30 mm wide, 60 mm tall, pinched with the thumb's tip and
    # the index's side 20 mm apart along its faces: the contacts' line runs 81 degrees off
    # the faces' normal, but the normals face each other, so the jaw closes across the 3 mm
    # (the person's opposition), not across the 30 mm width.
    model = oriented_points_from_mesh(trimesh.creation.box((0.03, 0.003, 0.06)))
    T = make_transform(np.eye(3), [0.0, 0.0, 0.03])
    web, vf = _pinch([-0.01, -0.0015, 0.045], [0.01, 0.0015, 0.045], [0, -1, 0], [0, 1, 0])
    kw = dict(grippers=("parallel_jaw",), approach_W=np.array([0.0, 0.0, -1.0]))
    (g,) = robot_grasps("nonvolar.composite.lateral_pinch", web, vf, model, T, TABLE, **kw)
    assert g.made and g.force_closure
    np.testing.assert_allclose(np.abs(g.closing_axis_object), [0, 1, 0], atol=1e-9)
    assert g.opening_m == pytest.approx(0.003 + 2 * RobotConfig().clearance, abs=1e-6)
    assert g.adjustment["axis_tilt_deg"] == pytest.approx(math.degrees(math.atan(0.02 / 0.003)))
    # mapped on the contacts' line (opposed_normals_deg 0, §8's words) it squeezes the width
    (w,) = robot_grasps("nonvolar.composite.lateral_pinch", web, vf, model, T, TABLE, **kw,
                        config=RobotConfig(opposed_normals_deg=0.0))  # fmt: skip
    assert w.made and w.opening_m > 0.025
    assert abs(w.closing_axis_object[1]) < 0.2


def test_the_opposing_side_is_the_finger_pushing_against_the_thumb():
    # Thumb on the box's -y face, the index on its +x face (a neighbouring face), the middle
    # finger on its +y face: two virtual fingers of one member each besides the thumb's. The
    # one pushing against the thumb (the middle) is the opposing side, whatever the order of
    # the groups; the jaw closes along y.
    T = make_transform(np.eye(3), [0.0, 0.0, 0.03])
    web = web_of(contact("thumb_dist", [0.0, -0.025, 0.05], [0, -1, 0]),
                 contact("index_dist", [0.02, 0.0, 0.05], [1, 0, 0]),
                 contact("middle_dist", [0.005, 0.025, 0.05], [0, 1, 0]))  # fmt: skip
    for groups in (
        ((("index",), [-1, 0, 0]), (("middle",), [0, -1, 0])),
        ((("middle",), [0, -1, 0]), (("index",), [-1, 0, 0])),
    ):
        vf = fingers_of((("thumb",), [0, 1, 0]), *groups)
        (g,) = robot_grasps("nonvolar.fingertip.prismatic.3", web, vf, box_model(), T, TABLE,
                            grippers=("parallel_jaw",), approach_W=-np.eye(3)[2])  # fmt: skip
        assert g.made and g.force_closure
        assert g.from_virtual_fingers == (("thumb",), ("middle",))
        assert abs(g.closing_axis_object[1]) > 0.99


def test_a_square_stick_squeezed_across_its_diagonal_rests_on_two_edges_force_closure():
    # A 25 x 25 mm stick turned 45 degrees about its length: the pads closing along its
    # diagonal stop on two opposite edges. An edge on a flat pad shares the pad's tangent
    # plane: the contact normals are the pads' (along the closing axis), the line between
    # the edges runs along them, and the grasp is force closure. The sampled faces' normals
    # beside each edge are 45 degrees off that line, outside the 26.6-degree cone: taken as
    # the contact normals they would call it not force closure.
    a = 0.025
    R = rot_x(math.pi / 4)[:3, :3]
    T = make_transform(R, [0.0, 0.0, 0.1])  # held in the air (no table)
    model = oriented_points_from_mesh(trimesh.creation.box((0.10, a, a)))
    half_diag = a / math.sqrt(2)
    web, vf = _pinch([0, -half_diag, 0.1], [0, half_diag, 0.1], [0, -1, 0], [0, 1, 0])
    (g,) = robot_grasps("nonvolar.composite.prismatic_pinch", web, vf, model, T, None,
                        grippers=("parallel_jaw",), approach_W=np.array([0, 0, -1.0]))  # fmt: skip
    assert g.made, g
    # the samples nearest each edge lie up to about a spacing along a face from it, a little
    # lower: the width between them is the diagonal less up to twice that times sin 45
    width = g.opening_m - 2 * RobotConfig().clearance
    assert 2 * half_diag - 2 * model.spacing * math.sin(math.pi / 4) <= width <= 2 * half_diag
    y = g.closing_axis_object
    np.testing.assert_allclose(np.abs(R @ y), [0, 1, 0], atol=1e-9)
    # the contact normals are the pads' face normals, +-y of G
    np.testing.assert_allclose(g.normals_object, [y, -y], atol=1e-12)
    # the object's samples in the patches are on the faces meeting at the edges: 45 degrees
    n_faces = np.abs(model.normals @ y)
    assert np.isclose(n_faces.max(), math.cos(math.pi / 4), atol=1e-9)
    assert g.force_closure and g.epsilon > 0
    # each contact lies on its edge: |y| = half the diagonal, |z| (across the edge) ~ 0
    local = (g.contacts_object - g.T_object_gripper[:3, 3]) @ g.T_object_gripper[:3, :3]
    np.testing.assert_allclose(np.abs(local[:, 1]), g.opening_m / 2, atol=0.0015)
    np.testing.assert_allclose(local[:, 2], 0.0, atol=model.spacing)


def wedge_model(alpha: float, height=0.06, top=0.039, length=0.03) -> OrientedPoints:
    """A wedge-shaped prism along x standing on z = 0: faces at alpha from the vertical."""
    b = height * math.tan(alpha)  # half-width at the base; 0 at the (cut off) apex height
    ht = b * (1 - top / height)
    ys = [(-b, 0.0), (b, 0.0), (ht, top), (-ht, top)]
    v = np.array([[x, y, z] for x in (-length / 2, length / 2) for y, z in ys])
    return oriented_points_from_mesh(trimesh.convex.convex_hull(v))


@pytest.mark.parametrize(("alpha_deg", "closure"), [(15.0, True), (35.0, False)])
def test_a_wedge_squeezed_across_its_slanted_faces_holds_only_within_the_friction_cone(
    alpha_deg, closure
):
    # The parallel pads meet a wedge's slanted faces with their lower edges (the faces run on,
    # widening, below the footprints): the contact normals are the faces', tilted alpha from
    # the closing axis, and the squeeze holds only if alpha < atan(0.5) = 26.6 degrees.
    alpha = math.radians(alpha_deg)
    height, zc = 0.06, 0.024
    model = wedge_model(alpha, height)
    T = np.eye(4)
    hw = height * math.tan(alpha) * (1 - zc / height)
    n = np.array([0.0, math.cos(alpha), math.sin(alpha)])
    web, vf = _pinch([0, -hw, zc], [0, hw, zc], n * [1, -1, 1], n)
    (g,) = robot_grasps("nonvolar.fingertip.prismatic.2", web, vf, model, T, TABLE,
                        grippers=("parallel_jaw",), approach_W=np.array([0, 0, -1.0]))  # fmt: skip
    assert g.made, g
    y = g.closing_axis_object
    np.testing.assert_allclose(np.abs(y), [0, 1, 0], atol=1e-9)
    # the contact normals are the slanted faces' own, alpha from the closing axis
    np.testing.assert_allclose(np.degrees(np.arccos(np.abs(g.normals_object @ y))), alpha_deg,
                               atol=1e-6)  # fmt: skip
    assert g.force_closure is closure
    assert (g.epsilon > 0) is closure


def test_a_box_squeezed_across_parallel_faces_has_the_faces_normals():
    # face on face: the pad's normal and the object's agree
    T = make_transform(np.eye(3), [0.0, 0.0, 0.03])
    web, vf = pinch_on_box(T)
    (g,) = robot_grasps("x", web, vf, box_model(), T, TABLE, grippers=("parallel_jaw",),
                        approach_W=np.array([0.0, 0.0, -1.0]))  # fmt: skip
    np.testing.assert_allclose(g.normals_object, [[0, -1, 0], [0, 1, 0]], atol=1e-12)
    assert g.force_closure


def test_robot_config_checks_the_edge_ring():
    with pytest.raises(ConfigError, match="edge_ring"):
        RobotConfig(edge_ring=-1.0)


def test_pads_flat_on_faces_come_before_pads_on_edges():
    # A box pinched at points whose line runs 20 degrees off its faces' normal: closing along
    # that line, the pads stop on two vertical edges (antipodal with the pads' normals: the
    # edges' line is 18.6 degrees off them, inside the cone), but tilted onto the axis the
    # contact normals agree on they rest flat on the two faces, which holds better: that one
    # is kept although it changes more.
    T = make_transform(np.eye(3), [0.0, 0.0, 0.03])
    d = 0.025 * math.tan(math.radians(20.0))
    web, vf = _pinch([-d, -0.025, 0.04], [d, 0.025, 0.04], [0, -1, 0], [0, 1, 0])
    (g,) = robot_grasps("x", web, vf, box_model(), T, TABLE, grippers=("parallel_jaw",),
                        approach_W=np.array([0.0, 0.0, -1.0]))  # fmt: skip
    assert g.made and g.force_closure
    assert g.adjustment["axis_tilt_deg"] == pytest.approx(20.0, abs=1e-9)
    np.testing.assert_allclose(g.closing_axis_object, [0, -1, 0], atol=1e-9)
    np.testing.assert_allclose(g.normals_object, [[0, -1, 0], [0, 1, 0]], atol=1e-12)
    # the edge grasp at no tilt (mapped on the contacts' line, §8's words) is antipodal too,
    # with less resistance
    (e,) = robot_grasps("x", web, vf, box_model(), T, TABLE, grippers=("parallel_jaw",),
                        approach_W=np.array([0.0, 0.0, -1.0]),
                        config=RobotConfig(axis_tilts=(0.0,), opposed_normals_deg=0.0))  # fmt: skip
    assert e.made and e.force_closure and e.adjustment["axis_tilt_deg"] == 0.0
    assert e.epsilon < g.epsilon


# --------------------------------------------------------------------------- flat pads' patches


def test_flat_pads_pair_on_overlapping_apart_and_touching_patches():
    square = np.array([[0.0, 0.0], [0.01, 0.0], [0.01, 0.01], [0.0, 0.01]])
    # overlapping hulls: a pair of coincident points, inside both
    p1, p2 = flat_pads_pair(square, square + [0.008, 0.005], 0.001)
    np.testing.assert_allclose(p1, p2, atol=1e-12)
    assert np.all((p1 >= np.array([0.008, 0.005]) - 1e-12) & (p1 <= 0.01 + 1e-12))
    # 3 mm apart along x: farther than a 2.5-mm reach, nearer than 3.3 mm (the octagon's
    # inscribed radius at 3.3 mm is 3.05 mm); the pair found is 3 mm apart along x
    apart = square + [0.013, 0.0]
    assert flat_pads_pair(square, apart, 0.0025) is None
    p1, p2 = flat_pads_pair(square, apart, 0.0033)
    assert np.linalg.norm(p2 - p1) == pytest.approx(0.003, abs=1e-12)
    assert p1[0] == pytest.approx(0.01) and p2[0] == pytest.approx(0.013)
    # one point, and a segment crossing the other square
    assert flat_pads_pair(np.array([[0.005, 0.005]]), square, 1e-6) is not None
    seg = np.array([[-0.01, 0.005], [0.02, 0.005]])
    assert flat_pads_pair(seg, square, 1e-6) is not None
    assert flat_pads_pair(seg + [0.0, 0.02], square, 0.005) is None
    assert flat_pads_pair(np.zeros((0, 2)), square, 0.01) is None


def test_flat_pads_pair_agrees_with_the_hulls_distance_by_brute_force():
    # brute force: the distance between two convex polygons is 0 when they intersect (some
    # dense point of one lies in the other), else the least point-to-segment distance
    from scipy.spatial import Delaunay

    def seg_dist(p, a, b):
        t = np.clip(((p - a) @ (b - a)) / max((b - a) @ (b - a), 1e-30), 0, 1)
        return np.linalg.norm(p - (a + t[..., None] * (b - a)), axis=-1)

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    def hull_distance(q1, q2):
        d1, d2 = Delaunay(q1), Delaunay(q2)
        if (d2.find_simplex(q1) >= 0).any() or (d1.find_simplex(q2) >= 0).any():
            return 0.0
        for a in q1:  # two segments crossing (every segment between two points of a set)
            for b in q1:
                for c in q2:
                    for e in q2:
                        if (cross(a, b, c) * cross(a, b, e) < 0
                                and cross(c, e, a) * cross(c, e, b) < 0):  # fmt: skip
                            return 0.0
        best = np.inf
        for a, b in ((q1, q2), (q2, q1)):
            for i in range(b.shape[0]):
                for j in range(b.shape[0]):
                    if i != j:
                        best = min(best, float(seg_dist(a, b[i], b[j]).min()))
        return best

    rng = np.random.default_rng(11)
    decided = 0
    for _ in range(200):
        q1 = rng.uniform(0, 0.01, (int(rng.integers(3, 9)), 2))
        q2 = rng.uniform(0, 0.01, (int(rng.integers(3, 9)), 2)) + rng.uniform(-0.02, 0.02, 2)
        d = hull_distance(q1, q2)
        reach = float(rng.uniform(0.0005, 0.006))
        pair = flat_pads_pair(q1, q2, reach)
        if d <= reach * math.cos(math.pi / 8) - 1e-9:  # inside the octagon's inscribed disc
            assert pair is not None
            decided += 1
        elif d > reach + 1e-9:
            assert pair is None
            decided += 1
        if pair is not None:
            # the pair lies in the hulls and within reach
            assert np.linalg.norm(pair[1] - pair[0]) <= reach * (1 + 1e-9)
            assert Delaunay(q1).find_simplex(pair[0], tol=1e-9) >= 0
            assert Delaunay(q2).find_simplex(pair[1], tol=1e-9) >= 0
            assert np.linalg.norm(pair[1] - pair[0]) >= d - 1e-9
    assert decided >= 150


def stepped_plate() -> OrientedPoints:
    """A 2-mm plate (y in [-1, 1] mm, x in [-20, 20], z in [0, 60] mm) with a 1.5-mm strip
    raised on its -y face over x >= 0: samples on a 2-mm grid, the strip's face at y = -2.5."""
    g = np.arange(-0.02, 0.02 + 1e-9, 0.002)
    zs = np.arange(0.0, 0.06 + 1e-9, 0.002)
    X, Z = (a.ravel() for a in np.meshgrid(g, zs))
    plus = np.column_stack([X, np.full_like(X, 0.001), Z])
    minus = np.column_stack([X, np.where(X >= 0, -0.0025, -0.001), Z])
    n = np.concatenate([np.tile([0, 1.0, 0], (X.size, 1)), np.tile([0, -1.0, 0], (X.size, 1))])
    return OrientedPoints(np.concatenate([plus, minus]), n, 0.002)


def test_pads_flat_on_patches_that_overlap_hold_though_their_centroids_do_not_face():
    # The +y pad rests on the plate's whole face under it (x in [-11, 11] mm), the -y pad only
    # on the raised strip (x in [0, 11] mm): the patches' centroids lie 5.5 mm apart along x
    # across a 3.5-mm opening, their line 58 degrees off the pads' normals, but the pads
    # overlap over x in [0, 11] mm, where each pushes straight at the other: force closure.
    model = stepped_plate()
    T = make_transform(np.eye(3), [0.0, 0.0, 0.0])
    web, vf = _pinch([0.0, 0.001, 0.045], [0.0, -0.0025, 0.045], [0, 1, 0], [0, -1, 0])
    kw = dict(grippers=("parallel_jaw",), approach_W=np.array([0.0, 0.0, -1.0]))
    cfg = RobotConfig(rotations_deg=(0.0,), backoffs=(0.0,))
    (g,) = robot_grasps("nonvolar.composite.lateral_pinch", web, vf, model, T, None, **kw,
                        config=cfg)  # fmt: skip
    assert g.made and g.force_closure and g.epsilon > 0
    assert g.opening_m == pytest.approx(0.0035 + 2 * cfg.clearance, abs=1e-9)
    # the contacts: a pair straight across, on the strip's part of the overlap, on the faces
    c = g.contacts_object
    assert c[0, 0] == pytest.approx(c[1, 0], abs=1e-9) and c[0, 2] == pytest.approx(c[1, 2])
    assert 0.0 <= c[0, 0] <= 0.011 + 1e-9
    np.testing.assert_allclose(sorted(c[:, 1]), [-0.0025, 0.001], atol=1e-9)
    assert antipodal(c[0], g.normals_object[0], c[1], g.normals_object[1], friction=MU)
    # by the centroids alone it is not force closure
    (o,) = robot_grasps("nonvolar.composite.lateral_pinch", web, vf, model, T, None, **kw,
                        config=RobotConfig(rotations_deg=(0.0,), backoffs=(0.0,),
                                           patch_contacts=False))  # fmt: skip
    assert o.made and not o.force_closure
    assert abs(o.contacts_object[0, 0] - o.contacts_object[1, 0]) > 0.004


def test_a_thumb_resting_on_the_edge_does_not_turn_the_squeeze_off_the_faces():
    # A lateral pinch of a 3-mm plate: the thumb's tip on its -y face, the thumb's proximal
    # phalanx on its top edge (normal +z), the index's side on its +y face. The thumb side's
    # mean normal is 45 degrees off the index's; the faces that face each other are what
    # squeeze, so the jaw closes across the 3 mm along the faces' normal.
    model = oriented_points_from_mesh(trimesh.creation.box((0.03, 0.003, 0.06)))
    T = make_transform(np.eye(3), [0.0, 0.0, 0.03])
    web = web_of(contact("thumb_prox", [-0.012, 0.0, 0.06], [0, 0, 1]),
                 contact("thumb_dist", [-0.01, -0.0015, 0.045], [0, -1, 0]),
                 contact("index_dist", [0.01, 0.0015, 0.045], [0, 1, 0]))  # fmt: skip
    vf = fingers_of((("thumb",), [0, 1, 0]), (("index",), [0, -1, 0]))
    kw = dict(grippers=("parallel_jaw",), approach_W=np.array([0.0, 0.0, -1.0]))
    (g,) = robot_grasps("nonvolar.composite.lateral_pinch", web, vf, model, T, TABLE, **kw)
    assert g.made and g.force_closure
    np.testing.assert_allclose(np.abs(g.closing_axis_object), [0, 1, 0], atol=1e-9)
    assert g.opening_m == pytest.approx(0.003 + 2 * RobotConfig().clearance, abs=1e-6)
    # counting every contact (squeeze_deg 0), the thumb side's mean normal is 45 degrees off
    # the index's: not opposed, the jaw is mapped on the contacts' line, across the width
    (w,) = robot_grasps("nonvolar.composite.lateral_pinch", web, vf, model, T, TABLE, **kw,
                        config=RobotConfig(squeeze_deg=0.0))  # fmt: skip
    assert not (w.made and abs(w.closing_axis_object[1]) > 0.99)


def test_on_a_curved_object_every_contact_squeezes():
    # contacts around a cylinder (normals in its cross-section every 30 degrees, the thumb's
    # side from 150 to 210 degrees, the fingers' from -60 to 60): each has one on the other
    # side pushing back, so the means are the plain means
    from grasptrace.robot import _opposing_normals

    def ring(degrees):
        a = np.radians(degrees)
        return np.column_stack([np.cos(a), np.sin(a), np.zeros_like(a)])

    thumb, fingers = ring(np.array([150.0, 180.0, 210.0])), ring(np.arange(-60.0, 61.0, 30.0))
    n_plus, n_minus = _opposing_normals(thumb, fingers, 20.0)
    np.testing.assert_allclose(n_plus, [-1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(n_minus, [1, 0, 0], atol=1e-12)
    # a contact perpendicular to all of the other side's (on the cylinder's end) is left out
    n_plus, _ = _opposing_normals(np.vstack([thumb, [0, 0, 1]]), fingers, 20.0)
    np.testing.assert_allclose(n_plus, [-1, 0, 0], atol=1e-12)
    n_all, _ = _opposing_normals(np.vstack([thumb, [0, 0, 1]]), fingers, 0.0)
    assert n_all[2] > 0.3


def _contact_normals_dense(lg, ng, lfoot, inner, start, side, px, hx, hz, mean_n, ring):
    """The rule of robot._contact_normals on every sample (the code before it looked only at
    the samples near the highest point): the reference it must equal."""
    s = side[None, :, None]
    h = np.where(inner, s * lfoot[:, None, :, 1], -np.inf)
    top = np.take_along_axis(lfoot[:, None], h.argmax(axis=2)[..., None, None], axis=2)[:, :, 0]
    x, y, z = lg[:, None, :, 0], lg[:, None, :, 1], lg[:, None, :, 2]
    near = np.hypot(x - top[..., 0:1], z - top[..., 2:3]) <= ring
    higher = (s * (y - top[..., 1:2]) > 1e-6) & (s * (y - start[..., None]) <= 0.0)
    dx = x - px[None, :, None]
    ex = np.sign(dx) * np.maximum(np.abs(dx) - hx[None, :, None], 0.0)
    ez = np.sign(z) * np.maximum(np.abs(z) - hz[None, :, None], 0.0)
    uphill_out = (ex * -ng[:, None, :, 0] + ez * -ng[:, None, :, 2]) > 0.0
    rises = (near & higher & uphill_out).any(axis=2)
    pad_n = s * np.array([0.0, 1.0, 0.0])
    return np.where(rises[..., None], mean_n, np.broadcast_to(pad_n, mean_n.shape))


def test_contact_normals_equal_the_rule_evaluated_on_every_sample():
    """The contact normal looks only at samples within the ring of each pad's highest point;
    on random scenes (rising faces, level ones, normals with exact zero components) it gives
    exactly what the rule gives evaluated on every sample."""
    from grasptrace.robot import _RISE_TOL, _contact_normals

    assert _RISE_TOL == 1e-6  # the reference's constant
    rng = np.random.default_rng(5)
    seen = set()
    for trial in range(40):
        g, m, k = 6, 300, 3 if trial % 2 else 2
        lg = rng.uniform(-0.02, 0.02, size=(g, m, 3))
        n_O = rng.normal(size=(m, 3))
        n_O[::5, 0] = 0.0  # faces whose normals have no x part
        n_O /= np.linalg.norm(n_O, axis=-1, keepdims=True)
        R = np.linalg.qr(rng.normal(size=(g, 3, 3)))[0]
        R[: g // 2] = np.eye(3)  # half the candidates keep the exact zeros in G
        ng = np.einsum("mj,gji->gmi", n_O, R)
        col = rng.choice(m, size=120, replace=False)
        lfoot = lg[:, col]
        side = np.array([1, -1, -1][:k])
        px = np.array([0.0, -0.013, 0.013][:k])
        hx = np.full(k, 0.006)
        hz = np.full(k, 0.01)
        inner = (np.abs(lfoot[:, None, :, 0] - px[None, :, None]) <= hx[None, :, None]) & (
            np.abs(lfoot[:, None, :, 2]) <= hz[None, :, None])  # fmt: skip
        inner[:, :, :3] = True  # every pad has a footprint point
        start = np.where(side > 0, 0.02, -0.02)[None, :].repeat(g, 0)
        mean_n = rng.normal(size=(g, k, 3))
        mean_n /= np.linalg.norm(mean_n, axis=-1, keepdims=True)
        ring = [0.002, 0.004, 0.008, 0.03][trial % 4]
        args = (lfoot, inner, start, side, px, hx, hz, mean_n, ring)
        got, want = _contact_normals(lg, n_O, R, *args), _contact_normals_dense(lg, ng, *args)
        assert np.array_equal(got, want)
        seen |= {bool(v) for v in np.all(got == mean_n, axis=-1).ravel()}
    assert seen == {True, False}  # both rules were taken


def test_the_chunks_of_the_search_change_its_speed_not_its_answer():
    # Three searches, both grippers: a pinch whose face grasp is the first that passes; the
    # same pinch mapped on the contacts' line (opposed_normals_deg 0), where an antipodal
    # edge grasp passes first and is kept aside until a face grasp is found further on; and a
    # push whose contacts cannot close (a fallback or a reason). The same grasps whatever the
    # chunk, from one candidate to all at once.
    T = make_transform(np.eye(3), [0.0, 0.0, 0.03])
    d = 0.025 * math.tan(math.radians(20.0))
    pinch = _pinch([-d, -0.025, 0.04], [d, 0.025, 0.04], [0, -1, 0], [0, 1, 0])
    push = _pinch([0.0, -0.025, 0.04], [0.03, -0.025, 0.02], [0, -1, 0], [0, -1, 0])
    scenes = [(pinch, {}), (pinch, {"opposed_normals_deg": 0.0}), (push, {})]
    for (web, vf), options in scenes:
        answers = []
        for chunk in (1, 2, 5, 12, 1000):
            gs = robot_grasps("x", web, vf, box_model(), T, TABLE,
                              approach_W=np.array([0.0, 0.0, -1.0]),
                              config=RobotConfig(chunk=chunk, **options))  # fmt: skip
            answers.append([dataclasses.asdict(g) for g in gs])
        for other in answers[1:]:
            for a, b in zip(answers[0], other, strict=True):
                assert a.keys() == b.keys()
                for key in a:
                    if isinstance(a[key], np.ndarray):
                        assert np.array_equal(a[key], b[key]), key
                    else:
                        assert a[key] == b[key], key
    # the second search's answer is the face grasp, tilted onto the faces' normals
    (g,) = robot_grasps("x", *pinch, box_model(), T, TABLE, grippers=("parallel_jaw",),
                        approach_W=np.array([0.0, 0.0, -1.0]),
                        config=RobotConfig(chunk=1, opposed_normals_deg=0.0))  # fmt: skip
    assert g.made and g.force_closure
    assert g.adjustment["axis_tilt_deg"] == pytest.approx(20.0, abs=1e-9)


def test_the_points_a_pad_can_touch_include_every_candidates_footprint():
    # Against every candidate (closing axis, rotation about it, back-off) evaluated directly:
    # each point inside some pad's footprint at some candidate is kept, and points beyond
    # every footprint's reach are left out (the search's column is not everything).
    from grasptrace.robot import _in_some_footprint, _rot_y

    rng = np.random.default_rng(9)
    R0 = np.linalg.qr(rng.normal(size=(3, 3, 3)))[0]
    theta = np.radians([0.0, 10.0, -10.0, 30.0, -30.0])
    backoffs = np.array([0.0, 0.006, 0.012, 0.018])
    px, hx, hz = np.array([0.0, -0.027, 0.027]), np.full(3, 0.011), np.full(3, 0.0185)
    p = rng.uniform(-0.08, 0.08, size=(4000, 3))
    inside = np.zeros(len(p), dtype=bool)
    for R_axis in R0:
        for th in theta:
            R = R_axis @ _rot_y(np.array(th))
            for b in backoffs:
                loc = (p + b * R[:, 2]) @ R  # the origin backed off by b along -z
                inside |= (
                    (np.abs(loc[:, None, 0] - px) <= hx) & (np.abs(loc[:, None, 2]) <= hz)
                ).any(axis=1)
    kept = _in_some_footprint(p, R0, theta, float(backoffs.max()), 0.038, 0.0185)
    assert inside.sum() > 100
    assert not np.any(inside & ~kept)
    assert (~kept).sum() > 1000
