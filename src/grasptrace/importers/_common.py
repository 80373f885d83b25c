"""Helpers shared by the importers: provenance, derived keypoints, axis/unit conversion, writing.

Not part of the public API; the format modules re-export what callers need.
"""

from __future__ import annotations

import hashlib
import os
import pathlib
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from grasptrace.errors import ImportFormatError
from grasptrace.hand import KEYPOINT_INDEX, HandModel
from grasptrace.transforms import apply_transform
from grasptrace.units import LENGTH_UNITS

__all__ = [
    "ImportResult",
    "LENGTH_UNITS",
    "UP_AXES",
    "sha256_file",
    "base_keypoints_H",
    "DERIVED_FROM_H",
    "to_world",
    "from_world",
    "write_bundle",
]

# Metres per unit, for the ``--units`` options of the importers.
UP_AXES = ("y", "z")

# Keypoints placed by the hand model from H alone (hand-model.md, base joint table, z = 0).
DERIVED_FROM_H: tuple[str, ...] = (
    "wrist",
    "thumb_cmc",
    "index_mcp",
    "middle_mcp",
    "ring_mcp",
    "little_mcp",
)
# Base joints (x / HL, y / HB) of hand-model.md, right hand.
_BASE_JOINTS = {
    "wrist": (0.0, 0.0),
    "thumb_cmc": (0.073, 0.196),
    "index_mcp": (0.447, 0.251),
    "middle_mcp": (0.446, 0.0),
    "ring_mcp": (0.409, -0.206),
    "little_mcp": (0.368, -0.402),
}


@dataclass(frozen=True)
class ImportResult:
    """What an importer wrote.

    Attributes
    ----------
    bundle : pathlib.Path
        The recording bundle folder.
    frames : int
        Number of samples written to ``keypoints.csv``.
    duration : float
        Time span of the samples, s.
    warnings : tuple of str
        Human sentences about missing data and choices made.
    """

    bundle: pathlib.Path
    frames: int
    duration: float
    warnings: tuple[str, ...] = ()


def sha256_file(path: str | os.PathLike) -> str:
    """The SHA-256 hex digest of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def base_keypoints_H(model: HandModel) -> np.ndarray:
    """The wrist and the five base joints in H (hand-model.md base joint table).

    Parameters
    ----------
    model : HandModel

    Returns
    -------
    (6, 3) float
        Points in H, metres, in the order of :data:`DERIVED_FROM_H`; y mirrored for a left
        hand.
    """
    hl, hb, s = model.hand_length, model.hand_breadth, model.mirror
    return np.array([[x * hl, s * y * hb, 0.0] for x, y in _BASE_JOINTS.values()])


def derived_keypoints_W(T_W_Hs: np.ndarray, valid: np.ndarray, model: HandModel) -> np.ndarray:
    """Place the wrist and base joints of the hand model by the hand frames.

    Parameters
    ----------
    T_W_Hs : (n, 4, 4) float
        Hand frames in the world.
    valid : (n,) bool
        False where the hand frame is unknown (the points are NaN there).
    model : HandModel

    Returns
    -------
    (n, 6, 3) float
        World points, metres, in the order of :data:`DERIVED_FROM_H`.
    """
    pts = apply_transform(T_W_Hs, np.broadcast_to(base_keypoints_H(model), (len(T_W_Hs), 6, 3)))
    pts = np.array(pts, dtype=float)
    pts[~valid] = np.nan
    return pts


def derived_indices() -> list[int]:
    """Keypoint indices of :data:`DERIVED_FROM_H`."""
    return [KEYPOINT_INDEX[k] for k in DERIVED_FROM_H]


def _up_matrix(up: str) -> np.ndarray:
    if up == "z":
        return np.eye(3)
    if up == "y":
        # y up (BVH, OpenXR) to z up: a rotation of +90 deg about x, (x, y, z) -> (x, -z, y).
        return np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    raise ImportFormatError(f"up axis must be 'y' or 'z', found {up!r}", key="up")


def unit_scale(units: str) -> float:
    """Metres per unit of ``units`` (``m``, ``dm``, ``cm``, ``mm``)."""
    if units not in LENGTH_UNITS:
        raise ImportFormatError(
            f"units must be one of {', '.join(LENGTH_UNITS)}, found {units!r}", key="units"
        )
    return LENGTH_UNITS[units]


def to_world(points: np.ndarray, units: str, up: str) -> np.ndarray:
    """Points in a file's units and axes to the world of recording.md (metres, z up).

    Parameters
    ----------
    points : (..., 3) float
    units : {"m", "dm", "cm", "mm"}
    up : {"y", "z"}

    Returns
    -------
    (..., 3) float, metres, z up.
    """
    C = _up_matrix(up) * unit_scale(units)
    return np.asarray(points, dtype=float) @ C.T


def from_world(points: np.ndarray, units: str, up: str) -> np.ndarray:
    """Inverse of :func:`to_world`."""
    C = _up_matrix(up).T / unit_scale(units)
    return np.asarray(points, dtype=float) @ C.T


def rotation_to_world(up: str) -> np.ndarray:
    """(3, 3) rotation taking file axes to world axes (z up)."""
    return _up_matrix(up)


def write_bundle(
    out: str | os.PathLike,
    *,
    frame: str = "world",
    overwrite: bool = False,
    **kwargs: Any,
) -> pathlib.Path:
    """Write a bundle with :func:`grasptrace.writer.write_recording`.

    Parameters
    ----------
    out : path-like
        The bundle folder.
    frame : {"world", "wrist"}
        The frame of the keypoints (``[keypoints] frame``).
    overwrite : bool
        Replace an existing bundle (a folder with ``recording.toml``, or an empty folder).
    **kwargs
        Passed to ``write_recording``; ``keypoints`` is a ``KeypointStream``.

    Returns
    -------
    pathlib.Path
    """
    import dataclasses

    from grasptrace.writer import write_recording

    if frame not in ("world", "wrist"):
        raise ImportFormatError(f"keypoint frame must be 'world' or 'wrist', found {frame!r}")
    if kwargs.get("keypoints") is not None:
        kwargs["keypoints"] = dataclasses.replace(kwargs["keypoints"], frame=frame)
    return write_recording(out, overwrite=overwrite, **kwargs)


def source_table(
    importer: str, fmt: str, src: pathlib.Path, extra: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """The ``[source]`` provenance table: importer, format, file name and SHA-256."""
    table: dict[str, Any] = {
        "importer": importer,
        "format": fmt,
        "file": src.name,
        "sha256": sha256_file(src),
        "bytes": int(src.stat().st_size),
    }
    if extra:
        table.update(extra)
    return table


def check_source(path: str | os.PathLike, what: str) -> pathlib.Path:
    """The source file as a Path; ImportFormatError if it is not a readable file."""
    p = pathlib.Path(path)
    if not p.is_file():
        raise ImportFormatError(f"{what} not found (or not a file)", file=str(p))
    return p
