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
the palm (exact point-to-box depths,
:func:`grasptrace.proximity.aligned_box_penetration_depths`), every box above the table
plane, every pad face within 3 mm of the object.

Quality (§8): friction 0.5; the antipodal test for two contacts; the Ferrari–Canny ε of the
contacts' 8-sided friction-cone wrenches (torques over the bounding-sphere radius) from
scipy's ConvexHull, 0 when not force closure. A pad's contact is the patch of object points
on its face: the contact point is the patch's centroid. Its normal is the pad face's normal
when the pad's face rests on the object (an edge, a vertex, a curved surface or a parallel
face touching it: the pad's face is their shared tangent plane), and the object's own (the
patch's mean normal) only when the pad's edge presses into a slanted face that rises on
beyond the footprint (:func:`_contact_normals`) [contact mechanics of a flat face on a body;
the sampled normals beside an edge belong to the faces meeting there, not to the contact].
For ε with two pads each patch counts as its two ends along its longer extent on the face, at
least ``RobotConfig.min_patch_half`` from the centroid [ours: rubber pads deform into a patch
of a few millimetres, a soft contact that resists twisting about the closing axis, which two
hard point contacts cannot]; with three pads the centroids are point contacts (three
non-collinear contacts with friction need no twist resistance).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, QhullError

from grasptrace.contacts import ContactWeb, digit_of
from grasptrace.errors import ConfigError, GrasptraceError
from grasptrace.fingers import VirtualFingers
from grasptrace.friction import cone_edges
from grasptrace.proximity import aligned_box_penetration_depths, box_surface_distances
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
    "flat_pads_pair",
    "contact_wrenches",
    "epsilon_from_wrenches",
    "ferrari_canny_epsilon",
    "gripper_box_frames",
    "gripper_boxes",
    "closing_axis_angle_deg",
    "robot_grasps",
    "robot_grasps_from_hand",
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


#: Distances of the origin to the wrench hull's facets below this are rounding, not a margin
#: (the wrenches are of order 1; Qhull works to about 1e-15 of that).
_HULL_TOL = 1e-9

#: A point higher than the pad's stopping point by less than this is level with it (rounding
#: of the sampled surface's coordinates, m).
_RISE_TOL = 1e-6

#: Candidates per block of the search's first phase (a speed setting, not an answer: phase 2
#: sees the same chunks in the same order whatever the block).
_PHASE1_BLOCK = 36

_CORNER_SIGNS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])


def gripper_box_frames(grasp: RobotGrasp) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The grasp's pads and palm as oriented boxes in the object frame.

    Returns
    -------
    R_O_B : (k, 3, 3) float
        Each box's axes in O (all G's axes).
    centres_O : (k, 3) float
        Box centres in O, m.
    half_extents : (k, 3) float
        m; pads first, the palm last (as :func:`gripper_boxes`).
    """
    spec = GRIPPERS[grasp.gripper]
    centres, half, _ = _box_layout(spec, grasp.opening_m)
    T = np.asarray(grasp.T_object_gripper, dtype=float)
    R = np.broadcast_to(T[:3, :3], (half.shape[0], 3, 3)).copy()
    return R, apply_transform(T, centres), half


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
    return gripper_box_corners(grasp.gripper, grasp.opening_m, grasp.T_object_gripper)


def gripper_box_corners(
    gripper: str, opening_m: float, T_object_gripper: np.ndarray
) -> tuple[np.ndarray, tuple[str, ...]]:
    """:func:`gripper_boxes` from a grasp's plain fields (as task.json holds them).

    Parameters
    ----------
    gripper : str
        A key of :data:`GRIPPERS`.
    opening_m : float
    T_object_gripper : (4, 4) float

    Returns
    -------
    corners : (k, 8, 3) float
    labels : tuple of str
    """
    spec = GRIPPERS[gripper]
    centres, half, labels = _box_layout(spec, opening_m)
    local = centres[:, None, :] + _CORNER_SIGNS[None] * half[:, None, :]
    T = np.asarray(T_object_gripper, dtype=float)
    return apply_transform(T, local.reshape(-1, 3)).reshape(-1, 8, 3), labels


# --------------------------------------------------------------------------- quality


def antipodal(p1, n1, p2, n2, *, friction: float):
    """The antipodal test: the line between two contacts lies inside both friction cones.

    Parameters
    ----------
    p1, p2 : (..., 3) float
        Contact points, m (batches broadcast).
    n1, n2 : (..., 3) float
        Outward normals of the object there (need not be unit).
    friction : float
        Coulomb friction coefficient (cone half-angle atan(friction)).

    Returns
    -------
    bool or (...) bool ndarray
        True where the force from each contact toward the other lies within its cone
        (False for coincident contacts or zero normals).
    """
    p1, n1, p2, n2 = (np.asarray(v, dtype=float) for v in (p1, n1, p2, n2))
    d = p2 - p1
    length = np.linalg.norm(d, axis=-1)
    l1, l2 = np.linalg.norm(n1, axis=-1), np.linalg.norm(n2, axis=-1)
    ok = (length > 0) & (l1 > 0) & (l2 > 0)
    cos_max = math.cos(math.atan(friction))
    # Contact 1 pushes toward contact 2 (along d), into the object: against its normal n1;
    # contact 2 pushes along -d, against n2.
    c1 = np.sum(d * -n1, axis=-1) / np.where(ok, length * l1, 1.0)
    c2 = np.sum(d * n2, axis=-1) / np.where(ok, length * l2, 1.0)
    out = ok & (c1 >= cos_max) & (c2 >= cos_max)
    return bool(out) if out.ndim == 0 else out


_OCTAGON = np.array([[math.cos(a), math.sin(a)] for a in np.arange(8) * math.pi / 4])
# the octagon's edge normals (up to sign) and its support along each
_OCTAGON_AXES = np.array([[math.cos(a), math.sin(a)] for a in (np.arange(4) + 0.5) * math.pi / 4])


@functools.lru_cache(maxsize=64)
def _pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    return np.triu_indices(n, 1)


def _segment_normals(q: np.ndarray) -> np.ndarray:
    """Unit normals of every segment between two of the 2-D points ``q`` (n, 2)."""
    i, j = _pairs(q.shape[0])
    d = q[j] - q[i]
    length = np.hypot(d[:, 0], d[:, 1])
    keep = length > 1e-12
    return np.column_stack([-d[keep, 1], d[keep, 0]]) / length[keep, None]


def flat_pads_pair(q1, q2, reach: float):
    """Two points, one in each of two flat contact patches, within ``reach`` of each other.

    Two parallel pads squeezing an object touch it over patches, and each pad's force may act
    anywhere in its patch's convex hull (the pad is rigid and flat). The line between a point
    of each is inside both friction cones exactly when the two points lie within
    ``friction · opening`` of each other across the pads' plane: that is ``reach``. So the
    pads hold (the antipodal test with patches) when the patches' hulls come that close.

    The disc of radius ``reach`` is taken as its inscribed octagon (conservative by at most
    8 %): a separating-axis test over every segment normal of the two point sets and the
    octagon's edge normals says whether the hulls come that close, and a small linear
    programme then gives the nearest pair (the least octagon gauge of their difference).

    Parameters
    ----------
    q1, q2 : (n1, 2), (n2, 2) float
        The patches' points in the pads' plane, m.
    reach : float
        Largest distance between the two points, m.

    Returns
    -------
    (p1, p2) : two (2,) float arrays, or None
        Points of the two hulls at most ``reach`` apart; None when there are none (or a
        patch is empty).
    """
    q1, q2 = np.asarray(q1, dtype=float).reshape(-1, 2), np.asarray(q2, dtype=float).reshape(-1, 2)
    if not _patches_within(q1, q2, reach):
        return None
    p1, p2 = _nearest_pair(q1, q2)
    return (p1, p2) if np.linalg.norm(p2 - p1) <= reach * (1 + 1e-9) else None


def _patches_within(q1: np.ndarray, q2: np.ndarray, reach: float) -> bool:
    """Whether the hulls of ``q1`` and ``q2`` (n, 2) come within the octagon of ``reach``."""
    if q1.shape[0] == 0 or q2.shape[0] == 0 or not reach > 0:
        return False
    # the bounding boxes first (their axes are two of the octagon's vertex directions)
    lo1, hi1, lo2, hi2 = q1.min(axis=0), q1.max(axis=0), q2.min(axis=0), q2.max(axis=0)
    if np.any((hi1 < lo2 - reach) | (hi2 < lo1 - reach)):
        return False
    axes = np.concatenate([_segment_normals(q1), _segment_normals(q2), _OCTAGON_AXES])
    a, b = q1 @ axes.T, q2 @ axes.T  # (n, axes)
    h = reach * np.abs(_OCTAGON @ axes.T).max(axis=0)  # the octagon's support (symmetric)
    return not np.any((a.max(axis=0) < b.min(axis=0) - h) | (b.max(axis=0) + h < a.min(axis=0)))


def _nearest_pair(q1: np.ndarray, q2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points of the hulls of ``q1`` and ``q2`` (n, 2) whose difference has the least
    octagon gauge (a linear programme)."""
    n1, n2 = q1.shape[0], q2.shape[0]
    # x = [lambda (n1), nu (n2), kappa (8)] >= 0; sum lambda = sum nu = 1;
    # q2' nu - q1' lambda - octagon' kappa = 0; minimise sum kappa (the difference's gauge).
    A_eq = np.zeros((4, n1 + n2 + 8))
    A_eq[0, :n1], A_eq[1, n1 : n1 + n2] = 1.0, 1.0
    A_eq[2:, :n1], A_eq[2:, n1 : n1 + n2], A_eq[2:, n1 + n2 :] = -q1.T, q2.T, -_OCTAGON.T
    cost = np.concatenate([np.zeros(n1 + n2), np.ones(8)])
    res = linprog(cost, A_eq=A_eq, b_eq=[1.0, 1.0, 0.0, 0.0], bounds=(0, None),
                  method="highs")  # fmt: skip
    if res.status != 0:
        raise GrasptraceError(f"flat_pads_pair: the linear programme failed ({res.message})")
    lam, nu = res.x[:n1], res.x[n1 : n1 + n2]
    return lam @ q1 / lam.sum(), nu @ q2 / nu.sum()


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
    f = cone_edges(normals, friction=friction, edges=edges)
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
        strictly inside it (by more than rounding, 1e-9); 0 when it does not, or when the
        hull is flat (the wrenches span less than 6 dimensions: some wrench cannot be
        resisted).
    """
    w = np.asarray(wrenches, dtype=float)
    if w.shape[0] < 7 or np.linalg.matrix_rank(w, tol=1e-9) < 6:
        return 0.0
    try:
        # Joggled input (Qhull's "QJ", a fixed seed: the same answer every run): ε within
        # 5.2e-10 of exact merging's on 377 hulls of the development suites (below
        # _HULL_TOL), in about half the time; these sets are degenerate (a patch's two ends
        # share their cone) and exact merging is slow on them.
        hull = ConvexHull(w, qhull_options="QJ")
    except QhullError:
        return 0.0
    # equations: unit outward normal · x + offset <= 0 inside; origin distance = -offset.
    dist = float((-hull.equations[:, -1]).min())
    # An origin on the hull's boundary to rounding (a facet through it) is not inside: a
    # wrench along that facet's normal cannot be resisted.
    return dist if dist > _HULL_TOL else 0.0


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
        Back-offs along the approach tried, m [ours: up to 18 mm, just under half a 38-mm
        pad, so the pads still reach past the contacts' middle (the object's widest part
        when squeezed across it); a cylinder 70 mm across keeps off the palm only when backed
        off 16 mm or more].
    min_patch_half : float
        Least half-size of a pad's contact patch, m [ours: 2 mm, a rubber pad's contact].
    patch_band : float
        Object points within this of a pad's face (beyond its gap) form its patch, m [ours].
    start_margin : float
        The pads start closing this far beyond the end of the object's material outward from
        their side's contacts, m [ours: the fingers were there, so there is room].
    material_gap : float
        Object points along the closing axis closer than this are one run of material, m
        [ours: 10 mm, about the room an 8-mm pad needs to enter a gap].
    axis_tilts : tuple of float
        Fractions of the way from the contacts' line to the axis the contact normals agree on
        that the closing axis may be tilted [ours: a gripper's flat pads hold best along the
        normals, the person's soft fingertips may sit off them].
    max_axis_tilt_deg : float
        No tilt when the two axes differ by more than this, degrees [ours].
    opposed_normals_deg : float
        When the two sides' mean contact normals are antiparallel to within this, degrees,
        the closing axis is mapped along the axis they agree on, and tilted back toward the
        contacts' line only as an adjustment [ours: two sides whose surfaces face each other
        squeeze along their normals; where a thin object is pinched, soft fingertips sit
        centimetres apart along its faces and the line between their centroids runs along
        the object, not across it]. 0 maps every grasp to the contacts' line (§8's words).
    squeeze_deg : float
        A side's contact counts in its mean normal (the normals' axis above) only when some
        contact of the other side pushes back at it, their normals more than this past
        perpendicular, degrees [ours: a segment resting on a third face steadies the object,
        it does not squeeze it; 0 counts every contact].
    max_quality_trials : int
        Passing candidates of a three-finger grasp tried for force closure (each needs a
        6-D convex hull), in order of least change [ours].
    clearance : float
        Every box is planned grown by this on all sides, m [ours: 1 mm, the object's
        localization error along the closing axis: pads planned touching the localized
        surface entered the true object by 0.1-1.0 mm on the tuning suite (two poses a
        symmetry off aside)]. The pads stand this far off the localized surface before they
        close, the palm and the pads' sides keep this far from it; the face gaps include it,
        and the opening is the object's width plus twice this.
    unconfirmed_clearance : float
        The clearance when the object's pose was not confirmed by the range data (3DTM did
        not converge and a resting pose was kept: a key seen edge-on), m [ours: 3 mm; such
        poses lay 1-3 mm off on the development suites, and a gripper planned 1 mm off them
        entered the true key by up to 2.8 mm]. The face gaps are judged without the extra
        (the pads close across it).
    edge_ring : float
        How far around a pad's stopping point the object's surface is looked at to tell a
        pad's face resting on the object (the surface falls away there: the contact normal is
        the pad's) from the pad's edge pressing into a slanted face (the surface rises on past
        the footprint: the object's normal), in units of the model's sample spacing [ours: 2,
        so that a face running on past the footprint has a sample there (Poisson-disk samples
        leave gaps up to about twice their spacing)].
    patch_contacts : bool
        Two pads are antipodal when some pair of points of their contact patches is, not only
        their centroids [ours: a pad's force acts anywhere on the patch it presses; a thin
        object pinched between pads that overlap it is held]; the pair becomes the contacts.
    chunk : int
        Candidates evaluated together in the search's first two chunks (each later one twice
        the last); the search stops after the first chunk holding a force-closure grasp
        (speed only, same answer).
    """

    friction: float = 0.5
    cone_edges: int = 8
    max_penetration: float = 0.001
    max_face_gap: float = 0.003
    rotations_deg: tuple[float, ...] = (0.0, 5.0, -5.0, 10.0, -10.0, 15.0, -15.0, 20.0, -20.0,
                                        30.0, -30.0)  # fmt: skip
    backoffs: tuple[float, ...] = (0.0, 0.004, 0.008, 0.012, 0.016, 0.018)
    min_patch_half: float = 0.002
    patch_band: float = 0.001
    start_margin: float = 0.01
    material_gap: float = 0.01
    axis_tilts: tuple[float, ...] = (0.0, 0.5, 1.0)
    max_axis_tilt_deg: float = 60.0
    opposed_normals_deg: float = 20.0
    squeeze_deg: float = 20.0
    max_quality_trials: int = 3
    clearance: float = 0.001
    unconfirmed_clearance: float = 0.003
    edge_ring: float = 2.0
    chunk: int = 12
    patch_contacts: bool = True

    def __post_init__(self) -> None:
        for name in ("friction", "max_penetration", "max_face_gap", "min_patch_half",
                     "patch_band", "clearance", "unconfirmed_clearance", "edge_ring",
                     "opposed_normals_deg",
                     "squeeze_deg"):  # fmt: skip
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
        Pad contact points in O, m; one per pad: their patches' centroids, or, for two pads
        resting flat whose centroids do not face each other, the nearest pair of points of
        their patches (see :func:`flat_pads_pair`).
    normals_object : (k, 3) float
        Outward contact normals at them: the pad face's normal (along the closing axis) where
        the pad's face rests on the object, the object's where the pad's edge presses into a
        slanted face.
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
        ``rotation_deg`` about the closing axis, ``axis_tilt_deg`` (the closing axis turned
        from the contacts' line toward the normals' axis), ``shift_m`` along it (from the
        contacts' middle to the pads' middle), ``backoff_m`` along -approach.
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


def _mean_direction(fingers: VirtualFingers, members) -> np.ndarray | None:
    """Unit mean of the members' unit force directions (None when they cancel)."""
    dirs = [fingers.direction_of(u) for u in members]
    dirs = [d for d in dirs if d is not None]
    return _unit(np.sum(dirs, axis=0)) if dirs else None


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
        if plus is not None and rest:
            # [ours] No thumb and no palm (a hook): the two largest virtual fingers oppose
            # only if they push against each other; fingers side by side pulling one way are
            # one side, and the gripper squeezes across it (see _initial_frame).
            d_plus, d_minus = _mean_direction(fingers, plus), _mean_direction(fingers, rest[0])
            if d_plus is None or d_minus is None or float(d_plus @ d_minus) > 0.0:
                members = set(plus).union(*rest)
                order = fingers.units or tuple(u for g in groups for u in g)
                plus, rest = tuple(u for u in order if u in members), []
                notes.append("the virtual fingers do not oppose each other: one side")
    if not rest and plus is not None and palm is not None and thumb is not None and len(plus) > 1:
        # The thumb's virtual finger and the palm make everything: the palm opposes the rest.
        rest = [tuple(u for u in plus if u != "palm")]
        plus = ("palm",)
    # §8: the largest other virtual finger; among equally large ones [ours] the one pushing
    # most against the first side (the opposition that holds the object; a finger on a
    # neighbouring face only steadies it)
    d_first = _mean_direction(fingers, plus) if plus is not None else None

    def opposition(g) -> float:
        d = _mean_direction(fingers, g)
        return 0.0 if d is None or d_first is None else -float(d_first @ d)

    minus = max(rest, key=lambda g: (len(g), opposition(g))) if rest else ()

    def points(members):
        return np.array([c.position for c in web.contacts
                         if (digit_of(c.segment) or "palm") in members]).reshape(-1, 3)  # fmt: skip

    p_plus = points(plus) if plus is not None else np.zeros((0, 3))
    p_minus = points(minus) if minus else None
    return plus or (), minus, p_plus, p_minus, notes


@dataclass(frozen=True)
class _Frame:
    R_O_G0s: np.ndarray  # (A, 3, 3) mapped frames, one per closing-axis tilt
    tilts_deg: np.ndarray  # (A,) how far each closing axis is from the contacts' line
    change_deg: np.ndarray  # (A,) how far each is from the mapped axis (the search's cost)
    origin_O: np.ndarray  # contacts' middle in O
    contact_y: np.ndarray  # (A, 2) y of the +y and -y sides' contact centroids; NaN: none
    sides: tuple[tuple[str, ...], tuple[str, ...]]
    warnings: tuple[str, ...]


def _slerp(a: np.ndarray, b: np.ndarray, f: float) -> np.ndarray:
    angle = math.acos(float(np.clip(a @ b, -1.0, 1.0)))
    if angle < 1e-12:
        return a.copy()
    return (math.sin((1 - f) * angle) * a + math.sin(f * angle) * b) / math.sin(angle)


def _opposing_normals(n_plus: np.ndarray, n_minus: np.ndarray, squeeze_deg: float):
    """Each side's mean contact normal, over the contacts that squeeze against the other side.

    [ours] A contact squeezes against the other side when some contact of that side pushes
    back at it: their normals are more than ``squeeze_deg`` past perpendicular. A segment
    resting on a third face, its normal perpendicular to all of the other side's (a thumb's
    proximal phalanx on a key's edge while its tip and the index press the key's faces),
    steadies the object and does not squeeze it, so its normal does not turn the squeeze.
    On a curved object every contact has some contact pushing back: all are kept.

    Parameters
    ----------
    n_plus, n_minus : (a, 3), (b, 3) float
        The two sides' outward unit contact normals.
    squeeze_deg : float
        Least angle past perpendicular of a squeezing pair, degrees (0: every contact).

    Returns
    -------
    (n_plus, n_minus) : (3,) float or None each
        Unit mean normals (None where they cancel).
    """
    n_plus, n_minus = n_plus.reshape(-1, 3), n_minus.reshape(-1, 3)
    if squeeze_deg > 0.0 and n_plus.shape[0] and n_minus.shape[0]:
        pairs = n_plus @ n_minus.T <= -math.sin(math.radians(squeeze_deg))  # (a, b)
        keep_plus, keep_minus = pairs.any(axis=1), pairs.any(axis=0)
        if keep_plus.any() and keep_minus.any():
            n_plus, n_minus = n_plus[keep_plus], n_minus[keep_minus]
    mean = [_unit(n.mean(axis=0)) if n.shape[0] else None for n in (n_plus, n_minus)]
    return mean[0], mean[1]


def _initial_frame(label_id, web, fingers, T_W_O, approach_W, table_plane, config):
    """The mapped gripper frames in O (one per closing-axis tilt), or a reason."""
    palm_touches = any(c.segment == "palm" for c in web.contacts)
    plus, minus, p_plus, p_minus, notes = _sides(web, fingers, palm_touches)
    warn = list(notes)
    if p_plus.shape[0] == 0:
        return f"no virtual finger touches the object (grasp {label_id!r})"
    c_plus = p_plus.mean(axis=0)
    axes = []
    c_minus = None
    if p_minus is not None and p_minus.shape[0]:
        c_minus = p_minus.mean(axis=0)
        y = _unit(c_plus - p_minus.mean(axis=0))
        middle = 0.5 * (c_plus + p_minus.mean(axis=0))
        if y is None:
            return "the two sides' contacts coincide: no closing axis"
        # [ours] The axis the object's surface normals at the two sides' contacts agree on:
        # a gripper's flat pads hold best squeezing along it (antipodal), where the person's
        # soft fingertips could sit a little off it. The adjustment may tilt toward it.
        n_plus, n_minus = _opposing_normals(
            np.array([c.normal for c in web.contacts if (digit_of(c.segment) or "palm") in plus]),
            np.array([c.normal for c in web.contacts if (digit_of(c.segment) or "palm") in minus]),
            config.squeeze_deg,
        )
        y_n = None if n_plus is None or n_minus is None else _unit(n_plus - n_minus)
        tilt = 0.0 if y_n is None else math.degrees(math.acos(float(np.clip(y @ y_n, -1, 1))))
        opposed = (
            y_n is not None
            and config.opposed_normals_deg > 0.0
            and float(n_plus @ -n_minus) >= math.cos(math.radians(config.opposed_normals_deg))
            and y @ y_n > 0.0
        )
        if opposed and tilt > 0.0:
            # mapped along the normals; the tilts go back toward the contacts' line
            axes = [(_slerp(y_n, y, f), (1.0 - f) * tilt, f * tilt) for f in config.axis_tilts
                    if f * tilt <= config.max_axis_tilt_deg]  # fmt: skip
        elif y_n is not None and 0.0 < tilt <= config.max_axis_tilt_deg:
            axes = [(_slerp(y, y_n, f), f * tilt, f * tilt) for f in config.axis_tilts]
    else:
        # [ours] One virtual finger (a hook): the gripper squeezes along the direction it
        # pushed, across the object.
        d = _mean_direction(fingers, plus)
        if d is None:
            g = next((g for g in fingers.groups if tuple(g.members) == tuple(plus)), None)
            d = None if g is None else _unit(np.asarray(g.direction, dtype=float))
        y = None if d is None else -d
        middle = c_plus
        if y is None:
            return "a single virtual finger with no force direction: no closing axis"
        warn.append(
            f"one virtual finger ({', '.join(plus)}): the closing axis is its force direction"
        )
    axes = axes or [(y, 0.0, 0.0)]
    down = np.array([0.0, 0.0, -1.0]) if table_plane is None else -np.asarray(table_plane.normal)
    if approach_W is None:
        approach_W = down
        warn.append("no palm normal given: the approach is from above")
    frames, tilts, changes, ys = [], [], [], []
    T_O_W = invert_transform(T_W_O)
    for y_k, tilt, change in axes:
        a = np.asarray(approach_W, dtype=float)
        z = _unit(a - (a @ y_k) * y_k)
        if z is None:
            # The palm faces along the closing axis: approach from above instead.
            z = _unit(down - (down @ y_k) * y_k)
            note = "the palm normal lies along the closing axis: the approach is from above"
            if note not in warn:
                warn.append(note)
            if z is None:
                z = _unit(np.cross(y_k, [1.0, 0.0, 0.0]))
                z = z if z is not None else _unit(np.cross(y_k, [0.0, 1.0, 0.0]))
        frames.append(T_O_W[:3, :3] @ np.column_stack([np.cross(y_k, z), y_k, z]))
        tilts.append(tilt)
        changes.append(change)
        ys.append([(c_plus - middle) @ y_k,
                   np.nan if c_minus is None else (c_minus - middle) @ y_k])  # fmt: skip
    return _Frame(np.array(frames), np.array(tilts), np.array(changes),
                  apply_transform(T_O_W, middle[None])[0],
                  np.array(ys), (tuple(plus), tuple(minus)), tuple(warn))  # fmt: skip


def _rot_y(theta: np.ndarray) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    R = np.zeros(theta.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 2], R[..., 1, 1], R[..., 2, 0], R[..., 2, 2] = c, s, 1.0, -s, c
    return R


def _in_some_footprint(p_O, R_O_G0s, theta, max_backoff: float, half_x: float,
                       half_z: float) -> np.ndarray:  # fmt: skip
    """Which points some candidate's pad footprint can hold.

    A candidate is a closing axis (``R_O_G0s``), a rotation about it (``theta``) and a
    back-off b along -z of G. The back-off moves the points along z of G only (z + b, x
    unchanged). Every pad's footprint lies within |x| <= ``half_x``, |z| <= ``half_z``, so a
    point inside one at some candidate has, before the back-off, |x| <= half_x and
    -half_z - max_backoff <= z <= half_z for that axis and rotation (a micrometre of margin
    for rounding). The other points cannot touch a pad.

    Parameters
    ----------
    p_O : (m, 3) float
        Points relative to the grasp's origin, in O, m.
    R_O_G0s : (A, 3, 3) float
        The closing axes' frames.
    theta : (T,) float
        Rotations about the closing axis, rad.
    max_backoff, half_x, half_z : float
        m.

    Returns
    -------
    (m,) bool
    """
    R_u = (R_O_G0s[:, None] @ _rot_y(theta)[None]).reshape(-1, 3, 3)
    loc_u = np.matmul(R_u.transpose(0, 2, 1), np.asarray(p_O).T)  # (A·T, 3, m)
    slack = 1e-6
    return (
        (np.abs(loc_u[:, 0]) <= half_x + slack)
        & (loc_u[:, 2] >= -half_z - max_backoff - slack)
        & (loc_u[:, 2] <= half_z + slack)
    ).any(axis=0)


def _run_end(values: np.ndarray, start: float, gap: float, direction: int) -> float:
    """Where the object's material ends going from ``start`` along ``direction`` (+1 / -1).

    ``values``: the object points' coordinates along the closing axis near it. The run is the
    chain of values from ``start`` onward whose consecutive gaps are at most ``gap``; its far
    end is returned (``start`` itself when no material lies within ``gap`` beyond it).
    """
    v = np.sort(direction * (np.asarray(values, dtype=float) - start))
    v = v[v >= -gap]
    if v.size == 0 or v[0] > gap:
        return start
    steps = np.diff(v)
    breaks = np.flatnonzero(steps > gap)
    end = v[breaks[0]] if breaks.size else v[-1]
    return start + direction * max(float(end), 0.0)


def _contact_normals(lg, normals_O, R_O_G, lfoot, inner, start, side, px, hx, hz, mean_n,
                     ring: float) -> np.ndarray:  # fmt: skip
    """The contact normal under each flat pad (contact mechanics of a flat face on a body).

    A pad stops on the object's highest point (toward the pad) inside its footprint. Unless
    the object's surface rises on toward the pad beyond the footprint's edge, that point is
    a vertex, an edge, a tangent point of a curved surface or a face parallel to the pad, and
    the pad's face is the tangent plane the two share: the contact normal is the pad face's
    normal, whatever the sampled object normals there (they belong to the faces meeting at
    the edge, or to a sample beside the tangent point). When a slanted face runs on past the
    footprint's edge, rising toward the pad, the pad's edge presses into that face and the
    normal is the object's, the mean of the patch's normals.

    The face "rises on" when some sample within ``ring`` of the highest one lies outside the
    footprint, higher, on a face whose uphill direction (where it comes nearer the pad:
    minus the tangential part of its outward normal) points out across the footprint's edge
    it lies beyond. Samples beyond the footprint along a level edge or on a face falling
    away from an edge do not count, so the few-millimetre scatter of the samples about an
    edge does not turn an edge contact into a face contact.

    Parameters
    ----------
    lg : (g, m, 3) float
        The object points in reach in each candidate's (shifted) G, m.
    normals_O : (m, 3) float
        Their outward unit normals in O.
    R_O_G : (g, 3, 3) float
        Each candidate's rotation (the normals are turned into G only where they are used).
    lfoot : (g, mc, 3) float
        The column points (the pads' footprints), same frames, m.
    inner : (g, k, mc) bool
        Column points inside pad k's footprint on the near side of where it started.
    start : (g, k) float
        y where each pad started closing, m (shifted G).
    side : (k,) int
        +1 / -1 per pad.
    px, hx, hz : (k,) float
        Each (grown) pad footprint's x centre and half extents along x and z, m.
    mean_n : (g, k, 3) float
        Unit mean object normal of each pad's patch (G).
    ring : float
        How far around the highest point the surface is looked at, m.

    Returns
    -------
    (g, k, 3) float
        Unit outward contact normals in G.
    """
    s = side[None, :, None]
    h = np.where(inner, s * lfoot[:, None, :, 1], -np.inf)  # (g, k, mc)
    top = np.take_along_axis(lfoot[:, None], h.argmax(axis=2)[..., None, None], axis=2)[:, :, 0]
    x = lg[:, None, :, 0]  # (g, 1, m)
    # Only the few samples within the ring of the highest point can show a rising face: the
    # other tests run on those alone (the same arithmetic as on all of them). A sample
    # farther than the ring along x is farther in all (hypot(a, b) >= |a|, also rounded).
    gi, ki, mi = np.nonzero(np.abs(x - top[..., 0:1]) <= ring)
    within = np.hypot(lg[gi, mi, 0] - top[gi, ki, 0], lg[gi, mi, 2] - top[gi, ki, 2]) <= ring
    gi, ki, mi = gi[within], ki[within], mi[within]
    sk = side[ki]
    y = lg[gi, mi, 1]
    higher = (sk * (y - top[gi, ki, 1]) > _RISE_TOL) & (sk * (y - start[gi, ki]) <= 0.0)
    # How far beyond the footprint's edges a point lies (signed: outward), per pad.
    dx = lg[gi, mi, 0] - px[ki]
    ex = np.sign(dx) * np.maximum(np.abs(dx) - hx[ki], 0.0)
    zn = lg[gi, mi, 2]
    ez = np.sign(zn) * np.maximum(np.abs(zn) - hz[ki], 0.0)
    # The uphill direction of the point's face is minus its normal's tangential part.
    ng_x = np.einsum("nj,nj->n", normals_O[mi], R_O_G[gi, :, 0])
    ng_z = np.einsum("nj,nj->n", normals_O[mi], R_O_G[gi, :, 2])
    uphill_out = (ex * -ng_x + ez * -ng_z) > 0.0
    rises = np.zeros(top.shape[:2], dtype=bool)
    hit = higher & uphill_out
    rises[gi[hit], ki[hit]] = True
    pad_n = s * np.array([0.0, 1.0, 0.0])
    return np.where(rises[..., None], mean_n, np.broadcast_to(pad_n, mean_n.shape))


def _make_one(spec: GripperSpec, frame: _Frame, model: OrientedPoints, T_W_O, table_plane,
              config: RobotConfig, extra: float = 0.0):  # fmt: skip
    """Adjust the mapped frame for one gripper: RobotGrasp or RobotGraspFailure.

    Candidates (closing-axis tilt, rotation about it, back-off) are taken in order of least
    change. The pads' closing, the opening, the face gaps and the table are evaluated in
    blocks of candidates on the points some pad footprint can hold (nothing else can stop a
    pad); the penetration test (exact point-to-box depths over every point in reach) runs
    only for the candidates that pass those, in chunks, and the search stops at the first
    chunk that holds a passing, force closure candidate (a face grasp, for two pads).

    Every box is planned grown by ``config.clearance`` on all sides [ours: the object's
    localization error]: the grown pads close until they meet the localized object, so the
    real pad faces stand ``clearance`` off it (the opening is the object's width plus twice
    the clearance, and each face gap includes it), and no localized object point may lie
    more than ``max_penetration`` inside a grown pad or the grown palm. ``extra`` of the
    clearance (an unconfirmed pose's) does not count in the face gaps.
    """
    P_all = np.asarray(model.points, dtype=float)
    N_all = np.asarray(model.normals, dtype=float)
    clr = config.clearance
    th = np.radians(np.asarray(config.rotations_deg, dtype=float))
    bo = np.asarray(config.backoffs, dtype=float)
    AX, TH, BO = (a.ravel() for a in np.meshgrid(np.arange(len(frame.tilts_deg)), th, bo,
                                                 indexing="ij"))  # fmt: skip
    # The least change first: 5 degrees of rotation weigh like 4 mm of back-off and like
    # 20 degrees of tilt away from the mapped axis (toward the normals' axis, or back toward
    # the contacts' line when the normals were mapped) [ours: that tilt is what a gripper's
    # flat pads want, not a departure from the person's grasp; it keeps the opposition].
    cost = frame.change_deg[AX] / 20.0 + np.abs(np.degrees(TH)) / 5.0 + BO / 0.004
    order = np.argsort(cost, kind="stable")
    AX, TH, BO = AX[order], TH[order], BO[order]
    R_all = frame.R_O_G0s[AX] @ _rot_y(TH)  # (C, 3, 3) R_O_G per candidate
    origin_all = frame.origin_O - BO[:, None] * R_all[:, :, 2]  # back off along -z
    # Only points the gripper can reach matter (its boxes lie within this of the origin).
    reach = float(np.linalg.norm([max(spec.max_opening / 2 + 0.008, spec.palm_size[1] / 2),
                                  spec.palm_size[0] / 2, -spec.palm_z[0]])) + clr  # fmt: skip
    near = np.linalg.norm(P_all - frame.origin_O, axis=1) <= reach + max(config.backoffs)
    P, N = P_all[near], N_all[near]
    if P.shape[0] == 0:
        return RobotGraspFailure(spec.name, "no object point within the gripper's reach of the"
                                 " contacts", frame.warnings)  # fmt: skip
    side = np.array([p.side for p in spec.pads])
    hx = np.array([p.size[0] / 2 for p in spec.pads]) + clr  # the grown pads' footprints
    hz = np.array([p.size[2] / 2 for p in spec.pads]) + clr
    px = np.array([p.x for p in spec.pads])
    plus_pads, minus_pads = side > 0, side < 0
    # [ours] Each side's pads start a margin beyond the end of the object's material going
    # outward from that side's contacts (the fingers were there, so there is room; a wrapped
    # grasp's contact centroid lies inside the object) and close until they meet the object.
    # With one virtual finger the opposing pads start beyond the material on the far side.
    y_c = frame.contact_y  # (A, 2)
    col_x = float(np.max(np.abs(px) + hx))
    col_z = float(hz.max() + max(config.backoffs))
    ends = np.empty((len(frame.tilts_deg), 2))
    for a in range(len(frame.tilts_deg)):  # at most len(axis_tilts) closing axes
        loc = (P - frame.origin_O) @ frame.R_O_G0s[a]
        col = (np.abs(loc[:, 0]) <= col_x) & (np.abs(loc[:, 2]) <= col_z)
        ends[a, 0] = _run_end(loc[col, 1], y_c[a, 0], config.material_gap, +1)
        far = y_c[a, 0] if np.isnan(y_c[a, 1]) else y_c[a, 1]
        ends[a, 1] = _run_end(loc[col, 1], far, config.material_gap, -1)
    in_column = _in_some_footprint(P - frame.origin_O, frame.R_O_G0s, th, max(config.backoffs),
                                   col_x, float(hz.max()))  # fmt: skip
    lo, hi = P_all.min(axis=0), P_all.max(axis=0)
    centre = 0.5 * (lo + hi)
    radius = float(np.linalg.norm(P_all - centre, axis=1).max())

    # Phase 1 on the column points: closing, opening, gaps, table. It runs in blocks of
    # candidates, least change first, and only as far as phase 2 needs: the search mostly
    # stops within its first few dozen candidates. Phase 2 sees the same chunks of the same
    # candidates in the same order as if phase 1 had run on all of them at once.
    Pc, Nc = P[in_column], N[in_column]
    n_c, n_k = AX.size, len(spec.pads)
    local_T = np.empty((n_c, 3, Pc.shape[0]))  # each candidate's column points in its G
    inner = np.zeros((n_c, n_k, Pc.shape[0]), dtype=bool)
    extreme = np.zeros((n_c, n_k))
    has = np.zeros((n_c, n_k), dtype=bool)
    w = np.full(n_c, np.nan)  # the object's width between the pads
    shift = np.zeros(n_c)
    gaps = np.full((n_c, n_k), np.inf)
    table_clear = np.full(n_c, -np.inf if table_plane is not None else np.inf)
    centres_G = np.zeros((n_c, n_k + 1, 3))  # real boxes' centres of the candidates that fit
    half = _box_layout(spec, 0.0)[1]
    start = np.where(side[None, :] > 0, ends[AX, 0, None] + config.start_margin,
                     ends[AX, 1, None] - config.start_margin)  # fmt: skip
    stats = {"closable": 0, "fits": 0, "w_min": np.inf, "clear_max": -np.inf,
             "gap_min": np.inf, "ok_table": 0, "ok_gap": 0, "checked": 0, "ok_pen": 0,
             "pen_min": np.inf}  # fmt: skip

    (fpx, fhx, fhz), foot_of = np.unique(np.stack([px, hx, hz]), axis=1, return_inverse=True)
    foot_of = foot_of.ravel()

    def phase1(lo: int, hi: int) -> np.ndarray:
        """Phase 1 for candidates lo:hi; those passing it, in order (indices into all)."""
        b = slice(lo, hi)
        # (c, 3, mc), coordinate by coordinate (each a contiguous row for the tests below)
        Rb = R_all[b]
        loc = np.matmul(Rb.transpose(0, 2, 1), Pc.T)
        loc -= np.einsum("cj,cji->ci", origin_all[b], Rb)[:, :, None]
        local_T[b] = loc
        # pads with the same footprint (a parallel jaw's two) share one evaluation
        foot = (
            (np.abs(loc[:, None, 0, :] - fpx[None, :, None]) <= fhx[None, :, None])
            & (np.abs(loc[:, None, 2, :]) <= fhz[None, :, None])
        )[:, foot_of]  # (c, k, mc)
        y = loc[:, None, 1, :]
        inn = foot & (side[None, :, None] * (y - start[b, :, None]) <= 0.0)
        inner[b] = inn
        ext = np.where(side[None, :] > 0, np.where(inn, y, -np.inf).max(axis=2),
                       np.where(inn, y, np.inf).min(axis=2))  # fmt: skip
        hs = inn.any(axis=2)  # (c, k)
        extreme[b], has[b] = ext, hs
        y_plus = np.where(hs[:, plus_pads], ext[:, plus_pads], -np.inf).max(axis=1)
        y_minus = np.where(hs[:, minus_pads], ext[:, minus_pads], np.inf).min(axis=1)
        closable = np.isfinite(y_plus) & np.isfinite(y_minus) & (y_plus >= y_minus)
        wb = np.where(closable, y_plus - y_minus, np.nan)
        w[b] = wb
        shift[b] = np.where(closable, 0.5 * (y_plus + y_minus), 0.0)
        fits = closable & (wb + 2 * clr <= spec.max_opening)
        stats["closable"] += int(closable.sum())
        stats["fits"] += int(fits.sum())
        if closable.any():
            stats["w_min"] = min(stats["w_min"], float(np.nanmin(wb)))
        # Face gaps: each real pad face (clearance beyond its grown face, y_plus or y_minus)
        # to its nearest footprint point.
        face = np.where(closable[:, None], np.where(side[None, :] > 0, y_plus[:, None],
                                                    y_minus[:, None]), 0.0)  # fmt: skip
        gb = np.where(hs & closable[:, None], np.abs(face - np.where(hs, ext, face)), np.inf)
        gaps[b] = gb
        origin_all[b] += shift[b, None] * R_all[b, :, 1]
        idx = lo + np.flatnonzero(fits)
        if idx.size == 0:
            return idx
        centres_G[idx], _, _ = _box_layout(spec, w[idx] + 2 * clr)  # (f, k+1, 3)
        if table_plane is not None:
            corners_G = (centres_G[idx][:, :, None, :]
                         + _CORNER_SIGNS[None, None] * half[None, :, None])  # fmt: skip
            R_W_G = T_W_O[:3, :3] @ R_all[idx]
            o_W = apply_transform(T_W_O, origin_all[idx])
            corners_W = np.einsum("cij,cknj->ckni", R_W_G, corners_G) + o_W[:, None, None, :]
            table_clear[idx] = table_plane.heights(corners_W).min(axis=(1, 2))
        worst_gap = np.where(fits, gb.max(axis=1) + clr - extra, np.inf)
        ok_table = fits & (table_clear[b] >= 0.0)
        ok_gap = fits & (worst_gap <= config.max_face_gap)
        stats["clear_max"] = max(stats["clear_max"], float(table_clear[idx].max()))
        stats["gap_min"] = min(stats["gap_min"], float(worst_gap[fits].min()))
        stats["ok_table"] += int(ok_table.sum())
        stats["ok_gap"] += int(ok_gap.sum())
        return lo + np.flatnonzero(ok_table & ok_gap)

    def chunks():
        """Phase 2's chunks of the candidates passing phase 1, least change first: two of
        config.chunk, then each twice the last (a long search pays less per chunk; which
        candidate the search takes does not depend on where the chunks end)."""
        pending = np.zeros(0, dtype=int)
        lo, size, given = 0, config.chunk, 0
        while True:
            while pending.size < size and lo < n_c:
                hi = min(lo + max(_PHASE1_BLOCK, size), n_c)
                pending = np.concatenate([pending, phase1(lo, hi)])
                lo = hi
            if pending.size == 0:
                return
            yield pending[:size]
            pending = pending[size:]
            given += 1
            size = size * 2 if given >= 2 else size

    def two_pad_epsilon(j, good, lgood, sel, cen_G, nrm_G) -> float:
        """ε of two pads, each patch as the two ends of its longer extent on the face (at
        least min_patch_half from the centroid): a soft contact resisting twist."""
        c = int(good[j])
        Rg, og = R_all[c], origin_all[c]
        patch = []
        for k in range(2):
            q = lgood[j][sel[j, k]]
            ext = 0.5 * np.ptp(q, axis=0) if q.size else np.zeros(3)
            axis = 0 if ext[0] >= ext[2] else 2
            off = np.zeros(3)
            off[axis] = max(float(ext[axis]), config.min_patch_half)
            patch.append(cen_G[j, k] + np.array([off, -off]))
        return ferrari_canny_epsilon(np.concatenate(patch) @ Rg.T + og,
                                     np.repeat(nrm_G[j] @ Rg.T, 2, axis=0), centre, radius,
                                     friction=config.friction,
                                     edges=config.cone_edges)  # fmt: skip

    # Phase 2, in chunks of the candidates left: penetration into the grown boxes.
    half_grown = half + clr
    fallback = None
    edge_grasp = None  # two pads: the first force-closure grasp with a pad on an edge
    trials_left = config.max_quality_trials
    cos_max = math.cos(math.atan(config.friction))

    def patches(c):
        """Candidates c's points in their shifted G (g, mc, 3) and each pad's contact patch
        (g, k, mc) bool: the footprint points within the grown pad's gap plus the band of
        its face (the object points the pad will press on when it closes the clearance)."""
        off = np.stack([np.zeros(c.size), shift[c], np.zeros(c.size)], axis=-1)
        lc = np.ascontiguousarray(local_T[c].transpose(0, 2, 1)) - off[:, None, :]
        depth = side[None, :, None] * lc[:, None, :, 1] - 0.5 * w[c][:, None, None]
        return lc, inner[c] & (depth >= -(gaps[c][..., None] + config.patch_band))

    def on_faces(c, sel) -> np.ndarray:
        """Candidates c whose pads all rest flat on faces: each patch's normals, on average,
        within the friction cone about the pad's normal (the faces meeting at an edge are
        not)."""
        ny = (Nc @ R_all[c])[..., 1]  # (g, mc) the samples' normals along y of G
        mean_cos = (
            side[None, :]
            * np.einsum("gkm,gm->gk", sel.astype(float), ny)
            / np.maximum(sel.sum(axis=2), 1)
        )
        return np.all(mean_cos >= cos_max, axis=1)

    for cs in chunks():
        known = None  # the chunk's patches, when already computed
        if edge_grasp is not None:
            # Only a face grasp can replace the edge grasp kept aside: the other candidates
            # need no further test (speed only: the same grasp is found).
            lc, sel = patches(cs)
            keep = on_faces(cs, sel)
            cs, known = cs[keep], (lc[keep], sel[keep])
            if cs.size == 0:
                continue
        # (f, m, 3) in each shifted G: one (m, 3) @ (3, 3f) product, then the origins' offsets
        Rc = R_all[cs]
        lg = (P @ Rc.transpose(1, 0, 2).reshape(3, -1)).reshape(P.shape[0], cs.size, 3)
        lg = lg.transpose(1, 0, 2) - np.einsum("cj,cji->ci", origin_all[cs], Rc)[:, None, :]
        cg = centres_G[cs]  # (f, k+1, 3)
        # Only points inside the box around all grown boxes can penetrate one of them.
        lo_b = (cg - half_grown[None]).min(axis=1)
        hi_b = (cg + half_grown[None]).max(axis=1)
        inb = (lg >= lo_b[:, None, :]) & (lg <= hi_b[:, None, :])
        near_b = (inb[..., 0] & inb[..., 1] & inb[..., 2]).any(0)  # elementwise: faster
        pen = np.zeros(cs.size)
        if near_b.any():
            pen = aligned_box_penetration_depths(lg[:, near_b, :], cg, half_grown).max(axis=1)
        ok = pen <= config.max_penetration
        stats["checked"] += cs.size
        stats["ok_pen"] += int(ok.sum())
        stats["pen_min"] = min(stats["pen_min"], float(pen.min()))
        if not ok.any():
            continue
        good = cs[ok]  # passing candidates of the chunk, least change first
        lgood, sel = patches(good) if known is None else (known[0][ok], known[1][ok])
        selw = sel.astype(float)  # (g, k, mc)
        cen_G = (selw @ lgood) / np.maximum(sel.sum(axis=2), 1)[..., None]  # (g, k, 3)
        # normals summed in O (one matrix product), then turned into each candidate's G
        nsum = np.einsum("gji,gkj->gki", R_all[good], selw @ Nc)
        nlen = np.linalg.norm(nsum, axis=-1, keepdims=True)
        pad_n = side[None, :, None] * np.array([0.0, 1.0, 0.0])  # the pad face's normal
        mean_n = np.where(nlen > 1e-9, nsum / np.where(nlen > 1e-9, nlen, 1.0), pad_n)
        nrm_G = _contact_normals(lg[ok], N, R_all[good], lgood, inner[good],
                                 start[good] - shift[good][:, None], side, px, hx, hz, mean_n,
                                 config.edge_ring * float(model.spacing))  # fmt: skip

        def result(j, closure, eps, good=good, cen_G=cen_G, nrm_G=nrm_G):
            c = int(good[j])
            return _grasp_result(spec, frame, P, R_all[c], origin_all[c], float(w[c] + 2 * clr),
                                 cen_G[j], nrm_G[j], closure, eps, float(TH[c]),
                                 float(frame.tilts_deg[AX[c]]), float(shift[c]), float(BO[c]),
                                 None if table_plane is None else float(table_clear[c]),
                                 gaps[c] + clr, config)  # fmt: skip

        if len(spec.pads) == 2:
            # [ours] The first passing candidate that is antipodal (a lab wants a grasp that
            # holds), else the least change; the antipodal test is cheap for all of them.
            # Pads resting flat on faces come before pads resting on edges: a face contact
            # resists more (ε) and forgives a pose error that moves an edge off the pad; an
            # edge grasp is kept only when the whole search finds no face grasp. A pad rests
            # on a face when its patch's normals, on average, lie within the friction cone
            # about the pad's normal (the faces meeting at an edge do not).
            anti = antipodal(cen_G[:, 0], nrm_G[:, 0], cen_G[:, 1], nrm_G[:, 1],
                             friction=config.friction)  # fmt: skip
            # [ours] Pads resting flat on the object (both contact normals the pads'): their
            # forces may act anywhere on their patches, so the test is whether the patches come
            # within friction · opening of each other across the pads, not only their centroids
            # (a thin object's patches overlap where their centroids can lie millimetres
            # apart). The nearest pair becomes the contacts of the candidate chosen.
            both_flat = np.all(np.abs(np.abs(nrm_G[..., 1]) - 1.0) < 1e-12, axis=1)
            patch: list = [None] * good.size
            tested = np.zeros(good.size, dtype=bool)

            def antipodal_at(j, anti=anti, patch=patch, tested=tested, good=good, lgood=lgood,
                             sel=sel, both_flat=both_flat) -> bool:  # fmt: skip
                """Candidate j antipodal, its patches tested (once, only when asked: the search
                wants the first antipodal candidate, not all of them) when its centroids fail."""
                if not anti[j] and both_flat[j] and config.patch_contacts and not tested[j]:
                    tested[j] = True
                    patch[j] = (lgood[j][sel[j, 0]][:, [0, 2]], lgood[j][sel[j, 1]][:, [0, 2]])
                    limit = 0.999 * config.friction * float(w[good[j]])
                    anti[j] = _patches_within(*patch[j], limit)
                return bool(anti[j])

            def settle(j, patch=patch, cen_G=cen_G, good=good) -> int:
                """Candidate j, its contacts the nearest pair when its patches made it antipodal."""
                if patch[j] is not None:
                    pair = _nearest_pair(*patch[j])
                    for k in range(2):
                        cen_G[j, k] = [pair[k][0], side[k] * 0.5 * float(w[good[j]]), pair[k][1]]
                return j

            face = on_faces(good, sel)
            j = next((int(j) for j in np.flatnonzero(face) if antipodal_at(j)), None)
            if j is not None:
                j = settle(j)
                return result(j, True, two_pad_epsilon(j, good, lgood, sel, cen_G, nrm_G))
            if edge_grasp is None:
                j = next((j for j in range(good.size) if antipodal_at(j)), None)
                if j is not None:
                    j = settle(j)
                    # built (its ε a hull) only if the search ends without a face grasp
                    edge_grasp = (result, (j, good, lgood, sel, cen_G, nrm_G))
            if fallback is None:
                fallback = (result, 0)
            continue
        # Three or more pads: point contacts at the patches' centroids; ε decides.
        for j in range(min(trials_left, good.size)):
            c = int(good[j])
            Rg, og = R_all[c], origin_all[c]
            eps = ferrari_canny_epsilon(cen_G[j] @ Rg.T + og, nrm_G[j] @ Rg.T, centre, radius,
                                        friction=config.friction,
                                        edges=config.cone_edges)  # fmt: skip
            if eps > 0.0:
                return result(j, True, eps)
            if fallback is None:
                fallback = (result, j)
        trials_left -= min(trials_left, good.size)
        if trials_left <= 0 and fallback is not None:
            break
    # The grasps kept aside are built only now, when one of them is the answer.
    if edge_grasp is not None:
        build, args = edge_grasp
        return build(args[0], True, two_pad_epsilon(*args))
    if fallback is not None:
        build, j = fallback
        return build(j, False, 0.0)
    return _failure(spec, frame, config, table_plane, stats)


def _failure(spec, frame, config, table_plane, stats) -> RobotGraspFailure:
    """Why no candidate of the search passed, from its counts."""
    if not stats["closable"]:
        return RobotGraspFailure(spec.name, "the object does not lie between the pads on both"
                                 " sides at any adjusted pose", frame.warnings)  # fmt: skip
    if not stats["fits"]:
        return RobotGraspFailure(
            spec.name,
            f"the object is {stats['w_min'] * 1000:.0f} mm wide along the closing axis at the"
            f" contacts; the gripper opens {spec.max_opening * 1000:.0f} mm at most"
            f" (with {config.clearance * 1000:.1f} mm clearance on each side)",
            frame.warnings,
        )
    parts = []
    if table_plane is not None:
        parts.append(f"highest table clearance {stats['clear_max'] * 1000:.1f} mm")
    parts.append(f"least largest face gap {stats['gap_min'] * 1000:.1f} mm"
                 f" (at most {config.max_face_gap * 1000:.0f} mm)")  # fmt: skip
    if stats["checked"]:
        parts.append(f"least penetration {stats['pen_min'] * 1000:.1f} mm (at most"
                     f" {config.max_penetration * 1000:.0f} mm)")  # fmt: skip
    reason = (
        f"no adjustment within ±{max(abs(v) for v in config.rotations_deg):.0f}° about and"
        f" {max(config.backoffs) * 1000:.0f} mm back from the mapped pose passes: "
        + ", ".join(parts)
        + f"; of {stats['fits']} candidates that fit, {stats['ok_table']} clear the table,"
        f" {stats['ok_gap']} have every pad face within"
        f" {config.max_face_gap * 1000:.0f} mm, and {stats['ok_pen']} of the {stats['checked']}"
        " doing both pass the penetration check"
    )
    return RobotGraspFailure(spec.name, reason, frame.warnings)


def _grasp_result(spec, frame, P, Rg, og, wg, cen_G, nrm_G, closure, eps, theta, tilt, shift,
                  backoff, table_clear, gaps, config) -> RobotGrasp:  # fmt: skip
    T_O_G = np.eye(4)
    T_O_G[:3, :3], T_O_G[:3, 3] = Rg, og
    warn = list(frame.warnings)
    if not closure:
        warn.append(f"{spec.name}: not force closure at friction {config.friction:g}")
    # The penetration reported is into the real (not grown) boxes.
    centres, half, _ = _box_layout(spec, wg)
    d = box_surface_distances((P - og) @ Rg, np.eye(3), centres, half)
    pen = float(max(-d.min(), 0.0))
    return RobotGrasp(
        gripper=spec.name,
        T_object_gripper=T_O_G,
        opening_m=wg,
        contacts_object=cen_G @ Rg.T + og,
        normals_object=nrm_G @ Rg.T,
        closing_axis_object=Rg[:, 1].copy(),
        approach_object=Rg[:, 2].copy(),
        force_closure=bool(closure),
        epsilon=float(eps) if closure else 0.0,
        from_virtual_fingers=frame.sides,
        adjustment={
            "rotation_deg": math.degrees(theta),
            "axis_tilt_deg": tilt,
            "shift_m": shift,
            "backoff_m": backoff,
        },  # fmt: skip
        penetration_m=pen,
        table_clearance_m=table_clear,
        face_gaps_m=np.asarray(gaps, dtype=float).copy(),
        warnings=tuple(warn),
    )


def robot_grasps(label, web: ContactWeb, fingers: VirtualFingers, model: OrientedPoints,
                 T_W_O: np.ndarray, table_plane=None, *,
                 grippers: tuple[str, ...] = ("parallel_jaw", "three_finger"),
                 approach_W: np.ndarray | None = None,
                 pose_confirmed: bool = True,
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
    pose_confirmed : bool
        Whether the range data confirmed ``T_W_O`` (3DTM converged, or a pose track); if
        not, the gripper is planned ``config.unconfirmed_clearance`` off the object.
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
                           table_plane, config)  # fmt: skip
    if isinstance(frame, str):
        return tuple(RobotGraspFailure(g, frame) for g in grippers)
    extra = 0.0
    if not pose_confirmed and config.unconfirmed_clearance > config.clearance:
        extra = config.unconfirmed_clearance - config.clearance
        config = dataclasses.replace(config, clearance=config.unconfirmed_clearance)
        frame = dataclasses.replace(frame, warnings=frame.warnings + (
            f"the object's pose was not confirmed by the range data: the gripper is planned "
            f"{config.clearance * 1000:.1f} mm off it",))  # fmt: skip
    return tuple(_make_one(GRIPPERS[g], frame, model, T_W_O, table_plane, config, extra)
                 for g in grippers)  # fmt: skip


def robot_grasps_from_hand(segments_W, T_W_H: np.ndarray, label, model: OrientedPoints,
                           T_W_O: np.ndarray, table_plane=None, *,
                           tolerance: float = 0.01,
                           grippers: tuple[str, ...] = ("parallel_jaw", "three_finger"),
                           config: RobotConfig | None = None):  # fmt: skip
    """Robot grasps of a hand pose: contact web, virtual fingers, then :func:`robot_grasps`.

    The simulator's truth and the benchmark use it on the true hand, so that the robot grasp
    made from the measured hand can be compared with the one the true hand gives.

    Parameters
    ----------
    segments_W : HandSegments
        One frame of the hand's segments in W.
    T_W_H : (4, 4) float
        The hand's pose (its palm faces -z of H: the approach).
    label : GraspLabel or str
    model : OrientedPoints
        Object points in O.
    T_W_O : (4, 4) float
    table_plane : TablePlane, optional
    tolerance : float
        Contact tolerance, m [paper: 1 cm].
    """
    from grasptrace.contacts import contact_web
    from grasptrace.fingers import virtual_fingers

    T_W_O = np.asarray(T_W_O, dtype=float)
    obj_W = OrientedPoints(
        points=apply_transform(T_W_O, model.points),
        normals=np.asarray(model.normals) @ T_W_O[:3, :3].T,
        spacing=model.spacing,
    )
    web = contact_web(segments_W, obj_W, tolerance)
    vf = virtual_fingers(web)
    palm_normal = -np.asarray(T_W_H, dtype=float)[:3, 2]
    return robot_grasps(label, web, vf, model, T_W_O, table_plane, grippers=grippers,
                        approach_W=palm_normal, config=config)  # fmt: skip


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
