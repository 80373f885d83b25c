"""Tests of grasptrace.taxonomy: every leaf from geometry, the rules, the paper's two results."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from grasptrace.contacts import Contact, ContactWeb, contact_web
from grasptrace.errors import ConfigError, GrasptraceError
from grasptrace.fingers import virtual_fingers
from grasptrace.grasp import GraspConfig, recognize_grasp
from grasptrace.hand import (
    GLOVE18_COLUMNS,
    SEGMENT_NAMES,
    HandModel,
    HandSegments,
    segments_from_glove,
)
from grasptrace.surface import OrientedPoints
from grasptrace.task import grasp_block
from grasptrace.taxonomy import (
    LEAVES,
    TaxonomyConfig,
    circle_fit_in_plane,
    circular_error,
    classify_grasp,
    contact_spread,
    normal_eigenvalue_ratio,
    prismatic_error,
    rule_hook,
    rule_prismatic_over_circular,
)
from grasptrace.transforms import apply_transform, make_transform, rot_x, rot_y, rot_z

MODEL = HandModel()
RADII = MODEL.capsule_radii
HT = MODEL.palm_half_thickness
CAPSULE = {name: i for i, name in enumerate(SEGMENT_NAMES[1:])}
GAP = 0.002  # m between the placed segments' surfaces and the object
FINGERS = ("index", "middle", "ring", "little")


# --------------------------------------------------------------------------- geometry helpers


def unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def hand(capsules=None, palm=None) -> HandSegments:
    """A hand with the named capsules placed ((a, b, pad) each) and every other segment far."""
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
        u = unit(np.asarray(pb) - pa)
        pad[0, k] = unit(np.asarray(pp) - (np.asarray(pp) @ u) * u)
    if palm is None:
        palm = np.array([(-5, -5, -5), (-5, -5.1, -5), (-5.1, -5.1, -5), (-5.1, -5, -5)], float)
    lateral = np.cross(b - a, pad)
    lateral /= np.linalg.norm(lateral, axis=-1, keepdims=True)
    return HandSegments(
        a=a,
        b=b,
        radius=RADII.copy(),
        palm=np.asarray(palm, dtype=float)[None],
        palm_half_thickness=HT,
        valid=np.ones((1, 16), dtype=bool),
        pad=pad,
        lateral=lateral,
    )


def tangent(name: str, point, normal, direction, gap: float = GAP, length: float = 0.02):
    """Capsule `name` lying on the surface point `point` (outward `normal`) along `direction`."""
    n = unit(normal)
    d = unit(np.asarray(direction, float) - (np.asarray(direction, float) @ n) * n)
    centre = np.asarray(point, float) + n * (RADII[CAPSULE[name]] + gap)
    return name, (centre - d * length / 2, centre + d * length / 2, -n)


def palm_on(point, normal, across, gap: float = GAP, half: float = 0.035):
    """Palm square centred over `point`, its plane perpendicular to `normal`."""
    n = unit(normal)
    u = unit(np.asarray(across, float) - (np.asarray(across, float) @ n) * n)
    v = np.cross(n, u)
    c = np.asarray(point, float) + n * (HT + gap)
    return np.array(
        [c + half * (u + v), c + half * (u - v), c - half * (u + v), c - half * (u - v)]
    )


def cylinder_points(radius, y0=-0.12, y1=0.12, centre=(0.0, 0.0), step=0.003) -> OrientedPoints:
    """Lateral surface of a cylinder with axis along y through (x, z) = centre."""
    k = max(int(round(2 * math.pi * radius / step)), 12)
    th = np.arange(k) * 2 * math.pi / k
    ys = np.arange(y0, y1 + 1e-12, step)
    T, Y = np.meshgrid(th, ys, indexing="ij")
    n = np.stack([np.cos(T), np.zeros_like(T), np.sin(T)], axis=-1).reshape(-1, 3)
    p = n * radius + np.stack([np.zeros(T.size), Y.ravel(), np.zeros(T.size)], axis=1)
    p[:, 0] += centre[0]
    p[:, 2] += centre[1]
    return OrientedPoints(p, n, step)


def on_cylinder(radius, angle_deg, y, centre=(0.0, 0.0)):
    """Point and outward normal on the cylinder above at angle (from +x toward +z)."""
    t = math.radians(angle_deg)
    n = np.array([math.cos(t), 0.0, math.sin(t)])
    return n * radius + (centre[0], y, centre[1]), n


def sphere_points(radius, count=3000) -> OrientedPoints:
    i = np.arange(count) + 0.5
    phi = np.arccos(1 - 2 * i / count)
    th = math.pi * (1 + 5**0.5) * i
    n = np.stack([np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)], axis=1)
    return OrientedPoints(n * radius, n, radius * math.sqrt(4 * math.pi / count))


def box_points(half, step=0.002) -> OrientedPoints:
    """Surface of an axis-aligned box with half sizes `half`, centred at the origin."""
    pts, nrm = [], []
    for axis in range(3):
        o = [k for k in range(3) if k != axis]
        u = np.arange(-half[o[0]], half[o[0]] + 1e-12, step)
        v = np.arange(-half[o[1]], half[o[1]] + 1e-12, step)
        U, V = np.meshgrid(u, v, indexing="ij")
        for s in (-1.0, 1.0):
            p = np.zeros((U.size, 3))
            p[:, o[0]], p[:, o[1]], p[:, axis] = U.ravel(), V.ravel(), s * half[axis]
            n = np.zeros_like(p)
            n[:, axis] = s
            pts.append(p)
            nrm.append(n)
    return OrientedPoints(np.concatenate(pts), np.concatenate(nrm), step)


def disc_points(radius, half_thickness, step=0.002) -> OrientedPoints:
    """A disc (short cylinder) with axis z: rim and both faces."""
    k = int(round(2 * math.pi * radius / step))
    th = np.arange(k) * 2 * math.pi / k
    zs = np.arange(-half_thickness, half_thickness + 1e-12, step)
    T, Z = np.meshgrid(th, zs, indexing="ij")
    rim_n = np.stack([np.cos(T), np.sin(T), np.zeros_like(T)], axis=-1).reshape(-1, 3)
    rim_p = rim_n * radius + np.stack([np.zeros(T.size), np.zeros(T.size), Z.ravel()], axis=1)
    g = np.arange(-radius, radius + 1e-12, step)
    X, Y = np.meshgrid(g, g, indexing="ij")
    inside = X**2 + Y**2 < (radius - step / 2) ** 2
    face = np.stack([X[inside], Y[inside], np.zeros(inside.sum())], axis=1)
    pts = [rim_p, face + (0, 0, half_thickness), face - (0, 0, half_thickness)]
    nrm = [
        rim_n,
        np.tile((0.0, 0.0, 1.0), (len(face), 1)),
        np.tile((0.0, 0.0, -1.0), (len(face), 1)),
    ]
    return OrientedPoints(np.concatenate(pts), np.concatenate(nrm), step)


def make_web(normals: dict[str, tuple[float, float, float]]) -> ContactWeb:
    """A contact web with the given outward normals only (for the normal-scatter rule)."""
    contacts = tuple(
        Contact(name, np.zeros(3), unit(n), 0.0, np.zeros(3)) for name, n in normals.items()
    )
    touching = np.isin(np.array(SEGMENT_NAMES), list(normals))
    return ContactWeb(contacts, touching, len(contacts), len(contacts))


def moved(T, seg: HandSegments, obj: OrientedPoints):
    """Hand and object both moved by the rigid transform T (the labels must not change)."""
    return seg.transformed(T), OrientedPoints(
        apply_transform(T, obj.points), obj.normals @ T[:3, :3].T, obj.spacing
    )


T_ODD = make_transform(rot_z(2.1) @ rot_y(0.4) @ rot_x(-0.9), np.array([0.3, -1.2, 0.8]))


def classify(seg, obj, config=None, tolerance=0.01):
    # The pipeline's own chain, without the search (the hands here are placed exactly), and
    # analysis.md §4's labels as they are (an unmoved object's `unknown` stays `unknown`).
    grasp = GraspConfig(contact_tolerance=tolerance, reorient=False, unmoved_unknown_is_none=False)
    g = recognize_grasp(seg, np.zeros(3), obj, config=grasp, taxonomy=config or TaxonomyConfig())
    return g.label, g.web, g.fingers


# --------------------------------------------------------------------------- scenes


def cylinder_wrap(thumb: bool, radius=0.03):
    """Palm under a cylinder (axis y), four fingers wrapped over it, thumb around its far side."""
    p, n = on_cylinder(radius, -90, 0.0)
    palm = palm_on(p, n, across=(1, 0, 0))
    caps = {}
    for f, y in zip(FINGERS, (0.03, 0.01, -0.01, -0.03), strict=True):
        for seg, ang in (("prox", -20), ("mid", 35), ("dist", 90)):
            q, m = on_cylinder(radius, ang, y)
            k, v = tangent(f"{f}_{seg}", q, m, direction=(-m[2], 0, m[0]), length=0.015)
            caps[k] = v
    if thumb:
        for seg, ang in (("prox", 200), ("dist", 150)):
            q, m = on_cylinder(radius, ang, 0.05)
            k, v = tangent(f"thumb_{seg}", q, m, direction=(-m[2], 0, m[0]), length=0.015)
            caps[k] = v
    return hand(caps, palm), cylinder_points(radius)


def sphere_in_palm(radius=0.035):
    obj = sphere_points(radius)
    palm = palm_on((0, 0, -radius), (0, 0, -1), across=(1, 0, 0), half=0.02)
    dirs = {
        "index_dist": (0.5, 0.5, 0.7),
        "middle_dist": (0.7, 0.0, 0.7),
        "ring_dist": (0.5, -0.5, 0.7),
        "little_dist": (0.2, -0.7, 0.6),
        "thumb_dist": (-0.7, 0.3, 0.6),
        "middle_mid": (0.9, 0.0, 0.0),
    }
    caps = {}
    for name, d in dirs.items():
        n = unit(d)
        k, v = tangent(name, n * radius, n, direction=np.cross(n, (0, 1, 0.3)), length=0.012)
        caps[k] = v
    return hand(caps, palm), obj


BOX = (0.02, 0.05, 0.03)


def box_pinch(n_digits: int):
    """Thumb tip on the −x face of a box, fingertips side by side on the +x face."""
    w = BOX[0]
    caps = dict([tangent("thumb_dist", (-w, 0, 0), (-1, 0, 0), direction=(0, 0, 1))])
    ys = np.linspace(0.025, -0.025, 4)[: n_digits - 1] if n_digits > 2 else [0.0]
    for f, y in zip(FINGERS[: n_digits - 1], ys, strict=True):
        k, v = tangent(f"{f}_dist", (w, y, 0), (1, 0, 0), direction=(0, 0, 1))
        caps[k] = v
    return hand(caps), box_points(BOX)


def disc_grip(n_digits: int, radius=0.03):
    """Fingertips on the rim of a disc (axis z), evenly spread, thumb at angle 0."""
    caps = {}
    digits = ("thumb",) + FINGERS
    for k, d in enumerate(digits[:n_digits]):
        t = 2 * math.pi * k / n_digits
        n = np.array([math.cos(t), math.sin(t), 0.0])
        name, v = tangent(f"{d}_dist", n * radius, n, direction=(0, 0, 1), length=0.012)
        caps[name] = v
    return hand(caps), disc_points(radius, 0.004)


def stick_pinch(radius=0.008):
    """Stick along y: thumb tip under it, fingertips on top, index and middle mid on its side."""
    caps = {}
    q, m = on_cylinder(radius, -90, 0.0)
    caps.update([tangent("thumb_dist", q, m, direction=(1, 0, 0))])
    for f, y in zip(FINGERS, (0.03, 0.01, -0.01, -0.03), strict=True):
        q, m = on_cylinder(radius, 90, y)
        caps.update([tangent(f"{f}_dist", q, m, direction=(1, 0, 0))])
    for f, y in (("index", 0.03), ("middle", 0.01)):
        q, m = on_cylinder(radius, 10, y)
        caps.update([tangent(f"{f}_mid", q, m, direction=(0, 0, 1), gap=0.006)])
    return hand(caps), cylinder_points(radius, step=0.002)


PLATE = (0.03, 0.002, 0.02)


def key_pinch(on_side: bool):
    """A thin plate (normal y) between the thumb tip and the index middle segment.

    index_mid runs along x with its pad toward −z, so its lateral axis is +y. With `on_side`
    the plate touches it beside the bone (lateral pinch); otherwise the plate is turned to lie
    under the pad (normal z) and the thumb presses from below.
    """
    r = RADII[CAPSULE["index_mid"]]
    if on_side:
        obj = box_points(PLATE, step=0.0015)
        w = PLATE[1]
        mid = (
            np.array([-0.01, -(w + r + GAP), 0]),
            np.array([0.01, -(w + r + GAP), 0]),
            (0, 0, -1),
        )
        caps = {"index_mid": mid}
        caps.update([tangent("thumb_dist", (0, w, 0), (0, 1, 0), direction=(1, 0, 0))])
    else:
        half = (PLATE[0], PLATE[2], PLATE[1])  # plate lying flat: thin in z
        obj = box_points(half, step=0.0015)
        w = half[2]
        mid = (np.array([-0.01, 0, w + r + GAP]), np.array([0.01, 0, w + r + GAP]), (0, 0, -1))
        caps = {"index_mid": mid}
        caps.update([tangent("thumb_dist", (0, 0, -w), (0, 0, -1), direction=(1, 0, 0))])
    return hand(caps), obj


def hook_bar(radius=0.015):
    """Index, middle and ring hooked over a bar (axis y): mid and distal segments, no thumb."""
    caps = {}
    for f, y in zip(FINGERS[:3], (0.02, 0.0, -0.02), strict=True):
        for seg, ang in (("mid", 90), ("dist", 10)):
            q, m = on_cylinder(radius, ang, y)
            caps.update([tangent(f"{f}_{seg}", q, m, direction=(-m[2], 0, m[0]), length=0.015)])
    return hand(caps), cylinder_points(radius)


# --------------------------------------------------------------------------- leaves


def test_leaf_ids_are_exactly_the_spec_table():
    expected = {
        "volar.cylindrical.type1",
        "volar.cylindrical.type2",
        "volar.spherical",
        "nonvolar.fingertip.prismatic.2",
        "nonvolar.fingertip.prismatic.3",
        "nonvolar.fingertip.prismatic.4",
        "nonvolar.fingertip.prismatic.5",
        "nonvolar.fingertip.circular.tripod",
        "nonvolar.fingertip.circular.disc",
        "nonvolar.composite.prismatic_pinch",
        "nonvolar.composite.lateral_pinch",
        "nonvolar.composite.hook",
        "none",
        "unknown",
    }
    assert set(LEAVES) == expected
    classes = {"volar": "power", "nonvolar": "precision"}
    for leaf, (_, cls) in LEAVES.items():
        expected_class = classes.get(leaf.split(".")[0])
        assert cls == expected_class


@pytest.mark.parametrize(
    "thumb, leaf", [(False, "volar.cylindrical.type1"), (True, "volar.cylindrical.type2")]
)
def test_cylinder_wrapped_by_palm_and_fingers(thumb, leaf):
    seg, obj = cylinder_wrap(thumb)
    label, web, _ = classify(seg, obj)
    assert web.n0 == (5 if thumb else 4) and web.n1 == (14 if thumb else 12)
    assert label.id == leaf and label.grasp_class == "power"
    assert "palm touches: yes" in label.path[2]
    assert any("Σnnᵀ" in s and "cylindrical" in s for s in label.path)
    # the normals all lie perpendicular to the axis: ratio ~ 0
    assert normal_eigenvalue_ratio(web) < 1e-6
    # moving hand and object together changes nothing
    label_T, _, _ = classify(*moved(T_ODD, seg, obj))
    assert label_T.id == leaf


def test_sphere_in_the_palm_is_spherical():
    seg, obj = sphere_in_palm()
    label, web, _ = classify(seg, obj)
    assert web.touching[0]
    assert normal_eigenvalue_ratio(web) > 0.1
    assert label.id == "volar.spherical" and label.grasp_class == "power"
    assert classify(*moved(T_ODD, seg, obj))[0].id == "volar.spherical"


@pytest.mark.parametrize("n", [2, 3, 4, 5])
def test_fingertips_on_two_parallel_faces_are_prismatic(n):
    seg, obj = box_pinch(n)
    label, web, vf = classify(seg, obj)
    assert web.n0 == n and web.n1 == n
    assert label.id == f"nonvolar.fingertip.prismatic.{n}"
    assert label.grasp_class == "precision"
    # thumb | fingers: two fully cohesive virtual fingers
    assert [g.members for g in vf.groups] == [("thumb",), FINGERS[: n - 1]]
    if n == 2:
        assert any("n = 2 digits: prismatic" in s for s in label.path)
    else:
        assert any(s.startswith("prismatic error 0.000 <=") for s in label.path)
    assert classify(*moved(T_ODD, seg, obj))[0].id == label.id


@pytest.mark.parametrize("n, leaf", [(3, "tripod"), (4, "disc"), (5, "disc")])
def test_fingertips_around_a_disc_are_circular(n, leaf):
    seg, obj = disc_grip(n)
    label, web, _ = classify(seg, obj)
    assert web.n0 == n
    assert label.id == f"nonvolar.fingertip.circular.{leaf}"
    assert any("circular error" in s and ": circular" in s for s in label.path)
    assert classify(*moved(T_ODD, seg, obj))[0].id == label.id


def test_stick_with_middle_segments_is_prismatic_pinch():
    seg, obj = stick_pinch()
    label, web, _ = classify(seg, obj)
    assert web.touching[SEGMENT_NAMES.index("index_mid")]
    assert label.id == "nonvolar.composite.prismatic_pinch"
    assert any("lateral pinch: no" in s for s in label.path)
    # with a tolerance below the middle segments' 6 mm gap it is a five-finger prismatic grasp
    assert classify(seg, obj, tolerance=0.004)[0].id == "nonvolar.fingertip.prismatic.5"


def test_thumb_against_the_side_of_index_middle_is_lateral_pinch():
    seg, obj = key_pinch(on_side=True)
    label, web, _ = classify(seg, obj)
    assert web.touching_segments == ("thumb_dist", "index_mid")
    assert label.id == "nonvolar.composite.lateral_pinch"
    assert any("index_mid on its side" in s for s in label.path)
    assert classify(*moved(T_ODD, seg, obj))[0].id == label.id


def test_thumb_against_the_pad_of_index_middle_is_not_lateral():
    seg, obj = key_pinch(on_side=False)
    label, web, _ = classify(seg, obj)
    assert web.touching_segments == ("thumb_dist", "index_mid")
    assert label.id == "nonvolar.composite.prismatic_pinch"
    assert any("index_mid on pad or back" in s for s in label.path)


def test_fingers_hooked_around_a_bar_is_hook():
    seg, obj = hook_bar()
    label, web, _ = classify(seg, obj)
    assert web.n0 == 3 and not web.touching[0] and not web.touching[1:4].any()
    assert label.id == "nonvolar.composite.hook"
    assert label.grasp_class == "precision"
    assert any("non-distal segments: 3" in s for s in label.path)


def test_nothing_touching_is_none():
    seg, obj = hook_bar()
    far = make_transform(np.eye(3), np.array([0.0, 0.0, 0.5]))
    label, web, vf = classify(
        seg, OrientedPoints(apply_transform(far, obj.points), obj.normals, obj.spacing)
    )
    assert web.contacts == () and vf.grasp_cohesive_index is None
    assert label.id == "none" and label.grasp_class is None
    assert label.path == ("segments touching (tolerance 10.0 mm): none",)


def test_one_fingertip_only_is_unknown():
    seg, obj = box_pinch(2)
    caps = {
        "index_dist": (seg.a[0, CAPSULE["index_dist"]], seg.b[0, CAPSULE["index_dist"]], (-1, 0, 0))
    }
    label, web, _ = classify(hand(caps), obj)
    assert web.touching_segments == ("index_dist",)
    assert label.id == "unknown" and label.grasp_class is None
    assert label.path[-1].startswith("fingers touching with non-distal segments: 0")


def test_thumb_tip_alone_and_palm_alone_are_unknown():
    seg, obj = box_pinch(2)
    caps = {
        "thumb_dist": (seg.a[0, CAPSULE["thumb_dist"]], seg.b[0, CAPSULE["thumb_dist"]], (1, 0, 0))
    }
    label, _, _ = classify(hand(caps), obj)
    assert label.id == "unknown" and label.path[-1] == "digits touching: 1 < 2"
    palm = palm_on((0, 0, -BOX[2]), (0, 0, -1), across=(1, 0, 0), half=0.015)
    label, web, _ = classify(hand(palm=palm), obj)
    assert web.touching_segments == ("palm",)
    assert label.id == "unknown" and "too few digits" in label.warnings[0]
    # the literal reading (no digit needed) makes a lone palm contact cylindrical
    literal = TaxonomyConfig(volar_min_digits=0)
    assert classify(hand(palm=palm), obj, literal)[0].id == "volar.cylindrical.type1"


# --------------------------------------------------------------------------- the paper's results


# Glove postures (degrees, the other sensors 0) found by a grid search of the kinematic model
# (hand-model.md) so that the segments lie 0.5–6 mm from the objects below.
CYLINDER_POSTURE = {
    "index_mcp": 68, "index_pip": 46, "middle_mcp": 68, "middle_pip": 52,
    "ring_mcp": 56, "ring_pip": 54, "little_mcp": 44, "little_pip": 40,
    "thumb_rotate": 0, "thumb_abduction": 60, "thumb_mcp": 5, "thumb_ip": 20,
}  # fmt: skip
STICK_POSTURE = {
    "index_mcp": 57, "index_pip": 30, "middle_mcp": 54, "middle_pip": 39,
    "ring_mcp": 45, "ring_pip": 39, "little_mcp": 57, "little_pip": 3,
    "thumb_rotate": 40, "thumb_abduction": 40, "thumb_mcp": 10, "thumb_ip": 75,
}  # fmt: skip


def glove(posture: dict[str, float]) -> np.ndarray:
    g = np.zeros((1, 18))
    for k, v in posture.items():
        g[0, GLOVE18_COLUMNS.index(k)] = math.radians(v)
    return g


def fk_scene(posture, radius, axis_xz):
    """Real forward kinematics in W = T_W_H·H, and a cylinder along H's y at axis_xz (in H)."""
    T_W_H = make_transform(rot_z(0.6) @ rot_x(2.5), np.array([0.4, 0.1, 0.9]))
    _, seg = segments_from_glove(glove(posture), T_W_H[None], MODEL)
    obj_H = cylinder_points(radius, y0=-0.1, y1=0.15, centre=axis_xz, step=0.003)
    obj = OrientedPoints(
        apply_transform(T_W_H, obj_H.points), obj_H.normals @ T_W_H[:3, :3].T, 0.003
    )
    return seg.frame(0), obj


def test_paper_cylinder_with_abducted_touching_thumb_is_coal_hammer_type2():
    # Cylinder of radius 3 cm under the palm (axis along H's y), thumb abducted by 60°.
    seg, obj = fk_scene(CYLINDER_POSTURE, 0.03, (0.06, -(HT + 0.033)))
    label, web, vf = classify(seg, obj)
    assert web.touching[0]  # palm
    assert {"thumb_dist", "index_dist", "middle_dist", "ring_dist", "little_dist"} <= set(
        web.touching_segments
    )
    assert web.n0 == 5
    assert label.id == "volar.cylindrical.type2"
    assert label.name == "'coal-hammer' cylindrical power grasp"
    assert label.grasp_class == "power"
    assert vf.groups[0].members == ("palm",)


def test_paper_stick_with_middle_segments_within_1cm_is_prismatic_pinch():
    # Stick of radius 8 mm along H's y, five fingertips on it, middle segments 2–8 mm away.
    seg, obj = fk_scene(STICK_POSTURE, 0.008, (0.095, -0.075))
    label, web, vf = classify(seg, obj)
    tips = {"thumb_dist", "index_dist", "middle_dist", "ring_dist", "little_dist"}
    mids = {f"{f}_mid" for f in FINGERS}
    assert tips <= set(web.touching_segments)
    assert mids <= set(web.touching_segments)
    assert not web.touching[0]
    assert label.id == "nonvolar.composite.prismatic_pinch"
    assert label.grasp_class == "precision"
    # The thumb opposes the fingers: the thumb alone is one virtual finger.
    assert ("thumb",) in [g.members for g in vf.groups]


# --------------------------------------------------------------------------- rules


def test_normal_eigenvalue_ratio_values():
    planar = {
        f"{f}_dist": (math.cos(t), math.sin(t), 0)
        for f, t in zip(FINGERS, (0, 1, 2, 3), strict=True)
    }
    assert normal_eigenvalue_ratio(make_web(planar)) == pytest.approx(0.0, abs=1e-15)
    axes = {"thumb_dist": (1, 0, 0), "index_dist": (0, 1, 0), "middle_dist": (0, 0, 1)}
    assert normal_eigenvalue_ratio(make_web(axes)) == pytest.approx(1 / 3)
    with pytest.raises(GrasptraceError):
        normal_eigenvalue_ratio(make_web({}))


def test_prismatic_error_values():
    x = np.array([1.0, 0, 0])
    assert prismatic_error(-x, np.array([x, x, x])) == pytest.approx(0.0)
    assert prismatic_error(x, np.array([x])) == pytest.approx(1.0)
    spread = np.array([[math.cos(a), math.sin(a), 0] for a in (math.pi / 3, -math.pi / 3)])
    # fingers' cohesive index cos 60° = 0.5, thumb opposite their mean: 0.5 + 0
    assert prismatic_error(-x, spread) == pytest.approx(0.5)
    # cancelling fingers: no mean direction, opposition term 1/2
    assert prismatic_error(-x, np.array([x, -x])) == pytest.approx(1.5)


def test_circle_fit_recovers_a_tilted_circle():
    rng = np.random.default_rng(3)
    R = rot_x(0.7) @ rot_z(0.3)
    centre = np.array([0.1, -0.2, 0.05])
    t = rng.uniform(0, 2 * math.pi, 6)
    p = centre + (0.04 * np.stack([np.cos(t), np.sin(t), np.zeros(6)], axis=1)) @ R.T
    fit = circle_fit_in_plane(p)
    np.testing.assert_allclose(fit.center, centre, atol=1e-12)
    assert fit.radius == pytest.approx(0.04, rel=1e-10)
    assert fit.rms == pytest.approx(0.0, abs=1e-12)
    assert abs(fit.plane_normal @ R[:, 2]) == pytest.approx(1.0)
    # radial normals: no error; normals along the plane's normal: error 1 each
    radial = (p - centre) / 0.04
    assert circular_error(p, radial)[0] == pytest.approx(0.0, abs=1e-9)
    assert circular_error(p, np.tile(R[:, 2], (6, 1)))[0] == pytest.approx(1.0)
    # points off the plane: the 3D distance to the circle counts their height
    # (six points 60° apart, alternately 2 mm above and below: the best plane stays put)
    t6 = np.arange(6) * math.pi / 3
    ring = centre + (0.04 * np.stack([np.cos(t6), np.sin(t6), np.zeros(6)], axis=1)) @ R.T
    lifted = ring + np.outer([1, -1, 1, -1, 1, -1], R[:, 2]) * 0.002
    assert circle_fit_in_plane(lifted).rms == pytest.approx(0.002, rel=1e-9)
    # collinear contacts: no circle
    line = np.outer(np.arange(4.0), [0.01, 0.02, 0.0])
    assert circle_fit_in_plane(line) is None
    assert circular_error(line, np.tile((0, 0, 1.0), (4, 1)))[0] == math.inf


def test_circular_error_on_box_faces_is_larger_than_prismatic():
    # thumb (−w, 0), fingers (w, ±s): circle centre c = s²/4w, |cos| at the fingers (w−c)/r.
    w, s = 0.02, 0.02
    p = np.array([[-w, 0, 0], [w, -s, 0], [w, s, 0]])
    nrm = np.array([[-1.0, 0, 0], [1, 0, 0], [1, 0, 0]])
    c = s * s / (4 * w)
    r = w + c
    expected = (0 + 2 * (1 - (w - c) / r)) / 3
    err, fit = circular_error(p, nrm)
    assert fit.radius == pytest.approx(r)
    assert err == pytest.approx(expected)


def test_prismatic_over_circular_needs_thumb_and_a_finger():
    seg, obj = hook_bar()
    web = contact_web(seg, obj)
    with pytest.raises(GrasptraceError, match="needs the thumb"):
        rule_prismatic_over_circular(web, virtual_fingers(web))


def test_rule_hook_threshold_is_a_parameter():
    seg, obj = hook_bar()
    web = contact_web(seg, obj)
    assert rule_hook(web, TaxonomyConfig())[0]
    assert not rule_hook(web, TaxonomyConfig(hook_min_fingers=4))[0]


def test_cylindrical_ratio_is_a_parameter():
    seg, obj = sphere_in_palm()
    strict = TaxonomyConfig(cylindrical_eigenvalue_ratio=0.3)
    assert classify(seg, obj, strict)[0].id == "volar.cylindrical.type2"


def test_config_validation():
    with pytest.raises(ConfigError, match="cylindrical_eigenvalue_ratio"):
        TaxonomyConfig(cylindrical_eigenvalue_ratio=0.5)
    with pytest.raises(ConfigError, match="hook_min_fingers"):
        TaxonomyConfig(hook_min_fingers=7)


def test_mismatched_virtual_fingers_are_rejected():
    seg, obj = box_pinch(3)
    web = contact_web(seg, obj)
    other = virtual_fingers(contact_web(*box_pinch(2)))
    with pytest.raises(GrasptraceError, match="not computed from this contact web"):
        classify_grasp(web, other, seg)


def test_grasp_block_has_the_task_json_fields():
    seg, obj = cylinder_wrap(thumb=True)
    label, web, vf = classify(seg, obj)
    g = recognize_grasp(seg, np.zeros(3), obj, config=GraspConfig(reorient=False))
    assert g.label == label and g.web.n0 == web.n0 and g.web.n1 == web.n1
    block = grasp_block(g)
    assert "reorientation" not in block
    text = json.dumps(block, allow_nan=False)
    back = json.loads(text)
    assert back["id"] == "volar.cylindrical.type2" and back["class"] == "power"
    assert back["name"] == LEAVES["volar.cylindrical.type2"][0]
    assert back["decision_path"] == list(label.path)
    assert len(back["contacts"]) == 15
    assert set(back["contacts"][0]) == {"segment", "position", "normal", "distance"}
    assert back["virtual_fingers"][0] == {"members": ["palm"], "cohesive_index": 1.0}
    assert isinstance(back["grasp_cohesive_index"], float)
    assert label.to_json()["decision_path"] == list(label.path)


# --------------------------------------------------------------------------- ties, confidence


def cap_top_grip(angles_deg, radius=0.02, gaps=None):
    """Three fingertips resting on the top face of a disc (axis z), at the given angles around
    its axis: every contact normal is +z, so the prismatic and the circular errors tie."""
    caps = {}
    top = 0.004
    for k, (d, ang) in enumerate(zip(("thumb", "index", "middle"), angles_deg, strict=True)):
        t = math.radians(ang)
        p = (radius * math.cos(t), radius * math.sin(t), top)
        gap = GAP if gaps is None else gaps[k]
        name, v = tangent(f"{d}_dist", p, (0, 0, 1), direction=(-math.sin(t), math.cos(t), 0),
                          gap=gap, length=0.01)  # fmt: skip
        caps[name] = v
    return hand(caps), disc_points(0.03, top)


def test_tied_shape_errors_are_decided_by_the_contacts_spread():
    # three normals on a cap's top face: prismatic and circular errors both exactly 1
    seg, obj = cap_top_grip((0, 120, 240))
    web = contact_web(seg, obj, 0.01)
    vf = virtual_fingers(web)
    prismatic, text, p_err, c_err = rule_prismatic_over_circular(web, vf)
    assert p_err == pytest.approx(1.0, abs=1e-9) and c_err == pytest.approx(1.0, abs=1e-6)
    assert prismatic  # without a tie margin, the tie goes to prismatic (<=)
    label = classify_grasp(web, vf, seg, TaxonomyConfig())
    assert label.id == "nonvolar.fingertip.circular.tripod"
    # the contacts are the object's grid points nearest the tips: about 120° apart
    assert any("within the tie margin 0.05" in s and ": circular" in s for s in label.path)
    # thumb on one side, two fingers side by side on the other: prismatic by the spread
    seg2, obj2 = cap_top_grip((0, 170, 190))
    label2, _, _ = classify(seg2, obj2)
    assert label2.id == "nonvolar.fingertip.prismatic.3"
    assert any("within the tie margin 0.05" in s and ": prismatic" in s for s in label2.path)
    # margin 0 keeps the first criterion alone
    label0 = classify_grasp(web, vf, seg, TaxonomyConfig(shape_tie_margin=0.0))
    assert label0.id == "nonvolar.fingertip.prismatic.3"


def test_contact_spread_values():
    fit = circle_fit_in_plane(np.array([[1.0, 0, 0], [0, 1.0, 0], [-1.0, 0, 0], [0, -1.0, 0]]))
    circular, gap, split, margin = contact_spread(
        np.array([[1.0, 0, 0], [0, 1.0, 0], [-1.0, 0, 0], [0, -1.0, 0]]), fit
    )
    assert circular and gap == pytest.approx(90.0) and split == pytest.approx(135.0)
    assert margin == pytest.approx(1.0)
    pts = np.array(
        [[math.cos(math.radians(a)), math.sin(math.radians(a)), 0] for a in (0, 160, 200)]
    )
    circular, gap, split, margin = contact_spread(pts, circle_fit_in_plane(pts))
    assert not circular and gap == pytest.approx(160.0) and split == pytest.approx(150.0)
    assert margin == pytest.approx(10.0 / 30.0)


def test_confidence_is_the_margin_to_the_nearest_threshold():
    seg, obj = cap_top_grip((0, 120, 240))
    label, web, vf = classify(seg, obj)
    # the touching tips are 2 mm off with a 1 cm tolerance: (10 - 2) / 10; the spread decided
    # the shape, with its own margin (gap against 150°, relative to 150° - 120°)
    pos = np.array([c.position for c in web.contacts])
    _, gap, _, spread_margin = contact_spread(pos, circle_fit_in_plane(pos))
    assert 120.0 < gap < 150.0
    assert label.confidence == pytest.approx(min(0.8, spread_margin), abs=1e-6)
    if spread_margin < 0.8:
        assert label.confidence_rule.startswith("fingertip shape by spread")
    else:
        assert "tolerance" in label.confidence_rule
    # one fingertip 9 mm off: 1 mm from losing its contact
    seg9, obj9 = cap_top_grip((0, 120, 240), gaps=(GAP, 0.009, GAP))
    label9, _, _ = classify(seg9, obj9)
    assert label9.id == label.id
    assert label9.confidence == pytest.approx(0.1, abs=1e-6)
    assert label9.confidence_rule.startswith("index_dist at 9.0 mm")
    block = grasp_block(recognize_grasp(seg, np.zeros(3), obj, config=GraspConfig(reorient=False)))
    assert block["confidence"] == pytest.approx(label.confidence)
    assert (
        json.loads(json.dumps(block, allow_nan=False))["confidence_rule"] == label.confidence_rule
    )


def test_confidence_of_a_volar_grasp_counts_the_eigenvalue_ratio():
    seg, obj = sphere_in_palm()
    ratio = normal_eigenvalue_ratio(contact_web(seg, obj, 0.01))
    cfg = TaxonomyConfig(cylindrical_eigenvalue_ratio=ratio / 1.05)
    label, _, _ = classify(seg, obj, cfg)
    assert label.id == "volar.spherical"
    assert label.confidence == pytest.approx(0.05, rel=1e-6)
    assert label.confidence_rule.startswith("volar shape")


def test_shape_tie_margin_validation():
    with pytest.raises(ConfigError):
        TaxonomyConfig(shape_tie_margin=-0.1)
    with pytest.raises(ConfigError):
        TaxonomyConfig(shape_tie_margin=float("nan"))
