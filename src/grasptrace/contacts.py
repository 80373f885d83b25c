"""The contact web: one effective contact per touching hand segment (analysis.md §4).

At the re-oriented grasp pose every hand segment whose surface comes within the contact
tolerance of the object contributes one *effective contact* [paper, lit]: the object point
nearest that segment, the object's outward normal there, the surface distance and the point of
the segment surface nearest that object point (hand-model.md). N0 counts the digits touching
(the thumb is a digit, the palm is not), N1 the non-palm segments touching.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from grasptrace.errors import GrasptraceError
from grasptrace.hand import SEGMENT_NAMES, HandSegments
from grasptrace.proximity import nearest_contacts
from grasptrace.surface import OrientedPoints

__all__ = [
    "DEFAULT_CONTACT_TOLERANCE",
    "DIGIT_NAMES",
    "Contact",
    "ContactWeb",
    "contact_on_side",
    "contact_web",
    "digit_of",
    "digits_touching",
    "touches",
]

#: Contact tolerance, m [paper: "the tolerance range of the object (which is set at 1.0 cm)"].
DEFAULT_CONTACT_TOLERANCE = 0.01

#: The five digits, thumb first, in the order of SEGMENT_NAMES.
DIGIT_NAMES: tuple[str, ...] = ("thumb", "index", "middle", "ring", "little")

_SEGMENT_INDEX = {name: i for i, name in enumerate(SEGMENT_NAMES)}


def digit_of(segment: str) -> str | None:
    """Digit a segment belongs to.

    Parameters
    ----------
    segment : str
        A name of ``SEGMENT_NAMES``.

    Returns
    -------
    str or None
        ``"thumb"``, ``"index"``, ... or None for the palm.

    Raises
    ------
    GrasptraceError
        If `segment` is not a segment name.
    """
    _check_segment_name(segment)
    if segment == "palm":
        return None
    return segment.split("_", 1)[0]


def _check_segment_name(segment: str) -> None:
    if segment not in _SEGMENT_INDEX:
        raise GrasptraceError(
            f"unknown hand segment {segment!r}: expected one of {', '.join(SEGMENT_NAMES)}"
        )


def _vector_json(v: np.ndarray) -> list[float]:
    return [float(x) for x in np.asarray(v, dtype=float).reshape(-1)]


@dataclass(frozen=True)
class Contact:
    """One effective contact of the contact web.

    Attributes
    ----------
    segment : str
        The touching segment (a name of ``SEGMENT_NAMES``).
    position : (3,) ndarray
        The object point nearest the segment, m, in the frame of the inputs (usually W).
    normal : (3,) ndarray
        The object's unit outward normal at `position`.
    distance : float
        Surface distance of the segment from `position`, m (negative: inside the segment).
    hand_point : (3,) ndarray
        The point of the segment surface nearest `position`, m.
    """

    segment: str
    position: np.ndarray
    normal: np.ndarray
    distance: float
    hand_point: np.ndarray

    def to_json(self) -> dict:
        """The analysis.md §7 contact record: segment, position, normal, distance (plain floats)."""
        return {
            "segment": self.segment,
            "position": _vector_json(self.position),
            "normal": _vector_json(self.normal),
            "distance": float(self.distance),
        }


@dataclass(frozen=True)
class ContactWeb:
    """The contact web of a grasp.

    Attributes
    ----------
    contacts : tuple of Contact
        One per touching segment, in ``SEGMENT_NAMES`` order.
    touching : (16,) bool ndarray
        Whether each segment (``SEGMENT_NAMES`` order) touches the object.
    n0 : int
        Number of digits touching (thumb included, palm excluded).
    n1 : int
        Number of non-palm segments touching.
    tolerance : float
        Contact tolerance used, m.
    warnings : tuple of str
        Human-readable remarks (e.g. segments skipped because their keypoints are missing).
    """

    contacts: tuple[Contact, ...]
    touching: np.ndarray
    n0: int
    n1: int
    tolerance: float = DEFAULT_CONTACT_TOLERANCE
    warnings: tuple[str, ...] = field(default=())

    def contact(self, segment: str) -> Contact | None:
        """The contact of `segment`, or None if it does not touch."""
        _check_segment_name(segment)
        for c in self.contacts:
            if c.segment == segment:
                return c
        return None

    @property
    def touching_segments(self) -> tuple[str, ...]:
        """Names of the touching segments, in ``SEGMENT_NAMES`` order."""
        return tuple(c.segment for c in self.contacts)

    def to_json(self) -> dict:
        """The contact part of the task.json ``grasp`` block (analysis.md §7).

        Returns
        -------
        dict
            ``{"contacts": [{segment, position, normal, distance}, ...], "n0": int, "n1": int}``
            with plain Python numbers.
        """
        return {
            "contacts": [c.to_json() for c in self.contacts],
            "n0": int(self.n0),
            "n1": int(self.n1),
        }


def contact_web(
    segments: HandSegments,
    object_points: OrientedPoints,
    tolerance: float = DEFAULT_CONTACT_TOLERANCE,
) -> ContactWeb:
    """Build the contact web of one hand pose against one object.

    Parameters
    ----------
    segments : HandSegments
        The hand at the grasp frame, one frame (n == 1), in the same frame as `object_points`.
    object_points : OrientedPoints
        The object's oriented surface points (m) with unit outward normals.
    tolerance : float, optional
        A segment touches when its surface distance is at most this, m (default 0.01).

    Returns
    -------
    ContactWeb

    Raises
    ------
    GrasptraceError
        If `segments` holds more than one frame, `object_points` is empty or malformed, or
        `tolerance` is not a positive finite number.
    """
    if not (np.isfinite(tolerance) and tolerance > 0):
        raise GrasptraceError(
            f"contact tolerance must be a positive number of metres, got {tolerance!r}"
        )
    n_frames = np.asarray(segments.a).shape[0]
    if n_frames != 1:
        raise GrasptraceError(
            "contact_web needs the hand at one frame (HandSegments with n == 1), "
            f"got n = {n_frames}"
        )
    points = np.asarray(object_points.points, dtype=float)
    normals = np.asarray(object_points.normals, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3 or points.shape[0] == 0:
        raise GrasptraceError(
            f"object points must be a non-empty (m, 3) array, got shape {points.shape}"
        )
    if normals.shape != points.shape:
        raise GrasptraceError(
            f"object normals must match the points' shape {points.shape}, got {normals.shape}"
        )

    near = nearest_contacts(segments, points)
    distance = np.asarray(near.distance, dtype=float)
    valid = np.asarray(segments.valid, dtype=bool).reshape(-1)
    # +inf marks invalid segments (missing keypoints): they never touch.
    touching = np.isfinite(distance) & (distance <= tolerance) & valid

    warnings: list[str] = []
    missing = [SEGMENT_NAMES[i] for i in np.flatnonzero(~valid)]
    if missing:
        warnings.append(
            "segments with missing keypoints were left out of the contact web: "
            + ", ".join(missing)
        )

    contacts = []
    for i in np.flatnonzero(touching):
        j = int(near.point_index[i])
        n = normals[j]
        norm = float(np.linalg.norm(n))
        if not norm > 0:
            raise GrasptraceError(f"object normal {j} is zero; oriented points need unit normals")
        contacts.append(
            Contact(
                segment=SEGMENT_NAMES[i],
                position=points[j].copy(),
                normal=n / norm,
                distance=float(distance[i]),
                hand_point=np.asarray(near.hand_point[i], dtype=float).copy(),
            )
        )
    names = [c.segment for c in contacts]
    n0 = len({digit_of(s) for s in names} - {None})
    n1 = sum(1 for s in names if s != "palm")
    return ContactWeb(
        contacts=tuple(contacts),
        touching=touching,
        n0=n0,
        n1=n1,
        tolerance=float(tolerance),
        warnings=tuple(warnings),
    )


def touches(web: ContactWeb, name: str) -> bool:
    """Whether a segment, or a digit (any of its segments), touches.

    Parameters
    ----------
    web : ContactWeb
    name : str
        A segment name (``"thumb_dist"``, ``"palm"``) or a digit name (``"thumb"``).

    Returns
    -------
    bool
    """
    if name in DIGIT_NAMES:
        return name in digits_touching(web)
    _check_segment_name(name)
    return bool(web.touching[_SEGMENT_INDEX[name]])


def digits_touching(web: ContactWeb) -> tuple[str, ...]:
    """The digits with at least one touching segment, thumb first (``DIGIT_NAMES`` order)."""
    found = {digit_of(c.segment) for c in web.contacts}
    return tuple(d for d in DIGIT_NAMES if d in found)


def contact_on_side(web: ContactWeb, segment: str, segments: HandSegments) -> bool:
    """Whether the contact of a capsule segment lies on the side of its bone.

    The contact's offset from the bone axis (perpendicular to the bone) is "on the side" when it
    is closer to ±lateral than to ±pad (architecture.md), i.e. |offset·lateral| > |offset·pad|.

    Parameters
    ----------
    web : ContactWeb
    segment : str
        A capsule segment (not the palm).
    segments : HandSegments
        The hand the web was built from (n == 1), with ``pad`` and ``lateral``.

    Returns
    -------
    bool
        False when the segment does not touch or the contact lies on the bone axis.

    Raises
    ------
    GrasptraceError
        If `segment` is the palm or not a segment name.
    """
    _check_segment_name(segment)
    if segment == "palm":
        raise GrasptraceError("contact_on_side needs a capsule segment; the palm has no bone axis")
    c = web.contact(segment)
    if c is None:
        return False
    k = _SEGMENT_INDEX[segment] - 1  # capsule arrays skip the palm
    a = np.asarray(segments.a, dtype=float)[0, k]
    b = np.asarray(segments.b, dtype=float)[0, k]
    pad = np.asarray(segments.pad, dtype=float)[0, k]
    lateral = np.asarray(segments.lateral, dtype=float)[0, k]
    axis = b - a
    length2 = float(axis @ axis)
    t = 0.0 if length2 == 0 else float(np.clip((c.position - a) @ axis / length2, 0.0, 1.0))
    offset = c.position - (a + t * axis)
    if length2 > 0:
        # Only the part across the bone says pad or side (contacts beyond an end cap too).
        offset = offset - (offset @ axis) / length2 * axis
    return bool(abs(offset @ lateral) > abs(offset @ pad))
