"""The contact web: one effective contact per touching hand segment (analysis.md §4).

At the re-oriented grasp pose every hand segment whose surface comes within the contact
tolerance of the object contributes one *effective contact* [paper, lit]: the object point
nearest that segment, the object's outward normal there, the surface distance and the point of
the segment surface nearest that object point (hand-model.md). N0 counts the digits touching
(the thumb is a digit, the palm is not), N1 the non-palm segments touching.

Surface distance from oriented points [ours]. The distance from a segment to its nearest
object *point* overestimates the distance to the object's *surface* whenever the foot of the
segment's perpendicular falls between sample points: by up to ``sqrt(h² + t²) − h`` for a
height h and an in-plane offset t of up to about spacing/√2 (0.8 mm at h = 18 mm, spacing
7.5 mm), which decides segments grazing the 1-cm tolerance. By default the distance is
therefore measured to the tangent plane of that nearest point (its position and normal:
``(c − p)·n − r`` with c the bone's or palm's point nearest p), trusted only within
``spacing / 2`` below the point distance and never below 0 (penetration depths stay the point
estimates). For a convex surface of radius R the plane lies outside it, so the estimate errs
low by at most t²/(2R) (≈ 0.6 mm at R = 11 mm).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from grasptrace.errors import GrasptraceError
from grasptrace.hand import SEGMENT_NAMES, HandSegments
from grasptrace.proximity import nearest_contacts, point_segment_closest, point_triangle_closest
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
    "tangent_plane_distances",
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
    distances : (16,) float ndarray or None
        Every segment's surface distance to the object as the touching test saw it, m (+inf
        for invalid segments); None when not known. The taxonomy's confidence uses it (how
        far each segment is from the tolerance).
    """

    contacts: tuple[Contact, ...]
    touching: np.ndarray
    n0: int
    n1: int
    tolerance: float = DEFAULT_CONTACT_TOLERANCE
    warnings: tuple[str, ...] = field(default=())
    distances: np.ndarray | None = field(default=None, repr=False)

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


def tangent_plane_distances(
    segments: HandSegments,
    object_points: OrientedPoints,
    point_index: np.ndarray,
    point_distance: np.ndarray,
) -> np.ndarray:
    """Surface distances of the 16 segments measured to their nearest point's tangent plane.

    Parameters
    ----------
    segments : HandSegments
        One frame (n == 1).
    object_points : OrientedPoints
        With unit outward normals and the sampling ``spacing`` (m).
    point_index : (16,) int
        Index of each segment's nearest object point (-1 for an invalid segment).
    point_distance : (16,) float
        Each segment's surface distance to that point, m (+inf for an invalid segment).

    Returns
    -------
    (16,) float
        ``clip((c − p)·n − r, max(d − spacing/2, 0), d)`` where d > 0 and the foot of c on
        the plane lies within spacing/√2 of p, with c the bone's (the palm quadrilateral's)
        point nearest p, r the radius (half thickness); d itself elsewhere (d <= 0, an
        invalid segment, or c beside the point's cell, e.g. past an edge). Metres.
    """
    d = np.asarray(point_distance, dtype=float)
    idx = np.asarray(point_index, dtype=int)
    ok = np.isfinite(d) & (idx >= 0) & (d > 0)
    if not ok.any():
        return d.copy()
    j = np.where(ok, idx, 0)
    p = np.asarray(object_points.points, dtype=float)[j]
    n = np.asarray(object_points.normals, dtype=float)[j]
    n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    a = np.nan_to_num(np.asarray(segments.a, dtype=float)[0])
    b = np.nan_to_num(np.asarray(segments.b, dtype=float)[0])
    c = np.empty((16, 3))
    c[1:] = point_segment_closest(p[1:], a, b)
    palm = np.nan_to_num(np.asarray(segments.palm, dtype=float)[0])
    c0a, d0a = point_triangle_closest(p[0], palm[0], palm[1], palm[2])
    c0b, d0b = point_triangle_closest(p[0], palm[0], palm[2], palm[3])
    c[0] = c0a if d0a <= d0b else c0b
    thickness = np.concatenate([[segments.palm_half_thickness], np.asarray(segments.radius)])
    off = c - p
    height = np.einsum("ij,ij->i", off, n)
    across = np.linalg.norm(off - height[:, None] * n, axis=1)
    spacing = float(object_points.spacing)
    # The plane stands for the surface only around its point: beyond half the diagonal of a
    # sampling cell the foot of the perpendicular lies past the next sample (or past an edge).
    local = across <= spacing / np.sqrt(2.0)
    low = np.maximum(d - 0.5 * spacing, 0.0)
    return np.where(ok & local, np.clip(height - thickness, low, d), d)


def contact_web(
    segments: HandSegments,
    object_points: OrientedPoints,
    tolerance: float = DEFAULT_CONTACT_TOLERANCE,
    *,
    tangent_plane: bool = True,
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
    tangent_plane : bool, optional
        Measure positive distances to the nearest point's tangent plane
        (:func:`tangent_plane_distances`) rather than to the point itself [ours]; default True.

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
    if tangent_plane:
        distance = tangent_plane_distances(segments, object_points, near.point_index, distance)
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
        distances=np.where(valid, distance, np.inf),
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
