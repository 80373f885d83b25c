"""The HTML report of an analysis: one self-contained folder that opens offline.

:func:`write_report` writes ``OUT/report.html`` and its figures into ``OUT/report_files/``:

1. the motion profiles (fingertip polygon area, hand speed, volume sweep rate) with the
   breakpoints and phases marked (the paper's Fig. 5 and 9);
2. the spectrogram of the fingertip polygon area, top and oblique views, with the significant
   peaks and the repetitive intervals (Fig. 12 and 13);
3. per subtask, the grasp: hand segments and object at the grasp frame before and after the
   Pass-2 re-orientation, with the contact web (Fig. 6 and 10), the taxonomy decision path and
   the virtual fingers;
4. per subtask, the object's pose before, predicted after and refined after over the range
   points (Fig. 4, 7, 8 and 11);
5. a summary table, the warnings and the provenance.

Static figures are PNGs made by :mod:`grasptrace.plots` (matplotlib); the 3D views are also
interactive (plotly, :mod:`grasptrace.scene3d`) with one shared ``plotly.min.js`` per folder.
Without plotly the report keeps its static figures and says so. :func:`write_index` writes an
index page over many result folders. Everything here only reads the recording and writes only
inside the folder given.

This module imports only numpy and the standard library at import time (the command line
imports it for every command); matplotlib, plotly and the analysis modules are imported when
a report is made.
"""

from __future__ import annotations

import argparse
import html
import importlib
import json
import math
import os
import pathlib
import shutil
import string
import sys
import tempfile
import time
from dataclasses import dataclass, field
from importlib import resources

import numpy as np

from grasptrace.errors import GrasptraceError

__all__ = [
    "ReportError",
    "ASSETS_DIR",
    "GraspScene",
    "ObjectScene",
    "Spectrogram",
    "ReportData",
    "load_report_data",
    "write_report",
    "write_index",
    "capsule_mesh",
    "decimate_mesh",
    "add_cli",
]

ASSETS_DIR = "report_files"
"""Sub-folder of the output folder holding the report's figures and ``plotly.min.js``."""

# [ours] sizes that keep a report folder small (plotly.min.js alone is ~4.8 MB)
MAX_RANGE_POINTS = 2500  # range points per image shown
MAX_MODEL_POINTS = 1000  # posed model points per pose shown
MAX_MESH_FACES = 1500  # object mesh faces drawn
RANGE_CROP_MARGIN = 0.06  # m around the object's bounding sphere
PHASES = ("pregrasp", "manipulation", "depart")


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
    """

    subtask: int
    object_name: str
    range_before_W: np.ndarray | None
    range_after_W: np.ndarray | None
    model_before_W: np.ndarray | None
    model_predicted_W: np.ndarray | None
    model_after_W: np.ndarray | None


@dataclass(frozen=True)
class Spectrogram:
    """The spectrogram of the fingertip polygon area for display (Fig. 12 and 13).

    Attributes
    ----------
    times : (m,) float
        Window centres, s (every frame of the recording; the magnitude at a frame does not
        depend on which phase it is analysed in).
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
    rows = [ln.split(",") for ln in lines[1:] if ln.strip()]
    bad = [i for i, r in enumerate(rows) if len(r) != len(PROFILE_COLUMNS)]
    if bad:
        raise ReportError(
            f"{path}: line {bad[0] + 2}: expected {len(PROFILE_COLUMNS)} fields,"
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
            f"{path}: line {row + 2}: '{PROFILE_COLUMNS[col]}': expected a number,"
            f" found {rows[row][col]!r}"
        ) from None
    t, area, speed, sweep = values.T
    if not np.isfinite(t).all() or np.any(np.diff(t) <= 0):
        raise ReportError(f"{path}: 't' must be finite and increasing")
    speed = None if np.isnan(speed).all() else speed
    sweep = None if np.isnan(sweep).all() else sweep
    return t, area, speed, sweep, cells[:, 4].astype(str)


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


def _crop(points: np.ndarray, centres: np.ndarray, radius: float) -> np.ndarray:
    """The points within ``radius`` (m) of any of the centres (c, 3)."""
    keep = np.zeros(len(points), dtype=bool)
    for c in centres:  # one or two centres; each test is vectorized over the points
        keep |= np.einsum("ij,ij->i", points - c, points - c) <= radius * radius
    return points[keep]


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
    """The display spectrogram over the whole timeline, with the phases' peaks and intervals."""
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
        if analysis is not None and analysis.repetition is not None:
            rep = analysis.repetition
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


def load_report_data(out_dir: str | pathlib.Path, analysis=None) -> ReportData:
    """Gather what the report shows from a results folder (and the recording it names).

    Parameters
    ----------
    out_dir : path-like
        A folder written by ``grasptrace analyze`` (task.json, profiles.csv).
    analysis : grasptrace.pipeline.Analysis, optional
        The in-memory analysis: then nothing is re-read from the recording.

    Returns
    -------
    ReportData

    Raises
    ------
    ReportError
        If task.json or profiles.csv is missing or malformed. A missing recording only drops
        the 3D scenes (with a note).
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
    spec = _spectrogram(t, area, task, analysis, notes)

    recording = track = None
    if analysis is not None:
        recording, track = analysis.recording, analysis.track
    else:
        path = _resolve_recording(task, out_dir)
        if path is None:
            notes.append(
                f"the recording {task.get('recording')!r} named in task.json was not found:"
                " no grasp or object views"
            )
        else:
            from grasptrace.io import load_recording
            from grasptrace.track import hand_track

            try:
                recording = load_recording(path)
                track = hand_track(recording)
            except GrasptraceError as exc:
                notes.append(f"the recording {path} could not be read ({exc}): no 3D views")
                recording = track = None
    grasps: list[GraspScene] = []
    objects: list[ObjectScene] = []
    if recording is not None:
        for st in task["subtasks"]:
            try:
                g, o = _scenes(st, recording, track, analysis, notes)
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


def _scenes(st: dict, recording, track, analysis, notes: list[str]):
    """The grasp and object scenes of one subtask (either may be None)."""
    from grasptrace.surface import oriented_points_from_mesh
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
    # The grasp frame: the analysis's own index, else the frame nearest grasp_frame_time.
    k = None
    if analysis is not None:
        r = next((r for r in analysis.subtasks if r.index == i), None)
        k = None if r is None else r.grasp_frame
    if k is None:
        gt = st.get("grasp_frame_time", st.get("grasp_time"))
        k = int(np.argmin(np.abs(track.t - float(gt)))) if gt is not None else None
    gscene = None
    if k is not None and grasp.get("id") not in (None, "none"):
        hand = track.segments.frame(k)
        reo = grasp.get("reorientation") or {}
        T_corr = _matrix(reo.get("T_world_correction"))
        after = hand.transformed(T_corr) if T_corr is not None else None
        verts, faces = decimate_mesh(info.mesh.vertices, info.mesh.faces, MAX_MESH_FACES)
        contacts = grasp.get("contacts") or []
        pos = np.array([c["position"] for c in contacts], dtype=float).reshape(-1, 3)
        nrm = np.array([c["normal"] for c in contacts], dtype=float).reshape(-1, 3)
        gscene = GraspScene(
            subtask=i,
            time=float(track.t[k]),
            object_name=name,
            object_vertices_W=apply_transform(T_before, verts),
            object_faces=faces,
            hand_before=hand,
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
        return _subsample(_crop(img.points_W, centres, radius), MAX_RANGE_POINTS, seed=1)

    oscene = ObjectScene(
        subtask=i,
        object_name=name,
        range_before_W=points("before", [T_before]),
        # (no pose after the task: the 'after' image where the object was before it)
        range_after_W=points("after", [T_pred, T_after] if T_pred is not None else [T_before]),
        model_before_W=posed(T_before),
        model_predicted_W=posed(T_pred),
        model_after_W=posed(T_after),
    )
    return gscene, oscene


# --------------------------------------------------------------------------- HTML

CAPTIONS = {
    "profiles": "Fingertip polygon area, hand speed and volume sweep rate; phases shaded, grasp"
    " (red) and release (blue) breakpoints dashed (cf. the paper's Fig. 5 and 9).",
    "spectrogram": "Short-time Fourier transform of the fingertip area (window {window:g} s):"
    " top view and oblique view; significant peaks in red, repetitive intervals hatched,"
    " manipulation phases between dotted lines (cf. Fig. 12 and 13).",
    "grasp": "Hand segments and object at the grasp frame, as measured and after the Pass-2"
    " re-orientation, with the contact web (points and normals; cf. Fig. 6 and 10).",
    "object": "Range points (grey) with the object model at its pose before the task (blue),"
    " predicted after it (orange) and refined by 3DTM (green) (cf. Fig. 4, 7, 8 and 11).",
}


def _template(name: str) -> str:
    return resources.files("grasptrace").joinpath("data", name).read_text(encoding="utf-8")


def _e(value) -> str:
    return html.escape(str(value), quote=True)


def _num(x, scale: float = 1.0, digits: int = 2, unit: str = "") -> str:
    if x is None or not isinstance(x, int | float) or not math.isfinite(x):
        return "–"
    text = f"{x * scale:.{digits}f}"
    return f"{text} {unit}" if unit else text


def _table(headers, rows, numeric: frozenset[int] = frozenset()) -> str:
    head = "".join(f"<th>{_e(h)}</th>" for h in headers)
    body = "".join(
        "<tr>"
        + "".join(
            f'<td class="num">{c}</td>' if j in numeric else f"<td>{c}</td>"
            for j, c in enumerate(row)
        )
        + "</tr>"
        for row in rows
    )
    return (
        f"<div class='scroll'><table><thead><tr>{head}</tr></thead><tbody>{body}</tbody>"
        "</table></div>"
    )


def _figure_html(src: str, alt: str, caption: str) -> str:
    return (
        f'<figure><img src="{_e(src)}" alt="{_e(alt)}" loading="lazy">'
        f"<figcaption>{caption}</figcaption></figure>"
    )


def _view(static: str | None, interactive: str | None, alt: str, caption: str) -> str:
    """An interactive view with its static image folded away, or the static image alone."""
    if interactive is None:
        return _figure_html(static, alt, caption) if static else ""
    fold = ""
    if static:
        fold = (
            f'<details><summary>static image</summary><img src="{_e(static)}" alt="{_e(alt)}"'
            ' loading="lazy" style="max-width:100%"></details>'
        )
    return (
        f'<figure><div class="plot3d">{interactive}</div><figcaption>{caption}'
        f" (drag to turn, scroll to zoom; legend entries toggle the parts)</figcaption>"
        f"{fold}</figure>"
    )


def _moved_cm(obj: dict) -> float | None:
    a, b = _matrix(obj.get("T_world_object_before")), _matrix(obj.get("T_world_object_after"))
    if a is None or b is None:
        return None
    return float(np.linalg.norm(b[:3, 3] - a[:3, 3]))


def _rotation_deg(A: np.ndarray | None, B: np.ndarray | None) -> float | None:
    if A is None or B is None:
        return None
    R = A[:3, :3].T @ B[:3, :3]
    return math.degrees(math.acos(float(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))))


def _duration(iv) -> float | None:
    if not iv or None in iv:
        return None
    return float(iv[1]) - float(iv[0])


def _summary_table(task: dict) -> str:
    rows = []
    for st in task["subtasks"]:
        obj = st.get("object") or {}
        g = st.get("grasp") or {}
        reo = g.get("reorientation") or {}
        ph = st.get("phases") or {}
        after = (
            "refined (3DTM)"
            if obj.get("after_refined")
            else ("predicted" if obj.get("T_world_object_after") else "–")
        )
        loc = obj.get("localization") or {}
        rep = "; ".join(
            f"{r['start']:.1f}–{r['end']:.1f} s, {r['frequency_hz']:.2f} Hz,"
            f" {r['cycles']:.1f} cycles"
            for r in st.get("repetitive") or []
        )
        rows.append(
            [
                str(st.get("index")),
                _num(st.get("grasp_time")),
                _num(st.get("release_time")),
                " / ".join(_num(_duration(ph.get(k)), digits=1) for k in PHASES),
                _e(obj.get("name") or "–"),
                f"<code>{_e(g.get('id', '–'))}</code> ({_e(g.get('class') or 'no class')})"
                f"<br>{_e(g.get('name', ''))}",
                _num(g.get("grasp_cohesive_index"), digits=3),
                _num(reo.get("angle_deg"), digits=1),
                str(len(g.get("contacts") or [])),
                _num(_moved_cm(obj), 100, 1),
                _e(after),
                _num(loc.get("rms"), 1000, 2),
                _e((st.get("motion") or {}).get("dominant") or "–"),
                _e(rep or "none"),
            ]
        )
    return _table(
        [
            "#",
            "grasp (s)",
            "release (s)",
            "pregrasp / manip. / depart (s)",
            "object",
            "grasp",
            "cohesive index",
            "re-orient. (°)",
            "contacts",
            "moved (cm)",
            "pose after",
            "3DTM rms (mm)",
            "motion",
            "repetitive",
        ],
        rows,
        numeric=frozenset({1, 2, 6, 7, 8, 9, 11}),
    )


def _grasp_text(g: dict) -> str:
    parts = []
    path = g.get("decision_path") or []
    if path:
        parts.append("<h3>Taxonomy decision path</h3><ol class='path'>")
        parts += [f"<li>{_e(step)}</li>" for step in path]
        parts.append(
            f"</ol><p>Result: <code>{_e(g.get('id'))}</code> — {_e(g.get('name', ''))}"
            f" ({_e(g.get('class') or 'no class')})</p>"
        )
        if "confidence" in g:  # margin to the next rule (taxonomy.GraspLabel.confidence)
            parts.append(
                f"<p>Confidence {float(g['confidence']):.2f}"
                f" ({_e(g.get('confidence_rule') or 'no decision near a threshold')})</p>"
            )
    vfs = g.get("virtual_fingers") or []
    if vfs:
        parts.append("<h3>Virtual fingers</h3><ul class='vf'>")
        for k, vf in enumerate(vfs):
            parts.append(
                f"<li>VF{k + 1}: {_e(', '.join(vf.get('members', [])))}"
                f" (cohesive index {_num(vf.get('cohesive_index'), digits=3)})</li>"
            )
        parts.append(
            f"</ul><p>Grasp cohesive index: {_num(g.get('grasp_cohesive_index'), digits=3)}"
            f"; N0 = {_e(g.get('n0', '–'))}, N1 = {_e(g.get('n1', '–'))}</p>"
        )
    reo = g.get("reorientation")
    if reo:
        axis = ", ".join(f"{v:.3f}" for v in reo.get("axis") or [])
        parts.append(
            "<h3>Re-orientation (Pass 2)</h3>"
            + _table(
                [
                    "axis",
                    "angle (°)",
                    "cost before → after",
                    "penetration before → after (mm)",
                    "feasible (bound, mm)",
                    "feasible candidates",
                ],
                [
                    [
                        f"({axis})",
                        _num(reo.get("angle_deg"), digits=2),
                        f"{_num(reo.get('cost_before'), digits=4)} → "
                        f"{_num(reo.get('cost_after'), digits=4)}",
                        f"{_num(reo.get('penetration_before'), 1000)} → "
                        f"{_num(reo.get('penetration_after'), 1000)}",
                        ("yes" if reo.get("feasible") else "no")
                        + (
                            f" ({_num(reo.get('penetration_bound'), 1000)})"
                            if reo.get("penetration_bound") is not None
                            else ""
                        ),
                        _e(reo.get("n_feasible", "–")),
                    ]
                ],
                numeric=frozenset({1, 5}),
            )
        )
    contacts = g.get("contacts") or []
    if contacts:
        rows = [
            [
                _e(c.get("segment")),
                _num(c.get("distance"), 1000, 2),
                ", ".join(_num(v, 100, 1) for v in c.get("position") or []),
                ", ".join(_num(v, 1, 2) for v in c.get("normal") or []),
            ]
            for c in contacts
        ]
        parts.append(
            f"<details><summary>contact web: {len(contacts)} contacts</summary>"
            + _table(
                ["segment", "surface distance (mm)", "position (cm)", "normal"],
                rows,
                numeric=frozenset({1}),
            )
            + "</details>"
        )
    for w in g.get("warnings") or []:
        parts.append(f"<p class='note'>⚠ {_e(w)}</p>")
    return "".join(parts)


def _object_text(obj: dict) -> str:
    poses = [
        ("before the task", _matrix(obj.get("T_world_object_before")), obj.get("localization")),
        ("after, predicted (Pass 3)", _matrix(obj.get("T_world_object_after_predicted")), None),
        (
            "after, refined (3DTM)",
            _matrix(obj.get("T_world_object_after")) if obj.get("after_refined") else None,
            obj.get("after_localization"),
        ),
    ]
    T0 = poses[0][1]
    rows = []
    for label, T, loc in poses:
        if T is None:
            rows.append([_e(label), "–", "–", "–", "–"])
            continue
        loc = loc or {}
        how = _e(loc.get("method", "3DTM" if loc else "–"))
        if loc:
            how += f", rms {_num(loc.get('rms'), 1000, 2, 'mm')}"
            how += ", converged" if loc.get("converged") else ", not converged"
        rows.append(
            [
                _e(label),
                ", ".join(_num(v, 100, 1) for v in T[:3, 3]),
                _num(None if T0 is None else float(np.linalg.norm(T[:3, 3] - T0[:3, 3])), 100, 1),
                _num(_rotation_deg(T0, T), digits=1),
                how,
            ]
        )
    table = _table(
        ["pose", "position (cm)", "moved (cm)", "turned (°)", "localization"],
        rows,
        numeric=frozenset({2, 3}),
    )
    err = obj.get("track_error")
    if err:
        table += (
            f"<p class='note'>against the recorded object track: median position error"
            f" {_num(err.get('median_position_error_m'), 1000, 1, 'mm')}, max"
            f" {_num(err.get('max_position_error_m'), 1000, 1, 'mm')} over"
            f" {_e(err.get('frames'))} frames</p>"
        )
    return table


def _provenance(task: dict) -> str:
    from grasptrace import __version__

    prov = task.get("provenance") or {}
    tl = task.get("timeline") or {}
    rows = [
        ["recording", f"<code>{_e(task.get('recording', '–'))}</code>"],
        ["description", _e(task.get("description") or "–")],
        ["hand", _e(task.get("hand", "–"))],
        ["hand source", _e(tl.get("hand_source", "–"))],
        [
            "timeline",
            f"{_num(tl.get('start'))}–{_num(tl.get('end'))} s, {_e(tl.get('frames', '–'))}"
            f" frames at {_num(tl.get('rate_hz'), digits=1)} Hz",
        ],
        ["analysed with", f"grasptrace {_e(prov.get('grasptrace_version', '–'))}"],
        ["report made with", f"grasptrace {_e(__version__)}"],
        ["format", _e(task.get("format", "–"))],
    ]
    out = [_table(["", ""], rows)]
    files = prov.get("files") or []
    if files:
        out.append(
            f"<details><summary>input files ({len(files)}, SHA-256)</summary>"
            + _table(
                ["file", "sha256"],
                [[_e(f.get("file")), f"<code>{_e(f.get('sha256'))}</code>"] for f in files],
            )
            + "</details>"
        )
    params = task.get("parameters") or {}
    if params:
        blocks = []
        for section, table in params.items():
            rows = [
                [f"<code>{_e(k)}</code>", f"<code>{_e(json.dumps(v))}</code>"]
                for k, v in (table or {}).items()
            ]
            blocks.append(f"<h3>[{_e(section)}]</h3>" + _table(["parameter", "value"], rows))
        out.append(
            f"<details><summary>parameters ({len(params)} sections)</summary>"
            + "".join(blocks)
            + "</details>"
        )
    timings = task.get("timings_s") or {}
    if timings:
        out.append(
            "<details><summary>analysis timings</summary>"
            + _table(
                ["pass", "s"],
                [[_e(k), _num(v, digits=3)] for k, v in timings.items()],
                numeric=frozenset({1}),
            )
            + "</details>"
        )
    return "".join(out)


def _page(title: str, subtitle: str, body: str, head: str = "") -> str:
    from grasptrace import __version__

    return string.Template(_template("report_page.html")).substitute(
        title=_e(title),
        subtitle=subtitle,
        body=body,
        head=head,
        style=_template("report_style.css"),
        version=_e(__version__),
    )


def _report_html(data: ReportData, figures: dict, views: dict, notes: list[str]) -> str:
    task = data.task
    a = ASSETS_DIR
    subtitle = (
        f"<code>{_e(task.get('recording', ''))}</code> · {_e(task.get('hand', ''))} hand · "
        f"{len(task['subtasks'])} subtask(s) · "
        f"{_num((task.get('timeline') or {}).get('end'), digits=1)} s"
    )
    body = []
    all_notes = list(data.notes) + notes
    if all_notes:
        body.append(
            "<section id='notes'><h2>About this report</h2><ul>"
            + "".join(f"<li>{_e(n)}</li>" for n in all_notes)
            + "</ul></section>"
        )
    body.append(
        "<section id='summary'><h2>Summary</h2>"
        + _summary_table(task)
        + "<p class='note'>Results: <a href='task.json'>task.json</a>, "
        "<a href='profiles.csv'>profiles.csv</a>"
        + "".join(
            f", <a href='{_e(m['trajectory_file'])}'>{_e(m['trajectory_file'])}</a>"
            for st in task["subtasks"]
            if (m := st.get("motion")) and m.get("trajectory_file")
        )
        + "</p></section>"
    )
    body.append(
        "<section id='profiles'><h2>Motion profiles</h2>"
        + _figure_html(
            f"{a}/{figures['profiles']}",
            "motion profiles",
            CAPTIONS["profiles"],
        )
        + "</section>"
    )
    sec = [
        "<section id='spectrogram'><h2>Repetitive motion: spectrogram of the fingertip area</h2>"
    ]
    if data.spectrogram is not None:
        spec = data.spectrogram
        sec.append(
            _figure_html(
                f"{a}/{figures['spectrogram']}",
                "spectrogram",
                CAPTIONS["spectrogram"].format(window=spec.window_s),
            )
        )
        if views.get("spectrogram"):
            sec.append(_view(None, views["spectrogram"], "spectrogram", "Oblique view"))
        if spec.intervals:
            sec.append(
                _table(
                    ["start (s)", "end (s)", "frequency (Hz)", "cycles"],
                    [
                        [_num(s0), _num(s1), _num(f, digits=3), _num(c, digits=1)]
                        for s0, s1, f, c in spec.intervals
                    ],
                    numeric=frozenset({0, 1, 2, 3}),
                )
            )
        else:
            sec.append("<p class='note'>No repetitive interval was found.</p>")
    else:
        sec.append("<p class='note'>No spectrogram (see the notes above).</p>")
    body.append("".join(sec) + "</section>")
    grasps = {g.subtask: g for g in data.grasps}
    objects = {o.subtask: o for o in data.objects}
    for st in task["subtasks"]:
        i = st.get("index")
        g = st.get("grasp") or {}
        obj = st.get("object") or {}
        sec = [f"<section id='subtask-{_e(i)}'><h2>Subtask {_e(i)}: {_e(g.get('name', ''))}</h2>"]
        if i in grasps:
            sec.append("<h3>Grasp</h3>")
            sec.append(
                _view(
                    f"{a}/{figures.get(f'grasp_{i}')}" if f"grasp_{i}" in figures else None,
                    views.get(f"grasp_{i}"),
                    f"grasp of subtask {i}",
                    CAPTIONS["grasp"],
                )
            )
        sec.append(_grasp_text(g))
        if obj:
            sec.append(f"<h3>Object: {_e(obj.get('name'))}</h3>")
            if i in objects:
                sec.append(
                    _view(
                        f"{a}/{figures[f'object_{i}']}",
                        views.get(f"object_{i}"),
                        f"object poses of subtask {i}",
                        CAPTIONS["object"],
                    )
                )
            sec.append(_object_text(obj))
        m = st.get("motion")
        if m:
            sec.append(
                f"<p>Object motion: <b>{_e(m.get('dominant'))}</b> dominant; path of the"
                f" object's centre due to the hand's motion (proximal)"
                f" {_num(m.get('proximal_path_m'), 100, 1, 'cm')}, due to the fingers' motion"
                f" in the hand (distal) {_num(m.get('distal_path_m'), 100, 1, 'cm')}; trajectory"
                f" <a href='{_e(m.get('trajectory_file'))}'>{_e(m.get('trajectory_file'))}</a></p>"
            )
        body.append("".join(sec) + "</section>")
    warnings = task.get("warnings") or []
    body.append(
        f"<section id='warnings'><h2>Warnings ({len(warnings)})</h2>"
        + (
            "<ul class='warn'>" + "".join(f"<li>{_e(w)}</li>" for w in warnings) + "</ul>"
            if warnings
            else "<p class='note'>None.</p>"
        )
        + "</section>"
    )
    body.append("<section id='provenance'><h2>Provenance</h2>" + _provenance(task) + "</section>")
    head = f'<script src="{a}/plotly.min.js" charset="utf-8"></script>' if views else ""
    title = f"grasptrace report: {task.get('description') or data.out_dir.name}"
    return _page(title, subtitle, "\n".join(body), head)


# --------------------------------------------------------------------------- writing


def _make_figures(data: ReportData, folder: pathlib.Path, say) -> dict[str, str]:
    """The static PNGs, written into ``folder``; returns key -> file name."""
    from grasptrace import plots

    out: dict[str, str] = {}

    def save(key: str, fig, dpi: int = 80) -> None:
        plots.save_png(fig, folder / f"{key}.png", dpi=dpi)
        out[key] = f"{key}.png"

    say("report: motion profiles")
    save(
        "profiles",
        plots.plot_profiles(data.t, data.area, data.speed, data.sweep_rate, data.task["subtasks"]),
        dpi=100,
    )
    if data.spectrogram is not None:
        say("report: spectrogram")
        manip = [
            st["phases"]["manipulation"]
            for st in data.task["subtasks"]
            if (st.get("phases") or {}).get("manipulation") is not None
        ]
        save("spectrogram", plots.plot_spectrogram(data.spectrogram, manip))
    for g in data.grasps:
        say(f"report: grasp of subtask {g.subtask}")
        save(f"grasp_{g.subtask}", plots.plot_grasp(g))
    for o in data.objects:
        say(f"report: object poses of subtask {o.subtask}")
        save(f"object_{o.subtask}", plots.plot_object(o))
    return out


def _make_views(data: ReportData, folder: pathlib.Path, say, notes: list[str]) -> dict[str, str]:
    """The interactive views (HTML fragments); writes plotly.min.js into ``folder``."""
    try:
        scene3d = importlib.import_module("grasptrace.scene3d")
    except ImportError:
        notes.append(
            "plotly is not installed: the 3D views are static images only"
            " (pip install 'grasptrace[report]' for the interactive views)"
        )
        return {}
    views: dict[str, str] = {}
    say("report: interactive 3D views")
    for g in data.grasps:
        views[f"grasp_{g.subtask}"] = scene3d.figure_html(
            scene3d.grasp_figure(g), f"view-grasp-{g.subtask}"
        )
    for o in data.objects:
        views[f"object_{o.subtask}"] = scene3d.figure_html(
            scene3d.object_figure(o), f"view-object-{o.subtask}"
        )
    if data.spectrogram is not None:
        views["spectrogram"] = scene3d.figure_html(
            scene3d.spectrogram_figure(data.spectrogram), "view-spectrogram"
        )
    if views:
        (folder / "plotly.min.js").write_text(scene3d.plotly_js(), encoding="utf-8")
    return views


class _Progress:
    """Progress lines on stderr, only on a terminal and not when quiet (as the pipeline's)."""

    def __init__(self, quiet: bool) -> None:
        self.enabled = not quiet and sys.stderr.isatty()
        self.t0 = time.perf_counter()

    def __call__(self, message: str) -> None:
        if self.enabled:
            print(f"[{time.perf_counter() - self.t0:6.1f} s] {message}", file=sys.stderr)


def write_report(
    out_dir: str | pathlib.Path, analysis=None, *, quiet: bool = False
) -> pathlib.Path:
    """Write ``out_dir/report.html`` and its figures (``out_dir/report_files/``).

    Parameters
    ----------
    out_dir : path-like
        An analysis output folder (task.json, profiles.csv, ...). Only this folder is written.
    analysis : grasptrace.pipeline.Analysis, optional
        The in-memory analysis (faster: the recording is not read again). Without it the
        report is built from task.json, profiles.csv and the recording task.json names.
    quiet : bool
        No progress lines (they are printed only on a terminal anyway).

    Returns
    -------
    pathlib.Path
        The report.html written.

    Raises
    ------
    ReportError
        If the folder is not an analysis output folder.
    """
    from grasptrace.output import write_text_atomic

    say = _Progress(quiet)
    out_dir = pathlib.Path(out_dir)
    if not out_dir.is_dir():
        raise ReportError(f"{out_dir}: not a folder")
    say(f"report: reading {out_dir}")
    data = load_report_data(out_dir, analysis)
    notes: list[str] = []
    try:
        tmp = pathlib.Path(tempfile.mkdtemp(prefix=f".{ASSETS_DIR}.tmp-", dir=out_dir))
    except OSError as exc:
        raise ReportError(f"{out_dir}: cannot write the report: {exc.strerror}") from None
    try:
        figures = _make_figures(data, tmp, say)
        views = _make_views(data, tmp, say, notes)
        page = _report_html(data, figures, views, notes)
        final = out_dir / ASSETS_DIR
        if final.exists():
            old = pathlib.Path(tempfile.mkdtemp(prefix=f".{ASSETS_DIR}.old-", dir=out_dir))
            os.rename(final, old / ASSETS_DIR)
            os.rename(tmp, final)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.rename(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    path = out_dir / "report.html"
    write_text_atomic(path, page)
    say(f"report: wrote {path}")
    return path


def _result_folders(root: pathlib.Path) -> list[pathlib.Path]:
    """Folders under root (root included) holding a task.json, hidden ones excluded."""
    found = []
    for p in sorted(root.rglob("task.json")):
        rel = p.parent.relative_to(root)
        if any(part.startswith(".") for part in rel.parts):
            continue
        found.append(p.parent)
    return found


def write_index(out_root: str | pathlib.Path, *, quiet: bool = False) -> pathlib.Path:
    """Write ``out_root/index.html`` linking the report of every result folder under it.

    Folders holding a task.json but no report.html get their report first. Each entry shows
    the key figures (motion profiles and the first grasp) as thumbnails.

    Returns
    -------
    pathlib.Path
        The index.html written.

    Raises
    ------
    ReportError
        If out_root is not a folder or holds no result folder.
    """
    from grasptrace.output import write_text_atomic

    say = _Progress(quiet)
    root = pathlib.Path(out_root)
    if not root.is_dir():
        raise ReportError(f"{root}: not a folder")
    folders = _result_folders(root)
    if not folders:
        raise ReportError(f"{root}: no folder under it holds a task.json")
    cards = []
    for n, folder in enumerate(folders, 1):
        rel = folder.relative_to(root).as_posix() or "."
        try:
            if not (folder / "report.html").is_file():
                say(f"index: [{n}/{len(folders)}] making the report of {rel}")
                write_report(folder, quiet=True)
            task = _read_task(folder)
        except GrasptraceError as exc:
            cards.append(
                f"<div class='card'><h2>{_e(rel)}</h2><p class='note'>⚠ {_e(exc)}</p></div>"
            )
            continue
        link = f"{rel}/report.html"
        # Key figures: the motion profiles and the first subtask's grasp that has one.
        grasp_pngs = sorted(
            (folder / ASSETS_DIR).glob("grasp_*.png"), key=lambda p: int(p.stem.split("_")[1])
        )
        keys = [("profiles.png", "motion profiles")]
        keys += [(grasp_pngs[0].name, "grasp")] if grasp_pngs else []
        thumbs = "".join(
            f"<a href='{_e(link)}'><img src='{_e(rel)}/{ASSETS_DIR}/{name}' alt='{_e(alt)}'"
            " loading='lazy'></a>"
            for name, alt in keys
            if (folder / ASSETS_DIR / name).is_file()
        )
        grasps = ", ".join(
            f"<code>{_e((st.get('grasp') or {}).get('id', '–'))}</code>" for st in task["subtasks"]
        )
        n_warn = len(task.get("warnings") or [])
        cards.append(
            f"<div class='card'><h2><a href='{_e(link)}'>{_e(rel)}</a></h2>"
            f"<p>{_e(task.get('description') or '')}</p>"
            f"<p><span class='badge'>{len(task['subtasks'])} subtask(s)</span> "
            f"<span class='badge'>{n_warn} warning(s)</span> grasps: {grasps or '–'}</p>"
            f"{thumbs}</div>"
        )
    body = f"<div class='cards'>{''.join(cards)}</div>"
    path = root / "index.html"
    write_text_atomic(
        path,
        _page(f"grasptrace results: {root.name}", f"{len(folders)} analysed recording(s)", body),
    )
    say(f"index: wrote {path}")
    return path


# --------------------------------------------------------------------------- command line


def _cmd_report(args: argparse.Namespace) -> int:
    if args.index:
        path = write_index(args.folder, quiet=args.quiet)
    else:
        path = write_report(args.folder, quiet=args.quiet)
    print(f"wrote {path}")
    return 0


def add_cli(subparsers) -> None:
    """Add the ``report`` subcommand to the ``grasptrace`` command line."""
    p = subparsers.add_parser(
        "report",
        help="(re)build the HTML report of an analysis folder, or an index of many",
        description="Write OUT/report.html (figures in OUT/report_files/) from the task.json and "
        "CSVs that `grasptrace analyze` wrote, and the recording task.json names (for the 3D "
        "views). With --index, write OUT_ROOT/index.html linking the report of every folder "
        "under OUT_ROOT holding a task.json (making missing reports).",
    )
    p.add_argument(
        "folder", metavar="OUT", help="analysis output folder (or OUT_ROOT with --index)"
    )
    p.add_argument("--index", action="store_true", help="write an index page over OUT_ROOT")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=_cmd_report)
