"""Qualisys TSV marker exports to recording bundles.

A Qualisys Track Manager 3D export (``.tsv``) is a block of ``KEY<TAB>value`` header lines
(``NO_OF_FRAMES``, ``FREQUENCY``, ``NO_OF_MARKERS``, ``MARKER_NAMES`` ...), then optionally a
column header ``Frame Time <marker> X <marker> Y <marker> Z ...``, then one row per frame with
the marker coordinates (mm); an empty field is a missing sample.

A *marker map* (TOML; the default, ``grasptrace/data/qualisys_hand_pillow.toml``, matches
``../shared/data/qualisys-hand-pillow/`` and documents every key) says which markers form the
rigid triad on the back of the hand, with the hand frame H in the triad's frame; which marker
stands for which keypoint (fingertips, middle joints); and which triad belongs to which object.
From them:

- H per frame from the hand triad (``T_W_H = T_W_triad @ T_triad_hand``);
- the wrist, the thumb CMC and the four MCP keypoints placed by H and the hand model's base
  joint table (hand-model.md): *derived*, not measured, and the bundle says so;
- a keypoint per mapped marker: the marker centre moved toward the bone by the marker radius
  plus the segment's capsule radius, along the segment's dorsal normal;
- a pose track per object triad (the triad frame, or the mesh frame when the map gives
  ``T_triad_mesh``).

Keypoints the markers do not give are written as empty fields (missing), never invented.
Missing marker samples stay missing; the reader reports gaps longer than 0.25 s.
"""

from __future__ import annotations

import os
import pathlib
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from typing import Any

import numpy as np

from grasptrace.errors import GrasptraceError, ImportFormatError
from grasptrace.hand import (
    CAPSULE_KEYPOINTS,
    HAND_BREADTH_DEFAULT,
    HAND_LENGTH_DEFAULT,
    KEYPOINT_INDEX,
    KEYPOINT_NAMES,
    HandModel,
    hand_size_problem,
)
from grasptrace.importers._common import (
    DERIVED_FROM_H,
    ImportResult,
    check_source,
    derived_indices,
    derived_keypoints_W,
    sha256_file,
    source_table,
    unit_scale,
    write_bundle,
)
from grasptrace.io import read_mesh
from grasptrace.transforms import apply_transform, check_transform, make_transform
from grasptrace.units import LENGTH_UNITS, RECORDING_LENGTH_UNITS

__all__ = [
    "QualisysData",
    "MarkerMap",
    "ObjectTriad",
    "DEFAULT_MARKER_MAP",
    "read_qualisys_tsv",
    "load_marker_map",
    "triad_frames",
    "hand_keypoints_from_markers",
    "import_qualisys",
]

DEFAULT_MARKER_MAP = "qualisys_hand_pillow.toml"
MAX_TSV_BYTES = 2_000_000_000
# Transforms given in a marker map must be rigid to this tolerance (rounded TOML numbers).
_RIGID_TOL = 1e-5
_FINGER_CHAINS = {
    "thumb": ("thumb_cmc", "thumb_mcp", "thumb_ip", "thumb_tip"),
    "index": ("index_mcp", "index_pip", "index_dip", "index_tip"),
    "middle": ("middle_mcp", "middle_pip", "middle_dip", "middle_tip"),
    "ring": ("ring_mcp", "ring_pip", "ring_dip", "ring_tip"),
    "little": ("little_mcp", "little_pip", "little_dip", "little_tip"),
}
# Palm centre in H as fractions (x / HL, y / HB): the thumb's dorsal side faces away from it.
_PALM_CENTRE = (0.25, 0.0)


# ------------------------------------------------------------------------------ reading TSV


@dataclass(frozen=True, eq=False)
class QualisysData:
    """The markers of a Qualisys TSV export.

    Attributes
    ----------
    file : str
        The file's path as given.
    header : dict of str to tuple of str
        The header block (``KEY`` -> values).
    frequency : float
        ``FREQUENCY``, Hz.
    t : (n,) float
        Sample times, s (the ``Time`` column, or frame / frequency without one).
    marker_names : tuple of str
        ``MARKER_NAMES``, in column order.
    markers : (n, m, 3) float
        Marker centres, metres, in the capture volume's frame; NaN where a sample is missing.
    """

    file: str
    header: dict[str, tuple[str, ...]]
    frequency: float
    t: np.ndarray
    marker_names: tuple[str, ...]
    markers: np.ndarray

    def marker(self, name: str) -> np.ndarray:
        """(n, 3) float: one marker's track (NaN where missing)."""
        return self.markers[:, self.marker_names.index(name)]


def _int_header(header: dict, key: str, label: str) -> int | None:
    if key not in header:
        return None
    values = header[key]
    try:
        value = int(values[0])
    except (IndexError, ValueError):
        raise ImportFormatError(
            f"expected an integer after {key}, found {list(values)!r}", file=label, key=key
        ) from None
    if value < 0:
        raise ImportFormatError(f"expected a count >= 0, found {value}", file=label, key=key)
    return value


def read_qualisys_tsv(path: str | os.PathLike, *, units: str = "mm") -> QualisysData:
    """Read a Qualisys TSV 3D export.

    Parameters
    ----------
    path : path-like
    units : {"mm", "cm", "dm", "m"}
        Units of the coordinates (Qualisys 3D exports are in mm).

    Returns
    -------
    QualisysData

    Raises
    ------
    ImportFormatError
        For a missing or inconsistent header, a column header that does not match
        ``MARKER_NAMES``, a row with the wrong number of fields (a truncated file), a field that
        is not a number, or times that are not strictly increasing.
    """
    p = check_source(path, "Qualisys TSV file")
    label = str(path)
    scale = unit_scale(units)
    if p.stat().st_size > MAX_TSV_BYTES:
        raise ImportFormatError(f"file is larger than {MAX_TSV_BYTES} bytes", file=label)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ImportFormatError(f"not a text file (UTF-8 expected): {exc}", file=label) from None
    lines = text.splitlines()
    header: dict[str, tuple[str, ...]] = {}
    i = 0
    while i < len(lines):
        fields = lines[i].split("\t")
        key = fields[0].strip()
        if key == "Frame" or _is_number(key):
            break
        if key:
            header[key] = tuple(f.strip() for f in fields[1:] if f.strip() != "")
        i += 1
    if "MARKER_NAMES" not in header:
        raise ImportFormatError(
            "no MARKER_NAMES line in the header: not a Qualisys TSV 3D export",
            file=label,
            key="MARKER_NAMES",
        )
    names = header["MARKER_NAMES"]
    if len(set(names)) != len(names) or not names:
        raise ImportFormatError(
            f"marker names must be unique and non-empty, found {list(names)!r}",
            file=label,
            key="MARKER_NAMES",
        )
    n_markers = _int_header(header, "NO_OF_MARKERS", label)
    if n_markers is not None and n_markers != len(names):
        raise ImportFormatError(
            f"NO_OF_MARKERS says {n_markers} but MARKER_NAMES lists {len(names)} names",
            file=label,
            key="NO_OF_MARKERS",
        )
    if "FREQUENCY" not in header:
        raise ImportFormatError("no FREQUENCY in the header", file=label, key="FREQUENCY")
    try:
        frequency = float(header["FREQUENCY"][0])
    except (IndexError, ValueError):
        frequency = float("nan")
    if not (np.isfinite(frequency) and frequency > 0):
        raise ImportFormatError(
            f"expected a positive frame rate (Hz), found {list(header['FREQUENCY'])!r}",
            file=label,
            key="FREQUENCY",
        )
    m = len(names)
    has_columns = i < len(lines) and lines[i].split("\t")[0].strip() == "Frame"
    if has_columns:
        cols = [c.strip() for c in lines[i].split("\t")]
        while cols and cols[-1] == "":
            cols.pop()
        expected = ["Frame", "Time"] + [f"{nm} {ax}" for nm in names for ax in "XYZ"]
        if cols != expected:
            pairs = zip(cols, expected, strict=False)
            bad = next((k for k, (a, b) in enumerate(pairs) if a != b), None)
            if bad is None:
                found = f"{len(cols)} columns, expected {len(expected)}"
            else:
                found = f"column {bad + 1} is {cols[bad]!r}, expected {expected[bad]!r}"
            raise ImportFormatError(
                f"the column header does not match MARKER_NAMES: {found}", file=label, row=i + 1
            )
        i += 1
    width = (2 if has_columns else 0) + 3 * m
    first_row = i
    body = lines[first_row:]
    while body and body[-1].strip() == "":
        body.pop()
    if not body:
        raise ImportFormatError("no data rows after the header", file=label)
    cells: list[str] = []
    for k, line in enumerate(body):
        fields = line.split("\t")
        if len(fields) == width + 1 and fields[-1].strip() == "":
            fields.pop()
        if len(fields) != width:
            raise ImportFormatError(
                f"expected {width} tab-separated fields (Frame, Time and X Y Z of {m} markers)"
                f", found {len(fields)}"
                + (": the file is truncated" if k == len(body) - 1 else ""),
                file=label,
                row=first_row + k + 1,
            )
        cells.extend(fields)
    n_frames = _int_header(header, "NO_OF_FRAMES", label)
    if n_frames is not None and n_frames != len(body):
        raise ImportFormatError(
            f"NO_OF_FRAMES says {n_frames} frames but {len(body)} data rows were found"
            + (": the file is truncated" if len(body) < n_frames else ""),
            file=label,
            key="NO_OF_FRAMES",
        )
    arr = np.array(cells, dtype=object)
    arr[np.char.strip(arr.astype(str)) == ""] = "nan"
    try:
        table = arr.astype(float).reshape(len(body), width)
    except ValueError:
        for k, c in enumerate(cells):
            if c.strip() and not _is_number(c):
                raise ImportFormatError(
                    f"field {k % width + 1} is not a number: {c!r}",
                    file=label,
                    row=first_row + k // width + 1,
                ) from None
        raise
    if np.isinf(table).any():
        r = int(np.argmax(np.isinf(table).any(axis=1)))
        raise ImportFormatError("infinite value", file=label, row=first_row + r + 1)
    if has_columns:
        t = table[:, 1]
        if not np.all(np.isfinite(t)):
            r = int(np.argmax(~np.isfinite(t)))
            raise ImportFormatError("the Time field is empty", file=label, row=first_row + r + 1)
        xyz = table[:, 2:]
    else:
        t = np.arange(len(body)) / frequency
        xyz = table
    if t.size > 1 and not np.all(np.diff(t) > 0):
        r = int(np.argmax(np.diff(t) <= 0)) + 1
        raise ImportFormatError(
            f"times must increase strictly, found {t[r - 1]!r} then {t[r]!r}",
            file=label,
            row=first_row + r + 1,
        )
    markers = xyz.reshape(len(body), m, 3) * scale
    # A marker is missing where any of its coordinates is.
    markers[~np.all(np.isfinite(markers), axis=2)] = np.nan
    return QualisysData(label, header, frequency, t, tuple(names), markers)


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


# ------------------------------------------------------------------------------ marker map


@dataclass(frozen=True)
class ObjectTriad:
    """An object carried by a marker triad.

    Attributes
    ----------
    name : str
    triad : tuple of 3 str
        Marker names (a, b, c) of the triad frame.
    mesh : str or None
        Mesh file, relative to the TSV's folder unless absolute.
    mesh_units : str
    T_triad_mesh : (4, 4) float or None
        The mesh frame in the triad frame, metres; None: the track is the triad frame itself.
    """

    name: str
    triad: tuple[str, str, str]
    mesh: str | None
    mesh_units: str = "m"
    T_triad_mesh: np.ndarray | None = None


@dataclass(frozen=True)
class MarkerMap:
    """How the markers of a TSV export become hand keypoints and object tracks.

    Attributes
    ----------
    name : str
    file : str
        Where the map was read from.
    sha256 : str
    hand : {"right", "left"}
    units : str
        Units of the TSV coordinates.
    marker_radius : float
        m.
    hand_length, hand_breadth : float
        m (hand-model.md).
    hand_triad : tuple of 3 str
    T_triad_hand : (4, 4) float
        H in the hand triad's frame, metres.
    keypoints : dict of str to str
        Keypoint name -> marker name.
    objects : tuple of ObjectTriad
    """

    name: str
    file: str
    sha256: str
    hand: str
    units: str
    marker_radius: float
    hand_length: float
    hand_breadth: float
    hand_triad: tuple[str, str, str]
    T_triad_hand: np.ndarray
    keypoints: dict[str, str]
    objects: tuple[ObjectTriad, ...]

    @property
    def model(self) -> HandModel:
        return HandModel(self.hand, self.hand_length, self.hand_breadth)


def _map_err(label: str, key: str, message: str) -> ImportFormatError:
    return ImportFormatError(message, file=label, key=key)


def _rigid(value: Any, label: str, key: str) -> np.ndarray:
    try:
        T = check_transform(value, name=key, atol=_RIGID_TOL)
    except GrasptraceError as exc:
        raise _map_err(label, key, str(exc).removeprefix(f"{key}: ")) from None
    R = T[:3, :3]
    U, _, Vt = np.linalg.svd(R)  # snap the rounded rotation onto SO(3)
    return make_transform(U @ Vt, T[:3, 3])


def _triad(value: Any, label: str, key: str) -> tuple[str, str, str]:
    if (
        not isinstance(value, list)
        or len(value) != 3
        or not all(isinstance(v, str) and v for v in value)
        or len(set(value)) != 3
    ):
        raise _map_err(label, key, f"expected three different marker names, found {value!r}")
    return tuple(value)  # type: ignore[return-value]


def load_marker_map(path: str | os.PathLike | None = None) -> MarkerMap:
    """Read a marker map (TOML); without a path, the documented default for the pillow data.

    Parameters
    ----------
    path : path-like, optional

    Returns
    -------
    MarkerMap

    Raises
    ------
    ImportFormatError
        For a missing file, bad TOML or a key of the wrong type or value.
    """
    if path is None:
        res = resources.files("grasptrace").joinpath("data", DEFAULT_MARKER_MAP)
        data = res.read_bytes()
        label = f"grasptrace/data/{DEFAULT_MARKER_MAP}"
    else:
        p = check_source(path, "marker map")
        data = p.read_bytes()
        label = str(path)
    import hashlib

    sha = hashlib.sha256(data).hexdigest()
    try:
        doc = tomllib.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ImportFormatError(f"not valid TOML: {exc}", file=label) from None
    hand = doc.get("side", "right")
    if hand not in ("right", "left"):
        raise _map_err(label, "side", f"expected 'right' or 'left', found {hand!r}")
    units = doc.get("units", "mm")
    if units not in ("m", "dm", "cm", "mm"):
        raise _map_err(label, "units", f"expected 'mm', 'cm', 'dm' or 'm', found {units!r}")
    radius = doc.get("marker_radius", 0.006)
    if not isinstance(radius, int | float) or not 0 <= radius < 0.05:
        raise _map_err(label, "marker_radius", f"expected metres in [0, 0.05), found {radius!r}")
    subject = doc.get("subject", {})
    if not isinstance(subject, dict):
        raise _map_err(label, "subject", "expected a table")
    hl = subject.get("hand_length", HAND_LENGTH_DEFAULT)
    hb = subject.get("hand_breadth", HAND_BREADTH_DEFAULT)
    for key, v in (("hand_length", hl), ("hand_breadth", hb)):
        problem = hand_size_problem(key, v)
        if problem:
            raise _map_err(label, f"subject.{key}", problem)
    htab = doc.get("hand")
    if not isinstance(htab, dict):
        raise _map_err(label, "hand", "expected a [hand] table with triad and T_triad_hand")
    triad = _triad(htab.get("triad"), label, "hand.triad")
    if "T_triad_hand" not in htab:
        raise _map_err(label, "hand.T_triad_hand", "missing: the hand frame in the triad frame")
    T_triad_hand = _rigid(htab["T_triad_hand"], label, "hand.T_triad_hand")
    kp = doc.get("keypoints", {})
    if not isinstance(kp, dict):
        raise _map_err(label, "keypoints", "expected a table keypoint = marker name")
    keypoints: dict[str, str] = {}
    for k, v in kp.items():
        if k not in KEYPOINT_INDEX:
            raise _map_err(label, f"keypoints.{k}", "not a keypoint name of hand-model.md")
        if k in DERIVED_FROM_H:
            raise _map_err(
                label, f"keypoints.{k}", "this keypoint is placed from the hand triad; map another"
            )
        if not isinstance(v, str) or not v:
            raise _map_err(label, f"keypoints.{k}", f"expected a marker name, found {v!r}")
        keypoints[k] = v
    objects = []
    entries = doc.get("objects", [])
    if not isinstance(entries, list):
        raise _map_err(label, "objects", "expected an array of tables [[objects]]")
    for j, entry in enumerate(entries):
        key = f"objects[{j}]"
        if not isinstance(entry, dict):
            raise _map_err(label, key, "expected a table")
        name = entry.get("name")
        if not isinstance(name, str) or not name:
            raise _map_err(label, f"{key}.name", f"expected a name, found {name!r}")
        otriad = _triad(entry.get("triad"), label, f"{key}.triad")
        mesh = entry.get("mesh")
        if mesh is not None and not isinstance(mesh, str):
            raise _map_err(label, f"{key}.mesh", f"expected a file name, found {mesh!r}")
        mesh_units = entry.get("mesh_units", "m")
        if mesh_units not in RECORDING_LENGTH_UNITS:
            allowed = ", ".join(RECORDING_LENGTH_UNITS)
            raise _map_err(label, f"{key}.mesh_units", f"expected {allowed}: {mesh_units!r}")
        T_tm = None
        if "T_triad_mesh" in entry:
            T_tm = _rigid(entry["T_triad_mesh"], label, f"{key}.T_triad_mesh")
        objects.append(ObjectTriad(name, otriad, mesh, mesh_units, T_tm))
    if len({o.name for o in objects}) != len(objects):
        raise _map_err(label, "objects", "object names must be unique")
    return MarkerMap(
        name=str(doc.get("name", pathlib.Path(label).stem)),
        file=label,
        sha256=sha,
        hand=hand,
        units=units,
        marker_radius=float(radius),
        hand_length=float(hl),
        hand_breadth=float(hb),
        hand_triad=triad,
        T_triad_hand=T_triad_hand,
        keypoints=keypoints,
        objects=tuple(objects),
    )


# ------------------------------------------------------------------------------ geometry


def triad_frames(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Frames of a marker triad over time.

    origin = centroid of a, b, c; x = unit(a - (b + c)/2); z = unit(x × (b - c)); y = z × x.

    Parameters
    ----------
    a, b, c : (n, 3) float
        Marker centres, metres; NaN where missing.

    Returns
    -------
    T_W_triads : (n, 4, 4) float
        The identity where ``valid`` is False.
    valid : (n,) bool
        False where a marker is missing or the triad is degenerate (collinear to 1e-6 m).
    """
    a, b, c = (np.asarray(v, dtype=float) for v in (a, b, c))
    with np.errstate(invalid="ignore", divide="ignore"):
        x = a - 0.5 * (b + c)
        xn = np.linalg.norm(x, axis=1)
        x = x / xn[:, None]
        z = np.cross(x, b - c)
        zn = np.linalg.norm(z, axis=1)
        z = z / zn[:, None]
    valid = np.all(np.isfinite(np.concatenate([a, b, c], axis=1)), axis=1)
    valid &= (xn > 1e-6) & (zn > 1e-6)
    y = np.cross(z, x)
    T = make_transform(np.stack([x, y, z], axis=2), (a + b + c) / 3.0)
    T[~valid] = np.eye(4)
    return T, valid


def _unit(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    with np.errstate(invalid="ignore", divide="ignore"):
        n = np.linalg.norm(v, axis=-1)
        return v / n[..., None], n


def _finger_dorsal_normal(
    p: np.ndarray, prev: np.ndarray, y_H: np.ndarray, depth: float
) -> np.ndarray:
    """(n, 3) dorsal normals of finger bones ending below markers ``p`` (n, 3).

    The bone runs from the joint centre ``prev`` (n, 3) in the flexion plane (normal ``y_H``)
    and passes ``depth`` below the marker: it is the tangent from ``prev`` to the circle of
    radius ``depth`` about the marker, on the palmar side; the normal is ``unit(d × y_H)``.
    """
    v = p - prev
    v = v - np.sum(v * y_H, axis=1)[:, None] * y_H
    u, length = _unit(v)
    w = np.cross(u, y_H)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.clip(depth / length, 0.0, 1.0)
    d = np.sqrt(1.0 - s**2)[:, None] * u - s[:, None] * w
    nrm, _ = _unit(np.cross(d, y_H))
    return nrm


def hand_keypoints_from_markers(
    data: QualisysData, mmap: MarkerMap
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hand frames and keypoints from the markers of a TSV export.

    Parameters
    ----------
    data : QualisysData
    mmap : MarkerMap

    Returns
    -------
    T_W_Hs : (n, 4, 4) float
        Hand frames (identity where ``valid`` is False).
    valid : (n,) bool
        False where the hand triad is incomplete.
    keypoints_W : (n, 21, 3) float
        Metres; the derived keypoints (:data:`DERIVED_FROM_H`) where ``valid``, the mapped
        markers' joint centres where the marker and H are known, NaN elsewhere.

    Notes
    -----
    A mapped marker's keypoint is ``p - (marker_radius + r) n``: ``r`` the capsule radius of
    the segment ending at the keypoint (hand-model.md, scaled by the hand breadth), ``n`` the
    segment's dorsal normal. The bone starts at the nearest keypoint proximal to it on the same
    digit (a mapped one where present, else the derived base joint). For a finger the bone lies
    in the flexion plane (normal y_H) and passes ``depth`` below the marker, so it is the
    tangent from its start to the circle of that radius about the marker, on the palmar side,
    and ``n = unit(d × y_H)`` (+z_H for a straight finger); for the thumb, which flexes about its
    own axis, ``n`` is the direction from the palm centre (0.25 HL, 0, 0 in H) to the marker
    made orthogonal to the bone direction start->marker (the opposite of the thumb pad of
    architecture.md). No offset is made along the bone.
    """
    model = mmap.model
    T_W_M, valid = triad_frames(*(data.marker(nm) for nm in mmap.hand_triad))
    T_W_Hs = T_W_M @ mmap.T_triad_hand
    T_W_Hs[~valid] = np.eye(4)
    n = data.t.size
    kp = np.full((n, 21, 3), np.nan)
    kp[:, derived_indices()] = derived_keypoints_W(T_W_Hs, valid, model)
    y_H = T_W_Hs[:, :3, 1]
    palm_H = np.array([_PALM_CENTRE[0] * model.hand_length, 0.0, 0.0])
    palm_W = apply_transform(T_W_Hs, np.broadcast_to(palm_H, (n, 3)))
    radii = model.capsule_radii
    for digit, chain in _FINGER_CHAINS.items():
        prev = kp[:, KEYPOINT_INDEX[chain[0]]].copy()  # derived base joint (NaN if no H)
        for name in chain[1:]:
            marker = mmap.keypoints.get(name)
            if marker is None:
                continue
            p = data.marker(marker)
            k = KEYPOINT_INDEX[name]
            cap = int(np.flatnonzero(CAPSULE_KEYPOINTS[:, 1] == k)[0])
            depth = mmap.marker_radius + radii[cap]
            if digit == "thumb":
                d, _ = _unit(p - prev)
                v = p - palm_W
                nrm, _ = _unit(v - np.sum(v * d, axis=1)[:, None] * d)
            else:
                nrm = _finger_dorsal_normal(p, prev, y_H, depth)
            q = p - depth * nrm
            q[~valid] = np.nan
            kp[:, k] = q
            prev = np.where(np.isfinite(q), q, prev)
    kp[~np.all(np.isfinite(kp), axis=2)] = np.nan
    return T_W_Hs, valid, kp


# ------------------------------------------------------------------------------ import


def _runs(missing: np.ndarray) -> tuple[int, int]:
    """(number of missing samples, longest run of consecutive missing samples)."""
    if not missing.any():
        return 0, 0
    m = np.concatenate([[0], missing.astype(np.int8), [0]])
    d = np.diff(m)
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    return int(missing.sum()), int((ends - starts).max())


def import_qualisys(
    src: str | os.PathLike,
    out: str | os.PathLike,
    *,
    marker_map: str | os.PathLike | MarkerMap | None = None,
    meshes: Mapping[str, str | os.PathLike] | None = None,
    overwrite: bool = False,
) -> ImportResult:
    """Import a Qualisys TSV export as a keypoint bundle with object tracks.

    Parameters
    ----------
    src : path-like
        The ``.tsv`` file.
    out : path-like
        The bundle folder to create.
    marker_map : path-like or MarkerMap, optional
        Default: :data:`DEFAULT_MARKER_MAP` (the pillow recording's markers).
    meshes : dict of str to path-like, optional
        Object name -> mesh file, overriding the map's ``mesh`` entries.
    overwrite : bool
        Replace an existing bundle.

    Returns
    -------
    ImportResult

    Raises
    ------
    ImportFormatError
        Malformed TSV, a map naming markers the file does not have, a missing mesh, or no
        frame with the hand triad complete.
    """

    from grasptrace.writer import KeypointStream, ObjectModel

    mmap = marker_map if isinstance(marker_map, MarkerMap) else load_marker_map(marker_map)
    src = check_source(src, "Qualisys TSV file")
    data = read_qualisys_tsv(src, units=mmap.units)
    used = list(mmap.hand_triad) + list(mmap.keypoints.values())
    for obj in mmap.objects:
        used += list(obj.triad)
    unknown = [nm for nm in dict.fromkeys(used) if nm not in data.marker_names]
    if unknown:
        raise ImportFormatError(
            f"the marker map {mmap.name!r} names markers the file does not have: "
            f"{', '.join(unknown)}; the file has: {', '.join(data.marker_names)}",
            file=str(src),
            key="MARKER_NAMES",
        )
    warnings: list[str] = []
    T_W_Hs, valid, kp = hand_keypoints_from_markers(data, mmap)
    if valid.sum() < 2:
        raise ImportFormatError(
            f"the hand triad {', '.join(mmap.hand_triad)} is complete in {int(valid.sum())} "
            "frames; at least 2 are needed",
            file=str(src),
        )
    dt = 1.0 / data.frequency
    for nm in dict.fromkeys(used):
        count, run = _runs(~np.isfinite(data.marker(nm)[:, 0]))
        if count:
            warnings.append(
                f"marker {nm}: {count} missing samples, longest gap {run * dt:.2f} s"
                + (
                    " (longer than 0.25 s: reported by the reader, not bridged)"
                    if run * dt > 0.25
                    else ""
                )  # fmt: skip
            )
    measured = [k for k in mmap.keypoints]
    missing = [k for k in KEYPOINT_NAMES if k not in measured and k not in DERIVED_FROM_H]
    objects = []
    mesh_sources = []
    for obj in mmap.objects:
        T_W_T, ok = triad_frames(*(data.marker(nm) for nm in obj.triad))
        if ok.sum() < 1:
            raise ImportFormatError(
                f"object {obj.name!r}: its triad {', '.join(obj.triad)} is never complete",
                file=str(src),
            )
        T_W_O = T_W_T if obj.T_triad_mesh is None else T_W_T @ obj.T_triad_mesh
        mesh_path = (meshes or {}).get(obj.name, obj.mesh)
        if mesh_path is None:
            raise ImportFormatError(
                f"object {obj.name!r} has no mesh: give mesh = ... in the map or --mesh "
                f"{obj.name}=PATH",
                file=mmap.file,
            )
        mp = pathlib.Path(mesh_path)
        if not mp.is_absolute() and obj.name not in (meshes or {}):
            mp = src.parent / mp
        mp = check_source(mp, f"mesh of object {obj.name!r}")
        mesh = read_mesh(mp, units=LENGTH_UNITS[obj.mesh_units])
        objects.append(ObjectModel(obj.name, mesh, "m", (data.t[ok], T_W_O[ok])))
        mesh_sources.append(f"{obj.name}: {mp.name} sha256 {sha256_file(mp)}")
        if (~ok).any():
            warnings.append(
                f"object {obj.name!r}: {int((~ok).sum())} frames without a complete triad are"
                " left out of its track"
            )
        if obj.T_triad_mesh is None:
            warnings.append(
                f"object {obj.name!r}: no T_triad_mesh in the marker map; its track is the "
                "triad frame and the mesh is placed with its own frame on it"
            )
    description = (
        f"imported from {src.name} (Qualisys TSV, {data.t.size} frames at "
        f"{data.frequency:g} Hz) with marker map {mmap.name!r}. "
        f"{', '.join(DERIVED_FROM_H)} are derived from the hand triad "
        f"({', '.join(mmap.hand_triad)}) and the hand model's base joints, not measured; "
        f"{', '.join(measured)} are marker centres moved toward the bone by the marker radius "
        f"and the segment radius; {', '.join(missing)} are not measured (empty fields)."
    )
    source = source_table(
        "grasptrace.importers.qualisys",
        "qualisys-tsv",
        src,
        {
            "marker_map": mmap.name,
            "marker_map_file": pathlib.Path(mmap.file).name,
            "marker_map_sha256": mmap.sha256,
            "frequency_hz": data.frequency,
            "derived_keypoints": list(DERIVED_FROM_H),
            "derived_from": "hand triad "
            + ", ".join(mmap.hand_triad)
            + " via T_triad_hand and hand-model.md base joints (not measured)",
            "measured_keypoints": measured,
            "missing_keypoints": missing,
            "meshes": mesh_sources,
        },
    )
    bundle = write_bundle(
        out,
        overwrite=overwrite,
        hand=mmap.hand,
        description=description,
        subject={"hand_length": mmap.hand_length, "hand_breadth": mmap.hand_breadth},
        keypoints=KeypointStream(data.t, kp, "m"),
        objects=objects,
        source=source,
    )
    return ImportResult(bundle, int(data.t.size), float(data.t[-1] - data.t[0]), tuple(warnings))
