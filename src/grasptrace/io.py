"""Reading recording bundles (recording.md, spec v1).

:func:`load_recording` reads ``recording.toml`` and every file it names, converts to SI units,
puts the hand streams on one uniform timeline (linear interpolation for positions and angles,
spherical for orientations) and reports gaps longer than 0.25 s without bridging them.
Every problem raises :class:`~grasptrace.errors.RecordingError` naming the file, the key or
line, and what was expected and found. Nothing in the bundle is ever written.
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import tomllib
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from grasptrace.csvio import read_numeric_csv
from grasptrace.errors import GrasptraceError, RecordingError
from grasptrace.hand import (
    HAND_BREADTH_DEFAULT,
    HAND_LENGTH_DEFAULT,
    KEYPOINT_NAMES,
    HandModel,
    glove_columns,
    hand_size_problem,
)
from grasptrace.transforms import apply_transform, check_transform, make_transform
from grasptrace.units import LENGTH_UNITS, RECORDING_LENGTH_UNITS

__all__ = [
    "FORMAT",
    "GAP_THRESHOLD_S",
    "Gap",
    "StreamInfo",
    "RangeImage",
    "ObjectInfo",
    "Recording",
    "RecordingScene",
    "load_recording",
    "load_scene",
    "read_metadata",
]

FORMAT = "grasptrace-recording/1"
GAP_THRESHOLD_S = 0.25
_MESH_SUFFIXES = {".ply", ".stl", ".obj"}
MAX_IMAGE_PIXELS = 4096 * 4096
MAX_MESH_BYTES = 512 * 1024**2
MAX_PLY_VERTICES = 50_000_000
# [ours] plausibility bounds that catch wrong units and clocks at the boundary:
MAX_RATE_HZ = 10_000.0  # a hand stream sampled faster than this has time stamps not in seconds
MIN_RATE_HZ = 5.0  # slower than this: a warning (too slow to follow a hand)
MAX_POSITION_M = 100.0  # tracker / keypoint positions farther from the origin: wrong units
MIN_OBJECT_SIZE_M = 0.002  # object meshes: bounding-box diagonal, metres
MAX_OBJECT_SIZE_M = 3.0
SPARSE_DEPTH_FRACTION = 0.1  # fewer valid depth pixels than this fraction: a warning


@dataclass(frozen=True)
class Gap:
    """A stretch of a stream with no sample for longer than the gap threshold, s."""

    stream: str
    start: float
    end: float

    @property
    def duration(self) -> float:
        return self.end - self.start


@dataclass(frozen=True)
class StreamInfo:
    """What a hand stream held before resampling."""

    name: str
    file: str
    rows: int
    start: float
    end: float
    rate_hz: float  # median sample rate
    missing_rows: int  # rows with a missing field (dropped before resampling)


@dataclass(frozen=True)
class RangeImage:
    """A range image back-projected into the world.

    Attributes
    ----------
    role : {"before", "after"}
    file : str
    kind : {"depth-png", "points-ply"}
    points_W : (m, 3) float, metres
    camera_center_W : (3,) float or None
        The camera's optical centre (None for a point cloud without a camera).
    T_world_camera : (4, 4) float or None
    shape : (int, int) or None
        Image (height, width) for depth images.
    pixel_index : (m,) int or None
        Flat pixel index of each point (depth images).
    """

    role: str
    file: str
    kind: str
    points_W: np.ndarray
    camera_center_W: np.ndarray | None
    T_world_camera: np.ndarray | None
    shape: tuple[int, int] | None = None
    pixel_index: np.ndarray | None = field(default=None, repr=False)


@dataclass(frozen=True)
class ObjectInfo:
    """An object model: a mesh in the object's own frame (metres), and an optional pose track."""

    name: str
    file: str
    mesh: Any  # trimesh.Trimesh
    track_t: np.ndarray | None = None  # (k,) s
    track_T_W_O: np.ndarray | None = None  # (k, 4, 4)


@dataclass(frozen=True)
class Recording:
    """A recording on one uniform timeline.

    Attributes
    ----------
    path : pathlib.Path
    meta : dict
        The parsed recording.toml.
    model : HandModel
    description : str
    t : (n,) float
        The uniform timeline, s, on the recording's clock.
    rate_hz : float
    glove_rad : (n, 18|22) float or None
        Glove angles, radians (NaN inside gaps).
    T_W_Rs : (n, 4, 4) float or None
        The tracker sensor's pose in the world (identity inside gaps).
    T_W_Hs : (n, 4, 4) float or None
        The hand frame H in the world from the tracker (identity inside gaps).
    keypoints_W : (n, 21, 3) float or None
        Keypoints in the world; NaN where missing.
    frame_valid : (n,) bool
        False inside a gap of a hand stream.
    streams : tuple of StreamInfo
    gaps : tuple of Gap
    range_images : tuple of RangeImage
    objects : tuple of ObjectInfo
    truth : dict or None
    warnings : tuple of str
    """

    path: pathlib.Path
    meta: dict
    model: HandModel
    description: str
    t: np.ndarray
    rate_hz: float
    glove_rad: np.ndarray | None
    T_W_Rs: np.ndarray | None
    T_W_Hs: np.ndarray | None
    keypoints_W: np.ndarray | None
    frame_valid: np.ndarray
    streams: tuple[StreamInfo, ...]
    gaps: tuple[Gap, ...]
    range_images: tuple[RangeImage, ...]
    objects: tuple[ObjectInfo, ...]
    truth: dict | None
    warnings: tuple[str, ...]

    @property
    def hand(self) -> str:
        return self.model.side

    @property
    def n(self) -> int:
        return self.t.shape[0]

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0]) if self.n else 0.0

    def range_image(self, role: str) -> RangeImage | None:
        """The range image of a role ("before" or "after"), or None."""
        for r in self.range_images:
            if r.role == role:
                return r
        return None


# --------------------------------------------------------------------------- metadata helpers


class _Meta:
    """Typed access to recording.toml with precise errors."""

    def __init__(self, label: str) -> None:
        self.label = label

    def err(self, key: str, message: str) -> RecordingError:
        return RecordingError(message, file=self.label, key=key)

    def get(self, table: dict, key: str, prefix: str, kinds: tuple, *, required: bool = True,
            default: Any = None) -> Any:  # fmt: skip
        full = f"{prefix}{key}"
        if key not in table:
            if required:
                raise self.err(full, "required key is missing")
            return default
        value = table[key]
        if bool in kinds or not isinstance(value, bool):
            if isinstance(value, kinds):
                return value
        names = " or ".join(k.__name__ for k in kinds)
        raise self.err(full, f"expected {names}, found {type(value).__name__} {value!r}")

    def number(self, table: dict, key: str, prefix: str, *, required: bool = True,
               default: float | None = None, positive: bool = False) -> float | None:  # fmt: skip
        v = self.get(table, key, prefix, (int, float), required=required, default=default)
        if v is None:
            return None
        if not math.isfinite(v):
            raise self.err(f"{prefix}{key}", f"expected a finite number, found {v!r}")
        if positive and v <= 0:
            raise self.err(f"{prefix}{key}", f"expected a positive number, found {v!r}")
        return float(v)

    def choice(self, table: dict, key: str, prefix: str, choices: tuple, *, required: bool = True,
               default: str | None = None) -> str:  # fmt: skip
        v = self.get(table, key, prefix, (str,), required=required, default=default)
        if v not in choices:
            raise self.err(
                f"{prefix}{key}", f"expected one of {', '.join(map(repr, choices))}, found {v!r}"
            )
        return v

    def transform(self, table: dict, key: str, prefix: str) -> np.ndarray:
        full = f"{prefix}{key}"
        if key not in table:
            return np.eye(4)
        try:
            T = check_transform(table[key], name=full)
        except GrasptraceError as exc:
            raise self.err(full, str(exc).removeprefix(f"{full}: ")) from None
        return T


def _bundle_file(root: pathlib.Path, rel: Any, meta: _Meta, key: str) -> tuple[pathlib.Path, str]:
    """Resolve a path named in recording.toml, refusing anything outside the bundle."""
    if not isinstance(rel, str) or not rel.strip():
        raise meta.err(key, f"expected a relative file path, found {rel!r}")
    if "\x00" in rel or any(ord(c) < 32 for c in rel):
        raise meta.err(key, f"path {rel!r} holds a control character")
    if len(rel) > 1024 or any(len(part) > 255 for part in rel.replace("\\", "/").split("/")):
        raise meta.err(key, f"path of {len(rel)} characters is too long ({rel[:40]!r}...)")
    try:
        return _resolve_bundle_file(root, rel, meta, key)
    except (OSError, ValueError) as exc:
        raise meta.err(key, f"path {rel!r} cannot be opened: {exc}") from None


def _resolve_bundle_file(root: pathlib.Path, rel: str, meta: _Meta, key: str):
    p = pathlib.PurePosixPath(rel.replace("\\", "/"))
    if p.is_absolute() or pathlib.PureWindowsPath(rel).drive:
        raise meta.err(key, f"path {rel!r} is absolute: paths must be relative to the bundle")
    if ".." in p.parts:
        raise meta.err(key, f"path {rel!r} leaves the bundle ('..')")
    full = root / pathlib.Path(*p.parts)
    real_root = root.resolve()
    try:
        real = full.resolve()
    except (OSError, RuntimeError):
        raise meta.err(key, f"path {rel!r} cannot be resolved (symlink loop?)") from None
    if real != real_root and real_root not in real.parents:
        raise meta.err(key, f"path {rel!r} points outside the bundle (to {real})")
    if not full.exists():
        raise RecordingError("file named in recording.toml does not exist", file=rel, key=key)
    if not full.is_file():
        raise RecordingError("expected a regular file", file=rel, key=key)
    if not os.access(full, os.R_OK):
        raise RecordingError("file is not readable (permissions)", file=rel, key=key)
    return full, rel


def read_metadata(path: pathlib.Path | str) -> dict:
    """Parse ``recording.toml`` of a bundle folder (or the file itself) into a dict."""
    path = pathlib.Path(path)
    toml_path = path / "recording.toml" if path.is_dir() else path
    if not path.exists():
        raise RecordingError("recording folder does not exist", file=str(path))
    if not toml_path.is_file():
        raise RecordingError(
            "not a recording bundle: recording.toml is missing", file=str(toml_path)
        )
    try:
        text = toml_path.read_bytes()
    except OSError as exc:
        raise RecordingError(f"cannot read: {exc.strerror}", file="recording.toml") from None
    if len(text) > 1024**2:
        raise RecordingError("recording.toml is larger than 1 MiB", file="recording.toml")
    if text.startswith(b"\xef\xbb\xbf"):  # a UTF-8 byte-order mark (some editors write one)
        text = text[3:]
    try:
        meta = tomllib.loads(text.decode("utf-8"))
    except UnicodeDecodeError:
        raise RecordingError("not UTF-8 text", file="recording.toml") from None
    except tomllib.TOMLDecodeError as exc:
        raise RecordingError(f"TOML syntax error: {exc}", file="recording.toml") from None
    return meta


# --------------------------------------------------------------------------- streams


def _median_rate(t: np.ndarray) -> float:
    if t.size < 2:
        return 0.0
    return float(1.0 / np.median(np.diff(t)))


def _gaps(stream: str, t: np.ndarray, threshold: float) -> list[Gap]:
    d = np.diff(t)
    idx = np.flatnonzero(d > threshold)
    return [Gap(stream, float(t[i]), float(t[i + 1])) for i in idx]


def _read_glove(root, meta, m: _Meta):
    g = meta["glove"]
    if not isinstance(g, dict):
        raise m.err("glove", "expected a table")
    path, rel = _bundle_file(root, m.get(g, "file", "glove.", (str,)), m, "glove.file")
    sensors = m.get(g, "sensors", "glove.", (int,))
    if sensors not in (18, 22):
        raise m.err("glove.sensors", f"expected 18 or 22, found {sensors!r}")
    units = m.choice(g, "units", "glove.", ("deg", "rad", "raw"))
    cols = glove_columns(sensors)
    table = read_numeric_csv(path, ("t",) + cols, label=rel)
    values = table[:, 1:]
    if units == "raw":
        gains, offsets = [], []
        for key in ("gain", "offset"):
            arr = m.get(g, key, "glove.", (list,))
            try:
                a = np.array(arr, dtype=float)
            except (TypeError, ValueError):
                raise m.err(f"glove.{key}", "expected a list of numbers") from None
            if a.shape != (sensors,) or not np.isfinite(a).all():
                raise m.err(
                    f"glove.{key}", f"expected {sensors} finite numbers, found shape {a.shape}"
                )
            (gains if key == "gain" else offsets).append(a)
        values = gains[0] * (values - offsets[0])
        values = np.deg2rad(values)
    elif units == "deg":
        values = np.deg2rad(values)
    _refuse_beyond(
        values, np.deg2rad(400.0), rel, cols,
        lambda v: f"joint angle {np.rad2deg(v):.1f}° is beyond ±400°: wrong units"
        f" (declared {units!r})?",
    )  # fmt: skip
    return rel, table[:, 0], values, sensors


def _read_tracker(root, meta, m: _Meta):
    tr = meta["tracker"]
    if not isinstance(tr, dict):
        raise m.err("tracker", "expected a table")
    path, rel = _bundle_file(root, m.get(tr, "file", "tracker.", (str,)), m, "tracker.file")
    units = m.choice(tr, "position_units", "tracker.", RECORDING_LENGTH_UNITS)
    orient = m.choice(tr, "orientation", "tracker.", ("azimuth-elevation-roll", "quaternion-wxyz"))
    T_W_S = m.transform(tr, "T_world_source", "tracker.")
    T_R_H = m.transform(tr, "T_sensor_hand", "tracker.")
    if orient == "azimuth-elevation-roll":
        cols = ("t", "x", "y", "z", "azimuth", "elevation", "roll")
    else:
        cols = ("t", "x", "y", "z", "qw", "qx", "qy", "qz")
    table = read_numeric_csv(path, cols, label=rel)
    pos = table[:, 1:4] * LENGTH_UNITS[units]
    _check_positions(pos, rel, ("x", "y", "z"), units)
    ok = np.all(np.isfinite(table[:, 1:]), axis=1)
    if orient == "azimuth-elevation-roll":
        ang = table[:, 4:7]
        _refuse_beyond(
            ang, 720.0, rel, cols[4:7],
            lambda v: f"angle {v!r} is beyond ±720°: orientations are degrees",
        )  # fmt: skip
        quat_xyzw = np.full((len(table), 4), np.nan)
        if ok.any():
            quat_xyzw[ok] = Rotation.from_euler("ZYX", ang[ok], degrees=True).as_quat()
    else:
        q = table[:, 4:8]
        norm = np.linalg.norm(q, axis=1)
        bad = ok & ((norm < 0.5) | (norm > 1.5))
        if bad.any():
            r = int(np.argmax(bad))
            raise RecordingError(
                f"quaternion norm {norm[r]:.4g} is far from 1", file=rel, row=r + 2, key="qw"
            )
        quat_xyzw = q[:, [1, 2, 3, 0]] / norm[:, None]
    return rel, table[:, 0], pos, quat_xyzw, ok, T_W_S, T_R_H


def _read_keypoints(root, meta, m: _Meta):
    kt = meta["keypoints"]
    if not isinstance(kt, dict):
        raise m.err("keypoints", "expected a table")
    path, rel = _bundle_file(root, m.get(kt, "file", "keypoints.", (str,)), m, "keypoints.file")
    units = m.choice(kt, "units", "keypoints.", RECORDING_LENGTH_UNITS, required=False, default="m")
    # [ours] "wrist": keypoints in a wrist-local frame with the global motion removed (vision
    # trackers often give these); recording.md v1 is silent, "world" is its meaning.
    m.choice(kt, "frame", "keypoints.", ("world", "wrist"), required=False, default="world")
    cols = ("t",) + tuple(f"{k}_{a}" for k in KEYPOINT_NAMES for a in "xyz")
    table = read_numeric_csv(path, cols, label=rel)
    kp = table[:, 1:].reshape(-1, 21, 3) * LENGTH_UNITS[units]
    _check_positions(kp.reshape(len(kp), -1), rel, cols[1:], units)
    # A keypoint is missing where any of its coordinates is.
    kp[~np.all(np.isfinite(kp), axis=2)] = np.nan
    return rel, table[:, 0], kp


def _check_positions(pos: np.ndarray, rel: str, cols, units: str) -> None:
    """Refuse positions (k, c) farther than MAX_POSITION_M from the origin (wrong units)."""
    _refuse_beyond(
        pos, MAX_POSITION_M, rel, cols,
        lambda v: f"position {v:.4g} m is beyond ±{MAX_POSITION_M:g} m: wrong units"
        f" (declared {units!r})?",
    )  # fmt: skip


def _refuse_beyond(values: np.ndarray, limit: float, rel: str, cols, message) -> None:
    """Raise for the first value (k, c) with |v| > limit (NaN ignored), naming line and column.

    ``message(v)`` words the error for the offending value ``v``; ``cols[c]`` names column c.
    """
    bad = np.abs(np.nan_to_num(values)) > limit
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise RecordingError(message(float(values[r, c])), file=rel, row=int(r) + 2, key=cols[c])


def _interp_columns(t_new: np.ndarray, t: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Linear interpolation of each column (values (k, c)) at t_new, NaN-free input."""
    out = np.empty((t_new.size, values.shape[1]))
    for c in range(values.shape[1]):  # loop over columns (≤ 63), not frames
        out[:, c] = np.interp(t_new, t, values[:, c])
    return out


def _gap_mask(t_new: np.ndarray, t_samples: np.ndarray, threshold: float) -> np.ndarray:
    """True where t_new lies strictly inside a stretch with no sample for > threshold."""
    j = np.searchsorted(t_samples, t_new, side="right")
    j = np.clip(j, 1, t_samples.size - 1)
    span = t_samples[j] - t_samples[j - 1]
    inside = (t_new > t_samples[j - 1]) & (t_new < t_samples[j])
    return inside & (span > threshold)


# --------------------------------------------------------------------------- range and objects


def _read_depth_png(path: pathlib.Path, rel: str, spec: dict, m: _Meta, key: str):
    from PIL import Image

    intr = m.get(spec, "intrinsics", key + ".", (dict,))
    ip = key + ".intrinsics."
    fx, fy = (m.number(intr, k, ip, positive=True) for k in ("fx", "fy"))
    cx, cy = (m.number(intr, k, ip) for k in ("cx", "cy"))
    width = m.get(intr, "width", ip, (int,))
    height = m.get(intr, "height", ip, (int,))
    if width <= 0 or height <= 0 or width * height > MAX_IMAGE_PIXELS:
        raise m.err(ip + "width", f"image size {width}x{height} is not plausible")
    scale = m.number(spec, "depth_scale", key + ".", positive=True)
    T_W_C = m.transform(spec, "T_world_camera", key + ".")
    try:
        with Image.open(path) as img:
            if img.format != "PNG":
                raise RecordingError(f"expected a PNG image, found {img.format}", file=rel)
            if img.size != (width, height):
                raise RecordingError(
                    f"image is {img.size[0]}x{img.size[1]} pixels, the intrinsics say"
                    f" {width}x{height}",
                    file=rel,
                )
            if img.mode not in ("I;16", "I;16B", "I;16L", "I"):
                raise RecordingError(
                    f"expected a 16-bit single-channel depth image, found mode {img.mode!r}",
                    file=rel,
                )
            depth = np.asarray(img, dtype=np.float64)
    except RecordingError:
        raise
    except Exception as exc:  # Pillow raises many kinds for corrupt files
        raise RecordingError(f"cannot read the PNG image: {_one_line(exc)}", file=rel) from None
    if depth.shape != (height, width):
        raise RecordingError(f"expected a single channel, found shape {depth.shape}", file=rel)
    if depth.max(initial=0) > 65535 or depth.min(initial=0) < 0:
        raise RecordingError("depth values outside 0..65535", file=rel)
    flat = np.flatnonzero(depth.ravel() > 0)
    if flat.size == 0:
        raise RecordingError("depth image has no valid pixel (all zero)", file=rel)
    v, u = np.divmod(flat, width)
    z = depth.ravel()[flat] * scale
    pts_C = np.stack([(u - cx) * z / fx, (v - cy) * z / fy, z], axis=1)
    pts_W = apply_transform(T_W_C, pts_C)
    return pts_W, T_W_C, (height, width), flat


def _check_ply_header(path: pathlib.Path, rel: str) -> dict[str, int]:
    """Refuse PLY files whose header claims more data than the file can hold.

    Returns
    -------
    dict
        The element counts the header declares (``{"vertex": n, "face": m, ...}``).
    """
    with open(path, "rb") as f:
        head = f.read(4096)
    if not head.startswith(b"ply"):
        raise RecordingError("not a PLY file (no 'ply' magic)", file=rel)
    end = head.find(b"end_header")
    if end < 0:
        raise RecordingError("PLY header has no end_header within 4 KiB", file=rel)
    size = path.stat().st_size
    counts: dict[str, int] = {}
    for line in head[:end].split(b"\n"):
        parts = line.split()
        if len(parts) == 3 and parts[0] == b"element":
            try:
                count = int(parts[2])
            except ValueError:
                raise RecordingError(f"PLY element count {parts[2]!r} is not an integer",
                                     file=rel) from None  # fmt: skip
            if count < 0 or count > MAX_PLY_VERTICES or count > size:
                raise RecordingError(
                    f"PLY header claims {count} {parts[1].decode(errors='replace')} elements,"
                    f" which a {size}-byte file cannot hold",
                    file=rel,
                )
            counts[parts[1].decode(errors="replace")] = count
    return counts


def _read_points_ply(path: pathlib.Path, rel: str) -> np.ndarray:
    import trimesh

    counts = _check_ply_header(path, rel)
    try:
        cloud = trimesh.load(path, file_type="ply", process=False)
    except Exception as exc:
        raise RecordingError(f"cannot read the PLY point cloud: {_one_line(exc)}",
                             file=rel) from None  # fmt: skip
    pts = np.asarray(getattr(cloud, "vertices", np.zeros((0, 3))), dtype=float)
    if pts.ndim != 2 or pts.shape[0] == 0:
        raise RecordingError("PLY point cloud has no vertices", file=rel)
    if pts.shape[0] != counts.get("vertex", pts.shape[0]):
        raise RecordingError(
            f"PLY header declares {counts['vertex']} vertices, the file holds {pts.shape[0]}"
            " (truncated?)",
            file=rel,
        )
    if not np.isfinite(pts).all():
        raise RecordingError("PLY point cloud has non-finite coordinates", file=rel)
    return pts


def read_mesh(path: str | pathlib.Path, rel: str | None = None, units: float = 1.0):
    """Read an object mesh (PLY, STL or OBJ) strictly: the one mesh loader of grasptrace.

    Parameters
    ----------
    path : path-like
    rel : str, optional
        How errors name the file (default: the path).
    units : float
        Metres per unit of the file's coordinates.

    Returns
    -------
    trimesh.Trimesh
        In metres, processed (merged vertices), with faces and a surface area.

    Raises
    ------
    RecordingError
        Naming the file: an unknown suffix, an empty, truncated or oversized file, no faces,
        non-finite or out-of-range indices, zero area, or a size no hand-held object has.
    """
    import trimesh

    path = pathlib.Path(path)
    rel = str(path) if rel is None else rel

    suffix = path.suffix.lower()
    if suffix not in _MESH_SUFFIXES:
        raise RecordingError(f"mesh must be .ply, .stl or .obj, found {suffix!r}", file=rel)
    if path.stat().st_size > MAX_MESH_BYTES:
        raise RecordingError(f"mesh file is larger than {MAX_MESH_BYTES} bytes", file=rel)
    if path.stat().st_size == 0:
        raise RecordingError("mesh file is empty", file=rel)
    counts = _check_ply_header(path, rel) if suffix == ".ply" else {}
    try:
        raw = trimesh.load(path, force="mesh", process=False)
        faces = np.asarray(getattr(raw, "faces", np.zeros((0, 3))))
        vertices = np.asarray(getattr(raw, "vertices", np.zeros((0, 3))), dtype=float)
    except Exception as exc:
        raise RecordingError(f"cannot read the mesh: {_one_line(exc)}", file=rel) from None
    if faces.ndim != 2 or len(faces) == 0:
        raise RecordingError("mesh has no faces", file=rel)
    if "vertex" in counts and counts["vertex"] != len(vertices):
        raise RecordingError(
            f"PLY header declares {counts['vertex']} vertices, the file holds {len(vertices)}"
            " (truncated?)",
            file=rel,
        )
    if not np.isfinite(vertices).all():
        raise RecordingError("mesh has non-finite vertex coordinates", file=rel)
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise RecordingError(
            f"mesh faces refer to vertex {int(faces.max())}, but there are {len(vertices)}",
            file=rel,
        )
    try:
        mesh = trimesh.Trimesh(vertices * units, faces, process=True)
    except Exception as exc:
        raise RecordingError(f"cannot build the mesh: {_one_line(exc)}", file=rel) from None
    if len(mesh.faces) == 0 or float(mesh.area) <= 1e-10:
        raise RecordingError("mesh is degenerate (zero surface area)", file=rel)
    diag = float(np.linalg.norm(mesh.extents))
    if not MIN_OBJECT_SIZE_M <= diag <= MAX_OBJECT_SIZE_M:
        raise RecordingError(
            f"mesh is {diag:.4g} m across (bounding-box diagonal), expected a hand-held object"
            f" of {MIN_OBJECT_SIZE_M:g} to {MAX_OBJECT_SIZE_M:g} m: wrong units?",
            file=rel,
        )
    return mesh


def _one_line(exc: BaseException) -> str:
    """An exception's message on one line, at most 200 characters."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= 200 else text[:197] + "..."


def _read_track(path: pathlib.Path, rel: str):
    cols = ("t", "x", "y", "z", "qw", "qx", "qy", "qz")
    table = read_numeric_csv(path, cols, label=rel)
    ok = np.all(np.isfinite(table), axis=1)
    table = table[ok]
    if table.shape[0] == 0:
        raise RecordingError("pose track has no complete row", file=rel)
    q = table[:, 4:8]
    norm = np.linalg.norm(q, axis=1)
    if ((norm < 0.5) | (norm > 1.5)).any():
        r = int(np.argmax((norm < 0.5) | (norm > 1.5)))
        raise RecordingError(f"quaternion norm {norm[r]:.4g} is far from 1", file=rel, row=r + 2)
    R = Rotation.from_quat(q[:, [1, 2, 3, 0]] / norm[:, None]).as_matrix()
    return table[:, 0], make_transform(R, table[:, 1:4])


# --------------------------------------------------------------------------- the bundle


def _refuse_constant(name: str):
    raise ValueError(f"{name} is not a JSON number (strict JSON)")


def _table_array(meta: dict, name: str, m: _Meta):
    """Yield (key, table) for each entry of an array of tables ``[[name]]``, checked."""
    entries = meta[name]
    if not isinstance(entries, list):
        raise m.err(name, f"expected an array of tables [[{name}]]")
    for i, spec in enumerate(entries):
        key = f"{name}[{i}]"
        if not isinstance(spec, dict):
            raise m.err(key, "expected a table")
        yield key, spec


def load_recording(
    path: pathlib.Path | str,
    *,
    rate_hz: float | None = None,
    gap_threshold_s: float = GAP_THRESHOLD_S,
    load_range: bool = True,
) -> Recording:
    """Read a recording bundle.

    Parameters
    ----------
    path : path-like
        The bundle folder (holding ``recording.toml``).
    rate_hz : float, optional
        Rate of the uniform timeline; default the rate of the slowest hand stream.
    gap_threshold_s : float
        A stretch of a hand stream with no sample for longer than this is a gap: reported,
        and its frames are marked invalid, never bridged.
    load_range : bool
        Read range images (set False when only the hand streams are needed).

    Returns
    -------
    Recording

    Raises
    ------
    RecordingError
        For any malformed, missing or inconsistent file or key.
    """
    root = pathlib.Path(path)
    meta = read_metadata(root)
    m = _Meta("recording.toml")
    fmt = m.get(meta, "format", "", (str,))
    if fmt != FORMAT:
        raise m.err("format", f"expected {FORMAT!r}, found {fmt!r}")
    side = m.choice(meta, "hand", "", ("right", "left"))
    description = m.get(meta, "description", "", (str,), required=False, default="")
    subject = m.get(meta, "subject", "", (dict,), required=False, default={})
    hl = m.number(subject, "hand_length", "subject.", required=False,
                  default=HAND_LENGTH_DEFAULT, positive=True)  # fmt: skip
    hb = m.number(subject, "hand_breadth", "subject.", required=False,
                  default=HAND_BREADTH_DEFAULT, positive=True)  # fmt: skip
    for key, value in (("hand_length", hl), ("hand_breadth", hb)):
        problem = hand_size_problem(key, value)
        if problem:
            raise m.err(f"subject.{key}", problem)
    model = HandModel(side, hl, hb)
    warnings: list[str] = []

    has_glove, has_tracker, has_kp = ("glove" in meta), ("tracker" in meta), ("keypoints" in meta)
    if has_glove != has_tracker:
        missing = "tracker" if has_glove else "glove"
        raise m.err(missing, "a glove needs a tracker (and a tracker a glove): table missing")
    if not (has_glove or has_kp):
        raise m.err("glove", "no hand source: expected [glove] + [tracker], or [keypoints]")

    raw: dict[str, tuple] = {}
    streams: list[StreamInfo] = []
    if has_glove:
        g_rel, g_t, g_val, sensors = _read_glove(root, meta, m)
        g_ok = np.all(np.isfinite(g_val), axis=1)
        tr_rel, tr_t, tr_pos, tr_q, tr_ok, T_W_S, T_R_H = _read_tracker(root, meta, m)
        raw["glove"] = (g_t[g_ok], g_val[g_ok])
        raw["tracker"] = (tr_t[tr_ok], tr_pos[tr_ok], tr_q[tr_ok])
        for name, rel, t_all, ok in (("glove", g_rel, g_t, g_ok), ("tracker", tr_rel, tr_t, tr_ok)):
            if ok.sum() < 2:
                raise RecordingError(
                    f"{name} stream has {int(ok.sum())} complete rows; at least 2 are needed",
                    file=rel,
                )
            streams.append(
                StreamInfo(
                    name,
                    rel,
                    int(t_all.size),
                    float(t_all[ok][0]),
                    float(t_all[ok][-1]),
                    _median_rate(t_all[ok]),
                    int((~ok).sum()),
                )  # fmt: skip
            )
    if has_kp:
        k_rel, k_t, k_val = _read_keypoints(root, meta, m)
        any_kp = np.any(np.isfinite(k_val[:, :, 0]), axis=1)
        if any_kp.sum() < 2:
            raise RecordingError("keypoint stream has fewer than 2 rows with any keypoint",
                                 file=k_rel)  # fmt: skip
        raw["keypoints"] = (k_t, k_val)
        streams.append(
            StreamInfo(
                "keypoints",
                k_rel,
                int(k_t.size),
                float(k_t[any_kp][0]),
                float(k_t[any_kp][-1]),
                _median_rate(k_t[any_kp]),
                int((~np.all(np.isfinite(k_val[:, :, 0]), axis=1)).sum()),
            )  # fmt: skip
        )

    for s in streams:
        if s.rate_hz > MAX_RATE_HZ:
            raise RecordingError(
                f"median sample rate {s.rate_hz:.4g} Hz is beyond {MAX_RATE_HZ:g} Hz: are the"
                " time stamps in seconds?",
                file=s.file,
                key="t",
            )
        if s.rate_hz < MIN_RATE_HZ:
            warnings.append(
                f"{s.file}: median sample rate {s.rate_hz:.3g} Hz is below {MIN_RATE_HZ:g} Hz;"
                " are the time stamps in seconds?"
            )
    spans = ", ".join(f"{s.file} {s.start:.3f}–{s.end:.3f} s" for s in streams)
    start = max(s.start for s in streams)
    end = min(s.end for s in streams)
    if end <= start:
        raise RecordingError(
            f"the hand streams do not overlap in time: {spans}", file=streams[0].file
        )
    slowest = min(s.rate_hz for s in streams)
    if rate_hz is None:
        rate_hz = slowest
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise RecordingError(f"cannot form a timeline at rate {rate_hz!r} Hz", file=streams[0].file)
    n = int(math.floor((end - start) * rate_hz + 1e-9)) + 1
    if n < 2:
        raise RecordingError(
            f"the hand streams overlap for {end - start:.3g} s only, too short for a timeline:"
            f" {spans}",
            file=streams[0].file,
        )
    if n > 50_000_000:
        raise RecordingError(f"timeline of {n} frames is too long", file=streams[0].file)
    t = start + np.arange(n) / rate_hz

    frame_valid = np.ones(n, dtype=bool)
    gaps: list[Gap] = []
    glove_rad = T_W_Rs = T_W_Hs = keypoints_W = None
    if has_glove:
        gt, gv = raw["glove"]
        glove_rad = _interp_columns(t, gt, gv)
        gmask = _gap_mask(t, gt, gap_threshold_s)
        glove_rad[gmask] = np.nan
        gaps += _gaps("glove", gt, gap_threshold_s)
        tt, tp, tq = raw["tracker"]
        pos = _interp_columns(t, tt, tp)
        rots = Slerp(tt, Rotation.from_quat(tq))(np.clip(t, tt[0], tt[-1]))
        T_S_Rs = make_transform(rots.as_matrix(), pos)
        T_W_Rs = T_W_S @ T_S_Rs
        T_W_Hs = T_W_Rs @ T_R_H
        tmask = _gap_mask(t, tt, gap_threshold_s)
        gaps += _gaps("tracker", tt, gap_threshold_s)
        frame_valid &= ~gmask & ~tmask
        T_W_Rs[tmask] = np.eye(4)
        T_W_Hs[tmask] = np.eye(4)
    if has_kp:
        kt, kv = raw["keypoints"]
        keypoints_W = np.full((n, 21, 3), np.nan)
        kmask_all = np.zeros(n, dtype=bool)
        for k in range(21):  # per keypoint: each has its own missing samples
            ok = np.isfinite(kv[:, k, 0])
            if ok.sum() < 2:
                continue
            tk = kt[ok]
            vals = _interp_columns(t, tk, kv[ok, k])
            inside = (t >= tk[0]) & (t <= tk[-1]) & ~_gap_mask(t, tk, gap_threshold_s)
            keypoints_W[inside, k] = vals[inside]
            kmask_all |= _gap_mask(t, tk, gap_threshold_s)
            for gap in _gaps(f"keypoints:{KEYPOINT_NAMES[k]}", tk, gap_threshold_s):
                gaps.append(gap)
        missing_kp = [KEYPOINT_NAMES[k] for k in range(21) if np.isnan(keypoints_W[:, k, 0]).all()]
        if missing_kp:
            warnings.append(
                f"{k_rel}: keypoints never present: {', '.join(missing_kp)} (marked missing)"
            )
        if not has_glove:
            wrist_gap = np.isnan(keypoints_W[:, 0, 0])
            frame_valid &= ~wrist_gap
    for gap in gaps:
        warnings.append(
            f"gap of {gap.duration:.2f} s in {gap.stream} from {gap.start:.3f} s to"
            f" {gap.end:.3f} s: not bridged, its frames are marked invalid"
        )

    range_images, objects = _read_scene(root, meta, m, warnings, load_range=load_range)

    truth = None
    truth_path = root / "truth.json"
    if truth_path.is_file():
        try:
            truth = json.loads(truth_path.read_text(), parse_constant=_refuse_constant)
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            warnings.append(f"truth.json could not be read and is ignored: {_one_line(exc)}")

    return Recording(
        path=root,
        meta=meta,
        model=model,
        description=description,
        t=t,
        rate_hz=float(rate_hz),
        glove_rad=glove_rad,
        T_W_Rs=T_W_Rs,
        T_W_Hs=T_W_Hs,
        keypoints_W=keypoints_W,
        frame_valid=frame_valid,
        streams=tuple(streams),
        gaps=tuple(gaps),
        range_images=tuple(range_images),
        objects=tuple(objects),
        truth=truth,
        warnings=tuple(warnings),
    )


def _read_scene(root: pathlib.Path, meta: dict, m: _Meta, warnings: list[str], *,
                load_range: bool) -> tuple[list[RangeImage], list[ObjectInfo]]:  # fmt: skip
    """The range images (read when ``load_range``) and object models a bundle lists."""
    range_images: list[RangeImage] = []
    if "range" in meta:
        roles_seen = set()
        for key, spec in _table_array(meta, "range", m):
            role = m.choice(spec, "role", key + ".", ("before", "after"))
            if role in roles_seen:
                raise m.err(key + ".role", f"a second range image with role {role!r}")
            roles_seen.add(role)
            kind = m.choice(spec, "kind", key + ".", ("depth-png", "points-ply"))
            rpath, rrel = _bundle_file(root, m.get(spec, "file", key + ".", (str,)), m,
                                       key + ".file")  # fmt: skip
            if not load_range:
                continue
            if kind == "depth-png":
                pts, T_W_C, shape, pix = _read_depth_png(rpath, rrel, spec, m, key)
                if pix.size < SPARSE_DEPTH_FRACTION * shape[0] * shape[1]:
                    warnings.append(
                        f"{rrel}: only {pix.size} of {shape[0] * shape[1]} pixels have a depth"
                        " reading"
                    )
                range_images.append(
                    RangeImage(role, rrel, kind, pts, T_W_C[:3, 3].copy(), T_W_C, shape, pix)
                )
            else:
                pts = _read_points_ply(rpath, rrel)
                cam = None
                if "T_world_camera" in spec:
                    T_W_C = m.transform(spec, "T_world_camera", key + ".")
                    cam = T_W_C[:3, 3].copy()
                else:
                    T_W_C = None
                range_images.append(RangeImage(role, rrel, kind, pts, cam, T_W_C))

    objects: list[ObjectInfo] = []
    if "objects" in meta:
        names = set()
        for key, spec in _table_array(meta, "objects", m):
            name = m.get(spec, "name", key + ".", (str,))
            if not name or name in names:
                raise m.err(key + ".name", f"object names must be unique and non-empty: {name!r}")
            names.add(name)
            units = m.choice(spec, "units", key + ".", RECORDING_LENGTH_UNITS, required=False,
                             default="m")  # fmt: skip
            opath, orel = _bundle_file(root, m.get(spec, "file", key + ".", (str,)), m,
                                       key + ".file")  # fmt: skip
            mesh = read_mesh(opath, orel, LENGTH_UNITS[units])
            if not mesh.is_watertight:
                warnings.append(f"{orel}: mesh is not watertight; normals may be unreliable")
            track_t = track_T = None
            if "track" in spec:
                tpath, trel = _bundle_file(root, m.get(spec, "track", key + ".", (str,)), m,
                                           key + ".track")  # fmt: skip
                track_t, track_T = _read_track(tpath, trel)
            objects.append(ObjectInfo(name, orel, mesh, track_t, track_T))

    return range_images, objects


@dataclass(frozen=True)
class RecordingScene:
    """A recording's range images and object models, read without its hand streams.

    Attributes
    ----------
    path : pathlib.Path
    range_images : tuple of RangeImage
    objects : tuple of ObjectInfo
    warnings : tuple of str
    """

    path: pathlib.Path
    range_images: tuple[RangeImage, ...]
    objects: tuple[ObjectInfo, ...]
    warnings: tuple[str, ...]

    def range_image(self, role: str) -> RangeImage | None:
        """The range image of a role ("before" or "after"), or None."""
        return next((r for r in self.range_images if r.role == role), None)


def load_scene(path: pathlib.Path | str) -> RecordingScene:
    """Read only the range images and object models of a recording bundle.

    For readers that need the scene but not the hand (the report of an analysed folder): the
    hand streams, often most of a long recording's bytes, are not parsed.

    Raises
    ------
    RecordingError
        For a malformed recording.toml or a malformed, missing range image or mesh.
    """
    root = pathlib.Path(path)
    meta = read_metadata(root)
    m = _Meta("recording.toml")
    fmt = m.get(meta, "format", "", (str,))
    if fmt != FORMAT:
        raise m.err("format", f"expected {FORMAT!r}, found {fmt!r}")
    warnings: list[str] = []
    range_images, objects = _read_scene(root, meta, m, warnings, load_range=True)
    return RecordingScene(root, tuple(range_images), tuple(objects), tuple(warnings))
