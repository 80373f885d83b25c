"""``grasptrace export robot OUT``: a plan a robot can run (analysis.md §8).

Reads ``OUT/task.json`` (its ``robot_grasps``) and the object trajectories
``OUT/object_<i>.csv`` that :func:`grasptrace.task.write_outputs` wrote, and writes
``OUT/robot_plan.json``: per subtask the gripper's timed world-frame waypoints (positions,
quaternions x, y, z, w, openings) from :func:`grasptrace.robot.robot_plan`, and the object's
pose before and after. A subtask that cannot be planned keeps an entry saying why; the rest is
still written, and the command then exits 2.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

import numpy as np

from grasptrace.csvio import read_numeric_csv
from grasptrace.errors import GrasptraceError, OutputError
from grasptrace.output import write_json
from grasptrace.robot import GRIPPERS, PlanConfig, robot_plan
from grasptrace.transforms import transform_from_pos_quat_wxyz

__all__ = ["PLAN_FORMAT", "add_cli", "export_robot", "robot_plan_document"]

PLAN_FORMAT = "grasptrace-robot-plan/1"
_TRAJECTORY_COLUMNS = ("t", "x", "y", "z", "qw", "qx", "qy", "qz")


def _pose(value, what: str) -> np.ndarray | None:
    if value is None:
        return None
    T = np.asarray(value, dtype=float)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise OutputError(f"task.json: {what} is not a finite 4x4 pose")
    return T


def read_trajectory(folder: pathlib.Path, name: str) -> tuple[np.ndarray, np.ndarray]:
    """Times (n,) and object poses (n, 4, 4) of a trajectory CSV written by analyze."""
    rows = read_numeric_csv(folder / name, _TRAJECTORY_COLUMNS, label=name, allow_missing=False)
    return rows[:, 0], transform_from_pos_quat_wxyz(rows[:, 1:4], rows[:, 4:8])


def _subtask_plan(folder: pathlib.Path, st: dict, gripper: str, config: PlanConfig) -> dict:
    """One subtask's entry: ``planned`` True with waypoints, or False with the reason."""
    out: dict = {"index": st.get("index"), "planned": False}
    obj = st.get("object")
    if obj is None or obj.get("T_world_object_before") is None:
        out["reason"] = "no localized object: the pose of the object before the task is unknown"
        return out
    out["object"] = obj.get("name")
    out["T_world_object_before"] = obj["T_world_object_before"]
    out["T_world_object_after"] = obj.get("T_world_object_after")
    if "robot_grasps" not in st:
        out["reason"] = ("task.json has no robot_grasps (written by an older grasptrace):"
                         " run `grasptrace analyze` again")  # fmt: skip
        return out
    entry = next((g for g in st["robot_grasps"] if g.get("gripper") == gripper), None)
    if entry is None:
        out["reason"] = f"task.json has no robot grasp for the {gripper} gripper"
        return out
    if not entry.get("made"):
        out["reason"] = f"no {gripper} grasp: {entry.get('reason', 'no reason given')}"
        return out
    motion = st.get("motion")
    if motion is None or not motion.get("trajectory_file"):
        out["reason"] = "the object has no trajectory (it did not move with the hand)"
        return out
    t, T_W_Os = read_trajectory(folder, motion["trajectory_file"])
    T_after = _pose(obj.get("T_world_object_after"), f"subtask {st.get('index')} pose after")
    warnings = []
    if T_after is None:
        T_after = T_W_Os[-1]
        warnings.append("no pose after the task (still held at the end?): the place waypoint"
                        " is the trajectory's last pose")  # fmt: skip
    T_OG = _pose(entry["T_object_gripper"], f"subtask {st.get('index')} T_object_gripper")
    plan = robot_plan(T_OG, float(entry["opening_m"]), t, T_W_Os, T_after, gripper=gripper,
                      config=config)  # fmt: skip
    out.update(
        planned=True,
        T_object_gripper=entry["T_object_gripper"],
        opening_m=entry["opening_m"],
        force_closure=entry.get("force_closure"),
        epsilon=entry.get("epsilon"),
        trajectory_file=motion["trajectory_file"],
        waypoints=plan.waypoints_json(),
        warnings=warnings,
    )
    return out


def robot_plan_document(folder: str | pathlib.Path, *, gripper: str = "parallel_jaw",
                        config: PlanConfig | None = None) -> dict:  # fmt: skip
    """The ``robot_plan.json`` document of an analysis folder (not written).

    Raises
    ------
    GrasptraceError
        When the folder has no readable task.json, or the gripper is unknown.
    """
    folder = pathlib.Path(folder)
    if gripper not in GRIPPERS:
        raise GrasptraceError(f"unknown gripper {gripper!r}: expected one of {', '.join(GRIPPERS)}")
    task_path = folder / "task.json"
    if not task_path.is_file():
        raise GrasptraceError(
            f"{folder}: no task.json there (write one with `grasptrace analyze REC -o {folder}`)"
        )
    try:
        task = json.loads(task_path.read_text())
    except (OSError, ValueError) as exc:
        raise GrasptraceError(f"{task_path}: cannot read it as JSON: {exc}") from None
    config = config or PlanConfig()
    subtasks = [_subtask_plan(folder, st, gripper, config) for st in task.get("subtasks", [])]
    return {
        "format": PLAN_FORMAT,
        "task": "task.json",
        "recording": task.get("recording"),
        "gripper": gripper,
        "frame": "world",
        "units": {"position": "m", "time": "s", "opening": "m"},
        "quaternion_order": "xyzw",
        "subtasks": subtasks,
    }


def export_robot(folder: str | pathlib.Path, *, gripper: str = "parallel_jaw",
                 config: PlanConfig | None = None) -> tuple[pathlib.Path, list[str]]:  # fmt: skip
    """Write ``folder/robot_plan.json``; return its path and why any subtask has no plan."""
    folder = pathlib.Path(folder)
    doc = robot_plan_document(folder, gripper=gripper, config=config)
    path = folder / "robot_plan.json"
    write_json(path, doc)
    problems = [f"subtask {s['index']}: {s['reason']}" for s in doc["subtasks"] if not s["planned"]]
    return path, problems


def _cmd_export_robot(args: argparse.Namespace) -> int:
    path, problems = export_robot(args.folder, gripper=args.gripper)
    print(f"wrote {path}")
    for p in problems:
        print(f"grasptrace export robot: {p}", file=sys.stderr)
    return 2 if problems else 0


def add_cli(subparsers) -> None:
    """Add the ``export`` subcommand (``export robot``) to the ``grasptrace`` command line."""
    p = subparsers.add_parser(
        "export",
        help="export an analysis for other tools (robot: a gripper plan)",
        description="Export what `grasptrace analyze` wrote into OUT for other tools.",
    )
    sub = p.add_subparsers(dest="what", metavar="WHAT", required=True)
    r = sub.add_parser(
        "robot",
        help="write OUT/robot_plan.json: timed gripper waypoints per subtask",
        description="Write OUT/robot_plan.json from OUT/task.json and the object trajectories: "
        "per subtask the gripper's world-frame waypoints (pre-grasp, grasp, lift, transport, "
        "place, retreat) as positions, quaternions x, y, z, w and openings. Exit 2 when OUT "
        "has no task.json, or when a subtask cannot be planned (its entry says why; the rest "
        "is still written).",
    )
    r.add_argument("folder", metavar="OUT", help="analysis output folder")
    r.add_argument("--gripper", choices=sorted(GRIPPERS), default="parallel_jaw",
                   help="gripper (default parallel_jaw)")  # fmt: skip
    r.set_defaults(func=_cmd_export_robot)
