"""Scene geometry for the simulator: object meshes, exact distances, placement on a table.

Every object is a union of primitives (axis-aligned boxes, z-axis cylinders, spheres) in its
own frame O, with O's origin at the centre of the object's footprint on the table and +z up.
The primitives give exact signed distances (union = minimum, exact outside the object, which
is where grasp synthesis needs it); the mesh written to the recording is built from the same
primitives, watertight and without internal faces. The table is the plane z = 0 of W.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import trimesh

from grasptrace.errors import GrasptraceError
from grasptrace.transforms import apply_transform, invert_transform, make_transform, rot_z

__all__ = [
    "SimulationError",
    "Primitive",
    "ObjectShape",
    "PlacedObject",
    "Scene",
    "box_shape",
    "cylinder_shape",
    "sphere_shape",
    "stick_shape",
    "castle_shape",
    "toolbox_shape",
    "holder_shape",
    "jar_shape",
    "place_on_table",
    "sdf_gradient",
]

TABLE_HEIGHT = 0.0


class SimulationError(GrasptraceError):
    """A scenario cannot be simulated (no feasible grasp, no free place, bad override)."""


@dataclass(frozen=True)
class Primitive:
    """One solid primitive in the object frame O.

    Parameters
    ----------
    kind : {"box", "cylinder", "sphere"}
    center : (3,) float
        Centre in O, m.
    size : (3,) float
        Box: half extents (x, y, z). Cylinder (axis along O's z): (radius, radius, half
        height). Sphere: (radius, radius, radius). Metres.
    """

    kind: str
    center: tuple[float, float, float]
    size: tuple[float, float, float]

    def sdf(self, p: np.ndarray) -> np.ndarray:
        """Signed distance (m) of points ``p`` (n, 3) in O: negative inside."""
        q = p - np.asarray(self.center)
        s = np.asarray(self.size)
        if self.kind == "box":
            d = np.abs(q) - s
        elif self.kind == "cylinder":
            d = np.stack([np.hypot(q[:, 0], q[:, 1]) - s[0], np.abs(q[:, 2]) - s[2]], axis=1)
        elif self.kind == "sphere":
            return np.linalg.norm(q, axis=1) - s[0]
        else:
            raise SimulationError(f"unknown primitive kind {self.kind!r}")
        outside = np.linalg.norm(np.maximum(d, 0.0), axis=1)
        return outside + np.minimum(d.max(axis=1), 0.0)


@dataclass(frozen=True, eq=False)
class ObjectShape:
    """An object: primitives (exact distances) and the mesh written to the recording.

    Parameters
    ----------
    name : str
        Object name (also its file name in the bundle).
    primitives : tuple of Primitive
        The solid is their union, in O.
    mesh : trimesh.Trimesh
        Watertight surface of the union, in O, metres.
    footprint_radius : float
        Radius of a vertical cylinder about O's z axis that holds the object, m.
    kind : str
        What it is ("cylinder", "stick", "castle", ...), for descriptions.
    """

    name: str
    primitives: tuple[Primitive, ...]
    mesh: trimesh.Trimesh
    footprint_radius: float
    kind: str
    dims: dict = field(default_factory=dict)

    def sdf(self, points_O: np.ndarray) -> np.ndarray:
        """Signed distance (m) of points (..., 3) in O; exact outside the object."""
        p = np.asarray(points_O, dtype=float)
        flat = p.reshape(-1, 3)
        d = np.min([prim.sdf(flat) for prim in self.primitives], axis=0)
        return d.reshape(p.shape[:-1])

    @property
    def height(self) -> float:
        """Top of the object above its base, m."""
        return float(self.mesh.bounds[1, 2])


@dataclass(frozen=True, eq=False)
class PlacedObject:
    """An object shape with a pose ``T_W_O`` (4, 4)."""

    shape: ObjectShape
    T_W_O: np.ndarray

    def sdf_W(self, points_W: np.ndarray) -> np.ndarray:
        """Signed distance (m) of world points (..., 3)."""
        p = np.asarray(points_W, dtype=float)
        return self.shape.sdf(apply_transform(invert_transform(self.T_W_O), p))

    def mesh_W(self) -> trimesh.Trimesh:
        """The mesh in the world frame."""
        return self.shape.mesh.copy().apply_transform(self.T_W_O)

    def moved(self, T_W_O: np.ndarray) -> PlacedObject:
        """The same object at another pose."""
        return PlacedObject(self.shape, np.asarray(T_W_O, dtype=float))


@dataclass(frozen=True, eq=False)
class Scene:
    """Objects on a table (z = 0 in W)."""

    objects: tuple[PlacedObject, ...]
    table_height: float = TABLE_HEIGHT

    def names(self) -> tuple[str, ...]:
        return tuple(o.shape.name for o in self.objects)

    def get(self, name: str) -> PlacedObject:
        for o in self.objects:
            if o.shape.name == name:
                return o
        raise SimulationError(f"scene has no object {name!r} (objects: {self.names()})")

    def replaced(self, name: str, T_W_O: np.ndarray) -> Scene:
        """The scene with object ``name`` moved to ``T_W_O``."""
        self.get(name)
        objs = tuple(o.moved(T_W_O) if o.shape.name == name else o for o in self.objects)
        return Scene(objs, self.table_height)

    def obstacle_sdf(self, points_W: np.ndarray, exclude: Sequence[str] = ()) -> np.ndarray:
        """Distance (m) of world points (..., 3) to the table and every object not excluded."""
        p = np.asarray(points_W, dtype=float)
        d = p[..., 2] - self.table_height
        for o in self.objects:
            if o.shape.name not in exclude:
                d = np.minimum(d, o.sdf_W(p))
        return d

    def meshes_W(self) -> list[trimesh.Trimesh]:
        return [o.mesh_W() for o in self.objects]


def sdf_gradient(sdf, points: np.ndarray, eps: float = 1e-5) -> np.ndarray:
    """Unit outward normals (n, 3) of a signed distance function by central differences."""
    p = np.asarray(points, dtype=float)
    g = np.zeros_like(p)
    for k in range(3):
        e = np.zeros(3)
        e[k] = eps
        g[:, k] = (sdf(p + e) - sdf(p - e)) / (2 * eps)
    return g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-12)


# --------------------------------------------------------------------------------------------
# meshes


def _box_union_mesh(boxes: Sequence[tuple[np.ndarray, np.ndarray]]) -> trimesh.Trimesh:
    """Watertight surface of a union of axis-aligned boxes ``(lo, hi)``.

    The union is voxelized on the rectilinear grid of all box faces, so each cell is wholly in
    or out; boundary quads are emitted where occupancy changes. No internal faces remain.
    """
    lo = np.array([b[0] for b in boxes], dtype=float)
    hi = np.array([b[1] for b in boxes], dtype=float)
    axes = [np.unique(np.concatenate([lo[:, k], hi[:, k]]).round(9)) for k in range(3)]
    centers = [0.5 * (a[1:] + a[:-1]) for a in axes]
    cx, cy, cz = np.meshgrid(*centers, indexing="ij")
    c = np.stack([cx, cy, cz], axis=-1)
    occ = np.zeros(cx.shape, dtype=bool)
    for b_lo, b_hi in zip(lo, hi, strict=True):
        occ |= np.all((c > b_lo) & (c < b_hi), axis=-1)
    shape = tuple(len(a) for a in axes)
    vid = np.arange(np.prod(shape)).reshape(shape)
    faces = []
    for k in range(3):
        pad_width = [(0, 0)] * 3
        pad_width[k] = (1, 1)
        o = np.pad(occ, pad_width)
        lo_side = np.take(o, np.arange(0, o.shape[k] - 1), axis=k)
        hi_side = np.take(o, np.arange(1, o.shape[k]), axis=k)
        out_pos = lo_side & ~hi_side  # boundary with outward normal +axis k
        out_neg = hi_side & ~lo_side
        i, j = (k + 1) % 3, (k + 2) % 3  # (i, j, k) right-handed: e_i x e_j = e_k
        for mask, sign in ((out_pos, 1), (out_neg, -1)):
            idx = np.argwhere(mask)  # plane index along k, cell indices along i, j
            if len(idx) == 0:
                continue

            def corner(di: int, dj: int, idx=idx, i=i, j=j, k=k) -> np.ndarray:
                g = np.zeros((len(idx), 3), dtype=int)
                g[:, k] = idx[:, k]
                g[:, i] = idx[:, i] + di
                g[:, j] = idx[:, j] + dj
                return vid[g[:, 0], g[:, 1], g[:, 2]]

            a, b, cc, d = corner(0, 0), corner(1, 0), corner(1, 1), corner(0, 1)
            if sign > 0:
                faces += [np.stack([a, b, cc], 1), np.stack([a, cc, d], 1)]
            else:
                faces += [np.stack([a, cc, b], 1), np.stack([a, d, cc], 1)]
    gx, gy, gz = np.meshgrid(*axes, indexing="ij")
    vertices = np.stack([gx, gy, gz], axis=-1).reshape(-1, 3)
    mesh = trimesh.Trimesh(vertices, np.concatenate(faces), process=True)
    mesh.remove_unreferenced_vertices()
    return mesh


def _box_prims(boxes: Sequence[tuple[np.ndarray, np.ndarray]]) -> tuple[Primitive, ...]:
    out = []
    for b_lo, b_hi in boxes:
        b_lo, b_hi = np.asarray(b_lo, float), np.asarray(b_hi, float)
        out.append(Primitive("box", tuple(0.5 * (b_lo + b_hi)), tuple(0.5 * (b_hi - b_lo))))
    return tuple(out)


def _footprint(mesh: trimesh.Trimesh) -> float:
    return float(np.max(np.linalg.norm(mesh.vertices[:, :2], axis=1)))


def _box_union_shape(name: str, kind: str, boxes, dims: dict) -> ObjectShape:
    boxes = [(np.asarray(a, float), np.asarray(b, float)) for a, b in boxes]
    mesh = _box_union_mesh(boxes)
    return ObjectShape(name, _box_prims(boxes), mesh, _footprint(mesh), kind, dims)


def box_shape(name: str, size: Sequence[float], kind: str = "box") -> ObjectShape:
    """A box of full size (x, y, z) m standing on its base (O at the base centre)."""
    sx, sy, sz = (float(v) for v in size)
    lo, hi = np.array([-sx / 2, -sy / 2, 0.0]), np.array([sx / 2, sy / 2, sz])
    return _box_union_shape(name, kind, [(lo, hi)], {"size": (sx, sy, sz)})


def stick_shape(name: str, length: float, width: float) -> ObjectShape:
    """A square-section stick lying along O's x axis, ``width`` m square, ``length`` m long."""
    return box_shape(name, (length, width, width), kind="stick")


def cylinder_shape(name: str, radius: float, height: float, sections: int = 72) -> ObjectShape:
    """An upright cylinder (axis O's z), base on the table."""
    mesh = trimesh.creation.cylinder(radius=radius, height=height, sections=sections)
    mesh.apply_translation([0.0, 0.0, height / 2])
    prim = Primitive("cylinder", (0.0, 0.0, height / 2), (radius, radius, height / 2))
    return ObjectShape(
        name, (prim,), mesh, float(radius), "cylinder", {"radius": radius, "height": height}
    )


def sphere_shape(name: str, radius: float) -> ObjectShape:
    """A sphere resting on the table (centre at height ``radius``)."""
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=radius)
    mesh.apply_translation([0.0, 0.0, radius])
    prim = Primitive("sphere", (0.0, 0.0, radius), (radius, radius, radius))
    return ObjectShape(name, (prim,), mesh, float(radius), "sphere", {"radius": radius})


def castle_shape(
    name: str, hole: float, wall: float, height: float, tower: float = 0.0
) -> ObjectShape:
    """A castle: four walls around a square vertical hole, with optional corner towers.

    Parameters
    ----------
    hole : float
        Side of the square hole, m.
    wall : float
        Wall thickness, m.
    height : float
        Wall height, m.
    tower : float
        Extra height of the four corner towers (wall x wall blocks), m; 0 for none.
    """
    h2, o2 = hole / 2, hole / 2 + wall
    boxes = [
        ((-o2, -o2, 0), (o2, -h2, height)),
        ((-o2, h2, 0), (o2, o2, height)),
        ((-o2, -h2, 0), (-h2, h2, height)),
        ((h2, -h2, 0), (o2, h2, height)),
    ]
    if tower > 0:
        for sx in (-1, 1):
            for sy in (-1, 1):
                xs = sorted((sx * h2, sx * o2))
                ys = sorted((sy * h2, sy * o2))
                boxes.append(((xs[0], ys[0], 0), (xs[1], ys[1], height + tower)))
    return _box_union_shape(
        name, "castle", boxes, {"hole": hole, "wall": wall, "height": height, "tower": tower}
    )


def toolbox_shape(
    name: str,
    body: Sequence[float],
    post: float,
    post_height: float,
    bar: float,
) -> ObjectShape:
    """A box with a carrying handle: two posts on its top and a square bar across them.

    Parameters
    ----------
    body : (3,) float
        Full size of the body (x, y, z), m; the handle runs along x.
    post : float
        Side of the square posts, m.
    post_height : float
        Clear height under the bar, m.
    bar : float
        Side of the square bar, m.
    """
    bx, by, bz = (float(v) for v in body)
    xe = bx / 2 - 0.01
    boxes = [
        ((-bx / 2, -by / 2, 0), (bx / 2, by / 2, bz)),
        ((-xe, -post / 2, bz), (-xe + post, post / 2, bz + post_height)),
        ((xe - post, -post / 2, bz), (xe, post / 2, bz + post_height)),
        ((-xe, -bar / 2, bz + post_height), (xe, bar / 2, bz + post_height + bar)),
    ]
    dims = {"body": (bx, by, bz), "post": post, "post_height": post_height, "bar": bar}
    return _box_union_shape(name, "toolbox", boxes, dims)


def holder_shape(name: str, slot_length: float, slot_width: float, height: float) -> ObjectShape:
    """A holder block with a slot (along O's x) open at the top, for a card or key."""
    wall = 0.012
    lx, ly = slot_length / 2 + wall, slot_width / 2 + wall
    boxes = [
        ((-lx, -ly, 0), (lx, -slot_width / 2, height)),
        ((-lx, slot_width / 2, 0), (lx, ly, height)),
        ((-lx, -slot_width / 2, 0), (-slot_length / 2, slot_width / 2, height)),
        ((slot_length / 2, -slot_width / 2, 0), (lx, slot_width / 2, height)),
    ]
    dims = {"slot_length": slot_length, "slot_width": slot_width, "height": height}
    return _box_union_shape(name, "holder", boxes, dims)


def jar_shape(name: str, radius: float, height: float) -> ObjectShape:
    """A jar body (cylinder); its cap is a separate :func:`cylinder_shape` on top."""
    shape = cylinder_shape(name, radius, height)
    return ObjectShape(
        name, shape.primitives, shape.mesh, shape.footprint_radius, "jar", shape.dims
    )


# --------------------------------------------------------------------------------------------
# placement


def place_on_table(
    shapes: Sequence[ObjectShape],
    rng: np.random.Generator,
    *,
    region: tuple[tuple[float, float], tuple[float, float]] = ((-0.3, 0.3), (-0.05, 0.3)),
    gap: float = 0.08,
    fixed: Sequence[PlacedObject] = (),
    max_tries: int = 2000,
) -> list[np.ndarray]:
    """Random poses ``T_W_O`` on the table (random yaw) without interpenetration.

    Objects are kept ``gap`` m apart (footprint circles), which also leaves room for the hand.

    Returns
    -------
    list of (4, 4) float
    """
    placed = [(o.T_W_O[:2, 3], o.shape.footprint_radius) for o in fixed]
    poses = []
    (x0, x1), (y0, y1) = region
    for shape in shapes:
        for _ in range(max_tries):
            xy = rng.uniform([x0, y0], [x1, y1])
            if all(np.linalg.norm(xy - c) >= r + shape.footprint_radius + gap for c, r in placed):
                break
        else:
            raise SimulationError(
                f"no free place on the table for {shape.name!r} after {max_tries} tries"
            )
        placed.append((xy, shape.footprint_radius))
        poses.append(make_transform(rot_z(rng.uniform(-np.pi, np.pi)), [xy[0], xy[1], 0.0]))
    return poses


def free_spot(
    shape: ObjectShape,
    start_xy: np.ndarray,
    distance: tuple[float, float],
    others: Sequence[PlacedObject],
    rng: np.random.Generator,
    *,
    region: tuple[tuple[float, float], tuple[float, float]] = ((-0.35, 0.35), (-0.1, 0.32)),
    gap: float = 0.08,
    max_tries: int = 2000,
) -> np.ndarray:
    """A table position ``distance`` m (range) from ``start_xy`` clear of ``others``, (2,)."""
    (x0, x1), (y0, y1) = region
    for _ in range(max_tries):
        d = rng.uniform(*distance)
        a = rng.uniform(-np.pi, np.pi)
        xy = np.asarray(start_xy) + d * np.array([np.cos(a), np.sin(a)])
        if not (x0 <= xy[0] <= x1 and y0 <= xy[1] <= y1):
            continue
        if all(
            np.linalg.norm(xy - o.T_W_O[:2, 3])
            >= o.shape.footprint_radius + shape.footprint_radius + gap
            for o in others
        ):
            return xy
    raise SimulationError(f"no free spot for {shape.name!r} at {distance} m from {start_xy}")
