"""task.json: the serializer against reference analyses, and the blocks' edge cases."""

from __future__ import annotations

import dataclasses
import json

import pytest
from golden import GOLDEN, GOLDEN_DIR, analyze_golden
from task_compare import differences

from grasptrace.io import load_recording
from grasptrace.pipeline import analyze
from grasptrace.schema import task_errors
from grasptrace.simulate import simulate
from grasptrace.task import grasp_block, task_document


@pytest.mark.parametrize(("scenario", "seed"), GOLDEN)
def test_the_analysis_matches_its_reference(scenario, seed, tmp_path):
    # A refactor keeps task.json; a change of behaviour regenerates the references
    # (tools/regen_golden.py) and says why in its commit.
    doc = analyze_golden(scenario, seed, tmp_path)
    ref = json.loads((GOLDEN_DIR / f"{scenario}-seed{seed}.task.json").read_text())
    assert differences(doc, ref, atol=1e-6) == []
    assert task_errors(doc) == []


def test_the_comparison_sees_a_difference():
    a = {"x": [1.0, {"y": "s"}], "timings_s": {"t": 1}}
    assert differences(a, {"x": [1.0 + 1e-9, {"y": "s"}], "timings_s": {}}) == []
    assert differences(a, {"x": [1.1, {"y": "s"}], "timings_s": {}}) == ["/x[0]: 1.0 != 1.1"]
    assert differences(a, {"x": [1.0, {"y": "t"}]}) == ["/x[1]/y: 's' != 't'"]
    assert differences({"a": True}, {"a": 1}) == ["/a: True != 1"]


def test_a_subtask_without_a_localized_object_has_a_valid_grasp_block(tmp_path):
    rec = load_recording(simulate("paper-cylinder", tmp_path / "rec", seed=1))
    an = analyze(dataclasses.replace(rec, range_images=()))  # no table: nothing localized
    (st,) = an.subtasks
    assert st.localization is None and st.grasp is None and st.grasp_id == "none"
    doc = task_document(an)
    (sub,) = doc["subtasks"]
    assert sub["object"] is None and sub["motion"] is None
    assert sub["grasp"] == {"id": "none", "class": None, "name": "no grasp", "contacts": []}
    assert task_errors(doc) == []
    assert grasp_block(None) == sub["grasp"] and grasp_block(None) is not grasp_block(None)
