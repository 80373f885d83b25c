"""The task description (analysis.md §7): ``task.json``, ``profiles.csv`` and trajectories.

The one serializer: the passes return typed, frozen results (gathered here in
:class:`SubtaskResult` and :class:`Analysis`) and only this module turns them into task.json.
Everything is strict JSON: a number that cannot be had is ``null`` with a warning saying why,
never NaN or Infinity.
"""

from __future__ import annotations

import hashlib
import json
import math
import pathlib
from dataclasses import dataclass, field

import numpy as np

from grasptrace import __version__
from grasptrace.config import Config, config_to_dict
from grasptrace.errors import OutputError
from grasptrace.feix import FEIX, feix_block
from grasptrace.grasp import GraspRecognition
from grasptrace.io import Recording
from grasptrace.localization import AfterLocalization, ObjectLocalization, TrackComparison
from grasptrace.motion import ObjectMotion
from grasptrace.output import write_json, write_text_atomic
from grasptrace.profiles import Profiles
from grasptrace.registration import RegistrationResult
from grasptrace.repetition import Repetition, RepetitiveInterval
from grasptrace.segmentation import Segmentation
from grasptrace.track import HandTrack
from grasptrace.transforms import pos_quat_wxyz_from_transform

__all__ = [
    "TASK_FORMAT",
    "SubtaskResult",
    "Analysis",
    "task_document",
    "grasp_block",
    "write_outputs",
    "human_summary",
    "phase_labels",
]

TASK_FORMAT = "grasptrace-task/1"


@dataclass(frozen=True)
class SubtaskResult:
    """What the passes found for one subtask (see task.json for the fields' meaning).

    Attributes
    ----------
    index : int
    grasp_time : float, s
    release_time : float or None, s
        None when the object is still held at the end.
    phases : dict of str to (float, float) or None
        "pregrasp", "manipulation" and "depart" intervals, s.
    grasp_frame : int
    localization : ObjectLocalization or None
        The moved object and its pose before the task (None: not localized).
    grasp : GraspRecognition or None
        Pass 2 (None when no object was localized).
    motion : ObjectMotion or None
        The object's trajectory during manipulation.
    T_after_predicted : (4, 4) float or None
        The pose after the task predicted from the hand.
    after : AfterLocalization or None
        3DTM on the 'after' image (its ``T_W_O`` None when the fit did not converge).
    repetitive : tuple of RepetitiveInterval
    track_error : TrackComparison or None
    robot_grasps : tuple of RobotGrasp or RobotGraspFailure
        One per gripper (analysis.md §8), when the hand was at the object.
    found_by : {"fingers", "scene"}
        What showed the subtask (:class:`grasptrace.segmentation.Subtask`).
    """

    index: int
    grasp_time: float
    release_time: float | None
    phases: dict
    grasp_frame: int
    localization: ObjectLocalization | None = None
    grasp: GraspRecognition | None = None
    motion: ObjectMotion | None = None
    T_after_predicted: np.ndarray | None = None
    after: AfterLocalization | None = None
    repetitive: tuple[RepetitiveInterval, ...] = ()
    track_error: TrackComparison | None = None
    robot_grasps: tuple = ()
    found_by: str = "fingers"

    @property
    def object_name(self) -> str | None:
        return None if self.localization is None else self.localization.name

    @property
    def T_before(self) -> np.ndarray | None:
        """(4, 4) float: the object's pose before the task, or None."""
        return None if self.localization is None else self.localization.T_W_O

    @property
    def T_after(self) -> np.ndarray | None:
        """(4, 4) float: the pose after the task refined by 3DTM, or None."""
        return None if self.after is None else self.after.T_W_O

    @property
    def grasp_id(self) -> str:
        """The grasp's taxonomy leaf ("none" without one)."""
        return "none" if self.grasp is None else self.grasp.id

    @property
    def grasp_class(self) -> str | None:
        return None if self.grasp is None else self.grasp.grasp_class


@dataclass(frozen=True)
class Analysis:
    """The result of :func:`grasptrace.pipeline.analyze`."""

    recording: Recording
    track: HandTrack
    profiles: Profiles
    segmentation: Segmentation
    subtasks: tuple[SubtaskResult, ...]
    repetition: Repetition | None
    config: Config
    timings: dict
    warnings: tuple[str, ...] = field(default=())


def _num(x) -> float | None:
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _pose(T) -> list | None:
    if T is None:
        return None
    T = np.asarray(T, dtype=float)
    if not np.isfinite(T).all():
        return None
    return [[float(v) for v in row] for row in T]


def _interval(iv) -> list | None:
    if iv is None:
        return None
    return [_num(iv[0]), _num(iv[1])]


def _file_sha256(path: pathlib.Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _provenance(rec) -> dict:
    files = []
    for p in sorted(rec.path.rglob("*")):
        if p.is_file() and not p.is_symlink():
            files.append({"file": p.relative_to(rec.path).as_posix(), "sha256": _file_sha256(p)})
    return {"grasptrace_version": __version__, "files": files}


def _registration(res: RegistrationResult) -> dict:
    """A 3DTM fit's report: residual, inliers, iterations, convergence."""
    return {
        "rms": None if res.rms is None else float(res.rms),
        "inlier_fraction": float(res.inlier_fraction),
        "iterations": int(res.iterations),
        "converged": bool(res.converged),
        "sigma_final": float(res.sigma_final),
        "warnings": list(res.warnings),
    }


def _localization(loc: ObjectLocalization) -> dict:
    if loc.registration is None:
        return {"method": loc.method, "converged": bool(loc.converged), "rms": _num(loc.rms)}
    return {
        "method": loc.method,
        "from_taken_region": bool(loc.from_taken_region),
        **_registration(loc.registration),
    }


def _reorientation(g: GraspRecognition) -> dict:
    reo, T = g.reorientation, g.T_W_correction
    return {
        "axis": [float(x) for x in reo.axis],
        "angle_deg": float(reo.angle_deg),
        "cost_before": float(reo.cost_before),
        "cost_after": float(reo.cost_after),
        "penetration_before": float(reo.penetration_before),
        "penetration_after": float(reo.penetration_after),
        "feasible": bool(reo.feasible),
        "n_feasible": int(reo.n_feasible),
        "penetration_bound": float(reo.penetration_bound),
        "pivot_W": [float(x) for x in g.pivot_W],
        "T_world_correction": [[float(v) for v in row] for row in T],
    }


NO_GRASP = {"id": "none", "class": None, "name": "no grasp", "contacts": []}


def grasp_block(g: GraspRecognition | None) -> dict:
    """The task.json ``grasp`` block of analysis.md §7.

    Parameters
    ----------
    g : GraspRecognition or None
        None (no object localized) and a hand away from the object give grasp "none" with no
        contacts.

    Returns
    -------
    dict
        ``id``, ``class``, ``name``, ``decision_path``, ``contacts``, ``n0``, ``n1``,
        ``virtual_fingers``, ``grasp_cohesive_index``, ``warnings`` and, after a search,
        ``reorientation``; plain Python types.

    Raises
    ------
    OutputError
        If a number is NaN or infinite (strict JSON).
    """
    if g is None or g.label is None:
        return dict(NO_GRASP, contacts=[])
    web, vf, label = g.web, g.fingers, g.label
    block = {**label.to_json(), **web.to_json(), **vf.to_json()}
    # The nearest Feix GRASP type of the leaf (analysis.md §8; table in grasptrace.feix).
    block["feix"] = feix_block(label.id) if label.id in FEIX else None
    block["warnings"] = [*web.warnings, *vf.warnings, *label.warnings]
    if g.reorientation is not None:
        block["reorientation"] = _reorientation(g)
    try:
        json.dumps(block, allow_nan=False)
    except ValueError as exc:
        raise OutputError(f"the grasp block holds a NaN or infinite number: {exc}") from exc
    return block


def _repetitive(intervals) -> list[dict]:
    return [
        {"start": _num(iv.start), "end": _num(iv.end), "frequency_hz": _num(iv.frequency_hz),
         "cycles": _num(iv.cycles), "evidence": iv.evidence, "window_s": _num(iv.window_s)}
        for iv in intervals
    ]  # fmt: skip


def _track_comparison(e: TrackComparison) -> dict:
    return {
        "median_position_error_m": float(e.median_position_error_m),
        "max_position_error_m": float(e.max_position_error_m),
        "frames": int(e.frames),
    }


def task_document(analysis: Analysis) -> dict:
    """The ``task.json`` document of an :class:`Analysis`."""
    rec = analysis.recording
    subtasks = []
    for r in analysis.subtasks:
        obj = None
        if r.object_name is not None:
            obj = {
                "name": r.object_name,
                "T_world_object_before": _pose(r.T_before),
                "T_world_object_after": _pose(
                    r.T_after if r.T_after is not None else r.T_after_predicted
                ),  # fmt: skip
                "T_world_object_after_predicted": _pose(r.T_after_predicted),
                "after_refined": r.T_after is not None,
                "localization": _localization(r.localization),
                "after_localization": None
                if r.after is None
                else _registration(r.after.registration),
            }
            if r.track_error is not None:
                obj["track_error"] = _track_comparison(r.track_error)
        motion = None
        if r.motion is not None:
            motion = {
                "dominant": r.motion.dominant,
                "proximal_path_m": _num(r.motion.proximal_path_m),
                "distal_path_m": _num(r.motion.distal_path_m),
                "trajectory_file": f"object_{r.index}.csv",
            }
        subtasks.append(
            {
                "index": r.index,
                "phases": {k: _interval(v) for k, v in r.phases.items()},
                "grasp_time": _num(r.grasp_time),
                "release_time": _num(r.release_time),
                "grasp_frame_time": _num(rec.t[r.grasp_frame]),
                "found_by": r.found_by,
                "object": obj,
                "grasp": grasp_block(r.grasp),
                "motion": motion,
                "repetitive": _repetitive(r.repetitive),
                # analysis.md §8: one entry per gripper, made or with the reason it is not.
                "robot_grasps": [g.to_json() for g in r.robot_grasps],
            }
        )
    return {
        "format": TASK_FORMAT,
        "recording": str(rec.path.resolve()),
        "description": rec.description,
        "hand": rec.hand,
        "timeline": {
            "rate_hz": _num(rec.rate_hz),
            "start": _num(rec.t[0]),
            "end": _num(rec.t[-1]),
            "frames": int(rec.n),
            "hand_source": analysis.track.source,
        },
        "subtasks": subtasks,
        "repetitive_whole_recording": _whole_recording_repetition(analysis),
        "warnings": list(analysis.warnings),
        "parameters": config_to_dict(analysis.config),
        "provenance": _provenance(rec),
        "timings_s": {k: round(v, 4) for k, v in analysis.timings.items()},
    }


def _whole_recording_repetition(analysis) -> list | None:
    """Repetitive intervals found over the whole recording when there are no phases."""
    if analysis.subtasks or analysis.repetition is None:
        return None
    return _repetitive(analysis.repetition.intervals)


def phase_labels(analysis) -> np.ndarray:
    """(n,) str: the phase of each frame ("pregrasp", "manipulation", "depart" or "")."""
    t = analysis.recording.t
    labels = np.full(t.size, "", dtype=object)
    for st in analysis.segmentation.subtasks:
        for name in ("pregrasp", "manipulation", "depart"):
            iv = getattr(st, name)
            if iv is not None:
                labels[(t >= iv[0]) & (t <= iv[1])] = name
    return labels


def _fmt(values: np.ndarray | None, n: int) -> list[str]:
    if values is None:
        return [""] * n
    return ["" if not np.isfinite(v) else f"{v:.9g}" for v in values]


def write_outputs(analysis, folder: pathlib.Path) -> None:
    """Write task.json, profiles.csv and object_<i>.csv into ``folder``."""
    folder = pathlib.Path(folder)
    p = analysis.profiles
    n = p.t.size
    cols = [_fmt(p.t, n), _fmt(p.area, n), _fmt(p.speed, n), _fmt(p.sweep_rate, n)]
    labels = phase_labels(analysis)
    lines = ["t,area_m2,speed_m_s,sweep_rate_m3_s,phase"]
    lines += [",".join(row) for row in zip(*cols, labels, strict=True)]
    write_text_atomic(folder / "profiles.csv", "\n".join(lines) + "\n")
    t = analysis.recording.t
    for r in analysis.subtasks:
        if r.motion is None:
            continue
        pos, q = pos_quat_wxyz_from_transform(r.motion.T_W_Os)
        rows = np.column_stack([t[r.motion.frames], pos, q])
        text = "t,x,y,z,qw,qx,qy,qz\n" + "\n".join(
            ",".join(f"{v:.9g}" for v in row) for row in rows
        )
        write_text_atomic(folder / f"object_{r.index}.csv", text + "\n")
    write_json(folder / "task.json", task_document(analysis))


def human_summary(analysis, out: pathlib.Path) -> str:
    """A few lines for the terminal: subtasks, grasps, object moves, repetitions."""
    rec = analysis.recording
    lines = [f"{rec.path}: {len(analysis.subtasks)} subtask(s) in {rec.duration:.1f} s"]
    for r in analysis.subtasks:
        rel = "held at the end" if r.release_time is None else f"released {r.release_time:.2f} s"
        scene = " (no grasp the fingers showed: from the range images)" if (
            r.found_by == "scene") else ""  # fmt: skip
        lines.append(f"  subtask {r.index}: grasp {r.grasp_time:.2f} s, {rel}{scene}")
        name = "no grasp" if r.grasp is None or r.grasp.label is None else r.grasp.label.name
        lines.append(f"    grasp: {r.grasp_id} ({r.grasp_class or '-'}) {name}")
        if r.object_name is not None and r.T_before is not None:
            before = r.T_before[:3, 3]
            after = r.T_after if r.T_after is not None else r.T_after_predicted
            move = ""
            if after is not None:
                d = np.linalg.norm(after[:3, 3] - before) * 100
                move = f", moved {d:.1f} cm"
                move += " (refined by 3DTM)" if r.T_after is not None else " (predicted)"
            lines.append(f"    object: {r.object_name}{move}")
        for iv in r.repetitive:
            lines.append(
                f"    repetitive: {iv.start:.1f}–{iv.end:.1f} s at"
                f" {iv.frequency_hz:.2f} Hz, {iv.cycles:.1f} cycles"
            )
    if analysis.warnings:
        lines.append(f"  {len(analysis.warnings)} warning(s):")
        lines += [f"    - {w}" for w in analysis.warnings[:12]]
        if len(analysis.warnings) > 12:
            lines.append(f"    ... see {out / 'task.json'}")
    lines.append(f"  results: {out}")
    return "\n".join(lines)
