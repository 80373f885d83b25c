"""Scenarios: scenes, grasps and motion assembled into complete recording bundles.

Each scenario is randomized by its seed (object sizes, positions, timing, hand size, sensor
rates and noise) and deterministic for a given seed. The bundle holds what the sensors saw
(glove, tracker, range images before and after, object meshes) and ``truth.json``
(recording.md), with the true object trajectory during each manipulation and the true hand
trajectory under ``truth/``.
"""

from __future__ import annotations

import dataclasses
import io
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from grasptrace.hand import GLOVE18_COLUMNS, HandModel, glove_to_keypoints_H, segments_from_glove
from grasptrace.simulate import grasps as G
from grasptrace.simulate import scenes as S
from grasptrace.simulate.choreography import Choreographer, Motion, min_jerk
from grasptrace.simulate.grasps import Grasp, synthesize_grasp
from grasptrace.simulate.render import default_camera, render_depth
from grasptrace.simulate.scenes import PlacedObject, Scene, SimulationError
from grasptrace.simulate.sensors import (
    hold_bias,
    metal_bias,
    penetrating_rotvec,
    sample_glove,
    sample_tracker,
)
from grasptrace.surface import oriented_points_from_mesh
from grasptrace.transforms import (
    apply_transform,
    invert_transform,
    make_transform,
    pos_quat_wxyz_from_transform,
    rot_x,
    rot_y,
    rot_z,
)
from grasptrace.writer import DepthImage, KeypointStream, ObjectModel, write_recording

__all__ = ["SimulationConfig", "SCENARIOS", "simulate", "simulate_suite"]

Range = float | tuple[float, float]


@dataclass(frozen=True)
class SimulationConfig:
    """Randomization ranges of a simulated recording; a scalar fixes a value.

    Every field may be overridden by name through ``simulate(..., **overrides)``. Ranges are
    (low, high) drawn uniformly per seed.
    """

    fine_rate_hz: float = 240.0
    glove_rate_hz: Range = (60.0, 120.0)
    glove_noise_deg: Range = (1.0, 3.0)
    tracker_rate_hz: Range = (30.0, 120.0)
    tracker_position_noise_m: Range = (0.0005, 0.002)
    tracker_orientation_noise_deg: Range = (0.1, 0.5)
    bias_deg: Range = (3.0, 8.0)
    bias_radius_m: Range = (0.10, 0.20)
    # Tracker orientation error model: "metal" (random axes, fading with the distance from the
    # objects, slowly drifting: metal_bias) or "penetrating" (the paper's premise for Pass 2:
    # at every grasp an error drawn in bias_deg whose axis makes the measured hand penetrate
    # the grasped object, present from grasp to release, fading with the sensor's distance
    # from its grasp and release positions over bias_ramp_m: the error of a magnetic tracker
    # near metal is a function of the sensor's position, so a hand that has reached the object
    # and is still closing its fingers has the grasp's error already; bias_ramp_m = 0 fades
    # over bias_ramp_s in time instead, the first form of this model), or "penetrating-hand"
    # (the same error, but held in the hand's frame over the hold, turning with it: the case
    # where the grasped object's own metal, carried with the sensor, causes it; the after-pose
    # evidence of grasptrace.correction assumes the tracker's frame, and this tests that).
    bias_model: str = "metal"
    bias_ramp_s: float = 0.5
    bias_ramp_m: float = 0.08
    drop_fraction: Range = (0.0, 0.02)
    start_offset_s: Range = (0.0, 0.3)
    hand_length: Range = (0.17, 0.21)
    hand_breadth: Range = (0.078, 0.092)
    image_width: int = 640
    image_height: int = 480
    depth_noise_m: Range = (0.0005, 0.0015)
    depth_dropout: Range = (0.0, 0.01)
    camera_distance_m: Range = (0.9, 1.1)
    camera_elevation_deg: Range = (55.0, 70.0)
    screw_hz: Range = (0.5, 1.0)  # twist strokes per second of the screw task
    # Screw task variations (issue 19); the defaults reproduce the earlier screw tasks.
    # Number of twist strokes, drawn inclusive. 1-2 strokes is a turn, not repetitive motion
    # (the paper's three peaks): its truth has no repetitive interval.
    screw_cycles: tuple[int, int] = (6, 9)
    # Still hold between closing on the cap and the first stroke, s (people often start
    # turning at once, sometimes settle the grip first).
    screw_lead_s: Range = 0.0
    # Chance, after each stroke but the last, of a regrip pause with the fingers open above
    # the cap (a person re-places the fingers), and its duration, s.
    screw_pause_probability: float = 0.0
    screw_pause_s: Range = (0.3, 1.0)
    # Relative s.d. of the stroke period from stroke to stroke (a person's pace is not a
    # metronome's: cycle-to-cycle variability of rhythmic hand movements is several percent).
    screw_period_jitter: float = 0.0
    speed: float = 1.0  # > 1 makes every movement faster (shorter recordings)
    tremor: float = 1.0  # scale of the physiological tremor and sway
    # Grasps must keep their leaf when the contact tolerance moves by this much either way (m):
    # 0 accepts grasps on a threshold, whose label no measured hand can be expected to keep.
    label_margin_m: float = 0.0
    # -- human variation (issue 15). The defaults leave the older scenarios as they were; the
    # "natural" scenario draws them (``NATURAL``). Probabilities are per subtask.
    tempo: Range = 1.0  # per-recording speed factor on top of ``speed`` (people differ)
    # Share of the reach at which the aperture peaks: 50-80 % in reach-to-grasp studies
    # (Jeannerod 1984; Smeets & Brenner 1999), later for small objects and slow reaches.
    open_fraction: Range = 0.65
    release_opening: Range = 1.0  # share of the preshape opening used to let go (1: fully)
    p_no_stop: float = 0.0  # grasp / release without a pause (the hand keeps flowing)
    p_straight_reach: float = 0.0  # a release runs straight into the next reach's preshape
    p_regrasp: float = 0.0  # the same object re-grasped in place (hand lifts 3-6 cm, returns)
    p_turn: float = 0.0  # the object turned on the table about its vertical axis, not lifted
    p_handover_in: float = 0.0  # the first object is taken from the (unseen) other hand
    p_handover_out: float = 0.0  # the last object is given to the (unseen) other hand
    p_rest_on_object: float = 0.0  # the hand rests on the object before its grasp / after release
    # A power grasp on an upright cylinder let go by sliding the hand up off it along the
    # cylinder's axis with the grip unchanged (the fingers do not open: the fingertip area does
    # not change); people do this with a glass or a bottle when nothing is above it.
    p_slide_off: float = 0.0
    slide_loosen: Range = (0.0, 0.05)  # share of the preshape opening the grip loosens by
    # A handover (in or out) made on the move: the hand does not stop while its fingers close
    # on (open from) the object the other hand holds out; it passes at this speed, m/s.
    p_handover_moving: float = 0.0
    handover_pass_speed: Range = (0.08, 0.2)
    p_keypoints: float = 0.0  # 21 world keypoints from a camera tracker instead of glove+tracker
    keypoint_rate_hz: Range = (25.0, 30.0)  # video hand trackers
    keypoint_noise_m: Range = (0.002, 0.005)  # per-keypoint jitter of a video hand tracker
    keypoint_drop_fraction: Range = (0.02, 0.08)  # frames lost (occlusion, detection failures)


def _draw(value: Range, rng: np.random.Generator) -> float:
    if isinstance(value, tuple | list):
        lo, hi = value
        return float(rng.uniform(lo, hi))
    return float(value)


@dataclass
class _Subtask:
    object: str
    leaf: str
    grasp_time: float
    release_time: float
    T_before: np.ndarray
    grasp: Grasp | None
    motion: str = "proximal"
    repetitive: dict | None = None
    extra: dict = dataclasses.field(default_factory=dict)


@dataclass
class _Build:
    """What a scenario function produces before sensors and rendering."""

    description: str
    scene0: Scene
    motion: Motion
    subtasks: list
    model: HandModel


# --------------------------------------------------------------------------------------------
# building blocks


def _rest_pose(rng: np.random.Generator) -> np.ndarray:
    R = G._frame(np.array([0.15, 1.0, 0.0]), [0, 0, 1]) @ G.rot_y(np.radians(rng.uniform(5, 15)))
    p = np.array([rng.uniform(0.0, 0.12), rng.uniform(-0.28, -0.22), rng.uniform(0.10, 0.16)])
    return make_transform(R, p)


def _relaxed(rng: np.random.Generator) -> np.ndarray:
    d = {k: v + rng.uniform(-3, 3) for k, v in G.RELAXED_DEG.items()}
    return G.glove_deg(**d)


def _retreat(ch: Choreographer, grasp: Grasp, rng, speed: float, relaxed: np.ndarray) -> None:
    """Release: the fingers open first, then the hand withdraws against the approach."""
    ch.glove_to(grasp.open_glove, rng.uniform(0.15, 0.25) / speed, still=True)
    T = ch.T_W_H.copy()
    T[:3, 3] += -rng.uniform(0.05, 0.08) * grasp.approach_W + np.array(
        [0, 0, rng.uniform(0.04, 0.07)]
    )
    ch.move(T, rng.uniform(0.6, 0.9) / speed, glove_target=0.5 * (grasp.open_glove + relaxed))


def _place_pose(obj: PlacedObject, xy: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    dyaw = rng.uniform(-0.5, 0.5)
    R = rot_z(dyaw) @ obj.T_W_O[:3, :3]
    return make_transform(R, [xy[0], xy[1], obj.T_W_O[2, 3]])


def _pick_place(
    ch: Choreographer,
    scene: Scene,
    name: str,
    leaf: str,
    model: HandModel,
    rng: np.random.Generator,
    speed: float,
    relaxed: np.ndarray,
    *,
    T_after: np.ndarray | None = None,
    distance=(0.17, 0.24),
    accept: Callable | None = None,
    label_margin: float = 0.0,
) -> tuple[_Subtask, Scene]:
    """One subtask: reach, grasp, lift, transport, place, release, withdraw."""
    obj = scene.get(name)
    grasp = synthesize_grasp(
        leaf, scene, name, model, rng, accept=accept, label_margin=label_margin
    )
    t_grasp = ch.reach(
        grasp.T_W_H,
        grasp.open_glove,
        grasp.glove,
        grasp.approach_W,
        rng.uniform(1.1, 1.6) / speed,
        close_lag=rng.uniform(0.15, 0.3) / speed,
    )
    ch.hold(rng.uniform(0.2, 0.45) / speed, still=True)
    if T_after is None:
        others = [o for o in scene.objects if o.shape.name != name]
        xy = S.free_spot(obj.shape, obj.T_W_O[:2, 3], distance, others, rng)
        T_after = _place_pose(obj, xy, rng)
    T_H_O = invert_transform(grasp.T_W_H) @ obj.T_W_O
    T_place = T_after @ invert_transform(T_H_O)
    tallest = max([o.shape.height for o in scene.objects if o.shape.name != name], default=0.0)
    lift = max(rng.uniform(0.06, 0.1), tallest + 0.03 - 0.0)
    ch.move(T_place, rng.uniform(1.6, 2.4) / speed, carry=name, lift_m=lift)
    ch.hold(rng.uniform(0.2, 0.4) / speed, still=True)
    t_release = ch.time
    _retreat(ch, grasp, rng, speed, relaxed)
    sub = _Subtask(name, leaf, t_grasp, t_release, obj.T_W_O.copy(), grasp)
    return sub, scene.replaced(name, T_after)


def _begin(scene: Scene, rng, cfg: SimulationConfig):
    model = HandModel(
        hand_length=_draw(cfg.hand_length, rng), hand_breadth=_draw(cfg.hand_breadth, rng)
    )
    relaxed = _relaxed(rng)
    ch = Choreographer(
        _rest_pose(rng), relaxed, {o.shape.name: o.T_W_O for o in scene.objects}, cfg.fine_rate_hz
    )
    ch.hold(rng.uniform(0.6, 1.0) / cfg.speed)
    return model, relaxed, ch


def _end(ch: Choreographer, rng, cfg: SimulationConfig, relaxed) -> None:
    ch.move(_rest_pose(rng), rng.uniform(1.0, 1.4) / cfg.speed, glove_target=relaxed)
    ch.hold(rng.uniform(0.5, 0.9) / cfg.speed)


def _upright(rng, x, y, yaw=None) -> np.ndarray:
    yaw = rng.uniform(-np.pi, np.pi) if yaw is None else yaw
    return make_transform(rot_z(yaw), [x, y, 0.0])


def _facing(rng, x, y, spread=0.4) -> np.ndarray:
    """Object yaw with its x axis roughly along world +y (away from the subject)."""
    return _upright(rng, x, y, np.pi / 2 + rng.uniform(-spread, spread))


# --------------------------------------------------------------------------------------------
# objects per leaf


def _object_for_leaf(leaf: str, rng: np.random.Generator, name: str | None = None):
    if leaf.startswith("volar.cylindrical") or leaf == "none":
        r = rng.uniform(0.035, 0.045) if leaf.endswith("type1") else rng.uniform(0.025, 0.04)
        return S.cylinder_shape(name or "cylinder", r, rng.uniform(0.12, 0.16))
    if leaf == "volar.spherical":
        return S.sphere_shape(name or "ball", rng.uniform(0.04, 0.055))
    if leaf.startswith("nonvolar.fingertip.prismatic."):
        n = int(leaf[-1])
        sy = {2: (0.03, 0.04), 3: (0.045, 0.055), 4: (0.065, 0.075), 5: (0.095, 0.11)}[n]
        size = (rng.uniform(0.03, 0.05), rng.uniform(*sy), rng.uniform(0.045, 0.06))
        return S.box_shape(name or "block", size)
    if leaf.endswith("tripod"):
        return S.cylinder_shape(name or "disc", rng.uniform(0.02, 0.028), rng.uniform(0.03, 0.04))
    if leaf.endswith("disc"):
        return S.cylinder_shape(
            name or "disc", rng.uniform(0.032, 0.045), rng.uniform(0.028, 0.035)
        )
    if leaf.endswith("prismatic_pinch"):
        return S.stick_shape(name or "stick", rng.uniform(0.22, 0.26), rng.uniform(0.022, 0.03))
    if leaf.endswith("hook"):
        body = (rng.uniform(0.17, 0.2), rng.uniform(0.08, 0.1), rng.uniform(0.06, 0.08))
        return S.toolbox_shape(name or "toolbox", body, 0.02, rng.uniform(0.055, 0.07), 0.02)
    if leaf.endswith("lateral_pinch"):
        size = (rng.uniform(0.025, 0.035), rng.uniform(0.002, 0.003), rng.uniform(0.05, 0.065))
        return S.box_shape(name or "key", size, kind="key")
    if leaf == "unknown":
        size = (rng.uniform(0.06, 0.09), rng.uniform(0.06, 0.09), rng.uniform(0.05, 0.08))
        return S.box_shape(name or "box", size)
    raise SimulationError(f"no object for leaf {leaf!r}")


# --------------------------------------------------------------------------------------------
# scenarios


def _leaf_scenario(leaf: str) -> Callable:
    def build(rng: np.random.Generator, cfg: SimulationConfig) -> _Build:
        shape = _object_for_leaf(leaf, rng)
        x, y = rng.uniform(-0.12, 0.05), rng.uniform(0.08, 0.16)
        objs = [PlacedObject(shape, _facing(rng, x, y))]
        if leaf.endswith("lateral_pinch"):
            kx, ky, _ = shape.dims["size"]
            hold_h = rng.uniform(0.015, 0.022)
            holders = []
            for k, (hx, hy) in enumerate(
                [(x, y), (x + rng.uniform(0.17, 0.22), y + rng.uniform(-0.03, 0.03))]
            ):
                hs = S.holder_shape(f"holder{k + 1}", kx + 0.002, ky + 0.001, hold_h)
                holders.append(
                    PlacedObject(hs, make_transform(objs[0].T_W_O[:3, :3], [hx, hy, 0.0]))
                )
            objs += holders
        scene = Scene(tuple(objs))
        model, relaxed, ch = _begin(scene, rng, cfg)
        name = shape.name
        if leaf == "none":
            grasp = synthesize_grasp(leaf, scene, name, model, rng, label_margin=cfg.label_margin_m)
            t_g = ch.reach(
                grasp.T_W_H,
                grasp.open_glove,
                grasp.glove,
                grasp.approach_W,
                rng.uniform(1.1, 1.6) / cfg.speed,
                close_lag=0.25 / cfg.speed,
            )
            ch.hold(rng.uniform(0.3, 0.6) / cfg.speed)
            t_r = ch.time
            _retreat(ch, grasp, rng, cfg.speed, relaxed)
            subs = [_Subtask(name, leaf, t_g, t_r, objs[0].T_W_O.copy(), grasp)]
        elif leaf == "unknown":
            grasp = synthesize_grasp(leaf, scene, name, model, rng, label_margin=cfg.label_margin_m)
            t_g = ch.reach(
                grasp.T_W_H,
                grasp.open_glove,
                grasp.glove,
                grasp.approach_W,
                rng.uniform(1.1, 1.6) / cfg.speed,
                close_lag=0.15 / cfg.speed,
            )
            ch.hold(rng.uniform(0.15, 0.3) / cfg.speed, still=True)
            T = ch.T_W_H.copy()
            push = grasp.extra["push_dir"] * rng.uniform(0.08, 0.15)
            T[:3, 3] += push
            ch.move(T, rng.uniform(1.2, 1.8) / cfg.speed, carry=name, carry_mode="translate")
            ch.hold(rng.uniform(0.2, 0.35) / cfg.speed, still=True)
            t_r = ch.time
            _retreat(ch, grasp, rng, cfg.speed, relaxed)
            subs = [_Subtask(name, leaf, t_g, t_r, objs[0].T_W_O.copy(), grasp)]
        elif leaf.endswith("lateral_pinch"):
            h2 = objs[2].T_W_O
            T_after = make_transform(h2[:3, :3], [h2[0, 3], h2[1, 3], 0.0])
            sub, scene = _pick_place(
                ch, scene, name, leaf, model, rng, cfg.speed, relaxed, T_after=T_after,
                label_margin=cfg.label_margin_m,
            )  # fmt: skip
            subs = [sub]
        else:
            sub, scene = _pick_place(
                ch, scene, name, leaf, model, rng, cfg.speed, relaxed,
                label_margin=cfg.label_margin_m,
            )  # fmt: skip
            subs = [sub]
        _end(ch, rng, cfg, relaxed)
        motion = ch.finish(rng, tremor_m=0.00015 * cfg.tremor, sway_m=0.0008 * cfg.tremor)
        desc = f"{leaf} grasp of the {shape.kind} {name!r}"
        return _Build(desc, Scene(tuple(objs)), motion, subs, model)

    return build


def _paper_cylinder(rng, cfg) -> _Build:
    shape = S.cylinder_shape("cylinder", rng.uniform(0.028, 0.04), rng.uniform(0.12, 0.16))
    obj = PlacedObject(shape, _upright(rng, rng.uniform(-0.1, 0.05), rng.uniform(0.08, 0.15)))
    scene = Scene((obj,))
    model, relaxed, ch = _begin(scene, rng, cfg)
    sub, _ = _pick_place(
        ch,
        scene,
        "cylinder",
        "volar.cylindrical.type2",
        model,
        rng,
        cfg.speed,
        relaxed,
        distance=(0.18, 0.22),
        label_margin=cfg.label_margin_m,
    )
    _end(ch, rng, cfg, relaxed)
    motion = ch.finish(rng, tremor_m=0.00015 * cfg.tremor, sway_m=0.0008 * cfg.tremor)
    desc = "pick up the cylinder with a power grasp and place it about 20 cm away"
    return _Build(desc, scene, motion, [sub], model)


def _stick_accept(geom: G.GraspGeometry) -> list[str]:
    """Paper: five fingertips on the stick, the fingers' middle segments within 1 cm."""
    out = []
    if len(geom.digits()) != 5:
        out.append(f"{len(geom.digits())} digits touch, expected 5")
    if not all(geom.touching[s] for s in G.DISTAL):
        out.append("not every fingertip touches")
    if sum(geom.touching[s] for s in (5, 8, 11, 14)) < 3:
        out.append("fewer than 3 middle segments within 1 cm")
    return out


def _paper_stick(rng, cfg) -> _Build:
    width = rng.uniform(0.022, 0.028)
    stick = S.stick_shape("stick", rng.uniform(0.23, 0.27), width)
    hole = width + 2 * rng.uniform(0.004, 0.007)
    castle = S.castle_shape(
        "castle",
        hole,
        rng.uniform(0.018, 0.025),
        rng.uniform(0.045, 0.055),
        tower=rng.uniform(0.0, 0.015),
    )
    s_obj = PlacedObject(
        stick, _facing(rng, rng.uniform(-0.12, -0.02), rng.uniform(0.06, 0.12), 0.3)
    )
    for _ in range(200):
        cx = s_obj.T_W_O[0, 3] + rng.uniform(0.16, 0.24)
        cy = s_obj.T_W_O[1, 3] + rng.uniform(-0.02, 0.08)
        c_obj = PlacedObject(castle, _upright(rng, cx, cy, rng.uniform(-0.4, 0.4)))
        ends = [
            s_obj.T_W_O[:2, 3] + sgn * stick.dims["size"][0] / 2 * s_obj.T_W_O[:2, 0]
            for sgn in (-1, 1)
        ]
        if (
            min(np.linalg.norm(e - c_obj.T_W_O[:2, 3]) for e in ends)
            > castle.footprint_radius + 0.05
        ):
            break
    scene = Scene((s_obj, c_obj))
    model, relaxed, ch = _begin(scene, rng, cfg)
    leaf = "nonvolar.composite.prismatic_pinch"
    L = stick.dims["size"][0]
    # Bounded search: 10 rounds of 30 draws (an unbounded one took minutes for some seeds).
    for _ in range(10):
        try:
            grasp = synthesize_grasp(
                leaf, scene, "stick", model, rng, accept=_stick_accept, max_tries=30,
                label_margin=cfg.label_margin_m,
            )  # fmt: skip
        except SimulationError:
            continue
        T_H_O = invert_transform(grasp.T_W_H) @ s_obj.T_W_O
        low = grasp.extra["low_end"]
        # Stand the stick up in the hole, low end down, choosing the yaw that keeps the
        # fingers pointing away from the subject.
        best = None
        for psi in np.linspace(-np.pi, np.pi, 73):
            R0 = rot_z(psi) @ rot_y(low * np.pi / 2)
            R_W_H = R0 @ T_H_O[:3, :3].T
            score = R_W_H[:, 0] @ np.array([0, 1.0, 0]) + 0.5 * R_W_H[:, 1] @ np.array([0, 0, 1.0])
            if best is None or score > best[0]:
                best = (score, R0)
        R_after = best[1]
        hole_W = c_obj.T_W_O[:3, 3]
        end_O = np.array([low * L / 2, 0.0, width / 2])
        T_after = make_transform(R_after, hole_W - R_after @ end_O)
        T_place = T_after @ invert_transform(T_H_O)
        clear = G.segment_distances(
            G.hand_segments_W(model, grasp.glove, T_place),
            lambda p: scene.obstacle_sdf(p, ("stick",)),
        )[0].min()
        if clear > 0.012:
            break
    else:
        raise SimulationError(
            "no stick grasp found that touches with five fingertips and leaves the hand clear"
            " of the castle at insertion"
        )
    t_grasp = ch.reach(
        grasp.T_W_H,
        grasp.open_glove,
        grasp.glove,
        grasp.approach_W,
        rng.uniform(1.1, 1.6) / cfg.speed,
        close_lag=rng.uniform(0.15, 0.3) / cfg.speed,
    )
    ch.hold(rng.uniform(0.2, 0.45) / cfg.speed, still=True)
    above = T_place.copy()
    above[2, 3] += castle.height + rng.uniform(0.02, 0.04)
    ch.move(above, rng.uniform(1.8, 2.5) / cfg.speed, carry="stick", lift_m=0.06)
    ch.hold(rng.uniform(0.1, 0.25) / cfg.speed, carry="stick")
    ch.move(T_place, rng.uniform(0.8, 1.2) / cfg.speed, carry="stick")
    ch.hold(rng.uniform(0.2, 0.4) / cfg.speed, still=True)
    t_release = ch.time
    _retreat(ch, grasp, rng, cfg.speed, relaxed)
    _end(ch, rng, cfg, relaxed)
    motion = ch.finish(rng, tremor_m=0.00015 * cfg.tremor, sway_m=0.0008 * cfg.tremor)
    sub = _Subtask("stick", leaf, t_grasp, t_release, s_obj.T_W_O.copy(), grasp)
    desc = "pick up the stick with the fingertips and insert it through the hole of the castle"
    return _Build(desc, scene, motion, [sub], model)


def _paper_screw(rng, cfg) -> _Build:
    r_cap = rng.uniform(0.03, 0.04)
    jar = S.jar_shape("jar", r_cap - rng.uniform(0.002, 0.004), rng.uniform(0.08, 0.11))
    cap = S.cylinder_shape("cap", r_cap, rng.uniform(0.022, 0.03))
    x, y = rng.uniform(-0.08, 0.05), rng.uniform(0.08, 0.14)
    jar_obj = PlacedObject(jar, _upright(rng, x, y))
    cap_obj = PlacedObject(
        cap, make_transform(rot_z(rng.uniform(-np.pi, np.pi)), [x, y, jar.height])
    )
    scene = Scene((jar_obj, cap_obj))
    model, relaxed, ch = _begin(scene, rng, cfg)
    leaf = "nonvolar.fingertip.circular.disc"
    for _ in range(40):
        stroke = np.radians(rng.uniform(40, 65))
        thetas = np.linspace(stroke / 2, -stroke / 2, 9)  # tightening: clockwise from above
        grasp = synthesize_grasp(leaf, scene, "cap", model, rng, label_margin=cfg.label_margin_m)
        configs = G.screw_configurations(model, grasp, cap_obj, scene, thetas)
        # The grasp (first stroke's start) must be a disc grasp; along the stroke the
        # fingertips must stay on the cap without penetrating it.
        problems = G.leaf_problems(
            leaf, G.grasp_geometry(model, configs[0], grasp.T_W_H, cap_obj, scene)
        )
        for gl in configs[[4, -1]]:
            geom = G.grasp_geometry(model, gl, grasp.T_W_H, cap_obj, scene)
            if geom.penetration > 0.001 or len(geom.digits()) < 3 or geom.touching[0]:
                problems.append(f"stroke loses the cap: digits {geom.digits()}")
        if not problems:
            break
    else:
        raise SimulationError(f"no disc grasp of the cap follows the stroke: {problems}")
    opening = np.zeros(len(GLOVE18_COLUMNS))
    for name in ("index_mcp", "middle_mcp", "ring_mcp", "little_mcp", "thumb_mcp"):
        opening[G.COL[name]] = -np.radians(rng.uniform(10, 16))
    for name in ("index_pip", "middle_pip", "ring_pip", "little_pip", "thumb_ip"):
        opening[G.COL[name]] = -np.radians(rng.uniform(12, 20))
    for name in ("middle_index_abduction", "ring_middle_abduction", "little_ring_abduction"):
        opening[G.COL[name]] = np.radians(rng.uniform(6, 10))
    opening[G.COL["thumb_abduction"]] = np.radians(rng.uniform(8, 14))
    geom0 = G.grasp_geometry(model, configs[0], grasp.T_W_H, cap_obj, scene)
    first = Grasp(leaf, "cap", grasp.T_W_H, configs[0], grasp.open_glove, grasp.approach_W, geom0)
    t_grasp = ch.reach(
        grasp.T_W_H,
        grasp.open_glove,
        configs[0],
        grasp.approach_W,
        rng.uniform(1.1, 1.6) / cfg.speed,
        close_lag=rng.uniform(0.2, 0.3) / cfg.speed,
    )
    freq = _draw(cfg.screw_hz, rng) * cfg.speed
    lo_c, hi_c = cfg.screw_cycles
    n_cycles = int(rng.integers(lo_c, hi_c + 1))
    period = 1.0 / freq
    dt = 1.0 / cfg.fine_rate_hz
    lead = _draw(cfg.screw_lead_s, rng) / cfg.speed
    if lead > 0.0:
        ch.hold(lead, still=True)
    t_start = ch.time
    periods, pauses = _screw_timing(rng, cfg, n_cycles, period)
    # The last stroke ends the manipulation (no return): half a period.
    starts = np.concatenate(([0.0], np.cumsum(periods + pauses)[:-1]))
    total = starts[-1] + 0.5 * periods[-1]
    t_rel = np.arange(1, int(round(total / dt)) + 1) * dt
    cyc = np.clip(np.searchsorted(starts, t_rel, side="right") - 1, 0, n_cycles - 1)
    local = t_rel - starts[cyc]
    p_c, q_c = periods[cyc], pauses[cyc]
    # The pause is spent at phase 0.88: stroke returned, fingers open, before re-closing.
    b = 0.88 * p_c
    phi = np.where(local < b, local / p_c, np.where(local < b + q_c, 0.88, (local - q_c) / p_c))
    phi = np.minimum(phi, 1.0 - 1e-12)
    th_grid = thetas

    def glove_at(theta, open_w):
        g = np.stack(
            [np.interp(-theta, -th_grid, configs[:, j]) for j in range(configs.shape[1])], axis=1
        )
        return g + open_w[:, None] * opening[None]

    stroke_s = min_jerk(phi / 0.5)
    in_stroke = phi < 0.5
    theta = np.where(in_stroke, thetas[0] + (thetas[-1] - thetas[0]) * stroke_s, thetas[-1])
    ret = min_jerk((phi - 0.62) / 0.26)
    theta = np.where(phi >= 0.62, thetas[-1] + (thetas[0] - thetas[-1]) * ret, theta)
    open_w = np.where(phi < 0.5, 0.0, np.where(phi < 0.62, min_jerk((phi - 0.5) / 0.12), 1.0))
    open_w = np.where(phi >= 0.88, 1.0 - min_jerk((phi - 0.88) / 0.12), open_w)
    gloves = glove_at(theta, open_w)
    turned = cyc * (thetas[-1] - thetas[0]) + np.where(
        in_stroke, theta - thetas[0], thetas[-1] - thetas[0]
    )
    axis_T = cap_obj.T_W_O
    poses = np.repeat(axis_T[None], len(t_rel), 0)
    poses[:, :3, :3] = axis_T[:3, :3] @ rot_z(turned)
    ch.explicit("cap", t_rel, gloves, poses)
    t_release = ch.time
    _retreat(ch, first, rng, cfg.speed, relaxed)
    _end(ch, rng, cfg, relaxed)
    motion = ch.finish(rng, tremor_m=0.00015 * cfg.tremor, sway_m=0.0008 * cfg.tremor)
    total = float(abs(turned[-1]))
    rep = {
        "start_time": t_start,
        "end_time": t_release,
        # the stroke rate while turning (pauses excluded): 1 / mean stroke period
        "frequency_hz": float(1.0 / np.mean(periods)),
        "cycles": n_cycles,
        "turned_deg": float(np.degrees(total)),
        "pauses_s": [float(q) for q in pauses[pauses > 0]],
    }
    if n_cycles < 3:
        rep = None  # a turn of one or two strokes: fewer than the paper's three peaks
    sub = _Subtask("cap", leaf, t_grasp, t_release, cap_obj.T_W_O.copy(), first, "distal", rep)
    desc = f"turn the cap of the jar with the fingertips, {n_cycles} strokes"
    return _Build(desc, scene, motion, [sub], model)


def _screw_timing(rng, cfg, n_cycles: int, period: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-stroke periods and the regrip pause after each stroke, s (both (n_cycles,)).

    Draws from ``rng`` only for the variations that are switched on, so that the default
    screw tasks of a seed stay what they were.
    """
    periods = np.full(n_cycles, period)
    if cfg.screw_period_jitter > 0.0:
        periods = period * np.clip(
            1.0 + cfg.screw_period_jitter * rng.standard_normal(n_cycles), 0.7, 1.3
        )
    pauses = np.zeros(n_cycles)
    if cfg.screw_pause_probability > 0.0 and n_cycles > 1:
        hit = rng.random(n_cycles - 1) < cfg.screw_pause_probability
        dur = np.array([_draw(cfg.screw_pause_s, rng) for _ in range(n_cycles - 1)])
        pauses[:-1] = np.where(hit, dur / cfg.speed, 0.0)
    return periods, pauses


def _ntask(rng, cfg) -> _Build:
    leaves = [
        "volar.cylindrical.type2",
        "nonvolar.fingertip.prismatic.4",
        "volar.spherical",
        "nonvolar.fingertip.circular.disc",
    ]
    k = int(rng.integers(2, 4))
    chosen = list(rng.choice(len(leaves), size=k, replace=False))
    shapes = [_object_for_leaf(leaves[i], rng, name=f"obj{j}") for j, i in enumerate(chosen)]
    objs = []
    for s in shapes:
        fixed = objs
        T = S.place_on_table([s], rng, region=((-0.25, 0.2), (0.02, 0.25)), gap=0.1, fixed=fixed)[0]
        T = make_transform(rot_z(np.pi / 2 + rng.uniform(-0.4, 0.4)), T[:3, 3])
        objs.append(PlacedObject(s, T))
    scene = Scene(tuple(objs))
    model, relaxed, ch = _begin(scene, rng, cfg)
    n_sub = int(rng.integers(max(2, k), 5))
    order = [j % k for j in range(n_sub)]
    subs = []
    for j in order:
        sub, scene = _pick_place(
            ch,
            scene,
            shapes[j].name,
            leaves[chosen[j]],
            model,
            rng,
            cfg.speed,
            relaxed,
            distance=(0.15, 0.25),
            label_margin=cfg.label_margin_m,
        )
        subs.append(sub)
        ch.hold(rng.uniform(0.3, 0.8) / cfg.speed)
    _end(ch, rng, cfg, relaxed)
    motion = ch.finish(rng, tremor_m=0.00015 * cfg.tremor, sway_m=0.0008 * cfg.tremor)
    desc = f"{n_sub}-task: move {k} objects in turn"
    return _Build(desc, Scene(tuple(objs)), motion, subs, model)


# --------------------------------------------------------------------------------------------
# natural demonstrations (issue 15): the ways people differ from the choreography above

NATURAL: dict = {
    "tempo": (0.7, 1.4),
    "open_fraction": (0.5, 0.8),
    "release_opening": (0.3, 1.0),
    "p_no_stop": 0.35,
    "p_straight_reach": 0.4,
    "p_regrasp": 0.2,
    "p_turn": 0.2,
    "p_handover_in": 0.2,
    "p_handover_out": 0.2,
    "p_rest_on_object": 0.2,
    "p_slide_off": 0.5,
    "p_handover_moving": 0.5,
    "p_keypoints": 0.35,
    "hand_length": (0.16, 0.22),
    "hand_breadth": (0.072, 0.096),
    "drop_fraction": (0.0, 0.05),
}
"""Overrides the "natural" scenario applies (unless given explicitly)."""


def _chance(p: float, rng: np.random.Generator) -> bool:
    """A Bernoulli draw that consumes no random number when ``p`` is 0 (reproducibility)."""
    return bool(p > 0.0 and rng.random() < p)


def _other_hand_takes(ch, name, T_after, rng, speed, relaxed) -> None:
    """The unseen other hand carries the let-go object to ``T_after``; the hand withdraws.

    The object moves by a minimum-jerk path over 1.2 s (scaled by the tempo ``speed``) with the
    glove held; then the hand backs off 5-10 cm and rises 2-5 cm, the fingers relaxing halfway.
    """
    P0 = ch.object_pose_now(name)
    tt = np.arange(1, int(round(1.2 / speed / ch.dt)) + 1) * ch.dt
    s = min_jerk(tt / tt[-1])[:, None]
    P = np.repeat(P0[None], len(tt), 0)
    P[:, :3, 3] = (1 - s) * P0[:3, 3] + s * T_after[:3, 3]
    P[:, :3, :3] = T_after[:3, :3]
    ch.explicit(name, tt, np.repeat(ch.glove[None], len(tt), 0), P)
    T = ch.T_W_H.copy()
    T[:3, 3] += [0.0, -rng.uniform(0.05, 0.1), rng.uniform(0.02, 0.05)]
    ch.move(T, rng.uniform(0.6, 0.9) / speed, glove_target=0.5 * (ch.glove + relaxed))


def _natural_release(ch, grasp, rng, speed, relaxed, cfg, *, flow: bool, straight: bool):
    """Let go: the fingers open (fully or only enough to free the object), then the hand
    leaves; with ``flow`` the withdrawal starts as the fingers open; with ``straight`` the hand
    stays for the next reach (which opens the fingers into its own preshape)."""
    f = _draw(cfg.release_opening, rng)
    g_rel = grasp.glove + f * (grasp.open_glove - grasp.glove)
    if straight:
        ch.glove_to(g_rel, rng.uniform(0.12, 0.25) / speed, still=True)
        return
    T = ch.T_W_H.copy()
    T[:3, 3] += -rng.uniform(0.05, 0.08) * grasp.approach_W + np.array(
        [0, 0, rng.uniform(0.04, 0.07)]
    )
    if flow:
        # Opening and withdrawal overlap: the hand never pauses at the release.
        ch.glove_to(g_rel, rng.uniform(0.06, 0.1) / speed, still=False)
        ch.move(T, rng.uniform(0.6, 0.9) / speed, glove_target=0.5 * (g_rel + relaxed))
    else:
        ch.glove_to(g_rel, rng.uniform(0.15, 0.3) / speed, still=True)
        ch.move(T, rng.uniform(0.6, 0.9) / speed, glove_target=0.5 * (g_rel + relaxed))


def _natural(rng, cfg) -> _Build:
    """2-4 subtasks on 2-3 objects with the variations of :data:`NATURAL` drawn per subtask."""
    leaves = [
        "volar.cylindrical.type2",
        "nonvolar.fingertip.prismatic.4",
        "volar.spherical",
        "nonvolar.fingertip.circular.disc",
    ]
    speed = cfg.speed * _draw(cfg.tempo, rng)
    k = int(rng.integers(2, 4))
    chosen = list(rng.choice(len(leaves), size=k, replace=False))
    shapes = [_object_for_leaf(leaves[i], rng, name=f"obj{j}") for j, i in enumerate(chosen)]
    objs = []
    for s in shapes:
        T = S.place_on_table([s], rng, region=((-0.25, 0.2), (0.02, 0.25)), gap=0.1, fixed=objs)[0]
        T = make_transform(rot_z(np.pi / 2 + rng.uniform(-0.4, 0.4)), T[:3, 3])
        objs.append(PlacedObject(s, T))
    scene = Scene(tuple(objs))
    model = HandModel(
        hand_length=_draw(cfg.hand_length, rng), hand_breadth=_draw(cfg.hand_breadth, rng)
    )
    relaxed = _relaxed(rng)
    n_sub = int(rng.integers(2, 5))
    # The plan: which object each subtask moves and how.
    plan = []
    for i in range(n_sub):
        kind = "pick"
        if i > 0 and _chance(cfg.p_regrasp, rng):
            kind = "regrasp"
        elif _chance(cfg.p_turn, rng):
            kind = "turn"
        j = plan[-1][0] if kind == "regrasp" else i % k
        plan.append([j, kind])
    handover_in = _chance(cfg.p_handover_in, rng) and plan[0][1] == "pick"
    handover_out = _chance(cfg.p_handover_out, rng) and plan[-1][1] == "pick"
    rest_before = _chance(cfg.p_rest_on_object, rng) and not handover_in
    rest_after = _chance(cfg.p_rest_on_object, rng) and not handover_out
    # Handovers on the move: the hand does not stop at the object the other hand holds out.
    moving_in = handover_in and _chance(cfg.p_handover_moving, rng)
    moving_out = handover_out and _chance(cfg.p_handover_moving, rng)
    tags = []

    ch = Choreographer(
        _rest_pose(rng), relaxed, {o.shape.name: o.T_W_O for o in scene.objects}, cfg.fine_rate_hz
    )
    subs = []
    for i, (j, kind) in enumerate(plan):
        name = shapes[j].name
        leaf = leaves[chosen[j]]
        obj = scene.get(name)
        grasp = synthesize_grasp(leaf, scene, name, model, rng, label_margin=cfg.label_margin_m)
        flow_g = _chance(cfg.p_no_stop, rng)
        flow_r = _chance(cfg.p_no_stop, rng)
        straight = i < n_sub - 1 and _chance(cfg.p_straight_reach, rng)
        # A regrasp in place lifts the hand off the object first (else it is a regrip).
        # Likewise a new subtask on the same object (else a regrip, a judgement of the truth).
        straight = straight and plan[i + 1][1] != "regrasp" and plan[i + 1][0] != j
        open_fraction = _draw(cfg.open_fraction, rng)
        T_grasp, approach, T_obj0 = grasp.T_W_H, grasp.approach_W, obj.T_W_O.copy()
        last_out = i == n_sub - 1 and (handover_out or rest_after)
        # Sliding off along the axis needs an upright cylinder held in a power grasp.
        slide = (
            leaf.startswith("volar.cylindrical") and not last_out and _chance(cfg.p_slide_off, rng)
        )
        if i == 0:
            if rest_before:
                # The recording starts with the hand lying open on the object.
                T0 = T_grasp.copy()
                T0[:3, 3] += -0.01 * approach
                ch = Choreographer(
                    T0, grasp.open_glove, {o.shape.name: o.T_W_O for o in scene.objects},
                    cfg.fine_rate_hz,
                )  # fmt: skip
                ch.hold(rng.uniform(0.8, 1.5) / speed)
            else:
                ch.hold(rng.uniform(0.6, 1.0) / speed)
            if handover_in:
                # The other hand (unseen) lifts the object and holds it out in the air.
                lift = np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.12, -0.05), 0.0])
                lift[2] = rng.uniform(0.12, 0.2)
                tt = np.arange(1, int(round(1.2 / speed / ch.dt)) + 1) * ch.dt
                s = min_jerk(tt / tt[-1])
                P = np.repeat(T_obj0[None], len(tt), 0)
                P[:, :3, 3] += s[:, None] * lift
                ch.explicit(name, tt, np.repeat(ch.glove[None], len(tt), 0), P)
                shift = make_transform(np.eye(3), lift)
                T_grasp = shift @ T_grasp
                T_obj0 = P[-1].copy()
        if rest_before and i == 0:
            t_grasp = ch.time + rng.uniform(0.25, 0.4) / speed
            ch.move(T_grasp, t_grasp - ch.time, glove_target=grasp.glove, still=True)
        elif moving_in and i == 0:
            # Taken on the move: the hand opens on its way, slows to a passing speed along the
            # approach, closes on the object as it passes and carries it on toward the place.
            v = _draw(cfg.handover_pass_speed, rng) * speed
            a = approach / np.linalg.norm(approach)
            T_pre = T_grasp.copy()
            T_pre[:3, 3] -= 0.03 * a
            ch.move(T_pre, rng.uniform(1.0, 1.5) / speed, glove_target=grasp.open_glove, v1=v * a)
            xy = S.free_spot(obj.shape, obj.T_W_O[:2, 3], (0.15, 0.25), [
                o for o in scene.objects if o.shape.name != name], rng)  # fmt: skip
            T_after_in = _place_pose(obj, xy, rng)
            T_H_O_in = invert_transform(T_grasp) @ T_obj0
            T_place_in = T_after_in @ invert_transform(T_H_O_in)
            d = T_place_in[:3, 3] - T_grasp[:3, 3]
            d /= max(np.linalg.norm(d), 1e-9)
            ch.move(T_grasp, float(np.clip(0.03 / v, 0.15, 0.4)), glove_target=grasp.glove,
                    v0=v * a, v1=v * d)  # fmt: skip
            t_grasp = ch.time
            tags.append("handover in on the move")
        else:
            d = np.linalg.norm(T_grasp[:3, 3] - ch.T_W_H[:3, 3])
            short = kind == "regrasp" or d < 0.1
            t_grasp = ch.reach(
                T_grasp,
                grasp.open_glove,
                grasp.glove,
                approach,
                (rng.uniform(0.6, 0.9) if short else rng.uniform(1.0, 1.6)) / speed,
                pregrasp_m=0.03 if short else 0.08,
                open_fraction=open_fraction,
                close_lag=(rng.uniform(0.03, 0.08) if flow_g else rng.uniform(0.15, 0.3)) / speed,
            )
        if not flow_g and not (moving_in and i == 0):
            ch.hold(rng.uniform(0.15, 0.45) / speed, still=True)
        T_H_O = invert_transform(T_grasp) @ T_obj0
        others = [o for o in scene.objects if o.shape.name != name]
        if moving_in and i == 0:
            # carried on from the passing grasp down to the place (no stop on the way)
            ch.move(T_place_in, rng.uniform(1.2, 1.8) / speed, carry=name, v0=v * d)
            T_after = T_after_in
        elif kind == "turn":
            yaw = rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 1.5)
            c = obj.T_W_O[:3, 3]
            T_after = make_transform(rot_z(yaw) @ obj.T_W_O[:3, :3], c)
            ch.move(T_after @ invert_transform(T_H_O), rng.uniform(1.0, 1.8) / speed, carry=name)
        else:
            xy = S.free_spot(obj.shape, obj.T_W_O[:2, 3], (0.15, 0.25), others, rng)
            if kind == "regrasp":
                xy = S.free_spot(obj.shape, obj.T_W_O[:2, 3], (0.1, 0.18), others, rng)
            T_after = _place_pose(obj, xy, rng)
            tallest = max([o.shape.height for o in others], default=0.0)
            lift = max(rng.uniform(0.06, 0.1), tallest + 0.03)
            if handover_out and i == n_sub - 1:
                # Hold the object out in the air; the other hand takes it and sets it down.
                T_air = T_obj0.copy()
                T_air[:3, 3] += [rng.uniform(-0.05, 0.05), rng.uniform(-0.1, 0.0), 0.0]
                T_air[2, 3] += rng.uniform(0.12, 0.2)
                H_air = T_air @ invert_transform(T_H_O)
                v_out = None
                if moving_out:
                    # ... on the move: the hand passes the handover point without stopping.
                    v = _draw(cfg.handover_pass_speed, rng) * speed
                    dw = H_air[:3, 3] - ch.T_W_H[:3, 3]
                    dw /= max(np.linalg.norm(dw), 1e-9)
                    v_out = v * dw
                ch.move(H_air, rng.uniform(1.2, 1.8) / speed, carry=name, v1=v_out)
            else:
                ch.move(
                    T_after @ invert_transform(T_H_O), rng.uniform(1.4, 2.2) / speed,
                    carry=name, lift_m=lift,
                )  # fmt: skip
        moving_release = moving_out and i == n_sub - 1
        if slide:
            # the object is set down and comes to rest before the hand slides off it
            ch.hold(rng.uniform(0.1, 0.3) / speed, still=True)
        elif not flow_r and not moving_release:
            ch.hold(rng.uniform(0.15, 0.4) / speed, still=True)
        t_release = ch.time
        if moving_release:
            # The fingers open as the hand passes on; the other hand keeps the object there,
            # then sets it down.
            f = _draw(cfg.release_opening, rng)
            T = ch.T_W_H.copy()
            d_open = rng.uniform(0.2, 0.3) / speed
            T[:3, 3] += v_out * d_open
            ch.move(T, d_open, glove_target=grasp.glove + f * (grasp.open_glove - grasp.glove),
                    v0=v_out)  # fmt: skip
            _other_hand_takes(ch, name, T_after, rng, speed, relaxed)
            tags.append("handover out on the move")
        elif slide:
            # Let go without opening: the hand slides up off the cylinder along its axis, the
            # grip unchanged (loosened a little at most), until it is clear of the top.
            f = _draw(cfg.slide_loosen, rng)
            T = ch.T_W_H.copy()
            axis = ch.object_pose_now(name)[:3, 2]
            T[:3, 3] += (obj.shape.height + rng.uniform(0.02, 0.04)) * axis
            g_rel = grasp.glove + f * (grasp.open_glove - grasp.glove)
            ch.move(T, rng.uniform(0.5, 0.8) / speed, glove_target=g_rel)
            tags.append("slide-off")
        elif handover_out and i == n_sub - 1:
            f = _draw(cfg.release_opening, rng)
            ch.glove_to(grasp.glove + f * (grasp.open_glove - grasp.glove), 0.2 / speed)
            _other_hand_takes(ch, name, T_after, rng, speed, relaxed)
        elif rest_after and i == n_sub - 1:
            # The fingers let go and the hand stays lying on the object to the end.
            f = _draw(cfg.release_opening, rng)
            g_rel = grasp.glove + f * (grasp.open_glove - grasp.glove)
            ch.glove_to(g_rel, rng.uniform(0.2, 0.35) / speed, still=True)
        else:
            _natural_release(ch, grasp, rng, speed, relaxed, cfg, flow=flow_r, straight=straight)
        subs.append(_Subtask(name, leaf, t_grasp, t_release, T_obj0, grasp))
        scene = scene.replaced(name, ch.object_pose_now(name))
        if i < n_sub - 1 and not straight and plan[i + 1][1] != "regrasp":
            ch.hold(rng.uniform(0.2, 0.8) / speed)  # a regrasp re-reaches from the lifted hand
    if rest_after:
        ch.hold(rng.uniform(1.0, 2.0) / speed, still=True)
    else:
        ch.move(_rest_pose(rng), rng.uniform(1.0, 1.4) / speed, glove_target=relaxed)
        ch.hold(rng.uniform(0.5, 0.9) / speed)
    motion = ch.finish(rng, tremor_m=0.00015 * cfg.tremor, sway_m=0.0008 * cfg.tremor)
    kinds = ", ".join([kd for _, kd in plan] + tags)
    desc = f"natural {n_sub}-task on {k} objects ({kinds})"
    return _Build(desc, Scene(tuple(objs)), motion, subs, model)


_BUILDERS: dict[str, tuple[str, Callable]] = {
    "paper-cylinder": (
        "cylinder picked up with a coal-hammer power grasp, placed ~20 cm away",
        _paper_cylinder,
    ),
    "paper-stick": (
        "stick picked up with five fingertips and inserted through a castle's hole",
        _paper_stick,
    ),
    "paper-screw": (
        "a cap turned by the fingertips in repeated strokes (distal motion)",
        _paper_screw,
    ),
    "ntask": ("2-4 subtasks moving 2-3 objects in sequence", _ntask),
}
for _leaf in G.LEAVES:
    _BUILDERS[f"grasp-{_leaf}"] = (
        f"one pick-and-place (or touch) with a {_leaf} grasp",
        _leaf_scenario(_leaf),
    )

# The random stream of a scenario is keyed by its place in this (frozen) order, so that adding
# a scenario leaves the recordings of the older ones unchanged.
_STREAM_KEYS = tuple(sorted(_BUILDERS))
_BUILDERS["natural"] = (
    "2-4 subtasks with people's variations: late or early aperture peaks, releases into the "
    "next reach, partial openings, regrasps in place, turns on the table, handovers, no stops, "
    "keypoint input",
    _natural,
)
_STREAM_KEYS += ("natural",)

SCENARIOS: dict[str, str] = {k: v[0] for k, v in _BUILDERS.items()}


# --------------------------------------------------------------------------------------------
# sensors, rendering, truth, bundle


def _csv_bytes(header, columns) -> bytes:
    buf = io.StringIO()
    buf.write(",".join(header) + "\n")
    data = np.column_stack(columns)
    np.savetxt(buf, data, delimiter=",", fmt="%.9g")
    return buf.getvalue().encode()


def _pose_rows(t: np.ndarray, T: np.ndarray) -> bytes:
    p, q = pos_quat_wxyz_from_transform(T)
    return _csv_bytes(("t", "x", "y", "z", "qw", "qx", "qy", "qz"), [t, p, q])


def _calibration(rng, model: HandModel):
    a = rng.uniform(-np.pi, np.pi)
    T_W_S = make_transform(
        rot_z(a), [rng.uniform(-0.3, 0.3), rng.uniform(0.35, 0.5), rng.uniform(-0.08, -0.03)]
    )
    p_H_R = np.array(
        [
            rng.uniform(0.03, 0.05) * model.hand_length / 0.19,
            rng.uniform(-0.005, 0.005),
            model.palm_half_thickness + rng.uniform(0.008, 0.012),
        ]
    )
    R_H_R = rot_z(np.radians(rng.uniform(-10, 10))) @ rot_x(np.pi)
    T_H_R = make_transform(R_H_R, p_H_R)
    return T_W_S, invert_transform(T_H_R)


def _dominant_motion(sub: _Subtask) -> str:
    return sub.motion


def _render(scene: Scene, poses: dict, intr, T_W_C, rng, cfg, noise, dropout) -> np.ndarray:
    meshes = [o.shape.mesh.copy().apply_transform(poses[o.shape.name]) for o in scene.objects]
    return render_depth(
        meshes,
        intr,
        T_W_C,
        table_height=0.0,
        rng=rng,
        depth_noise_m=noise,
        dropout=dropout,
        depth_scale=0.0001,
    )


def _true_robot_grasps(model: HandModel, m, i0: int, sub, build) -> list[dict]:
    """analysis.md §8's robot grasps from the true hand and object at the grasp (truth.json)."""
    from grasptrace.elevation import TablePlane
    from grasptrace.robot import robot_grasps_from_hand
    from grasptrace.surface import oriented_points_from_mesh

    shape = next(o.shape for o in build.scene0.objects if o.shape.name == sub.object)
    T_W_P = np.eye(4)
    T_W_P[2, 3] = S.TABLE_HEIGHT
    table = TablePlane(np.array([0.0, 0.0, 1.0]), S.TABLE_HEIGHT, np.zeros(0, bool), 0.0, T_W_P)
    seg = G.hand_segments_W(model, m.glove[i0], m.T_W_H[i0])
    points = oriented_points_from_mesh(shape.mesh)
    grasps = robot_grasps_from_hand(seg, m.T_W_H[i0], sub.leaf, points,
                                    m.object_poses[sub.object][i0], table)  # fmt: skip
    return [g.to_json() for g in grasps]


def _keypoint_stream(m: Motion, model: HandModel, cfg: SimulationConfig, rng):
    """21 world keypoints as a video hand tracker reports them: 25-30 Hz with clock jitter,
    millimetres of independent jitter per keypoint, and frames lost to occlusion in bursts."""
    rate = _draw(cfg.keypoint_rate_hz, rng)
    sigma = _draw(cfg.keypoint_noise_m, rng)
    drop = _draw(cfg.keypoint_drop_fraction, rng)
    t = np.arange(m.t[0] + rng.uniform(0.0, 0.1), m.t[-1], 1.0 / rate)
    t = t + rng.normal(0.0, 0.003, t.size)  # frame timestamps jitter by a few ms
    t = np.sort(t[(t > m.t[0]) & (t < m.t[-1])])
    idx = np.clip(np.searchsorted(m.t, t), 0, m.t.size - 1)
    kp_H = glove_to_keypoints_H(m.glove[idx], model)
    kp = np.einsum("nij,nkj->nki", m.T_W_H[idx, :3, :3], kp_H) + m.T_W_H[idx, None, :3, 3]
    kp = kp + rng.normal(0.0, sigma, kp.shape)
    # Bursts of lost frames: starts drawn uniformly, lengths of 1-6 frames.
    lost = np.zeros(t.size, dtype=bool)
    while lost.mean() < drop:
        a = int(rng.integers(1, t.size))
        lost[a : a + int(rng.integers(1, 7))] = True
    kp[lost] = np.nan
    info = {"keypoint_rate_hz": rate, "keypoint_noise_m": sigma, "keypoint_drop_fraction": drop}
    return KeypointStream(t, kp, units="m"), info


def _penetrating_bias(build: _Build, sensor_W: np.ndarray, cfg: SimulationConfig, rng):
    """(n, 3) rotation vectors in W: at each grasp an error drawn in ``cfg.bias_deg`` whose
    axis makes the measured hand penetrate the grasped object (sensors.penetrating_rotvec)."""
    m = build.motion
    meshes = {o.shape.name: o.shape.mesh for o in build.scene0.objects}
    windows, rotvecs = [], []
    for sub in build.subtasks:
        i0 = int(np.searchsorted(m.t, sub.grasp_time - 1e-9))
        _, seg = segments_from_glove(m.glove[i0 : i0 + 1], m.T_W_H[i0 : i0 + 1], build.model)
        pts = apply_transform(
            m.object_poses[sub.object][i0], oriented_points_from_mesh(meshes[sub.object]).points
        )
        angle = np.radians(_draw(cfg.bias_deg, rng))
        rv, _ = penetrating_rotvec(seg, sensor_W[i0], pts, angle, rng=rng)
        windows.append((sub.grasp_time, sub.release_time))
        rotvecs.append(rv)
    if not windows:
        return np.zeros((len(m.t), 3))
    win = np.array(windows)
    if cfg.bias_ramp_m > 0:
        bias = hold_bias(
            m.t, win, np.array(rotvecs), positions_W=sensor_W, ramp_m=cfg.bias_ramp_m,
        )  # fmt: skip
    else:
        bias = hold_bias(m.t, win, np.array(rotvecs), ramp_s=cfg.bias_ramp_s)
    if cfg.bias_model == "penetrating-hand":
        # Each frame takes the nearest window's error and turns it with the hand since that
        # grasp: exp(Q b) = Q exp(b) Qᵀ with Q = R(t) R(k)ᵀ, so R(t)ᵀ exp(Q b) R(t) is constant.
        gap = np.maximum(win[None, :, 0] - m.t[:, None], m.t[:, None] - win[None, :, 1])
        j = np.argmin(np.maximum(gap, 0.0), axis=1)
        k = np.searchsorted(m.t, win[:, 0] - 1e-9)[j]
        R = m.T_W_H[:, :3, :3]
        Q = R @ np.transpose(R[k], (0, 2, 1))
        bias = np.einsum("nij,nj->ni", Q, bias)
    return bias


def _assemble(name: str, build: _Build, rng: np.random.Generator, cfg: SimulationConfig, seed: int):
    m = build.motion
    model = build.model
    T_W_S, T_R_H = _calibration(rng, model)
    T_S_R = invert_transform(T_W_S) @ m.T_W_H @ invert_transform(T_R_H)
    sensor_W = (m.T_W_H @ invert_transform(T_R_H))[:, :3, 3]
    centres = np.stack(
        [m.object_poses[o.shape.name][:, :3, 3] for o in build.scene0.objects], axis=1
    ) + np.array([0.0, 0.0, 0.03])
    bias_deg, bias_r = _draw(cfg.bias_deg, rng), _draw(cfg.bias_radius_m, rng)
    if cfg.bias_model == "metal":
        bias_W = metal_bias(sensor_W, centres, bias_deg, bias_r, rng, t=m.t)
    elif cfg.bias_model in ("penetrating", "penetrating-hand"):
        bias_W = _penetrating_bias(build, sensor_W, cfg, rng)
    else:
        raise SimulationError(
            "bias_model must be 'metal', 'penetrating' or 'penetrating-hand', found "
            f"{cfg.bias_model!r}"
        )
    bias_S = bias_W @ T_W_S[:3, :3]  # rotation vectors into the source frame
    noise = {
        "glove_rate_hz": _draw(cfg.glove_rate_hz, rng),
        "glove_deg": _draw(cfg.glove_noise_deg, rng),
        "tracker_rate_hz": _draw(cfg.tracker_rate_hz, rng),
        "tracker_position_m": _draw(cfg.tracker_position_noise_m, rng),
        "tracker_orientation_deg": _draw(cfg.tracker_orientation_noise_deg, rng),
        "tracker_bias_max_deg": bias_deg,
        "tracker_bias_radius_m": bias_r,
        "tracker_bias_model": cfg.bias_model,
        "glove_drop_fraction": _draw(cfg.drop_fraction, rng),
        "tracker_drop_fraction": _draw(cfg.drop_fraction, rng),
        "glove_start_s": _draw(cfg.start_offset_s, rng),
        "tracker_start_s": _draw(cfg.start_offset_s, rng),
        "depth_noise_m": _draw(cfg.depth_noise_m, rng),
        "depth_dropout": _draw(cfg.depth_dropout, rng),
    }
    glove = sample_glove(
        m.t,
        m.glove,
        rate_hz=noise["glove_rate_hz"],
        noise_deg=noise["glove_deg"],
        start_offset_s=noise["glove_start_s"],
        drop_fraction=noise["glove_drop_fraction"],
        rng=rng,
    )
    tracker = sample_tracker(
        m.t,
        T_S_R,
        rate_hz=noise["tracker_rate_hz"],
        position_noise_m=noise["tracker_position_m"],
        orientation_noise_deg=noise["tracker_orientation_deg"],
        bias=bias_S,
        start_offset_s=noise["tracker_start_s"],
        drop_fraction=noise["tracker_drop_fraction"],
        rng=rng,
        T_world_source=T_W_S,
        T_sensor_hand=T_R_H,
    )
    centre = np.mean([o.T_W_O[:3, 3] for o in build.scene0.objects], axis=0)
    intr, T_W_C = default_camera(
        look_at=(centre[0], centre[1] + 0.05, 0.0),
        distance=_draw(cfg.camera_distance_m, rng),
        elevation_deg=_draw(cfg.camera_elevation_deg, rng),
        azimuth_deg=-90.0 + rng.uniform(-15, 15),
        width=cfg.image_width,
        height=cfg.image_height,
        fx=525.0 * cfg.image_width / 640,
        fy=525.0 * cfg.image_width / 640,
    )
    before = {k: v[0] for k, v in m.object_poses.items()}
    after = {k: v[-1] for k, v in m.object_poses.items()}
    images = []
    for role, poses in (("before", before), ("after", after)):
        depth = _render(
            build.scene0,
            poses,
            intr,
            T_W_C,
            rng,
            cfg,
            noise["depth_noise_m"],
            noise["depth_dropout"],
        )
        images.append(DepthImage(role, depth, 0.0001, intr, T_W_C))
    objects = [ObjectModel(o.shape.name, o.shape.mesh) for o in build.scene0.objects]
    extra = {"truth/hand.csv": _pose_rows(m.t, m.T_W_H)}
    extra["truth/glove.csv"] = _csv_bytes(("t",) + GLOVE18_COLUMNS, [m.t, np.degrees(m.glove)])
    subtasks = []
    for k, sub in enumerate(build.subtasks):
        i0 = int(np.searchsorted(m.t, sub.grasp_time - 1e-9))
        i1 = int(np.searchsorted(m.t, sub.release_time - 1e-9))
        P = m.object_poses[sub.object]
        file = f"truth/object_{k}.csv"
        extra[file] = _pose_rows(m.t[i0 : i1 + 1], P[i0 : i1 + 1])
        geom = sub.grasp.geometry if sub.grasp is not None else None
        entry = {
            "object": sub.object,
            "grasp_time": float(m.t[i0]),
            "release_time": float(m.t[i1]),
            "grasp": sub.leaf,
            "grasp_class": None
            if sub.leaf in ("none", "unknown")
            else ("power" if sub.leaf.startswith("volar.") else "precision"),
            "T_world_object_before": P[i0],
            "T_world_object_after": P[i1],
            "T_world_hand_grasp": m.T_W_H[i0],
            "glove_grasp_deg": dict(
                zip(GLOVE18_COLUMNS, np.degrees(m.glove[i0]).round(4).tolist(), strict=True)
            ),
            "repetitive": sub.repetitive,
            "motion": {"dominant": _dominant_motion(sub), "trajectory_file": file},
        }
        if geom is not None:
            entry["robot_grasps"] = _true_robot_grasps(model, m, i0, sub, build)
            entry["touching_segments"] = list(geom.touching_names())
            entry["segment_distances_m"] = dict(
                zip(G.SEGMENT_NAMES, geom.distance.round(6).tolist(), strict=True)
            )
        subtasks.append(entry)
    truth = {
        "format": "grasptrace-truth/1",
        "scenario": name,
        "seed": int(seed),
        "description": build.description,
        "subtasks": subtasks,
        "noise": noise,
        "subject": {"hand_length": model.hand_length, "hand_breadth": model.hand_breadth},
        "calibration": {"T_world_source": T_W_S, "T_sensor_hand": T_R_H},
        "hand_trajectory_file": "truth/hand.csv",
        "glove_trajectory_file": "truth/glove.csv",
        "fine_rate_hz": cfg.fine_rate_hz,
    }
    keypoints = None
    if _chance(cfg.p_keypoints, rng):
        keypoints, kp_noise = _keypoint_stream(m, model, cfg, rng)
        glove = tracker = None
        noise.update(kp_noise)
        truth["input"] = "keypoints"
    return dict(
        hand="right",
        description=build.description,
        subject={"hand_length": model.hand_length, "hand_breadth": model.hand_breadth},
        glove=glove,
        tracker=tracker,
        keypoints=keypoints,
        range_images=images,
        objects=objects,
        truth=truth,
        extra_files=extra,
        source={"simulator": "grasptrace.simulate", "scenario": name, "seed": int(seed)},
    )


def _config(overrides: dict) -> SimulationConfig:
    names = {f.name for f in dataclasses.fields(SimulationConfig)}
    bad = sorted(set(overrides) - names)
    if bad:
        raise SimulationError(
            f"unknown simulation override(s) {bad}; expected some of {sorted(names)}"
        )
    try:
        return dataclasses.replace(SimulationConfig(), **overrides)
    except TypeError as exc:
        raise SimulationError(f"bad simulation override: {exc}") from exc


def simulate(
    scenario: str, out_dir, *, seed: int = 0, overwrite: bool = False, **overrides
) -> Path:
    """Simulate one scenario and write its recording bundle.

    Parameters
    ----------
    scenario : str
        A key of :data:`SCENARIOS`.
    out_dir : path-like
        The bundle folder to create.
    seed : int
        Randomizes everything; the same seed gives the same bundle.
    overwrite : bool
        Replace an existing bundle.
    **overrides
        Fields of :class:`SimulationConfig` (e.g. ``bias_deg=(3, 12)``, ``glove_noise_deg=2.0``).

    Returns
    -------
    pathlib.Path
        The bundle folder.
    """
    if scenario not in _BUILDERS:
        raise SimulationError(f"unknown scenario {scenario!r}; expected one of {sorted(SCENARIOS)}")
    if scenario == "natural":
        overrides = {**NATURAL, **overrides}
    cfg = _config(overrides)
    rng = np.random.default_rng([int(seed), _STREAM_KEYS.index(scenario)])
    build = _BUILDERS[scenario][1](rng, cfg)
    kwargs = _assemble(scenario, build, rng, cfg, seed)
    return write_recording(Path(out_dir), overwrite=overwrite, **kwargs)


def simulate_suite(
    out_root, n: int, *, seed: int = 0, scenarios=None, overwrite: bool = False, **overrides
) -> list[Path]:
    """``n`` randomized recordings cycling through ``scenarios`` (default: all), seeds
    ``seed``, ``seed + 1``, ...; folders ``<out_root>/<scenario>-<seed>``. The default
    cycles every scenario but "natural" (kept out so that older suites stay the same)."""
    # The default is the scenarios older than "natural", so that old suites stay the same.
    names = sorted(_STREAM_KEYS[:-1]) if scenarios is None else list(scenarios)
    out = []
    for i in range(n):
        sc = names[i % len(names)]
        out.append(
            simulate(
                sc,
                Path(out_root) / f"{sc}-{seed + i}",
                seed=seed + i,
                overwrite=overwrite,
                **overrides,
            )
        )
    return out
