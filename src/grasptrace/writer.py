"""Writer of recording bundles (recording.md, spec v1).

One generic writer used by the simulator and by importers of foreign formats: the caller hands
over the streams as frozen dataclasses in file units, and :func:`write_recording` lays out the
folder (``recording.toml``, CSV time series, 16-bit depth PNGs, PLY point clouds and meshes,
``truth.json``) atomically.

Number format: every float in a CSV or in ``recording.toml`` is written with Python's ``repr``,
the shortest decimal string that reads back to the identical float64. Sensor data would fit in
``'%.9g'`` (float32 precision, far finer than any glove or tracker), but exact round trips let a
reader and the simulator's ground truth agree bit for bit, and for noisy data the two formats
are about the same length anyway.
"""

from __future__ import annotations

import io
import json
import math
import os
import re
import shutil
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np
import trimesh
from PIL import Image

from grasptrace.errors import GrasptraceError, OutputError
from grasptrace.hand import GLOVE18_COLUMNS, GLOVE22_COLUMNS, KEYPOINT_NAMES
from grasptrace.transforms import check_transform, pos_quat_wxyz_from_transform
from grasptrace.units import RECORDING_LENGTH_UNITS

__all__ = [
    "FORMAT",
    "GloveStream",
    "TrackerStream",
    "KeypointStream",
    "DepthImage",
    "PointCloudImage",
    "ObjectModel",
    "write_recording",
    "toml_dumps",
    "encode_depth_png",
]

FORMAT = "grasptrace-recording/1"
LENGTH_UNITS = RECORDING_LENGTH_UNITS
GLOVE_UNITS = ("deg", "rad", "raw")
ORIENTATIONS = ("azimuth-elevation-roll", "quaternion-wxyz")
RANGE_ROLES = ("before", "after")
INTRINSIC_KEYS = ("fx", "fy", "cx", "cy", "width", "height")
TRACKER_COLUMNS = {
    "azimuth-elevation-roll": ("t", "x", "y", "z", "azimuth", "elevation", "roll"),
    "quaternion-wxyz": ("t", "x", "y", "z", "qw", "qx", "qy", "qz"),
}
TRACK_COLUMNS = ("t", "x", "y", "z", "qw", "qx", "qy", "qz")
# Rotation parts of 4x4 transforms must be orthonormal to this tolerance.
RIGID_TOLERANCE = 1e-6
_SAFE_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")


# --------------------------------------------------------------------------------------------
# validation helpers


def _fail(what: str, expected: str, found: Any) -> OutputError:
    return OutputError(f"cannot write {what}: expected {expected}, found {found}")


def _array(value: Any, what: str, *, ndim: int | None = None) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise _fail(what, "a numeric array", type(value).__name__) from exc
    if ndim is not None and arr.ndim != ndim:
        raise _fail(what, f"a {ndim}-d array", f"shape {arr.shape}")
    arr.setflags(write=False)
    return arr


def _times(t: Any, what: str) -> np.ndarray:
    t = _array(t, what, ndim=1)
    if t.size == 0:
        raise _fail(what, "at least one sample", "none")
    if not np.all(np.isfinite(t)):
        raise _fail(what, "finite times", f"{int(np.sum(~np.isfinite(t)))} non-finite values")
    if t.size > 1 and not np.all(np.diff(t) > 0):
        k = int(np.argmax(np.diff(t) <= 0))
        raise _fail(what, "strictly increasing times", f"t[{k}]={t[k]!r}, t[{k + 1}]={t[k + 1]!r}")
    return t


def _no_inf(arr: np.ndarray, what: str) -> None:
    # NaN is a missing value (an empty CSV field); infinities have no meaning in a recording.
    if np.any(np.isinf(arr)):
        raise _fail(what, "finite values or NaN for missing", "infinite values")


def _rigid(value: Any, what: str, *, batch: bool) -> np.ndarray:
    """Rigid transform(s) checked by the one check (transforms.check_transform), read-only."""
    try:
        T = check_transform(_array(value, what), name=what, batch=batch, atol=RIGID_TOLERANCE)
    except GrasptraceError as exc:
        raise OutputError(f"cannot write {exc}") from None
    T.setflags(write=False)
    return T


def _transform(value: Any, what: str) -> np.ndarray:
    return _rigid(value, what, batch=False)


def _transforms(value: Any, what: str) -> np.ndarray:
    return _rigid(_array(value, what, ndim=3), what, batch=True)


def _choice(value: Any, options: Sequence[str], what: str) -> str:
    if value not in options:
        raise _fail(what, " or ".join(repr(o) for o in options), repr(value))
    return value


def _check_rows(t: np.ndarray, data: np.ndarray, what: str) -> None:
    if data.shape[0] != t.shape[0]:
        raise _fail(what, f"{t.shape[0]} rows (one per time)", f"{data.shape[0]}")


# --------------------------------------------------------------------------------------------
# stream dataclasses


@dataclass(frozen=True, eq=False)
class GloveStream:
    """Data-glove samples in file units.

    Parameters
    ----------
    t : (n,) float
        Sample times, s, strictly increasing.
    values : (n, 18) or (n, 22) float
        Sensor readings in ``units``, columns in the order of ``GLOVE18_COLUMNS`` /
        ``GLOVE22_COLUMNS``; NaN for a missing reading.
    sensors : int
        18 or 22; must equal ``values.shape[1]``.
    units : str
        ``"deg"``, ``"rad"`` or ``"raw"``.
    gain, offset : (sensors,) float, optional
        Required for ``units="raw"`` (``angle_deg = gain * (raw - offset)``), absent otherwise.
    """

    t: np.ndarray
    values: np.ndarray
    sensors: int
    units: str = "deg"
    gain: np.ndarray | None = None
    offset: np.ndarray | None = None

    def __post_init__(self) -> None:
        t = _times(self.t, "glove t")
        values = _array(self.values, "glove values", ndim=2)
        _check_rows(t, values, "glove values")
        if self.sensors not in (18, 22) or values.shape[1] != self.sensors:
            raise _fail(
                "glove values",
                "sensors = 18 or 22 equal to the number of columns",
                f"sensors={self.sensors!r}, {values.shape[1]} columns",
            )
        _no_inf(values, "glove values")
        _choice(self.units, GLOVE_UNITS, "glove units")
        calib = {}
        for name in ("gain", "offset"):
            v = getattr(self, name)
            if self.units == "raw":
                if v is None:
                    raise _fail(f"glove {name}", "an array for units = 'raw'", "None")
                v = _array(v, f"glove {name}", ndim=1)
                if v.shape != (self.sensors,) or not np.all(np.isfinite(v)):
                    raise _fail(f"glove {name}", f"{self.sensors} finite values", f"{v.shape}")
            elif v is not None:
                raise _fail(f"glove {name}", "None unless units = 'raw'", f"units={self.units!r}")
            calib[name] = v
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "values", values)
        object.__setattr__(self, "gain", calib["gain"])
        object.__setattr__(self, "offset", calib["offset"])

    @property
    def columns(self) -> tuple[str, ...]:
        """The sensor column names (without ``t``)."""
        return GLOVE18_COLUMNS if self.sensors == 18 else GLOVE22_COLUMNS


@dataclass(frozen=True, eq=False)
class TrackerStream:
    """6-DOF tracker samples: the sensor pose in the source frame, ``T_source_sensor``.

    Parameters
    ----------
    t : (n,) float
        Sample times, s, strictly increasing.
    position : (n, 3) float
        Sensor position in the source frame, in ``position_units``; NaN rows are missing.
    orientation_values : (n, 3) or (n, 4) float
        Azimuth, elevation, roll in degrees (intrinsic Z-Y'-X'') for
        ``orientation="azimuth-elevation-roll"``, or unit quaternions w, x, y, z for
        ``"quaternion-wxyz"``.
    position_units : str
        ``"m"``, ``"cm"``, ``"mm"`` or ``"in"``.
    orientation : str
        ``"azimuth-elevation-roll"`` or ``"quaternion-wxyz"``.
    T_world_source, T_sensor_hand : (4, 4) float
        Calibration transforms, metres (identity by default).

    Notes
    -----
    The brief names the orientation array ``orientation`` and the convention string too; a
    dataclass cannot hold both under one name, so the array is ``orientation_values`` and
    ``orientation`` is the convention, as in ``recording.toml``.
    """

    t: np.ndarray
    position: np.ndarray
    orientation_values: np.ndarray
    position_units: str = "cm"
    orientation: str = "azimuth-elevation-roll"
    T_world_source: np.ndarray = field(default_factory=lambda: np.eye(4))
    T_sensor_hand: np.ndarray = field(default_factory=lambda: np.eye(4))

    def __post_init__(self) -> None:
        t = _times(self.t, "tracker t")
        position = _array(self.position, "tracker position", ndim=2)
        _check_rows(t, position, "tracker position")
        if position.shape[1] != 3:
            raise _fail("tracker position", "(n, 3)", f"shape {position.shape}")
        _choice(self.position_units, LENGTH_UNITS, "tracker position_units")
        _choice(self.orientation, ORIENTATIONS, "tracker orientation")
        ori = _array(self.orientation_values, "tracker orientation_values", ndim=2)
        _check_rows(t, ori, "tracker orientation_values")
        width = 3 if self.orientation == "azimuth-elevation-roll" else 4
        if ori.shape[1] != width:
            raise _fail(
                "tracker orientation_values",
                f"(n, {width}) for orientation = {self.orientation!r}",
                f"shape {ori.shape}",
            )
        _no_inf(position, "tracker position")
        _no_inf(ori, "tracker orientation_values")
        if width == 4:
            norm = np.linalg.norm(ori, axis=1)
            ok = np.isnan(norm) | (np.abs(norm - 1.0) < 1e-6)
            if not np.all(ok):
                k = int(np.argmin(ok))
                raise _fail("tracker quaternions", "unit norm", f"norm {norm[k]!r} in row {k}")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "position", position)
        object.__setattr__(self, "orientation_values", ori)
        object.__setattr__(
            self, "T_world_source", _transform(self.T_world_source, "tracker T_world_source")
        )
        object.__setattr__(
            self, "T_sensor_hand", _transform(self.T_sensor_hand, "tracker T_sensor_hand")
        )


@dataclass(frozen=True, eq=False)
class KeypointStream:
    """21 hand keypoints in the world frame.

    Parameters
    ----------
    t : (n,) float
        Sample times, s, strictly increasing.
    keypoints : (n, 21, 3) float
        In ``units``, MediaPipe order (``KEYPOINT_NAMES``); NaN where missing.
    units : str
        ``"m"``, ``"cm"``, ``"mm"`` or ``"in"``.
    frame : str
        ``"world"`` (recording.md v1) or ``"wrist"``: keypoints in a wrist-local frame with the
        global motion removed (grasptrace's documented addition, written as
        ``[keypoints] frame``).
    """

    t: np.ndarray
    keypoints: np.ndarray
    units: str = "m"
    frame: str = "world"

    def __post_init__(self) -> None:
        t = _times(self.t, "keypoints t")
        kp = _array(self.keypoints, "keypoints", ndim=3)
        _check_rows(t, kp, "keypoints")
        if kp.shape[1:] != (len(KEYPOINT_NAMES), 3):
            raise _fail("keypoints", f"(n, {len(KEYPOINT_NAMES)}, 3)", f"shape {kp.shape}")
        _no_inf(kp, "keypoints")
        _choice(self.units, LENGTH_UNITS, "keypoints units")
        _choice(self.frame, ("world", "wrist"), "keypoints frame")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "keypoints", kp)


@dataclass(frozen=True, eq=False)
class DepthImage:
    """A 16-bit depth range image (``kind = "depth-png"``).

    Parameters
    ----------
    role : str
        ``"before"`` or ``"after"``.
    depth : (height, width) uint16
        Depth units; 0 = no reading.
    depth_scale : float
        Metres per depth unit.
    intrinsics : dict
        ``fx, fy, cx, cy`` (pixels, float) and ``width, height`` (int).
    T_world_camera : (4, 4) float
        Camera pose in the world, metres (+z optical axis, +x right, +y down).
    file : str, optional
        Path inside the bundle; default ``range/<role>.png``.
    """

    role: str
    depth: np.ndarray
    depth_scale: float
    intrinsics: Mapping[str, float]
    T_world_camera: np.ndarray
    file: str | None = None

    def __post_init__(self) -> None:
        _choice(self.role, RANGE_ROLES, "range role")
        depth = np.asarray(self.depth)
        if depth.dtype != np.uint16 or depth.ndim != 2:
            raise _fail(
                f"range image {self.role!r}", "a 2-d uint16 array", f"{depth.dtype} {depth.shape}"
            )
        missing = [k for k in INTRINSIC_KEYS if k not in self.intrinsics]
        if missing:
            raise _fail(
                f"range image {self.role!r} intrinsics",
                f"keys {INTRINSIC_KEYS}",
                f"missing {missing}",
            )
        intr = {k: float(self.intrinsics[k]) for k in ("fx", "fy", "cx", "cy")}
        if not all(math.isfinite(v) for v in intr.values()) or intr["fx"] <= 0 or intr["fy"] <= 0:
            raise _fail(f"range image {self.role!r} intrinsics", "finite fx, fy > 0", intr)
        for k in ("width", "height"):
            v = self.intrinsics[k]
            if int(v) != v or int(v) <= 0:
                raise _fail(f"range image {self.role!r} intrinsics {k}", "a positive integer", v)
            intr[k] = int(v)
        if depth.shape != (intr["height"], intr["width"]):
            raise _fail(
                f"range image {self.role!r} depth",
                f"shape (height, width) = ({intr['height']}, {intr['width']})",
                f"{depth.shape}",
            )
        scale = float(self.depth_scale)
        if not (math.isfinite(scale) and scale > 0):
            raise _fail(f"range image {self.role!r} depth_scale", "a finite value > 0", scale)
        depth = depth.copy()
        depth.setflags(write=False)
        object.__setattr__(self, "depth", depth)
        object.__setattr__(self, "depth_scale", scale)
        object.__setattr__(self, "intrinsics", intr)
        object.__setattr__(
            self,
            "T_world_camera",
            _transform(self.T_world_camera, f"range {self.role!r} T_world_camera"),
        )


@dataclass(frozen=True, eq=False)
class PointCloudImage:
    """A range image given as a point cloud in the world frame (``kind = "points-ply"``).

    Parameters
    ----------
    role : str
        ``"before"`` or ``"after"``.
    points : (m, 3) float
        World points, metres, finite.
    file : str, optional
        Path inside the bundle; default ``range/<role>.ply``.
    """

    role: str
    points: np.ndarray
    file: str | None = None

    def __post_init__(self) -> None:
        _choice(self.role, RANGE_ROLES, "range role")
        pts = _array(self.points, f"range {self.role!r} points", ndim=2)
        if pts.shape[1] != 3 or pts.shape[0] == 0 or not np.all(np.isfinite(pts)):
            raise _fail(
                f"range {self.role!r} points", "(m, 3) finite points, m >= 1", f"shape {pts.shape}"
            )
        object.__setattr__(self, "points", pts)


@dataclass(frozen=True, eq=False)
class ObjectModel:
    """An object mesh in its own frame, with an optional measured pose track.

    Parameters
    ----------
    name : str
        Object name (letters, digits, ``_ . -``); also its file name ``objects/<name>.ply``.
    mesh : trimesh.Trimesh
        Vertices in ``units``.
    units : str
        ``"m"``, ``"cm"``, ``"mm"`` or ``"in"``.
    track : tuple of (k,) float and (k, 4, 4) float, optional
        Times (s) and ``T_world_object`` poses (metres); written to
        ``objects/<name>_track.csv``.
    """

    name: str
    mesh: trimesh.Trimesh
    units: str = "m"
    track: tuple[np.ndarray, np.ndarray] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not _SAFE_NAME.match(self.name):
            raise _fail(
                "object name",
                "letters, digits, '_', '.', '-' (not starting with '.')",
                repr(self.name),
            )
        if not isinstance(self.mesh, trimesh.Trimesh) or len(self.mesh.faces) == 0:
            raise _fail(
                f"object {self.name!r} mesh",
                "a trimesh.Trimesh with faces",
                type(self.mesh).__name__,
            )
        if not np.all(np.isfinite(self.mesh.vertices)):
            raise _fail(f"object {self.name!r} mesh", "finite vertices", "non-finite vertices")
        _choice(self.units, LENGTH_UNITS, f"object {self.name!r} units")
        if self.track is not None:
            t, T = self.track
            t = _times(t, f"object {self.name!r} track t")
            T = _transforms(T, f"object {self.name!r} track poses")
            _check_rows(t, T, f"object {self.name!r} track poses")
            object.__setattr__(self, "track", (t, T))


# --------------------------------------------------------------------------------------------
# encoders


def _plain(value: Any) -> Any:
    """Numpy scalars and arrays to Python scalars and lists."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")
_TOML_ESCAPES = {
    '"': '\\"',
    "\\": "\\\\",
    "\b": "\\b",
    "\t": "\\t",
    "\n": "\\n",
    "\f": "\\f",
    "\r": "\\r",
}


def _toml_string(s: str) -> str:
    out = []
    for ch in s:
        if ch in _TOML_ESCAPES:
            out.append(_TOML_ESCAPES[ch])
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _toml_key(key: str) -> str:
    return key if _BARE_KEY.match(key) else _toml_string(key)


def _toml_value(value: Any, where: str) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise _fail(f"recording.toml {where}", "a finite number", repr(value))
        return repr(value)  # shortest round-trip form; always has '.', 'e' (valid TOML floats)
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v, where) for v in value) + "]"
    if isinstance(value, dict):
        items = ", ".join(
            f"{_toml_key(k)} = {_toml_value(v, f'{where}.{k}')}" for k, v in value.items()
        )
        return "{ " + items + " }" if items else "{}"
    if value is None:
        raise _fail(f"recording.toml {where}", "a value (TOML has no null)", "None")
    raise _fail(
        f"recording.toml {where}", "str, int, float, bool, list or dict", type(value).__name__
    )


def _is_table_array(value: Any) -> bool:
    return isinstance(value, list) and len(value) > 0 and all(isinstance(v, dict) for v in value)


def _toml_body(table: dict, where: str) -> list[str]:
    lines = []
    for k, v in table.items():
        path = f"{where}.{k}" if where else k
        if isinstance(v, list) and v and all(isinstance(row, list) for row in v):
            # matrices one row per line, for people reading the file
            rows = [f"  {_toml_value(row, path)}," for row in v]
            lines += [f"{_toml_key(k)} = ["] + rows + ["]"]
        else:
            lines.append(f"{_toml_key(k)} = {_toml_value(v, path)}")
    return lines


def toml_dumps(doc: Mapping[str, Any]) -> str:
    """Serialize a document to TOML (the subset recording.toml needs).

    Top-level scalars and arrays come first; a top-level dict becomes a ``[table]``, a
    top-level list of dicts an array of tables ``[[table]]``; dicts nested below that are inline
    tables. Numpy values are converted. Strings are basic strings with the TOML escapes.

    Parameters
    ----------
    doc : mapping
        The document.

    Returns
    -------
    str
        TOML text, ending with a newline.

    Raises
    ------
    OutputError
        For ``None``, non-finite floats or unsupported types (named by their key path).
    """
    doc = _plain(doc)
    scalars = {k: v for k, v in doc.items() if not isinstance(v, dict) and not _is_table_array(v)}
    lines = _toml_body(scalars, "")
    for k, v in doc.items():
        if isinstance(v, dict):
            lines += ["", f"[{_toml_key(k)}]"] + _toml_body(v, k)
        elif _is_table_array(v):
            for item in v:
                lines += ["", f"[[{_toml_key(k)}]]"] + _toml_body(item, k)
    return "\n".join(lines) + "\n"


def _format_csv(header: Sequence[str], columns: Sequence[np.ndarray]) -> bytes:
    """CSV text: a header row, then one row per sample; NaN as an empty field, floats by repr."""
    data = np.column_stack([np.asarray(c, dtype=float) for c in columns])
    # float.__repr__ on Python floats (tolist) gives the shortest exact round-trip string.
    cells = ["" if x != x else repr(x) for x in data.ravel().tolist()]
    width = data.shape[1]
    rows = [",".join(cells[i : i + width]) for i in range(0, len(cells), width)]
    return ("\n".join([",".join(header), *rows]) + "\n").encode("ascii")


def encode_depth_png(depth: np.ndarray) -> bytes:
    """Encode a (h, w) uint16 depth image as a 16-bit single-channel PNG, verified by decoding.

    Raises
    ------
    OutputError
        If the decoded image differs from the input (a Pillow that would not keep 16 bits).
    """
    depth = np.ascontiguousarray(depth, dtype=np.uint16)
    buf = io.BytesIO()
    Image.fromarray(depth).save(buf, format="PNG")
    data = buf.getvalue()
    with Image.open(io.BytesIO(data)) as img:
        back = np.asarray(img)
        mode = img.mode
    if back.shape != depth.shape or not np.array_equal(
        back.astype(np.int64), depth.astype(np.int64)
    ):
        raise OutputError(
            f"cannot write depth PNG: the 16-bit round trip failed (Pillow mode {mode!r}, "
            f"decoded shape {back.shape}, dtype {back.dtype})"
        )
    return data


def _ply_bytes(geometry: trimesh.Trimesh | trimesh.PointCloud) -> bytes:
    data = geometry.export(file_type="ply")
    return data if isinstance(data, bytes) else data.encode("ascii")


# --------------------------------------------------------------------------------------------
# bundle assembly


def _relpath(rel: str, what: str) -> str:
    p = PurePosixPath(rel)
    if p.is_absolute() or not p.parts or ".." in p.parts or "\\" in rel or rel in ("", "."):
        raise _fail(what, "a relative path inside the bundle (no '..', '/' separators)", repr(rel))
    return p.as_posix()


def _build(
    *,
    hand: str,
    description: str,
    subject: Mapping[str, Any] | None,
    glove: GloveStream | None,
    tracker: TrackerStream | None,
    keypoints: KeypointStream | None,
    range_images: Sequence[DepthImage | PointCloudImage],
    objects: Sequence[ObjectModel],
    truth: Mapping[str, Any] | None,
    source: Mapping[str, Any] | None,
    extra_files: Mapping[str, bytes] | None,
) -> dict[str, bytes]:
    """All files of the bundle as {relative path: bytes}."""
    _choice(hand, ("right", "left"), "hand")
    if not isinstance(description, str):
        raise _fail("description", "a string", type(description).__name__)
    if (glove is None) != (tracker is None):
        raise _fail(
            "hand source",
            "glove and tracker together",
            f"glove={glove is not None}, tracker={tracker is not None}",
        )
    if glove is None and keypoints is None:
        raise _fail("hand source", "glove + tracker, or keypoints, or both", "none")

    files: dict[str, bytes] = {}

    def put(rel: str, data: bytes, what: str) -> str:
        rel = _relpath(rel, what)
        if rel == "recording.toml" or rel in files:
            raise _fail(what, "a file name not used twice in the bundle", repr(rel))
        files[rel] = data
        return rel

    doc: dict[str, Any] = {"format": FORMAT, "hand": hand, "description": description}
    if subject is not None:
        doc["subject"] = dict(subject)
    if source is not None:
        doc["source"] = dict(source)
    if glove is not None:
        rel = put(
            "glove.csv", _format_csv(("t", *glove.columns), [glove.t, *glove.values.T]), "glove"
        )
        entry: dict[str, Any] = {"file": rel, "sensors": glove.sensors, "units": glove.units}
        if glove.units == "raw":
            entry["gain"] = glove.gain
            entry["offset"] = glove.offset
        doc["glove"] = entry
    if tracker is not None:
        cols = [tracker.t, *tracker.position.T, *tracker.orientation_values.T]
        rel = put("tracker.csv", _format_csv(TRACKER_COLUMNS[tracker.orientation], cols), "tracker")
        doc["tracker"] = {
            "file": rel,
            "position_units": tracker.position_units,
            "orientation": tracker.orientation,
            "T_world_source": tracker.T_world_source,
            "T_sensor_hand": tracker.T_sensor_hand,
        }
    if keypoints is not None:
        header = ["t"] + [f"{name}_{ax}" for name in KEYPOINT_NAMES for ax in "xyz"]
        flat = keypoints.keypoints.reshape(len(keypoints.t), -1)
        rel = put("keypoints.csv", _format_csv(header, [keypoints.t, *flat.T]), "keypoints")
        doc["keypoints"] = {"file": rel, "units": keypoints.units}
        if keypoints.frame != "world":
            doc["keypoints"]["frame"] = keypoints.frame
    ranges = []
    for img in range_images:
        if isinstance(img, DepthImage):
            rel = put(
                img.file or f"range/{img.role}.png",
                encode_depth_png(img.depth),
                f"range {img.role!r}",
            )
            ranges.append(
                {
                    "role": img.role,
                    "file": rel,
                    "kind": "depth-png",
                    "depth_scale": img.depth_scale,
                    "intrinsics": dict(img.intrinsics),
                    "T_world_camera": img.T_world_camera,
                }
            )
        elif isinstance(img, PointCloudImage):
            data = _ply_bytes(trimesh.PointCloud(img.points))
            rel = put(img.file or f"range/{img.role}.ply", data, f"range {img.role!r}")
            ranges.append({"role": img.role, "file": rel, "kind": "points-ply"})
        else:
            raise _fail("range_images", "DepthImage or PointCloudImage items", type(img).__name__)
    roles = [r["role"] for r in ranges]
    if len(set(roles)) != len(roles):
        raise _fail("range_images", "at most one image per role", roles)
    if ranges:
        doc["range"] = ranges
    entries = []
    names = [o.name for o in objects]
    if len(set(names)) != len(names):
        raise _fail("objects", "unique object names", names)
    for obj in objects:
        if not isinstance(obj, ObjectModel):
            raise _fail("objects", "ObjectModel items", type(obj).__name__)
        rel = put(f"objects/{obj.name}.ply", _ply_bytes(obj.mesh), f"object {obj.name!r}")
        entry = {"name": obj.name, "file": rel, "units": obj.units}
        if obj.track is not None:
            t, T = obj.track
            p, q = pos_quat_wxyz_from_transform(T)
            csv = _format_csv(TRACK_COLUMNS, [t, *p.T, *q.T])
            entry["track"] = put(f"objects/{obj.name}_track.csv", csv, f"object {obj.name!r} track")
        entries.append(entry)
    if entries:
        doc["objects"] = entries
    if truth is not None:
        try:
            text = json.dumps(_plain(truth), allow_nan=False, indent=2)
        except (TypeError, ValueError) as exc:
            raise _fail(
                "truth.json", "strict JSON (no NaN/inf, JSON types only)", str(exc)
            ) from exc
        put("truth.json", (text + "\n").encode("utf-8"), "truth.json")
    for rel, data in (extra_files or {}).items():
        if not isinstance(data, (bytes, bytearray)):
            raise _fail(f"extra file {rel!r}", "bytes", type(data).__name__)
        put(rel, bytes(data), f"extra file {rel!r}")
    files["recording.toml"] = toml_dumps(doc).encode("utf-8")
    return files


def write_recording(
    path: str | os.PathLike,
    *,
    hand: str = "right",
    description: str = "",
    subject: Mapping[str, Any] | None = None,
    glove: GloveStream | None = None,
    tracker: TrackerStream | None = None,
    keypoints: KeypointStream | None = None,
    range_images: Sequence[DepthImage | PointCloudImage] = (),
    objects: Sequence[ObjectModel] = (),
    truth: Mapping[str, Any] | None = None,
    source: Mapping[str, Any] | None = None,
    extra_files: Mapping[str, bytes] | None = None,
    overwrite: bool = False,
) -> Path:
    """Write a recording bundle (recording.md) atomically.

    Everything is encoded in memory and validated first, then written into a temporary folder
    beside ``path`` and renamed into place, so a reader never sees a half-written bundle.

    Parameters
    ----------
    path : path-like
        The bundle folder to create. Its parent is created if needed.
    hand : str
        ``"right"`` or ``"left"``.
    description : str
        Free text.
    subject : dict, optional
        ``[subject]`` table (``hand_length``, ``hand_breadth``, metres).
    glove, tracker : GloveStream, TrackerStream, optional
        Must be given together.
    keypoints : KeypointStream, optional
        At least one hand source (glove + tracker, or keypoints) is required.
    range_images : sequence of DepthImage or PointCloudImage
        At most one per role.
    objects : sequence of ObjectModel
        Meshes written as PLY (``objects/<name>.ply``), tracks as CSV.
    truth : dict, optional
        Written to ``truth.json`` as strict JSON (numpy arrays allowed, NaN refused).
    source : dict, optional
        Provenance ``[source]`` table (importer name, source file name, sha256, ...).
    extra_files : dict of str to bytes, optional
        Further files (e.g. ``camera/000123.png``), relative paths.
    overwrite : bool
        Replace an existing bundle at ``path``. Only a folder holding ``recording.toml`` or an
        empty folder is replaced, never any other file or folder.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    OutputError
        If ``path`` exists (without ``overwrite``, or is not a recording), an input is
        malformed, or the file system refuses.
    """
    path = Path(path)
    files = _build(
        hand=hand,
        description=description,
        subject=subject,
        glove=glove,
        tracker=tracker,
        keypoints=keypoints,
        range_images=range_images,
        objects=objects,
        truth=truth,
        source=source,
        extra_files=extra_files,
    )
    if path.exists() or path.is_symlink():
        if not overwrite:
            raise OutputError(f"{path}: already exists (pass overwrite=True to replace it)")
        if path.is_symlink() or not path.is_dir():
            raise OutputError(f"{path}: exists and is not a folder; refusing to replace it")
        if not (path / "recording.toml").is_file() and any(path.iterdir()):
            raise OutputError(
                f"{path}: exists and is not a recording (no recording.toml); refusing to replace it"
            )
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.tmp-", dir=path.parent))
    except OSError as exc:
        raise OutputError(f"{path}: cannot create a temporary folder beside it: {exc}") from exc
    old = None
    try:
        for rel, data in files.items():
            target = tmp.joinpath(*PurePosixPath(rel).parts)
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(data)
        os.chmod(tmp, 0o755)  # mkdtemp makes 0700; a bundle is an ordinary folder
        if path.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{path.name}.old-", dir=path.parent))
            os.rename(path, old / "bundle")
        os.rename(tmp, path)
    except OSError as exc:
        if old is not None and (old / "bundle").exists() and not path.exists():
            os.rename(old / "bundle", path)  # put the previous bundle back
        shutil.rmtree(tmp, ignore_errors=True)
        raise OutputError(f"{path}: cannot write the recording: {exc}") from exc
    finally:
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    return path
