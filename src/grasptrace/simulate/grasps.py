"""Grasp synthesis: close the kinematic hand (hand-model.md) onto an object until contact.

A grasp of a taxonomy leaf (analysis.md §4) is made in three steps:

1. a *plan* for the leaf places the hand relative to the object (palm against the object for
   volar grasps, fingertips over it for precision grasps, ...) and sets the preshape
   (abductions, thumb rotation), with random variation;
2. each digit is closed in stages (joint by joint for power grasps: MCP until a segment
   touches, then PIP; coupled MCP + PIP for precision grasps), each stage searched on a grid of
   joint angles and refined, until the digit's capsule surfaces come within ``gap`` of the
   object or an obstacle (the table, other objects); digits that must not touch stop at a
   stand-off distance instead;
3. the result is checked against the leaf's contact rule with this module's own geometry
   (exact signed distances of the primitives, capsule and palm-slab surfaces); plans that fail
   are redrawn.

Nothing here uses the analysis modules: the checks restate the rules of the taxonomy table for
the *true* geometry, so that a recording's truth label is what its geometry is.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from grasptrace.friction import bears_weight
from grasptrace.hand import (
    GLOVE18_COLUMNS,
    SEGMENT_NAMES,
    HandModel,
    HandSegments,
    glove_to_keypoints_H,
    segments_from_glove,
)
from grasptrace.rotations import axis_angle_matrices
from grasptrace.simulate.scenes import PlacedObject, Scene, SimulationError, sdf_gradient
from grasptrace.transforms import apply_transform, invert_transform, make_transform, rot_x, rot_y

__all__ = [
    "LEAVES",
    "CONTACT_TOLERANCE",
    "Grasp",
    "GraspGeometry",
    "glove_deg",
    "hand_segments_W",
    "segment_distances",
    "grasp_geometry",
    "leaf_problems",
    "synthesize_grasp",
    "prismatic_and_circular_errors",
    "RELAXED_DEG",
]

LEAVES: tuple[str, ...] = (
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
)
CONTACT_TOLERANCE = 0.01  # m, hand-model.md "touches"
EIGEN_AXIS_FRACTION = 0.06  # analysis.md §4: cylindrical when lambda_min < 6 % of the trace
# A person lifts an object only with contacts that can bear its weight: some non-negative sum
# of forces in the touching segments' friction cones points up. Skin's friction on common
# objects is 0.5-1; the simulator asks for it at 0.5, so its people never rely on more.
HOLD_FRICTION = 0.5

COL = {name: i for i, name in enumerate(GLOVE18_COLUMNS)}
DIGIT_SEGMENTS = {
    "thumb": (1, 2, 3),
    "index": (4, 5, 6),
    "middle": (7, 8, 9),
    "ring": (10, 11, 12),
    "little": (13, 14, 15),
}
DISTAL = (3, 6, 9, 12, 15)
FINGER_NAMES = ("index", "middle", "ring", "little")
_MCP_Y = {"index": 0.251, "middle": 0.0, "ring": -0.206, "little": -0.402}  # x HB

RELAXED_DEG = {
    "thumb_rotate": 15.0,
    "thumb_mcp": 10.0,
    "thumb_ip": 10.0,
    "thumb_abduction": 15.0,
    "index_mcp": 15.0,
    "index_pip": 20.0,
    "middle_mcp": 18.0,
    "middle_pip": 25.0,
    "middle_index_abduction": 5.0,
    "ring_mcp": 20.0,
    "ring_pip": 28.0,
    "ring_middle_abduction": 5.0,
    "little_mcp": 22.0,
    "little_pip": 30.0,
    "little_ring_abduction": 6.0,
    "palm_arch": 5.0,
}


def glove_deg(**deg: float) -> np.ndarray:
    """An (18,) glove vector in radians from named angles in degrees (others 0)."""
    g = np.zeros(len(GLOVE18_COLUMNS))
    for name, value in deg.items():
        if name not in COL:
            raise SimulationError(
                f"unknown glove sensor {name!r}; expected one of {GLOVE18_COLUMNS}"
            )
        g[COL[name]] = np.radians(value)
    return g


def _set(g: np.ndarray, **deg: float) -> np.ndarray:
    g = g.copy()
    for name, value in deg.items():
        g[COL[name]] = np.radians(value)
    return g


# --------------------------------------------------------------------------------------------
# geometry of the hand against a signed distance function


def hand_segments_W(model: HandModel, glove: np.ndarray, T_W_H: np.ndarray) -> HandSegments:
    """Segments in W for glove angles (k, 18) rad and hand poses (4, 4) or (k, 4, 4)."""
    glove = np.atleast_2d(np.asarray(glove, dtype=float))
    T = np.asarray(T_W_H, dtype=float)
    if T.ndim == 2:
        T = np.broadcast_to(T, (len(glove), 4, 4))
    return segments_from_glove(glove, T, model)[1]


def _palm_weights(div: int) -> np.ndarray:
    ij = [(i, j) for i in range(div + 1) for j in range(div + 1 - i)]
    w = np.array([(i / div, j / div, 1 - (i + j) / div) for i, j in ij])
    return w


def segment_distances(
    seg: HandSegments,
    sdf: Callable[[np.ndarray], np.ndarray],
    *,
    n_bone: int = 17,
    palm_div: int = 10,
) -> tuple[np.ndarray, np.ndarray]:
    """Surface distances of the 16 segments to a solid given by its signed distance.

    A capsule's surface distance is min over its bone of the solid's distance, minus its
    radius; the palm's is min over the palm quadrilateral (two triangles), minus its half
    thickness (hand-model.md). Exact where the bone or palm is outside the solid, up to the
    sampling (``n_bone`` points per bone, a ``palm_div`` barycentric grid per triangle).

    Returns
    -------
    distance : (k, 16) float, m (negative = penetration)
    witness : (k, 16, 3) float
        The bone or palm point attaining it.
    """
    k = seg.n
    t = np.linspace(0.0, 1.0, n_bone)
    pts = seg.a[:, :, None, :] + t[None, None, :, None] * (seg.b - seg.a)[:, :, None, :]
    d = sdf(pts.reshape(-1, 3)).reshape(k, 15, n_bone)
    i = np.argmin(d, axis=2)
    cap = np.take_along_axis(d, i[..., None], axis=2)[..., 0] - seg.radius
    cap_w = np.take_along_axis(pts, i[..., None, None].repeat(3, axis=3), axis=2)[:, :, 0]
    w = _palm_weights(palm_div)
    tri = np.concatenate(
        [
            np.einsum("mj,kjd->kmd", w, seg.palm[:, [0, 1, 2]]),
            np.einsum("mj,kjd->kmd", w, seg.palm[:, [0, 2, 3]]),
        ],
        axis=1,
    )
    dp = sdf(tri.reshape(-1, 3)).reshape(k, -1)
    j = np.argmin(dp, axis=1)
    palm = dp[np.arange(k), j] - seg.palm_half_thickness
    palm_w = tri[np.arange(k), j]
    return (
        np.concatenate([palm[:, None], cap], axis=1),
        np.concatenate([palm_w[:, None], cap_w], axis=1),
    )


@dataclass(frozen=True)
class GraspGeometry:
    """True contact geometry of a hand pose against the grasped object (one frame).

    Attributes
    ----------
    distance : (16,) float
        Surface distance of each segment (SEGMENT_NAMES order) to the object, m.
    touching : (16,) bool
        ``distance <= CONTACT_TOLERANCE``.
    contact : (16, 3) float
        Object point nearest each segment, W, m.
    normal : (16, 3) float
        Outward object normal there.
    on_side : (15,) bool
        Capsule contacts lying more to the side of the bone than on its pad or back.
    penetration : float
        Deepest penetration of the hand into the object, m (>= 0).
    clearance : float
        Least surface distance of the hand to the table and the other objects, m.
    """

    distance: np.ndarray
    touching: np.ndarray
    contact: np.ndarray
    normal: np.ndarray
    on_side: np.ndarray
    penetration: float
    clearance: float

    def touching_names(self) -> tuple[str, ...]:
        return tuple(n for n, t in zip(SEGMENT_NAMES, self.touching, strict=True) if t)

    def digits(self) -> tuple[str, ...]:
        """Digits (thumb included) with a touching segment."""
        return tuple(d for d, s in DIGIT_SEGMENTS.items() if self.touching[list(s)].any())


def grasp_geometry(
    model: HandModel,
    glove: np.ndarray,
    T_W_H: np.ndarray,
    target: PlacedObject,
    scene: Scene,
    *,
    tolerance: float = CONTACT_TOLERANCE,
) -> GraspGeometry:
    """Contact geometry of one hand pose on ``target`` (fine sampling)."""
    seg = hand_segments_W(model, glove, T_W_H)
    d, w = segment_distances(seg, target.sdf_W, n_bone=49, palm_div=24)
    d, w = d[0], w[0]
    s = target.sdf_W(w)
    n = sdf_gradient(target.sdf_W, w)
    contact = w - s[:, None] * n
    obst, _ = segment_distances(
        seg, lambda p: scene.obstacle_sdf(p, exclude=(target.shape.name,)), n_bone=33, palm_div=12
    )
    off = contact[1:] - w[1:]
    on_side = np.abs(np.sum(off * seg.lateral[0], axis=1)) > np.abs(
        np.sum(off * seg.pad[0], axis=1)
    )
    return GraspGeometry(
        distance=d,
        touching=d <= tolerance,
        contact=contact,
        normal=n,
        on_side=on_side,
        penetration=float(max(0.0, -d.min())),
        clearance=float(obst.min()),
    )


# --------------------------------------------------------------------------------------------
# the leaf rules, restated on true geometry


def _unit(v: np.ndarray) -> np.ndarray:
    return v / max(float(np.linalg.norm(v)), 1e-12)


def prismatic_and_circular_errors(g: GraspGeometry) -> tuple[float, float]:
    """The prismatic and circular shape-fit errors of analysis.md §4 for the touching digits."""
    dirs = {}
    for digit, segs in DIGIT_SEGMENTS.items():
        idx = [s for s in segs if g.touching[s]]
        if idx:
            dirs[digit] = _unit(-g.normal[idx].mean(axis=0))
    fingers = [dirs[f] for f in FINGER_NAMES if f in dirs]
    if "thumb" not in dirs or not fingers:
        return float("inf"), float("inf")
    m = np.mean(fingers, axis=0)
    cohesion = float(np.linalg.norm(m))
    prismatic = (1 - cohesion) + (1 + float(dirs["thumb"] @ _unit(m))) / 2
    idx = np.flatnonzero(g.touching[1:]) + 1
    p, nrm = g.contact[idx], g.normal[idx]
    if len(p) < 3:
        return prismatic, float("inf")
    c0 = p.mean(axis=0)
    _, _, vt = np.linalg.svd(p - c0)
    e1, e2 = vt[0], vt[1]
    uv = np.stack([(p - c0) @ e1, (p - c0) @ e2], axis=1)
    A = np.column_stack([2 * uv, np.ones(len(uv))])
    sol, *_ = np.linalg.lstsq(A, np.sum(uv**2, axis=1), rcond=None)
    centre = sol[:2]
    radius = np.sqrt(max(sol[2] + centre @ centre, 1e-12))
    r = np.linalg.norm(uv - centre, axis=1)
    rms = float(np.sqrt(np.mean((r - radius) ** 2)))
    n_in = np.stack([nrm @ e1, nrm @ e2], axis=1)
    n_in /= np.maximum(np.linalg.norm(n_in, axis=1, keepdims=True), 1e-12)
    radial = (uv - centre) / np.maximum(r[:, None], 1e-12)
    cos = np.abs(np.sum(n_in * radial, axis=1))
    return prismatic, rms / radius + float(np.mean(1 - cos))


def _axis_fraction(g: GraspGeometry) -> float:
    n = g.normal[g.touching]
    ev = np.linalg.eigvalsh(n.T @ n)
    return float(ev[0] / max(ev.sum(), 1e-12))


def leaf_problems(leaf: str, g: GraspGeometry, *, max_penetration: float = 0.001) -> list[str]:
    """Why the geometry ``g`` does not make the leaf ``leaf`` (empty list: it does).

    Restates the rules of analysis.md §4 for the true geometry, plus physical sanity: no
    penetration deeper than ``max_penetration`` and no hand segment inside the table or
    another object.
    """
    out = []
    if g.penetration > max_penetration:
        out.append(f"hand penetrates the object by {g.penetration * 1e3:.2f} mm")
    if g.clearance < 0.0005:
        out.append(f"hand within {g.clearance * 1e3:.2f} mm of the table or another object")
    t = g.touching
    palm = bool(t[0])
    thumb = bool(t[1:4].any())
    digits = g.digits()
    nondistal_fingers = [f for f in FINGER_NAMES if t[list(DIGIT_SEGMENTS[f][:2])].any()]
    if leaf == "none":
        if t.any():
            out.append(f"segments touch: {g.touching_names()}")
        return out
    if not t.any():
        return out + ["nothing touches"]
    # every leaf but the push (which slides its box on the table) lifts its object
    if leaf != "unknown" and not bears_weight(g.normal[t], (0, 0, 1), friction=HOLD_FRICTION):
        out.append(f"the contacts cannot bear the object's weight at friction {HOLD_FRICTION:g}")
    if leaf.startswith("volar."):
        if not palm:
            out.append("palm does not touch")
        frac = _axis_fraction(g)
        if leaf.startswith("volar.cylindrical"):
            if frac >= EIGEN_AXIS_FRACTION:
                out.append(f"normals not about one axis (lambda_min fraction {frac:.3f})")
            if leaf.endswith("type1") and thumb:
                out.append("thumb touches (type1 needs it off)")
            if leaf.endswith("type2") and not thumb:
                out.append("thumb does not touch (type2 needs it on)")
        elif frac < EIGEN_AXIS_FRACTION:
            out.append(f"normals not spread in 3D (lambda_min fraction {frac:.3f})")
        return out
    if palm:
        out.append("palm touches (non-volar grasp)")
    lateral = (
        set(digits) == {"thumb", "index"}
        and t[3]
        and any(t[s] and g.on_side[s - 1] for s in (4, 5))
    )
    if leaf == "nonvolar.composite.lateral_pinch":
        if not lateral:
            out.append(f"not a lateral pinch: digits {digits}, touching {g.touching_names()}")
        return out
    if leaf == "nonvolar.composite.hook":
        if thumb:
            out.append("thumb touches (hook needs it off)")
        if len(nondistal_fingers) < 2:
            out.append(f"fewer than 2 fingers touch with non-distal segments: {nondistal_fingers}")
        return out
    if leaf == "unknown":
        if thumb or len(nondistal_fingers) >= 2:
            out.append(f"a rule fits: thumb {thumb}, non-distal fingers {nondistal_fingers}")
        return out
    if not thumb:
        out.append("thumb does not touch")
    if lateral:
        out.append("geometry is a lateral pinch")
    only_distal = not np.delete(t, [0, *DISTAL]).any()
    if leaf == "nonvolar.composite.prismatic_pinch":
        if only_distal:
            out.append("only distal segments touch (a fingertip grasp)")
        return out
    if not only_distal:
        extra = [n for n, x in zip(SEGMENT_NAMES, t, strict=True) if x and n != "palm"]
        out.append(f"non-distal segments touch: {[n for n in extra if not n.endswith('dist')]}")
    n0 = len(digits)
    prism, circ = prismatic_and_circular_errors(g)
    if leaf.startswith("nonvolar.fingertip.prismatic."):
        want = int(leaf.rsplit(".", 1)[1])
        if n0 != want:
            out.append(f"{n0} digits touch, expected {want}")
        if n0 > 2 and not prism < circ:
            out.append(f"circular fits better (prismatic {prism:.3f}, circular {circ:.3f})")
    elif leaf.startswith("nonvolar.fingertip.circular."):
        if not circ < prism:
            out.append(f"prismatic fits better (prismatic {prism:.3f}, circular {circ:.3f})")
        if leaf.endswith("tripod") and n0 != 3:
            out.append(f"{n0} digits touch, expected 3")
        if leaf.endswith("disc") and n0 < 4:
            out.append(f"{n0} digits touch, expected >= 4")
    else:
        out.append(f"unknown leaf {leaf!r}")
    return out


# --------------------------------------------------------------------------------------------
# closing the hand


@dataclass(frozen=True)
class _Step:
    """One closing stage: move ``delta`` (glove, rad) or ``shift`` (W, m) until ``segs``
    come within ``stop`` m of anything (object, table, other objects)."""

    segs: tuple[int, ...]
    stop: float
    delta: np.ndarray | None = None
    shift: np.ndarray | None = None
    guard: tuple[int, ...] = ()  # segments that stop the step before they penetrate
    # Alternatives: closing directions tried in turn; the first that brings segment ``want``
    # onto the target (within 2 mm) is kept.
    alternatives: tuple[np.ndarray, ...] = ()
    want: int = -1


@dataclass(frozen=True)
class _Plan:
    T_W_H: np.ndarray
    glove: np.ndarray
    steps: tuple[_Step, ...]
    open_glove: np.ndarray
    approach_W: np.ndarray
    extra: dict = field(default_factory=dict)


def _sweep(model, glove, T_W_H, step: _Step, sdf, n: int = 48, refine: int = 24):
    """First configuration along a step whose segments reach ``step.stop`` (grid + refine)."""

    def configs(s: np.ndarray):
        if step.delta is not None:
            return glove[None] + s[:, None] * step.delta[None], np.broadcast_to(
                T_W_H, (len(s), 4, 4)
            )
        T = np.repeat(T_W_H[None], len(s), axis=0)
        T[:, :3, 3] += s[:, None] * step.shift[None]
        return np.repeat(glove[None], len(s), axis=0), T

    def dist(s: np.ndarray) -> np.ndarray:
        G, T = configs(s)
        d, _ = segment_distances(hand_segments_W(model, G, T), sdf)
        out = d[:, list(step.segs)].min(axis=1)
        if step.guard:
            # A guarded segment about to penetrate ends the step like a contact.
            out = np.where(d[:, list(step.guard)].min(axis=1) < 0.0003, -1.0, out)
        return out

    s = np.linspace(0.0, 1.0, n)
    d = dist(s)
    hit = np.flatnonzero(d <= step.stop)
    if len(hit) == 0:
        G, T = configs(s[-1:])
        return G[0], T[0]
    i = hit[0]
    if i == 0:
        return glove, T_W_H
    s2 = np.linspace(s[i - 1], s[i], refine)
    d2 = dist(s2)
    j = int(np.flatnonzero(d2 <= step.stop)[0])
    G, T = configs(s2[j : j + 1])
    return G[0], T[0]


def _frame(x: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Rotation with first axis along ``x`` and third as close to ``z`` as possible."""
    x = _unit(np.asarray(x, float))
    z = np.asarray(z, float)
    z = _unit(z - (z @ x) * x)
    return np.column_stack([x, np.cross(z, x), z])


def _pose_from_point(R_W_H: np.ndarray, p_W: np.ndarray, p_H: np.ndarray) -> np.ndarray:
    """T_W_H with rotation R_W_H that maps the hand point p_H onto the world point p_W."""
    return make_transform(R_W_H, p_W - R_W_H @ p_H)


def _toward_subject(v: np.ndarray) -> np.ndarray:
    """Flip a horizontal direction so it points away from the subject (world +y side)."""
    return v if v[1] >= 0 else -v


# Preset pieces, degrees.
def _open_fingers(rng, spread=(10, 18)) -> dict:
    a = rng.uniform(*spread, 3)
    return dict(
        index_mcp=rng.uniform(-5, 5),
        index_pip=rng.uniform(3, 10),
        middle_mcp=rng.uniform(-5, 5),
        middle_pip=rng.uniform(3, 10),
        ring_mcp=rng.uniform(-3, 6),
        ring_pip=rng.uniform(3, 12),
        little_mcp=rng.uniform(-3, 8),
        little_pip=rng.uniform(5, 12),
        middle_index_abduction=a[0],
        ring_middle_abduction=a[1],
        little_ring_abduction=a[2],
    )


def _open_glove(rng, thumb_rotate: float, **extra) -> np.ndarray:
    d = _open_fingers(rng)
    d.update(
        thumb_rotate=thumb_rotate,
        thumb_abduction=rng.uniform(35, 50),
        thumb_mcp=rng.uniform(0, 8),
        thumb_ip=rng.uniform(0, 8),
        palm_arch=rng.uniform(0, 6),
    )
    d.update(extra)
    return glove_deg(**d)


def _finger_steps(fingers, mode: str, stop: float, rng, ratio=(0.35, 0.9)) -> list[_Step]:
    """Closing stages for fingers: 'power' (MCP then PIP) or 'precision' (coupled, MCP at
    ``ratio`` of the PIP's pace)."""
    steps = []
    for f in fingers:
        segs = DIGIT_SEGMENTS[f]
        if mode == "power":
            steps.append(_Step(segs, stop, delta=glove_deg(**{f"{f}_mcp": rng.uniform(85, 95)})))
            steps.append(_Step(segs[1:], stop, delta=glove_deg(**{f"{f}_pip": 110.0})))
        else:
            r = rng.uniform(*ratio)
            steps.append(
                _Step(segs, stop, delta=glove_deg(**{f"{f}_mcp": 90.0 * r, f"{f}_pip": 110.0}))
            )
    return steps


def _thumb_step(stop: float, mcp: float = 60.0, ip: float = 70.0, **extra) -> _Step:
    return _Step(
        DIGIT_SEGMENTS["thumb"][1:], stop, delta=glove_deg(thumb_mcp=mcp, thumb_ip=ip, **extra)
    )


def _standoff_steps(digits, rng, lo=0.016, hi=0.026) -> list[_Step]:
    """Digits that must not touch close in sympathy and stop short of the object."""
    steps = []
    for dgt in digits:
        stop = rng.uniform(lo, hi)
        if dgt == "thumb":
            steps.append(_thumb_step(stop, 45.0, 45.0))
        else:
            steps.append(
                _Step(
                    DIGIT_SEGMENTS[dgt],
                    stop,
                    delta=glove_deg(**{f"{dgt}_mcp": 70, f"{dgt}_pip": 90}),
                )
            )
    return steps


# --------------------------------------------------------------------------------------------
# plans per leaf


def _plan_cylinder_side(rng, model, scene, target, leaf):
    hl, hb, ht = model.hand_length, model.hand_breadth, model.palm_half_thickness
    R, Hc = target.shape.dims["radius"], target.shape.dims["height"]
    T_W_O = target.T_W_O
    a = np.pi / 2 + rng.uniform(-0.8, 0.8)
    u = np.array([np.cos(a), np.sin(a), 0.0])  # hand -> object, horizontal
    tilt = np.radians(rng.uniform(-8, 8))
    y = rot_about(u, tilt) @ np.array([0.0, 0.0, 1.0])
    R_W_H = _frame(np.cross(y, -u), -u)
    lo = 0.40 * hb + 0.03
    hi = Hc - (0.55 * hb + 0.03 if leaf.endswith("type2") else 0.3 * hb + 0.02)
    h = rng.uniform(lo, max(lo, hi))
    axis_W = T_W_O[:3, 3] + np.array([0.0, 0.0, h])
    g = rng.uniform(0.0006, 0.0012)
    if leaf == "volar.cylindrical.type1":
        x_c = rng.uniform(0.36, 0.42) * hl
    elif leaf == "none":
        x_c, g = rng.uniform(0.30, 0.38) * hl, rng.uniform(0.018, 0.03)
    else:
        x_c = rng.uniform(0.30, 0.38) * hl
    # The thumb goes palmar beside the cylinder's proximal side: keep it clear of the preset.
    x_c = max(x_c, R + 0.032 * hb / 0.085)
    T_W_H = _pose_from_point(R_W_H, axis_W, np.array([x_c, 0.0, -(ht + R + g)]))
    fingers = dict(
        index_mcp=0,
        index_pip=5,
        middle_mcp=0,
        middle_pip=5,
        ring_mcp=0,
        ring_pip=5,
        little_mcp=0,
        little_pip=5,
        middle_index_abduction=rng.uniform(0, 6),
        ring_middle_abduction=rng.uniform(0, 6),
        little_ring_abduction=rng.uniform(0, 8),
    )
    if leaf == "volar.cylindrical.type2":
        thumb = dict(thumb_rotate=rng.uniform(30, 55), thumb_abduction=rng.uniform(45, 65))
        steps = _finger_steps(FINGER_NAMES, "power", g, rng) + [_thumb_step(0.001, 80, 80)]
    elif leaf == "volar.cylindrical.type1":
        thumb = dict(thumb_rotate=rng.uniform(-45, -25), thumb_abduction=rng.uniform(25, 55))
        steps = _finger_steps(FINGER_NAMES, "power", g, rng) + _standoff_steps(["thumb"], rng)
    else:  # none: close near but not on
        thumb = dict(thumb_rotate=rng.uniform(30, 55), thumb_abduction=rng.uniform(45, 65))
        steps = _standoff_steps(("thumb",) + FINGER_NAMES, rng, 0.015, 0.03)
    glove = glove_deg(**fingers, **thumb, thumb_mcp=0, thumb_ip=0)
    open_g = _open_glove(rng, thumb["thumb_rotate"])
    return _Plan(T_W_H, glove, tuple(steps), open_g, u)


def rot_about(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation matrix (3, 3) about an axis (made unit) by ``angle`` rad."""
    return axis_angle_matrices(_unit(np.asarray(axis, float)), angle)


def _plan_sphere(rng, model, scene, target, leaf):
    hl, hb, ht = model.hand_length, model.hand_breadth, model.palm_half_thickness
    R = target.shape.dims["radius"]
    c = target.T_W_O[:3, 3] + np.array([0.0, 0.0, R])
    a = np.pi / 2 + rng.uniform(-0.7, 0.7)
    x = np.array([np.cos(a), np.sin(a), 0.0])
    R_W_H = (
        _frame(x, [0, 0, 1])
        @ rot_y(np.radians(rng.uniform(0, 12)))
        @ rot_x(np.radians(rng.uniform(-8, 8)))
    )
    x_c, y_c = rng.uniform(0.26, 0.36) * hl, rng.uniform(-0.12, 0.05) * hb
    g = rng.uniform(0.0006, 0.0012)
    T_W_H = _pose_from_point(R_W_H, c, np.array([x_c, y_c, -(ht + R + g)]))
    spread = rng.uniform(8, 20, 3)
    glove = glove_deg(
        middle_index_abduction=spread[0],
        ring_middle_abduction=spread[1],
        little_ring_abduction=spread[2],
        palm_arch=rng.uniform(5, 15),
        thumb_rotate=-30,
        thumb_abduction=40,
        index_pip=5,
        middle_pip=5,
        ring_pip=5,
        little_pip=5,
    )
    steps = _finger_steps(FINGER_NAMES, "power", g, rng)
    return _Plan(
        T_W_H,
        glove,
        tuple(steps),
        _open_glove(rng, 20.0),
        np.array([0.0, 0.0, -1.0]),
        extra={"thumb_grid": {"fingers": FINGER_NAMES, "tip_only": False}},
    )


def _topdown(rng, model, x_dir, ref_W, ref_H, pitch=(0, 15), roll=(-6, 6)):
    R_W_H = (
        _frame(x_dir, [0, 0, 1])
        @ rot_y(np.radians(rng.uniform(*pitch)))
        @ rot_x(np.radians(rng.uniform(*roll)))
    )
    return _pose_from_point(R_W_H, ref_W, ref_H)


def _precision_preset(rng, fingers_in, abduction: dict | None = None, thumb=None) -> np.ndarray:
    d = dict(
        index_mcp=0,
        index_pip=3,
        middle_mcp=0,
        middle_pip=3,
        ring_mcp=0,
        ring_pip=3,
        little_mcp=0,
        little_pip=3,
        middle_index_abduction=rng.uniform(0, 8),
        ring_middle_abduction=rng.uniform(0, 8),
        little_ring_abduction=rng.uniform(0, 8),
        thumb_rotate=-30,
        thumb_abduction=40,
    )
    for f in FINGER_NAMES:
        if f not in fingers_in:
            d[f"{f}_mcp"], d[f"{f}_pip"] = rng.uniform(0, 8), rng.uniform(3, 12)
    d.update(abduction or {})
    d.update(thumb or {})
    return glove_deg(**d)


def _plan_box_prismatic(rng, model, scene, target, leaf):
    hl, hb, ht = model.hand_length, model.hand_breadth, model.palm_half_thickness
    n = int(leaf.rsplit(".", 1)[1])
    fingers_in = FINGER_NAMES[: n - 1]
    sx, sy, sz = target.shape.dims["size"]
    T_W_O = target.T_W_O
    x_dir = _toward_subject(T_W_O[:3, 0])
    x_far = rng.uniform(0.40, 0.70) * hl
    clr = rng.uniform(0.02, 0.05)
    y_c = np.mean([_MCP_Y[f] for f in fingers_in]) * hb + rng.uniform(-0.04, 0.04) * hb
    top = T_W_O[:3, 3] + sz * T_W_O[:3, 2]
    T_W_H = _topdown(
        rng, model, x_dir, top, np.array([x_far - sx / 2, y_c, -(ht + clr)]), pitch=(-10, 25)
    )
    adduct = {"middle_index_abduction": rng.uniform(-4, 6)} if n > 2 else {}
    glove = _precision_preset(rng, fingers_in, adduct)
    others = [f for f in FINGER_NAMES if f not in fingers_in]
    steps = _finger_steps(fingers_in, "precision", 0.001, rng) + _standoff_steps(others, rng)
    return _Plan(
        T_W_H,
        glove,
        tuple(steps),
        _open_glove(rng, 20.0),
        np.array([0.0, 0.0, -1.0]),
        extra={"thumb_grid": {"fingers": tuple(fingers_in), "tip_only": True}},
    )


def _plan_disc(rng, model, scene, target, leaf, fingers_in=None, cap_axis_height=None):
    hl, hb, ht = model.hand_length, model.hand_breadth, model.palm_half_thickness
    R, Hd = target.shape.dims["radius"], target.shape.dims["height"]
    tripod = leaf.endswith("tripod")
    if fingers_in is None:
        fingers_in = ("index", "middle") if tripod else FINGER_NAMES[: int(rng.integers(3, 5))]
    a = np.pi / 2 + rng.uniform(-0.6, 0.6)
    x_dir = np.array([np.cos(a), np.sin(a), 0.0])
    x_far = rng.uniform(0.40, 0.70) * hl
    clr = rng.uniform(0.02, 0.05)
    if tripod:
        y_c = rng.uniform(0.08, 0.16) * hb
        abd = {"middle_index_abduction": rng.uniform(8, 22)}
    else:
        y_c = np.mean([_MCP_Y[f] for f in fingers_in]) * hb + rng.uniform(-0.05, 0.05) * hb
        abd = {
            "middle_index_abduction": rng.uniform(-2, 10),
            "ring_middle_abduction": rng.uniform(-2, 10),
            "little_ring_abduction": rng.uniform(-2, 10),
        }
    top = target.T_W_O[:3, 3] + Hd * target.T_W_O[:3, 2]
    T_W_H = _topdown(
        rng, model, x_dir, top, np.array([x_far - R, y_c, -(ht + clr)]), pitch=(-10, 25)
    )
    glove = _precision_preset(rng, fingers_in, abd)
    others = [f for f in FINGER_NAMES if f not in fingers_in]
    steps = _finger_steps(fingers_in, "precision", 0.001, rng) + _standoff_steps(others, rng)
    return _Plan(
        T_W_H,
        glove,
        tuple(steps),
        _open_glove(rng, 20.0),
        np.array([0.0, 0.0, -1.0]),
        extra={"thumb_grid": {"fingers": tuple(fingers_in), "tip_only": True}},
    )


def _plan_stick(rng, model, scene, target, leaf):
    hl, hb, ht = model.hand_length, model.hand_breadth, model.palm_half_thickness
    L, w, _ = target.shape.dims["size"]
    T_W_O = target.T_W_O
    x_dir = _toward_subject(T_W_O[:3, 1])
    frac = rng.uniform(0.58, 0.64)
    R_W_H0 = _frame(x_dir, [0, 0, 1])
    # The stick's longer part goes toward the little finger (-y of H): its end is inserted.
    # Which end of the stick (sign along O's x) lies toward the little finger (-y of H).
    low_end = -1.0 if (R_W_H0.T @ T_W_O[:3, 0])[1] > 0 else 1.0
    y_c = -0.075 * hb - (frac - 0.5) * L
    x_far = rng.uniform(0.45, 0.70) * hl
    clr = rng.uniform(0.015, 0.045)
    top = T_W_O[:3, 3] + w * T_W_O[:3, 2]
    T_W_H = _topdown(
        rng,
        model,
        x_dir,
        top,
        np.array([x_far - w / 2, y_c, -(ht + clr)]),
        pitch=(0, 10),
        roll=(-3, 3),
    )
    glove = _precision_preset(
        rng,
        FINGER_NAMES,
        {
            "middle_index_abduction": rng.uniform(-3, 3),
            "ring_middle_abduction": rng.uniform(-3, 3),
            "little_ring_abduction": rng.uniform(-3, 3),
        },
    )
    steps = []
    for f in FINGER_NAMES:
        # Each finger finds its own MCP:PIP pace that brings its tip onto the stick.
        segs = DIGIT_SEGMENTS[f]
        alts = tuple(
            glove_deg(**{f"{f}_mcp": 90.0 * r, f"{f}_pip": 110.0})
            for r in rng.permutation(np.linspace(0.05, 1.0, 12))
        )
        steps.append(_Step(segs, 0.001, alternatives=alts, want=segs[2]))
    return _Plan(
        T_W_H,
        glove,
        tuple(steps),
        _open_glove(rng, 20.0),
        np.array([0.0, 0.0, -1.0]),
        extra={
            "frac": frac,
            "low_end": low_end,
            "thumb_grid": {"fingers": FINGER_NAMES, "tip_only": False},
        },
    )


def _plan_hook(rng, model, scene, target, leaf):
    _hl, hb, _ht = model.hand_length, model.hand_breadth, model.palm_half_thickness
    dims = target.shape.dims
    bz, ph, bar = dims["body"][2], dims["post_height"], dims["bar"]
    T_W_O = target.T_W_O
    m, pip0 = rng.uniform(0, 20), rng.uniform(35, 45)
    glove = glove_deg(
        index_mcp=m,
        middle_mcp=m,
        ring_mcp=m,
        little_mcp=m,
        index_pip=pip0,
        middle_pip=pip0,
        ring_pip=pip0,
        little_pip=pip0,
        middle_index_abduction=rng.uniform(0, 4),
        ring_middle_abduction=rng.uniform(0, 4),
        little_ring_abduction=rng.uniform(0, 4),
        thumb_rotate=rng.uniform(-40, -20),
        thumb_abduction=rng.uniform(15, 35),
    )
    kp = glove_to_keypoints_H(glove, model)
    # The bar lies on the pad side of the middle phalanges, clear of every finger (checked in
    # the x-z plane of H, the bar running along y).
    a2, b2 = kp[[6, 10, 14, 18]][:, [0, 2]], kp[[7, 11, 15, 19]][:, [0, 2]]
    d2 = (b2[1] - a2[1]) / np.linalg.norm(b2[1] - a2[1])
    pad2 = np.array([d2[1], -d2[0]])
    pad2 = pad2 if pad2[1] < 0 or pad2[0] < 0 else -pad2
    c = a2[1] + rng.uniform(0.2, 0.8) * (b2[1] - a2[1])
    need = bar / 2 * np.sqrt(2) + 0.0095 + rng.uniform(0.001, 0.006)
    for _ in range(60):
        t = np.clip(np.sum((c - a2) * (b2 - a2), 1) / np.sum((b2 - a2) ** 2, 1), 0, 1)
        gap = np.linalg.norm(a2 + t[:, None] * (b2 - a2) - c, axis=1).min()
        base = kp[[5, 9, 13, 17]][:, [0, 2]]
        t1 = np.clip(np.sum((c - base) * (a2 - base), 1) / np.sum((a2 - base) ** 2, 1), 0, 1)
        gap = min(gap, np.linalg.norm(base + t1[:, None] * (a2 - base) - c, axis=1).min())
        if gap >= need:
            break
        c = c + 0.001 * pad2
    centre_H = np.array([c[0], -0.075 * hb, c[1]])
    # The bar (O's x) along H's y; fingers point down with a tilt.
    sgn = 1.0 if rng.random() < 0.5 else -1.0
    y_W = sgn * T_W_O[:3, 0]
    tilt = np.radians(rng.uniform(-15, 15))
    x_W = rot_about(y_W, tilt) @ np.array([0.0, 0.0, -1.0])
    R_W_H = _frame(x_W, np.cross(x_W, y_W))
    bar_W = T_W_O[:3, 3] + (bz + ph + bar / 2) * T_W_O[:3, 2]
    T_W_H = _pose_from_point(R_W_H, bar_W, centre_H)
    steps = []
    for f in FINGER_NAMES:
        steps.append(_Step(DIGIT_SEGMENTS[f][1:], 0.001, delta=glove_deg(**{f"{f}_pip": 95.0})))
    steps += _standoff_steps(["thumb"], rng)
    open_g = _open_glove(rng, 0.0)
    return _Plan(T_W_H, glove, tuple(steps), open_g, R_W_H @ np.array([0.0, 0.0, -1.0]))


def _plan_push(rng, model, scene, target, leaf):
    """A single finger pushing a box: index tip on a side face, no thumb, no palm."""
    _hl, _hb, _ht = model.hand_length, model.hand_breadth, model.palm_half_thickness
    sx, sy, sz = target.shape.dims["size"]
    T_W_O = target.T_W_O
    x_dir = _toward_subject(T_W_O[:3, 0])
    face_sign = 1.0 if x_dir @ T_W_O[:3, 0] > 0 else -1.0
    glove = glove_deg(
        index_mcp=rng.uniform(5, 25),
        index_pip=rng.uniform(5, 20),
        middle_mcp=80,
        middle_pip=100,
        ring_mcp=85,
        ring_pip=100,
        little_mcp=85,
        little_pip=95,
        middle_index_abduction=rng.uniform(0, 5),
        thumb_rotate=rng.uniform(40, 60),
        thumb_abduction=rng.uniform(-10, 5),
        thumb_mcp=rng.uniform(10, 30),
        thumb_ip=rng.uniform(10, 30),
    )
    R_W_H = _frame(x_dir, [0, 0, 1]) @ rot_y(np.radians(rng.uniform(20, 40)))
    tip_H = glove_to_keypoints_H(glove, model)[8]
    face_W = (
        T_W_O[:3, 3]
        - face_sign * (sx / 2) * T_W_O[:3, 0]
        + rng.uniform(0.4, 0.6) * sz * T_W_O[:3, 2]
    )
    back = rng.uniform(0.02, 0.03)
    T_W_H = _pose_from_point(R_W_H, face_W - back * x_dir, tip_H)
    steps = [_Step(DIGIT_SEGMENTS["index"], 0.001, shift=(back + 0.02) * x_dir)]
    return _Plan(T_W_H, glove, tuple(steps), glove.copy(), x_dir, extra={"push_dir": x_dir})


def _plan_lateral(rng, model, scene, target, leaf):
    """Key grip: the key's face against the radial side of the index's middle phalanx."""
    kx, ky, kz = target.shape.dims["size"]
    m_, p_ = rng.uniform(40, 60), rng.uniform(70, 90)
    glove = glove_deg(
        index_mcp=m_,
        index_pip=p_,
        middle_mcp=rng.uniform(65, 80),
        middle_pip=rng.uniform(85, 100),
        ring_mcp=rng.uniform(70, 85),
        ring_pip=rng.uniform(85, 100),
        little_mcp=rng.uniform(70, 85),
        little_pip=rng.uniform(85, 100),
        middle_index_abduction=0.0,
        thumb_rotate=0,
        thumb_abduction=40,
    )
    kp = glove_to_keypoints_H(glove, model)
    r_mid = model.capsule_radii[4]
    pip, dip = kp[6], kp[7]
    d = _unit(dip - pip)
    e = np.array([d[2], 0.0, -d[0]])
    e_up = e if e @ np.array([1.0, 0.0, -1.0]) < 0 else -e
    mid = pip + rng.uniform(0.4, 0.65) * (dip - pip)
    y_face = mid[1] + r_mid + rng.uniform(0.0006, 0.0012)
    top_H = mid + e_up * rng.uniform(0.006, 0.012)
    z_O = e_up
    y_O = np.array([0.0, 1.0, 0.0])
    x_O = np.cross(y_O, z_O)
    R_H_O = np.column_stack([x_O, y_O, z_O])
    origin_H = top_H - kz * z_O
    origin_H[1] = y_face + ky / 2
    T_H_O = make_transform(R_H_O, origin_H)
    T_W_H = target.T_W_O @ invert_transform(T_H_O)
    return _Plan(
        T_W_H,
        glove,
        (),
        _open_glove(rng, 10.0),
        -target.T_W_O[:3, 2],
        extra={
            "thumb_grid": {
                "fingers": ("index",),
                "tip_only": False,
                "side_normal": T_W_H[:3, 1].copy(),
            }
        },
    )


def _finger_precheck(leaf: str, g: GraspGeometry, fingers) -> list[str]:
    """Problems of the fingers alone, before the thumb is placed."""
    t = g.touching
    out = []
    others = [f for f in FINGER_NAMES if f not in fingers]
    if any(t[list(DIGIT_SEGMENTS[f])].any() for f in others):
        out.append(f"an uninvolved finger touches: {g.touching_names()}")
    if leaf.startswith("volar."):
        if not t[0]:
            out.append("palm does not touch")
        if sum(t[list(DIGIT_SEGMENTS[f])].any() for f in fingers) < 3:
            out.append("fewer than 3 fingers touch")
        return out
    if t[0]:
        out.append("palm touches")
    if leaf == "nonvolar.composite.lateral_pinch":
        if not any(t[s] and g.on_side[s - 1] for s in (4, 5)):
            out.append("index middle/proximal segment not on its side")
        return out
    missing = [f for f in fingers if not t[DIGIT_SEGMENTS[f][2]]]
    if missing:
        out.append(f"fingertips do not touch: {missing}")
    if leaf.startswith("nonvolar.fingertip."):
        bad = [f for f in fingers if t[list(DIGIT_SEGMENTS[f][:2])].any()]
        if bad:
            out.append(f"non-distal segments touch: {bad}")
    return out


def _opposite_point(target: PlacedObject, p: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Where the line from surface point ``p`` into the object (along -n) leaves it again."""
    t = np.linspace(0.002, 0.3, 600)
    q = p[None] - t[:, None] * n[None]
    inside = target.sdf_W(q) < 0
    if not inside.any():
        return p
    last = int(np.flatnonzero(inside)[-1])
    return q[min(last + 1, len(q) - 1)]


_THUMB_JOINTS = [COL["thumb_rotate"], COL["thumb_abduction"], COL["thumb_mcp"], COL["thumb_ip"]]


def _thumb_distances(model, G, T_W_H, sdf):
    kp = apply_transform(T_W_H, glove_to_keypoints_H(G, model))
    t = np.linspace(0.0, 1.0, 13)
    a, b = kp[:, 1:4], kp[:, 2:5]
    pts = a[:, :, None] + t[None, None, :, None] * (b - a)[:, :, None]
    d = sdf(pts.reshape(-1, 3)).reshape(len(G), 3, len(t))
    i = np.argmin(d, axis=2)
    w = np.take_along_axis(pts, i[..., None, None].repeat(3, axis=3), axis=2)[:, :, 0]
    return d.min(axis=2) - model.capsule_radii[:3], w


def _thumb_grid(model, glove, T_W_H, target, scene, fingers, *, tip_only: bool, side_normal=None):
    """Place the thumb by search over its four joints.

    Keeps configurations whose distal segment touches the object (0.3-2 mm, no thumb segment
    penetrating, clear of the table and other objects; with ``tip_only`` the metacarpal and
    proximal segments stay beyond the contact tolerance) and picks the one whose contact lies
    nearest the point opposite the fingers' contacts.
    """
    geom = grasp_geometry(model, glove, T_W_H, target, scene)
    idx = [s for f in fingers for s in DIGIT_SEGMENTS[f] if geom.touching[s]]
    if not idx:
        return None
    c_f = geom.contact[idx].mean(axis=0)
    n_f = _unit(geom.normal[idx].mean(axis=0))
    c_f = c_f - target.sdf_W(c_f[None])[0] * n_f
    desired = _opposite_point(target, c_f, n_f)

    def sdf_ob(p):
        return scene.obstacle_sdf(p, exclude=(target.shape.name,))

    def evaluate(grid):
        G = np.repeat(glove[None], len(grid), axis=0)
        G[:, _THUMB_JOINTS] = grid
        d, w = _thumb_distances(model, G, T_W_H, target.sdf_W)
        ob, _ = _thumb_distances(model, G, T_W_H, sdf_ob)
        ok = (d[:, 2] >= 0.0003) & (d[:, 2] <= 0.002) & (d.min(axis=1) >= 0.0002)
        ok &= ob.min(axis=1) > 0.003
        if tip_only:
            ok &= d[:, :2].min(axis=1) > CONTACT_TOLERANCE + 0.002
        if side_normal is not None:
            nrm = sdf_gradient(target.sdf_W, w[:, 2])
            ok &= nrm @ side_normal > 0.9
        score = np.linalg.norm(w[:, 2] - desired, axis=1)
        score[~ok] = np.inf
        return G, score

    axes = [
        np.radians(np.arange(lo, hi + 1e-9, st))
        for lo, hi, st in ((-20, 100, 8), (-30, 70, 8), (0, 64, 8), (0, 70, 10))
    ]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 4)
    G, score = evaluate(grid)
    k = int(np.argmin(score))
    if not np.isfinite(score[k]):
        return None
    fine = np.radians(np.arange(-4.0, 4.01, 2.0))
    local = np.stack(np.meshgrid(fine, fine, fine, fine, indexing="ij"), axis=-1).reshape(-1, 4)
    G2, score2 = evaluate(grid[k] + local)
    k2 = int(np.argmin(score2))
    return G2[k2] if score2[k2] < score[k] else G[k]


_PLANS = {
    "volar.cylindrical.type1": _plan_cylinder_side,
    "volar.cylindrical.type2": _plan_cylinder_side,
    "none": _plan_cylinder_side,
    "volar.spherical": _plan_sphere,
    "nonvolar.fingertip.prismatic.2": _plan_box_prismatic,
    "nonvolar.fingertip.prismatic.3": _plan_box_prismatic,
    "nonvolar.fingertip.prismatic.4": _plan_box_prismatic,
    "nonvolar.fingertip.prismatic.5": _plan_box_prismatic,
    "nonvolar.fingertip.circular.tripod": _plan_disc,
    "nonvolar.fingertip.circular.disc": _plan_disc,
    "nonvolar.composite.prismatic_pinch": _plan_stick,
    "nonvolar.composite.hook": _plan_hook,
    "nonvolar.composite.lateral_pinch": _plan_lateral,
    "unknown": _plan_push,
}


@dataclass(frozen=True)
class Grasp:
    """A synthesized grasp.

    Attributes
    ----------
    leaf : str
        Taxonomy leaf id (analysis.md §4) that the geometry satisfies.
    target : str
        Name of the grasped object.
    T_W_H : (4, 4) float
        Hand pose at the grasp.
    glove : (18,) float
        Glove angles at the grasp, rad.
    open_glove : (18,) float
        Preshape (open hand) used during the approach, rad.
    approach_W : (3,) float
        Unit direction in which the hand moves during the last part of the approach.
    geometry : GraspGeometry
    extra : dict
        Plan details (e.g. the stick's grip fraction, the push direction).
    """

    leaf: str
    target: str
    T_W_H: np.ndarray
    glove: np.ndarray
    open_glove: np.ndarray
    approach_W: np.ndarray
    geometry: GraspGeometry
    extra: dict = field(default_factory=dict)


def synthesize_grasp(
    leaf: str,
    scene: Scene,
    target_name: str,
    model: HandModel,
    rng: np.random.Generator,
    *,
    max_tries: int = 80,
    accept: Callable[[GraspGeometry], list[str]] | None = None,
    label_margin: float = 0.0,
) -> Grasp:
    """Synthesize a grasp of ``leaf`` on object ``target_name`` of ``scene``.

    Plans are drawn from ``rng`` until one closes into a geometry that satisfies the leaf
    (:func:`leaf_problems`) and, if given, ``accept`` (extra scenario requirements, returning
    a list of problems). With ``label_margin`` > 0 (m) the leaf must also hold with the
    contact tolerance moved by that much either way: no segment sits on the threshold.

    Raises
    ------
    SimulationError
        If no plan succeeds in ``max_tries`` draws (the message gives the last problems).
    """
    if leaf not in _PLANS:
        raise SimulationError(f"no grasp plan for leaf {leaf!r}; expected one of {LEAVES}")
    target = scene.get(target_name)

    def sdf_all(p: np.ndarray) -> np.ndarray:
        return np.minimum(target.sdf_W(p), scene.obstacle_sdf(p, exclude=(target_name,)))

    problems: list[str] = []
    for _ in range(max_tries):
        plan = _PLANS[leaf](rng, model, scene, target, leaf)
        glove, T = plan.glove.copy(), plan.T_W_H.copy()
        # The preset itself must be free of the object and the table.
        d0, _ = segment_distances(hand_segments_W(model, glove, T), sdf_all)
        if d0.min() < 0.0:
            worst = SEGMENT_NAMES[int(np.argmin(d0[0]))]
            problems = [f"preset penetrates by {-d0.min() * 1e3:.1f} mm ({worst})"]
            continue
        for step in plan.steps:
            if step.alternatives:
                for delta in step.alternatives:
                    alt = dataclasses.replace(step, delta=delta, alternatives=())
                    g2, T2 = _sweep(model, glove, T, alt, sdf_all)
                    d2, _ = segment_distances(hand_segments_W(model, g2, T2), target.sdf_W)
                    if d2[0, step.want] <= 0.002:
                        break
                glove, T = g2, T2
            else:
                glove, T = _sweep(model, glove, T, step, sdf_all)
        thumb = plan.extra.get("thumb_grid")
        if thumb is not None:
            pre = grasp_geometry(model, glove, T, target, scene)
            pre_problems = _finger_precheck(leaf, pre, thumb["fingers"])
            if pre_problems:
                problems = pre_problems
                continue
            g_thumb = _thumb_grid(
                model,
                glove,
                T,
                target,
                scene,
                thumb["fingers"],
                tip_only=thumb["tip_only"],
                side_normal=thumb.get("side_normal"),
            )
            if g_thumb is None:
                problems = ["no thumb placement opposite the fingers"]
                continue
            glove = g_thumb
        geom = grasp_geometry(model, glove, T, target, scene)
        problems = leaf_problems(leaf, geom)
        if label_margin > 0 and not problems:
            for tol in (CONTACT_TOLERANCE - label_margin, CONTACT_TOLERANCE + label_margin):
                moved = dataclasses.replace(geom, touching=geom.distance <= tol)
                problems += [f"at {tol * 1e3:.0f} mm: {p}" for p in leaf_problems(leaf, moved)]
        if accept is not None:
            problems += accept(geom)
        if not problems:
            return Grasp(
                leaf,
                target_name,
                T,
                glove,
                plan.open_glove,
                _unit(plan.approach_W),
                geom,
                dict(plan.extra),
            )
    raise SimulationError(
        f"no {leaf} grasp of {target_name!r} found in {max_tries} tries; last problems: {problems}"
    )


# --------------------------------------------------------------------------------------------
# screwing: the fingertips turn a cap about its axis


def screw_configurations(
    model: HandModel,
    grasp: Grasp,
    cap: PlacedObject,
    scene: Scene,
    thetas: np.ndarray,
    *,
    gap: float = 0.001,
) -> np.ndarray:
    """Glove angles (m, 18) that keep the touching fingertips on the cap as it turns.

    For each angle the grasp's fingertip positions are rotated about the cap's axis by
    ``theta`` (rad, relative to the grasp) and each digit's joints are solved (least squares)
    to reach them with the hand frame fixed; each digit is then closed to contact (``gap``).
    A digit that cannot follow (the middle finger has no sideways joint) slides on the cap.
    """
    kp0 = apply_transform(grasp.T_W_H, glove_to_keypoints_H(grasp.glove, model))
    axis_p = cap.T_W_O[:3, 3]
    axis_d = cap.T_W_O[:3, 2]
    touching_digits = [
        d for d, s in DIGIT_SEGMENTS.items() if grasp.geometry.touching[list(s)].any()
    ]
    tips = {"thumb": 4, "index": 8, "middle": 12, "ring": 16, "little": 20}
    joints = {
        "thumb": ["thumb_rotate", "thumb_abduction", "thumb_mcp", "thumb_ip"],
        "index": ["middle_index_abduction", "index_mcp", "index_pip"],
        "middle": ["middle_mcp", "middle_pip"],
        "ring": ["ring_middle_abduction", "ring_mcp", "ring_pip"],
        "little": ["little_ring_abduction", "little_mcp", "little_pip"],
    }
    T_H_W = invert_transform(grasp.T_W_H)

    def sdf_all(p):
        return np.minimum(cap.sdf_W(p), scene.obstacle_sdf(p, exclude=(cap.shape.name,)))

    out = []
    for theta in np.atleast_1d(thetas):
        R = rot_about(axis_d, float(theta))
        g = grasp.glove.copy()
        for dgt in touching_digits:
            target_W = axis_p + R @ (kp0[tips[dgt]] - axis_p)
            target_H = apply_transform(T_H_W, target_W)
            idx = [COL[j] for j in joints[dgt]]

            def resid(x, idx=idx, dgt=dgt, target_H=target_H, g=g):
                gg = g.copy()
                gg[idx] = x
                return glove_to_keypoints_H(gg, model)[tips[dgt]] - target_H

            sol = least_squares(resid, g[idx], xtol=1e-10, ftol=1e-10, max_nfev=200)
            g[idx] = sol.x
            # Back off and close the digit onto the cap so it touches without penetrating.
            flex = [COL[j] for j in joints[dgt] if j.endswith(("mcp", "pip", "ip"))]
            back = np.zeros(len(g))
            back[flex] = np.radians(12.0)
            g_back = g - back
            segs = DIGIT_SEGMENTS[dgt] if dgt != "thumb" else DIGIT_SEGMENTS["thumb"][1:]
            g, _ = _sweep(model, g_back, grasp.T_W_H, _Step(segs, gap, delta=2 * back), sdf_all)
        out.append(g)
    return np.array(out)
