"""Exact distances between object points and the surfaces of the hand segments.

hand-model.md, "Segments": a capsule's surface distance is the distance from the point to the
bone (a line segment) minus the capsule radius; the palm's is the distance to the palm
quadrilateral minus the slab's half thickness. Negative means the point is inside the hand.
The quadrilateral is always evaluated as its two triangles (index_mcp, little_mcp, ulnar) and
(index_mcp, ulnar, radial): for a planar, convex quadrilateral their union is the quadrilateral,
and where the palm arch makes it non-planar the spec defines the palm as these two triangles.

Geometry that is not finite (a segment whose keypoints are missing) gets distance +inf, never
NaN. All distances are computed with explicit component arithmetic (no reductions whose order
could change), so the same point and segment give bit-identical values in every caller; the
Pass-2 search relies on that to be identical to a brute-force evaluation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from grasptrace.errors import GrasptraceError

__all__ = [
    "GeometryInputError",
    "NearestContacts",
    "capsule_surface_distances",
    "palm_surface_distances",
    "segment_surface_distances",
    "nearest_contacts",
    "point_segment_closest",
    "point_triangle_closest",
    "box_surface_distances",
    "box_penetration_depths",
    "aligned_box_penetration_depths",
]


class GeometryInputError(GrasptraceError, ValueError):
    """Points or hand geometry given to a distance routine have the wrong shape or values."""


def _as_points(points: np.ndarray, name: str = "points") -> np.ndarray:
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise GeometryInputError(f"{name} must have shape (m, 3), found {p.shape}")
    if not np.all(np.isfinite(p)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(p), axis=1))[0])
        raise GeometryInputError(f"{name} must be finite, found {p[bad]} at row {bad}")
    return p


# --------------------------------------------------------------------------- core kernels
# Every kernel takes coordinates as separate component arrays that broadcast against each
# other (typically geometry (..., 1) against points (m,)), and returns squared distances.


def _inv_or_zero(x: np.ndarray) -> np.ndarray:
    """1/x where x > 0, else 0 (a zero-length bone then clamps t to 0: distance to its start)."""
    x = np.asarray(x, dtype=float)
    out = np.zeros_like(x)
    np.divide(1.0, x, out=out, where=x > 0)
    return out


def _segment_sq(px, py, pz, ax, ay, az, dx, dy, dz, inv_dd):
    """Squared distance from points to segments a + t d, t in [0, 1], and the t attained."""
    vx, vy, vz = px - ax, py - ay, pz - az
    # The same sums as (vx * dx + vy * dy + vz * dz) and (ex * ex + ey * ey + ez * ez), left
    # to right, accumulated in place (the operands have one shape).
    dot = vx * dx
    dot += vy * dy
    dot += vz * dz
    t = np.minimum(np.maximum(dot * inv_dd, 0.0), 1.0)
    ex, ey, ez = vx - t * dx, vy - t * dy, vz - t * dz
    ex *= ex
    ey *= ey
    ex += ey
    ez *= ez
    ex += ez
    return ex, t


# Per-triangle constants of the exact point-triangle distance, packed as 25 fields so that a
# batch of triangles is one (..., 25) array (cheap to gather per candidate in the search).
_TRI_FIELDS = 25
_A, _E0, _E1, _B, _F, _N = (slice(3 * i, 3 * i + 3) for i in range(6))
_D00, _D01, _D11, _INV_DENOM, _INV_D00, _INV_D11, _INV_FF = range(18, 25)


def _dot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return u[..., 0] * v[..., 0] + u[..., 1] * v[..., 1] + u[..., 2] * v[..., 2]


def _tri_params(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Packed constants (..., 25) of triangles with corners A, B, C (..., 3)."""
    A, B, C = np.broadcast_arrays(A, B, C)
    e0, e1, f = B - A, C - A, C - B
    n = np.stack(
        [
            e0[..., 1] * e1[..., 2] - e0[..., 2] * e1[..., 1],
            e0[..., 2] * e1[..., 0] - e0[..., 0] * e1[..., 2],
            e0[..., 0] * e1[..., 1] - e0[..., 1] * e1[..., 0],
        ],
        axis=-1,
    )
    d00, d01, d11 = _dot(e0, e0), _dot(e0, e1), _dot(e1, e1)
    nn = _dot(n, n)
    # A sliver whose area is at rounding level has no usable interior: use its edges only.
    nondegenerate = nn > 1e-24 * np.maximum(d00 * d11, 1e-300)
    inv_denom = _inv_or_zero(np.where(nondegenerate, nn, 0.0))
    scalars = np.stack(
        [d00, d01, d11, inv_denom, _inv_or_zero(d00), _inv_or_zero(d11), _inv_or_zero(_dot(f, f))],
        axis=-1,
    )
    return np.concatenate([A, e0, e1, B, f, n, scalars], axis=-1)


def _tri_sq(px, py, pz, F):
    """Squared distances from points to triangles.

    ``F`` indexes like a sequence of the 25 packed fields (``F[k]`` broadcasts against the
    point components ``px, py, pz``). Exact: where the projection onto the triangle's plane
    falls inside the triangle the distance is the plane distance, otherwise the closest point
    lies on one of the three edges.
    """
    vx, vy, vz = px - F[0], py - F[1], pz - F[2]
    e0x, e0y, e0z, e1x, e1y, e1z = F[3], F[4], F[5], F[6], F[7], F[8]
    d20 = vx * e0x + vy * e0y + vz * e0z
    d21 = vx * e1x + vy * e1y + vz * e1z
    inv_denom = F[_INV_DENOM]
    beta = (F[_D11] * d20 - F[_D01] * d21) * inv_denom
    gamma = (F[_D00] * d21 - F[_D01] * d20) * inv_denom
    inside = (beta >= 0.0) & (gamma >= 0.0) & (beta + gamma <= 1.0) & (inv_denom > 0.0)
    vn = vx * F[15] + vy * F[16] + vz * F[17]
    plane_sq = vn * vn * inv_denom
    # Edges AB and AC share the offsets v; BC needs its own.
    t0 = np.clip(d20 * F[_INV_D00], 0.0, 1.0)
    ex, ey, ez = vx - t0 * e0x, vy - t0 * e0y, vz - t0 * e0z
    edge_sq = ex * ex + ey * ey + ez * ez
    t1 = np.clip(d21 * F[_INV_D11], 0.0, 1.0)
    ex, ey, ez = vx - t1 * e1x, vy - t1 * e1y, vz - t1 * e1z
    edge_sq = np.minimum(edge_sq, ex * ex + ey * ey + ez * ez)
    bc_sq, _ = _segment_sq(px, py, pz, F[9], F[10], F[11], F[12], F[13], F[14], F[_INV_FF])
    edge_sq = np.minimum(edge_sq, bc_sq)
    return np.where(inside, plane_sq, edge_sq)


def _fields(packed: np.ndarray, expand: bool) -> list[np.ndarray]:
    """The 25 fields of packed (..., 25) triangles, with a trailing point axis if expand."""
    return [packed[..., k, None] if expand else packed[..., k] for k in range(_TRI_FIELDS)]


def _capsule_dist(points: np.ndarray, a: np.ndarray, b: np.ndarray, radius: np.ndarray):
    """Surface distances (S + (m,)) for finite geometry; a, b (S + (3,)), radius (S)."""
    px, py, pz = points[:, 0], points[:, 1], points[:, 2]
    d = b - a
    inv_dd = _inv_or_zero(_dot(d, d))
    sq, _ = _segment_sq(
        px, py, pz,
        a[..., 0, None], a[..., 1, None], a[..., 2, None],
        d[..., 0, None], d[..., 1, None], d[..., 2, None],
        inv_dd[..., None],
    )  # fmt: skip
    return np.sqrt(sq) - radius[..., None]


def _palm_tris(palm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The palm quadrilateral (..., 4, 3) as its two triangles (hand-model.md)."""
    p0, p1, p2, p3 = palm[..., 0, :], palm[..., 1, :], palm[..., 2, :], palm[..., 3, :]
    return _tri_params(p0, p1, p2), _tri_params(p0, p2, p3)


def _palm_dist(points: np.ndarray, palm: np.ndarray, half_thickness: float):
    px, py, pz = points[:, 0], points[:, 1], points[:, 2]
    t1, t2 = _palm_tris(palm)
    sq = np.minimum(_tri_sq(px, py, pz, _fields(t1, True)), _tri_sq(px, py, pz, _fields(t2, True)))
    return np.sqrt(sq) - half_thickness


# --------------------------------------------------------------------------- public API


def capsule_surface_distances(
    points: np.ndarray, a: np.ndarray, b: np.ndarray, radius: np.ndarray | float
) -> np.ndarray:
    """Surface distances from points to capsules (bone distance minus radius).

    Parameters
    ----------
    points : (m, 3) float
        Query points, metres (finite).
    a, b : (..., 3) float
        Bone start and end points, metres. ``a == b`` is a sphere of the given radius.
    radius : (...) float or float
        Capsule radii, metres; broadcasts with the batch shape of ``a`` and ``b``.

    Returns
    -------
    distance : (..., m) float
        Metres, negative inside. +inf where a capsule's geometry or radius is not finite.
    """
    p = _as_points(points)
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape[-1:] != (3,) or b.shape[-1:] != (3,):
        raise GeometryInputError(
            f"capsule ends must have shape (..., 3), found a {a.shape} and b {b.shape}"
        )
    shape = np.broadcast_shapes(a.shape[:-1], b.shape[:-1], np.shape(radius))
    a = np.broadcast_to(a, shape + (3,))
    b = np.broadcast_to(b, shape + (3,))
    r = np.broadcast_to(np.asarray(radius, dtype=float), shape)
    ok = np.all(np.isfinite(a), axis=-1) & np.all(np.isfinite(b), axis=-1) & np.isfinite(r)
    d = _capsule_dist(p, np.where(ok[..., None], a, 0.0), np.where(ok[..., None], b, 0.0),
                      np.where(ok, r, 0.0))  # fmt: skip
    return np.where(ok[..., None], d, np.inf)


def palm_surface_distances(
    points: np.ndarray, palm: np.ndarray, half_thickness: float
) -> np.ndarray:
    """Surface distances from points to palm slabs (quadrilateral distance minus half thickness).

    Parameters
    ----------
    points : (m, 3) float
        Query points, metres (finite).
    palm : (..., 4, 3) float
        Palm quadrilaterals: index_mcp, little_mcp, ulnar corner, radial corner, metres;
        evaluated as the triangles (0, 1, 2) and (0, 2, 3).
    half_thickness : float
        Half the slab's thickness, metres.

    Returns
    -------
    distance : (..., m) float
        Metres, negative inside. +inf where a quadrilateral is not finite.
    """
    p = _as_points(points)
    q = np.asarray(palm, dtype=float)
    if q.shape[-2:] != (4, 3):
        raise GeometryInputError(f"palm must have shape (..., 4, 3), found {q.shape}")
    if not np.isfinite(half_thickness):
        raise GeometryInputError(f"palm half thickness must be finite, found {half_thickness}")
    ok = np.all(np.isfinite(q), axis=(-2, -1))
    d = _palm_dist(p, np.where(ok[..., None, None], q, 0.0), float(half_thickness))
    return np.where(ok[..., None], d, np.inf)


def one_frame_inputs(segments, pivot_W, object_points_W, *, who: str) -> tuple[np.ndarray, ...]:
    """The checked inputs of a Pass-2 re-orientation of one frame.

    Parameters
    ----------
    segments : HandSegments
        One frame (n == 1), m.
    pivot_W : (3,) float
        m.
    object_points_W : (m, 3) float
        m, at least one, finite.
    who : str
        The function the errors name.

    Returns
    -------
    a, b, radius, palm, valid, pivot, X
        As :func:`_segment_arrays` gives them, the pivot (3,) and the points (m, 3).

    Raises
    ------
    GeometryInputError
    """
    a, b, radius, palm, valid = _segment_arrays(segments)
    if a.shape[0] != 1:
        raise GeometryInputError(f"{who} takes one frame of segments, found n = {a.shape[0]}")
    pivot = np.asarray(pivot_W, dtype=float)
    if pivot.shape != (3,) or not np.all(np.isfinite(pivot)):
        raise GeometryInputError(f"pivot_W must be a finite (3,) point, found {pivot!r}")
    X = np.asarray(object_points_W, dtype=float)
    if X.ndim != 2 or X.shape[1] != 3 or X.shape[0] == 0:
        raise GeometryInputError(
            f"object_points_W must have shape (m, 3) with m >= 1, found {X.shape}"
        )
    if not np.all(np.isfinite(X)):
        raise GeometryInputError("object_points_W must be finite, found NaN or inf")
    return a, b, radius, palm, valid, pivot, X


def _segment_arrays(segments) -> tuple[np.ndarray, ...]:
    """Checked arrays of a HandSegments: a, b (n, 15, 3), radius (15,), palm (n, 4, 3), valid.

    ``valid`` is the segments' own mask and-ed with finiteness of the geometry, so that a
    segment marked valid with NaN coordinates is still never evaluated.
    """
    a = np.asarray(segments.a, dtype=float)
    b = np.asarray(segments.b, dtype=float)
    palm = np.asarray(segments.palm, dtype=float)
    radius = np.asarray(segments.radius, dtype=float)
    valid = np.asarray(segments.valid, dtype=bool)
    n = a.shape[0] if a.ndim == 3 else -1
    expected = {"a": (n, 15, 3), "b": (n, 15, 3), "palm": (n, 4, 3), "valid": (n, 16)}
    for name, arr in (("a", a), ("b", b), ("palm", palm), ("valid", valid)):
        if arr.shape != expected[name]:
            raise GeometryInputError(
                f"HandSegments.{name} must have shape {expected[name]}, found {arr.shape}"
            )
    if radius.shape != (15,):
        raise GeometryInputError(f"HandSegments.radius must have shape (15,), found {radius.shape}")
    cap_ok = np.all(np.isfinite(a), axis=-1) & np.all(np.isfinite(b), axis=-1)
    cap_ok &= np.isfinite(radius)
    palm_ok = np.all(np.isfinite(palm), axis=(-2, -1)) & np.isfinite(segments.palm_half_thickness)
    valid = valid & np.concatenate([palm_ok[:, None], cap_ok], axis=1)
    return a, b, radius, palm, valid


def segment_surface_distances(segments, points: np.ndarray) -> np.ndarray:
    """Surface distances from every object point to every hand segment.

    Parameters
    ----------
    segments : grasptrace.hand.HandSegments
        n frames of the 16 segments.
    points : (m, 3) float
        Object points in the segments' frame, metres.

    Returns
    -------
    distance : (n, 16, m) float
        Metres, SEGMENT_NAMES order (palm first); negative inside the hand; +inf for an
        invalid segment (missing keypoints or non-finite geometry).
    """
    p = _as_points(points)
    a, b, radius, palm, valid = _segment_arrays(segments)
    cap_ok = valid[:, 1:, None]
    d_cap = _capsule_dist(p, np.where(cap_ok, a, 0.0), np.where(cap_ok, b, 0.0),
                          np.where(valid[:, 1:], radius, 0.0))  # fmt: skip
    palm_ok = valid[:, 0, None, None]
    d_palm = _palm_dist(p, np.where(palm_ok, palm, 0.0), float(segments.palm_half_thickness))
    d = np.concatenate([d_palm[:, None, :], d_cap], axis=1)
    return np.where(valid[:, :, None], d, np.inf)


def point_segment_closest(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Closest points on segments [a, b] to points p; all (..., 3), broadcasting."""
    p, a, b = (np.asarray(x, dtype=float) for x in (p, a, b))
    d = b - a
    t = np.clip(_dot(p - a, d) * _inv_or_zero(_dot(d, d)), 0.0, 1.0)
    return a + t[..., None] * d


def point_triangle_closest(p: np.ndarray, A: np.ndarray, B: np.ndarray, C: np.ndarray):
    """Closest points on triangles ABC to points p (all (..., 3), broadcasting).

    Returns
    -------
    closest : (..., 3) float
    distance : (...) float
        The same distance as the search's kernel gives.
    """
    p, A, B, C = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (p, A, B, C)))
    tri = _tri_params(A, B, C)
    sq = _tri_sq(p[..., 0], p[..., 1], p[..., 2], _fields(tri, False))
    v = p - A
    e0, e1, inv = tri[..., _E0], tri[..., _E1], tri[..., _INV_DENOM]
    d20, d21 = _dot(v, e0), _dot(v, e1)
    beta = (tri[..., _D11] * d20 - tri[..., _D01] * d21) * inv
    gamma = (tri[..., _D00] * d21 - tri[..., _D01] * d20) * inv
    inside = (beta >= 0) & (gamma >= 0) & (beta + gamma <= 1) & (inv > 0)
    proj = A + beta[..., None] * e0 + gamma[..., None] * e1
    cands = np.stack(
        [point_segment_closest(p, A, B), point_segment_closest(p, A, C),
         point_segment_closest(p, B, C)],
        axis=0,
    )  # fmt: skip
    k = np.argmin(np.sum((cands - p) ** 2, axis=-1), axis=0)
    edge = np.take_along_axis(cands, k[None, ..., None], axis=0)[0]
    return np.where(inside[..., None], proj, edge), np.sqrt(sq)


def box_surface_distances(
    points: np.ndarray, R_X_B: np.ndarray, centre_X: np.ndarray, half_extents: np.ndarray
) -> np.ndarray:
    """Exact signed distances from points to the surfaces of oriented boxes.

    Parameters
    ----------
    points : (m, 3) or (..., m, 3) float
        Query points in frame X, metres (finite). A batch of point sets broadcasts against
        the boxes' batch shape (e.g. points (c, 1, m, 3) against boxes (c, k)).
    R_X_B : (..., 3, 3) float
        Orientation of each box's axes in X (columns: the box's x, y, z axes).
    centre_X : (..., 3) float
        Box centres in X, metres.
    half_extents : (..., 3) float
        Half the box's size along its own x, y, z axes, metres (>= 0).

    Returns
    -------
    distance : (..., m) float
        Metres, negative inside (minus the depth to the nearest face), 0 on the surface.

    Notes
    -----
    In the box's frame, with q = |p| - h per axis, the distance is |max(q, 0)| outside and
    max(q) inside: exact for every point (faces, edges and corners alike).
    """
    q = _box_excess(points, R_X_B, centre_X, half_extents)
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
    inside = np.minimum(np.max(q, axis=-1), 0.0)
    return outside + inside


def box_penetration_depths(
    points: np.ndarray, R_X_B: np.ndarray | None, centre_X: np.ndarray, half_extents: np.ndarray
) -> np.ndarray:
    """Depth of the deepest point inside each box: ``max(0, -min(box_surface_distances))``
    over the points, without the outside distances (the same box frame and formula).

    Parameters
    ----------
    points, centre_X, half_extents
        As for :func:`box_surface_distances`.
    R_X_B : (..., 3, 3) float or None
        As there; None for boxes whose axes are X's (no rotation is applied).

    Returns
    -------
    depth : (...) float
        Metres, >= 0 (0 when no point is inside the box).
    """
    q = _box_excess(points, R_X_B, centre_X, half_extents)
    # the largest of the three excesses, elementwise (a reduction over a length-3 axis is
    # several times slower; the robot's search calls this on every candidate's points)
    worst = np.maximum(np.maximum(q[..., 0], q[..., 1]), q[..., 2])
    return np.maximum(-worst.min(axis=-1), 0.0)


def aligned_box_penetration_depths(
    points: np.ndarray, centre_X: np.ndarray, half_extents: np.ndarray
) -> np.ndarray:
    """:func:`box_penetration_depths` for boxes whose axes are X's, each set of points
    against its own boxes, evaluated only where a point can be inside a box.

    A point outside a box's slabs along its two thinnest axes is outside the box and adds
    nothing to its depth (the depth is >= 0), so the full test runs only on the points within
    both: the same values, to the bit, as the dense evaluation.

    Parameters
    ----------
    points : (f, m, 3) float
        Points in X, m; set i is tested against boxes i.
    centre_X : (f, b, 3) float
        Box centres in X, m.
    half_extents : (b, 3) float
        Half extents, m, >= 0, shared by the f sets.

    Returns
    -------
    depth : (f, b) float
        Metres, >= 0 (0 when no point of set i is inside box j).
    """
    p = np.asarray(points, dtype=float)
    c = np.asarray(centre_X, dtype=float)
    h = np.asarray(half_extents, dtype=float)
    if (
        p.ndim != 3
        or p.shape[-1] != 3
        or c.ndim != 3
        or c.shape[0] != p.shape[0]
        or (c.shape[-1] != 3 or h.shape != c.shape[1:])
    ):
        raise GeometryInputError(
            f"need points (f, m, 3), centres (f, b, 3), half extents (b, 3); found {p.shape},"
            f" {c.shape}, {h.shape}"
        )
    if not (np.isfinite(p).all() and np.isfinite(c).all() and np.isfinite(h).all()):
        raise GeometryInputError("points and box geometry must be finite")
    if np.any(h < 0):
        raise GeometryInputError(f"box half extents must be >= 0, found {h.min()}")
    depth = np.zeros(c.shape[:2])
    order = np.argsort(h, axis=1)
    for j in range(h.shape[0]):  # a few boxes
        # |d| < h along the box's two thinnest axes (the same test as |d| - h < 0)
        a0, a1 = order[j, 0], order[j, 1]
        inside = (np.abs(p[:, :, a0] - c[:, j, a0, None]) < h[j, a0]) & (
            np.abs(p[:, :, a1] - c[:, j, a1, None]) < h[j, a1]
        )
        fi, mi = np.nonzero(inside)
        if fi.size == 0:
            continue
        q = np.abs(p[fi, mi] - c[fi, j]) - h[j]
        worst = np.maximum(np.maximum(q[:, 0], q[:, 1]), q[:, 2])
        np.maximum.at(depth[:, j], fi, -worst)
    return depth


def _box_excess(points, R_X_B, centre_X, half_extents) -> np.ndarray:
    """Validated q = |p| - h per axis of every point in every box's frame: (..., m, 3)."""
    p = np.asarray(points, dtype=float)
    if p.ndim < 2 or p.shape[-1] != 3:
        raise GeometryInputError(f"points must have shape (..., m, 3), found {p.shape}")
    if not np.all(np.isfinite(p)):
        raise GeometryInputError("points must be finite")
    R = None if R_X_B is None else np.asarray(R_X_B, dtype=float)
    c = np.asarray(centre_X, dtype=float)
    h = np.asarray(half_extents, dtype=float)
    if (R is not None and R.shape[-2:] != (3, 3)) or c.shape[-1:] != (3,) or h.shape[-1:] != (3,):
        raise GeometryInputError(
            f"boxes need R (..., 3, 3), centre (..., 3), half extents (..., 3); found"
            f" {None if R is None else R.shape}, {c.shape}, {h.shape}"
        )
    if not ((R is None or np.isfinite(R).all()) and np.isfinite(c).all()
            and np.isfinite(h).all()):  # fmt: skip
        raise GeometryInputError("box geometry must be finite")
    if np.any(h < 0):
        raise GeometryInputError(f"box half extents must be >= 0, found {h.min()}")
    # Coordinates of every point in every box's frame: (..., m, 3).
    d = p - c[..., None, :]
    local = d if R is None else np.einsum("...ji,...mj->...mi", R, d)
    return np.abs(local) - h[..., None, :]


@dataclass(frozen=True)
class NearestContacts:
    """Per hand segment, the object point nearest its surface.

    Attributes
    ----------
    distance : (16,) float
        Least surface distance, metres (negative inside); +inf for an invalid segment.
    point_index : (16,) int
        Index of the object point attaining it; -1 for an invalid segment.
    hand_point : (16, 3) float
        Point of the segment's surface nearest that object point (the paper's hand contact
        point), metres. NaN exactly where ``valid`` is False (no geometry to give).
    valid : (16,) bool
        Which segments had geometry.
    """

    distance: np.ndarray
    point_index: np.ndarray
    hand_point: np.ndarray
    valid: np.ndarray


def _perpendicular(u: np.ndarray) -> np.ndarray:
    """A unit vector perpendicular to each u (..., 3) (any; used only on the bone axis)."""
    length = np.linalg.norm(u, axis=-1, keepdims=True)
    u = u / np.where(length > 0, length, 1.0)
    helper = np.where(np.abs(u[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    w = np.cross(u, helper)
    norm = np.linalg.norm(w, axis=-1, keepdims=True)
    return np.where(norm > 0, w / np.where(norm > 0, norm, 1.0), [0.0, 0.0, 1.0])


def nearest_contacts(segments, points: np.ndarray) -> NearestContacts:
    """The object point nearest each segment's surface, and the surface point nearest it.

    Parameters
    ----------
    segments : grasptrace.hand.HandSegments
        One frame (n == 1).
    points : (m, 3) float
        Object points in the segments' frame, metres; m >= 1.

    Returns
    -------
    NearestContacts

    Notes
    -----
    The surface point is the closest point c of the bone (or palm quadrilateral) moved by the
    radius (half thickness) toward the object point. Where the object point lies on the bone
    itself that direction is undefined; the pad direction is used for a capsule (any
    perpendicular when the segments carry none) and the triangle's normal for the palm.
    """
    p = _as_points(points)
    if p.shape[0] == 0:
        raise GeometryInputError("nearest_contacts needs at least one object point, found 0")
    n_frames = np.asarray(segments.a).shape[0]
    if n_frames != 1:
        raise GeometryInputError(
            f"nearest_contacts takes one frame of segments, found n = {n_frames}"
        )
    d = segment_surface_distances(segments, p)[0]
    _, _, radius, _, valid = _segment_arrays(segments)
    idx = np.argmin(d, axis=1)
    dist = d[np.arange(16), idx]
    q = p[idx]  # (16, 3) nearest object points
    hand = np.full((16, 3), np.nan)

    cap_ok = valid[0, 1:, None]
    a = np.where(cap_ok, np.asarray(segments.a, float)[0], 0.0)
    b = np.where(cap_ok, np.asarray(segments.b, float)[0], 0.0)
    c = point_segment_closest(q[1:], a, b)
    off = q[1:] - c
    norm = np.linalg.norm(off, axis=1, keepdims=True)
    pad = getattr(segments, "pad", None)
    bone = b - a
    fallback = _perpendicular(np.where(np.isfinite(bone), bone, 0.0))
    if pad is not None:
        pad0 = np.asarray(pad, float)[0]
        good = np.all(np.isfinite(pad0), axis=1, keepdims=True)
        fallback = np.where(good, np.where(good, pad0, 0.0), fallback)
    direction = np.where(norm > 0, off / np.where(norm > 0, norm, 1.0), fallback)
    hand[1:] = c + radius[:, None] * direction

    palm = np.asarray(segments.palm[0], float)
    if valid[0, 0]:
        tris = ((palm[0], palm[1], palm[2]), (palm[0], palm[2], palm[3]))
        best = min(
            (point_triangle_closest(q[0], *t) + (t,) for t in tris), key=lambda r: float(r[1])
        )
        closest, _, (A, B, C) = best
        off0 = q[0] - closest
        n0 = np.linalg.norm(off0)
        if n0 > 0:
            dir0 = off0 / n0
        else:
            nrm = np.cross(B - A, C - A)
            dir0 = nrm / np.linalg.norm(nrm) if np.linalg.norm(nrm) > 0 else np.array([0, 0, 1.0])
        hand[0] = closest + segments.palm_half_thickness * dir0

    valid = valid[0]
    hand[~valid] = np.nan
    return NearestContacts(
        distance=np.where(valid, dist, np.inf),
        point_index=np.where(valid, idx, -1).astype(int),
        hand_point=hand,
        valid=valid.copy(),
    )
