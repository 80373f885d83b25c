"""The task description (analysis.md §7): ``task.json``, ``profiles.csv`` and trajectories.

Everything is strict JSON: a number that cannot be had is ``null`` with a warning saying why,
never NaN or Infinity.
"""

from __future__ import annotations

import hashlib
import math
import pathlib

import numpy as np

from grasptrace import __version__
from grasptrace.config import config_to_dict
from grasptrace.output import write_json, write_text_atomic
from grasptrace.transforms import pos_quat_wxyz_from_transform

__all__ = ["TASK_FORMAT", "task_document", "write_outputs", "human_summary", "phase_labels"]

TASK_FORMAT = "grasptrace-task/1"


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


def task_document(analysis) -> dict:
    """The ``task.json`` document of an :class:`~grasptrace.pipeline.Analysis`."""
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
                "localization": r.localization,
                "after_localization": r.after_localization,
            }
            if r.track_error is not None:
                obj["track_error"] = r.track_error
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
                "object": obj,
                "grasp": r.grasp,
                "motion": motion,
                "repetitive": list(r.repetitive),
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
    return [
        {"start": _num(iv.start), "end": _num(iv.end), "frequency_hz": _num(iv.frequency_hz),
         "cycles": _num(iv.cycles)}
        for iv in analysis.repetition.intervals
    ]  # fmt: skip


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
        lines.append(f"  subtask {r.index}: grasp {r.grasp_time:.2f} s, {rel}")
        g = r.grasp
        lines.append(f"    grasp: {g.get('id')} ({g.get('class') or '-'}) {g.get('name', '')}")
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
                f"    repetitive: {iv['start']:.1f}–{iv['end']:.1f} s at"
                f" {iv['frequency_hz']:.2f} Hz, {iv['cycles']:.1f} cycles"
            )
    if analysis.warnings:
        lines.append(f"  {len(analysis.warnings)} warning(s):")
        lines += [f"    - {w}" for w in analysis.warnings[:12]]
        if len(analysis.warnings) > 12:
            lines.append(f"    ... see {out / 'task.json'}")
    lines.append(f"  results: {out}")
    return "\n".join(lines)
