"""Tests of grasptrace.correction: the Pass-2 tracker-error estimate (reorient = "estimate")."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from grasptrace.correction import (
    AfterEvidence,
    CorrectionConfig,
    _bone_distances,
    _Evidence,
    _Geometry,
    _palm_distances,
    after_explained,
    estimate_correction,
    rotation_grid,
)
from grasptrace.errors import ConfigError, GrasptraceError
from grasptrace.hand import SEGMENT_WEIGHTS, HandModel, segments_from_glove
from grasptrace.proximity import (
    capsule_surface_distances,
    palm_surface_distances,
    segment_surface_distances,
)
from grasptrace.search import SearchConfig, reorient
from grasptrace.transforms import invert_transform, make_transform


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
    # The contact term draws the segments held 1 mm off onto the plane: a tilt of about a
    # degree, which the prior bounds (1.18° at the 7° prior, 0.59° at the former 5°).
    assert res.angle_deg < 1.5
    assert res.penetration_after <= 0.001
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
    # the estimate is the default (BENCHMARKS.md, issue 16, seventh session); the paper's
    # search stays available by name
    assert SearchConfig().reorient == "estimate"
    assert reorient(meas, pivot, table).candidate_index == -1
    paper = SearchConfig(reorient="paper")
    assert reorient(meas, pivot, table, paper).candidate_index >= 0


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


def box_under_the_palm(table, n, u, depth=0.04, step=0.003):
    """The table patch (of :func:`hand_on_plane`: normal n, in-plane axis u) as the top face of
    a box ``depth`` deep: its points and outward unit normals in W (both faces of each axis)."""
    centre = table.mean(axis=0)
    v = np.cross(n, u)
    cu, cv = (table - centre) @ u, (table - centre) @ v
    lo, hi = np.array([cu.min(), cv.min(), -depth]), np.array([cu.max(), cv.max(), 0.0])
    pts, nrm = [], []
    for axis in range(3):
        a, b = [i for i in range(3) if i != axis]
        ga = np.arange(lo[a], hi[a] + 1e-9, step)
        gb = np.arange(lo[b], hi[b] + 1e-9, step)
        A, B = (x.ravel() for x in np.meshgrid(ga, gb, indexing="ij"))
        for side, sign in ((lo[axis], -1.0), (hi[axis], 1.0)):
            q = np.zeros((len(A), 3))
            q[:, a], q[:, b], q[:, axis] = A, B, side
            e = np.zeros(3)
            e[axis] = sign
            pts.append(q)
            nrm.append(np.repeat(e[None], len(A), axis=0))
    basis = np.stack([u, v, n], axis=1)  # box coordinates (u, v, n) -> W
    P = np.concatenate(pts) @ basis.T + centre
    N = np.concatenate(nrm) @ basis.T
    return P, N


def held_error_case(err, turn, shift):
    """A hand on a box top measured with the tracker orientation error ``err`` (a rotation
    vector in W about the sensor, held over the hold); during the hold the true hand turns by
    ``turn`` (rotation vector) and its sensor moves by ``shift`` (m). Returns the measured
    segments at the grasp, the pivot, the box's points in W and the AfterEvidence an exact
    3DTM would give (the object frame is W at the grasp)."""
    seg, pivot, table, n, u = hand_on_plane()
    P, N = box_under_the_palm(table, n, u)
    E = Rotation.from_rotvec(err).as_matrix()
    H_true_k = make_transform(np.eye(3), pivot)
    H_true_r = make_transform(Rotation.from_rotvec(turn).as_matrix(), pivot + shift)
    H_meas_k = make_transform(E @ H_true_k[:3, :3], H_true_k[:3, 3])
    H_meas_r = make_transform(E @ H_true_r[:3, :3], H_true_r[:3, 3])
    T_W_O_grasp = np.eye(4)
    moved = H_meas_r @ invert_transform(H_meas_k) @ T_W_O_grasp  # Pass 3's prediction
    after = H_true_r @ invert_transform(H_true_k) @ T_W_O_grasp  # where the box really went
    evidence = AfterEvidence(
        T_W_O_grasp=T_W_O_grasp, T_W_O_moved=moved, pivot_release_W=pivot + shift,
        T_W_O_after=after, points_O=P, normals_O=N,
    )  # fmt: skip
    return rotate_about(seg, pivot, err), pivot, P, evidence, n


def test_the_after_pose_is_met_by_the_true_correction_only():
    err = np.radians([3.0, -5.0, 4.0])
    _, pivot, _, ev, _ = held_error_case(err, np.radians([0.0, 70.0, 20.0]), [0.2, 0.1, 0.05])
    W = np.stack([-err, np.zeros(3), err, -0.5 * err])
    rms = ev.rms(W, pivot)
    assert rms[0] < 1e-9  # the correction that undoes the held error carries the box there
    # uncorrected, the 7.1° error turned with the hand moves the box's faces by millimetres
    assert rms[1] > 0.003 and rms[2] > rms[1] and rms[1] > rms[3] > rms[0]
    # A displacement along the surface costs nothing to first order: a ball spun by 10° about
    # its centre in the after pose (its spin, which 3DTM cannot see) costs r(1 - cos 10°);
    # the box, which 3DTM can see turned, costs millimetres.
    c = ev.points_O.mean(axis=0)
    spin = Rotation.from_rotvec(np.radians(10.0) * np.array([0.6, 0.0, 0.8]))
    T_spin = make_transform(np.eye(3), c) @ make_transform(spin.as_matrix(), -spin.apply(c))
    spun_box = dataclasses.replace(ev, T_W_O_after=ev.T_W_O_after @ T_spin)
    d = Rotation.random(400, random_state=5).apply([1.0, 0.0, 0.0])
    ball = dataclasses.replace(spun_box, points_O=c + 0.03 * d, normals_O=d)
    assert ball.rms(W[:1], pivot)[0] < 0.03 * (1 - np.cos(np.radians(10.0))) + 1e-9
    assert spun_box.rms(W[:1], pivot)[0] > 0.002


def test_the_after_pose_rms_matches_the_poses_point_by_point():
    # the second-moment form against the predicted pose built as matrices, point by point
    err = np.radians([2.0, 6.0, -3.0])
    _, pivot, _, ev, _ = held_error_case(err, np.radians([10.0, -40.0, 25.0]), [0.1, 0.2, 0.0])
    rng = np.random.default_rng(8)
    W = rng.normal(0.0, 0.1, (6, 3))
    got = ev.rms(W, pivot)
    A = ev.T_W_O_moved @ invert_transform(ev.T_W_O_grasp)
    for w, r in zip(W, got, strict=True):
        C = Rotation.from_rotvec(w).as_matrix()
        L_k = make_transform(C, pivot - C @ pivot)
        L_r = make_transform(C, ev.pivot_release_W - C @ ev.pivot_release_W)
        pred = L_r @ A @ invert_transform(L_k) @ ev.T_W_O_grasp
        P = np.c_[ev.points_O, np.ones(len(ev.points_O))]
        d = (P @ pred.T)[:, :3] - (P @ ev.T_W_O_after.T)[:, :3]
        N_W = ev.normals_O @ ev.T_W_O_after[:3, :3].T
        want = np.sqrt(np.mean(np.einsum("mi,mi->m", d, N_W) ** 2))
        assert r == pytest.approx(want, rel=1e-9, abs=1e-12)


def test_the_after_pose_fixes_the_error_the_contacts_cannot_see():
    # An error about the box top's normal slides the palm on the top: the contacts cannot see
    # it and the estimate keeps it. The hand turns during the hold, so the after pose can.
    _, _, _, _, n = held_error_case(np.zeros(3), np.zeros(3), np.zeros(3))
    err = np.radians(7.0) * n
    meas, pivot, P, ev, _ = held_error_case(err, np.radians([60.0, 0.0, 30.0]), [0.15, 0.1, 0])
    E = Rotation.from_rotvec(err)

    def residual(res):
        return np.degrees((Rotation.from_matrix(res.R) * E).magnitude())

    blind = estimate_correction(meas, pivot, P)
    seen = estimate_correction(meas, pivot, P, after=ev)
    assert residual(blind) > 5.0
    # What is left moves the box's faces by less than the term's scale (2 mm, the tracker's
    # position noise), so the prior keeps it: 2.3° here, 1.5° at weight 30.
    assert residual(seen) < 2.5
    # the term is off at weight 0, and the search passes the evidence through
    off = estimate_correction(
        meas, pivot, P, after=ev, config=dataclasses.replace(CorrectionConfig(), after_weight=0.0)
    )
    np.testing.assert_allclose(off.R, blind.R, atol=1e-12)
    off_warm = estimate_correction(
        meas, pivot, P, after=dataclasses.replace(ev, start_W=np.zeros(3)),
        config=dataclasses.replace(CorrectionConfig(), after_weight=0.0),
    )  # fmt: skip
    np.testing.assert_allclose(off_warm.R, blind.R, atol=1e-12)
    cfg = SearchConfig(reorient="estimate")
    np.testing.assert_allclose(reorient(meas, pivot, P, cfg, True, after=ev).R, seen.R)
    # the second look: near the first look's estimate and the pose's best fit, not the ball
    start = Rotation.from_matrix(blind.R).as_rotvec()
    warm = estimate_correction(meas, pivot, P, after=dataclasses.replace(ev, start_W=start))
    assert residual(warm) < 2.5 and warm.n_evaluated < 0.7 * seen.n_evaluated
    assert (
        np.degrees((Rotation.from_matrix(warm.R) * Rotation.from_matrix(seen.R).inv()).magnitude())
        < 1.0
    )
    # a pose after that no tracker error explains (the box found 10 cm off) is not used
    moved = make_transform(np.eye(3), [0.1, 0.0, 0.0])
    wrong = dataclasses.replace(ev, T_W_O_after=moved @ ev.T_W_O_after)
    ignored = estimate_correction(meas, pivot, P, after=wrong)
    np.testing.assert_allclose(ignored.R, blind.R, atol=1e-12)
    assert any("explains the pose after the task" in w for w in ignored.warnings)
    assert not any("explains the pose after" in w for w in seen.warnings)
    # the gate alone says the same (the pipeline asks it before a second look, which would
    # repeat the first): the same warning for the wrong pose, a fit for the right one
    best, why = after_explained(wrong, pivot)
    assert best is None and why in ignored.warnings
    best, why = after_explained(ev, pivot)
    assert why is None and np.degrees(np.linalg.norm(best + err)) < 1.0
    # asked again about the same evidence and pivot (each estimate of a look asks), the
    # answer is the one kept, read-only; another pivot is asked anew
    assert after_explained(ev, pivot) is after_explained(ev, pivot)
    assert not after_explained(ev, pivot)[0].flags.writeable
    assert after_explained(ev, pivot + 0.01) is not after_explained(ev, pivot)


def test_after_evidence_validation():
    _, _, _, ev, _ = held_error_case(np.zeros(3), np.zeros(3), np.zeros(3))
    with pytest.raises(ConfigError, match="pivot_release_W"):
        dataclasses.replace(ev, pivot_release_W=[0.0, np.nan, 0.0])
    with pytest.raises(ConfigError, match="start_W"):
        dataclasses.replace(ev, start_W=[0.0, 0.1])
    with pytest.raises(ConfigError, match="one shape"):
        dataclasses.replace(ev, normals_O=ev.normals_O[:-1])
    with pytest.raises(ConfigError, match="finite"):
        bad = ev.points_O.copy()
        bad[0, 0] = np.inf
        dataclasses.replace(ev, points_O=bad)
    with pytest.raises(GrasptraceError, match="T_W_O_after"):
        dataclasses.replace(ev, T_W_O_after=np.eye(3))
    with pytest.raises(ConfigError):
        CorrectionConfig(after_weight=-1.0)
    with pytest.raises(ConfigError):
        CorrectionConfig(after_scale=0.0)
    assert not ev.points_O.flags.writeable


def test_accept_constrains_the_estimate_to_the_accepted_rotations():
    # A hand 1 mm above a table: the unconstrained estimate stays near the identity. Refusing
    # every rotation under 4 deg gives the least-energy rotation of at least 4 deg: on the
    # coarse grid's and the finer grids' accepted points, and about an axis that keeps the
    # hand out of the table (a rotation about the table's normal slides it on the table).
    seg, pivot, table, n, _ = hand_on_plane(gap=0.001)
    free = estimate_correction(seg, pivot, table)
    asked = []

    def accept(W, D):
        assert D.shape == (len(W), 16)
        asked.append(len(W))
        return np.degrees(np.linalg.norm(W, axis=1)) >= 4.0 - 1e-9

    res = estimate_correction(seg, pivot, table, accept=accept)
    assert free.angle_deg < 1.5  # as in test_without_an_error_the_estimate_stays_near_...
    assert 4.0 - 1e-9 <= res.angle_deg < 5.0
    assert res.cost_after >= free.cost_after
    assert not res.warnings
    assert 0 < sum(asked) <= 64 + 3 * 2 * 64  # the coarse stage, then 3 seeds x 2 finer grids
    # brute force: the least energy over a 0.4-deg grid of the accepted rotations up to 6 deg
    evidence = _Evidence(
        [_Geometry(seg, pivot, table)], np.asarray(SEGMENT_WEIGHTS), CorrectionConfig()
    )
    W = rotation_grid(0.4, 6.0)
    E, _ = evidence.energy(W[np.degrees(np.linalg.norm(W, axis=1)) >= 4.0 - 1e-9])
    assert E.min() - 1e-9 <= res.cost_after <= E.min() + 0.1  # coarse to fine, not exact
    assert res.cost_after - free.cost_after < 1.0  # about the prior's price of 4 deg (0.64)


def test_accept_that_takes_nothing_keeps_the_unconstrained_estimate():
    seg, pivot, table, _, _ = hand_on_plane(gap=0.001)
    free = estimate_correction(seg, pivot, table)
    res = estimate_correction(seg, pivot, table, accept=lambda W, D: np.zeros(len(W), bool))
    np.testing.assert_allclose(res.R, free.R)
    assert any("none of the 64 corrections" in w for w in res.warnings)


def test_the_pools_leave_the_distances_as_with_every_point():
    # The pools keep, per segment, only the points that can be its nearest within the clip at
    # some rotation of the batch: the distances must be those over every object point, for
    # the coarse ball and for a refinement grid off the identity, on a hand curled around a
    # box (segments touching, penetrating and far) and for a band wider than the clip.
    from grasptrace.hand import GLOVE18_COLUMNS

    glove = np.radians([40.0 if "mcp" in c or "pip" in c else 10.0 for c in GLOVE18_COLUMNS])
    _, seg = segments_from_glove(glove[None], np.eye(4)[None], HandModel())
    pivot = seg.palm[0].mean(axis=0) + np.array([0.0, 0.0, 0.03])
    rng = np.random.default_rng(3)
    centre = seg.palm[0].mean(axis=0) + np.array([0.02, 0.0, -0.03])
    X = centre + rng.uniform(-0.05, 0.05, (3000, 3)) * [1.0, 1.0, 0.6]
    geo = _Geometry(seg, pivot, X)
    everything = [np.arange(len(X)) if geo.valid[s] else np.zeros(0, int) for s in range(16)]
    for W in (rotation_grid(2.5, 15.0), rotation_grid(0.8, 3.6, centre=np.radians([3, -4, 2]))):
        for clip in (0.007, 0.02):
            pools = geo.pools(W, clip)
            assert sum(len(p) for p in pools) < 0.5 * sum(len(p) for p in everything)
            np.testing.assert_allclose(
                geo.distances(W, pools, clip), geo.distances(W, everything, clip), atol=1e-12
            )
