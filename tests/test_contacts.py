"""Tests of grasptrace.contacts: effective contacts, N0/N1, predicates, JSON."""

from __future__ import annotations

import json

import numpy as np
import pytest

from grasptrace.contacts import (
    contact_on_side,
    contact_web,
    digit_of,
    digits_touching,
    tangent_plane_distances,
    touches,
)
from grasptrace.errors import GrasptraceError
from grasptrace.hand import SEGMENT_NAMES, HandModel, HandSegments
from grasptrace.surface import OrientedPoints
from grasptrace.transforms import apply_transform, make_transform, rot_x, rot_z

MODEL = HandModel()
RADII = MODEL.capsule_radii
HT = MODEL.palm_half_thickness
CAPSULE = {name: i for i, name in enumerate(SEGMENT_NAMES[1:])}


def hand(capsules=None, palm=None, valid=None) -> HandSegments:
    """A hand with the named capsules placed (a, b, pad) and every other segment far away."""
    a = np.zeros((1, 15, 3))
    b = np.zeros((1, 15, 3))
    pad = np.zeros((1, 15, 3))
    for i in range(15):
        a[0, i] = (5.0 + 0.1 * i, 5.0, 5.0)
        b[0, i] = a[0, i] + (0.03, 0.0, 0.0)
        pad[0, i] = (0.0, 0.0, -1.0)
    for name, (pa, pb, pp) in (capsules or {}).items():
        k = CAPSULE[name]
        a[0, k], b[0, k] = pa, pb
        u = (np.asarray(pb) - pa) / np.linalg.norm(np.asarray(pb) - pa)
        p = np.asarray(pp, dtype=float) - (np.asarray(pp) @ u) * u
        pad[0, k] = p / np.linalg.norm(p)
    if palm is None:
        palm = np.array(
            [(-5.0, -5.0, -5.0), (-5.0, -5.1, -5.0), (-5.1, -5.1, -5.0), (-5.1, -5.0, -5.0)]
        )
    lateral = np.cross(b - a, pad)
    lateral /= np.linalg.norm(lateral, axis=-1, keepdims=True)
    return HandSegments(
        a=a,
        b=b,
        radius=RADII.copy(),
        palm=np.asarray(palm, dtype=float)[None],
        palm_half_thickness=HT,
        valid=np.ones((1, 16), dtype=bool) if valid is None else np.asarray(valid)[None],
        pad=pad,
        lateral=lateral,
    )


def plane_points(normal_axis: int = 2, offset: float = 0.0, half: float = 0.05, step=0.002):
    """A square grid of points in the plane coordinate[normal_axis] = offset, normal +axis."""
    u = np.arange(-half, half + 1e-12, step)
    g1, g2 = np.meshgrid(u, u, indexing="ij")
    pts = np.zeros((g1.size, 3))
    others = [k for k in range(3) if k != normal_axis]
    pts[:, others[0]] = g1.ravel()
    pts[:, others[1]] = g2.ravel()
    pts[:, normal_axis] = offset
    normals = np.zeros_like(pts)
    normals[:, normal_axis] = 1.0
    return OrientedPoints(pts, normals, step)


def capsule_above_plane(name: str, gap: float):
    """Bone along x, at height radius + gap over the plane z = 0, pad toward the plane."""
    h = RADII[CAPSULE[name]] + gap
    return np.array([-0.01, 0.0, h]), np.array([0.01, 0.0, h]), np.array([0.0, 0.0, -1.0])


def test_effective_contact_of_a_capsule_over_a_plane():
    seg = hand({"index_dist": capsule_above_plane("index_dist", 0.004)})
    web = contact_web(seg, plane_points())
    assert web.touching_segments == ("index_dist",)
    c = web.contact("index_dist")
    assert c.distance == pytest.approx(0.004, abs=1e-12)
    assert c.position[2] == 0.0 and abs(c.position[1]) < 1e-12 and abs(c.position[0]) <= 0.01
    np.testing.assert_allclose(c.normal, [0, 0, 1])
    # hand contact point: on the capsule surface straight above the object point
    np.testing.assert_allclose(c.hand_point, [c.position[0], 0.0, 0.004], atol=1e-12)
    assert web.n0 == 1 and web.n1 == 1


def test_tolerance_is_inclusive_and_respected():
    points = plane_points()
    near = hand({"middle_dist": capsule_above_plane("middle_dist", 0.0099)})
    far = hand({"middle_dist": capsule_above_plane("middle_dist", 0.0101)})
    assert touches(contact_web(near, points), "middle_dist")
    assert not touches(contact_web(far, points), "middle_dist")
    assert touches(contact_web(far, points, tolerance=0.011), "middle_dist")
    assert contact_web(far, points).contacts == ()


def test_palm_contact_and_counts():
    palm = np.array(
        [(0.04, 0.03, 0.0), (0.04, -0.03, 0.0), (-0.03, -0.03, 0.0), (-0.03, 0.03, 0.0)]
    )
    palm = palm + (0.0, 0.0, HT + 0.003)
    capsules = {
        name: capsule_above_plane(name, 0.002)
        for name in ("thumb_prox", "thumb_dist", "index_mid", "index_dist")
    }
    # shift the capsules apart in y so that each is its own contact
    capsules = {
        n: (a + (0, 0.01 * k, 0), b + (0, 0.01 * k, 0), p)
        for k, (n, (a, b, p)) in enumerate(capsules.items())
    }
    web = contact_web(hand(capsules, palm), plane_points())
    assert web.touching_segments == ("palm", "thumb_prox", "thumb_dist", "index_mid", "index_dist")
    assert web.n0 == 2  # thumb and index; the palm is not a digit
    assert web.n1 == 4
    assert web.contact("palm").distance == pytest.approx(0.003, abs=1e-12)
    assert digits_touching(web) == ("thumb", "index")
    assert touches(web, "thumb") and touches(web, "palm") and not touches(web, "middle")
    assert web.touching.sum() == 5 and web.touching[0]


def test_invalid_segments_never_touch_and_are_reported():
    valid = np.ones(16, dtype=bool)
    valid[SEGMENT_NAMES.index("index_dist")] = False
    seg = hand({"index_dist": capsule_above_plane("index_dist", 0.001)}, valid=valid)
    web = contact_web(seg, plane_points())
    assert web.contacts == ()
    assert "index_dist" in web.warnings[0]


def test_contact_web_is_frame_independent():
    rng = np.random.default_rng(7)
    T = make_transform(rot_z(0.7) @ rot_x(-1.1), rng.normal(size=3))
    # Tilted bones: one end is nearest, so the nearest object point is unique (no ties).
    a, b, pad = capsule_above_plane("thumb_dist", 0.003)
    h = RADII[CAPSULE["little_mid"]] + 0.006
    capsules = {
        "thumb_dist": (a, b + (0.0, 0.0, 0.004), pad),
        "little_mid": (np.array([0.0, 0.02, h]), np.array([0.0, 0.04, h + 0.003]), (0, 0, -1.0)),
    }
    seg = hand(capsules)
    pts = plane_points()
    web = contact_web(seg, pts)
    moved = OrientedPoints(apply_transform(T, pts.points), pts.normals @ T[:3, :3].T, pts.spacing)
    web_T = contact_web(seg.transformed(T), moved)
    assert web_T.touching_segments == web.touching_segments == ("thumb_dist", "little_mid")
    for c, cT in zip(web.contacts, web_T.contacts, strict=True):
        assert cT.distance == pytest.approx(c.distance, abs=1e-9)
        np.testing.assert_allclose(cT.normal, T[:3, :3] @ c.normal, atol=1e-12)
        np.testing.assert_allclose(cT.position, apply_transform(T, c.position), atol=1e-9)
        np.testing.assert_allclose(cT.hand_point, apply_transform(T, c.hand_point), atol=1e-9)
    assert web.contact("thumb_dist").distance == pytest.approx(0.003, abs=1e-9)
    assert web.contact("little_mid").distance == pytest.approx(0.006, abs=1e-9)


def test_contact_on_side_uses_lateral_versus_pad():
    # index_mid along x with pad -z: lateral = x × (-z) = +y.
    r = RADII[CAPSULE["index_mid"]]
    bone = (np.array([-0.01, 0.0, 0.0]), np.array([0.01, 0.0, 0.0]), np.array([0.0, 0.0, -1.0]))
    seg = hand({"index_mid": bone})
    np.testing.assert_allclose(seg.lateral[0, CAPSULE["index_mid"]], [0, 1, 0])
    side_plane = plane_points(normal_axis=1, offset=r + 0.002)  # a wall beside the bone
    web_side = contact_web(seg, OrientedPoints(side_plane.points, -side_plane.normals, 0.002))
    assert contact_on_side(web_side, "index_mid", seg)
    pad_plane = plane_points(normal_axis=2, offset=-(r + 0.002))  # a floor under the pad
    web_pad = contact_web(seg, pad_plane)
    assert touches(web_pad, "index_mid")
    assert not contact_on_side(web_pad, "index_mid", seg)
    # a segment that does not touch is not "on its side"
    assert not contact_on_side(web_pad, "index_prox", seg)
    with pytest.raises(GrasptraceError, match="palm"):
        contact_on_side(web_pad, "palm", seg)


def test_contact_beyond_the_bone_end_uses_the_across_bone_offset():
    # Object point past the tip, slightly to the side: along-bone part ignored → side.
    r = RADII[CAPSULE["index_mid"]]
    seg = hand({"index_mid": (np.zeros(3), np.array([0.02, 0, 0]), np.array([0, 0, -1.0]))})
    pts = OrientedPoints(np.array([[0.02 + r, 0.001, 0.0]]), np.array([[1.0, 0, 0]]), 0.004)
    web = contact_web(seg, pts)
    assert touches(web, "index_mid")
    assert contact_on_side(web, "index_mid", seg)


def test_errors_name_what_is_wrong():
    seg = hand({"index_dist": capsule_above_plane("index_dist", 0.004)})
    pts = plane_points()
    with pytest.raises(GrasptraceError, match="positive"):
        contact_web(seg, pts, tolerance=0.0)
    two = HandSegments(
        a=np.repeat(seg.a, 2, 0),
        b=np.repeat(seg.b, 2, 0),
        radius=seg.radius,
        palm=np.repeat(seg.palm, 2, 0),
        palm_half_thickness=HT,
        valid=np.repeat(seg.valid, 2, 0),
        pad=np.repeat(seg.pad, 2, 0),
        lateral=np.repeat(seg.lateral, 2, 0),
    )
    with pytest.raises(GrasptraceError, match="n = 2"):
        contact_web(two, pts)
    with pytest.raises(GrasptraceError, match="unknown hand segment"):
        touches(contact_web(seg, pts), "index_tip")
    assert digit_of("palm") is None and digit_of("little_mid") == "little"


def test_to_json_is_strict_and_plain():
    seg = hand({"ring_dist": capsule_above_plane("ring_dist", 0.005)})
    out = contact_web(seg, plane_points()).to_json()
    json.dumps(out, allow_nan=False)
    (c,) = out["contacts"]
    assert set(c) == {"segment", "position", "normal", "distance"}
    assert c["segment"] == "ring_dist"
    assert all(type(v) is float for v in c["position"] + c["normal"] + [c["distance"]])
    assert c["normal"] == [0.0, 0.0, 1.0]
    assert out["n0"] == 1 and out["n1"] == 1


# --------------------------------------------------------------------------- tangent plane


def sphere_between_samples(gap: float, step: float):
    """A fingertip-sized capsule (a sphere: a == b) over the centre of a grid cell of the plane
    z = 0 sampled every `step`: its nearest sample is offset by step/√2 in the plane."""
    r = RADII[CAPSULE["index_dist"]]
    c = np.array([step / 2, step / 2, r + gap])
    return hand({"index_dist": (c, c + (1e-9, 0.0, 0.0), (0.0, 0.0, -1.0))})


def test_point_distance_overestimates_between_samples_and_the_plane_corrects_it():
    step, gap = 0.0075, 0.0095
    points = plane_points(half=0.03, step=step)
    seg = sphere_between_samples(gap, step)
    r = RADII[CAPSULE["index_dist"]]
    raw = contact_web(seg, points, tangent_plane=False)
    # The nearest sample is step/√2 off the foot of the perpendicular: sqrt(h² + step²/2) − r.
    expected_raw = np.hypot(r + gap, step / np.sqrt(2)) - r
    assert expected_raw > 0.01  # the sampling alone would push it past the tolerance
    assert not touches(raw, "index_dist")
    web = contact_web(seg, points)
    assert touches(web, "index_dist")
    assert web.contact("index_dist").distance == pytest.approx(gap, abs=1e-9)
    np.testing.assert_allclose(
        tangent_plane_distances(seg, points, np.array([-1] * 16), np.full(16, np.inf)),
        np.full(16, np.inf),
    )


def test_tangent_plane_is_not_used_past_an_edge():
    # Half plane x <= 0 (a box top ending at an edge): a capsule beyond the edge must keep
    # its point distance, although the top face's plane lies right below it.
    step = 0.005
    full = plane_points(half=0.03, step=step)
    keep = full.points[:, 0] <= 1e-12
    half_plane = OrientedPoints(full.points[keep], full.normals[keep], step)
    r = RADII[CAPSULE["index_dist"]]
    c = np.array([0.012, 0.0, r + 0.004])
    seg = hand({"index_dist": (c, c + (1e-9, 0.0, 0.0), (0.0, 0.0, -1.0))})
    web = contact_web(seg, half_plane, tolerance=0.02)
    assert web.contact("index_dist").distance == pytest.approx(
        np.hypot(0.012, r + 0.004) - r, abs=1e-6
    )


def test_tangent_plane_never_reports_penetration_nor_a_larger_distance():
    step = 0.0075
    points = plane_points(half=0.03, step=step)
    for gap in (0.0005, 0.003, 0.02):
        seg = sphere_between_samples(gap, step)
        d_raw = contact_web(seg, points, tolerance=0.05, tangent_plane=False)
        d_new = contact_web(seg, points, tolerance=0.05)
        a = d_raw.contact("index_dist").distance
        b = d_new.contact("index_dist").distance
        assert max(a - step / 2, 0.0) - 1e-12 <= b <= a + 1e-12
    # Inside the object the point estimate (penetration depth) is kept.
    r = RADII[CAPSULE["index_dist"]]
    c = np.array([0.0, 0.0, r - 0.002])
    seg = hand({"index_dist": (c, c + (1e-9, 0.0, 0.0), (0.0, 0.0, -1.0))})
    assert contact_web(seg, points).contact("index_dist").distance == pytest.approx(-0.002)
