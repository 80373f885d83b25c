"""Table plane, elevation maps and their differences (analysis.md §3.1–3.2).

Range images arrive as world-frame point clouds (the io layer back-projects depth PNGs). The
table plane is fitted by RANSAC and refined by least squares; an elevation map grids the
heights above it (maximum per cell); the difference of the "before" and "after" maps gives
the regions an object was taken from or put on, whose centroids are the objects' gross
positions.

Plane frame P: origin at the foot of the world origin on the plane, z along the upward plane
normal, x along the world x axis projected onto the plane. Elevation maps are grids in P's
x–y coordinates; a height is the signed distance above the plane.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from grasptrace.errors import GrasptraceError
from grasptrace.transforms import apply_transform, invert_transform, make_transform

__all__ = [
    "TableNotFoundError",
    "GridMismatchError",
    "TablePlane",
    "ElevationMap",
    "Region",
    "fit_table_plane",
    "elevation_map",
    "difference_regions",
    "largest_region",
    "vanished_points",
]


class TableNotFoundError(GrasptraceError):
    """No plane that could be the table was found in a range image."""


class GridMismatchError(GrasptraceError):
    """Two elevation maps do not share a plane and cell size, so they cannot be compared."""


@dataclass(frozen=True)
class TablePlane:
    """The table plane ``normal · p = offset`` (world frame).

    Attributes
    ----------
    normal : (3,) float
        Unit normal, pointing up (toward +z of the world).
    offset : float
        ``normal · p`` of points on the plane, metres.
    inliers : (m,) bool
        Which input points lie within the inlier band of the final plane.
    rms : float
        RMS distance of the inliers to the plane, metres.
    T_W_P : (4, 4) float
        Plane frame (module docstring) in the world.
    """

    normal: np.ndarray
    offset: float
    inliers: np.ndarray
    rms: float
    T_W_P: np.ndarray

    def heights(self, points_W: np.ndarray) -> np.ndarray:
        """Signed heights (m) above the plane of points (..., 3) in the world frame."""
        return np.asarray(points_W, dtype=float) @ self.normal - self.offset

    @property
    def inlier_fraction(self) -> float:
        """Fraction of the input points that are inliers."""
        return float(self.inliers.mean()) if self.inliers.size else 0.0


@dataclass(frozen=True)
class ElevationMap:
    """Maximum height above the table per grid cell.

    Cell (i, j) covers plane coordinates ``x in origin[0] + cell·[j, j+1)``,
    ``y in origin[1] + cell·[i, i+1)``.

    Attributes
    ----------
    heights : (ny, nx) float
        Maximum height above the plane in each cell, metres; 0 where ``valid`` is False.
    valid : (ny, nx) bool
        Cells that hold at least one point.
    origin : (2,) float
        Plane coordinates (x, y) of the corner of cell (0, 0), metres; a multiple of ``cell``.
    cell : float
        Cell size, metres.
    T_W_P : (4, 4) float
        Plane frame in the world.
    """

    heights: np.ndarray
    valid: np.ndarray
    origin: np.ndarray
    cell: float
    T_W_P: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        """Grid shape (ny, nx)."""
        return tuple(self.heights.shape)  # type: ignore[return-value]

    def cells_of(
        self, points_W: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Where finite world points (m, 3) fall on the grid: plane coordinates (m, 3) (z the
        height above the plane), row i and column j (m,) (0 outside), and whether inside."""
        p_P = apply_transform(invert_transform(self.T_W_P), points_W)
        ny, nx = self.heights.shape
        ij = np.floor((p_P[:, :2] - self.origin) / self.cell).astype(np.int64)
        inside = (ij[:, 0] >= 0) & (ij[:, 1] >= 0) & (ij[:, 0] < nx) & (ij[:, 1] < ny)
        return p_P, np.where(inside, ij[:, 1], 0), np.where(inside, ij[:, 0], 0), inside


@dataclass(frozen=True)
class Region:
    """A connected set of cells where the elevation changed.

    Attributes
    ----------
    kind : str
        ``"taken"`` (the before-map is higher: an object was removed) or ``"put"`` (the
        after-map is higher: an object was placed).
    n_cells : int
        Number of cells.
    area : float
        Area, m².
    centroid_W : (3,) float
        Centroid of the cells, on the table plane, world frame, metres.
    mean_height : float
        Mean height of the higher map over the region, metres.
    max_height : float
        Largest height of the higher map over the region, metres.
    volume : float
        Volume between the two maps over the region, m³.
    top_height : float
        95th percentile of the higher map's heights over the region, metres: the height of
        the object's top, robust to a few outlying range points (0 when not computed).
    bbox_P : (2, 2) float
        ``[[x_min, y_min], [x_max, y_max]]`` of the region's cells in plane coordinates, m.
    """

    kind: str
    n_cells: int
    area: float
    centroid_W: np.ndarray
    mean_height: float
    max_height: float
    bbox_P: np.ndarray
    volume: float = 0.0
    top_height: float = 0.0

    def top_centroid_W(self, T_W_P: np.ndarray) -> np.ndarray:
        """The centroid raised by ``mean_height`` along the plane normal of ``T_W_P``."""
        return self.centroid_W + self.mean_height * np.asarray(T_W_P)[:3, 2]


def _as_points(points_W: np.ndarray, name: str) -> np.ndarray:
    pts = np.asarray(points_W, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise GrasptraceError(f"{name}: expected an (m, 3) array of points, found {pts.shape}")
    return pts[np.all(np.isfinite(pts), axis=1)]


def _plane_frame(normal: np.ndarray, offset: float) -> np.ndarray:
    z = normal
    x = np.array([1.0, 0.0, 0.0]) - z[0] * z
    if np.linalg.norm(x) < 1e-6:  # a vertical plane: fall back on world y
        x = np.array([0.0, 1.0, 0.0]) - z[1] * z
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_transform(np.stack([x, y, z], axis=1), offset * z)


def _lsq_plane(pts: np.ndarray) -> tuple[np.ndarray, float]:
    c = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - c, full_matrices=False)
    n = vt[2]
    if n[2] < 0:
        n = -n
    return n, float(n @ c)


def fit_table_plane(
    points_W: np.ndarray,
    rng: np.random.Generator | int | None = None,
    inlier_band: float = 0.003,
    *,
    n_hypotheses: int = 256,
    n_score_points: int = 4000,
    max_tilt_deg: float = 30.0,
    min_inlier_fraction: float = 0.2,
    refine_iterations: int = 3,
) -> TablePlane:
    """Fit the table plane: RANSAC, then least squares on the inliers.

    Parameters
    ----------
    points_W : (m, 3) float
        Range points in the world frame (z up), metres. Non-finite rows are ignored.
    rng : numpy Generator, int or None
        Randomness of the RANSAC samples.
    inlier_band : float
        A point is an inlier when its distance to the plane is at most this, metres [spec:
        "about 3 mm inlier band"; read here as the half-width].
    n_hypotheses : int
        RANSAC plane hypotheses (from random point triples) [ours].
    n_score_points : int
        Random subset of points the hypotheses are scored on (speed) [ours].
    max_tilt_deg : float
        Hypotheses whose normal is tilted more than this from world z are rejected, so that
        a wall or a large object side is not taken for the table [ours].
    min_inlier_fraction : float
        Below this fraction of inliers there is no table [ours].
    refine_iterations : int
        Least-squares refits (each re-selects the inliers) [ours].

    Returns
    -------
    TablePlane

    Raises
    ------
    TableNotFoundError
        If there are fewer than 3 finite points, or no near-horizontal plane holds at least
        ``min_inlier_fraction`` of the points.
    """
    raw = np.asarray(points_W, dtype=float)
    if raw.ndim != 2 or raw.shape[1] != 3:
        raise GrasptraceError(f"points_W: expected an (m, 3) array of points, found {raw.shape}")
    finite = np.all(np.isfinite(raw), axis=1)
    pts = raw[finite]
    if pts.shape[0] < 3:
        raise TableNotFoundError(
            f"table plane: expected at least 3 finite range points, found {pts.shape[0]}"
        )
    gen = np.random.default_rng(rng)
    score_idx = gen.choice(pts.shape[0], size=min(n_score_points, pts.shape[0]), replace=False)
    score = pts[score_idx]
    tri = pts[gen.integers(0, pts.shape[0], size=(n_hypotheses, 3))]  # (h, 3, 3)
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(normals, axis=1)
    ok = norm > 1e-12
    normals[ok] /= norm[ok, None]
    normals[normals[:, 2] < 0] *= -1.0
    ok &= normals[:, 2] >= np.cos(np.radians(max_tilt_deg))
    if not ok.any():
        raise TableNotFoundError(
            f"table plane: no RANSAC hypothesis within {max_tilt_deg}° of horizontal among "
            f"{n_hypotheses} (the range image shows no table)"
        )
    normals, tri = normals[ok], tri[ok]
    offsets = np.einsum("hi,hi->h", normals, tri[:, 0])
    dist = np.abs(score @ normals.T - offsets)  # (s, h)
    counts = (dist <= inlier_band).sum(axis=0)
    best = int(np.argmax(counts))
    n, d = normals[best], float(offsets[best])

    for _ in range(max(refine_iterations, 1)):
        inl = np.abs(pts @ n - d) <= inlier_band
        if inl.sum() < 3:
            break
        n, d = _lsq_plane(pts[inl])
    resid = pts @ n - d
    inl = np.abs(resid) <= inlier_band
    frac = inl.mean()
    tilt = np.degrees(np.arccos(np.clip(n[2], -1.0, 1.0)))
    if frac < min_inlier_fraction or tilt > max_tilt_deg:
        raise TableNotFoundError(
            f"table plane: expected a near-horizontal plane holding at least "
            f"{min_inlier_fraction:.0%} of the points, found at best {frac:.1%} "
            f"(tilt {tilt:.1f}°)"
        )
    inliers = np.zeros(raw.shape[0], dtype=bool)
    inliers[np.flatnonzero(finite)[inl]] = True
    rms = float(np.sqrt(np.mean(resid[inl] ** 2)))
    return TablePlane(normal=n, offset=d, inliers=inliers, rms=rms, T_W_P=_plane_frame(n, d))


def elevation_map(
    points_W: np.ndarray,
    plane: TablePlane,
    cell: float = 0.003,
    bounds: tuple[float, float, float, float] | None = None,
) -> ElevationMap:
    """Grid the heights above the table plane (maximum per cell).

    Parameters
    ----------
    points_W : (m, 3) float
        Range points in the world frame, metres. Non-finite rows are ignored.
    plane : TablePlane
        The table plane (use the same plane for maps that will be compared).
    cell : float
        Cell size, metres [spec: 2–5 mm].
    bounds : (x_min, y_min, x_max, y_max), optional
        Extent in plane coordinates, metres; default the points' extent. The grid origin is
        snapped down to a multiple of ``cell`` so that maps of one plane share cell borders.

    Returns
    -------
    ElevationMap
    """
    if not np.isfinite(cell) or cell <= 0:
        raise GrasptraceError(f"elevation map: cell must be > 0 m, found {cell}")
    pts = _as_points(points_W, "points_W")
    if pts.shape[0] == 0:
        raise GrasptraceError("elevation map: expected range points, found none (all empty)")
    p_P = apply_transform(invert_transform(plane.T_W_P), pts)
    if bounds is None:
        lo = p_P[:, :2].min(axis=0)
        hi = p_P[:, :2].max(axis=0)
    else:
        b = np.asarray(bounds, dtype=float)
        if b.shape != (4,) or not np.all(np.isfinite(b)) or b[2] <= b[0] or b[3] <= b[1]:
            raise GrasptraceError(
                f"elevation map: bounds must be finite (x_min, y_min, x_max, y_max) with "
                f"max > min, found {bounds}"
            )
        lo, hi = b[:2], b[2:]
    origin = np.floor(lo / cell + 1e-9) * cell
    nx, ny = np.maximum(np.ceil((hi - origin) / cell - 1e-9).astype(int), 1)
    ij = np.floor((p_P[:, :2] - origin) / cell).astype(np.int64)
    ij[:, 0] = np.minimum(ij[:, 0], nx - 1)  # points exactly on the far border
    ij[:, 1] = np.minimum(ij[:, 1], ny - 1)
    inside = (ij[:, 0] >= 0) & (ij[:, 1] >= 0) & (ij[:, 0] < nx) & (ij[:, 1] < ny)
    flat = ij[inside, 1] * nx + ij[inside, 0]
    grid = np.full(nx * ny, -np.inf)
    np.maximum.at(grid, flat, p_P[inside, 2])
    valid = np.isfinite(grid)
    heights = np.where(valid, grid, 0.0).reshape(ny, nx)
    return ElevationMap(
        heights=heights,
        valid=valid.reshape(ny, nx),
        origin=origin,
        cell=float(cell),
        T_W_P=plane.T_W_P.copy(),
    )


def _overlap(
    before: ElevationMap, after: ElevationMap
) -> tuple[tuple[slice, slice], tuple[slice, slice], np.ndarray]:
    """Slices of both maps over their common cells, and the plane origin of that overlap."""
    if not np.isclose(before.cell, after.cell, rtol=1e-9, atol=0.0):
        raise GridMismatchError(
            f"elevation maps: expected equal cell sizes, found {before.cell} m (before) and "
            f"{after.cell} m (after)"
        )
    if not np.allclose(before.T_W_P, after.T_W_P, atol=1e-9):
        raise GridMismatchError(
            "elevation maps: expected maps over the same table plane (build both with the "
            "plane fitted to one image), found different plane frames"
        )
    cell = before.cell
    shift = np.round((after.origin - before.origin) / cell).astype(int)  # after - before
    if not np.allclose(after.origin - before.origin, shift * cell, atol=1e-6 * cell):
        raise GridMismatchError(
            "elevation maps: grid origins are not a whole number of cells apart"
        )
    b_ny, b_nx = before.heights.shape
    a_ny, a_nx = after.heights.shape
    x0, y0 = max(0, shift[0]), max(0, shift[1])  # in before's indices
    x1, y1 = min(b_nx, shift[0] + a_nx), min(b_ny, shift[1] + a_ny)
    if x1 <= x0 or y1 <= y0:
        raise GridMismatchError("elevation maps: the before and after maps do not overlap")
    sb = (slice(y0, y1), slice(x0, x1))
    sa = (slice(y0 - shift[1], y1 - shift[1]), slice(x0 - shift[0], x1 - shift[0]))
    return sb, sa, before.origin + cell * np.array([x0, y0])


def difference_regions(
    before: ElevationMap,
    after: ElevationMap,
    *,
    threshold: float = 0.005,
    min_cells: int = 20,
    min_volume: float | None = None,
    join_gap: float = 0.0,
) -> tuple[Region, ...]:
    """Connected regions where the elevation changed between two maps.

    Only cells observed in both maps are compared. Cells where the before-map is higher than
    the after-map by more than ``threshold`` form "taken" regions, cells where the after-map is
    higher form "put" regions; regions are 8-connected components (scipy.ndimage.label).

    Parameters
    ----------
    before, after : ElevationMap
        Maps over the same plane and cell size (their extents may differ; the overlap is used).
    threshold : float
        Height change that counts, metres [spec: about 5 mm].
    min_cells : int
        Smaller regions are dropped as noise [ours: 20 cells, 1.8 cm² at 3 mm cells]...
    min_volume : float, optional
        ... unless the volume between the maps over them is at least this, m³, and they have
        at least 4 cells (thin objects such as a key standing upright cover few cells).
    join_gap : float
        Changed cells closer than about this are one region, m (default 0: only touching
        cells). The top edge of a thin blade seen edge-on breaks into pieces a few cells
        apart [ours]; the region's cells, area and volume are still only the changed cells.

    Returns
    -------
    tuple of Region
        Largest first. Empty when nothing changed (see :func:`largest_region` for a warning).
    """
    if not np.isfinite(threshold) or threshold <= 0:
        raise GrasptraceError(f"difference: threshold must be > 0 m, found {threshold}")
    if not (np.isfinite(join_gap) and join_gap >= 0):
        raise GrasptraceError(f"difference: join_gap must be >= 0 m, found {join_gap}")
    sb, sa, origin = _overlap(before, after)
    hb, ha = before.heights[sb], after.heights[sa]
    both = before.valid[sb] & after.valid[sa]
    cell = before.cell
    T_W_P = before.T_W_P
    structure = np.ones((3, 3), dtype=bool)
    regions: list[Region] = []
    for kind, mask, top, change in (
        ("taken", both & (hb - ha > threshold), hb, hb - ha),
        ("put", both & (ha - hb > threshold), ha, ha - hb),
    ):
        if join_gap > 0:
            # Label the dilated mask, then keep the labels on the changed cells only.
            grow = int(np.ceil(join_gap / (2.0 * cell)))
            joined, n = ndimage.label(
                ndimage.binary_dilation(mask, structure=structure, iterations=grow),
                structure=structure,
            )
            labels = np.where(mask, joined, 0)
        else:
            labels, n = ndimage.label(mask, structure=structure)
        if n == 0:
            continue
        idx = np.arange(1, n + 1)
        counts = np.bincount(labels.ravel(), minlength=n + 1)[1:]
        rows, cols = np.nonzero(labels)
        lab = labels[rows, cols]
        xs = origin[0] + cell * (cols + 0.5)
        ys = origin[1] + cell * (rows + 0.5)
        cx = np.bincount(lab, weights=xs, minlength=n + 1)[1:] / counts
        cy = np.bincount(lab, weights=ys, minlength=n + 1)[1:] / counts
        mean_h = np.bincount(lab, weights=top[rows, cols], minlength=n + 1)[1:] / counts
        volume = np.bincount(lab, weights=change[rows, cols], minlength=n + 1)[1:] * cell**2
        max_h = ndimage.maximum(top, labels, idx)
        x_min = ndimage.minimum(xs, lab, idx) - 0.5 * cell
        x_max = ndimage.maximum(xs, lab, idx) + 0.5 * cell
        y_min = ndimage.minimum(ys, lab, idx) - 0.5 * cell
        y_max = ndimage.maximum(ys, lab, idx) + 0.5 * cell
        centroids = apply_transform(T_W_P, np.stack([cx, cy, np.zeros(n)], axis=1))
        keep = counts >= min_cells
        if min_volume is not None:
            keep |= (counts >= 4) & (volume >= min_volume)
        kept = np.flatnonzero(keep)
        if kept.size == 0:
            continue
        top95 = ndimage.labeled_comprehension(
            top, labels, idx[kept], lambda v: np.percentile(v, 95), float, 0.0
        )
        for r, t95 in zip(kept, np.atleast_1d(top95), strict=True):
            regions.append(
                Region(
                    kind=kind,
                    n_cells=int(counts[r]),
                    area=float(counts[r] * cell**2),
                    centroid_W=centroids[r],
                    mean_height=float(mean_h[r]),
                    max_height=float(max_h[r]),
                    bbox_P=np.array([[x_min[r], y_min[r]], [x_max[r], y_max[r]]]),
                    volume=float(volume[r]),
                    top_height=float(t95),
                )
            )
    regions.sort(key=lambda r: -r.n_cells)
    return tuple(regions)


def vanished_points(
    points_W: np.ndarray,
    other: ElevationMap,
    threshold: float = 0.005,
    region: Region | None = None,
) -> np.ndarray:
    """Which points of one range image are gone in the other: the points of a moved object.

    A point is gone when it stands more than ``threshold`` above the other image's map at its
    cell (a cell the other image did not observe says nothing: such points are not counted).
    Objects that stayed, such as a holder the object was taken from, keep their points, so
    these are the points the moved object's model has to explain [ours].

    Parameters
    ----------
    points_W : (m, 3) float
        Range points of one image ("before" for taken objects), world frame, metres.
    other : ElevationMap
        The map of the other image ("after"), over the plane the points are measured from.
    threshold : float
        Height change that counts, metres (as for :func:`difference_regions`).
    region : Region, optional
        Keep only points over the region's bounding box, grown by one cell.

    Returns
    -------
    (m,) bool
        True for the points that are gone; non-finite rows are False.
    """
    pts = np.asarray(points_W, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise GrasptraceError(f"points_W: expected an (m, 3) array of points, found {pts.shape}")
    if not np.isfinite(threshold) or threshold <= 0:
        raise GrasptraceError(f"vanished points: threshold must be > 0 m, found {threshold}")
    finite = np.all(np.isfinite(pts), axis=1)
    p_P, i, j, inside = other.cells_of(np.where(finite[:, None], pts, 0.0))
    inside &= finite
    gone = inside & other.valid[i, j] & (p_P[:, 2] - other.heights[i, j] > threshold)
    if region is not None:
        lo, hi = region.bbox_P[0] - other.cell, region.bbox_P[1] + other.cell
        gone &= np.all((p_P[:, :2] >= lo) & (p_P[:, :2] <= hi), axis=1)
    return gone


def height_under(points_W: np.ndarray, other: ElevationMap) -> float | None:
    """The median height of ``other`` under some points: what they stood on, m.

    For the points of an object taken away (``vanished_points`` of the 'before' image) and
    the 'after' map, this is the height of whatever the object stood on: the table (about 0),
    or another object that stayed (a jar whose cap was taken off) [ours].

    Parameters
    ----------
    points_W : (m, 3) float
    other : ElevationMap

    Returns
    -------
    float or None
        None when no point falls on a cell ``other`` observed.
    """
    pts = _as_points(points_W, "points_W")
    _, i, j, inside = other.cells_of(pts)
    seen = inside & other.valid[i, j]
    return float(np.median(other.heights[i[seen], j[seen]])) if seen.any() else None


def free_space_violation(
    emap: ElevationMap, points_W: np.ndarray, tolerance: float = 0.005
) -> float:
    """How much of a posed surface the range image saw through: the fraction of its cells
    where the image's highest point lies more than ``tolerance`` below the surface's [ours].

    An object at the pose would show its top (or something above it would): a camera that saw
    lower, in a cell it observed, contradicts the pose. Cells the image did not observe say
    nothing.

    Parameters
    ----------
    emap : ElevationMap
        Map of the range image (the "before" image for the object's pose before the task).
    points_W : (m, 3) float
        Surface points of the posed model, world frame, metres.
    tolerance : float
        Height that counts as seen through, metres (> 0).

    Returns
    -------
    float
        In [0, 1]; 0 when the surface covers no observed cell.
    """
    pts = np.asarray(points_W, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or not np.all(np.isfinite(pts)):
        raise GrasptraceError(f"points_W: expected finite (m, 3) points, found shape {pts.shape}")
    if not np.isfinite(tolerance) or tolerance <= 0:
        raise GrasptraceError(f"free-space violation: tolerance must be > 0 m, found {tolerance}")
    p_P, i, j, inside = emap.cells_of(pts)
    nx = emap.heights.shape[1]
    flat = i[inside] * nx + j[inside]
    top = np.full(emap.heights.size, -np.inf)
    np.maximum.at(top, flat, p_P[inside, 2])
    cells = np.isfinite(top) & emap.valid.ravel()
    if not cells.any():
        return 0.0
    return float(np.mean(emap.heights.ravel()[cells] < top[cells] - tolerance))


def largest_region(
    regions: tuple[Region, ...], kind: str = "taken"
) -> tuple[Region | None, tuple[str, ...]]:
    """The largest region of a kind (the moved object's gross position), with warnings.

    Parameters
    ----------
    regions : tuple of Region
        From :func:`difference_regions`.
    kind : str
        ``"taken"`` or ``"put"``.

    Returns
    -------
    region : Region or None
        None when there is no region of that kind.
    warnings : tuple of str
    """
    if kind not in ("taken", "put"):
        raise GrasptraceError(f"region kind: expected 'taken' or 'put', found {kind!r}")
    of_kind = [r for r in regions if r.kind == kind]
    if not of_kind:
        return None, (
            f"no '{kind}' region in the elevation difference: the before and after range "
            f"images show no object {'removed' if kind == 'taken' else 'placed'}",
        )
    return max(of_kind, key=lambda r: r.n_cells), ()
