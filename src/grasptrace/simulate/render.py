"""Range images by ray casting: a table plane and triangle meshes seen by a depth camera.

The camera follows recording.md: +z along the optical axis, +x right, +y down; pixel (u, v)
with depth z is the camera point ``((u - cx) z / fx, (v - cy) z / fy, z)``, so the pixel centres
sit at integer (u, v). Depth is exact per pixel: the triangle meshes are rasterized with a
vectorized z-buffer (for each triangle the pixel centres of its screen bounding box, an inside
test on the projected triangle, which is exact because a perspective projection maps triangles
to triangles, and the depth from intersecting the pixel's ray with the triangle's plane); the
table is intersected analytically.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import trimesh

from grasptrace.errors import GrasptraceError
from grasptrace.transforms import apply_transform, invert_transform, make_transform

__all__ = ["render_depth", "backproject", "default_camera", "camera_rays"]

# Triangle/pixel candidate pairs handled per vectorized chunk: bounds memory (~100 B per pair).
PAIRS_PER_CHUNK = 1_000_000


def _rng(rng: np.random.Generator | int | None) -> np.random.Generator:
    return rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)


def _intrinsics(intrinsics: Mapping[str, float]) -> tuple[float, float, float, float, int, int]:
    try:
        fx, fy, cx, cy = (float(intrinsics[k]) for k in ("fx", "fy", "cx", "cy"))
        w, h = int(intrinsics["width"]), int(intrinsics["height"])
    except KeyError as exc:
        raise GrasptraceError(
            f"camera intrinsics: expected keys fx, fy, cx, cy, width, height, missing {exc}"
        ) from exc
    if fx <= 0 or fy <= 0 or w <= 0 or h <= 0:
        raise GrasptraceError(
            f"camera intrinsics: expected fx, fy, width, height > 0, found {dict(intrinsics)}"
        )
    return fx, fy, cx, cy, w, h


def camera_rays(intrinsics: Mapping[str, float]) -> np.ndarray:
    """Ray directions of every pixel in the camera frame, scaled to unit z.

    Returns
    -------
    (height, width, 3) float
        ``((u - cx) / fx, (v - cy) / fy, 1)``: the camera point at depth z is ``z`` times this.
    """
    fx, fy, cx, cy, w, h = _intrinsics(intrinsics)
    u, v = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    return np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u)], axis=-1)


def default_camera(
    look_at: Sequence[float] = (0.0, 0.0, 0.0),
    distance: float = 1.0,
    elevation_deg: float = 60.0,
    azimuth_deg: float = -90.0,
    width: int = 640,
    height: int = 480,
    fx: float = 525.0,
    fy: float = 525.0,
) -> tuple[dict, np.ndarray]:
    """A depth camera looking at a point from above the table.

    Parameters
    ----------
    look_at : (3,) float
        World point on the optical axis, m.
    distance : float
        Camera distance from ``look_at``, m.
    elevation_deg : float
        Angle of the camera above the horizontal plane through ``look_at``; 90 looks straight
        down.
    azimuth_deg : float
        Direction of the camera from ``look_at`` in the x-y plane, from +x toward +y; the
        default -90 places it on the -y side looking toward +y.
    width, height : int
        Image size, pixels.
    fx, fy : float
        Focal lengths, pixels; the principal point is the image centre ((w-1)/2, (h-1)/2).

    Returns
    -------
    intrinsics : dict
        ``fx, fy, cx, cy, width, height``.
    T_world_camera : (4, 4) float
        Camera +z toward ``look_at``, +x right (horizontal), +y down in the image.
    """
    target = np.asarray(look_at, dtype=float)
    el, az = np.radians(elevation_deg), np.radians(azimuth_deg)
    offset = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    position = target + distance * offset
    z = -offset
    x = np.cross(z, [0.0, 0.0, 1.0])
    if np.linalg.norm(x) < 1e-9:  # looking straight down/up: keep the image x along world +x
        x = np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    intrinsics = {
        "fx": float(fx),
        "fy": float(fy),
        "cx": (width - 1) / 2.0,
        "cy": (height - 1) / 2.0,
        "width": int(width),
        "height": int(height),
    }
    R = np.column_stack([x, y, z])
    R[np.abs(R) < 1e-15] = 0.0  # drop rounding dust (cos 90 deg) from the metadata
    return intrinsics, make_transform(R, position)


def _repeat_ranges(starts: np.ndarray, counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Owner index and value of every element of the ranges starts[i] + (0 .. counts[i]-1)."""
    owner = np.repeat(np.arange(len(counts)), counts)
    local = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    return owner, starts[owner] + local


def _rasterize(
    V_C: np.ndarray,
    F: np.ndarray,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    w: int,
    h: int,
    near: float,
    cull_back_faces: bool,
    zbuf: np.ndarray,
    cosbuf: np.ndarray,
) -> None:
    """Z-buffer the triangles (camera-frame vertices V_C, faces F) into zbuf/cosbuf in place.

    zbuf (h*w,) holds the nearest depth so far (inf = nothing), cosbuf the |cos| of the angle
    between that pixel's ray and the surface normal there. Candidate pixels are generated per
    scanline span of each projected triangle (not its bounding box, which for long thin
    triangles holds far more pixels than the triangle).
    """
    tri = V_C[F]  # (f, 3, 3)
    # Triangles crossing the near plane would need clipping; objects sit well in front of it.
    tri = tri[np.all(tri[:, :, 2] > near, axis=1)]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # (f, 3), camera frame
    offset = np.einsum("fi,fi->f", normal, tri[:, 0])  # plane: normal . X = offset
    if cull_back_faces:
        # Outward normals of a closed mesh: a face is seen only from its front (offset < 0,
        # the camera at the origin on the normal's side); a back face is always hidden.
        front = offset < 0
        tri, normal, offset = tri[front], normal[front], offset[front]
    if len(tri) == 0:
        return
    pu = fx * tri[:, :, 0] / tri[:, :, 2] + cx  # (f, 3) projected vertices
    pv = fy * tri[:, :, 1] / tri[:, :, 2] + cy
    area2 = (pu[:, 1] - pu[:, 0]) * (pv[:, 2] - pv[:, 0]) - (pu[:, 2] - pu[:, 0]) * (
        pv[:, 1] - pv[:, 0]
    )
    v0 = np.maximum(np.ceil(pv.min(axis=1)), 0).astype(np.int64)
    v1 = np.minimum(np.floor(pv.max(axis=1)), h - 1).astype(np.int64)
    live = (v1 >= v0) & (pu.max(axis=1) >= 0) & (pu.min(axis=1) <= w - 1)
    live &= np.abs(area2) > 1e-12
    idx = np.flatnonzero(live)
    if len(idx) == 0:
        return
    nnorm = np.linalg.norm(normal, axis=1)

    # Scanlines: one (triangle, row) pair per pixel row the triangle spans.
    owner, row = _repeat_ranges(v0[idx], v1[idx] - v0[idx] + 1)
    fr = idx[owner]
    vf = row.astype(float)
    lo = np.full(len(fr), np.inf)
    hi = np.full(len(fr), -np.inf)
    for i, j in ((0, 1), (1, 2), (2, 0)):
        ua, va, ub, vb = pu[fr, i], pv[fr, i], pu[fr, j], pv[fr, j]
        crosses = ((vf - va) * (vf - vb) <= 0) & (va != vb)
        with np.errstate(divide="ignore", invalid="ignore"):
            u_e = ua + (vf - va) * (ub - ua) / (vb - va)
        lo = np.where(crosses, np.minimum(lo, u_e), lo)
        hi = np.where(crosses, np.maximum(hi, u_e), hi)
    # A little slack so that pixel centres on an edge are tested (inside test below decides).
    u0 = np.maximum(np.ceil(lo - 1e-7), 0)
    u1 = np.minimum(np.floor(hi + 1e-7), w - 1)
    span = np.where(np.isfinite(lo) & (u1 >= u0), u1 - u0 + 1, 0).astype(np.int64)
    u0 = np.where(span > 0, u0, 0).astype(np.int64)

    # Chunks of about PAIRS_PER_CHUNK candidate pixels bound the memory.
    ends = np.cumsum(span)
    if ends[-1] == 0:
        return
    cuts = np.unique(np.searchsorted(ends, np.arange(PAIRS_PER_CHUNK, ends[-1], PAIRS_PER_CHUNK)))
    for sel in np.split(np.arange(len(span)), cuts):
        if len(sel) == 0:
            continue
        k, u = _repeat_ranges(u0[sel], span[sel])
        f = fr[sel][k]
        v = row[sel][k]
        uf, vf = u.astype(float), v.astype(float)
        # Edge functions on the projected triangle, normalized by its signed doubled area:
        # barycentric weights; inside when all are >= 0 (a small slack closes shared edges).
        a = area2[f]
        w0 = ((pu[f, 1] - uf) * (pv[f, 2] - vf) - (pu[f, 2] - uf) * (pv[f, 1] - vf)) / a
        w1 = ((pu[f, 2] - uf) * (pv[f, 0] - vf) - (pu[f, 0] - uf) * (pv[f, 2] - vf)) / a
        eps = -1e-9
        inside = (w0 >= eps) & (w1 >= eps) & (1.0 - w0 - w1 >= eps)
        f, u, v = f[inside], u[inside], v[inside]
        dx = (u - cx) / fx
        dy = (v - cy) / fy
        ndotd = normal[f, 0] * dx + normal[f, 1] * dy + normal[f, 2]
        ok = np.abs(ndotd) > 1e-15
        f, u, v, dx, dy, ndotd = f[ok], u[ok], v[ok], dx[ok], dy[ok], ndotd[ok]
        z = offset[f] / ndotd  # exact ray-plane depth (camera z) at this pixel centre
        cos = np.abs(ndotd) / (nnorm[f] * np.sqrt(dx * dx + dy * dy + 1.0))
        pix = v * w + u
        # Nearest candidate per pixel in this chunk, then merge into the z-buffer.
        order = np.lexsort((z, pix))
        pix, z, cos = pix[order], z[order], cos[order]
        first = np.ones(len(pix), dtype=bool)
        first[1:] = pix[1:] != pix[:-1]
        pix, z, cos = pix[first], z[first], cos[first]
        closer = z < zbuf[pix]
        zbuf[pix[closer]] = z[closer]
        cosbuf[pix[closer]] = cos[closer]


def render_depth(
    meshes_W: Sequence[trimesh.Trimesh],
    intrinsics: Mapping[str, float],
    T_world_camera: np.ndarray,
    *,
    table_height: float = 0.0,
    table_extent: tuple[tuple[float, float], tuple[float, float]] | None = (
        (-0.6, 0.6),
        (-0.45, 0.45),
    ),
    rng: np.random.Generator | int | None = None,
    depth_noise_m: float = 0.0015,
    noise_reference_depth_m: float = 1.0,
    dropout: float = 0.005,
    grazing_angle_deg: float = 80.0,
    depth_scale: float = 0.0001,
    near_m: float = 0.05,
    max_range_m: float | None = None,
    cull_back_faces: bool = True,
) -> np.ndarray:
    """Render a 16-bit depth image of a table top and meshes by exact ray casting.

    Parameters
    ----------
    meshes_W : sequence of trimesh.Trimesh
        Meshes in the world frame, metres.
    intrinsics : dict
        ``fx, fy, cx, cy`` (pixels), ``width, height``.
    T_world_camera : (4, 4) float
        Camera pose in the world (+z optical axis, +x right, +y down).
    table_height : float
        Height of the table plane z = table_height, m.
    table_extent : ((xmin, xmax), (ymin, ymax)) or None
        The table's rectangle in world x, y, m; None renders no table.
    rng : numpy Generator, int or None
        Source of noise and dropout.
    depth_noise_m : float
        Depth noise standard deviation at ``noise_reference_depth_m``, m; it grows with z²
        (structured-light / stereo sensors): ``std(z) = depth_noise_m (z / z_ref)²``.
    noise_reference_depth_m : float
        The depth at which the noise std equals ``depth_noise_m``, m.
    dropout : float
        Fraction of valid pixels set to 0 (no reading) at random.
    grazing_angle_deg : float
        Pixels whose ray meets the surface at more than this angle from the surface normal
        read 0, as a real sensor loses such returns.
    depth_scale : float
        Metres per depth unit of the output.
    near_m : float
        Triangles with a vertex closer than this to the camera plane are not drawn (no
        clipping), m.
    max_range_m : float, optional
        Depths beyond this read 0; default the largest depth the uint16 image can hold.
    cull_back_faces : bool
        Skip the back faces of closed, outward-oriented meshes (watertight, consistent winding,
        positive volume), which can never be the first hit from outside; about halves the work.
        Open meshes are always drawn two-sided.

    Returns
    -------
    (height, width) uint16
        Depth units (``depth * depth_scale`` = camera z, m); 0 = no reading.
    """
    fx, fy, cx, cy, w, h = _intrinsics(intrinsics)
    if not depth_scale > 0:
        raise GrasptraceError(f"render_depth: expected depth_scale > 0, found {depth_scale}")
    if not 0.0 <= dropout < 1.0:
        raise GrasptraceError(f"render_depth: expected 0 <= dropout < 1, found {dropout}")
    gen = _rng(rng)
    T_W_C = np.asarray(T_world_camera, dtype=float)
    T_C_W = invert_transform(T_W_C)
    rays_C = camera_rays(intrinsics).reshape(-1, 3)
    zbuf = np.full(h * w, np.inf)
    cosbuf = np.zeros(h * w)

    if table_extent is not None:
        # Ray X_W = o + z * D_W (z the camera depth since the camera ray has unit z).
        o = T_W_C[:3, 3]
        D = rays_C @ T_W_C[:3, :3].T
        with np.errstate(divide="ignore", invalid="ignore"):
            z = (table_height - o[2]) / D[:, 2]
        P = o + z[:, None] * D
        (xmin, xmax), (ymin, ymax) = table_extent
        hit = (
            np.isfinite(z)
            & (z > near_m)
            & (P[:, 0] >= xmin)
            & (P[:, 0] <= xmax)
            & (P[:, 1] >= ymin)
            & (P[:, 1] <= ymax)
        )
        zbuf[hit] = z[hit]
        cosbuf[hit] = np.abs(D[hit, 2]) / np.linalg.norm(D[hit], axis=1)

    for mesh in meshes_W:
        V_C = apply_transform(T_C_W, np.asarray(mesh.vertices, dtype=float))
        F = np.asarray(mesh.faces, dtype=np.int64)
        cull = cull_back_faces and mesh.is_watertight and mesh.is_winding_consistent
        cull = cull and mesh.volume > 0  # outward normals
        _rasterize(V_C, F, fx, fy, cx, cy, w, h, near_m, cull, zbuf, cosbuf)

    valid = np.isfinite(zbuf) & (cosbuf >= np.cos(np.radians(grazing_angle_deg)))
    z = np.where(valid, zbuf, 0.0)
    if depth_noise_m > 0:
        std = depth_noise_m * (z / noise_reference_depth_m) ** 2
        z = z + std * gen.standard_normal(z.shape)
    if dropout > 0:
        valid &= gen.random(z.shape) >= dropout
    limit = 65535 * depth_scale if max_range_m is None else min(max_range_m, 65535 * depth_scale)
    d = np.rint(z / depth_scale)
    valid &= (d >= 1) & (z <= limit)
    return np.where(valid, d, 0).astype(np.uint16).reshape(h, w)


def backproject(
    depth: np.ndarray,
    depth_scale: float,
    intrinsics: Mapping[str, float],
    T_world_camera: np.ndarray,
) -> np.ndarray:
    """World points of the valid pixels of a depth image (recording.md formula).

    Parameters
    ----------
    depth : (height, width) integer array
        Depth units; 0 = no reading.
    depth_scale : float
        Metres per depth unit.
    intrinsics : dict
        ``fx, fy, cx, cy, width, height``.
    T_world_camera : (4, 4) float

    Returns
    -------
    (m, 3) float
        World points, metres, of the non-zero pixels in row-major (v, u) order.
    """
    fx, fy, cx, cy, w, h = _intrinsics(intrinsics)
    depth = np.asarray(depth)
    if depth.shape != (h, w):
        raise GrasptraceError(
            f"backproject: expected a depth image of shape ({h}, {w}), found {depth.shape}"
        )
    v, u = np.nonzero(depth)
    z = depth[v, u].astype(float) * depth_scale
    P_C = np.column_stack([(u - cx) * z / fx, (v - cy) * z / fy, z])
    return apply_transform(np.asarray(T_world_camera, dtype=float), P_C)
