"""Oriented surface points of object meshes (analysis.md §4 "Object representation").

An object is represented by points on its surface with their unit outward normals, at least
``spacing`` apart (Poisson-disk sampling), spacing 4.0–7.5 mm depending on the object's size
[paper]; ``spacing = clip(bbox diagonal / 40, 4 mm, 7.5 mm)`` [ours].
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from grasptrace.errors import GrasptraceError

__all__ = [
    "OrientedPoints",
    "object_spacing",
    "oriented_points_from_mesh",
    "normals_from_points",
    "crop_near",
    "SPACING_MIN",
    "SPACING_MAX",
]

SPACING_MIN = 0.004  # m [paper: 4.0 mm]
SPACING_MAX = 0.0075  # m [paper: 7.5 mm]
_DIAGONAL_DIVISOR = 40.0  # [ours]
# Candidates per spacing² of area: the greedy pass keeps about 0.7 points per spacing², so
# 12 per spacing² leaves ~17 candidates per kept point, enough for a near-maximal packing.
_OVERSAMPLING = 12.0
_SAMPLING_SEED = 0  # fixed: the same mesh always gives the same points
_CACHE_SIZE = 16
# [ours] up to this many centres the (points x centres) distance table is built at once
# (8 doubles a point); beyond it a k-d tree over the centres keeps memory linear in the points.
_CROP_TABLE_MAX_CENTRES = 8


@dataclass(frozen=True)
class OrientedPoints:
    """Points on an object's surface with unit outward normals.

    Attributes
    ----------
    points : (m, 3) float
        Positions in the mesh's (object) frame, metres. Read-only.
    normals : (m, 3) float
        Unit outward normals, same frame. Read-only.
    spacing : float
        Minimum distance between any two points, metres.
    """

    points: np.ndarray
    normals: np.ndarray
    spacing: float

    def __post_init__(self) -> None:
        p = np.asarray(self.points, dtype=float)
        n = np.asarray(self.normals, dtype=float)
        if p.ndim != 2 or p.shape[1] != 3 or n.shape != p.shape:
            raise GrasptraceError(
                f"OrientedPoints: points and normals must both be (m, 3); "
                f"found {p.shape} and {n.shape}"
            )
        if p.shape[0] == 0:
            raise GrasptraceError("OrientedPoints: expected at least one point, found 0")
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(n))):
            raise GrasptraceError("OrientedPoints: points and normals must be finite")
        if not np.isfinite(self.spacing) or self.spacing <= 0:
            raise GrasptraceError(f"OrientedPoints: spacing must be > 0, found {self.spacing}")
        p = p.copy()
        n = n.copy()
        p.setflags(write=False)
        n.setflags(write=False)
        object.__setattr__(self, "points", p)
        object.__setattr__(self, "normals", n)
        object.__setattr__(self, "spacing", float(self.spacing))

    def __len__(self) -> int:
        return int(self.points.shape[0])


def _mesh_name(mesh: trimesh.Trimesh) -> str:
    meta = getattr(mesh, "metadata", None) or {}
    name = meta.get("name") or meta.get("file_name")
    return f"mesh '{name}'" if name else "mesh"


def _check_mesh(mesh: object) -> trimesh.Trimesh:
    if not isinstance(mesh, trimesh.Trimesh):
        raise GrasptraceError(
            f"expected a trimesh.Trimesh object mesh, found {type(mesh).__name__}"
        )
    name = _mesh_name(mesh)
    if len(mesh.faces) == 0 or len(mesh.vertices) == 0:
        raise GrasptraceError(
            f"{name}: expected a mesh with faces, found {len(mesh.vertices)} vertices and "
            f"{len(mesh.faces)} faces"
        )
    if not np.all(np.isfinite(mesh.vertices)):
        raise GrasptraceError(f"{name}: vertex coordinates must be finite")
    if not mesh.area > 0:
        raise GrasptraceError(f"{name}: expected a surface area > 0, found {mesh.area} m²")
    return mesh


def object_spacing(mesh: trimesh.Trimesh) -> float:
    """Point spacing for an object: ``clip(bbox diagonal / 40, 4 mm, 7.5 mm)`` [ours].

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Object mesh, metres.

    Returns
    -------
    float
        Spacing, metres.
    """
    mesh = _check_mesh(mesh)
    diagonal = float(np.linalg.norm(mesh.bounds[1] - mesh.bounds[0]))
    return float(np.clip(diagonal / _DIAGONAL_DIVISOR, SPACING_MIN, SPACING_MAX))


def _greedy_min_distance(points: np.ndarray, spacing: float) -> np.ndarray:
    """Indices of the points a sequential greedy pass (in index order) would keep.

    A point is kept when no earlier kept point lies within ``spacing``. Computed in parallel
    rounds instead of a loop over points: in each round every undecided point whose undecided
    neighbours all have larger indices is kept (the sequential pass would keep it too, since
    all its earlier neighbours are already rejected), and the neighbours of kept points are
    rejected. This yields exactly the sequential (lexicographically first) result.
    """
    n = points.shape[0]
    pairs = cKDTree(points).query_pairs(r=spacing, output_type="ndarray")
    if pairs.size == 0:
        return np.arange(n)
    # Edges in both directions, with i < j in `pairs`.
    lo, hi = pairs[:, 0], pairs[:, 1]
    state = np.zeros(n, dtype=np.int8)  # 0 undecided, 1 kept, -1 rejected
    while True:
        undecided = state == 0
        if not undecided.any():
            break
        live = undecided[lo] & undecided[hi]
        # A point is blocked if it has an undecided neighbour with a smaller index.
        blocked = np.zeros(n, dtype=bool)
        blocked[hi[live]] = True
        keep = undecided & ~blocked
        state[keep] = 1
        reject = np.zeros(n, dtype=bool)
        reject[hi[keep[lo]]] = True
        reject[lo[keep[hi]]] = True
        state[reject & (state == 0)] = -1
    return np.flatnonzero(state == 1)


def _outward_faces(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """A copy of the mesh with faces wound so their normals point outward where possible."""
    work = mesh.copy()
    if work.is_watertight:
        trimesh.repair.fix_normals(work, multibody=True)
        if work.volume < 0:  # fix_normals should prevent this; keep the guarantee explicit
            work.invert()
    return work


def _sample_surface(
    mesh: trimesh.Trimesh, count: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Uniform area-weighted surface samples: points (count, 3) and their face indices."""
    areas = mesh.area_faces
    cdf = np.cumsum(areas)
    face = np.searchsorted(cdf, rng.random(count) * cdf[-1], side="right")
    face = np.minimum(face, len(areas) - 1)
    tri = mesh.triangles[face]
    u, v = rng.random((2, count))
    flip = u + v > 1.0  # reflect into the triangle: uniform barycentric sampling
    u = np.where(flip, 1.0 - u, u)
    v = np.where(flip, 1.0 - v, v)
    pts = tri[:, 0] + u[:, None] * (tri[:, 1] - tri[:, 0]) + v[:, None] * (tri[:, 2] - tri[:, 0])
    return pts, face


_cache: OrderedDict[str, OrientedPoints] = OrderedDict()


def _cache_key(mesh: trimesh.Trimesh, spacing: float) -> str:
    h = hashlib.sha1()
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    h.update(np.float64(spacing).tobytes())
    return h.hexdigest()


def oriented_points_from_mesh(
    mesh: trimesh.Trimesh, spacing: float | None = None
) -> OrientedPoints:
    """Poisson-disk oriented surface points of a mesh.

    The surface is oversampled uniformly by area; a greedy pass then keeps samples at least
    ``spacing`` apart (exactly). Normals are the normals of the faces the points lie on; for
    watertight meshes the faces are first re-wound on a copy so that they point outward. For
    open meshes the faces' own winding is trusted. Results are cached per mesh and spacing
    (the returned arrays are read-only).

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Object mesh in its own frame, metres.
    spacing : float, optional
        Minimum point spacing, metres; default :func:`object_spacing`.

    Returns
    -------
    OrientedPoints

    Raises
    ------
    GrasptraceError
        If the mesh has no faces, non-finite vertices or zero area, or ``spacing`` <= 0.
    """
    mesh = _check_mesh(mesh)
    if spacing is None:
        spacing = object_spacing(mesh)
    spacing = float(spacing)
    if not np.isfinite(spacing) or spacing <= 0:
        raise GrasptraceError(f"spacing must be a finite length > 0 m, found {spacing}")
    key = _cache_key(mesh, spacing)
    hit = _cache.get(key)
    if hit is not None:
        _cache.move_to_end(key)
        return hit

    work = _outward_faces(mesh)
    count = int(np.ceil(_OVERSAMPLING * work.area / spacing**2)) + 16
    rng = np.random.default_rng(_SAMPLING_SEED)
    candidates, face = _sample_surface(work, count, rng)
    keep = _greedy_min_distance(candidates, spacing)
    normals = work.face_normals[face[keep]]
    # Degenerate faces never get sampled (zero area), so every normal is a unit vector.
    result = OrientedPoints(points=candidates[keep], normals=normals, spacing=spacing)

    _cache[key] = result
    if len(_cache) > _CACHE_SIZE:
        _cache.popitem(last=False)
    return result


def normals_from_points(points: np.ndarray, viewpoint: np.ndarray, k: int = 12) -> np.ndarray:
    """Unit normals of a point cloud by local PCA, oriented toward a viewpoint.

    Parameters
    ----------
    points : (m, 3) float
        Points, metres (m >= 3).
    viewpoint : (3,) float
        Position the normals should face (the camera centre), same frame.
    k : int
        Neighbours per point (including itself) for the local plane fit.

    Returns
    -------
    (m, 3) float
        Unit normals n with ``n · (viewpoint − p) >= 0``.
    """
    pts = np.asarray(points, dtype=float)
    vp = np.asarray(viewpoint, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 3:
        raise GrasptraceError(f"points: expected (m >= 3, 3), found {pts.shape}")
    if vp.shape != (3,):
        raise GrasptraceError(f"viewpoint: expected shape (3,), found {vp.shape}")
    k = int(min(max(k, 3), pts.shape[0]))
    _, idx = cKDTree(pts).query(pts, k=k)
    nb = pts[idx]  # (m, k, 3)
    centred = nb - nb.mean(axis=1, keepdims=True)
    cov = np.einsum("mki,mkj->mij", centred, centred)
    _, vecs = np.linalg.eigh(cov)
    n = vecs[:, :, 0]  # eigenvector of the smallest eigenvalue
    flip = np.einsum("mi,mi->m", n, vp - pts) < 0
    n[flip] *= -1.0
    return n


def crop_near(points: np.ndarray, centres: np.ndarray, radius: float) -> np.ndarray:
    """The points within ``radius`` of any of the centres (in their original order).

    Cropping a range image around where an object is (or is predicted to be) before fitting
    or drawing it: one function for the pipeline and the report.

    Parameters
    ----------
    points : (n, 3) float
        m, any frame.
    centres : (3,) or (c, 3) float
        m, the same frame.
    radius : float
        m, >= 0; a point at exactly ``radius`` is kept.

    Returns
    -------
    (k, 3) float
        The kept rows of ``points``.

    Raises
    ------
    GrasptraceError
        If the shapes are wrong, the centres not finite or the radius not a finite length >= 0.
    """
    pts = np.asarray(points, dtype=float)
    c = np.asarray(centres, dtype=float)
    c = c.reshape(1, 3) if c.shape == (3,) else c
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise GrasptraceError(f"crop_near: points: expected (n, 3), found {pts.shape}")
    if c.ndim != 2 or c.shape[1] != 3 or not np.isfinite(c).all():
        raise GrasptraceError(f"crop_near: centres: expected finite (c, 3), found {c.shape}")
    if not (np.isfinite(radius) and radius >= 0.0):
        raise GrasptraceError(f"crop_near: radius must be a finite length >= 0 m, found {radius}")
    if len(pts) == 0 or len(c) == 0:
        return pts[:0]
    if len(c) <= _CROP_TABLE_MAX_CENTRES:
        # |p - c|² for every pair; NaN points compare False and are dropped.
        d2 = np.einsum("nci,nci->nc", pts[:, None, :] - c[None], pts[:, None, :] - c[None])
        keep = (d2 <= radius * radius).any(axis=1)
    else:
        ok = np.isfinite(pts).all(axis=1)
        # (the tree's bound is strict: one ulp more keeps a point at exactly the radius)
        bound = float(np.nextafter(radius, np.inf))
        d, _ = cKDTree(c).query(np.where(ok[:, None], pts, 0.0), distance_upper_bound=bound)
        keep = ok & (d <= radius)
    return pts[keep]
