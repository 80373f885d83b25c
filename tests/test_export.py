"""Tests of grasptrace.export (``grasptrace export robot``) on a simulated, analysed pinch."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from grasptrace.cli import main
from grasptrace.export import read_trajectory
from grasptrace.schema import task_errors

SEED = 6  # a test seed (benchmarks use 100000+); seed 5 makes no parallel-jaw grasp since the
# simulated pinches bear their block (no adjustment passes the penetration check; BENCHMARKS.md)


@pytest.fixture(scope="module")
def analysed(tmp_path_factory):
    from grasptrace.simulate import simulate

    root = tmp_path_factory.mktemp("export")
    rec = simulate("grasp-nonvolar.fingertip.prismatic.2", root / "rec", seed=SEED)
    assert main(["analyze", str(rec), "-o", str(root / "out"), "-q"]) == 0
    return rec, root / "out"


def test_task_json_has_robot_grasps_and_feix_and_conforms(analysed):
    rec, out = analysed
    doc = json.loads((out / "task.json").read_text())
    assert task_errors(doc, use_jsonschema=False) == []
    (st,) = doc["subtasks"]
    assert st["grasp"]["feix"]["name"] == "Palmar Pinch" and st["grasp"]["feix"]["id"] == 9
    grippers = [g["gripper"] for g in st["robot_grasps"]]
    assert grippers == ["parallel_jaw", "three_finger"]
    pj = st["robot_grasps"][0]
    assert pj["made"], pj
    assert 0 < pj["opening_m"] <= 0.085
    assert pj["penetration_m"] <= 0.001
    assert pj["table_clearance_m"] >= 0
    assert pj["from_virtual_fingers"][0] == ["thumb"]
    R = np.asarray(pj["T_object_gripper"])[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
    np.testing.assert_allclose(R[:, 1], pj["closing_axis_object"], atol=1e-12)
    # a grasp that cannot be made would carry its reason instead
    for g in st["robot_grasps"]:
        assert g["made"] or g["reason"]
    # the simulator's truth holds the robot grasps of the true hand
    truth = json.loads((rec / "truth.json").read_text())
    assert [g["gripper"] for g in truth["subtasks"][0]["robot_grasps"]] == grippers


def test_export_robot_round_trips_to_the_trajectory_composed_with_the_grasp(analysed, capsys):
    _, out = analysed
    assert main(["export", "robot", str(out), "--gripper", "parallel_jaw"]) == 0
    plan = json.loads((out / "robot_plan.json").read_text())
    assert plan["format"] == "grasptrace-robot-plan/1" and plan["quaternion_order"] == "xyzw"
    task = json.loads((out / "task.json").read_text())
    (sp,) = plan["subtasks"]
    (st,) = task["subtasks"]
    assert sp["planned"]
    T_OG = np.asarray(st["robot_grasps"][0]["T_object_gripper"])
    t, T_W_Os = read_trajectory(out, st["motion"]["trajectory_file"])
    names = [w["name"] for w in sp["waypoints"]]
    assert names[:3] == ["pregrasp", "grasp", "lift"] and names[-2:] == ["place", "retreat"]
    assert "transport" in names
    checked = 0
    for w in sp["waypoints"]:
        T = np.eye(4)
        T[:3, :3] = Rotation.from_quat(w["quaternion_xyzw"]).as_matrix()
        T[:3, 3] = w["position"]
        if w["name"] in ("grasp", "lift", "transport"):
            (i,) = np.flatnonzero(t == w["t"])  # a sample of the trajectory, exactly
            np.testing.assert_allclose(T, T_W_Os[i] @ T_OG, atol=1e-9, rtol=0)
            checked += 1
        if w["name"] == "place":
            T_after = np.asarray(st["object"]["T_world_object_after"])
            np.testing.assert_allclose(T, T_after @ T_OG, atol=1e-9, rtol=0)
    assert checked >= 3
    times = [w["t"] for w in sp["waypoints"]]
    assert times == sorted(times)
    # pre-grasp: 10 cm back along the approach (+z of G) from the grasp, wider open
    pre, grasp = sp["waypoints"][0], sp["waypoints"][1]
    z = Rotation.from_quat(grasp["quaternion_xyzw"]).as_matrix()[:, 2]
    np.testing.assert_allclose(np.subtract(grasp["position"], pre["position"]), 0.1 * z,
                               atol=1e-9)  # fmt: skip
    assert pre["opening_m"] > grasp["opening_m"]
    np.testing.assert_allclose(sp["T_world_object_before"], st["object"]["T_world_object_before"])
    assert "wrote" in capsys.readouterr().out


def test_export_robot_without_task_json_exits_2(tmp_path, capsys):
    assert main(["export", "robot", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "no task.json" in err and str(tmp_path) in err
    assert not (tmp_path / "robot_plan.json").exists()


def test_export_robot_a_subtask_without_object_says_why(analysed, tmp_path, capsys):
    # its entry says why; the rest is still written
    _, out = analysed
    copy = tmp_path / "out"
    shutil.copytree(out, copy)
    doc = json.loads((copy / "task.json").read_text())
    doc["subtasks"].append({**doc["subtasks"][0], "index": 1, "object": None})
    (copy / "task.json").write_text(json.dumps(doc))
    assert main(["export", "robot", str(copy)]) == 2
    err = capsys.readouterr().err
    assert "subtask 1: no localized object" in err
    plan = json.loads((copy / "robot_plan.json").read_text())
    a, b = plan["subtasks"]
    assert a["planned"] and not b["planned"] and "no localized object" in b["reason"]


def test_export_robot_rejects_an_unknown_gripper(analysed, capsys):
    _, out = analysed
    assert main(["export", "robot", str(out), "--gripper", "suction"]) == 2
