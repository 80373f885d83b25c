"""What the report shows, gathered from an analysis folder: no matplotlib or plotly here.

:func:`load_report_data` reads ``task.json``, ``profiles.csv`` and ``report_inputs.npz`` (what
the analysis kept for the report: the hand segments at each grasp frame, the repetition peaks
and intervals, the display spectrogram; written by :func:`write_report_inputs`), and reads the
recording task.json names only for the object meshes and the range images
(:func:`grasptrace.io.load_scene`: the hand streams are not parsed). Nothing here
re-runs the analysis: a folder without ``report_inputs.npz`` (written before it existed) gets a
report without the grasp views, with a note saying so.

The scenes (:class:`GraspScene`, :class:`ObjectScene`, :class:`Spectrogram`) and the mesh
helpers (:func:`capsule_mesh`, :func:`decimate_mesh`) are what :mod:`grasptrace.report.plots`
and :mod:`grasptrace.report.scene3d` draw; they import from here and never from the package or
:mod:`grasptrace.report.html` (no import cycle).

This module imports only numpy and the standard library at import time (the command line
imports the report package for every command).
"""

from __future__ import annotations

import io
import json
import math
import pathlib
from dataclasses import dataclass, field

import numpy as np

from grasptrace.errors import GrasptraceError

__all__ = [
    "ReportError",
    "GraspScene",
    "ObjectScene",
    "GripperView",
    "Spectrogram",
    "ReportData",
    "REPORT_INPUTS",
    "load_report_data",
    "read_profiles",
    "report_inputs",
    "write_report_inputs",
    "capsule_mesh",
    "decimate_mesh",
]

# [ours] sizes that keep a report folder small (plotly.min.js alone is ~4.8 MB)
MAX_RANGE_POINTS = 2500  # range points per image shown
MAX_MODEL_POINTS = 1000  # posed model points per pose shown
MAX_MESH_FACES = 1500  # object mesh faces drawn
RANGE_CROP_MARGIN = 0.06  # m around the object's bounding sphere


class ReportError(GrasptraceError):
    """A results folder cannot be reported on (no task.json, malformed profiles.csv, ...)."""


# --------------------------------------------------------------------------- data


@dataclass(frozen=True)
class GraspScene:
    """The hand and the object at one grasp frame (the paper's Fig. 6 and 10).

    Attributes
    ----------
    subtask : int
    time : float
        The grasp frame's time, s.
    object_name : str
    object_vertices_W : (v, 3) float
        Object mesh vertices at its pose before the task, world frame, m (decimated).
    object_faces : (f, 3) int
    hand_before : HandSegments
        The hand at the grasp frame as measured (n = 1), world frame.
    hand_after : HandSegments or None
        The hand after the Pass-2 re-orientation (n = 1); None when there was none.
    contact_segments : tuple of str
    contact_positions_W : (c, 3) float
        Contact points on the object, m (found on the re-oriented hand).
    contact_normals_W : (c, 3) float
        Unit outward object normals there.
    angle_deg : float or None
        Re-orientation angle, degrees.
    """

    subtask: int
    time: float
    object_name: str
    object_vertices_W: np.ndarray
    object_faces: np.ndarray
    hand_before: object
    hand_after: object | None
    contact_segments: tuple[str, ...]
    contact_positions_W: np.ndarray
    contact_normals_W: np.ndarray
    angle_deg: float | None


@dataclass(frozen=True)
class ObjectScene:
    """The object over the range points before and after the task (Fig. 4, 7, 8 and 11).

    Attributes
    ----------
    subtask : int
    object_name : str
    range_before_W, range_after_W : (m, 3) float or None
        Range points (subsampled, cropped around the object), world frame, m; None when the
        recording has no such range image.
    model_before_W, model_predicted_W, model_after_W : (k, 3) float or None
        The object model's surface points at its pose before the task, predicted after it
        (Pass 3) and refined after it by 3DTM; None where the pose is unknown.
    grippers : tuple of GripperView
        The robot grasps that could be made, on the object before the task.
    """

    subtask: int
    object_name: str
    range_before_W: np.ndarray | None
    range_after_W: np.ndarray | None
    model_before_W: np.ndarray | None
    model_predicted_W: np.ndarray | None
    model_after_W: np.ndarray | None
    grippers: tuple[GripperView, ...] = ()


# The six faces of a box whose corner j has signs (x, y, z) = bits (4, 2, 1) of j (robot.py's
# corner order): quads, and the same as 12 triangles.
BOX_FACES = np.array(
    [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
)
BOX_TRIANGLES = np.concatenate([BOX_FACES[:, [0, 1, 2]], BOX_FACES[:, [0, 2, 3]]])


@dataclass(frozen=True)
class GripperView:
    """A robot grasp (analysis.md §8) drawn on its object.

    Attributes
    ----------
    gripper : str
    boxes_W : (k, 8, 3) float
        Corners of the pads and the palm at the grasp, on the object before the task, m.
    labels : tuple of str
        ``pad_0`` ... ``palm``.
    opening_m : float
    force_closure : bool
    epsilon : float
    path_W : (m, 3) float or None
        The gripper's origin along the object's trajectory (the plan's transport), m.
    """

    gripper: str
    boxes_W: np.ndarray
    labels: tuple[str, ...]
    opening_m: float
    force_closure: bool
    epsilon: float
    path_W: np.ndarray | None = None


@dataclass(frozen=True)
class Spectrogram:
    """The spectrogram of the fingertip polygon area for display (Fig. 12 and 13).

    Attributes
    ----------
    times : (m,) float
        Window centres, s (every frame of the recording, or of its block means on long ones,
        at most DISPLAY_MAX_COLUMNS of them; the magnitude at a frame does not depend on
        which phase it is analysed in).
    freqs : (k,) float
        Hz.
    magnitude : (k, m) float
        m².
    peak_times, peak_freqs, peak_magnitudes : (p,) float
        The significant peaks of the manipulation phases (s, Hz, m²).
    intervals : tuple of (start, end, frequency_hz, cycles)
        The repetitive intervals, s, Hz, cycles.
    window_s : float
    """

    times: np.ndarray
    freqs: np.ndarray
    magnitude: np.ndarray
    peak_times: np.ndarray
    peak_freqs: np.ndarray
    peak_magnitudes: np.ndarray
    intervals: tuple[tuple[float, float, float, float], ...]
    window_s: float


@dataclass(frozen=True)
class ReportData:
    """Everything a report shows, gathered from a results folder (and its recording).

    Attributes
    ----------
    out_dir : pathlib.Path
    task : dict
        The task.json document.
    t : (n,) float
        The profiles' timeline, s.
    area : (n,) float
        Fingertip polygon area, m².
    speed : (n,) float or None
        Hand speed, m/s (None for wrist-local keypoints; NaN where missing).
    sweep_rate : (n,) float or None
        Volume sweep rate, m³/s.
    phase : (n,) str
        Phase of each frame ("pregrasp", "manipulation", "depart" or "").
    spectrogram : Spectrogram or None
    grasps : tuple of GraspScene
    objects : tuple of ObjectScene
    notes : tuple of str
        Why parts of the report are missing (recording not found, window too long, ...).
    """

    out_dir: pathlib.Path
    task: dict
    t: np.ndarray
    area: np.ndarray
    speed: np.ndarray | None
    sweep_rate: np.ndarray | None
    phase: np.ndarray
    spectrogram: Spectrogram | None
    grasps: tuple[GraspScene, ...]
    objects: tuple[ObjectScene, ...]
    notes: tuple[str, ...] = field(default=())


def _read_task(out_dir: pathlib.Path) -> dict:
    path = out_dir / "task.json"
    try:
        task = json.loads(path.read_text())
    except FileNotFoundError:
        raise ReportError(f"{path}: not found (is {out_dir} an analysis output folder?)") from None
    except OSError as exc:
        raise ReportError(f"{path}: cannot read: {exc.strerror}") from None
    except json.JSONDecodeError as exc:
        raise ReportError(f"{path}: not valid JSON: {exc}") from None
    if not isinstance(task, dict) or not isinstance(task.get("subtasks"), list):
        raise ReportError(f"{path}: expected a grasptrace-task/1 document with 'subtasks'")
    return task


PROFILE_COLUMNS = ("t", "area_m2", "speed_m_s", "sweep_rate_m3_s", "phase")


def read_profiles(path: pathlib.Path) -> tuple[np.ndarray, ...]:
    """Read ``profiles.csv``.

    Returns
    -------
    t, area, speed, sweep_rate : (n,) float
        s, m², m/s, m³/s; NaN where a field is empty. ``speed`` and ``sweep_rate`` are None
        when the column is empty throughout.
    phase : (n,) str

    Raises
    ------
    ReportError
        Naming the file and line of a malformed row.
    """
    try:
        lines = path.read_text().splitlines()
    except FileNotFoundError:
        raise ReportError(f"{path}: not found") from None
    except OSError as exc:
        raise ReportError(f"{path}: cannot read: {exc.strerror}") from None
    if not lines or tuple(lines[0].strip().split(",")) != PROFILE_COLUMNS:
        raise ReportError(f"{path}: line 1: expected the header {','.join(PROFILE_COLUMNS)}")
    parsed = _profiles_fast(lines[1:])
    values, phase = parsed if parsed is not None else _profiles_by_row(path, lines)
    t, area, speed, sweep = values.T
    if not np.isfinite(t).all() or np.any(np.diff(t) <= 0):
        raise ReportError(f"{path}: 't' must be finite and increasing")
    speed = None if np.isnan(speed).all() else speed
    sweep = None if np.isnan(sweep).all() else sweep
    return t, area, speed, sweep, phase


def _profiles_fast(body: list[str]) -> tuple[np.ndarray, np.ndarray] | None:
    """The rows' numbers (n, 4) and phases (n,) by numpy's C reader, or None when a row is not
    plain (then :func:`_profiles_by_row` finds and names it). A two-hour profiles.csv has
    ~900,000 rows: row by row in Python took 11 s and 800 MB."""
    from grasptrace.csvio import _fill_empty  # the recording tables' own: "" becomes nan

    rows = [ln for ln in body if ln.strip()]
    text = "\n".join(rows)
    if len(rows) < 2 or text.count(",") != (len(PROFILE_COLUMNS) - 1) * len(rows):
        return None
    try:
        values = np.loadtxt(io.BytesIO(_fill_empty(text.encode())), delimiter=",",
                            usecols=(0, 1, 2, 3), dtype=float, ndmin=2, comments=None)  # fmt: skip
    except ValueError:
        return None
    phase = np.array([ln[ln.rfind(",") + 1 :] for ln in rows])
    return (values, phase) if len(values) == len(rows) else None


def _profiles_by_row(path: pathlib.Path, lines: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """The rows' numbers (n, 4) and phases (n,), row by row; raises ReportError naming the
    first malformed row."""
    numbers = [k + 1 for k, ln in enumerate(lines) if k and ln.strip()]  # 1-based, blanks skipped
    rows = [lines[k - 1].split(",") for k in numbers]
    bad = [i for i, r in enumerate(rows) if len(r) != len(PROFILE_COLUMNS)]
    if bad:
        raise ReportError(
            f"{path}: line {numbers[bad[0]]}: expected {len(PROFILE_COLUMNS)} fields,"
            f" found {len(rows[bad[0]])}"
        )
    if len(rows) < 2:
        raise ReportError(f"{path}: expected at least 2 rows of profiles, found {len(rows)}")
    cells = np.array(rows, dtype=object)
    numeric = np.where(cells[:, :4] == "", "nan", cells[:, :4]).astype(str)
    try:
        values = numeric.astype(float)
    except ValueError:
        col = next(j for j in range(4) if not _all_float(numeric[:, j]))
        row = next(i for i in range(len(rows)) if not _all_float(numeric[i : i + 1, col]))
        raise ReportError(
            f"{path}: line {numbers[row]}: '{PROFILE_COLUMNS[col]}': expected a number,"
            f" found {rows[row][col]!r}"
        ) from None
    return values, cells[:, 4].astype(str)


def _all_float(a: np.ndarray) -> bool:
    try:
        a.astype(float)
    except ValueError:
        return False
    return True


def _subsample(points: np.ndarray, k: int, seed: int = 0) -> np.ndarray:
    """At most k of the points, chosen at random (fixed seed), in their original order."""
    if len(points) <= k:
        return points
    idx = np.random.default_rng(seed).choice(len(points), k, replace=False)
    return points[np.sort(idx)]


def _matrix(value) -> np.ndarray | None:
    if value is None:
        return None
    T = np.asarray(value, dtype=float)
    return T if T.shape == (4, 4) and np.isfinite(T).all() else None


def capsule_mesh(
    a: np.ndarray, b: np.ndarray, radius: np.ndarray, n_around: int = 12, n_cap: int = 3
) -> tuple[np.ndarray, np.ndarray]:
    """Triangle meshes of capsules (a tube with hemispherical caps around each bone).

    Parameters
    ----------
    a, b : (c, 3) float
        Bone end points, m (rows with NaN are skipped).
    radius : (c,) float
        m.
    n_around : int
        Vertices around each ring.
    n_cap : int
        Rings in each hemispherical cap (besides the equator).

    Returns
    -------
    vertices : (v, 3) float
    faces : (f, 3) int
    """
    a = np.asarray(a, dtype=float).reshape(-1, 3)
    b = np.asarray(b, dtype=float).reshape(-1, 3)
    r = np.broadcast_to(np.asarray(radius, dtype=float), (a.shape[0],))
    ok = np.isfinite(a).all(axis=1) & np.isfinite(b).all(axis=1) & np.isfinite(r)
    a, b, r = a[ok], b[ok], r[ok]
    c = a.shape[0]
    if c == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=int)
    axis = b - a
    length = np.linalg.norm(axis, axis=1, keepdims=True)
    u = np.where(length > 1e-12, axis / np.maximum(length, 1e-12), [0.0, 0.0, 1.0])
    # A vector not parallel to u, then an orthonormal pair (v1, v2) across the bone.
    e = np.eye(3)[np.argmin(np.abs(u), axis=1)]
    v1 = np.cross(u, e)
    v1 /= np.linalg.norm(v1, axis=1, keepdims=True)
    v2 = np.cross(u, v1)
    # Latitudes: cap at a (from its pole to the equator), then cap at b.
    lat = np.linspace(-0.5 * np.pi, 0.0, n_cap + 1)
    lats = np.concatenate([lat, -lat[::-1]])  # (R,)
    at_b = np.arange(lats.size) > n_cap  # ring centred on b
    theta = np.linspace(0.0, 2.0 * np.pi, n_around, endpoint=False)
    ring = np.cos(theta)[:, None, None] * v1 + np.sin(theta)[:, None, None] * v2  # (K, c, 3)
    centre = np.where(at_b[:, None, None], b[None], a[None])  # (R, c, 3)
    along = (r[None, :] * np.sin(lats)[:, None])[..., None] * u[None]  # (R, c, 3)
    across = r[None, :, None] * np.cos(lats)[:, None, None]  # (R, c, 1)
    verts = (centre + along)[:, None] + across[:, None] * ring[None]  # (R, K, c, 3)
    verts = verts.transpose(2, 0, 1, 3)  # (c, R, K, 3)
    R, K = lats.size, n_around
    i = np.arange(R - 1)[:, None]
    j = np.arange(K)[None, :]
    jn = (j + 1) % K
    p00, p01 = i * K + j, i * K + jn
    p10, p11 = (i + 1) * K + j, (i + 1) * K + jn
    tri = np.concatenate(
        [np.stack([p00, p10, p11], -1).reshape(-1, 3), np.stack([p00, p11, p01], -1).reshape(-1, 3)]
    )
    faces = (tri[None] + (np.arange(c) * R * K)[:, None, None]).reshape(-1, 3)
    return verts.reshape(-1, 3), faces


def decimate_mesh(
    vertices: np.ndarray, faces: np.ndarray, max_faces: int
) -> tuple[np.ndarray, np.ndarray]:
    """A coarser mesh by vertex clustering, with at most ``max_faces`` faces (for drawing only).

    Parameters
    ----------
    vertices : (v, 3) float
    faces : (f, 3) int
    max_faces : int

    Returns
    -------
    vertices : (v', 3) float
        Cluster means.
    faces : (f', 3) int
        Non-degenerate, distinct faces.
    """
    vertices = np.asarray(vertices, dtype=float)
    faces = np.asarray(faces, dtype=int)
    if len(faces) <= max_faces:
        return vertices, faces
    diag = float(np.linalg.norm(np.ptp(vertices, axis=0)))
    cell = diag / 100.0
    lo = vertices.min(axis=0)
    for _ in range(40):
        keys = np.floor((vertices - lo) / cell).astype(np.int64)
        _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
        inverse = inverse.reshape(-1)
        f = inverse[faces]
        f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
        _, first = np.unique(np.sort(f, axis=1), axis=0, return_index=True)
        f = f[np.sort(first)]
        if len(f) <= max_faces:
            v = np.zeros((counts.size, 3))
            np.add.at(v, inverse, vertices)
            return v / counts[:, None], f
        cell *= 1.25
    return vertices, faces[:: int(math.ceil(len(faces) / max_faces))]


def _resolve_recording(task: dict, out_dir: pathlib.Path) -> pathlib.Path | None:
    rec = task.get("recording")
    if not isinstance(rec, str) or not rec:
        return None
    p = pathlib.Path(rec)
    for cand in (p, out_dir / p, out_dir.parent / p) if not p.is_absolute() else (p,):
        if (cand / "recording.toml").is_file():
            return cand
    return None


DISPLAY_MAX_FRAMES = 30_000  # [ours] longer timelines get a decimated display spectrogram


def _spectrogram(t, area, task, analysis, notes: list[str]) -> Spectrogram | None:
    """The display spectrogram over the whole timeline, with the phases' peaks and intervals.

    With the in-memory analysis, its configuration and its repetition result are used (task is
    not read); without it (a folder written before report_inputs.npz), the configuration in
    task.json and a repetition analysis of the manipulation phases of the written profiles.
    """
    from grasptrace.repetition import RepetitionConfig, detect_repetition

    if analysis is not None:
        cfg = analysis.config.repetition
    else:
        # (RepetitionConfig alone, not grasptrace.config: that imports every pass, ~0.5 s)
        table = (task.get("parameters") or {}).get("repetition") or {}
        try:
            cfg = RepetitionConfig(**table)
        except (TypeError, GrasptraceError) as exc:
            notes.append(f"task.json parameters.repetition unusable ({exc}); the defaults are used")
            cfg = RepetitionConfig()
    if not np.isfinite(area).all():
        notes.append("the fingertip area has missing values: no spectrogram")
        return None
    if t[-1] - t[0] < cfg.window_s:
        notes.append(
            f"the recording ({t[-1] - t[0]:.1f} s) is shorter than the {cfg.window_s} s"
            " spectrogram window: no spectrogram"
        )
        return None
    try:
        td, ad = t, area
        rate = (t.size - 1) / (t[-1] - t[0])
        factor = int(rate // (4.0 * cfg.max_frequency_hz))
        if t.size > DISPLAY_MAX_FRAMES and factor > 1:
            # [ours] a long recording's display spectrogram at a reduced rate (block means,
            # still 4x the highest frequency analysed): hop-1 transforms at the full rate
            # would take minutes. The peaks and intervals shown are the analysis' own.
            m = (t.size // factor) * factor
            td = t[:m].reshape(-1, factor).mean(axis=1)
            ad = area[:m].reshape(-1, factor).mean(axis=1)
            notes.append(
                f"the spectrogram is displayed at {rate / factor:.1f} Hz (block means of"
                f" {factor} frames) to keep the report fast; the analysis used {rate:.1f} Hz"
            )
        full = detect_repetition(td, ad, [(td[0], td[-1])], cfg)
        if analysis is not None:
            rep = analysis.repetition  # the analysis's own peaks and intervals (or none)
        else:
            phases = [
                st["phases"]["manipulation"]
                for st in task["subtasks"]
                if (st.get("phases") or {}).get("manipulation") is not None
            ]
            rep = detect_repetition(t, area, phases, cfg) if phases else None
    except GrasptraceError as exc:
        notes.append(f"no spectrogram: {exc}")
        return None
    if rep is None:
        pt = pf = pm = np.zeros(0)
        intervals: tuple = ()
    else:
        pt, pf, pm = rep.peak_times, rep.peak_freqs, rep.peak_magnitudes
        intervals = tuple((iv.start, iv.end, iv.frequency_hz, iv.cycles) for iv in rep.intervals)
    return Spectrogram(full.times, full.freqs, full.magnitude, pt, pf, pm, intervals, cfg.window_s)


REPORT_INPUTS = "report_inputs.npz"
"""File of an analysis folder holding what the report needs beyond task.json and the CSVs."""

INPUTS_FORMAT = "grasptrace-report-inputs/1"
# [ours] display spectrogram columns kept in report_inputs.npz: the figures draw at most 1500
# (top view) and 400 (3D views), so more would only make the file bigger.
DISPLAY_MAX_COLUMNS = 3000
# The HandSegments arrays kept per grasp frame (radius and palm half-thickness once).
_HAND_ARRAYS = ("a", "b", "palm", "valid", "pad", "lateral")


def report_inputs(analysis) -> dict[str, np.ndarray]:
    """What the report needs from an in-memory analysis, as named arrays (:data:`REPORT_INPUTS`).

    Parameters
    ----------
    analysis : grasptrace.pipeline.Analysis

    Returns
    -------
    dict of str to ndarray
        ``format``; ``notes`` (s,) str; per subtask ``subtask_index``, ``grasp_frame``,
        ``grasp_frame_time`` (s,) and the hand segments at the grasp frame ``hand_a``,
        ``hand_b`` (s, 15, 3), ``hand_palm`` (s, 4, 3), ``hand_valid`` (s, 16),
        ``hand_pad``, ``hand_lateral`` (s, 15, 3), ``hand_radius`` (15,),
        ``hand_palm_half_thickness`` () (world frame, m); when there is a spectrogram,
        ``spec_times`` (m,) s, ``spec_freqs`` (k,) Hz, ``spec_magnitude`` (k, m) m² (float32),
        ``spec_window_s`` (), and the analysis's own ``spec_peak_times``, ``spec_peak_freqs``,
        ``spec_peak_magnitudes`` (p,) and ``spec_intervals`` (q, 4) (start s, end s, Hz,
        cycles).
    """
    notes: list[str] = []
    p = analysis.profiles
    spec = _spectrogram(p.t, p.area, None, analysis, notes)
    out: dict[str, np.ndarray] = {"format": np.array(INPUTS_FORMAT)}
    index = np.array([r.index for r in analysis.subtasks], dtype=np.int64)
    frames = np.array([r.grasp_frame for r in analysis.subtasks], dtype=np.int64)
    out["subtask_index"], out["grasp_frame"] = index, frames
    out["grasp_frame_time"] = np.asarray(analysis.track.t, dtype=float)[frames]
    if frames.size:
        # The grasp frames' segments only: every frame's would take gigabytes on long recordings.
        seg = analysis.track.segments_at(frames)
        for name in _HAND_ARRAYS:
            out[f"hand_{name}"] = np.asarray(getattr(seg, name))
        out["hand_radius"] = np.asarray(seg.radius, dtype=float)
        out["hand_palm_half_thickness"] = np.array(float(seg.palm_half_thickness))
    if spec is not None:
        hop = max(1, math.ceil(spec.times.size / DISPLAY_MAX_COLUMNS))
        if hop > 1:
            notes.append(
                f"the spectrogram's display keeps every {hop}th of its {spec.times.size} windows"
            )
        out["spec_times"] = spec.times[::hop]
        out["spec_freqs"] = spec.freqs
        out["spec_magnitude"] = np.ascontiguousarray(spec.magnitude[:, ::hop], dtype=np.float32)
        out["spec_window_s"] = np.array(float(spec.window_s))
        out["spec_peak_times"] = spec.peak_times
        out["spec_peak_freqs"] = spec.peak_freqs
        out["spec_peak_magnitudes"] = spec.peak_magnitudes
        out["spec_intervals"] = np.array(spec.intervals, dtype=float).reshape(-1, 4)
    out["notes"] = np.array(notes, dtype=str)
    return out


def write_report_inputs(analysis, folder: str | pathlib.Path) -> pathlib.Path:
    """Write ``folder/report_inputs.npz``: what :func:`report_inputs` gives, for the report.

    Called by the analysis (:func:`grasptrace.pipeline.analyze_to_folder`) so that a report
    made later from the folder alone needs neither the hand streams nor any pass re-run.

    Returns
    -------
    pathlib.Path
        The file written.
    """
    path = pathlib.Path(folder) / REPORT_INPUTS
    with open(path, "wb") as f:
        np.savez_compressed(f, **report_inputs(analysis))
    return path


def _read_inputs(path: pathlib.Path, notes: list[str]) -> dict[str, np.ndarray] | None:
    """The arrays of a report_inputs.npz, or None (with a note) when it cannot be used."""
    import zipfile

    try:
        with np.load(path, allow_pickle=False) as z:
            inputs = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        notes.append(f"{path.name} could not be read ({exc}): no grasp views")
        return None
    fmt = str(inputs.get("format", ""))
    if fmt != INPUTS_FORMAT:
        notes.append(f"{path.name}: expected the format {INPUTS_FORMAT!r}, found {fmt!r}:"
                     " no grasp views")  # fmt: skip
        return None
    s = inputs.get("subtask_index", np.zeros(0)).shape
    shapes = {"grasp_frame": s, "grasp_frame_time": s}
    if s[0]:
        shapes |= {"hand_a": s + (15, 3), "hand_b": s + (15, 3), "hand_palm": s + (4, 3),
                   "hand_valid": s + (16,), "hand_pad": s + (15, 3), "hand_lateral": s + (15, 3),
                   "hand_radius": (15,), "hand_palm_half_thickness": ()}  # fmt: skip
    bad = [k for k, shape in shapes.items() if k not in inputs or inputs[k].shape != shape]
    if len(s) != 1 or bad:
        notes.append(f"{path.name}: missing or malformed arrays {', '.join(bad) or 'subtask_index'}"
                     ": no grasp views")  # fmt: skip
        return None
    return inputs


def _spectrogram_from_inputs(inputs: dict[str, np.ndarray]) -> Spectrogram | None:
    if "spec_times" not in inputs:
        return None
    return Spectrogram(
        times=inputs["spec_times"],
        freqs=inputs["spec_freqs"],
        magnitude=inputs["spec_magnitude"],
        peak_times=inputs["spec_peak_times"],
        peak_freqs=inputs["spec_peak_freqs"],
        peak_magnitudes=inputs["spec_peak_magnitudes"],
        intervals=tuple(tuple(float(x) for x in row) for row in inputs["spec_intervals"]),
        window_s=float(inputs["spec_window_s"]),
    )


def _hands(inputs: dict[str, np.ndarray]) -> dict[int, tuple[float, object]]:
    """Subtask index -> (grasp frame time, HandSegments at the grasp frame, n = 1)."""
    from grasptrace.hand import HandSegments

    out = {}
    for j, i in enumerate(inputs["subtask_index"].tolist()):
        seg = HandSegments(
            radius=inputs["hand_radius"],
            palm_half_thickness=float(inputs["hand_palm_half_thickness"]),
            **{name: inputs[f"hand_{name}"][j : j + 1] for name in _HAND_ARRAYS},
        )
        out[int(i)] = (float(inputs["grasp_frame_time"][j]), seg)
    return out


def load_report_data(out_dir: str | pathlib.Path, analysis=None) -> ReportData:
    """Gather what the report shows from a results folder (and the recording it names).

    Parameters
    ----------
    out_dir : path-like
        A folder written by ``grasptrace analyze`` (task.json, profiles.csv,
        report_inputs.npz).
    analysis : grasptrace.pipeline.Analysis, optional
        The in-memory analysis: then nothing is re-read from the recording (and the report
        inputs are taken from it when the folder has none yet).

    Returns
    -------
    ReportData

    Raises
    ------
    ReportError
        If task.json or profiles.csv is missing or malformed. A missing recording only drops
        the 3D scenes, a missing or unusable report_inputs.npz the grasp views (with a note).
    """
    out_dir = pathlib.Path(out_dir)
    if (out_dir / "task.json").is_file() or analysis is None:
        task = _read_task(out_dir)
    else:
        from grasptrace.task import task_document

        task = task_document(analysis)
    notes: list[str] = []
    if analysis is not None:
        from grasptrace.task import phase_labels

        p = analysis.profiles
        t, area, speed, sweep = p.t, p.area, p.speed, p.sweep_rate
        phase = phase_labels(analysis).astype(str)
    else:
        t, area, speed, sweep, phase = read_profiles(out_dir / "profiles.csv")

    inputs_path = out_dir / REPORT_INPUTS
    if inputs_path.is_file():
        inputs = _read_inputs(inputs_path, notes)
    elif analysis is not None:
        inputs = report_inputs(analysis)
    else:
        inputs = None
        notes.append(
            f"{REPORT_INPUTS} was not found (a folder written before grasptrace kept it, or by"
            " hand): no grasp views, and the spectrogram was recomputed from profiles.csv;"
            " `grasptrace analyze` the recording again for the full report"
        )
    if inputs is not None:
        notes += [str(n) for n in inputs["notes"]]
        spec = _spectrogram_from_inputs(inputs)
        hands = _hands(inputs)
    else:
        # [ours] an old folder: the display spectrogram from the written profiles (1-D, cheap;
        # its peaks and intervals are recomputed the analysis's way) rather than none.
        spec = _spectrogram(t, area, task, None, notes)
        hands = {}

    recording = None
    if analysis is not None:
        recording = analysis.recording
    else:
        path = _resolve_recording(task, out_dir)
        if path is None:
            notes.append(
                f"the recording {task.get('recording')!r} named in task.json was not found:"
                " no grasp or object views"
            )
        else:
            from grasptrace.io import load_scene

            try:
                recording = load_scene(path)  # the meshes and range images, not the hand
            except GrasptraceError as exc:
                notes.append(f"the recording {path} could not be read ({exc}): no 3D views")
                recording = None
    grasps: list[GraspScene] = []
    objects: list[ObjectScene] = []
    if recording is not None:
        for st in task["subtasks"]:
            try:
                traj = _trajectory(out_dir, st, notes)
                g, o = _scenes(st, recording, hands.get(st.get("index")), notes, traj)
            except (KeyError, TypeError, ValueError, IndexError) as exc:
                notes.append(
                    f"subtask {st.get('index')}: malformed grasp or object block in task.json"
                    f" ({type(exc).__name__}: {exc}): no 3D views"
                )
                continue
            if g is not None:
                grasps.append(g)
            if o is not None:
                objects.append(o)
    return ReportData(
        out_dir=out_dir,
        task=task,
        t=t,
        area=area,
        speed=speed,
        sweep_rate=sweep,
        phase=phase,
        spectrogram=spec,
        grasps=tuple(grasps),
        objects=tuple(objects),
        notes=tuple(notes),
    )


def _trajectory(out_dir: pathlib.Path, st: dict, notes: list[str]) -> np.ndarray | None:
    """(m, 4, 4) float: the object's trajectory from its CSV in the folder, or None."""
    name = (st.get("motion") or {}).get("trajectory_file")
    if not name or not (out_dir / name).is_file():
        return None
    from grasptrace.transforms import transform_from_pos_quat_wxyz

    try:
        rows = np.loadtxt(out_dir / name, delimiter=",", skiprows=1, ndmin=2)
        T = transform_from_pos_quat_wxyz(rows[:, 1:4], rows[:, 4:8])
    except (OSError, ValueError, IndexError) as exc:
        notes.append(f"{name}: unreadable ({exc}): no gripper path drawn")
        return None
    return T if np.isfinite(T).all() else None


def _gripper_views(st: dict, T_before: np.ndarray, trajectory) -> tuple[GripperView, ...]:
    """The made robot grasps of a task.json subtask, posed on the object before the task."""
    from grasptrace.robot import GRIPPERS, gripper_box_corners
    from grasptrace.transforms import apply_transform

    views = []
    for g in st.get("robot_grasps") or []:
        T_OG = _matrix(g.get("T_object_gripper"))
        if not g.get("made") or T_OG is None or g.get("gripper") not in GRIPPERS:
            continue
        corners, labels = gripper_box_corners(g["gripper"], float(g["opening_m"]), T_OG)
        path = None if trajectory is None else (trajectory @ T_OG)[:, :3, 3]
        views.append(
            GripperView(
                gripper=g["gripper"],
                boxes_W=apply_transform(T_before, corners.reshape(-1, 3)).reshape(-1, 8, 3),
                labels=tuple(labels),
                opening_m=float(g["opening_m"]),
                force_closure=bool(g.get("force_closure")),
                epsilon=float(g.get("epsilon") or 0.0),
                path_W=path,
            )
        )
    return tuple(views)


def _scenes(st: dict, recording, hand, notes: list[str], trajectory=None):
    """The grasp and object scenes of one subtask (either may be None).

    ``hand`` is (grasp frame time, HandSegments at the grasp frame) from the report inputs, or
    None when they are missing (no grasp scene then); ``trajectory`` (m, 4, 4) the object's
    poses during manipulation, for the robot gripper's path.
    """
    from grasptrace.surface import crop_near, oriented_points_from_mesh
    from grasptrace.transforms import apply_transform

    i = st.get("index")
    obj = st.get("object") or {}
    name = obj.get("name")
    T_before = _matrix(obj.get("T_world_object_before"))
    if name is None or T_before is None:
        return None, None
    info = next((o for o in recording.objects if o.name == name), None)
    if info is None:
        notes.append(f"subtask {i}: the recording has no object {name!r}: no 3D views")
        return None, None
    grasp = st.get("grasp") or {}
    gscene = None
    if hand is not None and grasp.get("id") not in (None, "none"):
        time, before = hand
        reo = grasp.get("reorientation") or {}
        T_corr = _matrix(reo.get("T_world_correction"))
        after = before.transformed(T_corr) if T_corr is not None else None
        verts, faces = decimate_mesh(info.mesh.vertices, info.mesh.faces, MAX_MESH_FACES)
        contacts = grasp.get("contacts") or []
        pos = np.array([c["position"] for c in contacts], dtype=float).reshape(-1, 3)
        nrm = np.array([c["normal"] for c in contacts], dtype=float).reshape(-1, 3)
        gscene = GraspScene(
            subtask=i,
            time=time,
            object_name=name,
            object_vertices_W=apply_transform(T_before, verts),
            object_faces=faces,
            hand_before=before,
            hand_after=after,
            contact_segments=tuple(str(c["segment"]) for c in contacts),
            contact_positions_W=pos,
            contact_normals_W=nrm,
            angle_deg=reo.get("angle_deg"),
        )
    model = _subsample(oriented_points_from_mesh(info.mesh).points, MAX_MODEL_POINTS)
    radius = float(np.linalg.norm(model, axis=1).max()) + RANGE_CROP_MARGIN
    T_pred = _matrix(obj.get("T_world_object_after_predicted"))
    T_after = _matrix(obj.get("T_world_object_after")) if obj.get("after_refined") else None

    def posed(T):
        return None if T is None else apply_transform(T, model)

    def points(role, poses):
        img = recording.range_image(role)
        poses = [T for T in poses if T is not None]
        if img is None or not poses:
            return None
        centres = np.array([T[:3, 3] for T in poses])
        return _subsample(crop_near(img.points_W, centres, radius), MAX_RANGE_POINTS, seed=1)

    oscene = ObjectScene(
        subtask=i,
        object_name=name,
        range_before_W=points("before", [T_before]),
        # (no pose after the task: the 'after' image where the object was before it)
        range_after_W=points("after", [T_pred, T_after] if T_pred is not None else [T_before]),
        model_before_W=posed(T_before),
        model_predicted_W=posed(T_pred),
        model_after_W=posed(T_after),
        grippers=_gripper_views(st, T_before, trajectory),
    )
    return gscene, oscene
