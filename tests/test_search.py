"""Tests of the Pass-2 hand re-orientation search."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from grasptrace import hand
from grasptrace.errors import ConfigError
from grasptrace.proximity import segment_surface_distances
from grasptrace.rotations import axis_angle_matrices, candidate_set
from grasptrace.search import SearchConfig as _SearchConfig
from grasptrace.search import _Pools, _Problem, reorient_brute_force
from grasptrace.search import reorient as _reorient
from grasptrace.transforms import make_transform, rotation_angle


# This module tests the paper's search (reorient = "paper"; the default is the estimate).
def SearchConfig(**kwargs) -> _SearchConfig:  # noqa: N802 (stands for the class)
    return _SearchConfig(**{"reorient": "paper", **kwargs})


def reorient(segments, pivot_W, object_points_W, config=None, touched=False, **kwargs):
    return _reorient(segments, pivot_W, object_points_W, config or SearchConfig(), touched,
                     **kwargs)  # fmt: skip


GRASP = dict(thumb_rotate=70, thumb_mcp=25, thumb_ip=25, thumb_abduction=25,
             index_mcp=50, index_pip=70, middle_mcp=50, middle_pip=70,
             ring_mcp=50, ring_pip=70, little_mcp=50, little_pip=70)  # fmt: skip


def _hand(deg=GRASP):
    glove = np.deg2rad([deg.get(c, 0.0) for c in hand.GLOVE18_COLUMNS])
    return hand.segments_from_glove(glove[None], np.eye(4)[None])[1]


def _about(R, pivot):
    return make_transform(R, pivot - R @ pivot)


def _cylinder(n_around=16, n_h=8, r=0.03, xc=0.14, zc=-0.0802, height=0.12):
    th = np.arange(n_around) * 2 * np.pi / n_around
    T, Y = np.meshgrid(th, np.linspace(-height / 2, height / 2, n_h))
    return np.c_[xc + r * np.cos(T).ravel(), Y.ravel(), zc + r * np.sin(T).ravel()]


def _single_capsule(a, b, radius=0.0075):
    """HandSegments with only index_dist valid (NaN elsewhere), at bone a-b."""
    segs = _hand({})
    k = hand.SEGMENT_INDEX["index_dist"] - 1
    A = np.full((1, 15, 3), np.nan)
    B = np.full((1, 15, 3), np.nan)
    A[0, k], B[0, k] = a, b
    valid = np.zeros((1, 16), bool)
    valid[0, k + 1] = True
    r = segs.radius.copy()
    r[k] = radius
    return type(segs)(A, B, r, np.full((1, 4, 3), np.nan), segs.palm_half_thickness, valid,
                      segs.pad, segs.lateral)  # fmt: skip


def _two_capsules(a, b, radius):
    """HandSegments with only thumb_dist and index_dist valid, at bones a[i]-b[i]."""
    segs = _hand({})
    ks = [hand.SEGMENT_INDEX["thumb_dist"] - 1, hand.SEGMENT_INDEX["index_dist"] - 1]
    A = np.full((1, 15, 3), np.nan)
    B = np.full((1, 15, 3), np.nan)
    valid = np.zeros((1, 16), bool)
    r = segs.radius.copy()
    for i, k in enumerate(ks):
        A[0, k], B[0, k] = a[i], b[i]
        valid[0, k + 1] = True
        r[k] = radius
    return type(segs)(A, B, r, np.full((1, 4, 3), np.nan), segs.palm_half_thickness, valid,
                      segs.pad, segs.lateral)  # fmt: skip


def _plane(z=0.0):
    x, y = np.meshgrid(np.arange(0.05, 0.2001, 0.005), np.arange(-0.03, 0.0301, 0.005))
    return np.c_[x.ravel(), y.ravel(), np.full(x.size, z)]


def _assert_same(fast, ref):
    assert fast.candidate_index == ref.candidate_index
    assert fast.n_feasible == ref.n_feasible and fast.feasible == ref.feasible
    assert np.array_equal(fast.distance_after, ref.distance_after)
    assert fast.cost_after == ref.cost_after and fast.cost_before == ref.cost_before
    assert fast.penetration_after == ref.penetration_after
    assert fast.warnings == ref.warnings


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_equals_brute_force_on_random_perturbed_grasps(seed):
    rng = np.random.default_rng(seed)
    segs = _hand()
    P = _cylinder() + rng.normal(scale=0.002, size=(128, 3))
    pivot = np.array([0.0, 0.0, 0.0]) + rng.normal(scale=0.01, size=3)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = np.deg2rad(rng.uniform(3.0, 10.0))
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    R = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K
    moved = segs.transformed(_about(R, pivot))
    fast = reorient(moved, pivot, P)
    _assert_same(fast, reorient_brute_force(moved, pivot, P))
    # The reported pose: applying the correction gives the distances reported.
    corrected = moved.transformed(fast.T_W_correction)
    d = segment_surface_distances(corrected, P)[0].min(axis=1)
    assert np.allclose(d, fast.distance_after, atol=1e-12)
    assert fast.penetration_after <= 0.001 if fast.feasible else True


def test_capsule_pushed_into_a_plane_is_rotated_out():
    segs = _single_capsule([0.1, 0.0, 0.003], [0.15, 0.0, 0.003])  # 4.5 mm deep
    pivot = np.zeros(3)
    P = _plane()
    res = reorient(segs, pivot, P)
    assert np.isclose(res.penetration_before, 0.0045, atol=1e-12)
    assert res.feasible and res.penetration_after <= 0.001 and res.cost_after == 0.0
    assert res.angle_deg > 0 and res.n_feasible > 0
    # The correction lifts the bone (rotation about the pivot moves it up).
    a_new = res.T_W_correction[:3, :3] @ np.array([0.1, 0.0, 0.003])
    assert a_new[2] > 0.003 + 0.002
    _assert_same(res, reorient_brute_force(segs, pivot, P))
    assert any("index_dist" not in w and "palm" in w for w in res.warnings)


def test_identity_when_already_feasible_and_optimal():
    segs = _single_capsule([0.1, 0.0, 0.0075], [0.15, 0.0, 0.0075])  # resting on the plane
    res = reorient(segs, np.zeros(3), _plane())
    assert res.candidate_index == 0 and res.angle_deg == 0.0
    assert np.array_equal(res.R, np.eye(3)) and np.array_equal(res.T_W_correction, np.eye(4))
    assert res.cost_before == 0.0 and res.cost_after == 0.0 and res.feasible


def _surface_points(segs):
    """Points on the middle of every capsule's surface and on the palm's faces."""
    a, b, r = segs.a[0], segs.b[0], segs.radius
    pts = []
    for k in range(15):
        u = (b[k] - a[k]) / np.linalg.norm(b[k] - a[k])
        e1 = np.cross(u, [0.3, 0.5, 0.8])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(u, e1)
        for t in (0.4, 0.6):
            for phi in np.linspace(0, 2 * np.pi, 6, endpoint=False):
                c = a[k] + t * (b[k] - a[k])
                pts.append(c + r[k] * (np.cos(phi) * e1 + np.sin(phi) * e2))
    q = segs.palm[0]
    n = np.cross(q[1] - q[0], q[2] - q[0])
    n /= np.linalg.norm(n)
    for w in ((0.4, 0.3, 0.3), (0.3, 0.3, 0.4), (0.34, 0.33, 0.33)):
        c = w[0] * q[0] + w[1] * q[2] + w[2] * q[3]
        pts += [c + segs.palm_half_thickness * n, c - segs.palm_half_thickness * n]
    P = np.array(pts)
    d = segment_surface_distances(segs, P)[0].min(axis=0)
    return P[d >= -1e-4]  # drop points inside a neighbouring segment


def test_a_perturbation_that_is_a_candidate_is_recovered_exactly():
    segs = _hand()
    P = _surface_points(segs)
    pivot = np.zeros(3)
    cs = candidate_set()
    j0 = 1 + 7 * 52 + 5
    for j in (j0, 1 + 61 * 52 + 1):
        moved = segs.transformed(_about(cs.R[j].T, pivot))
        res = reorient(moved, pivot, P)
        assert res.feasible and res.cost_after < 1e-12 and res.penetration_before > 0.001
        # Within a step of the true correction (a neighbouring axis at the same angle can also
        # keep every point within 1 mm: a tie broken by index).
        assert rotation_angle(res.R.T @ cs.R[j]) <= cs.step
        assert np.isclose(res.angle_deg, np.rad2deg(cs.angle[j]), atol=1e-12)
    assert reorient(segs.transformed(_about(cs.R[j0].T, pivot)), pivot, P).candidate_index == j0


def test_infeasible_everywhere_takes_the_least_penetration():
    # A point at the pivot on the bone stays 9.5 mm deep under every rotation about the pivot.
    segs = _single_capsule([0.0, 0.0, 0.0], [0.03, 0.0, 0.0], radius=0.0095)
    P = np.array([[0.0, 0.0, 0.0], [0.02, 0.0, 0.012], [0.05, 0.0, 0.0]])
    paper = SearchConfig(squeeze_angle_deg=0.0)  # the fixed bound
    res = reorient(segs, np.zeros(3), P, paper)
    assert not res.feasible and res.n_feasible == 0
    assert np.isclose(res.penetration_after, 0.0095, atol=1e-15)
    assert res.candidate_index == 0  # all tie at 9.5 mm: the smallest angle
    assert res.penetration_bound == 0.001
    assert any("least penetration" in w for w in res.warnings)
    _assert_same(res, reorient_brute_force(segs, np.zeros(3), P, paper))
    # With the squeeze bound (default) 9.5 mm is the least within 12°: the bound rises to
    # 10 mm and every candidate is feasible.
    res = reorient(segs, np.zeros(3), P)
    assert res.feasible and res.n_feasible == 4161
    assert np.isclose(res.penetration_bound, 0.0095 + 0.0005, atol=1e-15)
    assert any("raised to 10.0 mm" in w for w in res.warnings)
    _assert_same(res, reorient_brute_force(segs, np.zeros(3), P))


def test_a_squeezed_object_keeps_the_hand_near_the_measured_pose():
    # Two fingertips 3 mm inside opposite faces of a slab thinner than they are, one cost
    # segment each: no rotation about the pivot frees both. With the fixed 1 mm bound the
    # search swings the hand by 40° until a finger slips off the slab; the squeeze bound keeps
    # it within a few steps of the measured pose.
    w = 0.012  # slab thickness along y
    x = np.linspace(-0.06, 0.06, 31)
    z = np.linspace(-0.06, 0.06, 31)
    X, Z = np.meshgrid(x, z)
    faces = [np.column_stack([X.ravel(), np.full(X.size, s * w / 2), Z.ravel()]) for s in (-1, 1)]
    P = np.vstack(faces)
    r = 0.008
    a = np.array([[0.0, -w / 2 - r + 0.003, 0.0], [0.0, w / 2 + r - 0.003, 0.0]])
    segs = _two_capsules(a, a + [0.0, 0.0, 0.015], r)
    pivot = np.array([0.0, 0.0, 0.12])
    fixed = reorient(segs, pivot, P, SearchConfig(squeeze_angle_deg=0.0))
    res = reorient(segs, pivot, P)
    assert fixed.angle_deg > 30.0 and fixed.penetration_bound == 0.001
    assert res.angle_deg < 3.0 and 0.002 < res.penetration_bound < 0.0035
    assert res.penetration_after <= res.penetration_bound
    _assert_same(res, reorient_brute_force(segs, pivot, P))


def test_invalid_segments_are_left_out_and_reported():
    segs = _hand()
    kp = np.full((1, 21, 3), np.nan)
    pts = _cylinder()
    good = hand.segments_from_glove(
        np.deg2rad([GRASP.get(c, 0.0) for c in hand.GLOVE18_COLUMNS])[None], np.eye(4)[None]
    )[0]
    kp[0] = good[0]
    kp[0, 12] = np.nan  # middle tip missing
    broken = hand.segments_from_keypoints(kp, np.eye(4)[None], pad=segs.pad)
    R = candidate_set().R[1 + 3 * 52 + 4]
    moved = broken.transformed(_about(R, np.zeros(3)))
    res = reorient(moved, np.zeros(3), pts)
    k = hand.SEGMENT_INDEX["middle_dist"]
    assert res.distance_after[k] == np.inf and not res.cost_segments[k]
    assert any("middle_dist" in w for w in res.warnings)
    assert np.all(np.isfinite(np.delete(res.distance_after, k)))
    _assert_same(res, reorient_brute_force(moved, np.zeros(3), pts))


def test_hand_far_from_the_object_is_not_reoriented():
    res = reorient(_hand(), np.zeros(3), _cylinder() + [0.0, 0.0, -0.5])
    assert res.candidate_index == 0 and not res.cost_segments.any()
    assert any("not re-oriented" in w for w in res.warnings)


def test_bad_inputs_and_config():
    with pytest.raises(ConfigError, match="max_penetration"):
        SearchConfig(max_penetration=-1.0)
    with pytest.raises(ConfigError, match="weights"):
        SearchConfig(weights=(1.0,) * 3)
    segs = _hand()
    with pytest.raises(Exception, match="object_points_W"):
        reorient(segs, np.zeros(3), np.zeros((0, 3)))
    with pytest.raises(Exception, match="pivot_W"):
        reorient(segs, np.array([np.nan, 0, 0]), _cylinder())


# --------------------------------------------------------------------------- exact bounds
# The search decides most (candidate, segment) pairs by bounds; each bound is checked here
# against the plain evaluation, and the whole search against the plain loop on many cases.


def _random_case(seed):
    """A perturbed grasp around a jittered cylinder (or a plane under the palm)."""
    rng = np.random.default_rng(seed)
    deg = {k: v * rng.uniform(0.7, 1.3) for k, v in GRASP.items()}
    segs = _hand(deg)
    if seed % 4 == 3:  # a table under the palm: the palm's pieces and triangles are exercised
        P = _plane(z=float(np.min(segs.palm[0][:, 2])) - 0.006 - rng.uniform(0, 0.004))
        P = P[rng.permutation(P.shape[0])[:160]]
    else:
        P = _cylinder(n_around=12, n_h=8, r=rng.uniform(0.025, 0.035))
        P += rng.normal(scale=0.002, size=P.shape)
    pivot = rng.normal(scale=0.01, size=3)
    axis = rng.normal(size=3)
    R = axis_angle_matrices(axis / np.linalg.norm(axis), np.deg2rad(rng.uniform(2.0, 12.0)))
    return segs.transformed(_about(R, pivot)), pivot, P


def _drop_keypoints(segs_glove_deg, missing, pad):
    glove = np.deg2rad([segs_glove_deg.get(c, 0.0) for c in hand.GLOVE18_COLUMNS])
    kp = hand.segments_from_glove(glove[None], np.eye(4)[None])[0].copy()
    kp[0, list(missing)] = np.nan
    return hand.segments_from_keypoints(kp, np.eye(4)[None], pad=pad)


@pytest.mark.parametrize("seed", range(8))
def test_equals_brute_force_on_many_cases(seed):
    segs, pivot, P = _random_case(seed)
    # cost_radius 1 cm: every case has cost segments (at 5 mm some stop at the identity)
    config = (
        SearchConfig(step_deg=2.3, max_deg=46.0, cost_radius=0.01)
        if seed % 2
        else SearchConfig(max_deg=23.0, cost_radius=0.01)
    )
    fast = reorient(segs, pivot, P, config)
    ref = reorient_brute_force(segs, pivot, P, config)
    _assert_same(fast, ref)
    assert fast.n_evaluated < ref.n_evaluated  # the bounds did skip work


def test_small_batches_give_the_same_answer():
    segs, pivot, P = _random_case(3)
    config = SearchConfig(max_deg=23.0, cost_radius=0.01)
    small = reorient(segs, pivot, P, dataclasses.replace(config, chunk_elements=1000))
    _assert_same(small, reorient(segs, pivot, P, config))
    _assert_same(small, reorient_brute_force(segs, pivot, P, config))


@pytest.mark.parametrize("seed", [10, 11])
def test_equals_brute_force_when_nothing_is_feasible(seed):
    # The pivot inside the palm slab, and object points around it: deep under every rotation.
    segs, _, P = _random_case(seed)
    rng = np.random.default_rng(seed)
    pivot = segs.palm[0].mean(axis=0)
    P = np.concatenate([P, pivot + rng.normal(scale=0.001, size=(6, 3))])
    config = SearchConfig(step_deg=2.3, max_deg=46.0, squeeze_angle_deg=0.0)  # fixed bound
    fast = reorient(segs, pivot, P, config)
    ref = reorient_brute_force(segs, pivot, P, config)
    assert not ref.feasible and ref.n_feasible == 0
    _assert_same(fast, ref)
    assert any("least penetration" in w for w in fast.warnings)
    # The squeeze bound, found exactly by the fast search's bounds too, makes some feasible.
    config = SearchConfig(step_deg=2.3, max_deg=46.0)
    fast = reorient(segs, pivot, P, config)
    ref = reorient_brute_force(segs, pivot, P, config)
    assert ref.feasible and ref.penetration_bound > 0.001
    assert fast.penetration_bound == ref.penetration_bound
    _assert_same(fast, ref)


@pytest.mark.parametrize(("seed", "missing"), [(20, (12,)), (21, (8, 16)), (22, (4, 5))])
def test_equals_brute_force_with_invalid_segments(seed, missing):
    rng = np.random.default_rng(seed)
    segs = _drop_keypoints(GRASP, missing, _hand().pad)
    axis = rng.normal(size=3)
    R = axis_angle_matrices(axis / np.linalg.norm(axis), np.deg2rad(rng.uniform(3.0, 9.0)))
    pivot = rng.normal(scale=0.01, size=3)
    moved = segs.transformed(_about(R, pivot))
    P = _cylinder(n_around=12, n_h=8) + rng.normal(scale=0.002, size=(96, 3))
    config = SearchConfig(step_deg=2.3, max_deg=46.0, max_penetration=0.0005)
    fast = reorient(moved, pivot, P, config)
    _assert_same(fast, reorient_brute_force(moved, pivot, P, config))
    assert not fast.cost_segments[~moved.valid[0]].any()
    assert np.all(fast.distance_after[~moved.valid[0]] == np.inf)


def test_equals_brute_force_with_other_weights_and_radius():
    segs, pivot, P = _random_case(5)
    w = tuple(np.random.default_rng(5).uniform(0.0, 2.0, 16))
    config = SearchConfig(step_deg=2.3, max_deg=46.0, weights=w, cost_radius=0.035,
                          max_penetration=0.0)  # fmt: skip
    _assert_same(reorient(segs, pivot, P, config), reorient_brute_force(segs, pivot, P, config))


def _problem(seed=0):
    segs, pivot, P = _random_case(seed)
    return _Problem(segs, pivot, P, SearchConfig())


def _exact_min(prob, J, S):
    """Plain least distance of each (candidate, segment) pair over all object points."""
    return np.array([prob.candidate_distances(j)[s].min() for j, s in zip(J, S, strict=True)])


def test_centre_and_piece_bounds_bracket_the_least_distance():
    prob = _problem(1)
    rng = np.random.default_rng(0)
    J = rng.integers(0, prob.N, 300)
    S = rng.integers(0, 16, 300)
    exact = _exact_min(prob, J, S)
    for bound in (prob.centre_bound, prob.piece_bound):
        lb, ub = bound(J, S)
        assert np.all(lb <= exact) and np.all(exact <= ub)
    lb_c, _ = prob.centre_bound(J, S)
    lb_p, _ = prob.piece_bound(J, S)
    long = prob.seg_pieces[S] > 1
    assert np.mean(lb_p[long] > lb_c[long] + 1e-4) > 0.5  # the pieces are the tighter bound


def test_ball_eval_is_exact_within_its_band_and_a_bound_beyond():
    prob = _problem(2)
    rng = np.random.default_rng(1)
    J = rng.integers(0, prob.N, 400)
    S = rng.integers(0, 16, 400)
    exact = _exact_min(prob, J, S)
    band = rng.uniform(-0.002, 0.02, 400)
    v, arg = prob.ball_eval(J, S, band)
    inside = v <= band
    assert inside.any() and (~inside).any()
    assert np.array_equal(v[inside], exact[inside])  # bit-identical to the plain evaluation
    assert np.all(exact[~inside] > band[~inside])
    found = arg >= 0
    assert np.array_equal(prob.pair_distances(J[found], S[found], arg[found]), v[found])
    # exact_eval is exact given any upper bound (here: one point's distance).
    seed_d = prob.pair_distances(J, S, np.zeros(400, int))
    assert np.array_equal(prob.exact_eval(J, S, seed_d)[0], exact)


def test_perp_bounds_the_movement_along_an_axis():
    prob = _problem(3)
    cs = prob.cands
    rng = np.random.default_rng(2)
    for _ in range(50):
        a = int(rng.integers(len(cs.axes)))
        k0, k1 = rng.integers(0, cs.n_steps + 1, 2)
        j0, j1 = (0 if k == 0 else 1 + a * cs.n_steps + k - 1 for k in (k0, k1))
        bound = 2 * np.sin(0.5 * abs(k1 - k0) * cs.step) * prob.perp[a]
        ends = [prob.capA, prob.capA + prob.capD]
        for end in ends:
            move = np.linalg.norm(end[j1] - end[j0], axis=1)
            assert np.all(move <= bound[1:] + 1e-15)
        # and the least distances move no more than that
        d0, d1 = (prob.candidate_distances(j).min(axis=1) for j in (j0, j1))
        ok = prob.valid
        assert np.all(np.abs(d1 - d0)[ok] <= bound[ok] + 1e-12)


def test_pools_store_and_gather():
    pools = _Pools(5)
    pools.store(np.array([3, 1]), np.array([7, 8, 9, 4]), np.array([3, 1]), 2, np.array([0.1, 0.2]))
    pools.store(np.array([0]), np.arange(20000), np.array([20000]), 4, np.array([0.3]))  # grows
    idx, lens = pools.gather(np.array([1, 3, 2, 0]))
    assert lens.tolist() == [1, 3, 0, 20000]
    assert idx[:4].tolist() == [4, 7, 8, 9] and np.array_equal(idx[4:], np.arange(20000))
    assert pools.k[3] == 2 and pools.band[0] == 0.3 and pools.band[2] == -np.inf


def test_a_touched_object_draws_the_nearest_segments_in():
    # The hand lifted 2.5 cm off the cylinder: nothing is within cost_radius, so without
    # evidence of contact the hand stays; told the object moved with it (touched), the
    # segments nearest the object are drawn to it, exactly as the brute force does.
    segs = _hand()
    P = _cylinder()
    pivot = np.zeros(3)
    away = segs.transformed(make_transform(np.eye(3), [0.0, 0.0, 0.025]))
    plain = reorient(away, pivot, P)
    assert plain.candidate_index == 0 and any("not re-oriented" in w for w in plain.warnings)
    res = reorient(away, pivot, P, touched=True)
    _assert_same(res, reorient_brute_force(away, pivot, P, touched=True))
    assert any("moved with the hand" in w for w in res.warnings)
    assert res.candidate_index != 0 and res.cost_after < res.cost_before
    assert res.distance_after.min() < away_min(away, P) - 0.005


def away_min(segs, P):
    return float(segment_surface_distances(segs, P)[0].min())


def test_the_cost_radius_widens_by_the_measured_penetration():
    # A finger 4 mm inside one face of a slab and the thumb 12 mm off the other: the tracker
    # error that pushed the finger in moved the thumb away, so the thumb enters the cost.
    w, r = 0.012, 0.008
    x = np.linspace(-0.06, 0.06, 31)
    X, Z = np.meshgrid(x, x)
    P = np.vstack(
        [np.column_stack([X.ravel(), np.full(X.size, s * w / 2), Z.ravel()]) for s in (-1, 1)]
    )
    a = np.array([[0.0, -w / 2 - r - 0.012, 0.0], [0.0, w / 2 + r - 0.004, 0.0]])
    segs = _two_capsules(a, a + [0.0, 0.0, 0.015], r)
    pivot = np.array([0.0, 0.0, 0.12])
    thumb, index = hand.SEGMENT_INDEX["thumb_dist"], hand.SEGMENT_INDEX["index_dist"]
    narrow = reorient(segs, pivot, P, SearchConfig(widen_by_penetration=False))
    assert narrow.cost_segments[index] and not narrow.cost_segments[thumb]
    wide = SearchConfig(widen_by_penetration=True)
    res = reorient(segs, pivot, P, wide)
    assert res.cost_segments[index] and res.cost_segments[thumb]
    assert res.distance_after[thumb] < narrow.distance_after[thumb]
    _assert_same(res, reorient_brute_force(segs, pivot, P, wide))
    assert np.array_equal(reorient(segs, pivot, P).cost_segments, narrow.cost_segments)
