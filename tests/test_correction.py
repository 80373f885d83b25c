"""Tests of grasptrace.correction: the Pass-2 tracker-error estimate (reorient = "estimate")."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from grasptrace.correction import (
    CorrectionConfig,
    _bone_distances,
    _palm_distances,
    estimate_correction,
    rotation_grid,
)
from grasptrace.errors import ConfigError
from grasptrace.hand import HandModel, segments_from_glove
from grasptrace.proximity import (
    capsule_surface_distances,
    palm_surface_distances,
    segment_surface_distances,
)
from grasptrace.search import SearchConfig, reorient
from grasptrace.transforms import make_transform


def hand_on_plane(gap: float = 0.0005):
    """A flat hand (all glove angles 0) whose palm rests ``gap`` above a table of points, the
    tracker 3 cm behind the palm (its back): segments, pivot, table points, table normal."""
    _, seg = segments_from_glove(np.zeros((1, 18)), np.eye(4)[None], HandModel())
    palm = seg.palm[0]
    n = np.cross(palm[2] - palm[0], palm[3] - palm[1])
    n /= np.linalg.norm(n)
    centre = palm.mean(axis=0)
    u = palm[0] - palm[1]
    u -= (u @ n) * n
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    # The table spans the palm only (shrunk by 1 cm): the flat fingers, thinner than the palm,
    # overhang its edge and stay more than the contact radius from it.
    cu, cv = (palm - centre) @ u, (palm - centre) @ v
    gu = np.arange(cu.min() + 0.01, cu.max() - 0.01 + 1e-9, 0.003)
    gv = np.arange(cv.min() + 0.01, cv.max() - 0.01 + 1e-9, 0.003)
    U, V = np.meshgrid(gu, gv, indexing="ij")
    base = centre - n * (seg.palm_half_thickness + gap)
    table = base + U.reshape(-1, 1) * u + V.reshape(-1, 1) * v
    pivot = centre + n * 0.03
    return seg, pivot, table, n, u


def rotate_about(seg, pivot, rotvec):
    R = Rotation.from_rotvec(rotvec).as_matrix()
    return seg.transformed(make_transform(R, pivot - R @ pivot))


def test_rotation_grid_is_a_ball_of_the_step_centre_first():
    W = rotation_grid(2.5, 15.0)
    assert np.allclose(W[0], 0.0)
    assert np.all(np.linalg.norm(W, axis=1) <= np.radians(15.0) + 1e-12)
    # every grid point is a multiple of the step on each axis
    k = np.degrees(W) / 2.5
    assert np.allclose(k, np.round(k))
    assert len(W) == np.sum(np.linalg.norm(np.mgrid[-6:7, -6:7, -6:7], axis=0) <= 6.0 + 1e-9)
    c = np.radians([1.0, -2.0, 0.5])
    Wc = rotation_grid(0.5, 1.0, centre=c)
    assert np.allclose(Wc[0], c) and np.all(
        np.linalg.norm(Wc - c, axis=1) <= np.radians(1.0) + 1e-12
    )


def test_fast_kernels_match_the_proximity_kernels():
    rng = np.random.default_rng(3)
    P = rng.uniform(-0.1, 0.1, (200, 3))
    A = rng.uniform(-0.05, 0.05, (7, 3))
    B = A + rng.uniform(-0.03, 0.03, (7, 3))
    B[0] = A[0]  # a degenerate bone is a sphere
    got = _bone_distances(P, A, B) - 0.008
    np.testing.assert_allclose(got.T, capsule_surface_distances(P, A, B, 0.008), atol=1e-9)
    # a planar convex palm, tilted: exact
    sq = np.array([[0.04, 0.04, 0], [0.04, -0.04, 0], [-0.04, -0.05, 0], [-0.03, 0.04, 0]])
    C = np.stack([sq @ Rotation.from_rotvec(r).as_matrix().T for r in rng.normal(0, 1, (5, 3))])
    got = _palm_distances(P, C, 0.014)
    np.testing.assert_allclose(got.T, palm_surface_distances(P, C, 0.014), atol=1e-9)


@pytest.mark.parametrize("deg", [4.0, 8.0, 11.0])
def test_a_tilt_into_the_table_is_estimated(deg):
    seg, pivot, table, n, u = hand_on_plane()
    v = np.cross(n, u)
    rng = np.random.default_rng(int(deg))
    for _ in range(2):
        # an error about an axis in the table's plane (a rotation about its normal slides the
        # hand on the table: unobservable), signed so that the hand penetrates it
        a = rng.normal(size=2)
        axis = a[0] * u + a[1] * v
        axis /= np.linalg.norm(axis)
        err = None
        for sign in (1.0, -1.0):
            cand = sign * np.radians(deg) * axis
            meas = rotate_about(seg, pivot, cand)
            if -segment_surface_distances(meas, table)[0].min() > 0.001:
                err = cand
                break
        assert err is not None
        res = estimate_correction(meas, pivot, table)
        # the corrected hand's orientation error against the truth: C exp(err). The palm on a
        # plane is in contact as soon as one edge touches, so the energy cannot tell the
        # true pose from one tilted until the penetrating edge just touches: the estimate is
        # the least correction that removes the penetration (the prior's choice), which
        # undoes the part of the error that made the hand penetrate.
        resid = np.degrees((Rotation.from_matrix(res.R) * Rotation.from_rotvec(err)).magnitude())
        assert resid < deg - 1.0, (deg, res.angle_deg, resid)
        # the correction turns against the error
        assert res.axis @ (err / np.linalg.norm(err)) < -0.8
        assert res.penetration_before > 0.001
        assert res.penetration_after < 0.5 * res.penetration_before
        np.testing.assert_allclose(res.T_W_correction[:3, :3], res.R)
        np.testing.assert_allclose(res.T_W_correction @ np.r_[pivot, 1.0], np.r_[pivot, 1.0])


def test_without_an_error_the_estimate_stays_near_the_identity():
    seg, pivot, table, _, _ = hand_on_plane(gap=0.001)
    res = estimate_correction(seg, pivot, table)
    assert res.angle_deg < 1.0
    assert res.cost_after <= res.cost_before


def test_the_search_dispatches_to_the_estimate():
    seg, pivot, table, n, u = hand_on_plane()
    meas = rotate_about(seg, pivot, np.radians(6.0) * u)
    cfg = SearchConfig(reorient="estimate", estimate_prior_deg=4.0)
    via_search = reorient(meas, pivot, table, cfg)
    direct = estimate_correction(
        meas, pivot, table, config=dataclasses.replace(CorrectionConfig(), prior_deg=4.0)
    )
    np.testing.assert_allclose(via_search.R, direct.R)
    assert via_search.candidate_index == -1
    # the paper's search is still the default
    assert SearchConfig().reorient == "paper"
    assert reorient(meas, pivot, table).candidate_index >= 0


def test_a_far_hand_is_not_moved():
    seg, pivot, table, n, _ = hand_on_plane()
    off = make_transform(np.eye(3), n * 0.1)  # 10 cm above the table
    res = estimate_correction(seg.transformed(off), pivot + n * 0.1, table)
    assert res.angle_deg == 0.0


def test_config_validation():
    with pytest.raises(ConfigError):
        CorrectionConfig(prior_deg=0.0)
    with pytest.raises(ConfigError):
        CorrectionConfig(fine_step_deg=3.0, coarse_step_deg=2.0)
    with pytest.raises(ConfigError):
        CorrectionConfig(n_refine=0)
    with pytest.raises(ConfigError):
        SearchConfig(reorient="nearest")


def test_an_untouched_object_does_not_draw_the_hand():
    # the hand hovers 5 mm over the table and the object did not move with it: no correction
    seg, pivot, table, _, u = hand_on_plane(gap=0.005)
    hover = rotate_about(seg, pivot, np.radians(3.0) * u)
    assert -segment_surface_distances(hover, table)[0].min() < 0.0  # clear of the table
    free = estimate_correction(hover, pivot, table, touched=False)
    assert free.angle_deg == 0.0
    drawn = estimate_correction(hover, pivot, table, touched=True)
    assert drawn.angle_deg > 0.0
    # the search passes its touched flag through
    cfg = SearchConfig(reorient="estimate")
    assert reorient(hover, pivot, table, cfg, touched=False).angle_deg == 0.0


def test_hold_frames_that_repeat_the_grasp_frame_change_nothing():
    # The energy is the mean over the hold's frames: frames identical to the grasp frame give
    # the one-frame estimate exactly; a hold frame with the error undone (the fingers the
    # glove read at another instant, here the whole true hand) pulls the estimate toward it.
    seg, pivot, table, n, u = hand_on_plane()
    err = np.radians(8.0) * np.cross(n, u)
    meas = rotate_about(seg, pivot, err)
    if -segment_surface_distances(meas, table)[0].min() < 0.001:
        err, meas = -err, rotate_about(seg, pivot, -err)
    one = estimate_correction(meas, pivot, table)
    hold = dataclasses.replace(
        meas, **{f: np.repeat(getattr(meas, f), 2, axis=0) for f in ("a", "b", "palm", "valid",
                                                                      "pad", "lateral")}
    )  # fmt: skip
    same = estimate_correction(meas, pivot, table, hold=hold)
    np.testing.assert_allclose(same.R, one.R, atol=1e-12)
    assert same.cost_after == pytest.approx(one.cost_after, rel=1e-12)
    # via the search's dispatch too
    est = dataclasses.replace(SearchConfig(), reorient="estimate")
    np.testing.assert_allclose(reorient(meas, pivot, table, est, True, hold=hold).R, one.R)
