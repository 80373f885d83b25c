"""The kinematic hand model of hand-model.md (spec v1).

Glove readings (CyberGlove, 18 or 22 sensors) become the 21 hand keypoints in the hand frame H
by forward kinematics; keypoints (from the glove or from any tracker) become the 16 hand
segments (15 capsules and the palm slab) used for contact. Everything is vectorized over frames.

Frames: H has its origin at the wrist joint centre, +x distal along the middle metacarpal, +z
dorsal, +y = z × x (toward the thumb for a right hand). A left hand is the mirror image of the
right-hand model through the x–z plane of H.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from grasptrace.errors import GrasptraceError
from grasptrace.transforms import apply_transform, make_transform, rot_x, rot_y, rot_z

__all__ = [
    "KEYPOINT_NAMES",
    "TIP_INDICES",
    "GLOVE18_COLUMNS",
    "GLOVE22_COLUMNS",
    "SEGMENT_NAMES",
    "CAPSULE_NAMES",
    "CAPSULE_KEYPOINTS",
    "SEGMENT_WEIGHTS",
    "DIGIT_OF_SEGMENT",
    "HandModel",
    "HandSegments",
    "glove_columns",
    "glove_to_keypoints_H",
    "hand_frames_from_keypoints",
    "segments_from_keypoints",
]

KEYPOINT_NAMES: tuple[str, ...] = (
    "wrist",
    "thumb_cmc", "thumb_mcp", "thumb_ip", "thumb_tip",
    "index_mcp", "index_pip", "index_dip", "index_tip",
    "middle_mcp", "middle_pip", "middle_dip", "middle_tip",
    "ring_mcp", "ring_pip", "ring_dip", "ring_tip",
    "little_mcp", "little_pip", "little_dip", "little_tip",
)  # fmt: skip
KEYPOINT_INDEX = {name: i for i, name in enumerate(KEYPOINT_NAMES)}
TIP_INDICES: tuple[int, ...] = (4, 8, 12, 16, 20)
FINGERS: tuple[str, ...] = ("index", "middle", "ring", "little")
DIGITS: tuple[str, ...] = ("thumb",) + FINGERS

GLOVE18_COLUMNS: tuple[str, ...] = (
    "thumb_rotate", "thumb_mcp", "thumb_ip", "thumb_abduction",
    "index_mcp", "index_pip",
    "middle_mcp", "middle_pip", "middle_index_abduction",
    "ring_mcp", "ring_pip", "ring_middle_abduction",
    "little_mcp", "little_pip", "little_ring_abduction",
    "palm_arch", "wrist_pitch", "wrist_yaw",
)  # fmt: skip
GLOVE22_COLUMNS: tuple[str, ...] = (
    "thumb_rotate", "thumb_mcp", "thumb_ip", "thumb_abduction",
    "index_mcp", "index_pip", "index_dip",
    "middle_mcp", "middle_pip", "middle_dip", "middle_index_abduction",
    "ring_mcp", "ring_pip", "ring_dip", "ring_middle_abduction",
    "little_mcp", "little_pip", "little_dip", "little_ring_abduction",
    "palm_arch", "wrist_pitch", "wrist_yaw",
)  # fmt: skip

CAPSULE_NAMES: tuple[str, ...] = (
    "thumb_mc", "thumb_prox", "thumb_dist",
    "index_prox", "index_mid", "index_dist",
    "middle_prox", "middle_mid", "middle_dist",
    "ring_prox", "ring_mid", "ring_dist",
    "little_prox", "little_mid", "little_dist",
)  # fmt: skip
SEGMENT_NAMES: tuple[str, ...] = ("palm",) + CAPSULE_NAMES
SEGMENT_INDEX = {name: i for i, name in enumerate(SEGMENT_NAMES)}

# Keypoint indices (start, end) of each capsule's bone, in CAPSULE_NAMES order.
CAPSULE_KEYPOINTS: np.ndarray = np.array(
    [(1, 2), (2, 3), (3, 4)] + [(b + k, b + k + 1) for b in (5, 9, 13, 17) for k in range(3)],
    dtype=int,
)
CAPSULE_KEYPOINTS.setflags(write=False)

# Digit of each of the 16 segments ("palm" for the palm).
DIGIT_OF_SEGMENT: tuple[str, ...] = tuple(name.split("_")[0] for name in SEGMENT_NAMES)

_WEIGHT_BY_KIND = {"palm": 0.7, "mc": 0.5, "prox": 0.5, "mid": 0.7, "dist": 1.0}
SEGMENT_WEIGHTS: np.ndarray = np.array(
    [_WEIGHT_BY_KIND["palm"]] + [_WEIGHT_BY_KIND[n.split("_")[1]] for n in CAPSULE_NAMES]
)
SEGMENT_WEIGHTS.setflags(write=False)

# Capsule radii at the reference breadth 0.085 m, in CAPSULE_NAMES order.
_RADII_REF = np.array([0.012, 0.0105, 0.0095] + [0.0095, 0.0085, 0.0075] * 4)
_REFERENCE_BREADTH = 0.085
_PALM_THICKNESS_REF = 0.028

# Segment lengths as fractions of the hand length [Buchholz et al. 1992].
_THUMB_LENGTHS = (0.251, 0.196, 0.158)  # metacarpal, proximal, distal
_FINGER_LENGTHS = {
    "index": (0.265, 0.143, 0.097),
    "middle": (0.277, 0.170, 0.108),
    "ring": (0.259, 0.165, 0.107),
    "little": (0.206, 0.117, 0.093),
}
# Base joints in H: (x / HL, y / HB).
_THUMB_CMC = (0.073, 0.196)
_FINGER_MCP = {
    "index": (0.447, 0.251),
    "middle": (0.446, 0.0),
    "ring": (0.409, -0.206),
    "little": (0.368, -0.402),
}
_THUMB_REST_ABDUCTION = np.deg2rad(30.0)  # theta0 [ours]
_THUMB_REST_ROLL = np.deg2rad(45.0)  # rho0 [ours]
_DIP_PIP_COUPLING = 2.0 / 3.0
# Palm corners near the wrist (x / HL, y / HB) for a right hand.
_PALM_ULNAR = (0.05, -0.35)
_PALM_RADIAL = (0.05, 0.25)


# The hand's size: defaults (a mid-sized adult hand) and the accepted ranges, m, exclusive.
# One definition for the hand model, the recording reader and the importers. The ranges are
# wide on purpose (a child's hand to a gloved one), only to catch other units or typos.
HAND_LENGTH_DEFAULT = 0.19
HAND_BREADTH_DEFAULT = 0.085
HAND_SIZE_RANGES = {"hand_length": (0.05, 0.5), "hand_breadth": (0.03, 0.3)}


def hand_size_problem(name: str, value) -> str | None:
    """Why ``value`` is not an acceptable ``hand_length`` / ``hand_breadth`` (None if it is)."""
    lo, hi = HAND_SIZE_RANGES[name]
    ok = isinstance(value, int | float) and not isinstance(value, bool)
    if ok and np.isfinite(value) and lo < value < hi:
        return None
    return f"expected a number of metres between {lo:g} and {hi:g}, found {value!r}"


@dataclass(frozen=True)
class HandModel:
    """Per-subject hand model parameters.

    Parameters
    ----------
    side : {"right", "left"}
    hand_length : float
        Wrist crease to the tip of the middle finger, m.
    hand_breadth : float
        Across the MCP knuckles, m.
    """

    side: str = "right"
    hand_length: float = HAND_LENGTH_DEFAULT
    hand_breadth: float = HAND_BREADTH_DEFAULT

    def __post_init__(self) -> None:
        if self.side not in ("right", "left"):
            raise GrasptraceError(f"hand side must be 'right' or 'left', found {self.side!r}")
        for name in HAND_SIZE_RANGES:
            problem = hand_size_problem(name, getattr(self, name))
            if problem:
                raise GrasptraceError(f"HandModel.{name}: {problem}")

    @property
    def capsule_radii(self) -> np.ndarray:
        """(15,) float: capsule radii in CAPSULE_NAMES order, m."""
        return _RADII_REF * (self.hand_breadth / _REFERENCE_BREADTH)

    @property
    def palm_half_thickness(self) -> float:
        """Half the palm slab's thickness, m."""
        return 0.5 * _PALM_THICKNESS_REF * (self.hand_breadth / _REFERENCE_BREADTH)

    @property
    def mirror(self) -> float:
        """+1 for a right hand, -1 for a left hand (sign applied to H's y coordinates)."""
        return 1.0 if self.side == "right" else -1.0

    def palm_wrist_corners_H(self) -> np.ndarray:
        """(2, 3) float: the ulnar and radial palm corners near the wrist, in H, m."""
        hl, hb, s = self.hand_length, self.hand_breadth, self.mirror
        return np.array(
            [
                [_PALM_ULNAR[0] * hl, s * _PALM_ULNAR[1] * hb, 0.0],
                [_PALM_RADIAL[0] * hl, s * _PALM_RADIAL[1] * hb, 0.0],
            ]
        )


def glove_columns(sensors: int) -> tuple[str, ...]:
    """Column names of an 18- or 22-sensor glove, in file order."""
    if sensors == 18:
        return GLOVE18_COLUMNS
    if sensors == 22:
        return GLOVE22_COLUMNS
    raise GrasptraceError(f"a glove has 18 or 22 sensors, found {sensors!r}")


def _glove_angles(glove_rad: np.ndarray) -> dict[str, np.ndarray]:
    """Named angle columns (n,) from an (n, 18|22) array; DIP coupled for 18 sensors."""
    k = glove_rad.shape[1]
    cols = glove_columns(k)
    angles = {name: glove_rad[:, i] for i, name in enumerate(cols)}
    if k == 18:
        for finger in FINGERS:
            angles[f"{finger}_dip"] = _DIP_PIP_COUPLING * angles[f"{finger}_pip"]
    return angles


def glove_to_keypoints_H(
    glove_rad: np.ndarray, model: HandModel = HandModel(), *, with_pad: bool = False
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Forward kinematics: glove angles to the 21 keypoints in the hand frame H.

    Parameters
    ----------
    glove_rad : (n, 18) or (n, 22) float
        Sensor angles in radians, columns in the order of :data:`GLOVE18_COLUMNS` or
        :data:`GLOVE22_COLUMNS`. A single frame of shape (18,) or (22,) is accepted.
    model : HandModel
    with_pad : bool
        Also return the pad direction of each capsule (see :class:`HandSegments`).

    Returns
    -------
    keypoints_H : (n, 21, 3) float, metres (or (21, 3) for a single frame)
    pad_H : (n, 15, 3) float, unit vectors, only if ``with_pad``
    """
    glove_rad = np.asarray(glove_rad, dtype=float)
    single = glove_rad.ndim == 1
    if single:
        glove_rad = glove_rad[None, :]
    if glove_rad.ndim != 2 or glove_rad.shape[1] not in (18, 22):
        raise GrasptraceError(
            f"glove angles must have shape (n, 18) or (n, 22), found {glove_rad.shape}"
        )
    n = glove_rad.shape[0]
    a = _glove_angles(glove_rad)
    hl, hb = model.hand_length, model.hand_breadth
    kp = np.zeros((n, 21, 3))
    pad = np.zeros((n, 15, 3))
    x_hat = np.array([1.0, 0.0, 0.0])

    # Thumb: F0 = Rx(-(rho0 + rotate)) Rz(theta0 + abduction); flexion about local z.
    cmc = np.array([_THUMB_CMC[0] * hl, _THUMB_CMC[1] * hb, 0.0])
    l_mc, l_prox, l_dist = (f * hl for f in _THUMB_LENGTHS)
    F0 = rot_x(-(_THUMB_REST_ROLL + a["thumb_rotate"])) @ rot_z(
        _THUMB_REST_ABDUCTION + a["thumb_abduction"]
    )
    F1 = F0 @ rot_z(-a["thumb_mcp"])
    F2 = F1 @ rot_z(-a["thumb_ip"])
    kp[:, 1] = cmc
    kp[:, 2] = cmc + l_mc * (F0 @ x_hat)
    kp[:, 3] = kp[:, 2] + l_prox * (F1 @ x_hat)
    kp[:, 4] = kp[:, 3] + l_dist * (F2 @ x_hat)
    # The thumb flexes toward its local -y: that side is its pad.
    pad[:, 0], pad[:, 1], pad[:, 2] = -F0[:, :, 1], -F1[:, :, 1], -F2[:, :, 1]

    splay = {
        "index": a["middle_index_abduction"],
        "middle": np.zeros(n),
        "ring": -a["ring_middle_abduction"],
        "little": -(a["ring_middle_abduction"] + a["little_ring_abduction"]),
    }
    arch = {
        "index": np.zeros(n),
        "middle": np.zeros(n),
        "ring": 0.5 * a["palm_arch"],
        "little": a["palm_arch"],
    }
    for j, finger in enumerate(FINGERS):
        base = 5 + 4 * j
        mcp_H = np.array([_FINGER_MCP[finger][0] * hl, _FINGER_MCP[finger][1] * hb, 0.0])
        l_prox, l_mid, l_dist = (f * hl for f in _FINGER_LENGTHS[finger])
        R_arch = rot_x(arch[finger])
        G1 = R_arch @ rot_z(splay[finger]) @ rot_y(a[f"{finger}_mcp"])
        G2 = G1 @ rot_y(a[f"{finger}_pip"])
        G3 = G2 @ rot_y(a[f"{finger}_dip"])
        kp[:, base] = R_arch @ mcp_H
        kp[:, base + 1] = kp[:, base] + l_prox * (G1 @ x_hat)
        kp[:, base + 2] = kp[:, base + 1] + l_mid * (G2 @ x_hat)
        kp[:, base + 3] = kp[:, base + 2] + l_dist * (G3 @ x_hat)
        # Local -z of each segment frame is the pad (palmar) side.
        pad[:, 3 + 3 * j] = -G1[:, :, 2]
        pad[:, 4 + 3 * j] = -G2[:, :, 2]
        pad[:, 5 + 3 * j] = -G3[:, :, 2]

    if model.side == "left":
        kp[..., 1] *= -1.0
        pad[..., 1] *= -1.0
    if single:
        kp, pad = kp[0], pad[0]
    return (kp, pad) if with_pad else kp


def hand_frames_from_keypoints(
    keypoints: np.ndarray, side: str = "right"
) -> tuple[np.ndarray, np.ndarray]:
    """Hand frames H from keypoints (hand-model.md "Keypoint input").

    Parameters
    ----------
    keypoints : (n, 21, 3) float
        Keypoints in some frame X, metres; NaN where missing.
    side : {"right", "left"}

    Returns
    -------
    T_X_Hs : (n, 4, 4) float
        Hand frames; the identity where ``valid`` is False.
    valid : (n,) bool
        False where the wrist, index, middle or little MCP is missing or the frame is degenerate.
    """
    kp = np.asarray(keypoints, dtype=float)
    if kp.ndim != 3 or kp.shape[1:] != (21, 3):
        raise GrasptraceError(f"keypoints must have shape (n, 21, 3), found {kp.shape}")
    wrist, idx, mid, lit = kp[:, 0], kp[:, 5], kp[:, 9], kp[:, 17]
    x = mid - wrist
    if side == "right":
        z = np.cross(lit - wrist, idx - wrist)
    elif side == "left":
        z = np.cross(idx - wrist, lit - wrist)
    else:
        raise GrasptraceError(f"hand side must be 'right' or 'left', found {side!r}")
    with np.errstate(invalid="ignore", divide="ignore"):
        x_norm = np.linalg.norm(x, axis=1)
        x = x / x_norm[:, None]
        z = z - np.sum(z * x, axis=1)[:, None] * x
        z_norm = np.linalg.norm(z, axis=1)
        z = z / z_norm[:, None]
    valid = (
        np.all(np.isfinite(kp[:, [0, 5, 9, 17]]), axis=(1, 2)) & (x_norm > 1e-6) & (z_norm > 1e-9)
    )
    y = np.cross(z, x)
    R = np.stack([x, y, z], axis=2)
    T = make_transform(R, wrist)
    T[~valid] = np.eye(4)
    return T, valid


@dataclass(frozen=True)
class HandSegments:
    """Geometry of the 16 hand segments (palm slab + 15 capsules) over n frames.

    All points are in one frame (usually the world W), metres.

    Attributes
    ----------
    a, b : (n, 15, 3) float
        Start and end points of each capsule's bone, CAPSULE_NAMES order (NaN where invalid).
    radius : (15,) float
        Capsule radii, m.
    palm : (n, 4, 3) float
        Palm quadrilateral: index_mcp, little_mcp, ulnar corner, radial corner.
    palm_half_thickness : float
        m.
    valid : (n, 16) bool
        False where a segment's keypoints are missing (SEGMENT_NAMES order).
    pad : (n, 15, 3) float
        Unit vectors perpendicular to each bone toward its pad (the side it flexes toward).
    lateral : (n, 15, 3) float
        unit(bone × pad): the side axis of each bone.
    """

    a: np.ndarray
    b: np.ndarray
    radius: np.ndarray
    palm: np.ndarray
    palm_half_thickness: float
    valid: np.ndarray
    pad: np.ndarray
    lateral: np.ndarray = field(repr=False)

    @property
    def n(self) -> int:
        """Number of frames."""
        return self.a.shape[0]

    def transformed(self, T: np.ndarray) -> HandSegments:
        """The same segments after a rigid transform (4, 4) or per-frame transforms (n, 4, 4)."""
        T = np.asarray(T, dtype=float)
        R = T[..., :3, :3]

        def rot(v: np.ndarray) -> np.ndarray:
            if T.ndim == 2:
                return v @ R.T
            return np.einsum("nij,nkj->nki", R, v)

        return HandSegments(
            a=apply_transform(T, self.a),
            b=apply_transform(T, self.b),
            radius=self.radius,
            palm=apply_transform(T, self.palm),
            palm_half_thickness=self.palm_half_thickness,
            valid=self.valid,
            pad=rot(self.pad),
            lateral=rot(self.lateral),
        )

    def frame(self, i: int) -> HandSegments:
        """Frame ``i`` alone (n = 1)."""
        s = slice(i, i + 1) if i != -1 else slice(-1, None)
        return HandSegments(
            a=self.a[s],
            b=self.b[s],
            radius=self.radius,
            palm=self.palm[s],
            palm_half_thickness=self.palm_half_thickness,
            valid=self.valid[s],
            pad=self.pad[s],
            lateral=self.lateral[s],
        )


def _unit(v: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", divide="ignore"):
        return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _pad_from_geometry(kp: np.ndarray, T_X_Hs: np.ndarray, bone: np.ndarray) -> np.ndarray:
    """Estimate pad directions (n, 15, 3) when no segment frames are known.

    A finger's three bones lie in one plane, whose normal is the finger's flexion axis: where
    the finger is curled (PIP + DIP > 10°) that normal, cross(u_prox, u_dist), gives the exact
    pad -(u × axis). A nearly straight finger has no such plane; there the axis is H's +y made
    orthogonal to the bone (exact with no splay and palm arch). Thumb: toward the palm centre,
    made orthogonal to the bone.
    """
    u = _unit(bone)
    y = np.repeat(T_X_Hs[:, None, :3, 1], 15, axis=1)
    axis = y - np.sum(y * u, axis=-1, keepdims=True) * u
    for j in range(4):
        prox, dist = 3 + 3 * j, 5 + 3 * j
        c = np.cross(u[:, prox], u[:, dist])
        curled = np.linalg.norm(c, axis=-1) > np.sin(np.deg2rad(10.0))
        axis[curled, prox : dist + 1] = c[curled, None, :]
    pad = -np.cross(u, _unit(axis))
    # The mean of the palm's measured keypoints; NaN (an invalid frame) where none was
    # measured, without numpy's warning for an empty mean.
    palm = kp[:, [0, 5, 9, 13, 17]]
    seen = np.isfinite(palm).all(axis=-1)
    count = seen.sum(axis=1)
    palm_centre = np.where(seen[..., None], palm, 0.0).sum(axis=1) / np.maximum(count, 1)[:, None]
    palm_centre[count == 0] = np.nan
    mid = 0.5 * (kp[:, CAPSULE_KEYPOINTS[:3, 0]] + kp[:, CAPSULE_KEYPOINTS[:3, 1]])
    thumb = palm_centre[:, None, :] - mid
    pad[:, :3] = thumb - np.sum(thumb * u[:, :3], axis=-1, keepdims=True) * u[:, :3]
    return _unit(pad)


def segments_from_keypoints(
    keypoints: np.ndarray,
    T_X_Hs: np.ndarray,
    model: HandModel = HandModel(),
    *,
    pad: np.ndarray | None = None,
) -> HandSegments:
    """The 16 hand segments from keypoints and hand frames given in one frame X.

    Parameters
    ----------
    keypoints : (n, 21, 3) float
        Keypoints in X, metres; NaN where missing.
    T_X_Hs : (n, 4, 4) float
        Hand frames in X (for the palm's wrist-side corners).
    model : HandModel
    pad : (n, 15, 3) float, optional
        Pad directions in X (exact, from forward kinematics); estimated from the geometry when
        omitted.

    Returns
    -------
    HandSegments
    """
    kp = np.asarray(keypoints, dtype=float)
    T_X_Hs = np.asarray(T_X_Hs, dtype=float)
    if kp.ndim != 3 or kp.shape[1:] != (21, 3):
        raise GrasptraceError(f"keypoints must have shape (n, 21, 3), found {kp.shape}")
    if T_X_Hs.shape != (kp.shape[0], 4, 4):
        raise GrasptraceError(
            f"hand frames must have shape ({kp.shape[0]}, 4, 4), found {T_X_Hs.shape}"
        )
    a = kp[:, CAPSULE_KEYPOINTS[:, 0]]
    b = kp[:, CAPSULE_KEYPOINTS[:, 1]]
    bone = b - a
    corners_X = apply_transform(
        T_X_Hs, np.broadcast_to(model.palm_wrist_corners_H(), (kp.shape[0], 2, 3))
    )
    palm = np.concatenate([kp[:, [5, 17]], corners_X], axis=1)
    capsule_ok = np.all(np.isfinite(a), axis=2) & np.all(np.isfinite(b), axis=2)
    palm_ok = np.all(np.isfinite(palm), axis=(1, 2))
    valid = np.concatenate([palm_ok[:, None], capsule_ok], axis=1)
    if pad is None:
        pad = _pad_from_geometry(kp, T_X_Hs, bone)
    else:
        pad = np.asarray(pad, dtype=float)
    lateral = _unit(np.cross(bone, pad))
    return HandSegments(
        a=a,
        b=b,
        radius=model.capsule_radii,
        palm=palm,
        palm_half_thickness=model.palm_half_thickness,
        valid=valid,
        pad=pad,
        lateral=lateral,
    )


def segments_from_glove(
    glove_rad: np.ndarray, T_X_Hs: np.ndarray, model: HandModel = HandModel()
) -> tuple[np.ndarray, HandSegments]:
    """Keypoints and segments in frame X from glove angles and hand poses.

    Parameters
    ----------
    glove_rad : (n, 18|22) float, radians
    T_X_Hs : (n, 4, 4) float
        Hand frames in X.
    model : HandModel

    Returns
    -------
    keypoints_X : (n, 21, 3) float
    segments : HandSegments in X, with exact pad directions from the segment frames.
    """
    kp_H, pad_H = glove_to_keypoints_H(glove_rad, model, with_pad=True)
    kp_X = apply_transform(T_X_Hs, kp_H)
    R = np.asarray(T_X_Hs)[:, :3, :3]
    pad_X = np.einsum("nij,nkj->nki", R, pad_H)
    return kp_X, segments_from_keypoints(kp_X, T_X_Hs, model, pad=pad_X)
