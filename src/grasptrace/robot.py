"""From the human grasp to a robot grasp, and a plan a robot can run (analysis.md §8).

The robot's fingers take the roles of the human's virtual fingers [lit: Kang & Ikeuchi's
follow-up work]: the virtual finger holding the thumb (with the palm, for a volar grasp) is one
side, the largest other virtual finger the opposing side, so the robot keeps the opposition the
person chose. The grasp is then adjusted locally for the gripper's own geometry.

Gripper frame G (§8): origin midway between the finger pads' centres, +z the approach (the
fingers point along +z, toward the object), +y the closing axis, x = y × z. Both grippers are
data (:data:`GRIPPERS`): pads and a palm as boxes whose positions depend on the opening w.

Closing [ours, what a gripper physically does]: for a candidate pose of G the pads on each side
move along y until the first of them meets an object point inside its x–z footprint; the two
sides then stop at ``y_plus`` and ``y_minus``, so the opening is ``y_plus - y_minus`` and the
origin shifts along y to their middle (the "shift along the closing axis" of §8). The
adjustment searches small rotations about the closing axis and small back-offs along the
approach (a pad grips with its tip part when the palm would hit the object or a pad the table)
for the least change that passes the checks: no object point more than 1 mm inside a pad or
the palm (exact point-to-box distances, :func:`grasptrace.proximity.box_surface_distances`),
every box above the table plane, every pad face within 3 mm of the object.

Quality (§8): friction 0.5; the antipodal test for two contacts; the Ferrari–Canny ε of the
contacts' 8-sided friction-cone wrenches (torques over the bounding-sphere radius) from
scipy's ConvexHull, 0 when not force closure. Each pad contact is a patch [ours: rubber pads
deform into a patch of a few millimetres, a soft contact that resists twisting about the
closing axis, which two hard point contacts cannot]: its centroid and the patch's extremes
along x and z, at least ``RobotConfig.min_patch_half`` from the centroid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from grasptrace.contacts import ContactWeb, digit_of
from grasptrace.errors import ConfigError, GrasptraceError
from grasptrace.fingers import VirtualFingers
from grasptrace.proximity import box_surface_distances
from grasptrace.surface import OrientedPoints
from grasptrace.transforms import apply_transform, invert_transform

__all__ = [
    "GRIPPERS",
    "GripperSpec",
    "PadSpec",
    "PlanConfig",
    "RobotConfig",
    "RobotGrasp",
    "RobotGraspFailure",
    "RobotPlan",
    "antipodal",
    "contact_wrenches",
    "epsilon_from_wrenches",
    "ferrari_canny_epsilon",
    "gripper_boxes",
    "closing_axis_angle_deg",
    "robot_grasps",
    "robot_plan",
]


# --------------------------------------------------------------------------- grippers as data


@dataclass(frozen=True)
class PadSpec:
    """One finger pad: a box whose inner face lies on y = side · w / 2 in G.

    Attributes
    ----------
    size : (3,) tuple of float
        Box size along x, y, z of G, m.
    x : float
        x of the pad's centre in G, m.
    side : int
        +1: on the +y side (the thumb's side); -1: the opposing side.
    """

    size: tuple[float, float, float]
    x: float
    side: int


@dataclass(frozen=True)
class GripperSpec:
    """A gripper's geometry (analysis.md §8).

    Attributes
    ----------
    name : str
    pads : tuple of PadSpec
    palm_size : (3,) tuple of float
        Palm box size, m.
    palm_z : (2,) tuple of float
        z range of the palm box in G, m.
    max_opening : float
        Widest opening w, m.
    """

    name: str
    pads: tuple[PadSpec, ...]
    palm_size: tuple[float, float, float]
    palm_z: tuple[float, float]
    max_opening: float


_PALM = (0.080, 0.130, 0.060)
_PALM_Z = (-0.019 - 0.060, -0.019)

#: The two generic grippers of analysis.md §8 [ours].
GRIPPERS: dict[str, GripperSpec] = {
    "parallel_jaw": GripperSpec(
        "parallel_jaw",
        (PadSpec((0.022, 0.008, 0.038), 0.0, +1), PadSpec((0.022, 0.008, 0.038), 0.0, -1)),
        _PALM,
        _PALM_Z,
        0.085,
    ),
    "three_finger": GripperSpec(
        "three_finger",
        (
            PadSpec((0.020, 0.008, 0.035), 0.0, +1),
            PadSpec((0.020, 0.008, 0.035), +0.027, -1),
            PadSpec((0.020, 0.008, 0.035), -0.027, -1),
        ),
        _PALM,
        _PALM_Z,
        0.150,
    ),
}


def _box_layout(spec: GripperSpec, opening) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
    """Centres (..., k, 3) and half extents (k, 3) in G of the pads and the palm (palm last)."""
    w = np.asarray(opening, dtype=float)
    centres = []
    for pad in spec.pads:
        y = pad.side * (w / 2 + pad.size[1] / 2)
        centres.append(np.stack(np.broadcast_arrays(pad.x, y, 0.0), axis=-1))
    palm_c = np.array([0.0, 0.0, 0.5 * (spec.palm_z[0] + spec.palm_z[1])])
    centres.append(np.broadcast_to(palm_c, w.shape + (3,)))
    half = np.array(
        [[s / 2 for s in p.size] for p in spec.pads] + [[s / 2 for s in spec.palm_size]]
    )
    half[-1, 2] = 0.5 * (spec.palm_z[1] - spec.palm_z[0])
    labels = tuple(f"pad_{i}" for i in range(len(spec.pads))) + ("palm",)
    return np.stack(centres, axis=-2), half, labels


_CORNER_SIGNS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])


def gripper_boxes(grasp: RobotGrasp) -> tuple[np.ndarray, tuple[str, ...]]:
    """What a report draws: the corners of the grasp's pads and palm in the object frame.

    Parameters
    ----------
    grasp : RobotGrasp

    Returns
    -------
    corners : (k, 8, 3) float
        Corners of each box in O, m (corner j has signs (±x, ±y, ±z) in the order x slowest).
    labels : tuple of str
        ``pad_0`` … and ``palm`` (last).
    """
    spec = GRIPPERS[grasp.gripper]
    centres, half, labels = _box_layout(spec, grasp.opening_m)
    local = centres[:, None, :] + _CORNER_SIGNS[None] * half[:, None, :]
    return apply_transform(grasp.T_object_gripper, local.reshape(-1, 3)).reshape(-1, 8, 3), labels


# --------------------------------------------------------------------------- quality


def antipodal(p1, n1, p2, n2, *, friction: float) -> bool:
    """The antipodal test: the line between two contacts lies inside both friction cones.

    Parameters
    ----------
    p1, p2 : (3,) float
        Contact points, m.
    n1, n2 : (3,) float
        Outward unit normals of the object there.
    friction : float
        Coulomb friction coefficient (cone half-angle atan(friction)).

    Returns
    -------
    bool
        True when the force from each contact toward the other lies within its cone.
    """
    p1, n1, p2, n2 = (np.asarray(v, dtype=float) for v in (p1, n1, p2, n2))
    d = p2 - p1
    length = float(np.linalg.norm(d))
    if length == 0.0:
        return False
    d /= length
    cos_max = math.cos(math.atan(friction))
    # Contact 1 pushes toward contact 2 (along d), i.e. into the object: against its normal.
    c1 = float(d @ -n1) / max(float(np.linalg.norm(n1)), 1e-300)
    c2 = float(-d @ -n2) / max(float(np.linalg.norm(n2)), 1e-300)
    return c1 >= cos_max and c2 >= cos_max


def contact_wrenches(points, normals, centre, radius: float, *, friction: float,
                     edges: int = 8) -> np.ndarray:  # fmt: skip
    """Wrenches of the edges of the contacts' linearised friction cones.

    Parameters
    ----------
    points : (k, 3) float
        Contact points, m.
    normals : (k, 3) float
        Outward unit normals of the object at them (the force pushes along -normal).
    centre : (3,) float
        Point the torques are taken about (the bounding sphere's centre), m.
    radius : float
        Torques are divided by this (the bounding sphere's radius, m), so that forces and
        torques are comparable.
    friction : float
        Coulomb coefficient.
    edges : int
        Sides of each cone.

    Returns
    -------
    wrenches : (k · edges, 6) float
        Force (unit normal component) and torque / radius of each cone edge.
    """
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    n = np.asarray(normals, dtype=float).reshape(-1, 3)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    helper = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    t1 = np.cross(n, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(n, t1)
    a = 2 * np.pi * np.arange(edges) / edges
    f = (-n[:, None, :] + friction * (np.cos(a)[None, :, None] * t1[:, None, :]
                                      + np.sin(a)[None, :, None] * t2[:, None, :]))  # fmt: skip
    tau = np.cross(p[:, None, :] - np.asarray(centre, dtype=float), f) / radius
    return np.concatenate([f, tau], axis=-1).reshape(-1, 6)


def epsilon_from_wrenches(wrenches: np.ndarray) -> float:
    """Ferrari–Canny ε: the distance from the origin to the boundary of the wrenches' hull.

    Parameters
    ----------
    wrenches : (n, 6) float

    Returns
    -------
    float
        The least distance of the origin to a facet of the convex hull when the origin lies
        strictly inside it; 0 when it does not, or when the hull is flat (the wrenches span
        less than 6 dimensions: some wrench cannot be resisted).
    """
    w = np.asarray(wrenches, dtype=float)
    if w.shape[0] < 7 or np.linalg.matrix_rank(w, tol=1e-9) < 6:
        return 0.0
    try:
        hull = ConvexHull(w)
    except QhullError:
        return 0.0
    # equations: unit outward normal · x + offset <= 0 inside; origin distance = -offset.
    dist = -hull.equations[:, -1]
    return float(max(dist.min(), 0.0))


def ferrari_canny_epsilon(points, normals, centre, radius: float, *, friction: float,
                          edges: int = 8) -> float:  # fmt: skip
    """ε of contacts with friction cones (see :func:`contact_wrenches`)."""
    return epsilon_from_wrenches(
        contact_wrenches(points, normals, centre, radius, friction=friction, edges=edges)
    )


# --------------------------------------------------------------------------- config, results


@dataclass(frozen=True)
class RobotConfig:
    """Parameters of the robot grasps (analysis.md §8).

    Attributes
    ----------
    friction : float
        Coulomb friction coefficient [spec: 0.5].
    cone_edges : int
        Sides of the linearised friction cones [spec: 8].
    max_penetration : float
        Deepest an object point may lie inside a pad or the palm, m [spec: 1 mm].
    max_face_gap : float
        Farthest a pad face may stay from the object, m [spec: 3 mm].
    rotations_deg : tuple of float
        Rotations about the closing axis tried, degrees [ours: "a few degrees"; up to 30].
    backoffs : tuple of float
        Back-offs along the approach tried, m [ours: up to 16 mm, less than half a pad, so
        the object stays between the pads].
    min_patch_half : float
        Least half-size of a pad's contact patch, m [ours: 2 mm, a rubber pad's contact].
    patch_band : float
        Object points within this of a pad's face (beyond its gap) form its patch, m [ours].
    """

    friction: float = 0.5
    cone_edges: int = 8
    max_penetration: float = 0.001
    max_face_gap: float = 0.003
    rotations_deg: tuple[float, ...] = (0.0, 5.0, -5.0, 10.0, -10.0, 15.0, -15.0, 20.0, -20.0,
                                        30.0, -30.0)  # fmt: skip
    backoffs: tuple[float, ...] = (0.0, 0.004, 0.008, 0.012, 0.016)
    min_patch_half: float = 0.002
    patch_band: float = 0.001

    def __post_init__(self) -> None:
        for name in ("friction", "max_penetration", "max_face_gap", "min_patch_half",
                     "patch_band"):  # fmt: skip
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"RobotConfig.{name}: expected a finite value >= 0, found {v!r}")
        if self.cone_edges < 3:
            raise ConfigError(f"RobotConfig.cone_edges: expected >= 3, found {self.cone_edges}")
        if not self.rotations_deg or not self.backoffs:
            raise ConfigError("RobotConfig.rotations_deg and backoffs must not be empty")


def _vec(v) -> list[float]:
    return [float(x) for x in np.asarray(v, dtype=float).reshape(-1)]


@dataclass(frozen=True)
class RobotGrasp:
    """A robot grasp made for one gripper (analysis.md §8, "Output").

    Attributes
    ----------
    gripper : str
    T_object_gripper : (4, 4) float
        Pose of G in the object model's frame O.
    opening_m : float
        Opening w, m.
    contacts_object : (k, 3) float
        Pad contact points (their patches' centroids) in O, m; one per pad.
    normals_object : (k, 3) float
        Outward object normals at them.
    closing_axis_object : (3,) float
        +y of G in O.
    approach_object : (3,) float
        +z of G in O.
    force_closure : bool
    epsilon : float
        Ferrari–Canny ε (0 when not force closure).
    from_virtual_fingers : tuple of two tuples of str
        Members of the +y side (the thumb's) and of the opposing side (empty when the grasp
        had one virtual finger: the closing axis then is its force direction).
    adjustment : dict
        ``rotation_deg`` about the closing axis, ``shift_m`` along it (from the contacts'
        middle to the pads' middle), ``backoff_m`` along -approach.
    penetration_m : float
        Deepest object point inside a pad or the palm, m (>= 0).
    table_clearance_m : float or None
        Least height of a box corner above the table plane, m (None without a table).
    face_gaps_m : (k,) float
        Gap between each pad face and the object, m.
    warnings : tuple of str
    """

    gripper: str
    T_object_gripper: np.ndarray
    opening_m: float
    contacts_object: np.ndarray
    normals_object: np.ndarray
    closing_axis_object: np.ndarray
    approach_object: np.ndarray
    force_closure: bool
    epsilon: float
    from_virtual_fingers: tuple[tuple[str, ...], tuple[str, ...]]
    adjustment: dict
    penetration_m: float
    table_clearance_m: float | None
    face_gaps_m: np.ndarray
    warnings: tuple[str, ...] = ()

    made = True

    def to_json(self) -> dict:
        """The task.json ``robot_grasps`` entry (plain Python types)."""
        return {
            "gripper": self.gripper,
            "made": True,
            "T_object_gripper": [_vec(row) for row in self.T_object_gripper],
            "opening_m": float(self.opening_m),
            "contacts_object": [_vec(p) for p in self.contacts_object],
            "normals_object": [_vec(n) for n in self.normals_object],
            "closing_axis_object": _vec(self.closing_axis_object),
            "approach_object": _vec(self.approach_object),
            "force_closure": bool(self.force_closure),
            "epsilon": float(self.epsilon),
            "from_virtual_fingers": [list(s) for s in self.from_virtual_fingers],
            "adjustment": {k: float(v) for k, v in self.adjustment.items()},
            "penetration_m": float(self.penetration_m),
            "table_clearance_m": None
            if self.table_clearance_m is None
            else float(self.table_clearance_m),
            "face_gaps_m": _vec(self.face_gaps_m),
            "warnings": list(self.warnings),
        }


@dataclass(frozen=True)
class RobotGraspFailure:
    """A robot grasp that cannot be made, and why (never an invented one)."""

    gripper: str
    reason: str
    warnings: tuple[str, ...] = ()

    made = False

    def to_json(self) -> dict:
        return {"gripper": self.gripper, "made": False, "reason": self.reason,
                "warnings": list(self.warnings)}  # fmt: skip


# --------------------------------------------------------------------------- mapping


def _unit(v: np.ndarray) -> np.ndarray | None:
    n = float(np.linalg.norm(v))
    return None if n < 1e-9 else v / n


def _sides(web: ContactWeb, fingers: VirtualFingers, palm_touches: bool):
    """The two sides' members and contact points (W), per §8's mapping.

    Returns (members_plus, members_minus, points_plus, points_minus or None, notes).
    """
    groups = [tuple(g.members) for g in fingers.groups]
    notes: list[str] = []
    thumb = next((g for g in groups if "thumb" in g), None)
    palm = next((g for g in groups if g == ("palm",)), None)
    if thumb is not None:
        plus = thumb + (("palm",) if palm is not None and palm_touches else ())
    elif palm is not None:
        plus = palm
    else:
        plus = None
    rest = [g for g in groups if plus is None or not set(g) <= set(plus)]
    if plus is None:
        rest.sort(key=len, reverse=True)
        plus, rest = (rest[0], rest[1:]) if rest else (None, [])
    if not rest and plus is not None and palm is not None and thumb is not None and len(plus) > 1:
        # The thumb's virtual finger and the palm make everything: the palm opposes the rest.
        rest = [tuple(u for u in plus if u != "palm")]
        plus = ("palm",)
    minus = max(rest, key=len) if rest else ()

    def points(members):
        return np.array([c.position for c in web.contacts
                         if (digit_of(c.segment) or "palm") in members]).reshape(-1, 3)  # fmt: skip

    p_plus = points(plus) if plus is not None else np.zeros((0, 3))
    p_minus = points(minus) if minus else None
    return plus or (), minus, p_plus, p_minus, notes


@dataclass(frozen=True)
class _Frame:
    R_O_G0: np.ndarray  # (3, 3) before the adjustment
    origin_O: np.ndarray  # contacts' middle in O
    sides: tuple[tuple[str, ...], tuple[str, ...]]
    warnings: tuple[str, ...]


def _initial_frame(label_id, web, fingers, T_W_O, approach_W, table_plane):
    """The mapped gripper frame in O, or a reason it cannot be had."""
    palm_touches = any(c.segment == "palm" for c in web.contacts)
    plus, minus, p_plus, p_minus, notes = _sides(web, fingers, palm_touches)
    warn = list(notes)
    if p_plus.shape[0] == 0:
        return f"no virtual finger touches the object (grasp {label_id!r})"
    c_plus = p_plus.mean(axis=0)
    if p_minus is not None and p_minus.shape[0]:
        y = _unit(c_plus - p_minus.mean(axis=0))
        middle = 0.5 * (c_plus + p_minus.mean(axis=0))
        if y is None:
            return "the two sides' contacts coincide: no closing axis"
    else:
        # [ours] One virtual finger (a hook): the gripper squeezes along the direction it
        # pushed, across the object.
        g = next(g for g in fingers.groups if tuple(g.members) == tuple(plus))
        y = _unit(-np.asarray(g.direction, dtype=float))
        middle = c_plus
        if y is None:
            return "a single virtual finger with no force direction: no closing axis"
        warn.append(
            f"one virtual finger ({', '.join(plus)}): the closing axis is its force direction"
        )
    if approach_W is None:
        approach_W = (-np.asarray(table_plane.normal) if table_plane is not None
                      else np.array([0.0, 0.0, -1.0]))  # fmt: skip
        warn.append("no palm normal given: the approach is from above")
    a = np.asarray(approach_W, dtype=float)
    z = _unit(a - (a @ y) * y)
    if z is None:
        # The palm faces along the closing axis: approach from above instead.
        a = np.array([0.0, 0.0, -1.0]) if table_plane is None else -np.asarray(table_plane.normal)
        z = _unit(a - (a @ y) * y)
        warn.append("the palm normal lies along the closing axis: the approach is from above")
        if z is None:
            z = _unit(np.cross(y, [1.0, 0.0, 0.0])) or _unit(np.cross(y, [0.0, 1.0, 0.0]))
    x = np.cross(y, z)
    T_O_W = invert_transform(T_W_O)
    R_O_G0 = T_O_W[:3, :3] @ np.column_stack([x, y, z])
    return _Frame(R_O_G0, apply_transform(T_O_W, middle[None])[0], (tuple(plus), tuple(minus)),
                  tuple(warn))  # fmt: skip


def _rot_y(theta: np.ndarray) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    R = np.zeros(theta.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 2], R[..., 1, 1], R[..., 2, 0], R[..., 2, 2] = c, s, 1.0, -s, c
    return R


def _make_one(spec: GripperSpec, frame: _Frame, model: OrientedPoints, T_W_O, table_plane,
              config: RobotConfig):  # fmt: skip
    """Adjust the mapped frame for one gripper: RobotGrasp or RobotGraspFailure."""
    P = np.asarray(model.points, dtype=float)
    N = np.asarray(model.normals, dtype=float)
    th = np.radians(np.asarray(config.rotations_deg, dtype=float))
    bo = np.asarray(config.backoffs, dtype=float)
    TH, BO = (a.ravel() for a in np.meshgrid(th, bo, indexing="ij"))
    # The least change first: rotation in 5-degree units weighs like back-off in 4-mm units.
    order = np.argsort(np.abs(np.degrees(TH)) / 5.0 + BO / 0.004, kind="stable")
    TH, BO = TH[order], BO[order]
    R = frame.R_O_G0 @ _rot_y(TH)  # (C, 3, 3) R_O_G per candidate
    origin = frame.origin_O - BO[:, None] * R[:, :, 2]  # back off along -z
    local = np.einsum("cji,cmj->cmi", R, P[None] - origin[:, None, :])  # (C, m, 3) in G
    side = np.array([p.side for p in spec.pads])
    hx = np.array([p.size[0] / 2 for p in spec.pads])
    hz = np.array([p.size[2] / 2 for p in spec.pads])
    px = np.array([p.x for p in spec.pads])
    foot = (np.abs(local[:, None, :, 0] - px[None, :, None]) <= hx[None, :, None]) & (
        np.abs(local[:, None, :, 2]) <= hz[None, :, None]
    )  # (C, k, m)
    y = local[:, None, :, 1]
    extreme = np.where(side[None, :, None] > 0, np.where(foot, y, -np.inf).max(axis=2)[..., None],
                       np.where(foot, y, np.inf).min(axis=2)[..., None])[..., 0]  # fmt: skip
    has = foot.any(axis=2)  # (C, k)
    plus_pads, minus_pads = side > 0, side < 0
    y_plus = np.where(has[:, plus_pads], extreme[:, plus_pads], -np.inf).max(axis=1)
    y_minus = np.where(has[:, minus_pads], extreme[:, minus_pads], np.inf).min(axis=1)
    closable = np.isfinite(y_plus) & np.isfinite(y_minus) & (y_plus >= y_minus)
    w = np.where(closable, y_plus - y_minus, np.nan)
    shift = np.where(closable, 0.5 * (y_plus + y_minus), 0.0)
    fits = closable & (w <= spec.max_opening)
    # Face gaps: each pad's face (at side·w/2 after the shift) to its nearest footprint point.
    gaps = np.where(has, side[None] * (0.5 * (y_plus + y_minus))[:, None] + 0.5 * w[:, None]
                    - side[None] * extreme, np.inf)  # fmt: skip
    gaps = np.where(closable[:, None], np.abs(gaps), np.inf)
    origin = origin + shift[:, None] * R[:, :, 1]
    reasons: list[str] = []
    if not closable.any():
        return RobotGraspFailure(spec.name, "the object does not lie between the pads on both"
                                 " sides at any adjusted pose", frame.warnings)  # fmt: skip
    if not fits.any():
        return RobotGraspFailure(
            spec.name,
            f"the object is {np.nanmin(w) * 1000:.0f} mm wide along the closing axis at the"
            f" contacts; the gripper opens {spec.max_opening * 1000:.0f} mm at most",
            frame.warnings,
        )
    idx = np.flatnonzero(fits)
    centres_G, half, _ = _box_layout(spec, w[idx])  # (c, k+1, 3)
    Rc = R[idx]
    centres_O = origin[idx, None, :] + np.einsum("cij,ckj->cki", Rc, centres_G)
    Rb = np.broadcast_to(Rc[:, None], centres_O.shape + (3,))
    hb = np.broadcast_to(half, centres_O.shape)
    d = box_surface_distances(P, Rb, centres_O, hb)  # (c, k+1, m)
    pen = np.maximum(-d.min(axis=(1, 2)), 0.0)
    if table_plane is not None:
        corners = centres_O[:, :, None, :] + np.einsum(
            "cij,knj->ckni", Rc, _CORNER_SIGNS[None] * half[:, None, :]
        )
        corners_W = apply_transform(T_W_O, corners.reshape(-1, 3)).reshape(corners.shape)
        clearance = table_plane.heights(corners_W).min(axis=(1, 2))
    else:
        clearance = np.full(idx.size, np.inf)
    ok_pen = pen <= config.max_penetration
    ok_table = clearance >= 0.0
    ok_gap = gaps[idx].max(axis=1) <= config.max_face_gap
    ok = ok_pen & ok_table & ok_gap
    if not ok.any():
        parts = [f"least penetration {pen.min() * 1000:.1f} mm (at most"
                 f" {config.max_penetration * 1000:.0f} mm)"]  # fmt: skip
        if table_plane is not None:
            parts.append(f"highest table clearance {clearance.max() * 1000:.1f} mm")
        parts.append(f"least largest face gap {gaps[idx].max(axis=1).min() * 1000:.1f} mm"
                     f" (at most {config.max_face_gap * 1000:.0f} mm)")  # fmt: skip
        reasons.append(
            f"no adjustment within ±{max(abs(v) for v in config.rotations_deg):.0f}° about and"
            f" {max(config.backoffs) * 1000:.0f} mm back from the mapped pose passes: "
            + ", ".join(parts)
            + f"; {int(ok_pen.sum())} of {idx.size} candidates pass the penetration check,"
            f" {int(ok_table.sum())} the table, {int(ok_gap.sum())} the face gaps"
        )
        return RobotGraspFailure(spec.name, reasons[0], frame.warnings)
    j = int(np.flatnonzero(ok)[0])  # the least change (candidates are in that order)
    c = int(idx[j])
    Rg, og, wg = R[c], origin[c], float(w[c])
    T_O_G = np.eye(4)
    T_O_G[:3, :3], T_O_G[:3, 3] = Rg, og
    # Contact patches: footprint points within the gap plus the band of each pad's face.
    lg = local[c] - np.array([0.0, shift[c], 0.0])
    pts, nrm, patch_pts, patch_nrm = [], [], [], []
    for k, pad in enumerate(spec.pads):
        depth = pad.side * lg[:, 1] - wg / 2  # <= 0 between the pads
        sel = foot[c, k] & (depth >= -(gaps[c, k] + config.patch_band))
        q = lg[sel]
        n_mean = _unit(N[sel].mean(axis=0)) if sel.any() else None
        if n_mean is None:
            n_mean = -pad.side * Rg[:, 1]
        centroid = q.mean(axis=0)
        ext = np.maximum(0.5 * np.ptp(q, axis=0), config.min_patch_half)
        ring = centroid + np.array([[ext[0], 0, 0], [-ext[0], 0, 0], [0, 0, ext[2]],
                                    [0, 0, -ext[2]]])  # fmt: skip
        pts.append(centroid @ Rg.T + og)
        nrm.append(n_mean)
        patch_pts.append(ring @ Rg.T + og)
        patch_nrm.append(np.repeat(n_mean[None], 4, axis=0))
    pts, nrm = np.array(pts), np.array(nrm)
    lo, hi = P.min(axis=0), P.max(axis=0)
    centre = 0.5 * (lo + hi)
    radius = float(np.linalg.norm(P - centre, axis=1).max())
    eps = ferrari_canny_epsilon(np.concatenate(patch_pts), np.concatenate(patch_nrm), centre,
                                radius, friction=config.friction,
                                edges=config.cone_edges)  # fmt: skip
    if len(spec.pads) == 2:
        closure = antipodal(pts[0], nrm[0], pts[1], nrm[1], friction=config.friction)
    else:
        closure = eps > 0.0
    warn = list(frame.warnings)
    if not closure:
        eps = 0.0
        warn.append(f"{spec.name}: not force closure at friction {config.friction:g}")
    return RobotGrasp(
        gripper=spec.name,
        T_object_gripper=T_O_G,
        opening_m=wg,
        contacts_object=pts,
        normals_object=nrm,
        closing_axis_object=Rg[:, 1].copy(),
        approach_object=Rg[:, 2].copy(),
        force_closure=bool(closure),
        epsilon=float(eps),
        from_virtual_fingers=frame.sides,
        adjustment={
            "rotation_deg": float(np.degrees(TH[c])),
            "shift_m": float(shift[c]),
            "backoff_m": float(BO[c]),
        },  # fmt: skip
        penetration_m=float(pen[j]),
        table_clearance_m=None if table_plane is None else float(clearance[j]),
        face_gaps_m=gaps[c].copy(),
        warnings=tuple(warn),
    )


def robot_grasps(label, web: ContactWeb, fingers: VirtualFingers, model: OrientedPoints,
                 T_W_O: np.ndarray, table_plane=None, *,
                 grippers: tuple[str, ...] = ("parallel_jaw", "three_finger"),
                 approach_W: np.ndarray | None = None,
                 config: RobotConfig | None = None):  # fmt: skip
    """Robot grasps mapped from the human grasp (analysis.md §8), one per gripper.

    Parameters
    ----------
    label : GraspLabel or str
        The grasp's taxonomy label (or its id).
    web : ContactWeb
        Contact web at the re-oriented grasp, world frame.
    fingers : VirtualFingers
        The grasp's virtual fingers.
    model : OrientedPoints
        The object's oriented surface points in its model frame O.
    T_W_O : (4, 4) float
        The object's pose in the world at the grasp.
    table_plane : TablePlane, optional
        Boxes must stay above it (no check without it).
    grippers : tuple of str
        Names of :data:`GRIPPERS`.
    approach_W : (3,) float, optional
        The palm's normal (the direction the hand came from, pointing into the palm's face),
        world frame. Default: from above, with a warning.
    config : RobotConfig, optional

    Returns
    -------
    tuple of RobotGrasp or RobotGraspFailure
        One per gripper, in the order of ``grippers``.
    """
    config = config or RobotConfig()
    label_id = getattr(label, "id", label)
    for g in grippers:
        if g not in GRIPPERS:
            raise GrasptraceError(f"unknown gripper {g!r}: expected one of {', '.join(GRIPPERS)}")
    if label_id == "none" or not web.contacts:
        return tuple(RobotGraspFailure(g, "the hand does not touch the object (grasp 'none')")
                     for g in grippers)  # fmt: skip
    if not fingers.groups:
        return tuple(RobotGraspFailure(g, "the grasp has no virtual fingers") for g in grippers)
    frame = _initial_frame(label_id, web, fingers, np.asarray(T_W_O, float), approach_W,
                           table_plane)  # fmt: skip
    if isinstance(frame, str):
        return tuple(RobotGraspFailure(g, frame) for g in grippers)
    return tuple(_make_one(GRIPPERS[g], frame, model, T_W_O, table_plane, config)
                 for g in grippers)  # fmt: skip


# --------------------------------------------------------------------------- the plan


@dataclass(frozen=True)
class PlanConfig:
    """Timing and offsets of the robot plan (analysis.md §8).

    Attributes
    ----------
    pregrasp_back : float
        Pre-grasp and retreat stand this far back along the approach, m [spec: 10 cm].
    pregrasp_lead : float
        The pre-grasp waypoint comes this long before the grasp, s [ours].
    retreat_after : float
        The retreat comes this long after the place, s [ours].
    lift_height : float
        The lift waypoint is the first sample of the object's trajectory at least this far
        from its start, m [ours].
    transport_rate_hz : float
        Transport waypoints are the trajectory's samples, thinned to at most this rate
        [ours: a robot's controller interpolates between them].
    open_margin : float
        At pre-grasp and retreat the gripper opens this much wider than the grasp's opening
        (up to its maximum), m [ours].
    """

    pregrasp_back: float = 0.10
    pregrasp_lead: float = 1.0
    retreat_after: float = 1.0
    lift_height: float = 0.02
    transport_rate_hz: float = 20.0
    open_margin: float = 0.02


@dataclass(frozen=True)
class RobotPlan:
    """Timed world-frame waypoints of the gripper for one subtask.

    Attributes
    ----------
    names : tuple of str
        ``pregrasp``, ``grasp``, ``lift``, ``transport`` (repeated), ``place``, ``retreat``.
    t : (k,) float
        Times, s, on the recording's clock (non-decreasing).
    T_W_G : (k, 4, 4) float
        Gripper poses in the world.
    opening : (k,) float
        Openings, m.
    """

    names: tuple[str, ...]
    t: np.ndarray
    T_W_G: np.ndarray
    opening: np.ndarray

    def waypoints_json(self) -> list[dict]:
        """Waypoints with positions and quaternions x, y, z, w (the robotics convention)."""
        from scipy.spatial.transform import Rotation

        q = Rotation.from_matrix(self.T_W_G[:, :3, :3]).as_quat()  # x, y, z, w
        return [
            {"name": n, "t": float(t), "position": _vec(T[:3, 3]), "quaternion_xyzw": _vec(qi),
             "opening_m": float(o)}
            for n, t, T, qi, o in zip(self.names, self.t, self.T_W_G, q, self.opening, strict=True)
        ]  # fmt: skip


def robot_plan(T_object_gripper: np.ndarray, opening: float, t: np.ndarray,
               T_W_Os: np.ndarray, T_W_O_after: np.ndarray, *, gripper: str = "parallel_jaw",
               config: PlanConfig | None = None) -> RobotPlan:  # fmt: skip
    """The gripper's waypoints for one subtask (analysis.md §8, "A plan for a robot").

    Parameters
    ----------
    T_object_gripper : (4, 4) float
        The robot grasp, G in O.
    opening : float
        The grasp's opening, m.
    t : (n,) float
        Times of the object's trajectory from the grasp to the release, s (n >= 1).
    T_W_Os : (n, 4, 4) float
        The object's poses then (the first is its pose before the task, at the grasp).
    T_W_O_after : (4, 4) float
        The object's pose after the task (where it is placed).
    gripper : str
        Gripper name (for the opening at pre-grasp and retreat).
    config : PlanConfig, optional

    Returns
    -------
    RobotPlan
        pre-grasp (back along the approach, open), grasp, lift, transport (the trajectory
        composed with ``T_object_gripper``), place (the pose after the task), retreat.
    """
    config = config or PlanConfig()
    t = np.asarray(t, dtype=float).reshape(-1)
    T_W_Os = np.asarray(T_W_Os, dtype=float).reshape(-1, 4, 4)
    if t.size == 0 or t.size != T_W_Os.shape[0]:
        raise GrasptraceError(
            f"robot_plan needs one object pose per time, found {t.size} times and"
            f" {T_W_Os.shape[0]} poses"
        )
    if not (np.isfinite(t).all() and np.isfinite(T_W_Os).all()):
        raise GrasptraceError("robot_plan: the object trajectory holds a non-finite value")
    T_OG = np.asarray(T_object_gripper, dtype=float)
    back = np.eye(4)
    back[2, 3] = -config.pregrasp_back
    wide = min(opening + config.open_margin, GRIPPERS[gripper].max_opening)
    T_W_Gs = T_W_Os @ T_OG
    moved = np.linalg.norm(T_W_Os[:, :3, 3] - T_W_Os[0, :3, 3], axis=1)
    lift = int(np.argmax(moved >= config.lift_height)) if (moved >= config.lift_height).any() \
        else 0  # fmt: skip
    names = ["pregrasp", "grasp"]
    ts = [t[0] - config.pregrasp_lead, t[0]]
    Ts = [T_W_Gs[0] @ back, T_W_Gs[0]]
    ws = [wide, opening]
    if lift > 0:
        names.append("lift")
        ts.append(t[lift])
        Ts.append(T_W_Gs[lift])
        ws.append(opening)
        # Transport: the later samples, thinned to the rate (the last one always kept).
        rest = np.arange(lift + 1, t.size)
        if rest.size:
            keep, last = [], t[lift]
            for i in rest:  # a short loop over a subtask's kept samples, not a hot path
                if t[i] - last >= 1.0 / config.transport_rate_hz - 1e-12 or i == t.size - 1:
                    keep.append(i)
                    last = t[i]
            names += ["transport"] * len(keep)
            ts += [t[i] for i in keep]
            Ts += [T_W_Gs[i] for i in keep]
            ws += [opening] * len(keep)
    T_place = np.asarray(T_W_O_after, dtype=float) @ T_OG
    names += ["place", "retreat"]
    ts += [t[-1], t[-1] + config.retreat_after]
    Ts += [T_place, T_place @ back]
    ws += [opening, wide]
    return RobotPlan(tuple(names), np.array(ts), np.array(Ts), np.array(ws))


def world_frame_grasp(grasp: RobotGrasp, T_W_O: np.ndarray) -> np.ndarray:
    """The grasp's pose in the world, (4, 4), for an object pose T_W_O."""
    return np.asarray(T_W_O, dtype=float) @ grasp.T_object_gripper


def closing_axis_angle_deg(a_object: np.ndarray, b_object: np.ndarray) -> float:
    """Angle between two closing axes, degrees, regardless of sign (the pads swap)."""
    a, b = np.asarray(a_object, float), np.asarray(b_object, float)
    c = abs(float(a @ b)) / max(float(np.linalg.norm(a) * np.linalg.norm(b)), 1e-300)
    return float(np.degrees(np.arccos(min(c, 1.0))))
