"""Keypoint arrays (``.npy`` / ``.csv``) to recording bundles, and back.

Layouts:

- ``"mediapipe"``: frames x 21 x 3 in MediaPipe order (the keypoint order of hand-model.md);
- ``"openxr"``: frames x 26 x 3, the joints of ``XR_EXT_hand_tracking`` (palm, wrist, then per
  digit metacarpal, proximal, [intermediate,] distal, tip); mapped to the 21 keypoints by
  :data:`OPENXR_TO_MEDIAPIPE` (each OpenXR joint sits at the base of its bone, so e.g.
  ``INDEX_PROXIMAL`` is the index MCP; the palm and the four finger metacarpal-base joints are
  dropped).

A ``.npy`` holds (n, J, 3) or (n, 3 J) numbers and is loaded with ``allow_pickle=False``
always. A ``.csv`` has one frame per row: 3 J numbers, or ``t`` and 3 J numbers; an optional
first line of column names is skipped; an empty field is missing. NaN is a missing value; a
keypoint is missing where any of its coordinates is. Without a time column the frame rate
(``fps``) gives the times ``i / fps``.

``wrist_local=True`` marks keypoints with the global motion removed (``[keypoints] frame =
"wrist"``, our documented addition to recording.md): the analysis then has no hand speed.
"""

from __future__ import annotations

import os
import pathlib

import numpy as np

from grasptrace.errors import GrasptraceError, ImportFormatError
from grasptrace.importers._common import (
    ImportResult,
    check_source,
    from_world,
    source_table,
    to_world,
    unit_scale,
    write_bundle,
)

__all__ = [
    "LAYOUTS",
    "OPENXR_JOINTS",
    "OPENXR_TO_MEDIAPIPE",
    "read_keypoint_array",
    "import_keypoint_array",
    "export_keypoint_array",
]

OPENXR_JOINTS: tuple[str, ...] = (
    "palm", "wrist",
    "thumb_metacarpal", "thumb_proximal", "thumb_distal", "thumb_tip",
    "index_metacarpal", "index_proximal", "index_intermediate", "index_distal", "index_tip",
    "middle_metacarpal", "middle_proximal", "middle_intermediate", "middle_distal", "middle_tip",
    "ring_metacarpal", "ring_proximal", "ring_intermediate", "ring_distal", "ring_tip",
    "little_metacarpal", "little_proximal", "little_intermediate", "little_distal", "little_tip",
)  # fmt: skip
# For each of the 21 keypoints (hand-model.md order), its OpenXR joint index.
OPENXR_TO_MEDIAPIPE: tuple[int, ...] = (
    1,
    2, 3, 4, 5,
    7, 8, 9, 10,
    12, 13, 14, 15,
    17, 18, 19, 20,
    22, 23, 24, 25,
)  # fmt: skip
LAYOUTS = {"mediapipe": 21, "openxr": 26}
MAX_ARRAY_BYTES = 2_000_000_000


def _joints(layout: str) -> int:
    if layout not in LAYOUTS:
        raise ImportFormatError(
            f"layout must be one of {', '.join(LAYOUTS)}, found {layout!r}", key="layout"
        )
    return LAYOUTS[layout]


def _load_npy(path: pathlib.Path, label: str) -> np.ndarray:
    try:
        arr = np.load(path, allow_pickle=False)
    except ValueError as exc:
        if "allow_pickle" in str(exc) or "pickle" in str(exc).lower():
            raise ImportFormatError(
                "the .npy holds Python objects (pickled data), which are never loaded; "
                "save a plain numeric array (e.g. np.save(path, np.asarray(x, dtype=float)))",
                file=label,
            ) from None
        raise ImportFormatError(f"not a readable .npy array: {exc}", file=label) from None
    except (OSError, EOFError) as exc:
        raise ImportFormatError(f"not a readable .npy array: {exc}", file=label) from None
    if not isinstance(arr, np.ndarray):  # an .npz archive
        raise ImportFormatError("expected one array (.npy), found an archive", file=label)
    if arr.dtype.kind not in "fiu":
        raise ImportFormatError(f"expected a numeric array, found dtype {arr.dtype}", file=label)
    return arr.astype(float)


def _load_csv(path: pathlib.Path, label: str, width: int) -> tuple[np.ndarray, np.ndarray | None]:
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ImportFormatError(f"not a text file: {exc}", file=label) from None
    lines = [ln for ln in text.splitlines()]
    while lines and not lines[-1].strip():
        lines.pop()
    first = 0
    if lines:
        head = lines[0].split(",")[0].strip()
        try:
            float(head)
        except ValueError:
            if head != "":
                first = 1  # a line of column names
    rows = lines[first:]
    if not rows:
        raise ImportFormatError("no data rows", file=label)
    n_fields = len(rows[0].split(","))
    if n_fields not in (width, width + 1):
        raise ImportFormatError(
            f"expected {width} values per row (or t and {width}), found {n_fields}",
            file=label,
            row=first + 1,
        )
    cells: list[str] = []
    for k, line in enumerate(rows):
        fields = line.split(",")
        if len(fields) != n_fields:
            raise ImportFormatError(
                f"expected {n_fields} fields, found {len(fields)}"
                + (": the file is truncated" if k == len(rows) - 1 else ""),
                file=label,
                row=first + k + 1,
            )
        cells.extend(fields)
    arr = np.array(cells, dtype=object)
    arr[np.char.strip(arr.astype(str)) == ""] = "nan"
    try:
        table = arr.astype(float).reshape(len(rows), n_fields)
    except ValueError:
        for k, c in enumerate(cells):
            try:
                float(c) if c.strip() else None
            except ValueError:
                raise ImportFormatError(
                    f"field {k % n_fields + 1} is not a number: {c!r}",
                    file=label,
                    row=first + k // n_fields + 1,
                ) from None
        raise
    if n_fields == width + 1:
        t = table[:, 0]
        if not np.all(np.isfinite(t)):
            r = int(np.argmax(~np.isfinite(t)))
            raise ImportFormatError("the time field is empty", file=label, row=first + r + 1)
        return table[:, 1:], t
    return table, None


def read_keypoint_array(
    path: str | os.PathLike,
    *,
    layout: str = "mediapipe",
    fps: float | None = None,
    units: str = "m",
    up: str = "z",
) -> tuple[np.ndarray, np.ndarray]:
    """Read a keypoint array as the 21 keypoints of hand-model.md.

    Parameters
    ----------
    path : path-like
        ``.npy`` or ``.csv``.
    layout : {"mediapipe", "openxr"}
    fps : float, optional
        Frame rate, Hz; required unless the CSV has a time column.
    units : {"m", "dm", "cm", "mm"}
    up : {"z", "y"}
        The file's up axis; y-up data are turned into the z-up world of recording.md.

    Returns
    -------
    t : (n,) float
        Seconds.
    keypoints : (n, 21, 3) float
        Metres; NaN where missing.

    Raises
    ------
    ImportFormatError
        Unreadable or pickled files, wrong shapes, infinite values, keypoints with only some
        coordinates given, no complete frame, or no frame rate.
    """
    J = _joints(layout)
    p = check_source(path, "keypoint array")
    label = str(path)
    if p.stat().st_size > MAX_ARRAY_BYTES:
        raise ImportFormatError(f"file is larger than {MAX_ARRAY_BYTES} bytes", file=label)
    suffix = p.suffix.lower()
    t = None
    if suffix == ".npy":
        arr = _load_npy(p, label)
    elif suffix == ".csv":
        arr, t = _load_csv(p, label, 3 * J)
    else:
        raise ImportFormatError(f"expected a .npy or .csv file, found {p.suffix!r}", file=label)
    if arr.ndim == 2 and arr.shape[1] == 3 * J:
        arr = arr.reshape(arr.shape[0], J, 3)
    if arr.ndim != 3 or arr.shape[1:] != (J, 3):
        raise ImportFormatError(
            f"expected shape (frames, {J}, 3) or (frames, {3 * J}) for layout {layout!r}, "
            f"found {arr.shape}",
            file=label,
        )
    n = arr.shape[0]
    if n < 2:
        raise ImportFormatError(f"expected at least 2 frames, found {n}", file=label)
    if np.isinf(arr).any():
        f = int(np.argmax(np.isinf(arr).any(axis=(1, 2))))
        raise ImportFormatError(f"infinite value in frame {f}", file=label)
    nan = np.isnan(arr)
    partial = nan.any(axis=2) & ~nan.all(axis=2)
    if partial.any():
        f, j = (int(v) for v in np.argwhere(partial)[0])
        raise ImportFormatError(
            f"frame {f}, joint {j}: only some of x, y, z are given ({int(partial.sum())} such "
            "joints): a corrupt block, not a missing keypoint",
            file=label,
        )
    if layout == "openxr":
        arr = arr[:, list(OPENXR_TO_MEDIAPIPE)]
        nan = np.isnan(arr)
    complete = ~nan.any(axis=(1, 2))
    if complete.sum() < 2:
        raise ImportFormatError(
            f"only {int(complete.sum())} of {n} frames have all 21 keypoints (NaN blocks cover "
            "the rest); at least 2 complete frames are needed",
            file=label,
        )
    kp = to_world(arr, units, up)
    if t is None:
        if fps is None:
            raise ImportFormatError(
                "no time column: give the frame rate (--fps)", file=label, key="fps"
            )
        if not (np.isfinite(fps) and fps > 0):
            raise ImportFormatError(f"frame rate must be > 0 Hz, found {fps!r}", key="fps")
        t = np.arange(n) / float(fps)
    elif not np.all(np.diff(t) > 0):
        r = int(np.argmax(np.diff(t) <= 0)) + 1
        raise ImportFormatError(f"times must increase strictly at frame {r}", file=label)
    return t, kp


def import_keypoint_array(
    src: str | os.PathLike,
    out: str | os.PathLike,
    *,
    fps: float | None = None,
    layout: str = "mediapipe",
    units: str = "m",
    up: str = "z",
    wrist_local: bool = False,
    hand: str = "right",
    subject: dict | None = None,
    overwrite: bool = False,
) -> ImportResult:
    """Import a keypoint array as a keypoint bundle.

    Parameters
    ----------
    src : path-like
        ``.npy`` or ``.csv``.
    out : path-like
        The bundle folder to create.
    fps, layout, units, up
        See :func:`read_keypoint_array`.
    wrist_local : bool
        The keypoints have no global motion: written with ``[keypoints] frame = "wrist"``.
    hand : {"right", "left"}
    subject : dict, optional
        ``hand_length``, ``hand_breadth`` (m).
    overwrite : bool

    Returns
    -------
    ImportResult
    """
    from grasptrace.writer import KeypointStream

    src = check_source(src, "keypoint array")
    t, kp = read_keypoint_array(src, layout=layout, fps=fps, units=units, up=up)
    if hand not in ("right", "left"):
        raise ImportFormatError(f"hand must be 'right' or 'left', found {hand!r}", key="hand")
    missing = np.isnan(kp[:, :, 0])
    warnings = []
    if missing.any():
        warnings.append(
            f"{int(missing.all(axis=1).sum())} frames without any keypoint and "
            f"{int(missing.sum())} missing keypoint samples in all, written as empty fields"
        )
    frame = "wrist" if wrist_local else "world"
    description = (
        f"imported from {src.name} ({layout} keypoint array, {len(t)} frames"
        + (f" at {fps:g} fps" if fps else "")
        + ")"
        + ("; wrist-local: the hand's global motion was removed" if wrist_local else "")
    )
    source = source_table(
        "grasptrace.importers.arrays",
        f"keypoints-{src.suffix.lstrip('.').lower()}",
        src,
        {"layout": layout, "units": units, "up": up, "keypoint_frame": frame}
        | ({"fps": float(fps)} if fps else {}),
    )
    bundle = write_bundle(
        out,
        frame=frame,
        overwrite=overwrite,
        hand=hand,
        description=description,
        subject=subject,
        keypoints=KeypointStream(t, kp, "m"),
        source=source,
    )
    return ImportResult(bundle, int(len(t)), float(t[-1] - t[0]), tuple(warnings))


def export_keypoint_array(
    keypoints_W: np.ndarray,
    path: str | os.PathLike,
    *,
    t: np.ndarray | None = None,
    layout: str = "mediapipe",
    units: str = "m",
    up: str = "z",
) -> pathlib.Path:
    """Write keypoints as a ``.npy`` (n, J, 3) or ``.csv`` (``t`` and 3 J columns) array.

    Parameters
    ----------
    keypoints_W : (n, 21, 3) float
        Metres, world frame; NaN where missing.
    path : path-like
        Ending ``.npy`` or ``.csv``.
    t : (n,) float, optional
        Times, s: written as the first CSV column (a ``.npy`` holds no times).
    layout : {"mediapipe", "openxr"}
        For ``"openxr"`` the palm and the finger metacarpal-base joints, which the 21
        keypoints do not have, are NaN.
    units, up
        Of the file (see :func:`read_keypoint_array`).

    Returns
    -------
    pathlib.Path
    """
    kp = np.asarray(keypoints_W, dtype=float)
    if kp.ndim != 3 or kp.shape[1:] != (21, 3):
        raise GrasptraceError(f"keypoints must have shape (n, 21, 3), found {kp.shape}")
    J = _joints(layout)
    unit_scale(units)
    data = from_world(kp, units, up)
    if layout == "openxr":
        full = np.full((kp.shape[0], J, 3), np.nan)
        full[:, list(OPENXR_TO_MEDIAPIPE)] = data
        data = full
    path = pathlib.Path(path)
    if path.suffix.lower() == ".npy":
        np.save(path, data)
        return path
    if path.suffix.lower() != ".csv":
        raise GrasptraceError(f"export path must end in .npy or .csv, found {path.name!r}")
    flat = data.reshape(data.shape[0], -1)
    names = [f"j{j}_{a}" for j in range(J) for a in "xyz"]
    cols = [flat]
    if t is not None:
        t = np.asarray(t, dtype=float)
        if t.shape != (kp.shape[0],):
            raise GrasptraceError(f"t must have shape ({kp.shape[0]},), found {t.shape}")
        cols = [t[:, None], flat]
        names = ["t"] + names
    table = np.hstack(cols)
    cells = ["" if v != v else repr(v) for v in table.ravel().tolist()]
    w = table.shape[1]
    rows = [",".join(cells[i : i + w]) for i in range(0, len(cells), w)]
    path.write_text("\n".join([",".join(names), *rows]) + "\n", encoding="ascii")
    return path
