"""Tests of the simulator: geometry, grasp synthesis, motion, complete bundles."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from grasptrace.hand import HandModel, glove_to_keypoints_H
from grasptrace.io import load_recording
from grasptrace.simulate import SCENARIOS, SimulationError, simulate
from grasptrace.simulate import grasps as G
from grasptrace.simulate import scenes as S
from grasptrace.simulate.choreography import min_jerk
from grasptrace.track import hand_track
from grasptrace.transforms import make_transform, rot_z, transform_from_pos_quat_wxyz

SMALL = {"image_width": 160, "image_height": 120}


def _mesh_distance(mesh: trimesh.Trimesh, q: np.ndarray) -> np.ndarray:
    tri = mesh.triangles
    P = np.repeat(q, len(tri), axis=0)
    T = np.tile(tri, (len(q), 1, 1))
    c = trimesh.triangles.closest_point(T, P)
    return np.linalg.norm(c - P, axis=1).reshape(len(q), len(tri)).min(axis=1)


@pytest.mark.parametrize(
    "shape",
    [
        S.castle_shape("c", 0.035, 0.02, 0.05, 0.015),
        S.toolbox_shape("t", (0.18, 0.09, 0.07), 0.02, 0.06, 0.02),
        S.holder_shape("h", 0.034, 0.004, 0.02),
        S.cylinder_shape("cy", 0.03, 0.12),
        S.sphere_shape("s", 0.045),
    ],
    ids=lambda s: s.name,
)
def test_shapes_watertight_and_exact_outside(shape):
    mesh = shape.mesh
    assert mesh.is_watertight and mesh.volume > 0
    assert mesh.bounds[0, 2] == pytest.approx(0.0, abs=1e-9)  # rests on the table
    rng = np.random.default_rng(0)
    q = rng.uniform(mesh.bounds[0] - 0.02, mesh.bounds[1] + 0.02, (150, 3))
    d = shape.sdf(q)
    out = d > 0
    # Exact outside (up to the cylinder/sphere tessellation, < 0.1 mm).
    np.testing.assert_allclose(_mesh_distance(mesh, q[out]), d[out], atol=1e-4)
    # Mesh vertices lie on the zero level set.
    assert np.abs(shape.sdf(mesh.vertices)).max() < 1e-4


def test_castle_has_a_through_hole():
    c = S.castle_shape("c", 0.035, 0.02, 0.05)
    axis = np.column_stack([np.zeros(20), np.zeros(20), np.linspace(0.0, 0.05, 20)])
    assert np.all(c.sdf(axis) == pytest.approx(0.0175, abs=1e-9))


def test_min_jerk_profile():
    tau = np.linspace(0, 1, 101)
    s = min_jerk(tau)
    assert s[0] == 0 and s[-1] == 1 and s[50] == pytest.approx(0.5)
    v = np.gradient(s, tau)
    assert v[0] == pytest.approx(0, abs=0.01) and v[50] == pytest.approx(1.875, rel=1e-3)


def _leaf_scene(leaf: str, rng):
    T = make_transform(rot_z(np.pi / 2), [0.0, 0.15, 0.0])
    if leaf == "volar.cylindrical.type2":
        s = S.cylinder_shape("cylinder", 0.032, 0.14)
    elif leaf == "volar.spherical":
        s = S.sphere_shape("ball", 0.048)
    elif leaf == "nonvolar.fingertip.prismatic.3":
        s = S.box_shape("block", (0.04, 0.05, 0.05))
    elif leaf == "nonvolar.fingertip.circular.tripod":
        s = S.cylinder_shape("disc", 0.024, 0.035)
    elif leaf == "nonvolar.composite.lateral_pinch":
        s = S.box_shape("key", (0.03, 0.0025, 0.06))
        h = S.holder_shape("holder", 0.032, 0.0035, 0.02)
        return S.Scene((S.PlacedObject(s, T), S.PlacedObject(h, T))), "key"
    elif leaf == "none":
        s = S.cylinder_shape("cylinder", 0.03, 0.14)
    return S.Scene((S.PlacedObject(s, T),)), s.name


@pytest.mark.parametrize(
    "leaf",
    [
        "volar.cylindrical.type2",
        "volar.spherical",
        "nonvolar.fingertip.prismatic.3",
        "nonvolar.fingertip.circular.tripod",
        "nonvolar.composite.lateral_pinch",
        "none",
    ],
)
def test_synthesized_grasp_has_its_contacts(leaf):
    rng = np.random.default_rng(3)
    scene, name = _leaf_scene(leaf, rng)
    model = HandModel()
    grasp = G.synthesize_grasp(leaf, scene, name, model, rng)
    geom = G.grasp_geometry(model, grasp.glove, grasp.T_W_H, scene.get(name), scene)
    assert G.leaf_problems(leaf, geom) == []
    assert geom.penetration <= 0.001
    # Independent penetration check: capsule bone points against the exact mesh.
    kp = glove_to_keypoints_H(grasp.glove, model)
    kp_W = kp @ grasp.T_W_H[:3, :3].T + grasp.T_W_H[:3, 3]
    mesh_W = scene.get(name).mesh_W()
    from grasptrace.hand import CAPSULE_KEYPOINTS

    t = np.linspace(0, 1, 9)
    a, b = kp_W[CAPSULE_KEYPOINTS[:, 0]], kp_W[CAPSULE_KEYPOINTS[:, 1]]
    pts = (a[:, None] + t[None, :, None] * (b - a)[:, None]).reshape(-1, 3)
    d = _mesh_distance(mesh_W, pts).reshape(15, 9).min(axis=1) - model.capsule_radii
    assert d.min() > -0.001
    if leaf != "none":
        assert geom.touching.any()
        assert d.min() < G.CONTACT_TOLERANCE


@pytest.mark.parametrize("leaf", ["nonvolar.fingertip.prismatic.3", "volar.cylindrical.type2"])
def test_label_margin_keeps_segments_off_the_threshold(leaf):
    rng = np.random.default_rng(4)
    scene, name = _leaf_scene(leaf, rng)
    margin = 0.003
    grasp = G.synthesize_grasp(leaf, scene, name, HandModel(), rng, label_margin=margin)
    d = grasp.geometry.distance
    for tol in (G.CONTACT_TOLERANCE - margin, G.CONTACT_TOLERANCE + margin):
        moved = dataclasses.replace(grasp.geometry, touching=d <= tol)
        assert G.leaf_problems(leaf, moved) == []


def test_leaf_problems_detect_violations():
    """The rule check can fail: a type2 geometry is not a type1, a touch is not 'none'."""
    rng = np.random.default_rng(3)
    scene, name = _leaf_scene("volar.cylindrical.type2", rng)
    model = HandModel()
    grasp = G.synthesize_grasp("volar.cylindrical.type2", scene, name, model, rng)
    assert any(
        "thumb touches" in p for p in G.leaf_problems("volar.cylindrical.type1", grasp.geometry)
    )
    assert G.leaf_problems("none", grasp.geometry)
    assert G.leaf_problems("volar.spherical", grasp.geometry)


# The scenarios of a fixed choreography ("natural" draws people's variations: tested apart).
OLDER = [name for name in SCENARIOS if name != "natural"]


@pytest.fixture(scope="module")
def bundles(tmp_path_factory):
    root = tmp_path_factory.mktemp("sim")
    out = {}
    for name in OLDER:
        out[name] = simulate(name, root / name, seed=5, speed=2.0, image_width=80, image_height=60)
    return out


EXPECTED_LEAF = {
    "paper-cylinder": "volar.cylindrical.type2",
    "paper-stick": "nonvolar.composite.prismatic_pinch",
    "paper-screw": "nonvolar.fingertip.circular.disc",
}


@pytest.mark.parametrize("name", sorted(OLDER))
def test_scenario_writes_a_complete_bundle(bundles, name):
    path = bundles[name]
    for rel in (
        "recording.toml",
        "glove.csv",
        "tracker.csv",
        "range/before.png",
        "range/after.png",
        "truth.json",
        "truth/hand.csv",
    ):
        assert (path / rel).is_file(), rel
    truth = json.loads((path / "truth.json").read_text())
    assert truth["subtasks"]
    for obj in truth["subtasks"]:
        assert (path / "objects" / f"{obj['object']}.ply").is_file()
    leaf = EXPECTED_LEAF.get(name, name.removeprefix("grasp-"))
    subs = truth["subtasks"]
    if name != "ntask":
        assert [s["grasp"] for s in subs] == [leaf]
    else:
        assert 2 <= len(subs) <= 4
        assert len({s["object"] for s in subs}) >= 2
    prev_release = 0.0
    for s in subs:
        assert prev_release < s["grasp_time"] < s["release_time"]
        prev_release = s["release_time"]
        before = np.array(s["T_world_object_before"])
        after = np.array(s["T_world_object_after"])
        traj = np.loadtxt(path / s["motion"]["trajectory_file"], delimiter=",", skiprows=1)
        np.testing.assert_allclose(traj[0, 1:4], before[:3, 3], atol=1e-6)
        np.testing.assert_allclose(traj[-1, 1:4], after[:3, 3], atol=1e-6)
        moved = np.linalg.norm(after[:3, 3] - before[:3, 3])
        if s["grasp"] == "none":
            assert moved < 1e-9
        elif name == "paper-screw":
            assert moved < 1e-9  # turns in place
        else:
            assert moved > 0.05
        if s["grasp"] not in ("none", "unknown"):
            # Placed objects rest on the table (z of the base unchanged) and stay upright.
            assert after[2, 3] == pytest.approx(before[2, 3], abs=2e-4) or name == "paper-stick"
    glove = np.loadtxt(path / "glove.csv", delimiter=",", skiprows=1)
    tracker = np.loadtxt(path / "tracker.csv", delimiter=",", skiprows=1)
    assert glove.shape[1] == 19 and tracker.shape[1] == 7
    noise = truth["noise"]
    assert 60 <= noise["glove_rate_hz"] <= 120 and 30 <= noise["tracker_rate_hz"] <= 120
    assert 1 <= noise["glove_deg"] <= 3


def test_paper_cylinder_distance_and_stick_upright(bundles):
    s = json.loads((bundles["paper-cylinder"] / "truth.json").read_text())["subtasks"][0]
    d = np.linalg.norm(np.subtract(s["T_world_object_after"], s["T_world_object_before"])[:2, 3])
    assert 0.17 <= d <= 0.23
    st = json.loads((bundles["paper-stick"] / "truth.json").read_text())["subtasks"][0]
    after = np.array(st["T_world_object_after"])
    assert abs(after[2, 0]) == pytest.approx(1.0, abs=1e-3)  # stick axis vertical
    assert sum(n.endswith("_mid") for n in st["touching_segments"]) >= 3
    assert sum(n.endswith("_dist") for n in st["touching_segments"]) == 5


def test_screw_turns_repeatedly(bundles):
    path = bundles["paper-screw"]
    truth = json.loads((path / "truth.json").read_text())
    s = truth["subtasks"][0]
    rep = s["repetitive"]
    assert rep["cycles"] >= 4 and 0.3 <= rep["frequency_hz"] <= 1.5
    assert s["motion"]["dominant"] == "distal"
    traj = np.loadtxt(path / s["motion"]["trajectory_file"], delimiter=",", skiprows=1)
    # Rotation about the vertical axis accumulates: the quaternion's angle changes.
    q = traj[:, 4:8]
    ang = 2 * np.arctan2(q[:, 3], q[:, 0])
    turned = np.abs(np.unwrap(ang)[-1] - np.unwrap(ang)[0])
    assert np.degrees(turned) == pytest.approx(rep["turned_deg"], rel=0.02)
    # The fingertip polygon area oscillates at the stroke frequency.
    g = np.loadtxt(path / "truth/glove.csv", delimiter=",", skiprows=1)
    sel = (g[:, 0] >= rep["start_time"]) & (g[:, 0] <= rep["end_time"])
    model = HandModel(**truth["subject"])
    tips = glove_to_keypoints_H(np.radians(g[sel, 1:]), model)[:, [4, 8, 12, 16, 20]]
    r = tips - tips.mean(axis=1, keepdims=True)
    area = 0.5 * np.linalg.norm(np.cross(r, np.roll(r, -1, axis=1)), axis=2).sum(axis=1)
    spec = np.abs(np.fft.rfft(area - area.mean()))
    freqs = np.fft.rfftfreq(len(area), d=1.0 / truth["fine_rate_hz"])
    assert freqs[np.argmax(spec)] == pytest.approx(rep["frequency_hz"], rel=0.2)


def test_determinism_and_overrides(tmp_path):
    a = simulate("grasp-volar.spherical", tmp_path / "a", seed=2, **SMALL)
    b = simulate("grasp-volar.spherical", tmp_path / "b", seed=2, **SMALL)
    c = simulate("grasp-volar.spherical", tmp_path / "c", seed=3, glove_noise_deg=2.0, **SMALL)
    for rel in ("glove.csv", "tracker.csv", "truth.json", "range/before.png"):
        assert (a / rel).read_bytes() == (b / rel).read_bytes()
    assert (a / "glove.csv").read_bytes() != (c / "glove.csv").read_bytes()
    assert json.loads((c / "truth.json").read_text())["noise"]["glove_deg"] == 2.0
    with pytest.raises(SimulationError, match="unknown simulation override"):
        simulate("paper-cylinder", tmp_path / "d", seed=0, glove_noise=2.0)
    with pytest.raises(SimulationError, match="unknown scenario"):
        simulate("paper-nothing", tmp_path / "e")


@pytest.mark.parametrize("scenario", ["grasp-volar.spherical", "paper-cylinder", "ntask"])
def test_label_margin_override_reaches_grasp_synthesis(tmp_path, monkeypatch, scenario):
    from grasptrace.simulate import scenarios

    seen = []
    real = scenarios.synthesize_grasp

    def spy(*args, **kwargs):
        seen.append(kwargs.get("label_margin", 0.0))
        return real(*args, **kwargs)

    monkeypatch.setattr(scenarios, "synthesize_grasp", spy)
    # (seed 3: with the margin, the N-task's disc grasp of seed 2 cannot be built)
    simulate(scenario, tmp_path / "m", seed=3, label_margin_m=0.002, **SMALL)
    assert seen and all(m == 0.002 for m in seen)


# Truth of two recordings simulated by grasptrace at 969839d (before the "natural" scenario and
# its SimulationConfig fields were added), 80 x 60 images: adding them must change no older
# recording (the bundles were byte-identical when this test was written).
OLD_TRUTH = {
    ("paper-cylinder", 3): [(2.441666666666667, 5.1125)],
    ("ntask", 2): [
        (2.6333333333333333, 5.345833333333333),
        (8.383333333333333, 11.383333333333333),
        (14.020833333333332, 16.579166666666666),
        (19.62083333333333, 22.679166666666664),
    ],
}


@pytest.mark.parametrize("key", sorted(OLD_TRUTH))
def test_older_scenarios_unchanged_by_the_variation_options(tmp_path, key):
    name, seed = key
    path = simulate(name, tmp_path / name, seed=seed, image_width=80, image_height=60)
    truth = json.loads((path / "truth.json").read_text())
    got = [(s["grasp_time"], s["release_time"]) for s in truth["subtasks"]]
    assert got == OLD_TRUTH[key]


def test_natural_scenario_draws_peoples_variations(tmp_path):
    # Tuning seed 2500007 (issue 15): a pick, a regrasp in place and a turn on the table, seen
    # by a 25-30 Hz keypoint tracker with dropouts.
    path = simulate("natural", tmp_path / "n", seed=2500007, image_width=80, image_height=60)
    again = simulate("natural", tmp_path / "m", seed=2500007, image_width=80, image_height=60)
    assert (path / "truth.json").read_bytes() == (again / "truth.json").read_bytes()
    truth = json.loads((path / "truth.json").read_text())
    assert truth["input"] == "keypoints" and not (path / "glove.csv").exists()
    noise = truth["noise"]
    assert 25 <= noise["keypoint_rate_hz"] <= 30 and 0.02 <= noise["keypoint_drop_fraction"]
    assert "regrasp" in truth["description"] and "turn" in truth["description"]
    kp = np.genfromtxt(path / "keypoints.csv", delimiter=",", skip_header=1)  # empty: lost
    lost = np.isnan(kp[:, 1:]).all(axis=1)
    assert 0.02 <= lost.mean() <= 0.12  # whole frames lost, in bursts
    subs = truth["subtasks"]
    # the regrasp takes the object where the previous subtask left it
    same = [a for a, b in zip(subs[:-1], subs[1:], strict=True) if a["object"] == b["object"]]
    assert same
    for a, b in zip(subs[:-1], subs[1:], strict=True):
        if a["object"] == b["object"]:
            np.testing.assert_allclose(
                np.array(b["T_world_object_before"]), np.array(a["T_world_object_after"]),
                atol=1e-6,
            )  # fmt: skip
    # the turn: the object stays where it was and turns about the vertical
    turned = [
        s for s in subs
        if np.linalg.norm(np.array(s["T_world_object_after"])[:2, 3]
                          - np.array(s["T_world_object_before"])[:2, 3]) < 0.02
    ]  # fmt: skip
    assert turned
    R0 = np.array(turned[0]["T_world_object_before"])[:3, :3]
    R1 = np.array(turned[0]["T_world_object_after"])[:3, :3]
    assert np.degrees(np.arccos(np.clip((np.trace(R0.T @ R1) - 1) / 2, -1, 1))) > 25


def _true_hand(path):
    """Fine-clock true hand positions (t (n,), p (n, 3)) and glove angles (n, 18), degrees."""
    hand = np.genfromtxt(path / "truth" / "hand.csv", delimiter=",", skip_header=1)
    glove = np.genfromtxt(path / "truth" / "glove.csv", delimiter=",", skip_header=1)
    return hand[:, 0], hand[:, 1:4], glove[:, 1:19]


def test_natural_slide_off_lets_go_with_the_grip_unchanged(tmp_path):
    # Tuning seed 2500014 (issue 15): one subtask ends by the hand sliding up off a cylinder.
    path = simulate("natural", tmp_path / "n", seed=2500014, image_width=80, image_height=60)
    truth = json.loads((path / "truth.json").read_text())
    assert "slide-off" in truth["description"]
    t, p, glove = _true_hand(path)
    slid = []
    for s in truth["subtasks"]:
        k0 = int(np.searchsorted(t, s["release_time"]))
        k1 = int(np.searchsorted(t, s["release_time"] + 0.5))
        rise = p[k0:k1, 2].max() - p[k0, 2]
        turn = np.abs(glove[k0:k1] - glove[k0]).max()  # tremor and a 0-5 % loosening only
        if rise > 0.1:
            slid.append((s, turn))
    assert len(slid) == 1
    s, turn = slid[0]
    assert s["grasp"].startswith("volar.cylindrical") and turn < 5.0
    # the cylinder stays where it was set down: upright, at its after pose
    T_after = np.array(s["T_world_object_after"])
    assert abs(T_after[2, 3]) < 1e-3 and np.allclose(T_after[:3, 2], [0, 0, 1], atol=1e-3)


def test_natural_handovers_on_the_move_do_not_stop_the_hand(tmp_path):
    # Tuning seeds 2500006 (the first object taken from the other hand in passing) and
    # 2500026 (the last one given to it in passing): the true hand never stops there.
    for seed, first in ((2500006, True), (2500026, False)):
        path = simulate("natural", tmp_path / f"n{seed}", seed=seed, image_width=80,
                        image_height=60)  # fmt: skip
        truth = json.loads((path / "truth.json").read_text())
        assert ("handover in on the move" if first else "handover out on the move") in truth[
            "description"
        ]
        t, p, _ = _true_hand(path)
        v = np.linalg.norm(np.gradient(p, t, axis=0), axis=1)
        s = truth["subtasks"][0 if first else -1]
        at = s["grasp_time"] if first else s["release_time"]
        near = (t > at - 0.1) & (t < at + 0.1)
        assert v[near].min() > 0.04  # m/s: passing, not stopped


@pytest.mark.parametrize("model", ["penetrating", "penetrating-hand"])
def test_penetrating_error_held_in_the_tracker_s_or_the_hand_s_frame(tmp_path, model):
    # Over the hold the measured hand's orientation error is constant in the tracker's (world)
    # frame for "penetrating" and in the hand's frame for "penetrating-hand"; the hand turns
    # 24° about the vertical and the error's axis is not vertical, so the other frame's error
    # turns with it.
    p = simulate(
        "grasp-nonvolar.fingertip.prismatic.2", tmp_path / model, seed=2, bias_model=model,
        bias_deg=(8.0, 8.0), tracker_orientation_noise_deg=(0.0, 0.0), **SMALL,
    )  # fmt: skip
    track = hand_track(load_recording(p))
    ref = np.loadtxt(p / "truth" / "hand.csv", delimiter=",", skiprows=1, ndmin=2)
    st = json.loads((p / "truth.json").read_text())["subtasks"][0]
    ks = np.flatnonzero((track.t > st["grasp_time"] + 0.1) & (track.t < st["release_time"] - 0.1))
    rows = np.clip(np.searchsorted(ref[:, 0], track.t[ks]), 0, len(ref) - 1)
    R_true = np.stack([transform_from_pos_quat_wxyz(ref[j, 1:4], ref[j, 4:8]) for j in rows])[
        :, :3, :3
    ]
    R_meas = track.T_W_Hs[ks][:, :3, :3]
    Rt = np.transpose(R_true, (0, 2, 1))
    err_W = Rotation.from_matrix(R_meas @ Rt)
    err_H = Rotation.from_matrix(Rt @ R_meas)

    def spread(E):
        return np.degrees((E * E.mean().inv()).magnitude()).max()

    assert np.degrees(err_W.magnitude()).mean() == pytest.approx(8.0, abs=0.5)
    held, turning = (err_W, err_H) if model == "penetrating" else (err_H, err_W)
    assert spread(held) < 0.4  # the glove-to-tracker interpolation and 0 noise
    assert spread(turning) > 1.0


@pytest.mark.parametrize("leaf", ["nonvolar.fingertip.prismatic.3", "volar.cylindrical.type2"])
def test_the_simulated_people_lift_only_what_their_contacts_can_bear(leaf):
    """A synthesized grasp of a lifted object can hold it (friction HOLD_FRICTION); turning the
    same contacts' normals all one way (a push from one side) is refused."""
    from grasptrace.friction import bears_weight

    rng = np.random.default_rng(5)
    scene, name = _leaf_scene(leaf, rng)
    grasp = G.synthesize_grasp(leaf, scene, name, HandModel(), rng)
    g = grasp.geometry
    assert bears_weight(g.normal[g.touching], (0, 0, 1), friction=G.HOLD_FRICTION)
    one_side = dataclasses.replace(g, normal=np.tile([1.0, 0.0, 0.0], (16, 1)))
    assert any("cannot bear the object's weight" in p for p in G.leaf_problems(leaf, one_side))
    # the push (leaf unknown) slides its box on the table: not asked
    assert not any("weight" in p for p in G.leaf_problems("unknown", one_side))
